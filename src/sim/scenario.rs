//! The scenarios of docs/model.md §7: what differs from the ideal loop.
//!
//! A scenario is plain data (plant deviations, disturbances, actuation,
//! measurement errors), built from its name; the loop reads it and nothing
//! else decides what a scenario does.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::reference::Reference;
use crate::lanes::Real;
use crate::names::{Named, named_enum};
use std::str::FromStr;

named_enum! {
    /// The named scenarios.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
    #[serde(rename_all = "lowercase")]
    pub enum ScenarioName {
        Nominal = "nominal",
        Mass = "mass",
        Gusty = "gusty",
        Realistic = "realistic",
    }
}

impl FromStr for ScenarioName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::from_name(s)
            .ok_or_else(|| format!("unknown scenario '{s}', valid: {}", Self::name_list()))
    }
}

/// Relative mass change Δ(t), piecewise linear through its knots and held at
/// the last knot's value after it (and at the first's before it).
#[derive(Debug, Clone, PartialEq)]
pub struct MassProfile {
    pub knots: Vec<(f64, f64)>,
}

impl MassProfile {
    /// The payload of section V.B: picked up at 10–11 s, sprayed out by 35 s.
    pub fn paper() -> Self {
        Self {
            knots: vec![
                (0.0, 0.0),
                (10.0, 0.0),
                (11.0, 0.3),
                (25.0, 0.3),
                (35.0, 0.0),
            ],
        }
    }

    #[inline]
    pub fn delta(&self, t: f64) -> f64 {
        let k = &self.knots;
        if t <= k[0].0 {
            return k[0].1;
        }
        for w in k.windows(2) {
            let ((t0, d0), (t1, d1)) = (w[0], w[1]);
            if t <= t1 {
                return d0 + (d1 - d0) * (t - t0) / (t1 - t0);
            }
        }
        k[k.len() - 1].1
    }
}

/// Roll, pitch or yaw: the body axis a torque acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TorqueAxis {
    Roll,
    Pitch,
    Yaw,
}

/// x, y or z: the inertial axis a force acts along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ForceAxis {
    X,
    Y,
    Z,
}

/// `amplitude·sin(2π·frequency·t + phase)` on one body axis, from t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TorqueSine {
    pub axis: TorqueAxis,
    /// N·m.
    pub amplitude: f64,
    /// Hz.
    pub frequency: f64,
    /// rad.
    #[serde(default)]
    pub phase: f64,
}

/// A constant yaw torque `size` from `time` on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct YawStep {
    /// s.
    pub time: f64,
    /// N·m.
    pub size: f64,
}

/// A raised-cosine force `amplitude/2·(1 − cos(2π(t − start)/length))` for
/// `start ≤ t ≤ start + length`: it peaks at `amplitude` half-way.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gust {
    pub axis: ForceAxis,
    /// s.
    pub start: f64,
    /// s.
    pub length: f64,
    /// Peak force, N.
    pub amplitude: f64,
}

/// Most torque sinusoids a scenario may have: the loop keeps their phasors
/// in a fixed array, so that a run allocates nothing for them.
pub const MAX_TORQUE_SINES: usize = 6;

/// External forces and torques on the body: any number of force gusts, up
/// to [`MAX_TORQUE_SINES`] torque sinusoids and a yaw step.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbance {
    pub torques: Vec<TorqueSine>,
    pub yaw_step: Option<YawStep>,
    pub gusts: Vec<Gust>,
}

impl Disturbance {
    /// The `gusty` set of docs/model.md §7: sinusoidal roll/pitch torques, a
    /// yaw step at 5 s, and two raised-cosine force gusts (x at 15–17 s, y
    /// at 30–32 s).
    pub fn gusty() -> Self {
        Self {
            torques: vec![
                TorqueSine {
                    axis: TorqueAxis::Roll,
                    amplitude: 5e-3,
                    frequency: 0.7,
                    phase: 0.0,
                },
                TorqueSine {
                    axis: TorqueAxis::Pitch,
                    amplitude: 5e-3,
                    frequency: 0.9,
                    phase: 1.0,
                },
            ],
            yaw_step: Some(YawStep {
                time: 5.0,
                size: 2e-3,
            }),
            gusts: vec![
                Gust {
                    axis: ForceAxis::X,
                    start: 15.0,
                    length: 2.0,
                    amplitude: 0.5,
                },
                Gust {
                    axis: ForceAxis::Y,
                    start: 30.0,
                    length: 2.0,
                    amplitude: 0.5,
                },
            ],
        }
    }

