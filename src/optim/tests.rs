//! Deterministic tests of the optimiser layer. Every test uses fixed seeds, so
//! a failure reproduces exactly.

use super::cmaes::FLAT_GENERATIONS;
use super::*;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// `Σ (x_i − c_i)²` with the centre inside the box, off its middle.
struct ShiftedSphere {
    c: Vec<f64>,
}

impl ShiftedSphere {
    fn new(n: usize) -> Self {
        Self {
            c: (0..n)
                .map(|i| 0.2 + 0.6 * ((i * 7) % n) as f64 / n as f64)
                .collect(),
        }
    }
}

impl BoxCost for ShiftedSphere {
    fn dim(&self) -> usize {
        self.c.len()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        x.iter().zip(&self.c).map(|(a, b)| (a - b).powi(2)).sum()
    }
}

/// Rosenbrock on `z = 4x − 2 ∈ [−2, 2]^n`; minimum 0 at `x = 0.75`.
struct RosenbrockBox {
    n: usize,
}

impl BoxCost for RosenbrockBox {
    fn dim(&self) -> usize {
        self.n
    }
    fn cost(&self, x: &[f64]) -> f64 {
        let z: Vec<f64> = x.iter().map(|v| 4.0 * v - 2.0).collect();
        z.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum()
    }
}

/// Ellipsoid `Σ 10^(6 i/(n−1)) (x_i − c_i)²`, condition number 1e6.
struct Ellipsoid {
    inner: ShiftedSphere,
}

impl BoxCost for Ellipsoid {
    fn dim(&self) -> usize {
        self.inner.c.len()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        let n = self.dim();
        x.iter()
            .zip(&self.inner.c)
            .enumerate()
            .map(|(i, (a, b))| 10f64.powf(6.0 * i as f64 / (n - 1) as f64) * (a - b).powi(2))
            .sum()
    }
}

/// The sphere, but NaN on a third of the box, +∞ on another slice and −∞ on
/// a thin one; the sphere's centre lies in the valid part.
struct Faulty {
    inner: ShiftedSphere,
}

impl BoxCost for Faulty {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        if x[0] > 0.66 {
            f64::NAN
        } else if x[1] > 0.9 {
            f64::INFINITY
        } else if x[1] < 0.02 {
            f64::NEG_INFINITY
        } else {
            self.inner.cost(x)
        }
    }
}

/// Always NaN.
struct AlwaysNan {
    n: usize,
}

impl BoxCost for AlwaysNan {
    fn dim(&self) -> usize {
        self.n
    }
    fn cost(&self, _x: &[f64]) -> f64 {
        f64::NAN
    }
}

fn settings(kind: OptimizerKind, budget: usize, seed: u64, x0: Vec<f64>) -> Settings {
    Settings::new(kind, budget, seed, x0)
}

/// Runs to completion, collecting the callback's sequence.
fn run<O: BoxCost + ?Sized>(obj: &O, s: &Settings) -> (Vec<Trial>, Outcome) {
    let mut seen = Vec::new();
    let cancel = AtomicBool::new(false);
    let out = minimize(obj, s, &mut |e| seen.push(e.clone()), &cancel)
        .unwrap_or_else(|e| panic!("{} failed: {e}", s.kind));
    (seen, out)
}

/// Checks the invariants every run must satisfy, whatever the optimiser.
fn check_invariants(s: &Settings, seen: &[Trial], out: &Outcome) {
    let kind = s.kind;
    assert!(out.evaluations <= s.budget, "{kind}: over budget");
    assert_eq!(seen.len(), out.evaluations, "{kind}: callback count");
    for (i, e) in seen.iter().enumerate() {
        assert_eq!(e.index, i, "{kind}: indices not 0, 1, 2, …");
        assert!(
            e.x.iter().all(|v| (0.0..=1.0).contains(v)),
            "{kind}: point outside the box: {:?}",
            e.x
        );
        assert!(e.cost.is_finite(), "{kind}: non-finite cost reported");
    }
    assert_eq!(seen[0].x, s.x0, "{kind}: first evaluation is not x0");
    let best = seen
        .iter()
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .map(|e| e.cost);
    assert_eq!(
        Some(out.best_cost),
        best,
        "{kind}: outcome is not the best seen"
    );
    assert_eq!(seen[out.best_index].x, out.best_x, "{kind}: best_index");
    assert_eq!(
        seen[out.best_index].cost, out.best_cost,
        "{kind}: best_index"
    );
}

#[test]
fn kind_names_round_trip() {
    let names: Vec<&str> = OptimizerKind::ALL.iter().map(|k| k.name()).collect();
    assert_eq!(
        names,
        [
            "cmaes",
            "ipop-cmaes",
            "bipop-cmaes",
            "cmaes-no-restart",
            "lq-cmaes",
            "nelder-mead",
            "pso",
            "sa",
            "de",
            "random",
            "nsga2",
            "sms-emoa"
        ]
    );
    for k in OptimizerKind::ALL {
        assert_eq!(k.to_string().parse::<OptimizerKind>().ok(), Some(k));
        let json = serde_json::to_string(&k).unwrap_or_default();
        assert_eq!(json, format!("\"{}\"", k.name()));
        assert_eq!(serde_json::from_str::<OptimizerKind>(&json).ok(), Some(k));
    }
    assert!(matches!(
        "bfgs".parse::<OptimizerKind>(),
        Err(OptimError::UnknownKind(name)) if name == "bfgs"
    ));
    assert_eq!(OptimizerKind::default(), OptimizerKind::Cmaes);
}

#[test]
fn invalid_settings_are_errors() {
    let obj = ShiftedSphere::new(3);
    let cancel = AtomicBool::new(false);
    let mut sink = |_: &Trial| {};
    let mut go = |s: Settings| minimize(&obj, &s, &mut sink, &cancel).err();
    let k = OptimizerKind::Cmaes;
    assert!(matches!(
        go(settings(k, 10, 0, vec![0.5; 2])),
        Some(OptimError::DimensionMismatch {
            expected: 3,
            got: 2
        })
    ));
    assert!(matches!(
        go(settings(k, 10, 0, vec![0.5, 1.5, 0.5])),
        Some(OptimError::StartOutOfBox { index: 1, .. })
    ));
    assert!(matches!(
        go(settings(k, 10, 0, vec![0.5, 0.5, f64::NAN])),
        Some(OptimError::StartOutOfBox { index: 2, .. })
    ));
    assert!(matches!(
        go(settings(k, 0, 0, vec![0.5; 3])),
        Some(OptimError::ZeroBudget)
    ));
    let empty = ShiftedSphere { c: vec![] };
    assert!(matches!(
        minimize(&empty, &settings(k, 10, 0, vec![]), &mut |_| {}, &cancel),
        Err(OptimError::ZeroDimension)
    ));
}

/// A cost that counts its calls, to check the budget on the objective side.
struct Counting<O> {
    inner: O,
    calls: AtomicUsize,
}

impl<O> Counting<O> {
    fn new(inner: O) -> Self {
        Self {
            inner,
            calls: AtomicUsize::new(0),
        }
    }
}

impl<O: BoxCost> BoxCost for Counting<O> {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        self.calls.fetch_add(1, Ordering::SeqCst);
        self.inner.cost(x)
    }
}

/// Rosenbrock plus some busy work, so that a two-thread pool really
/// interleaves the evaluations of a generation.
struct Busy {
    inner: RosenbrockBox,
}

impl BoxCost for Busy {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        let mut acc = 0.0f64;
        for k in 0..2_000 {
            acc += (k as f64 * x[0]).sin();
        }
        self.inner.cost(x) + 0.0 * std::hint::black_box(acc)
    }
}

/// Bit-exact fingerprint of a sequence of evaluations.
fn bits(seen: &[Trial]) -> Vec<(usize, Vec<u64>, u64)> {
    seen.iter()
        .map(|e| {
            (
                e.index,
                e.x.iter().map(|v| v.to_bits()).collect(),
                e.cost.to_bits(),
            )
        })
        .collect()
}

