//! `anistitch simulate`: the cloth equilibrium of a scenario, written as
//! result.json (and optionally a shaded PNG).
//!
//! Reads the map files, refuses maps of the wrong kind (a grey image given
//! as a direction map, a normal-map-coloured image given as a density map),
//! times the solve, and writes the files. Everything else is `anistitch::sim`.

use std::path::PathBuf;
use std::time::Instant;

use anistitch::maps::{DecodeLimits, DensityMap, DirectionMap, FabricSize};
use anistitch::sim::{
    self, ClothSpec, Scenario, SimError, SimInput, SolverKind, StiffnessModel,
    render::RenderOptions,
};
use clap::{Args, ValueEnum};

use super::{CliError, CliResult, OutputKind, check_outputs, read_input, write_output};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ScenarioArg {
    /// A table with two short legs on the middle of the cloth.
    Table,
    /// A cube near the left edge.
    Cube,
    /// The cloth alone.
    Cloth,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum StiffnessArg {
    /// Physically consistent: density scales the stitch's stiffening along n.
    Default,
    /// Thesis eq. 3.12 as printed.
    Thesis,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SolverArg {
    Newton,
    /// Damped explicit time stepping to rest (the reference).
    Stepping,
}

#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[arg(long, value_enum)]
    scenario: ScenarioArg,
    /// Density map PNG (dark = dense). Without it: no embroidery.
    #[arg(long)]
    density: Option<PathBuf>,
    /// Direction map PNG (n = 2·rgb/255 − 1). Without it: isotropic.
    #[arg(long)]
    direction: Option<PathBuf>,
    /// ω in [0, 1] everywhere (default: the direction map's blue channel).
    #[arg(long)]
    omega: Option<f64>,
    #[arg(long, value_enum, default_value = "default")]
    stiffness: StiffnessArg,
    /// Particles per side of the lattice, 2..=300.
    #[arg(long, default_value_t = 30,
          help = format!("Particles per side of the lattice, 2..={}", anistitch::sim::MAX_LATTICE))]
    lattice: i64,
    /// Base spring stiffness k_b (N/m; default 100).
    #[arg(long)]
    k_base: Option<f64>,
    /// Scale of the maps' contribution k_m (N/m; default 400).
    #[arg(long)]
    k_map: Option<f64>,
    #[arg(long, value_enum, default_value = "newton")]
    solver: SolverArg,
    /// Output JSON.
    #[arg(long)]
    out: PathBuf,
    /// Also draw the equilibrium as a PNG.
    #[arg(long)]
    render: Option<PathBuf>,
}

fn sim_error(e: SimError) -> CliError {
    match &e {
        SimError::Invalid { field, .. } => {
            let arg = match *field {
                "lattice" => "--lattice",
                "k_base" => "--k-base",
                "k_map" => "--k-map",
                "omega" => "--omega",
                _ => "--scenario",
            };
            CliError::new(arg, e)
        }
        SimError::Stiffness { .. } | SimError::StiffnessLength { .. } => {
            CliError::new("--k-base", e)
        }
        _ => CliError::new("simulate", e),
    }
}

