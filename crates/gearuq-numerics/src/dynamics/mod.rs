//! Time integration of `M q'' + C q' + K_j q = F - K_j Qs`, the dynamic component of a linear system whose
//! stiffness switches between a few constant levels on a fixed integer-step schedule.
//!
//! [`newmark`] is the reference integrator, generic over the system's size (one 8-DOF sample or the coupled
//! Galerkin system); [`batch`] is the same scheme specialised for many small systems at once (Monte Carlo).
//! [`backlash`] is the reference integrator with a backlash mesh (teeth that separate), beside the linear one.

pub mod backlash;
pub mod batch;
pub mod newmark;
mod system;
pub(crate) mod trajectory;

pub use backlash::{integrate_backlash, BacklashIntegrator, BacklashSystem, BacklashTrajectory, Contact, MeshPoint};
pub use newmark::{integrate, Integrator};
pub use system::{LinearSystem, Schedule};

/// Why an integration stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// The effective stiffness of a level could not be factorised.
    #[error("the effective stiffness matrix of level {level} is singular")]
    Singular {
        /// The stiffness level whose effective stiffness is singular.
        level: usize,
    },
    /// The response became non-finite or grew past the divergence bound.
    #[error("the response diverged at step {step} (|q| = {magnitude:e}, bound {bound:e})")]
    Diverged {
        /// The step at which it was detected.
        step: usize,
        /// The largest |q| seen (NaN if non-finite).
        magnitude: f64,
        /// The divergence bound it passed.
        bound: f64,
    },
    /// The matrices do not fit together.
    #[error("inconsistent system: {0}")]
    Shape(String),
    /// The contact state of a backlash mesh did not settle within `solves` linear solves.
    #[error("the contact state of step {step} did not settle in {solves} solves")]
    ContactUnsettled {
        /// The step whose state did not settle.
        step: usize,
        /// The solves tried.
        solves: usize,
    },
    /// The caller asked to stop.
    #[error("cancelled")]
    Cancelled,
}

/// Newmark's average-acceleration constants (beta = 1/4, gamma = 1/2) for a step `dt`.
#[derive(Debug, Clone, Copy)]
pub struct NewmarkConstants {
    /// 1 / (beta dt^2)
    pub a0: f64,
    /// gamma / (beta dt)
    pub a1: f64,
    /// 1 / (beta dt)
    pub a2: f64,
}

impl NewmarkConstants {
    /// The constants for step `dt`.
    pub fn new(dt: f64) -> Self {
        const BETA: f64 = 0.25;
        const GAMMA: f64 = 0.5;
        NewmarkConstants { a0: 1.0 / (BETA * dt * dt), a1: GAMMA / (BETA * dt), a2: 1.0 / (BETA * dt) }
    }
}

/// How far the dynamic component may grow, in units of the system's static scale, before it counts as diverged.
///
/// A dynamic deflection ten times the static one means the teeth would have separated long before: the linear
/// model no longer describes the gear, so numbers past it are not worth reporting.
pub const DIVERGENCE_FACTOR: f64 = 10.0;
