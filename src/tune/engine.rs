//! A tuning run: the objective as an optimiser's problem on the unit box,
//! the history of every evaluation, and the outcome.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::objective::{Evaluation, Heat, Objective, REFERENCE_FACTOR, Raced};
use super::pareto::{Pareto, ParetoPoint, knee};
use super::validation::{Candidate, FALLBACK_CANDIDATES, validate_first};
use super::warm::WarmStart;
use crate::control::Gains;
use crate::optim::pareto::{Costs, front::Archive};
use crate::optim::{
    self, CmaesSnapshot, CmaesStrategy, OptimError, OptimizerKind, Partial, Restart, Settings,
    Staged, Stop, Until,
};

/// What to run, once the command line or the request has overridden the
/// objective's defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TuneOptions {
    pub optimizer: OptimizerKind,
    pub budget: usize,
    pub seed: u64,
    /// Start from an earlier run (`--warm-start`, a job's `warm_start`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm: Option<WarmStart>,
    /// CMA-ES's strategy (`--cmaes-strategy`, a job's `cmaes_strategy`);
    /// `None` is [`Cmaes::DEFAULT_STRATEGY`](crate::optim::Cmaes::DEFAULT_STRATEGY).
    /// [`Self::check`] refuses one for the other optimisers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes_strategy: Option<CmaesStrategy>,
}

impl TuneOptions {
    /// A cold run of `optimizer` with its default strategy.
    pub fn new(optimizer: OptimizerKind, budget: usize, seed: u64) -> Self {
        Self {
            optimizer,
            budget,
            seed,
            warm: None,
            cmaes_strategy: None,
        }
    }

    /// The objective's own defaults.
    pub fn defaults_of(objective: &Objective) -> Self {
        let d = &objective.file.optimizer;
        Self {
            optimizer: objective.default_optimizer(),
            budget: d.budget,
            seed: d.seed,
            warm: None,
            cmaes_strategy: d.cmaes_strategy,
        }
    }

    /// Runs `kind` rather than the objective's optimiser. An objective's
    /// CMA-ES strategy does not follow a change to another kind.
    pub fn set_optimizer(&mut self, kind: OptimizerKind) {
        self.optimizer = kind;
        if kind.restarts().is_none() {
            self.cmaes_strategy = None;
        }
    }
}

impl TuneOptions {
    /// The strategy a CMA-ES run uses (the default where none was asked
    /// for); `None` for the other optimisers.
    pub fn resolved_cmaes_strategy(&self) -> Option<CmaesStrategy> {
        self.optimizer.restarts().map(|_| {
            self.cmaes_strategy
                .unwrap_or(optim::Cmaes::DEFAULT_STRATEGY)
        })
    }

    /// Can this optimiser run this objective? Those of one cost cannot run
    /// a trade-off objective, nor SMS-EMOA a single cost.
    pub fn check(&self, objective: &Objective) -> Result<(), String> {
        let multi = optim::pareto::MULTI_KINDS.contains(&self.optimizer);
        if objective.is_multi() && !multi {
            return Err(format!(
                "{} optimises one cost; an objective with \"objectives\" takes nsga2, sms-emoa or random",
                self.optimizer
            ));
        }
        if !objective.is_multi() && self.optimizer == OptimizerKind::SmsEmoa {
            return Err("sms-emoa needs an objective with \"objectives\"".to_string());
        }
        if objective.is_multi() && self.warm.is_some() {
            return Err("a trade-off run (\"objectives\") cannot warm-start".to_string());
        }
        if let Some(strategy) = self.cmaes_strategy
            && self.optimizer.restarts().is_none()
        {
            return Err(format!(
                "a CMA-ES strategy ({strategy}) needs one of {}; {} is not CMA-ES",
                OptimizerKind::cmaes_names(),
                self.optimizer
            ));
        }
        Ok(())
    }
}

