//! The ledger of evaluations and the argmin cost function that feeds it.
//!
//! Every optimiser, ours or argmin's, sees the objective only through
//! [`Evaluator`], so the budget, the box, the NaN policy, the evaluation
//! indices and the best-so-far are enforced in one place rather than per
//! solver.

use super::pareto::{BoxCosts, Costs};
use super::{BoxCost, Partial, Race, Restart, Trial, Until};
use argmin::core::{CostFunction, Error, SendAlias, SyncAlias};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Cost recorded for a failed evaluation (NaN or ±∞) and handed to solvers
/// for candidates refused by the budget or skipped by cancellation.
///
/// Large enough to lose against any sensible cost, yet small enough that the
/// arithmetic solvers do on costs stays finite: Nelder–Mead squares cost
/// differences (`(1e100)^2 = 1e200`), simulated annealing divides them by a
/// temperature and exponentiates (overflow to `+∞` there only makes the
/// acceptance probability 0). `f64::MAX` or `∞` would turn those into `∞`
/// or NaN, and argmin's Nelder–Mead then never terminates or errors out.
pub const FAILED_COST: f64 = 1e100;

/// Maps a raw cost to what solvers and callers see: NaN and ±∞ become
/// [`FAILED_COST`], finite values are clamped to `[-FAILED_COST, FAILED_COST]`.
pub(crate) fn sanitize(cost: f64) -> f64 {
    if cost.is_finite() {
        cost.clamp(-FAILED_COST, FAILED_COST)
    } else {
        FAILED_COST
    }
}

/// Projects a point onto the box. A NaN coordinate (only a solver bug could
/// produce one) goes to the centre 0.5 so the objective never sees it.
pub(crate) fn to_box(x: &[f64]) -> Vec<f64> {
    x.iter()
        .map(|&v| if v.is_nan() { 0.5 } else { v.clamp(0.0, 1.0) })
        .collect()
}

/// What one evaluation yields, as the ledger keeps it: a cost (`f64`) or a
/// vector of costs with a constraint violation ([`Costs`]).
pub(crate) trait Score: Clone + Send + Sync {
    /// Does this strictly beat `other`, for the best so far? Ties keep the
    /// earliest evaluation.
    fn beats(&self, other: &Self) -> bool;
}

impl Score for f64 {
    fn beats(&self, other: &Self) -> bool {
        self < other
    }
}

impl Score for Costs {
    /// Only the least violation: a front has no single best point (the
    /// front itself is computed from the whole sequence).
    fn beats(&self, other: &Self) -> bool {
        self.violation < other.violation
    }
}

#[derive(Debug)]
struct Book<C> {
    /// Evaluations made so far (the next index).
    used: usize,
    /// Evaluations not yet handed to `on_eval`.
    pending: Vec<Trial<C>>,
    /// Best evaluation so far: strictly lower cost wins, so ties keep the
    /// earliest index.
    best: Option<Trial<C>>,
    /// The solver's current run (a restarting CMA-ES), stamped on each
    /// evaluation.
    restart: Restart,
    /// The point of the current generation that is a model's proposal
    /// (in the box): an evaluation of it is stamped as one.
    proposal: Option<Vec<f64>>,
}

impl<C> Default for Book<C> {
    fn default() -> Self {
        Self {
            used: 0,
            restart: Restart::default(),
            proposal: None,
            pending: Vec::new(),
            best: None,
        }
    }
}

/// Counts evaluations against the budget, numbers them, keeps the best one
/// and queues them for the caller's callback.
///
/// All mutation happens on the calling thread (batches are evaluated in
/// parallel but recorded afterwards, in order); the mutex only makes the
/// ledger `Sync` so that the cost function holding it can go through rayon.
#[derive(Debug)]
pub(crate) struct Ledger<C = f64> {
    budget: usize,
    book: Mutex<Book<C>>,
}

impl<C: Score> Ledger<C> {
    pub(crate) fn new(budget: usize) -> Self {
        Self {
            budget,
            book: Mutex::new(Book::default()),
        }
    }

    fn book(&self) -> MutexGuard<'_, Book<C>> {
        // A poisoned lock means a panic elsewhere while it was held; the book
        // itself is always consistent between statements, so keep using it.
        self.book.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(crate) fn budget(&self) -> usize {
        self.budget
    }

    pub(crate) fn used(&self) -> usize {
        self.book().used
    }

    pub(crate) fn remaining(&self) -> usize {
        self.budget.saturating_sub(self.used())
    }

