//! Machine files: a needle-event list (mm, library frame) → the bytes an
//! embroidery machine runs, with a machine-safety report, plus a DST reader.
//!
//! One entry point, [`export`], converts to machine units once
//! ([`frame`]: 0.1 mm, +y up, design placed about the hoop centre, rounded
//! absolutely), checks the result against [`MachineLimits`] ([`safety`]),
//! refuses what breaks a limit unless the caller overrides it explicitly,
//! and hands the machine events to one writer per [`Format`].
//!
//! It is NOT a planner or a path optimiser: it writes the path it is given
//! (splitting moves that are too long for one record), never reorders, adds
//! lock stitches or drops short stitches. It reads no files; callers pass
//! bytes.

pub mod csv;
pub mod dst;
pub mod exp;
pub mod frame;
pub mod jef;
pub mod pes;
pub mod render;
pub mod safety;
pub mod svg;

pub use frame::{MachineEvent, MachineFrame, Placement};
pub use safety::{SafetyReport, Violation};

use crate::needle::{LimitError, MachineLimits, NeedleEvent};
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// The machine-file formats written here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Tajima DST (0.1 mm, ±121 per record).
    Dst,
    /// Brother PES version 1 with its PEC block (Brother machines read it natively).
    Pes,
    /// Melco EXP.
    Exp,
    /// Janome JEF.
    Jef,
    /// Embroidermodder's CSV dialect (absolute mm, +y up).
    Csv,
    /// SVG preview at true size (mm), stitches as polylines.
    Svg,
}

impl Format {
    /// Every format, in a stable order.
    pub const ALL: [Format; 6] = [
        Format::Dst,
        Format::Pes,
        Format::Exp,
        Format::Jef,
        Format::Csv,
        Format::Svg,
    ];

    /// A file an embroidery machine runs (DST, PES, EXP, JEF), as against a
    /// listing or a picture (CSV, SVG). Only those are refused when the
    /// design breaks a machine limit.
    pub fn is_machine_file(self) -> bool {
        !matches!(self, Format::Csv | Format::Svg)
    }

    /// The file extension, without a dot.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Dst => "dst",
            Format::Pes => "pes",
            Format::Exp => "exp",
            Format::Jef => "jef",
            Format::Csv => "csv",
            Format::Svg => "svg",
        }
    }

    /// The media type to serve the file with.
    pub fn media_type(self) -> &'static str {
        match self {
            Format::Dst => "application/x-dst",
            Format::Pes => "application/x-pes",
            Format::Exp => "application/x-exp",
            Format::Jef => "application/x-jef",
            Format::Csv => "text/csv",
            Format::Svg => "image/svg+xml",
        }
    }
}

/// A format name that is not one of ours.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("format: unknown format {name:?}; expected one of dst, pes, exp, jef, csv, svg")]
pub struct UnknownFormat {
    pub name: String,
}

impl FromStr for Format {
    type Err = UnknownFormat;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let lower = s.trim().to_ascii_lowercase();
        Format::ALL
            .into_iter()
            .find(|f| f.extension() == lower)
            .ok_or_else(|| UnknownFormat {
                name: s.to_string(),
            })
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.extension())
    }
}

/// How to export.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExportConfig {
    /// The machine's limits; a path that breaks one is refused unless
    /// `allow_limit_violations` is set.
    pub limits: MachineLimits,
    /// Explicit override: write files that break a limit (the report still
    /// lists every violation).
    pub allow_limit_violations: bool,
    /// Design name written into headers (`LA:` in DST, PEC): 1 to 16
    /// printable ASCII characters; ≤ 8 is what every machine accepts (PEC
    /// keeps only 8).
    pub label: String,
    /// Which library point becomes the hoop centre.
    pub placement: Placement,
    /// How many jumps a trim is written as in DST and JEF (machines read a
    /// run of this many jumps after stitching as a trim).
    pub trim_jumps: usize,
    /// JEF header date, `YYYYMMDDhhmmss`. Fixed by default so the same input
    /// gives the same bytes.
    pub date: String,
}

impl Default for ExportConfig {
    fn default() -> Self {
        ExportConfig {
            limits: MachineLimits::default(),
            allow_limit_violations: false,
            label: "Untitled".to_string(),
            placement: Placement::CentreDesign,
            trim_jumps: 3,
            date: "20000101000000".to_string(),
        }
    }
}

