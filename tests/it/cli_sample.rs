//! `anistitch sample`: CSV and preview written, summary printed, and every
//! kind of bad input refused with exit 2 and one line naming the argument.

use crate::support::*;
use std::path::Path;

fn read_csv(path: &Path) -> Vec<[f64; 2]> {
    let text = std::fs::read_to_string(path).expect("csv");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x_mm,y_mm"));
    lines
        .map(|l| {
            let (x, y) = l.split_once(',').expect("two columns");
            [x.parse().unwrap(), y.parse().unwrap()]
        })
        .collect()
}

#[test]
fn sample_writes_points_preview_and_summary() {
    let dir = scratch();
    cli_ok(
        dir.path(),
        &[
            "maps", "example", "gradient", "--size", "64", "--out", "g.png",
        ],
    );
    for method in ["dither", "stratified", "cvt"] {
        let out = format!("{method}.csv");
        let mut args = vec![
            "sample",
            "--density",
            "g.png",
            "--method",
            method,
            "--points",
            "1500",
            "--seed",
            "3",
            "--out",
            &out,
            "--preview",
            "p.png",
            "--fabric-mm",
            "120x80",
        ];
        // Only the CVT iterates (the others refuse the option).
        if method == "cvt" {
            args.extend(["--iterations", "30"]);
        }
        let stdout = cli_ok(dir.path(), &args);
        let pts = read_csv(&dir.path().join(&out));
        assert!(
            (pts.len() as f64 - 1500.0).abs() <= 15.0,
            "{method}: {}",
            pts.len()
        );
        assert!(
            pts.iter()
                .all(|p| p[0] > 0.0 && p[0] < 120.0 && p[1] > 0.0 && p[1] < 80.0)
        );
        // Density rises to the right (x), so the right half holds more.
        let right = pts.iter().filter(|p| p[0] > 60.0).count();
        assert!(right * 2 > pts.len() + pts.len() / 5, "{method}: {right}");
        assert!(
            stdout.contains(&format!("points: {}", pts.len())),
            "{stdout}"
        );
        assert!(stdout.contains("density exponent: "), "{stdout}");
        assert!(stdout.contains("iterations: "), "{stdout}");
        let img = image::open(dir.path().join("p.png")).expect("preview");
        assert_eq!((img.width(), img.height()), (800, 533));
    }
}

#[test]
fn sample_accepts_builtin_examples_and_is_deterministic() {
    let dir = scratch();
    let args = |out: &'static str, seed: &'static str| {
        [
            "sample",
            "--density",
            "example:circles",
            "--example-px",
            "64",
            "--points",
            "800",
            "--seed",
            seed,
            "--out",
            out,
        ]
    };
    cli_ok(dir.path(), &args("a.csv", "1"));
    cli_ok(dir.path(), &args("b.csv", "1"));
    cli_ok(dir.path(), &args("c.csv", "2"));
    let a = std::fs::read(dir.path().join("a.csv")).unwrap();
    assert_eq!(a, std::fs::read(dir.path().join("b.csv")).unwrap());
    assert_ne!(a, std::fs::read(dir.path().join("c.csv")).unwrap());
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG that declares w × h pixels and carries no image data.
fn bomb_png(w: u32, h: u32) -> Vec<u8> {
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    let mut c = b"IHDR".to_vec();
    c.extend_from_slice(&w.to_be_bytes());
    c.extend_from_slice(&h.to_be_bytes());
    c.extend_from_slice(&[8, 0, 0, 0, 0]);
    out.extend_from_slice(&13u32.to_be_bytes());
    out.extend_from_slice(&c);
    out.extend_from_slice(&crc32(&c).to_be_bytes());
    out
}

/// Exit 2, exactly one line on stderr, naming `arg` once (not `--points:
/// points: …`).
fn refused(dir: &Path, args: &[&str], arg: &str) {
    let stderr = cli_err(dir, args, arg);
    assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
    let field = arg.trim_start_matches('-').replace('-', "_");
    assert!(
        !stderr.contains(&format!("{arg}: {field}:")),
        "{args:?}: the field is named twice: {stderr}"
    );
}

#[test]
fn bad_sample_input_exits_2_naming_the_argument() {
    let dir = scratch();
    let d = dir.path();
    cli_ok(
        d,
        &["maps", "example", "flat", "--size", "32", "--out", "ok.png"],
    );
    let good = std::fs::read(d.join("ok.png")).unwrap();
    std::fs::write(d.join("text.png"), b"this is not a PNG at all").unwrap();
    std::fs::write(d.join("trunc.png"), &good[..good.len() / 2]).unwrap();
    std::fs::write(d.join("bomb.png"), bomb_png(200_000, 200_000)).unwrap();
    let with = |density: &'static str, extra: &[&'static str]| {
        let mut v = vec!["sample", "--density", density, "--out", "o.csv"];
        v.extend_from_slice(extra);
        v
    };
    refused(d, &with("missing.png", &[]), "--density");
    // A direction example is no density map (the service says the same).
    refused(d, &with("example:horizontal", &[]), "--density");
    refused(d, &with("text.png", &[]), "--density");
    refused(d, &with("trunc.png", &[]), "--density");
    refused(d, &with("bomb.png", &[]), "--density");
    refused(d, &with("example:nope", &[]), "--density");
    refused(d, &with("ok.png", &["--points", "0"]), "--points");
    refused(
        d,
        &with("ok.png", &["--points", "1000000000000"]),
        "--points",
    );
    refused(d, &with("ok.png", &["--points", "-5"]), "--points");
    refused(d, &with("ok.png", &["--points", "many"]), "--points");
    refused(d, &with("ok.png", &["--fabric-mm", "0x100"]), "--fabric-mm");
    refused(
        d,
        &with("ok.png", &["--fabric-mm", "-10x100"]),
        "--fabric-mm",
    );
    refused(
        d,
        &with("ok.png", &["--fabric-mm", "NaNx100"]),
        "--fabric-mm",
    );
    refused(d, &with("ok.png", &["--fabric-mm", "wide"]), "--fabric-mm");
    // Below one DST unit (0.1 mm) no fabric can be sewn: refused with the
    // limit, not sampled into "white everywhere".
    refused(
        d,
        &with("ok.png", &["--fabric-mm", "1e-300x100"]),
        "--fabric-mm",
    );
    let e = cli_err(d, &with("ok.png", &["--fabric-mm", "0.05"]), "--fabric-mm");
    assert!(e.contains(">= 0.1"), "{e}");
    refused(d, &with("ok.png", &["--method", "voronoi"]), "--method");
    refused(d, &with("ok.png", &["--iterations", "-1"]), "--iterations");
    // An option of another method is refused, not silently ignored.
    for (method, flag) in [
        ("dither", "--iterations"),
        ("stratified", "--no-capacity"),
        ("dither", "--no-capacity"),
        ("cvt", "--raster"),
        ("stratified", "--raster"),
    ] {
        let mut extra = vec!["--method", method, flag];
        if flag == "--iterations" {
            extra.push("5");
        }
        let args = with("ok.png", &extra);
        refused(d, &args, flag);
        let e = cli_err(d, &args, flag);
        assert!(e.contains("only --method"), "{e}");
    }
    refused(
        d,
        &with("ok.png", &["--supersampling", "99"]),
        "--supersampling",
    );
    // A white map has nothing to sample.
    let white = image::GrayImage::from_pixel(8, 8, image::Luma([255u8]));
    white.save(d.join("white.png")).unwrap();
    refused(d, &with("white.png", &[]), "--density");
    refused(
        d,
        &[
            "sample",
            "--density",
            "ok.png",
            "--out",
            "/nonexistent/dir/o.csv",
        ],
        "--out",
    );
}

