//! Runs any argmin solver under our budget, cancel flag and callback.
//!
//! argmin's `Executor` runs the solver; [`Guarded`] wraps the solver so that
//! (a) after `init` and after every `next_iter`, on the calling thread, the
//! evaluations the ledger recorded are handed to `on_eval` in index order,
//! and (b) before every iteration the cancel flag and the budget are checked
//! and turned into an argmin termination. A wrapping solver is needed because
//! the `Executor` has no hook for either: its observers must be `'static`
//! (our callback is a borrowed `FnMut`), and its interrupt flag is internal
//! (set only by its optional `ctrlc` handler).

use super::checkpoint::{Checkpoint, Observer, SolverState, StateCheckpoint, bad};
use super::cmaes::{Cmaes, CmaesState};
use super::de::{DeState, DifferentialEvolution};
use super::ledger::{Evaluator, Ledger, MultiEvaluator, Score};
use super::pareto::{BoxCosts, Costs, Emoa, EmoaState, MultiOutcome, Survival, Variation};
use super::random::{RandomSearch, RandomState};
use super::{
    BoxCost, OptimError, OptimizerKind, Outcome, Restarts, Settings, Stop, Trial, wrapped,
};
use argmin::core::{
    Error, Executor, IterState, KV, PopulationState, Problem, Solver, State, TerminationReason,
    TerminationStatus,
};
use std::sync::atomic::{AtomicBool, Ordering};

/// Text of the argmin termination that [`Guarded`] raises when the budget is
/// spent (argmin has no reason of its own for it).
const BUDGET_TEXT: &str = "evaluation budget exhausted";

/// Takes a checkpoint of a solver and its argmin state after `u64`
/// generations.
type Snap<'g, S, I> = Box<dyn Fn(&S, &I, u64) -> Checkpoint + 'g>;

/// How a run of a solver that can resume exactly is checkpointed.
struct Resumption<'g, S, I> {
    snap: Snap<'g, S, I>,
    /// The checkpoint's generation count, when the run continues from one.
    from: Option<u64>,
}

/// A solver with the budget and cancel checks and the callback around it.
struct Guarded<'g, S, I, C = f64> {
    inner: S,
    ledger: &'g Ledger<C>,
    cancel: &'g AtomicBool,
    observer: &'g mut dyn Observer<C>,
    iterations: u64,
    stop: Option<Stop>,
    snap: Option<Snap<'g, S, I>>,
    /// Continuing from a checkpoint: `init` already ran before it.
    resumed: bool,
    /// The generation count of the last checkpoint given to the observer.
    saved: Option<u64>,
}

impl<S, I, C: Score> Guarded<'_, S, I, C> {
    fn flush(&mut self) {
        for e in self.ledger.drain() {
            self.observer.evaluated(&e);
        }
    }
}

impl<O, I, S, C> Solver<O, I> for Guarded<'_, S, I, C>
where
    S: Solver<O, I>,
    I: State,
    C: Score,
{
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn init(&mut self, problem: &mut Problem<O>, state: I) -> Result<(I, Option<KV>), Error> {
        if self.resumed {
            // The state is the checkpoint's; argmin calls `init` whenever
            // the iteration count is 0, as after the first evaluations.
            return Ok((state, None));
        }
        let result = self.inner.init(problem, state);
        // Report what was evaluated even if the solver then failed.
        self.flush();
        result
    }

    fn next_iter(&mut self, problem: &mut Problem<O>, state: I) -> Result<(I, Option<KV>), Error> {
        let result = self.inner.next_iter(problem, state);
        self.iterations += 1;
        self.flush();
        result
    }

    fn terminate(&mut self, state: &I) -> TerminationStatus {
        // Every generation (and `init`) is followed by this call with the
        // state argmin updated: the moment a checkpoint is whole. Not when
        // the budget is spent: the run ends here. Nor once cancel is set: the
        // generation's candidates not yet flown then got `FAILED_COST`, the
        // solver was updated with those, and a run resumed from that state
        // would differ from one never interrupted.
        if let Some(snap) = &self.snap
            && self.saved != Some(self.iterations)
            && self.ledger.remaining() > 0
            && !self.cancel.load(Ordering::SeqCst)
        {
            self.saved = Some(self.iterations);
            let checkpoint = snap(&self.inner, state, self.iterations);
            self.observer.generation(&checkpoint);
        }
        // Budget first: a run that spent its whole budget is complete even if
        // cancel was set meanwhile.
        if self.ledger.remaining() == 0 {
            self.stop = Some(Stop::BudgetExhausted);
            return TerminationStatus::Terminated(TerminationReason::SolverExit(
                BUDGET_TEXT.into(),
            ));
        }
        if self.cancel.load(Ordering::SeqCst) {
            self.stop = Some(Stop::Cancelled);
            return TerminationStatus::Terminated(TerminationReason::Interrupt);
        }
        // Backstop: every iteration of every solver here asks for at least one
        // evaluation, so more iterations than the budget cannot happen; if a
        // solver ever stalled without evaluating, stop rather than spin.
        if self.iterations > self.ledger.budget() as u64 {
            self.stop = Some(Stop::BudgetExhausted);
            return TerminationStatus::Terminated(TerminationReason::MaxItersReached);
        }
        self.inner.terminate(state)
    }
}

