//! The job system: submission with bounds and Idempotency-Key, queries,
//! cancel/delete, and the run loop that executes a claimed job on the
//! bounded CPU pool with lease renewal, progress, cancel, deadline and
//! per-generation checkpoints.
//!
//! This is the façade the HTTP layer and the binary use. It is backend
//! independent: every decision lives in our `anistitch_jobs` row (lease,
//! attempt, cancel flag), while apalis (see `queue`) only delivers job ids
//! to workers and re-delivers those of dead workers. A delivery that finds
//! its job finished, canceled or owned by a live worker does nothing, so
//! duplicate deliveries are harmless and a job completes at most once.
//!
//! Not here: HTTP (the `api::jobs` routes), SQL text (`db`), what a kind
//! computes (`runner` implementations).

use super::db::{Claim, JobDb, ListFilter, NewJob};
use super::model::{JobError, JobKind, JobProblem, JobRecord, JobStatus, Progress};
use super::runner::{
    Artefact, Checkpoint, JobInput, JobRunner, RunContext, RunFailure, RunOutput, RunTotals,
};
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio_util::sync::CancellationToken;

/// The problem of a job whose every run was interrupted.
fn exhausted_problem(runs: u32, max_attempts: u32, kept: &str) -> JobProblem {
    JobProblem::new(
        "interrupted",
        "Job interrupted too often",
        500,
        format!(
            "the job's worker stopped during each of its {runs} runs; the limit is max_attempts = {max_attempts}; {kept}"
        ),
    )
}

/// Bounds and timings of the job system. Every field has a safe default.
#[derive(Debug, Clone, PartialEq)]
pub struct JobsConfig {
    /// Most jobs waiting in `enqueued`; beyond it submission answers 429.
    pub max_queued: u64,
    /// Most jobs running at once in this process; no more are claimed
    /// than `cpu_threads` can run ([`JobsConfig::claimed_at_once`]).
    pub max_concurrent: usize,
    /// Threads of the jobs' CPU pool (separate from the request path).
    pub cpu_threads: usize,
    /// Runs of one job (first run + take-overs after crashes), not apalis' 25.
    pub max_attempts: u32,
    /// Run-time budget when the request names none.
    pub default_deadline: Duration,
    /// Largest budget a request may ask for.
    pub max_deadline: Duration,
    /// How long finished jobs and their artefacts are kept.
    pub ttl: Duration,
    /// A running job's lease; renewed every `lease / 5`. A dead worker's
    /// job can be taken over this long after its last renewal.
    pub lease: Duration,
    /// Progress is stored at most this often (SSE sends at most one event
    /// per stored progress).
    pub progress_interval: Duration,
    /// apalis worker heartbeat; orphans are re-enqueued after two missed.
    pub heartbeat: Duration,
    /// How often an idle worker polls the queue.
    pub poll_interval: Duration,
    /// How often expired jobs are forgotten.
    pub sweep_interval: Duration,
    /// apalis queue name; replicas sharing a database share it.
    pub queue: String,
}

impl Default for JobsConfig {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        JobsConfig {
            max_queued: 64,
            max_concurrent: 2,
            cpu_threads: cores.saturating_sub(1).max(1),
            max_attempts: 3,
            default_deadline: Duration::from_secs(30 * 60),
            max_deadline: Duration::from_secs(6 * 3600),
            ttl: Duration::from_secs(7 * 24 * 3600),
            lease: Duration::from_secs(5),
            progress_interval: Duration::from_secs(1),
            heartbeat: Duration::from_secs(2),
            poll_interval: Duration::from_millis(250),
            sweep_interval: Duration::from_secs(60),
            queue: "anistitch-jobs".to_string(),
        }
    }
}

impl JobsConfig {
    /// Jobs a worker holds at once: `max_concurrent`, but never more than
    /// the CPU pool has threads. A job claimed beyond them would show as
    /// `processing` while it waited in the pool's queue, its deadline
    /// running down before it started (a 4 s plan failed 45 s later,
    /// behind a long optimization, on a 2-core default of one thread);
    /// left `enqueued`, it is taken when a thread is free.
    pub fn claimed_at_once(&self) -> usize {
        self.max_concurrent.min(self.cpu_threads).max(1)
    }

