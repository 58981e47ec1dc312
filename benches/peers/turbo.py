"""TuRBO-1 (Eriksson et al. 2019, *Scalable Global Optimization via Local
Bayesian Optimization*, NeurIPS), written for a screen: is Bayesian
optimisation in a trust region a way to lower costs at small budgets,
before quadtune builds it? Run through peers.py (`--methods turbo`,
`turbo-rank`, `turbo-clip`); the findings are in docs/performance.md
("Trust-region Bayesian optimisation"). Its Gaussian process also serves
a second screen, pycma's generations pre-selected by it (`Preselection`,
`--methods pycma-gp`).

What it does, with TuRBO's published settings unless said otherwise:

* The start `x0` is evaluated first, then 19 points of a Latin hypercube in
  the trust region around it (TuRBO draws its first design in the whole box;
  here, as every method of the benchmark starts from the objective's start,
  the region starts there, with side 0.4 where TuRBO's is 0.8).
* A Gaussian process, Matérn-5/2 with one length scale a coordinate and
  noise, fitted to the points since the region last started by maximum
  marginal likelihood (TuRBO's bounds on the hyperparameters; L-BFGS-B, 50
  iterations warm-started from the last fit, where TuRBO takes 50 steps of
  Adam from fresh values). Its mean is 0 after the data are standardised
  (TuRBO learns a constant). The cost is transformed first: its log
  (`turbo`), a Gaussian copula of its ranks (`turbo-rank`), or its log
  capped at the median + 2 (`turbo-clip`): a diverged flight's cost is
  1e10 times a good one's, which a GP on the cost itself cannot fit.
* The trust region is a box around the best point, its sides the length
  scales' shape with geometric mean L. Each step draws min(100 n, 2000)
  candidates (Sobol points in the region, each coordinate moved with
  probability min(20/n, 1), at least one), and Thompson sampling picks 4
  (the batch): the minimisers of 4 joint posterior draws of the latent
  cost (no observation noise) over the candidates.
* L doubles (to at most 1.6) after 3 successes in a row and halves after
  ⌈n/4⌉ failures in a row; below 2^-7 the region starts again, with its
  data dropped, around the best point so far (evaluated again, then a
  new design of 19 around it), where TuRBO starts afresh with a design
  in the whole box.

Everything draws from one numpy generator seeded with the run's seed, and
BLAS runs on one thread (peers.py sets it), so a seed gives one run.
"""

from __future__ import annotations

import math

import numpy as np

SQRT5 = math.sqrt(5.0)
BATCH = 4
N_INIT = 20
L_INIT = 0.4
L_MIN = 0.5**7
L_MAX = 1.6
SUCCESS_TOL = 3
# Candidates a step: TuRBO's min(100 n, 5000), capped lower for the time a
# joint posterior draw over them takes.
MAX_CANDIDATES = 2000
# TuRBO's bounds on the length scales, the signal and the noise variance.
LENGTH_BOUNDS = (0.005, 2.0)
SIGNAL_BOUNDS = (0.05, 20.0)
NOISE_BOUNDS = (5e-4, 0.2)


def matern52(x1, x2, lengths, signal):
    """The kernel matrix, the scaled differences and the scaled distances."""
    diff = (x1[:, None, :] - x2[None, :, :]) / lengths
    r = np.sqrt(np.maximum((diff * diff).sum(-1), 1e-300))
    k = signal * (1 + SQRT5 * r + 5.0 / 3.0 * r * r) * np.exp(-SQRT5 * r)
    return k, diff, r


