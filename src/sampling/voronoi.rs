//! Voronoi cells clipped to the fabric, and their exact ρ-moments.
//!
//! Each site's cell is built on its own, already clipped: the fabric
//! rectangle cut by the perpendicular bisector with every nearby site
//! (half-plane clipping, as in voro++). Neighbours come from a uniform
//! bucket grid, nearest ring first; a site farther than twice the cell's
//! largest vertex distance cannot cut it, which ends the search. No global
//! triangulation is built — spade's bulk load was serial and the largest
//! cost of a Lloyd iteration — so cells are built and integrated in
//! parallel, in bucket order for locality.
//!
//! Each cell's mass, first and second moments under the piecewise-constant
//! pixel density are integrated exactly by Green's theorem: ∫∫ ρ dA = ∮ P dy
//! with P(x, y) = ∫₀^x ρ(t, y) dt taken from the per-row prefix sums, split
//! where the boundary crosses pixel rows and columns; on each piece the
//! integrand is a polynomial of degree ≤ 3, so two-point Gauss–Legendre is exact.
//! Cost: O(cell perimeter in pixels) per cell, independent of how many
//! pixels a cell covers — not O(N × pixels).
//!
//! Because cells are clipped, a centroid lies inside the fabric by
//! construction: nothing is clamped onto the border (thesis §5.1.1).
//!
//! [`cell_moments_by_polygon`] is the independent slow path the fast one is
//! tested against: spade's Delaunay triangulation (with four far ghost
//! sites), cells as polygons of circumcentres, Sutherland–Hodgman clipping.
//!
//! Not a general Voronoi library: it only computes what Lloyd-type
//! iterations need (moments per site).

use super::grid::Grid;
use rayon::prelude::*;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};
use std::sync::atomic::{AtomicBool, Ordering};

/// ρ-moments of one clipped cell, in mm units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Moments {
    /// ∫ρ
    pub m: f64,
    /// ∫xρ, ∫yρ
    pub mx: f64,
    pub my: f64,
    /// ∫x²ρ, ∫y²ρ, ∫xyρ
    pub sxx: f64,
    pub syy: f64,
    pub sxy: f64,
}

impl Moments {
    /// ρ-weighted centroid, if the cell has mass.
    pub fn centroid(&self) -> Option<[f64; 2]> {
        (self.m > 0.0).then(|| [self.mx / self.m, self.my / self.m])
    }

    /// ∫ρ |x − z|² over the cell.
    pub fn energy_at(&self, z: [f64; 2]) -> f64 {
        let e = self.sxx + self.syy - 2.0 * (z[0] * self.mx + z[1] * self.my)
            + (z[0] * z[0] + z[1] * z[1]) * self.m;
        e.max(0.0)
    }

    /// Covariance of the cell's ρ-distribution: (cxx, cyy, cxy).
    pub fn covariance(&self) -> Option<[f64; 3]> {
        let c = self.centroid()?;
        Some([
            (self.sxx / self.m - c[0] * c[0]).max(0.0),
            (self.syy / self.m - c[1] * c[1]).max(0.0),
            self.sxy / self.m - c[0] * c[1],
        ])
    }

    fn add(&mut self, o: &Moments) {
        self.m += o.m;
        self.mx += o.mx;
        self.my += o.my;
        self.sxx += o.sxx;
        self.syy += o.syy;
        self.sxy += o.sxy;
    }

    fn sub(&mut self, o: &Moments) {
        self.m -= o.m;
        self.mx -= o.mx;
        self.my -= o.my;
        self.sxx -= o.sxx;
        self.syy -= o.syy;
        self.sxy -= o.sxy;
    }

    fn scale(&mut self, s: f64) {
        self.m *= s;
        self.mx *= s;
        self.my *= s;
        self.sxx *= s;
        self.syy *= s;
        self.sxy *= s;
    }
}

#[derive(Clone, Copy)]
struct Site {
    pos: Point2<f64>,
    idx: u32,
}

impl HasPosition for Site {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.pos
    }
}

const GHOST: u32 = u32::MAX;

/// Why the tessellation was not built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TessellationError {
    /// Non-finite sites (the only geometry it cannot handle).
    #[error("triangulation failed: {0}")]
    Geometry(String),
    /// The caller's cancellation flag was raised while cells were built.
    #[error("cancelled")]
    Cancelled,
}

type Tri = DelaunayTriangulation<Site>;