/// Maps argmin's reason to ours, for terminations `Guarded` did not raise.
fn map_reason(reason: Option<&TerminationReason>) -> Stop {
    match reason {
        Some(TerminationReason::SolverConverged | TerminationReason::TargetCostReached) => {
            Stop::Converged
        }
        Some(TerminationReason::MaxItersReached) => Stop::BudgetExhausted,
        Some(TerminationReason::Interrupt) => Stop::Cancelled,
        Some(TerminationReason::SolverExit(text)) if text == BUDGET_TEXT => Stop::BudgetExhausted,
        Some(other) => Stop::Other(other.text().to_owned()),
        None => Stop::Other("not terminated".to_owned()),
    }
}

fn solver_error(kind: OptimizerKind) -> impl Fn(Error) -> OptimError {
    move |e| OptimError::Solver {
        solver: kind.name(),
        source: e.into(),
    }
}

/// What watches a run: the ledger, the cancel flag, the observer.
struct Watch<'g, C> {
    ledger: &'g Ledger<C>,
    cancel: &'g AtomicBool,
    observer: &'g mut dyn Observer<C>,
}

/// Runs `solver` on `problem` from `state` in argmin's `Executor`; returns
/// why it stopped and the solver as it ended.
fn execute<P, S, I, C: Score>(
    kind: OptimizerKind,
    problem: P,
    solver: S,
    state: I,
    watch: Watch<'_, C>,
    resumption: Option<Resumption<'_, S, I>>,
) -> Result<(Stop, S), OptimError>
where
    S: Solver<P, I>,
    I: State,
{
    let Watch {
        ledger,
        cancel,
        observer,
    } = watch;
    let from = resumption.as_ref().and_then(|r| r.from);
    let guarded = Guarded {
        inner: solver,
        ledger,
        cancel,
        observer,
        iterations: from.unwrap_or(0),
        stop: None,
        snap: resumption.map(|r| r.snap),
        resumed: from.is_some(),
        saved: from,
    };
    let result = Executor::new(problem, guarded)
        .configure(|_| state)
        .ctrlc(false)
        .timer(false)
        .run()
        .map_err(solver_error(kind))?;
    let stop = result
        .solver
        .stop
        .clone()
        .unwrap_or_else(|| map_reason(result.state.get_termination_reason()));
    Ok((stop, result.solver.inner))
}

/// A checkpoint's solver state, or the error that it is another solver's.
fn expect<T>(found: Option<T>, kind: OptimizerKind) -> Result<T, OptimError> {
    found.ok_or_else(|| bad(format!("it is not the state of {kind}")))
}

