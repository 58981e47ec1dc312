//! Evolutionary multi-objective optimisation as one argmin [`Solver`] with
//! two parameters: how offspring are made ([`Variation`]) and which of
//! parents and offspring survive ([`Survival`]).
//!
//! * NSGA-II (Deb, Pratap, Agarwal & Meyarivan 2002): binary tournaments on
//!   (rank, crowding), simulated binary crossover and polynomial mutation in
//!   the unit box, survival by non-dominated rank then crowding distance;
//!   here with edge searches ([`Emoa::with_edges`]): a share of each
//!   generation's offspring are steps from each objective's best member,
//!   which extend the front where variation alone only fills it in.
//! * SMS-EMOA (Beume, Naujoks & Emmerich 2007), in its (μ + λ) form with
//!   λ = μ so that a generation is evaluated in parallel: the same variation,
//!   and survival by rank, the last front cut down by removing its least
//!   hypervolume contributor one at a time.
//! * Random search: uniform offspring, the baseline. (Survival does not
//!   matter for it; the run's front is built from every evaluation.)
//!
//! Every random number is drawn on the calling thread, before the
//! generation is evaluated; ties in every ranking are broken by index.

use argmin::core::{CostFunction, Error, KV, PopulationState, Problem, Solver, SyncAlias};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::Costs;
use super::front::{Spacing, contributions, crowding_distance, non_dominated_sort};
use crate::optim::OptimError;

/// The state the solver runs on: argmin's population state; the
/// individual is the first member of the population's first front.
pub type EmoaState = PopulationState<Vec<f64>, f64>;

/// How offspring are made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variation {
    /// Tournament, SBX and polynomial mutation.
    Genetic,
    /// Uniform in the box (random search).
    Uniform,
}

/// Who survives into the next generation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Survival {
    /// NSGA-II: rank, then crowding distance.
    Crowding,
    /// SMS-EMOA: rank, then hypervolume contribution.
    Hypervolume,
}

/// Distribution index of simulated binary crossover (Deb & Agrawal 1995;
/// pymoo's and Deb's default).
pub const ETA_CROSSOVER: f64 = 15.0;
/// Distribution index of polynomial mutation.
pub const ETA_MUTATION: f64 = 20.0;
/// Probability that a pair of parents is crossed.
pub const P_CROSSOVER: f64 = 0.9;

/// Initial step of the edge searches ([`Edge`]), in box units.
pub const EDGE_SIGMA0: f64 = 0.1;
/// Edge steps: never smaller (a converged search still moves) nor larger
/// (a step of half the box is a uniform draw).
const EDGE_SIGMA_RANGE: (f64, f64) = (1e-3, 0.5);

/// The search along one objective's edge of the front: each generation a few
/// offspring are Gaussian steps (of `sigma` in every coordinate) from the
/// member that is best in that objective, and `sigma` follows Rechenberg's
/// 1/5 rule: ×1.5 when one of them improved that objective, ×1.5^(−1/4)
/// otherwise.
///
/// Why: crossover and mutation make children near their parents, and a
/// tournament picks the best member of one objective as rarely as any other
/// of the first front, so NSGA-II spreads along the front it has rather than
/// extending it; on `pareto.json` its fronts stopped at a TV_att a third of
/// the tracking corner's (docs/performance.md, "Trade-off runs").
#[derive(Clone, Debug, PartialEq)]
struct Edge {
    sigma: f64,
    /// The best value of the objective when the steps were made.
    best: f64,
}

/// The solver.
#[derive(Clone, Debug)]
pub struct Emoa {
    x0: Vec<f64>,
    size: usize,
    variation: Variation,
    survival: Survival,
    spacing: Spacing,
    rng: ChaCha8Rng,
    population: Vec<(Vec<f64>, Costs)>,
    /// Rank and crowding of each member, for the tournaments.
    rank: Vec<usize>,
    crowding: Vec<f64>,
    /// Offspring per objective per generation spent on [`Edge`] searches
    /// (genetic variation only).
    edge_share: usize,
    edges: Vec<Edge>,
}