/// Delaunay triangulation of the sites plus four ghosts, and the
/// circumcentre of every inner face (indexed by face).
fn triangulate(
    sites: &[[f64; 2]],
    wmm: f64,
    hmm: f64,
) -> Result<(Tri, Vec<[f64; 2]>), TessellationError> {
    let (cx, cy) = (wmm / 2.0, hmm / 2.0);
    // Far enough that no fabric point is nearer to a ghost than to any site.
    let l = 10.0 * wmm.max(hmm);
    let mut verts: Vec<Site> = sites
        .iter()
        .enumerate()
        .map(|(k, p)| Site {
            pos: Point2::new(p[0], p[1]),
            idx: k as u32,
        })
        .collect();
    for (gx, gy) in [(-l, -l), (l, -l), (l, l), (-l, l)] {
        verts.push(Site {
            pos: Point2::new(cx + gx, cy + gy),
            idx: GHOST,
        });
    }
    let tri: DelaunayTriangulation<Site> = DelaunayTriangulation::bulk_load(verts)
        .map_err(|e| TessellationError::Geometry(format!("{e:?}")))?;

    let mut centres = vec![[0.0f64; 2]; tri.num_all_faces()];
    for f in tri.inner_faces() {
        let [a, b, c] = f.positions();
        centres[f.fix().index()] = circumcentre([a.x, a.y], [b.x, b.y], [c.x, c.y]);
    }

    Ok((tri, centres))
}

/// Moments of every site's clipped Voronoi cell. A site that coincides with
/// an earlier one gets an empty cell (zero moments).
///
/// `cancel` is read before every cell: one tessellation is usually
/// milliseconds, but sites crowded into a few buckets (100 000 points on a
/// map whose only ink is one pixel) make each cell gather every site, and
/// the tessellation ran for minutes past a plan's deadline, holding its
/// CPU slot.
pub fn cell_moments(
    grid: &Grid,
    sites: &[[f64; 2]],
    cancel: &AtomicBool,
) -> Result<Vec<Moments>, TessellationError> {
    if let Some(k) = sites
        .iter()
        .position(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(TessellationError::Geometry(format!(
            "site {k} is not finite: {:?}",
            sites[k]
        )));
    }
    let (wmm, hmm) = (grid.width_mm, grid.height_mm);
    let buckets = Buckets::new(sites, wmm, hmm);
    // Cells in bucket order: neighbouring cells read the same buckets, so
    // the lookups stay in cache.
    // Each Voronoi edge is integrated once, by the cell of the lower
    // (sorted) index, and handed to the other cell with the opposite sign
    // (it traverses the edge the other way).
    let mut sorted = vec![(Moments::default(), false); sites.len()];
    let owed: Vec<Vec<(u32, Moments)>> = sorted
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map_init(CellScratch::default, |scratch, (chunk, out)| {
            let mut owed = Vec::new();
            for (k, (m, alive)) in out.iter_mut().enumerate() {
                if cancel.load(Ordering::Relaxed) {
                    break;
                }
                let s = chunk * CHUNK + k;
                if buckets.cell(s, wmm, hmm, scratch) {
                    *m = integrate_cell(grid, s as u32, &scratch.poly, &mut owed);
                    *alive = true;
                }
            }
            owed
        })
        .collect();
    if cancel.load(Ordering::Relaxed) {
        return Err(TessellationError::Cancelled);
    }
    for (t, e) in owed.iter().flatten() {
        // An empty cell (a repeated site) owns nothing: rounding may leave
        // a sliver edge toward it in a neighbour, which that neighbour has
        // already counted as its own boundary.
        let (m, alive) = &mut sorted[*t as usize];
        if *alive {
            m.sub(e);
        }
    }
    let mut out = vec![Moments::default(); sites.len()];
    for ((m, _), &i) in sorted.iter().zip(&buckets.order) {
        out[i as usize] = *m;
    }
    Ok(out)
}

/// Moments of cell `s` from its labelled polygon: border edges and edges
/// toward higher-indexed neighbours are integrated here (the latter also
/// pushed to `owed` for the neighbour); the rest come from the neighbours.
fn integrate_cell(grid: &Grid, s: u32, poly: &[Vtx], owed: &mut Vec<(u32, Moments)>) -> Moments {
    let mut m = Moments::default();
    let mut a = poly[poly.len() - 1];
    for &b in poly {
        if a.next == BORDER {
            integrate_edge(grid, a.p, b.p, &mut m);
        } else if a.next > s {
            let mut e = Moments::default();
            integrate_edge(grid, a.p, b.p, &mut e);
            m.add(&e);
            owed.push((a.next, e));
        }
        a = b;
    }
    m
}

