//! The gains file: every controller gain of the closed loop in one schema.
//!
//! The same JSON is read by `simulate --gains`, written by tuning as
//! `best.json`, and is what every export format carries. A partial file
//! overrides the defaults (the paper's Tables 4–6, docs/model.md §9), field by field.
//! Arrays are `(x, y, z)` in `fpid` and `(φ, θ, ψ)` in `attitude`;
//! `fou` is `(ρN, ρZ, ρP)`.

use serde::{Deserialize, Serialize};

/// Gains of the IT2 fuzzy PID position loop, one entry per axis (x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FpidGains {
    /// Proportional input scaling: `E = clamp(kp·e, −1, 1)`.
    pub kp: [f64; 3],
    /// Integral gain on the integrated fuzzy output.
    pub ki: [f64; 3],
    /// Derivative input scaling: `Ė = clamp(kd·ė, −1, 1)`.
    pub kd: [f64; 3],
    /// Output scaling of the fuzzy controller, m/s².
    pub ku: [f64; 3],
    /// Footprint-of-uncertainty factors (ρN, ρZ, ρP), shared by both inputs.
    pub fou: [f64; 3],
}

impl Default for FpidGains {
    fn default() -> Self {
        // Table 4 of the paper; FOU factors from docs/model.md §4.1.
        Self {
            kp: [5.0, 5.0, 10.0],
            ki: [1.0, 1.0, 5.0],
            kd: [4.0, 4.0, 3.0],
            ku: [10.0, 10.0, 10.0],
            fou: [0.6, 0.6, 0.6],
        }
    }
}

/// Gains of the sliding-mode attitude loop, one entry per axis (φ, θ, ψ).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AttitudeGains {
    /// Sliding-surface slope λ (the paper's k_φ, k_θ, k_ψ).
    pub lambda: [f64; 3],
    /// Proportional reaching gain k2.
    pub k2: [f64; 3],
    /// Adaptation rate divisor γ of the disturbance estimate ζ̂.
    pub gamma: [f64; 3],
    /// Constant switching gain of `smc`.
    pub smc_k1: [f64; 3],
    /// Adaptation rate β of `asmc`.
    pub beta: [f64; 3],
    /// IASMC threshold ε, in (0, 1).
    pub eps: [f64; 3],
    /// IASMC growth rate φ_up.
    pub phi_up: [f64; 3],
    /// IASMC decay rate φ_down.
    pub phi_down: [f64; 3],
    /// IASMC scale α.
    pub alpha: [f64; 3],
}

impl Default for AttitudeGains {
    fn default() -> Self {
        // Tables 5 and 6 of the paper, docs/model.md §6.
        Self {
            lambda: [10.0; 3],
            k2: [0.01; 3],
            gamma: [5.0; 3],
            smc_k1: [2.0; 3],
            beta: [0.1, 0.05, 0.1],
            eps: [0.005, 0.01, 0.02],
            phi_up: [0.6, 0.8, 0.4],
            phi_down: [5.0, 8.0, 2.0],
            alpha: [50.0, 50.0, 1.0],
        }
    }
}

/// The second-order command filter that turns φr, θr into (c, ċ, c̈).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterGains {
    /// Natural frequency ω_f of the critically damped filter, rad/s.
    pub omega_f: f64,
}

impl Default for FilterGains {
    fn default() -> Self {
        Self { omega_f: 20.0 }
    }
}

/// Every gain of the closed loop.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Gains {
    pub fpid: FpidGains,
    pub attitude: AttitudeGains,
    pub filter: FilterGains,
}

/// The top-level keys of a gains file, one per section of [`Gains`].
pub const SECTIONS: [&str; 3] = ["fpid", "attitude", "filter"];

/// A gains file that does not parse or holds a value outside its domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct GainsError {
    /// Dotted path of the offending field, e.g. `attitude.eps[1]`.
    pub field: String,
    pub message: String,
}

/// What values a gain may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Domain {
    /// `> 0`
    Positive,
    /// `≥ 0`
    NonNegative,
    /// `(0, 1]`
    UnitInterval,
}

impl Domain {
    fn contains(self, v: f64) -> bool {
        v.is_finite()
            && match self {
                Domain::Positive => v > 0.0,
                Domain::NonNegative => v >= 0.0,
                Domain::UnitInterval => v > 0.0 && v <= 1.0,
            }
    }

    fn describe(self) -> &'static str {
        match self {
            Domain::Positive => "a finite number > 0",
            Domain::NonNegative => "a finite number >= 0",
            Domain::UnitInterval => "a number in (0, 1]",
        }
    }
}

/// One per-axis gain vector of the schema, addressed by its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct GainPath {
    pub section: &'static str,
    pub name: &'static str,
    pub domain: Domain,
}

