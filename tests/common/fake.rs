//! A fake [`Engine`] for testing the service without simulating anything.
//!
//! It behaves like the real one where the service can tell: it resolves named
//! and inline objectives, refuses unknown optimisers and inverted bounds,
//! runs in small sleeping steps reporting progress and honouring `cancel`,
//! is deterministic for a given request, and writes a run directory
//! (`history.csv`, `result.json`, `best.json`, `convergence.png`,
//! `plots/<scenario>/attitude.png`) that its
//! `result`, `export`, `history_csv` and plots read back. Gains are the real
//! gains-file schema ([`quadtune::control::gains::Gains`]), and its
//! optimisers are the real list ([`quadtune::optim::OptimizerKind::ALL`]).
//!
//! Its objective format is its own (the real engine defines the real one):
//!
//! ```json
//! {
//!   "name": "quick", "description": "…",
//!   "scenarios": [{"name": "hover", "duration_s": 10.0}],
//!   "budget": 100, "optimizer": "cmaes",
//!   "search_space": {"fpid.kp": [1.0, 20.0]},
//!   "fake": {"step_ms": 5, "fail_at": 30, "panic_at": 30}
//! }
//! ```
//!
//! `fake` steers one job from a test: `step_ms` overrides the sleep per batch,
//! `fail_at` makes `run` return an error after that many evaluations,
//! `panic_at` makes it panic. [`FakeEngine::freeze`] imitates a process that
//! died mid-run: running jobs stop reporting and never return.
//!
//! It lives with the tests, not in the library, so that no release build
//! can serve it; tests that can afford the real engine use the real one.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use serde_json::{Value, json};

use quadtune::api::engine::{
    Engine, EngineError, Evaluation, Export, Format, JobCheckpoints, JobRequest, ObjectiveRef,
    ObjectiveSummary, OptimizerKind, PreparedJob, ResultFile, RunOutcome, RunProgress,
};
use quadtune::control::ControllerKind;
use quadtune::control::gains::Gains;
use quadtune::export::Provenance;
use quadtune::metrics::{PerAxis, RunMetrics};
use quadtune::sim::{RunResult, ScenarioName};
use quadtune::tune::objective::{ScenarioOutcome, is_identifier};
use quadtune::tune::rundir::{ScenarioChange, Summary};
use quadtune::tune::validation::{Validation, ValidationStats};
const PLOTS: &[&str] = &["convergence", "attitude"];

/// A valid 1×1 PNG.
const PNG_1X1: &[u8] = &[
    0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48, 0x44, 0x52,
    0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x08, 0x06, 0x00, 0x00, 0x00, 0x1f, 0x15, 0xc4,
    0x89, 0x00, 0x00, 0x00, 0x0a, 0x49, 0x44, 0x41, 0x54, 0x78, 0x9c, 0x63, 0x00, 0x01, 0x00, 0x00,
    0x05, 0x00, 0x01, 0x0d, 0x0a, 0x2d, 0xb4, 0x00, 0x00, 0x00, 0x00, 0x49, 0x45, 0x4e, 0x44, 0xae,
    0x42, 0x60, 0x82,
];

const BASELINE_COST: f64 = 10.0;

/// See the module docs.
#[derive(Debug)]
pub struct FakeEngine {
    objectives: BTreeMap<String, Value>,
    step: Duration,
    batch: u64,
    frozen: AtomicBool,
    runs: AtomicU64,
}

impl Default for FakeEngine {
    fn default() -> Self {
        Self::new()
    }
}

impl FakeEngine {
    /// Objectives `paper` (4 scenarios, budget 200) and `quick` (1 scenario,
    /// budget 40); batches of 10 evaluations, 10 ms each.
    pub fn new() -> Self {
        let paper = json!({
            "name": "paper",
            "description": "Fake: the paper's four scenarios",
            "scenarios": [
                {"name": "hover", "duration_s": 10.0},
                {"name": "step_x", "duration_s": 15.0},
                {"name": "helix", "duration_s": 40.0},
                {"name": "wind", "duration_s": 20.0}
            ],
            "budget": 200,
            "optimizer": "cmaes",
            "search_space": {"fpid.kp": [1.0, 20.0], "attitude.lambda": [1.0, 30.0]}
        });
        let quick = json!({
            "name": "quick",
            "description": "Fake: one short hover",
            "scenarios": [{"name": "hover", "duration_s": 5.0}],
            "budget": 40,
            "optimizer": "random",
            "search_space": {"fpid.kp": [1.0, 20.0]}
        });
        Self {
            objectives: BTreeMap::from([("paper".to_owned(), paper), ("quick".to_owned(), quick)]),
            step: Duration::from_millis(10),
            batch: 10,
            frozen: AtomicBool::new(false),
            runs: AtomicU64::new(0),
        }
    }

