//! (μ/μ_w, λ)-CMA-ES as an argmin [`Solver`].
//!
//! The algorithm and every default constant follow Hansen, N. (2016), *The CMA
//! Evolution Strategy: A Tutorial*, arXiv:1604.00772, Appendix A ("Algorithm
//! summary") and its Table 1 ("Default strategy parameters"), with positive
//! recombination weights only (no active CMA): weighted recombination of the
//! μ best, cumulative step-size adaptation (CSA), rank-one update through the
//! evolution path `p_c` (with the `h_σ` stall) and rank-μ update.
//!
//! # Box handling: repair by projection
//!
//! A sample `x = m + σ·B·D·z` that leaves `[0, 1]^n` is projected onto the box
//! (coordinate-wise clamp) and the *repaired* point is both evaluated and used
//! in the update (Lamarckian repair): its step is `y = (x_repaired − m)/σ`.
//! Because repair changes the step, `y` may be unlikely under `N(0, C)`; as
//! for injected solutions (Hansen 2011, *Injecting External Solutions Into
//! CMA-ES*, arXiv:1110.4181) its Mahalanobis length `‖C^{-1/2} y‖` is clipped
//! to `√n + 2n/(n+2)` before it enters the mean, path and covariance updates.
//! Clipping shortens `y` towards the mean, so with `m` in the box (it starts
//! at `x0` and each new mean is a convex combination of points of the segments
//! from `m` to in-box points) the mean never leaves the box either.
//! Resampling was rejected: near a face of the box in 30 dimensions most
//! samples would be rejected, and it biases the step lengths CSA relies on.

use super::{OptimError, Race, RacingCost};
use argmin::core::{
    Error, KV, PopulationState, Problem, Solver, SyncAlias, TerminationReason, TerminationStatus,
};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::VecDeque;

/// State type CMA-ES runs on: the individual is the best of the generation.
pub type CmaesState = PopulationState<Vec<f64>, f64>;

/// Why CMA-ES stopped by itself (Hansen 2016, Appendix B, termination
/// criteria). All but `EigenFailed` are reported to argmin as
/// `SolverConverged`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CmaesStop {
    /// The best costs of the last `10 + ⌈30n/λ⌉` generations and all costs of
    /// the current one lie within `1e-12`.
    TolFun,
    /// Every coordinate's standard deviation and `σ·p_c` are below `1e-12·σ0`.
    TolX,
    /// Adding 0.2 standard deviations to some coordinate of the mean does not
    /// change it (floating-point resolution reached).
    NoEffectCoord,
    /// The condition number of `C` exceeds `1e14`.
    ConditionCov,
    /// The eigendecomposition of `C` did not converge.
    EigenFailed,
}

/// The CMA-ES solver. See the [module docs](self).
#[derive(Clone, Debug)]
pub struct Cmaes {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    /// `E‖N(0, I)‖`.
    chi_n: f64,

    mean: DVector<f64>,
    sigma: f64,
    cov: DMatrix<f64>,
    /// Eigenvectors of `cov` (columns).
    b: DMatrix<f64>,
    /// Square roots of the eigenvalues of `cov`.
    d: DVector<f64>,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    generation: u64,
    rng: ChaCha8Rng,

    tol_fun: f64,
    tol_x: f64,
    max_condition: f64,
    /// Best cost of each of the last generations, for TolFun.
    history: VecDeque<f64>,
    stop: Option<CmaesStop>,
}

impl Cmaes {
    /// Initial step size in the unit box. The tutorial's advice is σ ≈ ¼–⅓ of
    /// the range where the optimum is expected; with the mean in the box this
    /// reaches most of it in one standard deviation.
    pub const DEFAULT_SIGMA0: f64 = 0.3;

    /// Default population size `λ = 4 + ⌊3 ln n⌋` (Table 1).
    pub fn default_lambda(n: usize) -> usize {
        4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize
    }

    /// A CMA-ES with mean `x0` (in the box), step size `sigma0` and the
    /// default population size.
    ///
    /// # Errors
    ///
    /// Empty `x0`, or `sigma0` not positive and finite.
    pub fn new(x0: Vec<f64>, sigma0: f64, seed: u64) -> Result<Self, OptimError> {
        let n = x0.len();
        Self::with_lambda(x0, sigma0, seed, Self::default_lambda(n))
    }

