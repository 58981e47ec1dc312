//! Many flights at once: queued for the four lanes of an
//! [`F64x4`](crate::lanes::F64x4) where they can fly in lockstep, split
//! across threads by rayon a queue at a time.
//!
//! A flight's result does not depend on its group, its lane or the thread
//! it flew on: the lockstep loop computes, lane by lane, the very bits of
//! the scalar one (`sim::run`'s tests hold it so). Grouping is therefore a
//! matter of speed only.

use std::sync::OnceLock;

use super::run::{RunResult, SimConfig, lockstep_key, simulate, simulate_queue_x4};
use super::sink::NoTrace;

/// The environment variable that overrides the lane width.
pub const LANES_VAR: &str = "QUADTUNE_LANES";

/// How many flights fly in lockstep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lanes {
    /// The scalar loop, one flight at a time.
    One,
    /// Four flights in the lanes of an AVX2 register.
    Four,
}

impl Lanes {
    /// What this build does best: four lanes where it targets AVX2 (the
    /// x86-64-v3 baseline, which `main` checks the CPU for), else one.
    pub fn best() -> Self {
        if cfg!(target_feature = "avx2") {
            Lanes::Four
        } else {
            Lanes::One
        }
    }

    /// `QUADTUNE_LANES` (`1` or `4`), or [`Self::best`] when it is unset.
    /// The message of an unusable value names the variable and what is
    /// valid.
    pub fn from_env() -> Result<Self, String> {
        match std::env::var(LANES_VAR) {
            Err(std::env::VarError::NotPresent) => Ok(Self::best()),
            Ok(v) => Self::parse(&v),
            Err(e) => Err(format!("{LANES_VAR}: {e}; valid: 1 or 4")),
        }
    }

    /// A value of `QUADTUNE_LANES`.
    pub fn parse(value: &str) -> Result<Self, String> {
        match value.trim() {
            "1" => Ok(Lanes::One),
            "4" => Ok(Lanes::Four),
            "8" => Err(format!(
                "{LANES_VAR}: is 8, but this build has no 8-lane (AVX-512) loop; valid: 1 or 4"
            )),
            other => Err(format!("{LANES_VAR}: is {other:?}, must be 1 or 4")),
        }
    }

    /// The width every run of this process uses: [`Self::from_env`], read
    /// once (the command line checks the variable first and reports an
    /// unusable value; here one falls back to [`Self::best`]).
    pub fn current() -> Self {
        static LANES: OnceLock<Lanes> = OnceLock::new();
        *LANES.get_or_init(|| Self::from_env().unwrap_or_else(|_| Self::best()))
    }

    pub fn width(self) -> usize {
        match self {
            Lanes::One => 1,
            Lanes::Four => 4,
        }
    }
}

/// The smallest group worth a four-lane flight: two flights in lockstep
/// cost less than two alone (`cargo bench --bench step -- lanes/gusty/iasmc/two`:
/// 4.61 ms against 6.10 ms on a 2-core AMD EPYC); one costs more (a
/// four-lane flight takes about 1.5 scalar ones).
const MIN_GROUP: usize = 2;

/// Flies every config (each must pass [`SimConfig::validate`]) and returns
/// the results in the configs' order, the same whatever `lanes` and the
/// thread count. Configs that share a [`lockstep_key`] queue for four lanes
/// (a lane whose flight ends takes the next one waiting); the rest, and
/// queues too short to pay, fly alone. Queues run in parallel on rayon's
/// pool.
pub fn simulate_all(cfgs: &[SimConfig], lanes: Lanes) -> Vec<RunResult> {
    use rayon::prelude::*;
    let queues = queues(cfgs, lanes, rayon::current_num_threads());
    let flown: Vec<Vec<(usize, RunResult)>> = queues
        .par_iter()
        .map(|q| {
            if q.len() < MIN_GROUP {
                return q
                    .iter()
                    .map(|&i| (i, simulate(&cfgs[i], NoTrace)))
                    .collect();
            }
            let queue: Vec<&SimConfig> = q.iter().map(|&i| &cfgs[i]).collect();
            q.iter().copied().zip(simulate_queue_x4(&queue)).collect()
        })
        .collect();
    let mut out: Vec<Option<RunResult>> = (0..cfgs.len()).map(|_| None).collect();
    for (i, r) in flown.into_iter().flatten() {
        out[i] = Some(r);
    }
    out.into_iter()
        .map(|r| r.expect("every flight is in one queue"))
        .collect()
}

