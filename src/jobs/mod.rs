//! Jobs: the spec clients send (parsing and validation), and the runner that turns a valid spec into calls of
//! the numerics and a [`JobResult`]. No HTTP or SQL here either: the CLI and the service both use this layer.

pub mod quantities;
pub mod result;
pub mod runner;
mod schema;
mod sensitivity;
pub mod spec;
pub mod sweep;
pub mod sweep_result;
mod validate;

pub use result::{IndicesResult, JobResult, QuantityResult, SensitivityResult, SeriesResult, SolverResult};
pub use runner::{run_block, run_job, BlockError, JobControl, RunError, SampleBlocks};
pub use spec::{
    DistributionSpec, JobSpec, Limits, MeshContactSpec, ModelSpec, QuantitySpec, SolverSpec, StabilityScheme,
    SweepSpacing, SweepSpec, TimeSpec, UncertainSpec, WindowSpec, DEFAULT_BACKLASH,
};
pub use sweep::{assemble as assemble_sweep, run_point};
pub use sweep_result::{PointResult, SweepQuantity, SweepResult};
/// The JSON kind of a value for messages ("a string", "null"), as the validator words it.
pub(crate) use validate::kind as json_kind;
pub use validate::{parse_spec, validate_gear, validate_value, FieldError, PRESETS};
