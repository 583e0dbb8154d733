//! The pipeline: the one entry point the CLI, the service and jobs use to
//! turn maps (or points) into a plan document (plan.json).
//!
//! [`plan`] samples points from the density map, then [`plan_points`]
//! plans stitches through them, walks them into needle events and gathers
//! the statistics, all under one [`PlanParams`] that is stored in the
//! document so the plan can be reproduced. Same inputs and seed give a
//! byte-identical document. `--target-scr` chooses ω by bisection.
//!
//! Not here: file or HTTP handling (callers pass bytes and values) and
//! machine files (`export` reads [`PlanDocument::needle_events`]).

use crate::analysis::{self, Alignment, NeedleStats, PlanView};
use crate::maps::{DensityMap, DirectionMap, FabricSize};
use crate::needle::{MachineLimits, NeedleEvent};
use crate::planning::{
    self, EdgeKind, OmegaSource, PlanningConfig, PlanningError, StitchPlan, WalkReport,
};
pub use crate::planning::{CostKind, Planner};
use crate::sampling::{SampleConfig, SampleError};
use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicBool;

/// Version of the plan.json layout (docs/plan-format.md).
pub const PLAN_FORMAT_VERSION: u32 = 1;

pub use crate::sampling::SamplingMethod;

/// Everything that determines a plan. Serialised into plan.json as
/// `params`; unknown fields are refused, missing ones take the defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanParams {
    /// Points to sample (ignored by [`plan_points`]).
    pub points: usize,
    pub sampling: SamplingMethod,
    pub planner: Planner,
    pub cost: CostKind,
    /// Global ω ∈ [0, 1] (0 anisotropic … 1 isotropic). Default 0 when
    /// neither `target_scr` nor `omega_from_blue` is given.
    pub omega: Option<f64>,
    /// Take ω per point from the direction map's blue channel.
    pub omega_from_blue: bool,
    /// Choose ω so that the plan's SCR lands near this value.
    pub target_scr: Option<f64>,
    /// α of eq. 3.5/3.6 (> 1 penalises length).
    pub alpha: f64,
    /// β of eq. 3.5/3.6 (> 1 rewards alignment / penalises straight turns).
    pub beta: f64,
    /// Neighbour radius in mm (serde also accepts `radius`).
    #[serde(alias = "radius")]
    pub radius_mm: f64,
    /// Candidate stitches per point (nearest within the radius).
    pub max_neighbours: usize,
    /// No-go polylines in mm.
    pub boundaries: Vec<Vec<[f64; 2]>>,
    /// Fabric rectangle; [`plan`] takes it from the density map.
    pub fabric_mm: FabricSize,
    pub limits: MachineLimits,
    pub seed: u64,
}

impl Default for PlanParams {
    fn default() -> Self {
        PlanParams {
            points: 3000,
            sampling: SamplingMethod::Cvt,
            planner: Planner::Tree,
            cost: CostKind::Thesis,
            omega: None,
            omega_from_blue: false,
            target_scr: None,
            alpha: planning::cost::DEFAULT_ALPHA,
            beta: planning::cost::DEFAULT_BETA,
            radius_mm: 5.0,
            max_neighbours: 32,
            boundaries: Vec::new(),
            fabric_mm: FabricSize::default(),
            limits: MachineLimits::default(),
            seed: 0,
        }
    }
}

/// Most points [`plan`] samples.
pub const MAX_POINTS: usize = planning::MAX_POINTS;
/// Largest `target_scr` accepted (a fully isotropic plan is near 1).
pub const MAX_TARGET_SCR: f64 = 10.0;

/// Why a plan could not be made. Messages name the field and the limit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("{field}: {message}")]
    Invalid {
        field: &'static str,
        message: String,
    },
    #[error(transparent)]
    Planning(#[from] PlanningError),
    #[error("sampling: {0}")]
    Sampling(String),
    #[error(
        "target_scr: {target} is outside what ω ∈ [0, 1] reaches here ({lo:.3}..{hi:.3}); closest is ω = {omega}"
    )]
    TargetUnreachable {
        target: f64,
        lo: f64,
        hi: f64,
        omega: f64,
    },
    #[error("cancelled")]
    Cancelled,
}

