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
//! Near a saddle (scaled residual below `SADDLE_RESIDUAL` and the exact
//! Hessian still indefinite: a body balanced before it tips) projection is
//! slow to leave it, so from then on the exact Hessian is shifted by σM
//! until it factors instead; and a full step of a modified (projected or
//! shifted) Hessian that lowered Π is tried at 2α, 4α, … while Π keeps
//! falling (`expand`).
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
use super::{Convergence, NewtonConfig, SimError, SolverKind};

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

    /// Add `delta`·M to the assembled values' diagonal (a change of the
    /// μM or σM shift without assembling again).
    fn add_shift(&mut self, delta: f64, mass: &[f64]) {
        for (i, &slot) in self.diag.iter().enumerate() {
            self.vals[slot] += delta * mass[i];
        }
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
    /// iteration (and after each step off a saddle), starting with the
    /// initial state's.
    pub history: Vec<f64>,
    pub residual: f64,
    /// |∇Π|∞ in newtons (N·m for rotations).
    pub residual_abs: f64,
    pub converged_on: Convergence,
    pub energy: f64,
    /// Iterations that had to clamp the Hessian.
    pub projected: usize,
    /// Unstable rests (saddles) the solve found and stepped off before the
    /// stable one it returns (always 0 for time stepping, which never
    /// stops on one).
    pub saddles_left: usize,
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

/// Which stationary points a solve may end on.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Rest {
    /// Only stable ones: a rest reached by a modified Hessian's step is
    /// checked and a saddle left (`negative_curvature`).
    Stable,
    /// Any: the warm-start stages, whose result is only a start for the
    /// coupled solve. (Checking them too cost 4.5 factorisations per
    /// simulation in a 50-generation table optimization, 24 208 instead
    /// of 20 624; the coupled solve's own checks cost 0.7, 538 in all.)
    Any,
}

/// Solve ∇Π = 0 from `start` (the flat cloth by default) to a stable rest.
pub fn solve(
    ws: &mut Workspace,
    m: &Model,
    k: &[f64],
    cfg: &NewtonConfig,
    start: Option<State>,
    cancel: Option<&AtomicBool>,
) -> Result<Solution, SimError> {
    solve_to(ws, m, k, cfg, start, cancel, Rest::Stable)
}

