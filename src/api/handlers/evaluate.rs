//! `POST /v1/evaluate`: one evaluation of given gains.

use std::time::{Duration, Instant};

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::super::engine::{EngineError, Evaluation, JobRequest};
use super::super::error::ApiError;
use super::super::extract::{ApiJson, NoQueryParams};
use super::submit::{check_evaluation_limits, objective_ref};
use super::{AppStateRef, blocking, sorted_json};
use crate::control::Gains;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct EvaluateBody {
    objective: Value,
    gains: Value,
}

/// The answer of `POST /v1/evaluate`.
#[derive(Debug, Serialize)]
pub(crate) struct Evaluated {
    /// The objective's name.
    objective: String,
    /// Flights one evaluation flies.
    scenarios: usize,
    /// Simulated seconds of one evaluation.
    sim_seconds: f64,
    elapsed_seconds: f64,
    result: Evaluation,
}

/// How long a `/v1/evaluate` call waits for a free evaluation slot.
const EVALUATE_WAIT: Duration = Duration::from_secs(30);

pub(crate) async fn evaluate(
    State(state): AppStateRef,
    _q: NoQueryParams,
    ApiJson(body): ApiJson<EvaluateBody>,
) -> Result<Json<Value>, ApiError> {
    let objective = objective_ref(body.objective)?;
    if !body.gains.is_object() {
        return Err(ApiError::unprocessable(
            "invalid_request",
            "gains must be an object (the gains-file schema)",
        )
        .with_field("gains"));
    }
    let permit =
        match tokio::time::timeout(EVALUATE_WAIT, state.evaluate_slots.clone().acquire_owned())
            .await
        {
            Ok(Ok(p)) => p,
            Ok(Err(e)) => return Err(ApiError::internal("evaluation slots", e)),
            Err(_) => {
                let mut e = ApiError::new(
                    StatusCode::TOO_MANY_REQUESTS,
                    "busy",
                    "every evaluation slot stayed busy; retry later",
                );
                e.retry_after = Some(5);
                return Err(e);
            }
        };
    let st = state.clone();
    let gains = body.gains;
    let out = blocking("engine evaluate", move || -> Result<Evaluated, ApiError> {
        let _permit = permit;
        let request = JobRequest {
            objective,
            optimizer: None,
            budget: None,
            seed: None,
            warm_start: None,
            cmaes_strategy: None,
        };
        let prepared = st
            .engine
            .prepare(&request)
            .map_err(|e| ApiError::engine(e, None, "preparing an evaluation"))?;
        check_evaluation_limits(&prepared)?;
        // After the objective and its limits, as the engine checked them.
        let gains = Gains::from_value(&gains).map_err(|e| {
            let field = if e.field == "gains" {
                "gains".to_owned()
            } else {
                format!("gains.{}", e.field)
            };
            ApiError::engine(
                EngineError::invalid("invalid_gains", e.message, Some(&field)),
                None,
                "parsing gains",
            )
        })?;
        let started = Instant::now();
        let result = st
            .engine
            .evaluate(&prepared.objective, &gains)
            .map_err(|e| ApiError::engine(e, None, "evaluating"))?;
        let elapsed = started.elapsed().as_secs_f64();
        st.metrics.evaluate_request.observe_n(elapsed, 1);
        Ok(Evaluated {
            objective: prepared.objective_name,
            scenarios: prepared.scenarios,
            sim_seconds: prepared.sim_seconds_per_eval,
            elapsed_seconds: elapsed,
            result,
        })
    })
    .await??;
    sorted_json(&out)
}
