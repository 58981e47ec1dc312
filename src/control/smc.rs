//! The sliding-mode attitude law of docs/model.md §6: one law, two pluggable
//! parts. `smc`, `asmc` and `iasmc` differ only in the switching function σ
//! and in how the switching gain k1 evolves, so they are one
//! [`SlidingAxis`] with a [`Switching`] and a [`GainLaw`], not three copies.

use serde::{Deserialize, Serialize};
use std::str::FromStr;

use super::gains::AttitudeGains;
use crate::lanes::Real;
use crate::model::Vehicle;
use crate::model::plant::RigidState;
use crate::names::{Named, named_enum};

/// The switching function σ(s).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Switching {
    /// `sgn(s)` with `sgn(0) = 0`: the classical discontinuous law.
    Sign,
    /// `erf(s)`: smooth, which is what attenuates chattering (eq. 36).
    Erf,
}

impl Switching {
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn eval<R: Real>(self, s: R) -> R {
        match self {
            // f64::signum(0.0) is 1.0; docs/model.md §6 has sgn(0) = 0.
            Switching::Sign => {
                let zero = R::splat(0.0);
                R::select(
                    s.gt(zero),
                    R::splat(1.0),
                    R::select(s.lt(zero), R::splat(-1.0), zero),
                )
            }
            Switching::Erf => s.erf(),
        }
    }
}

/// How the switching gain k1 of one axis evolves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GainLaw<R = f64> {
    /// k1 stays at its initial value (`smc`).
    Constant,
    /// `k̇1 = β|s|` (eq. 35, `asmc`): it can only grow.
    Adaptive { beta: R },
    /// The improved law of eqs. 37–39 (`iasmc`): grows while
    /// `erf(|s|) > ε`, decays otherwise, never below zero.
    Improved {
        eps: R,
        phi_up: R,
        phi_down: R,
        alpha: R,
    },
}

impl<R: Real> crate::lanes::Lanewise for GainLaw<R> {
    type One = GainLaw;
    fn put_lane(&mut self, i: usize, one: &GainLaw) {
        match (self, one) {
            (GainLaw::Constant, GainLaw::Constant) => {}
            (GainLaw::Adaptive { beta }, GainLaw::Adaptive { beta: b }) => beta.put_lane(i, b),
            (
                GainLaw::Improved {
                    eps,
                    phi_up,
                    phi_down,
                    alpha,
                },
                GainLaw::Improved {
                    eps: e,
                    phi_up: u,
                    phi_down: d,
                    alpha: a,
                },
            ) => {
                eps.put_lane(i, e);
                phi_up.put_lane(i, u);
                phi_down.put_lane(i, d);
                alpha.put_lane(i, a);
            }
            _ => unreachable!("lanes of one controller"),
        }
    }
}

impl<R: Real> GainLaw<R> {
    /// The laws of several flights, lane `i` being `law(i)`; all of one
    /// kind (the batched loop groups flights by controller).
    pub fn from_lanes(law: impl Fn(usize) -> GainLaw) -> Self {
        match law(0) {
            GainLaw::Constant => GainLaw::Constant,
            GainLaw::Adaptive { .. } => GainLaw::Adaptive {
                beta: R::from_lanes(|i| match law(i) {
                    GainLaw::Adaptive { beta } => beta,
                    _ => unreachable!("lanes of one controller"),
                }),
            },
            GainLaw::Improved { .. } => {
                let field = |k: usize| {
                    R::from_lanes(|i| match law(i) {
                        GainLaw::Improved {
                            eps,
                            phi_up,
                            phi_down,
                            alpha,
                        } => [eps, phi_up, phi_down, alpha][k],
                        _ => unreachable!("lanes of one controller"),
                    })
                };
                GainLaw::Improved {
                    eps: field(0),
                    phi_up: field(1),
                    phi_down: field(2),
                    alpha: field(3),
                }
            }
        }
    }

    /// The next k1 after one forward-Euler step from `k1` at sliding value `s`.
    /// `erf_abs_s` is `erf(|s|)`, passed in because the switching function
    /// often has it already.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn advance(self, k1: R, s: R, erf_abs_s: R, dt: R) -> R {
        match self {
            GainLaw::Constant => k1,
            GainLaw::Adaptive { beta } => k1 + dt * beta * s.abs(),
            GainLaw::Improved {
                eps,
                phi_up,
                phi_down,
                alpha,
            } => {
                let zero = R::splat(0.0);
                let delta = erf_abs_s - eps;
                let phi = R::select(delta.gt(zero), phi_up, phi_down);
                let ratio = s.abs() / alpha;
                let growing = k1.gt(zero);
                let rate = if R::any(growing) {
                    // (|s|/α)^(−δ) as exp(−δ·ln(|s|/α)), which is cheaper
                    // than pow here; |δ| < 1 keeps the relative error near
                    // 1e-14. At s = 0 (ε > 0 makes it the only case),
                    // ln 0 = −∞ and −δ = ε give exp(−∞) = 0: the 0^x = 0 of docs/model.md §6.
                    R::select(
                        growing,
                        phi * (-delta * ratio.ln()).exp() * delta,
                        phi * ratio,
                    )
                } else {
                    phi * ratio
                };
                (k1 + dt * rate).max(zero)
            }
        }
    }
}