pub fn run(a: SimulateArgs) -> CliResult {
    let limits = DecodeLimits::default();
    let fabric = FabricSize::default();
    // A map of the other kind would simulate a cloth nobody designed: the
    // kind note (maps::from_png_noted) is an error here.
    let refuse = |arg: &str, note: Option<String>| match note {
        Some(n) => Err(CliError::new(arg, n)),
        None => Ok(()),
    };
    let density = match &a.density {
        Some(p) => {
            let bytes = read_input("--density", p)?;
            let (map, note) = DensityMap::from_png_noted(&bytes, fabric, &limits)
                .map_err(|e| CliError::new("--density", e))?;
            refuse("--density", note)?;
            Some(map)
        }
        None => None,
    };
    let direction = match &a.direction {
        Some(p) => {
            let bytes = read_input("--direction", p)?;
            let (map, note) = DirectionMap::from_png_noted(&bytes, fabric, &limits)
                .map_err(|e| CliError::new("--direction", e))?;
            refuse("--direction", note)?;
            Some(map)
        }
        None => None,
    };
    // Read as i64 so that a negative count is refused with the range like
    // any other, not as "invalid digit" by the argument parser.
    let lattice = usize::try_from(a.lattice).map_err(|_| {
        CliError::new(
            "--lattice",
            format!(
                "{} is outside 2..={} (particles per side)",
                a.lattice,
                anistitch::sim::MAX_LATTICE
            ),
        )
    })?;
    // Without a density map there is no embroidery: every spring is k_base,
    // and these would be silently ignored.
    if density.is_none() {
        let unused = [
            ("--direction", a.direction.is_some()),
            ("--omega", a.omega.is_some()),
            ("--k-map", a.k_map.is_some()),
            ("--stiffness", matches!(a.stiffness, StiffnessArg::Thesis)),
        ];
        if let Some(&(arg, _)) = unused.iter().find(|(_, given)| *given) {
            return Err(CliError::new(
                arg,
                "has no effect without --density (no embroidery: every spring is --k-base); give a density map or leave it out",
            ));
        }
    }
    // The default model with no preferred direction is k_m = ρ whatever
    // ω (ω only moves thread between directions), so --omega would be
    // ignored there too.
    // (An ω outside [0, 1] is refused with its range further on.)
    if a.direction.is_none()
        && a.omega.is_some_and(|w| (0.0..=1.0).contains(&w))
        && matches!(a.stiffness, StiffnessArg::Default)
    {
        return Err(CliError::new(
            "--omega",
            "has no effect without --direction under --stiffness default (with no preferred direction every spring gets k_m = ρ whatever ω); give a direction map, choose --stiffness thesis, or leave it out",
        ));
    }
    let mut cloth = ClothSpec {
        lattice,
        ..ClothSpec::default()
    };
    if let Some(k) = a.k_base {
        cloth.k_base = k;
    }
    if let Some(k) = a.k_map {
        cloth.k_map = k;
    }
    let mut input = SimInput::new(match a.scenario {
        ScenarioArg::Table => Scenario::table(),
        ScenarioArg::Cube => Scenario::cube(),
        ScenarioArg::Cloth => Scenario::Cloth,
    });
    input.cloth = cloth;
    input.density = density.as_ref();
    input.direction = direction.as_ref();
    input.omega = a.omega;
    input.stiffness = match a.stiffness {
        StiffnessArg::Default => StiffnessModel::Default,
        StiffnessArg::Thesis => StiffnessModel::Thesis,
    };
    input.solver.kind = match a.solver {
        SolverArg::Newton => SolverKind::Newton,
        SolverArg::Stepping => SolverKind::Stepping,
    };
    check_outputs(&[
        ("--out", Some(&a.out), OutputKind::Json),
        ("--render", a.render.as_deref(), OutputKind::Png),
    ])?;
    let t0 = Instant::now();
    let result = sim::simulate(&input).map_err(sim_error)?;
    let solve_time = t0.elapsed().as_secs_f64();
    let mut json = serde_json::to_value(&result)
        .map_err(|e| CliError::new("--out", format!("cannot encode the result: {e}")))?;
    if let serde_json::Value::Object(m) = &mut json {
        m.insert("solve_time_s".into(), serde_json::json!(solve_time));
        m.insert("stiffness_model".into(), serde_json::json!(input.stiffness));
        let (kmin, kmax) = result
            .stiffness
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        m.insert(
            "spring_stiffness".into(),
            serde_json::json!({ "count": result.stiffness.len(), "min": kmin, "max": kmax }),
        );
    }
    let text = serde_json::to_string_pretty(&json)
        .map_err(|e| CliError::new("--out", format!("cannot encode the result: {e}")))?;
    // The render first: a render that fails leaves no result behind.
    let png = match &a.render {
        Some(_) => Some(
            sim::render::render_png(&input, &result, &RenderOptions::default())
                .map_err(|e| CliError::new("--render", e))?,
        ),
        None => None,
    };
    write_output("--out", &a.out, text.as_bytes())?;
    if let (Some(path), Some(png)) = (&a.render, png) {
        write_output("--render", path, &png)?;
    }
    if let Some(b) = &result.body {
        println!(
            "{}: tilt {:.2}° after {} {} (residual {:.1e}, {:.3} s)",
            result.scenario,
            b.tilt_deg,
            result.iterations,
            if result.solver == SolverKind::Newton {
                "iterations"
            } else {
                "steps"
            },
            result.residual,
            solve_time
        );
    } else {
        println!(
            "{}: {} {} (residual {:.1e}, {:.3} s)",
            result.scenario,
            result.iterations,
            if result.solver == SolverKind::Newton {
                "iterations"
            } else {
                "steps"
            },
            result.residual,
            solve_time
        );
    }
    if let Some(span) = input.scenario.contact_span_m() {
        // Fewer than ~2 cells across the body: the contacts, not the
        // cloth, decide the rest (on 3 × 3 the table even tilts toward its
        // long legs). Finer than span / 3 is where the tilt settles.
        let h = input.cloth.size_m / (input.cloth.lattice.max(2) - 1) as f64;
        if h > 0.5 * span {
            let n = (3.0 * input.cloth.size_m / span).ceil() as usize + 1;
            eprintln!(
                "note: the lattice spacing {h:.3} m is coarse against the body's {span:.2} m contact span: too few particles lie under it for this rest to mean much; use --lattice {n} or more"
            );
        }
    }
    if result.converged_on == sim::Convergence::Resolution {
        eprintln!(
            "note: the residual {:.1e} is above the tolerance: the solve stopped at the positions' f64 resolution (converged_on: resolution in {}), which a stiff or finely divided cloth (large k_b, large --lattice) reaches first",
            result.residual,
            a.out.display()
        );
    }
    Ok(())
}
