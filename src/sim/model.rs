//! The discrete mechanical model and its total potential Π: Hookean springs
//! between particles, gravity, and an optional rigid body resting on the
//! cloth through penalty contact. Energy, gradient and exact (or projected)
//! Hessian over the free degrees of freedom.
//!
//! Degrees of freedom: 3 per free particle (pinned ones are eliminated),
//! then, with a body, 3 for its pose: the height of its centre of mass c_z
//! and a horizontal rotation vector a = (a_x, a_y, 0). The body's in-plane
//! position and its yaw are fixed where the scenario places it: with
//! frictionless contact those three modes are held only by the cloth's
//! curvature (nearly free, notes §2), and a body standing on fabric is held
//! in place by friction in reality. R = exp([a]×)·R_z(yaw) is a pure
//! "swing" (no twist about the vertical), so the constraint is exact and
//! the equilibrium is a function of the inputs, not of the solver's path.
//!
//! Contact: spherical leg tips (and a bed of small spheres on a cube's
//! bottom face) against the cloth's triangles (point–triangle distance),
//! and cloth vertices against the body's boxes (box SDF), both with the
//! thesis' penalty κ/2·min(φ, 0)². The legs are thinner than the lattice
//! spacing, so vertex-only contact would let a leg pass between vertices.
//!
//! This module is not a solver and does not know maps or scenarios: it is
//! built by `lattice` (or by tests, for chains) and consumed by `newton`,
//! `stepping` and `adjoint`.

use super::jet::{Diff, Dual, Jet, Num};

/// A spring between particles `i` and `j` with rest length `rest` (m).
#[derive(Clone, Debug, PartialEq)]
pub struct Spring {
    pub i: usize,
    pub j: usize,
    pub rest: f64,
}

impl Spring {
    /// Unit vector from particle i to j in the flat n × n lattice of
    /// spacing h (the direction the maps' alignment is measured against).
    pub fn rest_direction(&self, n: usize, h: f64) -> [f64; 2] {
        let (i, j) = (self.i, self.j);
        [
            ((j % n) as f64 - (i % n) as f64) * h / self.rest,
            ((j / n) as f64 - (i / n) as f64) * h / self.rest,
        ]
    }
}

/// An axis-aligned box in the body frame (m).
#[derive(Clone, Debug, PartialEq)]
pub struct BoxShape {
    pub center: [f64; 3],
    pub half: [f64; 3],
}

/// A rigid body; geometry in its frame, origin at its centre of mass.
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    pub mass: f64,
    /// Fixed in-plane position of the centre of mass (m).
    pub center_xy: [f64; 2],
    /// Fixed yaw (rad).
    pub yaw: f64,
    /// Centres of the spherical tips that touch the cloth's triangles.
    pub tips: Vec<[f64; 3]>,
    /// Their radius (m).
    pub tip_radius: f64,
    /// Solids the cloth's vertices may not enter.
    pub boxes: Vec<BoxShape>,
    /// The four corners of the top face, for `tilt` and heights.
    pub corners: [[f64; 3]; 4],
    /// Characteristic radius (m): scales torques and rotational inertia.
    pub length: f64,
    /// Boxes drawn by the renderer (table top and legs, the cube).
    pub parts: Vec<BodyPart>,
}

/// What a body is made of, for rendering.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyPart {
    pub center: [f64; 3],
    pub half: [f64; 3],
}

/// A regular n × n lattice: particle (i, j) has index j·n + i and rest
/// position (i·h, j·h, 0).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub n: usize,
    pub h: f64,
}

impl Grid {
    /// The four particles of the rest-grid cell under world point (x, y)
    /// and their bilinear weights (clamped to the lattice).
    pub fn bilinear(&self, x: f64, y: f64) -> [(usize, f64); 4] {
        let n = self.n;
        let (u, v) = (x / self.h, y / self.h);
        let i = (u.floor().max(0.0) as usize).min(n - 2);
        let j = (v.floor().max(0.0) as usize).min(n - 2);
        let (fu, fv) = (
            (u - i as f64).clamp(0.0, 1.0),
            (v - j as f64).clamp(0.0, 1.0),
        );
        let p = j * n + i;
        [
            (p, (1.0 - fu) * (1.0 - fv)),
            (p + 1, fu * (1.0 - fv)),
            (p + n, (1.0 - fu) * fv),
            (p + n + 1, fu * fv),
        ]
    }
}

/// Particles, springs, pins, gravity and an optional body.
#[derive(Clone, Debug)]
pub struct Model {
    /// Start positions; pinned particles stay there.
    pub rest: Vec<[f64; 3]>,
    pub mass: Vec<f64>,
    pub springs: Vec<Spring>,
    pub gravity: f64,
    pub grid: Option<Grid>,
    pub body: Option<Body>,
    /// Contact penalty stiffness κ (N/m).
    pub kappa: f64,
    /// Constant external forces per particle (N); empty for none.
    pub load: Vec<[f64; 3]>,
    free_index: Vec<usize>,
    free: Vec<usize>,
}

const PINNED: usize = usize::MAX;

/// Positions of all particles and the body's pose (c_z, a_x, a_y).
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub x: Vec<[f64; 3]>,
    pub b: [f64; 3],
}

/// Which Hessian to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HessianKind {
    /// The true second derivative (indefinite where springs are compressed).
    Exact,
    /// Compressed springs' transverse part clamped to 0 and contact by
    /// Gauss–Newton: positive semi-definite.
    Projected,
}

/// Largest |a|² accepted (|a| ≈ 7 rad): the rotation series below is
/// accurate there, and a body rotated further has toppled anyway.
const MAX_ROT_SQ: f64 = 50.0;