impl ExportConfig {
    /// The configuration every front end writes a plan's files with: the
    /// fabric's centre on the hoop centre (the stitches keep their
    /// registration with the maps), the plan's machine limits, and the
    /// label a file of that name gets (its stem, printable ASCII, at most
    /// 8 characters; "Untitled" when nothing is left). `anistitch plan
    /// --dst`, `anistitch export`'s default, the service and the jobs
    /// agree on it, so one plan gives the same bytes everywhere.
    pub fn for_fabric(
        width_mm: f64,
        height_mm: f64,
        limits: MachineLimits,
        file_name: &str,
    ) -> ExportConfig {
        ExportConfig {
            limits,
            placement: Placement::CentreFabric {
                width_mm,
                height_mm,
            },
            label: label_of(file_name),
            ..ExportConfig::default()
        }
    }
}

/// The label a machine file named `file_name` gets: its stem's printable
/// ASCII characters, at most 8 (what PEC keeps), or "Untitled".
pub fn label_of(file_name: &str) -> String {
    let stem = std::path::Path::new(file_name)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let label: String = stem
        .chars()
        .filter(|c| c.is_ascii_graphic() || *c == ' ')
        .take(8)
        .collect();
    if label.trim().is_empty() {
        "Untitled".to_string()
    } else {
        label
    }
}

/// A written machine file.
#[derive(Debug, Clone, PartialEq)]
pub struct Exported {
    pub format: Format,
    pub bytes: Vec<u8>,
    pub report: SafetyReport,
    /// Where the library frame sits in the machine frame.
    pub frame: MachineFrame,
}

/// Why nothing was written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExportError {
    #[error("limits.{0}")]
    Limits(#[from] LimitError),
    #[error("events: the list is empty; there is nothing to sew")]
    Empty,
    /// Jumps and trims only: a machine file of them sews nothing (a plan
    /// whose points are all further apart than its stitch radius).
    #[error(
        "events: none of the {events} events is a stitch; a machine file of them would sew nothing"
    )]
    NoStitches { events: usize },
    #[error("events[{index}].{field}: {value} is not a finite number")]
    NonFinite {
        index: usize,
        field: &'static str,
        value: f64,
    },
    #[error(
        "events[{index}]: ({x_mm:.1}, {y_mm:.1}) mm is more than {limit_mm} mm from the hoop centre, beyond what {what} can address"
    )]
    OutOfRange {
        index: usize,
        x_mm: f64,
        y_mm: f64,
        limit_mm: f64,
        /// "a machine file" (3 m) or "any format" (the CSV and SVG bound).
        what: &'static str,
    },
    #[error("label: {reason} (got {label:?})")]
    Label { label: String, reason: &'static str },
    #[error("trim_jumps: {value} is outside the allowed range 2..=10")]
    TrimJumps { value: usize },
    #[error("date: {value:?} is not 14 digits YYYYMMDDhhmmss")]
    Date { value: String },
    #[error("placement: {field} is {value}, expected a finite number{extra}")]
    Placement {
        field: &'static str,
        value: f64,
        extra: &'static str,
    },
    #[error("refused: {first}{more} (set allow_limit_violations to write it anyway)")]
    Refused {
        first: Violation,
        more: String,
        report: Box<SafetyReport>,
    },
    #[error("{format}: {reason}")]
    Format { format: Format, reason: String },
}

impl ExportError {
    /// The refusal told to someone who cannot override it (a client of the
    /// service, a job, an optimize run: their files are written from a
    /// plan's own limits) but can plan again: the message without the
    /// library's `allow_limit_violations` and with the plan parameters to
    /// change instead (`limits_field`: where the caller's limits are,
    /// `params.limits` in a request, `plan.limits` in an objective).
    pub fn plan_advice(&self, limits_field: &str) -> String {
        match self {
            ExportError::Refused { first, more, .. } => format!(
                "refused: {first}{more}; plan again with limits the design keeps \
                 ({limits_field}, or a smaller fabric_mm for the hoop)"
            ),
            other => other.to_string(),
        }
    }
}

/// The checked machine events of a path, ready for any writer.
struct Prepared {
    machine: Vec<MachineEvent>,
    frame: MachineFrame,
    /// The first event beyond the machine files' range
    /// (`frame::MAX_ABS_UNITS`): those are refused with it; CSV and SVG,
    /// in mm, are still written (a 10 m fabric is a valid plan to look at).
    beyond_machine_range: Option<ExportError>,
}

/// Largest absolute coordinate of a CSV or SVG file, in machine units
/// (100 m): ten times the largest fabric, and far inside i32.
const MAX_ABS_UNITS_TEXT: i32 = 1_000_000;

