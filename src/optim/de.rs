//! Differential evolution as an argmin [`Solver`].
//!
//! Storn, R. & Price, K. (1997), *Differential Evolution – A Simple and
//! Efficient Heuristic for Global Optimization over Continuous Spaces*,
//! J. Global Optimization 11, 341–359: DE/rand/1/bin (or, optionally,
//! DE/current-to-best/1/bin) with synchronous generations, so that a whole
//! generation of trial vectors is built first (on the calling thread, from
//! the seeded RNG) and then evaluated in one parallel batch.
//!
//! # Box handling: projection
//!
//! A trial coordinate outside `[0, 1]` is clamped to the violated bound. The
//! usual alternative, the midpoint between the target's coordinate and the
//! bound (the repair of JADE, Zhang & Sanderson 2009), only approaches a face
//! geometrically and never reaches it: on a 6-D sphere centred outside the box
//! (minimum on a corner) it was still 4e-2–1.2e-1 above the minimum after
//! 1500 evaluations (seeds 0..4), against 1e-16–1.2e-2 with clamping, while on
//! interior minima the two differed by less than a factor 2 either way. Gains
//! that want to sit at the end of their range are a real case for us, so we
//! clamp, as CMA-ES and PSO do.

use super::{OptimError, Race, RacingCost};
use argmin::core::{
    Error, KV, PopulationState, Problem, Solver, SyncAlias, TerminationReason, TerminationStatus,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// State type DE runs on: the individual is the best of the population.
pub type DeState = PopulationState<Vec<f64>, f64>;

/// Mutation strategy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DeStrategy {
    /// `v = x_r1 + F (x_r2 − x_r3)`: the classic, most explorative variant.
    #[default]
    Rand1Bin,
    /// `v = x_i + F (x_best − x_i) + F (x_r1 − x_r2)`: greedier, converges
    /// faster on unimodal costs, more prone to premature convergence.
    CurrentToBest1Bin,
}

/// The DE solver. See the [module docs](self).
#[derive(Clone, Debug)]
pub struct DifferentialEvolution {
    n: usize,
    pop_size: usize,
    f: f64,
    cr: f64,
    strategy: DeStrategy,
    x0: Vec<f64>,
    rng: ChaCha8Rng,
    population: Vec<Vec<f64>>,
    costs: Vec<f64>,
    tol_x: f64,
    converged: bool,
}

impl DifferentialEvolution {
    /// Differential weight. Storn & Price recommend F in [0.5, 1]; 0.5 with
    /// CR = 0.9 is their usual first choice and works on non-separable costs.
    pub const DEFAULT_F: f64 = 0.5;
    /// Crossover rate. High (0.9) because gains interact: a low CR makes DE
    /// search nearly coordinate-wise, which suits only separable costs.
    pub const DEFAULT_CR: f64 = 0.9;

    /// Population size for dimension `n` and a budget of `budget`
    /// evaluations: Storn & Price's 10·n, but no more than `budget / 30` so
    /// that the run gets about 30 generations, and at least 5 (DE/rand/1
    /// needs four distinct individuals).
    pub fn default_pop_size(n: usize, budget: usize) -> usize {
        (10 * n).min(budget / 30).max(5)
    }

    /// DE with population size `pop_size` (at least 5), the first individual
    /// being `x0` and the others uniform in the box.
    ///
    /// # Errors
    ///
    /// Empty `x0` or `pop_size < 5`.
    pub fn new(x0: Vec<f64>, pop_size: usize, seed: u64) -> Result<Self, OptimError> {
        if x0.is_empty() {
            return Err(OptimError::InvalidParameter("DE: empty x0".into()));
        }
        if pop_size < 5 {
            return Err(OptimError::InvalidParameter(format!(
                "DE: population size must be at least 5, got {pop_size}"
            )));
        }
        Ok(Self {
            n: x0.len(),
            pop_size,
            f: Self::DEFAULT_F,
            cr: Self::DEFAULT_CR,
            strategy: DeStrategy::default(),
            x0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            population: Vec::new(),
            costs: Vec::new(),
            tol_x: 1e-12,
            converged: false,
        })
    }

    /// Sets F, in (0, 2].
    ///
    /// # Errors
    ///
    /// `f` outside (0, 2].
    pub fn with_f(mut self, f: f64) -> Result<Self, OptimError> {
        if !(f > 0.0 && f <= 2.0) {
            return Err(OptimError::InvalidParameter(format!(
                "DE: F must be in (0, 2], got {f}"
            )));
        }
        self.f = f;
        Ok(self)
    }

    /// Sets CR, in [0, 1].
    ///
    /// # Errors
    ///
    /// `cr` outside [0, 1].
    pub fn with_cr(mut self, cr: f64) -> Result<Self, OptimError> {
        if !(0.0..=1.0).contains(&cr) {
            return Err(OptimError::InvalidParameter(format!(
                "DE: CR must be in [0, 1], got {cr}"
            )));
        }
        self.cr = cr;
        Ok(self)
    }

    /// Sets the mutation strategy.
    #[must_use]
    pub fn with_strategy(mut self, strategy: DeStrategy) -> Self {
        self.strategy = strategy;
        self
    }

    /// Population size.
    pub fn pop_size(&self) -> usize {
        self.pop_size
    }

