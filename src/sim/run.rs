//! The closed loop, stepped at 1 kHz and integrated by RK4.
//!
//! # One control step k, at `t_k = k·dt`
//!
//! 1. Divergence check on the true state at `t_k` (non-finite state,
//!    position error > 20 m, |φ| or |θ| > 1.2 rad): if it fails, stop at
//!    `t_f = t_k`.
//! 2. Measure: the true rigid-body state plus the scenario's Gauss–Markov
//!    error (rotor speeds are read exactly).
//! 3. Reference at `t_k`.
//! 4. Position loop: the IT2 fuzzy PID of each axis on the measured errors,
//!    then the converter: U1, φr, θr.
//! 5. Command filter: (c, ċ, c̈) of step k, before its update, for φ and θ;
//!    ψ_d and its derivatives from the reference.
//! 6. Attitude loop: u2, u3, u4 from the sliding-mode law, with the Ωd of
//!    the rotor speeds applied during step k−1 (hover at k = 0; the rotor
//!    states at `t_k` with motor lag).
//! 7. Metrics and sink, on the true state.
//! 8. Controller states advance by forward Euler from step-k values
//!    (integrals, ζ̂, k1), the command filter by semi-implicit Euler.
//! 9. Actuation and one RK4 step of the plant over `[t_k, t_k+1)` with the
//!    inputs held; disturbances and the plant mass are evaluated at each
//!    stage time.
//! 10. The measurement error advances.
//!
//! After the last step the true state at `t_N` is checked once more.
//!
//! Nothing here does I/O, reads a clock or uses a global random generator:
//! a run is a function of its [`SimConfig`].
//!
//! The sinusoids of time (the figure-eight's phase, the `gusty` torques)
//! are stepped with k by rotation ([`super::phasor::Phasor`]), re-anchored
//! to a direct evaluation every 1024 steps: they equal the direct values
//! to about 1e-13, and time itself is always `k·dt`.
//!
//! # Inlining
//!
//! The functions this loop calls every step (the RK4 step and derivative,
//! the attitude law, the IT2 fuzzy system, the metrics) are
//! `#[inline(always)]`. Left to its heuristics, LLVM outlines them once
//! `simulate` is large, and their arrays then travel through memory: the
//! `step/gusty/iasmc` benchmark measured that as about 14 % of a step.

use serde::{Deserialize, Serialize};

use super::loads::DisturbanceStages;
use super::noise::{NoiseSource, RecordedNoise};
use super::reference::{ReferenceSteps, Sample};
use super::scenario::{Actuation, MassProfile, Scenario, ScenarioName};
use super::sink::{NoTrace, Sink, StepRecord};
use crate::control::filter::CommandFilter;
use crate::control::fpid::{FpidAxisGains, FuzzyPid, convert};
use crate::control::fuzzy::{It2Fuzzy, TypeReducer};
use crate::control::smc::{AttitudeCommand, AttitudeController};
use crate::control::{ControllerKind, Gains};
use crate::lanes::{F64x4, Lanewise, Real, put_mask_lane};
use crate::metrics::{Accumulator, CostWeights, RunMetrics};
use crate::model::Vehicle;
use crate::model::mixer::{Mixer, omega_d};
use crate::model::plant::{Body, PlantInputs, RigidState, rotate_small};

/// Longest simulated time a run accepts, s: a day is 86.4 million steps at
/// 1 kHz, about half a minute; anything longer is a typo, not a flight.
pub const MAX_DURATION: f64 = 86_400.0;

/// When a run counts as diverged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DivergenceLimits {
    /// Euclidean position error, m.
    pub max_position_error: f64,
    /// |φ| and |θ|, rad.
    pub max_tilt: f64,
}

impl Default for DivergenceLimits {
    fn default() -> Self {
        Self {
            max_position_error: 20.0,
            max_tilt: 1.2,
        }
    }
}

/// Everything a run depends on.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub scenario: Scenario,
    pub controller: ControllerKind,
    pub gains: Gains,
    /// The nominal vehicle, which the controllers assume; the plant is this
    /// vehicle as the scenario changes it.
    pub vehicle: Vehicle,
    /// Control period, s.
    pub dt: f64,
    /// Simulated time, s.
    pub duration: f64,
    /// Seed of the measurement noise (used only by scenarios with noise).
    pub seed: u64,
    pub reducer: TypeReducer,
    pub weights: CostWeights,
    pub limits: DivergenceLimits,
    /// The scenario's measurement errors for this seed, if recorded: the
    /// loop reads them instead of drawing them (the same bits; a recording
    /// of another process or too short is ignored).
    pub recorded_noise: Option<RecordedNoise>,
}

impl SimConfig {
    /// The defaults of docs/model.md for a scenario and controller.
    pub fn new(scenario: ScenarioName, controller: ControllerKind) -> Self {
        let scenario = Scenario::new(scenario);
        Self {
            duration: scenario.duration,
            scenario,
            controller,
            gains: Gains::paper(),
            vehicle: Vehicle::PAPER,
            dt: 1e-3,
            seed: 0,
            reducer: TypeReducer::default(),
            weights: CostWeights::default(),
            limits: DivergenceLimits::default(),
            recorded_noise: None,
        }
    }

