//! `GET /v1/examples` and `GET /v1/examples/{name}.png`.

use crate::api_support::{problem, spawn_app};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn catalogue_lists_every_example_with_a_working_link() {
    let app = spawn_app(|_| {}).await;
    let v: serde_json::Value = app
        .client
        .get(app.url("/v1/examples"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let names: Vec<&str> = v["examples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    let want: Vec<&str> = anistitch::maps::examples::EXAMPLES
        .iter()
        .map(|e| e.name)
        .collect();
    assert_eq!(names, want);
    for e in v["examples"].as_array().unwrap() {
        let href = e["href"].as_str().unwrap();
        let r = app
            .client
            .get(app.url(&format!("{href}?size=16")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{href}");
        assert_eq!(r.headers()["content-type"], "image/png");
        let png = r.bytes().await.unwrap();
        let img = image::load_from_memory_with_format(&png, image::ImageFormat::Png).unwrap();
        assert_eq!((img.width(), img.height()), (16, 16));
        let kind = e["kind"].as_str().unwrap();
        // Densities are gray, directions RGB (the thesis' encoding).
        assert_eq!(img.color().has_color(), kind == "direction", "{href}");
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn example_png_has_cache_headers_and_revalidates() {
    let app = spawn_app(|_| {}).await;
    let url = app.url("/v1/examples/gradient.png?size=32");
    let r = app.client.get(&url).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let etag = r.headers()["etag"].to_str().unwrap().to_string();
    assert!(etag.starts_with('"') && etag.ends_with('"'));
    assert!(
        r.headers()["cache-control"]
            .to_str()
            .unwrap()
            .contains("max-age=")
    );
    assert_eq!(
        r.headers()["content-disposition"],
        "attachment; filename=\"gradient-32.png\""
    );
    // The gradient's left column is lighter (sparser) than its right.
    let img = image::load_from_memory(&r.bytes().await.unwrap())
        .unwrap()
        .to_luma8();
    assert!(img.get_pixel(0, 16)[0] > img.get_pixel(31, 16)[0]);
    let r = app
        .client
        .get(&url)
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);
    assert!(r.bytes().await.unwrap().is_empty());
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_example_requests_are_problems() {
    let app = spawn_app(|_| {}).await;
    let r = app
        .client
        .get(app.url("/v1/examples/nope.png"))
        .send()
        .await
        .unwrap();
    problem(r, 404).await;
    let r = app
        .client
        .get(app.url("/v1/examples/flat.jpg"))
        .send()
        .await
        .unwrap();
    problem(r, 404).await;
    // A size that is not a whole number in range says so, with the range.
    for bad in ["abc", "-1", "1.5", "99999999999"] {
        let r = app
            .client
            .get(app.url(&format!("/v1/examples/flat.png?size={bad}")))
            .send()
            .await
            .unwrap();
        let p = problem(r, 422).await;
        assert_eq!(p["field"], "size", "{bad}: {p:#}");
        assert_eq!(p["limit"], "1..=2048 px", "{bad}: {p:#}");
        assert!(p["detail"].as_str().unwrap().contains(bad), "{p:#}");
    }
    // Given twice, it is named (not the whole `query`).
    let r = app
        .client
        .get(app.url("/v1/examples/flat.png?size=8&size=9"))
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["field"], "size", "{p:#}");
    assert!(
        p["detail"].as_str().unwrap().contains("more than once"),
        "{p:#}"
    );
    // A misspelt parameter is refused, not served at the default size.
    let r = app
        .client
        .get(app.url("/v1/examples/flat.png?sise=64"))
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["field"], "sise", "{p:#}");
    assert!(p["detail"].as_str().unwrap().contains("sise"), "{p:#}");
    let r = app
        .client
        .get(app.url("/v1/examples/flat.png?size=0"))
        .send()
        .await
        .unwrap();
    let p = problem(r, 422).await;
    assert_eq!(p["field"], "size");
    assert_eq!(p["limit"], "1..=2048 px");
    let r = app
        .client
        .get(app.url("/v1/examples/flat.png?size=999999"))
        .send()
        .await
        .unwrap();
    problem(r, 422).await;
    app.stop().await;
}
