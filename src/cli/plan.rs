//! `anistitch plan`: maps (or a points CSV) → plan.json, optional preview
//! and reversed-map PNGs.
//!
//! Parses arguments, reads files and writes files; all planning is
//! `anistitch::pipeline`. Every bad argument is a one-line [`CliError`]
//! naming it (exit status 2).

use super::{CliError, CliResult, OutputKind, check_outputs, read_input, write_output};
use anistitch::export::{ExportConfig, Format, export};
use anistitch::maps::{DecodeLimits, DensityMap, DirectionMap, FabricSize};
use anistitch::pipeline::{self, CostKind, PlanError, PlanParams, Planner, SamplingMethod};
use anistitch::planning::PlanningError;
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

#[derive(Args)]
pub struct PlanArgs {
    /// Density map PNG (dark = dense).
    #[arg(long, conflicts_with = "points_csv")]
    density: Option<PathBuf>,
    /// Direction map PNG (thesis normal-map encoding); isotropic without one.
    #[arg(long)]
    direction: Option<PathBuf>,
    /// Sampling method: cvt, stratified or dither.
    #[arg(long, default_value = "cvt", conflicts_with = "points_csv")]
    sampling: String,
    /// Points to sample.
    #[arg(long, conflicts_with = "points_csv")]
    points: Option<usize>,
    /// Points from a CSV as written by `anistitch sample` (optional header,
    /// then x, y in mm per line), instead of sampling.
    #[arg(long)]
    points_csv: Option<PathBuf>,
    /// Planner: tree or tsp.
    #[arg(long)]
    planner: String,
    /// Cost: thesis or length.
    #[arg(long, default_value = "thesis")]
    cost: String,
    /// Global ω in [0, 1] (0 anisotropic … 1 isotropic).
    #[arg(long, conflicts_with = "target_scr", allow_negative_numbers = true)]
    omega: Option<f64>,
    /// Take ω per point from the direction map's blue channel.
    #[arg(long, conflicts_with_all = ["omega", "target_scr"])]
    omega_from_blue: bool,
    /// Choose ω so that the SCR lands near this value.
    #[arg(long, allow_negative_numbers = true)]
    target_scr: Option<f64>,
    /// α of the cost functions (> 1).
    #[arg(long, allow_negative_numbers = true)]
    alpha: Option<f64>,
    /// β of the cost functions (> 1).
    #[arg(long, allow_negative_numbers = true)]
    beta: Option<f64>,
    /// Neighbour radius in mm.
    #[arg(long, allow_negative_numbers = true)]
    radius: Option<f64>,
    /// No-go boundaries: a JSON list of polylines, each a list of [x, y] mm,
    /// in a file or inline (a value starting with `[`, e.g.
    /// '[[[50,10],[50,90]]]').
    #[arg(long)]
    boundaries: Option<PathBuf>,
    /// Fabric size in mm, WIDTHxHEIGHT.
    #[arg(long, default_value = "100x100", allow_hyphen_values = true)]
    fabric_mm: String,
    /// Longest stitch in mm.
    #[arg(long, allow_negative_numbers = true)]
    max_stitch: Option<f64>,
    /// Shortest stitch in mm.
    #[arg(long, allow_negative_numbers = true)]
    min_stitch: Option<f64>,
    /// Most penetrations within the hole radius of one point.
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=1000))]
    max_penetrations: Option<u32>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output plan.json.
    #[arg(long)]
    out: PathBuf,
    /// Also write a preview PNG of the plan.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Also write the reversed map PNG (needs --direction).
    #[arg(long)]
    reversed_map: Option<PathBuf>,
    /// Side of the preview in pixels (16..=4096).
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(16..=anistitch::analysis::MAX_PICTURE_PX as i64))]
    preview_px: u32,
    /// Also write the machine file (DST) of the plan, fabric centred on a
    /// 100 × 100 mm hoop, refused when it breaks a limit (see `export` for
    /// other formats, hoops and overrides).
    #[arg(long)]
    dst: Option<PathBuf>,
}

