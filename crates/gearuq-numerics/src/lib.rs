//! The numerics of gearuq: how uncertainty in a spur gear's parameters spreads into its vibration.
//!
//! - [`model`]: the one-stage spur gear, named parameters to the matrices of `M Q'' + C Q' + K(t) Q = F`.
//! - [`dynamics`]: Newmark time integration, of one system of any size or of many 8-DOF systems at once.
//! - [`uq`]: distributions, polynomial bases, quadrature, and the solvers (polynomial chaos, Monte Carlo,
//!   collocation, adaptive collocation, Floquet stability).
//!
//! This crate does no I/O and depends on no service crate: the compiler keeps that layer rule. Callers come in
//! through [`uq::solve`] (and, for Monte Carlo runs split over processes, [`uq::monte_carlo`]'s block
//! functions).

pub mod dynamics;
pub mod model;
pub mod uq;
