//! The rotor mixer (eq. 9 with the arm length, eq. 10) and its inverse.

use super::Vehicle;
use crate::lanes::Real;

/// Maps squared rotor speeds `w_i = Ω_i²` to thrust and torques, and back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer<R = f64> {
    b: R,
    d: R,
    lb: R,
}

crate::lanes::lanewise!(Mixer { b, d, lb });

impl Mixer {
    pub fn new(v: &Vehicle) -> Self {
        Self {
            b: v.b,
            d: v.d,
            lb: v.l * v.b,
        }
    }
}

impl<R: Real> Mixer<R> {
    /// The mixers of `L` vehicles, one a lane.
    pub fn from_lanes(each: &[Mixer]) -> Self {
        Self {
            b: R::from_lanes(|i| each[i].b),
            d: R::from_lanes(|i| each[i].d),
            lb: R::from_lanes(|i| each[i].lb),
        }
    }

    /// `(U1, u2, u3, u4)` produced by squared rotor speeds `w`.
    #[inline]
    pub fn mix(&self, w: [R; 4]) -> [R; 4] {
        [
            self.b * (w[0] + w[1] + w[2] + w[3]),
            self.lb * (w[3] - w[1]),
            self.lb * (w[2] - w[0]),
            self.d * (w[1] + w[3] - w[0] - w[2]),
        ]
    }

    /// The squared rotor speeds that produce `u = (U1, u2, u3, u4)` exactly.
    /// They can be negative when `u` is outside what rotors can produce.
    #[inline]
    pub fn unmix(&self, u: [R; 4]) -> [R; 4] {
        let two = R::splat(2.0);
        let s = u[0] / self.b;
        let y = u[3] / self.d;
        let roll = u[1] / self.lb;
        let pitch = u[2] / self.lb;
        let (sy_p, sy_m) = ((s + y) / two, (s - y) / two);
        [
            (sy_m - pitch) / two,
            (sy_p - roll) / two,
            (sy_m + pitch) / two,
            (sy_p + roll) / two,
        ]
    }

    /// Rotor speeds for commanded inputs, `Ω_i = sqrt(max(w_i, 0))`.
    #[inline]
    pub fn rotor_speeds(&self, u: [R; 4]) -> [R; 4] {
        self.unmix(u).map(|w| w.max(R::splat(0.0)).sqrt())
    }
}

/// The residual rotor speed of eq. 10, `Ωd = −Ω1 + Ω2 − Ω3 + Ω4`.
#[inline]
pub fn omega_d<R: Real>(omega: &[R; 4]) -> R {
    -omega[0] + omega[1] - omega[2] + omega[3]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn unmix_inverts_mix(w in prop::array::uniform4(0.0f64..1e5)) {
            let m = Mixer::new(&Vehicle::PAPER);
            let back = m.unmix(m.mix(w));
            for i in 0..4 {
                prop_assert!((back[i] - w[i]).abs() <= 1e-9 * (1.0 + w[i].abs()), "{back:?} vs {w:?}");
            }
        }

        #[test]
        fn mix_inverts_unmix(u1 in 0.0f64..20.0, u2 in -1.0f64..1.0, u3 in -1.0f64..1.0, u4 in -0.1f64..0.1) {
            let m = Mixer::new(&Vehicle::PAPER);
            let u = [u1, u2, u3, u4];
            let back = m.mix(m.unmix(u));
            for i in 0..4 {
                prop_assert!((back[i] - u[i]).abs() <= 1e-9 * (1.0 + u[i].abs()));
            }
        }
    }

    #[test]
    fn hover_thrust_gives_hover_speeds_and_no_residual() {
        let v = Vehicle::PAPER;
        let m = Mixer::new(&v);
        let omega = m.rotor_speeds([v.m * v.g, 0.0, 0.0, 0.0]);
        for o in omega {
            assert!((o - v.hover_speed()).abs() < 1e-9);
        }
        assert!(omega_d(&omega).abs() < 1e-9);
    }

    #[test]
    fn torques_have_the_signs_of_eq_9() {
        let m = Mixer::new(&Vehicle::PAPER);
        // Rotor 4 faster than rotor 2: positive roll torque.
        assert!(m.mix([1.0, 0.0, 0.0, 2.0])[1] > 0.0);
        // Rotor 3 faster than rotor 1: positive pitch torque.
        assert!(m.mix([0.0, 0.0, 2.0, 0.0])[2] > 0.0);
        // Rotors 2 and 4 faster: positive yaw torque.
        assert!(m.mix([0.0, 1.0, 0.0, 1.0])[3] > 0.0);
    }
}
