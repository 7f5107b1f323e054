//! The HTTP service: the axum router of docs/API.md, start-up and graceful shutdown. The jobs run in the worker
//! pool of [`crate::worker`], which this process starts next to the router (with no workers under
//! `--no-workers`).
//!
//! [`serve`] runs on a listener it is given and stops when a future completes, so tests bind `127.0.0.1:0`
//! and stop it cleanly; `gearuq serve` (in [`crate::cli`]) runs it until a signal.

pub mod auth;
mod conn;
pub mod dashboard;
mod delete;
pub mod error;
mod extract;
mod handlers;
pub mod metrics;
mod openapi;
pub mod results;
mod sweep_csv;
pub mod umbridge;

use std::future::Future;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use axum::extract::DefaultBodyLimit;
use axum::http::{header, HeaderName, HeaderValue, Request};
use axum::Router;
use tokio::sync::watch;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use uuid::Uuid;

use crate::config::ServeConfig;
use crate::jobs::{JobResult, Limits};
use crate::store::{JobStore, StoreError};
use crate::worker::{self, Observer, Pool};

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
    /// `--auth none` on an address others can reach, without `--allow-anonymous`.
    #[error(
        "refusing to serve without authentication on {0}, which is not a loopback address: start with \
         `--auth token` (GEARUQ_AUTH=token) and give clients tokens made with `gearuq token create`, or pass \
         `--allow-anonymous` (GEARUQ_ALLOW_ANONYMOUS=true) to let anyone who reaches it act as an admin"
    )]
    Anonymous(std::net::SocketAddr),
}

/// The settings the handlers read (the workers' are [`worker::Settings`]).
#[derive(Debug, Clone)]
pub struct Settings {
    /// Job size limits.
    pub limits: Limits,
    /// Largest request body, bytes.
    pub body_limit: usize,
    /// Most queued jobs.
    pub max_queue_depth: u64,
    /// Claims before a job fails.
    pub max_attempts: u32,
    /// Idempotency key lifetime.
    pub idempotency_ttl: Duration,
    /// Most time to receive a request body (then 408).
    pub body_read_timeout: Duration,
    /// Most queued plus running jobs of one principal.
    pub max_active_per_principal: Option<u64>,
}

impl Settings {
    /// The settings a configuration gives.
    pub fn from_config(config: &ServeConfig) -> Settings {
        Settings {
            limits: config.limits(),
            body_limit: config.body_limit,
            max_queue_depth: config.max_queue_depth,
            max_attempts: config.max_attempts.max(1),
            idempotency_ttl: Duration::from_secs(config.idempotency_ttl_secs),
            body_read_timeout: Duration::from_secs(config.body_read_timeout_secs.max(1)),
            max_active_per_principal: config.max_active_jobs_per_principal,
        }
    }
}

/// What every handler shares.
pub struct Shared {
    /// The job store.
    pub store: Arc<dyn JobStore>,
    /// This process's worker pool: its running jobs' cancel flags, the wake-up of idle workers, whether the
    /// service is stopping.
    pub pool: Arc<Pool>,
    /// Settings.
    pub settings: Settings,
    /// Counters for `/metrics`.
    pub metrics: Arc<metrics::Metrics>,
    /// Decoded results.
    pub cache: Arc<results::ResultCache>,
    /// Flips to true when shutdown begins (SSE streams end on it).
    pub stop: watch::Receiver<bool>,
    /// The OpenAPI document, serialised.
    pub openapi_json: OnceLock<String>,
    /// How requests are authenticated.
    pub auth: auth::Gate,
}

/// The state handlers receive.
pub type AppState = Arc<Shared>;

/// What this process's workers tell the HTTP side: jobs running and solver times for `/metrics`, and each
/// fresh result for the cache, so the first result request needs no decoding.
struct Observed {
    metrics: Arc<metrics::Metrics>,
    cache: Arc<results::ResultCache>,
}

impl Observer for Observed {
    fn job_started(&self) {
        self.metrics.running_here.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
    fn job_stopped(&self) {
        self.metrics.running_here.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
    }
    fn solvers_finished(&self, result: &JobResult) {
        for s in &result.solvers {
            self.metrics.observe_solver(&s.method, s.elapsed_s);
        }
    }
    fn result_stored(&self, id: Uuid, result: JobResult) {
        self.cache.insert(id, result);
    }
}

/// The OpenAPI document's frame; paths come from the router.
#[derive(OpenApi)]
#[openapi(
    info(title = "gearuq", description = "Uncertainty propagation through spur gear dynamics: the job service."),
    tags((name = "jobs", description = "Submit, follow and fetch jobs"), (name = "service", description = "Health, metrics, presets"))
)]
struct ApiDoc;