/// sin t / t and (1 − cos t)/t² as functions of s = t², with their first
/// two derivatives in s, by their Taylor series (exact to round-off for
/// s ≤ MAX_ROT_SQ, and smooth at s = 0 where the closed forms are not).
pub(crate) fn rot_coeffs(s: f64) -> ([f64; 3], [f64; 3]) {
    let mut a = [0.0; 3];
    let mut b = [0.0; 3];
    // term k: (−1)^k s^k / (2k+1)!  and  (−1)^k s^k / (2k+2)!, with the
    // powers carried from term to term (this runs for every body point at
    // every energy evaluation).
    let mut fa = 1.0; // 1/(2k+1)!
    let mut fb = 0.5; // 1/(2k+2)!
    let (mut p0, mut p1, mut p2) = (1.0, 0.0, 0.0); // s^k, k s^(k-1), k(k-1) s^(k-2)
    let mut pk1 = 0.0; // s^(k-1)
    for k in 0..40 {
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        let kf = k as f64;
        a[0] += sign * fa * p0;
        a[1] += sign * fa * p1;
        a[2] += sign * fa * p2;
        b[0] += sign * fb * p0;
        b[1] += sign * fb * p1;
        b[2] += sign * fb * p2;
        // Past the largest term (k > s) the terms only shrink: stop once
        // they are below round-off of the O(1) sums.
        if kf > s && fa * (p0 + p1 + p2) < 1e-20 {
            break;
        }
        let n = 2.0 * kf + 2.0;
        fa /= n * (n + 1.0);
        fb /= (n + 1.0) * (n + 2.0);
        // Next term k + 1: s^(k+1), (k+1) s^k, (k+1) k s^(k-1).
        let pk2 = pk1;
        pk1 = p0;
        p0 *= s;
        let k1 = kf + 1.0;
        p1 = k1 * pk1;
        p2 = k1 * kf * pk2;
    }
    (a, b)
}

/// exp([a]×)·q for a = (ax, ay, 0) (Rodrigues with series coefficients).
pub(crate) fn swing<T: Num>(ax: T, ay: T, q: [T; 3]) -> [T; 3] {
    let s = ax * ax + ay * ay;
    let (ca, cb) = rot_coeffs(s.val());
    let a = s.apply(ca[0], ca[1], ca[2]);
    let b = s.apply(cb[0], cb[1], cb[2]);
    let zero = T::c(0.0);
    // a × q and a (a·q) − s q
    let axq = [ay * q[2], zero - ax * q[2], ax * q[1] - ay * q[0]];
    let adq = ax * q[0] + ay * q[1];
    let aaq = [ax * adq - s * q[0], ay * adq - s * q[1], zero - s * q[2]];
    [
        q[0] + a * axq[0] + b * aaq[0],
        q[1] + a * axq[1] + b * aaq[1],
        q[2] + a * axq[2] + b * aaq[2],
    ]
}

fn yaw_rotate<T: Num>(yaw: f64, q: [T; 3]) -> [T; 3] {
    let (s, c) = yaw.sin_cos();
    [
        q[0] * T::c(c) - q[1] * T::c(s),
        q[0] * T::c(s) + q[1] * T::c(c),
        q[2],
    ]
}

impl Body {
    /// World position of body point `p` at pose `b`.
    pub(crate) fn world<T: Num>(&self, b: [T; 3], p: [f64; 3]) -> [T; 3] {
        let q = yaw_rotate(self.yaw, [T::c(p[0]), T::c(p[1]), T::c(p[2])]);
        let r = swing(b[1], b[2], q);
        [
            r[0] + T::c(self.center_xy[0]),
            r[1] + T::c(self.center_xy[1]),
            r[2] + b[0],
        ]
    }

    /// Body-frame position of world point `x` at pose `b`.
    fn local<T: Num>(&self, b: [T; 3], x: [T; 3]) -> [T; 3] {
        let d = [
            x[0] - T::c(self.center_xy[0]),
            x[1] - T::c(self.center_xy[1]),
            x[2] - b[0],
        ];
        let r = swing(-b[1], -b[2], d);
        yaw_rotate(-self.yaw, r)
    }

    /// The 3 × 3 rotation matrix at pose b (rows).
    pub fn rotation(&self, b: [f64; 3]) -> [[f64; 3]; 3] {
        let mut r = [[0.0; 3]; 3];
        for (c, e) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
            .into_iter()
            .enumerate()
        {
            let col = swing(b[1], b[2], yaw_rotate(self.yaw, e));
            for (row, v) in col.into_iter().enumerate() {
                r[row][c] = v;
            }
        }
        r
    }

    /// Lowest body-frame z of anything that touches the cloth.
    fn lowest_z(&self) -> f64 {
        let tips = self.tips.iter().map(|t| t[2] - self.tip_radius);
        let boxes = self.boxes.iter().map(|b| b.center[2] - b.half[2]);
        tips.chain(boxes).fold(f64::INFINITY, f64::min)
    }
}

/// Which feature of a triangle is closest to a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Feature {
    Face,
    Edge(usize, usize),
    Vertex(usize),
}

/// Closest feature of triangle `t` to point `p` (Ericson, Real-Time
/// Collision Detection §5.1.5).
fn closest_feature(t: [[f64; 3]; 3], p: [f64; 3]) -> Feature {
    let [a, b, c] = t;
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return Feature::Vertex(0);
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return Feature::Vertex(1);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return Feature::Edge(0, 1);
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return Feature::Vertex(2);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return Feature::Edge(0, 2);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return Feature::Edge(1, 2);
    }
    Feature::Face
}

