//! The job kinds this build can run: adapters from the library's long
//! computations to [`JobRunner`]. Each validates a request completely
//! before it is enqueued, then runs the library function with the job's
//! cancel flag (and progress/checkpoints where the function has them), and
//! turns its outputs into artefacts.
//!
//! Available: `plan` (a stitch plan above the synchronous limits, with
//! plan.json, stitches.dst, preview.png and reversed-map.png) and
//! `optimize` (inverse design with `design::optimize`: progress every
//! generation, a checkpoint every generation so a resumed job continues
//! exactly, and the artefacts of `design::report`) and `calibrate`
//! (`pipeline::calibrate`: the SCR table as calibration.json). Not here:
//! the computations themselves.

use super::model::{JobError, JobKind, Progress};
use super::runner::{Artefact, JobInput, JobRunner, RunContext, RunFailure, RunOutput, RunTotals};
use crate::export::Format;
use crate::maps::{DecodeLimits, FabricSize, examples};
use crate::pipeline::{PlanError, PlanParams};
use crate::plan_run::{self, PlanInputs};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Instant;

/// Every kind available in this build, for the service; plan jobs decode
/// maps under the service's `limits`, as `POST /v1/plans` does.
pub fn available(limits: DecodeLimits) -> Vec<Arc<dyn JobRunner>> {
    vec![
        Arc::new(PlanJob { limits }),
        Arc::new(OptimizeJob),
        Arc::new(CalibrateJob),
    ]
}

/// A request body as `T`; a failure names the field to change
/// (`params.points`, `generations`, `alpha_beta[0]`).
fn request<T: serde::de::DeserializeOwned>(body: serde_json::Value) -> Result<T, JobError> {
    crate::fields::from_value(body).map_err(|e| {
        let limit = crate::fields::expected_in(&e.to_string());
        JobError::invalid(e.path_or("body"), e).with_limit(limit)
    })
}

/// Largest side of a rendered example map.
const MAX_EXAMPLE_PX: u32 = 2048;

/// Side of a rendered example map when the request names none (smaller
/// when the decode limits are).
const DEFAULT_EXAMPLE_PX: u32 = 256;

/// The body of a `plan` job (besides `kind`): the planner's parameters,
/// and the maps as uploaded parts (`density`, `direction`) or example names.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanRequest {
    #[serde(default)]
    params: PlanParams,
    /// Example density map when no `density` part is uploaded.
    #[serde(default)]
    density_example: Option<String>,
    /// Example direction map when no `direction` part is uploaded.
    #[serde(default)]
    direction_example: Option<String>,
    /// Side of rendered example maps, px.
    #[serde(default)]
    example_size: Option<u32>,
    /// Fabric the maps cover: the same as `params.fabric_mm` (give either,
    /// or both alike).
    #[serde(default)]
    fabric_mm: Option<FabricSize>,
}

/// `plan`: a stitch plan of uploaded (or example) maps, decoded under the
/// service's limits.
pub struct PlanJob {
    pub limits: DecodeLimits,
}

impl PlanJob {
    /// Decode and check the maps and parameters (shared with `POST /v1/plans`,
    /// and with its rule of at most one point per density-map pixel).
    fn inputs(&self, input: &JobInput, params: &PlanParams) -> Result<PlanInputs, JobError> {
        let density = input
            .files
            .get("density")
            .ok_or_else(|| JobError::invalid("density", "a density map is required"))?;
        let direction = input.files.get("direction").map(Vec::as_slice);
        let inputs = PlanInputs::decode(density, direction, params, &self.limits).map_err(|e| {
            // Maps are parts and the fabric a field of the request; every
            // other field is inside `params`.
            let field = match e.field() {
                f if f.is_empty() => "params".to_string(),
                f if ["density", "direction", "fabric_mm"].contains(&f.as_str()) => f,
                f => format!("params.{f}"),
            };
            let limit = e.limit();
            let message = crate::fields::without_path_labels(&field, &e.to_string());
            JobError::invalid(field, message).with_limit(limit)
        })?;
        let (w, h) = (inputs.density.width(), inputs.density.height());
        let pixels = w as usize * h as usize;
        let points = inputs.params.points;
        if points > pixels {
            return Err(JobError::out_of_limit(
                "params.points",
                format!("at most one point per density-map pixel: {pixels} for {w}x{h} px"),
                format!(
                    "{points} points on a {w}x{h} px density map is more than one per pixel ({pixels}); send a larger map or ask for fewer points"
                ),
            ));
        }
        Ok(inputs)
    }

