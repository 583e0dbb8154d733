//! `POST /v1/plans` and the plan's representations: bad input of every kind
//! (each a 4xx problem naming the field and the limit, the server staying
//! up), the happy paths (multipart and JSON), caching, persistence across a
//! restart, refused machine files, saturation, the deadline and graceful
//! shutdown.
//!
//! Expectations are independent of the handler: plans are compared with
//! the library's own `pipeline::plan` on the same inputs, DST files are
//! read back with `export::dst::read`, PNGs with the `image` crate.

use crate::api_support::{TestApp, problem, spawn_app, spawn_app_in};
use anistitch::maps::examples;
use anistitch::pipeline::{PlanDocument, PlanParams};
use reqwest::multipart::{Form, Part};
use serde_json::{Value, json};
use std::time::{Duration, Instant};

fn png(name: &str, size: u32) -> Vec<u8> {
    examples::png(name, size).unwrap()
}

fn part(bytes: Vec<u8>, mime: &str) -> Part {
    Part::bytes(bytes).file_name("f").mime_str(mime).unwrap()
}

fn params_part(v: &Value) -> Part {
    Part::text(v.to_string())
        .mime_str("application/json")
        .unwrap()
}

/// A small, quick multipart request: 64 px circles, 300 points.
fn small_form(params: Value) -> Form {
    Form::new()
        .part("density", part(png("circles", 64), "image/png"))
        .part("params", params_part(&params))
}

async fn post_form(app: &TestApp, form: Form) -> reqwest::Response {
    app.client
        .post(app.url("/v1/plans"))
        .multipart(form)
        .send()
        .await
        .unwrap()
}

async fn post_json(app: &TestApp, body: Value) -> reqwest::Response {
    app.client
        .post(app.url("/v1/plans"))
        .json(&body)
        .send()
        .await
        .unwrap()
}

/// A 422 problem naming `field`; returns the document.
async fn invalid(res: reqwest::Response, field: &str) -> Value {
    let p = problem(res, 422).await;
    assert_eq!(p["field"], field, "{p}");
    p
}

/// The server still plans after bad input.
async fn still_up(app: &TestApp) {
    let r = post_form(app, small_form(json!({"points": 50, "seed": 1}))).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut v = (data.len() as u32).to_be_bytes().to_vec();
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    v.extend_from_slice(&body);
    v.extend_from_slice(&crc32(&body).to_be_bytes());
    v
}

