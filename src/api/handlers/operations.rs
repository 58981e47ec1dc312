//! Health and metrics.

use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use super::super::error::ApiError;
use super::super::extract::NoQueryParams;
use super::{AppStateRef, db};

pub(crate) async fn healthz(State(state): AppStateRef) -> Response {
    match db(&state, |s| s.ping()).await {
        Ok(()) => Json(json!({"status": "ok"})).into_response(),
        Err(_) => (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(json!({"status": "unavailable"})),
        )
            .into_response(),
    }
}

pub(crate) async fn metrics(
    State(state): AppStateRef,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    let counts = db(&state, |s| s.counts()).await?;
    let within = state.node.lease;
    let workers_alive = db(&state, move |s| s.workers_alive(within)).await?;
    let text = state.metrics.render(&super::super::prometheus::Snapshot {
        counts: &counts,
        running_here: state.workers.running_count(),
        slots: state.slots,
        queue_limit: state.queue_limit,
        workers_alive,
    });
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response())
}
