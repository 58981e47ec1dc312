//! The surrogate of lq-CMA-ES (Hansen 2019, *A Global Surrogate Assisted
//! CMA-ES*, GECCO, arXiv:1905.00294; pycma's `cma.fitness_models` is the
//! reference implementation and the source of the constants below).
//!
//! [`LqModel`] is a linear-quadratic model of the cost fitted to an archive of
//! the most recent true evaluations; [`Surrogate::screen`] uses it to rank a
//! CMA-ES generation with as few true evaluations as the model's accuracy
//! allows. [`Cmaes`](super::Cmaes) takes a surrogate as a parameter
//! ([`Cmaes::with_surrogate`](super::Cmaes::with_surrogate)): the update,
//! restarts and termination criteria are the ones of plain CMA-ES, applied to
//! the ranking this module returns.
//!
//! # The model
//!
//! Its complexity grows with the archive: linear (`n + 1` coefficients), then
//! diagonal-quadratic (`2n + 1`), then full quadratic (`(n + 1)(n + 2)/2`),
//! each as soon as `¾·size ≥ 1.1·df` (pycma's `truncation_ratio` and
//! `min_relative_size`). The archive keeps the most recent
//! `max(2·df_full, λ)` evaluations. A fit uses the
//! `min(size, max(df + 2, ⌊¾(size + 1)⌋))` best of them, weighted linearly
//! from 20 (best) down to 1, by weighted least squares.
//!
//! Coordinates are centred on the archive's best point and scaled by the
//! spread of the fitted points before the features are formed. Least squares
//! is invariant to that affine change of variables, but late in a run the
//! points lie within `σ ≈ 1e-3` of each other, and without it the columns
//! `1`, `x_i` and `x_i²` would be nearly collinear. The normal equations are
//! solved by Cholesky: an SVD of the `2·df × df` weighted design (650 × 325
//! in 24 dimensions) took too long to refit several times per generation. A
//! linear model of fewer points than coefficients (the first generations)
//! and singular normal equations take the pseudo-inverse's minimum-norm
//! solution, as pycma does throughout.

//! # Budget, racing, determinism
//!
//! Only true evaluations count against the budget; the model's values are
//! free. Every true evaluation is asked for with [`Race::Exact`]
//! (`super::Race`): racing reports a loser's lower bound, which is sound for
//! plain CMA-ES because only the order of the μ best matters, but here the
//! costs are data points of a least-squares fit and of Kendall's τ, and a
//! lower bound there would be a wrong value, not merely a loser. (Racing
//! the candidates the model ranks worst would save little: the surrogate
//! flies mostly one or two candidates a generation, its best.) When the
//! budget ends within a generation, [`Surrogate::screen`] is given fewer
//! costs than it asked for and lets the model rank the rest: no refused
//! candidate's `FAILED_COST` enters the archive. Everything here runs on the
//! solver's thread, in a fixed order, and the true costs come back in input
//! order, so a run is the same at any thread count.
//!
//! [`Race::Exact`]: super::Race::Exact

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

use super::OptimError;

/// Kendall's τ above which the model's ranking is used (the paper's and
/// pycma's `tau_truth_threshold`).
pub const TAU_TRUST: f64 = 0.85;

/// The fraction of the archive a fit uses, best first (pycma's
/// `truncation_ratio`).
const TRUNCATION: f64 = 0.75;
/// A complexity is used once `TRUNCATION·size ≥ MIN_RELATIVE·df`.
const MIN_RELATIVE: f64 = 1.1;
/// The archive keeps `MAX_RELATIVE·df_full` points (or λ, if more).
const MAX_RELATIVE: usize = 2;
/// Weight of the best fitted point; the worst has 1.
const MAX_WEIGHT: f64 = 20.0;

