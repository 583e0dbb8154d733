//! The tree planner: Algorithm 1 (best-first growth, the thesis' modified
//! Dijkstra) and Algorithm 2 (cleanup of off-direction stitches).
//!
//! Growth: from a seeded start, repeatedly settle the frontier point with
//! the lowest key d(u) + w(u, v), where w is the (negative) stitch cost and
//! d(u) the key u was settled with. Points already in the tree are never
//! relaxed again (thesis §3.1.6). Negative weights make this a label-setting
//! best-first growth, not a shortest-path tree: keys fall along a branch, so
//! the growth follows a branch as long as it can, which gives the thesis'
//! continuous, path-like look. Node degree is bounded so that the Euler
//! walk's penetrations per point stay under the machine's cap. Stitch
//! bridges are ordinary candidate edges; jump bridges are taken only when
//! the stitch frontier is exhausted, so each stitch-connected group is sewn
//! in one piece. Should that growth strand points (a tight cap, sparse
//! points whose only link is a bridge to a full point), it is run again
//! strictly: the cap always holds, and when nothing else is left the
//! nearest tree point with room is joined to the nearest point outside by
//! a jump; plans the first growth finishes are never touched.
//!
//! Cleanup: for each off-direction stitch (u, v) (more than 45° from n at
//! u), remove it, take the cheapest reconnection from u or v to a point
//! with room on the other side (getBestNode) and keep it if it costs less
//! than the removed stitch, else put (u, v) back. Sides come from a
//! link-cut forest (`linkcut`) mirroring the tree: cut, side query and
//! link are O(log n) amortised, where any search of the tree costs a side,
//! and a chain-like tree (horizontal maps) has two large sides at most
//! cuts. Only candidates cheaper than the removed stitch can win, so only
//! those are asked, cheapest first (ties by index) until one is across:
//! the same pick as the minimum over every across-the-cut candidate.
//!
//! Not here: the Euler walk (see `walk`) and TSP tours (see `tsp`).

use super::cost::CostModel;
use super::graph::{Bridge, BridgeKind, Neighbours};
use super::linkcut::LinkCut;
use super::spatial::Grid;
use super::{EdgeKind, PlanEdge, PlanningError};
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering as AtomicOrdering};

const NONE: u32 = u32::MAX;

#[derive(Clone, Copy)]
struct Entry {
    key: f64,
    node: u32,
    parent: u32,
}
impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    // BinaryHeap is a max-heap: reverse so the lowest key pops first; ties
    // by node then parent for determinism.
    fn cmp(&self, o: &Self) -> Ordering {
        o.key
            .total_cmp(&self.key)
            .then(o.node.cmp(&self.node))
            .then(o.parent.cmp(&self.parent))
    }
}

/// Inputs of the tree planner.
pub struct TreeInput<'a> {
    pub points: &'a [[f64; 2]],
    pub nb: &'a Neighbours,
    pub bridges: &'a [Bridge],
    pub cost: &'a CostModel,
    pub start: usize,
    /// Most tree edges at one point.
    pub max_degree: usize,
    /// Run Algorithm 2 (the thesis does for fully anisotropic plans).
    pub cleanup: bool,
}

/// A spanning tree, rooted at `root`: edges parent→child in growth order.
#[derive(Debug, Clone)]
pub struct TreeOutput {
    pub root: usize,
    pub edges: Vec<PlanEdge>,
    /// Off-direction stitches found after growth, and how many cleanup replaced.
    pub off_direction_before: usize,
    pub replaced: usize,
}

fn check_cancel(cancel: &AtomicBool) -> Result<(), PlanningError> {
    if cancel.load(AtomicOrdering::Relaxed) {
        Err(PlanningError::Cancelled)
    } else {
        Ok(())
    }
}

/// Whether the stitch from→to is more than 45° from the axis at `from`.
pub fn off_direction(points: &[[f64; 2]], axis: Option<[f64; 2]>, from: usize, to: usize) -> bool {
    match axis {
        None => false,
        Some(n) => {
            let (dx, dy) = (
                points[to][0] - points[from][0],
                points[to][1] - points[from][1],
            );
            let len = (dx * dx + dy * dy).sqrt();
            len > 0.0 && (dx * n[0] + dy * n[1]).abs() < std::f64::consts::FRAC_1_SQRT_2 * len
        }
    }
}

pub fn plan_tree(inp: &TreeInput, cancel: &AtomicBool) -> Result<TreeOutput, PlanningError> {
    plan_tree_with(inp, cancel, |off, adj, parent| {
        let mut sides = LinkCutSides {
            forest: LinkCut::from_parents(parent),
            u: 0,
        };
        cleanup(inp, off, adj, &mut sides, cancel)
    })
}