    /// Sleep per batch of evaluations.
    pub fn with_step(mut self, step: Duration) -> Self {
        self.step = step;
        self
    }

    /// Evaluations per progress report.
    pub fn with_batch(mut self, batch: u64) -> Self {
        self.batch = batch.max(1);
        self
    }

    /// Adds (or replaces) a named objective.
    pub fn with_objective(mut self, name: &str, objective: Value) -> Self {
        self.objectives.insert(name.to_owned(), objective);
        self
    }

    /// Imitates a killed process: every running job stops reporting and its
    /// `run` never returns (nor writes anything more).
    pub fn freeze(&self) {
        self.frozen.store(true, Ordering::SeqCst);
    }

    /// How many times `run` was called.
    pub fn runs_started(&self) -> u64 {
        self.runs.load(Ordering::SeqCst)
    }

    fn validate(&self, objective: &Value) -> Result<(usize, f64), EngineError> {
        let obj = objective.as_object().ok_or_else(|| {
            EngineError::invalid("invalid_objective", "not an object", Some("objective"))
        })?;
        let scenarios = obj
            .get("scenarios")
            .and_then(Value::as_array)
            .filter(|s| !s.is_empty())
            .ok_or_else(|| {
                EngineError::invalid(
                    "invalid_objective",
                    "scenarios must be a non-empty array",
                    Some("objective.scenarios"),
                )
            })?;
        let mut seconds = 0.0;
        for (i, s) in scenarios.iter().enumerate() {
            let d = s.get("duration_s").and_then(Value::as_f64);
            match d {
                Some(d) if d.is_finite() && d > 0.0 => seconds += d,
                _ => {
                    return Err(EngineError::invalid(
                        "invalid_objective",
                        "duration_s must be a positive number",
                        Some(&format!("objective.scenarios[{i}].duration_s")),
                    ));
                }
            }
        }
        if let Some(space) = obj.get("search_space") {
            let space = space.as_object().ok_or_else(|| {
                EngineError::invalid(
                    "invalid_objective",
                    "search_space must be an object",
                    Some("objective.search_space"),
                )
            })?;
            for (k, v) in space {
                let field = format!("objective.search_space.{k}");
                let bounds = v
                    .as_array()
                    .filter(|a| a.len() == 2)
                    .and_then(|a| Some((a[0].as_f64()?, a[1].as_f64()?)))
                    .ok_or_else(|| {
                        EngineError::invalid(
                            "invalid_objective",
                            "bounds are [low, high]",
                            Some(&field),
                        )
                    })?;
                // The real engine's code for every objective it refuses,
                // bounds included: clients match on one code either way.
                if bounds.0 >= bounds.1 {
                    return Err(EngineError::invalid(
                        "invalid_objective",
                        format!("low {} is not below high {}", bounds.0, bounds.1),
                        Some(&field),
                    ));
                }
            }
        }
        Ok((scenarios.len(), seconds))
    }
}

fn knob(objective: &Value, name: &str) -> Option<u64> {
    objective.get("fake")?.get(name)?.as_u64()
}

fn cost_after(evaluations: u64, seed: u64) -> f64 {
    0.1 + (seed % 10) as f64 * 0.001 + (BASELINE_COST - 0.1) / (1.0 + evaluations as f64 / 20.0)
}

fn io_err(what: &str, e: std::io::Error) -> EngineError {
    EngineError::Failed(format!("{what}: {e}"))
}

/// A flight's result in the real engine's shape, of which only the cost
/// means anything.
fn flight(cost: f64, duration: f64) -> RunResult {
    RunResult {
        scenario: ScenarioName::Nominal,
        controller: ControllerKind::Iasmc,
        seed: 0,
        duration,
        metrics: RunMetrics {
            steps: (duration * 1000.0) as usize,
            t_f: duration,
            diverged: false,
            ise_pos: cost,
            ise_att: 0.0,
            tv_att: 0.0,
            tv_thr: 0.0,
            cost,
            iae: PerAxis::default(),
            rms: PerAxis::default(),
            max: PerAxis::default(),
            k1_final: [0.0; 3],
            max_tilt: 0.0,
            saturation: 0.0,
        },
    }
}

