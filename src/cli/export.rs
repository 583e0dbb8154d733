//! `anistitch export PLAN.json --format dst|pes|exp|jef|csv|svg --out FILE`:
//! write a plan's needle path as a machine file and print its safety report.
//!
//! Only argument handling, file I/O and printing live here; the conversion
//! is `anistitch::export`.

use super::{CliError, CliResult, read_input, write_output};
use anistitch::export::{ExportConfig, ExportError, Format, Placement, SafetyReport, export};
use anistitch::{MachineLimits, NeedleEvent};
use clap::Args;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct ExportArgs {
    /// The plan (plan.json written by `anistitch plan`).
    pub plan: PathBuf,
    /// dst, pes, exp, jef, csv or svg (default: the --out file's extension).
    #[arg(long)]
    pub format: Option<String>,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub machine: MachineArgs,
}

/// Machine options shared by `export` and `plan --dst`.
#[derive(Args, Clone)]
pub struct MachineArgs {
    /// Design name in the file header (default: the output file's name, up to 8 characters).
    #[arg(long)]
    pub label: Option<String>,
    /// Hoop WIDTHxHEIGHT in mm; the design is centred in it (default: the
    /// plan's own, else 100x100).
    #[arg(long, allow_hyphen_values = true)]
    pub hoop: Option<String>,
    /// Longest stitch the machine makes, mm (default: the plan's own, else 12.1).
    #[arg(long, allow_negative_numbers = true)]
    pub max_stitch_mm: Option<f64>,
    /// Shortest stitch allowed, mm (default: the plan's own, else 0.5).
    #[arg(long, allow_negative_numbers = true)]
    pub min_stitch_mm: Option<f64>,
    /// Most penetrations allowed in one hole (default: the plan's own, else 8).
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub max_penetrations: Option<u32>,
    /// What goes to the hoop centre: `fabric` (the fabric's centre) or `design` (the design's).
    #[arg(long, default_value = "fabric")]
    pub centre: String,
    /// Write the file even if it breaks a machine limit (the report lists them).
    #[arg(long)]
    pub allow_limit_violations: bool,
}

impl MachineArgs {
    /// The export configuration for a fabric of `fabric_mm` written to
    /// `out`: each limit from its flag, else from `plan` (the limits the
    /// plan was made for, so that the file is the one the service and
    /// `plan --dst` write), else the default.
    pub fn config(
        &self,
        fabric_mm: Option<(f64, f64)>,
        plan: Option<MachineLimits>,
        out: &Path,
    ) -> Result<ExportConfig, CliError> {
        let base = plan.unwrap_or_default();
        let (hoop_width_mm, hoop_height_mm) = match &self.hoop {
            Some(h) => super::inspect::parse_hoop("--hoop", h)?,
            None => (base.hoop_width_mm, base.hoop_height_mm),
        };
        let limits = MachineLimits {
            max_stitch_mm: self.max_stitch_mm.unwrap_or(base.max_stitch_mm),
            min_stitch_mm: self.min_stitch_mm.unwrap_or(base.min_stitch_mm),
            max_penetrations: self.max_penetrations.unwrap_or(base.max_penetrations),
            hoop_width_mm,
            hoop_height_mm,
            ..base
        };
        limits.validate().map_err(|e| {
            // Named where the value came from: a flag given here, or the
            // plan's own parameters (a flag never given was named before).
            let given = |field: &str| match field {
                "max_stitch_mm" => self.max_stitch_mm.is_some(),
                "min_stitch_mm" => self.min_stitch_mm.is_some(),
                "max_penetrations" => self.max_penetrations.is_some(),
                _ => self.hoop.is_some(),
            };
            // The two stitch limits are checked against each other: a
            // conflict is the given one's.
            let other = match e.field {
                "max_stitch_mm" => Some("min_stitch_mm"),
                "min_stitch_mm" => Some("max_stitch_mm"),
                _ => None,
            };
            if given(e.field) || plan.is_none() {
                CliError::new(limit_flag(e.field), e)
            } else if let Some(o) = other.filter(|o| given(o)) {
                CliError::new(limit_flag(o), e)
            } else {
                CliError::new("PLAN", format!("params.limits.{e}"))
            }
        })?;
        let placement = match (self.centre.as_str(), fabric_mm) {
            ("fabric", Some((width_mm, height_mm))) => Placement::CentreFabric {
                width_mm,
                height_mm,
            },
            ("fabric", None) | ("design", _) => Placement::CentreDesign,
            (other, _) => {
                return Err(CliError::new(
                    "--centre",
                    format!("{other:?} is not `fabric` or `design`"),
                ));
            }
        };
        let label = match &self.label {
            Some(l) => l.clone(),
            None => anistitch::export::label_of(&out.to_string_lossy()),
        };
        Ok(ExportConfig {
            limits,
            allow_limit_violations: self.allow_limit_violations,
            label,
            placement,
            ..Default::default()
        })
    }
}

/// The flag of a machine limit.
fn limit_flag(field: &str) -> &'static str {
    match field {
        "max_stitch_mm" => "--max-stitch-mm",
        "min_stitch_mm" => "--min-stitch-mm",
        "max_penetrations" => "--max-penetrations",
        _ => "--hoop",
    }
}