/// Algorithm 1, then `clean` (Algorithm 2 on the off-direction stitches,
/// the undirected tree adjacency and the growth parents; it returns how
/// many it replaced), then the re-rooting.
fn plan_tree_with(
    inp: &TreeInput,
    cancel: &AtomicBool,
    clean: impl FnOnce(&[(u32, u32)], &mut [Vec<u32>], &[u32]) -> Result<usize, PlanningError>,
) -> Result<TreeOutput, PlanningError> {
    let pts = inp.points;
    let n = pts.len();
    let maxdeg = inp.max_degree.max(1);
    let mut bridge_adj: Vec<Vec<(u32, BridgeKind)>> = vec![Vec::new(); n];
    let mut jump_set = HashSet::new();
    for b in inp.bridges {
        bridge_adj[b.a].push((b.b as u32, b.kind));
        bridge_adj[b.b].push((b.a as u32, b.kind));
        if b.kind == BridgeKind::Jump {
            jump_set.insert((b.a.min(b.b) as u32, b.a.max(b.b) as u32));
        }
    }
    let root = inp.start.min(n.saturating_sub(1));
    if n == 0 {
        return Ok(TreeOutput {
            root: 0,
            edges: Vec::new(),
            off_direction_before: 0,
            replaced: 0,
        });
    }
    let mut g = grow(inp, &bridge_adj, maxdeg, root, false, cancel)?;
    if g.order.len() != n {
        if maxdeg < 2 && n > 2 {
            return Err(PlanningError::DegreeCap {
                max_degree: maxdeg,
                points: n,
            });
        }
        // Only plans the plain growth cannot finish are grown again, so
        // every plan it finishes stays as it was.
        g = grow(inp, &bridge_adj, maxdeg, root, true, cancel)?;
    }
    for &(a, b) in &g.added_jumps {
        jump_set.insert((a.min(b), a.max(b)));
    }
    if g.order.len() != n {
        // Strict growth always spans under a cap of two or more; refuse to
        // return a non-spanning plan rather than panic.
        return Err(PlanningError::Internal(format!(
            "tree growth reached {} of {n} points",
            g.order.len()
        )));
    }
    let Growth { order, parent, .. } = g;

    let is_jump = |a: u32, b: u32| jump_set.contains(&(a.min(b), a.max(b)));
    let off: Vec<(u32, u32)> = order
        .iter()
        .filter(|&&v| parent[v as usize] != NONE)
        .map(|&v| (parent[v as usize], v))
        .filter(|&(u, v)| {
            !is_jump(u, v) && off_direction(pts, inp.cost.axis[u as usize], u as usize, v as usize)
        })
        .collect();
    let off_before = off.len();
    if !inp.cleanup || off.is_empty() {
        let edges = order
            .iter()
            .filter(|&&v| parent[v as usize] != NONE)
            .map(|&v| {
                let u = parent[v as usize];
                PlanEdge {
                    from: u as usize,
                    to: v as usize,
                    kind: if is_jump(u, v) {
                        EdgeKind::Jump
                    } else {
                        EdgeKind::Stitch
                    },
                }
            })
            .collect();
        return Ok(TreeOutput {
            root,
            edges,
            off_direction_before: off_before,
            replaced: 0,
        });
    }

    // Algorithm 2 on an undirected adjacency (its order decides the
    // re-rooting below).
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    for &v in &order {
        let u = parent[v as usize];
        if u != NONE {
            adj[u as usize].push(v);
            adj[v as usize].push(u);
        }
    }
    let replaced = clean(&off, &mut adj, &parent)?;

    // Re-root: BFS order from the root gives parent→child edges.
    let mut seen = vec![false; n];
    let mut edges = Vec::with_capacity(n.saturating_sub(1));
    let mut stack = vec![root];
    seen[root] = true;
    while let Some(x) = stack.pop() {
        for &y in adj[x].iter().rev() {
            let y = y as usize;
            if !seen[y] {
                seen[y] = true;
                edges.push(PlanEdge {
                    from: x,
                    to: y,
                    kind: if is_jump(x as u32, y as u32) {
                        EdgeKind::Jump
                    } else {
                        EdgeKind::Stitch
                    },
                });
                stack.push(y);
            }
        }
    }
    if edges.len() + 1 != n {
        return Err(PlanningError::Internal(format!(
            "cleanup left {} of {} tree edges",
            edges.len(),
            n - 1
        )));
    }
    Ok(TreeOutput {
        root,
        edges,
        off_direction_before: off_before,
        replaced,
    })
}

/// What Algorithm 1 grew: the points in settling order, their parents,
/// and the links it added that are neither candidate stitches nor bridges.
struct Growth {
    order: Vec<u32>,
    parent: Vec<u32>,
    added_jumps: Vec<(u32, u32)>,
}

