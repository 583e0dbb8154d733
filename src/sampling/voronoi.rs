//! Voronoi cells clipped to the fabric, and their exact ρ-moments.
//!
//! The sites are triangulated with spade (plus four far "ghost" sites, so
//! every real cell is a bounded polygon), each cell is the polygon of the
//! circumcentres around its site, clipped to the fabric rectangle
//! (Sutherland–Hodgman), and its mass, first and second moments under the
//! piecewise-constant pixel density are integrated exactly by Green's
//! theorem: ∫∫ ρ dA = ∮ P dy with P(x, y) = ∫₀^x ρ(t, y) dt taken from the
//! per-row prefix sums, split where the boundary crosses pixel rows and
//! columns; on each piece the integrand is a polynomial of degree ≤ 3, so
//! Simpson's rule is exact. Cost: O(cell perimeter in pixels) per cell,
//! independent of how many pixels a cell covers — not O(N × pixels).
//!
//! Because cells are clipped, a centroid lies inside the fabric by
//! construction: nothing is clamped onto the border (thesis §5.1.1).
//!
//! Not a general Voronoi library: it only computes what Lloyd-type
//! iterations need (moments per site), for sites strictly inside the fabric.

use super::grid::Grid;
use rayon::prelude::*;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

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

/// Why the tessellation could not be built (only for non-finite sites).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("triangulation failed: {0}")]
pub struct TessellationError(pub String);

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
    let tri: DelaunayTriangulation<Site> =
        DelaunayTriangulation::bulk_load(verts).map_err(|e| TessellationError(format!("{e:?}")))?;

    let mut centres = vec![[0.0f64; 2]; tri.num_all_faces()];
    for f in tri.inner_faces() {
        let [a, b, c] = f.positions();
        centres[f.fix().index()] = circumcentre([a.x, a.y], [b.x, b.y], [c.x, c.y]);
    }

    Ok((tri, centres))
}

/// Moments of every site's clipped Voronoi cell. A site that coincides with
/// an earlier one gets an empty cell (zero moments).
pub fn cell_moments(grid: &Grid, sites: &[[f64; 2]]) -> Result<Vec<Moments>, TessellationError> {
    let (wmm, hmm) = (grid.width_mm, grid.height_mm);
    let (tri, centres) = triangulate(sites, wmm, hmm)?;
    // Each Voronoi edge is integrated once, added to the cell on its left
    // and subtracted from the cell on its right (they traverse it in
    // opposite directions). Of the fabric's border only the right side
    // x = W contributes: the integrands vanish at x = 0 and dy = 0 on the
    // top and bottom.
    let edges: Vec<_> = tri.fixed_undirected_edges().collect();
    let per_edge: Vec<(u32, u32, Moments, [f64; 2])> = edges
        .par_iter()
        .filter_map(|&ue| {
            let d = tri.directed_edge(ue.as_directed());
            let (i, j) = (d.from().data().idx, d.to().data().idx);
            if i == GHOST && j == GHOST {
                return None;
            }
            let left = d.face().as_inner()?;
            let right = d.rev().face().as_inner()?;
            // Cell i is traversed counter-clockwise: from the circumcentre
            // of the face right of i→j to the one left of it.
            let a = centres[right.fix().index()];
            let b = centres[left.fix().index()];
            let (a, b, on_right) = clip_segment(a, b, wmm, hmm)?;
            let mut m = Moments::default();
            integrate_edge(grid, a, b, &mut m);
            Some((i, j, m, on_right))
        })
        .collect();
    let mut out = vec![Moments::default(); sites.len()];
    let mut cuts: Vec<f64> = vec![0.0, hmm];
    for (i, j, m, on_right) in &per_edge {
        if *i != GHOST {
            out[*i as usize].add(m);
        }
        if *j != GHOST {
            out[*j as usize].sub(m);
        }
        cuts.extend(on_right.iter().filter(|y| y.is_finite()));
    }
    cuts.sort_by(f64::total_cmp);
    for w in cuts.windows(2) {
        let (ya, yb) = (w[0], w[1]);
        if yb <= ya {
            continue;
        }
        let probe = Point2::new(wmm, 0.5 * (ya + yb));
        if let Some(v) = tri.nearest_neighbor(probe)
            && v.data().idx != GHOST
        {
            let mut m = Moments::default();
            integrate_right_border(grid, ya, yb, &mut m);
            out[v.data().idx as usize].add(&m);
        }
    }
    Ok(out)
}

