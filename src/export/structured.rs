//! JSON, TOML and YAML: the gains file's own structure plus `provenance`.
//!
//! JSON goes through serde (its float output is already shortest
//! round-trip). TOML and YAML are written by hand: their structure is two
//! levels of tables and number arrays, and writing them ourselves lets every
//! float use the portable spelling of `number::exact` — the `toml` crate
//! would spell 1e-300 with 300 zeros, and `1e-5` (no dot, unsigned exponent)
//! is a string to YAML 1.1 readers such as PyYAML and ROS. Tests parse both
//! back with real parsers, hostile provenance strings included.

use std::fmt::Write;

use serde::Serialize;

use super::meta::{Entry, entries, sections};
use super::{Format, Provenance, banner, escape, number};
use crate::control::gains::{Gains, GainsError};

#[derive(Serialize)]
struct JsonDocument<'a> {
    provenance: &'a Provenance,
    #[serde(flatten)]
    gains: &'a Gains,
}

pub(crate) fn json(gains: &Gains, provenance: &Provenance) -> String {
    let mut out = serde_json::to_string_pretty(&JsonDocument { provenance, gains })
        .expect("gains and provenance always serialise");
    out.push('\n');
    out
}

/// How TOML and YAML differ in the few places where they do.
struct Flavor {
    string: fn(&str) -> String,
    /// TOML integers stop at i64::MAX; YAML's do not.
    int_limit: u64,
    inf: &'static str,
    nan: &'static str,
}

const TOML: Flavor = Flavor {
    string: escape::toml_string,
    int_limit: i64::MAX as u64,
    inf: "inf",
    nan: "nan",
};

const YAML: Flavor = Flavor {
    string: escape::yaml_string,
    int_limit: u64::MAX,
    inf: ".inf",
    nan: ".nan",
};

impl Flavor {
    fn int(&self, n: u64) -> String {
        if n <= self.int_limit {
            n.to_string()
        } else {
            (self.string)(&n.to_string())
        }
    }

    fn float(&self, v: f64) -> String {
        if v.is_finite() {
            number::exact(v)
        } else if v.is_nan() {
            self.nan.to_string()
        } else if v > 0.0 {
            self.inf.to_string()
        } else {
            format!("-{}", self.inf)
        }
    }

    /// The provenance as `(key, value)` pairs in serde order, `None`s
    /// omitted as in JSON.
    fn provenance(&self, p: &Provenance) -> Vec<(&'static str, String)> {
        let s = self.string;
        let mut out = vec![
            ("objective", s(&p.objective)),
            ("controller", s(&p.controller)),
        ];
        let optional = [
            ("optimizer", p.optimizer.as_deref().map(s)),
            ("seed", p.seed.map(|n| self.int(n))),
            ("cost", p.cost.map(|v| self.float(v))),
            ("baseline_cost", p.baseline_cost.map(|v| self.float(v))),
            ("evaluations", p.evaluations.map(|n| self.int(n as u64))),
            ("quadtune_version", Some(s(&p.quadtune_version))),
            ("created", p.created.as_deref().map(s)),
            ("validation", p.validation.as_deref().map(s)),
            ("pick", p.pick.as_deref().map(s)),
        ];
        out.extend(optional.into_iter().filter_map(|(k, v)| Some((k, v?))));
        out
    }
}

/// `[a, b, c]` for a vector, `a` for a scalar.
fn value(e: &Entry) -> String {
    let spelled: Vec<String> = e.values.iter().map(|v| number::exact(*v)).collect();
    if e.is_scalar() {
        spelled.join("")
    } else {
        format!("[{}]", spelled.join(", "))
    }
}

fn axis_comment(e: &Entry) -> String {
    if e.is_scalar() {
        String::new()
    } else {
        format!("  # {}", e.axes.join(", "))
    }
}

pub(crate) fn toml(gains: &Gains, provenance: &Provenance) -> String {
    let mut out = format!("# {}\n\n[provenance]\n", banner());
    for (key, v) in TOML.provenance(provenance) {
        writeln!(out, "{key} = {v}").unwrap();
    }
    let entries = entries(gains);
    for (section, list) in sections(&entries) {
        writeln!(out, "\n[{section}]").unwrap();
        for e in list {
            writeln!(out, "{} = {}{}", e.path.name, value(e), axis_comment(e)).unwrap();
        }
    }
    out
}

pub(crate) fn yaml(gains: &Gains, provenance: &Provenance) -> String {
    let mut out = format!("# {}\nprovenance:\n", banner());
    for (key, v) in YAML.provenance(provenance) {
        writeln!(out, "  {key}: {v}").unwrap();
    }
    let entries = entries(gains);
    for (section, list) in sections(&entries) {
        writeln!(out, "{section}:").unwrap();
        for e in list {
            writeln!(out, "  {}: {}{}", e.path.name, value(e), axis_comment(e)).unwrap();
        }
    }
    out
}

/// A gains file read back, with its provenance if it has one.
#[derive(Clone, Debug, PartialEq)]
pub struct GainsFile {
    pub gains: Gains,
    pub provenance: Option<Provenance>,
}

/// Why an exported file could not be read back.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParseError {
    #[error("{0} exports are write-only; json and toml can be read back")]
    Unsupported(Format),
    #[error("not valid {format}: {message}")]
    Syntax { format: Format, message: String },
    #[error(transparent)]
    Gains(#[from] GainsError),
    /// The provenance does not read: `field` is its path inside it
    /// (`seed`), empty for the object itself.
    #[error("provenance{}{}: {message}", if field.is_empty() { "" } else { "." }, field)]
    Provenance { field: String, message: String },
}

/// Read a JSON or TOML export (or any gains file) back.
///
/// Gains are validated as by [`Gains::from_json`]; a partial file takes the
/// paper's values for what it omits. YAML is not read here, to keep a YAML
/// parser out of the build; parse it with any YAML crate into a
/// `serde_json::Value` and call [`parse_value`].
pub fn parse(text: &str, format: Format) -> Result<GainsFile, ParseError> {
    let syntax = |message: String| ParseError::Syntax { format, message };
    let value: serde_json::Value = match format {
        Format::Json => crate::json::from_str(text).map_err(|e| match e {
            crate::json::Error::Syntax(e) => syntax(e.to_string()),
            // JSON all the same: a gain's value that is refused.
            crate::json::Error::Value { path, problem } => {
                ParseError::Gains(GainsError::of_json(path, problem))
            }
        })?,
        Format::Toml => ::toml::from_str(text).map_err(|e| syntax(e.to_string()))?,
        other => return Err(ParseError::Unsupported(other)),
    };
    parse_value(value)
}

/// Read a gains document that is already a JSON value.
///
/// Non-finite costs have no JSON value, so they read back as `None`.
pub fn parse_value(value: serde_json::Value) -> Result<GainsFile, ParseError> {
    let provenance = value
        .get("provenance")
        .map(|p| {
            // Named by its path (`provenance.seed: invalid type …`): a file
            // whose provenance does not read has no verdict to trust.
            serde_path_to_error::deserialize::<_, Provenance>(p).map_err(|e| {
                let path = e.path().to_string();
                ParseError::Provenance {
                    field: if path == "." { String::new() } else { path },
                    message: e.into_inner().to_string(),
                }
            })
        })
        .transpose()?;
    let gains = Gains::from_value(&value)?;
    Ok(GainsFile { gains, provenance })
}
