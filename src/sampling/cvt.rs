//! Weighted centroidal Voronoi tessellation by Lloyd's method, and its
//! capacity-constrained variant (weighted Linde–Buzo–Gray).
//!
//! * **Initial sample** (density-proportional): the pixels are ordered along
//!   a Hilbert curve and the cumulative ρ-mass is cut into N equal quantiles
//!   with one jittered position per quantile (stratified inverse-CDF
//!   sampling). Each region receives its share of N to within one point
//!   along the curve, and neighbouring points start well apart.
//! * **Lloyd**: every site moves to the ρ-centroid of its Voronoi cell
//!   clipped to the fabric (exact moments, see `voronoi`), optionally
//!   over-relaxed (z + ω(c − z)). An over-relaxed step that raises the
//!   energy is rejected and replaced by the plain step, which never does,
//!   so the recorded energy never increases. Stops when the relative energy
//!   decrease or the largest shift (in mean spacings) falls below its
//!   tolerance, at the iteration cap, or on cancellation.
//! * **Capacity-constrained** (Deussen et al. 2017, weighted LBG, notes
//!   §1.6): Lloyd alone keeps the allocation of its initial sample and
//!   flattens it slightly (notes §1.5). The LBG phase splits cells whose
//!   mass exceeds the target capacity M/N by more than half the hysteresis
//!   and removes cells below it (band ±30 %, widening by 5 % every round
//!   so the rounds end) until at most one cell in 2 000 changes (waiting
//!   for the last few cells doubled the rounds and did not lower the
//!   energy: 10 000 points on the photo map, 21 → 11 rounds, final energy
//!   within 0.4 %). The band starts that wide because the initial sample's
//!   cell masses spread wider than ±20 %: from ±20 % the first rounds
//!   removed or re-split about half of all cells each and the rounds only
//!   settled once the band had widened to ±30–35 % (photo map, 10 000
//!   points: 11 rounds, of which 8 churned); from ±30 % they settle in 4,
//!   with the final energy within 0.1 % and the density exponent within
//!   0.02. The count is then set to exactly N by splitting the heaviest /
//!   removing the lightest cells, ranked by the last round's masses (no
//!   extra tessellation),
//!   and a few Lloyd steps (`SampleConfig::polish`, 5) smooth the result.
//!   More polish lowers the energy but drifts the allocation back toward
//!   plain Lloyd's (measured on the circles map: exponent 0.97 after 0
//!   polish steps, 0.96 after 5, 0.90 after 20, 0.75 after 200).
//!
//! Not an optimal-quantiser solver (no Newton/L-BFGS): the linear Lloyd
//! rate is accepted, made cheap per iteration instead.

use super::grid::Grid;
use super::stratified::open01;
use super::voronoi::{Moments, TessellationError, cell_moments};
use super::{SampleError, SampleProgress};
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};

/// Hilbert-curve index of (x, y) on a 2^order square.
fn hilbert(order: u32, mut x: u32, mut y: u32) -> u64 {
    let n = 1u32 << order;
    let mut d: u64 = 0;
    let mut s = n >> 1;
    while s > 0 {
        let rx = u32::from(x & s > 0);
        let ry = u32::from(y & s > 0);
        d += (s as u64) * (s as u64) * ((3 * rx) ^ ry) as u64;
        if ry == 0 {
            if rx == 1 {
                x = n - 1 - x;
                y = n - 1 - y;
            }
            std::mem::swap(&mut x, &mut y);
        }
        s >>= 1;
    }
    d
}

