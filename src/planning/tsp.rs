//! The TSP planner (thesis §3.1.5): the thesis' greedy construction on the
//! chosen cost, then 2-opt and Or-opt local search with neighbour lists and
//! don't-look bits (a work queue of points whose surroundings changed),
//! never the O(N²) all-pairs loop; then an iterated local search under a
//! fixed, seeded budget: a double bridge of short consecutive segments, the
//! local search from its eight endpoints, kept only if the cycle got
//! cheaper and otherwise rolled back from a log of the array writes. It is
//! no Lin–Kernighan (no deeper moves than Or-opt) and gives no bound.
//!
//! The tour is optimised as a cycle on the symmetric node cost of
//! [`CostModel::node`] (for `length` that is exactly the tour length; for
//! the thesis cost it is the mean of the two traversal directions, so a
//! reversal changes only the cut junctions and every move is evaluated in
//! O(1)), then cut at its worst edge into the needle path. Edges that touch
//! a no-go boundary carry a large penalty, so moves never add one; those
//! the greedy could not avoid stay and become trimmed jumps. A tour edge
//! within `sew_within` (the neighbour radius or the longest stitch,
//! whichever is larger) is sewn, split by the walk where it is longer than
//! the machine's stitch; a longer one is a jump, and under the thesis cost
//! it is priced as one (`JUMP_COST`, above any stitch), not by eq. 3.5,
//! which tends to 0 with length (and with β > α grows without bound along
//! the axis).
//!
//! The array representation (reversing the shorter side) is adequate up to
//! some 10⁵ points. This module does not know about needle events.

use super::boundary::Boundaries;
use super::cost::{CostKind, CostModel};
use super::graph::Neighbours;
use super::spatial::Grid;
use super::{EdgeKind, PlanEdge, PlanningError};
use rand::{Rng, SeedableRng};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

/// Penalty (cost units) of an edge that touches a boundary.
const CROSSING_PENALTY: f64 = 1e6;

pub struct TspInput<'a> {
    pub points: &'a [[f64; 2]],
    pub grid: &'a Grid,
    /// Candidate stitches for the greedy step.
    pub nb: &'a Neighbours,
    /// Nearest neighbours (sorted by distance) for the local search.
    pub near: &'a [Vec<u32>],
    pub cost: &'a CostModel,
    pub boundaries: &'a Boundaries,
    pub start: usize,
    /// Longest tour edge sewn as a stitch (the walk splits one longer than
    /// the machine's longest stitch, as it does the tree's); longer ones
    /// are jumps. The pipeline passes the larger of the neighbour radius
    /// and the longest stitch.
    pub sew_within: f64,
    /// Double-bridge kicks of the iterated local search (0: plain local
    /// search); [`default_kicks`] is what the pipeline uses.
    pub kicks: usize,
    /// Seed of the kicks' positions.
    pub seed: u64,
}

