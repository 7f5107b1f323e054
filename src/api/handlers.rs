//! The handlers of docs/API.md, each documented for the OpenAPI document.

use std::convert::Infallible;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode, Uri};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::Json;
use futures::Stream;
use serde::Serialize;
use uuid::Uuid;

use super::auth::{require_admin, require_write, visible_job};
use super::error::{ApiError, Problem};
use super::extract::{JobId, JsonBody, QueryPairs};
use super::results::{if_none_match, to_csv, CachedResult, ResultView, IMMUTABLE};
use super::AppState;
use crate::auth::Principal;
use crate::jobs::{parse_spec, JobResult, JobSpec};
use crate::model::{ParameterSet, TimeGrid};
use crate::store::{Job, JobStatus, NewJob, StoreError};

/// Jobs per page when the client does not say.
const DEFAULT_PAGE: u32 = 50;
/// Most jobs per page.
const MAX_PAGE: u32 = 500;

/// A page of jobs, newest first.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct JobList {
    /// The jobs.
    pub jobs: Vec<Job>,
    /// Cursor of the next page (pass as `cursor=`), null on the last page.
    pub next: Option<String>,
    /// The next page's URL, null on the last page.
    pub next_url: Option<String>,
}

/// One parameter of a preset.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PresetParameter {
    /// API name.
    pub name: &'static str,
    /// Value in the parameter's unit.
    pub value: f64,
    /// Unit.
    pub unit: &'static str,
    /// What it is.
    pub description: &'static str,
}

/// A preset's full model and time values.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Preset {
    /// The preset's name.
    pub name: &'static str,
    /// Every model value by API name (the shape of a spec's `model`).
    #[schema(value_type = Object)]
    pub model: indexmap::IndexMap<&'static str, f64>,
    /// Every parameter with unit and description.
    pub parameters: Vec<PresetParameter>,
    /// The default time grid.
    pub time: crate::jobs::TimeSpec,
}

/// What `/healthz` answers.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Health {
    /// `ok`.
    pub status: &'static str,
}

/// A progress or status event of `/v1/jobs/{id}/events`.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct JobEvent {
    /// The job's id.
    pub id: Uuid,
    /// Its status.
    pub status: JobStatus,
    /// Fraction done.
    pub progress: f64,
    /// Why it failed.
    pub error: Option<String>,
}

