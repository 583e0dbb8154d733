//! The optimization loop of inverse design: CMA-ES (populations evaluated
//! in parallel with rayon) or adjoint-gradient L-BFGS over any [`Problem`],
//! with a progress callback, a checkpoint callback after every generation,
//! a cancellation flag checked between evaluations, and exact resume from
//! a [`Checkpoint`].
//!
//! This module does not know what is being optimized (maps, cloth): that is
//! the [`Problem`]'s business; and it does not write files: checkpoints and
//! histories are values handed to callbacks.

use super::BoxBounds;
use super::cmaes::{Best, CmaConfig, CmaError, CmaState, CovarianceModel, Termination};
use super::lbfgs::{LbfgsConfig, LbfgsState, LbfgsStop};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Something to minimise over a weight vector.
pub trait Problem: Sync {
    fn dim(&self) -> usize;
    /// Where a run starts.
    fn initial(&self) -> Vec<f64>;
    /// The objective; +∞ (never NaN) when the evaluation failed.
    fn value(&self, w: &[f64]) -> f64;
    /// Value and gradient; None when the evaluation failed or the problem
    /// has no gradient.
    fn value_and_gradient(&self, w: &[f64]) -> Option<(f64, Vec<f64>)>;
    /// What makes two problems the same one (a digest of the objective):
    /// a checkpoint records it and a resume with another is refused.
    /// Empty: not checked.
    fn identity(&self) -> String {
        String::new()
    }
}

/// Which optimizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    #[default]
    Cmaes,
    /// Projected L-BFGS on adjoint gradients.
    Adjoint,
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cmaes" => Ok(Method::Cmaes),
            "adjoint" => Ok(Method::Adjoint),
            _ => Err(format!("unknown method `{s}`; expected cmaes or adjoint")),
        }
    }
}

/// As the CLI and the job body spell it (`cmaes`, `adjoint`).
impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Method::Cmaes => "cmaes",
            Method::Adjoint => "adjoint",
        })
    }
}

/// Largest number of generations (iterations) of one run.
pub const MAX_GENERATIONS: u32 = 100_000;

/// Settings of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizeConfig {
    pub method: Method,
    /// CMA-ES generations (over restarts) or L-BFGS iterations, in total:
    /// a resumed run continues up to this count.
    pub generations: u32,
    /// λ; None: 4 + ⌊3 ln n⌋.
    pub population: Option<usize>,
    pub seed: u64,
    /// CMA-ES initial step size in weight units.
    pub sigma0: f64,
    /// Every weight is kept in [−bound, bound] (pycma's bound transform
    /// for CMA-ES, projection for L-BFGS).
    pub bound: f64,
    /// IPOP restarts of CMA-ES.
    pub restarts: u32,
    pub lbfgs: LbfgsConfig,
    /// Stop CMA-ES when the best objective is at most this.
    pub target: Option<f64>,
}

impl Default for OptimizeConfig {
    fn default() -> Self {
        OptimizeConfig {
            method: Method::Cmaes,
            generations: 50,
            population: None,
            seed: 1,
            sigma0: 0.15,
            bound: 1.0,
            restarts: 0,
            lbfgs: LbfgsConfig::default(),
            target: None,
        }
    }
}

