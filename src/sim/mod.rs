//! The cloth simulator: an n × n spring-mass lattice (thesis §3.2.1) whose
//! spring stiffness comes from the density and direction maps (§3.2.4),
//! loaded by gravity and by a rigid table or cube through penalty contact,
//! solved for its static equilibrium by Newton's method.
//!
//! The façade: build a [`SimInput`], call [`simulate`] (or [`simulate_with`]
//! and a per-thread [`Workspace`] in a loop), read the [`SimResult`]. For the
//! optimizer: [`spring_stiffness`] (maps → k per spring),
//! [`simulate_with_stiffness`] (any k) and [`adjoint_dk`] (dJ/dk for all
//! springs from one extra solve with the exact Hessian).
//!
//! Units are SI (m, kg, N, s). World frame: x right, y up along the fabric
//! (the image's y axis flipped), z up against gravity. Lattice particle
//! (i, j) has index j·n + i and rests at (i·h, j·h, 0), h = size/(n − 1).
//!
//! A simulation is a pure function of its input: no global state, no
//! clocks, no I/O, Send + Sync inputs; populations run in parallel with
//! rayon, one `Workspace` per worker. This module does not read files,
//! plan stitches or optimize; `render` draws results as PNG bytes.

// Index loops over 3-vectors and Jacobian blocks mirror the formulas they
// implement (a, b = coordinates); iterator rewrites obscure them.
#![allow(clippy::needless_range_loop)]

mod adjoint;
mod jet;
mod lattice;
pub mod model;
mod newton;
pub mod render;
mod start;
mod stepping;
mod stiffness;

#[cfg(test)]
mod tests;

use std::sync::atomic::AtomicBool;

use serde::Serialize;

use crate::maps::{DensityMap, DirectionMap};

pub use lattice::{MAX_LATTICE, lattice_springs};
pub use newton::Workspace;
pub use stepping::stable_dt;
pub use stiffness::{PointMaps, sample_point};

/// The cloth: lattice, size, mass, stiffness scale, pins.
#[derive(Clone, Debug, PartialEq)]
pub struct ClothSpec {
    /// Particles per side, n (default 30, as in the thesis; 2..=300).
    pub lattice: usize,
    /// Side of the square cloth (m, default 1.0). The maps are stretched
    /// over it whatever their own fabric size.
    pub size_m: f64,
    /// Total mass (kg, default 0.5), lumped equally on the particles.
    pub mass_kg: f64,
    /// k_b, the stiffness of every spring without embroidery (N/m,
    /// default 100).
    pub k_base: f64,
    /// Scale of the maps' dimensionless contribution k_m (N/m, default 400).
    pub k_map: f64,
    /// g (m/s², default 9.81).
    pub gravity: f64,
    /// Contact penalty κ (N/m, default 1e4: a 1 kg table sinks 0.25 mm
    /// into the cloth at each leg).
    pub contact_stiffness: f64,
    /// Which particles are fixed (default: the whole border).
    pub pins: PinSet,
}

impl Default for ClothSpec {
    fn default() -> Self {
        ClothSpec {
            lattice: 30,
            size_m: 1.0,
            mass_kg: 0.5,
            k_base: 100.0,
            k_map: 400.0,
            gravity: 9.81,
            contact_stiffness: 1e4,
            pins: PinSet::Border,
        }
    }
}

/// Lattice edges (world frame: bottom is y = 0, the image's bottom row).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Edge {
    Left,
    Right,
    Bottom,
    Top,
}

/// Pinned particles.
#[derive(Clone, Debug, PartialEq)]
pub enum PinSet {
    /// Every particle on the border (the default).
    Border,
    /// Whole edges.
    Edges(Vec<Edge>),
    /// The four corners.
    Corners,
    /// Lattice indices (i, j).
    Explicit(Vec<[usize; 2]>),
}

/// How the maps set k_m; see the `stiffness` module for the formulas.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum StiffnessModel {
    /// Physically consistent: k_m = ρ [ω + (1 − ω) 2 (u·n)²].
    #[default]
    Default,
    /// Thesis eq. 3.12 as printed: k_m = ω ρ + (1 − ω) |u·n|.
    Thesis,
}

/// A table: square top on four legs at the corners of a square, the two
/// legs on the body's +x side shorter.
#[derive(Clone, Debug, PartialEq)]
pub struct TableSpec {
    pub top_side_m: f64,
    pub top_thickness_m: f64,
    /// Distance between neighbouring legs (m).
    pub leg_spacing_m: f64,
    pub long_leg_m: f64,
    pub short_leg_m: f64,
    pub mass_kg: f64,
    /// Centre of the top in fractions of the cloth side (x, y).
    pub center: [f64; 2],
    pub yaw_deg: f64,
}

