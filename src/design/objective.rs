//! Objectives of inverse design as data (thesis §3.2.3–3.2.5): a
//! [`DesignScenario`] says what rests on the cloth, how the cloth and its
//! map space are set up, and which weighted terms make up the objective;
//! [`DesignProblem`] turns it into a [`Problem`] for the optimizer.
//!
//! Terms (E = Σ weight · term; every weight finite and ≥ 0):
//!
//! * `table_level` — eq. 3.13 on the top face's corner heights z₁…z₄
//!   (corners (−,−), (+,−), (+,+), (−,+) in the body frame), summed over
//!   all four edges: Σ (z_a − z_b)² in m². Eq. 3.13 as printed sums two of
//!   the edges; with our labelling those two are the edges parallel to the
//!   short legs, blind to exactly the tilt the short legs cause, so we take
//!   the labelling-independent four-edge sum (zero iff the face is level).
//! * `upright` — the square of the body's angle from vertical θ (the angle
//!   of its up axis from world z), in degrees² (`"unit": "degrees"`, the
//!   default) or radians². The body's rotation is a horizontal rotation
//!   vector a, so θ = |a| exactly and θ² is smooth.
//! * `target_positions` — E_target of §3.2.3: Σ |x − x′|² (m²) over chosen
//!   cloth lattice points `{"cloth": [i, j]}` (world frame, x right, y up
//!   the fabric) or body points `{"body": [x, y, z]}` (body frame, m).
//! * `max_sag` — Σ over particles of max(0, −z − limit_m)² (m²): zero iff
//!   no particle sags more than `limit_m` below the flat cloth.
//! * `freq` — eq. 3.9 made bounded: Σ over all four channels and all
//!   (i, j) of (i + j + 1)·w_ij² (as printed, (i + j + 1)·w_ij is linear in
//!   w and unbounded below).
//! * `stitches` — eq. 3.10: Σ (w^D_ij)², the density weights only.
//!
//! A simulation that fails (no equilibrium) scores +∞: it ranks worst and
//! never produces NaN. Gradients: [`Problem::value_and_gradient`] chains
//! the adjoint dJ/dk of `sim::adjoint_dk` through the spring stiffness,
//! the bilinear map sampling, the double-angle direction encoding and the
//! DCT rendering, exactly as the simulator computes them (the direction's
//! on/off thresholds are piecewise constant, so the gradient is exact
//! wherever it exists).
//!
//! This module does not optimize, write files or plan stitches.

// Index loops over 3-vectors, pose DoFs and Jacobian rows mirror the
// formulas they implement; iterator rewrites obscure them.
#![allow(clippy::needless_range_loop)]

use super::dct::{Channel, DesignMaps, MapSpace, pixel_is_isotropic};
use super::optimize::Problem;
use crate::maps::{DirectionMap, FabricSize, bilinear};
use crate::pipeline::PlanParams;
use crate::sim::{
    self, ClothSpec, CubeSpec, Scenario, SimInput, SimResult, SolverConfig, StiffnessModel,
    TableSpec, Workspace,
};
use serde::{Deserialize, Serialize};
use std::sync::Mutex;

/// Largest lattice a design accepts (every evaluation is a full solve).
pub const MAX_DESIGN_LATTICE: usize = 100;

/// Why a scenario is unusable: the field and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ObjectiveError {
    pub field: String,
    pub message: String,
    /// The rule the value broke (`1..=16`, `>= 0, finite`), when one
    /// range says it: the service's problem carries it as `limit`.
    pub limit: Option<String>,
}

fn err(field: impl Into<String>, message: impl std::fmt::Display) -> ObjectiveError {
    let field = field.into();
    let message = crate::fields::say_once(&[&field], message);
    // "… is outside 2..=100": the range is the limit; a type error's is
    // what serde expected.
    let limit = crate::fields::range_in(&message).or_else(|| crate::fields::expected_in(&message));
    ObjectiveError {
        field,
        message,
        limit,
    }
}

fn err_limit(
    field: impl Into<String>,
    limit: &str,
    message: impl std::fmt::Display,
) -> ObjectiveError {
    ObjectiveError {
        limit: Some(limit.to_string()),
        ..err(field, message)
    }
}

/// A simulator spec's error under `prefix` (`cloth`, `scenario`): an invalid
/// field named `prefix.field`, its message without the field again.
fn sim_err(prefix: &str, e: sim::SimError) -> ObjectiveError {
    match e {
        sim::SimError::Invalid {
            field,
            value,
            expected,
        } => err_limit(
            format!("{prefix}.{field}"),
            &expected,
            format!("{value} is not valid; expected {expected}"),
        ),
        other => err(prefix, other),
    }
}

/// The table of `sim::TableSpec`, every field optional (defaults: the
/// thesis' uneven table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TableJson {
    pub top_side_m: f64,
    pub top_thickness_m: f64,
    pub leg_spacing_m: f64,
    pub long_leg_m: f64,
    pub short_leg_m: f64,
    pub mass_kg: f64,
    pub center: [f64; 2],
    pub yaw_deg: f64,
}

impl Default for TableJson {
    fn default() -> Self {
        let t = TableSpec::preset();
        TableJson {
            top_side_m: t.top_side_m,
            top_thickness_m: t.top_thickness_m,
            leg_spacing_m: t.leg_spacing_m,
            long_leg_m: t.long_leg_m,
            short_leg_m: t.short_leg_m,
            mass_kg: t.mass_kg,
            center: t.center,
            yaw_deg: t.yaw_deg,
        }
    }
}

/// The cube of `sim::CubeSpec`, every field optional (defaults: the
/// thesis' cube near the left edge).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CubeJson {
    pub side_m: f64,
    pub mass_kg: f64,
    pub center: [f64; 2],
    pub yaw_deg: f64,
    pub face_samples: usize,
}

impl Default for CubeJson {
    fn default() -> Self {
        let c = CubeSpec::preset();
        CubeJson {
            side_m: c.side_m,
            mass_kg: c.mass_kg,
            center: c.center,
            yaw_deg: c.yaw_deg,
            face_samples: c.face_samples,
        }
    }
}

/// What rests on the cloth: `{"table": {…}}` or `{"cube": {…}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum BodyJson {
    Table(TableJson),
    Cube(CubeJson),
}

impl BodyJson {
    pub fn to_scenario(&self) -> Scenario {
        match self {
            BodyJson::Table(t) => Scenario::Table(TableSpec {
                top_side_m: t.top_side_m,
                top_thickness_m: t.top_thickness_m,
                leg_spacing_m: t.leg_spacing_m,
                long_leg_m: t.long_leg_m,
                short_leg_m: t.short_leg_m,
                mass_kg: t.mass_kg,
                center: t.center,
                yaw_deg: t.yaw_deg,
            }),
            BodyJson::Cube(c) => Scenario::Cube(CubeSpec {
                side_m: c.side_m,
                mass_kg: c.mass_kg,
                center: c.center,
                yaw_deg: c.yaw_deg,
                face_samples: c.face_samples,
            }),
        }
    }

    fn yaw_deg(&self) -> f64 {
        match self {
            BodyJson::Table(t) => t.yaw_deg,
            BodyJson::Cube(c) => c.yaw_deg,
        }
    }
}

/// The cloth's physical constants (see `sim::ClothSpec`); the border is
/// pinned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClothJson {
    pub size_m: f64,
    pub mass_kg: f64,
    pub k_base: f64,
    pub k_map: f64,
    pub contact_stiffness: f64,
}

impl Default for ClothJson {
    fn default() -> Self {
        let c = ClothSpec::default();
        ClothJson {
            size_m: c.size_m,
            mass_kg: c.mass_kg,
            k_base: c.k_base,
            k_map: c.k_map,
            contact_stiffness: c.contact_stiffness,
        }
    }
}