fn tsub<T: Num>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn tdot<T: Num>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn tcross<T: Num>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Squared distance from p to feature `f` of triangle `t`.
fn feature_dist2<T: Num>(t: [[T; 3]; 3], p: [T; 3], f: Feature) -> T {
    match f {
        Feature::Vertex(i) => {
            let w = tsub(p, t[i]);
            tdot(w, w)
        }
        Feature::Edge(i, j) => {
            let e = tsub(t[j], t[i]);
            let w = tsub(p, t[i]);
            let we = tdot(w, e);
            tdot(w, w) - we * we * tdot(e, e).recip()
        }
        Feature::Face => {
            let n = tcross(tsub(t[1], t[0]), tsub(t[2], t[0]));
            let h = tdot(tsub(p, t[0]), n);
            h * h * tdot(n, n).recip()
        }
    }
}

/// φ = distance from a spherical tip's centre p to triangle t minus the
/// tip radius (negative when the tip presses into the cloth), or None when
/// out of reach. The distance to each triangle is C¹ across its feature
/// regions, so the contact energy summed over triangles is C¹ even where a
/// tip sits in a dip of the cloth touching several triangles (a vertical
/// gap to the piecewise-linear surface would pull the tip onto a mesh
/// vertex, a kink where Newton cannot converge).
fn tip_phi<T: Num>(t: [[T; 3]; 3], p: [T; 3], radius: f64) -> Option<T> {
    let tv = t.map(|v| v.map(|c| c.val()));
    let pv = p.map(|c| c.val());
    let f = closest_feature(tv, pv);
    let d2 = feature_dist2(t, p, f);
    let d2v = d2.val();
    if d2v.is_nan() || d2v >= radius * radius || d2v <= 0.0 {
        return None;
    }
    let d = d2v.sqrt();
    Some(d2.apply(d, 0.5 / d, -0.25 / (d * d2v)) - T::c(radius))
}

/// Penetration depth −φ of a cloth vertex inside a box (body frame), or None.
fn box_phi<T: Num>(bx: &BoxShape, p: [T; 3]) -> Option<T> {
    let mut best = f64::NEG_INFINITY;
    let mut arg = 0;
    let mut sign = 1.0;
    for k in 0..3 {
        let v = p[k].val() - bx.center[k];
        let d = v.abs() - bx.half[k];
        if d > best {
            best = d;
            arg = k;
            sign = if v >= 0.0 { 1.0 } else { -1.0 };
        }
    }
    if best >= 0.0 {
        return None;
    }
    Some((p[arg] - T::c(bx.center[arg])) * T::c(sign) - T::c(bx.half[arg]))
}

/// Where derivatives of one contact term go: a DoF index or nothing (pinned).
type DofMap<const N: usize> = [Option<usize>; N];

impl Model {
    pub fn new(
        rest: Vec<[f64; 3]>,
        mass: Vec<f64>,
        springs: Vec<Spring>,
        pinned: &[bool],
        gravity: f64,
    ) -> Model {
        let mut free_index = vec![PINNED; rest.len()];
        let mut free = Vec::new();
        for (p, &is_pinned) in pinned.iter().enumerate() {
            if !is_pinned {
                free_index[p] = free.len();
                free.push(p);
            }
        }
        Model {
            rest,
            mass,
            springs,
            gravity,
            grid: None,
            body: None,
            kappa: 0.0,
            load: Vec::new(),
            free_index,
            free,
        }
    }

    pub fn n_particles(&self) -> usize {
        self.rest.len()
    }
    pub fn n_free(&self) -> usize {
        self.free.len()
    }
    pub fn is_pinned(&self, p: usize) -> bool {
        self.free_index[p] == PINNED
    }
    /// Number of unknowns.
    pub fn ndof(&self) -> usize {
        3 * self.free.len() + if self.body.is_some() { 3 } else { 0 }
    }
    /// First body DoF.
    pub fn body_base(&self) -> usize {
        3 * self.free.len()
    }
    /// A nested-dissection elimination order of the unknowns (position →
    /// unknown) for a lattice model, None for any other. The lattice is cut
    /// by its middle row or column (one line separates an 8-neighbour
    /// stencil), each half ordered the same way, the separator last; the
    /// body's unknowns, coupled to every particle, come after everything.
    /// On the 30 × 30 table this is the order a 2-D grid wants, which
    /// minimum degree only approximates.
    pub fn dissection_order(&self) -> Option<Vec<usize>> {
        let n = self.grid.as_ref()?.n;
        if n * n != self.n_particles() {
            return None;
        }
        let mut nodes = Vec::with_capacity(n * n);
        dissect(n, [0, n], [0, n], &mut nodes);
        let mut order = Vec::with_capacity(self.ndof());
        for p in nodes {
            if let Some(d) = self.dof(p) {
                order.extend([d, d + 1, d + 2]);
            }
        }
        order.extend(self.body_base()..self.ndof());
        (order.len() == self.ndof()).then_some(order)
    }

    fn dof(&self, p: usize) -> Option<usize> {
        let f = self.free_index[p];
        (f != PINNED).then(|| 3 * f)
    }

    /// Flat cloth at rest; the body's lowest point just touching z = 0.
    pub fn initial_state(&self) -> State {
        let cz = self.body.as_ref().map_or(0.0, |b| -b.lowest_z());
        State {
            x: self.rest.clone(),
            b: [cz, 0.0, 0.0],
        }
    }