    /// As [`Cmaes::new`] with population size `lambda` (at least 2).
    ///
    /// # Errors
    ///
    /// Empty `x0`, `sigma0` not positive and finite, `lambda < 2`.
    pub fn with_lambda(
        x0: Vec<f64>,
        sigma0: f64,
        seed: u64,
        lambda: usize,
    ) -> Result<Self, OptimError> {
        let n = x0.len();
        if n == 0 {
            return Err(OptimError::InvalidParameter("CMA-ES: empty x0".into()));
        }
        if !(sigma0.is_finite() && sigma0 > 0.0) {
            return Err(OptimError::InvalidParameter(format!(
                "CMA-ES: sigma0 must be positive, got {sigma0}"
            )));
        }
        if lambda < 2 {
            return Err(OptimError::InvalidParameter(format!(
                "CMA-ES: lambda must be at least 2, got {lambda}"
            )));
        }
        let nf = n as f64;
        // Table 1: μ = ⌊λ/2⌋, w'_i = ln((λ+1)/2) − ln i, normalised to sum 1.
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        // Table 1, step-size control.
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        // Table 1, covariance matrix adaptation (α_cov = 2).
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            (2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff)).min(1.0 - c_1);
        // The tutorial's approximation of E‖N(0, I)‖.
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Ok(Self {
            n,
            lambda,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            mean: DVector::from_vec(x0),
            sigma: sigma0,
            cov: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            d: DVector::from_element(n, 1.0),
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            generation: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            // Stopping criteria, Hansen's recommended defaults (tutorial
            // Appendix B, termination criteria): TolFun 1e-12, TolX 1e-12·σ0, ConditionCov 1e14.
            tol_fun: 1e-12,
            tol_x: 1e-12 * sigma0,
            max_condition: 1e14,
            history: VecDeque::new(),
            stop: None,
        })
    }

    /// Population size λ.
    pub fn lambda(&self) -> usize {
        self.lambda
    }

    /// Current step size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Current mean.
    pub fn mean(&self) -> &[f64] {
        self.mean.as_slice()
    }

    /// Which stopping criterion fired, if any.
    pub fn stop_reason(&self) -> Option<CmaesStop> {
        self.stop
    }

    /// Draws one candidate: returns the (repaired) point and its step `y`.
    fn sample(&mut self, clip: f64) -> (Vec<f64>, DVector<f64>) {
        let z = DVector::from_fn(self.n, |_, _| self.rng.sample::<f64, _>(StandardNormal));
        let y = &self.b * z.component_mul(&self.d);
        let x = &self.mean + self.sigma * &y;
        let repaired: Vec<f64> = x.iter().map(|v| v.clamp(0.0, 1.0)).collect();
        if repaired.iter().zip(x.iter()).all(|(r, v)| r == v) {
            return (repaired, y);
        }
        let mut y = (DVector::from_column_slice(&repaired) - &self.mean) / self.sigma;
        let len = self.mahalanobis(&y);
        if len > clip {
            y *= clip / len;
        }
        (repaired, y)
    }

    /// `‖C^{-1/2} y‖ = ‖D^{-1} Bᵀ y‖`.
    fn mahalanobis(&self, y: &DVector<f64>) -> f64 {
        (self.b.transpose() * y).component_div(&self.d).norm()
    }

    /// Eigendecomposition of the (symmetrised) covariance. Returns `false` if
    /// it failed to converge, leaving `b` and `d` as they were.
    fn decompose(&mut self) -> bool {
        let sym = (&self.cov + self.cov.transpose()) * 0.5;
        self.cov = sym.clone();
        match SymmetricEigen::try_new(sym, f64::EPSILON, 100 * self.n * self.n + 1000) {
            Some(eig) => {
                // Round-off can make a tiny eigenvalue negative; floor it.
                self.d = eig.eigenvalues.map(|v| v.max(f64::MIN_POSITIVE).sqrt());
                self.b = eig.eigenvectors;
                true
            }
            None => false,
        }
    }

    /// The update of Appendix A from the steps of the generation, sorted best
    /// first.
    fn update(&mut self, sorted_steps: &[&DVector<f64>]) {
        let n = self.n as f64;
        let mut y_w = DVector::zeros(self.n);
        for (w, y) in self.weights.iter().zip(sorted_steps) {
            y_w += *w * *y;
        }
        // Mean (c_m = 1).
        self.mean += self.sigma * &y_w;
        // CSA: p_σ ← (1−c_σ) p_σ + √(c_σ(2−c_σ)μ_eff) C^{-1/2} y_w.
        let c_inv_sqrt_yw = &self.b * (self.b.transpose() * &y_w).component_div(&self.d);
        self.p_sigma = (1.0 - self.c_sigma) * &self.p_sigma
            + (self.c_sigma * (2.0 - self.c_sigma) * self.mu_eff).sqrt() * c_inv_sqrt_yw;
        let ps_norm = self.p_sigma.norm();
        // h_σ: stall the rank-one path while ‖p_σ‖ is large, which happens
        // early on or after σ grew quickly.
        let g = self.generation as f64 + 1.0;
        let h_sigma = ps_norm / (1.0 - (1.0 - self.c_sigma).powf(2.0 * g)).sqrt()
            < (1.4 + 2.0 / (n + 1.0)) * self.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        self.p_c = (1.0 - self.c_c) * &self.p_c
            + h * (self.c_c * (2.0 - self.c_c) * self.mu_eff).sqrt() * &y_w;
        // C ← (1 + c1 δ(h_σ) − c1 − cμ Σw) C + c1 p_c p_cᵀ + cμ Σ w_i y_i y_iᵀ,
        // Σw = 1 with positive weights.
        let delta_h = (1.0 - h) * self.c_c * (2.0 - self.c_c);
        let mut cov = (1.0 + self.c_1 * delta_h - self.c_1 - self.c_mu) * &self.cov;
        cov += self.c_1 * &self.p_c * self.p_c.transpose();
        for (w, y) in self.weights.iter().zip(sorted_steps) {
            cov += (self.c_mu * w) * *y * y.transpose();
        }
        self.cov = cov;
        // σ ← σ exp((c_σ/d_σ)(‖p_σ‖/E‖N(0,I)‖ − 1)).
        self.sigma *= ((self.c_sigma / self.d_sigma) * (ps_norm / self.chi_n - 1.0)).exp();
        self.generation += 1;
    }

    /// Hansen's termination criteria (tutorial Appendix B), checked after
    /// each generation.
    fn check_stop(&mut self, costs: &[f64]) {
        let best = costs.iter().copied().fold(f64::INFINITY, f64::min);
        let history_len = 10 + (30.0 * self.n as f64 / self.lambda as f64).ceil() as usize;
        self.history.push_back(best);
        while self.history.len() > history_len {
            self.history.pop_front();
        }
        // TolFun: range of the recent bests and of this generation.
        if self.history.len() == history_len {
            let (lo, hi) = self
                .history
                .iter()
                .chain(costs)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &c| {
                    (lo.min(c), hi.max(c))
                });
            if hi - lo < self.tol_fun {
                self.stop = Some(CmaesStop::TolFun);
                return;
            }
        }
        // TolX: all coordinate deviations and σ·p_c below tol_x.
        let max_sd = self
            .cov
            .diagonal()
            .iter()
            .fold(0.0f64, |a, &c| a.max(c.sqrt()));
        let max_pc = self.p_c.amax();
        if self.sigma * max_sd < self.tol_x && self.sigma * max_pc < self.tol_x {
            self.stop = Some(CmaesStop::TolX);
            return;
        }
        // NoEffectCoord: adding 0.2 standard deviations leaves m unchanged.
        if (0..self.n).any(|i| {
            let m = self.mean[i];
            m + 0.2 * self.sigma * self.cov[(i, i)].sqrt() == m
        }) {
            self.stop = Some(CmaesStop::NoEffectCoord);
            return;
        }
        // ConditionCov.
        let (dmin, dmax) = self.d.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
        if (dmax / dmin).powi(2) > self.max_condition {
            self.stop = Some(CmaesStop::ConditionCov);
        }
    }
}

