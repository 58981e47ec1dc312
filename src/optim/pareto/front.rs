//! Pareto bookkeeping: constraint domination, non-dominated sorting,
//! crowding distance and the exact hypervolume (pymoo's "indicator" role).
//!
//! Every function is a pure function of its input, ties are broken by the
//! index of the point, and nothing here allocates per comparison: the
//! optimisers call these once per generation, and their cost is measured
//! by `cargo bench --bench tuning -- pareto`.

use super::Costs;

/// Does `a` Pareto-dominate `b` (no worse in every objective, better in one)?
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    let mut better = false;
    for (x, y) in a.iter().zip(b) {
        if x > y {
            return false;
        }
        if x < y {
            better = true;
        }
    }
    better
}

/// Deb's constraint domination: a feasible point (violation 0) beats an
/// infeasible one; of two infeasible points the smaller violation wins; two
/// feasible points compare by Pareto domination.
pub fn constrained_dominates(a: &Costs, b: &Costs) -> bool {
    match (a.feasible(), b.feasible()) {
        (true, false) => true,
        (false, true) => false,
        (false, false) => a.violation < b.violation,
        (true, true) => dominates(&a.values, &b.values),
    }
}

/// Fast non-dominated sorting (Deb et al. 2002) under constraint domination:
/// the fronts, best first, each a list of indices into `points` in
/// increasing order.
pub fn non_dominated_sort(points: &[Costs]) -> Vec<Vec<usize>> {
    let n = points.len();
    let mut dominated_by = vec![0usize; n];
    let mut dominates_list: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in 0..n {
        for j in i + 1..n {
            if constrained_dominates(&points[i], &points[j]) {
                dominates_list[i].push(j);
                dominated_by[j] += 1;
            } else if constrained_dominates(&points[j], &points[i]) {
                dominates_list[j].push(i);
                dominated_by[i] += 1;
            }
        }
    }
    let mut fronts = Vec::new();
    let mut current: Vec<usize> = (0..n).filter(|&i| dominated_by[i] == 0).collect();
    while !current.is_empty() {
        let mut next = Vec::new();
        for &i in &current {
            for &j in &dominates_list[i] {
                dominated_by[j] -= 1;
                if dominated_by[j] == 0 {
                    next.push(j);
                }
            }
        }
        next.sort_unstable();
        fronts.push(std::mem::replace(&mut current, next));
    }
    fronts
}

/// How distances between objective values are measured when a front is
/// thinned out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Spacing {
    /// Differences of the values (NSGA-II as published).
    #[default]
    Linear,
    /// Differences of their logarithms, for magnitudes that span decades
    /// (an ISE from 1e-4 to 1): the points spread evenly on a log-log plot,
    /// and the low end of such an objective is not squeezed into a sliver
    /// of its range. An objective with a value `<= 0` on the front falls
    /// back to linear.
    Log,
}

/// Crowding distance of each member of one front (`front` indexes
/// `points`), in the order of `front`: the sum over objectives of the gap
/// between a point's neighbours, over that objective's range, both measured
/// as `spacing` says; the two ends of each objective get `∞`. An objective
/// whose values are all equal adds nothing.
pub fn crowding_distance(points: &[Costs], front: &[usize], spacing: Spacing) -> Vec<f64> {
    let m = front.len();
    let mut distance = vec![0.0; m];
    if m == 0 {
        return distance;
    }
    let objectives = points[front[0]].values.len();
    let mut order: Vec<usize> = (0..m).collect();
    for k in 0..objectives {
        let log = spacing == Spacing::Log && front.iter().all(|&i| points[i].values[k] > 0.0);
        let value = |i: usize| {
            let v = points[front[i]].values[k];
            if log { v.ln() } else { v }
        };
        // Stable by value, then by position: equal values keep their order.
        order.sort_by(|&a, &b| value(a).total_cmp(&value(b)).then(a.cmp(&b)));
        let (lo, hi) = (value(order[0]), value(order[m - 1]));
        distance[order[0]] = f64::INFINITY;
        distance[order[m - 1]] = f64::INFINITY;
        let range = hi - lo;
        if range.is_nan() || range <= 0.0 {
            continue;
        }
        for w in order.windows(3) {
            distance[w[1]] += (value(w[2]) - value(w[0])) / range;
        }
    }
    distance
}

