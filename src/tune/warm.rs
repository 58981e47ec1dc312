//! Warm starts: what a run leaves for a later one (`optimizer-state.json`)
//! and reading it back against the later run's search space.
//!
//! ```json
//! {
//!   "version": 1,
//!   "optimizer": "cmaes",
//!   "space": [{"label": "attitude.c[X]", "low": 0.5, "high": 50.0, "scale": "log"}, …],
//!   "best_x": [0.41, …],
//!   "best_cost": 6.1e-5,
//!   "cmaes": {"mean": […], "sigma": 0.04, "cov": [[…], …], "p_sigma": […],
//!             "p_c": […], "generation": 131, "lambda": 13}
//! }
//! ```
//!
//! Coordinates are in the run's unit box. `cmaes` is the final state of a
//! CMA-ES run (of its last restart) and absent for the other optimisers; a
//! warm start from such a run takes only `best_x`. A warm start needs the same
//! search space, dimension by dimension (label, bounds, scale): a state in
//! another box means something else, so a different space is refused.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::space::{Scale, SearchSpace};
use crate::optim::{CmaesSnapshot, OptimizerKind};

/// The file a run's final optimiser state is in.
pub const OPTIMIZER_STATE: &str = "optimizer-state.json";

/// The version of [`OptimizerState`] this build writes and reads.
pub const STATE_VERSION: u32 = 1;

/// One dimension of the search space, as the state file records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateDimension {
    pub label: String,
    pub low: f64,
    pub high: f64,
    pub scale: Scale,
}

/// `optimizer-state.json` (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerState {
    pub version: u32,
    pub optimizer: OptimizerKind,
    pub space: Vec<StateDimension>,
    pub best_x: Vec<f64>,
    pub best_cost: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes: Option<CmaesSnapshot>,
}

/// Where a later run starts: the earlier run's best point (evaluated first)
/// and, from a CMA-ES run, its final state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarmStart {
    pub x: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes: Option<CmaesSnapshot>,
}

/// A warm start that cannot be used, naming the field of the state file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct WarmStartError {
    pub field: String,
    pub message: String,
}

fn dimensions(space: &SearchSpace) -> Vec<StateDimension> {
    space
        .dims
        .iter()
        .map(|d| StateDimension {
            label: d.label(),
            low: d.low,
            high: d.high,
            scale: d.scale,
        })
        .collect()
}

impl OptimizerState {
    /// The state of a finished run in `space`.
    pub fn new(
        space: &SearchSpace,
        optimizer: OptimizerKind,
        best_x: Vec<f64>,
        best_cost: f64,
        cmaes: Option<CmaesSnapshot>,
    ) -> Self {
        Self {
            version: STATE_VERSION,
            optimizer,
            space: dimensions(space),
            best_x,
            best_cost,
            cmaes,
        }
    }

    /// The warm start this state gives a run in `space`.
    ///
    /// # Errors
    ///
    /// Another version, another space (its first differing dimension), or
    /// inconsistent coordinates; `field` names the part of the file.
    pub fn warm_start(&self, space: &SearchSpace) -> Result<WarmStart, WarmStartError> {
        let err = |field: String, message: String| WarmStartError { field, message };
        if self.version != STATE_VERSION {
            return Err(err(
                "version".into(),
                format!(
                    "{} is not supported (this build reads version {STATE_VERSION})",
                    self.version
                ),
            ));
        }
        let here = dimensions(space);
        if self.space.len() != here.len() {
            return Err(err(
                "space".into(),
                format!(
                    "the earlier run searched {} gains, this objective {}; a warm start needs the same search space",
                    self.space.len(),
                    here.len()
                ),
            ));
        }
        for (i, (there, here)) in self.space.iter().zip(&here).enumerate() {
            if there != here {
                let show = |d: &StateDimension| {
                    format!(
                        "{} {} [{}, {}]",
                        d.label,
                        scale_name(d.scale),
                        d.low,
                        d.high
                    )
                };
                return Err(err(
                    format!("space[{i}]"),
                    format!(
                        "the earlier run searched {}, this objective {}; a warm start needs the same search space",
                        show(there),
                        show(here)
                    ),
                ));
            }
        }
        let n = here.len();
        if self.best_x.len() != n || self.best_x.iter().any(|v| !(0.0..=1.0).contains(v)) {
            return Err(err(
                "best_x".into(),
                format!("must be {n} coordinates in [0, 1]"),
            ));
        }
        if let Some(c) = &self.cmaes {
            c.check(n, "cmaes").map_err(|e| {
                // The snapshot names its own field ("cmaes.sigma: …").
                let text = e.to_string();
                let text = text.trim_start_matches("invalid solver parameter: ");
                match text.split_once(": ") {
                    Some((field, message)) => err(field.into(), message.into()),
                    None => err("cmaes".into(), text.into()),
                }
            })?;
        }
        Ok(WarmStart {
            x: self.best_x.clone(),
            cmaes: self.cmaes.clone(),
        })
    }

    /// Reads `dir/optimizer-state.json` and makes the warm start of a run in
    /// `space`. Error fields are prefixed with the file's name.
    ///
    /// # Errors
    ///
    /// A missing or unreadable file, or one that [`Self::warm_start`] refuses.
    pub fn read_warm_start(dir: &Path, space: &SearchSpace) -> Result<WarmStart, WarmStartError> {
        let path = dir.join(OPTIMIZER_STATE);
        let shown = OPTIMIZER_STATE.to_string();
        let text = std::fs::read_to_string(&path).map_err(|e| WarmStartError {
            field: shown.clone(),
            message: if e.kind() == std::io::ErrorKind::NotFound {
                "not found: warm starts need a single-objective run directory written by this version"
                    .into()
            } else {
                e.to_string()
            },
        })?;
        let state: OptimizerState = serde_json::from_str(&text).map_err(|e| WarmStartError {
            field: shown.clone(),
            message: crate::names::one_line(e.to_string()),
        })?;
        state.warm_start(space).map_err(|e| WarmStartError {
            field: format!("{shown} {}", e.field),
            message: e.message,
        })
    }
}

fn scale_name(s: Scale) -> &'static str {
    match s {
        Scale::Linear => "linear",
        Scale::Log => "log",
    }
}