    fn record(&self, x: Vec<f64>, cost: C) {
        let mut book = self.book();
        let eval = Trial {
            index: book.used,
            proposal: book.proposal.as_ref() == Some(&x),
            x,
            cost,
            restart: book.restart,
        };
        book.used += 1;
        if book.best.as_ref().is_none_or(|b| eval.cost.beats(&b.cost)) {
            book.best = Some(eval.clone());
        }
        book.pending.push(eval);
    }

    /// Takes the evaluations not yet reported, in index order.
    pub(crate) fn drain(&self) -> Vec<Trial<C>> {
        std::mem::take(&mut self.book().pending)
    }

    /// Evaluations from now on are of run `restart`.
    pub(crate) fn set_restart(&self, restart: Restart) {
        self.book().restart = restart;
    }

    /// Evaluations of `x` (in the box) from now on are a model's proposal;
    /// `None`: none is.
    pub(crate) fn set_proposal(&self, x: Option<Vec<f64>>) {
        self.book().proposal = x;
    }

    /// The run of the evaluations from now on.
    pub(crate) fn restart(&self) -> Restart {
        self.book().restart
    }

    /// Continues a checkpointed run: `used` evaluations made, the best so
    /// far, the current run.
    pub(crate) fn restore(&self, used: usize, best: Option<Trial<C>>, restart: Restart) {
        let mut book = self.book();
        book.used = used;
        book.best = best;
        book.restart = restart;
    }

    pub(crate) fn best(&self) -> Option<Trial<C>> {
        self.book().best.clone()
    }
}

/// The objective as an argmin `CostFunction` on `Vec<f64>`, through the
/// ledger.
pub(crate) struct Evaluator<'a, O: ?Sized> {
    obj: &'a O,
    ledger: &'a Ledger,
    cancel: &'a AtomicBool,
}

/// One candidate of a raced batch, as far as it has been evaluated.
struct Entry {
    x: Vec<f64>,
    cost: f64,
    /// `None` once the cost is exact.
    rest: Option<Partial>,
}

impl<'a, O: BoxCost + ?Sized> Evaluator<'a, O> {
    pub(crate) fn new(obj: &'a O, ledger: &'a Ledger, cancel: &'a AtomicBool) -> Self {
        Self {
            obj,
            ledger,
            cancel,
        }
    }

    /// Evaluates one point now, unless the budget is spent. Not subject to
    /// cancellation, so that `x0` is always evaluated.
    pub(crate) fn eval_one(&self, x: &[f64]) -> f64 {
        if self.ledger.remaining() == 0 {
            return FAILED_COST;
        }
        let x = to_box(x);
        let cost = sanitize(self.obj.cost(&x));
        self.ledger.record(x, cost);
        cost
    }

    /// Evaluates a batch exactly; see [`Self::eval_race`].
    pub(crate) fn eval_batch<P>(&self, params: &[P]) -> Vec<f64>
    where
        P: std::borrow::Borrow<Vec<f64>> + Sync,
    {
        self.eval_race(params, &Race::Exact)
    }

    /// Evaluates a batch in parallel (in the current rayon pool), each
    /// candidate only as far as `race` needs, and records the results in
    /// input order. Only the first `remaining` candidates are evaluated;
    /// candidates not started when `cancel` is set are skipped. Refused and
    /// skipped candidates get [`FAILED_COST`] and are not recorded.
    ///
    /// Racing: with `Beat`, a candidate stops once its lower bound exceeds
    /// its bound. With `KeepBest(k)`, every candidate first flies its first
    /// stage only (a probe), and is then resumed until it loses against `k`
    /// exact costs of this batch: while fewer than `k` costs are exact, the
    /// stopped ones with the lowest bounds are finished; then the rest race
    /// against this batch's k-th best exact cost. So the `k` best costs are
    /// exact and every reported lower bound exceeds them. (Racing against
    /// the previous batch's k-th best instead finished every candidate that
    /// beat it, about a third more than `k` on `robust`.) Each round is a
    /// pure function of the previous one, so the result does not depend on
    /// the thread count.
    pub(crate) fn eval_race<P>(&self, params: &[P], race: &Race) -> Vec<f64>
    where
        P: std::borrow::Borrow<Vec<f64>> + Sync,
    {
        let allowed = params.len().min(self.ledger.remaining());
        self.obj.new_batch();
        let first = |i: usize| match race {
            Race::Exact => Until::Above(f64::INFINITY),
            Race::KeepBest(_) => Until::FirstStage,
            Race::Beat(bounds) => Until::Above(bounds.get(i).copied().unwrap_or(f64::INFINITY)),
        };
        let xs: Vec<Vec<f64>> = params[..allowed]
            .iter()
            .map(|p| to_box(p.borrow()))
            .collect();
        let items = xs
            .iter()
            .enumerate()
            .map(|(i, x)| (x.as_slice(), first(i), None))
            .collect();
        let staged = self.obj.cost_until_many(items, self.cancel);
        let mut entries: Vec<Option<Entry>> = xs
            .into_iter()
            .zip(staged)
            .map(|(x, staged)| {
                let staged = staged?;
                Some(Entry {
                    x,
                    cost: sanitize(staged.cost),
                    rest: staged.rest,
                })
            })
            .collect();
        if let Race::KeepBest(k) = *race {
            self.settle(&mut entries, k.max(1));
        }
        let mut costs = Vec::with_capacity(params.len());
        for e in entries {
            match e {
                Some(Entry { x, cost, .. }) => {
                    self.ledger.record(x, cost);
                    costs.push(cost);
                }
                None => costs.push(super::FAILED_COST),
            }
        }
        costs.resize(params.len(), FAILED_COST);
        costs
    }

