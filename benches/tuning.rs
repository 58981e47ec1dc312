//! Tuning benchmarks on `objectives/paper.json` (plain main, not criterion:
//! each measurement is a whole optimisation run).
//!
//! ```text
//! cargo bench --bench tuning -- throughput   # evaluations/s, 1 and 2 threads, scalar and 4 lanes (a candidate at a time, the batch together)
//! cargo bench --bench tuning -- quality      # CMA-ES vs random, budget 2000, 5 seeds
//! cargo bench --bench tuning -- robust       # robust vs paper wall time; racing on vs off
//! cargo bench --bench tuning -- pareto       # NSGA-II vs random on pareto.json, 5 seeds; bookkeeping share
//! cargo bench --bench tuning                 # all four
//! cargo bench --bench tuning -- sigma paper asmc   # CMA-ES σ0 × restart regime, 5 seeds (not in "all")
//! cargo bench --bench tuning -- surrogate paper asmc   # lq-cmaes vs cmaes, 5 seeds (not in "all")
//! cargo bench --bench tuning -- fallback     # validation with fallbacks vs the best alone, paper and robust (not in "all")
//! ```
//!
//! `fallback` runs `tune` at a budget of 600 (seeds 1–3) on `paper` and
//! `robust`, then times, alternately and three times each, the held-out
//! validation of the optimiser's best alone and the validation with its
//! fallbacks (the earlier incumbents, tried until one passes), and reports
//! the medians, their ratio and the fallbacks' share of the whole run.
//!
//! `surrogate` runs `lq-cmaes` and `cmaes` (σ0 = 1/6, IPOP) at a budget of
//! 2000 per seed, one after the other in the same process, and reports the
//! best after 500 and 2000 evaluations (neither reads its budget before it
//! ends: the first 500 evaluations of a run of 2000 are a run of 500) and
//! each run's wall and CPU time. `QUADTUNE_BENCH_SEEDS` narrows the seeds.
//!
//! `sigma` runs CMA-ES for σ0 ∈ {0.1, 1/6, 0.25, 0.3} with IPOP, BIPOP and
//! no restarts at a budget of 2000 and reports the best cost after 500 and
//! after 2000 evaluations of the same run (CMA-ES never reads its budget, so
//! the first 500 evaluations of a run of 2000 are a run of 500). Where no
//! restart happened the three regimes are the same run (the same random
//! numbers up to the first restart) and it is run once. About an hour of
//! CPU per objective; `QUADTUNE_BENCH_SIGMAS=0.1,0.3` and
//! `QUADTUNE_BENCH_SEEDS=1,2,3` narrow the grid.
//!
//! `quality` takes about ten minutes on two cores, `robust` and `pareto`
//! about as long; each prints one line per run and a Markdown table of
//! medians.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use quadtune::optim::pareto::front::Archive;
use quadtune::optim::pareto::{BoxCosts, Costs, minimize_multi};
use quadtune::optim::{BoxCost, OptimizerKind, Settings, Trial, Until, minimize};
use quadtune::sim::Lanes;
use quadtune::tune::objective::{Heat, Raced, builtin};
use quadtune::tune::{Objective, TuneOptions, tune};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

fn shipped(name: &str) -> Objective {
    Objective::from_json(builtin(name).expect("shipped")).expect("valid")
}

