//! Problem-agnostic black-box optimisers over the unit box `[0, 1]^n`.
//!
//! The caller maps the box to real gains (log scales and so on are its
//! business); this module only sees a [`BoxCost`] on `[0, 1]^n` and a
//! budget of cost evaluations. [`minimize`] runs one of the optimisers
//! ([`OptimizerKind`]) and reports every evaluation through a callback.
//!
//! # Guarantees
//!
//! * **Box.** Every point handed to [`BoxCost::cost`] lies in `[0, 1]^n`:
//!   CMA-ES, DE, PSO and SA project (clamp) their candidates onto the box,
//!   random search samples inside it, and for Nelder–Mead the objective
//!   wrapper clamps the vertex before evaluating it (see each solver's docs).
//!   The wrapper clamps every point anyway, as a last line of defence.
//! * **Budget.** At most `budget` evaluations, counting the first one, which is
//!   always `x0` (evaluation index 0). The ledger that wraps the objective
//!   refuses evaluations beyond the budget (a refused candidate gets
//!   [`FAILED_COST`] and is never reported), so the last generation is
//!   truncated rather than exceeded, and the run stops before the next
//!   iteration with [`Stop::BudgetExhausted`].
//! * **Determinism.** All random numbers are drawn on the calling thread from a
//!   `ChaCha8Rng` seeded with [`Settings::seed`]; rayon only maps points to
//!   costs, and the results are collected in input order before anything
//!   reads them. Hence the evaluation sequence and the [`Outcome`] depend on the
//!   seed (and the objective) only, never on the number of threads. This
//!   assumes the objective itself is a deterministic function of `x`.
//! * **Failures.** A cost that is NaN or ±∞ is replaced by [`FAILED_COST`]
//!   (`1e100`; −∞ too: it is a broken simulation, not a perfect one), and
//!   finite costs are clamped to `[-FAILED_COST, FAILED_COST]`,
//!   so that no solver ever sees a non-finite value (argmin's Nelder–Mead
//!   does not terminate on infinite costs and errors out on NaN) and squares
//!   of cost differences, which Nelder–Mead's convergence test forms, cannot
//!   overflow. The reported [`Trial::cost`] is the sanitised value.
//! * **Cancellation.** The `cancel` flag is polled before every iteration; a
//!   batch evaluation also skips the candidates it has not started yet once
//!   the flag is set. The run then ends with [`Stop::Cancelled`] and the best
//!   point evaluated so far. (A flag set by another thread in the middle of a
//!   batch makes which candidates of that batch got evaluated depend on
//!   timing; the reported sequence is still numbered 0, 1, 2, … in candidate
//!   order. A flag set from `on_eval` is seen before the next batch.)

pub mod checkpoint;
pub mod cmaes;
pub mod de;
mod driver;
mod ledger;
pub mod pareto;
pub mod random;
pub mod surrogate;
mod wrapped;

#[cfg(test)]
mod tests;

pub use checkpoint::{Checkpoint, Observer};
pub use cmaes::{Cmaes, CmaesSnapshot, CmaesStop, CmaesStrategy, Restart, Restarts};
pub use de::{DeStrategy, DifferentialEvolution};
pub use ledger::FAILED_COST;
pub use random::RandomSearch;

use std::fmt;
use std::str::FromStr;
use std::sync::atomic::AtomicBool;

/// A cost function on the unit box.
///
/// `Sync` because population methods evaluate a generation in parallel.
pub trait BoxCost: Sync {
    /// Number of coordinates `n`.
    fn dim(&self) -> usize;
    /// Cost of `x`, with `x.len() == self.dim()` and every `x[i]` in `[0, 1]`.
    /// Expected to be finite; NaN and ±∞ are tolerated (see [`FAILED_COST`]).
    /// Must be deterministic for runs to be reproducible.
    fn cost(&self, x: &[f64]) -> f64;

    /// Cost of `x`, computed in stages (a robust objective's flights): the
    /// cost may stop early where `until` says, and then returns a lower bound
    /// of it with the state to resume from. `resume` is such a state of the
    /// same `x`. The default computes [`Self::cost`] at once: an objective
    /// without stages never stops early.
    fn cost_until(&self, x: &[f64], until: Until, resume: Option<Partial>) -> Staged {
        let _ = (until, resume);
        Staged {
            cost: self.cost(x),
            rest: None,
        }
    }

