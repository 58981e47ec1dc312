//! The endpoint handlers. Each validates what it was given, does its blocking
//! work off the async runtime, and answers JSON or an [`ApiError`].

use std::convert::Infallible;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Value, json};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;

use super::artefact;
use super::engine::{JobRequest, NO_FRONT, ObjectiveRef, PreparedJob, UNVALIDATED_GAINS};
use super::error::ApiError;
use super::extract::{
    ApiJson, ApiPath, ExportQueryParams, ListQueryParams, NoQueryParams, PlotQueryParams,
};
use super::hub::{JobEvent, Subscription};
use super::time::now_ms;
use super::views::{is_identifier, is_job_id, job_json, new_job_id, progress_json};
use super::{AppState, limits, wait_shutdown};
use crate::export::{Format, UnknownFormat};
use crate::store::{
    CancelOutcome, Created, DeleteOutcome, JobRecord, JobStatus, JobStore, ListQuery, NewJob,
    StoreError,
};

type AppStateRef = State<Arc<AppState>>;

/// Runs `f` on the blocking pool; a panic there is a 500, not a crash.
async fn blocking<T: Send + 'static>(
    what: &'static str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(what, e))
}

/// Runs a store call on the blocking pool.
async fn db<T: Send + 'static>(
    state: &Arc<AppState>,
    f: impl FnOnce(&dyn JobStore) -> Result<T, StoreError> + Send + 'static,
) -> Result<T, ApiError> {
    let store = state.store.clone();
    blocking("job store", move || f(store.as_ref()))
        .await?
        .map_err(ApiError::from)
}

fn check_job_id(id: &str) -> Result<(), ApiError> {
    if is_job_id(id) {
        Ok(())
    } else {
        Err(ApiError::job_not_found(id))
    }
}

async fn load_job(state: &Arc<AppState>, id: &str) -> Result<JobRecord, ApiError> {
    check_job_id(id)?;
    let key = id.to_owned();
    db(state, move |s| s.get(&key))
        .await?
        .ok_or_else(|| ApiError::job_not_found(id))
}

fn run_dir(state: &AppState, id: &str) -> Result<std::path::PathBuf, ApiError> {
    state.run_dir(id).ok_or_else(|| ApiError::job_not_found(id))
}

// ---------------------------------------------------------------- submission

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SubmitBody {
    /// An objective name, or an inline objective object.
    objective: Value,
    #[serde(default)]
    optimizer: Option<String>,
    #[serde(default, deserialize_with = "crate::tune::whole::opt_u64")]
    budget: Option<u64>,
    #[serde(default, deserialize_with = "crate::tune::whole::opt_u64")]
    seed: Option<u64>,
}

