//! The real [`Engine`]: quadtune's objectives, optimisers and run
//! directories behind the service's boundary.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use super::artefact;
use super::engine::{
    Engine, EngineError, Evaluation, Export, JobCheckpoints, JobRequest, NO_FRONT, ObjectiveRef,
    ObjectiveSummary, Pareto, PreparedJob, ResultFile, RunOutcome, RunProgress, UNVALIDATED_GAINS,
};
use crate::control::Gains;
use crate::export::{self, Format};
use crate::optim::{OptimError, Stop};
use crate::store::NewCheckpoint;
use crate::tune::objective::{BUILTIN, builtin, is_identifier};
use crate::tune::pareto::Pick;
use crate::tune::rundir::{self, PLOT_NAMES};
use crate::tune::{
    CHECKPOINT_FORMAT, CheckpointError, HistoryRow, Objective, Resume, TuneCheckpoint, TuneError,
    TuneOptions, TuneProgress, tune_from,
};

/// Objectives come from the shipped set and, when given, a directory of
/// `*.json` files (a file shadows a shipped objective of the same name).
#[derive(Debug, Clone, Default)]
pub struct TuningEngine {
    pub objectives_dir: Option<PathBuf>,
    /// Most flights a job may fly: budget × flights per evaluation
    /// (`serve --max-flights`).
    pub max_flights: u64,
}

/// Default of `serve --max-flights`: about 20 times `tune robust` at its
/// default budget (600 × 16 flights), and above every shipped objective's
/// default.
pub const DEFAULT_MAX_FLIGHTS: u64 = 200_000;

/// A job's `history.csv` longer than this is kept gzipped (and served
/// decompressed): about 700 evaluations of a three-gain objective.
pub const HISTORY_GZIP_OVER: u64 = 64 * 1024;

/// A job writes its checkpoints at this many bytes a second at most, on
/// average: after a checkpoint of `b` bytes the next waits `b / rate`, and
/// the generations in between only add their history rows to it. CMA-ES's
/// checkpoints (45 kB in 24 dimensions) are written every generation, as
/// its generations take seconds; lq-CMA-ES's carry the surrogate's archive
/// (341 kB on `paper` once full) after generations of a single flight, and would otherwise
/// rewrite it several times a second. A resume then repeats at most the
/// generations of the last 0.3 s or so.
const CHECKPOINT_BYTES_PER_SECOND: f64 = 1e6;

static NAMES: std::sync::LazyLock<Vec<&'static str>> = std::sync::LazyLock::new(|| {
    ["convergence", "pareto", "hypervolume"]
        .into_iter()
        .chain(PLOT_NAMES)
        .collect()
});

/// An export of `gains`, refused in a firmware format when they failed
/// validation and the caller did not allow it.
fn export_gains(
    gains: &Gains,
    provenance: &export::Provenance,
    format: Format,
    allow_unvalidated: bool,
) -> Result<Export, EngineError> {
    if let Some(why) = provenance.unvalidated()
        && format.is_firmware()
        && !allow_unvalidated
    {
        return Err(EngineError::conflict(
            UNVALIDATED_GAINS,
            format!(
                "{why}; refusing to export them to firmware ({format}): pass \
                 allow_unvalidated=true to export them anyway"
            ),
            Some("allow_unvalidated"),
        ));
    }
    let body = export::export(gains, provenance, format);
    Ok(Export {
        body: body.into_bytes(),
        content_type: format.content_type().to_string(),
        // The objective's name is an identifier; anything else (gains
        // without provenance) is not put in a header.
        file_name: format!(
            "quadtune-{}.{}",
            Some(provenance.objective.as_str())
                .filter(|o| crate::tune::objective::is_identifier(o))
                .unwrap_or("gains"),
            format.extension()
        ),
    })
}

fn invalid(e: impl std::fmt::Display, field: String) -> EngineError {
    EngineError::invalid("invalid_objective", e.to_string(), Some(&field))
}

/// An objective's error as the engine's, its field under `prefix` (where
/// the objective is in the request).
fn objective_error(e: crate::tune::objective::ObjectiveError, prefix: &str) -> EngineError {
    let field = if e.field == "objective" {
        prefix.to_string()
    } else {
        format!("{prefix}.{}", e.field)
    };
    invalid(e.message, field)
}

