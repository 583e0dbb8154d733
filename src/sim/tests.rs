//! Analytic and consistency tests of the simulator (notes §3): every
//! expected value here comes from a closed form, an invariant or an
//! independent computation (finite differences, the time-stepping solver),
//! never from the solver's own earlier output.

use super::model::{HessianKind, Model, Pattern, Spring, State};
use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn newton_cfg(tol: f64) -> NewtonConfig {
    NewtonConfig {
        tol,
        ..NewtonConfig::default()
    }
}

fn solve_model(m: &Model, k: &[f64], tol: f64, start: Option<State>) -> newton::Solution {
    newton::solve(&mut Workspace::new(), m, k, &newton_cfg(tol), start, None).expect("converges")
}

#[test]
fn lattice_has_4n2_minus_6n_plus_2_springs_with_lattice_rest_lengths() {
    for n in [2usize, 3, 7, 30] {
        let h = 1.0 / (n - 1) as f64;
        let s = lattice_springs(n, h);
        assert_eq!(s.len(), 4 * n * n - 6 * n + 2, "n = {n}");
        let structural = s.iter().filter(|sp| (sp.rest - h).abs() < 1e-15).count();
        assert_eq!(structural, 2 * n * (n - 1));
        let shear = s
            .iter()
            .filter(|sp| (sp.rest - h * 2f64.sqrt()).abs() < 1e-15)
            .count();
        assert_eq!(shear, 2 * (n - 1) * (n - 1));
        // Each spring joins lattice neighbours (8-neighbourhood), once.
        let mut seen = std::collections::HashSet::new();
        for sp in &s {
            let (a, b) = (sp.i.min(sp.j), sp.i.max(sp.j));
            assert!(seen.insert((a, b)));
            let (di, dj) = ((a % n).abs_diff(b % n), (a / n).abs_diff(b / n));
            assert!(di <= 1 && dj <= 1 && di + dj >= 1);
        }
    }
}

#[test]
fn pin_sets_pin_what_they_say() {
    let n = 6;
    let count = |pins: PinSet| {
        let c = ClothSpec {
            lattice: n,
            pins,
            ..ClothSpec::default()
        };
        let m = lattice::cloth_model(&c).unwrap();
        (0..n * n).filter(|&p| m.is_pinned(p)).collect::<Vec<_>>()
    };
    assert_eq!(count(PinSet::Border).len(), 4 * n - 4);
    assert_eq!(
        count(PinSet::Corners),
        vec![0, n - 1, n * (n - 1), n * n - 1]
    );
    assert_eq!(
        count(PinSet::Edges(vec![Edge::Left, Edge::Right])).len(),
        2 * n
    );
    assert_eq!(count(PinSet::Explicit(vec![[2, 3]])), vec![3 * n + 2]);
    let m = lattice::cloth_model(&ClothSpec {
        lattice: n,
        ..ClothSpec::default()
    })
    .unwrap();
    let total: f64 = m.mass.iter().sum();
    assert!((total - 0.5).abs() < 1e-14);
}

/// Notes §3(a): a hanging chain, z_N = −(N L + m g N (N+1) / (2k)).
#[test]
fn vertical_chain_matches_closed_form() {
    let (nn, m, k, l, g) = (20usize, 0.05, 50.0, 0.1, 9.81);
    let rest: Vec<[f64; 3]> = (0..=nn).map(|j| [0.0, 0.0, -(j as f64) * l]).collect();
    let springs = (0..nn)
        .map(|i| Spring {
            i,
            j: i + 1,
            rest: l,
        })
        .collect();
    let mut pinned = vec![false; nn + 1];
    pinned[0] = true;
    let model = Model::new(rest, vec![m; nn + 1], springs, &pinned, g);
    let sol = solve_model(&model, &vec![k; nn], 1e-12, None);
    let mut z = 0.0;
    for j in 1..=nn {
        // Spring j (1 = top) carries the N − j + 1 masses below it.
        z -= l + (nn - j + 1) as f64 * m * g / k;
        assert!((sol.state.x[j][2] - z).abs() < 1e-12, "node {j}");
        assert!(sol.state.x[j][0].abs() < 1e-12 && sol.state.x[j][1].abs() < 1e-12);
    }
    let z_n = -(nn as f64 * l + m * g * (nn * (nn + 1)) as f64 / (2.0 * k));
    assert!((z_n - -4.0601).abs() < 1e-12);
    assert!((sol.state.x[nn][2] - z_n).abs() < 1e-12);
}

/// Notes §3(b): the discrete elastic catenary, from a straight start with
/// every spring compressed (exercises project-on-demand).
#[test]
fn discrete_elastic_catenary_matches_independent_solution() {
    let (nn, m, k, l, d, g) = (20usize, 0.05, 200.0, 0.06, 1.0, 9.81);
    // Independent solution: bisection on the horizontal tension H.
    let v = |i: usize| ((nn as f64 - 1.0) / 2.0 - i as f64) * m * g;
    let span = |h: f64| -> f64 {
        (0..nn)
            .map(|i| {
                let t = (h * h + v(i) * v(i)).sqrt();
                (l + t / k) * h / t
            })
            .sum()
    };
    let (mut lo, mut hi) = (1e-9, 1e4);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if span(mid) < d { lo = mid } else { hi = mid }
    }
    let h = 0.5 * (lo + hi);
    let mut zs = vec![0.0];
    let mut xs = vec![0.0];
    for i in 0..nn {
        let t = (h * h + v(i) * v(i)).sqrt();
        let li = l + t / k;
        zs.push(zs[i] - li * v(i) / t);
        xs.push(xs[i] + li * h / t);
    }
    assert!(
        (zs[10] - -0.525801899426).abs() < 1e-9,
        "independent {}",
        zs[10]
    );

    let rest: Vec<[f64; 3]> = (0..=nn)
        .map(|j| [d * j as f64 / nn as f64, 0.0, 0.0])
        .collect();
    let springs = (0..nn)
        .map(|i| Spring {
            i,
            j: i + 1,
            rest: l,
        })
        .collect();
    let mut pinned = vec![false; nn + 1];
    pinned[0] = true;
    pinned[nn] = true;
    let mut mass = vec![m; nn + 1];
    mass[0] = 0.0;
    mass[nn] = 0.0;
    let model = Model::new(rest, mass, springs, &pinned, g);
    let sol = solve_model(&model, &vec![k; nn], 1e-12, None);
    assert!(sol.projected > 0, "the straight start is indefinite");
    for j in 0..=nn {
        assert!((sol.state.x[j][2] - zs[j]).abs() < 1e-10, "z at {j}");
        assert!((sol.state.x[j][0] - xs[j]).abs() < 1e-10, "x at {j}");
    }
}