#[derive(Debug, Clone)]
pub struct TspOutput {
    /// Visiting order (a path through every point).
    pub order: Vec<usize>,
    /// Consecutive pairs of `order` with their kind.
    pub edges: Vec<PlanEdge>,
    /// Cycle cost after the greedy step and after local search.
    pub greedy_cost: f64,
    pub final_cost: f64,
    /// Improving 2-opt / Or-opt moves kept (those of rejected kicks are
    /// rolled back and not counted).
    pub moves: usize,
    /// Kicks whose local search ended below the cost before the kick.
    pub kicks_accepted: usize,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The thesis' greedy: from the start, always take the cheapest unvisited
/// candidate; when none is left within the radius, go to the nearest
/// unvisited point (a jump).
pub fn greedy(inp: &TspInput, cancel: &AtomicBool) -> Result<Vec<usize>, PlanningError> {
    let pts = inp.points;
    let n = pts.len();
    let mut visited = vec![false; n];
    let mut alive: Vec<u32> = (0..inp.grid.cell_count())
        .map(|c| inp.grid.cell_items(c).len() as u32)
        .collect();
    let mut order = Vec::with_capacity(n);
    if n == 0 {
        return Ok(order);
    }
    let mut cur = inp.start.min(n - 1);
    let mut pred: Option<usize> = None;
    loop {
        visited[cur] = true;
        alive[inp.grid.cell_of(pts[cur])] -= 1;
        order.push(cur);
        if order.len() == n {
            break;
        }
        if order.len().is_multiple_of(4096) && cancel.load(Ordering::Relaxed) {
            return Err(PlanningError::Cancelled);
        }
        let next = inp
            .nb
            .of(cur)
            .iter()
            .map(|&v| v as usize)
            .filter(|&v| !visited[v])
            .map(|v| (inp.cost.stitch(pts, pred, cur, v), v))
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
            .map(|(_, v)| v);
        let next = match next {
            Some(v) => v,
            None => match inp
                .grid
                .nearest_alive(pts, pts[cur], &alive, |j| !visited[j])
            {
                Some(v) => v,
                None => break,
            },
        };
        pred = Some(cur);
        cur = next;
    }
    Ok(order)
}

/// A cyclic tour in an array with positions.
struct Tour {
    t: Vec<u32>,
    pos: Vec<u32>,
    /// (position, previous occupant) of every write while `logging`, so
    /// that a rejected kick and its local search can be rolled back in time
    /// proportional to what they changed, not to N.
    log: Vec<(u32, u32)>,
    logging: bool,
}

impl Tour {
    fn new(order: &[usize], n: usize) -> Tour {
        let mut pos = vec![0u32; n];
        for (i, &c) in order.iter().enumerate() {
            pos[c] = i as u32;
        }
        Tour {
            t: order.iter().map(|&c| c as u32).collect(),
            pos,
            log: Vec::new(),
            logging: false,
        }
    }
    fn n(&self) -> usize {
        self.t.len()
    }
    fn next(&self, x: usize) -> usize {
        let p = self.pos[x] as usize + 1;
        self.t[if p == self.n() { 0 } else { p }] as usize
    }
    fn prev(&self, x: usize) -> usize {
        let p = self.pos[x] as usize;
        self.t[if p == 0 { self.n() - 1 } else { p - 1 }] as usize
    }
    fn step(&self, x: usize, fwd: bool) -> usize {
        if fwd { self.next(x) } else { self.prev(x) }
    }
    fn at(&self, p: usize) -> usize {
        self.t[p % self.n()] as usize
    }
    fn put(&mut self, p: usize, c: u32) {
        if self.logging {
            self.log.push((p as u32, self.t[p]));
        }
        self.t[p] = c;
        self.pos[c as usize] = p as u32;
    }
    /// Roll back every logged write, newest first.
    fn undo(&mut self) {
        while let Some((p, c)) = self.log.pop() {
            self.t[p as usize] = c;
            self.pos[c as usize] = p;
        }
    }
    /// Elements that `reverse(i, j)` moves.
    fn reverse_cost(&self, i: usize, j: usize) -> usize {
        let n = self.n();
        let len = (j + n - i) % n + 1;
        len.min(n - len)
    }
    /// Reverse the path from position i forward to position j (inclusive),
    /// or the complementary path when that is shorter (same cycle).
    fn reverse(&mut self, i: usize, j: usize) {
        let n = self.n();
        let len = (j + n - i) % n + 1;
        let (mut a, mut b, len) = if 2 * len > n {
            ((j + 1) % n, (i + n - 1) % n, n - len)
        } else {
            (i, j, len)
        };
        for _ in 0..len / 2 {
            let (x, y) = (self.t[a], self.t[b]);
            self.put(a, y);
            self.put(b, x);
            a = if a + 1 == n { 0 } else { a + 1 };
            b = if b == 0 { n - 1 } else { b - 1 };
        }
    }
    /// Elements that `two_opt(x, y, z, w)` moves.
    fn two_opt_cost(&self, x: usize, y: usize, z: usize) -> usize {
        if self.next(x) == y {
            self.reverse_cost(self.pos[y] as usize, self.pos[z] as usize)
        } else {
            self.reverse_cost(self.pos[z] as usize, self.pos[y] as usize)
        }
    }
    /// Replace edges (x, y), (z, w) by (x, z), (y, w), where y follows x and
    /// w follows z in one reading direction.
    fn two_opt(&mut self, x: usize, y: usize, z: usize, w: usize) {
        if self.next(x) == y {
            debug_assert_eq!(self.next(z), w);
            self.reverse(self.pos[y] as usize, self.pos[z] as usize);
        } else {
            debug_assert_eq!(self.prev(x), y);
            debug_assert_eq!(self.prev(z), w);
            self.reverse(self.pos[z] as usize, self.pos[y] as usize);
        }
    }
    /// The eight endpoints of a double bridge after position `p`: segments
    /// X, Y, Z of `l[0]`, `l[1]`, `l[2]` points, in the order
    /// a, x0, x1, y0, y1, z0, z1, f (a before X, f after Z).
    fn bridge_ends(&self, p: usize, l: [usize; 3]) -> [usize; 8] {
        let m = l[0] + l[1] + l[2];
        [
            self.at(p),
            self.at(p + 1),
            self.at(p + l[0]),
            self.at(p + l[0] + 1),
            self.at(p + l[0] + l[1]),
            self.at(p + l[0] + l[1] + 1),
            self.at(p + m),
            self.at(p + m + 1),
        ]
    }
    /// Double bridge: … a X Y Z f …  →  … a Z Y X f … (no segment reversed;
    /// all four junctions replaced, a move no sequence of improving 2-opt
    /// and Or-opt moves undoes easily). Needs l[0] + l[1] + l[2] + 2 ≤ N.
    fn double_bridge(&mut self, p: usize, l: [usize; 3], buf: &mut Vec<u32>) {
        let m = l[0] + l[1] + l[2];
        buf.clear();
        buf.extend((1..=m).map(|k| self.at(p + k) as u32));
        let (x, rest) = buf.split_at(l[0]);
        let (y, z) = rest.split_at(l[1]);
        let n = self.n();
        for (k, &c) in z.iter().chain(y).chain(x).enumerate() {
            self.put((p + 1 + k) % n, c);
        }
    }
}

struct Local<'a> {
    pts: &'a [[f64; 2]],
    cost: &'a CostModel,
    boundaries: &'a Boundaries,
    /// Edges longer than this are jumps in the needle path (`sew_within`).
    jump_len: f64,
    /// What a jump costs ([`jump_price`]).
    jump_cost: f64,
    /// Node costs already computed (thesis cost only).
    memo: NodeMemo,
}

/// Node costs by their three points, (l, x, r) → [`Local::node`]: a
/// direct-mapped table whose slots hold the whole key, so a hit is exact,
/// and never stale (a node's cost depends on nothing but its three points
/// and the fixed cost model).
///
/// Why: under the thesis cost every node costs four or five `exp`s, and
/// the local search has no metric bound to stop its neighbour loops early,
/// so it evaluated the same nodes over and over: the tour's current nodes
/// in every move's delta, and an Or-opt's p and nx for every insertion
/// point it tries (1 000 points on the flat map: ≈ 37 s, 90 % in `node`
/// and `exp`).
struct NodeMemo {
    slots: Vec<std::cell::Cell<(u32, u32, u32, f64)>>,
}

/// log₂ of the memo's slots: 8 192 × 24 bytes stays in a core's L2 cache.
const MEMO_BITS: u32 = 13;

impl NodeMemo {
    fn new() -> NodeMemo {
        NodeMemo {
            slots: vec![std::cell::Cell::new((u32::MAX, u32::MAX, u32::MAX, 0.0)); 1 << MEMO_BITS],
        }
    }

    fn slot(&self, l: u32, x: u32, r: u32) -> &std::cell::Cell<(u32, u32, u32, f64)> {
        let h = u64::from(l).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ u64::from(x).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ u64::from(r).wrapping_mul(0x1656_67B1_9E37_79F9);
        &self.slots[(h >> (64 - MEMO_BITS)) as usize]
    }
}

