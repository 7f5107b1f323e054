//! Extractors whose every rejection is a problem document (axum's own answer in plain text otherwise).

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::header::CONTENT_TYPE;
use axum::http::request::Parts;
use axum::http::StatusCode;
use uuid::Uuid;

use super::error::ApiError;
use super::AppState;
use crate::jobs::FieldError;

/// A job id from the path; anything but a UUID is a 404 naming `id`.
pub struct JobId(pub Uuid);

impl<S: Send + Sync> FromRequestParts<S> for JobId {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        let Path(raw) = Path::<String>::from_request_parts(parts, state)
            .await
            .map_err(|e| ApiError::bad_field("id", e.body_text()))?;
        Uuid::parse_str(&raw).map(JobId).map_err(|_| ApiError::NotFoundField {
            detail: format!("no job has the id {raw:?}: job ids are UUIDs"),
            errors: vec![FieldError { path: "id".into(), message: format!("{raw:?} is not a UUID") }],
        })
    }
}

/// The query string as pairs, in order.
pub struct QueryPairs(pub Vec<(String, String)>);

impl<S: Send + Sync> FromRequestParts<S> for QueryPairs {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        Query::<Vec<(String, String)>>::from_request_parts(parts, state)
            .await
            .map(|Query(q)| QueryPairs(q))
            .map_err(|e| ApiError::bad_field("query", e.body_text()))
    }
}

/// A JSON request body within the body limit: `Content-Type: application/json` (or `+json`), or none at all
/// (taken as JSON); any other declared type is a 415.
pub struct JsonBody(pub Bytes);

impl FromRequest<AppState> for JsonBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let content_type = req.headers().get(CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("");
        let essence = content_type.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
        let json = essence.is_empty()
            || essence == "application/json"
            || (essence.starts_with("application/") && essence.ends_with("+json"));
        if !json {
            return Err(ApiError::UnsupportedMediaType(format!(
                "the body must be application/json, not {content_type:?}"
            )));
        }
        let limit = state.settings.body_limit;
        // A deadline for the whole body: a client trickling it a byte at a time holds a connection otherwise.
        let timeout = state.settings.body_read_timeout;
        let read = tokio::time::timeout(timeout, Bytes::from_request(req, state)).await;
        let read = read.map_err(|_| ApiError::RequestTimeout(timeout))?;
        read.map(JsonBody).map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::PayloadTooLarge(limit)
            } else {
                ApiError::bad_field("body", e.body_text())
            }
        })
    }
}
