//! Embroidermodder's CSV dialect (libembroidery `format-csv.c`, notes §2):
//! every cell double-quoted, `#` comments, `>` variables, `$` threads, `*`
//! stitch lines `"*","TYPE","X","Y"` with absolute millimetres, +y up (the
//! machine frame, as DST).
//!
//! It is NOT pyembroidery's CSV dialect (`"*","index","STITCH",x,y` in
//! 0.1 mm, y down), and not a reader.

use super::frame::MachineEvent;
use crate::needle::NeedleKind;
use std::fmt::Write;

pub(crate) fn write(events: &[MachineEvent]) -> Vec<u8> {
    let mut s = String::with_capacity(events.len() * 32 + 1024);
    for c in [
        "Embroidermodder 2 CSV Embroidery File",
        "http://embroidermodder.github.io",
        " ",
        "General Notes:",
        "This file can be read by Excel or LibreOffice as CSV (Comma Separated Value) or with a text editor.",
        "Lines beginning with # are comments.",
        "Lines beginning with > are variables: [VAR_NAME], [VAR_VALUE]",
        "Lines beginning with $ are threads: [THREAD_NUMBER], [RED], [GREEN], [BLUE], [DESCRIPTION], [CATALOG_NUMBER]",
        "Lines beginning with * are stitch entries: [STITCH_TYPE], [X], [Y]",
        " ",
        "Stitch Entry Notes:",
        "STITCH instructs the machine to move to the position [X][Y] and then make a stitch.",
        "JUMP instructs the machine to move to the position [X][Y] without making a stitch.",
        "TRIM instructs the machine to cut the thread before moving to the position [X][Y] without making a stitch.",
        "COLOR instructs the machine to stop temporarily so that the user can change to a different color thread before resuming.",
        "END instructs the machine that the design is completed and there are no further instructions.",
        "UNKNOWN encompasses instructions that may not be supported currently.",
        "[X] and [Y] are absolute coordinates in millimeters (mm).",
        " ",
    ] {
        let _ = writeln!(s, "\"#\",\"{c}\"");
    }
    let mm = |u: i32| u as f64 / 10.0;
    let (mut x0, mut y0, mut x1, mut y1) = (0i32, 0i32, 0i32, 0i32);
    if let Some(f) = events.first() {
        (x0, y0, x1, y1) = (f.x, f.y, f.x, f.y);
    }
    for e in events {
        x0 = x0.min(e.x);
        x1 = x1.max(e.x);
        y0 = y0.min(e.y);
        y1 = y1.max(e.y);
    }
    let threads = 1 + events
        .iter()
        .filter(|e| e.kind == NeedleKind::ColorChange)
        .count();
    let _ = writeln!(s, "\">\",\"STITCH_COUNT:\",\"{}\"", events.len() + 1);
    let _ = writeln!(s, "\">\",\"THREAD_COUNT:\",\"{threads}\"");
    for (name, v) in [
        ("EXTENTS_LEFT", mm(x0)),
        ("EXTENTS_TOP", mm(y1)),
        ("EXTENTS_RIGHT", mm(x1)),
        ("EXTENTS_BOTTOM", mm(y0)),
        ("EXTENTS_WIDTH", mm(x1 - x0)),
        ("EXTENTS_HEIGHT", mm(y1 - y0)),
    ] {
        let _ = writeln!(s, "\">\",\"{name}:\",\"{v:.6}\"");
    }
    let _ = writeln!(s, "\"#\",\" \"");
    for i in 0..threads {
        let (r, g, b) = super::svg::thread_rgb(i);
        let _ = writeln!(
            s,
            "\"$\",\"{}\",\"{r}\",\"{g}\",\"{b}\",\"thread {}\",\"\"",
            i + 1,
            i + 1
        );
    }
    let _ = writeln!(s, "\"#\",\" \"");
    let _ = writeln!(s, "\"#\",\"[STITCH_TYPE]\",\"[X]\",\"[Y]\"");
    for e in events {
        let kind = match e.kind {
            NeedleKind::Stitch => "STITCH",
            NeedleKind::Jump => "JUMP",
            NeedleKind::Trim => "TRIM",
            NeedleKind::ColorChange => "COLOR",
        };
        let _ = writeln!(s, "\"*\",\"{kind}\",\"{:.6}\",\"{:.6}\"", mm(e.x), mm(e.y));
    }
    let (ex, ey) = events.last().map_or((0, 0), |e| (e.x, e.y));
    let _ = writeln!(s, "\"*\",\"END\",\"{:.6}\",\"{:.6}\"", mm(ex), mm(ey));
    s.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stitch_lines_are_quoted_absolute_mm_with_y_up() {
        let ev = [
            MachineEvent {
                kind: NeedleKind::Stitch,
                x: 0,
                y: 0,
            },
            MachineEvent {
                kind: NeedleKind::Stitch,
                x: 10,
                y: 0,
            },
            MachineEvent {
                kind: NeedleKind::Trim,
                x: 10,
                y: 10,
            },
        ];
        let text = String::from_utf8(write(&ev)).unwrap();
        let lines: Vec<&str> = text.lines().filter(|l| l.starts_with("\"*\"")).collect();
        assert_eq!(
            lines,
            [
                r#""*","STITCH","0.000000","0.000000""#,
                r#""*","STITCH","1.000000","0.000000""#,
                r#""*","TRIM","1.000000","1.000000""#,
                r#""*","END","1.000000","1.000000""#,
            ]
        );
        assert!(text.contains(r#"">","EXTENTS_HEIGHT:","1.000000""#));
        // Every line is fully quoted (the libembroidery reader needs it).
        assert!(text.lines().all(|l| l.starts_with('"') && l.ends_with('"')));
    }
}
