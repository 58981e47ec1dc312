//! (μ/μ_w, λ)-CMA-ES as an argmin [`Solver`].
//!
//! The algorithm follows Hansen, N. (2016), *The CMA Evolution Strategy: A
//! Tutorial*, arXiv:1604.00772, Appendix A ("Algorithm summary"): weighted
//! recombination of the μ best, cumulative step-size adaptation (CSA),
//! rank-one update through the evolution path `p_c` (with the `h_σ` stall)
//! and rank-μ update. Six strategies ([`CmaesStrategy`]) differ in seven
//! places:
//!
//! | | `active` | `orthogonal` | `recall` | `dd` | `model` (the default) | `tutorial` |
//! |---|---|---|---|---|---|---|
//! | weights | the tutorial's active CMA: the `λ − μ` worst get negative weights (eq. 53), scaled by `n/‖C^{-1/2}y‖²` | as `active` | as `active` | as `active` | as `active`, none negative for the model's proposal | positive for the μ best only |
//! | `c_σ`, `c_μ` | pycma 4.6's: `(μ_eff+2)/(n+μ_eff+3)`, rank-μ numerator `+ 0.25` | as `active` | as `active` | as `active` | as `active` | Table 1's: `(μ_eff+2)/(n+μ_eff+5)` |
//! | the box | pycma's lin-quad transform | as `active` | as `active` | as `active` | as `active` | projection (below) |
//! | a generation's `z` | independent `N(0, I)` | orthogonal directions (below) | as `orthogonal` | as `orthogonal` | as `orthogonal` | independent |
//! | the run's best point | kept by the driver only | as `active` | the mean goes back to it once the distribution has left it behind (below) | as `recall` | as `recall` | as `active` |
//! | the covariance | `σ² C` | as `active` | as `active` | `σ² D C D`, a diagonal `D` learnt apart (below) | as `dd` | as `active` |
//! | a generation's last sample | drawn | as `active` | as `active` | as `active` | the step toward a quadratic model's minimum, once the model is full (below) | as `active` |
//!
//! Each became the default by a lower median best cost than the one before
//! (`paper`, `asmc`, `robust` at 500 and 2000 evaluations, 5 seeds;
//! docs/performance.md, "CMA-ES strategy", "Recall" and "Diagonal
//! decoding"): `active` than `tutorial` and `orthogonal` than `active` in
//! four of six columns, `recall` than `orthogonal` in one, with the other
//! five the same, `dd` than `recall` in four of six (and in four of six
//! over 10 seeds), and `model` than `dd` in four of six, with the other
//! two the same (over 10 seeds two lower, two higher: "Model
//! proposals"). The others are quadtune's CMA-ES of before, kept for
//! runs that must repeat earlier ones; a checkpoint written before
//! strategies existed resumes as `tutorial`.
//!
//! # The box: lin-quad transform (`active`)
//!
//! The distribution lives in `ℝⁿ`; a sample `x = m + σ·B·D·z` is evaluated
//! at `T(x)`, where `T` is pycma's `BoxConstraintsLinQuadTransformation` for
//! `[0, 1]`: the identity on `[0.05, 0.95]`, quadratic from there to the
//! bound (reached at `−0.05` and `1.05`), then mirrored and periodic. The
//! update uses the sampled step, so nothing biases the step lengths CSA
//! relies on, and the cost is flat in `x` at the bound, so a bound optimum
//! draws the mean past it rather than starving it of samples. The mean may
//! leave the box; a snapshot ([`CmaesSnapshot`]) holds `T(m)`, the point it
//! stands for, and a warm start takes the preimage back.
//!
//! # Orthogonal samples (`orthogonal`)
//!
//! Wang, Emmerich and Bäck (2014), *Mirrored Orthogonal Sampling with
//! Pairwise Selection in Evolution Strategies*: a generation's `z` are
//! drawn, orthonormalised in order (Gram–Schmidt, a new block every `n`
//! vectors when `λ > n`), and each scaled by the length of another
//! `N(0, I)` draw. Each `z` is still `N(0, I)` on its own; together they
//! cover `λ` directions where independent draws repeat some, which helps
//! most when a budget allows few generations.
//!
//! # Recall (`recall`)
//!
//! CMA-ES does not keep its best sample: a lucky one whose neighbours cost
//! more than the region the mean is drawn to is left behind, and once the
//! distribution has narrowed elsewhere it is never sampled near again
//! (one `paper` run found its best at evaluation 314 and improved on it in
//! none of its next 1686). `recall` keeps its run's best sample (before
//! the transform) and, after a generation's update, if that point lies
//! more than [`RECALL_RADIUS`] `E‖N(0, I)‖` from the mean in the
//! distribution's metric `‖C^{-1/2}(x − m)‖/σ`, moves the mean there,
//! with σ and `C` as they are and both paths emptied. It does so once per
//! best point. Until it first does, a run is `orthogonal`'s, bit for bit.
//!
//! # Diagonal decoding (`dd`)
//!
//! Akimoto and Hansen (2020), *Diagonal Acceleration for Covariance Matrix
//! Adaptation Evolution Strategies*, Evolutionary Computation 28(3), as
//! pycma 4.6 runs it with `CMA_diagonal_decoding = 1`. The distribution is
//! `N(m, σ² D C D)`, `D` diagonal: a sample is `x = m + σ D y` with `y ~
//! N(0, C)`, and everything above (mean, paths, CSA, `C`'s update, the
//! recall's metric) works on the decoded steps `y = D^{-1}(x − m)/σ`.
//! After each generation `D` is updated from the same selected steps,
//! whitened by `C^{-1/2}`, and from a path of its own, multiplicatively:
//! `D_i ← D_i exp((Σ_k w_k z_k,i² − Σ_k w_k)/2)`, at learning rates of
//! order `1/n` where `C`'s are of order `1/n²`, damped by `β = max(1,
//! √cond(corr C) − 1)` while `C` is far from diagonal. Per-coordinate
//! scales are what a box of gains on log scales mostly needs (gains that
//! settle at a bound, gains that matter little), and `D` learns them in a
//! few generations where `C` needs many. pycma's redistribution of `D`
//! into σ (when every `D_i` exceeds 10³) and its decorrelation of an
//! ill-conditioned `C` are not done: the termination criteria stop such a
//! run first. A warm start from a `dd` run gets `D C D` as its `C` and
//! begins with `D = I`.
//!
//! # Model proposals (`model`)
//!
//! `dd`, with one sample of each generation proposed by a model instead of
//! drawn (pycma's `inject`, a lighter use of a surrogate than lq-CMA-ES's
//! ranking). The run keeps an archive of the μ best samples of every
//! generation, the only costs racing leaves exact, and the start point,
//! with the linear-quadratic model of [`super::surrogate::LqModel`] fitted
//! to it. Once the archive supports the full quadratic (`(n+1)(n+2)/2`
//! coefficients: about 80 generations in 24 dimensions, 34 in 15), the
//! generation's last sample is replaced by the saddle-free Newton step of
//! the model from the mean, `−|H|⁻¹ g` (`|H|` the Hessian with its
//! eigenvalues by their magnitude, floored at [`PROPOSAL_EIGEN_FLOOR`] of
//! the largest: a quadratic fitted to the best points is seldom convex),
//! clipped to the Mahalanobis length `√n + 2n/(n+2)` of a repaired sample.
//! It is ranked with the drawn samples and, as pycma's
//! `CMA_active_injected = 0`, gets no negative weight among the worst (nor
//! a share of `C`'s decay). The last sample is drawn all the same, so the
//! others are the ones `dd` would draw. The archive is part of the
//! checkpoint; a restart and a warm start begin with an empty one. The
//! proposal is announced to the cost ([`RacingCost::proposing`]), so that
//! its evaluation is marked as one ([`super::Trial::proposal`]).
//!
//! # The box: projection (`tutorial`)
//!
//! A sample that leaves `[0, 1]^n` is projected onto the box
//! (coordinate-wise clamp) and the *repaired* point is both evaluated and used
//! in the update (Lamarckian repair): its step is `y = (x_repaired − m)/σ`.
//! Because repair changes the step, `y` may be unlikely under `N(0, C)`; as
//! for injected solutions (Hansen 2011, *Injecting External Solutions Into
//! CMA-ES*, arXiv:1110.4181) its Mahalanobis length `‖C^{-1/2} y‖` is clipped
//! to `√n + 2n/(n+2)` before it enters the mean, path and covariance updates.
//! Clipping shortens `y` towards the mean, so with `m` in the box (it starts
//! at `x0` and each new mean is a convex combination of points of the segments
//! from `m` to in-box points) the mean never leaves the box either.
//! Repaired steps are short, and near a face they are selected: CSA then
//! shrinks σ early, which is what the transform avoids.
//!
//! # Racing
//!
//! Only the μ parents' costs need be exact ([`Race::KeepBest`]). The others
//! are lower bounds; `active` gives its negative weights in their order,
//! which is the exact order wherever racing stopped none of them.
//!
//! # Restarts
//!
//! A run that stops by itself ([`CmaesStop`], Hansen's termination criteria)
//! restarts within the same budget when its [`Restarts`] regime says so; the
//! budget itself is the driver's ledger's. The regimes:
//!
//! * **IPOP** (Auger & Hansen 2005, *A Restart CMA Evolution Strategy With
//!   Increasing Population Size*): restart `k` has `λ = 2^k·λ_def` and σ0.
//! * **BIPOP** (Hansen 2009, *Benchmarking a BI-Population CMA-ES on the
//!   BBOB-2009 Function Testbed*): two regimes share the budget; the first
//!   run counts as large. Each restart runs the regime that has used fewer
//!   evaluations so far (ties: large). A large run doubles the latest large
//!   population as IPOP does, with σ0; a small run has
//!   `λ = ⌊λ_def·(½·λ_large/λ_def)^{U²}⌋` and `σ = σ0·10^{−2U}` (one uniform
//!   `U` draws both) and stops ([`CmaesStop::SmallBudget`]) once it has used
//!   half the evaluations of the latest large run, so that small runs stay
//!   many and cheap.
//!
//! Every restart draws its mean uniformly in the box. The alternative, the
//! incumbent, was rejected: a restart fires only once a run has converged or
//! stalled, and a new run from the same point with σ0 mostly finds the same
//! basin again; the incumbent itself is never lost (the ledger keeps the
//! best evaluation of the whole run).

use super::surrogate::{Complexity, LqModel, Surrogate, SurrogateCheckpoint};
use super::{OptimError, Race, RacingCost};
use argmin::core::{
    Error, KV, PopulationState, Problem, Solver, State, SyncAlias, TerminationReason,
    TerminationStatus,
};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// State type CMA-ES runs on: the individual is the best of the generation.
pub type CmaesState = PopulationState<Vec<f64>, f64>;

