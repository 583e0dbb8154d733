//! Machine files checked by an independent reader: pyembroidery 1.5.1 (in
//! the pinned oracle venv) reads what `anistitch::export` writes, and the
//! needle path it sees is compared with the one we meant, in machine units.
//! CSV and SVG, which pyembroidery cannot read, are parsed with Python's
//! own csv and xml modules.

use crate::support::*;
use anistitch::export::{self, ExportConfig, Exported, Format, dst};
use anistitch::{NeedleEvent, NeedleKind};
use serde_json::Value;
use std::path::Path;

/// A path element in pyembroidery's frame: 0.1 mm, y down, absolute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cmd {
    Stitch,
    Jump,
    Trim,
    Color,
}

/// Reference model of what a machine does with our events, written from
/// the format notes, not from the writer: the needle starts at the hoop
/// centre; the first stitch and the first after a trim are reached by
/// travel; travel of d units needs ceil(max|d| / per_record) records; a
/// long stitch is carried or split as the notes say (§1.6).
pub fn expected_raw(
    exp: &Exported,
    events: &[NeedleEvent],
    per_record: i64,
    trim_jumps: usize,
    implicit_trims: bool,
) -> Vec<(Cmd, i64, i64, usize)> {
    let f = exp.frame;
    let units = |e: &NeedleEvent| {
        (
            ((e.x - f.origin_x_mm) * 10.0).round() as i64,
            ((e.y - f.origin_y_mm) * 10.0).round() as i64, // y down, like pyembroidery
        )
    };
    let records = |a: (i64, i64), b: (i64, i64)| {
        let span = (b.0 - a.0).abs().max((b.1 - a.1).abs());
        ((span + per_record - 1) / per_record) as usize
    };
    let split = |a: (i64, i64), b: (i64, i64), i: usize, n: usize| {
        let t = i as f64 / n as f64;
        (
            a.0 + ((b.0 - a.0) as f64 * t).round() as i64,
            a.1 + ((b.1 - a.1) as f64 * t).round() as i64,
        )
    };
    let mut out = vec![];
    let mut cur = (0i64, 0i64);
    let mut cut = true;
    let mut sewing = false;
    for e in events {
        let p = units(e);
        match e.kind {
            NeedleKind::Stitch => {
                let n = records(cur, p);
                if cut {
                    // Travel all the way, then penetrate.
                    if p != cur {
                        out.push((Cmd::Jump, p.0, p.1, n));
                    }
                } else if n > 1 && (!sewing || n - 1 < trim_jumps) {
                    // Carried by n − 1 jumps, sewn by the last record.
                    let q = split(cur, p, n - 1, n);
                    out.push((Cmd::Jump, q.0, q.1, n - 1));
                } else if n > 1 {
                    // That many jumps would cut: sewn in n equal parts.
                    for i in 1..n {
                        let q = split(cur, p, i, n);
                        out.push((Cmd::Stitch, q.0, q.1, 1));
                    }
                }
                out.push((Cmd::Stitch, p.0, p.1, 1));
                cut = false;
                sewing = true;
            }
            NeedleKind::Jump => out.push((Cmd::Jump, p.0, p.1, records(cur, p))),
            NeedleKind::Trim => {
                if implicit_trims {
                    // DST and JEF have no trim code: `trim_jumps` jumps
                    // that go nowhere, read as a trim only after stitching.
                    out.push((Cmd::Jump, cur.0, cur.1, trim_jumps));
                } else {
                    out.push((Cmd::Trim, cur.0, cur.1, 0));
                }
                out.push((Cmd::Jump, p.0, p.1, records(cur, p)));
                cut = true;
                sewing = false;
            }
            NeedleKind::ColorChange => {
                out.push((Cmd::Color, cur.0, cur.1, 0));
                out.push((Cmd::Jump, p.0, p.1, records(cur, p)));
                sewing = false;
            }
        }
        cur = p;
    }
    out
}