/// One row of `history.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryRow {
    pub index: usize,
    pub cost: f64,
    /// Cost of each scenario entry, NaN where early stopping skipped it
    /// (`null` in JSON).
    #[serde(deserialize_with = "nan_for_null")]
    pub parts: Vec<f64>,
    /// The searched gains' values, in search-space order.
    pub values: Vec<f64>,
    /// A trade-off run's objectives of this evaluation (empty otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub objectives: Vec<f64>,
    /// A trade-off run's hypervolume of the front after this evaluation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hypervolume: Option<f64>,
    /// The run of a restarting CMA-ES this evaluation is of, and why it
    /// began (run 0 for every other optimiser).
    #[serde(default)]
    pub restart: Restart,
    /// A model's proposal (CMA-ES's `model` strategy), not a sample. A
    /// checkpoint written before this field existed reads as `false`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub proposal: bool,
}

/// JSON has no NaN: serde_json writes it as `null`, which reads back as NaN.
fn nan_for_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v: Vec<Option<f64>> = Deserialize::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

/// The version of [`TuneCheckpoint`]'s format. Raise it whenever what a
/// checkpoint holds, or what the run does with it, changes: a checkpoint of
/// another version is refused, and its job starts again from the first
/// evaluation. Format 2: lq-CMA-ES's checkpoints hold its surrogate's
/// archive (format 1's lq-CMA-ES checkpoints had none and were never
/// resumed from), and a cancelled generation writes none.
pub const CHECKPOINT_FORMAT: u32 = 2;

/// A single-objective run between two generations: the optimiser's whole
/// state ([`optim::Checkpoint`]) and the racing state of the objective that
/// orders the next batch's flights. The history so far is kept beside it
/// (the store's rows), not in it, so that each checkpoint writes only its
/// generation's rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneCheckpoint {
    pub format: u32,
    pub optim: optim::Checkpoint,
    /// [`RaceOrder::leaders`].
    leaders: Vec<(f64, PointKey, Vec<f64>)>,
}

/// Why a stored checkpoint cannot be resumed from.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error(
        "the checkpoint is of format {found}, this quadtune reads format {CHECKPOINT_FORMAT} (written by another version)"
    )]
    Format { found: String },
    #[error("the checkpoint cannot be read: {0}")]
    Unreadable(String),
    #[error(
        "the checkpoint follows {expected} evaluations but {found} history rows are stored with it"
    )]
    History { expected: usize, found: usize },
}

impl TuneCheckpoint {
    /// Reads a stored checkpoint, refusing another format with a clear message.
    pub fn from_json(text: &str) -> Result<Self, CheckpointError> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| CheckpointError::Unreadable(e.to_string()))?;
        match value.get("format").and_then(serde_json::Value::as_u64) {
            Some(f) if f == u64::from(CHECKPOINT_FORMAT) => {}
            found => {
                return Err(CheckpointError::Format {
                    found: found.map_or_else(|| "none".to_string(), |f| f.to_string()),
                });
            }
        }
        serde_json::from_value(value).map_err(|e| CheckpointError::Unreadable(e.to_string()))
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a checkpoint is plain data")
    }

    /// Evaluations made before it (the history rows it follows).
    pub fn evaluations(&self) -> usize {
        self.optim.evaluations
    }
}

/// Where a run continues from: a checkpoint and the history rows it follows.
#[derive(Debug, Clone)]
pub struct Resume {
    pub checkpoint: TuneCheckpoint,
    pub history: Vec<HistoryRow>,
}

impl Resume {
    /// The checkpoint with its history, which must be rows `0..evaluations`.
    pub fn new(
        checkpoint: TuneCheckpoint,
        history: Vec<HistoryRow>,
    ) -> Result<Self, CheckpointError> {
        let expected = checkpoint.evaluations();
        if history.len() != expected || history.iter().enumerate().any(|(i, r)| r.index != i) {
            return Err(CheckpointError::History {
                expected,
                found: history.len(),
            });
        }
        Ok(Self {
            checkpoint,
            history,
        })
    }
}