/// Which stiffness model (see `sim::StiffnessModel`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StiffnessJson {
    #[default]
    Default,
    Thesis,
}

impl From<StiffnessJson> for StiffnessModel {
    fn from(s: StiffnessJson) -> Self {
        match s {
            StiffnessJson::Default => StiffnessModel::Default,
            StiffnessJson::Thesis => StiffnessModel::Thesis,
        }
    }
}

/// The unit of the `upright` term's angle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AngleUnit {
    #[default]
    Degrees,
    Radians,
}

/// A point with a wanted position: a cloth lattice point or a body point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetPoint {
    /// Lattice indices (i, j) of a cloth particle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cloth: Option<[usize; 2]>,
    /// A point of the body in its own frame (m, origin at the centre of mass).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body: Option<[f64; 3]>,
    /// Wanted world position (m).
    pub target: [f64; 3],
}

/// One term of the objective (see the module header for the formulas).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "term", rename_all = "snake_case", deny_unknown_fields)]
pub enum Term {
    TableLevel {
        weight: f64,
    },
    Upright {
        weight: f64,
        #[serde(default)]
        unit: AngleUnit,
    },
    TargetPositions {
        weight: f64,
        points: Vec<TargetPoint>,
    },
    MaxSag {
        weight: f64,
        limit_m: f64,
    },
    Freq {
        weight: f64,
    },
    Stitches {
        weight: f64,
    },
}

impl Term {
    pub fn name(&self) -> &'static str {
        match self {
            Term::TableLevel { .. } => "table_level",
            Term::Upright { .. } => "upright",
            Term::TargetPositions { .. } => "target_positions",
            Term::MaxSag { .. } => "max_sag",
            Term::Freq { .. } => "freq",
            Term::Stitches { .. } => "stitches",
        }
    }
    pub fn weight(&self) -> f64 {
        match self {
            Term::TableLevel { weight }
            | Term::Upright { weight, .. }
            | Term::TargetPositions { weight, .. }
            | Term::MaxSag { weight, .. }
            | Term::Freq { weight }
            | Term::Stitches { weight } => *weight,
        }
    }
    /// Regularisers act on the weights, the others on the equilibrium.
    pub fn is_regulariser(&self) -> bool {
        matches!(self, Term::Freq { .. } | Term::Stitches { .. })
    }
}

fn d_lattice() -> usize {
    30
}
fn d_k() -> usize {
    4
}
fn d_map_px() -> u32 {
    64
}
fn d_initial_density() -> f64 {
    0.5
}
fn d_initial_omega() -> f64 {
    1.0
}
fn d_plan() -> PlanParams {
    PlanParams {
        omega_from_blue: true,
        ..PlanParams::default()
    }
}

/// A design problem as data (serde JSON, unknown fields refused).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignScenario {
    /// A label for reports ("table", "cube", or the user's).
    #[serde(default)]
    pub name: String,
    /// The body on the cloth.
    pub scenario: BodyJson,
    /// Particles per side.
    #[serde(default = "d_lattice")]
    pub lattice: usize,
    #[serde(default)]
    pub stiffness: StiffnessJson,
    /// DCT basis size per map side (4k² weights).
    #[serde(default = "d_k")]
    pub k: usize,
    /// Side of the rendered maps in pixels (the simulator samples them, the
    /// PNGs are them).
    #[serde(default = "d_map_px")]
    pub map_px: u32,
    /// Fabric the maps (and the stitch plan) cover; the simulator stretches
    /// them over the cloth whatever its size.
    #[serde(default)]
    pub fabric_mm: FabricSize,
    #[serde(default)]
    pub cloth: ClothJson,
    /// ρ of the uniform start maps.
    #[serde(default = "d_initial_density")]
    pub initial_density: f64,
    /// Preferred axis of the start maps (image axes, |axis| in [0.1, 1]);
    /// none: no preferred direction. An axis with `initial_omega` near 1
    /// starts as good as isotropic yet gives the adjoint gradients a
    /// direction to turn (an isotropic start has none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_axis: Option<[f64; 2]>,
    /// ω of the start maps where they have an axis.
    #[serde(default = "d_initial_omega")]
    pub initial_omega: f64,
    pub terms: Vec<Term>,
    /// How the optimum is planned into stitches.
    #[serde(default = "d_plan")]
    pub plan: PlanParams,
}

/// The preset names.
pub const PRESETS: [&str; 2] = ["table", "cube"];

impl DesignScenario {
    /// The thesis' uneven table made level (eq. 3.13, four edges), with
    /// light regularisers.
    pub fn table() -> DesignScenario {
        DesignScenario {
            name: "table".into(),
            scenario: BodyJson::Table(TableJson::default()),
            lattice: d_lattice(),
            stiffness: StiffnessJson::Default,
            k: d_k(),
            map_px: d_map_px(),
            fabric_mm: FabricSize::default(),
            cloth: ClothJson::default(),
            initial_density: d_initial_density(),
            initial_axis: None,
            initial_omega: d_initial_omega(),
            terms: vec![
                Term::TableLevel { weight: 1e4 },
                Term::Freq { weight: 1e-4 },
                Term::Stitches { weight: 1e-4 },
            ],
            plan: d_plan(),
        }
    }

    /// The thesis' cube near the edge kept upright (angle from vertical in
    /// degrees²), light regularisers, and thread 30× stiffer than the
    /// default (`cloth.k_map` = 12000 N/m against k_b = 100 N/m).
    ///
    /// Why the stiffer thread: the cube stands 6 cm from the pinned edge,
    /// which holds its near side up; it levels only when the cloth beyond
    /// it pulls the far side up as hard, which needs a strong contrast
    /// between a soft strip at the edge and the rest. With the default
    /// range (k from 100 to 900 N/m, contrast 9) no map we found does it:
    /// adjoint L-BFGS stalled at 7.8°, hand-made step maps stay above 10°.
    /// With k_map = 12000 a hand-made step (ρ = 0 left of x = 0.1 m, 1
    /// beyond) gives 1.3°, and the optimizer goes below 0.1°.
    pub fn cube() -> DesignScenario {
        DesignScenario {
            name: "cube".into(),
            scenario: BodyJson::Cube(CubeJson::default()),
            cloth: ClothJson {
                k_map: 12_000.0,
                ..ClothJson::default()
            },
            terms: vec![
                Term::Upright {
                    weight: 1.0,
                    unit: AngleUnit::Degrees,
                },
                Term::Freq { weight: 1e-4 },
                Term::Stitches { weight: 1e-4 },
            ],
            ..DesignScenario::table()
        }
    }

    /// A preset by name.
    pub fn preset(name: &str) -> Option<DesignScenario> {
        match name {
            "table" => Some(Self::table()),
            "cube" => Some(Self::cube()),
            _ => None,
        }
    }

