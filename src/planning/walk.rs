//! The needle walk: a planned tree or path becomes needle events, with the
//! machine's limits enforced.
//!
//! A tree becomes an Euler walk by depth-first traversal from its root,
//! every tree edge sewn down and back (thesis §3.1.2); a TSP plan is its
//! path. Jump edges (bridges the machine cannot sew) are trimmed jumps.
//! Limits ([`MachineLimits`]) are enforced here, not just reported:
//!
//! * a sewn move longer than `max_stitch_mm` is split into equal stitches;
//!   a jump is split into moves no longer than it;
//! * a stitch shorter than `min_stitch_mm` is not sewn: the needle stays,
//!   the point counts as reached (it is within the shortest stitch);
//! * a penetration that would put more than `max_penetrations` within
//!   `hole_radius_mm` of one point is skipped; when skipped penetrations
//!   leave a gap no stitch may span, the thread is trimmed across it;
//! * lengths and holes are planned `GRID_ROUNDING_MM` inside the limits
//!   (the longest stitch that much shorter, the shortest and the lock
//!   stitches that much longer, holes that much wider), so the machine file, which rounds every
//!   position to 0.1 mm, keeps them too;
//! * lock stitches (a short back-and-forth on the thread's own line) tie
//!   the thread in at the start and after each trim and tie it off before
//!   each trim and at the end.
//!
//! Not here: machine frames or file formats (the exporters'), planning.

use super::{EdgeKind, PlanEdge};
use crate::needle::{GRID_ROUNDING_MM, MachineLimits, NeedleEvent, NeedleKind};
use std::collections::HashMap;

/// What the walk had to do to respect the limits.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WalkReport {
    /// Stitches under the shortest stitch that were not sewn.
    pub dropped_short: usize,
    /// Long moves split into several stitches.
    pub split_long: usize,
    /// Penetrations skipped to respect the per-hole cap.
    pub skipped_for_hole_cap: usize,
    /// Trimmed jumps.
    pub trims: usize,
}

/// Penetration counts within a radius, kept incrementally.
struct Holes {
    r: f64,
    cap: u32,
    cells: HashMap<(i64, i64), Vec<u32>>,
    pos: Vec<[f64; 2]>,
    mult: Vec<u32>,
    count: Vec<u32>,
}