/// The exact hypervolume of `points` (objective vectors, minimised) against
/// the reference `reference`: the measure of the region each point
/// dominates, bounded by the reference. Points not strictly better than the
/// reference in every objective add nothing. 1, 2 or 3 objectives (the
/// dimension of `reference`); more is not needed here and returns NaN.
pub fn hypervolume(points: &[&[f64]], reference: &[f64]) -> f64 {
    let inside: Vec<&[f64]> = points
        .iter()
        .copied()
        .filter(|p| p.iter().zip(reference).all(|(v, r)| v < r))
        .collect();
    match reference.len() {
        1 => inside
            .iter()
            .map(|p| reference[0] - p[0])
            .fold(0.0, f64::max),
        2 => {
            let mut xy: Vec<(f64, f64)> = inside.iter().map(|p| (p[0], p[1])).collect();
            hv2(&mut xy, reference[0], reference[1])
        }
        3 => hv3(&inside, reference),
        _ => f64::NAN,
    }
}

/// 2-D hypervolume by a sweep along the first objective.
fn hv2(xy: &mut [(f64, f64)], rx: f64, ry: f64) -> f64 {
    xy.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut volume = 0.0;
    let mut ceiling = ry;
    for &(x, y) in xy.iter() {
        if y < ceiling {
            volume += (rx - x) * (ceiling - y);
            ceiling = y;
        }
    }
    volume
}

/// 3-D hypervolume by slicing along the third objective: between two
/// consecutive third coordinates the dominated region's cross-section is the
/// 2-D hypervolume of the points below the slice. O(n² log n), plenty for
/// fronts of a few hundred points.
fn hv3(points: &[&[f64]], reference: &[f64]) -> f64 {
    let mut sorted: Vec<&[f64]> = points.to_vec();
    sorted.sort_by(|a, b| a[2].total_cmp(&b[2]));
    let mut volume = 0.0;
    let mut slice: Vec<(f64, f64)> = Vec::with_capacity(sorted.len());
    for (i, p) in sorted.iter().enumerate() {
        slice.push((p[0], p[1]));
        let top = sorted.get(i + 1).map_or(reference[2], |q| q[2]);
        let height = top - p[2];
        if height > 0.0 {
            let mut s = slice.clone();
            volume += hv2(&mut s, reference[0], reference[1]) * height;
        }
    }
    volume
}

/// Each point's exclusive hypervolume contribution: what the set loses
/// without it. Used by SMS-EMOA to drop the least contributor.
pub fn contributions(points: &[&[f64]], reference: &[f64]) -> Vec<f64> {
    let total = hypervolume(points, reference);
    (0..points.len())
        .map(|i| {
            let rest: Vec<&[f64]> = points
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, p)| *p)
                .collect();
            total - hypervolume(&rest, reference)
        })
        .collect()
}

/// The indices of the non-dominated feasible points of `points` (in
/// increasing order; of equal objective vectors only the first). Empty when
/// no point is feasible.
pub fn non_dominated(points: &[Costs]) -> Vec<usize> {
    let mut keep: Vec<usize> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if !p.feasible() {
            continue;
        }
        if keep
            .iter()
            .any(|&k| points[k].values == p.values || dominates(&points[k].values, &p.values))
        {
            continue;
        }
        keep.retain(|&k| !dominates(&p.values, &points[k].values));
        keep.push(i);
    }
    keep.sort_unstable();
    keep
}

/// The non-dominated set built one point at a time, with its hypervolume:
/// what a run keeps of its evaluations (every feasible point that no other
/// weakly dominates), updated after each evaluation in order.
#[derive(Debug, Clone)]
pub struct Archive {
    reference: Vec<f64>,
    /// Index of each member's evaluation and its objectives, in arrival order.
    members: Vec<(usize, Vec<f64>)>,
    hypervolume: f64,
}

impl Archive {
    /// An empty archive measured against `reference`.
    pub fn new(reference: Vec<f64>) -> Self {
        Self {
            reference,
            members: Vec::new(),
            hypervolume: 0.0,
        }
    }

    /// Offers evaluation `index`; returns whether it joined the front.
    pub fn offer(&mut self, index: usize, costs: &Costs) -> bool {
        if !costs.feasible()
            || self
                .members
                .iter()
                .any(|(_, v)| *v == costs.values || dominates(v, &costs.values))
        {
            return false;
        }
        self.members.retain(|(_, v)| !dominates(&costs.values, v));
        self.members.push((index, costs.values.clone()));
        let points: Vec<&[f64]> = self.members.iter().map(|(_, v)| v.as_slice()).collect();
        self.hypervolume = hypervolume(&points, &self.reference);
        true
    }

    /// The evaluations on the front, by index (increasing).
    pub fn indices(&self) -> Vec<usize> {
        let mut ix: Vec<usize> = self.members.iter().map(|(i, _)| *i).collect();
        ix.sort_unstable();
        ix
    }

    pub fn hypervolume(&self) -> f64 {
        self.hypervolume
    }