crate::names::named_enum! {
    /// Why a CMA-ES run stopped by itself: Hansen's termination criteria
    /// (tutorial arXiv:1604.00772, Appendix B; pycma's defaults where the
    /// tutorial gives none), checked after every generation. Without
    /// restarts each but `EigenFailed` is reported to argmin as
    /// `SolverConverged`; with restarts each starts the next run.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
    #[serde(rename_all = "kebab-case")]
    pub enum CmaesStop {
        /// The best costs of the last `10 + ⌈30n/λ⌉` generations and all
        /// costs of the current one lie within `1e-12`.
        TolFun = "tol-fun",
        /// The best costs of the last `10 + ⌈30n/λ⌉` generations lie within
        /// `1e-12`.
        TolFunHist = "tol-fun-hist",
        /// The best and the `⌈0.1 + λ/4⌉`-th best cost were equal in
        /// [`FLAT_GENERATIONS`] generations in a row, although σ was widened
        /// after each.
        FlatFitness = "flat-fitness",
        /// Every coordinate's standard deviation and `σ·p_c` are below
        /// `1e-12·σ0`.
        TolX = "tol-x",
        /// `σ/σ0` exceeds `1e20` times the largest standard deviation of `C`:
        /// the step size diverged.
        TolUpSigma = "tol-up-sigma",
        /// The condition number of `C` exceeds `1e14`.
        ConditionCov = "condition-cov",
        /// Adding 0.1 standard deviations along a principal axis (axis
        /// `g mod n` in generation `g`) does not change the mean.
        NoEffectAxis = "no-effect-axis",
        /// Adding 0.2 standard deviations to some coordinate of the mean does
        /// not change it (floating-point resolution reached).
        NoEffectCoord = "no-effect-coord",
        /// Over the last 20 % of the generations (at least `120 + 30n/λ`),
        /// neither the median of the best costs nor that of the median costs
        /// of the latest 30 % is below that of the earliest 30 %.
        Stagnation = "stagnation",
        /// A small-population BIPOP run used the evaluations it was given.
        SmallBudget = "small-budget",
        /// The eigendecomposition of `C` did not converge.
        EigenFailed = "eigen-failed",
    }
}

/// Consecutive flat generations before [`CmaesStop::FlatFitness`]: each widens
/// σ by `e^{0.2 + c_σ/d_σ} > e^{0.2}`, so after 20 σ has grown more than 50
/// times, across the whole box from any σ0 above 0.02; a run still flat
/// then sits on a plateau larger than the box.
pub const FLAT_GENERATIONS: usize = 20;

crate::names::named_enum! {
    /// What a CMA-ES run does when it stops by itself (see the
    /// [module docs](self)).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
    #[serde(rename_all = "kebab-case")]
    pub enum Restarts {
        /// Stop the run.
        None = "none",
        /// Restart with the population doubled.
        Ipop = "ipop",
        /// Alternate large and small populations by the evaluations used.
        Bipop = "bipop",
    }
}

crate::names::named_enum! {
    /// The update rule and box handling of a CMA-ES run (see the
    /// [module docs](self)).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
    #[serde(rename_all = "kebab-case")]
    pub enum CmaesStrategy {
        /// Active CMA (negative weights for the `λ − μ` worst), pycma 4.6's
        /// learning rates, and pycma's lin-quad transform into the box.
        Active = "active",
        /// `Active` with each generation's samples in orthogonal directions.
        Orthogonal = "orthogonal",
        /// `Orthogonal`, and a run whose distribution has left its best point
        /// behind takes its mean back there.
        Recall = "recall",
        /// `Recall` with diagonal decoding (dd-CMA, Akimoto and Hansen 2020,
        /// as pycma 4.6's `CMA_diagonal_decoding`): the covariance is
        /// `D C D`, whose diagonal `D` learns per-coordinate scales faster
        /// than `C` can.
        Dd = "dd",
        /// `Dd`, and once the run's archive of exact costs supports a full
        /// quadratic model, one sample of each generation is the step
        /// toward that model's minimum (below).
        Model = "model",
        /// Hansen's 2016 tutorial: positive weights only, samples projected
        /// onto the box (the CMA-ES of quadtune runs before strategies existed).
        Tutorial = "tutorial",
    }
}

impl std::str::FromStr for CmaesStrategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        use crate::names::Named as _;
        Self::from_name(s).ok_or_else(|| {
            format!(
                "unknown CMA-ES strategy '{s}', valid: {}",
                Self::name_list()
            )
        })
    }
}

impl CmaesStrategy {
    /// What checkpoints without a strategy were written by.
    fn tutorial() -> Self {
        CmaesStrategy::Tutorial
    }

    /// Active CMA's weights and rates, and the lin-quad box transform?
    fn is_active(self) -> bool {
        matches!(
            self,
            CmaesStrategy::Active
                | CmaesStrategy::Orthogonal
                | CmaesStrategy::Recall
                | CmaesStrategy::Dd
                | CmaesStrategy::Model
        )
    }

    /// A generation's samples in orthogonal directions?
    fn is_orthogonal(self) -> bool {
        matches!(
            self,
            CmaesStrategy::Orthogonal
                | CmaesStrategy::Recall
                | CmaesStrategy::Dd
                | CmaesStrategy::Model
        )
    }

    /// Takes the mean back to a forgotten best point?
    fn recalls(self) -> bool {
        matches!(
            self,
            CmaesStrategy::Recall | CmaesStrategy::Dd | CmaesStrategy::Model
        )
    }

    /// Learns a diagonal `D` beside `C`?
    fn decodes(self) -> bool {
        matches!(self, CmaesStrategy::Dd | CmaesStrategy::Model)
    }

    /// Injects a model's proposal into each generation?
    fn injects(self) -> bool {
        self == CmaesStrategy::Model
    }
}

/// Which run of a restarting CMA-ES an evaluation belongs to: run 0 is the
/// first; run `k > 0` began because run `k − 1` stopped for `reason`. Every
/// other optimiser's evaluations are all of run 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Restart {
    pub index: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<CmaesStop>,
}

/// CMA-ES's state between generations, in the unit box: what a run leaves for
/// a warm start. `cov` is `C` by rows; `sigma·√C` is the search distribution's
/// covariance around `mean`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesSnapshot {
    pub mean: Vec<f64>,
    pub sigma: f64,
    pub cov: Vec<Vec<f64>>,
    pub p_sigma: Vec<f64>,
    pub p_c: Vec<f64>,
    /// Generations of the run this state is of (its restart, if any).
    pub generation: u64,
    pub lambda: usize,
}

impl CmaesSnapshot {
    /// Checks the shapes and values; `field` prefixes the message.
    ///
    /// # Errors
    ///
    /// The first inconsistent field, named.
    pub fn check(&self, n: usize, field: &str) -> Result<(), OptimError> {
        let bad = |name: &str, what: String| {
            Err(OptimError::InvalidParameter(format!(
                "{field}.{name}: {what}"
            )))
        };
        if self.mean.len() != n {
            return bad(
                "mean",
                format!("has {} coordinates, the space {n}", self.mean.len()),
            );
        }
        if let Some(v) = self.mean.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return bad("mean", format!("{v} is outside the unit box [0, 1]"));
        }
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return bad("sigma", format!("must be positive, got {}", self.sigma));
        }
        if self.cov.len() != n || self.cov.iter().any(|r| r.len() != n) {
            return bad("cov", format!("must be {n}×{n}"));
        }
        if self.cov.iter().flatten().any(|v| !v.is_finite()) {
            return bad("cov", "has a non-finite entry".into());
        }
        for (name, v) in [("p_sigma", &self.p_sigma), ("p_c", &self.p_c)] {
            if v.len() != n || v.iter().any(|x| !x.is_finite()) {
                return bad(name, format!("must be {n} finite numbers"));
            }
        }
        if !(2..=MAX_LAMBDA).contains(&self.lambda) {
            return bad(
                "lambda",
                format!("must be from 2 to {MAX_LAMBDA}, got {}", self.lambda),
            );
        }
        Ok(())
    }
}

/// The largest population: IPOP's doubling stops there, and a warm start
/// or checkpoint of a larger one is refused rather than allocated (a state
/// file's `lambda` is data). It is 16 doublings of the default λ in 24
/// dimensions; the benchmark's runs use 13 to 104.
pub const MAX_LAMBDA: usize = 1 << 20;

/// One run of (μ/μ_w, λ)-CMA-ES: the strategy parameters of its λ and its
/// state. A restart replaces it.
#[derive(Clone, Debug)]
struct Es {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    /// Active CMA's negative weights of ranks μ+1…λ (empty for
    /// [`CmaesStrategy::Tutorial`]).
    neg_weights: Vec<f64>,
    strategy: CmaesStrategy,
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
    /// This run's initial σ, the scale of TolX and TolUpSigma.
    sigma0: f64,
    cov: DMatrix<f64>,
    /// Eigenvectors of `cov` (columns).
    b: DMatrix<f64>,
    /// Square roots of the eigenvalues of `cov`.
    d: DVector<f64>,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    generation: u64,

    /// Best cost of each of the last generations, for TolFun.
    history: VecDeque<f64>,
    /// Flat generations in a row.
    flat: usize,
    /// Best and median cost of each generation, for Stagnation.
    bests: VecDeque<f64>,
    medians: VecDeque<f64>,
    /// Evaluations asked for so far, and the most this run may ask for.
    evaluations: usize,
    max_evaluations: Option<usize>,
    stop: Option<CmaesStop>,
    /// This run's best sample so far (`recall` and `dd`).
    incumbent: Option<Incumbent>,
    /// `dd`'s diagonal decoding; `None` for the other strategies.
    dd: Option<Decoding>,
}

/// dd-CMA's diagonal: the distribution is `N(m, σ² D C D)` with `D =
/// diag(scale)`, and the steps the rest of the update sees are the
/// decoded `D^{-1}(x − m)/σ`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Decoding {
    scale: Vec<f64>,
    /// `D`'s evolution path, in the box's coordinates (not decoded).
    p_c: Vec<f64>,
}

/// dd-CMA's learning rates for `D` (pycma 4.6's
/// `DiagonalDecoding.parameters`): `(c_1, c_μ, c_c)`.
fn dd_rates(n: f64, mu_eff: f64) -> (f64, f64, f64) {
    let denom = 5.0 + 2.0 * n + mu_eff / 2.0;
    let c_1 = 1.0 / denom;
    let c_mu = ((mu_eff + 1.0 / mu_eff - 2.0 + 1.0 / 7.0) / denom).min(1.0 - c_1);
    (c_1, c_mu, (mu_eff * c_1).sqrt() / 2.0)
}

/// A run's best sample: where it lies in the distribution's space (the
/// point before the box transform) and what it cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Incumbent {
    x: Vec<f64>,
    cost: f64,
    /// The mean was taken back to it once; it is not taken back again.
    recalled: bool,
}

/// `recall` takes the mean back to the incumbent once the incumbent lies
/// more than this many `E‖N(0, I)‖` from it in the distribution's own
/// metric (`‖C^{-1/2}(x − m)‖/σ`): the distribution then no longer samples
/// near it (in 24 dimensions a sample that far out is 13 standard
/// deviations of its length away), so without the recall the run has
/// forgotten its best point.
const RECALL_RADIUS: f64 = 3.0;

/// `model`'s floor on the magnitude of the model's Hessian eigenvalues,
/// relative to the largest: directions of (near) zero curvature get a
/// bounded step, which the clip to the sampling radius then limits.
const PROPOSAL_EIGEN_FLOOR: f64 = 1e-3;

/// Hansen's recommended tolerances (tutorial Appendix B).
const TOL_FUN: f64 = 1e-12;
const TOL_X: f64 = 1e-12;
const TOL_UP_SIGMA: f64 = 1e20;
const MAX_CONDITION: f64 = 1e14;
/// pycma's cap on the Stagnation history.
const STAGNATION_MAX: usize = 20_000;