    /// The stored params. Jobs stored before the fabric lived in `params`
    /// carry it beside them, and that one was used.
    fn params_of(input: &JobInput) -> Result<PlanParams, String> {
        let mut params: PlanParams = serde_json::from_value(input.params["params"].clone())
            .map_err(|e| format!("stored params: {e}"))?;
        if let Some(f) = input.params.get("fabric_mm").filter(|f| !f.is_null()) {
            params.fabric_mm =
                serde_json::from_value(f.clone()).map_err(|e| format!("stored fabric: {e}"))?;
        }
        Ok(params)
    }

    /// Largest side of a rendered example map: no larger than the decode
    /// limits let through.
    fn max_example_px(&self) -> u32 {
        MAX_EXAMPLE_PX
            .min(self.limits.max_width)
            .min(self.limits.max_height)
    }
}

/// Refuse an example name that is unknown or of the other kind of map, as
/// `POST /v1/plans` does, naming the ones that fit.
fn check_example(field: &str, name: &str, want: examples::ExampleKind) -> Result<(), JobError> {
    let kind = match want {
        examples::ExampleKind::Density => "density",
        examples::ExampleKind::Direction => "direction",
    };
    let known = examples::EXAMPLES
        .iter()
        .filter(|e| e.kind == want)
        .map(|e| e.name)
        .collect::<Vec<_>>()
        .join(", ");
    match examples::find(name) {
        Some(e) if e.kind == want => Ok(()),
        Some(_) => Err(JobError::out_of_limit(
            field,
            known.clone(),
            format!("`{name}` is not a {kind} map; use one of {known}"),
        )),
        None => Err(JobError::out_of_limit(
            field,
            known.clone(),
            format!("unknown example map `{name}`; known: {known}"),
        )),
    }
}

impl JobRunner for PlanJob {
    fn kind(&self) -> JobKind {
        JobKind::Plan
    }

    fn validate(&self, input: JobInput) -> Result<JobInput, JobError> {
        // serde fills a missing params.fabric_mm with the default: whether
        // it was given is only in the raw body.
        let inner_fabric = input
            .params
            .get("params")
            .and_then(|p| p.get("fabric_mm"))
            .is_some_and(|f| !f.is_null());
        let mut req: PlanRequest = request(input.params)?;
        match req.fabric_mm {
            Some(top) if inner_fabric && top != req.params.fabric_mm => {
                return Err(JobError::out_of_limit(
                    "fabric_mm",
                    "one fabric: fabric_mm or params.fabric_mm, or both alike",
                    format!(
                        "{} x {} mm disagrees with params.fabric_mm = {} x {} mm; give the fabric once",
                        top.width_mm,
                        top.height_mm,
                        req.params.fabric_mm.width_mm,
                        req.params.fabric_mm.height_mm
                    ),
                ));
            }
            Some(top) => req.params.fabric_mm = top,
            None => {}
        }
        let max_px = self.max_example_px();
        let example_size = req.example_size.unwrap_or(DEFAULT_EXAMPLE_PX.min(max_px));
        if example_size == 0 || example_size > max_px {
            return Err(JobError::out_of_limit(
                "example_size",
                format!("1..={max_px} px"),
                format!("{example_size} px is outside 1..={max_px}"),
            ));
        }
        let mut files = input.files;
        for (field, part, name, want) in [
            (
                "density_example",
                "density",
                &req.density_example,
                examples::ExampleKind::Density,
            ),
            (
                "direction_example",
                "direction",
                &req.direction_example,
                examples::ExampleKind::Direction,
            ),
        ] {
            if let Some(name) = name {
                if files.contains_key(part) {
                    return Err(JobError::out_of_limit(
                        field,
                        format!("one of the `{part}` part, {field}"),
                        format!("give either the `{part}` part or {field}, not both"),
                    ));
                }
                check_example(field, name, want)?;
                let png =
                    examples::png(name, example_size).map_err(|e| JobError::invalid(field, e))?;
                files.insert(part.to_string(), png);
            }
        }
        let input = JobInput {
            params: serde_json::json!({"params": req.params}),
            files,
        };
        let params = Self::params_of(&input).map_err(|e| JobError::invalid("params", e))?;
        self.inputs(&input, &params)?;
        Ok(input)
    }

