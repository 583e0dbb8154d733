//! CMA-ES with an ask/tell interface: Hansen's (μ/μ_w, λ) evolution
//! strategy with active (negative) recombination weights, cumulation,
//! rank-one and rank-μ covariance updates, cumulative step-size adaptation,
//! pycma's box-bound transformation, IPOP restarts, a separable (diagonal)
//! variant for high dimension and pycma's termination criteria.
//!
//! Defaults follow pycma 4.6 (`CMAParameters`, `RecombinationWeights`,
//! `CMAAdaptSigmaCSA`); [`CmaParams::purecma`] gives the constants of
//! `cma.purecma` so that one `tell` can be replayed against that oracle.
//! The whole optimizer is one serialisable value, [`CmaState`]: taking it
//! between a `tell` and the next `ask` and resuming from it reproduces an
//! uninterrupted run bit for bit (the random stream is stored as seed and
//! word position).
//!
//! This module is not the inverse-design loop: it knows nothing of maps or
//! simulations. It does not evaluate anything itself except in
//! [`minimize`], a convenience driver for plain functions.

use super::bounds::{BoundsError, BoxBounds};
use super::eigen::symmetric_eigen;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

/// Largest dimension with a full covariance matrix (n² storage and an
/// O(n³) eigendecomposition per generation).
pub const MAX_FULL_DIM: usize = 400;
/// Largest dimension accepted at all (separable variant).
pub const MAX_DIM: usize = 100_000;
/// Largest population accepted (IPOP doubles it per restart).
pub const MAX_POPULATION: usize = 100_000;
/// [`CovarianceModel::Auto`] switches to the separable variant above this.
pub const AUTO_SEPARABLE_ABOVE: usize = 150;

/// How σ is adapted from the length of the evolution path p_σ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepRule {
    /// σ ← σ·exp(clip(c_σ/d_σ·(‖p_σ‖/E‖N(0,I)‖ − 1), ±1)) (tutorial, pycma).
    Csa,
    /// σ ← σ·exp(min(1, c_σ/d_σ·(‖p_σ‖²/n − 1)/2)) (purecma).
    CsaSquared,
}

/// Full covariance or its diagonal only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CovarianceModel {
    /// Full up to [`AUTO_SEPARABLE_ABOVE`] dimensions, separable above.
    #[default]
    Auto,
    Full,
    /// sep-CMA-ES (Ros & Hansen 2008): diagonal C, learning rates × (n+2)/3.
    Separable,
}

/// The strategy constants of one run (they depend on n and λ).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmaParams {
    pub dim: usize,
    pub lambda: usize,
    pub mu: usize,
    /// λ recombination weights, best first; the positive ones sum to 1,
    /// the negative ones (active CMA) follow.
    pub weights: Vec<f64>,
    pub mueff: f64,
    pub cc: f64,
    pub cs: f64,
    pub c1: f64,
    pub cmu: f64,
    pub damps: f64,
    pub chi_n: f64,
    pub step_rule: StepRule,
    pub separable: bool,
    /// The eigendecomposition is refreshed when more than this many
    /// evaluations passed since the last one.
    pub lazy_gap_evals: f64,
}

fn chi_n(n: f64) -> f64 {
    n.sqrt() * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
}

fn mueff_of(w: &[f64]) -> f64 {
    let s: f64 = w.iter().sum();
    let s2: f64 = w.iter().map(|v| v * v).sum();
    s * s / s2
}

impl CmaParams {
    /// λ = 4 + ⌊3 ln n⌋.
    pub fn default_population(dim: usize) -> usize {
        4 + (3.0 * (dim.max(1) as f64).ln()).floor() as usize
    }

    /// pycma 4.6 defaults for dimension `dim` and population `lambda`
    /// (active CMA, c_1 scaled by min(1, λ/6), c_μ with the 0.25 offset,
    /// c_σ = (μeff + 2)/(n + μeff + 3)).
    pub fn pycma(dim: usize, lambda: usize, separable: bool) -> Self {
        let n = dim as f64;
        let lam = lambda as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=lambda)
            .map(|i| ((lam + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let pos_sum: f64 = raw.iter().filter(|w| **w > 0.0).sum();
        let pos: Vec<f64> = raw
            .iter()
            .filter(|w| **w > 0.0)
            .map(|w| w / pos_sum)
            .collect();
        let mueff = mueff_of(&pos);
        let neg: Vec<f64> = raw.iter().filter(|w| **w < 0.0).copied().collect();
        let mueff_minus = if neg.is_empty() { 0.0 } else { mueff_of(&neg) };

        let cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n);
        let cs = ((mueff + 2.0) / (n + mueff + 3.0)).min(0.5);
        let mut c1 = (lam / 6.0).min(1.0) * 2.0 / ((n + 1.3).powi(2) + mueff);
        let mut cmu =
            (1.0 - c1).min(2.0 * (0.25 + mueff + 1.0 / mueff - 2.0) / ((n + 2.0).powi(2) + mueff));
        if separable {
            // Ros & Hansen (2008): diagonal learning is (n + 2)/3 times faster.
            let f = (n + 2.0) / 3.0;
            c1 = (c1 * f).min(1.0);
            cmu = (cmu * f).min(1.0 - c1);
        }
        let d_eff = (3.0 * (1.0 - 0.5f64.powf(n / 9.0))).max(1.0);
        let inner = ((mueff - 1.0) / (n + 1.0)).sqrt();
        let damps = 1.0 + 2.0 * (d_eff * inner - 1.0).max(0.0) + cs;
        let damps = if damps.is_finite() { damps } else { 1.0 + cs };

        // Negative weights (pycma `finalize_negative_weights`): sum |w⁻| =
        // 1 + c1/cμ, limited for positive definiteness (not for separable)
        // and by 1 + 2 μeff⁻/(μeff + 2).
        let neg_raw_sum: f64 = neg.iter().map(|w| -w).sum();
        let mut neg_sum = if cmu > 0.0 { 1.0 + c1 / cmu } else { 0.0 };
        if cmu > 0.0 && !separable {
            neg_sum = neg_sum.min((1.0 - c1 - cmu) / cmu / n);
        }
        neg_sum = neg_sum.min(1.0 + 2.0 * mueff_minus / (mueff + 2.0));
        let mut weights = pos.clone();
        weights.resize(raw.len() - neg.len(), 0.0);
        for w in &neg {
            weights.push(if neg_raw_sum > 0.0 {
                w / neg_raw_sum * neg_sum
            } else {
                0.0
            });
        }
        let lazy_gap_evals = lam / (c1 + cmu) / n / 10.0;
        CmaParams {
            dim,
            lambda,
            mu,
            weights,
            mueff,
            cc,
            cs,
            c1,
            cmu,
            damps,
            chi_n: chi_n(n),
            step_rule: StepRule::Csa,
            separable,
            lazy_gap_evals,
        }
    }

    /// The constants of `cma.purecma` 3.0.0 (positive weights only, tutorial
    /// c_σ, c_1, c_μ, d_σ = 2μeff/λ + 0.3 + c_σ, squared-length CSA). Used to
    /// replay the oracle; the defaults are [`CmaParams::pycma`].
    pub fn purecma(dim: usize, lambda: usize) -> Self {
        let n = dim as f64;
        let lam = lambda as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (0..lambda)
            .map(|i| {
                if i < mu {
                    (lam / 2.0 + 0.5).ln() - ((i + 1) as f64).ln()
                } else {
                    0.0
                }
            })
            .collect();
        let s: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / s).collect();
        let mueff = mueff_of(&weights[..mu]);
        let cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n);
        let cs = (mueff + 2.0) / (n + mueff + 5.0);
        let c1 = 2.0 / ((n + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((n + 2.0).powi(2) + mueff));
        let damps = 2.0 * mueff / lam + 0.3 + cs;
        CmaParams {
            dim,
            lambda,
            mu,
            weights,
            mueff,
            cc,
            cs,
            c1,
            cmu,
            damps,
            chi_n: chi_n(n),
            step_rule: StepRule::CsaSquared,
            separable: false,
            lazy_gap_evals: 0.5 * n * lam / (c1 + cmu) / (n * n),
        }
    }
}

