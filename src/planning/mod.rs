//! Planning: from points (mm) and a direction map to a stitch network and
//! its needle walk (thesis §3.1.2–3.1.9).
//!
//! [`plan_stitches`] builds the candidate graph ([`graph`]: radius
//! neighbours from the [`spatial`] grid, no-go [`boundary`] filtering,
//! bridges between components), runs the chosen planner ([`tree`]:
//! Algorithms 1 and 2; [`tsp`]: greedy + 2-opt + Or-opt, iterated with kicks) on the chosen
//! [`cost`], and turns the result into needle events ([`walk`]) under the
//! machine's limits. Everything is deterministic for a seed.
//!
//! Not here: sampling points from a density map (`sampling`), statistics
//! and pictures (`analysis`), plan.json and the CLI/service entry point
//! (`pipeline`), machine files (`export`).

pub mod boundary;
pub mod calibration;
pub mod cost;
pub mod graph;
pub mod linkcut;
pub mod spatial;
pub mod tree;
pub mod tsp;
pub mod walk;

pub use boundary::{Boundaries, BoundaryError};
pub use cost::CostKind;
pub use walk::WalkReport;

use crate::maps::{DirectionMap, FabricSize};
use crate::needle::{MachineLimits, NeedleEvent};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicBool;

/// Which planner builds the stitch network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Planner {
    /// Best-first tree (Algorithm 1) + cleanup (Algorithm 2), Euler walk.
    #[default]
    Tree,
    /// Greedy tour + 2-opt + Or-opt + seeded double-bridge kicks, sewn as a path.
    Tsp,
}

impl std::str::FromStr for Planner {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tree" => Ok(Planner::Tree),
            "tsp" => Ok(Planner::Tsp),
            _ => Err(format!("unknown planner `{s}`; known: tree, tsp")),
        }
    }
}

/// How a planned edge is sewn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EdgeKind {
    Stitch,
    /// A move the machine cannot sew (too long or over a boundary): a trimmed jump.
    Jump,
}

/// One planned edge, from its start (tree parent / path predecessor) to its end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanEdge {
    pub from: usize,
    pub to: usize,
    pub kind: EdgeKind,
}

/// Where ω comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OmegaSource {
    /// One ω everywhere.
    Global(f64),
    /// Per point from the direction map's blue channel.
    FromBlue,
}

/// Everything the planners need besides the points.
#[derive(Debug, Clone)]
pub struct PlanningConfig {
    pub planner: Planner,
    pub cost: CostKind,
    pub alpha: f64,
    pub beta: f64,
    pub omega: OmegaSource,
    pub radius_mm: f64,
    /// Candidate stitches per point (the nearest within the radius).
    pub max_neighbours: usize,
    pub boundaries: Vec<Vec<[f64; 2]>>,
    pub limits: MachineLimits,
    pub seed: u64,
    /// Algorithm 2: `None` = the thesis' rule (only for fully anisotropic
    /// plans: thesis cost, global ω = 0).
    pub cleanup: Option<bool>,
}

impl Default for PlanningConfig {
    fn default() -> Self {
        PlanningConfig {
            planner: Planner::Tree,
            cost: CostKind::Thesis,
            alpha: cost::DEFAULT_ALPHA,
            beta: cost::DEFAULT_BETA,
            omega: OmegaSource::Global(0.0),
            radius_mm: 5.0,
            max_neighbours: 32,
            boundaries: Vec::new(),
            limits: MachineLimits::default(),
            seed: 0,
            cleanup: None,
        }
    }
}

