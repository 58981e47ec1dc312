//! Scenario entries with distributions, drawn into concrete flights.
//!
//! Any number in a scenario object may be a distribution:
//! `{"uniform": [lo, hi]}`, `{"loguniform": [lo, hi]}`,
//! `{"normal": [mean, sd], "clip": [lo, hi]}` (clip optional) or
//! `{"choice": [v, …]}` (any JSON values, themselves possibly holding
//! distributions). An entry's `draws` (default 1) says how many flights it
//! stands for. The draws are made once per run from one seed with ChaCha8:
//! entries in order, and within an entry each draw walks the object in key
//! order, then takes the draw's noise seed when the entry gives none. So
//! every candidate flies the same flights (common random numbers), and the
//! same seed gives the same flights on any machine.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::sim::Scenario;
use crate::sim::scenario::{MAX_DRAWS, ScenarioSpec};

/// A distribution or scenario that cannot be drawn, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct DrawError {
    pub field: String,
    pub message: String,
}

fn derr(field: impl Into<String>, message: impl Into<String>) -> DrawError {
    DrawError {
        field: field.into(),
        message: message.into(),
    }
}

const KINDS: [&str; 4] = ["uniform", "loguniform", "normal", "choice"];

/// Is this object a distribution (rather than a part of a scenario)?
fn is_distribution(map: &serde_json::Map<String, Value>) -> bool {
    map.keys().any(|k| KINDS.contains(&k.as_str()))
}

/// Two finite numbers `[a, b]`.
fn pair(v: &Value, field: &str) -> Result<(f64, f64), DrawError> {
    let bad = || derr(field, "must be an array of two finite numbers");
    let a = v.as_array().filter(|a| a.len() == 2).ok_or_else(bad)?;
    let (x, y) = (
        a[0].as_f64().ok_or_else(bad)?,
        a[1].as_f64().ok_or_else(bad)?,
    );
    if x.is_finite() && y.is_finite() {
        Ok((x, y))
    } else {
        Err(bad())
    }
}

/// Draws one value from a distribution object.
fn sample(
    map: &serde_json::Map<String, Value>,
    rng: &mut ChaCha8Rng,
    field: &str,
) -> Result<Value, DrawError> {
    let kind = *KINDS
        .iter()
        .find(|k| map.contains_key(**k))
        .expect("checked by is_distribution");
    let allowed: &[&str] = if kind == "normal" {
        &["normal", "clip"]
    } else {
        &[kind]
    };
    if let Some(extra) = map.keys().find(|k| !allowed.contains(&k.as_str())) {
        return Err(derr(
            format!("{field}.{extra}"),
            format!(
                "unexpected beside '{kind}': a distribution is one of {{\"uniform\": [lo, hi]}}, {{\"loguniform\": [lo, hi]}}, {{\"normal\": [mean, sd], \"clip\": [lo, hi]}}, {{\"choice\": [...]}}"
            ),
        ));
    }
    let f = format!("{field}.{kind}");
    let number = |x: f64| {
        serde_json::Number::from_f64(x)
            .map(Value::Number)
            .ok_or_else(|| derr(&f, "drew a non-finite number"))
    };
    match kind {
        "uniform" => {
            let (lo, hi) = pair(&map[kind], &f)?;
            if lo > hi {
                return Err(derr(&f, format!("[{lo}, {hi}]: lo must be <= hi")));
            }
            let u: f64 = rng.random();
            number((lo + u * (hi - lo)).clamp(lo, hi))
        }
        "loguniform" => {
            let (lo, hi) = pair(&map[kind], &f)?;
            if !(lo > 0.0 && lo <= hi) {
                return Err(derr(&f, format!("[{lo}, {hi}]: must have 0 < lo <= hi")));
            }
            let u: f64 = rng.random();
            number((lo.ln() + u * (hi / lo).ln()).exp().clamp(lo, hi))
        }
        "normal" => {
            let (mean, sd) = pair(&map[kind], &f)?;
            if sd < 0.0 {
                return Err(derr(&f, format!("sd is {sd}, must be >= 0")));
            }
            let clip = match map.get("clip") {
                None => None,
                Some(c) => {
                    let (lo, hi) = pair(c, &format!("{field}.clip"))?;
                    if lo > hi {
                        return Err(derr(
                            format!("{field}.clip"),
                            format!("[{lo}, {hi}]: lo must be <= hi"),
                        ));
                    }
                    Some((lo, hi))
                }
            };
            let w: f64 = StandardNormal.sample(rng);
            let x = mean + sd * w;
            number(match clip {
                Some((lo, hi)) => x.clamp(lo, hi),
                None => x,
            })
        }
        _ => {
            let options = map[kind]
                .as_array()
                .filter(|a| !a.is_empty())
                .ok_or_else(|| derr(&f, "must be a non-empty array of values"))?;
            let i = rng.random_range(0..options.len());
            draw_value(&options[i], rng, &format!("{f}[{i}]"))
        }
    }
}

