//! Four flights in one AVX2 register: `wide`'s `f64x4`, which is
//! maintained, already in the build through nalgebra's `simba`, and
//! compiles to AVX2 on the x86-64-v3 baseline (to two SSE2 halves or plain
//! code elsewhere). Only its lane-wise IEEE operations are used; the
//! functions of the loop are `maths`', the same code as `f64`'s.

use std::ops::{
    Add, AddAssign, BitAnd, BitOr, BitXor, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign,
};

use wide::{CmpEq, CmpGe, CmpGt, CmpLe, CmpLt, f64x4, u64x4};

use super::Real;

/// Four `f64` lanes (zero by default).
#[derive(Clone, Copy, PartialEq, Default)]
#[repr(transparent)]
pub struct F64x4(pub f64x4);

/// One truth value per lane of an [`F64x4`]: all bits set or none.
#[derive(Clone, Copy)]
#[repr(transparent)]
pub struct Mask4(f64x4);

impl std::fmt::Debug for F64x4 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.0.to_array()).finish()
    }
}

impl std::fmt::Debug for Mask4 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let bits = self.0.move_mask();
        f.debug_list()
            .entries((0..4).map(|i| bits & (1 << i) != 0))
            .finish()
    }
}

impl F64x4 {
    pub fn new(lanes: [f64; 4]) -> Self {
        Self(f64x4::new(lanes))
    }
    pub fn to_array(self) -> [f64; 4] {
        self.0.to_array()
    }
}

macro_rules! binary {
    ($($op:ident $f:ident $assign:ident $fa:ident;)*) => {$(
        impl $op for F64x4 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, rhs: Self) -> Self {
                Self($op::$f(self.0, rhs.0))
            }
        }
        impl $assign for F64x4 {
            #[inline(always)]
            fn $fa(&mut self, rhs: Self) {
                self.0 = $op::$f(self.0, rhs.0);
            }
        }
    )*};
}

binary! {
    Add add AddAssign add_assign;
    Sub sub SubAssign sub_assign;
    Mul mul MulAssign mul_assign;
}

impl Div for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn div(self, rhs: Self) -> Self {
        Self(self.0 / rhs.0)
    }
}

impl Neg for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self(-self.0)
    }
}

impl BitAnd for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, rhs: Self) -> Self {
        Self(self.0 & rhs.0)
    }
}

impl BitOr for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

impl BitXor for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn bitxor(self, rhs: Self) -> Self {
        Self(self.0 ^ rhs.0)
    }
}

impl Not for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Self(!self.0)
    }
}

impl Real for F64x4 {
    type Mask = Mask4;
    const LANES: usize = 4;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        Self(f64x4::splat(v))
    }
    #[inline(always)]
    fn from_lanes(f: impl FnMut(usize) -> f64) -> Self {
        Self(f64x4::new(std::array::from_fn(f)))
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.0.as_array_ref()[i]
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Self(self.0.abs())
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Self(self.0.sqrt())
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        Self(self.0.min(other.0))
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        Self(self.0.max(other.0))
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        // Fused in every lane, as f64::mul_add is: without FMA, `wide`
        // would round the product first.
        if cfg!(target_feature = "fma") {
            Self(self.0.mul_add(a.0, b.0))
        } else {
            let (x, y, z) = (self.to_array(), a.to_array(), b.to_array());
            Self::new(std::array::from_fn(|i| x[i].mul_add(y[i], z[i])))
        }
    }
    #[inline(always)]
    fn round(self) -> Self {
        // Round to nearest, ties to even (the current rounding mode).
        Self(self.0.round())
    }
    #[inline(always)]
    fn floor(self) -> Self {
        Self(self.0.floor())
    }
    #[inline(always)]
    fn pow2n(n: Self) -> Self {
        // n + 1023 + 2^52 holds the biased exponent in its low mantissa bits.
        let magic = f64x4::splat(1023.0 + 4503599627370496.0);
        Self(from_bits(bits(n.0 + magic) << 52))
    }
    #[inline(always)]
    fn exponent(self) -> Self {
        // The biased exponent put into the low mantissa bits of 2^52.
        let two52 = 4503599627370496.0;
        let e = (bits(self.0) >> 52) & u64x4::splat(0x7ff);
        Self(from_bits(e | bits(f64x4::splat(two52))) - f64x4::splat(two52 + 1023.0))
    }
    #[inline(always)]
    fn mantissa(self) -> Self {
        let m = (bits(self.0) & u64x4::splat(0x000f_ffff_ffff_ffff))
            | u64x4::splat(0x3ff0_0000_0000_0000);
        Self(from_bits(m))
    }
    #[inline(always)]
    fn clear_low_word(self) -> Self {
        Self(from_bits(
            bits(self.0) & u64x4::splat(0xffff_ffff_0000_0000),
        ))
    }
    #[inline(always)]
    fn lt(self, other: Self) -> Mask4 {
        Mask4(self.0.cmp_lt(other.0))
    }
    #[inline(always)]
    fn le(self, other: Self) -> Mask4 {
        Mask4(self.0.cmp_le(other.0))
    }
    #[inline(always)]
    fn gt(self, other: Self) -> Mask4 {
        Mask4(self.0.cmp_gt(other.0))
    }
    #[inline(always)]
    fn ge(self, other: Self) -> Mask4 {
        Mask4(self.0.cmp_ge(other.0))
    }
    #[inline(always)]
    fn equal(self, other: Self) -> Mask4 {
        Mask4(self.0.cmp_eq(other.0))
    }
    #[inline(always)]
    fn is_sign_negative(self) -> Mask4 {
        let sign = u64x4::splat(1 << 63);
        let set: u64x4 = u64x4::cmp_eq(bits(self.0) & sign, sign);
        Mask4(from_bits(set))
    }
    #[inline(always)]
    fn is_finite(self) -> Mask4 {
        Mask4(self.0.is_finite())
    }
    #[inline(always)]
    fn is_nan(self) -> Mask4 {
        Mask4(self.0.is_nan())
    }
    #[inline(always)]
    fn select(mask: Mask4, if_true: Self, if_false: Self) -> Self {
        Self(mask.0.blend(if_true.0, if_false.0))
    }
    #[inline(always)]
    fn mask_from_lanes(mut f: impl FnMut(usize) -> bool) -> Mask4 {
        let all = f64::from_bits(u64::MAX);
        Mask4(f64x4::new(std::array::from_fn(|i| {
            if f(i) { all } else { 0.0 }
        })))
    }
    #[inline(always)]
    fn mask_lane(mask: Mask4, i: usize) -> bool {
        mask.0.move_mask() & (1 << i) != 0
    }
    #[inline(always)]
    fn any(mask: Mask4) -> bool {
        mask.0.any()
    }
    #[inline(always)]
    fn all(mask: Mask4) -> bool {
        mask.0.all()
    }
}

/// `v`'s bits as four unsigned integers.
#[inline(always)]
fn bits(v: f64x4) -> u64x4 {
    bytemuck::cast(v)
}

#[inline(always)]
fn from_bits(u: u64x4) -> f64x4 {
    bytemuck::cast(u)
}
