//! The job resource as the API contract sees it: kinds, states, progress
//! counters, the stored record, and the errors of the job system.
//!
//! These are plain data with serde; they know nothing of SQL, apalis or
//! HTTP. The HTTP layer renders [`JobRecord`] (adding links); the store
//! persists it; the runner fills [`Progress`].

use serde::{Deserialize, Serialize};

/// What a job computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobKind {
    /// Inverse design: CMA-ES (or adjoint) over map weights.
    Optimize,
    /// SCR calibration table for the planner.
    Calibrate,
    /// A stitch plan above the synchronous limits.
    Plan,
}

impl JobKind {
    pub const ALL: [JobKind; 3] = [JobKind::Optimize, JobKind::Calibrate, JobKind::Plan];

    pub fn as_str(self) -> &'static str {
        match self {
            JobKind::Optimize => "optimize",
            JobKind::Calibrate => "calibrate",
            JobKind::Plan => "plan",
        }
    }

    pub fn parse(s: &str) -> Option<JobKind> {
        JobKind::ALL.into_iter().find(|k| k.as_str() == s)
    }
}

/// Lifecycle: `enqueued → processing → succeeded | failed | canceled`.
/// A crashed `processing` job stays `processing` until another worker takes
/// its lease over; it never goes back to `enqueued`, so a client never sees
/// progress run backwards in the status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Enqueued,
    Processing,
    Succeeded,
    Failed,
    Canceled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Enqueued,
        JobStatus::Processing,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Canceled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Enqueued => "enqueued",
            JobStatus::Processing => "processing",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Canceled => "canceled",
        }
    }

    pub fn parse(s: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|k| k.as_str() == s)
    }

    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Canceled
        )
    }
}

/// Real progress counters, as the runner reports them. `fraction` is
/// derived (generation / max_generations), never reported on its own.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Completed generations (or steps, for kinds without generations).
    pub generation: u64,
    pub max_generations: u64,
    /// Objective evaluations so far.
    pub evaluations: u64,
    /// Best objective value seen so far; `None` before the first one.
    pub best_loss: Option<f64>,
    /// CMA-ES step size, when the method has one.
    pub sigma: Option<f64>,
    /// Wall time spent computing, summed over attempts.
    pub elapsed_ms: u64,
    /// generation / max_generations in [0, 1].
    pub fraction: f64,
}

impl Progress {
    /// A progress record with `fraction` derived from the counters, and
    /// non-finite floats dropped (JSON has no NaN).
    pub fn new(
        generation: u64,
        max_generations: u64,
        evaluations: u64,
        best_loss: Option<f64>,
        sigma: Option<f64>,
        elapsed_ms: u64,
    ) -> Progress {
        let fraction = if max_generations == 0 {
            0.0
        } else {
            (generation as f64 / max_generations as f64).clamp(0.0, 1.0)
        };
        Progress {
            generation,
            max_generations,
            evaluations,
            best_loss: best_loss.filter(|v| v.is_finite()),
            sigma: sigma.filter(|v| v.is_finite()),
            elapsed_ms,
            fraction,
        }
    }
}

/// An RFC 9457 problem object stored with a failed job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobProblem {
    #[serde(rename = "type")]
    pub type_uri: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// Stable machine-readable code, e.g. `deadline_exceeded`.
    pub code: String,
}

impl JobProblem {
    pub fn new(code: &str, title: &str, status: u16, detail: impl Into<String>) -> JobProblem {
        JobProblem {
            type_uri: format!("/problems/{}", code.replace('_', "-")),
            title: title.to_string(),
            status,
            detail: detail.into(),
            code: code.to_string(),
        }
    }
}

