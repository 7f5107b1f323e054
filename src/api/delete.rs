//! `DELETE /v1/jobs/{id}`: removes a job, its result and its sample blocks (a running job is stopped first).

use axum::extract::State;
use axum::http::StatusCode;

use super::auth::{require_write, visible_job};
use super::error::{ApiError, Problem};
use super::extract::JobId;
use super::AppState;
use crate::auth::Principal;

/// Delete a job with its result; a queued or running job is cancelled first (its worker writes nothing).
#[utoipa::path(
    delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = Uuid, Path, description = "The job's id")),
    responses(
        (status = 204, description = "Deleted: the job, its result and its sample blocks are gone"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "The database does not answer", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn delete_job(
    State(state): State<AppState>,
    principal: Principal,
    JobId(id): JobId,
) -> Result<StatusCode, ApiError> {
    visible_job(&state, &principal, id).await?;
    require_write(&principal, "delete jobs")?;
    if !state.store.delete(id).await? {
        return Err(ApiError::NotFound(format!("no job has the id {id}")));
    }
    // A worker of this process stops at once; one elsewhere at its next heartbeat, which finds no row. Either
    // way its fenced writes change nothing, so no result is stored for the deleted job.
    state.pool.cancel_here(id);
    state.cache.remove(id);
    Ok(StatusCode::NO_CONTENT)
}