fn paper() -> Objective {
    shipped("paper")
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// How a batch is flown: the lane width, and whether the batch's
/// candidates fly together (`Objective::evaluate_many`, as a tuning run
/// does) or one at a time (`evaluate` of each, in parallel).
type Mode = (Lanes, bool);

/// Evaluations per second of a batch of `size` candidates near the start
/// gains (the kind an optimiser evaluates once it has found the basin), in
/// a pool of `threads` threads, for each of `modes`: they take turns within
/// each repetition, so that they are measured side by side. Medians of
/// `reps` repetitions, in the order of `modes`.
fn throughput(
    objective: &Objective,
    size: usize,
    threads: usize,
    modes: &[Mode],
    reps: usize,
) -> Vec<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let x0 = objective.space.unit_of(&objective.start);
    let batch: Vec<_> = (0..size)
        .map(|_| {
            let x: Vec<f64> = x0
                .iter()
                .map(|v| (v + rng.random_range(-0.03..0.03)).clamp(0.0, 1.0))
                .collect();
            objective.space.apply(&objective.start, &x)
        })
        .collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    // Untimed: the first evaluation records the flights' measurement
    // errors (`Objective`'s recorded noise), which every later one replays.
    std::hint::black_box(objective.evaluate(&batch[0], None));
    let order: Vec<usize> = (0..objective.runs.len()).collect();
    let mut rates = vec![Vec::new(); modes.len()];
    let mut costs_of = vec![Vec::new(); modes.len()];
    for _ in 0..reps {
        for (k, &(lanes, together)) in modes.iter().enumerate() {
            let mut objective = objective.clone();
            objective.lanes = lanes;
            let t = Instant::now();
            let costs: Vec<f64> = pool.install(|| {
                if together {
                    let all = Until::Above(f64::INFINITY);
                    let candidates = batch.iter().map(|g| (*g, all, Heat::default())).collect();
                    objective
                        .evaluate_many(candidates, &order, &AtomicBool::new(false))
                        .into_iter()
                        .map(|r| match r {
                            Some(Raced::Complete(e)) => e.cost,
                            other => panic!("an unbounded race completes: {other:?}"),
                        })
                        .collect()
                } else {
                    batch
                        .par_iter()
                        .map(|g| objective.evaluate(g, None).cost)
                        .collect()
                }
            });
            assert!(costs.iter().all(|c| c.is_finite()));
            rates[k].push(batch.len() as f64 / t.elapsed().as_secs_f64());
            costs_of[k] = costs;
        }
    }
    assert!(
        costs_of.windows(2).all(|w| w[0] == w[1]),
        "the modes gave different costs"
    );
    rates.iter_mut().map(|r| median(r)).collect()
}

fn run_throughput() {
    let modes = [
        (Lanes::One, true),
        (Lanes::Four, false),
        (Lanes::Four, true),
    ];
    for (name, size, reps) in [("paper", 16, 5), ("robust", 4, 3)] {
        let objective = shipped(name);
        println!(
            "## Throughput on objectives/{name}.json (evaluations/s, median of {reps} batches of {size}, side by side)\n"
        );
        println!(
            "| threads | scalar | 4 lanes, a candidate at a time | 4 lanes, the batch together | lanes / scalar |\n|---|---|---|---|---|"
        );
        let mut scalar = Vec::new();
        for threads in [1, 2] {
            let r = throughput(&objective, size, threads, &modes, reps);
            println!(
                "| {threads} | {:.1} | {:.1} | {:.1} | {:.2}× |",
                r[0],
                r[1],
                r[2],
                r[2] / r[0]
            );
            scalar.push(r[0]);
        }
        println!(
            "\nspeed-up 2 vs 1 thread (scalar): {:.2}×\n",
            scalar[1] / scalar[0]
        );
    }
}

