//! Box bounds for CMA-ES by pycma's `BoxConstraintsLinQuadTransformation`.
//!
//! The optimizer samples an unbounded genotype; the objective sees the
//! phenotype `transform(x)`, which is the identity well inside the box,
//! quadratic in a margin near each bound and periodic (mirrored) outside,
//! so it is C¹ and every genotype maps into the box. This is not a
//! penalty method and it does not repair the distribution's mean: like
//! pycma's `BoundTransform`, the mean may drift outside while its image
//! stays feasible.

use serde::{Deserialize, Serialize};

/// Lower and upper bound per coordinate; `None` means unbounded on that
/// side (±∞ does not survive JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxBounds {
    pub lower: Vec<Option<f64>>,
    pub upper: Vec<Option<f64>>,
}

/// Why bounds are unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundsError {
    #[error("bounds: {lower} lower and {upper} upper bounds given for dimension {dim}")]
    Length {
        lower: usize,
        upper: usize,
        dim: usize,
    },
    #[error(
        "bounds: coordinate {index} has lower bound {lower} not strictly below upper bound {upper}"
    )]
    Empty {
        index: usize,
        lower: f64,
        upper: f64,
    },
    #[error("bounds: coordinate {index} has a non-finite bound {value}")]
    NotFinite { index: usize, value: f64 },
}

impl BoxBounds {
    /// The same interval `[lower, upper]` for all `dim` coordinates.
    pub fn uniform(dim: usize, lower: f64, upper: f64) -> Self {
        BoxBounds {
            lower: vec![Some(lower); dim],
            upper: vec![Some(upper); dim],
        }
    }

    pub fn validate(&self, dim: usize) -> Result<(), BoundsError> {
        if self.lower.len() != dim || self.upper.len() != dim {
            return Err(BoundsError::Length {
                lower: self.lower.len(),
                upper: self.upper.len(),
                dim,
            });
        }
        for (index, (l, u)) in self.lower.iter().zip(&self.upper).enumerate() {
            for v in [l, u].into_iter().flatten() {
                if !v.is_finite() {
                    return Err(BoundsError::NotFinite { index, value: *v });
                }
            }
            if let (Some(l), Some(u)) = (l, u)
                && l >= u
            {
                return Err(BoundsError::Empty {
                    index,
                    lower: *l,
                    upper: *u,
                });
            }
        }
        Ok(())
    }

    /// pycma's `margin_width2`: the quadratic margin is max(1, |bound|)/20,
    /// at most half the interval.
    fn margins(lb: f64, ub: f64) -> (f64, f64) {
        let w = |b: f64| b.abs().max(1.0) / 20.0;
        let half = (ub - lb) / 2.0;
        let al = if lb.is_finite() { half.min(w(lb)) } else { 1.0 };
        let au = if ub.is_finite() { half.min(w(ub)) } else { 1.0 };
        (al, au)
    }

    /// The phenotype of genotype coordinate `y` in `[lb, ub]` (either may
    /// be infinite), exactly as pycma computes it.
    pub fn transform_coordinate(y: f64, lb: f64, ub: f64) -> f64 {
        let (al, au) = Self::margins(lb, ub);
        let mut y = y;
        if y < lb - 2.0 * al - (ub - lb) / 2.0 || y > ub + 2.0 * au + (ub - lb) / 2.0 {
            let r = 2.0 * (ub - lb + al + au);
            let s = lb - 2.0 * al - (ub - lb) / 2.0;
            y -= r * ((y - s) / r).floor();
        }
        if y > ub + au {
            y -= 2.0 * (y - ub - au);
        }
        if y < lb - al {
            y += 2.0 * (lb - al - y);
        }
        if y < lb + al {
            y = lb + (y - (lb - al)).powi(2) / 4.0 / al;
        }
        if y > ub - au {
            y = ub - (y - (ub + au)).powi(2) / 4.0 / au;
        }
        y
    }