/// `v` with every distribution in it replaced by one draw.
pub fn draw_value(v: &Value, rng: &mut ChaCha8Rng, field: &str) -> Result<Value, DrawError> {
    Ok(match v {
        Value::Object(map) if is_distribution(map) => sample(map, rng, field)?,
        Value::Object(map) => {
            let mut out = serde_json::Map::new();
            for (k, x) in map {
                out.insert(k.clone(), draw_value(x, rng, &format!("{field}.{k}"))?);
            }
            Value::Object(out)
        }
        Value::Array(a) => Value::Array(
            a.iter()
                .enumerate()
                .map(|(i, x)| draw_value(x, rng, &format!("{field}[{i}]")))
                .collect::<Result<_, _>>()?,
        ),
        other => other.clone(),
    })
}

/// Does `v` hold a distribution anywhere?
pub fn has_distribution(v: &Value) -> bool {
    match v {
        Value::Object(map) => is_distribution(map) || map.values().any(has_distribution),
        Value::Array(a) => a.iter().any(has_distribution),
        _ => false,
    }
}

/// One concrete flight of an objective or validation set.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    /// Index of the scenario entry it was drawn from.
    pub group: usize,
    pub label: String,
    /// Its share of the entry's weight: `weight / draws`.
    pub weight: f64,
    pub scenario: Scenario,
    pub seed: u64,
}

impl Flight {
    /// The flight as a scenario object that `simulate --scenario` reads.
    pub fn to_spec(&self) -> ScenarioSpec {
        ScenarioSpec {
            label: Some(self.label.clone()),
            weight: Some(self.weight),
            ..self.scenario.to_spec(self.seed)
        }
    }
}

/// What a scenario entry's fields other than its parts say.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct EntryHead {
    #[serde(default)]
    draws: Option<Value>,
    #[serde(default)]
    seed: Option<Value>,
}

