//! Four flights in one AVX2 register.
//!
//! The arithmetic and `sqrt` are the hardware's IEEE operations, lane by
//! lane the same bits as `f64`'s. sin/cos, exp, ln, asin and atan2 are the
//! `wide` crate's (Agner Fog's vector class library's polynomials): `wide`
//! is maintained, already in the build through nalgebra's `simba`, compiles
//! to AVX2 on the x86-64-v3 baseline and to two SSE2 halves or plain code
//! elsewhere. Three are written here: `wide` has no erf, its `ln` is off by
//! up to a thousand ulp (its reduction uses a single-precision constant for
//! the low part of ln 2), and its `exp` answers 0 outside ±708.39 (+∞, NaN
//! included). [`erf`] is `libm::erf`'s algorithm (fdlibm's, through musl)
//! with its branches evaluated as masks, so that it differs from libm only
//! through `exp`; [`ln`] is fdlibm's table-free `log`; [`exp`] is `wide`'s
//! inside its range and handles the rest.

// The coefficients are written as fdlibm prints them, digit for digit, so
// that they can be checked against its source; each rounds to the double
// fdlibm's hex comments give.
#![allow(clippy::excessive_precision)]

use std::ops::{Add, AddAssign, BitAnd, BitOr, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign};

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
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.0.sin_cos();
        (Self(s), Self(c))
    }
    #[inline(always)]
    fn exp(self) -> Self {
        exp(self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        ln(self)
    }
    #[inline(always)]
    fn erf(self) -> Self {
        erf(self)
    }
    #[inline(always)]
    fn asin(self) -> Self {
        Self(self.0.asin())
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        Self(self.0.atan2(x.0))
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
    fn is_finite(self) -> Mask4 {
        Mask4(self.0.is_finite())
    }
    #[inline(always)]
    fn select(mask: Mask4, if_true: Self, if_false: Self) -> Self {
        Self(mask.0.blend(if_true.0, if_false.0))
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

/// `p[0] + s·(p[1] + s·(… + s·p[n−1]))`, in the order libm writes it.
#[inline(always)]
fn horner(s: F64x4, p: &[F64x4]) -> F64x4 {
    let (last, rest) = p.split_last().expect("a polynomial has a coefficient");
    rest.iter().rev().fold(*last, |acc, c| *c + s * acc)
}

/// `1 + s·(q[0] + s·(q[1] + …))`: the denominators, whose constant is 1.
#[inline(always)]
fn horner1(s: F64x4, q: &[F64x4]) -> F64x4 {
    F64x4::splat(1.0) + s * horner(s, q)
}

macro_rules! lanes {
    ($($c:expr),* $(,)?) => { [$(F64x4(f64x4::splat($c))),*] };
}

/// erf, lane by lane: `libm::erf`'s piecewise rational approximations on
/// |x| < 0.84375, < 1.25, < 1/0.35, < 6 and beyond, each computed only
/// when some lane needs it and blended by mask. The coefficients and the
/// order of every operation are libm's; only `exp` is the vector one.
#[inline(always)]
pub fn erf(x: F64x4) -> F64x4 {
    let one = F64x4::splat(1.0);
    let a = x.abs();
    let mut y = F64x4::splat(f64::NAN);

    // |x| < 0.84375: x + x·R(x²)/S(x²); below 2^-28, libm's underflow-safe form.
    let small = a.lt(F64x4::splat(0.84375));
    if F64x4::any(small) {
        let z = x * x;
        let r = horner(
            z,
            &lanes![
                1.28379167095512558561e-01,
                -3.25042107247001499370e-01,
                -2.84817495755985104766e-02,
                -5.77027029648944159157e-03,
                -2.37630166566501626084e-05,
            ],
        );
        let s = horner1(
            z,
            &lanes![
                3.97917223959155352819e-01,
                6.50222499887672944485e-02,
                5.08130628187576562776e-03,
                1.32494738004321644526e-04,
                -3.96022827877536812320e-06,
            ],
        );
        let near = x + x * (r / s);
        let tiny = F64x4::splat(0.125)
            * (F64x4::splat(8.0) * x + F64x4::splat(1.02703333676410069053e+00) * x);
        let v = F64x4::select(
            a.lt(F64x4::splat(f64::from_bits(0x3e30_0000_0000_0000))),
            tiny,
            near,
        );
        y = F64x4::select(small, v, y);
    }

    // 0.84375 <= |x| < 1.25: erx + P(s)/Q(s) with s = |x| − 1.
    let middle = a.ge(F64x4::splat(0.84375)) & a.lt(F64x4::splat(1.25));
    if F64x4::any(middle) {
        let s = a - one;
        let p = horner(
            s,
            &lanes![
                -2.36211856075265944077e-03,
                4.14856118683748331666e-01,
                -3.72207876035701323847e-01,
                3.18346619901161753674e-01,
                -1.10894694282396677476e-01,
                3.54783043256182359371e-02,
                -2.16637559486879084300e-03,
            ],
        );
        let q = horner1(
            s,
            &lanes![
                1.06420880400844228286e-01,
                5.40397917702171048937e-01,
                7.18286544141962662868e-02,
                1.26171219808761642112e-01,
                1.36370839120290507362e-02,
                1.19844998467991074170e-02,
            ],
        );
        let erfc = one - F64x4::splat(8.45062911510467529297e-01) - p / q;
        y = F64x4::select(middle, copysign(one - erfc, x), y);
    }

    // 1.25 <= |x| < 6: 1 − exp(−z² − 0.5625)·exp((z − |x|)(z + |x|) + R/S)/|x|,
    // z being |x| with the low 32 bits of its mantissa cleared. Below
    // 1/0.35 one pair of rational functions, above it another; the second
    // is one term shorter, written here with a zero term, which changes no
    // bit (s·0 + c is c).
    let tail = a.ge(F64x4::splat(1.25)) & a.lt(F64x4::splat(6.0));
    if F64x4::any(tail) {
        let s = one / (a * a);
        let near = a.lt(F64x4::splat(f64::from_bits(0x4006_db6d_0000_0000)));
        let pick = |ra: [F64x4; 8], rb: [F64x4; 8]| -> [F64x4; 8] {
            std::array::from_fn(|i| F64x4::select(near, ra[i], rb[i]))
        };
        let r = horner(
            s,
            &pick(
                lanes![
                    -9.86494403484714822705e-03,
                    -6.93858572707181764372e-01,
                    -1.05586262253232909814e+01,
                    -6.23753324503260060396e+01,
                    -1.62396669462573470355e+02,
                    -1.84605092906711035994e+02,
                    -8.12874355063065934246e+01,
                    -9.81432934416914548592e+00,
                ],
                lanes![
                    -9.86494292470009928597e-03,
                    -7.99283237680523006574e-01,
                    -1.77579549177547519889e+01,
                    -1.60636384855821916062e+02,
                    -6.37566443368389627722e+02,
                    -1.02509513161107724954e+03,
                    -4.83519191608651397019e+02,
                    0.0,
                ],
            ),
        );
        let big_s = horner1(
            s,
            &pick(
                lanes![
                    1.96512716674392571292e+01,
                    1.37657754143519042600e+02,
                    4.34565877475229228821e+02,
                    6.45387271733267880336e+02,
                    4.29008140027567833386e+02,
                    1.08635005541779435134e+02,
                    6.57024977031928170135e+00,
                    -6.04244152148580987438e-02,
                ],
                lanes![
                    3.03380607434824582924e+01,
                    3.25792512996573918826e+02,
                    1.53672958608443695994e+03,
                    3.19985821950859553908e+03,
                    2.55305040643316442583e+03,
                    4.74528541206955367215e+02,
                    -2.24409524465858183362e+01,
                    0.0,
                ],
            ),
        );
        let z = clear_low_word(a);
        let erfc =
            (-z * z - F64x4::splat(0.5625)).exp() * ((z - a) * (z + a) + r / big_s).exp() / a;
        y = F64x4::select(tail, copysign(one - erfc, x), y);
    }

    // |x| >= 6 (infinity included): ±(1 − 2^-1022), which rounds to ±1.
    let flat = a.ge(F64x4::splat(6.0));
    y = F64x4::select(
        flat,
        copysign(one - F64x4::splat(f64::from_bits(0x0010_0000_0000_0000)), x),
        y,
    );
    // NaN stays NaN: no mask above holds for it, and y started as NaN.
    y
}

/// `|v|` with the sign of `sign`.
#[inline(always)]
fn copysign(v: F64x4, sign: F64x4) -> F64x4 {
    F64x4(v.0.copysign(sign.0))
}

/// `v` with the low 32 bits of its representation cleared (fdlibm's
/// `SET_LOW_WORD(z, 0)`).
#[inline(always)]
fn clear_low_word(v: F64x4) -> F64x4 {
    // A NaN's bit pattern as a mask: moves and `and` keep every bit.
    let high = f64x4::splat(f64::from_bits(0xFFFF_FFFF_0000_0000));
    F64x4(v.0 & high)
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

/// exp, lane by lane: `wide`'s inside ±708.39, where it is within 1 ulp
/// of libm; beyond, `exp(x/2)²` (within 3 ulp, overflowing to +∞ and
/// underflowing through the subnormals to 0 as libm does); NaN stays NaN.
#[inline(always)]
pub fn exp(x: F64x4) -> F64x4 {
    let far = x.abs().ge(F64x4::splat(708.39));
    if !F64x4::any(far | !x.is_finite()) {
        return F64x4(x.0.exp());
    }
    let half = F64x4(F64x4::select(far, x * F64x4::splat(0.5), x).0.exp());
    let near = F64x4::select(far, half * half, half);
    let inf = F64x4::splat(f64::INFINITY);
    let out = F64x4::select(x.ge(F64x4::splat(1420.0)), inf, near);
    let out = F64x4::select(x.le(F64x4::splat(-1500.0)), F64x4::splat(0.0), out);
    // NaN: every comparison above is false for it and `wide` gave 0.
    F64x4(x.0.is_nan().blend(x.0, out.0))
}

/// Natural logarithm, lane by lane: fdlibm's `__ieee754_log` (table-free):
/// `x = 2^k·(1 + f)` with `√2/2 < 1 + f < √2`, `s = f/(2 + f)`, and a
/// degree-14 polynomial in `s`, within 1 ulp. Its shortcuts for `|f| <
/// 2^-20` are left out: the general formula is as accurate there. Zero
/// gives −∞, a negative number or NaN gives NaN, +∞ gives +∞, subnormals
/// are scaled by 2^54 first.
#[inline(always)]
pub fn ln(x: F64x4) -> F64x4 {
    const LN2_HI: f64 = 6.93147180369123816490e-01;
    const LN2_LO: f64 = 1.90821492927058770002e-10;
    const LG: [f64; 7] = [
        6.666666666666735130e-01,
        3.999999999940941908e-01,
        2.857142874366239149e-01,
        2.222219843214978396e-01,
        1.818357216161805012e-01,
        1.531383769920937332e-01,
        1.479819860511658591e-01,
    ];
    let splat = F64x4::splat;
    let subnormal = x.lt(splat(f64::MIN_POSITIVE)) & x.gt(splat(0.0));
    let scaled = F64x4::select(subnormal, x * splat(18014398509481984.0), x);
    let u = bits(scaled.0);
    let high = u >> 32;
    // k: the unbiased exponent, less 54 for a scaled subnormal.
    let k0 = (high >> 20) - u64x4::splat(1023) - (bits(subnormal.0) & u64x4::splat(54));
    let hx = high & u64x4::splat(0x000f_ffff);
    // Past √2 the mantissa is halved and k raised: i is 0x100000 then.
    let i = (hx + u64x4::splat(0x95f64)) & u64x4::splat(0x0010_0000);
    let reduced = ((hx | (i ^ u64x4::splat(0x3ff0_0000))) << 32) | (u & u64x4::splat(0xffff_ffff));
    let k = k0 + (i >> 20);
    // k as a double: 1.5·2^52 + k has k in its low mantissa bits (wrapping
    // integer addition takes care of a negative k).
    let magic = 6755399441055744.0;
    let dk = F64x4(from_bits(k + bits(f64x4::splat(magic)))) - splat(magic);
    let f = F64x4(from_bits(reduced)) - splat(1.0);

    let s = f / (splat(2.0) + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (splat(LG[1]) + w * (splat(LG[3]) + w * splat(LG[5])));
    let t2 = z * (splat(LG[0]) + w * (splat(LG[2]) + w * (splat(LG[4]) + w * splat(LG[6]))));
    let r = t2 + t1;
    // fdlibm chooses between two forms by where the mantissa lies:
    // `(hx − 0x6147a) | (0x6b851 − hx) > 0` as 32-bit signed integers, that
    // is both differences non-negative (they cannot both be zero).
    let sign = u64x4::splat(1 << 63);
    let differences = (hx - u64x4::splat(0x6147a)) | (u64x4::splat(0x6b851) - hx);
    let negative: u64x4 = u64x4::cmp_eq(differences & sign, sign);
    let inner = Mask4(from_bits(!negative));
    let hfsq = splat(0.5) * f * f;
    let with_hfsq = dk * splat(LN2_HI) - ((hfsq - (s * (hfsq + r) + dk * splat(LN2_LO))) - f);
    let without = dk * splat(LN2_HI) - ((s * (f - r) - dk * splat(LN2_LO)) - f);
    let y = F64x4::select(inner, with_hfsq, without);

    let y = F64x4::select(x.lt(splat(0.0)), splat(f64::NAN), y);
    let y = F64x4::select(
        Mask4(x.0.cmp_eq(f64x4::splat(0.0))),
        splat(f64::NEG_INFINITY),
        y,
    );
    let y = F64x4::select(Mask4(x.0.cmp_eq(f64x4::splat(f64::INFINITY))), x, y);
    F64x4(x.0.is_nan().blend(x.0, y.0))
}
