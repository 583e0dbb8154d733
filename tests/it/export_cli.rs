//! `anistitch export` and `anistitch inspect` end to end, and their bad
//! input: exit status 2 with one line naming the argument.

use crate::support::*;
use std::path::Path;

fn plan_json(dir: &Path, name: &str, body: &serde_json::Value) -> String {
    std::fs::write(dir.join(name), serde_json::to_vec(body).unwrap()).unwrap();
    name.to_string()
}

/// `sample` of 50 points from d.png into `out`, then `extra`.
fn sample50<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "sample",
        "--density",
        "d.png",
        "--points",
        "50",
        "--out",
        out,
    ];
    v.extend_from_slice(extra);
    v
}

/// `anistitch plan` of 50 points on d.png into `out`, then `extra`.
fn plan50<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "plan",
        "--density",
        "d.png",
        "--planner",
        "tree",
        "--points",
        "50",
        "--out",
        out,
    ];
    v.extend_from_slice(extra);
    v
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
fn export_keeps_the_limits_the_plan_was_made_for_and_flags_override_them() {
    let dir = scratch();
    let d = dir.path();
    // The limits of the plan (params.limits) are what export checks by
    // default: a plan made for 1 mm stitches in a 30 mm hoop...
    let mut plan = small_plan();
    plan["params"] = serde_json::json!({"limits": {
        "min_stitch_mm": 1.0, "hoop_width_mm": 30.0, "hoop_height_mm": 30.0
    }});
    let p = plan_json(d, "limited.json", &plan);
    // ...is too wide for its own 30 mm hoop (58.5 mm of stitches), which
    // the default 100 mm hoop would have let through.
    let e = cli_err(d, &["export", &p, "--out", "a.dst"], "--hoop");
    assert!(e.contains("hoop_width_mm"), "{e}");
    // A flag overrides the plan's value; the plan's min stitch (1 mm)
    // still holds then, and the 1.5 mm stitches keep it.
    let out = cli_ok(d, &["export", &p, "--out", "a.dst", "--hoop", "100x100"]);
    assert!(out.contains("60 stitches"), "{out}");
    // A plan for short stitches is not judged by the default 0.5 mm.
    let mut fine = small_plan();
    fine["needle_events"]
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!({"kind": "stitch", "x": 58.3, "y": 60.0}));
    let plain = plan_json(d, "plain.json", &fine);
    cli_err(d, &["export", &plain, "--out", "b.dst"], "--min-stitch-mm");
    fine["params"] = serde_json::json!({"limits": {"min_stitch_mm": 0.1}});
    let p = plan_json(d, "fine.json", &fine);
    cli_ok(d, &["export", &p, "--out", "b.dst"]);
    // A plan's own limit out of range is the plan's, not a flag never given.
    let mut odd = small_plan();
    odd["params"] = serde_json::json!({"limits": {"max_stitch_mm": 1000.0}});
    let p = plan_json(d, "odd.json", &odd);
    let e = cli_err(d, &["export", &p, "--out", "c.dst"], "PLAN");
    assert!(e.contains("params.limits.max_stitch_mm: 1000"), "{e}");
    assert!(!e.contains("--max-stitch-mm"), "{e}");
    // A flag that conflicts with the plan's other stitch limit is the flag's.
    let e = cli_err(
        d,
        &[
            "export",
            &p,
            "--out",
            "c.dst",
            "--max-stitch-mm",
            "3",
            "--min-stitch-mm",
            "4",
        ],
        "--min-stitch-mm",
    );
    assert!(e.contains("below max_stitch_mm"), "{e}");
    let mut low = small_plan();
    low["params"] = serde_json::json!({"limits": {"min_stitch_mm": 3.0}});
    let p = plan_json(d, "low.json", &low);
    cli_err(
        d,
        &["export", &p, "--out", "c.dst", "--max-stitch-mm", "2"],
        "--max-stitch-mm",
    );
    // And the served or planned bytes are what export writes of the plan:
    // `plan --dst` with non-default limits, then export of its plan.json.
    cli_ok(
        d,
        &[
            "maps", "example", "flat", "--size", "64", "--out", "flat.png",
        ],
    );
    cli_ok(
        d,
        &[
            "plan",
            "--density",
            "flat.png",
            "--planner",
            "tree",
            "--points",
            "400",
            "--fabric-mm",
            "30x30",
            "--min-stitch",
            "0.2",
            "--max-penetrations",
            "20",
            "--out",
            "made.json",
            "--dst",
            "made.dst",
        ],
    );
    cli_ok(
        d,
        &[
            "export",
            "made.json",
            "--out",
            "again.dst",
            "--label",
            "made",
        ],
    );
    assert_eq!(
        std::fs::read(d.join("made.dst")).unwrap(),
        std::fs::read(d.join("again.dst")).unwrap()
    );
}

