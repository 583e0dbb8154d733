//! Quality and contract tests of the samplers against independent
//! expectations: analytic optima, eq. 3.2 evaluated by hand, density
//! integrals computed here from the map's own pixels.

use super::*;
use crate::maps::{DecodeLimits, FabricSize, examples};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};

fn example(name: &str, px: u32, fabric: FabricSize) -> DensityMap {
    DensityMap::from_png(
        &examples::png(name, px).unwrap(),
        fabric,
        &DecodeLimits::default(),
    )
    .unwrap()
}

fn run(map: &DensityMap, cfg: &SampleConfig) -> SampleOutput {
    sample(map, cfg, &|_| {}, &AtomicBool::new(false)).unwrap()
}

fn cfg(method: SamplingMethod, points: usize) -> SampleConfig {
    SampleConfig {
        method,
        points,
        ..SampleConfig::default()
    }
}

/// The requirement's count contract, written out here: N ± 1 %.
fn assert_within_one_percent(got: usize, n: usize) {
    assert!(
        (got as f64 - n as f64).abs() <= 0.01 * n as f64,
        "n = {n}: got {got}"
    );
}

/// Per-cell point counts and per-cell ρ-integrals (from the pixels, each
/// pixel's mass split by area) on a c × c grid.
fn counts_and_masses(map: &DensityMap, pts: &[[f64; 2]], c: usize) -> (Vec<f64>, Vec<f64>) {
    let fab = map.fabric();
    let mut counts = vec![0.0; c * c];
    for p in pts {
        let i = ((p[0] / fab.width_mm * c as f64) as usize).min(c - 1);
        let j = ((p[1] / fab.height_mm * c as f64) as usize).min(c - 1);
        counts[j * c + i] += 1.0;
    }
    let (w, h) = (map.width() as usize, map.height() as usize);
    assert!(w % c == 0 && h % c == 0, "test maps align with the cells");
    let mut mass = vec![0.0; c * c];
    for j in 0..h {
        for i in 0..w {
            mass[(j * c / h) * c + i * c / w] += map.pixel(i as u32, j as u32);
        }
    }
    (counts, mass)
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn cvt_on_a_flat_map_is_near_hexagonal() {
    // Hexagonal optimum 0.0802, uniform random 0.159 (notes §1.5 / §2).
    let flat = example("flat", 100, FabricSize::default());
    for capacity in [false, true] {
        let o = run(
            &flat,
            &SampleConfig {
                capacity,
                ..cfg(SamplingMethod::Cvt, 2000)
            },
        );
        assert_eq!(o.points.len(), 2000);
        let g = o.normalized_energy.unwrap();
        // Independent normaliser: E·N / (2 (∫√ρ)²) with ∫√ρ = √0.5·10⁴
        // (the flat example is gray 128: ρ = 127/255).
        let rho: f64 = 127.0 / 255.0;
        let by_hand = o.energy.unwrap() * 2000.0 / (2.0 * (rho.sqrt() * 1e4).powi(2));
        assert!((by_hand - g).abs() < 1e-6 * g, "{by_hand} vs {g}");
        assert!(g <= 0.085 && g > 0.0795, "capacity={capacity}: {g}");
    }
}

#[test]
fn cvt_counts_follow_density_on_the_gradient() {
    let grad = example("gradient", 100, FabricSize::default());
    let o = run(&grad, &cfg(SamplingMethod::Cvt, 10_000));
    assert_eq!(o.points.len(), 10_000);
    let (c, m) = counts_and_masses(&grad, &o.points, 10);
    let r = pearson(&c, &m);
    assert!(r >= 0.9, "Pearson r = {r}");
    // Points ∝ ρ: the fitted exponent is ≈ 1 (an optimal quantiser would
    // give ½, notes §1.5).
    let g = o.density_exponent.unwrap();
    assert!((0.9..=1.1).contains(&g), "exponent {g}");
}

#[test]
fn capacity_constraint_raises_the_exponent_on_a_ramp() {
    // The ramp of notes §1.5 (ρ = 0.1 → 1.0); Lloyd keeps its initial
    // allocation, LBG pulls each cell's mass to M/N.
    let grad = example("gradient", 100, FabricSize::default());
    let mut exps = Vec::new();
    for capacity in [false, true] {
        let o = run(
            &grad,
            &SampleConfig {
                capacity,
                max_iterations: 60,
                ..cfg(SamplingMethod::Cvt, 4000)
            },
        );
        exps.push(o.density_exponent.unwrap());
        // Independent check of the fit: last / first column band ratio.
        let (c, _) = counts_and_masses(&grad, &o.points, 10);
        let first: f64 = (0..10).map(|j| c[j * 10]).sum();
        let last: f64 = (0..10).map(|j| c[j * 10 + 9]).sum();
        let rho_first: f64 = 0.1 + 0.9 * 0.05;
        let rho_last = 0.1 + 0.9 * 0.95;
        let two_band = (last / first).ln() / (rho_last / rho_first).ln();
        assert!(
            (two_band - exps.last().unwrap()).abs() < 0.15,
            "fit {} vs two-band {two_band}",
            exps.last().unwrap()
        );
    }
    assert!(exps[1] > 0.9 && exps[1] < 1.1, "{exps:?}");
    assert!(exps[0] > 0.8, "{exps:?}");
}

#[test]
fn the_iteration_cap_bounds_every_phase() {
    // `max_iterations` caps the Voronoi evaluations of all phases
    // together, down to 0 (the initial sample), with the count kept.
    let map = example("circles", 64, FabricSize::default());
    for capacity in [true, false] {
        for cap in [0, 1, 2, 3, 7] {
            let o = run(
                &map,
                &SampleConfig {
                    capacity,
                    max_iterations: cap,
                    tolerance: 0.0,
                    shift_tolerance: 0.0,
                    ..cfg(SamplingMethod::Cvt, 500)
                },
            );
            assert_eq!(o.points.len(), 500, "capacity {capacity}, cap {cap}");
            assert!(
                o.iterations <= cap,
                "capacity {capacity}: {} iterations with a cap of {cap}",
                o.iterations
            );
            if cap == 0 {
                assert_eq!(o.iterations, 0);
            }
        }
    }
}

#[test]
fn lloyd_energy_never_increases() {
    let map = example("circles", 80, FabricSize::new(120.0, 80.0).unwrap());
    for over_relaxation in [1.0, 1.8] {
        let o = run(
            &map,
            &SampleConfig {
                capacity: false,
                over_relaxation,
                tolerance: 0.0,
                shift_tolerance: 0.0,
                max_iterations: 30,
                ..cfg(SamplingMethod::Cvt, 1500)
            },
        );
        assert!(o.energy_history.len() > 10);
        for w in o.energy_history.windows(2) {
            assert!(w[1] <= w[0], "energy rose: {} -> {}", w[0], w[1]);
        }
        // The reported energy is the energy of the returned points.
        let e = energy(&map, &o.points).unwrap();
        assert!((e - o.energy.unwrap()).abs() <= 1e-9 * e);
    }
}

#[test]
fn stratified_counts_follow_eq_3_2_exactly() {
    // 100×100 px in 10×10 blocks of distinct gray levels: cell (i, j) has
    // intensity a = 25·((i + 3j) % 11) − 5 ... kept in 0..=255.
    let level = |i: usize, j: usize| ((i * 7 + j * 13) % 11) as f64 * 25.0;
    let px: Vec<f64> = (0..100 * 100)
        .map(|k| {
            let (x, y) = (k % 100, k / 100);
            let a = level(x / 10, y / 10);
            (255.0 - a) / 255.0 // eq. 3.1
        })
        .collect();
    let map = DensityMap::from_values(100, 100, px, FabricSize::default()).unwrap();
    let grid = Grid::new(&map, 1);
    for (g, k) in [(10u32, 1u32), (7, 2)] {
        let layout = StratifiedLayout {
            columns: 10,
            rows: 10,
            subgrid: g,
            inflation: k,
            adjusted: 0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let pts = stratified::sample(&grid, &layout, &mut rng);
        let mut counts = [[0usize; 10]; 10];
        for p in &pts {
            counts[(p[1] / 10.0) as usize][(p[0] / 10.0) as usize] += 1;
        }
        for (j, row) in counts.iter().enumerate() {
            for (i, &c) in row.iter().enumerate() {
                let p = (255.0 - level(i, j)) / 255.0;
                let s = k as usize * (g as f64 * p.sqrt()).floor() as usize;
                assert_eq!(c, s * s, "cell ({i}, {j}), p = {p}, g = {g}, k = {k}");
            }
        }
    }
    // The thesis' own numbers: g = 10, black → 100 points, gray 128 → 49.
    let l = StratifiedLayout {
        columns: 1,
        rows: 1,
        subgrid: 10,
        inflation: 1,
        adjusted: 0,
    };
    assert_eq!(l.strata_per_side(1.0).pow(2), 100);
    assert_eq!(l.strata_per_side(127.0 / 255.0).pow(2), 49);
}

#[test]
fn stratified_points_are_jittered_one_per_stratum() {
    let flat = DensityMap::uniform(1.0, FabricSize::new(30.0, 30.0).unwrap()).unwrap();
    let grid = Grid::new(&flat, 1);
    let layout = StratifiedLayout {
        columns: 3,
        rows: 3,
        subgrid: 4,
        inflation: 1,
        adjusted: 0,
    };
    let pts = stratified::sample(&grid, &layout, &mut ChaCha8Rng::seed_from_u64(1));
    // 12 × 12 strata of 2.5 mm: each holds exactly one point, off-centre.
    let mut seen = [[0u8; 12]; 12];
    for p in &pts {
        seen[(p[1] / 2.5) as usize][(p[0] / 2.5) as usize] += 1;
    }
    assert!(seen.iter().flatten().all(|&c| c == 1));
    let off_centre = pts
        .iter()
        .filter(|p| ((p[0] / 2.5).fract() - 0.5).abs() > 0.01)
        .count();
    assert!(off_centre > 100);
}

#[test]
fn stratified_lands_within_one_percent_where_square_cells_cannot() {
    // Counts whose nearest near-square layout was more than 1 % off (each
    // once refused): the returned sample has N ± 1 % points strictly
    // inside, and every cell of the layout it reports holds s² of them,
    // s = k·⌊g√p⌋ with p the cell's mean density computed here from the
    // pixels (eq. 3.1–3.3).
    let ramp = |fab| {
        let v = (0..80 * 50)
            .map(|k| 1.0 - ((k % 80) * 3 % 256) as f64 / 255.0)
            .collect();
        DensityMap::from_values(80, 50, v, fab).unwrap()
    };
    let square = FabricSize::default();
    let wide = FabricSize::new(150.0, 60.0).unwrap();
    let cases = [
        (ramp(square), 300),
        (ramp(square), 21),
        (ramp(square), 55),
        (ramp(wide), 21),
        (example("circles", 128, square), 55),
        (example("circles", 128, square), 21),
        (example("circles", 128, wide), 233),
        (example("gradient", 128, square), 55),
    ];
    for (map, n) in &cases {
        let o = run(map, &cfg(SamplingMethod::Stratified, *n));
        assert_within_one_percent(o.points.len(), *n);
        let fab = map.fabric();
        assert!(o.points.iter().all(|p| fab.contains_strictly(p[0], p[1])));
        let l = o.stratified.expect("the layout is reported");
        if l.adjusted != 0 {
            // A small count whose layout (g near g₀) is not within 1 %:
            // apportioned, checked by the test below.
            assert_eq!(o.points.len(), *n);
            continue;
        }
        let counts = cell_counts(&o.points, &l, &fab);
        for (c, &count) in counts.iter().enumerate() {
            let p = cell_mean(map, &l, c);
            assert_eq!(
                count,
                eq_3_2(&l, p),
                "n = {n}, cell {c}: p = {p}, layout {l:?}"
            );
        }
    }
}

/// Points per cell of `l` (row-major).
fn cell_counts(points: &[[f64; 2]], l: &StratifiedLayout, fab: &FabricSize) -> Vec<usize> {
    let (cw, ch) = (
        fab.width_mm / l.columns as f64,
        fab.height_mm / l.rows as f64,
    );
    let mut counts = vec![0usize; l.columns * l.rows];
    for p in points {
        let (i, j) = ((p[0] / cw) as usize, (p[1] / ch) as usize);
        counts[j.min(l.rows - 1) * l.columns + i.min(l.columns - 1)] += 1;
    }
    counts
}

/// Mean ρ of cell `c` of `l`, from the pixels: every pixel weighted by its
/// overlap area with the cell (eq. 3.1's p).
fn cell_mean(map: &DensityMap, l: &StratifiedLayout, c: usize) -> f64 {
    let fab = map.fabric();
    let (cw, ch) = (
        fab.width_mm / l.columns as f64,
        fab.height_mm / l.rows as f64,
    );
    let (w, h) = (map.width() as usize, map.height() as usize);
    let (pw, ph) = (fab.width_mm / w as f64, fab.height_mm / h as f64);
    let (x0, y0) = ((c % l.columns) as f64 * cw, (c / l.columns) as f64 * ch);
    let mut mass = 0.0;
    for py in 0..h {
        let oy = ((y0 + ch).min((py + 1) as f64 * ph) - y0.max(py as f64 * ph)).max(0.0);
        if oy == 0.0 {
            continue;
        }
        for px in 0..w {
            let ox = ((x0 + cw).min((px + 1) as f64 * pw) - x0.max(px as f64 * pw)).max(0.0);
            mass += ox * oy * map.values()[py * w + px];
        }
    }
    mass / (cw * ch)
}

/// s² points of a cell of mean density p (eq. 3.2–3.3), written out here.
fn eq_3_2(l: &StratifiedLayout, p: f64) -> usize {
    let gs = l.subgrid as f64 * p.sqrt();
    let s = l.inflation as usize * (gs + 1e-9 * (1.0 + gs)).floor() as usize;
    s * s
}

#[test]
fn stratified_lands_exactly_where_no_layout_is_within_one_percent() {
    // Below 100 points 1 % means exact, and most odd counts have no layout
    // (sums of squares s²): each of these was refused before. Now the count
    // is exact, the layout's eq. 3.2 counts are changed by `adjusted` points
    // in all, and the changes follow the highest-averages rule on the
    // cells' mass: every cell that gained a point claimed it with a
    // quotient p / c no other cell's next quotient p / (c + 1) beats; every
    // cell that lost one had p / (c + 1) no larger than any remaining p / c.
    let ramp = {
        let v = (0..80 * 50)
            .map(|k| 1.0 - ((k % 80) * 3 % 256) as f64 / 255.0)
            .collect();
        DensityMap::from_values(80, 50, v, FabricSize::default()).unwrap()
    };
    let square = FabricSize::default();
    let maps = [
        ramp,
        example("gradient", 128, square),
        example("circles", 128, square),
        example("flat", 64, FabricSize::new(150.0, 60.0).unwrap()),
    ];
    let mut adjusted_cases = 0;
    for map in &maps {
        for n in [1, 2, 3, 7, 11, 13, 17, 31, 61, 97] {
            let o = run(map, &cfg(SamplingMethod::Stratified, n));
            assert_eq!(o.points.len(), n, "n = {n}");
            let fab = map.fabric();
            assert!(o.points.iter().all(|p| fab.contains_strictly(p[0], p[1])));
            assert_eq!(o, run(map, &cfg(SamplingMethod::Stratified, n)), "seeded");
            let l = o.stratified.expect("the layout is reported");
            let counts = cell_counts(&o.points, &l, &fab);
            let means: Vec<f64> = (0..counts.len()).map(|c| cell_mean(map, &l, c)).collect();
            let base: Vec<usize> = means.iter().map(|&p| eq_3_2(&l, p)).collect();
            let total: usize = base.iter().sum();
            assert_eq!(l.adjusted, n as i64 - total as i64, "n = {n}, {l:?}");
            if l.adjusted == 0 {
                assert_eq!(counts, base);
                continue;
            }
            adjusted_cases += 1;
            let tol = 1e-9;
            if l.adjusted > 0 {
                assert!(counts.iter().zip(&base).all(|(c, b)| c >= b));
                let next = (0..counts.len())
                    .map(|k| means[k] / (counts[k] + 1) as f64)
                    .fold(0.0f64, f64::max);
                for k in (0..counts.len()).filter(|&k| counts[k] > base[k]) {
                    let claim = means[k] / counts[k] as f64;
                    assert!(claim >= next - tol, "n = {n}, cell {k}: {claim} < {next}");
                }
            } else {
                assert!(counts.iter().zip(&base).all(|(c, b)| c <= b));
                let keep = (0..counts.len())
                    .filter(|&k| counts[k] > 0)
                    .map(|k| means[k] / counts[k] as f64)
                    .fold(f64::INFINITY, f64::min);
                for k in (0..counts.len()).filter(|&k| counts[k] < base[k]) {
                    let lost = means[k] / (counts[k] + 1) as f64;
                    assert!(lost <= keep + tol, "n = {n}, cell {k}: {lost} > {keep}");
                }
            }
        }
    }
    assert!(
        adjusted_cases >= 10,
        "{adjusted_cases} cases needed a change"
    );
}

#[test]
fn dither_lands_on_small_counts_and_saturated_maps() {
    // A black map dots every pixel, so the near-square lattice alone caps
    // the count at its pixel count (13 wanted, 12 pixels); small counts
    // need the exact number (1 % of N < 1). Each result: N ± 1 % points,
    // on distinct pixel centres of the lattice it reports.
    let black = |fab| DensityMap::uniform(1.0, fab).unwrap();
    let square = FabricSize::default();
    let wide = FabricSize::new(150.0, 60.0).unwrap();
    let cases = [
        (black(square), 13),
        (black(square), 21),
        (black(wide), 5),
        (black(wide), 13),
        (black(wide), 55),
        (black(wide), 100),
        (example("circles", 128, square), 21),
    ];
    for (map, n) in &cases {
        let o = run(map, &cfg(SamplingMethod::Dither, *n));
        assert_within_one_percent(o.points.len(), *n);
        let l = o.dither.expect("the lattice is reported");
        let fab = map.fabric();
        let (pw, ph) = (
            fab.width_mm / l.columns as f64,
            fab.height_mm / l.rows as f64,
        );
        let mut seen = std::collections::HashSet::new();
        for p in &o.points {
            let (u, v) = (p[0] / pw - 0.5, p[1] / ph - 0.5);
            assert!(
                (u - u.round()).abs() < 1e-9 && (v - v.round()).abs() < 1e-9,
                "{p:?}"
            );
            assert!(
                seen.insert((u.round() as i64, v.round() as i64)),
                "{p:?} twice"
            );
        }
    }
}

#[test]
fn dithered_dot_fraction_matches_mean_density() {
    for name in ["gradient", "circles", "flat"] {
        let map = example(name, 120, FabricSize::default());
        for serpentine in [false, true] {
            let dots = dither::floyd_steinberg(map.values(), 120, 120, serpentine);
            let frac = dots.iter().filter(|&&d| d).count() as f64 / dots.len() as f64;
            let mean = map.values().iter().sum::<f64>() / dots.len() as f64;
            assert!(
                (frac - mean).abs() <= 0.01 * mean,
                "{name} serpentine={serpentine}: {frac} vs {mean}"
            );
        }
    }
}

#[test]
fn every_method_returns_n_points_strictly_inside() {
    let fab = FabricSize::new(140.0, 90.0).unwrap();
    let maps = [example("gradient", 64, fab), example("circles", 90, fab)];
    for map in &maps {
        for method in [
            SamplingMethod::Dither,
            SamplingMethod::Stratified,
            SamplingMethod::Cvt,
        ] {
            for n in [500, 3000] {
                let o = run(
                    map,
                    &SampleConfig {
                        max_iterations: 20,
                        ..cfg(method, n)
                    },
                );
                let got = o.points.len() as f64;
                assert!(
                    (got - n as f64).abs() <= 0.01 * n as f64,
                    "{method} n={n}: got {got}"
                );
                assert!(
                    o.points.iter().all(|p| fab.contains_strictly(p[0], p[1])),
                    "{method}: a point outside"
                );
            }
        }
    }
}

#[test]
fn dither_points_sit_at_lattice_centres() {
    let map = example("circles", 100, FabricSize::default());
    let o = run(&map, &cfg(SamplingMethod::Dither, 2000));
    let l = o.dither.unwrap();
    let (pw, ph) = (100.0 / l.columns as f64, 100.0 / l.rows as f64);
    for p in &o.points {
        assert!(((p[0] / pw).fract() - 0.5).abs() < 1e-9);
        assert!(((p[1] / ph).fract() - 0.5).abs() < 1e-9);
    }
}

#[test]
fn same_seed_same_points_other_seed_other_points() {
    let map = example("circles", 60, FabricSize::default());
    for method in [SamplingMethod::Stratified, SamplingMethod::Cvt] {
        let a = run(&map, &cfg(method, 1200));
        let b = run(&map, &cfg(method, 1200));
        assert_eq!(a.points, b.points, "{method}");
        let c = run(
            &map,
            &SampleConfig {
                seed: 99,
                ..cfg(method, 1200)
            },
        );
        assert_ne!(a.points, c.points, "{method}");
    }
    // Dithering has no random choice: the seed does not matter.
    let a = run(&map, &cfg(SamplingMethod::Dither, 1200));
    let c = run(
        &map,
        &SampleConfig {
            seed: 99,
            ..cfg(SamplingMethod::Dither, 1200)
        },
    );
    assert_eq!(a.points, c.points);
}

#[test]
fn progress_is_reported_and_cancel_stops() {
    use std::sync::Mutex;
    let map = example("gradient", 50, FabricSize::default());
    let seen = Mutex::new(Vec::new());
    let o = sample(
        &map,
        &SampleConfig {
            capacity: false,
            ..cfg(SamplingMethod::Cvt, 800)
        },
        &|p| seen.lock().unwrap().push(p),
        &AtomicBool::new(false),
    )
    .unwrap();
    let seen = seen.into_inner().unwrap();
    assert_eq!(seen.len(), o.energy_history.len() - 1);
    assert_eq!(seen.last().unwrap().iteration, o.iterations);
    let cancel = AtomicBool::new(false);
    let err = sample(
        &map,
        &cfg(SamplingMethod::Cvt, 800),
        &|p| {
            if p.iteration >= 2 {
                cancel.store(true, Ordering::Relaxed)
            }
        },
        &cancel,
    )
    .unwrap_err();
    assert_eq!(err, SampleError::Cancelled);
    // The stratified layout search reads the flag too (a plan's deadline
    // sets it).
    let err = sample(
        &map,
        &cfg(SamplingMethod::Stratified, 800),
        &|_| {},
        &AtomicBool::new(true),
    )
    .unwrap_err();
    assert_eq!(err, SampleError::Cancelled);
}

#[test]
fn bad_requests_are_typed_errors() {
    let map = example("flat", 20, FabricSize::default());
    let err = |c: SampleConfig| sample(&map, &c, &|_| {}, &AtomicBool::new(false)).unwrap_err();
    assert!(matches!(
        err(cfg(SamplingMethod::Cvt, 0)),
        SampleError::Points { requested: 0, .. }
    ));
    assert!(matches!(
        err(cfg(SamplingMethod::Dither, MAX_POINTS + 1)),
        SampleError::Points { .. }
    ));
    let e = err(SampleConfig {
        over_relaxation: 2.5,
        ..SampleConfig::default()
    });
    assert!(e.to_string().contains("over_relaxation"), "{e}");
    let e = err(SampleConfig {
        tolerance: f64::NAN,
        ..SampleConfig::default()
    });
    assert!(e.to_string().contains("tolerance"), "{e}");
    let e = err(SampleConfig {
        supersampling: 0,
        ..SampleConfig::default()
    });
    assert!(e.to_string().contains("supersampling"), "{e}");
    let white = DensityMap::uniform(0.0, FabricSize::default()).unwrap();
    assert_eq!(
        sample(
            &white,
            &SampleConfig::default(),
            &|_| {},
            &AtomicBool::new(false)
        ),
        Err(SampleError::EmptyDensity)
    );
    // A lattice of far too many pixels: tiny density, many points.
    let faint = DensityMap::uniform(1e-6, FabricSize::default()).unwrap();
    assert!(matches!(
        sample(
            &faint,
            &cfg(SamplingMethod::Dither, 100_000),
            &|_| {},
            &AtomicBool::new(false)
        ),
        Err(SampleError::DitherLattice { .. })
    ));
}

#[test]
fn config_round_trips_through_json_with_defaults() {
    let c: SampleConfig = serde_json::from_str(r#"{"method":"stratified","points":500}"#).unwrap();
    assert_eq!(c.method, SamplingMethod::Stratified);
    assert_eq!(c.points, 500);
    assert_eq!(c.max_iterations, SampleConfig::default().max_iterations);
    let back: SampleConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
}

#[test]
fn stratified_small_counts_follow_the_density() {
    // With the thesis' g = 10 a small count got one or two cells, each
    // jittered uniformly: 100 points on the gradient map came out uniform
    // (density exponent 0.0). Now g starts low enough for a few cells, so
    // the dense half gets more points: at least half-way from uniform
    // (ratio 1) to proportional (the halves' mass ratio, from the pixels).
    // Before: 1.0 at n = 100 and 200 on the square fabric.
    for fab in [FabricSize::default(), FabricSize::new(150.0, 60.0).unwrap()] {
        let name = "gradient";
        let map = example(name, 128, fab);
        let (w, h) = (map.width() as usize, map.height() as usize);
        let mass = |left: bool| -> f64 {
            (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .filter(|&(x, _)| (x < w / 2) == left)
                .map(|(x, y)| map.values()[y * w + x])
                .sum()
        };
        let (ml, mr) = (mass(true), mass(false));
        let (dense_left, ratio) = if ml > mr {
            (true, ml / mr)
        } else {
            (false, mr / ml)
        };
        assert!(ratio > 2.0, "the gradient's halves: {ratio}");
        for n in [50, 100, 200] {
            let o = run(&map, &cfg(SamplingMethod::Stratified, n));
            assert_eq!(o.points.len(), n);
            let half = fab.width_mm / 2.0;
            let left = o.points.iter().filter(|p| p[0] < half).count() as f64;
            let right = n as f64 - left;
            let got = if dense_left {
                left / right
            } else {
                right / left
            };
            assert!(
                got >= 1.0 + 0.5 * (ratio - 1.0),
                "{name} {fab:?}, n = {n}: dense/light {got:.2}, mass ratio {ratio:.2}, {:?}",
                o.stratified
            );
        }
    }
}

#[test]
fn samplers_land_on_fabrics_of_extreme_aspect() {
    // A 1 × 2 000 mm strip wants more stratified rows than the cell grid
    // holds (this used to panic in the layout search); the mirror too.
    for (w, h, n) in [
        (1.0, 2000.0, 10),
        (2000.0, 1.0, 10),
        (0.5, 300.0, 1000),
        (10000.0, 1.0, 1000),
    ] {
        let fabric = FabricSize::new(w, h).unwrap();
        let map = example("flat", 64, fabric);
        for method in [SamplingMethod::Stratified, SamplingMethod::Cvt] {
            let out = run(&map, &cfg(method, n));
            assert_within_one_percent(out.points.len(), n);
            for p in &out.points {
                assert!(
                    p[0] > 0.0 && p[0] < w && p[1] > 0.0 && p[1] < h,
                    "{method:?} {w}x{h}: {p:?}"
                );
            }
        }
        // Dither may not reach every count here, but it never proposes
        // a count outside 1..=N_max (it used to say "ask for 0").
        let dithered = sample(
            &map,
            &cfg(SamplingMethod::Dither, n),
            &|_| {},
            &AtomicBool::new(false),
        );
        match dithered {
            Ok(out) => assert_within_one_percent(out.points.len(), n),
            Err(e) => {
                let m = e.to_string();
                assert!(
                    !m.contains("ask for 0") && m.starts_with("points: "),
                    "{w}x{h}: {m}"
                );
            }
        }
    }
}

#[test]
fn stratified_on_a_light_map_follows_its_one_dark_spot() {
    // A 128² white map with a 4 × 4 black square: 0.1 % of the area holds
    // all the mass. The layout search used to try ~10⁴ grids of ~10⁵
    // cells per subgrid here (30 s for 500 points, deaf to the plan
    // deadline); now it is budgeted, and the points still go where the
    // ink is: uniform sampling would put 0.1 % of them near the spot.
    let mut img = image::GrayImage::from_pixel(128, 128, image::Luma([255u8]));
    for y in 60..64 {
        for x in 30..34 {
            img.put_pixel(x, y, image::Luma([0u8]));
        }
    }
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let fab = FabricSize::default();
    let map = DensityMap::from_png(&png, fab, &DecodeLimits::default()).unwrap();
    // The spot's centre in mm (y down, as the image's rows).
    let centre = [32.0 * fab.width_mm / 128.0, 62.0 * fab.height_mm / 128.0];
    for n in [500, 1000, 5000] {
        let o = run(&map, &cfg(SamplingMethod::Stratified, n));
        assert_within_one_percent(o.points.len(), n);
        let near = o
            .points
            .iter()
            .filter(|p| ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2)).sqrt() < 4.0)
            .count();
        assert!(
            near * 2 >= o.points.len(),
            "n = {n}: {near} points within 4 mm of the spot, {:?}",
            o.stratified
        );
    }
}

#[test]
fn stratified_small_counts_on_a_stepped_ramp_keep_enough_cells() {
    // Four bands ρ = 0, 1/3, 2/3, 1 (a 2-bit ramp): at 200 points the
    // search once went past g = 10 to g = 15, where one or two cells land
    // within 1 %, and the sample came out uniform (a quarter of it on the
    // white band). Now g stays where about four cells remain, and the
    // right half (mass 5 × the left's) gets at least half-way from uniform
    // to proportional.
    let (w, h) = (64usize, 64usize);
    let v: Vec<f64> = (0..w * h).map(|i| ((i % w) / 16) as f64 / 3.0).collect();
    let map = DensityMap::from_values(w as u32, h as u32, v, FabricSize::default()).unwrap();
    for n in [150, 200, 250] {
        let o = run(&map, &cfg(SamplingMethod::Stratified, n));
        // N ± 1 % (a layout within it is drawn as eq. 3.2 gives it).
        let got = o.points.len();
        assert!(got.abs_diff(n) * 100 <= n, "n = {n}: {got} points");
        let n = got;
        let layout = o.stratified.expect("stratified reports its layout");
        assert!(
            layout.columns * layout.rows >= 3,
            "n = {n}: {layout:?} has too few cells to follow the density"
        );
        let right = o.points.iter().filter(|p| p[0] >= 50.0).count() as f64;
        let ratio = right / (n as f64 - right).max(1.0);
        assert!(ratio >= 3.0, "n = {n}: right/left {ratio:.2}, {layout:?}");
    }
}

#[test]
fn stratified_keeps_a_light_half_that_eq_3_2_could_floor_to_nothing() {
    // Left half black (ρ = 1), right half light grey (ρ = 25/255, as a
    // 230 pixel): the right half holds 25/280 ≈ 8.9 % of the mass. A cell
    // there gets ⌊g·√0.098⌋² points, none for g ≤ 3; the search once
    // landed within 1 % at g = 3 and left the right half empty. The
    // floor still under-weights the light half (⌊g√ρ⌋² < g²ρ: at 300
    // points g = 6 gives it one point per cell where ρ asks for 3.5), so
    // the bound is "clearly not empty", not "proportional".
    let (w, h) = (64usize, 64usize);
    let light = 25.0 / 255.0;
    let v: Vec<f64> = (0..w * h)
        .map(|i| if i % w < w / 2 { 1.0 } else { light })
        .collect();
    let map = DensityMap::from_values(w as u32, h as u32, v, FabricSize::default()).unwrap();
    let share = light / (1.0 + light);
    for n in [300, 1000, 3000] {
        let o = run(&map, &cfg(SamplingMethod::Stratified, n));
        assert_within_one_percent(o.points.len(), n);
        let right = o.points.iter().filter(|p| p[0] >= 50.0).count() as f64;
        let got = right / o.points.len() as f64;
        assert!(
            got >= 0.3 * share && got <= 2.0 * share,
            "n = {n}: {:.1} % of the points in the light half (mass {:.1} %), {:?}",
            100.0 * got,
            100.0 * share,
            o.stratified
        );
    }
}
