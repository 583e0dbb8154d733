//! Sampling: a density map becomes N points on the fabric, in mm.
//!
//! Three samplers, each seeded and deterministic (same map, config and
//! seed → identical points), each returning N points (±1 %) strictly inside
//! the fabric, origin top-left, y down:
//!
//! * [`SamplingMethod::Dither`]: Floyd–Steinberg error diffusion on a
//!   resampled lattice (thesis §3.1.1); points at pixel centres, so it
//!   aliases (rows, staircases) — see [`dither`] for the details.
//! * [`SamplingMethod::Stratified`]: the thesis' adaptive jittered
//!   stratified sampling, eq. 3.1–3.3 — see [`stratified`].
//! * [`SamplingMethod::Cvt`]: weighted centroidal Voronoi tessellation,
//!   Lloyd's method with cells clipped to the fabric and integrated exactly,
//!   from a density-proportional initial sample; by default
//!   capacity-constrained first so that point counts follow ρ — see [`cvt`].
//!
//! The density model every sampler sees is the map's pixels as a
//! piecewise-constant field (optionally supersampled from the bilinear
//! field, see [`SampleConfig::supersampling`]).
//!
//! Not here: reading files, choosing N from a stitch budget, or anything
//! about stitches; planning consumes the points.

pub mod cvt;
pub mod dither;
pub mod grid;
pub mod stratified;
pub mod voronoi;

pub use dither::DitherLayout;
pub use stratified::StratifiedLayout;

use crate::maps::DensityMap;
use grid::Grid;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};

/// Most points one call produces.
pub const MAX_POINTS: usize = 1_000_000;
/// Most Lloyd / LBG iterations one call runs.
pub const MAX_ITERATIONS: usize = 100_000;
/// Largest supersampling factor per axis.
pub const MAX_SUPERSAMPLING: u32 = 8;
/// Largest stratified sub-grid size g and inflation k.
pub const MAX_SUBGRID: u32 = 1024;
pub const MAX_INFLATION: u32 = 16;

/// Which sampler to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SamplingMethod {
    Dither,
    Stratified,
    Cvt,
}

impl std::str::FromStr for SamplingMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "dither" => Ok(SamplingMethod::Dither),
            "stratified" => Ok(SamplingMethod::Stratified),
            "cvt" => Ok(SamplingMethod::Cvt),
            _ => Err(format!(
                "`{s}` is not a sampling method; use dither, stratified or cvt"
            )),
        }
    }
}

impl std::fmt::Display for SamplingMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SamplingMethod::Dither => "dither",
            SamplingMethod::Stratified => "stratified",
            SamplingMethod::Cvt => "cvt",
        })
    }
}

/// What to sample and how. Every field has a default (`serde(default)`), so
/// a partial JSON object is a valid config.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SampleConfig {
    pub method: SamplingMethod,
    /// N, the number of points wanted (1..=[`MAX_POINTS`]).
    pub points: usize,
    pub seed: u64,
    /// CVT: cap on Voronoi evaluations (Lloyd steps, LBG rounds).
    pub max_iterations: usize,
    /// CVT: stop when an iteration lowers the energy by less than this
    /// fraction (0 disables).
    pub tolerance: f64,
    /// CVT: stop when no site moved more than this many mean spacings
    /// √(area / N) (0 disables).
    pub shift_tolerance: f64,
    /// CVT: over-relaxation ω ∈ [1, 2) of the Lloyd step (1 = plain Lloyd).
    pub over_relaxation: f64,
    /// CVT: capacity-constrained phase (weighted LBG) before Lloyd, so
    /// that point counts follow ρ (density exponent ≈ 1).
    pub capacity: bool,
    /// CVT with `capacity`: Lloyd steps after the capacity phase. Few keep
    /// the counts ∝ ρ; many drift toward the plain-Lloyd allocation.
    pub polish: usize,
    /// All methods: density resolution factor per axis (1..=8); > 1 refines
    /// the pixel grid with bilinear values.
    pub supersampling: u32,
    /// Dither: serpentine scan (alternate row direction).
    pub serpentine: bool,
    /// Stratified: pin g of eq. 3.2 (otherwise searched, starting at 10).
    pub subgrid: Option<u32>,
    /// Stratified: inflation k of eq. 3.3.
    pub inflation: u32,
}