#[test]
fn no_command_writes_over_its_own_input() {
    let dir = scratch();
    let d = dir.path();
    cli_ok(
        d,
        &["maps", "example", "flat", "--size", "32", "--out", "d.png"],
    );
    let map = std::fs::read(d.join("d.png")).unwrap();
    let plan = plan_json(d, "p.json", &small_plan());
    let plan_bytes = std::fs::read(d.join(&plan)).unwrap();
    cli_ok(d, &["export", &plan, "--out", "f.dst"]);
    let dst = std::fs::read(d.join("f.dst")).unwrap();
    // inspect reads a DST whatever its name.
    std::fs::write(d.join("dst-bytes.png"), &dst).unwrap();
    // A map without an extension: a text output may take its name (the
    // name check allows it), so only the input check stands in the way.
    std::fs::write(d.join("dmap"), &map).unwrap();
    for (args, arg) in [
        (plan50("o.json", &["--preview", "d.png"]), "--preview"),
        (
            vec![
                "plan",
                "--density",
                "./dmap",
                "--planner",
                "tree",
                "--points",
                "50",
                "--out",
                "dmap",
            ],
            "--out",
        ),
        (
            vec![
                "sample",
                "--density",
                "dmap",
                "--points",
                "50",
                "--out",
                "dmap",
            ],
            "--out",
        ),
        (
            vec!["export", "p.json", "--format", "dst", "--out", "p.json"],
            "--out",
        ),
        (
            vec!["inspect", "dst-bytes.png", "--render", "dst-bytes.png"],
            "--render",
        ),
        (
            vec![
                "simulate",
                "--scenario",
                "table",
                "--lattice",
                "6",
                "--density",
                "d.png",
                "--out",
                "s.json",
                "--render",
                "d.png",
            ],
            "--render",
        ),
    ] {
        let e = cli_err(d, &args, arg);
        assert!(e.contains("input"), "{args:?}: {e}");
    }
    assert_eq!(std::fs::read(d.join("d.png")).unwrap(), map);
    assert_eq!(std::fs::read(d.join("dmap")).unwrap(), map);
    assert_eq!(std::fs::read(d.join("p.json")).unwrap(), plan_bytes);
    assert_eq!(std::fs::read(d.join("f.dst")).unwrap(), dst);
    // Nor DST bytes under another format's name.
    let e = cli_err(d, &plan50("q.json", &["--dst", "q.pes"]), "--dst");
    assert!(e.contains(".pes"), "{e}");
    assert!(!d.join("q.pes").exists() && !d.join("q.json").exists());
    // Nor a picture under a machine file's (or another image's) name.
    for (args, arg) in [
        (
            vec!["inspect", "f.dst", "--render", "other.dst"],
            "--render",
        ),
        (plan50("r.json", &["--preview", "r.jpg"]), "--preview"),
        (sample50("r.csv", &["--preview", "r.svg"]), "--preview"),
    ] {
        let e = cli_err(d, &args, arg);
        assert!(e.contains("name the file .png"), "{args:?}: {e}");
    }
    assert_eq!(std::fs::read(d.join("f.dst")).unwrap(), dst);
}

