//! Persistence of plans and their artefacts (rendered representations and
//! the input maps), so that a plan's URLs stay valid across restarts.
//!
//! The default backend is an embedded SQLite file in the data directory
//! (sqlx, WAL, one process); with `--database postgres://…` the same tables
//! live in PostgreSQL, so that several replicas share one store (the jobs
//! use the same database). Every statement is written once, in the SQL both
//! speak (`$n` parameters, `ON CONFLICT`, `CAST`), and run on whichever pool
//! the store holds.
//! Retention: every plan expires after a TTL, and when the stored bytes
//! exceed a cap the oldest plans are deleted first.
//!
//! Not a cache policy and not a schema of plans: it keeps an opaque JSON
//! resource and named byte artefacts per id; `plans` decides what they mean.

use super::config::Retention;
use crate::jobs::db::BeginWrite;
use chrono::{DateTime, TimeZone, Utc};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{PgPool, Row, SqlitePool};
use std::path::Path;
use std::time::Duration;
use uuid::Uuid;

/// Why the store failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("cannot create data directory {path}: {source}")]
    DataDir {
        path: String,
        source: std::io::Error,
    },
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("`{url}` is neither a postgres:// URL nor empty (the embedded SQLite file)")]
    BadUrl { url: String },
    #[error("plan of {size} bytes exceeds the store cap of {cap} bytes")]
    TooLarge { size: u64, cap: u64 },
}

/// One stored byte representation.
#[derive(Debug, Clone, PartialEq)]
pub struct Artefact {
    pub name: String,
    pub media_type: String,
    pub etag: String,
    pub body: Vec<u8>,
}

/// A stored plan.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredPlan {
    pub id: Uuid,
    pub created_at: DateTime<Utc>,
    pub expires_at: DateTime<Utc>,
    /// The resource document, JSON.
    pub resource: Vec<u8>,
}

/// What a sweep removed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Swept {
    pub expired: u64,
    pub evicted: u64,
}

/// The database behind the store.
#[derive(Clone, Debug)]
pub enum Backend {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Run the same statements on whichever pool `$b` is.
macro_rules! on_pool {
    ($b:expr, $p:ident => $body:expr) => {
        match $b {
            Backend::Sqlite($p) => $body,
            Backend::Postgres($p) => $body,
        }
    };
}

/// The store. Cheap to clone.
#[derive(Clone, Debug)]
pub struct Store {
    backend: Backend,
    retention: Retention,
}

/// The plan tables, in the dialect of the backend: `blob` and `int` are
/// SQLite's `BLOB`/`INTEGER` or PostgreSQL's `BYTEA`/`BIGINT`.
fn schema(blob: &str, int: &str) -> [String; 4] {
    [
        format!(
            "CREATE TABLE IF NOT EXISTS plans (
                id TEXT PRIMARY KEY NOT NULL,
                created_at {int} NOT NULL,
                expires_at {int} NOT NULL,
                resource {blob} NOT NULL,
                size_bytes {int} NOT NULL
            )"
        ),
        "CREATE INDEX IF NOT EXISTS plans_created ON plans (created_at)".to_string(),
        "CREATE INDEX IF NOT EXISTS plans_expires ON plans (expires_at)".to_string(),
        format!(
            "CREATE TABLE IF NOT EXISTS plan_artefacts (
                plan_id TEXT NOT NULL REFERENCES plans (id) ON DELETE CASCADE,
                name TEXT NOT NULL,
                media_type TEXT NOT NULL,
                etag TEXT NOT NULL,
                body {blob} NOT NULL,
                PRIMARY KEY (plan_id, name)
            )"
        ),
    ]
}

fn millis(t: DateTime<Utc>) -> i64 {
    t.timestamp_millis()
}

fn from_millis(ms: i64) -> DateTime<Utc> {
    Utc.timestamp_millis_opt(ms).single().unwrap_or_default()
}

impl Store {
    /// The store on `database` (`postgres://…`), or the embedded SQLite
    /// file in `data_dir` when None.
    pub async fn open(
        database: Option<&str>,
        data_dir: &Path,
        retention: Retention,
    ) -> Result<Self, StoreError> {
        match database {
            None => Self::open_sqlite(data_dir, retention).await,
            Some(url) if url.starts_with("postgres://") || url.starts_with("postgresql://") => {
                Self::open_postgres(url, retention).await
            }
            // A sqlite:// URL is the jobs' business; plans stay in the data dir.
            Some(url) if url.starts_with("sqlite:") => Self::open_sqlite(data_dir, retention).await,
            Some(url) => Err(StoreError::BadUrl {
                url: url.to_string(),
            }),
        }
    }

