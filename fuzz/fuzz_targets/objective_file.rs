//! Objective files (`tune OBJECTIVE`, inline objectives over HTTP): any text
//! is refused with a field and a message, or accepted as an objective whose
//! sums and products stay finite (the weights overflow of issue 13).
#![no_main]

use libfuzzer_sys::fuzz_target;
use quadtune::tune::Objective;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Objective::from_json(text) {
        Ok(o) => {
            assert!(o.sim_seconds().is_finite(), "accepted: infinite sim time");
            let total: f64 = o.runs.iter().map(|r| r.weight).sum();
            assert!(
                total.is_finite() && total > 0.0,
                "accepted: weight sum {total}"
            );
            assert!(o.validation.iter().all(|r| r.weight.is_finite() && r.weight > 0.0));
            let budget = o.file.optimizer.budget as f64;
            assert!((o.sim_seconds() * budget).is_finite());
            // What the run directory writes must serialise and read back.
            let again = Objective::from_value(&o.resolved_json()).expect("resolved re-reads");
            assert_eq!(again.file.scenarios.len(), o.file.scenarios.len());
        }
        Err(e) => {
            assert!(!e.field.is_empty() && !e.message.is_empty());
            assert!(!e.message.contains('\n'), "one-line message: {e}");
        }
    }
});