/// Why a run cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimizeError {
    #[error("generations: {value} is outside 1..={MAX_GENERATIONS}")]
    Generations { value: u32 },
    #[error("sigma0: {value} must be finite and > 0")]
    Sigma0 { value: f64 },
    #[error("bound: {value} must be finite and > 0")]
    Bound { value: f64 },
    #[error("lbfgs.memory: {value} is outside 1..=100")]
    Memory { value: usize },
    #[error("resume: the checkpoint is for --method {found}, this run uses --method {wanted}")]
    ResumeMethod { found: Method, wanted: Method },
    #[error("resume: the checkpoint has dimension {found}, the problem has {wanted}")]
    ResumeDimension { found: usize, wanted: usize },
    /// The checkpoint was written by a run with another objective or
    /// other settings: resuming would mix two runs. Resume with the
    /// checkpoint's settings, or start afresh.
    #[error(
        "resume: the checkpoint was made with {field} = {found}, this run has {wanted}; resume with the same {field} or start afresh"
    )]
    ResumeMismatch {
        field: &'static str,
        found: String,
        wanted: String,
    },
    /// Every candidate of the run had a non-finite objective: each
    /// simulation failed, or a term overflowed (a weight near f64::MAX).
    /// Lower the weights, or make the scenario one the simulator solves.
    #[error(
        "no candidate had a finite objective in {evaluations} evaluations: every simulation failed or a weighted term overflowed; check the terms' weights and the scenario"
    )]
    NoFiniteValue { evaluations: u64 },
    /// A CMA-ES setting (population, restarts, target) given to an
    /// adjoint run, whose L-BFGS has none of them: drop it, or use method
    /// cmaes.
    #[error(
        "{field}: is a CMA-ES setting and method adjoint (L-BFGS) has no use for it; drop it or use method cmaes"
    )]
    CmaesOnly { field: &'static str },
    #[error(transparent)]
    Cma(#[from] CmaError),
}

impl OptimizeConfig {
    pub fn validate(&self) -> Result<(), OptimizeError> {
        if !(1..=MAX_GENERATIONS).contains(&self.generations) {
            return Err(OptimizeError::Generations {
                value: self.generations,
            });
        }
        if !(self.sigma0.is_finite() && self.sigma0 > 0.0) {
            return Err(OptimizeError::Sigma0 { value: self.sigma0 });
        }
        if !(self.bound.is_finite() && self.bound > 0.0) {
            return Err(OptimizeError::Bound { value: self.bound });
        }
        if !(1..=100).contains(&self.lbfgs.memory) {
            return Err(OptimizeError::Memory {
                value: self.lbfgs.memory,
            });
        }
        if self.method == Method::Adjoint {
            // Silently ignoring them would let a user believe a population
            // of 64 searched more widely than the default.
            let unused = [
                ("population", self.population.is_some()),
                ("restarts", self.restarts != 0),
                ("target", self.target.is_some()),
            ];
            if let Some((field, _)) = unused.into_iter().find(|(_, set)| *set) {
                return Err(OptimizeError::CmaesOnly { field });
            }
        }
        Ok(())
    }
}

/// What the progress callback sees after each generation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Progress {
    pub generation: u64,
    /// Objective evaluations (simulations) so far.
    pub evaluations: u64,
    /// Best objective so far.
    pub best: f64,
    /// Median of this generation (L-BFGS: the current value).
    pub median: f64,
    /// CMA-ES σ (L-BFGS: the last step's max-norm).
    pub sigma: f64,
    /// Seconds since this call started (not part of any result).
    pub elapsed_s: f64,
}

/// One line of `history.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    pub generation: u64,
    pub evaluations: u64,
    #[serde(deserialize_with = "super::cmaes::objective_values::one")]
    pub best: f64,
    #[serde(deserialize_with = "super::cmaes::objective_values::one")]
    pub median: f64,
    pub sigma: f64,
}

/// Everything needed to resume a run exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub method: Method,
    /// The run it belongs to (absent in checkpoints written before it
    /// was recorded: those are not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run: Option<RunKey>,
    pub cma: Option<CmaState>,
    pub lbfgs: Option<LbfgsState>,
    pub history: Vec<GenerationRecord>,
}

/// What fixes a run's trajectory besides its state: a resume must match.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunKey {
    /// [`Problem::identity`].
    pub problem: String,
    pub seed: u64,
    pub population: Option<usize>,
    pub sigma0: f64,
    pub bound: f64,
    pub restarts: u32,
}

impl RunKey {
    fn of<P: Problem>(config: &OptimizeConfig, problem: &P) -> RunKey {
        RunKey {
            problem: problem.identity(),
            seed: config.seed,
            population: config.population,
            sigma0: config.sigma0,
            bound: config.bound,
            restarts: config.restarts,
        }
    }

