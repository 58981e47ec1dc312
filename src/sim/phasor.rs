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

use crate::lanes::Real;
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
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phasor<R = f64> {
    omega: R,
    phase: R,
    dt: f64,
    /// `(sin, cos)` of ω·dt.
    rotation: (R, R),
    last: Option<(usize, (R, R))>,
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

    /// `(sin, cos)` of the phase at step `k`.
    #[inline]
    pub fn at(&mut self, k: usize) -> (R, R) {
        let value = match self.last {
            Some((j, v)) if j == k => v,
            Some((j, v)) if j + 1 == k && !k.is_multiple_of(REANCHOR) => rotate(v, self.rotation),
            _ => (self.omega * R::splat(k as f64 * self.dt) + self.phase).sin_cos(),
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
            let (s, c) = p.at(k);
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
        let ahead: Vec<_> = (0..3000).map(|k| forward.at(k)).collect();
        let mut jumping = Phasor::new(w, phase, dt);
        for &k in &[2999, 17, 17, 18, 1024, 0, 2048, 2049] {
            let (s, c) = jumping.at(k);
            assert!((s - ahead[k].0).abs() < 1e-13 && (c - ahead[k].1).abs() < 1e-13);
        }
    }
}
