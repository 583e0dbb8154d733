//! Adaptive jittered stratified sampling (thesis §3.1.1, eq. 3.1–3.3).
//!
//! The fabric is divided into a grid of near-square cells. For a cell of
//! mean density p (eq. 3.1: p = (255 − a)/255 is exactly the map's ρ), the
//! cell is split into s × s strata with s = k·⌊g·√p⌋ (eq. 3.2–3.3: sub-grid
//! size g, inflation k) and one uniformly jittered point is drawn in each
//! stratum, so the cell holds exactly s² points. The thesis' example: g = 10,
//! a black cell keeps 10 × 10 = 100 points, a gray one (p ≈ ½) 7 × 7 = 49.
//!
//! To land on N points the cell grid (and g, unless the caller pins it) is
//! searched: g is tried in order of distance from the thesis' 10, and for
//! each g the column and row counts around the estimate √(N / (g²·mean p))
//! (cells up to ~15 % off square, then, if no g got within 1 %, up to
//! 2 : 1); the first g whose best grid is within 1 % of N wins.
//!
//! Because of the floor in eq. 3.2 the density response is quantised: a
//! cell needs p ≥ 1/g² to receive any point at all. A layout that leaves
//! cells with more than `MAX_LOST_MASS` of the map's ρ-mass without a point
//! is not taken as within 1 %: the search goes on to other g and grids, and
//! without a better one takes the layout that loses least (1 000 points on
//! a map half black, half ρ ≈ 0.1 once landed within 1 % at g = 3, where
//! 1/g² > 0.1, and left the light half empty). And the totals are sums
//! of squares, so for many counts no layout lands within 1 % (below 100
//! points, where 1 % means exact, most odd counts on a ramp). Then the
//! nearest layout is drawn and the few points it is off are apportioned
//! (`apportion`): a missing point goes to the cell with the most ρ-mass per
//! point, a surplus one leaves the cell with the least (the highest-averages
//! rule), so that every count lands exactly and the cells stay as close to
//! proportional as the layout allows. A layout within 1 % is drawn as the
//! thesis says, unchanged.
//!
//! Not a blue-noise sampler: points in neighbouring strata can nearly touch
//! (the thesis' "clusters"); `cvt` relaxes them.

use super::grid::Grid;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};

/// Largest share of the map's ρ-mass a layout may leave in cells without a
/// point (eq. 3.2's floor) and still count as landing on the count: 2 %.
/// At the thesis' g = 10 only cells below ρ = 0.01 are empty.
const MAX_LOST_MASS: f64 = 0.02;

/// The cell grid and parameters a stratified sample used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StratifiedLayout {
    /// Cells across and down.
    pub columns: usize,
    pub rows: usize,
    /// g of eq. 3.2.
    pub subgrid: u32,
    /// k of eq. 3.3.
    pub inflation: u32,
    /// Points added (+) or removed (−) after eq. 3.2 to land on the count
    /// asked for (`apportion`); 0 when the layout itself is within 1 %.
    #[serde(default)]
    pub adjusted: i64,
}

impl StratifiedLayout {
    /// s = k·⌊g√p⌋ strata per side for a cell of mean density p (eq. 3.3).
    pub fn strata_per_side(&self, p: f64) -> usize {
        // The cell mean comes out of prefix-sum differences, a few ulps off:
        // g√p = 9.999999999 for a black cell must still floor to 10.
        let gs = self.subgrid as f64 * p.max(0.0).sqrt();
        self.inflation as usize * (gs + 1e-9 * (1.0 + gs)).floor() as usize
    }
}

/// Mean ρ of every cell of a columns × rows grid, row-major.
fn cell_means(grid: &Grid, columns: usize, rows: usize) -> Vec<f64> {
    let (cw, ch) = (grid.width_mm / columns as f64, grid.height_mm / rows as f64);
    let mut out = Vec::with_capacity(columns * rows);
    for j in 0..rows {
        for i in 0..columns {
            let (x0, y0) = (i as f64 * cw, j as f64 * ch);
            out.push(grid.rect_mean(x0, y0, x0 + cw, y0 + ch));
        }
    }
    out
}

