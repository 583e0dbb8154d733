//! Sampling benchmarks: CVT to convergence on photo-like maps (10 000
//! points on 100 px, 50 000 on 1000 px), capacity-constrained (default) and
//! plain Lloyd, plus dither and stratified for scale. The maps are the
//! committed `benches/reference/photo-*.png` (made by
//! `benches/reference/make_photo_like.py`), the same files the numpy/scipy
//! reference (`benches/reference/lloyd_ckdtree.py`) runs on; see
//! BENCHMARKS.md for the figures and the whole-process comparison.

use anistitch::maps::{DecodeLimits, DensityMap, FabricSize};
use anistitch::sampling::{SampleConfig, SamplingMethod, sample};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

fn map(bytes: &[u8]) -> DensityMap {
    DensityMap::from_png(bytes, FabricSize::default(), &DecodeLimits::default()).expect("map")
}

fn run(m: &DensityMap, cfg: &SampleConfig) -> usize {
    let out = sample(m, cfg, &|_| {}, &AtomicBool::new(false)).expect("sample");
    out.points.len()
}

fn cvt(c: &mut Criterion) {
    let small = map(include_bytes!("reference/photo-100.png"));
    let large = map(include_bytes!("reference/photo-1000.png"));
    let mut g = c.benchmark_group("cvt");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    for (name, m, n) in [
        ("photo100_10k", &small, 10_000),
        ("photo1000_50k", &large, 50_000),
    ] {
        for capacity in [true, false] {
            let cfg = SampleConfig {
                method: SamplingMethod::Cvt,
                points: n,
                capacity,
                ..SampleConfig::default()
            };
            let label = format!("{name}_{}", if capacity { "capacity" } else { "lloyd" });
            g.bench_function(label, |b| b.iter(|| black_box(run(m, &cfg))));
        }
    }
    g.finish();
    let mut g = c.benchmark_group("init");
    g.sample_size(10);
    for method in [SamplingMethod::Dither, SamplingMethod::Stratified] {
        let cfg = SampleConfig {
            method,
            points: 10_000,
            ..SampleConfig::default()
        };
        g.bench_function(format!("photo100_10k_{method}"), |b| {
            b.iter(|| black_box(run(&small, &cfg)))
        });
    }
    g.finish();
}

criterion_group!(benches, cvt);
criterion_main!(benches);
