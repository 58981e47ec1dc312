//! quadtune: gain auto-tuning for the quadcopter of Eltayeb et al.
//!
//! Layers, each depending only on those above it in this list:
//!
//! - [`lanes`]: the number type of the simulation core, one flight (`f64`)
//!   or four in lockstep (`F64x4`), and the functions the loop calls,
//!   written once for both.
//! - [`model`]: the vehicle (parameters, rigid-body dynamics, rotor mixer).
//! - [`control`]: the IT2 fuzzy PID, converter, command filter and the
//!   sliding-mode attitude law; the gains-file schema.
//! - [`metrics`]: tracking and chattering metrics, the cost.
//! - [`sim`]: scenarios, references, and the RK4 loop streaming into a sink.
//! - [`optim`]: black-box optimisers on the unit box, knowing nothing of
//!   quadcopters.
//! - [`export`]: tuned gains as C, Rust, MATLAB, JSON, TOML, YAML, Markdown, CSV.
//! - [`report`]: trace CSV and PNG plots.
//! - [`tune`]: objective files, search spaces, tuning runs, run directories.
//! - [`store`]: the durable job store (SQLite, PostgreSQL).
//! - [`api`]: the HTTP service (axum) over the tuning engine.
//! - [`cli`]: the command line.
//!
//! Beside the layers, used by any of them: [`names`] (the fixed names of
//! enum variants) and [`json`] (JSON that people write, each key once per
//! object).
//!
//! The simulation core (`lanes`, `model`, `control`, `sim`, `metrics`) does no I/O,
//! reads no clock and uses no global random generator.

pub mod api;
pub mod cli;
pub mod control;
pub mod export;
pub mod json;
pub mod lanes;
pub mod metrics;
pub mod model;
pub mod names;
pub mod optim;
pub mod report;
pub mod sim;
pub mod store;
pub mod tune;