/// Algorithm 1 from `root`. Not `strict`: the planner as it has always
/// run, where a starved point may overfill a tree neighbour and a jump
/// bridge ignores the cap; it can strand points whose only link is a
/// bridge to a full point. `strict`: the cap is never exceeded, and when
/// nothing else is left the nearest pair of (tree point with room, point
/// outside) is joined, so growth reaches every point whenever
/// `max_degree >= 2` (a tree with two or more points always has a leaf).
fn grow(
    inp: &TreeInput,
    bridge_adj: &[Vec<(u32, BridgeKind)>],
    maxdeg: usize,
    root: usize,
    strict: bool,
    cancel: &AtomicBool,
) -> Result<Growth, PlanningError> {
    let pts = inp.points;
    let n = pts.len();
    let mut in_tree = vec![false; n];
    let mut parent = vec![NONE; n];
    let mut d = vec![f64::INFINITY; n];
    let mut deg = vec![0u32; n];
    let mut heap = BinaryHeap::new();
    let mut jumps: VecDeque<(u32, u32)> = VecDeque::new();
    let mut starved: Vec<u32> = Vec::new();
    let mut order: Vec<u32> = Vec::with_capacity(n);
    let mut added_jumps: Vec<(u32, u32)> = Vec::new();
    let mut near: Option<Nearest> = None;
    let mut spare: Vec<u32> = Vec::new();

    let relax = |u: usize,
                 in_tree: &[bool],
                 parent: &[u32],
                 d: &mut [f64],
                 heap: &mut BinaryHeap<Entry>,
                 jumps: &mut VecDeque<(u32, u32)>| {
        let pred = (parent[u] != NONE).then_some(parent[u] as usize);
        let mut try_edge = |v: usize, heap: &mut BinaryHeap<Entry>| {
            if in_tree[v] {
                return;
            }
            let key = d[u] + inp.cost.stitch(pts, pred, u, v);
            if key < d[v] {
                d[v] = key;
                heap.push(Entry {
                    key,
                    node: v as u32,
                    parent: u as u32,
                });
            }
        };
        for &v in inp.nb.of(u) {
            try_edge(v as usize, heap);
        }
        for &(v, kind) in &bridge_adj[u] {
            match kind {
                BridgeKind::Stitch => try_edge(v as usize, heap),
                BridgeKind::Jump => {
                    if !in_tree[v as usize] {
                        jumps.push_back((u as u32, v));
                    }
                }
            }
        }
    };

    let attach = |v: usize,
                  p: u32,
                  key: f64,
                  in_tree: &mut [bool],
                  parent: &mut [u32],
                  d: &mut [f64],
                  deg: &mut [u32],
                  order: &mut Vec<u32>| {
        in_tree[v] = true;
        parent[v] = p;
        d[v] = key;
        if p != NONE {
            deg[p as usize] += 1;
            deg[v] += 1;
        }
        order.push(v as u32);
    };

    attach(
        root,
        NONE,
        0.0,
        &mut in_tree,
        &mut parent,
        &mut d,
        &mut deg,
        &mut order,
    );
    relax(root, &in_tree, &parent, &mut d, &mut heap, &mut jumps);
    let mut steps = 0usize;
    loop {
        steps += 1;
        if steps.is_multiple_of(4096) {
            check_cancel(cancel)?;
        }
        if let Some(e) = heap.pop() {
            let v = e.node as usize;
            if in_tree[v] || e.key > d[v] {
                continue;
            }
            if deg[e.parent as usize] as usize >= maxdeg {
                // The parent filled up meanwhile: find the best tree
                // neighbour that still has room.
                d[v] = f64::INFINITY;
                let mut best: Option<Entry> = None;
                for &u in inp.nb.of(v).iter().chain(
                    bridge_adj[v]
                        .iter()
                        .filter(|b| b.1 == BridgeKind::Stitch)
                        .map(|b| &b.0),
                ) {
                    let u = u as usize;
                    if in_tree[u] && (deg[u] as usize) < maxdeg {
                        let pred = (parent[u] != NONE).then_some(parent[u] as usize);
                        let key = d[u] + inp.cost.stitch(pts, pred, u, v);
                        let cand = Entry {
                            key,
                            node: v as u32,
                            parent: u as u32,
                        };
                        if best.is_none_or(|b| cand > b) {
                            best = Some(cand);
                        }
                    }
                }
                match best {
                    Some(b) => {
                        d[v] = b.key;
                        heap.push(b);
                    }
                    None => starved.push(v as u32),
                }
                continue;
            }
            attach(
                v,
                e.parent,
                e.key,
                &mut in_tree,
                &mut parent,
                &mut d,
                &mut deg,
                &mut order,
            );
            relax(v, &in_tree, &parent, &mut d, &mut heap, &mut jumps);
            continue;
        }
        if let Some((u, v)) = jumps.pop_front() {
            if !in_tree[v as usize] && (!strict || (deg[u as usize] as usize) < maxdeg) {
                let key = d[u as usize];
                attach(
                    v as usize,
                    u,
                    key,
                    &mut in_tree,
                    &mut parent,
                    &mut d,
                    &mut deg,
                    &mut order,
                );
                relax(v as usize, &in_tree, &parent, &mut d, &mut heap, &mut jumps);
            }
            continue;
        }
        // Points that found every tree neighbour full: attach to the
        // cheapest tree neighbour regardless (the walk's hole cap still
        // holds the line). Strict: only to one with room, by radius
        // neighbour, then stitch bridge, then jump bridge.
        let mut progressed = false;
        while let Some(v) = starved.pop() {
            let v = v as usize;
            if in_tree[v] {
                continue;
            }
            let by_key =
                |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
            let stitch_key = |u: usize| {
                let pred = (parent[u] != NONE).then_some(parent[u] as usize);
                (d[u] + inp.cost.stitch(pts, pred, u, v), u)
            };
            let best = if !strict {
                inp.nb
                    .of(v)
                    .iter()
                    .map(|&u| u as usize)
                    .filter(|&u| in_tree[u])
                    .map(stitch_key)
                    .min_by(by_key)
            } else {
                let room = |u: &usize| in_tree[*u] && (deg[*u] as usize) < maxdeg;
                let bridged = |kind: BridgeKind| {
                    bridge_adj[v]
                        .iter()
                        .filter(move |b| b.1 == kind)
                        .map(|b| b.0 as usize)
                        .filter(room)
                };
                inp.nb
                    .of(v)
                    .iter()
                    .map(|&u| u as usize)
                    .filter(room)
                    .map(stitch_key)
                    .min_by(by_key)
                    .or_else(|| bridged(BridgeKind::Stitch).map(stitch_key).min_by(by_key))
                    // A jump bridge is sewn like the jump queue's: the key
                    // carries over.
                    .or_else(|| bridged(BridgeKind::Jump).map(|u| (d[u], u)).min_by(by_key))
            };
            if let Some((key, u)) = best {
                attach(
                    v,
                    u as u32,
                    key,
                    &mut in_tree,
                    &mut parent,
                    &mut d,
                    &mut deg,
                    &mut order,
                );
                relax(v, &in_tree, &parent, &mut d, &mut heap, &mut jumps);
                progressed = true;
                break;
            }
        }
        if !progressed && strict && order.len() < n {
            progressed = attach_nearest(pts, &mut near, &mut spare, &order, &in_tree, &deg, maxdeg)
                .is_some_and(|(u, v)| {
                    let (u, v) = (u as usize, v as usize);
                    let stitch = inp.nb.of(u).binary_search(&(v as u32)).is_ok()
                        || bridge_adj[v]
                            .iter()
                            .any(|b| b.0 as usize == u && b.1 == BridgeKind::Stitch);
                    // The candidate graph dropped pairs that cross a no-go
                    // boundary, which this module cannot see: a link
                    // outside it is trimmed as a jump, never sewn.
                    if !stitch {
                        added_jumps.push((u as u32, v as u32));
                    }
                    let key = d[u];
                    attach(
                        v,
                        u as u32,
                        key,
                        &mut in_tree,
                        &mut parent,
                        &mut d,
                        &mut deg,
                        &mut order,
                    );
                    relax(v, &in_tree, &parent, &mut d, &mut heap, &mut jumps);
                    true
                });
        }
        if !progressed {
            break;
        }
    }
    Ok(Growth {
        order,
        parent,
        added_jumps,
    })
}

