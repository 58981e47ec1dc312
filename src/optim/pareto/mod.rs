//! Multi-objective optimisation on the unit box: a front of trade-offs
//! instead of one best point.
//!
//! The roles are pymoo's: the *problem* is a [`BoxCosts`] (2 or 3
//! objectives to minimise, and a constraint violation, 0 when feasible);
//! the *algorithm* is an argmin `Solver` ([`Emoa`]: NSGA-II, SMS-EMOA or
//! uniform random search, one mechanism with two parameters); the
//! *termination* is the budget, the cancel flag and argmin's `Executor`,
//! exactly as for [`super::minimize`]; the *indicator* is [`front`]
//! (non-dominated sorting, crowding distance, exact hypervolume).
//!
//! The guarantees of [`super`] hold here too, through the same ledger: every
//! point is in the box, at most `budget` evaluations with `x0` first, all
//! random numbers on the calling thread from a seeded ChaCha8 (a generation
//! is evaluated in parallel and recorded in order, so the run is the same at
//! any thread count), NaN objectives become [`super::FAILED_COST`], and the
//! cancel flag stops the run between generations.

pub mod emoa;
pub mod front;

pub use emoa::{Emoa, EmoaState, Survival, Variation};
pub use front::Spacing;

use std::sync::atomic::AtomicBool;

use super::{OptimError, OptimizerKind, Settings, Stop, Trial};

/// One evaluation of a multi-objective problem.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Costs {
    /// The objectives, each minimised.
    pub values: Vec<f64>,
    /// How far from feasible: 0 when feasible; larger is worse. Constraint
    /// domination ranks every feasible point before every infeasible one,
    /// and infeasible ones by this number.
    pub violation: f64,
}

impl Costs {
    pub fn feasible(&self) -> bool {
        self.violation == 0.0
    }
}

/// A multi-objective problem on the unit box. `Sync`: a generation is
/// evaluated in parallel.
pub trait BoxCosts: Sync {
    /// Number of coordinates `n`.
    fn dim(&self) -> usize;
    /// Number of objectives (1 to 3).
    fn objectives(&self) -> usize;
    /// The objectives and violation of `x` (in `[0, 1]^n`); deterministic.
    fn costs(&self, x: &[f64]) -> Costs;
    /// How the solver compares distances between objective values when it
    /// thins out a front (NSGA-II's crowding distance): linear unless the
    /// objectives are magnitudes that span decades.
    fn spacing(&self) -> Spacing {
        Spacing::Linear
    }
}

/// Result of a multi-objective run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MultiOutcome {
    /// Indices of the evaluations on the front: every feasible evaluation
    /// that no other weakly dominates (of equal ones, the first).
    pub front: Vec<usize>,
    /// Number of evaluations made, `<= budget`.
    pub evaluations: usize,
    pub stop: Stop,
}

/// The optimisers that handle several objectives.
pub const MULTI_KINDS: [OptimizerKind; 3] = [
    OptimizerKind::Nsga2,
    OptimizerKind::SmsEmoa,
    OptimizerKind::Random,
];

/// Minimises the objectives of `obj` over `[0, 1]^n` with NSGA-II,
/// SMS-EMOA or random search (`settings.kind`), from `settings.x0`.
/// `on_eval` sees every evaluation in index order, from the calling thread.
///
/// # Errors
///
/// Invalid settings (as [`super::minimize`]), an optimiser that handles one
/// objective only, and errors reported by argmin.
pub fn minimize_multi<O: BoxCosts + ?Sized>(
    obj: &O,
    settings: &Settings,
    on_eval: &mut dyn FnMut(&Trial<Costs>),
    cancel: &AtomicBool,
) -> Result<MultiOutcome, OptimError> {
    super::check_settings(obj.dim(), settings)?;
    if !MULTI_KINDS.contains(&settings.kind) {
        return Err(OptimError::InvalidParameter(format!(
            "{} optimises one objective; for several use {}",
            settings.kind,
            MULTI_KINDS.map(|k| k.name()).join(", ")
        )));
    }
    if !(1..=3).contains(&obj.objectives()) {
        return Err(OptimError::InvalidParameter(format!(
            "{} objectives; 1 to 3 are supported",
            obj.objectives()
        )));
    }
    super::driver::run_multi(obj, settings, on_eval, cancel)
}