    fn planned_generations(&self, _input: &JobInput) -> u64 {
        1
    }

    fn run(&self, input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure> {
        let t0 = Instant::now();
        let params = Self::params_of(input).map_err(RunFailure::Failed)?;
        let inputs = self
            .inputs(input, &params)
            .map_err(|e| RunFailure::Failed(e.to_string()))?;
        (ctx.progress)(Progress::new(0, 1, 0, None, None, 0));
        let doc = match inputs.plan(ctx.cancel) {
            Ok(doc) => doc,
            Err(PlanError::Cancelled) => return Err(RunFailure::Stopped),
            Err(e) => return Err(RunFailure::Failed(e.to_string())),
        };
        let files = plan_run::render(&doc, inputs.direction.as_ref(), &[Format::Dst]);
        let artefacts = files
            .files
            .into_iter()
            .map(|f| Artefact {
                name: f.name,
                content_type: f.media_type.into(),
                bytes: f.bytes,
            })
            .collect();
        // The plan stands; the machine file is refused with the reason.
        let dst = match files.refused.first() {
            Some(r) => serde_json::Value::String(r.advice()),
            None => serde_json::Value::Null,
        };
        (ctx.progress)(Progress::new(
            1,
            1,
            0,
            None,
            None,
            t0.elapsed().as_millis() as u64,
        ));
        Ok(RunOutput {
            // The maps' kind notes, as the synchronous resource's
            // `maps.*.note` (a swapped upload is planned as given).
            result: serde_json::json!({
                "stats": doc.stats,
                "dst_refused": dst,
                "maps": {
                    "density": {"note": inputs.density_note},
                    "direction": inputs.direction.as_ref().map(|_| {
                        serde_json::json!({"note": inputs.direction_note})
                    }),
                },
            }),
            artefacts,
        })
    }
}

/// Largest CMA-ES population of a job.
const MAX_JOB_POPULATION: usize = 10_000;

fn default_generations() -> u32 {
    50
}
fn default_seed() -> u64 {
    1
}

/// The body of an `optimize` job (besides `kind`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct OptimizeRequest {
    /// A preset name (`table`, `cube`) or an objective object.
    #[serde(default)]
    scenario: Option<serde_json::Value>,
    /// An objective object (the same as an object `scenario`).
    #[serde(default)]
    objective: Option<serde_json::Value>,
    #[serde(default)]
    method: crate::design::Method,
    #[serde(default = "default_generations")]
    generations: u32,
    #[serde(default)]
    population: Option<usize>,
    /// Overrides the scenario's k.
    #[serde(default)]
    k: Option<usize>,
    #[serde(default = "default_seed")]
    seed: u64,
}

/// The normalised, stored form of an `optimize` job.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OptimizeStored {
    scenario: crate::design::DesignScenario,
    config: crate::design::OptimizeConfig,
}

/// `optimize`: inverse design of the maps for a scenario.
pub struct OptimizeJob;

impl OptimizeJob {
    fn stored(input: &JobInput) -> Result<OptimizeStored, RunFailure> {
        serde_json::from_value(input.params.clone())
            .map_err(|e| RunFailure::Failed(format!("stored params: {e}")))
    }
}

impl JobRunner for OptimizeJob {
    fn kind(&self) -> JobKind {
        JobKind::Optimize
    }