impl PlanParams {
    /// Check every field; the error names the field and its limit.
    pub fn validate(&self) -> Result<(), PlanError> {
        let bad = |field, message: String| Err(PlanError::Invalid { field, message });
        if self.points == 0 || self.points > MAX_POINTS {
            return bad(
                "points",
                format!("{} is outside 1..={MAX_POINTS}", self.points),
            );
        }
        if let Some(w) = self.omega
            && !(w.is_finite() && (0.0..=1.0).contains(&w))
        {
            return bad("omega", format!("{w} is outside [0, 1]"));
        }
        if let Some(t) = self.target_scr
            && !(t.is_finite() && (0.0..=MAX_TARGET_SCR).contains(&t))
        {
            return bad(
                "target_scr",
                format!("{t} is outside [0, {MAX_TARGET_SCR}]"),
            );
        }
        let set = [
            self.omega.is_some(),
            self.target_scr.is_some(),
            self.omega_from_blue,
        ];
        if set.iter().filter(|&&b| b).count() > 1 {
            return bad(
                "omega",
                "give at most one of omega, target_scr and omega_from_blue".to_string(),
            );
        }
        // ω, α and β weigh the thesis cost's direction terms; under
        // `length` they would be silently ignored.
        if self.cost == CostKind::Length {
            let d = PlanParams::default();
            let unused = [
                ("omega", self.omega.is_some()),
                ("omega_from_blue", self.omega_from_blue),
                ("alpha", self.alpha != d.alpha),
                ("beta", self.beta != d.beta),
            ];
            if let Some(&(field, _)) = unused.iter().find(|(_, given)| *given) {
                return bad(
                    field,
                    "has no effect with cost `length` (it weighs the thesis cost's direction terms); leave it out or use cost `thesis`".to_string(),
                );
            }
        }
        if self.target_scr.is_some() && self.cost != CostKind::Thesis {
            return bad(
                "target_scr",
                "needs cost `thesis` (ω has no effect on `length`)".to_string(),
            );
        }
        if let Err(e) = self.fabric_mm.validate() {
            return bad("fabric_mm", e.to_string());
        }
        self.planning_config(0.0).validate()?;
        Ok(())
    }

    fn planning_config(&self, omega: f64) -> PlanningConfig {
        PlanningConfig {
            planner: self.planner,
            cost: self.cost,
            alpha: self.alpha,
            beta: self.beta,
            omega: if self.omega_from_blue {
                OmegaSource::FromBlue
            } else {
                OmegaSource::Global(omega)
            },
            radius_mm: self.radius_mm,
            max_neighbours: self.max_neighbours,
            boundaries: self.boundaries.clone(),
            limits: self.limits,
            seed: self.seed,
            cleanup: None,
        }
    }
}

/// Statistics stored in plan.json (`stats`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanStats {
    /// Stitch count ratio: unaligned / aligned planned stitches (null when
    /// none is aligned, e.g. without a direction map).
    pub scr: Option<f64>,
    pub aligned: usize,
    pub unaligned: usize,
    /// Planned stitches starting at isotropic points (in neither count).
    pub isotropic: usize,
    /// ω the plan used (the chosen one with `target_scr`; null when per point).
    pub omega: Option<f64>,
    pub points: usize,
    /// Planned stitches (edges of the network that are sewn).
    pub planned_stitches: usize,
    /// Planned jumps (trimmed moves between parts).
    pub planned_jumps: usize,
    /// Points no planned stitch reaches (every edge at them is a jump, or
    /// the plan is one point): the needle travels there and sews nothing,
    /// so no thread holds them. Raise `radius_mm` to reach them.
    #[serde(default)]
    pub unsewn_points: usize,
    pub candidate_edges: usize,
    pub bridges: usize,
    pub off_direction_before_cleanup: usize,
    pub cleanup_replaced: usize,
    /// Needle-path statistics (stitches here are needle penetrations).
    pub needle: NeedleStats,
    pub walk: WalkReport,
}