impl<O> Solver<O, CmaesState> for Cmaes
where
    O: RacingCost + SyncAlias,
{
    fn name(&self) -> &str {
        "CMA-ES"
    }

    /// Evaluates the start mean, so that the run's first evaluation is `x0`.
    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: CmaesState,
    ) -> Result<(CmaesState, Option<KV>), Error> {
        let x0 = self.mean.as_slice().to_vec();
        let cost = problem.cost(&x0)?;
        Ok((state.individual(x0).cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: CmaesState,
    ) -> Result<(CmaesState, Option<KV>), Error> {
        let n = self.n as f64;
        let clip = n.sqrt() + 2.0 * n / (n + 2.0);
        let (xs, ys): (Vec<Vec<f64>>, Vec<DVector<f64>>) =
            (0..self.lambda).map(|_| self.sample(clip)).unzip();
        // Only the μ parents' costs enter the update (positive weights only).
        let race = Race::KeepBest(self.weights.len());
        let costs = problem.bulk_problem("cost_count", xs.len(), |p| p.race_cost(&xs, &race))?;
        // Stable sort: ties keep sampling order, so the ranking is a function
        // of the costs alone.
        let mut order: Vec<usize> = (0..self.lambda).collect();
        order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
        let sorted: Vec<&DVector<f64>> = order.iter().map(|&i| &ys[i]).collect();
        self.update(&sorted);
        // Flat fitness (tutorial Appendix B): if the best and the
        // ⌈0.1 + λ/4⌉-th best cost are equal, selection carries no
        // information and CSA would shrink σ; widen the search instead. For us
        // this is mostly a plateau of failed simulations (`FAILED_COST`).
        let k = (0.1 + self.lambda as f64 / 4.0).ceil() as usize;
        if costs[order[0]] == costs[order[k.clamp(1, self.lambda) - 1]] {
            self.sigma *= (0.2 + self.c_sigma / self.d_sigma).exp();
        }
        if !self.decompose() {
            self.stop = Some(CmaesStop::EigenFailed);
        } else {
            self.check_stop(&costs);
        }
        let best = order[0];
        let kv = argmin::kv!("sigma" => self.sigma;);
        Ok((
            state.individual(xs[best].clone()).cost(costs[best]),
            Some(kv),
        ))
    }

    fn terminate(&mut self, _state: &CmaesState) -> TerminationStatus {
        match self.stop {
            Some(CmaesStop::EigenFailed) => TerminationStatus::Terminated(
                TerminationReason::SolverExit("CMA-ES: eigendecomposition failed".into()),
            ),
            Some(_) => TerminationStatus::Terminated(TerminationReason::SolverConverged),
            None => TerminationStatus::NotTerminated,
        }
    }
}