/// Submit a job spec; it is validated and queued.
#[utoipa::path(
    post, path = "/v1/jobs", tag = "jobs",
    request_body(content = JobSpec, content_type = "application/json", description = "A job spec (docs/API.md); defaults are filled in"),
    params(("Idempotency-Key" = Option<String>, Header, min_length = 1, max_length = 255, pattern = "^[!-~]{1,255}$",
        description = "1 to 255 visible ASCII characters; the same key and body return the same job (for a day), the same key with another body is a 422")),
    responses(
        (status = 202, description = "Accepted and queued (or, for a replayed Idempotency-Key, the job it named)", body = Job,
            headers(("Location" = String, description = "/v1/jobs/{id}"), ("Idempotent-Replayed" = String, description = "`true` when the key named an existing job")),
            links(
                ("get" = (operation_id = "get_job", parameters(("id" = "$response.body#/id")), description = "The job")),
                ("result" = (operation_id = "get_result", parameters(("id" = "$response.body#/id")), description = "Its result, once it succeeded")),
                ("result_csv" = (operation_id = "get_result_csv", parameters(("id" = "$response.body#/id")), description = "Its result as CSV")),
                ("events" = (operation_id = "job_events", parameters(("id" = "$response.body#/id")), description = "Its progress events")),
                ("cancel" = (operation_id = "cancel_job", parameters(("id" = "$response.body#/id")), description = "Cancel it")),
            )),
        (status = 400, description = "A malformed Idempotency-Key, or a body that could not be read", body = Problem, content_type = "application/problem+json"),
        (status = 408, description = "The body did not arrive within the body read timeout", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Refused spec, with every problem in `errors` (also: the Idempotency-Key was used with another body)", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Queue full, your share of it full (`--max-active-jobs-per-principal`), or too many failed authentications; see Retry-After", body = Problem, content_type = "application/problem+json", headers(("Retry-After" = String, description = "Seconds"))),
        (status = 503, description = "The service is stopping, or its database does not answer; see Retry-After", body = Problem, content_type = "application/problem+json", headers(("Retry-After" = String, description = "Seconds"))),
    )
)]
pub async fn submit_job(
    State(state): State<AppState>,
    principal: Principal,
    headers: HeaderMap,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    require_write(&principal, "submit jobs")?;
    if state.pool.is_stopping() {
        return Err(ApiError::Unavailable("the service is stopping".into()));
    }
    let key = idempotency_key(&headers)?;
    let spec = parse_spec(&body, &state.settings.limits).map_err(|errors| {
        state.metrics.refused.fetch_add(1, Ordering::Relaxed);
        ApiError::InvalidSpec(errors)
    })?;
    let new = NewJob {
        id: Uuid::now_v7(),
        spec,
        max_attempts: state.settings.max_attempts,
        idempotency: key.map(|k| (k, state.settings.idempotency_ttl)),
        max_queue_depth: state.settings.max_queue_depth,
        owner: principal.name,
        max_active: state.settings.max_active_per_principal,
    };
    let submitted = state.store.submit(new).await.map_err(|e| {
        state.metrics.refused.fetch_add(1, Ordering::Relaxed);
        match e {
            StoreError::QueueFull(depth) => ApiError::QueueFull { depth, retry_after: 5 },
            StoreError::ShareFull(max) => ApiError::ShareFull(max),
            e => ApiError::Store(e),
        }
    })?;
    if submitted.created {
        state.metrics.submitted.fetch_add(1, Ordering::Relaxed);
        state.pool.job_queued();
    }
    let location = format!("/v1/jobs/{}", submitted.job.id);
    let mut response = (StatusCode::ACCEPTED, Json(submitted.job)).into_response();
    response.headers_mut().insert(header::LOCATION, HeaderValue::from_str(&location).expect("ascii"));
    if !submitted.created {
        response.headers_mut().insert("idempotent-replayed", HeaderValue::from_static("true"));
    }
    Ok(response)
}

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(v) = headers.get("idempotency-key") else { return Ok(None) };
    let bad = || ApiError::bad_field("Idempotency-Key", "must be 1 to 255 visible ASCII characters");
    let s = v.to_str().map_err(|_| bad())?.trim();
    if s.is_empty() || s.len() > 255 || !s.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(bad());
    }
    Ok(Some(s.to_string()))
}