/// The price of a jump: `JUMP_COST` times the largest magnitude a stitch
/// of at most `jump_len` can cost under eq. 3.5 (1 when β ≤ α, else
/// e^{(ln β − ln α)·jump_len}), so that a jump stays dearer than any
/// stitch it could be traded for whatever α and β.
fn jump_price(cost: &CostModel, jump_len: f64) -> f64 {
    let growth = (cost.ln_beta - cost.ln_alpha).max(-cost.ln_alpha).max(0.0);
    JUMP_COST * (growth * jump_len).exp().min(1e100)
}

/// What a jump costs the thesis tour, in units of the dearest stitch
/// (`jump_price`; every stitch costs at most 0), plus a little per mm so
/// that of two jumps the shorter wins. Eq. 3.5 itself tends to 0 with length,
/// so a jump looked no worse than a poor stitch (500 points on the flat
/// map: 95 jumps, against none from the tree planner), and with β > α its
/// aligned term grows like e^{(ln β − ln α)·len}, so long aligned jumps
/// looked ever better and the search chased round-off (calibrate's
/// α = e, β = e^1.5: 400 points did not finish in 85 s).
const JUMP_COST: f64 = 4.0;
const JUMP_COST_PER_MM: f64 = 0.01;

impl<'a> Local<'a> {
    /// The search's view of a tour on `pts`: edges longer than `jump_len`
    /// are jumps, priced by [`jump_price`].
    fn new(
        pts: &'a [[f64; 2]],
        cost: &'a CostModel,
        boundaries: &'a Boundaries,
        jump_len: f64,
    ) -> Local<'a> {
        Local {
            pts,
            cost,
            boundaries,
            jump_len,
            jump_cost: jump_price(cost, jump_len),
            memo: NodeMemo::new(),
        }
    }
}

impl Local<'_> {
    fn penalty(&self, a: usize, b: usize) -> f64 {
        if !self.boundaries.is_empty() && self.boundaries.blocks(self.pts[a], self.pts[b]) {
            CROSSING_PENALTY
        } else {
            0.0
        }
    }
    /// The cost of edge (a, b) as a jump, if it is one under the thesis
    /// cost (the length cost prices every edge by its length already).
    fn jump(&self, a: usize, b: usize) -> Option<f64> {
        if self.cost.kind != CostKind::Thesis {
            return None;
        }
        let d = dist(self.pts[a], self.pts[b]);
        (d > self.jump_len).then_some(self.jump_cost * (1.0 + JUMP_COST_PER_MM * d))
    }
    fn node(&self, l: usize, x: usize, r: usize) -> f64 {
        if self.cost.kind == CostKind::Length {
            return self.node_uncached(l, x, r);
        }
        // Point indices fit u32 (the planner's point limit is far below).
        let key = (l as u32, x as u32, r as u32);
        let slot = self.memo.slot(key.0, key.1, key.2);
        let (a, b, c, v) = slot.get();
        if (a, b, c) == key {
            return v;
        }
        let v = self.node_uncached(l, x, r);
        slot.set((key.0, key.1, key.2, v));
        v
    }
    fn node_uncached(&self, l: usize, x: usize, r: usize) -> f64 {
        let pen = 0.5 * (self.penalty(l, x) + self.penalty(x, r));
        let c = match (self.jump(l, x), self.jump(x, r)) {
            (None, None) => self.cost.node(self.pts, l, x, r),
            (Some(jl), None) => 0.5 * jl + self.cost.half(self.pts, x, r),
            (None, Some(jr)) => 0.5 * jr + self.cost.half(self.pts, x, l),
            (Some(jl), Some(jr)) => 0.5 * (jl + jr),
        };
        c + pen
    }
    /// Change of the cycle cost when `removed` edges are replaced by
    /// `added` ones (every affected node's two neighbours recomputed).
    fn delta(&self, tour: &Tour, removed: &[(usize, usize)], added: &[(usize, usize)]) -> f64 {
        if self.cost.kind == CostKind::Length {
            // Per-edge cost: the node sums below reduce to this, at a
            // fraction of the work (most of the search's time otherwise).
            let w = |&(a, b): &(usize, usize)| dist(self.pts[a], self.pts[b]) + self.penalty(a, b);
            return added.iter().map(w).sum::<f64>() - removed.iter().map(w).sum::<f64>();
        }
        let mut nodes: [usize; 12] = [usize::MAX; 12];
        let mut k = 0;
        for &(a, b) in removed.iter().chain(added) {
            for x in [a, b] {
                if !nodes[..k].contains(&x) {
                    nodes[k] = x;
                    k += 1;
                }
            }
        }
        let mut d = 0.0;
        for &x in &nodes[..k] {
            let old = [tour.prev(x), tour.next(x)];
            let mut nb: [usize; 2] = old;
            for &(a, b) in removed {
                let o = if a == x {
                    b
                } else if b == x {
                    a
                } else {
                    continue;
                };
                if nb[0] == o {
                    nb[0] = usize::MAX;
                } else if nb[1] == o {
                    nb[1] = usize::MAX;
                }
            }
            for &(a, b) in added {
                let o = if a == x {
                    b
                } else if b == x {
                    a
                } else {
                    continue;
                };
                if nb[0] == usize::MAX {
                    nb[0] = o;
                } else if nb[1] == usize::MAX {
                    nb[1] = o;
                }
            }
            if nb[0] == usize::MAX || nb[1] == usize::MAX {
                return f64::INFINITY;
            }
            d += self.node(nb[0], x, nb[1]) - self.node(old[0], x, old[1]);
        }
        d
    }
    fn total(&self, tour: &Tour) -> f64 {
        (0..tour.n())
            .map(|i| {
                let x = tour.t[i] as usize;
                self.node(tour.prev(x), x, tour.next(x))
            })
            .sum()
    }
}

const EPS: f64 = 1e-10;

