//! A tuning run: the objective as an optimiser's problem on the unit box,
//! the history of every evaluation, and the outcome.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::objective::{Evaluation, Objective, ScenarioOutcome};
use crate::control::Gains;
use crate::optim::{self, OptimError, OptimizerKind, Partial, Settings, Staged, Stop};

/// What to run, once the command line or the request has overridden the
/// objective's defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TuneOptions {
    pub optimizer: OptimizerKind,
    pub budget: usize,
    pub seed: u64,
}

impl TuneOptions {
    /// The objective's own defaults.
    pub fn defaults_of(objective: &Objective) -> Self {
        let d = &objective.file.optimizer;
        Self {
            optimizer: d.name,
            budget: d.budget,
            seed: d.seed,
        }
    }
}

/// One row of `history.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryRow {
    pub index: usize,
    pub cost: f64,
    /// Cost of each scenario entry, NaN where early stopping skipped it.
    pub parts: Vec<f64>,
    /// The searched gains' values, in search-space order.
    pub values: Vec<f64>,
}

/// Reported after every evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuneProgress {
    pub evaluations: usize,
    pub budget: usize,
    pub best_cost: f64,
    /// The cost of this evaluation (number `evaluations`, counting from 1),
    /// as the optimiser saw it: a raced candidate's partial lower bound.
    pub cost: f64,
}

/// What a run found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TuneOutcome {
    pub options: TuneOptions,
    pub best_gains: Gains,
    pub best_cost: f64,
    /// Cost of the objective's starting point.
    pub baseline_cost: f64,
    pub evaluations: usize,
    pub stop: Stop,
    pub history: Vec<HistoryRow>,
    /// Full evaluations (every scenario, no early stop) of the start and the best.
    pub baseline: Evaluation,
    pub best: Evaluation,
    /// Start and tuned gains on the held-out validation set.
    pub validation: super::validation::Validation,
}

#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    #[error(transparent)]
    Optim(#[from] OptimError),
}

/// A point of the unit box by the bits of its coordinates.
type PointKey = Vec<u64>;

/// The objective seen by an optimiser: unit box in, cost out. It remembers
/// each evaluation's per-scenario costs until the history takes them.
struct Problem<'a> {
    objective: &'a Objective,
    /// Per-scenario costs by the bits of x, with a count: an optimiser may
    /// evaluate the same point twice in one generation (same x, same parts).
    parts: Mutex<HashMap<PointKey, (Vec<f64>, usize)>>,
    /// The start in the unit box, and the start itself: the unit-box round
    /// trip of a log scale is not exact, so evaluation 0 uses the gains as given.
    x0: Vec<f64>,
}

impl Problem<'_> {
    fn gains_of(&self, x: &[f64]) -> Gains {
        if x == self.x0.as_slice() {
            self.objective.start
        } else {
            self.objective.space.apply(&self.objective.start, x)
        }
    }

    /// Keeps the flights' costs of `x` for its history row. A resumed
    /// evaluation replaces what its first part left rather than counting
    /// as a second evaluation.
    fn remember(&self, x: &[f64], eval: &Evaluation, resumed: bool) {
        let mut parts = vec![f64::NAN; self.objective.runs.len()];
        for (p, s) in parts.iter_mut().zip(&eval.scenarios) {
            *p = s.result.metrics.cost;
        }
        let key = x.iter().map(|v| v.to_bits()).collect();
        let mut map = self.parts.lock().unwrap_or_else(|e| e.into_inner());
        let entry = map.entry(key).or_insert((Vec::new(), 0));
        entry.0 = parts;
        if !resumed || entry.1 == 0 {
            entry.1 += 1;
        }
    }
}

impl optim::BoxCost for Problem<'_> {
    fn dim(&self) -> usize {
        self.objective.space.len()
    }

    fn cost(&self, x: &[f64]) -> f64 {
        let eval = self.objective.evaluate(&self.gains_of(x), None);
        self.remember(x, &eval, false);
        eval.cost
    }

    fn cost_until(&self, x: &[f64], bound: f64, resume: Option<Partial>) -> Staged {
        if resume.is_none() && !(self.objective.file.early_stop && bound.is_finite()) {
            // Nothing to race: fly the flights in parallel.
            return Staged {
                cost: self.cost(x),
                rest: None,
            };
        }
        let resumed = resume.is_some();
        let flown = resume
            .and_then(|p| p.0.downcast::<Vec<ScenarioOutcome>>().ok())
            .map(|b| *b)
            .unwrap_or_default();
        let eval = self
            .objective
            .evaluate_from(&self.gains_of(x), bound, flown);
        self.remember(x, &eval, resumed);
        let cost = eval.cost;
        let rest = (!eval.complete).then(|| Partial(Box::new(eval.scenarios)));
        Staged { cost, rest }
    }
}

/// Runs the optimiser on the objective. `progress` is called after every
/// evaluation, in order; `cancel` stops the run cleanly with the best so far.
pub fn tune(
    objective: &Objective,
    options: &TuneOptions,
    progress: &mut dyn FnMut(&TuneProgress),
    cancel: &AtomicBool,
) -> Result<TuneOutcome, TuneError> {
    let x0 = objective.space.unit_of(&objective.start);
    let problem = Problem {
        objective,
        parts: Mutex::new(HashMap::new()),
        x0: x0.clone(),
    };
    let settings = Settings {
        kind: options.optimizer,
        budget: options.budget,
        seed: options.seed,
        x0,
    };
    // A budget is a ceiling, not a promise: do not reserve for a huge one.
    let mut history = Vec::with_capacity(options.budget.min(100_000));
    let mut best = f64::INFINITY;
    let mut on_eval = |e: &optim::Trial| {
        let key: Vec<u64> = e.x.iter().map(|v| v.to_bits()).collect();
        let parts = {
            let mut map = problem.parts.lock().unwrap_or_else(|p| p.into_inner());
            match map.get_mut(&key) {
                Some((parts, count)) if *count > 1 => {
                    *count -= 1;
                    parts.clone()
                }
                Some(_) => map.remove(&key).map(|(parts, _)| parts).unwrap_or_default(),
                None => vec![f64::NAN; objective.runs.len()],
            }
        };
        let gains = problem.gains_of(&e.x);
        let values = objective
            .space
            .dims
            .iter()
            .map(|d| gains.get(d.path.section, d.path.name).expect("schema path")[d.axis])
            .collect();
        history.push(HistoryRow {
            index: e.index,
            cost: e.cost,
            parts,
            values,
        });
        if e.cost < best {
            best = e.cost;
        }
        progress(&TuneProgress {
            evaluations: e.index + 1,
            budget: options.budget,
            best_cost: best,
            cost: e.cost,
        });
    };
    let outcome = optim::minimize(&problem, &settings, &mut on_eval, cancel)?;
    let best_gains = problem.gains_of(&outcome.best_x);
    // Full evaluations for the report; these are not part of the budget.
    let (baseline, best) = rayon::join(
        || objective.evaluate(&objective.start, None),
        || objective.evaluate(&best_gains, None),
    );
    let validation = super::validation::validate(objective, &objective.start, &best_gains);
    Ok(TuneOutcome {
        options: options.clone(),
        best_gains,
        best_cost: best.cost,
        baseline_cost: baseline.cost,
        evaluations: outcome.evaluations,
        stop: outcome.stop,
        history,
        baseline,
        best,
        validation,
    })
}
