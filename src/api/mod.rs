//! The HTTP service (placeholder until the service lands).

pub mod dashboard;

use crate::config::ServeConfig;

/// Starts the service and blocks until it stops.
pub fn serve_blocking(_config: ServeConfig) -> std::process::ExitCode {
    eprintln!("the service is not built yet");
    std::process::ExitCode::from(1)
}