    /// [`Self::cost_until`] of several points at once, each result what that
    /// point alone would give, in order; `None` for the points `cancel`
    /// (checked before each is started) skipped. The default evaluates
    /// them in parallel, one a thread; a cost whose points can share work
    /// (flights of several candidates in one lockstep group) overrides it.
    fn cost_until_many(
        &self,
        items: Vec<(&[f64], Until, Option<Partial>)>,
        cancel: &std::sync::atomic::AtomicBool,
    ) -> Vec<Option<Staged>> {
        use rayon::prelude::*;
        use std::sync::atomic::Ordering;
        items
            .into_par_iter()
            .map(|(x, until, resume)| {
                (!cancel.load(Ordering::Relaxed)).then(|| self.cost_until(x, until, resume))
            })
            .collect()
    }

    /// Called before each batch of candidates is evaluated, on the solver's
    /// thread, when every earlier evaluation has finished: a staged cost
    /// fixes here what the batch's evaluations share (such as the order of
    /// their stages), so that it depends on finished evaluations only and
    /// never on the thread count. The default does nothing.
    fn new_batch(&self) {}
}

/// What a solver needs to know exactly about one batch of candidates; of
/// the others it is enough to know that they lose (racing, see [`Evaluator`]).
/// A candidate that loses is reported with a lower bound of its cost, which
/// is still above every cost that beats it, so the solver decides exactly
/// as it would have with every cost exact.
///
/// [`Evaluator`]: ledger::Evaluator
#[derive(Debug, Clone, PartialEq)]
pub enum Race {
    /// Every cost exact (Nelder–Mead, PSO, SA, and every first population).
    Exact,
    /// The `k` lowest costs exact (CMA-ES's μ parents): any other candidate
    /// is shown to cost more than `k` exact ones.
    KeepBest(usize),
    /// Candidate `i` matters only if it costs at most `bounds[i]` (DE's trial
    /// against its parent, random search against the best so far).
    Beat(Vec<f64>),
}

/// Where a staged evaluation may stop ([`BoxCost::cost_until`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Until {
    /// Once a lower bound of the cost exceeds this (not before).
    Above(f64),
    /// After the cost's first stage, whose size is the cost's to choose (a
    /// robust objective's probably-worst flights): a probe, so that a batch
    /// can be ranked by lower bounds before the most promising are finished.
    FirstStage,
}

/// Where a staged evaluation stopped, to resume it from: opaque to the
/// optimisers, owned by the [`BoxCost`] that made it.
pub struct Partial(pub Box<dyn std::any::Any + Send>);

impl fmt::Debug for Partial {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Partial(..)")
    }
}

/// A cost as far as a staged evaluation went.
#[derive(Debug)]
pub struct Staged {
    /// The cost when `rest` is `None`; else a lower bound of it.
    pub cost: f64,
    /// The state to finish the evaluation from, when it stopped early.
    pub rest: Option<Partial>,
}

/// An argmin cost function that can be raced: what our population solvers
/// require of their problem. The default evaluates every candidate exactly;
/// [`ledger::Evaluator`], the problem every run gives them, races.
pub trait RacingCost: argmin::core::CostFunction<Param = Vec<f64>, Output = f64> {
    /// Costs of `xs`, exact as far as `race` asks.
    fn race_cost(&self, xs: &[Vec<f64>], race: &Race) -> Result<Vec<f64>, argmin::core::Error> {
        let _ = race;
        xs.iter().map(|x| self.cost(x)).collect()
    }

    /// A restarting solver (CMA-ES) began run `restart`: the evaluations
    /// from now on are of it. The default ignores it.
    fn restarted(&self, restart: Restart) {
        let _ = restart;
    }

    /// The solver's next batch includes `x`, a model's proposal (CMA-ES's
    /// `model` strategy), or, with `None`, no proposal: an evaluation of
    /// that point is marked as one. The default ignores it.
    fn proposing(&self, x: Option<&[f64]>) {
        let _ = x;
    }

