//! Tracking and chattering metrics of one run, and its cost (docs/model.md §8).
//!
//! [`Accumulator`] is fed once per control step by the loop and keeps only
//! running sums, so a metrics-only run allocates nothing.

use serde::{Deserialize, Serialize};

use crate::lanes::Real;

/// One value per tracked axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PerAxis {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub phi: f64,
    pub theta: f64,
    pub psi: f64,
}

impl PerAxis {
    pub const NAMES: [&'static str; 6] = ["x", "y", "z", "phi", "theta", "psi"];

    pub fn from_array(v: [f64; 6]) -> Self {
        Self {
            x: v[0],
            y: v[1],
            z: v[2],
            phi: v[3],
            theta: v[4],
            psi: v[5],
        }
    }

    pub fn to_array(self) -> [f64; 6] {
        [self.x, self.y, self.z, self.phi, self.theta, self.psi]
    }
}

/// Weights of the cost `J = ISE_pos/T + w_tv·(TV_att + TV_thr)/T + w_ise_att·ISE_att/T`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostWeights {
    pub w_tv: f64,
    /// Not in the paper's cost (default 0, docs/model.md §8.2): an option for objectives that
    /// also want attitude tracking to count.
    pub w_ise_att: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        Self {
            w_tv: 2e-5,
            w_ise_att: 0.0,
        }
    }
}

/// Cost of a run that diverged at `t_f` of `duration`: above every finite
/// run's cost, and lower the longer it survived.
pub fn divergence_cost(t_f: f64, duration: f64) -> f64 {
    1e6 * (2.0 - t_f / duration)
}

/// Everything reported about one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    /// Control steps run.
    pub steps: usize,
    /// Time at which the run stopped (its duration unless it diverged), s.
    pub t_f: f64,
    pub diverged: bool,
    /// `Σ (e_x² + e_y² + e_z²) dt`, m²·s.
    pub ise_pos: f64,
    /// `Σ (e_φ² + e_θ² + e_ψ²) dt`, rad²·s.
    pub ise_att: f64,
    /// Total variation of u2/Ix, u3/Iy, u4/Iz, rad/s².
    pub tv_att: f64,
    /// Total variation of U1/m, m/s².
    pub tv_thr: f64,
    pub cost: f64,
    pub iae: PerAxis,
    pub rms: PerAxis,
    pub max: PerAxis,
    /// Switching gains k1 (φ, θ, ψ) at the end of the run.
    pub k1_final: [f64; 3],
    /// Largest |φ| or |θ| of the true state, rad.
    #[serde(default)]
    pub max_tilt: f64,
    /// Share of control steps with some rotor command at its speed limit
    /// (0 under ideal actuation).
    #[serde(default)]
    pub saturation: f64,
}

/// Running sums of one run, or of several in lockstep (one a lane: a
/// flight that stops early takes its metrics with [`Self::finish_lane`]
/// at that step, and what its lane sums afterwards is never read).
#[derive(Debug, Clone)]
pub struct Accumulator<R = f64> {
    dt: R,
    /// Steps recorded, lane by lane, counted in a float (exact to 2^53).
    steps: R,
    ise_pos: R,
    ise_att: R,
    abs: [R; 6],
    sq: [R; 6],
    max: [R; 6],
    tv_att: R,
    tv_thr: R,
    prev: Option<[R; 4]>,
    /// 1 in the lanes whose flight has no step yet although `prev` is
    /// set (a lane handed to a new flight), else 0; `None` when no lane is.
    fresh: Option<R>,
    max_tilt: R,
    /// Steps with a rotor at its limit, counted in a float (exact to 2^53).
    saturated: R,
    /// 1/m, 1/Ix, 1/Iy, 1/Iz of the nominal model, to normalise inputs.
    input_scale: [R; 4],
}

