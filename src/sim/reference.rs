//! Position and yaw references with analytic derivatives.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::phasor::Phasor;
use crate::lanes::{Lanewise, MAX_LANES, Real};

/// The reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefSample {
    pub pos: [f64; 3],
    pub vel: [f64; 3],
    pub acc: [f64; 3],
    pub psi: f64,
    pub psi_dot: f64,
    pub psi_ddot: f64,
}

/// One point of a step sequence: from `time` on, hold `position` and `psi`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepPoint {
    pub time: f64,
    pub position: [f64; 3],
    #[serde(default)]
    pub psi: f64,
}

/// What the vehicle is asked to fly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Reference {
    /// The 3-D figure-eight of docs/model.md §3 (the default).
    FigureEight {
        amplitude: f64,
        omega: f64,
        z0: f64,
        height: f64,
        psi_amplitude: f64,
    },
    /// Hold a fixed point and heading.
    Hover { position: [f64; 3], psi: f64 },
    /// A sequence of set points, each held until the next (the first also
    /// before its time); the derivatives are zero.
    Steps { steps: Vec<StepPoint> },
}

impl Default for Reference {
    fn default() -> Self {
        Reference::FigureEight {
            amplitude: 2.0,
            omega: 2.0 * PI / 20.0,
            z0: 1.0,
            height: 0.5,
            psi_amplitude: 0.3,
        }
    }
}

impl Reference {
    #[inline]
    pub fn eval(&self, t: f64) -> RefSample {
        match self {
            Reference::FigureEight { omega, .. } => self.sample(libm::sincos(omega * t)),
            Reference::Hover { .. } => self.sample((0.0, 1.0)),
            Reference::Steps { steps } => {
                let p = steps
                    .iter()
                    .rev()
                    .find(|p| p.time <= t)
                    .unwrap_or(&steps[0]);
                RefSample {
                    pos: p.position,
                    psi: p.psi,
                    ..Default::default()
                }
            }
        }
    }

    /// Checks the parameters; the error names the field below `reference`
    /// (such as `.steps[1].time`) and says what is valid.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let finite = |field: &str, v: f64, bound: f64| {
            if v.is_finite() && v.abs() <= bound {
                Ok(())
            } else {
                Err((
                    field.to_string(),
                    format!("is {v}, must be in [-{bound}, {bound}]"),
                ))
            }
        };
        match self {
            Reference::FigureEight {
                amplitude,
                omega,
                z0,
                height,
                psi_amplitude,
            } => {
                finite(".amplitude", *amplitude, 100.0)?;
                if !(omega.is_finite() && (0.0..=10.0).contains(omega)) {
                    return Err((
                        ".omega".into(),
                        format!("is {omega}, must be an angular frequency in [0, 10] rad/s"),
                    ));
                }
                finite(".z0", *z0, 100.0)?;
                finite(".height", *height, 100.0)?;
                finite(".psi_amplitude", *psi_amplitude, 3.0)
            }
            Reference::Hover { position, psi } => {
                for (i, v) in position.iter().enumerate() {
                    finite(&format!(".position[{i}]"), *v, 1e3)?;
                }
                finite(".psi", *psi, 3.0)
            }
            Reference::Steps { steps } => {
                if steps.is_empty() || steps.len() > 64 {
                    return Err((".steps".into(), "must list 1 to 64 set points".into()));
                }
                for (i, p) in steps.iter().enumerate() {
                    if !(p.time.is_finite() && p.time >= 0.0) {
                        return Err((
                            format!(".steps[{i}].time"),
                            format!("is {}, must be a time >= 0 s", p.time),
                        ));
                    }
                    if i > 0 && p.time <= steps[i - 1].time {
                        return Err((
                            format!(".steps[{i}].time"),
                            format!(
                                "is {} s, set points must be in increasing time order (after {} s)",
                                p.time,
                                steps[i - 1].time
                            ),
                        ));
                    }
                    for (j, v) in p.position.iter().enumerate() {
                        finite(&format!(".steps[{i}].position[{j}]"), *v, 1e3)?;
                    }
                    finite(&format!(".steps[{i}].psi"), p.psi, 3.0)?;
                }
                Ok(())
            }
        }
    }

    /// The sample whose figure-eight phase ωt has these `(sin, cos)`.
    #[inline]
    fn sample(&self, (s1, c1): (f64, f64)) -> RefSample {
        match *self {
            Reference::FigureEight {
                amplitude: a,
                omega: w,
                z0,
                height: h,
                psi_amplitude: pa,
            } => {
                // Double-angle identities: exact to rounding, and one
                // sin_cos fewer per step.
                let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
                let w2 = w * w;
                RefSample {
                    pos: [a * s1, 0.5 * a * s2, z0 + h * s1],
                    vel: [a * w * c1, a * w * c2, h * w * c1],
                    acc: [-a * w2 * s1, -2.0 * a * w2 * s2, -h * w2 * s1],
                    psi: pa * s1,
                    psi_dot: pa * w * c1,
                    psi_ddot: -pa * w2 * s1,
                }
            }
            Reference::Hover { position, psi } => RefSample {
                pos: position,
                psi,
                ..Default::default()
            },
            Reference::Steps { .. } => self.eval(0.0),
        }
    }
}

