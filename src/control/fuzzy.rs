//! The interval type-2 fuzzy controller F(E, Ė) of docs/model.md §4.1: three
//! triangular sets per input with a height-scaled lower membership, the 3×3
//! anti-symmetric rule table, product firing, and centre-of-sets type
//! reduction with the Karnik–Mendel switch points.
//!
//! Two type reducers give the same value: the iterative KM algorithm and an
//! exhaustive search over all switch points. Both stay in the code so that
//! each checks the other; the loop uses whichever [`TypeReducer`] says.

use serde::{Deserialize, Serialize};

use crate::lanes::Real;

/// Rule consequents sorted ascending, as KM requires. Rule `(a, b)` (E in set
/// a, Ė in set b, sets N=0, Z=1, P=2) sits at `RULE_SLOT[a][b]`.
const Y: [f64; 9] = [-1.0, -0.5, -0.5, 0.0, 0.0, 0.0, 0.5, 0.5, 1.0];
const RULE_SLOT: [[usize; 3]; 3] = [
    [0, 1, 3], // E = N: Ė = N → NB, Z → NM, P → Z
    [2, 4, 6], // E = Z: NM, Z, PM
    [5, 7, 8], // E = P: Z, PM, PB
];

/// How the type-reduced set's end points are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TypeReducer {
    /// Every switch point L, R ∈ 0…9 is tried; the extreme is kept.
    /// Branch-light and the faster of the two here, hence the default.
    #[default]
    Exhaustive,
    /// The iterative Karnik–Mendel algorithm (eqs. 18–20).
    KarnikMendel,
}

/// Upper membership grades (N, Z, P) of a value in [−1, 1].
#[inline]
fn upper_memberships(v: f64) -> [f64; 3] {
    [(-v).clamp(0.0, 1.0), 1.0 - v.abs(), v.clamp(0.0, 1.0)]
}

/// Lower and upper firing strengths of the nine rules, in consequent order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Firing {
    pub lower: [f64; 9],
    pub upper: [f64; 9],
}

/// The IT2 fuzzy logic system, parameterised by its footprint of uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct It2Fuzzy<R = f64> {
    /// (ρN, ρZ, ρP) ∈ (0, 1]: lower membership = ρ × upper.
    pub rho: [R; 3],
    pub reducer: TypeReducer,
}

// The reducer is the group's: lanes in lockstep share it.
crate::lanes::lanewise!(It2Fuzzy { rho });

impl<R: Real> It2Fuzzy<R> {
    pub fn new(rho: [R; 3], reducer: TypeReducer) -> Self {
        Self { rho, reducer }
    }

    /// The crisp output F(E, Ė) = (y_l + y_r)/2, in [−1, 1].
    ///
    /// Only the rules whose firing interval is not [0, 0] can move either end
    /// point, and for inputs in [−1, 1] at most four are: the 2×2 block of
    /// adjacent sets that E and Ė fall between. Type reduction runs on that
    /// block, whose consequents are already sorted ((a, b), (a+1, b) and
    /// (a, b+1) tie, (a+1, b+1) is largest). Tests hold this equal to the
    /// reduction over all nine rules.
    ///
    /// Generic over the lane type: the set a value falls in is a mask, and
    /// the block's grades and consequents are selected by it. The iterative
    /// KM reducer runs lane by lane.
    // On the per-step path: see "Inlining" in `sim::run`.
    #[inline(always)]
    pub fn eval(&self, e: R, de: R) -> R {
        let (a, ma, ra) = self.active_pair(e);
        let (b, mb, rb) = self.active_pair(de);
        let upper = [ma[0] * mb[0], ma[1] * mb[0], ma[0] * mb[1], ma[1] * mb[1]];
        let lower = [
            ra[0] * rb[0] * upper[0],
            ra[1] * rb[0] * upper[1],
            ra[0] * rb[1] * upper[2],
            ra[1] * rb[1] * upper[3],
        ];
        // The block's consequents are y0, y0 + ½, y0 + ½, y0 + 1 with
        // y0 = Y(a, b) = (a + b)/2 − 1.
        let y0 = R::splat(0.5) * (a + b) - R::splat(1.0);
        match self.reducer {
            TypeReducer::Exhaustive => y0 + reduce_block(&lower, &upper),
            TypeReducer::KarnikMendel => R::from_lanes(|i| {
                let y0 = y0.lane(i);
                let y = [y0, y0 + 0.5, y0 + 0.5, y0 + 1.0];
                let (yl, yr) = reduce_km(&y, &lower.map(|v| v.lane(i)), &upper.map(|v| v.lane(i)));
                0.5 * (yl + yr)
            }),
        }
    }