    pub fn is_none(&self) -> bool {
        self.torques.is_empty() && self.yaw_step.is_none() && self.gusts.is_empty()
    }

    /// `(force, torque)` at time `t`, N and N·m.
    pub fn eval(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        let mut torque = [0.0; 3];
        for s in &self.torques {
            torque[s.axis as usize] +=
                s.amplitude * libm::sin(2.0 * PI * s.frequency * t + s.phase);
        }
        self.loads(t, torque)
    }

    /// `(force, torque)` at time `t`, given the torque sinusoids' sum there
    /// (the loop's stepped version is `sim::loads`: the same operations).
    #[inline]
    fn loads(&self, t: f64, sines: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let mut force = [0.0; 3];
        for g in &self.gusts {
            if (g.start..=g.start + g.length).contains(&t) {
                force[g.axis as usize] += 0.5
                    * g.amplitude
                    * (1.0 - Real::sin_cos(2.0 * PI / g.length * (t - g.start)).1);
            }
        }
        let mut torque = sines;
        if let Some(step) = self.yaw_step
            && t >= step.time
        {
            torque[2] += step.size;
        }
        (force, torque)
    }
}

/// How commanded inputs reach the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation {
    /// The plant receives (U1, u2, u3, u4) exactly (the paper's assumption).
    Ideal,
    /// Rotors saturate at `omega_max_ratio` × hover speed and follow their
    /// commands with a first-order lag `tau_m`, integrated with the body.
    Rotors { omega_max_ratio: f64, tau_m: f64 },
}

/// Scales on the default measurement σ of docs/model.md §7.1, per component group.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseScale {
    pub position: f64,
    pub velocity: f64,
    pub angles: f64,
    pub rates: f64,
}

impl Default for NoiseScale {
    fn default() -> Self {
        Self {
            position: 1.0,
            velocity: 1.0,
            angles: 1.0,
            rates: 1.0,
        }
    }
}

/// First-order Gauss–Markov errors on what the controllers read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Scales on the spec's σ (position 5e-3 m, velocity 1e-2 m/s, angles
    /// 2e-3 rad, rates 1e-2 rad/s).
    pub scale: NoiseScale,
    /// Correlation time τ_n, s.
    pub tau: f64,
}

impl Noise {
    pub fn paper() -> Self {
        Self {
            scale: NoiseScale::default(),
            tau: 0.05,
        }
    }

    /// Stationary standard deviation per rigid-body state component.
    pub fn sigma(&self) -> [f64; 12] {
        let s = self.scale;
        let (p, v, a, r) = (
            5e-3 * s.position,
            1e-2 * s.velocity,
            2e-3 * s.angles,
            1e-2 * s.rates,
        );
        [p, p, p, a, a, a, v, v, v, r, r, r]
    }
}

/// Everything a scenario changes.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The built-in it starts from (`nominal` for one declared from parts).
    pub name: ScenarioName,
    /// Default duration, s.
    pub duration: f64,
    pub reference: Reference,
    pub mass: Option<MassProfile>,
    /// Plant inertias relative to the nominal ones (Ix, Iy, Iz).
    pub inertia_scale: [f64; 3],
    pub disturbance: Disturbance,
    pub actuation: Actuation,
    pub noise: Option<Noise>,
}