named_enum! {
    /// The three attitude controllers of the paper.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
    #[serde(rename_all = "lowercase")]
    pub enum ControllerKind {
        Smc = "smc",
        Asmc = "asmc",
        Iasmc = "iasmc",
    }
}

impl ControllerKind {
    pub fn switching(self) -> Switching {
        match self {
            ControllerKind::Smc | ControllerKind::Asmc => Switching::Sign,
            ControllerKind::Iasmc => Switching::Erf,
        }
    }

    /// The gain law of axis `i` and its initial k1.
    pub fn gain_law(self, g: &AttitudeGains, i: usize) -> (GainLaw, f64) {
        match self {
            ControllerKind::Smc => (GainLaw::Constant, g.smc_k1[i]),
            ControllerKind::Asmc => (GainLaw::Adaptive { beta: g.beta[i] }, 0.0),
            ControllerKind::Iasmc => (
                GainLaw::Improved {
                    eps: g.eps[i],
                    phi_up: g.phi_up[i],
                    phi_down: g.phi_down[i],
                    alpha: g.alpha[i],
                },
                0.0,
            ),
        }
    }
}

impl FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::from_name(s)
            .ok_or_else(|| format!("unknown controller '{s}', valid: {}", Self::name_list()))
    }
}

/// The sliding-mode law of one axis with its two adaptive states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlidingAxis<R = f64> {
    pub lambda: R,
    pub k2: R,
    pub gamma: R,
    pub switching: Switching,
    pub law: GainLaw<R>,
    /// Switching gain.
    pub k1: R,
    /// Disturbance estimate ζ̂ (eq. 33).
    pub zeta: R,
}

/// What one axis computed at a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlidingOutput<R = f64> {
    /// Sliding variable `s = ė + λe`.
    pub s: R,
    /// σ(s).
    pub sigma: R,
    /// `U = −ζ̂ − k1·σ(s) − k2·s` (eq. 34).
    pub reaching: R,
}

// The switching function is the group's: lanes share a controller.
crate::lanes::lanewise!(SlidingAxis {
    lambda,
    k2,
    gamma,
    law,
    k1,
    zeta
});

impl<R: Real> SlidingAxis<R> {
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn control(&self, e: R, e_dot: R) -> SlidingOutput<R> {
        let s = e_dot + self.lambda * e;
        let sigma = self.switching.eval(s);
        SlidingOutput {
            s,
            sigma,
            reaching: -self.zeta - self.k1 * sigma - self.k2 * s,
        }
    }

    /// Forward Euler on ζ̂ and k1, both from this step's values.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn advance(&mut self, out: &SlidingOutput<R>, dt: R) {
        let erf_abs = match (self.law, self.switching) {
            (GainLaw::Improved { .. }, Switching::Erf) => out.sigma.abs(),
            (GainLaw::Improved { .. }, Switching::Sign) => out.s.abs().erf(),
            _ => R::splat(0.0),
        };
        self.k1 = self.law.advance(self.k1, out.s, erf_abs, dt);
        self.zeta += dt * out.s / self.gamma;
    }
}

/// The attitude command of one step for the three axes: angle, rate and
/// acceleration (φ and θ from the command filter, ψ from the reference).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeCommand<R = f64> {
    pub angle: [R; 3],
    pub rate: [R; 3],
    pub accel: [R; 3],
}

/// Torques of eq. 28 from the three sliding axes, with the nominal model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeController<R = f64> {
    pub axes: [SlidingAxis<R>; 3],
    inertia: [R; 3],
    a: [R; 5],
}

/// What the attitude controller computed at a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeOutput<R = f64> {
    /// `(u2, u3, u4)`, N·m.
    pub torque: [R; 3],
    pub axes: [SlidingOutput<R>; 3],
}

impl AttitudeController {
    pub fn new(kind: ControllerKind, gains: &AttitudeGains, nominal: &Vehicle) -> Self {
        let axes = std::array::from_fn(|i| {
            let (law, k1) = kind.gain_law(gains, i);
            SlidingAxis {
                lambda: gains.lambda[i],
                k2: gains.k2[i],
                gamma: gains.gamma[i],
                switching: kind.switching(),
                law,
                k1,
                zeta: 0.0,
            }
        });
        Self {
            axes,
            inertia: [nominal.ix, nominal.iy, nominal.iz],
            a: nominal.a(),
        }
    }
}

crate::lanes::lanewise!(AttitudeController { axes, inertia, a });

