//! Projected L-BFGS for box-bounded smooth minimisation with an exact
//! gradient (here: the adjoint of the cloth equilibrium).
//!
//! Each iteration takes the two-loop L-BFGS direction, drops the components
//! that push a variable at its bound outward, projects the step onto the
//! box and backtracks (Armijo) along the projected path. It is not a full
//! L-BFGS-B (no generalized Cauchy point / subspace minimisation): with few
//! active bounds, as in map design, the projection is enough. The state is
//! serialisable so a run can checkpoint and resume exactly.

use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

/// Settings of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LbfgsConfig {
    /// Pairs (s, y) kept.
    pub memory: usize,
    /// Stop when the projected gradient's max-norm is below this.
    pub gtol: f64,
    /// Stop when an iteration decreases f by less than this × |f|.
    pub ftol: f64,
    /// Largest first trial step (max-norm) of an iteration without history.
    pub initial_step: f64,
    /// Backtracking halvings per line search.
    pub max_backtracks: u32,
}

impl Default for LbfgsConfig {
    fn default() -> Self {
        LbfgsConfig {
            memory: 8,
            gtol: 1e-9,
            ftol: 1e-12,
            initial_step: 0.1,
            max_backtracks: 20,
        }
    }
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LbfgsStop {
    /// Projected gradient below `gtol`.
    Gradient,
    /// Relative decrease below `ftol`.
    NoProgress,
    /// The line search found no decrease.
    LineSearch,
    /// The objective failed at the start point.
    Failed,
}

/// The complete optimizer state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LbfgsState {
    pub config: LbfgsConfig,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub x: Vec<f64>,
    /// f and g at x (None until the first evaluation).
    pub f: Option<f64>,
    pub g: Vec<f64>,
    pub s_hist: Vec<Vec<f64>>,
    pub y_hist: Vec<Vec<f64>>,
    pub iteration: u64,
    /// Objective+gradient evaluations so far.
    pub evaluations: u64,
    /// Length (max-norm) of the last accepted step.
    pub last_step: f64,
    pub stop: Option<LbfgsStop>,
}

/// One evaluation: value and gradient, or None when it failed.
pub type ValueGradient<'a> = dyn Fn(&[f64]) -> Option<(f64, Vec<f64>)> + 'a;

impl LbfgsState {
    /// Start at `x0` (projected into [lower, upper]).
    pub fn new(x0: Vec<f64>, lower: Vec<f64>, upper: Vec<f64>, config: LbfgsConfig) -> Self {
        let mut x = x0;
        for ((v, l), u) in x.iter_mut().zip(&lower).zip(&upper) {
            *v = v.clamp(*l, *u);
        }
        LbfgsState {
            config,
            lower,
            upper,
            g: vec![0.0; x.len()],
            x,
            f: None,
            s_hist: Vec::new(),
            y_hist: Vec::new(),
            iteration: 0,
            evaluations: 0,
            last_step: 0.0,
            stop: None,
        }
    }

    fn project(&self, x: &mut [f64]) {
        for ((v, l), u) in x.iter_mut().zip(&self.lower).zip(&self.upper) {
            *v = v.clamp(*l, *u);
        }
    }

    /// Max-norm of the projected gradient (0 where a bound blocks descent).
    pub fn projected_gradient_norm(&self) -> f64 {
        self.x
            .iter()
            .zip(&self.g)
            .enumerate()
            .map(|(i, (x, g))| {
                let t = (x - g).clamp(self.lower[i], self.upper[i]);
                (x - t).abs()
            })
            .fold(0.0, f64::max)
    }

    fn direction(&self) -> Vec<f64> {
        let mut q: Vec<f64> = self.g.clone();
        let m = self.s_hist.len();
        let mut alpha = vec![0.0; m];
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        for k in (0..m).rev() {
            let rho = 1.0 / dot(&self.y_hist[k], &self.s_hist[k]);
            alpha[k] = rho * dot(&self.s_hist[k], &q);
            for (qi, yi) in q.iter_mut().zip(&self.y_hist[k]) {
                *qi -= alpha[k] * yi;
            }
        }
        if m > 0 {
            let gamma = dot(&self.s_hist[m - 1], &self.y_hist[m - 1])
                / dot(&self.y_hist[m - 1], &self.y_hist[m - 1]);
            for v in &mut q {
                *v *= gamma;
            }
        }
        for (k, a) in alpha.iter().enumerate() {
            let rho = 1.0 / dot(&self.y_hist[k], &self.s_hist[k]);
            let beta = rho * dot(&self.y_hist[k], &q);
            for (qi, si) in q.iter_mut().zip(&self.s_hist[k]) {
                *qi += (a - beta) * si;
            }
        }
        q.iter().map(|v| -v).collect()
    }