fn solve_to(
    ws: &mut Workspace,
    m: &Model,
    k: &[f64],
    cfg: &NewtonConfig,
    start: Option<State>,
    cancel: Option<&AtomicBool>,
    rest: Rest,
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
    // Saddle mode (see `SADDLE_RESIDUAL`) and its last working shift σ,
    // from which the next iteration's search starts (σ/10, ×10 steps).
    let mut saddle_mode = false;
    let mut sigma = 0.0f64;
    // Whether the last factorisation was of a modified Hessian (then the
    // rest it found may be a saddle, and is checked: one more
    // factorisation); `escapes` counts the saddles left so far.
    let mut last_modified = true;
    let mut escapes = 0;
    // Whether the last step reached the positions' resolution (see
    // `NewtonConfig::tol`): converged whatever the residual's round-off.
    let mut at_floor = false;
    loop {
        if residual <= cfg.tol || at_floor {
            if !last_modified || rest == Rest::Any {
                break;
            }
            let v = match negative_curvature(cache, m, k, &s, &mass, sigma.max(cfg.mu_singular)) {
                Curvature::Positive | Curvature::Unknown => break,
                Curvature::Negative(v) if escapes < MAX_ESCAPES => v,
                Curvature::Negative(_) => {
                    return Err(SimError::NotConverged {
                        solver: SolverKind::Newton,
                        iterations: it,
                        residual,
                        tol: cfg.tol,
                        reason: format!(
                            "every rest found was unstable (a saddle), {MAX_ESCAPES} left"
                        ),
                    });
                }
            };
            let Some(s_new) = descend_from_saddle(m, k, &s, e, &g, v) else {
                // No lower energy along the negative curvature: it is
                // round-off flat, the rest marginally stable.
                break;
            };
            escapes += 1;
            saddle_mode = true;
            at_floor = false;
            s = s_new;
            e = m.gradient(k, &s, &mut g);
            residual = scaled_residual(&g, &scale);
            history.push(residual);
        }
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

        // The Hessian is assembled once per kind; shifts only add to its
        // diagonal (the factorisation leaves `vals` untouched).
        let mut assembled = false;
        let mut applied = 0.0;
        loop {
            if !assembled {
                m.hessian(k, &s, kind, &cache.pattern, &mut cache.vals);
                assembled = true;
                applied = 0.0;
            }
            if shift != applied {
                cache.add_shift(shift - applied, &mass);
                applied = shift;
            }
            if cache.factor() {
                if kind == HessianKind::Exact && saddle_mode {
                    sigma = shift;
                }
                break;
            }
            if kind == HessianKind::Exact && residual < SADDLE_RESIDUAL {
                saddle_mode = true;
            }
            if kind == HessianKind::Exact && saddle_mode && shift < MAX_SADDLE_SHIFT {
                shift = (shift * 10.0).max((0.1 * sigma).max(cfg.mu_singular));
                continue;
            }
            if kind == HessianKind::Exact {
                kind = HessianKind::Projected;
                projected += 1;
                assembled = false;
                shift = mu;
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
        // A factorisation of H + shift·M with shift ≤ μ_singular (1e-2 s⁻²:
        // a minute-long period) certifies the curvature as far as it
        // matters.
        last_modified = kind == HessianKind::Projected || shift > cfg.mu_singular;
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
                // Only a modified Hessian's step may be too short.
                let modified = kind == HessianKind::Projected || shift > mu;
                if modified && alpha == cap && armijo && !roundoff {
                    break Some((expand(m, k, &s, &d, trial, et, cap), None));
                }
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
        at_floor = alpha == 1.0
            && !last_modified
            && alpha * m.step_size(&d) <= ROUNDOFF_STEP_ULPS * f64::EPSILON * coordinate_scale(&s);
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
        // The loop ends converged only on the tolerance or the floor.
        converged_on: if residual <= cfg.tol {
            Convergence::Tolerance
        } else {
            Convergence::Resolution
        },
        energy: e,
        projected,
        saddles_left: escapes,
        solver: SolverKind::Newton,
    })
}

/// A full exact-Hessian step no larger than this many ulp of the state's
/// largest coordinate ends the solve (`NewtonConfig::tol`). Measured on the
/// table at n = 120: the steps went 2e-7, 2e-10, 2e-15, then 1e-16 m
/// back and forth at a residual of 1–5e-9 for 50 iterations; 64 ulp of a
/// 1 m cloth is 1.4e-14 m.
const ROUNDOFF_STEP_ULPS: f64 = 64.0;

/// The largest absolute coordinate of a state (m; the body's height
/// included), the scale its round-off is relative to.
fn coordinate_scale(s: &State) -> f64 {
    s.x.iter()
        .flatten()
        .chain(&s.b[..1])
        .fold(0.0f64, |a, v| a.max(v.abs()))
}

/// Below this scaled residual an exact Hessian that is not positive
/// definite is shifted, H + σM with the smallest σ ∈ {σ_prev/10 · 10^j}
/// that factors, instead of projected — and stays so for the rest of the
/// solve (saddle mode).
///
/// Why: a small residual with an indefinite Hessian means a saddle is
/// near (the cube balanced on the rim of a soft dip before it tips). The
/// projected Hessian replaces the way down by positive curvature, so its
/// steps first converge *to* the saddle and then leave it by a factor
/// 1 + |λ|/λ_p per iteration: 1.35 on the cube on the gradient map, 1.016
/// on circles with circles-tangent, where Newton needed 897 iterations and
/// under the thesis model did not converge in 1 000. The shifted exact
/// Hessian keeps that curvature's sign information (the step along it
/// grows by σ/(σ − |λ|)) and converged there in 43 and 21 iterations.
/// A sweep of 192 cases (8 densities, 6 directions, both stiffness
/// models, table and cube) had no failure, where projection alone failed
/// twice within 300 iterations; the table's 16 are unchanged. Staying in
/// the mode matters: switching back to projection once the residual grew again
/// brought the slow crawl back (60 instead of 43). Far from equilibrium
/// projection stays the better choice (always shifting: the table 21
/// iterations instead of 16).
const SADDLE_RESIDUAL: f64 = 1e-2;

/// Largest σ (s⁻², mass-scaled like μ) tried before projecting after all:
/// far above every spring's k/m, so a Hessian still indefinite there has
/// curvature no shift of sensible size fixes.
const MAX_SADDLE_SHIFT: f64 = 1e8;

/// Longest expansion of a modified step, in doublings of the full step.
const MAX_EXPANSIONS: u32 = 10;

/// A full step of a *modified* Hessian (projected, or shifted in saddle
/// mode) that lowered the energy, pushed further (2α, 4α, … while Π keeps
/// falling, within the model's step cap).
///
/// Why: both modifications make the way down off a saddle look stiffer
/// than it is, so their full step is often too short along it, and Π
/// keeps falling for several step lengths; each doubling costs one
/// energy. Measured: with projection alone, the cube on gradient with
/// circles-tangent went from 129 to 65 iterations, on circles with
/// circles-tangent from 897 to 554; with the saddle shift, expanding its
/// steps too took the 192-case sweep from 3 800 to 3 736 iterations (the
/// first of those cases 68 → 42). An exact-Hessian step is never
/// expanded: its length is right, and the quadratic tail must not be
/// disturbed.
fn expand(
    m: &Model,
    k: &[f64],
    s: &State,
    d: &[f64],
    mut best: State,
    mut e_best: f64,
    cap: f64,
) -> State {
    let limit = m.max_step().map_or(f64::INFINITY, |ms| ms / m.step_size(d));
    let mut alpha = cap;
    for _ in 0..MAX_EXPANSIONS {
        alpha *= 2.0;
        if alpha > limit {
            break;
        }
        let trial = m.step(s, d, alpha);
        let et = m.energy(k, &trial);
        if et.is_nan() || et >= e_best {
            break;
        }
        best = trial;
        e_best = et;
    }
    best
}

/// Saddles left per solve before a rest that is still unstable is an
/// error.
const MAX_ESCAPES: usize = 3;

/// Inverse iterations for the direction of negative curvature.
const INVERSE_ITERATIONS: usize = 60;

/// What the exact Hessian at a stationary point says about it.
enum Curvature {
    /// Positive definite: a stable rest.
    Positive,
    /// A direction v (|v|_M = 1) with vᵀHv < 0: a saddle, and the way off.
    Negative(Vec<f64>),
    /// Not positive definite, yet no shift up to `MAX_SADDLE_SHIFT` makes
    /// it so or inverse iteration finds no negative Rayleigh quotient:
    /// a singular, flat direction rather than a way down.
    Unknown,
}

/// Classify the stationary point `s`. Only called when the last iteration
/// factored a modified Hessian: Newton with the exact one converges only
/// to points where it is positive definite, but a projected or shifted
/// step can stop on a saddle, typically a symmetric one (a cube on a map
/// symmetric about its row tips straight toward the middle and sits
/// balanced against tipping sideways: the step never leaves the symmetric
/// subspace it started in).
///
/// The direction: inverse iteration with the shifted factorisation,
/// (H + σM) w = M v, which amplifies the eigenvector of H v = λ M v with
/// the most negative λ (the one nearest −σ) fastest.
fn negative_curvature(
    cache: &mut Cached,
    m: &Model,
    k: &[f64],
    s: &State,
    mass: &[f64],
    sigma0: f64,
) -> Curvature {
    m.hessian(k, s, HessianKind::Exact, &cache.pattern, &mut cache.vals);
    if cache.factor() {
        return Curvature::Positive;
    }
    let (mut sigma, mut applied) = (sigma0, 0.0);
    loop {
        cache.add_shift(sigma - applied, mass);
        applied = sigma;
        if cache.factor() {
            break;
        }
        sigma *= 10.0;
        if sigma > MAX_SADDLE_SHIFT {
            return Curvature::Unknown;
        }
    }
    // A fixed, deterministic start with components on every DoF (so on
    // the antisymmetric modes a symmetric state lacks).
    let n = mass.len();
    let mut v: Vec<f64> = (0..n)
        .map(|i| ((i * 7919 + 13) % 2003) as f64 / 1001.0 - 1.0)
        .collect();
    let mut hv = vec![0.0; n];
    let mut lambda = f64::INFINITY;
    for _ in 0..INVERSE_ITERATIONS {
        for (vi, mi) in v.iter_mut().zip(mass) {
            *vi *= mi;
        }
        cache.solve(&mut v);
        let norm = v
            .iter()
            .zip(mass)
            .map(|(a, mi)| a * a * mi)
            .sum::<f64>()
            .sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return Curvature::Unknown;
        }
        v.iter_mut().for_each(|a| *a /= norm);
        // Rayleigh quotient of H = (H + σM) − σM, with |v|_M = 1.
        hv.iter_mut().for_each(|a| *a = 0.0);
        cache.pattern.mul_add(&cache.vals, &v, &mut hv);
        let next = v.iter().zip(&hv).map(|(a, b)| a * b).sum::<f64>() - sigma;
        let settled = (next - lambda).abs() <= 1e-6 * next.abs();
        lambda = next;
        if lambda < 0.0 && settled {
            break;
        }
    }
    if lambda < 0.0 {
        Curvature::Negative(v)
    } else {
        Curvature::Unknown
    }
}

