//! A link-cut forest (Sleator–Tarjan, splay-based): link, cut and
//! same-tree queries in amortised O(log n) on a forest over points
//! `0..n`.
//!
//! Algorithm 2 (see `tree`) removes a tree edge, asks which side of the cut
//! a handful of points are on, and puts one edge back. A search over the
//! tree answers that in time proportional to a side, which on chain-like
//! trees is most of the tree; here each question costs one access.
//!
//! Only the connectivity structure is kept: no path aggregates, no edge
//! weights, no child order (callers that need an adjacency order keep
//! their own). Misuse (linking two points of one tree, cutting a pair that
//! is not an edge) is a caller bug: the forest would be corrupted, not
//! reported, so callers only link across a cut they just made.

const NONE: u32 = u32::MAX;

/// Represented forest: every point starts as its own tree, or under the
/// parent given to [`LinkCut::from_parents`].
#[derive(Debug, Clone)]
pub struct LinkCut {
    /// Splay children; `fa` is the splay parent or, at a splay root, the
    /// path-parent (the represented tree's edge above the preferred path).
    ch: Vec<[u32; 2]>,
    fa: Vec<u32>,
    /// Pending reversal of the splay subtree (from `make_root`).
    rev: Vec<bool>,
    stack: Vec<u32>,
}

impl LinkCut {
    /// A forest with `parent[x]` as x's tree parent (`u32::MAX` for roots).
    /// The parents must form a forest (no cycles).
    pub fn from_parents(parent: &[u32]) -> LinkCut {
        LinkCut {
            ch: vec![[NONE; 2]; parent.len()],
            fa: parent.to_vec(),
            rev: vec![false; parent.len()],
            stack: Vec::new(),
        }
    }

    /// `n` one-point trees.
    pub fn new(n: usize) -> LinkCut {
        Self::from_parents(&vec![NONE; n])
    }

    #[inline]
    fn is_splay_root(&self, x: u32) -> bool {
        let f = self.fa[x as usize];
        f == NONE || {
            let c = self.ch[f as usize];
            c[0] != x && c[1] != x
        }
    }

    #[inline]
    fn push(&mut self, x: u32) {
        let x = x as usize;
        if self.rev[x] {
            self.rev[x] = false;
            self.ch[x].swap(0, 1);
            for c in self.ch[x] {
                if c != NONE {
                    self.rev[c as usize] ^= true;
                }
            }
        }
    }

    #[inline]
    fn rotate(&mut self, x: u32) {
        let y = self.fa[x as usize];
        let z = self.fa[y as usize];
        let dx = (self.ch[y as usize][1] == x) as usize;
        if !self.is_splay_root(y) {
            let dy = (self.ch[z as usize][1] == y) as usize;
            self.ch[z as usize][dy] = x;
        }
        self.fa[x as usize] = z;
        let b = self.ch[x as usize][dx ^ 1];
        self.ch[y as usize][dx] = b;
        if b != NONE {
            self.fa[b as usize] = y;
        }
        self.ch[x as usize][dx ^ 1] = y;
        self.fa[y as usize] = x;
    }

    fn splay(&mut self, x: u32) {
        // Pending reversals from the splay root down to x first, so the
        // rotations see true left/right children.
        let mut stack = std::mem::take(&mut self.stack);
        stack.clear();
        let mut y = x;
        stack.push(y);
        while !self.is_splay_root(y) {
            y = self.fa[y as usize];
            stack.push(y);
        }
        while let Some(y) = stack.pop() {
            self.push(y);
        }
        self.stack = stack;
        while !self.is_splay_root(x) {
            let y = self.fa[x as usize];
            if !self.is_splay_root(y) {
                let z = self.fa[y as usize];
                let zig_zig = (self.ch[y as usize][0] == x) == (self.ch[z as usize][0] == y);
                self.rotate(if zig_zig { y } else { x });
            }
            self.rotate(x);
        }
    }

    /// Make the path from x's tree root to x preferred; x ends as the
    /// root of its splay tree with no right child.
    fn access(&mut self, x: u32) {
        let mut last = NONE;
        let mut y = x;
        while y != NONE {
            self.splay(y);
            self.ch[y as usize][1] = last;
            last = y;
            y = self.fa[y as usize];
        }
        self.splay(x);
    }

    /// Re-root x's tree at x.
    pub fn make_root(&mut self, x: usize) {
        self.access(x as u32);
        self.rev[x] ^= true;
    }