/// Merge travel as readers do: consecutive jumps are one travel; a trim or
/// colour change takes the travel after it; a travel of `trim_at` records
/// or more after stitching is a trim; travel that goes nowhere is dropped.
pub fn normalize(raw: &[(Cmd, i64, i64, usize)], trim_at: Option<usize>) -> Vec<(Cmd, i64, i64)> {
    let mut out: Vec<(Cmd, i64, i64)> = vec![];
    let mut pos = (0i64, 0i64);
    let mut i = 0;
    let mut stitched = false;
    while i < raw.len() {
        let (c, x, y, _) = raw[i];
        match c {
            Cmd::Stitch => {
                out.push((Cmd::Stitch, x, y));
                pos = (x, y);
                stitched = true;
                i += 1;
            }
            _ => {
                let lead = if c == Cmd::Jump { None } else { Some(c) };
                let start = pos;
                let mut n = 0;
                let mut end = (x, y);
                let mut j = if lead.is_some() { i + 1 } else { i };
                while j < raw.len() && raw[j].0 == Cmd::Jump {
                    n += raw[j].3;
                    end = (raw[j].1, raw[j].2);
                    j += 1;
                }
                let kind = match lead {
                    Some(k) => Some(k),
                    None if stitched && trim_at.is_some_and(|t| n >= t) => Some(Cmd::Trim),
                    None if end != start => Some(Cmd::Jump),
                    None => None,
                };
                if let Some(k) = kind {
                    if k != Cmd::Jump {
                        stitched = false;
                    }
                    out.push((k, end.0, end.1));
                }
                pos = end;
                i = j;
            }
        }
    }
    out
}

const READ: &str = r#"
import json, sys
import pyembroidery as pe
out = []
for path, fmt, settings in json.loads(sys.argv[1]):
    p = getattr(pe, "read_" + fmt)(path, settings)
    out.append({
        "stitches": [[int(s[0]), int(s[1]), s[2] & pe.COMMAND_MASK] for s in p.stitches],
        "extras": {k: v for k, v in p.extras.items() if isinstance(v, str)},
        "bounds": list(p.bounds()),
    })
print(json.dumps(out))
"#;

/// Read files with pyembroidery: (path, reader name, settings JSON).
pub fn pyembroidery_read(files: &[(&Path, &str, Value)]) -> Vec<Value> {
    let arg: Vec<Value> = files
        .iter()
        .map(|(p, f, s)| serde_json::json!([p.display().to_string(), f, s]))
        .collect();
    let out = run_python(READ, &[&serde_json::to_string(&arg).unwrap()]);
    serde_json::from_str::<Vec<Value>>(&out).expect("reader JSON")
}

/// pyembroidery's commands → path elements (one record per JUMP).
pub fn from_pyembroidery(v: &Value) -> Vec<(Cmd, i64, i64, usize)> {
    v["stitches"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|s| {
            let (x, y, c) = (
                s[0].as_i64().unwrap(),
                s[1].as_i64().unwrap(),
                s[2].as_i64().unwrap(),
            );
            let cmd = match c {
                0 => Cmd::Stitch,
                1 => Cmd::Jump,
                2 => Cmd::Trim,
                3 | 5 => Cmd::Color,
                4 => return None, // END
                other => panic!("unexpected pyembroidery command {other}"),
            };
            Some((cmd, x, y, 1))
        })
        .collect()
}

/// Our DST reader's needle path in the reference model's terms: machine
/// units, +y down (as pyembroidery reports), trims after 3 jumps.
pub fn reader_path(design: &dst::DstDesign) -> Vec<(Cmd, i64, i64)> {
    design
        .machine_events(3)
        .iter()
        .map(|e| {
            let c = match e.kind {
                NeedleKind::Stitch => Cmd::Stitch,
                NeedleKind::Jump => Cmd::Jump,
                NeedleKind::Trim => Cmd::Trim,
                NeedleKind::ColorChange => Cmd::Color,
            };
            (c, e.x as i64, -(e.y as i64))
        })
        .collect()
}