    /// The body placed on a given cloth shape: level, its lowest point
    /// just above the cloth under each tip.
    pub fn place_body(&self, x: Vec<[f64; 3]>) -> State {
        let Some(body) = &self.body else {
            return State { x, b: [0.0; 3] };
        };
        let mut cz = -body.lowest_z();
        if let Some(g) = &self.grid {
            // On the given shape, not above the flat sheet: a sagging cloth
            // lies below z = 0, and a body left there would free-fall.
            cz = f64::NEG_INFINITY;
            for t in &body.tips {
                let p: [f64; 3] = body.world([0.0; 3], *t);
                // Cloth height under the tip, bilinear in the rest grid.
                let zc: f64 = g
                    .bilinear(p[0], p[1])
                    .iter()
                    .map(|&(q, w)| w * x[q][2])
                    .sum();
                cz = cz.max(zc - (t[2] - body.tip_radius));
            }
            for bx in &body.boxes {
                // Boxes rest on tips in every scenario we build; keep their
                // bottom above the highest cloth point under them anyway.
                let r = (bx.half[0].powi(2) + bx.half[1].powi(2)).sqrt();
                let c: [f64; 3] = body.world([0.0; 3], bx.center);
                let zmax = x
                    .iter()
                    .filter(|q| (q[0] - c[0]).hypot(q[1] - c[1]) <= r)
                    .map(|q| q[2])
                    .fold(f64::NEG_INFINITY, f64::max);
                if zmax.is_finite() {
                    cz = cz.max(zmax - (bx.center[2] - bx.half[2]) + 1e-9);
                }
            }
        }
        if !cz.is_finite() {
            cz = -body.lowest_z();
        }
        State {
            x,
            b: [cz, 0.0, 0.0],
        }
    }

    /// Largest displacement one Newton step may make (m): half the tip
    /// radius with a body, so that no tip can jump through the cloth
    /// between two energy evaluations (penalty contact has no barrier).
    pub fn max_step(&self) -> Option<f64> {
        self.body.as_ref().map(|b| 0.5 * b.tip_radius)
    }

    /// |d|∞ measured as displacement: cloth DoFs and c_z in metres,
    /// rotations times the body's radius.
    pub fn step_size(&self, d: &[f64]) -> f64 {
        let nb = self.body_base();
        let mut m = d[..nb].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if let Some(b) = &self.body {
            m = m.max(d[nb].abs());
            m = m.max((d[nb + 1].abs() + d[nb + 2].abs()) * b.length.max(b.tip_radius));
        }
        m
    }

    /// s ⊕ α d.
    pub fn step(&self, s: &State, d: &[f64], alpha: f64) -> State {
        let mut out = s.clone();
        for (f, &p) in self.free.iter().enumerate() {
            for a in 0..3 {
                out.x[p][a] += alpha * d[3 * f + a];
            }
        }
        if self.body.is_some() {
            let nb = self.body_base();
            for a in 0..3 {
                out.b[a] += alpha * d[nb + a];
            }
        }
        out
    }

    /// Lumped mass per DoF (rotational DoFs: M·length²).
    pub fn dof_mass(&self) -> Vec<f64> {
        let mut m = Vec::with_capacity(self.ndof());
        for &p in &self.free {
            m.extend([self.mass[p]; 3]);
        }
        if let Some(b) = &self.body {
            let i = b.mass * b.length * b.length;
            m.extend([b.mass, i, i]);
        }
        m
    }

    /// The force scale each DoF's residual is measured against: the
    /// largest particle weight for cloth DoFs, M g (and M g·length for
    /// rotations) for the body. Zero without gravity.
    pub fn dof_weight(&self) -> Vec<f64> {
        let wmax = self
            .free
            .iter()
            .map(|&p| self.mass[p] * self.gravity)
            .fold(0.0, f64::max);
        let mut w = vec![wmax; 3 * self.free.len()];
        if let Some(b) = &self.body {
            let f = b.mass * self.gravity;
            w.extend([f, f * b.length, f * b.length]);
        }
        w
    }

    /// Triangles (particle indices) a tip sphere of radius `radius`
    /// centred at world point p can reach: those of the lattice cells
    /// within `reach` cells of p's rest-grid cell (see `contact_reach`).
    /// Every pair of a triangle's vertices is a spring, so contact adds no
    /// new Hessian entries.
    fn triangles_near(&self, p: [f64; 3], reach: isize, mut f: impl FnMut([usize; 3])) {
        let Some(g) = self.grid.as_ref() else { return };
        if !(p[0].is_finite() && p[1].is_finite()) {
            return;
        }
        let n = g.n as isize;
        let ci = (p[0] / g.h)
            .floor()
            .clamp(-(reach + 1) as f64, (n + reach) as f64) as isize;
        let cj = (p[1] / g.h)
            .floor()
            .clamp(-(reach + 1) as f64, (n + reach) as f64) as isize;
        for dj in -reach..=reach {
            for di in -reach..=reach {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i >= n - 1 || j >= n - 1 {
                    continue;
                }
                let v00 = (j * n + i) as usize;
                let (v10, v01) = (v00 + 1, v00 + g.n);
                let v11 = v01 + 1;
                // Both triangulations of the cell: the contact surface keeps
                // the lattice's mirror symmetries (one diagonal would make a
                // symmetric table rock toward it).
                f([v00, v10, v11]);
                f([v00, v11, v01]);
                f([v00, v10, v01]);
                f([v10, v11, v01]);
            }
        }
    }

    /// The tip contacts' energy at s, over the triangles within `reach`
    /// cells of each tip (None: `contact_reach`'s window); with reach ≥ n
    /// every triangle of the lattice (the brute force tests compare with).
    #[cfg(test)]
    pub(crate) fn tip_contact_energy(&self, s: &State, reach: Option<isize>) -> f64 {
        let Some(body) = &self.body else { return 0.0 };
        let reach = reach.unwrap_or_else(|| self.contact_reach(s, body.tip_radius));
        let mut e = 0.0;
        self.for_each_tip_contact(s, reach, |c| {
            if let Contact::Tip { tri, tip } = c {
                e += self.tip_energy(body, s, tri, tip);
            }
        });
        e
    }