/// A plan: what plan.json holds (see docs/plan-format.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanDocument {
    pub version: u32,
    pub params: PlanParams,
    pub fabric_mm: FabricSize,
    /// Points in mm, library frame (origin top-left, y down).
    pub points: Vec<[f64; 2]>,
    /// Sewn edges [from, to] (point indices): tree parent→child, or the
    /// path's consecutive sewn pairs in path order.
    pub stitches: Vec<[usize; 2]>,
    /// Alignment of each stitch: 0 aligned, 1 unaligned, 2 isotropic.
    pub stitch_alignment: Vec<u8>,
    /// Trimmed jumps [from, to] (bridges the machine cannot sew).
    pub jumps: Vec<[usize; 2]>,
    /// Tree root or the path's first point.
    pub root: usize,
    /// TSP visiting order (null for a tree).
    pub order: Option<Vec<usize>>,
    pub boundaries: Vec<Vec<[f64; 2]>>,
    pub needle_events: Vec<NeedleEvent>,
    pub stats: PlanStats,
}

impl PlanDocument {
    /// plan.json bytes (pretty-printed, deterministic).
    pub fn to_json(&self) -> Vec<u8> {
        let mut v = serde_json::to_vec_pretty(self).expect("plan document serialises");
        v.push(b'\n');
        v
    }

    /// Parse plan.json.
    pub fn from_json(bytes: &[u8]) -> Result<PlanDocument, serde_json::Error> {
        serde_json::from_slice(bytes)
    }

    fn classes(&self) -> Vec<Alignment> {
        self.stitch_alignment
            .iter()
            .map(|&c| Alignment::from_code(c).unwrap_or(Alignment::Isotropic))
            .collect()
    }

    /// Preview PNG of the plan (see [`analysis::preview_png`]).
    pub fn preview_png(&self, max_side_px: u32) -> Vec<u8> {
        let classes = self.classes();
        analysis::preview_png(
            &PlanView {
                fabric: self.fabric_mm,
                points: &self.points,
                stitches: &self.stitches,
                classes: &classes,
                jumps: &self.jumps,
                boundaries: &self.boundaries,
            },
            max_side_px,
        )
    }

    /// Reversed map PNG against the direction map the plan followed.
    pub fn reversed_map_png(&self, direction: &DirectionMap) -> Vec<u8> {
        analysis::reversed_map_png(&self.points, &self.stitches, direction)
    }
}

/// Sample points from `density`, then plan them (see [`plan_points`]).
/// The fabric is the density map's; `params.fabric_mm` is overwritten
/// with it in the stored params.
pub fn plan(
    density: &DensityMap,
    direction: Option<&DirectionMap>,
    params: &PlanParams,
    cancel: &AtomicBool,
) -> Result<PlanDocument, PlanError> {
    let mut params = params.clone();
    params.fabric_mm = density.fabric();
    params.validate()?;
    let points = sample_points(density, &params, cancel)?;
    plan_points(points, direction, &params, cancel)
}

/// Plan stitches through given points (mm, strictly inside
/// `params.fabric_mm`); `params.points` and `params.sampling` are unused.
pub fn plan_points(
    points: Vec<[f64; 2]>,
    direction: Option<&DirectionMap>,
    params: &PlanParams,
    cancel: &AtomicBool,
) -> Result<PlanDocument, PlanError> {
    let mut params = params.clone();
    if params.points == 0 || params.points > MAX_POINTS {
        // The count is the input's here; keep params valid and truthful.
        params.points = points.len().clamp(1, MAX_POINTS);
    }
    params.validate()?;
    let fabric = params.fabric_mm;
    planning::check_points(&points, &fabric)?;
    if direction.is_none() {
        // Both read the direction map; without one every point is
        // isotropic, so neither could mean anything.
        if params.omega_from_blue {
            return Err(PlanError::Invalid {
                field: "omega_from_blue",
                message: "reads ω from the direction map's blue channel, but no direction map \
                          was given; give a direction map or leave omega_from_blue out"
                    .to_string(),
            });
        }
        if params.target_scr.is_some() {
            return Err(PlanError::Invalid {
                field: "target_scr",
                message: "SCR counts stitches against the direction map, but no direction map \
                          was given; give a direction map or leave target_scr out"
                    .to_string(),
            });
        }
    }
    let (plan, omega) = match params.target_scr {
        Some(target) => choose_omega(&points, &fabric, direction, &params, target, cancel)?,
        None => {
            let w = params.omega.unwrap_or(0.0);
            let cfg = params.planning_config(w);
            let plan = planning::plan_stitches(&points, &fabric, direction, &cfg, cancel)?;
            (plan, (!params.omega_from_blue).then_some(w))
        }
    };
    Ok(document(points, params, plan, omega))
}