fn prepare(events: &[NeedleEvent], cfg: &ExportConfig) -> Result<Prepared, ExportError> {
    cfg.limits.validate()?;
    if !(2..=10).contains(&cfg.trim_jumps) {
        return Err(ExportError::TrimJumps {
            value: cfg.trim_jumps,
        });
    }
    let label = &cfg.label;
    if label.is_empty() || label.len() > 16 {
        return Err(ExportError::Label {
            label: label.clone(),
            reason: "must be 1 to 16 characters",
        });
    }
    if !label.bytes().all(|b| b.is_ascii_graphic() || b == b' ') {
        return Err(ExportError::Label {
            label: label.clone(),
            reason: "must be printable ASCII",
        });
    }
    if cfg.date.len() != 14 || !cfg.date.bytes().all(|b| b.is_ascii_digit()) {
        return Err(ExportError::Date {
            value: cfg.date.clone(),
        });
    }
    match cfg.placement {
        Placement::CentreDesign => {}
        Placement::CentreFabric {
            width_mm,
            height_mm,
        } => {
            for (field, value) in [("width_mm", width_mm), ("height_mm", height_mm)] {
                if !value.is_finite() || value <= 0.0 {
                    return Err(ExportError::Placement {
                        field,
                        value,
                        extra: " > 0",
                    });
                }
            }
        }
        Placement::Origin { x_mm, y_mm } => {
            for (field, value) in [("x_mm", x_mm), ("y_mm", y_mm)] {
                if !value.is_finite() {
                    return Err(ExportError::Placement {
                        field,
                        value,
                        extra: "",
                    });
                }
            }
        }
    }
    if events.is_empty() {
        return Err(ExportError::Empty);
    }
    use rayon::prelude::*;
    // One parallel pass: are all coordinates finite, and the bounds.
    const NO_BOUNDS: (bool, [f64; 4]) = (
        true,
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
    );
    let (finite, bounds) = events
        .par_iter()
        .with_min_len(1 << 14)
        .fold(
            || NO_BOUNDS,
            |(ok, [x0, y0, x1, y1]), e| {
                (
                    ok & e.x.is_finite() & e.y.is_finite(),
                    [x0.min(e.x), y0.min(e.y), x1.max(e.x), y1.max(e.y)],
                )
            },
        )
        .reduce(
            || NO_BOUNDS,
            |(a, p), (b, q)| {
                (
                    a & b,
                    [
                        p[0].min(q[0]),
                        p[1].min(q[1]),
                        p[2].max(q[2]),
                        p[3].max(q[3]),
                    ],
                )
            },
        );
    if !finite {
        for (index, e) in events.iter().enumerate() {
            for (field, value) in [("x", e.x), ("y", e.y)] {
                if !value.is_finite() {
                    return Err(ExportError::NonFinite {
                        index,
                        field,
                        value,
                    });
                }
            }
        }
    }
    // events is not empty here, so the bounds are real.
    let frame = MachineFrame::for_bounds(cfg.placement, Some(bounds));
    // Indexed parallel passes: the first offender by index, then a collect
    // that writes each event in place (no per-thread lists to join).
    let first_beyond = |limit: i32, what: &'static str| {
        let limit = limit as f64;
        let out_of_range = |e: &NeedleEvent| {
            let (x, y) = frame.to_machine_f64(e.x, e.y);
            x.abs() > limit || y.abs() > limit
        };
        events.par_iter().position_first(out_of_range).map(|index| {
            let (x, y) = frame.to_machine_f64(events[index].x, events[index].y);
            ExportError::OutOfRange {
                index,
                x_mm: x / frame::UNITS_PER_MM,
                y_mm: y / frame::UNITS_PER_MM,
                limit_mm: limit / frame::UNITS_PER_MM,
                what,
            }
        })
    };
    let beyond_machine_range = first_beyond(frame::MAX_ABS_UNITS, "a machine file");
    if beyond_machine_range.is_some()
        && let Some(e) = first_beyond(MAX_ABS_UNITS_TEXT, "any format")
    {
        return Err(e);
    }
    let machine: Vec<MachineEvent> = events
        .par_iter()
        .with_min_len(1 << 14)
        .map(|e| {
            let (x, y) = frame.to_machine_f64(e.x, e.y);
            MachineEvent {
                kind: e.kind,
                x: x as i32,
                y: y as i32,
            }
        })
        .collect();
    Ok(Prepared {
        machine,
        frame,
        beyond_machine_range,
    })
}