    /// Number of control steps, `N = T/dt`.
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    /// Checks what the loop assumes; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(format!(
                "duration: is {}, must be a finite number of seconds > 0",
                self.duration
            ));
        }
        if self.duration > MAX_DURATION {
            return Err(format!(
                "duration: is {:.4e} s, must be at most {MAX_DURATION} s (one day)",
                self.duration
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= self.duration) {
            return Err(format!("dt: is {}, must be in (0, duration]", self.dt));
        }
        self.vehicle.validate()?;
        self.gains.validate().map_err(|e| e.to_string())
    }
}

/// The outcome of one run: what it was and how it went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub scenario: ScenarioName,
    pub controller: ControllerKind,
    pub seed: u64,
    pub duration: f64,
    #[serde(flatten)]
    pub metrics: RunMetrics,
}

/// The plant as the scenario makes it: everything the RK4 stages need, for
/// `L` flights in lockstep (one a lane of `R`; `L` = 1 with `f64`).
struct Plant<'a, R: Real, const L: usize> {
    /// The integration step, s: the control period.
    dt: f64,
    body: Body<R>,
    mass0: R,
    /// Each lane's mass profile, if it has one.
    mass: [Option<&'a MassProfile>; L],
    /// Some lane has a mass profile.
    any_mass: bool,
    disturbances: DisturbanceStages<R>,
    mixer: Mixer<R>,
    /// `Some((1/τ_m))` when the rotors are states.
    lag: Option<R>,
}

/// Full plant state: the rigid body, then the four rotor speeds.
type PlantState<R = f64> = [R; 16];

/// What is held over one step.
#[derive(Clone, Copy)]
struct Held<R> {
    /// Commanded inputs (U1, u2, u3, u4).
    u: [R; 4],
    /// Rotor speed commands: what the rotors follow with lag, and what
    /// they are under ideal actuation.
    omega_cmd: [R; 4],
}

impl<'a, R: Real, const L: usize> Plant<'a, R, L> {
    /// The plant mass at each lane's time `t`.
    #[inline]
    fn mass(&self, t: R) -> R {
        if !self.any_mass {
            return self.mass0;
        }
        R::from_lanes(|i| {
            let m0 = self.mass0.lane(i);
            match self.mass[i] {
                Some(p) => m0 * (1.0 + p.delta(t.lane(i))),
                None => m0,
            }
        })
    }

    /// Lane `i` becomes the plant of `one`.
    fn put_lane(&mut self, i: usize, one: &Plant<'a, f64, 1>) {
        self.body.put_lane(i, &one.body);
        self.mass0.put_lane(i, &one.mass0);
        self.mass[i] = one.mass[0];
        self.any_mass |= one.any_mass;
        self.disturbances.put_lane(i, &one.disturbances);
        self.mixer.put_lane(i, &one.mixer);
        match (&mut self.lag, one.lag) {
            (Some(lag), Some(theirs)) => lag.put_lane(i, &theirs),
            (None, None) => {}
            _ => unreachable!("lanes in lockstep share the actuation"),
        }
    }

    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    fn derivative(
        &self,
        env: &Environment<R>,
        y: &PlantState<R>,
        trig: &[(R, R); 3],
        held: &Held<R>,
    ) -> PlantState<R> {
        let rotors = [y[12], y[13], y[14], y[15]];
        let (u, rotor_rate) = match self.lag {
            None => (held.u, [R::splat(0.0); 4]),
            Some(inv_tau) => (
                self.mixer.mix(rotors.map(|o| o * o)),
                std::array::from_fn(|i| (held.omega_cmd[i] - rotors[i]) * inv_tau),
            ),
        };
        let inputs = PlantInputs {
            u,
            omega_d: omega_d(&rotors),
            force: env.force,
            torque: env.torque,
        };
        let rigid: &RigidState<R> = y[..12].try_into().expect("12 rigid-body states");
        let d = self
            .body
            .derivative_with_trig(env.mass, rigid, &inputs, trig);
        let mut out = [R::splat(0.0); 16];
        out[..12].copy_from_slice(&d);
        out[12..].copy_from_slice(&rotor_rate);
        out
    }

    /// One classical RK4 step over `[t_k, t_k+1)`. The two midpoint
    /// stages share one evaluation of the environment, and the stages'
    /// sines and cosines of the Euler angles are rotated from the step's
    /// (exact to rounding; see [`rotate_small`]).
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    fn rk4(&mut self, k: R, y: &PlantState<R>, held: &Held<R>) -> PlantState<R> {
        let h = self.dt;
        let t = k * R::splat(h);
        let loads = self.disturbances.stages(k);
        let [e0, e_mid, e1] = [0, 1, 2].map(|s| Environment {
            mass: self.mass(t + R::splat(0.5 * h * s as f64)),
            force: loads[s].0,
            torque: loads[s].1,
        });
        let base = [y[3], y[4], y[5]].map(R::sin_cos);
        let stage_trig = |c: f64, k: &PlantState<R>| stage_trig(&base, y, c, k);
        let k1 = self.derivative(&e0, y, &base, held);
        let k2 = self.derivative(
            &e_mid,
            &axpy(y, 0.5 * h, &k1),
            &stage_trig(0.5 * h, &k1),
            held,
        );
        let k3 = self.derivative(
            &e_mid,
            &axpy(y, 0.5 * h, &k2),
            &stage_trig(0.5 * h, &k2),
            held,
        );
        let k4 = self.derivative(&e1, &axpy(y, h, &k3), &stage_trig(h, &k3), held);
        let (sixth, two) = (R::splat(h / 6.0), R::splat(2.0));
        std::array::from_fn(|i| y[i] + sixth * (k1[i] + two * k2[i] + two * k3[i] + k4[i]))
    }
}

