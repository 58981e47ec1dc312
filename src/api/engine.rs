//! The boundary between the service and the tuning engine.
//!
//! The service owns HTTP, the queue, durability and limits; the engine owns
//! objectives, simulation and optimisation. Everything the service needs from
//! the engine goes through [`Engine`], so the service can be tested against
//! a fake (`tests/common/fake.rs`, not part of the library), and so the
//! service's guarantees (limits, paths, durability) hold whatever an engine
//! implementation does.
//!
//! Every method is synchronous: the service calls them from blocking threads
//! (`spawn_blocking` or a dedicated OS thread per job), never from the async
//! runtime, so an engine may freely do file I/O or use rayon.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

/// What the service needs from the tuning engine. Implemented by the real
/// engine ([`super::tuning::TuningEngine`]) and by a fake in the tests.
pub trait Engine: Send + Sync + 'static {
    /// The objectives available by name (the files in `objectives/`).
    fn objectives(&self) -> Vec<ObjectiveSummary>;
    /// The objective file of that name. The service only passes identifiers
    /// (`[a-z0-9_-]{1,64}`).
    fn objective(&self, name: &str) -> Option<serde_json::Value>;
    /// Resolve and validate a submission (named or inline objective + overrides) without running it.
    fn prepare(&self, req: &JobRequest) -> Result<PreparedJob, FieldError>;
    /// Run a job to the end on the calling (blocking, non-async) thread, writing its run directory `run_dir`.
    /// Calls `progress` after every generation/evaluation batch; polls `cancel` and returns early with Cancelled.
    fn run(
        &self,
        job: &PreparedJob,
        run_dir: &Path,
        progress: &(dyn Fn(RunProgress) + Sync),
        cancel: &AtomicBool,
    ) -> Result<RunOutcome, String>;
    /// One gains set on one objective, synchronous (the caller runs it on spawn_blocking).
    fn evaluate(
        &self,
        objective: &serde_json::Value,
        gains: &serde_json::Value,
    ) -> Result<serde_json::Value, FieldError>;
    /// Artefacts of a finished run directory:
    /// `{gains, table (markdown), scenarios:[{name, before, after}], best_cost, baseline_cost, ...}`.
    fn result(&self, run_dir: &Path) -> Result<serde_json::Value, String>;
    /// One export of a finished run directory. `format` is the canonical
    /// name of a [`crate::export::Format`] (the service parses the request's
    /// spelling); one the engine cannot write is
    /// `FieldError { field: Some("format"), .. }`. Gains that failed their
    /// run's validation are refused in a firmware format (C, Rust, MATLAB)
    /// unless `allow_unvalidated`, as `quadtune export` refuses them:
    /// `FieldError { code: "unvalidated_gains", field: Some("allow_unvalidated"), .. }`.
    fn export(
        &self,
        run_dir: &Path,
        format: &str,
        allow_unvalidated: bool,
    ) -> Result<Export, FieldError>;
    /// A trade-off run's front (`pareto.json`); `None` for a run of one cost.
    fn pareto(&self, _run_dir: &Path) -> Result<Option<serde_json::Value>, String> {
        Ok(None)
    }
    /// [`Engine::export`] of the point of a trade-off run's front that the
    /// rule `pick` (`knee`, `index:N`, `min:METRIC`, with `METRIC<=VALUE`
    /// conditions) names. A run without a front is
    /// `FieldError { code: "no_front", field: Some("pick"), .. }`; a rule no
    /// point satisfies is `code: "no_point"`.
    fn export_pick(
        &self,
        _run_dir: &Path,
        _format: &str,
        _allow_unvalidated: bool,
        _pick: &str,
        _conditions: &[String],
    ) -> Result<Export, FieldError> {
        Err(FieldError::new(
            NO_FRONT,
            "this engine keeps no fronts",
            Some("pick"),
        ))
    }
    /// The convergence history of a run directory, as CSV.
    fn history_csv(&self, run_dir: &Path) -> Result<String, String>;
    /// Fixed set of PNG names a run dir may hold, e.g. "convergence". The
    /// service serves `<run_dir>/<name>.png`, and with `?scenario=S`
    /// `<run_dir>/plots/<S>/<name>.png` (S must be a directory there).
    fn plot_names(&self) -> &'static [&'static str];
    /// Puts a finished run directory's plots in place, drawing them on the
    /// first request (a run is written without them: they are most of its
    /// bytes and most are never looked at). Drawing is long CPU work: call
    /// it on a blocking thread. An engine that writes its plots with the
    /// run has nothing to do.
    fn render_plots(&self, _run_dir: &Path) -> Result<(), String> {
        Ok(())
    }
}

