//! The jobs collection: list, get, cancel and delete.

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

use super::super::error::ApiError;
use super::super::extract::{ApiPath, ListQueryParams, NoQueryParams};
use super::super::hub::JobEvent;
use super::super::time::now_ms;
use super::super::views::{JobPage, JobView};
use super::{AppStateRef, check_job_id, db, load_job};
use crate::store::{CancelOutcome, DeleteOutcome, JobStatus, ListQuery};

pub(crate) async fn list_jobs(
    State(state): AppStateRef,
    ListQueryParams(q): ListQueryParams,
) -> Result<Response, ApiError> {
    let status = match q.get("status") {
        None => None,
        Some(s) => Some(JobStatus::parse(s).ok_or_else(|| {
            ApiError::bad_request(
                "invalid_status",
                format!("status {s:?} is not one of {}", JobStatus::NAMES.join(", ")),
            )
            .with_field("status")
        })?),
    };
    let limit = match q.get("limit") {
        None => 20,
        Some(s) => s
            .parse::<u32>()
            .ok()
            .filter(|n| (1..=100).contains(n))
            .ok_or_else(|| {
                ApiError::bad_request("invalid_limit", "limit must be an integer from 1 to 100")
                    .with_field("limit")
            })?,
    };
    // As the contract's pattern says: 1 to 18 digits, no sign, no leading 0.
    let is_cursor = |s: &str| {
        (1..=18).contains(&s.len()) && !s.starts_with('0') && s.bytes().all(|b| b.is_ascii_digit())
    };
    let before_seq = match q.get("cursor") {
        None => None,
        Some(s) => Some(
            s.parse::<i64>()
                .ok()
                .filter(|_| is_cursor(s))
                .ok_or_else(|| {
                    ApiError::bad_request(
                        "invalid_cursor",
                        "cursor must be a next_cursor from a previous page",
                    )
                    .with_field("cursor")
                })?,
        ),
    };
    let query = ListQuery {
        status,
        limit,
        before_seq,
    };
    let page = db(&state, move |s| s.list(&query)).await?;
    let now = now_ms();
    Ok(Json(JobPage {
        jobs: page.jobs.iter().map(|j| JobView::new(j, now)).collect(),
        next_cursor: page.next_cursor.map(|c| c.to_string()),
    })
    .into_response())
}

pub(crate) async fn get_job(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    let job = load_job(&state, &id).await?;
    Ok(Json(JobView::new(&job, now_ms())).into_response())
}

pub(crate) async fn cancel_job(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    check_job_id(&id)?;
    let key = id.clone();
    match db(&state, move |s| s.cancel(&key)).await? {
        CancelOutcome::NotFound => Err(ApiError::job_not_found(&id)),
        CancelOutcome::Cancelled(job) => {
            state.hub.publish(&id, JobEvent::End);
            Ok((StatusCode::OK, Json(JobView::new(&job, now_ms()))).into_response())
        }
        CancelOutcome::Requested(job) => {
            // Not running here means the thread is just starting (it re-reads
            // `cancel_requested` before running the engine), or another
            // process runs it: its next heartbeat brings the cancel.
            state.workers.cancel(&id);
            Ok((StatusCode::ACCEPTED, Json(JobView::new(&job, now_ms()))).into_response())
        }
        CancelOutcome::AlreadyFinished(job) if job.status == JobStatus::Cancelled => {
            Ok((StatusCode::OK, Json(JobView::new(&job, now_ms()))).into_response())
        }
        CancelOutcome::AlreadyFinished(job) => Err(ApiError::conflict(
            "job_finished",
            format!("job {id} already {}; it cannot be cancelled", job.status),
        )),
    }
}

/// `DELETE /v1/jobs/{id}`: a finished job's row and files go. Deleting is
/// idempotent in effect; a second DELETE finds no job and says so (404).
pub(crate) async fn delete_job(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    check_job_id(&id)?;
    let key = id.clone();
    let jobs_dir = state.data_dir.join("jobs");
    match db(&state, move |s| {
        super::super::retention::delete_job(s, &jobs_dir, &key)
    })
    .await?
    {
        DeleteOutcome::NotFound => Err(ApiError::job_not_found(&id)),
        DeleteOutcome::Deleted(_) => Ok(StatusCode::NO_CONTENT.into_response()),
        DeleteOutcome::NotFinished(job) => Err(ApiError::conflict(
            "job_not_finished",
            format!(
                "job {id} is {}; only a finished job can be deleted (cancel it first)",
                job.status
            ),
        )),
    }
}
