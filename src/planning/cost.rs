//! Stitch cost functions (thesis §3.1.3, §3.1.9), in millimetres.
//!
//! * isotropic, eq. 3.5: `−α^(−|w−v|) · β^(−|(v−u)·(w−v)|)` for the stitch
//!   v→w with predecessor u→v; it favours short stitches and 90° turns.
//! * anisotropic, eq. 3.6: `−α^(−|v−u|) · β^(|(v−u)·n|)` for the stitch
//!   u→v with n the unit axis at u; axial, so n and −n cost the same.
//! * mixed: `(1 − ω)·aniso + ω·iso` (eq. 3.7 names the wrong equations,
//!   see design.md); ω is global or per point (blue channel); points with
//!   no preferred direction are planned isotropically (ω = 1).
//! * `length`: the Euclidean stitch length, for plain tours.
//!
//! Vectors are raw (unnormalised) mm, as in the thesis, so the dot terms are
//! mm². With α, β > 1 and ln β < ln α (the defaults), the anisotropic cost
//! orders candidates at one point by the stretched length
//! |d|·(ln α − ln β·|cos θ|): short and aligned is best, as the thesis'
//! plans show. This module knows nothing of graphs or tours.

use serde::{Deserialize, Serialize};

/// Which objective the planners minimise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum CostKind {
    /// The thesis' costs: eq. 3.5 / 3.6 mixed by ω.
    #[default]
    Thesis,
    /// Euclidean stitch length (ω, α, β unused).
    Length,
}

impl std::str::FromStr for CostKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "thesis" => Ok(CostKind::Thesis),
            "length" => Ok(CostKind::Length),
            _ => Err(format!("unknown cost `{s}`; known: thesis, length")),
        }
    }
}

/// Default α (ln α ≈ 0.69 per mm) and β (ln β ≈ 0.41 per mm): at ω = 0 an
/// aligned stitch costs like one 2.4× shorter perpendicular one, and the
/// SCR rises smoothly with ω (see `anistitch calibrate`, BENCHMARKS.md).
pub const DEFAULT_ALPHA: f64 = 2.0;
pub const DEFAULT_BETA: f64 = 1.5;

/// Isotropic cost (eq. 3.5) of the stitch v→w after the stitch u→v
/// (`None` when v→w is the first stitch: no turn term).
#[inline]
pub fn iso(ln_alpha: f64, ln_beta: f64, u: Option<[f64; 2]>, v: [f64; 2], w: [f64; 2]) -> f64 {
    let (dx, dy) = (w[0] - v[0], w[1] - v[1]);
    let len = (dx * dx + dy * dy).sqrt();
    let dot = match u {
        Some(u) => ((v[0] - u[0]) * dx + (v[1] - u[1]) * dy).abs(),
        None => 0.0,
    };
    -(-ln_alpha * len - ln_beta * dot).exp()
}

/// Anisotropic cost (eq. 3.6) of the stitch u→v with unit axis `n` at u.
#[inline]
pub fn aniso(ln_alpha: f64, ln_beta: f64, u: [f64; 2], v: [f64; 2], n: [f64; 2]) -> f64 {
    let (dx, dy) = (v[0] - u[0], v[1] - u[1]);
    let len = (dx * dx + dy * dy).sqrt();
    let dot = (dx * n[0] + dy * n[1]).abs();
    -(-ln_alpha * len + ln_beta * dot).exp()
}

/// Mixed cost (1 − ω)·aniso + ω·iso.
#[inline]
pub fn mixed(omega: f64, aniso: f64, iso: f64) -> f64 {
    (1.0 - omega) * aniso + omega * iso
}

/// The cost model bound to a point set: per-point axis and ω.
#[derive(Debug, Clone)]
pub struct CostModel {
    pub kind: CostKind,
    pub ln_alpha: f64,
    pub ln_beta: f64,
    /// Unit axis at each point, `None` where isotropic.
    pub axis: Vec<Option<[f64; 2]>>,
    /// ω at each point (1 where isotropic).
    pub omega: Vec<f64>,
}