#[test]
fn negative_and_inapplicable_values_name_their_flag_and_limit() {
    let dir = scratch();
    let d = dir.path();
    cli_ok(
        d,
        &["maps", "example", "flat", "--size", "32", "--out", "d.png"],
    );
    let plan = plan_json(d, "p.json", &small_plan());
    cli_ok(d, &["export", &plan, "--out", "f.dst"]);
    for (args, arg, limit) in [
        (
            vec!["maps", "example", "flat", "--size", "-1", "--out", "x.png"],
            "--size",
            "1..=4096",
        ),
        (
            vec!["export", "p.json", "--out", "x.dst", "--hoop", "-100x100"],
            "--hoop",
            "",
        ),
        (
            vec![
                "export",
                "p.json",
                "--out",
                "x.dst",
                "--max-penetrations",
                "-1",
            ],
            "--max-penetrations",
            "1..=1000",
        ),
        (vec!["inspect", "f.dst", "--hoop", "-100x100"], "--hoop", ""),
        (
            vec!["inspect", "f.dst", "--trim-jumps", "-1"],
            "--trim-jumps",
            "1..=100",
        ),
        (
            vec!["inspect", "f.dst", "--px-per-mm", "0"],
            "--px-per-mm",
            "--render",
        ),
        (
            plan50("o.json", &["--fabric-mm", "-5x10"]),
            "--fabric-mm",
            "",
        ),
        (
            plan50("o.json", &["--cost", "length", "--omega", "0.5"]),
            "--omega",
            "length",
        ),
        (
            sample50("s.csv", &["--example-px", "0"]),
            "--example-px",
            "example:",
        ),
        (
            vec![
                "optimize",
                "--scenario",
                "table",
                "--generations=-1",
                "--out",
                "run",
            ],
            "--generations",
            "1..=100000",
        ),
    ] {
        let e = cli_err(d, &args, arg);
        assert!(!e.contains("unexpected argument"), "{args:?}: {e}");
        assert!(e.contains(limit), "{args:?}: no `{limit}` in {e}");
    }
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
    // Truncated DST inside a record: the whole records are described and
    // the cut is said (before the header ends: refused, below).
    std::fs::write(d.join("cut.dst"), &good[..good.len() - 4]).unwrap();
    let cut = cli_ok(d, &["inspect", "cut.dst"]);
    assert!(cut.contains("2 byte(s) of a cut record"), "{cut}");
    // Whole records without the END record: described, and said.
    let design = anistitch::export::dst::read(&good).unwrap();
    let no_end = &good[..good.len() - design.trailing_bytes - 3];
    std::fs::write(d.join("no-end.dst"), no_end).unwrap();
    let whole = cli_ok(d, &["inspect", "good.dst"]);
    let salvaged = cli_ok(d, &["inspect", "no-end.dst"]);
    let line = |out: &str, key: &str| {
        out.lines()
            .find(|l| l.starts_with(key))
            .unwrap_or_else(|| panic!("no {key} in {out}"))
            .to_string()
    };
    assert_eq!(
        line(&salvaged, "needle path:"),
        line(&whole, "needle path:")
    );
    assert!(salvaged.contains("NO END record"), "{salvaged}");
    assert!(
        salvaged.contains("header note:    the body has no END record 00 00 F3"),
        "{salvaged}"
    );
    assert!(!whole.contains("no END record"), "{whole}");
    let v: serde_json::Value =
        serde_json::from_str(&cli_ok(d, &["inspect", "no-end.dst", "--json"])).unwrap();
    assert_eq!(v["has_end"], false);
    assert_eq!(
        v["records"].as_u64().unwrap() as usize,
        design.records.len()
    );
    std::fs::write(d.join("short.dst"), &good[..300]).unwrap();
    cli_err(
        d,
        &["inspect", "short.dst"],
        "shorter than the 512-byte header",
    );
    let mut garbage = good.clone();
    for (i, b) in garbage[..64].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(37) | 0x80;
    }
    // A header of garbage: the records are still read, the fault said.
    std::fs::write(d.join("garbage.dst"), &garbage).unwrap();
    let g = cli_ok(d, &["inspect", "garbage.dst"]);
    assert!(
        g.contains("warning:        unreadable header field, ignored: DST header at byte 0"),
        "{g}"
    );
    assert_eq!(line(&g, "needle path:"), line(&whole, "needle path:"));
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

/// A 512-byte DST header of `fields` (`XX:value\r` each), its 0x1A end
/// and space padding (notes §1.2).
fn dst_header(fields: &[&[u8]]) -> Vec<u8> {
    let mut h = fields.concat();
    h.push(0x1A);
    h.resize(512, b' ');
    h
}

/// Two stitches of +1 mm in x (`05 00 03`: x+9, x+1; notes §1.4) and END.
const TWO_STITCHES: [u8; 9] = [0x05, 0x00, 0x03, 0x05, 0x00, 0x03, 0x00, 0x00, 0xF3];

