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
//! - `f64`, one flight: every function is the one the scalar loop has
//!   always called (`libm`'s, or the standard library's `sqrt`, `asin`,
//!   `atan2`), so code written over [`Real`] and instantiated at `f64`
//!   computes bit for bit what it did before it was generic;
//! - [`F64x4`], four flights in the four lanes of an AVX2 register: the
//!   arithmetic is IEEE like `f64`'s (and gives the same bits lane by lane),
//!   and the functions are vector polynomials ([`x4`]), within a few ulp
//!   of libm over the ranges the loop uses (tested below).
//!
//! Nothing here allocates, reads a clock or does I/O.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, BitAnd, BitOr, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign};

mod x4;

pub use x4::F64x4;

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

    fn sin_cos(self) -> (Self, Self);
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn erf(self) -> Self;
    fn asin(self) -> Self;
    /// The angle of the point `(x, self)`, as `f64::atan2`.
    fn atan2(self, x: Self) -> Self;

    fn lt(self, other: Self) -> Self::Mask;
    fn le(self, other: Self) -> Self::Mask;
    fn gt(self, other: Self) -> Self::Mask;
    fn ge(self, other: Self) -> Self::Mask;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> Self::Mask;

    /// `if_true` where `mask` holds, `if_false` elsewhere.
    fn select(mask: Self::Mask, if_true: Self, if_false: Self) -> Self;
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
    fn sin_cos(self) -> (Self, Self) {
        libm::sincos(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline(always)]
    fn erf(self) -> Self {
        libm::erf(self)
    }
    #[inline(always)]
    fn asin(self) -> Self {
        f64::asin(self)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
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
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn select(mask: bool, if_true: Self, if_false: Self) -> Self {
        if mask { if_true } else { if_false }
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

#[cfg(test)]
mod tests;