impl GainPath {
    pub fn dotted(&self) -> String {
        format!("{}.{}", self.section, self.name)
    }
}

const fn path(section: &'static str, name: &'static str, domain: Domain) -> GainPath {
    GainPath {
        section,
        name,
        domain,
    }
}

/// Every per-axis vector of the schema, in file order. Scalars (the filter's
/// ω_f) are listed by [`SCALAR_PATHS`].
pub const VECTOR_PATHS: [GainPath; 14] = [
    path("fpid", "kp", Domain::NonNegative),
    path("fpid", "ki", Domain::NonNegative),
    path("fpid", "kd", Domain::NonNegative),
    path("fpid", "ku", Domain::NonNegative),
    path("fpid", "fou", Domain::UnitInterval),
    path("attitude", "lambda", Domain::NonNegative),
    path("attitude", "k2", Domain::NonNegative),
    path("attitude", "gamma", Domain::Positive),
    path("attitude", "smc_k1", Domain::NonNegative),
    path("attitude", "beta", Domain::NonNegative),
    path("attitude", "eps", Domain::Positive),
    path("attitude", "phi_up", Domain::NonNegative),
    path("attitude", "phi_down", Domain::NonNegative),
    path("attitude", "alpha", Domain::Positive),
];

/// Scalar gains of the schema.
pub const SCALAR_PATHS: [GainPath; 1] = [path("filter", "omega_f", Domain::Positive)];

/// Axis names of a vector, by section.
pub fn axis_names(section: &str, name: &str) -> [&'static str; 3] {
    match (section, name) {
        ("fpid", "fou") => ["N", "Z", "P"],
        ("fpid", _) => ["x", "y", "z"],
        _ => ["phi", "theta", "psi"],
    }
}

impl Gains {
    /// The paper's gains (Tables 4–6) with the filter and FOU values of docs/model.md §4.1 and §5.
    pub fn paper() -> Self {
        Self::default()
    }

    /// Parse a (possibly partial) gains file and validate every value.
    ///
    /// A top-level `"provenance"` object (written by `quadtune export`) is
    /// metadata, not a gain: it is accepted and ignored.
    pub fn from_json(text: &str) -> Result<Self, GainsError> {
        let mut value: serde_json::Value = serde_json::from_str(text).map_err(|e| GainsError {
            field: "gains".into(),
            message: format!("not valid JSON: {}", strip_position(&e.to_string())),
        })?;
        Self::from_value_owned(&mut value)
    }

    /// Parse a gains object that is already a JSON value (inside an objective
    /// file or an HTTP request).
    pub fn from_value(value: &serde_json::Value) -> Result<Self, GainsError> {
        Self::from_value_owned(&mut value.clone())
    }

    /// What an error quotes of the input may hold a newline: still one line.
    fn one_line(e: GainsError) -> GainsError {
        GainsError {
            field: crate::names::one_line(e.field),
            message: crate::names::one_line(e.message),
        }
    }

    fn from_value_owned(value: &mut serde_json::Value) -> Result<Self, GainsError> {
        Self::from_value_checked(value).map_err(Self::one_line)
    }

