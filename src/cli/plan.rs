//! `anistitch plan`: maps (or a points CSV) → plan.json, optional preview
//! and reversed-map PNGs.
//!
//! Parses arguments, reads files and writes files; all planning is
//! `anistitch::pipeline`. Every bad argument is a one-line [`CliError`]
//! naming it (exit status 2).

use super::{CliError, CliResult, OutputKind, check_outputs, read_input, write_outputs};
use anistitch::MachineLimits;
use anistitch::export::{ExportConfig, Format, export};
use anistitch::maps::{DecodeLimits, DensityMap, DirectionMap, FabricSize};
use anistitch::needle::{GRID_ROUNDING_MM, LimitError};
use anistitch::pipeline::{
    self, CostKind, PlanDocument, PlanError, PlanParams, Planner, SamplingMethod,
};
use anistitch::planning::PlanningError;
use clap::Args;
use std::path::{Path, PathBuf};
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
    /// α of the thesis cost functions, in [1, 1e6].
    #[arg(long, allow_negative_numbers = true, default_value_t = anistitch::planning::cost::DEFAULT_ALPHA)]
    alpha: f64,
    /// β of the thesis cost functions, in [1, 1e6].
    #[arg(long, allow_negative_numbers = true, default_value_t = anistitch::planning::cost::DEFAULT_BETA)]
    beta: f64,
    /// Neighbour radius in mm, in (0, 100].
    #[arg(long, allow_negative_numbers = true, default_value_t = PlanParams::default().radius_mm)]
    radius: f64,
    /// No-go boundaries: a JSON list of polylines, each a list of [x, y] mm,
    /// in a file or inline (a value starting with `[`, e.g.
    /// '[[[50,10],[50,90]]]').
    #[arg(long)]
    boundaries: Option<PathBuf>,
    /// Fabric size in mm, WIDTHxHEIGHT.
    #[arg(long, default_value = "100x100", allow_hyphen_values = true)]
    fabric_mm: String,
    // The limits stay options, their defaults written into the help
    // rather than given to clap: a conflict of two limits is said under
    // the flag the user gave, so which were given must be known.
    #[arg(long, allow_negative_numbers = true,
          help = format!("Longest stitch in mm, in [0.5, 12.7] [default: {}]", MachineLimits::default().max_stitch_mm))]
    max_stitch: Option<f64>,
    #[arg(long, allow_negative_numbers = true,
          help = format!("Shortest stitch in mm, in [0, 5]; --max-stitch must be at least 2 × it + 0.43 mm [default: {}]", MachineLimits::default().min_stitch_mm))]
    min_stitch: Option<f64>,
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=1000),
          help = format!("Most penetrations within {} mm of one point, 1..=1000 [default: {}]",
                         MachineLimits::default().hole_radius_mm, MachineLimits::default().max_penetrations))]
    max_penetrations: Option<u32>,
    /// Seed of every random choice (sampling, planner): the same inputs
    /// and seed give a byte-identical plan.json.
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

