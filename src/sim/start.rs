//! Where Newton starts: a cloth shape and a body pose close enough to the
//! equilibrium that the solve needs a handful of iterations instead of
//! sliding there from the flat sheet.
//!
//! The shape is a *scaled linear membrane*: the vertical load (gravity, the
//! model's loads and the body's weight shared among its contact points) is
//! put on the graph Laplacian of the springs weighted by their stiffness,
//! L z = f, solved by conjugate gradients; the result is then scaled by the
//! factor a ≥ 0 that minimises the cloth's own potential Π(a), a
//! one-dimensional convex problem (every spring's stretch grows with a, the
//! weight's work is linear in it), so a = 0 — the flat sheet — is among
//! the candidates and the start is never worse in energy than flat. The
//! body is then settled on that fixed shape (a three-DoF Newton solve) so
//! that its contacts carry its weight from the first coupled iteration.
//!
//! This is a start, not a solver: any state it returns is refined by
//! `newton::solve` to the same tolerance, and the equilibrium does not
//! depend on it (for a unique equilibrium). Models without a lattice (the
//! chains of the tests) start flat.

use super::model::{Model, State};

/// The body's weight shared equally among its contact points, each share
/// spread bilinearly over the four particles of the rest-grid cell under
/// it (N per particle; empty without a body or lattice).
fn body_loads(m: &Model) -> Vec<[f64; 3]> {
    let (Some(body), Some(g)) = (&m.body, &m.grid) else {
        return Vec::new();
    };
    let mut load = vec![[0.0; 3]; m.n_particles()];
    let share = body.mass * m.gravity / body.tips.len().max(1) as f64;
    for t in &body.tips {
        let p: [f64; 3] = body.world([0.0; 3], *t);
        if !(p[0].is_finite() && p[1].is_finite()) {
            continue;
        }
        for (q, w) in g.bilinear(p[0], p[1]) {
            load[q][2] -= share * w;
        }
    }
    load
}

/// The same cloth with the body replaced by its weight on the contact
/// points (`body_loads`) as constant loads.
pub(crate) fn loaded_cloth(m: &Model) -> Model {
    let mut cloth = m.clone();
    let extra = body_loads(m);
    if !extra.is_empty() {
        if cloth.load.is_empty() {
            cloth.load = vec![[0.0; 3]; m.n_particles()];
        }
        for (l, e) in cloth.load.iter_mut().zip(&extra) {
            l[2] += e[2];
        }
    }
    cloth.body = None;
    cloth
}

/// Vertical load on each particle (N, positive up): gravity and the
/// model's loads.
fn vertical_load(m: &Model) -> Vec<f64> {
    let mut f: Vec<f64> = m.mass.iter().map(|&mp| -mp * m.gravity).collect();
    for (p, l) in m.load.iter().enumerate() {
        f[p] += l[2];
    }
    f
}

/// z per particle (pinned ones 0) solving L z = f over the free particles
/// by Jacobi-preconditioned CG; None when it does not converge (a free
/// particle not connected to any pin) or the load is zero.
fn membrane_shape(m: &Model, k: &[f64], f: &[f64]) -> Option<Vec<f64>> {
    let np = m.n_particles();
    let mut diag = vec![0.0; np];
    for (s, &ks) in m.springs.iter().zip(k) {
        diag[s.i] += ks;
        diag[s.j] += ks;
    }
    let free = |p: usize| !m.is_pinned(p);
    let apply = |x: &[f64], y: &mut [f64]| {
        for (p, yp) in y.iter_mut().enumerate() {
            *yp = if free(p) { diag[p] * x[p] } else { 0.0 };
        }
        for (s, &ks) in m.springs.iter().zip(k) {
            if free(s.i) && free(s.j) {
                y[s.i] -= ks * x[s.j];
                y[s.j] -= ks * x[s.i];
            }
        }
    };
    let b: Vec<f64> = (0..np).map(|p| if free(p) { f[p] } else { 0.0 }).collect();
    let bnorm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    if bnorm == 0.0 || diag.iter().any(|d| !d.is_finite()) {
        return None;
    }
    let inv = |p: usize| {
        if free(p) && diag[p] > 0.0 {
            1.0 / diag[p]
        } else {
            0.0
        }
    };
    let mut x = vec![0.0; np];
    let mut r = b.clone();
    let mut z: Vec<f64> = (0..np).map(|p| inv(p) * r[p]).collect();
    let mut d = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut q = vec![0.0; np];
    // The Laplacian's condition number grows like n²: 4n iterations plus
    // slack reach 1e-8 on any lattice the simulator accepts.
    for _ in 0..(8 * (np as f64).sqrt() as usize + 50) {
        apply(&d, &mut q);
        let dq: f64 = d.iter().zip(&q).map(|(a, b)| a * b).sum();
        if dq.is_nan() || dq <= 0.0 {
            return None;
        }
        let alpha = rz / dq;
        for p in 0..np {
            x[p] += alpha * d[p];
            r[p] -= alpha * q[p];
        }
        if r.iter().map(|v| v * v).sum::<f64>().sqrt() <= 1e-8 * bnorm {
            return x.iter().all(|v| v.is_finite()).then_some(x);
        }
        for p in 0..np {
            z[p] = inv(p) * r[p];
        }
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let beta = rz_new / rz;
        rz = rz_new;
        for p in 0..np {
            d[p] = z[p] + beta * d[p];
        }
    }
    None
}

