//! The HTTP service: the axum router of API.md, the worker pool, start-up and graceful shutdown.
//!
//! [`serve`] runs on a listener it is given and stops when a future completes, so tests bind `127.0.0.1:0`
//! and stop it cleanly; [`serve_blocking`] is the CLI's entry point.

pub mod dashboard;
pub mod error;
mod extract;
mod handlers;
pub mod metrics;
mod openapi;
pub mod results;
mod workers;

use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::DefaultBodyLimit;
use axum::http::{header, HeaderName, HeaderValue, Request};
use axum::Router;
use tokio::sync::{watch, Notify};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use uuid::Uuid;

use crate::config::{ServeConfig, WorkerConfig};
use crate::jobs::Limits;
use crate::store::{self, Backend, JobStore, StoreError};

pub use error::{ApiError, Problem};

/// Why the service could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The store could not be opened or migrated.
    #[error("store: {0}")]
    Store(#[from] StoreError),
    /// The listener failed.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
}

/// The settings the handlers and workers read.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Job size limits.
    pub limits: Limits,
    /// Largest request body, bytes.
    pub body_limit: usize,
    /// Most queued jobs.
    pub max_queue_depth: u64,
    /// Lease length.
    pub lease: Duration,
    /// Claims before a job fails.
    pub max_attempts: u32,
    /// Idempotency key lifetime.
    pub idempotency_ttl: Duration,
    /// Jobs run at once.
    pub workers: usize,
    /// Wait for running jobs on shutdown.
    pub shutdown_grace: Duration,
}

impl Settings {
    /// The settings a configuration gives.
    pub fn from_config(config: &ServeConfig) -> Settings {
        Settings {
            limits: config.limits(),
            body_limit: config.body_limit,
            max_queue_depth: config.max_queue_depth,
            lease: Duration::from_secs(config.lease_secs.max(1)),
            max_attempts: config.max_attempts.max(1),
            idempotency_ttl: Duration::from_secs(config.idempotency_ttl_secs),
            workers: config.worker_count(),
            shutdown_grace: Duration::from_secs(config.shutdown_grace_secs),
        }
    }
}

/// What every handler and worker shares.
pub struct Shared {
    /// The job store.
    pub store: Arc<dyn JobStore>,
    /// Settings.
    pub settings: Settings,
    /// Counters for `/metrics`.
    pub metrics: metrics::Metrics,
    /// Decoded results.
    pub cache: results::ResultCache,
    /// Woken on every submission so idle workers claim at once.
    pub wake: Notify,
    /// Cancel flags of the jobs running in this process.
    pub running: Mutex<HashMap<Uuid, Arc<AtomicBool>>>,
    /// Set once shutdown began.
    pub stopping: AtomicBool,
    /// Flips to true when shutdown begins (SSE streams end on it).
    pub stop: watch::Receiver<bool>,
    /// This process's lease owner name.
    pub owner: String,
    /// The OpenAPI document, serialised.
    pub openapi_json: std::sync::OnceLock<String>,
}

/// The state handlers receive.
pub type AppState = Arc<Shared>;

/// The OpenAPI document's frame; paths come from the router.
#[derive(OpenApi)]
#[openapi(
    info(title = "gearuq", description = "Uncertainty propagation through spur gear dynamics: the job service."),
    tags((name = "jobs", description = "Submit, follow and fetch jobs"), (name = "service", description = "Health, metrics, presets"))
)]
struct ApiDoc;

/// The API routes with their OpenAPI document (one source, so they cannot drift).
pub fn api_router() -> (Router<AppState>, utoipa::openapi::OpenApi) {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(utoipa_axum::routes!(handlers::submit_job, handlers::list_jobs))
        .routes(utoipa_axum::routes!(handlers::get_job))
        .routes(utoipa_axum::routes!(handlers::get_result))
        .routes(utoipa_axum::routes!(handlers::get_result_csv))
        .routes(utoipa_axum::routes!(handlers::cancel_job))
        .routes(utoipa_axum::routes!(handlers::job_events))
        .routes(utoipa_axum::routes!(handlers::preset))
        .routes(utoipa_axum::routes!(handlers::healthz))
        .routes(utoipa_axum::routes!(handlers::metrics))
        .routes(utoipa_axum::routes!(handlers::openapi_json))
        .split_for_parts()
}

/// The OpenAPI document (JSON) of a service with the default limits (`openapi/openapi.json`).
pub fn openapi() -> serde_json::Value {
    openapi::served(api_router().1, &Limits::default())
}