    /// The lower of the two adjacent sets a value in [−1, 1] falls between
    /// (N = 0 for v < 0, Z = 1 otherwise; as a number, for the consequent),
    /// the upper grades of that set and the next (the third set's grade is
    /// zero), and their FOU factors.
    #[inline(always)]
    fn active_pair(&self, v: R) -> (R, [R; 2], [R; 2]) {
        let r = self.rho;
        let one = R::splat(1.0);
        let neg = v.lt(R::splat(0.0));
        let pick = |n: R, z: R| R::select(neg, n, z);
        (
            pick(R::splat(0.0), one),
            [pick(-v, one - v), pick(one + v, v)],
            [pick(r[0], r[1]), pick(r[1], r[2])],
        )
    }
}

impl It2Fuzzy {
    /// Firing intervals of the rules for inputs already clamped to [−1, 1].
    #[inline]
    pub fn firing(&self, e: f64, de: f64) -> Firing {
        let me = upper_memberships(e);
        let mde = upper_memberships(de);
        let mut lower = [0.0; 9];
        let mut upper = [0.0; 9];
        for a in 0..3 {
            for b in 0..3 {
                let slot = RULE_SLOT[a][b];
                let up = me[a] * mde[b];
                upper[slot] = up;
                lower[slot] = (self.rho[a] * me[a]) * (self.rho[b] * mde[b]);
            }
        }
        Firing { lower, upper }
    }

    /// F over all nine rules, exactly as docs/model.md §4.2 writes it (for tests and
    /// for anyone checking [`It2Fuzzy::eval`]).
    pub fn eval_all_rules(&self, e: f64, de: f64) -> f64 {
        let f = self.firing(e, de);
        let (yl, yr) = self.reduce(&Y, &f.lower, &f.upper);
        0.5 * (yl + yr)
    }

    #[inline]
    fn reduce<const N: usize>(
        &self,
        y: &[f64; N],
        lower: &[f64; N],
        upper: &[f64; N],
    ) -> (f64, f64) {
        match self.reducer {
            TypeReducer::Exhaustive => reduce_exhaustive(y, lower, upper),
            TypeReducer::KarnikMendel => reduce_km(y, lower, upper),
        }
    }
}

/// `(y_l + y_r)/2 − y0` for the active block, whose consequents are
/// `y0 + (0, ½, ½, 1)`. The two rules of equal consequent act as one group
/// (moving either between its lower and upper weight moves the mean the same
/// way, so the extremes lie at group boundaries), which leaves three groups
/// at offsets 0, ½, 1 and four switch points per end. Written out, each end
/// is the extreme of four ratios: divisions and `min`/`max`, no branches.
#[inline(always)]
fn reduce_block<R: Real>(lower: &[R; 4], upper: &[R; 4]) -> R {
    let (l0, lb, l2) = (lower[0], lower[1] + lower[2], lower[3]);
    let (u0, ub, u2) = (upper[0], upper[1] + upper[2], upper[3]);
    let two = R::splat(2.0);
    // Mean offset in units of ½: (0·w0 + 1·wB + 2·w2) / (w0 + wB + w2).
    let left = (lb + two * l2) / (l0 + lb + l2);
    let left = left.min((lb + two * l2) / (u0 + lb + l2));
    let left = left.min((ub + two * l2) / (u0 + ub + l2));
    let left = left.min((ub + two * u2) / (u0 + ub + u2));
    let right = (lb + two * l2) / (l0 + lb + l2);
    let right = right.max((lb + two * u2) / (l0 + lb + u2));
    let right = right.max((ub + two * u2) / (l0 + ub + u2));
    let right = right.max((ub + two * u2) / (u0 + ub + u2));
    R::splat(0.25) * (left + right)
}

/// Weighted mean when the first `split` rules take weights `first` and the
/// rest take `rest`: the quantity that both reducers extremise.
#[inline]
fn split_mean<const N: usize>(
    y: &[f64; N],
    first: &[f64; N],
    rest: &[f64; N],
    split: usize,
) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..N {
        let w = if i < split { first[i] } else { rest[i] };
        num += y[i] * w;
        den += w;
    }
    num / den
}

