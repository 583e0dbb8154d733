//! Adjoint sensitivities of the equilibrium (notes §5) and the body's
//! summary at equilibrium.
//!
//! At x* with g(x*, k) = ∇Π = 0, an objective J(x*) has
//! dJ/dk_s = −λᵀ ∂g/∂k_s with H λ = ∂J/∂x, H the EXACT Hessian (a clamped
//! one gives wrong gradients where springs are compressed). For a spring,
//! ∂g_i/∂k_s = (l − L) u = −∂g_j/∂k_s, so dJ/dk_s = −(l − L) u·(λ_i − λ_j).
//! One factorisation serves all springs. This module does not know maps:
//! chaining k through them is the caller's business.

use super::model::{Body, Model, State, sub};
use super::newton::{Workspace, solve_exact_hessian};
use super::{BodyResult, SimError, SimResult};

pub(crate) fn state_of(result: &SimResult) -> State {
    State {
        x: result.positions.clone(),
        b: result.body.as_ref().map_or([0.0; 3], |b| b.pose),
    }
}

pub(crate) fn dk(
    ws: &mut Workspace,
    m: &Model,
    k: &[f64],
    result: &SimResult,
    dj: &[f64],
) -> Result<Vec<f64>, SimError> {
    let np = m.n_particles();
    if result.positions.len() != np {
        return Err(SimError::Invalid {
            field: "result",
            value: format!("{} positions", result.positions.len()),
            expected: format!("{np} positions (the input's lattice)"),
        });
    }
    if dj.len() != 3 * np + 3 {
        return Err(SimError::GradientLength {
            len: dj.len(),
            expected: 3 * np + 3,
        });
    }
    if let Some((i, v)) = dj.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(SimError::Invalid {
            field: "dj_dstate",
            value: format!("{v} at index {i}"),
            expected: "finite values".into(),
        });
    }
    let s = state_of(result);
    let mut lambda = vec![0.0; m.ndof()];
    for p in 0..np {
        if let Some(d) = m.particle_dof(p) {
            lambda[d..d + 3].copy_from_slice(&dj[3 * p..3 * p + 3]);
        }
    }
    if m.body.is_some() {
        let nb = m.body_base();
        lambda[nb..nb + 3].copy_from_slice(&dj[3 * np..3 * np + 3]);
    }
    solve_exact_hessian(ws, m, k, &s, &mut lambda)?;
    let lam = |p: usize| -> [f64; 3] {
        m.particle_dof(p)
            .map_or([0.0; 3], |d| [lambda[d], lambda[d + 1], lambda[d + 2]])
    };
    Ok(m.springs
        .iter()
        .map(|sp| {
            let d = sub(s.x[sp.i], s.x[sp.j]);
            let l = super::model::norm(d);
            if l == 0.0 {
                return 0.0;
            }
            let f = (l - sp.rest) / l;
            let dl = sub(lam(sp.i), lam(sp.j));
            -f * super::model::dot(d, dl)
        })
        .collect())
}

pub(crate) fn body_result(m: &Model, b: &Body, s: &State) -> BodyResult {
    let rotation = b.rotation(s.b);
    let up = [rotation[0][2], rotation[1][2], rotation[2][2]];
    let tilt_deg = up[2].clamp(-1.0, 1.0).acos().to_degrees();
    let hn = (up[0] * up[0] + up[1] * up[1]).sqrt();
    let tilt_toward = if hn > 0.0 {
        [up[0] / hn, up[1] / hn]
    } else {
        [0.0, 0.0]
    };
    let corners = b.corners.map(|c| b.world(s.b, c));
    let corner_height_grad = b.corners.map(|c| m.body_point_jacobian(s, c)[2]);
    let w = m.contact_wrench(s);
    BodyResult {
        center: [b.center_xy[0], b.center_xy[1], s.b[0]],
        rotation,
        pose: s.b,
        tilt_deg,
        tilt_toward,
        corners,
        corner_heights: corners.map(|c| c[2]),
        corner_height_grad,
        contact_force: w.force,
        contact_torque: w.torque,
        active_contacts: w.active,
    }
}