/// The local search's work queue (points whose surroundings changed), kept
/// between calls so that the iterated search does not allocate per kick.
struct Work {
    queue: VecDeque<u32>,
    queued: Vec<bool>,
}

impl Work {
    fn new(n: usize) -> Work {
        Work {
            queue: VecDeque::new(),
            queued: vec![false; n],
        }
    }
}

fn push(q: &mut VecDeque<u32>, queued: &mut [bool], xs: &[usize]) {
    for &x in xs {
        if !queued[x] {
            queued[x] = true;
            q.push_back(x as u32);
        }
    }
}

/// 2-opt and Or-opt (segments of 1–3 points, both orientations) from the
/// `seeds` until no move improves, skipping moves that would move more than
/// `max_rev` array elements. Returns the number of moves applied and the sum
/// of their cost changes (≤ 0).
#[allow(clippy::too_many_arguments)]
fn local_search(
    tour: &mut Tour,
    lc: &Local,
    near: &[Vec<u32>],
    metric: bool,
    work: &mut Work,
    seeds: &[usize],
    max_rev: usize,
    cancel: &AtomicBool,
) -> Result<(usize, f64), PlanningError> {
    let n = tour.n();
    if n < 5 {
        return Ok((0, 0.0));
    }
    let pts = lc.pts;
    let Work { queue, queued } = work;
    let queue: &mut VecDeque<u32> = queue;
    let queued: &mut [bool] = queued;
    push(queue, queued, seeds);
    let mut moves = 0usize;
    let mut change = 0.0;
    let mut steps = 0usize;
    while let Some(a) = queue.pop_front() {
        let a = a as usize;
        queued[a] = false;
        steps += 1;
        if steps.is_multiple_of(256) && cancel.load(Ordering::Relaxed) {
            return Err(PlanningError::Cancelled);
        }
        let mut improved = false;
        // 2-opt: drop (a, b) and (c, d), add (a, c) and (b, d).
        'two: for fwd in [true, false] {
            let b = tour.step(a, fwd);
            let dab = dist(pts[a], pts[b]);
            for &c in &near[a] {
                let c = c as usize;
                if metric && dist(pts[a], pts[c]) >= dab {
                    break;
                }
                let d = tour.step(c, fwd);
                if c == a || c == b || d == a {
                    continue;
                }
                let delta = lc.delta(tour, &[(a, b), (c, d)], &[(a, c), (b, d)]);
                if delta < -EPS && tour.two_opt_cost(a, b, c) <= max_rev {
                    tour.two_opt(a, b, c, d);
                    moves += 1;
                    change += delta;
                    push(queue, queued, &[a, b, c, d]);
                    improved = true;
                    break 'two;
                }
            }
        }
        if improved {
            push(queue, queued, &[a]);
            continue;
        }
        // Or-opt: move the segment s1..s2 (1–3 points starting at a) between
        // g and h elsewhere, in either orientation.
        'or: for fwd in [true, false] {
            let mut s2 = a;
            for k in 1..=3usize {
                if k > 1 {
                    s2 = tour.step(s2, fwd);
                }
                if k + 3 > n {
                    break;
                }
                let s1 = a;
                let p = tour.step(s1, !fwd);
                let nx = tour.step(s2, fwd);
                if nx == p {
                    break;
                }
                let in_seg = |x: usize| {
                    let mut y = s1;
                    for _ in 0..k {
                        if y == x {
                            return true;
                        }
                        y = tour.step(y, fwd);
                    }
                    false
                };
                let g0 = if metric {
                    dist(pts[p], pts[s1]) + dist(pts[s2], pts[nx]) - dist(pts[p], pts[nx])
                } else {
                    f64::INFINITY
                };
                for (end, other) in [(s1, s2), (s2, s1)] {
                    for &c in &near[end] {
                        let c = c as usize;
                        if metric && dist(pts[end], pts[c]) >= g0 {
                            break;
                        }
                        if in_seg(c) {
                            continue;
                        }
                        // c next to `end`; its partner on either side of c.
                        for e in [tour.step(c, fwd), tour.step(c, !fwd)] {
                            if in_seg(e) {
                                continue;
                            }
                            // Canonical insertion edge (g, h), h after g.
                            let (g, h) = if e == tour.step(c, fwd) {
                                (c, e)
                            } else {
                                (e, c)
                            };
                            if h == p {
                                continue;
                            }
                            let removed = [(p, s1), (s2, nx), (g, h)];
                            // Which end of the segment touches g.
                            let (at_g, at_h) = if c == g { (end, other) } else { (other, end) };
                            let added = [(p, nx), (g, at_g), (at_h, h)];
                            let delta = lc.delta(tour, &removed, &added);
                            if delta < -EPS && tour.two_opt_cost(p, s1, g) <= max_rev {
                                apply_or(tour, p, s1, s2, nx, g, h, at_g == s1, k == 1);
                                moves += 1;
                                change += delta;
                                push(queue, queued, &[p, s1, s2, nx, g, h]);
                                improved = true;
                                break 'or;
                            }
                        }
                    }
                }
            }
        }
        if improved {
            push(queue, queued, &[a]);
        }
    }
    Ok((moves, change))
}

/// Kicks per point of the pipeline's iterated local search. On the
/// 10 000-point bench instance one kick per point takes the path from
/// 1.047 to 1.015 × 0.716·√(N·A), two to 1.012, three to 1.010
/// (BENCHMARKS.md, "Planning"), each kick costing about as much as the
/// first.
pub const KICKS_PER_POINT: usize = 2;

/// Points beyond which the kick budget stops growing: past some 10⁴ points
/// a kick costs more (longer reversals, fewer cache hits), and the plain
/// local search already dominates the planner's time there.
pub const KICKS_MAX_POINTS: usize = 20_000;

/// Longest segment of a kick, in points. Short segments keep a kick local
/// (consecutive tour points are near each other), so its local search
/// touches few points.
const KICK_SEGMENT: usize = 30;

