//! Export tuned gains to the builds that use them.
//!
//! A tuned gain set is only useful once it reaches the firmware, the
//! Simulink model or the paper, so one [`Gains`] value is written in eight
//! [`Format`]s. Three rules hold for all of them:
//!
//! * **Exact.** Every machine-readable format spells each gain as the
//!   shortest decimal that parses back to the same bits (see `number.rs`),
//!   so the firmware flies exactly the gains that were evaluated. JSON, TOML
//!   and YAML parse back to an equal [`Gains`]; the C and Rust outputs are
//!   compiled and run in the tests to check the same.
//! * **Traceable.** Every format carries the [`Provenance`] — objective,
//!   controller, optimiser, seed, cost, quadtune version — as data (JSON,
//!   TOML, YAML, Rust and C constants) or comments, so a header found on a
//!   flight controller says where it came from.
//! * **Schema-driven.** Writers walk `control::gains::PATHS`, which also
//!   carries each gain's symbol and description, so a gain added to the
//!   schema's table is exported everywhere without touching this module.
//!
//! Provenance strings are user text and are escaped for every target (see
//! `escape.rs`): no objective name can end a comment or break a build.

mod code;
mod escape;
mod meta;
mod number;
mod structured;
mod tables;

#[cfg(test)]
mod tests;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize};

use crate::control::gains::{Gains, GainsError};

pub use structured::{GainsFile, ParseError, parse, parse_value};
pub use tables::{comparison_table, markdown_report};

/// Where a gain set came from: written into every export.
///
/// `None` fields are omitted from JSON, TOML and YAML and shown as `(none)`
/// in comments. A cost that is not finite (a diverged run) is written as
/// `inf`/`nan` where the format has them and as `null` in JSON; [`parse`]
/// reads any of these back as `None`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Name (or path) of the objective the gains were tuned against.
    pub objective: String,
    /// Controller variant the gains belong to, e.g. `iasmc`.
    pub controller: String,
    /// Optimiser that found the gains, e.g. `nelder-mead`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimizer: Option<String>,
    /// Seed of the tuning run. TOML integers are i64, so a larger seed is
    /// written there as a decimal string; both spellings read back.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "int_or_string"
    )]
    pub seed: Option<u64>,
    /// Objective value of these gains.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<f64>,
    /// Objective value of the gains the tuning started from (by default the
    /// paper's), for comparison.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_cost: Option<f64>,
    /// Objective evaluations the optimiser spent.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "int_or_string"
    )]
    pub evaluations: Option<usize>,
    /// Version of quadtune that produced the gains.
    pub quadtune_version: String,
    /// When the gains were produced, as the caller spells it (RFC 3339
    /// recommended); quadtune has no clock dependency of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created: Option<String>,
    /// The run's held-out validation verdict, one line starting `passed` or
    /// `FAILED`; `None` for gains no run validated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<String>,
    /// For gains picked from a trade-off run's front: the rule and the
    /// point's objectives, one line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pick: Option<String>,
}

impl Provenance {
    /// Provenance with this build's version and nothing else known.
    pub fn new(objective: impl Into<String>, controller: impl Into<String>) -> Self {
        Self {
            objective: objective.into(),
            controller: controller.into(),
            optimizer: None,
            seed: None,
            cost: None,
            baseline_cost: None,
            evaluations: None,
            quadtune_version: env!("CARGO_PKG_VERSION").to_string(),
            created: None,
            validation: None,
            pick: None,
        }
    }

    /// Provenance for gains no run produced (a gains file written by hand,
    /// or without its provenance): nothing known, no version stamped, and
    /// where they were read from.
    pub fn untuned(source: impl std::fmt::Display) -> Self {
        Self {
            quadtune_version: "none".to_string(),
            ..Self::new(
                format!("none (gains read from {source}; a gain it does not set is the paper's)"),
                "unknown",
            )
        }
    }

    /// Did a run validate these gains and find they do not hold?
    pub fn failed_validation(&self) -> bool {
        self.validation.is_some() && self.unvalidated().is_some()
    }

    /// Why these gains may not go to firmware without the caller's say-so:
    /// they failed their run's validation, or no run validated them.
    /// `None` when they passed.
    pub fn unvalidated(&self) -> Option<String> {
        match self.validation.as_deref() {
            Some(v) if v.starts_with("passed") => None,
            Some(v) => Some(format!(
                "these gains did not pass their run's validation ({v})"
            )),
            None => {
                Some("no run validated these gains (their provenance has no verdict)".to_string())
            }
        }
    }

    /// `(key, value)` pairs for comment blocks, in a fixed order, with the
    /// serde field names as keys so comments and data read alike. Values are
    /// unescaped; `None` is `(none)`.
    pub(crate) fn lines(&self) -> Vec<(&'static str, String)> {
        let opt = |v: Option<String>| v.unwrap_or_else(|| "(none)".to_string());
        vec![
            ("objective", self.objective.clone()),
            ("controller", self.controller.clone()),
            ("optimizer", opt(self.optimizer.clone())),
            ("seed", opt(self.seed.map(|s| s.to_string()))),
            ("cost", opt(self.cost.map(number::comment))),
            (
                "baseline_cost",
                opt(self.baseline_cost.map(number::comment)),
            ),
            ("evaluations", opt(self.evaluations.map(|n| n.to_string()))),
            ("quadtune_version", self.quadtune_version.clone()),
            ("created", opt(self.created.clone())),
            ("validation", opt(self.validation.clone())),
            ("pick", opt(self.pick.clone())),
        ]
    }
}