/// Dispatches on the kind; `settings` is already validated, and so is the
/// `resume` checkpoint's kind and dimension.
pub(crate) fn run<O: BoxCost + ?Sized>(
    obj: &O,
    settings: &Settings,
    observer: &mut dyn Observer,
    cancel: &AtomicBool,
    resume: Option<&Checkpoint>,
) -> Result<Outcome, OptimError> {
    let ledger = Ledger::new(settings.budget);
    let eval = Evaluator::new(obj, &ledger, cancel);
    let x0 = settings.x0.clone();
    let (kind, seed, budget) = (settings.kind, settings.seed, settings.budget);
    let n = x0.len();
    if let Some(c) = resume {
        ledger.restore(c.evaluations, c.best.clone(), c.restart);
    }
    let start = |fresh: PopState| resume.map_or(fresh, |c| c.state.state());
    let solver_state = resume.map(|c| &c.solver);
    let mut cmaes = None;
    let stop = match kind {
        OptimizerKind::Cmaes
        | OptimizerKind::IpopCmaes
        | OptimizerKind::BipopCmaes
        | OptimizerKind::CmaesNoRestart
        | OptimizerKind::LqCmaes => {
            let sigma0 = settings.sigma0.unwrap_or(Cmaes::DEFAULT_SIGMA0);
            let strategy = settings.strategy.unwrap_or(Cmaes::DEFAULT_STRATEGY);
            let solver = match (solver_state, &settings.warm) {
                (Some(c), _) => {
                    let c = expect(
                        match c {
                            SolverState::Cmaes(c) => Some(c),
                            _ => None,
                        },
                        kind,
                    )?;
                    Cmaes::from_checkpoint(c, n)?
                }
                (None, Some(w)) => Cmaes::resume(w, sigma0, seed, strategy)?
                    .with_restarts(kind.restarts().unwrap_or(Restarts::None)),
                (None, None) => Cmaes::new(x0.clone(), sigma0, seed)?
                    .with_strategy(strategy)
                    .with_restarts(kind.restarts().unwrap_or(Restarts::None)),
            };
            // A checkpoint of lq-cmaes brings its surrogate with it; a fresh
            // or warm start begins with an empty archive.
            let solver = match (kind.surrogate(), solver_state) {
                (true, None) => solver.with_surrogate(),
                (true, Some(_)) if solver.surrogate().is_none() => {
                    return Err(bad(
                        "an lq-cmaes checkpoint must hold its surrogate's archive".into(),
                    ));
                }
                _ => solver,
            };
            execute(
                kind,
                eval,
                solver,
                start(CmaesState::new().individual(x0)),
                Watch {
                    ledger: &ledger,
                    cancel,
                    observer,
                },
                resumption(kind, n, &ledger, resume, |s: &Cmaes| {
                    SolverState::Cmaes(Box::new(s.checkpoint()))
                }),
            )
            .map(|(stop, solver)| {
                cmaes = Some(solver.snapshot());
                (stop, ())
            })
        }
        OptimizerKind::De => {
            let size = DifferentialEvolution::default_pop_size(x0.len(), budget);
            let mut solver = DifferentialEvolution::new(x0, size, seed)?;
            if let Some(c) = solver_state {
                let c = expect(
                    match c {
                        SolverState::De(c) => Some(c),
                        _ => None,
                    },
                    kind,
                )?;
                solver = solver.restore(c)?;
            }
            execute(
                kind,
                eval,
                solver,
                start(DeState::new()),
                Watch {
                    ledger: &ledger,
                    cancel,
                    observer,
                },
                resumption(kind, n, &ledger, resume, |s: &DifferentialEvolution| {
                    SolverState::De(s.checkpoint())
                }),
            )
            .map(drop_solver)
        }
        OptimizerKind::Random => {
            let mut solver = RandomSearch::new(x0, RandomSearch::DEFAULT_BATCH, seed)?;
            if let Some(c) = solver_state {
                let rng = expect(
                    match c {
                        SolverState::Random { rng } => Some(rng),
                        _ => None,
                    },
                    kind,
                )?;
                solver = solver.restore(rng)?;
            }
            execute(
                kind,
                eval,
                solver,
                start(RandomState::new()),
                Watch {
                    ledger: &ledger,
                    cancel,
                    observer,
                },
                resumption(kind, n, &ledger, resume, |s: &RandomSearch| {
                    SolverState::Random { rng: s.rng_state() }
                }),
            )
            .map(drop_solver)
        }
        OptimizerKind::NelderMead => {
            let solver = wrapped::nelder_mead(&x0);
            let state: IterState<Vec<f64>, (), (), (), (), f64> = IterState::new();
            execute(
                kind,
                eval,
                solver,
                state,
                Watch {
                    ledger: &ledger,
                    cancel,
                    observer,
                },
                None,
            )
            .map(drop_solver)
        }
        OptimizerKind::Pso => {
            let (solver, swarm) = wrapped::particle_swarm(&eval, &x0, budget, seed);
            let state = PopulationState::new().population(swarm);
            execute(
                kind,
                eval,
                solver,
                state,
                Watch {
                    ledger: &ledger,
                    cancel,
                    observer,
                },
                None,
            )
            .map(drop_solver)
        }
        OptimizerKind::Nsga2 | OptimizerKind::SmsEmoa => {
            // One objective as a front of one: the ledger above stays
            // empty, and the best is the least cost the run reported.
            return run_single_as_multi(obj, settings, observer, cancel);
        }
        OptimizerKind::Sa => {
            let c0 = eval.eval_one(&x0);
            let (problem, solver) = wrapped::simulated_annealing(eval, c0, budget, seed)?;
            let state: IterState<Vec<f64>, (), (), (), (), f64> =
                IterState::new().param(x0).cost(c0);
            execute(
                kind,
                problem,
                solver,
                state,
                Watch {
                    ledger: &ledger,
                    cancel,
                    observer,
                },
                None,
            )
            .map(drop_solver)
        }
    };
    // Whatever happened, report every evaluation that was made.
    for e in ledger.drain() {
        observer.evaluated(&e);
    }
    let (stop, ()) = stop?;
    let best = ledger.best().ok_or(OptimError::NoEvaluation)?;
    Ok(Outcome {
        best_x: best.x,
        best_cost: best.cost,
        best_index: best.index,
        evaluations: ledger.used(),
        stop,
        cmaes,
    })
}