    /// Parse and validate a JSON object. Terms are parsed one by one so an
    /// error names `terms[i]`.
    pub fn from_value(v: serde_json::Value) -> Result<DesignScenario, ObjectiveError> {
        let mut v = v;
        let obj = v
            .as_object_mut()
            .ok_or_else(|| err("scenario", "expected a preset name or a JSON object"))?;
        let terms = obj
            .remove("terms")
            .ok_or_else(|| err("terms", "missing: give at least one term"))?;
        let terms = terms
            .as_array()
            .ok_or_else(|| err("terms", "expected an array of {\"term\": …, \"weight\": …}"))?;
        let mut parsed = Vec::with_capacity(terms.len());
        for (i, t) in terms.iter().enumerate() {
            parsed.push(
                crate::fields::from_value::<Term>(t.clone())
                    .map_err(|e| err(e.field(&format!("terms[{i}]")), e))?,
            );
        }
        obj.insert("terms".into(), serde_json::Value::Array(Vec::new()));
        // A design's plan takes ω from the maps' blue channel (`d_plan`)
        // unless the plan says where ω comes from: giving `"plan":
        // {"points": 300}` must not silently plan with ω = 0 everywhere
        // (the whole object replaced the default before).
        let mut plan_fabric = false;
        if let Some(serde_json::Value::Object(plan)) = obj.get_mut("plan") {
            if !["omega", "target_scr", "omega_from_blue"]
                .iter()
                .any(|k| plan.contains_key(*k))
            {
                plan.insert("omega_from_blue".into(), serde_json::Value::Bool(true));
            }
            plan_fabric = plan.contains_key("fabric_mm");
        }
        let mut s: DesignScenario =
            crate::fields::from_value(v).map_err(|e| err(e.path_or("scenario"), e))?;
        s.terms = parsed;
        // The maps are the design's fabric: the plan's is that one.
        if plan_fabric && s.plan.fabric_mm != s.fabric_mm {
            return Err(err(
                "plan.fabric_mm",
                format!(
                    "{} x {} mm differs from fabric_mm {} x {} mm (the design's fabric, which the plan uses); leave it out or make them agree",
                    s.plan.fabric_mm.width_mm,
                    s.plan.fabric_mm.height_mm,
                    s.fabric_mm.width_mm,
                    s.fabric_mm.height_mm
                ),
            ));
        }
        s.plan.fabric_mm = s.fabric_mm;
        s.validate()?;
        Ok(s)
    }

    /// A preset name, or a JSON object.
    pub fn load(text: &str) -> Result<DesignScenario, ObjectiveError> {
        if let Some(s) = Self::preset(text.trim()) {
            return Ok(s);
        }
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| {
            err(
                "scenario",
                format!("not a preset ({}) nor valid JSON: {e}", PRESETS.join(", ")),
            )
        })?;
        if let Ok(Some(path)) = crate::fields::first_duplicate_key(text.as_bytes()) {
            let message = crate::fields::duplicate_key_message(&path);
            return Err(err(path, message));
        }
        Self::from_value(v)
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a scenario serialises")
    }

    /// Check every field; the error names it and its limit.
    pub fn validate(&self) -> Result<(), ObjectiveError> {
        if !(2..=MAX_DESIGN_LATTICE).contains(&self.lattice) {
            return Err(err(
                "lattice",
                format!("{} is outside 2..={MAX_DESIGN_LATTICE}", self.lattice),
            ));
        }
        if !(1..=super::dct::MAX_K).contains(&self.k) {
            return Err(err(
                "k",
                format!("{} is outside 1..={}", self.k, super::dct::MAX_K),
            ));
        }
        if !(2..=super::dct::MAX_MAP_PX).contains(&self.map_px) {
            return Err(err(
                "map_px",
                format!("{} is outside 2..={}", self.map_px, super::dct::MAX_MAP_PX),
            ));
        }
        self.fabric_mm.validate().map_err(|e| err("fabric_mm", e))?;
        if !(self.initial_density.is_finite() && (0.0..=1.0).contains(&self.initial_density)) {
            return Err(err(
                "initial_density",
                format!("{} is outside [0, 1]", self.initial_density),
            ));
        }
        if !(self.initial_omega.is_finite() && (0.0..=1.0).contains(&self.initial_omega)) {
            return Err(err(
                "initial_omega",
                format!("{} is outside [0, 1]", self.initial_omega),
            ));
        }
        if let Some(a) = self.initial_axis {
            let m = (a[0] * a[0] + a[1] * a[1]).sqrt();
            if !(m.is_finite() && (0.1..=1.0).contains(&m)) {
                return Err(err(
                    "initial_axis",
                    format!("|({}, {})| = {m} is outside [0.1, 1]", a[0], a[1]),
                ));
            }
        }
        let cloth = self.cloth_spec();
        cloth.validate().map_err(|e| sim_err("cloth", e))?;
        let scenario = self.scenario.to_scenario();
        let scenario_err = |e| sim_err("scenario", e);
        match &scenario {
            Scenario::Table(t) => t.validate().map_err(scenario_err)?,
            Scenario::Cube(c) => c.validate().map_err(scenario_err)?,
            Scenario::Cloth => {}
        }
        self.check_footprint(&scenario)?;
        if self.terms.is_empty() {
            return Err(err("terms", "give at least one term"));
        }
        for (i, t) in self.terms.iter().enumerate() {
            let w = t.weight();
            if !(w.is_finite() && w >= 0.0) {
                return Err(err_limit(
                    format!("terms[{i}].weight"),
                    ">= 0, finite",
                    format!("{w} must be finite and >= 0"),
                ));
            }
            match t {
                Term::MaxSag { limit_m, .. } if !(limit_m.is_finite() && *limit_m >= 0.0) => {
                    return Err(err_limit(
                        format!("terms[{i}].limit_m"),
                        ">= 0, finite",
                        format!("{limit_m} must be finite and >= 0"),
                    ));
                }
                Term::TargetPositions { points, .. } => {
                    if points.is_empty() || points.len() > 10_000 {
                        return Err(err_limit(
                            format!("terms[{i}].points"),
                            "1..=10000 points",
                            format!("{} points; give 1..=10000", points.len()),
                        ));
                    }
                    for (j, p) in points.iter().enumerate() {
                        let f = format!("terms[{i}].points[{j}]");
                        match (&p.cloth, &p.body) {
                            (Some([a, b]), None) => {
                                if *a >= self.lattice || *b >= self.lattice {
                                    return Err(err_limit(
                                        format!("{f}.cloth"),
                                        &format!("indices below {}", self.lattice),
                                        format!(
                                            "({a}, {b}) is outside the lattice (indices below {})",
                                            self.lattice
                                        ),
                                    ));
                                }
                            }
                            (None, Some(q)) => {
                                if q.iter().any(|v| !v.is_finite() || v.abs() > 100.0) {
                                    return Err(err_limit(
                                        format!("{f}.body"),
                                        "finite, within ±100 m",
                                        "coordinates must be finite, within ±100 m",
                                    ));
                                }
                            }
                            _ => {
                                return Err(err(&f, "give exactly one of `cloth` and `body`"));
                            }
                        }
                        if p.target.iter().any(|v| !v.is_finite() || v.abs() > 100.0) {
                            return Err(err_limit(
                                format!("{f}.target"),
                                "finite, within ±100 m",
                                "coordinates must be finite, within ±100 m",
                            ));
                        }
                    }
                }
                _ => {}
            }
        }
        if !self
            .terms
            .iter()
            .any(|t| !t.is_regulariser() && t.weight() > 0.0)
        {
            return Err(err(
                "terms",
                "at least one of table_level, upright, target_positions, max_sag needs a weight > 0 (regularisers alone are minimised by no embroidery)",
            ));
        }
        let mut plan = self.plan.clone();
        plan.fabric_mm = self.fabric_mm;
        plan.validate().map_err(|e| match e {
            crate::pipeline::PlanError::Invalid { field, message } => {
                err(format!("plan.{field}"), message)
            }
            other => err("plan", other),
        })?;
        Ok(())
    }

    /// The simulator's check that every contact point stands on the cloth
    /// (`sim` does it at solve time; doing it here lets a request be
    /// refused before any work).
    fn check_footprint(&self, scenario: &Scenario) -> Result<(), ObjectiveError> {
        let size = self.cloth.size_m;
        let (center, pts): ([f64; 2], Vec<[f64; 2]>) = match scenario {
            Scenario::Table(t) => {
                let d = t.leg_spacing_m / 2.0;
                (t.center, vec![[-d, -d], [d, -d], [d, d], [-d, d]])
            }
            Scenario::Cube(c) => {
                let h = c.side_m / 2.0;
                let r = (0.05 * c.side_m).min(h / 2.0);
                let e = h - r;
                (c.center, vec![[-e, -e], [e, -e], [e, e], [-e, e]])
            }
            Scenario::Cloth => return Ok(()),
        };
        let (s, c) = self.scenario.yaw_deg().to_radians().sin_cos();
        for [x, y] in pts {
            let p = [
                center[0] * size + c * x - s * y,
                center[1] * size + s * x + c * y,
            ];
            if !(0.0..=size).contains(&p[0]) || !(0.0..=size).contains(&p[1]) {
                return Err(err(
                    "scenario.center",
                    format!(
                        "a contact point lands at ({:.3}, {:.3}) m, outside the {size} m cloth",
                        p[0], p[1]
                    ),
                ));
            }
        }
        Ok(())
    }

    pub fn cloth_spec(&self) -> ClothSpec {
        ClothSpec {
            lattice: self.lattice,
            size_m: self.cloth.size_m,
            mass_kg: self.cloth.mass_kg,
            k_base: self.cloth.k_base,
            k_map: self.cloth.k_map,
            contact_stiffness: self.cloth.contact_stiffness,
            ..ClothSpec::default()
        }
    }
}

