//! Seeded first-order Gauss–Markov measurement errors.
//!
//! The generator is ChaCha8 (`rand_chacha`), seeded from the run's seed with
//! `seed_from_u64`: portable and stable across platforms and rand releases,
//! unlike `StdRng`. Draws are standard normals (`rand_distr`, ziggurat), one
//! per component per step, in state order.
//!
//! The errors depend on the scenario's noise, `dt` and the seed alone, not
//! on the flight: a [`RecordedNoise`] computes a flight's once, and every
//! flight of that scenario and seed reads the same bits from it (a tuning
//! run flies its objective's flights once per candidate).

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::scenario::Noise;

/// The current error on each of the 12 rigid-body components.
#[derive(Debug, Clone)]
pub struct GaussMarkov {
    rng: ChaCha8Rng,
    sigma: [f64; 12],
    /// `a = exp(−dt/τ)` and `σ·sqrt(1 − a²)`.
    a: f64,
    drive: [f64; 12],
    pub value: [f64; 12],
}

impl GaussMarkov {
    /// Starts in the stationary distribution, `n_0 ~ N(0, σ²)`.
    pub fn new(spec: &Noise, dt: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sigma = spec.sigma();
        let a = (-dt / spec.tau).exp();
        let k = (1.0 - a * a).sqrt();
        let value = std::array::from_fn(|i| {
            let w: f64 = StandardNormal.sample(&mut rng);
            sigma[i] * w
        });
        Self {
            rng,
            sigma,
            a,
            drive: sigma.map(|s| s * k),
            value,
        }
    }

    /// `n ← a·n + σ·sqrt(1 − a²)·w`.
    #[inline]
    pub fn advance(&mut self) {
        for i in 0..12 {
            let w: f64 = StandardNormal.sample(&mut self.rng);
            self.value[i] = self.a * self.value[i] + self.drive[i] * w;
        }
    }

    pub fn sigma(&self) -> &[f64; 12] {
        &self.sigma
    }
}

/// The errors of `steps` control steps of one noise process, recorded:
/// entry `k` is [`GaussMarkov::value`] at step `k`.
#[derive(Clone)]
pub struct RecordedNoise {
    spec: Noise,
    dt: f64,
    seed: u64,
    values: Arc<[[f64; 12]]>,
}

impl RecordedNoise {
    /// Bytes a recording of `steps` steps holds.
    pub const fn bytes(steps: usize) -> usize {
        steps * std::mem::size_of::<[f64; 12]>()
    }

    pub fn record(spec: &Noise, dt: f64, seed: u64, steps: usize) -> Self {
        let mut live = GaussMarkov::new(spec, dt, seed);
        let values = (0..steps)
            .map(|_| {
                let v = live.value;
                live.advance();
                v
            })
            .collect();
        Self {
            spec: *spec,
            dt,
            seed,
            values,
        }
    }

    /// Is this the recording of that process, for at least `steps` steps?
    pub fn fits(&self, spec: &Noise, dt: f64, seed: u64, steps: usize) -> bool {
        self.spec == *spec
            && self.dt.to_bits() == dt.to_bits()
            && self.seed == seed
            && self.values.len() >= steps
    }

    pub fn values(&self) -> &[[f64; 12]] {
        &self.values
    }
}

/// Two recordings are equal when they record the same process (their
/// values then are equal too, to the bit).
impl PartialEq for RecordedNoise {
    fn eq(&self, other: &Self) -> bool {
        self.fits(&other.spec, other.dt, other.seed, other.values.len())
            && self.values.len() == other.values.len()
    }
}

impl std::fmt::Debug for RecordedNoise {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordedNoise")
            .field("spec", &self.spec)
            .field("dt", &self.dt)
            .field("seed", &self.seed)
            .field("steps", &self.values.len())
            .finish()
    }
}

/// Where a flight's measurement errors come from, step by step.
// One per lane, on the loop's stack: boxing the generator would cost an
// allocation a run to save a few hundred bytes of stack.
#[allow(clippy::large_enum_variant)]
pub(crate) enum NoiseSource<'a> {
    /// A scenario without noise.
    Exact,
    Live(GaussMarkov),
    Replay(&'a [[f64; 12]]),
}