/// What the loop reads of the reference at one step, for the flights in
/// the lanes of `R`.
#[derive(Debug, Clone, Copy)]
pub struct Sample<R> {
    pub pos: [R; 3],
    pub vel: [R; 3],
    pub psi: R,
    pub psi_dot: R,
    pub psi_ddot: R,
}

impl<R: Real> Sample<R> {
    /// Lane `i` is `each[i]`.
    pub fn gather(each: &[RefSample]) -> Self {
        let lane = |f: &dyn Fn(&RefSample) -> f64| R::from_lanes(|i| f(&each[i]));
        Self {
            pos: std::array::from_fn(|j| lane(&|r| r.pos[j])),
            vel: std::array::from_fn(|j| lane(&|r| r.vel[j])),
            psi: lane(&|r| r.psi),
            psi_dot: lane(&|r| r.psi_dot),
            psi_ddot: lane(&|r| r.psi_ddot),
        }
    }
}

/// Every reference as one form, lane by lane: position `offset +
/// (a·s₁, a/2·s₂, h·s₁)` and heading `ψ₀ + ψ_a·s₁`, with `(s₁, c₁)` the
/// figure-eight's phase and `(s₂, c₂)` its double. A hover or the current
/// set point of a step sequence is the offset alone (amplitudes zero); a
/// figure-eight has no x, y or ψ offset. Adding the zero terms is exact, so
/// each lane computes the bits [`Reference::eval`]'s formulas give.
#[derive(Debug, Clone, Copy)]
struct Form<R> {
    offset: [R; 3],
    psi0: R,
    /// a, a/2, h.
    amplitude: [R; 3],
    psi_amplitude: R,
    /// a·ω, a·ω, h·ω.
    rate: [R; 3],
    /// ψ_a·ω and −ψ_a·ω².
    psi_rate: R,
    psi_accel: R,
}

