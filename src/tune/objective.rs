//! Objective files: everything a tuning run needs, so that a run is
//! reproducible from the file alone (see `objectives/`).

use serde::{Deserialize, Serialize};

use super::space::{ParameterSpec, SearchSpace};
use crate::control::{ControllerKind, Gains};
use crate::metrics::CostWeights;
use crate::optim::{OptimizerKind, Until};
use crate::sim::noise::RecordedNoise;
use crate::sim::{Lanes, RunResult, SimConfig, simulate_all};
use std::sync::{Arc, OnceLock};

/// How the costs of an objective's scenarios combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Combine {
    /// Weighted mean `Σ wᵢJᵢ / Σ wᵢ` (the default, docs/model.md §10).
    #[default]
    Mean,
    /// The worst flight's cost (weights are ignored).
    Max,
    /// Conditional value at risk: the weighted mean of the worst `alpha`
    /// share (by weight) of the flights. `alpha = 1` is the mean; as
    /// `alpha → 0` it tends to the worst flight.
    Cvar,
}

crate::names::named_enum! {
    /// A run metric an objective of a trade-off run minimises.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
    #[serde(rename_all = "snake_case")]
    pub enum Metric {
        /// ISE of position, m²·s.
        IsePos = "ise_pos",
        /// ISE of attitude, rad²·s.
        IseAtt = "ise_att",
        /// Total variation of the attitude inputs (chattering), rad/s².
        TvAtt = "tv_att",
        /// Total variation of the thrust input, m/s².
        TvThr = "tv_thr",
        /// Largest position error on any axis, m.
        MaxPos = "max_pos",
        /// IAE of position, summed over x, y, z, m·s.
        IaePos = "iae_pos",
        /// IAE of attitude, summed over φ, θ, ψ, rad·s.
        IaeAtt = "iae_att",
    }
}

impl Metric {
    /// The metric's value in one flight's metrics.
    pub fn of(self, m: &crate::metrics::RunMetrics) -> f64 {
        match self {
            Metric::IsePos => m.ise_pos,
            Metric::IseAtt => m.ise_att,
            Metric::TvAtt => m.tv_att,
            Metric::TvThr => m.tv_thr,
            Metric::MaxPos => m.max.x.max(m.max.y).max(m.max.z),
            Metric::IaePos => m.iae.x + m.iae.y + m.iae.z,
            Metric::IaeAtt => m.iae.phi + m.iae.theta + m.iae.psi,
        }
    }
}

impl std::str::FromStr for Metric {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        use crate::names::Named as _;
        Metric::from_name(s).ok_or_else(|| {
            format!(
                "unknown metric '{s}'; expected one of {}",
                Metric::name_list()
            )
        })
    }
}

/// One objective of a trade-off run: a run metric, combined over the
/// objective's flights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveSpec {
    pub metric: Metric,
    /// How the flights' values combine; default the file's `combine`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub combine: Option<Combine>,
    /// The CVaR share, with `"combine": "cvar"`; default the file's `alpha`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// This objective's coordinate of the hypervolume's reference point;
    /// default [`REFERENCE_FACTOR`] times the start gains' value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<f64>,
}

/// A reference coordinate derived from the start gains is this many times
/// their value: the hypervolume then counts every point at most twice as
/// bad as the start in any objective.
pub const REFERENCE_FACTOR: f64 = 2.0;

/// What each flight's cost is divided by before the costs combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Normalise {
    /// Flight costs as they are (the default).
    #[default]
    None,
    /// Each flight's cost over the start gains' cost on the same flight, so
    /// that the noisiest flights do not decide the combination alone.
    Start,
}

impl Normalise {
    fn is_none(&self) -> bool {
        *self == Normalise::None
    }
}

/// Limits that make a candidate infeasible. With a `constraints` section, a
/// candidate that diverges on any flight, or breaks a limit on any flight,
/// ranks behind every feasible one (see [`INFEASIBLE`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constraints {
    /// Largest |φ| or |θ| a flight may reach, rad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tilt: Option<f64>,
    /// Largest position error on any axis, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_position_error: Option<f64>,
    /// Largest share of control steps with a rotor command at its limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_saturation: Option<f64>,
}

/// The floor of the infeasible band: an infeasible candidate's cost is
/// `INFEASIBLE·(1 + share of its flights that failed)`, and a feasible
/// candidate's cost is capped just below `INFEASIBLE`, so feasible beats
/// infeasible for every optimiser, which sees one number, and among
/// infeasible ones fewer failed flights rank first.
pub const INFEASIBLE: f64 = 1e9;

/// Where feasible costs are capped.
const FEASIBLE_CAP: f64 = 0.999 * INFEASIBLE;

/// The validation set of an objective: scenario entries (with draws) and
/// their own seed. Without one, runs use the built-in stress set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationSpec {
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    #[serde(default)]
    pub seed: u64,
    pub scenarios: Vec<serde_json::Value>,
}

/// The built-in stress set (`objectives/stress.json`): at least 32 flights
/// covering noise, motor lag, saturation, payload, inertia errors and gusts.
pub const STRESS_SET: &str = include_str!("../../objectives/stress.json");

/// Default optimiser settings of an objective; the command line overrides them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimizerDefaults {
    /// Default cmaes, or nsga2 for an objective with `objectives`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<OptimizerKind>,
    #[serde(deserialize_with = "budget")]
    pub budget: usize,
    #[serde(deserialize_with = "super::whole::u64")]
    pub seed: u64,
    /// CMA-ES's strategy, pinned (default: the build's
    /// [`Cmaes::DEFAULT_STRATEGY`](crate::optim::Cmaes::DEFAULT_STRATEGY));
    /// only with a CMA-ES optimiser, and dropped when a run picks another.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cmaes_strategy: Option<crate::optim::CmaesStrategy>,
}

impl Default for OptimizerDefaults {
    fn default() -> Self {
        Self {
            name: None,
            budget: 2000,
            seed: 0,
            cmaes_strategy: None,
        }
    }
}

/// The field a serde error names (its path, `""` for the top level) and
/// its message. Every object of an objective is a struct with named
/// fields, so a key `""` is an unknown field, the path's last segment, and
/// names nothing (the path read "" or "optimizer."): the object holding it
/// is named instead, as for gains files.
pub(super) fn field_and_message(
    e: &serde_path_to_error::Error<serde_json::Error>,
) -> (String, String) {
    let path = e.path().to_string();
    let message = e.inner().to_string();
    let empty_key = matches!(
        e.path().iter().next_back(),
        Some(serde_path_to_error::Segment::Map { key }) if key.is_empty()
    );
    let (field, message) = if empty_key {
        let holder = path.strip_suffix('.').unwrap_or(&path).to_owned();
        let message = match message.strip_prefix("unknown field ``, ") {
            Some(expected) => format!("has a field with an empty name; {expected}"),
            None => format!("has a field with an empty name: {message}"),
        };
        (holder, message)
    } else {
        (path, message)
    };
    let field = if field == "." { String::new() } else { field };
    (field, message)
}

/// `optimizer.budget`: from 1 to [`MAX_BUDGET`] evaluations.
fn budget<'de, D: serde::Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    super::whole::usize_in(d, 1, MAX_BUDGET)
}

/// The file's optimiser, or cmaes (nsga2 with `objectives`).
fn default_optimizer(file: &ObjectiveFile) -> OptimizerKind {
    file.optimizer
        .name
        .unwrap_or(if file.objectives.is_empty() {
            OptimizerKind::Cmaes
        } else {
            OptimizerKind::Nsga2
        })
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

fn default_controller() -> ControllerKind {
    ControllerKind::Iasmc
}

/// The objective file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveFile {
    /// An identifier: `[a-z0-9_-]`, 1 to 64 characters.
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default = "default_controller")]
    pub controller: ControllerKind,
    /// Scenario objects (a built-in by name, or declared from parts), whose
    /// numbers may be distributions: see [`super::draws`].
    pub scenarios: Vec<serde_json::Value>,
    /// Seed of the scenario draws (ChaCha8); default 0.
    #[serde(
        default,
        skip_serializing_if = "is_zero",
        deserialize_with = "super::whole::u64"
    )]
    pub seed: u64,
    #[serde(default)]
    pub combine: Combine,
    /// The CVaR share, in (0, 1]; only with `"combine": "cvar"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    #[serde(default, skip_serializing_if = "Normalise::is_none")]
    pub normalise: Normalise,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constraints: Option<Constraints>,
    /// The held-out validation set; default the built-in stress set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<ValidationSpec>,
    #[serde(default)]
    pub cost: CostWeights,
    /// Two or three objectives for a trade-off (Pareto) run instead of one
    /// cost; empty for a single-cost run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub objectives: Vec<ObjectiveSpec>,
    pub space: Vec<ParameterSpec>,
    /// The starting point as a (partial) gains file; default the paper's gains.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<serde_json::Value>,
    #[serde(default)]
    pub optimizer: OptimizerDefaults,
    /// Racing: stop flying a candidate's remaining flights once its partial
    /// cost shows it loses where the optimiser looks (off by default; see
    /// `optim::Race` and the README).
    #[serde(default)]
    pub early_stop: bool,
}