/// List jobs, newest first, with cursor pagination.
#[utoipa::path(
    get, path = "/v1/jobs", tag = "jobs",
    params(
        ("limit" = Option<u32>, Query, minimum = 1, maximum = 500, description = "Jobs per page, 1 to 500 (default 50)"),
        ("cursor" = Option<Uuid>, Query, description = "The `next` of the previous page"),
        ("status" = Option<JobStatus>, Query, description = "Only jobs of this status"),
    ),
    responses(
        (status = 200, description = "A page of jobs", body = JobList),
        (status = 400, description = "Bad or unknown query parameter", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn list_jobs(
    State(state): State<AppState>,
    principal: Principal,
    QueryPairs(query): QueryPairs,
) -> Result<Response, ApiError> {
    let mut limit = DEFAULT_PAGE;
    let mut cursor = None;
    let mut status = None;
    for (k, v) in &query {
        match k.as_str() {
            "limit" => {
                limit =
                    v.parse::<u32>().ok().filter(|n| (1..=MAX_PAGE).contains(n)).ok_or_else(|| {
                        ApiError::bad_field("limit", format!("must be from 1 to {MAX_PAGE}, not {v:?}"))
                    })?
            }
            "cursor" => {
                cursor = Some(
                    Uuid::parse_str(v).map_err(|_| ApiError::bad_field("cursor", "must be the `next` of a page"))?,
                )
            }
            "status" => {
                status = Some(JobStatus::parse(v).ok_or_else(|| {
                    ApiError::bad_field(
                        "status",
                        format!("must be one of queued, running, succeeded, failed, cancelled, not {v:?}"),
                    )
                })?)
            }
            other => return Err(ApiError::bad_field(other, "unknown query parameter; expected limit, cursor, status")),
        }
    }
    let page = state.store.list(cursor, limit, status, principal.list_owner()).await?;
    let next_url = page.next.map(|n| {
        let mut url = format!("/v1/jobs?limit={limit}&cursor={n}");
        if let Some(s) = status {
            url.push_str(&format!("&status={}", s.as_str()));
        }
        url
    });
    let mut response =
        Json(JobList { jobs: page.jobs, next: page.next.map(|n| n.to_string()), next_url: next_url.clone() })
            .into_response();
    if let Some(url) = next_url {
        if let Ok(v) = HeaderValue::from_str(&format!("<{url}>; rel=\"next\"")) {
            response.headers_mut().insert(header::LINK, v);
        }
    }
    Ok(response)
}

/// One job: status, progress, timings, error, spec.
#[utoipa::path(
    get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = Uuid, Path, description = "The job's id")),
    responses(
        (status = 200, description = "The job", body = Job),
        (status = 404, description = "No such job, another principal's, or an id that is not a UUID", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_job(
    State(state): State<AppState>,
    principal: Principal,
    JobId(id): JobId,
) -> Result<Json<Job>, ApiError> {
    Ok(Json(visible_job(&state, &principal, id).await?))
}

/// The format a result route answers in.
#[derive(Debug, Clone, Copy)]
enum ResultFormat {
    Json,
    Csv,
}

impl ResultFormat {
    fn name(self) -> &'static str {
        match self {
            ResultFormat::Json => "json",
            ResultFormat::Csv => "csv",
        }
    }

    fn content_type(self) -> &'static str {
        match self {
            ResultFormat::Json => "application/json",
            ResultFormat::Csv => "text/csv; charset=utf-8",
        }
    }

    /// The view of the result in this format (CPU work for a large result: run it off the async threads).
    fn render(self, cached: &CachedResult, view: &ResultView) -> Result<Bytes, ApiError> {
        match self {
            ResultFormat::Json => cached.view_json(view),
            ResultFormat::Csv if view.is_whole() => Ok(to_csv(&cached.result).into()),
            ResultFormat::Csv => Ok(to_csv(&view.apply(&cached.result)?).into()),
        }
    }
}

/// A view of a succeeded job's result, with its ETag and a year-long `Cache-Control`; 304 when the client's
/// `If-None-Match` names it (then the result is not even decoded).
async fn result_response(
    state: &AppState,
    principal: &Principal,
    id: Uuid,
    query: &[(String, String)],
    headers: &HeaderMap,
    format: ResultFormat,
) -> Result<Response, ApiError> {
    let view = ResultView::from_query(query)?;
    // The job is read even on a cache hit: another process may have deleted it.
    let job = visible_job(state, principal, id).await?;
    if job.status != JobStatus::Succeeded {
        return Err(ApiError::NotReady(job.status));
    }
    let cached = state.cache.get(id);
    let etag = view.etag(id, format.name());
    let cache_control = (header::CACHE_CONTROL, HeaderValue::from_static(IMMUTABLE));
    if let Some(tag) = if_none_match(headers, &etag) {
        return Ok((StatusCode::NOT_MODIFIED, [(header::ETAG, tag), cache_control]).into_response());
    }
    let cached = match cached {
        Some(hit) => hit,
        None => {
            let result: JobResult = state
                .store
                .result(id)
                .await?
                .ok_or_else(|| ApiError::Internal(format!("job {id} succeeded but has no stored result")))?;
            state.cache.insert(id, result)
        }
    };
    let body = tokio::task::spawn_blocking(move || format.render(&cached, &view));
    let body = body.await.map_err(|e| ApiError::Internal(e.to_string()))??;
    let etag = HeaderValue::from_str(&etag).expect("a hex etag");
    let content_type = HeaderValue::from_static(format.content_type());
    Ok(([(header::CONTENT_TYPE, content_type), (header::ETAG, etag), cache_control], Body::from(body)).into_response())
}