/// Array elements a move of the iterated phase may shift. A cap of 1 000
/// cost a quarter of the kicks' gain on 10 000 points (the best repairs
/// often reverse a long stretch); this one only bounds a kick beyond 10⁵.
const KICK_MAX_REVERSE: usize = 50_000;

pub fn default_kicks(n: usize) -> usize {
    KICKS_PER_POINT * n.min(KICKS_MAX_POINTS)
}

/// Iterated local search: a random double bridge of short segments, then
/// the local search from its eight endpoints; kept when the cycle got
/// cheaper, else rolled back. Returns (moves kept, kicks kept, cost change).
#[allow(clippy::too_many_arguments)]
fn iterated(
    tour: &mut Tour,
    lc: &Local,
    near: &[Vec<u32>],
    metric: bool,
    work: &mut Work,
    kicks: usize,
    seed: u64,
    cancel: &AtomicBool,
) -> Result<(usize, usize, f64), PlanningError> {
    let n = tour.n();
    if n < 8 || kicks == 0 {
        return Ok((0, 0, 0.0));
    }
    let lmax = KICK_SEGMENT.min((n - 2) / 3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut buf = Vec::new();
    let (mut moves, mut kept, mut change) = (0usize, 0usize, 0.0);
    tour.logging = true;
    // Every kick asks: one costs microseconds on an open sheet but up to
    // milliseconds along boundaries, and a plan's deadline must end the
    // search promptly (it ran on for seconds when asked every 256).
    for _ in 0..kicks {
        if cancel.load(Ordering::Relaxed) {
            tour.logging = false;
            tour.log.clear();
            return Err(PlanningError::Cancelled);
        }
        let p = rng.random_range(0..n);
        let l = [
            rng.random_range(1..=lmax),
            rng.random_range(1..=lmax),
            rng.random_range(1..=lmax),
        ];
        let e = tour.bridge_ends(p, l);
        let [a, x0, x1, y0, y1, z0, z1, f] = e;
        let kick = lc.delta(
            tour,
            &[(a, x0), (x1, y0), (y1, z0), (z1, f)],
            &[(a, z0), (z1, y0), (y1, x0), (x1, f)],
        );
        if !kick.is_finite() {
            continue;
        }
        tour.log.clear();
        tour.double_bridge(p, l, &mut buf);
        let (m, d) = local_search(tour, lc, near, metric, work, &e, KICK_MAX_REVERSE, cancel)?;
        if kick + d < -EPS {
            moves += m;
            kept += 1;
            change += kick + d;
        } else {
            tour.undo();
        }
    }
    tour.logging = false;
    tour.log.clear();
    Ok((moves, kept, change))
}

/// Move segment s1..s2 (between p and nx) between g and h, where
/// p s1 … s2 nx … g h is one reading of the tour; `same` keeps the segment's
/// orientation (g s1 … s2 h), else g s2 … s1 h.
#[allow(clippy::too_many_arguments)]
fn apply_or(
    tour: &mut Tour,
    p: usize,
    s1: usize,
    s2: usize,
    nx: usize,
    g: usize,
    h: usize,
    same: bool,
    single: bool,
) {
    // p [s1 … s2 nx … g] h  →  p g … nx s2 … s1 h
    tour.two_opt(p, s1, g, h);
    if g != nx {
        // p [g … nx] s2 … s1 h  →  p nx … g s2 … s1 h
        tour.two_opt(p, g, nx, s2);
    }
    if same && !single {
        // g [s2 … s1] h  →  g s1 … s2 h
        tour.two_opt(g, s2, s1, h);
    }
}

/// Nearest `k` neighbours of every point (sorted by distance) within
/// `radius`, without boundary-touching pairs.
pub fn near_lists(
    points: &[[f64; 2]],
    grid: &Grid,
    k: usize,
    radius: f64,
    boundaries: &Boundaries,
) -> Vec<Vec<u32>> {
    let mut buf = Vec::new();
    (0..points.len())
        .map(|i| {
            grid.knn_within(points, i, k, radius, &mut buf);
            buf.iter()
                .map(|e| e.0)
                .filter(|&j| {
                    boundaries.is_empty() || !boundaries.blocks(points[i], points[j as usize])
                })
                .collect()
        })
        .collect()
}

pub fn plan_tsp(inp: &TspInput, cancel: &AtomicBool) -> Result<TspOutput, PlanningError> {
    let pts = inp.points;
    let n = pts.len();
    let order = greedy(inp, cancel)?;
    if order.len() != n {
        return Err(PlanningError::Internal(format!(
            "greedy tour reached {} of {n} points",
            order.len()
        )));
    }
    // Search on the points renumbered in greedy order: points near in the
    // tour are then near in memory, so the working set of a kick's local
    // search is a few cache lines rather than scattered over the arrays.
    let mut inv = vec![0u32; n];
    for (k, &i) in order.iter().enumerate() {
        inv[i] = k as u32;
    }
    let lpts: Vec<[f64; 2]> = order.iter().map(|&i| pts[i]).collect();
    let lnear: Vec<Vec<u32>> = order
        .iter()
        .map(|&i| inp.near[i].iter().map(|&j| inv[j as usize]).collect())
        .collect();
    let lcost = CostModel {
        kind: inp.cost.kind,
        ln_alpha: inp.cost.ln_alpha,
        ln_beta: inp.cost.ln_beta,
        axis: order.iter().map(|&i| inp.cost.axis[i]).collect(),
        omega: order.iter().map(|&i| inp.cost.omega[i]).collect(),
    };
    let all: Vec<usize> = (0..n).collect();
    let mut tour = Tour::new(&all, n);
    let lc = Local::new(&lpts, &lcost, inp.boundaries, inp.sew_within);
    let greedy_cost = if n >= 3 { lc.total(&tour) } else { 0.0 };
    let metric = inp.cost.kind == CostKind::Length;
    let mut work = Work::new(n);
    let (mut moves, _) = local_search(
        &mut tour,
        &lc,
        &lnear,
        metric,
        &mut work,
        &all,
        usize::MAX,
        cancel,
    )?;
    let (m, kicks_accepted, _) = iterated(
        &mut tour, &lc, &lnear, metric, &mut work, inp.kicks, inp.seed, cancel,
    )?;
    moves += m;
    let final_cost = if n >= 3 { lc.total(&tour) } else { 0.0 };
    // Cut the cycle at its worst edge: a boundary-touching one first, then
    // the longest.
    let mut cut = 0usize;
    let mut worst = (false, f64::NEG_INFINITY);
    for i in 0..n {
        let (a, b) = (tour.t[i] as usize, tour.t[(i + 1) % n] as usize);
        let key = (lc.penalty(a, b) > 0.0, dist(lpts[a], lpts[b]));
        if (key.0, key.1) > (worst.0, worst.1) {
            worst = key;
            cut = i;
        }
    }
    let order: Vec<usize> = (0..n)
        .map(|k| order[tour.t[(cut + 1 + k) % n] as usize])
        .collect();
    let edges = order
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let blocked = !inp.boundaries.is_empty() && inp.boundaries.blocks(pts[a], pts[b]);
            let jump = dist(pts[a], pts[b]) > inp.sew_within || blocked;
            PlanEdge {
                from: a,
                to: b,
                kind: if jump {
                    EdgeKind::Jump
                } else {
                    EdgeKind::Stitch
                },
            }
        })
        .collect();
    Ok(TspOutput {
        order,
        edges,
        greedy_cost,
        final_cost,
        moves,
        kicks_accepted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random(n: usize, seed: u64, side: f64) -> Vec<[f64; 2]> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| [rng.random::<f64>() * side, rng.random::<f64>() * side])
            .collect()
    }

    fn model(kind: CostKind, n: usize, omega: f64) -> CostModel {
        CostModel {
            kind,
            ln_alpha: 1.0,
            ln_beta: 0.8,
            axis: vec![Some([1.0, 0.0]); n],
            omega: vec![omega; n],
        }
    }

    fn edges_of(t: &Tour) -> Vec<(usize, usize)> {
        let mut e: Vec<(usize, usize)> = (0..t.n())
            .map(|i| {
                let (a, b) = (t.t[i] as usize, t.t[(i + 1) % t.n()] as usize);
                (a.min(b), a.max(b))
            })
            .collect();
        e.sort();
        e
    }

    #[test]
    fn move_deltas_equal_full_recomputation() {
        let pts = random(60, 5, 20.0);
        let n = pts.len();
        for (kind, om) in [(CostKind::Length, 0.0), (CostKind::Thesis, 0.4)] {
            let cm = model(kind, n, om);
            // Edges beyond 5 mm are jumps: the deltas must price them too.
            let none = Boundaries::default();
            let lc = Local::new(&pts, &cm, &none, 5.0);
            let order: Vec<usize> = (0..n).collect();
            let mut tour = Tour::new(&order, n);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            for _ in 0..300 {
                let a = rng.random_range(0..n);
                let c = rng.random_range(0..n);
                let fwd = rng.random::<bool>();
                let b = tour.step(a, fwd);
                let d = tour.step(c, fwd);
                if c == a || c == b || d == a {
                    continue;
                }
                let before = lc.total(&tour);
                let delta = lc.delta(&tour, &[(a, b), (c, d)], &[(a, c), (b, d)]);
                tour.two_opt(a, b, c, d);
                let e = edges_of(&tour);
                assert!(e.contains(&(a.min(c), a.max(c))) && e.contains(&(b.min(d), b.max(d))));
                assert!((lc.total(&tour) - before - delta).abs() < 1e-9);
                // Or-move of a random segment.
                let k = rng.random_range(1..=3usize);
                let s1 = rng.random_range(0..n);
                let mut s2 = s1;
                for _ in 1..k {
                    s2 = tour.next(s2);
                }
                let p = tour.prev(s1);
                let nx = tour.next(s2);
                let mut g = nx;
                for _ in 0..rng.random_range(0..n - k - 2) {
                    g = tour.next(g);
                }
                let h = tour.next(g);
                if h == p || g == p {
                    continue;
                }
                let same = rng.random::<bool>();
                let (at_g, at_h) = if same { (s1, s2) } else { (s2, s1) };
                let removed = [(p, s1), (s2, nx), (g, h)];
                let added = [(p, nx), (g, at_g), (at_h, h)];
                let before = lc.total(&tour);
                let delta = lc.delta(&tour, &removed, &added);
                apply_or(&mut tour, p, s1, s2, nx, g, h, same, k == 1);
                let e = edges_of(&tour);
                for (x, y) in added {
                    assert!(
                        e.contains(&(x.min(y), x.max(y))),
                        "{kind:?} missing {x}-{y}"
                    );
                }
                assert!((lc.total(&tour) - before - delta).abs() < 1e-9);
                // Double bridge of random short segments.
                let l = [
                    rng.random_range(1..=5usize),
                    rng.random_range(1..=5usize),
                    rng.random_range(1..=5usize),
                ];
                let p = rng.random_range(0..n);
                let [a, x0, x1, y0, y1, z0, z1, f] = tour.bridge_ends(p, l);
                let removed = [(a, x0), (x1, y0), (y1, z0), (z1, f)];
                let added = [(a, z0), (z1, y0), (y1, x0), (x1, f)];
                let before = lc.total(&tour);
                let delta = lc.delta(&tour, &removed, &added);
                tour.double_bridge(p, l, &mut Vec::new());
                let e = edges_of(&tour);
                for (x, y) in added {
                    assert!(e.contains(&(x.min(y), x.max(y))), "bridge missing {x}-{y}");
                }
                assert!((lc.total(&tour) - before - delta).abs() < 1e-9);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn input<'a>(
        pts: &'a [[f64; 2]],
        grid: &'a Grid,
        nb: &'a Neighbours,
        near: &'a [Vec<u32>],
        cm: &'a CostModel,
        none: &'a Boundaries,
        kicks: usize,
        seed: u64,
    ) -> TspInput<'a> {
        TspInput {
            points: pts,
            grid,
            nb,
            near,
            cost: cm,
            boundaries: none,
            start: 0,
            sew_within: 12.1,
            kicks,
            seed,
        }
    }

    /// Plan with every pair a candidate (small instances).
    fn plan_small(pts: &[[f64; 2]], kind: CostKind, kicks: usize, seed: u64) -> TspOutput {
        let n = pts.len();
        let grid = Grid::new(pts, 2.0);
        let none = Boundaries::default();
        let nb =
            super::super::graph::neighbours(pts, &grid, 1e3, n, &none, &AtomicBool::new(false))
                .unwrap();
        let near = near_lists(pts, &grid, n, 1e3, &none);
        let cm = model(kind, n, 0.3);
        plan_tsp(
            &input(pts, &grid, &nb, &near, &cm, &none, kicks, seed),
            &AtomicBool::new(false),
        )
        .unwrap()
    }

    fn cycle_length(pts: &[[f64; 2]], order: &[usize]) -> f64 {
        (0..order.len())
            .map(|i| dist(pts[order[i]], pts[order[(i + 1) % order.len()]]))
            .sum()
    }

    /// Held–Karp dynamic programme: the optimal cycle length, O(2ⁿ n²).
    fn held_karp(pts: &[[f64; 2]]) -> f64 {
        let n = pts.len();
        let full = 1usize << (n - 1);
        // best[S][j]: shortest path from point n-1 through set S (of the
        // first n-1 points) ending at j ∈ S.
        let mut best = vec![f64::INFINITY; full * (n - 1)];
        for j in 0..n - 1 {
            best[(1 << j) * (n - 1) + j] = dist(pts[n - 1], pts[j]);
        }
        for set in 1..full {
            for j in 0..n - 1 {
                let v = best[set * (n - 1) + j];
                if set & (1 << j) == 0 || !v.is_finite() {
                    continue;
                }
                for k in 0..n - 1 {
                    if set & (1 << k) == 0 {
                        let s2 = set | (1 << k);
                        let c = v + dist(pts[j], pts[k]);
                        if c < best[s2 * (n - 1) + k] {
                            best[s2 * (n - 1) + k] = c;
                        }
                    }
                }
            }
        }
        (0..n - 1)
            .map(|j| best[(full - 1) * (n - 1) + j] + dist(pts[j], pts[n - 1]))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn small_length_tours_are_optimal() {
        for seed in 0..12 {
            let pts = random(11, 100 + seed, 50.0);
            let opt = held_karp(&pts);
            let out = plan_small(&pts, CostKind::Length, 300, seed);
            let mut sorted = out.order.clone();
            sorted.sort();
            assert_eq!(sorted, (0..pts.len()).collect::<Vec<_>>());
            let got = cycle_length(&pts, &out.order);
            assert!((got - out.final_cost).abs() < 1e-9);
            assert!(
                got <= opt * (1.0 + 1e-12),
                "seed {seed}: {got} vs optimum {opt}"
            );
        }
    }

    #[test]
    fn points_on_a_circle_are_toured_in_angular_order() {
        // Points in convex position: the only optimal tour is the polygon,
        // of perimeter 2·n·R·sin(π/n).
        let n = 300;
        let r = 30.0;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut angles: Vec<f64> = (0..n)
            .map(|k| 2.0 * std::f64::consts::PI * (k as f64 + 0.3 * rng.random::<f64>()) / n as f64)
            .collect();
        // Shuffle so that input order says nothing about the tour.
        for i in (1..n).rev() {
            angles.swap(i, rng.random_range(0..=i));
        }
        let pts: Vec<[f64; 2]> = angles
            .iter()
            .map(|a| [50.0 + r * a.cos(), 50.0 + r * a.sin()])
            .collect();
        let grid = Grid::new(&pts, 2.0);
        let none = Boundaries::default();
        let nb =
            super::super::graph::neighbours(&pts, &grid, 5.0, 16, &none, &AtomicBool::new(false))
                .unwrap();
        let near = near_lists(&pts, &grid, 10, 20.0, &none);
        let cm = model(CostKind::Length, n, 0.0);
        let out = plan_tsp(
            &input(&pts, &grid, &nb, &near, &cm, &none, default_kicks(n), 1),
            &AtomicBool::new(false),
        )
        .unwrap();
        let mut by_angle: Vec<usize> = (0..n).collect();
        by_angle.sort_by(|&i, &j| angles[i].total_cmp(&angles[j]));
        let polygon = cycle_length(&pts, &by_angle);
        assert!(polygon < 2.0 * n as f64 * r * (std::f64::consts::PI / n as f64).sin() + 1e-9);
        assert!(
            (out.final_cost - polygon).abs() < 1e-9 * polygon,
            "{} vs {polygon}",
            out.final_cost
        );
        // The path is the polygon cut once: consecutive in angle, one way.
        let rank: Vec<usize> = {
            let mut r = vec![0; n];
            for (k, &i) in by_angle.iter().enumerate() {
                r[i] = k;
            }
            r
        };
        let steps: Vec<usize> = out
            .order
            .windows(2)
            .map(|w| (rank[w[1]] + n - rank[w[0]]) % n)
            .collect();
        assert!(steps.iter().all(|&s| s == 1) || steps.iter().all(|&s| s == n - 1));
    }

    #[test]
    fn memoised_node_costs_are_the_computed_ones() {
        // Far more triples than the memo has slots, each asked several
        // times in a scrambled order, so slots are shared and overwritten:
        // every answer must be bit-for-bit the cost computed afresh.
        let n = 300;
        let pts = random(n, 7, 40.0);
        let none = Boundaries::default();
        let cm = model(CostKind::Thesis, n, 0.4);
        let lc = Local::new(&pts, &cm, &none, 12.1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let triples: Vec<[usize; 3]> = (0..4 << MEMO_BITS)
            .map(|_| std::array::from_fn(|_| rng.random_range(0..n)))
            .collect();
        for round in 0..3 {
            for t in triples.iter().skip(round * 7) {
                let got = lc.node(t[0], t[1], t[2]);
                let fresh = lc.node_uncached(t[0], t[1], t[2]);
                assert_eq!(got.to_bits(), fresh.to_bits(), "{t:?}");
            }
        }
    }

    #[test]
    fn local_search_and_kicks_never_raise_the_cost() {
        let n = 500;
        let pts = random(n, 21, 40.0);
        let grid = Grid::new(&pts, 2.0);
        let none = Boundaries::default();
        let near = near_lists(&pts, &grid, 10, 20.0, &none);
        for (kind, om) in [(CostKind::Length, 0.0), (CostKind::Thesis, 0.4)] {
            let cm = model(kind, n, om);
            let lc = Local::new(&pts, &cm, &none, 12.1);
            // A random start, far from any local optimum.
            let mut order: Vec<usize> = (0..n).collect();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
            for i in (1..n).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            let mut tour = Tour::new(&order, n);
            let metric = kind == CostKind::Length;
            let mut work = Work::new(n);
            let c0 = lc.total(&tour);
            let cancel = AtomicBool::new(false);
            let (moves, change) = local_search(
                &mut tour,
                &lc,
                &near,
                metric,
                &mut work,
                &order,
                usize::MAX,
                &cancel,
            )
            .unwrap();
            let c1 = lc.total(&tour);
            assert!(moves > 0 && change < 0.0);
            assert!((c1 - c0 - change).abs() < 1e-6 * c0.abs(), "{kind:?}");
            let (_, kept, change) =
                iterated(&mut tour, &lc, &near, metric, &mut work, 2000, 5, &cancel).unwrap();
            let c2 = lc.total(&tour);
            assert!(kept > 0 && change < 0.0, "{kind:?}: no kick kept");
            assert!((c2 - c1 - change).abs() < 1e-6 * c1.abs(), "{kind:?}");
            let mut sorted = tour.t.clone();
            sorted.sort();
            assert_eq!(sorted, (0..n as u32).collect::<Vec<_>>());
            for (i, &c) in tour.t.iter().enumerate() {
                assert_eq!(tour.pos[c as usize] as usize, i);
            }
        }
    }

    #[test]
    fn rejected_kicks_roll_back_exactly() {
        let n = 200;
        let order: Vec<usize> = (0..n).collect();
        let mut tour = Tour::new(&order, n);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        for _ in 0..50 {
            let (t0, p0) = (tour.t.clone(), tour.pos.clone());
            tour.logging = true;
            tour.double_bridge(rng.random_range(0..n), [3, 7, 2], &mut Vec::new());
            let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
            tour.reverse(i, j);
            assert_ne!(tour.t, t0);
            tour.undo();
            tour.logging = false;
            assert_eq!((tour.t.clone(), tour.pos.clone()), (t0, p0));
        }
    }

    #[test]
    fn same_seed_same_tour_and_thesis_tours_are_permutations() {
        let pts = random(800, 13, 40.0);
        let n = pts.len();
        let grid = Grid::new(&pts, 2.0);
        let none = Boundaries::default();
        let nb =
            super::super::graph::neighbours(&pts, &grid, 5.0, 16, &none, &AtomicBool::new(false))
                .unwrap();
        let near = near_lists(&pts, &grid, 10, 20.0, &none);
        for kind in [CostKind::Length, CostKind::Thesis] {
            let cm = model(kind, n, 0.4);
            let run = |kicks, seed| {
                plan_tsp(
                    &input(&pts, &grid, &nb, &near, &cm, &none, kicks, seed),
                    &AtomicBool::new(false),
                )
                .unwrap()
            };
            let (a, b, plain) = (run(4000, 1), run(4000, 1), run(0, 1));
            assert_eq!(a.order, b.order);
            let mut sorted = a.order.clone();
            sorted.sort();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>());
            assert_eq!(plain.kicks_accepted, 0);
            assert!(a.kicks_accepted > 0);
            // Kicks start from the plain local optimum and keep only gains.
            assert!(a.final_cost < plain.final_cost, "{kind:?}");
            assert!(plain.final_cost < plain.greedy_cost, "{kind:?}");
        }
    }

    #[test]
    fn length_tour_is_near_the_random_uniform_constant() {
        // BHH: an optimal tour of N uniform points in area A is about
        // 0.7124·√(N·A) (plus a boundary term, ~+0.5 % here). Johnson &
        // McGeoch put 2-opt with neighbour lists ~5 % above Held–Karp and
        // 3-opt ~3 %; iterating with kicks must land within the 5 % the
        // planner promises against LKH-3.
        let n = 4000;
        let side = 100.0;
        let pts = random(n, 11, side);
        let grid = Grid::new(&pts, 2.0);
        let none = Boundaries::default();
        let nb =
            super::super::graph::neighbours(&pts, &grid, 5.0, 16, &none, &AtomicBool::new(false))
                .unwrap();
        let near = near_lists(&pts, &grid, 10, 5.0 * 4.0, &none);
        let cm = model(CostKind::Length, n, 0.0);
        let inp = TspInput {
            points: &pts,
            grid: &grid,
            nb: &nb,
            near: &near,
            cost: &cm,
            boundaries: &none,
            start: 0,
            sew_within: 12.1,
            kicks: default_kicks(n),
            seed: 3,
        };
        let out = plan_tsp(&inp, &AtomicBool::new(false)).unwrap();
        let mut sorted = out.order.clone();
        sorted.sort();
        assert_eq!(sorted, (0..n).collect::<Vec<_>>());
        let ratio = out.final_cost / (0.7124 * (n as f64 * side * side).sqrt());
        assert!(out.final_cost < out.greedy_cost);
        assert!(ratio < 1.05, "tour/BHH = {ratio}");
    }
}