impl<'a> NoiseSource<'a> {
    /// The errors of `noise` with this `dt` and `seed`, read from
    /// `recorded` if it is their recording for `steps` steps.
    pub(crate) fn new(
        noise: Option<&Noise>,
        dt: f64,
        seed: u64,
        steps: usize,
        recorded: Option<&'a RecordedNoise>,
    ) -> Self {
        match (noise, recorded) {
            (None, _) => Self::Exact,
            (Some(spec), Some(r)) if r.fits(spec, dt, seed, steps) => Self::Replay(r.values()),
            (Some(spec), _) => Self::Live(GaussMarkov::new(spec, dt, seed)),
        }
    }

    /// The errors at step `k`; `k` counts up by one a step from 0, and
    /// [`Self::advance`] follows each step.
    #[inline]
    pub(crate) fn at(&self, k: usize) -> &[f64; 12] {
        match self {
            Self::Exact => &[0.0; 12],
            Self::Live(live) => &live.value,
            Self::Replay(values) => &values[k],
        }
    }

    #[inline]
    pub(crate) fn advance(&mut self) {
        if let Self::Live(live) = self {
            live.advance();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_other_seed_other() {
        let spec = Noise::paper();
        let mut a = GaussMarkov::new(&spec, 1e-3, 7);
        let mut b = GaussMarkov::new(&spec, 1e-3, 7);
        let mut c = GaussMarkov::new(&spec, 1e-3, 8);
        for _ in 0..100 {
            a.advance();
            b.advance();
            c.advance();
        }
        assert_eq!(a.value, b.value);
        assert_ne!(a.value, c.value);
    }

    #[test]
    fn stationary_std_and_correlation_time() {
        let spec = Noise::paper();
        let dt = 1e-3;
        let mut n = GaussMarkov::new(&spec, dt, 42);
        let steps = 400_000;
        let lag = 50; // τ/dt
        let mut hist = Vec::with_capacity(steps);
        for _ in 0..steps {
            hist.push(n.value[0]);
            n.advance();
        }
        let var = hist.iter().map(|v| v * v).sum::<f64>() / steps as f64;
        let sigma = spec.sigma()[0];
        assert!(
            (var.sqrt() / sigma - 1.0).abs() < 0.05,
            "std {}",
            var.sqrt()
        );
        let cov = hist.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (steps - lag) as f64;
        // Autocorrelation at one correlation time is e^-1.
        assert!(
            (cov / var - (-1.0f64).exp()).abs() < 0.08,
            "rho {}",
            cov / var
        );
    }

    #[test]
    fn a_recording_replays_the_live_errors_and_only_its_own() {
        let spec = Noise::paper();
        let (dt, seed, steps) = (1e-3, 11, 3000);
        let recorded = RecordedNoise::record(&spec, dt, seed, steps);
        let mut live = NoiseSource::new(Some(&spec), dt, seed, steps, None);
        let replay = NoiseSource::new(Some(&spec), dt, seed, steps, Some(&recorded));
        assert!(matches!(replay, NoiseSource::Replay(_)));
        for k in 0..steps {
            assert_eq!(
                live.at(k).map(f64::to_bits),
                replay.at(k).map(f64::to_bits),
                "step {k}"
            );
            live.advance();
        }
        // Another seed, dt, spec or a longer flight flies live.
        let other = Noise { tau: 0.1, ..spec };
        for source in [
            NoiseSource::new(Some(&spec), dt, seed + 1, steps, Some(&recorded)),
            NoiseSource::new(Some(&spec), 2e-3, seed, steps, Some(&recorded)),
            NoiseSource::new(Some(&other), dt, seed, steps, Some(&recorded)),
            NoiseSource::new(Some(&spec), dt, seed, steps + 1, Some(&recorded)),
        ] {
            assert!(matches!(source, NoiseSource::Live(_)));
        }
        assert!(matches!(
            NoiseSource::new(None, dt, seed, steps, Some(&recorded)),
            NoiseSource::Exact
        ));
    }
}
