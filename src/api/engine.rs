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

use super::artefact::NOT_SERVED;
use crate::control::Gains;
pub use crate::export::Format;
pub use crate::optim::OptimizerKind;
pub use crate::tune::objective::Evaluation;
pub use crate::tune::pareto::{Pareto, Pick};
pub use crate::tune::rundir::ResultFile;

/// What the service needs from the tuning engine. Implemented by the real
/// engine ([`super::tuning::TuningEngine`]) and by a fake in the tests.
///
/// What crosses it is typed: the optimiser, the export format and the pick
/// rule arrive parsed (the service parses the request's spelling, so no
/// request string reaches an engine), and results are the documents of a run
/// directory ([`ResultFile`], [`Pareto`], [`Evaluation`]). Only objectives
/// stay JSON: their schema is the engine's own (the fake's is not the real
/// one). Every failure is an [`EngineError`], whose HTTP status
/// [`super::error::ApiError::engine`] decides in one place.
pub trait Engine: Send + Sync + 'static {
    /// The objectives available by name (the files in `objectives/`).
    fn objectives(&self) -> Vec<ObjectiveSummary>;
    /// The objective file of that name. The service only passes identifiers
    /// (`[a-z0-9_-]{1,64}`).
    fn objective(&self, name: &str) -> Option<serde_json::Value>;
    /// Resolve and validate a submission (named or inline objective +
    /// overrides) without running it; a refusal is [`EngineError::Invalid`].
    fn prepare(&self, req: &JobRequest) -> Result<PreparedJob, EngineError>;
    /// Run a job to the end on the calling (blocking, non-async) thread, writing its run directory `run_dir`.
    /// Calls `progress` after every generation/evaluation batch; polls `cancel` and returns early with Cancelled.
    /// Resumes from the job's last checkpoint in `checkpoints` where it can,
    /// and writes one there between generations (paced by size).
    fn run(
        &self,
        job: &PreparedJob,
        run_dir: &Path,
        progress: &(dyn Fn(RunProgress) + Sync),
        cancel: &AtomicBool,
        checkpoints: &JobCheckpoints<'_>,
    ) -> Result<RunOutcome, EngineError>;
    /// One gains set on one (prepared) objective, synchronous (the caller
    /// runs it on spawn_blocking).
    fn evaluate(
        &self,
        objective: &serde_json::Value,
        gains: &Gains,
    ) -> Result<Evaluation, EngineError>;
    /// A finished run directory's `result.json`, without the server's own
    /// path in it (`summary.run_dir` empty, so not served).
    fn result(&self, run_dir: &Path) -> Result<ResultFile, EngineError>;
    /// One export of a finished run directory. Gains that failed their
    /// run's validation are refused in a firmware format (C, Rust, MATLAB)
    /// unless `allow_unvalidated`, as `quadtune export` refuses them:
    /// [`EngineError::Conflict`] with code [`UNVALIDATED_GAINS`] and field
    /// `allow_unvalidated`.
    fn export(
        &self,
        run_dir: &Path,
        format: Format,
        allow_unvalidated: bool,
    ) -> Result<Export, EngineError>;
    /// A trade-off run's front (`pareto.json`); `None` for a run of one cost.
    fn pareto(&self, _run_dir: &Path) -> Result<Option<Pareto>, EngineError> {
        Ok(None)
    }
    /// [`Engine::export`] of the point of a trade-off run's front that
    /// `pick` names. A run without a front is [`EngineError::Conflict`] with
    /// code [`NO_FRONT`] and field `pick`; a rule no point satisfies is
    /// [`EngineError::Invalid`] with code `no_point`.
    fn export_pick(
        &self,
        _run_dir: &Path,
        _format: Format,
        _allow_unvalidated: bool,
        _pick: &Pick,
    ) -> Result<Export, EngineError> {
        Err(EngineError::conflict(
            NO_FRONT,
            "this engine keeps no fronts",
            Some("pick"),
        ))
    }
    /// The convergence history of a run directory, as CSV.
    fn history_csv(&self, run_dir: &Path) -> Result<String, EngineError>;
    /// Fixed set of PNG names a run dir may hold, e.g. "convergence". The
    /// service serves `<run_dir>/<name>.png`, and with `?scenario=S`
    /// `<run_dir>/plots/<S>/<name>.png` (S must be a directory there).
    fn plot_names(&self) -> &'static [&'static str];
    /// Puts a finished run directory's plots in place, drawing them on the
    /// first request (a run is written without them: they are most of its
    /// bytes and most are never looked at). Drawing is long CPU work: call
    /// it on a blocking thread. An engine that writes its plots with the
    /// run has nothing to do.
    fn render_plots(&self, _run_dir: &Path) -> Result<(), EngineError> {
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
    pub optimizer: Option<OptimizerKind>,
    pub budget: Option<u64>,
    pub seed: Option<u64>,
    /// A warm start: the `optimizer-state.json` of the job the submission's
    /// `warm_start` names, read by the service.
    pub warm_start: Option<crate::tune::warm::OptimizerState>,
    /// CMA-ES's strategy; `None` is the default.
    pub cmaes_strategy: Option<crate::optim::CmaesStrategy>,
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
    pub optimizer: OptimizerKind,
    /// Objective evaluations the optimiser may spend.
    pub budget: u64,
    pub seed: u64,
    /// Number of scenarios one evaluation simulates.
    pub scenarios: usize,
    /// Simulated seconds of one evaluation, all scenarios together.
    pub sim_seconds_per_eval: f64,
    /// Where the run starts, from an earlier job (copied in, so that
    /// deleting that job does not change a queued one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm: Option<crate::tune::warm::WarmStart>,
    /// A CMA-ES job's strategy, resolved (the default written out, so that
    /// a later default does not change a queued job); `None` for the other
    /// optimisers, and in jobs stored before the field existed, which run
    /// the default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes_strategy: Option<crate::optim::CmaesStrategy>,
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
    /// A restarting CMA-ES job's current run, once it has restarted (for
    /// the `progress` events).
    pub restart: Option<crate::optim::Restart>,
    /// CMA-ES's model proposals so far, once there is one (for the
    /// `progress` events).
    pub proposals: Option<u64>,
    /// Where this attempt stands before its first evaluation, not work it
    /// did: the evaluations of the checkpoint it resumes (made by an
    /// earlier attempt), or 0 when a refused checkpoint makes it start
    /// again. Watchers see it at once; the evaluation metrics count from it,
    /// and so do the job's rate and time left (its attempt's base, kept by
    /// the worker: [`JobProgress::attempt_base_evaluations`]).
    pub restored: bool,
}