    /// Evaluations the budget still allows, if it is known: lq-CMA-ES
    /// stops asking for true costs when none are left rather than feed its
    /// model the refused candidates' [`FAILED_COST`]. The default: unknown.
    fn remaining(&self) -> Option<usize> {
        None
    }
}

crate::names::named_enum! {
    /// Which optimiser [`minimize`] runs.
    #[derive(
        Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
    )]
    #[serde(rename_all = "kebab-case")]
    pub enum OptimizerKind {
        /// (μ/μ_w, λ)-CMA-ES, our own argmin solver ([`Cmaes`]), restarting
        /// in its default regime ([`Cmaes::DEFAULT_RESTARTS`]). The default: it
        /// is invariant to rotations and scaling of the gains and needs no tuning.
        #[default]
        Cmaes = "cmaes",
        /// CMA-ES restarting with the population doubled (IPOP).
        IpopCmaes = "ipop-cmaes",
        /// CMA-ES restarting in large and small populations (BIPOP).
        BipopCmaes = "bipop-cmaes",
        /// CMA-ES that stops when a termination criterion fires.
        CmaesNoRestart = "cmaes-no-restart",
        /// lq-CMA-ES (Hansen 2019): CMA-ES ranking each generation through a
        /// linear-quadratic surrogate ([`surrogate`]), truly evaluating only
        /// as many candidates as the model needs to be trusted; restarting
        /// as `cmaes` does.
        LqCmaes = "lq-cmaes",
        /// argmin's `NelderMead`, simplex around `x0`.
        NelderMead = "nelder-mead",
        /// argmin's `ParticleSwarm` (SPSO 2011 constants), bounds `[0, 1]`.
        Pso = "pso",
        /// argmin's `SimulatedAnnealing`, Gaussian moves clamped to the box.
        Sa = "sa",
        /// Differential evolution, our own argmin solver ([`DifferentialEvolution`]).
        De = "de",
        /// Uniform random search, the baseline ([`RandomSearch`]).
        Random = "random",
        /// NSGA-II ([`pareto::Emoa`]): the default for several objectives;
        /// with one objective, an elitist genetic algorithm.
        Nsga2 = "nsga2",
        /// SMS-EMOA, (μ + λ) with hypervolume survival ([`pareto::Emoa`]).
        SmsEmoa = "sms-emoa",
    }
}

impl OptimizerKind {
    /// The restart regime of a CMA-ES kind; `None` for the other optimisers.
    pub fn restarts(self) -> Option<Restarts> {
        match self {
            OptimizerKind::Cmaes => Some(Cmaes::DEFAULT_RESTARTS),
            OptimizerKind::IpopCmaes => Some(Restarts::Ipop),
            OptimizerKind::BipopCmaes => Some(Restarts::Bipop),
            OptimizerKind::CmaesNoRestart => Some(Restarts::None),
            OptimizerKind::LqCmaes => Some(Cmaes::DEFAULT_RESTARTS),
            _ => None,
        }
    }

    /// The kinds that run CMA-ES (and so take a [`CmaesStrategy`]), by
    /// name: "cmaes, ipop-cmaes, …".
    pub fn cmaes_names() -> String {
        Self::ALL
            .iter()
            .filter(|k| k.restarts().is_some())
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Does this kind rank CMA-ES's generations through a surrogate?
    pub fn surrogate(self) -> bool {
        self == OptimizerKind::LqCmaes
    }
}

impl FromStr for OptimizerKind {
    type Err = OptimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        use crate::names::Named as _;
        OptimizerKind::from_name(s).ok_or_else(|| OptimError::UnknownKind(s.to_owned()))
    }
}

