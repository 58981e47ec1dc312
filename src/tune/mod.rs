//! Tuning: objective files, search spaces, and runs of the optimisers of
//! [`crate::optim`] on the simulated cost.

pub mod draws;
pub mod engine;
pub mod objective;
pub mod pareto;
pub mod rundir;
pub mod space;
pub mod validation;
pub mod warm;
pub mod whole;

pub use engine::{
    CHECKPOINT_FORMAT, CheckpointError, HistoryRow, Resume, TuneCheckpoint, TuneError, TuneOptions,
    TuneOutcome, TuneProgress, tune, tune_from,
};
pub use objective::{Combine, Evaluation, Objective, ObjectiveError, ObjectiveFile};
pub use space::{Scale, SearchSpace};