impl<R: Real> AttitudeController<R> {
    /// The controllers of several flights, one a lane, all of one kind.
    pub fn from_lanes(each: &[AttitudeController]) -> Self {
        let lane = |f: &dyn Fn(&AttitudeController) -> f64| R::from_lanes(|i| f(&each[i]));
        Self {
            axes: std::array::from_fn(|j| SlidingAxis {
                lambda: lane(&|c| c.axes[j].lambda),
                k2: lane(&|c| c.axes[j].k2),
                gamma: lane(&|c| c.axes[j].gamma),
                switching: each[0].axes[j].switching,
                law: GainLaw::from_lanes(|i| each[i].axes[j].law),
                k1: lane(&|c| c.axes[j].k1),
                zeta: lane(&|c| c.axes[j].zeta),
            }),
            inertia: std::array::from_fn(|j| lane(&|c| c.inertia[j])),
            a: std::array::from_fn(|j| lane(&|c| c.a[j])),
        }
    }

    /// Eq. 28 on the measured state `meas`, with the residual rotor speed
    /// `omega_d` known to the controller at this step.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn control(
        &self,
        meas: &RigidState<R>,
        cmd: &AttitudeCommand<R>,
        omega_d: R,
    ) -> AttitudeOutput<R> {
        let (p, q, r) = (meas[9], meas[10], meas[11]);
        let a = &self.a;
        // The model terms that the law cancels, per axis.
        let model = [
            -a[0] * q * r - a[1] * q * omega_d,
            -a[2] * p * r + a[3] * p * omega_d,
            -a[4] * p * q,
        ];
        let mut out = AttitudeOutput::default();
        for i in 0..3 {
            let e = meas[3 + i] - cmd.angle[i];
            let e_dot = meas[9 + i] - cmd.rate[i];
            let ax = &self.axes[i];
            let o = ax.control(e, e_dot);
            out.torque[i] =
                self.inertia[i] * (cmd.accel[i] + model[i] - ax.lambda * e_dot + o.reaching);
            out.axes[i] = o;
        }
        out
    }

    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn advance(&mut self, out: &AttitudeOutput<R>, dt: R) {
        for (axis, o) in self.axes.iter_mut().zip(&out.axes) {
            axis.advance(o, dt);
        }
    }

    pub fn k1(&self) -> [R; 3] {
        self.axes.map(|a| a.k1)
    }

    pub fn zeta(&self) -> [R; 3] {
        self.axes.map(|a| a.zeta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_of_zero_is_zero() {
        assert_eq!(Switching::Sign.eval(0.0), 0.0);
        assert_eq!(Switching::Sign.eval(-0.0), 0.0);
        assert_eq!(Switching::Sign.eval(-2.0), -1.0);
        assert_eq!(Switching::Erf.eval(0.0), 0.0);
    }

    #[test]
    fn improved_law_grows_above_threshold_and_decays_below() {
        let law = GainLaw::Improved {
            eps: 0.01,
            phi_up: 0.6,
            phi_down: 5.0,
            alpha: 50.0,
        };
        // From zero the gain always starts to grow with |s|.
        let k = law.advance(0.0, 0.5, libm::erf(0.5), 1e-3);
        assert!((k - 1e-3 * 0.6 * 0.5 / 50.0).abs() < 1e-15);
        // Large |s|: δ > 0, grows.
        assert!(law.advance(1.0, 0.5, libm::erf(0.5), 1e-3) > 1.0);
        // Tiny |s|: δ < 0, decays.
        let s = 1e-4;
        assert!(law.advance(1.0, s, libm::erf(s), 1e-3) < 1.0);
        // At s = 0 with k1 > 0 the rate is φ·0^ε·(−ε) = 0.
        assert_eq!(law.advance(1.0, 0.0, 0.0, 1e-3), 1.0);
        // Never negative.
        assert!(law.advance(1e-9, s, libm::erf(s), 1.0) >= 0.0);
    }

    #[test]
    fn adaptive_law_only_grows() {
        let law = GainLaw::Adaptive { beta: 0.1 };
        assert_eq!(law.advance(1.0, -2.0, 0.0, 0.5), 1.1);
        assert_eq!(law.advance(1.0, 0.0, 0.0, 0.5), 1.0);
    }

    #[test]
    fn controller_names_parse() {
        for c in ControllerKind::ALL {
            assert_eq!(c.name().parse::<ControllerKind>().unwrap(), c);
        }
        let e = "pid".parse::<ControllerKind>().unwrap_err();
        assert!(e.contains("smc, asmc, iasmc"));
    }

    #[test]
    fn torque_cancels_the_model_and_reaches_the_surface() {
        // With the plant equal to the nominal model, eq. 28 makes ṡ = U.
        let v = Vehicle::PAPER;
        let ctl = AttitudeController::new(ControllerKind::Smc, &AttitudeGains::default(), &v);
        let mut meas = [0.0; 12];
        meas[3] = 0.1;
        meas[9] = 0.3;
        meas[10] = -0.2;
        meas[11] = 0.5;
        let cmd = AttitudeCommand::default();
        let od = 40.0;
        let out = ctl.control(&meas, &cmd, od);
        let a = v.a();
        let (p, q, r) = (0.3, -0.2, 0.5);
        let phi_dd = a[0] * q * r + a[1] * q * od + out.torque[0] / v.ix;
        let s_dot = phi_dd + 10.0 * p;
        assert!((s_dot - out.axes[0].reaching).abs() < 1e-9, "{s_dot}");
    }
}