impl TableSpec {
    /// The thesis' uneven table on the middle of the cloth: 0.4 m top,
    /// legs 0.36 m apart, 0.15 m and 0.12 m long, 1 kg.
    pub fn preset() -> TableSpec {
        TableSpec {
            top_side_m: 0.4,
            top_thickness_m: 0.02,
            leg_spacing_m: 0.36,
            long_leg_m: 0.15,
            short_leg_m: 0.12,
            mass_kg: 1.0,
            center: [0.5, 0.5],
            yaw_deg: 0.0,
        }
    }
}

/// A solid cube, its bottom face sampled by `face_samples²` contact points.
#[derive(Clone, Debug, PartialEq)]
pub struct CubeSpec {
    pub side_m: f64,
    pub mass_kg: f64,
    /// Centre in fractions of the cloth side (x, y).
    pub center: [f64; 2],
    pub yaw_deg: f64,
    pub face_samples: usize,
}

impl CubeSpec {
    /// A 0.2 m, 1 kg cube near the left edge of the cloth (thesis fig. 3.23).
    pub fn preset() -> CubeSpec {
        CubeSpec {
            side_m: 0.2,
            mass_kg: 1.0,
            center: [0.16, 0.5],
            yaw_deg: 0.0,
            face_samples: 5,
        }
    }
}

/// What rests on the cloth.
#[derive(Clone, Debug, PartialEq)]
pub enum Scenario {
    /// Nothing: the cloth under its own weight.
    Cloth,
    Table(TableSpec),
    Cube(CubeSpec),
}

impl Scenario {
    pub fn table() -> Scenario {
        Scenario::Table(TableSpec::preset())
    }

    /// The smallest span of the body's contact (m): the table's leg
    /// spacing, the cube's side; None for bare cloth. A lattice whose
    /// spacing is not well below it has too few particles under the body
    /// for its rest to say much: one or two cells between the legs decide
    /// the tilt, whichever way the rounding of the contacts goes.
    pub fn contact_span_m(&self) -> Option<f64> {
        match self {
            Scenario::Cloth => None,
            Scenario::Table(t) => Some(t.leg_spacing_m),
            Scenario::Cube(c) => Some(c.side_m),
        }
    }
    pub fn cube() -> Scenario {
        Scenario::Cube(CubeSpec::preset())
    }
    pub fn name(&self) -> &'static str {
        match self {
            Scenario::Cloth => "cloth",
            Scenario::Table(_) => "table",
            Scenario::Cube(_) => "cube",
        }
    }
}

/// Which equilibrium solver.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    #[default]
    Newton,
    /// The time-stepping reference.
    Stepping,
}

impl SolverKind {
    /// As the CLI's `--solver` and the JSON name it.
    pub fn name(self) -> &'static str {
        match self {
            SolverKind::Newton => "newton",
            SolverKind::Stepping => "stepping",
        }
    }

    fn step_word(self) -> &'static str {
        match self {
            SolverKind::Newton => "iterations",
            SolverKind::Stepping => "time steps",
        }
    }
}

/// Newton's parameters (notes §1.3–1.4).
#[derive(Clone, Debug, PartialEq)]
pub struct NewtonConfig {
    /// Stop when every |∂Π/∂q| ≤ tol × its weight scale (the largest
    /// particle weight for cloth DoFs, the body's weight M g, M g ℓ for its
    /// rotations). Default 1e-9. Also stops, converged, when a full step
    /// of the exact Hessian (μ ≤ `mu_singular`) moved nothing by more than
    /// 64 ulp of the state's largest coordinate: the root is then as
    /// resolved as f64 positions allow and the residual left is the
    /// round-off of its own evaluation, which grows as the particle
    /// weights shrink with n² (≈ 2e-9 at n = 120, above the default tol).
    pub tol: f64,
    /// Iterations per stage (default 200). The notes' runs used 100; the
    /// coupled solve on the largest lattices needs more (uniform cloth:
    /// table 119 and cube 126 at n = 300, 83–95 at n = 200–250), and a
    /// cap only costs time on solves that fail anyway.
    pub max_iterations: usize,
    /// μ₀ (s⁻², default 1e4: a first pseudo-time step of 10 ms).
    pub mu0: f64,
    /// Smallest μ used when even the projected Hessian is singular.
    pub mu_singular: f64,
    pub armijo_c: f64,
    /// Accept a full step whose |ΔΠ| ≤ this × |Π| (default 1e-13).
    pub roundoff_guard: f64,
}