impl RunProgress {
    /// What the store keeps of it, for an attempt that started from
    /// `attempt_base_evaluations` (the last restored count, else 0).
    pub fn job_progress(&self, attempt_base_evaluations: u64) -> JobProgress {
        JobProgress {
            evaluations: self.evaluations,
            budget: self.budget,
            best_cost: self.best_cost.filter(|c| c.is_finite()),
            attempt_base_evaluations,
        }
    }
}

/// A job's checkpoints in the store, as its run sees them: the last one,
/// to resume from, and the new ones, written under the attempt that runs it
/// (so a worker that lost the job writes none).
pub struct JobCheckpoints<'a> {
    at: Option<(&'a dyn crate::store::JobStore, &'a str, u32)>,
}

impl<'a> JobCheckpoints<'a> {
    /// Nowhere: nothing to resume from, and nothing is kept.
    pub fn none() -> Self {
        Self { at: None }
    }

    /// Job `id`'s checkpoints in `store`, written by attempt `attempt`.
    pub fn new(store: &'a dyn crate::store::JobStore, id: &'a str, attempt: u32) -> Self {
        Self {
            at: Some((store, id, attempt)),
        }
    }

    /// The attempt that runs the job (0 for [`Self::none`]).
    pub fn attempt(&self) -> u32 {
        self.at.map_or(0, |a| a.2)
    }

    /// The job's last checkpoint with its history rows.
    pub fn load(&self) -> Result<Option<crate::store::StoredCheckpoint>, EngineError> {
        match self.at {
            Some((store, id, _)) => store.load_checkpoint(id).map_err(EngineError::failed),
            None => Ok(None),
        }
    }

    /// Writes a checkpoint (and the history rows since the last) in one
    /// transaction. False when it was not written: the attempt lost the job
    /// (its heartbeat stops the run), or the store failed (logged; the
    /// previous checkpoint stays, so a later resume repeats more work).
    pub fn save(&self, checkpoint: &crate::store::NewCheckpoint<'_>) -> bool {
        let Some((store, id, attempt)) = self.at else {
            return true;
        };
        match store.save_checkpoint(id, attempt, checkpoint) {
            Ok(written) => written,
            Err(e) => {
                tracing::warn!("cannot write a checkpoint: {e}");
                false
            }
        }
    }

    /// Does it write anywhere?
    pub fn enabled(&self) -> bool {
        self.at.is_some()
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

/// Why an engine call failed. Which HTTP status each variant is, is decided
/// in one place, [`super::error::ApiError::engine`]; a job's `error` is its
/// text.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// A request the engine cannot carry out as asked: an unknown objective,
    /// one it refuses (bounds, scenarios, paths), gains that do not parse, an
    /// optimiser that does not fit, too many flights, a pick no point
    /// satisfies. A 422 with the error's code and field.
    #[error(transparent)]
    Invalid(FieldError),
    /// A request that the job's run cannot satisfy: gains that failed their
    /// validation to firmware ([`UNVALIDATED_GAINS`]), a pick from a run of
    /// one cost ([`NO_FRONT`]). A 409.
    #[error(transparent)]
    Conflict(FieldError),
    /// A file of the run directory that exists but is not served (a link
    /// planted there, say): a 404 to the client, logged.
    #[error("{0}")]
    NotServed(String),
    /// Anything else: the run failed, or its directory is broken. A 500
    /// whose details are logged, not sent.
    #[error("{0}")]
    Failed(String),
}

impl EngineError {
    pub fn invalid(
        code: impl Into<String>,
        message: impl Into<String>,
        field: Option<&str>,
    ) -> Self {
        Self::Invalid(FieldError::new(code, message, field))
    }

    pub fn conflict(
        code: impl Into<String>,
        message: impl Into<String>,
        field: Option<&str>,
    ) -> Self {
        Self::Conflict(FieldError::new(code, message, field))
    }

    pub fn failed(e: impl std::fmt::Display) -> Self {
        Self::Failed(e.to_string())
    }

    /// An error of reading a run directory through [`super::artefact`]: a
    /// refusal of its reader is [`EngineError::NotServed`].
    pub fn io(e: std::io::Error) -> Self {
        let text = e.to_string();
        if e.kind() == std::io::ErrorKind::InvalidInput && text.contains(NOT_SERVED) {
            Self::NotServed(text)
        } else {
            Self::Failed(text)
        }
    }
}

/// [`FieldError::code`] of an export refused because the gains failed their
/// run's validation (the service answers 409).
pub const UNVALIDATED_GAINS: &str = "unvalidated_gains";

/// [`FieldError::code`] of a pick from a run that has no front (409).
pub const NO_FRONT: &str = "no_front";

/// A rejected input, reported to the client as
/// `{"error": {"code", "message", "field"}}` with a 4xx status (the status
/// is the [`EngineError`] variant's).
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