/// Why planning failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanningError {
    #[error("{field}: {} is outside {range}", crate::fields::number(*.value))]
    OutOfRange {
        field: &'static str,
        value: f64,
        range: &'static str,
    },
    #[error("points[{index}]: ({x}, {y}) mm is not strictly inside the {w}x{h} mm fabric")]
    PointOutside {
        index: usize,
        x: f64,
        y: f64,
        w: f64,
        h: f64,
    },
    #[error("points: {count} points, more than the limit of {limit}")]
    TooManyPoints { count: usize, limit: usize },
    #[error("points: no points to plan")]
    NoPoints,
    #[error(transparent)]
    Boundary(#[from] BoundaryError),
    #[error("limits: {0}")]
    Limits(#[from] crate::needle::LimitError),
    /// A stitch tree through more than two points needs two stitches at
    /// some point; `max_degree` is what the penetration limit left (the
    /// pipeline never asks for less than two, so only a direct caller of
    /// the tree planner sees this).
    #[error(
        "max_penetrations: a stitch tree through {points} points needs at least 2 stitches at a point, but the limit allows {max_degree}; raise max_penetrations to 4 or more, or use the tsp planner"
    )]
    DegreeCap { max_degree: usize, points: usize },
    #[error("cancelled")]
    Cancelled,
    #[error("internal planner error: {0}")]
    Internal(String),
}

/// Most points planned at once.
pub const MAX_POINTS: usize = 1_000_000;

/// A planned stitch network and its needle walk.
#[derive(Debug, Clone)]
pub struct StitchPlan {
    pub planner: Planner,
    /// Edges: for a tree, parent→child (a spanning tree); for a TSP, the
    /// path in order.
    pub edges: Vec<PlanEdge>,
    /// Tree root, or the path's first point.
    pub root: usize,
    /// The TSP visiting order (None for a tree).
    pub order: Option<Vec<usize>>,
    pub needle_events: Vec<NeedleEvent>,
    pub walk: WalkReport,
    /// Unit axis at each point (None = isotropic), as the planner saw it.
    pub axis: Vec<Option<[f64; 2]>>,
    pub omega: Vec<f64>,
    /// Bridges needed to join the radius graph's components.
    pub bridges: usize,
    pub candidate_edges: usize,
    /// Tree only: off-direction stitches after growth and replaced by cleanup.
    pub off_direction_before_cleanup: usize,
    pub cleanup_replaced: usize,
}

impl PlanningConfig {
    /// Check every field; errors name the field and its range.
    pub fn validate(&self) -> Result<(), PlanningError> {
        let range = |field, value: f64, ok: bool, range| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(PlanningError::OutOfRange {
                    field,
                    value,
                    range,
                })
            }
        };
        range(
            "radius_mm",
            self.radius_mm,
            self.radius_mm > 0.0 && self.radius_mm <= 100.0,
            "(0, 100] mm",
        )?;
        range(
            "alpha",
            self.alpha,
            self.alpha >= 1.0 && self.alpha <= 1e6,
            "[1, 1e6]",
        )?;
        range(
            "beta",
            self.beta,
            self.beta >= 1.0 && self.beta <= 1e6,
            "[1, 1e6]",
        )?;
        if let OmegaSource::Global(w) = self.omega {
            range("omega", w, (0.0..=1.0).contains(&w), "[0, 1]")?;
        }
        let k = self.max_neighbours as f64;
        range(
            "max_neighbours",
            k,
            (1..=256).contains(&self.max_neighbours),
            "1..=256",
        )?;
        self.limits.validate_for_planning()?;
        Boundaries::new(&self.boundaries)?;
        Ok(())
    }
}

/// Check points: finite, strictly inside the fabric, not too many.
pub fn check_points(points: &[[f64; 2]], fabric: &FabricSize) -> Result<(), PlanningError> {
    if points.is_empty() {
        return Err(PlanningError::NoPoints);
    }
    if points.len() > MAX_POINTS {
        return Err(PlanningError::TooManyPoints {
            count: points.len(),
            limit: MAX_POINTS,
        });
    }
    for (index, p) in points.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite() && fabric.contains_strictly(p[0], p[1])) {
            return Err(PlanningError::PointOutside {
                index,
                x: p[0],
                y: p[1],
                w: fabric.width_mm,
                h: fabric.height_mm,
            });
        }
    }
    Ok(())
}

