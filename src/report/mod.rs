//! Reports of closed-loop runs: the full trace as CSV, and PNG figures that
//! mirror the paper's (trajectory, errors, attitude, inputs, switching gains,
//! mass) plus the convergence of a tuning run.
//!
//! Everything here returns a [`ReportError`] rather than panicking: a report
//! is written at the end of a long simulation or tuning run, and a bad value
//! in a trace (a diverged run is full of huge or non-finite numbers) must not
//! throw away the results that were already computed.
//!
//! Text is rendered with a font embedded in the binary (DejaVu Sans, via
//! plotters' `ab_glyph` backend), so figures come out the same on a machine
//! without any system font.

mod csv;
mod plot;

use std::path::PathBuf;

use crate::sim::sink::StepRecord;

pub use csv::write_trace_csv;
pub use plot::{MAX_POINTS_PER_LINE, plot_convergence, plot_fronts, plot_hypervolume, plot_run};

/// One front to draw: the first two objectives of its points.
#[derive(Debug, Clone, Copy)]
pub struct Front<'a> {
    pub label: &'a str,
    pub points: &'a [(f64, f64)],
    /// The start gains' objectives.
    pub start: Option<(f64, f64)>,
    /// Points to ring: those a pick rule names, and what the ring means.
    pub marked: &'a [(f64, f64)],
    pub marked_label: &'a str,
}

/// One run to draw: its legend label and its trace.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Legend label, e.g. the controller (`"iasmc"`) or `"paper"`/`"tuned"`.
    pub label: &'a str,
    /// The recorded steps, in time order.
    pub records: &'a [StepRecord],
}

/// Why a report file could not be written. Every variant names the file, so
/// a message alone tells the user what is missing.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Creating a directory or writing a file failed.
    #[error("cannot write {}: {error}", path.display())]
    Io {
        path: PathBuf,
        /// In the message, so not also the `source()`: printing the error
        /// with its chain (`{:#}`) would repeat it.
        error: std::io::Error,
    },
    /// Drawing or encoding a figure failed.
    #[error("cannot draw {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },
}
