//! Numbers that are one flight or several: the lane type of the simulation
//! core.
//!
//! [`Real`] is what the closed loop's arithmetic needs of a number: the
//! four operations, comparisons that give a mask, selection by a mask
//! (branches of the loop become masks, so that lanes that took different
//! sides of a branch stay in lockstep), and the functions the loop calls
//! (sin/cos, exp, ln, erf, asin, atan2, sqrt).
//!
//! Two types implement it:
//!
//! - `f64`, one flight;
//! - [`F64x4`], four flights in the four lanes of an AVX2 register.
//!
//! Both give the same bits lane by lane: the arithmetic is IEEE in both,
//! the primitives below it (fused multiply-add, rounding, exponent and
//! mantissa surgery) are exact, and the functions are written once over
//! those primitives ([`maths`]), within an ulp or two of libm (tested in
//! `tests`). A flight's numbers therefore do not depend on the lane width
//! it flew in.
//!
//! Nothing here allocates, reads a clock or does I/O.

use std::fmt::Debug;
use std::ops::{
    Add, AddAssign, BitAnd, BitOr, BitXor, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign,
};

pub mod maths;
mod x4;

pub use x4::F64x4;

/// The most lanes any lane type has.
pub const MAX_LANES: usize = 4;

/// A number of the closed loop: one `f64` per lane.
pub trait Real:
    Copy
    + Debug
    + Default
    + PartialEq
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + Send
    + Sync
    + 'static
{
    /// One truth value per lane.
    type Mask: Copy
        + Debug
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + BitXor<Output = Self::Mask>
        + Not<Output = Self::Mask>;

    /// How many flights one value carries.
    const LANES: usize;

    /// `v` in every lane.
    fn splat(v: f64) -> Self;
    /// Lane `i` is `f(i)`.
    fn from_lanes(f: impl FnMut(usize) -> f64) -> Self;
    /// The value of lane `i` (`i < LANES`).
    fn lane(self, i: usize) -> f64;

    fn abs(self) -> Self;
    /// IEEE square root (correctly rounded in every implementation).
    fn sqrt(self) -> Self;
    /// `f64::min`'s semantics lane by lane: a NaN operand gives the other.
    fn min(self, other: Self) -> Self;
    /// `f64::max`'s semantics lane by lane: a NaN operand gives the other.
    fn max(self, other: Self) -> Self;
    /// `f64::clamp`'s semantics lane by lane (`lo <= hi`): NaN stays NaN.
    fn clamp(self, lo: Self, hi: Self) -> Self {
        Self::select(self.lt(lo), lo, Self::select(self.gt(hi), hi, self))
    }

    /// `self·a + b` with one rounding.
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// To the nearest integer, ties to even.
    fn round(self) -> Self;
    fn floor(self) -> Self;
    /// `2^n` for an integral `n` in [−1022, 1023].
    fn pow2n(n: Self) -> Self;
    /// The unbiased binary exponent of a positive normal number.
    fn exponent(self) -> Self;
    /// The mantissa of a positive normal number, in [1, 2).
    fn mantissa(self) -> Self;
    /// The number with the low 32 bits of its representation cleared.
    fn clear_low_word(self) -> Self;

    // The functions of the loop: the same code for every lane type
    // (see `maths`), so a flight's bits do not depend on its lane.
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        maths::sin_cos(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        maths::exp(self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        maths::ln(self)
    }
    #[inline(always)]
    fn erf(self) -> Self {
        maths::erf(self)
    }
    #[inline(always)]
    fn asin(self) -> Self {
        maths::asin(self)
    }
    /// The angle of the point `(x, self)`, as `f64::atan2`.
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        maths::atan2(self, x)
    }

    fn lt(self, other: Self) -> Self::Mask;
    fn le(self, other: Self) -> Self::Mask;
    fn gt(self, other: Self) -> Self::Mask;
    fn ge(self, other: Self) -> Self::Mask;
    /// Lane by lane `==` (so NaN is unequal to everything, and the zeros equal).
    fn equal(self, other: Self) -> Self::Mask;
    /// The sign bit is set (−0 and negative NaNs included).
    fn is_sign_negative(self) -> Self::Mask;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> Self::Mask;
    fn is_nan(self) -> Self::Mask;

    /// `if_true` where `mask` holds, `if_false` elsewhere.
    fn select(mask: Self::Mask, if_true: Self, if_false: Self) -> Self;
    /// Lane `i` holds where `f(i)` is true.
    fn mask_from_lanes(f: impl FnMut(usize) -> bool) -> Self::Mask;
    /// Does `mask` hold in lane `i`?
    fn mask_lane(mask: Self::Mask, i: usize) -> bool;
    /// Does `mask` hold in some lane?
    fn any(mask: Self::Mask) -> bool;
    /// Does `mask` hold in every lane?
    fn all(mask: Self::Mask) -> bool;
}