/// One term's contribution.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TermValue {
    pub term: &'static str,
    pub weight: f64,
    /// Unweighted value.
    pub value: f64,
}

/// What one evaluation found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// The objective Σ weight · value (+∞ if the simulation failed).
    pub total: f64,
    /// E_target: the weighted sum of the non-regulariser terms.
    pub target: f64,
    pub terms: Vec<TermValue>,
    /// Body angle from level/vertical (degrees).
    pub tilt_deg: Option<f64>,
    pub corner_heights: Option<[f64; 4]>,
    /// Largest sag of the cloth below its flat rest plane (m).
    pub max_sag_m: f64,
    /// Newton iterations of the solve.
    pub iterations: usize,
}

/// A [`DesignScenario`] ready to evaluate: the map space, the simulator's
/// input and a pool of solver workspaces (one per parallel evaluation).
pub struct DesignProblem {
    pub scenario: DesignScenario,
    space: MapSpace,
    cloth: ClothSpec,
    sim_scenario: Scenario,
    /// Solver settings (tests tighten the tolerance for finite differences).
    pub solver: SolverConfig,
    pool: Mutex<Vec<Workspace>>,
}

/// Per-point map values and which pieces are active, for the gradient.
struct PointSample {
    bil: [(usize, f64); 4],
    rho: f64,
    omega: f64,
    omega_clamped: bool,
    /// Interpolated double-angle vector; `None` when isotropic (|d| < ½).
    d: Option<[f64; 2]>,
}

/// Rodrigues coefficients A(s) = sin t / t, B(s) = (1 − cos t)/t² of
/// s = t² and their s-derivatives.
fn rodrigues(s: f64) -> (f64, f64, f64, f64) {
    if s < 1e-4 {
        (
            1.0 - s / 6.0 + s * s / 120.0,
            -1.0 / 6.0 + s / 60.0,
            0.5 - s / 24.0 + s * s / 720.0,
            -1.0 / 24.0 + s / 360.0,
        )
    } else {
        let t = s.sqrt();
        let (sn, cs) = t.sin_cos();
        let a = sn / t;
        let b = (1.0 - cs) / s;
        let da = (t * cs - sn) / (2.0 * t * s);
        let db = (t * sn - 2.0 * (1.0 - cs)) / (2.0 * s * s);
        (a, da, b, db)
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// World position of body-frame point `p` at pose (c_z, a_x, a_y), and its
/// Jacobian d world / d pose (rows: world x, y, z), for a body whose centre
/// of mass stands at `center_xy` with yaw `yaw` (the simulator's
/// parametrisation: yaw, then the swing exp([a]×), a = (a_x, a_y, 0)).
pub fn body_point(
    center_xy: [f64; 2],
    yaw: f64,
    pose: [f64; 3],
    p: [f64; 3],
) -> ([f64; 3], [[f64; 3]; 3]) {
    let (sy, cy) = yaw.sin_cos();
    let q = [p[0] * cy - p[1] * sy, p[0] * sy + p[1] * cy, p[2]];
    let a = [pose[1], pose[2], 0.0];
    let s = a[0] * a[0] + a[1] * a[1];
    let (ca, dca, cb, dcb) = rodrigues(s);
    let axq = cross(a, q);
    let adq = a[0] * q[0] + a[1] * q[1];
    let aaq = [a[0] * adq - s * q[0], a[1] * adq - s * q[1], -s * q[2]];
    let world = [
        q[0] + ca * axq[0] + cb * aaq[0] + center_xy[0],
        q[1] + ca * axq[1] + cb * aaq[1] + center_xy[1],
        q[2] + ca * axq[2] + cb * aaq[2] + pose[0],
    ];
    let mut jac = [[0.0; 3]; 3];
    for c in 0..3 {
        jac[c][0] = if c == 2 { 1.0 } else { 0.0 };
    }
    for (m, e) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]].into_iter().enumerate() {
        let ds = 2.0 * a[m];
        let exq = cross(e, q);
        let dadq = q[m];
        for c in 0..3 {
            let daaq = e[c] * adq + a[c] * dadq - ds * q[c];
            jac[c][m + 1] = dca * ds * axq[c] + ca * exq[c] + dcb * ds * aaq[c] + cb * daaq;
        }
    }
    (world, jac)
}

/// The solver of every evaluation: the simulator's defaults with the
/// force residual at 1e-7 of the weights instead of 1e-9. The objective
/// reads heights and angles, which a residual of 1e-7 already fixes to
/// far below a micrometre and a thousandth of a degree; the last
/// quadratic Newton step to 1e-9 was one of the ≈ 14 iterations of every
/// simulation. Tests that difference gradients tighten it.
fn design_solver() -> SolverConfig {
    let mut s = SolverConfig::default();
    s.newton.tol = 1e-7;
    s
}

impl DesignProblem {
    pub fn new(scenario: DesignScenario) -> Result<DesignProblem, ObjectiveError> {
        scenario.validate()?;
        let space = MapSpace::new(
            scenario.k,
            scenario.map_px,
            scenario.map_px,
            scenario.fabric_mm,
        )
        .map_err(|e| err("k", e))?;
        Ok(DesignProblem {
            cloth: scenario.cloth_spec(),
            sim_scenario: scenario.scenario.to_scenario(),
            space,
            scenario,
            solver: design_solver(),
            pool: Mutex::new(Vec::new()),
        })
    }

    pub fn space(&self) -> &MapSpace {
        &self.space
    }