    pub fn reference(&self) -> &[f64] {
        &self.reference
    }

    pub fn len(&self) -> usize {
        self.members.len()
    }

    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn c(values: &[f64]) -> Costs {
        Costs {
            values: values.to_vec(),
            violation: 0.0,
        }
    }

    fn bad(violation: f64) -> Costs {
        Costs {
            values: vec![0.0, 0.0],
            violation,
        }
    }

    #[test]
    fn sorting_matches_a_hand_worked_example() {
        // Worked on paper: A(1,5) B(2,3) C(4,1) are mutually non-dominated;
        // D(3,4) is dominated by B only; E(5,5) by everyone of the first two
        // fronts; F(2,3) equals B, so sits beside it.
        let p = [
            c(&[1.0, 5.0]),
            c(&[2.0, 3.0]),
            c(&[4.0, 1.0]),
            c(&[3.0, 4.0]),
            c(&[5.0, 5.0]),
            c(&[2.0, 3.0]),
        ];
        assert_eq!(
            non_dominated_sort(&p),
            vec![vec![0, 1, 2, 5], vec![3], vec![4]]
        );
        assert_eq!(non_dominated(&p), vec![0, 1, 2]);
    }

    #[test]
    fn constraint_domination_puts_feasible_first_and_orders_by_violation() {
        let p = [bad(2.0), c(&[9.0, 9.0]), bad(0.5), c(&[1.0, 1.0]), bad(2.0)];
        assert!(constrained_dominates(&p[1], &p[0]));
        assert!(!constrained_dominates(&p[0], &p[1]));
        assert!(constrained_dominates(&p[2], &p[0]));
        assert!(!constrained_dominates(&p[0], &p[4]), "equal violations tie");
        // Even an infeasible point with perfect objectives loses.
        let fronts = non_dominated_sort(&p);
        assert_eq!(fronts, vec![vec![3], vec![1], vec![2], vec![0, 4]]);
        assert_eq!(non_dominated(&p), vec![3]);
        assert!(non_dominated(&[bad(1.0)]).is_empty());
    }

    #[test]
    fn crowding_matches_a_hand_worked_example() {
        // Front (0,4) (1,2) (2,1) (4,0): ranges 4 and 4. Point (1,2): in f1
        // its neighbours are 0 and 2 (gap 2/4), in f2 they are 4 and 1
        // (gap 3/4): 1.25. Point (2,1): f1 gap (4-1)/4, f2 gap (2-0)/4: 1.25.
        let p = [
            c(&[0.0, 4.0]),
            c(&[2.0, 1.0]),
            c(&[1.0, 2.0]),
            c(&[4.0, 0.0]),
        ];
        let d = crowding_distance(&p, &[0, 1, 2, 3], Spacing::Linear);
        assert_eq!(d[0], f64::INFINITY);
        assert_eq!(d[3], f64::INFINITY);
        assert!(
            (d[1] - 1.25).abs() < 1e-15 && (d[2] - 1.25).abs() < 1e-15,
            "{d:?}"
        );
        // A flat objective adds nothing; two points are both ends.
        let q = [c(&[0.0, 1.0]), c(&[1.0, 1.0]), c(&[2.0, 1.0])];
        assert_eq!(crowding_distance(&q, &[0, 1, 2], Spacing::Linear)[1], 1.0);
        assert_eq!(
            crowding_distance(&q, &[0, 2], Spacing::Linear),
            vec![f64::INFINITY; 2]
        );
    }

