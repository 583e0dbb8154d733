//! `anistitch export` and `anistitch inspect` end to end, and their bad
//! input: exit status 2 with one line naming the argument.

use crate::support::*;
use std::path::Path;

fn plan_json(dir: &Path, name: &str, body: &serde_json::Value) -> String {
    std::fs::write(dir.join(name), serde_json::to_vec(body).unwrap()).unwrap();
    name.to_string()
}

fn small_plan() -> serde_json::Value {
    let mut ev = vec![];
    for i in 0..40 {
        ev.push(serde_json::json!({"kind": "stitch", "x": 20.0 + 1.5 * i as f64, "y": 40.0 + (i % 2) as f64}));
    }
    ev.push(serde_json::json!({"kind": "trim", "x": 20.0, "y": 60.0}));
    for i in 0..20 {
        ev.push(serde_json::json!({"kind": "stitch", "x": 20.0 + 2.0 * i as f64, "y": 60.0}));
    }
    serde_json::json!({"version": 1, "fabric_mm": {"width": 100.0, "height": 100.0}, "needle_events": ev})
}

#[test]
fn export_writes_every_format_and_inspect_reads_the_dst() {
    let dir = scratch();
    let plan = plan_json(dir.path(), "plan.json", &small_plan());
    for f in ["dst", "pes", "exp", "jef", "csv", "svg"] {
        let out = format!("design.{f}");
        let stdout = cli_ok(dir.path(), &["export", &plan, "--format", f, "--out", &out]);
        assert!(stdout.contains("60 stitches, 0 jumps, 1 trims"), "{stdout}");
        assert!(std::fs::metadata(dir.path().join(&out)).unwrap().len() > 0);
    }
    let stdout = cli_ok(
        dir.path(),
        &["inspect", "design.dst", "--render", "design.png"],
    );
    assert!(stdout.contains("label:          design"), "{stdout}");
    assert!(stdout.contains("60 stitches, 1 jumps, 1 trims"), "{stdout}");
    assert!(stdout.contains("fits a 100 x 100 mm hoop"), "{stdout}");
    assert!(
        !stdout.contains("header note"),
        "our own header is consistent: {stdout}"
    );
    let png = image::open(dir.path().join("design.png")).unwrap();
    // 58.5 mm × 20 mm at 10 px/mm plus 3 px margins.
    assert_eq!((png.width(), png.height()), (585 + 7, 200 + 7));
    let json = cli_ok(dir.path(), &["inspect", "design.dst", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["report"]["stitches"], 60);
    assert_eq!(v["header"]["co"], 0);
}

#[test]
fn export_refuses_a_plan_that_breaks_a_limit_unless_overridden() {
    let dir = scratch();
    let mut plan = small_plan();
    // A 20 mm stitch.
    plan["needle_events"]
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!({"kind": "stitch", "x": 78.0, "y": 80.0}));
    let p = plan_json(dir.path(), "p.json", &plan);
    let e = cli_err(
        dir.path(),
        &["export", &p, "--format", "dst", "--out", "x.dst"],
        "max_stitch_mm",
    );
    // Under the flag of the limit, with the override as this command spells it.
    assert!(e.starts_with("error: --max-stitch-mm: refused"), "{e}");
    assert!(
        e.contains("--allow-limit-violations writes it anyway"),
        "{e}"
    );
    assert!(!dir.path().join("x.dst").exists());
    let stdout = cli_ok(
        dir.path(),
        &[
            "export",
            &p,
            "--format",
            "dst",
            "--out",
            "x.dst",
            "--allow-limit-violations",
        ],
    );
    assert!(
        stdout.contains("limit broken (overridden): max_stitch_mm"),
        "{stdout}"
    );
    // A smaller hoop refuses the design.
    let e = cli_err(
        dir.path(),
        &[
            "export",
            &plan_json(dir.path(), "q.json", &small_plan()),
            "--format",
            "dst",
            "--out",
            "y.dst",
            "--hoop",
            "50x15",
        ],
        "hoop_width_mm",
    );
    // Both sides stick out: each violation is named, not counted.
    assert!(e.starts_with("error: --hoop: refused"), "{e}");
    assert!(e.contains("hoop_height_mm"), "{e}");
}

