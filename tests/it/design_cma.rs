//! CMA-ES against independent oracles: a replay of `cma.purecma` (fixtures
//! from `tests/oracle/purecma_replay.py`), pycma 4.6.0's median evaluation
//! counts (measured, notes §4.2) and pycma's bound transformation (live,
//! in the pinned venv).

use crate::support::*;
use anistitch::design::{BoxBounds, CmaConfig, CmaParams, CmaState, StopReason, Termination};
use std::sync::atomic::AtomicBool;

fn vec_f(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// max |a − b| relative to max |b| (entries near 0 have no relative error
/// of their own).
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

#[test]
fn one_tell_replays_purecma_to_1e_10() {
    let text = std::fs::read_to_string(root().join("tests/oracle/purecma_replay.json")).unwrap();
    let fix: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut checked = 0;
    for case in fix["cases"].as_array().unwrap() {
        let n = case["dim"].as_u64().unwrap() as usize;
        let p = &case["params"];
        let lam = p["lam"].as_u64().unwrap() as usize;
        let ours = CmaParams::purecma(n, lam);
        // Our purecma constants are computed by our code, not copied.
        for (name, v) in [
            ("mueff", ours.mueff),
            ("cc", ours.cc),
            ("cs", ours.cs),
            ("c1", ours.c1),
            ("cmu", ours.cmu),
            ("damps", ours.damps),
            ("chiN", ours.chi_n),
        ] {
            let want = p[name].as_f64().unwrap();
            assert!(
                (v - want).abs() <= 1e-14 * want.abs(),
                "{name}: {v} vs {want}"
            );
        }
        assert!(rel_err(&ours.weights, &vec_f(&p["weights"])) < 1e-14);
        let states = case["states"].as_array().unwrap();
        for g in 0..case["X"].as_array().unwrap().len() {
            let before = &states[g];
            let after = &states[g + 1];
            let mut s = CmaState::new(&CmaConfig {
                population: Some(lam),
                ..CmaConfig::new(vec_f(&before["xmean"]), before["sigma"].as_f64().unwrap())
            })
            .unwrap();
            s.params = ours.clone();
            s.mean = vec_f(&before["xmean"]);
            s.sigma = before["sigma"].as_f64().unwrap();
            s.cov = before["C"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(vec_f)
                .collect();
            s.ps = vec_f(&before["ps"]);
            s.pc = vec_f(&before["pc"]);
            let ce = before["counteval"].as_u64().unwrap();
            s.run_evaluations = ce;
            s.total_evaluations = ce;
            s.generation = ce / lam as u64;
            s.refresh_eigen();
            let xs: Vec<Vec<f64>> = case["X"][g].as_array().unwrap().iter().map(vec_f).collect();
            let f = vec_f(&case["f"][g]);
            s.tell(&xs, &f).unwrap();
            let cov_want: Vec<f64> = after["C"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(vec_f)
                .collect();
            let name = case["name"].as_str().unwrap();
            for (what, got, want) in [
                ("m", s.mean.clone(), vec_f(&after["xmean"])),
                ("C", s.cov.clone(), cov_want),
                ("p_sigma", s.ps.clone(), vec_f(&after["ps"])),
                ("p_c", s.pc.clone(), vec_f(&after["pc"])),
                (
                    "sigma",
                    vec![s.sigma],
                    vec![after["sigma"].as_f64().unwrap()],
                ),
            ] {
                let e = rel_err(&got, &want);
                assert!(
                    e < 1e-10,
                    "{name} generation {g}: {what} relative error {e:e}"
                );
            }
            checked += 1;
        }
    }
    assert!(checked >= 90, "{checked} generations replayed");
}

fn evals_to_target(f: fn(&[f64]) -> f64, n: usize, x0: f64, sigma0: f64, seed: u64) -> Option<u64> {
    let cfg = CmaConfig {
        seed,
        termination: Termination {
            ftarget: Some(1e-8),
            tolfun: 0.0,
            tolfunhist: 0.0,
            tolx: 0.0,
            ..Termination::default()
        },
        ..CmaConfig::new(vec![x0; n], sigma0)
    };
    let out = anistitch::design::minimize(&cfg, f, &AtomicBool::new(false)).unwrap();
    let s = out.state;
    (s.stop == Some(StopReason::Ftarget)).then(|| s.best.unwrap().evaluation)
}

fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}
fn ellipsoid(x: &[f64]) -> f64 {
    let n = x.len();
    x.iter()
        .enumerate()
        .map(|(i, v)| 1e6f64.powf(i as f64 / (n - 1) as f64) * v * v)
        .sum()
}
fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[0] * w[0] - w[1]).powi(2) + (w[0] - 1.0).powi(2))
        .sum()
}