/// Largest scenario weight and cost weight (`w_tv`, `w_ise_att`): with
/// every flight's cost at most 2e6 (divergence) and at most
/// [`crate::api::limits`]-independent numbers of scenarios, a weighted sum
/// stays far from overflowing (1e308 twice overflowed to ∞ and a cost of 0).
pub const MAX_WEIGHT: f64 = 1e6;
/// Largest `optimizer.budget` (evaluations): the optimisers add population
/// sizes and counts to it, which must not wrap.
pub const MAX_BUDGET: usize = 1_000_000_000;

/// An invalid objective, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ObjectiveError {
    pub field: String,
    pub message: String,
}

fn oerr(field: impl Into<String>, message: impl Into<String>) -> ObjectiveError {
    ObjectiveError {
        field: crate::names::one_line(field.into()),
        message: crate::names::one_line(message.into()),
    }
}

/// "an array", "a string", ...: what a JSON value is, for messages.
pub(crate) fn json_kind(v: &serde_json::Value) -> &'static str {
    use serde_json::Value;
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// The objectives shipped in `objectives/`, embedded so that the binary
/// finds them from any directory.
pub const BUILTIN: [(&str, &str); 6] = [
    ("paper", include_str!("../../objectives/paper.json")),
    ("realistic", include_str!("../../objectives/realistic.json")),
    ("asmc", include_str!("../../objectives/asmc.json")),
    ("robust", include_str!("../../objectives/robust.json")),
    ("pareto", include_str!("../../objectives/pareto.json")),
    (
        "pareto-asmc",
        include_str!("../../objectives/pareto-asmc.json"),
    ),
];

/// The text of a shipped objective.
pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Is `s` a valid objective or job name (`[a-z0-9_-]{1,64}`)?
pub fn is_identifier(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

/// One flight of an objective, ready to simulate.
#[derive(Debug, Clone)]
pub struct FlightRun {
    /// The flight with the start gains; evaluation swaps the gains in.
    pub cfg: SimConfig,
    /// Its weight: the entry's weight over its draws.
    pub weight: f64,
    /// Index of the scenario entry it was drawn from.
    pub group: usize,
    pub label: String,
}

/// The most memory an objective's recorded measurement errors take (96
/// bytes a flight-step: a 30 s flight takes 2.9 MB). Flights past it draw
/// their errors each time, as flights without a recording do.
pub const NOISE_RECORDING_BUDGET: usize = 128 << 20;

/// A validated objective, ready to evaluate gains.
#[derive(Debug, Clone)]
pub struct Objective {
    pub file: ObjectiveFile,
    pub space: SearchSpace,
    pub start: Gains,
    /// Every flight, entries in order and each entry's draws in order.
    pub runs: Vec<FlightRun>,
    /// The validation flights (the objective's section or the stress set).
    pub validation: Vec<FlightRun>,
    /// The start gains' cost on each flight, for `"normalise": "start"`:
    /// computed at the first evaluation, not while validating a request.
    start_costs: std::sync::OnceLock<Vec<f64>>,
    /// The measurement errors of each flight with noise, recorded at its
    /// first flight and replayed by every later one (the same bits; see
    /// `sim::noise`): `None` for flights without noise and past
    /// [`NOISE_RECORDING_BUDGET`]. Shared by clones.
    recorded_noise: Arc<[Option<OnceLock<RecordedNoise>>]>,
    /// How many flights fly in lockstep ([`Lanes::current`] unless set):
    /// a matter of speed only, results are the same bits at any width.
    pub lanes: Lanes,
}

/// One scenario's part of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioOutcome {
    /// The scenario's name, with `#seed` when the objective lists it more
    /// than once.
    pub label: String,
    pub weight: f64,
    pub result: RunResult,
}

/// The cost of one gains set and its breakdown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub cost: f64,
    /// The flights evaluated, in objective order. With early stopping
    /// (racing) a losing candidate has fewer than the objective lists.
    pub scenarios: Vec<ScenarioOutcome>,
    /// False when early stopping cut the evaluation short.
    pub complete: bool,
    /// False when a constraint of the objective failed on some flight.
    #[serde(default = "yes")]
    pub feasible: bool,
}

fn yes() -> bool {
    true
}

/// A candidate's flights so far in a race, by flight index (`None`: not
/// flown yet).
#[derive(Debug, Clone, Default)]
pub struct Heat(Vec<Option<ScenarioOutcome>>);

impl Heat {
    /// Each flight's cost so far, NaN where not flown, in objective order.
    pub fn costs(&self) -> Vec<f64> {
        self.0
            .iter()
            .map(|o| o.as_ref().map_or(f64::NAN, |o| o.result.metrics.cost))
            .collect()
    }
}

/// The flown flights of `slots` with their indices, in objective order.
fn flown(
    slots: &[Option<ScenarioOutcome>],
) -> impl Iterator<Item = (usize, &ScenarioOutcome)> + Clone {
    slots
        .iter()
        .enumerate()
        .filter_map(|(i, o)| o.as_ref().map(|o| (i, o)))
}

/// One candidate in [`Objective::evaluate_many`].
struct Race {
    gains: Gains,
    /// Stop once the partial cost exceeds this...
    bound: f64,
    /// ...with at least this many flights flown (a probe's depth).
    depth: usize,
    slots: Vec<Option<ScenarioOutcome>>,
    /// The flights still to fly, in race order; `next` indexes the first.
    todo: Vec<usize>,
    next: usize,
    /// The partial cost and feasibility where it stopped.
    stopped: Option<(f64, bool)>,
    /// Not finished when the batch was cancelled.
    cancelled: bool,
}

/// How far a raced evaluation went ([`Objective::evaluate_from`]).
#[derive(Debug, Clone)]
pub enum Raced {
    /// Every flight flown.
    Complete(Evaluation),
    /// Stopped: `bound` is a lower bound of the cost, above the bound the
    /// race set; `heat` resumes it.
    Stopped {
        bound: f64,
        feasible: bool,
        heat: Heat,
    },
}

impl Objective {
    /// The gains at point `u` of the search space's unit box, as the
    /// optimisers evaluate them: the start itself at the start's point (the
    /// unit-box round trip of a log scale is not exact), the box point
    /// applied to the start elsewhere.
    pub fn gains_at(&self, u: &[f64]) -> Gains {
        if u == self.space.unit_of(&self.start).as_slice() {
            self.start
        } else {
            self.space.apply(&self.start, u)
        }
    }

    /// Parse and validate an objective file's text.
    pub fn from_json(text: &str) -> Result<Self, ObjectiveError> {
        let value = crate::json::from_str(text).map_err(|e| match e {
            crate::json::Error::Syntax(e) => oerr("objective", format!("not valid JSON: {e}")),
            crate::json::Error::Value { path, problem } => oerr(
                if path.is_empty() {
                    "objective".into()
                } else {
                    path
                },
                problem.message(),
            ),
        })?;
        Self::from_value(&value)
    }

    /// Validate an objective given as a JSON value (inline in a request).
    pub fn from_value(value: &serde_json::Value) -> Result<Self, ObjectiveError> {
        // serde would read the struct from an array too, positionally, and
        // say "invalid length 0, expected struct ObjectiveFile".
        if !value.is_object() {
            return Err(oerr(
                "objective",
                format!("must be a JSON object, got {}", json_kind(value)),
            ));
        }
        let file: ObjectiveFile = serde_path_to_error::deserialize(value).map_err(|e| {
            let (field, message) = field_and_message(&e);
            oerr(
                if field.is_empty() {
                    "objective".into()
                } else {
                    field
                },
                message,
            )
        })?;
        Self::from_file(file)
    }