impl Prepared {
    fn report(&self, cfg: &ExportConfig) -> SafetyReport {
        safety::report(&self.machine, &cfg.limits, cfg.trim_jumps)
    }
}

/// The safety report of a path as `export` would place it, without writing
/// anything. Errors are the input errors `export` would give.
pub fn safety_report(
    events: &[NeedleEvent],
    cfg: &ExportConfig,
) -> Result<SafetyReport, ExportError> {
    let p = prepare(events, cfg)?;
    match p.beyond_machine_range {
        Some(e) => Err(e),
        None => Ok(p.report(cfg)),
    }
}

/// Write `events` as a `format` file. A path that breaks a machine limit
/// (too long or too short stitches, too many penetrations in one hole, not
/// inside the hoop) is refused with [`ExportError::Refused`] naming the
/// limit, unless `cfg.allow_limit_violations` is set.
pub fn export(
    events: &[NeedleEvent],
    format: Format,
    cfg: &ExportConfig,
) -> Result<Exported, ExportError> {
    let p = prepare(events, cfg)?;
    if format.is_machine_file()
        && let Some(e) = &p.beyond_machine_range
    {
        return Err(e.clone());
    }
    // The report and the writer only read the machine events: run them
    // side by side and drop the bytes if the report refuses the path.
    let (report, bytes) = rayon::join(|| p.report(cfg), || write(&p, format, cfg));
    finish(format, report, bytes, p.frame, cfg)
}

/// [`export`] into several formats at once: the path is converted and its
/// safety report computed once, the writers run in parallel. One result
/// per format, in order; the outer error is an input error of the path
/// (what `export` would give for every format), a refusal is per format.
pub fn export_many(
    events: &[NeedleEvent],
    formats: &[Format],
    cfg: &ExportConfig,
) -> Result<Vec<Result<Exported, ExportError>>, ExportError> {
    use rayon::prelude::*;
    let p = prepare(events, cfg)?;
    let (report, written) = rayon::join(
        || p.report(cfg),
        || {
            formats
                .par_iter()
                .map(|&f| match &p.beyond_machine_range {
                    Some(e) if f.is_machine_file() => Err(e.clone()),
                    _ => write(&p, f, cfg),
                })
                .collect::<Vec<_>>()
        },
    );
    Ok(formats
        .iter()
        .zip(written)
        .map(|(&format, bytes)| finish(format, report.clone(), bytes, p.frame, cfg))
        .collect())
}

fn finish(
    format: Format,
    report: SafetyReport,
    bytes: Result<Vec<u8>, ExportError>,
    frame: MachineFrame,
    cfg: &ExportConfig,
) -> Result<Exported, ExportError> {
    // CSV and SVG are for looking at a design, a bad one included: only the
    // files a machine runs are withheld.
    if format.is_machine_file() && report.stitches == 0 {
        return Err(ExportError::NoStitches {
            events: report.jumps + report.trims + report.color_changes,
        });
    }
    if format.is_machine_file() && !cfg.allow_limit_violations && !report.violations.is_empty() {
        let more: String = report.violations[1..]
            .iter()
            .map(|v| format!("; and {v}"))
            .collect();
        return Err(ExportError::Refused {
            first: report.violations[0].clone(),
            more,
            report: Box::new(report),
        });
    }
    Ok(Exported {
        format,
        bytes: bytes?,
        report,
        frame,
    })
}