#[test]
fn every_optimiser_improves_on_a_shifted_sphere() {
    // Thresholds are 2× (random) to 100× above the worst of seeds 0..10
    // measured when they were set (see `report`), and below the start cost
    // 0.162: cmaes 1.7e-7, nelder-mead 8.9e-16, pso 1.6e-4, sa 5.7e-8,
    // de 2.5e-3, random 5.6e-2.
    let limits = [
        (OptimizerKind::Cmaes, 1e-5),
        (OptimizerKind::NelderMead, 1e-10),
        (OptimizerKind::Pso, 1e-2),
        (OptimizerKind::Sa, 1e-5),
        (OptimizerKind::De, 1e-2),
        (OptimizerKind::Random, 0.1),
    ];
    let obj = ShiftedSphere::new(5);
    for (kind, limit) in limits {
        for seed in 1..=3 {
            let s = settings(kind, 500, seed, vec![0.5; 5]);
            let (seen, out) = run(&obj, &s);
            check_invariants(&s, &seen, &out);
            assert!(
                out.best_cost < limit && out.best_cost < seen[0].cost,
                "{kind} seed {seed}: {} from {}",
                out.best_cost,
                seen[0].cost
            );
        }
    }
}

#[test]
fn every_optimiser_improves_on_rosenbrock_5d() {
    // Start cost 842; thresholds above the worst of seeds 0..10: cmaes
    // 1.6e-6, nelder-mead 3.6e-16, pso 4.3, sa 4.1, de 3.2, random 31.6.
    let limits = [
        (OptimizerKind::Cmaes, 1e-4),
        (OptimizerKind::NelderMead, 1e-8),
        (OptimizerKind::Pso, 20.0),
        (OptimizerKind::Sa, 20.0),
        (OptimizerKind::De, 20.0),
        (OptimizerKind::Random, 100.0),
    ];
    let obj = RosenbrockBox { n: 5 };
    for (kind, limit) in limits {
        for seed in 1..=3 {
            let s = settings(kind, 2000, seed, vec![0.3; 5]);
            let (seen, out) = run(&obj, &s);
            check_invariants(&s, &seen, &out);
            assert!(
                out.best_cost < limit,
                "{kind} seed {seed}: {} from {}",
                out.best_cost,
                seen[0].cost
            );
        }
    }
}

#[test]
fn cmaes_reaches_1e_8_on_the_10d_sphere_within_1500_evaluations() {
    // Measured: 1001–1225 evaluations over seeds 0..20.
    let obj = ShiftedSphere::new(10);
    for seed in 0..5 {
        let s = settings(OptimizerKind::Cmaes, 3000, seed, vec![0.5; 10]);
        let (seen, out) = run(&obj, &s);
        check_invariants(&s, &seen, &out);
        let first = seen.iter().position(|e| e.cost < 1e-8);
        assert!(
            first.is_some_and(|i| i < 1500),
            "seed {seed}: first below 1e-8 at {first:?}"
        );
    }
}

#[test]
fn cmaes_beats_random_search_on_a_10d_ellipsoid() {
    let obj = Ellipsoid {
        inner: ShiftedSphere::new(10),
    };
    for seed in 0..3 {
        let (_, cma) = run(
            &obj,
            &settings(OptimizerKind::Cmaes, 1500, seed, vec![0.5; 10]),
        );
        let (_, rnd) = run(
            &obj,
            &settings(OptimizerKind::Random, 1500, seed, vec![0.5; 10]),
        );
        assert_eq!(cma.evaluations, rnd.evaluations);
        assert!(
            cma.best_cost * 10.0 < rnd.best_cost,
            "seed {seed}: cmaes {} vs random {}",
            cma.best_cost,
            rnd.best_cost
        );
    }
}

#[test]
fn the_budget_is_never_exceeded() {
    for kind in OptimizerKind::ALL {
        for budget in [1, 2, 3, 4, 7, 15, 16, 17, 50, 123] {
            let obj = Counting::new(ShiftedSphere::new(3));
            let s = settings(kind, budget, 9, vec![0.1, 0.9, 0.5]);
            let (seen, out) = run(&obj, &s);
            check_invariants(&s, &seen, &out);
            assert_eq!(
                obj.calls.load(Ordering::SeqCst),
                out.evaluations,
                "{kind} budget {budget}: objective calls"
            );
            match out.stop {
                Stop::BudgetExhausted => assert_eq!(out.evaluations, budget, "{kind}"),
                Stop::Converged => assert!(out.evaluations <= budget, "{kind}"),
                ref other => panic!("{kind} budget {budget}: stopped with {other:?}"),
            }
        }
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let obj = Busy {
        inner: RosenbrockBox { n: 4 },
    };
    for kind in OptimizerKind::ALL {
        let s = settings(kind, 300, 5, vec![0.3; 4]);
        let mut runs = Vec::new();
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap_or_else(|e| panic!("pool: {e}"));
            runs.push(pool.install(|| {
                let caller = std::thread::current().id();
                let mut foreign_calls = 0;
                let mut seen = Vec::new();
                let cancel = AtomicBool::new(false);
                let out = minimize(
                    &obj,
                    &s,
                    &mut |e| {
                        if std::thread::current().id() != caller {
                            foreign_calls += 1;
                        }
                        seen.push(e.clone());
                    },
                    &cancel,
                )
                .unwrap_or_else(|e| panic!("{kind}: {e}"));
                assert_eq!(foreign_calls, 0, "{kind}: on_eval off the calling thread");
                (bits(&seen), out)
            }));
        }
        assert_eq!(runs[0].0, runs[1].0, "{kind}: sequences differ");
        assert_eq!(runs[0].1, runs[1].1, "{kind}: outcomes differ");
        assert_eq!(
            runs[0].1.best_cost.to_bits(),
            runs[1].1.best_cost.to_bits(),
            "{kind}"
        );
    }
}

#[test]
fn same_seed_same_run_different_seed_different_run() {
    let obj = RosenbrockBox { n: 4 };
    for kind in OptimizerKind::ALL {
        let (a, out_a) = run(&obj, &settings(kind, 200, 42, vec![0.3; 4]));
        let (b, out_b) = run(&obj, &settings(kind, 200, 42, vec![0.3; 4]));
        let (c, _) = run(&obj, &settings(kind, 200, 43, vec![0.3; 4]));
        assert_eq!(bits(&a), bits(&b), "{kind}: same seed");
        assert_eq!(out_a, out_b, "{kind}");
        if kind == OptimizerKind::NelderMead {
            // Nelder–Mead draws no random numbers: the seed is irrelevant.
            assert_eq!(bits(&a), bits(&c), "{kind}");
        } else {
            assert_ne!(bits(&a), bits(&c), "{kind}: different seeds, same run");
            // Only x0 is shared.
            assert_eq!(a[0], c[0], "{kind}");
        }
    }
}

#[test]
fn cancellation_stops_cleanly_with_the_best_so_far() {
    let obj = RosenbrockBox { n: 4 };
    for kind in OptimizerKind::ALL {
        let s = settings(kind, 100_000, 3, vec![0.3; 4]);
        let cancel = AtomicBool::new(false);
        let mut seen = Vec::new();
        let out = minimize(
            &obj,
            &s,
            &mut |e| {
                if e.index == 40 {
                    cancel.store(true, Ordering::SeqCst);
                }
                seen.push(e.clone());
            },
            &cancel,
        )
        .unwrap_or_else(|e| panic!("{kind}: {e}"));
        assert_eq!(out.stop, Stop::Cancelled, "{kind}");
        // The flag is seen at the end of the current generation at the latest.
        assert!(
            (41..200).contains(&out.evaluations),
            "{kind}: {} evaluations",
            out.evaluations
        );
        check_invariants(&s, &seen, &out);
    }
}

#[test]
fn cancellation_from_another_thread_mid_run() {
    // A slow cost and a canceller thread: the flag arrives while a batch is
    // being evaluated. Which candidates of that batch ran depends on timing,
    // so only the invariants are checked, not the count.
    struct Slow(RosenbrockBox);
    impl BoxCost for Slow {
        fn dim(&self) -> usize {
            self.0.dim()
        }
        fn cost(&self, x: &[f64]) -> f64 {
            std::thread::sleep(std::time::Duration::from_micros(300));
            self.0.cost(x)
        }
    }
    let obj = Slow(RosenbrockBox { n: 4 });
    for kind in [OptimizerKind::Cmaes, OptimizerKind::De, OptimizerKind::Pso] {
        let s = settings(kind, 1_000_000, 3, vec![0.3; 4]);
        let cancel = AtomicBool::new(false);
        let mut seen = Vec::new();
        let out = std::thread::scope(|scope| {
            scope.spawn(|| {
                std::thread::sleep(std::time::Duration::from_millis(30));
                cancel.store(true, Ordering::SeqCst);
            });
            minimize(&obj, &s, &mut |e| seen.push(e.clone()), &cancel)
        })
        .unwrap_or_else(|e| panic!("{kind}: {e}"));
        assert_eq!(out.stop, Stop::Cancelled, "{kind}");
        check_invariants(&s, &seen, &out);
    }
}

