//! Delivery of job ids to workers through apalis 1.0: apalis-sqlite on the
//! embedded database, apalis-postgres for replicas sharing PostgreSQL.
//!
//! apalis' defaults do not fit minute-long jobs: orphans are re-enqueued
//! after 30 s × 2 missed heartbeats and tasks get 25 attempts. Here the
//! heartbeat is `JobsConfig::heartbeat` (2 s by default, so a dead worker's
//! jobs are re-delivered about 4–6 s after it died), each task gets
//! `max_attempts`, each process has a unique worker name (apalis#507), and
//! a worker fetches one task at a time so replicas share the load.
//!
//! apalis only delivers: the task payload is the job id; the handler calls
//! [`JobSystem::execute`], which decides everything from the job row.

use super::JobSystem;
use super::db::JobDb;
use apalis::prelude::*;
use std::time::Duration;

/// The apalis task handler: run the job whose id the task carries.
async fn handle(job_id: String, sys: Data<JobSystem>) -> Result<(), BoxDynError> {
    sys.execute(&job_id).await.map_err(|e| {
        tracing::warn!(job = %job_id, error = %e, "delivery will be retried");
        Box::new(e) as BoxDynError
    })
}

/// Run apalis workers until shutdown, restarting one (under a new name)
/// if its backend fails, for example on a lost database connection.
pub(crate) async fn run_workers(sys: JobSystem) {
    let shutdown = sys.shutdown_token();
    let mut generation = 0u32;
    while !shutdown.is_cancelled() {
        let name = if generation == 0 {
            sys.worker_id().to_string()
        } else {
            format!("{}-{generation}", sys.worker_id())
        };
        generation += 1;
        let signal = {
            let shutdown = shutdown.clone();
            async move {
                shutdown.cancelled().await;
                Ok::<(), std::io::Error>(())
            }
        };
        let result = match sys.db().clone() {
            JobDb::Sqlite(pool) => run_sqlite(&sys, pool, &name, signal).await,
            JobDb::Postgres(pool) => run_postgres(&sys, pool, &name, signal).await,
        };
        if let Err(e) = result {
            tracing::error!(worker = %name, error = %e, "job worker stopped; restarting");
        }
        tokio::select! {
            _ = shutdown.cancelled() => {}
            _ = tokio::time::sleep(Duration::from_secs(1)) => {}
        }
    }
}

async fn run_sqlite(
    sys: &JobSystem,
    pool: sqlx::SqlitePool,
    name: &str,
    signal: impl Future<Output = Result<(), std::io::Error>> + Send + 'static,
) -> Result<(), WorkerError> {
    let cfg = sys.config();
    let config = apalis_sqlite::Config::default()
        .queue(&cfg.queue)
        .batch_size(1)
        .heartbeat_interval(cfg.heartbeat)
        .missed_heartbeats(2);
    let backend = apalis_sqlite::SqliteStorage::<String>::new(&pool)
        .with_config(config)
        .poll_with_interval(cfg.poll_interval);
    WorkerBuilder::new(name)
        .backend(backend)
        .concurrency(cfg.claimed_at_once())
        .data(sys.clone())
        .build(handle)
        .run_until(signal)
        .await
}

async fn run_postgres(
    sys: &JobSystem,
    pool: sqlx::PgPool,
    name: &str,
    signal: impl Future<Output = Result<(), std::io::Error>> + Send + 'static,
) -> Result<(), WorkerError> {
    let cfg = sys.config();
    let config = apalis_postgres::Config::default()
        .queue(&cfg.queue)
        .batch_size(1)
        .heartbeat_interval(cfg.heartbeat)
        .missed_heartbeats(2);
    let backend = apalis_postgres::PostgresStorage::<String>::new(&pool)
        .with_config(config)
        .poll_with_interval(cfg.poll_interval);
    WorkerBuilder::new(name)
        .backend(backend)
        .concurrency(cfg.claimed_at_once())
        .data(sys.clone())
        .build(handle)
        .run_until(signal)
        .await
}