    fn check(&self) -> Result<(), JobError> {
        let bad = |field, value: String, message| {
            Err(JobError::Config {
                field,
                value,
                message,
            })
        };
        if self.max_concurrent == 0 {
            return bad("max_concurrent", "0".into(), "must be at least 1");
        }
        if self.cpu_threads == 0 {
            return bad("cpu_threads", "0".into(), "must be at least 1");
        }
        if self.max_attempts == 0 {
            return bad("max_attempts", "0".into(), "must be at least 1");
        }
        if self.lease < Duration::from_millis(500) {
            return bad(
                "lease",
                format!("{:?}", self.lease),
                "must be at least 500 ms",
            );
        }
        if self.heartbeat < Duration::from_secs(1) {
            return bad(
                "heartbeat",
                format!("{:?}", self.heartbeat),
                "must be at least 1 s (apalis counts whole seconds)",
            );
        }
        if self.default_deadline > self.max_deadline {
            return bad(
                "default_deadline",
                format!("{:?}", self.default_deadline),
                "must not exceed max_deadline",
            );
        }
        Ok(())
    }
}

/// A validated-or-not job request.
#[derive(Debug, Clone)]
pub struct SubmitRequest {
    pub kind: JobKind,
    pub input: JobInput,
    /// Run-time budget in seconds; default and cap from [`JobsConfig`].
    pub deadline_seconds: Option<u64>,
    pub idempotency_key: Option<String>,
}

/// The answer to a submission.
#[derive(Debug, Clone)]
pub struct Submitted {
    pub job: JobRecord,
    /// False when an Idempotency-Key replay returned an existing job.
    pub created: bool,
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    chrono::Utc::now().timestamp_millis()
}

fn ms(d: Duration) -> i64 {
    d.as_millis().min(i64::MAX as u128) as i64
}

/// Why a run was asked to stop.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stop {
    None,
    Canceled,
    Deadline,
    /// Another worker owns the job now, or it was deleted.
    LostLease,
    /// This process is shutting down: hand the job to the next worker.
    Shutdown,
    /// Every attempt was interrupted (`max_attempts`): this last, short
    /// run only collects the best result of the job's checkpoint, and the
    /// job fails with it kept, as a deadline or a cancel keeps it.
    Exhausted,
}

struct Inner {
    db: JobDb,
    config: JobsConfig,
    runners: BTreeMap<JobKind, Arc<dyn JobRunner>>,
    pool: rayon::ThreadPool,
    worker_id: String,
    /// Cancel flags of the jobs running in this process, so a cancel that
    /// arrives here takes effect without waiting for the next renewal.
    local: Mutex<HashMap<String, Arc<AtomicBool>>>,
    shutdown: CancellationToken,
}

/// The job system; cheap to clone.
#[derive(Clone)]
pub struct JobSystem {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for JobSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JobSystem")
            .field("backend", &self.inner.db.backend_name())
            .field("worker_id", &self.inner.worker_id)
            .field("kinds", &self.inner.runners.keys().collect::<Vec<_>>())
            .finish()
    }
}

impl JobSystem {
    /// A job system over `db` (already migrated) running `runners`.
    pub fn new(
        db: JobDb,
        config: JobsConfig,
        runners: Vec<Arc<dyn JobRunner>>,
    ) -> Result<JobSystem, JobError> {
        config.check()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(config.cpu_threads)
            .thread_name(|i| format!("anistitch-jobs-{i}"))
            .build()
            .map_err(|e| JobError::Config {
                field: "cpu_threads",
                value: e.to_string(),
                message: "could not start the pool",
            })?;
        let runners = runners.into_iter().map(|r| (r.kind(), r)).collect();
        Ok(JobSystem {
            inner: Arc::new(Inner {
                db,
                config,
                runners,
                pool,
                worker_id: format!("anistitch-{}", uuid::Uuid::now_v7()),
                local: Mutex::new(HashMap::new()),
                shutdown: CancellationToken::new(),
            }),
        })
    }

