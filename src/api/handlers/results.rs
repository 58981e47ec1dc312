//! A succeeded job's result and front.

use axum::Json;
use axum::extract::State;
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use super::super::engine::NO_FRONT;
use super::super::error::ApiError;
use super::super::extract::{ApiPath, NoQueryParams};
use super::{AppStateRef, blocking, job_dir, load_job, require_succeeded, sorted_json};

pub(crate) async fn job_result(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Json<Value>, ApiError> {
    let job = load_job(&state, &id).await?;
    require_succeeded(&job)?;
    let dir = job_dir(&state, &job).await?;
    let engine = state.engine.clone();
    let result = blocking("engine result", move || engine.result(&dir))
        .await?
        .map_err(|e| ApiError::engine(e, Some(&id), "reading the result"))?;
    sorted_json(&result)
}

pub(crate) async fn job_pareto(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    let job = load_job(&state, &id).await?;
    require_succeeded(&job)?;
    let dir = job_dir(&state, &job).await?;
    let engine = state.engine.clone();
    match blocking("engine pareto", move || engine.pareto(&dir)).await? {
        Ok(Some(front)) => Ok(sorted_json(&front)?.into_response()),
        Ok(None) => Err(ApiError::conflict(
            NO_FRONT,
            format!("job {id} tuned a single cost; it has no front"),
        )),
        Err(e) => Err(ApiError::engine(e, Some(&id), "reading the front")),
    }
}