fn total(layout: &StratifiedLayout, means: &[f64]) -> usize {
    means
        .iter()
        .map(|&p| layout.strata_per_side(p).pow(2))
        .sum()
}

/// The share of the cells' ρ-mass (equal areas: of their means) in cells
/// that eq. 3.2 gives no point.
fn lost_mass(layout: &StratifiedLayout, means: &[f64]) -> f64 {
    let all: f64 = means.iter().sum();
    if all <= 0.0 {
        return 0.0;
    }
    let lost: f64 = means
        .iter()
        .filter(|&&p| p > 0.0 && layout.strata_per_side(p) == 0)
        .sum();
    lost / all
}

/// Choose the layout whose total is nearest `n` (first g within 1 %).
/// Returns the layout and its point count.
///
/// Two passes: near-square cells first (columns 0.8–1.25 × the estimate,
/// rows within ~15 % of square), and only when no g lands within 1 % of
/// `n` there, cells up to 2 : 1 either way (columns and rows 0.5–2 × the
/// estimate), bounded by a work budget so that a large `n` cannot make it
/// slow. Why the second pass: the totals are sums of squares s², so small
/// counts (where 1 % means exact) and some larger ones (300 on a ramp, 233
/// on the circles) had no near-square layout within 1 % and were refused.
pub fn choose_layout(
    grid: &Grid,
    n: usize,
    subgrid: Option<u32>,
    inflation: u32,
    cancel: &AtomicBool,
) -> Option<(StratifiedLayout, usize)> {
    let gs: Vec<u32> = match subgrid {
        Some(g) => vec![g],
        None => match start_subgrid(grid, n, inflation) {
            // Enough cells at the thesis' g: 10, 9, 11, 8, 12, ... 1, then
            // 20..=64 upwards, the first within 1 % wins.
            // Only g that still leave about `MIN_CELLS` cells: a larger g
            // lands within 1 % with one or two cells, and the sample no
            // longer follows the density (200 points on a 4-level ramp:
            // g = 15 on 1 × 2 cells, density exponent 0.004).
            10 => {
                let mut v = vec![10u32];
                for d in 1..10 {
                    v.push(10 - d);
                    v.push(10 + d);
                }
                v.extend(20..=64);
                let g_max = max_subgrid(grid, n, inflation);
                v.retain(|&g| g <= 10 || f64::from(g) <= g_max);
                v
            }
            // A small count: only g near g₀, so that the cells stay many
            // enough to follow the density; `apportion` makes the count
            // exact (a far g would land on it with one or two cells).
            g0 => [g0.saturating_sub(1), g0, g0 + 1]
                .into_iter()
                .filter(|&g| g >= 1)
                .collect(),
        },
    };
    let mut best: Option<Candidate> = None;
    // Both passes stop at their budget; the first always yields a layout
    // (its first g falls back to the estimated grid alone), the second
    // only runs when the first missed.
    for (shape, mut budget) in [
        (Shapes::NEAR_SQUARE, Shapes::NEAR_SQUARE_BUDGET),
        (Shapes::WIDE, Shapes::WIDE_BUDGET),
    ] {
        for &g in &gs {
            if cancel.load(Ordering::Relaxed) {
                return None;
            }
            let fallback = best.is_none();
            let Some(b) =
                best_for_subgrid(grid, n, g, inflation, shape, &mut budget, fallback, cancel)
            else {
                continue;
            };
            let within = super::count_is_close(b.2, n) && b.3 <= MAX_LOST_MASS;
            if best.as_ref().is_none_or(|o| b.better_than(o)) {
                best = Some(b);
            }
            if within {
                let Candidate(_, layout, t, _) = best.expect("set above");
                return Some((layout, t));
            }
        }
    }
    // Cancelled inside the first g's search: nothing was chosen.
    let Candidate(_, layout, t, _) = best?;
    Some((layout, t))
}