def neg_log_likelihood(theta, x, y):
    """The GP's negative log marginal likelihood and its gradient in theta
    (log length scales, log signal, log noise)."""
    from scipy.linalg import cho_solve

    n, d = x.shape
    lengths, signal, noise = np.exp(theta[:d]), np.exp(theta[d]), np.exp(theta[d + 1])
    k, diff, r = matern52(x, x, lengths, signal)
    try:
        chol = np.linalg.cholesky(k + (noise + 1e-8) * np.eye(n))
    except np.linalg.LinAlgError:
        return 1e10, np.zeros_like(theta)
    alpha = cho_solve((chol, True), y)
    value = 0.5 * y @ alpha + np.log(np.diag(chol)).sum() + 0.5 * n * math.log(2 * math.pi)
    w = np.outer(alpha, alpha) - cho_solve((chol, True), np.eye(n))
    grad = np.zeros_like(theta)
    # d k / d log l_i = signal · 5/3 (1 + √5 r) e^{−√5 r} · (Δ_i / l_i)²
    base = signal * 5.0 / 3.0 * (1 + SQRT5 * r) * np.exp(-SQRT5 * r)
    for i in range(d):
        grad[i] = -0.5 * (w * (base * diff[:, :, i] ** 2)).sum()
    grad[d] = -0.5 * (w * k).sum()
    grad[d + 1] = -0.5 * np.trace(w) * noise
    return value, grad


def fit(x, y, theta0):
    from scipy.optimize import minimize

    d = x.shape[1]
    bounds = [tuple(map(math.log, LENGTH_BOUNDS))] * d + [
        tuple(map(math.log, SIGNAL_BOUNDS)),
        tuple(map(math.log, NOISE_BOUNDS)),
    ]
    res = minimize(
        neg_log_likelihood, theta0, args=(x, y), jac=True, method="L-BFGS-B",
        bounds=bounds, options={"maxiter": 50},
    )
    return res.x


def initial_theta(d):
    """The hyperparameters a first fit starts from."""
    return np.concatenate([np.full(d, math.log(0.5)), [0.0, math.log(1e-3)]])


def conditioned(x, y, theta, cand):
    """The GP's posterior mean at the candidates, with what a draw needs
    next: the candidates' cross-covariance, the data's Cholesky factor, the
    length scales and the signal."""
    from scipy.linalg import cho_solve

    d = x.shape[1]
    lengths, signal, noise = np.exp(theta[:d]), np.exp(theta[d]), np.exp(theta[d + 1])
    chol = np.linalg.cholesky(matern52(x, x, lengths, signal)[0] + (noise + 1e-8) * np.eye(len(x)))
    k_cx = matern52(cand, x, lengths, signal)[0]
    return k_cx @ cho_solve((chol, True), y), k_cx, chol, lengths, signal


def thompson(x, y, theta, cand, q, rng):
    """q joint posterior draws of the GP over the candidates (columns)."""
    from scipy.linalg import solve_triangular

    mean, k_cx, chol, lengths, signal = conditioned(x, y, theta, cand)
    v = solve_triangular(chol, k_cx.T, lower=True)
    cov = matern52(cand, cand, lengths, signal)[0] - v.T @ v + 1e-6 * np.eye(len(cand))
    for jitter in (1e-6, 1e-5, 1e-4, 1e-3):
        try:
            lc = np.linalg.cholesky(cov + jitter * np.eye(len(cand)))
            break
        except np.linalg.LinAlgError:
            continue
    else:
        raise np.linalg.LinAlgError("the posterior over the candidates is not positive definite")
    return mean[:, None] + lc @ rng.standard_normal((len(cand), q))


def transform(costs, mode):
    from scipy.stats import norm, rankdata

    if mode == "rank":
        return norm.ppf((rankdata(costs) - 0.5) / len(costs))
    logs = np.log(costs)
    if mode == "clip":
        return np.minimum(logs, np.median(logs) + 2.0)
    return logs