/// N points with counts proportional to ρ: stratified inverse-CDF along a
/// Hilbert order of the pixels, uniform inside the chosen pixel.
pub fn initial_sample(grid: &Grid, n: usize, rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
    let side = grid.w.max(grid.h).next_power_of_two().max(2);
    let order = side.trailing_zeros();
    let mut px: Vec<(u64, u32)> = (0..grid.w * grid.h)
        .filter(|&k| grid.rho[k] > 0.0)
        .map(|k| {
            let (i, j) = ((k % grid.w) as u32, (k / grid.w) as u32);
            (hilbert(order, i, j), k as u32)
        })
        .collect();
    px.sort_unstable_by_key(|p| p.0);
    let total: f64 = px.iter().map(|&(_, k)| grid.rho[k as usize]).sum();
    let step = total / n as f64;
    let mut out = Vec::with_capacity(n);
    let mut acc = 0.0;
    let mut idx = 0;
    for q in 0..n {
        let target = (q as f64 + open01(rng)) * step;
        while idx + 1 < px.len() && acc + grid.rho[px[idx].1 as usize] < target {
            acc += grid.rho[px[idx].1 as usize];
            idx += 1;
        }
        let k = px[idx].1 as usize;
        let (i, j) = (k % grid.w, k / grid.w);
        out.push([
            (i as f64 + open01(rng)) * grid.px_w,
            (j as f64 + open01(rng)) * grid.px_h,
        ]);
    }
    out
}

/// Lloyd options resolved from the sampling config.
#[derive(Debug, Clone, Copy)]
pub struct LloydParams {
    pub max_iterations: usize,
    pub energy_tolerance: f64,
    /// In mean spacings √(A/N).
    pub shift_tolerance: f64,
    pub over_relaxation: f64,
}

/// Result of a relaxation.
#[derive(Debug, Clone)]
pub struct Relaxed {
    pub points: Vec<[f64; 2]>,
    pub iterations: usize,
    pub energy: f64,
    /// Energy of every accepted state, starting with the initial one.
    pub history: Vec<f64>,
    pub converged: bool,
}

fn tess(
    grid: &Grid,
    z: &[[f64; 2]],
    cancel: &AtomicBool,
) -> Result<(Vec<Moments>, f64), SampleError> {
    let ms = cell_moments(grid, z, cancel).map_err(|e| match e {
        TessellationError::Geometry(e) => SampleError::Geometry(e),
        TessellationError::Cancelled => SampleError::Cancelled,
    })?;
    let e = ms.iter().zip(z).map(|(m, p)| m.energy_at(*p)).sum();
    Ok((ms, e))
}

/// Energy E = Σ ∫_{Vᵢ} ρ |x − zᵢ|² of `points` with cells clipped to the grid.
pub fn energy(grid: &Grid, points: &[[f64; 2]], cancel: &AtomicBool) -> Result<f64, SampleError> {
    tess(grid, points, cancel).map(|(_, e)| e)
}

fn inside(grid: &Grid, p: [f64; 2]) -> bool {
    p[0] > 0.0 && p[1] > 0.0 && p[0] < grid.width_mm && p[1] < grid.height_mm
}

/// Move every site to z + ω(c − z); sites whose over-relaxed move would
/// leave the fabric take the plain step (the centroid is inside).
fn step(grid: &Grid, z: &[[f64; 2]], ms: &[Moments], omega: f64) -> Vec<[f64; 2]> {
    z.iter()
        .zip(ms)
        .map(|(p, m)| match m.centroid() {
            None => *p,
            Some(c) if inside(grid, c) => {
                let q = [p[0] + omega * (c[0] - p[0]), p[1] + omega * (c[1] - p[1])];
                if omega != 1.0 && inside(grid, q) {
                    q
                } else {
                    c
                }
            }
            // Rounding could only put a centroid on the border; stay put.
            Some(_) => *p,
        })
        .collect()
}

fn max_shift(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
        .fold(0.0, f64::max)
}

