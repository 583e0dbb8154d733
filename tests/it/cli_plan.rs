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
fn calibrate_refuses_too_few_points_and_writes_a_table_that_follows_omega() {
    let dir = scratch();
    let d = dir.path();
    let e = cli_err(
        d,
        &["calibrate", "--points", "300", "--out", "c.json"],
        "--points",
    );
    assert!(e.contains("below the 1000 points"), "{e}");
    assert!(!d.join("c.json").exists());
    cli_ok(d, &["calibrate", "--points", "1000", "--out", "c.json"]);
    let table = json(d, "c.json");
    // The default (α, β) row: SCR grows with ω, the weight of alignment
    // in the cost, from near 0 to near 1 (at 400 points every ω gave
    // 0.99–1.03).
    let rows: Vec<&serde_json::Value> = table["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| {
            r["alpha"] == table["rows"][0]["alpha"] && r["beta"] == table["rows"][0]["beta"]
        })
        .collect();
    let scr = |omega: f64| {
        rows.iter()
            .find(|r| (r["omega"].as_f64().unwrap() - omega).abs() < 1e-9)
            .and_then(|r| r["scr"].as_f64())
            .unwrap()
    };
    assert!(scr(0.0) < 0.2 && scr(1.0) > 0.8, "{rows:?}");
    assert!(scr(0.0) < scr(0.5) && scr(0.5) < scr(1.0), "{rows:?}");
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
    // Every cell quoted (RFC 4180, as spreadsheets and Python's QUOTE_ALL
    // write it), with CRLF line ends: the same points.
    let quoted: String = csv
        .lines()
        .map(|l| {
            let (a, b) = l.split_once(',').unwrap();
            format!("\"{a}\",\"{b}\"\r\n")
        })
        .collect();
    std::fs::write(dir.join("quoted.csv"), quoted).unwrap();
    for f in ["p.csv", "q.csv", "quoted.csv"] {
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
    // Inline, the same bow tie is refused the same way.
    cli_err(
        dir,
        &with(&[
            "--planner",
            "tree",
            "--boundaries",
            "[[[10,10],[20,20],[20,10],[10,20]]]",
        ]),
        "--boundaries",
    );
    // And a good inline boundary is the one the plan keeps.
    cli_ok(
        dir,
        &[
            "plan",
            "--density",
            "flat.png",
            "--points",
            "200",
            "--planner",
            "tree",
            "--boundaries",
            " [[[50,10],[50,90]]]",
            "--out",
            "inline.json",
        ],
    );
    assert_eq!(
        json(dir, "inline.json")["boundaries"],
        serde_json::json!([[[50.0, 10.0], [50.0, 90.0]]])
    );
    // Maps of the wrong kind are used as given, with a note saying why
    // they look wrong (`simulate` refuses them).
    cli_ok(
        dir,
        &[
            "maps",
            "example",
            "horizontal",
            "--size",
            "32",
            "--out",
            "hz.png",
        ],
    );
    let out = cli(
        dir,
        &[
            "plan",
            "--density",
            "hz.png",
            "--direction",
            "flat.png",
            "--points",
            "200",
            "--planner",
            "tree",
            "--out",
            "kinds.json",
        ],
    );
    assert!(out.status.success(), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("note: --density:") && stderr.contains("looks like a direction map"),
        "{stderr}"
    );
    assert!(
        stderr.contains("note: --direction:") && stderr.contains("grey image"),
        "{stderr}"
    );
    std::fs::write(dir.join("nan.json"), "[[[10,10],[NaN,20]]]").unwrap();
    cli_err(
        dir,
        &with(&["--planner", "tree", "--boundaries", "nan.json"]),
        "--boundaries",
    );
    // A point of three numbers is named by its place and the rule.
    let e = cli_err(
        dir,
        &with(&["--planner", "tree", "--boundaries", "[[[1,1],[2,2,3]]]"]),
        "--boundaries",
    );
    assert!(e.contains("[0][1]") && e.contains("[x, y]"), "{e}");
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
    // A lone bad line is named, not taken silently as a header.
    std::fs::write(dir.join("semi.csv"), "10;10\n").unwrap();
    let e = cli_err(dir, &csv("semi.csv"), "--points-csv");
    assert!(e.contains("`10;10`"), "{e}");
    cli_err(dir, &csv("missing.csv"), "--points-csv");
    // Both read the direction map, and there is none.
    for flag in [&["--omega-from-blue"][..], &["--target-scr", "0.5"]] {
        let mut args = with(&["--planner", "tree"]);
        args.extend_from_slice(flag);
        let e = cli_err(dir, &args, flag[0]);
        assert!(e.contains("no direction map"), "{e}");
    }
    // Sampling inputs beside given points would be ignored: refused.
    for extra in [["--density", "flat.png"], ["--sampling", "dither"]] {
        let mut args = csv("p.csv");
        args.extend_from_slice(&extra);
        cli_err(dir, &args, extra[0]);
    }
    // The preview side is refused out of range, not clamped.
    for side in ["8", "5000", "-3"] {
        let e = cli_err(
            dir,
            &with(&[
                "--planner",
                "tree",
                "--preview",
                "p.png",
                "--preview-px",
                side,
            ]),
            "--preview-px",
        );
        assert!(e.contains("16..=4096"), "{e}");
    }
    assert!(!dir.join("p.png").exists());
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

// ---- Thesis behaviours (item 11), through the library façade. ----

use anistitch::maps::examples;
use anistitch::maps::{DecodeLimits, DensityMap, DirectionMap, FabricSize};
use anistitch::needle::NeedleKind;
use anistitch::pipeline::{self, PlanDocument, PlanParams, Planner};
use std::sync::atomic::AtomicBool;

fn example_maps(density: &str, direction: &str) -> (DensityMap, DirectionMap) {
    let fab = FabricSize::default();
    let lim = DecodeLimits::default();
    (
        DensityMap::from_png(&examples::png(density, 100).unwrap(), fab, &lim).unwrap(),
        DirectionMap::from_png(&examples::png(direction, 100).unwrap(), fab, &lim).unwrap(),
    )
}

fn params(planner: Planner, omega: f64) -> PlanParams {
    PlanParams {
        points: 3000,
        planner,
        omega: Some(omega),
        seed: 1,
        ..Default::default()
    }
}

fn scr(doc: &PlanDocument) -> f64 {
    // Recomputed here from the geometry: unaligned / aligned with the
    // 45° rule against the horizontal axis (independent of stats).
    let (mut al, mut un) = (0usize, 0usize);
    for s in &doc.stitches {
        let (a, b) = (doc.points[s[0]], doc.points[s[1]]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        if dx.abs() >= dy.abs() {
            al += 1;
        } else {
            un += 1;
        }
    }
    un as f64 / al as f64
}

#[test]
fn thesis_flat_horizontal_scr_follows_omega() {
    let (d, n) = example_maps("flat", "horizontal");
    let cancel = AtomicBool::new(false);
    let tree0 = pipeline::plan(&d, Some(&n), &params(Planner::Tree, 0.0), &cancel).unwrap();
    let s0 = scr(&tree0);
    // The PNG axis is (255, 128) → 0.2° off x: a stitch or two may differ.
    assert!((s0 - tree0.stats.scr.unwrap()).abs() < 0.01);
    assert!(s0 <= 0.1, "tree at ω = 0: SCR {s0}");
    // The TSP planner on the same points is worse at following n.
    let tsp0 = pipeline::plan_points(
        tree0.points.clone(),
        Some(&n),
        &params(Planner::Tsp, 0.0),
        &cancel,
    )
    .unwrap();
    assert!(scr(&tsp0) > s0, "tsp {} vs tree {s0}", scr(&tsp0));
    let mut last = s0;
    for w in [0.5, 1.0] {
        let doc = pipeline::plan_points(
            tree0.points.clone(),
            Some(&n),
            &params(Planner::Tree, w),
            &cancel,
        )
        .unwrap();
        let s = scr(&doc);
        assert!(s > last, "SCR must rise with ω: {last} then {s} at ω = {w}");
        last = s;
    }
    assert!((0.7..=1.3).contains(&last), "ω = 1 has no bias: SCR {last}");
}

#[test]
fn thesis_concentric_on_circles_density_stays_aligned() {
    let (d, n) = example_maps("circles", "concentric");
    let doc = pipeline::plan(
        &d,
        Some(&n),
        &params(Planner::Tree, 0.0),
        &AtomicBool::new(false),
    )
    .unwrap();
    let s = doc.stats.scr.unwrap();
    assert!(s <= 0.2, "SCR {s}");
}

/// Proper crossing by plain f64 cross products (an independent check; the
/// planner uses exact predicates and also refuses touching).
fn crosses(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let o = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    };
    o(a, b, c) * o(a, b, d) < 0.0 && o(c, d, a) * o(c, d, b) < 0.0
}

fn check_limits(doc: &PlanDocument) {
    let lim = doc.params.limits;
    let ev = &doc.needle_events;
    assert_eq!(ev[0].kind, NeedleKind::Jump);
    for w in ev.windows(2) {
        let d = ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt();
        assert!(d <= lim.max_stitch_mm + 1e-9, "move of {d} mm: {:?}", w[1]);
        if w[1].kind == NeedleKind::Stitch {
            assert!(
                d >= lim.min_stitch_mm - 1e-9,
                "stitch of {d} mm: {:?}",
                w[1]
            );
        }
    }
    // Penetrations within the hole radius of any penetration.
    let pens: Vec<[f64; 2]> = ev
        .iter()
        .filter(|e| e.kind == NeedleKind::Stitch)
        .map(|e| [e.x, e.y])
        .collect();
    let r2 = lim.hole_radius_mm.powi(2);
    let mut sorted = pens.clone();
    sorted.sort_by(|a, b| a[0].total_cmp(&b[0]));
    for (i, p) in sorted.iter().enumerate() {
        let mut n = 0;
        for q in sorted[i..]
            .iter()
            .take_while(|q| q[0] - p[0] <= lim.hole_radius_mm)
        {
            n += ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= r2) as u32;
        }
        for q in sorted[..i]
            .iter()
            .rev()
            .take_while(|q| p[0] - q[0] <= lim.hole_radius_mm)
        {
            n += ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= r2) as u32;
        }
        assert!(n <= lim.max_penetrations, "{n} penetrations near {p:?}");
    }
}