/// The configs' indices in queues of flights that can share lanes, in order
/// of first appearance: each key's flights in whole lane widths, spread
/// over at most two queues a thread (so that rayon can balance them), and
/// what is left over in a queue of its own; with one lane, one flight a
/// queue. A left-over flight then flies alone, as it costs less there than
/// at the end of a queue if no lane frees up early (1.5 times, see
/// [`MIN_GROUP`]), and a queue of widths costs what its groups would cost
/// apart but refills lanes that free up early.
fn queues(cfgs: &[SimConfig], lanes: Lanes, threads: usize) -> Vec<Vec<usize>> {
    let width = lanes.width();
    if width == 1 {
        return (0..cfgs.len()).map(|i| vec![i]).collect();
    }
    let mut keys: Vec<(usize, Vec<usize>)> = Vec::new();
    for (i, c) in cfgs.iter().enumerate() {
        let key = lockstep_key(c);
        match keys
            .iter_mut()
            .find(|(j, _)| lockstep_key(&cfgs[*j]) == key)
        {
            Some((_, same)) => same.push(i),
            None => keys.push((i, vec![i])),
        }
    }
    let mut out = Vec::new();
    for (_, same) in keys {
        let (widths, left) = (same.len() / width, same.len() % width);
        let parts = widths.min(2 * threads.max(1));
        let mut from = 0;
        for p in 0..parts {
            // The first `widths % parts` queues take one width more.
            let len = width * (widths / parts + usize::from(p < widths % parts));
            out.push(same[from..from + len].to_vec());
            from += len;
        }
        if left > 0 {
            out.push(same[from..].to_vec());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControllerKind;
    use crate::sim::ScenarioName;

    fn cfg(s: ScenarioName, c: ControllerKind, seed: u64) -> SimConfig {
        let mut cfg = SimConfig::new(s, c);
        cfg.duration = 2.0;
        cfg.seed = seed;
        cfg
    }

    #[test]
    fn queues_hold_compatible_flights_split_for_the_threads() {
        use ControllerKind::*;
        use ScenarioName::*;
        // Realistic has rotors, the others ideal actuation: two keys for
        // iasmc, one for smc. Lengths may differ within a queue.
        let mut cfgs = vec![
            cfg(Nominal, Iasmc, 0),
            cfg(Realistic, Iasmc, 1),
            cfg(Gusty, Iasmc, 2),
            cfg(Mass, Iasmc, 3),
            cfg(Nominal, Smc, 4),
            cfg(Nominal, Iasmc, 5),
            cfg(Realistic, Iasmc, 6),
            cfg(Realistic, Iasmc, 7),
            cfg(Nominal, Iasmc, 8),
            cfg(Gusty, Smc, 9),
        ];
        cfgs[3].duration = 1.0;
        let q = queues(&cfgs, Lanes::Four, 1);
        assert_eq!(
            q,
            vec![vec![0, 2, 3, 5], vec![8], vec![1, 6, 7], vec![4, 9]],
            "{q:?}"
        );
        let q = queues(&cfgs, Lanes::One, 1);
        assert!(q.iter().all(|q| q.len() == 1) && q.len() == cfgs.len());
        // Many of one key: whole widths spread over at most two queues a
        // thread, the rest apart.
        for (n, threads, want) in [
            (45, 2, &[12, 12, 12, 8, 1][..]),
            (19, 2, &[4, 4, 4, 4, 3]),
            (13, 1, &[8, 4, 1]),
            (3, 4, &[3]),
        ] {
            let many: Vec<SimConfig> = (0..n).map(|i| cfg(Gusty, Iasmc, i as u64)).collect();
            let q = queues(&many, Lanes::Four, threads);
            let lengths: Vec<usize> = q.iter().map(Vec::len).collect();
            assert_eq!(lengths, want, "{n} flights, {threads} threads");
            assert_eq!(q.concat(), (0..n).collect::<Vec<_>>());
        }
    }

    #[test]
    fn results_come_in_order_and_do_not_depend_on_the_lanes() {
        use ControllerKind::*;
        use ScenarioName::*;
        // Queues of three (iasmc, ideal and with rotors), a pair (smc) and
        // one alone (asmc).
        let cfgs: Vec<SimConfig> = [
            Nominal, Realistic, Gusty, Mass, Realistic, Realistic, Gusty, Nominal, Gusty,
        ]
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            let c = match i {
                3 | 7 => Smc,
                8 => Asmc,
                _ => Iasmc,
            };
            cfg(s, c, i as u64)
        })
        .collect();
        let q = queues(&cfgs, Lanes::Four, 1);
        assert_eq!(q, vec![vec![0, 2, 6], vec![1, 4, 5], vec![3, 7], vec![8]]);
        let one = simulate_all(&cfgs, Lanes::One);
        let four = simulate_all(&cfgs, Lanes::Four);
        for (i, (a, b)) in one.iter().zip(&four).enumerate() {
            assert_eq!(a, b, "flight {i}");
            assert_eq!(a.seed, i as u64);
            assert_eq!(a, &simulate(&cfgs[i], NoTrace));
        }
    }

    #[test]
    fn an_unusable_lane_count_is_refused_with_the_variable_named() {
        assert_eq!(Lanes::parse("1"), Ok(Lanes::One));
        assert_eq!(Lanes::parse(" 4 "), Ok(Lanes::Four));
        for bad in ["0", "2", "four", "", "-4"] {
            let e = Lanes::parse(bad).unwrap_err();
            assert!(
                e.starts_with("QUADTUNE_LANES: is") && e.contains("1 or 4"),
                "{e}"
            );
        }
        assert!(Lanes::parse("8").unwrap_err().contains("AVX-512"));
    }
}