/// The terms of a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Complexity {
    /// `c + bᵀx`.
    Linear,
    /// `c + bᵀx + Σ q_i x_i²`.
    Diagonal,
    /// `c + bᵀx + Σ_{i ≤ j} q_ij x_i x_j`.
    Full,
}

impl Complexity {
    /// Degrees of freedom (coefficients) in `n` dimensions.
    pub fn df(self, n: usize) -> usize {
        match self {
            Complexity::Linear => n + 1,
            Complexity::Diagonal => 2 * n + 1,
            Complexity::Full => (n + 1) * (n + 2) / 2,
        }
    }
}

/// A fitted model: coefficients of the features of `u = (x − offset)/scale`.
#[derive(Clone, Debug)]
struct Fit {
    complexity: Complexity,
    offset: DVector<f64>,
    scale: DVector<f64>,
    coef: DVector<f64>,
}

impl Fit {
    fn value(&self, x: &[f64]) -> f64 {
        let z = features(self.complexity, &self.unit(x));
        self.coef.dot(&z)
    }

    fn unit(&self, x: &[f64]) -> DVector<f64> {
        DVector::from_fn(x.len(), |i, _| (x[i] - self.offset[i]) / self.scale[i])
    }

    /// Gradient at `u = 0` and Hessian, in `u`.
    fn derivatives(&self) -> (DVector<f64>, DMatrix<f64>) {
        let n = self.offset.len();
        let b = DVector::from_fn(n, |i, _| self.coef[1 + i]);
        let mut h = DMatrix::zeros(n, n);
        if self.complexity >= Complexity::Diagonal {
            for i in 0..n {
                h[(i, i)] = 2.0 * self.coef[1 + n + i];
            }
        }
        if self.complexity == Complexity::Full {
            let mut k = 1 + 2 * n;
            for i in 0..n {
                for j in i + 1..n {
                    h[(i, j)] = self.coef[k];
                    h[(j, i)] = self.coef[k];
                    k += 1;
                }
            }
        }
        (b, h)
    }
}

/// `[1, u, u², u_i u_j (i < j)]` as far as `complexity` goes.
fn features(complexity: Complexity, u: &DVector<f64>) -> DVector<f64> {
    let n = u.len();
    let mut z = Vec::with_capacity(complexity.df(n));
    z.push(1.0);
    z.extend(u.iter());
    if complexity >= Complexity::Diagonal {
        z.extend(u.iter().map(|v| v * v));
    }
    if complexity == Complexity::Full {
        for i in 0..n {
            for j in i + 1..n {
                z.push(u[i] * u[j]);
            }
        }
    }
    DVector::from_vec(z)
}

/// The linear-quadratic model and its archive. See the [module docs](self).
#[derive(Clone, Debug)]
pub struct LqModel {
    n: usize,
    /// True evaluations, newest first (each generation's sorted by cost).
    archive: VecDeque<(Vec<f64>, f64)>,
    /// The least number of points the archive keeps (λ).
    min_size: usize,
    fit: Option<Fit>,
}