    fn validate(&self, input: JobInput) -> Result<JobInput, JobError> {
        use crate::design::{DesignScenario, OptimizeConfig, OptimizeError};
        let req: OptimizeRequest = request(input.params)?;
        // Named by the part sent, which is what the client has to drop.
        if let Some(part) = input.files.keys().next() {
            return Err(JobError::invalid(
                part.clone(),
                format!(
                    "{part}: an optimize job takes no uploaded files; send only the params part"
                ),
            ));
        }
        let obj_err = |e: crate::design::ObjectiveError| {
            let field = match e.field.as_str() {
                "scenario" => e.field,
                f => format!("scenario.{f}"),
            };
            let limit = e.limit.clone();
            JobError::invalid(field, e.message).with_limit(limit)
        };
        let spec = match (&req.scenario, &req.objective) {
            (Some(v), None) => v.clone(),
            (None, Some(v @ serde_json::Value::Object(_))) => v.clone(),
            (None, Some(_)) => {
                return Err(JobError::invalid(
                    "objective",
                    "expected an objective object",
                ));
            }
            (None, None) => {
                return Err(JobError::invalid(
                    "scenario",
                    "give a preset name (table, cube) or an objective object",
                ));
            }
            (Some(_), Some(_)) => {
                return Err(JobError::invalid(
                    "objective",
                    "give either scenario or objective, not both",
                ));
            }
        };
        let mut scenario = match &spec {
            serde_json::Value::String(name) => DesignScenario::preset(name).ok_or_else(|| {
                JobError::invalid(
                    "scenario",
                    format!(
                        "unknown preset `{name}`; expected one of {} or an objective object",
                        crate::design::objective::PRESETS.join(", ")
                    ),
                )
            })?,
            v @ serde_json::Value::Object(_) => {
                let mut s = DesignScenario::from_value(v.clone()).map_err(obj_err)?;
                if s.name.is_empty() {
                    s.name = "custom".into();
                }
                s
            }
            _ => {
                return Err(JobError::invalid(
                    "scenario",
                    "expected a preset name or an objective object",
                ));
            }
        };
        if let Some(k) = req.k {
            scenario.k = k;
            scenario.validate().map_err(|e| {
                let limit = e.limit.clone();
                JobError::invalid(e.field, e.message).with_limit(limit)
            })?;
        }
        if let Some(p) = req.population
            && !(2..=MAX_JOB_POPULATION).contains(&p)
        {
            return Err(JobError::out_of_limit(
                "population",
                format!("2..={MAX_JOB_POPULATION}"),
                format!("{p} is outside 2..={MAX_JOB_POPULATION}"),
            ));
        }
        let config = OptimizeConfig {
            method: req.method,
            generations: req.generations,
            population: req.population,
            seed: req.seed,
            ..OptimizeConfig::default()
        };
        config.validate().map_err(|e| match e {
            OptimizeError::Generations { value } => {
                let range = format!("1..={}", crate::design::optimize::MAX_GENERATIONS);
                JobError::out_of_limit(
                    "generations",
                    range.clone(),
                    format!("{value} is outside {range}"),
                )
            }
            e @ OptimizeError::CmaesOnly { field } => JobError::invalid(field, e),
            other => JobError::invalid("params", other),
        })?;
        // Builds the map space: every remaining error surfaces now.
        crate::design::DesignProblem::new(scenario.clone()).map_err(obj_err)?;
        Ok(JobInput {
            params: serde_json::to_value(OptimizeStored { scenario, config })
                .map_err(|e| JobError::invalid("params", e))?,
            files: Default::default(),
        })
    }

    fn planned_generations(&self, input: &JobInput) -> u64 {
        input.params["config"]["generations"].as_u64().unwrap_or(0)
    }