    fn best_index(&self) -> usize {
        // First minimum, so ties resolve by position.
        let mut best = 0;
        for (i, c) in self.costs.iter().enumerate() {
            if *c < self.costs[best] {
                best = i;
            }
        }
        best
    }

    /// A random index in `0..pop_size` not in `exclude`.
    fn pick(&mut self, exclude: &[usize]) -> usize {
        loop {
            let r = self.rng.random_range(0..self.pop_size);
            if !exclude.contains(&r) {
                return r;
            }
        }
    }

    fn trial(&mut self, i: usize, best: usize) -> Vec<f64> {
        let (base, to_best, a, b) = match self.strategy {
            DeStrategy::Rand1Bin => {
                let r1 = self.pick(&[i]);
                let r2 = self.pick(&[i, r1]);
                let r3 = self.pick(&[i, r1, r2]);
                (r1, None, r2, r3)
            }
            DeStrategy::CurrentToBest1Bin => {
                let r1 = self.pick(&[i]);
                let r2 = self.pick(&[i, r1]);
                (i, Some(best), r1, r2)
            }
        };
        let j_rand = self.rng.random_range(0..self.n);
        let target = &self.population[i];
        let mut u = target.clone();
        for (j, uj) in u.iter_mut().enumerate() {
            // Draw for every j so the RNG stream does not depend on j_rand.
            let take = self.rng.random::<f64>() < self.cr || j == j_rand;
            if !take {
                continue;
            }
            let mut v =
                self.population[base][j] + self.f * (self.population[a][j] - self.population[b][j]);
            if let Some(best) = to_best {
                v += self.f * (self.population[best][j] - target[j]);
            }
            *uj = v.clamp(0.0, 1.0);
        }
        u
    }

    fn check_converged(&mut self) {
        self.converged = (0..self.n).all(|j| {
            let (lo, hi) = self
                .population
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                    (lo.min(x[j]), hi.max(x[j]))
                });
            hi - lo < self.tol_x
        });
    }
}

/// DE's state between generations: its population, their costs and its
/// generator's position (F, CR and the strategy are the run's settings).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeCheckpoint {
    rng: super::checkpoint::RngState,
    population: Vec<Vec<f64>>,
    costs: Vec<f64>,
    converged: bool,
}

impl DifferentialEvolution {
    /// The state a per-generation checkpoint keeps.
    pub fn checkpoint(&self) -> DeCheckpoint {
        DeCheckpoint {
            rng: super::checkpoint::RngState::of(&self.rng),
            population: self.population.clone(),
            costs: self.costs.clone(),
            converged: self.converged,
        }
    }

    /// This solver (built with the run's settings) as it was when `c` was
    /// taken.
    ///
    /// # Errors
    ///
    /// A population of another size or dimension.
    pub fn restore(mut self, c: &DeCheckpoint) -> Result<Self, OptimError> {
        if c.population.len() != self.pop_size
            || c.costs.len() != self.pop_size
            || c.population.iter().any(|x| x.len() != self.n)
        {
            return Err(super::checkpoint::bad(format!(
                "DE's population must be {} points of {} coordinates with their costs",
                self.pop_size, self.n
            )));
        }
        self.rng = c.rng.rng()?;
        self.population = c.population.clone();
        self.costs = c.costs.clone();
        self.converged = c.converged;
        Ok(self)
    }
}

impl<O> Solver<O, DeState> for DifferentialEvolution
where
    O: RacingCost + SyncAlias,
{
    fn name(&self) -> &str {
        "Differential evolution"
    }

    /// Evaluates `x0` alone first (so it is the run's first evaluation), then
    /// the rest of the initial population, uniform in the box, as one batch.
    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: DeState,
    ) -> Result<(DeState, Option<KV>), Error> {
        let first = problem.cost(&self.x0)?;
        let others: Vec<Vec<f64>> = (1..self.pop_size)
            .map(|_| (0..self.n).map(|_| self.rng.random::<f64>()).collect())
            .collect();
        let costs = problem.bulk_cost(&others)?;
        self.population = std::iter::once(self.x0.clone()).chain(others).collect();
        self.costs = std::iter::once(first).chain(costs).collect();
        let best = self.best_index();
        Ok((
            state
                .individual(self.population[best].clone())
                .cost(self.costs[best]),
            None,
        ))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: DeState,
    ) -> Result<(DeState, Option<KV>), Error> {
        let best = self.best_index();
        let trials: Vec<Vec<f64>> = (0..self.pop_size).map(|i| self.trial(i, best)).collect();
        // A trial replaces its parent when it costs at most as much.
        let race = Race::Beat(self.costs.clone());
        let costs =
            problem.bulk_problem("cost_count", trials.len(), |p| p.race_cost(&trials, &race))?;
        for (i, (u, c)) in trials.into_iter().zip(costs).enumerate() {
            // `<=` lets the population drift across plateaus (Storn & Price).
            if c <= self.costs[i] {
                self.population[i] = u;
                self.costs[i] = c;
            }
        }
        self.check_converged();
        let best = self.best_index();
        Ok((
            state
                .individual(self.population[best].clone())
                .cost(self.costs[best]),
            None,
        ))
    }

    fn terminate(&mut self, _state: &DeState) -> TerminationStatus {
        if self.converged {
            TerminationStatus::Terminated(TerminationReason::SolverConverged)
        } else {
            TerminationStatus::NotTerminated
        }
    }
}
