//! README's first commands: the first block starts the server and runs the
//! tests; the curl example right after it works as written against a
//! running server (real `curl`, the README's own command lines with only
//! the address changed), giving 201 and a DST our reader parses.

use crate::api_support::spawn_app;
use std::process::Command;

/// The fenced `sh` blocks of README.md, in order, with `\` continuations
/// joined and comment-only lines dropped.
fn sh_blocks() -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(crate::support::root().join("README.md")).unwrap();
    let mut blocks = Vec::new();
    let mut cur: Option<Vec<String>> = None;
    let mut pending = String::new();
    for line in text.lines() {
        match (&mut cur, line.trim_end()) {
            (None, "```sh") => cur = Some(Vec::new()),
            (Some(_), "```") => blocks.push(cur.take().unwrap()),
            (Some(b), l) => {
                if let Some(head) = l.strip_suffix('\\') {
                    pending.push_str(head);
                    pending.push(' ');
                } else {
                    pending.push_str(l);
                    let cmd = std::mem::take(&mut pending);
                    if !cmd.trim_start().starts_with('#') && !cmd.trim().is_empty() {
                        b.push(cmd);
                    }
                }
            }
            _ => {}
        }
    }
    blocks
}

/// Run one README command line with the server's address, `$ID` set, in
/// `cwd`; returns the body and the HTTP status curl saw.
fn run(cmd: &str, addr: &str, id: &str, cwd: &std::path::Path) -> (String, String) {
    let cmd = cmd.replace("localhost:8080", addr);
    // The status goes after the body; a trailing comment must not eat it.
    let cmd = cmd.split(" # ").next().unwrap().to_string();
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!("{cmd} -w '\\n%{{http_code}}'"))
        .env("ID", id)
        .env("PATH", "/usr/bin:/bin")
        .current_dir(cwd)
        .output()
        .unwrap();
    assert!(out.status.success(), "{cmd}: {out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    let (body, code) = text.rsplit_once('\n').unwrap();
    (body.to_string(), code.to_string())
}

#[test]
fn readme_starts_with_the_server_then_the_tests() {
    let blocks = sh_blocks();
    assert!(
        blocks[0][0].starts_with("cargo run --release -- serve"),
        "{:?}",
        blocks[0]
    );
    assert!(blocks[0][1].starts_with("cargo test"), "{:?}", blocks[0]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readme_curl_example_plans_and_fetches_a_dst() {
    let curl = std::path::Path::new("/usr/bin/curl");
    assert!(curl.exists(), "these tests need curl at /usr/bin/curl");
    let commands = sh_blocks()[1].clone();
    assert_eq!(commands.len(), 2, "{commands:?}");
    assert!(
        commands.iter().all(|c| c.starts_with("curl ")),
        "{commands:?}"
    );
    let app = spawn_app(|_| {}).await;
    let addr = app.base.trim_start_matches("http://").to_string();
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path().to_path_buf();
    let (first, second) = (commands[0].clone(), commands[1].clone());
    let (body, code) = tokio::task::spawn_blocking(move || {
        let (body, code) = run(&first, &addr, "", &cwd);
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(code, "201", "{body}");
        let id = v["id"].as_str().unwrap().to_string();
        let (_, code2) = run(&second, &addr, &id, &cwd);
        (body, code2)
    })
    .await
    .unwrap();
    assert_eq!(code, "200");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    let dst = std::fs::read(dir.path().join("stitches.dst")).unwrap();
    let design = anistitch::export::dst::read(&dst).unwrap();
    assert_eq!(
        design.record_counts().stitch_records as u64,
        v["stats"]["needle"]["stitches"].as_u64().unwrap()
    );
    assert_eq!(v["params"]["points"], 3000);
    app.stop().await;
}
