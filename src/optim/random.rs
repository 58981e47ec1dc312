//! Uniform random search as an argmin [`Solver`]: the baseline every other
//! optimiser has to beat at equal budget.

use super::{OptimError, Race, RacingCost};
use argmin::core::{Error, KV, PopulationState, Problem, Solver, SyncAlias};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// State type random search runs on: the individual is the best of the batch.
pub type RandomState = PopulationState<Vec<f64>, f64>;

/// Evaluates `x0`, then batches of points uniform in `[0, 1]^n`.
///
/// Points are drawn one after the other from one RNG stream, so the sequence
/// of points does not depend on the batch size; the batch size only sets how
/// many are evaluated in parallel between two polls of the cancel flag.
#[derive(Clone, Debug)]
pub struct RandomSearch {
    x0: Vec<f64>,
    batch: usize,
    rng: ChaCha8Rng,
}

impl RandomSearch {
    /// Default batch size: enough to keep a few cores busy, small enough to
    /// poll the cancel flag every few hundred milliseconds of simulation.
    pub const DEFAULT_BATCH: usize = 16;

    /// Random search starting with `x0`.
    ///
    /// # Errors
    ///
    /// Empty `x0` or `batch == 0`.
    pub fn new(x0: Vec<f64>, batch: usize, seed: u64) -> Result<Self, OptimError> {
        if x0.is_empty() {
            return Err(OptimError::InvalidParameter(
                "random search: empty x0".into(),
            ));
        }
        if batch == 0 {
            return Err(OptimError::InvalidParameter(
                "random search: batch size must be at least 1".into(),
            ));
        }
        Ok(Self {
            x0,
            batch,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }
}

impl RandomSearch {
    /// Its generator's position: all the state it has between batches.
    pub fn rng_state(&self) -> super::checkpoint::RngState {
        super::checkpoint::RngState::of(&self.rng)
    }

    /// This solver with its generator where `rng` says.
    ///
    /// # Errors
    ///
    /// An unreadable position.
    pub fn restore(mut self, rng: &super::checkpoint::RngState) -> Result<Self, OptimError> {
        self.rng = rng.rng()?;
        Ok(self)
    }
}

impl<O> Solver<O, RandomState> for RandomSearch
where
    O: RacingCost + SyncAlias,
{
    fn name(&self) -> &str {
        "Random search"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: RandomState,
    ) -> Result<(RandomState, Option<KV>), Error> {
        let cost = problem.cost(&self.x0)?;
        Ok((state.individual(self.x0.clone()).cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: RandomState,
    ) -> Result<(RandomState, Option<KV>), Error> {
        let n = self.x0.len();
        let xs: Vec<Vec<f64>> = (0..self.batch)
            .map(|_| (0..n).map(|_| self.rng.random::<f64>()).collect())
            .collect();
        // Only a candidate better than the best so far changes the outcome.
        let race = Race::Beat(vec![state.get_best_cost(); xs.len()]);
        let costs = problem.bulk_problem("cost_count", xs.len(), |p| p.race_cost(&xs, &race))?;
        let mut best = 0;
        for (i, c) in costs.iter().enumerate() {
            if *c < costs[best] {
                best = i;
            }
        }
        Ok((state.individual(xs[best].clone()).cost(costs[best]), None))
    }
}