    pub fn from_file(file: ObjectiveFile) -> Result<Self, ObjectiveError> {
        if !is_identifier(&file.name) {
            return Err(oerr(
                "name",
                format!(
                    "'{}' is not an identifier: use 1 to 64 of a-z, 0-9, _ and -",
                    file.name
                ),
            ));
        }
        if file.scenarios.is_empty() {
            return Err(oerr("scenarios", "must list at least one scenario"));
        }
        let w = &file.cost;
        for (name, v) in [("cost.w_tv", w.w_tv), ("cost.w_ise_att", w.w_ise_att)] {
            if !(v.is_finite() && (0.0..=MAX_WEIGHT).contains(&v)) {
                return Err(oerr(
                    name,
                    format!("is {v}, must be a number from 0 to {MAX_WEIGHT:e}"),
                ));
            }
        }
        // Read from JSON, `budget` already checked this; an ObjectiveFile
        // built in code has not been read.
        let budget = file.optimizer.budget;
        if !(1..=MAX_BUDGET).contains(&budget) {
            return Err(oerr(
                "optimizer.budget",
                format!("is {budget}, must be a whole number from 1 to {MAX_BUDGET}"),
            ));
        }
        let kind = default_optimizer(&file);
        if let Some(strategy) = file.optimizer.cmaes_strategy
            && kind.restarts().is_none()
        {
            return Err(oerr(
                "optimizer.cmaes_strategy",
                format!(
                    "is {strategy}, a CMA-ES strategy, but the objective's optimiser is {kind}; it applies to {}",
                    OptimizerKind::cmaes_names()
                ),
            ));
        }
        // Scenarios first: they come first in the file, and their errors
        // are the likelier ones.
        let mut runs = Self::flights(
            &file,
            &file.scenarios,
            file.seed,
            "scenarios",
            &Gains::paper(),
        )?;
        let space =
            SearchSpace::from_specs(&file.space, "space").map_err(|e| oerr(e.field, e.message))?;
        let start = match &file.start {
            None => Gains::paper(),
            Some(v) => Gains::from_value(v).map_err(|e| {
                oerr(
                    if e.field == "gains" {
                        "start".to_string()
                    } else {
                        format!("start.{}", e.field)
                    },
                    e.message,
                )
            })?,
        };
        space
            .check_inside(&start, "start")
            .map_err(|e| oerr(e.field, e.message))?;

        if file.combine == Combine::Cvar {
            match file.alpha {
                Some(a) if a > 0.0 && a <= 1.0 => {}
                Some(a) => return Err(oerr("alpha", format!("is {a}, must be in (0, 1]"))),
                None => {
                    return Err(oerr(
                        "alpha",
                        "is missing: \"combine\": \"cvar\" needs the share alpha in (0, 1]",
                    ));
                }
            }
        } else if file.alpha.is_some() {
            return Err(oerr("alpha", "is only used with \"combine\": \"cvar\""));
        }
        if let Some(c) = &file.constraints {
            for (name, v, hi) in [
                ("constraints.max_tilt", c.max_tilt, 1.2),
                ("constraints.max_position_error", c.max_position_error, 20.0),
                ("constraints.max_saturation", c.max_saturation, 1.0),
            ] {
                if let Some(v) = v
                    && !(v.is_finite() && v > 0.0 && v <= hi)
                {
                    return Err(oerr(name, format!("is {v}, must be in (0, {hi}]")));
                }
            }
        }
        Self::check_objectives(&file)?;
        for r in &mut runs {
            r.cfg.gains = start;
        }
        let validation = match &file.validation {
            Some(v) => Self::flights(&file, &v.scenarios, v.seed, "validation.scenarios", &start)?,
            None => {
                let v: ValidationSpec =
                    serde_json::from_str(STRESS_SET).expect("the stress set parses");
                Self::flights(&file, &v.scenarios, v.seed, "stress set", &start)
                    .expect("the stress set is valid")
            }
        };
        Ok(Self {
            file,
            space,
            start,
            validation,
            start_costs: std::sync::OnceLock::new(),
            recorded_noise: Self::noise_slots(&runs),
            runs,
            lanes: Lanes::current(),
        })
    }

    /// A slot for the recording of each flight with noise, in objective
    /// order while the recordings fit in [`NOISE_RECORDING_BUDGET`].
    fn noise_slots(runs: &[FlightRun]) -> Arc<[Option<OnceLock<RecordedNoise>>]> {
        let mut bytes = 0;
        runs.iter()
            .map(|r| {
                r.cfg.scenario.noise?;
                bytes += RecordedNoise::bytes(r.cfg.steps());
                (bytes <= NOISE_RECORDING_BUDGET).then(OnceLock::new)
            })
            .collect()
    }

    /// Flight `i`'s config with `gains`, its noise replayed if recorded.
    fn flight_config(&self, i: usize, gains: &Gains) -> SimConfig {
        let mut cfg = self.runs[i].cfg.clone();
        cfg.gains = *gains;
        if let Some(slot) = &self.recorded_noise[i]
            && let Some(spec) = &cfg.scenario.noise
        {
            let recorded =
                slot.get_or_init(|| RecordedNoise::record(spec, cfg.dt, cfg.seed, cfg.steps()));
            cfg.recorded_noise = Some(recorded.clone());
        }
        cfg
    }

    /// The `objectives` section and what it rules out.
    fn check_objectives(file: &ObjectiveFile) -> Result<(), ObjectiveError> {
        let n = file.objectives.len();
        if n == 0 {
            if let Some(kind) = file.optimizer.name
                && matches!(kind, OptimizerKind::SmsEmoa)
            {
                return Err(oerr(
                    "optimizer.name",
                    "sms-emoa needs \"objectives\" (two or three)",
                ));
            }
            return Ok(());
        }
        if !(2..=3).contains(&n) {
            return Err(oerr(
                "objectives",
                format!("lists {n}; give 2 or 3 (or leave it out for a single cost)"),
            ));
        }
        for (i, o) in file.objectives.iter().enumerate() {
            let field = |f: &str| format!("objectives[{i}].{f}");
            let combine = o.combine.unwrap_or(file.combine);
            let alpha = o.alpha.or(file.alpha);
            match (combine, alpha) {
                (Combine::Cvar, Some(a)) if a > 0.0 && a <= 1.0 => {}
                (Combine::Cvar, Some(a)) => {
                    return Err(oerr(field("alpha"), format!("is {a}, must be in (0, 1]")));
                }
                (Combine::Cvar, None) => {
                    return Err(oerr(
                        field("alpha"),
                        "is missing: \"combine\": \"cvar\" needs the share alpha in (0, 1]",
                    ));
                }
                (_, _) if o.alpha.is_some() => {
                    return Err(oerr(
                        field("alpha"),
                        "is only used with \"combine\": \"cvar\"",
                    ));
                }
                _ => {}
            }
            if let Some(r) = o.reference
                && !(r.is_finite() && r > 0.0 && r <= 1e12)
            {
                return Err(oerr(
                    field("reference"),
                    format!("is {r}, must be a number > 0 and at most 1e12"),
                ));
            }
            // A metric names its column in pareto.json, pareto.csv and the
            // pick rules, so it may appear once: two objectives of one metric
            // (the same, or its mean against its worst flight) could not be
            // told apart there.
            if let Some(j) = file.objectives[..i]
                .iter()
                .position(|p| p.metric == o.metric)
            {
                return Err(oerr(
                    field("metric"),
                    format!(
                        "{} is objectives[{j}] already; each objective needs a metric of its own",
                        o.metric.name()
                    ),
                ));
            }
        }
        if file.early_stop {
            return Err(oerr(
                "early_stop",
                "racing compares one cost; it cannot be used with \"objectives\"",
            ));
        }
        if file.normalise != Normalise::None {
            return Err(oerr(
                "normalise",
                "applies to the single cost; it cannot be used with \"objectives\"",
            ));
        }
        if let Some(kind) = file.optimizer.name
            && !crate::optim::pareto::MULTI_KINDS.contains(&kind)
        {
            return Err(oerr(
                "optimizer.name",
                format!(
                    "{kind} optimises one cost; with \"objectives\" use nsga2, sms-emoa or random"
                ),
            ));
        }
        Ok(())
    }

    /// Is this a trade-off (multi-objective) objective?
    pub fn is_multi(&self) -> bool {
        !self.file.objectives.is_empty()
    }

    /// The optimiser a run uses unless told otherwise.
    pub fn default_optimizer(&self) -> OptimizerKind {
        default_optimizer(&self.file)
    }

    /// The objectives' names: their metrics', each of which appears once.
    pub fn objective_labels(&self) -> Vec<String> {
        self.file
            .objectives
            .iter()
            .map(|o| o.metric.name().to_string())
            .collect()
    }

    /// The trade-off evaluation of `gains`: the full evaluation (every
    /// flight, in parallel) and its objectives and violation. A flight that
    /// diverges, or breaks a limit of `constraints`, makes the candidate
    /// infeasible; the violation is the mean over flights of
    /// `1 + (1 − t_f/T)` for each failing flight, so that of two infeasible
    /// candidates the one failing fewer flights, and later, ranks first.
    pub fn evaluate_multi(&self, gains: &Gains) -> (Evaluation, crate::optim::pareto::Costs) {
        let eval = self.evaluate(gains, None);
        let total_weight: f64 = self.runs.iter().map(|r| r.weight).sum();
        let n = eval.scenarios.len().max(1) as f64;
        let violation = eval
            .scenarios
            .iter()
            .filter(|o| o.result.metrics.diverged || self.violates(&o.result.metrics))
            .map(|o| {
                let m = &o.result.metrics;
                let duration = self
                    .runs
                    .iter()
                    .find(|r| r.label == o.label)
                    .map_or(m.t_f.max(f64::MIN_POSITIVE), |r| r.cfg.duration);
                1.0 + (1.0 - m.t_f / duration).clamp(0.0, 1.0)
            })
            .sum::<f64>()
            / n;
        let values = self
            .file
            .objectives
            .iter()
            .map(|o| {
                let costs: Vec<(f64, f64)> = eval
                    .scenarios
                    .iter()
                    .map(|s| (s.weight, o.metric.of(&s.result.metrics)))
                    .collect();
                let kind = o.combine.unwrap_or(self.file.combine);
                let alpha = o.alpha.or(self.file.alpha).unwrap_or(1.0);
                combine_with(kind, alpha, &costs, total_weight)
            })
            .collect();
        (eval, crate::optim::pareto::Costs { values, violation })
    }

