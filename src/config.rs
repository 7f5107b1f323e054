//! Configuration of the service: flags with `GEARUQ_*` environment variables.

use clap::Args;

use crate::jobs::Limits;

/// Options of `gearuq serve` (and `gearuq worker`).
#[derive(Debug, Clone, Args)]
pub struct ServeConfig {
    /// Address to listen on.
    #[arg(long, env = "GEARUQ_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Database URL (`sqlite://PATH`, created if missing).
    #[arg(long, env = "GEARUQ_DATABASE_URL", default_value = "sqlite://gearuq.db")]
    pub database_url: String,
    /// Jobs run at once (default: the number of cores).
    #[arg(long, env = "GEARUQ_WORKERS")]
    pub workers: Option<usize>,
    /// Log filter (tracing's EnvFilter syntax).
    #[arg(long, env = "GEARUQ_LOG", default_value = "info")]
    pub log: String,
    /// Most Monte Carlo samples in one solver.
    #[arg(long, env = "GEARUQ_MAX_SAMPLES", default_value_t = Limits::default().max_samples)]
    pub max_samples: u64,
    /// Most time steps in a job.
    #[arg(long, env = "GEARUQ_MAX_STEPS", default_value_t = Limits::default().max_steps)]
    pub max_steps: u64,
    /// Most sample-steps in one job.
    #[arg(long, env = "GEARUQ_MAX_SAMPLE_STEPS", default_value_t = Limits::default().max_sample_steps)]
    pub max_sample_steps: u64,
    /// Largest coupled Galerkin system.
    #[arg(long, env = "GEARUQ_MAX_GALERKIN_SIZE", default_value_t = Limits::default().max_galerkin_size)]
    pub max_galerkin_size: u64,
}

impl ServeConfig {
    /// The job size limits these options set.
    pub fn limits(&self) -> Limits {
        Limits {
            max_samples: self.max_samples,
            max_steps: self.max_steps,
            max_sample_steps: self.max_sample_steps,
            max_galerkin_size: self.max_galerkin_size,
            ..Limits::default()
        }
    }

    /// Worker count: the option, or the number of cores.
    pub fn worker_count(&self) -> usize {
        self.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()))
    }
}
