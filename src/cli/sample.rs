//! `anistitch sample`: a density map becomes a CSV of points (and a preview).
//!
//! Reads the density PNG (or a built-in example, `example:NAME`), calls
//! [`anistitch::sampling::sample`], writes `x_mm,y_mm` rows (origin top-left,
//! y down) and optionally a preview PNG, and prints a summary. Nothing is
//! computed here that the library does not already offer.

use super::{
    CliError, CliResult, OutputKind, check_outputs, progress_bar, read_input, write_output,
};
use anistitch::maps::{DecodeLimits, DensityMap, FabricSize, examples};
use anistitch::sampling::{self, SampleConfig, SampleError, SamplingMethod};
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

/// Side of the preview image's longer edge, in pixels.
const PREVIEW_PX: u32 = 800;

#[derive(Args)]
pub struct SampleArgs {
    /// Density PNG (dark = dense), or `example:NAME` for a built-in map
    /// (example:flat, example:gradient, example:circles).
    #[arg(long)]
    density: String,
    /// dither, stratified or cvt.
    #[arg(long, default_value = "cvt")]
    method: String,
    /// Number of points N.
    #[arg(long, allow_hyphen_values = true, default_value = "10000")]
    points: String,
    /// Seed of every random choice.
    #[arg(long, allow_hyphen_values = true, default_value = "0")]
    seed: String,
    /// Output CSV (`x_mm,y_mm`).
    #[arg(long)]
    out: PathBuf,
    /// Optional preview PNG of the points over the density.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Fabric size in mm, WIDTHxHEIGHT (or one number for a square).
    #[arg(long, allow_hyphen_values = true, default_value = "100x100")]
    fabric_mm: String,
    /// CVT: cap on iterations [default: 200].
    #[arg(long, allow_hyphen_values = true)]
    iterations: Option<String>,
    /// CVT: plain Lloyd, without the capacity-constrained phase.
    #[arg(long)]
    no_capacity: bool,
    /// Density supersampling factor per axis (1..=8).
    #[arg(long, allow_hyphen_values = true, default_value = "1")]
    supersampling: String,
    /// Dither: raster scan instead of serpentine.
    #[arg(long)]
    raster: bool,
    /// Pixel size of built-in example maps (with `--density example:NAME`;
    /// default 256).
    #[arg(long, allow_hyphen_values = true)]
    example_px: Option<String>,
}

/// Numbers are parsed here rather than by clap so that a bad value is one
/// line naming the argument, like every other error.
fn number<T: std::str::FromStr>(arg: &str, value: &str) -> Result<T, CliError> {
    value.trim().parse().map_err(|_| {
        CliError::new(
            arg,
            format!("`{value}` is not a non-negative whole number in range"),
        )
    })
}