impl TuningEngine {
    fn objective_text(&self, name: &str) -> Option<String> {
        if !is_identifier(name) {
            return None;
        }
        if let Some(dir) = &self.objectives_dir
            && let Ok(text) = std::fs::read_to_string(dir.join(format!("{name}.json")))
        {
            return Some(text);
        }
        builtin(name).map(str::to_string)
    }

    /// An objective named in a request: its file read as `quadtune tune`
    /// reads one (a key given twice is refused, not read as its last value).
    fn named_objective(&self, name: &str) -> Result<Objective, EngineError> {
        let text = self.objective_text(name).ok_or_else(|| {
            EngineError::invalid(
                "unknown_objective",
                format!("no objective named {name:?}"),
                Some("objective"),
            )
        })?;
        Objective::from_json(&text).map_err(|e| objective_error(e, "objective"))
    }

    fn parse_objective(value: &serde_json::Value, prefix: &str) -> Result<Objective, EngineError> {
        Objective::from_value(value).map_err(|e| objective_error(e, prefix))
    }
}

impl Engine for TuningEngine {
    fn objectives(&self) -> Vec<ObjectiveSummary> {
        let mut names: Vec<String> = BUILTIN.iter().map(|(n, _)| n.to_string()).collect();
        if let Some(dir) = &self.objectives_dir
            && let Ok(entries) = std::fs::read_dir(dir)
        {
            for e in entries.flatten() {
                let file = e.file_name().to_string_lossy().into_owned();
                if let Some(stem) = file.strip_suffix(".json")
                    && is_identifier(stem)
                    && !names.iter().any(|n| n == stem)
                {
                    names.push(stem.to_string());
                }
            }
        }
        names.sort();
        names
            .into_iter()
            .filter_map(|name| {
                let text = self.objective_text(&name)?;
                let o = Objective::from_json(&text).ok()?;
                Some(ObjectiveSummary {
                    name,
                    description: o.file.description.clone(),
                })
            })
            .collect()
    }

    fn objective(&self, name: &str) -> Option<serde_json::Value> {
        crate::json::from_str(&self.objective_text(name)?).ok()
    }

    fn prepare(&self, req: &JobRequest) -> Result<PreparedJob, EngineError> {
        let objective = match &req.objective {
            ObjectiveRef::Named(name) => self.named_objective(name)?,
            ObjectiveRef::Inline(value) => Self::parse_objective(value, "objective")?,
        };
        let mut options = TuneOptions::defaults_of(&objective);
        if let Some(kind) = req.optimizer {
            options.set_optimizer(kind);
            options
                .check(&objective)
                .map_err(|m| EngineError::invalid("invalid_optimizer", m, Some("optimizer")))?;
        }
        if let Some(b) = req.budget {
            if b == 0 {
                return Err(EngineError::invalid(
                    "invalid_budget",
                    "budget must be at least 1 evaluation",
                    Some("budget"),
                ));
            }
            options.budget = usize::try_from(b).unwrap_or(usize::MAX);
        }
        if let Some(s) = req.seed {
            options.seed = s;
        }
        if let Some(strategy) = req.cmaes_strategy {
            options.cmaes_strategy = Some(strategy);
            options.check(&objective).map_err(|m| {
                EngineError::invalid("invalid_cmaes_strategy", m, Some("cmaes_strategy"))
            })?;
        }
        if let Some(state) = &req.warm_start {
            let warm = state.warm_start(&objective.space).map_err(|e| {
                EngineError::invalid(
                    "warm_start_mismatch",
                    format!("the earlier job's {}: {}", e.field, e.message),
                    Some("warm_start"),
                )
            })?;
            options.warm = Some(warm);
            options
                .check(&objective)
                .map_err(|m| EngineError::invalid("invalid_warm_start", m, Some("warm_start")))?;
        }
        let flights = (options.budget as u64).saturating_mul(objective.runs.len() as u64);
        if flights > self.max_flights {
            return Err(EngineError::invalid(
                "too_many_flights",
                format!(
                    "budget × flights per evaluation (objective.scenarios, with their draws) is {} × {} = {flights}, above this server's cap of {} (serve --max-flights): lower the budget or the draws",
                    options.budget,
                    objective.runs.len(),
                    self.max_flights
                ),
                Some("budget"),
            ));
        }
        Ok(PreparedJob {
            objective: objective.resolved_json(),
            objective_name: objective.name().to_string(),
            optimizer: options.optimizer,
            budget: options.budget as u64,
            seed: options.seed,
            scenarios: objective.runs.len(),
            sim_seconds_per_eval: objective.sim_seconds(),
            cmaes_strategy: options.resolved_cmaes_strategy(),
            warm: options.warm,
        })
    }