/// Compare two paths element by element, positions within ±1 unit.
pub fn assert_same_path(what: &str, got: &[(Cmd, i64, i64)], want: &[(Cmd, i64, i64)]) {
    let count = |p: &[(Cmd, i64, i64)], c| p.iter().filter(|e| e.0 == c).count();
    for c in [Cmd::Stitch, Cmd::Jump, Cmd::Trim, Cmd::Color] {
        assert_eq!(count(got, c), count(want, c), "{what}: count of {c:?}");
    }
    assert_eq!(got.len(), want.len(), "{what}: path length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            g.0 == w.0 && (g.1 - w.1).abs() <= 1 && (g.2 - w.2).abs() <= 1,
            "{what}: element {i}: got {g:?}, want {w:?}"
        );
    }
}

/// A synthetic plan-like path: serpentine rows of 0.85 mm stitches 0.84 mm
/// apart over most of a 100 mm fabric, a trim between blocks of rows, a
/// colour change half way; `rows` × 104 stitches.
pub fn rows_path(rows: usize, rows_per_block: usize) -> Vec<NeedleEvent> {
    let mut ev = vec![];
    for r in 0..rows {
        let y = 6.0 + 0.84 * r as f64;
        let xs: Vec<f64> = (0..104)
            .map(|i| 6.0 + 0.85 * i as f64 + 0.11 * (r % 5) as f64)
            .collect();
        let xs: Vec<f64> = if r % 2 == 0 {
            xs
        } else {
            xs.into_iter().rev().collect()
        };
        if r > 0 && r % rows_per_block == 0 {
            if r == rows_per_block * (rows / rows_per_block / 2) {
                ev.push(NeedleEvent {
                    kind: NeedleKind::ColorChange,
                    x: xs[0],
                    y,
                });
            } else {
                ev.push(NeedleEvent::trim(xs[0], y));
            }
        }
        for x in xs {
            ev.push(NeedleEvent::stitch(x, y));
        }
    }
    ev
}

/// Circles of 3 mm stitches with travel between them (jumps ≤ 2 DST
/// records) and a trim before the last ring.
pub fn circles_path() -> Vec<NeedleEvent> {
    let mut ev = vec![];
    let centres = [
        (30.0, 30.0, 12.0),
        (70.0, 30.0, 8.0),
        (50.0, 70.0, 20.0),
        (50.0, 70.0, 6.0),
    ];
    for (k, &(cx, cy, r)) in centres.iter().enumerate() {
        let n = (2.0 * std::f64::consts::PI * r / 3.0).ceil() as usize;
        let start = (cx + r, cy);
        if k == 3 {
            ev.push(NeedleEvent::trim(start.0, start.1));
        } else if k > 0 {
            ev.push(NeedleEvent::jump(start.0, start.1));
        }
        for i in 0..=n {
            let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
            ev.push(NeedleEvent::stitch(cx + r * a.cos(), cy + r * a.sin()));
        }
    }
    ev
}