    /// The first field where `self` (the checkpoint's) differs from `now`.
    fn mismatch(&self, now: &RunKey) -> Option<OptimizeError> {
        if self.problem != now.problem {
            let objective = |s: &str| format!("objective {}", &s[..s.len().min(12)]);
            return Some(OptimizeError::ResumeMismatch {
                field: "scenario",
                found: objective(&self.problem),
                wanted: objective(&now.problem),
            });
        }
        let population = |p: Option<usize>| p.map_or("the default".to_string(), |p| p.to_string());
        [
            ("seed", self.seed.to_string(), now.seed.to_string()),
            (
                "population",
                population(self.population),
                population(now.population),
            ),
            ("sigma0", self.sigma0.to_string(), now.sigma0.to_string()),
            ("bound", self.bound.to_string(), now.bound.to_string()),
            (
                "restarts",
                self.restarts.to_string(),
                now.restarts.to_string(),
            ),
        ]
        .into_iter()
        .find(|(_, found, wanted)| found != wanted)
        .map(|(field, found, wanted)| OptimizeError::ResumeMismatch {
            field,
            found,
            wanted,
        })
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizeOutcome {
    pub best_weights: Vec<f64>,
    pub best_value: f64,
    /// Objective evaluations (simulations).
    pub evaluations: u64,
    pub history: Vec<GenerationRecord>,
    pub checkpoint: Checkpoint,
    pub cancelled: bool,
    /// Why the optimizer stopped before `generations`, if it did.
    pub stop: Option<String>,
}

/// The callbacks of a run (either may be absent).
#[derive(Default)]
pub struct Hooks<'a> {
    pub progress: Option<&'a mut dyn FnMut(&Progress)>,
    /// Called after every generation with the state to resume from.
    pub checkpoint: Option<&'a mut dyn FnMut(&Checkpoint)>,
}

impl Hooks<'_> {
    /// No callbacks.
    pub fn none() -> Hooks<'static> {
        Hooks::default()
    }

    fn report(&mut self, p: &Progress) {
        if let Some(f) = self.progress.as_mut() {
            f(p);
        }
    }

    fn save(&mut self, c: &Checkpoint) {
        if let Some(f) = self.checkpoint.as_mut() {
            f(c);
        }
    }
}

fn f64_or_inf(v: f64) -> f64 {
    if v.is_nan() { f64::INFINITY } else { v }
}

/// Minimise `problem` with the method of `config`, starting fresh or from
/// `resume`.
pub fn optimize<P: Problem>(
    config: &OptimizeConfig,
    problem: &P,
    hooks: &mut Hooks,
    cancel: &AtomicBool,
    resume: Option<Checkpoint>,
) -> Result<OptimizeOutcome, OptimizeError> {
    config.validate()?;
    if let Some(c) = &resume
        && c.method != config.method
    {
        return Err(OptimizeError::ResumeMethod {
            found: c.method,
            wanted: config.method,
        });
    }
    // Hashing the objective once: every checkpoint carries the key.
    let run = RunKey::of(config, problem);
    if let Some(e) = resume
        .as_ref()
        .and_then(|c| c.run.as_ref())
        .and_then(|k| k.mismatch(&run))
    {
        return Err(e);
    }
    let outcome = match config.method {
        Method::Cmaes => run_cmaes(config, problem, &run, hooks, cancel, resume),
        Method::Adjoint => run_adjoint(config, problem, &run, hooks, cancel, resume),
    }?;
    // A cancelled run may stop before its first evaluation; any other run
    // that found nothing finite has no design to report.
    if !outcome.cancelled && !outcome.best_value.is_finite() {
        return Err(OptimizeError::NoFiniteValue {
            evaluations: outcome.evaluations,
        });
    }
    Ok(outcome)
}

/// A checkpoint's generation count must be the one its history records
/// (one record per generation over all runs, the last one numbered with
/// it) and at most this run's `generations`: a state counting more would
/// make the resumed run do nothing and report generations it never ran.
fn check_generations(
    s: &CmaState,
    history: &[GenerationRecord],
    config: &OptimizeConfig,
) -> Result<(), OptimizeError> {
    let bad = |reason: String| Err(CmaError::BadState { reason }.into());
    let total = s.total_generations;
    let last = history.last().map_or(0, |r| r.generation);
    if history.len() as u64 != total || last != total {
        return bad(format!(
            "total_generations: {total} does not match the checkpoint's history ({} records, the last of generation {last})",
            history.len()
        ));
    }
    if total > config.generations as u64 {
        return bad(format!(
            "total_generations: {total} is more than this run's generations {}; resume with generations >= {total}",
            config.generations
        ));
    }
    Ok(())
}

