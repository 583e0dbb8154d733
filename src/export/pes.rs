//! Brother PES version 1 with its PEC block (layout of pyembroidery
//! 1.5.1's `PesWriter`/`PecWriter`, notes §3). Brother machines sew the PEC
//! block; the PES part (`CEmbOne`/`CSewSeg`) is what PE-Design edits.
//! PEC is y-down natively, so y is flipped from the machine frame here.
//!
//! It is NOT a reader and writes no PES v6 metadata (v1 is what the most
//! machines read, notes §3). Thread colours are a fixed cycle of Brother's
//! palette: needle events carry no colours.

use super::frame::{MachineEvent, Step, for_each_step};
use crate::needle::NeedleKind;

/// Largest displacement per axis in one PEC record.
pub const MAX_UNITS: i32 = 2047;

/// Indices into Brother's fixed 64-thread PEC palette for successive
/// colour blocks.
const PALETTE: [u8; 8] = [1, 5, 3, 7, 13, 20, 9, 29];

const ICON_STRIDE: usize = 6; // 48 px / 8
const ICON_HEIGHT: usize = 38;

/// PEC icon frame (a rounded border), the blank every icon starts from.
fn blank_icon() -> [u8; ICON_STRIDE * ICON_HEIGHT] {
    let mut g = [0u8; ICON_STRIDE * ICON_HEIGHT];
    let row = |g: &mut [u8], r: usize, v: [u8; 6]| g[r * 6..r * 6 + 6].copy_from_slice(&v);
    for (r, v) in [
        (1, [0xF0, 0xFF, 0xFF, 0xFF, 0xFF, 0x0F]),
        (2, [0x08, 0, 0, 0, 0, 0x10]),
        (3, [0x04, 0, 0, 0, 0, 0x20]),
        (34, [0x04, 0, 0, 0, 0, 0x20]),
        (35, [0x08, 0, 0, 0, 0, 0x10]),
        (36, [0xF0, 0xFF, 0xFF, 0xFF, 0xFF, 0x0F]),
    ] {
        row(&mut g, r, v);
    }
    for r in 4..34 {
        row(&mut g, r, [0x02, 0, 0, 0, 0, 0x40]);
    }
    g
}

/// Mark points (y-down units) scaled into an icon, as pyembroidery's
/// `draw_scaled` does: fit the extents minus a buffer, centred.
fn draw_icon(g: &mut [u8], extents: (i32, i32, i32, i32), points: &[(i32, i32)], buffer: f64) {
    let (l, t, r, b) = extents;
    let w = ((r - l) as f64).max(1.0);
    let h = ((b - t) as f64).max(1.0);
    let (gw, gh) = ((ICON_STRIDE * 8) as f64, ICON_HEIGHT as f64);
    let scale = ((gw - buffer) / w).min((gh - buffer) / h);
    let (cx, cy) = ((r + l) as f64 / 2.0, (b + t) as f64 / 2.0);
    let (tx, ty) = (-cx * scale + gw / 2.0, -cy * scale + gh / 2.0);
    for &(x, y) in points {
        let px = (x as f64 * scale + tx).floor();
        let py = (y as f64 * scale + ty).floor();
        if px >= 0.0 && py >= 0.0 && px < gw && py < gh {
            let (px, py) = (px as usize, py as usize);
            g[py * ICON_STRIDE + px / 8] |= 1 << (px % 8);
        }
    }
}

fn pec_value(out: &mut Vec<u8>, v: i32, flag: Option<u8>) {
    match flag {
        None if -64 < v && v < 63 => out.push((v & 0x7F) as u8),
        _ => {
            let code = 0x8000u16 | ((flag.unwrap_or(0) as u16) << 8) | (v as u16 & 0x0FFF);
            out.extend_from_slice(&code.to_be_bytes());
        }
    }
}

const JUMP_FLAG: u8 = 0x10;
const TRIM_FLAG: u8 = 0x20;

