//! The job store: our own tables beside apalis' queue tables, on SQLite (the
//! embedded default) or PostgreSQL (scale-out), through sqlx 0.9.
//!
//! Tables: `anistitch_jobs` (the API contract: status, progress, lease,
//! cancel flag, idempotency key, result, TTL), `anistitch_job_inputs`
//! (uploaded files), `anistitch_job_checkpoints` (runner state per
//! generation) and `anistitch_job_artefacts` (output files). The name is not
//! plain `jobs`: SQLite identifiers are case-insensitive and apalis-sqlite
//! owns `Jobs`.
//!
//! Every statement is written once with `$n` placeholders, which both
//! drivers accept, and run on whichever pool this is. Ownership of a running
//! job is a lease (`lease_owner`, `lease_until_ms`): every write a worker
//! makes while running is conditional on still holding it, so a worker that
//! lost its job (it stalled, another took over) can never complete it.
//!
//! Not here: the queue (apalis, in `queue`), the run loop (`system`), HTTP.

use super::model::{JobError, JobKind, JobProblem, JobRecord, JobStatus, Progress};
use super::runner::{Artefact, Checkpoint, JobInput};
use sqlx::postgres::PgPoolOptions;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions};
use sqlx::{PgPool, SqlitePool};
use std::str::FromStr;
use std::time::Duration;

/// Run the same statement on whichever pool `$db` is.
macro_rules! on_pool {
    ($db:expr, $p:ident => $body:expr) => {
        match $db {
            JobDb::Sqlite($p) => $body,
            JobDb::Postgres($p) => $body,
        }
    };
}

/// A write transaction. SQLite's is `BEGIN IMMEDIATE`: a deferred one
/// takes the write lock only at its first write, and when another
/// connection wrote in between SQLite answers "database is locked" at
/// once instead of waiting out the busy timeout (a replica's hand-over on
/// shutdown failed so under load, and the job then waited for the
/// stranded-job sweep). PostgreSQL's is a plain `BEGIN`.
pub(crate) trait BeginWrite {
    type Db: sqlx::Database;
    fn begin_write(
        &self,
    ) -> impl Future<Output = Result<sqlx::Transaction<'static, Self::Db>, sqlx::Error>> + Send;
}

impl BeginWrite for SqlitePool {
    type Db = sqlx::Sqlite;
    fn begin_write(
        &self,
    ) -> impl Future<Output = Result<sqlx::Transaction<'static, sqlx::Sqlite>, sqlx::Error>> + Send
    {
        self.begin_with("BEGIN IMMEDIATE")
    }
}

impl BeginWrite for PgPool {
    type Db = sqlx::Postgres;
    fn begin_write(
        &self,
    ) -> impl Future<Output = Result<sqlx::Transaction<'static, sqlx::Postgres>, sqlx::Error>> + Send
    {
        self.begin()
    }
}

/// A database holding the job tables and the queue.
#[derive(Clone, Debug)]
pub enum JobDb {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

const COLS: &str = "id, kind, status, created_ms, started_ms, finished_ms, expires_ms, \
    deadline_seconds, attempt, cancel_requested, progress, revision, error, result, \
    artefacts, completions";

#[derive(sqlx::FromRow)]
struct RawJob {
    id: String,
    kind: String,
    status: String,
    created_ms: i64,
    started_ms: Option<i64>,
    finished_ms: Option<i64>,
    expires_ms: Option<i64>,
    deadline_seconds: i64,
    attempt: i64,
    cancel_requested: i64,
    progress: Option<String>,
    revision: i64,
    error: Option<String>,
    result: Option<String>,
    artefacts: String,
    completions: i64,
}

fn corrupt(what: &str, value: &str) -> JobError {
    JobError::Db(sqlx::Error::Decode(
        format!("stored {what} `{value}` is not valid").into(),
    ))
}

impl RawJob {
    fn into_record(self) -> Result<JobRecord, JobError> {
        let kind = JobKind::parse(&self.kind).ok_or_else(|| corrupt("kind", &self.kind))?;
        let status =
            JobStatus::parse(&self.status).ok_or_else(|| corrupt("status", &self.status))?;
        let progress = match &self.progress {
            Some(p) => {
                Some(serde_json::from_str::<Progress>(p).map_err(|_| corrupt("progress", p))?)
            }
            None => None,
        };
        let error = match &self.error {
            Some(e) => {
                Some(serde_json::from_str::<JobProblem>(e).map_err(|_| corrupt("error", e))?)
            }
            None => None,
        };
        let result = match &self.result {
            Some(r) => Some(serde_json::from_str(r).map_err(|_| corrupt("result", r))?),
            None => None,
        };
        let artefacts = serde_json::from_str(&self.artefacts)
            .map_err(|_| corrupt("artefact list", &self.artefacts))?;
        Ok(JobRecord {
            id: self.id,
            kind,
            status,
            created_ms: self.created_ms,
            started_ms: self.started_ms,
            finished_ms: self.finished_ms,
            expires_ms: self.expires_ms,
            deadline_seconds: self.deadline_seconds.max(0) as u64,
            attempt: self.attempt.clamp(0, u32::MAX as i64) as u32,
            cancel_requested: self.cancel_requested != 0,
            progress,
            revision: self.revision,
            error,
            result,
            artefacts,
            completions: self.completions.clamp(0, u32::MAX as i64) as u32,
        })
    }
}

/// A new job row.
pub struct NewJob<'a> {
    pub id: &'a str,
    pub kind: JobKind,
    pub payload: &'a str,
    pub fingerprint: &'a str,
    pub idempotency_key: Option<&'a str>,
    pub created_ms: i64,
    pub deadline_seconds: u64,
    pub progress: &'a Progress,
    pub files: &'a std::collections::BTreeMap<String, Vec<u8>>,
}

