//! Scenarios, references and the simulation loop that streams into a sink.

pub mod batch;
pub mod loads;
pub mod noise;
pub mod phasor;
pub mod reference;
pub mod run;
pub mod scenario;
pub mod sink;

pub use batch::{Lanes, simulate_all};
pub use reference::Reference;
pub use run::{RunResult, SimConfig, lockstep_key, simulate, simulate_queue_x4, simulate_x4};
pub use scenario::{Scenario, ScenarioName};
pub use sink::{NoTrace, Sink, StepRecord, Trace};