impl LqModel {
    /// An empty model in `n` dimensions.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            archive: VecDeque::new(),
            min_size: 0,
            fit: None,
        }
    }

    /// Points in the archive.
    pub fn len(&self) -> usize {
        self.archive.len()
    }

    /// The archive, newest first.
    #[cfg(test)]
    pub(crate) fn points(&self) -> impl Iterator<Item = &(Vec<f64>, f64)> {
        self.archive.iter()
    }

    /// Is the archive empty?
    pub fn is_empty(&self) -> bool {
        self.archive.is_empty()
    }

    /// The most points the archive keeps.
    pub fn capacity(&self) -> usize {
        (MAX_RELATIVE * Complexity::Full.df(self.n)).max(self.min_size)
    }

    /// The most complex model the archive supports.
    pub fn complexity(&self) -> Complexity {
        let size = self.archive.len() as f64;
        [Complexity::Full, Complexity::Diagonal]
            .into_iter()
            .find(|c| TRUNCATION * size >= MIN_RELATIVE * c.df(self.n) as f64)
            .unwrap_or(Complexity::Linear)
    }

    /// Adds a true evaluation (the newest), dropping the oldest beyond
    /// [`Self::capacity`]. The model is refitted by [`Self::fit`] only.
    pub fn push(&mut self, x: &[f64], cost: f64) {
        self.archive.push_front((x.to_vec(), cost));
        while self.archive.len() > self.capacity() {
            self.archive.pop_back();
        }
    }

    /// Sorts the newest `k` points by cost (pycma's `sort`), so that which
    /// of a generation's points are the "most recent" ones is a function of
    /// the costs, not of the order of evaluation.
    fn sort_newest(&mut self, k: usize) {
        let k = k.min(self.archive.len());
        self.archive.make_contiguous()[..k].sort_by(|a, b| a.1.total_cmp(&b.1));
    }

    /// Refits the model to the archive; an empty archive has no model.
    pub fn fit(&mut self) {
        let size = self.archive.len();
        if size == 0 {
            self.fit = None;
            return;
        }
        let complexity = self.complexity();
        let df = complexity.df(self.n);
        let used = size.min((df + 2).max((TRUNCATION * (size + 1) as f64) as usize));
        // Best first; ties by recency, so the choice is a function of the
        // archive alone.
        let mut order: Vec<usize> = (0..size).collect();
        order.sort_by(|&a, &b| self.archive[a].1.total_cmp(&self.archive[b].1));
        order.truncate(used);
        let offset = DVector::from_column_slice(&self.archive[order[0]].0);
        let scale = DVector::from_fn(self.n, |i, _| {
            let ms = order
                .iter()
                .map(|&k| (self.archive[k].0[i] - offset[i]).powi(2))
                .sum::<f64>()
                / used as f64;
            if ms > 0.0 { ms.sqrt() } else { 1.0 }
        });
        let mut fit = Fit {
            complexity,
            offset,
            scale,
            coef: DVector::zeros(df),
        };
        // Rows w_k·z_k, right-hand side w_k·f_k: the weights multiply the
        // residuals (pycma's `weighted_array`).
        let mut a = DMatrix::zeros(used, df);
        let mut rhs = DVector::zeros(used);
        for (row, &k) in order.iter().enumerate() {
            let w = if used == 1 {
                MAX_WEIGHT
            } else {
                MAX_WEIGHT - (MAX_WEIGHT - 1.0) * row as f64 / (used - 1) as f64
            };
            let (x, f) = &self.archive[k];
            let z = features(complexity, &fit.unit(x));
            a.row_mut(row).copy_from(&(z * w).transpose());
            rhs[row] = w * f;
        }
        let coef = if used < df {
            // A linear model of fewer points than coefficients: pycma's
            // pseudo-inverse, the minimum-norm solution; the design is small.
            svd_solve(a, &rhs)
        } else {
            // `aᵀ·a` through the general product, which nalgebra hands to
            // `matrixmultiply`; `tr_mul` forms it from dot products, slower.
            let at = a.transpose();
            match (&at * &a).cholesky() {
                Some(ch) => ch.solve(&(&at * &rhs)),
                // Singular normal equations (a coordinate constant over the
                // fitted points, such as one clamped to a face of the box).
                None => svd_solve(a, &rhs),
            }
        };
        if coef.iter().all(|c| c.is_finite()) {
            fit.coef = coef;
            self.fit = Some(fit);
        } else {
            self.fit = None;
        }
    }

    /// The model's value at `x`; `None` before the first fit.
    pub fn value(&self, x: &[f64]) -> Option<f64> {
        self.fit.as_ref().map(|f| f.value(x))
    }

    /// The fitted model's gradient at `x` and its Hessian, in the
    /// coordinates of the box.
    pub fn derivatives(&self, x: &[f64]) -> Option<(DVector<f64>, DMatrix<f64>)> {
        let fit = self.fit.as_ref()?;
        let (b, h_u) = fit.derivatives();
        let u = fit.unit(x);
        let g_u = b + &h_u * u;
        let s = &fit.scale;
        let g = g_u.component_div(s);
        let h = DMatrix::from_fn(self.n, self.n, |i, j| h_u[(i, j)] / (s[i] * s[j]));
        Some((g, h))
    }

    /// The stationary point of a quadratic model (its minimiser when the
    /// Hessian is positive definite); `None` for a linear model or a
    /// singular Hessian.
    pub fn minimiser(&self) -> Option<Vec<f64>> {
        let fit = self.fit.as_ref()?;
        if fit.complexity == Complexity::Linear {
            return None;
        }
        let (b, h) = fit.derivatives();
        let u = h.lu().solve(&(-b))?;
        Some(
            (0..self.n)
                .map(|i| fit.offset[i] + fit.scale[i] * u[i])
                .collect(),
        )
    }

    /// Kendall's τ between the true costs of the `number` newest archive
    /// points and the model's values there; 0 with fewer than 3 points or
    /// no model (pycma's `kendall`).
    pub fn tau(&self, number: usize) -> f64 {
        let number = number.min(self.archive.len());
        let Some(fit) = &self.fit else { return 0.0 };
        if number < 3 {
            return 0.0;
        }
        let (truth, model): (Vec<f64>, Vec<f64>) = self
            .archive
            .iter()
            .take(number)
            .map(|(x, f)| (*f, fit.value(x)))
            .unzip();
        kendall_tau(&truth, &model)
    }
}