    /// κ/2·min(φ, 0)² of tip `tip` against triangle `tri`.
    fn tip_energy(&self, body: &Body, s: &State, tri: [usize; 3], tip: usize) -> f64 {
        let pts = [s.x[tri[0]], s.x[tri[1]], s.x[tri[2]]];
        let p = body.world(s.b, body.tips[tip]);
        tip_phi(pts, p, body.tip_radius).map_or(0.0, |phi| 0.5 * self.kappa * phi * phi)
    }

    /// Cells around a tip's rest-grid cell that hold every triangle within
    /// `radius` of it at state s: ⌈(radius + drift)/h⌉, drift the largest
    /// in-plane displacement (∞-norm) of a particle from its rest-grid
    /// place. Why that is enough: the triangle's point nearest the tip is
    /// a convex combination of its vertices, so it lies within `drift` of
    /// the same combination of their rest places, a point of the
    /// triangle's rest cell; that cell is therefore within radius + drift
    /// of the tip along each axis. Why computed, not fixed: a fixed window
    /// of cells shrinks with the spacing, and on fine lattices (h below
    /// the tip radius) triangles in reach fell outside it and came in and
    /// out of the energy between two states, a jump Newton cannot
    /// converge across (the table stalled from n = 120 on).
    fn contact_reach(&self, s: &State, radius: f64) -> isize {
        let Some(g) = self.grid.as_ref() else {
            return 0;
        };
        let mut drift = 0.0f64;
        for (q, x) in s.x.iter().enumerate() {
            let (i, j) = ((q % g.n) as f64, (q / g.n) as f64);
            drift = drift
                .max((x[0] - i * g.h).abs())
                .max((x[1] - j * g.h).abs());
        }
        // A hair of margin for the rounding of p/h and of the positions.
        let cells = ((radius + drift) / g.h * (1.0 + 1e-9) + 1e-9).ceil();
        if cells.is_finite() {
            cells.clamp(1.0, g.n as f64) as isize
        } else {
            g.n as isize
        }
    }

    /// Total potential Π; +∞ for states outside the model's domain
    /// (a body rotated past the series' range, non-finite positions).
    pub fn energy(&self, k: &[f64], s: &State) -> f64 {
        let mut e = 0.0;
        for (sp, &ks) in self.springs.iter().zip(k) {
            let d = sub(s.x[sp.i], s.x[sp.j]);
            let l = norm(d);
            e += 0.5 * ks * (l - sp.rest) * (l - sp.rest);
        }
        for &p in &self.free {
            e += self.mass[p] * self.gravity * s.x[p][2];
        }
        for (p, f) in self.load.iter().enumerate() {
            if !self.is_pinned(p) {
                e -= dot(*f, s.x[p]);
            }
        }
        if let Some(body) = &self.body {
            if s.b[1] * s.b[1] + s.b[2] * s.b[2] > MAX_ROT_SQ {
                return f64::INFINITY;
            }
            e += body.mass * self.gravity * s.b[0];
            self.for_each_contact(s, |c| {
                e += match c {
                    Contact::Tip { tri, tip } => self.tip_energy(body, s, tri, tip),
                    Contact::Vertex { p, bx } => {
                        let loc = body.local(s.b, s.x[p]);
                        box_phi(&body.boxes[bx], loc)
                            .map_or(0.0, |phi| 0.5 * self.kappa * phi * phi)
                    }
                };
            });
        }
        if e.is_finite() { e } else { f64::INFINITY }
    }

    /// Contact candidates at state s: each tip with the triangle under it,
    /// each cloth vertex near a box.
    fn for_each_contact(&self, s: &State, mut f: impl FnMut(Contact)) {
        let Some(body) = &self.body else { return };
        self.for_each_tip_contact(s, self.contact_reach(s, body.tip_radius), &mut f);
        for (bx, shape) in body.boxes.iter().enumerate() {
            let c = body.world(s.b, shape.center);
            let r2 = dot(shape.half, shape.half) * 1.0001;
            for (p, x) in s.x.iter().enumerate() {
                let d = sub(*x, c);
                if dot(d, d) < r2 {
                    f(Contact::Vertex { p, bx });
                }
            }
        }
    }

    /// Each tip with every triangle within `reach` cells of it.
    fn for_each_tip_contact(&self, s: &State, reach: isize, mut f: impl FnMut(Contact)) {
        let Some(body) = &self.body else { return };
        for (tip, &t) in body.tips.iter().enumerate() {
            let p = body.world(s.b, t);
            self.triangles_near(p, reach, |tri| f(Contact::Tip { tri, tip }));
        }
    }

    /// ∇Π into g (length ndof); returns Π.
    pub fn gradient(&self, k: &[f64], s: &State, g: &mut [f64]) -> f64 {
        g.fill(0.0);
        for (sp, &ks) in self.springs.iter().zip(k) {
            let d = sub(s.x[sp.i], s.x[sp.j]);
            let l = norm(d);
            if l == 0.0 {
                continue;
            }
            let f = ks * (l - sp.rest) / l;
            if let Some(di) = self.dof(sp.i) {
                for a in 0..3 {
                    g[di + a] += f * d[a];
                }
            }
            if let Some(dj) = self.dof(sp.j) {
                for a in 0..3 {
                    g[dj + a] -= f * d[a];
                }
            }
        }
        for (fi, &p) in self.free.iter().enumerate() {
            g[3 * fi + 2] += self.mass[p] * self.gravity;
            if let Some(f) = self.load.get(p) {
                for a in 0..3 {
                    g[3 * fi + a] -= f[a];
                }
            }
        }
        if let Some(body) = &self.body {
            g[self.body_base()] += body.mass * self.gravity;
            self.contact_derivatives::<Dual<12>, Dual<6>>(
                s,
                HessianKind::Exact,
                &mut |i, v| g[i] += v,
                &mut |_, _, _| {},
            );
        }
        self.energy(k, s)
    }