/// The PEC block (512-byte header, stitch block, icons), without the
/// `#PEC0001` magic.
fn pec_block(events: &[MachineEvent], label: &str) -> Result<Vec<u8>, String> {
    // y-down positions, as PEC and PES store them.
    let pts: Vec<(NeedleKind, i32, i32)> = events.iter().map(|e| (e.kind, e.x, -e.y)).collect();
    let blocks = 1 + pts
        .iter()
        .filter(|p| p.0 == NeedleKind::ColorChange)
        .count();
    if blocks > 255 {
        return Err(format!("{blocks} colour blocks, more than PEC's 255"));
    }
    let (mut l, mut t, mut r, mut b) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for p in &pts {
        l = l.min(p.1);
        r = r.max(p.1);
        t = t.min(p.2);
        b = b.max(p.2);
    }
    if r - l > 0xFFFF || b - t > 0xFFFF {
        return Err("the design is larger than PEC's 6553.5 mm".into());
    }

    let mut out = Vec::with_capacity(1024 + events.len() * 2);
    let name: String = label.chars().take(8).collect();
    out.extend_from_slice(format!("LA:{name:<16}\r").as_bytes());
    out.extend_from_slice(&[0x20; 12]);
    out.extend_from_slice(&[0xFF, 0x00, ICON_STRIDE as u8, ICON_HEIGHT as u8]);
    out.extend_from_slice(&[0x20; 12]);
    out.push((blocks - 1) as u8);
    for i in 0..blocks {
        out.push(PALETTE[i % PALETTE.len()]);
    }
    out.resize(512, 0x20);

    let start = out.len();
    out.extend_from_slice(&[0x00, 0x00, 0, 0, 0, 0x31, 0xFF, 0xF0]);
    out.extend_from_slice(&((r - l) as u16).to_le_bytes());
    out.extend_from_slice(&((b - t) as u16).to_le_bytes());
    out.extend_from_slice(&0x1E0u16.to_le_bytes());
    out.extend_from_slice(&0x1B0u16.to_le_bytes());
    let mut trim_pending = false;
    let mut color_two = true;
    let mut steps = Vec::new();
    for_each_step(events, MAX_UNITS, usize::MAX, |s| steps.push(s));
    for s in steps {
        if trim_pending && !matches!(s, Step::Jump(..)) {
            // A cut with no travel after it: a null trim record.
            pec_value(&mut out, 0, Some(TRIM_FLAG));
            pec_value(&mut out, 0, Some(TRIM_FLAG));
            trim_pending = false;
        }
        match s {
            Step::Stitch(dx, dy) => {
                pec_value(&mut out, dx, None);
                pec_value(&mut out, -dy, None);
            }
            Step::Jump(dx, dy) => {
                let flag = if trim_pending { TRIM_FLAG } else { JUMP_FLAG };
                trim_pending = false;
                pec_value(&mut out, dx, Some(flag));
                pec_value(&mut out, -dy, Some(flag));
            }
            Step::Trim { .. } => trim_pending = true,
            Step::ColorChange => {
                out.extend_from_slice(&[0xFE, 0xB0, if color_two { 0x02 } else { 0x01 }]);
                color_two = !color_two;
            }
        }
    }
    if trim_pending {
        pec_value(&mut out, 0, Some(TRIM_FLAG));
        pec_value(&mut out, 0, Some(TRIM_FLAG));
    }
    out.push(0xFF);
    let len = out.len() - start;
    if len > 0xFF_FFFF {
        return Err(format!(
            "the stitch block is {len} bytes, more than PEC's 24-bit length"
        ));
    }
    out[start + 2..start + 5].copy_from_slice(&(len as u32).to_le_bytes()[..3]);

    // Icons: the whole design, then one per colour block (stitches only).
    let extents = (l, t, r, b);
    let mut icon = blank_icon();
    let stitches: Vec<(i32, i32)> = pts
        .iter()
        .filter(|p| p.0 == NeedleKind::Stitch)
        .map(|p| (p.1, p.2))
        .collect();
    draw_icon(&mut icon, extents, &stitches, 4.0);
    out.extend_from_slice(&icon);
    let mut block: Vec<(i32, i32)> = Vec::new();
    let flush = |block: &mut Vec<(i32, i32)>, out: &mut Vec<u8>| {
        let mut icon = blank_icon();
        draw_icon(&mut icon, extents, block, 5.0);
        out.extend_from_slice(&icon);
        block.clear();
    };
    for p in &pts {
        match p.0 {
            NeedleKind::Stitch => block.push((p.1, p.2)),
            NeedleKind::ColorChange => flush(&mut block, &mut out),
            _ => {}
        }
    }
    flush(&mut block, &mut out);
    Ok(out)
}

