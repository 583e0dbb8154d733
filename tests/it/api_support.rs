//! Helpers for the service tests: an app on a random loopback port with a
//! fresh data directory, a client, and problem+json assertions.

#![allow(dead_code)]

use anistitch::api::{AppState, ServiceConfig};
use std::path::{Path, PathBuf};
use tokio::sync::oneshot;

pub struct TestApp {
    pub base: String,
    pub client: reqwest::Client,
    pub data: PathBuf,
    pub state: AppState,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
    _dir: Option<tempfile::TempDir>,
}

impl TestApp {
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// GET `path` and read the body as JSON (any status).
    pub async fn get_json(&self, path: &str) -> serde_json::Value {
        self.client
            .get(self.url(path))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap()
    }

    /// Stop the server gracefully and wait for it.
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            t.await.expect("server task");
        }
    }
}

/// Start the app with the default configuration changed by `tweak`.
pub async fn spawn_app(tweak: impl FnOnce(&mut ServiceConfig)) -> TestApp {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut app = spawn_app_in(dir.path(), tweak).await;
    app._dir = Some(dir);
    app
}

/// Start the app on the data directory `data` (kept by the caller).
pub async fn spawn_app_in(data: &Path, tweak: impl FnOnce(&mut ServiceConfig)) -> TestApp {
    let mut cfg = ServiceConfig {
        data_dir: data.to_path_buf(),
        ..ServiceConfig::default()
    };
    tweak(&mut cfg);
    let state = AppState::new(cfg).await.expect("app state");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    let s = state.clone();
    let task = tokio::spawn(async move {
        anistitch::api::serve(listener, s, async move {
            let _ = rx.await;
        })
        .await
        .expect("serve");
    });
    TestApp {
        base: format!("http://{addr}"),
        client: reqwest::Client::new(),
        data: data.to_path_buf(),
        state,
        stop: Some(tx),
        task: Some(task),
        _dir: None,
    }
}

/// Assert `res` is a problem+json with `status`, and return its document.
pub async fn problem(res: reqwest::Response, status: u16) -> serde_json::Value {
    let got = res.status().as_u16();
    let ct = res
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    let body = res.text().await.expect("body");
    assert_eq!(got, status, "status; body: {body}");
    assert_eq!(ct, "application/problem+json", "content type; body: {body}");
    let v: serde_json::Value = serde_json::from_str(&body).expect("problem is JSON");
    assert_eq!(v["status"], status, "{v}");
    for k in ["type", "title", "detail", "code"] {
        assert!(
            v[k].is_string() && !v[k].as_str().unwrap().is_empty(),
            "{k} in {v}"
        );
    }
    v
}
