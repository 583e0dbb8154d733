//! Helpers for the job tests: a counting runner whose checkpoints record
//! which generations ran in which attempt, databases (a temporary SQLite
//! file, or a fresh PostgreSQL database per test), and job systems on their
//! own tokio runtimes so a test can kill one abruptly like `kill -9`.

#![allow(dead_code)]

use anistitch::jobs::{
    Artefact, Checkpoint, JobDb, JobError, JobInput, JobKind, JobRecord, JobRunner, JobSystem,
    JobsConfig, Progress, RunContext, RunFailure, RunOutput, RunTotals, SubmitRequest,
};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Parameters of the counting job.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CountParams {
    pub generations: u64,
    pub ms_per_generation: u64,
}

/// The counting runner's checkpoint: every generation it computed, and the
/// generation each attempt started from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CountState {
    pub history: Vec<u64>,
    pub starts: Vec<u64>,
}

/// Counts generations, sleeping between them, checkpointing each one.
/// `dead`, once raised (`Node::kill`), stops it without another write:
/// a killed process computes nothing more, while a runtime shut down
/// leaves the CPU pool's thread running (and sqlx's SQLite worker threads
/// would still store its checkpoints).
#[derive(Default)]
pub struct CountRunner {
    pub dead: Arc<std::sync::atomic::AtomicBool>,
}

impl JobRunner for CountRunner {
    fn kind(&self) -> JobKind {
        JobKind::Optimize
    }

    fn validate(&self, input: JobInput) -> Result<JobInput, JobError> {
        let p: CountParams = serde_json::from_value(input.params)
            .map_err(|e| JobError::invalid("params", e.to_string()))?;
        if p.generations == 0 || p.generations > 10_000 {
            return Err(JobError::invalid(
                "generations",
                format!("{} is outside 1..=10000", p.generations),
            ));
        }
        Ok(JobInput {
            params: serde_json::to_value(p).unwrap(),
            files: input.files,
        })
    }

    fn planned_generations(&self, input: &JobInput) -> u64 {
        input.params["generations"].as_u64().unwrap_or(0)
    }

    fn run(&self, input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure> {
        let p: CountParams = serde_json::from_value(input.params.clone()).unwrap();
        let mut state: CountState = match &ctx.resume {
            Some(cp) => serde_json::from_slice(&cp.state).unwrap(),
            None => CountState::default(),
        };
        let start = state.history.last().copied().unwrap_or(0);
        state.starts.push(start);
        let t0 = Instant::now();
        for g in start..p.generations {
            if ctx.cancel.load(Ordering::Relaxed) {
                break;
            }
            std::thread::sleep(Duration::from_millis(p.ms_per_generation));
            if self.dead.load(Ordering::Relaxed) {
                return Err(RunFailure::Stopped);
            }
            state.history.push(g + 1);
            (ctx.progress)(Progress::new(
                g + 1,
                p.generations,
                (g + 1) * 10,
                Some(1.0 / (g + 1) as f64),
                Some(0.5),
                t0.elapsed().as_millis() as u64,
            ));
            (ctx.checkpoint)(Checkpoint {
                generation: g + 1,
                state: serde_json::to_vec(&state).unwrap(),
            });
        }
        if state.history.is_empty() {
            return Err(RunFailure::Stopped);
        }
        let history = serde_json::to_vec(&state).unwrap();
        // As the optimize kind's summary: what this run alone knows, which
        // `summarise` replaces with the job's totals.
        let mut result = serde_json::to_value(&state).unwrap();
        result["run"] = serde_json::json!({
            "elapsed_ms": t0.elapsed().as_millis() as u64,
            "cancelled": ctx.cancel.load(Ordering::Relaxed),
        });
        Ok(RunOutput {
            result,
            artefacts: vec![Artefact {
                name: "history.json".into(),
                content_type: "application/json".into(),
                bytes: history,
            }],
        })
    }

    fn summarise(&self, result: &mut serde_json::Value, totals: &RunTotals) {
        result["run"]["elapsed_ms"] = totals.elapsed_ms.into();
        result["run"]["cancelled"] = totals.canceled.into();
    }
}

/// A `plan`-kind runner with no partial result: it runs until told to stop,
/// then has nothing to keep.
pub struct StallRunner;

impl JobRunner for StallRunner {
    fn kind(&self) -> JobKind {
        JobKind::Plan
    }

    fn validate(&self, input: JobInput) -> Result<JobInput, JobError> {
        Ok(input)
    }

    fn planned_generations(&self, _input: &JobInput) -> u64 {
        1
    }

    fn run(&self, _input: &JobInput, ctx: RunContext<'_>) -> Result<RunOutput, RunFailure> {
        while !ctx.cancel.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(10));
        }
        Err(RunFailure::Stopped)
    }
}

/// A fresh PostgreSQL database on 127.0.0.1:5432, dropped with the guard.
pub struct PgDatabase {
    pub url: String,
    name: String,
}

pub const PG_ADMIN: &str = "postgres://postgres@127.0.0.1:5432/test";

impl PgDatabase {
    pub fn new() -> PgDatabase {
        let name = format!("anistitch_t_{}", uuid::Uuid::new_v4().simple());
        rt().block_on(async {
            let pool = sqlx::PgPool::connect(PG_ADMIN)
                .await
                .expect("PostgreSQL on 127.0.0.1:5432");
            sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
                .execute(&pool)
                .await
                .expect("create database");
        });
        PgDatabase {
            url: format!("postgres://postgres@127.0.0.1:5432/{name}"),
            name,
        }
    }
}

