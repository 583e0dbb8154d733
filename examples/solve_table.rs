//! Times the table scenario's equilibrium on the 30 × 30 lattice by
//! Newton, the workspace reused as the optimizer reuses it: a quick A/B
//! between two builds without criterion's warm-up, and the program `perf
//! record` profiles (BENCHMARKS.md, "Cloth equilibrium").
//!
//! Not the benchmark of record: `cargo bench --bench sim` is.
//!
//! Usage: `cargo run --release --example solve_table [SOLVES] [TOL]`
//! (defaults 50 and 1e-6); prints the mean wall time per solve.

use anistitch::sim::{Scenario, SimInput, SolverKind, Workspace, simulate_with};

fn main() {
    let mut args = std::env::args().skip(1);
    let solves: usize = args
        .next()
        .map_or(50, |s| s.parse().expect("SOLVES: a count"));
    let tol: f64 = args
        .next()
        .map_or(1e-6, |s| s.parse().expect("TOL: a number"));
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = 30;
    input.solver.kind = SolverKind::Newton;
    input.solver.newton.tol = tol;
    let mut ws = Workspace::new();
    // The first solve also builds the symbolic factorisation: not timed.
    let first = simulate_with(&mut ws, &input).expect("the table scenario solves");
    let t = std::time::Instant::now();
    for _ in 0..solves {
        simulate_with(&mut ws, &input).expect("the table scenario solves");
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / solves.max(1) as f64;
    println!(
        "table 30x30, tol {tol:e}: {ms:.2} ms per solve over {solves} solves ({} iterations each)",
        first.iterations
    );
}
