//! `anistitch optimize`: inverse design of the density and direction maps
//! for a scenario (preset name or objective JSON file), writing the maps,
//! convergence plot, history, before/after figures, renders, checkpoint
//! and the stitch plan of the optimum into a directory.
//!
//! Parses arguments, shows a progress bar, writes files; the computation
//! is `anistitch::design`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anistitch::design::{
    self, Checkpoint, DesignProblem, DesignScenario, Hooks, Method, OptimizeConfig, OptimizeError,
    Progress, objective::PRESETS,
};
use clap::{Args, ValueEnum};

use super::{CliError, CliResult, progress_bar, read_input, read_input_unnoted, write_output};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MethodArg {
    /// CMA-ES over the map weights (derivative-free, parallel populations).
    Cmaes,
    /// Projected L-BFGS on adjoint gradients.
    Adjoint,
}

/// Largest population accepted from the command line.
pub const MAX_POPULATION: usize = 10_000;

#[derive(Args, Debug)]
pub struct OptimizeArgs {
    /// A preset (table, cube) or an objective JSON file.
    #[arg(long)]
    scenario: String,
    #[arg(long, value_enum, default_value = "cmaes")]
    method: MethodArg,
    /// CMA-ES generations or L-BFGS iterations.
    #[arg(long, default_value_t = 50, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u32).range(1..=anistitch::design::optimize::MAX_GENERATIONS as i64))]
    generations: u32,
    /// CMA-ES population λ (default 4 + ⌊3 ln n⌋).
    #[arg(long)]
    population: Option<usize>,
    /// DCT basis size per map side (overrides the scenario's k).
    #[arg(long)]
    k: Option<usize>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Continue the run whose checkpoint.json is in this directory (with
    /// the same scenario, --method, --seed and --population; another is
    /// refused, not mixed in).
    #[arg(long)]
    resume: Option<PathBuf>,
}

fn load_scenario(arg: &str) -> Result<DesignScenario, CliError> {
    if let Some(s) = DesignScenario::preset(arg) {
        return Ok(s);
    }
    let path = Path::new(arg);
    if !path.exists() {
        return Err(CliError::new(
            "--scenario",
            format!(
                "`{arg}` is neither a preset ({}) nor an existing file",
                PRESETS.join(", ")
            ),
        ));
    }
    let bytes = read_input("--scenario", path)?;
    let text = String::from_utf8(bytes)
        .map_err(|_| CliError::new("--scenario", format!("{arg} is not UTF-8 text")))?;
    let mut s = DesignScenario::load(&text).map_err(|e| CliError::new("--scenario", e))?;
    if s.name.is_empty() {
        s.name = path
            .file_stem()
            .map_or("custom".into(), |n| n.to_string_lossy().into_owned());
    }
    Ok(s)
}

pub fn run(a: OptimizeArgs) -> CliResult {
    let mut scenario = load_scenario(&a.scenario)?;
    if let Some(k) = a.k {
        scenario.k = k;
        scenario.validate().map_err(|e| CliError::new("--k", e))?;
    }
    if let Some(p) = a.population
        && !(2..=MAX_POPULATION).contains(&p)
    {
        return Err(CliError::new(
            "--population",
            format!("{p} is outside 2..={MAX_POPULATION}"),
        ));
    }
    let config = OptimizeConfig {
        method: match a.method {
            MethodArg::Cmaes => Method::Cmaes,
            MethodArg::Adjoint => Method::Adjoint,
        },
        generations: a.generations,
        population: a.population,
        seed: a.seed,
        ..OptimizeConfig::default()
    };
    config.validate().map_err(|e| match e {
        OptimizeError::Generations { .. } => CliError::new("--generations", e),
        OptimizeError::CmaesOnly { .. } => CliError::new("--population", e),
        other => CliError::new("--method", other),
    })?;
    let problem = DesignProblem::new(scenario).map_err(|e| CliError::new("--scenario", e))?;
    let resume = match &a.resume {
        Some(dir) => {
            // The run goes on writing its checkpoint there.
            let bytes = read_input_unnoted("--resume", &dir.join("checkpoint.json"))?;
            Some(
                serde_json::from_slice::<Checkpoint>(&bytes)
                    .map_err(|e| CliError::new("--resume", format!("checkpoint.json: {e}")))?,
            )
        }
        None => None,
    };
    // --out is made when the first file is written into it, not now: the
    // optimizer checks a --resume checkpoint (method, seed, scenario, its
    // state) before its first generation, and a refused one must not leave
    // an empty directory behind. Whether it can be made is checked now, so
    // that a long run does not end in "cannot create".
    check_out_dir(&a.out)?;
    let make_out = || {
        std::fs::create_dir_all(&a.out)
            .map_err(|e| CliError::new("--out", format!("cannot create {}: {e}", a.out.display())))
    };
    let ck_path = a.out.join("checkpoint.json");
    let mut ck_error: Option<CliError> = None;
    let pb = progress_bar(config.generations as u64, "optimize");
    let interrupt = super::catch_interrupt();
    let t0 = Instant::now();
    let outcome = {
        let mut on_progress = |p: &Progress| {
            pb.set_position(p.generation);
            pb.set_message(format!("best {:.4e}  σ {:.3}", p.best, p.sigma));
        };
        let mut on_checkpoint = |c: &Checkpoint| {
            if ck_error.is_some() {
                return;
            }
            match serde_json::to_vec(c) {
                Ok(bytes) => {
                    if let Err(e) =
                        make_out().and_then(|()| write_output("--out", &ck_path, &bytes))
                    {
                        ck_error = Some(e);
                    }
                }
                Err(e) => ck_error = Some(CliError::new("--out", e)),
            }
        };
        let mut hooks = Hooks {
            progress: Some(&mut on_progress),
            checkpoint: Some(&mut on_checkpoint),
        };
        design::optimize(&config, &problem, &mut hooks, interrupt, resume).map_err(|e| match e {
            OptimizeError::ResumeMethod { .. }
            | OptimizeError::ResumeDimension { .. }
            | OptimizeError::ResumeMismatch { .. } => CliError::new("--resume", e),
            // A checkpoint's optimizer state that does not hold together
            // (edited, truncated) is the checkpoint's fault.
            OptimizeError::Cma(_) if a.resume.is_some() => CliError::new("--resume", e),
            OptimizeError::NoFiniteValue { .. } => CliError::new("--scenario", e),
            other => CliError::new("--method", other),
        })?
    };
    pb.finish_and_clear();
    if let Some(e) = ck_error {
        return Err(e);
    }
    let opt_time = t0.elapsed().as_secs_f64();
    let mut report = design::report::build(&problem, &config, &outcome, true)
        .map_err(|e| CliError::new("optimize", e))?;
    report.result["run"]["optimize_time_s"] = serde_json::json!(opt_time);
    report.result["run"]["total_time_s"] = serde_json::json!(t0.elapsed().as_secs_f64());
    // A run stopped before its first generation has written nothing yet.
    make_out()?;
    for f in &report.files {
        write_output("--out", &a.out.join(&f.name), &f.bytes)?;
    }
    // A refused machine file is said, and an older run's one in --out is
    // removed: left beside the new plan.json it would pass for this
    // design's.
    if let Some(why) = report.result["dst_refused"].as_str() {
        let old = a.out.join("stitches.dst");
        if old.exists() {
            std::fs::remove_file(&old).map_err(|e| {
                CliError::new(
                    "--out",
                    format!("cannot remove the older {}: {e}", old.display()),
                )
            })?;
        }
        eprintln!("note: stitches.dst not written: {why}");
    }
    let text = serde_json::to_vec_pretty(&report.result)
        .map_err(|e| CliError::new("--out", format!("cannot encode result.json: {e}")))?;
    write_output("--out", &a.out.join("result.json"), &text)?;
    write_output(
        "--out",
        &ck_path,
        &serde_json::to_vec(&outcome.checkpoint).map_err(|e| CliError::new("--out", e))?,
    )?;
    if outcome.cancelled {
        eprintln!(
            "interrupted: the best design so far is written to {dir}; continue the run with --resume {dir}",
            dir = a.out.display()
        );
    }
    let r = &report.result;
    let fmt = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.4}"));
    println!(
        "{}: tilt {}° → {}° (E_target {} → {}) after {} generations, {} simulations, {:.1} s",
        problem.scenario.name,
        fmt(&r["before"]["tilt_deg"]),
        fmt(&r["after"]["tilt_deg"]),
        r["before"]["target"]
            .as_f64()
            .map_or("-".into(), |x| format!("{x:.3e}")),
        r["after"]["target"]
            .as_f64()
            .map_or("-".into(), |x| format!("{x:.3e}")),
        outcome.history.last().map_or(0, |h| h.generation),
        outcome.evaluations,
        opt_time
    );
    Ok(())
}

/// Refuse, before the work, an --out that cannot become the run's
/// directory: a file, or missing under a directory that takes no new
/// entry (its nearest existing ancestor is probed as `check_writable`
/// probes a file's directory).
fn check_out_dir(out: &Path) -> CliResult {
    let mut existing = out;
    while !existing.as_os_str().is_empty() && std::fs::metadata(existing).is_err() {
        existing = existing.parent().unwrap_or(Path::new(""));
    }
    if existing.as_os_str().is_empty() {
        existing = Path::new(".");
    }
    if !std::fs::metadata(existing).is_ok_and(|m| m.is_dir()) {
        return Err(CliError::new(
            "--out",
            format!(
                "cannot create {}: {} is not a directory",
                out.display(),
                existing.display()
            ),
        ));
    }
    // Only the directory matters: a name no file of a run has.
    let probe = existing.join(format!(".anistitch.{}.out", std::process::id()));
    super::check_writable("--out", &probe).map_err(|_| {
        CliError::new(
            "--out",
            format!(
                "cannot create {}: {} is not writable",
                out.display(),
                existing.display()
            ),
        )
    })
}