impl Default for SampleConfig {
    fn default() -> Self {
        SampleConfig {
            method: SamplingMethod::Cvt,
            points: 10_000,
            seed: 0,
            max_iterations: 200,
            tolerance: 1e-4,
            shift_tolerance: 1e-3,
            over_relaxation: 1.6,
            capacity: true,
            polish: 5,
            supersampling: 1,
            serpentine: true,
            subgrid: None,
            inflation: 1,
        }
    }
}

/// Reported after each CVT iteration.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SampleProgress {
    pub iteration: usize,
    pub max_iterations: usize,
    /// E = Σ ∫_{Vᵢ} ρ |x − zᵢ|² (ρ·mm⁴).
    pub energy: f64,
    /// Largest site move of the iteration, mm (NaN in LBG rounds).
    pub max_shift_mm: f64,
}

/// The points and how they were obtained.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SampleOutput {
    /// In mm, strictly inside the fabric, origin top-left, y down.
    pub points: Vec<[f64; 2]>,
    pub method: SamplingMethod,
    /// Voronoi evaluations run (0 for dither and stratified).
    pub iterations: usize,
    /// CVT: a tolerance was met before the iteration cap (with `capacity`:
    /// the capacity phase settled, no cell split or removed).
    pub converged: bool,
    /// CVT energy of the final points (clipped cells, exact): ρ·mm⁴.
    pub energy: Option<f64>,
    /// E·N / (2(∫√ρ)²): 0.0802 for a hexagonal lattice on a flat map,
    /// 0.159 for uniform random points.
    pub normalized_energy: Option<f64>,
    /// CVT: energy of every accepted Lloyd state (never increasing).
    pub energy_history: Vec<f64>,
    /// Fitted γ in (points per area) ∝ ρ^γ, see [`fit_density_exponent`];
    /// None where the map has too little density contrast to fit.
    pub density_exponent: Option<f64>,
    pub dither: Option<DitherLayout>,
    pub stratified: Option<StratifiedLayout>,
}

/// Why sampling failed. Messages name the field, the limit and the value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SampleError {
    #[error("points: {requested} is outside the allowed 1..={max}")]
    Points { requested: usize, max: usize },
    #[error("density: the map is white everywhere (ρ = 0), there is nothing to sample")]
    EmptyDensity,
    #[error("{field}: {value} is outside the allowed {allowed}")]
    Config {
        field: &'static str,
        value: String,
        allowed: String,
    },
    #[error(
        "points: dithering {requested} points at mean density {mean:.4} needs a lattice of {pixels} pixels, more than the limit of {max}"
    )]
    DitherLattice {
        requested: usize,
        mean: f64,
        pixels: usize,
        max: usize,
    },
    #[error(
        "points: dithering cannot produce {requested} points within 1 % on this map; the nearest lattice gives {nearest}; ask for {nearest}, or use cvt, which lands on any count"
    )]
    DitherCount { requested: usize, nearest: usize },
    /// Every lattice tried came out without a dot: a fabric so thin that
    /// the lattice is one pixel across loses the diffused error off its
    /// edge. Stratified and CVT sampling do not depend on it.
    #[error(
        "points: dithering places none of the {requested} points on this map and fabric (its lattice is too thin to diffuse into); use stratified or cvt"
    )]
    DitherNoDots { requested: usize },
    #[error("sampling was cancelled")]
    Cancelled,
    #[error("geometry: {0}")]
    Geometry(String),
}

/// The samplers' count contract: `got` is N ± 1 % (exactly N below 100).
pub(crate) fn count_is_close(got: usize, n: usize) -> bool {
    got.abs_diff(n) as f64 <= n as f64 / 100.0
}