/// What to run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    /// The optimiser.
    pub kind: OptimizerKind,
    /// Maximum number of cost evaluations, including the first one (`x0`).
    /// Must be at least 1.
    pub budget: usize,
    /// Seed of the run's `ChaCha8Rng`.
    pub seed: u64,
    /// Start point, in `[0, 1]^n`; evaluated first, as evaluation 0.
    pub x0: Vec<f64>,
    /// CMA-ES's initial step size in the unit box; `None` is
    /// [`Cmaes::DEFAULT_SIGMA0`]. Ignored by the other optimisers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma0: Option<f64>,
    /// A warm start: CMA-ES continues from this state (its mean, σ,
    /// covariance, paths and λ) after evaluating `x0`. Ignored by the other
    /// optimisers, which start from `x0` alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm: Option<CmaesSnapshot>,
    /// CMA-ES's strategy; `None` is [`Cmaes::DEFAULT_STRATEGY`]. Ignored by
    /// the other optimisers, and by a resumed run, which keeps its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strategy: Option<CmaesStrategy>,
}

impl Settings {
    /// A run of `kind` from `x0`, with the default step size and no warm start.
    pub fn new(kind: OptimizerKind, budget: usize, seed: u64, x0: Vec<f64>) -> Self {
        Self {
            kind,
            budget,
            seed,
            x0,
            sigma0: None,
            warm: None,
            strategy: None,
        }
    }
}

/// One cost evaluation, as reported to the `on_eval` callback: a cost
/// (`f64`), or for multi-objective runs the objectives and the constraint
/// violation ([`pareto::Costs`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trial<C = f64> {
    /// 0, 1, 2, … in the order of the run; 0 is `x0`.
    pub index: usize,
    /// The point evaluated, in `[0, 1]^n`.
    pub x: Vec<f64>,
    /// Its cost, sanitised (see [`FAILED_COST`]).
    pub cost: C,
    /// The run of a restarting CMA-ES it belongs to (0 for every other
    /// optimiser).
    #[serde(default)]
    pub restart: Restart,
    /// A model's proposal rather than a sample of the distribution
    /// (CMA-ES's `model` strategy); `false` for every other optimiser.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub proposal: bool,
}

/// Why a run stopped.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stop {
    /// The budget of evaluations is used up.
    BudgetExhausted,
    /// The solver's own convergence test fired (CMA-ES without restarts: one
    /// of [`CmaesStop`]; Nelder–Mead: spread of the simplex costs; DE:
    /// collapsed population).
    Converged,
    /// The `cancel` flag was set.
    Cancelled,
    /// Any other termination reported by argmin, with its text.
    Other(String),
}

impl fmt::Display for Stop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Stop::BudgetExhausted => f.write_str("budget exhausted"),
            Stop::Converged => f.write_str("converged"),
            Stop::Cancelled => f.write_str("cancelled"),
            Stop::Other(text) => write!(f, "stopped: {text}"),
        }
    }
}

/// Result of a run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Outcome {
    /// Best point evaluated (the earliest one on ties).
    pub best_x: Vec<f64>,
    /// Its (sanitised) cost.
    pub best_cost: f64,
    /// Index of that evaluation.
    pub best_index: usize,
    /// Number of evaluations made, `<= budget`.
    pub evaluations: usize,
    /// Why the run stopped.
    pub stop: Stop,
    /// A CMA-ES run's final state, for a warm start of a later run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes: Option<CmaesSnapshot>,
}