/// Notes §3(c): the border pinned at s R X, no gravity: the exact
/// equilibrium is s R X everywhere, with energy Σ k/2 ((s − 1) L)².
#[test]
fn uniform_stretch_patch_test_is_exact() {
    let cloth = ClothSpec {
        gravity: 0.0,
        ..ClothSpec::default()
    };
    let mut m = lattice::cloth_model(&cloth).unwrap();
    let (s, th) = (1.1, 0.3f64);
    let map = |p: [f64; 3]| {
        [
            s * (th.cos() * p[0] - th.sin() * p[1]),
            s * (th.sin() * p[0] + th.cos() * p[1]),
            0.0,
        ]
    };
    let exact: Vec<[f64; 3]> = m.rest.iter().map(|&p| map(p)).collect();
    for p in 0..m.n_particles() {
        if m.is_pinned(p) {
            m.rest[p] = exact[p];
        }
    }
    // Uniform k: with varying k an affine map is not an equilibrium.
    let k = vec![200.0; m.springs.len()];
    let sol = solve_model(&m, &k, 1e-12, None);
    let err = sol
        .state
        .x
        .iter()
        .zip(&exact)
        .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(err < 1e-12, "max error {err}");
    let e_exact: f64 = m
        .springs
        .iter()
        .zip(&k)
        .map(|(sp, &ks)| 0.5 * ks * ((s - 1.0) * sp.rest).powi(2))
        .sum();
    assert!((sol.energy - e_exact).abs() < 1e-10 * e_exact);
}

/// Central differences of Π and ∇Π against ∇Π and the Hessian, on a
/// perturbed state with compressed springs and active contacts.
fn fd_check(input: &SimInput, kind_seed: u64) {
    let model = lattice::build_model(&input.cloth, &input.scenario).unwrap();
    let k = spring_stiffness(input).unwrap();
    let sol = newton::solve(
        &mut Workspace::new(),
        &model,
        &k,
        &newton_cfg(1e-9),
        None,
        None,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(kind_seed);
    let h = input.cloth.spacing();
    let mut s = sol.state.clone();
    for p in 0..model.n_particles() {
        if !model.is_pinned(p) {
            for a in 0..3 {
                s.x[p][a] += rng.random_range(-0.15..0.15) * h;
            }
        }
    }
    s.b[1] += 0.01;
    s.b[2] -= 0.02;
    let compressed = model
        .springs
        .iter()
        .filter(|sp| super::model::norm(super::model::sub(s.x[sp.i], s.x[sp.j])) < sp.rest)
        .count();
    assert!(compressed > 10, "only {compressed} compressed springs");
    assert!(model.contact_wrench(&s).active > 0, "no active contact");

    let n = model.ndof();
    let mut g = vec![0.0; n];
    model.gradient(&k, &s, &mut g);
    let pattern = Pattern::new(&model);
    let mut vals = vec![0.0; pattern.nnz()];
    model.hessian(&k, &s, HessianKind::Exact, &pattern, &mut vals);
    let eps = 1e-6 * h;
    // Every body DoF and a random sample of cloth DoFs.
    let mut dofs: Vec<usize> = (0..60)
        .map(|_| rng.random_range(0..model.body_base()))
        .collect();
    dofs.extend(model.body_base()..n);
    // The DoFs of particles touched by contact, where the new terms live.
    for p in 0..model.n_particles() {
        if let Some(d) = model.particle_dof(p) {
            let near = model.body.as_ref().is_some_and(|b| {
                let c: [f64; 3] = b.world(s.b, [0.0; 3]);
                (s.x[p][0] - c[0]).hypot(s.x[p][1] - c[1]) < b.length + h
            });
            if near {
                dofs.extend([d, d + 1, d + 2]);
            }
        }
    }
    for &i in &dofs {
        let mut e = vec![0.0; n];
        e[i] = eps;
        let sp = model.step(&s, &e, 1.0);
        let sm = model.step(&s, &e, -1.0);
        let fd = (model.energy(&k, &sp) - model.energy(&k, &sm)) / (2.0 * eps);
        assert!(
            (fd - g[i]).abs() <= 1e-6 * g[i].abs().max(1e-3),
            "gradient {i}: fd {fd} vs {}",
            g[i]
        );
        let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
        model.gradient(&k, &sp, &mut gp);
        model.gradient(&k, &sm, &mut gm);
        let mut col = vec![0.0; n];
        let mut unit = vec![0.0; n];
        unit[i] = 1.0;
        pattern.mul_add(&vals, &unit, &mut col);
        let scale = col.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for r in 0..n {
            let fd = (gp[r] - gm[r]) / (2.0 * eps);
            assert!(
                (fd - col[r]).abs() <= 1e-6 * scale,
                "hessian ({r}, {i}): fd {fd} vs {} (scale {scale})",
                col[r]
            );
        }
    }
}

#[test]
fn gradient_and_hessian_match_finite_differences_table() {
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = 12;
    fd_check(&input, 1);
}

#[test]
fn gradient_and_hessian_match_finite_differences_cube() {
    let mut input = SimInput::new(Scenario::cube());
    input.cloth.lattice = 12;
    fd_check(&input, 2);
}

#[test]
fn table_statics_balance_weight_and_torque() {
    let input = SimInput::new(Scenario::table());
    let r = simulate(&input).unwrap();
    let b = r.body.as_ref().unwrap();
    let mg = TableSpec::preset().mass_kg * 9.81;
    assert!(
        (b.contact_force[2] - mg).abs() < 1e-8 * mg,
        "{:?}",
        b.contact_force
    );
    // Torque about the centre of mass: the contact forces are computed
    // from each contact's geometry, independent of the pose derivatives.
    let lever = mg * 0.2;
    for a in 0..3 {
        assert!(
            b.contact_torque[a].abs() < 1e-8 * lever,
            "{:?}",
            b.contact_torque
        );
    }
    // The pins carry everything: cloth and table weight.
    let model = lattice::build_model(&input.cloth, &input.scenario).unwrap();
    let mut support = 0.0;
    for (sp, &k) in model.springs.iter().zip(&r.stiffness) {
        let d = super::model::sub(r.positions[sp.i], r.positions[sp.j]);
        let l = super::model::norm(d);
        let f = k * (l - sp.rest) / l;
        // ∂E/∂z at a pinned end = the downward pull the pin resists.
        if model.is_pinned(sp.i) {
            support += f * d[2];
        }
        if model.is_pinned(sp.j) {
            support -= f * d[2];
        }
    }
    let free_mass: f64 = (0..model.n_particles())
        .filter(|&p| !model.is_pinned(p))
        .map(|p| model.mass[p])
        .sum();
    let weight = (free_mass + TableSpec::preset().mass_kg) * 9.81;
    assert!(
        (support - weight).abs() < 1e-7 * weight,
        "{support} vs {weight}"
    );
}

#[test]
fn uniform_table_tilts_toward_its_short_legs() {
    let r = simulate(&SimInput::new(Scenario::table())).unwrap();
    let b = r.body.unwrap();
    assert!(b.tilt_deg >= 3.0, "tilt {}", b.tilt_deg);
    // Short legs are on the body's +x side: the top descends toward +x.
    assert!(b.tilt_toward[0] > 0.99, "{:?}", b.tilt_toward);
    // Corners (+,−), (+,+) lower than (−,−), (−,+).
    let h = b.corner_heights;
    assert!(h[1] < h[0] && h[2] < h[3]);
}

#[test]
fn tip_contacts_see_every_triangle_in_reach_on_fine_lattices() {
    // Spacing below half the tip radius (the table's 2 cm feet on n = 120,
    // h = 8.4 mm) or near it (the cube's 1 cm spheres on n = 150,
    // h = 6.7 mm), and the cloth drawn
    // in-plane by up to 1.5 cells: the windowed search must find exactly
    // the contacts a search over every triangle of the lattice finds.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (scenario, n) in [(Scenario::table(), 120usize), (Scenario::cube(), 150)] {
        let cloth = ClothSpec {
            lattice: n,
            ..ClothSpec::default()
        };
        let m = lattice::build_model(&cloth, &scenario).unwrap();
        let h = cloth.size_m / (n - 1) as f64;
        let body = m.body.as_ref().unwrap();
        assert!(
            body.tip_radius > 1.15 * h,
            "{}: the case is not fine",
            scenario.name()
        );
        for trial in 0..6 {
            let drift = 1.5 * h * trial as f64 / 5.0;
            let x: Vec<[f64; 3]> = (0..n * n)
                .map(|q| {
                    let (i, j) = ((q % n) as f64, (q / n) as f64);
                    [
                        i * h + drift * (rng.random::<f64>() * 2.0 - 1.0),
                        j * h + drift * (rng.random::<f64>() * 2.0 - 1.0),
                        -0.002 * rng.random::<f64>(),
                    ]
                })
                .collect();
            // The body lowered until its tips press 2–12 mm into the cloth.
            let lowest = body
                .tips
                .iter()
                .map(|&t| body.world([0.0; 3], t)[2])
                .fold(f64::INFINITY, f64::min);
            let s = State {
                x,
                b: [
                    body.tip_radius - lowest - 0.004 - 0.008 * rng.random::<f64>(),
                    0.0,
                    0.0,
                ],
            };
            let windowed = m.tip_contact_energy(&s, None);
            let every = m.tip_contact_energy(&s, Some(n as isize));
            assert!(every > 0.0, "{} trial {trial}: no contact", scenario.name());
            assert_eq!(windowed, every, "{} trial {trial}", scenario.name());
        }
    }
}