fn check_spans(doc: &PlanDocument) {
    // Every point is an endpoint of a stitch or jump, and (tree) the edges
    // form one spanning tree.
    let n = doc.points.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    let mut joined = 0;
    for e in doc.stitches.iter().chain(&doc.jumps) {
        let (a, b) = (find(&mut parent, e[0]), find(&mut parent, e[1]));
        assert_ne!(a, b, "cycle through {e:?}");
        parent[a] = b;
        joined += 1;
    }
    assert_eq!(joined, n - 1, "a spanning tree has N − 1 edges");
}

#[test]
fn thesis_boundaries_around_circles_are_never_crossed() {
    for planner in [Planner::Tree, Planner::Tsp] {
        let (d, n) = example_maps("circles", "circles-tangent");
        let fab = FabricSize::default();
        let p = PlanParams {
            boundaries: examples::circle_boundaries(fab, 48, 1.0),
            ..params(planner, 0.0)
        };
        let doc = pipeline::plan(&d, Some(&n), &p, &AtomicBool::new(false)).unwrap();
        for s in &doc.stitches {
            let (a, b) = (doc.points[s[0]], doc.points[s[1]]);
            for line in &doc.boundaries {
                for seg in line.windows(2) {
                    assert!(!crosses(a, b, seg[0], seg[1]), "{planner:?}: {a:?}-{b:?}");
                }
            }
        }
        // Sewn needle moves never cross either: only trims/jumps may.
        let ev = &doc.needle_events;
        for w in ev.windows(2) {
            if w[1].kind != NeedleKind::Stitch {
                continue;
            }
            let (a, b) = ([w[0].x, w[0].y], [w[1].x, w[1].y]);
            for line in &doc.boundaries {
                for seg in line.windows(2) {
                    assert!(
                        !crosses(a, b, seg[0], seg[1]),
                        "{planner:?} needle {a:?}-{b:?}"
                    );
                }
            }
        }
        // Five closed discs + the outside: at least five trimmed joins.
        assert!(
            doc.stats.needle.trims >= 5,
            "{planner:?}: {} trims",
            doc.stats.needle.trims
        );
        check_limits(&doc);
        match planner {
            Planner::Tree => check_spans(&doc),
            Planner::Tsp => {
                let mut o = doc.order.clone().unwrap();
                o.sort();
                assert_eq!(o, (0..doc.points.len()).collect::<Vec<_>>());
            }
        }
    }
}