/// The map's mean ρ over the fabric (floored so that estimates stay finite).
fn mean_density(grid: &Grid) -> f64 {
    (grid.total_mass() / (grid.width_mm * grid.height_mm)).max(1e-12)
}

/// Cells the search tries to keep at least (`start_subgrid`).
const MIN_CELLS: f64 = 4.0;

/// Where the search over g starts: the thesis' 10, or for small counts
/// (below ≈ 400 × the mean ρ) the largest g that still leaves about
/// `MIN_CELLS` cells. Eq. 3.2 follows the density only from cell to cell,
/// so with g = 10 a small count got one or two cells and came out uniform
/// (100 points on the gradient map: density exponent 0.0). Measured on the
/// gradient, 50–200 points, dense-half/light-half point ratio against the
/// mass ratio 2.4: 16 cells gave 1.5 (g = 2 quantises s² to 0, 1, 4), 8
/// cells 1.5–4.0, 4 cells 2.6–4.0.
fn start_subgrid(grid: &Grid, n: usize, inflation: u32) -> u32 {
    let g = max_subgrid(grid, n, inflation);
    if g.is_finite() {
        (g as u32).clamp(1, 10)
    } else {
        10
    }
}

/// The largest g that leaves about `MIN_CELLS` cells for `n` points
/// (floored; not clamped).
fn max_subgrid(grid: &Grid, n: usize, inflation: u32) -> f64 {
    let mean = mean_density(grid);
    let k = inflation.max(1) as f64;
    (n as f64 / (MIN_CELLS * k * k * mean)).sqrt().floor()
}

/// |total − n|, the layout, its total, its lost ρ-mass share (`lost_mass`).
struct Candidate(f64, StratifiedLayout, usize, f64);

impl Candidate {
    /// One that keeps the mass (within `MAX_LOST_MASS`) before one that
    /// does not; among those alike, the nearer count, and among lossy ones
    /// with equal counts the lesser loss.
    fn better_than(&self, o: &Candidate) -> bool {
        let (keeps, o_keeps) = (self.3 <= MAX_LOST_MASS, o.3 <= MAX_LOST_MASS);
        if keeps != o_keeps {
            return keeps;
        }
        if keeps {
            return self.0 < o.0;
        }
        (self.0, self.3) < (o.0, o.3)
    }
}

/// The ranges of cell grids one pass of `choose_layout` tries, as factors
/// of the estimated column count and of the square row count.
#[derive(Clone, Copy)]
struct Shapes {
    columns: (f64, f64),
    rows: (f64, f64),
}

impl Shapes {
    const NEAR_SQUARE: Shapes = Shapes {
        columns: (0.8, 1.25),
        rows: (0.87, 1.15),
    };
    const WIDE: Shapes = Shapes {
        columns: (0.5, 2.0),
        rows: (0.5, 2.0),
    };
    /// Cell means the wide pass computes at most (≈ 0.1 s).
    const WIDE_BUDGET: usize = 50_000_000;
    /// Cell means the near-square pass computes at most (≈ 1 s at the
    /// ≈ 45 ns a cell mean took on that map). It was unbounded: on a light
    /// map (a 128² white map with one black pixel) the estimate asks for
    /// ~10⁵ cells per grid and the pass tried ~10⁴ grids per g, so 500
    /// points took 30 s, ignoring the plan deadline (the search now also
    /// checks the cancellation flag between grids).
    const NEAR_SQUARE_BUDGET: usize = 20_000_000;
}

