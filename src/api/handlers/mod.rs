//! The endpoint handlers, one file a resource: `submit` (`POST /v1/jobs`),
//! `jobs` (list, get, cancel, delete), `results` (result and front),
//! `artefacts` (export, history, plots), `events` (SSE), `objectives`,
//! `evaluate`, `operations` (health, metrics). Each validates what it was
//! given, does its blocking work off the async runtime, and answers JSON or
//! an [`ApiError`]; the helpers they share are here.

mod artefacts;
mod evaluate;
mod events;
mod jobs;
mod objectives;
mod operations;
mod results;
mod submit;

use std::sync::Arc;

use axum::Json;
use axum::extract::State;

use super::AppState;
use super::error::ApiError;
use super::views::is_job_id;
use crate::store::{JobRecord, JobStatus, JobStore, StoreError};

pub(crate) use artefacts::{job_export, job_history, job_plot};
pub(crate) use evaluate::evaluate;
pub(crate) use events::job_events;
pub(crate) use jobs::{cancel_job, delete_job, get_job, list_jobs};
pub(crate) use objectives::{get_objective, list_objectives};
pub(crate) use operations::{healthz, metrics};
pub(crate) use results::{job_pareto, job_result};
pub(crate) use submit::submit_job;

type AppStateRef = State<Arc<AppState>>;

/// Runs `f` on the blocking pool; a panic there is a 500, not a crash.
pub(super) async fn blocking<T: Send + 'static>(
    what: &'static str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(what, e))
}

/// Runs a store call on the blocking pool.
pub(super) async fn db<T: Send + 'static>(
    state: &Arc<AppState>,
    f: impl FnOnce(&dyn JobStore) -> Result<T, StoreError> + Send + 'static,
) -> Result<T, ApiError> {
    let store = state.store.clone();
    blocking("job store", move || f(store.as_ref()))
        .await?
        .map_err(ApiError::from)
}

pub(super) fn check_job_id(id: &str) -> Result<(), ApiError> {
    if is_job_id(id) {
        Ok(())
    } else {
        Err(ApiError::job_not_found(id))
    }
}

pub(super) async fn load_job(state: &Arc<AppState>, id: &str) -> Result<JobRecord, ApiError> {
    check_job_id(id)?;
    let key = id.to_owned();
    db(state, move |s| s.get(&key))
        .await?
        .ok_or_else(|| ApiError::job_not_found(id))
}

pub(super) fn run_dir(state: &AppState, id: &str) -> Result<std::path::PathBuf, ApiError> {
    state.run_dir(id).ok_or_else(|| ApiError::job_not_found(id))
}

pub(super) fn require_succeeded(job: &JobRecord) -> Result<(), ApiError> {
    match job.status {
        JobStatus::Succeeded => Ok(()),
        JobStatus::Queued | JobStatus::Running => Err(ApiError::conflict(
            "job_not_finished",
            format!(
                "job {} is {}; its results exist once it succeeded",
                job.id, job.status
            ),
        )),
        JobStatus::Failed | JobStatus::Cancelled => Err(ApiError::conflict(
            "no_result",
            format!("job {} {}; it has no result", job.id, job.status),
        )),
    }
}

/// A document as the body of an answer, its keys sorted at every level:
/// the order these bodies had when they were built as `serde_json::Value`s
/// (and `result.json`'s own).
pub(super) fn sorted_json<T: serde::Serialize>(
    doc: &T,
) -> Result<Json<serde_json::Value>, ApiError> {
    serde_json::to_value(doc)
        .map(Json)
        .map_err(|e| ApiError::internal("serialising an answer", e))
}