    #[test]
    fn log_spacing_measures_ratios() {
        // Front (1,1000) (10,100) (100,10) (1000,1): linear gaps of the
        // second point are (100-1)/999 and (1000-10)/999: 1.09009…; in logs
        // every gap is 2 decades of 3: 4/3 for both inner points.
        let p = [
            c(&[1.0, 1000.0]),
            c(&[10.0, 100.0]),
            c(&[100.0, 10.0]),
            c(&[1000.0, 1.0]),
        ];
        let all = [0, 1, 2, 3];
        let lin = crowding_distance(&p, &all, Spacing::Linear);
        assert!((lin[1] - 1089.0 / 999.0).abs() < 1e-12, "{lin:?}");
        let log = crowding_distance(&p, &all, Spacing::Log);
        assert_eq!((log[0], log[3]), (f64::INFINITY, f64::INFINITY));
        assert!((log[1] - 4.0 / 3.0).abs() < 1e-12 && (log[2] - 4.0 / 3.0).abs() < 1e-12);
        // A value of 0 makes that objective linear again: f1 (0, 10, 100,
        // 1000) gives the second point (100-0)/1000, f2 stays in logs (2/3).
        let z = [c(&[0.0, 1000.0]), p[1].clone(), p[2].clone(), p[3].clone()];
        let d = crowding_distance(&z, &all, Spacing::Log);
        assert!((d[1] - (0.1 + 2.0 / 3.0)).abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn hypervolume_of_hand_worked_sets() {
        let r = [4.0, 4.0];
        // One point (1,1): 3 × 3. Two points (1,3) (3,1): 3 + 3 − 1 overlap... = 5.
        assert_eq!(hypervolume(&[&[1.0, 1.0]], &r), 9.0);
        assert_eq!(hypervolume(&[&[1.0, 3.0], &[3.0, 1.0]], &r), 5.0);
        // A dominated point and one outside the box change nothing.
        assert_eq!(
            hypervolume(&[&[1.0, 3.0], &[3.0, 1.0], &[3.5, 3.5], &[0.0, 5.0]], &r),
            5.0
        );
        assert_eq!(hypervolume(&[&[1.0, 1.0, 1.0]], &[2.0, 3.0, 4.0]), 6.0);
        assert_eq!(hypervolume(&[&[1.0]], &[3.0]), 2.0);
        assert_eq!(hypervolume(&[], &r), 0.0);
        let contrib = contributions(&[&[1.0, 3.0], &[3.0, 1.0], &[2.0, 2.0]], &r);
        assert_eq!(contrib, vec![1.0, 1.0, 1.0]);
    }

    /// Brute force: the dominated measure over the grid of every distinct
    /// coordinate, exact for any finite set.
    fn brute_force(points: &[Vec<f64>], r: &[f64]) -> f64 {
        let d = r.len();
        let mut axes: Vec<Vec<f64>> = (0..d)
            .map(|k| {
                let mut a: Vec<f64> = points.iter().map(|p| p[k].min(r[k])).collect();
                a.push(r[k]);
                a.sort_by(f64::total_cmp);
                a.dedup();
                a
            })
            .collect();
        for a in &mut axes {
            a.retain(|v| v.is_finite());
        }
        let mut volume = 0.0;
        let mut idx = vec![0usize; d];
        loop {
            if idx.iter().enumerate().all(|(k, &i)| i + 1 < axes[k].len()) {
                let lower: Vec<f64> = (0..d).map(|k| axes[k][idx[k]]).collect();
                if points
                    .iter()
                    .any(|p| p.iter().zip(&lower).all(|(v, l)| v <= l))
                {
                    volume += (0..d)
                        .map(|k| axes[k][idx[k] + 1] - axes[k][idx[k]])
                        .product::<f64>();
                }
            }
            let mut k = 0;
            loop {
                if k == d {
                    return volume;
                }
                idx[k] += 1;
                if idx[k] < axes[k].len() {
                    break;
                }
                idx[k] = 0;
                k += 1;
            }
        }
    }

    #[test]
    fn exact_hypervolume_equals_brute_force_on_random_sets() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for d in [2usize, 3] {
            for trial in 0..60 {
                let n = rng.random_range(1..25);
                // Some points on a grid so that ties and shared coordinates occur.
                let points: Vec<Vec<f64>> = (0..n)
                    .map(|_| {
                        (0..d)
                            .map(|_| {
                                if trial % 2 == 0 {
                                    rng.random_range(0..6) as f64 / 5.0
                                } else {
                                    rng.random::<f64>() * 1.2
                                }
                            })
                            .collect()
                    })
                    .collect();
                let r = vec![1.0; d];
                let refs: Vec<&[f64]> = points.iter().map(|p| p.as_slice()).collect();
                let exact = hypervolume(&refs, &r);
                let brute = brute_force(&points, &r);
                assert!(
                    (exact - brute).abs() <= 1e-12 * brute.max(1.0),
                    "d={d} trial={trial}: {exact} vs {brute}"
                );
            }
        }
    }

    #[test]
    fn the_archive_keeps_the_non_dominated_set_and_its_hypervolume() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let points: Vec<Costs> = (0..200)
            .map(|i| Costs {
                values: vec![rng.random::<f64>(), rng.random::<f64>()],
                violation: if i % 7 == 0 { 1.0 } else { 0.0 },
            })
            .collect();
        let mut archive = Archive::new(vec![1.0, 1.0]);
        for (i, p) in points.iter().enumerate() {
            archive.offer(i, p);
        }
        let front = non_dominated(&points);
        assert_eq!(archive.indices(), front);
        let refs: Vec<&[f64]> = front.iter().map(|&i| points[i].values.as_slice()).collect();
        assert_eq!(archive.hypervolume(), hypervolume(&refs, &[1.0, 1.0]));
        assert!(front.iter().all(|&i| i % 7 != 0));
    }
}