/// The sines and cosines of the Euler angles at `y + c·k`, rotated from
/// `base`, theirs at `y`.
// Written out, not a closure or `array::map`: LLVM outlined either (8 %
// of a four-lane `realistic` flight).
#[inline(always)]
fn stage_trig<R: Real>(
    base: &[(R, R); 3],
    y: &PlantState<R>,
    c: f64,
    k: &PlantState<R>,
) -> [(R, R); 3] {
    let c = R::splat(c);
    [
        rotate_small(base[0], y[3], c * k[3]),
        rotate_small(base[1], y[4], c * k[4]),
        rotate_small(base[2], y[5], c * k[5]),
    ]
}

/// Mass and external loads at one stage time.
struct Environment<R> {
    mass: R,
    force: [R; 3],
    torque: [R; 3],
}

#[inline]
fn axpy<R: Real>(y: &PlantState<R>, a: f64, k: &PlantState<R>) -> PlantState<R> {
    let a = R::splat(a);
    std::array::from_fn(|i| y[i] + a * k[i])
}

/// The divergence limits of each lane.
#[derive(Clone, Copy)]
struct Limits<R> {
    position: R,
    tilt: R,
}

crate::lanes::lanewise!(Limits { position, tilt });

/// Does the true state at this time count as diverged, lane by lane?
#[inline]
fn diverged<R: Real>(y: &PlantState<R>, pos: &[R; 3], limits: &Limits<R>) -> R::Mask {
    let not_finite = y
        .iter()
        .fold(!y[0].is_finite(), |bad, v| bad | !v.is_finite());
    let d: [R; 3] = std::array::from_fn(|i| pos[i] - y[i]);
    let e2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    not_finite
        | e2.sqrt().gt(limits.position)
        | y[3].abs().gt(limits.tilt)
        | y[4].abs().gt(limits.tilt)
}

/// Runs the closed loop of `cfg`, streaming every step into `sink`.
/// `cfg` must pass [`SimConfig::validate`]. A run that diverges is an
/// outcome ([`RunMetrics::diverged`]), not an error.
pub fn simulate<S: Sink>(cfg: &SimConfig, sink: S) -> RunResult {
    let mut out = None;
    fly_queue::<f64, S, 1>(&[cfg], sink, |_, r| out = Some(r));
    out.expect("the one flight ends")
}

/// Why several flights cannot fly in lockstep, if they cannot. Their
/// lengths may differ: each lane keeps its own step.
pub fn lockstep_key(cfg: &SimConfig) -> impl PartialEq + use<> {
    (
        cfg.dt.to_bits(),
        cfg.controller,
        cfg.reducer,
        matches!(cfg.scenario.actuation, Actuation::Ideal),
    )
}

/// Four flights at once, in the lanes of an [`F64x4`]: each result is the
/// one [`simulate`] gives of the same config, to the bit. The four must
/// share a [`lockstep_key`] and pass [`SimConfig::validate`].
pub fn simulate_x4(cfgs: [&SimConfig; 4]) -> [RunResult; 4] {
    let mut out: [Option<RunResult>; 4] = [const { None }; 4];
    fly_queue::<F64x4, NoTrace, 4>(&cfgs, NoTrace, |q, r| out[q] = Some(r));
    out.map(|r| r.expect("every flight ends"))
}

/// Any number of flights (at least one) in the four lanes of an
/// [`F64x4`], in the queue's order: a lane whose flight ends (diverged or
/// done) takes the next flight waiting, so lanes idle only once the queue
/// is empty. The results, in the queue's order, are [`simulate`]'s to the
/// bit. All must share a [`lockstep_key`] and pass [`SimConfig::validate`].
pub fn simulate_queue_x4(queue: &[&SimConfig]) -> Vec<RunResult> {
    let mut out: Vec<Option<RunResult>> = vec![None; queue.len()];
    fly_queue::<F64x4, NoTrace, 4>(queue, NoTrace, |q, r| out[q] = Some(r));
    out.into_iter()
        .map(|r| r.expect("every flight ends"))
        .collect()
}

/// Everything of the loop that holds one flight a lane of `R`: the plant as
/// the scenario makes it, the controllers, the measurement errors, the
/// reference, the running sums and the true state.
struct Flights<'a, R: Real, const L: usize> {
    plant: Plant<'a, R, L>,
    omega_max_sq: R,
    fls: It2Fuzzy<R>,
    fpid: [FuzzyPid<R>; 3],
    filters: [CommandFilter<R>; 2],
    attitude: AttitudeController<R>,
    noise: [NoiseSource<'a>; L],
    /// The lanes whose errors are not all zero: only they add them, so a
    /// lane without noise measures its state exactly (a −0 stays −0), as
    /// alone.
    noisy: R::Mask,
    limits: Limits<R>,
    nominal_m: R,
    nominal_g: R,
    reference: ReferenceSteps<'a, R>,
    metrics: Accumulator<R>,
    y: PlantState<R>,
    /// The Ωd the attitude law uses at the next step.
    omega_d_ctrl: R,
}