    fn run(
        &self,
        job: &PreparedJob,
        run_dir: &Path,
        progress: &(dyn Fn(RunProgress) + Sync),
        cancel: &AtomicBool,
        checkpoints: &JobCheckpoints<'_>,
    ) -> Result<RunOutcome, EngineError> {
        let objective = Objective::from_value(&job.objective).map_err(EngineError::failed)?;
        let options = TuneOptions {
            optimizer: job.optimizer,
            budget: job.budget as usize,
            seed: job.seed,
            warm: job.warm.clone(),
            cmaes_strategy: job.cmaes_strategy,
        };
        let resumable = options.optimizer.resumes() && !objective.is_multi();
        let resume = if resumable {
            resume_from(checkpoints)
        } else {
            if checkpoints.attempt() > 1 {
                tracing::info!(
                    "{} cannot resume from a checkpoint (only CMA-ES, lq-CMA-ES, DE and random search on one cost do): starting again from the first evaluation",
                    options.optimizer
                );
            }
            None
        };
        let mut pacer = CheckpointPacer::default();
        let mut save = |c: &TuneCheckpoint, new_rows: &[HistoryRow]| {
            if !checkpoints.enabled() {
                return;
            }
            pacer.offer(c, new_rows, std::time::Instant::now(), |new| {
                checkpoints.save(new)
            });
        };
        let mut report = |p: &TuneProgress| {
            progress(RunProgress {
                evaluations: p.evaluations as u64,
                budget: p.budget as u64,
                best_cost: p.best_cost.is_finite().then_some(p.best_cost),
                hypervolume: p.hypervolume.filter(|h| h.is_finite()),
                cost: p.cost.is_finite().then_some(p.cost),
                restart: (p.restart.index > 0).then_some(p.restart),
                proposals: (p.proposals > 0).then_some(p.proposals as u64),
                restored: false,
            })
        };
        // Where the job stands, at once: its progress was reset when it was
        // queued again, and the first evaluation of the resumed generation
        // can be a while away.
        let restored = |evaluations: usize, history: &[HistoryRow]| {
            let best = history.iter().map(|r| r.cost).fold(f64::INFINITY, f64::min);
            let proposals = history.iter().filter(|r| r.proposal).count() as u64;
            progress(RunProgress {
                evaluations: evaluations as u64,
                budget: options.budget as u64,
                best_cost: best.is_finite().then_some(best),
                hypervolume: None,
                cost: None,
                restart: history.last().map(|r| r.restart).filter(|r| r.index > 0),
                proposals: (proposals > 0).then_some(proposals),
                restored: true,
            })
        };
        if let Some(r) = &resume {
            restored(r.checkpoint.evaluations(), &r.history);
        }
        let resuming = resume.is_some();
        let outcome = match tune_from(&objective, &options, &mut report, cancel, resume, &mut save)
        {
            // A checkpoint that decoded but does not fit the run (a state of
            // the wrong shape) is refused like one of another format: the
            // job starts again rather than failing every attempt alike.
            Err(TuneError::Optim(OptimError::Checkpoint(why))) if resuming => {
                tracing::warn!(
                    "cannot resume from the checkpoint ({why}): starting again from the first evaluation"
                );
                restored(0, &[]);
                tune_from(&objective, &options, &mut report, cancel, None, &mut save)
            }
            other => other,
        }
        .map_err(EngineError::failed)?;
        if outcome.stop == Stop::Cancelled {
            return Ok(RunOutcome::Cancelled);
        }
        // Without its figures (drawn on their first request, render_plots)
        // and with a long history gzipped: a finished job keeps about 3 %
        // of what it would.
        rundir::write_run_dir_with(run_dir, &objective, &outcome, rundir::Plots::Skip)
            .and_then(|_| rundir::compress_history(run_dir, HISTORY_GZIP_OVER))
            .map_err(EngineError::failed)?;
        Ok(RunOutcome::Succeeded {
            best_cost: outcome.best_cost,
        })
    }