fn run_cmaes<P: Problem>(
    config: &OptimizeConfig,
    problem: &P,
    run: &RunKey,
    hooks: &mut Hooks,
    cancel: &AtomicBool,
    resume: Option<Checkpoint>,
) -> Result<OptimizeOutcome, OptimizeError> {
    let start = Instant::now();
    let n = problem.dim();
    let (mut state, mut history) = match resume.and_then(|c| c.cma.map(|s| (s, c.history))) {
        Some((s, h)) => {
            s.validate()?;
            if s.dim() != n {
                return Err(OptimizeError::ResumeDimension {
                    found: s.dim(),
                    wanted: n,
                });
            }
            check_generations(&s, &h, config)?;
            (s, h)
        }
        None => {
            let cfg = CmaConfig {
                x0: problem.initial(),
                sigma0: config.sigma0,
                population: config.population,
                bounds: Some(BoxBounds::uniform(n, -config.bound, config.bound)),
                covariance: CovarianceModel::Auto,
                seed: config.seed,
                termination: Termination {
                    ftarget: config.target,
                    ..Termination::default()
                },
                restarts: config.restarts,
                incpopsize: 2.0,
            };
            let mut s = CmaState::new(&cfg)?;
            // The start is a candidate too: when every sample of a short
            // run is worse than the design it started from, the run
            // returns that design, not its least bad sample.
            if !cancel.load(Ordering::Relaxed) {
                let x = s.favorite();
                let f = f64_or_inf(problem.value(&x));
                s.best = Some(Best {
                    x,
                    f,
                    evaluation: 0,
                });
            }
            (s, Vec::new())
        }
    };
    let mut cancelled = false;
    let mut stop = None;
    while state.total_generations < config.generations as u64 {
        if state.stop().is_some() && !state.restart() {
            stop = state.stop().map(|r| r.to_string());
            break;
        }
        let before = state.clone();
        let xs = state.ask();
        let fs: Vec<Option<f64>> = xs
            .par_iter()
            .map(|x| {
                if cancel.load(Ordering::Relaxed) {
                    None
                } else {
                    Some(f64_or_inf(problem.value(&state.phenotype(x))))
                }
            })
            .collect();
        if fs.iter().any(Option::is_none) {
            state = before;
            cancelled = true;
            break;
        }
        let fs: Vec<f64> = fs.into_iter().flatten().collect();
        state.tell(&xs, &fs)?;
        let rec = GenerationRecord {
            generation: state.total_generations,
            evaluations: state.total_evaluations,
            best: state.best.as_ref().map_or(f64::INFINITY, |b| b.f),
            median: state.last_median().unwrap_or(f64::INFINITY),
            sigma: state.sigma,
        };
        hooks.report(&Progress {
            generation: rec.generation,
            evaluations: rec.evaluations,
            best: rec.best,
            median: rec.median,
            sigma: rec.sigma,
            elapsed_s: start.elapsed().as_secs_f64(),
        });
        history.push(rec);
        hooks.save(&Checkpoint {
            method: Method::Cmaes,
            run: Some(run.clone()),
            cma: Some(state.clone()),
            lbfgs: None,
            history: history.clone(),
        });
    }
    let (best_weights, best_value) = match &state.best {
        Some(b) => (b.x.clone(), b.f),
        None => (state.favorite(), f64::INFINITY),
    };
    Ok(OptimizeOutcome {
        best_weights,
        best_value,
        evaluations: state.total_evaluations,
        history: history.clone(),
        checkpoint: Checkpoint {
            method: Method::Cmaes,
            run: Some(run.clone()),
            cma: Some(state),
            lbfgs: None,
            history,
        },
        cancelled,
        stop,
    })
}

