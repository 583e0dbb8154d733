//! `anistitch inspect FILE.dst [--render FILE.png] [--json]`: read any DST
//! file and print what a machine will do with it, optionally rendering it.
//!
//! Only argument handling and printing live here; reading, statistics and
//! rendering are `anistitch::export`.

use super::{CliError, CliResult, read_input, write_output};
use anistitch::MachineLimits;
use anistitch::export::{dst, render, safety};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct InspectArgs {
    /// The DST file.
    pub file: PathBuf,
    /// Also render the stitches to this PNG file.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// Pixels per millimetre of the rendering (with --render; default 10).
    #[arg(long, allow_negative_numbers = true)]
    pub px_per_mm: Option<f64>,
    /// Print the statistics as JSON.
    #[arg(long)]
    pub json: bool,
    /// Jumps in a row that the machine reads as a trim, 1..=100.
    #[arg(long, default_value_t = 3, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub trim_jumps: u32,
    /// Hoop to check the design against, WIDTHxHEIGHT in mm.
    #[arg(long, default_value = "100x100", allow_hyphen_values = true)]
    pub hoop: String,
}

/// Parse `WIDTHxHEIGHT` (mm) for `arg`.
pub fn parse_hoop(arg: &str, s: &str) -> Result<(f64, f64), CliError> {
    let bad = || {
        CliError::new(
            arg,
            format!("{s:?} is not WIDTHxHEIGHT in mm, e.g. 100x100"),
        )
    };
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: f64 = w.trim().parse().map_err(|_| bad())?;
    let h: f64 = h.trim().parse().map_err(|_| bad())?;
    Ok((w, h))
}

/// Pixels per millimetre of `--render` unless `--px-per-mm` says.
const DEFAULT_PX_PER_MM: f64 = 10.0;

