//! The scenarios' external loads at the RK4 stage times, for the flights
//! in the lanes of `R` (one flight with `f64`).
//!
//! Each lane has its own [`Disturbance`]; the loads of all lanes are
//! computed as vectors, slot by slot: slot `s` of the torque sinusoids is
//! every lane's `s`-th sinusoid (a lane with fewer has none there), and so
//! on for the gusts. A lane's contribution is added under a mask, never
//! multiplied by zero, so each lane's sums are the very operations, in the
//! very order, of that flight alone.

use std::f64::consts::PI;

use super::phasor::Phasor;
use super::scenario::{Disturbance, MAX_TORQUE_SINES};
use crate::lanes::{Lanewise, Real, put_mask_lane};
use crate::model::plant::rotate;

/// (force, torque) at one stage time, N and N·m.
pub type Load<R> = ([R; 3], [R; 3]);

/// Torque sinusoid slot `s` of every lane.
#[derive(Debug, Clone, Copy)]
struct SineSlot<R: Real> {
    /// Which body axis each lane's sinusoid acts on (none where the lane
    /// has no sinusoid in this slot).
    axis: [R::Mask; 3],
    amplitude: R,
    phasor: Phasor<R>,
    /// `(sin, cos)` of the phase advance over h/2.
    half_step: (R, R),
}

/// Gust slot `g` of every lane: a raised cosine over `[start, end]`.
#[derive(Debug, Clone, Copy)]
struct GustSlot<R: Real> {
    axis: [R::Mask; 3],
    /// +∞ where the lane has no gust in this slot: never active.
    start: R,
    end: R,
    /// 2π / length.
    scale: R,
    /// amplitude / 2.
    half: R,
}

/// A disturbance evaluated at the three distinct RK4 stage times of step k
/// of fixed length `h`: `t_k`, `t_k + h/2`, `t_k + h`. Each torque sinusoid
/// is a [`Phasor`] stepped with k, and reaches the later stages by the
/// angle-sum identity (the rotation by h/2 is computed once): no `sin_cos`
/// per step at all.
#[derive(Debug, Clone)]
pub struct DisturbanceStages<R: Real = f64> {
    h: f64,
    /// No lane has any load.
    none: bool,
    sines: [Option<SineSlot<R>>; MAX_TORQUE_SINES],
    /// The yaw step's (time, size); time +∞ where a lane has none.
    yaw: Option<(R, R)>,
    /// One allocation a run, none a step.
    gusts: Vec<GustSlot<R>>,
}

/// Lane `i` of a slot's axis masks becomes `one`'s.
fn put_axis_lane<R: Real>(axis: &mut [R::Mask; 3], i: usize, one: &[bool; 3]) {
    for (a, &o) in axis.iter_mut().zip(one) {
        put_mask_lane::<R>(a, i, o);
    }
}

impl<R: Real> SineSlot<R> {
    /// No sinusoid in any lane.
    fn absent(h: f64) -> Self {
        let zero = R::splat(0.0);
        SineSlot {
            axis: [R::mask_from_lanes(|_| false); 3],
            amplitude: zero,
            phasor: Phasor::new(zero, zero, h),
            half_step: (zero, R::splat(1.0)),
        }
    }

    fn put_lane(&mut self, i: usize, one: &SineSlot<f64>) {
        put_axis_lane::<R>(&mut self.axis, i, &one.axis);
        self.amplitude.put_lane(i, &one.amplitude);
        self.phasor.put_lane(i, &one.phasor);
        self.half_step.put_lane(i, &one.half_step);
    }
}

impl<R: Real> GustSlot<R> {
    /// No gust in any lane: the values [`DisturbanceStages::new`] gives a
    /// lane without one.
    fn absent() -> Self {
        GustSlot {
            axis: [R::mask_from_lanes(|_| false); 3],
            start: R::splat(f64::INFINITY),
            end: R::splat(f64::INFINITY),
            scale: R::splat(1.0),
            half: R::splat(0.0),
        }
    }