/// The state CMA-ES, DE and random search run on.
type PopState = PopulationState<Vec<f64>, f64>;

/// How a population solver's run is checkpointed: its own state by
/// `solver`, argmin's and the ledger's alike for all.
fn resumption<'a, S: 'a>(
    kind: OptimizerKind,
    n: usize,
    ledger: &'a Ledger,
    resume: Option<&Checkpoint>,
    solver: fn(&S) -> SolverState,
) -> Option<Resumption<'a, S, PopState>> {
    Some(Resumption {
        snap: Box::new(move |s, st, iterations| Checkpoint {
            kind,
            dim: n,
            evaluations: ledger.used(),
            iterations,
            solver: solver(s),
            state: StateCheckpoint::of(st),
            best: ledger.best(),
            restart: ledger.restart(),
        }),
        from: resume.map(|c| c.iterations),
    })
}

fn drop_solver<S>((stop, _): (Stop, S)) -> (Stop, ()) {
    (stop, ())
}

/// The evolutionary solver of a kind that has one.
fn emoa(kind: OptimizerKind, x0: Vec<f64>, budget: usize, seed: u64) -> Result<Emoa, OptimError> {
    let (variation, survival) = match kind {
        OptimizerKind::SmsEmoa => (Variation::Genetic, Survival::Hypervolume),
        OptimizerKind::Random => (Variation::Uniform, Survival::Crowding),
        _ => (Variation::Genetic, Survival::Crowding),
    };
    let size = Emoa::default_size(budget);
    let solver = Emoa::new(x0, size, variation, survival, seed)?;
    // Edge searches for NSGA-II only: SMS-EMOA stays as published, since it
    // was not measured with them.
    Ok(match kind {
        OptimizerKind::Nsga2 => solver.with_edges(Emoa::default_edges(size)),
        _ => solver,
    })
}

/// Runs a multi-objective solver; `settings` is already validated.
pub(crate) fn run_multi<O: BoxCosts + ?Sized>(
    obj: &O,
    settings: &Settings,
    on_eval: &mut dyn FnMut(&Trial<Costs>),
    cancel: &AtomicBool,
) -> Result<MultiOutcome, OptimError> {
    let ledger: Ledger<Costs> = Ledger::new(settings.budget);
    let eval = MultiEvaluator::new(obj, &ledger, cancel);
    let solver = emoa(
        settings.kind,
        settings.x0.clone(),
        settings.budget,
        settings.seed,
    )?
    .with_spacing(obj.spacing());
    let mut all: Vec<Costs> = Vec::new();
    let mut record = |t: &Trial<Costs>| {
        all.push(t.cost.clone());
        on_eval(t);
    };
    let stop = execute(
        settings.kind,
        eval,
        solver,
        EmoaState::new(),
        Watch {
            ledger: &ledger,
            cancel,
            observer: &mut record,
        },
        None,
    );
    for e in ledger.drain() {
        record(&e);
    }
    let (stop, _) = stop?;
    Ok(MultiOutcome {
        front: super::pareto::front::non_dominated(&all),
        evaluations: ledger.used(),
        stop,
    })
}

/// A single cost as a problem of one objective, always feasible.
struct OneObjective<'a, O: ?Sized>(&'a O);

impl<O: BoxCost + ?Sized> BoxCosts for OneObjective<'_, O> {
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn objectives(&self) -> usize {
        1
    }
    fn costs(&self, x: &[f64]) -> Costs {
        Costs {
            values: vec![self.0.cost(x)],
            violation: 0.0,
        }
    }
}

fn run_single_as_multi<O: BoxCost + ?Sized>(
    obj: &O,
    settings: &Settings,
    on_eval: &mut dyn Observer,
    cancel: &AtomicBool,
) -> Result<Outcome, OptimError> {
    let mut best: Option<Trial> = None;
    let mut forward = |t: &Trial<Costs>| {
        let t = Trial {
            index: t.index,
            x: t.x.clone(),
            cost: t.cost.values[0],
            restart: t.restart,
            proposal: t.proposal,
        };
        if best.as_ref().is_none_or(|b| t.cost < b.cost) {
            best = Some(t.clone());
        }
        on_eval.evaluated(&t);
    };
    let multi = run_multi(&OneObjective(obj), settings, &mut forward, cancel)?;
    let best = best.ok_or(OptimError::NoEvaluation)?;
    Ok(Outcome {
        best_x: best.x,
        best_cost: best.cost,
        best_index: best.index,
        evaluations: multi.evaluations,
        stop: multi.stop,
        cmaes: None,
    })
}