/// Map a pipeline error to the CLI argument it came from.
pub fn plan_error(e: PlanError) -> CliError {
    let arg = match &e {
        PlanError::Invalid { field, .. } => match *field {
            "omega" => "--omega",
            "target_scr" => "--target-scr",
            "omega_from_blue" => "--omega-from-blue",
            "alpha" => "--alpha",
            "beta" => "--beta",
            "points" => "--points",
            "fabric_mm" => "--fabric-mm",
            _ => "--params",
        },
        PlanError::TargetUnreachable { .. } => "--target-scr",
        PlanError::Planning(p) => match p {
            PlanningError::OutOfRange { field, .. } => match *field {
                "radius_mm" => "--radius",
                "alpha" => "--alpha",
                "beta" => "--beta",
                "omega" => "--omega",
                _ => "--params",
            },
            PlanningError::PointOutside { .. }
            | PlanningError::TooManyPoints { .. }
            | PlanningError::NoPoints => "--points-csv",
            PlanningError::Boundary(_) => "--boundaries",
            PlanningError::Limits(l) => match l.field {
                "max_stitch_mm" => "--max-stitch",
                "min_stitch_mm" => "--min-stitch",
                "max_penetrations" => "--max-penetrations",
                _ => "--limits",
            },
            PlanningError::DegreeCap { .. } => "--max-penetrations",
            PlanningError::Cancelled | PlanningError::Internal(_) => "plan",
        },
        PlanError::Sampling(_) => "--density",
        PlanError::Cancelled => "plan",
    };
    CliError::new(arg, e)
}

/// Parse a points CSV: optional header line, then `x,y` in mm per line.
pub fn parse_points_csv(text: &str) -> Result<Vec<[f64; 2]>, String> {
    let mut pts = Vec::new();
    // The first line, when it is no pair of numbers, is taken as a header;
    // kept to name it if nothing follows.
    let mut header: Option<String> = None;
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        // A cell may be quoted (RFC 4180; spreadsheets and Python's
        // QUOTE_ALL write `"10","12.5"`): numbers hold no comma or quote,
        // so the quotes are simply dropped.
        let cell = |c: &'_ str| -> String {
            let c = c.trim();
            c.strip_prefix('"')
                .and_then(|t| t.strip_suffix('"'))
                .map_or(c, str::trim)
                .to_string()
        };
        let cells: Vec<String> = line.split(',').map(cell).collect();
        let mut it = cells.iter().map(String::as_str);
        let (a, b) = (it.next().unwrap_or(""), it.next());
        let parsed = match (a.parse::<f64>(), b.map(str::parse::<f64>)) {
            (Ok(x), Some(Ok(y))) => Some([x, y]),
            _ => None,
        };
        match parsed {
            Some(p) if it.next().is_none() => {
                if !(p[0].is_finite() && p[1].is_finite()) {
                    return Err(format!("line {}: `{line}` is not finite", k + 1));
                }
                pts.push(p);
            }
            _ if k == 0 && pts.is_empty() => header = Some(line.to_string()),
            _ => {
                return Err(format!(
                    "line {}: `{line}` is not two numbers `x,y` in mm",
                    k + 1
                ));
            }
        }
    }
    if pts.is_empty() {
        return Err(match header {
            Some(h) => format!(
                "no points in the file: line 1 `{h}` is not two numbers `x,y` in mm (read as a header) and no line follows it"
            ),
            None => "no points in the file".to_string(),
        });
    }
    Ok(pts)
}

fn parse<T: std::str::FromStr<Err = String>>(arg: &str, v: &str) -> Result<T, CliError> {
    v.parse::<T>().map_err(|e| CliError::new(arg, e))
}

