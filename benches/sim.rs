//! Cloth equilibrium benchmarks (issue 6 item 9), side by side in one run:
//! the table on the 30 × 30 lattice by Newton (workspace reused, as the
//! optimizer runs it), the time-stepping reference on the same input to the
//! same residual tolerance, and Newton at n = 30, 60, 100.
//!
//! `cargo bench --bench sim`

use anistitch::sim::{Scenario, SimInput, SolverKind, Workspace, simulate_with};
use criterion::{Criterion, criterion_group, criterion_main};

fn table(n: usize, solver: SolverKind, tol: f64) -> SimInput<'static> {
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = n;
    input.solver.kind = solver;
    input.solver.newton.tol = tol;
    input.solver.stepping.tol = tol;
    input
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("sim_table");
    g.sample_size(10);
    // Same tolerance for both solvers (the stepping reference cannot
    // reach Newton's 1e-9 in reasonable time).
    let tol = 1e-6;
    let newton = table(30, SolverKind::Newton, tol);
    let mut ws = Workspace::new();
    g.bench_function("newton_n30_tol1e-6", |b| {
        b.iter(|| simulate_with(&mut ws, &newton).unwrap())
    });
    let default_tol = table(30, SolverKind::Newton, 1e-9);
    g.bench_function("newton_n30_tol1e-9", |b| {
        b.iter(|| simulate_with(&mut ws, &default_tol).unwrap())
    });
    let stepping = table(30, SolverKind::Stepping, tol);
    g.bench_function("stepping_n30_tol1e-6", |b| {
        b.iter(|| simulate_with(&mut ws, &stepping).unwrap())
    });
    for n in [60usize, 100] {
        let input = table(n, SolverKind::Newton, 1e-9);
        let mut ws = Workspace::new();
        g.bench_function(format!("newton_n{n}_tol1e-9"), |b| {
            b.iter(|| simulate_with(&mut ws, &input).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
