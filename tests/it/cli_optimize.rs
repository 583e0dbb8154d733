//! `anistitch optimize …` from the real binary: a small table design that
//! levels the table substantially (adjoint), CMA-ES resumed exactly, every output file present and parsed
//! (PNGs decoded, JSON read, the DST through our reader, the after-tilt
//! re-simulated from the written PNGs), resume from checkpoint.json, and
//! bad arguments (exit 2 naming the argument).

use crate::support::*;
use std::path::Path;

/// The table preset on a coarser lattice and a smaller plan, so a run
/// takes seconds in the dev profile.
fn small_table(dir: &Path) -> String {
    let mut s = anistitch::design::DesignScenario::table().to_json();
    s["lattice"] = 12.into();
    s["k"] = 2.into();
    s["map_px"] = 16.into();
    s["plan"]["points"] = 400.into();
    s["name"] = "small-table".into();
    let path = dir.join("small-table.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&s).unwrap()).unwrap();
    path.display().to_string()
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{path:?}: {e}")))
        .unwrap_or_else(|e| panic!("{path:?}: {e}"))
}

#[test]
fn table_adjoint_levels_the_table_and_writes_every_output() {
    let dir = scratch();
    let scen = small_table(dir.path());
    let out = cli_ok(
        dir.path(),
        &[
            "optimize",
            "--scenario",
            &scen,
            "--method",
            "adjoint",
            "--generations",
            "10",
            "--out",
            "run",
        ],
    );
    assert!(out.contains("tilt"), "{out}");
    let run = dir.path().join("run");
    let r = read_json(&run.join("result.json"));
    let before = r["before"]["tilt_deg"].as_f64().unwrap();
    let after = r["after"]["tilt_deg"].as_f64().unwrap();
    assert!(before > 3.0, "uniform cloth tilts the table: {before}");
    assert!(after < 0.35 * before, "tilt {before}° → {after}°");
    let (tb, ta) = (
        r["before"]["target"].as_f64().unwrap(),
        r["after"]["target"].as_f64().unwrap(),
    );
    assert!(ta < 0.2 * tb, "E_target {tb} → {ta}");
    assert_eq!(r["run"]["method"], "adjoint");
    assert_eq!(r["weights"]["density"].as_array().unwrap().len(), 4);
    // The written maps decode, and simulate to the reported after-tilt.
    let fabric = anistitch::FabricSize::default();
    let lim = anistitch::DecodeLimits::default();
    let d = anistitch::DensityMap::from_png(
        &std::fs::read(run.join("density.png")).unwrap(),
        fabric,
        &lim,
    )
    .unwrap();
    let n = anistitch::DirectionMap::from_png(
        &std::fs::read(run.join("direction.png")).unwrap(),
        fabric,
        &lim,
    )
    .unwrap();
    let scenario =
        anistitch::design::DesignScenario::load(&std::fs::read_to_string(&scen).unwrap()).unwrap();
    let p = anistitch::design::DesignProblem::new(scenario).unwrap();
    let re = p.simulate_maps(&d, &n).unwrap().body.unwrap().tilt_deg;
    assert!((re - after).abs() < 1e-9, "{re} vs {after}");
    // History: one record per generation, best never increasing.
    let h = read_json(&run.join("history.json"));
    let h = h.as_array().unwrap();
    assert!(!h.is_empty() && h.len() <= 10, "{} records", h.len());
    for pair in h.windows(2) {
        assert!(pair[1]["best"].as_f64().unwrap() <= pair[0]["best"].as_f64().unwrap());
    }
    for png in ["convergence.png", "render-before.png", "render-after.png"] {
        let img = image::open(run.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(img.width() >= 400, "{png}");
    }
    let plan = anistitch::PlanDocument::from_json(&std::fs::read(run.join("plan.json")).unwrap())
        .expect("plan.json parses");
    assert!(!plan.stitches.is_empty());
    let dst = anistitch::export::dst::read(&std::fs::read(run.join("stitches.dst")).unwrap())
        .expect("stitches.dst reads");
    assert!(dst.records.len() > 100, "{} records", dst.records.len());
    let ck = read_json(&run.join("checkpoint.json"));
    assert_eq!(ck["method"], "adjoint");
}

#[test]
fn resume_continues_to_the_same_result() {
    let dir = scratch();
    let scen = small_table(dir.path());
    let args = |gens: &str, out: &str| {
        vec![
            "optimize".to_string(),
            "--scenario".into(),
            scen.clone(),
            "--generations".into(),
            gens.into(),
            "--population".into(),
            "6".into(),
            "--out".into(),
            out.into(),
        ]
    };
    let a: Vec<String> = args("6", "full");
    cli_ok(
        dir.path(),
        &a.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    let b: Vec<String> = args("3", "part");
    cli_ok(
        dir.path(),
        &b.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    let mut c: Vec<String> = args("6", "part");
    c.extend(["--resume".to_string(), "part".to_string()]);
    cli_ok(
        dir.path(),
        &c.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    // Another seed would mix two runs: refused before any simulation.
    let mut d: Vec<String> = args("7", "other");
    d.extend([
        "--resume".to_string(),
        "part".to_string(),
        "--seed".into(),
        "9".into(),
    ]);
    let e = cli_err(
        dir.path(),
        &d.iter().map(String::as_str).collect::<Vec<_>>(),
        "--resume",
    );
    assert!(e.contains("seed = 1") && e.contains("9"), "{e}");
    // Refused before --out is made: no empty directory is left behind.
    assert!(!dir.path().join("other").exists());
    // A checkpoint whose optimizer state does not hold together is blamed
    // on --resume, not on --method.
    std::fs::create_dir(dir.path().join("bad")).unwrap();
    let mut ck = read_json(&dir.path().join("part/checkpoint.json"));
    ck["cma"]["sigma"] = serde_json::json!(-1.0);
    std::fs::write(
        dir.path().join("bad/checkpoint.json"),
        serde_json::to_vec(&ck).unwrap(),
    )
    .unwrap();
    let mut f: Vec<String> = args("6", "bad-out");
    f.extend(["--resume".to_string(), "bad".to_string()]);
    let e = cli_err(
        dir.path(),
        &f.iter().map(String::as_str).collect::<Vec<_>>(),
        "--resume",
    );
    assert!(e.contains("sigma"), "{e}");
    assert!(!dir.path().join("bad-out").exists());
    // Another scenario: refused, and nothing made either (in a new
    // directory two levels deep, neither level).
    let mut g: Vec<String> = args("6", "deep/er");
    g[2] = "table".into();
    g.extend(["--resume".to_string(), "part".to_string()]);
    let e = cli_err(
        dir.path(),
        &g.iter().map(String::as_str).collect::<Vec<_>>(),
        "--resume",
    );
    assert!(e.contains("scenario"), "{e}");
    assert!(!dir.path().join("deep").exists());
    // An --out that cannot become a directory is refused before the work.
    std::fs::write(dir.path().join("a-file"), b"x").unwrap();
    let h: Vec<String> = args("6", "a-file/run");
    cli_err(
        dir.path(),
        &h.iter().map(String::as_str).collect::<Vec<_>>(),
        "not a directory",
    );
    let full = read_json(&dir.path().join("full/result.json"));
    let part = read_json(&dir.path().join("part/result.json"));
    assert_eq!(full["weights"], part["weights"]);
    assert_eq!(full["run"]["method"], "cmaes");
    assert_eq!(full["run"]["evaluations"], 36);
    assert!(
        full["after"]["objective"].as_f64().unwrap()
            < full["before"]["objective"].as_f64().unwrap(),
        "{full:#}"
    );
    assert_eq!(
        read_json(&dir.path().join("full/history.json")),
        read_json(&dir.path().join("part/history.json"))
    );
}

#[test]
fn bad_arguments_exit_2_naming_the_argument() {
    let dir = scratch();
    fn base<'a>(extra: &[&'a str]) -> Vec<&'a str> {
        let mut v = vec!["optimize", "--out", "o"];
        v.extend_from_slice(extra);
        v
    }
    cli_err(dir.path(), &base(&["--scenario", "chair"]), "--scenario");
    cli_err(
        dir.path(),
        &base(&["--scenario", "table", "--generations", "0"]),
        "--generations",
    );
    for k in ["0", "50"] {
        let e = cli_err(dir.path(), &base(&["--scenario", "table", "--k", k]), "--k");
        assert!(e.contains(k), "{e}");
    }
    cli_err(
        dir.path(),
        &base(&["--scenario", "table", "--population", "1"]),
        "--population",
    );
    // L-BFGS has no population: refused, not silently ignored.
    let e = cli_err(
        dir.path(),
        &base(&[
            "--scenario",
            "table",
            "--method",
            "adjoint",
            "--population",
            "8",
        ]),
        "--population",
    );
    assert!(e.contains("CMA-ES"), "{e}");
    cli_err(
        dir.path(),
        &base(&["--scenario", "table", "--method", "newton"]),
        "--method",
    );
    let mut s = anistitch::design::DesignScenario::table().to_json();
    s["terms"][0] = serde_json::json!({"term": "wobble", "weight": 1});
    std::fs::write(dir.path().join("bad.json"), s.to_string()).unwrap();
    let e = cli_err(dir.path(), &base(&["--scenario", "bad.json"]), "--scenario");
    assert!(e.contains("terms[0]") && e.contains("wobble"), "{e}");
    s["terms"][0] = serde_json::json!({"term": "table_level", "weight": -2});
    std::fs::write(dir.path().join("neg.json"), s.to_string()).unwrap();
    let e = cli_err(dir.path(), &base(&["--scenario", "neg.json"]), "--scenario");
    assert!(e.contains("terms[0].weight"), "{e}");
    std::fs::write(dir.path().join("junk.json"), "{not json").unwrap();
    cli_err(
        dir.path(),
        &base(&["--scenario", "junk.json"]),
        "--scenario",
    );
    cli_err(
        dir.path(),
        &base(&["--scenario", "table", "--resume", "nowhere"]),
        "--resume",
    );
    assert!(!dir.path().join("o/result.json").exists());
    // A weight that passes its own check (finite, ≥ 0) but overflows every
    // evaluation: no design was found, so no result is written as one.
    let small: serde_json::Value =
        serde_json::from_slice(&std::fs::read(small_table(dir.path())).unwrap()).unwrap();
    let mut s = small;
    s["terms"] = serde_json::json!([{
        "term": "target_positions",
        "weight": 1e308,
        "points": [{"cloth": [5, 5], "target": [100.0, 100.0, 100.0]}]
    }]);
    std::fs::write(dir.path().join("huge.json"), s.to_string()).unwrap();
    let e = cli_err(
        dir.path(),
        &[
            "optimize",
            "--out",
            "huge",
            "--scenario",
            "huge.json",
            "--generations",
            "2",
            "--population",
            "4",
        ],
        "--scenario",
    );
    assert!(e.contains("finite objective"), "{e}");
    assert!(!dir.path().join("huge/result.json").exists());
}

#[test]
fn ctrl_c_stops_the_run_and_writes_the_best_so_far() {
    // SIGINT once the first checkpoint exists: the run stops at its next
    // evaluation, writes result.json and the maps of its best design, says
    // how to continue, and exits 130.
    stopped_by_signal(libc::SIGINT, 130);
}

#[test]
fn sigterm_stops_the_run_like_ctrl_c() {
    // What `kill`, `timeout`, `docker stop` and systemd send: the same
    // clean stop, exit 128 + 15.
    stopped_by_signal(libc::SIGTERM, 143);
}

fn stopped_by_signal(signal: libc::c_int, status: i32) {
    let dir = scratch();
    let scen = small_table(dir.path());
    let mut child = std::process::Command::new(bin())
        .args([
            "optimize",
            "--scenario",
            &scen,
            "--generations",
            "100000",
            "--population",
            "6",
            "--out",
            "run",
        ])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let run = dir.path().join("run");
    let t0 = std::time::Instant::now();
    while !run.join("checkpoint.json").exists() {
        assert!(t0.elapsed().as_secs() < 300, "no checkpoint after 300 s");
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // SAFETY: a plain kill(2) of our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(status), "{stderr}");
    assert!(stderr.contains("--resume"), "{stderr}");
    let r = read_json(&run.join("result.json"));
    assert_eq!(r["run"]["cancelled"], true, "{r}");
    assert!(r["after"]["tilt_deg"].as_f64().unwrap().is_finite(), "{r}");
    for f in ["density.png", "direction.png", "checkpoint.json"] {
        assert!(run.join(f).exists(), "{f}");
    }
}

#[test]
fn a_refused_machine_file_is_said_and_an_older_one_removed() {
    let dir = scratch();
    let d = dir.path();
    let scen = small_table(d);
    let run = |scenario: &str| {
        let out = cli(
            d,
            &[
                "optimize",
                "--scenario",
                scenario,
                "--generations",
                "1",
                "--population",
                "2",
                "--out",
                "run",
            ],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    run(&scen);
    assert!(d.join("run/stitches.dst").exists());
    // The same design planned for a 20 mm hoop: its DST breaks the hoop.
    let mut s = read_json(Path::new(&scen));
    s["plan"]["limits"] = serde_json::json!({"hoop_width_mm": 20.0, "hoop_height_mm": 20.0});
    let small = d.join("small-hoop.json");
    std::fs::write(&small, serde_json::to_vec(&s).unwrap()).unwrap();
    let stderr = run(&small.display().to_string());
    assert!(stderr.contains("stitches.dst not written"), "{stderr}");
    assert!(stderr.contains("plan.limits"), "{stderr}");
    assert!(!stderr.contains("allow_limit_violations"), "{stderr}");
    // The first run's file would pass for this design's: it is gone.
    assert!(!d.join("run/stitches.dst").exists());
    let r = read_json(&d.join("run/result.json"));
    assert!(r["dst_refused"].as_str().unwrap().contains("hoop"), "{r:#}");
}