/// The form's coefficients of one reference at time `t`.
fn form(r: &Reference, t: f64) -> [f64; 12] {
    match *r {
        Reference::FigureEight {
            amplitude: a,
            omega: w,
            z0,
            height: h,
            psi_amplitude: pa,
        } => [
            0.0,
            0.0,
            z0,
            0.0,
            a,
            0.5 * a,
            h,
            pa,
            a * w,
            h * w,
            pa * w,
            -pa * (w * w),
        ],
        Reference::Hover { .. } | Reference::Steps { .. } => {
            let p = r.eval(t);
            let [x, y, z] = p.pos;
            [x, y, z, p.psi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        }
    }
}

/// The first set point after `t`, if the reference has one.
fn next_switch(r: &Reference, t: f64) -> f64 {
    match r {
        Reference::Steps { steps } => steps
            .iter()
            .map(|p| p.time)
            .find(|&time| time > t)
            .unwrap_or(f64::INFINITY),
        Reference::FigureEight { .. } | Reference::Hover { .. } => f64::INFINITY,
    }
}

/// The references of the flights in the lanes of `R` (one with `f64`),
/// sampled at the control steps `t_k = k·dt` of one run: the figure-eight's
/// phase stepped by a [`Phasor`] rather than evaluated afresh each step, a
/// step sequence's set point changed when its time comes.
#[derive(Debug, Clone)]
pub struct ReferenceSteps<'a, R: Real = f64> {
    /// Each lane's reference (read again only by step sequences, whose set
    /// points change).
    refs: [Option<&'a Reference>; MAX_LANES],
    phase: Phasor<R>,
    dt: f64,
    form: Form<R>,
    /// When each lane's set point next changes (+∞: never).
    switch: R,
}

crate::lanes::lanewise!(Form {
    offset,
    psi0,
    amplitude,
    psi_amplitude,
    rate,
    psi_rate,
    psi_accel
});

impl<'a, R: Real> Lanewise for ReferenceSteps<'a, R> {
    type One = ReferenceSteps<'a, f64>;
    fn put_lane(&mut self, i: usize, one: &Self::One) {
        self.refs[i] = one.refs[0];
        self.phase.put_lane(i, &one.phase);
        self.form.put_lane(i, &one.form);
        self.switch.put_lane(i, &one.switch);
    }
}

impl<'a, R: Real> ReferenceSteps<'a, R> {
    /// Lane `i` flies `references[i]` (`references.len()` = `R::LANES`).
    pub fn new(references: &[&'a Reference], dt: f64) -> Self {
        assert_eq!(references.len(), R::LANES, "one reference a lane");
        assert!(R::LANES <= MAX_LANES);
        let omega = R::from_lanes(|i| match references[i] {
            Reference::FigureEight { omega, .. } => *omega,
            Reference::Hover { .. } | Reference::Steps { .. } => 0.0,
        });
        let mut refs = [None; MAX_LANES];
        for (slot, r) in refs.iter_mut().zip(references) {
            *slot = Some(*r);
        }
        let (form, switch) = Self::form_at(&refs, R::splat(0.0));
        Self {
            refs,
            phase: Phasor::new(omega, R::splat(0.0), dt),
            dt,
            form,
            switch,
        }
    }

    /// The form of every lane at its time `t`, and the time of its next
    /// switch after it.
    #[cold]
    fn form_at(refs: &[Option<&Reference>; MAX_LANES], t: R) -> (Form<R>, R) {
        let r = |i: usize| refs[i].expect("a reference in every lane");
        let c = |j: usize| R::from_lanes(|i| form(r(i), t.lane(i))[j]);
        let form = Form {
            offset: [c(0), c(1), c(2)],
            psi0: c(3),
            amplitude: [c(4), c(5), c(6)],
            psi_amplitude: c(7),
            rate: [c(8), c(8), c(9)],
            psi_rate: c(10),
            psi_accel: c(11),
        };
        let switch = R::from_lanes(|i| next_switch(r(i), t.lane(i)));
        (form, switch)
    }

    /// The reference at step `k`, lane by lane (`k` integral).
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn at(&mut self, k: R) -> Sample<R> {
        let t = k * R::splat(self.dt);
        if R::any(t.ge(self.switch)) {
            (self.form, self.switch) = Self::form_at(&self.refs, t);
        }
        let (s1, c1) = self.phase.at(k);
        // Double-angle identities: exact to rounding, and one sin_cos
        // fewer per step.
        let (s2, c2) = (R::splat(2.0) * s1 * c1, c1 * c1 - s1 * s1);
        let f = &self.form;
        let [a, half_a, h] = f.amplitude;
        Sample {
            pos: [
                f.offset[0] + a * s1,
                f.offset[1] + half_a * s2,
                f.offset[2] + h * s1,
            ],
            vel: [f.rate[0] * c1, f.rate[1] * c2, f.rate[2] * c1],
            psi: f.psi0 + f.psi_amplitude * s1,
            psi_dot: f.psi_rate * c1,
            psi_ddot: f.psi_accel * s1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences() {
        let r = Reference::default();
        let h = 1e-5;
        for &t in &[0.0, 3.7, 12.1, 33.0] {
            let (a, b, c) = (r.eval(t - h), r.eval(t), r.eval(t + h));
            for i in 0..3 {
                assert!(((c.pos[i] - a.pos[i]) / (2.0 * h) - b.vel[i]).abs() < 1e-7);
                assert!(((c.vel[i] - a.vel[i]) / (2.0 * h) - b.acc[i]).abs() < 1e-7);
            }
            assert!(((c.psi - a.psi) / (2.0 * h) - b.psi_dot).abs() < 1e-7);
            assert!(((c.psi_dot - a.psi_dot) / (2.0 * h) - b.psi_ddot).abs() < 1e-7);
        }
    }

    fn steps() -> Reference {
        let point = |time: f64, x: f64, psi: f64| StepPoint {
            time,
            position: [x, -x, 1.0 + x],
            psi,
        };
        Reference::Steps {
            steps: vec![
                point(0.5, 1.0, 0.1),
                point(1.25, -2.0, 0.0),
                point(3.0, 0.5, -0.2),
            ],
        }
    }

    #[test]
    fn stepped_samples_match_direct_evaluation() {
        let dt = 1e-3;
        for r in [
            Reference::default(),
            Reference::Hover {
                position: [1.0, -2.0, 3.0],
                psi: 0.4,
            },
            steps(),
        ] {
            let mut stepped = ReferenceSteps::new(&[&r], dt);
            for k in 0..45_000 {
                let (a, b) = (stepped.at(k as f64), r.eval(k as f64 * dt));
                let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
                assert!(
                    (0..3).all(|i| close(a.pos[i], b.pos[i]) && close(a.vel[i], b.vel[i]))
                        && close(a.psi, b.psi)
                        && close(a.psi_dot, b.psi_dot)
                        && close(a.psi_ddot, b.psi_ddot),
                    "step {k}: {a:?} vs {b:?}"
                );
            }
        }
    }

    /// Four different references in lanes: each lane is that reference
    /// stepped alone, to the bit.
    #[test]
    fn each_lane_steps_its_own_reference_exactly() {
        let dt = 1e-3;
        let faster = Reference::FigureEight {
            amplitude: 1.5,
            omega: 0.9,
            z0: 2.0,
            height: -0.5,
            psi_amplitude: 0.1,
        };
        let hover = Reference::Hover {
            position: [0.5, 0.25, 2.0],
            psi: -0.3,
        };
        let (eight, steps) = (Reference::default(), steps());
        let refs = [&steps, &eight, &hover, &faster];
        let mut lanes = ReferenceSteps::<crate::lanes::F64x4>::new(&refs, dt);
        let mut alone: Vec<ReferenceSteps> =
            refs.iter().map(|r| ReferenceSteps::new(&[r], dt)).collect();
        // Each lane at its own step; lane 0 handed to another reference
        // half-way, from its step 0.
        let mut k = [0usize, 700, 1024, 3];
        for step in 0..5000 {
            if step == 2500 {
                let other = ReferenceSteps::new(&[&faster], dt);
                lanes.put_lane(0, &other);
                alone[0] = other;
                k[0] = 0;
            }
            let wide = lanes.at(crate::lanes::F64x4::new(k.map(|k| k as f64)));
            for (i, one) in alone.iter_mut().enumerate() {
                let o = one.at(k[i] as f64);
                let lane = |v: crate::lanes::F64x4| v.lane(i).to_bits();
                let all = |w: &Sample<crate::lanes::F64x4>| {
                    [w.pos, w.vel]
                        .concat()
                        .into_iter()
                        .chain([w.psi, w.psi_dot, w.psi_ddot])
                        .map(lane)
                        .collect::<Vec<_>>()
                };
                let one: Vec<u64> = [o.pos, o.vel]
                    .concat()
                    .into_iter()
                    .chain([o.psi, o.psi_dot, o.psi_ddot])
                    .map(f64::to_bits)
                    .collect();
                assert_eq!(all(&wide), one, "lane {i}, step {}", k[i]);
            }
            for k in &mut k {
                *k += 1;
            }
        }
    }

    #[test]
    fn figure_eight_starts_as_the_spec_says() {
        let w = 2.0 * PI / 20.0;
        let s = Reference::default().eval(0.0);
        assert_eq!(s.pos, [0.0, 0.0, 1.0]);
        assert_eq!(s.vel, [2.0 * w, 2.0 * w, 0.5 * w]);
        assert_eq!(s.acc, [0.0, 0.0, 0.0]);
        assert_eq!((s.psi, s.psi_dot), (0.0, 0.3 * w));
    }
}
