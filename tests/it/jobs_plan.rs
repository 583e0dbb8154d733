//! Requests to the real job kinds over HTTP, checked as `POST /v1/plans`
//! checks them: a plan job honours `params.fabric_mm`, decodes under the
//! server's image limits, refuses examples of the wrong kind, more points
//! than density pixels and keys given twice; and every bad-input problem
//! names the field and the limit it broke.

use crate::api_support::{TestApp, problem, spawn_app};
use crate::jobs_support::fast_config;
use anistitch::maps::examples;
use serde_json::{Value, json};
use std::time::{Duration, Instant};

async fn post(app: &TestApp, body: Value) -> reqwest::Response {
    post_raw(app, &body.to_string()).await
}

async fn post_raw(app: &TestApp, body: &str) -> reqwest::Response {
    app.client
        .post(app.url("/v1/jobs"))
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .unwrap()
}

async fn post_form(app: &TestApp, form: reqwest::multipart::Form) -> reqwest::Response {
    app.client
        .post(app.url("/v1/jobs"))
        .multipart(form)
        .send()
        .await
        .unwrap()
}

fn png_part(bytes: Vec<u8>) -> reqwest::multipart::Part {
    reqwest::multipart::Part::bytes(bytes)
        .file_name("map.png")
        .mime_str("image/png")
        .unwrap()
}

async fn get_json(app: &TestApp, path: &str) -> Value {
    let r = app.client.get(app.url(path)).send().await.unwrap();
    assert_eq!(r.status(), 200, "GET {path}");
    r.json().await.unwrap()
}