/// A valid-looking PNG that declares `w`×`h` gray pixels and carries a
/// tiny deflate stream: decoding it would allocate w·h bytes.
fn bomb(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    let mut v = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    v.extend(chunk(b"IHDR", &ihdr));
    // zlib header + an empty stored block: garbage beyond the header.
    v.extend(chunk(
        b"IDAT",
        &[0x78, 0x9C, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    v.extend(chunk(b"IEND", &[]));
    v
}

// ------------------------------------------------------------ bad input ----

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn not_a_png_is_422_naming_density() {
    let app = spawn_app(|_| {}).await;
    let form = Form::new().part("density", part(b"GIF89a nope".to_vec(), "image/png"));
    let p = invalid(post_form(&app, form).await, "density").await;
    assert_eq!(p["code"], "not_png");
    assert_eq!(p["limit"], "a PNG image");
    let form = Form::new()
        .part("density", part(png("flat", 32), "image/png"))
        .part("direction", part(b"\x89PNG".to_vec(), "image/png"));
    invalid(post_form(&app, form).await, "direction").await;
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn truncated_png_is_422_corrupt() {
    let app = spawn_app(|_| {}).await;
    let full = png("circles", 64);
    let form = Form::new().part(
        "density",
        part(full[..full.len() / 2].to_vec(), "image/png"),
    );
    let p = invalid(post_form(&app, form).await, "density").await;
    assert_eq!(p["code"], "corrupt_png", "{p}");
    assert_eq!(p["limit"], "a PNG image", "{p}");
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn decompression_bomb_is_refused_from_its_header() {
    let app = spawn_app(|_| {}).await;
    let t0 = Instant::now();
    let form = Form::new().part("density", part(bomb(100_000, 100_000), "image/png"));
    let p = invalid(post_form(&app, form).await, "density").await;
    assert_eq!(p["code"], "image_too_large");
    assert_eq!(p["limit"], "2048x2048 px", "{p}");
    assert!(p["detail"].as_str().unwrap().contains("100000x100000"));
    // Refused from the header: no 10 GB allocation, no time spent.
    assert!(t0.elapsed() < Duration::from_secs(2));
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn missing_density_part_is_422() {
    let app = spawn_app(|_| {}).await;
    let form = Form::new().part("params", params_part(&json!({"points": 10})));
    let p = invalid(post_form(&app, form).await, "density").await;
    assert_eq!(p["code"], "missing_part");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_part_is_422_naming_it() {
    let app = spawn_app(|_| {}).await;
    let form = small_form(json!({})).part("colour", part(b"red".to_vec(), "text/plain"));
    let p = invalid(post_form(&app, form).await, "colour").await;
    assert_eq!(p["code"], "unknown_part");
    assert!(p["detail"].as_str().unwrap().contains("`colour`"));
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicate_part_is_422() {
    let app = spawn_app(|_| {}).await;
    let form = small_form(json!({})).part("density", part(png("flat", 8), "image/png"));
    let p = invalid(post_form(&app, form).await, "density").await;
    assert_eq!(p["code"], "duplicate_part");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_key_given_twice_is_422_naming_the_key_and_the_rule() {
    // As the jobs endpoint answers: the repeated key's own path, and the
    // rule it broke, at any depth and in either body form.
    let app = spawn_app(|_| {}).await;
    for (raw, field) in [
        (
            r#"{"density_example":"flat","params":{"points":200,"points":300}}"#,
            "params.points",
        ),
        (
            r#"{"density_example":"flat","params":{"limits":{"max_stitch_mm":10,"max_stitch_mm":11}}}"#,
            "params.limits.max_stitch_mm",
        ),
        (
            r#"{"density_example":"flat","density_example":"circles"}"#,
            "density_example",
        ),
    ] {
        let r = app
            .client
            .post(app.url("/v1/plans"))
            .header("content-type", "application/json")
            .body(raw)
            .send()
            .await
            .unwrap();
        let p = invalid(r, field).await;
        assert_eq!(p["limit"], "each field at most once", "{raw}: {p}");
        assert!(
            p["detail"].as_str().unwrap().contains("duplicate field"),
            "{p}"
        );
    }
    let form = Form::new()
        .part("density", part(png("circles", 64), "image/png"))
        .part(
            "params",
            Part::text(r#"{"points":200,"seed":1,"points":100}"#)
                .mime_str("application/json")
                .unwrap(),
        );
    let p = invalid(post_form(&app, form).await, "params.points").await;
    assert_eq!(p["limit"], "each field at most once", "{p}");
    // One field under two names (`radius` is an alias of `radius_mm`):
    // named too, in JSON and in a params part.
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "application/json")
        .body(r#"{"density_example":"flat","params":{"points":100,"radius":3,"radius_mm":4}}"#)
        .send()
        .await
        .unwrap();
    let p = invalid(r, "params.radius_mm").await;
    assert_eq!(p["limit"], "each field at most once", "{p}");
    let form = Form::new()
        .part("density", part(png("circles", 64), "image/png"))
        .part(
            "params",
            Part::text(r#"{"radius_mm":4,"points":100,"radius":3}"#)
                .mime_str("application/json")
                .unwrap(),
        );
    // serde names the field by its own name, whichever came second.
    let p = invalid(post_form(&app, form).await, "params.radius_mm").await;
    assert_eq!(p["limit"], "each field at most once", "{p}");
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_name_field_of_the_wrong_type_is_422_listing_the_names() {
    // Valid JSON with null, a number or an array where a planner, sampler
    // or cost name belongs: the field and the names it takes, never
    // "malformed JSON" about the body.
    let app = spawn_app(|_| {}).await;
    for (value, field, names) in [
        ("null", "planner", ["tree", "tsp"].as_slice()),
        ("5", "planner", &["tree", "tsp"]),
        ("[]", "sampling", &["dither", "stratified", "cvt"]),
        ("{}", "cost", &["thesis", "length"]),
    ] {
        let raw =
            format!(r#"{{"density_example":"flat","params":{{"points":200,"{field}":{value}}}}}"#);
        let r = app
            .client
            .post(app.url("/v1/plans"))
            .header("content-type", "application/json")
            .body(raw.clone())
            .send()
            .await
            .unwrap();
        let want = format!("params.{field}");
        let p = invalid(r, &want).await;
        let limit = p["limit"].as_str().unwrap_or_default();
        for name in names {
            assert!(limit.contains(&format!("`{name}`")), "{raw}: {p}");
        }
        // The multipart params part answers the same.
        let form = Form::new()
            .part("density", part(png("flat", 32), "image/png"))
            .part(
                "params",
                Part::text(format!(r#"{{"points":200,"{field}":{value}}}"#))
                    .mime_str("application/json")
                    .unwrap(),
            );
        let p = invalid(post_form(&app, form).await, &want).await;
        assert_eq!(p["limit"].as_str(), Some(limit), "{p}");
    }
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nan_and_infinite_numbers_are_422_naming_the_field() {
    let app = spawn_app(|_| {}).await;
    // JSON has no NaN: a client sends a string, or an overflowing literal.
    let p = invalid(
        post_form(&app, small_form(json!({"omega": "NaN"}))).await,
        "params.omega",
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("NaN"), "{p}");
    let form = Form::new()
        .part("density", part(png("flat", 32), "image/png"))
        .part(
            "params",
            Part::text(r#"{"limits": {"max_stitch_mm": 1e999}}"#)
                .mime_str("application/json")
                .unwrap(),
        );
    let p = invalid(post_form(&app, form).await, "params.limits.max_stitch_mm").await;
    assert_eq!(p["limit"], "a finite IEEE-754 double");
    // Same in the JSON body variant.
    let r = post_json(
        &app,
        json!({"density_example": "flat", "params": {"alpha": "Infinity"}}),
    )
    .await;
    invalid(r, "params.alpha").await;
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_of_range_numbers_name_the_field_and_the_limit() {
    let app = spawn_app(|_| {}).await;
    let p = invalid(
        post_form(&app, small_form(json!({"omega": 1.5}))).await,
        "params.omega",
    )
    .await;
    assert!(p["limit"].as_str().unwrap().starts_with("[0, 1]"), "{p}");
    let p = invalid(
        post_form(&app, small_form(json!({"limits": {"max_stitch_mm": 50}}))).await,
        "params.limits.max_stitch_mm",
    )
    .await;
    assert_eq!(p["limit"], "0.5..=12.7");
    let p = invalid(
        post_form(&app, small_form(json!({"radius_mm": 0}))).await,
        "params.radius_mm",
    )
    .await;
    assert_eq!(p["limit"], "(0, 100] mm");
    invalid(
        post_form(&app, small_form(json!({"points": -3}))).await,
        "params.points",
    )
    .await;
    let p = invalid(
        post_form(&app, small_form(json!({"points": 0}))).await,
        "params.points",
    )
    .await;
    assert!(p["limit"].is_string());
    let p = invalid(
        post_form(
            &app,
            small_form(json!({"fabric_mm": {"width_mm": -5, "height_mm": 100}})),
        )
        .await,
        "params.fabric_mm",
    )
    .await;
    assert!(p["limit"].as_str().unwrap().contains("10000] mm"), "{p}");
    assert!(
        !p["detail"]
            .as_str()
            .unwrap()
            .contains("fabric_mm: fabric_mm"),
        "{p}"
    );
    let p = invalid(
        post_form(
            &app,
            small_form(json!({"fabric_mm": {"width_mm": 1e-300, "height_mm": 100}})),
        )
        .await,
        "params.fabric_mm",
    )
    .await;
    assert!(p["limit"].as_str().unwrap().contains("[0.1, 10000]"), "{p}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn absurd_point_counts_are_422() {
    let app = spawn_app(|c| c.limits.max_points = 50_000).await;
    // More than one point per pixel of the map.
    let form = Form::new()
        .part("density", part(png("circles", 16), "image/png"))
        .part("params", params_part(&json!({"points": 5000})));
    let p = invalid(post_form(&app, form).await, "params.points").await;
    assert_eq!(p["code"], "too_many_points");
    assert!(p["limit"].as_str().unwrap().contains("256"), "{p}");
    // More than the server allows, refused before any decoding.
    let p = invalid(
        post_form(&app, small_form(json!({"points": 10_000_000}))).await,
        "params.points",
    )
    .await;
    assert_eq!(p["limit"], "1..=50000");
    // Zero names this server's range too, not the library's.
    let p = invalid(
        post_form(&app, small_form(json!({"points": 0}))).await,
        "params.points",
    )
    .await;
    assert_eq!(p["limit"], "1..=50000");
    // Unknown fields inside the fabric are refused like any other.
    let p = invalid(
        post_json(
            &app,
            json!({"density_example": "flat", "params": {"points": 50, "fabric_mm": {"width_mm": 50, "height_mm": 50, "x": 1}}}),
        )
        .await,
        "params.fabric_mm.x",
    )
    .await;
    assert_eq!(p["code"], "unknown_field");
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_fields_are_422_naming_the_path() {
    let app = spawn_app(|_| {}).await;
    let p = invalid(
        post_form(&app, small_form(json!({"colour": "red"}))).await,
        "params.colour",
    )
    .await;
    assert_eq!(p["code"], "unknown_field");
    invalid(
        post_form(&app, small_form(json!({"limits": {"speed": 3}}))).await,
        "params.limits.speed",
    )
    .await;
    invalid(
        post_json(&app, json!({"density_example": "flat", "colour": 1})).await,
        "colour",
    )
    .await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arrays_are_not_objects() {
    // serde's derive reads a struct from an array of its fields in order;
    // the schema says object, and so does the service.
    let app = spawn_app(|_| {}).await;
    let p = invalid(
        post_form(&app, small_form(json!([300, "dither"]))).await,
        "params",
    )
    .await;
    assert!(
        p["detail"].as_str().unwrap().contains("a JSON object"),
        "{p}"
    );
    invalid(
        post_json(&app, json!([null, "flat", null, null, 64, {"points": 20}])).await,
        "body",
    )
    .await;
    // A request wrapped in an array is blamed on the body, not on `[0]`.
    let p = invalid(
        post_json(&app, json!([{"density_example": "flat"}])).await,
        "body",
    )
    .await;
    assert_eq!(p["limit"], "a JSON object", "{p}");
    invalid(
        post_json(
            &app,
            json!({"density_example": "flat", "params": {"points": 50, "fabric_mm": [50, 50]}}),
        )
        .await,
        "params.fabric_mm",
    )
    .await;
    // Arrays where the schema has arrays still read.
    let r = post_json(
        &app,
        json!({"density_example": "flat", "params": {"points": 50, "boundaries": [[[10, 10], [20, 20]]]}}),
    )
    .await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_huge_unknown_key_gives_a_bounded_problem() {
    let app = spawn_app(|_| {}).await;
    // 300 000 characters of key: the problem quotes it in its detail and
    // names it as the field, and must not grow with it.
    let key = "k".repeat(300_000);
    let mut params = serde_json::Map::new();
    params.insert(key.clone(), json!(1));
    let res = post_form(&app, small_form(Value::Object(params))).await;
    assert_eq!(res.status(), 422);
    let body = res.bytes().await.unwrap();
    assert!(body.len() < 4_000, "problem of {} bytes", body.len());
    let p: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(p["code"], "unknown_field");
    let field = p["field"].as_str().unwrap();
    assert!(field.starts_with("params.kkkk"), "{field}");
    assert!(field.ends_with("more bytes)"), "{field}");
    let detail = p["detail"].as_str().unwrap();
    assert!(detail.chars().count() < 2_100, "{}", detail.len());
    assert!(detail.ends_with("more bytes)"), "{detail}");
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wrong_enum_values_are_422() {
    let app = spawn_app(|_| {}).await;
    let p = invalid(
        post_form(&app, small_form(json!({"planner": "forest"}))).await,
        "params.planner",
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("forest"));
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn broken_json_is_400() {
    let app = spawn_app(|_| {}).await;
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "application/json")
        .body(r#"{"density_example": "flat", "params": {"#)
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["code"], "malformed_json");
    assert_eq!(p["field"], "body");
    let form = Form::new()
        .part("density", part(png("flat", 16), "image/png"))
        .part("params", Part::text("{points: 3}"));
    let p = problem(post_form(&app, form).await, 400).await;
    assert_eq!(p["field"], "params");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_sent_as_multipart_is_400() {
    let app = spawn_app(|_| {}).await;
    // The Content-Type says multipart, the body is JSON.
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "multipart/form-data; boundary=XYZ")
        .body(r#"{"density_example": "flat"}"#)
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["code"], "bad_multipart");
    // Multipart without a boundary.
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "multipart/form-data")
        .body("x")
        .send()
        .await
        .unwrap();
    problem(r, 400).await;
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn multipart_sent_as_json_is_400() {
    let app = spawn_app(|_| {}).await;
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "application/json")
        .body("--XYZ\r\ncontent-disposition: form-data; name=\"density\"\r\n\r\nPNG\r\n--XYZ--\r\n")
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["code"], "malformed_json");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn other_content_types_are_415() {
    let app = spawn_app(|_| {}).await;
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "text/plain")
        .body("density=circles")
        .send()
        .await
        .unwrap();
    let p = problem(r, 415).await;
    assert_eq!(p["field"], "content-type");
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .body("x")
        .send()
        .await
        .unwrap();
    problem(r, 415).await;
    // A compressed body is refused, not read as it came: valid JSON sent
    // labelled `br` (it used to be planned) and gzip bytes (they used to
    // be 400 malformed JSON), to plans and to jobs alike.
    let plain = json!({"density_example": "circles", "params": {"points": 50}}).to_string();
    let gz = [0x1fu8, 0x8b, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x03];
    for (path, coding, body) in [
        ("/v1/plans", "br", plain.clone().into_bytes()),
        ("/v1/plans", "gzip", gz.to_vec()),
        ("/v1/jobs", "identity, gzip", plain.clone().into_bytes()),
    ] {
        let r = app
            .client
            .post(app.url(path))
            .header("content-type", "application/json")
            .header("content-encoding", coding)
            .body(body)
            .send()
            .await
            .unwrap();
        assert_eq!(
            r.headers()["accept-encoding"],
            "identity",
            "{path} {coding}"
        );
        let p = problem(r, 415).await;
        assert_eq!(p["field"], "content-encoding", "{path} {coding}");
    }
    // Two media types: which one is meant is a guess (the first won).
    for path in ["/v1/plans", "/v1/jobs"] {
        let r = app
            .client
            .post(app.url(path))
            .header("content-type", "application/json")
            .header("content-type", "text/plain")
            .body("{}")
            .send()
            .await
            .unwrap();
        let p = problem(r, 400).await;
        assert_eq!(p["field"], "content-type", "{path}");
    }
    // `identity` is no coding at all.
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "application/json")
        .header("content-encoding", "identity")
        .body(plain)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn empty_body_is_400() {
    let app = spawn_app(|_| {}).await;
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "application/json")
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["code"], "empty_body");
    // An empty multipart body.
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "multipart/form-data; boundary=XYZ")
        .send()
        .await
        .unwrap();
    problem(r, 400).await;
    // So has a well-formed multipart body without parts.
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .header("content-type", "multipart/form-data; boundary=XYZ")
        .body("--XYZ--\r\n")
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["code"], "empty_body");
    app.stop().await;
}

/// Send `head` (request line and headers, `Connection: close` added) and
/// `body` on a raw connection; returns the status and the problem body.
/// Raw, because a client still writing a body the server has refused may
/// see the connection reset before it reads the answer.
async fn raw_post(app: &TestApp, head: &str, body: &[u8]) -> (u16, String, Value) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let addr = app.base.trim_start_matches("http://");
    let mut conn = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("{head}\r\nhost: {addr}\r\nconnection: close\r\n\r\n");
    conn.write_all(req.as_bytes()).await.unwrap();
    conn.write_all(body).await.unwrap();
    let mut out = Vec::new();
    tokio::time::timeout(Duration::from_secs(30), conn.read_to_end(&mut out))
        .await
        .unwrap()
        .unwrap();
    let text = String::from_utf8_lossy(&out).to_string();
    let (headers, payload) = text.split_once("\r\n\r\n").unwrap();
    let status: u16 = headers.split(' ').nth(1).unwrap().parse().unwrap();
    let ct = headers
        .lines()
        .find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("content-type: ")
                .map(str::to_string)
        })
        .unwrap_or_default();
    (
        status,
        ct,
        serde_json::from_str(payload).unwrap_or(Value::Null),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_body_is_413_problem() {
    let app = spawn_app(|c| c.limits.max_body_bytes = 64 * 1024).await;
    // A declared length over the limit is refused before any body is read.
    for ct in ["multipart/form-data; boundary=XYZ", "application/json"] {
        let head = format!(
            "POST /v1/plans HTTP/1.1\r\ncontent-type: {ct}\r\ncontent-length: {}",
            200 * 1024
        );
        let (status, media, p) = raw_post(&app, &head, b"").await;
        assert_eq!(
            (status, media.as_str()),
            (413, "application/problem+json"),
            "{p}"
        );
        assert_eq!(p["code"], "payload_too_large");
        assert_eq!(p["field"], "body");
        assert_eq!(p["limit"], "65536 bytes", "{p}");
    }
    // Chunked (no declared length): refused once the limit is passed, by
    // the JSON reader and by the multipart reader, on both endpoints that
    // take uploads.
    let json_body = json!({"density_png": "A".repeat(70_000)}).to_string();
    let mut multipart =
        b"--XYZ\r\ncontent-disposition: form-data; name=\"density\"\r\n\r\n".to_vec();
    multipart.extend(vec![b'x'; 70_000]);
    for (path, ct, body) in [
        (
            "/v1/plans",
            "application/json",
            json_body.clone().into_bytes(),
        ),
        (
            "/v1/plans",
            "multipart/form-data; boundary=XYZ",
            multipart.clone(),
        ),
        ("/v1/jobs", "application/json", json_body.into_bytes()),
        ("/v1/jobs", "multipart/form-data; boundary=XYZ", multipart),
    ] {
        // Chunks up to just past the limit; the rest is never needed.
        let mut chunked = Vec::new();
        for c in body[..65 * 1024 + 100].chunks(8192) {
            chunked.extend(format!("{:x}\r\n", c.len()).as_bytes());
            chunked.extend(c);
            chunked.extend(b"\r\n");
        }
        let head =
            format!("POST {path} HTTP/1.1\r\ncontent-type: {ct}\r\ntransfer-encoding: chunked");
        let (status, media, p) = raw_post(&app, &head, &chunked).await;
        assert_eq!(
            (status, media.as_str()),
            (413, "application/problem+json"),
            "{path} {ct}: {p}"
        );
        assert_eq!(p["limit"], "65536 bytes", "{p}");
    }
    still_up(&app).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn self_intersecting_boundary_is_422_naming_it() {
    let app = spawn_app(|_| {}).await;
    let bowtie = json!([[10, 10], [50, 50], [50, 10], [10, 50]]);
    let ok = json!([[20, 20], [80, 20]]);
    let p = invalid(
        post_form(&app, small_form(json!({"boundaries": [ok, bowtie]}))).await,
        "params.boundaries[1]",
    )
    .await;
    assert_eq!(p["limit"], "no self-intersection");
    let p = invalid(
        post_form(&app, small_form(json!({"boundaries": [[[1, 1]]]}))).await,
        "params.boundaries[0]",
    )
    .await;
    assert_eq!(p["limit"], "at least 2 points per polyline");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nan_boundary_is_422_naming_the_coordinate() {
    let app = spawn_app(|_| {}).await;
    let p = invalid(
        post_form(
            &app,
            small_form(json!({"boundaries": [[[10, 10], ["NaN", 20]]]})),
        )
        .await,
        "params.boundaries[0][1][0]",
    )
    .await;
    assert_eq!(p["code"], "invalid_parameter");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_variant_checks_its_maps() {
    let app = spawn_app(|_| {}).await;
    invalid(post_json(&app, json!({"params": {}})).await, "density_png").await;
    let p = invalid(
        post_json(&app, json!({"density_example": "tartan"})).await,
        "density_example",
    )
    .await;
    assert!(p["limit"].as_str().unwrap().contains("circles"));
    // A direction example is not a density map.
    let p = invalid(
        post_json(&app, json!({"density_example": "radial"})).await,
        "density_example",
    )
    .await;
    assert_eq!(p["code"], "wrong_example_kind");
    invalid(
        post_json(
            &app,
            json!({"density_example": "flat", "density_png": "AAAA"}),
        )
        .await,
        "density_example",
    )
    .await;
    let p = invalid(
        post_json(&app, json!({"density_png": "not base64 at all!"})).await,
        "density_png",
    )
    .await;
    assert_eq!(p["code"], "bad_base64");
    assert!(
        p["limit"].as_str().is_some_and(|l| l.contains("base64")),
        "{p}"
    );
    let p = invalid(
        post_json(
            &app,
            json!({"density_example": "flat", "example_size": 100000}),
        )
        .await,
        "example_size",
    )
    .await;
    assert_eq!(p["limit"], "1..=2048 px");
    // A size for example maps when none is named would be ignored: refused.
    let flat = base64_png(png("flat", 32));
    let p = invalid(
        post_json(&app, json!({"density_png": flat, "example_size": 64})).await,
        "example_size",
    )
    .await;
    assert!(
        p["limit"].as_str().unwrap().contains("density_example"),
        "{p}"
    );
    // Base64 of something that is not a PNG names the base64 field.
    let p = invalid(
        post_json(&app, json!({"density_png": "R0lGODlh"})).await,
        "density_png",
    )
    .await;
    assert_eq!(p["code"], "not_png");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn blank_density_map_is_422() {
    let app = spawn_app(|_| {}).await;
    let white = image::GrayImage::from_pixel(16, 16, image::Luma([255]));
    let mut bytes = Vec::new();
    image::DynamicImage::ImageLuma8(white)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
    let form = Form::new().part("density", part(bytes, "image/png"));
    let p = invalid(post_form(&app, form).await, "density").await;
    assert_eq!(p["code"], "invalid_map");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_and_malformed_plan_ids_are_404() {
    let app = spawn_app(|_| {}).await;
    let unknown = uuid::Uuid::now_v7();
    for path in [
        format!("/v1/plans/{unknown}"),
        format!("/v1/plans/{unknown}/stitches.dst"),
        "/v1/plans/not-a-uuid".to_string(),
        "/v1/plans/not-a-uuid/preview.png".to_string(),
        "/v1/plans/-1".to_string(),
        format!("/v1/plans/{unknown}/stitches.gif"),
        // Ids and file names that do not decode as UTF-8 name no plan.
        "/v1/plans/%FF".to_string(),
        format!("/v1/plans/{unknown}/%C3%28.dst"),
        "/v1/jobs/%FF".to_string(),
        "/v1/jobs/%FF/events".to_string(),
    ] {
        let r = app.client.get(app.url(&path)).send().await.unwrap();
        let p = problem(r, 404).await;
        assert_eq!(p["code"], "not_found", "{path}");
    }
    let r = app
        .client
        .delete(app.url(&format!("/v1/plans/{unknown}")))
        .send()
        .await
        .unwrap();
    problem(r, 405).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn target_scr_or_omega_from_blue_without_a_direction_map_is_422() {
    let app = spawn_app(|_| {}).await;
    // Both read the direction map; without one the request cannot mean
    // what it says, so neither may quietly plan isotropically.
    for (params, field) in [
        (
            json!({"points": 100, "target_scr": 0.5}),
            "params.target_scr",
        ),
        (
            json!({"points": 100, "omega_from_blue": true}),
            "params.omega_from_blue",
        ),
    ] {
        let p = invalid(post_form(&app, small_form(params)).await, field).await;
        assert!(
            p["detail"].as_str().unwrap().contains("direction map"),
            "{p}"
        );
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deadline_cancels_the_work_and_answers_a_problem() {
    let app = spawn_app(|c| c.limits.plan_timeout = Duration::from_millis(150)).await;
    let form = Form::new()
        .part("density", part(png("circles", 512), "image/png"))
        .part("params", params_part(&json!({"points": 20000, "seed": 1})));
    let t0 = Instant::now();
    let p = invalid(post_form(&app, form).await, "params").await;
    assert_eq!(p["code"], "deadline_exceeded");
    assert!(p["limit"].as_str().unwrap().contains("0.15 s"), "{p}");
    // The cancel flag stops the work: the slot is free long before the
    // plan could have finished (uncancelled it takes 2–3 s in the test
    // profile on 2 cores).
    let answered = Instant::now();
    assert!(
        answered - t0 < Duration::from_secs(1),
        "the answer waited for the work"
    );
    while app.state.cpu.running() > 0 {
        assert!(
            answered.elapsed() < Duration::from_millis(1500),
            "work not cancelled"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    app.stop().await;
}

// ----------------------------------------------------------- happy paths ----

fn media(r: &reqwest::Response) -> String {
    r.headers()["content-type"].to_str().unwrap().to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn multipart_plan_serves_every_representation() {
    let app = spawn_app(|_| {}).await;
    let density = png("circles", 128);
    let direction = png("circles-tangent", 128);
    let params = json!({"points": 600, "seed": 4, "omega": 0.2});
    let form = Form::new()
        .part("density", part(density.clone(), "image/png"))
        .part("direction", part(direction.clone(), "image/png"))
        .part("params", params_part(&params));
    let r = post_form(&app, form).await;
    assert_eq!(r.status(), 201);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    assert_eq!(media(&r), "application/json");
    let v: Value = r.json().await.unwrap();
    let id = v["id"].as_str().unwrap();
    assert_eq!(location, format!("/v1/plans/{id}"));
    assert_eq!(uuid::Uuid::parse_str(id).unwrap().get_version_num(), 7);
    assert!(v["stats"]["scr"].as_f64().unwrap() >= 0.0, "{v}");
    assert_eq!(v["params"]["points"], 600);
    assert_eq!(v["maps"]["density"]["width_px"], 128);
    assert_eq!(v["maps"]["direction"]["source"], "upload");
    // Maps of their own kind carry no note.
    assert!(v["maps"]["density"].get("note").is_none(), "{v}");
    assert!(v["maps"]["direction"].get("note").is_none(), "{v}");

    // The library, given the same bytes and parameters, makes the same plan.
    let fabric = anistitch::FabricSize::default();
    let lim = anistitch::DecodeLimits::default();
    let d = anistitch::DensityMap::from_png(&density, fabric, &lim).unwrap();
    let dir = anistitch::DirectionMap::from_png(&direction, fabric, &lim).unwrap();
    let want: PlanParams = serde_json::from_value(params).unwrap();
    let expected = anistitch::pipeline::plan(
        &d,
        Some(&dir),
        &want,
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap();

    let expect = [
        ("plan_json", "application/json"),
        ("stitches_dst", "application/x-dst"),
        ("stitches_pes", "application/x-pes"),
        ("stitches_exp", "application/x-exp"),
        ("stitches_jef", "application/x-jef"),
        ("stitches_csv", "text/csv"),
        ("stitches_svg", "image/svg+xml"),
        ("preview_png", "image/png"),
        ("reversed_map_png", "image/png"),
    ];
    for (key, mt) in expect {
        let href = v["links"][key].as_str().unwrap_or_else(|| panic!("{key}"));
        let r = app.client.get(app.url(href)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{href}");
        assert_eq!(media(&r), mt, "{href}");
        let name = href.rsplit('/').next().unwrap();
        let cd = r.headers()["content-disposition"].to_str().unwrap();
        // The whole id: its leading digits are a clock shared by the plans
        // of a minute.
        assert_eq!(
            cd,
            format!(
                "attachment; filename=\"{}-{name}\"",
                v["id"].as_str().unwrap()
            ),
        );
        let cc = r.headers()["cache-control"].to_str().unwrap();
        assert!(cc.contains("immutable") && cc.contains("max-age="), "{cc}");
        let etag = r.headers()["etag"].to_str().unwrap().to_string();
        let bytes = r.bytes().await.unwrap();
        match key {
            "plan_json" => {
                let doc = PlanDocument::from_json(&bytes).unwrap();
                assert_eq!(doc, expected);
                assert_eq!(serde_json::to_value(&doc.stats).unwrap(), v["stats"]);
            }
            "stitches_dst" => {
                let design = anistitch::export::dst::read(&bytes).unwrap();
                assert_eq!(
                    design.record_counts().stitch_records as u64,
                    v["stats"]["needle"]["stitches"].as_u64().unwrap()
                );
            }
            "stitches_svg" => assert!(String::from_utf8_lossy(&bytes).contains("<svg")),
            "stitches_csv" => assert!(std::str::from_utf8(&bytes).is_ok()),
            "preview_png" | "reversed_map_png" => {
                image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).unwrap();
            }
            _ => assert!(!bytes.is_empty()),
        }
        // Revalidation: 304 without a body.
        let r = app
            .client
            .get(app.url(href))
            .header("if-none-match", &etag)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 304, "{href}");
        assert!(r.bytes().await.unwrap().is_empty());
    }
    // The listed files are exactly the representations, none refused.
    let names: Vec<&str> = v["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            assert!(f["refused"].is_null(), "{f}");
            f["name"].as_str().unwrap()
        })
        .collect();
    assert_eq!(names.len(), 9);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_plan_with_examples_or_base64_matches_multipart() {
    use base64::Engine;
    let app = spawn_app(|_| {}).await;
    let params = json!({"points": 300, "seed": 2, "planner": "tsp"});
    let r = post_json(
        &app,
        json!({"density_example": "gradient", "example_size": 64, "params": params}),
    )
    .await;
    assert_eq!(r.status(), 201);
    let by_name: Value = r.json().await.unwrap();
    assert_eq!(by_name["maps"]["density"]["source"], "example:gradient");
    assert!(by_name["maps"]["direction"].is_null());
    // No direction map: no reversed map, and its URL is a 404 problem.
    assert!(by_name["links"].get("reversed_map_png").is_none());
    let r = app
        .client
        .get(app.url(&format!(
            "/v1/plans/{}/reversed-map.png",
            by_name["id"].as_str().unwrap()
        )))
        .send()
        .await
        .unwrap();
    problem(r, 404).await;

    let b64 = base64::engine::general_purpose::STANDARD.encode(png("gradient", 64));
    let r = post_json(&app, json!({"density_png": b64, "params": params})).await;
    assert_eq!(r.status(), 201);
    let by_bytes: Value = r.json().await.unwrap();
    let form = Form::new()
        .part("density", part(png("gradient", 64), "image/png"))
        .part("params", params_part(&params));
    let by_form: Value = post_form(&app, form).await.json().await.unwrap();
    let plan_of = |v: &Value| {
        let href = v["links"]["plan_json"].as_str().unwrap().to_string();
        let c = app.client.clone();
        let url = app.url(&href);
        async move { c.get(url).send().await.unwrap().bytes().await.unwrap() }
    };
    // The same bytes as a data URL (what a browser's canvas.toDataURL()
    // gives) and wrapped at 76 columns (`base64` without -w0).
    let data_url = format!("data:image/png;base64,{b64}");
    let r = post_json(&app, json!({"density_png": data_url, "params": params})).await;
    assert_eq!(r.status(), 201);
    let by_url: Value = r.json().await.unwrap();
    let wrapped: String = b64
        .as_bytes()
        .chunks(76)
        .map(|c| format!("{}\n", std::str::from_utf8(c).unwrap()))
        .collect();
    let r = post_json(&app, json!({"density_png": wrapped, "params": params})).await;
    assert_eq!(r.status(), 201);
    let by_wrapped: Value = r.json().await.unwrap();
    let a = plan_of(&by_name).await;
    assert_eq!(a, plan_of(&by_bytes).await);
    assert_eq!(a, plan_of(&by_form).await);
    assert_eq!(a, plan_of(&by_url).await);
    assert_eq!(a, plan_of(&by_wrapped).await);
    assert_ne!(by_name["id"], by_bytes["id"]);
    // A data URL that is not base64 names the field.
    let r = post_json(
        &app,
        json!({"density_png": "data:image/png,%89PNG", "params": params}),
    )
    .await;
    let p = problem(r, 422).await;
    assert_eq!(p["field"], "density_png");
    assert_eq!(p["code"], "bad_base64");
    assert!(
        p["limit"].as_str().is_some_and(|l| l.contains("base64")),
        "{p}"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resource_has_an_etag_and_revalidates() {
    let app = spawn_app(|_| {}).await;
    let r = post_form(&app, small_form(json!({"points": 100}))).await;
    assert_eq!(r.status(), 201);
    let created_etag = r.headers()["etag"].to_str().unwrap().to_string();
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let created: Value = r.json().await.unwrap();
    let r = app.client.get(app.url(&location)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["etag"].to_str().unwrap(), created_etag);
    assert!(
        r.headers()["cache-control"]
            .to_str()
            .unwrap()
            .contains("immutable")
    );
    assert_eq!(r.json::<Value>().await.unwrap(), created);
    let r = app
        .client
        .get(app.url(&location))
        .header("if-none-match", format!("\"other\", {created_etag}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);
    // If-Match (RFC 9110 §13.1.1): the current tag or `*` holds and the
    // plan is sent; another tag is 412 problem+json naming the header.
    for tag in [created_etag.clone(), "*".to_string()] {
        let r = app
            .client
            .get(app.url(&location))
            .header("if-match", tag)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    }
    let r = app
        .client
        .get(app.url(&location))
        .header("if-match", "\"0000000000000000-0\"")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["etag"].to_str().unwrap(), created_etag);
    let p = problem(r, 412).await;
    assert_eq!(p["field"], "if-match");
    // So are the plan's files.
    let dst = created["links"]["stitches_dst"].as_str().unwrap();
    let r = app
        .client
        .get(app.url(dst))
        .header("if-match", &created_etag)
        .send()
        .await
        .unwrap();
    problem(r, 412).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plans_survive_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app_in(dir.path(), |_| {}).await;
    let r = post_form(&app, small_form(json!({"points": 120, "seed": 9}))).await;
    assert_eq!(r.status(), 201);
    let v: Value = r.json().await.unwrap();
    let dst_url = v["links"]["stitches_dst"].as_str().unwrap().to_string();
    let before = app
        .client
        .get(app.url(&dst_url))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    app.stop().await;
    // A new process-equivalent: new state over the same data directory.
    let app = spawn_app_in(dir.path(), |_| {}).await;
    let r = app
        .client
        .get(app.url(v["links"]["self"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap(), v);
    let after = app
        .client
        .get(app.url(&dst_url))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert_eq!(before, after);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refused_machine_file_answers_a_problem_and_the_plan_stands() {
    let app = spawn_app(|_| {}).await;
    // A 150 mm design does not fit a 100 mm hoop.
    let r = post_form(
        &app,
        small_form(json!({"points": 200, "fabric_mm": {"width_mm": 150, "height_mm": 150}})),
    )
    .await;
    assert_eq!(r.status(), 201);
    let v: Value = r.json().await.unwrap();
    for name in [
        "stitches.dst",
        "stitches.pes",
        "stitches.exp",
        "stitches.jef",
    ] {
        let f = v["files"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["name"] == name)
            .unwrap();
        assert!(f["bytes"].is_null(), "{f}");
        let why = f["refused"].as_str().unwrap();
        assert!(why.contains("limit"), "{f}");
        // It names no override the service lacks.
        assert!(!why.contains("allow_limit_violations"), "{f}");
        let r = app
            .client
            .get(app.url(f["href"].as_str().unwrap()))
            .send()
            .await
            .unwrap();
        let p = problem(r, 422).await;
        assert_eq!(p["code"], "export_refused");
        assert!(
            p["field"].as_str().unwrap().starts_with("params.limits."),
            "{p}"
        );
        assert!(p["detail"].as_str().unwrap().starts_with(name), "{p}");
    }
    // The plan itself and its preview are there.
    for key in ["plan_json", "preview_png"] {
        let r = app
            .client
            .get(app.url(v["links"][key].as_str().unwrap()))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{key}");
    }
    app.stop().await;
}

/// A plan that validates and takes about a second here.
fn slow_form() -> Form {
    Form::new()
        .part("density", part(png("circles", 512), "image/png"))
        .part("params", params_part(&json!({"points": 20000, "seed": 1})))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn saturation_is_503_with_retry_after() {
    let app = spawn_app(|c| {
        c.limits.cpu_slots = 1;
        c.limits.cpu_queue = 0;
    })
    .await;
    let (client, url) = (app.client.clone(), app.url("/v1/plans"));
    let slow = tokio::spawn(async move {
        client
            .post(url)
            .multipart(slow_form())
            .send()
            .await
            .unwrap()
            .status()
    });
    let t0 = Instant::now();
    while app.state.cpu.running() == 0 {
        assert!(t0.elapsed() < Duration::from_secs(10));
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let r = post_form(&app, small_form(json!({"points": 10}))).await;
    assert_eq!(r.headers()["retry-after"], "1");
    let p = problem(r, 503).await;
    assert_eq!(p["code"], "overloaded");
    assert_eq!(slow.await.unwrap(), 201);
    // Counted in the metrics.
    let text = app
        .client
        .get(app.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(text.contains("anistitch_plans_total{outcome=\"overloaded\"} 1\n"));
    assert!(text.contains("anistitch_plans_total{outcome=\"created\"} 1\n"));
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn graceful_shutdown_finishes_an_in_flight_plan() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app_in(dir.path(), |_| {}).await;
    let (client, url) = (app.client.clone(), app.url("/v1/plans"));
    let slow = tokio::spawn(async move {
        let r = client
            .post(url)
            .multipart(slow_form())
            .send()
            .await
            .unwrap();
        (r.status(), r.json::<Value>().await.unwrap())
    });
    let t0 = Instant::now();
    while app.state.cpu.running() == 0 {
        assert!(t0.elapsed() < Duration::from_secs(10));
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    app.stop().await;
    let (status, v) = slow.await.unwrap();
    assert_eq!(status, 201, "{v}");
    // It was stored before the store closed.
    let app = spawn_app_in(dir.path(), |_| {}).await;
    let r = app
        .client
        .get(app.url(v["links"]["plan_json"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // Read to the end: a response still being sent is in flight, and the
    // stop would rightly wait the whole grace period for it.
    let plan: Value = r.json().await.unwrap();
    // The 20 000 points slow_form asked for.
    assert_eq!(plan["points"].as_array().map(Vec::len), Some(20_000));
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn api_keys_guard_plans() {
    let key = "k-0123456789abcdef";
    let app = spawn_app(|c| c.api_keys = vec![key.into()]).await;
    let r = post_form(&app, small_form(json!({"points": 10}))).await;
    problem(r, 401).await;
    let r = app
        .client
        .post(app.url("/v1/plans"))
        .bearer_auth(key)
        .multipart(small_form(json!({"points": 10})))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plan_job_and_sync_plan_agree() {
    // The `plan` job kind shares decoding, validation and rendering with
    // POST /v1/plans: same request, same plan.json and DST.
    let app = spawn_app(|_| {}).await;
    let params = json!({"points": 250, "seed": 5});
    let body = json!({"density_example": "circles", "example_size": 64,
                      "direction_example": "concentric", "params": params});
    let sync: Value = post_json(&app, body.clone()).await.json().await.unwrap();
    let mut job_req = body.clone();
    job_req["kind"] = json!("plan");
    let r = app
        .client
        .post(app.url("/v1/jobs"))
        .json(&job_req)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let t0 = Instant::now();
    loop {
        let j = app.get_json(&format!("/v1/jobs/{id}")).await;
        match j["status"].as_str().unwrap() {
            "succeeded" => break,
            "failed" | "canceled" => panic!("{j}"),
            _ => {}
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "{j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let get = |url: String| {
        let c = app.client.clone();
        async move { c.get(url).send().await.unwrap().bytes().await.unwrap() }
    };
    for (job_name, key) in [("plan.json", "plan_json"), ("stitches.dst", "stitches_dst")] {
        let from_job = get(app.url(&format!("/v1/jobs/{id}/result/{job_name}"))).await;
        let from_sync = get(app.url(sync["links"][key].as_str().unwrap())).await;
        assert_eq!(from_job, from_sync, "{job_name}");
    }
    // Bad input to the job is refused before it is enqueued, naming the field.
    let r = app
        .client
        .post(app.url("/v1/jobs"))
        .json(&json!({"kind": "plan", "density_example": "flat", "params": {"radius_mm": -1}}))
        .send()
        .await
        .unwrap();
    let p = problem(r, 422).await;
    // The path in the job's body: the value sits inside `params`.
    assert_eq!(p["field"], "params.radius_mm", "{p}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn machine_files_are_placed_as_the_cli_places_them() {
    // README: the fabric's centre goes to the hoop centre. A design that
    // fills only part of a non-square fabric tells that from centring the
    // design; and `anistitch export` of the served plan.json must write the
    // served bytes.
    let app = spawn_app(|_| {}).await;
    // 90 × 60 px over a 90 × 60 mm fabric: white, with a dark motif in the
    // top-left (x 5..35, y 5..25 mm), far from the fabric's centre.
    let motif = image::GrayImage::from_fn(90, 60, |x, y| {
        image::Luma([if (5..35).contains(&x) && (5..25).contains(&y) {
            40
        } else {
            255
        }])
    });
    let mut png_bytes = Vec::new();
    image::DynamicImage::ImageLuma8(motif)
        .write_to(
            &mut std::io::Cursor::new(&mut png_bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
    let form = Form::new()
        .part("density", part(png_bytes, "image/png"))
        .part(
            "params",
            params_part(&json!({"points": 400, "seed": 5,
            "fabric_mm": {"width_mm": 90.0, "height_mm": 60.0}})),
        );
    let r = post_form(&app, form).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let v: Value = r.json().await.unwrap();
    let get = |href: &str| {
        let (c, url) = (app.client.clone(), app.url(href));
        async move { c.get(url).send().await.unwrap().bytes().await.unwrap() }
    };
    let plan = get(v["links"]["plan_json"].as_str().unwrap()).await;
    let dst = get(v["links"]["stitches_dst"].as_str().unwrap()).await;
    let doc: PlanDocument = serde_json::from_slice(&plan).unwrap();
    // Every stitch at (x − W/2, −(y − H/2)) in 0.1 mm, rounded.
    let read = anistitch::export::dst::read(&dst).unwrap();
    let sewn: Vec<(i32, i32)> = read
        .machine_events(3)
        .iter()
        .filter(|e| e.kind == anistitch::NeedleKind::Stitch)
        .map(|e| (e.x, e.y))
        .collect();
    let want: Vec<(i32, i32)> = doc
        .needle_events
        .iter()
        .filter(|e| e.kind == anistitch::NeedleKind::Stitch)
        .map(|e| {
            (
                ((e.x - 45.0) * 10.0).round() as i32,
                (-(e.y - 30.0) * 10.0).round() as i32,
            )
        })
        .collect();
    assert!(want.len() > 100);
    assert_eq!(sewn, want);
    // The CLI writes the same file from the same plan.
    let dir = crate::support::scratch();
    std::fs::write(dir.path().join("plan.json"), &plan).unwrap();
    crate::support::cli_ok(
        dir.path(),
        &["export", "plan.json", "--out", "stitches.dst"],
    );
    let from_cli = std::fs::read(dir.path().join("stitches.dst")).unwrap();
    assert!(
        from_cli == dst,
        "the CLI's stitches.dst differs from the service's"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn swapped_maps_are_planned_with_a_note_on_each() {
    // The direction map sent as density and the density map as direction:
    // planned as given (a vivid photo is a valid density map), but the
    // resource says which part looks like the other kind.
    let app = spawn_app(|_| {}).await;
    let form = Form::new()
        .part("density", part(png("circles-tangent", 64), "image/png"))
        .part("direction", part(png("circles", 64), "image/png"))
        .part("params", params_part(&json!({"points": 300})));
    let r = post_form(&app, form).await;
    assert_eq!(r.status(), 201);
    let v: Value = r.json().await.unwrap();
    let dn = v["maps"]["density"]["note"].as_str().unwrap_or_default();
    assert!(dn.contains("looks like a direction map"), "{v}");
    let rn = v["maps"]["direction"]["note"].as_str().unwrap_or_default();
    assert!(rn.contains("grey image"), "{v}");
    // The stored resource says the same.
    let id = v["id"].as_str().unwrap();
    let again = app.get_json(&format!("/v1/plans/{id}")).await;
    assert_eq!(again["maps"], v["maps"]);
    app.stop().await;
}

fn base64_png(bytes: Vec<u8>) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}