/// PES v1: header, one `CEmbOne` block with its `CSewSeg` segments, then
/// the PEC block.
pub(crate) fn write(events: &[MachineEvent], label: &str) -> Result<Vec<u8>, String> {
    let pts: Vec<(NeedleKind, i32, i32)> = events.iter().map(|e| (e.kind, e.x, -e.y)).collect();
    let (mut l, mut t, mut r, mut b) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for p in &pts {
        l = l.min(p.1);
        r = r.max(p.1);
        t = t.min(p.2);
        b = b.max(p.2);
    }
    let (w, h) = (r - l, b - t);
    if w > i16::MAX as i32 || h > i16::MAX as i32 {
        return Err("the design is larger than PES's 3276.7 mm".into());
    }
    let mut out = Vec::with_capacity(2048 + events.len() * 6);
    let u16le = |out: &mut Vec<u8>, v: u16| out.extend_from_slice(&v.to_le_bytes());
    let i16le = |out: &mut Vec<u8>, v: i32| out.extend_from_slice(&(v as i16).to_le_bytes());
    let f32le = |out: &mut Vec<u8>, v: f32| out.extend_from_slice(&v.to_le_bytes());
    out.extend_from_slice(b"#PES0001");
    out.extend_from_slice(&[0; 4]); // PEC offset, patched below
    u16le(&mut out, 1); // scale to fit
    u16le(&mut out, 1); // hoop 130 × 180 (what pyembroidery writes)
    u16le(&mut out, 1); // one block object
    u16le(&mut out, 0xFFFF);
    u16le(&mut out, 0x0000);
    u16le(&mut out, 7);
    out.extend_from_slice(b"CEmbOne");
    for _ in 0..8 {
        u16le(&mut out, 0);
    }
    // Transform placing the design in PE-Design's 130 × 180 page.
    let (hoop_w, hoop_h) = (1300.0f32, 1800.0f32);
    let tx = 350.0 + hoop_w / 2.0 - w as f32 / 2.0;
    let ty = 100.0 + h as f32 + hoop_h / 2.0 - h as f32 / 2.0;
    for v in [1.0, 0.0, 0.0, 1.0, tx, ty] {
        f32le(&mut out, v);
    }
    u16le(&mut out, 1);
    u16le(&mut out, 0);
    u16le(&mut out, 0);
    u16le(&mut out, w as u16);
    u16le(&mut out, h as u16);
    out.extend_from_slice(&[0; 8]);
    let sections_at = out.len();
    u16le(&mut out, 0);
    u16le(&mut out, 0xFFFF);
    u16le(&mut out, 0x0000);
    u16le(&mut out, 7);
    out.extend_from_slice(b"CSewSeg");

    // Segments relative to (left, bottom): runs of stitches (flag 0) and
    // travels from the last stitch to where the needle goes next (flag 1).
    let (ax, ay) = (l, b);
    let mut sections = 0u16;
    let mut color_log: Vec<(u16, u16)> = Vec::new();
    let mut block = 0usize;
    let mut last_color: Option<u16> = None;
    let mut stitched = (0i32, 0i32);
    let mut i = 0;
    while i < pts.len() {
        let kind = pts[i].0;
        let mut j = i;
        while j < pts.len() && (pts[j].0 == NeedleKind::Stitch) == (kind == NeedleKind::Stitch) {
            j += 1;
        }
        let run = &pts[i..j];
        let mut segs: Vec<(i32, i32)> = Vec::new();
        let flag = if kind == NeedleKind::Stitch {
            segs.extend(run.iter().map(|p| (p.1 - ax, p.2 - ay)));
            stitched = (run[run.len() - 1].1, run[run.len() - 1].2);
            0
        } else {
            block += run
                .iter()
                .filter(|p| p.0 == NeedleKind::ColorChange)
                .count();
            let end = run[run.len() - 1];
            segs.push((stitched.0 - ax, stitched.1 - ay));
            segs.push((end.1 - ax, end.2 - ay));
            1
        };
        let color = PALETTE[block % PALETTE.len()] as u16;
        // A section holds at most 65 535 points: a longer run is written
        // as consecutive sections of one colour, each starting where the
        // last ended, so the sewn polyline is unbroken.
        const MAX_SECTION: usize = u16::MAX as usize;
        let mut start = 0;
        loop {
            let end = (start + MAX_SECTION).min(segs.len());
            let chunk = &segs[start..end];
            if sections > 0 {
                u16le(&mut out, 0x8003);
            }
            if last_color != Some(color) {
                color_log.push((sections, color));
                last_color = Some(color);
            }
            u16le(&mut out, flag);
            u16le(&mut out, color);
            u16le(&mut out, chunk.len() as u16);
            for &(x, y) in chunk {
                i16le(&mut out, x);
                i16le(&mut out, y);
            }
            sections = sections
                .checked_add(1)
                .ok_or("more than 65535 PES segments")?;
            if end == segs.len() {
                break;
            }
            start = end - 1;
        }
        i = j;
    }
    u16le(&mut out, color_log.len() as u16);
    for (s, c) in color_log {
        u16le(&mut out, s);
        u16le(&mut out, c);
    }
    u16le(&mut out, 0);
    u16le(&mut out, 0);
    out[sections_at..sections_at + 2].copy_from_slice(&sections.to_le_bytes());
    let pec_at = out.len() as u32;
    out[8..12].copy_from_slice(&pec_at.to_le_bytes());
    out.extend_from_slice(&pec_block(events, label)?);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn three() -> [MachineEvent; 3] {
        [(0, 0), (10, 0), (10, -10)].map(|(x, y)| MachineEvent {
            kind: NeedleKind::Stitch,
            x,
            y,
        })
    }

    #[test]
    fn three_stitch_pec_data_matches_the_notes() {
        let pec = pec_block(&three(), "Untitled").unwrap();
        // notes §3: stitch data 00 00 0a 00 00 0a ff (PEC is y-down).
        assert_eq!(
            &pec[512 + 16..512 + 23],
            &[0x00, 0x00, 0x0a, 0x00, 0x00, 0x0a, 0xff]
        );
        // Block length counts from the block start to the end marker.
        assert_eq!(&pec[514..517], &[23, 0, 0]);
        // Two icons (design + one colour block) of 228 bytes follow.
        assert_eq!(pec.len(), 512 + 23 + 2 * 228);
    }

    #[test]
    fn three_stitch_pes_has_the_documented_size() {
        // notes §3: the three-stitch PES v1 is 1123 bytes.
        let pes = write(&three(), "Untitled").unwrap();
        assert_eq!(pes.len(), 1123);
        assert_eq!(&pes[0..8], b"#PES0001");
        let pec_at = u32::from_le_bytes([pes[8], pes[9], pes[10], pes[11]]) as usize;
        assert_eq!(&pes[pec_at..pec_at + 3], b"LA:");
    }

    #[test]
    fn long_values_carry_flags_in_twelve_bits() {
        let mut v = vec![];
        pec_value(&mut v, 63, None);
        pec_value(&mut v, -64, None);
        pec_value(&mut v, -1, Some(JUMP_FLAG));
        pec_value(&mut v, -63, None);
        assert_eq!(v, vec![0x80, 0x3F, 0x8F, 0xC0, 0x9F, 0xFF, 0x41]);
    }
}