#[test]
fn fine_lattices_come_to_rest() {
    // The cube on n = 70 (h = 14.5 mm): its weight draws the cloth in
    // toward it by more than a cell, so a fixed two-cell contact window
    // around each sphere's rest-grid cell lost triangles still in reach
    // and Newton stalled at a scaled residual of 1.8. Uniform cloth: the
    // cube still tilts toward the middle, the contacts carry its weight,
    // and the rest is stable (the exact Hessian there factors).
    let mut input = SimInput::new(Scenario::cube());
    input.cloth.lattice = 70;
    let r = simulate(&input).unwrap_or_else(|e| panic!("{e}"));
    let b = r.body.as_ref().unwrap();
    assert!(b.tilt_deg >= 5.0 && b.tilt_toward[0] > 0.9, "{b:?}");
    let mg = CubeSpec::preset().mass_kg * input.cloth.gravity;
    assert!((b.contact_force[2] - mg).abs() < 1e-8 * mg, "{b:?}");
    assert_stable_rest(&mut Workspace::new(), &input, &r, "cube n = 70");
}

/// Stable: the exact Hessian at the rest `r` of `input` is positive
/// definite (it factors).
fn assert_stable_rest(ws: &mut Workspace, input: &SimInput, r: &SimResult, what: &str) {
    let model = lattice::build_model(&input.cloth, &input.scenario).unwrap();
    let k = spring_stiffness(input).unwrap();
    let mut rhs = vec![1.0; model.ndof()];
    newton::solve_exact_hessian(ws, &model, &k, &adjoint::state_of(r), &mut rhs)
        .unwrap_or_else(|e| panic!("{what}: {e}"));
}

#[test]
fn a_tolerance_below_round_off_stops_at_the_positions_resolution() {
    // tol = 1e-16 of a particle's weight is below what the residual's own
    // round-off allows (Σ of spring forces ≫ one weight): the solve must
    // stop converged at the f64 resolution of the positions, at the root
    // the ordinary tolerance finds, not report a failure.
    for scenario in [Scenario::table(), Scenario::cube()] {
        let mut input = SimInput::new(scenario);
        let normal = simulate(&input).unwrap();
        assert_eq!(normal.converged_on, Convergence::Tolerance);
        assert!(normal.residual <= input.solver.newton.tol);
        input.solver.newton.tol = 1e-16;
        let tight = simulate(&input).unwrap_or_else(|e| panic!("{}: {e}", normal.scenario));
        assert!(
            tight.residual > 1e-16,
            "the floor was reached by the residual itself"
        );
        // And the result says so: a residual above tol is never silent.
        assert_eq!(tight.converged_on, Convergence::Resolution);
        let dx = normal
            .positions
            .iter()
            .zip(&tight.positions)
            .flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs()))
            .fold(0.0f64, f64::max);
        assert!(dx < 1e-10, "{}: {dx}", normal.scenario);
        assert!(
            tight.iterations <= normal.iterations + 3,
            "{}",
            normal.scenario
        );
    }
}

#[test]
fn uniform_cube_near_the_edge_tilts_toward_the_middle() {
    let r = simulate(&SimInput::new(Scenario::cube())).unwrap();
    let b = r.body.unwrap();
    assert!(b.tilt_deg >= 5.0, "tilt {}", b.tilt_deg);
    // Placed near x = 0: the cloth sags toward the middle (+x).
    assert!(b.tilt_toward[0] > 0.99, "{:?}", b.tilt_toward);
    let mg = CubeSpec::preset().mass_kg * 9.81;
    assert!((b.contact_force[2] - mg).abs() < 1e-8 * mg);
}

