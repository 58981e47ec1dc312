//! Rigid-body dynamics of eq. 8, with the corrections of docs/model.md §1 and §11.
//!
//! The state is a flat array so that the integrator can treat it as a
//! vector; [`RigidState`] names its slots. Everything here is generic over
//! the lane type ([`Real`]): `f64` for one flight, a vector for several.

use crate::lanes::Real;

/// Rigid-body state `(x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇)`: position in the
/// earth frame (z up), Z-Y-X Euler angles, and their rates.
pub type RigidState<R = f64> = [R; 12];

/// Slot indices of [`RigidState`].
pub mod idx {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const Z: usize = 2;
    pub const PHI: usize = 3;
    pub const THETA: usize = 4;
    pub const PSI: usize = 5;
    pub const VX: usize = 6;
    pub const VY: usize = 7;
    pub const VZ: usize = 8;
    pub const P_PHI: usize = 9;
    pub const P_THETA: usize = 10;
    pub const P_PSI: usize = 11;
}

/// What acts on the body during one RK4 stage.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantInputs<R = f64> {
    /// `(U1, u2, u3, u4)`: thrust and body torques, N and N·m.
    pub u: [R; 4],
    /// Residual rotor speed Ωd of eq. 10, rad/s.
    pub omega_d: R,
    /// External force `(Fx, Fy, Fz)`, N.
    pub force: [R; 3],
    /// External torque `(τφ, τθ, τψ)`, N·m.
    pub torque: [R; 3],
}

/// The plant's own mass and inertias (they may differ from the nominal ones
/// that the controllers use), with a1…a5 precomputed from them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body<R = f64> {
    pub ix: R,
    pub iy: R,
    pub iz: R,
    pub g: R,
    /// a1…a5 of eq. 8 from these inertias.
    pub a: [R; 5],
    /// 1/Ix, 1/Iy, 1/Iz: the derivative multiplies instead of dividing.
    inv_inertia: [R; 3],
}

crate::lanes::lanewise!(Body {
    ix,
    iy,
    iz,
    g,
    a,
    inv_inertia
});

impl<R: Real> Body<R> {
    pub fn new(ix: R, iy: R, iz: R, jr: R, g: R) -> Self {
        let one = R::splat(1.0);
        Self {
            ix,
            iy,
            iz,
            g,
            a: [
                (iy - iz) / ix,
                jr / ix,
                (iz - ix) / iy,
                jr / iy,
                (ix - iy) / iz,
            ],
            inv_inertia: [one / ix, one / iy, one / iz],
        }
    }

    /// Time derivative of the rigid-body state for mass `m` (eq. 8 corrected:
    /// the ÿ row as in docs/model.md §1, and the gyroscopic term of the θ̈ row with
    /// the sign opposite to the φ̈ row's, so that it does no work).
    #[inline]
    pub fn derivative(&self, m: R, s: &RigidState<R>, inp: &PlantInputs<R>) -> RigidState<R> {
        let trig = [s[3], s[4], s[5]].map(R::sin_cos);
        self.derivative_with_trig(m, s, inp, &trig)
    }

    /// [`Body::derivative`] with `(sin, cos)` of φ, θ, ψ supplied, so that an
    /// integrator can get them more cheaply than three `sin_cos` calls.
    #[inline]
    pub fn derivative_with_trig(
        &self,
        m: R,
        s: &RigidState<R>,
        inp: &PlantInputs<R>,
        trig: &[(R, R); 3],
    ) -> RigidState<R> {
        let [(sphi, cphi), (sth, cth), (spsi, cpsi)] = *trig;
        let [u1, u2, u3, u4] = inp.u;
        let (p, q, r) = (s[9], s[10], s[11]);
        let inv_m = R::splat(1.0) / m;
        let thrust = u1 * inv_m;
        let a = &self.a;
        let ii = &self.inv_inertia;
        [
            s[6],
            s[7],
            s[8],
            p,
            q,
            r,
            (cphi * sth * cpsi + sphi * spsi) * thrust + inp.force[0] * inv_m,
            (cphi * sth * spsi - sphi * cpsi) * thrust + inp.force[1] * inv_m,
            -self.g + cphi * cth * thrust + inp.force[2] * inv_m,
            a[0] * q * r + a[1] * q * inp.omega_d + (u2 + inp.torque[0]) * ii[0],
            a[2] * p * r - a[3] * p * inp.omega_d + (u3 + inp.torque[1]) * ii[1],
            a[4] * p * q + (u4 + inp.torque[2]) * ii[2],
        ]
    }
}

