//! anistitch: programs how fabric stretches.
//!
//! From a density map and a direction map it plans embroidery stitches and
//! writes the files embroidery machines run; from a wanted physical
//! behaviour it finds those maps itself. See ARCHITECTURE.md for the map of
//! the code and its invariants.
//!
//! The library is pure: it takes bytes and values, never reads files, never
//! talks HTTP, and every random choice takes a seed.

pub mod analysis;
pub mod api;
pub mod design;
pub mod export;
pub mod fields;
pub mod jobs;
pub mod maps;
pub mod needle;
pub mod pipeline;
pub mod plan_run;
pub mod planning;
pub mod sampling;
pub mod sim;

pub use export::{
    ExportConfig, ExportError, Exported, Format, SafetyReport, export, safety_report,
};
pub use maps::{DecodeLimits, DensityMap, Direction, DirectionMap, FabricSize, MapError, MapKind};
pub use needle::{MachineLimits, NeedleEvent, NeedleKind};
pub use pipeline::{PlanDocument, PlanError, PlanParams};
pub use sampling::{
    SampleConfig, SampleError, SampleOutput, SampleProgress, SamplingMethod, sample,
};