    /// The simulator's input for `maps`.
    pub fn sim_input<'a>(
        &self,
        density: &'a crate::maps::DensityMap,
        direction: &'a DirectionMap,
    ) -> SimInput<'a> {
        SimInput {
            cloth: self.cloth.clone(),
            density: Some(density),
            direction: Some(direction),
            omega: None,
            stiffness: self.scenario.stiffness.into(),
            scenario: self.sim_scenario.clone(),
            solver: self.solver.clone(),
            cancel: None,
        }
    }

    fn with_workspace<T>(&self, f: impl FnOnce(&mut Workspace) -> T) -> T {
        let mut ws = self
            .pool
            .lock()
            .map(|mut p| p.pop())
            .ok()
            .flatten()
            .unwrap_or_default();
        let out = f(&mut ws);
        if let Ok(mut p) = self.pool.lock() {
            p.push(ws);
        }
        out
    }

    /// Simulate given maps (for example decoded from PNGs).
    pub fn simulate_maps(
        &self,
        density: &crate::maps::DensityMap,
        direction: &DirectionMap,
    ) -> Result<SimResult, sim::SimError> {
        let input = self.sim_input(density, direction);
        self.with_workspace(|ws| sim::simulate_with(ws, &input))
    }

    /// The maps of weights `w`.
    pub fn maps(&self, w: &[f64]) -> Result<DesignMaps, ObjectiveError> {
        self.space.render(w).map_err(|e| err("weights", e))
    }

    /// Score a simulation result (with the weights for the regularisers).
    pub fn score(&self, result: &SimResult, w: &[f64]) -> Evaluation {
        let k = self.space.k();
        let kk = k * k;
        let mut terms = Vec::new();
        let (mut total, mut target) = (0.0, 0.0);
        for t in &self.scenario.terms {
            let value = match t {
                Term::TableLevel { .. } => result.body.as_ref().map_or(0.0, |b| {
                    let z = b.corner_heights;
                    (0..4).map(|c| (z[c] - z[(c + 1) % 4]).powi(2)).sum()
                }),
                Term::Upright { unit, .. } => result.body.as_ref().map_or(0.0, |b| {
                    let s = b.pose[1] * b.pose[1] + b.pose[2] * b.pose[2];
                    match unit {
                        AngleUnit::Radians => s,
                        AngleUnit::Degrees => s * (180.0 / std::f64::consts::PI).powi(2),
                    }
                }),
                Term::TargetPositions { points, .. } => points
                    .iter()
                    .map(|p| {
                        let x = self.point_position(result, p).0;
                        (0..3).map(|a| (x[a] - p.target[a]).powi(2)).sum::<f64>()
                    })
                    .sum(),
                Term::MaxSag { limit_m, .. } => result
                    .positions
                    .iter()
                    .map(|x| (-x[2] - limit_m).max(0.0).powi(2))
                    .sum(),
                Term::Freq { .. } => (0..4)
                    .map(|c| {
                        (0..kk)
                            .map(|ij| {
                                let (i, j) = (ij / k, ij % k);
                                (i + j + 1) as f64 * w[c * kk + ij].powi(2)
                            })
                            .sum::<f64>()
                    })
                    .sum(),
                Term::Stitches { .. } => w[..kk].iter().map(|v| v * v).sum(),
            };
            let weighted = t.weight() * value;
            total += weighted;
            if !t.is_regulariser() {
                target += weighted;
            }
            terms.push(TermValue {
                term: t.name(),
                weight: t.weight(),
                value,
            });
        }
        Evaluation {
            total: if total.is_nan() { f64::INFINITY } else { total },
            target,
            terms,
            tilt_deg: result.body.as_ref().map(|b| b.tilt_deg),
            corner_heights: result.body.as_ref().map(|b| b.corner_heights),
            max_sag_m: result.positions.iter().map(|x| -x[2]).fold(0.0, f64::max),
            iterations: result.iterations,
        }
    }

    /// A failed simulation's evaluation: total +∞.
    fn failed(&self) -> Evaluation {
        Evaluation {
            total: f64::INFINITY,
            target: f64::INFINITY,
            terms: Vec::new(),
            tilt_deg: None,
            corner_heights: None,
            max_sag_m: 0.0,
            iterations: 0,
        }
    }

    /// Simulate and score weights `w`; the simulation result when it
    /// converged.
    pub fn evaluate(&self, w: &[f64]) -> (Evaluation, Option<SimResult>) {
        let Ok(maps) = self.maps(w) else {
            return (self.failed(), None);
        };
        match self.simulate_maps(&maps.density, &maps.direction) {
            Ok(r) => (self.score(&r, w), Some(r)),
            Err(_) => (self.failed(), None),
        }
    }

    /// World position of a target point and its gradient: (x, Some(p))
    /// for cloth particle p, (x, None) with the pose Jacobian for body points.
    fn point_position(
        &self,
        result: &SimResult,
        p: &TargetPoint,
    ) -> ([f64; 3], Option<usize>, [[f64; 3]; 3]) {
        let n = self.cloth.lattice;
        if let Some([i, j]) = p.cloth {
            return (result.positions[j * n + i], Some(j * n + i), [[0.0; 3]; 3]);
        }
        let q = p.body.unwrap_or([0.0; 3]);
        match &result.body {
            Some(b) => {
                let (x, jac) = body_point(
                    [b.center[0], b.center[1]],
                    self.scenario.scenario.yaw_deg().to_radians(),
                    b.pose,
                    q,
                );
                (x, None, jac)
            }
            None => (q, None, [[0.0; 3]; 3]),
        }
    }

    /// dJ/d state (3 per particle, then the pose) of the equilibrium terms.
    fn state_gradient(&self, result: &SimResult) -> Vec<f64> {
        let np = result.positions.len();
        let mut g = vec![0.0; 3 * np + 3];
        let pose = 3 * np;
        for t in &self.scenario.terms {
            let w = t.weight();
            if w == 0.0 {
                continue;
            }
            match t {
                Term::TableLevel { .. } => {
                    if let Some(b) = &result.body {
                        let z = b.corner_heights;
                        for c in 0..4 {
                            let d = (c + 1) % 4;
                            let f = 2.0 * w * (z[c] - z[d]);
                            for a in 0..3 {
                                g[pose + a] +=
                                    f * (b.corner_height_grad[c][a] - b.corner_height_grad[d][a]);
                            }
                        }
                    }
                }
                Term::Upright { unit, .. } => {
                    if let Some(b) = &result.body {
                        let scale = match unit {
                            AngleUnit::Radians => 1.0,
                            AngleUnit::Degrees => (180.0 / std::f64::consts::PI).powi(2),
                        };
                        g[pose + 1] += w * scale * 2.0 * b.pose[1];
                        g[pose + 2] += w * scale * 2.0 * b.pose[2];
                    }
                }
                Term::TargetPositions { points, .. } => {
                    for p in points {
                        let (x, particle, jac) = self.point_position(result, p);
                        let r = [0, 1, 2].map(|a| 2.0 * w * (x[a] - p.target[a]));
                        match particle {
                            Some(q) => {
                                for a in 0..3 {
                                    g[3 * q + a] += r[a];
                                }
                            }
                            None => {
                                for c in 0..3 {
                                    for a in 0..3 {
                                        g[pose + a] += r[c] * jac[c][a];
                                    }
                                }
                            }
                        }
                    }
                }
                Term::MaxSag { limit_m, .. } => {
                    for (q, x) in result.positions.iter().enumerate() {
                        let e = (-x[2] - limit_m).max(0.0);
                        g[3 * q + 2] += -2.0 * w * e;
                    }
                }
                Term::Freq { .. } | Term::Stitches { .. } => {}
            }
        }
        g
    }

    /// The regularisers' gradient with respect to the weights.
    fn regulariser_gradient(&self, w: &[f64], g: &mut [f64]) {
        let k = self.space.k();
        let kk = k * k;
        for t in &self.scenario.terms {
            match t {
                Term::Freq { weight } => {
                    for c in 0..4 {
                        for ij in 0..kk {
                            let (i, j) = (ij / k, ij % k);
                            g[c * kk + ij] += weight * 2.0 * (i + j + 1) as f64 * w[c * kk + ij];
                        }
                    }
                }
                Term::Stitches { weight } => {
                    for ij in 0..kk {
                        g[ij] += weight * 2.0 * w[ij];
                    }
                }
                _ => {}
            }
        }
    }

    /// The map values every lattice point samples, as the simulator
    /// computes them (`sim::sample_point`), with what the chain rule needs.
    fn point_samples(&self, ch: &super::dct::Channels) -> Vec<PointSample> {
        let n = self.cloth.lattice;
        let h = self.cloth.spacing();
        let size = self.cloth.size_m;
        let f = self.space.fabric();
        let (wd, hd) = (self.space.width(), self.space.height());
        let iso: Vec<bool> = ch
            .red
            .iter()
            .zip(&ch.green)
            .map(|(r, g)| pixel_is_isotropic(*r, *g))
            .collect();
        (0..n * n)
            .map(|p| {
                let (x, y) = ((p % n) as f64 * h, (p / n) as f64 * h);
                let (u, v) = ((x / size).clamp(0.0, 1.0), (1.0 - y / size).clamp(0.0, 1.0));
                let bil = bilinear(&f, wd, hd, u * f.width_mm, v * f.height_mm);
                let mut rho = 0.0;
                let mut om = 0.0;
                let mut d = [0.0, 0.0];
                for &(q, bw) in &bil {
                    rho += bw * ch.density[q].clamp(0.0, 1.0);
                    if iso[q] {
                        om += bw;
                    } else {
                        om += bw * ch.blue[q].clamp(0.0, 1.0);
                        let da = double_angle(2.0 * ch.red[q] - 1.0, 2.0 * ch.green[q] - 1.0);
                        d[0] += bw * da[0];
                        d[1] += bw * da[1];
                    }
                }
                let m = (d[0] * d[0] + d[1] * d[1]).sqrt();
                PointSample {
                    bil,
                    rho,
                    omega: om.clamp(0.0, 1.0),
                    omega_clamped: !(0.0..=1.0).contains(&om),
                    d: (m >= 0.5).then_some(d),
                }
            })
            .collect()
    }
}