/// The least-squares solution of `a·c = rhs` of least norm, singular values
/// below `1e-12` of the largest taken as zero (numpy's `pinv` uses `1e-15`;
/// the fallback is for nearly singular designs, where more is noise).
fn svd_solve(a: DMatrix<f64>, rhs: &DVector<f64>) -> DVector<f64> {
    let cols = a.ncols();
    let svd = a.svd(true, true);
    let eps = 1e-12 * svd.singular_values.max();
    svd.solve(rhs, eps).unwrap_or_else(|_| DVector::zeros(cols))
}

/// Kendall's rank correlation τ_a of two equally long sequences, a pair tied
/// in both counting one half (pycma's `_kendall_tau`); 0 for fewer than two.
pub fn kendall_tau(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    if n < 2 {
        return 0.0;
    }
    let sign = |v: f64| {
        if v > 0.0 {
            1.0
        } else if v < 0.0 {
            -1.0
        } else {
            0.0
        }
    };
    let mut s = 0.0;
    for i in 0..n {
        for j in 0..i {
            let (da, db) = (sign(a[i] - a[j]), sign(b[i] - b[j]));
            s += da * db;
            if da == 0.0 && db == 0.0 {
                s += 0.5;
            }
        }
    }
    2.0 * s / (n * (n - 1)) as f64
}

/// What [`Surrogate::screen`] made of a generation.
#[derive(Clone, Debug)]
pub(crate) struct Screened {
    /// The values to rank the generation by: the true costs if all were
    /// evaluated, else the model's values shifted so that their least is
    /// the least true cost of the generation (pycma's `surrogate_values`).
    pub values: Vec<f64>,
    /// The true cost of each candidate that was evaluated.
    pub exact: Vec<Option<f64>>,
    /// Candidates evaluated.
    pub evaluated: usize,
    /// Kendall's τ of the last check.
    pub tau: f64,
}

/// The surrogate's whole state between two generations, for a checkpoint:
/// the archive (newest first) and the least number of points it keeps.
/// The fit is not in it: between generations the model is always fitted to
/// the archive as it stands (every change is followed by a refit), and a
/// fit is a function of the archive, so [`Surrogate::from_checkpoint`]
/// refits and gets the same coefficients bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurrogateCheckpoint {
    min_size: usize,
    archive: Vec<(Vec<f64>, f64)>,
}