fn check_config(cfg: &SampleConfig) -> Result<(), SampleError> {
    let bad = |field: &'static str, value: String, allowed: String| {
        Err(SampleError::Config {
            field,
            value,
            allowed,
        })
    };
    if cfg.points == 0 || cfg.points > MAX_POINTS {
        return Err(SampleError::Points {
            requested: cfg.points,
            max: MAX_POINTS,
        });
    }
    if cfg.max_iterations > MAX_ITERATIONS {
        return bad(
            "max_iterations",
            cfg.max_iterations.to_string(),
            format!("0..={MAX_ITERATIONS}"),
        );
    }
    if !(cfg.tolerance.is_finite() && (0.0..1.0).contains(&cfg.tolerance)) {
        return bad("tolerance", cfg.tolerance.to_string(), "[0, 1)".into());
    }
    if !(cfg.shift_tolerance.is_finite() && (0.0..1.0).contains(&cfg.shift_tolerance)) {
        return bad(
            "shift_tolerance",
            cfg.shift_tolerance.to_string(),
            "[0, 1)".into(),
        );
    }
    if !(cfg.over_relaxation.is_finite() && (1.0..2.0).contains(&cfg.over_relaxation)) {
        return bad(
            "over_relaxation",
            cfg.over_relaxation.to_string(),
            "[1, 2)".into(),
        );
    }
    if !(1..=MAX_SUPERSAMPLING).contains(&cfg.supersampling) {
        return bad(
            "supersampling",
            cfg.supersampling.to_string(),
            format!("1..={MAX_SUPERSAMPLING}"),
        );
    }
    if let Some(g) = cfg.subgrid
        && !(1..=MAX_SUBGRID).contains(&g)
    {
        return bad("subgrid", g.to_string(), format!("1..={MAX_SUBGRID}"));
    }
    if !(1..=MAX_INFLATION).contains(&cfg.inflation) {
        return bad(
            "inflation",
            cfg.inflation.to_string(),
            format!("1..={MAX_INFLATION}"),
        );
    }
    Ok(())
}

/// Sample `cfg.points` points from `density`.
///
/// `progress` is called after every CVT iteration; `cancel` is polled
/// between iterations and makes the call return [`SampleError::Cancelled`].
pub fn sample(
    density: &DensityMap,
    cfg: &SampleConfig,
    progress: &(dyn Fn(SampleProgress) + Sync),
    cancel: &AtomicBool,
) -> Result<SampleOutput, SampleError> {
    check_config(cfg)?;
    if density.values().iter().all(|&r| r <= 0.0) {
        return Err(SampleError::EmptyDensity);
    }
    if cancel.load(Ordering::Relaxed) {
        return Err(SampleError::Cancelled);
    }
    let grid = Grid::new(density, cfg.supersampling);
    if grid.total_mass() <= 0.0 {
        return Err(SampleError::EmptyDensity);
    }
    let n = cfg.points;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut out = SampleOutput {
        points: Vec::new(),
        method: cfg.method,
        iterations: 0,
        converged: true,
        energy: None,
        normalized_energy: None,
        energy_history: Vec::new(),
        density_exponent: None,
        dither: None,
        stratified: None,
    };
    match cfg.method {
        SamplingMethod::Dither => {
            let (pts, layout) = dither::dither(&grid, n, cfg.serpentine).map_err(|pixels| {
                SampleError::DitherLattice {
                    requested: n,
                    mean: grid.total_mass() / (grid.width_mm * grid.height_mm),
                    pixels,
                    max: dither::MAX_DITHER_PIXELS,
                }
            })?;
            if pts.is_empty() {
                return Err(SampleError::DitherNoDots { requested: n });
            }
            if !count_is_close(pts.len(), n) {
                return Err(SampleError::DitherCount {
                    requested: n,
                    nearest: pts.len(),
                });
            }
            out.points = pts;
            out.dither = Some(layout);
        }
        SamplingMethod::Stratified => {
            let (layout, _) =
                stratified::choose_layout(&grid, n, cfg.subgrid, cfg.inflation, cancel)
                    .ok_or(SampleError::Cancelled)?;
            let (points, layout) = stratified::sample_exactly(&grid, &layout, n, &mut rng);
            out.points = points;
            out.stratified = Some(layout);
        }
        SamplingMethod::Cvt => {
            let init = cvt::initial_sample(&grid, n, &mut rng);
            let params = cvt::LloydParams {
                max_iterations: cfg.max_iterations,
                energy_tolerance: cfg.tolerance,
                shift_tolerance: cfg.shift_tolerance,
                over_relaxation: cfg.over_relaxation,
            };
            let r = if cfg.capacity {
                cvt::capacity_constrained(
                    &grid, init, n, &params, cfg.polish, &mut rng, progress, cancel,
                )?
            } else {
                cvt::lloyd(&grid, init, &params, progress, cancel)?
            };
            out.points = r.points;
            out.iterations = r.iterations;
            out.converged = r.converged;
            out.energy = Some(r.energy);
            out.energy_history = r.history;
        }
    }
    keep_strictly_inside(&grid, &mut out.points);
    if out.energy.is_none() {
        out.energy = Some(cvt::energy(&grid, &out.points, cancel)?);
    }
    let norm = 2.0 * grid.sqrt_mass().powi(2);
    out.normalized_energy = out
        .energy
        .map(|e| e * out.points.len() as f64 / norm)
        .filter(|v| v.is_finite());
    out.density_exponent = exponent_on_grid(&grid, &out.points);
    Ok(out)
}

