//! A run's whole state between two generations, from which
//! [`super::minimize_from`] continues exactly as the run would have.
//!
//! Saving the state rather than replaying the history is what makes a
//! resumed run cost nothing but the generation that was interrupted: replay
//! would have to re-derive raced lower bounds and the objective's racing
//! order, which depend on evaluations that are not redone.
//!
//! What is in it: the solver's own state ([`SolverState`]: CMA-ES's mean,
//! σ, covariance with its eigendecomposition, paths, termination histories
//! and restart-regime budgets, and lq-CMA-ES's archive of true
//! evaluations; DE's population; and each one's ChaCha8 position), the part of argmin's state the solvers read (random search
//! races against its best cost), and the ledger (evaluations used, the
//! incumbent, the current CMA-ES run). Every `f64` is written by
//! `serde_json` with `float_roundtrip`, so it reads back to the same bits.
//!
//! Nelder–Mead, PSO and simulated annealing (argmin's solvers, whose state
//! is private) and the evolutionary multi-objective solvers (NSGA-II,
//! SMS-EMOA, random search on a front: their archive holds whole
//! evaluations) write none: a run of theirs that is interrupted starts again.

use super::{OptimError, OptimizerKind, Restart, Trial};
use argmin::core::{PopulationState, State as _};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A ChaCha8 generator's exact position: key, stream and word.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RngState {
    seed: [u8; 32],
    stream: u64,
    /// The 68-bit word position, as a string: JSON numbers beyond 2^53 are
    /// not portable.
    word_pos: String,
}

impl RngState {
    pub(crate) fn of(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    pub(crate) fn rng(&self) -> Result<ChaCha8Rng, OptimError> {
        let pos: u128 = self
            .word_pos
            .parse()
            .map_err(|_| bad(format!("rng.word_pos {:?} is not a number", self.word_pos)))?;
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

pub(crate) fn bad(what: String) -> OptimError {
    OptimError::Checkpoint(what)
}

/// The solver's own state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "solver", rename_all = "kebab-case")]
pub enum SolverState {
    // Boxed: the others are small, and every checkpoint moves one.
    Cmaes(Box<super::cmaes::CmaesCheckpoint>),
    De(super::de::DeCheckpoint),
    Random { rng: RngState },
}

/// What the solvers read of argmin's `PopulationState`: the current and the
/// best individual and cost, and the iteration counters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateCheckpoint {
    iter: u64,
    last_best_iter: u64,
    individual: Option<Vec<f64>>,
    cost: f64,
    best_individual: Option<Vec<f64>>,
    best_cost: f64,
}

impl StateCheckpoint {
    pub(crate) fn of(state: &PopulationState<Vec<f64>, f64>) -> Self {
        Self {
            iter: state.iter,
            last_best_iter: state.last_best_iter,
            individual: state.individual.clone(),
            cost: state.cost,
            best_individual: state.best_individual.clone(),
            best_cost: state.best_cost,
        }
    }

    pub(crate) fn state(&self) -> PopulationState<Vec<f64>, f64> {
        let mut s = PopulationState::new();
        s.iter = self.iter;
        s.last_best_iter = self.last_best_iter;
        s.individual = self.individual.clone();
        s.prev_individual = self.individual.clone();
        s.cost = self.cost;
        s.prev_cost = self.cost;
        s.best_individual = self.best_individual.clone();
        s.prev_best_individual = self.best_individual.clone();
        s.best_cost = self.best_cost;
        s.prev_best_cost = self.best_cost;
        s
    }
}

/// A single-objective run between two generations. See the module docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// The optimiser it is of, and the dimension: a checkpoint resumes
    /// only the same run.
    pub kind: OptimizerKind,
    pub dim: usize,
    /// Evaluations made so far (the next evaluation's index).
    pub evaluations: usize,
    /// Generations done after the first evaluation(s) (`init`).
    pub iterations: u64,
    pub solver: SolverState,
    pub state: StateCheckpoint,
    /// The best evaluation so far (the earliest on ties).
    pub best: Option<Trial>,
    /// The run of a restarting CMA-ES the next evaluations are of.
    pub restart: Restart,
}

impl Checkpoint {
    /// Refuses a checkpoint of another run's optimiser or dimension.
    pub(crate) fn check(&self, kind: OptimizerKind, dim: usize) -> Result<(), OptimError> {
        if self.kind != kind {
            return Err(bad(format!(
                "it is of optimizer {}, the run's is {kind}",
                self.kind
            )));
        }
        if self.dim != dim {
            return Err(bad(format!(
                "it has {} dimensions, the run {dim}",
                self.dim
            )));
        }
        Ok(())
    }
}

/// What a run reports besides its evaluations.
pub trait Observer<C = f64> {
    /// Each evaluation, in index order (the `on_eval` of [`super::minimize`]).
    fn evaluated(&mut self, trial: &Trial<C>);
    /// After the first evaluations and after every generation, once each of
    /// them was given to [`Self::evaluated`]: the state to resume from. Runs
    /// of optimisers that cannot resume exactly never call it.
    fn generation(&mut self, checkpoint: &Checkpoint) {
        let _ = checkpoint;
    }
}

impl<C, F: FnMut(&Trial<C>) + ?Sized> Observer<C> for F {
    fn evaluated(&mut self, trial: &Trial<C>) {
        self(trial)
    }
}