    fn run(&self, input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure> {
        use crate::design::{Checkpoint as DesignCheckpoint, DesignProblem, Hooks};
        let t0 = Instant::now();
        let stored = Self::stored(input)?;
        let config = stored.config;
        let max = config.generations as u64;
        let problem =
            DesignProblem::new(stored.scenario).map_err(|e| RunFailure::Failed(e.to_string()))?;
        let resume = match &ctx.resume {
            Some(cp) => Some(
                serde_json::from_slice::<DesignCheckpoint>(&cp.state)
                    .map_err(|e| RunFailure::Failed(format!("stored checkpoint: {e}")))?,
            ),
            None => None,
        };
        if let Some(c) = &resume {
            let last = c.history.last();
            (ctx.progress)(Progress::new(
                last.map_or(0, |r| r.generation),
                max,
                last.map_or(0, |r| r.evaluations),
                last.map(|r| r.best),
                last.map(|r| r.sigma),
                0,
            ));
        } else {
            (ctx.progress)(Progress::new(0, max, 0, None, None, 0));
        }
        let outcome = {
            let mut on_progress = |p: &crate::design::Progress| {
                (ctx.progress)(Progress::new(
                    p.generation,
                    max,
                    p.evaluations,
                    Some(p.best),
                    Some(p.sigma),
                    t0.elapsed().as_millis() as u64,
                ));
            };
            let mut on_checkpoint = |c: &DesignCheckpoint| {
                if let Ok(state) = serde_json::to_vec(c) {
                    (ctx.checkpoint)(super::runner::Checkpoint {
                        generation: c.history.last().map_or(0, |r| r.generation),
                        state,
                    });
                }
            };
            let mut hooks = Hooks {
                progress: Some(&mut on_progress),
                checkpoint: Some(&mut on_checkpoint),
            };
            crate::design::optimize(&config, &problem, &mut hooks, ctx.cancel, resume)
                .map_err(|e| RunFailure::Failed(e.to_string()))?
        };
        if outcome.history.is_empty() {
            return Err(if outcome.cancelled {
                RunFailure::Stopped
            } else {
                RunFailure::Failed(format!(
                    "the optimizer stopped before a first generation ({})",
                    outcome.stop.as_deref().unwrap_or("no reason given")
                ))
            });
        }
        if !outcome.best_value.is_finite() {
            return Err(RunFailure::Failed(
                "no candidate maps simulated to an equilibrium".into(),
            ));
        }
        // A stopped run answers quickly with the best maps and its history;
        // a finished one also re-simulates, renders and plans them.
        let full = !ctx.cancel.load(std::sync::atomic::Ordering::Relaxed);
        let report = crate::design::report::build(&problem, &config, &outcome, full)
            .map_err(RunFailure::Failed)?;
        // `run.elapsed_ms` and `run.cancelled` are the job's, over all its
        // runs: the job system sets them (`summarise`).
        let result = report.result;
        Ok(RunOutput {
            result,
            artefacts: report
                .files
                .into_iter()
                .map(|f| Artefact {
                    name: f.name,
                    content_type: f.content_type.into(),
                    bytes: f.bytes,
                })
                .collect(),
        })
    }

    /// `run.elapsed_ms` over every run, not the last (a job interrupted on
    /// each run showed 25 ms for 95 s of work), and `run.cancelled` only
    /// for a client's cancel: the optimizer's own flag is also raised by a
    /// deadline or by the run that only collects an exhausted job's best.
    fn summarise(&self, result: &mut serde_json::Value, totals: &RunTotals) {
        if let Some(run) = result.get_mut("run").and_then(|r| r.as_object_mut()) {
            run.insert("elapsed_ms".into(), totals.elapsed_ms.into());
            run.insert("cancelled".into(), totals.canceled.into());
        }
    }
}

fn default_cal_points() -> usize {
    3000
}
fn default_cal_sampling() -> crate::pipeline::SamplingMethod {
    crate::pipeline::CalibrationConfig::default().sampling
}
fn default_cal_omegas() -> Vec<f64> {
    crate::pipeline::CalibrationConfig::default().omegas
}
fn default_cal_alpha_beta() -> Vec<(f64, f64)> {
    crate::pipeline::CalibrationConfig::default().alpha_beta
}

/// The body of a `calibrate` job (besides `kind`), normalised as stored.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrateRequest {
    #[serde(default = "default_cal_points")]
    points: usize,
    #[serde(default = "default_cal_sampling")]
    sampling: crate::pipeline::SamplingMethod,
    #[serde(default)]
    planner: crate::planning::Planner,
    #[serde(default = "default_seed")]
    seed: u64,
    #[serde(default = "default_cal_alpha_beta")]
    alpha_beta: Vec<(f64, f64)>,
    #[serde(default = "default_cal_omegas")]
    omegas: Vec<f64>,
}

/// Largest number of (α, β) pairs or ω values of a calibration job.
const MAX_CAL_VALUES: usize = 64;

impl CalibrateRequest {
    fn config(&self) -> crate::pipeline::CalibrationConfig {
        crate::pipeline::CalibrationConfig {
            points: self.points,
            sampling: self.sampling,
            planner: self.planner,
            seed: self.seed,
            alpha_beta: self.alpha_beta.clone(),
            omegas: self.omegas.clone(),
        }
    }
}

/// `calibrate`: the SCR calibration table (`pipeline::calibrate`).
pub struct CalibrateJob;

impl JobRunner for CalibrateJob {
    fn kind(&self) -> JobKind {
        JobKind::Calibrate
    }