impl Es {
    fn new(mean: Vec<f64>, sigma0: f64, lambda: usize, strategy: CmaesStrategy) -> Self {
        let n = mean.len();
        let nf = n as f64;
        // Table 1: μ = ⌊λ/2⌋, w'_i = ln((λ+1)/2) − ln i, normalised to sum 1.
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let active = strategy.is_active();
        // Table 1, step-size control.
        // Table 1's c_σ; pycma 4.6 has `+ 3` where the tutorial has `+ 5`.
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + if active { 3.0 } else { 5.0 });
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        // Table 1, covariance matrix adaptation (α_cov = 2).
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            // pycma 4.6 adds a rank-μ offset of 0.25 to the numerator.
            (2.0 * (mu_eff - 2.0 + 1.0 / mu_eff + if active { 0.25 } else { 0.0 })
                / ((nf + 2.0).powi(2) + mu_eff))
                .min(1.0 - c_1);
        let neg_weights = if active {
            let raw: Vec<f64> = (mu + 1..=lambda)
                .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
                .collect();
            let sum_neg: f64 = raw.iter().map(|w| w.abs()).sum();
            let sq: f64 = raw.iter().map(|w| w * w).sum();
            let mu_eff_neg = if sq > 0.0 {
                sum_neg * sum_neg / sq
            } else {
                0.0
            };
            let alpha_mu = 1.0 + c_1 / c_mu;
            let alpha_mu_eff = 1.0 + 2.0 * mu_eff_neg / (mu_eff + 2.0);
            let alpha_posdef = (1.0 - c_1 - c_mu) / (nf * c_mu);
            let scale = alpha_mu.min(alpha_mu_eff).min(alpha_posdef);
            raw.iter().map(|w| scale * w / sum_neg).collect()
        } else {
            Vec::new()
        };
        // The tutorial's approximation of E‖N(0, I)‖.
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Self {
            n,
            lambda,
            weights,
            neg_weights,
            strategy,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            mean: DVector::from_vec(mean),
            sigma: sigma0,
            sigma0,
            cov: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            d: DVector::from_element(n, 1.0),
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            generation: 0,
            history: VecDeque::new(),
            flat: 0,
            bests: VecDeque::new(),
            medians: VecDeque::new(),
            evaluations: 0,
            max_evaluations: None,
            stop: None,
            incumbent: None,
            dd: strategy.decodes().then(|| Decoding {
                scale: vec![1.0; n],
                p_c: vec![0.0; n],
            }),
        }
    }

    /// `model`'s proposal: the step from the mean toward the minimum of
    /// the full quadratic model, taken as a saddle-free Newton step (the
    /// Hessian's eigenvalues by their magnitude, floored at
    /// [`PROPOSAL_EIGEN_FLOOR`] of the largest: a model fitted to the best
    /// points is rarely convex), clipped to Mahalanobis length `clip` like
    /// any repaired sample. `None` while the archive supports only a
    /// simpler model, or when the model is degenerate.
    fn proposal(&self, model: &LqModel, clip: f64) -> Option<DVector<f64>> {
        if model.complexity() < Complexity::Full {
            return None;
        }
        let (g, h) = model.derivatives(self.mean.as_slice())?;
        // nalgebra's unbounded `SymmetricEigen::new` would never return on a
        // NaN, which an overflow in the unscaling could make.
        if !(g.iter().chain(h.iter()).all(|v| v.is_finite())) {
            return None;
        }
        let eig = SymmetricEigen::try_new(h, f64::EPSILON, 100 * self.n * self.n + 1000)?;
        let top = eig.eigenvalues.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if !(top > 0.0 && top.is_finite()) {
            return None;
        }
        let along = eig.eigenvectors.transpose() * &g;
        let scaled = DVector::from_fn(self.n, |i, _| {
            along[i] / eig.eigenvalues[i].abs().max(PROPOSAL_EIGEN_FLOOR * top)
        });
        let step = -(&eig.eigenvectors * scaled);
        if !step.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut y = self.decode(step / self.sigma);
        let len = self.mahalanobis(&y);
        if len > clip {
            y *= clip / len;
        }
        Some(y)
    }

    /// `D y`: a decoded step in the box's coordinates.
    fn encode(&self, y: &DVector<f64>) -> DVector<f64> {
        match &self.dd {
            None => y.clone(),
            Some(dd) => y.component_mul(&DVector::from_column_slice(&dd.scale)),
        }
    }

    /// `D^{-1} v`.
    fn decode(&self, v: DVector<f64>) -> DVector<f64> {
        match &self.dd {
            None => v,
            Some(dd) => v.component_div(&DVector::from_column_slice(&dd.scale)),
        }
    }

    /// The standard deviation of coordinate `i` of the distribution, over σ.
    fn coordinate_sd(&self, i: usize) -> f64 {
        let sd = self.cov[(i, i)].sqrt();
        self.dd.as_ref().map_or(sd, |dd| dd.scale[i] * sd)
    }

    /// `recall`: keeps the generation's best sample, of step `y` from the
    /// mean it was drawn around (so: before the update), if it beats the
    /// incumbent.
    fn offer_incumbent(&mut self, y: &DVector<f64>, cost: f64) {
        if !self.strategy.recalls() || self.incumbent.as_ref().is_some_and(|i| i.cost <= cost) {
            return;
        }
        let x = &self.mean + self.sigma * self.encode(y);
        self.incumbent = Some(Incumbent {
            x: x.as_slice().to_vec(),
            cost,
            recalled: false,
        });
    }

    /// `recall`: after the update, takes the mean back to an incumbent the
    /// distribution has left behind ([`RECALL_RADIUS`]), with σ and `C` as
    /// they are and the evolution paths emptied (they point where the run
    /// was going, not from where it restarts). True when it did.
    fn recall(&mut self) -> bool {
        let Some(inc) = self.incumbent.as_ref().filter(|i| !i.recalled) else {
            return false;
        };
        let x = DVector::from_column_slice(&inc.x);
        let y = self.decode((&x - &self.mean) / self.sigma);
        if self.mahalanobis(&y) <= RECALL_RADIUS * self.chi_n {
            return false;
        }
        if let Some(inc) = self.incumbent.as_mut() {
            inc.recalled = true;
        }
        self.mean = x;
        self.p_sigma.fill(0.0);
        self.p_c.fill(0.0);
        if let Some(dd) = self.dd.as_mut() {
            dd.p_c.fill(0.0);
        }
        true
    }

    /// A generation's `λ` standard normal vectors, drawn in order.
    fn draw_z(&self, rng: &mut ChaCha8Rng, lambda: usize) -> Vec<DVector<f64>> {
        let n = self.n;
        let mut normal = || DVector::from_fn(n, |_, _| rng.sample::<f64, _>(StandardNormal));
        if !self.strategy.is_orthogonal() {
            return (0..lambda).map(|_| normal()).collect();
        }
        let mut out: Vec<DVector<f64>> = Vec::with_capacity(lambda);
        let mut basis: Vec<DVector<f64>> = Vec::with_capacity(n.min(lambda));
        for _ in 0..lambda {
            if basis.len() == n {
                basis.clear();
            }
            let mut v = normal();
            for b in &basis {
                let p = v.dot(b);
                v.axpy(-p, b, 1.0);
            }
            // A draw in the span of the others has probability zero.
            v /= v.norm();
            basis.push(v.clone());
            out.push(v * normal().norm());
        }
        out
    }

    /// The candidate of standard normal `z`: returns the (repaired) point
    /// and its step `y`.
    fn sample(&self, z: DVector<f64>, clip: f64) -> (Vec<f64>, DVector<f64>) {
        let y = &self.b * z.component_mul(&self.d);
        let x = &self.mean + self.sigma * self.encode(&y);
        if self.strategy.is_active() {
            // The step stays the sampled one: the transform is the cost's,
            // not the distribution's.
            return (x.iter().map(|&v| self.phenotype(v)).collect(), y);
        }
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

    /// The point of the box a coordinate of the distribution stands for.
    fn phenotype(&self, v: f64) -> f64 {
        if self.strategy.is_active() {
            lin_quad(v)
        } else {
            v
        }
    }

    /// The coordinate of the distribution that stands for `p`, a point of
    /// the box: [`Self::phenotype`]'s preimage, in `[−0.05, 1.05]`.
    fn genotype(&self, p: f64) -> f64 {
        if self.strategy.is_active() {
            lin_quad_inverse(p)
        } else {
            p
        }
    }

    /// `C^{-1/2} y = B D^{-1} Bᵀ y` (here `D` is `C`'s eigenvalues' roots).
    fn whiten(&self, y: &DVector<f64>) -> DVector<f64> {
        &self.b * (self.b.transpose() * y).component_div(&self.d)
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
    /// `skip`: the position in `sorted_steps` of a step that gets no
    /// negative weight (`model`'s proposal).
    fn update(&mut self, sorted_steps: &[&DVector<f64>], skip: Option<usize>) {
        let n = self.n as f64;
        let mut y_w = DVector::zeros(self.n);
        for (w, y) in self.weights.iter().zip(sorted_steps) {
            y_w += *w * *y;
        }
        // Mean (c_m = 1).
        self.mean += self.sigma * self.encode(&y_w);
        // CSA: p_σ ← (1−c_σ) p_σ + √(c_σ(2−c_σ)μ_eff) C^{-1/2} y_w.
        let c_inv_sqrt_yw = self.whiten(&y_w);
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
        // The skipped step's negative weight is 0, in `D`'s update and in
        // `C`'s decay as well as in its rank-μ term: pycma zeroes it before
        // `C *= 1 + c1·δ − Σw`, and leaving it in the decay alone would
        // inflate `C` by c_μ·|w| each time.
        let mu = self.weights.len();
        let negative: Vec<f64> = (self.neg_weights.iter().enumerate())
            .map(|(k, &w)| if skip == Some(mu + k) { 0.0 } else { w })
            .collect();
        if self.dd.is_some() {
            self.update_decoding(&y_w, h, sorted_steps, &negative);
        }
        // C ← (1 + c1 δ(h_σ) − c1 − cμ Σw) C + c1 p_c p_cᵀ + cμ Σ w_i y_i y_iᵀ,
        // Σw = 1 with positive weights.
        let delta_h = (1.0 - h) * self.c_c * (2.0 - self.c_c);
        let sum_w = 1.0 + negative.iter().sum::<f64>();
        let mut cov = (1.0 + self.c_1 * delta_h - self.c_1 - self.c_mu * sum_w) * &self.cov;
        cov += self.c_1 * &self.p_c * self.p_c.transpose();
        for (w, y) in self.weights.iter().zip(sorted_steps) {
            cov += (self.c_mu * w) * *y * y.transpose();
        }
        for (w, y) in negative.iter().zip(&sorted_steps[mu..]) {
            let len2 = self.mahalanobis(y).powi(2);
            let w = w * n / len2.max(f64::MIN_POSITIVE);
            cov += (self.c_mu * w) * *y * y.transpose();
        }
        self.cov = cov;
        // σ ← σ exp((c_σ/d_σ)(‖p_σ‖/E‖N(0,I)‖ − 1)).
        self.sigma *= ((self.c_sigma / self.d_sigma) * (ps_norm / self.chi_n - 1.0)).exp();
        self.generation += 1;
    }

    /// dd-CMA's update of `D` (pycma 4.6, `CMA_diagonal_decoding = 1`),
    /// from the state before `C`'s update: each coordinate's scale grows
    /// by `exp((Σ w_k z_k,i² − Σ w_k)/2)`, where the `z_k` are the whitened
    /// path and steps and the weights are `C`'s, at `D`'s learning rates
    /// and damped by `β = max(1, √cond(corr C) − 1)`. `negative`: the
    /// negative weights of this generation (a skipped step's is 0).
    fn update_decoding(
        &mut self,
        y_w: &DVector<f64>,
        h: f64,
        sorted_steps: &[&DVector<f64>],
        negative: &[f64],
    ) {
        let n = self.n as f64;
        let (c_1, c_mu, c_c) = dd_rates(n, self.mu_eff);
        let beta = self.correlation_condition().sqrt().max(2.0) - 1.0;
        let shift = self.encode(y_w);
        let Some(dd) = self.dd.as_ref() else {
            return;
        };
        let mut p_c = DVector::from_column_slice(&dd.p_c) * (1.0 - c_c);
        if h > 0.0 {
            p_c += (c_c * (2.0 - c_c) * self.mu_eff).sqrt() * shift;
        }
        let mu = self.weights.len();
        let weights = std::iter::once(c_1)
            .chain(self.weights.iter().map(|w| c_mu * w))
            .chain(negative.iter().map(|w| c_mu * w))
            .map(|w| w / beta);
        let vectors = std::iter::once(self.whiten(&self.decode(p_c.clone()))).chain(
            sorted_steps[..mu + self.neg_weights.len()]
                .iter()
                .map(|y| self.whiten(y)),
        );
        let mut exponent = DVector::zeros(self.n);
        let mut sum_w = 0.0;
        for (w, z) in weights.zip(vectors) {
            exponent += w * z.component_mul(&z);
            sum_w += w;
        }
        let scale: Vec<f64> = dd
            .scale
            .iter()
            .zip(exponent.iter())
            .map(|(s, e)| s * ((e - sum_w) / 2.0).exp())
            .collect();
        self.dd = Some(Decoding {
            scale,
            p_c: p_c.as_slice().to_vec(),
        });
    }

    /// The condition number of `C`'s correlation matrix.
    fn correlation_condition(&self) -> f64 {
        let inv_sd = self.cov.diagonal().map(|c| 1.0 / c.sqrt());
        let corr = DMatrix::from_fn(self.n, self.n, |i, j| {
            self.cov[(i, j)] * inv_sd[i] * inv_sd[j]
        });
        let ev = SymmetricEigen::new(corr).eigenvalues;
        let (lo, hi) = ev.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
        if lo > 0.0 { hi / lo } else { f64::INFINITY }
    }

    /// The termination criteria, checked after each generation; `sorted` is
    /// the generation's costs, best first.
    fn check_stop(&mut self, sorted: &[f64], flat: bool) -> Option<CmaesStop> {
        let n = self.n as f64;
        let lambda = self.lambda as f64;
        let history_len = 10 + (30.0 * n / lambda).ceil() as usize;
        self.history.push_back(sorted[0]);
        while self.history.len() > history_len {
            self.history.pop_front();
        }
        let range = |it: &mut dyn Iterator<Item = &f64>| {
            let (lo, hi) = it.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &c| {
                (lo.min(c), hi.max(c))
            });
            hi - lo
        };
        if self.history.len() == history_len {
            if range(&mut self.history.iter().chain(sorted)) < TOL_FUN {
                return Some(CmaesStop::TolFun);
            }
            if range(&mut self.history.iter()) < TOL_FUN {
                return Some(CmaesStop::TolFunHist);
            }
        }
        self.flat = if flat { self.flat + 1 } else { 0 };
        if self.flat >= FLAT_GENERATIONS {
            return Some(CmaesStop::FlatFitness);
        }
        let max_sd = (0..self.n).fold(0.0f64, |a, i| a.max(self.coordinate_sd(i)));
        let tol_x = TOL_X * self.sigma0;
        if self.sigma * max_sd < tol_x && self.sigma * self.encode(&self.p_c).amax() < tol_x {
            return Some(CmaesStop::TolX);
        }
        let (dmin, dmax) = self.d.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
        if self.sigma / self.sigma0 > TOL_UP_SIGMA * dmax {
            return Some(CmaesStop::TolUpSigma);
        }
        if (dmax / dmin).powi(2) > MAX_CONDITION {
            return Some(CmaesStop::ConditionCov);
        }
        let axis = (self.generation as usize) % self.n;
        let step = self.encode(&(0.1 * self.sigma * self.d[axis] * self.b.column(axis)));
        if (0..self.n).all(|i| self.mean[i] + step[i] == self.mean[i]) {
            return Some(CmaesStop::NoEffectAxis);
        }
        if (0..self.n).any(|i| {
            let m = self.mean[i];
            m + 0.2 * self.sigma * self.coordinate_sd(i) == m
        }) {
            return Some(CmaesStop::NoEffectCoord);
        }
        if self.stagnated(sorted) {
            return Some(CmaesStop::Stagnation);
        }
        match self.max_evaluations {
            Some(cap) if self.evaluations >= cap => Some(CmaesStop::SmallBudget),
            _ => None,
        }
    }

    fn stagnated(&mut self, sorted: &[f64]) -> bool {
        self.bests.push_back(sorted[0]);
        self.medians.push_back(sorted[sorted.len() / 2]);
        if self.bests.len() > STAGNATION_MAX {
            self.bests.pop_front();
            self.medians.pop_front();
        }
        let min_len = 120 + (30.0 * self.n as f64 / self.lambda as f64).ceil() as usize;
        let len = self.bests.len();
        if len < min_len {
            return false;
        }
        let window = min_len.max(len.div_ceil(5)).min(len);
        let k = (3 * window).div_ceil(10);
        let no_progress = |h: &VecDeque<f64>| {
            let recent: Vec<f64> = h.iter().skip(len - window).copied().collect();
            median(&recent[window - k..]) >= median(&recent[..k])
        };
        no_progress(&self.bests) && no_progress(&self.medians)
    }

    fn snapshot(&self) -> CmaesSnapshot {
        CmaesSnapshot {
            // With the lin-quad transform the mean may lie outside the box;
            // a warm start gets the point it stands for.
            mean: self.mean.iter().map(|&m| self.phenotype(m)).collect(),
            sigma: self.sigma,
            // `dd`'s whole covariance, `D C D`: a warm start begins with
            // `D = I`.
            cov: (0..self.n)
                .map(|i| {
                    (0..self.n)
                        .map(|j| match &self.dd {
                            None => self.cov[(i, j)],
                            // Symmetric to the bit, as `C` is.
                            Some(dd) => (dd.scale[i] * dd.scale[j]) * self.cov[(i, j)],
                        })
                        .collect()
                })
                .collect(),
            p_sigma: self.p_sigma.as_slice().to_vec(),
            p_c: self.encode(&self.p_c).as_slice().to_vec(),
            generation: self.generation,
            lambda: self.lambda,
        }
    }
}

