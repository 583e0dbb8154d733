//! Machine-file benchmarks (issue 4 item 10): writing 1 000 000 stitches
//! as DST through the public `export` (frame conversion, the full safety
//! report, the encoder) and reading the file back with our reader.
//!
//! The pattern is a seeded random walk of 1–4 mm stitches inside an
//! 80 × 80 mm square on the 100 × 100 mm hoop, with a trim every 10 000
//! stitches: every record kind, holes that overlap as in a dense fill (so
//! `allow_limit_violations` is set; the report is still computed in full).
//! Before measuring, the bench writes the file to `target/bench-1m.dst`;
//! `benches/reference/dst_pyembroidery.py` times pyembroidery 1.5.1 reading
//! and writing the very same pattern; BENCHMARKS.md records both.
//!
//! `cargo bench --bench export`

use anistitch::export::{ExportConfig, Format, dst, export};
use anistitch::{NeedleEvent, NeedleKind};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;

fn pattern(stitches: usize) -> Vec<NeedleEvent> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut x, mut y) = (50.0f64, 50.0f64);
    let mut ev = Vec::with_capacity(stitches + stitches / 10_000 + 1);
    for i in 0..stitches {
        if i > 0 && i % 10_000 == 0 {
            ev.push(NeedleEvent {
                kind: NeedleKind::Trim,
                x,
                y,
            });
        }
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let l = rng.random_range(1.0..4.0);
        x = (x + l * a.cos()).clamp(10.0, 90.0);
        y = (y + l * a.sin()).clamp(10.0, 90.0);
        ev.push(NeedleEvent::stitch(x, y));
    }
    ev
}

fn bench(c: &mut Criterion) {
    let events = pattern(1_000_000);
    let cfg = ExportConfig {
        allow_limit_violations: true,
        ..ExportConfig::default()
    };
    let file = export(&events, Format::Dst, &cfg).expect("export");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-1m.dst");
    let _ = std::fs::create_dir_all(path.parent().unwrap());
    std::fs::write(&path, &file.bytes).expect("write the reference file");
    eprintln!(
        "export_dst_1m: {} stitches, {} trims, {} bytes in {}",
        file.report.stitches,
        file.report.trims,
        file.bytes.len(),
        path.display()
    );
    let mut g = c.benchmark_group("dst");
    g.sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(8));
    g.bench_function("export_1m_stitches", |b| {
        b.iter(|| black_box(export(&events, Format::Dst, &cfg).unwrap().bytes.len()))
    });
    g.bench_function("read_1m_stitches", |b| {
        b.iter(|| black_box(dst::read(&file.bytes).unwrap().records.len()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