/// When a run stops (pycma's names and meanings).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Termination {
    /// Stop when the best f ≤ this.
    pub ftarget: Option<f64>,
    /// Budget over all runs (restarts included).
    pub max_evaluations: Option<u64>,
    /// Generations per run; `None`: 100 + 150(n+3)²/√λ.
    pub max_iterations: Option<u64>,
    /// Range of this generation's and of the recent best f below this.
    pub tolfun: f64,
    /// Range of the recent best f below this (after 10 generations).
    pub tolfunhist: f64,
    /// σ·√C_ii and σ·|p_c,i| all below this.
    pub tolx: f64,
    /// σ/σ₀/max√eig(C) above this: σ diverges.
    pub tolupsigma: f64,
    /// Condition number of C above this.
    pub tolconditioncov: f64,
    /// Stagnation window; `None`: 100 + 100 n^1.5/λ; `Some(0)` disables.
    pub tolstagnation: Option<u64>,
    /// Generations in a row with f[0] = f[⌊0.75λ⌋] tolerated.
    pub tolflatfitness: u32,
}

impl Default for Termination {
    fn default() -> Self {
        Termination {
            ftarget: None,
            max_evaluations: None,
            max_iterations: None,
            tolfun: 1e-11,
            tolfunhist: 1e-12,
            tolx: 1e-11,
            tolupsigma: 1e20,
            tolconditioncov: 1e14,
            tolstagnation: None,
            tolflatfitness: 1,
        }
    }
}

/// Everything a run is started from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmaConfig {
    /// Initial mean (genotype).
    pub x0: Vec<f64>,
    /// Initial step size.
    pub sigma0: f64,
    /// λ of the first run; `None`: 4 + ⌊3 ln n⌋.
    pub population: Option<usize>,
    pub bounds: Option<BoxBounds>,
    pub covariance: CovarianceModel,
    pub seed: u64,
    pub termination: Termination,
    /// IPOP restarts after a run stops for any reason but the target or
    /// the evaluation budget; each multiplies λ by `incpopsize`.
    pub restarts: u32,
    pub incpopsize: f64,
}

impl CmaConfig {
    /// Defaults (pycma-like) around `x0` with step `sigma0`.
    pub fn new(x0: Vec<f64>, sigma0: f64) -> Self {
        CmaConfig {
            x0,
            sigma0,
            population: None,
            bounds: None,
            covariance: CovarianceModel::Auto,
            seed: 1,
            termination: Termination::default(),
            restarts: 0,
            incpopsize: 2.0,
        }
    }
}

/// Why a configuration or a `tell` is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CmaError {
    #[error("x0: dimension {dim} is outside 1..={MAX_DIM}")]
    Dimension { dim: usize },
    #[error(
        "covariance: full covariance is limited to {MAX_FULL_DIM} dimensions, got {dim}; use separable"
    )]
    FullTooLarge { dim: usize },
    #[error("x0: coordinate {index} is {value}, not finite")]
    X0NotFinite { index: usize, value: f64 },
    #[error("sigma0: {value} must be finite and > 0")]
    Sigma0 { value: f64 },
    #[error("population: {value} is outside 2..={MAX_POPULATION}")]
    Population { value: usize },
    #[error("incpopsize: {value} must be finite and >= 1")]
    IncPopSize { value: f64 },
    #[error("termination.{field}: {value} must be finite and >= 0")]
    Tolerance { field: &'static str, value: f64 },
    #[error(transparent)]
    Bounds(#[from] BoundsError),
    #[error("tell: {got} candidates given, population is {want}")]
    TellCount { got: usize, want: usize },
    #[error("tell: candidate {index} has dimension {got}, expected {want}")]
    TellDimension {
        index: usize,
        got: usize,
        want: usize,
    },
    #[error("tell: the run has already stopped ({reason})")]
    Stopped { reason: StopReason },
    #[error("state: {reason}")]
    BadState { reason: String },
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    Ftarget,
    MaxEvaluations,
    MaxIterations,
    Tolfun,
    Tolfunhist,
    Tolx,
    Tolupsigma,
    Tolconditioncov,
    Tolstagnation,
    Tolflatfitness,
    Noeffectaxis,
    Noeffectcoord,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = serde_json::to_value(self)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        f.write_str(&s)
    }
}

impl StopReason {
    /// IPOP restarts after every stop except reaching the target or the
    /// global evaluation budget.
    pub fn allows_restart(self) -> bool {
        !matches!(self, StopReason::Ftarget | StopReason::MaxEvaluations)
    }
}

/// A best-so-far point (phenotype) with its value and when it was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Best {
    pub x: Vec<f64>,
    #[serde(deserialize_with = "objective_values::one")]
    pub f: f64,
    /// 1-based index of the evaluation (over all runs); 0 is the start
    /// point, which `design::optimize` evaluates before the first generation.
    pub evaluation: u64,
}

/// The complete optimizer: configuration, constants of the current run,
/// the distribution, the random stream and the bookkeeping of the
/// termination criteria. Serialise it between `tell` and `ask` to
/// checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmaState {
    pub config: CmaConfig,
    pub params: CmaParams,
    /// Restart index (0 = first run).
    pub run: u32,
    /// Generations of the current run.
    pub generation: u64,
    /// Generations over all runs.
    pub total_generations: u64,
    pub run_evaluations: u64,
    pub total_evaluations: u64,
    pub mean: Vec<f64>,
    pub sigma: f64,
    /// Full: n×n row-major; separable: the n diagonal entries.
    pub cov: Vec<f64>,
    /// Eigenvectors as columns (full only; empty when separable).
    pub eig_basis: Vec<f64>,
    /// Eigenvalues of C (separable: the diagonal).
    pub eig_values: Vec<f64>,
    /// `run_evaluations` at the last eigendecomposition; `None` = stale.
    pub eig_evals: Option<u64>,
    pub ps: Vec<f64>,
    pub pc: Vec<f64>,
    pub rng_seed: u64,
    /// Position of the ChaCha8 stream in 32-bit words.
    pub rng_word_pos: u64,
    pub best: Option<Best>,
    /// Best of the current run (stagnation is judged per run).
    pub run_best: Option<Best>,
    /// Sorted f of the last generation.
    #[serde(deserialize_with = "objective_values::vec")]
    pub last_fitness: Vec<f64>,
    /// Best f of recent generations, newest last (10 + ⌈30n/λ⌉ kept).
    #[serde(deserialize_with = "objective_values::vec")]
    pub fit_hist: Vec<f64>,
    /// Best and median f per generation of this run, newest last.
    #[serde(deserialize_with = "objective_values::vec")]
    pub hist_best: Vec<f64>,
    #[serde(deserialize_with = "objective_values::vec")]
    pub hist_median: Vec<f64>,
    pub flat_iterations: u32,
    /// Set when the current run stopped; IPOP may restart it.
    pub stop: Option<StopReason>,
}