    pub fn db(&self) -> &JobDb {
        &self.inner.db
    }

    pub fn config(&self) -> &JobsConfig {
        &self.inner.config
    }

    /// This process's unique worker name (lease owner and apalis worker id).
    pub fn worker_id(&self) -> &str {
        &self.inner.worker_id
    }

    pub fn kinds(&self) -> Vec<JobKind> {
        self.inner.runners.keys().copied().collect()
    }

    fn runner(&self, kind: JobKind) -> Result<&Arc<dyn JobRunner>, JobError> {
        self.inner
            .runners
            .get(&kind)
            .ok_or(JobError::KindUnavailable(kind.as_str()))
    }

    /// Validate, bound and enqueue a job. All client errors surface here,
    /// before anything is stored.
    pub async fn submit(&self, req: SubmitRequest) -> Result<Submitted, JobError> {
        let cfg = &self.inner.config;
        let runner = self.runner(req.kind)?.clone();
        let max_deadline = cfg.max_deadline.as_secs();
        let deadline_limit = || format!("1..={max_deadline} s");
        let deadline = match req.deadline_seconds {
            None => cfg.default_deadline.as_secs(),
            Some(0) => {
                return Err(JobError::out_of_limit(
                    "deadline_seconds",
                    deadline_limit(),
                    "must be at least 1",
                ));
            }
            Some(d) if d > max_deadline => {
                return Err(JobError::out_of_limit(
                    "deadline_seconds",
                    deadline_limit(),
                    format!("{d} is more than the limit of {max_deadline}"),
                ));
            }
            Some(d) => d,
        };
        if let Some(key) = &req.idempotency_key
            && (key.is_empty() || key.len() > 255)
        {
            return Err(JobError::out_of_limit(
                "Idempotency-Key",
                "1..=255 characters",
                format!("must be 1 to 255 characters, got {}", key.len()),
            ));
        }
        let kind = req.kind;
        // Validation may decode images: keep it off the async runtime.
        let input = tokio::task::spawn_blocking(move || runner.validate(req.input))
            .await
            .map_err(|e| JobError::Queue(format!("validation task: {e}")))??;
        let fingerprint = fingerprint(kind, deadline, &input);

        if let Some(key) = &req.idempotency_key
            && let Some(found) = self.replay(key, &fingerprint).await?
        {
            return Ok(found);
        }

        let id = uuid::Uuid::now_v7().simple().to_string();
        let payload = input.params.to_string();
        let progress = Progress::new(
            0,
            self.runner(kind)?.planned_generations(&input),
            0,
            None,
            None,
            0,
        );
        let new = NewJob {
            id: &id,
            kind,
            payload: &payload,
            fingerprint: &fingerprint,
            idempotency_key: req.idempotency_key.as_deref(),
            created_ms: now_ms(),
            deadline_seconds: deadline,
            progress: &progress,
            files: &input.files,
        };
        let args = serde_json::to_vec(&id).expect("a string serialises");
        match self
            .inner
            .db
            .insert_and_enqueue(&new, &cfg.queue, args, cfg.max_attempts, cfg.max_queued)
            .await
        {
            Ok(()) => {}
            // Two requests with one key raced; the loser replays the winner.
            Err(JobError::Db(sqlx::Error::Database(e))) if e.is_unique_violation() => {
                if let Some(key) = &req.idempotency_key
                    && let Some(found) = self.replay(key, &fingerprint).await?
                {
                    return Ok(found);
                }
                return Err(JobError::Db(sqlx::Error::Database(e)));
            }
            Err(e) => return Err(e),
        }
        let job = self
            .inner
            .db
            .get(&id)
            .await?
            .ok_or_else(|| JobError::NotFound(id.clone()))?;
        Ok(Submitted { job, created: true })
    }