pub fn run(a: PlanArgs) -> CliResult {
    let fabric: FabricSize = parse("--fabric-mm", &a.fabric_mm)?;
    let mut params = PlanParams {
        sampling: parse::<SamplingMethod>("--sampling", &a.sampling)?,
        planner: parse::<Planner>("--planner", &a.planner)?,
        cost: parse::<CostKind>("--cost", &a.cost)?,
        omega: a.omega,
        omega_from_blue: a.omega_from_blue,
        target_scr: a.target_scr,
        fabric_mm: fabric,
        seed: a.seed,
        ..Default::default()
    };
    if let Some(v) = a.alpha {
        params.alpha = v;
    }
    if let Some(v) = a.beta {
        params.beta = v;
    }
    if let Some(v) = a.radius {
        params.radius_mm = v;
    }
    if let Some(v) = a.max_stitch {
        params.limits.max_stitch_mm = v;
    }
    if let Some(v) = a.min_stitch {
        params.limits.min_stitch_mm = v;
    }
    if let Some(v) = a.max_penetrations {
        params.limits.max_penetrations = v;
    }
    if let Some(path) = &a.boundaries {
        // Inline JSON: a polyline list always starts with `[`, and a file
        // of that name, however unlikely, still wins.
        let text = path.to_string_lossy();
        let bytes = if text.trim_start().starts_with('[') && !path.exists() {
            text.as_bytes().to_vec()
        } else {
            read_input("--boundaries", path)?
        };
        let shape = "a JSON list of polylines, each a list of [x, y] mm points";
        let v: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| CliError::new("--boundaries", format!("not JSON ({e}); {shape}")))?;
        // Read strictly, so that the message names the element (`[0][1]`)
        // as the service's `params.boundaries[0][1]` does.
        params.boundaries = anistitch::fields::from_value(v).map_err(|e| {
            let at = if e.path.is_empty() {
                String::new()
            } else {
                format!(" at {}", e.path)
            };
            CliError::new("--boundaries", format!("{e}{at}; expected {shape}"))
        })?;
    }
    let limits = DecodeLimits::default();
    let direction = match &a.direction {
        Some(p) => {
            let bytes = read_input("--direction", p)?;
            let (map, note) = DirectionMap::from_png_noted(&bytes, fabric, &limits)
                .map_err(|e| CliError::new("--direction", e))?;
            super::print_note("--direction", note);
            Some(map)
        }
        None => None,
    };
    if a.reversed_map.is_some() && direction.is_none() {
        return Err(CliError::new(
            "--reversed-map",
            "needs --direction (the map to reverse)",
        ));
    }
    // As `export` refuses it: a machine reads a file by its extension.
    if let Some(p) = &a.dst
        && let Some(named) = p
            .extension()
            .and_then(|e| e.to_str())
            .and_then(|e| e.parse::<Format>().ok())
        && named != Format::Dst
    {
        return Err(CliError::new(
            "--dst",
            format!(
                "{} names a .{} file, but --dst writes DST; end it in .dst (or write other formats with `anistitch export`)",
                p.display(),
                named.extension()
            ),
        ));
    }
    // Inputs read below are known to the output check now.
    for (arg, p) in [("--points-csv", &a.points_csv), ("--density", &a.density)] {
        if let Some(p) = p {
            super::note_input(arg, p);
        }
    }
    check_outputs(&[
        ("--out", Some(&a.out), OutputKind::Json),
        ("--preview", a.preview.as_deref(), OutputKind::Png),
        ("--reversed-map", a.reversed_map.as_deref(), OutputKind::Png),
        ("--dst", a.dst.as_deref(), OutputKind::Dst),
    ])?;
    let cancel = AtomicBool::new(false);
    let doc = match (&a.points_csv, a.points) {
        (Some(csv), _) => {
            let bytes = read_input("--points-csv", csv)?;
            let text = String::from_utf8(bytes)
                .map_err(|_| CliError::new("--points-csv", "not UTF-8 text"))?;
            let pts = parse_points_csv(&text).map_err(|e| CliError::new("--points-csv", e))?;
            params.points = pts.len();
            pipeline::plan_points(pts, direction.as_ref(), &params, &cancel).map_err(plan_error)?
        }
        (None, Some(n)) => {
            params.points = n;
            let Some(dpath) = &a.density else {
                return Err(CliError::new("--density", "is required with --points"));
            };
            let bytes = read_input("--density", dpath)?;
            let (density, note) = DensityMap::from_png_noted(&bytes, fabric, &limits)
                .map_err(|e| CliError::new("--density", e))?;
            super::print_note("--density", note);
            pipeline::plan(&density, direction.as_ref(), &params, &cancel).map_err(plan_error)?
        }
        (None, None) => {
            return Err(CliError::new(
                "--points",
                "give --points N (with --density) or --points-csv FILE",
            ));
        }
    };
    write_output("--out", &a.out, &doc.to_json())?;
    if let Some(p) = &a.preview {
        write_output("--preview", p, &doc.preview_png(a.preview_px))?;
    }
    if let (Some(p), Some(d)) = (&a.reversed_map, &direction) {
        write_output("--reversed-map", p, &doc.reversed_map_png(d))?;
    }
    if let Some(p) = &a.dst {
        // Written as `export` and the service write the same plan.
        let cfg = ExportConfig::for_fabric(
            fabric.width_mm,
            fabric.height_mm,
            params.limits,
            &p.to_string_lossy(),
        );
        let out = export(&doc.needle_events, Format::Dst, &cfg)
            .map_err(|e| super::export::export_error(e, "--dst"))?;
        write_output("--dst", p, &out.bytes)?;
        super::export::print_report(p, Format::Dst, &out.report);
    }
    let s = &doc.stats;
    println!(
        "points {}  stitches {}  jumps {}  scr {}  omega {}  needle stitches {}  trims {}  thread {:.0} mm  longest {:.2} mm  max penetrations {}  longest collinear run {:.1} mm",
        s.points,
        s.planned_stitches,
        s.planned_jumps,
        s.scr.map_or("n/a".to_string(), |v| format!("{v:.3}")),
        s.omega
            .map_or("per point".to_string(), |v| format!("{v:.3}")),
        s.needle.stitches,
        s.needle.trims,
        s.needle.thread_length_mm,
        s.needle.longest_stitch_mm,
        s.needle.max_penetrations,
        s.needle.longest_collinear_run_mm,
    );
    if s.unsewn_points > 0 {
        println!(
            "note: {} of the {} points are reached only by jumps, so no stitch holds them; a larger --radius reaches them",
            s.unsewn_points, s.points
        );
    }
    Ok(())
}