/// Reported after every evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuneProgress {
    pub evaluations: usize,
    pub budget: usize,
    /// A trade-off run's knee has no cost of its own while running: there
    /// this is the least scalar cost seen so far.
    pub best_cost: f64,
    /// A trade-off run's hypervolume so far.
    pub hypervolume: Option<f64>,
    /// The cost of this evaluation (number `evaluations`, counting from 1),
    /// as the optimiser saw it: a raced candidate's partial lower bound.
    pub cost: f64,
    /// The run of a restarting CMA-ES that evaluation is of.
    pub restart: Restart,
    /// The model's proposals among the evaluations so far (CMA-ES's `model`
    /// strategy; 0 for every other optimiser), counting a resumed run's
    /// earlier ones.
    pub proposals: usize,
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
    /// Start and tuned gains on the held-out validation set. In a
    /// trade-off run the tuned gains are the knee's.
    pub validation: super::validation::Validation,
    /// A trade-off run's front; its knee is `best_gains`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pareto: Option<Pareto>,
    /// The best point in the unit box (a single-objective run's), for a
    /// later warm start.
    #[serde(default)]
    pub best_x: Vec<f64>,
    /// A CMA-ES run's final state, for a later warm start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes: Option<CmaesSnapshot>,
}

impl TuneOutcome {
    /// The optimiser's best cost: `best_cost`, unless the best failed
    /// validation and an earlier incumbent is offered instead. What a
    /// comparison of optimisers measures.
    pub fn optimiser_best_cost(&self) -> f64 {
        let v = &self.validation;
        v.rejected
            .first()
            .filter(|_| v.passed)
            .map_or(self.best_cost, |r| r.cost)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    #[error(transparent)]
    Optim(#[from] OptimError),
    /// The reference point cannot be derived from the start gains.
    #[error("{field}: {message}")]
    Reference { field: String, message: String },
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
    /// A trade-off run's evaluations by the bits of x, likewise, until the
    /// ordered stream takes them.
    evaluations: Mutex<HashMap<PointKey, (Evaluation, usize)>>,
    /// Racing: the best complete evaluations so far, and the flight order
    /// they give the next batch (see [`Objective::race_order`]).
    race: Mutex<RaceOrder>,
}

/// How many of the best complete evaluations so far order a race's flights.
const LEADERS: usize = 8;

/// The flight order of the batch being evaluated, and what the next one's
/// comes from.
struct RaceOrder {
    /// `(cost, x, flight costs)` of the best complete evaluations so far,
    /// best first, ties by `x`: a set that depends only on which
    /// evaluations have finished, not on when.
    leaders: Vec<(f64, PointKey, Vec<f64>)>,
    order: std::sync::Arc<[usize]>,
}

impl Problem<'_> {
    fn new(objective: &Objective) -> Problem<'_> {
        Problem {
            objective,
            parts: Mutex::new(HashMap::new()),
            evaluations: Mutex::new(HashMap::new()),
            race: Mutex::new(RaceOrder {
                leaders: Vec::new(),
                order: (0..objective.runs.len()).collect(),
            }),
        }
    }

    /// A complete evaluation of `x` may lead the next batch's flight order.
    fn offer_leader(&self, key: &PointKey, eval: &Evaluation) {
        let mut race = self.race.lock().unwrap_or_else(|e| e.into_inner());
        let at = race
            .leaders
            .partition_point(|(c, k, _)| c.total_cmp(&eval.cost).then_with(|| k.cmp(key)).is_lt());
        if at < LEADERS {
            let costs = self.objective.flight_costs(eval);
            race.leaders.insert(at, (eval.cost, key.clone(), costs));
            race.leaders.truncate(LEADERS);
        }
    }

    fn order(&self) -> std::sync::Arc<[usize]> {
        let race = self.race.lock().unwrap_or_else(|e| e.into_inner());
        race.order.clone()
    }

    fn gains_of(&self, x: &[f64]) -> Gains {
        self.objective.gains_at(x)
    }

    /// Keeps the flights' costs of `x` for its history row (NaN where not
    /// flown). A resumed evaluation replaces what its first part left rather
    /// than counting as a second evaluation.
    fn remember(&self, x: &[f64], parts: Vec<f64>, resumed: bool) {
        let key = x.iter().map(|v| v.to_bits()).collect();
        let mut map = self.parts.lock().unwrap_or_else(|e| e.into_inner());
        let entry = map.entry(key).or_insert((Vec::new(), 0));
        entry.0 = parts;
        if !resumed || entry.1 == 0 {
            entry.1 += 1;
        }
    }