    async fn replay(&self, key: &str, fingerprint: &str) -> Result<Option<Submitted>, JobError> {
        let Some((id, stored)) = self.inner.db.find_idempotency_key(key).await? else {
            return Ok(None);
        };
        // A job past its TTL is gone (404) even before the sweep deletes
        // it, and so is its claim on the key: the request makes a new job.
        let job = match self.inner.db.get(&id).await? {
            Some(j) if !expired(&j, now_ms()) => j,
            _ => {
                self.inner.db.release_idempotency_key(key, &id).await?;
                return Ok(None);
            }
        };
        if stored != fingerprint {
            return Err(JobError::IdempotencyMismatch {
                key: key.to_string(),
                job_id: id,
            });
        }
        Ok(Some(Submitted {
            job,
            created: false,
        }))
    }

    /// A job; one whose TTL has passed is gone (`NotFound`) even before
    /// the sweep removes it.
    pub async fn get(&self, id: &str) -> Result<JobRecord, JobError> {
        self.inner
            .db
            .get(&canonical_id(id))
            .await?
            .filter(|j| !expired(j, now_ms()))
            .ok_or_else(|| JobError::NotFound(id.to_string()))
    }

    pub async fn list(&self, filter: &ListFilter) -> Result<Vec<JobRecord>, JobError> {
        self.inner.db.list(filter, now_ms()).await
    }

    /// Idempotent: cancels an enqueued job, flags a running one (it stops
    /// within one renewal, keeping its best result), leaves finished ones.
    pub async fn cancel(&self, id: &str) -> Result<JobRecord, JobError> {
        let now = now_ms();
        let key = canonical_id(id);
        let job = self
            .inner
            .db
            .cancel(&key, now, ms(self.inner.config.ttl))
            .await?
            .filter(|j| !expired(j, now))
            .ok_or_else(|| JobError::NotFound(id.to_string()))?;
        if let Some(flag) = self.inner.local.lock().expect("lock").get(&key) {
            flag.store(true, Ordering::Relaxed);
        }
        Ok(job)
    }

    /// Forget a finished job and its artefacts; 409-style error while it runs.
    pub async fn delete(&self, id: &str) -> Result<(), JobError> {
        // An expired job is already gone for clients: forget it, answer 404.
        let key = canonical_id(id);
        let gone = matches!(self.inner.db.get(&key).await?, Some(j) if expired(&j, now_ms()));
        self.inner.db.delete(&key).await?;
        if gone {
            return Err(JobError::NotFound(id.to_string()));
        }
        Ok(())
    }

    /// A stored artefact of a job: (content type, bytes).
    pub async fn artefact(&self, id: &str, name: &str) -> Result<(String, Vec<u8>), JobError> {
        let missing = || JobError::ArtefactNotFound {
            id: id.to_string(),
            name: name.to_string(),
        };
        // Those of an expired job are gone with it.
        match self.get(id).await {
            Ok(_) => {}
            Err(JobError::NotFound(_)) => return Err(missing()),
            Err(e) => return Err(e),
        }
        self.inner
            .db
            .artefact(&canonical_id(id), name)
            .await?
            .ok_or_else(missing)
    }

    /// Start the workers (apalis) and the TTL sweeper on the current tokio
    /// runtime. They stop when [`JobSystem::shutdown`] is called; running
    /// jobs then hand over to the next worker from their last checkpoint.
    pub fn start(&self) -> tokio::task::JoinHandle<()> {
        let sys = self.clone();
        let sweeper = self.clone();
        let restarted = self.clone();
        tokio::spawn(async move { restarted.rescue_after_start().await });
        tokio::spawn(async move {
            let shutdown = sweeper.inner.shutdown.clone();
            loop {
                match sweeper.inner.db.sweep_expired(now_ms()).await {
                    Ok(n) if n > 0 => tracing::info!(forgotten = n, "expired jobs removed"),
                    Ok(_) => {}
                    Err(e) => tracing::warn!(error = %e, "TTL sweep failed"),
                }
                match sweeper.rescue_stranded().await {
                    Ok(n) if n > 0 => tracing::warn!(jobs = n, "stranded jobs re-enqueued"),
                    Ok(_) => {}
                    Err(e) => tracing::warn!(error = %e, "stranded-job rescue failed"),
                }
                tokio::select! {
                    _ = shutdown.cancelled() => break,
                    _ = tokio::time::sleep(sweeper.inner.config.sweep_interval) => {}
                }
            }
        });
        tokio::spawn(async move { super::queue::run_workers(sys).await })
    }

