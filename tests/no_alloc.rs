//! A metrics-only run allocates nothing per step: the number of allocations
//! of a run does not grow with its length.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use quadtune::control::ControllerKind;
use quadtune::sim::{NoTrace, ScenarioName, SimConfig, simulate, simulate_queue_x4, simulate_x4};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the thread that flies counts: the test harness's own threads
    // allocate at moments of their choosing, which made the global count
    // flaky. A `const` initialiser, so reading it allocates nothing.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The allocations `fly` makes on this thread; `fly` says whether every
/// flight it flew diverged or not as meant to.
fn allocations(fly: impl FnOnce() -> bool) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let flown = fly();
    COUNTING.with(|c| c.set(false));
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(flown, "a flight diverged, or one meant to did not");
    after - before
}

fn config(scenario: ScenarioName, duration: f64, seed: u64) -> SimConfig {
    let mut cfg = SimConfig::new(scenario, ControllerKind::Iasmc);
    cfg.duration = duration;
    cfg.seed = seed;
    cfg
}

fn allocations_of(scenario: ScenarioName, duration: f64) -> usize {
    let cfg = config(scenario, duration, 0);
    allocations(|| !simulate(&cfg, NoTrace).metrics.diverged)
}

// One test function, so that no other test's flights run beside it.
#[test]
fn metrics_only_runs_allocate_nothing_per_step() {
    for scenario in ScenarioName::ALL {
        let short = allocations_of(scenario, 1.0);
        let long = allocations_of(scenario, 10.0);
        assert_eq!(
            short, long,
            "{scenario}: {short} allocations for 1 s, {long} for 10 s"
        );
        // A mass profile's knots or the gusts' slots: one allocation a run
        // at most for the built-ins (none has both).
        assert!(long <= 1, "{scenario}: {long} allocations");
        // Four flights in lockstep: nothing per step either.
        let short = allocations_of_x4(scenario, 1.0);
        let long = allocations_of_x4(scenario, 10.0);
        assert_eq!(
            short, long,
            "{scenario}, 4 lanes: {short} for 1 s, {long} for 10 s"
        );
        assert!(long <= 4, "{scenario}, 4 lanes: {long} allocations");
        // A queue of seven for four lanes, whose lanes are refilled: a few
        // allocations a flight, none a step.
        let short = allocations_of_queue(scenario, 1.0, false);
        let long = allocations_of_queue(scenario, 10.0, false);
        assert_eq!(
            short, long,
            "{scenario}, a queue: {short} for 1 s, {long} for 10 s"
        );
        assert!(long <= 1 + 2 * 7, "{scenario}, a queue: {long} allocations");
        // The same queue with every third flight diverging early: lanes are
        // refilled at a divergence too, and no longer flight allocates more.
        let short = allocations_of_queue(scenario, 3.0, true);
        let long = allocations_of_queue(scenario, 10.0, true);
        assert_eq!(
            short, long,
            "{scenario}, a queue with divergences: {short} for 3 s, {long} for 10 s"
        );
    }
}

/// Seven flights of different lengths for four lanes; with `diverging`,
/// every third has a position loop far too stiff, which diverges in its
/// first seconds (checked), so its lane is refilled early.
fn allocations_of_queue(scenario: ScenarioName, duration: f64, diverging: bool) -> usize {
    let diverges = |i: u64| diverging && i % 3 == 1;
    let cfgs: Vec<SimConfig> = (0..7)
        .map(|i| {
            let mut c = config(scenario, duration * (1.0 + i as f64 / 7.0), i);
            if diverges(i) {
                c.gains.fpid.ku = [100.0; 3];
            }
            c
        })
        .collect();
    let queue: Vec<&SimConfig> = cfgs.iter().collect();
    allocations(|| {
        simulate_queue_x4(&queue)
            .iter()
            .enumerate()
            .all(|(i, r)| r.metrics.diverged == diverges(i as u64))
    })
}

fn allocations_of_x4(scenario: ScenarioName, duration: f64) -> usize {
    let cfgs: [SimConfig; 4] = std::array::from_fn(|i| config(scenario, duration, i as u64));
    allocations(|| {
        simulate_x4(cfgs.each_ref())
            .iter()
            .all(|r| !r.metrics.diverged)
    })
}