/// lq-CMA-ES's surrogate: the model and the rule that decides how many
/// candidates of a generation are truly evaluated.
#[derive(Clone, Debug)]
pub struct Surrogate {
    model: LqModel,
}

impl Surrogate {
    /// A surrogate with an empty archive in `n` dimensions.
    pub fn new(n: usize) -> Self {
        Self {
            model: LqModel::new(n),
        }
    }

    /// The state to checkpoint.
    pub fn checkpoint(&self) -> SurrogateCheckpoint {
        SurrogateCheckpoint {
            min_size: self.model.min_size,
            archive: self.model.archive.iter().cloned().collect(),
        }
    }

    /// The surrogate exactly as it was when `c` was taken, in `n`
    /// dimensions.
    ///
    /// # Errors
    ///
    /// An archive point of another dimension, or more points than the
    /// archive keeps.
    pub fn from_checkpoint(c: &SurrogateCheckpoint, n: usize) -> Result<Self, OptimError> {
        let mut model = LqModel::new(n);
        model.min_size = c.min_size;
        if let Some(k) = c.archive.iter().position(|(x, _)| x.len() != n) {
            return Err(super::checkpoint::bad(format!(
                "surrogate.archive[{k}] must have {n} coordinates"
            )));
        }
        if c.archive.len() > model.capacity() {
            return Err(super::checkpoint::bad(format!(
                "surrogate.archive has {} points, at most {} are kept",
                c.archive.len(),
                model.capacity()
            )));
        }
        model.archive = c.archive.iter().cloned().collect();
        model.fit();
        Ok(Self { model })
    }

    /// The model.
    pub fn model(&self) -> &LqModel {
        &self.model
    }

    /// Forgets the archive: a restart searches elsewhere with another λ
    /// (pycma resets its model when the population grows).
    pub fn reset(&mut self) {
        self.model = LqModel::new(self.model.n);
    }

    /// Adds a true evaluation made outside a generation (the start point).
    pub fn record(&mut self, x: &[f64], cost: f64) {
        self.record_all(std::iter::once((x.to_vec(), cost)));
    }

    /// Adds true evaluations, the last given the newest, and refits once.
    pub fn record_all(&mut self, points: impl IntoIterator<Item = (Vec<f64>, f64)>) {
        for (x, cost) in points {
            self.model.push(&x, cost);
        }
        self.model.fit();
    }

