//! `POST /v1/jobs`: a job's submission, its limits and idempotency.

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::Value;

use super::super::AppState;
use super::super::artefact;
use super::super::engine::{EngineError, JobRequest, ObjectiveRef, OptimizerKind, PreparedJob};
use super::super::error::ApiError;
use super::super::extract::{ApiJson, NoQueryParams};
use super::super::limits;
use super::super::time::now_ms;
use super::super::views::{JobView, is_identifier, is_job_id, new_job_id};
use super::{AppStateRef, blocking, db, job_dir};
use crate::optim::CmaesStrategy;
use crate::store::{Created, JobRecord, JobStatus, NewJob};
use crate::tune::warm::{OPTIMIZER_STATE, OptimizerState};
use std::sync::Arc;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SubmitBody {
    /// An objective name, or an inline objective object.
    objective: Value,
    #[serde(default)]
    optimizer: Option<String>,
    /// Any JSON number, checked by [`budget_of`]: a budget past what a u64
    /// holds is told the service's range too, not the type's.
    #[serde(default)]
    budget: Option<f64>,
    #[serde(default, deserialize_with = "crate::tune::whole::opt_u64")]
    seed: Option<u64>,
    /// The id of a succeeded job to warm-start from.
    #[serde(default)]
    warm_start: Option<String>,
    /// CMA-ES's strategy, by name.
    #[serde(default)]
    cmaes_strategy: Option<String>,
}

/// The optimiser state a succeeded job left, for `warm_start`.
async fn warm_state(st: &Arc<AppState>, id: &str) -> Result<OptimizerState, ApiError> {
    let field = |e: ApiError| e.with_field("warm_start");
    let unknown = || {
        field(ApiError::unprocessable(
            "unknown_warm_start",
            format!("no job {id:?} to warm-start from"),
        ))
    };
    if !is_job_id(id) {
        return Err(unknown());
    }
    let key = id.to_owned();
    let job = db(st, move |s| s.get(&key)).await?.ok_or_else(unknown)?;
    if job.status != JobStatus::Succeeded {
        return Err(field(ApiError::conflict(
            "warm_start_not_finished",
            format!(
                "job {id} is {}; only a succeeded job can be warm-started from",
                job.status
            ),
        )));
    }
    let dir = job_dir(st, &job).await?;
    let text = blocking("reading a warm start", move || {
        artefact::read_to_string(&dir, &[OPTIMIZER_STATE])
    })
    .await?
    .map_err(|_| {
        field(ApiError::unprocessable(
            "no_warm_start",
            format!(
                "job {id} left no {OPTIMIZER_STATE} (a trade-off job cannot be warm-started from)"
            ),
        ))
    })?;
    serde_json::from_str(&text).map_err(|e| {
        field(ApiError::unprocessable(
            "no_warm_start",
            format!("job {id}'s {OPTIMIZER_STATE}: {e}"),
        ))
    })
}

pub(super) fn objective_ref(v: Value) -> Result<ObjectiveRef, ApiError> {
    match v {
        Value::String(name) if is_identifier(&name) => Ok(ObjectiveRef::Named(name)),
        Value::String(name) => Err(ApiError::unprocessable(
            "invalid_objective_name",
            format!("{name:?} is not an objective name: names are 1 to 64 of [a-z0-9_-]"),
        )
        .with_field("objective")),
        Value::Object(_) => Ok(ObjectiveRef::Inline(v)),
        _ => Err(ApiError::unprocessable(
            "invalid_request",
            "objective must be the name of an objective or an inline objective object",
        )
        .with_field("objective")),
    }
}

fn limit_exceeded(field: &str, message: String) -> ApiError {
    ApiError::unprocessable("limit_exceeded", message).with_field(field)
}

/// The request's `budget`: a whole number from 1 to the limit.
fn budget_of(v: f64) -> Result<u64, ApiError> {
    if !(v.is_finite() && v.fract() == 0.0 && v >= 1.0) {
        return Err(ApiError::unprocessable(
            "invalid_budget",
            format!(
                "budget is {v}, must be a whole number from 1 to {}",
                limits::MAX_BUDGET
            ),
        )
        .with_field("budget"));
    }
    if v > limits::MAX_BUDGET as f64 {
        return Err(limit_exceeded(
            "budget",
            format!(
                "budget {v} is over the limit of {} evaluations",
                limits::MAX_BUDGET
            ),
        ));
    }
    Ok(v as u64)
}

/// `field` names where the budget came from: the request's `budget`, or the
/// objective's own `optimizer.budget` when the request has none.
fn check_budget(budget: u64, field: &str) -> Result<(), ApiError> {
    if budget == 0 {
        return Err(
            ApiError::unprocessable("invalid_budget", "budget must be at least 1")
                .with_field(field),
        );
    }
    if budget > limits::MAX_BUDGET {
        return Err(limit_exceeded(
            field,
            format!(
                "budget {budget} is over the limit of {} evaluations",
                limits::MAX_BUDGET
            ),
        ));
    }
    Ok(())
}