    fn put_lane(&mut self, i: usize, one: &GustSlot<f64>) {
        put_axis_lane::<R>(&mut self.axis, i, &one.axis);
        self.start.put_lane(i, &one.start);
        self.end.put_lane(i, &one.end);
        self.scale.put_lane(i, &one.scale);
        self.half.put_lane(i, &one.half);
    }
}

/// A lane handed to another flight takes that flight's loads slot by slot,
/// and an absent slot where it has fewer than the other lanes (slots are
/// added where it has more).
impl<R: Real> Lanewise for DisturbanceStages<R> {
    type One = DisturbanceStages;
    fn put_lane(&mut self, i: usize, one: &DisturbanceStages) {
        let h = self.h;
        self.none &= one.none;
        for (slot, theirs) in self.sines.iter_mut().zip(&one.sines) {
            match (slot.as_mut(), theirs) {
                (None, None) => {}
                (Some(s), Some(t)) => s.put_lane(i, t),
                (Some(s), None) => s.put_lane(i, &SineSlot::absent(h)),
                (None, Some(t)) => slot.insert(SineSlot::absent(h)).put_lane(i, t),
            }
        }
        let no_yaw = (f64::INFINITY, 0.0);
        match (&mut self.yaw, one.yaw) {
            (None, None) => {}
            (Some(y), theirs) => y.put_lane(i, &theirs.unwrap_or(no_yaw)),
            (slot @ None, Some(theirs)) => slot
                .insert((R::splat(no_yaw.0), R::splat(no_yaw.1)))
                .put_lane(i, &theirs),
        }
        if self.gusts.len() < one.gusts.len() {
            self.gusts.resize(one.gusts.len(), GustSlot::absent());
        }
        for (g, slot) in self.gusts.iter_mut().enumerate() {
            slot.put_lane(i, one.gusts.get(g).unwrap_or(&GustSlot::absent()));
        }
    }
}

impl<R: Real> DisturbanceStages<R> {
    /// Lane `i` flies `kinds[i]` (`kinds.len()` = `R::LANES`); each must
    /// have at most [`MAX_TORQUE_SINES`] torque sinusoids (scenario
    /// validation says so); any beyond are ignored.
    pub fn new(kinds: &[&Disturbance], h: f64) -> Self {
        assert_eq!(kinds.len(), R::LANES, "one disturbance a lane");
        let lanes = |f: &dyn Fn(&Disturbance) -> f64| R::from_lanes(|i| f(kinds[i]));
        let most_sines = kinds.iter().map(|d| d.torques.len()).max().unwrap_or(0);
        let mut sines = [None; MAX_TORQUE_SINES];
        for (s, slot) in sines.iter_mut().enumerate().take(most_sines) {
            let sine = |i: usize| kinds[i].torques.get(s);
            let field = |f: &dyn Fn(&super::scenario::TorqueSine) -> f64| {
                R::from_lanes(|i| sine(i).map_or(0.0, f))
            };
            let omega = field(&|t| 2.0 * PI * t.frequency);
            *slot = Some(SineSlot {
                axis: std::array::from_fn(|j| {
                    R::mask_from_lanes(|i| sine(i).is_some_and(|t| t.axis as usize == j))
                }),
                amplitude: field(&|t| t.amplitude),
                phasor: Phasor::new(omega, field(&|t| t.phase), h),
                half_step: (R::splat(0.5) * omega * R::splat(h)).sin_cos(),
            });
        }
        let yaw = kinds.iter().any(|d| d.yaw_step.is_some()).then(|| {
            (
                lanes(&|d| d.yaw_step.map_or(f64::INFINITY, |y| y.time)),
                lanes(&|d| d.yaw_step.map_or(0.0, |y| y.size)),
            )
        });
        let most_gusts = kinds.iter().map(|d| d.gusts.len()).max().unwrap_or(0);
        let gusts = (0..most_gusts)
            .map(|g| {
                let gust = |i: usize| kinds[i].gusts.get(g);
                let field = |absent: f64, f: &dyn Fn(&super::scenario::Gust) -> f64| {
                    R::from_lanes(|i| gust(i).map_or(absent, f))
                };
                GustSlot {
                    axis: std::array::from_fn(|j| {
                        R::mask_from_lanes(|i| gust(i).is_some_and(|x| x.axis as usize == j))
                    }),
                    start: field(f64::INFINITY, &|x| x.start),
                    end: field(f64::INFINITY, &|x| x.start + x.length),
                    scale: field(1.0, &|x| 2.0 * PI / x.length),
                    half: field(0.0, &|x| 0.5 * x.amplitude),
                }
            })
            .collect();
        Self {
            h,
            none: kinds.iter().all(|d| d.is_none()),
            sines,
            yaw,
            gusts,
        }
    }