    /// The flights of a list of scenario entries, with this objective's
    /// controller, cost weights and start gains.
    fn flights(
        file: &ObjectiveFile,
        entries: &[serde_json::Value],
        seed: u64,
        field: &str,
        start: &Gains,
    ) -> Result<Vec<FlightRun>, ObjectiveError> {
        let flights = super::draws::draw_flights(entries, seed, field)
            .map_err(|e| oerr(e.field, e.message))?;
        flights
            .into_iter()
            .map(|f| {
                let mut cfg = SimConfig::new(f.scenario.name, file.controller);
                cfg.duration = f.scenario.duration;
                cfg.scenario = f.scenario;
                cfg.seed = f.seed;
                cfg.weights = file.cost;
                cfg.gains = *start;
                cfg.validate()
                    .map_err(|m| oerr(format!("{field}[{}]", f.group), m))?;
                Ok(FlightRun {
                    cfg,
                    weight: f.weight,
                    group: f.group,
                    label: f.label,
                })
            })
            .collect()
    }

    /// The objective's flights as scenario objects (`scenarios.json`).
    pub fn flight_specs(runs: &[FlightRun]) -> Vec<crate::sim::scenario::ScenarioSpec> {
        runs.iter()
            .map(|r| crate::sim::scenario::ScenarioSpec {
                label: Some(r.label.clone()),
                weight: Some(r.weight),
                ..r.cfg.scenario.to_spec(r.cfg.seed)
            })
            .collect()
    }

    pub fn name(&self) -> &str {
        &self.file.name
    }

    /// Simulated seconds per evaluation (the sum over flights).
    pub fn sim_seconds(&self) -> f64 {
        self.runs.iter().map(|r| r.cfg.duration).sum()
    }

    /// Labels of the flights, unique within the objective.
    pub fn labels(&self) -> Vec<String> {
        self.runs.iter().map(|r| r.label.clone()).collect()
    }

    /// Does the objective rank by feasibility (it has `constraints`)?
    pub fn constrained(&self) -> bool {
        self.file.constraints.is_some()
    }

    /// Does this flight break a constraint of the objective?
    fn violates(&self, m: &crate::metrics::RunMetrics) -> bool {
        let Some(c) = &self.file.constraints else {
            return false;
        };
        m.diverged
            || c.max_tilt.is_some_and(|v| m.max_tilt > v)
            || c.max_position_error
                .is_some_and(|v| m.max.x.max(m.max.y).max(m.max.z) > v)
            || c.max_saturation.is_some_and(|v| m.saturation > v)
    }

    /// The start gains' cost on each flight (for normalisation).
    fn start_costs(&self) -> &[f64] {
        self.start_costs.get_or_init(|| {
            let cfgs: Vec<SimConfig> = (0..self.runs.len())
                .map(|i| self.flight_config(i, &self.start))
                .collect();
            simulate_all(&cfgs, self.lanes)
                .into_iter()
                .map(|r| r.metrics.cost)
                .collect()
        })
    }

    /// The cost of one flight as the combination sees it.
    fn flight_cost(&self, i: usize, o: &ScenarioOutcome) -> f64 {
        let c = o.result.metrics.cost;
        match self.file.normalise {
            Normalise::None => c,
            Normalise::Start => c / self.start_costs()[i].max(f64::MIN_POSITIVE),
        }
    }

    /// Combines flight costs `(weight, cost)`; missing flights count as cost
    /// 0, so for a partial list the result is a lower bound of the full one
    /// (every combination is non-decreasing in each flight's cost, and
    /// costs are >= 0).
    fn combine(&self, costs: &[(f64, f64)], total_weight: f64) -> f64 {
        combine_with(
            self.file.combine,
            self.file.alpha.unwrap_or(1.0),
            costs,
            total_weight,
        )
    }

    /// The cost of `gains` and its breakdown: every flight, in parallel. With
    /// `bound`, the same as [`Self::evaluate_from`] from no flights, in
    /// objective order.
    pub fn evaluate(&self, gains: &Gains, bound: Option<f64>) -> Evaluation {
        match bound {
            Some(bound) => {
                let order: Vec<usize> = (0..self.runs.len()).collect();
                match self.evaluate_from(gains, Until::Above(bound), &order, Heat::default()) {
                    Raced::Complete(e) => e,
                    Raced::Stopped {
                        bound,
                        feasible,
                        heat,
                    } => Evaluation {
                        cost: bound,
                        scenarios: heat.0.into_iter().flatten().collect(),
                        complete: false,
                        feasible,
                    },
                }
            }
            None => {
                // The flights are independent: fly them in parallel, four
                // in lockstep where they can (combined in objective order,
                // so the cost depends on neither the thread count nor the
                // lanes).
                let all: Vec<usize> = (0..self.runs.len()).collect();
                let scenarios = self.fly(&all, gains);
                let (cost, feasible) = self.score(scenarios.iter().enumerate());
                Evaluation {
                    cost,
                    scenarios,
                    complete: true,
                    feasible,
                }
            }
        }
    }

    /// Racing: flies the flights `heat` lacks (this candidate's flights so
    /// far, from an evaluation that stopped) one by one in `order` (a
    /// permutation of the flights; see [`Self::race_order`]), and stops once
    /// the partial cost, a lower bound of the full one whatever the order,
    /// exceeds the bound of `until` (so a flight that fails a constraint, or
    /// diverges, ends it at once whenever the bound is a feasible cost), or,
    /// with [`Until::FirstStage`], after the first [`Self::probe_depth`]
    /// flights (or the first that fails a constraint). A complete evaluation
    /// is combined in objective order, so its cost does not depend on the
    /// order either. Without `early_stop` in the objective, every flight is
    /// flown.
    pub fn evaluate_from(&self, gains: &Gains, until: Until, order: &[usize], heat: Heat) -> Raced {
        let never = std::sync::atomic::AtomicBool::new(false);
        let mut one = self.evaluate_many(vec![(*gains, until, heat)], order, &never);
        one.pop().flatten().expect("one candidate, not cancelled")
    }

    /// [`Self::evaluate_from`] of several candidates at once, each with its
    /// own bound and heat; each outcome is what that candidate alone would
    /// give. Their flights fly together, round by round (each live
    /// candidate's next few in `order`), so that lanes fill with the same
    /// flight of several candidates ("many candidates, one flight") as well
    /// as with one candidate's several flights. Once `cancel` is set (it is
    /// checked before each round), the candidates not finished are `None`.
    pub fn evaluate_many(
        &self,
        candidates: Vec<(Gains, Until, Heat)>,
        order: &[usize],
        cancel: &std::sync::atomic::AtomicBool,
    ) -> Vec<Option<Raced>> {
        let n = self.runs.len();
        debug_assert!(order.len() == n && order.iter().all(|&i| i < n));
        if self.file.normalise == Normalise::Start {
            self.start_costs();
        }
        let mut races: Vec<Race> = candidates
            .into_iter()
            .map(|(gains, until, heat)| {
                let (bound, depth) = match until {
                    Until::Above(bound) => (bound, 0),
                    Until::FirstStage => (f64::NEG_INFINITY, self.probe_depth()),
                };
                let mut slots = heat.0;
                slots.resize(n, None);
                let todo = order
                    .iter()
                    .copied()
                    .filter(|&i| slots[i].is_none())
                    .collect();
                Race {
                    gains,
                    bound,
                    depth,
                    slots,
                    todo,
                    next: 0,
                    stopped: None,
                    cancelled: false,
                }
            })
            .collect();
        // A round flies about `threads × lanes` flights (at least one of
        // each live candidate), so that even a candidate left alone uses
        // every core. The bound is checked after each flight in order, and
        // flights past the one that stops a candidate are dropped, so what
        // is returned depends on neither the rounds, the thread count nor
        // the lanes.
        let round = rayon::current_num_threads().max(1) * self.lanes.width();
        loop {
            let live: Vec<usize> = (0..races.len())
                .filter(|&c| races[c].stopped.is_none() && races[c].next < races[c].todo.len())
                .collect();
            if live.is_empty() {
                break;
            }
            if cancel.load(std::sync::atomic::Ordering::Relaxed) {
                for &c in &live {
                    races[c].cancelled = true;
                }
                break;
            }
            let each = round.div_ceil(live.len());
            let flights: Vec<(usize, usize)> = live
                .iter()
                .flat_map(|&c| {
                    let r = &races[c];
                    r.todo[r.next..].iter().take(each).map(move |&i| (c, i))
                })
                .collect();
            let cfgs: Vec<SimConfig> = flights
                .iter()
                .map(|&(c, i)| self.flight_config(i, &races[c].gains))
                .collect();
            for (&(c, i), result) in flights.iter().zip(simulate_all(&cfgs, self.lanes)) {
                let r = &mut races[c];
                if r.stopped.is_some() {
                    continue;
                }
                r.slots[i] = Some(self.outcome(i, result));
                r.next += 1;
                let left = r.todo.len() - r.next;
                // A flight failing a constraint puts the partial cost in the
                // infeasible band, above any bound a feasible cost set.
                let (partial, feasible) = self.score(flown(&r.slots));
                let deep = n - left >= r.depth || !feasible;
                if self.file.early_stop && partial > r.bound && left > 0 && deep {
                    r.stopped = Some((partial, feasible));
                }
            }
        }
        races
            .into_iter()
            .map(|r| {
                if r.cancelled {
                    return None;
                }
                Some(match r.stopped {
                    Some((bound, feasible)) => Raced::Stopped {
                        bound,
                        feasible,
                        heat: Heat(r.slots),
                    },
                    None => {
                        let scenarios: Vec<ScenarioOutcome> =
                            r.slots.into_iter().flatten().collect();
                        let (cost, feasible) = self.score(scenarios.iter().enumerate());
                        Raced::Complete(Evaluation {
                            cost,
                            scenarios,
                            complete: true,
                            feasible,
                        })
                    }
                })
            })
            .collect()
    }

