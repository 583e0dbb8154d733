//! Properties of the DST writer and reader: records and whole needle paths
//! round-trip (within the 0.1 mm rounding), and no input makes the reader
//! panic.

use crate::export_oracle::{assert_same_path, expected_raw, normalize, reader_path};
use anistitch::export::{self, ExportConfig, Format, Placement, dst};
use anistitch::{NeedleEvent, NeedleKind};
use proptest::prelude::*;

fn header() -> Vec<u8> {
    let mut h = b"LA:prop\r".to_vec();
    h.push(0x1A);
    h.resize(dst::HEADER_LEN, b' ');
    h
}

fn kind() -> impl Strategy<Value = NeedleKind> {
    prop_oneof![
        8 => Just(NeedleKind::Stitch),
        1 => Just(NeedleKind::Jump),
        1 => Just(NeedleKind::Trim),
        1 => Just(NeedleKind::ColorChange),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn records_round_trip(recs in prop::collection::vec((-121i32..=121, -121i32..=121, any::<bool>()), 0..300)) {
        let mut f = header();
        for &(dx, dy, jump) in &recs {
            let cmd = if jump { dst::DstCommand::Jump } else { dst::DstCommand::Stitch };
            f.extend_from_slice(&dst::encode_record(dx, dy, cmd).unwrap());
        }
        f.extend_from_slice(&dst::END);
        let d = dst::read(&f).unwrap();
        prop_assert_eq!(d.records.len(), recs.len());
        for (r, &(dx, dy, jump)) in d.records.iter().zip(&recs) {
            prop_assert_eq!((r.dx, r.dy), (dx, dy));
            prop_assert_eq!(r.command == dst::DstCommand::Jump, jump);
        }
    }

    #[test]
    fn needle_paths_round_trip_through_dst(
        steps in prop::collection::vec((kind(), -40.0f64..40.0, -40.0f64..40.0), 1..120),
    ) {
        let events: Vec<NeedleEvent> = steps
            .iter()
            .map(|&(kind, x, y)| NeedleEvent { kind, x: 50.0 + x, y: 50.0 + y })
            .collect();
        let cfg = ExportConfig {
            allow_limit_violations: true,
            placement: Placement::CentreFabric { width_mm: 100.0, height_mm: 100.0 },
            ..Default::default()
        };
        if events.iter().all(|e| e.kind != NeedleKind::Stitch) {
            // Travel only: no machine file sews nothing, the override or not.
            prop_assert_eq!(
                export::export(&events, Format::Dst, &cfg).unwrap_err(),
                export::ExportError::NoStitches { events: events.len() }
            );
            return Ok(());
        }
        let out = export::export(&events, Format::Dst, &cfg).unwrap();
        let d = dst::read(&out.bytes).unwrap();
        let got = reader_path(&d);
        let want = normalize(&expected_raw(&out, &events, 121, 3, true), Some(3));
        assert_same_path("round trip", &got, &want);
        // Every stitch lands exactly on its rounded position: no drift.
        let f = out.frame;
        let stitches: Vec<&NeedleEvent> = events.iter().filter(|e| e.kind == NeedleKind::Stitch).collect();
        let read: Vec<_> = d.needle_events(3).into_iter().filter(|e| e.kind == NeedleKind::Stitch).collect();
        if let (Some(a), Some(b)) = (read.last(), stitches.last()) {
            prop_assert!((a.x + f.origin_x_mm - b.x).abs() <= 0.05 + 1e-9);
            prop_assert!((a.y + f.origin_y_mm - b.y).abs() <= 0.05 + 1e-9);
        }
        prop_assert!(read.len() >= stitches.len());
    }

    #[test]
    fn the_reader_never_panics_on_any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..1500)) {
        dst::fuzz_check(&bytes);
    }

    #[test]
    fn the_reader_never_panics_on_any_body(body in prop::collection::vec(any::<u8>(), 0..1500)) {
        let mut f = header();
        f.extend_from_slice(&body);
        dst::fuzz_check(&f);
    }
}