/// SCR of a stitch plan.
fn plan_scr(points: &[[f64; 2]], plan: &StitchPlan) -> analysis::ScrCounts {
    let st: Vec<[usize; 2]> = plan
        .edges
        .iter()
        .filter(|e| e.kind == EdgeKind::Stitch)
        .map(|e| [e.from, e.to])
        .collect();
    analysis::scr(points, &st, &plan.axis)
}

/// Bisection on ω over [0, 1] for the target SCR (SCR rises with ω on the
/// monotone part); returns the plan whose SCR is closest to the target.
fn choose_omega(
    points: &[[f64; 2]],
    fabric: &FabricSize,
    direction: Option<&DirectionMap>,
    params: &PlanParams,
    target: f64,
    cancel: &AtomicBool,
) -> Result<(StitchPlan, Option<f64>), PlanError> {
    let run = |w: f64| -> Result<(StitchPlan, f64), PlanError> {
        let cfg = params.planning_config(w);
        let plan = planning::plan_stitches(points, fabric, direction, &cfg, cancel)?;
        let s = plan_scr(points, &plan).scr.unwrap_or(f64::INFINITY);
        Ok((plan, s))
    };
    let (p0, s0) = run(0.0)?;
    let (p1, s1) = run(1.0)?;
    let mut best = if (s0 - target).abs() <= (s1 - target).abs() {
        (p0, s0, 0.0)
    } else {
        (p1, s1, 1.0)
    };
    if !s0.is_finite() || !s1.is_finite() {
        return Err(PlanError::Invalid {
            field: "target_scr",
            message: "the plan has no aligned stitches (no direction map?), so SCR is undefined"
                .to_string(),
        });
    }
    let (lo, hi) = (s0.min(s1), s0.max(s1));
    if target < lo - 0.05 || target > hi + 0.05 {
        return Err(PlanError::TargetUnreachable {
            target,
            lo,
            hi,
            omega: best.2,
        });
    }
    let (mut a, mut b) = (0.0f64, 1.0f64);
    let rising = s1 >= s0;
    for _ in 0..10 {
        if (best.1 - target).abs() <= 0.01 {
            break;
        }
        let m = 0.5 * (a + b);
        let (pm, sm) = run(m)?;
        if (sm - target).abs() < (best.1 - target).abs() {
            best = (pm, sm, m);
        }
        if (sm < target) == rising {
            a = m;
        } else {
            b = m;
        }
    }
    Ok((best.0, Some(best.2)))
}

fn document(
    points: Vec<[f64; 2]>,
    params: PlanParams,
    plan: StitchPlan,
    omega: Option<f64>,
) -> PlanDocument {
    let mut stitches = Vec::new();
    let mut classes = Vec::new();
    let mut jumps = Vec::new();
    for e in &plan.edges {
        match e.kind {
            EdgeKind::Stitch => {
                stitches.push([e.from, e.to]);
                classes.push(
                    analysis::alignment(points[e.from], points[e.to], plan.axis[e.from]).code(),
                );
            }
            EdgeKind::Jump => jumps.push([e.from, e.to]),
        }
    }
    let mut sewn = vec![false; points.len()];
    for &[a, b] in &stitches {
        sewn[a] = true;
        sewn[b] = true;
    }
    let counts = analysis::scr(&points, &stitches, &plan.axis);
    let needle = analysis::needle_stats(&plan.needle_events, params.limits.hole_radius_mm);
    let stats = PlanStats {
        scr: counts.scr,
        aligned: counts.aligned,
        unaligned: counts.unaligned,
        isotropic: counts.isotropic,
        omega,
        points: points.len(),
        planned_stitches: stitches.len(),
        planned_jumps: jumps.len(),
        unsewn_points: sewn.iter().filter(|&&s| !s).count(),
        candidate_edges: plan.candidate_edges,
        bridges: plan.bridges,
        off_direction_before_cleanup: plan.off_direction_before_cleanup,
        cleanup_replaced: plan.cleanup_replaced,
        needle,
        walk: plan.walk,
    };
    PlanDocument {
        version: PLAN_FORMAT_VERSION,
        fabric_mm: params.fabric_mm,
        boundaries: params.boundaries.clone(),
        params,
        points,
        stitches,
        stitch_alignment: classes,
        jumps,
        root: plan.root,
        order: plan.order,
        needle_events: plan.needle_events,
        stats,
    }
}