#[test]
fn points_of_the_smallest_fabric_stay_strictly_inside_and_distinct() {
    // A 0.1 mm fabric (one DST unit) with 500 points: the CSV holds the
    // sampled points exactly: none on the border, none merged (6 fixed
    // decimals put some on x = 0.000000).
    let dir = scratch();
    for method in ["stratified", "cvt", "dither"] {
        let out = format!("{method}.csv");
        cli_ok(
            dir.path(),
            &[
                "sample",
                "--density",
                "example:flat",
                "--example-px",
                "64",
                "--method",
                method,
                "--points",
                "500",
                "--fabric-mm",
                "0.1",
                "--out",
                &out,
            ],
        );
        let pts = read_csv(&dir.path().join(&out));
        assert!(!pts.is_empty(), "{method}");
        for p in &pts {
            assert!(
                p[0] > 0.0 && p[0] < 0.1 && p[1] > 0.0 && p[1] < 0.1,
                "{method}: {p:?} on or outside the border"
            );
        }
        let mut keys: Vec<(u64, u64)> = pts
            .iter()
            .map(|p| (p[0].to_bits(), p[1].to_bits()))
            .collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), pts.len(), "{method}: coincident points");
    }
}

#[test]
fn text_outputs_named_as_another_kind_are_refused_before_the_work() {
    // `sample --out o.png` wrote CSV into a .png while the picture
    // outputs already refused a wrong name; now every output's name is
    // checked against what it holds, before anything is read or written.
    let dir = scratch();
    let d = dir.path();
    cli_ok(
        d,
        &["maps", "example", "flat", "--size", "16", "--out", "ok.png"],
    );
    let plan = |out: &'static str, extra: &[&'static str]| {
        let mut v = vec![
            "plan",
            "--density",
            "ok.png",
            "--points",
            "10",
            "--planner",
            "tree",
            "--out",
            out,
        ];
        v.extend_from_slice(extra);
        v
    };
    for (args, arg, what) in [
        (
            vec![
                "sample",
                "--density",
                "ok.png",
                "--points",
                "10",
                "--out",
                "o.png",
            ],
            "--out",
            "writes CSV; name the file .csv, not .png",
        ),
        (
            vec![
                "simulate",
                "--scenario",
                "cloth",
                "--lattice",
                "4",
                "--out",
                "r.dst",
            ],
            "--out",
            "writes JSON; name the file .json, not .dst",
        ),
        (
            vec!["calibrate", "--out", "table.png"],
            "--out",
            "writes JSON",
        ),
        (plan("p.csv", &[]), "--out", "writes JSON"),
        (
            plan("p.json", &["--preview", "p.jpg"]),
            "--preview",
            "writes a PNG",
        ),
    ] {
        let e = cli_err(d, &args, arg);
        assert!(e.contains(what), "{args:?}: {e}");
    }
    for f in ["o.png", "r.dst", "table.png", "p.csv", "p.json"] {
        assert!(!d.join(f).exists(), "{f} was written");
    }
    // Any other name for a text output is the user's choice.
    cli_ok(
        d,
        &[
            "sample",
            "--density",
            "ok.png",
            "--points",
            "10",
            "--out",
            "points.txt",
        ],
    );
    assert!(
        std::fs::read_to_string(d.join("points.txt"))
            .unwrap()
            .lines()
            .count()
            >= 10
    );
}