/// Objective values in checkpoints: JSON has no infinity, so serde_json
/// writes a failed evaluation's +∞ as null; read null back as +∞ (a
/// failed evaluation), or a checkpoint with one failure would not resume.
pub mod objective_values {
    use serde::{Deserialize, Deserializer};

    pub fn one<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }

    pub fn vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|v| v.unwrap_or(f64::INFINITY))
            .collect())
    }
}

/// Longest per-generation history kept for the stagnation criterion.
const MAX_HISTORY: usize = 2000;
/// How far (in box widths beyond a bound) a checkpoint's mean may lie:
/// far beyond any drift of a run, near enough that folding it into the box
/// keeps the phenotype to about 1e-10 of the box width.
pub const MEAN_REACH: f64 = 1e6;
/// Relative asymmetry of a checkpoint's C tolerated (a `tell` writes it
/// exactly symmetric; a state set from outside may differ by round-off).
const SYMMETRY_TOL: f64 = 1e-9;

impl CmaState {
    /// A fresh optimizer for `config` (validated).
    pub fn new(config: &CmaConfig) -> Result<Self, CmaError> {
        let n = config.x0.len();
        if n == 0 || n > MAX_DIM {
            return Err(CmaError::Dimension { dim: n });
        }
        if let Some((index, &value)) = config.x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(CmaError::X0NotFinite { index, value });
        }
        if !(config.sigma0.is_finite() && config.sigma0 > 0.0) {
            return Err(CmaError::Sigma0 {
                value: config.sigma0,
            });
        }
        if let Some(p) = config.population
            && !(2..=MAX_POPULATION).contains(&p)
        {
            return Err(CmaError::Population { value: p });
        }
        if !(config.incpopsize.is_finite() && config.incpopsize >= 1.0) {
            return Err(CmaError::IncPopSize {
                value: config.incpopsize,
            });
        }
        let t = &config.termination;
        for (field, value) in [
            ("tolfun", t.tolfun),
            ("tolfunhist", t.tolfunhist),
            ("tolx", t.tolx),
            ("tolupsigma", t.tolupsigma),
            ("tolconditioncov", t.tolconditioncov),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(CmaError::Tolerance { field, value });
            }
        }
        if let Some(value) = t.ftarget
            && value.is_nan()
        {
            return Err(CmaError::Tolerance {
                field: "ftarget",
                value,
            });
        }
        if let Some(b) = &config.bounds {
            b.validate(n)?;
        }
        if config.covariance == CovarianceModel::Full && n > MAX_FULL_DIM {
            return Err(CmaError::FullTooLarge { dim: n });
        }
        let lambda = config
            .population
            .unwrap_or_else(|| CmaParams::default_population(n));
        let params = CmaParams::pycma(n, lambda, Self::separable_for(config.covariance, n));
        let mut s = CmaState {
            config: config.clone(),
            params,
            run: 0,
            generation: 0,
            total_generations: 0,
            run_evaluations: 0,
            total_evaluations: 0,
            mean: Vec::new(),
            sigma: 0.0,
            cov: Vec::new(),
            eig_basis: Vec::new(),
            eig_values: Vec::new(),
            eig_evals: None,
            ps: Vec::new(),
            pc: Vec::new(),
            rng_seed: config.seed,
            rng_word_pos: 0,
            best: None,
            run_best: None,
            last_fitness: Vec::new(),
            fit_hist: Vec::new(),
            hist_best: Vec::new(),
            hist_median: Vec::new(),
            flat_iterations: 0,
            stop: None,
        };
        s.reset_distribution();
        Ok(s)
    }

    fn separable_for(model: CovarianceModel, n: usize) -> bool {
        match model {
            CovarianceModel::Full => false,
            CovarianceModel::Separable => true,
            CovarianceModel::Auto => n > AUTO_SEPARABLE_ABOVE,
        }
    }

    fn reset_distribution(&mut self) {
        let n = self.params.dim;
        self.mean = self.config.x0.clone();
        self.sigma = self.config.sigma0;
        if self.params.separable {
            self.cov = vec![1.0; n];
            self.eig_basis = Vec::new();
        } else {
            self.cov = vec![0.0; n * n];
            self.eig_basis = vec![0.0; n * n];
            for i in 0..n {
                self.cov[i * n + i] = 1.0;
                self.eig_basis[i * n + i] = 1.0;
            }
        }
        self.eig_values = vec![1.0; n];
        self.eig_evals = Some(0);
        self.ps = vec![0.0; n];
        self.pc = vec![0.0; n];
        self.generation = 0;
        self.run_evaluations = 0;
        self.run_best = None;
        self.last_fitness.clear();
        self.fit_hist.clear();
        self.hist_best.clear();
        self.hist_median.clear();
        self.flat_iterations = 0;
        self.stop = None;
    }

    /// Check a state that came from outside (a checkpoint file) before use:
    /// every vector must have the size its dimension implies, the counters
    /// must agree with the histories they count, and the distribution must
    /// be one CMA-ES can have reached and can sample from (finite, a
    /// symmetric positive definite C, a mean within reach of the bounds).
    pub fn validate(&self) -> Result<(), CmaError> {
        let n = self.params.dim;
        let bad = |reason: String| Err(CmaError::BadState { reason });
        if n != self.config.x0.len() || n == 0 || n > MAX_DIM {
            return bad(format!("params.dim {n} does not match x0"));
        }
        let cov_len = if self.params.separable { n } else { n * n };
        if self.cov.len() != cov_len
            || self.mean.len() != n
            || self.ps.len() != n
            || self.pc.len() != n
            || self.eig_values.len() != n
            || (!self.params.separable && self.eig_basis.len() != n * n)
        {
            return bad("vector lengths do not match the dimension".into());
        }
        if self.params.weights.len() != self.params.lambda
            || self.params.mu == 0
            || self.params.mu > self.params.lambda
        {
            return bad("weights do not match the population".into());
        }
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return bad(format!("sigma {} is not finite and > 0", self.sigma));
        }
        if self.mean.iter().chain(&self.cov).any(|v| !v.is_finite()) {
            return bad("mean or covariance is not finite".into());
        }
        // A restart goes back to x0 within these bounds.
        if let Some((i, v)) = self
            .config
            .x0
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            return bad(format!("config.x0[{i}]: {v} is not finite"));
        }
        if let Some(b) = &self.config.bounds {
            b.validate(n)?;
        }
        // Every tell counts one generation of the run and of all runs and
        // appends one entry to the run's histories; a generation count
        // beyond them (an edited 1e9) would stop the run at once as
        // "maxiterations" without it having run.
        if self.generation > self.total_generations {
            return bad(format!(
                "generation: {} is more than total_generations {} (the generations of all runs)",
                self.generation, self.total_generations
            ));
        }
        let kept = self.generation.min(MAX_HISTORY as u64) as usize;
        for (field, len) in [
            ("hist_best", self.hist_best.len()),
            ("hist_median", self.hist_median.len()),
        ] {
            if len != kept {
                return bad(format!(
                    "generation: {} does not match {field}'s {len} entries (one per generation, at most {MAX_HISTORY})",
                    self.generation
                ));
            }
        }
        self.validate_mean()?;
        self.validate_covariance()?;
        for (field, v) in [
            ("ps", &self.ps),
            ("pc", &self.pc),
            ("eig_basis", &self.eig_basis),
        ] {
            if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return bad(format!("{field}[{i}]: {x} is not finite"));
            }
        }
        // Sampling takes their square roots (before any refresh, when the
        // decomposition is not due).
        if let Some((i, d)) = self
            .eig_values
            .iter()
            .enumerate()
            .find(|(_, d)| !(d.is_finite() && **d > 0.0))
        {
            return bad(format!(
                "eig_values[{i}]: {d} must be finite and > 0 (eigenvalues of a positive definite C)"
            ));
        }
        Ok(())
    }

    /// The mean is a genotype: the bound transformation folds one outside
    /// the box back into it (it may drift out, as in pycma), but one more
    /// than [`MEAN_REACH`] box widths out is not where a run goes, and
    /// folding it loses the phenotype to round-off (1e300 makes every
    /// candidate the mean: `noeffectcoord`). The best points are
    /// phenotypes, inside the box.
    fn validate_mean(&self) -> Result<(), CmaError> {
        let Some(b) = &self.config.bounds else {
            return Ok(());
        };
        let bad = |reason: String| Err(CmaError::BadState { reason });
        for (i, &m) in self.mean.iter().enumerate() {
            let (l, u) = (b.lower_bound(i), b.upper_bound(i));
            if !(l.is_finite() && u.is_finite()) {
                continue;
            }
            let reach = MEAN_REACH * (u - l);
            let (lo, hi) = (l - reach, u + reach);
            if !(lo..=hi).contains(&m) {
                return bad(format!(
                    "mean[{i}]: {m:?} is outside {lo:?}..={hi:?}, the bounds {l:?}..={u:?} widened by {MEAN_REACH:e} times their width"
                ));
            }
        }
        for (field, best) in [("best", &self.best), ("run_best", &self.run_best)] {
            let Some(best) = best else { continue };
            if best.x.len() != self.params.dim {
                return bad(format!(
                    "{field}.x: dimension {} is not params.dim {}",
                    best.x.len(),
                    self.params.dim
                ));
            }
            for (i, &x) in best.x.iter().enumerate() {
                let (l, u) = (b.lower_bound(i), b.upper_bound(i));
                if !(x.is_finite() && x >= l && x <= u) {
                    return bad(format!(
                        "{field}.x[{i}]: {x:?} is outside the bounds {l:?}..={u:?}"
                    ));
                }
            }
        }
        Ok(())
    }

    /// C must be symmetric positive definite: sampling takes its square
    /// root, and a zero or indefinite C samples the mean only (a run
    /// resumed from an all-zero C stopped at once with `noeffectcoord`).
    /// Tested by a Cholesky factorisation, which succeeds exactly for
    /// those (to round-off; a run stops at `tolconditioncov` long before
    /// round-off matters).
    fn validate_covariance(&self) -> Result<(), CmaError> {
        let n = self.params.dim;
        let bad = |reason: String| Err(CmaError::BadState { reason });
        let diag = |i: usize| {
            if self.params.separable {
                self.cov[i]
            } else {
                self.cov[i * n + i]
            }
        };
        for i in 0..n {
            let c = diag(i);
            if c <= 0.0 {
                return bad(format!(
                    "cov: diagonal entry {i} is {c}, must be > 0 (C is positive definite)"
                ));
            }
        }
        if self.params.separable {
            return Ok(());
        }
        let c = &self.cov;
        for i in 0..n {
            for j in 0..i {
                let (a, b) = (c[i * n + j], c[j * n + i]);
                if (a - b).abs() > SYMMETRY_TOL * (diag(i) * diag(j)).sqrt() {
                    return bad(format!(
                        "cov: entries ({i}, {j}) = {a} and ({j}, {i}) = {b} differ: C is symmetric (to {SYMMETRY_TOL} of √(C_ii·C_jj))"
                    ));
                }
            }
        }
        // Lower triangle L with C = L·Lᵀ, row-major.
        let mut l = vec![0.0; n * n];
        for j in 0..n {
            let d = c[j * n + j] - (0..j).map(|k| l[j * n + k] * l[j * n + k]).sum::<f64>();
            if !(d > 0.0 && d.is_finite()) {
                return bad(format!(
                    "cov: not positive definite (Cholesky pivot {j} is {d}, must be > 0)"
                ));
            }
            let djj = d.sqrt();
            l[j * n + j] = djj;
            for i in (j + 1)..n {
                let s = c[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
                l[i * n + j] = s / djj;
            }
        }
        Ok(())
    }

    pub fn dim(&self) -> usize {
        self.params.dim
    }
    pub fn lambda(&self) -> usize {
        self.params.lambda
    }

    /// The phenotype (what the objective sees) of a genotype.
    pub fn phenotype(&self, x: &[f64]) -> Vec<f64> {
        match &self.config.bounds {
            Some(b) => b.transform(x),
            None => x.to_vec(),
        }
    }

    /// The phenotype of the mean: often better than the best sample late
    /// in a run (pycma's `xfavorite`).
    pub fn favorite(&self) -> Vec<f64> {
        self.phenotype(&self.mean)
    }

    /// Median f of the last generation.
    pub fn last_median(&self) -> Option<f64> {
        median_sorted(&self.last_fitness)
    }

    fn update_eigen(&mut self, force: bool) {
        if self.params.separable {
            self.eig_values = self.cov.clone();
            self.eig_evals = Some(self.run_evaluations);
            return;
        }
        let due = match self.eig_evals {
            None => true,
            Some(e) => (self.run_evaluations as f64) > e as f64 + self.params.lazy_gap_evals,
        };
        if !(due || force) {
            return;
        }
        let n = self.params.dim;
        let (mut vals, vecs) = symmetric_eigen(&self.cov, n);
        // Round-off can push a tiny eigenvalue to ≤ 0 on a degenerate
        // matrix; keep C positive definite rather than sampling NaN.
        let floor = vals.last().copied().unwrap_or(1.0).abs() * 1e-300_f64.max(f64::EPSILON * 1e-6);
        for v in &mut vals {
            if *v <= floor {
                *v = floor.max(f64::MIN_POSITIVE);
            }
        }
        self.eig_values = vals;
        self.eig_basis = vecs;
        self.eig_evals = Some(self.run_evaluations);
    }

    /// Recompute the eigendecomposition of C now (after C was set from
    /// outside, e.g. to replay another implementation's state).
    pub fn refresh_eigen(&mut self) {
        self.update_eigen(true);
    }

    /// C^{-1/2} v with the current eigendecomposition.
    fn invsqrt_times(&self, v: &[f64]) -> Vec<f64> {
        let n = self.params.dim;
        if self.params.separable {
            return v
                .iter()
                .zip(&self.eig_values)
                .map(|(x, d)| x / d.sqrt())
                .collect();
        }
        let b = &self.eig_basis;
        let mut t = vec![0.0; n];
        for (k, tk) in t.iter_mut().enumerate() {
            let mut s = 0.0;
            for i in 0..n {
                s += b[i * n + k] * v[i];
            }
            *tk = s / self.eig_values[k].sqrt();
        }
        let mut out = vec![0.0; n];
        for (i, o) in out.iter_mut().enumerate() {
            let row = &b[i * n..(i + 1) * n];
            *o = row.iter().zip(&t).map(|(a, b)| a * b).sum();
        }
        out
    }

    fn rng(&self) -> ChaCha8Rng {
        let mut r = ChaCha8Rng::seed_from_u64(self.rng_seed);
        r.set_word_pos(self.rng_word_pos as u128);
        r
    }

    /// Sample λ candidate genotypes m + σ·B·D·z, z ~ N(0, I). Evaluate the
    /// objective at their [`Self::phenotype`]s, then [`Self::tell`].
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        self.update_eigen(false);
        let n = self.params.dim;
        let mut rng = self.rng();
        let sqrt_d: Vec<f64> = self.eig_values.iter().map(|v| v.sqrt()).collect();
        let mut out = Vec::with_capacity(self.params.lambda);
        for _ in 0..self.params.lambda {
            let z: Vec<f64> = (0..n)
                .map(|_| rng.sample::<f64, _>(StandardNormal))
                .collect();
            let x = if self.params.separable {
                (0..n)
                    .map(|i| self.mean[i] + self.sigma * sqrt_d[i] * z[i])
                    .collect()
            } else {
                let dz: Vec<f64> = z.iter().zip(&sqrt_d).map(|(a, b)| a * b).collect();
                (0..n)
                    .map(|i| {
                        let row = &self.eig_basis[i * n..(i + 1) * n];
                        let y: f64 = row.iter().zip(&dz).map(|(a, b)| a * b).sum();
                        self.mean[i] + self.sigma * y
                    })
                    .collect()
            };
            out.push(x);
        }
        self.rng_word_pos = rng.get_word_pos() as u64;
        out
    }

    /// Update the distribution from the candidates `xs` (genotypes, as
    /// returned by [`Self::ask`]) and their objective values. A NaN value
    /// ranks worst, like +∞. Afterwards [`Self::stop`] tells whether the
    /// run is over.
    pub fn tell(&mut self, xs: &[Vec<f64>], fitness: &[f64]) -> Result<(), CmaError> {
        if let Some(reason) = self.stop {
            return Err(CmaError::Stopped { reason });
        }
        let n = self.params.dim;
        let lam = self.params.lambda;
        if xs.len() != lam || fitness.len() != lam {
            return Err(CmaError::TellCount {
                got: xs.len().min(fitness.len()),
                want: lam,
            });
        }
        if let Some((index, x)) = xs.iter().enumerate().find(|(_, x)| x.len() != n) {
            return Err(CmaError::TellDimension {
                index,
                got: x.len(),
                want: n,
            });
        }
        let f: Vec<f64> = fitness
            .iter()
            .map(|v| if v.is_nan() { f64::INFINITY } else { *v })
            .collect();
        let mut order: Vec<usize> = (0..lam).collect();
        order.sort_by(|&a, &b| f[a].total_cmp(&f[b]));
        let sorted: Vec<f64> = order.iter().map(|&k| f[k]).collect();

        let first_eval = self.total_evaluations;
        self.run_evaluations += lam as u64;
        self.total_evaluations += lam as u64;
        self.generation += 1;
        self.total_generations += 1;

        // Bookkeeping of the best point, in evaluation order within the
        // generation so that `evaluation` is the index pycma would report.
        let ibest = order[0];
        let cand = Best {
            x: self.phenotype(&xs[ibest]),
            f: sorted[0],
            evaluation: first_eval + ibest as u64 + 1,
        };
        if self.best.as_ref().is_none_or(|b| cand.f < b.f) {
            self.best = Some(cand.clone());
        }
        if self.run_best.as_ref().is_none_or(|b| cand.f < b.f) {
            self.run_best = Some(cand);
        }

        let p = self.params.clone();
        let xold = self.mean.clone();
        // Recombination: m = Σ_{i<μ} w_i x_{i:λ} (the positive weights sum to 1).
        let mut mean = vec![0.0; n];
        for (k, &idx) in order.iter().take(p.mu).enumerate() {
            for (m, x) in mean.iter_mut().zip(&xs[idx]) {
                *m += p.weights[k] * x;
            }
        }
        self.mean = mean;
        let y: Vec<f64> = self.mean.iter().zip(&xold).map(|(a, b)| a - b).collect();
        let z = self.invsqrt_times(&y);
        let csn = (p.cs * (2.0 - p.cs) * p.mueff).sqrt() / self.sigma;
        for (ps, zi) in self.ps.iter_mut().zip(&z) {
            *ps = (1.0 - p.cs) * *ps + csn * zi;
        }
        let ps2: f64 = self.ps.iter().map(|v| v * v).sum();
        let nf = n as f64;
        let hsig = ps2 / nf / (1.0 - (1.0 - p.cs).powf(2.0 * self.generation as f64))
            < 2.0 + 4.0 / (nf + 1.0);
        let hs = if hsig { 1.0 } else { 0.0 };
        let ccn = (p.cc * (2.0 - p.cc) * p.mueff).sqrt() / self.sigma;
        for (pc, yi) in self.pc.iter_mut().zip(&y) {
            *pc = (1.0 - p.cc) * *pc + ccn * hs * yi;
        }

        // Covariance: decay, rank-one, rank-μ with active (negative) weights
        // rescaled to Mahalanobis length √n so that C stays positive definite.
        let c1a = p.c1 * (1.0 - (1.0 - hs * hs) * p.cc * (2.0 - p.cc));
        let wsum: f64 = p.weights.iter().sum();
        let decay = 1.0 - c1a - p.cmu * wsum;
        let mut rank_mu: Vec<(f64, Vec<f64>)> = Vec::with_capacity(lam);
        for (k, &idx) in order.iter().enumerate() {
            let mut wk = p.weights[k];
            if wk == 0.0 {
                continue;
            }
            let dx: Vec<f64> = xs[idx].iter().zip(&xold).map(|(a, b)| a - b).collect();
            if wk < 0.0 {
                let mz = self.invsqrt_times(&dx);
                let mn2: f64 = mz.iter().map(|v| v * v).sum();
                if mn2 > 0.0 {
                    wk *= nf * self.sigma * self.sigma / mn2;
                } else {
                    continue;
                }
            }
            rank_mu.push((wk * p.cmu / (self.sigma * self.sigma), dx));
        }
        if p.separable {
            for i in 0..n {
                let mut c = decay * self.cov[i] + p.c1 * self.pc[i] * self.pc[i];
                for (w, dx) in &rank_mu {
                    c += w * dx[i] * dx[i];
                }
                self.cov[i] = c;
            }
        } else {
            for i in 0..n {
                for j in 0..=i {
                    let mut c = decay * self.cov[i * n + j] + p.c1 * self.pc[i] * self.pc[j];
                    for (w, dx) in &rank_mu {
                        c += w * dx[i] * dx[j];
                    }
                    self.cov[i * n + j] = c;
                    self.cov[j * n + i] = c;
                }
            }
        }
        if self.params.separable || self.params.lazy_gap_evals <= 0.0 {
            // The separable diagonal is its own eigendecomposition.
            self.eig_evals = None;
        }

        // Step size.
        let delta = match p.step_rule {
            StepRule::Csa => (p.cs / p.damps * (ps2.sqrt() / p.chi_n - 1.0)).clamp(-1.0, 1.0),
            StepRule::CsaSquared => (p.cs / p.damps * (ps2 / nf - 1.0) / 2.0).min(1.0),
        };
        self.sigma *= delta.exp();

        // Histories for termination.
        self.last_fitness = sorted;
        let hist_len = 10 + (30.0 * nf / lam as f64).ceil() as usize;
        self.fit_hist.push(self.last_fitness[0]);
        if self.fit_hist.len() > hist_len {
            self.fit_hist.remove(0);
        }
        self.hist_best.push(self.last_fitness[0]);
        self.hist_median
            .push(median_sorted(&self.last_fitness).unwrap_or(f64::INFINITY));
        if self.hist_best.len() > MAX_HISTORY {
            self.hist_best.remove(0);
            self.hist_median.remove(0);
        }
        let f0 = self.last_fitness[0];
        let f75 = self.last_fitness[((0.75 * lam as f64) as usize).min(lam - 1)];
        if f0 < f75 {
            self.flat_iterations = 0;
        } else {
            self.flat_iterations += 1;
        }
        self.stop = self.check_termination();
        Ok(())
    }

    /// Why the current run stopped, if it did.
    pub fn stop(&self) -> Option<StopReason> {
        self.stop
    }

    fn check_termination(&self) -> Option<StopReason> {
        let t = &self.config.termination;
        let n = self.params.dim;
        let nf = n as f64;
        let lam = self.params.lambda as f64;
        if let (Some(ft), Some(b)) = (t.ftarget, &self.best)
            && b.f <= ft
        {
            return Some(StopReason::Ftarget);
        }
        if let Some(me) = t.max_evaluations
            && self.total_evaluations >= me
        {
            return Some(StopReason::MaxEvaluations);
        }
        let maxiter = t
            .max_iterations
            .unwrap_or_else(|| (100.0 + 150.0 * (nf + 3.0).powi(2) / lam.sqrt()) as u64);
        if self.generation >= maxiter {
            return Some(StopReason::MaxIterations);
        }
        let diag: Vec<f64> = if self.params.separable {
            self.cov.clone()
        } else {
            (0..n).map(|i| self.cov[i * n + i]).collect()
        };
        let sd: Vec<f64> = diag
            .iter()
            .map(|c| self.sigma * c.max(0.0).sqrt())
            .collect();
        if sd.iter().all(|s| *s < t.tolx) && self.pc.iter().all(|p| (self.sigma * p).abs() < t.tolx)
        {
            return Some(StopReason::Tolx);
        }
        let range = |v: &[f64]| {
            let mx = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let mn = v.iter().cloned().fold(f64::INFINITY, f64::min);
            mx - mn
        };
        let hist_range = range(&self.fit_hist);
        if range(&self.last_fitness) < t.tolfun && hist_range < t.tolfun {
            return Some(StopReason::Tolfun);
        }
        if self.fit_hist.len() > 9 && hist_range < t.tolfunhist {
            return Some(StopReason::Tolfunhist);
        }
        let tolstag = t
            .tolstagnation
            .unwrap_or_else(|| (100.0 + 100.0 * nf.powf(1.5) / lam) as u64);
        if tolstag > 0 {
            let len = self.hist_best.len();
            let l = ((tolstag as f64 / 10.0).max(len as f64 / 10.0)) as usize;
            let since_best = self
                .run_best
                .as_ref()
                .map(|b| (self.total_evaluations - b.evaluation) as f64 / lam)
                .unwrap_or(0.0);
            if l >= 1
                && self.generation as f64 > nf * (5.0 + 100.0 / lam)
                && since_best > tolstag as f64 / 2.0
                && len > 100
                && 2 * l < len
            {
                // Newest last: recent = [len-l, len), earlier = [len-2l, len-l).
                let med = |v: &[f64]| {
                    let mut s = v.to_vec();
                    s.sort_by(f64::total_cmp);
                    median_sorted(&s).unwrap_or(f64::INFINITY)
                };
                let hb = &self.hist_best;
                let hm = &self.hist_median;
                if med(&hm[len - l..]) >= med(&hm[len - 2 * l..len - l])
                    && med(&hb[len - l..]) >= med(&hb[len - 2 * l..len - l])
                {
                    return Some(StopReason::Tolstagnation);
                }
            }
        }
        let dmax = self
            .eig_values
            .iter()
            .cloned()
            .fold(0.0f64, f64::max)
            .sqrt();
        let dmin = self
            .eig_values
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
            .sqrt();
        if t.tolupsigma > 1.0 && self.sigma / self.config.sigma0 / dmax > t.tolupsigma {
            return Some(StopReason::Tolupsigma);
        }
        if self.mean.iter().zip(&sd).any(|(m, s)| *m == *m + 0.2 * s) {
            return Some(StopReason::Noeffectcoord);
        }
        if !self.params.separable {
            let i = (self.generation % n as u64) as usize;
            let d = self.eig_values[i].max(0.0).sqrt();
            if (0..n).all(|j| {
                let m = self.mean[j];
                m == m + 0.1 * self.sigma * d * self.eig_basis[j * n + i]
            }) {
                return Some(StopReason::Noeffectaxis);
            }
        }
        if t.tolconditioncov > 0.0 && dmax > t.tolconditioncov.sqrt() * dmin {
            return Some(StopReason::Tolconditioncov);
        }
        if self.flat_iterations > t.tolflatfitness {
            return Some(StopReason::Tolflatfitness);
        }
        None
    }

    /// After a stop: start the next IPOP run (λ × `incpopsize`, mean back
    /// at x0, σ back at σ₀) if the reason and the restart budget allow it.
    /// Returns whether a new run started.
    pub fn restart(&mut self) -> bool {
        let Some(reason) = self.stop else {
            return false;
        };
        if !reason.allows_restart() || self.run >= self.config.restarts {
            return false;
        }
        self.run += 1;
        let base = self
            .config
            .population
            .unwrap_or_else(|| CmaParams::default_population(self.params.dim));
        let lambda =
            ((base as f64) * self.config.incpopsize.powi(self.run as i32)).round() as usize;
        let lambda = lambda.clamp(2, MAX_POPULATION);
        self.params = CmaParams::pycma(self.params.dim, lambda, self.params.separable);
        self.reset_distribution();
        true
    }

    /// True when the run stopped and no restart is left.
    pub fn finished(&self) -> bool {
        match self.stop {
            None => false,
            Some(r) => !r.allows_restart() || self.run >= self.config.restarts,
        }
    }
}