/// `(y_l, y_r)` by trying every switch point. The comparison is done by
/// cross-multiplication (denominators are positive), so each end point costs
/// one division, made by the same [`split_mean`] that KM uses.
pub fn reduce_exhaustive<const N: usize>(
    y: &[f64; N],
    lower: &[f64; N],
    upper: &[f64; N],
) -> (f64, f64) {
    // y_l: the first L rules take upper weights. Start at L = 0 (all lower).
    let (mut num_l, mut den_l) = dot_and_sum(y, lower);
    let (mut num_r, mut den_r) = dot_and_sum(y, upper);
    let (mut best_l, mut bl_num, mut bl_den) = (0, num_l, den_l);
    let (mut best_r, mut br_num, mut br_den) = (0, num_r, den_r);
    for i in 0..N {
        let dw = upper[i] - lower[i];
        num_l += y[i] * dw;
        den_l += dw;
        num_r -= y[i] * dw;
        den_r -= dw;
        // num_l/den_l < bl_num/bl_den  ⇔  num_l·bl_den < bl_num·den_l
        if num_l * bl_den < bl_num * den_l {
            (best_l, bl_num, bl_den) = (i + 1, num_l, den_l);
        }
        if num_r * br_den > br_num * den_r {
            (best_r, br_num, br_den) = (i + 1, num_r, den_r);
        }
    }
    (
        split_mean(y, upper, lower, best_l),
        split_mean(y, lower, upper, best_r),
    )
}

#[inline]
fn dot_and_sum<const N: usize>(y: &[f64; N], w: &[f64; N]) -> (f64, f64) {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..N {
        num += y[i] * w[i];
        den += w[i];
    }
    (num, den)
}

/// `(y_l, y_r)` by the iterative Karnik–Mendel algorithm.
pub fn reduce_km<const N: usize>(y: &[f64; N], lower: &[f64; N], upper: &[f64; N]) -> (f64, f64) {
    (
        km_end(y, upper, lower, upper, lower),
        km_end(y, lower, upper, upper, lower),
    )
}

/// One KM end point. Rules whose consequent lies at or left of the current
/// estimate take weights `left`, the others `right` (upper/lower for y_l,
/// lower/upper for y_r); iterate until the switch point stops moving.
fn km_end<const N: usize>(
    y: &[f64; N],
    left: &[f64; N],
    right: &[f64; N],
    upper: &[f64; N],
    lower: &[f64; N],
) -> f64 {
    // Start from the centroid of the interval midpoints.
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..N {
        let w = 0.5 * (upper[i] + lower[i]);
        num += y[i] * w;
        den += w;
    }
    let mut c = num / den;
    let mut split = switch_point(y, c);
    // The switch point moves monotonically, so n + 1 rounds always suffice.
    for _ in 0..=N {
        c = split_mean(y, left, right, split);
        let next = switch_point(y, c);
        if next == split {
            break;
        }
        split = next;
    }
    c
}

