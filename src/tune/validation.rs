//! The held-out validation every run ends with: the start gains and the
//! tuned gains fly a set of flights the optimiser never saw (the objective's
//! `validation` section, or the built-in stress set), and the verdict says
//! whether the tuned gains hold there.

use serde::{Deserialize, Serialize};

use super::objective::Objective;
use crate::control::Gains;
use crate::sim::{SimConfig, simulate_all};

/// One gain set's costs over the validation flights (each flight's cost
/// `J` under the objective's weights; a diverged flight costs
/// `1e6·(2 − t_f/T)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValidationStats {
    pub mean: f64,
    /// The 90th percentile (nearest rank).
    pub p90: f64,
    pub worst: f64,
    /// Flights on which the gains diverged.
    pub diverged: usize,
}

/// The verdict of a run's validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Validation {
    /// The tuned gains diverge on no flight, and their mean and p90 are not
    /// worse than the start's.
    pub passed: bool,
    pub start: ValidationStats,
    pub tuned: ValidationStats,
    pub flights: usize,
    /// `objective` (the objective's own section) or `stress` (built-in).
    pub set: String,
}

impl ValidationStats {
    fn of(costs: &[f64], diverged: usize) -> Self {
        let mut sorted = costs.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let rank = ((0.9 * n as f64).ceil() as usize).clamp(1, n);
        Self {
            mean: costs.iter().sum::<f64>() / n as f64,
            p90: sorted[rank - 1],
            worst: sorted[n - 1],
            diverged,
        }
    }
}

impl Validation {
    /// The verdict of two gain sets' stats.
    pub fn judge(
        start: ValidationStats,
        tuned: ValidationStats,
        flights: usize,
        set: &str,
    ) -> Self {
        Self {
            passed: tuned.diverged == 0 && tuned.mean <= start.mean && tuned.p90 <= start.p90,
            start,
            tuned,
            flights,
            set: set.to_string(),
        }
    }

    /// One line for provenance and closing lines.
    pub fn line(&self) -> String {
        format!(
            "{} on {} {} flights: tuned mean {:.4e}, p90 {:.4e}, worst {:.4e}, {} diverged; start mean {:.4e}, p90 {:.4e}, worst {:.4e}, {} diverged",
            if self.passed { "passed" } else { "FAILED" },
            self.flights,
            self.set,
            self.tuned.mean,
            self.tuned.p90,
            self.tuned.worst,
            self.tuned.diverged,
            self.start.mean,
            self.start.p90,
            self.start.worst,
            self.start.diverged,
        )
    }

    /// A Markdown table of the two gain sets.
    pub fn markdown(&self) -> String {
        let row = |name: &str, s: &ValidationStats| {
            format!(
                "| {name} | {:.4e} | {:.4e} | {:.4e} | {} |\n",
                s.mean, s.p90, s.worst, s.diverged
            )
        };
        format!(
            "| gains | mean | p90 | worst | diverged |\n|---|---:|---:|---:|---:|\n{}{}",
            row("start", &self.start),
            row("tuned", &self.tuned)
        )
    }
}

/// Flies the validation set with both gain sets (in parallel, four in
/// lockstep where they can; the result depends on neither the thread count
/// nor the lanes).
pub fn validate(objective: &Objective, start: &Gains, tuned: &Gains) -> Validation {
    let fly = |g: &Gains| -> ValidationStats {
        let cfgs: Vec<SimConfig> = objective
            .validation
            .iter()
            .map(|r| {
                let mut cfg = r.cfg.clone();
                cfg.gains = *g;
                cfg
            })
            .collect();
        let results: Vec<(f64, bool)> = simulate_all(&cfgs, objective.lanes)
            .into_iter()
            .map(|r| (r.metrics.cost, r.metrics.diverged))
            .collect();
        let costs: Vec<f64> = results.iter().map(|r| r.0).collect();
        ValidationStats::of(&costs, results.iter().filter(|r| r.1).count())
    };
    let (a, b) = rayon::join(|| fly(start), || fly(tuned));
    let set = if objective.file.validation.is_some() {
        "objective"
    } else {
        "stress"
    };
    Validation::judge(a, b, objective.validation.len(), set)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_and_verdict() {
        let s = ValidationStats::of(&[4.0, 1.0, 3.0, 2.0, 10.0, 5.0, 6.0, 7.0, 8.0, 9.0], 0);
        assert_eq!((s.mean, s.p90, s.worst), (5.5, 9.0, 10.0));
        let better = ValidationStats { mean: 5.0, ..s };
        assert!(Validation::judge(s, better, 10, "stress").passed);
        let diverging = ValidationStats {
            diverged: 1,
            ..better
        };
        assert!(!Validation::judge(s, diverging, 10, "stress").passed);
        let worse_tail = ValidationStats { p90: 9.5, ..better };
        assert!(!Validation::judge(s, worse_tail, 10, "stress").passed);
    }

    #[test]
    fn the_start_passes_against_itself_and_a_diverging_set_fails() {
        let o = Objective::from_json(
            r#"{"name": "v", "scenarios": [{"name": "nominal", "duration": 1}],
                "space": [{"path": "fpid.kp", "low": 0.5, "high": 50}],
                "validation": {"seed": 3, "scenarios": [{"name": "realistic", "duration": 2, "draws": 3}]}}"#,
        )
        .unwrap();
        let v = validate(&o, &o.start, &o.start);
        assert!(v.passed && v.flights == 3 && v.set == "objective", "{v:?}");
        let mut wild = o.start;
        wild.fpid.kp = [50.0, 50.0, 50.0];
        wild.fpid.kd = [0.3, 0.3, 0.3];
        wild.fpid.ku = [100.0, 100.0, 100.0];
        let v = validate(&o, &o.start, &wild);
        assert!(!v.passed, "{v:?}");
    }
}