/// Clip segment ab to [0, w] × [0, h] (Liang–Barsky). Returns the clipped
/// segment and the y of any end that was cut at x = w (NaN otherwise).
fn clip_segment(
    a: [f64; 2],
    b: [f64; 2],
    w: f64,
    h: f64,
) -> Option<([f64; 2], [f64; 2], [f64; 2])> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let (mut cut0, mut cut1) = (false, false);
    // (p, q, is the x = w side)
    for (p, q, right) in [
        (-dx, a[0], false),
        (dx, w - a[0], true),
        (-dy, a[1], false),
        (dy, h - a[1], false),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
            continue;
        }
        let r = q / p;
        if p < 0.0 {
            if r > t1 {
                return None;
            }
            if r > t0 {
                t0 = r;
                cut0 = right;
            }
        } else {
            if r < t0 {
                return None;
            }
            if r < t1 {
                t1 = r;
                cut1 = right;
            }
        }
    }
    if t1 <= t0 {
        return None;
    }
    let mut pa = [a[0] + t0 * dx, a[1] + t0 * dy];
    let mut pb = [a[0] + t1 * dx, a[1] + t1 * dy];
    for (p, cut) in [(&mut pa, cut0), (&mut pb, cut1)] {
        p[0] = p[0].clamp(0.0, w);
        p[1] = p[1].clamp(0.0, h);
        if cut {
            p[0] = w;
        }
    }
    let ys = [
        if cut0 { pa[1] } else { f64::NAN },
        if cut1 { pb[1] } else { f64::NAN },
    ];
    Some((pa, pb, ys))
}

/// ∫ over x = W, y from ya up to yb, of (P, Q, R, yP, y²P, yQ) dy: row
/// totals are constant within a pixel row, so each row piece is exact.
fn integrate_right_border(grid: &Grid, ya: f64, yb: f64, acc: &mut Moments) {
    let ph = grid.px_h;
    let j0 = ((ya / ph).floor().max(0.0) as usize).min(grid.h - 1);
    let j1 = ((yb / ph).ceil().max(1.0) as usize).min(grid.h);
    for j in j0..j1 {
        let lo = ya.max(j as f64 * ph);
        let hi = yb.min((j + 1) as f64 * ph);
        if hi <= lo {
            continue;
        }
        let [c, d, e, _] = grid.rows[j * (grid.w + 1) + grid.w];
        let l = hi - lo;
        let y1 = (hi * hi - lo * lo) / 2.0;
        let y2 = (hi * hi * hi - lo * lo * lo) / 3.0;
        acc.m += c * l;
        acc.mx += d * l;
        acc.my += c * y1;
        acc.sxx += e * l;
        acc.syy += c * y2;
        acc.sxy += d * y1;
    }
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

/// ∮ over one edge of (P, Q, R, yP, y²P, yQ) dy, split at pixel lines.
fn integrate_edge(grid: &Grid, a: [f64; 2], b: [f64; 2], acc: &mut Moments) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    if dy == 0.0 {
        return; // dy = 0 along the whole edge: no contribution.
    }
    let (pw, ph) = (grid.px_w, grid.px_h);
    // Next crossing of a column line / row line, as a parameter t ∈ (0, 1].
    let col_next = |k: i64| -> f64 { (k as f64 * pw - a[0]) / dx };
    let row_next = |k: i64| -> f64 { (k as f64 * ph - a[1]) / dy };
    let (mut ci, cstep) = if dx > 0.0 {
        ((a[0] / pw).floor() as i64 + 1, 1)
    } else if dx < 0.0 {
        ((a[0] / pw).ceil() as i64 - 1, -1)
    } else {
        (0, 0)
    };
    let (mut rj, rstep) = if dy > 0.0 {
        ((a[1] / ph).floor() as i64 + 1, 1)
    } else {
        ((a[1] / ph).ceil() as i64 - 1, -1)
    };
    let mut tc = if cstep == 0 {
        f64::INFINITY
    } else {
        col_next(ci)
    };
    let mut tr = row_next(rj);
    let mut ta = 0.0;
    let mut part = Moments::default();
    while ta < 1.0 {
        let tb = tc.min(tr).min(1.0);
        if tb > ta {
            simpson_piece(grid, a, dx, dy, ta, tb, &mut part);
            ta = tb;
        }
        if tc <= tb {
            ci += cstep;
            tc = col_next(ci);
        }
        if tr <= tb {
            rj += rstep;
            tr = row_next(rj);
        }
    }
    acc.add(&part);
}

