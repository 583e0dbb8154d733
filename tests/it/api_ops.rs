//! Service operations: health, readiness, metrics, request ids, errors for
//! unknown routes and methods, CORS, API keys, offline docs, and the real
//! binary's start and graceful stop.

use crate::api_support::{problem, spawn_app};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_readiness() {
    let app = spawn_app(|_| {}).await;
    let r = app.client.get(app.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: serde_json::Value = r.json().await.unwrap();
    assert_eq!(v["status"], "ok");
    let r = app.client.get(app.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    // Draining (shutdown started) makes the replica unready.
    app.state
        .draining
        .0
        .store(true, std::sync::atomic::Ordering::SeqCst);
    let r = app.client.get(app.url("/readyz")).send().await.unwrap();
    assert!(r.headers().contains_key("retry-after"));
    let p = problem(r, 503).await;
    assert_eq!(p["code"], "unavailable");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_ids_are_echoed_or_minted() {
    let app = spawn_app(|_| {}).await;
    let r = app
        .client
        .get(app.url("/healthz"))
        .header("x-request-id", "abc-123")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["x-request-id"], "abc-123");
    let r = app.client.get(app.url("/healthz")).send().await.unwrap();
    let minted = r.headers()["x-request-id"].to_str().unwrap().to_string();
    assert_eq!(uuid::Uuid::parse_str(&minted).unwrap().get_version_num(), 4);
    // Errors carry it too.
    let r = app.client.get(app.url("/nope")).send().await.unwrap();
    assert!(r.headers().contains_key("x-request-id"));
    // An id no log search could match is replaced, not echoed.
    for bad in ["x".repeat(300), "two words".to_string()] {
        let r = app
            .client
            .get(app.url("/healthz"))
            .header("x-request-id", bad.as_str())
            .send()
            .await
            .unwrap();
        let got = r.headers()["x-request-id"].to_str().unwrap().to_string();
        assert_ne!(got, bad);
        assert!(uuid::Uuid::parse_str(&got).is_ok(), "{got}");
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_route_and_method_are_problems() {
    let app = spawn_app(|_| {}).await;
    let r = app
        .client
        .get(app.url("/no/such/route"))
        .send()
        .await
        .unwrap();
    let p = problem(r, 404).await;
    assert_eq!(p["code"], "not_found");
    assert!(p["detail"].as_str().unwrap().contains("/no/such/route"));
    let r = app.client.delete(app.url("/healthz")).send().await.unwrap();
    assert_eq!(r.headers()["allow"], "GET,HEAD");
    let p = problem(r, 405).await;
    assert!(p["detail"].as_str().unwrap().contains("DELETE"));
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_count_requests_by_route_and_status() {
    let app = spawn_app(|_| {}).await;
    for _ in 0..3 {
        app.client.get(app.url("/healthz")).send().await.unwrap();
    }
    app.client
        .get(app.url("/v1/examples/nope.png"))
        .send()
        .await
        .unwrap();
    // Methods outside the standard set share one label value, whatever
    // token the client sends (each made a series of its own).
    for m in ["XQZ", "FROB"] {
        let r = app
            .client
            .request(
                reqwest::Method::from_bytes(m.as_bytes()).unwrap(),
                app.url("/healthz"),
            )
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 405);
    }
    let r = app.client.get(app.url("/metrics")).send().await.unwrap();
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain; version=0.0.4")
    );
    let text = r.text().await.unwrap();
    assert!(
        text.contains(
            "anistitch_http_requests_total{route=\"/healthz\",method=\"GET\",status=\"200\"} 3\n"
        ),
        "{text}"
    );
    assert!(text.contains("anistitch_http_requests_total{route=\"/v1/examples/{file}\",method=\"GET\",status=\"404\"} 1\n"), "{text}");
    assert!(
        text.contains(
            "anistitch_http_requests_total{route=\"/healthz\",method=\"other\",status=\"405\"} 2\n"
        ),
        "{text}"
    );
    assert!(!text.contains("XQZ") && !text.contains("FROB"), "{text}");
    assert!(
        text.contains("anistitch_http_request_duration_seconds_count{route=\"/healthz\"} 5\n"),
        "{text}"
    );
    assert!(text.contains("# TYPE anistitch_cpu_queue_depth gauge\nanistitch_cpu_queue_depth 0\n"));
    assert!(text.contains("anistitch_plans_total{outcome=\"created\"}"));
    // Every sample line is `name{labels} value` with a numeric value.
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let value = line.rsplit(' ').next().unwrap();
        assert!(value.parse::<f64>().is_ok(), "bad sample line: {line}");
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_allows_configured_origins_only() {
    let app = spawn_app(|c| c.cors_origins = vec!["https://studio.example".into()]).await;
    let pre = |origin: &'static str| {
        app.client
            .request(reqwest::Method::OPTIONS, app.url("/v1/examples"))
            .header("origin", origin)
            .header("access-control-request-method", "POST")
            .send()
    };
    let r = pre("https://studio.example").await.unwrap();
    assert_eq!(
        r.headers()["access-control-allow-origin"],
        "https://studio.example"
    );
    let r = pre("https://evil.example").await.unwrap();
    assert!(!r.headers().contains_key("access-control-allow-origin"));
    // The request headers the jobs API reads may be sent from a page.
    let r = app
        .client
        .request(reqwest::Method::OPTIONS, app.url("/v1/jobs"))
        .header("origin", "https://studio.example")
        .header("access-control-request-method", "POST")
        .header(
            "access-control-request-headers",
            "idempotency-key,last-event-id,content-type",
        )
        .send()
        .await
        .unwrap();
    let allowed = r.headers()["access-control-allow-headers"]
        .to_str()
        .unwrap()
        .to_lowercase();
    for h in ["idempotency-key", "last-event-id", "content-type"] {
        assert!(allowed.contains(h), "{h}: {allowed}");
    }
    let r = app
        .client
        .get(app.url("/v1/examples"))
        .header("origin", "https://studio.example")
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.headers()["access-control-allow-origin"],
        "https://studio.example"
    );
    let exposed = r.headers()["access-control-expose-headers"]
        .to_str()
        .unwrap()
        .to_lowercase();
    assert!(
        exposed.contains("location") && exposed.contains("etag"),
        "{exposed}"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn api_keys_guard_v1_only() {
    let key = "k-0123456789abcdef".to_string();
    let app = spawn_app(|c| c.api_keys = vec![key.clone()]).await;
    let r = app
        .client
        .get(app.url("/v1/examples"))
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.headers()["www-authenticate"],
        "Bearer realm=\"anistitch\""
    );
    let p = problem(r, 401).await;
    assert_eq!(p["code"], "unauthorized");
    let r = app
        .client
        .get(app.url("/v1/examples"))
        .bearer_auth("k-0123456789abcdeX")
        .send()
        .await
        .unwrap();
    problem(r, 401).await;
    let r = app
        .client
        .get(app.url("/v1/examples"))
        .bearer_auth(&key)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // A key-guarded map is not for shared caches: `public` would let one
    // store it and hand it to clients without a key (RFC 9111 §3.5).
    let r = app
        .client
        .get(app.url("/v1/examples/flat.png?size=8"))
        .bearer_auth(&key)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["cache-control"], "private, max-age=86400");
    // Without a key, nothing under /v1 is told apart: an unknown path or a
    // method a route lacks is 401 like the rest; with the key they are the
    // 404 and 405 they are.
    for (method, path, keyed) in [
        (reqwest::Method::DELETE, "/v1/examples", 405),
        (reqwest::Method::GET, "/v1/no-such-thing", 404),
        (reqwest::Method::GET, "/v1", 404),
    ] {
        let r = app
            .client
            .request(method.clone(), app.url(path))
            .send()
            .await
            .unwrap();
        problem(r, 401).await;
        let r = app
            .client
            .request(method, app.url(path))
            .bearer_auth(&key)
            .send()
            .await
            .unwrap();
        problem(r, keyed).await;
    }
    // Outside /v1 a miss stays a 404 without a key.
    let r = app.client.get(app.url("/v2/plans")).send().await.unwrap();
    problem(r, 404).await;
    for open in ["/healthz", "/readyz", "/metrics", "/openapi.json", "/docs/"] {
        let r = app.client.get(app.url(open)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{open} must stay open");
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn docs_are_served_from_the_binary() {
    let app = spawn_app(|_| {}).await;
    let r = app.client.get(app.url("/docs/")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let html = r.text().await.unwrap();
    assert!(html.contains("swagger-ui"), "{html}");
    // The UI's script is embedded (vendored), not fetched from a CDN.
    let r = app
        .client
        .get(app.url("/docs/swagger-ui-bundle.js"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.bytes().await.unwrap().len() > 100_000);
    let r = app
        .client
        .get(app.url("/docs/swagger-initializer.js"))
        .send()
        .await
        .unwrap();
    assert!(r.text().await.unwrap().contains("/openapi.json"));
    app.stop().await;
}

/// The real binary: `serve --bind 127.0.0.1:0` prints its address, answers,
/// and exits 0 on SIGTERM.
#[test]
fn binary_serves_and_stops_on_sigterm() {
    let dir = crate::support::scratch();
    let mut child = Command::new(crate::support::bin())
        .args(["serve", "--bind", "127.0.0.1:0"])
        .current_dir(dir.path())
        .env_remove("ANISTITCH_DATA")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .expect(&line)
        .to_string();
    let out = Command::new("curl")
        .args(["-s", "-f", &format!("{base}/healthz")])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"ok\""));
    // The default data directory is ./anistitch-data under the working directory.
    assert!(dir.path().join("anistitch-data/anistitch.sqlite").exists());
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0));
}

#[test]
fn bad_serve_flags_exit_2() {
    let dir = crate::support::scratch();
    crate::support::cli_err(dir.path(), &["serve", "--max-points", "0"], "--max-points");
    crate::support::cli_err(
        dir.path(),
        &["serve", "--plan-timeout-s", "NaN"],
        "--plan-timeout-s",
    );
    // An unreachable database: the cause, not the pool's "timed out".
    let e = crate::support::cli_err(
        dir.path(),
        &[
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--database",
            "postgres://nobody@127.0.0.1:1/none",
        ],
        "--database",
    );
    assert!(e.to_lowercase().contains("refused"), "{e}");
    assert!(!e.contains("pool timed out"), "{e}");
    let e = crate::support::cli_err(dir.path(), &["serve", "--api-keys", "short"], "--api-keys");
    assert!(e.contains("a key of 5 characters is too short"), "{e}");
    // Keys asked for but none given: refused, not served open.
    crate::support::cli_err(dir.path(), &["serve", "--api-keys", ","], "--api-keys");
    std::fs::write(dir.path().join("keys0"), b"# only a comment\n\n").unwrap();
    crate::support::cli_err(
        dir.path(),
        &["serve", "--api-keys-file", "keys0"],
        "--api-keys-file",
    );
    std::fs::write(
        dir.path().join("keys1"),
        b"0123456789abcdef # prod\nshort\n",
    )
    .unwrap();
    let e = crate::support::cli_err(
        dir.path(),
        &["serve", "--api-keys-file", "keys1"],
        "--api-keys-file",
    );
    assert!(e.contains("line 2"), "{e}");
    crate::support::cli_err(
        dir.path(),
        &["serve", "--store-max-mib", "0"],
        "--store-max-mib",
    );
    crate::support::cli_err(
        dir.path(),
        &["serve", "--max-queued-jobs", "0"],
        "--max-queued-jobs",
    );
    crate::support::cli_err(
        dir.path(),
        &["serve", "--max-image-alloc-mib", "0"],
        "--max-image-alloc-mib",
    );
    crate::support::cli_err(dir.path(), &["serve", "--bind", "nowhere"], "--bind");
    // An origin with a path never matches a browser's Origin header.
    for bad in ["http://a.example/", "not a url"] {
        crate::support::cli_err(
            dir.path(),
            &["serve", "--cors-origin", bad],
            "--cors-origin",
        );
    }
    // A store that cannot open is blamed on where it lives: the database
    // when one is given (nothing listens on port 1), the data directory
    // otherwise (here a file).
    crate::support::cli_err(
        dir.path(),
        &[
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--database",
            "postgres://127.0.0.1:1/nowhere",
        ],
        "--database",
    );
    std::fs::write(dir.path().join("plain-file"), b"x").unwrap();
    crate::support::cli_err(
        dir.path(),
        &["serve", "--bind", "127.0.0.1:0", "--data", "plain-file"],
        "--data",
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_never_finishes_its_headers_is_cut_off() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let app = spawn_app(|c| {
        c.limits.read_timeout = std::time::Duration::from_secs(1);
        c.shutdown_grace = std::time::Duration::from_secs(30);
    })
    .await;
    // Open examples stay public (and cacheable) without keys.
    let r = app
        .client
        .get(app.url("/v1/examples/flat.png?size=8"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["cache-control"], "public, max-age=86400");
    let addr = app.base.trim_start_matches("http://").to_string();
    let half = |addr: String| async move {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
            .await
            .unwrap();
        s
    };
    // Half a header: the server closes the connection after the read
    // timeout (it used to keep it for ever).
    let mut s = half(addr.clone()).await;
    let t0 = std::time::Instant::now();
    let mut buf = Vec::new();
    // End of stream or a reset: closed either way.
    let _ = tokio::time::timeout(std::time::Duration::from_secs(20), s.read_to_end(&mut buf))
        .await
        .expect("the server must close a connection whose headers never end");
    assert!(
        t0.elapsed() >= std::time::Duration::from_millis(900),
        "closed after {:?}, before the read timeout: {:?}",
        t0.elapsed(),
        String::from_utf8_lossy(&buf)
    );
    // A complete request on a fresh connection is still answered. Not on
    // the pooled one of the first request: it has been idle for the same
    // read timeout, which hyper also applies to idle keep-alive
    // connections, so the server is closing it right now and a request
    // sent on it races that close (IncompleteMessage, 4 runs in 150).
    let fresh = reqwest::Client::builder()
        .pool_max_idle_per_host(0)
        .build()
        .unwrap();
    let r = fresh.get(app.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    // That idle close, seen on the wire: a whole request is answered, then
    // the kept-alive connection is closed once idle for the timeout.
    let mut k = tokio::net::TcpStream::connect(addr.clone()).await.unwrap();
    k.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let t0 = std::time::Instant::now();
    let mut answer = Vec::new();
    let _ = tokio::time::timeout(
        std::time::Duration::from_secs(20),
        k.read_to_end(&mut answer),
    )
    .await
    .expect("the server must close an idle kept-alive connection");
    let answer = String::from_utf8_lossy(&answer);
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    assert!(
        t0.elapsed() >= std::time::Duration::from_millis(900),
        "idle connection closed after {:?}, before the read timeout",
        t0.elapsed()
    );
    // A body that stops coming is answered 400 unreadable_body after the
    // timeout, JSON or multipart alike (multipart said "bad_multipart:
    // failed to read stream").
    for (ct, start) in [
        ("application/json", "{\"density_example\": \"circ".to_string()),
        (
            "multipart/form-data; boundary=XyZ",
            "--XyZ\r\ncontent-disposition: form-data; name=\"density\"; filename=\"d.png\"\r\ncontent-type: image/png\r\n\r\n\u{89}PNG"
                .to_string(),
        ),
    ] {
        let mut k = tokio::net::TcpStream::connect(addr.clone()).await.unwrap();
        let head = format!(
            "POST /v1/plans HTTP/1.1\r\nHost: x\r\ncontent-type: {ct}\r\ncontent-length: 4000\r\n\r\n"
        );
        k.write_all(head.as_bytes()).await.unwrap();
        k.write_all(start.as_bytes()).await.unwrap();
        let mut answer = Vec::new();
        let _ = tokio::time::timeout(std::time::Duration::from_secs(20), k.read_to_end(&mut answer))
            .await
            .expect("a stalled body must be answered");
        let answer = String::from_utf8_lossy(&answer);
        assert!(answer.starts_with("HTTP/1.1 400"), "{ct}: {answer}");
        assert!(answer.contains("\"code\":\"unreadable_body\""), "{ct}: {answer}");
    }
    // And such a client does not hold a shutdown for its whole grace
    // (30 s here): the stop ends within the read timeout.
    let _held = half(addr).await;
    tokio::time::timeout(std::time::Duration::from_secs(15), app.stop())
        .await
        .expect("shutdown must not wait for a client that never sends its request");
}