    /// Contact gradient (into `grad`) and, with second-order numbers
    /// (`T12`/`T6` = [`Jet`]), Hessian (into `hess(row, col, v)`, every
    /// (row, col) pair, both triangles); with [`Dual`] only the gradient.
    fn contact_derivatives<T12: Diff<12>, T6: Diff<6>>(
        &self,
        s: &State,
        kind: HessianKind,
        grad: &mut dyn FnMut(usize, f64),
        hess: &mut dyn FnMut(usize, usize, f64),
    ) {
        let Some(body) = &self.body else { return };
        let nb = self.body_base();
        let bdofs = [Some(nb), Some(nb + 1), Some(nb + 2)];
        let kappa = self.kappa;
        // A tip's world position depends on the pose alone (variables
        // 9..12 of every contact of that tip): built once per tip, not once
        // per triangle it touches.
        let mut tip_world: Option<(usize, [T12; 3])> = None;
        // Most candidates are out of reach: test them in plain f64 first and
        // build the (costly) jets only for active contacts.
        self.for_each_contact(s, |c| match c {
            Contact::Tip { tri, tip }
                if tip_phi(
                    [s.x[tri[0]], s.x[tri[1]], s.x[tri[2]]],
                    body.world(s.b, body.tips[tip]),
                    body.tip_radius,
                )
                .is_none() => {}
            Contact::Vertex { p, bx }
                if box_phi(&body.boxes[bx], body.local(s.b, s.x[p])).is_none() => {}
            Contact::Tip { tri, tip } => {
                let mut pts = [[T12::c(0.0); 3]; 3];
                let mut map: DofMap<12> = [None; 12];
                for (v, &p) in tri.iter().enumerate() {
                    for a in 0..3 {
                        pts[v][a] = T12::var(s.x[p][a], 3 * v + a);
                        map[3 * v + a] = self.dof(p).map(|d| d + a);
                    }
                }
                map[9..12].copy_from_slice(&bdofs);
                let w = match tip_world {
                    Some((t, w)) if t == tip => w,
                    _ => {
                        let b = [
                            T12::var(s.b[0], 9),
                            T12::var(s.b[1], 10),
                            T12::var(s.b[2], 11),
                        ];
                        let w = body.world(b, body.tips[tip]);
                        tip_world = Some((tip, w));
                        w
                    }
                };
                if let Some(phi) = tip_phi(pts, w, body.tip_radius) {
                    scatter_penalty(kappa, &phi, &map, kind, grad, hess);
                }
            }
            Contact::Vertex { p, bx } => {
                let x = [
                    T6::var(s.x[p][0], 0),
                    T6::var(s.x[p][1], 1),
                    T6::var(s.x[p][2], 2),
                ];
                let b = [T6::var(s.b[0], 3), T6::var(s.b[1], 4), T6::var(s.b[2], 5)];
                let mut map: DofMap<6> = [None; 6];
                for a in 0..3 {
                    map[a] = self.dof(p).map(|d| d + a);
                }
                map[3..6].copy_from_slice(&bdofs);
                if let Some(phi) = box_phi(&body.boxes[bx], body.local(b, x)) {
                    scatter_penalty(kappa, &phi, &map, kind, grad, hess);
                }
            }
        });
    }

    /// The Hessian into `pattern`'s value array (zeroed here).
    pub fn hessian(
        &self,
        k: &[f64],
        s: &State,
        kind: HessianKind,
        pattern: &Pattern,
        vals: &mut [f64],
    ) {
        vals.fill(0.0);
        for (si, (sp, &ks)) in self.springs.iter().zip(k).enumerate() {
            let d = sub(s.x[sp.i], s.x[sp.j]);
            let l = norm(d);
            let blk = spring_block(ks, d, l, sp.rest, kind);
            for (p, sign_diag) in [(sp.i, 1.0), (sp.j, 1.0)] {
                if let Some(f) = self.free_index.get(p).copied().filter(|&f| f != PINNED) {
                    let sl = &pattern.diag_slots[f];
                    let mut t = 0;
                    for a in 0..3 {
                        for b in 0..=a {
                            vals[sl[t]] += sign_diag * blk[a][b];
                            t += 1;
                        }
                    }
                }
            }
            if let Some(sl) = &pattern.spring_slots[si] {
                for a in 0..3 {
                    for b in 0..3 {
                        vals[sl[3 * a + b]] -= blk[a][b];
                    }
                }
            }
        }
        if self.body.is_some() {
            // Each off-diagonal pair arrives twice, (r, c) and (c, r):
            // the lower triangle in DoF order takes it once.
            self.contact_derivatives::<Jet<12>, Jet<6>>(s, kind, &mut |_, _| {}, &mut |r, c, v| {
                if r >= c {
                    vals[pattern.slot(r, c)] += v;
                }
            });
        }
    }
}

enum Contact {
    Tip { tri: [usize; 3], tip: usize },
    Vertex { p: usize, bx: usize },
}