    /// Open (creating when missing) `anistitch.sqlite` in `data_dir`.
    pub async fn open_sqlite(data_dir: &Path, retention: Retention) -> Result<Self, StoreError> {
        std::fs::create_dir_all(data_dir).map_err(|source| StoreError::DataDir {
            path: data_dir.display().to_string(),
            source,
        })?;
        let opts = SqliteConnectOptions::new()
            .filename(data_dir.join("anistitch.sqlite"))
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(5));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(opts)
            .await?;
        for stmt in schema("BLOB", "INTEGER") {
            // Our own constant text, not input.
            sqlx::query(sqlx::AssertSqlSafe(stmt))
                .execute(&pool)
                .await?;
        }
        Ok(Store {
            backend: Backend::Sqlite(pool),
            retention,
        })
    }

    /// The plan tables in PostgreSQL at `url`, shared by every replica.
    pub async fn open_postgres(url: &str, retention: Retention) -> Result<Self, StoreError> {
        let pool = crate::jobs::db::postgres_pool(url, 8).await?;
        // Replicas starting together race on CREATE IF NOT EXISTS (it is
        // not atomic in PostgreSQL): serialise them on an advisory lock.
        let mut tx = pool.begin().await?;
        sqlx::query("SELECT pg_advisory_xact_lock(7318001)")
            .execute(&mut *tx)
            .await?;
        for stmt in schema("BYTEA", "BIGINT") {
            sqlx::query(sqlx::AssertSqlSafe(stmt))
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(Store {
            backend: Backend::Postgres(pool),
            retention,
        })
    }

    /// The pool, for modules that keep their own tables in the same file.
    pub fn backend(&self) -> &Backend {
        &self.backend
    }

    pub fn retention(&self) -> &Retention {
        &self.retention
    }

    /// Is the database answering?
    pub async fn ping(&self) -> Result<(), StoreError> {
        on_pool!(&self.backend, p => {
            sqlx::query("SELECT 1").execute(p).await?;
        });
        Ok(())
    }

    /// Store a new plan with its first artefacts, then enforce the size cap.
    pub async fn insert_plan(
        &self,
        id: Uuid,
        resource: Vec<u8>,
        artefacts: Vec<Artefact>,
        now: DateTime<Utc>,
    ) -> Result<StoredPlan, StoreError> {
        let size =
            resource.len() as u64 + artefacts.iter().map(|a| a.body.len() as u64).sum::<u64>();
        if size > self.retention.max_bytes {
            return Err(StoreError::TooLarge {
                size,
                cap: self.retention.max_bytes,
            });
        }
        let ttl = chrono::Duration::from_std(self.retention.ttl).unwrap_or(chrono::Duration::MAX);
        let expires = now
            .checked_add_signed(ttl)
            .unwrap_or(DateTime::<Utc>::MAX_UTC);
        on_pool!(&self.backend, p => {
            let mut tx = p.begin_write().await?;
            sqlx::query(
                "INSERT INTO plans (id, created_at, expires_at, resource, size_bytes)
                 VALUES ($1, $2, $3, $4, $5)",
            )
            .bind(id.to_string())
            .bind(millis(now))
            .bind(millis(expires))
            .bind(resource.clone())
            .bind(size as i64)
            .execute(&mut *tx)
            .await?;
            for a in artefacts {
                sqlx::query(
                    "INSERT INTO plan_artefacts (plan_id, name, media_type, etag, body)
                     VALUES ($1, $2, $3, $4, $5)",
                )
                .bind(id.to_string())
                .bind(a.name)
                .bind(a.media_type)
                .bind(a.etag)
                .bind(a.body)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
        });
        self.enforce_cap(Some(id)).await?;
        Ok(StoredPlan {
            id,
            created_at: from_millis(millis(now)),
            expires_at: from_millis(millis(expires)),
            resource,
        })
    }

    /// A plan that exists and has not expired.
    pub async fn get_plan(
        &self,
        id: Uuid,
        now: DateTime<Utc>,
    ) -> Result<Option<StoredPlan>, StoreError> {
        on_pool!(&self.backend, p => {
            let row = sqlx::query(
                "SELECT created_at, expires_at, resource FROM plans
                 WHERE id = $1 AND expires_at > $2",
            )
            .bind(id.to_string())
            .bind(millis(now))
            .fetch_optional(p)
            .await?;
            Ok(row.map(|r| StoredPlan {
                id,
                created_at: from_millis(r.get(0)),
                expires_at: from_millis(r.get(1)),
                resource: r.get(2),
            }))
        })
    }

    /// A stored artefact of a live plan.
    pub async fn get_artefact(
        &self,
        id: Uuid,
        name: &str,
        now: DateTime<Utc>,
    ) -> Result<Option<Artefact>, StoreError> {
        on_pool!(&self.backend, p => {
            let row = sqlx::query(
                "SELECT a.media_type, a.etag, a.body FROM plan_artefacts a
                 JOIN plans p ON p.id = a.plan_id
                 WHERE a.plan_id = $1 AND a.name = $2 AND p.expires_at > $3",
            )
            .bind(id.to_string())
            .bind(name.to_string())
            .bind(millis(now))
            .fetch_optional(p)
            .await?;
            Ok(row.map(|r| Artefact {
                name: name.to_string(),
                media_type: r.get(0),
                etag: r.get(1),
                body: r.get(2),
            }))
        })
    }

    /// Add (or replace) an artefact of an existing plan, e.g. a
    /// representation rendered on first request. Returns false when the
    /// plan is gone.
    pub async fn put_artefact(&self, id: Uuid, a: Artefact) -> Result<bool, StoreError> {
        let added = a.body.len() as i64;
        let stored = on_pool!(&self.backend, p => {
            let mut tx = p.begin_write().await?;
            let old: Option<i64> = sqlx::query_scalar(
                "SELECT CAST(length(body) AS BIGINT) FROM plan_artefacts
                 WHERE plan_id = $1 AND name = $2",
            )
            .bind(id.to_string())
            .bind(a.name.clone())
            .fetch_optional(&mut *tx)
            .await?;
            let updated = sqlx::query("UPDATE plans SET size_bytes = size_bytes + $1 WHERE id = $2")
                .bind(added - old.unwrap_or(0))
                .bind(id.to_string())
                .execute(&mut *tx)
                .await?
                .rows_affected();
            if updated == 0 {
                return Ok(false);
            }
            sqlx::query(
                "INSERT INTO plan_artefacts (plan_id, name, media_type, etag, body)
                 VALUES ($1, $2, $3, $4, $5)
                 ON CONFLICT (plan_id, name) DO UPDATE SET
                   media_type = excluded.media_type, etag = excluded.etag, body = excluded.body",
            )
            .bind(id.to_string())
            .bind(a.name)
            .bind(a.media_type)
            .bind(a.etag)
            .bind(a.body)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            true
        });
        self.enforce_cap(Some(id)).await?;
        Ok(stored)
    }

    /// Bytes held by all plans.
    pub async fn total_bytes(&self) -> Result<u64, StoreError> {
        on_pool!(&self.backend, p => {
            let n: Option<i64> =
                sqlx::query_scalar("SELECT CAST(SUM(size_bytes) AS BIGINT) FROM plans")
                    .fetch_one(p)
                    .await?;
            Ok(n.unwrap_or(0).max(0) as u64)
        })
    }

    /// Number of live plans.
    pub async fn count_plans(&self) -> Result<u64, StoreError> {
        on_pool!(&self.backend, p => {
            let n: i64 = sqlx::query_scalar("SELECT CAST(COUNT(*) AS BIGINT) FROM plans")
                .fetch_one(p)
                .await?;
            Ok(n.max(0) as u64)
        })
    }

    /// Delete expired plans, then enforce the size cap.
    pub async fn sweep(&self, now: DateTime<Utc>) -> Result<Swept, StoreError> {
        let expired = on_pool!(&self.backend, p => {
            let mut tx = p.begin_write().await?;
            sqlx::query(
                "DELETE FROM plan_artefacts WHERE plan_id IN
                 (SELECT id FROM plans WHERE expires_at <= $1)",
            )
            .bind(millis(now))
            .execute(&mut *tx)
            .await?;
            let n = sqlx::query("DELETE FROM plans WHERE expires_at <= $1")
                .bind(millis(now))
                .execute(&mut *tx)
                .await?
                .rows_affected();
            tx.commit().await?;
            n
        });
        let evicted = self.enforce_cap(None).await?;
        Ok(Swept { expired, evicted })
    }

    /// Delete the oldest plans (never `keep`) until the total fits the cap.
    async fn enforce_cap(&self, keep: Option<Uuid>) -> Result<u64, StoreError> {
        let cap = self.retention.max_bytes;
        let mut total = self.total_bytes().await?;
        if total <= cap {
            return Ok(0);
        }
        let keep = keep.map(|k| k.to_string()).unwrap_or_default();
        let mut evicted = 0;
        on_pool!(&self.backend, p => {
            let rows = sqlx::query(
                "SELECT id, size_bytes FROM plans WHERE id != $1 ORDER BY created_at, id",
            )
            .bind(keep)
            .fetch_all(p)
            .await?;
            for r in rows {
                if total <= cap {
                    break;
                }
                let id: String = r.get(0);
                let size: i64 = r.get(1);
                let mut tx = p.begin_write().await?;
                sqlx::query("DELETE FROM plan_artefacts WHERE plan_id = $1")
                    .bind(id.clone())
                    .execute(&mut *tx)
                    .await?;
                sqlx::query("DELETE FROM plans WHERE id = $1")
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                tx.commit().await?;
                total = total.saturating_sub(size.max(0) as u64);
                evicted += 1;
            }
        });
        Ok(evicted)
    }

    /// Close the pool (checkpointing the WAL).
    pub async fn close(&self) {
        on_pool!(&self.backend, p => p.close().await)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn art(name: &str, n: usize) -> Artefact {
        Artefact {
            name: name.into(),
            media_type: "application/octet-stream".into(),
            etag: format!("\"{name}\""),
            body: vec![7; n],
        }
    }

    /// A fresh PostgreSQL database on the local server, for the same
    /// behaviour on the scale-out backend.
    async fn postgres_url() -> (sqlx::PgPool, String) {
        let admin = PgPool::connect("postgres://127.0.0.1:5432/test")
            .await
            .expect("PostgreSQL on 127.0.0.1:5432 (database `test`)");
        let name = format!("anistitch_store_{}", Uuid::new_v4().simple());
        // The name is ours (a UUID in hex), not input.
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&admin)
            .await
            .unwrap();
        (admin, format!("postgres://127.0.0.1:5432/{name}"))
    }

    async fn drop_database(admin: sqlx::PgPool, url: &str) {
        let name = url.rsplit('/').next().unwrap();
        let _ = sqlx::query(sqlx::AssertSqlSafe(format!(
            "DROP DATABASE IF EXISTS {name} WITH (FORCE)"
        )))
        .execute(&admin)
        .await;
    }

    #[tokio::test]
    async fn postgres_backend_keeps_replaces_and_evicts_like_sqlite() {
        let (admin, url) = postgres_url().await;
        let ret = Retention {
            max_bytes: 1000,
            ttl: Duration::from_secs(60),
            ..Retention::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(Some(&url), dir.path(), ret.clone())
            .await
            .unwrap();
        assert!(matches!(s.backend(), Backend::Postgres(_)));
        // A second replica opening the same database sees the same plans.
        let s2 = Store::open(Some(&url), dir.path(), ret).await.unwrap();
        let t0 = Utc.timestamp_millis_opt(5_000_000).unwrap();
        let ids: Vec<Uuid> = (0..4).map(|_| Uuid::now_v7()).collect();
        for (k, id) in ids.iter().enumerate() {
            let t = t0 + chrono::Duration::seconds(k as i64);
            s.insert_plan(*id, vec![b' '; 100], vec![art("x", 200)], t)
                .await
                .unwrap();
        }
        assert!(s2.get_plan(ids[0], t0).await.unwrap().is_none());
        assert_eq!(s2.total_bytes().await.unwrap(), 900);
        assert_eq!(s2.count_plans().await.unwrap(), 3);
        assert_eq!(
            s2.get_artefact(ids[2], "x", t0)
                .await
                .unwrap()
                .unwrap()
                .body,
            vec![7; 200]
        );
        // Replacing an artefact updates the size, growing evicts the oldest.
        assert!(s2.put_artefact(ids[3], art("x", 100)).await.unwrap());
        assert_eq!(s.total_bytes().await.unwrap(), 800);
        assert!(s.put_artefact(ids[3], art("y", 300)).await.unwrap());
        assert!(s.get_plan(ids[1], t0).await.unwrap().is_none());
        assert_eq!(s.total_bytes().await.unwrap(), 800);
        let swept = s.sweep(t0 + chrono::Duration::seconds(70)).await.unwrap();
        assert_eq!(swept.expired, 2);
        assert_eq!(s.count_plans().await.unwrap(), 0);
        s.close().await;
        s2.close().await;
        drop_database(admin, &url).await;
    }

    #[tokio::test]
    async fn plans_survive_reopen_and_expire() {
        let dir = tempfile::tempdir().unwrap();
        let ret = Retention {
            ttl: Duration::from_secs(60),
            ..Retention::default()
        };
        let t0 = Utc.timestamp_millis_opt(1_000_000).unwrap();
        let id = Uuid::now_v7();
        {
            let s = Store::open_sqlite(dir.path(), ret.clone()).await.unwrap();
            s.insert_plan(id, b"{}".to_vec(), vec![art("a", 10)], t0)
                .await
                .unwrap();
            s.close().await;
        }
        let s = Store::open_sqlite(dir.path(), ret).await.unwrap();
        let p = s.get_plan(id, t0).await.unwrap().unwrap();
        assert_eq!(p.resource, b"{}");
        assert_eq!(p.expires_at - p.created_at, chrono::Duration::seconds(60));
        assert_eq!(
            s.get_artefact(id, "a", t0).await.unwrap().unwrap().body,
            vec![7; 10]
        );
        assert!(s.get_artefact(id, "b", t0).await.unwrap().is_none());
        // 59 s later it is there, 60 s later it is gone, and a sweep deletes it.
        let later = t0 + chrono::Duration::seconds(59);
        assert!(s.get_plan(id, later).await.unwrap().is_some());
        let gone = t0 + chrono::Duration::seconds(60);
        assert!(s.get_plan(id, gone).await.unwrap().is_none());
        assert!(s.get_artefact(id, "a", gone).await.unwrap().is_none());
        let swept = s.sweep(gone).await.unwrap();
        assert_eq!(
            swept,
            Swept {
                expired: 1,
                evicted: 0
            }
        );
        assert_eq!(s.count_plans().await.unwrap(), 0);
        assert_eq!(s.total_bytes().await.unwrap(), 0);
    }

    #[tokio::test]
    async fn size_cap_evicts_oldest_first() {
        let dir = tempfile::tempdir().unwrap();
        let ret = Retention {
            max_bytes: 1000,
            ..Retention::default()
        };
        let s = Store::open_sqlite(dir.path(), ret).await.unwrap();
        let t0 = Utc.timestamp_millis_opt(5_000_000).unwrap();
        let ids: Vec<Uuid> = (0..4).map(|_| Uuid::now_v7()).collect();
        for (k, id) in ids.iter().enumerate() {
            let t = t0 + chrono::Duration::seconds(k as i64);
            s.insert_plan(*id, vec![b' '; 100], vec![art("x", 200)], t)
                .await
                .unwrap();
        }
        // 4 × 300 bytes > 1000: the first plan went.
        assert!(s.get_plan(ids[0], t0).await.unwrap().is_none());
        for id in &ids[1..] {
            assert!(s.get_plan(*id, t0).await.unwrap().is_some());
        }
        assert_eq!(s.total_bytes().await.unwrap(), 900);
        // Growing plan 3 by 300 bytes evicts plan 1, never plan 3 itself.
        assert!(s.put_artefact(ids[3], art("y", 300)).await.unwrap());
        assert!(s.get_plan(ids[1], t0).await.unwrap().is_none());
        assert!(s.get_plan(ids[3], t0).await.unwrap().is_some());
        assert_eq!(s.total_bytes().await.unwrap(), 900);
        // A plan bigger than the cap is refused outright.
        // Replacing an artefact counts the difference only.
        assert!(s.put_artefact(ids[3], art("y", 100)).await.unwrap());
        assert_eq!(s.total_bytes().await.unwrap(), 700);
        let err = s
            .insert_plan(Uuid::now_v7(), vec![0; 1001], vec![], t0)
            .await
            .unwrap_err();
        assert!(matches!(
            err,
            StoreError::TooLarge {
                size: 1001,
                cap: 1000
            }
        ));
        // An artefact for a plan that does not exist is not stored.
        assert!(!s.put_artefact(Uuid::now_v7(), art("z", 1)).await.unwrap());
    }
}