/// Spatial index for the strict fallback: the grid, how many points
/// outside the tree each cell holds, and how much of the settling order
/// those counts have seen.
type Nearest = (Grid, Vec<u32>, usize);

/// The closest (tree point with room, point outside the tree) pair, ties
/// by the outside point's index then the tree point's; None when the tree
/// has no room or holds every point. The index is built on first use and
/// brought up to date from `order`.
fn attach_nearest(
    pts: &[[f64; 2]],
    near: &mut Option<Nearest>,
    spare: &mut Vec<u32>,
    order: &[u32],
    in_tree: &[bool],
    deg: &[u32],
    maxdeg: usize,
) -> Option<(u32, u32)> {
    let (grid, outside, seen) = near.get_or_insert_with(|| {
        let grid = Grid::new(pts, 2.0);
        let outside = (0..grid.cell_count())
            .map(|c| grid.cell_items(c).len() as u32)
            .collect();
        (grid, outside, 0)
    });
    for &v in &order[*seen..] {
        outside[grid.cell_of(pts[v as usize])] -= 1;
        spare.push(v);
    }
    *seen = order.len();
    spare.retain(|&u| (deg[u as usize] as usize) < maxdeg);
    let mut best: Option<(f64, u32, u32)> = None;
    for &u in spare.iter() {
        let p = pts[u as usize];
        if let Some(v) = grid.nearest_alive(pts, p, outside, |j| !in_tree[j]) {
            let q = pts[v];
            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
            let v = v as u32;
            let better = best.is_none_or(|(bd, bv, bu)| {
                d2.total_cmp(&bd).then(v.cmp(&bv)).then(u.cmp(&bu)) == Ordering::Less
            });
            if better {
                best = Some((d2, v, u));
            }
        }
    }
    best.map(|(_, v, u)| (u, v))
}