/// One CMA-ES run's state, exactly (its strategy parameters follow from
/// `n` and `lambda`). Matrices by rows; `b` and `d` are the
/// eigendecomposition the next generation samples from, kept rather than
/// recomputed so that nothing depends on redoing it bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EsCheckpoint {
    lambda: usize,
    mean: Vec<f64>,
    sigma: f64,
    sigma0: f64,
    cov: Vec<Vec<f64>>,
    b: Vec<Vec<f64>>,
    d: Vec<f64>,
    p_sigma: Vec<f64>,
    p_c: Vec<f64>,
    generation: u64,
    history: Vec<f64>,
    flat: usize,
    bests: Vec<f64>,
    medians: Vec<f64>,
    evaluations: usize,
    max_evaluations: Option<usize>,
    stop: Option<CmaesStop>,
    /// Absent from checkpoints written before strategies existed, which were
    /// all of the tutorial's.
    #[serde(default = "CmaesStrategy::tutorial")]
    strategy: CmaesStrategy,
    /// `recall`'s incumbent; absent for the other strategies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    incumbent: Option<Incumbent>,
    /// `dd`'s diagonal; absent for the other strategies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    dd: Option<Decoding>,
}

/// The CMA-ES solver's state with its restart regime's, exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesCheckpoint {
    es: EsCheckpoint,
    rng: super::checkpoint::RngState,
    regime: Restarts,
    sigma0: f64,
    lambda_def: usize,
    restart: Restart,
    large_evaluations: usize,
    small_evaluations: usize,
    large_lambda: usize,
    large_run_evaluations: usize,
    small: bool,
    /// lq-CMA-ES's archive; absent for plain CMA-ES, whose checkpoints are
    /// as they were before lq-CMA-ES resumed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    surrogate: Option<SurrogateCheckpoint>,
    /// `model`'s archive; absent for the other strategies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    model: Option<SurrogateCheckpoint>,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

fn matrix(rows: &[Vec<f64>], n: usize, name: &str) -> Result<DMatrix<f64>, OptimError> {
    if rows.len() != n || rows.iter().any(|r| r.len() != n) {
        return Err(super::checkpoint::bad(format!("{name} must be {n}×{n}")));
    }
    Ok(DMatrix::from_fn(n, n, |i, j| rows[i][j]))
}

fn vector(v: &[f64], n: usize, name: &str) -> Result<DVector<f64>, OptimError> {
    if v.len() != n {
        return Err(super::checkpoint::bad(format!(
            "{name} must have {n} entries"
        )));
    }
    Ok(DVector::from_column_slice(v))
}

impl Es {
    fn checkpoint(&self) -> EsCheckpoint {
        EsCheckpoint {
            lambda: self.lambda,
            mean: self.mean.as_slice().to_vec(),
            sigma: self.sigma,
            sigma0: self.sigma0,
            cov: rows(&self.cov),
            b: rows(&self.b),
            d: self.d.as_slice().to_vec(),
            p_sigma: self.p_sigma.as_slice().to_vec(),
            p_c: self.p_c.as_slice().to_vec(),
            generation: self.generation,
            history: self.history.iter().copied().collect(),
            flat: self.flat,
            bests: self.bests.iter().copied().collect(),
            medians: self.medians.iter().copied().collect(),
            evaluations: self.evaluations,
            max_evaluations: self.max_evaluations,
            stop: self.stop,
            strategy: self.strategy,
            incumbent: self.incumbent.clone(),
            dd: self.dd.clone(),
        }
    }

    fn from_checkpoint(c: &EsCheckpoint, n: usize) -> Result<Self, OptimError> {
        if !(2..=MAX_LAMBDA).contains(&c.lambda) {
            return Err(super::checkpoint::bad(format!(
                "lambda must be from 2 to {MAX_LAMBDA}, got {}",
                c.lambda
            )));
        }
        let mut es = Es::new(
            vector(&c.mean, n, "mean")?.as_slice().to_vec(),
            c.sigma0,
            c.lambda,
            c.strategy,
        );
        es.sigma = c.sigma;
        es.cov = matrix(&c.cov, n, "cov")?;
        es.b = matrix(&c.b, n, "b")?;
        es.d = vector(&c.d, n, "d")?;
        es.p_sigma = vector(&c.p_sigma, n, "p_sigma")?;
        es.p_c = vector(&c.p_c, n, "p_c")?;
        es.generation = c.generation;
        es.history = c.history.iter().copied().collect();
        es.flat = c.flat;
        es.bests = c.bests.iter().copied().collect();
        es.medians = c.medians.iter().copied().collect();
        es.evaluations = c.evaluations;
        es.max_evaluations = c.max_evaluations;
        es.stop = c.stop;
        if let Some(inc) = &c.incumbent {
            vector(&inc.x, n, "incumbent.x")?;
        }
        es.incumbent = c.incumbent.clone();
        if es.dd.is_some() {
            let Some(dd) = &c.dd else {
                return Err(super::checkpoint::bad(
                    "a dd run's checkpoint must hold its diagonal (dd)".into(),
                ));
            };
            let scale = vector(&dd.scale, n, "dd.scale")?;
            vector(&dd.p_c, n, "dd.p_c")?;
            if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(super::checkpoint::bad(
                    "dd.scale must be positive and finite".into(),
                ));
            }
            es.dd = Some(dd.clone());
        }
        Ok(es)
    }
}

/// pycma's `BoxConstraintsLinQuadTransformation` for `[0, 1]` (margins
/// 0.05): periodic, the identity on `[0.05, 0.95]`, quadratic to the bounds.
fn lin_quad(v: f64) -> f64 {
    const A: f64 = 0.05;
    let mut y = v;
    if !(-2.0 * A - 0.5..=1.0 + 2.0 * A + 0.5).contains(&y) {
        let r = 2.0 * (1.0 + 2.0 * A);
        let s = -2.0 * A - 0.5;
        y -= r * ((y - s) / r).floor();
    }
    if y > 1.0 + A {
        y -= 2.0 * (y - 1.0 - A);
    }
    if y < -A {
        y += 2.0 * (-A - y);
    }
    if y < A {
        y = (y + A).powi(2) / (4.0 * A);
    }
    if y > 1.0 - A {
        y = 1.0 - (y - (1.0 + A)).powi(2) / (4.0 * A);
    }
    y.clamp(0.0, 1.0)
}

