//! The gear model as a UM-Bridge server (protocol 1.0) under `/umbridge`, so that UM-Bridge clients (QMCPy,
//! MUQ, PyMC, `umbridge.HTTPModel`) evaluate it themselves.
//!
//! One model, `gear`. Its `config` picks the input parameters, the outputs, preset overrides and the grid
//! ([`config`]); its one input vector holds the parameters' values; each output is one vector. An evaluation
//! is one deterministic run through the job layer's door ([`crate::jobs::run_job`], on a blocking thread,
//! as many at a time as this process has workers), held to the job limits. Errors use UM-Bridge's shape,
//! `{"error": {"type", "message"}}` with status 400 naming the field, not problem+json: UM-Bridge clients
//! read that shape only.
//!
//! [`router`] is a router of its own so that a middleware (authentication) can wrap all of `/umbridge`.

mod config;
mod evaluate;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::{Extension, FromRequest, Request, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{json, Map, Value};
use tokio::sync::Semaphore;

use super::AppState;
use crate::jobs;
use config::{check_input, GearConfig};

/// The protocol version this server speaks.
const PROTOCOL_VERSION: f64 = 1.0;
/// The one model's name.
pub const MODEL: &str = "gear";

/// Why a UM-Bridge request got no answer but an error; the variant is the protocol's error `type`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UmbridgeError {
    /// The request names a model this server does not have.
    #[error("{0}")]
    ModelNotFound(String),
    /// The request, its config or its input is malformed or out of range, or the model diverged there.
    #[error("{0}")]
    InvalidInput(String),
    /// The model does not do what was asked (gradients, Jacobians, Hessians).
    #[error("{0}")]
    UnsupportedFeature(String),
    /// The evaluation failed on the server's side (logged; the message says no more than that).
    #[error("{0}")]
    Internal(String),
}

impl UmbridgeError {
    /// The protocol's name of the error.
    fn kind(&self) -> &'static str {
        match self {
            UmbridgeError::ModelNotFound(_) => "ModelNotFound",
            UmbridgeError::InvalidInput(_) => "InvalidInput",
            UmbridgeError::UnsupportedFeature(_) => "UnsupportedFeature",
            UmbridgeError::Internal(_) => "InternalError",
        }
    }
}

impl IntoResponse for UmbridgeError {
    fn into_response(self) -> Response {
        let status = match self {
            UmbridgeError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
            _ => StatusCode::BAD_REQUEST,
        };
        (status, Json(json!({"error": {"type": self.kind(), "message": self.to_string()}}))).into_response()
    }
}

/// How many evaluations may run at once (the others wait their turn).
#[derive(Clone)]
struct Slots(Arc<Semaphore>);

/// The `/umbridge` routes, with `slots` evaluations at a time (at least one).
pub fn router(slots: usize) -> Router<AppState> {
    let unsupported = |feature: &'static str| {
        post(move || async move {
            UmbridgeError::UnsupportedFeature(format!("{feature} is not supported by the {MODEL} model"))
        })
    };
    let routes = Router::new()
        .route("/Info", get(info))
        .route("/ModelInfo", post(model_info))
        .route("/InputSizes", post(input_sizes))
        .route("/OutputSizes", post(output_sizes))
        .route("/Evaluate", post(evaluate))
        .route("/Gradient", unsupported("Gradient"))
        .route("/ApplyJacobian", unsupported("ApplyJacobian"))
        .route("/ApplyHessian", unsupported("ApplyHessian"))
        .layer(Extension(Slots(Arc::new(Semaphore::new(slots.max(1))))));
    Router::new().nest("/umbridge", routes)
}

/// `GET /umbridge/Info`: the protocol version and the models.
async fn info() -> Json<Value> {
    Json(json!({"protocolVersion": PROTOCOL_VERSION, "models": [MODEL]}))
}