impl Default for NewtonConfig {
    fn default() -> Self {
        NewtonConfig {
            tol: 1e-9,
            max_iterations: 200,
            mu0: 1e4,
            mu_singular: 1e-2,
            armijo_c: 1e-4,
            roundoff_guard: 1e-13,
        }
    }
}

/// The time-stepping reference's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct SteppingConfig {
    /// Residual tolerance, scaled as Newton's (default 1e-6).
    pub tol: f64,
    /// Mean particle speed at rest (m/s, default 1e-5).
    pub speed_eps: f64,
    /// Damping γ (s⁻¹, default 2).
    pub damping: f64,
    /// Time step (s); None: `dt_safety` × the stability limit.
    pub dt: Option<f64>,
    pub dt_safety: f64,
    pub max_steps: usize,
}

impl Default for SteppingConfig {
    fn default() -> Self {
        SteppingConfig {
            tol: 1e-6,
            speed_eps: 1e-5,
            damping: 2.0,
            dt: None,
            dt_safety: 0.5,
            max_steps: 5_000_000,
        }
    }
}

/// Solver choice and parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SolverConfig {
    pub kind: SolverKind,
    pub newton: NewtonConfig,
    pub stepping: SteppingConfig,
}

/// Everything a simulation depends on.
#[derive(Clone, Debug)]
pub struct SimInput<'a> {
    pub cloth: ClothSpec,
    /// None: no embroidery density (ρ = 0 everywhere).
    pub density: Option<&'a DensityMap>,
    /// None: no preferred direction anywhere (isotropic).
    pub direction: Option<&'a DirectionMap>,
    /// ω for every point; None: the direction map's per-pixel ω (blue
    /// channel), or 1 (isotropic) without a direction map.
    pub omega: Option<f64>,
    pub stiffness: StiffnessModel,
    pub scenario: Scenario,
    pub solver: SolverConfig,
    /// Set to stop a running solve (it returns `SimError::Cancelled`).
    pub cancel: Option<&'a AtomicBool>,
}

impl<'a> SimInput<'a> {
    /// Uniform cloth (default spec), no maps, Newton.
    pub fn new(scenario: Scenario) -> SimInput<'a> {
        SimInput {
            cloth: ClothSpec::default(),
            density: None,
            direction: None,
            omega: None,
            stiffness: StiffnessModel::Default,
            scenario,
            solver: SolverConfig::default(),
            cancel: None,
        }
    }
}

/// Why a simulation has no result. Messages name the field, the limit and
/// the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("{field}: {value} is not valid; expected {expected}")]
    Invalid {
        field: &'static str,
        value: String,
        expected: String,
    },
    #[error("stiffness: {len} values given for {expected} springs")]
    StiffnessLength { len: usize, expected: usize },
    #[error("stiffness: spring {index} has k = {value}; every k must be finite and >= 0")]
    Stiffness { index: usize, value: f64 },
    #[error(
        "dj_dstate: {len} values given; expected {expected} (3 per particle, then 3 body DoFs)"
    )]
    GradientLength { len: usize, expected: usize },
    #[error(
        "the {} solver did not converge after {iterations} {}: residual {residual:e} > tolerance {tol:e} ({reason})",
        solver.name(),
        solver.step_word()
    )]
    NotConverged {
        solver: SolverKind,
        iterations: usize,
        residual: f64,
        tol: f64,
        reason: String,
    },
    #[error(
        "{solver:?} solver: the body came to rest through the cloth (its centre {depth_m:.3} m below the sheet beneath it, tilted {tilt_deg:.1}°): the cloth is too soft to carry it on this path; stiffen it (a larger k_base or k_map) or try the stepping solver"
    )]
    ThroughCloth {
        solver: SolverKind,
        depth_m: f64,
        tilt_deg: f64,
    },
    #[error("linear algebra: {0}")]
    Factorization(String),
    #[error("cancelled")]
    Cancelled,
}