impl Scenario {
    pub fn new(name: ScenarioName) -> Self {
        let ideal = Scenario {
            name,
            duration: 40.0,
            reference: Reference::default(),
            mass: None,
            inertia_scale: [1.0; 3],
            disturbance: Disturbance::default(),
            actuation: Actuation::Ideal,
            noise: None,
        };
        match name {
            ScenarioName::Nominal => ideal,
            ScenarioName::Mass => Scenario {
                mass: Some(MassProfile::paper()),
                ..ideal
            },
            ScenarioName::Gusty => Scenario {
                inertia_scale: [1.15, 1.15, 1.10],
                disturbance: Disturbance::gusty(),
                ..ideal
            },
            ScenarioName::Realistic => Scenario {
                actuation: Actuation::Rotors {
                    omega_max_ratio: 1.6,
                    tau_m: 0.02,
                },
                noise: Some(Noise::paper()),
                ..Scenario::new(ScenarioName::Gusty)
            },
        }
    }

    /// This scenario with every part written out: building it gives this
    /// scenario again, whatever the built-ins' defaults.
    pub fn to_spec(&self, seed: u64) -> ScenarioSpec {
        ScenarioSpec {
            name: Some(self.name),
            seed: Some(seed),
            duration: Some(self.duration),
            reference: Some(self.reference.clone()),
            mass: Some(match &self.mass {
                None => MassSpec::Off(Off::None),
                Some(p) => MassSpec::Knots {
                    knots: p.knots.clone(),
                },
            }),
            inertia_scale: Some(self.inertia_scale),
            disturbance: Some(if self.disturbance.is_none() {
                DisturbanceSpec::Off(Off::None)
            } else {
                DisturbanceSpec::On(DisturbanceParts {
                    // Events after the flight never act: left out, so that
                    // the object passes the checks of declared events.
                    torques: Some(self.disturbance.torques.clone()),
                    yaw_step: Some(match self.disturbance.yaw_step {
                        Some(y) if y.time <= self.duration => YawStepSpec::On(y),
                        _ => YawStepSpec::Off(Off::None),
                    }),
                    gusts: Some(
                        self.disturbance
                            .gusts
                            .iter()
                            .filter(|g| g.start <= self.duration)
                            .copied()
                            .collect(),
                    ),
                })
            }),
            actuation: Some(match self.actuation {
                Actuation::Ideal => ActuationSpec::Ideal(IdealWord::Ideal),
                Actuation::Rotors {
                    omega_max_ratio,
                    tau_m,
                } => ActuationSpec::Rotors {
                    rotors: RotorParts {
                        omega_max_ratio: Some(omega_max_ratio),
                        tau_m: Some(tau_m),
                    },
                },
            }),
            noise: Some(match self.noise {
                None => NoiseSpec::Off(Off::None),
                Some(n) => NoiseSpec::On(NoiseParts {
                    scale: Some(n.scale),
                    tau: Some(n.tau),
                }),
            }),
            ..ScenarioSpec::default()
        }
    }
}

/// The word `"none"`: a part switched off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Off {
    None,
}

/// The word `"ideal"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IdealWord {
    Ideal,
}

/// A payload of `mass` kg, picked up at `pick_up` s over `ramp` s and, if
/// `drop` is given, let go at `drop` s over `ramp` s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Payload {
    pub mass: f64,
    pub pick_up: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop: Option<f64>,
    #[serde(default = "one_second")]
    pub ramp: f64,
}

fn one_second() -> f64 {
    1.0
}

/// `"mass"`: `"none"`, `{"knots": [[t, Δ], …]}` (Δ relative to the
/// vehicle's mass) or `{"payload": {…}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "must be \"none\", {\"knots\": [[t, Δ], …]} or {\"payload\": {…}}"
)]
pub enum MassSpec {
    Off(Off),
    Knots { knots: Vec<(f64, f64)> },
    Payload { payload: Payload },
}

/// `"yaw_step"`: `"none"` or `{"time", "size"}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "must be \"none\" or {\"time\", \"size\"}")]
pub enum YawStepSpec {
    Off(Off),
    On(YawStep),
}

/// The parts of a disturbance; each one given replaces the base scenario's.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceParts {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torques: Option<Vec<TorqueSine>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw_step: Option<YawStepSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gusts: Option<Vec<Gust>>,
}

