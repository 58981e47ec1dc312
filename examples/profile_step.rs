//! A fixed workload for `valgrind --tool=callgrind` and `perf`: three 40 s
//! `gusty`/iasmc flights on the scalar loop, or (`profile_step x4`) twelve,
//! four at a time in lockstep. Instructions per flight-step are the total
//! over 120 000 flight-steps (scalar) or 480 000 (x4). A second argument
//! names another scenario (`profile_step x4 realistic`).
use quadtune::control::ControllerKind;
use quadtune::sim::{NoTrace, ScenarioName, SimConfig, simulate, simulate_x4};
fn main() {
    let lanes = std::env::args().nth(1).is_some_and(|a| a == "x4");
    let scenario = std::env::args()
        .nth(2)
        .map_or(Ok(ScenarioName::Gusty), |s| s.parse())
        .expect("a scenario name");
    let cfgs: [SimConfig; 4] = std::array::from_fn(|i| {
        let mut cfg = SimConfig::new(scenario, ControllerKind::Iasmc);
        cfg.seed = i as u64;
        cfg
    });
    let mut c = 0.0;
    for _ in 0..3 {
        if lanes {
            let r = simulate_x4(std::hint::black_box(cfgs.each_ref()));
            c += r.iter().map(|r| r.metrics.cost).sum::<f64>();
        } else {
            c += simulate(std::hint::black_box(&cfgs[0]), NoTrace)
                .metrics
                .cost;
        }
    }
    println!("{c}");
}