/// The rigid body at equilibrium.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct BodyResult {
    /// Centre of mass (m).
    pub center: [f64; 3],
    /// Rotation matrix, rows.
    pub rotation: [[f64; 3]; 3],
    /// The solver's pose DoFs (c_z, a_x, a_y): centre height and the
    /// horizontal rotation vector.
    pub pose: [f64; 3],
    /// Angle of the table top (cube top face) from level, degrees.
    pub tilt_deg: f64,
    /// Unit horizontal direction the top descends toward (0 if level).
    pub tilt_toward: [f64; 2],
    /// Top-face corners (body frame (−,−), (+,−), (+,+), (−,+)) in the world.
    pub corners: [[f64; 3]; 4],
    pub corner_heights: [f64; 4],
    /// d corner_height / d pose, for chaining objectives into `adjoint_dk`.
    pub corner_height_grad: [[f64; 3]; 4],
    /// Total force the cloth exerts on the body through contact (N).
    pub contact_force: [f64; 3],
    /// Its torque about the centre of mass (N·m). Not zero at every rest:
    /// the in-plane position and yaw are held (the tangential null modes),
    /// so the hold's reaction about z shows up here, and on a tilted body
    /// the pose's rotation vector mixes it into x and y.
    pub contact_torque: [f64; 3],
    /// Contact points and vertices pressing at equilibrium.
    pub active_contacts: usize,
}

/// Which stopping test a converged solve met.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Convergence {
    /// The scaled residual is at most `tol` (stepping: and the particles
    /// are at rest).
    Tolerance,
    /// A full Newton step moved nothing by more than 64 ulp of the
    /// largest coordinate (`NewtonConfig::tol`): the positions are as
    /// resolved as f64 allows, and the residual left above `tol` is the
    /// round-off of its own evaluation. Met on very stiff cloth, where
    /// one ulp of position is a large force (k_b = 1e11 N/m leaves a
    /// scaled residual near 1e-2), and on fine lattices.
    Resolution,
}

/// A simulation's outcome (no clocks: the caller times it).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SimResult {
    pub scenario: &'static str,
    pub solver: SolverKind,
    pub lattice: usize,
    /// Newton iterations or time steps.
    pub iterations: usize,
    /// Final scaled residual (see `NewtonConfig::tol`).
    pub residual: f64,
    /// Final |∇Π|∞ (N, N·m).
    pub residual_abs: f64,
    /// Which test ended the solve.
    pub converged_on: Convergence,
    /// Scaled residual per iteration (every 1000 steps for stepping).
    pub residual_history: Vec<f64>,
    /// Newton iterations that fell back to the projected Hessian.
    pub projected_iterations: usize,
    /// Unstable rests (saddles, e.g. a cube tipped straight along a mirror
    /// plane of its map) found and stepped off before the stable rest
    /// returned; 0 for time stepping.
    pub saddles_left: usize,
    /// Total potential Π at equilibrium (J; springs + gravity + contact).
    pub energy: f64,
    pub body: Option<BodyResult>,
    /// Particle positions (m), index j·n + i.
    pub positions: Vec<[f64; 3]>,
    /// Spring stiffness used (N/m), in `lattice_springs` order.
    #[serde(skip)]
    pub stiffness: Vec<f64>,
}

impl SimResult {
    /// Length of the state vector `adjoint_dk` differentiates against.
    pub fn state_len(&self) -> usize {
        3 * self.positions.len() + 3
    }
}

/// Spring stiffness (N/m) from the input's maps, in `lattice_springs` order.
pub fn spring_stiffness(input: &SimInput) -> Result<Vec<f64>, SimError> {
    input.cloth.validate()?;
    if let Some(w) = input.omega
        && !(w.is_finite() && (0.0..=1.0).contains(&w))
    {
        {
            return Err(SimError::Invalid {
                field: "omega",
                value: w.to_string(),
                expected: "a number in [0, 1]".into(),
            });
        }
    }
    let c = &input.cloth;
    let n = c.lattice;
    let h = c.spacing();
    let pm: Vec<PointMaps> = (0..n * n)
        .map(|p| {
            let (x, y) = ((p % n) as f64 * h, (p / n) as f64 * h);
            sample_point(input.density, input.direction, input.omega, c.size_m, x, y)
        })
        .collect();
    let springs = lattice_springs(n, h);
    Ok(springs
        .iter()
        .map(|s| {
            let (i, j) = (s.i, s.j);
            let u = s.rest_direction(n, h);
            let km = 0.5
                * (input.stiffness.point_contribution(pm[i], u)
                    + input.stiffness.point_contribution(pm[j], u));
            c.k_base + c.k_map * km
        })
        .collect())
}

fn check_stiffness(k: &[f64], expected: usize) -> Result<(), SimError> {
    if k.len() != expected {
        return Err(SimError::StiffnessLength {
            len: k.len(),
            expected,
        });
    }
    if let Some((index, &value)) = k
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
    {
        return Err(SimError::Stiffness { index, value });
    }
    Ok(())
}

/// Simulate with a fresh workspace.
pub fn simulate(input: &SimInput) -> Result<SimResult, SimError> {
    simulate_with(&mut Workspace::new(), input)
}

