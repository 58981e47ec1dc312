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
    Engine, Export, FieldError, JobRequest, ObjectiveRef, ObjectiveSummary, PreparedJob,
    RunOutcome, RunProgress,
};
use quadtune::control::gains::Gains;
use quadtune::optim::OptimizerKind;
use quadtune::tune::objective::is_identifier;

/// The export formats the fake knows.
pub const EXPORT_FORMATS: &[&str] = &["json", "c", "csv"];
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

    fn validate(&self, objective: &Value) -> Result<(usize, f64), FieldError> {
        let obj = objective.as_object().ok_or_else(|| {
            FieldError::new("invalid_objective", "not an object", Some("objective"))
        })?;
        let scenarios = obj
            .get("scenarios")
            .and_then(Value::as_array)
            .filter(|s| !s.is_empty())
            .ok_or_else(|| {
                FieldError::new(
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
                    return Err(FieldError::new(
                        "invalid_objective",
                        "duration_s must be a positive number",
                        Some(&format!("objective.scenarios[{i}].duration_s")),
                    ));
                }
            }
        }
        if let Some(space) = obj.get("search_space") {
            let space = space.as_object().ok_or_else(|| {
                FieldError::new(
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
                        FieldError::new("invalid_objective", "bounds are [low, high]", Some(&field))
                    })?;
                // The real engine's code for every objective it refuses,
                // bounds included: clients match on one code either way.
                if bounds.0 >= bounds.1 {
                    return Err(FieldError::new(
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

fn io_err(what: &str, e: std::io::Error) -> String {
    format!("{what}: {e}")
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

    fn prepare(&self, req: &JobRequest) -> Result<PreparedJob, FieldError> {
        let (objective, default_name) = match &req.objective {
            ObjectiveRef::Named(name) => (
                self.objectives.get(name).cloned().ok_or_else(|| {
                    FieldError::new(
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
        let optimizer = req
            .optimizer
            .clone()
            .or_else(|| objective.get("optimizer")?.as_str().map(str::to_owned))
            .unwrap_or_else(|| "cmaes".to_owned());
        if optimizer.parse::<OptimizerKind>().is_err() {
            let known: Vec<&str> = OptimizerKind::ALL.iter().map(|k| k.name()).collect();
            return Err(FieldError::new(
                "unknown_optimizer",
                format!(
                    "unknown optimizer {optimizer:?}; known: {}",
                    known.join(", ")
                ),
                Some("optimizer"),
            ));
        }
        let budget = req
            .budget
            .or_else(|| objective.get("budget")?.as_u64())
            .unwrap_or(100);
        let objective_name = objective
            .get("name")
            .and_then(Value::as_str)
            .map(str::to_owned)
            .unwrap_or(default_name);
        Ok(PreparedJob {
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
    ) -> Result<RunOutcome, String> {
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
            });
            if fail_at.is_some_and(|n| evaluations >= n) {
                return Err(format!("fake failure after {evaluations} evaluations"));
            }
            if panic_at.is_some_and(|n| evaluations >= n) {
                panic!("fake panic after {evaluations} evaluations");
            }
        }
        let mut gains = Gains::paper();
        gains.fpid.kp[0] += (job.seed % 5) as f64 * 0.1;
        let gains_json = serde_json::to_value(gains).map_err(|e| e.to_string())?;
        let scenarios: Vec<Value> = job.objective["scenarios"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|s| {
                json!({
                    "name": s.get("name").cloned().unwrap_or(Value::Null),
                    "before": {"cost": BASELINE_COST},
                    "after": {"cost": best},
                })
            })
            .collect();
        let result = json!({
            "gains": gains_json,
            "table": format!(
                "| gain | before | after |\n|---|---|---|\n| fpid.kp[0] | {} | {} |\n",
                Gains::paper().fpid.kp[0],
                gains.fpid.kp[0]
            ),
            "scenarios": scenarios,
            "best_cost": best,
            "baseline_cost": BASELINE_COST,
            "evaluations": evaluations,
            "optimizer": job.optimizer,
            "seed": job.seed,
        });
        let write = |name: &str, bytes: &[u8]| {
            std::fs::write(run_dir.join(name), bytes).map_err(|e| io_err(name, e))
        };
        write("history.csv", history.as_bytes())?;
        write("best.json", gains.to_json_pretty().as_bytes())?;
        write("result.json", result.to_string().as_bytes())?;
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

    fn evaluate(&self, objective: &Value, gains: &Value) -> Result<Value, FieldError> {
        self.validate(objective)?;
        let gains = Gains::from_value(gains).map_err(|e| {
            let field = if e.field == "gains" {
                e.field.clone()
            } else {
                format!("gains.{}", e.field)
            };
            FieldError::new("invalid_gains", e.message, Some(&field))
        })?;
        std::thread::sleep(self.step);
        let cost = 1.0 + (gains.fpid.kp[0] - 5.0).powi(2) * 0.01;
        let scenarios: Vec<Value> = objective["scenarios"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|s| json!({"name": s.get("name"), "cost": cost}))
            .collect();
        Ok(json!({"cost": cost, "scenarios": scenarios}))
    }

    fn result(&self, run_dir: &Path) -> Result<Value, String> {
        let text = quadtune::api::artefact::read_to_string(run_dir, &["result.json"])
            .map_err(|e| io_err("result.json", e))?;
        serde_json::from_str(&text).map_err(|e| e.to_string())
    }

    fn export(
        &self,
        run_dir: &Path,
        format: &str,
        _allow_unvalidated: bool,
    ) -> Result<Export, FieldError> {
        if !EXPORT_FORMATS.contains(&format) {
            return Err(FieldError::new(
                "unknown_format",
                format!(
                    "unknown export format {format:?}; known: {}",
                    EXPORT_FORMATS.join(", ")
                ),
                Some("format"),
            ));
        }
        let text = std::fs::read_to_string(run_dir.join("best.json"))
            .map_err(|e| FieldError::new("not_available", io_err("best.json", e), None))?;
        let gains = Gains::from_json(&text)
            .map_err(|e| FieldError::new("not_available", e.to_string(), None))?;
        Ok(match format {
            "json" => Export {
                body: text.into_bytes(),
                content_type: "application/json".into(),
                file_name: "gains.json".into(),
            },
            "c" => Export {
                body: format!(
                    "/* quadtune gains (fake engine) */\n#define QT_FPID_KP_X {}\n",
                    gains.fpid.kp[0]
                )
                .into_bytes(),
                content_type: "text/x-c; charset=utf-8".into(),
                file_name: "quadtune_gains.h".into(),
            },
            _ => Export {
                body: format!("gain,value\nfpid.kp[0],{}\n", gains.fpid.kp[0]).into_bytes(),
                content_type: "text/csv; charset=utf-8".into(),
                file_name: "gains.csv".into(),
            },
        })
    }

    fn history_csv(&self, run_dir: &Path) -> Result<String, String> {
        quadtune::api::artefact::read_to_string(run_dir, &["history.csv"])
            .map_err(|e| io_err("history.csv", e))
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
        }
    }

    #[test]
    fn prepares_named_and_inline() {
        let e = FakeEngine::new();
        let p = e.prepare(&named("paper")).unwrap();
        assert_eq!(
            (p.scenarios, p.budget, p.optimizer.as_str()),
            (4, 200, "cmaes")
        );
        assert_eq!(p.sim_seconds_per_eval, 85.0);
        assert_eq!(
            e.prepare(&named("nope")).unwrap_err().code,
            "unknown_objective"
        );
        let mut r = named("paper");
        r.optimizer = Some("gradient".into());
        assert_eq!(
            e.prepare(&r).unwrap_err().field.as_deref(),
            Some("optimizer")
        );
        let inline = JobRequest {
            objective: ObjectiveRef::Inline(json!({
                "scenarios": [{"name": "a", "duration_s": 1.0}],
                "search_space": {"fpid.kp": [5.0, 1.0]}
            })),
            optimizer: None,
            budget: None,
            seed: None,
        };
        let err = e.prepare(&inline).unwrap_err();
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
            )
            .unwrap();
        assert!(matches!(out, RunOutcome::Succeeded { .. }));
        assert_eq!(*reports.lock().unwrap(), vec![10, 20, 30, 40]);
        let r = e.result(dir.path()).unwrap();
        assert_eq!(r["evaluations"], 40);
        assert!(
            e.history_csv(dir.path())
                .unwrap()
                .starts_with("evaluation,best_cost\n")
        );
        let c = e.export(dir.path(), "c", false).unwrap();
        assert_eq!(c.file_name, "quadtune_gains.h");
        assert_eq!(
            e.export(dir.path(), "pdf", false)
                .unwrap_err()
                .field
                .as_deref(),
            Some("format")
        );
    }

    #[test]
    fn honours_cancel() {
        let e = FakeEngine::new().with_step(Duration::ZERO);
        let p = e.prepare(&named("paper")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let out = e
            .run(&p, dir.path(), &|_| {}, &AtomicBool::new(true))
            .unwrap();
        assert_eq!(out, RunOutcome::Cancelled);
    }
}
