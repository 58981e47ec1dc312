//! Scenario objects of an objective file (`scenarios[i]`): whatever JSON
//! value stands there, the objective is refused naming a field under
//! `scenarios`, or accepted with a finite simulated time.
#![no_main]

use libfuzzer_sys::fuzz_target;
use quadtune::tune::Objective;

fuzz_target!(|data: &[u8]| {
    let Ok(scenario) = serde_json::from_slice::<serde_json::Value>(data) else {
        return;
    };
    let objective = serde_json::json!({
        "name": "fuzz",
        "scenarios": [scenario],
        "space": [{"path": "attitude.eps", "low": 0.001, "high": 0.5, "scale": "linear"}],
    });
    match Objective::from_value(&objective) {
        Ok(o) => {
            assert!(o.sim_seconds().is_finite() && o.sim_seconds() > 0.0);
            assert!(o.runs.iter().all(|r| r.weight.is_finite() && r.weight > 0.0));
        }
        Err(e) => {
            assert!(e.field.starts_with("scenarios"), "{e}");
            assert!(!e.message.contains('\n'), "one-line message: {e}");
        }
    }
});
