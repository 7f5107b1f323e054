//! Configuration of the service: flags with `GEARUQ_*` environment variables.

use clap::Args;

use crate::auth::AuthMode;
use crate::jobs::Limits;

/// Options of `gearuq serve` (and `gearuq worker`).
#[derive(Debug, Clone, Args)]
pub struct ServeConfig {
    /// Address to listen on.
    #[arg(long, env = "GEARUQ_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Database URL: `sqlite://PATH` (created if missing) or `postgres://USER@HOST/DB` (shared by processes).
    #[arg(long, env = "GEARUQ_DATABASE_URL", default_value = "sqlite://gearuq.db")]
    pub database_url: String,
    /// Jobs run at once (default: the number of cores; 0 runs no workers, the API only).
    #[arg(long, env = "GEARUQ_WORKERS")]
    pub workers: Option<usize>,
    /// Serve the API only; `gearuq worker` processes run the jobs (same as `--workers 0`).
    #[arg(long, env = "GEARUQ_NO_WORKERS")]
    pub no_workers: bool,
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
    /// Largest request body, bytes.
    #[arg(long, env = "GEARUQ_BODY_LIMIT", default_value_t = 256 * 1024)]
    pub body_limit: usize,
    /// Most queued jobs; past it a submission gets 429 with Retry-After.
    #[arg(long, env = "GEARUQ_MAX_QUEUE_DEPTH", default_value_t = 10_000)]
    pub max_queue_depth: u64,
    /// Seconds a worker's lease lasts without a heartbeat (heartbeats come every third of it).
    #[arg(long, env = "GEARUQ_LEASE_SECS", default_value_t = 30)]
    pub lease_secs: u64,
    /// Claims of a job before it fails for good (a crash or lost lease uses one).
    #[arg(long, env = "GEARUQ_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,
    /// Seconds an Idempotency-Key keeps naming its job.
    #[arg(long, env = "GEARUQ_IDEMPOTENCY_TTL_SECS", default_value_t = 86_400)]
    pub idempotency_ttl_secs: u64,
    /// Memory for decoded results kept to answer result requests fast, MiB.
    #[arg(long, env = "GEARUQ_RESULT_CACHE_MB", default_value_t = 256)]
    pub result_cache_mb: usize,
    /// Seconds to wait for running jobs to stop (and be requeued) on shutdown.
    #[arg(long, env = "GEARUQ_SHUTDOWN_GRACE_SECS", default_value_t = 10)]
    pub shutdown_grace_secs: u64,
    /// Days a finished job (and its result) is kept; older ones are purged (default: kept forever).
    #[arg(long, env = "GEARUQ_RETENTION_DAYS")]
    pub retention_days: Option<u32>,
    /// Seconds a client may take to send a request's headers; then the connection is closed.
    #[arg(long, env = "GEARUQ_HEADER_READ_TIMEOUT_SECS", default_value_t = 10)]
    pub header_read_timeout_secs: u64,
    /// Seconds an idle keep-alive connection is kept open between requests.
    #[arg(long, env = "GEARUQ_IDLE_TIMEOUT_SECS", default_value_t = 60)]
    pub idle_timeout_secs: u64,
    /// Seconds a client may take to send a request's body; then it gets 408.
    #[arg(long, env = "GEARUQ_BODY_READ_TIMEOUT_SECS", default_value_t = 30)]
    pub body_read_timeout_secs: u64,
    /// Most open HTTP connections; past it new ones wait in the listen backlog until one closes.
    #[arg(long, env = "GEARUQ_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// Who may call the API: `token` (a bearer token on every /v1 route and /metrics) or `none` (everyone is
    /// one anonymous admin; refused on a non-loopback address unless --allow-anonymous).
    #[arg(long, env = "GEARUQ_AUTH", value_enum, default_value = "none")]
    pub auth: AuthMode,
    /// Serve `--auth none` on a non-loopback address anyway: anyone who reaches it is an admin.
    #[arg(long, env = "GEARUQ_ALLOW_ANONYMOUS")]
    pub allow_anonymous: bool,
    /// Most queued plus running jobs of one principal; past it its submissions get 429 with Retry-After
    /// (default: no share, only --max-queue-depth).
    #[arg(long, env = "GEARUQ_MAX_ACTIVE_JOBS_PER_PRINCIPAL")]
    pub max_active_jobs_per_principal: Option<u64>,
    /// Failed authentications one client address may make per minute; past it its requests get 429 until
    /// the minute is over.
    #[arg(long, env = "GEARUQ_AUTH_FAILURES_PER_MINUTE", default_value_t = 20)]
    pub auth_failures_per_minute: u32,
}

impl ServeConfig {
    /// The defaults, as `gearuq serve` with no flags (`GEARUQ_*` variables still apply).
    pub fn defaults() -> Self {
        #[derive(clap::Parser)]
        struct Only {
            #[command(flatten)]
            config: ServeConfig,
        }
        <Only as clap::Parser>::try_parse_from(["gearuq"]).map(|o| o.config).expect("defaults parse")
    }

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

    /// Worker count: none with `--no-workers`, else the option, or the number of cores.
    pub fn worker_count(&self) -> usize {
        if self.no_workers {
            return 0;
        }
        self.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()))
    }
}

/// Options of `gearuq worker`: a process that only claims and runs jobs (no HTTP), next to `gearuq serve`
/// processes on the same database. The names and variables are `serve`'s, so one environment fits both.
#[derive(Debug, Clone, Args)]
pub struct WorkerConfig {
    /// Database URL; workers in other processes need PostgreSQL (`postgres://USER@HOST/DB`).
    #[arg(long, env = "GEARUQ_DATABASE_URL", default_value = "sqlite://gearuq.db")]
    pub database_url: String,
    /// Jobs run at once (default: the number of cores).
    #[arg(long, env = "GEARUQ_WORKERS")]
    pub workers: Option<usize>,
    /// Log filter (tracing's EnvFilter syntax).
    #[arg(long, env = "GEARUQ_LOG", default_value = "info")]
    pub log: String,
    /// Seconds a lease lasts without a heartbeat.
    #[arg(long, env = "GEARUQ_LEASE_SECS", default_value_t = 30)]
    pub lease_secs: u64,
    /// Seconds to wait for running jobs to stop (and be requeued) on shutdown.
    #[arg(long, env = "GEARUQ_SHUTDOWN_GRACE_SECS", default_value_t = 10)]
    pub shutdown_grace_secs: u64,
    /// Days a finished job (and its result) is kept; older ones are purged (default: kept forever).
    #[arg(long, env = "GEARUQ_RETENTION_DAYS")]
    pub retention_days: Option<u32>,
}

impl WorkerConfig {
    /// The service configuration a worker process runs with: its own options over `serve`'s defaults.
    pub fn serve_config(&self) -> ServeConfig {
        ServeConfig {
            database_url: self.database_url.clone(),
            workers: self.workers,
            no_workers: false,
            log: self.log.clone(),
            lease_secs: self.lease_secs,
            shutdown_grace_secs: self.shutdown_grace_secs,
            retention_days: self.retention_days,
            ..ServeConfig::defaults()
        }
    }
}