/// Which side of a just-removed tree edge points are on.
trait CutSides {
    /// Remove the tree edge (u, v); [`CutSides::on_u_side`] then answers
    /// for this cut until the next link.
    fn cut(&mut self, u: usize, v: usize);
    /// Whether x is in the part that holds u (else in the part of v).
    fn on_u_side(&mut self, x: usize) -> bool;
    /// Join the two parts again by (a, b), one end in each.
    fn link(&mut self, a: usize, b: usize);
}

struct LinkCutSides {
    forest: LinkCut,
    /// u of the last cut: `LinkCut::cut` re-roots at u, and accesses never
    /// move a root, so a point is on u's side iff its root is u.
    u: usize,
}

impl CutSides for LinkCutSides {
    fn cut(&mut self, u: usize, v: usize) {
        self.forest.cut(u, v);
        self.u = u;
    }
    fn on_u_side(&mut self, x: usize) -> bool {
        self.forest.find_root(x) == self.u
    }
    fn link(&mut self, a: usize, b: usize) {
        self.forest.link(a, b);
    }
}

/// Algorithm 2 over the off-direction stitches `off` (growth order) of the
/// tree in `adj`: remove each, reconnect by the cheapest stitch from u or
/// v to the other side (getBestNode) if that costs less than the removed
/// one, else put it back. Returns how many were replaced.
fn cleanup(
    inp: &TreeInput,
    off: &[(u32, u32)],
    adj: &mut [Vec<u32>],
    sides: &mut impl CutSides,
    cancel: &AtomicBool,
) -> Result<usize, PlanningError> {
    let pts = inp.points;
    let maxdeg = inp.max_degree.max(1);
    let mut replaced = 0usize;
    let mut cands: Vec<(f64, u32)> = Vec::new();
    for (k, &(u, v)) in off.iter().enumerate() {
        if k % 256 == 0 {
            check_cancel(cancel)?;
        }
        let (u, v) = (u as usize, v as usize);
        // Still a tree edge? (An earlier replacement may have removed it.)
        if !adj[u].contains(&(v as u32)) {
            continue;
        }
        adj[u].retain(|&x| x != v as u32);
        adj[v].retain(|&x| x != u as u32);
        sides.cut(u, v);
        let old = inp.cost.aniso_only(pts, u, v);
        // The cheapest stitch from `a` to a point on the other side with
        // room. Only candidates cheaper than the removed stitch can win
        // (a replacement must cost less), so only those are considered,
        // cheapest first (ties by index), and the side is asked of each
        // until one is across: the same pick as the minimum over all
        // across-the-cut candidates, with far fewer side queries.
        let mut best_from =
            |a: usize, want_u_side: bool, adj: &[Vec<u32>]| -> Option<(f64, usize)> {
                if adj[a].len() >= maxdeg {
                    return None;
                }
                cands.clear();
                for &q in inp.nb.of(a) {
                    if adj[q as usize].len() < maxdeg {
                        let c = inp.cost.aniso_only(pts, a, q as usize);
                        if c < old {
                            cands.push((c, q));
                        }
                    }
                }
                cands.sort_unstable_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
                cands
                    .iter()
                    .find(|&&(_, q)| sides.on_u_side(q as usize) == want_u_side)
                    .map(|&(c, q)| (c, q as usize))
            };
        let cu = best_from(u, false, adj);
        let cv = best_from(v, true, adj);
        let pick = match (cu, cv) {
            (Some(a), Some(b)) => Some(if a.0 <= b.0 { (u, a.1) } else { (v, b.1) }),
            (Some(a), None) => Some((u, a.1)),
            (None, Some(b)) => Some((v, b.1)),
            (None, None) => None,
        };
        let (a, b) = match pick {
            Some(p) => {
                replaced += 1;
                p
            }
            None => (u, v),
        };
        sides.link(a, b);
        adj[a].push(b as u32);
        adj[b].push(a as u32);
    }
    Ok(replaced)
}