/// The preimage of `p ∈ [0, 1]` under [`lin_quad`] in `[−0.05, 1.05]`.
fn lin_quad_inverse(p: f64) -> f64 {
    const A: f64 = 0.05;
    if p < A {
        -A + (4.0 * A * p).sqrt()
    } else if p > 1.0 - A {
        1.0 + A - (4.0 * A * (1.0 - p)).sqrt()
    } else {
        p
    }
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The CMA-ES solver, with its restarts. See the [module docs](self).
#[derive(Clone, Debug)]
pub struct Cmaes {
    es: Es,
    rng: ChaCha8Rng,
    regime: Restarts,
    /// The σ0 and λ_def restarts scale from.
    sigma0: f64,
    lambda_def: usize,
    restart: Restart,
    /// Evaluations used by the large (the first run included) and the small
    /// BIPOP regime's runs, the latest large λ and its run's evaluations.
    large_evaluations: usize,
    small_evaluations: usize,
    large_lambda: usize,
    large_run_evaluations: usize,
    /// Whether the current run is a small BIPOP one.
    small: bool,
    /// lq-CMA-ES's model, when the generations are ranked through it.
    surrogate: Option<Surrogate>,
    /// `model`'s archive and quadratic model, whose proposal each
    /// generation samples (not lq-CMA-ES's ranking: see `surrogate`).
    model: Option<Surrogate>,
}

impl Cmaes {
    /// Initial step size in the unit box, chosen from the medians of `cargo
    /// bench --bench tuning -- sigma` on `paper` and `asmc` at budgets 500
    /// and 2000 (the table and the reasoning are in docs/performance.md,
    /// "CMA-ES step size"), against the 0.3 used before.
    pub const DEFAULT_SIGMA0: f64 = 1.0 / 6.0;

    /// The restart regime of the optimiser named `cmaes`. At the benchmark's
    /// budgets no termination criterion fired on `paper` or `asmc`, so the
    /// regimes gave the same runs; IPOP, the simpler, is the default.
    pub const DEFAULT_RESTARTS: Restarts = Restarts::Ipop;

    /// The strategy of a run that names none: [`CmaesStrategy::Model`].
    /// It makes `dd`'s run until its archive supports a full quadratic
    /// model (from about evaluation 1050 on `paper`, 640 on `robust`, 420
    /// on `asmc`), so at budgets below that it is `dd`. Against `dd` its
    /// medians are lower in three of the four columns of the benchmark
    /// where they differ (five seeds; ten seeds: three, and one level), and
    /// on `robust` at 2000 eight of ten seeds end lower
    /// (docs/performance.md, "Model proposals").
    pub const DEFAULT_STRATEGY: CmaesStrategy = CmaesStrategy::Model;

    /// Default population size `λ = 4 + ⌊3 ln n⌋` (Table 1).
    pub fn default_lambda(n: usize) -> usize {
        4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize
    }

    /// A CMA-ES with mean `x0` (in the box), step size `sigma0`, the
    /// default population size and no restarts.
    ///
    /// The mean is `x0` itself, also under the lin-quad transform of the
    /// active strategies, where pycma starts from its preimage. Within 0.05
    /// of a face the distribution is then centred a little inside `x0`
    /// (the paper's `eps` at 0.008 of its range stands for 0.017), a
    /// small offset against σ0 = 1/6 that is kept so that earlier runs
    /// repeat. (A warm start does take the preimage, of the mean it was
    /// given.) The first evaluation is `x0` either way.
    ///
    /// # Errors
    ///
    /// Empty `x0`, or `sigma0` not positive and finite.
    pub fn new(x0: Vec<f64>, sigma0: f64, seed: u64) -> Result<Self, OptimError> {
        let n = x0.len();
        Self::with_lambda(x0, sigma0, seed, Self::default_lambda(n))
    }

    /// As [`Cmaes::new`] with population size `lambda` (from 2 to
    /// [`MAX_LAMBDA`]).
    ///
    /// # Errors
    ///
    /// Empty `x0`, `sigma0` not positive and finite, `lambda` outside
    /// `2..=MAX_LAMBDA`.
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
        if !(2..=MAX_LAMBDA).contains(&lambda) {
            return Err(OptimError::InvalidParameter(format!(
                "CMA-ES: lambda must be from 2 to {MAX_LAMBDA}, got {lambda}"
            )));
        }
        Ok(Self {
            es: Es::new(x0, sigma0, lambda, Self::DEFAULT_STRATEGY),
            rng: ChaCha8Rng::seed_from_u64(seed),
            regime: Restarts::None,
            sigma0,
            lambda_def: Self::default_lambda(n),
            restart: Restart::default(),
            large_evaluations: 0,
            small_evaluations: 0,
            large_lambda: lambda,
            large_run_evaluations: 0,
            small: false,
            surrogate: None,
            model: Self::DEFAULT_STRATEGY.injects().then(|| Surrogate::new(n)),
        })
    }

    /// A CMA-ES that continues from `state` (a warm start): its mean, σ,
    /// covariance, paths and λ. Restarts scale from `sigma0` and the default
    /// λ as in a fresh run.
    ///
    /// # Errors
    ///
    /// A `state` that fails [`CmaesSnapshot::check`], a non-positive `sigma0`,
    /// or a covariance that cannot be decomposed.
    pub fn resume(
        state: &CmaesSnapshot,
        sigma0: f64,
        seed: u64,
        strategy: CmaesStrategy,
    ) -> Result<Self, OptimError> {
        let n = state.mean.len();
        state.check(n, "optimizer state")?;
        // The snapshot holds the point the mean stands for; the
        // distribution's mean is its preimage.
        let mean = if strategy.is_active() {
            state.mean.iter().map(|&p| lin_quad_inverse(p)).collect()
        } else {
            state.mean.clone()
        };
        let mut s = Self::with_lambda(mean, sigma0, seed, state.lambda)?.with_strategy(strategy);
        let es = &mut s.es;
        es.sigma = state.sigma;
        es.cov = DMatrix::from_fn(n, n, |i, j| state.cov[i][j]);
        es.p_sigma = DVector::from_column_slice(&state.p_sigma);
        es.p_c = DVector::from_column_slice(&state.p_c);
        es.generation = state.generation;
        if !es.decompose() {
            return Err(OptimError::InvalidParameter(
                "optimizer state.cov: its eigendecomposition did not converge".into(),
            ));
        }
        Ok(s)
    }

    /// The same solver with `strategy`; before its first generation only
    /// (the strategy's constants are the run's).
    pub fn with_strategy(mut self, strategy: CmaesStrategy) -> Self {
        let old = &self.es;
        let mut es = Es::new(
            old.mean.as_slice().to_vec(),
            old.sigma0,
            old.lambda,
            strategy,
        );
        es.sigma = old.sigma;
        es.cov = old.cov.clone();
        es.b = old.b.clone();
        es.d = old.d.clone();
        es.p_sigma = old.p_sigma.clone();
        es.p_c = old.p_c.clone();
        es.generation = old.generation;
        self.es = es;
        self.model = strategy.injects().then(|| Surrogate::new(self.es.n));
        self
    }

    /// The run's strategy.
    pub fn strategy(&self) -> CmaesStrategy {
        self.es.strategy
    }

    /// The same solver with restart regime `regime`.
    pub fn with_restarts(mut self, regime: Restarts) -> Self {
        self.regime = regime;
        self
    }

    /// The same solver ranking each generation through a linear-quadratic
    /// surrogate (lq-CMA-ES; see [`super::surrogate`]): only as many
    /// candidates are truly evaluated as the model needs to be trusted.
    pub fn with_surrogate(mut self) -> Self {
        self.surrogate = Some(Surrogate::new(self.es.n));
        self
    }

    /// The surrogate, for lq-CMA-ES.
    pub fn surrogate(&self) -> Option<&Surrogate> {
        self.surrogate.as_ref()
    }

    /// Population size λ of the current run.
    pub fn lambda(&self) -> usize {
        self.es.lambda
    }

    /// Current step size σ.
    pub fn sigma(&self) -> f64 {
        self.es.sigma
    }

    /// Current mean.
    pub fn mean(&self) -> &[f64] {
        self.es.mean.as_slice()
    }

    /// Which stopping criterion fired in the current run, if any.
    pub fn stop_reason(&self) -> Option<CmaesStop> {
        self.es.stop
    }

    /// The current run and why it began.
    pub fn restart(&self) -> Restart {
        self.restart
    }

    /// The state to warm-start a later run from.
    pub fn snapshot(&self) -> CmaesSnapshot {
        self.es.snapshot()
    }

    /// The whole state, for a per-generation checkpoint.
    pub fn checkpoint(&self) -> CmaesCheckpoint {
        CmaesCheckpoint {
            es: self.es.checkpoint(),
            rng: super::checkpoint::RngState::of(&self.rng),
            regime: self.regime,
            sigma0: self.sigma0,
            lambda_def: self.lambda_def,
            restart: self.restart,
            large_evaluations: self.large_evaluations,
            small_evaluations: self.small_evaluations,
            large_lambda: self.large_lambda,
            large_run_evaluations: self.large_run_evaluations,
            small: self.small,
            surrogate: self.surrogate.as_ref().map(Surrogate::checkpoint),
            model: self.model.as_ref().map(Surrogate::checkpoint),
        }
    }

    /// The solver exactly as it was when `c` was taken, its surrogate
    /// (lq-CMA-ES) included.
    ///
    /// # Errors
    ///
    /// A checkpoint whose shapes are not of dimension `n`.
    pub fn from_checkpoint(c: &CmaesCheckpoint, n: usize) -> Result<Self, OptimError> {
        for (field, lambda) in [
            ("large_lambda", c.large_lambda),
            ("lambda_def", c.lambda_def),
        ] {
            if !(2..=MAX_LAMBDA).contains(&lambda) {
                return Err(super::checkpoint::bad(format!(
                    "{field} must be from 2 to {MAX_LAMBDA}, got {lambda}"
                )));
            }
        }
        Ok(Self {
            es: Es::from_checkpoint(&c.es, n)?,
            rng: c.rng.rng()?,
            regime: c.regime,
            sigma0: c.sigma0,
            lambda_def: c.lambda_def,
            restart: c.restart,
            large_evaluations: c.large_evaluations,
            small_evaluations: c.small_evaluations,
            large_lambda: c.large_lambda,
            large_run_evaluations: c.large_run_evaluations,
            small: c.small,
            surrogate: c
                .surrogate
                .as_ref()
                .map(|s| Surrogate::from_checkpoint(s, n))
                .transpose()?,
            model: match (&c.model, c.es.strategy.injects()) {
                (Some(m), true) => Some(Surrogate::from_checkpoint(m, n)?),
                (None, false) => None,
                (None, true) => {
                    return Err(super::checkpoint::bad(
                        "a model checkpoint must hold its model's archive".into(),
                    ));
                }
                (Some(_), false) => {
                    return Err(super::checkpoint::bad(format!(
                        "a {} checkpoint holds no model's archive",
                        c.es.strategy
                    )));
                }
            },
        })
    }

    /// Replaces the stopped run by the next one of the regime.
    fn start_next_run(&mut self, reason: CmaesStop) {
        let used = self.es.evaluations;
        if self.small {
            self.small_evaluations += used;
        } else {
            self.large_evaluations += used;
            self.large_run_evaluations = used;
        }
        let n = self.es.n;
        let small =
            self.regime == Restarts::Bipop && self.small_evaluations < self.large_evaluations;
        let (lambda, sigma, cap) = if small {
            let u: f64 = self.rng.random();
            let base = self.lambda_def as f64;
            let ratio = 0.5 * self.large_lambda as f64 / base;
            let lambda = ((base * ratio.powf(u * u)).floor() as usize).max(2);
            let cap = (self.large_run_evaluations / 2).max(lambda);
            (lambda, self.sigma0 * 10f64.powf(-2.0 * u), Some(cap))
        } else {
            self.large_lambda = (2 * self.large_lambda).min(MAX_LAMBDA);
            (self.large_lambda, self.sigma0, None)
        };
        let mean: Vec<f64> = (0..n).map(|_| self.rng.random::<f64>()).collect();
        self.es = Es::new(mean, sigma, lambda, self.es.strategy);
        self.es.max_evaluations = cap;
        self.small = small;
        for s in [&mut self.surrogate, &mut self.model].into_iter().flatten() {
            s.reset();
        }
        self.restart = Restart {
            index: self.restart.index + 1,
            reason: Some(reason),
        };
    }
}