/// A cell vertex and what bounds the cell from it to the next vertex: the
/// bisector with sorted site `next`, or the fabric's border.
#[derive(Clone, Copy, Debug)]
struct Vtx {
    p: [f64; 2],
    next: u32,
}

const BORDER: u32 = u32::MAX;

/// Cells per rayon task: enough to amortise the scheduling.
const CHUNK: usize = 256;

/// The sites sorted into a uniform grid of square buckets (counting sort),
/// about two sites per bucket, with a summed-area table of the counts so
/// that an empty ring of buckets is skipped in O(1).
struct Buckets {
    x0: f64,
    y0: f64,
    side: f64,
    nx: usize,
    ny: usize,
    /// Bucket b holds sorted sites start[b]..start[b + 1] (row-major).
    start: Vec<u32>,
    /// Positions in bucket order, and their original indices.
    pos: Vec<[f64; 2]>,
    order: Vec<u32>,
    /// (nx + 1) × (ny + 1) counts of buckets [0, i) × [0, j).
    sat: Vec<u32>,
}

/// Per-thread buffers of the cell construction.
#[derive(Default)]
struct CellScratch {
    poly: Vec<Vtx>,
    tmp: Vec<Vtx>,
    /// Each vertex's signed distance to the bisector being clipped by.
    sides: Vec<f64>,
    /// Candidate neighbours of one ring: the squared distance as f32 bits
    /// (ordered like the value for non-negative floats) above the sorted
    /// index, so one integer sort orders them by distance.
    cand: Vec<u64>,
}

/// Most buckets per axis (bounds the tables for extreme aspect ratios).
const MAX_BUCKETS_PER_AXIS: f64 = 4096.0;