    fn validate(&self, input: JobInput) -> Result<JobInput, JobError> {
        let req: CalibrateRequest = request(input.params)?;
        // Named by the part sent, which is what the client has to drop.
        if let Some(part) = input.files.keys().next() {
            return Err(JobError::invalid(
                part.clone(),
                format!(
                    "{part}: a calibrate job takes no uploaded files; send only the params part"
                ),
            ));
        }
        for (field, n) in [
            ("alpha_beta", req.alpha_beta.len()),
            ("omegas", req.omegas.len()),
        ] {
            if n == 0 || n > MAX_CAL_VALUES {
                return Err(JobError::out_of_limit(
                    field,
                    format!("1..={MAX_CAL_VALUES} values"),
                    format!("{n} values; give 1..={MAX_CAL_VALUES}"),
                ));
            }
        }
        if let Some(w) = req
            .omegas
            .iter()
            .find(|w| !(w.is_finite() && (0.0..=1.0).contains(*w)))
        {
            return Err(JobError::out_of_limit(
                "omegas",
                "[0, 1]",
                format!("{w} is outside [0, 1]"),
            ));
        }
        for (i, &(alpha, beta)) in req.alpha_beta.iter().enumerate() {
            PlanParams {
                alpha,
                beta,
                ..PlanParams::default()
            }
            .validate()
            .map_err(|e| {
                let at = format!("alpha_beta[{i}]");
                let limit = crate::plan_run::InputError::Params(e.clone()).limit();
                let e = match e {
                    PlanError::Invalid { field, message } => {
                        JobError::invalid(at, format!("{field}: {message}"))
                    }
                    PlanError::Planning(crate::planning::PlanningError::OutOfRange {
                        field,
                        value,
                        range,
                    }) => JobError::invalid(at, format!("{field} = {value} is outside {range}")),
                    other => JobError::invalid(at, other),
                };
                e.with_limit(limit)
            })?;
        }
        req.config().check_points().map_err(|e| {
            let message = match e {
                PlanError::Invalid { message, .. } => message,
                other => other.to_string(),
            };
            JobError::out_of_limit(
                "points",
                format!(
                    "{}..={}",
                    crate::pipeline::MIN_CALIBRATION_POINTS,
                    crate::pipeline::MAX_POINTS
                ),
                message,
            )
        })?;
        PlanParams {
            points: req.points,
            sampling: req.sampling,
            planner: req.planner,
            seed: req.seed,
            ..PlanParams::default()
        }
        .validate()
        .map_err(|e| {
            let limit = crate::plan_run::InputError::Params(e.clone()).limit();
            match e {
                PlanError::Invalid { field, message } => JobError::invalid(field, message),
                other => JobError::invalid("params", other),
            }
            .with_limit(limit)
        })?;
        Ok(JobInput {
            params: serde_json::to_value(&req).map_err(|e| JobError::invalid("params", e))?,
            files: Default::default(),
        })
    }

    fn planned_generations(&self, _input: &JobInput) -> u64 {
        1
    }

    fn run(&self, input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure> {
        let t0 = Instant::now();
        let req: CalibrateRequest = serde_json::from_value(input.params.clone())
            .map_err(|e| RunFailure::Failed(format!("stored params: {e}")))?;
        (ctx.progress)(Progress::new(0, 1, 0, None, None, 0));
        let table = match crate::pipeline::calibrate(&req.config(), ctx.cancel) {
            Ok(t) => t,
            Err(PlanError::Cancelled) => return Err(RunFailure::Stopped),
            Err(e) => return Err(RunFailure::Failed(e.to_string())),
        };
        (ctx.progress)(Progress::new(
            1,
            1,
            0,
            None,
            None,
            t0.elapsed().as_millis() as u64,
        ));
        let bytes = serde_json::to_vec_pretty(&table)
            .map_err(|e| RunFailure::Failed(format!("cannot encode the table: {e}")))?;
        Ok(RunOutput {
            result: serde_json::to_value(&table)
                .map_err(|e| RunFailure::Failed(format!("cannot encode the table: {e}")))?,
            artefacts: vec![Artefact {
                name: "calibration.json".into(),
                content_type: "application/json".into(),
                bytes,
            }],
        })
    }
}