/// `"disturbance"`: `"none"` or its parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "must be \"none\" or an object of \"torques\", \"yaw_step\" and \"gusts\""
)]
pub enum DisturbanceSpec {
    Off(Off),
    On(DisturbanceParts),
}

/// Rotor parameters; a missing one keeps the base scenario's (or
/// `realistic`'s: 1.6 and 0.02 s).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotorParts {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega_max_ratio: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau_m: Option<f64>,
}

/// `"actuation"`: `"ideal"` or `{"rotors": {…}}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "must be \"ideal\" or {\"rotors\": {\"omega_max_ratio\", \"tau_m\"}}"
)]
pub enum ActuationSpec {
    Ideal(IdealWord),
    Rotors { rotors: RotorParts },
}

/// Noise parameters; a missing one keeps the base scenario's (or the
/// spec's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseParts {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<NoiseScale>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau: Option<f64>,
}

/// `"noise"`: `"none"` or its parts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "must be \"none\" or an object of \"scale\" and \"tau\""
)]
pub enum NoiseSpec {
    Off(Off),
    On(NoiseParts),
}

/// Can `s` name a flight in reports? It heads a column of `history.csv`
/// (unquoted, as every header there) and a row of Markdown tables, so the
/// characters that would split or break those are not allowed.
fn is_label(s: &str) -> bool {
    !s.is_empty()
        && !s
            .chars()
            .any(|c| c.is_control() || matches!(c, ',' | '"' | '|'))
}

/// A scenario object, as objective files and `simulate --scenario FILE`
/// write it: a built-in (`name`, default `nominal`) with any of its parts
/// replaced. `weight` and `draws` matter only inside an objective.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<ScenarioName>,
    /// A label for reports (default: the name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// Noise seed; default 0, or one per draw from the objective's seed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Weight of this entry (all its draws together) in the objective.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight: Option<f64>,
    /// Flights drawn from this entry's distributions (1 to 1024).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draws: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<Reference>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass: Option<MassSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_scale: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<DisturbanceSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuation: Option<ActuationSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseSpec>,
}

/// An invalid scenario, naming the field (relative to the scenario object).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ScenarioError {
    pub field: String,
    pub message: String,
}

fn serr(field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
    ScenarioError {
        field: field.into(),
        message: message.into(),
    }
}

/// `Ok` when `v` is finite and inside `[lo, hi]` (bounds as given).
fn check(field: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), ScenarioError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(serr(field, format!("is {v}, must be {what}")))
    }
}

/// Most draws an objective's scenario entry may ask for.
pub const MAX_DRAWS: usize = 1024;