/// A refusal is under the flag of the limit it broke (`plan --dst` has
/// no flags of its own for the file: there it is `--dst`), and says how to
/// write the file anyway in this command's terms.
pub fn export_error(e: ExportError, input_arg: &str) -> CliError {
    use anistitch::export::Violation as V;
    match &e {
        ExportError::Refused { first, more, .. } => {
            let (arg, hint) = if input_arg == "--dst" {
                (
                    "--dst",
                    "anistitch export --allow-limit-violations writes it anyway",
                )
            } else {
                let arg = match first {
                    V::StitchTooLong { .. } => limit_flag("max_stitch_mm"),
                    V::StitchTooShort { .. } => limit_flag("min_stitch_mm"),
                    V::TooManyPenetrations { .. } => limit_flag("max_penetrations"),
                    V::OutsideHoop { .. } => "--hoop",
                };
                (arg, "--allow-limit-violations writes it anyway")
            };
            CliError::new(arg, format!("refused: {first}{more} ({hint})"))
        }
        ExportError::Label { .. } => CliError::new("--label", e),
        ExportError::Limits(l) => CliError::new(limit_flag(l.field), e),
        ExportError::Format { .. } => CliError::new("--format", e),
        _ => CliError::new(input_arg, e),
    }
}

/// The part of plan.json this command needs.
#[derive(Deserialize)]
struct PlanFile {
    version: u32,
    #[serde(default)]
    fabric_mm: Option<FabricMm>,
    /// The plan's parameters; only its machine limits are read.
    #[serde(default)]
    params: Option<PlanFileParams>,
    needle_events: Vec<NeedleEvent>,
}

#[derive(Deserialize)]
struct PlanFileParams {
    #[serde(default)]
    limits: Option<MachineLimits>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum FabricMm {
    // plan.json writes `{width_mm, height_mm}` (FabricSize).
    Object {
        #[serde(alias = "width_mm")]
        width: f64,
        #[serde(alias = "height_mm")]
        height: f64,
    },
    Pair([f64; 2]),
}

/// plan.json versions this reader understands.
const PLAN_VERSIONS: [u32; 1] = [1];

pub fn run(a: ExportArgs) -> CliResult {
    let format = out_format(a.format.as_deref(), &a.out)?;
    let bytes = read_input("PLAN", &a.plan)?;
    let plan: PlanFile = serde_json::from_slice(&bytes).map_err(|e| {
        CliError::new(
            "PLAN",
            format!("{} is not a plan.json: {e}", a.plan.display()),
        )
    })?;
    if !PLAN_VERSIONS.contains(&plan.version) {
        return Err(CliError::new(
            "PLAN",
            format!(
                "plan.json version {} is not supported (this build reads {PLAN_VERSIONS:?})",
                plan.version
            ),
        ));
    }
    let fabric = plan.fabric_mm.map(|f| match f {
        FabricMm::Object { width, height } => (width, height),
        FabricMm::Pair([w, h]) => (w, h),
    });
    let limits = plan.params.and_then(|p| p.limits);
    let cfg = a.machine.config(fabric, limits, &a.out)?;
    let out = export(&plan.needle_events, format, &cfg).map_err(|e| export_error(e, "PLAN"))?;
    write_output("--out", &a.out, &out.bytes)?;
    print_report(&a.out, format, &out.report);
    Ok(())
}

/// The format to write: `--format`, or the `--out` file's extension. An
/// extension naming another of our formats is refused, since a machine
/// reads a file by its extension and would misread it (`--format pes
/// --out a.dst`); other extensions (`a.bin`, none) are the user's choice.
fn out_format(flag: Option<&str>, out: &Path) -> Result<Format, CliError> {
    let by_name = out
        .extension()
        .and_then(|e| e.to_str())
        .and_then(|e| e.parse::<Format>().ok());
    let Some(flag) = flag else {
        return by_name.ok_or_else(|| {
            CliError::new(
                "--format",
                format!(
                    "{} does not end in .dst, .pes, .exp, .jef, .csv or .svg; \
                     say which format to write with --format",
                    out.display()
                ),
            )
        });
    };
    let format: Format = flag.parse().map_err(|e| CliError::new("--format", e))?;
    match by_name {
        Some(named) if named != format => Err(CliError::new(
            "--out",
            format!(
                "{} names a .{} file but --format is {}; a machine reads a file by its \
                 extension, so end --out in .{} or leave --format out",
                out.display(),
                named.extension(),
                format.extension(),
                format.extension()
            ),
        )),
        _ => Ok(format),
    }
}

/// One summary block of a written file's safety report.
pub fn print_report(out: &Path, format: Format, r: &SafetyReport) {
    println!("wrote {} ({format})", out.display());
    println!(
        "  {} stitches, {} jumps, {} trims, {} colour changes; design {:.1} x {:.1} mm in a {} x {} mm hoop ({})",
        r.stitches,
        r.jumps,
        r.trims,
        r.color_changes,
        r.design_size_mm.0,
        r.design_size_mm.1,
        r.hoop_mm.0,
        r.hoop_mm.1,
        if r.fits_hoop { "fits" } else { "does NOT fit" }
    );
    println!(
        "  longest stitch {:.2} mm, {} stitches under the minimum, at most {} penetrations in one hole, {} long jump runs a DST machine reads as trims",
        r.longest_stitch_mm, r.short_stitches, r.max_penetrations, r.jump_runs_read_as_trims
    );
    for v in &r.violations {
        println!("  limit broken (overridden): {v}");
    }
}
