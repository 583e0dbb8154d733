//! The real `optimize` job kind over HTTP: a small table design submitted
//! to /v1/jobs runs to `succeeded` with real progress counters, its result
//! has before/after figures and weights, and its artefacts download; a
//! running optimization canceled through the API is `canceled` within 2 s
//! with its best result so far kept; bad optimize requests are 400/422
//! problems before anything is enqueued; a small `calibrate` job writes
//! its SCR table.

use crate::api_support::{TestApp, problem, spawn_app};
use crate::jobs_support::fast_config;
use serde_json::{Value, json};
use std::time::{Duration, Instant};

/// A table design small enough for a test: 12 × 12 lattice, k = 2.
fn small_table() -> Value {
    let mut s = anistitch::design::DesignScenario::table().to_json();
    s["lattice"] = 12.into();
    s["k"] = 2.into();
    s["map_px"] = 16.into();
    s["plan"]["points"] = 400.into();
    s
}

async fn post(app: &TestApp, body: Value) -> reqwest::Response {
    app.client
        .post(app.url("/v1/jobs"))
        .json(&body)
        .send()
        .await
        .unwrap()
}

async fn job(app: &TestApp, id: &str) -> Value {
    let r = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    r.json().await.unwrap()
}

async fn wait(app: &TestApp, id: &str, timeout: Duration, pred: impl Fn(&Value) -> bool) -> Value {
    let t0 = Instant::now();
    loop {
        let j = job(app, id).await;
        if pred(&j) {
            return j;
        }
        assert!(t0.elapsed() < timeout, "timed out: {j:#}");
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

fn terminal(j: &Value) -> bool {
    matches!(
        j["status"].as_str(),
        Some("succeeded" | "failed" | "canceled")
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn optimize_job_succeeds_with_figures_and_artefacts() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let res = post(
        &app,
        json!({"kind": "optimize", "scenario": small_table(), "generations": 6, "population": 6, "seed": 2}),
    )
    .await;
    assert_eq!(res.status(), 202, "{}", res.text().await.unwrap());
    let job0: Value = res.json().await.unwrap();
    let id = job0["id"].as_str().unwrap().to_string();
    assert_eq!(job0["kind"], "optimize");
    let done = wait(&app, &id, Duration::from_secs(60), terminal).await;
    assert_eq!(done["status"], "succeeded", "{done:#}");
    let p = &done["progress"];
    assert_eq!(p["generation"], 6);
    assert_eq!(p["max_generations"], 6);
    assert_eq!(p["evaluations"], 36);
    assert!(p["best_loss"].as_f64().unwrap() > 0.0);
    assert!(p["sigma"].as_f64().unwrap() > 0.0);
    let r: Value = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/result")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let s = &r["summary"];
    let (before, after) = (
        s["before"]["objective"].as_f64().unwrap(),
        s["after"]["objective"].as_f64().unwrap(),
    );
    assert!(after < before, "objective {before} → {after}");
    assert!(s["before"]["tilt_deg"].as_f64().unwrap() > 2.0, "{s:#}");
    assert_eq!(s["weights"]["density"].as_array().unwrap().len(), 4);
    let names: Vec<&str> = r["artefacts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["name"].as_str().unwrap())
        .collect();
    for want in [
        "density.png",
        "direction.png",
        "convergence.png",
        "history.json",
        "render-before.png",
        "render-after.png",
        "plan.json",
        "stitches.dst",
    ] {
        assert!(
            names.contains(&want),
            "{want} missing from {names:?}: {}",
            s["dst_refused"]
        );
    }
    let href = format!("/v1/jobs/{id}/result/density.png");
    let png = app.client.get(app.url(&href)).send().await.unwrap();
    assert_eq!(png.status(), 200);
    let bytes = png.bytes().await.unwrap();
    let d = anistitch::DensityMap::from_png(
        &bytes,
        anistitch::FabricSize::default(),
        &anistitch::DecodeLimits::default(),
    )
    .unwrap();
    assert_eq!(d.width(), 16);
    let dst = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/result/stitches.dst")))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    anistitch::export::dst::read(&dst).expect("a readable DST");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_stops_a_running_optimization_within_2s_keeping_the_best() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let res = post(
        &app,
        json!({"kind": "optimize", "scenario": small_table(), "generations": 5000, "population": 6}),
    )
    .await;
    assert_eq!(res.status(), 202);
    let id = res.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    wait(&app, &id, Duration::from_secs(60), |j| {
        j["progress"]["generation"].as_u64().unwrap_or(0) >= 2
    })
    .await;
    let t0 = Instant::now();
    let r = app
        .client
        .post(app.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    let done = wait(&app, &id, Duration::from_secs(10), terminal).await;
    let took = t0.elapsed();
    assert_eq!(done["status"], "canceled", "{done:#}");
    assert!(took <= Duration::from_secs(2), "canceled after {took:?}");
    let r: Value = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/result")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(r["summary"]["run"]["cancelled"], true, "{r:#}");
    assert!(
        r["summary"]["run"]["best_objective"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
    let png = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/result/density.png")))
        .send()
        .await
        .unwrap();
    assert_eq!(png.status(), 200);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_optimize_requests_are_problems() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let mut bad_term = small_table();
    bad_term["terms"][0] = json!({"term": "wobble", "weight": 1});
    for (body, field) in [
        (json!({"kind": "optimize", "scenario": "chair"}), "scenario"),
        (
            json!({"kind": "optimize", "scenario": "table", "generations": 0}),
            "generations",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "k": 50}),
            "k",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "population": 1}),
            "population",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "method": "adjoint", "population": 8}),
            "population",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "colour": 1}),
            "colour",
        ),
        (
            json!({"kind": "optimize", "scenario": bad_term}),
            "terms[0]",
        ),
    ] {
        let res = post(&app, body.clone()).await;
        let status = res.status().as_u16();
        assert!(status == 400 || status == 422, "{body}: {status}");
        let p = problem(res, status).await;
        assert!(p.to_string().contains(field), "{body}: {p}");
    }
    let list: Value = app
        .client
        .get(app.url("/v1/jobs"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"].as_array().map_or(0, |a| a.len()), 0, "{list}");
    // A kind that takes no map names the map part it was sent.
    let form = reqwest::multipart::Form::new()
        .text("params", json!({"kind": "calibrate"}).to_string())
        .part("density", reqwest::multipart::Part::bytes(vec![1, 2, 3]));
    let p = problem(
        app.client
            .post(app.url("/v1/jobs"))
            .multipart(form)
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["field"], "density", "{p}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_job_writes_the_table() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let res = post(
        &app,
        json!({"kind": "calibrate", "points": 1000, "omegas": [0.0, 1.0], "alpha_beta": [[2.0, 1.5]]}),
    )
    .await;
    assert_eq!(res.status(), 202, "{}", res.text().await.unwrap());
    let id = res.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let done = wait(&app, &id, Duration::from_secs(60), terminal).await;
    assert_eq!(done["status"], "succeeded", "{done:#}");
    let bytes = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/result/calibration.json")))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let table: anistitch::pipeline::CalibrationTable = serde_json::from_slice(&bytes).unwrap();
    assert_eq!(table.points, 1000);
    assert_eq!(table.rows.len(), 2);
    // One row per requested (α, β, ω); the tree planner joins 1000 points
    // with 999 stitches, each counted aligned or not.
    for (row, omega) in table.rows.iter().zip([0.0, 1.0]) {
        assert_eq!((row.alpha, row.beta, row.omega), (2.0, 1.5, omega));
        assert_eq!(row.aligned + row.unaligned, 999, "{row:?}");
        assert!(row.scr.is_some_and(|v| v.is_finite() && v > 0.0), "{row:?}");
    }
    let res = post(&app, json!({"kind": "calibrate", "omegas": [1.5]})).await;
    let status = res.status().as_u16();
    assert!(status == 400 || status == 422, "{status}");
    let p = problem(res, status).await;
    assert!(p.to_string().contains("omegas"), "{p}");
    // Too few points for a table that depends on ω: refused before it
    // is queued, with the bound.
    let res = post(&app, json!({"kind": "calibrate", "points": 300})).await;
    let p = problem(res, 422).await;
    assert_eq!(p["field"], "points", "{p:#}");
    assert!(p["limit"].as_str().unwrap().starts_with("1000..="), "{p:#}");
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("300 is below the 1000 points"),
        "{p:#}"
    );
    app.stop().await;
}

