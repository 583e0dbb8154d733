//! Static equilibrium by Newton's method on the total potential (notes §1).
//!
//! Each iteration factors the exact Hessian plus μM (M the lumped mass
//! matrix; μM is one implicit-Euler step of pseudo-time h = 1/√μ, which
//! makes the flat start's zero out-of-plane stiffness invertible). Only when
//! that Cholesky fails are the compressed springs' blocks clamped and the
//! contact taken by Gauss–Newton ("project on demand": always projecting
//! makes convergence linear on a sagging sheet). μ starts at μ₀, drops ×0.1
//! after each full step (to exactly 0 below 1e-8, so the last iterations are
//! pure Newton and converge quadratically) and grows ×10 after a shortened
//! one. The step is Armijo-backtracked on Π, with the round-off guard: a full
//! step whose energy change is below round-off (|ΔΠ| ≤ 1e-13 |Π|) is
//! accepted, since near the solution plain Armijo rejects good steps; and
//! when even the predicted decrease is below that level, a full step that
//! lowers the residual is.
//!
//! The sparse Cholesky is faer's, with the symbolic factorisation (nested
//! dissection on a lattice, AMD otherwise; elimination tree) computed once
//! per sparsity pattern and kept in a [`Workspace`]. Not here: the model's
//! energy (`model`), the time-stepping reference (`stepping`).

use std::sync::atomic::{AtomicBool, Ordering};

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::mat::MatMut;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, Par, Side};

use super::model::{HessianKind, Model, Pattern, State};
use super::start;
use super::{NewtonConfig, SimError, SolverKind};

/// Reusable per-thread buffers: the Hessian pattern, its symbolic
/// factorisation and value arrays. Reusing one across solves of the same
/// lattice and scenario skips the symbolic analysis; any other model simply
/// rebuilds it. Not shared between threads (give each rayon worker its own,
/// e.g. with `map_init`).
#[derive(Default)]
pub struct Workspace {
    cache: Option<Cached>,
    /// For settling the body on the frozen start shape (module `start`).
    body: Option<Box<Workspace>>,
    cloth: Option<Box<Workspace>>,
}

struct Cached {
    key: PatternKey,
    pattern: Pattern,
    /// The pattern as faer's structure, validated once here (re-checking
    /// its row indices on every factorisation cost ~1 % of a solve).
    sym: SymbolicSparseColMat<usize>,
    symbolic: SymbolicCholesky<usize>,
    diag: Vec<usize>,
    vals: Vec<f64>,
    /// The factor's values, reused between iterations and solves.
    l_values: Vec<f64>,
    /// A right-hand side in the pattern's storage order.
    rhs: Vec<f64>,
    /// Scratch of the numeric factorisation and of the triangular solves,
    /// allocated once: with a population evaluated in parallel the solver
    /// must not allocate per iteration.
    scratch: MemBuffer,
}

#[derive(PartialEq)]
struct PatternKey {
    ndof: usize,
    pinned: Vec<bool>,
    springs: Vec<(usize, usize)>,
    body: bool,
}

impl PatternKey {
    fn of(m: &Model) -> PatternKey {
        PatternKey {
            ndof: m.ndof(),
            pinned: (0..m.n_particles()).map(|p| m.is_pinned(p)).collect(),
            springs: m.springs.iter().map(|s| (s.i, s.j)).collect(),
            body: m.body.is_some(),
        }
    }
}

impl Workspace {
    pub fn new() -> Workspace {
        Workspace::default()
    }