#[test]
fn target_scr_lands_within_005_on_a_flat_map() {
    let (d, n) = example_maps("flat", "horizontal");
    for target in [0.3, 0.6] {
        let p = PlanParams {
            omega: None,
            target_scr: Some(target),
            ..params(Planner::Tree, 0.0)
        };
        let doc = pipeline::plan(&d, Some(&n), &p, &AtomicBool::new(false)).unwrap();
        let s = scr(&doc);
        assert!((s - target).abs() <= 0.05, "target {target}: SCR {s}");
        assert!(doc.stats.omega.is_some());
    }
}

mod props {
    use anistitch::maps::{DirectionMap, FabricSize};
    use anistitch::needle::MachineLimits;
    use anistitch::planning::{self, EdgeKind, OmegaSource, Planner, PlanningConfig};
    use proptest::prelude::*;
    use std::collections::HashMap;
    use std::sync::atomic::AtomicBool;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn tree_spans_acyclic_and_walk_sews_every_edge_twice(
            pts in proptest::collection::vec((0.5f64..49.5, 0.5f64..29.5), 2..150),
            omega in 0.0f64..=1.0,
            radius in 0.5f64..8.0,
            seed in 0u64..1000,
        ) {
            // Coincident points are one hole (a 0 mm stitch is not sewn):
            // keep distinct ones so every planned edge is a real move.
            let mut points: Vec<[f64; 2]> = Vec::new();
            for &(x, y) in &pts {
                if !points.iter().any(|p| p[0] == x && p[1] == y) {
                    points.push([x, y]);
                }
            }
            prop_assume!(points.len() >= 2);
            let fab = FabricSize::new(50.0, 30.0).unwrap();
            let dir = DirectionMap::uniform(Some([0.6, 0.8]), fab).unwrap();
            // No shortening or hole cap, so every planned edge is sewn.
            let limits = MachineLimits { min_stitch_mm: 0.0, max_penetrations: 1000, ..Default::default() };
            let cfg = PlanningConfig {
                planner: Planner::Tree,
                omega: OmegaSource::Global(omega),
                radius_mm: radius,
                limits,
                seed,
                ..Default::default()
            };
            let plan = planning::plan_stitches(&points, &fab, Some(&dir), &cfg, &AtomicBool::new(false)).unwrap();
            let n = points.len();
            prop_assert_eq!(plan.edges.len(), n - 1);
            let mut uf: Vec<usize> = (0..n).collect();
            fn find(p: &mut [usize], mut x: usize) -> usize {
                while p[x] != x { p[x] = p[p[x]]; x = p[x]; }
                x
            }
            for e in &plan.edges {
                let (a, b) = (find(&mut uf, e.from), find(&mut uf, e.to));
                prop_assert_ne!(a, b);
                uf[a] = b;
            }
            // Walk: consecutive needle positions at planned points, each
            // tree edge traversed exactly twice (once per direction).
            let idx: HashMap<(u64, u64), usize> = points
                .iter()
                .enumerate()
                .map(|(i, p)| ((p[0].to_bits(), p[1].to_bits()), i))
                .collect();
            let mut seq: Vec<usize> = Vec::new();
            for ev in &plan.needle_events {
                // Lock stitches and jump waypoints lie between points.
                if let Some(&i) = idx.get(&(ev.x.to_bits(), ev.y.to_bits()))
                    && seq.last() != Some(&i)
                {
                    seq.push(i);
                }
            }
            let mut count: HashMap<(usize, usize), usize> = HashMap::new();
            for w in seq.windows(2) {
                *count.entry((w[0], w[1])).or_default() += 1;
            }
            for e in &plan.edges {
                prop_assert_eq!(count.get(&(e.from, e.to)).copied().unwrap_or(0), 1, "{:?} down", e);
                prop_assert_eq!(count.get(&(e.to, e.from)).copied().unwrap_or(0), 1, "{:?} back", e);
                if e.kind == EdgeKind::Stitch {
                    let d = ((points[e.from][0] - points[e.to][0]).powi(2) + (points[e.from][1] - points[e.to][1]).powi(2)).sqrt();
                    prop_assert!(d <= radius.max(limits.max_stitch_mm) + 1e-9);
                }
            }
            prop_assert_eq!(count.values().sum::<usize>(), 2 * (n - 1));
        }
    }
}

