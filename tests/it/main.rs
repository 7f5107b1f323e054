//! Every integration suite in one test binary, so the crate is linked once instead of once per suite.
//! A module per suite; `common` holds what several suites share (a test server, processes, fixtures).
//!
//! Run one suite with a filter: `cargo test --test it service_jobs::`.

mod common;

mod jobs_draws;
mod layers;
mod numerics;
mod openapi_snapshot;
mod service_auth;
mod service_backlash;
mod service_bad_input;
mod service_connections;
mod service_crash;
mod service_delete;
mod service_http;
mod service_jobs;
mod service_lease;
mod service_load;
mod service_multiprocess;
mod service_sensitivity;
mod service_storage_faults;
mod service_sweep;
mod spec_fuzz;
mod store_contract;
mod store_sqlite_locks;
mod store_stalled_transaction;
mod toolchain;
mod truth;
mod umbridge;
mod uq_adaptive;
mod uq_distributions;
mod uq_sampling;
mod uq_sensitivity;
mod uq_sensitivity_qoi;