/// Wait for the job a submission answered to succeed; its id.
async fn succeeded(app: &TestApp, res: reqwest::Response) -> String {
    assert_eq!(res.status(), 202, "{}", res.text().await.unwrap());
    let job: Value = res.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    let t0 = Instant::now();
    loop {
        let j = get_json(app, &format!("/v1/jobs/{id}")).await;
        match j["status"].as_str().unwrap() {
            "succeeded" => return id,
            "enqueued" | "processing" => {}
            _ => panic!("{j:#}"),
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "{j:#}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The plan.json of a plan job that ran to success.
async fn planned(app: &TestApp, res: reqwest::Response) -> Value {
    let id = succeeded(app, res).await;
    get_json(app, &format!("/v1/jobs/{id}/result/plan.json")).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plan_job_honours_params_fabric_mm() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let fabric = json!({"width_mm": 300.0, "height_mm": 300.0});
    let inside = json!({"kind": "plan", "density_example": "gradient",
        "params": {"points": 300, "seed": 1, "fabric_mm": fabric}});
    let doc = planned(&app, post(&app, inside).await).await;
    assert_eq!(doc["fabric_mm"], fabric, "params.fabric_mm is the fabric");
    assert_eq!(doc["params"]["fabric_mm"], fabric);
    // The top-level spelling still works, and both alike are one fabric.
    let top = json!({"kind": "plan", "density_example": "gradient",
        "fabric_mm": fabric, "params": {"points": 300, "seed": 1}});
    assert_eq!(
        planned(&app, post(&app, top).await).await["fabric_mm"],
        fabric
    );
    let both = json!({"kind": "plan", "density_example": "gradient", "fabric_mm": fabric,
        "params": {"points": 300, "seed": 1, "fabric_mm": fabric}});
    assert_eq!(post(&app, both).await.status(), 202);
    // Two fabrics that disagree are refused, naming the field.
    let clash = json!({"kind": "plan", "density_example": "gradient",
        "fabric_mm": {"width_mm": 120.0, "height_mm": 80.0},
        "params": {"points": 300, "fabric_mm": fabric}});
    let p = problem(post(&app, clash).await, 422).await;
    assert_eq!(p["field"], "fabric_mm", "{p:#}");
    assert!(p["limit"].is_string(), "{p:#}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plan_job_decodes_under_the_servers_image_limits() {
    let app = spawn_app(|c| {
        c.jobs = fast_config();
        c.limits.decode.max_width = 128;
        c.limits.decode.max_height = 128;
    })
    .await;
    let params = json!({"kind": "plan", "params": {"points": 300}}).to_string();
    let big = examples::png("gradient", 512).unwrap();
    let form = reqwest::multipart::Form::new()
        .text("params", params.clone())
        .part("density", png_part(big.clone()));
    let p = problem(post_form(&app, form).await, 422).await;
    assert_eq!(p["field"], "density", "{p:#}");
    assert_eq!(p["limit"], "128x128 px", "{p:#}");
    // /v1/plans answers the same upload the same way.
    let form = reqwest::multipart::Form::new()
        .text("params", r#"{"points": 300}"#)
        .part("density", png_part(big));
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(problem(r, 422).await["limit"], "128x128 px");
    // Examples render within the limits, and a larger size is refused.
    let ok = json!({"kind": "plan", "density_example": "gradient", "params": {"points": 300}});
    assert_eq!(post(&app, ok).await.status(), 202);
    let p = problem(
        post(
            &app,
            json!({"kind": "plan", "density_example": "gradient", "example_size": 256}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(p["field"], "example_size", "{p:#}");
    assert_eq!(p["limit"], "1..=128 px", "{p:#}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plan_job_validation_matches_plans() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    for (body, field) in [
        (
            json!({"kind": "plan", "density_example": "horizontal"}),
            "density_example",
        ),
        (
            json!({"kind": "plan", "density_example": "gradient", "direction_example": "gradient"}),
            "direction_example",
        ),
        (
            json!({"kind": "plan", "density_example": "no-such-map"}),
            "density_example",
        ),
    ] {
        let p = problem(post(&app, body.clone()).await, 422).await;
        assert_eq!(p["field"], field, "{body}: {p:#}");
        assert!(p["limit"].as_str().is_some_and(|l| !l.is_empty()), "{p:#}");
    }
    // More points than density pixels.
    let form = reqwest::multipart::Form::new()
        .text(
            "params",
            json!({"kind": "plan", "params": {"points": 100_000}}).to_string(),
        )
        .part("density", png_part(examples::png("gradient", 64).unwrap()));
    let p = problem(post_form(&app, form).await, 422).await;
    assert_eq!(p["field"], "params.points", "{p:#}");
    assert!(
        p["limit"]
            .as_str()
            .unwrap()
            .contains("one point per density-map pixel"),
        "{p:#}"
    );
    // A key twice is refused, naming it, wherever it is.
    for (raw, field) in [
        (
            r#"{"kind":"plan","density_example":"gradient","params":{"points":300,"points":5}}"#,
            "params.points",
        ),
        (r#"{"kind":"plan","kind":"nope"}"#, "kind"),
    ] {
        let p = problem(post_raw(&app, raw).await, 422).await;
        assert_eq!(p["field"], field, "{raw}: {p:#}");
        assert!(
            p["detail"].as_str().unwrap().contains("duplicate field"),
            "{p:#}"
        );
    }
    // So is a `params` part sent twice, like a `density` part.
    let form = reqwest::multipart::Form::new()
        .text(
            "params",
            json!({"kind": "plan", "params": {"points": 300}}).to_string(),
        )
        .text(
            "params",
            json!({"kind": "plan", "params": {"points": 5}}).to_string(),
        )
        .part("density", png_part(examples::png("gradient", 64).unwrap()));
    let p = problem(post_form(&app, form).await, 400).await;
    assert_eq!(p["field"], "params", "{p:#}");
    let list = get_json(&app, "/v1/jobs").await;
    assert_eq!(
        list["jobs"].as_array().unwrap().len(),
        0,
        "nothing enqueued"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_problems_carry_the_field_and_its_limit() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    // A number past f64 is a wrong value naming its field, as in POST
    // /v1/plans, not "malformed JSON" naming the body.
    for (body, field) in [
        (
            r#"{"kind":"plan","density_example":"gradient","params":{"omega":1e400}}"#,
            "params.omega",
        ),
        (r#"{"kind":"calibrate","omegas":[0.1,1e400]}"#, "omegas[1]"),
    ] {
        let p = problem(post_raw(&app, body).await, 422).await;
        assert_eq!(p["field"], field, "{body}: {p:#}");
        assert_eq!(p["limit"], "a finite IEEE-754 double", "{body}: {p:#}");
    }
    let plan =
        |params: Value| json!({"kind": "plan", "density_example": "gradient", "params": params});
    for (body, field, limit) in [
        (
            json!({"kind": "optimize", "scenario": "table", "generations": 0}),
            "generations",
            "1..=100000",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "population": 1}),
            "population",
            "2..=10000",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "k": 99}),
            "k",
            "1..=16",
        ),
        (
            json!({"kind": "optimize", "scenario": "table", "deadline_seconds": 0}),
            "deadline_seconds",
            "1..=21600 s",
        ),
        (
            json!({"kind": "plan", "density_example": "gradient", "example_size": 0}),
            "example_size",
            "1..=2048 px",
        ),
        (plan(json!({"points": 0})), "params.points", "1..=1000000"),
        (
            json!({"kind": "calibrate", "omegas": [2.0]}),
            "omegas",
            "[0, 1]",
        ),
        (
            json!({"kind": "calibrate", "alpha_beta": []}),
            "alpha_beta",
            "1..=64 values",
        ),
    ] {
        let p = problem(post(&app, body.clone()).await, 422).await;
        assert_eq!(p["field"], field, "{body}: {p:#}");
        assert_eq!(p["limit"], limit, "{body}: {p:#}");
    }
    // Objective objects: ranges inside the scenario carry theirs too, and
    // an array longer than its tuple is refused, not cut.
    let objective = |patch: Value| {
        let mut o = json!({"scenario": {"table": {}}, "lattice": 6,
            "terms": [{"term": "table_level", "weight": 1.0}]});
        for (k, v) in patch.as_object().unwrap() {
            o[k] = v.clone();
        }
        json!({"kind": "optimize", "generations": 1, "population": 2, "scenario": o})
    };
    for (body, field, limit) in [
        (
            objective(json!({"terms": [{"term": "table_level", "weight": -1.0}]})),
            "scenario.terms[0].weight",
            Some(">= 0, finite"),
        ),
        (
            objective(json!({"scenario": {"table": {"mass_kg": 0.0}}})),
            "scenario.scenario.table.mass_kg",
            None,
        ),
        (
            objective(json!({"cloth": {"k_base": 0.0}})),
            "scenario.cloth.k_base",
            None,
        ),
        // An interval limit is given whole, not cut at its space.
        (
            objective(json!({"initial_omega": 2.0})),
            "scenario.initial_omega",
            Some("[0, 1]"),
        ),
        // A body no cloth could hold is refused before it is enqueued (it
        // was accepted and failed in the solver).
        (
            objective(json!({"scenario": {"table": {"mass_kg": 1e308}}})),
            "scenario.scenario.table.mass_kg",
            Some("> 0 and <= 1000 kg"),
        ),
        (
            objective(json!({"initial_axis": [0.5, 0.5, 9.0]})),
            "scenario.initial_axis",
            None,
        ),
        (
            json!({"kind": "calibrate", "alpha_beta": [[1.0, 2.0, 3.0]]}),
            "alpha_beta[0]",
            None,
        ),
        (
            plan(json!({"points": 200, "boundaries": [[[10, 10, "junk"], [20, 20]]]})),
            "params.boundaries[0][0]",
            None,
        ),
    ] {
        let p = problem(post(&app, body.clone()).await, 422).await;
        assert!(
            p["field"].as_str().unwrap().starts_with(field),
            "{body}: {p:#}"
        );
        match limit {
            Some(l) => assert_eq!(p["limit"], l, "{body}: {p:#}"),
            None => assert!(
                p["limit"].as_str().is_some_and(|l| !l.is_empty()),
                "{body}: {p:#}"
            ),
        }
    }
    // The field is said once, not again by the library's own label.
    let p = problem(
        post(&app, plan(json!({"limits": {"max_stitch_mm": 0.1}}))).await,
        422,
    )
    .await;
    assert_eq!(p["field"], "params.limits.max_stitch_mm", "{p:#}");
    let detail = p["detail"].as_str().unwrap();
    assert_eq!(detail.matches("max_stitch_mm").count(), 1, "{p:#}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idempotency_key_is_one_key_of_at_most_255_characters() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let body = json!({"kind": "plan", "density_example": "gradient", "params": {"points": 50}});
    let r = app
        .client
        .post(app.url("/v1/jobs"))
        .header("content-type", "application/json")
        .header("Idempotency-Key", "\"a\"")
        .header("Idempotency-Key", "\"b\"")
        .body(body.to_string())
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["field"], "Idempotency-Key", "{p:#}");
    let r = app
        .client
        .post(app.url("/v1/jobs"))
        .header("content-type", "application/json")
        .header("Idempotency-Key", "k".repeat(300))
        .body(body.to_string())
        .send()
        .await
        .unwrap();
    let p = problem(r, 422).await;
    assert_eq!(p["field"], "Idempotency-Key", "{p:#}");
    assert_eq!(p["limit"], "1..=255 characters", "{p:#}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn list_query_problems_name_the_parameter() {
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    // A value outside a range or a set carries it as its limit.
    let page = Some("1..=100");
    for (query, status, field, limit) in [
        ("limit=abc", 422, "limit", page),
        ("limit=-1", 422, "limit", page),
        ("limit=0", 422, "limit", page),
        ("bogus=1", 400, "bogus", None),
        ("status=failed&status=canceled", 400, "status", None),
        (
            "status=bogus",
            422,
            "status",
            Some("one of enqueued, processing, succeeded, failed, canceled"),
        ),
        (
            "after=zzz",
            422,
            "after",
            Some("a job id (the `next` of the previous page)"),
        ),
    ] {
        let r = app
            .client
            .get(app.url(&format!("/v1/jobs?{query}")))
            .send()
            .await
            .unwrap();
        let p = problem(r, status).await;
        assert_eq!(p["field"], field, "{query}: {p:#}");
        if let Some(limit) = limit {
            assert_eq!(p["limit"], limit, "{query}: {p:#}");
        }
    }
    let ok = app
        .client
        .get(app.url("/v1/jobs?limit=5&status=failed"))
        .send()
        .await
        .unwrap();
    assert_eq!(ok.status(), 200);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plan_job_result_notes_swapped_maps() {
    // As `POST /v1/plans` does: uploads of the other kind are planned as
    // given, and the result says which part looks like the other kind.
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let form = reqwest::multipart::Form::new()
        .text(
            "params",
            json!({"kind": "plan", "params": {"points": 300, "seed": 3}}).to_string(),
        )
        .part(
            "density",
            png_part(examples::png("circles-tangent", 64).unwrap()),
        )
        .part("direction", png_part(examples::png("circles", 64).unwrap()));
    let id = succeeded(&app, post_form(&app, form).await).await;
    let r = get_json(&app, &format!("/v1/jobs/{id}/result")).await;
    let maps = &r["summary"]["maps"];
    let dn = maps["density"]["note"].as_str().unwrap_or_default();
    assert!(dn.contains("looks like a direction map"), "{r:#}");
    let rn = maps["direction"]["note"].as_str().unwrap_or_default();
    assert!(rn.contains("grey image"), "{r:#}");
    // Maps of the right kind carry no note, and no direction map no entry.
    let plain = json!({"kind": "plan", "density_example": "gradient",
        "params": {"points": 300, "seed": 3}});
    let id = succeeded(&app, post(&app, plain).await).await;
    let r = get_json(&app, &format!("/v1/jobs/{id}/result")).await;
    assert!(r["summary"]["maps"]["density"]["note"].is_null(), "{r:#}");
    assert!(r["summary"]["maps"]["direction"].is_null(), "{r:#}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_jobs_refused_machine_file_answers_as_the_synchronous_plans() {
    // A 100 mm fabric in a 50 mm hoop: the plan stands, its DST is refused
    // with advice the API can act on (no library override), and its URL
    // says so with a 422, as GET /v1/plans/{id}/stitches.dst does.
    let app = spawn_app(|c| c.jobs = fast_config()).await;
    let body = json!({"kind": "plan", "density_example": "flat",
        "params": {"points": 300, "seed": 2,
                   "limits": {"hoop_width_mm": 50.0, "hoop_height_mm": 50.0}}});
    let id = succeeded(&app, post(&app, body).await).await;
    let r = get_json(&app, &format!("/v1/jobs/{id}/result")).await;
    let refused = r["summary"]["dst_refused"].as_str().unwrap_or_default();
    assert!(
        refused.contains("hoop") && refused.contains("params.limits"),
        "{r:#}"
    );
    assert!(!refused.contains("allow_limit_violations"), "{r:#}");
    let res = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/result/stitches.dst")))
        .send()
        .await
        .unwrap();
    let p = problem(res, 422).await;
    assert_eq!(p["code"], "export_refused", "{p:#}");
    // Other missing artefacts stay 404.
    let res = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/result/nothing.png")))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 404);
    app.stop().await;
}