#[test]
fn last_newton_iterations_converge_quadratically() {
    for sc in [Scenario::Cloth, Scenario::table(), Scenario::cube()] {
        let r = simulate(&SimInput::new(sc)).unwrap();
        let h = &r.residual_history;
        let n = h.len();
        assert!(n >= 3);
        // The last steps: r_{k+1} ≤ C r_k² once r_k < 1, down to the
        // round-off floor of the scaled residual: positions carry
        // ε·|x| ≈ 2.2e-16 m of round-off, times the ≈ 8 · 500 N/m of
        // springs at a particle, over its weight 5.45e-3 N: ≈ 1.6e-10.
        let mut checked = 0;
        for w in h[n - 4..].windows(2) {
            if w[0] < 1.0 {
                checked += 1;
                assert!(w[1] <= 10.0 * w[0] * w[0] + 5e-10, "{}: {h:?}", r.scenario);
            }
        }
        assert!(checked >= 2, "{}: {h:?}", r.scenario);
    }
}

#[test]
fn newton_agrees_with_time_stepping_on_the_table() {
    // Stepping's rest test (mean speed < ε and residual ≤ 1e-6 of the
    // weights) leaves the table a few tenths of a degree short on this
    // lattice (0.24° measured): its tilt mode is soft and explicit damped
    // dynamics crawl along it (Newton, restarted there, needs ~40 more
    // iterations). So the agreement is checked the way the two methods can
    // be compared: (1) both land in the same basin: Newton restarted from
    // stepping's rest state converges to the equilibrium Newton finds from
    // the flat start (or its mirror image); (2) stepping's state is within
    // its tolerance's reach of it: no particle further than 5 mm, tilt
    // within 0.5°, energy within 1 %.
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = 16;
    let model = lattice::build_model(&input.cloth, &input.scenario).unwrap();
    let k = spring_stiffness(&input).unwrap();
    let mut ws = Workspace::new();
    let newton = newton::solve(&mut ws, &model, &k, &input.solver.newton, None, None).unwrap();
    let mut cfg = input.solver.stepping.clone();
    cfg.tol = 1e-6;
    // Heavier damping than the thesis-like default (2 s⁻¹) reaches rest in
    // fewer steps; the rest state does not depend on it.
    cfg.damping = 10.0;
    let stepping = stepping::run(&model, &k, &cfg, None).unwrap();
    assert_eq!(stepping.solver, SolverKind::Stepping);
    assert!(stepping.iterations > 1000);
    assert!(stepping.residual <= 1e-6);
    let restarted = newton::solve(
        &mut ws,
        &model,
        &k,
        &input.solver.newton,
        Some(stepping.state.clone()),
        None,
    )
    .unwrap();
    let max_dx = |a: &State, b: &State| {
        a.x.iter()
            .zip(&b.x)
            .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max)
    };
    let tilt = |s: &newton::Solution| {
        make_result(&model, &k, &input.scenario, s)
            .body
            .unwrap()
            .tilt_deg
    };
    // The table and the lattice are symmetric under y → side − y, but an
    // equilibrium of the sagging sheet need not be: it may come as a mirror
    // pair of equal energy and tilt, and either method may land on either.
    let g = model.grid.as_ref().unwrap();
    let side = (g.n - 1) as f64 * g.h;
    let mirrored = State {
        x: (0..g.n * g.n)
            .map(|q| {
                let (i, j) = (q % g.n, q / g.n);
                let p = newton.state.x[(g.n - 1 - j) * g.n + i];
                [p[0], side - p[1], p[2]]
            })
            .collect(),
        b: newton.state.b,
    };
    let max_dx = |a: &State| max_dx(&newton.state, a).min(max_dx(&mirrored, a));
    let same = max_dx(&restarted.state);
    assert!(same < 1e-6, "two Newton equilibria {same} m apart");
    assert!((tilt(&newton) - tilt(&restarted)).abs() < 1e-4);
    let gap = max_dx(&stepping.state);
    assert!(
        gap < 5e-3,
        "stepping rests {gap} m from Newton's equilibrium"
    );
    assert!(
        (tilt(&newton) - tilt(&stepping)).abs() < 0.5,
        "{} vs {}",
        tilt(&newton),
        tilt(&stepping)
    );
    assert!(
        (newton.energy - stepping.energy).abs() <= 1e-2 * newton.energy.abs(),
        "{} vs {}",
        newton.energy,
        stepping.energy
    );
}

#[test]
fn non_convergence_is_an_error_value() {
    let mut input = SimInput::new(Scenario::table());
    input.solver.newton.max_iterations = 2;
    match simulate(&input) {
        Err(SimError::NotConverged { iterations, .. }) => assert_eq!(iterations, 2),
        other => panic!("expected NotConverged, got {other:?}"),
    }
    // Told in the CLI's words (`--solver stepping`, time steps), not in
    // Rust's (`Stepping`, `max_steps`), with the way out.
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = 4;
    input.solver.kind = SolverKind::Stepping;
    input.solver.stepping.max_steps = 10;
    let e = simulate(&input).unwrap_err().to_string();
    assert!(
        e.starts_with("the stepping solver did not converge after 10 time steps"),
        "{e}"
    );
    assert!(
        e.contains("newton") && !e.contains("max_steps") && !e.contains("Stepping"),
        "{e}"
    );
}