impl<R: Real> Accumulator<R> {
    /// `nominal` = (m, Ix, Iy, Iz) used to normalise the inputs.
    pub fn new(dt: R, nominal: [R; 4]) -> Self {
        let zero = R::splat(0.0);
        Self {
            dt,
            steps: zero,
            ise_pos: zero,
            ise_att: zero,
            abs: [zero; 6],
            sq: [zero; 6],
            max: [zero; 6],
            tv_att: zero,
            tv_thr: zero,
            prev: None,
            fresh: None,
            max_tilt: zero,
            saturated: zero,
            input_scale: nominal.map(|v| R::splat(1.0) / v),
        }
    }

    /// One step: errors `(e_x, e_y, e_z, e_φ, e_θ, e_ψ)` on the true state and
    /// the inputs `(U1, u2, u3, u4)` as commanded.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn record(&mut self, e: &[R; 6], inputs: &[R; 4]) {
        let dt = self.dt;
        for (i, &ei) in e.iter().enumerate() {
            let a = ei.abs();
            self.abs[i] += a;
            self.sq[i] += ei * ei;
            // NaN-propagating max: a non-finite error must not vanish.
            self.max[i] = R::select(a.gt(self.max[i]) | a.is_nan(), a, self.max[i]);
        }
        self.ise_pos += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) * dt;
        self.ise_att += (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]) * dt;
        let v = [
            inputs[0] * self.input_scale[0],
            inputs[1] * self.input_scale[1],
            inputs[2] * self.input_scale[2],
            inputs[3] * self.input_scale[3],
        ];
        if let Some(p) = self.prev {
            let thr = (v[0] - p[0]).abs();
            let att = (v[1] - p[1]).abs() + (v[2] - p[2]).abs() + (v[3] - p[3]).abs();
            match self.fresh {
                None => {
                    self.tv_thr += thr;
                    self.tv_att += att;
                }
                // A fresh lane's first step has no variation: its sums
                // stay at +0, as they do alone.
                Some(fresh) => {
                    let first = fresh.gt(R::splat(0.0));
                    self.tv_thr = R::select(first, self.tv_thr, self.tv_thr + thr);
                    self.tv_att = R::select(first, self.tv_att, self.tv_att + att);
                    self.fresh = None;
                }
            }
        }
        self.prev = Some(v);
        self.steps += R::splat(1.0);
    }

    /// The true roll and pitch at one step.
    #[inline(always)]
    pub fn record_tilt(&mut self, phi: R, theta: R) {
        let a = phi.abs().max(theta.abs());
        self.max_tilt = R::select(a.gt(self.max_tilt) | a.is_nan(), a, self.max_tilt);
    }

    /// One step, in the lanes where `saturated` holds, with a rotor command
    /// at its limit.
    #[inline(always)]
    pub fn record_saturated(&mut self, saturated: R::Mask) {
        self.saturated += R::select(saturated, R::splat(1.0), R::splat(0.0));
    }

    /// The metrics of lane `i` as [`Self::finish`] gives them, from the
    /// steps recorded so far.
    pub fn finish_lane(
        &self,
        i: usize,
        duration: f64,
        t_f: f64,
        diverged: bool,
        k1_final: [f64; 3],
        weights: &CostWeights,
    ) -> RunMetrics {
        let lane = |v: R| v.lane(i);
        Accumulator::<f64> {
            dt: lane(self.dt),
            steps: lane(self.steps),
            ise_pos: lane(self.ise_pos),
            ise_att: lane(self.ise_att),
            abs: self.abs.map(lane),
            sq: self.sq.map(lane),
            max: self.max.map(lane),
            tv_att: lane(self.tv_att),
            tv_thr: lane(self.tv_thr),
            prev: self.prev.map(|p| p.map(lane)),
            fresh: None,
            max_tilt: lane(self.max_tilt),
            saturated: lane(self.saturated),
            input_scale: self.input_scale.map(lane),
        }
        .finish(duration, t_f, diverged, k1_final, weights)
    }
}