#[test]
fn cancel_set_before_the_start_still_evaluates_x0() {
    let obj = RosenbrockBox { n: 4 };
    for kind in OptimizerKind::ALL {
        let s = settings(kind, 1000, 3, vec![0.3; 4]);
        let cancel = AtomicBool::new(true);
        let mut seen = Vec::new();
        let out = minimize(&obj, &s, &mut |e| seen.push(e.clone()), &cancel)
            .unwrap_or_else(|e| panic!("{kind}: {e}"));
        assert_eq!(out.stop, Stop::Cancelled, "{kind}");
        check_invariants(&s, &seen, &out);
        // Batches skip what they have not started, so only x0 is evaluated;
        // argmin's Nelder–Mead evaluates its whole simplex in `init`.
        let expected = if kind == OptimizerKind::NelderMead {
            5
        } else {
            1
        };
        assert_eq!(out.evaluations, expected, "{kind}");
    }
}

#[test]
fn nan_and_infinite_costs_are_survived() {
    let obj = Faulty {
        inner: ShiftedSphere::new(4),
    };
    for kind in OptimizerKind::ALL {
        let s = settings(kind, 600, 11, vec![0.5; 4]);
        let (seen, out) = run(&obj, &s);
        check_invariants(&s, &seen, &out);
        let mut failed = 0;
        for e in &seen {
            if !obj.cost(&e.x).is_finite() {
                assert_eq!(e.cost, FAILED_COST, "{kind}: failure not reported as such");
                failed += 1;
            }
        }
        assert!(out.best_cost < seen[0].cost, "{kind}: no improvement");
        assert!(
            obj.cost(&out.best_x).is_finite(),
            "{kind}: best is a failure"
        );
        // Population methods sample the failing regions; make sure the test
        // exercised the policy at all.
        if kind != OptimizerKind::NelderMead && kind != OptimizerKind::Sa {
            assert!(failed > 0, "{kind}: never hit a failing region");
        }
    }
}

#[test]
fn a_cost_that_always_fails_ends_normally() {
    for kind in OptimizerKind::ALL {
        let s = settings(kind, 100, 2, vec![0.5; 3]);
        let (seen, out) = run(&AlwaysNan { n: 3 }, &s);
        check_invariants(&s, &seen, &out);
        assert!(seen.iter().all(|e| e.cost == FAILED_COST), "{kind}");
        assert_eq!(out.best_index, 0, "{kind}: ties go to the earliest");
        assert_eq!(out.best_cost, FAILED_COST, "{kind}");
    }
}

#[test]
fn a_start_in_a_failing_region_is_not_fatal() {
    let obj = Faulty {
        inner: ShiftedSphere::new(4),
    };
    for kind in OptimizerKind::ALL {
        let s = settings(kind, 400, 4, vec![0.9, 0.5, 0.5, 0.5]);
        let (seen, out) = run(&obj, &s);
        check_invariants(&s, &seen, &out);
        assert_eq!(seen[0].cost, FAILED_COST);
        // Nelder–Mead's simplex lies entirely in the failing region: every
        // vertex costs the same, so it reports convergence at once.
        if kind == OptimizerKind::NelderMead {
            assert_eq!(out.stop, Stop::Converged);
        } else {
            assert!(out.best_cost < 1.0, "{kind}: {}", out.best_cost);
        }
    }
}

#[test]
fn an_optimum_outside_the_box_is_found_on_its_corner() {
    // Centre (1.3, …): the constrained minimum is the corner (1, …, 1).
    let obj = ShiftedSphere { c: vec![1.3; 6] };
    let corner = obj.cost(&[1.0; 6]);
    let cmaes = |strategy| (OptimizerKind::Cmaes, Some(strategy));
    for (kind, strategy) in [
        cmaes(CmaesStrategy::Active),
        cmaes(CmaesStrategy::Orthogonal),
        cmaes(CmaesStrategy::Tutorial),
        (OptimizerKind::De, None),
        (OptimizerKind::Pso, None),
    ] {
        let mut s = settings(kind, 1500, 8, vec![0.4; 6]);
        s.strategy = strategy;
        let (seen, out) = run(&obj, &s);
        check_invariants(&s, &seen, &out);
        assert!(
            out.best_cost - corner < 1e-3,
            "{kind} {strategy:?}: {} vs {corner}",
            out.best_cost
        );
    }
}

#[test]
fn cmaes_runs_standalone_in_argmin() {
    use argmin::core::{CostFunction, Error, Executor};

    struct Sphere;
    impl CostFunction for Sphere {
        type Param = Vec<f64>;
        type Output = f64;
        fn cost(&self, x: &Vec<f64>) -> Result<f64, Error> {
            Ok(x.iter().map(|v| (v - 0.3).powi(2)).sum())
        }
    }
    impl crate::optim::RacingCost for Sphere {}
    let solver = Cmaes::new(vec![0.8; 4], 0.3, 1).unwrap_or_else(|e| panic!("{e}"));
    let res = Executor::new(Sphere, solver)
        .configure(|s| s.max_iters(300))
        .ctrlc(false)
        .run()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        res.state.get_best_cost() < 1e-12,
        "{}",
        res.state.get_best_cost()
    );
}

#[test]
fn cmaes_widens_its_step_on_a_plateau_of_failures() {
    use argmin::core::{CostFunction, Error, Executor};

    // Every simulation within 0.2 of the start fails; with σ0 = 0.01 all of
    // the first generations fail, and only the flat-fitness rule (σ grows)
    // gets CMA-ES out before TolFun stops it.
    struct Crater;
    impl CostFunction for Crater {
        type Param = Vec<f64>;
        type Output = f64;
        fn cost(&self, x: &Vec<f64>) -> Result<f64, Error> {
            let r2: f64 = x.iter().map(|v| (v - 0.5).powi(2)).sum();
            Ok(if r2 < 0.04 {
                FAILED_COST
            } else {
                x.iter().map(|v| (v - 0.9).powi(2)).sum()
            })
        }
    }
    impl crate::optim::RacingCost for Crater {}
    for seed in 0..3 {
        let solver = Cmaes::new(vec![0.5; 3], 0.01, seed).unwrap_or_else(|e| panic!("{e}"));
        let res = Executor::new(Crater, solver)
            .configure(|s| s.max_iters(100))
            .ctrlc(false)
            .run()
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(
            res.state.get_best_cost() < 1e-6,
            "seed {seed}: {}",
            res.state.get_best_cost()
        );
    }
}

#[test]
fn solver_constructors_reject_bad_parameters() {
    assert!(Cmaes::new(vec![], 0.3, 0).is_err());
    assert!(Cmaes::new(vec![0.5], 0.0, 0).is_err());
    assert!(Cmaes::new(vec![0.5], f64::NAN, 0).is_err());
    assert!(Cmaes::with_lambda(vec![0.5], 0.3, 0, 1).is_err());
    assert!(DifferentialEvolution::new(vec![0.5], 4, 0).is_err());
    assert!(DifferentialEvolution::new(vec![], 10, 0).is_err());
    let de = DifferentialEvolution::new(vec![0.5], 10, 0).unwrap_or_else(|e| panic!("{e}"));
    assert!(de.clone().with_f(0.0).is_err());
    assert!(de.clone().with_cr(1.5).is_err());
    assert!(RandomSearch::new(vec![0.5], 0, 0).is_err());
    assert_eq!(Cmaes::default_lambda(10), 10);
    assert_eq!(Cmaes::default_lambda(30), 14);
}