    fn prepare(&mut self, m: &Model) -> Result<&mut Cached, SimError> {
        let key = PatternKey::of(m);
        if self.cache.as_ref().is_none_or(|c| c.key != key) {
            // A lattice is ordered by nested dissection (on the table's
            // 30 × 30 lattice a factorisation costs ≈ 14 % less than in
            // AMD's order, BENCHMARKS.md), and the pattern is stored in
            // that order so that faer factors it as it is; anything else
            // is left to AMD.
            let order = m.dissection_order();
            let ordering = if order.is_some() {
                SymmetricOrdering::Identity
            } else {
                SymmetricOrdering::Amd
            };
            let pattern = Pattern::ordered(m, order);
            let n = pattern.n;
            // faer's symbolic analysis reads the upper triangle (the other
            // orderings permute into it first); the numeric factorisation
            // takes the lower one as stored.
            let (up_ptr, up_idx) = transpose(n, &pattern.col_ptr, &pattern.row_idx);
            let sym = SymbolicSparseColMatRef::new_checked(n, n, &up_ptr, None, &up_idx);
            // Supernodal always: the lattice's 3 × 3 blocks and the body's
            // dense rows make supernodes wide enough that dense kernels beat
            // the simplicial column loop faer's heuristic picks here.
            let params = CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            };
            let symbolic = factorize_symbolic_cholesky(sym, Side::Upper, ordering, params)
                .map_err(|e| SimError::Factorization(format!("symbolic analysis: {e:?}")))?;
            let owned = SymbolicSparseColMat::new_checked(
                n,
                n,
                pattern.col_ptr.clone(),
                None,
                pattern.row_idx.clone(),
            );
            let diag = (0..n).map(|i| pattern.slot(i, i)).collect();
            let vals = vec![0.0; pattern.nnz()];
            let l_values = vec![0.0; symbolic.len_val()];
            let rhs = vec![0.0; n];
            let req = StackReq::any_of(&[
                symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
                symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
            ]);
            let scratch = MemBuffer::try_new(req)
                .map_err(|e| SimError::Factorization(format!("scratch allocation: {e:?}")))?;
            self.cache = Some(Cached {
                key,
                pattern,
                sym: owned,
                symbolic,
                diag,
                vals,
                l_values,
                rhs,
                scratch,
            });
        }
        Ok(self.cache.as_mut().expect("cache filled above"))
    }
}

/// The transpose of an n × n CSC pattern, rows sorted.
fn transpose(n: usize, col_ptr: &[usize], row_idx: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let mut ptr = vec![0; n + 1];
    for &r in row_idx {
        ptr[r + 1] += 1;
    }
    for c in 0..n {
        ptr[c + 1] += ptr[c];
    }
    let mut fill = ptr.clone();
    let mut idx = vec![0; row_idx.len()];
    for c in 0..n {
        for &r in &row_idx[col_ptr[c]..col_ptr[c + 1]] {
            idx[fill[r]] = c;
            fill[r] += 1;
        }
    }
    (ptr, idx)
}

impl Cached {
    /// Factor the current values; false when not positive definite.
    /// Sequential on purpose: populations are parallel one level up.
    fn factor(&mut self) -> bool {
        let mat = SparseColMatRef::new(self.sym.as_ref(), &self.vals);
        self.symbolic
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                mat,
                Side::Lower,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut self.scratch),
                Default::default(),
            )
            .is_ok()
    }

    /// Solve with the last successful factorisation, in place (`rhs` by
    /// DoF).
    fn solve(&mut self, rhs: &mut [f64]) {
        let n = rhs.len();
        self.pattern.to_storage(rhs, &mut self.rhs);
        let llt = LltRef::<usize, f64>::new(&self.symbolic, &self.l_values);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut self.rhs, n, 1),
            Par::Seq,
            MemStack::new(&mut self.scratch),
        );
        self.pattern.from_storage(&self.rhs, rhs);
    }
}

/// What a converged solve returns.
#[derive(Clone, Debug)]
pub struct Solution {
    pub state: State,
    pub iterations: usize,
    /// Scaled residual (max over DoFs of |∂Π/∂q| / weight) after each
    /// iteration, starting with the initial state's.
    pub history: Vec<f64>,
    pub residual: f64,
    /// |∇Π|∞ in newtons (N·m for rotations).
    pub residual_abs: f64,
    pub energy: f64,
    /// Iterations that had to clamp the Hessian.
    pub projected: usize,
    pub solver: SolverKind,
}

/// Per-DoF force scale for the stopping test: the weights, or (without
/// gravity) the initial residual.
pub(crate) fn residual_scale(m: &Model, g0: &[f64]) -> Vec<f64> {
    let g0max = g0.iter().fold(0.0f64, |a, &v| a.max(v.abs())).max(1e-300);
    m.dof_weight()
        .into_iter()
        .map(|w| if w > 0.0 { w } else { g0max })
        .collect()
}

pub(crate) fn scaled_residual(g: &[f64], scale: &[f64]) -> f64 {
    g.iter()
        .zip(scale)
        .fold(0.0f64, |a, (&v, &s)| a.max(v.abs() / s))
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, &x| a.max(x.abs()))
}