fn run_quality() {
    let objective = paper();
    let seeds = [1u64, 2, 3, 4, 5];
    let mut rows = Vec::new();
    for kind in [OptimizerKind::Cmaes, OptimizerKind::Random] {
        let mut costs = Vec::new();
        let mut times = Vec::new();
        let mut baseline = f64::NAN;
        for &seed in &seeds {
            let options = TuneOptions::new(kind, 2000, seed);
            let t = Instant::now();
            let out = tune(&objective, &options, &mut |_| {}, &AtomicBool::new(false))
                .expect("tuning run");
            let secs = t.elapsed().as_secs_f64();
            baseline = out.baseline_cost;
            println!(
                "{kind} seed {seed}: best {:.4e} (baseline {:.4e}, {:+.1} %), {} evaluations, {secs:.1} s",
                out.optimiser_best_cost(),
                out.baseline_cost,
                -100.0 * (1.0 - out.optimiser_best_cost() / out.baseline_cost),
                out.evaluations
            );
            costs.push(out.optimiser_best_cost());
            times.push(secs);
        }
        rows.push((kind, median(&mut costs), baseline, median(&mut times)));
    }
    println!("\n## Budget 2000 on objectives/paper.json, median over seeds 1–5\n");
    println!(
        "| optimiser | median best cost | vs paper gains | median wall time |\n|---|---|---|---|"
    );
    for (kind, best, baseline, secs) in rows {
        println!(
            "| {kind} | {best:.4e} | {:+.1} % | {secs:.1} s |",
            -100.0 * (1.0 - best / baseline)
        );
    }
}