/// Prints the measurements quoted in the docs and the report:
/// `cargo test --profile test-release --lib optim::tests::report -- --ignored --nocapture`.
#[test]
#[ignore = "measurement, not a check"]
fn report() {
    for kind in OptimizerKind::ALL {
        let mut worst = [0.0f64; 3];
        for seed in 0..10 {
            let (_, out) = run(
                &ShiftedSphere::new(5),
                &settings(kind, 500, seed, vec![0.5; 5]),
            );
            worst[0] = worst[0].max(out.best_cost);
            let (_, out) = run(
                &RosenbrockBox { n: 5 },
                &settings(kind, 2000, seed, vec![0.3; 5]),
            );
            worst[1] = worst[1].max(out.best_cost);
            let ell = Ellipsoid {
                inner: ShiftedSphere::new(10),
            };
            let (_, out) = run(&ell, &settings(kind, 1500, seed, vec![0.5; 10]));
            worst[2] = worst[2].max(out.best_cost);
        }
        println!(
            "{kind:>11}: worst of 10 seeds: sphere-5D@500 {:.2e}  rosenbrock-5D@2000 {:.2e}  ellipsoid-10D@1500 {:.2e}",
            worst[0], worst[1], worst[2]
        );
    }
    let targets: [(&str, &dyn BoxCost, Vec<f64>); 3] = [
        ("sphere-10D", &ShiftedSphere::new(10), vec![0.5; 10]),
        (
            "ellipsoid-10D",
            &Ellipsoid {
                inner: ShiftedSphere::new(10),
            },
            vec![0.5; 10],
        ),
        ("rosenbrock-10D", &RosenbrockBox { n: 10 }, vec![0.3; 10]),
    ];
    for (name, obj, x0) in targets {
        let firsts: Vec<Option<usize>> = (0..10)
            .map(|seed| {
                let (seen, _) = run(
                    obj,
                    &settings(OptimizerKind::Cmaes, 20_000, seed, x0.clone()),
                );
                seen.iter().position(|e| e.cost < 1e-8)
            })
            .collect();
        println!("cmaes {name}: evaluations to reach 1e-8, seeds 0..10: {firsts:?}");
    }
}

/// A cost made of `m` non-negative stages (a robust objective's flights):
/// the sum of the stages flown so far is a lower bound of the whole.
/// `races: false` is the same cost without stages, to compare against.
struct Stages {
    centres: Vec<Vec<f64>>,
    races: bool,
    flown: AtomicUsize,
}

impl Stages {
    fn new(n: usize, m: usize, races: bool) -> Self {
        let centres = (0..m)
            .map(|j| {
                (0..n)
                    .map(|i| 0.2 + 0.6 * (((i + 3 * j) * 7) % (n + m)) as f64 / (n + m) as f64)
                    .collect()
            })
            .collect();
        Self {
            centres,
            races,
            flown: AtomicUsize::new(0),
        }
    }

    fn stage(&self, j: usize, x: &[f64]) -> f64 {
        self.flown.fetch_add(1, Ordering::Relaxed);
        let c = &self.centres[j];
        (1.0 + j as f64) * x.iter().zip(c).map(|(a, b)| (a - b).powi(2)).sum::<f64>()
    }
}

impl BoxCost for Stages {
    fn dim(&self) -> usize {
        self.centres[0].len()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        (0..self.centres.len()).map(|j| self.stage(j, x)).sum()
    }
    fn cost_until(&self, x: &[f64], until: Until, resume: Option<Partial>) -> Staged {
        if !self.races {
            return Staged {
                cost: self.cost(x),
                rest: None,
            };
        }
        let mut done: Vec<f64> = resume
            .and_then(|p| p.0.downcast::<Vec<f64>>().ok())
            .map(|b| *b)
            .unwrap_or_default();
        while done.len() < self.centres.len() {
            done.push(self.stage(done.len(), x));
            let partial: f64 = done.iter().sum();
            let stop = match until {
                Until::Above(bound) => partial > bound,
                Until::FirstStage => true,
            };
            if stop && done.len() < self.centres.len() {
                return Staged {
                    cost: partial,
                    rest: Some(Partial(Box::new(done))),
                };
            }
        }
        Staged {
            cost: done.iter().sum(),
            rest: None,
        }
    }
}

/// Racing stops losers early but never changes a decision: with and without
/// it, CMA-ES of the tutorial's strategy (whose μ parents, all it weighs,
/// stay exact), DE (trial against parent) and random search (against the
/// best so far) make the same run, while flying fewer stages; each reported
/// cost is the true one or a lower bound of it. (Active CMA also weighs the
/// losers, by their raced order: `racing_keeps_every_cmaes_parent_exact`.)
#[test]
fn racing_changes_no_decision_and_saves_stages() {
    for kind in [
        OptimizerKind::Cmaes,
        OptimizerKind::De,
        OptimizerKind::Random,
    ] {
        let mut s = settings(kind, 400, 11, vec![0.35; 5]);
        s.strategy = Some(CmaesStrategy::Tutorial);
        let exact = Stages::new(5, 8, false);
        let raced = Stages::new(5, 8, true);
        let (seen_exact, out_exact) = run(&exact, &s);
        let (seen_raced, out_raced) = run(&raced, &s);
        assert_eq!(
            out_raced.best_x, out_exact.best_x,
            "{kind}: a different run"
        );
        assert_eq!(
            out_raced.best_cost.to_bits(),
            out_exact.best_cost.to_bits(),
            "{kind}"
        );
        assert_eq!(seen_raced.len(), seen_exact.len(), "{kind}");
        let mut lower = 0;
        for (r, e) in seen_raced.iter().zip(&seen_exact) {
            assert_eq!(r.x, e.x, "{kind}: evaluation {} moved", r.index);
            assert!(
                r.cost <= e.cost,
                "{kind}: {} above the true {}",
                r.cost,
                e.cost
            );
            lower += usize::from(r.cost < e.cost);
        }
        let (a, b) = (
            raced.flown.load(Ordering::Relaxed),
            exact.flown.load(Ordering::Relaxed),
        );
        assert!(
            lower > 0 && a < b,
            "{kind}: {lower} cut, {a} of {b} stages flown"
        );
        eprintln!(
            "{kind}: {lower} of {} cut, {a} of {b} stages flown",
            seen_raced.len()
        );
    }
}

/// CMA-ES's parents are exact in every generation: the μ lowest reported
/// costs of each batch equal the true costs of those candidates.
#[test]
fn racing_keeps_every_cmaes_parent_exact() {
    let s = settings(OptimizerKind::Cmaes, 300, 3, vec![0.6; 6]);
    let raced = Stages::new(6, 10, true);
    let truth = Stages::new(6, 10, false);
    let (seen, _) = run(&raced, &s);
    // λ = 4 + ⌊3 ln 6⌋ = 9, μ = 4; evaluation 0 is the start alone.
    let (lambda, mu) = (9, 4);
    let mut generations = 0;
    for batch in seen[1..].chunks(lambda).filter(|b| b.len() == lambda) {
        let mut order: Vec<&Trial> = batch.iter().collect();
        order.sort_by(|a, b| a.cost.total_cmp(&b.cost));
        for t in &order[..mu] {
            assert_eq!(
                t.cost.to_bits(),
                truth.cost(&t.x).to_bits(),
                "evaluation {}",
                t.index
            );
        }
        for t in &order[mu..] {
            assert!(t.cost > order[mu - 1].cost || t.cost == truth.cost(&t.x));
        }
        generations += 1;
    }
    assert!(generations > 20, "{generations}");
}

/// Racing resumes candidates in rounds; each round is a function of the last,
/// so a raced run is the same at any thread count.
#[test]
fn raced_runs_do_not_depend_on_the_thread_count() {
    for kind in [
        OptimizerKind::Cmaes,
        OptimizerKind::De,
        OptimizerKind::Random,
    ] {
        let s = settings(kind, 300, 9, vec![0.4; 4]);
        let runs: Vec<_> = [1, 3]
            .iter()
            .map(|&threads| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap_or_else(|e| panic!("pool: {e}"));
                let obj = Stages::new(4, 6, true);
                let (seen, _) = pool.install(|| run(&obj, &s));
                (bits(&seen), obj.flown.load(Ordering::Relaxed))
            })
            .collect();
        assert_eq!(runs[0], runs[1], "{kind}");
    }
}

// ---- CMA-ES restarts and warm starts ----

/// The same cost everywhere: selection carries no information.
struct Flat {
    n: usize,
}

impl BoxCost for Flat {
    fn dim(&self) -> usize {
        self.n
    }
    fn cost(&self, _x: &[f64]) -> f64 {
        1.0
    }
}