impl Holes {
    fn new(r: f64, cap: u32) -> Holes {
        Holes {
            r,
            cap,
            cells: HashMap::new(),
            pos: Vec::new(),
            mult: Vec::new(),
            count: Vec::new(),
        }
    }
    fn key(&self, p: [f64; 2]) -> (i64, i64) {
        let c = self.r.max(1e-6);
        ((p[0] / c).floor() as i64, (p[1] / c).floor() as i64)
    }
    fn near(&self, p: [f64; 2], out: &mut Vec<u32>) {
        out.clear();
        let (kx, ky) = self.key(p);
        let r2 = self.r * self.r;
        for dy in -1..=1 {
            for dx in -1..=1 {
                if let Some(v) = self.cells.get(&(kx + dx, ky + dy)) {
                    for &e in v {
                        let q = self.pos[e as usize];
                        if (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= r2 {
                            out.push(e);
                        }
                    }
                }
            }
        }
    }
    /// Record a penetration at p unless that would break the cap.
    fn try_add(&mut self, p: [f64; 2], buf: &mut Vec<u32>) -> bool {
        self.near(p, buf);
        let same = buf.iter().copied().find(|&e| self.pos[e as usize] == p);
        let new_count = 1 + buf.iter().map(|&e| self.mult[e as usize]).sum::<u32>();
        if new_count > self.cap || buf.iter().any(|&e| self.count[e as usize] + 1 > self.cap) {
            return false;
        }
        for &e in buf.iter() {
            self.count[e as usize] += 1;
        }
        match same {
            Some(e) => self.mult[e as usize] += 1,
            None => {
                let id = self.pos.len() as u32;
                self.pos.push(p);
                self.mult.push(1);
                self.count.push(new_count);
                let k = self.key(p);
                self.cells.entry(k).or_default().push(id);
            }
        }
        true
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

struct Emitter {
    /// The longest stitch sewn: `max_stitch_mm` less the machine grid's
    /// rounding, so that no stitch is longer than the limit once the file
    /// rounds both of its ends to 0.1 mm.
    max_len: f64,
    /// The shortest stitch sewn: `min_stitch_mm` plus the grid's rounding,
    /// for the same reason.
    min_len: f64,
    lock_len: f64,
    events: Vec<NeedleEvent>,
    cur: [f64; 2],
    /// Direction and length of the last sewn stitch (for the tie-off).
    last_dir: Option<([f64; 2], f64)>,
    tie_in_due: bool,
    /// A penetration since the thread was last cut (or since the start):
    /// only then is there a thread to trim.
    sewn_since_cut: bool,
    holes: Holes,
    buf: Vec<u32>,
    report: WalkReport,
}

impl Emitter {
    fn new(lim: MachineLimits, start: [f64; 2]) -> Emitter {
        let min_len = if lim.min_stitch_mm > 0.0 {
            lim.min_stitch_mm + GRID_ROUNDING_MM
        } else {
            0.0
        };
        let max_len = (lim.max_stitch_mm - GRID_ROUNDING_MM)
            .max(min_len)
            .max(f64::MIN_POSITIVE);
        let mut e = Emitter {
            max_len,
            min_len,
            // Long enough to stay over the shortest stitch once rounded.
            lock_len: (lim.min_stitch_mm.max(0.5) + GRID_ROUNDING_MM).min(max_len),
            events: vec![NeedleEvent::jump(start[0], start[1])],
            cur: start,
            last_dir: None,
            tie_in_due: true,
            sewn_since_cut: false,
            // Counted over the radius plus the grid's rounding: two
            // penetrations that round into one hole are counted together.
            holes: Holes::new(lim.hole_radius_mm + GRID_ROUNDING_MM, lim.max_penetrations),
            buf: Vec::new(),
            report: WalkReport::default(),
        };
        e.events.reserve(1024);
        e
    }

    /// Penetrate at p unless the hole cap forbids it; the needle (and the
    /// thread) is then at p. `cur` is always the last penetration while
    /// the thread is uncut, so every length is measured from where the
    /// thread really leaves the fabric.
    fn penetrate(&mut self, p: [f64; 2]) -> bool {
        if self.holes.try_add(p, &mut self.buf) {
            self.events.push(NeedleEvent::stitch(p[0], p[1]));
            self.sewn_since_cut = true;
            self.cur = p;
            true
        } else {
            self.report.skipped_for_hole_cap += 1;
            false
        }
    }

    /// Back-and-forth along unit u from the current point on the stitch it
    /// lies on, `room` long: `lock_len`, but on a stitch shorter than two
    /// locks half the stitch (never under the shortest stitch), so that it
    /// stays between the stitch's two planned points. A full lock overshot
    /// a short stitch's far end, and at a fabric edge that put a
    /// penetration outside the fabric (1 × 17 mm fabric, 0.1 mm shortest
    /// stitch: a 0.64 mm lock past the edge). When the way back is refused,
    /// the needle stays at the far end.
    fn lock(&mut self, u: [f64; 2], room: f64) {
        let p = self.cur;
        let len = self.lock_len.min(0.5 * room).max(self.min_len).min(room);
        let q = [p[0] + len * u[0], p[1] + len * u[1]];
        if self.penetrate(q) {
            self.penetrate(p);
        }
    }

    fn stitch_to(&mut self, q: [f64; 2]) {
        let d = dist(self.cur, q);
        if d < self.min_len || d == 0.0 {
            self.report.dropped_short += 1;
            return;
        }
        let u = [(q[0] - self.cur[0]) / d, (q[1] - self.cur[1]) / d];
        let parts = (d / self.max_len).ceil().max(1.0) as usize;
        if parts > 1 {
            self.report.split_long += 1;
        }
        let from = self.cur;
        for k in 1..=parts {
            if self.tie_in_due {
                self.tie_in_due = false;
                self.lock(u, d / parts as f64);
            }
            let t = k as f64 / parts as f64;
            // The last piece lands exactly on the point (from + (q − from)
            // need not round to q).
            let p = if k == parts {
                q
            } else {
                [
                    from[0] + t * (q[0] - from[0]),
                    from[1] + t * (q[1] - from[1]),
                ]
            };
            // A skipped penetration leaves the needle where it was; the
            // next piece then spans both, so re-split if needed.
            if dist(self.cur, p) > self.max_len {
                let mid = [(self.cur[0] + p[0]) / 2.0, (self.cur[1] + p[1]) / 2.0];
                self.penetrate(mid);
            }
            let d = dist(self.cur, p);
            if d > self.max_len {
                // Holes full on the way: no stitch may span the gap, so the
                // thread is cut and the needle jumps it (tied in again
                // before the next piece).
                self.trim_to(p);
                continue;
            }
            if d < self.min_len {
                // A tie-in that could not come back left the needle ahead
                // on this line: the piece is within the shortest stitch.
                self.report.dropped_short += 1;
                continue;
            }
            if self.penetrate(p) {
                self.last_dir = Some((u, d));
            }
        }
    }

    fn tie_off(&mut self) {
        if let Some((u, len)) = self.last_dir.take() {
            self.lock([-u[0], -u[1]], len);
        }
    }

    fn trim_to(&mut self, q: [f64; 2]) {
        // Nothing sewn since the last cut (a jump to a point whose stitches
        // were all dropped, then on): the thread is already cut, and a
        // second trim would be counted where the machine makes none.
        let cut = self.sewn_since_cut;
        if cut {
            self.tie_off();
            self.report.trims += 1;
            self.sewn_since_cut = false;
        }
        let d = dist(self.cur, q);
        let parts = (d / self.max_len).ceil().max(1.0) as usize;
        let from = self.cur;
        for k in 1..=parts {
            let t = k as f64 / parts as f64;
            // The last piece lands exactly on the point (from + (q − from)
            // need not round to q).
            let p = if k == parts {
                q
            } else {
                [
                    from[0] + t * (q[0] - from[0]),
                    from[1] + t * (q[1] - from[1]),
                ]
            };
            self.events.push(NeedleEvent {
                kind: if k == 1 && cut {
                    NeedleKind::Trim
                } else {
                    NeedleKind::Jump
                },
                x: p[0],
                y: p[1],
            });
        }
        self.cur = q;
        self.tie_in_due = true;
    }

    fn finish(mut self) -> (Vec<NeedleEvent>, WalkReport) {
        self.tie_off();
        (self.events, self.report)
    }
}

/// Euler walk of a tree (edges parent→child, any order) from `root`.
pub fn walk_tree(
    points: &[[f64; 2]],
    root: usize,
    edges: &[PlanEdge],
    lim: &MachineLimits,
) -> (Vec<NeedleEvent>, WalkReport) {
    if points.is_empty() {
        return (Vec::new(), WalkReport::default());
    }
    let n = points.len();
    let mut start = vec![0u32; n + 1];
    for e in edges {
        start[e.from + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut kids = vec![(0u32, EdgeKind::Stitch); edges.len()];
    for e in edges {
        kids[fill[e.from] as usize] = (e.to as u32, e.kind);
        fill[e.from] += 1;
    }
    let mut em = Emitter::new(*lim, points[root]);
    // Stack of (node, next child slot, kind of the edge that led here).
    let mut stack: Vec<(usize, usize, EdgeKind)> =
        vec![(root, start[root] as usize, EdgeKind::Stitch)];
    let go = |em: &mut Emitter, to: usize, kind: EdgeKind| match kind {
        EdgeKind::Stitch => em.stitch_to(points[to]),
        EdgeKind::Jump => em.trim_to(points[to]),
    };
    while let Some(top) = stack.last_mut() {
        let (v, slot) = (top.0, top.1);
        if slot < start[v + 1] as usize {
            top.1 += 1;
            let (c, kind) = kids[slot];
            let c = c as usize;
            go(&mut em, c, kind);
            stack.push((c, start[c] as usize, kind));
        } else {
            let (_, _, kind) = stack.pop().expect("non-empty");
            if let Some(parent) = stack.last() {
                go(&mut em, parent.0, kind);
            }
        }
    }
    em.finish()
}

/// Walk of a path (`order` with its consecutive `edges`).
pub fn walk_path(
    points: &[[f64; 2]],
    order: &[usize],
    edges: &[PlanEdge],
    lim: &MachineLimits,
) -> (Vec<NeedleEvent>, WalkReport) {
    let Some(&first) = order.first() else {
        return (Vec::new(), WalkReport::default());
    };
    let mut em = Emitter::new(*lim, points[first]);
    for e in edges {
        match e.kind {
            EdgeKind::Stitch => em.stitch_to(points[e.to]),
            EdgeKind::Jump => em.trim_to(points[e.to]),
        }
    }
    em.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(from: usize, to: usize) -> PlanEdge {
        PlanEdge {
            from,
            to,
            kind: EdgeKind::Stitch,
        }
    }

    #[test]
    fn lock_stitches_stay_on_stitches_shorter_than_a_lock() {
        // A 1 mm wide fabric, a shortest stitch of 0.1 mm: the stitches
        // (0.45 and 0.54 mm) are shorter than a lock (0.5 mm + rounding),
        // so locks of full length would reach x ≈ 1.14 at the tie-in and
        // x ≈ 1.03 at the tie-off, off the fabric; both must stay on the
        // stitches between the planned points.
        let pts = vec![[0.5, 5.0], [0.95, 5.0], [0.5, 5.3]];
        let order = vec![0, 1, 2];
        let edges = vec![e(0, 1), e(1, 2)];
        let lim = MachineLimits {
            min_stitch_mm: 0.1,
            ..Default::default()
        };
        let (ev, rep) = walk_path(&pts, &order, &edges, &lim);
        let stitches: Vec<[f64; 2]> = ev
            .iter()
            .filter(|e| e.kind == NeedleKind::Stitch)
            .map(|e| [e.x, e.y])
            .collect();
        assert!(stitches.len() >= 2 + 4, "{ev:?}");
        for p in &stitches {
            assert!(
                (0.5 - 1e-12..=0.95 + 1e-12).contains(&p[0])
                    && (5.0 - 1e-12..=5.3 + 1e-12).contains(&p[1]),
                "a penetration off the planned stitches: {p:?} in {ev:?}"
            );
        }
        // Locks still back-and-forth: the first stitch after the jump goes
        // toward point 1 and comes back to point 0.
        assert!(stitches[0][0] > 0.5 && stitches[1] == pts[0], "{ev:?}");
        assert_eq!(rep.dropped_short, 0);
    }

    #[test]
    fn tree_walk_sews_every_edge_down_and_back() {
        // A star with a branch, 2 mm spokes: 0 root, 1..3 children, 4 under 1.
        let pts = vec![
            [10.0, 10.0],
            [12.0, 10.0],
            [10.0, 12.0],
            [8.0, 10.0],
            [14.0, 10.0],
        ];
        let edges = vec![e(0, 1), e(0, 2), e(0, 3), e(1, 4)];
        let lim = MachineLimits::default();
        let (ev, rep) = walk_tree(&pts, 0, &edges, &lim);
        assert_eq!(ev[0].kind, NeedleKind::Jump);
        let stitches: Vec<[f64; 2]> = ev
            .iter()
            .filter(|e| e.kind == NeedleKind::Stitch)
            .map(|e| [e.x, e.y])
            .collect();
        // 4 edges × 2 passes + 2 lock stitches at each end.
        assert_eq!(stitches.len(), 8 + 4);
        // Count traversals of each tree edge (either direction) between
        // consecutive penetrations at planned points.
        let idx = |p: [f64; 2]| pts.iter().position(|q| *q == p);
        let mut seq: Vec<usize> = vec![0];
        seq.extend(stitches.iter().filter_map(|&p| idx(p)));
        let mut count = std::collections::HashMap::new();
        for w in seq.windows(2) {
            if w[0] != w[1] {
                *count.entry((w[0].min(w[1]), w[0].max(w[1]))).or_insert(0) += 1;
            }
        }
        for ed in &edges {
            assert_eq!(count[&(ed.from.min(ed.to), ed.from.max(ed.to))], 2);
        }
        assert_eq!(rep, WalkReport::default());
    }

    #[test]
    fn limits_are_enforced() {
        let lim = MachineLimits::default();
        // 30 mm sewn move, a 0.2 mm one, and a jump of 40 mm.
        let pts = vec![[0.0, 0.0], [30.0, 0.0], [30.2, 0.0], [70.2, 0.0]];
        let order = vec![0, 1, 2, 3];
        let edges = vec![
            e(0, 1),
            e(1, 2),
            PlanEdge {
                from: 2,
                to: 3,
                kind: EdgeKind::Jump,
            },
        ];
        let (ev, rep) = walk_path(&pts, &order, &edges, &lim);
        assert_eq!(rep.split_long, 1);
        assert_eq!(rep.dropped_short, 1);
        assert_eq!(rep.trims, 1);
        let mut prev = [ev[0].x, ev[0].y];
        for ev in &ev[1..] {
            let d = dist(prev, [ev.x, ev.y]);
            assert!(d <= lim.max_stitch_mm + 1e-9, "{ev:?} moves {d}");
            if ev.kind == NeedleKind::Stitch {
                assert!(d >= lim.min_stitch_mm - 1e-9, "{ev:?} moves {d}");
            }
            prev = [ev.x, ev.y];
        }
        assert_eq!(ev.iter().filter(|e| e.kind == NeedleKind::Trim).count(), 1);
        // 40 mm jump = 1 trim + 3 jumps (4 moves of 10 mm).
        assert_eq!(
            ev.iter().filter(|e| e.kind == NeedleKind::Jump).count(),
            1 + 3
        );
    }

    #[test]
    fn hole_cap_holds_at_a_hub() {
        // Twelve spokes from one hub: the hub would be penetrated 12 times.
        let mut pts = vec![[20.0, 20.0]];
        for k in 0..12 {
            let t = k as f64 * std::f64::consts::TAU / 12.0;
            pts.push([20.0 + 3.0 * t.cos(), 20.0 + 3.0 * t.sin()]);
        }
        let edges: Vec<PlanEdge> = (1..13).map(|k| e(0, k)).collect();
        let lim = MachineLimits {
            max_penetrations: 5,
            ..Default::default()
        };
        let (ev, rep) = walk_tree(&pts, 0, &edges, &lim);
        let at_hub = ev
            .iter()
            .filter(|e| {
                e.kind == NeedleKind::Stitch && dist([e.x, e.y], pts[0]) <= lim.hole_radius_mm
            })
            .count();
        assert!(at_hub <= 5, "{at_hub}");
        assert!(rep.skipped_for_hole_cap > 0);
    }

    #[test]
    fn full_holes_never_leave_a_stitch_over_the_limit_even_once_rounded() {
        // 1 mm spacing with 5 mm holes of at most 8: nearly every
        // penetration is refused (the service once answered a 72.9 mm
        // "stitch" for this). Checked on the 0.1 mm grid at three offsets,
        // by brute force.
        let mut pts = Vec::new();
        for j in 0..20 {
            for i in 0..20 {
                let x = if j % 2 == 0 { i } else { 19 - i };
                pts.push([5.0 + x as f64, 5.0 + j as f64]);
            }
        }
        let order: Vec<usize> = (0..pts.len()).collect();
        let edges: Vec<PlanEdge> = (1..pts.len()).map(|k| e(k - 1, k)).collect();
        let lim = MachineLimits {
            max_stitch_mm: 3.0,
            min_stitch_mm: 0.5,
            hole_radius_mm: 5.0,
            max_penetrations: 8,
            ..Default::default()
        };
        let (ev, rep) = walk_path(&pts, &order, &edges, &lim);
        assert!(rep.skipped_for_hole_cap > 100, "{rep:?}");
        for off in [[0.0, 0.0], [0.05, 0.05], [0.033, 0.071]] {
            let r = |v: f64, o: f64| ((v + o) * 10.0).round() / 10.0;
            let g: Vec<(NeedleKind, [f64; 2])> = ev
                .iter()
                .map(|e| (e.kind, [r(e.x, off[0]), r(e.y, off[1])]))
                .collect();
            for w in g.windows(2) {
                if w[0].0 == NeedleKind::Stitch && w[1].0 == NeedleKind::Stitch {
                    let d = dist(w[0].1, w[1].1);
                    assert!(d <= lim.max_stitch_mm + 1e-9, "{w:?}: {d}");
                }
            }
            let holes: Vec<[f64; 2]> = g
                .iter()
                .filter(|(k, _)| *k == NeedleKind::Stitch)
                .map(|(_, p)| *p)
                .collect();
            for c in &holes {
                let n = holes
                    .iter()
                    .filter(|p| dist(**p, *c) <= lim.hole_radius_mm + 1e-9)
                    .count();
                assert!(n <= lim.max_penetrations as usize, "{n} at {c:?}");
            }
        }
    }

    #[test]
    fn every_stitch_keeps_both_length_limits_once_rounded_to_the_grid() {
        // A random path through dense points: consecutive moves from a few
        // hundredths of a millimetre to tens of millimetres, so both the
        // dropped short moves and the split long ones occur. The file rounds
        // each position to 0.1 mm after a shift that depends on the hoop, so
        // the lengths are checked on that grid at several offsets; the thread
        // of a stitch runs from the last penetration.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let pts: Vec<[f64; 2]> = (0..3000)
            .map(|_| [rng.random_range(0.0..20.0), rng.random_range(0.0..20.0)])
            .collect();
        let order: Vec<usize> = (0..pts.len()).collect();
        let edges: Vec<PlanEdge> = (1..pts.len()).map(|k| e(k - 1, k)).collect();
        for lim in [
            MachineLimits::default(),
            MachineLimits {
                max_stitch_mm: 2.0,
                min_stitch_mm: 0.7,
                ..Default::default()
            },
        ] {
            lim.validate_for_planning().unwrap();
            let (ev, rep) = walk_path(&pts, &order, &edges, &lim);
            assert!(rep.dropped_short > 0 && rep.split_long > 0, "{rep:?}");
            for off in [[0.0, 0.0], [0.05, 0.05], [0.033, 0.071], [0.049, 0.0]] {
                let r = |v: f64, o: f64| ((v + o) * 10.0).round() / 10.0;
                let mut thread: Option<[f64; 2]> = None;
                for ev in &ev {
                    let p = [r(ev.x, off[0]), r(ev.y, off[1])];
                    match ev.kind {
                        NeedleKind::Stitch => {
                            if let Some(t) = thread {
                                let d = dist(t, p);
                                assert!(d >= lim.min_stitch_mm - 1e-9, "{lim:?} {ev:?}: {d}");
                                assert!(d <= lim.max_stitch_mm + 1e-9, "{lim:?} {ev:?}: {d}");
                            }
                            thread = Some(p);
                        }
                        NeedleKind::Trim | NeedleKind::ColorChange => thread = None,
                        NeedleKind::Jump => {}
                    }
                }
            }
        }
    }

    #[test]
    fn limits_that_no_split_can_keep_are_refused_for_planning() {
        // A 0.7 mm move cannot be sewn in stitches of 0.5..=0.6 mm.
        let lim = MachineLimits {
            min_stitch_mm: 0.5,
            max_stitch_mm: 0.6,
            ..Default::default()
        };
        lim.validate().unwrap();
        let e = lim.validate_for_planning().unwrap_err();
        assert_eq!(e.field, "min_stitch_mm");
        assert!(e.to_string().contains("2 × min_stitch_mm"), "{e}");
        // The bound: 2·(min + r) + r <= max, r = 0.1·√2.
        let r = GRID_ROUNDING_MM;
        let ok = MachineLimits {
            min_stitch_mm: 1.0,
            max_stitch_mm: 2.0 + 3.0 * r + 1e-9,
            ..Default::default()
        };
        ok.validate_for_planning().unwrap();
        let no = MachineLimits {
            max_stitch_mm: 2.0 + 3.0 * r - 1e-6,
            ..ok
        };
        assert!(no.validate_for_planning().is_err());
    }

    #[test]
    fn no_second_trim_where_nothing_was_sewn_since_the_first() {
        // A jump lands on a point whose one stitch is too short to sew,
        // then the path jumps on: the thread was cut at the first jump and
        // nothing has been sewn since, so the second jump is travel only.
        let pts = vec![
            [0.0, 0.0],
            [5.0, 0.0],
            [40.0, 0.0],
            [40.1, 0.0],
            [80.0, 0.0],
            [85.0, 0.0],
        ];
        let order: Vec<usize> = (0..pts.len()).collect();
        let jump = |from, to| PlanEdge {
            from,
            to,
            kind: EdgeKind::Jump,
        };
        let edges = vec![e(0, 1), jump(1, 2), e(2, 3), jump(3, 4), e(4, 5)];
        let (ev, rep) = walk_path(&pts, &order, &edges, &MachineLimits::default());
        assert_eq!(rep.dropped_short, 1);
        assert_eq!(rep.trims, 1);
        let trims = ev.iter().filter(|e| e.kind == NeedleKind::Trim).count();
        assert_eq!(trims, 1, "{ev:?}");
        // Both sewn runs are there, each tied in.
        let sewn_at = |x: f64| {
            ev.iter()
                .any(|e| e.kind == NeedleKind::Stitch && (e.x - x).abs() < 1e-9)
        };
        assert!(sewn_at(5.0) && sewn_at(85.0));
    }
}
