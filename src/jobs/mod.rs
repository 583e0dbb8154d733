//! Durable asynchronous jobs: optimizations, calibrations and large plans
//! that clients submit, watch, cancel and collect, surviving a crash and
//! spreading over replicas.
//!
//! * [`model`]: the job resource (kinds, states, progress, errors).
//! * [`runner`]: the [`JobRunner`] trait each kind implements (validate,
//!   run with progress, cancel flag and checkpoints).
//! * [`db`]: our tables beside apalis' (SQLite or PostgreSQL).
//! * `queue`: apalis workers that deliver job ids.
//! * [`system`]: the façade ([`JobSystem`]) used by the HTTP layer.
//!
//! What this is not: the HTTP routes (in `api`), or the computations
//! themselves (they are library functions the runners call).

pub mod db;
pub mod kinds;
pub mod model;
mod queue;
pub mod runner;
pub mod system;

pub use db::{JobDb, ListFilter};
pub use model::{JobError, JobKind, JobProblem, JobRecord, JobStatus, Progress};
pub use runner::{
    Artefact, Checkpoint, JobInput, JobRunner, RunContext, RunFailure, RunOutput, RunTotals,
};
pub use system::{JobSystem, JobsConfig, SubmitRequest, Submitted, now_ms};

/// Open (and migrate) the job database and build the job system: the
/// PostgreSQL database at `database` when given, else the SQLite file
/// `anistitch.sqlite` in `data_dir`, beside the service's store.
pub async fn open(
    database: Option<&str>,
    data_dir: &std::path::Path,
    config: JobsConfig,
    runners: Vec<std::sync::Arc<dyn JobRunner>>,
) -> Result<JobSystem, JobError> {
    let url = match database {
        Some(url) => url.to_string(),
        None => format!("sqlite://{}", data_dir.join("anistitch.sqlite").display()),
    };
    let db = JobDb::connect(&url).await?;
    db.migrate().await?;
    JobSystem::new(db, config, runners)
}
