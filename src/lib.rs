//! gearuq: how uncertainty in a spur gear's parameters spreads into its vibration, as a CLI and a job service.
//!
//! The numerics live in the `gearuq-numerics` crate (re-exported here as [`model`], [`dynamics`] and [`uq`]);
//! this crate adds the layers around them:
//! - [`jobs`]: the job spec, its validation, the result document, and the runner that calls [`uq::solve`];
//! - [`store`]: the job store (SQLite or PostgreSQL);
//! - [`worker`]: the worker pool that claims and runs jobs;
//! - [`api`]: the HTTP service and its dashboard;
//! - [`auth`]: roles, principals and API token secrets;
//! - [`config`], [`cli`], [`bench`](mod@bench): flags, subcommands, the speed table.

pub use gearuq_numerics::{dynamics, model, uq};

pub mod api;
pub mod auth;
pub mod bench;
pub mod cli;
pub mod config;
pub mod jobs;
pub mod store;
pub mod worker;