/// Errors of this module. Running out of budget or being cancelled is not an
/// error: see [`Stop`].
#[derive(Debug, thiserror::Error)]
pub enum OptimError {
    /// The objective has no coordinates.
    #[error("the objective has dimension 0")]
    ZeroDimension,
    /// `x0` does not have `dim()` coordinates.
    #[error("x0 has {got} coordinates but the objective has {expected}")]
    DimensionMismatch {
        /// `BoxCost::dim()`.
        expected: usize,
        /// `x0.len()`.
        got: usize,
    },
    /// A coordinate of `x0` is not in `[0, 1]` (or is NaN).
    #[error("x0[{index}] = {value} is outside the unit box [0, 1]")]
    StartOutOfBox {
        /// The coordinate.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A budget of 0 evaluations cannot even evaluate `x0`.
    #[error("the budget must allow at least one evaluation")]
    ZeroBudget,
    /// `FromStr` for [`OptimizerKind`] got an unknown name.
    #[error("unknown optimiser {0:?}; expected one of {names}", names = OptimizerKind::NAMES.join(", "))]
    UnknownKind(String),
    /// A solver parameter is out of its range.
    #[error("invalid solver parameter: {0}")]
    InvalidParameter(String),
    /// A checkpoint to resume from does not fit the run (another optimiser
    /// or dimension, a state of the wrong shape): the run can start afresh.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// argmin or a solver reported an error.
    #[error("{solver} failed: {source}")]
    Solver {
        /// The solver's name.
        solver: &'static str,
        /// argmin's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// No evaluation was recorded; cannot happen with a budget >= 1 (x0 is
    /// always evaluated), kept so that no code path needs to panic.
    #[error("the run made no evaluation")]
    NoEvaluation,
}

/// Minimises `obj` over `[0, 1]^n` with the optimiser, budget and seed of
/// `settings`, starting from `settings.x0`.
///
/// `on_eval` is called once per evaluation, from the calling thread, in index
/// order 0, 1, 2, …; the sequence is the same whatever the number of rayon
/// threads (population methods evaluate a generation in parallel in the
/// current rayon pool, then report it in order). `cancel` is polled between
/// iterations (generations); when set, the run stops cleanly with
/// [`Stop::Cancelled`] and the best point so far.
///
/// # Errors
///
/// Invalid settings (dimension 0, `x0` of the wrong length or outside the box,
/// budget 0) and errors reported by argmin. A panic of the objective is not
/// caught.
pub fn minimize<O: BoxCost + ?Sized>(
    obj: &O,
    settings: &Settings,
    on_eval: &mut dyn FnMut(&Trial),
    cancel: &AtomicBool,
) -> Result<Outcome, OptimError> {
    check_settings(obj.dim(), settings)?;
    let mut on_eval = on_eval;
    driver::run(obj, settings, &mut on_eval, cancel, None)
}

/// [`minimize`], reporting to `observer` its evaluations and, after every
/// generation, a [`Checkpoint`]; with `resume`, continuing from such a
/// checkpoint of the same settings, exactly as the run it was taken from
/// continued (the same evaluations, the same outcome). CMA-ES (every
/// restart regime), DE and random search checkpoint; the other optimisers
/// run as [`minimize`] does and never call [`Observer::generation`].
///
/// # Errors
///
/// Those of [`minimize`], and a `resume` of another optimiser or dimension
/// or with inconsistent shapes.
pub fn minimize_from<O: BoxCost + ?Sized>(
    obj: &O,
    settings: &Settings,
    observer: &mut dyn Observer,
    cancel: &AtomicBool,
    resume: Option<&Checkpoint>,
) -> Result<Outcome, OptimError> {
    check_settings(obj.dim(), settings)?;
    if let Some(c) = resume {
        c.check(settings.kind, obj.dim())?;
    }
    driver::run(obj, settings, observer, cancel, resume)
}

impl OptimizerKind {
    /// Does a run of this optimiser write checkpoints it resumes from exactly?
    pub fn resumes(self) -> bool {
        matches!(
            self,
            OptimizerKind::Cmaes
                | OptimizerKind::IpopCmaes
                | OptimizerKind::BipopCmaes
                | OptimizerKind::CmaesNoRestart
                | OptimizerKind::LqCmaes
                | OptimizerKind::De
                | OptimizerKind::Random
        )
    }
}

/// The checks every run makes before its first evaluation.
pub(crate) fn check_settings(n: usize, settings: &Settings) -> Result<(), OptimError> {
    if n == 0 {
        return Err(OptimError::ZeroDimension);
    }
    if settings.x0.len() != n {
        return Err(OptimError::DimensionMismatch {
            expected: n,
            got: settings.x0.len(),
        });
    }
    if let Some((index, &value)) = settings
        .x0
        .iter()
        .enumerate()
        .find(|(_, v)| !(0.0..=1.0).contains(*v))
    {
        return Err(OptimError::StartOutOfBox { index, value });
    }
    if settings.budget == 0 {
        return Err(OptimError::ZeroBudget);
    }
    if let Some(s) = settings.sigma0
        && !(s.is_finite() && s > 0.0)
    {
        return Err(OptimError::InvalidParameter(format!(
            "sigma0 must be positive, got {s}"
        )));
    }
    if let Some(w) = &settings.warm {
        w.check(n, "optimizer state")?;
    }
    Ok(())
}