    /// The first rescue, due as soon as every lease granted before this
    /// node started has run out. A server killed (`kill -9`) and restarted
    /// alone gets no re-delivery of its jobs from apalis, and they waited
    /// for the next sweep with their progress frozen (85 s); a job whose
    /// worker is alive elsewhere has its lease renewed by then and is left
    /// to it. A task that apalis delivers as well is a harmless duplicate.
    async fn rescue_after_start(&self) {
        let cfg = &self.inner.config;
        let shutdown = self.inner.shutdown.clone();
        let until = match self.inner.db.latest_lease_until().await {
            Ok(Some(until)) => until,
            Ok(None) => return,
            Err(e) => {
                tracing::warn!(error = %e, "stranded-job rescue failed");
                return;
            }
        };
        // A live worker renews every `lease / 5`: one late by as much is
        // still alive, and its job is not taken from it.
        let grace = ms(cfg.lease / 5);
        let wait = (until - now_ms()).clamp(0, ms(cfg.lease)) + grace + 50;
        tokio::select! {
            _ = shutdown.cancelled() => return,
            _ = tokio::time::sleep(Duration::from_millis(wait as u64)) => {}
        }
        let now = now_ms();
        match self.rescue_lapsed_before(now - grace, now).await {
            Ok(n) if n > 0 => {
                tracing::warn!(jobs = n, "jobs of a dead worker re-enqueued at start-up")
            }
            Ok(_) => {}
            Err(e) => tracing::warn!(error = %e, "stranded-job rescue failed"),
        }
    }

    /// Re-enqueue processing jobs whose lease lapsed long ago: long past
    /// the 4–6 s in which apalis re-delivers a dead worker's job, so their
    /// queue task is gone and nothing else would ever run or end them.
    async fn rescue_stranded(&self) -> Result<u64, JobError> {
        let cfg = &self.inner.config;
        let now = now_ms();
        let stranded = ms(cfg.lease * 5 + cfg.heartbeat * 5);
        self.rescue_lapsed_before(now - stranded, now).await
    }

    /// Give every processing job whose lease ended before `before_ms` a
    /// fresh queue task.
    async fn rescue_lapsed_before(&self, before_ms: i64, now: i64) -> Result<u64, JobError> {
        let cfg = &self.inner.config;
        self.inner
            .db
            .rescue_stranded(
                before_ms,
                now,
                &cfg.queue,
                |id| serde_json::to_vec(id).expect("a string serialises"),
                cfg.max_attempts,
            )
            .await
    }

    /// Stop taking jobs; running ones stop at their next check and are
    /// released for another worker.
    pub fn shutdown(&self) {
        self.inner.shutdown.cancel();
        for flag in self.inner.local.lock().expect("lock").values() {
            flag.store(true, Ordering::Relaxed);
        }
    }

    pub(crate) fn shutdown_token(&self) -> CancellationToken {
        self.inner.shutdown.clone()
    }

    /// Execute one delivery of job `id`. `Ok` means the queue may forget
    /// the delivery (done, or someone else has it); `Err` asks for a
    /// re-delivery.
    pub async fn execute(&self, id: &str) -> Result<(), JobError> {
        let cfg = &self.inner.config;
        let owner = self.inner.worker_id.clone();
        let mut waited = Duration::ZERO;
        let job = loop {
            // Running here already: this delivery is a duplicate (a task
            // re-enqueued from an earlier worker). Under load a renewal
            // can come late and let the lease lapse; taking the job over
            // from ourselves would spend an attempt and run it twice.
            if self.inner.local.lock().expect("lock").contains_key(id) {
                return Ok(());
            }
            let now = now_ms();
            match self
                .inner
                .db
                .claim(id, &owner, now, ms(cfg.lease), cfg.max_attempts)
                .await?
            {
                Claim::Claimed(job) => break *job,
                Claim::Done => return Ok(()),
                Claim::Exhausted { attempt } => {
                    // Even the collecting run was interrupted.
                    let p = exhausted_problem(
                        attempt.min(cfg.max_attempts),
                        cfg.max_attempts,
                        "no result could be collected",
                    );
                    self.inner
                        .db
                        .fail_exhausted(id, &p, now, ms(cfg.ttl), cfg.max_attempts)
                        .await?;
                    return Ok(());
                }
                Claim::Leased { until_ms } => {
                    // A dead worker's lease runs out soon after the queue
                    // re-delivers its job; a live worker keeps renewing it,
                    // and then this delivery is a duplicate.
                    if waited > cfg.lease * 3 {
                        return Ok(());
                    }
                    let wait =
                        Duration::from_millis((until_ms - now).clamp(0, ms(cfg.lease)) as u64 + 50);
                    tokio::select! {
                        _ = tokio::time::sleep(wait) => {}
                        _ = self.inner.shutdown.cancelled() => return Err(JobError::Queue("shutting down".into())),
                    }
                    waited += wait;
                }
            }
        };
        self.run_claimed(job).await
    }