/// Simulate, reusing `ws` (same lattice and scenario: no symbolic analysis).
pub fn simulate_with(ws: &mut Workspace, input: &SimInput) -> Result<SimResult, SimError> {
    let k = spring_stiffness(input)?;
    simulate_with_stiffness(ws, input, &k)
}

/// Simulate with explicit per-spring stiffness `k` (the maps in `input`
/// are ignored; `lattice_springs` order).
pub fn simulate_with_stiffness(
    ws: &mut Workspace,
    input: &SimInput,
    k: &[f64],
) -> Result<SimResult, SimError> {
    let model = lattice::build_model(&input.cloth, &input.scenario)?;
    check_stiffness(k, model.springs.len())?;
    let sol = match input.solver.kind {
        SolverKind::Newton => {
            newton::solve(ws, &model, k, &input.solver.newton, None, input.cancel)?
        }
        SolverKind::Stepping => stepping::run(&model, k, &input.solver.stepping, input.cancel)?,
    };
    let result = make_result(&model, k, &input.scenario, &sol);
    check_above_cloth(&result)?;
    Ok(result)
}

/// Refuse a rest where the body's centre of mass hangs below the cloth
/// beneath it. The cloth touches the body only at its contact points (the
/// legs' tips, the cube's faces at the vertices), so on cloth too soft to
/// carry it a solve can end with the body through the sheet: a minimum of
/// the model, and no state a real cloth reaches.
fn check_above_cloth(r: &SimResult) -> Result<(), SimError> {
    let Some(b) = &r.body else { return Ok(()) };
    let Some(z) = cloth_height_under(r.lattice, &r.positions, [b.center[0], b.center[1]]) else {
        return Ok(());
    };
    if b.center[2] < z {
        return Err(SimError::ThroughCloth {
            solver: r.solver,
            depth_m: z - b.center[2],
            tilt_deg: b.tilt_deg,
        });
    }
    Ok(())
}

/// Height of the deformed cloth under (x, y): the highest lattice
/// triangle whose horizontal projection holds the point (a folded sheet
/// has several); None where no triangle does.
fn cloth_height_under(n: usize, x: &[[f64; 3]], p: [f64; 2]) -> Option<f64> {
    if n < 2 || x.len() != n * n {
        return None;
    }
    let mut best: Option<f64> = None;
    let mut tri = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| {
        let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
        if det.abs() < f64::MIN_POSITIVE {
            return;
        }
        let u = ((p[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (p[1] - a[1])) / det;
        let v = ((b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1])) / det;
        if u >= 0.0 && v >= 0.0 && u + v <= 1.0 {
            let z = a[2] + u * (b[2] - a[2]) + v * (c[2] - a[2]);
            best = Some(best.map_or(z, |h: f64| h.max(z)));
        }
    };
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let (p00, p10) = (x[j * n + i], x[j * n + i + 1]);
            let (p01, p11) = (x[(j + 1) * n + i], x[(j + 1) * n + i + 1]);
            tri(p00, p10, p11);
            tri(p00, p11, p01);
        }
    }
    best
}

/// dJ/dk per spring at the equilibrium `result` (computed with stiffness
/// `k`), for an objective J(state) with gradient `dj_dstate` (3 per
/// particle, pinned ones ignored, then the body pose (c_z, a_x, a_y); zeros
/// without a body). One factorisation of the exact Hessian at `result`.
pub fn adjoint_dk(
    ws: &mut Workspace,
    input: &SimInput,
    k: &[f64],
    result: &SimResult,
    dj_dstate: &[f64],
) -> Result<Vec<f64>, SimError> {
    let model = lattice::build_model(&input.cloth, &input.scenario)?;
    check_stiffness(k, model.springs.len())?;
    adjoint::dk(ws, &model, k, result, dj_dstate)
}

fn make_result(
    model: &model::Model,
    k: &[f64],
    scenario: &Scenario,
    sol: &newton::Solution,
) -> SimResult {
    let body = model
        .body
        .as_ref()
        .map(|b| adjoint::body_result(model, b, &sol.state));
    SimResult {
        scenario: scenario.name(),
        solver: sol.solver,
        lattice: model.grid.as_ref().map_or(0, |g| g.n),
        iterations: sol.iterations,
        residual: sol.residual,
        residual_abs: sol.residual_abs,
        converged_on: sol.converged_on,
        residual_history: sol.history.clone(),
        projected_iterations: sol.projected,
        saddles_left: sol.saddles_left,
        energy: sol.energy,
        body,
        positions: sol.state.x.clone(),
        stiffness: k.to_vec(),
    }
}
