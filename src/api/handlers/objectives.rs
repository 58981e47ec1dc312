//! The shipped objectives.

use axum::Json;
use axum::extract::State;
use serde_json::{Value, json};

use super::super::error::ApiError;
use super::super::extract::{ApiPath, NoQueryParams};
use super::super::views::is_identifier;
use super::{AppStateRef, blocking};

pub(crate) async fn list_objectives(
    State(state): AppStateRef,
    _q: NoQueryParams,
) -> Result<Json<Value>, ApiError> {
    let engine = state.engine.clone();
    let list = blocking("engine objectives", move || engine.objectives()).await?;
    Ok(Json(json!({ "objectives": list })))
}

pub(crate) async fn get_objective(
    State(state): AppStateRef,
    ApiPath(name): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Json<Value>, ApiError> {
    let not_found = || {
        ApiError::not_found(
            "objective_not_found",
            format!("no objective named {name:?}"),
        )
        .with_field("name")
    };
    if !is_identifier(&name) {
        return Err(not_found());
    }
    let engine = state.engine.clone();
    let key = name.clone();
    blocking("engine objective", move || engine.objective(&key))
        .await?
        .map(Json)
        .ok_or_else(not_found)
}