pub fn run(a: InspectArgs) -> CliResult {
    // The parser holds it to 1..=100.
    let trim_jumps = a.trim_jumps as usize;
    super::check_png_name("--render", a.render.as_deref())?;
    if a.px_per_mm.is_some() && a.render.is_none() {
        return Err(CliError::new(
            "--px-per-mm",
            "only applies to the picture of --render; give --render FILE.png or leave it out",
        ));
    }
    let (hoop_width_mm, hoop_height_mm) = parse_hoop("--hoop", &a.hoop)?;
    let limits = MachineLimits {
        hoop_width_mm,
        hoop_height_mm,
        ..Default::default()
    };
    limits.validate().map_err(|e| CliError::new("--hoop", e))?;
    let bytes = read_input("FILE", &a.file)?;
    // A body without its END record, cut inside a record or under a
    // header that cannot be read is described, and the findings say so,
    // rather than refused: what a machine makes of such a file is exactly
    // what inspect is asked.
    let design = dst::read_salvaging(&bytes).map_err(|e| CliError::new("FILE", e))?;
    let machine = design.machine_events(trim_jumps);
    let mut report = safety::report(&machine, &limits, trim_jumps);
    // Size and hoop are the frame's travel, jumps and all (the events
    // collapse a run of jump records to its end).
    if let Some(travel) = design.travel_bounds() {
        safety::include_travel(&mut report, travel, &limits);
    }
    let counts = design.record_counts();
    let findings = design.header_findings();
    if let Some(png) = &a.render {
        let events = design.needle_events(trim_jumps);
        let cfg = render::RenderConfig {
            px_per_mm: a.px_per_mm.unwrap_or(DEFAULT_PX_PER_MM),
            ..Default::default()
        };
        let bytes = render::render_png(&events, &cfg).map_err(|e| match e {
            render::RenderError::Scale(_) | render::RenderError::TooLarge { .. } => {
                CliError::new("--px-per-mm", e)
            }
            _ => CliError::new("FILE", e),
        })?;
        write_output("--render", png, &bytes)?;
    }
    if a.json {
        let v = serde_json::json!({
            "file": a.file.display().to_string(),
            "bytes": bytes.len(),
            "header": design.header,
            "records": design.record_total(),
            "has_end": design.has_end,
            "record_counts": counts,
            "trailing_bytes": design.trailing_bytes,
            "truncated_bytes": design.truncated_bytes,
            "header_problems": design.header_problems,
            "report": report,
            "header_findings": findings,
        });
        // serde_json escapes C0 controls in strings but writes DEL, C1
        // (U+009B is a CSI to some terminals) and bidi overrides as they
        // are: `\uXXXX` is the same JSON string, and safe to print.
        let text = serde_json::to_string_pretty(&v).expect("plain JSON values");
        let mut safe = String::with_capacity(text.len());
        for c in text.chars() {
            if (c.is_control() && c != '\n') || is_bidi(c) {
                use std::fmt::Write;
                let _ = write!(safe, "\\u{:04x}", c as u32);
            } else {
                safe.push(c);
            }
        }
        println!("{safe}");
        return Ok(());
    }
    let h = &design.header;
    let n = |v: Option<i64>| v.map_or("-".to_string(), |v| v.to_string());
    println!(
        "file:           {} ({} bytes)",
        a.file.display(),
        bytes.len()
    );
    // The label is the file's own text: raw, `\x1b]0;…\x07` would retitle
    // the terminal and `\x1b[2J` clear it.
    println!(
        "label:          {}",
        h.label.as_deref().map_or("-".to_string(), escape_text)
    );
    println!(
        "header:         ST {} CO {} +X {} -X {} +Y {} -Y {} AX {} AY {}",
        n(h.st),
        n(h.co),
        n(h.plus_x),
        n(h.minus_x),
        n(h.plus_y),
        n(h.minus_y),
        n(h.ax),
        n(h.ay)
    );
    if design.has_end {
        println!(
            "records:        {} incl. END ({} stitch, {} jump, {} colour change), {} bytes after END",
            design.record_total(),
            counts.stitch_records,
            counts.jump_records,
            counts.color_changes,
            design.trailing_bytes
        );
    } else {
        println!(
            "records:        {} and NO END record ({} stitch, {} jump, {} colour change){}",
            design.record_total(),
            counts.stitch_records,
            counts.jump_records,
            counts.color_changes,
            if design.truncated_bytes > 0 {
                format!(", then {} byte(s) of a cut record", design.truncated_bytes)
            } else {
                String::new()
            }
        );
    }
    println!(
        "needle path:    {} stitches, {} jumps, {} trims (runs of >= {} jumps), {} colour changes",
        report.stitches, report.jumps, report.trims, a.trim_jumps, report.color_changes
    );
    let [x0, y0, x1, y1] = report.bounds_mm;
    println!(
        "size:           {:.1} x {:.1} mm (x {x0:.1}..{x1:.1}, y {y0:.1}..{y1:.1} mm about the start, +y up)",
        report.design_size_mm.0, report.design_size_mm.1
    );
    println!(
        "stitch length:  longest {:.2} mm, shortest {}, {} under {} mm",
        report.longest_stitch_mm,
        report
            .shortest_stitch_mm
            .map_or("-".to_string(), |s| format!("{s:.2} mm")),
        report.short_stitches,
        limits.min_stitch_mm
    );
    println!("longest jump:   {:.2} mm", report.longest_jump_mm);
    println!(
        "one hole:       at most {} penetrations within {} mm{}",
        report.max_penetrations,
        limits.hole_radius_mm,
        report
            .max_penetrations_at_mm
            .map_or(String::new(), |(x, y)| format!(" (at {x:.1}, {y:.1} mm)"))
    );
    println!(
        "hoop:           {} a {} x {} mm hoop",
        if report.fits_hoop {
            "fits"
        } else {
            "does NOT fit"
        },
        hoop_width_mm,
        hoop_height_mm
    );
    for v in &report.violations {
        println!("limit:          {v}");
    }
    for f in &findings {
        println!("header note:    {}", escape_message(f));
    }
    // Findings quote the header's text too.
    for p in &design.header_problems {
        println!(
            "warning:        unreadable header field, ignored: {}",
            escape_message(p)
        );
    }
    Ok(())
}

/// `s` with every character a terminal could act on written as an escape
/// (`\x1b`, `\u{9b}`), and `\` as `\\` so that an escape in the file
/// cannot pass for one of these: control characters (C0, DEL, C1) and the
/// bidirectional overrides that reorder what is shown.
pub fn escape_text(s: &str) -> String {
    escape(s, true)
}

/// [`escape_text`] for a message of the reader's, whose quotes of the file
/// are already Rust-escaped (`"\u{1b}"`): its backslashes are its own.
fn escape_message(s: &str) -> String {
    escape(s, false)
}

fn escape(s: &str, backslash: bool) -> String {
    use std::fmt::Write;
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        let bidi = is_bidi(c);
        match c {
            '\\' if backslash => out.push_str("\\\\"),
            c if (c as u32) < 0x80 && c.is_control() => {
                let _ = write!(out, "\\x{:02x}", c as u32);
            }
            c if c.is_control() || bidi => {
                let _ = write!(out, "\\u{{{:x}}}", c as u32);
            }
            c => out.push(c),
        }
    }
    out
}

/// The bidirectional marks and overrides (LRM, RLM, LRE…RLO, LRI…PDI),
/// which reorder the text shown around them.
fn is_bidi(c: char) -> bool {
    matches!(c, '\u{200e}' | '\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}')
}
