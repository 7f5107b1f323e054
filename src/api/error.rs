//! The API's one error type, answered as RFC 9457 `application/problem+json`.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::jobs::FieldError;
use crate::store::{JobStatus, StoreError};

/// The challenge of every 401: a bearer token (HTTP Basic with the token as password is accepted too).
pub const WWW_AUTHENTICATE: &str = "Bearer realm=\"gearuq\"";

/// The media type of every error body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// An RFC 9457 problem document.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Problem {
    /// A URI naming the kind of problem (`urn:gearuq:problem:<kind>`).
    #[serde(rename = "type")]
    pub kind: String,
    /// A short summary of the kind.
    pub title: String,
    /// The HTTP status.
    pub status: u16,
    /// What happened this time.
    pub detail: String,
    /// Each offending field, for a refused request.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<FieldError>,
}

/// Everything a handler can answer other than success.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// No job (or route) by that name.
    #[error("{0}")]
    NotFound(String),
    /// A path parameter that cannot name anything (an id that is not a UUID).
    #[error("{detail}")]
    NotFoundField {
        /// What was wrong.
        detail: String,
        /// The offending parameter.
        errors: Vec<FieldError>,
    },
    /// The job has no result yet (or never will).
    #[error("job is {0:?}; its result exists only once it has succeeded")]
    NotReady(JobStatus),
    /// The spec failed validation.
    #[error("the job spec was refused: {} problem(s)", .0.len())]
    InvalidSpec(Vec<FieldError>),
    /// A malformed request (query, header, body framing).
    #[error("{detail}")]
    BadRequest {
        /// What was wrong.
        detail: String,
        /// The offending fields.
        errors: Vec<FieldError>,
    },
    /// The body is not JSON by its content type.
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// The body exceeds the limit.
    #[error("the body exceeds the limit of {0} bytes")]
    PayloadTooLarge(usize),
    /// The body did not arrive in time.
    #[error("the request body did not arrive within {} s", .0.as_secs())]
    RequestTimeout(std::time::Duration),
    /// The queue is at its maximum depth.
    #[error("the queue is full ({depth} jobs); retry later")]
    QueueFull {
        /// The configured maximum depth.
        depth: u64,
        /// Seconds the client should wait.
        retry_after: u64,
    },
    /// No usable credentials: missing, malformed, unknown, revoked or expired (never naming the token).
    #[error("{0}")]
    Unauthorized(&'static str),
    /// The principal's role lacks the right.
    #[error("{0}")]
    Forbidden(String),
    /// The principal has its share of queued and running jobs.
    #[error("you already have {0} queued or running jobs, your share of the queue; retry when one ends")]
    ShareFull(u64),
    /// The client address failed authentication too often.
    #[error("too many failed authentications from this address; retry in {retry_after} s")]
    AuthRateLimited {
        /// Seconds until the address may try again.
        retry_after: u64,
    },
    /// The route exists but not for this method.
    #[error("method not allowed on this route")]
    MethodNotAllowed,
    /// The service is stopping or its database does not answer.
    #[error("{0}")]
    Unavailable(String),
    /// Anything else; logged, never shown.
    #[error("internal error: {0}")]
    Internal(String),
    /// A store failure; mapped per kind.
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl ApiError {
    /// A 400 naming one field.
    pub fn bad_field(path: &str, message: impl Into<String>) -> ApiError {
        let message = message.into();
        ApiError::BadRequest {
            detail: format!("{path}: {message}"),
            errors: vec![FieldError { path: path.to_string(), message }],
        }
    }

    fn parts(&self) -> (StatusCode, &'static str, &'static str) {
        match self {
            ApiError::NotFound(_) | ApiError::NotFoundField { .. } => (StatusCode::NOT_FOUND, "not-found", "Not found"),
            ApiError::NotReady(_) => (StatusCode::CONFLICT, "result-not-ready", "Result not available"),
            ApiError::InvalidSpec(_) => (StatusCode::UNPROCESSABLE_ENTITY, "invalid-spec", "The job spec was refused"),
            ApiError::BadRequest { .. } => (StatusCode::BAD_REQUEST, "bad-request", "Malformed request"),
            ApiError::UnsupportedMediaType(_) => {
                (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported-media-type", "Unsupported media type")
            }
            ApiError::PayloadTooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "payload-too-large", "Body too large"),
            ApiError::RequestTimeout(_) => (StatusCode::REQUEST_TIMEOUT, "request-timeout", "Request body too slow"),
            ApiError::QueueFull { .. } | ApiError::Store(StoreError::QueueFull(_)) => {
                (StatusCode::TOO_MANY_REQUESTS, "queue-full", "Queue full")
            }
            ApiError::Store(StoreError::IdempotencyMismatch) => {
                (StatusCode::UNPROCESSABLE_ENTITY, "idempotency-key-reused", "Idempotency key reused")
            }
            ApiError::Unauthorized(_) => (StatusCode::UNAUTHORIZED, "unauthorized", "Authentication required"),
            ApiError::Forbidden(_) => (StatusCode::FORBIDDEN, "forbidden", "Not allowed for this role"),
            ApiError::ShareFull(_) | ApiError::Store(StoreError::ShareFull(_)) => {
                (StatusCode::TOO_MANY_REQUESTS, "share-full", "Your share of the queue is full")
            }
            ApiError::AuthRateLimited { .. } => {
                (StatusCode::TOO_MANY_REQUESTS, "auth-rate-limited", "Too many failed authentications")
            }
            ApiError::MethodNotAllowed => (StatusCode::METHOD_NOT_ALLOWED, "method-not-allowed", "Method not allowed"),
            ApiError::Unavailable(_) => (StatusCode::SERVICE_UNAVAILABLE, "unavailable", "Service unavailable"),
            ApiError::Store(StoreError::Database(_)) => {
                (StatusCode::SERVICE_UNAVAILABLE, "storage-unavailable", "Storage unavailable")
            }
            ApiError::Internal(_) | ApiError::Store(_) => {
                (StatusCode::INTERNAL_SERVER_ERROR, "internal", "Internal server error")
            }
        }
    }

    /// The problem document this error answers with.
    pub fn problem(&self) -> Problem {
        let (status, kind, title) = self.parts();
        let detail = if status.is_server_error() {
            // The cause is in the log; the client learns only that it was ours.
            match status {
                StatusCode::SERVICE_UNAVAILABLE if !matches!(self, ApiError::Store(_)) => self.to_string(),
                StatusCode::SERVICE_UNAVAILABLE => "the database did not answer; retry later".to_string(),
                _ => "the server failed to answer this request; the cause is logged".to_string(),
            }
        } else {
            self.to_string()
        };
        let errors = match self {
            ApiError::InvalidSpec(e)
            | ApiError::BadRequest { errors: e, .. }
            | ApiError::NotFoundField { errors: e, .. } => e.clone(),
            ApiError::Store(StoreError::IdempotencyMismatch) => vec![FieldError {
                path: "Idempotency-Key".into(),
                message: "was already used with a different body".into(),
            }],
            _ => Vec::new(),
        };
        Problem {
            kind: format!("urn:gearuq:problem:{kind}"),
            title: title.to_string(),
            status: status.as_u16(),
            detail,
            errors,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let problem = self.problem();
        let status = StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        if status.is_server_error() {
            tracing::error!(error = %self, "request failed");
        }
        let mut response = problem_response(&problem);
        let retry_after = match &self {
            ApiError::QueueFull { retry_after, .. } => Some(*retry_after),
            ApiError::Store(StoreError::QueueFull(_)) => Some(5),
            ApiError::ShareFull(_) | ApiError::Store(StoreError::ShareFull(_)) => Some(5),
            ApiError::AuthRateLimited { retry_after } => Some(*retry_after),
            ApiError::Unavailable(_) | ApiError::Store(StoreError::Database(_)) => Some(1),
            _ => None,
        };
        if let Some(s) = retry_after {
            response.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if matches!(self, ApiError::Unauthorized(_)) {
            response.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static(WWW_AUTHENTICATE));
        }
        if matches!(self, ApiError::RequestTimeout(_)) {
            // The rest of the body may still come: the connection cannot carry another request.
            response.headers_mut().insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        response
    }
}

/// A problem document as a response.
pub fn problem_response(problem: &Problem) -> Response {
    let status = StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let body = serde_json::to_vec(problem).unwrap_or_default();
    (status, [(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON))], body).into_response()
}