/// `(sin(a + d), cos(a + d))` from `(sin a, cos a)` for a small step `d`,
/// by the angle-sum identity with Taylor series of sin d and cos d. For
/// |d| ≤ 0.02 the truncation (d⁷/5040 < 3e-16) is below rounding; larger
/// steps fall back to evaluating `sincos(a + d)`. The RK4 stages move the
/// Euler angles by far less than that over 1 ms.
///
/// The series are in Horner form with their coefficients as constants:
/// nine rotations a step make divisions here cost more than the rest.
// Inlined always, its rare branch never: nine calls a step, and LLVM
// outlined the whole (the four-lane loop spent 6 % of its instructions in
// those calls).
#[inline(always)]
pub fn rotate_small<R: Real>(sc: (R, R), a: R, d: R) -> (R, R) {
    let c = R::splat;
    let (s3, s5) = (c(-1.0 / 6.0), c(1.0 / 120.0));
    let (c2, c4, c6) = (c(-1.0 / 2.0), c(1.0 / 24.0), c(-1.0 / 720.0));
    let large = d.abs().gt(c(0.02));
    let d2 = d * d;
    let sd = d * (c(1.0) + d2 * (s3 + d2 * s5));
    let cd = c(1.0) + d2 * (c2 + d2 * (c4 + d2 * c6));
    let small = rotate(sc, (sd, cd));
    // With lanes, the series is computed for every lane and the lanes past
    // 0.02 (if any) take the direct value.
    if R::any(large) {
        return direct_where(large, a + d, small);
    }
    small
}

/// `sin_cos(x)` in the lanes of `large`, `otherwise` in the others.
#[cold]
#[inline(never)]
fn direct_where<R: Real>(large: R::Mask, x: R, otherwise: (R, R)) -> (R, R) {
    let direct = x.sin_cos();
    (
        R::select(large, direct.0, otherwise.0),
        R::select(large, direct.1, otherwise.1),
    )
}

/// `(sin(a + d), cos(a + d))` from `(sin a, cos a)` and `(sin d, cos d)`:
/// the angle-sum identity, which every stepped sine in the loop uses.
#[inline]
pub fn rotate<R: Real>((sa, ca): (R, R), (sd, cd): (R, R)) -> (R, R) {
    (sa * cd + ca * sd, ca * cd - sa * sd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Vehicle;
    use proptest::prelude::*;

    fn body() -> Body {
        let v = Vehicle::PAPER;
        Body::new(v.ix, v.iy, v.iz, v.jr, v.g)
    }

    proptest! {
        /// With no torques, the rotational kinetic energy ½Σ I ω² (rates taken
        /// as body rates, the small-angle reading of eq. 8) must be constant:
        /// neither the gyroscopic Jr terms nor the inertia coupling do work.
        #[test]
        fn gyroscopic_and_coupling_terms_do_no_work(
            p in -5.0f64..5.0, q in -5.0f64..5.0, r in -5.0f64..5.0, od in -500.0f64..500.0
        ) {
            let b = body();
            let mut s = [0.0; 12];
            s[9] = p; s[10] = q; s[11] = r;
            let inp = PlantInputs { u: [0.0; 4], omega_d: od, ..Default::default() };
            let d = b.derivative(0.65, &s, &inp);
            let power = b.ix * p * d[9] + b.iy * q * d[10] + b.iz * r * d[11];
            prop_assert!(power.abs() <= 1e-9 * (1.0 + (p * q * r).abs() + (od * p * q).abs()), "power {power}");
        }
    }

    #[test]
    fn the_gyroscopic_terms_have_opposite_signs() {
        let b = body();
        let mut s = [0.0; 12];
        s[9] = 1.0;
        s[10] = 1.0;
        let inp = PlantInputs {
            omega_d: 100.0,
            ..Default::default()
        };
        let d = b.derivative(0.65, &s, &inp);
        // Only the Jr terms act (a1·q·r = 0 since r = 0; a3·p·r = 0).
        assert!(d[9] > 0.0 && d[10] < 0.0, "{d:?}");
    }

    proptest! {
        #[test]
        fn small_rotation_matches_sincos(a in -3.0f64..3.0, d in -0.05f64..0.05) {
            let (s, c) = rotate_small(libm::sincos(a), a, d);
            let (s2, c2) = libm::sincos(a + d);
            prop_assert!((s - s2).abs() < 1e-15 && (c - c2).abs() < 1e-15, "{s} {s2} {c} {c2}");
        }
    }

    #[test]
    fn hover_thrust_balances_gravity() {
        let b = body();
        let s = [0.0; 12];
        let inp = PlantInputs {
            u: [0.65 * 9.81, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let d = b.derivative(0.65, &s, &inp);
        assert!(d.iter().all(|v| v.abs() < 1e-12), "{d:?}");
    }
}