impl Buckets {
    fn new(sites: &[[f64; 2]], wmm: f64, hmm: f64) -> Buckets {
        // The grid spans the fabric and every site (sites outside the
        // fabric still bound the cells of sites inside).
        let (mut x0, mut y0, mut x1, mut y1) = (0.0f64, 0.0f64, wmm, hmm);
        for p in sites {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        let bw = (x1 - x0).max(f64::MIN_POSITIVE);
        let bh = (y1 - y0).max(f64::MIN_POSITIVE);
        let n = sites.len().max(1) as f64;
        // Two sites per bucket on average: the 3 × 3 block around a site
        // then holds its Voronoi neighbours in the common case.
        let side = (2.0 * bw * bh / n)
            .sqrt()
            .max(bw / MAX_BUCKETS_PER_AXIS)
            .max(bh / MAX_BUCKETS_PER_AXIS);
        let nx = ((bw / side).ceil() as usize).max(1);
        let ny = ((bh / side).ceil() as usize).max(1);
        let bucket_of = |p: &[f64; 2]| -> usize {
            let (i, j) = bucket_coords(p, x0, y0, side, nx, ny);
            j * nx + i
        };
        let mut start = vec![0u32; nx * ny + 1];
        let keys: Vec<u32> = sites.iter().map(|p| bucket_of(p) as u32).collect();
        for &b in &keys {
            start[b as usize + 1] += 1;
        }
        for b in 0..nx * ny {
            start[b + 1] += start[b];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; sites.len()];
        for (k, &b) in keys.iter().enumerate() {
            order[fill[b as usize] as usize] = k as u32;
            fill[b as usize] += 1;
        }
        let pos = order.iter().map(|&k| sites[k as usize]).collect();
        let mut sat = vec![0u32; (nx + 1) * (ny + 1)];
        for j in 0..ny {
            let mut run = 0u32;
            for i in 0..nx {
                let b = j * nx + i;
                run += start[b + 1] - start[b];
                sat[(j + 1) * (nx + 1) + i + 1] = sat[j * (nx + 1) + i + 1] + run;
            }
        }
        Buckets {
            x0,
            y0,
            side,
            nx,
            ny,
            start,
            pos,
            order,
            sat,
        }
    }

    /// Sites in buckets [i0, i1) × [j0, j1).
    fn count(&self, i0: usize, j0: usize, i1: usize, j1: usize) -> u32 {
        let s = |i: usize, j: usize| self.sat[j * (self.nx + 1) + i];
        s(i1, j1) + s(i0, j0) - s(i0, j1) - s(i1, j0)
    }

    /// The clipped cell of sorted site `s` into `scratch.poly` (absolute
    /// coordinates, in the orientation of the fabric rectangle as listed
    /// here). False when the cell is empty.
    ///
    /// Half-plane clipping (as in voro++): start from the fabric rectangle
    /// and cut by the bisector with each nearby site, nearest ring of
    /// buckets first and nearest site first within a ring. A site farther
    /// than twice the cell's largest vertex distance cannot cut it, so the
    /// search stops once every unvisited bucket lies beyond that radius.
    fn cell(&self, s: usize, wmm: f64, hmm: f64, scratch: &mut CellScratch) -> bool {
        let p = self.pos[s];
        let poly = &mut scratch.poly;
        poly.clear();
        // Listed so that the cells' orientation gives positive moments.
        for p in [[0.0, 0.0], [wmm, 0.0], [wmm, hmm], [0.0, hmm]] {
            poly.push(Vtx { p, next: BORDER });
        }
        let mut r2 = radius2(poly, p);
        let (ci, cj) = bucket_coords(&p, self.x0, self.y0, self.side, self.nx, self.ny);
        let me = self.order[s];
        // Rings of Chebyshev distance 0 and 1 are visited together.
        let mut ring = 1usize;
        let mut lo = 0usize;
        loop {
            let (i0, j0) = (ci.saturating_sub(ring), cj.saturating_sub(ring));
            let (i1, j1) = ((ci + ring + 1).min(self.nx), (cj + ring + 1).min(self.ny));
            let inner = if lo == 0 {
                0
            } else {
                let (a0, b0) = (ci.saturating_sub(lo - 1), cj.saturating_sub(lo - 1));
                let (a1, b1) = ((ci + lo).min(self.nx), (cj + lo).min(self.ny));
                self.count(a0, b0, a1, b1)
            };
            if self.count(i0, j0, i1, j1) > inner {
                scratch.cand.clear();
                for j in j0..j1 {
                    let dj = j.abs_diff(cj);
                    for i in i0..i1 {
                        if dj.max(i.abs_diff(ci)) < lo {
                            continue;
                        }
                        let b = j * self.nx + i;
                        for t in self.start[b]..self.start[b + 1] {
                            let q = self.pos[t as usize];
                            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                            if t as usize != s && d2 < 4.0 * r2 {
                                let key = u64::from((d2 as f32).to_bits()) << 32;
                                scratch.cand.push(key | u64::from(t));
                            }
                        }
                    }
                }
                scratch.cand.sort_unstable();
                for &key in &scratch.cand {
                    // The f32 key only orders; the exact distance decides.
                    if f64::from(f32::from_bits((key >> 32) as u32)) > 4.0 * r2 * (1.0 + 1e-6) {
                        break;
                    }
                    let t = key as u32;
                    let q = self.pos[t as usize];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                    if d2 >= 4.0 * r2 {
                        continue;
                    }
                    if d2 == 0.0 {
                        // Coincident sites: the earlier one keeps the cell.
                        if self.order[t as usize] < me {
                            poly.clear();
                            return false;
                        }
                        continue;
                    }
                    if let Some(r2_cut) =
                        clip_bisector(poly, &mut scratch.tmp, &mut scratch.sides, p, q, t)
                    {
                        if poly.len() < 3 {
                            poly.clear();
                            return false;
                        }
                        r2 = r2_cut;
                    }
                }
            }
            // Unvisited sites lie outside the visited block; its sides at
            // the edge of the grid have nothing beyond them.
            let mut gap = f64::INFINITY;
            if i0 > 0 {
                gap = gap.min(p[0] - (self.x0 + i0 as f64 * self.side));
            }
            if j0 > 0 {
                gap = gap.min(p[1] - (self.y0 + j0 as f64 * self.side));
            }
            if i1 < self.nx {
                gap = gap.min(self.x0 + i1 as f64 * self.side - p[0]);
            }
            if j1 < self.ny {
                gap = gap.min(self.y0 + j1 as f64 * self.side - p[1]);
            }
            if gap.is_infinite() || gap * gap >= 4.0 * r2 {
                return poly.len() >= 3;
            }
            ring += 1;
            lo = ring;
        }
    }
}

/// Column and row of the bucket holding `p` (sites on the far edges go to
/// the last bucket).
fn bucket_coords(
    p: &[f64; 2],
    x0: f64,
    y0: f64,
    side: f64,
    nx: usize,
    ny: usize,
) -> (usize, usize) {
    let i = (((p[0] - x0) / side) as usize).min(nx - 1);
    let j = (((p[1] - y0) / side) as usize).min(ny - 1);
    (i, j)
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Largest squared distance from `p` to a vertex of `poly`.
fn radius2(poly: &[Vtx], p: [f64; 2]) -> f64 {
    // A plain comparison (the vertices are finite), not f64::max's NaN rules.
    let mut r2 = 0.0;
    for v in poly {
        let d = dist2(v.p, p);
        if d > r2 {
            r2 = d;
        }
    }
    r2
}

/// Keep the part of convex `poly` nearer to `p` than to `q` (sorted site
/// `t`). Returns the largest squared distance from `p` to a vertex of the
/// cut polygon, or None when nothing was cut.
///
/// One pass decides: each vertex's side of the bisector is computed once
/// (into `sides`), and the new radius comes out of the rebuild, so a
/// rejected candidate costs one dot product per vertex and a cut no more
/// than one walk.
fn clip_bisector(
    poly: &mut Vec<Vtx>,
    tmp: &mut Vec<Vtx>,
    sides: &mut Vec<f64>,
    p: [f64; 2],
    q: [f64; 2],
    t: u32,
) -> Option<f64> {
    // Inside when (v − p)·u ≤ |u|²/2 with u = q − p, i.e. v·u ≤ p·u + |u|²/2.
    let u = [q[0] - p[0], q[1] - p[1]];
    let k = p[0] * u[0] + p[1] * u[1] + 0.5 * (u[0] * u[0] + u[1] * u[1]);
    sides.clear();
    let mut outside = false;
    for v in poly.iter() {
        let s = v.p[0] * u[0] + v.p[1] * u[1] - k;
        outside |= s > 0.0;
        sides.push(s);
    }
    if !outside {
        return None;
    }
    tmp.clear();
    let mut r2 = 0.0f64;
    let mut keep = |tmp: &mut Vec<Vtx>, v: Vtx| {
        // As in `radius2`.
        let d = dist2(v.p, p);
        if d > r2 {
            r2 = d;
        }
        tmp.push(v);
    };
    let last = poly.len() - 1;
    let (mut a, mut sa) = (poly[last], sides[last]);
    for (&b, &sb) in poly.iter().zip(sides.iter()) {
        if (sa <= 0.0) != (sb <= 0.0) {
            let f = sa / (sa - sb);
            let v = Vtx {
                p: [
                    a.p[0] + f * (b.p[0] - a.p[0]),
                    a.p[1] + f * (b.p[1] - a.p[1]),
                ],
                // Leaving the half-plane, the boundary follows the new
                // bisector; entering it, the old edge toward b.
                next: if sa <= 0.0 { t } else { a.next },
            };
            keep(tmp, v);
        }
        if sb <= 0.0 {
            keep(tmp, b);
        }
        (a, sa) = (b, sb);
    }
    std::mem::swap(poly, tmp);
    Some(r2)
}

/// Moments of every site's clipped cell computed cell by cell (polygon of
/// circumcentres, Sutherland–Hodgman, Green): the slow, obviously-correct
/// path the edge-based [`cell_moments`] is tested against.
pub fn cell_moments_by_polygon(
    grid: &Grid,
    sites: &[[f64; 2]],
) -> Result<Vec<Moments>, TessellationError> {
    let (wmm, hmm) = (grid.width_mm, grid.height_mm);
    let (tri, centres) = triangulate(sites, wmm, hmm)?;
    let mut out = vec![Moments::default(); sites.len()];
    let (mut poly, mut tmp) = (Vec::new(), Vec::new());
    for v in tri.vertices() {
        let idx = v.data().idx;
        if idx == GHOST {
            continue;
        }
        poly.clear();
        for e in v.out_edges() {
            if let Some(f) = e.face().as_inner() {
                poly.push(centres[f.fix().index()]);
            }
        }
        clip_to_rect(&mut poly, &mut tmp, wmm, hmm);
        out[idx as usize] = integrate_polygon(grid, &poly);
    }
    Ok(out)
}

fn circumcentre(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> [f64; 2] {
    // Relative to a, for precision.
    let (bx, by) = (b[0] - a[0], b[1] - a[1]);
    let (cx, cy) = (c[0] - a[0], c[1] - a[1]);
    let d = 2.0 * (bx * cy - by * cx);
    let b2 = bx * bx + by * by;
    let c2 = cx * cx + cy * cy;
    if d == 0.0 {
        // Degenerate (collinear) triangle: spade never yields one as an
        // inner face, but stay finite.
        return [a[0] + (bx + cx) / 3.0, a[1] + (by + cy) / 3.0];
    }
    [
        a[0] + (cy * b2 - by * c2) / d,
        a[1] + (bx * c2 - cx * b2) / d,
    ]
}

/// Clip a convex polygon to [0, w] × [0, h] in place (Sutherland–Hodgman).
pub fn clip_to_rect(poly: &mut Vec<[f64; 2]>, tmp: &mut Vec<[f64; 2]>, w: f64, h: f64) {
    // (axis, bound, keep when coordinate >= bound?)
    for (axis, bound, keep_ge) in [(0, 0.0, true), (0, w, false), (1, 0.0, true), (1, h, false)] {
        if poly.is_empty() {
            return;
        }
        tmp.clear();
        let inside = |p: &[f64; 2]| {
            if keep_ge {
                p[axis] >= bound
            } else {
                p[axis] <= bound
            }
        };
        let n = poly.len();
        for k in 0..n {
            let a = poly[k];
            let b = poly[(k + 1) % n];
            let (ia, ib) = (inside(&a), inside(&b));
            if ia {
                tmp.push(a);
            }
            if ia != ib {
                let t = (bound - a[axis]) / (b[axis] - a[axis]);
                let mut p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                p[axis] = bound;
                tmp.push(p);
            }
        }
        std::mem::swap(poly, tmp);
    }
}

/// Exact ρ-moments of a polygon inside the grid's rectangle.
pub fn integrate_polygon(grid: &Grid, poly: &[[f64; 2]]) -> Moments {
    let n = poly.len();
    let mut m = Moments::default();
    if n < 3 {
        return m;
    }
    let mut area2 = 0.0;
    for k in 0..n {
        let a = poly[k];
        let b = poly[(k + 1) % n];
        area2 += a[0] * b[1] - b[0] * a[1];
        integrate_edge(grid, a, b, &mut m);
    }
    if area2 < 0.0 {
        m.scale(-1.0);
    }
    m
}

/// ⌊x⌋ without a libm call (the baseline x86-64 target has no `roundsd`).
#[inline]
fn floor_i(x: f64) -> i64 {
    let t = x as i64;
    t - i64::from((t as f64) > x)
}

/// ⌈x⌉, likewise.
#[inline]
fn ceil_i(x: f64) -> i64 {
    let t = x as i64;
    t + i64::from((t as f64) < x)
}

/// ∮ over one edge of (P, Q, R, yP, y²P, yQ) dy, split at pixel lines.
///
/// The edge is walked from line crossing to line crossing; the pixel of
/// each piece follows from the walk (no per-piece division or rounding).
fn integrate_edge(grid: &Grid, a: [f64; 2], b: [f64; 2], acc: &mut Moments) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    // dy = 0 along the whole edge, or x = 0 where P, Q and R vanish (the
    // fabric's top, bottom and left sides): no contribution.
    if dy == 0.0 || (a[0] == 0.0 && b[0] == 0.0) {
        return;
    }
    let (pw, ph) = (grid.px_w, grid.px_h);
    let (u, v) = (a[0] / pw, a[1] / ph);
    let (idx, idy) = (1.0 / dx, 1.0 / dy);
    // Next column / row line crossed (index), the step along the edge, and
    // the current pixel column / row (unclamped).
    let (mut kc, cstep, mut col) = if dx > 0.0 {
        let k = floor_i(u) + 1;
        (k, 1, k - 1)
    } else if dx < 0.0 {
        let k = ceil_i(u) - 1;
        (k, -1, k)
    } else {
        (0, 0, floor_i(u))
    };
    let (mut kr, rstep, mut row) = if dy > 0.0 {
        let k = floor_i(v) + 1;
        (k, 1, k - 1)
    } else {
        let k = ceil_i(v) - 1;
        (k, -1, k)
    };
    let mut tc = if cstep == 0 {
        f64::INFINITY
    } else {
        (kc as f64 * pw - a[0]) * idx
    };
    let mut tr = (kr as f64 * ph - a[1]) * idy;
    let (wmax, hmax) = (grid.w as i64 - 1, grid.h as i64 - 1);
    let mut ta = 0.0;
    let mut part = Moments::default();
    while ta < 1.0 {
        let tb = tc.min(tr).min(1.0);
        if tb > ta {
            let i = col.clamp(0, wmax) as usize;
            let j = row.clamp(0, hmax) as usize;
            gauss_piece(grid, i, j, a, dx, dy, ta, tb, &mut part);
            ta = tb;
        }
        if tc <= tb {
            kc += cstep;
            col += cstep;
            tc = (kc as f64 * pw - a[0]) * idx;
        }
        if tr <= tb {
            kr += rstep;
            row += rstep;
            tr = (kr as f64 * ph - a[1]) * idy;
        }
    }
    acc.add(&part);
}

/// The piece t ∈ [ta, tb] of the edge a + t·(dx, dy), inside pixel (i, j):
/// the integrands are polynomials of degree ≤ 3 in t, so two-point
/// Gauss–Legendre is exact.
#[allow(clippy::too_many_arguments)]
#[inline]
fn gauss_piece(
    grid: &Grid,
    i: usize,
    j: usize,
    a: [f64; 2],
    dx: f64,
    dy: f64,
    ta: f64,
    tb: f64,
    acc: &mut Moments,
) {
    // 1 / (2√3): the nodes are the midpoint ± half-length / √3.
    const NODE: f64 = 0.288_675_134_594_812_9;
    let [c, d, e, r] = grid.rows[j * (grid.w + 1) + i];
    let xi = i as f64 * grid.px_w;
    let (xi2, xi3) = (xi * xi, xi * xi * xi);
    let len = tb - ta;
    let tm = 0.5 * (ta + tb);
    let w = 0.5 * dy * len;
    for t in [tm - NODE * len, tm + NODE * len] {
        let x = a[0] + t * dx;
        let y = a[1] + t * dy;
        let p = c + r * (x - xi);
        let q = d + r * (x * x - xi2) * 0.5;
        let s = e + r * (x * x * x - xi3) * (1.0 / 3.0);
        let (wp, wq) = (w * p, w * q);
        acc.m += wp;
        acc.mx += wq;
        acc.my += wp * y;
        acc.sxx += w * s;
        acc.syy += wp * y * y;
        acc.sxy += wq * y;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    #[test]
    fn square_on_uniform_density_has_analytic_moments() {
        // ρ = 0.5 on 10×10 mm of 7×3 pixels; square [1, 4] × [2, 6].
        let g = Grid::from_values(7, 3, 10.0, 10.0, vec![0.5; 21]);
        let poly = [[1.0, 2.0], [4.0, 2.0], [4.0, 6.0], [1.0, 6.0]];
        let m = integrate_polygon(&g, &poly);
        assert!(close(m.m, 0.5 * 12.0, 1e-12), "{m:?}");
        let c = m.centroid().unwrap();
        assert!(close(c[0], 2.5, 1e-12) && close(c[1], 4.0, 1e-12), "{c:?}");
        // ∫(x − 2.5)² over [1,4] = 3³/12 · 4 (height) · ρ.
        let cov = m.covariance().unwrap();
        assert!(close(cov[0], 9.0 / 12.0, 1e-10), "{cov:?}");
        assert!(close(cov[1], 16.0 / 12.0, 1e-10));
        assert!(cov[2].abs() < 1e-10);
        // Clockwise order gives the same result.
        let rev: Vec<_> = poly.iter().rev().copied().collect();
        assert!(close(integrate_polygon(&g, &rev).m, m.m, 1e-12));
    }

    #[test]
    fn triangle_on_step_density_matches_hand_integral() {
        // Left half ρ = 1, right half ρ = 0 on a 2×1 grid of 2 mm × 1 mm.
        let g = Grid::from_values(2, 1, 2.0, 1.0, vec![1.0, 0.0]);
        // Triangle (0,0), (2,0), (0,1): the part with x < 1 has area
        // 1·1 − ½·1·½ = 0.75, minus nothing else: ∫ρ = 0.75.
        let m = integrate_polygon(&g, &[[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]]);
        assert!(close(m.m, 0.75, 1e-12), "{m:?}");
        // ∫x over the trapezoid {0<x<1, 0<y<1−x/2}: ∫₀¹ x(1 − x/2) dx = 1/2 − 1/6.
        assert!(close(m.mx, 1.0 / 3.0, 1e-12), "{m:?}");
        // ∫y: ∫₀¹ (1 − x/2)²/2 dx = (1/2)(1 − 1/2 + 1/12) = 7/24.
        assert!(close(m.my, 7.0 / 24.0, 1e-12), "{m:?}");
    }

    fn assert_same_moments(fast: &[Moments], slow: &[Moments], what: &str) {
        assert_eq!(fast.len(), slow.len());
        for (k, (a, b)) in fast.iter().zip(slow).enumerate() {
            for (x, y) in [
                (a.m, b.m),
                (a.mx, b.mx),
                (a.my, b.my),
                (a.sxx, b.sxx),
                (a.syy, b.syy),
                (a.sxy, b.sxy),
            ] {
                assert!(
                    (x - y).abs() <= 1e-9 * (1.0 + y.abs()) * 1e3,
                    "{what}, site {k}: {a:?} vs {b:?}"
                );
            }
        }
    }

    /// Quasi-random points (golden-ratio sequence) in [x0, x0 + w) × [y0, y0 + h).
    /// A density of values ((k·mul) mod modulus)/(modulus − 1) per pixel k:
    /// uneven, reproducible, covering [0, 1].
    fn patterned_grid(nx: usize, ny: usize, w: f64, h: f64, mul: usize, modulus: usize) -> Grid {
        let rho = (0..nx * ny)
            .map(|k| ((k * mul) % modulus) as f64 / (modulus - 1) as f64)
            .collect();
        Grid::from_values(nx, ny, w, h, rho)
    }

    fn spread(n: usize, x0: f64, y0: f64, w: f64, h: f64) -> Vec<[f64; 2]> {
        (1..=n)
            .map(|k| {
                let t = k as f64;
                [
                    x0 + (t * 0.618_033_988_7).fract() * w,
                    y0 + (t * 0.754_877_666_2).fract() * h,
                ]
            })
            .collect()
    }

    #[test]
    fn a_raised_cancel_flag_stops_the_tessellation() {
        let g = patterned_grid(37, 23, 70.0, 40.0, 53, 97);
        let sites = spread(399, 0.0, 0.0, 70.0, 40.0);
        assert_eq!(
            cell_moments(&g, &sites, &AtomicBool::new(true)).unwrap_err(),
            TessellationError::Cancelled
        );
        // And through the sampler's energy, as a plan's deadline raises it.
        assert!(matches!(
            super::super::cvt::energy(&g, &sites, &AtomicBool::new(true)),
            Err(crate::sampling::SampleError::Cancelled)
        ));
    }

    #[test]
    fn half_plane_cells_equal_delaunay_cells() {
        let g = patterned_grid(37, 23, 70.0, 40.0, 53, 97);
        // Spread evenly; crowded in one corner (the bucket search must walk
        // many empty rings for the cells that reach the far sides); two
        // clusters far apart; a lone site; a few sites in a thin strip.
        let mut two = spread(150, 1.0, 1.0, 6.0, 5.0);
        two.extend(spread(150, 60.0, 30.0, 8.0, 9.0));
        let layouts = [
            ("spread", spread(399, 0.0, 0.0, 70.0, 40.0)),
            ("corner", spread(300, 0.5, 0.5, 3.0, 2.0)),
            ("two clusters", two),
            ("lone", vec![[12.5, 33.0]]),
            ("strip", spread(40, 0.2, 20.0, 69.5, 0.01)),
        ];
        for (what, sites) in &layouts {
            let fast = cell_moments(&g, sites, &AtomicBool::new(false)).unwrap();
            let slow = cell_moments_by_polygon(&g, sites).unwrap();
            assert_same_moments(&fast, &slow, what);
            let total: f64 = fast.iter().map(|m| m.m).sum();
            assert!(close(total, g.total_mass(), 1e-9), "{what}: {total}");
        }
    }

    #[test]
    fn a_repeated_site_gets_an_empty_cell_and_bad_sites_are_errors() {
        let g = Grid::from_values(4, 4, 10.0, 10.0, vec![0.7; 16]);
        let a = [2.0, 3.0];
        let b = [7.0, 6.5];
        let once = cell_moments(&g, &[a, b], &AtomicBool::new(false)).unwrap();
        let twice = cell_moments(&g, &[a, b, a], &AtomicBool::new(false)).unwrap();
        assert_same_moments(&twice[..2], &once, "repeated");
        assert_eq!(twice[2], Moments::default());
        assert!(close(once[0].m + once[1].m, g.total_mass(), 1e-12));
        assert!(cell_moments(&g, &[a, [f64::NAN, 1.0]], &AtomicBool::new(false)).is_err());
        assert!(cell_moments(&g, &[[f64::INFINITY, 1.0], b], &AtomicBool::new(false)).is_err());
    }

    #[test]
    fn cells_tile_the_fabric() {
        // Whatever the sites, the clipped cells partition the fabric: their
        // masses sum to the total, and every centroid is inside.
        let g = patterned_grid(40, 30, 80.0, 50.0, 37, 101);
        // k = 1..=299: the sequence's k = 0 would sit on the corner.
        let sites = spread(299, 0.0, 0.0, 80.0, 50.0);
        let ms = cell_moments(&g, &sites, &AtomicBool::new(false)).unwrap();
        let total: f64 = ms.iter().map(|m| m.m).sum();
        assert!(
            close(total, g.total_mass(), 1e-9),
            "{total} vs {}",
            g.total_mass()
        );
        for m in &ms {
            if let Some(c) = m.centroid() {
                assert!(c[0] > 0.0 && c[0] < 80.0 && c[1] > 0.0 && c[1] < 50.0);
            }
        }
    }
}
