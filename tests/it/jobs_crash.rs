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