impl<'a, R: Real, const L: usize> Flights<'a, R, L> {
    /// Lane `i` flies `cfgs[i]`, from its initial state: on the reference,
    /// already flying it, rotors at hover.
    // Kept out of the loop's body, where it is called to refill a lane:
    // inlined there it cost the four-lane step 6 %.
    #[inline(never)]
    fn new(cfgs: [&'a SimConfig; L]) -> Self {
        assert_eq!(L, R::LANES, "one config a lane");
        let lane = |f: &dyn Fn(&SimConfig) -> f64| R::from_lanes(|i| f(cfgs[i]));
        let dt = cfgs[0].dt;
        let hover = lane(&|c| c.vehicle.hover_speed());
        let scaled = |j: usize| {
            lane(&|c| {
                let v = &c.vehicle;
                [v.ix, v.iy, v.iz][j] * c.scenario.inertia_scale[j]
            })
        };
        let plant = Plant {
            dt,
            body: Body::new(
                scaled(0),
                scaled(1),
                scaled(2),
                lane(&|c| c.vehicle.jr),
                lane(&|c| c.vehicle.g),
            ),
            mass0: lane(&|c| c.vehicle.m),
            mass: cfgs.map(|c| c.scenario.mass.as_ref()),
            any_mass: cfgs.iter().any(|c| c.scenario.mass.is_some()),
            disturbances: DisturbanceStages::new(&cfgs.map(|c| &c.scenario.disturbance), dt),
            mixer: Mixer::from_lanes(&cfgs.map(|c| Mixer::new(&c.vehicle))),
            lag: match cfgs[0].scenario.actuation {
                Actuation::Ideal => None,
                Actuation::Rotors { .. } => Some(lane(&|c| match c.scenario.actuation {
                    Actuation::Rotors { tau_m, .. } => 1.0 / tau_m,
                    Actuation::Ideal => unreachable!("lanes share the actuation"),
                })),
            },
        };
        let noise: [NoiseSource; L] = cfgs.map(|c| {
            NoiseSource::new(
                c.scenario.noise.as_ref(),
                dt,
                c.seed,
                c.steps(),
                c.recorded_noise.as_ref(),
            )
        });
        let r0 = Sample::<R>::gather(&cfgs.map(|c| c.scenario.reference.eval(0.0)));
        let mut y: PlantState<R> = [R::splat(0.0); 16];
        y[0..3].copy_from_slice(&r0.pos);
        y[5] = r0.psi;
        y[6..9].copy_from_slice(&r0.vel);
        y[11] = r0.psi_dot;
        y[12..16].fill(hover);
        Self {
            plant,
            omega_max_sq: lane(&|c| match c.scenario.actuation {
                Actuation::Ideal => f64::INFINITY,
                Actuation::Rotors {
                    omega_max_ratio, ..
                } => (omega_max_ratio * c.vehicle.hover_speed()).powi(2),
            }),
            fls: It2Fuzzy::new(
                std::array::from_fn(|j| lane(&|c| c.gains.fpid.fou[j])),
                cfgs[0].reducer,
            ),
            fpid: std::array::from_fn(|i| {
                FuzzyPid::new(FpidAxisGains {
                    kp: lane(&|c| c.gains.fpid.kp[i]),
                    ki: lane(&|c| c.gains.fpid.ki[i]),
                    kd: lane(&|c| c.gains.fpid.kd[i]),
                    ku: lane(&|c| c.gains.fpid.ku[i]),
                })
            }),
            filters: [CommandFilter::new(lane(&|c| c.gains.filter.omega_f)); 2],
            attitude: AttitudeController::<R>::from_lanes(
                &cfgs.map(|c| AttitudeController::new(c.controller, &c.gains.attitude, &c.vehicle)),
            ),
            noisy: R::mask_from_lanes(|i| !matches!(noise[i], NoiseSource::Exact)),
            noise,
            limits: Limits {
                position: lane(&|c| c.limits.max_position_error),
                tilt: lane(&|c| c.limits.max_tilt),
            },
            nominal_m: lane(&|c| c.vehicle.m),
            nominal_g: lane(&|c| c.vehicle.g),
            reference: ReferenceSteps::<R>::new(&cfgs.map(|c| &c.scenario.reference), dt),
            metrics: Accumulator::new(
                R::splat(dt),
                [
                    lane(&|c| c.vehicle.m),
                    lane(&|c| c.vehicle.ix),
                    lane(&|c| c.vehicle.iy),
                    lane(&|c| c.vehicle.iz),
                ],
            ),
            y,
            omega_d_ctrl: omega_d(&[hover; 4]),
        }
    }

    /// Lane `i` becomes `one`'s flight, at its step 0; nothing of the
    /// lane's earlier flight is left in it.
    #[inline(never)]
    fn refill(&mut self, i: usize, one: Flights<'a, f64, 1>) {
        self.plant.put_lane(i, &one.plant);
        self.omega_max_sq.put_lane(i, &one.omega_max_sq);
        self.fls.put_lane(i, &one.fls);
        self.fpid.put_lane(i, &one.fpid);
        self.filters.put_lane(i, &one.filters);
        self.attitude.put_lane(i, &one.attitude);
        put_mask_lane::<R>(&mut self.noisy, i, one.noisy);
        let [noise] = one.noise;
        self.noise[i] = noise;
        self.limits.put_lane(i, &one.limits);
        self.nominal_m.put_lane(i, &one.nominal_m);
        self.nominal_g.put_lane(i, &one.nominal_g);
        self.reference.put_lane(i, &one.reference);
        self.metrics.put_lane(i, &one.metrics);
        self.y.put_lane(i, &one.y);
        self.omega_d_ctrl.put_lane(i, &one.omega_d_ctrl);
    }

    /// Lane `i` has no flight left: its numbers are no longer read, and it
    /// reads no errors (a recording ends with its flight).
    fn idle(&mut self, i: usize) {
        self.noise[i] = NoiseSource::Exact;
        put_mask_lane::<R>(&mut self.noisy, i, false);
    }

    /// Does lane `i`'s true state count as diverged at the end of `c`'s
    /// flight, on its reference at `t_f`?
    #[inline(never)]
    fn diverged_at_end(&self, i: usize, c: &SimConfig, t_f: f64) -> bool {
        let y: PlantState = std::array::from_fn(|j| self.y[j].lane(i));
        let limits = Limits {
            position: c.limits.max_position_error,
            tilt: c.limits.max_tilt,
        };
        diverged(&y, &c.scenario.reference.eval(t_f).pos, &limits)
    }
}

/// The loop, for the flights of `queue` in the `L` lanes of `R` (`L` =
/// `R::LANES`; with `f64` this is the scalar loop, and the sink sees its
/// steps). Lanes step together, one control period at a time, each at its
/// own step index: a lane whose flight ends takes its metrics there and is
/// handed the next flight of the queue, and once none waits its numbers are
/// no longer read. `done(q, result)` receives each flight's result.
fn fly_queue<R: Real, S: Sink, const L: usize>(
    queue: &[&SimConfig],
    mut sink: S,
    mut done: impl FnMut(usize, RunResult),
) {
    assert!(!queue.is_empty(), "a flight to fly");
    let cfg = queue[0];
    assert!(
        queue.iter().all(|c| lockstep_key(c) == lockstep_key(cfg)),
        "lanes in lockstep share dt, controller, reducer and actuation"
    );
    let dt = cfg.dt;
    // Lanes beyond the queue fly its first flights again, unread.
    let mut fl = Flights::<R, L>::new(std::array::from_fn(|i| queue[i % queue.len()]));
    for i in queue.len()..L {
        fl.idle(i);
    }
    // Lane i flies queue[slot[i]] (none once nothing waits for it), begun
    // at the loop's step start[i], at its own step ks(i) of ns[i]; `k`
    // holds those steps as numbers.
    let mut slot: [Option<usize>; L] = std::array::from_fn(|i| (i < queue.len()).then_some(i));
    let mut live = R::mask_from_lanes(|i| slot[i].is_some());
    let mut waiting = L.min(queue.len());
    let mut step = 0usize;
    let mut start = [0usize; L];
    let ks = |start: &[usize; L], step: usize, i: usize| step - start[i];
    let mut ns: [usize; L] = std::array::from_fn(|i| queue[i % queue.len()].steps());
    let mut k = R::splat(0.0);
    // Steps until the next live lane reaches its last.
    let to_end = |slot: &[Option<usize>; L], start: &[usize; L], ns: &[usize; L], step: usize| {
        (0..L)
            .filter(|&i| slot[i].is_some())
            .map(|i| ns[i] - (step - start[i]))
            .min()
            .unwrap_or(usize::MAX)
    };
    let mut next_end = step + to_end(&slot, &start, &ns, step);

    loop {
        let r = fl.reference.at(k);
        let bad = diverged(&fl.y, &r.pos, &fl.limits);
        if step == next_end || R::any(bad & live) {
            let k1 = fl.attitude.k1();
            let mut refilled = false;
            for i in 0..L {
                let Some(q) = slot[i] else { continue };
                let c = queue[q];
                // Step 1 of the step order, or the last check at t_N.
                let at = ks(&start, step, i);
                let (t_f, diverged) = if at == ns[i] {
                    let t_f = ns[i] as f64 * dt;
                    (t_f, fl.diverged_at_end(i, c, t_f))
                } else if R::mask_lane(bad, i) {
                    (at as f64 * dt, true)
                } else {
                    continue;
                };
                let metrics = fl.metrics.finish_lane(
                    i,
                    c.duration,
                    t_f,
                    diverged,
                    k1.map(|v| v.lane(i)),
                    &c.weights,
                );
                done(
                    q,
                    RunResult {
                        scenario: c.scenario.name,
                        controller: c.controller,
                        seed: c.seed,
                        duration: c.duration,
                        metrics,
                    },
                );
                if let Some(&next) = queue.get(waiting) {
                    fl.refill(i, Flights::new([next]));
                    slot[i] = Some(waiting);
                    waiting += 1;
                    (start[i], ns[i]) = (step, next.steps());
                    k.put_lane(i, &0.0);
                    refilled = true;
                } else {
                    slot[i] = None;
                    put_mask_lane::<R>(&mut live, i, false);
                    fl.idle(i);
                }
            }
            if slot.iter().all(Option::is_none) {
                return;
            }
            next_end = step + to_end(&slot, &start, &ns, step);
            if refilled {
                // A new flight's step 0 is checked like any other step.
                continue;
            }
        }

        let y = &fl.y;
        let mut meas: RigidState<R> = [R::splat(0.0); 12];
        meas.copy_from_slice(&y[..12]);
        if R::any(fl.noisy) {
            let errors: [&[f64; 12]; L] =
                std::array::from_fn(|i| fl.noise[i].at(ks(&start, step, i)));
            for (j, m) in meas.iter_mut().enumerate() {
                *m = R::select(fl.noisy, *m + R::from_lanes(|i| errors[i][j]), *m);
            }
        }

        // Position loop and converter.
        let pid_out: [_; 3] = std::array::from_fn(|i| {
            fl.fpid[i].control(&fl.fls, r.pos[i] - meas[i], r.vel[i] - meas[6 + i])
        });
        let virtual_accel = pid_out.map(|o| o.u);
        let conv = convert(virtual_accel, r.psi, fl.nominal_m, fl.nominal_g);

        // Command filter, then the attitude loop.
        let f_phi = fl.filters[0].output(conv.phi_r);
        let f_theta = fl.filters[1].output(conv.theta_r);
        let cmd = AttitudeCommand {
            angle: [f_phi.value, f_theta.value, r.psi],
            rate: [f_phi.rate, f_theta.rate, r.psi_dot],
            accel: [f_phi.accel, f_theta.accel, r.psi_ddot],
        };
        let att = fl.attitude.control(&meas, &cmd, fl.omega_d_ctrl);
        let inputs = [conv.u1, att.torque[0], att.torque[1], att.torque[2]];

        // Metrics on the true state.
        let errors = [
            r.pos[0] - y[0],
            r.pos[1] - y[1],
            r.pos[2] - y[2],
            y[3] - cmd.angle[0],
            y[4] - cmd.angle[1],
            y[5] - cmd.angle[2],
        ];
        fl.metrics.record(&errors, &inputs);
        fl.metrics.record_tilt(y[3], y[4]);
        if L == 1 {
            let v = |x: R| x.lane(0);
            let t = ks(&start, step, 0) as f64 * dt;
            sink.record(&StepRecord {
                t,
                state: std::array::from_fn(|j| v(y[j])),
                rotors: [y[12], y[13], y[14], y[15]].map(v),
                reference: r.pos.map(v),
                attitude_cmd: cmd.angle.map(v),
                attitude_raw: [conv.phi_r, conv.theta_r].map(v),
                virtual_accel: virtual_accel.map(v),
                inputs: inputs.map(v),
                s: att.axes.map(|a| v(a.s)),
                k1: fl.attitude.k1().map(v),
                zeta: fl.attitude.zeta().map(v),
                mass: v(fl.plant.mass(R::splat(t))),
            });
        }

        // Controller states, from this step's values.
        let h = R::splat(dt);
        for (pid, out) in fl.fpid.iter_mut().zip(&pid_out) {
            pid.advance(out, h);
        }
        fl.filters[0].advance(&f_phi, h);
        fl.filters[1].advance(&f_theta, h);
        fl.attitude.advance(&att, h);

        // Actuation and the plant.
        let held = match fl.plant.lag {
            None => {
                let omega = fl.plant.mixer.rotor_speeds(inputs);
                fl.y[12..16].copy_from_slice(&omega);
                Held {
                    u: inputs,
                    omega_cmd: omega,
                }
            }
            Some(_) => {
                let squares = fl.plant.mixer.unmix(inputs);
                let over = squares.map(|w| w.gt(fl.omega_max_sq));
                fl.metrics
                    .record_saturated(over[0] | over[1] | over[2] | over[3]);
                let zero = R::splat(0.0);
                Held {
                    u: inputs,
                    omega_cmd: squares.map(|w| w.clamp(zero, fl.omega_max_sq).sqrt()),
                }
            }
        };
        fl.y = fl.plant.rk4(k, &fl.y, &held);
        // Ideal: the speeds applied during step k. Lag: the states at t_k+1.
        let y = &fl.y;
        fl.omega_d_ctrl = omega_d(&[y[12], y[13], y[14], y[15]]);

        for nz in &mut fl.noise {
            nz.advance();
        }
        step += 1;
        k += R::splat(1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario::Disturbance;

    fn free_plant<'a>(
        h: f64,
        lag: Option<f64>,
        mass: &'a MassProfile,
        disturbance: &'a Disturbance,
    ) -> Plant<'a, f64, 1> {
        let v = Vehicle::PAPER;
        Plant {
            dt: h,
            body: Body::new(v.ix, v.iy, v.iz, v.jr, v.g),
            mass0: v.m,
            mass: [Some(mass)],
            any_mass: true,
            disturbances: DisturbanceStages::new(&[disturbance], h),
            mixer: Mixer::new(&v),
            lag,
        }
    }

    /// Flies the uncontrolled plant for 1 s with held inputs and returns the
    /// final state.
    fn fly(h: f64, lag: Option<f64>) -> PlantState {
        let (mass, disturbance) = (MassProfile::paper(), Disturbance::gusty());
        let mut plant = free_plant(h, lag, &mass, &disturbance);
        let mut y: PlantState = [0.0; 16];
        y[2] = 1.0;
        y[6..12].copy_from_slice(&[0.3, -0.2, 0.1, 0.8, -0.5, 0.4]);
        y[12..].copy_from_slice(&[220.0, 230.0, 225.0, 228.0]);
        let held = Held {
            u: [6.5, 2e-3, -1e-3, 5e-4],
            omega_cmd: [240.0, 210.0, 235.0, 215.0],
        };
        let n = (1.0 / h).round() as usize;
        for k in 0..n {
            y = plant.rk4(k as f64, &y, &held);
        }
        y
    }

    fn error(a: &PlantState, b: &PlantState) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn rk4_error_falls_sixteen_fold_when_dt_halves() {
        for lag in [None, Some(1.0 / 0.02)] {
            // h well below the motor lag's τ_m = 0.02 s, in the asymptotic range.
            let exact = fly(0.005 / 32.0, lag);
            let e1 = error(&fly(0.005, lag), &exact);
            let e2 = error(&fly(0.0025, lag), &exact);
            let ratio = e1 / e2;
            assert!(
                (12.0..20.0).contains(&ratio),
                "lag {lag:?}: {e1} / {e2} = {ratio}"
            );
        }
    }

    /// Every number a run reports, in one list, for comparisons.
    fn numbers(m: &RunMetrics) -> Vec<f64> {
        let mut v = vec![
            m.steps as f64,
            m.t_f,
            m.diverged as u8 as f64,
            m.ise_pos,
            m.ise_att,
            m.tv_att,
            m.tv_thr,
            m.cost,
            m.max_tilt,
            m.saturation,
        ];
        v.extend(m.iae.to_array());
        v.extend(m.rms.to_array());
        v.extend(m.max.to_array());
        v.extend(m.k1_final);
        v
    }

    /// The paper's gains, each scaled by a seeded factor in [0.5, 2]
    /// (the FOU factors kept in (0, 1]).
    fn random_gains(rng: &mut impl rand::Rng) -> Gains {
        use crate::control::gains::PATHS;
        loop {
            let mut g = Gains::paper();
            for p in PATHS {
                for v in g.get_mut(p.section, p.name).expect("a path of the schema") {
                    *v *= 2f64.powf(rng.random_range(-1.0..1.0));
                    if p.name == "fou" {
                        *v = v.min(1.0);
                    }
                }
            }
            if g.validate().is_ok() {
                return g;
            }
        }
    }

    /// Four flights in the lanes of an `F64x4` give the scalar loop's
    /// metrics bit for bit (the issue asks 1e-12 relative): every
    /// controller and built-in scenario, random gains and seeds, and
    /// flights that diverge (then at the same t_f).
    #[test]
    fn lanes_agree_with_the_scalar_loop() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let mut diverged = 0;
        for scenario in &ScenarioName::ALL {
            for controller in &ControllerKind::ALL {
                for round in 0..3 {
                    let cfgs: [SimConfig; 4] = std::array::from_fn(|i| {
                        let mut c = SimConfig::new(*scenario, *controller);
                        c.duration = 8.0;
                        c.seed = 4 * round + i as u64;
                        // Lane 0 keeps the paper's gains; round 2 pushes one
                        // lane far out, where flights diverge.
                        if i > 0 {
                            c.gains = random_gains(&mut rng);
                        }
                        if round == 2 && i == 3 {
                            c.gains.attitude.lambda = [0.05; 3];
                            c.gains.fpid.kp = [40.0; 3];
                        }
                        c
                    });
                    let lanes = simulate_x4(std::array::from_fn(|i| &cfgs[i]));
                    for (cfg, got) in cfgs.iter().zip(&lanes) {
                        let want = simulate(cfg, NoTrace);
                        assert_eq!(got.seed, want.seed);
                        assert_eq!(got.metrics.diverged, want.metrics.diverged, "{cfg:?}");
                        assert_eq!(got.metrics.t_f, want.metrics.t_f, "{cfg:?}");
                        diverged += want.metrics.diverged as usize;
                        for (a, b) in numbers(&got.metrics).iter().zip(numbers(&want.metrics)) {
                            assert_eq!(
                                a.to_bits(),
                                b.to_bits(),
                                "{scenario}/{controller}, seed {}: {a} in a lane, {b} alone",
                                cfg.seed
                            );
                        }
                    }
                }
            }
        }
        assert!(diverged > 0, "some flights must diverge");
    }

