//! Second-order forward-mode automatic differentiation over a fixed number
//! of variables: a value with its gradient and full Hessian.
//!
//! Used for the small, geometry-heavy energy terms (leg tip against a cloth
//! triangle, cloth vertex against a box, the body's tilt rotation) whose
//! hand-written Hessians would be long and error-prone; the result is the
//! exact Hessian Newton and the adjoint need. It is NOT used for springs
//! (written out by hand, they are the hot loop) and it is not a general AD
//! library: only the operations those terms use exist.

use std::ops::{Add, Mul, Neg, Sub};

/// f, ∇f, ∇²f over N variables.
#[derive(Clone, Copy, Debug)]
pub struct Jet<const N: usize> {
    pub v: f64,
    pub g: [f64; N],
    pub h: [[f64; N]; N],
}

impl<const N: usize> Jet<N> {
    pub fn constant(v: f64) -> Self {
        Jet {
            v,
            g: [0.0; N],
            h: [[0.0; N]; N],
        }
    }

    /// The `i`-th independent variable at value `v`.
    pub fn var(v: f64, i: usize) -> Self {
        let mut j = Self::constant(v);
        j.g[i] = 1.0;
        j
    }

    /// f(self) from f, f′ and f″ at self's value (chain rule).
    pub fn apply(self, f: f64, df: f64, d2f: f64) -> Self {
        let mut r = Self::constant(f);
        for a in 0..N {
            r.g[a] = df * self.g[a];
            for b in 0..N {
                r.h[a][b] = df * self.h[a][b] + d2f * self.g[a] * self.g[b];
            }
        }
        r
    }

    pub fn scale(self, s: f64) -> Self {
        let mut r = self;
        r.v *= s;
        for a in 0..N {
            r.g[a] *= s;
            for b in 0..N {
                r.h[a][b] *= s;
            }
        }
        r
    }

    pub fn recip(self) -> Self {
        let x = self.v;
        self.apply(1.0 / x, -1.0 / (x * x), 2.0 / (x * x * x))
    }
}

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        let mut r = self;
        r.v += o.v;
        for a in 0..N {
            r.g[a] += o.g[a];
            for b in 0..N {
                r.h[a][b] += o.h[a][b];
            }
        }
        r
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        self + (-o)
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    fn neg(self) -> Self {
        self.scale(-1.0)
    }
}

impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        let mut r = Self::constant(self.v * o.v);
        for a in 0..N {
            r.g[a] = self.g[a] * o.v + self.v * o.g[a];
            for b in 0..N {
                r.h[a][b] = self.h[a][b] * o.v
                    + self.v * o.h[a][b]
                    + self.g[a] * o.g[b]
                    + o.g[a] * self.g[b];
            }
        }
        r
    }
}

impl<const N: usize> Add<f64> for Jet<N> {
    type Output = Self;
    fn add(self, o: f64) -> Self {
        let mut r = self;
        r.v += o;
        r
    }
}

impl<const N: usize> Mul<f64> for Jet<N> {
    type Output = Self;
    fn mul(self, o: f64) -> Self {
        self.scale(o)
    }
}

/// The arithmetic the geometric energy terms are written in, so that one
/// formula serves the energy (f64) and its derivatives (Jet): they cannot
/// drift apart.
pub trait Num:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self>
{
    fn c(v: f64) -> Self;
    fn val(&self) -> f64;
    fn recip(self) -> Self;
    /// f(self) given f, f′, f″ evaluated at self's value.
    fn apply(self, f: f64, df: f64, d2f: f64) -> Self;
}

impl Num for f64 {
    fn c(v: f64) -> Self {
        v
    }
    fn val(&self) -> f64 {
        *self
    }
    fn recip(self) -> Self {
        1.0 / self
    }
    fn apply(self, f: f64, _df: f64, _d2f: f64) -> Self {
        f
    }
}

impl<const N: usize> Num for Jet<N> {
    fn c(v: f64) -> Self {
        Jet::constant(v)
    }
    fn val(&self) -> f64 {
        self.v
    }
    fn recip(self) -> Self {
        Jet::recip(self)
    }
    fn apply(self, f: f64, df: f64, d2f: f64) -> Self {
        Jet::apply(self, f, df, d2f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_of_a_rational_function_match_hand_calculus() {
        // f(x, y) = x² y + 1/y at (2, 3): ∇ = (2xy, x² − 1/y²), ∇² = [[2y, 2x], [2x, 2/y³]].
        let x = Jet::<2>::var(2.0, 0);
        let y = Jet::<2>::var(3.0, 1);
        let f = x * x * y + y.recip();
        assert!((f.v - (12.0 + 1.0 / 3.0)).abs() < 1e-15);
        assert!((f.g[0] - 12.0).abs() < 1e-14);
        assert!((f.g[1] - (4.0 - 1.0 / 9.0)).abs() < 1e-14);
        assert!((f.h[0][0] - 6.0).abs() < 1e-14);
        assert!((f.h[0][1] - 4.0).abs() < 1e-14);
        assert!((f.h[1][0] - 4.0).abs() < 1e-14);
        assert!((f.h[1][1] - 2.0 / 27.0).abs() < 1e-14);
    }
}
