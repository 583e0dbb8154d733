//! The job kinds this build can run: adapters from the library's long
//! computations (inverse design, calibration, planning) to [`JobRunner`].
//!
//! Each adapter validates a request completely, runs the library function
//! with the job's progress callback, cancel flag and checkpoints, and turns
//! its outputs into artefacts. Not here: the computations themselves.

use super::runner::JobRunner;
use std::sync::Arc;

/// Every kind available in this build, for the service.
pub fn available() -> Vec<Arc<dyn JobRunner>> {
    Vec::new()
}