/// Hansen's sharp ridge `−x_1 + 100·‖x_{2..n} − ½‖`, shifted into the box: the
/// minimum is the middle of the face `x_1 = 1`, on the ridge's edge, where
/// CMA-ES contracts until a tolerance fires.
struct SharpRidge {
    n: usize,
}

impl BoxCost for SharpRidge {
    fn dim(&self) -> usize {
        self.n
    }
    fn cost(&self, x: &[f64]) -> f64 {
        let off: f64 = x[1..].iter().map(|v| (v - 0.5).powi(2)).sum();
        -x[0] + 100.0 * off.sqrt()
    }
}

/// A bowl whose floor (1, at the corner `(0.9, …)`) draws CMA-ES away
/// from a better, thin slab `x_1 ∈ [0.28, 0.30]` beside the start, where
/// the cost is `½ + ‖x_{2..n} − 0.3‖²`: a sample that lands in the slab
/// is the run's best, and the distribution, pulled to the floor, forgets it.
struct SlabBesideABowl {
    n: usize,
}

impl BoxCost for SlabBesideABowl {
    fn dim(&self) -> usize {
        self.n
    }
    fn cost(&self, x: &[f64]) -> f64 {
        if (0.28..=0.30).contains(&x[0]) {
            return 0.5 + x[1..].iter().map(|v| (v - 0.3).powi(2)).sum::<f64>();
        }
        1.0 + x.iter().map(|v| (v - 0.9).powi(2)).sum::<f64>()
    }
}

/// `recall` makes the same run as `orthogonal` until it takes the mean back
/// to a forgotten best point. On the slab beside the bowl it does so, and
/// can then improve on that point, which `orthogonal`, converged on the
/// bowl's floor, does not. On a sphere it never fires: the runs are the
/// same, bit for bit.
#[test]
fn recall_returns_to_a_forgotten_best_point_and_is_orthogonal_otherwise() {
    let with = |strategy, obj: &dyn BoxCost, seed| {
        let mut s = settings(
            OptimizerKind::CmaesNoRestart,
            600,
            seed,
            vec![0.4; obj.dim()],
        );
        s.strategy = Some(strategy);
        let (seen, out) = run(obj, &s);
        check_invariants(&s, &seen, &out);
        (seen, out)
    };
    let slab = SlabBesideABowl { n: 4 };
    let (mut recalled, mut improved) = (Vec::new(), 0);
    for seed in [1, 2, 3, 4, 5, 7] {
        let (plain, plain_out) = with(CmaesStrategy::Orthogonal, &slab, seed);
        let (back, back_out) = with(CmaesStrategy::Recall, &slab, seed);
        let Some(split) = plain.iter().zip(&back).position(|(a, b)| a.x != b.x) else {
            assert_eq!(back_out.best_cost, plain_out.best_cost, "seed {seed}");
            continue;
        };
        recalled.push(seed);
        // Up to the recall, the same samples; the best point then was in
        // the slab.
        let best_before = plain[..split]
            .iter()
            .map(|t| t.cost)
            .fold(f64::INFINITY, f64::min);
        assert!(best_before < 1.0, "seed {seed}: recalled to {best_before}");
        if back_out.best_cost < best_before && back_out.best_cost < plain_out.best_cost {
            improved += 1;
        }
    }
    // It fires where it should, and (not always: a recall with a σ still
    // large may lose the slab again) finds better than both runs had.
    assert!(recalled.len() >= 4, "recall fired in {recalled:?} only");
    // a_resumed_run_continues_exactly resumes across this one's recall.
    assert!(recalled.contains(&7), "seed 7 did not recall");
    // A recalling run does not depend on the thread count either.
    let in_pool = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap_or_else(|e| panic!("pool: {e}"))
            .install(|| bits(&with(CmaesStrategy::Recall, &slab, 7).0))
    };
    assert_eq!(in_pool(1), in_pool(2));
    assert!(improved >= 1, "no recall improved on its point");
    let sphere = ShiftedSphere { c: vec![0.7; 6] };
    let (plain, _) = with(CmaesStrategy::Orthogonal, &sphere, 3);
    let (back, _) = with(CmaesStrategy::Recall, &sphere, 3);
    assert_eq!(bits(&plain), bits(&back));
}

/// `better` ends lower than `base` by more than `factor` on `obj` (from
/// `0.6` in every coordinate, `budget` evaluations, no restarts) for seeds
/// 1–3, and its run does not depend on the thread count.
fn assert_strategy_beats(
    obj: &dyn BoxCost,
    budget: usize,
    base: CmaesStrategy,
    better: CmaesStrategy,
    factor: f64,
) {
    let with = |strategy, seed| {
        let mut s = settings(
            OptimizerKind::CmaesNoRestart,
            budget,
            seed,
            vec![0.6; obj.dim()],
        );
        s.strategy = Some(strategy);
        let (seen, out) = run(obj, &s);
        check_invariants(&s, &seen, &out);
        (seen, out)
    };
    for seed in [1, 2, 3] {
        let (_, b) = with(base, seed);
        let (_, w) = with(better, seed);
        assert!(
            w.best_cost * factor < b.best_cost,
            "seed {seed}: {better} {} against {base} {}",
            w.best_cost,
            b.best_cost
        );
    }
    let in_pool = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap_or_else(|e| panic!("pool: {e}"))
            .install(|| bits(&with(better, 4).0))
    };
    assert_eq!(in_pool(1), in_pool(2));
}

/// `dd` learns per-coordinate scales in a few generations where `C`
/// needs many: on an axis-parallel ellipsoid it gets far lower than
/// `recall` (the same strategy without `D`) at the same budget, and its
/// run does not depend on the thread count.
#[test]
fn diagonal_decoding_learns_an_ellipsoids_scales_faster() {
    let obj = Ellipsoid {
        inner: ShiftedSphere::new(10),
    };
    assert_strategy_beats(&obj, 1500, CmaesStrategy::Recall, CmaesStrategy::Dd, 100.0);
}

/// An ellipsoid of condition 1e3 on axes that are not the coordinates'
/// (a Householder reflection of them): `Σ 10^(3 i/(n−1)) (H(x − c))_i²`.
struct RotatedEllipsoid {
    inner: ShiftedSphere,
}

impl BoxCost for RotatedEllipsoid {
    fn dim(&self) -> usize {
        self.inner.c.len()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        let n = self.dim();
        let d: Vec<f64> = x.iter().zip(&self.inner.c).map(|(a, b)| a - b).collect();
        // H = I − 2vvᵀ/‖v‖², v = (1, 2, …, n).
        let v: Vec<f64> = (1..=n).map(|i| i as f64).collect();
        let vd: f64 = v.iter().zip(&d).map(|(a, b)| a * b).sum();
        let vv: f64 = v.iter().map(|a| a * a).sum();
        (0..n)
            .map(|i| {
                let hd = d[i] - 2.0 * v[i] * vd / vv;
                10f64.powf(3.0 * i as f64 / (n - 1) as f64) * hd * hd
            })
            .sum()
    }
}

/// `model` proposes the step to its quadratic model's minimum once the
/// archive supports a full one: on a rotated ellipsoid, whose cost is that
/// model, it gets far lower than `dd` (the same strategy without
/// proposals) at the same budget, and its run does not depend on the
/// thread count.
#[test]
fn model_proposals_find_a_quadratics_minimum_sooner() {
    let obj = RotatedEllipsoid {
        inner: ShiftedSphere::new(8),
    };
    assert_strategy_beats(&obj, 800, CmaesStrategy::Dd, CmaesStrategy::Model, 1e6);
}

/// `model` marks its proposals, and only them: none before the archive
/// supports the full model, then the last evaluation of every generation.
/// No other strategy marks any.
#[test]
fn model_proposals_are_marked_one_per_generation() {
    let obj = RotatedEllipsoid {
        inner: ShiftedSphere::new(8),
    };
    let marked = |strategy| {
        let mut s = settings(OptimizerKind::CmaesNoRestart, 400, 1, vec![0.6; 8]);
        s.strategy = Some(strategy);
        let (seen, _) = run(&obj, &s);
        let marked: Vec<usize> = seen
            .iter()
            .filter(|t| t.proposal)
            .map(|t| t.index)
            .collect();
        marked
    };
    let lambda = Cmaes::default_lambda(8);
    let model = marked(CmaesStrategy::Model);
    assert!(model.len() > 10, "{model:?}");
    assert!(model.iter().all(|i| i % lambda == 0), "{model:?}");
    assert!(model.windows(2).all(|w| w[1] - w[0] == lambda), "{model:?}");
    // The budget ends within the last generation, before its proposal.
    assert_eq!(model.last().copied(), Some((400 - 1) / lambda * lambda));
    assert_eq!(marked(CmaesStrategy::Dd), Vec::<usize>::new());
}