/// Solve ∇Π = 0 from `start` (the flat cloth by default).
pub fn solve(
    ws: &mut Workspace,
    m: &Model,
    k: &[f64],
    cfg: &NewtonConfig,
    start: Option<State>,
    cancel: Option<&AtomicBool>,
) -> Result<Solution, SimError> {
    let n = m.ndof();
    let mut s = match start {
        Some(s) => s,
        None => warm_start(ws, m, k, cfg, cancel)?,
    };
    let mass = m.dof_mass();
    let mut g = vec![0.0; n];
    let mut e = m.gradient(k, &s, &mut g);
    if !e.is_finite() {
        return Err(SimError::NotConverged {
            solver: SolverKind::Newton,
            iterations: 0,
            residual: f64::INFINITY,
            tol: cfg.tol,
            reason: "the start state has non-finite energy".into(),
        });
    }
    let scale = residual_scale(m, &g);
    let mut residual = scaled_residual(&g, &scale);
    let mut history = vec![residual];
    let cache = ws.prepare(m)?;
    let mut mu = cfg.mu0;
    let mut d = vec![0.0; n];
    let mut g_trial = vec![0.0; n];
    let mut projected = 0;
    let mut it = 0;
    while residual > cfg.tol {
        if it >= cfg.max_iterations {
            return Err(SimError::NotConverged {
                solver: SolverKind::Newton,
                iterations: it,
                residual,
                tol: cfg.tol,
                reason: format!("no convergence in max_iterations = {}", cfg.max_iterations),
            });
        }
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(SimError::Cancelled);
        }
        it += 1;
        let mut kind = HessianKind::Exact;
        let mut shift = mu;

        loop {
            m.hessian(k, &s, kind, &cache.pattern, &mut cache.vals);
            if shift > 0.0 {
                for (i, &slot) in cache.diag.iter().enumerate() {
                    cache.vals[slot] += shift * mass[i];
                }
            }
            if cache.factor() {
                break;
            }
            if kind == HessianKind::Exact {
                kind = HessianKind::Projected;
                projected += 1;
            } else {
                // Projected and still singular (a flat, unloaded region at
                // μ = 0): regularise more.
                shift = (shift * 10.0).max(cfg.mu_singular);
                if shift > 1e12 {
                    return Err(SimError::Factorization(format!(
                        "the Hessian stays singular with μ = {shift:e}"
                    )));
                }
            }
        }
        for (di, gi) in d.iter_mut().zip(&g) {
            *di = -gi;
        }
        cache.solve(&mut d);
        let slope: f64 = g.iter().zip(&d).map(|(a, b)| a * b).sum();
        if !slope.is_finite() {
            return Err(SimError::NotConverged {
                solver: SolverKind::Newton,
                iterations: it,
                residual,
                tol: cfg.tol,
                reason: "the Newton step is not finite".into(),
            });
        }
        let cap = m
            .max_step()
            .map_or(1.0, |ms| (ms / m.step_size(&d)).min(1.0));
        let mut alpha = cap;
        let accepted = loop {
            let trial = m.step(&s, &d, alpha);
            let et = m.energy(k, &trial);
            let armijo = et <= e + cfg.armijo_c * alpha * slope;
            let roundoff = alpha == cap && (et - e).abs() <= cfg.roundoff_guard * e.abs();
            if et.is_finite() && (armijo || roundoff) {
                break Some((trial, None));
            }
            // A predicted decrease below the energy's round-off: Π, a sum
            // of terms much larger than itself (springs against gravity),
            // cannot rank the full step any more (the cube at residual
            // 4e-8: predicted −3e-23 J, noise ±1.5e-15 J on Π = −1.1e-2 J).
            // The residual can, so it decides.
            if alpha == cap && et.is_finite() && -slope <= cfg.roundoff_guard * e.abs() {
                let eg = m.gradient(k, &trial, &mut g_trial);
                if scaled_residual(&g_trial, &scale) < residual {
                    // Its gradient is the next iteration's: keep it.
                    break Some((trial, Some(eg)));
                }
            }
            alpha *= 0.5;
            if alpha < 1e-10 * cap {
                break None;
            }
        };
        let Some((s_new, known)) = accepted else {
            // No decrease along this step: a contact switched on or off
            // inside it (the energy is only C¹ there). Retry from the same
            // state with a stronger μM, i.e. a shorter pseudo-time step.
            mu = (mu * 100.0).max(cfg.mu_singular);
            if mu > 1e12 {
                return Err(SimError::NotConverged {
                    solver: SolverKind::Newton,
                    iterations: it,
                    residual,
                    tol: cfg.tol,
                    reason: "the line search found no decrease".into(),
                });
            }
            history.push(residual);
            continue;
        };
        if alpha == cap {
            mu *= 0.1;
            if mu < 1e-8 {
                mu = 0.0;
            }
        } else {
            mu *= 10.0;
        }
        s = s_new;
        e = match known {
            Some(eg) => {
                std::mem::swap(&mut g, &mut g_trial);
                eg
            }
            None => m.gradient(k, &s, &mut g),
        };
        residual = scaled_residual(&g, &scale);
        history.push(residual);
    }
    Ok(Solution {
        state: s,
        iterations: it,
        history,
        residual,
        residual_abs: inf_norm(&g),
        energy: e,
        projected,
        solver: SolverKind::Newton,
    })
}

