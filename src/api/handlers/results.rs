//! A succeeded job's result and front.

use axum::Json;
use axum::extract::State;
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use super::super::artefact;
use super::super::engine::NO_FRONT;
use super::super::error::ApiError;
use super::super::extract::{ApiPath, NoQueryParams};
use super::{AppStateRef, blocking, load_job, not_served, require_succeeded, run_dir};

pub(crate) async fn job_result(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Json<Value>, ApiError> {
    let job = load_job(&state, &id).await?;
    require_succeeded(&job)?;
    let dir = run_dir(&state, &id)?;
    let engine = state.engine.clone();
    let result = blocking("engine result", move || engine.result(&dir))
        .await?
        .map_err(|e| {
            if e.contains(artefact::NOT_SERVED) {
                not_served(&id, std::io::Error::other(e))
            } else {
                ApiError::internal("reading the result", e)
            }
        })?;
    Ok(Json(result))
}

pub(crate) async fn job_pareto(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    let job = load_job(&state, &id).await?;
    require_succeeded(&job)?;
    let dir = run_dir(&state, &id)?;
    let engine = state.engine.clone();
    match blocking("engine pareto", move || engine.pareto(&dir)).await? {
        Ok(Some(front)) => Ok(axum::Json(front).into_response()),
        Ok(None) => Err(ApiError::conflict(
            NO_FRONT,
            format!("job {id} tuned a single cost; it has no front"),
        )),
        Err(e) if e.contains(artefact::NOT_SERVED) => {
            Err(not_served(&id, std::io::Error::other(e)))
        }
        Err(e) => Err(ApiError::internal("reading the front", e)),
    }
}