/// Per-point axis and ω from the direction map (isotropic everywhere
/// without one; ω = 1 at isotropic points).
pub fn point_field(
    points: &[[f64; 2]],
    direction: Option<&DirectionMap>,
    omega: OmegaSource,
) -> (Vec<Option<[f64; 2]>>, Vec<f64>) {
    points
        .iter()
        .map(|p| {
            let (axis, blue) = match direction {
                Some(m) => {
                    let d = m.sample(p[0], p[1]);
                    (d.axis, d.omega)
                }
                None => (None, 1.0),
            };
            let w = match (axis, omega) {
                (None, _) => 1.0,
                (Some(_), OmegaSource::Global(w)) => w,
                (Some(_), OmegaSource::FromBlue) => blue,
            };
            (axis, w)
        })
        .unzip()
}

/// Plan stitches through `points` (mm, inside `fabric`) following
/// `direction`, and walk them into needle events.
pub fn plan_stitches(
    points: &[[f64; 2]],
    fabric: &FabricSize,
    direction: Option<&DirectionMap>,
    cfg: &PlanningConfig,
    cancel: &AtomicBool,
) -> Result<StitchPlan, PlanningError> {
    cfg.validate()?;
    check_points(points, fabric)?;
    let boundaries = Boundaries::new(&cfg.boundaries)?;
    let n = points.len();
    let (axis, omega) = point_field(points, direction, cfg.omega);
    let model = cost::CostModel {
        kind: cfg.cost,
        ln_alpha: cfg.alpha.ln(),
        ln_beta: cfg.beta.ln(),
        axis: axis.clone(),
        omega: omega.clone(),
    };
    let grid = spatial::Grid::new(points, 2.0);
    let nb = graph::neighbours(
        points,
        &grid,
        cfg.radius_mm,
        cfg.max_neighbours,
        &boundaries,
        cancel,
    )?;
    let bridges = graph::bridges(points, &nb, &boundaries, cfg.limits.max_stitch_mm);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let start = rng.random_range(0..n);
    let lim = cfg.limits;
    let mut plan = StitchPlan {
        planner: cfg.planner,
        edges: Vec::new(),
        root: start,
        order: None,
        needle_events: Vec::new(),
        walk: WalkReport::default(),
        axis,
        omega,
        bridges: bridges.len(),
        candidate_edges: nb.edge_count(),
        off_direction_before_cleanup: 0,
        cleanup_replaced: 0,
    };
    match cfg.planner {
        Planner::Tree => {
            let cleanup = cfg
                .cleanup
                .unwrap_or(cfg.cost == CostKind::Thesis && cfg.omega == OmegaSource::Global(0.0));
            // Each tree edge is one arrival at each end; keep two
            // penetrations for lock stitches.
            let max_degree = (lim.max_penetrations as usize).saturating_sub(2).max(2);
            let out = tree::plan_tree(
                &tree::TreeInput {
                    points,
                    nb: &nb,
                    bridges: &bridges,
                    cost: &model,
                    start,
                    max_degree,
                    cleanup,
                },
                cancel,
            )?;
            let (ev, rep) = walk::walk_tree(points, out.root, &out.edges, &lim);
            plan.edges = out.edges;
            plan.root = out.root;
            plan.needle_events = ev;
            plan.walk = rep;
            plan.off_direction_before_cleanup = out.off_direction_before;
            plan.cleanup_replaced = out.replaced;
        }
        Planner::Tsp => {
            // Tour neighbours need not stop at the stitch radius: a 2-opt
            // move may join points a little further apart.
            let near = tsp::near_lists(
                points,
                &grid,
                10,
                cfg.radius_mm.max(lim.max_stitch_mm),
                &boundaries,
            );
            let out = tsp::plan_tsp(
                &tsp::TspInput {
                    points,
                    grid: &grid,
                    nb: &nb,
                    near: &near,
                    cost: &model,
                    boundaries: &boundaries,
                    start,
                    sew_within: lim.max_stitch_mm.max(cfg.radius_mm),
                    kicks: tsp::default_kicks(n),
                    seed: cfg.seed,
                },
                cancel,
            )?;
            let (ev, rep) = walk::walk_path(points, &out.order, &out.edges, &lim);
            plan.root = out.order[0];
            plan.edges = out.edges;
            plan.order = Some(out.order);
            plan.needle_events = ev;
            plan.walk = rep;
        }
    }
    Ok(plan)
}