fn check_formats(name: &str, events: &[NeedleEvent], cfg: &ExportConfig) {
    let dir = scratch();
    let mut files = vec![];
    let mut written = vec![];
    for (format, reader, settings, per, trim_at) in [
        (Format::Dst, "dst", serde_json::json!({}), 121, Some(3)),
        (
            Format::Dst,
            "dst",
            serde_json::json!({"trim_at": 1000000000, "clipping": false}),
            121,
            None,
        ),
        (Format::Exp, "exp", serde_json::json!({}), 127, None),
        (
            Format::Jef,
            "jef",
            serde_json::json!({"trims": true, "trim_distance": null}),
            127,
            Some(3),
        ),
        (Format::Pes, "pes", serde_json::json!({}), 2047, None),
    ] {
        let out =
            export::export(events, format, cfg).unwrap_or_else(|e| panic!("{name} {format}: {e}"));
        let path = dir
            .path()
            .join(format!("{name}-{}.{}", files.len(), format.extension()));
        std::fs::write(&path, &out.bytes).unwrap();
        files.push((path, reader, settings));
        written.push((out, per, trim_at));
    }
    let refs: Vec<(&Path, &str, Value)> = files
        .iter()
        .map(|(p, r, s)| (p.as_path(), *r, s.clone()))
        .collect();
    let read = pyembroidery_read(&refs);
    for (k, ((out, per, trim_at), v)) in written.iter().zip(&read).enumerate() {
        let what = format!("{name} as {} ({})", out.format, files[k].2);
        let tj = if out.format == Format::Pes {
            usize::MAX
        } else {
            3
        };
        let implicit = matches!(out.format, Format::Dst | Format::Jef);
        let raw = expected_raw(out, events, *per, tj, implicit);
        let got = from_pyembroidery(v);
        if k == 1 {
            // Raw DST read (no trim synthesis, no clipping): one entry per
            // record, identical to our own reader's records.
            let ours = dst::read(&out.bytes).unwrap();
            assert_eq!(got.len(), ours.records.len(), "{what}: record count");
            let (mut x, mut y) = (0i64, 0i64);
            for (i, (g, r)) in got.iter().zip(&ours.records).enumerate() {
                x += r.dx as i64;
                y -= r.dy as i64;
                let kind = match r.command {
                    dst::DstCommand::Stitch => Cmd::Stitch,
                    dst::DstCommand::Jump => Cmd::Jump,
                    _ => Cmd::Color,
                };
                assert_eq!((g.0, g.1, g.2), (kind, x, y), "{what}: record {i}");
            }
            // Our reader's needle path equals the reference model.
            let mine = reader_path(&ours);
            assert_same_path(
                &format!("{what}, our reader"),
                &mine,
                &normalize(&raw, Some(3)),
            );
            continue;
        }
        let want = normalize(&raw, *trim_at);
        let got = normalize(&got, *trim_at);
        assert_same_path(&what, &got, &want);
        // Counts against the safety report too.
        let r = &out.report;
        let n = |c| got.iter().filter(|e| e.0 == c).count();
        if r.longest_stitch_mm <= 12.1 {
            // Nothing split: one penetration per stitch event.
            assert_eq!(n(Cmd::Stitch), r.stitches, "{what}");
        }
        assert_eq!(n(Cmd::Color), r.color_changes, "{what}");
        if out.format == Format::Dst {
            assert_eq!(n(Cmd::Trim), r.trims + r.jump_runs_read_as_trims, "{what}");
            // Header: pyembroidery's own reader sees our ST and CO.
            let ours = dst::read(&out.bytes).unwrap();
            assert_eq!(
                v["extras"]["ST"],
                Value::String((ours.records.len() + 1).to_string())
            );
            assert_eq!(
                v["extras"]["CO"],
                Value::String(r.color_changes.to_string())
            );
        }
        // Bounds (y down) and the longest stitch, from pyembroidery's stitches.
        let b = &v["bounds"];
        let [x0, y0, x1, y1] = r.bounds_mm;
        let near = |a: &Value, mm: f64| (a.as_f64().unwrap() - mm * 10.0).abs() <= 1.0;
        assert!(
            near(&b[0], x0) && near(&b[2], x1) && near(&b[1], -y1) && near(&b[3], -y0),
            "{what}: bounds {b} vs {:?}",
            r.bounds_mm
        );
        let mut longest = 0.0f64;
        for w in got.windows(2) {
            if w[0].0 == Cmd::Stitch && w[1].0 == Cmd::Stitch {
                longest = longest.max(((w[1].1 - w[0].1) as f64).hypot((w[1].2 - w[0].2) as f64));
            }
        }
        // Within the limit, or (when overridden) within one record.
        let bound = if r.violations.is_empty() {
            cfg.limits.max_stitch_mm * 10.0 + 1.0
        } else {
            *per as f64 * std::f64::consts::SQRT_2
        };
        assert!(longest <= bound, "{what}: longest stitch {longest}");
        if r.longest_stitch_mm <= 12.1 {
            assert!(
                (longest - r.longest_stitch_mm * 10.0).abs() <= 1.5,
                "{what}: {longest} vs {}",
                r.longest_stitch_mm
            );
        }
    }
}