    /// Resumes stopped candidates until each loses against `k` exact costs.
    fn settle(&self, entries: &mut [Option<Entry>], k: usize) {
        loop {
            let mut exact: Vec<f64> = entries
                .iter()
                .flatten()
                .filter(|e| e.rest.is_none())
                .map(|e| e.cost)
                .collect();
            exact.sort_by(f64::total_cmp);
            let kth = exact.get(k - 1).copied().unwrap_or(f64::INFINITY);
            // `cost` is a lower bound: the candidate loses once `k` exact
            // costs lie strictly below it (ties could sort it in front).
            let open: Vec<usize> = entries
                .iter()
                .enumerate()
                .filter_map(|(i, e)| {
                    let e = e.as_ref()?;
                    let beaten = exact.partition_point(|&c| c < e.cost);
                    (e.rest.is_some() && beaten < k).then_some(i)
                })
                .collect();
            if open.is_empty() || self.cancel.load(Ordering::Relaxed) {
                return;
            }
            // Fewer than `k` exact costs: finish the most promising stopped
            // candidates (lowest lower bounds; ties by position) first, and
            // race the others against them afterwards.
            let (open, bound) = if exact.len() < k {
                let mut open = open;
                open.sort_by(|&a, &b| {
                    let cost = |i: usize| entries[i].as_ref().map_or(f64::INFINITY, |e| e.cost);
                    cost(a).total_cmp(&cost(b)).then(a.cmp(&b))
                });
                open.truncate(k - exact.len());
                (open, f64::INFINITY)
            } else {
                (open, kth)
            };
            let mut work: Vec<(usize, Vec<f64>, Option<Partial>)> = open
                .into_iter()
                .filter_map(|i| {
                    let e = entries[i].as_mut()?;
                    Some((i, e.x.clone(), Some(e.rest.take()?)))
                })
                .collect();
            // Not cancelled half-way: a resumed evaluation must finish (its
            // state was handed over); `cancel` is checked each round above.
            let never = AtomicBool::new(false);
            let items = work
                .iter_mut()
                .map(|(_, x, rest)| {
                    let rest = rest.take().expect("each stopped entry's state, once");
                    (x.as_slice(), Until::Above(bound), Some(rest))
                })
                .collect();
            let done = self.obj.cost_until_many(items, &never);
            for ((i, _, _), staged) in work.iter().zip(done) {
                let (i, staged) = (*i, staged.expect("never cancelled"));
                if let Some(e) = entries[i].as_mut() {
                    e.cost = sanitize(staged.cost);
                    e.rest = staged.rest;
                }
            }
        }
    }
}

impl<O: BoxCost + ?Sized> CostFunction for Evaluator<'_, O> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, param: &Vec<f64>) -> Result<f64, Error> {
        Ok(self.eval_one(param))
    }

    /// Overrides argmin's default (an unordered-in-time `par_iter` over
    /// `cost`) so that the batch is numbered and recorded in input order and
    /// truncated to the budget.
    fn bulk_cost<P>(&self, params: &[P]) -> Result<Vec<f64>, Error>
    where
        P: std::borrow::Borrow<Vec<f64>> + SyncAlias,
        f64: SendAlias,
        Self: SyncAlias,
    {
        Ok(self.eval_batch(params))
    }
}

