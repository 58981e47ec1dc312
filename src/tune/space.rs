//! The search space: which gains a tuning run may change, within which
//! bounds, on which scale, and the map between gains and the optimisers'
//! unit box `[0, 1]^n`.

use serde::{Deserialize, Serialize};

use crate::control::gains::{GainPath, Gains, PATHS};

/// How a parameter's unit coordinate maps onto its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// `v = low + u·(high − low)`.
    Linear,
    /// `v = low·(high/low)^u`: for positive scale parameters, so that the
    /// optimiser's steps are relative.
    #[default]
    Log,
}

/// A number or one number per axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "must be a number, or an array of one number per searched axis"
)]
pub enum PerAxisBound {
    Same(f64),
    Each(Vec<f64>),
}

/// One entry of an objective's `space`: a gains-file path, the axes to
/// search (all by default), bounds and scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterSpec {
    /// Gains-file path such as `attitude.eps` or `filter.omega_f`.
    pub path: String,
    /// Axis names (`x`, `y`, `z`; `phi`, `theta`, `psi`; `N`, `Z`, `P` for
    /// `fpid.fou`); omitted means all of them. Scalars have none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axes: Option<Vec<String>>,
    pub low: PerAxisBound,
    pub high: PerAxisBound,
    #[serde(default)]
    pub scale: Scale,
    /// Search one value for all the listed axes (a symmetric vehicle wants
    /// equal x/y gains); needs two or more axes and one pair of bounds.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub tie: bool,
}

/// One searched coordinate.
#[derive(Debug, Clone, PartialEq)]
pub struct Dimension {
    pub path: GainPath,
    /// Index into the path's values (0 for a scalar).
    pub axis: usize,
    /// Further axes that take the same value (a tied parameter).
    pub tied: Vec<usize>,
    pub low: f64,
    pub high: f64,
    pub scale: Scale,
}

impl Dimension {
    /// `section.name[axis]`, e.g. `attitude.eps[phi]`.
    pub fn label(&self) -> String {
        if self.path.is_scalar() {
            self.path.dotted()
        } else {
            let names = self.path.axes;
            let mut axes = names[self.axis].to_string();
            for &t in &self.tied {
                axes.push('=');
                axes.push_str(names[t]);
            }
            format!("{}[{axes}]", self.path.dotted())
        }
    }

    /// Gain value of unit coordinate `u ∈ [0, 1]`.
    #[inline]
    pub fn to_value(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        match self.scale {
            Scale::Linear => self.low + u * (self.high - self.low),
            Scale::Log => {
                // exp/ln rather than powf so that u = 0 and u = 1 give the
                // bounds exactly.
                if u == 0.0 {
                    self.low
                } else if u == 1.0 {
                    self.high
                } else {
                    (self.low.ln() + u * (self.high / self.low).ln()).exp()
                }
            }
        }
    }

    /// Unit coordinate of gain value `v` (clamped into the box).
    pub fn to_unit(&self, v: f64) -> f64 {
        let u = match self.scale {
            Scale::Linear => (v - self.low) / (self.high - self.low),
            Scale::Log => (v / self.low).ln() / (self.high / self.low).ln(),
        };
        u.clamp(0.0, 1.0)
    }

    pub fn contains(&self, v: f64) -> bool {
        v >= self.low && v <= self.high
    }
}

/// Largest bound of a searched gain in size: every gain the box holds, and
/// its products with the others in the control law, stay finite.
pub const MAX_BOUND: f64 = 1e9;
/// Smallest `low` of a log scale: `high/low` stays finite.
pub const MIN_LOG_LOW: f64 = 1e-9;

/// An error in the search space, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct SpaceError {
    pub field: String,
    pub message: String,
}

/// The searched dimensions, in objective-file order.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchSpace {
    pub dims: Vec<Dimension>,
}