fn write(p: &Prepared, format: Format, cfg: &ExportConfig) -> Result<Vec<u8>, ExportError> {
    let hoop_half = (
        (cfg.limits.hoop_width_mm * 5.0).floor() as i32,
        (cfg.limits.hoop_height_mm * 5.0).floor() as i32,
    );
    let fail = |reason: String| ExportError::Format { format, reason };
    Ok(match format {
        Format::Dst => dst::write(
            &p.machine,
            &dst::WriteOptions {
                label: &cfg.label,
                trim_jumps: cfg.trim_jumps,
                hoop_half,
            },
        )
        .map_err(|e| fail(e.to_string()))?,
        Format::Exp => exp::write(&p.machine, cfg.trim_jumps),
        Format::Jef => jef::write(&p.machine, cfg.trim_jumps, &cfg.date).map_err(fail)?,
        Format::Pes => pes::write(&p.machine, &cfg.label).map_err(fail)?,
        Format::Csv => csv::write(&p.machine),
        Format::Svg => svg::write(&p.machine, &cfg.label),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_parse_and_name_themselves() {
        for f in Format::ALL {
            assert_eq!(f.extension().parse::<Format>().unwrap(), f);
            assert_eq!(f.to_string().to_uppercase().parse::<Format>().unwrap(), f);
        }
        let e = "stl".parse::<Format>().unwrap_err();
        assert!(e.to_string().starts_with("format: unknown format \"stl\""));
        assert_eq!(Format::Svg.media_type(), "image/svg+xml");
    }

    #[test]
    fn bad_input_is_refused_with_the_field_named() {
        let cfg = ExportConfig::default();
        let nan = [NeedleEvent::stitch(1.0, f64::NAN)];
        let e = export(&nan, Format::Dst, &cfg).unwrap_err();
        assert_eq!(e.to_string(), "events[0].y: NaN is not a finite number");
        assert_eq!(
            export(&[], Format::Dst, &cfg).unwrap_err(),
            ExportError::Empty
        );
        // Travel only: no machine file, but a listing of it is fine.
        let travel = [
            NeedleEvent::jump(1.0, 1.0),
            NeedleEvent::trim(5.0, 5.0),
            NeedleEvent::jump(9.0, 9.0),
        ];
        for f in [Format::Dst, Format::Pes, Format::Exp, Format::Jef] {
            assert_eq!(
                export(&travel, f, &cfg).unwrap_err(),
                ExportError::NoStitches { events: 3 }
            );
        }
        assert!(export(&travel, Format::Csv, &cfg).is_ok());
        let ok = [NeedleEvent::stitch(1.0, 1.0)];
        let bad_label = ExportConfig {
            label: "dé".into(),
            ..Default::default()
        };
        assert!(
            export(&ok, Format::Dst, &bad_label)
                .unwrap_err()
                .to_string()
                .starts_with("label:")
        );
        let bad_limits = ExportConfig {
            limits: MachineLimits {
                hoop_width_mm: -1.0,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(
            export(&ok, Format::Dst, &bad_limits)
                .unwrap_err()
                .to_string()
                .starts_with("limits.hoop_width_mm: -1")
        );
        let far = [
            NeedleEvent::stitch(0.0, 0.0),
            NeedleEvent::jump(5000.0, 0.0),
        ];
        let e = export(
            &far,
            Format::Dst,
            &ExportConfig {
                allow_limit_violations: true,
                placement: Placement::Origin {
                    x_mm: 0.0,
                    y_mm: 0.0,
                },
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, ExportError::OutOfRange { index: 1, .. }), "{e}");
        // CSV and SVG are in mm and for looking at any design: written,
        // with the far point where it is (CSV: absolute mm, +y up).
        let origin = ExportConfig {
            placement: Placement::Origin {
                x_mm: 0.0,
                y_mm: 0.0,
            },
            ..Default::default()
        };
        let csv = export(&far, Format::Csv, &origin).unwrap();
        let text = String::from_utf8(csv.bytes).unwrap();
        assert!(text.contains("5000"), "{text}");
        assert!(export(&far, Format::Svg, &origin).is_ok());
        let many = export_many(&far, &Format::ALL, &origin).unwrap();
        for (f, r) in Format::ALL.iter().zip(&many) {
            assert_eq!(r.is_ok(), !f.is_machine_file(), "{f:?}: {r:?}");
        }
        // Beyond 100 km nothing can be written.
        let absurd = [NeedleEvent::stitch(0.0, 0.0), NeedleEvent::jump(2e5, 0.0)];
        let e = export(&absurd, Format::Csv, &origin).unwrap_err();
        assert!(e.to_string().contains("any format"), "{e}");
    }

    #[test]
    fn a_design_larger_than_the_hoop_is_refused_unless_overridden() {
        // 110 mm wide: outside a 100 mm hoop whatever the placement.
        let mut ev = vec![NeedleEvent::stitch(0.0, 0.0)];
        for i in 1..=11 {
            ev.push(NeedleEvent::stitch(10.0 * i as f64, 0.0));
        }
        let e = export(&ev, Format::Dst, &ExportConfig::default()).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("refused: hoop_width_mm: the design spans -55.0..55.0 mm"),
            "{e}"
        );
        let over = ExportConfig {
            allow_limit_violations: true,
            ..Default::default()
        };
        let out = export(&ev, Format::Dst, &over).unwrap();
        assert!(!out.report.fits_hoop);
        let big_hoop = ExportConfig {
            limits: MachineLimits {
                hoop_width_mm: 130.0,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(
            export(&ev, Format::Dst, &big_hoop)
                .unwrap()
                .report
                .fits_hoop
        );
    }
}
