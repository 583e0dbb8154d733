//! The candidate-stitch graph: each point's nearest neighbours within the
//! radius (thesis §3.1.7), from the bucket grid, never all pairs; edges
//! that touch a no-go boundary removed; and the bridges that join what the
//! radius or a boundary left disconnected.
//!
//! Bridges are the cheapest moves between components: Kruskal over the
//! Delaunay edges that join different components (the Euclidean MST is a
//! subgraph of the Delaunay triangulation, so the shortest link between
//! two components is a Delaunay edge). A bridge within the machine's
//! longest stitch that crosses no boundary is a stitch; any other is a
//! jump (the walk trims it). This module plans nothing.

use super::PlanningError;
use super::boundary::Boundaries;
use super::spatial::Grid;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};
use std::sync::atomic::{AtomicBool, Ordering};

/// Symmetric adjacency in CSR form (neighbour lists sorted by index).
#[derive(Debug, Clone)]
pub struct Neighbours {
    start: Vec<u32>,
    adj: Vec<u32>,
}

impl Neighbours {
    pub fn of(&self, i: usize) -> &[u32] {
        &self.adj[self.start[i] as usize..self.start[i + 1] as usize]
    }
    pub fn len(&self) -> usize {
        self.start.len() - 1
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn edge_count(&self) -> usize {
        self.adj.len() / 2
    }
}

/// How a bridge is sewn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeKind {
    Stitch,
    Jump,
}

/// A move joining two components of the candidate graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bridge {
    pub a: usize,
    pub b: usize,
    pub kind: BridgeKind,
}

/// The `k` nearest neighbours of every point within `radius`, made
/// symmetric (j is i's neighbour iff i is j's), without boundary-crossing
/// pairs. Stops with [`PlanningError::Cancelled`] soon after `cancel` is
/// raised: with a large radius and `k` this is the longest step of a plan
/// (100 000 points with k = 256 take seconds), and a plan's deadline must
/// end it.
pub fn neighbours(
    points: &[[f64; 2]],
    grid: &Grid,
    radius: f64,
    k: usize,
    boundaries: &Boundaries,
    cancel: &AtomicBool,
) -> Result<Neighbours, PlanningError> {
    let n = points.len();
    // Both directions of every kept pair, then bucketed by source (one
    // flat array, not a growing list per point), sorted and deduplicated.
    let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(2 * n * k.min(64));
    let mut buf = Vec::new();
    for i in 0..n {
        if i.is_multiple_of(256) && cancel.load(Ordering::Relaxed) {
            return Err(PlanningError::Cancelled);
        }
        grid.knn_within(points, i, k, radius, &mut buf);
        for &(j, _) in &buf {
            if !boundaries.is_empty() && boundaries.blocks(points[i], points[j as usize]) {
                continue;
            }
            pairs.push((i as u32, j));
            pairs.push((j, i as u32));
        }
    }
    let mut fill = vec![0u32; n + 1];
    for &(a, _) in &pairs {
        fill[a as usize + 1] += 1;
    }
    for i in 0..n {
        fill[i + 1] += fill[i];
    }
    let mut raw = vec![0u32; pairs.len()];
    let mut at = fill.clone();
    for &(a, b) in &pairs {
        raw[at[a as usize] as usize] = b;
        at[a as usize] += 1;
    }
    drop(pairs);
    let mut start = Vec::with_capacity(n + 1);
    let mut adj = Vec::with_capacity(raw.len());
    start.push(0u32);
    for i in 0..n {
        let l = &mut raw[fill[i] as usize..fill[i + 1] as usize];
        l.sort_unstable();
        let from = adj.len();
        for &j in l.iter() {
            if adj.len() == from || adj[adj.len() - 1] != j {
                adj.push(j);
            }
        }
        start.push(adj.len() as u32);
    }
    Ok(Neighbours { start, adj })
}

/// Union–find with path halving and union by size.
#[derive(Debug, Clone)]
pub struct UnionFind {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl UnionFind {
    pub fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
        }
    }
    pub fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] as usize != x {
            let p = self.parent[x] as usize;
            self.parent[x] = self.parent[p];
            x = self.parent[x] as usize;
        }
        x
    }
    /// Join the sets of a and b; false when they were already one.
    pub fn union(&mut self, a: usize, b: usize) -> bool {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return false;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a as u32;
        self.size[a] += self.size[b];
        true
    }
}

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