impl Emoa {
    /// Default population: one fiftieth of the budget, so that a run has
    /// 50 generations (40 at the budget of 2000); at least 8, at most 100,
    /// even. Evaluations here are whole flights, so budgets are small, and
    /// pymoo's 100 would leave 20 generations at 2000: on `pareto.json`
    /// (seeds 3, 4, 5) 40 gave a larger hypervolume than 100 and fronts
    /// that reach further into both corners; 20 a larger hypervolume still
    /// but narrower fronts (docs/performance.md, "Trade-off runs").
    pub fn default_size(budget: usize) -> usize {
        let s = (budget / 50).clamp(8, 100);
        s + s % 2
    }

    /// Default edge offspring per objective and generation ([`Edge`]): a
    /// fifth of the population (8 of 40, so 16 of a generation's 40
    /// offspring with two objectives, at most half). On `pareto.json` at the
    /// budget of 2000 (seeds 1–5) this took the median TV_att span of the
    /// fronts from 7.1× to 11.7×, at 2 % less hypervolume; a tenth gave
    /// 7.7×, a twentieth 8.0× (docs/performance.md, "Trade-off runs").
    pub fn default_edges(size: usize) -> usize {
        size / 5
    }

    /// A solver starting from `x0` (member 0 of the first population; the
    /// others uniform in the box).
    ///
    /// # Errors
    ///
    /// Empty `x0` or a population smaller than 4.
    pub fn new(
        x0: Vec<f64>,
        size: usize,
        variation: Variation,
        survival: Survival,
        seed: u64,
    ) -> Result<Self, OptimError> {
        if x0.is_empty() {
            return Err(OptimError::InvalidParameter("emoa: empty x0".into()));
        }
        if size < 4 {
            return Err(OptimError::InvalidParameter(
                "emoa: the population needs at least 4 members".into(),
            ));
        }
        Ok(Self {
            x0,
            size,
            variation,
            survival,
            spacing: Spacing::Linear,
            rng: ChaCha8Rng::seed_from_u64(seed),
            population: Vec::new(),
            rank: Vec::new(),
            crowding: Vec::new(),
            edge_share: 0,
            edges: Vec::new(),
        })
    }

    /// Spends `per_objective` offspring of each generation on each
    /// objective's [`Edge`] search (none unless set; at most half the
    /// population in all).
    #[must_use]
    pub fn with_edges(mut self, per_objective: usize) -> Self {
        self.edge_share = per_objective;
        self
    }

    /// The member best in objective `k`: feasible before infeasible, then
    /// the lowest value (a tie to the first).
    fn best_in(&self, k: usize) -> usize {
        let key = |c: &Costs| (c.violation, c.values[k]);
        let mut best = 0;
        for (i, (_, c)) in self.population.iter().enumerate() {
            let (v, b) = (key(c), key(&self.population[best].1));
            if v.0 < b.0 || (v.0 == b.0 && v.1 < b.1) {
                best = i;
            }
        }
        best
    }

    /// Edge offspring per objective in a generation.
    fn edge_count(&self) -> usize {
        let m = self.population.first().map_or(0, |(_, c)| c.values.len());
        if self.variation == Variation::Genetic && m > 1 {
            self.edge_share.min(self.size / (2 * m))
        } else {
            0
        }
    }

    /// The edge offspring of this generation, objective by objective.
    fn edge_offspring(&mut self) -> Vec<Vec<f64>> {
        let m = self.population.first().map_or(0, |(_, c)| c.values.len());
        let per = self.edge_count();
        if per == 0 {
            return Vec::new();
        }
        if self.edges.len() != m {
            self.edges = vec![
                Edge {
                    sigma: EDGE_SIGMA0,
                    best: f64::INFINITY,
                };
                m
            ];
        }
        let mut kids = Vec::with_capacity(per * m);
        for k in 0..m {
            let parent = self.best_in(k);
            self.edges[k].best = self.population[parent].1.values[k];
            let sigma = self.edges[k].sigma;
            for _ in 0..per {
                let x: Vec<f64> = self.population[parent]
                    .0
                    .iter()
                    .map(|&v| reflect(v + sigma * self.rng.sample::<f64, _>(StandardNormal)))
                    .collect();
                kids.push(x);
            }
        }
        kids
    }

    /// The 1/5 rule on a generation's evaluated offspring (`costs`, the edge
    /// offspring first, as [`Self::offspring`] made them).
    fn adapt_edges(&mut self, costs: &[Costs]) {
        let per = self.edge_count();
        for (k, edge) in self.edges.iter_mut().enumerate() {
            let improved = costs[k * per..(k + 1) * per]
                .iter()
                .any(|c| c.feasible() && c.values[k] < edge.best);
            let factor: f64 = if improved { 1.5 } else { 1.5f64.powf(-0.25) };
            edge.sigma = (edge.sigma * factor).clamp(EDGE_SIGMA_RANGE.0, EDGE_SIGMA_RANGE.1);
        }
    }

