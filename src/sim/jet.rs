//! Forward-mode automatic differentiation over a fixed number of
//! variables: a value with its gradient and full Hessian ([`Jet`]), or with
//! its gradient only ([`Dual`], for the gradient evaluations that read no
//! Hessian).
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
            for b in 0..=a {
                r.h[a][b] = df * self.h[a][b] + d2f * self.g[a] * self.g[b];
            }
        }
        r.mirror();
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

    /// Copy the lower triangle of `h` onto the upper one: the products
    /// below fill only b ≤ a (a Hessian is symmetric, and the 12-variable
    /// contact jets spend most of their time in these N² loops).
    fn mirror(&mut self) {
        for a in 0..N {
            for b in 0..a {
                self.h[b][a] = self.h[a][b];
            }
        }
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
        let mut r = self;
        r.v -= o.v;
        for a in 0..N {
            r.g[a] -= o.g[a];
            for b in 0..N {
                r.h[a][b] -= o.h[a][b];
            }
        }
        r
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
            for b in 0..=a {
                r.h[a][b] = self.h[a][b] * o.v
                    + self.v * o.h[a][b]
                    + self.g[a] * o.g[b]
                    + o.g[a] * self.g[b];
            }
        }
        r.mirror();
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

/// f and ∇f over N variables: first-order forward mode, for the gradient
/// alone (a [`Jet`] would also carry the N × N Hessian nobody reads there).
#[derive(Clone, Copy, Debug)]
pub struct Dual<const N: usize> {
    pub v: f64,
    pub g: [f64; N],
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for a in 0..N {
            self.g[a] += o.g[a];
        }
        self
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    fn sub(mut self, o: Self) -> Self {
        self.v -= o.v;
        for a in 0..N {
            self.g[a] -= o.g[a];
        }
        self
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    fn neg(mut self) -> Self {
        self.v = -self.v;
        for a in 0..N {
            self.g[a] = -self.g[a];
        }
        self
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        let mut g = [0.0; N];
        for a in 0..N {
            g[a] = self.g[a] * o.v + self.v * o.g[a];
        }
        Dual { v: self.v * o.v, g }
    }
}

impl<const N: usize> Num for Dual<N> {
    fn c(v: f64) -> Self {
        Dual { v, g: [0.0; N] }
    }
    fn val(&self) -> f64 {
        self.v
    }
    fn recip(self) -> Self {
        let x = self.v;
        self.apply(1.0 / x, -1.0 / (x * x), 0.0)
    }
    fn apply(self, f: f64, df: f64, _d2f: f64) -> Self {
        Dual {
            v: f,
            g: self.g.map(|d| df * d),
        }
    }
}

/// A differentiable number over N variables: [`Jet`] (with the Hessian)
/// or [`Dual`] (gradient only), so one contact routine serves both.
pub trait Diff<const N: usize>: Num {
    /// Whether [`Diff::hess`] carries second derivatives.
    const SECOND_ORDER: bool;
    fn var(v: f64, i: usize) -> Self;
    fn grad(&self) -> &[f64; N];
    fn hess(&self, a: usize, b: usize) -> f64;
}

impl<const N: usize> Diff<N> for Jet<N> {
    const SECOND_ORDER: bool = true;
    fn var(v: f64, i: usize) -> Self {
        Jet::var(v, i)
    }
    fn grad(&self) -> &[f64; N] {
        &self.g
    }
    fn hess(&self, a: usize, b: usize) -> f64 {
        self.h[a][b]
    }
}

impl<const N: usize> Diff<N> for Dual<N> {
    const SECOND_ORDER: bool = false;
    fn var(v: f64, i: usize) -> Self {
        let mut d = Dual::c(v);
        d.g[i] = 1.0;
        d
    }
    fn grad(&self) -> &[f64; N] {
        &self.g
    }
    fn hess(&self, _a: usize, _b: usize) -> f64 {
        0.0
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

    #[test]
    fn duals_carry_the_same_gradient_as_jets() {
        // g(x, y) = (x − y)·x / (x y + 1) − (−y) at (1.5, −0.5): every
        // operation of both types, compared with the Jet's (hand-checked
        // above) arithmetic and with central differences.
        fn g<T: Num>(x: T, y: T) -> T {
            (x - y) * x * (x * y + T::c(1.0)).recip() - (-y)
        }
        let (x0, y0) = (1.5, -0.5);
        let j = g(Jet::<2>::var(x0, 0), Jet::<2>::var(y0, 1));
        let d = g(Dual::<2>::var(x0, 0), Dual::<2>::var(y0, 1));
        assert_eq!(d.v, j.v);
        let h = 1e-6;
        let fd = [
            (g(x0 + h, y0) - g(x0 - h, y0)) / (2.0 * h),
            (g(x0, y0 + h) - g(x0, y0 - h)) / (2.0 * h),
        ];
        for a in 0..2 {
            assert!((d.g[a] - j.g[a]).abs() <= 1e-14 * j.g[a].abs().max(1.0));
            assert!(
                (d.g[a] - fd[a]).abs() < 1e-7,
                "{a}: {} vs {}",
                d.g[a],
                fd[a]
            );
        }
        // The Jet's Hessian stays symmetric with the lower-triangle products.
        assert_eq!(j.h[0][1], j.h[1][0]);
    }
}