#[test]
fn median_evaluations_within_25_percent_of_pycma() {
    // pycma 4.6.0 medians (evals_best, f ≤ 1e-8), notes §4.2.
    type Case = (&'static str, fn(&[f64]) -> f64, usize, f64, f64, f64);
    let cases: [Case; 6] = [
        ("sphere", sphere, 10, 1.0, 1.0, 1358.0),
        ("sphere", sphere, 20, 1.0, 1.0, 2554.0),
        ("ellipsoid", ellipsoid, 10, 1.0, 1.0, 4070.0),
        ("ellipsoid", ellipsoid, 20, 1.0, 1.0, 12507.0),
        ("rosenbrock", rosenbrock, 10, 0.0, 0.5, 4914.0),
        ("rosenbrock", rosenbrock, 20, 0.0, 0.5, 15904.0),
    ];
    let mut report = Vec::new();
    for (name, f, n, x0, s0, pycma) in cases {
        let mut hits: Vec<u64> = (1..=11)
            .filter_map(|seed| evals_to_target(f, n, x0, s0, seed))
            .collect();
        assert!(
            hits.len() >= 8,
            "{name} n={n}: only {}/11 runs reached 1e-8",
            hits.len()
        );
        hits.sort();
        let med = hits[hits.len() / 2] as f64;
        report.push(format!("{name} n={n}: median {med} vs pycma {pycma}"));
        assert!(
            (med - pycma).abs() <= 0.25 * pycma,
            "{name} n={n}: median {med} evaluations, pycma {pycma}"
        );
    }
    eprintln!("{}", report.join("\n"));
}

#[test]
fn bound_transform_matches_pycma() {
    let bounds = [
        (-1.0, 2.0),
        (0.0, 1.0),
        (1.0, 11.0),
        (-30.0, -29.5),
        (-3.0, 3.0),
    ];
    let ys: Vec<f64> = (-60..=60).map(|k| k as f64 * 0.37 + 0.013).collect();
    let script = r#"
import sys, json
from cma.transformations import BoxConstraintsLinQuadTransformation as T
b = json.loads(sys.argv[1]); ys = json.loads(sys.argv[2])
out = []
for lb, ub in b:
    t = T([[lb, ub]])
    out.append([float(t([y])[0]) for y in ys])
print(json.dumps(out))
"#;
    let b_json =
        serde_json::to_string(&bounds.iter().map(|(l, u)| vec![*l, *u]).collect::<Vec<_>>())
            .unwrap();
    let y_json = serde_json::to_string(&ys).unwrap();
    let out = run_python(script, &[&b_json, &y_json]);
    let want: Vec<Vec<f64>> = serde_json::from_str(out.trim()).unwrap();
    for ((lb, ub), w) in bounds.iter().zip(want) {
        for (y, wv) in ys.iter().zip(w) {
            let got = BoxBounds::transform_coordinate(*y, *lb, *ub);
            assert!(
                (got - wv).abs() <= 1e-12 * (1.0 + wv.abs()),
                "[{lb}, {ub}] y {y}: {got} vs pycma {wv}"
            );
        }
    }
}