impl Drop for PgDatabase {
    fn drop(&mut self) {
        let name = self.name.clone();
        let _ = std::thread::spawn(move || {
            rt().block_on(async {
                if let Ok(pool) = sqlx::PgPool::connect(PG_ADMIN).await {
                    let _ = sqlx::query(sqlx::AssertSqlSafe(format!(
                        "DROP DATABASE IF EXISTS {name} WITH (FORCE)"
                    )))
                    .execute(&pool)
                    .await;
                }
            })
        })
        .join();
    }
}

pub fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// Timings short enough for tests.
pub fn fast_config() -> JobsConfig {
    JobsConfig {
        cpu_threads: 2,
        lease: Duration::from_secs(2),
        heartbeat: Duration::from_secs(1),
        poll_interval: Duration::from_millis(100),
        progress_interval: Duration::from_millis(200),
        ..JobsConfig::default()
    }
}

/// A job system on its own runtime; dropping `rt` (or `kill`) ends it
/// abruptly, the way `kill -9` ends a process.
pub struct Node {
    pub rt: Option<tokio::runtime::Runtime>,
    pub sys: JobSystem,
    /// The workers and sweeper, when started.
    workers: Option<tokio::task::JoinHandle<()>>,
    /// The counting runner's `dead` flag.
    dead: Arc<std::sync::atomic::AtomicBool>,
}

impl Node {
    pub fn start(url: &str, config: JobsConfig, run_workers: bool) -> Node {
        let rt = rt();
        let sys = rt.block_on(async {
            let db = JobDb::connect(url).await.expect("connect");
            db.migrate().await.expect("migrate");
            let count = CountRunner::default();
            let dead = count.dead.clone();
            let runners: Vec<Arc<dyn JobRunner>> = vec![Arc::new(count), Arc::new(StallRunner)];
            let sys = JobSystem::new(db, config, runners).expect("system");
            let workers = run_workers.then(|| sys.start());
            (sys, workers, dead)
        });
        Node {
            rt: Some(rt),
            sys: sys.0,
            workers: sys.1,
            dead: sys.2,
        }
    }

    /// Shut down cleanly, like SIGTERM: running jobs are handed over and
    /// the workers have stopped when this returns.
    pub fn shutdown(&mut self) {
        self.sys.shutdown();
        if let Some(w) = self.workers.take() {
            self.block_on(async {
                tokio::time::timeout(Duration::from_secs(20), w)
                    .await
                    .expect("workers stop within 20 s")
                    .expect("workers task");
            });
        }
    }

    pub fn block_on<F: Future>(&self, f: F) -> F::Output {
        self.rt.as_ref().expect("running").block_on(f)
    }

    pub fn submit(&self, generations: u64, ms: u64) -> JobRecord {
        self.submit_req(count_request(generations, ms))
            .expect("submit")
    }

    pub fn submit_req(&self, req: SubmitRequest) -> Result<JobRecord, JobError> {
        self.block_on(self.sys.submit(req)).map(|s| s.job)
    }

    pub fn get(&self, id: &str) -> Result<JobRecord, JobError> {
        self.block_on(self.sys.get(id))
    }

    /// Poll until `pred` holds; panics with the last state after `timeout`.
    pub fn wait(
        &self,
        id: &str,
        timeout: Duration,
        pred: impl Fn(&JobRecord) -> bool,
    ) -> JobRecord {
        let t0 = Instant::now();
        loop {
            let j = self.get(id).expect("job exists");
            if pred(&j) {
                return j;
            }
            assert!(
                t0.elapsed() < timeout,
                "timed out after {timeout:?} waiting on {j:#?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn wait_terminal(&self, id: &str, timeout: Duration) -> JobRecord {
        self.wait(id, timeout, |j| j.status.is_terminal())
    }

    /// End this node at once: its tasks (workers, heartbeats, lease
    /// renewals) stop without any clean-up.
    pub fn kill(&mut self) {
        self.dead.store(true, Ordering::Relaxed);
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

pub fn count_request(generations: u64, ms: u64) -> SubmitRequest {
    SubmitRequest {
        kind: JobKind::Optimize,
        input: JobInput {
            params: serde_json::json!({"generations": generations, "ms_per_generation": ms}),
            files: Default::default(),
        },
        deadline_seconds: None,
        idempotency_key: None,
    }
}

pub fn sqlite_url(dir: &std::path::Path) -> String {
    format!("sqlite://{}", dir.join("jobs.db").display())
}

/// The counting state stored as a finished job's result.
pub fn state_of(job: &JobRecord) -> CountState {
    serde_json::from_value(job.result.clone().expect("result")).expect("count state")
}

/// The `run` summary of a finished counting job: (elapsed_ms, cancelled),
/// as the job system completed it.
pub fn run_of(job: &JobRecord) -> (u64, bool) {
    let run = &job.result.as_ref().expect("result")["run"];
    (
        run["elapsed_ms"].as_u64().expect("run.elapsed_ms"),
        run["cancelled"].as_bool().expect("run.cancelled"),
    )
}

/// The run time of a job's stored progress.
pub fn elapsed_of(job: &JobRecord) -> u64 {
    job.progress.as_ref().map_or(0, |p| p.elapsed_ms)
}