/// The calibration table: SCR against ω (and α, β) on the standard map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationTable {
    pub version: u32,
    /// The standard map: flat density 0.5, horizontal direction, 100 × 100 mm.
    pub map: String,
    pub points: usize,
    pub sampling: SamplingMethod,
    pub planner: Planner,
    pub seed: u64,
    pub rows: Vec<planning::calibration::CalibrationRow>,
}

/// What [`calibrate`] measures.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationConfig {
    pub points: usize,
    pub sampling: SamplingMethod,
    pub planner: Planner,
    pub seed: u64,
    pub alpha_beta: Vec<(f64, f64)>,
    pub omegas: Vec<f64>,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            points: 3000,
            sampling: SamplingMethod::Cvt,
            planner: Planner::Tree,
            seed: 1,
            alpha_beta: vec![
                (planning::cost::DEFAULT_ALPHA, planning::cost::DEFAULT_BETA),
                (std::f64::consts::E, 0.8f64.exp()),
                (std::f64::consts::E, 1.5f64.exp()),
            ],
            omegas: (0..=10).map(|k| k as f64 / 10.0).collect(),
        }
    }
}

/// Fewest points [`calibrate`] measures with. The standard map is
/// 100 × 100 mm and the neighbour radius 5 mm: below about 1 000 points the
/// mean spacing (3.2 mm at 1 000) nears the radius, most points have no
/// neighbour to stitch to, and the table stops depending on ω (measured:
/// SCR 0.985–1.025 for every ω at 400 points, non-monotone at 600–800; the
/// default α, β row rises steadily from 1 000 on).
pub const MIN_CALIBRATION_POINTS: usize = 1000;

impl CalibrationConfig {
    /// The point count's lower bound ([`MIN_CALIBRATION_POINTS`]); the
    /// rest is checked as any plan's parameters.
    pub fn check_points(&self) -> Result<(), PlanError> {
        if self.points < MIN_CALIBRATION_POINTS {
            return Err(PlanError::Invalid {
                field: "points",
                message: format!(
                    "{} is below the {MIN_CALIBRATION_POINTS} points a calibration needs: on its 100 × 100 mm map fewer leave most points farther apart than the 5 mm neighbour radius, and the table would not depend on ω",
                    self.points
                ),
            });
        }
        Ok(())
    }
}

impl CalibrationTable {
    /// ω for a target SCR at (α, β) by interpolation on the table's
    /// monotone part (None when out of range or (α, β) not in the table).
    pub fn omega_for(&self, alpha: f64, beta: f64, target_scr: f64) -> Option<f64> {
        let rows: Vec<_> = self
            .rows
            .iter()
            .filter(|r| r.alpha == alpha && r.beta == beta)
            .copied()
            .collect();
        planning::calibration::omega_for_scr(&rows, target_scr)
    }
}

