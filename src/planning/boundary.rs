//! No-go boundaries (thesis §3.1.8): polylines in mm that no stitch may
//! cross, with exact segment tests.
//!
//! Crossing is decided with Shewchuk's adaptive `orient2d` (`robust`), so
//! the answer is exact for f64 input. A stitch that merely touches a
//! boundary (an endpoint on it, or collinear overlap) counts as crossing:
//! the thread would lie on the line, which is what the user forbade. Only a
//! trimmed jump may pass over a boundary; the walk does that, not this
//! module. Segments are indexed in a uniform grid so a query touches only
//! nearby segments. This module does not decide regions or plan anything.

use robust::{Coord, orient2d};

/// Most boundary segments accepted (all polylines together).
pub const MAX_SEGMENTS: usize = 100_000;
/// Most polylines accepted.
pub const MAX_POLYLINES: usize = 10_000;
/// Most segment pairs the self-intersection check visits (≈ 0.1–0.3 s).
/// Outlines, even of 100 000 short segments, need a few per segment; only
/// long segments packed side by side (a zig-zag of 100 000 strokes across
/// the fabric, 10 minutes before this bound) come near it, and those are
/// refused instead of occupying a CPU slot past any deadline.
pub const MAX_PAIR_VISITS: u64 = 20_000_000;
/// Largest |coordinate| of a boundary point (mm): a kilometre, far past any
/// hoop, and small enough that the crossing tests cannot overflow.
pub const MAX_COORDINATE_MM: f64 = 1e6;

/// A boundary that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundaryError {
    #[error("boundaries[{polyline}]: has {points} point(s); a polyline needs at least 2")]
    TooFewPoints { polyline: usize, points: usize },
    #[error("boundaries[{polyline}][{point}]: coordinate {value} is not finite")]
    NotFinite {
        polyline: usize,
        point: usize,
        value: f64,
    },
    #[error(
        "boundaries[{polyline}][{point}]: coordinate {value} mm is outside ±{MAX_COORDINATE_MM} mm"
    )]
    OutOfRange {
        polyline: usize,
        point: usize,
        value: f64,
    },
    #[error(
        "boundaries[{polyline}]: segments {a} and {b} intersect; a boundary must not cross itself"
    )]
    SelfIntersecting { polyline: usize, a: usize, b: usize },
    #[error("boundaries: {count} {what}, more than the limit of {limit}")]
    TooMany {
        what: &'static str,
        count: usize,
        limit: usize,
    },
    /// Long segments lie so close together that checking them against
    /// each other would take minutes: use fewer, shorter segments (or
    /// split a dense hatch into separate regions).
    #[error(
        "boundaries: the segments lie too densely to check for self-intersection (more than {limit} pairs of nearby segments); use fewer or shorter segments"
    )]
    TooDense { limit: u64 },
}

#[inline]
fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    orient2d(
        Coord { x: a[0], y: a[1] },
        Coord { x: b[0], y: b[1] },
        Coord { x: c[0], y: c[1] },
    )
}

