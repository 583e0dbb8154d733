//! Planning benchmarks (issue 3 item 13), sampling excluded: the tree
//! planner (thesis cost, ω = 0 on a horizontal direction map, so
//! Algorithm 2's cleanup runs) on 10 000 and 100 000 points, and the TSP
//! planner with the `length` cost on 10 000 points, each including the
//! radius graph and the needle walk, exactly what `plan_stitches` does.
//!
//! The points are uniform in the 100 × 100 mm fabric from a fixed seed.
//! Before measuring, the bench writes the 10 000-point instance to
//! `target/bench-tsp-10k.csv` and prints our path's length, so that
//! `benches/reference/tsp_elkai.py` can run LKH-3 (elkai) on the very same
//! points; BENCHMARKS.md records both.
//!
//! `cargo bench --bench planning`

use anistitch::maps::{DecodeLimits, DirectionMap, FabricSize, examples};
use anistitch::planning::{CostKind, Planner, PlanningConfig, plan_stitches};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::io::Write;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

fn uniform(n: usize, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random_range(0.01..99.99), rng.random_range(0.01..99.99)])
        .collect()
}

fn horizontal() -> DirectionMap {
    let png = examples::png("horizontal", 256).expect("example");
    DirectionMap::from_png(&png, FabricSize::default(), &DecodeLimits::default()).expect("map")
}

fn path_length(points: &[[f64; 2]], order: &[usize]) -> f64 {
    order
        .windows(2)
        .map(|w| {
            let (a, b) = (points[w[0]], points[w[1]]);
            (a[0] - b[0]).hypot(a[1] - b[1])
        })
        .sum()
}

fn write_instance(points: &[[f64; 2]], len: f64) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target");
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join("bench-tsp-10k.csv");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).expect("instance file"));
    writeln!(f, "x_mm,y_mm").unwrap();
    for p in points {
        writeln!(f, "{},{}", p[0], p[1]).unwrap();
    }
    eprintln!(
        "tsp_length_10k: our open path {len:.1} mm over {} points; instance in {}",
        points.len(),
        path.display()
    );
}

fn bench(c: &mut Criterion) {
    let fabric = FabricSize::default();
    let dir = horizontal();
    let cancel = AtomicBool::new(false);
    let mut g = c.benchmark_group("planning");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    let tree = PlanningConfig {
        planner: Planner::Tree,
        cost: CostKind::Thesis,
        ..PlanningConfig::default()
    };
    for n in [10_000usize, 100_000] {
        let pts = uniform(n, 7);
        g.bench_function(format!("tree_thesis_omega0_{n}"), |b| {
            b.iter(|| black_box(plan_stitches(&pts, &fabric, Some(&dir), &tree, &cancel).unwrap()))
        });
    }
    let tsp = PlanningConfig {
        planner: Planner::Tsp,
        cost: CostKind::Length,
        ..PlanningConfig::default()
    };
    let pts = uniform(10_000, 11);
    let plan = plan_stitches(&pts, &fabric, None, &tsp, &cancel).unwrap();
    let order = plan.order.as_ref().expect("a TSP plan has an order");
    write_instance(&pts, path_length(&pts, order));
    g.bench_function("tsp_length_10000", |b| {
        b.iter(|| black_box(plan_stitches(&pts, &fabric, None, &tsp, &cancel).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
