//! The held-out validation every run ends with: the start gains and the
//! tuned gains fly a set of flights the optimiser never saw (the objective's
//! `validation` section, or the built-in stress set), and the verdict says
//! whether the tuned gains hold there.
//!
//! When the optimiser's best fails, the run's earlier incumbents (the
//! evaluations that each lowered the best cost so far) are validated, latest
//! first ([`validate_first`]): a strong optimiser finds gains near the edge
//! of stability on the training flights, and a point a little behind the
//! best often holds where the best diverges. The verdict lists what was
//! rejected, so a run shows what it checked.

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
    /// The candidates validated besides the offered gains, all failed, in
    /// order of training cost. Empty when the optimiser's best passed. When
    /// it failed, up to [`FALLBACK_CANDIDATES`] earlier incumbents were
    /// validated until one passed (it is offered, and this lists the better
    /// ones that failed, the optimiser's best first) or they ran out (the
    /// optimiser's best is offered, failed, and this lists the others).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rejected: Vec<Rejected>,
}

/// A candidate that failed validation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rejected {
    /// Its evaluation: the row of `history.csv`.
    pub evaluation: usize,
    /// Its training cost.
    pub cost: f64,
    pub tuned: ValidationStats,
}

/// A gain set that may be offered, with where it comes from in the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Its evaluation, when it is one of the run's (the optimiser's best
    /// may not be, e.g. a cancelled run's start).
    pub evaluation: Option<usize>,
    pub cost: f64,
    pub gains: Gains,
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
            rejected: Vec::new(),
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
        ) + &self.rejected_line()
    }

    /// What was validated before the offered gains, for [`Self::line`].
    fn rejected_line(&self) -> String {
        if self.rejected.is_empty() {
            return String::new();
        }
        let each = self
            .rejected
            .iter()
            .map(|r| {
                format!(
                    "evaluation {} (cost {:.4e}, {} diverged, mean {:.4e}, p90 {:.4e})",
                    r.evaluation, r.cost, r.tuned.diverged, r.tuned.mean, r.tuned.p90
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        let (k, s) = match self.rejected.len() {
            1 => (1, ""),
            k => (k, "s"),
        };
        if self.passed {
            format!("; these are not the optimiser's best: {k} better candidate{s} failed: {each}")
        } else {
            format!("; the next {k} candidate{s} failed too: {each}")
        }
    }

    /// A Markdown table of the two gain sets.
    pub fn markdown(&self) -> String {
        let row = |name: &str, s: &ValidationStats| {
            format!(
                "| {name} | {:.4e} | {:.4e} | {:.4e} | {} |\n",
                s.mean, s.p90, s.worst, s.diverged
            )
        };
        let rejected: String = self
            .rejected
            .iter()
            .map(|r| {
                row(
                    &format!(
                        "rejected: evaluation {} (cost {:.4e})",
                        r.evaluation, r.cost
                    ),
                    &r.tuned,
                )
            })
            .collect();
        format!(
            "| gains | mean | p90 | worst | diverged |\n|---|---:|---:|---:|---:|\n{}{}{rejected}",
            row("start", &self.start),
            row("tuned", &self.tuned)
        )
    }
}

/// How many candidates a run validates after the optimiser's best, at
/// most: 7 validations of the 32-flight stress set cost 224 flights, under
/// 1 % of a 2000-evaluation `robust` run, and only when the best failed.
pub const FALLBACK_CANDIDATES: usize = 7;

/// One gain set's stats on the validation set (its flights in parallel,
/// four in lockstep where they can; the result depends on neither the thread
/// count nor the lanes).
fn fly(objective: &Objective, gains: &Gains) -> ValidationStats {
    let cfgs: Vec<SimConfig> = objective
        .validation
        .iter()
        .map(|r| {
            let mut cfg = r.cfg.clone();
            cfg.gains = *gains;
            cfg
        })
        .collect();
    let results: Vec<(f64, bool)> = simulate_all(&cfgs, objective.lanes)
        .into_iter()
        .map(|r| (r.metrics.cost, r.metrics.diverged))
        .collect();
    let costs: Vec<f64> = results.iter().map(|r| r.0).collect();
    ValidationStats::of(&costs, results.iter().filter(|r| r.1).count())
}

fn set_name(objective: &Objective) -> &'static str {
    if objective.file.validation.is_some() {
        "objective"
    } else {
        "stress"
    }
}

/// Flies the validation set with both gain sets.
pub fn validate(objective: &Objective, start: &Gains, tuned: &Gains) -> Validation {
    let (a, b) = rayon::join(|| fly(objective, start), || fly(objective, tuned));
    Validation::judge(a, b, objective.validation.len(), set_name(objective))
}

/// Validates `candidates` in order (the optimiser's best first, then the
/// fallbacks) until one passes, and returns its position and its verdict.
/// When none passes, the first is offered, failed. Candidates without an
/// evaluation of the run are only ever offered, not listed as rejected.
///
/// # Panics
/// On no candidates.
pub fn validate_first(
    objective: &Objective,
    start: &Gains,
    candidates: &[Candidate],
) -> (usize, Validation) {
    let first = &candidates[0];
    let (start_stats, first_stats) =
        rayon::join(|| fly(objective, start), || fly(objective, &first.gains));
    let judge = |stats| {
        Validation::judge(
            start_stats,
            stats,
            objective.validation.len(),
            set_name(objective),
        )
    };
    let mut verdict = judge(first_stats);
    let reject = |c: &Candidate, tuned| {
        c.evaluation.map(|evaluation| Rejected {
            evaluation,
            cost: c.cost,
            tuned,
        })
    };
    for (i, c) in candidates.iter().enumerate().skip(1) {
        if verdict.passed {
            break;
        }
        let v = judge(fly(objective, &c.gains));
        if v.passed {
            let mut rejected: Vec<Rejected> = reject(first, verdict.tuned).into_iter().collect();
            rejected.append(&mut verdict.rejected);
            return (i, Validation { rejected, ..v });
        }
        verdict.rejected.extend(reject(c, v.tuned));
    }
    (0, verdict)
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

    fn objective() -> Objective {
        Objective::from_json(
            r#"{"name": "v", "scenarios": [{"name": "nominal", "duration": 1}],
                "space": [{"path": "fpid.kp", "low": 0.5, "high": 50}],
                "validation": {"seed": 3, "scenarios": [{"name": "realistic", "duration": 2, "draws": 3}]}}"#,
        )
        .unwrap()
    }

    /// Gains that diverge on the validation set, `kp` apart.
    fn wild(o: &Objective, kp: f64) -> Gains {
        let mut wild = o.start;
        wild.fpid.kp = [kp; 3];
        wild.fpid.kd = [0.3, 0.3, 0.3];
        wild.fpid.ku = [100.0, 100.0, 100.0];
        wild
    }

    #[test]
    fn the_start_passes_against_itself_and_a_diverging_set_fails() {
        let o = objective();
        let v = validate(&o, &o.start, &o.start);
        assert!(v.passed && v.flights == 3 && v.set == "objective", "{v:?}");
        let v = validate(&o, &o.start, &wild(&o, 50.0));
        assert!(!v.passed, "{v:?}");
    }

    #[test]
    fn a_failing_best_gives_way_to_the_first_candidate_that_passes() {
        let o = objective();
        let (a, b) = (wild(&o, 50.0), wild(&o, 40.0));
        let candidate = |evaluation, cost, gains| Candidate {
            evaluation,
            cost,
            gains,
        };
        let alone = |g: &Gains| validate(&o, &o.start, g);
        let (a_alone, b_alone, start_alone) = (alone(&a), alone(&b), alone(&o.start));
        assert!(
            !a_alone.passed && !b_alone.passed,
            "{a_alone:?} {b_alone:?}"
        );

        // The best fails, the next fails, the third passes and is offered.
        let (at, v) = validate_first(
            &o,
            &o.start,
            &[
                candidate(Some(9), 1.0, a),
                candidate(Some(5), 2.0, b),
                candidate(Some(3), 3.0, o.start),
                candidate(Some(1), 4.0, a),
            ],
        );
        assert_eq!(at, 2);
        assert!(v.passed);
        assert_eq!((v.start, v.tuned), (start_alone.start, start_alone.tuned));
        let rejected = [
            Rejected {
                evaluation: 9,
                cost: 1.0,
                tuned: a_alone.tuned,
            },
            Rejected {
                evaluation: 5,
                cost: 2.0,
                tuned: b_alone.tuned,
            },
        ];
        assert_eq!(v.rejected, rejected);
        let line = v.line();
        assert!(line.starts_with("passed"), "{line}");
        assert!(
            line.contains("2 better candidates failed: evaluation 9 (cost 1.0000e0, "),
            "{line}"
        );
        assert!(
            v.markdown()
                .contains("| rejected: evaluation 5 (cost 2.0000e0) |")
        );

        // None passes: the best is offered, failed, with the others listed.
        let (at, v) = validate_first(
            &o,
            &o.start,
            &[candidate(Some(9), 1.0, a), candidate(Some(5), 2.0, b)],
        );
        assert_eq!(at, 0);
        assert_eq!((v.passed, v.tuned), (false, a_alone.tuned));
        assert_eq!(v.rejected, rejected[1..]);
        assert!(
            v.line().contains("the next 1 candidate failed too"),
            "{}",
            v.line()
        );

        // A best that passes is offered with nothing rejected; a best that is
        // not an evaluation of the run is not listed when it fails.
        let (at, v) = validate_first(
            &o,
            &o.start,
            &[candidate(Some(3), 3.0, o.start), candidate(Some(9), 1.0, a)],
        );
        assert_eq!((at, v.passed, v.rejected.len()), (0, true, 0));
        let (at, v) = validate_first(
            &o,
            &o.start,
            &[
                candidate(None, f64::NAN, a),
                candidate(Some(3), 3.0, o.start),
            ],
        );
        assert_eq!((at, v.passed, v.rejected.len()), (1, true, 0));
        assert_eq!(v, start_alone);
    }
}
