//! gearuq: how uncertainty in a spur gear's parameters spreads into its vibration.
//!
//! - [`model`]: the gear of MODEL.md, named parameters to matrices.
//! - [`dynamics`]: Newmark time integration, generic over the system's size.
//! - [`uq`]: distributions, polynomial bases, quadrature, and the solvers (PC, Monte Carlo, collocation).
//!
//! The numerics above do no I/O. The service layers call them through [`uq::solve`] only.

pub mod api;
pub mod bench;
pub mod cli;
pub mod config;
pub mod dynamics;
pub mod jobs;
pub mod model;
pub mod store;
pub mod uq;