pub fn run(a: SampleArgs) -> CliResult {
    let points: usize = number("--points", &a.points)?;
    let seed: u64 = number("--seed", &a.seed)?;
    let iterations: usize = match &a.iterations {
        Some(v) => number("--iterations", v)?,
        None => SampleConfig::default().max_iterations,
    };
    let supersampling: u32 = number("--supersampling", &a.supersampling)?;
    let example_px: u32 = match &a.example_px {
        Some(v) if !a.density.starts_with("example:") => {
            return Err(CliError::new(
                "--example-px",
                format!(
                    "`{v}` only sizes a built-in map (--density example:NAME); {} is a file",
                    a.density
                ),
            ));
        }
        Some(v) => number("--example-px", v)?,
        None => 256,
    };
    let method: SamplingMethod = a.method.parse().map_err(|e| CliError::new("--method", e))?;
    // An option the chosen method does not read is refused, not ignored
    // (the run would silently be the one without it).
    for (given, flag, used_by, wanted) in [
        (
            a.iterations.is_some(),
            "--iterations",
            "cvt",
            SamplingMethod::Cvt,
        ),
        (a.no_capacity, "--no-capacity", "cvt", SamplingMethod::Cvt),
        (a.raster, "--raster", "dither", SamplingMethod::Dither),
    ] {
        if given && method != wanted {
            return Err(CliError::new(
                flag,
                format!(
                    "only --method {used_by} uses it, and this run is --method {}",
                    a.method.trim()
                ),
            ));
        }
    }
    let fabric: FabricSize = a
        .fabric_mm
        .parse()
        .map_err(|e| CliError::new("--fabric-mm", e))?;
    let bytes = match a.density.strip_prefix("example:") {
        Some(name) => {
            // As the service answers: a direction example is no density map.
            if let Some(ex) = examples::find(name)
                && ex.kind != examples::ExampleKind::Density
            {
                return Err(CliError::new(
                    "--density",
                    format!(
                        "example `{name}` is a direction map; density examples: {}",
                        examples::EXAMPLES
                            .iter()
                            .filter(|e| e.kind == examples::ExampleKind::Density)
                            .map(|e| e.name)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            examples::png(name, example_px).map_err(|e| match e {
                examples::ExampleError::Size { .. } => CliError::new("--example-px", e),
                examples::ExampleError::Unknown { .. } => CliError::new("--density", e),
            })?
        }
        None => read_input("--density", std::path::Path::new(&a.density))?,
    };
    let (density, note) = DensityMap::from_png_noted(&bytes, fabric, &DecodeLimits::default())
        .map_err(|e| CliError::new("--density", e))?;
    super::print_note("--density", note);
    check_outputs(&[
        ("--out", Some(&a.out), OutputKind::Csv),
        ("--preview", a.preview.as_deref(), OutputKind::Png),
    ])?;
    let cfg = SampleConfig {
        method,
        points,
        seed,
        max_iterations: iterations,
        capacity: !a.no_capacity,
        supersampling,
        serpentine: !a.raster,
        ..SampleConfig::default()
    };
    let bar = progress_bar(cfg.max_iterations as u64, "sample");
    let out = sampling::sample(
        &density,
        &cfg,
        &|p| {
            bar.set_position(p.iteration as u64);
            bar.set_message(format!("E = {:.6e}", p.energy));
        },
        &AtomicBool::new(false),
    )
    .map_err(|e| {
        let arg = match &e {
            SampleError::Points { .. }
            | SampleError::DitherLattice { .. }
            | SampleError::DitherCount { .. }
            | SampleError::DitherNoDots { .. } => "--points",
            SampleError::EmptyDensity => "--density",
            SampleError::Config { field, .. } => match *field {
                "max_iterations" => "--iterations",
                "supersampling" => "--supersampling",
                _ => "config",
            },
            _ => "sample",
        };
        CliError::new(arg, e)
    })?;
    bar.finish_and_clear();

    let mut csv = String::with_capacity(out.points.len() * 24 + 16);
    csv.push_str("x_mm,y_mm\n");
    for p in &out.points {
        // Shortest round-trip form: the CSV holds exactly the points sampled
        // (6 decimals put points of a tiny fabric on its border).
        let _ = writeln!(csv, "{},{}", p[0], p[1]);
    }
    write_output("--out", &a.out, csv.as_bytes())?;
    if let Some(path) = &a.preview {
        write_output("--preview", path, &preview(&density, &out.points))?;
    }
    let opt = |v: Option<f64>, prec: usize| match v {
        Some(v) => format!("{v:.prec$}"),
        None => "n/a".to_string(),
    };
    println!("method: {}", out.method);
    println!("points: {}", out.points.len());
    println!("iterations: {}", out.iterations);
    println!("converged: {}", out.converged);
    println!("energy: {}", opt(out.energy, 4));
    println!(
        "normalized energy: {} (hexagonal 0.0802, random 0.159)",
        opt(out.normalized_energy, 5)
    );
    println!(
        "density exponent: {} (1 = points proportional to density)",
        opt(out.density_exponent, 3)
    );
    if let Some(l) = &out.stratified {
        println!(
            "layout: {} x {} cells, g = {}, k = {}, adjusted by {:+} points",
            l.columns, l.rows, l.subgrid, l.inflation, l.adjusted
        );
    }
    if let Some(l) = &out.dither {
        println!(
            "layout: {} x {} lattice, density scaled by {:.4}",
            l.columns, l.rows, l.scale
        );
    }
    Ok(())
}

/// The density in light gray with the points as dark dots.
fn preview(density: &DensityMap, points: &[[f64; 2]]) -> Vec<u8> {
    let fab = density.fabric();
    let scale = PREVIEW_PX as f64 / fab.width_mm.max(fab.height_mm);
    let w = ((fab.width_mm * scale).round() as u32).max(1);
    let h = ((fab.height_mm * scale).round() as u32).max(1);
    let mut img = image::RgbImage::from_fn(w, h, |i, j| {
        let rho = density.sample((i as f64 + 0.5) / scale, (j as f64 + 0.5) / scale);
        let v = (255.0 - 60.0 * rho).round() as u8;
        image::Rgb([v, v, v.saturating_add(10)])
    });
    // Dot radius from the mean spacing, so previews of any N stay legible.
    let spacing = (fab.area_mm2() / points.len().max(1) as f64).sqrt() * scale;
    let r = (0.22 * spacing).clamp(0.6, 4.0);
    let ri = r.ceil() as i64;
    for p in points {
        let (cx, cy) = (p[0] * scale, p[1] * scale);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (cx.floor() as i64 + dx, cy.floor() as i64 + dy);
                if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                    continue;
                }
                let (fx, fy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                if fx * fx + fy * fy <= r * r {
                    img.put_pixel(x as u32, y as u32, image::Rgb([20, 20, 40]));
                }
            }
        }
    }
    anistitch::maps::encode_png(&image::DynamicImage::ImageRgb8(img))
}