    fn evaluate(
        &self,
        objective: &serde_json::Value,
        gains: &Gains,
    ) -> Result<Evaluation, EngineError> {
        let objective = match objective {
            serde_json::Value::String(name) => self.named_objective(name)?,
            v => Self::parse_objective(v, "objective")?,
        };
        Ok(objective.evaluate(gains, None))
    }

    fn result(&self, run_dir: &Path) -> Result<ResultFile, EngineError> {
        let text = artefact::read_to_string(run_dir, &["result.json"]).map_err(EngineError::io)?;
        let mut result: ResultFile = serde_json::from_str(&text)
            .map_err(|e| EngineError::Failed(format!("result.json: {e}")))?;
        // The server's own file system is none of the client's business.
        result.summary.run_dir = PathBuf::new();
        Ok(result)
    }

    fn export(
        &self,
        run_dir: &Path,
        format: Format,
        allow_unvalidated: bool,
    ) -> Result<Export, EngineError> {
        let text = artefact::read_to_string(run_dir, &["best.json"]).map_err(EngineError::io)?;
        let file = export::parse(&text, Format::Json).map_err(EngineError::failed)?;
        let provenance = file
            .provenance
            .unwrap_or_else(|| export::Provenance::untuned("the job's best.json"));
        export_gains(&file.gains, &provenance, format, allow_unvalidated)
    }

    fn pareto(&self, run_dir: &Path) -> Result<Option<Pareto>, EngineError> {
        match artefact::read_to_string(run_dir, &["pareto.json"]) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| EngineError::Failed(format!("pareto.json: {e}"))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(EngineError::io(e)),
        }
    }

    fn export_pick(
        &self,
        run_dir: &Path,
        format: Format,
        allow_unvalidated: bool,
        pick: &Pick,
    ) -> Result<Export, EngineError> {
        // pareto.json is read through the artefact reader first, so that a
        // link planted in the run directory is refused like everywhere else.
        match artefact::read_to_string(run_dir, &["pareto.json"]) {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(EngineError::conflict(
                    NO_FRONT,
                    "this job tuned a single cost; it has no front to pick from",
                    Some("pick"),
                ));
            }
            Err(e) => return Err(EngineError::io(e)),
        }
        let (gains, provenance, _) = rundir::pick_from_run(run_dir, pick).map_err(|e| match e {
            rundir::PickRunError::Pick(p) => EngineError::invalid(
                "no_point",
                p.to_string(),
                Some(if p.field.contains("where") {
                    "where"
                } else {
                    "pick"
                }),
            ),
            other => EngineError::failed(other),
        })?;
        export_gains(&gains, &provenance, format, allow_unvalidated)
    }

    fn history_csv(&self, run_dir: &Path) -> Result<String, EngineError> {
        rundir::read_history(|name| artefact::read(run_dir, &[name])).map_err(EngineError::io)
    }

    fn render_plots(&self, run_dir: &Path) -> Result<(), EngineError> {
        rundir::render_figures(run_dir).map_err(EngineError::failed)
    }

    fn plot_names(&self) -> &'static [&'static str] {
        NAMES.as_slice()
    }
}

/// What became of a checkpoint offered to a [`CheckpointPacer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Offered {
    /// Too soon after the last write: only its rows were kept.
    Paced,
    /// Written, with every row not yet written.
    Written,
    /// The write failed or was refused: its rows wait for the next.
    NotWritten,
}

/// Paces a job's checkpoint writes ([`CHECKPOINT_BYTES_PER_SECOND`]) and
/// keeps its history whole: rows are written with the checkpoint that
/// follows them, so the rows of a generation whose checkpoint was paced out
/// or not written go with the next one, and every stored checkpoint has
/// every row before it.
#[derive(Debug, Default)]
struct CheckpointPacer {
    /// Rows not yet written, `(index, row as JSON)`.
    rows: Vec<(u64, String)>,
    /// No write before this; after a write of `b` bytes, `b / rate` later.
    next_due: Option<std::time::Instant>,
}

