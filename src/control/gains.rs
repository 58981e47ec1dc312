//! The gains file: every controller gain of the closed loop in one schema.
//!
//! The same JSON is read by `simulate --gains`, written by tuning as
//! `best.json`, and is what every export format carries. A partial file
//! overrides the defaults (the paper's Tables 4–6, docs/model.md §9), field by field.
//! Arrays are `(x, y, z)` in `fpid` and `(φ, θ, ψ)` in `attitude`;
//! `fou` is `(ρN, ρZ, ρP)`.

use serde::{Deserialize, Serialize};

/// Declares the whole schema from one table: each section's struct (with
/// serde's partial-file defaults), its `Default` (the paper's values), the
/// [`Gains`] struct of sections, [`SECTIONS`], [`PATHS`] (domain, axes and
/// the exporters' words of every gain) and [`Gains::get`]/[`Gains::get_mut`].
/// Adding a gain is one line of the table below.
macro_rules! gains_schema {
    ($(
        $(#[$sdoc:meta])*
        $section:ident: $Section:ident {
            $(
                $(#[$fdoc:meta])*
                $field:ident: $ty:ty = $default:expr,
                    $domain:ident, $axes:ident, $symbol:literal, $words:literal, $table:ident;
            )+
        }
    )+) => {
        $(
            $(#[$sdoc])*
            #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
            #[serde(default, deny_unknown_fields)]
            pub struct $Section {
                $( $(#[$fdoc])* pub $field: $ty, )+
            }

            impl Default for $Section {
                fn default() -> Self {
                    Self { $( $field: $default, )+ }
                }
            }
        )+

        /// Every gain of the closed loop.
        #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct Gains {
            $( pub $section: $Section, )+
        }

        /// The top-level keys of a gains file, one per section of [`Gains`].
        pub const SECTIONS: &[&str] = &[$( stringify!($section) ),+];

        /// Every gain of the schema, in file order.
        pub const PATHS: &[GainPath] = &[$($(
            GainPath {
                section: stringify!($section),
                name: stringify!($field),
                domain: Domain::$domain,
                axes: $axes,
                symbol: $symbol,
                description: $words,
                table: PaperTable::$table,
            },
        )+)+];

        impl Gains {
            /// The values at a schema path: three for a vector, one for a scalar.
            pub fn get(&self, section: &str, name: &str) -> Option<&[f64]> {
                $($(
                    if section == stringify!($section) && name == stringify!($field) {
                        return Some(Values::values(&self.$section.$field));
                    }
                )+)+
                None
            }

            /// Mutable access to the values at a schema path.
            pub fn get_mut(&mut self, section: &str, name: &str) -> Option<&mut [f64]> {
                $($(
                    if section == stringify!($section) && name == stringify!($field) {
                        return Some(Values::values_mut(&mut self.$section.$field));
                    }
                )+)+
                None
            }
        }
    };
}

/// A gain's values as a slice, whether it is one number or one per axis.
trait Values {
    fn values(&self) -> &[f64];
    fn values_mut(&mut self) -> &mut [f64];
}

impl Values for f64 {
    fn values(&self) -> &[f64] {
        std::slice::from_ref(self)
    }
    fn values_mut(&mut self) -> &mut [f64] {
        std::slice::from_mut(self)
    }
}

impl Values for [f64; 3] {
    fn values(&self) -> &[f64] {
        self
    }
    fn values_mut(&mut self) -> &mut [f64] {
        self
    }
}

/// Axis names of the position loop's vectors.
const XYZ: &[&str] = &["x", "y", "z"];
/// Axis names of the attitude loop's vectors.
const ANGLES: &[&str] = &["phi", "theta", "psi"];
/// The footprint-of-uncertainty factors (ρN, ρZ, ρP).
const NZP: &[&str] = &["N", "Z", "P"];
/// A scalar has no axes.
const SCALAR: &[&str] = &[];

// The schema: one line per gain. After the default come its domain, its
// axes, the symbol of the paper-style tables, an ASCII description for code
// comments, and the paper's table that reports it. Defaults: docs/model.md
// §9 (the paper's Tables 4–6), the FOU factors of §4.1, the filter of §5.
gains_schema! {
    /// Gains of the IT2 fuzzy PID position loop, one entry per axis (x, y, z).
    fpid: FpidGains {
        /// Proportional input scaling: `E = clamp(kp·e, −1, 1)`.
        kp: [f64; 3] = [5.0, 5.0, 10.0], NonNegative, XYZ, "kP", "proportional input scaling", FuzzyPid;
        /// Integral gain on the integrated fuzzy output.
        ki: [f64; 3] = [1.0, 1.0, 5.0], NonNegative, XYZ, "kI", "integral gain", FuzzyPid;
        /// Derivative input scaling: `Ė = clamp(kd·ė, −1, 1)`.
        kd: [f64; 3] = [4.0, 4.0, 3.0], NonNegative, XYZ, "kD", "derivative input scaling", FuzzyPid;
        /// Output scaling of the fuzzy controller, m/s².
        ku: [f64; 3] = [10.0, 10.0, 10.0], NonNegative, XYZ, "ku", "output scaling, m/s^2", FuzzyPid;
        /// Footprint-of-uncertainty factors (ρN, ρZ, ρP), shared by both inputs.
        fou: [f64; 3] = [0.6, 0.6, 0.6], UnitInterval, NZP, "ρ", "footprint-of-uncertainty factors", Other;
    }
    /// Gains of the sliding-mode attitude loop, one entry per axis (φ, θ, ψ).
    attitude: AttitudeGains {
        /// Sliding-surface slope λ (the paper's k_φ, k_θ, k_ψ).
        lambda: [f64; 3] = [10.0; 3], NonNegative, ANGLES, "λ", "sliding-surface slope", Other;
        /// Proportional reaching gain k2.
        k2: [f64; 3] = [0.01; 3], NonNegative, ANGLES, "k2", "proportional reaching gain", Other;
        /// Adaptation rate divisor γ of the disturbance estimate ζ̂.
        gamma: [f64; 3] = [5.0; 3], Positive, ANGLES, "γ",
            "adaptation rate divisor of the disturbance estimate", Other;
        /// Constant switching gain of `smc`.
        smc_k1: [f64; 3] = [2.0; 3], NonNegative, ANGLES, "k1", "SMC constant switching gain", Other;
        /// Adaptation rate β of `asmc`.
        beta: [f64; 3] = [0.1, 0.05, 0.1], NonNegative, ANGLES, "β", "ASMC adaptation rate", Other;
        /// IASMC threshold ε, in (0, 1).
        eps: [f64; 3] = [0.005, 0.01, 0.02], Positive, ANGLES, "ε", "IASMC threshold, in (0, 1)", Iasmc;
        /// IASMC growth rate φ_up.
        phi_up: [f64; 3] = [0.6, 0.8, 0.4], NonNegative, ANGLES, "φ_up", "IASMC growth rate", Iasmc;
        /// IASMC decay rate φ_down.
        phi_down: [f64; 3] = [5.0, 8.0, 2.0], NonNegative, ANGLES, "φ_down", "IASMC decay rate", Iasmc;
        /// IASMC scale α.
        alpha: [f64; 3] = [50.0, 50.0, 1.0], Positive, ANGLES, "α", "IASMC scale", Iasmc;
    }
    /// The second-order command filter that turns φr, θr into (c, ċ, c̈).
    filter: FilterGains {
        /// Natural frequency ω_f of the critically damped filter, rad/s.
        omega_f: f64 = 20.0, Positive, SCALAR, "ω_f", "command-filter natural frequency, rad/s", Other;
    }
}

/// A gains file that does not parse or holds a value outside its domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct GainsError {
    /// Dotted path of the offending field, e.g. `attitude.eps[1]`.
    pub field: String,
    pub message: String,
}

impl GainsError {
    /// A value of a gains document that [`crate::json`] refuses, named by
    /// its path (the document itself: `gains`).
    pub(crate) fn of_json(path: String, problem: crate::json::Problem) -> Self {
        GainsError {
            field: if path.is_empty() {
                "gains".into()
            } else {
                path
            },
            message: problem.message().into(),
        }
    }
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

/// Which table of the paper reports a gain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PaperTable {
    /// Table 4: fuzzy PID gains per position axis.
    FuzzyPid,
    /// Table 6: IASMC parameters per attitude axis.
    Iasmc,
    /// Everything else (SMC/ASMC gains, FOU, command filter).
    Other,
}

/// One gain of the schema (a vector of three, or a scalar), addressed by
/// its path, with what the exporters say about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct GainPath {
    pub section: &'static str,
    pub name: &'static str,
    pub domain: Domain,
    /// Axis names, one per value; empty for a scalar.
    pub axes: &'static [&'static str],
    /// The symbol of the paper-style tables, e.g. `φ_up`.
    pub symbol: &'static str,
    /// A short ASCII description, for code comments.
    pub description: &'static str,
    pub table: PaperTable,
}

impl GainPath {
    pub fn dotted(&self) -> String {
        format!("{}.{}", self.section, self.name)
    }

    pub fn is_scalar(&self) -> bool {
        self.axes.is_empty()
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
        let mut value = crate::json::from_str(text).map_err(|e| match e {
            crate::json::Error::Syntax(e) => GainsError {
                field: "gains".into(),
                message: format!("not valid JSON: {}", strip_position(&e.to_string())),
            },
            crate::json::Error::Value { path, problem } => GainsError::of_json(path, problem),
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
                let expected = SECTIONS
                    .iter()
                    .map(|s| format!("`{s}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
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
        for p in PATHS {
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

    /// Look up a dotted path such as `attitude.eps`.
    pub fn find_path(dotted: &str) -> Option<GainPath> {
        PATHS.iter().copied().find(|p| p.dotted() == dotted)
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

    /// A gain given twice is refused by its path: which one to fly is not
    /// a guess.
    #[test]
    fn a_gain_given_twice_is_named() {
        let e = Gains::from_json(r#"{"fpid": {"kp": [1, 1, 1], "kp": [2, 2, 2]}}"#).unwrap_err();
        assert_eq!(e.field, "fpid.kp", "{e}");
        assert!(e.message.contains("twice"), "{e}");
        let e = Gains::from_json(r#"{"": {}, "": {}}"#).unwrap_err();
        assert_eq!(e.field, "gains", "{e}");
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

    /// The README documents the gains file with the paper's defaults: that
    /// example must be the schema's, path for path and value for value.
    #[test]
    fn the_readme_example_is_the_schema_with_its_defaults() {
        let readme = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"));
        let section = &readme[readme.find("### The gains file").expect("section")..];
        let start = section.find("```json\n").expect("a json block") + 8;
        let end = start + section[start..].find("```").expect("closed");
        let example: serde_json::Value = serde_json::from_str(&section[start..end]).unwrap();
        assert_eq!(Gains::from_value(&example).unwrap(), Gains::paper());
        let mut listed: Vec<String> = Vec::new();
        for (section, gains) in example.as_object().unwrap() {
            listed.extend(
                gains
                    .as_object()
                    .unwrap()
                    .keys()
                    .map(|k| format!("{section}.{k}")),
            );
        }
        listed.sort();
        let mut schema: Vec<String> = PATHS.iter().map(|p| p.dotted()).collect();
        schema.sort();
        assert_eq!(listed, schema);
    }

    #[test]
    fn every_path_resolves() {
        let mut g = Gains::paper();
        for p in PATHS {
            assert_eq!(g.get(p.section, p.name).unwrap().len(), p.axes.len().max(1));
            g.get_mut(p.section, p.name).unwrap()[0] = 0.5;
        }
        assert_eq!(g.fpid.kp[0], 0.5);
        assert_eq!(g.attitude.alpha[0], 0.5);
        assert!(Gains::find_path("attitude.phi_up").is_some());
        assert!(Gains::find_path("attitude.nope").is_none());
    }
}