fn double_angle(x: f64, y: f64) -> [f64; 2] {
    let r2 = x * x + y * y;
    [(x * x - y * y) / r2, 2.0 * x * y / r2]
}

/// d(double angle)/d(x, y): rows da0, da1.
fn double_angle_jac(x: f64, y: f64) -> [[f64; 2]; 2] {
    let r2 = x * x + y * y;
    let r4 = r2 * r2;
    [
        [4.0 * x * y * y / r4, -4.0 * x * x * y / r4],
        [
            2.0 * y * (y * y - x * x) / r4,
            2.0 * x * (x * x - y * y) / r4,
        ],
    ]
}

/// k_m of a spring end and its partials (∂ρ, ∂ω, ∂d0, ∂d1), for world unit
/// rest direction u.
fn km_partials(model: StiffnessModel, s: &PointSample, u: [f64; 2]) -> (f64, [f64; 4]) {
    let (rho, w) = (s.rho, s.omega);
    // q = cos 2(θ + φ): with the map axis (cos θ, sin θ) in image axes,
    // the world axis is (cos θ, −sin θ) and 2 (u·n)² = 1 + q.
    let (q, dq) = match s.d {
        Some(d) => {
            let m = (d[0] * d[0] + d[1] * d[1]).sqrt();
            let c = u[0] * u[0] - u[1] * u[1];
            let sn = 2.0 * u[0] * u[1];
            let q = (d[0] * c - d[1] * sn) / m;
            (
                Some(q),
                [c / m - q * d[0] / (m * m), -sn / m - q * d[1] / (m * m)],
            )
        }
        None => (None, [0.0, 0.0]),
    };
    match model {
        StiffnessModel::Default => {
            let c2 = q.map_or(1.0, |q| 1.0 + q);
            let km = rho * (w + (1.0 - w) * c2);
            let dqf = if q.is_some() { rho * (1.0 - w) } else { 0.0 };
            (
                km,
                [
                    w + (1.0 - w) * c2,
                    rho * (1.0 - c2),
                    dqf * dq[0],
                    dqf * dq[1],
                ],
            )
        }
        StiffnessModel::Thesis => {
            let a = q.map_or(0.0, |q| (0.5 * (1.0 + q)).max(0.0).sqrt());
            let km = w * rho + (1.0 - w) * a;
            let dqf = if q.is_some() && a > 1e-12 {
                (1.0 - w) / (4.0 * a)
            } else {
                0.0
            };
            (km, [w, rho - a, dqf * dq[0], dqf * dq[1]])
        }
    }
}

impl DesignProblem {
    /// Value and exact gradient (adjoint + chain rule), or None when the
    /// simulation failed.
    pub fn gradient(&self, w: &[f64]) -> Option<(f64, Vec<f64>, Evaluation)> {
        let ch = self.space.channels(w).ok()?;
        let maps = super::dct::maps_from_channels(&ch, self.space.fabric()).ok()?;
        let input = self.sim_input(&maps.density, &maps.direction);
        let k = sim::spring_stiffness(&input).ok()?;
        let (result, dk) = self.with_workspace(|ws| {
            let result = sim::simulate_with_stiffness(ws, &input, &k).ok()?;
            let dj = self.state_gradient(&result);
            let dk = if dj.iter().all(|v| *v == 0.0) {
                vec![0.0; k.len()]
            } else {
                sim::adjoint_dk(ws, &input, &k, &result, &dj).ok()?
            };
            Some((result, dk))
        })?;
        let eval = self.score(&result, w);
        if !eval.total.is_finite() {
            return None;
        }
        let model: StiffnessModel = self.scenario.stiffness.into();
        let samples = self.point_samples(&ch);
        let n = self.cloth.lattice;
        let h = self.cloth.spacing();
        let springs = sim::lattice_springs(n, h);
        // dJ/d(ρ, ω, d0, d1) per lattice point.
        let mut gp = vec![[0.0; 4]; n * n];
        let half_km = 0.5 * self.cloth.k_map;
        for (s, g) in springs.iter().zip(&dk) {
            if *g == 0.0 {
                continue;
            }
            let u = s.rest_direction(n, h);
            for p in [s.i, s.j] {
                let (_, part) = km_partials(model, &samples[p], u);
                for a in 0..4 {
                    gp[p][a] += g * half_km * part[a];
                }
            }
        }
        // To pixels: dJ/d(ρ, ω, da0, da1) per pixel.
        let npx = (self.space.width() * self.space.height()) as usize;
        let mut gpx = vec![[0.0; 4]; npx];
        for (smp, g) in samples.iter().zip(&gp) {
            for &(q, bw) in &smp.bil {
                gpx[q][0] += bw * g[0];
                if !smp.omega_clamped {
                    gpx[q][1] += bw * g[1];
                }
                if smp.d.is_some() {
                    gpx[q][2] += bw * g[2];
                    gpx[q][3] += bw * g[3];
                }
            }
        }
        // To channel values.
        let mut gd = vec![0.0; npx];
        let mut gr = vec![0.0; npx];
        let mut gg = vec![0.0; npx];
        let mut gb = vec![0.0; npx];
        for q in 0..npx {
            gd[q] = gpx[q][0];
            if pixel_is_isotropic(ch.red[q], ch.green[q]) {
                continue;
            }
            gb[q] = gpx[q][1];
            let (x, y) = (2.0 * ch.red[q] - 1.0, 2.0 * ch.green[q] - 1.0);
            let jac = double_angle_jac(x, y);
            gr[q] = 2.0 * (gpx[q][2] * jac[0][0] + gpx[q][3] * jac[1][0]);
            gg[q] = 2.0 * (gpx[q][2] * jac[0][1] + gpx[q][3] * jac[1][1]);
        }
        let mut grad = Vec::with_capacity(w.len());
        for (c, g) in [
            (Channel::Density, &gd),
            (Channel::Red, &gr),
            (Channel::Green, &gg),
            (Channel::Blue, &gb),
        ] {
            grad.extend(self.space.pullback(c, w, g).ok()?);
        }
        self.regulariser_gradient(w, &mut grad);
        Some((eval.total, grad, eval))
    }

