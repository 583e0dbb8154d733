//! Reference solver: step in time until the cloth comes to rest, the
//! thesis' way (damped symplectic Euler, forces −∇Π − γ M v).
//!
//! It exists to check Newton against an independent method and to measure
//! how much faster Newton is; it is not used by the optimizer. It stops when
//! the mean particle speed is below ε (the thesis' criterion) AND the force
//! residual is below the same tolerance Newton uses: speed alone is a weak
//! criterion (notes §1.4), the residual left depends on damping and dt.
//!
//! The body's pose DoFs (c_z, a_x, a_y) are stepped with the diagonal
//! inertia (M, M ℓ², M ℓ²): not true rigid-body dynamics, but the rest
//! state is the same static equilibrium, which is all this solver is for.

use std::sync::atomic::{AtomicBool, Ordering};

use super::model::Model;
use super::newton::{Solution, residual_scale, scaled_residual};
use super::{Convergence, SimError, SolverKind, SteppingConfig};

/// A stable explicit step: `safety` × the smallest √(m/K) over DoFs, with K
/// a Gershgorin bound of the stiffness seen by that DoF (springs and the
/// contact penalty).
pub fn stable_dt(m: &Model, k: &[f64], safety: f64) -> f64 {
    let n = m.n_particles();
    let mut kp = vec![0.0; n];
    for (s, &ks) in m.springs.iter().zip(k) {
        kp[s.i] += 2.0 * ks;
        kp[s.j] += 2.0 * ks;
    }
    let mut dt = f64::INFINITY;
    let contact = if m.body.is_some() { 2.0 * m.kappa } else { 0.0 };
    for (p, &kk) in kp.iter().enumerate() {
        if !m.is_pinned(p) {
            let kk = kk + contact;
            if kk > 0.0 {
                dt = dt.min((m.mass[p] / kk).sqrt());
            }
        }
    }
    if let Some(b) = &m.body {
        // Every tip and every vertex under a box may press at once.
        let under_box: f64 = b
            .boxes
            .iter()
            .map(|bx| {
                let h = m.grid.as_ref().map_or(1.0, |g| g.h);
                ((2.0 * bx.half[0] / h + 2.0) * (2.0 * bx.half[1] / h + 2.0)).max(1.0)
            })
            .sum();
        let kb = m.kappa * (b.tips.len() as f64 + under_box);
        dt = dt.min((b.mass / kb).sqrt());
    }
    safety * dt
}

/// Run to rest from the flat start.
pub fn run(
    m: &Model,
    k: &[f64],
    cfg: &SteppingConfig,
    cancel: Option<&AtomicBool>,
) -> Result<Solution, SimError> {
    let n = m.ndof();
    let mut s = m.initial_state();
    let mass = m.dof_mass();
    let dt = cfg.dt.unwrap_or_else(|| stable_dt(m, k, cfg.dt_safety));
    let mut v: Vec<f64> = vec![0.0; n];
    let mut g = vec![0.0; n];
    let mut dx = vec![0.0; n];
    let mut e = m.gradient(k, &s, &mut g);
    let scale = residual_scale(m, &g);
    let n_cloth = m.n_free();
    let mut residual = scaled_residual(&g, &scale);
    let mut history = vec![residual];
    let mut steps = 0;
    loop {
        let speed: f64 = (0..n_cloth)
            .map(|f| (v[3 * f].powi(2) + v[3 * f + 1].powi(2) + v[3 * f + 2].powi(2)).sqrt())
            .sum::<f64>()
            / n_cloth.max(1) as f64;
        if steps > 0 && residual <= cfg.tol && speed <= cfg.speed_eps {
            break;
        }
        if steps >= cfg.max_steps {
            return Err(SimError::NotConverged {
                solver: SolverKind::Stepping,
                iterations: steps,
                residual,
                tol: cfg.tol,
                reason: format!(
                    "not at rest after {} time steps, the most it takes; stiff springs need the more steps the stiffer they are: the newton solver finds the same equilibrium",
                    cfg.max_steps
                ),
            });
        }
        if steps % 1024 == 0 && cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(SimError::Cancelled);
        }
        for i in 0..n {
            v[i] += dt * (-g[i] / mass[i] - cfg.damping * v[i]);
            dx[i] = dt * v[i];
        }
        s = m.step(&s, &dx, 1.0);
        e = m.gradient(k, &s, &mut g);
        if !e.is_finite() {
            return Err(SimError::NotConverged {
                solver: SolverKind::Stepping,
                iterations: steps,
                residual,
                tol: cfg.tol,
                reason: format!("the explicit integration diverged (dt = {dt:e} s)"),
            });
        }
        residual = scaled_residual(&g, &scale);
        steps += 1;
        if steps % 1000 == 0 {
            history.push(residual);
        }
    }
    Ok(Solution {
        state: s,
        iterations: steps,
        history,
        residual,
        residual_abs: g.iter().fold(0.0f64, |a, &x| a.max(x.abs())),
        converged_on: Convergence::Tolerance,
        energy: e,
        projected: 0,
        saddles_left: 0,
        solver: SolverKind::Stepping,
    })
}