impl CostModel {
    /// Cost of the stitch from→to, with the stitch pred→from before it.
    #[inline]
    pub fn stitch(&self, pts: &[[f64; 2]], pred: Option<usize>, from: usize, to: usize) -> f64 {
        let (u, v) = (pts[from], pts[to]);
        match self.kind {
            CostKind::Length => ((v[0] - u[0]).powi(2) + (v[1] - u[1]).powi(2)).sqrt(),
            CostKind::Thesis => {
                let om = self.omega[from];
                let i = if om > 0.0 {
                    iso(self.ln_alpha, self.ln_beta, pred.map(|p| pts[p]), u, v)
                } else {
                    0.0
                };
                let a = match (self.axis[from], om < 1.0) {
                    (Some(n), true) => aniso(self.ln_alpha, self.ln_beta, u, v, n),
                    _ => 0.0,
                };
                mixed(om, a, i)
            }
        }
    }

    /// The pure anisotropic cost at `from` (Algorithm 2 compares these);
    /// the length cost where `from` has no axis.
    #[inline]
    pub fn aniso_only(&self, pts: &[[f64; 2]], from: usize, to: usize) -> f64 {
        match self.axis[from] {
            Some(n) => aniso(self.ln_alpha, self.ln_beta, pts[from], pts[to], n),
            None => iso(self.ln_alpha, self.ln_beta, None, pts[from], pts[to]),
        }
    }

    /// The half of [`CostModel::node`] that x's edge to r contributes when
    /// its other edge is no stitch (a jump): no turn to weigh, so the
    /// isotropic term is eq. 3.5 without a predecessor.
    #[inline]
    pub fn half(&self, pts: &[[f64; 2]], x: usize, r: usize) -> f64 {
        let (px, pr) = (pts[x], pts[r]);
        match self.kind {
            CostKind::Length => 0.5 * ((pr[0] - px[0]).powi(2) + (pr[1] - px[1]).powi(2)).sqrt(),
            CostKind::Thesis => {
                let om = self.omega[x];
                let mut c = 0.0;
                if om > 0.0 {
                    c += om * 0.5 * iso(self.ln_alpha, self.ln_beta, None, px, pr);
                }
                if om < 1.0
                    && let Some(n) = self.axis[x]
                {
                    c += (1.0 - om) * 0.5 * aniso(self.ln_alpha, self.ln_beta, px, pr, n);
                }
                c
            }
        }
    }