    /// Measures the crowding distance as `spacing` says (linear unless set).
    #[must_use]
    pub fn with_spacing(mut self, spacing: Spacing) -> Self {
        self.spacing = spacing;
        self
    }

    fn uniform(&mut self) -> Vec<f64> {
        (0..self.x0.len())
            .map(|_| self.rng.random::<f64>())
            .collect()
    }

    /// Binary tournament: lower rank wins, then larger crowding, then the
    /// first drawn.
    fn tournament(&mut self) -> usize {
        let n = self.population.len();
        let (a, b) = (self.rng.random_range(0..n), self.rng.random_range(0..n));
        let better = |i: usize, j: usize| {
            self.rank[i] < self.rank[j]
                || (self.rank[i] == self.rank[j] && self.crowding[i] > self.crowding[j])
        };
        if better(b, a) { b } else { a }
    }

    /// Simulated binary crossover of two parents in `[0, 1]^n`, the bounded
    /// form of Deb & Agrawal (as in NSGA-II's reference code): each
    /// coordinate is crossed with probability ½.
    fn sbx(&mut self, p1: &[f64], p2: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (mut c1, mut c2) = (p1.to_vec(), p2.to_vec());
        if self.rng.random::<f64>() > P_CROSSOVER {
            return (c1, c2);
        }
        let eta = ETA_CROSSOVER;
        for i in 0..p1.len() {
            if self.rng.random::<f64>() > 0.5 || (p1[i] - p2[i]).abs() < 1e-14 {
                continue;
            }
            let (y1, y2) = (p1[i].min(p2[i]), p1[i].max(p2[i]));
            let u = self.rng.random::<f64>();
            let spread = |beta: f64| {
                let alpha = 2.0 - beta.powf(-(eta + 1.0));
                if u <= 1.0 / alpha {
                    (u * alpha).powf(1.0 / (eta + 1.0))
                } else {
                    (1.0 / (2.0 - u * alpha)).powf(1.0 / (eta + 1.0))
                }
            };
            let d = y2 - y1;
            let bq1 = spread(1.0 + 2.0 * y1 / d);
            let bq2 = spread(1.0 + 2.0 * (1.0 - y2) / d);
            let a = (0.5 * ((y1 + y2) - bq1 * d)).clamp(0.0, 1.0);
            let b = (0.5 * ((y1 + y2) + bq2 * d)).clamp(0.0, 1.0);
            if self.rng.random::<f64>() < 0.5 {
                (c1[i], c2[i]) = (b, a);
            } else {
                (c1[i], c2[i]) = (a, b);
            }
        }
        (c1, c2)
    }