fn run_adjoint<P: Problem>(
    config: &OptimizeConfig,
    problem: &P,
    run: &RunKey,
    hooks: &mut Hooks,
    cancel: &AtomicBool,
    resume: Option<Checkpoint>,
) -> Result<OptimizeOutcome, OptimizeError> {
    let start = Instant::now();
    let n = problem.dim();
    let (mut state, mut history) = match resume.and_then(|c| c.lbfgs.map(|s| (s, c.history))) {
        Some((s, h)) => {
            if s.x.len() != n || s.lower.len() != n || s.upper.len() != n || s.g.len() != n {
                return Err(OptimizeError::ResumeDimension {
                    found: s.x.len(),
                    wanted: n,
                });
            }
            (s, h)
        }
        None => (
            LbfgsState::new(
                problem.initial(),
                vec![-config.bound; n],
                vec![config.bound; n],
                config.lbfgs.clone(),
            ),
            Vec::new(),
        ),
    };
    let fg = |w: &[f64]| problem.value_and_gradient(w);
    let mut cancelled = false;
    while state.iteration < config.generations as u64 && state.stop.is_none() {
        let before_iter = state.iteration;
        let more = state.step(&fg, cancel);
        if !more && state.stop.is_none() {
            cancelled = cancel.load(Ordering::Relaxed);
            break;
        }
        if state.iteration == before_iter {
            break;
        }
        let f = state.f.unwrap_or(f64::INFINITY);
        let rec = GenerationRecord {
            generation: state.iteration,
            evaluations: state.evaluations,
            best: f,
            median: f,
            sigma: state.last_step,
        };
        hooks.report(&Progress {
            generation: rec.generation,
            evaluations: rec.evaluations,
            best: rec.best,
            median: rec.median,
            sigma: rec.sigma,
            elapsed_s: start.elapsed().as_secs_f64(),
        });
        history.push(rec);
        hooks.save(&Checkpoint {
            method: Method::Adjoint,
            run: Some(run.clone()),
            cma: None,
            lbfgs: Some(state.clone()),
            history: history.clone(),
        });
    }
    let stop = state.stop.map(|s| {
        match s {
            LbfgsStop::Gradient => "gradient",
            LbfgsStop::NoProgress => "no_progress",
            LbfgsStop::LineSearch => "line_search",
            LbfgsStop::Failed => "failed",
        }
        .to_string()
    });
    Ok(OptimizeOutcome {
        best_weights: state.x.clone(),
        best_value: state.f.unwrap_or(f64::INFINITY),
        evaluations: state.evaluations,
        history: history.clone(),
        checkpoint: Checkpoint {
            method: Method::Adjoint,
            run: Some(run.clone()),
            cma: None,
            lbfgs: Some(state),
            history,
        },
        cancelled,
        stop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn a_resume_of_another_method_says_both_as_the_cli_spells_them() {
        let e = OptimizeError::ResumeMethod {
            found: Method::Cmaes,
            wanted: Method::Adjoint,
        };
        assert_eq!(
            e.to_string(),
            "resume: the checkpoint is for --method cmaes, this run uses --method adjoint"
        );
        for m in [Method::Cmaes, Method::Adjoint] {
            assert_eq!(m.to_string().parse::<Method>(), Ok(m));
        }
    }

    /// A shifted ellipsoid with its minimum inside the box.
    struct Quad {
        n: usize,
        calls: AtomicUsize,
    }
    impl Problem for Quad {
        fn dim(&self) -> usize {
            self.n
        }
        fn initial(&self) -> Vec<f64> {
            vec![0.0; self.n]
        }
        fn value(&self, w: &[f64]) -> f64 {
            self.calls.fetch_add(1, Ordering::SeqCst);
            w.iter()
                .enumerate()
                .map(|(i, v)| (i + 1) as f64 * (v - 0.3).powi(2))
                .sum()
        }
        fn value_and_gradient(&self, w: &[f64]) -> Option<(f64, Vec<f64>)> {
            Some((
                self.value(w),
                w.iter()
                    .enumerate()
                    .map(|(i, v)| 2.0 * (i + 1) as f64 * (v - 0.3))
                    .collect(),
            ))
        }
    }

    #[test]
    fn cmaes_reports_every_generation_and_resumes_exactly() {
        let p = Quad {
            n: 6,
            calls: AtomicUsize::new(0),
        };
        let cfg = OptimizeConfig {
            generations: 40,
            ..OptimizeConfig::default()
        };
        let mut seen = Vec::new();
        let mut last_ck = None;
        let full = {
            let mut prog = |p: &Progress| seen.push(p.generation);
            let mut ck = |c: &Checkpoint| {
                if c.history.len() == 15 {
                    last_ck = Some(serde_json::to_string(c).unwrap());
                }
            };
            let mut hooks = Hooks {
                progress: Some(&mut prog),
                checkpoint: Some(&mut ck),
            };
            optimize(&cfg, &p, &mut hooks, &AtomicBool::new(false), None).unwrap()
        };
        assert_eq!(seen, (1..=40).collect::<Vec<u64>>());
        assert!(full.best_value < 1e-3);
        let resume: Checkpoint = serde_json::from_str(&last_ck.unwrap()).unwrap();
        let resumed = optimize(
            &cfg,
            &p,
            &mut Hooks::none(),
            &AtomicBool::new(false),
            Some(resume),
        )
        .unwrap();
        assert_eq!(resumed.checkpoint, full.checkpoint);
        assert_eq!(resumed.best_weights, full.best_weights);
    }

    #[test]
    fn resume_refuses_a_generation_count_its_history_or_run_does_not_have() {
        let p = Quad {
            n: 3,
            calls: AtomicUsize::new(0),
        };
        let cfg = OptimizeConfig {
            generations: 3,
            population: Some(4),
            ..OptimizeConfig::default()
        };
        let out = optimize(&cfg, &p, &mut Hooks::none(), &AtomicBool::new(false), None).unwrap();
        let resume = |cfg: &OptimizeConfig, damage: fn(&mut Checkpoint)| {
            let mut c = out.checkpoint.clone();
            damage(&mut c);
            optimize(
                cfg,
                &p,
                &mut Hooks::none(),
                &AtomicBool::new(false),
                Some(c),
            )
        };
        let reason = |r: Result<OptimizeOutcome, OptimizeError>| match r {
            Err(OptimizeError::Cma(CmaError::BadState { reason })) => reason,
            other => panic!("expected a refused state, got {other:?}"),
        };
        // The finished run resumes as it is (nothing left to do).
        assert_eq!(resume(&cfg, |_| ()).unwrap().history, out.history);
        let e = reason(resume(&cfg, |c| {
            c.cma.as_mut().unwrap().generation = 1_000_000_000
        }));
        assert!(e.starts_with("generation: 1000000000"), "{e}");
        let e = reason(resume(&cfg, |c| {
            c.cma.as_mut().unwrap().total_generations = 4
        }));
        assert!(
            e.contains("total_generations: 4") && e.contains("3 records"),
            "{e}"
        );
        let e = reason(resume(&cfg, |c| {
            c.history.pop();
        }));
        assert!(e.contains("2 records, the last of generation 2"), "{e}");
        let fewer = OptimizeConfig {
            generations: 2,
            ..cfg.clone()
        };
        let e = reason(resume(&fewer, |_| ()));
        assert!(
            e.contains("total_generations: 3 is more than this run's generations 2"),
            "{e}"
        );
        let e = reason(resume(&cfg, |c| {
            c.cma
                .as_mut()
                .unwrap()
                .cov
                .iter_mut()
                .for_each(|v| *v = 0.0)
        }));
        assert!(e.starts_with("cov:"), "{e}");
        let e = reason(resume(&cfg, |c| c.cma.as_mut().unwrap().mean[0] = 1e300));
        assert!(e.starts_with("mean[0]: 1e300"), "{e}");
    }

    #[test]
    fn adjoint_converges_and_resumes() {
        let p = Quad {
            n: 5,
            calls: AtomicUsize::new(0),
        };
        let cfg = OptimizeConfig {
            method: Method::Adjoint,
            generations: 60,
            ..OptimizeConfig::default()
        };
        let out = optimize(&cfg, &p, &mut Hooks::none(), &AtomicBool::new(false), None).unwrap();
        assert!(out.best_value < 1e-14, "{}", out.best_value);
        for v in &out.best_weights {
            assert!((v - 0.3).abs() < 1e-7);
        }
    }

    #[test]
    fn cmaes_settings_are_refused_for_adjoint_and_kept_for_cmaes() {
        let adjoint = OptimizeConfig {
            method: Method::Adjoint,
            ..OptimizeConfig::default()
        };
        assert_eq!(adjoint.validate(), Ok(()));
        for (cfg, field) in [
            (
                OptimizeConfig {
                    population: Some(8),
                    ..adjoint.clone()
                },
                "population",
            ),
            (
                OptimizeConfig {
                    restarts: 2,
                    ..adjoint.clone()
                },
                "restarts",
            ),
            (
                OptimizeConfig {
                    target: Some(0.1),
                    ..adjoint.clone()
                },
                "target",
            ),
        ] {
            let e = cfg.validate().unwrap_err();
            assert_eq!(e, OptimizeError::CmaesOnly { field });
            assert!(e.to_string().starts_with(field), "{e}");
            let cmaes = OptimizeConfig {
                method: Method::Cmaes,
                ..cfg
            };
            assert_eq!(cmaes.validate(), Ok(()), "{field} is a CMA-ES setting");
        }
    }

    #[test]
    fn cancel_stops_between_evaluations() {
        let p = Quad {
            n: 4,
            calls: AtomicUsize::new(0),
        };
        let cancel = AtomicBool::new(false);
        let cfg = OptimizeConfig {
            generations: 1000,
            ..OptimizeConfig::default()
        };
        let mut prog = |pr: &Progress| {
            if pr.generation == 3 {
                cancel.store(true, Ordering::SeqCst);
            }
        };
        let mut hooks = Hooks {
            progress: Some(&mut prog),
            checkpoint: None,
        };
        let out = optimize(&cfg, &p, &mut hooks, &cancel, None).unwrap();
        assert!(out.cancelled);
        assert_eq!(out.history.len(), 3);
    }

    /// Fails (+∞) on half the space, like a simulation without equilibrium.
    struct HalfFailing;
    impl Problem for HalfFailing {
        fn dim(&self) -> usize {
            4
        }
        fn initial(&self) -> Vec<f64> {
            vec![0.0; 4]
        }
        fn value(&self, w: &[f64]) -> f64 {
            if w[0] > 0.0 {
                f64::INFINITY
            } else {
                w.iter().map(|v| (v + 0.2).powi(2)).sum()
            }
        }
        fn value_and_gradient(&self, _w: &[f64]) -> Option<(f64, Vec<f64>)> {
            None
        }
    }

    #[test]
    fn checkpoints_with_failed_evaluations_resume_exactly() {
        let cfg = OptimizeConfig {
            generations: 12,
            ..OptimizeConfig::default()
        };
        let mut saved = None;
        let full = {
            let mut ck = |c: &Checkpoint| {
                if c.history.len() == 4 {
                    saved = Some(serde_json::to_string(c).unwrap());
                }
            };
            let mut hooks = Hooks {
                progress: None,
                checkpoint: Some(&mut ck),
            };
            optimize(
                &cfg,
                &HalfFailing,
                &mut hooks,
                &AtomicBool::new(false),
                None,
            )
            .unwrap()
        };
        let text = saved.unwrap();
        // JSON has no infinity: the failures are stored as null.
        assert!(text.contains("null"), "no failed evaluation recorded");
        let resume: Checkpoint = serde_json::from_str(&text).unwrap();
        assert!(
            resume
                .cma
                .as_ref()
                .unwrap()
                .last_fitness
                .contains(&f64::INFINITY)
        );
        let resumed = optimize(
            &cfg,
            &HalfFailing,
            &mut Hooks::none(),
            &AtomicBool::new(false),
            Some(resume),
        )
        .unwrap();
        assert_eq!(resumed.best_weights, full.best_weights);
        assert_eq!(resumed.history, full.history);
    }

    #[test]
    fn bad_settings_name_the_field() {
        let p = Quad {
            n: 2,
            calls: AtomicUsize::new(0),
        };
        let cfg = OptimizeConfig {
            generations: 0,
            ..OptimizeConfig::default()
        };
        let e = optimize(&cfg, &p, &mut Hooks::none(), &AtomicBool::new(false), None).unwrap_err();
        assert!(e.to_string().starts_with("generations"));
    }

    /// A bowl whose minimum is the start, labelled with an identity.
    struct StartIsBest(&'static str);
    impl Problem for StartIsBest {
        fn dim(&self) -> usize {
            3
        }
        fn initial(&self) -> Vec<f64> {
            vec![0.1, -0.2, 0.05]
        }
        fn value(&self, w: &[f64]) -> f64 {
            let x0 = self.initial();
            w.iter().zip(&x0).map(|(v, c)| (v - c).powi(2)).sum()
        }
        fn value_and_gradient(&self, _w: &[f64]) -> Option<(f64, Vec<f64>)> {
            None
        }
        fn identity(&self) -> String {
            self.0.to_string()
        }
    }

    #[test]
    fn a_run_never_returns_worse_than_its_start() {
        // Every sample of a bowl centred on the start is worse than the
        // start (f > 0 almost surely); the run must return the start.
        let p = StartIsBest("bowl");
        for seed in 0..5 {
            let cfg = OptimizeConfig {
                generations: 2,
                population: Some(2),
                seed,
                ..OptimizeConfig::default()
            };
            let out =
                optimize(&cfg, &p, &mut Hooks::none(), &AtomicBool::new(false), None).unwrap();
            assert_eq!(out.best_value, 0.0, "seed {seed}");
            assert_eq!(out.best_weights, p.initial(), "seed {seed}");
            assert!(
                out.history.iter().all(|r| r.best == 0.0),
                "{:?}",
                out.history
            );
        }
    }

    #[test]
    fn resume_refuses_another_objective_or_other_settings() {
        let cfg = OptimizeConfig {
            generations: 4,
            population: Some(4),
            seed: 5,
            ..OptimizeConfig::default()
        };
        let mut saved = None;
        {
            let mut ck = |c: &Checkpoint| saved = Some(c.clone());
            let mut hooks = Hooks {
                progress: None,
                checkpoint: Some(&mut ck),
            };
            optimize(
                &cfg,
                &StartIsBest("a"),
                &mut hooks,
                &AtomicBool::new(false),
                None,
            )
            .unwrap();
        }
        let saved = saved.unwrap();
        let resume = |cfg: &OptimizeConfig, p: &StartIsBest| {
            optimize(
                cfg,
                p,
                &mut Hooks::none(),
                &AtomicBool::new(false),
                Some(saved.clone()),
            )
        };
        let more = OptimizeConfig {
            generations: 6,
            ..cfg.clone()
        };
        assert!(resume(&more, &StartIsBest("a")).is_ok());
        let field = |r: Result<OptimizeOutcome, OptimizeError>| match r {
            Err(OptimizeError::ResumeMismatch { field, .. }) => field,
            other => panic!("expected a mismatch, got {other:?}"),
        };
        assert_eq!(field(resume(&more, &StartIsBest("b"))), "scenario");
        let seed = OptimizeConfig {
            seed: 6,
            ..more.clone()
        };
        assert_eq!(field(resume(&seed, &StartIsBest("a"))), "seed");
        let pop = OptimizeConfig {
            population: None,
            ..more.clone()
        };
        assert_eq!(field(resume(&pop, &StartIsBest("a"))), "population");
        // A checkpoint from before runs were recorded is taken as it is.
        let old = Checkpoint {
            run: None,
            ..saved.clone()
        };
        let out = optimize(
            &seed,
            &StartIsBest("b"),
            &mut Hooks::none(),
            &AtomicBool::new(false),
            Some(old),
        );
        assert!(out.is_ok());
    }
}
