//! Many flights at once: grouped four by four into the lanes of an
//! [`F64x4`](crate::lanes::F64x4) where they can fly in lockstep, split
//! across threads by rayon a group at a time.
//!
//! A flight's result does not depend on its group, its lane or the thread
//! it flew on: the lockstep loop computes, lane by lane, the very bits of
//! the scalar one (`sim::run`'s tests hold it so). Grouping is therefore a
//! matter of speed only.

use std::sync::OnceLock;

use super::run::{RunResult, SimConfig, lockstep_key, simulate, simulate_x4};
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
/// thread count. Configs that share a [`lockstep_key`] fly four at a time;
/// the rest, and groups too small to pay, fly alone. Groups run in
/// parallel on rayon's pool.
pub fn simulate_all(cfgs: &[SimConfig], lanes: Lanes) -> Vec<RunResult> {
    use rayon::prelude::*;
    let groups = groups(cfgs, lanes);
    let flown: Vec<Vec<(usize, RunResult)>> = groups
        .par_iter()
        .map(|g| match g.as_slice() {
            &[a, b, c, d] => {
                let r = simulate_x4([&cfgs[a], &cfgs[b], &cfgs[c], &cfgs[d]]);
                [a, b, c, d].into_iter().zip(r).collect()
            }
            // Three or two: the spare lanes fly the first flights again, unread.
            &[a, b, c] => {
                let [ra, rb, rc, _] = simulate_x4([&cfgs[a], &cfgs[b], &cfgs[c], &cfgs[a]]);
                vec![(a, ra), (b, rb), (c, rc)]
            }
            &[a, b] => {
                let [ra, rb, _, _] = simulate_x4([&cfgs[a], &cfgs[b], &cfgs[a], &cfgs[b]]);
                vec![(a, ra), (b, rb)]
            }
            one => one
                .iter()
                .map(|&i| (i, simulate(&cfgs[i], NoTrace)))
                .collect(),
        })
        .collect();
    let mut out: Vec<Option<RunResult>> = (0..cfgs.len()).map(|_| None).collect();
    for (i, r) in flown.into_iter().flatten() {
        out[i] = Some(r);
    }
    out.into_iter()
        .map(|r| r.expect("every flight is in one group"))
        .collect()
}

/// The configs' indices in groups: up to four that can fly in lockstep,
/// in order of first appearance; with one lane, or for a group smaller
/// than [`MIN_GROUP`], one flight a group.
fn groups(cfgs: &[SimConfig], lanes: Lanes) -> Vec<Vec<usize>> {
    let width = lanes.width();
    let mut open: Vec<(usize, Vec<usize>)> = Vec::new();
    let mut done = Vec::new();
    for (i, c) in cfgs.iter().enumerate() {
        let key = lockstep_key(c);
        match open
            .iter()
            .position(|&(j, _)| lockstep_key(&cfgs[j]) == key)
        {
            Some(p) => {
                open[p].1.push(i);
                if open[p].1.len() == width {
                    done.push(open.remove(p).1);
                }
            }
            None if width == 1 => done.push(vec![i]),
            None => open.push((i, vec![i])),
        }
    }
    for (_, g) in open {
        if g.len() >= MIN_GROUP {
            done.push(g);
        } else {
            done.extend(g.into_iter().map(|i| vec![i]));
        }
    }
    done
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
    fn groups_hold_compatible_flights_and_small_ones_fly_alone() {
        use ControllerKind::*;
        use ScenarioName::*;
        // Realistic has rotors, the others ideal actuation: two keys for
        // iasmc, one for smc.
        let cfgs = [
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
        let g = groups(&cfgs, Lanes::Four);
        assert_eq!(
            g,
            vec![vec![0, 2, 3, 5], vec![1, 6, 7], vec![4, 9], vec![8]],
            "{g:?}"
        );
        let g = groups(&cfgs, Lanes::One);
        assert!(g.iter().all(|g| g.len() == 1) && g.len() == cfgs.len());
    }

    #[test]
    fn results_come_in_order_and_do_not_depend_on_the_lanes() {
        use ControllerKind::*;
        use ScenarioName::*;
        // Groups of three (iasmc, ideal and with rotors), a pair (smc) and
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
        let g = groups(&cfgs, Lanes::Four);
        assert_eq!(g, vec![vec![0, 2, 6], vec![1, 4, 5], vec![3, 7], vec![8]]);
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