/// Rounding guard: a point exactly on the border (never produced by the
/// samplers' arithmetic, but cheap to rule out) is moved a hair inside.
fn keep_strictly_inside(grid: &Grid, pts: &mut [[f64; 2]]) {
    let (ex, ey) = (grid.width_mm * 1e-9, grid.height_mm * 1e-9);
    for p in pts {
        if !(p[0] > 0.0 && p[0] < grid.width_mm) {
            p[0] = p[0].clamp(ex, grid.width_mm - ex);
        }
        if !(p[1] > 0.0 && p[1] < grid.height_mm) {
            p[1] = p[1].clamp(ey, grid.height_mm - ey);
        }
    }
}

/// CVT energy Σ ∫_{Vᵢ} ρ |x − zᵢ|² of arbitrary points (cells clipped to
/// the fabric, exact for the piecewise-constant pixel density).
pub fn energy(density: &DensityMap, points: &[[f64; 2]]) -> Result<f64, SampleError> {
    let grid = Grid::new(density, 1);
    cvt::energy(&grid, points, &AtomicBool::new(false))
}

/// Fit γ in "points per area ∝ ρ^γ": the fabric is cut into B × B blocks
/// (B = √(N/30) clamped to 2..=20, so a block expects ~30 points), and
/// ln(count) is regressed on ln(mean ρ) over the blocks with points and
/// ρ ≥ 5 % of the densest block. γ = 1 is "stitches ∝ density"; a
/// converged optimal quantiser would give ½. None when the used blocks'
/// densities span less than a factor 1.5 (a flat map has no exponent).
pub fn fit_density_exponent(density: &DensityMap, points: &[[f64; 2]]) -> Option<f64> {
    exponent_on_grid(&Grid::new(density, 1), points)
}

fn exponent_on_grid(grid: &Grid, points: &[[f64; 2]]) -> Option<f64> {
    let b = ((points.len() as f64 / 30.0).sqrt().round() as usize).clamp(2, 20);
    let aspect = grid.width_mm / grid.height_mm;
    let (bx, by) = if aspect >= 1.0 {
        (b, ((b as f64 / aspect).round() as usize).max(1))
    } else {
        (((b as f64 * aspect).round() as usize).max(1), b)
    };
    let (cw, ch) = (grid.width_mm / bx as f64, grid.height_mm / by as f64);
    let mut counts = vec![0usize; bx * by];
    for p in points {
        let i = ((p[0] / cw) as usize).min(bx - 1);
        let j = ((p[1] / ch) as usize).min(by - 1);
        counts[j * bx + i] += 1;
    }
    let means: Vec<f64> = (0..bx * by)
        .map(|k| {
            let (x0, y0) = ((k % bx) as f64 * cw, (k / bx) as f64 * ch);
            grid.rect_mean(x0, y0, x0 + cw, y0 + ch)
        })
        .collect();
    let top = means.iter().cloned().fold(0.0, f64::max);
    let used: Vec<(f64, f64)> = means
        .iter()
        .zip(&counts)
        .filter(|&(&m, &c)| c > 0 && m >= 0.05 * top && m > 0.0)
        .map(|(&m, &c)| (m.ln(), (c as f64).ln()))
        .collect();
    if used.len() < 3 {
        return None;
    }
    let (lo, hi) = used
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(x, _)| {
            (lo.min(x), hi.max(x))
        });
    if hi - lo < 1.5f64.ln() {
        return None;
    }
    let n = used.len() as f64;
    let mx = used.iter().map(|u| u.0).sum::<f64>() / n;
    let my = used.iter().map(|u| u.1).sum::<f64>() / n;
    let sxy: f64 = used.iter().map(|u| (u.0 - mx) * (u.1 - my)).sum();
    let sxx: f64 = used.iter().map(|u| (u.0 - mx).powi(2)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

#[cfg(test)]
mod tests;
