//! The tuning engine as a library: `quadtune::tune::tune` in rayon pools of
//! one and two threads, its progress callback, cancellation from that
//! callback, and the agreement of its outcome with its history.
//!
//! Small objective (two 2-s scenarios, three searched gains, detuned start),
//! explicit seeds.

use std::sync::atomic::{AtomicBool, Ordering};

use quadtune::optim::{CmaesStrategy, OptimizerKind, Stop};
use quadtune::tune::{Objective, TuneOptions, TuneOutcome, TuneProgress, tune};

fn objective(early_stop: bool) -> Objective {
    let text = format!(
        r#"{{
        "name": "engine",
        "scenarios": [
            {{"name": "nominal", "duration": 2}},
            {{"name": "gusty", "duration": 2}},
            {{"name": "mass", "duration": 2}}
        ],
        "space": [
            {{"path": "fpid.kp", "axes": ["x", "y"], "low": 0.5, "high": 50, "scale": "log"}},
            {{"path": "attitude.eps", "axes": ["theta"], "low": 0.001, "high": 0.5, "scale": "linear"}}
        ],
        "start": {{"fpid": {{"kp": [0.7, 0.7, 10]}}}},
        "early_stop": {early_stop}
    }}"#
    );
    Objective::from_json(&text).expect("valid objective")
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("rayon pool")
        .install(f)
}

/// The history as bits, so that NaN parts compare equal.
fn history_bits(o: &TuneOutcome) -> Vec<(usize, u64, Vec<u64>, Vec<u64>)> {
    o.history
        .iter()
        .map(|r| {
            (
                r.index,
                r.cost.to_bits(),
                r.parts.iter().map(|v| v.to_bits()).collect(),
                r.values.iter().map(|v| v.to_bits()).collect(),
            )
        })
        .collect()
}

/// Runs with a progress callback that sets `cancel` once `cancel_at`
/// evaluations are reported; returns the outcome and the progress seen.
fn run(
    objective: &Objective,
    opts: &TuneOptions,
    cancel_at: Option<usize>,
) -> (TuneOutcome, Vec<TuneProgress>) {
    let cancel = AtomicBool::new(false);
    let mut seen = Vec::new();
    let outcome = tune(
        objective,
        opts,
        &mut |p| {
            seen.push(*p);
            if cancel_at.is_some_and(|n| p.evaluations >= n) {
                cancel.store(true, Ordering::SeqCst);
            }
        },
        &cancel,
    )
    .expect("tune runs");
    (outcome, seen)
}

#[test]
fn outcome_agrees_with_history_progress_and_full_evaluations() {
    let obj = objective(false);
    let budget = 30;
    let mut fallbacks = 0;
    for kind in OptimizerKind::ALL {
        let (o, seen) = run(&obj, &TuneOptions::new(kind, budget, 2), None);
        let n = o.evaluations;
        assert!(n >= 2 && n <= budget, "{kind}: {n} evaluations");
        assert_eq!(o.history.len(), n, "{kind}");
        assert_eq!(seen.len(), n, "{kind}: one progress report per evaluation");
        let mut best = f64::INFINITY;
        for (i, (row, p)) in o.history.iter().zip(&seen).enumerate() {
            assert_eq!(row.index, i, "{kind}");
            assert_eq!(p.evaluations, i + 1, "{kind}");
            assert_eq!(p.budget, budget, "{kind}");
            best = best.min(row.cost);
            assert_eq!(p.best_cost, best, "{kind}: progress best at {i}");
            assert_eq!(row.parts.len(), 3, "{kind}");
            assert_eq!(row.values.len(), obj.space.len(), "{kind}");
            for (v, d) in row.values.iter().zip(&obj.space.dims) {
                assert!(
                    d.low <= *v && *v <= d.high,
                    "{kind}: row {i} value {v} outside its bounds"
                );
            }
        }
        assert_eq!(o.optimiser_best_cost(), best, "{kind}: best vs history");
        let v = &o.validation;
        if v.passed && !v.rejected.is_empty() {
            // An earlier incumbent offered: its row's cost, and every better
            // incumbent that came after it rejected.
            fallbacks += 1;
            let row = o
                .history
                .iter()
                .find(|r| r.cost == o.best_cost)
                .expect("the offered cost is a row's");
            let mut later: Vec<usize> = Vec::new();
            let mut lowest = f64::INFINITY;
            for r in &o.history {
                if r.cost < lowest {
                    lowest = r.cost;
                    if r.index > row.index {
                        later.push(r.index);
                    }
                }
            }
            later.reverse();
            let rejected: Vec<usize> = v.rejected.iter().map(|r| r.evaluation).collect();
            assert_eq!(rejected, later, "{kind}: rejected incumbents");
        } else {
            assert_eq!(o.best_cost, best, "{kind}: best_cost vs history");
        }
        assert_eq!(
            o.best,
            obj.evaluate(&o.best_gains, None),
            "{kind}: best evaluation"
        );
        assert_eq!(
            o.baseline,
            obj.evaluate(&obj.start, None),
            "{kind}: baseline evaluation"
        );
        assert_eq!(o.baseline_cost, o.baseline.cost, "{kind}");
        assert!(
            o.best_cost < o.baseline_cost,
            "{kind}: no improvement in {n} evaluations"
        );
        assert_eq!(o.options, TuneOptions::new(kind, budget, 2));
    }
    // The stress set rejects some of these 30-evaluation runs' best gains
    // and passes an earlier incumbent, so the fallback is exercised here.
    assert!(fallbacks > 0, "no run offered an earlier incumbent");
}

