//! Inverse design: from a wanted behaviour of the embroidered cloth to the
//! density and direction maps that produce it (thesis §3.2.2–3.2.5).
//!
//! The optimizers live here — CMA-ES ([`cmaes`], with pycma's bound
//! transformation in [`bounds`]) — together with the map space they search.
//! This module does not simulate cloth, plan stitches or read files: it
//! calls `sim` and the planning pipeline, and the CLI and the job runner
//! decide where results go.

pub mod bounds;
pub mod cmaes;
mod eigen;

pub use bounds::{BoundsError, BoxBounds};
pub use cmaes::{
    Best, CmaConfig, CmaError, CmaParams, CmaState, CovarianceModel, MinimizeOutcome, StepRule,
    StopReason, Termination, minimize,
};