    /// [`Self::remember`] a complete evaluation, which may lead the race order.
    fn remember_complete(&self, x: &[f64], eval: &Evaluation, resumed: bool) {
        let parts = eval
            .scenarios
            .iter()
            .map(|s| s.result.metrics.cost)
            .collect();
        self.remember(x, parts, resumed);
        if self.objective.file.early_stop {
            let key: PointKey = x.iter().map(|v| v.to_bits()).collect();
            self.offer_leader(&key, eval);
        }
    }
}

impl optim::BoxCost for Problem<'_> {
    fn dim(&self) -> usize {
        self.objective.space.len()
    }

    fn cost(&self, x: &[f64]) -> f64 {
        let eval = self.objective.evaluate(&self.gains_of(x), None);
        self.remember_complete(x, &eval, false);
        eval.cost
    }

    fn cost_until(&self, x: &[f64], until: Until, resume: Option<Partial>) -> Staged {
        let never = std::sync::atomic::AtomicBool::new(false);
        let mut one = self.cost_until_many(vec![(x, until, resume)], &never);
        one.pop().flatten().expect("one point, not cancelled")
    }

    /// The batch's flights fly together (`Objective::evaluate_many`): the
    /// same flight of four candidates fills a lockstep group as well as four
    /// flights of one. Each result is what `cost_until` of that point alone
    /// gives.
    fn cost_until_many(
        &self,
        items: Vec<(&[f64], Until, Option<Partial>)>,
        cancel: &std::sync::atomic::AtomicBool,
    ) -> Vec<Option<Staged>> {
        let race = self.objective.file.early_stop;
        let points: Vec<(&[f64], bool)> = items.iter().map(|(x, _, r)| (*x, r.is_some())).collect();
        let candidates = items
            .into_iter()
            .map(|(x, until, resume)| {
                let no_bound = matches!(until, Until::Above(b) if !b.is_finite());
                // Nothing to race: every flight.
                let until = if resume.is_none() && (!race || no_bound) {
                    Until::Above(f64::INFINITY)
                } else {
                    until
                };
                let heat = resume
                    .and_then(|p| p.0.downcast::<Heat>().ok())
                    .map(|b| *b)
                    .unwrap_or_default();
                (self.gains_of(x), until, heat)
            })
            .collect();
        let order = self.order();
        self.objective
            .evaluate_many(candidates, &order, cancel)
            .into_iter()
            .zip(points)
            .map(|(raced, (x, resumed))| match raced? {
                Raced::Complete(eval) => {
                    self.remember_complete(x, &eval, resumed);
                    Some(Staged {
                        cost: eval.cost,
                        rest: None,
                    })
                }
                Raced::Stopped { bound, heat, .. } => {
                    self.remember(x, heat.costs(), resumed);
                    Some(Staged {
                        cost: bound,
                        rest: Some(Partial(Box::new(heat))),
                    })
                }
            })
            .collect()
    }

    /// The next batch flies the flights the leaders so far found hardest first.
    fn new_batch(&self) {
        if !self.objective.file.early_stop {
            return;
        }
        let mut race = self.race.lock().unwrap_or_else(|e| e.into_inner());
        let order = self
            .objective
            .race_order(race.leaders.iter().map(|l| l.2.as_slice()));
        race.order = order.into();
    }
}

/// Takes one use of `key` out of a per-point map with counts.
fn take<T: Clone>(map: &Mutex<HashMap<PointKey, (T, usize)>>, key: &PointKey) -> Option<T> {
    let mut map = map.lock().unwrap_or_else(|p| p.into_inner());
    match map.get_mut(key) {
        Some((v, count)) if *count > 1 => {
            *count -= 1;
            Some(v.clone())
        }
        Some(_) => map.remove(key).map(|(v, _)| v),
        None => None,
    }
}

impl crate::optim::pareto::BoxCosts for Problem<'_> {
    fn dim(&self) -> usize {
        self.objective.space.len()
    }

    fn objectives(&self) -> usize {
        self.objective.file.objectives.len()
    }

    /// Every run metric is a magnitude (ISE, TV, IAE, maximum error) and a
    /// front of them spans decades: NSGA-II spaces its points in logs, as
    /// `pareto.png` plots them.
    fn spacing(&self) -> crate::optim::pareto::Spacing {
        crate::optim::pareto::Spacing::Log
    }

    fn costs(&self, x: &[f64]) -> Costs {
        let (eval, costs) = self.objective.evaluate_multi(&self.gains_of(x));
        let key = x.iter().map(|v| v.to_bits()).collect();
        self.evaluations
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entry(key)
            .or_insert((eval, 0))
            .1 += 1;
        costs
    }
}