#[test]
fn cancel_from_progress_stops_at_the_same_evaluation_with_one_or_two_threads() {
    let obj = objective(false);
    let budget = 500;
    let at = 15;
    for kind in OptimizerKind::ALL {
        let opts = TuneOptions::new(kind, budget, 8);
        let (one, _) = in_pool(1, || run(&obj, &opts, Some(at)));
        let (two, _) = in_pool(2, || run(&obj, &opts, Some(at)));
        assert_eq!(one.stop, Stop::Cancelled, "{kind}");
        // NSGA-II and SMS-EMOA evaluate generations of 100 (the first
        // one is x0, then 99 at once), so they stop after that generation.
        let generation = match kind {
            OptimizerKind::Nsga2 | OptimizerKind::SmsEmoa => 100,
            _ => 20,
        };
        assert!(
            one.evaluations >= at && one.evaluations < at + generation,
            "{kind}: cancelled at {at} but made {} evaluations",
            one.evaluations
        );
        assert_eq!(
            one.evaluations, two.evaluations,
            "{kind}: evaluations depend on threads"
        );
        assert!(
            history_bits(&one) == history_bits(&two),
            "{kind}: history depends on threads"
        );
        assert_eq!(one.best_gains, two.best_gains, "{kind}");
        assert_eq!(one.validation, two.validation, "{kind}");
        assert_eq!(
            one.optimiser_best_cost(),
            one.history
                .iter()
                .map(|r| r.cost)
                .fold(f64::INFINITY, f64::min)
        );
    }
}

#[test]
fn early_stop_runs_do_not_depend_on_the_thread_count() {
    let obj = objective(true);
    for kind in OptimizerKind::ALL {
        let opts = TuneOptions::new(kind, 40, 3);
        let (one, _) = in_pool(1, || run(&obj, &opts, None));
        let (two, _) = in_pool(2, || run(&obj, &opts, None));
        assert!(
            history_bits(&one) == history_bits(&two),
            "{kind}: history depends on threads"
        );
        assert_eq!(one.best_gains, two.best_gains, "{kind}");
        assert_eq!(one.best_cost, two.best_cost, "{kind}");
        // The reported best is a complete evaluation of the best gains.
        assert!(one.best.complete, "{kind}");
        assert_eq!(
            one.best_cost,
            obj.evaluate(&one.best_gains, None).cost,
            "{kind}"
        );
    }
    // Early stopping does cut candidates short (else this test shows
    // nothing): in CMA-ES's runs of either strategy.
    for strategy in [CmaesStrategy::Active, CmaesStrategy::Tutorial] {
        let cut: Vec<usize> = (1..=4)
            .map(|seed| {
                let mut opts = TuneOptions::new(OptimizerKind::Cmaes, 60, seed);
                opts.cmaes_strategy = Some(strategy);
                let (o, _) = run(&obj, &opts, None);
                o.history
                    .iter()
                    .filter(|r| r.parts.iter().any(|p| p.is_nan()))
                    .count()
            })
            .collect();
        eprintln!("{strategy}: candidates cut short, seeds 1–4: {cut:?}");
        assert!(
            cut.iter().sum::<usize>() > 0,
            "{strategy}: no candidate was cut short"
        );
    }
}