impl SearchSpace {
    /// Resolves and validates the specs; `field` prefixes error paths.
    pub fn from_specs(specs: &[ParameterSpec], field: &str) -> Result<Self, SpaceError> {
        let err = |i: usize, sub: &str, message: String| SpaceError {
            field: format!("{field}[{i}]{sub}"),
            message,
        };
        if specs.is_empty() {
            return Err(SpaceError {
                field: field.into(),
                message: "must list at least one parameter".into(),
            });
        }
        let mut dims: Vec<Dimension> = Vec::new();
        for (i, spec) in specs.iter().enumerate() {
            let path = Gains::find_path(&spec.path).ok_or_else(|| {
                err(
                    i,
                    ".path",
                    format!(
                        "unknown gains path '{}', valid: {}",
                        spec.path,
                        all_paths().join(", ")
                    ),
                )
            })?;
            let scalar = path.is_scalar();
            let names: Vec<&str> = if scalar {
                vec![path.name]
            } else {
                path.axes.to_vec()
            };
            let axes: Vec<usize> = match (&spec.axes, scalar) {
                (None, true) => vec![0],
                (None, false) => vec![0, 1, 2],
                (Some(_), true) => {
                    return Err(err(
                        i,
                        ".axes",
                        format!("{} is a scalar: it has no axes", spec.path),
                    ));
                }
                (Some(list), false) => {
                    if list.is_empty() {
                        return Err(err(i, ".axes", "must name at least one axis".into()));
                    }
                    let mut out = Vec::new();
                    for (j, a) in list.iter().enumerate() {
                        let k = names.iter().position(|n| n == a).ok_or_else(|| {
                            err(
                                i,
                                &format!(".axes[{j}]"),
                                format!(
                                    "unknown axis '{a}' of {}, valid: {}",
                                    spec.path,
                                    names.join(", ")
                                ),
                            )
                        })?;
                        if out.contains(&k) {
                            return Err(err(
                                i,
                                &format!(".axes[{j}]"),
                                format!("axis '{a}' listed twice"),
                            ));
                        }
                        out.push(k);
                    }
                    out
                }
            };
            let bound = |b: &PerAxisBound, which: &str| -> Result<Vec<f64>, SpaceError> {
                match b {
                    PerAxisBound::Same(v) => Ok(vec![*v; axes.len()]),
                    PerAxisBound::Each(v) if v.len() == axes.len() => Ok(v.clone()),
                    PerAxisBound::Each(v) => Err(err(
                        i,
                        &format!(".{which}"),
                        format!("has {} values for {} axes", v.len(), axes.len()),
                    )),
                }
            };
            let lows = bound(&spec.low, "low")?;
            let highs = bound(&spec.high, "high")?;
            let (axes, tied) = if spec.tie {
                if axes.len() < 2 {
                    return Err(err(
                        i,
                        ".tie",
                        "needs two or more axes to tie (list them in \"axes\")".into(),
                    ));
                }
                let differ = |v: &[f64]| v.iter().any(|b| *b != v[0]);
                if differ(&lows) || differ(&highs) {
                    return Err(err(
                        i,
                        ".low",
                        "tied axes share one value: give one low and one high".into(),
                    ));
                }
                (vec![axes[0]], axes[1..].to_vec())
            } else {
                (axes, Vec::new())
            };
            for (j, &axis) in axes.iter().enumerate() {
                let (low, high) = (lows[j], highs[j]);
                let sub = if axes.len() > 1 {
                    format!("[{j}]")
                } else {
                    String::new()
                };
                if !(low.is_finite() && high.is_finite()) {
                    return Err(err(
                        i,
                        &format!(".low{sub}"),
                        "bounds must be finite numbers".into(),
                    ));
                }
                for (which, v) in [("low", low), ("high", high)] {
                    if v.abs() > MAX_BOUND {
                        return Err(err(
                            i,
                            &format!(".{which}{sub}"),
                            format!("is {v:e}, bounds must be at most {MAX_BOUND:e} in size"),
                        ));
                    }
                }
                if low >= high {
                    return Err(err(
                        i,
                        &format!(".low{sub}"),
                        format!("low {low} must be below high {high}"),
                    ));
                }
                if spec.scale == Scale::Log && low <= 0.0 {
                    return Err(err(
                        i,
                        &format!(".low{sub}"),
                        format!("is {low}: a log scale needs low > 0"),
                    ));
                }
                if spec.scale == Scale::Log && low < MIN_LOG_LOW {
                    return Err(err(
                        i,
                        &format!(".low{sub}"),
                        format!("is {low:e}: a log scale needs low >= {MIN_LOG_LOW:e}"),
                    ));
                }
                let d = Dimension {
                    path,
                    axis,
                    tied: tied.clone(),
                    low,
                    high,
                    scale: spec.scale,
                };
                // Every value in the box must be a valid gain.
                let mut probe = Gains::paper();
                for v in [low, high] {
                    probe.get_mut(path.section, path.name).expect("schema path")[axis] = v;
                    if let Err(e) = probe.validate() {
                        return Err(err(
                            i,
                            &format!(".low{sub}"),
                            format!("bounds leave the gain's domain ({e})"),
                        ));
                    }
                }
                let covers = |o: &Dimension, a: usize| o.axis == a || o.tied.contains(&a);
                if dims.iter().any(|o| {
                    o.path == d.path && (covers(o, d.axis) || d.tied.iter().any(|&a| covers(o, a)))
                }) {
                    return Err(err(i, ".path", format!("{} is searched twice", d.label())));
                }
                dims.push(d);
            }
        }
        Ok(Self { dims })
    }