#[test]
fn oracle_reads_a_large_rows_path_in_every_format() {
    // 105 rows × 104 = 10 920 stitches, 12 trims and a colour change.
    let ev = rows_path(105, 8);
    assert!(ev.iter().filter(|e| e.kind == NeedleKind::Stitch).count() > 10_000);
    assert!(ev.iter().filter(|e| e.kind == NeedleKind::Trim).count() >= 10);
    let cfg = ExportConfig {
        placement: export::Placement::CentreFabric {
            width_mm: 100.0,
            height_mm: 100.0,
        },
        ..Default::default()
    };
    check_formats("rows", &ev, &cfg);
}

#[test]
fn oracle_reads_a_run_longer_than_a_pes_section_in_every_format() {
    // 72 800 stitches in one run: more than a PES section's 65 535 points
    // (PES used to refuse it); rows 0.128 mm apart keep it in the hoop.
    let mut ev = vec![];
    for r in 0..700 {
        let y = 5.0 + 0.128 * r as f64;
        for i in 0..104 {
            let i = if r % 2 == 0 { i } else { 103 - i };
            ev.push(NeedleEvent::stitch(5.0 + 0.85 * i as f64, y));
        }
    }
    let cfg = ExportConfig {
        placement: export::Placement::CentreFabric {
            width_mm: 100.0,
            height_mm: 100.0,
        },
        // Rows this close put more than 8 penetrations in one hole.
        allow_limit_violations: true,
        ..Default::default()
    };
    check_formats("pes-sections", &ev, &cfg);
}

#[test]
fn oracle_reads_circles_with_jumps_and_a_trim() {
    check_formats("circles", &circles_path(), &ExportConfig::default());
}

#[test]
fn oracle_reads_long_stitches_and_long_travel_written_with_override() {
    // A 30 mm and a 50 mm stitch (split), a 45 mm jump (read as a trim by
    // DST machines), trims at the hoop edge; written only with the override.
    let ev = vec![
        NeedleEvent::stitch(2.0, 2.0),
        NeedleEvent::stitch(32.0, 2.0),
        NeedleEvent::stitch(32.0, 52.0),
        NeedleEvent::jump(77.0, 52.0),
        NeedleEvent::stitch(78.0, 53.0),
        NeedleEvent::trim(99.9, 99.9),
        NeedleEvent::stitch(99.0, 99.9),
        NeedleEvent {
            kind: NeedleKind::ColorChange,
            x: 10.0,
            y: 90.0,
        },
        NeedleEvent::stitch(11.0, 90.0),
        NeedleEvent::trim(11.0, 90.0),
    ];
    let strict = ExportConfig {
        placement: export::Placement::CentreFabric {
            width_mm: 100.0,
            height_mm: 100.0,
        },
        ..Default::default()
    };
    assert!(export::export(&ev, Format::Dst, &strict).is_err());
    let cfg = ExportConfig {
        allow_limit_violations: true,
        ..strict
    };
    let r = export::safety_report(&ev, &cfg).unwrap();
    assert_eq!(r.jump_runs_read_as_trims, 1);
    // The raw records of the over-long stitches stay within ±121 (pyembroidery
    // would raise on anything else when reading with its raw decoder too).
    check_formats("long", &ev, &cfg);
}

