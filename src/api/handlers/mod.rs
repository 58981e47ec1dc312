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

use super::error::ApiError;
use super::views::is_job_id;
use super::{AppState, artefact};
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

/// The run directory of `job` on this node. For a finished job it is a
/// whole copy of what the finishing attempt left, brought from the store
/// when this node has none (the job ran on another node, or this node's
/// copy is of an earlier attempt); a job the store kept no files of (one
/// that finished before it did) is served from the directory as it is.
pub(super) async fn job_dir(
    state: &Arc<AppState>,
    job: &JobRecord,
) -> Result<std::path::PathBuf, ApiError> {
    let dir = state
        .run_dir(&job.id)
        .ok_or_else(|| ApiError::job_not_found(&job.id))?;
    if !job.status.is_terminal() {
        return Ok(dir);
    }
    let (store, id, attempt, at) = (
        state.store.clone(),
        job.id.clone(),
        job.attempt,
        dir.clone(),
    );
    blocking("bringing a run directory", move || {
        if artefact::is_copy_of(&at, attempt) {
            return Ok(());
        }
        match store.run_files(&id).map_err(ApiError::from)? {
            Some(stored) => artefact::current_copy(&at, &stored)
                .map_err(|e| ApiError::internal("bringing the run directory from the store", e)),
            None => Ok(()),
        }
    })
    .await??;
    Ok(dir)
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