/// The outcome of trying to take a job to run it.
#[derive(Debug)]
pub enum Claim {
    /// This worker now holds the lease.
    Claimed(Box<JobRecord>),
    /// Finished, canceled or deleted: nothing to do.
    Done,
    /// Another worker holds a live lease until this time.
    Leased { until_ms: i64 },
    /// An interrupted job that has used up its attempts.
    Exhausted { attempt: u32 },
}

/// What a lease renewal learned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaseState {
    pub cancel_requested: bool,
}

/// Filters of `GET /v1/jobs`.
#[derive(Debug, Clone, Default)]
pub struct ListFilter {
    pub status: Option<JobStatus>,
    pub kind: Option<JobKind>,
    /// Cursor: only jobs created before this id (ids sort by creation time).
    pub before: Option<String>,
    pub limit: u32,
}

fn schema(blob: &str) -> String {
    format!(
        "CREATE TABLE IF NOT EXISTS anistitch_jobs (
            id TEXT PRIMARY KEY,
            kind TEXT NOT NULL,
            status TEXT NOT NULL,
            payload TEXT NOT NULL,
            fingerprint TEXT NOT NULL,
            idempotency_key TEXT UNIQUE,
            created_ms BIGINT NOT NULL,
            started_ms BIGINT,
            finished_ms BIGINT,
            expires_ms BIGINT,
            deadline_seconds BIGINT NOT NULL,
            -- unused: the deadline is a budget of run time (system::run_claimed);
            -- kept so that databases of earlier builds keep their shape
            deadline_at_ms BIGINT,
            attempt BIGINT NOT NULL DEFAULT 0,
            cancel_requested BIGINT NOT NULL DEFAULT 0,
            lease_owner TEXT,
            lease_until_ms BIGINT,
            progress TEXT,
            revision BIGINT NOT NULL DEFAULT 1,
            error TEXT,
            result TEXT,
            artefacts TEXT NOT NULL DEFAULT '[]',
            completions BIGINT NOT NULL DEFAULT 0
        );
        CREATE INDEX IF NOT EXISTS anistitch_jobs_status ON anistitch_jobs (status, id);
        CREATE INDEX IF NOT EXISTS anistitch_jobs_expires ON anistitch_jobs (expires_ms);
        CREATE TABLE IF NOT EXISTS anistitch_job_inputs (
            job_id TEXT NOT NULL,
            name TEXT NOT NULL,
            bytes {blob} NOT NULL,
            PRIMARY KEY (job_id, name)
        );
        CREATE TABLE IF NOT EXISTS anistitch_job_checkpoints (
            job_id TEXT NOT NULL,
            generation BIGINT NOT NULL,
            state {blob} NOT NULL,
            created_ms BIGINT NOT NULL,
            PRIMARY KEY (job_id, generation)
        );
        CREATE TABLE IF NOT EXISTS anistitch_job_artefacts (
            job_id TEXT NOT NULL,
            name TEXT NOT NULL,
            content_type TEXT NOT NULL,
            bytes {blob} NOT NULL,
            PRIMARY KEY (job_id, name)
        );"
    )
}

/// Checkpoints kept per job: the newest, and one before it in case the
/// newest was being replaced when the process died.
const CHECKPOINTS_KEPT: i64 = 2;

