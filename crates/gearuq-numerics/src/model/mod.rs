//! The one-stage spur gear of docs/MODEL.md: named parameters to the matrices of `M Q'' + C Q' + K(t) Q = F`.

mod gear;
mod modes;
mod params;

pub use gear::{
    gear_mesh, gear_system, output_by_name, schedule, Coordinate, GearModel, MeshContact, TimeGrid, COORDINATES,
    OUTPUTS,
};
pub use modes::natural_frequencies;
pub use params::{Domain, Parameter, ParameterSet, Variability};

/// Why a parameter set does not describe a gear the model can integrate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A parameter lies outside its domain.
    #[error("{parameter} = {value}: {reason}")]
    OutOfDomain {
        /// The parameter.
        parameter: Parameter,
        /// Its value.
        value: f64,
        /// Why it is outside.
        reason: String,
    },
    /// The static problem has no unique solution.
    #[error("the static stiffness matrix is singular beyond its rigid-body mode")]
    SingularStatics,
}
