//! The seam between the job system and the library: one [`JobRunner`] per
//! job kind validates a request before it is enqueued and later runs it,
//! synchronously, on the jobs' CPU pool.
//!
//! A runner is plain library code: it gets the validated input, a cancel
//! flag, progress and checkpoint callbacks and an optional checkpoint to
//! resume from, and returns a result summary plus artefacts (bytes). It does
//! not know about SQL, leases, apalis or HTTP; the job system does not know
//! about CMA-ES.

use super::model::{JobKind, Progress};
use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;

/// A request for a job, before validation.
#[derive(Debug, Clone, Default)]
pub struct JobInput {
    /// The kind-specific parameters (the JSON body without `kind` and the
    /// job-level fields).
    pub params: serde_json::Value,
    /// Uploaded files by part name (for example `density`, `direction`).
    pub files: BTreeMap<String, Vec<u8>>,
}

/// A checkpoint: opaque runner state after `generation` completed generations.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub generation: u64,
    pub state: Vec<u8>,
}

/// One output file of a finished job.
#[derive(Debug, Clone, PartialEq)]
pub struct Artefact {
    /// File name in the result URL, e.g. `stitches.dst`.
    pub name: String,
    pub content_type: String,
    pub bytes: Vec<u8>,
}

/// What a run produced. When it was stopped early (cancel or deadline) the
/// runner still returns its best result so far, so it is kept.
#[derive(Debug, Clone, Default)]
pub struct RunOutput {
    pub result: serde_json::Value,
    pub artefacts: Vec<Artefact>,
}

/// Why a run produced nothing.
#[derive(Debug, thiserror::Error)]
pub enum RunFailure {
    /// The cancel flag was seen before there was anything worth keeping.
    #[error("stopped before a first result")]
    Stopped,
    /// The input is valid but the computation failed (diverged, infeasible).
    #[error("{0}")]
    Failed(String),
}

/// Callbacks and state for one run.
pub struct RunContext<'a> {
    /// Set when the job is canceled or past its deadline: stop soon and
    /// return the best result so far.
    pub cancel: &'a AtomicBool,
    /// The last stored checkpoint of this job, when it is being resumed.
    pub resume: Option<Checkpoint>,
    /// Report progress; cheap, may be called often (the job system stores
    /// at most about one per `progress_interval`).
    pub progress: &'a (dyn Fn(Progress) + Sync),
    /// Store a checkpoint; returns once it is durable. Called once per
    /// generation by resumable runners.
    pub checkpoint: &'a (dyn Fn(Checkpoint) + Sync),
}

/// What only the job system knows of a finished job, for the kind's
/// result summary: a run sees its own time, and a raised cancel flag,
/// which a cancel, a deadline, a shutdown or a used-up attempt budget
/// all raise alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunTotals {
    /// Run time summed over the job's runs (the stored progress's).
    pub elapsed_ms: u64,
    /// A client asked for the cancel (not: the run was stopped).
    pub canceled: bool,
}

/// Validates and runs one kind of job.
pub trait JobRunner: Send + Sync + 'static {
    fn kind(&self) -> JobKind;

    /// Check the input completely (every error a client could fix is found
    /// here, before enqueueing) and return it normalised: the same request
    /// always normalises to the same value, which is what the
    /// Idempotency-Key fingerprint compares.
    fn validate(&self, input: JobInput) -> Result<JobInput, super::JobError>;

    /// How many generations (or steps) the validated input asks for, shown
    /// as `max_generations` before the first progress report.
    fn planned_generations(&self, input: &JobInput) -> u64;

    /// Run the validated input. Called on a CPU-pool thread; blocking is fine.
    fn run(&self, input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure>;

    /// Complete the result summary of the last run with the job's totals
    /// before it is stored; kinds whose summary states neither leave it.
    fn summarise(&self, _result: &mut serde_json::Value, _totals: &RunTotals) {}
}