impl<O: BoxCost + ?Sized> super::RacingCost for Evaluator<'_, O> {
    fn restarted(&self, restart: Restart) {
        self.ledger.set_restart(restart);
    }

    fn proposing(&self, x: Option<&[f64]>) {
        self.ledger.set_proposal(x.map(to_box));
    }

    fn remaining(&self) -> Option<usize> {
        Some(self.ledger.remaining())
    }

    fn race_cost(&self, xs: &[Vec<f64>], race: &Race) -> Result<Vec<f64>, Error> {
        Ok(self.eval_race(xs, race))
    }
}

/// Evaluates a batch of a multi-objective problem in parallel (in the
/// current rayon pool) and records the results in input order. Only
/// the first `remaining` candidates are evaluated; candidates not started
/// when `cancel` is set are skipped. Refused and skipped candidates get
/// `refused` and are not recorded.
fn batch<C: Score, P>(
    ledger: &Ledger<C>,
    cancel: &AtomicBool,
    params: &[P],
    refused: C,
    eval: impl Fn(&[f64]) -> C + Sync,
) -> Vec<C>
where
    P: std::borrow::Borrow<Vec<f64>> + Sync,
{
    let allowed = params.len().min(ledger.remaining());
    let results: Vec<Option<(Vec<f64>, C)>> = params[..allowed]
        .par_iter()
        .map(|p| {
            if cancel.load(Ordering::Relaxed) {
                return None;
            }
            let x = to_box(p.borrow());
            let cost = eval(&x);
            Some((x, cost))
        })
        .collect();
    let mut costs = Vec::with_capacity(params.len());
    for r in results {
        match r {
            Some((x, cost)) => {
                ledger.record(x, cost.clone());
                costs.push(cost);
            }
            None => costs.push(refused.clone()),
        }
    }
    costs.resize(params.len(), refused);
    costs
}

/// Sanitises a multi-objective evaluation like [`sanitize`] does a cost: a
/// non-finite objective becomes [`FAILED_COST`]; a violation is at least 0,
/// and NaN is [`FAILED_COST`].
pub(crate) fn sanitize_costs(c: Costs) -> Costs {
    Costs {
        values: c.values.into_iter().map(sanitize).collect(),
        violation: if c.violation.is_nan() {
            FAILED_COST
        } else {
            sanitize(c.violation).max(0.0)
        },
    }
}

/// A multi-objective problem as an argmin `CostFunction` on `Vec<f64>`
/// with output [`Costs`], through the same ledger and batch mechanism.
pub(crate) struct MultiEvaluator<'a, O: ?Sized> {
    obj: &'a O,
    ledger: &'a Ledger<Costs>,
    cancel: &'a AtomicBool,
}

impl<'a, O: BoxCosts + ?Sized> MultiEvaluator<'a, O> {
    pub(crate) fn new(obj: &'a O, ledger: &'a Ledger<Costs>, cancel: &'a AtomicBool) -> Self {
        Self {
            obj,
            ledger,
            cancel,
        }
    }

    /// What a refused or skipped candidate is told: worst in everything.
    fn refused(&self) -> Costs {
        Costs {
            values: vec![FAILED_COST; self.obj.objectives()],
            violation: FAILED_COST,
        }
    }

    pub(crate) fn eval_batch<P>(&self, params: &[P]) -> Vec<Costs>
    where
        P: std::borrow::Borrow<Vec<f64>> + Sync,
    {
        batch(self.ledger, self.cancel, params, self.refused(), |x| {
            sanitize_costs(self.obj.costs(x))
        })
    }
}

impl<O: BoxCosts + ?Sized> CostFunction for MultiEvaluator<'_, O> {
    type Param = Vec<f64>;
    type Output = Costs;

    /// One point now, unless the budget is spent; not subject to
    /// cancellation, so that `x0` is always evaluated.
    fn cost(&self, param: &Vec<f64>) -> Result<Costs, Error> {
        if self.ledger.remaining() == 0 {
            return Ok(self.refused());
        }
        let x = to_box(param);
        let costs = sanitize_costs(self.obj.costs(&x));
        self.ledger.record(x, costs.clone());
        Ok(costs)
    }

    fn bulk_cost<P>(&self, params: &[P]) -> Result<Vec<Costs>, Error>
    where
        P: std::borrow::Borrow<Vec<f64>> + SyncAlias,
        Costs: SendAlias,
        Self: SyncAlias,
    {
        Ok(self.eval_batch(params))
    }
}