/// Scaled residual to which the warm-start stages are solved: two digits
/// (1e-3 cost ≈ 7 % more factorisations over an optimizer run and 50
/// CMA-ES generations on the table took 19.7–20.1 s instead of 18.4–19.7 s,
/// BENCHMARKS.md; the coupled solve ends at the same equilibrium).
const WARM_TOL: f64 = 1e-2;

/// The start when the caller gives none (module `start`): the scaled
/// membrane shape under the loads, and with a body its pose settled on that
/// shape (a three-DoF solve against the frozen cloth), so that the coupled
/// solve begins with the body's weight already carried by its contacts.
fn warm_start(
    ws: &mut Workspace,
    m: &Model,
    k: &[f64],
    cfg: &NewtonConfig,
    cancel: Option<&AtomicBool>,
) -> Result<State, SimError> {
    if m.body.is_none() {
        let x = start::cloth_shape(m, k);
        return Ok(State { x, b: [0.0; 3] });
    }
    // A start needs no more than a few digits: the coupled solve refines
    // it (and the quadratic tail of these solves is what a tight
    // tolerance would add).
    let rough = NewtonConfig {
        tol: cfg.tol.max(WARM_TOL),
        ..cfg.clone()
    };
    let cfg = &rough;
    // The cloth under the body's weight, carried at its contact points.
    let cloth = start::loaded_cloth(m);
    let ws_cloth = ws.cloth.get_or_insert_with(Box::default);
    let s0 = State {
        x: start::cloth_shape(&cloth, k),
        b: [0.0; 3],
    };
    let x = match solve(ws_cloth, &cloth, k, cfg, Some(s0.clone()), cancel) {
        Ok(sol) => sol.state.x,
        Err(SimError::Cancelled) => return Err(SimError::Cancelled),
        // Only a start: the scaled membrane itself, unrefined, is still
        // one (never worse in energy than the flat sheet), and the
        // coupled solve decides.
        Err(_) => s0.x,
    };
    let frozen = start::frozen_cloth(m, &x);
    let placed = frozen.place_body(x);
    let ws_body = ws.body.get_or_insert_with(Box::default);
    let b = match solve(ws_body, &frozen, k, cfg, Some(placed.clone()), cancel) {
        Ok(sol) => sol.state.b,
        Err(SimError::Cancelled) => return Err(SimError::Cancelled),
        // The body found no rest on the frozen shape (it can only slide
        // off an edge): start it level on the cloth and let the coupled
        // solve settle it.
        Err(_) => placed.b,
    };
    Ok(State { x: placed.x, b })
}

/// Solve H λ = rhs with the exact Hessian at `s` (the adjoint system).
/// Errors if H is not positive definite there (not a stable equilibrium).
pub fn solve_exact_hessian(
    ws: &mut Workspace,
    m: &Model,
    k: &[f64],
    s: &State,
    rhs: &mut [f64],
) -> Result<(), SimError> {
    let cache = ws.prepare(m)?;
    m.hessian(k, s, HessianKind::Exact, &cache.pattern, &mut cache.vals);
    if !cache.factor() {
        return Err(SimError::Factorization(
            "the exact Hessian at the equilibrium is not positive definite (unstable state)".into(),
        ));
    }
    cache.solve(rhs);
    Ok(())
}