/// A state of lower energy than the saddle `s` along ±v (the sign that
/// does not climb the residual gradient), from a displacement of the
/// model's step cap (1 mm without a body), halving until Π falls.
fn descend_from_saddle(
    m: &Model,
    k: &[f64],
    s: &State,
    e: f64,
    g: &[f64],
    mut v: Vec<f64>,
) -> Option<State> {
    let size = m.step_size(&v);
    if size.is_nan() || size <= 0.0 {
        return None;
    }
    let slope: f64 = g.iter().zip(&v).map(|(a, b)| a * b).sum();
    let scale = m.max_step().unwrap_or(1e-3) / size * if slope > 0.0 { -1.0 } else { 1.0 };
    v.iter_mut().for_each(|a| *a *= scale);
    let mut alpha = 1.0;
    for _ in 0..30 {
        let trial = m.step(s, &v, alpha);
        if m.energy(k, &trial) < e {
            return Some(trial);
        }
        alpha *= 0.5;
    }
    None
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
    let rough_solve = |ws: &mut Workspace, m: &Model, s: State| {
        solve_to(ws, m, k, &rough, Some(s), cancel, Rest::Any)
    };
    // The cloth under the body's weight, carried at its contact points.
    let cloth = start::loaded_cloth(m);
    let ws_cloth = ws.cloth.get_or_insert_with(Box::default);
    let s0 = State {
        x: start::cloth_shape(&cloth, k),
        b: [0.0; 3],
    };
    let x = match rough_solve(ws_cloth, &cloth, s0.clone()) {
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
    let b = match rough_solve(ws_body, &frozen, placed.clone()) {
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