/// CPU seconds this process has used (user and system, every thread):
/// unlike wall time, hardly inflated by other work on a shared machine.
fn cpu_secs() -> f64 {
    // SAFETY: getrusage writes the struct it is given and nothing else.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// One whole `tune` run (search and validation, as the CLI makes it).
#[derive(Clone, Copy)]
struct Timed {
    secs: f64,
    cpu: f64,
    best: f64,
    /// Flights flown in the search (racing flies fewer).
    flown: usize,
    passed: bool,
}

fn timed_run(objective: &Objective, seed: u64) -> Timed {
    let options = TuneOptions::new(OptimizerKind::Cmaes, 600, seed);
    let (t, c) = (Instant::now(), cpu_secs());
    let out = tune(objective, &options, &mut |_| {}, &AtomicBool::new(false)).expect("tuning run");
    let (secs, cpu) = (t.elapsed().as_secs_f64(), cpu_secs() - c);
    let flown = out
        .history
        .iter()
        .map(|r| r.parts.iter().filter(|p| !p.is_nan()).count())
        .sum();
    Timed {
        secs,
        cpu,
        best: out.best_cost,
        flown,
        passed: out.validation.passed,
    }
}

/// The robust-tuning targets: `tune robust` at budget 600 within 4× the
/// wall time of `tune paper` at 600, and racing changing the median best
/// cost over 3 seeds by at most 5 %. The three runs of a seed run back to
/// back, so that the machine's load falls on all of them alike.
fn run_robust() {
    let paper = paper();
    let raced = shipped("robust");
    let mut unraced = shipped("robust");
    unraced.file.early_stop = false;
    let names = ["`tune paper`", "`tune robust`", "`tune robust`, racing off"];
    let mut rows: Vec<[Timed; 3]> = Vec::new();
    for seed in [1u64, 2, 3] {
        let row = [
            timed_run(&paper, seed),
            timed_run(&raced, seed),
            timed_run(&unraced, seed),
        ];
        for (name, r) in names.iter().zip(row) {
            println!(
                "{name} seed {seed}: {:.1} s ({:.1} CPU s), best {:.4e}, {} flights flown, validation {}",
                r.secs,
                r.cpu,
                r.best,
                r.flown,
                if r.passed { "passed" } else { "FAILED" }
            );
        }
        rows.push(row);
    }
    let col = |k: usize, f: fn(&Timed) -> f64| -> f64 {
        median(&mut rows.iter().map(|r| f(&r[k])).collect::<Vec<_>>())
    };
    let secs = |r: &Timed| r.secs;
    let cpu = |r: &Timed| r.cpu;
    let best = |r: &Timed| r.best;
    let flown = |r: &Timed| r.flown as f64;
    println!(
        "\n## Budget 600, CMA-ES, seeds 1–3 (median); robust flies {} flights per full evaluation\n",
        raced.runs.len()
    );
    println!(
        "| run | wall time | CPU time | best cost | flights flown | validation passed |\n|---|---:|---:|---:|---:|---:|"
    );
    for (k, name) in names.iter().enumerate() {
        println!(
            "| {name} | {:.1} s | {:.1} s | {:.4e} | {:.0} | {} of 3 |",
            col(k, secs),
            col(k, cpu),
            col(k, best),
            col(k, flown),
            rows.iter().filter(|r| r[k].passed).count()
        );
    }
    println!(
        "\nrobust / paper wall time: {:.2}× (target ≤ 4), CPU time {:.2}×; racing on / off: wall {:.2}×, CPU {:.2}×, median best cost {:+.1} % (target within ±5 %)",
        col(1, secs) / col(0, secs),
        col(1, cpu) / col(0, cpu),
        col(1, secs) / col(2, secs),
        col(1, cpu) / col(2, cpu),
        100.0 * (col(1, best) / col(2, best) - 1.0)
    );
}

/// One trade-off run on `pareto.json` at budget 2000.
struct Front {
    secs: f64,
    hypervolume: f64,
    points: usize,
    /// Largest over smallest TV_att on the front.
    tv_span: f64,
}

fn front_run(objective: &Objective, optimizer: OptimizerKind, seed: u64) -> Front {
    let options = TuneOptions::new(optimizer, 2000, seed);
    let t = Instant::now();
    let out = tune(objective, &options, &mut |_| {}, &AtomicBool::new(false)).expect("tuning run");
    let secs = t.elapsed().as_secs_f64();
    let p = out.pareto.expect("a trade-off run has a front");
    let tv = p
        .metrics
        .iter()
        .position(|m| m.to_string() == "tv_att")
        .expect("pareto.json has tv_att");
    let tvs: Vec<f64> = p.points.iter().map(|q| q.objectives[tv]).collect();
    let (lo, hi) = tvs.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    Front {
        secs,
        hypervolume: p.hypervolume,
        points: p.points.len(),
        tv_span: hi / lo,
    }
}

/// ZDT1 in 24 dimensions (the size of `pareto.json`'s space): it costs
/// nanoseconds, so a run on it is the optimiser's own work.
struct Zdt1;

impl BoxCosts for Zdt1 {
    fn dim(&self) -> usize {
        24
    }
    fn objectives(&self) -> usize {
        2
    }
    fn costs(&self, x: &[f64]) -> Costs {
        let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / (x.len() - 1) as f64;
        Costs {
            values: vec![x[0], g * (1.0 - (x[0] / g).sqrt())],
            violation: 0.0,
        }
    }
}

/// The multi-objective bookkeeping of a budget-2000 NSGA-II run at
/// population 100 (the solver's non-dominated sorting and crowding, and the
/// run's archive with its hypervolume after every evaluation, as
/// `tune` keeps it), in seconds: the run on [`Zdt1`], whose evaluations
/// cost nothing, with every trial offered to an [`Archive`].
fn bookkeeping_secs() -> f64 {
    let settings = Settings::new(OptimizerKind::Nsga2, 2000, 1, vec![0.5; 24]);
    let mut secs = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let mut archive = Archive::new(vec![11.0, 11.0]);
        let mut hv = 0.0;
        minimize_multi(
            &Zdt1,
            &settings,
            &mut |trial| {
                archive.offer(trial.index, &trial.cost);
                hv = archive.hypervolume();
            },
            &AtomicBool::new(false),
        )
        .expect("zdt1 run");
        assert!(hv > 0.0);
        secs.push(t.elapsed().as_secs_f64());
    }
    median(&mut secs)
}