#[cfg(test)]
mod tests {
    use super::front::{Archive, hypervolume};
    use super::*;
    use std::sync::atomic::AtomicBool;

    /// ZDT1 (Zitzler, Deb & Thiele 2000), with a constraint: x[1] > 0.95
    /// is infeasible, by how far.
    struct Zdt1;

    impl BoxCosts for Zdt1 {
        fn dim(&self) -> usize {
            6
        }
        fn objectives(&self) -> usize {
            2
        }
        fn costs(&self, x: &[f64]) -> Costs {
            let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / (x.len() - 1) as f64;
            Costs {
                values: vec![x[0], g * (1.0 - (x[0] / g).sqrt())],
                violation: (x[1] - 0.95).max(0.0),
            }
        }
    }

    fn run(kind: OptimizerKind, seed: u64, threads: usize) -> (Vec<Trial<Costs>>, MultiOutcome) {
        let settings = Settings::new(kind, 1500, seed, vec![0.5; 6]);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut seen = Vec::new();
        let out = pool.install(|| {
            minimize_multi(
                &Zdt1,
                &settings,
                &mut |t| seen.push(t.clone()),
                &AtomicBool::new(false),
            )
            .unwrap()
        });
        (seen, out)
    }

    fn front_hv(seen: &[Trial<Costs>], out: &MultiOutcome) -> f64 {
        let points: Vec<&[f64]> = out
            .front
            .iter()
            .map(|&i| seen[i].cost.values.as_slice())
            .collect();
        hypervolume(&points, &[1.1, 1.1])
    }

    #[test]
    fn nsga2_and_sms_emoa_beat_random_search_on_zdt1() {
        for seed in [1, 2] {
            let (seen, out) = run(OptimizerKind::Random, seed, 2);
            let random = front_hv(&seen, &out);
            for kind in [OptimizerKind::Nsga2, OptimizerKind::SmsEmoa] {
                let (seen, out) = run(kind, seed, 2);
                assert_eq!(out.evaluations, 1500);
                assert_eq!(out.stop, Stop::BudgetExhausted);
                assert!(seen.iter().enumerate().all(|(i, t)| t.index == i));
                assert_eq!(seen[0].x, vec![0.5; 6], "x0 first");
                let hv = front_hv(&seen, &out);
                // The true front's hypervolume against (1.1, 1.1) is 0.8767.
                assert!(
                    hv > random && hv > 0.7,
                    "{kind} seed {seed}: {hv} vs random {random}"
                );
                assert!(out.front.iter().all(|&i| seen[i].cost.feasible()));
            }
        }
    }

    #[test]
    fn results_are_identical_at_any_thread_count() {
        for kind in MULTI_KINDS {
            let (a, oa) = run(kind, 7, 1);
            let (b, ob) = run(kind, 7, 3);
            assert_eq!(a, b, "{kind}");
            assert_eq!(oa, ob, "{kind}");
        }
    }

    #[test]
    fn the_front_is_the_archive_of_every_evaluation() {
        let (seen, out) = run(OptimizerKind::Nsga2, 3, 2);
        let mut archive = Archive::new(vec![1.1, 1.1]);
        for t in &seen {
            archive.offer(t.index, &t.cost);
        }
        assert_eq!(archive.indices(), out.front);
        assert!(out.front.len() >= 20, "{}", out.front.len());
    }

    #[test]
    fn single_objective_optimisers_are_refused_and_cancel_is_clean() {
        let mut settings = Settings::new(OptimizerKind::Cmaes, 100, 1, vec![0.5; 6]);
        let e = minimize_multi(&Zdt1, &settings, &mut |_| {}, &AtomicBool::new(false));
        assert!(e.unwrap_err().to_string().contains("nsga2"));
        settings.kind = OptimizerKind::Nsga2;
        let mut n = 0;
        let out =
            minimize_multi(&Zdt1, &settings, &mut |_| n += 1, &AtomicBool::new(true)).unwrap();
        assert_eq!((out.stop, out.evaluations, n), (Stop::Cancelled, 1, 1));
    }
}
