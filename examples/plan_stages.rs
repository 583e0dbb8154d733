//! Where one service plan's time goes: the load benchmark's request
//! (`scripts/service-load.sh`: the circles example at 256 px, 5 000 CVT
//! points, one seed per request) split into decode, sampling, planning and
//! rendering, in-process and single-request, so each stage can be compared
//! across builds.
//!
//! `cargo run --release --example plan_stages -- [ROUNDS] [POINTS]`
//! (run with `RAYON_NUM_THREADS=1` for the CPU per plan a loaded server sees).

use anistitch::DecodeLimits;
use anistitch::export::Format;
use anistitch::maps::examples;
use anistitch::pipeline::{PlanParams, plan_points};
use anistitch::plan_run::{PlanInputs, render};
use anistitch::sampling::{SampleConfig, sample};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

fn main() {
    let mut args = std::env::args().skip(1);
    let rounds: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let points: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(5000);
    let png = examples::png("circles", 256).expect("circles example");
    let cancel = AtomicBool::new(false);
    let mut t = [Duration::ZERO; 4];
    for seed in 0..rounds {
        let params = PlanParams {
            points,
            seed,
            ..Default::default()
        };
        let t0 = Instant::now();
        let inputs = PlanInputs::decode(&png, None, &params, &DecodeLimits::default())
            .expect("the example decodes");
        let t1 = Instant::now();
        let cfg = SampleConfig {
            method: inputs.params.sampling,
            points,
            seed,
            ..Default::default()
        };
        let pts = sample(&inputs.density, &cfg, &|_| {}, &cancel)
            .expect("sampling")
            .points;
        let t2 = Instant::now();
        let doc = plan_points(pts, None, &inputs.params, &cancel).expect("planning");
        let t3 = Instant::now();
        let files = render(&doc, None, &Format::ALL);
        let t4 = Instant::now();
        assert!(!files.files.is_empty());
        for (k, d) in [t1 - t0, t2 - t1, t3 - t2, t4 - t3].into_iter().enumerate() {
            t[k] += d;
        }
    }
    let ms = |d: Duration| d.as_secs_f64() * 1e3 / rounds as f64;
    println!(
        "{rounds} plans of {points} points, ms per plan: decode {:.1}, sampling {:.1}, \
         planning {:.1}, rendering {:.1}, total {:.1}",
        ms(t[0]),
        ms(t[1]),
        ms(t[2]),
        ms(t[3]),
        ms(t[0] + t[1] + t[2] + t[3])
    );
}