impl<O> Solver<O, CmaesState> for Cmaes
where
    O: RacingCost + SyncAlias,
{
    fn name(&self) -> &str {
        "CMA-ES"
    }

    /// Evaluates the start point, so that the run's first evaluation is `x0`
    /// (the mean, or for a warm start the point it was given).
    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: CmaesState,
    ) -> Result<(CmaesState, Option<KV>), Error> {
        let x0 = match state.get_param() {
            Some(x) => x.clone(),
            None => self.es.mean.as_slice().to_vec(),
        };
        let cost = problem.cost(&x0)?;
        if let Some(s) = &mut self.surrogate {
            s.record(&x0, cost);
        }
        if let Some(m) = &mut self.model {
            // The archive is in the distribution's coordinates (the
            // generations' points are recorded where it drew them), and near
            // a face of the box those differ from the box's by up to 0.05.
            let x: Vec<f64> = super::ledger::to_box(&x0)
                .iter()
                .map(|&p| self.es.genotype(p))
                .collect();
            m.record(&x, cost);
        }
        Ok((state.individual(x0).cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: CmaesState,
    ) -> Result<(CmaesState, Option<KV>), Error> {
        if let Some(reason) = self.es.stop {
            // `terminate` let a stopped run through: the regime restarts it.
            self.start_next_run(reason);
            let restart = self.restart;
            problem.problem("restart", |p| {
                p.restarted(restart);
                Ok(())
            })?;
        }
        let n = self.es.n as f64;
        let clip = n.sqrt() + 2.0 * n / (n + 2.0);
        let lambda = self.es.lambda;
        let (mut xs, mut ys): (Vec<Vec<f64>>, Vec<DVector<f64>>) = self
            .es
            .draw_z(&mut self.rng, lambda)
            .into_iter()
            .map(|z| self.es.sample(z, clip))
            .unzip();
        // `model`: the generation's last sample gives way to the model's
        // proposal (drawn all the same, so the others are as without it).
        let mut injected = None;
        if let Some(y) = (self.model.as_ref()).and_then(|m| self.es.proposal(m.model(), clip)) {
            let x = &self.es.mean + self.es.sigma * self.es.encode(&y);
            xs[lambda - 1] = x.iter().map(|&v| self.es.phenotype(v)).collect();
            ys[lambda - 1] = y;
            injected = Some(lambda - 1);
        }
        if self.model.is_some() {
            // So that `history.csv` tells the proposal from the samples.
            let proposal = injected.map(|j| xs[j].as_slice());
            problem.problem("proposing", |p| {
                p.proposing(proposal);
                Ok(())
            })?;
        }
        // Where the distribution drew this generation, for `model`'s archive.
        let drawn_from = self
            .model
            .is_some()
            .then(|| (self.es.mean.clone(), self.es.sigma));
        let (costs, exact, evaluated, tau) = match &mut self.surrogate {
            None => {
                // The μ parents' costs are exact. The others are what
                // racing showed them to cost at least, so active CMA's
                // negative weights go by that order, not the exact one.
                let race = Race::KeepBest(self.es.weights.len());
                let costs =
                    problem.bulk_problem("cost_count", xs.len(), |p| p.race_cost(&xs, &race))?;
                let exact = costs.iter().copied().map(Some).collect();
                (costs, exact, lambda, None)
            }
            Some(surrogate) => {
                // Exact costs, no racing: the model is fitted to them and
                // Kendall's τ compares its ranking with theirs, so a lower
                // bound would be a wrong data point, not just a loser.
                let screened = surrogate.screen(&xs, |batch| {
                    let left = problem
                        .problem("remaining", |p| Ok(p.remaining()))?
                        .unwrap_or(batch.len());
                    let batch = &batch[..batch.len().min(left)];
                    problem.bulk_problem("cost_count", batch.len(), |p| {
                        p.race_cost(batch, &Race::Exact)
                    })
                })?;
                (
                    screened.values,
                    screened.exact,
                    screened.evaluated,
                    Some(screened.tau),
                )
            }
        };
        self.es.evaluations += evaluated;
        // Stable sort: ties keep sampling order, so the ranking is a function
        // of the costs alone.
        let mut order: Vec<usize> = (0..lambda).collect();
        order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
        // The generation's best true evaluation; with a surrogate the
        // model's favourite may not have been evaluated.
        let best = order
            .iter()
            .copied()
            .filter_map(|i| exact[i].map(|c| (i, c)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((order[0], costs[order[0]]));
        if exact[best.0].is_some() {
            self.es.offer_incumbent(&ys[best.0], best.1);
        }
        let sorted: Vec<&DVector<f64>> = order.iter().map(|&i| &ys[i]).collect();
        if let (Some(model), Some((mean_before, sigma_before))) = (&mut self.model, &drawn_from) {
            // The μ best, the only exact costs under racing (the others
            // may be lower bounds), where the distribution drew them.
            // Best last: the newest in the archive.
            let es = &self.es;
            model.record_all(
                order
                    .iter()
                    .take(es.weights.len())
                    .rev()
                    .filter_map(|&i| exact[i].map(|c| (i, c)))
                    .map(|(i, c)| {
                        let x = mean_before + *sigma_before * es.encode(&ys[i]);
                        (x.as_slice().to_vec(), c)
                    }),
            );
        }
        // pycma's `CMA_active_injected = 0`: a proposal among the worst
        // gets no negative weight, since it was not drawn from `C`.
        let skip = injected.and_then(|j| order.iter().position(|&i| i == j));
        self.es.update(&sorted, skip);
        // Flat fitness (tutorial Appendix B): if the best and the
        // ⌈0.1 + λ/4⌉-th best cost are equal, selection carries no
        // information and CSA would shrink σ; widen the search instead. For us
        // this is mostly a plateau of failed simulations (`FAILED_COST`).
        let k = (0.1 + lambda as f64 / 4.0).ceil() as usize;
        let flat = costs[order[0]] == costs[order[k.clamp(1, lambda) - 1]];
        if flat {
            self.es.sigma *= (0.2 + self.es.c_sigma / self.es.d_sigma).exp();
        }
        let mut recalled = false;
        self.es.stop = if self.es.decompose() {
            recalled = self.es.recall();
            let sorted_costs: Vec<f64> = order.iter().map(|&i| costs[i]).collect();
            self.es.check_stop(&sorted_costs, flat)
        } else {
            Some(CmaesStop::EigenFailed)
        };
        let mut kv = argmin::kv!(
            "sigma" => self.es.sigma;
            "restart" => self.restart.index as u64;
            "evaluated" => evaluated as u64;
            "recalled" => recalled;
        );
        if let Some(tau) = tau {
            kv.insert("tau", tau.into());
        }
        Ok((state.individual(xs[best.0].clone()).cost(best.1), Some(kv)))
    }

    fn terminate(&mut self, _state: &CmaesState) -> TerminationStatus {
        match (self.es.stop, self.regime) {
            (None, _) => TerminationStatus::NotTerminated,
            (Some(_), Restarts::Ipop | Restarts::Bipop) => TerminationStatus::NotTerminated,
            (Some(CmaesStop::EigenFailed), Restarts::None) => TerminationStatus::Terminated(
                TerminationReason::SolverExit("CMA-ES: eigendecomposition failed".into()),
            ),
            (Some(_), Restarts::None) => {
                TerminationStatus::Terminated(TerminationReason::SolverConverged)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `a` within `rel` of `b`, relative to `|b|` or to `floor` if larger.
    fn within(a: f64, b: f64, rel: f64, floor: f64, what: &str) {
        assert!(
            (a - b).abs() <= rel * b.abs().max(floor),
            "{what}: {a} vs the reference's {b}"
        );
    }

    fn close(a: f64, b: f64, what: &str) {
        within(a, b, 1e-12, 1e-300, what);
    }

    /// pycma 4.6.0's strategy parameters (`es.sp`, `es.adapt_sigma`) for
    /// `CMAEvolutionStrategy(n * [0.5], 1/6, {'bounds': [0, 1]})`, printed by
    /// pycma itself: an independent implementation of the same formulas.
    #[test]
    fn active_constants_and_weights_are_pycmas() {
        #[rustfmt::skip]
        let cases: [(usize, usize, [f64; 5], &[f64]); 3] = [
            (15, 12, [0.26367241594121305, 1.2636724159412132, 0.007423368779341557,
                      0.015356119963948416, 0.21790909779312997],
             &[0.4024029428187127, 0.25338908403288657, 0.16622156455542053,
               0.10437522524706053, 0.0564034775763251, 0.017207705769594468,
               -0.05049391096508631, -0.14147632559978493, -0.22172850283241133,
               -0.2935165216143377, -0.3584566838295879, -0.41774240701130455]),
            (24, 13, [0.19305039957288334, 1.1930503995728834, 0.003105248344127383,
                      0.007300413021077882, 0.14703896342192718],
             &[0.3818347890600878, 0.24582249290900893, 0.1662604000236473,
               0.10981019675793004, 0.0660240173767575, 0.03024810387256846, 0.0,
               -0.08093809345409644, -0.15233055151128025, -0.21619328142876085,
               -0.273964147803388, -0.32670481667485857, -0.3752215289375438]),
            (10, 10, [0.3196142529106334, 1.3196142529106334, 0.015283824524751714,
                      0.02355177665041747, 0.29499038303562225],
             &[0.45627264690340597, 0.2707530970017852, 0.16223111715866978,
               0.08523354710016448, 0.025509591835974777, -0.08001260758087224,
               -0.22176416099914653, -0.34455494178482093, -0.45286408637842196,
               -0.5497499176973853]),
        ];
        for (n, lambda, [cs, damps, c1, cmu, cc], weights) in cases {
            assert_eq!(Cmaes::default_lambda(n), lambda);
            let es = Es::new(vec![0.5; n], 1.0 / 6.0, lambda, CmaesStrategy::Active);
            close(es.c_sigma, cs, "c_sigma");
            close(es.d_sigma, damps, "d_sigma");
            close(es.c_1, c1, "c_1");
            close(es.c_mu, cmu, "c_mu");
            close(es.c_c, cc, "c_c");
            let ours: Vec<f64> = es.weights.iter().chain(&es.neg_weights).copied().collect();
            assert_eq!(ours.len(), lambda);
            for (i, (a, b)) in ours.iter().zip(weights).enumerate() {
                assert!((a - b).abs() < 1e-12, "n {n}, weight {i}: {a} vs {b}");
            }
        }
    }

    /// `recall` keeps the best sample it is offered, and takes the mean back
    /// to it, once, when it lies beyond [`RECALL_RADIUS`] in the
    /// distribution's metric, emptying the paths; nearer, nothing moves.
    /// Other strategies keep no incumbent.
    /// pycma 4.6's `E‖N(0, I)‖` for `n = 4`: it tabulates the exact value
    /// (`√2 Γ(5/2)/Γ(2)`), where quadtune has the tutorial's approximation
    /// (1.880952…, 5e-4 higher).
    const PYCMA_CHI_4: f64 = 1.8799712059732505;

    /// Eight generations of `strategy` in `n = 4`, `λ = 8`, from mean 0.5
    /// and σ 0.2, on fixed steps, in the state pycma 4.6 starts from: its
    /// initial `C` is `diag(exp(1e-4 i/n))` ("prevent equal eigenvals, a
    /// hack for np.linalg", `GaussFullSampler`) and its `E‖N(0, I)‖` is
    /// [`PYCMA_CHI_4`]. Those two are all that separate quadtune's runs
    /// from pycma's: without them σ and `C` differ by 1.4e-4 and 7e-5
    /// (relative) after the first generation; with them the state after
    /// eight agrees to about 1e-9. quadtune keeps `C = I` and the tutorial's
    /// `E‖N(0, I)‖`, so that earlier runs repeat.
    ///
    /// The reference is pycma itself (`popsize` 8, no bounds, mirrors off),
    /// its sampler replaced by one that returns these steps after the
    /// `update_now` a real `ask` does; its state after the eighth `tell`,
    /// printed by `benches/peers/pycma_steps.py`.
    fn eight_generations_from_pycmas_start(strategy: CmaesStrategy) -> Es {
        let (n, lambda) = (4, 8);
        let mut es = Es::new(vec![0.5; n], 0.2, lambda, strategy);
        es.cov = DMatrix::from_diagonal(&DVector::from_fn(n, |i, _| {
            (1e-4 / n as f64 * i as f64).exp()
        }));
        assert!(es.decompose());
        es.chi_n = PYCMA_CHI_4;
        let cost = |x: &DVector<f64>| -> f64 {
            x.iter()
                .enumerate()
                .map(|(i, v)| ((i + 1) as f64).powi(2) * (v - 0.3).powi(2))
                .sum()
        };
        for g in 0..8 {
            let ys: Vec<DVector<f64>> = (0..lambda)
                .map(|k| {
                    DVector::from_fn(n, |i, _| {
                        1.5 * (1.0 + k as f64 + 3.0 * i as f64 + 7.0 * g as f64).sin()
                    })
                })
                .collect();
            let costs: Vec<f64> = ys
                .iter()
                .map(|y| cost(&(&es.mean + es.sigma * es.encode(y))))
                .collect();
            let mut order: Vec<usize> = (0..lambda).collect();
            order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
            let sorted: Vec<&DVector<f64>> = order.iter().map(|&i| &ys[i]).collect();
            es.update(&sorted, None);
            assert!(es.decompose());
        }
        es
    }

    /// Agreement to rounding: pycma adds 1e-9 to the Mahalanobis norm by
    /// which it divides the negative weights, and that is the largest
    /// difference left (about 1e-9 relative).
    fn near_pycma(a: f64, b: f64, what: &str) {
        within(a, b, 1e-8, 1e-2, what);
    }

    /// pycma's state after the eighth generation, as `pycma_steps.py`
    /// prints it.
    struct PycmaState {
        sigma: f64,
        mean: [f64; 4],
        p_sigma: [f64; 4],
        p_c: [f64; 4],
        c: [[f64; 4]; 4],
    }

    fn assert_pycmas(es: &Es, want: &PycmaState) {
        for i in 0..4 {
            near_pycma(es.mean[i], want.mean[i], "mean");
            near_pycma(es.p_sigma[i], want.p_sigma[i], "p_sigma");
            near_pycma(es.p_c[i], want.p_c[i], "p_c");
            for (j, &c) in want.c[i].iter().enumerate() {
                near_pycma(es.cov[(i, j)], c, "C");
            }
        }
        near_pycma(es.sigma, want.sigma, "sigma");
    }

    /// Active CMA's update (the `active`, `orthogonal` and `recall`
    /// strategies; they differ only in how samples are drawn and where
    /// the mean goes) against pycma 4.6 with `CMA_diagonal_decoding=0`.
    #[test]
    fn active_generations_agree_with_pycmas() {
        let es = eight_generations_from_pycmas_start(CmaesStrategy::Active);
        #[rustfmt::skip]
        assert_pycmas(&es, &PycmaState {
            sigma: 0.10278376157144359,
            mean: [0.4741945598661002, 0.4846553834297715, 0.5561875506693724, 0.404094109440155],
            p_sigma: [0.7732603648170163, -0.6795346654473597, 0.5722094852953024, -0.4534333223831817],
            p_c: [0.6892785035634078, -0.5111455538035846, 0.32278202230904274, -0.12795800644336036],
            c: [
                [1.0584116612357222, 0.04418916496138429, -0.14590554472134137, 0.2447016240116734],
                [0.04418916496138429, 0.883563273239743, 0.18640330692493712, -0.252614023321636],
                [-0.14590554472134137, 0.18640330692493712, 0.7768797955769671, 0.25547035123726575],
                [0.2447016240116734, -0.252614023321636, 0.25547035123726575, 0.7468615644766593],
            ],
        });
    }

    /// `dd` against pycma 4.6 with `CMA_diagonal_decoding=1`, from the same
    /// start and steps. The last two generations have `β > 1`; `D`'s rates
    /// are pycma's `sigma_vec.parameters(mueff)`, which must agree to
    /// 1e-12. A wrong `D` update misses by far more than rounding: without
    /// `β` by 12 % in generation 7, without the whitening by a factor of 6
    /// (measured on a port of it beside pycma).
    #[test]
    fn dd_generations_agree_with_pycmas() {
        let es = eight_generations_from_pycmas_start(CmaesStrategy::Dd);
        let (c_1, c_mu, c_c) = dd_rates(4.0, es.mu_eff);
        close(es.mu_eff, 2.60017882611318, "mu_eff");
        close(c_1, 0.06992963268376193, "dd c_1");
        close(c_mu, 0.07885439519059452, "dd c_mu");
        close(c_c, 0.2132073815690899, "dd c_c");
        #[rustfmt::skip]
        let want = PycmaState {
            sigma: 0.0800894681646832,
            mean: [0.42651905676747387, 0.5072460850562854, 0.5469323162848069, 0.40521927303027966],
            p_sigma: [-0.5044983703764437, 0.20515625771822715, 0.0982846703519406, -0.3997510176176034],
            p_c: [-0.5241670346245753, 0.2163371064842787, 0.09582281031314588, -0.4060648329106977],
            c: [
                [1.1098741130897491, 0.026448518525203475, -0.1622417828620435, 0.2947877768118049],
                [0.026448518525203468, 0.8857223238849576, 0.19986906548403047, -0.28143507383592425],
                [-0.1622417828620435, 0.19986906548403047, 0.7665540338485978, 0.2624494459437119],
                [0.2947877768118049, -0.28143507383592425, 0.2624494459437119, 0.7618641122060583],
            ],
        };
        assert_pycmas(&es, &want);
        let want_scale = [
            0.2015757197011364,
            0.10228904285935454,
            0.05441275456590175,
            0.039110292532931676,
        ];
        let scale = &es.dd.as_ref().expect("dd").scale;
        for (s, w) in scale.iter().zip(want_scale) {
            near_pycma(*s, w, "D");
        }
        // A warm start gets the whole covariance, `D C D`.
        let snap = es.snapshot();
        for (i, row) in want.c.iter().enumerate() {
            for (j, &c) in row.iter().enumerate() {
                near_pycma(snap.cov[i][j], want_scale[i] * c * want_scale[j], "D C D");
            }
        }
    }

    /// A `dd` checkpoint carries `D`; one without it is refused rather than
    /// resumed with `D = I`.
    #[test]
    fn a_dd_checkpoint_without_its_diagonal_is_refused() {
        let mut es = Es::new(vec![0.5; 3], 0.2, 6, CmaesStrategy::Dd);
        if let Some(dd) = es.dd.as_mut() {
            dd.scale = vec![0.5, 2.0, 1.5];
        }
        let c = es.checkpoint();
        let back = Es::from_checkpoint(&c, 3).expect("resumes");
        assert_eq!(back.dd, es.dd);
        let mut lost = c.clone();
        lost.dd = None;
        let err = Es::from_checkpoint(&lost, 3).expect_err("no diagonal");
        assert!(err.to_string().contains("dd"), "{err}");
    }

    /// `model`'s archive travels with its checkpoint; one without it, or a
    /// checkpoint of another strategy with one, is refused.
    #[test]
    fn a_model_checkpoint_carries_its_archive() {
        let mut cmaes = Cmaes::new(vec![0.5; 3], 0.2, 1)
            .expect("cmaes")
            .with_strategy(CmaesStrategy::Model);
        if let Some(m) = cmaes.model.as_mut() {
            m.record_all([(vec![0.1, 0.2, 0.3], 1.0), (vec![0.4, 0.5, 0.6], 2.0)]);
        }
        let c = cmaes.checkpoint();
        assert!(c.model.is_some());
        let back = Cmaes::from_checkpoint(&c, 3).expect("resumes");
        assert_eq!(back.checkpoint(), c);
        let mut lost = c.clone();
        lost.model = None;
        let err = Cmaes::from_checkpoint(&lost, 3).expect_err("no archive");
        assert!(err.to_string().contains("model"), "{err}");
        let mut other = Cmaes::new(vec![0.5; 3], 0.2, 1)
            .expect("cmaes")
            .with_strategy(CmaesStrategy::Dd)
            .checkpoint();
        assert!(other.model.is_none());
        other.model = c.model.clone();
        let err = Cmaes::from_checkpoint(&other, 3).expect_err("dd with an archive");
        assert!(err.to_string().contains("dd"), "{err}");
    }

    /// A skipped step (`model`'s proposal among the worst) counts as a
    /// negative weight of 0, as in pycma's `CMA_active_injected = 0`: the
    /// whole update, `C`'s decay and `D`'s included, equals the one with
    /// that weight set to 0.
    #[test]
    fn a_skipped_step_is_a_weight_of_zero() {
        let n = 6;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut es = Es::new(vec![0.5; n], 0.2, 12, CmaesStrategy::Model);
        // A generation into the run, so that the paths and D are not trivial.
        for _ in 0..3 {
            let steps: Vec<DVector<f64>> = (0..es.lambda)
                .map(|_| DVector::from_fn(n, |_, _| rng.sample::<f64, _>(StandardNormal)))
                .collect();
            es.update(&steps.iter().collect::<Vec<_>>(), None);
            assert!(es.decompose());
        }
        let steps: Vec<DVector<f64>> = (0..es.lambda)
            .map(|_| DVector::from_fn(n, |_, _| rng.sample::<f64, _>(StandardNormal)))
            .collect();
        let sorted: Vec<&DVector<f64>> = steps.iter().collect();
        let mu = es.weights.len();
        assert!(es.neg_weights.len() > 2, "negative weights to skip");
        for k in [0, es.neg_weights.len() - 1] {
            let mut skipped = es.clone();
            skipped.update(&sorted, Some(mu + k));
            let mut zeroed = es.clone();
            zeroed.neg_weights[k] = 0.0;
            zeroed.update(&sorted, None);
            let same = |a: &[f64], b: &[f64], what: &str| {
                for (x, y) in a.iter().zip(b) {
                    within(*x, *y, 1e-14, 1e-300, what);
                }
            };
            same(skipped.cov.as_slice(), zeroed.cov.as_slice(), "C");
            same(skipped.mean.as_slice(), zeroed.mean.as_slice(), "mean");
            same(&[skipped.sigma], &[zeroed.sigma], "σ");
            let scale = |e: &Es| e.dd.as_ref().expect("dd").scale.clone();
            same(&scale(&skipped), &scale(&zeroed), "D");
            // And the skip changes the update: the test would notice it
            // being ignored.
            let mut kept = es.clone();
            kept.update(&sorted, None);
            assert_ne!(kept.cov, skipped.cov);
        }
    }

    /// `model`'s archive holds the start where the distribution stands for
    /// it: near a face of the box that is the lin-quad transform's
    /// preimage, not the box's coordinate.
    #[test]
    fn a_model_archive_holds_the_start_in_the_distributions_coordinates() {
        use argmin::core::CostFunction;
        struct Bowl;
        impl CostFunction for Bowl {
            type Param = Vec<f64>;
            type Output = f64;
            fn cost(&self, x: &Vec<f64>) -> Result<f64, Error> {
                Ok(x.iter().map(|v| (v - 0.3).powi(2)).sum())
            }
        }
        impl RacingCost for Bowl {}
        let x0 = vec![0.0, 0.01, 0.5, 0.97, 1.0];
        let mut cmaes = Cmaes::new(x0.clone(), 0.2, 1)
            .expect("cmaes")
            .with_strategy(CmaesStrategy::Model);
        let mut problem = Problem::new(Bowl);
        let state = CmaesState::new();
        Solver::init(&mut cmaes, &mut problem, state).expect("init");
        let archive: Vec<_> = cmaes
            .model
            .as_ref()
            .expect("archive")
            .model()
            .points()
            .collect();
        let [(x, cost)] = archive.as_slice() else {
            panic!("one point, the start: {archive:?}");
        };
        assert_eq!(*cost, Bowl.cost(&x0).expect("cost"));
        for (&g, &p) in x.iter().zip(&x0) {
            within(lin_quad(g), p, 1e-12, 1e-12, "the start's phenotype");
        }
        // Near a face the two coordinates differ: -0.05 stands for 0.
        assert!(
            (x[0] + 0.05).abs() < 1e-12 && (x[4] - 1.05).abs() < 1e-12,
            "{x:?}"
        );
        assert_eq!(x[2], 0.5);
    }

    /// The proposal on a convex quadratic the archive fits exactly: the
    /// step to its minimum when that lies within the sampling radius, the
    /// same direction clipped to the radius when it does not, and none
    /// while the archive supports only a simpler model.
    #[test]
    fn a_model_proposal_steps_to_the_quadratics_minimum() {
        let n = 3;
        let minimum = [0.4, 0.55, 0.3];
        // A positive definite, not diagonal, Hessian.
        let a = [[3.0, 1.0, 0.5], [1.0, 2.0, 0.3], [0.5, 0.3, 1.0]];
        let f = |x: &[f64]| -> f64 {
            let d: Vec<f64> = (0..n).map(|i| x[i] - minimum[i]).collect();
            (0..n)
                .map(|i| (0..n).map(|j| d[i] * a[i][j] * d[j]).sum::<f64>())
                .sum()
        };
        let points: Vec<(Vec<f64>, f64)> = (0..30)
            .map(|k| {
                let x: Vec<f64> = (0..n)
                    // A frequency per coordinate: not all in one plane.
                    .map(|i| 0.5 + 0.3 * (1.0 + k as f64 * (1.3 + 0.7 * i as f64)).sin())
                    .collect();
                let c = f(&x);
                (x, c)
            })
            .collect();
        let mut surrogate = Surrogate::new(n);
        surrogate.record_all(points[..5].iter().cloned());
        let clip = 2.0;
        let es_at = |mean: Vec<f64>| {
            let mut es = Es::new(mean, 0.1, 6, CmaesStrategy::Model);
            es.cov = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.2 });
            assert!(es.decompose());
            es
        };
        let near = es_at(vec![0.42, 0.53, 0.31]);
        assert!(near.proposal(surrogate.model(), clip).is_none());
        surrogate.record_all(points[5..].iter().cloned());
        assert_eq!(surrogate.model().complexity(), Complexity::Full);
        let y = near.proposal(surrogate.model(), clip).expect("a proposal");
        assert!(near.mahalanobis(&y) < clip);
        for i in 0..n {
            let x = near.mean[i] + near.sigma * y[i];
            assert!((x - minimum[i]).abs() < 1e-9, "{i}: {x} vs {}", minimum[i]);
        }
        let far = es_at(vec![0.9, 0.1, 0.8]);
        let y = far.proposal(surrogate.model(), clip).expect("a proposal");
        assert!((far.mahalanobis(&y) - clip).abs() < 1e-12);
        let to_minimum = DVector::from_fn(n, |i, _| minimum[i] - far.mean[i]);
        let cos = y.dot(&to_minimum) / (y.norm() * to_minimum.norm());
        assert!((cos - 1.0).abs() < 1e-12, "cos {cos}");
    }

    #[test]
    fn recall_takes_the_mean_back_to_a_far_incumbent_once() {
        let n = 6;
        let sigma = 0.1;
        let mut es = Es::new(vec![0.5; n], sigma, 10, CmaesStrategy::Recall);
        es.p_sigma.fill(0.3);
        es.p_c.fill(0.2);
        let start = es.mean.clone();
        let chi_n = es.chi_n;
        // `C = I`: the metric is the distance in units of σ. A step of
        // `k E‖N(0, I)‖` along the first axis, and the point it reaches.
        let step = |k: f64| {
            let mut y = DVector::zeros(n);
            y[0] = k * chi_n;
            y
        };
        let along = |k: f64| {
            let mut x = start.clone();
            x[0] += k * chi_n * sigma;
            x
        };
        es.offer_incumbent(&step(0.99 * RECALL_RADIUS), 1.0);
        assert!(!es.recall());
        assert_eq!(es.mean, start);
        es.offer_incumbent(&step(1.01 * RECALL_RADIUS), 0.5);
        es.offer_incumbent(&step(0.5), 0.7);
        assert!(es.recall());
        assert_eq!(es.mean, along(1.01 * RECALL_RADIUS));
        assert!(es.p_sigma.iter().chain(es.p_c.iter()).all(|&v| v == 0.0));
        es.mean = start.clone();
        assert!(!es.recall(), "the same incumbent twice");
        let mut other = Es::new(vec![0.5; n], sigma, 10, CmaesStrategy::Orthogonal);
        other.offer_incumbent(&step(5.0), 0.5);
        assert!(other.incumbent.is_none() && !other.recall());
    }

    /// `orthogonal`'s draws: within a block of `n`, mutually orthogonal;
    /// each still `N(0, I)` (its coordinates' mean 0 and variance 1, its
    /// squared length's mean `n`); the other strategies' draws independent
    /// normals, one after another as before.
    #[test]
    fn orthogonal_draws_are_orthogonal_and_still_standard_normal() {
        let (n, lambda) = (5, 12);
        let es = Es::new(vec![0.5; n], 0.2, lambda, CmaesStrategy::Orthogonal);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut sum, mut sq, mut count) = (0.0, 0.0, 0usize);
        for _ in 0..2000 {
            let z = es.draw_z(&mut rng, lambda);
            assert_eq!(z.len(), lambda);
            for (i, a) in z.iter().enumerate() {
                for b in &z[(i / n) * n..i] {
                    // One Gram–Schmidt pass leaves ~1e-11: orthogonal
                    // enough for samples, and what the benchmarks ran.
                    let cos = a.dot(b) / (a.norm() * b.norm());
                    assert!(cos.abs() < 1e-9, "draw {i}: cos {cos}");
                }
                sum += a.sum();
                sq += a.norm_squared();
                count += 1;
            }
        }
        let coords = (count * n) as f64;
        let mean = sum / coords;
        let var = sq / coords - mean * mean;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var - 1.0).abs() < 0.03, "variance {var}");
        let l2 = sq / count as f64;
        assert!((l2 - n as f64).abs() < 0.1, "mean squared length {l2}");

        let active = Es::new(vec![0.5; n], 0.2, lambda, CmaesStrategy::Active);
        let mut a = ChaCha8Rng::seed_from_u64(3);
        let mut b = ChaCha8Rng::seed_from_u64(3);
        let z = active.draw_z(&mut a, lambda);
        for zi in z {
            let want = DVector::from_fn(n, |_, _| b.sample::<f64, _>(StandardNormal));
            assert_eq!(zi, want);
        }
    }

    #[test]
    fn the_tutorial_strategy_has_no_negative_weights_and_table_1s_c_sigma() {
        let es = Es::new(vec![0.5; 15], 1.0 / 6.0, 12, CmaesStrategy::Tutorial);
        assert!(es.neg_weights.is_empty());
        close(
            es.c_sigma,
            (es.mu_eff + 2.0) / (15.0 + es.mu_eff + 5.0),
            "c_sigma",
        );
        close(es.weights.iter().sum(), 1.0, "Σw");
    }

    #[test]
    fn lin_quad_is_pycmas_transform_into_the_unit_box() {
        // The identity inside the margins, the bounds at −0.05 and 1.05.
        for v in [0.05, 0.3, 0.5, 0.95] {
            assert_eq!(lin_quad(v), v);
        }
        assert_eq!(lin_quad(-0.05), 0.0);
        assert_eq!(lin_quad(1.05), 1.0);
        // pycma's doctest points for [1, 2], shifted to [0, 1] (margins 0.05
        // there too): 1.52 → 1.52 is the identity; at the margin's middle
        // the parabola gives (0.05)²/(4·0.05) = 0.0125.
        assert!((lin_quad(0.0) - 0.0125).abs() < 1e-15);
        assert!((lin_quad(1.0) - 0.9875).abs() < 1e-15);
        // C¹ at the joins: value and slope 1 at 0.05 and 0.95.
        let h = 1e-7;
        for x in [0.05, 0.95] {
            let slope = (lin_quad(x + h) - lin_quad(x - h)) / (2.0 * h);
            assert!((slope - 1.0).abs() < 1e-5, "slope at {x}: {slope}");
        }
        // Mirrored beyond the bound, periodic with period 2.2, always in [0, 1].
        for i in 0..2000 {
            let v = -5.0 + i as f64 * 0.00517;
            let y = lin_quad(v);
            assert!((0.0..=1.0).contains(&y), "{v} → {y}");
            assert!((lin_quad(v + 2.2) - y).abs() < 1e-9, "period at {v}");
            assert!(
                (lin_quad(-0.1 - v) - y).abs() < 1e-9,
                "mirror at −0.05, {v}"
            );
        }
        // The inverse is a preimage of every point of the box.
        for i in 0..=1000 {
            let p = i as f64 / 1000.0;
            let back = lin_quad(lin_quad_inverse(p));
            assert!((back - p).abs() < 1e-12, "{p} → {back}");
        }
    }

    #[test]
    fn a_checkpoint_without_a_strategy_resumes_as_the_tutorials() {
        let es = Es::new(vec![0.5; 4], 0.2, 8, CmaesStrategy::Active);
        let mut json = serde_json::to_value(es.checkpoint()).unwrap();
        assert_eq!(json["strategy"], "active");
        json.as_object_mut().unwrap().remove("strategy");
        let old: EsCheckpoint = serde_json::from_value(json).unwrap();
        let resumed = Es::from_checkpoint(&old, 4).unwrap();
        assert_eq!(resumed.strategy, CmaesStrategy::Tutorial);
        assert!(resumed.neg_weights.is_empty());
    }

    #[test]
    fn an_active_snapshot_holds_the_point_its_mean_stands_for() {
        let mut es = Es::new(vec![0.5; 3], 0.2, 6, CmaesStrategy::Active);
        es.mean = DVector::from_vec(vec![-0.02, 0.5, 1.2]);
        let snap = es.snapshot();
        assert_eq!(snap.mean, vec![lin_quad(-0.02), 0.5, lin_quad(1.2)]);
        snap.check(3, "state").unwrap();
        // A warm start from it samples around the same points.
        let warm = Cmaes::resume(&snap, 0.2, 1, CmaesStrategy::Active).unwrap();
        for (a, b) in warm.snapshot().mean.iter().zip(&snap.mean) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
}
