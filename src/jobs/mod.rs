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
pub mod model;
mod queue;
pub mod runner;
pub mod system;

pub use db::{JobDb, ListFilter};
pub use model::{JobError, JobKind, JobProblem, JobRecord, JobStatus, Progress};
pub use runner::{Artefact, Checkpoint, JobInput, JobRunner, RunContext, RunFailure, RunOutput};
pub use system::{JobSystem, JobsConfig, SubmitRequest, Submitted, now_ms};