/// The trade-off targets: on `pareto.json` at budget 2000, NSGA-II's median
/// hypervolume (5 seeds) beats random search's, its fronts hold at least
/// 20 points spanning at least 10× in TV_att, and the bookkeeping costs
/// under 1 % of a run. The two runs of a seed run back to back.
fn run_pareto() {
    let objective = shipped("pareto");
    let kinds = [OptimizerKind::Nsga2, OptimizerKind::Random];
    let mut runs: Vec<Vec<Front>> = vec![Vec::new(), Vec::new()];
    for seed in 1..=5u64 {
        for (k, kind) in kinds.iter().enumerate() {
            let f = front_run(&objective, *kind, seed);
            println!(
                "{kind} seed {seed}: {:.1} s, hypervolume {:.4}, {} points, TV_att spans {:.1}x",
                f.secs, f.hypervolume, f.points, f.tv_span
            );
            runs[k].push(f);
        }
    }
    let col =
        |k: usize, f: fn(&Front) -> f64| median(&mut runs[k].iter().map(f).collect::<Vec<_>>());
    println!(
        "\n## pareto.json, budget 2000, seeds 1–5 (median; hypervolume against the start-derived reference)\n"
    );
    println!(
        "| optimiser | hypervolume | per seed | points | TV_att span | wall time |\n|---|---:|---|---:|---:|---:|"
    );
    for (k, kind) in kinds.iter().enumerate() {
        let per: Vec<String> = runs[k]
            .iter()
            .map(|f| format!("{:.3}", f.hypervolume))
            .collect();
        println!(
            "| {kind} | {:.4} | {} | {:.0} | {:.1}× | {:.1} s |",
            col(k, |f| f.hypervolume),
            per.join(", "),
            col(k, |f| f.points as f64),
            col(k, |f| f.tv_span),
            col(k, |f| f.secs)
        );
    }
    let fronts_ok = runs[0]
        .iter()
        .filter(|f| f.points >= 20 && f.tv_span >= 10.0)
        .count();
    println!(
        "\nNSGA-II / random median hypervolume: {:.4} (target > 1); NSGA-II fronts with >= 20 points spanning >= 10x in TV_att: {fronts_ok} of 5",
        col(0, |f| f.hypervolume) / col(1, |f| f.hypervolume)
    );
    let book = bookkeeping_secs();
    let run = col(0, |f| f.secs);
    println!(
        "bookkeeping of a population-100 NSGA-II run (ZDT1, budget 2000, median of 5): {:.1} ms, {:.3} % of a pareto.json run's {run:.1} s (target < 1 %)",
        1e3 * book,
        100.0 * book / run
    );
}

/// An objective as a plain cost on the unit box (no racing: none of the
/// objectives `sigma` runs races).
struct Plain<'a>(&'a Objective);

impl BoxCost for Plain<'_> {
    fn dim(&self) -> usize {
        self.0.space.len()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        self.0
            .evaluate(&self.0.space.apply(&self.0.start, x), None)
            .cost
    }
}

fn env_list<T: std::str::FromStr>(name: &str, default: Vec<T>) -> Vec<T> {
    match std::env::var(name) {
        Ok(v) => v
            .split(',')
            .map(|s| s.trim().parse().ok().expect("a list of numbers"))
            .collect(),
        Err(_) => default,
    }
}

/// One CMA-ES run: best after 500 and after 2000 evaluations, and its restarts.
fn sigma_run(
    objective: &Objective,
    kind: OptimizerKind,
    sigma0: f64,
    seed: u64,
) -> (f64, f64, usize) {
    let x0 = objective.space.unit_of(&objective.start);
    let mut settings = Settings::new(kind, 2000, seed, x0);
    settings.sigma0 = Some(sigma0);
    best_at_500_and_2000(objective, &settings)
}

/// The best after 500 and after 2000 evaluations of a run, and its restarts.
fn best_at_500_and_2000(objective: &Objective, settings: &Settings) -> (f64, f64, usize) {
    let (mut at500, mut best, mut restarts) = (f64::INFINITY, f64::INFINITY, 0);
    let mut on_eval = |t: &Trial| {
        best = best.min(t.cost);
        if t.index < 500 {
            at500 = best;
        }
        restarts = restarts.max(t.restart.index);
    };
    minimize(
        &Plain(objective),
        settings,
        &mut on_eval,
        &AtomicBool::new(false),
    )
    .expect("run");
    (at500, best, restarts)
}