/// Racing changes no decision on a real objective either: with early
/// stopping on and off, CMA-ES, DE and random search evaluate the same
/// points and end with the same best gains and cost; racing only makes some
/// reported costs lower bounds (with flights left unflown).
#[test]
fn racing_on_and_off_make_the_same_run() {
    let (raced, exact) = (objective(true), objective(false));
    for kind in [
        OptimizerKind::Cmaes,
        OptimizerKind::De,
        OptimizerKind::Random,
    ] {
        let mut opts = TuneOptions::new(kind, 60, 4);
        // Active CMA weighs the losers too, in their raced order: only the
        // tutorial's CMA-ES is bound to make the same run.
        opts.cmaes_strategy = Some(CmaesStrategy::Tutorial);
        let (on, _) = run(&raced, &opts, None);
        let (off, _) = run(&exact, &opts, None);
        assert_eq!(on.best_gains, off.best_gains, "{kind}");
        assert_eq!(on.best_cost.to_bits(), off.best_cost.to_bits(), "{kind}");
        let points = |o: &TuneOutcome| -> Vec<Vec<u64>> {
            o.history
                .iter()
                .map(|r| r.values.iter().map(|v| v.to_bits()).collect())
                .collect()
        };
        assert_eq!(points(&on), points(&off), "{kind}: different points");
        for (a, b) in on.history.iter().zip(&off.history) {
            assert!(
                a.cost <= b.cost,
                "{kind}: {} above the exact {}",
                a.cost,
                b.cost
            );
        }
    }
}

/// A run interrupted after some generations and resumed from the stored
/// form of its last checkpoint (the checkpoint's JSON and each history row's
/// JSON, as the job store keeps them) ends with exactly the outcome of the
/// run never interrupted: history (NaN parts of raced candidates included),
/// best gains and costs. With racing (`early_stop`), whose flight order the
/// checkpoint carries, and without.
#[test]
fn a_run_resumed_from_its_stored_checkpoint_ends_as_the_uninterrupted_one() {
    use quadtune::tune::{HistoryRow, Resume, TuneCheckpoint, tune_from};
    for (early_stop, kind, budget) in [
        (true, OptimizerKind::Cmaes, 60),
        (false, OptimizerKind::BipopCmaes, 40),
        (true, OptimizerKind::De, 50),
        (true, OptimizerKind::Random, 40),
    ] {
        let obj = objective(early_stop);
        let opts = TuneOptions::new(kind, budget, 4);
        let (full, _) = run(&obj, &opts, None);
        // Stop after the third checkpoint, keeping what the store keeps.
        let cancel = AtomicBool::new(false);
        let mut stored: Option<(String, Vec<String>)> = None;
        let mut rows: Vec<String> = Vec::new();
        let mut taken = 0;
        let cut = tune_from(
            &obj,
            &opts,
            &mut |_| {},
            &cancel,
            None,
            &mut |c: &TuneCheckpoint, new: &[HistoryRow]| {
                rows.extend(new.iter().map(|r| serde_json::to_string(r).unwrap()));
                assert_eq!(rows.len(), c.evaluations());
                stored = Some((c.to_json(), rows.clone()));
                taken += 1;
                if taken == 3 {
                    cancel.store(true, Ordering::SeqCst);
                }
            },
        )
        .expect("tune runs");
        assert_eq!(cut.stop, Stop::Cancelled, "{kind}");
        let (state, history) = stored.expect("checkpoints were taken");
        let history: Vec<HistoryRow> = history
            .iter()
            .map(|r| serde_json::from_str(r).expect("a stored row reads back"))
            .collect();
        let resume = Resume::new(TuneCheckpoint::from_json(&state).unwrap(), history).unwrap();
        assert!(resume.checkpoint.evaluations() > 1, "{kind}");
        let resumed = tune_from(
            &obj,
            &opts,
            &mut |_| {},
            &AtomicBool::new(false),
            Some(resume),
            &mut |_, _| {},
        )
        .expect("the resumed run");
        assert_eq!(history_bits(&resumed), history_bits(&full), "{kind}");
        assert_eq!(resumed.best_gains, full.best_gains, "{kind}");
        assert_eq!(
            resumed.best_cost.to_bits(),
            full.best_cost.to_bits(),
            "{kind}"
        );
        assert_eq!(
            (resumed.evaluations, &resumed.stop),
            (full.evaluations, &full.stop),
            "{kind}"
        );
        assert_eq!(resumed.cmaes, full.cmaes, "{kind}");
    }
}

/// A checkpoint of another format is refused with a message that says so.
#[test]
fn a_checkpoint_of_another_format_is_refused() {
    use quadtune::tune::{CHECKPOINT_FORMAT, TuneCheckpoint};
    let obj = objective(false);
    let mut state = None;
    quadtune::tune::tune_from(
        &obj,
        &TuneOptions::new(OptimizerKind::Cmaes, 20, 1),
        &mut |_| {},
        &AtomicBool::new(false),
        None,
        &mut |c, _| state = Some(c.to_json()),
    )
    .unwrap();
    let mut value: serde_json::Value = serde_json::from_str(&state.unwrap()).unwrap();
    assert!(TuneCheckpoint::from_json(&value.to_string()).is_ok());
    value["format"] = (CHECKPOINT_FORMAT + 1).into();
    let err = TuneCheckpoint::from_json(&value.to_string())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!("format {}", CHECKPOINT_FORMAT + 1))
            && err.contains("another version"),
        "{err}"
    );
}
