//! `/v1/jobs` over real HTTP on a loopback port, with the counting runner
//! plugged in as the `optimize` kind: 202 + Location + Retry-After, the job
//! resource, SSE (progress, terminal event, end, Last-Event-ID), cancel,
//! delete, results and artefacts, Idempotency-Key, 429, and bad input as
//! problem+json.

use crate::api_support::problem;
use crate::jobs_support::{CountRunner, CountState, fast_config};
use anistitch::api::{AppState, ServiceConfig};
use anistitch::jobs::JobsConfig;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::{Duration, Instant};

struct App {
    base: String,
    http: reqwest::Client,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
    _dir: tempfile::TempDir,
}

impl App {
    async fn start(jobs: JobsConfig) -> App {
        let dir = tempfile::tempdir().unwrap();
        let cfg = ServiceConfig {
            data_dir: dir.path().to_path_buf(),
            jobs,
            ..ServiceConfig::default()
        };
        let state = AppState::with_job_runners(cfg, vec![Arc::new(CountRunner::default())])
            .await
            .expect("state");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            anistitch::api::serve(listener, state, async move {
                let _ = rx.await;
            })
            .await
            .expect("serve");
        });
        App {
            base,
            http: reqwest::Client::new(),
            stop: Some(tx),
            task: Some(task),
            _dir: dir,
        }
    }

    fn url(&self, p: &str) -> String {
        format!("{}{p}", self.base)
    }

    async fn post(&self, body: Value) -> reqwest::Response {
        self.http
            .post(self.url("/v1/jobs"))
            .json(&body)
            .send()
            .await
            .unwrap()
    }

    async fn get(&self, p: &str) -> reqwest::Response {
        self.http.get(self.url(p)).send().await.unwrap()
    }

    async fn job(&self, id: &str) -> Value {
        let r = self.get(&format!("/v1/jobs/{id}")).await;
        assert_eq!(r.status(), 200);
        r.json().await.unwrap()
    }

    async fn wait(&self, id: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let t0 = Instant::now();
        loop {
            let j = self.job(id).await;
            if pred(&j) {
                return j;
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "timed out: {j:#}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            t.await.unwrap();
        }
    }
}

fn terminal(j: &Value) -> bool {
    matches!(
        j["status"].as_str(),
        Some("succeeded" | "failed" | "canceled")
    )
}

fn count(generations: u64, ms: u64) -> Value {
    json!({"kind": "optimize", "generations": generations, "ms_per_generation": ms})
}