impl Problem<'_> {
    fn values_of(&self, gains: &Gains) -> Vec<f64> {
        self.objective.space.values_of(gains)
    }
}

/// The reference point: the objective's coordinates where given, else
/// [`REFERENCE_FACTOR`] times the start's.
fn reference(objective: &Objective, start: &Costs) -> Result<(Vec<f64>, Vec<String>), TuneError> {
    let mut point = Vec::new();
    let mut source = Vec::new();
    for (k, spec) in objective.file.objectives.iter().enumerate() {
        if let Some(r) = spec.reference {
            point.push(r);
            source.push("objective".to_string());
            continue;
        }
        let v = start.values[k];
        if !(start.feasible() && v.is_finite() && v > 0.0) {
            return Err(TuneError::Reference {
                field: format!("objectives[{k}].reference"),
                message: format!(
                    "the start gains {} so the reference point cannot be derived from them; give it",
                    if start.feasible() {
                        format!("have {} = {v}", spec.metric)
                    } else {
                        "fail on some flight (diverge or break a constraint),".to_string()
                    }
                ),
            });
        }
        point.push(REFERENCE_FACTOR * v);
        source.push("start".to_string());
    }
    Ok((point, source))
}

/// A trade-off run: the front of the objective's objectives.
fn tune_multi(
    objective: &Objective,
    options: &TuneOptions,
    progress: &mut dyn FnMut(&TuneProgress),
    cancel: &AtomicBool,
) -> Result<TuneOutcome, TuneError> {
    let x0 = objective.space.unit_of(&objective.start);
    let problem = Problem::new(objective);
    let (baseline, start_costs) = objective.evaluate_multi(&objective.start);
    let (reference, reference_source) = reference(objective, &start_costs)?;
    let settings = Settings::new(options.optimizer, options.budget, options.seed, x0);
    let mut history = Vec::with_capacity(options.budget.min(100_000));
    let mut archive = Archive::new(reference.clone());
    let mut joined: HashMap<usize, ParetoPoint> = HashMap::new();
    let mut best = f64::INFINITY;
    let mut on_eval = |t: &optim::Trial<Costs>| {
        let key: PointKey = t.x.iter().map(|v| v.to_bits()).collect();
        let gains = problem.gains_of(&t.x);
        let eval = take(&problem.evaluations, &key);
        let parts = match &eval {
            Some(e) => e.scenarios.iter().map(|s| s.result.metrics.cost).collect(),
            None => vec![f64::NAN; objective.runs.len()],
        };
        let cost = eval.as_ref().map_or(optim::FAILED_COST, |e| e.cost);
        if let Some(e) = eval
            && archive.offer(t.index, &t.cost)
        {
            joined.insert(
                t.index,
                ParetoPoint {
                    evaluation: t.index,
                    gains,
                    objectives: t.cost.values.clone(),
                    scenarios: e.scenarios,
                },
            );
        }
        history.push(HistoryRow {
            index: t.index,
            cost,
            parts,
            values: problem.values_of(&gains),
            objectives: t.cost.values.clone(),
            hypervolume: Some(archive.hypervolume()),
            restart: t.restart,
            proposal: t.proposal,
        });
        best = best.min(cost);
        progress(&TuneProgress {
            evaluations: t.index + 1,
            budget: options.budget,
            best_cost: best,
            hypervolume: Some(archive.hypervolume()),
            cost,
            restart: t.restart,
            proposals: 0,
        });
    };
    let outcome = optim::pareto::minimize_multi(&problem, &settings, &mut on_eval, cancel)?;
    // Along the first objective, so that positions read along the front.
    let mut points: Vec<ParetoPoint> = outcome
        .front
        .iter()
        .filter_map(|i| joined.remove(i))
        .collect();
    points.sort_by(|a, b| {
        a.objectives[0]
            .total_cmp(&b.objectives[0])
            .then(a.evaluation.cmp(&b.evaluation))
    });
    let objectives: Vec<&[f64]> = points.iter().map(|p| p.objectives.as_slice()).collect();
    let knee_at = knee(&objectives);
    let best_gains = knee_at.map_or(objective.start, |k| points[k].gains);
    let best = if knee_at.is_some() {
        objective.evaluate(&best_gains, None)
    } else {
        baseline.clone()
    };
    let validation = super::validation::validate(objective, &objective.start, &best_gains);
    let pareto = Pareto {
        objective: objective.name().to_string(),
        controller: objective.file.controller.to_string(),
        metrics: objective.file.objectives.iter().map(|o| o.metric).collect(),
        hypervolume: archive.hypervolume(),
        reference,
        reference_source,
        start: start_costs.values,
        knee: knee_at.unwrap_or(0),
        points,
    };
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
        pareto: Some(pareto),
        best_x: Vec::new(),
        cmaes: None,
    })
}