/// The API routes with their OpenAPI document (one source, so they cannot drift): the open ones (`/healthz`,
/// `/openapi.json`), then those that need a principal (every `/v1` route and `/metrics`).
pub fn api_routers() -> (Router<AppState>, Router<AppState>, utoipa::openapi::OpenApi) {
    let (open, open_doc) = OpenApiRouter::new()
        .routes(utoipa_axum::routes!(handlers::healthz))
        .routes(utoipa_axum::routes!(handlers::openapi_json))
        .split_for_parts();
    let (guarded, mut doc) = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(utoipa_axum::routes!(handlers::submit_job, handlers::list_jobs))
        .routes(utoipa_axum::routes!(handlers::get_job))
        .routes(utoipa_axum::routes!(delete::delete_job))
        .routes(utoipa_axum::routes!(handlers::get_result))
        .routes(utoipa_axum::routes!(handlers::get_result_csv))
        .routes(utoipa_axum::routes!(handlers::cancel_job))
        .routes(utoipa_axum::routes!(handlers::job_events))
        .routes(utoipa_axum::routes!(handlers::preset))
        .routes(utoipa_axum::routes!(handlers::metrics))
        .split_for_parts();
    doc.merge(open_doc);
    (open, guarded, doc)
}

/// The OpenAPI document (JSON) of a service with the default limits (`openapi/openapi.json`).
pub fn openapi() -> serde_json::Value {
    openapi::served(api_routers().2, &Limits::default())
}

/// The whole application: API, dashboard, fallbacks, and the middleware stack.
pub fn app(state: AppState) -> Router {
    let (open, guarded, doc) = api_routers();
    // Only the matched guarded routes authenticate: an unknown path is a 404 whoever asks.
    let guarded = guarded.route_layer(axum::middleware::from_fn_with_state(state.clone(), auth::require));
    let api = open.merge(guarded);
    let doc = openapi::served(doc, &state.settings.limits);
    let _ = state.openapi_json.set(serde_json::to_string_pretty(&doc).unwrap_or_default());
    let request_id = HeaderName::from_static("x-request-id");
    // API answers change (a job's status, an unfinished result): none is stored by caches unless its handler
    // says otherwise (a finished result is immutable).
    let no_store = SetResponseHeaderLayer::if_not_present(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    // UM-Bridge is left out of the OpenAPI document on purpose: its shapes and errors are the UM-Bridge
    // protocol's (not problem+json), its clients read that protocol, not this document, and the document's
    // conformance checks (the fuzzer) hold every route to problem+json errors. docs/API.md describes it.
    // Under `--auth token` it needs a token too (any role): UM-Bridge clients put it in the URL, as the password
    // of HTTP Basic auth, which `auth::require` accepts; a refusal is problem+json like the API's.
    let umbridge = umbridge::router(state.pool.settings.workers)
        .route_layer(axum::middleware::from_fn_with_state(state.clone(), auth::require));
    api.layer(no_store)
        .merge(umbridge)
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

/// Runs the service on `listener` until `shutdown` completes: opens and migrates the store, returns jobs
/// left running by a dead process to the queue, serves HTTP and runs the workers (none with `--no-workers`);
/// on shutdown stops claiming, drains HTTP, and requeues what could not finish.
pub async fn serve(
    config: ServeConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let addr = listener.local_addr()?;
    if config.auth == crate::auth::AuthMode::None && !addr.ip().is_loopback() && !config.allow_anonymous {
        return Err(ServeError::Anonymous(addr));
    }
    let store = worker::open_store(&config.database_url).await?;
    let metrics = Arc::new(metrics::Metrics::default());
    let cache = Arc::new(results::ResultCache::new(config.result_cache_mb.saturating_mul(1 << 20)));
    let observed = Observed { metrics: metrics.clone(), cache: cache.clone() };
    let pool = Pool::new(store.clone(), worker::Settings::from_config(&config), Box::new(observed));
    let state = Arc::new(Shared {
        store,
        stop: pool.stop_signal(),
        pool: pool.clone(),
        settings: Settings::from_config(&config),
        metrics,
        cache,
        openapi_json: OnceLock::new(),
        auth: auth::Gate::new(config.auth, config.auth_failures_per_minute),
    });
    let dispatcher = worker::spawn(&pool);
    let auth = if config.auth == crate::auth::AuthMode::Token { "token" } else { "none" };
    tracing::info!(%addr, workers = pool.settings.workers, auth, "gearuq serving");
    let limits = conn::ConnLimits {
        header_read: Duration::from_secs(config.header_read_timeout_secs.max(1)),
        idle: Duration::from_secs(config.idle_timeout_secs.max(1)),
        max_connections: config.max_connections,
    };
    let result = conn::serve(listener, app(state), limits, async move {
        shutdown.await;
        tracing::info!("shutting down: no new claims, draining HTTP, requeueing unfinished jobs");
        pool.stop();
    })
    .await;
    dispatcher.join().await;
    result?;
    Ok(())
}