/// Read a whole event stream: (event, id, data) triples.
async fn read_events(res: reqwest::Response) -> Vec<(String, i64, Value)> {
    assert_eq!(res.status(), 200);
    assert!(
        res.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    let text = tokio::time::timeout(Duration::from_secs(60), res.text())
        .await
        .expect("the stream ends after the terminal event")
        .unwrap();
    let mut out = Vec::new();
    for block in text.split("\n\n") {
        let mut ev = (String::new(), -1, Value::Null);
        for line in block.lines() {
            if let Some(v) = line.strip_prefix("event: ") {
                ev.0 = v.to_string();
            } else if let Some(v) = line.strip_prefix("id: ") {
                ev.1 = v.parse().unwrap();
            } else if let Some(v) = line.strip_prefix("data: ") {
                ev.2 = serde_json::from_str(v).unwrap();
            }
        }
        if !ev.0.is_empty() {
            out.push(ev);
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_poll_events_result_and_artefacts() {
    let app = App::start(fast_config()).await;
    let res = app.post(count(12, 200)).await;
    assert_eq!(res.status(), 202);
    let h = res.headers().clone();
    let job: Value = res.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(h["location"], format!("/v1/jobs/{id}").as_str());
    assert!(h["retry-after"].to_str().unwrap().parse::<u64>().unwrap() >= 1);
    assert_eq!(job["status"], "enqueued");
    assert_eq!(job["kind"], "optimize");
    assert_eq!(job["progress"]["max_generations"], 12);
    assert_eq!(job["links"]["self"], format!("/v1/jobs/{id}").as_str());
    assert_eq!(
        job["links"]["events"],
        format!("/v1/jobs/{id}/events").as_str()
    );
    assert_eq!(
        job["links"]["cancel"],
        format!("/v1/jobs/{id}/cancel").as_str()
    );
    assert!(job["links"].get("result").is_none());

    // Unfinished: 200 with Retry-After; the result is not there yet.
    let r = app.get(&format!("/v1/jobs/{id}")).await;
    assert_eq!(r.status(), 200);
    assert!(r.headers().contains_key("retry-after"));
    let p = problem(app.get(&format!("/v1/jobs/{id}/result")).await, 409).await;
    assert_eq!(p["code"], "no_result");

    let t0 = Instant::now();
    let events = read_events(app.get(&format!("/v1/jobs/{id}/events")).await).await;
    let elapsed = t0.elapsed().as_secs_f64();
    let (last, rest) = events.split_last().unwrap();
    assert_eq!(last.0, "succeeded");
    assert_eq!(last.2["status"], "succeeded");
    assert!(!rest.is_empty(), "progress events before the end");
    assert!(rest.iter().all(|e| e.0 == "progress"));
    // At most one progress event per second of streaming.
    assert!(
        (rest.len() as f64) <= elapsed.ceil() + 1.0,
        "{} progress events in {elapsed} s",
        rest.len()
    );
    let ids: Vec<i64> = events.iter().map(|e| e.1).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "ids increase: {ids:?}");
    let gens: Vec<u64> = rest
        .iter()
        .filter_map(|e| e.2["progress"]["generation"].as_u64())
        .collect();
    assert!(gens.windows(2).all(|w| w[0] <= w[1]), "{gens:?}");

    // Resuming after the terminal event: nothing more, the stream ends.
    let r = app
        .http
        .get(app.url(&format!("/v1/jobs/{id}/events")))
        .header("Last-Event-ID", last.1.to_string())
        .send()
        .await
        .unwrap();
    assert!(read_events(r).await.is_empty());
    // Resuming before it: only what came after.
    let r = app
        .http
        .get(app.url(&format!("/v1/jobs/{id}/events")))
        .header("Last-Event-ID", (last.1 - 1).to_string())
        .send()
        .await
        .unwrap();
    let again = read_events(r).await;
    assert_eq!(again.len(), 1);
    assert_eq!(again[0].1, last.1);

    let done = app.job(&id).await;
    assert_eq!(done["status"], "succeeded");
    assert_eq!(done["attempt"], 1);
    assert_eq!(done["progress"]["generation"], 12);
    assert_eq!(done["progress"]["fraction"], 1.0);
    assert!(done["finished_at"].as_str().unwrap() >= done["started_at"].as_str().unwrap());
    let r = app.get(&format!("/v1/jobs/{id}")).await;
    assert!(!r.headers().contains_key("retry-after"));
    assert_eq!(
        done["links"]["result"],
        format!("/v1/jobs/{id}/result").as_str()
    );

    let result: Value = app
        .get(&format!("/v1/jobs/{id}/result"))
        .await
        .json()
        .await
        .unwrap();
    let state: CountState = serde_json::from_value(result["summary"].clone()).unwrap();
    assert_eq!(state.history, (1..=12).collect::<Vec<u64>>());
    assert_eq!(result["artefacts"][0]["name"], "history.json");
    let href = result["artefacts"][0]["href"].as_str().unwrap();
    assert_eq!(href, format!("/v1/jobs/{id}/result/history.json"));
    let r = app.get(href).await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "application/json");
    let etag = r.headers()["etag"].to_str().unwrap().to_string();
    let file: CountState = r.json().await.unwrap();
    assert_eq!(file, state);
    let r = app
        .http
        .get(app.url(href))
        .header("If-None-Match", etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);
    let p = problem(
        app.get(&format!("/v1/jobs/{id}/result/nope.dst")).await,
        404,
    )
    .await;
    assert_eq!(p["code"], "not_found");

    // Finished: DELETE forgets it and its artefacts.
    let r = app
        .http
        .delete(app.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    problem(app.get(&format!("/v1/jobs/{id}")).await, 404).await;
    problem(app.get(href).await, 404).await;
    problem(app.get(&format!("/v1/jobs/{id}/events")).await, 404).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_delete_conflict_and_list() {
    let app = App::start(fast_config()).await;
    let job: Value = app.post(count(10_000, 20)).await.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    app.wait(&id, |j| j["progress"]["generation"].as_u64() >= Some(2))
        .await;
    let p = problem(
        app.http
            .delete(app.url(&format!("/v1/jobs/{id}")))
            .send()
            .await
            .unwrap(),
        409,
    )
    .await;
    assert_eq!(p["code"], "job_running");
    let t0 = Instant::now();
    let r = app
        .http
        .post(app.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let c: Value = r.json().await.unwrap();
    assert_eq!(c["cancel_requested"], true);
    let done = app.wait(&id, terminal).await;
    assert!(t0.elapsed() <= Duration::from_secs(2), "{:?}", t0.elapsed());
    assert_eq!(done["status"], "canceled");
    assert!(done["links"]["result"].is_string(), "best so far is kept");
    // Cancel is idempotent.
    let again: Value = app
        .http
        .post(app.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(again["status"], "canceled");

    for _ in 0..3 {
        app.post(count(1, 1)).await;
    }
    let page: Value = app.get("/v1/jobs?limit=2").await.json().await.unwrap();
    assert_eq!(page["jobs"].as_array().unwrap().len(), 2);
    let next = page["next"].as_str().unwrap();
    let page2: Value = app
        .get(&format!("/v1/jobs?limit=10&after={next}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(page2["jobs"].as_array().unwrap().len(), 2);
    assert!(page2["next"].is_null());
    assert_eq!(page2["jobs"][1]["id"], id.as_str(), "oldest last");
    let canceled: Value = app
        .get("/v1/jobs?status=canceled&kind=optimize")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(canceled["jobs"].as_array().unwrap().len(), 1);
    assert_eq!(canceled["jobs"][0]["id"], id.as_str());
    let p = problem(app.get("/v1/jobs?status=running").await, 422).await;
    assert_eq!(p["field"], "status");
    let p = problem(app.get("/v1/jobs?limit=0").await, 422).await;
    assert_eq!(p["field"], "limit");
    problem(app.get("/v1/jobs?bogus=1").await, 400).await;
    // The same id hyphenated, as plan ids are written: the same job.
    let hyphenated = uuid::Uuid::try_parse(&id).unwrap().hyphenated().to_string();
    assert_ne!(hyphenated, id);
    let same: Value = app
        .get(&format!("/v1/jobs/{hyphenated}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(same["id"], id.as_str());
    let r = app
        .http
        .delete(app.url(&format!("/v1/jobs/{hyphenated}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    problem(app.get(&format!("/v1/jobs/{id}")).await, 404).await;
    problem(
        app.http
            .post(app.url("/v1/jobs/nope/cancel"))
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idempotency_key_and_queue_limit() {
    let app = App::start(JobsConfig {
        max_queued: 1,
        max_concurrent: 1,
        ..fast_config()
    })
    .await;
    let send = |key: &'static str, body: Value| {
        app.http
            .post(app.url("/v1/jobs"))
            .header("Idempotency-Key", format!("\"{key}\""))
            .json(&body)
            .send()
    };
    let a = send("k1", count(10_000, 20)).await.unwrap();
    assert_eq!(a.status(), 202);
    let a: Value = a.json().await.unwrap();
    let b = send("k1", count(10_000, 20)).await.unwrap();
    assert_eq!(b.status(), 202);
    assert_eq!(b.headers()["idempotent-replayed"], "true");
    let b: Value = b.json().await.unwrap();
    assert_eq!(a["id"], b["id"]);
    let p = problem(send("k1", count(9_999, 20)).await.unwrap(), 422).await;
    assert_eq!(p["code"], "idempotency_key_reused");
    assert_eq!(p["field"], "Idempotency-Key");

    // One running, one waiting: the next is refused with 429 + Retry-After.
    let id = a["id"].as_str().unwrap().to_string();
    app.wait(&id, |j| j["status"] == "processing").await;
    assert_eq!(app.post(count(5, 1)).await.status(), 202);
    let r = app.post(count(5, 1)).await;
    assert!(r.headers().contains_key("retry-after"));
    let p = problem(r, 429).await;
    assert_eq!(p["code"], "queue_full");
    assert_eq!(p["limit"], "max_queued = 1");
    app.http
        .post(app.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .unwrap();
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_submissions_are_problems_before_enqueueing() {
    let app = App::start(fast_config()).await;
    let cases: Vec<(Value, u16, &str)> = vec![
        (json!({"kind": "sew"}), 422, "kind"),
        (json!({"generations": 3}), 422, "kind"),
        (json!({"kind": 7}), 422, "kind"),
        (json!({"kind": "calibrate"}), 422, "kind"),
        (json!([1, 2]), 422, "body"),
        (
            json!({"kind": "optimize", "generations": 3, "ms_per_generation": 1, "deadline_seconds": 0}),
            422,
            "deadline_seconds",
        ),
        (
            json!({"kind": "optimize", "generations": 3, "ms_per_generation": 1, "deadline_seconds": 99_999_999}),
            422,
            "deadline_seconds",
        ),
        (
            json!({"kind": "optimize", "generations": 0, "ms_per_generation": 1}),
            422,
            "generations",
        ),
    ];
    for (body, status, field) in cases {
        let p = problem(app.post(body.clone()).await, status).await;
        assert_eq!(p["field"], field, "{body}: {p:#}");
    }
    let r = app
        .http
        .post(app.url("/v1/jobs"))
        .header("content-type", "application/json")
        .body("{not json")
        .send()
        .await
        .unwrap();
    problem(r, 400).await;
    let r = app
        .http
        .post(app.url("/v1/jobs"))
        .header("content-type", "text/plain")
        .body("hi")
        .send()
        .await
        .unwrap();
    problem(r, 415).await;
    // The media type is matched whole, not by its prefix.
    let r = app
        .http
        .post(app.url("/v1/jobs"))
        .header("content-type", "application/jsonfoo")
        .body(count(2, 1).to_string())
        .send()
        .await
        .unwrap();
    problem(r, 415).await;
    let form = reqwest::multipart::Form::new()
        .text("params", count(2, 1).to_string())
        .part("photo", reqwest::multipart::Part::bytes(vec![1, 2, 3]));
    let p = problem(
        app.http
            .post(app.url("/v1/jobs"))
            .multipart(form)
            .send()
            .await
            .unwrap(),
        400,
    )
    .await;
    assert_eq!(p["field"], "photo");
    // A part without a name is called so, not an empty field.
    let body = format!(
        "--b\r\ncontent-disposition: form-data; name=\"params\"\r\n\r\n{}\r\n--b\r\ncontent-disposition: form-data\r\n\r\nxyz\r\n--b--\r\n",
        count(2, 1)
    );
    let p = problem(
        app.http
            .post(app.url("/v1/jobs"))
            .header("content-type", "multipart/form-data; boundary=b")
            .body(body)
            .send()
            .await
            .unwrap(),
        400,
    )
    .await;
    assert_eq!(p["field"], "(unnamed part)", "{p:#}");
    assert!(
        p["detail"].as_str().unwrap().contains("without a name"),
        "{p:#}"
    );
    let form = reqwest::multipart::Form::new()
        .part("density", reqwest::multipart::Part::bytes(vec![1, 2, 3]));
    let p = problem(
        app.http
            .post(app.url("/v1/jobs"))
            .multipart(form)
            .send()
            .await
            .unwrap(),
        400,
    )
    .await;
    assert_eq!(p["field"], "params");
    // Nothing was enqueued by any of these.
    let list: Value = app.get("/v1/jobs").await.json().await.unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 0);
    // A well-formed multipart submission is accepted.
    let form = reqwest::multipart::Form::new()
        .text("params", count(2, 1).to_string())
        .part("density", reqwest::multipart::Part::bytes(vec![1, 2, 3]));
    let r = app
        .http
        .post(app.url("/v1/jobs"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    app.stop().await;
}