fn scatter_penalty<const N: usize, T: Diff<N>>(
    kappa: f64,
    phi: &T,
    map: &DofMap<N>,
    kind: HessianKind,
    grad: &mut dyn FnMut(usize, f64),
    hess: &mut dyn FnMut(usize, usize, f64),
) {
    let (v, g) = (phi.val(), phi.grad());
    for a in 0..N {
        let Some(ra) = map[a] else { continue };
        grad(ra, kappa * v * g[a]);
        if !T::SECOND_ORDER {
            continue;
        }
        for b in 0..N {
            let Some(rb) = map[b] else { continue };
            let curv = match kind {
                HessianKind::Exact => v * phi.hess(a, b),
                HessianKind::Projected => 0.0,
            };
            hess(ra, rb, kappa * (g[a] * g[b] + curv));
        }
    }
}

/// B = k [u uᵀ + (1 − L/l)(I − u uᵀ)], transverse factor clamped at 0 when
/// projected.
pub(crate) fn spring_block(
    k: f64,
    d: [f64; 3],
    l: f64,
    rest: f64,
    kind: HessianKind,
) -> [[f64; 3]; 3] {
    let mut b = [[0.0; 3]; 3];
    if l == 0.0 {
        // Degenerate (coincident ends): only the isotropic part is defined.
        for (a, row) in b.iter_mut().enumerate() {
            row[a] = k;
        }
        return b;
    }
    let u = [d[0] / l, d[1] / l, d[2] / l];
    let mut t = 1.0 - rest / l;
    if kind == HessianKind::Projected {
        t = t.max(0.0);
    }
    for a in 0..3 {
        for c in 0..3 {
            let uu = u[a] * u[c];
            let id = if a == c { 1.0 } else { 0.0 };
            b[a][c] = k * (uu + t * (id - uu));
        }
    }
    b
}

/// Lower-triangle CSC sparsity of the Hessian, fixed for a model: cloth
/// blocks from springs, body rows dense (the contact set changes from
/// iteration to iteration, so the pattern holds every possible coupling and
/// the symbolic factorisation is computed once).
///
/// The matrix is stored in elimination order when one is given
/// ([`Pattern::ordered`]): the Hessian is then assembled where the
/// factorisation wants it, instead of being permuted on every
/// factorisation (≈ 8 % of a table solve in faer's permutation). Callers
/// address entries and vectors by DoF; only the storage is permuted.
#[derive(Clone, Debug, PartialEq)]
pub struct Pattern {
    pub n: usize,
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    /// (order, position): `order[k]` is the DoF stored k-th and
    /// `position[d]` where DoF `d` is stored. None: DoF order.
    perm: Option<(Vec<usize>, Vec<usize>)>,
    diag_slots: Vec<[usize; 6]>,
    spring_slots: Vec<Option<[usize; 9]>>,
}

/// Where DoF `d` is stored under `perm` (a [`Pattern`]'s storage order).
fn position(perm: &Option<(Vec<usize>, Vec<usize>)>, d: usize) -> usize {
    perm.as_ref().map_or(d, |(_, p)| p[d])
}

impl Pattern {
    /// The pattern in DoF order.
    pub fn new(m: &Model) -> Pattern {
        Pattern::ordered(m, None)
    }