/// Accepts an integer or a decimal string (TOML's spelling of a u64 above
/// i64::MAX).
fn int_or_string<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de> + FromStr,
    T::Err: fmt::Display,
{
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum IntOrString<T> {
        Int(T),
        Text(String),
    }
    match Option::<IntOrString<T>>::deserialize(d)? {
        None => Ok(None),
        Some(IntOrString::Int(n)) => Ok(Some(n)),
        Some(IntOrString::Text(s)) => s.parse().map(Some).map_err(serde::de::Error::custom),
    }
}

crate::names::named_enum! {
    /// An export format.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub enum Format {
        /// The gains file plus a `provenance` object; `Gains::from_json` reads it.
        Json = "json",
        /// Same structure as JSON, as TOML tables.
        Toml = "toml",
        /// Same structure as JSON, as YAML 1.1/1.2 (e.g. ROS parameter files).
        Yaml = "yaml",
        /// A C99 header of `static const double` arrays for firmware.
        C = "c",
        /// A Rust module of `pub const` arrays.
        Rust = "rust",
        /// A MATLAB/Octave script setting workspace variables for Simulink.
        Matlab = "matlab",
        /// A Markdown report: provenance list and paper-style gain tables.
        Markdown = "markdown",
        /// Leading `# key: value` provenance lines (CSV has no metadata slot),
        /// then the header `section,name,axis,value` and one row per gain and
        /// axis; a scalar's axis is empty. Read it with the comment option of
        /// the reader, e.g. pandas `read_csv(path, comment="#")`.
        Csv = "csv",
    }
}

impl Format {
    /// File extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Json => "json",
            Format::Toml => "toml",
            Format::Yaml => "yaml",
            Format::C => "h",
            Format::Rust => "rs",
            Format::Matlab => "m",
            Format::Markdown => "md",
            Format::Csv => "csv",
        }
    }

    /// MIME type for serving the export over HTTP. Text types name UTF-8
    /// because provenance strings may hold any Unicode.
    pub fn content_type(self) -> &'static str {
        match self {
            Format::Json => "application/json",
            Format::Toml => "application/toml",
            Format::Yaml => "application/yaml",
            Format::C => "text/x-c; charset=utf-8",
            Format::Rust => "text/x-rust; charset=utf-8",
            Format::Matlab => "text/x-matlab; charset=utf-8",
            Format::Markdown => "text/markdown; charset=utf-8",
            Format::Csv => "text/csv; charset=utf-8; header=present",
        }
    }

    /// A comma-separated list of every name, for help texts and errors.
    pub fn names() -> String {
        Format::NAMES.join(", ")
    }
}

/// Serialised as its [`name`](Format::name), so a config file or an HTTP
/// query can name a format.
impl Serialize for Format {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// Deserialised through [`FromStr`], so names and extensions both work.
impl<'de> Deserialize<'de> for Format {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

impl Format {
    /// The formats that go into flight code: gated on the run's validation.
    pub fn is_firmware(self) -> bool {
        matches!(self, Format::C | Format::Rust | Format::Matlab)
    }
}

/// A format name that is not one of [`Format::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown export format `{given}`; expected one of: {}",
    Format::names()
)]
pub struct UnknownFormat {
    pub given: String,
}

impl FromStr for Format {
    type Err = UnknownFormat;

    /// Accepts a name or an extension (so `-o gains.h` can pick the format),
    /// in any case, plus `yml`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let lower = s.trim().to_ascii_lowercase();
        Format::ALL
            .into_iter()
            .find(|f| f.name() == lower || f.extension() == lower)
            .or_else(|| (lower == "yml").then_some(Format::Yaml))
            .ok_or_else(|| UnknownFormat {
                given: s.to_string(),
            })
    }
}

/// Write `gains` in `format`, with `provenance`.
///
/// # Panics
/// If `gains` fails [`Gains::validate`]: a file that the reader would
/// reject, or a header holding `NaN`, must not be produced silently. Gains
/// from [`Gains::from_json`] or the tuner are valid; use [`try_export`] for
/// gains of unknown origin.
pub fn export(gains: &Gains, provenance: &Provenance, format: Format) -> String {
    try_export(gains, provenance, format)
        .unwrap_or_else(|e| panic!("cannot export invalid gains: {e}"))
}

/// [`export`], returning the validation error instead of panicking.
pub fn try_export(
    gains: &Gains,
    provenance: &Provenance,
    format: Format,
) -> Result<String, GainsError> {
    gains.validate()?;
    Ok(match format {
        Format::Json => structured::json(gains, provenance),
        Format::Toml => structured::toml(gains, provenance),
        Format::Yaml => structured::yaml(gains, provenance),
        Format::C => code::c(gains, provenance),
        Format::Rust => code::rust(gains, provenance),
        Format::Matlab => code::matlab(gains, provenance),
        Format::Markdown => tables::markdown_report(gains, provenance, None),
        Format::Csv => tables::csv(gains, provenance),
    })
}

/// First line of every export that has comments.
/// Names the exporting build, which may differ from the tuning build that
/// the provenance's `quadtune_version` names.
pub(crate) fn banner() -> String {
    format!(
        "quadtune gains, written by quadtune {}; do not edit by hand.",
        env!("CARGO_PKG_VERSION")
    )
}