/// Every kind's request errors name the field to change by its path, the
/// `field` member exactly (before, type errors of any field said `params`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_errors_name_the_field_path() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let mut bad_lattice = small_table();
    bad_lattice["lattice"] = json!("fine");
    let mut bad_weight = small_table();
    bad_weight["terms"][0]["weight"] = json!("heavy");
    let plan =
        |params: Value| json!({"kind": "plan", "density_example": "gradient", "params": params});
    for (body, field) in [
        (plan(json!({"points": -1})), "params.points"),
        (plan(json!({"points": 100, "bogus": 1})), "params.bogus"),
        (plan(json!({"seed": "seven"})), "params.seed"),
        // Checked after reading (values in range, not types): inside
        // `params` too, and the detail does not say the name twice.
        (plan(json!({"points": 0})), "params.points"),
        (plan(json!({"points": 100, "omega": 2.0})), "params.omega"),
        (
            plan(json!({"points": 100, "boundaries": [[[1e308, 5.0], [0.0, 5.0]]]})),
            "params.boundaries[0][0]",
        ),
        (
            json!({"kind": "plan", "density_example": "gradient", "example_size": "big"}),
            "example_size",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "generations": "many"}),
            "generations",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "k": -5}),
            "k",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "method": "magic"}),
            "method",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "seed": -1}),
            "seed",
        ),
        (
            json!({"kind": "optimize", "scenario": bad_lattice}),
            "scenario.lattice",
        ),
        (
            // A term is an internally tagged enum: serde reads it whole,
            // so the path ends at the term.
            json!({"kind": "optimize", "scenario": bad_weight}),
            "scenario.terms[0]",
        ),
        (
            json!({"kind": "calibrate", "alpha_beta": [[2.0, 1.5], [0.5, 2.0]]}),
            "alpha_beta[1]",
        ),
        (
            json!({"kind": "calibrate", "omegas": [0.5, "x"]}),
            "omegas[1]",
        ),
        (json!({"kind": "calibrate", "points": "many"}), "points"),
    ] {
        let res = post(&app, body.clone()).await;
        let p = problem(res, 422).await;
        assert_eq!(p["field"], field, "{body}: {p:#}");
        let detail = p["detail"].as_str().unwrap();
        assert!(
            detail.starts_with(&format!("{field}: ")),
            "{body}: {detail}"
        );
        assert!(!detail.contains(&format!("{field}: {field}")), "{detail}");
        let last = field.rsplit('.').next().unwrap();
        assert!(!detail.contains(&format!("{last}: {last}")), "{detail}");
    }
    // The list cursor is a job id: anything else is refused, not answered
    // with an arbitrary page; the hyphenated spelling of an id is one.
    let res = app
        .client
        .get(app.url("/v1/jobs?after=zzz"))
        .send()
        .await
        .unwrap();
    assert_eq!(problem(res, 422).await["field"], "after");
    let res = app
        .client
        .get(app.url("/v1/jobs?after=0190f5e2-8a7b-7cde-8f00-000000000000"))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 200);
    app.stop().await;
}