fn objective_ref(v: Value) -> Result<ObjectiveRef, ApiError> {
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

/// `export?pick=` as the contract's pattern says it (`api/openapi.yaml`,
/// checked by a test): an index of at most 18 digits fits a `usize`.
pub(crate) const PICK_PATTERN: &str =
    "^(knee|index:[0-9]{1,18}|min:(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att))$";
/// `export?where=`: numbers with at most 15 digits either side of the point
/// and a two-digit exponent are finite, so every match parses.
pub(crate) const WHERE_PATTERN: &str = "^(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att)<=-?[0-9]{1,15}(\\.[0-9]{1,15})?([eE][+-]?[0-9]{1,2})?(,(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att)<=-?[0-9]{1,15}(\\.[0-9]{1,15})?([eE][+-]?[0-9]{1,2})?)*$";
/// `export?format=`: a format's name or extension in any case, ASCII
/// whitespace around it. Spelt out rather than `\s`, which is Unicode
/// whitespace in JSON Schema (U+FEFF too), in Python (U+0085 too) and in
/// Rust's `str::trim` (U+0085, not U+FEFF): checked first, so the server
/// takes exactly what the contract's pattern says.
pub(crate) const FORMAT_PATTERN: &str = "^[ \\t\\n\\v\\f\\r]*([jJ][sS][oO][nN]|[tT][oO][mM][lL]|[yY][aA][mM][lL]|[yY][mM][lL]|[cC]|[hH]|[rR][uU][sS][tT]|[rR][sS]|[mM][aA][tT][lL][aA][bB]|[mM]|[mM][aA][rR][kK][dD][oO][wW][nN]|[mM][dD]|[cC][sS][vV])[ \\t\\n\\v\\f\\r]*$";
static FORMAT_RE: std::sync::LazyLock<regex::Regex> =
    std::sync::LazyLock::new(|| regex::Regex::new(FORMAT_PATTERN).expect("format pattern"));
static PICK_RE: std::sync::LazyLock<regex::Regex> =
    std::sync::LazyLock::new(|| regex::Regex::new(PICK_PATTERN).expect("pick pattern"));
static WHERE_RE: std::sync::LazyLock<regex::Regex> =
    std::sync::LazyLock::new(|| regex::Regex::new(WHERE_PATTERN).expect("where pattern"));

/// The service's limits on what one evaluation may cost.
fn check_evaluation_limits(p: &PreparedJob) -> Result<(), ApiError> {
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
    let mut resp = (StatusCode::ACCEPTED, Json(job_json(job, now_ms()))).into_response();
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
    if let Some(b) = body.budget {
        check_budget(b, "budget")?;
    }
    let budget_field = if body.budget.is_some() {
        "budget"
    } else {
        "objective.optimizer.budget"
    };
    let request = JobRequest {
        objective: objective_ref(body.objective)?,
        optimizer: body.optimizer,
        budget: body.budget,
        seed: body.seed,
    };
    let engine = state.engine.clone();
    let prepared = blocking("engine prepare", move || engine.prepare(&request))
        .await?
        .map_err(|e| ApiError::from_field_error(StatusCode::UNPROCESSABLE_ENTITY, e))?;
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

// ---------------------------------------------------------------- jobs

pub(crate) async fn list_jobs(
    State(state): AppStateRef,
    ListQueryParams(q): ListQueryParams,
) -> Result<Json<Value>, ApiError> {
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
    Ok(Json(json!({
        "jobs": page.jobs.iter().map(|j| job_json(j, now)).collect::<Vec<_>>(),
        "next_cursor": page.next_cursor.map(|c| c.to_string()),
    })))
}

pub(crate) async fn get_job(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Json<Value>, ApiError> {
    let job = load_job(&state, &id).await?;
    Ok(Json(job_json(&job, now_ms())))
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
            Ok((StatusCode::OK, Json(job_json(&job, now_ms()))).into_response())
        }
        CancelOutcome::Requested(job) => {
            // Not running here means the thread is just starting: it re-reads
            // `cancel_requested` before running the engine.
            state.workers.cancel(&id);
            Ok((StatusCode::ACCEPTED, Json(job_json(&job, now_ms()))).into_response())
        }
        CancelOutcome::AlreadyFinished(job) if job.status == JobStatus::Cancelled => {
            Ok((StatusCode::OK, Json(job_json(&job, now_ms()))).into_response())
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
        super::retention::delete_job(s, &jobs_dir, &key)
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

fn require_succeeded(job: &JobRecord) -> Result<(), ApiError> {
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

/// A download name that is safe inside `filename="…"`.
fn safe_file_name(name: &str) -> String {
    let cleaned: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .take(128)
        .collect();
    let cleaned = cleaned.trim_start_matches('.').to_owned();
    if cleaned.is_empty() {
        "export".to_owned()
    } else {
        cleaned
    }
}

pub(crate) async fn job_export(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    ExportQueryParams(q): ExportQueryParams,
) -> Result<Response, ApiError> {
    let given = q.get("format").ok_or_else(|| {
        ApiError::bad_request(
            "missing_parameter",
            "the format query parameter is required",
        )
        .with_field("format")
    })?;
    // The contract's pattern, then the parser of `quadtune export --format`,
    // so that the URL takes the same spellings (any case, an extension such
    // as `h`; only ASCII whitespace around it, as the pattern says). The engine is
    // given the format's canonical name, a fixed string: nothing from the
    // request reaches it.
    let format: &'static str = Some(given)
        .filter(|g| FORMAT_RE.is_match(g))
        .ok_or_else(|| UnknownFormat {
            given: given.to_owned(),
        })
        .and_then(str::parse::<Format>)
        .map_err(|e: UnknownFormat| {
            ApiError::bad_request("unknown_format", e.to_string()).with_field("format")
        })?
        .name();
    let allow_unvalidated = match q.get("allow_unvalidated") {
        None | Some("false") => false,
        Some("true") => true,
        Some(_) => {
            return Err(ApiError::bad_request(
                "invalid_parameter",
                "allow_unvalidated must be true or false",
            )
            .with_field("allow_unvalidated"));
        }
    };
    // A point of a trade-off run's front: `pick=knee|index:N|min:METRIC`,
    // `where=METRIC<=VALUE[,METRIC<=VALUE…]`. Checked here, so that a bad
    // rule is a 400 before the job is looked up.
    let pick = q.get("pick").map(str::to_owned);
    let conditions: Vec<String> = q
        .get("where")
        .map(|w| w.split(',').map(str::to_owned).collect())
        .unwrap_or_default();
    // The contract's patterns first: what they let through parses.
    for (name, pattern, form) in [
        ("pick", &*PICK_RE, "knee, index:N or min:METRIC"),
        ("where", &*WHERE_RE, "METRIC<=NUMBER[,METRIC<=NUMBER…]"),
    ] {
        if let Some(v) = q.get(name)
            && !pattern.is_match(v)
        {
            return Err(ApiError::bad_request(
                "invalid_parameter",
                format!(
                    "{name} must read {form}, METRIC one of {}",
                    <crate::tune::objective::Metric as crate::names::Named>::name_list()
                ),
            )
            .with_field(name));
        }
    }
    match &pick {
        Some(rule) => {
            crate::tune::pareto::Pick::parse(rule, &conditions).map_err(|e| {
                if e.field == "where" {
                    // Well-formed, but conditions select among points of
                    // min:METRIC only: unprocessable, as no_point is.
                    ApiError::unprocessable("invalid_parameter", e.message).with_field("where")
                } else {
                    let field = if e.field.starts_with("--where") {
                        "where"
                    } else {
                        "pick"
                    };
                    ApiError::bad_request("invalid_parameter", e.to_string()).with_field(field)
                }
            })?;
        }
        None if !conditions.is_empty() => {
            return Err(ApiError::unprocessable(
                "invalid_parameter",
                "where applies only with pick=min:METRIC",
            )
            .with_field("where"));
        }
        None => {}
    }
    let job = load_job(&state, &id).await?;
    require_succeeded(&job)?;
    let dir = run_dir(&state, &id)?;
    let engine = state.engine.clone();
    let export = blocking("engine export", move || match &pick {
        Some(rule) => engine.export_pick(&dir, format, allow_unvalidated, rule, &conditions),
        None => engine.export(&dir, format, allow_unvalidated),
    })
    .await?
    .map_err(|e| {
        if e.code == UNVALIDATED_GAINS || e.code == NO_FRONT {
            ApiError::from_field_error(StatusCode::CONFLICT, e)
        } else if e.code == "no_point" || e.code == "invalid_parameter" {
            ApiError::from_field_error(StatusCode::UNPROCESSABLE_ENTITY, e)
        } else if e.field.as_deref() == Some("format") {
            ApiError::from_field_error(StatusCode::BAD_REQUEST, e)
        } else if e.message.contains(artefact::NOT_SERVED) {
            not_served(&id, std::io::Error::other(e.message))
        } else {
            ApiError::internal("exporting", e)
        }
    })?;
    let content_type = HeaderValue::from_str(&export.content_type)
        .unwrap_or(HeaderValue::from_static("application/octet-stream"));
    let disposition = HeaderValue::from_str(&format!(
        "attachment; filename=\"{}\"",
        safe_file_name(&export.file_name)
    ))
    .unwrap_or(HeaderValue::from_static("attachment"));
    Ok((
        [
            (header::CONTENT_TYPE, content_type),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        export.body,
    )
        .into_response())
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

pub(crate) async fn job_history(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    let job = load_job(&state, &id).await?;
    // As `result`: 409 until the job has finished (the history is written
    // at the end of a run); a failed or cancelled job serves the history it
    // left, if any.
    if !job.status.is_terminal() {
        require_succeeded(&job)?;
    }
    let dir = run_dir(&state, &id)?;
    let engine = state.engine.clone();
    match blocking("engine history", move || engine.history_csv(&dir)).await? {
        Ok(csv) => Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], csv).into_response()),
        Err(e) if e.contains(artefact::NOT_SERVED) => {
            Err(not_served(&id, std::io::Error::other(e)))
        }
        Err(e) if job.status == JobStatus::Succeeded => {
            Err(ApiError::internal("reading the history", e))
        }
        Err(_) => Err(ApiError::conflict(
            "no_result",
            format!("job {id} {} and left no history", job.status),
        )),
    }
}

pub(crate) async fn job_plot(
    State(state): AppStateRef,
    ApiPath((id, file)): ApiPath<(String, String)>,
    PlotQueryParams(q): PlotQueryParams,
) -> Result<Response, ApiError> {
    let names = state.engine.plot_names();
    let unknown = || {
        let known: Vec<String> = names.iter().map(|n| format!("{n}.png")).collect();
        ApiError::not_found(
            "unknown_plot",
            format!("no plot {file:?}; plots are {}", known.join(", ")),
        )
        .with_field("name")
    };
    let stem = file.strip_suffix(".png").ok_or_else(unknown)?;
    // The name used for the path is the engine's own static string, never the
    // request's.
    let name: &'static str = names
        .iter()
        .copied()
        .find(|n| *n == stem && is_identifier(n))
        .ok_or_else(unknown)?;
    let job = load_job(&state, &id).await?;
    let dir = run_dir(&state, &id)?;
    if job.status == JobStatus::Succeeded {
        let engine = state.engine.clone();
        let at = dir.clone();
        // A run directory that cannot be drawn from (tampered with, or
        // deleted meanwhile) has no such plot: the read below says so.
        if let Err(e) = blocking("drawing plots", move || engine.render_plots(&at)).await? {
            tracing::warn!("job {id}: cannot draw its plots: {e}");
        }
    }
    let file = format!("{name}.png");
    let rel: Vec<String> = match q.get("scenario") {
        None => vec![file],
        Some(scenario) => {
            let plots = dir.join("plots");
            let entry = find_subdir(&plots, scenario)
                .await
                .and_then(|e| e.into_string().ok())
                .ok_or_else(|| {
                    ApiError::not_found(
                        "unknown_scenario",
                        format!("job {id} has no plots for a scenario {scenario:?}"),
                    )
                    .with_field("scenario")
                })?;
            vec!["plots".to_owned(), entry, file]
        }
    };
    let read = blocking("reading a plot", move || {
        let rel: Vec<&str> = rel.iter().map(String::as_str).collect();
        artefact::read(&dir, &rel)
    })
    .await?;
    match read {
        Ok(bytes) => Ok(([(header::CONTENT_TYPE, "image/png")], bytes).into_response()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(ApiError::not_found(
            "not_available",
            format!("job {id} ({}) has no such plot", job.status),
        )),
        Err(e) => Err(not_served(&id, e)),
    }
}

/// An artefact that exists but is not a regular file inside the job's
/// directory (a planted link, say): logged, and to the client as absent.
fn not_served(id: &str, e: std::io::Error) -> ApiError {
    tracing::warn!("job {id}: refused to serve an artefact: {e}");
    ApiError::not_found("not_available", format!("job {id} has no such artefact"))
}

/// The subdirectory of `dir` named `name`, as read from the disk: the path is
/// built from the directory entry, so no request string (`..`, `a/b`) can
/// point elsewhere.
async fn find_subdir(dir: &std::path::Path, name: &str) -> Option<std::ffi::OsString> {
    let mut entries = tokio::fs::read_dir(dir).await.ok()?;
    while let Ok(Some(entry)) = entries.next_entry().await {
        if entry.file_name() == std::ffi::OsStr::new(name)
            && entry.file_type().await.is_ok_and(|t| t.is_dir())
        {
            return Some(entry.file_name());
        }
    }
    None
}

// ---------------------------------------------------------------- events

fn sse_event(name: &str, data: &Value) -> Result<Event, Infallible> {
    Ok(Event::default().event(name).data(data.to_string()))
}

pub(crate) async fn job_events(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    check_job_id(&id)?;
    // Subscribe before reading, so the end cannot slip between the two.
    let sub = state.hub.subscribe(&id);
    let job = load_job(&state, &id).await?;
    let (tx, rx) = mpsc::channel(16);
    tokio::spawn(pump_events(state.clone(), sub, job, tx));
    Ok(Sse::new(ReceiverStream::new(rx))
        .keep_alive(KeepAlive::default())
        .into_response())
}

/// Feeds one SSE connection: a `status` event with the job, `progress` events
/// while it runs, `status` on changes, and `end` with the final job, after
/// which the stream closes. Ends early (without `end`) on server shutdown.
async fn pump_events(
    state: Arc<AppState>,
    mut sub: Subscription,
    job: JobRecord,
    tx: mpsc::Sender<Result<Event, Infallible>>,
) {
    let id = job.id.clone();
    let mut shutdown = state.shutdown.clone();
    let first = job_json(&job, now_ms());
    if job.status.is_terminal() {
        let _ = tx.send(sse_event("status", &first)).await;
        let _ = tx.send(sse_event("end", &first)).await;
        return;
    }
    if tx.send(sse_event("status", &first)).await.is_err() {
        return;
    }
    let mut last_status = job.status;
    // Events are hints; a slow re-read also catches changes made elsewhere.
    let mut poll = tokio::time::interval(Duration::from_secs(2));
    poll.tick().await;
    loop {
        let reread = tokio::select! {
            _ = wait_shutdown(&mut shutdown) => return,
            _ = tx.closed() => return,
            _ = poll.tick() => true,
            ev = sub.recv() => match ev {
                Ok(JobEvent::Progress { evaluations, budget, best_cost, hypervolume, elapsed_seconds, recent }) => {
                    let mut data = progress_json(
                        JobStatus::Running, evaluations, budget, best_cost, Some(elapsed_seconds),
                    );
                    data["id"] = Value::String(id.clone());
                    if let Some(hv) = hypervolume {
                        data["hypervolume"] = json!(hv);
                    }
                    data["recent"] = json!(recent.iter().map(|&(n, c)| json!([n, c])).collect::<Vec<_>>());
                    if tx.send(sse_event("progress", &data)).await.is_err() {
                        return;
                    }
                    false
                }
                Ok(JobEvent::Status | JobEvent::End) => true,
                Err(broadcast::error::RecvError::Lagged(_)) => true,
                Err(broadcast::error::RecvError::Closed) => return,
            },
        };
        if !reread {
            continue;
        }
        let key = id.clone();
        let job = match db(&state, move |s| s.get(&key)).await {
            Ok(Some(job)) => job,
            Ok(None) => return,
            Err(_) => continue,
        };
        let data = job_json(&job, now_ms());
        if job.status.is_terminal() {
            let _ = tx.send(sse_event("end", &data)).await;
            return;
        }
        if job.status != last_status {
            last_status = job.status;
            if tx.send(sse_event("status", &data)).await.is_err() {
                return;
            }
        }
    }
}

// ---------------------------------------------------------------- objectives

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

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct EvaluateBody {
    objective: Value,
    gains: Value,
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
    let out = blocking("engine evaluate", move || -> Result<Value, ApiError> {
        let _permit = permit;
        let request = JobRequest {
            objective,
            optimizer: None,
            budget: None,
            seed: None,
        };
        let prepared = st
            .engine
            .prepare(&request)
            .map_err(|e| ApiError::from_field_error(StatusCode::UNPROCESSABLE_ENTITY, e))?;
        check_evaluation_limits(&prepared)?;
        let started = Instant::now();
        let result = st
            .engine
            .evaluate(&prepared.objective, &gains)
            .map_err(|e| ApiError::from_field_error(StatusCode::UNPROCESSABLE_ENTITY, e))?;
        let elapsed = started.elapsed().as_secs_f64();
        st.metrics.evaluate_request.observe_n(elapsed, 1);
        Ok(json!({
            "objective": prepared.objective_name,
            "scenarios": prepared.scenarios,
            "sim_seconds": prepared.sim_seconds_per_eval,
            "elapsed_seconds": elapsed,
            "result": result,
        }))
    })
    .await??;
    Ok(Json(out))
}

// ---------------------------------------------------------------- operations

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
    let text = state.metrics.render(&super::prometheus::Snapshot {
        counts: &counts,
        running_here: state.workers.running_count(),
        slots: state.slots,
        queue_limit: state.queue_limit,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_are_sanitised() {
        assert_eq!(safe_file_name("gains.h"), "gains.h");
        assert_eq!(safe_file_name("../../etc/passwd"), "_.._etc_passwd");
        assert_eq!(safe_file_name("a\"b\r\n.h"), "a_b__.h");
        assert_eq!(safe_file_name(""), "export");
    }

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

#[cfg(test)]
mod pattern_tests {
    use super::*;

    #[test]
    fn the_contract_has_the_patterns_the_server_checks() {
        let yaml = include_str!("../../api/openapi.yaml");
        for p in [FORMAT_PATTERN, PICK_PATTERN, WHERE_PATTERN] {
            assert!(
                yaml.contains(&format!("pattern: '{p}'")),
                "{p} not in the contract"
            );
        }
        // Every spelling the pattern lets through is a format, and every
        // name and extension is let through, in any case, padded with ASCII
        // whitespace; other whitespace is not (`str::trim` would take
        // U+0085, JSON Schema's `\s` U+FEFF).
        for f in Format::ALL {
            for word in [f.name(), f.extension()] {
                for spelt in [
                    word.to_owned(),
                    word.to_ascii_uppercase(),
                    format!(" \t{word}\r\n\u{b}\u{c}"),
                ] {
                    assert!(FORMAT_RE.is_match(&spelt), "{spelt:?}");
                    assert_eq!(spelt.parse::<Format>().unwrap(), f, "{spelt:?}");
                }
            }
        }
        assert!(FORMAT_RE.is_match("YmL") && "YmL".parse::<Format>().is_ok());
        for bad in [
            "",
            " ",
            "pdf",
            "jsonx",
            "j son",
            "\u{85}json",
            "\u{feff}json",
            "json\u{a0}",
        ] {
            assert!(!FORMAT_RE.is_match(bad), "{bad:?}");
        }
        for m in <crate::tune::objective::Metric as crate::names::Named>::name_list().split(", ") {
            assert!(PICK_PATTERN.contains(m) && WHERE_PATTERN.contains(m), "{m}");
        }
        for ok in ["knee", "index:0", "index:999999999999999999", "min:tv_att"] {
            assert!(PICK_RE.is_match(ok), "{ok}");
            assert!(crate::tune::pareto::Pick::parse(ok, &[]).is_ok(), "{ok}");
        }
        for bad in [
            "",
            "knee\n",
            "index:+1",
            "index:",
            "min:TV_ATT",
            " knee",
            "á",
        ] {
            assert!(!PICK_RE.is_match(bad), "{bad:?}");
        }
        for ok in [
            "tv_att<=500",
            "tv_att<=-1.5e-12,max_pos<=999999999999999.999999999999999E99",
        ] {
            assert!(WHERE_RE.is_match(ok), "{ok}");
            let conds: Vec<String> = ok.split(',').map(str::to_owned).collect();
            assert!(
                crate::tune::pareto::Pick::parse("min:ise_pos", &conds).is_ok(),
                "{ok}"
            );
        }
        for bad in [
            "tv_att <= 5",
            "tv_att<=inf",
            "tv_att<=1e999",
            "tv_att<=5,",
            "tv_att<5",
        ] {
            assert!(!WHERE_RE.is_match(bad), "{bad:?}");
        }
    }
}