#[inline]
fn on_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> bool {
    // p is collinear with ab (checked by the caller): inside the bounding box.
    p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// Whether closed segments ab and cd share any point (exact).
pub fn segments_intersect(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let o1 = orient(a, b, c);
    let o2 = orient(a, b, d);
    let o3 = orient(c, d, a);
    let o4 = orient(c, d, b);
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
    {
        return true;
    }
    (o1 == 0.0 && on_segment(a, b, c))
        || (o2 == 0.0 && on_segment(a, b, d))
        || (o3 == 0.0 && on_segment(c, d, a))
        || (o4 == 0.0 && on_segment(c, d, b))
}

/// Whether segments ab and cd cross at a point interior to both (exact).
pub fn segments_cross_properly(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let o1 = orient(a, b, c);
    let o2 = orient(a, b, d);
    let o3 = orient(c, d, a);
    let o4 = orient(c, d, b);
    ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
}

/// Validated boundaries with a segment grid for crossing queries.
#[derive(Debug, Clone, Default)]
pub struct Boundaries {
    segs: Vec<([f64; 2], [f64; 2])>,
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Boundaries {
    /// Check the polylines (≥ 2 finite points each, no self-intersection)
    /// and index their segments. A polyline whose last point equals its
    /// first is closed; its first and last segments are then neighbours.
    pub fn new(polylines: &[Vec<[f64; 2]>]) -> Result<Boundaries, BoundaryError> {
        if polylines.len() > MAX_POLYLINES {
            return Err(BoundaryError::TooMany {
                what: "polylines",
                count: polylines.len(),
                limit: MAX_POLYLINES,
            });
        }
        let total: usize = polylines.iter().map(|p| p.len().saturating_sub(1)).sum();
        if total > MAX_SEGMENTS {
            return Err(BoundaryError::TooMany {
                what: "segments",
                count: total,
                limit: MAX_SEGMENTS,
            });
        }
        let mut segs = Vec::with_capacity(total);
        let mut owner = Vec::with_capacity(total);
        for (k, line) in polylines.iter().enumerate() {
            if line.len() < 2 {
                return Err(BoundaryError::TooFewPoints {
                    polyline: k,
                    points: line.len(),
                });
            }
            for (j, p) in line.iter().enumerate() {
                for v in p {
                    if !v.is_finite() {
                        return Err(BoundaryError::NotFinite {
                            polyline: k,
                            point: j,
                            value: *v,
                        });
                    }
                    if v.abs() > MAX_COORDINATE_MM {
                        return Err(BoundaryError::OutOfRange {
                            polyline: k,
                            point: j,
                            value: *v,
                        });
                    }
                }
            }
            for (j, w) in line.windows(2).enumerate() {
                segs.push((w[0], w[1]));
                owner.push((k, j, line.len() - 1, line[0] == line[line.len() - 1]));
            }
        }
        let mut b = Boundaries::index(segs);
        // Self-intersection: within each polyline, non-adjacent segments
        // must not touch; adjacent ones may only share their joint.
        let mut visits = 0u64;
        for (s, &(k, j, count, closed)) in owner.iter().enumerate() {
            let (a, bb) = b.segs[s];
            let mut bad = None;
            b.candidates(a, bb, |t| {
                visits += 1;
                let (kt, jt, _, _) = owner[t];
                if kt != k || jt <= j || bad.is_some() {
                    return;
                }
                let (c, d) = b.segs[t];
                let adjacent = jt == j + 1 || (closed && j == 0 && jt == count - 1);
                let touches = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
                    orient(p, q, r) == 0.0 && on_segment(p, q, r)
                };
                let hit = if jt == j + 1 {
                    // Consecutive: they share b == c; folding back is not allowed.
                    touches(a, bb, d) || touches(c, d, a)
                } else if adjacent {
                    // Closing joint a == d.
                    touches(a, bb, c) || touches(c, d, bb)
                } else {
                    segments_intersect(a, bb, c, d)
                };
                if hit {
                    bad = Some(jt);
                }
            });
            if let Some(jt) = bad {
                return Err(BoundaryError::SelfIntersecting {
                    polyline: k,
                    a: j,
                    b: jt,
                });
            }
            if visits > MAX_PAIR_VISITS {
                return Err(BoundaryError::TooDense {
                    limit: MAX_PAIR_VISITS,
                });
            }
        }
        b.segs.shrink_to_fit();
        Ok(b)
    }

    fn index(segs: Vec<([f64; 2], [f64; 2])>) -> Boundaries {
        if segs.is_empty() {
            return Boundaries::default();
        }
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let mut total_len = 0.0;
        for (a, b) in &segs {
            x0 = x0.min(a[0]).min(b[0]);
            y0 = y0.min(a[1]).min(b[1]);
            x1 = x1.max(a[0]).max(b[0]);
            y1 = y1.max(a[1]).max(b[1]);
            total_len += ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        }
        let (w, h) = ((x1 - x0).max(1e-9), (y1 - y0).max(1e-9));
        let mut cell = (total_len / segs.len() as f64)
            .max(w.max(h) / 512.0)
            .max(1e-6);
        while (w / cell).ceil() * (h / cell).ceil() > 4.0 * segs.len() as f64 + 64.0 {
            cell *= 1.5;
        }
        let nx = (w / cell).floor() as usize + 1;
        let ny = (h / cell).floor() as usize + 1;
        let mut b = Boundaries {
            segs,
            x0,
            y0,
            cell,
            nx,
            ny,
            start: vec![0; nx * ny + 1],
            items: Vec::new(),
        };
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (s, &(p, q)) in b.segs.iter().enumerate() {
            let (cx0, cy0, cx1, cy1) = b.cell_range(p, q);
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    lists[cy * nx + cx].push(s as u32);
                }
            }
        }
        for (c, l) in lists.iter().enumerate() {
            b.start[c + 1] = b.start[c] + l.len() as u32;
        }
        b.items = lists.concat();
        b
    }

    fn cell_range(&self, p: [f64; 2], q: [f64; 2]) -> (usize, usize, usize, usize) {
        let f = |v: f64, o: f64, n: usize| {
            let c = ((v - o) / self.cell).floor();
            if c < 0.0 { 0 } else { (c as usize).min(n - 1) }
        };
        (
            f(p[0].min(q[0]), self.x0, self.nx),
            f(p[1].min(q[1]), self.y0, self.ny),
            f(p[0].max(q[0]), self.x0, self.nx),
            f(p[1].max(q[1]), self.y0, self.ny),
        )
    }

    /// Every segment whose cells overlap the bounding box of pq (each once
    /// per cell: callers tolerate repeats).
    fn candidates(&self, p: [f64; 2], q: [f64; 2], mut f: impl FnMut(usize)) {
        if self.segs.is_empty() {
            return;
        }
        let bx0 = p[0].min(q[0]);
        let bx1 = p[0].max(q[0]);
        let by0 = p[1].min(q[1]);
        let by1 = p[1].max(q[1]);
        if bx1 < self.x0 || by1 < self.y0 {
            return;
        }
        let gx1 = self.x0 + self.nx as f64 * self.cell;
        let gy1 = self.y0 + self.ny as f64 * self.cell;
        if bx0 > gx1 || by0 > gy1 {
            return;
        }
        let (cx0, cy0, cx1, cy1) = self.cell_range(p, q);
        for cy in cy0..=cy1 {
            for cx in cx0..=cx1 {
                let c = cy * self.nx + cx;
                for &s in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
                    f(s as usize);
                }
            }
        }
    }

    pub fn is_empty(&self) -> bool {
        self.segs.is_empty()
    }

    /// The boundary segments.
    pub fn segments(&self) -> &[([f64; 2], [f64; 2])] {
        &self.segs
    }

    /// Whether the stitch pq touches or crosses any boundary segment.
    pub fn blocks(&self, p: [f64; 2], q: [f64; 2]) -> bool {
        let mut hit = false;
        self.candidates(p, q, |s| {
            if !hit {
                let (a, b) = self.segs[s];
                hit = segments_intersect(p, q, a, b);
            }
        });
        hit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_cases_are_exact() {
        let (a, b) = ([0.0, 0.0], [2.0, 2.0]);
        assert!(segments_intersect(a, b, [0.0, 2.0], [2.0, 0.0]));
        assert!(segments_cross_properly(a, b, [0.0, 2.0], [2.0, 0.0]));
        // Shared endpoint: touching, not proper.
        assert!(segments_intersect(a, b, [2.0, 2.0], [3.0, 0.0]));
        assert!(!segments_cross_properly(a, b, [2.0, 2.0], [3.0, 0.0]));
        // Collinear overlap and collinear disjoint.
        assert!(segments_intersect(a, b, [1.0, 1.0], [3.0, 3.0]));
        assert!(!segments_intersect(a, b, [3.0, 3.0], [4.0, 4.0]));
        // T-junction: an endpoint on the other's interior.
        assert!(segments_intersect(a, b, [1.0, 1.0], [1.0, 5.0]));
        // Parallel, apart.
        assert!(!segments_intersect(a, b, [0.0, 1.0], [2.0, 3.0]));
        // Nearly collinear where naive arithmetic rounds to 0: the endpoint
        // is a hair off the line, so nothing touches.
        let p = [0.5, 0.5 + f64::EPSILON];
        assert!(!segments_intersect([0.0, 0.0], [1.0, 1.0], p, [0.5, 2.0]));
    }

    #[test]
    fn boundaries_block_only_crossing_stitches() {
        let square = vec![[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0], [1.0, 1.0]];
        let b = Boundaries::new(&[square]).unwrap();
        assert!(b.blocks([2.0, 2.0], [4.0, 2.0]));
        assert!(!b.blocks([1.5, 1.5], [2.5, 2.5]));
        assert!(!b.blocks([4.0, 4.0], [5.0, 0.0]));
        assert!(b.blocks([0.0, 0.0], [4.0, 4.0]));
    }

    #[test]
    fn densely_packed_long_segments_are_refused_quickly_and_outlines_are_not() {
        // 100 000 strokes across a 100 mm fabric, 0.001 mm apart: every
        // segment is near every other in the grid; refused by the bound.
        let zig: Vec<[f64; 2]> = (0..=100_000)
            .map(|i| [i as f64 * 0.001, if i % 2 == 0 { 0.0 } else { 100.0 }])
            .collect();
        assert_eq!(
            Boundaries::new(&[zig]).unwrap_err(),
            BoundaryError::TooDense {
                limit: MAX_PAIR_VISITS
            }
        );
        // A circle of 100 000 short segments is an ordinary outline.
        let circle: Vec<[f64; 2]> = (0..=100_000)
            .map(|i| {
                let t = std::f64::consts::TAU * (i % 100_000) as f64 / 100_000.0;
                [50.0 + 40.0 * t.cos(), 50.0 + 40.0 * t.sin()]
            })
            .collect();
        let b = Boundaries::new(&[circle]).unwrap();
        assert!(b.blocks([50.0, 50.0], [99.0, 50.0]));
        assert!(!b.blocks([50.0, 50.0], [60.0, 50.0]));
    }

    #[test]
    fn bad_boundaries_name_the_polyline() {
        let bow = vec![[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]];
        assert!(matches!(
            Boundaries::new(&[bow]),
            Err(BoundaryError::SelfIntersecting { polyline: 0, .. })
        ));
        let folded = vec![[0.0, 0.0], [2.0, 0.0], [1.0, 0.0]];
        assert!(matches!(
            Boundaries::new(&[vec![[0.0, 0.0], [1.0, 1.0]], folded]),
            Err(BoundaryError::SelfIntersecting { polyline: 1, .. })
        ));
        assert!(matches!(
            Boundaries::new(&[vec![[0.0, 0.0], [f64::NAN, 1.0]]]),
            Err(BoundaryError::NotFinite { point: 1, .. })
        ));
        assert!(matches!(
            Boundaries::new(&[vec![[0.0, 0.0]]]),
            Err(BoundaryError::TooFewPoints { points: 1, .. })
        ));
        // Far coordinates overflow the crossing tests (a stitch crossed a
        // ±1e308 line unseen) and drew for ever in the preview.
        let e = Boundaries::new(&[vec![[1e308, 50.0], [-1e308, 50.0]]])
            .err()
            .unwrap();
        assert!(
            matches!(
                e,
                BoundaryError::OutOfRange {
                    polyline: 0,
                    point: 0,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("±1000000 mm"), "{e}");
        Boundaries::new(&[vec![[-MAX_COORDINATE_MM, 50.0], [MAX_COORDINATE_MM, 50.0]]]).unwrap();
        // A closed square and an open zigzag are fine.
        Boundaries::new(&[
            vec![[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0], [1.0, 1.0]],
            vec![[5.0, 0.0], [6.0, 1.0], [7.0, 0.0], [8.0, 1.0]],
        ])
        .unwrap();
    }
}
