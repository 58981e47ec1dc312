//! The IT2 fuzzy PID of one position axis and the converter that turns the
//! three axes' virtual accelerations into thrust and attitude commands
//! (docs/model.md §4).

use super::fuzzy::It2Fuzzy;
use crate::lanes::Real;

/// Bound of the integral of the fuzzy output.
pub const INTEGRAL_LIMIT: f64 = 2.0;

/// Gains of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FpidAxisGains<R = f64> {
    pub kp: R,
    pub ki: R,
    pub kd: R,
    pub ku: R,
}

/// One axis: scaled, clamped inputs into F, then `u = ku·U + kI·I`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzyPid<R = f64> {
    pub gains: FpidAxisGains<R>,
    integral: R,
}

/// What one axis computed at a step, kept for the state update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FpidOutput<R = f64> {
    /// Virtual acceleration command, m/s².
    pub u: R,
    /// The fuzzy output U ∈ [−1, 1], which the integral accumulates.
    pub fuzzy: R,
}

crate::lanes::lanewise!(FpidAxisGains { kp, ki, kd, ku });
crate::lanes::lanewise!(FuzzyPid { gains, integral });

impl<R: Real> FuzzyPid<R> {
    pub fn new(gains: FpidAxisGains<R>) -> Self {
        Self {
            gains,
            integral: R::splat(0.0),
        }
    }

    /// Control for error `e = ref − meas` and its rate (from the measured
    /// velocity, not differentiated). Does not change the state.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn control(&self, fls: &It2Fuzzy<R>, e: R, de: R) -> FpidOutput<R> {
        let g = &self.gains;
        let (lo, hi) = (R::splat(-1.0), R::splat(1.0));
        let big_e = (g.kp * e).clamp(lo, hi);
        let big_de = (g.kd * de).clamp(lo, hi);
        let fuzzy = fls.eval(big_e, big_de);
        FpidOutput {
            u: g.ku * fuzzy + g.ki * self.integral,
            fuzzy,
        }
    }

    /// Forward Euler on the clamped integral, from this step's values.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn advance(&mut self, out: &FpidOutput<R>, dt: R) {
        self.integral = (self.integral + dt * out.fuzzy)
            .clamp(R::splat(-INTEGRAL_LIMIT), R::splat(INTEGRAL_LIMIT));
    }

    pub fn integral(&self) -> R {
        self.integral
    }
}

/// Largest tilt the converter commands, rad.
pub const TILT_LIMIT: f64 = 0.6;

/// Thrust and attitude commands from the virtual accelerations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conversion<R = f64> {
    /// Total thrust, N.
    pub u1: R,
    /// Roll and pitch commands φr, θr, rad (clamped to ±0.6).
    pub phi_r: R,
    pub theta_r: R,
}

/// Eqs. 15–17 as corrected in docs/model.md §4.3: they invert eq. 13 exactly. `m` is
/// the controller's nominal mass, `psi_d` the reference yaw.
// On the per-step path: see "Inlining" in `sim::run`.
#[inline(always)]
pub fn convert<R: Real>(u: [R; 3], psi_d: R, m: R, g: R) -> Conversion<R> {
    let [ux, uy, uz] = u;
    let uz = uz.max(R::splat(-0.8) * g);
    let t = (ux * ux + uy * uy + (uz + g) * (uz + g)).sqrt();
    let (spsi, cpsi) = psi_d.sin_cos();
    let phi_r = ((ux * spsi - uy * cpsi) / t)
        .clamp(R::splat(-1.0), R::splat(1.0))
        .asin();
    let theta_r = (ux * cpsi + uy * spsi).atan2(uz + g);
    let (lo, hi) = (R::splat(-TILT_LIMIT), R::splat(TILT_LIMIT));
    Conversion {
        u1: m * t,
        phi_r: phi_r.clamp(lo, hi),
        theta_r: theta_r.clamp(lo, hi),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::fuzzy::TypeReducer;
    use proptest::prelude::*;

    proptest! {
        /// Feeding the converter's output through the translational rows of
        /// eq. 8 gives back the commanded acceleration (inside the clamps).
        #[test]
        fn converter_inverts_eq_13(
            ux in -3.0f64..3.0, uy in -3.0f64..3.0, uz in -5.0f64..5.0, psi in -3.0f64..3.0,
        ) {
            let (m, g) = (0.65, 9.81);
            let c = convert([ux, uy, uz], psi, m, g);
            prop_assume!(c.phi_r.abs() < TILT_LIMIT && c.theta_r.abs() < TILT_LIMIT);
            let (sf, cf) = c.phi_r.sin_cos();
            let (st, ct) = c.theta_r.sin_cos();
            let (sp, cp) = psi.sin_cos();
            let a = c.u1 / m;
            let ax = (cf * st * cp + sf * sp) * a;
            let ay = (cf * st * sp - sf * cp) * a;
            let az = -g + cf * ct * a;
            prop_assert!((ax - ux).abs() < 1e-9 && (ay - uy).abs() < 1e-9 && (az - uz).abs() < 1e-9,
                "{ax} {ay} {az}");
        }
    }

    #[test]
    fn converter_floors_the_vertical_command_and_clamps_tilt() {
        let c = convert([0.0, 0.0, -100.0], 0.0, 1.0, 10.0);
        assert!((c.u1 - 2.0).abs() < 1e-12, "{c:?}");
        let c = convert([100.0, -100.0, 0.0], 0.0, 1.0, 10.0);
        assert_eq!(c.theta_r, TILT_LIMIT);
        assert_eq!(c.phi_r, TILT_LIMIT);
    }

    #[test]
    fn integral_accumulates_the_fuzzy_output_and_saturates() {
        let fls = It2Fuzzy::new([0.6; 3], TypeReducer::Exhaustive);
        let mut pid = FuzzyPid::new(FpidAxisGains {
            kp: 5.0,
            ki: 1.0,
            kd: 4.0,
            ku: 10.0,
        });
        for _ in 0..10_000 {
            let out = pid.control(&fls, 10.0, 10.0);
            assert_eq!(out.fuzzy, 1.0);
            pid.advance(&out, 1e-3);
        }
        assert_eq!(pid.integral(), INTEGRAL_LIMIT);
        assert_eq!(pid.control(&fls, 10.0, 10.0).u, 10.0 + 2.0);
    }
}
