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
//! in one piece.
//!
//! Cleanup: for each off-direction stitch (u, v) (more than 45° from n at
//! u), remove it, decide for the neighbours of u and v which side they are
//! on by two breadth-first searches run in lockstep that stop as soon as
//! every asked point is labelled or one side is exhausted (so the cost is
//! bounded by the smaller side, never a whole-tree DFS), take the cheapest
//! reconnection from u or v to the other side (getBestNode) and keep it if
//! it costs less than the removed stitch.
//!
//! Not here: the Euler walk (see `walk`) and TSP tours (see `tsp`).

use super::cost::CostModel;
use super::graph::{Bridge, BridgeKind, Neighbours};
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
    let mut in_tree = vec![false; n];
    let mut parent = vec![NONE; n];
    let mut d = vec![f64::INFINITY; n];
    let mut deg = vec![0u32; n];
    let mut heap = BinaryHeap::new();
    let mut jumps: VecDeque<(u32, u32)> = VecDeque::new();
    let mut starved: Vec<u32> = Vec::new();
    let mut order: Vec<u32> = Vec::with_capacity(n);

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

    let root = inp.start.min(n.saturating_sub(1));
    if n == 0 {
        return Ok(TreeOutput {
            root: 0,
            edges: Vec::new(),
            off_direction_before: 0,
            replaced: 0,
        });
    }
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
            if !in_tree[v as usize] {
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
        // holds the line).
        let mut progressed = false;
        while let Some(v) = starved.pop() {
            let v = v as usize;
            if in_tree[v] {
                continue;
            }
            let best = inp
                .nb
                .of(v)
                .iter()
                .map(|&u| u as usize)
                .filter(|&u| in_tree[u])
                .map(|u| {
                    let pred = (parent[u] != NONE).then_some(parent[u] as usize);
                    (d[u] + inp.cost.stitch(pts, pred, u, v), u)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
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
        if !progressed {
            break;
        }
    }
    if order.len() != n {
        // Bridges make the graph connected, so this cannot happen; refuse
        // to return a non-spanning plan rather than panic.
        return Err(PlanningError::Internal(format!(
            "tree growth reached {} of {n} points",
            order.len()
        )));
    }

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

    // Algorithm 2 on an undirected adjacency.
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    for &v in &order {
        let u = parent[v as usize];
        if u != NONE {
            adj[u as usize].push(v);
            adj[v as usize].push(u);
        }
    }
    let mut label = vec![0u8; n];
    let mut stamp = vec![0u32; n];
    let mut query = vec![0u32; n];
    let mut round = 0u32;
    let mut replaced = 0usize;
    let mut qa: Vec<u32> = Vec::new();
    let mut qb: Vec<u32> = Vec::new();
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
        round += 1;
        let mut pending = 0usize;
        for &q in inp.nb.of(u).iter().chain(inp.nb.of(v)) {
            if query[q as usize] != round {
                query[q as usize] = round;
                pending += 1;
            }
        }
        // Lockstep BFS: side 1 from u, side 2 from v.
        qa.clear();
        qb.clear();
        let (mut ha, mut hb) = (0usize, 0usize);
        let mark =
            |x: usize, side: u8, pending: &mut usize, stamp: &mut [u32], label: &mut [u8]| {
                stamp[x] = round;
                label[x] = side;
                if query[x] == round {
                    *pending -= 1;
                }
            };
        mark(u, 1, &mut pending, &mut stamp, &mut label);
        mark(v, 2, &mut pending, &mut stamp, &mut label);
        qa.push(u as u32);
        qb.push(v as u32);
        let exhausted_side = loop {
            if pending == 0 {
                break 0u8;
            }
            if ha == qa.len() {
                break 1;
            }
            if hb == qb.len() {
                break 2;
            }
            let x = qa[ha] as usize;
            ha += 1;
            for &y in &adj[x] {
                if stamp[y as usize] != round {
                    mark(y as usize, 1, &mut pending, &mut stamp, &mut label);
                    qa.push(y);
                }
            }
            let x = qb[hb] as usize;
            hb += 1;
            for &y in &adj[x] {
                if stamp[y as usize] != round {
                    mark(y as usize, 2, &mut pending, &mut stamp, &mut label);
                    qb.push(y);
                }
            }
        };
        let side_of = |x: usize| -> u8 {
            if stamp[x] == round {
                label[x]
            } else {
                // Unlabelled: on the side that was not exhausted.
                if exhausted_side == 1 { 2 } else { 1 }
            }
        };
        let best_from = |a: usize, other: u8| -> Option<(f64, usize)> {
            if adj[a].len() >= maxdeg {
                return None;
            }
            inp.nb
                .of(a)
                .iter()
                .map(|&q| q as usize)
                .filter(|&q| side_of(q) == other && adj[q].len() < maxdeg)
                .map(|q| (inp.cost.aniso_only(pts, a, q), q))
                .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)))
        };
        let cu = best_from(u, 2);
        let cv = best_from(v, 1);
        let pick = match (cu, cv) {
            (Some(a), Some(b)) => Some(if a.0 <= b.0 {
                (a.0, u, a.1)
            } else {
                (b.0, v, b.1)
            }),
            (Some(a), None) => Some((a.0, u, a.1)),
            (None, Some(b)) => Some((b.0, v, b.1)),
            (None, None) => None,
        };
        let old = inp.cost.aniso_only(pts, u, v);
        let (a, b) = match pick {
            Some((w1, nu, nv)) if w1 < old => {
                replaced += 1;
                (nu, nv)
            }
            _ => (u, v),
        };
        adj[a].push(b as u32);
        adj[b].push(a as u32);
    }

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
