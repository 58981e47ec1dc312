//! Sines of time, stepped.
//!
//! The figure-eight and the `gusty` torques are sinusoids of `t_k = k·dt`,
//! whose phase reaches hundreds of radians in a 40 s flight. `sin_cos` of
//! such an argument needs an argument reduction, and those three calls per
//! step were more than half of a control step's trigonometry; rotating the
//! previous step's value by the fixed angle ω·dt costs four multiplications.
//!
//! A phasor holds one sinusoid a lane of `R`: the lockstep loop steps the
//! four flights' sinusoids as one.

use crate::lanes::{Lanewise, Real};
use crate::model::plant::rotate;

/// Steps between direct evaluations: the rounding of the rotations grows
/// by about one unit in the last place a step, so it stays near 1e-13 and
/// never accumulates over a flight.
const REANCHOR: usize = 1024;

/// `(sin θ_k, cos θ_k)` of the phase `θ_k = ω·t_k + φ` at `t_k = k·dt`.
///
/// The value at step k is a function of k alone (to rounding): the next
/// step after the last one asked for is a rotation of it, any other step
/// (and every [`REANCHOR`]th) is `sin_cos(ω·t_k + φ)` with `t_k` computed
/// as `k·dt`, never accumulated.
///
/// The sines are [`Real::sin_cos`], the same bits in every lane width.
/// Each lane has its own step index (a lane may be handed to a flight
/// that starts later than the others'), as an integral float.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phasor<R = f64> {
    omega: R,
    phase: R,
    dt: f64,
    /// `(sin, cos)` of ω·dt.
    rotation: (R, R),
    /// The step last asked for in each lane (NaN: none), and its value.
    last: Option<(R, (R, R))>,
}

impl<R: Real> Lanewise for Phasor<R> {
    type One = Phasor;
    /// Lane `i` evaluates afresh at its next step.
    fn put_lane(&mut self, i: usize, one: &Phasor) {
        self.omega.put_lane(i, &one.omega);
        self.phase.put_lane(i, &one.phase);
        self.rotation.put_lane(i, &one.rotation);
        if let Some((k, _)) = &mut self.last {
            k.put_lane(i, &f64::NAN);
        }
    }
}

impl<R: Real> Phasor<R> {
    pub fn new(omega: R, phase: R, dt: f64) -> Self {
        Self {
            omega,
            phase,
            dt,
            rotation: (omega * R::splat(dt)).sin_cos(),
            last: None,
        }
    }

    /// `(sin, cos)` of the phase at step `k`, lane by lane (`k` integral).
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn at(&mut self, k: R) -> (R, R) {
        let direct = |k: R| (self.omega * (k * R::splat(self.dt)) + self.phase).sin_cos();
        let value = match self.last {
            None => direct(k),
            Some((j, v)) => {
                let anchor =
                    (k * R::splat(1.0 / REANCHOR as f64)).floor() * R::splat(REANCHOR as f64);
                let next = (j + R::splat(1.0)).equal(k) & !anchor.equal(k);
                let rotated = rotate(v, self.rotation);
                if R::all(next) {
                    rotated
                } else {
                    // Lanes at different points: each as alone.
                    let same = j.equal(k);
                    let d = direct(k);
                    let pick = |r: R, d: R, v: R| R::select(same, v, R::select(next, r, d));
                    (pick(rotated.0, d.0, v.0), pick(rotated.1, d.1, v.1))
                }
            }
        };
        self.last = Some((k, value));
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn stepping_stays_on_the_direct_values() {
        // The gusty roll torque's frequency, over a 40 s flight and beyond.
        let (w, phase, dt) = (2.0 * PI * 0.9, 1.0, 1e-3);
        let mut p = Phasor::new(w, phase, dt);
        let mut worst: f64 = 0.0;
        for k in 0..100_000 {
            let (s, c) = p.at(k as f64);
            let (se, ce) = libm::sincos(w * (k as f64 * dt) + phase);
            worst = worst.max((s - se).abs()).max((c - ce).abs());
        }
        assert!(worst < 1e-12, "worst deviation {worst:e}");
        assert!(worst > 0.0, "the rotations were not exercised");
    }

    #[test]
    fn any_order_of_steps_gives_the_same_values() {
        let (w, phase, dt) = (2.0 * PI / 20.0, 0.0, 1e-3);
        let mut forward = Phasor::new(w, phase, dt);
        let ahead: Vec<_> = (0..3000).map(|k| forward.at(k as f64)).collect();
        let mut jumping = Phasor::new(w, phase, dt);
        for &k in &[2999, 17, 17, 18, 1024, 0, 2048, 2049] {
            let (s, c) = jumping.at(k as f64);
            assert!((s - ahead[k].0).abs() < 1e-13 && (c - ahead[k].1).abs() < 1e-13);
        }
    }

    /// Lanes at different steps, one of them handed to a new sinusoid
    /// mid-way, each give the bits of that lane's sinusoid alone.
    #[test]
    fn lanes_at_their_own_steps_give_each_lanes_bits() {
        use crate::lanes::F64x4;
        let dt = 1e-3;
        let (w, ph) = ([1.0, 2.5, 0.3, 7.0], [0.0, 0.4, -1.0, 2.0]);
        let mut alone: Vec<Phasor> = (0..4).map(|i| Phasor::new(w[i], ph[i], dt)).collect();
        let mut lanes = Phasor::new(F64x4::new(w), F64x4::new(ph), dt);
        let mut k = [0usize, 1000, 1023, 5];
        for step in 0..3000 {
            if step == 700 {
                // Lane 2 starts another sinusoid from step 0.
                let other = Phasor::new(4.0, 0.1, dt);
                lanes.put_lane(2, &other);
                alone[2] = other;
                k[2] = 0;
            }
            let got = lanes.at(F64x4::new(k.map(|k| k as f64)));
            for i in 0..4 {
                let want = alone[i].at(k[i] as f64);
                assert_eq!(
                    (got.0.lane(i).to_bits(), got.1.lane(i).to_bits()),
                    (want.0.to_bits(), want.1.to_bits()),
                    "lane {i} at step {}",
                    k[i]
                );
                k[i] += 1;
            }
        }
    }
}