impl Real for f64 {
    type Mask = bool;
    const LANES: usize = 1;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn from_lanes(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        debug_assert_eq!(i, 0);
        self
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        f64::clamp(self, lo, hi)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
    #[inline(always)]
    fn round(self) -> Self {
        f64::round_ties_even(self)
    }
    #[inline(always)]
    fn floor(self) -> Self {
        f64::floor(self)
    }
    #[inline(always)]
    fn pow2n(n: Self) -> Self {
        f64::from_bits(((n as i64 + 1023) as u64) << 52)
    }
    #[inline(always)]
    fn exponent(self) -> Self {
        (((self.to_bits() >> 52) & 0x7ff) as i64 - 1023) as f64
    }
    #[inline(always)]
    fn mantissa(self) -> Self {
        f64::from_bits((self.to_bits() & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000)
    }
    #[inline(always)]
    fn clear_low_word(self) -> Self {
        f64::from_bits(self.to_bits() & 0xffff_ffff_0000_0000)
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn le(self, other: Self) -> bool {
        self <= other
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self > other
    }
    #[inline(always)]
    fn ge(self, other: Self) -> bool {
        self >= other
    }
    #[inline(always)]
    fn equal(self, other: Self) -> bool {
        self == other
    }
    #[inline(always)]
    fn is_sign_negative(self) -> bool {
        f64::is_sign_negative(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn is_nan(self) -> bool {
        f64::is_nan(self)
    }
    #[inline(always)]
    fn select(mask: bool, if_true: Self, if_false: Self) -> Self {
        if mask { if_true } else { if_false }
    }
    #[inline(always)]
    fn mask_from_lanes(mut f: impl FnMut(usize) -> bool) -> bool {
        f(0)
    }
    #[inline(always)]
    fn mask_lane(mask: bool, i: usize) -> bool {
        debug_assert_eq!(i, 0);
        mask
    }
    #[inline(always)]
    fn any(mask: bool) -> bool {
        mask
    }
    #[inline(always)]
    fn all(mask: bool) -> bool {
        mask
    }
}

/// State or parameters that hold one flight a lane, whose lane `i` can
/// be given to another flight: how the lockstep loop hands a lane whose
/// flight has ended to the next flight waiting for one. `One` is the same
/// thing for a single flight (its `f64` form), built by the same
/// constructor.
pub trait Lanewise {
    type One;
    /// Lane `i` becomes `one`; the other lanes keep their values.
    fn put_lane(&mut self, i: usize, one: &Self::One);
}

impl<R: Real> Lanewise for R {
    type One = f64;
    #[inline]
    fn put_lane(&mut self, i: usize, one: &f64) {
        let old = *self;
        *self = R::from_lanes(|j| if j == i { *one } else { old.lane(j) });
    }
}

impl<T: Lanewise, const N: usize> Lanewise for [T; N] {
    type One = [T::One; N];
    fn put_lane(&mut self, i: usize, one: &Self::One) {
        for (v, o) in self.iter_mut().zip(one) {
            v.put_lane(i, o);
        }
    }
}

impl<A: Lanewise, B: Lanewise> Lanewise for (A, B) {
    type One = (A::One, B::One);
    fn put_lane(&mut self, i: usize, one: &Self::One) {
        self.0.put_lane(i, &one.0);
        self.1.put_lane(i, &one.1);
    }
}

/// Lane `i` of `mask` becomes `one`.
#[inline]
pub fn put_mask_lane<R: Real>(mask: &mut R::Mask, i: usize, one: bool) {
    let old = *mask;
    *mask = R::mask_from_lanes(|j| if j == i { one } else { R::mask_lane(old, j) });
}

/// [`Lanewise`] for a struct generic over its lane type `R`, field by
/// field (each field [`Lanewise`] with the `f64` struct's field as `One`).
macro_rules! lanewise {
    ($ty:ident { $($field:ident),* $(,)? }) => {
        impl<R: $crate::lanes::Real> $crate::lanes::Lanewise for $ty<R> {
            type One = $ty<f64>;
            fn put_lane(&mut self, i: usize, one: &$ty<f64>) {
                $( $crate::lanes::Lanewise::put_lane(&mut self.$field, i, &one.$field); )*
            }
        }
    };
}
pub(crate) use lanewise;

#[cfg(test)]
mod tests;