    /// Polynomial mutation (Deb's bounded form), each coordinate with
    /// probability 1/n.
    fn mutate(&mut self, x: &mut [f64]) {
        let n = x.len() as f64;
        let eta = ETA_MUTATION;
        for v in x.iter_mut() {
            if self.rng.random::<f64>() >= 1.0 / n {
                continue;
            }
            let y = *v;
            let u = self.rng.random::<f64>();
            let dq = if u < 0.5 {
                let b = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - y).powf(eta + 1.0);
                b.powf(1.0 / (eta + 1.0)) - 1.0
            } else {
                let b = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * y.powf(eta + 1.0);
                1.0 - b.powf(1.0 / (eta + 1.0))
            };
            *v = (y + dq).clamp(0.0, 1.0);
        }
    }

    /// A generation's offspring: the edge searches' first, then variation.
    fn offspring(&mut self) -> Vec<Vec<f64>> {
        let mut kids = self.edge_offspring();
        while kids.len() < self.size {
            match self.variation {
                Variation::Uniform => kids.push(self.uniform()),
                Variation::Genetic => {
                    let (a, b) = (self.tournament(), self.tournament());
                    let (pa, pb) = (self.population[a].0.clone(), self.population[b].0.clone());
                    let (mut c1, mut c2) = self.sbx(&pa, &pb);
                    self.mutate(&mut c1);
                    self.mutate(&mut c2);
                    kids.push(c1);
                    if kids.len() < self.size {
                        kids.push(c2);
                    }
                }
            }
        }
        kids
    }

    /// Keeps `size` of `pool`, sets the ranks and crowding for the next
    /// tournaments.
    fn survive(&mut self, pool: Vec<(Vec<f64>, Costs)>) {
        let costs: Vec<Costs> = pool.iter().map(|(_, c)| c.clone()).collect();
        let fronts = non_dominated_sort(&costs);
        let mut keep: Vec<(usize, usize, f64)> = Vec::with_capacity(self.size); // (index, rank, crowding)
        for (rank, front) in fronts.iter().enumerate() {
            let room = self.size - keep.len();
            if room == 0 {
                break;
            }
            let crowd = crowding_distance(&costs, front, self.spacing);
            if front.len() <= room {
                keep.extend(front.iter().zip(&crowd).map(|(&i, &d)| (i, rank, d)));
                continue;
            }
            let chosen: Vec<usize> = match self.survival {
                Survival::Crowding => {
                    let mut order: Vec<usize> = (0..front.len()).collect();
                    order.sort_by(|&a, &b| crowd[b].total_cmp(&crowd[a]).then(a.cmp(&b)));
                    order.truncate(room);
                    order.sort_unstable();
                    order
                }
                Survival::Hypervolume => least_contributors_removed(&costs, front, room),
            };
            keep.extend(chosen.into_iter().map(|k| (front[k], rank, crowd[k])));
        }
        let mut pool: Vec<Option<(Vec<f64>, Costs)>> = pool.into_iter().map(Some).collect();
        self.population = Vec::with_capacity(keep.len());
        self.rank = Vec::with_capacity(keep.len());
        self.crowding = Vec::with_capacity(keep.len());
        for (i, rank, d) in keep {
            if let Some(m) = pool[i].take() {
                self.population.push(m);
                self.rank.push(rank);
                self.crowding.push(d);
            }
        }
    }

    fn state_of(&self, state: EmoaState) -> EmoaState {
        match self.population.first() {
            Some((x, _)) => state.individual(x.clone()),
            None => state,
        }
    }
}

/// `v` reflected into `[0, 1]` (a step past a bound comes back the way it
/// went, so a search along a bound keeps moving along it).
fn reflect(v: f64) -> f64 {
    let r = v.rem_euclid(2.0);
    if r > 1.0 { 2.0 - r } else { r }
}