    /// Derivative of [`Self::transform_coordinate`] in `y` (for chaining a
    /// gradient through the transformation).
    pub fn transform_derivative(y: f64, lb: f64, ub: f64) -> f64 {
        let (al, au) = Self::margins(lb, ub);
        let mut y = y;
        let mut sign = 1.0;
        if y < lb - 2.0 * al - (ub - lb) / 2.0 || y > ub + 2.0 * au + (ub - lb) / 2.0 {
            let r = 2.0 * (ub - lb + al + au);
            let s = lb - 2.0 * al - (ub - lb) / 2.0;
            y -= r * ((y - s) / r).floor();
        }
        if y > ub + au {
            y -= 2.0 * (y - ub - au);
            sign = -sign;
        }
        if y < lb - al {
            y += 2.0 * (lb - al - y);
            sign = -sign;
        }
        if y < lb + al {
            return sign * 2.0 * (y - (lb - al)) / 4.0 / al;
        }
        if y > ub - au {
            return sign * -2.0 * (y - (ub + au)) / 4.0 / au;
        }
        sign
    }

    fn lu(&self, i: usize) -> (f64, f64) {
        (
            self.lower[i].unwrap_or(f64::NEG_INFINITY),
            self.upper[i].unwrap_or(f64::INFINITY),
        )
    }

    /// The phenotype of a genotype.
    pub fn transform(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .enumerate()
            .map(|(i, &y)| {
                let (l, u) = self.lu(i);
                Self::transform_coordinate(y, l, u)
            })
            .collect()
    }

    /// Elementwise derivative of [`Self::transform`].
    pub fn transform_gradient(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .enumerate()
            .map(|(i, &y)| {
                let (l, u) = self.lu(i);
                Self::transform_derivative(y, l, u)
            })
            .collect()
    }

    /// Clamp a point into the box (for projected gradient methods).
    pub fn clamp(&self, x: &mut [f64]) {
        for (i, v) in x.iter_mut().enumerate() {
            let (l, u) = self.lu(i);
            *v = v.clamp(l, u);
        }
    }

    pub fn lower_bound(&self, i: usize) -> f64 {
        self.lu(i).0
    }
    pub fn upper_bound(&self, i: usize) -> f64 {
        self.lu(i).1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_inside_and_feasible_everywhere() {
        let (l, u) = (-1.0, 2.0);
        for k in -400..400 {
            let y = k as f64 * 0.05;
            let p = BoxBounds::transform_coordinate(y, l, u);
            assert!((l..=u).contains(&p), "{y} -> {p}");
            if y > l + 0.05 + 1e-9 && y < u - 0.1 - 1e-9 {
                assert_eq!(p, y);
            }
        }
        // pycma's docstring: transform(lb − al) == lb, transform(ub + au) == ub.
        assert_eq!(BoxBounds::transform_coordinate(l - 0.05, l, u), l);
        assert_eq!(BoxBounds::transform_coordinate(u + 0.1, l, u), u);
    }

    #[test]
    fn pycma_doctest_values() {
        // pycma's BoundTransform docstring: lower bound 0, no upper bound,
        // transform([-1, 0, 1, 2]) == [0.9, 0.0125, 1, 2].
        let b = BoxBounds {
            lower: vec![Some(0.0); 4],
            upper: vec![None; 4],
        };
        let r = b.transform(&[-1.0, 0.0, 1.0, 2.0]);
        let want = [0.9, 0.0125, 1.0, 2.0];
        for (a, w) in r.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "{r:?}");
        }
    }

    #[test]
    fn derivative_matches_finite_differences() {
        let (l, u) = (0.0, 1.0);
        for k in -300..300 {
            let y = k as f64 * 0.0137 + 0.001;
            let h = 1e-7;
            let fd = (BoxBounds::transform_coordinate(y + h, l, u)
                - BoxBounds::transform_coordinate(y - h, l, u))
                / (2.0 * h);
            let d = BoxBounds::transform_derivative(y, l, u);
            assert!((fd - d).abs() < 1e-5, "y {y}: fd {fd} analytic {d}");
        }
    }

    #[test]
    fn bad_bounds_are_refused() {
        let b = BoxBounds::uniform(2, 1.0, 1.0);
        assert!(matches!(
            b.validate(2),
            Err(BoundsError::Empty { index: 0, .. })
        ));
        assert!(matches!(
            BoxBounds::uniform(2, 0.0, 1.0).validate(3),
            Err(BoundsError::Length { .. })
        ));
    }
}