/// A PostgreSQL pool of up to `max` connections at `url`, opened after one
/// plain connection that says why the server cannot be reached: the pool's
/// own first connection retries until its 10 s acquire timeout and then
/// reports only "pool timed out while waiting for an open connection",
/// hiding a refused connection, an unknown host or a wrong password.
pub(crate) async fn postgres_pool(url: &str, max: u32) -> Result<sqlx::PgPool, sqlx::Error> {
    use sqlx::Connection;
    const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
    let probe = tokio::time::timeout(CONNECT_TIMEOUT, sqlx::PgConnection::connect(url))
        .await
        .map_err(|_| {
            sqlx::Error::Io(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                format!("no answer from the database server within {CONNECT_TIMEOUT:?}"),
            ))
        })??;
    let _ = probe.close().await;
    PgPoolOptions::new()
        .max_connections(max)
        .acquire_timeout(CONNECT_TIMEOUT)
        .connect(url)
        .await
}

impl JobDb {
    /// Open `url`: `sqlite://PATH` (created if missing, WAL) or
    /// `postgres://…`.
    pub async fn connect(url: &str) -> Result<JobDb, JobError> {
        if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            let pool = postgres_pool(url, 16).await?;
            Ok(JobDb::Postgres(pool))
        } else if url.starts_with("sqlite:") {
            let opts = SqliteConnectOptions::from_str(url)
                .map_err(|e| JobError::BadDatabaseUrl(format!("{url}: {e}")))?
                .create_if_missing(true)
                .journal_mode(SqliteJournalMode::Wal)
                .busy_timeout(Duration::from_secs(10));
            let pool = SqlitePoolOptions::new()
                .max_connections(8)
                .connect_with(opts)
                .await?;
            Ok(JobDb::Sqlite(pool))
        } else {
            Err(JobError::BadDatabaseUrl(format!(
                "`{url}` is neither sqlite://PATH nor postgres://…"
            )))
        }
    }

    /// Create the queue's tables (apalis migrations) and ours. Idempotent.
    pub async fn migrate(&self) -> Result<(), JobError> {
        match self {
            JobDb::Sqlite(p) => {
                apalis_sqlite::SqliteStorage::setup(p)
                    .await
                    .map_err(|e| JobError::Queue(format!("apalis-sqlite setup: {e}")))?;
                sqlx::raw_sql(sqlx::AssertSqlSafe(schema("BLOB")))
                    .execute(p)
                    .await?;
            }
            JobDb::Postgres(p) => {
                apalis_postgres::PostgresStorage::setup(p)
                    .await
                    .map_err(|e| JobError::Queue(format!("apalis-postgres setup: {e}")))?;
                // Two replicas starting together would race on CREATE TABLE.
                let mut tx = p.begin_write().await?;
                sqlx::query("SELECT pg_advisory_xact_lock(7246150163)")
                    .execute(&mut *tx)
                    .await?;
                sqlx::raw_sql(sqlx::AssertSqlSafe(schema("BYTEA")))
                    .execute(&mut *tx)
                    .await?;
                tx.commit().await?;
            }
        }
        Ok(())
    }

    pub fn backend_name(&self) -> &'static str {
        match self {
            JobDb::Sqlite(_) => "sqlite",
            JobDb::Postgres(_) => "postgres",
        }
    }

    /// Insert the job row and its input files, and push its queue task, in
    /// one transaction: a job is never visible without its task, nor the
    /// other way round. The queue bound is checked in the same transaction,
    /// serialised with every other submission (SQLite: `BEGIN IMMEDIATE`
    /// takes the write lock before the count; PostgreSQL: an advisory
    /// transaction lock), so concurrent submissions never overfill it.
    pub async fn insert_and_enqueue(
        &self,
        job: &NewJob<'_>,
        queue: &str,
        task_args: Vec<u8>,
        max_attempts: u32,
        max_queued: u64,
    ) -> Result<(), JobError> {
        let progress = serde_json::to_string(job.progress).expect("progress serialises");
        let task = new_task(task_args, max_attempts);
        let count = "SELECT COUNT(*) FROM anistitch_jobs WHERE status = 'enqueued'";
        let insert = "INSERT INTO anistitch_jobs (id, kind, status, payload, fingerprint, \
            idempotency_key, created_ms, deadline_seconds, progress) \
            VALUES ($1, $2, 'enqueued', $3, $4, $5, $6, $7, $8)";
        macro_rules! body {
            ($tx:ident) => {{
                let queued: i64 = sqlx::query_scalar(count).fetch_one(&mut *$tx).await?;
                let queued = queued.max(0) as u64;
                if queued >= max_queued {
                    return Err(JobError::QueueFull {
                        queued,
                        limit: max_queued,
                    });
                }
                sqlx::query(insert)
                    .bind(job.id)
                    .bind(job.kind.as_str())
                    .bind(job.payload)
                    .bind(job.fingerprint)
                    .bind(job.idempotency_key)
                    .bind(job.created_ms)
                    .bind(job.deadline_seconds as i64)
                    .bind(&progress)
                    .execute(&mut *$tx)
                    .await?;
                for (name, bytes) in job.files {
                    sqlx::query("INSERT INTO anistitch_job_inputs (job_id, name, bytes) VALUES ($1, $2, $3)")
                        .bind(job.id)
                        .bind(name)
                        .bind(bytes.as_slice())
                        .execute(&mut *$tx)
                        .await?;
                }
                push_task(&mut $tx, queue, task).await?;
                $tx.commit().await?;
            }};
        }
        match self {
            JobDb::Sqlite(p) => {
                let mut tx = p.begin_write().await?;
                body!(tx)
            }
            JobDb::Postgres(p) => {
                let mut tx = p.begin_write().await?;
                sqlx::query("SELECT pg_advisory_xact_lock(7246150164)")
                    .execute(&mut *tx)
                    .await?;
                body!(tx)
            }
        }
        Ok(())
    }

    /// The job id and request fingerprint stored under an idempotency key.
    pub async fn find_idempotency_key(
        &self,
        key: &str,
    ) -> Result<Option<(String, String)>, JobError> {
        let q = "SELECT id, fingerprint FROM anistitch_jobs WHERE idempotency_key = $1";
        Ok(
            on_pool!(self, p => sqlx::query_as::<_, (String, String)>(q).bind(key).fetch_optional(p).await?),
        )
    }

    /// Free an idempotency key held by job `id` (one past its TTL: its
    /// key must not replay a job that answers 404).
    pub async fn release_idempotency_key(&self, key: &str, id: &str) -> Result<(), JobError> {
        let q = "UPDATE anistitch_jobs SET idempotency_key = NULL \
                 WHERE idempotency_key = $1 AND id = $2";
        on_pool!(self, p => { sqlx::query(q).bind(key).bind(id).execute(p).await?; });
        Ok(())
    }

    pub async fn get(&self, id: &str) -> Result<Option<JobRecord>, JobError> {
        let q = format!("SELECT {COLS} FROM anistitch_jobs WHERE id = $1");
        let raw: Option<RawJob> = on_pool!(self, p => sqlx::query_as(sqlx::AssertSqlSafe(q)).bind(id).fetch_optional(p).await?);
        raw.map(RawJob::into_record).transpose()
    }

    /// Newest first; `before` is the cursor. Jobs whose TTL passed before
    /// `now_ms` are left out, swept or not.
    pub async fn list(&self, f: &ListFilter, now_ms: i64) -> Result<Vec<JobRecord>, JobError> {
        let q = format!(
            "SELECT {COLS} FROM anistitch_jobs WHERE ($1 IS NULL OR status = $1) \
             AND ($2 IS NULL OR kind = $2) AND ($3 IS NULL OR id < $3) \
             AND (expires_ms IS NULL OR expires_ms >= $5) ORDER BY id DESC LIMIT $4"
        );
        let status = f.status.map(|s| s.as_str());
        let kind = f.kind.map(|k| k.as_str());
        let raws: Vec<RawJob> = match self {
            JobDb::Sqlite(p) => {
                sqlx::query_as(sqlx::AssertSqlSafe(q))
                    .bind(status)
                    .bind(kind)
                    .bind(f.before.as_deref())
                    .bind(f.limit as i64)
                    .bind(now_ms)
                    .fetch_all(p)
                    .await?
            }
            // Postgres cannot infer the type of a parameter that is only
            // compared with NULL.
            JobDb::Postgres(p) => {
                let q = q
                    .replace("$1 IS NULL", "$1::text IS NULL")
                    .replace("$2 IS NULL", "$2::text IS NULL")
                    .replace("$3 IS NULL", "$3::text IS NULL");
                sqlx::query_as(sqlx::AssertSqlSafe(q))
                    .bind(status)
                    .bind(kind)
                    .bind(f.before.as_deref())
                    .bind(f.limit as i64)
                    .bind(now_ms)
                    .fetch_all(p)
                    .await?
            }
        };
        raws.into_iter().map(RawJob::into_record).collect()
    }

    /// Request cancellation. An enqueued job is canceled at once; a running
    /// one gets its flag set (the worker sees it at its next lease renewal).
    /// Finished jobs are left as they are. Returns the job afterwards.
    pub async fn cancel(
        &self,
        id: &str,
        now_ms: i64,
        ttl_ms: i64,
    ) -> Result<Option<JobRecord>, JobError> {
        let q1 = "UPDATE anistitch_jobs SET status = 'canceled', cancel_requested = 1, \
                  finished_ms = $2, expires_ms = $3, revision = revision + 1, completions = completions + 1 \
                  WHERE id = $1 AND status = 'enqueued'";
        let q2 = "UPDATE anistitch_jobs SET cancel_requested = 1, revision = revision + 1 \
                  WHERE id = $1 AND status = 'processing' AND cancel_requested = 0";
        on_pool!(self, p => {
            sqlx::query(q1).bind(id).bind(now_ms).bind(now_ms + ttl_ms).execute(p).await?;
            sqlx::query(q2).bind(id).execute(p).await?;
        });
        self.get(id).await
    }

    /// Forget a finished job and everything stored with it.
    pub async fn delete(&self, id: &str) -> Result<(), JobError> {
        let q = "DELETE FROM anistitch_jobs WHERE id = $1 \
                 AND status IN ('succeeded', 'failed', 'canceled')";
        let deleted = on_pool!(self, p => {
            let mut tx = p.begin_write().await?;
            let n = sqlx::query(q).bind(id).execute(&mut *tx).await?.rows_affected();
            if n > 0 {
                for table in ["anistitch_job_inputs", "anistitch_job_checkpoints", "anistitch_job_artefacts"] {
                    sqlx::query(sqlx::AssertSqlSafe(format!("DELETE FROM {table} WHERE job_id = $1")))
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                }
            }
            tx.commit().await?;
            n
        });
        if deleted > 0 {
            return Ok(());
        }
        match self.get(id).await? {
            None => Err(JobError::NotFound(id.to_string())),
            Some(j) => Err(JobError::StillRunning {
                id: id.to_string(),
                status: j.status.as_str(),
            }),
        }
    }

    /// Try to take `id` for `owner`: an enqueued job, a processing job
    /// handed over by a worker that shut down cleanly (no owner), or one
    /// whose lease has run out (its worker died). The first run and each
    /// take-over after a death are one attempt; a hand-over is not. A job
    /// whose cancel was requested is taken too (its run only collects the
    /// best result from the checkpoint), with one run beyond the limit so a
    /// cancel that met a crash still ends `canceled` with its result.
    pub async fn claim(
        &self,
        id: &str,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        max_attempts: u32,
    ) -> Result<Claim, JobError> {
        let q = format!(
            "UPDATE anistitch_jobs SET status = 'processing', \
             attempt = attempt + CASE WHEN status = 'processing' AND lease_owner IS NULL THEN 0 ELSE 1 END, \
             lease_owner = $2, lease_until_ms = $3 + $4, started_ms = COALESCE(started_ms, $3), \
             revision = revision + 1 \
             WHERE id = $1 \
             AND (status = 'enqueued' OR (status = 'processing' AND lease_until_ms < $3)) \
             AND (attempt <= $5 OR (status = 'processing' AND lease_owner IS NULL)) \
             RETURNING {COLS}"
        );
        let raw: Option<RawJob> = on_pool!(self, p => sqlx::query_as(sqlx::AssertSqlSafe(q))
            .bind(id).bind(owner).bind(now_ms).bind(lease_ms).bind(max_attempts as i64)
            .fetch_optional(p).await?);
        if let Some(raw) = raw {
            return Ok(Claim::Claimed(Box::new(raw.into_record()?)));
        }
        let q = "SELECT status, lease_until_ms, attempt, cancel_requested FROM anistitch_jobs WHERE id = $1";
        let row: Option<(String, Option<i64>, i64, i64)> =
            on_pool!(self, p => sqlx::query_as(q).bind(id).fetch_optional(p).await?);
        Ok(match row {
            None => Claim::Done,
            Some((status, _, _, _)) if status != "enqueued" && status != "processing" => {
                Claim::Done
            }
            Some((_, Some(until), _, _)) if until >= now_ms => Claim::Leased { until_ms: until },
            Some((_, _, attempt, _)) => Claim::Exhausted {
                attempt: attempt.max(0) as u32,
            },
        })
    }

    /// Hand a running job over on a clean shutdown: drop `owner`'s lease
    /// (no owner, lapsed, so the next worker takes it at once without it
    /// counting as an attempt) and push a fresh queue task, in one
    /// transaction. The delivery that ran it can then be acknowledged, so
    /// a shutdown never spends one of apalis' attempts either. Returns
    /// false when `owner` no longer held the lease.
    #[allow(clippy::too_many_arguments)]
    pub async fn hand_over(
        &self,
        id: &str,
        owner: &str,
        progress: Option<&Progress>,
        now_ms: i64,
        queue: &str,
        task_args: Vec<u8>,
        max_attempts: u32,
    ) -> Result<bool, JobError> {
        let progress = progress.map(|p| serde_json::to_string(p).expect("progress serialises"));
        let task = new_task(task_args, max_attempts);
        let q = "UPDATE anistitch_jobs SET lease_owner = NULL, lease_until_ms = $3, \
                 progress = COALESCE($4, progress), revision = revision + 1 \
                 WHERE id = $1 AND lease_owner = $2 AND status = 'processing'";
        Ok(on_pool!(self, p => {
            let q = if self.backend_name() == "postgres" { q.replace("$4", "$4::text") } else { q.to_string() };
            let mut tx = p.begin_write().await?;
            let n = sqlx::query(sqlx::AssertSqlSafe(q))
                .bind(id).bind(owner).bind(now_ms).bind(progress.as_deref())
                .execute(&mut *tx).await?.rows_affected();
            if n == 0 {
                false
            } else {
                push_task(&mut tx, queue, task).await?;
                tx.commit().await?;
                true
            }
        }))
    }

    /// Give every processing job whose lease lapsed before `before_ms` a
    /// fresh queue task. A job normally gets its re-delivery from apalis
    /// within seconds of its worker's death; one still unowned long after
    /// has lost its task (apalis gave up on it, or it predates the
    /// hand-over), and without this it would stay `processing` forever.
    /// A duplicate task is harmless: the job row decides. Returns how many.
    pub async fn rescue_stranded(
        &self,
        before_ms: i64,
        now_ms: i64,
        queue: &str,
        task_args: impl Fn(&str) -> Vec<u8>,
        max_attempts: u32,
    ) -> Result<u64, JobError> {
        let find = "SELECT id FROM anistitch_jobs WHERE status = 'processing' \
                    AND lease_until_ms < $1 ORDER BY id LIMIT 100";
        // Moving the lapsed lease to now keeps the job claimable and this
        // rescue from repeating before another `before` interval passes.
        let touch = "UPDATE anistitch_jobs SET lease_until_ms = $2 \
                     WHERE id = $1 AND status = 'processing' AND lease_until_ms < $3";
        let ids: Vec<String> =
            on_pool!(self, p => sqlx::query_scalar(find).bind(before_ms).fetch_all(p).await?);
        let mut n = 0;
        for id in ids {
            let task = new_task(task_args(&id), max_attempts);
            let pushed = on_pool!(self, p => {
                let mut tx = p.begin_write().await?;
                let hit = sqlx::query(touch).bind(&id).bind(now_ms).bind(before_ms)
                    .execute(&mut *tx).await?.rows_affected();
                if hit == 0 {
                    false
                } else {
                    push_task(&mut tx, queue, task).await?;
                    tx.commit().await?;
                    true
                }
            });
            n += u64::from(pushed);
        }
        Ok(n)
    }

    /// The latest lease end of any processing job, if there is one: on
    /// start-up, every lease this node did not grant has run out by then,
    /// unless a live worker renewed it (see `JobSystem::start`).
    pub async fn latest_lease_until(&self) -> Result<Option<i64>, JobError> {
        let q = "SELECT MAX(lease_until_ms) FROM anistitch_jobs WHERE status = 'processing'";
        Ok(on_pool!(self, p => sqlx::query_scalar::<_, Option<i64>>(q).fetch_one(p).await?))
    }

    /// Renew `owner`'s lease, storing `progress` when given. `None` when the
    /// lease is lost (another worker took over, or the job was deleted).
    pub async fn renew(
        &self,
        id: &str,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        progress: Option<&Progress>,
    ) -> Result<Option<LeaseState>, JobError> {
        let progress = progress.map(|p| serde_json::to_string(p).expect("progress serialises"));
        let q = "UPDATE anistitch_jobs SET lease_until_ms = $3 + $4, \
                 progress = COALESCE($5, progress), \
                 revision = revision + CASE WHEN $5 IS NULL THEN 0 ELSE 1 END \
                 WHERE id = $1 AND lease_owner = $2 AND status = 'processing' \
                 RETURNING cancel_requested";
        let row: Option<(i64,)> = match self {
            JobDb::Sqlite(p) => {
                sqlx::query_as(q)
                    .bind(id)
                    .bind(owner)
                    .bind(now_ms)
                    .bind(lease_ms)
                    .bind(progress.as_deref())
                    .fetch_optional(p)
                    .await?
            }
            JobDb::Postgres(p) => {
                let q = q.replace("$5", "$5::text");
                sqlx::query_as(sqlx::AssertSqlSafe(q))
                    .bind(id)
                    .bind(owner)
                    .bind(now_ms)
                    .bind(lease_ms)
                    .bind(progress.as_deref())
                    .fetch_optional(p)
                    .await?
            }
        };
        Ok(row.map(|(c,)| LeaseState {
            cancel_requested: c != 0,
        }))
    }

    /// Store a checkpoint if `owner` still holds the lease; keeps the newest
    /// [`CHECKPOINTS_KEPT`]. Returns false when the lease is lost.
    pub async fn save_checkpoint(
        &self,
        id: &str,
        owner: &str,
        cp: &Checkpoint,
        now_ms: i64,
    ) -> Result<bool, JobError> {
        let own = "SELECT 1 FROM anistitch_jobs WHERE id = $1 AND lease_owner = $2 AND status = 'processing'";
        let upsert = "INSERT INTO anistitch_job_checkpoints (job_id, generation, state, created_ms) \
                      VALUES ($1, $2, $3, $4) ON CONFLICT (job_id, generation) \
                      DO UPDATE SET state = excluded.state, created_ms = excluded.created_ms";
        let prune = "DELETE FROM anistitch_job_checkpoints WHERE job_id = $1 AND generation <= $2";
        let generation = cp.generation.min(i64::MAX as u64) as i64;
        Ok(on_pool!(self, p => {
            let mut tx = p.begin_write().await?;
            let owned: Option<i32> = sqlx::query_scalar(own).bind(id).bind(owner).fetch_optional(&mut *tx).await?;
            if owned.is_none() {
                false
            } else {
                sqlx::query(upsert).bind(id).bind(generation).bind(cp.state.as_slice()).bind(now_ms)
                    .execute(&mut *tx).await?;
                sqlx::query(prune).bind(id).bind(generation - CHECKPOINTS_KEPT).execute(&mut *tx).await?;
                tx.commit().await?;
                true
            }
        }))
    }

    pub async fn latest_checkpoint(&self, id: &str) -> Result<Option<Checkpoint>, JobError> {
        let q = "SELECT generation, state FROM anistitch_job_checkpoints WHERE job_id = $1 \
                 ORDER BY generation DESC LIMIT 1";
        let row: Option<(i64, Vec<u8>)> =
            on_pool!(self, p => sqlx::query_as(q).bind(id).fetch_optional(p).await?);
        Ok(row.map(|(g, state)| Checkpoint {
            generation: g.max(0) as u64,
            state,
        }))
    }

    /// The validated input of a job.
    pub async fn input(&self, id: &str) -> Result<JobInput, JobError> {
        let q1 = "SELECT payload FROM anistitch_jobs WHERE id = $1";
        let q2 = "SELECT name, bytes FROM anistitch_job_inputs WHERE job_id = $1";
        let (payload, files): (Option<String>, Vec<(String, Vec<u8>)>) = on_pool!(self, p => (
            sqlx::query_scalar(q1).bind(id).fetch_optional(p).await?,
            sqlx::query_as(q2).bind(id).fetch_all(p).await?,
        ));
        let payload = payload.ok_or_else(|| JobError::NotFound(id.to_string()))?;
        let params = serde_json::from_str(&payload).map_err(|_| corrupt("payload", &payload))?;
        Ok(JobInput {
            params,
            files: files.into_iter().collect(),
        })
    }

    /// Write a terminal state, with its result and artefacts, if `owner`
    /// still holds the lease. Returns false (and writes nothing) otherwise:
    /// that is what keeps a job from completing twice. The stored attempt
    /// is cut to `max_attempts`: the run that only collects an exhausted
    /// job's best result is claimed as one more, but it is not a run of
    /// the job's own, and the problem counts `max_attempts` runs.
    #[allow(clippy::too_many_arguments)]
    pub async fn finish(
        &self,
        id: &str,
        owner: &str,
        status: JobStatus,
        result: Option<&serde_json::Value>,
        error: Option<&JobProblem>,
        artefacts: &[Artefact],
        progress: Option<&Progress>,
        now_ms: i64,
        ttl_ms: i64,
        max_attempts: u32,
    ) -> Result<bool, JobError> {
        let names: Vec<&str> = artefacts.iter().map(|a| a.name.as_str()).collect();
        let names = serde_json::to_string(&names).expect("names serialise");
        let result = result.map(|r| r.to_string());
        let error = error.map(|e| serde_json::to_string(e).expect("problem serialises"));
        let progress = progress.map(|p| serde_json::to_string(p).expect("progress serialises"));
        let upd = "UPDATE anistitch_jobs SET status = $3, result = $4, error = $5, artefacts = $6, \
                   progress = COALESCE($7, progress), finished_ms = $8, expires_ms = $9, \
                   lease_owner = NULL, lease_until_ms = NULL, revision = revision + 1, \
                   completions = completions + 1, \
                   attempt = CASE WHEN attempt > $10 THEN $10 ELSE attempt END \
                   WHERE id = $1 AND lease_owner = $2 AND status = 'processing'";
        let ins = "INSERT INTO anistitch_job_artefacts (job_id, name, content_type, bytes) VALUES ($1, $2, $3, $4)";
        let status = status.as_str();
        Ok(on_pool!(self, p => {
            let upd = if self.backend_name() == "postgres" { upd.replace("$7", "$7::text") } else { upd.to_string() };
            let mut tx = p.begin_write().await?;
            let n = sqlx::query(sqlx::AssertSqlSafe(upd))
                .bind(id).bind(owner).bind(status).bind(result.as_deref()).bind(error.as_deref())
                .bind(&names).bind(progress.as_deref()).bind(now_ms).bind(now_ms + ttl_ms)
                .bind(max_attempts as i64)
                .execute(&mut *tx).await?.rows_affected();
            if n == 0 {
                false
            } else {
                for a in artefacts {
                    sqlx::query(ins).bind(id).bind(&a.name).bind(&a.content_type).bind(a.bytes.as_slice())
                        .execute(&mut *tx).await?;
                }
                sqlx::query("DELETE FROM anistitch_job_checkpoints WHERE job_id = $1")
                    .bind(id).execute(&mut *tx).await?;
                tx.commit().await?;
                true
            }
        }))
    }

    /// Fail an interrupted job that used up its attempts (or end it
    /// `canceled`, without its problem, when a cancel was requested);
    /// conditional on its lease having lapsed so a live worker is never
    /// overruled. The attempt is cut to `max_attempts`, as in `finish`.
    pub async fn fail_exhausted(
        &self,
        id: &str,
        problem: &JobProblem,
        now_ms: i64,
        ttl_ms: i64,
        max_attempts: u32,
    ) -> Result<bool, JobError> {
        let q = "UPDATE anistitch_jobs SET \
                 status = CASE WHEN cancel_requested = 1 THEN 'canceled' ELSE 'failed' END, \
                 error = CASE WHEN cancel_requested = 1 THEN NULL ELSE CAST($2 AS TEXT) END, finished_ms = $3, \
                 expires_ms = $4, lease_owner = NULL, lease_until_ms = NULL, \
                 revision = revision + 1, completions = completions + 1, \
                 attempt = CASE WHEN attempt > $5 THEN $5 ELSE attempt END \
                 WHERE id = $1 AND status = 'processing' AND lease_until_ms < $3";
        let err = serde_json::to_string(problem).expect("problem serialises");
        let n = on_pool!(self, p => sqlx::query(q).bind(id).bind(&err).bind(now_ms).bind(now_ms + ttl_ms)
            .bind(max_attempts as i64)
            .execute(p).await?.rows_affected());
        Ok(n > 0)
    }

    /// A stored artefact: (content type, bytes).
    pub async fn artefact(
        &self,
        id: &str,
        name: &str,
    ) -> Result<Option<(String, Vec<u8>)>, JobError> {
        let q = "SELECT content_type, bytes FROM anistitch_job_artefacts WHERE job_id = $1 AND name = $2";
        Ok(on_pool!(self, p => sqlx::query_as(q).bind(id).bind(name).fetch_optional(p).await?))
    }

    /// Forget finished jobs whose TTL has passed; returns how many.
    pub async fn sweep_expired(&self, now_ms: i64) -> Result<u64, JobError> {
        let q = "SELECT id FROM anistitch_jobs WHERE expires_ms < $1 LIMIT 500";
        let ids: Vec<String> =
            on_pool!(self, p => sqlx::query_scalar(q).bind(now_ms).fetch_all(p).await?);
        let mut n = 0;
        for id in ids {
            match self.delete(&id).await {
                Ok(()) => n += 1,
                Err(JobError::NotFound(_)) | Err(JobError::StillRunning { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(n)
    }
}

/// Push one queue task inside the caller's transaction.
trait PushTask {
    async fn push_one(
        &mut self,
        queue: &str,
        task: apalis::prelude::Task<Vec<u8>>,
    ) -> Result<(), JobError>;
}

impl PushTask for sqlx::Transaction<'_, sqlx::Sqlite> {
    async fn push_one(
        &mut self,
        queue: &str,
        task: apalis::prelude::Task<Vec<u8>>,
    ) -> Result<(), JobError> {
        apalis_sqlite::queries::push_tasks(&mut **self, queue, &[task])
            .await
            .map_err(|e| JobError::Queue(format!("push to apalis-sqlite: {e}")))
    }
}

impl PushTask for sqlx::Transaction<'_, sqlx::Postgres> {
    async fn push_one(
        &mut self,
        queue: &str,
        task: apalis::prelude::Task<Vec<u8>>,
    ) -> Result<(), JobError> {
        apalis_postgres::queries::push_tasks(&mut **self, queue, vec![task])
            .await
            .map_err(|e| JobError::Queue(format!("push to apalis-postgres: {e}")))
    }
}

async fn push_task<T: PushTask>(
    tx: &mut T,
    queue: &str,
    task: apalis::prelude::Task<Vec<u8>>,
) -> Result<(), JobError> {
    tx.push_one(queue, task).await
}

/// A queue task for a job, with apalis' own retry count set to ours.
fn new_task(args: Vec<u8>, max_attempts: u32) -> apalis::prelude::Task<Vec<u8>> {
    apalis::prelude::TaskBuilder::new(args)
        .max_attempts(max_attempts as usize)
        .build()
}