#[test]
fn plan_dst_writes_the_machine_file_in_the_same_run() {
    let d = scratch();
    let dir = d.path();
    maps(dir);
    let out = cli_ok(
        dir,
        &[
            "plan",
            "--density",
            "flat.png",
            "--direction",
            "hor.png",
            "--points",
            "600",
            "--planner",
            "tree",
            "--out",
            "p.json",
            "--dst",
            "p.dst",
        ],
    );
    assert!(out.contains("wrote"), "{out}");
    let plan = json(dir, "p.json");
    let stitches = plan["needle_events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "stitch")
        .count();
    // The independent reader sees the plan's stitches (pyembroidery counts
    // the travel to the first stitch as jumps, not stitches).
    let dst = dir.join("p.dst");
    let got = crate::support::run_python(
        "import sys, pyembroidery as p\n\
         pat = p.read_dst(sys.argv[1])\n\
         print(sum(1 for s in pat.stitches if s[2] == p.STITCH))",
        &[dst.to_str().unwrap()],
    );
    assert_eq!(got.trim().parse::<usize>().unwrap(), stitches);
    // An unwritable machine file is an error naming --dst.
    crate::support::cli_err(
        dir,
        &[
            "plan",
            "--density",
            "flat.png",
            "--points",
            "50",
            "--planner",
            "tsp",
            "--out",
            "q.json",
            "--dst",
            "no/such/dir/q.dst",
        ],
        "--dst",
    );
}

#[test]
fn a_plan_made_mostly_of_bridges_says_the_direction_decided_little() {
    let d = scratch();
    let dir = d.path();
    maps(dir);
    let run = |points: &str, radius: &str| {
        cli_ok(
            dir,
            &[
                "plan",
                "--density",
                "flat.png",
                "--direction",
                "hor.png",
                "--points",
                points,
                "--planner",
                "tree",
                "--radius",
                radius,
                "--out",
                "p.json",
            ],
        )
    };
    // 300 points on 100 × 100 mm are ≈ 5.8 mm apart: a 5 mm radius graph
    // is mostly isolated points, joined by bridges.
    let out = run("300", "5");
    let v = json(dir, "p.json");
    let (bridges, candidates) = (
        v["stats"]["bridges"].as_u64().unwrap(),
        v["stats"]["candidate_edges"].as_u64().unwrap(),
    );
    assert!(
        bridges > candidates,
        "{bridges} bridges, {candidates} candidate edges"
    );
    assert!(out.contains("note:") && out.contains("bridges"), "{out}");
    assert!(out.contains("about 5.8 mm apart"), "{out}");
    // A radius above the spacing: the graph holds, no note.
    let out = run("300", "12");
    assert!(!out.contains("bridges"), "{out}");
}

#[test]
fn points_reached_only_by_jumps_are_counted_as_unsewn() {
    // Two sewable clusters and a point 40 mm from both: with a 5 mm
    // radius the tree reaches it only by jumps, and nothing holds it.
    let pts = vec![
        [10.0, 10.0],
        [12.0, 10.0],
        [14.0, 10.5],
        [50.0, 50.0],
        [80.0, 80.0],
        [82.0, 80.5],
    ];
    for planner in [Planner::Tree, Planner::Tsp] {
        let params = PlanParams {
            planner,
            radius_mm: 5.0,
            ..Default::default()
        };
        let doc = pipeline::plan_points(
            pts.clone(),
            None,
            &params,
            &std::sync::atomic::AtomicBool::new(false),
        )
        .unwrap();
        let sewn = |i: usize| doc.stitches.iter().any(|e| e.contains(&i));
        let by_hand = (0..pts.len()).filter(|&i| !sewn(i)).count();
        assert_eq!(by_hand, 1, "{planner:?}: {:?}", doc.stitches);
        assert_eq!(doc.stats.unsewn_points, 1, "{planner:?}");
    }
}

#[test]
fn thesis_tsp_tours_avoid_jumps_whatever_alpha_and_beta() {
    // Every point of these maps has neighbours well within the longest
    // stitch, so a tour needs no jump at all (the tree planner makes
    // none). Under eq. 3.5 a jump cost about what a poor stitch does (500
    // isotropic points: 95 jumps), and with β > α a long aligned jump
    // looked ever cheaper (calibrate's α = e, β = e^1.5 did not finish
    // 400 points in 85 s). A planned jump now costs more than any stitch.
    let cancel = AtomicBool::new(false);
    let (d, n) = example_maps("flat", "horizontal");
    let cases: [(Option<&DirectionMap>, f64, f64, f64, usize); 3] = [
        (None, 0.0, 2.0, 1.5, 500),
        (Some(&n), 0.5, 2.0, 1.5, 500),
        (Some(&n), 0.5, std::f64::consts::E, 1.5f64.exp(), 400),
    ];
    for (dir, omega, alpha, beta, points) in cases {
        let p = PlanParams {
            points,
            planner: Planner::Tsp,
            omega: Some(omega),
            alpha,
            beta,
            seed: 1,
            ..Default::default()
        };
        let doc = pipeline::plan(&d, dir, &p, &cancel).unwrap();
        let order = doc.order.as_ref().expect("a TSP plan has an order");
        let mut seen = order.clone();
        seen.sort();
        assert_eq!(seen, (0..points).collect::<Vec<_>>());
        // Jumps counted from the geometry: consecutive tour points more
        // than the longest stitch apart.
        let max = p.limits.max_stitch_mm;
        let long = order
            .windows(2)
            .filter(|w| {
                let (a, b) = (doc.points[w[0]], doc.points[w[1]]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() > max
            })
            .count();
        assert!(
            long * 100 <= points,
            "α {alpha}, β {beta}, ω {omega}: {long} jumps among {points} points"
        );
        assert_eq!(doc.stats.planned_jumps, long);
    }
}

#[test]
fn tsp_sews_tour_edges_longer_than_the_longest_stitch_in_pieces() {
    // Points about 2.6 mm apart and a 1.43 mm longest stitch: the tree's
    // walk splits each edge into pieces; the TSP made every edge a jump
    // ("none of the 4 086 events is a stitch"). Now both sew within the
    // neighbour radius and split what is longer than the machine's stitch.
    let (d, n) = example_maps("gradient", "horizontal");
    let cancel = AtomicBool::new(false);
    let mut p = params(Planner::Tsp, 0.5);
    p.points = 1500;
    p.limits.max_stitch_mm = 1.43;
    p.limits.min_stitch_mm = 0.5;
    let doc = pipeline::plan(&d, Some(&n), &p, &cancel).unwrap();
    assert!(
        doc.stats.planned_jumps * 100 <= doc.points.len(),
        "{} jumps",
        doc.stats.planned_jumps
    );
    assert!(doc.stats.planned_stitches + 1 >= doc.points.len() - doc.stats.planned_jumps);
    let sewn = doc
        .needle_events
        .iter()
        .filter(|e| e.kind == NeedleKind::Stitch)
        .count();
    assert!(sewn > doc.points.len(), "{sewn} stitches");
    check_limits(&doc);
}

#[test]
fn a_refused_dst_leaves_none_of_the_requested_outputs() {
    let d = scratch();
    let dir = d.path();
    maps(dir);
    // A 200 mm fabric on the 100 mm hoop --dst assumes: the machine file
    // is refused, so the run wrote nothing whole.
    cli_err(
        dir,
        &[
            "plan",
            "--density",
            "flat.png",
            "--points",
            "300",
            "--planner",
            "tree",
            "--fabric-mm",
            "200x200",
            "--out",
            "big.json",
            "--preview",
            "big.png",
            "--dst",
            "big.dst",
        ],
        "--dst",
    );
    for f in ["big.json", "big.png", "big.dst"] {
        assert!(!dir.join(f).exists(), "{f} was written");
    }
    // A plan with no stitch (one point) has no machine file either; an
    // older plan.json under --out is left as it was.
    std::fs::write(dir.join("one.csv"), "x,y\n50,50\n").unwrap();
    std::fs::write(dir.join("old.json"), "older").unwrap();
    cli_err(
        dir,
        &[
            "plan",
            "--points-csv",
            "one.csv",
            "--planner",
            "tree",
            "--out",
            "old.json",
            "--dst",
            "one.dst",
        ],
        "--dst",
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("old.json")).unwrap(),
        "older"
    );
    assert!(!dir.join("one.dst").exists());
    // A device that refuses the write (a full disk) fails the run before
    // any file is put in place.
    if Path::new("/dev/full").exists() {
        cli_err(
            dir,
            &[
                "plan",
                "--density",
                "flat.png",
                "--points",
                "50",
                "--planner",
                "tree",
                "--out",
                "full.json",
                "--preview",
                "/dev/full",
            ],
            "--preview",
        );
        assert!(!dir.join("full.json").exists());
    }
    // No temporary is left beside the outputs.
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn conflicting_stitch_limits_are_said_under_the_flag_given() {
    let d = scratch();
    let dir = d.path();
    maps(dir);
    let run = |extra: &[&str], needle: &str| {
        let mut args = vec![
            "plan",
            "--density",
            "flat.png",
            "--points",
            "50",
            "--planner",
            "tree",
            "--out",
            "x.json",
        ];
        args.extend_from_slice(extra);
        let e = cli_err(dir, &args, needle);
        // Flag vocabulary only: no field name of the library's.
        assert!(!e.contains("_mm") && !e.contains("limits:"), "{e}");
        e
    };
    // Only --max-stitch given: 1 mm cannot split a long move into stitches
    // over the default 0.5 mm (2 × 0.5 + 0.43 = 1.43 mm).
    let e = run(
        &["--max-stitch", "1"],
        "error: --max-stitch: 1 is below 1.43 mm",
    );
    assert!(e.contains("--min-stitch (default 0.5)"), "{e}");
    let e = run(
        &["--max-stitch", "0.5"],
        "error: --max-stitch: 0.5 is not longer",
    );
    assert!(e.contains("--min-stitch (default 0.5)"), "{e}");
    // Both given: under --min-stitch, naming --max-stitch's value.
    let e = run(
        &["--min-stitch", "3", "--max-stitch", "2"],
        "error: --min-stitch: 3 is not shorter than --max-stitch 2",
    );
    assert!(!e.contains("default"), "{e}");
    // (4 − 3 × 0.1·√2) / 2 = 1.788…, shown rounded down.
    run(
        &["--min-stitch", "3", "--max-stitch", "4"],
        "error: --min-stitch: 3 is above 1.78, the most --max-stitch 4 allows",
    );
    // One limit out of its own range.
    run(
        &["--min-stitch", "13"],
        "error: --min-stitch: 13 is outside the allowed range 0..=5",
    );
    assert!(!dir.join("x.json").exists());
}

#[test]
fn help_states_the_ranges_and_defaults_the_code_uses() {
    let d = scratch();
    let dir = d.path();
    let help = cli_ok(dir, &["plan", "--help"]);
    let flag = |name: &str| -> String {
        let at = help
            .find(&format!("      {name} <"))
            .unwrap_or_else(|| panic!("no {name} in {help}"));
        let rest = &help[at + 6..];
        let end = rest.find("\n      -").unwrap_or(rest.len());
        rest[..end].split_whitespace().collect::<Vec<_>>().join(" ")
    };
    // The defaults README.md gives.
    for (name, expected) in [
        ("--alpha", "[1, 1e6] [default: 2]"),
        ("--beta", "[1, 1e6] [default: 1.5]"),
        ("--radius", "[default: 5]"),
        ("--max-stitch", "[default: 12.1]"),
        ("--min-stitch", "[default: 0.5]"),
        ("--max-penetrations", "[default: 8]"),
        ("--seed", "byte-identical plan.json [default: 0]"),
    ] {
        let text = flag(name);
        assert!(text.contains(expected), "{name}: {text}");
    }
    assert!(!help.contains("(> 1)"), "{help}");
    // The ends of the ranges said are accepted and just beyond them
    // refused. α = 1 exactly, on a tiny plan.
    cli_ok(
        dir,
        &["maps", "example", "flat", "--size", "32", "--out", "f.png"],
    );
    cli_ok(
        dir,
        &[
            "plan",
            "--density",
            "f.png",
            "--points",
            "20",
            "--planner",
            "tree",
            "--alpha",
            "1",
            "--beta",
            "1",
            "--out",
            "a.json",
        ],
    );
    let sim = cli_ok(dir, &["simulate", "--help"]);
    assert!(sim.contains("2..=300"), "{sim}");
    let e = cli_err(
        dir,
        &[
            "simulate",
            "--scenario",
            "table",
            "--lattice",
            "301",
            "--out",
            "s.json",
        ],
        "--lattice",
    );
    assert!(e.contains("2..=300"), "{e}");
    let insp = cli_ok(dir, &["inspect", "--help"]);
    assert!(insp.contains("1..=100"), "{insp}");
}