    /// Cost of a tour node x between neighbours l and r, symmetric in l and
    /// r: the mean over both traversal directions of x's stitch cost, with
    /// the anisotropic edge terms split half to each end. A cyclic tour's
    /// total of these is the mean of its two directed costs, and a move's
    /// change only touches the nodes whose neighbours change.
    #[inline]
    pub fn node(&self, pts: &[[f64; 2]], l: usize, x: usize, r: usize) -> f64 {
        let (pl, px, pr) = (pts[l], pts[x], pts[r]);
        let dl = ((pl[0] - px[0]).powi(2) + (pl[1] - px[1]).powi(2)).sqrt();
        let dr = ((pr[0] - px[0]).powi(2) + (pr[1] - px[1]).powi(2)).sqrt();
        match self.kind {
            CostKind::Length => 0.5 * (dl + dr),
            CostKind::Thesis => {
                let om = self.omega[x];
                let mut c = 0.0;
                if om > 0.0 {
                    let dot = ((px[0] - pl[0]) * (pr[0] - px[0])
                        + (px[1] - pl[1]) * (pr[1] - px[1]))
                        .abs();
                    let turn = (-self.ln_beta * dot).exp();
                    c -= om
                        * 0.5
                        * ((-self.ln_alpha * dr).exp() + (-self.ln_alpha * dl).exp())
                        * turn;
                }
                if om < 1.0
                    && let Some(n) = self.axis[x]
                {
                    c += (1.0 - om)
                        * 0.5
                        * (aniso(self.ln_alpha, self.ln_beta, px, pr, n)
                            + aniso(self.ln_alpha, self.ln_beta, px, pl, n));
                }
                c
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const LA: f64 = 1.0;
    const LB: f64 = 0.8;

    #[test]
    fn aniso_is_lowest_along_the_axis_and_axial() {
        let n = [0.6, 0.8];
        let u = [10.0, 10.0];
        let best = aniso(LA, LB, u, [u[0] + 2.0 * n[0], u[1] + 2.0 * n[1]], n);
        for k in 0..360 {
            let t = (k as f64).to_radians();
            let v = [u[0] + 2.0 * t.cos(), u[1] + 2.0 * t.sin()];
            let c = aniso(LA, LB, u, v, n);
            assert!(c >= best - 1e-12, "angle {k}: {c} < {best}");
            // n → −n changes nothing.
            assert_eq!(c, aniso(LA, LB, u, v, [-n[0], -n[1]]));
        }
        // Analytic value: aligned 2 mm stitch = −e^(−2·1 + 2·0.8).
        assert!((best + (-0.4f64).exp()).abs() < 1e-12);
        // Perpendicular: −e^(−2).
        let perp = aniso(LA, LB, u, [u[0] - 1.6, u[1] + 1.2], n);
        assert!((perp + (-2.0f64).exp()).abs() < 1e-12);
    }

    #[test]
    fn iso_favours_right_angles_over_straight_on() {
        let u = [0.0, 0.0];
        let v = [1.0, 0.0];
        let straight = iso(LA, LB, Some(u), v, [2.0, 0.0]);
        let turn = iso(LA, LB, Some(u), v, [1.0, 1.0]);
        let back = iso(LA, LB, Some(u), v, [0.0, 0.0]);
        assert!(turn < straight && turn < back);
        assert!((turn + (-1.0f64).exp()).abs() < 1e-12);
        assert!((straight + (-1.8f64).exp()).abs() < 1e-12);
        // No predecessor: only the length term.
        assert!((iso(LA, LB, None, v, [2.0, 0.0]) + (-1.0f64).exp()).abs() < 1e-12);
    }

    fn model(omega: f64, axis: Option<[f64; 2]>) -> CostModel {
        CostModel {
            kind: CostKind::Thesis,
            ln_alpha: LA,
            ln_beta: LB,
            axis: vec![axis; 3],
            omega: vec![omega; 3],
        }
    }

    proptest! {
        #[test]
        fn omega_extremes_reduce_to_the_two_terms(
            pts in proptest::collection::vec((0.0f64..10.0, 0.0f64..10.0), 3),
            t in 0.0f64..std::f64::consts::PI,
        ) {
            let p: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let n = [t.cos(), t.sin()];
            let m0 = model(0.0, Some(n));
            let m1 = model(1.0, Some(n));
            prop_assert_eq!(m0.stitch(&p, Some(0), 1, 2), aniso(LA, LB, p[1], p[2], n));
            prop_assert_eq!(m1.stitch(&p, Some(0), 1, 2), iso(LA, LB, Some(p[0]), p[1], p[2]));
            let mh = model(0.3, Some(n));
            let want = 0.7 * aniso(LA, LB, p[1], p[2], n) + 0.3 * iso(LA, LB, Some(p[0]), p[1], p[2]);
            prop_assert!((mh.stitch(&p, Some(0), 1, 2) - want).abs() < 1e-12);
        }

        #[test]
        fn node_cost_is_the_mean_of_both_directions(
            pts in proptest::collection::vec((0.0f64..10.0, 0.0f64..10.0), 3),
            t in 0.0f64..std::f64::consts::PI,
            om in 0.0f64..=1.0,
        ) {
            let p: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let m = model(om, Some([t.cos(), t.sin()]));
            let fwd = m.stitch(&p, Some(0), 1, 2);
            let bwd = m.stitch(&p, Some(2), 1, 0);
            prop_assert!((m.node(&p, 0, 1, 2) - 0.5 * (fwd + bwd)).abs() < 1e-12);
            prop_assert!((m.node(&p, 0, 1, 2) - m.node(&p, 2, 1, 0)).abs() < 1e-15);
        }
    }
}