    /// The pattern stored in the elimination order `order` (a permutation
    /// of the DoFs, `order[k]` eliminated k-th).
    pub fn ordered(m: &Model, order: Option<Vec<usize>>) -> Pattern {
        let n = m.ndof();
        let perm = order.map(|order| {
            debug_assert_eq!(order.len(), n);
            let mut position = vec![0; n];
            for (k, &d) in order.iter().enumerate() {
                position[d] = k;
            }
            (order, position)
        });
        let mut cols: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut add = |r: usize, c: usize| {
            let (r, c) = (position(&perm, r), position(&perm, c));
            cols[r.min(c)].push(r.max(c));
        };
        for f in 0..m.n_free() {
            for a in 0..3 {
                for b in 0..=a {
                    add(3 * f + a, 3 * f + b);
                }
            }
        }
        for sp in &m.springs {
            let (fi, fj) = (m.free_index[sp.i], m.free_index[sp.j]);
            if fi != PINNED && fj != PINNED && fi != fj {
                for a in 0..3 {
                    for b in 0..3 {
                        add(3 * fi + a, 3 * fj + b);
                    }
                }
            }
        }
        if m.body.is_some() {
            for r in m.body_base()..n {
                for c in 0..n {
                    add(r, c);
                }
            }
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for col in &mut cols {
            col.sort_unstable();
            col.dedup();
            row_idx.extend_from_slice(col);
            col_ptr.push(row_idx.len());
        }
        let mut p = Pattern {
            n,
            col_ptr,
            row_idx,
            perm,
            diag_slots: Vec::new(),
            spring_slots: Vec::new(),
        };
        p.diag_slots = (0..m.n_free())
            .map(|f| {
                let mut s = [0; 6];
                let mut t = 0;
                for a in 0..3 {
                    for b in 0..=a {
                        s[t] = p.slot(3 * f + a, 3 * f + b);
                        t += 1;
                    }
                }
                s
            })
            .collect();
        p.spring_slots = m
            .springs
            .iter()
            .map(|sp| {
                let (fi, fj) = (m.free_index[sp.i], m.free_index[sp.j]);
                if fi == PINNED || fj == PINNED || fi == fj {
                    return None;
                }
                let (lo, hi) = (fi.min(fj), fi.max(fj));
                let mut s = [0; 9];
                for a in 0..3 {
                    for b in 0..3 {
                        // The off-diagonal block is symmetric in (a, b)
                        // for a spring, so row a / col b order is free.
                        s[3 * a + b] = p.slot(3 * hi + a, 3 * lo + b);
                    }
                }
                Some(s)
            })
            .collect();
        p
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Index of entry (r, c) of the symmetric matrix (DoFs, either order)
    /// in the value array.
    pub fn slot(&self, r: usize, c: usize) -> usize {
        let (r, c) = (position(&self.perm, r), position(&self.perm, c));
        let (r, c) = (r.max(c), r.min(c));
        let (s, e) = (self.col_ptr[c], self.col_ptr[c + 1]);
        match self.row_idx[s..e].binary_search(&r) {
            Ok(i) => s + i,
            Err(_) => unreachable!("entry ({r}, {c}) is outside the Hessian pattern"),
        }
    }

    /// `out[k] = x[order[k]]`: a DoF vector in storage order.
    pub fn to_storage(&self, x: &[f64], out: &mut [f64]) {
        match &self.perm {
            Some((order, _)) => {
                for (o, &d) in out.iter_mut().zip(order) {
                    *o = x[d];
                }
            }
            None => out.copy_from_slice(x),
        }
    }

    /// The inverse of [`Pattern::to_storage`].
    pub fn from_storage(&self, x: &[f64], out: &mut [f64]) {
        match &self.perm {
            Some((order, _)) => {
                for (&v, &d) in x.iter().zip(order) {
                    out[d] = v;
                }
            }
            None => out.copy_from_slice(x),
        }
    }

    /// y += H x for the symmetric matrix stored as its lower triangle
    /// (x and y by DoF).
    pub fn mul_add(&self, vals: &[f64], x: &[f64], y: &mut [f64]) {
        let dof = |k: usize| self.perm.as_ref().map_or(k, |(o, _)| o[k]);
        for c in 0..self.n {
            for t in self.col_ptr[c]..self.col_ptr[c + 1] {
                let (r, cd) = (dof(self.row_idx[t]), dof(c));
                y[r] += vals[t] * x[cd];
                if r != cd {
                    y[cd] += vals[t] * x[r];
                }
            }
        }
    }
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Contact force and torque (about the centre of mass) the cloth exerts on
/// the body, and the number of pressing contacts, from each contact's own
/// geometry (not from the pose derivatives the solver uses, so statics
/// checks are independent of them).
#[derive(Clone, Copy, Debug, Default)]
pub struct Wrench {
    pub force: [f64; 3],
    pub torque: [f64; 3],
    pub active: usize,
}

impl Model {
    pub fn contact_wrench(&self, s: &State) -> Wrench {
        let mut w = Wrench::default();
        let Some(body) = &self.body else { return w };
        let c = [body.center_xy[0], body.center_xy[1], s.b[0]];
        let kappa = self.kappa;
        let mut add = |at: [f64; 3], f: [f64; 3]| {
            let r = sub(at, c);
            for a in 0..3 {
                w.force[a] += f[a];
            }
            let t = [
                r[1] * f[2] - r[2] * f[1],
                r[2] * f[0] - r[0] * f[2],
                r[0] * f[1] - r[1] * f[0],
            ];
            for a in 0..3 {
                w.torque[a] += t[a];
            }
        };
        let mut active = 0;
        self.for_each_contact(s, |ct| match ct {
            Contact::Tip { tri, tip } => {
                let pts =
                    [s.x[tri[0]], s.x[tri[1]], s.x[tri[2]]].map(|p| p.map(Jet::<3>::constant));
                let p: [f64; 3] = body.world(s.b, body.tips[tip]);
                let pj = [Jet::var(p[0], 0), Jet::var(p[1], 1), Jet::var(p[2], 2)];
                if let Some(phi) = tip_phi(pts, pj, body.tip_radius) {
                    active += 1;
                    add(p, [0, 1, 2].map(|a| -kappa * phi.v * phi.g[a]));
                }
            }
            Contact::Vertex { p, bx } => {
                let x = s.x[p];
                let xj = [Jet::<3>::var(x[0], 0), Jet::var(x[1], 1), Jet::var(x[2], 2)];
                let bj = s.b.map(Jet::constant);
                if let Some(phi) = box_phi(&body.boxes[bx], body.local(bj, xj)) {
                    active += 1;
                    // The vertex is pushed by −κφ∇φ; the body by the reaction.
                    add(x, [0, 1, 2].map(|a| kappa * phi.v * phi.g[a]));
                }
            }
        });
        w.active = active;
        w
    }

    /// Gradient of world point `p` (body frame) w.r.t. the pose DoFs.
    pub fn body_point_jacobian(&self, s: &State, p: [f64; 3]) -> [[f64; 3]; 3] {
        let Some(body) = &self.body else {
            return [[0.0; 3]; 3];
        };
        let b = [
            Jet::<3>::var(s.b[0], 0),
            Jet::var(s.b[1], 1),
            Jet::var(s.b[2], 2),
        ];
        body.world(b, p).map(|c| c.g)
    }

    /// DoF index of particle p's coordinate 0, if free.
    pub fn particle_dof(&self, p: usize) -> Option<usize> {
        self.dof(p)
    }
}

/// Nested dissection of lattice nodes [i0, i1) × [j0, j1) (particle
/// j·n + i) into `out`: both halves, then the separating line.
fn dissect(n: usize, [i0, i1]: [usize; 2], [j0, j1]: [usize; 2], out: &mut Vec<usize>) {
    let (w, h) = (i1 - i0, j1 - j0);
    if w == 0 || h == 0 {
        return;
    }
    if w * h <= 6 {
        for j in j0..j1 {
            out.extend((i0..i1).map(|i| j * n + i));
        }
    } else if w >= h {
        let c = i0 + w / 2;
        dissect(n, [i0, c], [j0, j1], out);
        dissect(n, [c + 1, i1], [j0, j1], out);
        out.extend((j0..j1).map(|j| j * n + c));
    } else {
        let c = j0 + h / 2;
        dissect(n, [i0, i1], [j0, c], out);
        dissect(n, [i0, i1], [c + 1, j1], out);
        out.extend((i0..i1).map(|i| c * n + i));
    }
}