    async fn run_claimed(&self, job: JobRecord) -> Result<(), JobError> {
        let cfg = &self.inner.config;
        let db = &self.inner.db;
        let id = job.id.clone();
        let owner = self.inner.worker_id.clone();
        let runner = self.runner(job.kind)?.clone();
        let input = db.input(&id).await?;
        let resume = db.latest_checkpoint(&id).await?;
        let base_elapsed = job.progress.as_ref().map_or(0, |p| p.elapsed_ms);
        // The deadline is a budget of run time (`default_deadline`): what
        // the earlier runs ran (their last stored progress) plus this run.
        // Time with no live worker — its worker dead and the take-over not
        // yet due, or every thread busy — is not the job's, so a job taken
        // over late still gets the rest of its budget.
        let run_started = Instant::now();
        let budget_ms = job.deadline_seconds.saturating_mul(1000);
        tracing::info!(job = %id, attempt = job.attempt, resume = ?resume.as_ref().map(|c| c.generation), "job started");

        // A cancel requested while no worker held the job (its worker died
        // first): the run only collects the best result from the checkpoint.
        // Past its last attempt (the claim grants one more run for this):
        // collect, do not continue.
        let salvage = job.attempt > cfg.max_attempts;
        let cancel = Arc::new(AtomicBool::new(job.cancel_requested || salvage));
        self.inner
            .local
            .lock()
            .expect("lock")
            .insert(id.clone(), cancel.clone());
        let latest: Arc<Mutex<Option<Progress>>> = Arc::new(Mutex::new(None));
        let lost = Arc::new(AtomicBool::new(false));
        let (tx, mut rx) = tokio::sync::oneshot::channel();
        {
            let handle = tokio::runtime::Handle::current();
            let db = db.clone();
            let id = id.clone();
            let owner = owner.clone();
            let cancel = cancel.clone();
            let latest = latest.clone();
            let lost = lost.clone();
            let runner = runner.clone();
            self.inner.pool.spawn(move || {
                let progress = |mut p: Progress| {
                    p.elapsed_ms += base_elapsed;
                    *latest.lock().expect("lock") = Some(p);
                };
                let checkpoint = |cp: Checkpoint| {
                    // This thread is not a runtime thread, so blocking on
                    // the write is allowed; the run continues once durable.
                    match handle.block_on(db.save_checkpoint(&id, &owner, &cp, now_ms())) {
                        Ok(true) => {}
                        Ok(false) => {
                            lost.store(true, Ordering::Relaxed);
                            cancel.store(true, Ordering::Relaxed);
                        }
                        Err(e) => tracing::warn!(job = %id, error = %e, "checkpoint not stored"),
                    }
                };
                let ctx = RunContext {
                    cancel: &cancel,
                    resume,
                    progress: &progress,
                    checkpoint: &checkpoint,
                };
                let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    runner.run(&input, ctx)
                }));
                let _ = tx.send(out);
            });
        }

        // The run time so far (earlier runs' and this one's), and the last
        // progress with it: the runner's, or the stored one when it has
        // reported none yet.
        let with_run_time = || {
            let ran_ms = base_elapsed.saturating_add(run_started.elapsed().as_millis() as u64);
            let progress = latest
                .lock()
                .expect("lock")
                .clone()
                .or_else(|| job.progress.clone())
                .map(|mut p| {
                    p.elapsed_ms = p.elapsed_ms.max(ran_ms);
                    p
                });
            (ran_ms, progress)
        };
        let mut stop = if job.cancel_requested {
            Stop::Canceled
        } else if salvage {
            Stop::Exhausted
        } else {
            Stop::None
        };
        let mut last_written: Option<Progress> = None;
        let mut last_write = Instant::now() - cfg.progress_interval;
        let mut tick = tokio::time::interval(cfg.lease / 5);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let outcome = loop {
            tokio::select! {
                out = &mut rx => break out,
                _ = tick.tick() => {}
                _ = self.inner.shutdown.cancelled(), if stop == Stop::None => {
                    stop = Stop::Shutdown;
                    cancel.store(true, Ordering::Relaxed);
                    continue;
                }
            }
            // The run's time counts whether or not the runner reported
            // lately (a plan reports only at its start and end): a run
            // killed in between must still have spent its share of the
            // deadline's budget.
            let (ran_ms, current) = with_run_time();
            let write = current.is_some()
                && current != last_written
                && last_write.elapsed() >= cfg.progress_interval;
            let now = now_ms();
            let renewal = db
                .renew(
                    &id,
                    &owner,
                    now,
                    ms(cfg.lease),
                    if write { current.as_ref() } else { None },
                )
                .await;
            match renewal {
                Ok(Some(state)) => {
                    if write {
                        last_written = current;
                        last_write = Instant::now();
                    }
                    if stop == Stop::None && state.cancel_requested {
                        stop = Stop::Canceled;
                        cancel.store(true, Ordering::Relaxed);
                    }
                    if stop == Stop::None && ran_ms >= budget_ms {
                        stop = Stop::Deadline;
                        cancel.store(true, Ordering::Relaxed);
                    }
                }
                Ok(None) => {
                    stop = Stop::LostLease;
                    cancel.store(true, Ordering::Relaxed);
                }
                Err(e) => tracing::warn!(job = %id, error = %e, "lease renewal failed"),
            }
            if lost.load(Ordering::Relaxed) {
                stop = Stop::LostLease;
            }
        };
        self.inner.local.lock().expect("lock").remove(&id);
        if lost.load(Ordering::Relaxed) {
            stop = Stop::LostLease;
        }
        // A cancel that reached this process directly set the flag without
        // the renewal seeing it: ask the row.
        if stop == Stop::None && cancel.load(Ordering::Relaxed) {
            stop = match db.get(&id).await? {
                Some(j) if j.cancel_requested => Stop::Canceled,
                Some(_) => Stop::Shutdown,
                None => Stop::LostLease,
            };
        }
        let (ran_ms, progress) = with_run_time();
        let outcome = match outcome {
            Ok(Ok(r)) => r,
            Ok(Err(panic)) => {
                let msg = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".into());
                tracing::error!(job = %id, panic = %msg, "runner panicked");
                Err(RunFailure::Failed(format!("internal error: {msg}")))
            }
            Err(_) => Err(RunFailure::Failed("internal error: runner vanished".into())),
        };
        let (status, output, problem) = match (stop, outcome) {
            (Stop::LostLease, _) => {
                tracing::warn!(job = %id, "lease lost; another worker owns the job");
                return Ok(());
            }
            (Stop::Shutdown, _) => {
                // Hand it to the next worker with a task of its own, which
                // takes it at once from the last checkpoint; this delivery
                // is done. Were it answered with an error instead, apalis
                // would count an attempt, and once they ran out nothing
                // would deliver the job again.
                let args = serde_json::to_vec(&id).expect("a string serialises");
                let handed = db
                    .hand_over(
                        &id,
                        &owner,
                        progress.as_ref(),
                        now_ms(),
                        &cfg.queue,
                        args,
                        cfg.max_attempts,
                    )
                    .await?;
                tracing::info!(job = %id, handed, "shutdown: job handed over to the next worker");
                return Ok(());
            }
            (Stop::Exhausted, out) => {
                let out = out.ok();
                let kept = if out.is_some() {
                    "the best result of its last checkpoint is kept"
                } else {
                    "it had no result yet"
                };
                (
                    JobStatus::Failed,
                    out,
                    Some(exhausted_problem(job.attempt - 1, cfg.max_attempts, kept)),
                )
            }
            (Stop::None, Ok(out)) => (JobStatus::Succeeded, Some(out), None),
            (Stop::Canceled, out) => (JobStatus::Canceled, out.ok(), None),
            (Stop::Deadline, out) => {
                // A plan has no partial result: say so rather than promise one.
                let kept = if out.is_ok() {
                    "its best result so far is kept"
                } else {
                    "it had no result yet"
                };
                (
                    JobStatus::Failed,
                    out.ok(),
                    Some(JobProblem::new(
                        "deadline_exceeded",
                        "Deadline exceeded",
                        504,
                        format!(
                            "the job ran longer than deadline_seconds = {}; {kept}",
                            job.deadline_seconds
                        ),
                    )),
                )
            }
            (Stop::None, Err(RunFailure::Stopped)) => (
                JobStatus::Failed,
                None,
                Some(JobProblem::new(
                    "run_failed",
                    "Job failed",
                    500,
                    "the runner stopped without a result",
                )),
            ),
            (Stop::None, Err(RunFailure::Failed(msg))) => (
                JobStatus::Failed,
                None,
                Some(JobProblem::new("run_failed", "Job failed", 422, msg)),
            ),
        };
        let RunOutput {
            mut result,
            artefacts,
        } = output.unwrap_or_default();
        // The summary states the job's history, not only this run's: the
        // time of every run, and whether a client canceled it (the run's
        // cancel flag is raised by every kind of stop).
        let totals = RunTotals {
            elapsed_ms: progress.as_ref().map_or(ran_ms, |p| p.elapsed_ms),
            canceled: status == JobStatus::Canceled,
        };
        if !result.is_null() {
            runner.summarise(&mut result, &totals);
        }
        let result = (!result.is_null()).then_some(result);
        let artefacts: Vec<Artefact> = artefacts;
        let written = db
            .finish(
                &id,
                &owner,
                status,
                result.as_ref(),
                problem.as_ref(),
                &artefacts,
                progress.as_ref(),
                now_ms(),
                ms(cfg.ttl),
                cfg.max_attempts,
            )
            .await?;
        if written {
            tracing::info!(job = %id, status = status.as_str(), "job finished");
        } else {
            tracing::warn!(job = %id, "job finished here but another worker owns it; result dropped");
        }
        Ok(())
    }
}