/// Lloyd's iteration from `z`.
pub fn lloyd(
    grid: &Grid,
    mut z: Vec<[f64; 2]>,
    params: &LloydParams,
    progress: &(dyn Fn(SampleProgress) + Sync),
    cancel: &AtomicBool,
) -> Result<Relaxed, SampleError> {
    let spacing = (grid.width_mm * grid.height_mm / z.len().max(1) as f64).sqrt();
    let shift_tol = params.shift_tolerance * spacing;
    let (mut ms, mut e) = tess(grid, &z, cancel)?;
    let mut history = vec![e];
    let mut iterations = 0;
    let mut converged = false;
    let mut omega = params.over_relaxation;
    while iterations < params.max_iterations {
        if cancel.load(Ordering::Relaxed) {
            return Err(SampleError::Cancelled);
        }
        if iterations + 1 == params.max_iterations {
            // One evaluation left: no room to retry an overshoot, so take
            // the plain step, which never raises the energy.
            omega = 1.0;
        }
        let mut z_new = step(grid, &z, &ms, omega);
        let (mut ms_new, mut e_new) = tess(grid, &z_new, cancel)?;
        iterations += 1;
        if e_new > e && omega != 1.0 {
            // Over-relaxation overshot: take the plain Lloyd step instead
            // and relax less from now on.
            omega = 1.0 + 0.5 * (omega - 1.0);
            if omega < 1.05 {
                omega = 1.0;
            }
            z_new = step(grid, &z, &ms, 1.0);
            (ms_new, e_new) = tess(grid, &z_new, cancel)?;
            iterations += 1;
        }
        let shift = max_shift(&z, &z_new);
        let rel = (e - e_new) / e.max(f64::MIN_POSITIVE);
        z = z_new;
        ms = ms_new;
        e = e_new;
        history.push(e);
        progress(SampleProgress {
            iteration: iterations,
            max_iterations: params.max_iterations,
            energy: e,
            max_shift_mm: shift,
        });
        if rel < params.energy_tolerance || shift < shift_tol {
            converged = true;
            break;
        }
    }
    Ok(Relaxed {
        points: z,
        iterations,
        energy: e,
        history,
        converged,
    })
}