/// A machine limit of `a` refused by [`MachineLimits::validate_for_planning`],
/// in flag vocabulary: a limit out of its own range under its flag; two
/// stitch lengths that conflict under the flag the user gave (the
/// shortest's when both), naming the other with its value or default.
fn limit_error(e: &LimitError, a: &PlanArgs) -> CliError {
    use anistitch::fields::number;
    let d = MachineLimits::default();
    let flag = match e.field {
        "max_stitch_mm" => "--max-stitch",
        "min_stitch_mm" => "--min-stitch",
        "max_penetrations" => "--max-penetrations",
        // No flag of `plan` sets the others: the library's own words.
        _ => return CliError::new("--limits", e),
    };
    if !e.max_excluded && e.why.is_none() {
        return CliError::new(
            flag,
            format!(
                "{} is outside the allowed range {}",
                number(e.value),
                e.range()
            ),
        );
    }
    let given = |v: Option<f64>, default: f64| match v {
        Some(v) => number(v),
        None => format!("(default {})", number(default)),
    };
    let (min, max) = (
        a.min_stitch.unwrap_or(d.min_stitch_mm),
        a.max_stitch.unwrap_or(d.max_stitch_mm),
    );
    let min_text = format!("--min-stitch {}", given(a.min_stitch, d.min_stitch_mm));
    let max_text = format!("--max-stitch {}", given(a.max_stitch, d.max_stitch_mm));
    let on_max = a.max_stitch.is_some() && a.min_stitch.is_none();
    // 3 × the grid rounding, shown to 0.01 mm rounded up: the margin the
    // split stitches need (0.43 mm).
    let ceil = |v: f64| (v * 100.0).ceil() / 100.0;
    let margin = number(ceil(3.0 * GRID_ROUNDING_MM));
    let split = "a move longer than --max-stitch is split in stitches that must each stay over --min-stitch once rounded to the machine's 0.1 mm grid";
    let message = match (e.max_excluded, on_max) {
        (true, true) => format!(
            "{} is not longer than {min_text}: the longest stitch must be longer than the shortest",
            number(max)
        ),
        (true, false) => format!(
            "{} is not shorter than {max_text}: the shortest stitch must be shorter than the longest",
            number(min)
        ),
        (false, true) => format!(
            "{} is below {} mm, 2 × {min_text} + {margin} mm: {split}",
            number(max),
            number(ceil(2.0 * min + 3.0 * GRID_ROUNDING_MM))
        ),
        (false, false) => format!(
            "{} is above {}, the most {max_text} allows: {split}, so --max-stitch must be at least 2 × --min-stitch + {margin} mm",
            number(min),
            number(e.max)
        ),
    };
    CliError::new(
        if on_max {
            "--max-stitch"
        } else {
            "--min-stitch"
        },
        message,
    )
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
    params.alpha = a.alpha;
    params.beta = a.beta;
    params.radius_mm = a.radius;
    if let Some(v) = a.max_stitch {
        params.limits.max_stitch_mm = v;
    }
    if let Some(v) = a.min_stitch {
        params.limits.min_stitch_mm = v;
    }
    if let Some(v) = a.max_penetrations {
        params.limits.max_penetrations = v;
    }
    // Checked here, before any map is read, where the flags given are
    // known (the planner checks them too, in its own field names).
    params
        .limits
        .validate_for_planning()
        .map_err(|e| limit_error(&e, &a))?;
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
    // Every output is made (the machine file checked against its limits)
    // before any is written: a refused DST must not leave plan.json and a
    // preview behind as if the run had succeeded.
    let dst = match &a.dst {
        Some(p) => {
            // Written as `export` and the service write the same plan.
            let cfg = ExportConfig::for_fabric(
                fabric.width_mm,
                fabric.height_mm,
                params.limits,
                &p.to_string_lossy(),
            );
            let out = export(&doc.needle_events, Format::Dst, &cfg)
                .map_err(|e| super::export::export_error(e, "--dst"))?;
            Some((p, out))
        }
        None => None,
    };
    let json = doc.to_json();
    let preview = a
        .preview
        .as_ref()
        .map(|p| (p, doc.preview_png(a.preview_px)));
    let reversed = match (&a.reversed_map, &direction) {
        (Some(p), Some(d)) => Some((p, doc.reversed_map_png(d))),
        _ => None,
    };
    let mut files: Vec<(&str, &Path, &[u8])> = vec![("--out", &a.out, &json)];
    if let Some((p, bytes)) = &preview {
        files.push(("--preview", p, bytes));
    }
    if let Some((p, bytes)) = &reversed {
        files.push(("--reversed-map", p, bytes));
    }
    if let Some((p, out)) = &dst {
        files.push(("--dst", p, &out.bytes));
    }
    write_outputs(&files)?;
    if let Some((p, out)) = &dst {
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
    if let Some(note) = bridge_note(&doc) {
        println!("{note}");
    }
    Ok(())
}

/// A note when most of a direction-guided plan's candidate edges are
/// bridges: the radius graph then falls apart into pieces, the bridges
/// joining them are chosen by distance alone, and the direction map has
/// little say (300 points on a 100 mm fabric at the 5 mm default radius:
/// 276 bridges, SCR 0.98 with a uniform direction map, as without one).
fn bridge_note(doc: &PlanDocument) -> Option<String> {
    let s = &doc.stats;
    // Only the tree is built from the bridges; the tour ignores them.
    if doc.params.planner != Planner::Tree
        || s.aligned + s.unaligned == 0
        || s.bridges * 2 <= s.candidate_edges + s.bridges
    {
        return None;
    }
    let area = doc.fabric_mm.width_mm * doc.fabric_mm.height_mm;
    let spacing = (area / s.points.max(1) as f64).sqrt();
    Some(format!(
        "note: {} of the {} candidate stitches are bridges between parts of the --radius {} mm graph, chosen by length alone, so the direction map decides little; the points are about {:.1} mm apart, a --radius above that lets it decide",
        s.bridges,
        s.candidate_edges + s.bridges,
        doc.params.radius_mm,
        spacing
    ))
}
