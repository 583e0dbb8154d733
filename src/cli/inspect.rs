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
    /// Jumps in a row that the machine reads as a trim.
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
    // A body without its END record is described, and the finding says
    // so, rather than refused: what a machine makes of such a file is
    // exactly what inspect is asked.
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
            "report": report,
            "header_findings": findings,
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&v).expect("plain JSON values")
        );
        return Ok(());
    }
    let h = &design.header;
    let n = |v: Option<i64>| v.map_or("-".to_string(), |v| v.to_string());
    println!(
        "file:           {} ({} bytes)",
        a.file.display(),
        bytes.len()
    );
    println!("label:          {}", h.label.as_deref().unwrap_or("-"));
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
            "records:        {} and NO END record ({} stitch, {} jump, {} colour change)",
            design.record_total(),
            counts.stitch_records,
            counts.jump_records,
            counts.color_changes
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
        println!("header note:    {f}");
    }
    Ok(())
}