fn median_sorted(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        let (a, b) = (v[n / 2 - 1], v[n / 2]);
        if a.is_infinite() || b.is_infinite() {
            b
        } else {
            0.5 * (a + b)
        }
    })
}

/// How [`minimize`] ended.
#[derive(Debug, Clone, PartialEq)]
pub struct MinimizeOutcome {
    pub state: CmaState,
    pub cancelled: bool,
}

/// Minimise a plain function with IPOP-CMA-ES, evaluating each population
/// in parallel. `f` sees phenotypes. The cancellation flag is checked
/// before every evaluation; on cancel the state is the one after the last
/// complete generation.
pub fn minimize<F>(
    config: &CmaConfig,
    f: F,
    cancel: &AtomicBool,
) -> Result<MinimizeOutcome, CmaError>
where
    F: Fn(&[f64]) -> f64 + Sync,
{
    let mut state = CmaState::new(config)?;
    loop {
        if state.stop().is_some() && !state.restart() {
            return Ok(MinimizeOutcome {
                state,
                cancelled: false,
            });
        }
        let before = state.clone();
        let xs = state.ask();
        let fs: Vec<Option<f64>> = xs
            .par_iter()
            .map(|x| {
                if cancel.load(Ordering::Relaxed) {
                    None
                } else {
                    Some(f(&state.phenotype(x)))
                }
            })
            .collect();
        if fs.iter().any(Option::is_none) {
            return Ok(MinimizeOutcome {
                state: before,
                cancelled: true,
            });
        }
        let fs: Vec<f64> = fs.into_iter().map(|v| v.unwrap_or(f64::INFINITY)).collect();
        state.tell(&xs, &fs)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    #[test]
    fn pycma_constants_match_the_printed_values() {
        // pycma 4.6.0 `es.sp` / `es.adapt_sigma` (notes §4.1).
        for (n, lam, mueff, cs, ds, cc, c1, cmu) in [
            (
                10, 10, 3.1673, 0.31961, 1.31961, 0.29499, 0.015284, 0.023552,
            ),
            (
                20, 12, 3.7295, 0.21435, 1.21435, 0.17177, 0.004372, 0.009217,
            ),
            (
                40, 15, 4.5409, 0.13758, 1.13758, 0.09301, 0.001169, 0.003405,
            ),
            (
                64, 16, 4.8409, 0.09522, 1.09522, 0.05980, 0.000469, 0.001512,
            ),
        ] {
            assert_eq!(CmaParams::default_population(n), lam);
            let p = CmaParams::pycma(n, lam, false);
            assert_eq!(p.mu, lam / 2);
            assert!(close(p.mueff, mueff, 2e-4), "n {n} mueff {}", p.mueff);
            assert!(close(p.cs, cs, 2e-4), "n {n} cs {}", p.cs);
            assert!(close(p.damps, ds, 2e-4), "n {n} damps {}", p.damps);
            assert!(close(p.cc, cc, 2e-4), "n {n} cc {}", p.cc);
            // Printed to 6 decimals.
            assert!((p.c1 - c1).abs() < 6e-7, "n {n} c1 {}", p.c1);
            assert!((p.cmu - cmu).abs() < 6e-7, "n {n} cmu {}", p.cmu);
            let pos: f64 = p.weights.iter().filter(|w| **w > 0.0).sum();
            assert!(close(pos, 1.0, 1e-12));
            // Active CMA: negative weights, decay c1 + cμ Σw ≥ 0 kept.
            assert!(p.weights[lam - 1] < 0.0);
            assert!(p.c1 + p.cmu * p.weights.iter().sum::<f64>() >= -1e-12);
        }
    }

    #[test]
    fn purecma_constants_match_the_oracle() {
        // purecma N = 5 (notes §4.3).
        let p = CmaParams::purecma(5, 8);
        assert_eq!((p.lambda, p.mu), (8, 4));
        assert!(close(p.mueff, 2.60018, 1e-5));
        assert!(close(p.cc, 0.45020, 1e-4));
        assert!(close(p.cs, 0.36509, 1e-4));
        assert!(close(p.c1, 0.047292, 1e-4));
        assert!(close(p.cmu, 0.038169, 1e-4));
        assert!(close(p.damps, 1.31513, 1e-5));
        assert!(close(p.chi_n, 2.12852, 1e-5));
    }

    #[test]
    fn sampling_has_the_distribution_mean_and_covariance() {
        let mut s = CmaState::new(&CmaConfig {
            population: Some(100_000),
            ..CmaConfig::new(vec![1.0, -2.0, 0.5], 0.3)
        })
        .unwrap();
        // A correlated C.
        s.cov = vec![2.0, 0.6, 0.0, 0.6, 1.0, -0.3, 0.0, -0.3, 0.5];
        s.eig_evals = None;
        let xs = s.ask();
        let m = xs.len() as f64;
        for i in 0..3 {
            let mean: f64 = xs.iter().map(|x| x[i]).sum::<f64>() / m;
            assert!((mean - s.mean[i]).abs() < 5.0 * 0.3 * 2f64.sqrt() / m.sqrt());
            for j in 0..3 {
                let mj: f64 = xs.iter().map(|x| x[j]).sum::<f64>() / m;
                let c: f64 = xs.iter().map(|x| (x[i] - mean) * (x[j] - mj)).sum::<f64>() / m;
                let want = 0.09 * s.cov[i * 3 + j];
                assert!((c - want).abs() < 0.09 * 0.03, "C[{i}{j}] {c} vs {want}");
            }
        }
    }

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| v * v).sum()
    }

    #[test]
    fn checkpoint_resume_is_exact() {
        let cfg = CmaConfig {
            seed: 7,
            ..CmaConfig::new(vec![1.0; 8], 0.5)
        };
        let mut a = CmaState::new(&cfg).unwrap();
        let mut b = a.clone();
        for _ in 0..12 {
            let xs = b.ask();
            let f: Vec<f64> = xs.iter().map(|x| sphere(x)).collect();
            b.tell(&xs, &f).unwrap();
        }
        let json = serde_json::to_string(&b).unwrap();
        let mut b: CmaState = serde_json::from_str(&json).unwrap();
        b.validate().unwrap();
        for _ in 0..18 {
            let xs = b.ask();
            let f: Vec<f64> = xs.iter().map(|x| sphere(x)).collect();
            b.tell(&xs, &f).unwrap();
        }
        for _ in 0..30 {
            let xs = a.ask();
            let f: Vec<f64> = xs.iter().map(|x| sphere(x)).collect();
            a.tell(&xs, &f).unwrap();
        }
        assert_eq!(a, b);
    }

    /// A state of a bounded run after a few generations, as a checkpoint
    /// holds it.
    fn bounded_state(covariance: CovarianceModel) -> CmaState {
        let cfg = CmaConfig {
            bounds: Some(BoxBounds::uniform(4, -1.0, 1.0)),
            covariance,
            population: Some(6),
            ..CmaConfig::new(vec![0.2; 4], 0.3)
        };
        let mut s = CmaState::new(&cfg).unwrap();
        for _ in 0..5 {
            let xs = s.ask();
            let f: Vec<f64> = xs.iter().map(|x| sphere(&s.phenotype(x))).collect();
            s.tell(&xs, &f).unwrap();
        }
        let s: CmaState = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        s.validate().unwrap();
        s
    }

    /// The refusal of a damaged copy of `s`, as its message.
    fn refusal(s: &CmaState, damage: impl FnOnce(&mut CmaState)) -> String {
        let mut d = s.clone();
        damage(&mut d);
        match d.validate() {
            Err(e @ CmaError::BadState { .. }) => e.to_string(),
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    #[test]
    fn a_generation_beyond_the_runs_count_or_its_history_is_refused() {
        let s = bounded_state(CovarianceModel::Full);
        let e = refusal(&s, |d| d.generation = 1_000_000_000);
        assert!(
            e.contains("generation: 1000000000") && e.contains("total_generations 5"),
            "{e}"
        );
        // Both counters edited: the run's histories still count 5.
        let e = refusal(&s, |d| {
            d.generation = 1_000_000_000;
            d.total_generations = 1_000_000_000;
        });
        assert!(
            e.contains("hist_best's 5 entries") && e.contains("2000"),
            "{e}"
        );
        let e = refusal(&s, |d| {
            d.hist_median.pop();
        });
        assert!(e.contains("hist_median's 4 entries"), "{e}");
    }

    #[test]
    fn a_covariance_that_is_not_symmetric_positive_definite_is_refused() {
        let s = bounded_state(CovarianceModel::Full);
        let e = refusal(&s, |d| d.cov.iter_mut().for_each(|c| *c = 0.0));
        assert!(
            e.contains("cov: diagonal entry 0 is 0") && e.contains("> 0"),
            "{e}"
        );
        let e = refusal(&s, |d| d.cov[1] += 0.1 * d.cov[0]);
        assert!(e.contains("(1, 0)") && e.contains("symmetric"), "{e}");
        // Positive diagonal, symmetric, but |C_01| > √(C_00·C_11).
        let e = refusal(&s, |d| {
            let c = 2.0 * (d.cov[0] * d.cov[5]).sqrt();
            d.cov[1] = c;
            d.cov[4] = c;
        });
        assert!(
            e.contains("not positive definite") && e.contains("pivot 1"),
            "{e}"
        );
        let e = refusal(&s, |d| d.eig_values[2] = -1.0);
        assert!(e.contains("eig_values[2]: -1"), "{e}");
        let e = refusal(&s, |d| d.pc[3] = f64::NAN);
        assert!(e.contains("pc[3]: NaN"), "{e}");
        let sep = bounded_state(CovarianceModel::Separable);
        let e = refusal(&sep, |d| d.cov[2] = 0.0);
        assert!(e.contains("cov: diagonal entry 2 is 0"), "{e}");
    }

    #[test]
    fn a_mean_out_of_reach_of_the_bounds_is_refused() {
        let s = bounded_state(CovarianceModel::Full);
        let e = refusal(&s, |d| d.mean = vec![1e300; 4]);
        assert!(
            e.contains("mean[0]: 1e300") && e.contains("-1.0..=1.0"),
            "{e}"
        );
        assert!(e.contains("1e6 times their width"), "{e}");
        let e = refusal(&s, |d| d.mean[3] = f64::INFINITY);
        assert!(e.contains("not finite"), "{e}");
        // The genotype may drift out of the box (the transformation folds
        // it back), as pycma's does.
        let mut drift = s.clone();
        drift.mean[1] = 3.5;
        assert_eq!(drift.validate(), Ok(()));
        let e = refusal(&s, |d| d.best.as_mut().unwrap().x[0] = 1.5);
        assert!(
            e.contains("best.x[0]: 1.5 is outside the bounds -1.0..=1.0"),
            "{e}"
        );
        // Without bounds only finiteness is asked for.
        let mut free = CmaState::new(&CmaConfig::new(vec![0.0; 3], 1.0)).unwrap();
        free.mean = vec![1e300; 3];
        assert_eq!(free.validate(), Ok(()));
    }

    #[test]
    fn nan_ranks_worst_and_bounds_hold() {
        let cfg = CmaConfig {
            bounds: Some(BoxBounds::uniform(4, 0.5, 2.0)),
            termination: Termination {
                max_evaluations: Some(3000),
                ..Termination::default()
            },
            ..CmaConfig::new(vec![1.0; 4], 0.5)
        };
        let seen_out = AtomicBool::new(false);
        // Optimum of the unconstrained sphere lies outside: the bounded
        // optimum is x = 0.5 everywhere. NaN where x0 > 1.8.
        let out = minimize(
            &cfg,
            |x| {
                if x.iter().any(|v| !(0.5..=2.0).contains(v)) {
                    seen_out.store(true, Ordering::Relaxed);
                }
                if x[0] > 1.8 { f64::NAN } else { sphere(x) }
            },
            &AtomicBool::new(false),
        )
        .unwrap();
        assert!(!seen_out.load(Ordering::Relaxed));
        let best = out.state.best.unwrap();
        for v in &best.x {
            assert!((v - 0.5).abs() < 1e-4, "{:?}", best.x);
        }
    }

    #[test]
    fn ipop_restarts_double_the_population() {
        let cfg = CmaConfig {
            restarts: 2,
            termination: Termination {
                max_iterations: Some(5),
                ..Termination::default()
            },
            ..CmaConfig::new(vec![1.0; 5], 0.5)
        };
        let out = minimize(&cfg, sphere, &AtomicBool::new(false)).unwrap();
        let s = out.state;
        assert_eq!(s.run, 2);
        assert_eq!(s.lambda(), 4 * CmaParams::default_population(5));
        assert_eq!(s.stop, Some(StopReason::MaxIterations));
        let l0 = CmaParams::default_population(5) as u64;
        assert_eq!(s.total_evaluations, 5 * (l0 + 2 * l0 + 4 * l0));
    }

    #[test]
    fn cancel_returns_the_last_complete_generation() {
        let cancel = AtomicBool::new(false);
        let count = std::sync::atomic::AtomicUsize::new(0);
        let cfg = CmaConfig::new(vec![1.0; 6], 0.5);
        let out = minimize(
            &cfg,
            |x| {
                if count.fetch_add(1, Ordering::SeqCst) >= 35 {
                    cancel.store(true, Ordering::SeqCst);
                }
                sphere(x)
            },
            &cancel,
        )
        .unwrap();
        assert!(out.cancelled);
        assert_eq!(out.state.total_evaluations % out.state.lambda() as u64, 0);
        assert!(out.state.total_evaluations <= 36);
    }

    #[test]
    fn separable_solves_a_separable_ellipsoid_in_high_dimension() {
        let n = 200;
        let cfg = CmaConfig {
            termination: Termination {
                ftarget: Some(1e-8),
                ..Termination::default()
            },
            ..CmaConfig::new(vec![1.0; n], 1.0)
        };
        let out = minimize(
            &cfg,
            |x| {
                x.iter()
                    .enumerate()
                    .map(|(i, v)| 1e3f64.powf(i as f64 / (n - 1) as f64) * v * v)
                    .sum()
            },
            &AtomicBool::new(false),
        )
        .unwrap();
        assert!(out.state.params.separable);
        assert_eq!(out.state.stop, Some(StopReason::Ftarget));
    }

    #[test]
    fn bad_configs_name_the_field() {
        let e = CmaState::new(&CmaConfig::new(vec![], 1.0)).unwrap_err();
        assert!(e.to_string().contains("x0"));
        let e = CmaState::new(&CmaConfig::new(vec![1.0], -1.0)).unwrap_err();
        assert!(e.to_string().contains("sigma0"));
        let e = CmaState::new(&CmaConfig {
            population: Some(1),
            ..CmaConfig::new(vec![1.0; 3], 1.0)
        })
        .unwrap_err();
        assert!(e.to_string().contains("population"));
        let mut s = CmaState::new(&CmaConfig::new(vec![1.0; 3], 1.0)).unwrap();
        let e = s.tell(&[vec![1.0; 3]], &[1.0]).unwrap_err();
        assert!(matches!(e, CmaError::TellCount { .. }));
    }
}
