//! Janome JEF writer (layout of pyembroidery 1.5.1's `JefWriter`, notes
//! §3): little-endian header with the stitch-data offset, date, colour and
//! point counts, hoop code and hoop-edge distances, palette; body of signed
//! (dx, dy) pairs (+y up, ±127), `80 01` colour change, `80 02` jump, a trim
//! as `trim_jumps` null jumps, `80 10` end.
//!
//! It is NOT a reader; pyembroidery reads these files in the tests.

use super::frame::{MachineEvent, Step, for_each_step};
use crate::needle::NeedleKind;

/// Largest displacement per axis in one record.
pub const MAX_UNITS: i32 = 127;

/// Palette indices into Janome's fixed thread chart used for successive
/// colour blocks (0 would mean "stop" to readers, so it is never used).
const PALETTE: [u32; 8] = [2, 5, 11, 7, 14, 21, 9, 3];

pub(crate) fn write(
    events: &[MachineEvent],
    trim_jumps: usize,
    date: &str,
) -> Result<Vec<u8>, String> {
    let mut body = Vec::with_capacity(events.len() * 2 + 16);
    for_each_step(events, MAX_UNITS, trim_jumps, |step| match step {
        Step::Stitch(dx, dy) => body.extend_from_slice(&[dx as i8 as u8, dy as i8 as u8]),
        Step::Jump(dx, dy) => body.extend_from_slice(&[0x80, 0x02, dx as i8 as u8, dy as i8 as u8]),
        Step::Trim { .. } => {
            for _ in 0..trim_jumps {
                body.extend_from_slice(&[0x80, 0x02, 0x00, 0x00]);
            }
        }
        Step::ColorChange => body.extend_from_slice(&[0x80, 0x01, 0x00, 0x00]),
    });
    body.extend_from_slice(&[0x80, 0x10]);

    let colors = 1 + events
        .iter()
        .filter(|e| e.kind == NeedleKind::ColorChange)
        .count();
    if colors > 10_000 {
        return Err(format!(
            "{colors} colour blocks, more than the 10000 a JEF header holds here"
        ));
    }
    // Distances from the hoop centre to the design's edges: left, top, right, bottom.
    let (mut l, mut t, mut r, mut b) = (0i32, 0i32, 0i32, 0i32);
    for e in events {
        l = l.max(-e.x);
        r = r.max(e.x);
        t = t.max(e.y);
        b = b.max(-e.y);
    }
    // Janome's standard hoops (code, width, height in mm), smallest first.
    const HOOPS: [(u32, i32, i32); 5] = [
        (1, 50, 50),
        (0, 110, 110),
        (3, 126, 110),
        (2, 140, 200),
        (4, 200, 200),
    ];
    let fits = |w: i32, h: i32| l.max(r) <= w * 5 && t.max(b) <= h * 5;
    // A JEF names one of these hoops; a design none of them holds would be
    // a file that claims a hoop it does not fit.
    let Some(&(hoop, _, _)) = HOOPS.iter().find(|h| fits(h.1, h.2)) else {
        return Err(format!(
            "the design reaches {:.1} mm left or right and {:.1} mm up or down of the hoop centre; \
             the largest JEF hoop (200 x 200 mm) holds ±100 mm each way; use DST, PES or EXP",
            l.max(r) as f64 / 10.0,
            t.max(b) as f64 / 10.0
        ));
    };

    let mut out = Vec::with_capacity(0x74 + 8 * colors + body.len());
    let u32le = |out: &mut Vec<u8>, v: u32| out.extend_from_slice(&v.to_le_bytes());
    let i32le = |out: &mut Vec<u8>, v: i32| out.extend_from_slice(&v.to_le_bytes());
    u32le(&mut out, 0x74 + 8 * colors as u32);
    u32le(&mut out, 0x14);
    out.extend_from_slice(date.as_bytes());
    out.extend_from_slice(&[0, 0]);
    u32le(&mut out, colors as u32);
    u32le(&mut out, (body.len() / 2) as u32);
    u32le(&mut out, hoop);
    for v in [l, t, r, b] {
        i32le(&mut out, v);
    }
    // Edge distances to the 110×110, 50×50 and 140×200 hoops, then the
    // 140×200 again as the "custom" hoop (as pyembroidery does); −1 if the
    // design does not fit.
    for (hw, hh) in [(550, 550), (250, 250), (700, 1000), (700, 1000)] {
        let d = [hw - l, hh - t, hw - r, hh - b];
        if d.iter().all(|&v| v >= 0) {
            for v in d {
                i32le(&mut out, v);
            }
        } else {
            for _ in 0..4 {
                i32le(&mut out, -1);
            }
        }
    }
    for i in 0..colors {
        u32le(&mut out, PALETTE[i % PALETTE.len()]);
    }
    for _ in 0..colors {
        u32le(&mut out, 0x0D);
    }
    debug_assert_eq!(out.len(), 0x74 + 8 * colors);
    out.extend_from_slice(&body);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_stitch_file_has_the_documented_size_and_layout() {
        let ev = [(0, 0), (10, 0), (10, -10)].map(|(x, y)| MachineEvent {
            kind: NeedleKind::Stitch,
            x,
            y,
        });
        let f = write(&ev, 3, "20260101120000").unwrap();
        // notes §3: the three-stitch JEF is 132 bytes.
        assert_eq!(f.len(), 132);
        assert_eq!(&f[0..4], &0x7Cu32.to_le_bytes());
        assert_eq!(&f[8..22], b"20260101120000");
        assert_eq!(&f[24..28], &1u32.to_le_bytes()); // one colour
        assert_eq!(&f[28..32], &4u32.to_le_bytes()); // 3 stitches + END
        assert_eq!(&f[0x7C..], &[0, 0, 10, 0, 0, 0xF6, 0x80, 0x10]);
    }

    #[test]
    fn the_hoop_code_is_the_smallest_janome_hoop_that_holds_the_design() {
        // notes §3: 0 = 110×110, 1 = 50×50, 2 = 140×200, 3 = 126×110,
        // 4 = 200×200; the code is the u32 at 0x20.
        let code = |half_w: i32, half_h: i32| {
            let ev = [(-half_w, -half_h), (half_w, half_h)].map(|(x, y)| MachineEvent {
                kind: NeedleKind::Stitch,
                x,
                y,
            });
            write(&ev, 3, "20260101120000")
                .map(|f| u32::from_le_bytes(f[0x20..0x24].try_into().unwrap()))
        };
        assert_eq!(code(200, 200), Ok(1)); // 40 × 40 mm
        assert_eq!(code(500, 500), Ok(0)); // 100 × 100 mm
        assert_eq!(code(600, 500), Ok(3)); // 120 × 100 mm
        assert_eq!(code(650, 900), Ok(2)); // 130 × 180 mm
        assert_eq!(code(900, 900), Ok(4)); // 180 × 180 mm
        // 300 × 40 mm fits none: refused, not labelled with a hoop it misses.
        let e = code(1500, 200).unwrap_err();
        assert!(e.contains("largest JEF hoop"), "{e}");
    }
}