/// The service's limits on what one evaluation may cost.
pub(super) fn check_evaluation_limits(p: &PreparedJob) -> Result<(), ApiError> {
    if p.scenarios > limits::MAX_SCENARIOS {
        return Err(limit_exceeded(
            "objective.scenarios",
            format!(
                "the objective has {} scenarios; at most {} are allowed",
                p.scenarios,
                limits::MAX_SCENARIOS
            ),
        ));
    }
    let secs = p.sim_seconds_per_eval;
    if !secs.is_finite() || secs > limits::MAX_SIM_SECONDS_PER_EVAL {
        return Err(limit_exceeded(
            "objective",
            format!(
                "one evaluation simulates {secs:.4e} s; at most {} s are allowed",
                limits::MAX_SIM_SECONDS_PER_EVAL
            ),
        ));
    }
    Ok(())
}

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let bad = || {
        ApiError::bad_request(
            "invalid_idempotency_key",
            "Idempotency-Key must be 1 to 255 visible ASCII characters",
        )
        .with_field("Idempotency-Key")
    };
    let s = v.to_str().map_err(|_| bad())?;
    if s.is_empty() || s.len() > 255 || !s.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(bad());
    }
    Ok(Some(s.to_owned()))
}

fn accepted(job: &JobRecord, key: Option<&str>, replayed: bool) -> Response {
    let mut resp = (StatusCode::ACCEPTED, Json(JobView::new(job, now_ms()))).into_response();
    let h = resp.headers_mut();
    if let Ok(loc) = HeaderValue::from_str(&format!("/v1/jobs/{}", job.id)) {
        h.insert(header::LOCATION, loc);
    }
    if let Some(k) = key.and_then(|k| HeaderValue::from_str(k).ok()) {
        h.insert("idempotency-key", k);
    }
    if replayed {
        h.insert("idempotent-replayed", HeaderValue::from_static("true"));
    }
    resp
}

pub(crate) async fn submit_job(
    State(state): AppStateRef,
    _q: NoQueryParams,
    headers: HeaderMap,
    ApiJson(body): ApiJson<SubmitBody>,
) -> Result<Response, ApiError> {
    let key = idempotency_key(&headers)?;
    let budget = body.budget.map(budget_of).transpose()?;
    let budget_field = if budget.is_some() {
        "budget"
    } else {
        "objective.optimizer.budget"
    };
    let objective = objective_ref(body.objective)?;
    // The optimiser's name, parsed here: no request string reaches the engine.
    let optimizer = body
        .optimizer
        .as_deref()
        .map(|name| {
            name.parse::<OptimizerKind>().map_err(|e| {
                ApiError::engine(
                    EngineError::invalid("unknown_optimizer", e.to_string(), Some("optimizer")),
                    None,
                    "parsing the optimizer",
                )
            })
        })
        .transpose()?;
    let cmaes_strategy = body
        .cmaes_strategy
        .as_deref()
        .map(|name| {
            name.parse::<CmaesStrategy>().map_err(|e| {
                ApiError::unprocessable("unknown_cmaes_strategy", e.to_string())
                    .with_field("cmaes_strategy")
            })
        })
        .transpose()?;
    let warm_start = match &body.warm_start {
        Some(id) => Some(warm_state(&state, id).await?),
        None => None,
    };
    let request = JobRequest {
        objective,
        optimizer,
        budget,
        seed: body.seed,
        warm_start,
        cmaes_strategy,
    };
    let engine = state.engine.clone();
    let prepared = blocking("engine prepare", move || engine.prepare(&request))
        .await?
        .map_err(|e| ApiError::engine(e, None, "preparing a job"))?;
    check_budget(prepared.budget, budget_field)?;
    check_evaluation_limits(&prepared)?;
    // Through text and back, as the store keeps it, so that a retry compares
    // equal to the stored request whatever the float parser rounds.
    let request_json = serde_json::to_string(&prepared)
        .and_then(|text| serde_json::from_str::<Value>(&text))
        .map_err(|e| ApiError::internal("serialising a job", e))?;
    let new = NewJob {
        id: new_job_id(),
        idempotency_key: key.clone(),
        request: request_json.clone(),
        budget: prepared.budget,
    };
    let queue_limit = state.queue_limit;
    match db(&state, move |s| s.create(new, Some(queue_limit))).await? {
        Created::New(job) => {
            state.workers.wake.notify_one();
            Ok(accepted(&job, key.as_deref(), false))
        }
        Created::Existing(job) if job.request == request_json => {
            Ok(accepted(&job, key.as_deref(), true))
        }
        Created::Existing(job) => Err(ApiError::conflict(
            "idempotency_conflict",
            format!(
                "this Idempotency-Key was used for job {} with a different request",
                job.id
            ),
        )
        .with_field("Idempotency-Key")),
        Created::QueueFull { queued } => {
            let mut e = ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                "queue_full",
                format!("{queued} jobs are queued, the limit; retry later"),
            );
            e.retry_after = Some(10);
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    #[test]
    fn objective_refs() {
        assert_eq!(
            objective_ref(json!("paper")).unwrap(),
            ObjectiveRef::Named("paper".into())
        );
        assert_eq!(
            objective_ref(json!("../x")).unwrap_err().field.as_deref(),
            Some("objective")
        );
        assert!(matches!(
            objective_ref(json!({"a": 1})).unwrap(),
            ObjectiveRef::Inline(_)
        ));
        assert_eq!(objective_ref(json!(3)).unwrap_err().status.as_u16(), 422);
    }
}