/// The scenarios of a fake objective: (label, duration).
fn flights(objective: &Value) -> Vec<(String, f64)> {
    objective["scenarios"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|s| {
            (
                s.get("name")
                    .and_then(Value::as_str)
                    .unwrap_or("")
                    .to_owned(),
                s.get("duration_s").and_then(Value::as_f64).unwrap_or(1.0),
            )
        })
        .collect()
}

fn stats(cost: f64) -> ValidationStats {
    ValidationStats {
        mean: cost,
        p90: cost,
        worst: cost,
        diverged: 0,
    }
}

impl Engine for FakeEngine {
    fn objectives(&self) -> Vec<ObjectiveSummary> {
        self.objectives
            .iter()
            .map(|(name, v)| ObjectiveSummary {
                name: name.clone(),
                description: v
                    .get("description")
                    .and_then(Value::as_str)
                    .unwrap_or("")
                    .to_owned(),
            })
            .collect()
    }

    fn objective(&self, name: &str) -> Option<Value> {
        self.objectives.get(name).cloned()
    }

    fn prepare(&self, req: &JobRequest) -> Result<PreparedJob, EngineError> {
        let (objective, default_name) = match &req.objective {
            ObjectiveRef::Named(name) => (
                self.objectives.get(name).cloned().ok_or_else(|| {
                    EngineError::invalid(
                        "unknown_objective",
                        format!("no objective named {name:?}"),
                        Some("objective"),
                    )
                })?,
                name.clone(),
            ),
            ObjectiveRef::Inline(v) => (v.clone(), "inline".to_owned()),
        };
        let (scenarios, sim_seconds_per_eval) = self.validate(&objective)?;
        let optimizer = match req.optimizer {
            Some(kind) => kind,
            None => {
                let name = objective
                    .get("optimizer")
                    .and_then(Value::as_str)
                    .unwrap_or("cmaes");
                name.parse::<OptimizerKind>().map_err(|e| {
                    EngineError::invalid("unknown_optimizer", e.to_string(), Some("optimizer"))
                })?
            }
        };
        let budget = req
            .budget
            .or_else(|| objective.get("budget")?.as_u64())
            .unwrap_or(100);
        let objective_name = objective
            .get("name")
            .and_then(Value::as_str)
            .map(str::to_owned)
            .unwrap_or(default_name);
        // As the real engine: a CMA-ES job's strategy is resolved, and one
        // asked of another optimiser refused.
        let cmaes_strategy = match (optimizer.restarts(), req.cmaes_strategy) {
            (None, Some(s)) => {
                return Err(EngineError::invalid(
                    "invalid_cmaes_strategy",
                    format!("a CMA-ES strategy ({s}) needs a CMA-ES optimiser, not {optimizer}"),
                    Some("cmaes_strategy"),
                ));
            }
            (None, None) => None,
            (Some(_), s) => Some(s.unwrap_or(quadtune::optim::Cmaes::DEFAULT_STRATEGY)),
        };
        Ok(PreparedJob {
            warm: None,
            cmaes_strategy,
            objective,
            objective_name,
            optimizer,
            budget,
            seed: req.seed.unwrap_or(0),
            scenarios,
            sim_seconds_per_eval,
        })
    }