/// The layout of sub-grid g nearest `n` among `shape`'s cell grids, or None
/// when g's grids would overrun what is left of `budget`; with `fallback`
/// an overrun tries only the estimated grid instead (one layout, so the
/// search always has one).
#[allow(clippy::too_many_arguments)]
fn best_for_subgrid(
    grid: &Grid,
    n: usize,
    g: u32,
    inflation: u32,
    shape: Shapes,
    budget: &mut usize,
    fallback: bool,
    cancel: &AtomicBool,
) -> Option<Candidate> {
    const MAX_CELLS_PER_SIDE: usize = 2048;
    let mean = mean_density(grid);
    let aspect = grid.width_mm / grid.height_mm;
    let per_cell = (inflation as f64 * g as f64).powi(2) * mean;
    let cells = n as f64 / per_cell;
    let cx_est = (cells * aspect).sqrt();
    // Both ends clamped: on a fabric of extreme aspect (1 × 2 000 mm) the
    // estimate for the long side alone passes the cap.
    let lo = ((cx_est * shape.columns.0).floor() as usize).clamp(1, MAX_CELLS_PER_SIDE);
    let hi = ((cx_est * shape.columns.1).ceil() as usize + 1).clamp(lo, MAX_CELLS_PER_SIDE);
    let rows_of = |columns: usize| {
        let r_est = columns as f64 / aspect;
        let r_lo = ((r_est * shape.rows.0).floor() as usize).clamp(1, MAX_CELLS_PER_SIDE);
        let r_hi = ((r_est * shape.rows.1).ceil() as usize).clamp(r_lo, MAX_CELLS_PER_SIDE);
        r_lo..=r_hi
    };
    let work: usize = (lo..=hi)
        .map(|c| rows_of(c).map(|r| c * r).sum::<usize>())
        .sum();
    let (columns_range, single) = if work <= *budget {
        *budget -= work;
        (lo..=hi, false)
    } else if fallback {
        let c = (cx_est.round() as usize).clamp(lo, hi);
        *budget = budget.saturating_sub(c * *rows_of(c).start());
        (c..=c, true)
    } else {
        return None;
    };
    let mut best: Option<Candidate> = None;
    for columns in columns_range {
        let rows_range = if single {
            let r = ((columns as f64 / aspect).round() as usize).clamp(1, MAX_CELLS_PER_SIDE);
            r..=r
        } else {
            rows_of(columns)
        };
        for rows in rows_range {
            if cancel.load(Ordering::Relaxed) {
                return best;
            }
            let layout = StratifiedLayout {
                columns,
                rows,
                subgrid: g,
                inflation,
                adjusted: 0,
            };
            let means = cell_means(grid, columns, rows);
            let t = total(&layout, &means);
            let c = Candidate(
                (t as f64 - n as f64).abs(),
                layout,
                t,
                lost_mass(&layout, &means),
            );
            if best.as_ref().is_none_or(|b| c.better_than(b)) {
                best = Some(c);
            }
        }
    }
    best
}