    /// (force, torque) at the stage times of step `k`, lane by lane (`k`
    /// integral).
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn stages(&mut self, k: R) -> [Load<R>; 3] {
        let zero = R::splat(0.0);
        if self.none {
            return [([zero; 3], [zero; 3]); 3];
        }
        let mut torques = [[zero; 3]; 3];
        for s in self.sines.iter_mut().flatten() {
            let (sa, ca) = s.phasor.at(k);
            let mid = rotate((sa, ca), s.half_step);
            let end = rotate(mid, s.half_step).0;
            for (sum, v) in torques.iter_mut().zip([sa, mid.0, end]) {
                let add = s.amplitude * v;
                for (j, axis) in s.axis.iter().enumerate() {
                    sum[j] = R::select(*axis, sum[j] + add, sum[j]);
                }
            }
        }
        let t = k * R::splat(self.h);
        let times = [t, t + R::splat(0.5 * self.h), t + R::splat(self.h)];
        std::array::from_fn(|i| self.loads(times[i], torques[i]))
    }

    /// `(force, torque)` at time `t`, given the torque sinusoids' sum there.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    fn loads(&self, t: R, mut torque: [R; 3]) -> Load<R> {
        let mut force = [R::splat(0.0); 3];
        for g in &self.gusts {
            let active = t.ge(g.start) & t.le(g.end);
            if !R::any(active) {
                continue;
            }
            let add = g.half * (R::splat(1.0) - (g.scale * (t - g.start)).sin_cos().1);
            for (j, axis) in g.axis.iter().enumerate() {
                force[j] = R::select(active & *axis, force[j] + add, force[j]);
            }
        }
        if let Some((time, size)) = self.yaw {
            torque[2] = R::select(t.ge(time), torque[2] + size, torque[2]);
        }
        (force, torque)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::F64x4;

    fn stages(d: &Disturbance, h: f64) -> DisturbanceStages {
        DisturbanceStages::new(&[d], h)
    }

    #[test]
    fn stage_times_match_direct_evaluation() {
        let d = Disturbance::gusty();
        let h = 1e-3;
        // The last stage of step 4999 is the yaw step's onset, of step 29999 the y gust's.
        for k in [0, 4999, 15700, 29999, 39999] {
            let t = k as f64 * h;
            let staged = stages(&d, h).stages(k as f64);
            for (i, dt) in [0.0, 0.5 * h, h].into_iter().enumerate() {
                let tt = t + dt;
                let direct = (
                    5e-3 * (2.0 * PI * 0.7 * tt).sin(),
                    5e-3 * (2.0 * PI * 0.9 * tt + 1.0).sin(),
                );
                assert!((staged[i].1[0] - direct.0).abs() < 1e-15, "{t} {i}");
                assert!((staged[i].1[1] - direct.1).abs() < 1e-15, "{t} {i}");
                assert_eq!(staged[i].1[2], d.eval(tt).1[2], "{t} {i}");
                assert_eq!(staged[i].0, d.eval(tt).0);
            }
        }
    }

    #[test]
    fn stepping_through_a_flight_matches_fresh_evaluation() {
        let h = 1e-3;
        let d = Disturbance::gusty();
        let mut stepped = stages(&d, h);
        for k in 0..40_000 {
            let fresh = stages(&d, h).stages(k as f64);
            let next = stepped.stages(k as f64);
            for (a, b) in fresh.iter().zip(&next) {
                assert_eq!(a.0, b.0, "forces at step {k}");
                for i in 0..3 {
                    assert!((a.1[i] - b.1[i]).abs() < 1e-15, "torque {i} at step {k}");
                }
            }
        }
    }