/// The whole application: API, dashboard, fallbacks, and the middleware stack.
pub fn app(state: AppState) -> Router {
    let (api, doc) = api_router();
    let doc = openapi::served(doc, &state.settings.limits);
    let _ = state.openapi_json.set(serde_json::to_string_pretty(&doc).unwrap_or_default());
    let request_id = HeaderName::from_static("x-request-id");
    // API answers change (a job's status, an unfinished result): none is stored by caches unless its handler
    // says otherwise (a finished result is immutable).
    let no_store = SetResponseHeaderLayer::if_not_present(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    api.layer(no_store)
        .merge(dashboard::router())
        .fallback(handlers::no_route)
        .method_not_allowed_fallback(handlers::method_not_allowed)
        .layer(DefaultBodyLimit::max(state.settings.body_limit))
        // gzip, br or zstd as the client asks; tower-http's default predicate leaves out bodies under 32 bytes,
        // images and `text/event-stream` (so the SSE stream is never buffered by an encoder).
        .layer(CompressionLayer::new())
        .layer(axum::middleware::map_response(results::tag_coding))
        .layer(CatchPanicLayer::custom(handlers::panic_response))
        .layer(PropagateRequestIdLayer::new(request_id.clone()))
        .layer(TraceLayer::new_for_http().make_span_with(|req: &Request<_>| {
            let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("-");
            tracing::info_span!("request", method = %req.method(), uri = %req.uri(), request_id = %id)
        }))
        .layer(SetRequestIdLayer::new(request_id, MakeRequestUuid))
        .with_state(state)
}

/// Opens the store and returns jobs whose worker died to the queue. On SQLite a starting process assumes it
/// is the only one and takes back every running job; on PostgreSQL other processes' live leases are theirs,
/// so only expired ones are taken back.
async fn open_store(config: &ServeConfig) -> Result<Arc<dyn JobStore>, ServeError> {
    let store = store::open(&config.database_url).await?;
    let recovered = store.reclaim(store.backend() == Backend::Sqlite).await?;
    if recovered > 0 {
        tracing::warn!(recovered, "jobs left running by a stopped process were returned to the queue");
    }
    Ok(store)
}

/// The state one process shares between its handlers and workers.
fn shared(config: &ServeConfig, store: Arc<dyn JobStore>, stop: watch::Receiver<bool>) -> AppState {
    Arc::new(Shared {
        store,
        metrics: metrics::Metrics::default(),
        cache: results::ResultCache::new(config.result_cache_mb.saturating_mul(1 << 20)),
        wake: Notify::new(),
        running: Mutex::default(),
        stopping: AtomicBool::new(false),
        stop,
        owner: format!("{}-{}", std::process::id(), Uuid::new_v4().simple()),
        openapi_json: Default::default(),
        settings: Settings::from_config(config),
    })
}

/// Runs the service on `listener` until `shutdown` completes: opens and migrates the store, returns jobs
/// left running by a dead process to the queue, serves HTTP and runs the workers (none with `--no-workers`);
/// on shutdown stops claiming, drains HTTP, and requeues what could not finish.
pub async fn serve(
    config: ServeConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let store = open_store(&config).await?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let state = shared(&config, store, stop_rx.clone());
    let dispatcher = tokio::spawn(workers::run(state.clone(), stop_rx));
    let addr = listener.local_addr()?;
    tracing::info!(%addr, workers = state.settings.workers, "gearuq serving");
    let app = app(state.clone());
    let stopping = state.clone();
    let result = axum::serve(listener, app)
        .with_graceful_shutdown(async move {
            shutdown.await;
            tracing::info!("shutting down: no new claims, draining HTTP, requeueing unfinished jobs");
            stopping.stopping.store(true, Ordering::SeqCst);
            let _ = stop_tx.send(true);
        })
        .await;
    if let Err(e) = dispatcher.await {
        tracing::error!(error = %e, "the worker pool ended abnormally");
    }
    result?;
    Ok(())
}

/// Runs workers only (`gearuq worker`) until `shutdown` completes, then requeues what could not finish.
pub async fn work(config: WorkerConfig, shutdown: impl Future<Output = ()> + Send + 'static) -> Result<(), ServeError> {
    let config = config.serve_config();
    let store = open_store(&config).await?;
    if store.backend() == Backend::Sqlite {
        tracing::warn!("a worker on SQLite shares the file with processes on this machine only");
    }
    let (stop_tx, stop_rx) = watch::channel(false);
    let state = shared(&config, store, stop_rx.clone());
    tracing::info!(workers = state.settings.workers, owner = %state.owner, "gearuq worker running");
    let dispatcher = tokio::spawn(workers::run(state.clone(), stop_rx));
    shutdown.await;
    tracing::info!("shutting down: no new claims, requeueing unfinished jobs");
    state.stopping.store(true, Ordering::SeqCst);
    let _ = stop_tx.send(true);
    if let Err(e) = dispatcher.await {
        tracing::error!(error = %e, "the worker pool ended abnormally");
    }
    Ok(())
}

/// Starts the service from the command line and blocks until SIGTERM or Ctrl-C.
pub fn serve_blocking(config: ServeConfig) -> std::process::ExitCode {
    block_on_cli(&config.log.clone(), async move {
        let listener = tokio::net::TcpListener::bind(&config.addr)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", config.addr))?;
        serve(config, listener, shutdown_signal()).await.map_err(|e| e.to_string())
    })
}

/// Starts a worker-only process from the command line and blocks until SIGTERM or Ctrl-C.
pub fn work_blocking(config: WorkerConfig) -> std::process::ExitCode {
    block_on_cli(&config.log.clone(), async move { work(config, shutdown_signal()).await.map_err(|e| e.to_string()) })
}

/// Sets up logging and a runtime, runs `main` on it, and turns its error into exit code 1.
fn block_on_cli(log: &str, main: impl Future<Output = Result<(), String>> + Send + 'static) -> std::process::ExitCode {
    let filter =
        tracing_subscriber::EnvFilter::try_new(log).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
    let runtime = match tokio::runtime::Builder::new_multi_thread().enable_all().build() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return std::process::ExitCode::from(1);
        }
    };
    match runtime.block_on(main) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(1)
        }
    }
}

/// Completes on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}