    pub fn len(&self) -> usize {
        self.dims.len()
    }

    pub fn is_empty(&self) -> bool {
        self.dims.is_empty()
    }

    /// `base` with the searched gains set from unit coordinates `u`.
    #[inline]
    pub fn apply(&self, base: &Gains, u: &[f64]) -> Gains {
        let mut g = *base;
        for (d, &ui) in self.dims.iter().zip(u) {
            let v = d.to_value(ui);
            let values = g.get_mut(d.path.section, d.path.name).expect("schema path");
            values[d.axis] = v;
            for &t in &d.tied {
                values[t] = v;
            }
        }
        g
    }

    /// `base` with the searched gains set to `values` (in search-space
    /// order, as a history row holds them): the gains that row flew, bit for
    /// bit, which the unit-box round trip of a log scale is not.
    pub fn with_values(&self, base: &Gains, values: &[f64]) -> Gains {
        let mut g = *base;
        for (d, &v) in self.dims.iter().zip(values) {
            let at = g.get_mut(d.path.section, d.path.name).expect("schema path");
            at[d.axis] = v;
            for &t in &d.tied {
                at[t] = v;
            }
        }
        g
    }

    /// The searched gains' values of `g`, in search-space order (a history
    /// row's `values`).
    pub fn values_of(&self, g: &Gains) -> Vec<f64> {
        self.dims
            .iter()
            .map(|d| g.get(d.path.section, d.path.name).expect("schema path")[d.axis])
            .collect()
    }

    /// Unit coordinates of the searched gains of `g`.
    pub fn unit_of(&self, g: &Gains) -> Vec<f64> {
        self.dims
            .iter()
            .map(|d| d.to_unit(g.get(d.path.section, d.path.name).expect("schema path")[d.axis]))
            .collect()
    }

    /// The first searched gain of `g` outside its bounds, as an error.
    pub fn check_inside(&self, g: &Gains, field: &str) -> Result<(), SpaceError> {
        for d in &self.dims {
            let values = g.get(d.path.section, d.path.name).expect("schema path");
            let v = values[d.axis];
            if let Some(&t) = d.tied.iter().find(|&&t| values[t] != v) {
                let names = d.path.axes;
                return Err(SpaceError {
                    field: field.into(),
                    message: format!(
                        "{}[{}] = {v} and [{}] = {} differ, but the search space ties them",
                        d.path.dotted(),
                        names[d.axis],
                        names[t],
                        values[t]
                    ),
                });
            }
            if !d.contains(v) {
                return Err(SpaceError {
                    field: field.into(),
                    message: format!(
                        "{} = {v} is outside the search bounds [{}, {}]",
                        d.label(),
                        d.low,
                        d.high
                    ),
                });
            }
        }
        Ok(())
    }
}