def run_turbo(ev, x0, budget, seed, mode="log"):
    """Minimises `ev` over [0, 1]^n from `x0` in `budget` evaluations."""
    from scipy.stats import qmc

    rng = np.random.default_rng(seed)
    x0 = np.asarray(x0, dtype=float)
    d = len(x0)
    xs, ys = [], []

    def evaluate(x):
        ys.append(ev(x))
        xs.append(np.clip(x, 0.0, 1.0))

    def design(centre):
        lo, hi = np.clip(centre - L_INIT / 2, 0, 1), np.clip(centre + L_INIT / 2, 0, 1)
        for p in qmc.LatinHypercube(d=d, seed=rng).random(N_INIT - 1):
            if len(ys) >= budget:
                break
            evaluate(lo + (hi - lo) * p)

    evaluate(x0)
    design(x0)
    length, successes, failures = L_INIT, 0, 0
    failure_tol = math.ceil(max(4.0 / BATCH, d / BATCH))
    theta = initial_theta(d)
    first = 0  # the first evaluation of the current trust region
    while len(ys) < budget:
        x = np.array(xs[first:])
        costs = np.array(ys[first:])
        y = transform(costs, mode)
        y = (y - y.mean()) / (y.std() + 1e-12)
        theta = fit(x, y, theta)
        lengths = np.exp(theta[:d])
        shape = lengths / lengths.mean()
        shape /= np.prod(shape) ** (1.0 / d)
        centre = x[int(np.argmin(costs))]
        lo = np.clip(centre - shape * length / 2, 0, 1)
        hi = np.clip(centre + shape * length / 2, 0, 1)
        count = min(100 * d, MAX_CANDIDATES)
        sobol = qmc.Sobol(d=d, scramble=True, seed=rng)
        moved = lo + (hi - lo) * sobol.random(count)
        mask = rng.random((count, d)) <= min(20.0 / d, 1.0)
        none = np.where(mask.sum(1) == 0)[0]
        mask[none, rng.integers(0, d, len(none))] = True
        cand = np.where(mask, moved, centre)
        q = min(BATCH, budget - len(ys))
        draws = thompson(x, y, theta, cand, q, rng)
        before = costs.min()
        chosen = []
        for j in range(q):
            chosen.append(next(k for k in np.argsort(draws[:, j]) if k not in chosen))
        for k in chosen:
            evaluate(cand[k])
        if min(ys[-q:]) < before - 1e-3 * abs(before):
            successes, failures = successes + 1, 0
        else:
            successes, failures = 0, failures + 1
        if successes == SUCCESS_TOL:
            length, successes = min(2 * length, L_MAX), 0
        elif failures == failure_tol:
            length, failures = length / 2, 0
        if length < L_MIN:
            length, successes, failures = L_INIT, 0, 0
            first = len(ys)
            best = np.array(xs)[int(np.argmin(ys))]
            if len(ys) < budget:
                evaluate(best)
            design(best)


class Preselection:
    """GP pre-selection inside CMA-ES, a second screen (`peers.py --methods
    pycma-gp`): a GP of the last `window` evaluations (the log of the cost,
    fitted as above, warm-started from its last fit) picks, of a larger
    sample of the distribution, the `count` of lowest posterior mean, once
    it has 2n evaluations to fit."""

    def __init__(self, d, window=300):
        self.d, self.window = d, window
        self.xs, self.ys = [], []
        self.theta = initial_theta(d)

    def record(self, x, cost):
        self.xs.append(np.clip(np.asarray(x, dtype=float), 0.0, 1.0))
        self.ys.append(cost)

    def ready(self):
        return len(self.ys) >= 2 * self.d

    def pick(self, cand, count):
        """The indices of the `count` candidates the GP ranks best, best first."""
        x = np.array(self.xs[-self.window:])
        y = transform(np.array(self.ys[-self.window:]), "log")
        y = (y - y.mean()) / (y.std() + 1e-12)
        self.theta = fit(x, y, self.theta)
        cand = np.clip(np.array(cand, dtype=float), 0.0, 1.0)
        mean = conditioned(x, y, self.theta, cand)[0]
        return list(np.argsort(mean)[:count])
