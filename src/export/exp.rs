//! Melco EXP writer: no header, two signed bytes per stitch (dx, dy with
//! +y up, ±127), `80 04 dx dy` jump, `80 80 07 00` trim, `80 01 00 00`
//! colour change, no end marker (layout as pyembroidery 1.5.1 reads it).
//!
//! It is NOT a reader; pyembroidery reads these files in the tests.

use super::frame::{MachineEvent, Step, for_each_step};

/// Largest displacement per axis in one record.
pub const MAX_UNITS: i32 = 127;

pub(crate) fn write(events: &[MachineEvent], trim_jumps: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(events.len() * 2 + 16);
    for_each_step(events, MAX_UNITS, trim_jumps, |step| match step {
        Step::Stitch(dx, dy) => out.extend_from_slice(&[dx as i8 as u8, dy as i8 as u8]),
        Step::Jump(dx, dy) => out.extend_from_slice(&[0x80, 0x04, dx as i8 as u8, dy as i8 as u8]),
        Step::Trim { .. } => out.extend_from_slice(&[0x80, 0x80, 0x07, 0x00]),
        Step::ColorChange => out.extend_from_slice(&[0x80, 0x01, 0x00, 0x00]),
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::needle::NeedleKind;

    #[test]
    fn three_stitch_vector_of_the_notes() {
        // notes §3: (0,0), (10,0), (10,10) in pyembroidery's y-down space
        // = DST-native (0,0), (10,0), (10,−10) → 00 00 0a 00 00 f6.
        let ev = [(0, 0), (10, 0), (10, -10)].map(|(x, y)| MachineEvent {
            kind: NeedleKind::Stitch,
            x,
            y,
        });
        assert_eq!(write(&ev, 3), vec![0x00, 0x00, 0x0a, 0x00, 0x00, 0xf6]);
    }
}