impl CheckpointPacer {
    /// Offers checkpoint `c` and the rows since the last offer at `now`;
    /// `write` stores one and says whether it did.
    fn offer(
        &mut self,
        c: &TuneCheckpoint,
        new_rows: &[HistoryRow],
        now: std::time::Instant,
        write: impl FnOnce(&NewCheckpoint<'_>) -> bool,
    ) -> Offered {
        self.rows.extend(new_rows.iter().map(|r| {
            let text = serde_json::to_string(r).expect("a history row is plain data");
            (r.index as u64, text)
        }));
        if self.next_due.is_some_and(|due| now < due) {
            return Offered::Paced;
        }
        let state = c.to_json();
        let written = write(&NewCheckpoint {
            format: CHECKPOINT_FORMAT,
            evaluations: c.evaluations() as u64,
            state: &state,
            rows: &self.rows,
        });
        tracing::debug!(
            evaluations = c.evaluations(),
            rows = self.rows.len(),
            bytes = state.len(),
            written,
            ms = now.elapsed().as_secs_f64() * 1e3,
            "checkpoint"
        );
        if written {
            self.rows.clear();
        }
        // A failed write waits as long as a written one: a failing store is
        // not retried every generation.
        self.next_due = Some(
            now + std::time::Duration::from_secs_f64(
                state.len() as f64 / CHECKPOINT_BYTES_PER_SECOND,
            ),
        );
        if written {
            Offered::Written
        } else {
            Offered::NotWritten
        }
    }
}

/// The job's last checkpoint as a [`Resume`], or `None` (saying why in the
/// log when there was one that cannot be used: the job then starts again
/// from its first evaluation).
fn resume_from(checkpoints: &JobCheckpoints<'_>) -> Option<Resume> {
    let stored = match checkpoints.load() {
        Ok(Some(stored)) => stored,
        Ok(None) => return None,
        Err(e) => {
            tracing::warn!(
                "cannot read the checkpoint ({e}): starting again from the first evaluation"
            );
            return None;
        }
    };
    let decoded = (|| {
        if stored.format != CHECKPOINT_FORMAT {
            return Err(CheckpointError::Format {
                found: stored.format.to_string(),
            });
        }
        let checkpoint = TuneCheckpoint::from_json(&stored.state)?;
        let history = stored
            .history
            .iter()
            .map(|row| serde_json::from_str::<HistoryRow>(row))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| CheckpointError::Unreadable(format!("a history row: {e}")))?;
        Resume::new(checkpoint, history)
    })();
    match decoded {
        Ok(resume) => {
            tracing::info!(
                evaluations = resume.checkpoint.evaluations(),
                "resuming from the checkpoint of attempt {}",
                stored.attempt
            );
            Some(resume)
        }
        Err(e) => {
            tracing::warn!(
                "{e}: the checkpoint is refused, starting again from the first evaluation"
            );
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::engine::ObjectiveRef;

    fn request(draws: u64, budget: u64) -> JobRequest {
        JobRequest {
            objective: ObjectiveRef::Inline(serde_json::json!({
                "name": "inline",
                "scenarios": [{"name": "realistic", "draws": draws, "duration": 2,
                               "inertia_scale": [{"uniform": [0.9, 1.1]}, 1, 1]}],
                "combine": "cvar", "alpha": 0.5,
                "space": [{"path": "fpid.kp", "axes": ["x", "y"], "tie": true, "low": 1, "high": 20}]
            })),
            optimizer: None,
            budget: Some(budget),
            seed: Some(1),
            warm_start: None,
            cmaes_strategy: None,
        }
    }

    #[test]
    fn budget_times_flights_above_the_cap_is_refused_naming_the_fields() {
        let engine = TuningEngine {
            objectives_dir: None,
            max_flights: 1000,
        };
        let ok = engine.prepare(&request(10, 100)).unwrap();
        assert_eq!(ok.scenarios, 10);
        let EngineError::Invalid(e) = engine.prepare(&request(10, 101)).unwrap_err() else {
            panic!("too many flights is invalid input");
        };
        assert_eq!(e.code, "too_many_flights");
        assert_eq!(e.field.as_deref(), Some("budget"));
        assert!(
            e.message.contains("101 × 10 = 1010") && e.message.contains("objective.scenarios"),
            "{}",
            e.message
        );
        // The new fields' errors name the field inside the inline objective.
        let mut bad = request(2000, 1);
        if let ObjectiveRef::Inline(v) = &mut bad.objective {
            v["scenarios"][0]["draws"] = 2000.into();
        }
        let EngineError::Invalid(e) = engine.prepare(&bad).unwrap_err() else {
            panic!("a bad draw count is invalid input");
        };
        assert_eq!(
            e.field.as_deref(),
            Some("objective.scenarios[0].draws"),
            "{e:?}"
        );
    }

    /// A run's checkpoints offered through the pacer, with a clock that
    /// advances 1 ms a generation and a store that refuses every fifth
    /// write: the rows of paced-out and refused generations go with the
    /// next write, so every stored checkpoint has all its rows and resumes;
    /// and no write follows the last sooner than the pacing allows.
    #[test]
    fn paced_and_refused_checkpoint_writes_lose_no_history_row() {
        use std::collections::BTreeMap;
        use std::time::{Duration, Instant};
        let objective = Objective::from_json(
            r#"{"name": "pacing",
                "scenarios": [{"name": "nominal", "duration": 1}],
                "space": [{"path": "fpid.kp", "axes": ["x", "y"], "low": 0.5, "high": 50, "scale": "log"}],
                "start": {"fpid": {"kp": [0.7, 0.7, 10]}}}"#,
        )
        .unwrap();
        let options = TuneOptions {
            optimizer: crate::optim::OptimizerKind::Cmaes,
            budget: 120,
            seed: 3,
            warm: None,
            cmaes_strategy: None,
        };
        let t0 = Instant::now();
        let mut pacer = CheckpointPacer::default();
        // The store's side: rows by index (a write replaces those at or
        // after its first), the last state, and the time of each attempt.
        let mut rows: BTreeMap<u64, String> = BTreeMap::new();
        let mut attempts: Vec<(Instant, usize)> = Vec::new();
        let mut offered = Vec::new();
        let mut resumed = 0;
        let mut generation = 0u64;
        tune_from(
            &objective,
            &options,
            &mut |_| {},
            &AtomicBool::new(false),
            None,
            &mut |c, new| {
                generation += 1;
                let now = t0 + Duration::from_millis(generation);
                let mut state = None;
                let got = pacer.offer(c, new, now, |w| {
                    attempts.push((now, w.state.len()));
                    if attempts.len().is_multiple_of(5) {
                        return false;
                    }
                    assert_eq!(w.rows.last().map(|r| r.0 + 1), Some(w.evaluations));
                    let _ = rows.split_off(&w.rows[0].0);
                    rows.extend(w.rows.iter().cloned());
                    state = Some(w.state.to_owned());
                    true
                });
                offered.push(got);
                if let Some(state) = state {
                    let history = rows
                        .values()
                        .map(|r| serde_json::from_str(r).unwrap())
                        .collect();
                    let checkpoint = TuneCheckpoint::from_json(&state).unwrap();
                    Resume::new(checkpoint, history).expect("a stored checkpoint has all its rows");
                    resumed += 1;
                }
            },
        )
        .unwrap();
        let count = |o: Offered| offered.iter().filter(|&&x| x == o).count();
        assert!(count(Offered::Paced) > 0 && count(Offered::NotWritten) > 0);
        assert_eq!(count(Offered::Written), resumed);
        // A write after a refused one still carries the refused one's rows
        // (checked by the resume above); here, that one came.
        let refused = offered
            .iter()
            .position(|&o| o == Offered::NotWritten)
            .unwrap();
        assert!(offered[refused..].contains(&Offered::Written));
        for pair in attempts.windows(2) {
            let ((t, bytes), (next, _)) = (pair[0], pair[1]);
            let gap = Duration::from_secs_f64(bytes as f64 / CHECKPOINT_BYTES_PER_SECOND);
            assert!(
                next >= t + gap,
                "a write {:?} after one of {bytes} bytes",
                next - t
            );
        }
    }
}