    /// Lanes with different numbers of sinusoids and gusts, on different
    /// axes, or none at all: each lane's loads are that flight's alone, to
    /// the bit.
    #[test]
    fn each_lane_carries_its_own_disturbance_exactly() {
        use super::super::scenario::{ForceAxis, Gust, TorqueAxis, TorqueSine, YawStep};
        let h = 1e-3;
        let gusty = Disturbance::gusty();
        let three_sines = Disturbance {
            torques: vec![
                TorqueSine {
                    axis: TorqueAxis::Yaw,
                    amplitude: 1e-3,
                    frequency: 2.5,
                    phase: -0.3,
                },
                TorqueSine {
                    axis: TorqueAxis::Roll,
                    amplitude: -4e-3,
                    frequency: 0.2,
                    phase: 0.0,
                },
                TorqueSine {
                    axis: TorqueAxis::Roll,
                    amplitude: 2e-3,
                    frequency: 1.3,
                    phase: 2.0,
                },
            ],
            yaw_step: Some(YawStep {
                time: 0.4,
                size: -1e-3,
            }),
            gusts: vec![
                Gust {
                    axis: ForceAxis::Z,
                    start: 0.1,
                    length: 0.5,
                    amplitude: -0.2,
                },
                Gust {
                    axis: ForceAxis::Z,
                    start: 0.3,
                    length: 0.2,
                    amplitude: 0.7,
                },
                Gust {
                    axis: ForceAxis::X,
                    start: 1.0,
                    length: 1.0,
                    amplitude: 0.3,
                },
            ],
        };
        let shifted = Disturbance {
            gusts: vec![Gust {
                start: 0.2,
                ..gusty.gusts[0]
            }],
            ..gusty.clone()
        };
        let none = Disturbance::default();
        // Each lane at its own step; some lanes handed to other loads
        // (more slots, fewer, none) from their step 0.
        let handovers = [
            (1200, 1, &three_sines),
            (1500, 3, &none),
            (1900, 0, &shifted),
        ];
        let active = fly_lanes([&three_sines, &none, &shifted, &gusty], &handovers, h);
        assert_eq!(
            active, [true; 2],
            "the gusts and the yaw loads were exercised"
        );
        // A group without loads, given some.
        fly_lanes([&none; 4], &[(300, 2, &gusty), (400, 0, &three_sines)], h);
    }

    /// Flies `kinds` in four lanes for 2500 steps, lane `i` starting at
    /// step `100·i`, with `handovers` of (step, lane, loads), and checks
    /// every lane's bits against its loads alone; says whether the gusts
    /// and the yaw loads were met.
    fn fly_lanes(
        kinds: [&Disturbance; 4],
        handovers: &[(usize, usize, &Disturbance)],
        h: f64,
    ) -> [bool; 2] {
        let mut lanes = DisturbanceStages::<F64x4>::new(&kinds, h);
        let mut alone: Vec<DisturbanceStages> = kinds.iter().map(|d| stages(d, h)).collect();
        let mut k: [usize; 4] = std::array::from_fn(|i| 100 * i);
        let mut active = [false; 2];
        for step in 0..2500 {
            for &(at, lane, d) in handovers {
                if at == step {
                    let fresh = stages(d, h);
                    lanes.put_lane(lane, &fresh);
                    alone[lane] = fresh;
                    k[lane] = 0;
                }
            }
            let wide = lanes.stages(F64x4::new(k.map(|k| k as f64)));
            for (i, one) in alone.iter_mut().enumerate() {
                for (w, o) in wide.iter().zip(one.stages(k[i] as f64)) {
                    let bits = |v: [f64; 3]| v.map(f64::to_bits);
                    let at = k[i];
                    assert_eq!(bits(w.0.map(|v| v.lane(i))), bits(o.0), "forces {i} {at}");
                    assert_eq!(bits(w.1.map(|v| v.lane(i))), bits(o.1), "torques {i} {at}");
                    active[0] |= o.0[2] != 0.0;
                    active[1] |= o.1[2] != 0.0;
                }
            }
            for k in &mut k {
                *k += 1;
            }
        }
        active
    }
}