/// One job as stored: everything the API shows about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobRecord {
    pub id: String,
    pub kind: JobKind,
    pub status: JobStatus,
    /// Milliseconds since the Unix epoch.
    pub created_ms: i64,
    pub started_ms: Option<i64>,
    pub finished_ms: Option<i64>,
    /// When a finished job and its artefacts are forgotten.
    pub expires_ms: Option<i64>,
    /// Run-time budget in seconds, counted from the first start.
    pub deadline_seconds: u64,
    /// 1 for the first run; +1 each time a worker takes an interrupted job over.
    pub attempt: u32,
    pub cancel_requested: bool,
    pub progress: Option<Progress>,
    /// Increases with every stored progress or status change: the SSE event id.
    pub revision: i64,
    pub error: Option<JobProblem>,
    /// Kind-specific result summary (figures, weights), once finished with output.
    pub result: Option<serde_json::Value>,
    /// Names of the stored artefacts.
    pub artefacts: Vec<String>,
    /// How many times a worker wrote a terminal state: exactly 1 once finished.
    pub completions: u32,
}

/// Errors of the job system. Messages name the field, the limit and the value.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("job {0} not found")]
    NotFound(String),
    #[error("artefact `{name}` of job {id} not found")]
    ArtefactNotFound { id: String, name: String },
    #[error("job {id}: has no result while {status}")]
    NoResult { id: String, status: &'static str },
    #[error("kind: `{0}` is not one of optimize, calibrate, plan")]
    UnknownKind(String),
    #[error("kind: `{0}` jobs are not available in this build")]
    KindUnavailable(&'static str),
    #[error("{field}: {message}")]
    Invalid {
        field: String,
        message: String,
        /// The limit the value broke, in words (`1..=100000`), when there is one.
        limit: Option<String>,
    },
    #[error("queue: {queued} jobs are waiting, the limit is max_queued = {limit}; retry later")]
    QueueFull { queued: u64, limit: u64 },
    #[error("job {id}: cannot delete while {status}; cancel it first")]
    StillRunning { id: String, status: &'static str },
    #[error(
        "Idempotency-Key: key `{key}` was used for another request body (job {job_id}); use a new key"
    )]
    IdempotencyMismatch { key: String, job_id: String },
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("queue: {0}")]
    Queue(String),
    #[error("database url: {0}")]
    BadDatabaseUrl(String),
    #[error("jobs config: {field} = {value}: {message}")]
    Config {
        field: &'static str,
        value: String,
        message: &'static str,
    },
}

impl JobError {
    pub fn invalid(field: impl Into<String>, message: impl std::fmt::Display) -> JobError {
        let field = field.into();
        // The library names `params.points` as `points`.
        let last = field.rsplit('.').next().unwrap_or(&field);
        let message = crate::fields::say_once(&[&field, last], message);
        JobError::Invalid {
            field,
            message,
            limit: None,
        }
    }

    /// [`JobError::invalid`] naming the limit the value broke.
    pub fn out_of_limit(
        field: impl Into<String>,
        limit: impl Into<String>,
        message: impl std::fmt::Display,
    ) -> JobError {
        JobError::invalid(field, message).with_limit(Some(limit.into()))
    }

    /// The same error with `limit` set (an `Invalid` one; others unchanged).
    pub fn with_limit(self, limit: Option<String>) -> JobError {
        match self {
            JobError::Invalid { field, message, .. } => JobError::Invalid {
                field,
                message,
                limit,
            },
            other => other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fraction_is_derived_and_clamped() {
        assert_eq!(Progress::new(10, 40, 0, None, None, 0).fraction, 0.25);
        assert_eq!(Progress::new(50, 40, 0, None, None, 0).fraction, 1.0);
        assert_eq!(Progress::new(3, 0, 0, None, None, 0).fraction, 0.0);
        let p = Progress::new(1, 2, 3, Some(f64::NAN), Some(f64::INFINITY), 0);
        assert_eq!((p.best_loss, p.sigma), (None, None));
    }

    #[test]
    fn names_round_trip() {
        for k in JobKind::ALL {
            assert_eq!(JobKind::parse(k.as_str()), Some(k));
            assert_eq!(
                serde_json::to_value(k).unwrap(),
                serde_json::Value::String(k.as_str().into())
            );
        }
        for s in JobStatus::ALL {
            assert_eq!(JobStatus::parse(s.as_str()), Some(s));
        }
        assert_eq!(JobStatus::parse("running"), None);
        assert!(JobStatus::Canceled.is_terminal() && !JobStatus::Processing.is_terminal());
    }
}