/// The bridges that make the candidate graph connected (none when it
/// already is). `max_stitch` is the machine's longest stitch.
pub fn bridges(
    points: &[[f64; 2]],
    nb: &Neighbours,
    boundaries: &Boundaries,
    max_stitch: f64,
) -> Vec<Bridge> {
    let n = points.len();
    let mut uf = UnionFind::new(n);
    let mut comps = n;
    for i in 0..n {
        for &j in nb.of(i) {
            if uf.union(i, j as usize) {
                comps -= 1;
            }
        }
    }
    if comps <= 1 {
        return Vec::new();
    }
    let sites: Vec<Site> = points
        .iter()
        .enumerate()
        .map(|(i, p)| Site {
            pos: Point2::new(p[0], p[1]),
            idx: i as u32,
        })
        .collect();
    // Points were validated finite and bounded, so the triangulation cannot
    // refuse them; duplicates are merged (a duplicate sits in the same
    // component as its twin: they are 0 mm apart).
    let dt = DelaunayTriangulation::<Site>::bulk_load(sites).ok();
    // Candidate links: Delaunay edges between components, weighted by
    // length, with boundary-crossing ones only as a last resort.
    let mut links: Vec<(f64, u32, u32)> = Vec::new();
    let push = |uf: &mut UnionFind, a: usize, b: usize, links: &mut Vec<(f64, u32, u32)>| {
        if uf.find(a) != uf.find(b) {
            let (p, q) = (points[a], points[b]);
            let mut w = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            if !boundaries.is_empty() && boundaries.blocks(p, q) {
                w += 1e9;
            }
            let (a, b) = (a.min(b) as u32, a.max(b) as u32);
            links.push((w, a, b));
        }
    };
    if let Some(dt) = &dt {
        for e in dt.undirected_edges() {
            let [v0, v1] = e.vertices();
            push(
                &mut uf,
                v0.data().idx as usize,
                v1.data().idx as usize,
                &mut links,
            );
        }
    }
    links.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut out = Vec::new();
    for &(w, a, b) in &links {
        if uf.union(a as usize, b as usize) {
            comps -= 1;
            let kind = if w <= max_stitch {
                BridgeKind::Stitch
            } else {
                BridgeKind::Jump
            };
            out.push(Bridge {
                a: a as usize,
                b: b as usize,
                kind,
            });
        }
    }
    // Collinear or degenerate sets have no triangles: chain what is left
    // (in index order) so the plan still spans every point.
    if comps > 1 {
        let mut last_root: Option<usize> = None;
        for i in 0..n {
            let r = uf.find(i);
            if let Some(l) = last_root
                && uf.find(l) != r
            {
                uf.union(l, i);
                let (p, q) = (points[l], points[i]);
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                let crosses = !boundaries.is_empty() && boundaries.blocks(p, q);
                out.push(Bridge {
                    a: l,
                    b: i,
                    kind: if d <= max_stitch && !crosses {
                        BridgeKind::Stitch
                    } else {
                        BridgeKind::Jump
                    },
                });
            }
            last_root = Some(i);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_raised_cancel_flag_stops_the_neighbour_search() {
        let pts: Vec<[f64; 2]> = (0..2000)
            .map(|k| [(k % 50) as f64, (k / 50) as f64])
            .collect();
        let g = Grid::new(&pts, 2.0);
        let none = Boundaries::default();
        let r = neighbours(&pts, &g, 100.0, 256, &none, &AtomicBool::new(true));
        assert!(matches!(r, Err(PlanningError::Cancelled)), "{r:?}");
        assert!(neighbours(&pts, &g, 1.5, 8, &none, &AtomicBool::new(false)).is_ok());
    }

    #[test]
    fn clusters_are_bridged_by_their_closest_pair() {
        // Two clusters 8 mm apart (radius 2): one stitch bridge between the
        // facing points; a third cluster 20 mm away: a jump.
        let mut pts = Vec::new();
        for k in 0..5 {
            pts.push([k as f64, 0.0]);
            pts.push([12.0 + k as f64, 0.0]);
            pts.push([40.0 + k as f64, 0.0]);
        }
        let g = Grid::new(&pts, 2.0);
        let nb = neighbours(
            &pts,
            &g,
            2.0,
            8,
            &Boundaries::default(),
            &AtomicBool::new(false),
        )
        .unwrap();
        let br = bridges(&pts, &nb, &Boundaries::default(), 12.1);
        assert_eq!(br.len(), 2);
        let facing = |b: &Bridge, x: f64, y: f64| {
            let (p, q) = (pts[b.a][0], pts[b.b][0]);
            (p == x && q == y) || (p == y && q == x)
        };
        assert!(
            br.iter()
                .any(|b| facing(b, 4.0, 12.0) && b.kind == BridgeKind::Stitch)
        );
        assert!(
            br.iter()
                .any(|b| facing(b, 16.0, 40.0) && b.kind == BridgeKind::Jump)
        );
    }

    #[test]
    fn neighbour_lists_are_symmetric_and_bounded() {
        let pts: Vec<[f64; 2]> = (0..400)
            .map(|k| [(k % 20) as f64 * 0.7, (k / 20) as f64 * 0.9])
            .collect();
        let g = Grid::new(&pts, 2.0);
        let nb = neighbours(
            &pts,
            &g,
            3.0,
            6,
            &Boundaries::default(),
            &AtomicBool::new(false),
        )
        .unwrap();
        for i in 0..pts.len() {
            assert!(nb.of(i).len() >= 6);
            for &j in nb.of(i) {
                assert!(nb.of(j as usize).contains(&(i as u32)));
                let d = ((pts[i][0] - pts[j as usize][0]).powi(2)
                    + (pts[i][1] - pts[j as usize][1]).powi(2))
                .sqrt();
                assert!(d <= 3.0);
            }
        }
    }
}