    /// Spring stiffness as the gradient's chain rule models it (tests
    /// compare it with `sim::spring_stiffness`).
    pub fn modelled_stiffness(&self, w: &[f64]) -> Option<Vec<f64>> {
        let ch = self.space.channels(w).ok()?;
        let model: StiffnessModel = self.scenario.stiffness.into();
        let samples = self.point_samples(&ch);
        let n = self.cloth.lattice;
        let h = self.cloth.spacing();
        Some(
            sim::lattice_springs(n, h)
                .iter()
                .map(|s| {
                    let (i, j) = (s.i, s.j);
                    let u = s.rest_direction(n, h);
                    let km = 0.5
                        * (km_partials(model, &samples[i], u).0
                            + km_partials(model, &samples[j], u).0);
                    self.cloth.k_base + self.cloth.k_map * km
                })
                .collect(),
        )
    }
}

impl Problem for DesignProblem {
    fn dim(&self) -> usize {
        self.space.dim()
    }
    fn initial(&self) -> Vec<f64> {
        let mut w = self.space.uniform_weights(self.scenario.initial_density);
        if let Some(a) = self.scenario.initial_axis {
            // value = S(½ + w) ≈ ½ + w inside the clamp: n = 2·value − 1 = 2w.
            w[self.space.index(Channel::Red, 0, 0)] = a[0] / 2.0;
            w[self.space.index(Channel::Green, 0, 0)] = a[1] / 2.0;
            w[self.space.index(Channel::Blue, 0, 0)] = self.scenario.initial_omega;
        }
        w
    }
    fn value(&self, w: &[f64]) -> f64 {
        self.evaluate(w).0.total
    }
    fn value_and_gradient(&self, w: &[f64]) -> Option<(f64, Vec<f64>)> {
        self.gradient(w).map(|(f, g, _)| (f, g))
    }
    /// SHA-256 of the scenario as JSON, its name left out (a renamed copy
    /// is the same objective).
    fn identity(&self) -> String {
        use sha2::Digest;
        let mut s = self.scenario.to_json();
        s["name"] = serde_json::Value::Null;
        let digest = sha2::Sha256::digest(s.to_string().as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::{Hooks, OptimizeConfig, optimize};
    use crate::maps::DecodeLimits;
    use std::sync::atomic::AtomicBool;

    /// A small table design: fast enough for unit tests.
    fn small_table(lattice: usize, k: usize) -> DesignScenario {
        DesignScenario {
            lattice,
            k,
            map_px: 24,
            ..DesignScenario::table()
        }
    }

    /// Deterministic pseudo-random weights around the uniform start, with
    /// directions switched on (|n| ≈ 0.6) so every channel matters.
    fn weights(p: &DesignProblem, seed: f64) -> Vec<f64> {
        let mut w: Vec<f64> = (0..p.dim())
            .map(|i| (((i as f64 + seed) * 0.618_034).fract() - 0.5) * 0.2)
            .collect();
        let kk = p.space().k() * p.space().k();
        w[0] = 0.5;
        w[kk] = 0.3;
        w[3 * kk] = 0.4;
        w
    }

    #[test]
    fn a_partial_plan_keeps_omega_from_blue_and_the_designs_fabric() {
        let load = |plan: serde_json::Value, fabric: Option<serde_json::Value>| {
            let mut v = DesignScenario::table().to_json();
            v["plan"] = plan;
            if let Some(f) = fabric {
                v["fabric_mm"] = f;
            }
            DesignScenario::from_value(v)
        };
        // Only points given: ω still comes from the blue channel.
        let s = load(serde_json::json!({"points": 300}), None).unwrap();
        assert!(s.plan.omega_from_blue && s.plan.omega.is_none());
        assert_eq!(s.plan.points, 300);
        // A plan that names its ω source keeps it.
        let s = load(serde_json::json!({"points": 300, "omega": 0.25}), None).unwrap();
        assert!(!s.plan.omega_from_blue);
        assert_eq!(s.plan.omega, Some(0.25));
        let s = load(serde_json::json!({"omega_from_blue": false}), None).unwrap();
        assert!(!s.plan.omega_from_blue && s.plan.omega.is_none());
        // The plan's fabric is the design's; a different one is refused.
        let small = serde_json::json!({"width_mm": 50.0, "height_mm": 50.0});
        let s = load(serde_json::json!({"points": 300}), Some(small.clone())).unwrap();
        assert_eq!(s.plan.fabric_mm, s.fabric_mm);
        let e = load(
            serde_json::json!({"fabric_mm": {"width_mm": 200.0, "height_mm": 200.0}}),
            Some(small.clone()),
        )
        .unwrap_err();
        assert_eq!(e.field, "plan.fabric_mm", "{e}");
        assert!(load(serde_json::json!({"fabric_mm": small.clone()}), Some(small)).is_ok());
    }

    #[test]
    fn presets_round_trip_through_json_and_load_by_name() {
        for name in PRESETS {
            let s = DesignScenario::preset(name).unwrap();
            s.validate().unwrap();
            let text = serde_json::to_string(&s).unwrap();
            assert_eq!(DesignScenario::load(&text).unwrap(), s);
            assert_eq!(DesignScenario::load(name).unwrap(), s);
        }
        // A minimal object takes the defaults.
        let s = DesignScenario::load(
            r#"{"scenario": {"cube": {}}, "terms": [{"term": "upright", "weight": 2, "unit": "radians"}]}"#,
        )
        .unwrap();
        assert_eq!(s.lattice, 30);
        assert_eq!(s.k, 4);
        assert!(matches!(s.scenario, BodyJson::Cube(_)));
    }

    #[test]
    fn bad_scenarios_name_the_field() {
        let base = DesignScenario::table().to_json();
        let with = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v = base.clone();
            f(&mut v);
            DesignScenario::from_value(v).unwrap_err()
        };
        let e = with(&|v| v["terms"][1] = serde_json::json!({"term": "wobble", "weight": 1}));
        assert_eq!(e.field, "terms[1].term");
        assert!(e.message.contains("wobble"), "{e}");
        let e = with(&|v| v["terms"][0]["weight"] = serde_json::json!(-1.0));
        assert_eq!(e.field, "terms[0].weight");
        let e = with(&|v| v["terms"][0]["colour"] = serde_json::json!(1));
        assert_eq!(e.field, "terms[0].colour");
        assert!(e.message.contains("colour"), "{e}");
        for k in [0, 50] {
            let e = with(&|v| v["k"] = serde_json::json!(k));
            assert_eq!(e.field, "k");
            assert!(e.message.contains(&k.to_string()));
        }
        let e = with(&|v| v["lattice"] = serde_json::json!(500));
        assert_eq!(e.field, "lattice");
        let e = with(&|v| v["extra"] = serde_json::json!(1));
        assert!(e.message.contains("extra"), "{e}");
        let e = with(&|v| v["scenario"] = serde_json::json!({"table": {"center": [0.02, 0.5]}}));
        assert_eq!(e.field, "scenario.center");
        let e = with(&|v| v["terms"] = serde_json::json!([{"term": "freq", "weight": 1}]));
        assert_eq!(e.field, "terms");
        let e = with(&|v| {
            v["terms"] = serde_json::json!([{"term": "target_positions", "weight": 1,
                "points": [{"cloth": [3, 40], "target": [0, 0, 0]}]}])
        });
        assert_eq!(e.field, "terms[0].points[0].cloth");
        let e = with(&|v| v["cloth"] = serde_json::json!({"k_base": -1.0}));
        assert_eq!(e.field, "cloth.k_base");
        let e = DesignScenario::load("chair").unwrap_err();
        assert_eq!(e.field, "scenario");
        assert!(e.message.contains("table"), "{e}");
        // A key twice: refused, not read as the last one.
        let e = DesignScenario::load(r#"{"name": "a", "cloth": {"k_base": 5, "k_base": 9}}"#)
            .unwrap_err();
        assert_eq!(e.field, "cloth.k_base");
        assert!(e.message.contains("duplicate"), "{e}");
    }

    #[test]
    fn modelled_stiffness_is_the_simulators() {
        for stiffness in [StiffnessJson::Default, StiffnessJson::Thesis] {
            let p = DesignProblem::new(DesignScenario {
                stiffness,
                ..small_table(9, 3)
            })
            .unwrap();
            for seed in [0.0, 3.0, 7.5] {
                let w = weights(&p, seed);
                let maps = p.maps(&w).unwrap();
                let want =
                    sim::spring_stiffness(&p.sim_input(&maps.density, &maps.direction)).unwrap();
                let got = p.modelled_stiffness(&w).unwrap();
                assert_eq!(got.len(), want.len());
                for (a, b) in got.iter().zip(&want) {
                    assert!((a - b).abs() <= 1e-9 * b.abs(), "{stiffness:?}: {a} vs {b}");
                }
                // The directions are really on somewhere (not a trivial check).
                let spread = want.iter().cloned().fold(0.0, f64::max)
                    - want.iter().cloned().fold(f64::INFINITY, f64::min);
                assert!(spread > 10.0, "{spread}");
            }
        }
    }

    #[test]
    fn body_points_match_the_simulators_corners_and_upright_is_the_tilt() {
        let p = DesignProblem::new(DesignScenario {
            scenario: BodyJson::Table(TableJson {
                yaw_deg: 20.0,
                ..TableJson::default()
            }),
            terms: vec![Term::Upright {
                weight: 1.0,
                unit: AngleUnit::Degrees,
            }],
            ..small_table(16, 3)
        })
        .unwrap();
        let (e, r) = p.evaluate(&p.initial());
        let r = r.unwrap();
        let b = r.body.as_ref().unwrap();
        assert!(b.tilt_deg > 1.0, "{}", b.tilt_deg);
        assert!((e.total - b.tilt_deg.powi(2)).abs() < 1e-9 * e.total);
        let t = TableJson::default();
        let (s, th) = (t.top_side_m / 2.0, t.top_thickness_m / 2.0);
        let local = [[-s, -s, th], [s, -s, th], [s, s, th], [-s, s, th]];
        for c in 0..4 {
            let (x, jac) = body_point(
                [b.center[0], b.center[1]],
                20f64.to_radians(),
                b.pose,
                local[c],
            );
            for a in 0..3 {
                assert!((x[a] - b.corners[c][a]).abs() < 1e-12);
                assert!((jac[2][a] - b.corner_height_grad[c][a]).abs() < 1e-10);
            }
            // The horizontal rows by central differences.
            for m in 0..3 {
                let h = 1e-6;
                let mut pp = b.pose;
                pp[m] += h;
                let mut pm = b.pose;
                pm[m] -= h;
                let xp = body_point([b.center[0], b.center[1]], 0.349, pp, local[c]).0;
                let xm = body_point([b.center[0], b.center[1]], 0.349, pm, local[c]).0;
                let jac = body_point([b.center[0], b.center[1]], 0.349, b.pose, local[c]).1;
                for a in 0..3 {
                    let fd = (xp[a] - xm[a]) / (2.0 * h);
                    assert!((fd - jac[a][m]).abs() < 1e-8, "{fd} vs {}", jac[a][m]);
                }
            }
        }
    }

    #[test]
    fn failed_simulation_ranks_worst_never_nan() {
        let mut p = DesignProblem::new(small_table(12, 2)).unwrap();
        p.solver.newton.max_iterations = 1;
        let v = p.value(&p.initial());
        assert_eq!(v, f64::INFINITY);
        assert!(p.value_and_gradient(&p.initial()).is_none());
    }

    /// The directional derivative of the adjoint gradient against central
    /// differences of tightly converged solves, on the table scenario with
    /// every kind of term and directions switched on.
    #[test]
    fn adjoint_gradient_matches_finite_differences_on_the_table() {
        let mut s = small_table(12, 2);
        s.terms = vec![
            Term::TableLevel { weight: 1e4 },
            Term::Upright {
                weight: 0.5,
                unit: AngleUnit::Degrees,
            },
            Term::TargetPositions {
                weight: 100.0,
                points: vec![
                    TargetPoint {
                        cloth: Some([4, 6]),
                        body: None,
                        target: [0.3, 0.5, -0.01],
                    },
                    TargetPoint {
                        cloth: None,
                        body: Some([0.2, 0.2, 0.01]),
                        target: [0.7, 0.7, 0.0],
                    },
                ],
            },
            Term::MaxSag {
                weight: 50.0,
                limit_m: 0.01,
            },
            Term::Freq { weight: 1e-2 },
            Term::Stitches { weight: 1e-2 },
        ];
        let mut p = DesignProblem::new(s).unwrap();
        p.solver.newton.tol = 1e-11;
        p.solver.newton.max_iterations = 300;
        let w = weights(&p, 1.0);
        let (f, g, _) = p.gradient(&w).unwrap();
        assert!((f - p.value(&w)).abs() <= 1e-9 * f.abs());
        for dir_seed in [0.0, 5.0] {
            let d: Vec<f64> = (0..w.len())
                .map(|i| ((i as f64 + dir_seed) * 0.754_877).fract() - 0.5)
                .collect();
            let h = 1e-5;
            let at = |t: f64| {
                let x: Vec<f64> = w.iter().zip(&d).map(|(a, b)| a + t * b).collect();
                p.value(&x)
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            let an: f64 = g.iter().zip(&d).map(|(a, b)| a * b).sum();
            assert!(
                (fd - an).abs() <= 1e-5 * an.abs().max(1e-3 * f),
                "directional derivative: adjoint {an} vs FD {fd}"
            );
        }
    }

    /// The 8-bit PNGs of an optimum, decoded and simulated, tilt the table
    /// as the optimizer's own maps do (within 0.1°).
    #[test]
    fn png_of_an_optimum_reproduces_the_tilt() {
        let p = DesignProblem::new(small_table(14, 3)).unwrap();
        let cfg = OptimizeConfig {
            generations: 8,
            seed: 3,
            ..OptimizeConfig::default()
        };
        let out = optimize(&cfg, &p, &mut Hooks::none(), &AtomicBool::new(false), None).unwrap();
        let (e, _) = p.evaluate(&out.best_weights);
        let (e0, _) = p.evaluate(&p.initial());
        assert!(e.total < e0.total);
        let maps = p.maps(&out.best_weights).unwrap();
        let lim = DecodeLimits::default();
        let f = p.space().fabric();
        let d = crate::maps::DensityMap::from_png(&maps.density.to_png(), f, &lim).unwrap();
        let n = DirectionMap::from_png(&maps.direction.to_png(), f, &lim).unwrap();
        let r = p.simulate_maps(&d, &n).unwrap();
        let t_png = r.body.unwrap().tilt_deg;
        let t = e.tilt_deg.unwrap();
        assert!((t_png - t).abs() < 0.1, "PNG {t_png}° vs maps {t}°");
    }
}