/// Draws every entry's flights. `field` names the list (`scenarios`,
/// `validation.scenarios`) in errors.
pub fn draw_flights(entries: &[Value], seed: u64, field: &str) -> Result<Vec<Flight>, DrawError> {
    if entries.is_empty() {
        return Err(derr(field, "must list at least one scenario"));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut groups: Vec<(String, Vec<Flight>)> = Vec::new();
    for (i, entry) in entries.iter().enumerate() {
        let at = format!("{field}[{i}]");
        let obj = entry.as_object().ok_or_else(|| {
            derr(
                &at,
                "must be a scenario object such as {\"name\": \"gusty\"}",
            )
        })?;
        let head: EntryHead = serde_json::from_value(Value::Object(
            obj.iter()
                .filter(|(k, _)| *k == "draws" || *k == "seed")
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
        ))
        .unwrap_or_default();
        let draws = match &head.draws {
            None => 1,
            Some(v) => v
                .as_u64()
                .filter(|n| (1..=MAX_DRAWS as u64).contains(n))
                .ok_or_else(|| {
                    derr(
                        format!("{at}.draws"),
                        format!("is {v}, must be a whole number from 1 to {MAX_DRAWS}"),
                    )
                })? as usize,
        };
        if head.draws.is_none() && has_distribution(entry) {
            return Err(derr(
                format!("{at}.draws"),
                "is missing: an entry with distributions says how many flights to draw (1 to 1024)",
            ));
        }
        let mut flights = Vec::with_capacity(draws);
        for _ in 0..draws {
            let mut drawn = draw_value(entry, &mut rng, &at)?;
            // A seed is a whole number as JSON Schema sees one: 3.0 is 3.
            if let Some(seed) = drawn.get_mut("seed")
                && let Some(x) = seed.as_f64()
                && !seed.is_u64()
                && x.fract() == 0.0
                && (0.0..1.8e19).contains(&x)
            {
                *seed = Value::from(x as u64);
            }
            let spec: ScenarioSpec = serde_path_to_error::deserialize(&drawn).map_err(|e| {
                let (p, message) = super::objective::field_and_message(&e);
                derr(
                    if p.is_empty() {
                        at.clone()
                    } else {
                        format!("{at}.{p}")
                    },
                    message,
                )
            })?;
            let scenario = spec
                .build()
                .map_err(|e| derr(format!("{at}.{}", e.field), e.message))?;
            // A draw without its own seed gets one, so that noisy draws differ.
            let seed = match spec.seed {
                Some(s) => s,
                None if head.draws.is_some() => rng.next_u64(),
                None => 0,
            };
            let base = spec
                .label
                .clone()
                .unwrap_or_else(|| spec.name.map_or("custom".into(), |n| n.to_string()));
            flights.push(Flight {
                group: i,
                label: base,
                weight: spec.weight.unwrap_or(1.0) / draws as f64,
                scenario,
                seed,
            });
        }
        let base = flights[0].label.clone();
        groups.push((base, flights));
    }
    // Labels unique within the set: `name#k` for draws, `name#seed` for
    // single entries that share a name (as before draws existed).
    let mut out = Vec::new();
    for (base, flights) in &groups {
        let shared = groups.iter().filter(|(b, _)| b == base).count() > 1;
        let many = flights.len() > 1;
        for (k, f) in flights.iter().enumerate() {
            let mut f = f.clone();
            f.label = match (many, shared) {
                (true, true) => format!("{base}[{}]#{}", f.group, k + 1),
                (true, false) => format!("{base}#{}", k + 1),
                (false, true) => format!("{base}#{}", f.seed),
                (false, false) => base.clone(),
            };
            out.push(f);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn draws(entry: Value, seed: u64) -> Vec<Flight> {
        draw_flights(&[entry], seed, "scenarios").unwrap()
    }

    #[test]
    fn every_distribution_stays_in_its_bounds_and_repeats_from_its_seed() {
        let entry = json!({
            "name": "realistic",
            "draws": 200,
            "duration": {"uniform": [5, 10]},
            "inertia_scale": [{"loguniform": [0.8, 1.25]}, {"normal": [1.0, 0.5], "clip": [0.9, 1.1]}, 1.0],
            "actuation": {"rotors": {"tau_m": {"choice": [0.01, 0.04]}}}
        });
        let a = draws(entry.clone(), 7);
        assert_eq!(a.len(), 200);
        let mut clipped = 0;
        for f in &a {
            let s = &f.scenario;
            assert!((5.0..=10.0).contains(&s.duration));
            assert!((0.8..=1.25).contains(&s.inertia_scale[0]));
            assert!((0.9..=1.1).contains(&s.inertia_scale[1]));
            clipped += usize::from(s.inertia_scale[1] == 0.9 || s.inertia_scale[1] == 1.1);
            assert_eq!(s.inertia_scale[2], 1.0);
            match s.actuation {
                crate::sim::scenario::Actuation::Rotors {
                    tau_m,
                    omega_max_ratio,
                } => {
                    assert!(tau_m == 0.01 || tau_m == 0.04);
                    assert_eq!(omega_max_ratio, 1.6, "the base's, not overridden");
                }
                _ => panic!("rotors expected"),
            }
            assert!((f.weight - 1.0 / 200.0).abs() < 1e-18);
        }
        // sd 0.5 against a clip of ±0.1: most draws are clipped.
        assert!(clipped > 150, "{clipped}");
        // Both choices occur, and the draws are not all alike.
        let lags: Vec<f64> = a
            .iter()
            .map(|f| match f.scenario.actuation {
                crate::sim::scenario::Actuation::Rotors { tau_m, .. } => tau_m,
                _ => 0.0,
            })
            .collect();
        assert!(lags.contains(&0.01) && lags.contains(&0.04));
        let seeds: std::collections::HashSet<u64> = a.iter().map(|f| f.seed).collect();
        assert_eq!(seeds.len(), 200, "each draw has its own noise seed");
        assert_eq!(draws(entry.clone(), 7), a, "same seed, same draws");
        assert_ne!(draws(entry, 8), a, "other seed, other draws");
    }

    #[test]
    fn uniform_and_loguniform_fill_their_range() {
        let entry = json!({"draws": 1000, "inertia_scale": [{"uniform": [0.5, 1.5]}, {"loguniform": [0.5, 2.0]}, 1]});
        let a = draws(entry, 1);
        let x: Vec<f64> = a.iter().map(|f| f.scenario.inertia_scale[0]).collect();
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        assert!((mean - 1.0).abs() < 0.03, "{mean}");
        // Log-uniform on [0.5, 2]: half the draws below 1.
        let below = a
            .iter()
            .filter(|f| f.scenario.inertia_scale[1] < 1.0)
            .count();
        assert!((430..570).contains(&below), "{below}");
    }

    #[test]
    fn bad_distributions_name_the_field() {
        let bad = |entry: Value| draw_flights(&[entry], 0, "scenarios").unwrap_err();
        let e = bad(json!({"draws": 2, "duration": {"uniform": [10, 5]}}));
        assert_eq!(e.field, "scenarios[0].duration.uniform");
        let e = bad(json!({"draws": 2, "duration": {"loguniform": [0, 5]}}));
        assert_eq!(e.field, "scenarios[0].duration.loguniform");
        let e = bad(json!({"draws": 2, "duration": {"normal": [5, -1]}}));
        assert_eq!(e.field, "scenarios[0].duration.normal");
        let e = bad(json!({"draws": 2, "duration": {"choice": []}}));
        assert_eq!(e.field, "scenarios[0].duration.choice");
        let e = bad(json!({"draws": 2, "duration": {"uniform": [1, 2], "clip": [0, 1]}}));
        assert_eq!(e.field, "scenarios[0].duration.clip");
        let e = bad(json!({"duration": {"uniform": [1, 2]}}));
        assert_eq!(e.field, "scenarios[0].draws");
        let e = bad(json!({"draws": 0}));
        assert_eq!(e.field, "scenarios[0].draws");
        let e = bad(json!({"draws": 2000}));
        assert!(e.message.contains("1024"), "{e}");
        // A drawn value is validated like a written one.
        let e = bad(json!({"draws": 3, "inertia_scale": [{"uniform": [-2, -1]}, 1, 1]}));
        assert_eq!(e.field, "scenarios[0].inertia_scale[0]");
    }

    #[test]
    fn single_entries_keep_their_old_labels_and_seeds() {
        let f = draw_flights(
            &[
                json!({"name": "realistic", "seed": 1}),
                json!({"name": "realistic", "seed": 2}),
                json!({"name": "nominal"}),
            ],
            99,
            "scenarios",
        )
        .unwrap();
        let labels: Vec<&str> = f.iter().map(|f| f.label.as_str()).collect();
        assert_eq!(labels, ["realistic#1", "realistic#2", "nominal"]);
        assert_eq!(f[2].seed, 0);
        assert_eq!(f[2].weight, 1.0);
    }
}