#[test]
fn inspect_prints_the_header_text_escaped() {
    let dir = scratch();
    let d = dir.path();
    let mut f = dst_header(&[b"LA:\x1b]0;pwned\x07\x1b[2J\xc2\x9bz\r", b"ST:      3\r"]);
    f.extend(TWO_STITCHES);
    std::fs::write(d.join("evil.dst"), &f).unwrap();
    let out = cli_ok(d, &["inspect", "evil.dst"]);
    // No control character reaches the terminal; the label is shown with
    // its escapes.
    assert!(!out.chars().any(|c| c.is_control() && c != '\n'), "{out:?}");
    assert!(
        out.contains(r"label:          \x1b]0;pwned\x07\x1b[2J\u{9b}z"),
        "{out}"
    );
    // JSON: the same label, escaped as JSON escapes it, read back whole.
    let json = cli_ok(d, &["inspect", "evil.dst", "--json"]);
    assert!(
        !json.chars().any(|c| c.is_control() && c != '\n'),
        "{json:?}"
    );
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["header"]["label"], "\u{1b}]0;pwned\u{7}\u{1b}[2J\u{9b}z");
}

#[test]
fn inspect_reads_the_records_whatever_the_header_says() {
    let dir = scratch();
    let d = dir.path();
    let with_body = |h: Vec<u8>| {
        let mut f = h;
        f.extend(TWO_STITCHES);
        f
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "co.dst",
            with_body(dst_header(&[b"LA:x\r", b"CO:abc\r"])),
            "field CO is not a number",
        ),
        (
            "st.dst",
            with_body(dst_header(&[b"LA:x\r", b"ST:99999999999999999999999\r"])),
            "field ST is too large",
        ),
        (
            "lower.dst",
            with_body(dst_header(&[b"la:x\r"])),
            "must start with `LA:`",
        ),
        (
            "order.dst",
            with_body(dst_header(&[b"ST:      3\r", b"LA:x\r"])),
            "must start with `LA:`",
        ),
        ("ff.dst", with_body(vec![0xFF; 512]), "expected a field"),
    ];
    for (name, bytes, fault) in &cases {
        std::fs::write(d.join(name), bytes).unwrap();
        let out = cli_ok(d, &["inspect", name]);
        assert!(
            out.contains("needle path:    2 stitches, 0 jumps"),
            "{name}: {out}"
        );
        assert!(
            out.contains("size:           1.0 x 0.0 mm"),
            "{name}: {out}"
        );
        let warning = out
            .lines()
            .find(|l| l.starts_with("warning:"))
            .unwrap_or_else(|| panic!("{name}: no warning in {out}"));
        assert!(warning.contains(fault), "{name}: {warning}");
        let v: serde_json::Value =
            serde_json::from_str(&cli_ok(d, &["inspect", name, "--json"])).unwrap();
        assert_eq!(v["records"], 3, "{name}");
        assert_eq!(v["has_end"], true, "{name}");
        let problems = v["header_problems"].as_array().unwrap();
        assert_eq!(problems.len(), 1, "{name}: {problems:?}");
        assert!(problems[0].as_str().unwrap().contains(fault), "{name}");
    }
    // Cut inside the second record: the first is read, the cut reported.
    let mut cut = dst_header(&[b"LA:x\r"]);
    cut.extend(&TWO_STITCHES[..5]);
    std::fs::write(d.join("cut.dst"), &cut).unwrap();
    let out = cli_ok(d, &["inspect", "cut.dst"]);
    assert!(out.contains("needle path:    1 stitches"), "{out}");
    assert!(out.contains("cut inside record 2"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&cli_ok(d, &["inspect", "cut.dst", "--json"])).unwrap();
    assert_eq!(
        (v["records"].as_u64(), v["truncated_bytes"].as_u64()),
        (Some(1), Some(2))
    );
    assert_eq!(v["has_end"], false);
    // A header and no record: nothing to sew, said; shorter is refused.
    std::fs::write(d.join("bare.dst"), dst_header(&[b"LA:x\r"])).unwrap();
    let out = cli_ok(d, &["inspect", "bare.dst"]);
    assert!(out.contains("needle path:    0 stitches"), "{out}");
    assert!(out.contains("no END record"), "{out}");
    std::fs::write(d.join("short.dst"), &dst_header(&[b"LA:x\r"])[..511]).unwrap();
    cli_err(
        d,
        &["inspect", "short.dst"],
        "shorter than the 512-byte header",
    );
}