    fn from_value_checked(value: &mut serde_json::Value) -> Result<Self, GainsError> {
        // serde would read a struct from an array too, positionally.
        let Some(obj) = value.as_object_mut() else {
            return Err(GainsError {
                field: "gains".into(),
                message: "must be a JSON object such as {\"fpid\": {...}, \"attitude\": {...}}"
                    .into(),
            });
        };
        obj.remove("provenance");
        for (section, v) in obj.iter() {
            // Before the type check: `{"bogus": 1}` is wrong for its key.
            if !SECTIONS.contains(&section.as_str()) {
                let expected = SECTIONS.map(|s| format!("`{s}`")).join(", ");
                // An empty key names no field: the object holding it is one.
                return Err(if section.is_empty() {
                    GainsError {
                        field: "gains".into(),
                        message: format!(
                            "has a field with an empty name; fields are {expected} (or \
                             `provenance`, which is ignored)"
                        ),
                    }
                } else {
                    GainsError {
                        field: section.clone(),
                        message: format!(
                            "unknown field `{section}`, expected one of {expected} (or \
                             `provenance`, which is ignored)"
                        ),
                    }
                });
            }
            if !v.is_object() {
                return Err(GainsError {
                    field: section.clone(),
                    message: "must be a JSON object of named gains".into(),
                });
            }
        }
        let gains: Gains = serde_path_to_error::deserialize(&*value).map_err(|e| {
            let field = e.path().to_string();
            let message = e.inner().to_string();
            GainsError {
                field: if field == "." { "gains".into() } else { field },
                message: strip_position(&message),
            }
        })?;
        gains.validate()?;
        Ok(gains)
    }

    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("gains always serialise")
    }

    /// Check every value against its domain.
    pub fn validate(&self) -> Result<(), GainsError> {
        for p in VECTOR_PATHS.iter().chain(SCALAR_PATHS.iter()) {
            let values = self.get(p.section, p.name).expect("schema path");
            for (i, v) in values.iter().enumerate() {
                if !p.domain.contains(*v) {
                    let field = if values.len() == 1 {
                        p.dotted()
                    } else {
                        format!("{}[{}]", p.dotted(), i)
                    };
                    return Err(GainsError {
                        field,
                        message: format!("is {v}, must be {}", p.domain.describe()),
                    });
                }
            }
        }
        Ok(())
    }

    /// The values at a schema path: three for a vector, one for a scalar.
    pub fn get(&self, section: &str, name: &str) -> Option<&[f64]> {
        Some(match (section, name) {
            ("filter", "omega_f") => std::slice::from_ref(&self.filter.omega_f),
            _ => self.vector(section, name)?,
        })
    }

    /// Mutable access to the values at a schema path.
    pub fn get_mut(&mut self, section: &str, name: &str) -> Option<&mut [f64]> {
        Some(match (section, name) {
            ("filter", "omega_f") => std::slice::from_mut(&mut self.filter.omega_f),
            _ => self.vector_mut(section, name)?,
        })
    }

    fn vector(&self, section: &str, name: &str) -> Option<&[f64]> {
        let (f, a) = (&self.fpid, &self.attitude);
        Some(match (section, name) {
            ("fpid", "kp") => &f.kp,
            ("fpid", "ki") => &f.ki,
            ("fpid", "kd") => &f.kd,
            ("fpid", "ku") => &f.ku,
            ("fpid", "fou") => &f.fou,
            ("attitude", "lambda") => &a.lambda,
            ("attitude", "k2") => &a.k2,
            ("attitude", "gamma") => &a.gamma,
            ("attitude", "smc_k1") => &a.smc_k1,
            ("attitude", "beta") => &a.beta,
            ("attitude", "eps") => &a.eps,
            ("attitude", "phi_up") => &a.phi_up,
            ("attitude", "phi_down") => &a.phi_down,
            ("attitude", "alpha") => &a.alpha,
            _ => return None,
        })
    }

    fn vector_mut(&mut self, section: &str, name: &str) -> Option<&mut [f64]> {
        let (f, a) = (&mut self.fpid, &mut self.attitude);
        Some(match (section, name) {
            ("fpid", "kp") => &mut f.kp,
            ("fpid", "ki") => &mut f.ki,
            ("fpid", "kd") => &mut f.kd,
            ("fpid", "ku") => &mut f.ku,
            ("fpid", "fou") => &mut f.fou,
            ("attitude", "lambda") => &mut a.lambda,
            ("attitude", "k2") => &mut a.k2,
            ("attitude", "gamma") => &mut a.gamma,
            ("attitude", "smc_k1") => &mut a.smc_k1,
            ("attitude", "beta") => &mut a.beta,
            ("attitude", "eps") => &mut a.eps,
            ("attitude", "phi_up") => &mut a.phi_up,
            ("attitude", "phi_down") => &mut a.phi_down,
            ("attitude", "alpha") => &mut a.alpha,
            _ => return None,
        })
    }

    /// Look up a dotted path such as `attitude.eps`.
    pub fn find_path(dotted: &str) -> Option<GainPath> {
        VECTOR_PATHS
            .iter()
            .chain(SCALAR_PATHS.iter())
            .copied()
            .find(|p| p.dotted() == dotted)
    }
}

