//! The committed OpenAPI document is the one the code generates, and the
//! server serves it. `UPDATE_OPENAPI=1 cargo test --test it api_openapi`
//! rewrites `openapi/openapi.json`.

use crate::api_support::spawn_app;

fn committed_path() -> std::path::PathBuf {
    crate::support::root().join("openapi/openapi.json")
}

#[test]
fn committed_openapi_matches_the_code() {
    let generated = anistitch::api::openapi::spec_json();
    let path = committed_path();
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "openapi/openapi.json drifted from the code; regenerate with \
         `UPDATE_OPENAPI=1 cargo test --test it api_openapi`"
    );
    let v: serde_json::Value = serde_json::from_str(&committed).unwrap();
    assert!(v["openapi"].as_str().unwrap().starts_with("3.1"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn server_serves_the_committed_document() {
    let app = spawn_app(|_| {}).await;
    let served: serde_json::Value = app
        .client
        .get(app.url("/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let committed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(committed_path()).unwrap()).unwrap();
    assert_eq!(served, committed);
    // Every error response declared in the document is problem+json.
    for (path, item) in served["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            for (status, resp) in op["responses"].as_object().unwrap() {
                if status.starts_with('4') || status.starts_with('5') {
                    let content = resp["content"].as_object().unwrap();
                    assert!(
                        content.contains_key("application/problem+json"),
                        "{method} {path} {status} is not problem+json"
                    );
                }
            }
        }
    }
    app.stop().await;
}