#[test]
fn bad_input_is_a_typed_error() {
    for n in [0usize, 1, 10_000] {
        let mut input = SimInput::new(Scenario::Cloth);
        input.cloth.lattice = n;
        let e = simulate(&input).unwrap_err();
        assert!(
            matches!(
                e,
                SimError::Invalid {
                    field: "lattice",
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("300"), "{e}");
    }
    for (field, set) in [
        (
            "k_base",
            (|c: &mut ClothSpec| c.k_base = f64::NAN) as fn(&mut ClothSpec),
        ),
        ("k_base", |c: &mut ClothSpec| c.k_base = -1.0),
        ("k_base", |c: &mut ClothSpec| c.k_base = 0.0),
        ("k_map", |c: &mut ClothSpec| c.k_map = f64::INFINITY),
        ("k_base", |c: &mut ClothSpec| c.k_base = 1e308),
        ("k_map", |c: &mut ClothSpec| c.k_map = 1e12),
        ("mass_kg", |c: &mut ClothSpec| c.mass_kg = 0.0),
        ("size_m", |c: &mut ClothSpec| c.size_m = f64::NAN),
    ] {
        let mut input = SimInput::new(Scenario::table());
        set(&mut input.cloth);
        match simulate(&input) {
            Err(SimError::Invalid { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
    let input = SimInput::new(Scenario::Cloth);
    let mut k = spring_stiffness(&input).unwrap();
    k[5] = f64::NAN;
    let e = simulate_with_stiffness(&mut Workspace::new(), &input, &k).unwrap_err();
    assert!(
        matches!(e, SimError::Stiffness { index: 5, value } if value.is_nan()),
        "{e}"
    );
    k[5] = -3.0;
    assert!(matches!(
        simulate_with_stiffness(&mut Workspace::new(), &input, &k),
        Err(SimError::Stiffness { index: 5, .. })
    ));
    assert!(matches!(
        simulate_with_stiffness(&mut Workspace::new(), &input, &k[1..]),
        Err(SimError::StiffnessLength { .. })
    ));
    let mut input = SimInput::new(Scenario::Cloth);
    input.omega = Some(1.5);
    assert!(matches!(
        simulate(&input),
        Err(SimError::Invalid { field: "omega", .. })
    ));
    let mut input = SimInput::new(Scenario::table());
    input.cloth.size_m = 0.3;
    assert!(matches!(
        simulate(&input),
        Err(SimError::Invalid {
            field: "scenario",
            ..
        })
    ));
}

fn fabric() -> crate::maps::FabricSize {
    crate::maps::FabricSize::default()
}

/// The spring along world +x at lattice (i, j) and the one along +y.
fn spring_index(n: usize, i: usize, j: usize, horizontal: bool) -> usize {
    if horizontal {
        j * (n - 1) + i
    } else {
        n * (n - 1) + j * n + i
    }
}

#[test]
fn both_stiffness_models_make_aligned_springs_stiffer() {
    // Image axis (1, 0) = world x; image (0, 1) (down) = world −y.
    for (axis, stiff_horizontal) in [([1.0, 0.0], true), ([0.0, 1.0], false)] {
        let dir = DirectionMap::uniform(Some(axis), fabric()).unwrap();
        for model in [StiffnessModel::Default, StiffnessModel::Thesis] {
            let dens = DensityMap::uniform(0.8, fabric()).unwrap();
            let mut input = SimInput::new(Scenario::Cloth);
            input.cloth.lattice = 6;
            input.density = Some(&dens);
            input.direction = Some(&dir);
            input.omega = Some(0.2);
            input.stiffness = model;
            let k = spring_stiffness(&input).unwrap();
            let (kh, kv) = (
                k[spring_index(6, 2, 2, true)],
                k[spring_index(6, 2, 2, false)],
            );
            let c = &input.cloth;
            let expected_aligned = match model {
                // ρ [ω + (1 − ω) 2 cos²] at cos = 1, 0.
                StiffnessModel::Default => (
                    c.k_base + c.k_map * 0.8 * (0.2 + 0.8 * 2.0),
                    c.k_base + c.k_map * 0.8 * 0.2,
                ),
                // ω ρ + (1 − ω) |cos|.
                StiffnessModel::Thesis => (
                    c.k_base + c.k_map * (0.2 * 0.8 + 0.8),
                    c.k_base + c.k_map * 0.2 * 0.8,
                ),
            };
            let (aligned, across) = if stiff_horizontal { (kh, kv) } else { (kv, kh) };
            assert!(
                (aligned - expected_aligned.0).abs() < 1e-9,
                "{model:?} {aligned}"
            );
            assert!(
                (across - expected_aligned.1).abs() < 1e-9,
                "{model:?} {across}"
            );
            assert!(aligned > across);
        }
    }
    // Without stitches (ρ = 0) the thesis' formula still stiffens along n;
    // the default model does not stiffen at all.
    let dir = DirectionMap::uniform(Some([1.0, 0.0]), fabric()).unwrap();
    let zero = DensityMap::uniform(0.0, fabric()).unwrap();
    for (model, stiffer) in [
        (StiffnessModel::Thesis, true),
        (StiffnessModel::Default, false),
    ] {
        let mut input = SimInput::new(Scenario::Cloth);
        input.cloth.lattice = 5;
        input.density = Some(&zero);
        input.direction = Some(&dir);
        input.omega = Some(0.0);
        input.stiffness = model;
        let k = spring_stiffness(&input).unwrap();
        let kh = k[spring_index(5, 1, 1, true)];
        assert_eq!(kh > input.cloth.k_base, stiffer, "{model:?}");
    }
}

#[test]
fn diagonal_axis_stiffens_the_matching_shear_spring_after_the_y_flip() {
    // Image axis (1, 1)/√2 points right and DOWN: world (1, −1)/√2, the
    // direction of the cell's (i+1, j) – (i, j+1) spring.
    let d = std::f64::consts::FRAC_1_SQRT_2;
    let dir = DirectionMap::uniform(Some([d, d]), fabric()).unwrap();
    let dens = DensityMap::uniform(1.0, fabric()).unwrap();
    let mut input = SimInput::new(Scenario::Cloth);
    input.cloth.lattice = 4;
    input.density = Some(&dens);
    input.direction = Some(&dir);
    input.omega = Some(0.0);
    let k = spring_stiffness(&input).unwrap();
    let n = 4;
    let first_diag = 2 * n * (n - 1);
    // Diagonals come in pairs per cell: (i,j)-(i+1,j+1), then (i+1,j)-(i,j+1).
    let (up, down) = (k[first_diag], k[first_diag + 1]);
    let c = &input.cloth;
    assert!((down - (c.k_base + c.k_map * 2.0)).abs() < 1e-9, "{down}");
    assert!((up - c.k_base).abs() < 1e-9, "{up}");
}

#[test]
fn stiffness_samples_the_maps_at_both_ends_and_averages() {
    // Two pixels, ρ = 0 and 1, centres at x = 25 mm and 75 mm: bilinear
    // ρ(x) = clamp((x − 25)/50, 0, 1) (the maps module's convention).
    let dens = DensityMap::from_values(2, 1, vec![0.0, 1.0], fabric()).unwrap();
    let mut input = SimInput::new(Scenario::Cloth);
    input.cloth.lattice = 9;
    input.density = Some(&dens);
    let k = spring_stiffness(&input).unwrap();
    let rho = |x_frac: f64| ((x_frac * 100.0 - 25.0) / 50.0).clamp(0.0, 1.0);
    let c = &input.cloth;
    for (s, &ks) in lattice_springs(9, c.spacing()).iter().zip(&k) {
        let (xi, xj) = ((s.i % 9) as f64 / 8.0, (s.j % 9) as f64 / 8.0);
        // No direction map: isotropic (ω = 1), k_m = ρ in both models.
        let want = c.k_base + c.k_map * 0.5 * (rho(xi) + rho(xj));
        assert!((ks - want).abs() < 1e-9, "{s:?}: {ks} vs {want}");
    }
}

#[test]
fn adjoint_matches_finite_differences() {
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = 12;
    input.solver.newton.tol = 1e-11;
    let dens = DensityMap::from_values(2, 2, vec![0.2, 0.9, 0.5, 0.1], fabric()).unwrap();
    input.density = Some(&dens);
    let k = spring_stiffness(&input).unwrap();
    let mut ws = Workspace::new();
    let r = simulate_with_stiffness(&mut ws, &input, &k).unwrap();
    let b = r.body.clone().unwrap();
    // J = (h1 − h4)² + (h2 − h3)² + (thesis eq. 3.13 on heights) + z of one
    // cloth particle.
    let np = r.positions.len();
    let probe = 5 * 12 + 5;
    let j_of = |r: &SimResult| {
        let h = r.body.as_ref().unwrap().corner_heights;
        (h[0] - h[3]).powi(2) + (h[1] - h[2]).powi(2) + r.positions[probe][2]
    };
    let h = b.corner_heights;
    let mut dj = vec![0.0; 3 * np + 3];
    dj[3 * probe + 2] = 1.0;
    for (c, w) in [
        (0, 2.0 * (h[0] - h[3])),
        (3, -2.0 * (h[0] - h[3])),
        (1, 2.0 * (h[1] - h[2])),
        (2, -2.0 * (h[1] - h[2])),
    ] {
        for a in 0..3 {
            dj[3 * np + a] += w * b.corner_height_grad[c][a];
        }
    }
    let grad = adjoint_dk(&mut ws, &input, &k, &r, &dj).unwrap();
    // Springs with the largest sensitivities, and a few random ones.
    let mut order: Vec<usize> = (0..k.len()).collect();
    order.sort_by(|&a, &b| grad[b].abs().total_cmp(&grad[a].abs()));
    let mut check: Vec<usize> = order[..6].to_vec();
    check.extend([17, 101, 250]);
    let gmax = grad[order[0]].abs();
    for &s in &check {
        // 1e-3: the central difference's truncation error is ~1e-6
        // relative, while each solve's own tolerance (1e-11 of a particle's
        // weight) would swamp a smaller step on the weakly sensitive
        // springs.
        let dk = 1e-3 * k[s];
        let mut kp = k.clone();
        kp[s] += dk;
        let mut km = k.clone();
        km[s] -= dk;
        let jp = j_of(&simulate_with_stiffness(&mut ws, &input, &kp).unwrap());
        let jm = j_of(&simulate_with_stiffness(&mut ws, &input, &km).unwrap());
        let fd = (jp - jm) / (2.0 * dk);
        assert!(
            (fd - grad[s]).abs() <= 1e-5 * grad[s].abs() + 1e-7 * gmax,
            "spring {s}: adjoint {} vs fd {fd}",
            grad[s]
        );
    }
}

#[test]
fn parallel_evaluation_is_deterministic_and_matches_sequential() {
    use rayon::prelude::*;
    let maps: Vec<DensityMap> = (0..4)
        .map(|i| DensityMap::from_values(2, 1, vec![0.1 * i as f64, 0.5], fabric()).unwrap())
        .collect();
    let run = |d: &DensityMap, ws: &mut Workspace| {
        let mut input = SimInput::new(Scenario::table());
        input.cloth.lattice = 16;
        input.density = Some(d);
        simulate_with(ws, &input).unwrap()
    };
    let seq: Vec<SimResult> = {
        let mut ws = Workspace::new();
        maps.iter().map(|d| run(d, &mut ws)).collect()
    };
    let par: Vec<SimResult> = maps
        .par_iter()
        .map_init(Workspace::new, |ws, d| run(d, ws))
        .collect();
    assert_eq!(seq, par);
    // Fresh workspaces give the same bits as a reused one.
    assert_eq!(run(&maps[2], &mut Workspace::new()), seq[2]);
    // Different maps, different equilibria.
    assert_ne!(seq[0].positions, seq[3].positions);
}

#[test]
fn cancellation_stops_a_solve() {
    let flag = AtomicBool::new(true);
    let mut input = SimInput::new(Scenario::table());
    input.cancel = Some(&flag);
    assert_eq!(simulate(&input).unwrap_err(), SimError::Cancelled);
}

#[test]
fn render_draws_cloth_and_body() {
    let input = SimInput::new(Scenario::table());
    let r = simulate(&input).unwrap();
    let png = render::render_png(&input, &r, &render::RenderOptions::default()).unwrap();
    let img = image::load_from_memory(&png).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (900, 700));
    let brown = img
        .pixels()
        .filter(|p| {
            let [r, g, b] = p.0.map(i32::from);
            r > b + 40 && g > b && r > g
        })
        .count();
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(brown > 2000, "body pixels {brown}");
    assert!(non_white > 900 * 700 / 4, "drawn pixels {non_white}");
}

#[test]
fn rotation_series_matches_closed_forms_and_their_derivatives() {
    // a(s) = sin t / t and b(s) = (1 − cos t)/t² with s = t², their first
    // derivatives in closed form, the second by central differences of
    // those.
    let closed = |s: f64| {
        let t = s.sqrt();
        let (sn, cs) = t.sin_cos();
        [
            sn / t,
            (t * cs - sn) / (2.0 * t * s),
            (1.0 - cs) / s,
            (t * sn - 2.0 * (1.0 - cs)) / (2.0 * s * s),
        ]
    };
    for &s in &[1e-3, 0.01, 0.3, 1.0, 2.5, 9.0, 20.0, 49.0] {
        let (a, b) = model::rot_coeffs(s);
        let c = closed(s);
        // The closed forms cancel near s = 0: wider steps there.
        let h = if s < 1.0 { 0.1 * s } else { 1e-4 * s };
        let (cp, cm) = (closed(s + h), closed(s - h));
        for (got, v, d) in [(a, c[0], c[1]), (b, c[2], c[3])] {
            assert!((got[0] - v).abs() < 1e-13, "s = {s}: {} vs {v}", got[0]);
            assert!((got[1] - d).abs() < 1e-10, "s = {s}: d1 {} vs {d}", got[1]);
        }
        let d2 = [(cp[1] - cm[1]) / (2.0 * h), (cp[3] - cm[3]) / (2.0 * h)];
        for (got, want) in [(a[2], d2[0]), (b[2], d2[1])] {
            assert!((got - want).abs() < 1e-6, "s = {s}: d2 {got} vs {want}");
        }
    }
    // At s = 0 the series' constant terms: 1, 1/2 and their derivatives
    // −1/6, −1/24 and 2/120, 2/720.
    let (a, b) = model::rot_coeffs(0.0);
    assert_eq!(a[0], 1.0);
    assert_eq!(b[0], 0.5);
    assert!((a[1] + 1.0 / 6.0).abs() < 1e-16 && (b[1] + 1.0 / 24.0).abs() < 1e-16);
    assert!((a[2] - 2.0 / 120.0).abs() < 1e-16 && (b[2] - 2.0 / 720.0).abs() < 1e-16);
}

#[test]
fn a_body_is_placed_on_a_sagging_cloth_not_above_the_flat_sheet() {
    let input = SimInput::new(Scenario::table());
    let m = lattice::build_model(&input.cloth, &input.scenario).unwrap();
    // A cloth sagging 10 cm everywhere inside the border.
    let x: Vec<[f64; 3]> = m
        .rest
        .iter()
        .enumerate()
        .map(|(p, r)| [r[0], r[1], if m.is_pinned(p) { 0.0 } else { -0.1 }])
        .collect();
    let s = m.place_body(x);
    let body = m.body.as_ref().unwrap();
    // The lowest tip bottom rests on the sheet at −0.1 m; none is below.
    let bottoms: Vec<f64> = body
        .tips
        .iter()
        .map(|t| {
            let p: [f64; 3] = body.world(s.b, *t);
            p[2] - body.tip_radius
        })
        .collect();
    let lowest = bottoms.iter().cloned().fold(f64::INFINITY, f64::min);
    let highest = bottoms.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    // Level, the long legs touching and the short ones 3 cm above.
    assert!((lowest + 0.1).abs() < 1e-12, "lowest tip bottom {lowest}");
    assert!((highest - lowest - 0.03).abs() < 1e-12, "highest {highest}");
}

#[test]
fn the_start_shape_is_no_worse_than_flat_and_leads_to_the_same_equilibrium() {
    for pins in [
        PinSet::Border,
        PinSet::Corners,
        PinSet::Edges(vec![Edge::Left, Edge::Right]),
    ] {
        let mut input = SimInput::new(Scenario::Cloth);
        input.cloth.lattice = 12;
        input.cloth.pins = pins.clone();
        let k = spring_stiffness(&input).unwrap();
        let m = lattice::build_model(&input.cloth, &input.scenario).unwrap();
        let flat = m.initial_state();
        let shaped = State {
            x: start::cloth_shape(&m, &k),
            b: [0.0; 3],
        };
        assert!(m.energy(&k, &shaped) <= m.energy(&k, &flat), "{pins:?}");
        let from_flat = solve_model(&m, &k, 1e-10, Some(flat));
        let from_shape = solve_model(&m, &k, 1e-10, Some(shaped));
        let dx = from_flat
            .state
            .x
            .iter()
            .zip(&from_shape.state.x)
            .map(|(a, b)| super::model::norm(super::model::sub(*a, *b)))
            .fold(0.0f64, f64::max);
        assert!(dx < 1e-8, "{pins:?}: equilibria differ by {dx} m");
        assert!(
            from_shape.iterations <= from_flat.iterations,
            "{pins:?}: {} iterations from the shape, {} from flat",
            from_shape.iterations,
            from_flat.iterations
        );
    }
}

#[test]
fn dissection_order_is_halves_then_separator_then_body() {
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = 11;
    let m = lattice::build_model(&input.cloth, &input.scenario).unwrap();
    let order = m.dissection_order().unwrap();
    let nd = m.ndof();
    let mut seen = vec![false; nd];
    for &d in &order {
        assert!(!seen[d], "unknown {d} twice");
        seen[d] = true;
    }
    assert!(seen.iter().all(|&s| s), "not a permutation");
    // The body's unknowns are coupled to every particle: last.
    assert_eq!(&order[nd - 3..], &[nd - 3, nd - 2, nd - 1]);
    // Free particles are numbered in index order (3 unknowns each); where
    // does each particle's first unknown sit in the order?
    let mut place = vec![0; nd];
    for (k, &d) in order.iter().enumerate() {
        place[d] = k;
    }
    let n = 11;
    let mut next = 0;
    let (mut left, mut right, mut middle) = (Vec::new(), Vec::new(), Vec::new());
    for p in 0..n * n {
        if m.is_pinned(p) {
            continue;
        }
        let at = place[next];
        assert_eq!((place[next + 1], place[next + 2]), (at + 1, at + 2));
        next += 3;
        match (p % n).cmp(&(n / 2)) {
            std::cmp::Ordering::Less => left.push(at),
            std::cmp::Ordering::Greater => right.push(at),
            std::cmp::Ordering::Equal => middle.push(at),
        }
    }
    // Column n/2 separates the lattice (no spring crosses it): one half,
    // the other, then the separator just before the body.
    let max = |v: &[usize]| *v.iter().max().unwrap();
    let min = |v: &[usize]| *v.iter().min().unwrap();
    assert!(max(&left) < min(&right), "halves interleave");
    assert!(max(&right) < min(&middle), "separator not after the halves");
    assert_eq!(max(&middle) + 3, nd - 3);
}

#[test]
fn hessian_stored_in_elimination_order_is_the_same_matrix() {
    // The table in contact (so the body rows hold values), assembled once
    // in DoF order and once in the dissection order the solver stores.
    let mut input = SimInput::new(Scenario::table());
    input.cloth.lattice = 9;
    let m = lattice::build_model(&input.cloth, &input.scenario).unwrap();
    let k = vec![100.0; m.springs.len()];
    let mut s = m.place_body(m.initial_state().x);
    s.b[0] -= 0.004; // pressed in: contacts active
    s.b[1] = 0.03;
    let plain = Pattern::new(&m);
    let ordered = Pattern::ordered(&m, m.dissection_order());
    assert_eq!(plain.nnz(), ordered.nnz());
    let (mut v0, mut v1) = (vec![0.0; plain.nnz()], vec![0.0; ordered.nnz()]);
    m.hessian(&k, &s, HessianKind::Exact, &plain, &mut v0);
    m.hessian(&k, &s, HessianKind::Exact, &ordered, &mut v1);
    let nd = m.ndof();
    assert!(m.contact_wrench(&s).active > 0, "no active contact");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let x: Vec<f64> = (0..nd).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (mut y0, mut y1) = (vec![0.0; nd], vec![0.0; nd]);
    plain.mul_add(&v0, &x, &mut y0);
    ordered.mul_add(&v1, &x, &mut y1);
    let scale = y0.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(scale > 0.0);
    // The body rows carry contact terms, so the product must use them.
    assert!(y0[nd - 3..].iter().any(|v| v.abs() > 0.0));
    for (a, b) in y0.iter().zip(&y1) {
        assert!((a - b).abs() <= 1e-12 * scale, "{a} vs {b}");
    }
    assert_eq!(ordered.slot(nd - 1, 0), ordered.slot(0, nd - 1));
    // Storage order and back is the identity.
    let mut st = vec![0.0; nd];
    let mut back = vec![0.0; nd];
    ordered.to_storage(&x, &mut st);
    ordered.from_storage(&st, &mut back);
    assert_eq!(back, x);
    assert_ne!(st, x, "the dissection order is not the identity");
}

#[test]
fn cube_on_soft_maps_comes_to_a_stable_rest() {
    // Maps under which the cube, on cloth soft where it stands, passes
    // near saddles: balanced before it tips, or tipped straight toward the
    // middle of a map symmetric about its row and balanced against
    // tipping sideways. With projection alone, the first three ran out of
    // their 100 iterations and the last stopped on such a symmetric
    // saddle (an exact Hessian that is not positive definite).
    let example = |name: &str| crate::maps::examples::png(name, 256).unwrap();
    let limits = crate::maps::DecodeLimits::default();
    let gradient = DensityMap::from_png(&example("gradient"), fabric(), &limits).unwrap();
    let circles = DensityMap::from_png(&example("circles"), fabric(), &limits).unwrap();
    let tangent = DirectionMap::from_png(&example("circles-tangent"), fabric(), &limits).unwrap();
    let cases = [
        (&gradient, None, StiffnessModel::Default),
        (&gradient, Some(&tangent), StiffnessModel::Thesis),
        (&circles, Some(&tangent), StiffnessModel::Default),
        (&circles, None, StiffnessModel::Default),
    ];
    let mut ws = Workspace::new();
    for (density, direction, stiffness) in cases {
        let mut input = SimInput::new(Scenario::cube());
        input.density = Some(density);
        input.direction = direction;
        input.stiffness = stiffness;
        let what = format!("direction {} {stiffness:?}", direction.is_some());
        let r = simulate_with(&mut ws, &input).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert!(r.residual <= input.solver.newton.tol, "{what}");
        let b = r.body.as_ref().unwrap();
        // The soft side gives way: the cube tips further than on uniform
        // cloth's 5° bound, toward the middle.
        assert!(b.tilt_deg >= 5.0 && b.tilt_toward[0] > 0.9, "{what}: {b:?}");
        // Statics: the contacts carry the weight. (Not a zero torque: the
        // held yaw takes a torque about z, and with the top tilted the
        // pose's rotation DoFs mix it into x and y.)
        let mg = CubeSpec::preset().mass_kg * input.cloth.gravity;
        assert!((b.contact_force[2] - mg).abs() < 1e-8 * mg, "{what}");
        assert_stable_rest(&mut ws, &input, &r, &what);
    }
    // The physical path to rest, the time-stepping reference
    // (`simulate --scenario cube --density gradient.png --solver
    // stepping`: 264 122 steps, 194 s), brings the first case to a tilt of
    // 15.2720°, off the symmetric plane (toward (0.994, 0.109)): the same
    // rest.
    let mut input = SimInput::new(Scenario::cube());
    input.density = Some(&gradient);
    let r = simulate_with(&mut ws, &input).unwrap();
    let b = r.body.as_ref().unwrap();
    assert!((b.tilt_deg - 15.2720).abs() < 0.01, "{b:?}");
    assert!(b.tilt_toward[1].abs() > 0.05, "{b:?}");
    // The map, the lattice, the pins and the cube's place (y = 0.5) are
    // mirror-symmetric about the cube's row, so the start and every Newton
    // step stay on that plane up to round-off: a rest off it can only be
    // reached by stepping off a symmetric saddle, and result.json says so.
    assert!(r.saddles_left >= 1, "saddles left: {}", r.saddles_left);
}

#[test]
fn cloth_height_under_interpolates_the_deformed_sheet() {
    // A 4 × 4 sheet, sheared in-plane and lifted onto the plane
    // z = 0.1 + 0.2x − 0.3y: every triangle lies in that plane, so the
    // height under any point of the sheet is the plane's.
    let n = 4;
    let plane = |x: f64, y: f64| 0.1 + 0.2 * x - 0.3 * y;
    let x: Vec<[f64; 3]> = (0..n * n)
        .map(|k| {
            let (i, j) = ((k % n) as f64 / 3.0, (k / n) as f64 / 3.0);
            let (px, py) = (i + 0.2 * j, j);
            [px, py, plane(px, py)]
        })
        .collect();
    for p in [[0.5, 0.5], [0.21, 0.9], [1.1, 0.95], [0.01, 0.0]] {
        let z = cloth_height_under(n, &x, p).unwrap();
        assert!((z - plane(p[0], p[1])).abs() < 1e-12, "{p:?}: {z}");
    }
    // Off the sheared sheet (left of its slanted edge, or beyond it).
    assert_eq!(cloth_height_under(n, &x, [0.05, 0.9]), None);
    assert_eq!(cloth_height_under(n, &x, [2.0, 0.5]), None);
}

#[test]
fn a_table_through_soft_cloth_is_an_error_not_a_rest() {
    // On k_b = 3 N/m Newton's path used to end with the table upside down
    // under the sheet (tilt ≈ 120°, its centre ≈ 0.16 m below the cloth;
    // the time-stepping reference rests at ≈ 14° in a bag of cloth).
    let mut input = SimInput::new(Scenario::table());
    input.cloth.k_base = 3.0;
    match simulate(&input) {
        Err(SimError::ThroughCloth { depth_m, .. }) => assert!(depth_m > 0.0, "{depth_m}"),
        Ok(r) => {
            // A rest Newton finds must be above the sheet.
            let b = r.body.unwrap();
            let z = cloth_height_under(r.lattice, &r.positions, [b.center[0], b.center[1]]);
            assert!(z.is_none_or(|z| b.center[2] >= z), "{b:?} under {z:?}");
            assert!(b.tilt_deg < 90.0, "{b:?}");
        }
        Err(e) => panic!("{e}"),
    }
    // Every rest the default cloth reaches is above it.
    let r = simulate(&SimInput::new(Scenario::table())).unwrap();
    let b = r.body.unwrap();
    let z = cloth_height_under(r.lattice, &r.positions, [b.center[0], b.center[1]]).unwrap();
    assert!(b.center[2] > z + 0.05, "{} over {z}", b.center[2]);
}