/// The result of a succeeded job, optionally some outputs and fewer points.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/result", tag = "jobs",
    params(
        ("id" = Uuid, Path, description = "The job's id"),
        ("outputs" = Option<String>, Query, description = "Comma-separated coordinates to keep (at least one; each computed by the job), e.g. x1,y1"),
        ("max_points" = Option<u64>, Query, minimum = 2, maximum = 18446744073709549568.0, description = "At most this many time points (stride downsampling, first and last kept; t and every series the same points)"),
        ("If-None-Match" = Option<String>, Header, description = "ETags the client holds; 304 when one is this view's"),
    ),
    responses(
        (status = 200, description = "The result", body = JobResult, headers(
            ("ETag" = String, description = "Strong validator of this view (job, outputs, max_points; a coding suffix when compressed)"),
            ("Cache-Control" = String, description = "private, max-age=31536000, immutable"))),
        (status = 304, description = "The client's copy (named by If-None-Match) is current", headers(
            ("ETag" = String, description = "The matching tag"), ("Cache-Control" = String, description = "As for 200"))),
        (status = 400, description = "Bad query parameter, or an output this job did not compute", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded (not cacheable: no-store)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_result(
    State(state): State<AppState>,
    principal: Principal,
    JobId(id): JobId,
    headers: HeaderMap,
    QueryPairs(query): QueryPairs,
) -> Result<Response, ApiError> {
    result_response(&state, &principal, id, &query, &headers, ResultFormat::Json).await
}

/// The result as CSV: `t`, then `<label>.<coord>.mean`, `.std` (and the Monte Carlo standard errors).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/result.csv", tag = "jobs",
    params(
        ("id" = Uuid, Path, description = "The job's id"),
        ("outputs" = Option<String>, Query, description = "Comma-separated coordinates to keep (at least one; each computed by the job)"),
        ("max_points" = Option<u64>, Query, minimum = 2, maximum = 18446744073709549568.0, description = "At most this many rows (stride downsampling)"),
        ("If-None-Match" = Option<String>, Header, description = "ETags the client holds; 304 when one is this view's"),
    ),
    responses(
        (status = 200, description = "The result as CSV", body = String, content_type = "text/csv", headers(
            ("ETag" = String, description = "Strong validator of this view (job, outputs, max_points; a coding suffix when compressed)"),
            ("Cache-Control" = String, description = "private, max-age=31536000, immutable"))),
        (status = 304, description = "The client's copy (named by If-None-Match) is current", headers(
            ("ETag" = String, description = "The matching tag"), ("Cache-Control" = String, description = "As for 200"))),
        (status = 400, description = "Bad query parameter, or an output this job did not compute", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded (not cacheable: no-store)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_result_csv(
    State(state): State<AppState>,
    principal: Principal,
    JobId(id): JobId,
    headers: HeaderMap,
    QueryPairs(query): QueryPairs,
) -> Result<Response, ApiError> {
    result_response(&state, &principal, id, &query, &headers, ResultFormat::Csv).await
}

/// Cancel a job: a queued one at once, a running one at its next check.
#[utoipa::path(
    post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = Uuid, Path, description = "The job's id")),
    responses(
        (status = 202, description = "Cancel accepted; the job as it is now", body = Job),
        (status = 403, description = "A reader's token: cancelling needs the submitter role", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job (or another principal's)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn cancel_job(
    State(state): State<AppState>,
    principal: Principal,
    JobId(id): JobId,
) -> Result<Response, ApiError> {
    visible_job(&state, &principal, id).await?;
    require_write(&principal, "cancel jobs")?;
    let job = state.store.cancel(id).await?.ok_or_else(|| ApiError::NotFound(format!("no job has the id {id}")))?;
    state.pool.cancel_here(id);
    Ok((StatusCode::ACCEPTED, Json(job)).into_response())
}

/// Server-sent events: `status` and `progress` events (data: a [`JobEvent`]) until the job ends.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = Uuid, Path, description = "The job's id")),
    responses(
        (status = 200, description = "An event stream of `status` and `progress` events; data is a JobEvent", body = JobEvent, content_type = "text/event-stream"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn job_events(
    State(state): State<AppState>,
    principal: Principal,
    JobId(id): JobId,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let first = visible_job(&state, &principal, id).await?;
    struct Follow {
        state: AppState,
        id: Uuid,
        last: Option<(JobStatus, f64)>,
        pending: Option<Job>,
        done: bool,
    }
    let start = Follow { state, id, last: None, pending: Some(first), done: false };
    let stream = futures::stream::unfold(start, |mut f| async move {
        loop {
            if f.done {
                return None;
            }
            let job = match f.pending.take() {
                Some(j) => j,
                None => {
                    let mut stop = f.state.stop.clone();
                    if *stop.borrow() {
                        return None;
                    }
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_millis(250)) => {}
                        _ = stop.changed() => return None,
                    }
                    match f.state.store.get(f.id).await {
                        Ok(Some(j)) => j,
                        _ => return None,
                    }
                }
            };
            let kind = match f.last {
                Some((s, _)) if s != job.status => "status",
                None => "status",
                Some((_, p)) if (p - job.progress).abs() > 1e-12 => "progress",
                Some(_) => continue,
            };
            f.last = Some((job.status, job.progress));
            f.done = job.status.is_terminal();
            let data = JobEvent { id: job.id, status: job.status, progress: job.progress, error: job.error };
            let event = Event::default().event(kind).json_data(&data).unwrap_or_default();
            return Some((Ok(event), f));
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// The preset `guerine2015`: every model value and the default time grid.
#[utoipa::path(
    get, path = "/v1/presets/guerine2015", tag = "service",
    responses((status = 200, description = "The preset", body = Preset))
)]
pub async fn preset() -> Json<Preset> {
    let set = ParameterSet::guerine2015();
    let parameters: Vec<PresetParameter> = set
        .iter()
        .map(|(p, value)| PresetParameter { name: p.name(), value, unit: p.unit(), description: p.description() })
        .collect();
    let grid = TimeGrid::GUERINE2015;
    Json(Preset {
        name: "guerine2015",
        model: parameters.iter().map(|p| (p.name, p.value)).collect(),
        parameters,
        time: crate::jobs::TimeSpec { mesh_periods: grid.mesh_periods, steps_per_period: grid.steps_per_period },
    })
}

/// 200 when the service and its database answer.
#[utoipa::path(
    get, path = "/healthz", tag = "service",
    responses(
        (status = 200, description = "Healthy", body = Health),
        (status = 503, description = "The database does not answer", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn healthz(State(state): State<AppState>) -> Result<Json<Health>, ApiError> {
    match tokio::time::timeout(Duration::from_secs(5), state.store.ping()).await {
        Ok(Ok(())) => Ok(Json(Health { status: "ok" })),
        Ok(Err(e)) => {
            tracing::error!(error = %e, "health check failed");
            Err(ApiError::Unavailable("the database does not answer".into()))
        }
        Err(_) => Err(ApiError::Unavailable("the database did not answer within 5 s".into())),
    }
}

/// Prometheus metrics: jobs by status, queue depth, solver durations.
#[utoipa::path(
    get, path = "/metrics", tag = "service",
    responses((status = 200, description = "Prometheus text exposition", body = String, content_type = "text/plain"))
)]
pub async fn metrics(State(state): State<AppState>, principal: Principal) -> Result<Response, ApiError> {
    require_admin(&principal, "read /metrics")?;
    let counts = state.store.counts().await?;
    let text = state.metrics.render(&counts);
    Ok(([(header::CONTENT_TYPE, HeaderValue::from_static("text/plain; version=0.0.4"))], text).into_response())
}

/// This document (OpenAPI 3.1).
#[utoipa::path(
    get, path = "/openapi.json", tag = "service",
    responses((status = 200, description = "The OpenAPI 3.1 document", body = Object))
)]
pub async fn openapi_json(State(state): State<AppState>) -> Response {
    let doc = state.openapi_json.get().cloned().unwrap_or_default();
    ([(header::CONTENT_TYPE, HeaderValue::from_static("application/json"))], doc).into_response()
}

/// Any path no route matches.
pub async fn no_route(method: Method, uri: Uri) -> ApiError {
    ApiError::NotFound(format!("no route for {method} {}", uri.path()))
}

/// A route that exists, with another method.
pub async fn method_not_allowed() -> ApiError {
    ApiError::MethodNotAllowed
}

/// A handler that panicked: a 500 problem, the panic logged.
pub fn panic_response(err: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let what = err
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| err.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_default();
    ApiError::Internal(format!("handler panicked: {what}")).into_response()
}