    /// The root of x's tree (the last `make_root` in it, or the original
    /// root).
    pub fn find_root(&mut self, x: usize) -> usize {
        self.access(x as u32);
        let mut r = x as u32;
        self.push(r);
        while self.ch[r as usize][0] != NONE {
            r = self.ch[r as usize][0];
            self.push(r);
        }
        // Splaying the root keeps the next query on this tree short.
        self.splay(r);
        r as usize
    }

    pub fn connected(&mut self, a: usize, b: usize) -> bool {
        a == b || self.find_root(a) == self.find_root(b)
    }

    /// Join the trees of u and v by the edge (u, v); they must be in
    /// different trees.
    pub fn link(&mut self, u: usize, v: usize) {
        self.make_root(u);
        self.fa[u] = v as u32;
    }

    /// Remove the tree edge (u, v); it must be an edge.
    pub fn cut(&mut self, u: usize, v: usize) {
        self.make_root(u);
        self.access(v as u32);
        // The root-to-v path is exactly u, v: u is v's left child.
        debug_assert_eq!(self.ch[v][0], u as u32);
        debug_assert_eq!(self.ch[u][1], NONE);
        self.ch[v][0] = NONE;
        self.fa[u] = NONE;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::VecDeque;

    /// Components by breadth-first search over an explicit edge list.
    fn component_labels(n: usize, edges: &[(usize, usize)]) -> Vec<usize> {
        let mut adj = vec![Vec::new(); n];
        for &(a, b) in edges {
            adj[a].push(b);
            adj[b].push(a);
        }
        let mut label = vec![usize::MAX; n];
        for s in 0..n {
            if label[s] != usize::MAX {
                continue;
            }
            label[s] = s;
            let mut q = VecDeque::from([s]);
            while let Some(x) = q.pop_front() {
                for &y in &adj[x] {
                    if label[y] == usize::MAX {
                        label[y] = s;
                        q.push_back(y);
                    }
                }
            }
        }
        label
    }

    #[test]
    fn a_chain_cut_in_the_middle_splits_in_two() {
        let n = 1000;
        let parent: Vec<u32> = (0..n as u32)
            .map(|i| i.checked_sub(1).unwrap_or(NONE))
            .collect();
        let mut lc = LinkCut::from_parents(&parent);
        assert!(lc.connected(0, 999));
        lc.cut(500, 499);
        assert!(lc.connected(0, 499));
        assert!(lc.connected(500, 999));
        assert!(!lc.connected(0, 999));
        assert!(!lc.connected(499, 500));
        // Rejoin the ends: 0 ... 499 — 999 ... 500.
        lc.link(999, 499);
        assert!(lc.connected(0, 500));
        lc.cut(500, 501);
        assert!(!lc.connected(500, 0));
        assert!(lc.connected(501, 0));
        assert_eq!(lc.find_root(500), 500);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Random cut/link sequences on a random spanning tree agree with
        /// a breadth-first labelling after every operation.
        #[test]
        fn agrees_with_breadth_first_components(
            n in 2usize..60,
            parents in proptest::collection::vec(0.0f64..1.0, 60),
            ops in proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0), 1..80),
        ) {
            // Point i > 0 hangs under a random earlier point.
            let parent: Vec<u32> = (0..n)
                .map(|i| if i == 0 { NONE } else { (parents[i] * i as f64) as u32 })
                .collect();
            let mut edges: Vec<(usize, usize)> =
                (1..n).map(|i| (parent[i] as usize, i)).collect();
            let mut lc = LinkCut::from_parents(&parent);
            for &(a, b, c) in &ops {
                if !edges.is_empty() && a < 0.5 {
                    let k = (b * edges.len() as f64) as usize;
                    let (u, v) = edges.swap_remove(k);
                    if c < 0.5 { lc.cut(u, v) } else { lc.cut(v, u) }
                } else {
                    let label = component_labels(n, &edges);
                    let u = (b * n as f64) as usize;
                    let v = (c * n as f64) as usize;
                    if label[u] != label[v] {
                        lc.link(u, v);
                        edges.push((u, v));
                    }
                }
                let label = component_labels(n, &edges);
                for x in 0..n {
                    let y = (x * 7 + 3) % n;
                    prop_assert_eq!(lc.connected(x, y), label[x] == label[y], "{} {}", x, y);
                }
            }
        }
    }
}
