//! Inverse design: from a wanted behaviour of the embroidered cloth to the
//! density and direction maps that produce it (thesis §3.2.2–3.2.5).
//!
//! The pieces: the map space of DCT weights ([`dct`]), CMA-ES ([`cmaes`],
//! with pycma's bound transformation in [`bounds`]), projected L-BFGS for
//! adjoint gradients ([`lbfgs`]) and the loop that drives either over a
//! [`Problem`] with progress, checkpoints and cancellation ([`optimize`]),
//! objectives as data with the table and cube presets ([`objective`]) and
//! the outputs of a run ([`report`]).
//! This module does not simulate cloth, plan stitches or read files: it
//! calls `sim` and the planning pipeline, and the CLI and the job runner
//! decide where results go.

pub mod bounds;
pub mod cmaes;
pub mod dct;
mod eigen;
pub mod lbfgs;
pub mod objective;
pub mod optimize;
pub mod report;

pub use bounds::{BoundsError, BoxBounds};
pub use cmaes::{
    Best, CmaConfig, CmaError, CmaParams, CmaState, CovarianceModel, MinimizeOutcome, StepRule,
    StopReason, Termination, minimize,
};
pub use dct::{Channel, DesignMaps, MapSpace, MapSpaceError};
pub use lbfgs::{LbfgsConfig, LbfgsState, LbfgsStop};
pub use objective::{DesignProblem, DesignScenario, Evaluation, ObjectiveError, Term};
pub use optimize::{
    Checkpoint, GenerationRecord, Hooks, Method, OptimizeConfig, OptimizeError, OptimizeOutcome,
    Problem, Progress, optimize,
};
pub use report::{DesignReport, OutputFile};
