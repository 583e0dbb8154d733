//! `anistitch calibrate [--out FILE]`: measure SCR against ω (and α, β) on
//! the standard map and store the table as JSON.
//!
//! Only argument parsing and file writing; the measuring is
//! `anistitch::pipeline::calibrate`.

use super::{CliError, CliResult, OutputKind, check_outputs, write_output};
use anistitch::pipeline::{self, CalibrationConfig, Planner, SamplingMethod};
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

#[derive(Args)]
pub struct CalibrateArgs {
    /// Where to store the table (JSON).
    #[arg(long, default_value = "calibration.json")]
    out: PathBuf,
    /// Points on the standard map (at least 1000: fewer leave the table
    /// independent of ω).
    #[arg(long, default_value_t = 3000)]
    points: usize,
    /// Planner: tree or tsp.
    #[arg(long, default_value = "tree")]
    planner: String,
    /// Sampling: cvt, stratified or dither.
    #[arg(long, default_value = "cvt")]
    sampling: String,
    /// Seed of the sampling (the same seed gives the same table).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn run(a: CalibrateArgs) -> CliResult {
    let cfg = CalibrationConfig {
        points: a.points,
        planner: a
            .planner
            .parse::<Planner>()
            .map_err(|e| CliError::new("--planner", e))?,
        sampling: a
            .sampling
            .parse::<SamplingMethod>()
            .map_err(|e| CliError::new("--sampling", e))?,
        seed: a.seed,
        ..Default::default()
    };
    // Before the minutes of planning, not after them.
    check_outputs(&[("--out", Some(&a.out), OutputKind::Json)])?;
    let table =
        pipeline::calibrate(&cfg, &AtomicBool::new(false)).map_err(super::plan::plan_error)?;
    let mut bytes = serde_json::to_vec_pretty(&table).expect("table serialises");
    bytes.push(b'\n');
    write_output("--out", &a.out, &bytes)?;
    println!("{:>8} {:>8} {:>5} {:>7}", "alpha", "beta", "omega", "scr");
    for r in &table.rows {
        println!(
            "{:>8.4} {:>8.4} {:>5.2} {:>7}",
            r.alpha,
            r.beta,
            r.omega,
            r.scr.map_or("n/a".to_string(), |s| format!("{s:.3}"))
        );
    }
    Ok(())
}