/// Two points splitting a cell along its principal axis, or None when the
/// split would leave the fabric.
fn split(grid: &Grid, m: &Moments) -> Option<[[f64; 2]; 2]> {
    let c = m.centroid()?;
    let [cxx, cyy, cxy] = m.covariance()?;
    let tr = cxx + cyy;
    let det = cxx * cyy - cxy * cxy;
    let lam = 0.5 * tr + (0.25 * tr * tr - det).max(0.0).sqrt();
    let (mut ax, mut ay) = if cxy.abs() > 1e-15 {
        (lam - cyy, cxy)
    } else if cxx >= cyy {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    let norm = (ax * ax + ay * ay).sqrt();
    if norm == 0.0 {
        return None;
    }
    ax /= norm;
    ay /= norm;
    // Halves of a uniform disc have centroids 0.85σ from the centre.
    let d = 0.85 * lam.sqrt();
    let a = [c[0] + d * ax, c[1] + d * ay];
    let b = [c[0] - d * ax, c[1] - d * ay];
    (inside(grid, a) && inside(grid, b) && d > 0.0).then_some([a, b])
}

/// Capacity-constrained relaxation: weighted LBG until no cell changes,
/// the count set to exactly `n`, then at most `polish` Lloyd steps (which
/// smooth the last splits without drifting the allocation far).
/// `max_iterations` bounds all phases together (only a degenerate map
/// whose rounds emptied every cell needs more, to reach `n` again).
#[allow(clippy::too_many_arguments)]
pub fn capacity_constrained(
    grid: &Grid,
    z: Vec<[f64; 2]>,
    n: usize,
    params: &LloydParams,
    polish: usize,
    rng: &mut ChaCha8Rng,
    progress: &(dyn Fn(SampleProgress) + Sync),
    cancel: &AtomicBool,
) -> Result<Relaxed, SampleError> {
    let capacity = grid.total_mass() / n as f64;
    let mut z = z;
    let mut iterations = 0;
    // Band [C(1 − h/2), C(1 + h/2)]; it widens slowly so the rounds end.
    let mut hysteresis: f64 = 0.6;
    // The cap covers both phases; one too small for `polish` Lloyd steps
    // after the rounds is shared half and half (0: the initial sample).
    let lbg_cap = if params.max_iterations > polish {
        params.max_iterations - polish
    } else {
        params.max_iterations.div_ceil(2)
    };
    let mut stable = false;
    // For each site of `z` after a round: its cell's mass in that round
    // and, for a cell kept whole, its moments (a split's halves have none).
    // The count fix below ranks by these instead of a fresh tessellation.
    let mut carried: Option<Vec<(f64, Option<Moments>)>> = None;
    while iterations < lbg_cap {
        if cancel.load(Ordering::Relaxed) {
            return Err(SampleError::Cancelled);
        }
        let (ms, e) = tess(grid, &z, cancel)?;
        iterations += 1;
        let (lo, hi) = (
            capacity * (1.0 - hysteresis / 2.0),
            capacity * (1.0 + hysteresis / 2.0),
        );
        let mut next = Vec::with_capacity(z.len() + z.len() / 8);
        let mut info = Vec::with_capacity(next.capacity());
        let mut changed = 0usize;
        for (p, m) in z.iter().zip(&ms) {
            if m.m < lo {
                changed += 1;
                continue;
            }
            if m.m > hi
                && let Some([a, b]) = split(grid, m)
            {
                next.extend([a, b]);
                info.extend([(0.5 * m.m, None), (0.5 * m.m, None)]);
                changed += 1;
                continue;
            }
            next.push(match m.centroid() {
                Some(c) if inside(grid, c) => c,
                _ => *p,
            });
            info.push((m.m, Some(*m)));
        }
        progress(SampleProgress {
            iteration: iterations,
            max_iterations: params.max_iterations,
            energy: e,
            max_shift_mm: f64::NAN,
        });
        if next.is_empty() {
            carried = None;
            break;
        }
        z = next;
        carried = Some(info);
        if changed * 2000 <= z.len() {
            stable = true;
            break;
        }
        hysteresis = (hysteresis + 0.05).min(1.0);
    }
    // Exactly n sites: remove the lightest / split the heaviest cells.
    while z.len() != n {
        if cancel.load(Ordering::Relaxed) {
            return Err(SampleError::Cancelled);
        }
        let info = match carried.take() {
            Some(info) => info,
            None => {
                let (ms, _) = tess(grid, &z, cancel)?;
                iterations += 1;
                ms.into_iter().map(|m| (m.m, Some(m))).collect()
            }
        };
        let mut order: Vec<usize> = (0..z.len()).collect();
        order.sort_by(|&a, &b| info[a].0.total_cmp(&info[b].0));
        if z.len() > n {
            let k = (z.len() - n).min(z.len() / 4 + 1);
            let mut drop = vec![false; z.len()];
            for &i in &order[..k] {
                drop[i] = true;
            }
            z = z
                .iter()
                .zip(&drop)
                .filter(|(_, d)| !**d)
                .map(|(p, _)| *p)
                .collect();
        } else {
            let k = (n - z.len()).min(z.len() / 4 + 1);
            let mut added = 0;
            let mut replace = Vec::new();
            for &i in order.iter().rev() {
                if added == k {
                    break;
                }
                if let Some([a, b]) = info[i].1.as_ref().and_then(|m| split(grid, m)) {
                    replace.push((i, a, b));
                    added += 1;
                }
            }
            if replace.is_empty() {
                // No cell can be split inside the fabric (degenerate map):
                // add jittered copies of the heaviest sites instead.
                for &i in order.iter().rev().take(k) {
                    let p = z[i];
                    let q = [
                        (p[0] + (open01(rng) - 0.5) * grid.px_w * 0.01)
                            .clamp(grid.px_w * 1e-3, grid.width_mm - grid.px_w * 1e-3),
                        (p[1] + (open01(rng) - 0.5) * grid.px_h * 0.01)
                            .clamp(grid.px_h * 1e-3, grid.height_mm - grid.px_h * 1e-3),
                    ];
                    z.push(q);
                }
            } else {
                for (i, a, b) in replace {
                    z[i] = a;
                    z.push(b);
                }
            }
        }
    }
    let rest = LloydParams {
        max_iterations: params.max_iterations.saturating_sub(iterations).min(polish),
        ..*params
    };
    let mut r = lloyd(grid, z, &rest, progress, cancel)?;
    r.iterations += iterations;
    // Converged means the capacity phase settled (no cell split or
    // removed); the polish is a fixed, short smoothing.
    r.converged = stable;
    Ok(r)
}