/// `POST /umbridge/ModelInfo`: what the model supports.
async fn model_info(_: Body) -> Result<Json<Value>, UmbridgeError> {
    Ok(Json(json!({
        "support": {"Evaluate": true, "Gradient": false, "ApplyJacobian": false, "ApplyHessian": false}
    })))
}

/// `POST /umbridge/InputSizes`: one input vector, of the config's parameter count.
async fn input_sizes(State(state): State<AppState>, Body(body): Body) -> Result<Json<Value>, UmbridgeError> {
    let config = config_of(&body, &state)?;
    Ok(Json(json!({"inputSizes": [config.parameters.len()]})))
}

/// `POST /umbridge/OutputSizes`: one length per output (1 for a QoI, the grid's points for a series).
async fn output_sizes(State(state): State<AppState>, Body(body): Body) -> Result<Json<Value>, UmbridgeError> {
    let config = config_of(&body, &state)?;
    Ok(Json(json!({"outputSizes": config.output_sizes()})))
}

/// `POST /umbridge/Evaluate`: one deterministic run at the input vector, one output vector per output.
async fn evaluate(
    State(state): State<AppState>,
    Extension(Slots(slots)): Extension<Slots>,
    Body(request): Body,
) -> Result<Json<Value>, UmbridgeError> {
    let config = config_of(&request, &state)?;
    let values = check_input(request.get("input"), &config)?;
    let _slot = slots.acquire_owned().await.map_err(|_| UmbridgeError::Internal("the service is stopping".into()))?;
    // A client that hangs up cancels its evaluation: the guard flips the flag the run polls.
    let cancel = Arc::new(AtomicBool::new(false));
    let _guard = CancelOnDrop(cancel.clone());
    let output =
        tokio::task::spawn_blocking(move || evaluate::evaluate(&config, &values, &cancel)).await.map_err(|e| {
            tracing::error!(error = %e, "umbridge evaluation panicked");
            UmbridgeError::Internal("the evaluation failed; the service's log has why".into())
        })??;
    Ok(Json(json!({"output": output})))
}

/// Sets the flag when dropped (the handler's future dropped: the client went away).
struct CancelOnDrop(Arc<AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// A request body: a JSON object naming the `gear` model (`name`); other fields are the route's. Any failure to
/// read it (too large, cut off) is an `InvalidInput` too, so a UM-Bridge client always gets its error shape.
struct Body(Map<String, Value>);

impl<S: Send + Sync> FromRequest<S> for Body {
    type Rejection = UmbridgeError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let bytes = Bytes::from_request(req, state)
            .await
            .map_err(|e| UmbridgeError::InvalidInput(format!("the body could not be read: {}", e.body_text())))?;
        parse(&bytes).map(Body)
    }
}

/// The body's object, when it is one and names the model.
fn parse(body: &[u8]) -> Result<Map<String, Value>, UmbridgeError> {
    let value: Value = serde_json::from_slice(body)
        .map_err(|e| UmbridgeError::InvalidInput(format!("the body is not valid JSON: {e}")))?;
    let Value::Object(map) = value else {
        return Err(UmbridgeError::InvalidInput(format!(
            "the body must be a JSON object, not {}",
            jobs::json_kind(&value)
        )));
    };
    match map.get("name") {
        Some(Value::String(name)) if name == MODEL => Ok(map),
        Some(Value::String(name)) => {
            Err(UmbridgeError::ModelNotFound(format!("model {name:?} not found; this server has [{MODEL:?}]")))
        }
        Some(other) => {
            Err(UmbridgeError::InvalidInput(format!("name must be a string, not {}", jobs::json_kind(other))))
        }
        None => Err(UmbridgeError::InvalidInput(format!("name is required: the model's name, {MODEL:?}"))),
    }
}

/// The request's `config`, under this service's job limits.
fn config_of(request: &Map<String, Value>, state: &AppState) -> Result<GearConfig, UmbridgeError> {
    GearConfig::parse(request.get("config"), &state.settings.limits)
}
