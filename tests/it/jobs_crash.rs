//! Crash and scale-out against real server processes (`examples/jobs_node`,
//! the real service with a counting job kind, built by `cargo test`):
//! `kill -9` mid-job, restart, the job resumes from its checkpoint with
//! continuous generations, and the job row records one completion.

use crate::support::scratch;
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn node_bin() -> PathBuf {
    // target/debug/deps/it-HASH → target/debug/examples/jobs_node
    let exe = std::env::current_exe().expect("test exe");
    let bin = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .join("examples")
        .join("jobs_node");
    assert!(
        bin.exists(),
        "{} is missing: `cargo test` builds it (or `cargo build --example jobs_node`)",
        bin.display()
    );
    bin
}

struct Node {
    child: Child,
    base: String,
}

impl Node {
    fn start(data: &Path, database: Option<&str>) -> Node {
        let mut cmd = Command::new(node_bin());
        cmd.arg("--data").arg(data);
        if let Some(db) = database {
            cmd.arg("--database").arg(db);
        }
        let mut child = cmd
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn jobs_node");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .expect("read address");
        let base = line
            .trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_string();
        Node { child, base }
    }

    /// SIGINT: the graceful shutdown `anistitch serve` also does on
    /// SIGTERM; waits for the process to exit.
    fn interrupt(&mut self) {
        let status = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status()
            .expect("kill -INT");
        assert!(status.success());
        let t0 = Instant::now();
        while self.child.try_wait().expect("try_wait").is_none() {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "no exit after SIGINT"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGKILL: no shutdown, no lease release, nothing flushed.
    fn kill9(&mut self) {
        self.child.kill().expect("kill -9");
        self.child.wait().expect("reap");
    }
}

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn post(c: &reqwest::Client, base: &str, body: Value) -> Value {
    let r = c
        .post(format!("{base}/v1/jobs"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    r.json().await.unwrap()
}

async fn get(c: &reqwest::Client, base: &str, id: &str) -> Value {
    let r = c.get(format!("{base}/v1/jobs/{id}")).send().await.unwrap();
    assert_eq!(r.status(), 200, "GET {id}");
    r.json().await.unwrap()
}

async fn wait(
    c: &reqwest::Client,
    base: &str,
    id: &str,
    timeout: Duration,
    pred: impl Fn(&Value) -> bool,
) -> Value {
    let t0 = Instant::now();
    loop {
        let j = get(c, base, id).await;
        if pred(&j) {
            return j;
        }
        assert!(t0.elapsed() < timeout, "timed out after {timeout:?}: {j:#}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn terminal(j: &Value) -> bool {
    matches!(
        j["status"].as_str(),
        Some("succeeded" | "failed" | "canceled")
    )
}

async fn history(c: &reqwest::Client, base: &str, id: &str) -> (Vec<u64>, Vec<u64>) {
    let r: Value = c
        .get(format!("{base}/v1/jobs/{id}/result"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let s = &r["summary"];
    let nums = |v: &Value| -> Vec<u64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect()
    };
    (nums(&s["history"]), nums(&s["starts"]))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_mid_optimization_then_restart_resumes_from_checkpoint() {
    let dir = scratch();
    let c = reqwest::Client::new();
    let mut a = Node::start(dir.path(), None);
    let job = post(
        &c,
        &a.base,
        json!({"kind": "optimize", "generations": 40, "ms_per_generation": 100}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    wait(&c, &a.base, &id, Duration::from_secs(30), |j| {
        j["progress"]["generation"].as_u64() >= Some(5)
    })
    .await;
    a.kill9();
    let t_kill = Instant::now();
    let b = Node::start(dir.path(), None);
    let taken = wait(&c, &b.base, &id, Duration::from_secs(30), |j| {
        j["attempt"].as_u64() >= Some(2)
    })
    .await;
    let took = t_kill.elapsed();
    assert!(took < Duration::from_secs(10), "taken over after {took:?}");
    assert_eq!(taken["status"], "processing");
    let done = wait(&c, &b.base, &id, Duration::from_secs(60), terminal).await;
    assert_eq!(done["status"], "succeeded", "{done:#}");
    assert_eq!(done["attempt"], 2);
    let (hist, starts) = history(&c, &b.base, &id).await;
    assert_eq!(
        hist,
        (1..=40).collect::<Vec<u64>>(),
        "generations continuous"
    );
    assert_eq!(starts.len(), 2);
    assert!(
        starts[1] >= 4,
        "resumed from a checkpoint, not from zero: {starts:?}"
    );
    drop(b);
    // The job row says it completed exactly once (read the SQLite file).
    let pool = sqlx::SqlitePool::connect(&format!(
        "sqlite://{}",
        dir.path().join("anistitch.sqlite").display()
    ))
    .await
    .unwrap();
    let n: i64 = sqlx::query_scalar("SELECT completions FROM anistitch_jobs WHERE id = $1")
        .bind(&id)
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(n, 1);
}

/// Graceful restarts while a job runs hand it to the next worker from its
/// checkpoint and never use up an attempt: after more restarts than
/// max_attempts (3) it still finishes, on attempt 1, generations continuous.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn graceful_restarts_hand_the_job_over_without_using_up_attempts() {
    let dir = scratch();
    let c = reqwest::Client::new();
    let mut node = Node::start(dir.path(), None);
    let job = post(
        &c,
        &node.base,
        json!({"kind": "optimize", "generations": 60, "ms_per_generation": 100}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    for _ in 0..4 {
        // From what the last node handed over: progress past it is this
        // node's own.
        let from = get(&c, &node.base, &id).await["progress"]["generation"]
            .as_u64()
            .unwrap_or(0);
        let j = wait(&c, &node.base, &id, Duration::from_secs(30), |j| {
            j["progress"]["generation"].as_u64() >= Some(from + 3)
        })
        .await;
        assert_eq!(j["status"], "processing", "{j:#}");
        node.interrupt();
        node = Node::start(dir.path(), None);
    }
    let done = wait(&c, &node.base, &id, Duration::from_secs(60), terminal).await;
    assert_eq!(done["status"], "succeeded", "{done:#}");
    assert_eq!(done["attempt"], 1, "{done:#}");
    let (hist, starts) = history(&c, &node.base, &id).await;
    assert_eq!(
        hist,
        (1..=60).collect::<Vec<u64>>(),
        "generations continuous"
    );
    assert_eq!(starts.len(), 5, "{starts:?}");
}

/// A fresh PostgreSQL database on the local server (trust auth), dropped
/// at the end: apalis-postgres keeps its queue in a fixed `apalis` schema,
/// so a database per test is the unit of isolation.
struct PgDatabase {
    admin: sqlx::PgPool,
    name: String,
}

impl PgDatabase {
    async fn create() -> PgDatabase {
        let admin = sqlx::postgres::PgPoolOptions::new()
            .max_connections(2)
            .connect("postgres://127.0.0.1:5432/test")
            .await
            .expect("PostgreSQL on 127.0.0.1:5432 (database `test`)");
        let name = format!("anistitch_t_{}", uuid::Uuid::new_v4().simple());
        // The name is ours (a UUID in hex), not input.
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&admin)
            .await
            .unwrap();
        PgDatabase { admin, name }
    }

    fn url(&self) -> String {
        format!("postgres://127.0.0.1:5432/{}", self.name)
    }

    async fn drop_now(self) {
        let _ = sqlx::query(sqlx::AssertSqlSafe(format!(
            "DROP DATABASE IF EXISTS {} WITH (FORCE)",
            self.name
        )))
        .execute(&self.admin)
        .await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_postgres_replicas_one_killed_every_job_succeeds_exactly_once() {
    let db = PgDatabase::create().await;
    let (da, dbb) = (scratch(), scratch());
    let c = reqwest::Client::new();
    // A runs alone first, so that what it is running when it dies is known
    // to be its own; B joins, half the jobs go through each, then A dies
    // while its queue share keeps it busy (each job takes ~1 s).
    let mut a = Node::start(da.path(), Some(&db.url()));
    let body = json!({"kind": "optimize", "generations": 10, "ms_per_generation": 100});
    let mut ids = vec![];
    for _ in 0..10 {
        let job = post(&c, &a.base, body.clone()).await;
        ids.push(job["id"].as_str().unwrap().to_string());
    }
    let t0 = Instant::now();
    loop {
        let mut running = false;
        for id in &ids {
            running |= get(&c, &a.base, id).await["status"] == "processing";
        }
        if running {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "A never started a job"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let b = Node::start(dbb.path(), Some(&db.url()));
    for _ in 0..10 {
        let job = post(&c, &b.base, body.clone()).await;
        ids.push(job["id"].as_str().unwrap().to_string());
    }
    // Any replica answers any job.
    for id in &ids {
        get(&c, &b.base, id).await;
        get(&c, &a.base, id).await;
    }
    a.kill9();
    let mut taken_over = 0;
    for id in &ids {
        let done = wait(&c, &b.base, id, Duration::from_secs(90), terminal).await;
        assert_eq!(done["status"], "succeeded", "{done:#}");
        taken_over += usize::from(done["attempt"].as_u64() >= Some(2));
        let (hist, _) = history(&c, &b.base, id).await;
        assert_eq!(hist, (1..=10).collect::<Vec<u64>>(), "{id}: generations");
    }
    // The kill orphaned work that B then took over and finished.
    assert!(taken_over >= 1, "no job was running on the killed replica");
    drop(b);
    let pool = sqlx::PgPool::connect(&db.url()).await.unwrap();
    let rows: Vec<(String, i64)> =
        sqlx::query_as("SELECT id::TEXT, completions::BIGINT FROM anistitch_jobs")
            .fetch_all(&pool)
            .await
            .unwrap();
    pool.close().await;
    assert_eq!(rows.len(), 20, "no job lost, none duplicated");
    for (id, n) in &rows {
        assert!(ids.contains(id));
        assert_eq!(*n, 1, "{id} completed {n} times");
    }
    db.drop_now().await;
}