/// The runs of a sequence: `(restart, reason, evaluations)` in order.
fn runs_of(seen: &[Trial]) -> Vec<(usize, Option<CmaesStop>, usize)> {
    let mut runs: Vec<(usize, Option<CmaesStop>, usize)> = Vec::new();
    for t in seen {
        match runs.last_mut() {
            Some(r) if r.0 == t.restart.index => r.2 += 1,
            _ => runs.push((t.restart.index, t.restart.reason, 1)),
        }
    }
    runs
}

#[test]
fn restart_criteria_fire_on_a_flat_function() {
    for kind in [OptimizerKind::IpopCmaes, OptimizerKind::BipopCmaes] {
        let s = settings(kind, 3000, 4, vec![0.5; 4]);
        let (seen, out) = run(&Flat { n: 4 }, &s);
        check_invariants(&s, &seen, &out);
        let runs = runs_of(&seen);
        assert!(runs.len() >= 3, "{kind}: {runs:?}");
        // Run k follows run k − 1, and each began for a reason.
        for (k, r) in runs.iter().enumerate() {
            assert_eq!(r.0, k, "{kind}: {runs:?}");
            assert_eq!(r.1.is_some(), k > 0, "{kind}: {runs:?}");
        }
        // Flat in every generation: at the default λ the flat-fitness rule
        // stops the first run after FLAT_GENERATIONS generations, before
        // TolFun's history of 10 + ⌈30n/λ⌉ = 25 fills; larger populations
        // have shorter histories and TolFun fires first (a small BIPOP run
        // may hit its budget first).
        assert_eq!(runs[1].1, Some(CmaesStop::FlatFitness), "{kind}: {runs:?}");
        assert!(
            runs[1..].iter().all(|r| matches!(
                r.1,
                Some(CmaesStop::FlatFitness | CmaesStop::TolFun | CmaesStop::SmallBudget)
            )),
            "{kind}: {runs:?}"
        );
        assert_eq!(out.stop, Stop::BudgetExhausted, "{kind}");
        assert_eq!(
            out.evaluations, 3000,
            "{kind}: restarts use the whole budget"
        );
    }
    // Without restarts the same criterion ends the run.
    let s = settings(OptimizerKind::CmaesNoRestart, 3000, 4, vec![0.5; 4]);
    let (seen, out) = run(&Flat { n: 4 }, &s);
    assert_eq!(out.stop, Stop::Converged);
    let lambda = Cmaes::default_lambda(4);
    assert_eq!(seen.len(), 1 + FLAT_GENERATIONS * lambda);
    assert!(seen.iter().all(|t| t.restart == Restart::default()));
}

#[test]
fn restart_criteria_fire_on_a_sharp_ridge() {
    let obj = SharpRidge { n: 6 };
    let s = settings(OptimizerKind::IpopCmaes, 20_000, 2, vec![0.3; 6]);
    let (seen, out) = run(&obj, &s);
    check_invariants(&s, &seen, &out);
    let runs = runs_of(&seen);
    assert!(runs.len() >= 2, "{runs:?}");
    // The first run converged onto the face: a convergence criterion, not
    // the flat-fitness rule (the ridge is never flat).
    let first = runs[1].1.expect("a reason");
    assert!(
        matches!(
            first,
            CmaesStop::TolFun
                | CmaesStop::TolFunHist
                | CmaesStop::TolX
                | CmaesStop::ConditionCov
                | CmaesStop::NoEffectAxis
                | CmaesStop::NoEffectCoord
                | CmaesStop::Stagnation
        ),
        "{runs:?}"
    );
    // The minimum −1 at (1, ½, …) was found before the first restart.
    let first_run_best = seen[..runs[0].2]
        .iter()
        .map(|t| t.cost)
        .fold(f64::INFINITY, f64::min);
    assert!(first_run_best < -1.0 + 1e-6, "{first_run_best}");
}

/// A cost that records, for each batch CMA-ES asks for, the run it is of and
/// its size: the population of each run.
struct Recorder {
    restart: std::sync::Mutex<Restart>,
    batches: std::sync::Mutex<Vec<(usize, usize)>>,
}

impl argmin::core::CostFunction for Recorder {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, _x: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        Ok(1.0)
    }
}

impl RacingCost for Recorder {
    fn race_cost(&self, xs: &[Vec<f64>], _race: &Race) -> Result<Vec<f64>, argmin::core::Error> {
        let r = self.restart.lock().unwrap_or_else(|e| e.into_inner()).index;
        self.batches
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((r, xs.len()));
        Ok(vec![1.0; xs.len()])
    }
    fn restarted(&self, restart: Restart) {
        *self.restart.lock().unwrap_or_else(|e| e.into_inner()) = restart;
    }
}

/// `(λ, evaluations)` of each run of `regime` on a flat cost in 5-D.
fn populations(regime: Restarts, iters: u64) -> Vec<(usize, usize)> {
    use argmin::core::Executor;
    let rec = Recorder {
        restart: std::sync::Mutex::new(Restart::default()),
        batches: std::sync::Mutex::new(Vec::new()),
    };
    let solver = Cmaes::new(vec![0.5; 5], 0.3, 9)
        .unwrap_or_else(|e| panic!("{e}"))
        .with_restarts(regime);
    let res = Executor::new(rec, solver)
        .configure(|s| s.max_iters(iters))
        .ctrlc(false)
        .run()
        .unwrap_or_else(|e| panic!("{e}"));
    let rec = res.problem.problem.expect("problem");
    let batches = rec.batches.into_inner().unwrap_or_else(|e| e.into_inner());
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut last = usize::MAX;
    for (r, size) in batches {
        if r != last {
            assert_eq!(r, runs.len(), "runs in order");
            runs.push((size, 0));
            last = r;
        }
        let run = runs.last_mut().expect("a run");
        assert_eq!(run.0, size, "one λ per run");
        run.1 += size;
    }
    runs
}

#[test]
fn ipop_doubles_the_population_at_each_restart() {
    let runs = populations(Restarts::Ipop, 150);
    assert!(runs.len() >= 4, "{runs:?}");
    let lambda = Cmaes::default_lambda(5);
    for (k, (l, _)) in runs.iter().enumerate() {
        assert_eq!(*l, lambda << k, "{runs:?}");
    }
}

#[test]
fn bipop_alternates_large_and_small_runs_by_the_evaluations_used() {
    let runs = populations(Restarts::Bipop, 600);
    let lambda = Cmaes::default_lambda(5);
    assert!(runs.len() >= 6, "{runs:?}");
    assert_eq!(runs[0].0, lambda);
    // Replay the rule: the first run counts as large; a restart is small
    // while the small runs have used fewer evaluations than the large ones,
    // and a large one doubles the latest large population.
    let (mut large, mut small, mut large_lambda) = (runs[0].1, 0, lambda);
    let (mut smalls, mut larges) = (0, 0);
    for &(l, evals) in &runs[1..] {
        if small < large {
            // λ_def·(½·λ_large/λ_def)^{U²} lies between λ_def and ½·λ_large.
            let (lo, hi) = (lambda.min(large_lambda / 2), lambda.max(large_lambda / 2));
            assert!(l >= lo.max(2) && l <= hi, "small λ {l}: {runs:?}");
            small += evals;
            smalls += 1;
        } else {
            large_lambda *= 2;
            assert_eq!(l, large_lambda, "{runs:?}");
            large += evals;
            larges += 1;
        }
    }
    assert!(smalls >= 2 && larges >= 2, "{runs:?}");
}

#[test]
fn restarts_stay_in_budget_and_do_not_depend_on_the_thread_count() {
    let obj = SharpRidge { n: 5 };
    for kind in [
        OptimizerKind::IpopCmaes,
        OptimizerKind::BipopCmaes,
        OptimizerKind::LqCmaes,
    ] {
        let s = settings(kind, 6000, 11, vec![0.7; 5]);
        let mut outs = Vec::new();
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap_or_else(|e| panic!("pool: {e}"));
            let (seen, out) = pool.install(|| run(&obj, &s));
            check_invariants(&s, &seen, &out);
            assert!(out.evaluations <= 6000);
            assert!(runs_of(&seen).len() >= 2, "{kind}: no restart to test");
            let tags: Vec<Restart> = seen.iter().map(|t| t.restart).collect();
            outs.push((bits(&seen), tags, out));
        }
        assert_eq!(outs[0], outs[1], "{kind}: thread count changed the run");
    }
}