/// Per-cell changes (row-major, `means` the cells' mean ρ) that take
/// `layout`'s count to exactly `n`;
/// empty when its own count is within 1 % of `n`. Highest averages on the
/// cells' ρ-mass (equal areas, so their mean ρ): each missing point goes
/// to the cell with the largest p / (c + 1), each surplus one leaves the
/// cell with the smallest p / c, c its current count; ties to the lower
/// index, so the result is deterministic.
fn apportion(means: &[f64], layout: &StratifiedLayout, n: usize) -> Vec<i64> {
    use std::cmp::Ordering;
    use std::collections::BinaryHeap;
    let counts: Vec<usize> = means
        .iter()
        .map(|&p| layout.strata_per_side(p).pow(2))
        .collect();
    let have: usize = counts.iter().sum();
    if super::count_is_close(have, n) {
        return Vec::new();
    }
    /// A cell's priority: larger first, then the lower index.
    struct Key(f64, usize);
    impl PartialEq for Key {
        fn eq(&self, o: &Key) -> bool {
            self.cmp(o) == Ordering::Equal
        }
    }
    impl Eq for Key {}
    impl PartialOrd for Key {
        fn partial_cmp(&self, o: &Key) -> Option<Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Key {
        fn cmp(&self, o: &Key) -> Ordering {
            self.0.total_cmp(&o.0).then(o.1.cmp(&self.1))
        }
    }
    let mut change = vec![0i64; counts.len()];
    let count = |k: usize, change: &[i64]| (counts[k] as i64 + change[k]) as f64;
    if have < n {
        let mut heap: BinaryHeap<Key> = (0..counts.len())
            .filter(|&k| means[k] > 0.0)
            .map(|k| Key(means[k] / (count(k, &change) + 1.0), k))
            .collect();
        for _ in have..n {
            // A map with mass has a cell with p > 0 (else EmptyDensity).
            let Some(Key(_, k)) = heap.pop() else { break };
            change[k] += 1;
            heap.push(Key(means[k] / (count(k, &change) + 1.0), k));
        }
    } else {
        let mut heap: BinaryHeap<Key> = (0..counts.len())
            .filter(|&k| counts[k] > 0)
            .map(|k| Key(-means[k] / count(k, &change), k))
            .collect();
        for _ in n..have {
            let Some(Key(_, k)) = heap.pop() else { break };
            change[k] -= 1;
            if count(k, &change) > 0.0 {
                heap.push(Key(-means[k] / count(k, &change), k));
            }
        }
    }
    change
}

/// Draw the jittered points of `layout`, exactly as eq. 3.2 gives them.
pub fn sample(grid: &Grid, layout: &StratifiedLayout, rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
    let means = cell_means(grid, layout.columns, layout.rows);
    draw(grid, layout, &means, &[], rng)
}

/// Draw exactly `n` points of `layout`: eq. 3.2's, with the few points it
/// is off apportioned (`apportion`); the layout comes back with
/// `adjusted` set.
pub fn sample_exactly(
    grid: &Grid,
    layout: &StratifiedLayout,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<[f64; 2]>, StratifiedLayout) {
    let means = cell_means(grid, layout.columns, layout.rows);
    let changes = apportion(&means, layout, n);
    let layout = StratifiedLayout {
        adjusted: changes.iter().sum(),
        ..*layout
    };
    (draw(grid, &layout, &means, &changes, rng), layout)
}

/// The points of `layout` (cell means `means`) with the per-cell `changes`
/// (empty: none). A removed point leaves a stratum chosen at random; an
/// added one is uniform in its cell.
fn draw(
    grid: &Grid,
    layout: &StratifiedLayout,
    means: &[f64],
    changes: &[i64],
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; 2]> {
    let (cw, ch) = (
        grid.width_mm / layout.columns as f64,
        grid.height_mm / layout.rows as f64,
    );
    let extra: i64 = changes.iter().sum();
    let mut pts = Vec::with_capacity((total(layout, means) as i64 + extra).max(0) as usize);
    let mut skip = Vec::new();
    for (k, &p) in means.iter().enumerate() {
        let s = layout.strata_per_side(p);
        let (x0, y0) = (
            (k % layout.columns) as f64 * cw,
            (k / layout.columns) as f64 * ch,
        );
        let change = changes.get(k).copied().unwrap_or(0);
        skip.clear();
        if change < 0 {
            skip.resize(s * s, false);
            let drop = (change.unsigned_abs() as usize).min(s * s);
            for i in rand::seq::index::sample(rng, s * s, drop) {
                skip[i] = true;
            }
        }
        for a in 0..s {
            for b in 0..s {
                if skip.get(a * s + b) == Some(&true) {
                    continue;
                }
                let u = open01(rng);
                let v = open01(rng);
                pts.push([
                    x0 + (b as f64 + u) * cw / s as f64,
                    y0 + (a as f64 + v) * ch / s as f64,
                ]);
            }
        }
        for _ in 0..change.max(0) {
            let u = open01(rng);
            let v = open01(rng);
            pts.push([x0 + u * cw, y0 + v * ch]);
        }
    }
    pts
}

/// Uniform in the open interval (0, 1), so jittered points never sit on a
/// stratum's (or the fabric's) edge.
pub fn open01(rng: &mut ChaCha8Rng) -> f64 {
    (rng.random::<u32>() as f64 + 0.5) / 4_294_967_296.0
}