#[cfg(test)]
mod tests {
    use super::super::boundary::Boundaries;
    use super::super::cost::{CostKind, CostModel};
    use super::super::{OmegaSource, graph, point_field, spatial};
    use super::*;
    use crate::maps::{DecodeLimits, DirectionMap, FabricSize, examples};
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Algorithm 2 as the thesis states it, with sides from a full
    /// breadth-first labelling of u's part after every cut and the minimum
    /// over every across-the-cut candidate: slow and plainly right.
    fn reference_cleanup(inp: &TreeInput, off: &[(u32, u32)], adj: &mut [Vec<u32>]) -> usize {
        let pts = inp.points;
        let maxdeg = inp.max_degree.max(1);
        let n = pts.len();
        let mut replaced = 0;
        for &(u, v) in off {
            let (u, v) = (u as usize, v as usize);
            if !adj[u].contains(&(v as u32)) {
                continue;
            }
            adj[u].retain(|&x| x != v as u32);
            adj[v].retain(|&x| x != u as u32);
            let mut with_u = vec![false; n];
            with_u[u] = true;
            let mut queue = VecDeque::from([u]);
            while let Some(x) = queue.pop_front() {
                for &y in &adj[x] {
                    if !with_u[y as usize] {
                        with_u[y as usize] = true;
                        queue.push_back(y as usize);
                    }
                }
            }
            assert!(!with_u[v], "a tree edge's ends are on different sides");
            let best_from = |a: usize, want_u: bool| -> Option<(f64, usize)> {
                if adj[a].len() >= maxdeg {
                    return None;
                }
                inp.nb
                    .of(a)
                    .iter()
                    .map(|&q| q as usize)
                    .filter(|&q| with_u[q] == want_u && adj[q].len() < maxdeg)
                    .map(|q| (inp.cost.aniso_only(pts, a, q), q))
                    .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)))
            };
            let pick = match (best_from(u, false), best_from(v, true)) {
                (Some(a), Some(b)) if a.0 <= b.0 => Some((a.0, u, a.1)),
                (Some(_), Some(b)) => Some((b.0, v, b.1)),
                (Some(a), None) => Some((a.0, u, a.1)),
                (None, Some(b)) => Some((b.0, v, b.1)),
                (None, None) => None,
            };
            let (a, b) = match pick {
                Some((w, a, b)) if w < inp.cost.aniso_only(pts, u, v) => {
                    replaced += 1;
                    (a, b)
                }
                _ => (u, v),
            };
            adj[a].push(b as u32);
            adj[b].push(a as u32);
        }
        replaced
    }

    struct Instance {
        points: Vec<[f64; 2]>,
        nb: graph::Neighbours,
        bridges: Vec<graph::Bridge>,
        cost: CostModel,
    }

    /// Uniform or clustered points on a 100 × 100 mm fabric, the named
    /// example direction map, optionally the circles' no-go boundaries
    /// (which force jump bridges).
    fn instance(seed: u64, n: usize, map: &str, radius: f64, k: usize, walls: bool) -> Instance {
        let fabric = FabricSize::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let clustered = rng.random_bool(0.3);
        let points: Vec<[f64; 2]> = (0..n)
            .map(|_| {
                if clustered {
                    let c = [rng.random_range(10.0..90.0), rng.random_range(10.0..90.0)];
                    let c = [
                        (c[0] / 30.0_f64).round() * 30.0 + 5.0,
                        (c[1] / 30.0_f64).round() * 30.0 + 5.0,
                    ];
                    [
                        c[0] + rng.random_range(-4.0..4.0),
                        c[1] + rng.random_range(-4.0..4.0),
                    ]
                } else {
                    [rng.random_range(0.01..99.99), rng.random_range(0.01..99.99)]
                }
            })
            .collect();
        let png = examples::png(map, 64).unwrap();
        let dir = DirectionMap::from_png(&png, fabric, &DecodeLimits::default()).unwrap();
        let (axis, omega) = point_field(&points, Some(&dir), OmegaSource::Global(0.0));
        let bounds = if walls {
            Boundaries::new(&examples::circle_boundaries(fabric, 12, 1.0)).unwrap()
        } else {
            Boundaries::default()
        };
        let grid = spatial::Grid::new(&points, 2.0);
        let nb =
            graph::neighbours(&points, &grid, radius, k, &bounds, &AtomicBool::new(false)).unwrap();
        let bridges = graph::bridges(&points, &nb, &bounds, 12.1);
        let cost = CostModel {
            kind: CostKind::Thesis,
            ln_alpha: 2f64.ln(),
            ln_beta: 1.5f64.ln(),
            axis,
            omega,
        };
        Instance {
            points,
            nb,
            bridges,
            cost,
        }
    }

    fn same_output(a: &TreeOutput, b: &TreeOutput) -> bool {
        a.root == b.root
            && a.edges == b.edges
            && a.off_direction_before == b.off_direction_before
            && a.replaced == b.replaced
    }

    const MAPS: [&str; 6] = [
        "horizontal",
        "vertical",
        "concentric",
        "radial",
        "circles-tangent",
        "circles-normal",
    ];

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// The link-cut cleanup gives exactly the plan of the reference.
        #[test]
        fn cleanup_matches_the_breadth_first_reference(
            seed in any::<u64>(),
            n in 20usize..1500,
            map in 0usize..MAPS.len(),
            radius in 1.5f64..6.0,
            k in 3usize..33,
            max_degree in 2usize..9,
            walls in any::<bool>(),
            start in 0.0f64..1.0,
        ) {
            let inst = instance(seed, n, MAPS[map], radius, k, walls);
            let inp = TreeInput {
                points: &inst.points,
                nb: &inst.nb,
                bridges: &inst.bridges,
                cost: &inst.cost,
                start: (start * n as f64) as usize,
                max_degree,
                cleanup: true,
            };
            let cancel = AtomicBool::new(false);
            let fast = plan_tree(&inp, &cancel);
            let slow = plan_tree_with(&inp, &cancel, |off, adj, _| Ok(reference_cleanup(&inp, off, adj)));
            // Growth (shared by both) spans under any cap of two or more.
            let (fast, slow) = (fast.unwrap(), slow.unwrap());
            prop_assert!(same_output(&fast, &slow), "replaced {} vs {}", fast.replaced, slow.replaced);
            prop_assert_eq!(fast.edges.len() + 1, n);
        }
    }

    #[test]
    fn cleanup_matches_the_reference_on_a_large_horizontal_plan() {
        // The bench's case in small: uniform points, horizontal map,
        // chain-like trees where both sides of a cut are large.
        for seed in 0..3 {
            let inst = instance(seed * 2 + 1, 6000, "horizontal", 5.0, 32, false);
            let inp = TreeInput {
                points: &inst.points,
                nb: &inst.nb,
                bridges: &inst.bridges,
                cost: &inst.cost,
                start: 17,
                max_degree: 6,
                cleanup: true,
            };
            let cancel = AtomicBool::new(false);
            let fast = plan_tree(&inp, &cancel).unwrap();
            let slow = plan_tree_with(&inp, &cancel, |off, adj, _| {
                Ok(reference_cleanup(&inp, off, adj))
            })
            .unwrap();
            assert!(fast.off_direction_before > 0 && fast.replaced > 0);
            assert!(same_output(&fast, &slow), "seed {seed}");
        }
    }

    /// Checks a tree plan against the bare definition: n − 1 edges, no
    /// cycle (so one spanning tree), every point reached, no point with
    /// more than `cap` edges, and every stitch a candidate pair or a
    /// stitch bridge (anything else must be a jump).
    fn assert_capped_spanning_tree(
        points: usize,
        edges: &[PlanEdge],
        cap: usize,
        is_stitch_link: impl Fn(usize, usize) -> bool,
        what: &str,
    ) {
        assert_eq!(edges.len() + 1, points, "{what}: edge count");
        let mut uf = graph::UnionFind::new(points);
        let mut degree = vec![0usize; points];
        for e in edges {
            assert!(uf.union(e.from, e.to), "{what}: cycle at {e:?}");
            degree[e.from] += 1;
            degree[e.to] += 1;
            if e.kind == EdgeKind::Stitch {
                assert!(
                    is_stitch_link(e.from, e.to),
                    "{what}: {e:?} is no stitch link"
                );
            }
        }
        let r = uf.find(0);
        assert!(
            (0..points).all(|i| uf.find(i) == r),
            "{what}: not every point reached"
        );
        let worst = degree.iter().max().copied().unwrap_or(0);
        assert!(worst <= cap, "{what}: a point has {worst} edges, cap {cap}");
    }

    #[test]
    fn cap_two_growth_reaches_every_point_on_sparse_points() {
        // Sparse points (20–200 on 100 × 100 mm, small radius, few
        // neighbours) under a cap of 2: the plain growth strands points
        // here (their only link a bridge to a full point), which once
        // came out as "tree growth reached 28 of 29 points".
        let mut stranded = 0;
        for seed in 0..60u64 {
            let n = 20 + (seed as usize * 37) % 180;
            let radius = 1.5 + (seed % 4) as f64;
            let inst = instance(
                seed,
                n,
                MAPS[seed as usize % MAPS.len()],
                radius,
                6,
                seed % 3 == 0,
            );
            for cleanup in [false, true] {
                let inp = TreeInput {
                    points: &inst.points,
                    nb: &inst.nb,
                    bridges: &inst.bridges,
                    cost: &inst.cost,
                    start: seed as usize % n,
                    max_degree: 2,
                    cleanup,
                };
                let cancel = AtomicBool::new(false);
                let mut bridge_adj = vec![Vec::new(); n];
                for b in &inst.bridges {
                    bridge_adj[b.a].push((b.b as u32, b.kind));
                    bridge_adj[b.b].push((b.a as u32, b.kind));
                }
                // Plans the plain growth finishes are kept as they were,
                // overfilled points and all; the cap binds the others.
                let plain = grow(&inp, &bridge_adj, 2, inp.start, false, &cancel).unwrap();
                let cap = if plain.order.len() < n {
                    stranded += 1;
                    2
                } else {
                    n
                };
                let out =
                    plan_tree(&inp, &cancel).unwrap_or_else(|e| panic!("seed {seed}, n {n}: {e}"));
                assert_eq!(out.root, inp.start);
                let stitch_link = |a: usize, b: usize| {
                    inst.nb.of(a).contains(&(b as u32))
                        || inst.bridges.iter().any(|x| {
                            x.kind == BridgeKind::Stitch
                                && ((x.a, x.b) == (a, b) || (x.a, x.b) == (b, a))
                        })
                };
                assert_capped_spanning_tree(
                    n,
                    &out.edges,
                    cap,
                    stitch_link,
                    &format!("seed {seed}"),
                );
            }
        }
        assert!(
            stranded >= 20,
            "only {stranded} runs exercised the stranded case"
        );
    }

    #[test]
    fn cap_one_refuses_by_naming_max_penetrations() {
        // One edge per point cannot join three or more points; where the
        // plain growth does not get through by overfilling, the error must
        // say which limit and what to do.
        let mut refused = 0;
        for seed in 0..20u64 {
            let inst = instance(seed, 40, "horizontal", 2.0, 6, false);
            let inp = TreeInput {
                points: &inst.points,
                nb: &inst.nb,
                bridges: &inst.bridges,
                cost: &inst.cost,
                start: 0,
                max_degree: 1,
                cleanup: false,
            };
            if let Err(e) = plan_tree(&inp, &AtomicBool::new(false)) {
                assert_eq!(
                    e,
                    PlanningError::DegreeCap {
                        max_degree: 1,
                        points: 40
                    }
                );
                let msg = e.to_string();
                assert!(
                    msg.starts_with("max_penetrations:") && msg.contains("raise max_penetrations"),
                    "{msg}"
                );
                refused += 1;
            }
        }
        assert!(refused > 0, "no seed reached the refusal");
    }

    #[test]
    fn pipeline_with_four_penetrations_spans_sparse_points() {
        // The public path: max_penetrations = 4 gives a node cap of 2.
        let fabric = FabricSize::default();
        let png = examples::png("concentric", 64).unwrap();
        let dir = DirectionMap::from_png(&png, fabric, &DecodeLimits::default()).unwrap();
        let mut stranded = 0;
        for seed in 0..12u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
            let n = rng.random_range(25..120);
            let points: Vec<[f64; 2]> = (0..n)
                .map(|_| [rng.random_range(1.0..99.0), rng.random_range(1.0..99.0)])
                .collect();
            let cfg = super::super::PlanningConfig {
                radius_mm: 4.0,
                max_neighbours: 6,
                limits: crate::needle::MachineLimits {
                    max_penetrations: 4,
                    ..Default::default()
                },
                seed,
                ..Default::default()
            };
            let plan = super::super::plan_stitches(
                &points,
                &fabric,
                Some(&dir),
                &cfg,
                &AtomicBool::new(false),
            )
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            // Whether the plain growth strands points here (then the cap
            // binds), on the pipeline's own candidate graph.
            let grid = spatial::Grid::new(&points, 2.0);
            let none = Boundaries::default();
            let nb = graph::neighbours(
                &points,
                &grid,
                cfg.radius_mm,
                cfg.max_neighbours,
                &none,
                &AtomicBool::new(false),
            )
            .unwrap();
            let bridges = graph::bridges(&points, &nb, &none, cfg.limits.max_stitch_mm);
            let mut bridge_adj = vec![Vec::new(); n];
            for b in &bridges {
                bridge_adj[b.a].push((b.b as u32, b.kind));
                bridge_adj[b.b].push((b.a as u32, b.kind));
            }
            let cost = CostModel {
                kind: cfg.cost,
                ln_alpha: cfg.alpha.ln(),
                ln_beta: cfg.beta.ln(),
                axis: plan.axis.clone(),
                omega: plan.omega.clone(),
            };
            let inp = TreeInput {
                points: &points,
                nb: &nb,
                bridges: &bridges,
                cost: &cost,
                start: plan.root,
                max_degree: 2,
                cleanup: true,
            };
            let plain = grow(
                &inp,
                &bridge_adj,
                2,
                plan.root,
                false,
                &AtomicBool::new(false),
            )
            .unwrap();
            let cap = if plain.order.len() < n {
                stranded += 1;
                2
            } else {
                n
            };
            // Without a boundary, a stitch is any move the machine can
            // sew; longer ones must be jumps.
            let sewable = |a: usize, b: usize| {
                let (p, q) = (points[a], points[b]);
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() <= cfg.limits.max_stitch_mm
            };
            assert_capped_spanning_tree(n, &plan.edges, cap, sewable, &format!("seed {seed}"));
        }
        assert!(
            stranded >= 3,
            "only {stranded} plans exercised the stranded case"
        );
    }
}