    fn run(
        &self,
        job: &PreparedJob,
        run_dir: &Path,
        progress: &(dyn Fn(RunProgress) + Sync),
        cancel: &AtomicBool,
        _checkpoints: &JobCheckpoints<'_>,
    ) -> Result<RunOutcome, EngineError> {
        self.runs.fetch_add(1, Ordering::SeqCst);
        let step = knob(&job.objective, "step_ms").map_or(self.step, Duration::from_millis);
        let fail_at = knob(&job.objective, "fail_at");
        let panic_at = knob(&job.objective, "panic_at");
        let mut history = String::from("evaluation,best_cost\n");
        let mut evaluations = 0;
        let mut best = f64::INFINITY;
        while evaluations < job.budget {
            while self.frozen.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(50));
            }
            if cancel.load(Ordering::SeqCst) {
                return Ok(RunOutcome::Cancelled);
            }
            std::thread::sleep(step);
            evaluations = (evaluations + self.batch).min(job.budget);
            best = best.min(cost_after(evaluations, job.seed));
            history.push_str(&format!("{evaluations},{best}\n"));
            if self.frozen.load(Ordering::SeqCst) {
                continue;
            }
            progress(RunProgress {
                evaluations,
                budget: job.budget,
                best_cost: Some(best),
                cost: Some(cost_after(evaluations, job.seed)),
                hypervolume: None,
                restart: None,
                proposals: None,
                restored: false,
            });
            if fail_at.is_some_and(|n| evaluations >= n) {
                return Err(EngineError::Failed(format!(
                    "fake failure after {evaluations} evaluations"
                )));
            }
            if panic_at.is_some_and(|n| evaluations >= n) {
                panic!("fake panic after {evaluations} evaluations");
            }
        }
        let mut gains = Gains::paper();
        gains.fpid.kp[0] += (job.seed % 5) as f64 * 0.1;
        let start = Gains::paper();
        let validation = Validation {
            passed: true,
            start: stats(BASELINE_COST),
            tuned: stats(best),
            flights: 1,
            set: "stress".to_owned(),
            rejected: Vec::new(),
        };
        let result = ResultFile {
            summary: Summary {
                objective: job.objective_name.clone(),
                controller: ControllerKind::Iasmc.to_string(),
                optimizer: job.optimizer.to_string(),
                cmaes_strategy: None,
                seed: job.seed,
                budget: job.budget as usize,
                evaluations: evaluations as usize,
                best_cost: best,
                baseline_cost: BASELINE_COST,
                improvement: 1.0 - best / BASELINE_COST,
                stop: "budget-exhausted".to_owned(),
                gains,
                run_dir: run_dir.to_path_buf(),
                quadtune_version: "fake".to_owned(),
                validation: validation.clone(),
                front: None,
            },
            gains,
            baseline_gains: start,
            table: format!(
                "| gain | before | after |\n|---|---|---|\n| fpid.kp[0] | {} | {} |\n",
                start.fpid.kp[0], gains.fpid.kp[0]
            ),
            best_cost: best,
            baseline_cost: BASELINE_COST,
            validation,
            scenarios: flights(&job.objective)
                .into_iter()
                .map(|(name, duration)| ScenarioChange {
                    name,
                    weight: 1.0,
                    before: flight(BASELINE_COST, duration),
                    after: flight(best, duration),
                })
                .collect(),
        };
        let write = |name: &str, bytes: &[u8]| {
            std::fs::write(run_dir.join(name), bytes).map_err(|e| io_err(name, e))
        };
        write("history.csv", history.as_bytes())?;
        let provenance = Provenance::new(job.objective_name.clone(), "iasmc");
        write(
            "best.json",
            quadtune::export::export(&gains, &provenance, Format::Json).as_bytes(),
        )?;
        write("result.json", result.to_json().as_bytes())?;
        write("convergence.png", PNG_1X1)?;
        for s in job.objective["scenarios"].as_array().into_iter().flatten() {
            let Some(name) = s.get("name").and_then(Value::as_str) else {
                continue;
            };
            if is_identifier(name) {
                let dir = run_dir.join("plots").join(name);
                std::fs::create_dir_all(&dir).map_err(|e| io_err("plots", e))?;
                std::fs::write(dir.join("attitude.png"), PNG_1X1)
                    .map_err(|e| io_err("attitude.png", e))?;
            }
        }
        Ok(RunOutcome::Succeeded { best_cost: best })
    }

    fn evaluate(&self, objective: &Value, gains: &Gains) -> Result<Evaluation, EngineError> {
        self.validate(objective)?;
        std::thread::sleep(self.step);
        let cost = 1.0 + (gains.fpid.kp[0] - 5.0).powi(2) * 0.01;
        Ok(Evaluation {
            cost,
            scenarios: flights(objective)
                .into_iter()
                .map(|(label, duration)| ScenarioOutcome {
                    label,
                    weight: 1.0,
                    result: flight(cost, duration),
                })
                .collect(),
            complete: true,
            feasible: true,
        })
    }

    fn result(&self, run_dir: &Path) -> Result<ResultFile, EngineError> {
        let text = quadtune::api::artefact::read_to_string(run_dir, &["result.json"])
            .map_err(EngineError::io)?;
        let mut result: ResultFile = serde_json::from_str(&text).map_err(EngineError::failed)?;
        result.summary.run_dir = std::path::PathBuf::new();
        Ok(result)
    }

    /// The real exporter, of the gains in `best.json`.
    fn export(
        &self,
        run_dir: &Path,
        format: Format,
        _allow_unvalidated: bool,
    ) -> Result<Export, EngineError> {
        let text = quadtune::api::artefact::read_to_string(run_dir, &["best.json"])
            .map_err(EngineError::io)?;
        let file = quadtune::export::parse(&text, Format::Json).map_err(EngineError::failed)?;
        let provenance = file
            .provenance
            .unwrap_or_else(|| Provenance::new("unknown", "unknown"));
        Ok(Export {
            body: quadtune::export::export(&file.gains, &provenance, format).into_bytes(),
            content_type: format.content_type().to_owned(),
            file_name: format!("quadtune-{}.{}", provenance.objective, format.extension()),
        })
    }

    fn history_csv(&self, run_dir: &Path) -> Result<String, EngineError> {
        quadtune::api::artefact::read_to_string(run_dir, &["history.csv"]).map_err(EngineError::io)
    }

    fn plot_names(&self) -> &'static [&'static str] {
        PLOTS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn named(name: &str) -> JobRequest {
        JobRequest {
            objective: ObjectiveRef::Named(name.into()),
            optimizer: None,
            budget: None,
            seed: None,
            warm_start: None,
            cmaes_strategy: None,
        }
    }

    #[test]
    fn prepares_named_and_inline() {
        let e = FakeEngine::new();
        let p = e.prepare(&named("paper")).unwrap();
        assert_eq!(
            (p.scenarios, p.budget, p.optimizer),
            (4, 200, OptimizerKind::Cmaes)
        );
        assert_eq!(p.sim_seconds_per_eval, 85.0);
        let invalid = |r: &JobRequest| match e.prepare(r) {
            Err(EngineError::Invalid(f)) => f,
            other => panic!("expected invalid input, got {other:?}"),
        };
        assert_eq!(invalid(&named("nope")).code, "unknown_objective");
        let inline = JobRequest {
            objective: ObjectiveRef::Inline(json!({
                "scenarios": [{"name": "a", "duration_s": 1.0}],
                "search_space": {"fpid.kp": [5.0, 1.0]}
            })),
            optimizer: None,
            budget: None,
            seed: None,
            warm_start: None,
            cmaes_strategy: None,
        };
        let err = invalid(&inline);
        assert_eq!(err.code, "invalid_objective");
        assert_eq!(err.field.as_deref(), Some("objective.search_space.fpid.kp"));
    }

    #[test]
    fn runs_to_the_end_and_reads_back() {
        let e = FakeEngine::new().with_step(Duration::ZERO);
        let p = e.prepare(&named("quick")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let reports = std::sync::Mutex::new(Vec::new());
        let out = e
            .run(
                &p,
                dir.path(),
                &|p| reports.lock().unwrap().push(p.evaluations),
                &AtomicBool::new(false),
                &JobCheckpoints::none(),
            )
            .unwrap();
        assert!(matches!(out, RunOutcome::Succeeded { .. }));
        assert_eq!(*reports.lock().unwrap(), vec![10, 20, 30, 40]);
        let r = e.result(dir.path()).unwrap();
        assert_eq!(r.summary.evaluations, 40);
        assert!(r.summary.run_dir.as_os_str().is_empty(), "not served");
        assert!(
            e.history_csv(dir.path())
                .unwrap()
                .starts_with("evaluation,best_cost\n")
        );
        let c = e.export(dir.path(), Format::C, false).unwrap();
        assert_eq!(c.file_name, "quadtune-quick.h");
    }

    #[test]
    fn honours_cancel() {
        let e = FakeEngine::new().with_step(Duration::ZERO);
        let p = e.prepare(&named("paper")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let out = e
            .run(
                &p,
                dir.path(),
                &|_| {},
                &AtomicBool::new(true),
                &JobCheckpoints::none(),
            )
            .unwrap();
        assert_eq!(out, RunOutcome::Cancelled);
    }
}