    /// How many flights a race's first stage flies (hardest first, see
    /// [`Self::race_order`]): as many as a CVaR's tail holds, `⌈α·n⌉`, whose
    /// costs alone nearly decide it; one for a max; a quarter of them for a
    /// mean. On `robust` (CVaR of 4 flights in 16) probes of 1, 3, 4, 6 and 8
    /// flights flew 6952, 6531, 6475, 6622 and 6800 flights at budget 600.
    pub fn probe_depth(&self) -> usize {
        let n = self.runs.len();
        let share = match self.file.combine {
            Combine::Cvar => self.file.alpha.unwrap_or(1.0),
            Combine::Max => 0.0,
            Combine::Mean => 0.25,
        };
        ((share * n as f64).ceil() as usize).clamp(1, n.max(1))
    }

    /// Each flight's cost in `eval` as the combination sees it (relative to
    /// the start's when the objective normalises), in objective order.
    pub fn flight_costs(&self, eval: &Evaluation) -> Vec<f64> {
        eval.scenarios
            .iter()
            .enumerate()
            .map(|(i, o)| self.flight_cost(i, o))
            .collect()
    }

    /// The order in which racing flies a candidate's flights: hardest first,
    /// by the mean of `costs` (each a complete evaluation's
    /// [`Self::flight_costs`], say of the best candidates so far), ties in
    /// objective order. Good candidates share their hard flights, so a
    /// losing candidate's lower bound rises fastest this way: a CVaR's worst
    /// flights come first, and a flight likely to diverge ends it at once.
    /// With no evaluations, objective order.
    pub fn race_order<'c>(&self, costs: impl IntoIterator<Item = &'c [f64]>) -> Vec<usize> {
        let n = self.runs.len();
        let mut mean = vec![0.0; n];
        let mut count = 0usize;
        for c in costs {
            for (m, v) in mean.iter_mut().zip(c) {
                *m += v;
            }
            count += 1;
        }
        let mut order: Vec<usize> = (0..n).collect();
        if count > 0 {
            order.sort_by(|&a, &b| mean[b].total_cmp(&mean[a]).then(a.cmp(&b)));
        }
        order
    }

    /// Flights `which` of the objective with `gains`, in that order (in
    /// parallel, four in lockstep where they can: [`simulate_all`]).
    fn fly(&self, which: &[usize], gains: &Gains) -> Vec<ScenarioOutcome> {
        let cfgs: Vec<SimConfig> = which
            .iter()
            .map(|&i| self.flight_config(i, gains))
            .collect();
        which
            .iter()
            .zip(simulate_all(&cfgs, self.lanes))
            .map(|(&i, result)| self.outcome(i, result))
            .collect()
    }

    /// Flight `i`'s result as part of an evaluation.
    fn outcome(&self, i: usize, result: RunResult) -> ScenarioOutcome {
        ScenarioOutcome {
            label: self.runs[i].label.clone(),
            weight: self.runs[i].weight,
            result,
        }
    }

    /// The cost of the flights so far, `(index, outcome)` in objective order
    /// (a lower bound of the full cost: see [`Self::combine`]) and whether
    /// all of them met the constraints.
    fn score<'o>(
        &self,
        outcomes: impl Iterator<Item = (usize, &'o ScenarioOutcome)> + Clone,
    ) -> (f64, bool) {
        let n = self.runs.len();
        let total_weight: f64 = self.runs.iter().map(|r| r.weight).sum();
        let failed = outcomes
            .clone()
            .filter(|(_, o)| self.violates(&o.result.metrics))
            .count();
        if failed > 0 {
            return (INFEASIBLE * (1.0 + failed as f64 / n as f64), false);
        }
        let costs: Vec<(f64, f64)> = outcomes
            .map(|(i, o)| (o.weight, self.flight_cost(i, o)))
            .collect();
        let c = self.combine(&costs, total_weight);
        let c = if self.constrained() {
            c.min(FEASIBLE_CAP)
        } else {
            c
        };
        (c, true)
    }

    /// The objective as resolved (defaults filled in), for the run directory.
    pub fn resolved_json(&self) -> serde_json::Value {
        let mut file = self.file.clone();
        file.start = Some(serde_json::to_value(self.start).expect("gains serialise"));
        serde_json::to_value(&file).expect("objective serialises")
    }
}

/// Combines weighted values `(weight, value)` of flights by `kind`.
fn combine_with(kind: Combine, alpha: f64, costs: &[(f64, f64)], total_weight: f64) -> f64 {
    match kind {
        Combine::Mean => costs.iter().map(|(w, c)| w * c).sum::<f64>() / total_weight,
        Combine::Max => costs
            .iter()
            .map(|(_, c)| *c)
            .fold(f64::NEG_INFINITY, f64::max),
        Combine::Cvar => cvar(costs, total_weight, alpha),
    }
}