/// What a single-objective run may offer, in order: the optimiser's best,
/// then up to [`FALLBACK_CANDIDATES`] of the run's earlier incumbents (the
/// complete evaluations, every flight flown, that each lowered the best cost
/// so far), latest first. Not the next-best evaluations by cost: at the end
/// of a run those are the converged population around the best, and they
/// fail where it fails (in `robust` seed 4 at 2000 the seven next-best all
/// diverged on the best's flight, while the fifth-last incumbent, 0.1 %
/// behind, held on every flight). Never the start: it passes against
/// itself, and offering it would hide that the run found nothing better
/// that holds.
pub fn fallback_candidates(
    objective: &Objective,
    history: &[HistoryRow],
    optimum: Gains,
) -> Vec<Candidate> {
    let optimum_values = &objective.space.values_of(&optimum)[..];
    let start_values = &objective.space.values_of(&objective.start)[..];
    let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let mut incumbents: Vec<&HistoryRow> = Vec::new();
    for r in history {
        let complete = r.parts.iter().all(|p| !p.is_nan());
        if complete && incumbents.last().is_none_or(|b| r.cost < b.cost) {
            incumbents.push(r);
        }
    }
    let own = incumbents.iter().find(|r| same(&r.values, optimum_values));
    let first = Candidate {
        evaluation: own.map(|r| r.index),
        cost: own.map_or(f64::NAN, |r| r.cost),
        gains: optimum,
    };
    let earlier = incumbents
        .iter()
        .rev()
        .filter(|r| !same(&r.values, optimum_values) && !same(&r.values, start_values))
        .take(FALLBACK_CANDIDATES)
        .map(|r| Candidate {
            evaluation: Some(r.index),
            cost: r.cost,
            gains: objective.space.with_values(&objective.start, &r.values),
        });
    std::iter::once(first).chain(earlier).collect()
}

/// Runs the optimiser on the objective. `progress` is called after every
/// evaluation, in order; `cancel` stops the run cleanly with the best so far.
pub fn tune(
    objective: &Objective,
    options: &TuneOptions,
    progress: &mut dyn FnMut(&TuneProgress),
    cancel: &AtomicBool,
) -> Result<TuneOutcome, TuneError> {
    tune_from(objective, options, progress, cancel, None, &mut |_, _| {})
}

/// The history and the callbacks of a single-objective run, as the
/// optimiser's [`optim::Observer`].
struct Recorder<'r, 'a> {
    problem: &'r Problem<'a>,
    budget: usize,
    history: Vec<HistoryRow>,
    /// History rows already handed to `save`.
    saved: usize,
    best: f64,
    /// Proposals among `history`.
    proposals: usize,
    progress: &'r mut dyn FnMut(&TuneProgress),
    save: &'r mut dyn FnMut(&TuneCheckpoint, &[HistoryRow]),
}

impl optim::Observer for Recorder<'_, '_> {
    fn evaluated(&mut self, e: &optim::Trial) {
        let problem = self.problem;
        let key: Vec<u64> = e.x.iter().map(|v| v.to_bits()).collect();
        let parts = take(&problem.parts, &key)
            .unwrap_or_else(|| vec![f64::NAN; problem.objective.runs.len()]);
        let gains = problem.gains_of(&e.x);
        self.history.push(HistoryRow {
            index: e.index,
            cost: e.cost,
            parts,
            values: problem.values_of(&gains),
            objectives: Vec::new(),
            hypervolume: None,
            restart: e.restart,
            proposal: e.proposal,
        });
        if e.cost < self.best {
            self.best = e.cost;
        }
        self.proposals += usize::from(e.proposal);
        (self.progress)(&TuneProgress {
            evaluations: e.index + 1,
            budget: self.budget,
            best_cost: self.best,
            hypervolume: None,
            cost: e.cost,
            restart: e.restart,
            proposals: self.proposals,
        });
    }

