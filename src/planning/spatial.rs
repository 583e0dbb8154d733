//! A uniform bucket grid over points in mm: radius and k-nearest queries,
//! and nearest-unvisited search for the greedy tour.
//!
//! This is the spatial index every planner uses instead of all pairs. It is
//! not a general k-d tree: it assumes roughly even spacing (what the
//! samplers produce) and sizes its cells from the point count. It owns no
//! geometry beyond the points it was built from.

/// Points bucketed into square cells (CSR layout: `start[c]..start[c+1]`
/// indexes `items`).
#[derive(Debug, Clone)]
pub struct Grid {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    /// Build a grid with about `per_cell` points per cell over the points'
    /// bounding box. Non-finite points must have been refused before.
    pub fn new(points: &[[f64; 2]], per_cell: f64) -> Grid {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in points {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        if points.is_empty() {
            (x0, y0, x1, y1) = (0.0, 0.0, 1.0, 1.0);
        }
        let w = (x1 - x0).max(1e-9);
        let h = (y1 - y0).max(1e-9);
        let n = points.len().max(1) as f64;
        let mut cell = (w * h * per_cell / n).sqrt().max(1e-6);
        // Degenerate (collinear) sets: keep the cell count bounded by ~4N.
        while (w / cell).ceil() * (h / cell).ceil() > 4.0 * n + 16.0 {
            cell *= 1.5;
        }
        let nx = ((w / cell).floor() as usize + 1).max(1);
        let ny = ((h / cell).floor() as usize + 1).max(1);
        let mut g = Grid {
            x0,
            y0,
            cell,
            nx,
            ny,
            start: vec![0; nx * ny + 1],
            items: vec![0; points.len()],
        };
        let cells: Vec<usize> = points.iter().map(|p| g.cell_of(*p)).collect();
        for &c in &cells {
            g.start[c + 1] += 1;
        }
        for c in 0..nx * ny {
            g.start[c + 1] += g.start[c];
        }
        let mut fill = g.start.clone();
        for (i, &c) in cells.iter().enumerate() {
            g.items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        g
    }

    fn coords(&self, p: [f64; 2]) -> (usize, usize) {
        let cx = ((p[0] - self.x0) / self.cell).floor();
        let cy = ((p[1] - self.y0) / self.cell).floor();
        let cx = if cx.is_finite() {
            cx.max(0.0) as usize
        } else {
            0
        };
        let cy = if cy.is_finite() {
            cy.max(0.0) as usize
        } else {
            0
        };
        (cx.min(self.nx - 1), cy.min(self.ny - 1))
    }

    pub fn cell_of(&self, p: [f64; 2]) -> usize {
        let (cx, cy) = self.coords(p);
        cy * self.nx + cx
    }

    pub fn cell_count(&self) -> usize {
        self.nx * self.ny
    }

    pub fn cell_items(&self, c: usize) -> &[u32] {
        &self.items[self.start[c] as usize..self.start[c + 1] as usize]
    }

    /// Visit every cell at Chebyshev ring distance `ring` around `p`'s cell.
    fn for_ring(&self, p: [f64; 2], ring: usize, mut f: impl FnMut(usize)) {
        let (cx, cy) = self.coords(p);
        let (cx, cy, r) = (cx as isize, cy as isize, ring as isize);
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        let mut visit = |x: isize, y: isize| {
            if x >= 0 && y >= 0 && x < nx && y < ny {
                f((y * nx + x) as usize);
            }
        };
        if r == 0 {
            visit(cx, cy);
            return;
        }
        for x in cx - r..=cx + r {
            visit(x, cy - r);
            visit(x, cy + r);
        }
        for y in cy - r + 1..cy + r {
            visit(cx - r, y);
            visit(cx + r, y);
        }
    }

    fn max_ring(&self) -> usize {
        self.nx.max(self.ny)
    }

    /// Every point within `r` of `p` (unordered), as (index, squared distance).
    pub fn within(&self, points: &[[f64; 2]], p: [f64; 2], r: f64, out: &mut Vec<(u32, f64)>) {
        out.clear();
        let rings = ((r / self.cell).ceil() as usize + 1).min(self.max_ring());
        let r2 = r * r;
        for ring in 0..=rings {
            self.for_ring(p, ring, |c| {
                for &j in self.cell_items(c) {
                    let q = points[j as usize];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                    if d2 <= r2 {
                        out.push((j, d2));
                    }
                }
            });
        }
    }

    /// The `k` nearest points to point `i` within `r` (excluding `i`),
    /// nearest first, ties by index. Ring expansion stops as soon as no
    /// unvisited cell can hold a nearer point.
    pub fn knn_within(
        &self,
        points: &[[f64; 2]],
        i: usize,
        k: usize,
        r: f64,
        out: &mut Vec<(u32, f64)>,
    ) {
        out.clear();
        let p = points[i];
        let r2 = r * r;
        let mut ring = 0usize;
        loop {
            self.for_ring(p, ring, |c| {
                for &j in self.cell_items(c) {
                    if j as usize == i {
                        continue;
                    }
                    let q = points[j as usize];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                    if d2 <= r2 {
                        out.push((j, d2));
                    }
                }
            });
            // Points in rings beyond `ring` are at least ring·cell away.
            let reach = ring as f64 * self.cell;
            if reach >= r || ring >= self.max_ring() {
                break;
            }
            if k > 0 && out.len() >= k {
                // Reordering `out` is harmless: it is sorted at the end.
                let kth = out.select_nth_unstable_by(k - 1, by_distance).1.1;
                if kth <= reach * reach {
                    break;
                }
            }
            ring += 1;
        }
        // (distance, index) is a total order (indices are unique), so
        // selecting the k nearest and sorting only those gives exactly the
        // first k of the fully sorted list.
        if k == 0 {
            out.clear();
        } else if out.len() > k {
            out.select_nth_unstable_by(k - 1, by_distance);
            out.truncate(k);
        }
        out.sort_unstable_by(by_distance);
    }

    /// Nearest point to `p` for which `alive(j)` holds, given per-cell
    /// counts of alive points (`alive_in_cell`). None when none is alive.
    pub fn nearest_alive(
        &self,
        points: &[[f64; 2]],
        p: [f64; 2],
        alive_in_cell: &[u32],
        alive: impl Fn(usize) -> bool,
    ) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for ring in 0..=self.max_ring() {
            if let Some((d2, _)) = best {
                let reach = (ring as f64 - 1.0).max(0.0) * self.cell;
                if reach * reach > d2 {
                    break;
                }
            }
            self.for_ring(p, ring, |c| {
                if alive_in_cell[c] == 0 {
                    return;
                }
                for &j in self.cell_items(c) {
                    let j = j as usize;
                    if !alive(j) {
                        continue;
                    }
                    let q = points[j];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                    if best.is_none_or(|(bd, bj)| d2 < bd || (d2 == bd && j < bj)) {
                        best = Some((d2, j));
                    }
                }
            });
        }
        best.map(|(_, j)| j)
    }
}

/// Nearest first, ties by index.
fn by_distance(a: &(u32, f64), b: &(u32, f64)) -> std::cmp::Ordering {
    a.1.total_cmp(&b.1).then(a.0.cmp(&b.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_points(n: usize, seed: u64) -> Vec<[f64; 2]> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| [rng.random::<f64>() * 50.0, rng.random::<f64>() * 30.0])
            .collect()
    }

    #[test]
    fn queries_match_brute_force() {
        let pts = random_points(800, 3);
        let g = Grid::new(&pts, 2.0);
        let mut out = Vec::new();
        for i in (0..pts.len()).step_by(37) {
            let mut brute: Vec<(u32, f64)> = (0..pts.len())
                .filter(|&j| j != i)
                .map(|j| {
                    let d2 = (pts[j][0] - pts[i][0]).powi(2) + (pts[j][1] - pts[i][1]).powi(2);
                    (j as u32, d2)
                })
                .filter(|e| e.1 <= 16.0)
                .collect();
            brute.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            g.within(&pts, pts[i], 4.0, &mut out);
            assert_eq!(
                out.len(),
                brute.len() + 1,
                "within includes the point itself"
            );
            g.knn_within(&pts, i, 7, 4.0, &mut out);
            brute.truncate(7);
            assert_eq!(out, brute);
        }
        let counts: Vec<u32> = (0..g.cell_count())
            .map(|c| g.cell_items(c).len() as u32)
            .collect();
        let q = [17.3, 11.1];
        let brute = (0..pts.len())
            .min_by(|&a, &b| {
                let da = (pts[a][0] - q[0]).powi(2) + (pts[a][1] - q[1]).powi(2);
                let db = (pts[b][0] - q[0]).powi(2) + (pts[b][1] - q[1]).powi(2);
                da.total_cmp(&db)
            })
            .unwrap();
        assert_eq!(g.nearest_alive(&pts, q, &counts, |_| true), Some(brute));
    }
}
