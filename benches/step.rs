//! Nanoseconds per control step of the closed loop, single-threaded.
//!
//! `cargo bench --bench step`: `step/gusty/iasmc` reports nanoseconds per
//! control step directly; the `flight_40s` group reports whole flights (and
//! their throughput in steps per second) for other scenarios, the iterative
//! KM reducer and a traced run.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;

use quadtune::control::ControllerKind;
use quadtune::control::fuzzy::{It2Fuzzy, TypeReducer};
use quadtune::sim::{
    NoTrace, ScenarioName, SimConfig, Trace, simulate, simulate_queue_x4, simulate_x4,
};

fn flights(c: &mut Criterion) {
    let mut group = c.benchmark_group("flight_40s");
    group.sample_size(20);
    for (scenario, controller, reducer) in [
        (
            ScenarioName::Gusty,
            ControllerKind::Iasmc,
            TypeReducer::Exhaustive,
        ),
        (
            ScenarioName::Gusty,
            ControllerKind::Iasmc,
            TypeReducer::KarnikMendel,
        ),
        (
            ScenarioName::Realistic,
            ControllerKind::Iasmc,
            TypeReducer::Exhaustive,
        ),
        (
            ScenarioName::Nominal,
            ControllerKind::Smc,
            TypeReducer::Exhaustive,
        ),
    ] {
        let mut cfg = SimConfig::new(scenario, controller);
        cfg.reducer = reducer;
        group.throughput(Throughput::Elements(cfg.steps() as u64));
        let name = format!("{scenario}/{controller}/{reducer:?}");
        group.bench_function(name, |b| b.iter(|| simulate(black_box(&cfg), NoTrace)));
    }
    let cfg = SimConfig::new(ScenarioName::Gusty, ControllerKind::Iasmc);
    group.throughput(Throughput::Elements(cfg.steps() as u64));
    group.bench_function("gusty/iasmc/traced", |b| {
        b.iter(|| {
            let mut trace = Trace::new();
            simulate(black_box(&cfg), &mut trace);
            trace.records.len()
        })
    });
    group.finish();
}

/// Four flights of 8 s on one thread: one after another on the scalar loop
/// (`scalar`), and in lockstep in the lanes of an AVX2 register
/// (`x4`). Throughput is flight-steps per second; the ratio of the two is
/// the lanes' speed-up. The four flights differ in their noise seed.
fn lanes(c: &mut Criterion) {
    let mut group = c.benchmark_group("lanes");
    group.sample_size(20);
    for (scenario, controller) in [
        (ScenarioName::Gusty, ControllerKind::Iasmc),
        (ScenarioName::Realistic, ControllerKind::Iasmc),
    ] {
        let cfgs: [SimConfig; 4] = std::array::from_fn(|i| {
            let mut c = SimConfig::new(scenario, controller);
            c.duration = 8.0;
            c.seed = i as u64;
            c
        });
        group.throughput(Throughput::Elements(4 * cfgs[0].steps() as u64));
        group.bench_function(format!("{scenario}/{controller}/scalar"), |b| {
            b.iter(|| cfgs.each_ref().map(|c| simulate(black_box(c), NoTrace)))
        });
        group.bench_function(format!("{scenario}/{controller}/x4"), |b| {
            b.iter(|| simulate_x4(black_box(cfgs.each_ref())))
        });
    }
    // Two flights: alone one after the other, or in a four-lane group
    // whose other lanes fly them again, unread (what `sim::batch` does with
    // a group too small to fill); decides its smallest group.
    let cfgs: [SimConfig; 2] = std::array::from_fn(|i| {
        let mut c = SimConfig::new(ScenarioName::Gusty, ControllerKind::Iasmc);
        c.duration = 8.0;
        c.seed = i as u64;
        c
    });
    group.throughput(Throughput::Elements(2 * cfgs[0].steps() as u64));
    group.bench_function("gusty/iasmc/two/scalar", |b| {
        b.iter(|| cfgs.each_ref().map(|c| simulate(black_box(c), NoTrace)))
    });
    group.bench_function("gusty/iasmc/two/x4", |b| {
        let [a, b2] = cfgs.each_ref();
        b.iter(|| simulate_x4(black_box([a, b2, a, b2])))
    });
    // Thirty-two flights of 8 s, every fourth of which diverges early (as
    // candidates far out in the box do): in eight fixed groups of four,
    // whose diverged lanes idle to the group's end (`groups`), or queued,
    // a lane whose flight ends taking the next one (`queue`, what
    // `sim::batch` does).
    let cfgs: Vec<SimConfig> = (0..32)
        .map(|i| {
            let mut c = SimConfig::new(ScenarioName::Gusty, ControllerKind::Iasmc);
            c.duration = 8.0;
            c.seed = i as u64;
            if i % 4 == 0 {
                // Diverges at 1.455 s.
                c.gains.fpid.ku = [100.0; 3];
            }
            c
        })
        .collect();
    let queue: Vec<&SimConfig> = cfgs.iter().collect();
    let t_f: Vec<f64> = simulate_queue_x4(&queue)
        .iter()
        .map(|r| r.metrics.t_f)
        .collect();
    assert!(
        (0..32).all(|i| (i % 4 == 0) == (t_f[i] < 2.0)),
        "every fourth flight diverges early: {t_f:?}"
    );
    group.throughput(Throughput::Elements(32 * cfgs[0].steps() as u64));
    group.bench_function("gusty/iasmc/diverging/groups", |b| {
        b.iter(|| {
            queue
                .chunks(4)
                .map(|g| simulate_x4(black_box([g[0], g[1], g[2], g[3]])))
                .collect::<Vec<_>>()
        })
    });
    group.bench_function("gusty/iasmc/diverging/queue", |b| {
        b.iter(|| simulate_queue_x4(black_box(&queue)))
    });
    group.finish();
}

/// The target figure directly: criterion's "time" of this benchmark
/// is nanoseconds per control step (iasmc with the IT2 fuzzy PID on `gusty`,
/// one thread, metrics only), each sample a whole 40 s flight divided by its
/// 40 000 steps.
fn ns_per_step(c: &mut Criterion) {
    let cfg = SimConfig::new(ScenarioName::Gusty, ControllerKind::Iasmc);
    let steps = cfg.steps() as u32;
    let mut group = c.benchmark_group("step");
    group.sample_size(20);
    group.bench_function("gusty/iasmc", |b| {
        b.iter_custom(|iters| {
            let start = std::time::Instant::now();
            for _ in 0..iters {
                black_box(simulate(black_box(&cfg), NoTrace));
            }
            start.elapsed() / steps
        })
    });
    group.finish();
}

fn type_reduction(c: &mut Criterion) {
    let mut group = c.benchmark_group("it2_fuzzy_eval");
    for reducer in [TypeReducer::Exhaustive, TypeReducer::KarnikMendel] {
        let fls = It2Fuzzy::new([0.6; 3], reducer);
        group.bench_function(format!("{reducer:?}"), |b| {
            b.iter(|| fls.eval(black_box(0.37), black_box(-0.52)))
        });
    }
    group.finish();
}

criterion_group!(benches, ns_per_step, flights, lanes, type_reduction);
criterion_main!(benches);