/// `CVaR_α` of weighted costs: the mean of the worst `α` share of the total
/// weight `total`, the flight on the boundary counted with the part of its
/// weight that fits. Weight missing from `costs` (flights not yet flown)
/// counts as cost 0.
pub fn cvar(costs: &[(f64, f64)], total: f64, alpha: f64) -> f64 {
    let mut sorted: Vec<(f64, f64)> = costs.to_vec();
    sorted.sort_by(|a, b| b.1.total_cmp(&a.1));
    let tail = alpha * total;
    let (mut left, mut sum) = (tail, 0.0);
    for (w, c) in sorted {
        if left <= 0.0 {
            break;
        }
        let take = w.min(left);
        sum += take * c;
        left -= take;
    }
    sum / tail
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"{
        "name": "small",
        "scenarios": [{"name": "nominal", "duration": 2}, {"name": "gusty", "duration": 2, "weight": 3}],
        "space": [{"path": "attitude.eps", "low": 0.001, "high": 0.5, "scale": "linear"}]
    }"#;

    fn err(text: &str) -> ObjectiveError {
        Objective::from_json(text).unwrap_err()
    }

    /// A key given twice is refused by its path: serde_json alone would
    /// fly the last value.
    #[test]
    fn a_key_given_twice_is_named_not_read_as_its_last_value() {
        let twice = SMALL.replace(
            r#""duration": 2}, {"#,
            r#""duration": 2, "duration": 30}, {"#,
        );
        assert_ne!(twice, SMALL);
        let e = err(&twice);
        assert_eq!(e.field, "scenarios[0].duration", "{e}");
        assert!(e.message.contains("twice"), "{e}");
        let e = err(r#"{"name": "a", "name": "b"}"#);
        assert_eq!(e.field, "name", "{e}");
        let e = err(r#"{"": 1, "": 2}"#);
        assert_eq!(e.field, "objective", "{e}");
        assert!(e.message.contains(r#"key "" twice"#), "{e}");
    }

    /// So is a number no double holds, which serde_json names by its line
    /// and column only.
    #[test]
    fn a_number_out_of_range_is_named_by_its_field() {
        let huge = SMALL.replace(r#""high": 0.5"#, r#""high": 5e400"#);
        assert_ne!(huge, SMALL);
        let e = err(&huge);
        assert_eq!(e.field, "space[0].high", "{e}");
        assert!(e.message.contains("out of range"), "{e}");
    }

    /// A metric appears once among a trade-off's objectives, however the
    /// second is combined: its name is its column in the front's files and
    /// in the pick rules.
    #[test]
    fn a_metric_is_one_objective_only() {
        let with = |objectives: &str| {
            Objective::from_json(&format!(
                r#"{{"name": "x", "scenarios": [{{"name": "nominal"}}, {{"name": "mass"}}], "combine": "mean", "objectives": {objectives}, "space": [{{"path": "fpid.kp", "low": 1, "high": 20}}]}}"#
            ))
        };
        for (repeat, field) in [
            (
                r#"[{"metric": "ise_pos"}, {"metric": "ise_pos"}]"#,
                "objectives[1].metric",
            ),
            (
                r#"[{"metric": "ise_pos"}, {"metric": "ise_pos", "reference": 1}]"#,
                "objectives[1].metric",
            ),
            (
                r#"[{"metric": "ise_pos"}, {"metric": "ise_pos", "combine": "max"}]"#,
                "objectives[1].metric",
            ),
            (
                r#"[{"metric": "tv_att"}, {"metric": "ise_pos"}, {"metric": "ise_pos", "combine": "cvar", "alpha": 1}]"#,
                "objectives[2].metric",
            ),
            // The entry's own mistake first.
            (
                r#"[{"metric": "ise_pos"}, {"metric": "ise_pos", "alpha": 0.3}]"#,
                "objectives[1].alpha",
            ),
        ] {
            let e = with(repeat).unwrap_err();
            assert_eq!(e.field, field, "{repeat}: {e}");
        }
        let e = with(r#"[{"metric": "ise_pos"}, {"metric": "ise_pos", "combine": "max"}]"#)
            .unwrap_err();
        assert!(
            e.message.contains("ise_pos is objectives[0] already"),
            "{e}"
        );
        assert!(with(r#"[{"metric": "ise_pos"}, {"metric": "tv_att", "combine": "max"}]"#).is_ok());
    }

    /// The budget's range holds for an objective built in code too, which
    /// the JSON reader's check never sees.
    #[test]
    fn a_file_built_in_code_gets_the_budget_range_too() {
        for budget in [0, MAX_BUDGET + 1] {
            let mut file = Objective::from_json(SMALL).unwrap().file;
            file.optimizer.budget = budget;
            let e = Objective::from_file(file).unwrap_err();
            assert_eq!(e.field, "optimizer.budget", "{budget}: {e}");
            assert!(e.message.contains("from 1 to 1000000000"), "{e}");
        }
    }

    #[test]
    fn defaults_fill_in() {
        let o = Objective::from_json(SMALL).unwrap();
        assert_eq!(o.file.controller, ControllerKind::Iasmc);
        assert_eq!(o.file.combine, Combine::Mean);
        assert_eq!(o.file.cost.w_tv, 2e-5);
        assert_eq!(o.default_optimizer(), OptimizerKind::Cmaes);
        assert_eq!(o.start, Gains::paper());
        assert_eq!(o.sim_seconds(), 4.0);
        assert_eq!(o.labels(), vec!["nominal", "gusty"]);
    }

    #[test]
    fn weighted_mean_and_max() {
        let o = Objective::from_json(SMALL).unwrap();
        let e = o.evaluate(&Gains::paper(), None);
        let (a, b) = (
            e.scenarios[0].result.metrics.cost,
            e.scenarios[1].result.metrics.cost,
        );
        assert!((e.cost - (a + 3.0 * b) / 4.0).abs() < 1e-15);
        let mut v: serde_json::Value = serde_json::from_str(SMALL).unwrap();
        v["combine"] = "max".into();
        let o = Objective::from_value(&v).unwrap();
        assert_eq!(o.evaluate(&Gains::paper(), None).cost, a.max(b));
    }

    #[test]
    fn early_stop_only_when_asked_and_only_for_losers() {
        let mut v: serde_json::Value = serde_json::from_str(SMALL).unwrap();
        let o = Objective::from_value(&v).unwrap();
        let full = o.evaluate(&Gains::paper(), Some(0.0));
        assert!(full.complete, "early stopping is off by default");
        v["early_stop"] = true.into();
        let o = Objective::from_value(&v).unwrap();
        let cut = o.evaluate(&Gains::paper(), Some(0.0));
        assert!(!cut.complete && cut.scenarios.len() == 1);
        assert!(cut.cost >= 0.0 && cut.cost <= full.cost);
        let kept = o.evaluate(&Gains::paper(), Some(1.0));
        assert!(kept.complete);
        assert_eq!(kept.cost, full.cost);
    }

    /// Found by the `objective_file` fuzz target: an unknown key with a
    /// newline in it made a two-line message.
    #[test]
    fn a_message_quoting_a_key_with_a_newline_is_one_line() {
        let text = r#"{"name": "x", "scenarios": [{"name": "gusty", "dur\nation": 4}],
                       "space": [{"path": "attitude.eps", "low": 0.001, "high": 0.5}]}"#;
        let e = Objective::from_json(text).unwrap_err();
        assert!(e.message.contains("unknown field"), "{e}");
        assert!(e.message.contains("dur\\nation"), "{e}");
        assert!(!e.to_string().contains('\n'), "{e}");
    }

    #[test]
    fn validation_names_the_field() {
        let e = err(r#"{"name": "x", "scenarios": [{"name": "windy"}], "space": []}"#);
        assert_eq!(e.field, "scenarios[0].name");
        assert!(e.message.contains("nominal"), "{e}");
        let e = err(r#"{"name": "x", "scenarios": [], "space": [], "extra": 1}"#);
        assert_eq!(e.field, "extra");
        let e = err(
            r#"{"name": "Bad Name", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 2}]}"#,
        );
        assert_eq!(e.field, "name");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 6, "high": 2}]}"#,
        );
        assert_eq!(e.field, "space[0].low[0]");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 6, "high": 20}]}"#,
        );
        assert_eq!(e.field, "start");
        assert!(e.message.contains("fpid.kp[x] = 5"), "{e}");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}], "optimizer": {"budget": 0}}"#,
        );
        assert_eq!(e.field, "optimizer.budget");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal", "duration": -1}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#,
        );
        assert_eq!(e.field, "scenarios[0].duration");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}], "optimizer": {"name": "bfgs"}}"#,
        );
        assert_eq!(e.field, "optimizer.name");
        for bad in [
            r#"{"name": "de", "cmaes_strategy": "tutorial"}"#,
            r#"{"cmaes_strategy": "passive"}"#,
        ] {
            let e = err(&format!(
                r#"{{"name": "x", "scenarios": [{{"name": "nominal"}}], "space": [{{"path": "fpid.kp", "low": 1, "high": 20}}], "optimizer": {bad}}}"#
            ));
            assert_eq!(e.field, "optimizer.cmaes_strategy", "{bad}: {e}");
        }
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}], "start": {"fpid": {"kp": [1]}}}"#,
        );
        assert_eq!(e.field, "start.fpid.kp");
    }

    #[test]
    fn no_accepted_number_can_overflow_a_sum_or_product() {
        // Two weights of 1e308 summed to ∞, and the cost came out 0.
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal", "weight": 1e308}, {"name": "mass", "weight": 1e308}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#,
        );
        assert_eq!(e.field, "scenarios[0].weight");
        assert!(e.message.contains("at most 1e6"), "{e}");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "cost": {"w_tv": 1e300}, "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#,
        );
        assert_eq!(e.field, "cost.w_tv");
        assert!(e.message.contains("1e6"), "{e}");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "optimizer": {"budget": 18446744073709551615}, "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#,
        );
        assert_eq!(e.field, "optimizer.budget");
        assert!(e.message.contains("from 1 to 1000000000"), "{e}");
        // Past what a u64 holds, the message is the budget's range still.
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "optimizer": {"budget": 1e30}, "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#,
        );
        assert_eq!(e.field, "optimizer.budget");
        assert!(e.message.contains("from 1 to 1000000000"), "{e}");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 1e300}]}"#,
        );
        assert_eq!(e.field, "space[0].high[0]");
        assert!(e.message.contains("1e9"), "{e}");
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "attitude.eps", "low": 1e-300, "high": 1, "scale": "log"}]}"#,
        );
        assert_eq!(e.field, "space[0].low[0]");
        assert!(e.message.contains("1e-9"), "{e}");
        // At the bounds, everything is accepted and finite.
        let o = Objective::from_json(
            r#"{"name": "x", "scenarios": [{"name": "nominal", "weight": 1e6, "duration": 86400}, {"name": "mass", "weight": 1e6, "duration": 86400}], "cost": {"w_tv": 1e6, "w_ise_att": 1e6}, "optimizer": {"budget": 1000000000}, "space": [{"path": "fpid.kp", "low": 1, "high": 1e9}]}"#,
        )
        .unwrap();
        let total: f64 = o.runs.iter().map(|r| r.weight).sum();
        assert!(total.is_finite());
        assert!((o.sim_seconds() * o.file.optimizer.budget as f64).is_finite());
    }

    #[test]
    fn integers_as_json_schema_sees_them() {
        let o = Objective::from_json(
            r#"{"name": "x", "scenarios": [{"name": "realistic", "seed": 3.0}], "optimizer": {"budget": 180.0, "seed": 1e1}, "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#,
        )
        .unwrap();
        assert_eq!(o.file.optimizer.budget, 180);
        assert_eq!(o.file.optimizer.seed, 10);
        assert_eq!(o.runs[0].cfg.seed, 3);
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "optimizer": {"budget": 1.5}, "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#,
        );
        assert_eq!(e.field, "optimizer.budget");
        assert!(e.message.contains("a whole number"), "{e}");
    }

    /// Found by `.ci/fuzz` (objective_file): a key "" was reported with an
    /// empty field name (the file's top level) or a field ending in `.`.
    #[test]
    fn an_empty_key_is_named_by_the_object_holding_it() {
        let base = r#""name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}]"#;
        for (text, field) in [
            (format!(r#"{{{base}, "": {{"seed": 4}}}}"#), "objective"),
            (format!(r#"{{"": 1, {base}}}"#), "objective"),
            (
                format!(r#"{{{base}, "optimizer": {{"name": "de", "": 2}}}}"#),
                "optimizer",
            ),
            (
                r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 20, "": 0}]}"#.to_owned(),
                "space[0]",
            ),
            (
                r#"{"name": "x", "scenarios": [{"name": "nominal", "": 0}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}]}"#.to_owned(),
                "scenarios[0]",
            ),
        ] {
            let e = err(&text);
            assert_eq!(e.field, field, "{text}: {e:?}");
            assert!(
                e.message.starts_with("has a field with an empty name; expected one of `"),
                "{text}: {e:?}"
            );
        }
    }

    #[test]
    fn a_file_that_is_not_an_object_says_what_it_is() {
        for (text, kind) in [
            ("[]", "an array"),
            ("[1, 2]", "an array"),
            ("\"paper\"", "a string"),
            ("null", "null"),
        ] {
            let e = err(text);
            assert_eq!(e.field, "objective", "{text}");
            assert_eq!(e.message, format!("must be a JSON object, got {kind}"));
        }
    }

    #[test]
    fn an_unknown_key_in_start_is_named_with_the_valid_ones() {
        let e = err(
            r#"{"name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}], "start": {"bogus": 1}}"#,
        );
        assert_eq!(e.field, "start.bogus");
        assert!(
            e.message
                .contains("unknown field `bogus`, expected one of `fpid`, `attitude`, `filter`"),
            "{e}"
        );
    }

    #[test]
    fn shipped_objectives_are_valid() {
        for (name, text) in BUILTIN {
            let o = Objective::from_json(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(o.name(), name);
        }
        let robust = Objective::from_json(builtin("robust").unwrap()).unwrap();
        assert!(robust.runs.len() >= 16);
        assert_eq!(robust.start, Gains::paper());
        assert!(robust.validation.len() >= 32);
        let paper = Objective::from_json(builtin("paper").unwrap()).unwrap();
        assert_eq!(paper.space.len(), 24);
        assert_eq!(paper.runs.len(), 3);
        let realistic = Objective::from_json(builtin("realistic").unwrap()).unwrap();
        assert_eq!(
            realistic.labels(),
            vec!["realistic#1", "realistic#2", "realistic#3"]
        );
    }

    /// `robust.json`'s envelope is flyable: its start, the paper's gains,
    /// diverges on none of its flights nor on the stress set's.
    #[test]
    fn the_paper_gains_fly_every_robust_and_stress_flight() {
        let robust = Objective::from_json(builtin("robust").unwrap()).unwrap();
        let flights: Vec<&FlightRun> = robust.runs.iter().chain(&robust.validation).collect();
        let cfgs: Vec<SimConfig> = flights.iter().map(|r| r.cfg.clone()).collect();
        let diverged: Vec<String> = simulate_all(&cfgs, Lanes::current())
            .iter()
            .zip(&flights)
            .filter(|(m, _)| m.metrics.diverged)
            .map(|(_, r)| r.label.clone())
            .collect();
        assert!(
            diverged.is_empty(),
            "the paper's gains diverge on {diverged:?}"
        );
        assert_eq!(flights.len(), 16 + 32);
        // Replayed from the recordings, the objective's flights fly the
        // same bits as with their errors drawn live.
        let replayed: Vec<SimConfig> = (0..robust.runs.len())
            .map(|i| robust.flight_config(i, &robust.start))
            .collect();
        assert!(replayed.iter().all(|c| c.recorded_noise.is_some()));
        let live = simulate_all(&cfgs[..robust.runs.len()], Lanes::current());
        assert_eq!(simulate_all(&replayed, Lanes::current()), live);
    }

    #[test]
    fn cvar_matches_a_hand_computed_example() {
        // Costs 1..=4, equal weights 1: the worst half is (4 + 3)/2.
        let c = [(1.0, 1.0), (1.0, 4.0), (1.0, 2.0), (1.0, 3.0)];
        assert_eq!(cvar(&c, 4.0, 0.5), 3.5);
        // The worst 30 % of weight 4 is 1.2: all of the 4 and 0.2 of the 3.
        assert!((cvar(&c, 4.0, 0.3) - (4.0 + 0.2 * 3.0) / 1.2).abs() < 1e-15);
        assert_eq!(cvar(&c, 4.0, 1.0), 2.5, "alpha 1 is the mean");
        assert_eq!(cvar(&c, 4.0, 0.01), 4.0, "small alpha is the worst");
        // Unequal weights: 4 weighs 0.5 of the 1.5 worst-half weight... of 3.
        let w = [(0.5, 4.0), (2.0, 1.0), (0.5, 2.0)];
        assert!((cvar(&w, 3.0, 0.5) - (0.5 * 4.0 + 0.5 * 2.0 + 0.5 * 1.0) / 1.5).abs() < 1e-15);
        // Flights not yet flown count as 0: a lower bound.
        assert!(cvar(&c[..2], 4.0, 0.5) <= cvar(&c, 4.0, 0.5));
    }

    const DRAWN: &str = r#"{
        "name": "drawn",
        "seed": 5,
        "scenarios": [{"name": "realistic", "draws": 4, "duration": 1,
                       "inertia_scale": [{"uniform": [0.9, 1.1]}, 1, 1]}],
        "combine": "cvar", "alpha": 0.5,
        "space": [{"path": "fpid.kp", "axes": ["x", "y"], "tie": true, "low": 1, "high": 20}]
    }"#;

    #[test]
    fn two_candidates_fly_identical_flights() {
        let o = Objective::from_json(DRAWN).unwrap();
        let mut other = Gains::paper();
        other.fpid.kp = [7.0, 7.0, 10.0];
        let (a, b) = (o.evaluate(&Gains::paper(), None), o.evaluate(&other, None));
        assert_eq!(a.scenarios.len(), 4);
        for (x, y) in a.scenarios.iter().zip(&b.scenarios) {
            assert_eq!(x.label, y.label);
            assert_eq!(x.result.seed, y.result.seed);
            assert_ne!(x.result.metrics.cost, y.result.metrics.cost);
        }
        // The flights are the same ones from the same text, and the draws differ.
        let again = Objective::from_json(DRAWN).unwrap();
        for (x, y) in o.runs.iter().zip(&again.runs) {
            assert_eq!(x.cfg, y.cfg);
        }
        assert_ne!(o.runs[0].cfg.scenario, o.runs[1].cfg.scenario);
        assert_ne!(o.runs[0].cfg.seed, o.runs[1].cfg.seed);
    }

    #[test]
    fn infeasible_candidates_rank_behind_every_feasible_one() {
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v["constraints"] = serde_json::json!({"max_tilt": 0.5});
        v["scenarios"][0]["duration"] = 3.into();
        let o = Objective::from_value(&v).unwrap();
        let good = o.evaluate(&Gains::paper(), None);
        assert!(good.feasible && good.cost < INFEASIBLE, "{}", good.cost);
        // A tilt limit below what the start flies makes it infeasible.
        v["constraints"] = serde_json::json!({"max_tilt": 1e-4});
        let strict = Objective::from_value(&v).unwrap();
        let bad = strict.evaluate(&Gains::paper(), None);
        assert!(!bad.feasible);
        assert_eq!(bad.cost, INFEASIBLE * 2.0, "all four flights fail");
        // Divergence is a constraint too: a gain that cannot fly.
        let mut wild = Gains::paper();
        wild.fpid.kp = [50.0, 50.0, 0.5];
        wild.fpid.ku = [100.0, 100.0, 1.0];
        wild.attitude.eps = [0.5; 3];
        let e = o.evaluate(&wild, None);
        if !e.feasible {
            assert!(e.cost >= INFEASIBLE && e.cost > good.cost);
        }
        let e = Objective::from_value(&serde_json::json!({
            "name": "x", "scenarios": [{"name": "nominal"}], "space": [{"path": "fpid.kp", "low": 1, "high": 20}],
            "constraints": {"max_tilt": 2.0}
        }))
        .unwrap_err();
        assert_eq!(e.field, "constraints.max_tilt");
    }

    #[test]
    fn tied_axes_search_one_value() {
        let o = Objective::from_json(DRAWN).unwrap();
        assert_eq!(o.space.len(), 1);
        assert_eq!(o.space.dims[0].label(), "fpid.kp[x=y]");
        let g = o.space.apply(&Gains::paper(), &[1.0]);
        assert_eq!(g.fpid.kp, [20.0, 20.0, 10.0]);
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v["start"] = serde_json::json!({"fpid": {"kp": [5, 6, 10]}});
        let e = Objective::from_value(&v).unwrap_err();
        assert_eq!(e.field, "start");
        assert!(e.message.contains("tie"), "{e}");
        v["start"] = serde_json::Value::Null;
        v.as_object_mut().unwrap().remove("start");
        v["space"][0]["axes"] = serde_json::json!(["x"]);
        let e = Objective::from_value(&v).unwrap_err();
        assert_eq!(e.field, "space[0].tie");
    }

    #[test]
    fn cvar_needs_its_alpha() {
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v.as_object_mut().unwrap().remove("alpha");
        assert_eq!(Objective::from_value(&v).unwrap_err().field, "alpha");
        v["alpha"] = 1.5.into();
        assert_eq!(Objective::from_value(&v).unwrap_err().field, "alpha");
    }

    #[test]
    fn normalised_start_costs_one_on_every_flight() {
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v["normalise"] = "start".into();
        let o = Objective::from_value(&v).unwrap();
        assert_eq!(o.evaluate(&Gains::paper(), None).cost, 1.0);
    }

    #[test]
    fn racing_never_cuts_a_candidate_that_would_have_ranked_in() {
        // Any bound above a candidate's full cost leaves it whole and exact;
        // a cut one's reported cost is a lower bound >= the bound.
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v["early_stop"] = true.into();
        let o = Objective::from_value(&v).unwrap();
        let mut g = Gains::paper();
        for kp in [2.0, 5.0, 12.0] {
            g.fpid.kp = [kp, kp, 10.0];
            let full = o.evaluate(&g, None);
            let kept = o.evaluate(&g, Some(full.cost * (1.0 + 1e-12)));
            assert!(kept.complete);
            assert_eq!(kept.cost, full.cost);
            for frac in [0.1, 0.5, 0.9] {
                let cut = o.evaluate(&g, Some(full.cost * frac));
                assert!(cut.cost >= full.cost * frac && cut.cost <= full.cost);
            }
        }
    }

    #[test]
    fn a_resumed_evaluation_equals_a_whole_one_in_any_order() {
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v["early_stop"] = true.into();
        v["combine"] = "cvar".into();
        v["alpha"] = 0.5.into();
        v["normalise"] = "start".into();
        let o = Objective::from_value(&v).unwrap();
        let mut g = Gains::paper();
        g.fpid.kp = [3.0, 3.0, 10.0];
        let full = o.evaluate(&g, None);
        let costs = |e: &Evaluation| -> Vec<u64> {
            e.scenarios
                .iter()
                .map(|s| s.result.metrics.cost.to_bits())
                .collect()
        };
        for order in [vec![0, 1, 2, 3], vec![3, 1, 0, 2], vec![2, 3, 1, 0]] {
            let Raced::Stopped { heat, bound, .. } =
                o.evaluate_from(&g, Until::Above(0.0), &order, Heat::default())
            else {
                panic!("a zero bound stops the race after the first flight");
            };
            assert!(bound > 0.0 && bound <= full.cost);
            // The heat holds the first flight of the order, and only it.
            let flown: Vec<bool> = heat.costs().iter().map(|c| !c.is_nan()).collect();
            assert_eq!(flown.iter().filter(|&&f| f).count(), 1, "{order:?}");
            assert!(flown[order[0]], "{order:?}");
            let until = Until::Above(f64::INFINITY);
            let Raced::Complete(resumed) = o.evaluate_from(&g, until, &order, heat) else {
                panic!("an infinite bound completes the race");
            };
            assert_eq!(resumed.cost.to_bits(), full.cost.to_bits(), "{order:?}");
            assert_eq!(costs(&resumed), costs(&full), "{order:?}");
        }
    }

    /// Candidates raced together, with different bounds, probes and heats,
    /// each end where and as they end alone, whatever the lanes.
    #[test]
    fn candidates_raced_together_end_as_each_alone() {
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v["early_stop"] = true.into();
        v["combine"] = "cvar".into();
        v["alpha"] = 0.5.into();
        v["normalise"] = "start".into();
        let mut o = Objective::from_value(&v).unwrap();
        let order = [2, 0, 3, 1];
        let gains = |kp: f64| {
            let mut g = Gains::paper();
            g.fpid.kp = [kp, kp, 10.0];
            g
        };
        let Raced::Stopped { heat, .. } =
            o.evaluate_from(&gains(2.0), Until::Above(0.0), &order, Heat::default())
        else {
            panic!("a zero bound stops after one flight");
        };
        let candidates = vec![
            (gains(3.0), Until::Above(f64::INFINITY), Heat::default()),
            (gains(2.0), Until::Above(f64::INFINITY), heat),
            (gains(4.0), Until::FirstStage, Heat::default()),
            (gains(1.5), Until::Above(0.0), Heat::default()),
            (gains(3.5), Until::Above(1.0), Heat::default()),
        ];
        let key = |r: &Raced| match r {
            Raced::Complete(e) => format!("complete {e:?}"),
            Raced::Stopped {
                bound,
                feasible,
                heat,
            } => {
                format!("stopped {bound:?} {feasible} {:?}", heat.costs())
            }
        };
        let alone: Vec<String> = candidates
            .iter()
            .map(|(g, until, heat)| key(&o.evaluate_from(g, *until, &order, heat.clone())))
            .collect();
        assert!(alone[0].starts_with("complete") && alone[3].starts_with("stopped"));
        for lanes in [Lanes::One, Lanes::Four] {
            o.lanes = lanes;
            let never = std::sync::atomic::AtomicBool::new(false);
            let together: Vec<String> = o
                .evaluate_many(candidates.clone(), &order, &never)
                .iter()
                .map(|r| key(r.as_ref().expect("not cancelled")))
                .collect();
            assert_eq!(together, alone, "{lanes:?}");
        }
        let cancelled = std::sync::atomic::AtomicBool::new(true);
        let none = o.evaluate_many(candidates, &order, &cancelled);
        assert!(none.iter().all(Option::is_none));
    }

    #[test]
    fn a_probe_flies_the_flights_a_cvar_tail_holds_in_race_order() {
        let mut v: serde_json::Value = serde_json::from_str(DRAWN).unwrap();
        v["early_stop"] = true.into();
        let o = Objective::from_value(&v).unwrap();
        // CVaR of the worst half of 4 flights: a probe of 2.
        assert_eq!(o.probe_depth(), 2);
        let order = [2, 0, 3, 1];
        let Raced::Stopped { heat, bound, .. } =
            o.evaluate_from(&Gains::paper(), Until::FirstStage, &order, Heat::default())
        else {
            panic!("a probe of 2 flights in 4 stops");
        };
        let flown: Vec<bool> = heat.costs().iter().map(|c| !c.is_nan()).collect();
        assert_eq!(flown, [true, false, true, false]);
        assert!(bound > 0.0 && bound <= o.evaluate(&Gains::paper(), None).cost);
        v.as_object_mut().unwrap().remove("alpha");
        v["combine"] = "max".into();
        assert_eq!(Objective::from_value(&v).unwrap().probe_depth(), 1);
        v["combine"] = "mean".into();
        assert_eq!(Objective::from_value(&v).unwrap().probe_depth(), 1);
    }

    #[test]
    fn the_race_order_puts_the_hardest_flights_first() {
        let o = Objective::from_json(DRAWN).unwrap();
        let none: [&[f64]; 0] = [];
        assert_eq!(o.race_order(none), vec![0, 1, 2, 3]);
        let a = [1.0, 5.0, 2.0, 5.0];
        let b = [3.0, 1.0, 0.0, 1.0];
        // Means 2, 3, 1, 3: the tie between flights 1 and 3 keeps objective order.
        assert_eq!(o.race_order([&a[..], &b[..]]), vec![1, 3, 0, 2]);
    }

    #[test]
    fn identifiers() {
        assert!(is_identifier("paper_2-b"));
        assert!(!is_identifier(""));
        assert!(!is_identifier("../etc"));
        assert!(!is_identifier("A"));
        assert!(!is_identifier(&"a".repeat(65)));
    }
}
