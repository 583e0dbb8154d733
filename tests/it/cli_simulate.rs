//! `anistitch simulate …`: result.json and the rendered PNG from the real
//! binary, uniform and embroidered cloth, and bad input (exit 2).

use crate::support::*;

fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).expect("result.json")).expect("valid JSON")
}

#[test]
fn simulate_table_writes_result_and_render() {
    let dir = scratch();
    let out = cli_ok(
        dir.path(),
        &[
            "simulate",
            "--scenario",
            "table",
            "--out",
            "r.json",
            "--render",
            "r.png",
        ],
    );
    assert!(out.contains("tilt"), "{out}");
    let j = read_json(&dir.path().join("r.json"));
    let body = &j["body"];
    let tilt = body["tilt_deg"].as_f64().unwrap();
    assert!(tilt >= 3.0, "{tilt}");
    assert_eq!(body["corner_heights"].as_array().unwrap().len(), 4);
    assert_eq!(j["positions"].as_array().unwrap().len(), 900);
    for key in [
        "residual",
        "iterations",
        "saddles_left",
        "energy",
        "solve_time_s",
    ] {
        assert!(j[key].is_number(), "{key} missing: {j}");
    }
    assert!(j["residual"].as_f64().unwrap() <= 1e-9);
    assert_eq!(j["spring_stiffness"]["count"], 4 * 900 - 6 * 30 + 2);
    let img = image::open(dir.path().join("r.png")).expect("a PNG");
    assert!(img.width() >= 400);
}

#[test]
fn simulate_cube_with_maps_and_thesis_model() {
    let dir = scratch();
    cli_ok(
        dir.path(),
        &[
            "maps", "example", "gradient", "--size", "32", "--out", "d.png",
        ],
    );
    cli_ok(
        dir.path(),
        &[
            "maps",
            "example",
            "horizontal",
            "--size",
            "32",
            "--out",
            "n.png",
        ],
    );
    cli_ok(
        dir.path(),
        &[
            "simulate",
            "--scenario",
            "cube",
            "--density",
            "d.png",
            "--direction",
            "n.png",
            "--stiffness",
            "thesis",
            "--lattice",
            "20",
            "--omega",
            "0.3",
            "--out",
            "c.json",
        ],
    );
    let j = read_json(&dir.path().join("c.json"));
    assert_eq!(j["lattice"], 20);
    assert_eq!(j["stiffness_model"], "thesis");
    let (kmin, kmax) = (
        j["spring_stiffness"]["min"].as_f64().unwrap(),
        j["spring_stiffness"]["max"].as_f64().unwrap(),
    );
    assert!(kmax > kmin, "maps must vary the stiffness");
    assert!(j["body"]["tilt_deg"].as_f64().unwrap() > 0.0);
}