fn run_surrogate(names: &[String]) {
    let seeds = env_list("QUADTUNE_BENCH_SEEDS", vec![1u64, 2, 3, 4, 5]);
    let kinds = [OptimizerKind::LqCmaes, OptimizerKind::Cmaes];
    for name in names {
        let objective = shipped(name);
        let x0 = objective.space.unit_of(&objective.start);
        // kind → per seed (best@500, best@2000, wall s, CPU s)
        let mut cells: Vec<Vec<[f64; 4]>> = vec![Vec::new(); kinds.len()];
        for &seed in &seeds {
            for (k, &kind) in kinds.iter().enumerate() {
                let settings = Settings::new(kind, 2000, seed, x0.clone());
                let (wall, cpu) = (Instant::now(), cpu_secs());
                let (a, b, r) = best_at_500_and_2000(&objective, &settings);
                let (wall, cpu) = (wall.elapsed().as_secs_f64(), cpu_secs() - cpu);
                println!(
                    "{name} seed {seed} {kind}: {a:.4e} @500, {b:.4e} @2000, {r} restarts, {wall:.0} s wall, {cpu:.0} s CPU"
                );
                cells[k].push([a, b, wall, cpu]);
            }
        }
        println!("\n## lq-cmaes vs cmaes on objectives/{name}.json, seeds {seeds:?}\n");
        println!(
            "| optimiser | median best @500 | median best @2000 | best @2000 per seed | median wall s | median CPU s |\n|---|---|---|---|---|---|"
        );
        let mut medians = Vec::new();
        for (k, kind) in kinds.iter().enumerate() {
            let col = |i: usize| median(&mut cells[k].iter().map(|c| c[i]).collect::<Vec<_>>());
            let per_seed: Vec<String> = cells[k].iter().map(|c| format!("{:.4e}", c[1])).collect();
            let m = [col(0), col(1), col(2), col(3)];
            println!(
                "| {kind} | {:.4e} | {:.4e} | {} | {:.0} | {:.0} |",
                m[0],
                m[1],
                per_seed.join(", "),
                m[2],
                m[3]
            );
            medians.push(m);
        }
        println!(
            "\nlq-cmaes / cmaes: best @500 {:.3}, best @2000 {:.3}, wall {:.2}, CPU {:.2}",
            medians[0][0] / medians[1][0],
            medians[0][1] / medians[1][1],
            medians[0][2] / medians[1][2],
            medians[0][3] / medians[1][3]
        );
    }
}

fn run_sigma(names: &[String]) {
    let sigmas = env_list("QUADTUNE_BENCH_SIGMAS", vec![0.1, 1.0 / 6.0, 0.25, 0.3]);
    let seeds = env_list("QUADTUNE_BENCH_SEEDS", vec![1u64, 2, 3, 4, 5]);
    let regimes = [
        OptimizerKind::IpopCmaes,
        OptimizerKind::BipopCmaes,
        OptimizerKind::CmaesNoRestart,
    ];
    for name in names {
        let objective = shipped(name);
        // (σ0, regime) → per-seed (best@500, best@2000)
        let mut table: Vec<(f64, OptimizerKind, Vec<f64>, Vec<f64>)> = Vec::new();
        for &sigma0 in &sigmas {
            let mut cells: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); 3];
            for &seed in &seeds {
                let t = cpu_secs();
                let (a, b, r) = sigma_run(&objective, regimes[0], sigma0, seed);
                println!(
                    "{name} σ0 {sigma0:.4} seed {seed} ipop: {a:.4e} @500, {b:.4e} @2000, {r} restarts, {:.0} s CPU",
                    cpu_secs() - t
                );
                cells[0].0.push(a);
                cells[0].1.push(b);
                for (k, &kind) in regimes.iter().enumerate().skip(1) {
                    let (a, b) = if r == 0 {
                        // No criterion fired: every regime is this run.
                        (a, b)
                    } else {
                        let (a, b, r) = sigma_run(&objective, kind, sigma0, seed);
                        println!(
                            "{name} σ0 {sigma0:.4} seed {seed} {kind}: {a:.4e} @500, {b:.4e} @2000, {r} restarts"
                        );
                        (a, b)
                    };
                    cells[k].0.push(a);
                    cells[k].1.push(b);
                }
            }
            for (k, (mut a, mut b)) in cells.into_iter().enumerate() {
                let (ma, mb) = (median(&mut a), median(&mut b));
                table.push((sigma0, regimes[k], vec![ma], vec![mb]));
            }
        }
        println!("\n## CMA-ES on objectives/{name}.json: median best cost over seeds {seeds:?}\n");
        println!("| σ0 | restarts | budget 500 | budget 2000 |\n|---|---|---|---|");
        for (sigma0, kind, a, b) in &table {
            println!("| {sigma0:.4} | {kind} | {:.4e} | {:.4e} |", a[0], b[0]);
        }
    }
}