/// Which members of `front` (positions into it, increasing) remain after
/// removing the least hypervolume contributor until `room` are left. The
/// objectives are normalised to the front's range, with the reference 10 %
/// beyond its worst point, so that every objective weighs alike. An
/// infeasible front is cut by position (its members tie on violation).
fn least_contributors_removed(costs: &[Costs], front: &[usize], room: usize) -> Vec<usize> {
    let mut alive: Vec<usize> = (0..front.len()).collect();
    if !costs[front[0]].feasible() {
        alive.truncate(room);
        return alive;
    }
    let m = costs[front[0]].values.len();
    let (mut lo, mut hi) = (vec![f64::INFINITY; m], vec![f64::NEG_INFINITY; m]);
    for &i in front {
        for k in 0..m {
            lo[k] = lo[k].min(costs[i].values[k]);
            hi[k] = hi[k].max(costs[i].values[k]);
        }
    }
    let scaled: Vec<Vec<f64>> = front
        .iter()
        .map(|&i| {
            (0..m)
                .map(|k| {
                    let r = hi[k] - lo[k];
                    if r > 0.0 {
                        (costs[i].values[k] - lo[k]) / r
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let reference = vec![1.1; m];
    while alive.len() > room {
        let points: Vec<&[f64]> = alive.iter().map(|&k| scaled[k].as_slice()).collect();
        let contrib = contributions(&points, &reference);
        let mut worst = 0;
        for (j, c) in contrib.iter().enumerate() {
            if *c < contrib[worst] {
                worst = j;
            }
        }
        alive.remove(worst);
    }
    alive
}

impl<O> Solver<O, EmoaState> for Emoa
where
    O: CostFunction<Param = Vec<f64>, Output = Costs> + SyncAlias,
{
    fn name(&self) -> &str {
        match (self.variation, self.survival) {
            (Variation::Uniform, _) => "Random search (multi-objective)",
            (Variation::Genetic, Survival::Crowding) => "NSGA-II",
            (Variation::Genetic, Survival::Hypervolume) => "SMS-EMOA",
        }
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: EmoaState,
    ) -> Result<(EmoaState, Option<KV>), Error> {
        // x0 alone first: it is evaluated even when the run is cancelled
        // before it starts.
        let first = problem.cost(&self.x0)?;
        let mut xs = Vec::with_capacity(self.size - 1);
        while xs.len() + 1 < self.size {
            xs.push(self.uniform());
        }
        let costs = problem.bulk_cost(&xs)?;
        let mut pool = vec![(self.x0.clone(), first)];
        pool.extend(xs.into_iter().zip(costs));
        self.survive(pool);
        Ok((self.state_of(state), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: EmoaState,
    ) -> Result<(EmoaState, Option<KV>), Error> {
        let kids = self.offspring();
        let costs = problem.bulk_cost(&kids)?;
        self.adapt_edges(&costs);
        let mut pool = std::mem::take(&mut self.population);
        pool.extend(kids.into_iter().zip(costs));
        self.survive(pool);
        Ok((self.state_of(state), None))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variation_stays_in_the_box_and_is_seeded() {
        let mut e = Emoa::new(vec![0.5; 4], 8, Variation::Genetic, Survival::Crowding, 1).unwrap();
        let mut again = e.clone();
        for _ in 0..500 {
            let (p1, p2) = (e.uniform(), e.uniform());
            let (mut a, mut b) = e.sbx(&p1, &p2);
            e.mutate(&mut a);
            e.mutate(&mut b);
            assert!(a.iter().chain(&b).all(|v| (0.0..=1.0).contains(v)));
            let (q1, q2) = (again.uniform(), again.uniform());
            let (mut c, mut d) = again.sbx(&q1, &q2);
            again.mutate(&mut c);
            again.mutate(&mut d);
            assert_eq!((a, b), (c, d));
        }
    }

    #[test]
    fn sbx_children_average_to_their_parents_when_unclamped() {
        // SBX is symmetric about the parents' mean (before clamping).
        let mut e = Emoa::new(vec![0.5; 1], 8, Variation::Genetic, Survival::Crowding, 2).unwrap();
        for _ in 0..200 {
            let (a, b) = e.sbx(&[0.45], &[0.55]);
            if (0.0 < a[0] && a[0] < 1.0) && (0.0 < b[0] && b[0] < 1.0) {
                assert!((a[0] + b[0] - 1.0).abs() < 1e-12, "{a:?} {b:?}");
            }
        }
    }

    fn costs(values: &[f64]) -> Costs {
        Costs {
            values: values.to_vec(),
            violation: 0.0,
        }
    }

    /// Two spheres in 10-D, centred on opposite corners of the box.
    fn spheres(x: &[f64]) -> Costs {
        let d = |c: f64| x.iter().map(|v| (v - c).powi(2)).sum::<f64>();
        costs(&[d(0.1), d(0.9)])
    }

    /// `generations` generations of `e` on `f`, as `next_iter` runs them;
    /// every evaluated cost.
    fn run(e: &mut Emoa, f: fn(&[f64]) -> Costs, generations: usize) -> Vec<Costs> {
        let mut pool: Vec<(Vec<f64>, Costs)> = vec![(e.x0.clone(), f(&e.x0))];
        while pool.len() < e.size {
            let x = e.uniform();
            pool.push((x.clone(), f(&x)));
        }
        let mut seen: Vec<Costs> = pool.iter().map(|(_, c)| c.clone()).collect();
        e.survive(pool);
        for _ in 0..generations {
            let kids = e.offspring();
            let c: Vec<Costs> = kids.iter().map(|x| f(x)).collect();
            e.adapt_edges(&c);
            seen.extend(c.iter().cloned());
            let mut pool = std::mem::take(&mut e.population);
            pool.extend(kids.into_iter().zip(c));
            e.survive(pool);
        }
        seen
    }

    #[test]
    fn edge_offspring_come_first_from_each_objectives_best_member() {
        let mut e = Emoa::new(vec![0.5; 10], 20, Variation::Genetic, Survival::Crowding, 3)
            .unwrap()
            .with_edges(3);
        run(&mut e, spheres, 2);
        let best: Vec<Vec<f64>> = (0..2)
            .map(|k| e.population[e.best_in(k)].0.clone())
            .collect();
        let kids = e.offspring();
        assert_eq!(kids.len(), 20);
        for (j, kid) in kids.iter().enumerate().take(6) {
            let parent = &best[j / 3];
            let sigma = e.edges[j / 3].sigma;
            assert!(kid.iter().all(|v| (0.0..=1.0).contains(v)));
            let far = kid
                .iter()
                .zip(parent)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                far <= 6.0 * sigma,
                "edge kid {j} is {far} from its parent (σ {sigma})"
            );
        }
        // At most half the population goes to the edges.
        let e = Emoa::new(vec![0.5; 10], 20, Variation::Genetic, Survival::Crowding, 3)
            .unwrap()
            .with_edges(50);
        let mut e2 = e.clone();
        run(&mut e2, spheres, 1);
        assert_eq!(e2.edge_count(), 5);
        // None for random search, nor with one objective.
        let mut r = Emoa::new(vec![0.5; 10], 20, Variation::Uniform, Survival::Crowding, 3)
            .unwrap()
            .with_edges(3);
        run(&mut r, spheres, 1);
        assert_eq!(r.edge_count(), 0);
    }

    #[test]
    fn edge_steps_follow_the_one_fifth_rule() {
        let mut e = Emoa::new(vec![0.5; 10], 20, Variation::Genetic, Survival::Crowding, 4)
            .unwrap()
            .with_edges(2);
        run(&mut e, spheres, 1);
        e.edges[0].best = 1.0;
        e.edges[1].best = 1.0;
        let s = (e.edges[0].sigma, e.edges[1].sigma);
        // Objective 0 improved by its second edge kid; objective 1 by none
        // of its own (an improvement of objective 1 by objective 0's kids
        // does not count, nor an infeasible one).
        let mut infeasible = costs(&[2.0, 0.5]);
        infeasible.violation = 1.0;
        let c = [
            costs(&[2.0, 0.5]),
            costs(&[0.5, 2.0]),
            infeasible,
            costs(&[2.0, 1.0]),
        ];
        e.adapt_edges(&c);
        assert!((e.edges[0].sigma - 1.5 * s.0).abs() < 1e-15);
        assert!((e.edges[1].sigma - s.1 * 1.5f64.powf(-0.25)).abs() < 1e-15);
        for v in [-0.25, 1.25, 2.5, -3.0] {
            assert!((0.0..=1.0).contains(&reflect(v)), "{v}");
        }
        assert_eq!(reflect(1.25), 0.75);
        assert_eq!(reflect(-0.25), 0.25);
    }

    /// What the edges are for: the same budget reaches further along each
    /// objective (seeds 1–5, every one of them).
    #[test]
    fn edges_reach_the_ends_of_the_front() {
        for seed in 1..=5 {
            let reach = |edges: usize| {
                let mut e = Emoa::new(
                    vec![0.5; 10],
                    20,
                    Variation::Genetic,
                    Survival::Crowding,
                    seed,
                )
                .unwrap()
                .with_edges(edges);
                let seen = run(&mut e, spheres, 30);
                (0..2)
                    .map(|k| {
                        seen.iter()
                            .map(|c| c.values[k])
                            .fold(f64::INFINITY, f64::min)
                    })
                    .collect::<Vec<f64>>()
            };
            let (without, with) = (reach(0), reach(4));
            for k in 0..2 {
                assert!(
                    with[k] < without[k],
                    "seed {seed}, objective {k}: {} with edges, {} without",
                    with[k],
                    without[k]
                );
            }
        }
    }

    #[test]
    fn hypervolume_survival_drops_the_crowded_middle() {
        // Five points on a line front; keeping four must drop one of the
        // two nearly coincident ones (the smallest contribution).
        let costs: Vec<Costs> = [[0.0, 4.0], [1.0, 3.0], [1.01, 2.99], [3.0, 1.0], [4.0, 0.0]]
            .iter()
            .map(|v| Costs {
                values: v.to_vec(),
                violation: 0.0,
            })
            .collect();
        let kept = least_contributors_removed(&costs, &[0, 1, 2, 3, 4], 4);
        assert_eq!(kept.len(), 4);
        assert!(kept.contains(&0) && kept.contains(&3) && kept.contains(&4));
        assert!(!(kept.contains(&1) && kept.contains(&2)));
    }
}
