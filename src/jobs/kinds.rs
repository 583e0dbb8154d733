//! The job kinds this build can run: adapters from the library's long
//! computations to [`JobRunner`]. Each validates a request completely
//! before it is enqueued, then runs the library function with the job's
//! cancel flag (and progress/checkpoints where the function has them), and
//! turns its outputs into artefacts.
//!
//! Available: `plan` (a stitch plan above the synchronous limits, with
//! plan.json, stitches.dst, preview.png and reversed-map.png). Not here:
//! the computations themselves; `optimize` and `calibrate` join when the
//! library functions they wrap expose a job-friendly entry point.

use super::model::{JobError, JobKind, Progress};
use super::runner::{Artefact, JobInput, JobRunner, RunContext, RunFailure, RunOutput};
use crate::export::Format;
use crate::maps::{DecodeLimits, FabricSize, examples};
use crate::pipeline::{PlanError, PlanParams};
use crate::plan_run::{self, PlanInputs};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Instant;

/// Every kind available in this build, for the service.
pub fn available() -> Vec<Arc<dyn JobRunner>> {
    vec![Arc::new(PlanJob)]
}

/// Largest side of a rendered example map.
const MAX_EXAMPLE_PX: u32 = 2048;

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
    #[serde(default = "default_example_size")]
    example_size: u32,
    /// Fabric the maps cover.
    #[serde(default)]
    fabric_mm: FabricSize,
}

fn default_example_size() -> u32 {
    256
}

/// `plan`: a stitch plan of uploaded (or example) maps.
pub struct PlanJob;

impl PlanJob {
    /// Decode and check the maps and parameters (shared with `POST /v1/plans`).
    fn inputs(input: &JobInput, params: &PlanParams) -> Result<PlanInputs, JobError> {
        let density = input
            .files
            .get("density")
            .ok_or_else(|| JobError::invalid("density", "a density map is required"))?;
        let direction = input.files.get("direction").map(Vec::as_slice);
        PlanInputs::decode(density, direction, params, &DecodeLimits::default()).map_err(|e| {
            let field = match e.field() {
                f if f.is_empty() => "params".to_string(),
                f => f,
            };
            JobError::invalid(field, e)
        })
    }

    /// The stored params with the fabric of the request.
    fn params_of(input: &JobInput) -> Result<PlanParams, String> {
        let mut params: PlanParams = serde_json::from_value(input.params["params"].clone())
            .map_err(|e| format!("stored params: {e}"))?;
        params.fabric_mm = serde_json::from_value(input.params["fabric_mm"].clone())
            .map_err(|e| format!("stored fabric: {e}"))?;
        Ok(params)
    }
}

impl JobRunner for PlanJob {
    fn kind(&self) -> JobKind {
        JobKind::Plan
    }

    fn validate(&self, input: JobInput) -> Result<JobInput, JobError> {
        let req: PlanRequest = serde_json::from_value(input.params)
            .map_err(|e| JobError::invalid("params", e.to_string()))?;
        if req.example_size == 0 || req.example_size > MAX_EXAMPLE_PX {
            return Err(JobError::invalid(
                "example_size",
                format!("{} is outside 1..={MAX_EXAMPLE_PX}", req.example_size),
            ));
        }
        let mut files = input.files;
        for (field, part, name) in [
            ("density_example", "density", &req.density_example),
            ("direction_example", "direction", &req.direction_example),
        ] {
            if let Some(name) = name {
                if files.contains_key(part) {
                    return Err(JobError::invalid(
                        field,
                        format!("give either the `{part}` part or {field}, not both"),
                    ));
                }
                let png = examples::png(name, req.example_size)
                    .map_err(|e| JobError::invalid(field, e))?;
                files.insert(part.to_string(), png);
            }
        }
        let input = JobInput {
            params: serde_json::json!({"params": req.params, "fabric_mm": req.fabric_mm}),
            files,
        };
        let params = Self::params_of(&input).map_err(|e| JobError::invalid("params", e))?;
        Self::inputs(&input, &params)?;
        Ok(input)
    }

    fn planned_generations(&self, _input: &JobInput) -> u64 {
        1
    }

    fn run(&self, input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure> {
        let t0 = Instant::now();
        let params = Self::params_of(input).map_err(RunFailure::Failed)?;
        let inputs = Self::inputs(input, &params).map_err(|e| RunFailure::Failed(e.to_string()))?;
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
            Some(r) => serde_json::Value::String(r.error.to_string()),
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
            result: serde_json::json!({"stats": doc.stats, "dst_refused": dst}),
            artefacts,
        })
    }
}