#[inline]
fn simpson_piece(grid: &Grid, a: [f64; 2], dx: f64, dy: f64, ta: f64, tb: f64, acc: &mut Moments) {
    let tm = 0.5 * (ta + tb);
    let xm = a[0] + tm * dx;
    let ym = a[1] + tm * dy;
    let i = ((xm / grid.px_w).floor().max(0.0) as usize).min(grid.w - 1);
    let j = ((ym / grid.px_h).floor().max(0.0) as usize).min(grid.h - 1);
    let [c, d, e, r] = grid.rows[j * (grid.w + 1) + i];
    let xi = i as f64 * grid.px_w;
    let (xi2, xi3) = (xi * xi, xi * xi * xi);
    let w = dy * (tb - ta) / 6.0;
    let mut eval = |t: f64, k: f64| {
        let x = a[0] + t * dx;
        let y = a[1] + t * dy;
        let p = c + r * (x - xi);
        let q = d + r * (x * x - xi2) * 0.5;
        let s = e + r * (x * x * x - xi3) / 3.0;
        let wk = w * k;
        acc.m += wk * p;
        acc.mx += wk * q;
        acc.my += wk * y * p;
        acc.sxx += wk * s;
        acc.syy += wk * y * y * p;
        acc.sxy += wk * y * q;
    };
    eval(ta, 1.0);
    eval(tm, 4.0);
    eval(tb, 1.0);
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

    #[test]
    fn edge_based_moments_equal_cell_by_cell_polygons() {
        let rho: Vec<f64> = (0..37 * 23)
            .map(|k| ((k * 53) % 97) as f64 / 96.0)
            .collect();
        let g = Grid::from_values(37, 23, 70.0, 40.0, rho);
        let sites: Vec<[f64; 2]> = (1..400)
            .map(|k| {
                let t = k as f64;
                [
                    (t * 0.618_033_988_7).fract() * 70.0,
                    (t * 0.754_877_666_2).fract() * 40.0,
                ]
            })
            .collect();
        let fast = cell_moments(&g, &sites).unwrap();
        let slow = cell_moments_by_polygon(&g, &sites).unwrap();
        for (k, (a, b)) in fast.iter().zip(&slow).enumerate() {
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
                    "site {k}: {a:?} vs {b:?}"
                );
            }
        }
    }

    #[test]
    fn cells_tile_the_fabric() {
        // Whatever the sites, the clipped cells partition the fabric: their
        // masses sum to the total, and every centroid is inside.
        let rho: Vec<f64> = (0..40 * 30)
            .map(|k| ((k * 37) % 101) as f64 / 100.0)
            .collect();
        let g = Grid::from_values(40, 30, 80.0, 50.0, rho);
        let sites: Vec<[f64; 2]> = (0..300)
            .map(|k| {
                let t = k as f64;
                [
                    (t * 0.618_033_988_7).fract() * 80.0,
                    (t * 0.754_877_666_2).fract() * 50.0,
                ]
            })
            .filter(|p| p[0] > 0.0 && p[1] > 0.0)
            .collect();
        let ms = cell_moments(&g, &sites).unwrap();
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