impl<R: Real> crate::lanes::Lanewise for Accumulator<R> {
    type One = Accumulator;
    /// Lane `i` starts afresh: no steps, zero sums, `one`'s scales.
    fn put_lane(&mut self, i: usize, one: &Accumulator) {
        debug_assert!(
            one.steps == 0.0 && one.prev.is_none(),
            "a fresh accumulator"
        );
        self.dt.put_lane(i, &one.dt);
        self.steps.put_lane(i, &0.0);
        self.ise_pos.put_lane(i, &0.0);
        self.ise_att.put_lane(i, &0.0);
        self.abs.put_lane(i, &[0.0; 6]);
        self.sq.put_lane(i, &[0.0; 6]);
        self.max.put_lane(i, &[0.0; 6]);
        self.tv_att.put_lane(i, &0.0);
        self.tv_thr.put_lane(i, &0.0);
        if self.prev.is_some() {
            let fresh = self.fresh.get_or_insert(R::splat(0.0));
            fresh.put_lane(i, &1.0);
        }
        self.max_tilt.put_lane(i, &0.0);
        self.saturated.put_lane(i, &0.0);
        self.input_scale.put_lane(i, &one.input_scale);
    }
}

impl Accumulator {
    /// The metrics of a run of nominal length `duration` that stopped at
    /// `t_f` (diverged or not), with the cost under `weights`.
    pub fn finish(
        &self,
        duration: f64,
        t_f: f64,
        diverged: bool,
        k1_final: [f64; 3],
        weights: &CostWeights,
    ) -> RunMetrics {
        let n = self.steps.max(1.0);
        let dt = self.dt;
        let cost = if diverged {
            divergence_cost(t_f, duration)
        } else {
            (self.ise_pos
                + weights.w_tv * (self.tv_att + self.tv_thr)
                + weights.w_ise_att * self.ise_att)
                / duration
        };
        RunMetrics {
            steps: self.steps as usize,
            t_f,
            diverged,
            ise_pos: self.ise_pos,
            ise_att: self.ise_att,
            tv_att: self.tv_att,
            tv_thr: self.tv_thr,
            cost,
            iae: PerAxis::from_array(self.abs.map(|a| a * dt)),
            rms: PerAxis::from_array(self.sq.map(|s| (s / n).sqrt())),
            max: PerAxis::from_array(self.max),
            k1_final,
            max_tilt: self.max_tilt,
            saturation: self.saturated / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_follow_the_spec() {
        let mut acc = Accumulator::new(0.5, [2.0, 1.0, 1.0, 4.0]);
        acc.record(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[2.0, 0.0, 0.0, 0.0]);
        acc.record(&[-1.0, 2.0, 0.0, 0.1, 0.0, 0.0], &[4.0, 1.0, -1.0, 8.0]);
        let m = acc.finish(1.0, 1.0, false, [0.0; 3], &CostWeights::default());
        assert_eq!(m.steps, 2);
        assert!((m.ise_pos - (1.0 + 5.0) * 0.5).abs() < 1e-12);
        assert!((m.ise_att - 0.01 * 0.5).abs() < 1e-12);
        assert!((m.tv_thr - 1.0).abs() < 1e-12); // U1/m: 1 → 2
        assert!((m.tv_att - (1.0 + 1.0 + 2.0)).abs() < 1e-12);
        assert!((m.iae.x - 1.0).abs() < 1e-12);
        assert!((m.rms.y - 2.0f64.sqrt()).abs() < 1e-12);
        assert_eq!(m.max.x, 1.0);
        assert!((m.cost - (3.0 + 2e-5 * 5.0)).abs() < 1e-12);
    }

    #[test]
    fn diverged_runs_rank_behind_finite_ones_and_by_survival() {
        let acc = Accumulator::new(1e-3, [1.0; 4]);
        let w = CostWeights::default();
        let early = acc.finish(40.0, 4.0, true, [0.0; 3], &w);
        let late = acc.finish(40.0, 36.0, true, [0.0; 3], &w);
        assert_eq!(early.cost, 1e6 * (2.0 - 0.1));
        assert!(late.cost < early.cost);
        assert!(late.cost > 1e6);
    }
}
