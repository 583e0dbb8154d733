//! SVG preview at true size: stitch runs as polylines (one colour per
//! colour block), jumps and trims apart as thin dashed lines, coordinates in
//! mm (y down, about the hoop centre) with a viewBox and width/height in
//! mm, so a browser shows the design at its real size.
//!
//! It is NOT a machine format and not a reader.

use super::frame::MachineEvent;
use crate::needle::NeedleKind;
use std::fmt::Write;

/// Thread colours for successive colour blocks (previews only).
const COLORS: [(u8, u8, u8); 8] = [
    (14, 31, 124),
    (237, 23, 31),
    (0, 135, 119),
    (145, 54, 151),
    (255, 153, 0),
    (26, 140, 46),
    (90, 90, 90),
    (0, 160, 220),
];

/// The preview colour of colour block `i`.
pub fn thread_rgb(i: usize) -> (u8, u8, u8) {
    COLORS[i % COLORS.len()]
}

/// Margin around the design, mm.
const MARGIN_MM: f64 = 1.0;

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub(crate) fn write(events: &[MachineEvent], label: &str) -> Vec<u8> {
    // y down for SVG; positions in mm with one decimal (0.1 mm units).
    let p = |e: &MachineEvent| (e.x as f64 / 10.0, -e.y as f64 / 10.0);
    let (mut x0, mut y0, mut x1, mut y1) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (i, e) in events.iter().enumerate() {
        let (x, y) = p(e);
        if i == 0 {
            (x0, y0, x1, y1) = (x, y, x, y);
        }
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let (vx, vy) = (x0 - MARGIN_MM, y0 - MARGIN_MM);
    let (vw, vh) = (x1 - x0 + 2.0 * MARGIN_MM, y1 - y0 + 2.0 * MARGIN_MM);
    let mut s = String::with_capacity(events.len() * 12 + 512);
    let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{vw:.1}mm" height="{vh:.1}mm" viewBox="{vx:.1} {vy:.1} {vw:.1} {vh:.1}">"#
    );
    let _ = writeln!(s, "<title>{}</title>", escape(label));
    let _ = writeln!(
        s,
        r#"<g id="stitches" fill="none" stroke-width="0.3" stroke-linecap="round" stroke-linejoin="round">"#
    );
    let mut block = 0usize;
    let mut i = 0;
    while i < events.len() {
        match events[i].kind {
            NeedleKind::Stitch => {
                let mut j = i;
                let (r, g, b) = thread_rgb(block);
                let _ = write!(s, r#"<polyline stroke="rgb({r},{g},{b})" points=""#);
                // A colour change stops the machine where the needle is:
                // the new thread's first stitch is sewn from there (the
                // machine files keep it), so the run starts at that point.
                if i > 0 && events[i - 1].kind == NeedleKind::ColorChange {
                    let (x, y) = p(&events[i - 1]);
                    let _ = write!(s, "{x:.1},{y:.1} ");
                }
                while j < events.len() && events[j].kind == NeedleKind::Stitch {
                    let (x, y) = p(&events[j]);
                    if j > i {
                        s.push(' ');
                    }
                    let _ = write!(s, "{x:.1},{y:.1}");
                    j += 1;
                }
                s.push_str("\"/>\n");
                i = j;
            }
            NeedleKind::ColorChange => {
                block += 1;
                i += 1;
            }
            _ => i += 1,
        }
    }
    s.push_str("</g>\n");
    let _ = writeln!(
        s,
        r##"<g id="jumps" fill="none" stroke="#888888" stroke-width="0.1" stroke-dasharray="0.5 0.5">"##
    );
    let mut prev = (0.0, 0.0);
    for (i, e) in events.iter().enumerate() {
        let q = p(e);
        if e.kind != NeedleKind::Stitch && i > 0 && q != prev {
            let class = match e.kind {
                NeedleKind::Trim => "trim",
                NeedleKind::ColorChange => "color-change",
                _ => "jump",
            };
            let _ = writeln!(
                s,
                r#"<line class="{class}" x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}"/>"#,
                prev.0, prev.1, q.0, q.1
            );
        }
        prev = q;
    }
    s.push_str("</g>\n</svg>\n");
    s.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn true_size_viewbox_and_polylines() {
        let ev = [
            MachineEvent {
                kind: NeedleKind::Stitch,
                x: 0,
                y: 0,
            },
            MachineEvent {
                kind: NeedleKind::Stitch,
                x: 100,
                y: 0,
            },
            MachineEvent {
                kind: NeedleKind::Jump,
                x: 100,
                y: -200,
            },
            MachineEvent {
                kind: NeedleKind::Stitch,
                x: 120,
                y: -200,
            },
        ];
        let s = String::from_utf8(write(&ev, "a<b")).unwrap();
        // 12 mm × 20 mm design plus 1 mm margins: 14 mm × 22 mm, y down.
        assert!(
            s.contains(r#"width="14.0mm" height="22.0mm" viewBox="-1.0 -1.0 14.0 22.0""#),
            "{s}"
        );
        assert!(s.contains(r#"points="0.0,0.0 10.0,0.0""#));
        assert!(s.contains(r#"points="12.0,20.0""#));
        assert!(s.contains(r#"<line class="jump" x1="10.0" y1="0.0" x2="10.0" y2="20.0"/>"#));
        assert!(s.contains("<title>a&lt;b</title>"));
    }

    #[test]
    fn the_stitch_after_a_colour_change_is_drawn_in_the_new_colour() {
        let at = |kind, x, y| MachineEvent { kind, x, y };
        let ev = [
            at(NeedleKind::Stitch, 0, 0),
            at(NeedleKind::Stitch, 10, 0),
            at(NeedleKind::ColorChange, 10, 0),
            at(NeedleKind::Stitch, 20, 0),
            at(NeedleKind::Stitch, 30, 0),
        ];
        let s = String::from_utf8(write(&ev, "c")).unwrap();
        let (r0, g0, b0) = thread_rgb(0);
        let (r1, g1, b1) = thread_rgb(1);
        assert!(
            s.contains(&format!(
                r#"stroke="rgb({r0},{g0},{b0})" points="0.0,0.0 1.0,0.0""#
            )),
            "{s}"
        );
        // The 1 mm stitch from the change point is the second thread's.
        assert!(
            s.contains(&format!(
                r#"stroke="rgb({r1},{g1},{b1})" points="1.0,0.0 2.0,0.0 3.0,0.0""#
            )),
            "{s}"
        );
    }
}