/// What validating the fallbacks costs beside validating the best alone.
fn run_fallback() {
    use quadtune::tune::engine::fallback_candidates;
    use quadtune::tune::validation::{validate, validate_first};
    println!(
        "| objective | seed | run | best alone | with fallbacks | ratio | candidates flown | offered | share of the run |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for name in ["paper", "robust"] {
        let objective = shipped(name);
        for seed in [1u64, 2, 3] {
            let options = TuneOptions::new(OptimizerKind::Cmaes, 600, seed);
            let t = Instant::now();
            let out = tune(&objective, &options, &mut |_| {}, &AtomicBool::new(false))
                .expect("tuning run");
            let run = t.elapsed().as_secs_f64();
            let optimum = objective.gains_at(&out.best_x);
            let candidates = fallback_candidates(&objective, &out.history, optimum);
            let (mut alone, mut with) = (Vec::new(), Vec::new());
            let mut offered = 0;
            for _ in 0..3 {
                let t = Instant::now();
                std::hint::black_box(validate(&objective, &objective.start, &optimum));
                alone.push(t.elapsed().as_secs_f64());
                let t = Instant::now();
                let (at, v) = validate_first(&objective, &objective.start, &candidates);
                with.push(t.elapsed().as_secs_f64());
                assert_eq!(v, out.validation, "the run's own verdict");
                offered = at;
            }
            let flown = if out.validation.passed {
                offered + 1
            } else {
                candidates.len()
            };
            let (a, w) = (median(&mut alone), median(&mut with));
            println!(
                "| {name} | {seed} | {run:.1} s | {a:.2} s | {w:.2} s | {:.2}× | {flown} | {} | {:.1} % |",
                w / a,
                if offered == 0 {
                    "the best".to_string()
                } else {
                    format!("incumbent {offered} back")
                },
                100.0 * (w - a) / run
            );
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let all = args.is_empty();
    if all || args.iter().any(|a| a == "throughput") {
        run_throughput();
    }
    if all || args.iter().any(|a| a == "quality") {
        run_quality();
    }
    if all || args.iter().any(|a| a == "robust") {
        run_robust();
    }
    if all || args.iter().any(|a| a == "pareto") {
        run_pareto();
    }
    if let Some(at) = args.iter().position(|a| a == "sigma") {
        let names: Vec<String> = args[at + 1..].to_vec();
        let names = if names.is_empty() {
            vec!["paper".to_string(), "asmc".to_string()]
        } else {
            names
        };
        run_sigma(&names);
    }
    if args.iter().any(|a| a == "fallback") {
        run_fallback();
    }
    if let Some(at) = args.iter().position(|a| a == "surrogate") {
        let names: Vec<String> = args[at + 1..].to_vec();
        let names = if names.is_empty() {
            vec!["paper".to_string(), "asmc".to_string()]
        } else {
            names
        };
        run_surrogate(&names);
    }
}