    /// One iteration (the first call also evaluates the start point).
    /// Returns false when the run is over ([`Self::stop`] says why) or
    /// cancelled (the state is unchanged then).
    pub fn step(&mut self, fg: &ValueGradient, cancel: &AtomicBool) -> bool {
        if self.stop.is_some() {
            return false;
        }
        if self.f.is_none() {
            if cancel.load(Ordering::Relaxed) {
                return false;
            }
            self.evaluations += 1;
            match fg(&self.x) {
                Some((f, g)) if f.is_finite() && g.iter().all(|v| v.is_finite()) => {
                    self.f = Some(f);
                    self.g = g;
                }
                _ => {
                    self.stop = Some(LbfgsStop::Failed);
                    return false;
                }
            }
            if self.projected_gradient_norm() <= self.config.gtol {
                self.stop = Some(LbfgsStop::Gradient);
                return false;
            }
        }
        let f0 = self.f.unwrap_or(f64::INFINITY);
        let mut d = self.direction();
        let free = |s: &Self, i: usize, di: f64| {
            !((s.x[i] <= s.lower[i] && di < 0.0) || (s.x[i] >= s.upper[i] && di > 0.0))
        };
        for (i, di) in d.iter_mut().enumerate() {
            if !free(self, i, *di) {
                *di = 0.0;
            }
        }
        let mut gd: f64 = d.iter().zip(&self.g).map(|(a, b)| a * b).sum();
        if gd >= 0.0 || self.s_hist.is_empty() {
            // No usable curvature: steepest descent, scaled to a modest step.
            self.s_hist.clear();
            self.y_hist.clear();
            d = self.g.iter().map(|v| -v).collect();
            for (i, di) in d.iter_mut().enumerate() {
                if !free(self, i, *di) {
                    *di = 0.0;
                }
            }
            let dn = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if dn > 0.0 {
                let s = self.config.initial_step / dn;
                for v in &mut d {
                    *v *= s;
                }
            }
            gd = d.iter().zip(&self.g).map(|(a, b)| a * b).sum();
        }
        if gd >= 0.0 {
            self.stop = Some(LbfgsStop::Gradient);
            return false;
        }
        let mut alpha = 1.0;
        let backup = self.clone();
        for _ in 0..=self.config.max_backtracks {
            if cancel.load(Ordering::Relaxed) {
                *self = backup;
                return false;
            }
            let mut xn: Vec<f64> = self.x.iter().zip(&d).map(|(x, d)| x + alpha * d).collect();
            self.project(&mut xn);
            let step: Vec<f64> = xn.iter().zip(&self.x).map(|(a, b)| a - b).collect();
            let decrease: f64 = step.iter().zip(&self.g).map(|(s, g)| s * g).sum();
            self.evaluations += 1;
            if let Some((fnew, gnew)) = fg(&xn)
                && fnew.is_finite()
                && gnew.iter().all(|v| v.is_finite())
                && fnew <= f0 + 1e-4 * decrease
            {
                let y: Vec<f64> = gnew.iter().zip(&self.g).map(|(a, b)| a - b).collect();
                let sy: f64 = step.iter().zip(&y).map(|(a, b)| a * b).sum();
                let sn = step.iter().map(|v| v * v).sum::<f64>().sqrt();
                let yn = y.iter().map(|v| v * v).sum::<f64>().sqrt();
                if sy > 1e-12 * sn * yn {
                    self.s_hist.push(step.clone());
                    self.y_hist.push(y);
                    if self.s_hist.len() > self.config.memory.max(1) {
                        self.s_hist.remove(0);
                        self.y_hist.remove(0);
                    }
                }
                self.last_step = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                self.x = xn;
                self.f = Some(fnew);
                self.g = gnew;
                self.iteration += 1;
                if self.projected_gradient_norm() <= self.config.gtol {
                    self.stop = Some(LbfgsStop::Gradient);
                } else if f0 - fnew <= self.config.ftol * f0.abs().max(1e-300) {
                    self.stop = Some(LbfgsStop::NoProgress);
                }
                return self.stop.is_none();
            }
            alpha *= 0.5;
        }
        self.iteration += 1;
        self.stop = Some(LbfgsStop::LineSearch);
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rosen(x: &[f64]) -> Option<(f64, Vec<f64>)> {
        let n = x.len();
        let mut f = 0.0;
        let mut g = vec![0.0; n];
        for i in 0..n - 1 {
            let a = x[i] * x[i] - x[i + 1];
            let b = x[i] - 1.0;
            f += 100.0 * a * a + b * b;
            g[i] += 400.0 * a * x[i] + 2.0 * b;
            g[i + 1] -= 200.0 * a;
        }
        Some((f, g))
    }

    #[test]
    fn solves_rosenbrock_unbounded() {
        let n = 6;
        let mut s = LbfgsState::new(
            vec![-1.0; n],
            vec![-10.0; n],
            vec![10.0; n],
            LbfgsConfig::default(),
        );
        let c = AtomicBool::new(false);
        for _ in 0..500 {
            if !s.step(&rosen, &c) {
                break;
            }
        }
        assert!(s.f.unwrap() < 1e-12, "{:?} {:?}", s.f, s.stop);
        assert!(s.x.iter().all(|v| (v - 1.0).abs() < 1e-5));
    }

    #[test]
    fn respects_bounds_at_the_bounded_optimum() {
        // min Σ (x_i − 2)² on [−1, 1]: the optimum is x = 1 (KKT).
        let f = |x: &[f64]| {
            Some((
                x.iter().map(|v| (v - 2.0) * (v - 2.0)).sum(),
                x.iter().map(|v| 2.0 * (v - 2.0)).collect(),
            ))
        };
        let mut s = LbfgsState::new(
            vec![0.0; 3],
            vec![-1.0; 3],
            vec![1.0; 3],
            LbfgsConfig::default(),
        );
        let c = AtomicBool::new(false);
        while s.step(&f, &c) {}
        assert_eq!(s.x, vec![1.0; 3]);
        assert_eq!(s.stop, Some(LbfgsStop::Gradient));
    }

    #[test]
    fn failed_start_stops_cleanly() {
        let mut s = LbfgsState::new(vec![0.0], vec![-1.0], vec![1.0], LbfgsConfig::default());
        assert!(!s.step(&|_| None, &AtomicBool::new(false)));
        assert_eq!(s.stop, Some(LbfgsStop::Failed));
    }
}