#[test]
fn bad_input_exits_2_with_a_clear_message() {
    let dir = scratch();
    let d = dir.path();
    let plan = plan_json(d, "plan.json", &small_plan());
    cli_ok(
        d,
        &["export", &plan, "--format", "dst", "--out", "good.dst"],
    );
    let good = std::fs::read(d.join("good.dst")).unwrap();
    // Truncated DST: inside a record, and before the header ends.
    std::fs::write(d.join("cut.dst"), &good[..good.len() - 4]).unwrap();
    cli_err(d, &["inspect", "cut.dst"], "truncated");
    std::fs::write(d.join("short.dst"), &good[..300]).unwrap();
    cli_err(
        d,
        &["inspect", "short.dst"],
        "shorter than the 512-byte header",
    );
    // A header of garbage.
    let mut garbage = good.clone();
    for (i, b) in garbage[..64].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(37) | 0x80;
    }
    std::fs::write(d.join("garbage.dst"), &garbage).unwrap();
    cli_err(d, &["inspect", "garbage.dst"], "DST header at byte 0");
    // A file that is not there.
    cli_err(d, &["inspect", "nope.dst"], "FILE");
    // plan.json of another version, with NaN, not JSON at all.
    let mut v2 = small_plan();
    v2["version"] = serde_json::json!(99);
    let p2 = plan_json(d, "v99.json", &v2);
    cli_err(
        d,
        &["export", &p2, "--format", "dst", "--out", "x.dst"],
        "version 99 is not supported",
    );
    let text = String::from_utf8(std::fs::read(d.join("plan.json")).unwrap()).unwrap();
    std::fs::write(d.join("nan.json"), text.replacen("20.0", "NaN", 1)).unwrap();
    cli_err(
        d,
        &["export", "nan.json", "--format", "dst", "--out", "x.dst"],
        "PLAN",
    );
    let mut null = small_plan();
    null["needle_events"][3]["x"] = serde_json::Value::Null;
    let pn = plan_json(d, "null.json", &null);
    cli_err(
        d,
        &["export", &pn, "--format", "dst", "--out", "x.dst"],
        "PLAN",
    );
    // Unknown format, bad hoop, bad label.
    cli_err(
        d,
        &["export", &plan, "--format", "stl", "--out", "x.stl"],
        "--format",
    );
    // A file named for one machine format but written in another would be
    // misread by the machine; without --format the name decides.
    let e = cli_err(
        d,
        &["export", &plan, "--format", "pes", "--out", "x.dst"],
        "--out",
    );
    assert!(e.contains(".dst") && e.contains("pes"), "{e}");
    cli_err(d, &["export", &plan, "--out", "x.bin"], "--format");
    cli_ok(d, &["export", &plan, "--out", "named.DST"]);
    assert!(
        std::fs::read(d.join("named.DST"))
            .unwrap()
            .starts_with(b"LA:")
    );
    cli_ok(d, &["export", &plan, "--format", "dst", "--out", "raw.bin"]);
    cli_err(
        d,
        &[
            "export", &plan, "--format", "dst", "--out", "x.dst", "--hoop", "big",
        ],
        "--hoop",
    );
    cli_err(
        d,
        &[
            "export",
            &plan,
            "--format",
            "dst",
            "--out",
            "x.dst",
            "--label",
            "ünïcode",
        ],
        "--label",
    );
    cli_err(
        d,
        &[
            "export",
            &plan,
            "--format",
            "dst",
            "--out",
            "/nonexistent/x.dst",
        ],
        "--out",
    );
}

#[test]
fn a_failed_write_leaves_the_old_file_and_no_partial_one() {
    // A file-size limit makes the write fail part way (SIGXFSZ ignored, so
    // write(2) returns EFBIG), as a full disk would: a machine file cut
    // short reads as a shorter design, so it must never be left behind,
    // and the file it was to replace must survive.
    let dir = scratch();
    let mut plan = small_plan();
    let ev = plan["needle_events"].as_array_mut().unwrap();
    for i in 0..3000 {
        ev.push(serde_json::json!({"kind": "stitch", "x": 20.0 + (i % 40) as f64, "y": 20.0 + (i / 40) as f64 * 0.8}));
    }
    let plan = plan_json(dir.path(), "big.json", &plan);
    std::fs::write(dir.path().join("old.csv"), "the old file\n").unwrap();
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg("trap '' XFSZ; ulimit -f 4; exec \"$0\" export big.json --format csv --out old.csv")
        .arg(bin())
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--out") && stderr.contains("cannot write"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("old.csv")).unwrap(),
        "the old file\n"
    );
    let left: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(left.iter().all(|n| !n.contains("partial")), "{left:?}");
    // Without the limit the same command replaces it.
    cli_ok(
        dir.path(),
        &["export", &plan, "--format", "csv", "--out", "old.csv"],
    );
    assert!(std::fs::metadata(dir.path().join("old.csv")).unwrap().len() > 4096);
}

#[test]
fn a_reader_that_hangs_up_does_not_make_inspect_panic() {
    // `anistitch inspect f.dst | head -1`: the pipe closes before the
    // report is written; a CLI then stops quietly (SIGPIPE), never with a
    // panic and its backtrace.
    let dir = scratch();
    let plan = plan_json(dir.path(), "plan.json", &small_plan());
    cli_ok(
        dir.path(),
        &["export", &plan, "--format", "dst", "--out", "d.dst"],
    );
    let mut child = std::process::Command::new(bin())
        .args(["inspect", "d.dst"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_ne!(out.status.code(), Some(101), "{stderr}");
}