#[test]
fn simulate_bad_input_exits_2() {
    let dir = scratch();
    cli_ok(
        dir.path(),
        &[
            "maps", "example", "gradient", "--size", "16", "--out", "d.png",
        ],
    );
    cli_ok(
        dir.path(),
        &[
            "maps",
            "example",
            "horizontal",
            "--size",
            "16",
            "--out",
            "n.png",
        ],
    );
    let base = ["simulate", "--scenario", "table", "--out", "x.json"];
    let with = |extra: &[&'static str]| {
        let mut v: Vec<&str> = base.to_vec();
        v.extend_from_slice(extra);
        v
    };
    cli_err(dir.path(), &with(&["--lattice", "0"]), "--lattice");
    cli_err(dir.path(), &with(&["--lattice", "10000"]), "--lattice");
    cli_err(dir.path(), &with(&["--k-base", "NaN"]), "--k-base");
    cli_err(dir.path(), &with(&["--k-base=-5"]), "--k-base");
    cli_err(
        dir.path(),
        &with(&["--density", "d.png", "--omega", "2"]),
        "--omega",
    );
    // A negative value after a space is a value to refuse with its limit,
    // not an unknown flag `-0`.
    // Each names the limit it broke, a negative lattice included.
    for (arg, v, limit) in [
        ("--omega", "-0.1", "[0, 1]"),
        ("--k-base", "-5", "> 0"),
        ("--k-base", "0", "> 0"),
        ("--lattice", "-5", "2..=300"),
    ] {
        let e = cli_err(dir.path(), &with(&["--density", "d.png", arg, v]), arg);
        assert!(!e.contains("unexpected argument"), "{e}");
        assert!(e.contains(limit), "{arg} {v}: no limit {limit} in: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{e}");
    }
    // An output that cannot be written is refused before the solve, and
    // leaves the other output unwritten.
    cli_err(
        dir.path(),
        &[
            "simulate",
            "--scenario",
            "table",
            "--out",
            "r.json",
            "--render",
            "nowhere/x.png",
        ],
        "--render",
    );
    assert!(!dir.path().join("r.json").exists());
    cli_err(
        dir.path(),
        &["simulate", "--scenario", "table", "--out", "nowhere/r.json"],
        "--out",
    );
    // Two outputs naming one file, however spelt: refused before the
    // solve, nothing written.
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    let e = cli_err(
        dir.path(),
        &[
            "simulate",
            "--scenario",
            "table",
            "--out",
            "same",
            "--render",
            "sub/../same",
        ],
        "--render",
    );
    assert!(e.contains("--out"), "{e}");
    assert!(!dir.path().join("same").exists());
    // What only acts on embroidery is refused without a density map, not
    // ignored.
    for extra in [
        ["--direction", "n.png"],
        ["--omega", "0.5"],
        ["--k-map", "50"],
        ["--stiffness", "thesis"],
    ] {
        let e = cli_err(dir.path(), &with(&extra), extra[0]);
        assert!(e.contains("without --density"), "{e}");
    }
    // ω without a direction map under the default model, where every
    // spring gets k_m = ρ whatever ω: refused; under the thesis model it
    // acts (k_m = ω ρ) and is taken.
    let e = cli_err(
        dir.path(),
        &with(&["--density", "d.png", "--omega", "0.5"]),
        "--omega",
    );
    assert!(e.contains("without --direction"), "{e}");
    let stiffness = |omega: &'static str, out: &'static str| {
        cli_ok(
            dir.path(),
            &[
                "simulate",
                "--scenario",
                "cloth",
                "--lattice",
                "8",
                "--density",
                "d.png",
                "--stiffness",
                "thesis",
                "--omega",
                omega,
                "--out",
                out,
            ],
        );
        read_json(&dir.path().join(out))["spring_stiffness"]["max"]
            .as_f64()
            .unwrap()
    };
    assert!(stiffness("1", "w1.json") > stiffness("0", "w0.json"));
    // Maps of the wrong kind.
    cli_err(dir.path(), &with(&["--direction", "d.png"]), "--direction");
    cli_err(dir.path(), &with(&["--density", "n.png"]), "--density");
    cli_err(
        dir.path(),
        &with(&["--density", "missing.png"]),
        "--density",
    );
    assert!(!dir.path().join("x.json").exists());
}

#[test]
fn a_lattice_too_coarse_for_the_body_is_noted() {
    // 4 × 4 over 1 m: 0.33 m between particles against the table's 0.36 m
    // leg spacing. Solved, but said to mean little; 30 × 30 is not.
    let dir = scratch();
    let run = |lattice: &str| {
        let out = crate::support::cli(
            dir.path(),
            &[
                "simulate",
                "--scenario",
                "table",
                "--lattice",
                lattice,
                "--out",
                "r.json",
            ],
        );
        assert!(out.status.success(), "{out:?}");
        String::from_utf8(out.stderr).unwrap()
    };
    let coarse = run("4");
    assert!(
        coarse.contains("note: the lattice spacing 0.333 m") && coarse.contains("--lattice"),
        "{coarse}"
    );
    assert!(!run("30").contains("lattice spacing"));
}