/// Measure the calibration table on the standard map (flat density 0.5,
/// horizontal direction, 100 × 100 mm).
pub fn calibrate(
    cfg: &CalibrationConfig,
    cancel: &AtomicBool,
) -> Result<CalibrationTable, PlanError> {
    let fabric = FabricSize::default();
    cfg.check_points()?;
    for &(a, b) in &cfg.alpha_beta {
        PlanParams {
            alpha: a,
            beta: b,
            ..Default::default()
        }
        .validate()?;
    }
    if let Some(&w) = cfg
        .omegas
        .iter()
        .find(|w| !(w.is_finite() && (0.0..=1.0).contains(*w)))
    {
        return Err(PlanError::Invalid {
            field: "omega",
            message: format!("{w} is outside [0, 1]"),
        });
    }
    let density =
        DensityMap::uniform(0.5, fabric).map_err(|e| PlanError::Sampling(e.to_string()))?;
    let direction = DirectionMap::uniform(Some([1.0, 0.0]), fabric)
        .map_err(|e| PlanError::Sampling(e.to_string()))?;
    let params = PlanParams {
        points: cfg.points,
        sampling: cfg.sampling,
        planner: cfg.planner,
        seed: cfg.seed,
        ..Default::default()
    };
    params.validate()?;
    let points = sample_points(&density, &params, cancel)?;
    let rows = planning::calibration::scr_rows(
        &points,
        &fabric,
        &direction,
        &params.planning_config(0.0),
        &cfg.alpha_beta,
        &cfg.omegas,
        cancel,
    )?;
    Ok(CalibrationTable {
        version: 1,
        map: "flat density 0.5, horizontal direction, 100x100 mm".to_string(),
        points: points.len(),
        sampling: cfg.sampling,
        planner: cfg.planner,
        seed: cfg.seed,
        rows,
    })
}

/// Points from the density map by `sampling::sample` (the sampler's
/// defaults apart from method, count and seed).
fn sample_points(
    density: &DensityMap,
    params: &PlanParams,
    cancel: &AtomicBool,
) -> Result<Vec<[f64; 2]>, PlanError> {
    let cfg = SampleConfig {
        method: params.sampling,
        points: params.points,
        seed: params.seed,
        ..Default::default()
    };
    match crate::sampling::sample(density, &cfg, &|_| {}, cancel) {
        Ok(out) => Ok(out.points),
        Err(SampleError::Cancelled) => Err(PlanError::Cancelled),
        Err(e) => Err(PlanError::Sampling(e.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_refuse_bad_values_by_name() {
        let field = |p: PlanParams| match p.validate() {
            Err(PlanError::Invalid { field, .. }) => field.to_string(),
            Err(PlanError::Planning(PlanningError::OutOfRange { field, .. })) => field.to_string(),
            Err(e) => format!("other: {e}"),
            Ok(()) => "ok".to_string(),
        };
        assert_eq!(field(PlanParams::default()), "ok");
        // What weighs only the thesis cost is refused under `length`.
        let length = || PlanParams {
            cost: CostKind::Length,
            ..Default::default()
        };
        assert_eq!(field(length()), "ok");
        for (p, f) in [
            (
                PlanParams {
                    omega: Some(0.5),
                    ..length()
                },
                "omega",
            ),
            (
                PlanParams {
                    omega_from_blue: true,
                    ..length()
                },
                "omega_from_blue",
            ),
            (
                PlanParams {
                    alpha: 50.0,
                    ..length()
                },
                "alpha",
            ),
            (
                PlanParams {
                    beta: 50.0,
                    ..length()
                },
                "beta",
            ),
        ] {
            assert_eq!(field(p), f);
        }
        for w in [f64::NAN, -0.1, 1.5] {
            assert_eq!(
                field(PlanParams {
                    omega: Some(w),
                    ..Default::default()
                }),
                "omega"
            );
        }
        assert_eq!(
            field(PlanParams {
                radius_mm: 0.0,
                ..Default::default()
            }),
            "radius_mm"
        );
        assert_eq!(
            field(PlanParams {
                points: 0,
                ..Default::default()
            }),
            "points"
        );
        assert_eq!(
            field(PlanParams {
                omega: Some(0.5),
                target_scr: Some(0.5),
                ..Default::default()
            }),
            "omega"
        );
        let e = serde_json::from_str::<PlanParams>(r#"{"planner":"forest"}"#).unwrap_err();
        assert!(e.to_string().contains("forest"), "{e}");
        let e = serde_json::from_str::<PlanParams>(r#"{"colour":1}"#).unwrap_err();
        assert!(e.to_string().contains("colour"), "{e}");
        let p: PlanParams = serde_json::from_str(r#"{"radius":3.5}"#).unwrap();
        assert_eq!(p.radius_mm, 3.5);
    }
}