    fn generation(&mut self, checkpoint: &optim::Checkpoint) {
        let leaders = self
            .problem
            .race
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .leaders
            .clone();
        let checkpoint = TuneCheckpoint {
            format: CHECKPOINT_FORMAT,
            optim: checkpoint.clone(),
            leaders,
        };
        (self.save)(&checkpoint, &self.history[self.saved..]);
        self.saved = self.history.len();
    }
}

/// [`tune`], calling `save` after every generation with a checkpoint and the
/// history rows since the previous one, and with `resume` continuing from
/// such a checkpoint: the outcome (history included) is the same, bit for
/// bit, as that of the run the checkpoint was taken from. Only optimisers
/// that [`OptimizerKind::resumes`] checkpoint, and never a trade-off run:
/// the others ignore `resume` and `save`.
pub fn tune_from(
    objective: &Objective,
    options: &TuneOptions,
    progress: &mut dyn FnMut(&TuneProgress),
    cancel: &AtomicBool,
    resume: Option<Resume>,
    save: &mut dyn FnMut(&TuneCheckpoint, &[HistoryRow]),
) -> Result<TuneOutcome, TuneError> {
    if objective.is_multi() {
        return tune_multi(objective, options, progress, cancel);
    }
    let resume = resume.filter(|_| options.optimizer.resumes());
    let start = objective.space.unit_of(&objective.start);
    let problem = Problem::new(objective);
    // A warm start evaluates the earlier best first, and CMA-ES continues
    // from the earlier state.
    let mut settings = match &options.warm {
        Some(w) => Settings::new(options.optimizer, options.budget, options.seed, w.x.clone()),
        None => Settings::new(options.optimizer, options.budget, options.seed, start),
    };
    settings.warm = options.warm.as_ref().and_then(|w| w.cmaes.clone());
    settings.strategy = options.cmaes_strategy;
    let (checkpoint, history) = match resume {
        Some(r) => (Some(r.checkpoint), r.history),
        // A budget is a ceiling, not a promise: do not reserve for a huge one.
        None => (None, Vec::with_capacity(options.budget.min(100_000))),
    };
    if let Some(c) = &checkpoint {
        problem
            .race
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .leaders = c.leaders.clone();
    }
    let mut recorder = Recorder {
        problem: &problem,
        budget: options.budget,
        best: history.iter().map(|r| r.cost).fold(f64::INFINITY, f64::min),
        proposals: history.iter().filter(|r| r.proposal).count(),
        saved: history.len(),
        history,
        progress,
        save,
    };
    let outcome = optim::minimize_from(
        &problem,
        &settings,
        &mut recorder,
        cancel,
        checkpoint.as_ref().map(|c| &c.optim),
    )?;
    let history = recorder.history;
    let optimum = problem.gains_of(&outcome.best_x);
    let candidates = fallback_candidates(objective, &history, optimum);
    let (offered, validation) = validate_first(objective, &objective.start, &candidates);
    let best_gains = candidates[offered].gains;
    // Full evaluations for the report; these are not part of the budget.
    let (baseline, best) = rayon::join(
        || objective.evaluate(&objective.start, None),
        || objective.evaluate(&best_gains, None),
    );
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
        pareto: None,
        best_x: outcome.best_x,
        cmaes: outcome.cmaes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(index: usize, cost: f64, complete: bool, values: Vec<f64>) -> HistoryRow {
        HistoryRow {
            index,
            cost,
            parts: vec![if complete { cost } else { f64::NAN }],
            values,
            objectives: Vec::new(),
            hypervolume: None,
            restart: Restart::default(),
            proposal: false,
        }
    }

    fn evaluations(c: &[Candidate]) -> Vec<Option<usize>> {
        c.iter().map(|c| c.evaluation).collect()
    }

    #[test]
    fn the_fallbacks_are_the_earlier_incumbents_latest_first() {
        let o = Objective::from_json(
            r#"{"name": "c", "scenarios": [{"name": "nominal", "duration": 1}],
                "space": [{"path": "fpid.kp", "low": 0.5, "high": 50}]}"#,
        )
        .unwrap();
        let start = o.space.values_of(&o.start);
        // Gains apart from the start's, by `k`.
        let at = |k: f64| start.iter().map(|v| v * 1.01 + k).collect::<Vec<_>>();
        let history = vec![
            row(0, 5.0, true, at(1.0)),
            row(1, 6.0, true, at(2.0)),
            // A raced candidate's partial cost is a bound, not an incumbent.
            row(2, 4.0, false, at(3.0)),
            row(3, 3.0, true, at(4.0)),
            row(4, 3.5, true, at(5.0)),
            row(5, 2.0, true, at(6.0)),
            row(6, 2.5, true, at(7.0)),
        ];
        let gains = |r: &HistoryRow| o.space.with_values(&o.start, &r.values);
        let c = fallback_candidates(&o, &history, gains(&history[5]));
        assert_eq!(evaluations(&c), [Some(5), Some(3), Some(0)]);
        assert_eq!(
            c.iter().map(|c| c.cost).collect::<Vec<_>>(),
            [2.0, 3.0, 5.0]
        );
        assert_eq!(c[1].gains, gains(&history[3]));
        assert_eq!(o.space.values_of(&c[2].gains), history[0].values);

        // Seventeen incumbents: the optimiser's best and the seven latest.
        let descending: Vec<HistoryRow> = (0..17)
            .map(|i| row(i, 20.0 - i as f64, true, at(i as f64)))
            .collect();
        let c = fallback_candidates(&o, &descending, gains(&descending[16]));
        assert_eq!(
            evaluations(&c),
            [16, 15, 14, 13, 12, 11, 10, 9].map(Some),
            "{FALLBACK_CANDIDATES} fallbacks"
        );

        // An optimum that is not a complete evaluation of the run is offered
        // without one.
        let elsewhere = o.space.with_values(&o.start, &at(-0.25));
        let c = fallback_candidates(&o, &history[..2], elsewhere);
        assert_eq!((c[0].evaluation, c[0].gains), (None, elsewhere));
        assert_eq!(evaluations(&c[1..]), [Some(0)]);

        // The start is never a fallback.
        let mut from_start = history.clone();
        from_start[0].values = start.clone();
        let c = fallback_candidates(&o, &from_start, gains(&history[5]));
        assert_eq!(evaluations(&c), [Some(5), Some(3)]);
    }

    /// Each progress report counts the model's proposals so far: one more
    /// exactly where the history marks one, and none under `dd`.
    #[test]
    fn progress_counts_the_models_proposals() {
        let o = Objective::from_json(
            r#"{"name": "p", "scenarios": [{"name": "nominal", "duration": 2}],
                "space": [{"path": "fpid.kp", "axes": ["x", "y"], "low": 0.5, "high": 50, "scale": "log"},
                          {"path": "fpid.kd", "axes": ["x", "y"], "low": 0.3, "high": 40, "scale": "log"}],
                "validation": {"seed": 1, "scenarios": [{"name": "nominal", "duration": 1}]}}"#,
        )
        .unwrap();
        let run = |strategy| {
            let mut options = TuneOptions::new(OptimizerKind::CmaesNoRestart, 120, 1);
            options.cmaes_strategy = Some(strategy);
            let mut counts = Vec::new();
            let outcome = tune(
                &o,
                &options,
                &mut |p| counts.push(p.proposals),
                &AtomicBool::new(false),
            )
            .unwrap();
            let mut marked = 0;
            let expected: Vec<usize> = outcome
                .history
                .iter()
                .map(|r| {
                    marked += usize::from(r.proposal);
                    marked
                })
                .collect();
            (counts, expected)
        };
        let (counts, expected) = run(CmaesStrategy::Model);
        assert_eq!(counts, expected);
        assert!(counts.last().is_some_and(|&n| n >= 3), "{counts:?}");
        let (counts, _) = run(CmaesStrategy::Dd);
        assert!(counts.iter().all(|&n| n == 0), "{counts:?}");
    }
}