/// serde_json appends " at line L column C"; the field path says more.
fn strip_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Found by `.ci/fuzz` (gains_file): a key "" sorts first and was
    /// reported with an empty field name.
    #[test]
    fn an_empty_key_is_named_by_the_object_holding_it() {
        for text in [
            r#"{"fppid": {"kp": [5,5,10]}, "": {"omega_f": 20}}"#,
            r#"{"": 1}"#,
        ] {
            let e = Gains::from_json(text).unwrap_err();
            assert_eq!(e.field, "gains", "{text}: {e:?}");
            assert!(e.message.contains("empty name"), "{text}: {e:?}");
        }
    }

    /// The error quotes an unknown key; one holding a newline stays one line.
    #[test]
    fn an_unknown_key_with_a_newline_is_one_line() {
        let e = Gains::from_json("{\"fpid\\n\": {}}").unwrap_err();
        assert!(e.message.contains("unknown field"), "{e}");
        assert!(!e.to_string().contains('\n'), "{e}");
        let e = Gains::from_json("{\"fpid\": {\"k\\rp\": [1, 1, 1]}}").unwrap_err();
        assert!(!e.to_string().contains('\r'), "{e}");
    }

    #[test]
    fn empty_object_is_the_paper() {
        assert_eq!(Gains::from_json("{}").unwrap(), Gains::paper());
    }

    #[test]
    fn partial_file_overrides_only_its_fields() {
        let g = Gains::from_json(r#"{"attitude": {"eps": [0.1, 0.2, 0.3]}}"#).unwrap();
        assert_eq!(g.attitude.eps, [0.1, 0.2, 0.3]);
        assert_eq!(g.attitude.alpha, [50.0, 50.0, 1.0]);
        assert_eq!(g.fpid, FpidGains::default());
    }

    #[test]
    fn unknown_key_names_its_path() {
        let e = Gains::from_json(r#"{"attitude": {"epsilon": [1,1,1]}}"#).unwrap_err();
        assert_eq!(e.field, "attitude.epsilon");
        assert!(e.message.contains("unknown field"), "{e}");
    }

    #[test]
    fn unknown_section_names_itself_and_the_valid_ones() {
        // The list is the schema's: the serialised gains have exactly these keys.
        let v = serde_json::to_value(Gains::paper()).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        let mut sections = SECTIONS.to_vec();
        sections.sort_unstable();
        let mut keys = keys;
        keys.sort_unstable();
        assert_eq!(keys, sections);
        for text in [
            r#"{"bogus": 1}"#,
            r#"{"bogus": {}}"#,
            r#"{"fpid": {}, "bogus": []}"#,
        ] {
            let e = Gains::from_json(text).unwrap_err();
            assert_eq!(e.field, "bogus", "{text}");
            assert!(e.message.starts_with("unknown field `bogus`"), "{e}");
            for s in SECTIONS.iter().chain(&["provenance"]) {
                assert!(e.message.contains(&format!("`{s}`")), "{e}");
            }
        }
    }

    #[test]
    fn wrong_length_names_its_path() {
        let e = Gains::from_json(r#"{"fpid": {"kp": [1, 2]}}"#).unwrap_err();
        assert_eq!(e.field, "fpid.kp");
        assert!(e.message.contains("length"), "{e}");
    }

    #[test]
    fn out_of_domain_values_name_the_axis() {
        let e = Gains::from_json(r#"{"attitude": {"eps": [0.1, 0, 0.3]}}"#).unwrap_err();
        assert_eq!(e.field, "attitude.eps[1]");
        let e = Gains::from_json(r#"{"fpid": {"ku": [1, 2, -3]}}"#).unwrap_err();
        assert_eq!(e.field, "fpid.ku[2]");
        let e = Gains::from_json(r#"{"fpid": {"fou": [1.5, 0.6, 0.6]}}"#).unwrap_err();
        assert_eq!(e.field, "fpid.fou[0]");
        let e = Gains::from_json(r#"{"filter": {"omega_f": 0}}"#).unwrap_err();
        assert_eq!(e.field, "filter.omega_f");
    }

    #[test]
    fn provenance_is_ignored_and_bad_json_is_one_error() {
        let g = Gains::from_json(r#"{"provenance": {"seed": 1}, "fpid": {"kp": [1,2,3]}}"#);
        assert_eq!(g.unwrap().fpid.kp, [1.0, 2.0, 3.0]);
        let e = Gains::from_json("{").unwrap_err();
        assert_eq!(e.field, "gains");
        for array in ["[]", "[{}, {}, {}]", "[1, 2, 3]"] {
            assert_eq!(
                Gains::from_json(array).unwrap_err().field,
                "gains",
                "{array}"
            );
        }
        let e = Gains::from_json(r#"{"fpid": [[1,1,1],[1,1,1],[1,1,1],[1,1,1],[0.5,0.5,0.5]]}"#);
        assert_eq!(e.unwrap_err().field, "fpid");
    }

    #[test]
    fn round_trips_through_json() {
        let mut g = Gains::paper();
        g.attitude.alpha = [0.1 + 0.2, 1e-300, 12345.678901234567];
        let back = Gains::from_json(&g.to_json_pretty()).unwrap();
        assert_eq!(back, g);
    }

    #[test]
    fn every_path_resolves() {
        let mut g = Gains::paper();
        for p in VECTOR_PATHS {
            assert_eq!(g.get(p.section, p.name).unwrap().len(), 3);
            g.get_mut(p.section, p.name).unwrap()[0] = 0.5;
        }
        assert_eq!(g.fpid.kp[0], 0.5);
        assert_eq!(g.attitude.alpha[0], 0.5);
        assert!(Gains::find_path("attitude.phi_up").is_some());
        assert!(Gains::find_path("attitude.nope").is_none());
    }
}