#[test]
fn csv_and_svg_are_read_by_independent_parsers() {
    let ev = circles_path();
    let cfg = ExportConfig::default();
    let dir = scratch();
    let csv = export::export(&ev, Format::Csv, &cfg).unwrap();
    let svg = export::export(&ev, Format::Svg, &cfg).unwrap();
    let (pc, ps) = (dir.path().join("c.csv"), dir.path().join("s.svg"));
    std::fs::write(&pc, &csv.bytes).unwrap();
    std::fs::write(&ps, &svg.bytes).unwrap();
    let out = run_python(
        r#"
import csv, json, sys, xml.etree.ElementTree as ET
rows = list(csv.reader(open(sys.argv[1], newline="")))
stitches = [[r[1], float(r[2]), float(r[3])] for r in rows if r[0] == "*"]
variables = {r[1]: r[2] for r in rows if r[0] == ">"}
root = ET.parse(sys.argv[2]).getroot()
ns = {"s": "http://www.w3.org/2000/svg"}
polys = [[[float(v) for v in p.split(",")] for p in pl.get("points").split()] for pl in root.iter("{http://www.w3.org/2000/svg}polyline")]
lines = [l.get("class") for l in root.iter("{http://www.w3.org/2000/svg}line")]
print(json.dumps({"stitches": stitches, "vars": variables, "polys": polys, "lines": lines,
  "width": root.get("width"), "height": root.get("height"), "viewBox": root.get("viewBox")}))
"#,
        &[pc.to_str().unwrap(), ps.to_str().unwrap()],
    );
    let v: Value = serde_json::from_str(&out).unwrap();
    let f = csv.frame;
    // CSV: one line per event plus END, absolute mm, +y up (machine frame).
    let rows = v["stitches"].as_array().unwrap();
    assert_eq!(rows.len(), ev.len() + 1);
    for (e, r) in ev.iter().zip(rows) {
        let kind = match e.kind {
            NeedleKind::Stitch => "STITCH",
            NeedleKind::Jump => "JUMP",
            NeedleKind::Trim => "TRIM",
            NeedleKind::ColorChange => "COLOR",
        };
        assert_eq!(r[0], kind);
        let (x, y) = (e.x - f.origin_x_mm, -(e.y - f.origin_y_mm));
        assert!(
            (r[1].as_f64().unwrap() - x).abs() <= 0.05 + 1e-9
                && (r[2].as_f64().unwrap() - y).abs() <= 0.05 + 1e-9
        );
    }
    assert_eq!(rows.last().unwrap()[0], "END");
    assert_eq!(
        v["vars"]["STITCH_COUNT:"],
        Value::String((ev.len() + 1).to_string())
    );
    // SVG: one polyline per run of stitches with exactly its points (mm, y down).
    let polys = v["polys"].as_array().unwrap();
    let mut runs: Vec<Vec<(f64, f64)>> = vec![];
    let mut prev_stitch = false;
    for e in &ev {
        if e.kind == NeedleKind::Stitch {
            if !prev_stitch {
                runs.push(vec![]);
            }
            runs.last_mut()
                .unwrap()
                .push((e.x - f.origin_x_mm, e.y - f.origin_y_mm));
        }
        prev_stitch = e.kind == NeedleKind::Stitch;
    }
    assert_eq!(polys.len(), runs.len());
    for (p, run) in polys.iter().zip(&runs) {
        let p = p.as_array().unwrap();
        assert_eq!(p.len(), run.len());
        for (q, w) in p.iter().zip(run) {
            assert!(
                (q[0].as_f64().unwrap() - w.0).abs() <= 0.05 + 1e-9
                    && (q[1].as_f64().unwrap() - w.1).abs() <= 0.05 + 1e-9
            );
        }
    }
    assert_eq!(
        v["lines"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|l| *l == "trim")
            .count(),
        1
    );
    assert_eq!(
        v["lines"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|l| *l == "jump")
            .count(),
        2
    );
    // True size: width/height in mm equal the viewBox extent.
    let vb: Vec<f64> = v["viewBox"]
        .as_str()
        .unwrap()
        .split(' ')
        .map(|s| s.parse().unwrap())
        .collect();
    assert_eq!(v["width"].as_str().unwrap(), format!("{:.1}mm", vb[2]));
    assert_eq!(v["height"].as_str().unwrap(), format!("{:.1}mm", vb[3]));
    let r = &svg.report;
    assert!((vb[2] - (r.design_size_mm.0 + 2.0)).abs() < 0.051);
}