fn all_paths() -> Vec<String> {
    PATHS.iter().map(|p| p.dotted()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(json: &str) -> Vec<ParameterSpec> {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn log_scale_maps_the_midpoint_to_the_geometric_mean() {
        let s = SearchSpace::from_specs(
            &spec(r#"[{"path": "attitude.alpha", "axes": ["theta"], "low": 1, "high": 100}]"#),
            "space",
        )
        .unwrap();
        let d = &s.dims[0];
        assert_eq!(d.axis, 1);
        assert_eq!(d.to_value(0.0), 1.0);
        assert_eq!(d.to_value(1.0), 100.0);
        assert!((d.to_value(0.5) - 10.0).abs() < 1e-12);
        assert!((d.to_unit(10.0) - 0.5).abs() < 1e-12);
        let g = s.apply(&Gains::paper(), &[0.5]);
        assert!((g.attitude.alpha[1] - 10.0).abs() < 1e-12);
        assert_eq!(g.attitude.alpha[0], 50.0);
        assert_eq!(g.attitude.alpha[2], 1.0);
    }

    #[test]
    fn linear_scale_and_per_axis_bounds() {
        let s = SearchSpace::from_specs(
            &spec(r#"[{"path": "attitude.eps", "low": [0.001, 0.002, 0.003], "high": 0.5, "scale": "linear"}]"#),
            "space",
        )
        .unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(s.dims[2].low, 0.003);
        assert!((s.dims[0].to_value(0.5) - 0.2505).abs() < 1e-12);
        assert_eq!(s.dims[1].label(), "attitude.eps[theta]");
        let u = s.unit_of(&Gains::paper());
        let back = s.apply(&Gains::paper(), &u);
        for i in 0..3 {
            assert!((back.attitude.eps[i] - Gains::paper().attitude.eps[i]).abs() < 1e-15);
        }
    }

    #[test]
    fn errors_name_the_field() {
        let bad = |json: &str| SearchSpace::from_specs(&spec(json), "space").unwrap_err();
        let e = bad(r#"[{"path": "attitude.nope", "low": 1, "high": 2}]"#);
        assert_eq!(e.field, "space[0].path");
        let e = bad(r#"[{"path": "fpid.kp", "axes": ["w"], "low": 1, "high": 2}]"#);
        assert_eq!(e.field, "space[0].axes[0]");
        assert!(e.message.contains("x, y, z"));
        let e = bad(r#"[{"path": "fpid.kp", "low": 2, "high": 2}]"#);
        assert_eq!(e.field, "space[0].low[0]");
        let e = bad(r#"[{"path": "fpid.kp", "low": 0, "high": 2}]"#);
        assert!(e.message.contains("log scale"), "{e}");
        let e = bad(r#"[{"path": "fpid.fou", "low": 0.5, "high": 1.5, "scale": "linear"}]"#);
        assert!(e.message.contains("domain"), "{e}");
        let e = bad(r#"[{"path": "fpid.kp", "low": [1, 2], "high": 5}]"#);
        assert_eq!(e.field, "space[0].low");
        let e = bad(
            r#"[{"path": "fpid.kp", "low": 1, "high": 5}, {"path": "fpid.kp", "axes": ["z"], "low": 1, "high": 5}]"#,
        );
        assert!(e.message.contains("twice"));
        let e = bad(r#"[{"path": "filter.omega_f", "axes": ["x"], "low": 1, "high": 5}]"#);
        assert_eq!(e.field, "space[0].axes");
        let e = SearchSpace::from_specs(&[], "space").unwrap_err();
        assert_eq!(e.field, "space");
    }
}