impl ScenarioSpec {
    /// The scenario this object declares, validated.
    pub fn build(&self) -> Result<Scenario, ScenarioError> {
        use super::run::MAX_DURATION;
        let mut sc = Scenario::new(self.name.unwrap_or(ScenarioName::Nominal));
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0 && d <= MAX_DURATION) {
                return Err(serr(
                    "duration",
                    format!("is {d}, must be a number of seconds in (0, {MAX_DURATION}]"),
                ));
            }
            sc.duration = d;
        }
        let t_end = sc.duration;
        if let Some(w) = self.weight
            && !(w.is_finite() && w > 0.0 && w <= 1e6)
        {
            return Err(serr(
                "weight",
                format!("is {w:e}, must be a number > 0 and at most 1e6"),
            ));
        }
        if let Some(n) = self.draws
            && !(1..=MAX_DRAWS).contains(&n)
        {
            return Err(serr("draws", format!("is {n}, must be 1 to {MAX_DRAWS}")));
        }
        if let Some(label) = &self.label
            && !is_label(label)
        {
            return Err(serr(
                "label",
                format!(
                    "is {label:?}, must be non-empty text without control characters, ',', '\"' or '|' \
                     (it heads a column of history.csv and a row of report.md's tables)"
                ),
            ));
        }
        if let Some(r) = &self.reference {
            r.validate()
                .map_err(|(f, m)| serr(format!("reference{f}"), m))?;
            sc.reference = r.clone();
        }
        match &self.mass {
            None => {}
            Some(MassSpec::Off(_)) => sc.mass = None,
            Some(MassSpec::Knots { knots }) => {
                if knots.is_empty() {
                    return Err(serr("mass.knots", "must list at least one [t, Δ] knot"));
                }
                for (i, &(t, d)) in knots.iter().enumerate() {
                    check(
                        &format!("mass.knots[{i}][0]"),
                        t,
                        0.0,
                        f64::MAX,
                        "a time >= 0 s",
                    )?;
                    check(
                        &format!("mass.knots[{i}][1]"),
                        d,
                        -0.9,
                        100.0,
                        "a relative mass change in [-0.9, 100]",
                    )?;
                    if i > 0 && t <= knots[i - 1].0 {
                        return Err(serr(
                            format!("mass.knots[{i}][0]"),
                            format!(
                                "is {t} s, knots must be in increasing time order (after {} s)",
                                knots[i - 1].0
                            ),
                        ));
                    }
                }
                sc.mass = Some(MassProfile {
                    knots: knots.clone(),
                });
            }
            Some(MassSpec::Payload { payload: p }) => {
                let m0 = crate::model::Vehicle::PAPER.m;
                check(
                    "mass.payload.mass",
                    p.mass,
                    0.0,
                    100.0 * m0,
                    "a mass in kg >= 0",
                )?;
                check(
                    "mass.payload.ramp",
                    p.ramp,
                    1e-3,
                    t_end,
                    "in [0.001 s, duration]",
                )?;
                check(
                    "mass.payload.pick_up",
                    p.pick_up,
                    0.0,
                    t_end,
                    "a time in [0, duration]",
                )?;
                let d = p.mass / m0;
                let mut knots = vec![(0.0, 0.0), (p.pick_up, 0.0), (p.pick_up + p.ramp, d)];
                if p.pick_up == 0.0 {
                    knots.remove(0);
                }
                if let Some(drop) = p.drop {
                    check(
                        "mass.payload.drop",
                        drop,
                        p.pick_up + p.ramp,
                        f64::MAX,
                        &format!("a time >= pick_up + ramp ({} s)", p.pick_up + p.ramp),
                    )?;
                    if drop > p.pick_up + p.ramp {
                        knots.push((drop, d));
                    }
                    knots.push((drop + p.ramp, 0.0));
                }
                sc.mass = Some(MassProfile { knots });
            }
        }
        if let Some(s) = self.inertia_scale {
            for (i, v) in s.into_iter().enumerate() {
                check(
                    &format!("inertia_scale[{i}]"),
                    v,
                    0.1,
                    10.0,
                    "a factor in [0.1, 10]",
                )?;
            }
            sc.inertia_scale = s;
        }
        // Times are checked against the flight only for parts declared
        // here: a built-in shortened to a few seconds keeps its later events.
        let (mut own_yaw, mut own_gusts) = (false, false);
        match &self.disturbance {
            None => {}
            Some(DisturbanceSpec::Off(_)) => sc.disturbance = Disturbance::default(),
            Some(DisturbanceSpec::On(parts)) => {
                let d = &mut sc.disturbance;
                if let Some(t) = &parts.torques {
                    d.torques = t.clone();
                }
                own_yaw = parts.yaw_step.is_some();
                own_gusts = parts.gusts.is_some();
                match parts.yaw_step {
                    None => {}
                    Some(YawStepSpec::Off(_)) => d.yaw_step = None,
                    Some(YawStepSpec::On(y)) => d.yaw_step = Some(y),
                }
                if let Some(g) = &parts.gusts {
                    d.gusts = g.clone();
                }
            }
        }
        let d = &sc.disturbance;
        if d.torques.len() > MAX_TORQUE_SINES {
            return Err(serr(
                "disturbance.torques",
                format!(
                    "lists {} sinusoids, at most {MAX_TORQUE_SINES} are allowed",
                    d.torques.len()
                ),
            ));
        }
        for (i, s) in d.torques.iter().enumerate() {
            let f = |k: &str| format!("disturbance.torques[{i}].{k}");
            check(
                &f("amplitude"),
                s.amplitude,
                -1.0,
                1.0,
                "a torque in [-1, 1] N·m",
            )?;
            check(
                &f("frequency"),
                s.frequency,
                0.0,
                100.0,
                "a frequency in [0, 100] Hz",
            )?;
            check(
                &f("phase"),
                s.phase,
                -1e3,
                1e3,
                "a phase in [-1000, 1000] rad",
            )?;
        }
        let horizon = |own: bool| if own { t_end } else { f64::MAX };
        if let Some(y) = d.yaw_step {
            check(
                "disturbance.yaw_step.time",
                y.time,
                0.0,
                horizon(own_yaw),
                "a time in [0, duration]",
            )?;
            check(
                "disturbance.yaw_step.size",
                y.size,
                -1.0,
                1.0,
                "a torque in [-1, 1] N·m",
            )?;
        }
        for (i, g) in d.gusts.iter().enumerate() {
            let f = |k: &str| format!("disturbance.gusts[{i}].{k}");
            let t_end = horizon(own_gusts);
            check(&f("start"), g.start, 0.0, t_end, "a time in [0, duration]")?;
            check(
                &f("length"),
                g.length,
                1e-3,
                t_end,
                "a time in [0.001 s, duration]",
            )?;

            check(
                &f("amplitude"),
                g.amplitude,
                -50.0,
                50.0,
                "a force in [-50, 50] N",
            )?;
        }
        match self.actuation {
            None => {}
            Some(ActuationSpec::Ideal(_)) => sc.actuation = Actuation::Ideal,
            Some(ActuationSpec::Rotors { rotors }) => {
                let (r0, t0) = match sc.actuation {
                    Actuation::Rotors {
                        omega_max_ratio,
                        tau_m,
                    } => (omega_max_ratio, tau_m),
                    Actuation::Ideal => (1.6, 0.02),
                };
                let omega_max_ratio = rotors.omega_max_ratio.unwrap_or(r0);
                let tau_m = rotors.tau_m.unwrap_or(t0);
                check(
                    "actuation.rotors.omega_max_ratio",
                    omega_max_ratio,
                    1.0 + 1e-9,
                    10.0,
                    "a ratio to hover speed in (1, 10]",
                )?;
                check(
                    "actuation.rotors.tau_m",
                    tau_m,
                    1e-3,
                    1.0,
                    "a time in [0.001, 1] s",
                )?;
                sc.actuation = Actuation::Rotors {
                    omega_max_ratio,
                    tau_m,
                };
            }
        }
        match self.noise {
            None => {}
            Some(NoiseSpec::Off(_)) => sc.noise = None,
            Some(NoiseSpec::On(parts)) => {
                let base = sc.noise.unwrap_or_else(Noise::paper);
                let n = Noise {
                    scale: parts.scale.unwrap_or(base.scale),
                    tau: parts.tau.unwrap_or(base.tau),
                };
                for (k, v) in [
                    ("position", n.scale.position),
                    ("velocity", n.scale.velocity),
                    ("angles", n.scale.angles),
                    ("rates", n.scale.rates),
                ] {
                    check(
                        &format!("noise.scale.{k}"),
                        v,
                        0.0,
                        1e3,
                        "a factor in [0, 1000]",
                    )?;
                }
                check("noise.tau", n.tau, 1e-3, 1e3, "a time in [0.001, 1000] s")?;
                sc.noise = Some(n);
            }
        }
        Ok(sc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mass_profile_passes_through_its_knots() {
        let m = MassProfile::paper();
        for (t, d) in [
            (0.0, 0.0),
            (10.0, 0.0),
            (10.5, 0.15),
            (11.0, 0.3),
            (25.0, 0.3),
        ] {
            assert!((m.delta(t) - d).abs() < 1e-12, "{t}");
        }
        assert!((m.delta(30.0) - 0.15).abs() < 1e-12);
        assert_eq!(m.delta(35.0), 0.0);
        assert_eq!(m.delta(39.0), 0.0);
    }

    #[test]
    fn gusts_are_raised_cosines_inside_their_windows() {
        let d = Disturbance::gusty();
        assert_eq!(d.eval(14.9).0[0], 0.0);
        assert!((d.eval(16.0).0[0] - 0.5).abs() < 1e-12);
        assert!(d.eval(17.0).0[0].abs() < 1e-12);
        assert!((d.eval(31.0).0[1] - 0.5).abs() < 1e-12);
        assert_eq!(d.eval(4.999).1[2], 0.0);
        assert_eq!(d.eval(5.0).1[2], 2e-3);
    }

    /// `realistic` written out by hand from its parts, starting from `nominal`.
    const REALISTIC_FROM_PARTS: &str = r#"{
        "duration": 40,
        "inertia_scale": [1.15, 1.15, 1.10],
        "disturbance": {
            "torques": [{"axis": "roll", "amplitude": 5e-3, "frequency": 0.7},
                        {"axis": "pitch", "amplitude": 5e-3, "frequency": 0.9, "phase": 1}],
            "yaw_step": {"time": 5, "size": 2e-3},
            "gusts": [{"axis": "x", "start": 15, "length": 2, "amplitude": 0.5},
                      {"axis": "y", "start": 30, "length": 2, "amplitude": 0.5}]
        },
        "actuation": {"rotors": {"omega_max_ratio": 1.6, "tau_m": 0.02}},
        "noise": {"scale": {"position": 1, "velocity": 1, "angles": 1, "rates": 1}, "tau": 0.05},
        "seed": 4
    }"#;

    fn flown(sc: Scenario, seed: u64) -> crate::metrics::RunMetrics {
        use crate::control::ControllerKind;
        use crate::sim::{NoTrace, SimConfig, simulate};
        let mut cfg = SimConfig::new(sc.name, ControllerKind::Iasmc);
        cfg.duration = sc.duration;
        cfg.scenario = sc;
        cfg.seed = seed;
        simulate(&cfg, NoTrace).metrics
    }

    #[test]
    fn built_ins_declared_from_parts_fly_bit_identically() {
        let spec: ScenarioSpec = serde_json::from_str(REALISTIC_FROM_PARTS).unwrap();
        assert_eq!(spec.name, None, "declared from nominal");
        let parts = spec.build().unwrap();
        let named = Scenario::new(ScenarioName::Realistic);
        assert_eq!(parts.disturbance, named.disturbance);
        let (a, b) = (flown(parts, 4), flown(named, 4));
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "bit-identical metrics");
        let mass: ScenarioSpec = serde_json::from_str(
            r#"{"mass": {"knots": [[0, 0], [10, 0], [11, 0.3], [25, 0.3], [35, 0]]}}"#,
        )
        .unwrap();
        let (a, b) = (
            flown(mass.build().unwrap(), 0),
            flown(Scenario::new(ScenarioName::Mass), 0),
        );
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        // Every built-in written out in full builds back to itself, and a
        // shortened one flies as before (events after its end left out).
        for n in ScenarioName::ALL {
            let sc = Scenario::new(n);
            let text = serde_json::to_string(&sc.to_spec(3)).unwrap();
            let back: ScenarioSpec = serde_json::from_str(&text).unwrap();
            assert_eq!(back.build().unwrap(), sc, "{n}: {text}");
            let short = Scenario {
                duration: 16.0,
                ..sc
            };
            let back: ScenarioSpec =
                serde_json::from_str(&serde_json::to_string(&short.to_spec(3)).unwrap()).unwrap();
            let (a, b) = (flown(back.build().unwrap(), 3), flown(short, 3));
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "{n} for 16 s");
        }
    }

    #[test]
    fn scenario_fields_are_validated_with_their_range() {
        let err = |text: &str| {
            serde_json::from_str::<ScenarioSpec>(text)
                .unwrap()
                .build()
                .unwrap_err()
        };
        let e = err(r#"{"mass": {"payload": {"mass": -1, "pick_up": 3}}}"#);
        assert_eq!(e.field, "mass.payload.mass");
        assert!(e.message.contains("kg"), "{e}");
        let e = err(r#"{"actuation": {"rotors": {"tau_m": -0.01}}}"#);
        assert_eq!(e.field, "actuation.rotors.tau_m");
        let e = err(
            r#"{"disturbance": {"torques": [{"axis": "roll", "amplitude": 1e-3, "frequency": -2}]}}"#,
        );
        assert_eq!(e.field, "disturbance.torques[0].frequency");
        let e = err(r#"{"mass": {"knots": [[0, 0], [10, 0.1], [5, 0]]}}"#);
        assert_eq!(e.field, "mass.knots[2][0]");
        assert!(e.message.contains("increasing"), "{e}");
        let e = err(
            r#"{"duration": 20, "disturbance": {"gusts": [{"axis": "x", "start": 21, "length": 2, "amplitude": 0.1}]}}"#,
        );
        assert_eq!(e.field, "disturbance.gusts[0].start");
        assert!(e.message.contains("duration"), "{e}");
        let e = err(r#"{"inertia_scale": [1, 0, 1]}"#);
        assert_eq!(e.field, "inertia_scale[1]");
        let e = err(
            r#"{"reference": {"kind": "steps", "steps": [{"time": 2, "position": [0, 0, 1]}, {"time": 1, "position": [1, 0, 1]}]}}"#,
        );
        assert_eq!(e.field, "reference.steps[1].time");
    }

    #[test]
    fn a_payload_becomes_knots_and_a_step_reference_holds_its_points() {
        let spec: ScenarioSpec = serde_json::from_str(
            r#"{"mass": {"payload": {"mass": 0.325, "pick_up": 4, "drop": 9, "ramp": 1}},
                "reference": {"kind": "steps", "steps": [{"time": 0, "position": [0, 0, 1]}, {"time": 3, "position": [1, 0, 1.5], "psi": 0.2}]}}"#,
        )
        .unwrap();
        let sc = spec.build().unwrap();
        let m = sc.mass.as_ref().unwrap();
        assert_eq!(
            m.knots,
            vec![(0.0, 0.0), (4.0, 0.0), (5.0, 0.5), (9.0, 0.5), (10.0, 0.0)]
        );
        assert_eq!(sc.reference.eval(2.999).pos, [0.0, 0.0, 1.0]);
        let r = sc.reference.eval(3.0);
        assert_eq!((r.pos, r.psi, r.vel), ([1.0, 0.0, 1.5], 0.2, [0.0; 3]));
        let metrics = flown(sc, 0);
        assert!(!metrics.diverged && metrics.max.x > 0.5, "{metrics:?}");
    }

    /// The labels reports can hold: whatever the objective's author wrote,
    /// and the suffixed ones draws and shared names make of it (written to
    /// scenarios.json, and read back by `simulate --scenario`), but nothing
    /// that splits a CSV header or a Markdown row.
    #[test]
    fn labels_are_text_that_csv_headers_and_table_rows_can_hold() {
        let long = "a".repeat(63);
        for ok in [
            "payload",
            "low-frequency-torque",
            "x (y) z",
            "jour de vent",
            &format!("{long}#1"),
            &format!("{long}[2]#3"),
            &format!("{long}#18446744073709551615"),
        ] {
            assert!(is_label(ok), "{ok:?}");
        }
        for bad in ["", "a,b", "a|b", "a\"b", "a\nb", "a\tb", "\u{7f}"] {
            assert!(!is_label(bad), "{bad:?}");
        }
    }

    #[test]
    fn names_parse_and_realistic_extends_gusty() {
        for n in ScenarioName::ALL {
            assert_eq!(n.name().parse::<ScenarioName>().unwrap(), n);
        }
        assert!(
            "windy"
                .parse::<ScenarioName>()
                .unwrap_err()
                .contains("valid")
        );
        let r = Scenario::new(ScenarioName::Realistic);
        assert_eq!(r.inertia_scale, [1.15, 1.15, 1.10]);
        assert_eq!(r.disturbance, Disturbance::gusty());
        assert!(r.noise.is_some());
    }
}
