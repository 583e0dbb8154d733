//! Spring stiffness from the density and direction maps (thesis §3.2.4).
//!
//! k_s = k_base + k_map · ½ (k_m(p) + k_m(q)): each end of the spring samples
//! the maps bilinearly at its rest position and contributes a dimensionless
//! k_m; the two are averaged. Two models of k_m:
//!
//! * `Thesis` — eq. 3.12 exactly as printed: k_m = ω ρ + (1 − ω) |u · n|,
//!   u the spring's unit rest direction, n the map's axis (0 where the map
//!   says isotropic). The text around it says "less alignment leading to a
//!   stiffer spring" while the formula makes an aligned spring stiffer, and
//!   its direction term does not depend on ρ at all: a region without a
//!   single stitch still stiffens along n.
//! * `Default` — physically consistent: k_m = ρ [ω + (1 − ω) · 2 (u · n)²].
//!   A stitch stiffens the cloth along its own direction (cos² is the
//!   projection of a thread's axial stiffness onto the spring), the amount of
//!   thread ρ scales the whole contribution (no stitches, no stiffening), and
//!   the mean over spring directions of 2 cos² is 1, so ω only redistributes
//!   the same thread between directions. Where the map has no preferred
//!   direction, 2 (u · n)² is replaced by its mean, 1.
//!
//! We take the formula's side (aligned is stiffer) in both models: it is what
//! a stitch does physically, and it is what eq. 3.12 computes.
//!
//! Rest directions, not current ones: stiffness is a property of the
//! embroidered material, fixed before the cloth deforms, so k does not
//! depend on the state and the Hessian has no extra terms.
//!
//! Coordinates: the simulator's world has x right, y up (so z is up);
//! the maps have image axes (y down). A lattice point (X, Y) samples the
//! map at (X/size · W_mm, (1 − Y/size) · H_mm), and a map axis (n_x, n_y)
//! is (n_x, −n_y) in the world. This module does not solve anything.

use crate::maps::{DensityMap, DirectionMap};

use super::StiffnessModel;

/// Per-point map values a spring end sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMaps {
    pub rho: f64,
    /// World-frame unit axis, or none (isotropic).
    pub axis: Option<[f64; 2]>,
    pub omega: f64,
}

impl StiffnessModel {
    /// The dimensionless contribution k_m of one spring end with unit
    /// world-frame rest direction `u`.
    pub fn point_contribution(self, pm: PointMaps, u: [f64; 2]) -> f64 {
        let w = pm.omega;
        match self {
            StiffnessModel::Thesis => {
                let align = pm.axis.map_or(0.0, |n| (u[0] * n[0] + u[1] * n[1]).abs());
                w * pm.rho + (1.0 - w) * align
            }
            StiffnessModel::Default => {
                let c2 = pm.axis.map_or(1.0, |n| {
                    let c = u[0] * n[0] + u[1] * n[1];
                    2.0 * c * c
                });
                pm.rho * (w + (1.0 - w) * c2)
            }
        }
    }
}

/// Map values at world point (x, y) of a cloth of side `size` (m).
pub fn sample_point(
    density: Option<&DensityMap>,
    direction: Option<&DirectionMap>,
    omega: Option<f64>,
    size: f64,
    x: f64,
    y: f64,
) -> PointMaps {
    let (u, v) = ((x / size).clamp(0.0, 1.0), (1.0 - y / size).clamp(0.0, 1.0));
    let rho = density.map_or(0.0, |d| {
        let f = d.fabric();
        d.sample(u * f.width_mm, v * f.height_mm)
    });
    let (axis, map_omega) = match direction {
        Some(m) => {
            let f = m.fabric();
            let d = m.sample(u * f.width_mm, v * f.height_mm);
            (d.axis.map(|[ax, ay]| [ax, -ay]), d.omega)
        }
        // No direction map: nothing says where to stitch, so isotropic.
        None => (None, 1.0),
    };
    PointMaps {
        rho,
        axis,
        omega: omega.unwrap_or(map_omega),
    }
}