#[test]
fn pyembroidery_written_dst_is_read_by_our_reader() {
    // Files written by pyembroidery (the notes' second vector and a pattern
    // with full_jump), read back here: same stitches as pyembroidery reads.
    let dir = scratch();
    let a = dir.path().join("a.dst");
    let b = dir.path().join("b.dst");
    run_python(
        r#"
import sys, pyembroidery as pe
q = pe.EmbPattern()
q.stitch_abs(0, 0); q.stitch_abs(300, 0); q.trim(); q.move_abs(300, 250)
q.stitch_abs(300, 250); q.stitch_abs(310, 250); q.color_change(); q.stitch_abs(320, 250); q.end()
pe.write_dst(q, sys.argv[1])
r = pe.EmbPattern()
for i in range(200):
    r.stitch_abs(-400 + 4 * i, 300 * ((i // 50) % 2))
r.trim(); r.move_abs(100, -200); r.stitch_abs(120, -200); r.end()
pe.write_dst(r, sys.argv[2], {"full_jump": True})
"#,
        &[a.to_str().unwrap(), b.to_str().unwrap()],
    );
    let read = pyembroidery_read(&[
        (&a, "dst", serde_json::json!({})),
        (&b, "dst", serde_json::json!({})),
    ]);
    for (path, v) in [(&a, &read[0]), (&b, &read[1])] {
        let d = dst::read(&std::fs::read(path).unwrap()).unwrap();
        let mine: Vec<(Cmd, i64, i64)> = d
            .machine_events(3)
            .iter()
            .map(|e| {
                let c = match e.kind {
                    NeedleKind::Stitch => Cmd::Stitch,
                    NeedleKind::Jump => Cmd::Jump,
                    NeedleKind::Trim => Cmd::Trim,
                    NeedleKind::ColorChange => Cmd::Color,
                };
                (c, e.x as i64, -(e.y as i64))
            })
            .collect();
        let theirs = normalize(&from_pyembroidery(v), Some(3));
        assert_same_path(&path.display().to_string(), &mine, &theirs);
    }
}

/// Needle events of a real plan: a built-in density (and direction) map,
/// CVT points, the tree planner, the walk with its limits.
fn real_plan(
    density: &str,
    direction: Option<&str>,
    points: usize,
    boundaries: bool,
) -> Vec<NeedleEvent> {
    use anistitch::maps::{DecodeLimits, DensityMap, DirectionMap, FabricSize, examples};
    use anistitch::pipeline::{PlanParams, plan};
    let fabric = FabricSize::default();
    let limits = DecodeLimits::default();
    let d = DensityMap::from_png(&examples::png(density, 128).unwrap(), fabric, &limits).unwrap();
    let dir = direction
        .map(|n| DirectionMap::from_png(&examples::png(n, 128).unwrap(), fabric, &limits).unwrap());
    let params = PlanParams {
        points,
        boundaries: if boundaries {
            examples::circle_boundaries(fabric, 48, 1.02)
        } else {
            Vec::new()
        },
        seed: 3,
        ..PlanParams::default()
    };
    let doc = plan(
        &d,
        dir.as_ref(),
        &params,
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap();
    doc.needle_events
}

#[test]
fn oracle_reads_real_plans_of_the_example_maps() {
    let count = |ev: &[NeedleEvent], k: NeedleKind| ev.iter().filter(|e| e.kind == k).count();
    let cfg = ExportConfig {
        placement: export::Placement::CentreFabric {
            width_mm: 100.0,
            height_mm: 100.0,
        },
        ..Default::default()
    };
    // Flat density, horizontal stitches: the tree walk sews each edge down
    // and back, so 6 000 points give more than 10 000 stitches.
    let flat = real_plan("flat", Some("horizontal"), 6000, false);
    assert!(
        count(&flat, NeedleKind::Stitch) > 10_000,
        "{}",
        count(&flat, NeedleKind::Stitch)
    );
    check_formats("real-flat", &flat, &cfg);
    let gradient = real_plan("gradient", Some("concentric"), 2000, false);
    check_formats("real-gradient", &gradient, &cfg);
    // Boundaries around the circles close regions off: each is planned
    // apart and joined by jump + trim, so the file has several trims.
    let circles = real_plan("circles", Some("circles-tangent"), 3000, true);
    assert!(
        count(&circles, NeedleKind::Trim) >= 3,
        "{}",
        count(&circles, NeedleKind::Trim)
    );
    check_formats("real-circles", &circles, &cfg);
}