/// Past its TTL: gone for clients, whether or not the sweep has run.
fn expired(job: &JobRecord, now_ms: i64) -> bool {
    job.expires_ms.is_some_and(|t| t < now_ms)
}

/// A stable fingerprint of a normalised request, for Idempotency-Key.
fn fingerprint(kind: JobKind, deadline: u64, input: &JobInput) -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(kind.as_str().as_bytes());
    h.update(deadline.to_le_bytes());
    h.update(canonical_json(&input.params).as_bytes());
    for (name, bytes) in &input.files {
        h.update((name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// JSON with object keys sorted, whatever serde_json's map order is.
fn canonical_json(v: &serde_json::Value) -> String {
    use serde_json::Value;
    match v {
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            let parts: Vec<String> = keys
                .iter()
                .map(|k| format!("{}:{}", Value::String((*k).clone()), canonical_json(&m[*k])))
                .collect();
            format!("{{{}}}", parts.join(","))
        }
        Value::Array(a) => format!(
            "[{}]",
            a.iter().map(canonical_json).collect::<Vec<_>>().join(",")
        ),
        other => other.to_string(),
    }
}

/// The stored form of a job id: ids are UUIDs kept in their simple
/// (unhyphenated) form, and a client may well send the hyphenated one it
/// knows from plans; anything that is not a UUID is left as it is (and
/// found nowhere).
fn canonical_id(id: &str) -> String {
    uuid::Uuid::try_parse(id).map_or_else(|_| id.to_string(), |u| u.simple().to_string())
}
