//! `anistitch plan` / `calibrate` end to end: determinism, limits, thesis
//! behaviours through the CLI, and bad input (exit 2, one line).

use crate::support::{cli, cli_err, cli_ok, scratch};
use std::path::Path;

fn maps(dir: &Path) {
    for (name, file) in [
        ("flat", "flat.png"),
        ("horizontal", "hor.png"),
        ("circles", "circles.png"),
        ("concentric", "conc.png"),
    ] {
        cli_ok(
            dir,
            &["maps", "example", name, "--size", "64", "--out", file],
        );
    }
}

fn json(dir: &Path, file: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join(file)).unwrap()).unwrap()
}

#[test]
fn plan_json_is_byte_identical_for_the_same_seed() {
    let d = scratch();
    let dir = d.path();
    maps(dir);
    let args = |out: &'static str, seed: &'static str| {
        vec![
            "plan",
            "--density",
            "flat.png",
            "--direction",
            "hor.png",
            "--points",
            "800",
            "--planner",
            "tree",
            "--seed",
            seed,
            "--out",
            out,
        ]
    };
    cli_ok(dir, &args("a.json", "7"));
    cli_ok(dir, &args("b.json", "7"));
    cli_ok(dir, &args("c.json", "8"));
    let a = std::fs::read(dir.join("a.json")).unwrap();
    assert_eq!(a, std::fs::read(dir.join("b.json")).unwrap());
    assert_ne!(a, std::fs::read(dir.join("c.json")).unwrap());
    let v = json(dir, "a.json");
    assert_eq!(v["version"], 1);
    assert_eq!(v["params"]["seed"], 7);
    assert_eq!(v["points"].as_array().unwrap().len(), 800);
    // A spanning tree: N − 1 edges in stitches + jumps.
    let edges = v["stitches"].as_array().unwrap().len() + v["jumps"].as_array().unwrap().len();
    assert_eq!(edges, 799);
    assert!(v["stats"]["scr"].is_number());
    assert!(v["needle_events"].as_array().unwrap().len() > 799);
}

#[test]
fn points_csv_is_read_with_or_without_header() {
    let d = scratch();
    let dir = d.path();
    maps(dir);
    let mut csv = String::from("x_mm,y_mm\n");
    for k in 0..400 {
        csv.push_str(&format!(
            "{},{}\n",
            2.5 + (k % 20) as f64 * 5.0,
            2.5 + (k / 20) as f64 * 5.0
        ));
    }
    std::fs::write(dir.join("p.csv"), &csv).unwrap();
    std::fs::write(dir.join("q.csv"), csv.split_once('\n').unwrap().1).unwrap();
    for f in ["p.csv", "q.csv"] {
        cli_ok(
            dir,
            &[
                "plan",
                "--points-csv",
                f,
                "--direction",
                "hor.png",
                "--planner",
                "tsp",
                "--out",
                "t.json",
                "--preview",
                "t.png",
                "--reversed-map",
                "r.png",
            ],
        );
        let v = json(dir, "t.json");
        let order = v["order"].as_array().unwrap();
        assert_eq!(order.len(), 400);
        let mut seen: Vec<u64> = order.iter().map(|x| x.as_u64().unwrap()).collect();
        seen.sort();
        assert_eq!(seen, (0..400).collect::<Vec<u64>>());
        assert!(
            std::fs::read(dir.join("t.png"))
                .unwrap()
                .starts_with(b"\x89PNG")
        );
        assert!(
            std::fs::read(dir.join("r.png"))
                .unwrap()
                .starts_with(b"\x89PNG")
        );
    }
}

#[test]
fn bad_input_names_the_argument() {
    let d = scratch();
    let dir = d.path();
    maps(dir);
    let base = [
        "plan",
        "--density",
        "flat.png",
        "--points",
        "200",
        "--out",
        "x.json",
    ];
    let with = |extra: &[&'static str]| {
        let mut v: Vec<&str> = base.to_vec();
        v.extend_from_slice(extra);
        v
    };
    cli_err(dir, &with(&["--planner", "forest"]), "--planner");
    cli_err(
        dir,
        &with(&["--planner", "tree", "--omega", "1.5"]),
        "--omega",
    );
    cli_err(
        dir,
        &with(&["--planner", "tree", "--omega", "NaN"]),
        "--omega",
    );
    cli_err(
        dir,
        &with(&["--planner", "tree", "--radius", "0"]),
        "--radius",
    );
    cli_err(
        dir,
        &with(&["--planner", "tree", "--radius", "-2"]),
        "--radius",
    );
    std::fs::write(dir.join("bow.json"), "[[[10,10],[20,20],[20,10],[10,20]]]").unwrap();
    cli_err(
        dir,
        &with(&["--planner", "tree", "--boundaries", "bow.json"]),
        "--boundaries",
    );
    std::fs::write(dir.join("nan.json"), "[[[10,10],[NaN,20]]]").unwrap();
    cli_err(
        dir,
        &with(&["--planner", "tree", "--boundaries", "nan.json"]),
        "--boundaries",
    );
    std::fs::write(dir.join("text.csv"), "x_mm,y_mm\n1,2\nfoo,bar\n").unwrap();
    let csv = |f: &'static str| {
        vec![
            "plan",
            "--points-csv",
            f,
            "--planner",
            "tree",
            "--out",
            "x.json",
        ]
    };
    cli_err(dir, &csv("text.csv"), "--points-csv");
    std::fs::write(dir.join("out.csv"), "10,10\n150,20\n").unwrap();
    cli_err(dir, &csv("out.csv"), "--points-csv");
    std::fs::write(dir.join("neg.csv"), "10,10\n-1,20\n").unwrap();
    cli_err(dir, &csv("neg.csv"), "--points-csv");
    cli_err(dir, &csv("missing.csv"), "--points-csv");
    // Nothing was written on failure.
    assert!(!dir.join("x.json").exists());
    let out = cli(
        dir,
        &["plan", "--points-csv", "text.csv", "--out", "x.json"],
    );
    assert_eq!(
        out.status.code(),
        Some(2),
        "missing --planner is a usage error"
    );
}