/// Number of consequents at or left of `c` (y is sorted).
#[inline]
fn switch_point<const N: usize>(y: &[f64; N], c: f64) -> usize {
    y.iter().take_while(|&&yi| yi <= c).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_force(y: &[f64; 9], lower: &[f64; 9], upper: &[f64; 9]) -> (f64, f64) {
        let n = 9;
        let yl = (0..=n)
            .map(|l| split_mean(y, upper, lower, l))
            .fold(f64::INFINITY, f64::min);
        let yr = (0..=n)
            .map(|r| split_mean(y, lower, upper, r))
            .fold(f64::NEG_INFINITY, f64::max);
        (yl, yr)
    }

    proptest! {
        /// KM, the cross-multiplied exhaustive search and a plain brute force
        /// agree on arbitrary sorted consequents and firing intervals.
        #[test]
        fn km_equals_exhaustive_on_random_intervals(
            mut y in prop::collection::vec(-1.0f64..1.0, 9),
            pairs in prop::collection::vec((0.0f64..1.0, 0.0f64..1.0), 9),
        ) {
            y.sort_by(f64::total_cmp);
            let y: [f64; 9] = y.try_into().unwrap();
            let upper: [f64; 9] = std::array::from_fn(|i| pairs[i].0.max(pairs[i].1) + 1e-3);
            let lower: [f64; 9] = std::array::from_fn(|i| pairs[i].0.min(pairs[i].1));
            let km = reduce_km(&y, &lower, &upper);
            let ex = reduce_exhaustive(&y, &lower, &upper);
            let bf = brute_force(&y, &lower, &upper);
            prop_assert!((km.0 - ex.0).abs() < 1e-12 && (km.1 - ex.1).abs() < 1e-12, "{km:?} {ex:?}");
            prop_assert!((bf.0 - ex.0).abs() < 1e-12 && (bf.1 - ex.1).abs() < 1e-12, "{bf:?} {ex:?}");
            prop_assert!(ex.0 <= ex.1 + 1e-15);
        }

        /// On the controller's own firing intervals too, for any FOU.
        #[test]
        fn km_equals_exhaustive_on_the_controller(
            e in -1.0f64..=1.0, de in -1.0f64..=1.0,
            rho in prop::array::uniform3(0.01f64..=1.0),
        ) {
            let km = It2Fuzzy::new(rho, TypeReducer::KarnikMendel).eval(e, de);
            let ex = It2Fuzzy::new(rho, TypeReducer::Exhaustive).eval(e, de);
            prop_assert!((km - ex).abs() < 1e-12, "{km} vs {ex}");
            prop_assert!((-1.0..=1.0).contains(&ex));
        }

        /// With ρ = 1 the footprint vanishes and F is the type-1 controller,
        /// which for this rule table is (E + Ė)/2.
        #[test]
        fn type_one_limit_is_the_mean_of_the_inputs(e in -1.0f64..=1.0, de in -1.0f64..=1.0) {
            for reducer in [TypeReducer::Exhaustive, TypeReducer::KarnikMendel] {
                let f = It2Fuzzy::new([1.0; 3], reducer).eval(e, de);
                prop_assert!((f - 0.5 * (e + de)).abs() < 1e-12, "{f}");
            }
        }

        /// The rule table is anti-symmetric, so F is odd.
        #[test]
        fn output_is_odd(e in -1.0f64..=1.0, de in -1.0f64..=1.0) {
            let fls = It2Fuzzy::new([0.6; 3], TypeReducer::Exhaustive);
            prop_assert!((fls.eval(e, de) + fls.eval(-e, -de)).abs() < 1e-12);
        }
    }

    proptest! {
        /// The four-rule evaluation equals the nine-rule reduction of docs/model.md §4.2.
        #[test]
        fn active_block_equals_all_nine_rules(
            e in -1.0f64..=1.0, de in -1.0f64..=1.0,
            rho in prop::array::uniform3(0.01f64..=1.0),
        ) {
            for reducer in [TypeReducer::Exhaustive, TypeReducer::KarnikMendel] {
                let fls = It2Fuzzy::new(rho, reducer);
                let (fast, full) = (fls.eval(e, de), fls.eval_all_rules(e, de));
                prop_assert!((fast - full).abs() < 1e-12, "{fast} vs {full}");
            }
        }
    }

    #[test]
    fn active_block_handles_the_set_boundaries() {
        let fls = It2Fuzzy::new([0.3, 0.6, 0.9], TypeReducer::Exhaustive);
        for e in [-1.0, -0.5, 0.0, 0.5, 1.0] {
            for de in [-1.0, -0.25, 0.0, 0.75, 1.0] {
                assert!((fls.eval(e, de) - fls.eval_all_rules(e, de)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn saturated_inputs_give_full_output() {
        let fls = It2Fuzzy::new([0.6; 3], TypeReducer::KarnikMendel);
        assert_eq!(fls.eval(1.0, 1.0), 1.0);
        assert_eq!(fls.eval(-1.0, -1.0), -1.0);
        assert_eq!(fls.eval(0.0, 0.0), 0.0);
    }

    #[test]
    fn footprint_changes_the_output_off_the_diagonal() {
        // A value a type-1 controller would give (E + Ė)/2 = 0.35 for; the
        // FOU pulls it elsewhere, which is what makes it type 2.
        let f1 = It2Fuzzy::new([1.0; 3], TypeReducer::Exhaustive).eval(0.5, 0.2);
        let f2 = It2Fuzzy::new([0.6; 3], TypeReducer::Exhaustive).eval(0.5, 0.2);
        assert!((f1 - 0.35).abs() < 1e-12);
        assert!((f2 - f1).abs() > 1e-3, "{f2}");
    }
}