    /// A queue longer than the lanes: lanes whose flights end (diverged,
    /// shorter or done) take the next flights, and each flight still gets
    /// the scalar loop's metrics bit for bit, in the queue's order.
    #[test]
    fn a_queue_refills_its_lanes_and_each_flight_is_as_alone() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        for (scenarios, controller) in [
            (
                &[
                    ScenarioName::Nominal,
                    ScenarioName::Gusty,
                    ScenarioName::Mass,
                ][..],
                ControllerKind::Iasmc,
            ),
            (&[ScenarioName::Realistic][..], ControllerKind::Asmc),
        ] {
            let cfgs: Vec<SimConfig> = (0..11)
                .map(|i| {
                    let mut c = SimConfig::new(scenarios[i % scenarios.len()], controller);
                    c.duration = [1.0, 2.5, 0.6, 2.0][i % 4];
                    c.seed = i as u64;
                    c.gains = random_gains(&mut rng);
                    // Every third flight diverges early, at a random time.
                    if i % 3 == 1 {
                        c.duration = 8.0;
                        c.gains.attitude.lambda = [0.05; 3];
                        c.gains.fpid.kp = [rng.random_range(40.0..80.0); 3];
                    }
                    c
                })
                .collect();
            let queue: Vec<&SimConfig> = cfgs.iter().collect();
            let lanes = simulate_queue_x4(&queue);
            assert_eq!(lanes.len(), cfgs.len());
            let mut diverged = 0;
            for (cfg, got) in cfgs.iter().zip(&lanes) {
                let want = simulate(cfg, NoTrace);
                assert_eq!(got.seed, want.seed);
                diverged += want.metrics.diverged as usize;
                let (a, b) = (numbers(&got.metrics), numbers(&want.metrics));
                assert_eq!(
                    a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    b.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "{} seed {}: {a:?} in the queue, {b:?} alone",
                    cfg.scenario.name,
                    cfg.seed
                );
            }
            assert!(diverged >= 2, "{diverged} flights diverged");
        }
    }

    /// Queues of flights of different lengths replaying recorded errors
    /// beside ones without noise, shorter than the lanes (the spare lanes
    /// read nothing past a recording) and longer (refilled lanes replay
    /// from their flight's step 0): each flight is as alone.
    #[test]
    fn a_short_queue_of_replayed_and_exact_flights_is_each_as_alone() {
        let flight = |duration: f64, seed: u64, noise: bool| {
            let mut c = SimConfig::new(ScenarioName::Realistic, ControllerKind::Iasmc);
            c.duration = duration;
            c.seed = seed;
            if noise {
                let spec = c.scenario.noise.expect("realistic has noise");
                c.recorded_noise = Some(RecordedNoise::record(&spec, c.dt, seed, c.steps()));
            } else {
                c.scenario.noise = None;
            }
            c
        };
        // Two and three flights (spare lanes); seven, so that lanes are
        // refilled with replays that start at other steps than theirs.
        let seven = (6..13)
            .map(|s| flight(0.1 * (s % 5 + 1) as f64, s, s != 9))
            .collect();
        for cfgs in [
            vec![flight(0.5, 1, true), flight(1.5, 2, true)],
            vec![
                flight(0.4, 3, true),
                flight(1.2, 4, false),
                flight(0.8, 5, true),
            ],
            seven,
        ] {
            let queue: Vec<&SimConfig> = cfgs.iter().collect();
            for (cfg, got) in cfgs.iter().zip(simulate_queue_x4(&queue)) {
                let want = simulate(cfg, NoTrace);
                if cfg.recorded_noise.is_some() {
                    let source = NoiseSource::new(
                        cfg.scenario.noise.as_ref(),
                        cfg.dt,
                        cfg.seed,
                        cfg.steps(),
                        cfg.recorded_noise.as_ref(),
                    );
                    assert!(
                        matches!(source, NoiseSource::Replay(_)),
                        "its recording is used"
                    );
                }
                let bits =
                    |m: &RunMetrics| numbers(m).iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got.metrics), bits(&want.metrics), "seed {}", cfg.seed);
            }
        }
    }

    /// Step references handed into refilled lanes: a lane takes a flight
    /// whose set points switch at other times than its last one's (or
    /// never, the figure-eight and hover beside them), at whatever step the
    /// lane's previous flight ended; each flight is as alone.
    #[test]
    fn a_queue_hands_step_references_into_refilled_lanes() {
        use crate::sim::reference::{Reference, StepPoint};
        let steps = |shift: f64, x: f64| Reference::Steps {
            steps: vec![
                StepPoint {
                    time: 0.1 + shift,
                    position: [x, -x, 1.0],
                    psi: 0.05,
                },
                StepPoint {
                    time: 0.35 + shift,
                    position: [-x, 0.5 * x, 1.2],
                    psi: -0.1,
                },
                StepPoint {
                    time: 0.7 + shift,
                    position: [0.0, 0.0, 0.8],
                    psi: 0.0,
                },
            ],
        };
        let cfgs: Vec<SimConfig> = (0..9)
            .map(|i| {
                let mut c = SimConfig::new(ScenarioName::Gusty, ControllerKind::Iasmc);
                c.duration = [0.9, 0.4, 1.3, 0.6][i % 4];
                c.seed = i as u64;
                c.scenario.reference = match i % 3 {
                    0 => steps(0.03 * i as f64, 0.2 + 0.1 * i as f64),
                    1 => Reference::default(),
                    _ => Reference::Hover {
                        position: [0.3, -0.2, 1.1],
                        psi: 0.1,
                    },
                };
                c
            })
            .collect();
        let queue: Vec<&SimConfig> = cfgs.iter().collect();
        let bits = |m: &RunMetrics| numbers(m).iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for (cfg, got) in cfgs.iter().zip(simulate_queue_x4(&queue)) {
            let want = simulate(cfg, NoTrace);
            assert!(!want.metrics.diverged, "seed {} flies", cfg.seed);
            assert_eq!(bits(&got.metrics), bits(&want.metrics), "seed {}", cfg.seed);
        }
    }

    #[test]
    fn stopping_rules_follow_the_spec() {
        let d = DivergenceLimits::default();
        let limits = Limits {
            position: d.max_position_error,
            tilt: d.max_tilt,
        };
        let r = crate::sim::reference::RefSample::default().pos;
        let mut y: PlantState = [0.0; 16];
        assert!(!diverged(&y, &r, &limits));
        y[4] = 1.2;
        assert!(!diverged(&y, &r, &limits));
        y[4] = -1.2001;
        assert!(diverged(&y, &r, &limits));
        y[4] = 0.0;
        y[0] = 12.0;
        y[1] = 16.0; // |e| = 20: not yet
        assert!(!diverged(&y, &r, &limits));
        y[2] = 0.1;
        assert!(diverged(&y, &r, &limits));
        y = [0.0; 16];
        y[14] = f64::NAN;
        assert!(diverged(&y, &r, &limits));
    }
}
