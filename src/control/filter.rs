//! The critically damped second-order command filter of docs/model.md §5,
//! which gives the inner loop smooth φ_d, θ_d and their first two
//! derivatives.

use crate::lanes::Real;

/// `c̈ = ω_f²(r − c) − 2ω_f ċ`, integrated by semi-implicit Euler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandFilter<R = f64> {
    omega_f: R,
    c: R,
    c_dot: R,
    /// Every lane has had its first input.
    started: bool,
    /// 1 in the lanes still waiting for their first input, else 0.
    unstarted: R,
}

impl<R: Real> crate::lanes::Lanewise for CommandFilter<R> {
    type One = CommandFilter;
    /// Lane `i` starts afresh at its next input.
    fn put_lane(&mut self, i: usize, one: &CommandFilter) {
        self.omega_f.put_lane(i, &one.omega_f);
        self.unstarted.put_lane(i, &1.0);
        self.started = false;
    }
}

/// The filter's output at a step: the command and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Filtered<R = f64> {
    pub value: R,
    pub rate: R,
    pub accel: R,
}

impl<R: Real> CommandFilter<R> {
    pub fn new(omega_f: R) -> Self {
        Self {
            omega_f,
            c: R::splat(0.0),
            c_dot: R::splat(0.0),
            started: false,
            unstarted: R::splat(1.0),
        }
    }

    /// Output for input `r` at this step, before the update. The first call
    /// starts the filter at rest on its input: `c(0) = r(0)`, `ċ(0) = 0`.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn output(&mut self, r: R) -> Filtered<R> {
        if !self.started {
            let zero = R::splat(0.0);
            let waiting = self.unstarted.gt(zero);
            self.c = R::select(waiting, r, self.c);
            self.c_dot = R::select(waiting, zero, self.c_dot);
            self.unstarted = zero;
            self.started = true;
        }
        let w = self.omega_f;
        Filtered {
            value: self.c,
            rate: self.c_dot,
            accel: w * w * (r - self.c) - R::splat(2.0) * w * self.c_dot,
        }
    }

    /// Semi-implicit Euler: the position update uses the new rate.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn advance(&mut self, out: &Filtered<R>, dt: R) {
        self.c_dot += dt * out.accel;
        self.c += dt * self.c_dot;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_at_rest_on_its_input_and_converges_without_overshoot() {
        let mut f = CommandFilter::new(20.0);
        let first = f.output(0.3);
        assert_eq!((first.value, first.rate, first.accel), (0.3, 0.0, 0.0));
        f.advance(&first, 1e-3);
        let mut max = f64::MIN;
        for _ in 0..2000 {
            let o = f.output(0.5);
            max = max.max(o.value);
            f.advance(&o, 1e-3);
        }
        let o = f.output(0.5);
        assert!((o.value - 0.5).abs() < 1e-6, "{o:?}");
        assert!(max <= 0.5 + 1e-9, "overshoot to {max}");
    }

    #[test]
    fn semi_implicit_update_uses_the_new_rate() {
        let mut f = CommandFilter::new(10.0);
        let o = f.output(0.0);
        f.advance(&o, 0.1);
        let o = f.output(1.0);
        assert_eq!(o.accel, 100.0);
        f.advance(&o, 0.1);
        let o = f.output(1.0);
        // ċ = 0 + 0.1·100 = 10, then c = 0 + 0.1·10 = 1.
        assert!(
            (o.rate - 10.0).abs() < 1e-12 && (o.value - 1.0).abs() < 1e-12,
            "{o:?}"
        );
    }
}