/// One entry of `GET /v1/objectives`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectiveSummary {
    pub name: String,
    pub description: String,
}

/// Which objective a submission tunes against.
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectiveRef {
    /// The name of an objective file (an identifier, checked by the service).
    Named(String),
    /// A whole objective given in the request.
    Inline(serde_json::Value),
}

/// A submission as the user made it, before the engine resolved defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRequest {
    pub objective: ObjectiveRef,
    pub optimizer: Option<String>,
    pub budget: Option<u64>,
    pub seed: Option<u64>,
}

/// A submission resolved by the engine: everything needed to run it again,
/// byte for byte, after a restart. Stored in the database as the job's request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreparedJob {
    /// The resolved objective (a named one is copied in, so later edits of
    /// the file do not change a queued job).
    pub objective: serde_json::Value,
    /// The objective's name (for an inline objective, whatever the engine calls it).
    pub objective_name: String,
    pub optimizer: String,
    /// Objective evaluations the optimiser may spend.
    pub budget: u64,
    pub seed: u64,
    /// Number of scenarios one evaluation simulates.
    pub scenarios: usize,
    /// Simulated seconds of one evaluation, all scenarios together.
    pub sim_seconds_per_eval: f64,
}

pub use crate::store::JobProgress;

/// Reported by [`Engine::run`] after every evaluation (or batch of them).
/// The store keeps the [`JobProgress`] part; `cost` feeds the live plot of
/// the job's event stream and is not stored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunProgress {
    pub evaluations: u64,
    pub budget: u64,
    pub best_cost: Option<f64>,
    /// The cost of evaluation number `evaluations` (counting from 1), when
    /// the engine reports evaluations one by one.
    pub cost: Option<f64>,
    /// A trade-off job's hypervolume so far (for the `progress` events).
    pub hypervolume: Option<f64>,
}

impl RunProgress {
    pub fn job_progress(&self) -> JobProgress {
        JobProgress {
            evaluations: self.evaluations,
            budget: self.budget,
            best_cost: self.best_cost.filter(|c| c.is_finite()),
        }
    }
}

/// How [`Engine::run`] ended, when it did not fail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunOutcome {
    Succeeded {
        best_cost: f64,
    },
    /// `cancel` was seen set; the run directory may be incomplete.
    Cancelled,
}

/// [`FieldError::code`] of an export refused because the gains failed their
/// run's validation (the service answers 409).
pub const UNVALIDATED_GAINS: &str = "unvalidated_gains";

/// [`FieldError::code`] of a pick from a run that has no front (409).
pub const NO_FRONT: &str = "no_front";

/// A rejected input, reported to the client as
/// `{"error": {"code", "message", "field"}}` with a 4xx status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("{code}: {message}")]
pub struct FieldError {
    /// Machine-readable, e.g. `unknown_optimizer`, `invalid_objective` (any
    /// objective the engine refuses: bounds, scenarios, paths, ...).
    pub code: String,
    pub message: String,
    /// Dotted path of the offending field in the request, e.g. `objective.search_space.kp`.
    pub field: Option<String>,
}

impl FieldError {
    pub fn new(code: impl Into<String>, message: impl Into<String>, field: Option<&str>) -> Self {
        Self {
            code: code.into(),
            message: message.into(),
            field: field.map(str::to_owned),
        }
    }
}

/// One export of a run: the bytes, their content type and a download name.
#[derive(Debug, Clone, PartialEq)]
pub struct Export {
    pub body: Vec<u8>,
    pub content_type: String,
    pub file_name: String,
}