#[test]
fn a_warm_start_continues_from_the_stored_state() {
    let obj = ShiftedSphere::new(8);
    let first = settings(OptimizerKind::CmaesNoRestart, 400, 1, vec![0.5; 8]);
    let (_, done) = run(&obj, &first);
    let state = done.cmaes.clone().expect("a CMA-ES run leaves its state");
    assert!(
        state.sigma < 0.1,
        "the first run contracted: σ {}",
        state.sigma
    );
    // The resumed solver starts at the stored mean, σ and covariance.
    let resumed =
        Cmaes::resume(&state, 0.3, 2, Cmaes::DEFAULT_STRATEGY).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(resumed.mean(), state.mean.as_slice());
    assert_eq!(resumed.sigma(), state.sigma);
    assert_eq!(resumed.snapshot(), state);
    // Through minimize: the stored best first, then the stored distribution.
    let mut warm = settings(OptimizerKind::CmaesNoRestart, 200, 2, done.best_x.clone());
    warm.warm = Some(state.clone());
    let (seen, out) = run(&obj, &warm);
    check_invariants(&warm, &seen, &out);
    assert_eq!(seen[0].x, done.best_x);
    assert!(out.best_cost <= done.best_cost);
    // Continuing beats starting over from the same point with σ0 at the
    // same small budget.
    let cold = settings(OptimizerKind::CmaesNoRestart, 200, 2, done.best_x.clone());
    let (_, fresh) = run(&obj, &cold);
    assert!(
        out.best_cost < fresh.best_cost,
        "warm {} vs fresh {}",
        out.best_cost,
        fresh.best_cost
    );
    // Its first generation is sampled around the stored mean with the
    // stored σ: far closer to it than σ0 = 0.3 would put it.
    let spread = seen[1..=state.lambda]
        .iter()
        .map(|t| {
            t.x.iter()
                .zip(&state.mean)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0f64, f64::max);
    assert!(spread < 10.0 * state.sigma, "{spread} vs σ {}", state.sigma);
}

#[test]
fn a_bad_warm_state_is_refused_naming_the_field() {
    let obj = ShiftedSphere::new(3);
    let (_, done) = run(
        &obj,
        &settings(OptimizerKind::CmaesNoRestart, 60, 1, vec![0.5; 3]),
    );
    let good = done.cmaes.expect("state");
    let mut s = settings(OptimizerKind::Cmaes, 60, 1, vec![0.5; 3]);
    for (field, bad) in [
        ("mean", {
            let mut b = good.clone();
            b.mean.push(0.5);
            b
        }),
        ("sigma", {
            let mut b = good.clone();
            b.sigma = -1.0;
            b
        }),
        ("cov", {
            let mut b = good.clone();
            b.cov[1][2] = f64::NAN;
            b
        }),
    ] {
        s.warm = Some(bad);
        let e = minimize(&obj, &s, &mut |_| {}, &AtomicBool::new(false))
            .expect_err("refused")
            .to_string();
        assert!(e.contains(&format!("optimizer state.{field}")), "{e}");
    }
}

// ---- per-generation checkpoints ----

/// Collects the evaluations and the checkpoints of a run; with `stop_after`,
/// sets `cancel` once that many checkpoints were taken (an interruption
/// after a generation, as a killed worker's last checkpoint).
struct Collect<'a> {
    /// Evaluations done before this run started: those of the checkpoint it
    /// resumes from, which a checkpoint's count includes.
    before: usize,
    seen: Vec<Trial>,
    checkpoints: Vec<Checkpoint>,
    stop_after: Option<usize>,
    cancel: &'a AtomicBool,
}

impl Observer for Collect<'_> {
    fn evaluated(&mut self, trial: &Trial) {
        self.seen.push(trial.clone());
    }
    fn generation(&mut self, checkpoint: &Checkpoint) {
        // Each checkpoint follows every evaluation it counts.
        assert_eq!(checkpoint.evaluations, self.before + self.seen.len());
        // Through the store's format: JSON and back, every bit kept.
        let text = serde_json::to_string(checkpoint).expect("a checkpoint serialises");
        let back: Checkpoint = serde_json::from_str(&text).expect("and reads back");
        assert_eq!(&back, checkpoint);
        self.checkpoints.push(back);
        if self.stop_after == Some(self.checkpoints.len()) {
            self.cancel.store(true, Ordering::SeqCst);
        }
    }
}

impl<'a> Collect<'a> {
    fn new(resume: Option<&Checkpoint>, stop_after: Option<usize>, cancel: &'a AtomicBool) -> Self {
        Self {
            before: resume.map_or(0, |c| c.evaluations),
            seen: Vec::new(),
            checkpoints: Vec::new(),
            stop_after,
            cancel,
        }
    }
}

fn run_from<O: BoxCost + ?Sized>(
    obj: &O,
    s: &Settings,
    resume: Option<&Checkpoint>,
    stop_after: Option<usize>,
) -> (Vec<Trial>, Vec<Checkpoint>, Outcome) {
    let cancel = AtomicBool::new(false);
    let mut c = Collect::new(resume, stop_after, &cancel);
    let out = minimize_from(obj, s, &mut c, &cancel, resume)
        .unwrap_or_else(|e| panic!("{} failed: {e}", s.kind));
    (c.seen, c.checkpoints, out)
}

/// A run stopped after k generations and resumed from its last checkpoint
/// makes exactly the evaluations, checkpoints and outcome of the run that
/// was never stopped: every optimiser that checkpoints, with racing (the
/// staged cost) and through CMA-ES's restarts (the flat cost; IPOP, BIPOP's
/// small and large runs), lq-CMA-ES with its surrogate's archive.
#[test]
fn a_resumed_run_continues_exactly() {
    let staged = Stages::new(4, 3, true);
    let flat = Flat { n: 3 };
    let ridge = SharpRidge { n: 3 };
    // `recall` recalls in this run (seed 7); `model`, the default strategy,
    // recalls too and has its diagonal and its model's archive (full after
    // about 40 evaluations in 4 dimensions) to restore, `dd` its diagonal.
    let slab = SlabBesideABowl { n: 4 };
    let cases: [(&dyn BoxCost, OptimizerKind, usize, Option<CmaesStrategy>); 14] = [
        (&staged, OptimizerKind::Cmaes, 400, None),
        (&slab, OptimizerKind::CmaesNoRestart, 600, None),
        (
            &slab,
            OptimizerKind::CmaesNoRestart,
            600,
            Some(CmaesStrategy::Dd),
        ),
        (
            &slab,
            OptimizerKind::CmaesNoRestart,
            600,
            Some(CmaesStrategy::Recall),
        ),
        (&staged, OptimizerKind::LqCmaes, 300, None),
        (&ridge, OptimizerKind::LqCmaes, 600, None),
        (&staged, OptimizerKind::De, 400, None),
        (&staged, OptimizerKind::Random, 200, None),
        (&staged, OptimizerKind::CmaesNoRestart, 300, None),
        (&flat, OptimizerKind::IpopCmaes, 1500, None),
        (&flat, OptimizerKind::BipopCmaes, 1500, None),
        (&ridge, OptimizerKind::BipopCmaes, 4000, None),
        (&ridge, OptimizerKind::De, 600, None),
        (&flat, OptimizerKind::CmaesNoRestart, 1000, None),
    ];
    for (obj, kind, budget, strategy) in cases {
        let mut s = settings(kind, budget, 7, vec![0.4; obj.dim()]);
        if strategy.is_some() {
            s.strategy = strategy;
        }
        let (full, checkpoints, out) = run_from(obj, &s, None, None);
        check_invariants(&s, &full, &out);
        assert!(
            checkpoints.len() >= 4,
            "{kind}: {} checkpoints",
            checkpoints.len()
        );
        if kind.restarts().is_some_and(|r| r != Restarts::None) && budget >= 1500 {
            assert!(
                runs_of(&full).len() >= 3,
                "{kind}: restarts to resume across"
            );
        }
        let n = checkpoints.len();
        for k in [1, 2, n / 2, n - 1, n] {
            // Stopped after k checkpoints, as a killed run leaves it…
            let (first, _, cut) = run_from(obj, &s, None, Some(k));
            let last = &checkpoints[k - 1];
            assert!(first.len() >= last.evaluations, "{kind}");
            // …and resumed from the k-th.
            let (rest, later, resumed) = run_from(obj, &s, Some(last), None);
            let mut joined = full[..last.evaluations].to_vec();
            joined.extend(rest);
            assert_eq!(
                bits(&joined),
                bits(&full),
                "{kind}: from checkpoint {k}/{n}"
            );
            assert_eq!(later, checkpoints[k..], "{kind}: checkpoints after {k}");
            assert_eq!(
                (
                    resumed.best_x.clone(),
                    resumed.best_cost.to_bits(),
                    resumed.best_index
                ),
                (out.best_x.clone(), out.best_cost.to_bits(), out.best_index),
                "{kind}"
            );
            assert_eq!(resumed.evaluations, out.evaluations, "{kind}");
            assert_eq!(resumed.stop, out.stop, "{kind}");
            assert_eq!(resumed.cmaes, out.cmaes, "{kind}");
            assert!(cut.evaluations <= out.evaluations);
        }
    }
}