/// The rest positions displaced vertically by a·shape.
fn displaced(m: &Model, shape: &[f64], a: f64) -> Vec<[f64; 3]> {
    m.rest
        .iter()
        .zip(shape)
        .map(|(r, &z)| [r[0], r[1], r[2] + a * z])
        .collect()
}

/// The cloth start: the scaled membrane shape, or the rest positions when
/// there is no lattice, no load or no better scale than 0. `m` is a cloth
/// without a body (its contact is not part of this shape).
pub(crate) fn cloth_shape(m: &Model, k: &[f64]) -> Vec<[f64; 3]> {
    if m.grid.is_none() || m.body.is_some() {
        return m.rest.clone();
    }
    let f = vertical_load(m);
    let Some(mut shape) = membrane_shape(m, k, &f) else {
        return m.rest.clone();
    };
    let zmax = shape.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if zmax.is_nan() || zmax <= 0.0 {
        return m.rest.clone();
    }
    for z in &mut shape {
        *z /= zmax;
    }
    // Π(a) of the cloth alone under the same loads, minimised by
    // golden-section search on [0, side]: convex in a, so the bracket
    // holds the minimum.
    let side = m.grid.as_ref().map_or(1.0, |g| g.h * (g.n - 1) as f64);
    let energy = |a: f64| {
        let s = State {
            x: displaced(m, &shape, a),
            b: [0.0; 3],
        };
        m.energy(k, &s)
    };
    let (mut lo, mut hi) = (0.0, side);
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = hi - phi * (hi - lo);
    let mut d = lo + phi * (hi - lo);
    let (mut ec, mut ed) = (energy(c), energy(d));
    // 1e-7 of the side: far below the Newton step that follows.
    while hi - lo > 1e-7 * side {
        if ec < ed {
            hi = d;
            d = c;
            ed = ec;
            c = hi - phi * (hi - lo);
            ec = energy(c);
        } else {
            lo = c;
            c = d;
            ec = ed;
            d = lo + phi * (hi - lo);
            ed = energy(d);
        }
    }
    let a = 0.5 * (lo + hi);
    if energy(a) < energy(0.0) {
        displaced(m, &shape, a)
    } else {
        m.rest.clone()
    }
}

/// A model with the same body and contact whose cloth is frozen at `x`:
/// its only unknowns are the body's pose. It has no springs: between
/// pinned particles they only add a constant to the energy, and every
/// iteration of the settle would pay for all of them (≈ 2 of a table
/// simulation's ≈ 45 ms in the optimizer).
pub(crate) fn frozen_cloth(m: &Model, x: &[[f64; 3]]) -> Model {
    let pinned = vec![true; m.n_particles()];
    let mut frozen = Model::new(x.to_vec(), m.mass.clone(), Vec::new(), &pinned, m.gravity);
    frozen.grid = m.grid.clone();
    frozen.body = m.body.clone();
    frozen.kappa = m.kappa;
    frozen
}