    /// Ranks the candidates `xs`: truly evaluates the best few in model
    /// order, refits, and stops once Kendall's τ between the model and the
    /// true costs of the newest archive points reaches [`TAU_TRUST`], else
    /// evaluates half as many again (1, 2, 3, 5, 8, …), until all are
    /// evaluated. `evaluate` returns the true costs of the points it is
    /// given, or fewer when the budget ends: then the model ranks the rest.
    pub(crate) fn screen<E>(
        &mut self,
        xs: &[Vec<f64>],
        mut evaluate: impl FnMut(&[Vec<f64>]) -> Result<Vec<f64>, E>,
    ) -> Result<Screened, E> {
        let lambda = xs.len();
        self.model.min_size = self.model.min_size.max(lambda);
        let mut exact: Vec<Option<f64>> = vec![None; lambda];
        let mut evaluated = 0;
        // pycma: ⌊1 + max(2 % of λ, 3/truncation − size)⌋, enough points for
        // a first τ in the first generation, one afterwards.
        let mut target =
            (1.0 + (0.02 * lambda as f64).max(3.0 / TRUNCATION - self.model.len() as f64)) as usize;
        let mut tau = 0.0;
        while evaluated < lambda {
            let order = self.model_order(xs);
            let want = target.min(lambda) - evaluated;
            let picked: Vec<usize> = order
                .into_iter()
                .filter(|&i| exact[i].is_none())
                .take(want)
                .collect();
            let batch: Vec<Vec<f64>> = picked.iter().map(|&i| xs[i].clone()).collect();
            let costs = evaluate(&batch)?;
            for (&i, &c) in picked.iter().zip(&costs) {
                exact[i] = Some(c);
                self.model.push(&xs[i], c);
            }
            evaluated += costs.len().min(picked.len());
            self.model.sort_newest(evaluated);
            self.model.fit();
            // pycma's n_for_tau: max(15, min(1.2·evaluated, 0.75·λ)).
            let number = (1.2 * evaluated as f64).min(0.75 * lambda as f64).max(15.0) as usize;
            tau = self.model.tau(number);
            if tau >= TAU_TRUST || costs.len() < picked.len() {
                break;
            }
            target += target.div_ceil(2);
        }
        let values = if evaluated == lambda {
            exact.iter().map(|c| c.unwrap_or(f64::INFINITY)).collect()
        } else {
            let model: Vec<f64> = xs
                .iter()
                .map(|x| self.model.value(x).unwrap_or(0.0))
                .collect();
            let f_min = exact
                .iter()
                .flatten()
                .copied()
                .fold(f64::INFINITY, f64::min);
            let m_min = model.iter().copied().fold(f64::INFINITY, f64::min);
            if f_min.is_finite() && m_min.is_finite() {
                model.iter().map(|m| m - m_min + f_min).collect()
            } else {
                model
            }
        };
        Ok(Screened {
            values,
            exact,
            evaluated,
            tau,
        })
    }

    /// The candidates by model value, best first (ties and a model of fewer
    /// than two points: sampling order).
    fn model_order(&self, xs: &[Vec<f64>]) -> Vec<usize> {
        let mut order: Vec<usize> = (0..xs.len()).collect();
        if self.model.len() > 1
            && let Some(values) = xs
                .iter()
                .map(|x| self.model.value(x))
                .collect::<Option<Vec<f64>>>()
        {
            order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        }
        order
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// `c + ½ (x − x*)ᵀ H (x − x*)` with a dense positive definite `H`.
    struct Quadratic {
        c: f64,
        x_star: Vec<f64>,
        h: DMatrix<f64>,
    }

    impl Quadratic {
        fn new(n: usize, diagonal: bool) -> Self {
            let h = DMatrix::from_fn(n, n, |i, j| {
                if i == j {
                    2.0 + i as f64
                } else if diagonal {
                    0.0
                } else {
                    0.3 / (1.0 + (i + j) as f64)
                }
            });
            Self {
                c: 0.25,
                x_star: (0..n).map(|i| 0.3 + 0.1 * i as f64).collect(),
                h,
            }
        }

        fn cost(&self, x: &[f64]) -> f64 {
            let d = DVector::from_fn(x.len(), |i, _| x[i] - self.x_star[i]);
            self.c + 0.5 * d.dot(&(&self.h * &d))
        }
    }

    fn points(n: usize, count: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| (0..n).map(|_| rng.random::<f64>()).collect())
            .collect()
    }

    fn fitted(q: &Quadratic, count: usize) -> LqModel {
        let n = q.x_star.len();
        let mut m = LqModel::new(n);
        for x in points(n, count, 7) {
            m.push(&x, q.cost(&x));
        }
        m.fit();
        m
    }

    fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
        assert!((a - b).abs() <= tol, "{what}: {a} vs {b}");
    }

    #[test]
    fn a_full_quadratic_is_recovered_exactly() {
        let q = Quadratic::new(4, false);
        // 0.75·40 ≥ 1.1·15: enough for the full model.
        let m = fitted(&q, 40);
        assert_eq!(m.complexity(), Complexity::Full);
        let x_opt = m.minimiser().unwrap_or_default();
        assert_eq!(x_opt.len(), 4);
        for (a, b) in x_opt.iter().zip(&q.x_star) {
            assert_close(*a, *b, 1e-9, "minimiser");
        }
        let (g, h) = m.derivatives(&q.x_star).unwrap_or_else(|| panic!("no fit"));
        assert!(g.amax() < 1e-9, "gradient at the minimum: {g}");
        for i in 0..4 {
            for j in 0..4 {
                assert_close(h[(i, j)], q.h[(i, j)], 1e-8, "Hessian");
            }
        }
        assert_close(m.value(&q.x_star).unwrap_or(f64::NAN), q.c, 1e-10, "value");
        // Anywhere else too, not only at the data.
        for x in points(4, 5, 99) {
            assert_close(m.value(&x).unwrap_or(f64::NAN), q.cost(&x), 1e-10, "value");
        }
    }

    #[test]
    fn a_diagonal_quadratic_is_recovered_from_fewer_points() {
        let q = Quadratic::new(4, true);
        // 1.1·9 ≤ 0.75·20 < 1.1·15: diagonal, not yet full.
        let m = fitted(&q, 20);
        assert_eq!(m.complexity(), Complexity::Diagonal);
        let x_opt = m.minimiser().unwrap_or_default();
        assert_eq!(x_opt.len(), 4);
        for (a, b) in x_opt.iter().zip(&q.x_star) {
            assert_close(*a, *b, 1e-9, "minimiser");
        }
        let (_, h) = m.derivatives(&q.x_star).unwrap_or_else(|| panic!("no fit"));
        assert_close(h[(3, 3)], 5.0, 1e-8, "curvature");
    }

    #[test]
    fn a_linear_model_has_the_exact_gradient_and_no_minimiser() {
        let n = 5;
        let f = |x: &[f64]| {
            1.0 + x
                .iter()
                .enumerate()
                .map(|(i, v)| (i as f64 - 2.0) * v)
                .sum::<f64>()
        };
        let mut m = LqModel::new(n);
        for x in points(n, 10, 3) {
            m.push(&x, f(&x));
        }
        m.fit();
        assert_eq!(m.complexity(), Complexity::Linear);
        assert!(m.minimiser().is_none());
        let (g, h) = m.derivatives(&[0.5; 5]).unwrap_or_else(|| panic!("no fit"));
        for i in 0..n {
            assert_close(g[i], i as f64 - 2.0, 1e-8, "gradient");
        }
        assert_eq!(h.amax(), 0.0);
    }

    #[test]
    fn the_archive_keeps_the_most_recent_points() {
        let n = 2;
        let mut m = LqModel::new(n);
        // 2·df_full = 2·6 = 12.
        assert_eq!(m.capacity(), 12);
        for k in 0..30 {
            m.push(&[k as f64 / 30.0, 0.5], k as f64);
        }
        assert_eq!(m.len(), 12);
        let costs: Vec<f64> = m.archive.iter().map(|p| p.1).collect();
        assert_eq!(costs, (18..30).rev().map(f64::from).collect::<Vec<_>>());
        // λ larger than 2·df_full sets the size.
        m.min_size = 20;
        assert_eq!(m.capacity(), 20);
    }

    #[test]
    fn kendall_tau_of_known_orders() {
        let a = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(kendall_tau(&a, &[10.0, 20.0, 30.0, 40.0]), 1.0);
        assert_eq!(kendall_tau(&a, &[4.0, 3.0, 2.0, 1.0]), -1.0);
        // One discordant pair of six: (5 − 1)/6.
        assert_close(
            kendall_tau(&a, &[1.0, 3.0, 2.0, 4.0]),
            2.0 / 3.0,
            1e-15,
            "swap",
        );
        // A pair tied in both counts one half: (1 + 1 + ½)/3.
        assert_close(
            kendall_tau(&[1.0, 1.0, 2.0], &[5.0, 5.0, 6.0]),
            2.5 / 3.0,
            1e-15,
            "ties",
        );
        // Tied in one only: 0.
        assert_eq!(kendall_tau(&[1.0, 1.0], &[1.0, 2.0]), 0.0);
        assert_eq!(kendall_tau(&[1.0], &[1.0]), 0.0);
    }

    #[test]
    fn a_trusted_model_ranks_a_generation_with_one_evaluation() {
        let q = Quadratic::new(3, false);
        let mut s = Surrogate::new(3);
        for x in points(3, 30, 5) {
            s.record(&x, q.cost(&x));
        }
        let xs = points(3, 10, 6);
        let mut asked = 0;
        let out = s
            .screen(&xs, |batch| {
                asked += batch.len();
                Ok::<_, ()>(batch.iter().map(|x| q.cost(x)).collect())
            })
            .unwrap_or_else(|()| panic!("screen"));
        assert_eq!((asked, out.evaluated), (1, 1));
        assert!(out.tau >= TAU_TRUST, "{}", out.tau);
        let order = |v: &[f64]| {
            let mut o: Vec<usize> = (0..v.len()).collect();
            o.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
            o
        };
        let truth: Vec<f64> = xs.iter().map(|x| q.cost(x)).collect();
        assert_eq!(order(&out.values), order(&truth));
        // The evaluated one is the model's best, and the values are shifted
        // to its true cost.
        let best = order(&truth)[0];
        assert_eq!(out.exact[best], Some(truth[best]));
        assert_close(out.values[best], truth[best], 1e-12, "shift");
    }

    #[test]
    fn an_untrusted_model_evaluates_in_growing_steps_until_all_are_known() {
        // A cost no quadratic ranks: a hash of the point.
        let noise = |x: &[f64]| ((x[0] * 1e4).sin() * 1e4).fract();
        let mut s = Surrogate::new(3);
        for x in points(3, 40, 2) {
            s.record(&x, noise(&x));
        }
        let xs = points(3, 20, 8);
        let mut batches = Vec::new();
        let out = s
            .screen(&xs, |batch| {
                batches.push(batch.len());
                Ok::<_, ()>(batch.iter().map(|x| noise(x)).collect())
            })
            .unwrap_or_else(|()| panic!("screen"));
        // A full archive: ⌊1 + max(2 % of 20, 4 − 40)⌋ = 1 first, then the
        // targets 2, 3, 5, 8, 12, 18 and all 20.
        assert_eq!(batches, [1, 1, 1, 2, 3, 4, 6, 2]);
        assert_eq!(out.evaluated, 20);
        let truth: Vec<f64> = xs.iter().map(|x| noise(x)).collect();
        assert_eq!(out.values, truth);
    }

    #[test]
    fn the_first_generation_evaluates_enough_for_a_first_tau() {
        let noise = |x: &[f64]| ((x[1] * 1e4).sin() * 1e4).fract();
        let mut s = Surrogate::new(3);
        let xs = points(3, 20, 8);
        let mut batches = Vec::new();
        s.screen(&xs, |batch| {
            batches.push(batch.len());
            Ok::<_, ()>(batch.iter().map(|x| noise(x)).collect())
        })
        .unwrap_or_else(|()| panic!("screen"));
        // An empty archive: ⌊1 + max(0.4, 4)⌋ = 5.
        assert_eq!(batches[0], 5);
    }

    #[test]
    fn the_budget_ending_leaves_the_rest_to_the_model() {
        let q = Quadratic::new(3, true);
        let mut s = Surrogate::new(3);
        let xs = points(3, 12, 4);
        let out = s
            .screen(&xs, |batch| {
                Ok::<_, ()>(batch.iter().take(2).map(|x| q.cost(x)).collect())
            })
            .unwrap_or_else(|()| panic!("screen"));
        assert_eq!(out.evaluated, 2);
        assert_eq!(out.exact.iter().flatten().count(), 2);
        assert_eq!(s.model().len(), 2);
    }
}