/// A cost that sets `cancel` during its `at`-th evaluation, as a shutdown
/// arriving in the middle of a generation.
struct CancelAt<'a> {
    inner: &'a dyn BoxCost,
    at: usize,
    calls: AtomicUsize,
    cancel: &'a AtomicBool,
}

impl BoxCost for CancelAt<'_> {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        if self.calls.fetch_add(1, Ordering::SeqCst) + 1 == self.at {
            self.cancel.store(true, Ordering::SeqCst);
        }
        self.inner.cost(x)
    }
}

/// A generation cut short by cancel (its remaining candidates were never
/// flown) writes no checkpoint: every checkpoint a cancelled run gave is one
/// the uninterrupted run gave too, so a run resumed from the last of them
/// is exact.
#[test]
fn a_generation_cut_short_by_cancel_writes_no_checkpoint() {
    let sphere = ShiftedSphere::new(4);
    for kind in [
        OptimizerKind::Cmaes,
        OptimizerKind::LqCmaes,
        OptimizerKind::De,
    ] {
        let s = settings(kind, 300, 5, vec![0.3; 4]);
        let (_, all, _) = run_from(&sphere, &s, None, None);
        // Serial evaluations, so that "the 40th" is one point of one batch.
        let cancel = AtomicBool::new(false);
        let cut = CancelAt {
            inner: &sphere,
            at: 40,
            calls: Default::default(),
            cancel: &cancel,
        };
        let mut c = Collect::new(None, None, &cancel);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let out = pool.install(|| minimize_from(&cut, &s, &mut c, &cancel, None).unwrap());
        assert_eq!(out.stop, Stop::Cancelled, "{kind}");
        assert!(
            !c.checkpoints.is_empty(),
            "{kind}: checkpoints before the cancel"
        );
        assert_eq!(c.checkpoints, all[..c.checkpoints.len()], "{kind}");
        let last = c.checkpoints.last().unwrap();
        assert!(
            last.evaluations < 40,
            "{kind}: {} evaluations",
            last.evaluations
        );
    }
}

/// Nelder–Mead, PSO, SA and the front solvers cannot resume: they take no
/// checkpoint, and a checkpoint of another optimiser or dimension is refused.
#[test]
fn checkpoints_of_other_runs_are_refused() {
    let obj = ShiftedSphere::new(3);
    for kind in [
        OptimizerKind::NelderMead,
        OptimizerKind::Pso,
        OptimizerKind::Sa,
        OptimizerKind::Nsga2,
    ] {
        assert!(!kind.resumes());
        let (seen, checkpoints, _) =
            run_from(&obj, &settings(kind, 200, 1, vec![0.5; 3]), None, None);
        assert!(!seen.is_empty());
        assert!(checkpoints.is_empty(), "{kind}");
    }
    let s = settings(OptimizerKind::Cmaes, 200, 1, vec![0.5; 3]);
    let (_, checkpoints, _) = run_from(&obj, &s, None, None);
    let cancel = AtomicBool::new(false);
    let de = settings(OptimizerKind::De, 200, 1, vec![0.5; 3]);
    let err = minimize_from(
        &obj,
        &de,
        &mut |_: &Trial| {},
        &cancel,
        Some(&checkpoints[1]),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("optimizer cmaes"), "{err}");
    let four = ShiftedSphere::new(4);
    let s4 = settings(OptimizerKind::Cmaes, 200, 1, vec![0.5; 4]);
    let err = minimize_from(
        &four,
        &s4,
        &mut |_: &Trial| {},
        &cancel,
        Some(&checkpoints[1]),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("3 dimensions"), "{err}");
}

// ---- lq-CMA-ES ----

/// Evaluations until a cost below `target` (the budget + 1 if never); the
/// run is cancelled there.
fn evaluations_to(obj: &dyn BoxCost, kind: OptimizerKind, seed: u64, target: f64) -> usize {
    let budget = 20_000;
    let s = settings(kind, budget, seed, vec![0.5; obj.dim()]);
    let cancel = AtomicBool::new(false);
    let mut reached = None;
    let mut on_eval = |t: &Trial| {
        if t.cost < target && reached.is_none() {
            reached = Some(t.index + 1);
            cancel.store(true, Ordering::SeqCst);
        }
    };
    minimize(obj, &s, &mut on_eval, &cancel).unwrap_or_else(|e| panic!("{kind}: {e}"));
    reached.unwrap_or(budget + 1)
}

/// Median over seeds 1–5 of lq-cmaes's evaluations to `target`, divided by
/// cmaes's.
fn lq_ratio(obj: &dyn BoxCost, target: f64) -> f64 {
    let mut ratios: Vec<f64> = (1..=5)
        .map(|seed| {
            let lq = evaluations_to(obj, OptimizerKind::LqCmaes, seed, target);
            let cma = evaluations_to(obj, OptimizerKind::Cmaes, seed, target);
            eprintln!("seed {seed}: lq-cmaes {lq}, cmaes {cma} evaluations to {target:e}");
            lq as f64 / cma as f64
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    ratios[2]
}

#[test]
fn lq_cmaes_needs_far_fewer_evaluations_on_a_10d_ellipsoid() {
    let obj = Ellipsoid {
        inner: ShiftedSphere::new(10),
    };
    let ratio = lq_ratio(&obj, 1e-8);
    assert!(ratio < RATIO_ELLIPSOID, "median ratio {ratio}");
}

#[test]
fn lq_cmaes_needs_fewer_evaluations_on_a_10d_rosenbrock() {
    let ratio = lq_ratio(&RosenbrockBox { n: 10 }, 1e-6);
    assert!(ratio < RATIO_ROSENBROCK, "median ratio {ratio}");
}

/// The most lq-cmaes may need, as a share of cmaes's evaluations, as the
/// median over seeds 1–5. Measured when set: 0.10 on the ellipsoid (552 to
/// 612 against 5604 to 5889; the paper reports about a tenth in 10-D) and
/// 0.21 on Rosenbrock (seeds from 0.10 to 0.60). A surrogate that ranked
/// nothing would make cmaes's runs, a ratio of 1.
const RATIO_ELLIPSOID: f64 = 0.25;
const RATIO_ROSENBROCK: f64 = 0.5;

/// Every true evaluation lq-CMA-ES asks for is exact, even on a staged cost
/// that could race: its model is fitted to them.
#[test]
fn lq_cmaes_never_races() {
    let s = settings(OptimizerKind::LqCmaes, 300, 3, vec![0.6; 6]);
    let raced = Stages::new(6, 10, true);
    let truth = Stages::new(6, 10, false);
    let (seen, _) = run(&raced, &s);
    for t in &seen {
        assert_eq!(t.cost.to_bits(), truth.cost(&t.x).to_bits(), "{}", t.index);
    }
}

#[test]
fn the_cmaes_kinds_are_those_that_take_a_strategy() {
    assert_eq!(
        OptimizerKind::cmaes_names(),
        "cmaes, ipop-cmaes, bipop-cmaes, cmaes-no-restart, lq-cmaes"
    );
}
