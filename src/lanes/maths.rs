//! sin/cos, exp, ln, erf, asin and atan2, written once over [`Real`].
//!
//! Every lane type runs this same code, built only from operations that
//! are exact or correctly rounded lane by lane (the four operations, fused
//! multiply-add, `sqrt`, rounding to an integer, comparisons and selection,
//! and exponent/mantissa bit surgery). So a flight computes the same bits
//! whether it flies alone in an `f64` or in a lane of an [`F64x4`]: that
//! is what lets the batched loop agree with the scalar one exactly, where
//! functions that merely agreed to an ulp gave sign-switching flights that
//! drifted apart by 1e-8 in 8 s.
//!
//! The algorithms: sin/cos, asin and atan2 are Agner Fog's vector class
//! library's (Cephes' polynomials), as the `wide` crate has them; exp is
//! theirs too, with libm's behaviour past ±708 added; ln is fdlibm's
//! `__ieee754_log`; erf is fdlibm's (musl's, `libm::erf`'s) with its
//! branches as masks. Each is tested against libm over its whole used
//! range (`lanes::tests`): 1 ulp for sin, cos, exp, ln and erf, 2 for asin
//! and atan2.
//!
//! [`F64x4`]: super::F64x4

// The coefficients are written as their sources print them, digit for
// digit, so that they can be checked there.
#![allow(clippy::excessive_precision)]

use super::Real;

#[inline(always)]
fn c<R: Real>(v: f64) -> R {
    R::splat(v)
}

/// `c0 + c1·x + … + c4·x⁴`, in `wide`'s (Estrin) order.
#[inline(always)]
fn poly4<R: Real>(x: R, k: [f64; 5]) -> R {
    let x2 = x * x;
    let x4 = x2 * x2;
    c::<R>(k[3])
        .mul_add(x, c(k[2]))
        .mul_add(x2, c::<R>(k[1]).mul_add(x, c(k[0])))
        + c::<R>(k[4]) * x4
}

/// `c0 + c1·x + … + c5·x⁵`, in `wide`'s order.
#[inline(always)]
fn poly5<R: Real>(x: R, k: [f64; 6]) -> R {
    let x2 = x * x;
    let x4 = x2 * x2;
    c::<R>(k[3]).mul_add(x, c(k[2])).mul_add(
        x2,
        c::<R>(k[5])
            .mul_add(x, c(k[4]))
            .mul_add(x4, c::<R>(k[1]).mul_add(x, c(k[0]))),
    )
}

/// `c0 + c1·x + … + c4·x⁴ + x⁵` (monic), in `wide`'s order.
#[inline(always)]
fn poly5_monic<R: Real>(x: R, k: [f64; 5]) -> R {
    let x2 = x * x;
    let x4 = x2 * x2;
    x2.mul_add(
        x.mul_add(c(k[3]), c(k[2])),
        x4.mul_add(c::<R>(k[4]) + x, x.mul_add(c(k[1]), c(k[0]))),
    )
}

/// `p[0] + s·(p[1] + s·(… + s·p[n−1]))`: libm's Horner order, plain
/// products and sums (fdlibm's erf and log are written so).
#[inline(always)]
fn horner<R: Real>(s: R, p: &[f64]) -> R {
    let (last, rest) = p.split_last().expect("a polynomial has a coefficient");
    rest.iter()
        .rev()
        .fold(c::<R>(*last), |acc, k| c::<R>(*k) + s * acc)
}

/// `v`, negated where `negative` holds (a sign flip: exact).
#[inline(always)]
fn flip<R: Real>(negative: R::Mask, v: R) -> R {
    R::select(negative, -v, v)
}

/// `(sin x, cos x)`: reduction by π/2 in three parts (Cody–Waite) with the
/// quadrant rounded to nearest, then degree-11/12 polynomials on
/// `[−π/4, π/4]`. Past `2^55·π/2` the reduction has no bits left, and the
/// answer is (0, 1), as in the vector class library.
#[inline(always)]
pub fn sin_cos<R: Real>(x: R) -> (R, R) {
    const SIN: [f64; 6] = [
        -1.66666666666666307295E-1,
        8.33333333332211858878E-3,
        -1.98412698295895385996E-4,
        2.75573136213857245213E-6,
        -2.50507477628578072866E-8,
        1.58962301576546568060E-10,
    ];
    const COS: [f64; 6] = [
        4.16666666666665929218E-2,
        -1.38888888888730564116E-3,
        2.48015872888517045348E-5,
        -2.75573141792967388112E-7,
        2.08757008419747316778E-9,
        -1.13585365213876817300E-11,
    ];
    const DP1: f64 = 7.853981554508209228515625E-1 * 2.;
    const DP2: f64 = 7.94662735614792836714E-9 * 2.;
    const DP3: f64 = 3.06161699786838294307E-17 * 2.;

    let xa = x.abs();
    let q = (xa * c(2.0 / std::f64::consts::PI)).round();
    let r = (-q).mul_add(c(DP3), (-q).mul_add(c(DP2), (-q).mul_add(c(DP1), xa)));
    let r2 = r * r;
    let s = (r * r2).mul_add(poly5(r2, SIN), r);
    let cos = (r2 * r2).mul_add(poly5(r2, COS), (-r2).mul_add(c(0.5), c(1.0)));

    // The quadrant, modulo 4, from the rounded q (exact below 2^53).
    let quadrant = |v: R| v - c::<R>(4.0) * (v * c(0.25)).floor();
    let q4 = quadrant(q);
    let swap = (q4 - c::<R>(2.0) * (q4 * c(0.5)).floor()).gt(c(0.5));
    let overflow = q.gt(c(36028797018963968.0)) & xa.is_finite();
    let (s, cos) = (
        R::select(overflow, c(0.0), s),
        R::select(overflow, c(1.0), cos),
    );
    let sin = flip(
        q4.ge(c(2.0)) ^ x.is_sign_negative(),
        R::select(swap, cos, s),
    );
    let cos = flip(quadrant(q + c(1.0)).ge(c(2.0)), R::select(swap, s, cos));
    (sin, cos)
}

/// eˣ: `x = r·ln 2 + f` with `r` rounded to nearest and `ln 2` in two
/// parts, `e^f` by its Taylor series to degree 13 (|f| ≤ ln 2/2), scaled by
/// `2^r`. Past ±708.39 `exp(x/2)²`, within 3 ulp, overflowing to +∞ from
/// 710 and underflowing through the subnormals to 0 below −746 as libm
/// does; NaN stays NaN.
#[inline(always)]
pub fn exp<R: Real>(x: R) -> R {
    let far = x.abs().ge(c(708.39));
    let inner = R::select(far, x * c(0.5), x);
    let r = (inner * c(std::f64::consts::LOG2_E)).round();
    let f = (-r).mul_add(c(0.693145751953125), inner);
    let f = (-r).mul_add(c(1.42860682030941723212E-6), f);
    // f + f²/2 + … + f¹³/13!, in wide's order.
    let taylor = {
        const INV_FACTORIAL: [f64; 14] = [
            1.0,
            1.0,
            1.0 / 2.0,
            1.0 / 6.0,
            1.0 / 24.0,
            1.0 / 120.0,
            1.0 / 720.0,
            1.0 / 5040.0,
            1.0 / 40320.0,
            1.0 / 362880.0,
            1.0 / 3628800.0,
            1.0 / 39916800.0,
            1.0 / 479001600.0,
            1.0 / 6227020800.0,
        ];
        let k = |n: usize| c::<R>(INV_FACTORIAL[n]);
        let f2 = f * f;
        let f4 = f2 * f2;
        let f8 = f4 * f4;
        f8.mul_add(
            f4.mul_add(
                f.mul_add(k(13), k(12)),
                f2.mul_add(f.mul_add(k(11), k(10)), f.mul_add(k(9), k(8))),
            ),
            f4.mul_add(
                f2.mul_add(f.mul_add(k(7), k(6)), f.mul_add(k(5), k(4))),
                f2.mul_add(f.mul_add(k(3), k(2)), f),
            ),
        )
    };
    let z = (taylor + c(1.0)) * R::pow2n(r);
    if !R::any(far | !x.is_finite()) {
        return z;
    }
    let z = R::select(far, z * z, z);
    let z = R::select(x.ge(c(710.0)), c(f64::INFINITY), z);
    let z = R::select(x.le(c(-746.0)), c(0.0), z);
    R::select(x.is_nan(), x, z)
}

/// Natural logarithm: fdlibm's `__ieee754_log`, table-free. `x = 2^k·(1 +
/// f)` with `√2/2 < 1 + f < √2`, `s = f/(2 + f)`, a degree-14 polynomial
/// in `s`. fdlibm's shortcuts for `|f| < 2^-20` are left out: its general
/// formula is as accurate there. Its mantissa tests on the high word are
/// written as comparisons of the mantissa with the doubles at those words.
/// Zero gives −∞, a negative number or NaN gives NaN, +∞ gives +∞;
/// subnormals are scaled by 2^54 first.
#[inline(always)]
pub fn ln<R: Real>(x: R) -> R {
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
    let word = |high: u64| c::<R>(f64::from_bits(high << 32));
    let subnormal = x.lt(c(f64::MIN_POSITIVE)) & x.gt(c(0.0));
    let scaled = R::select(subnormal, x * c(18014398509481984.0), x);
    let m = scaled.mantissa();
    // fdlibm: `(hx + 0x95f64) & 0x100000`: the mantissa is past √2.
    let past = m.ge(word(0x3ff6_a09c));
    let k =
        scaled.exponent() - R::select(subnormal, c(54.0), c(0.0)) + R::select(past, c(1.0), c(0.0));
    let f = R::select(past, m * c(0.5), m) - c(1.0);

    let s = f / (c::<R>(2.0) + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * horner(w, &[LG[1], LG[3], LG[5]]);
    let t2 = z * horner(w, &[LG[0], LG[2], LG[4], LG[6]]);
    let r = t2 + t1;
    // fdlibm: `(hx − 0x6147a) | (0x6b851 − hx) > 0`.
    let inner = m.ge(word(0x3ff6_147a)) & m.lt(word(0x3ff6_b852));
    let hfsq = c::<R>(0.5) * f * f;
    let (hi, lo) = (k * c(LN2_HI), k * c(LN2_LO));
    let y = R::select(
        inner,
        hi - ((hfsq - (s * (hfsq + r) + lo)) - f),
        hi - ((s * (f - r) - lo) - f),
    );

    let y = R::select(x.lt(c(0.0)), c(f64::NAN), y);
    let y = R::select(x.equal(c(0.0)), c(f64::NEG_INFINITY), y);
    let y = R::select(x.equal(c(f64::INFINITY)), x, y);
    R::select(x.is_nan(), x, y)
}

/// erf: fdlibm's piecewise rational approximations on |x| < 0.84375,
/// < 1.25, < 1/0.35, < 6 and beyond, each computed only when some lane
/// needs it and blended by mask, with fdlibm's coefficients and order of
/// operations.
#[inline(always)]
pub fn erf<R: Real>(x: R) -> R {
    let one = c::<R>(1.0);
    let a = x.abs();
    let mut y = c::<R>(f64::NAN);

    // |x| < 0.84375: x + x·R(x²)/S(x²); below 2^-28, fdlibm's underflow-safe form.
    let small = a.lt(c(0.84375));
    if R::any(small) {
        let z = x * x;
        let r = horner(
            z,
            &[
                1.28379167095512558561e-01,
                -3.25042107247001499370e-01,
                -2.84817495755985104766e-02,
                -5.77027029648944159157e-03,
                -2.37630166566501626084e-05,
            ],
        );
        let s = one
            + z * horner(
                z,
                &[
                    3.97917223959155352819e-01,
                    6.50222499887672944485e-02,
                    5.08130628187576562776e-03,
                    1.32494738004321644526e-04,
                    -3.96022827877536812320e-06,
                ],
            );
        let near = x + x * (r / s);
        let tiny = c::<R>(0.125) * (c::<R>(8.0) * x + c::<R>(1.02703333676410069053e+00) * x);
        let v = R::select(a.lt(c(f64::from_bits(0x3e30_0000_0000_0000))), tiny, near);
        y = R::select(small, v, y);
    }

    // 0.84375 <= |x| < 1.25: erx + P(s)/Q(s) with s = |x| − 1.
    let middle = a.ge(c(0.84375)) & a.lt(c(1.25));
    if R::any(middle) {
        let s = a - one;
        let p = horner(
            s,
            &[
                -2.36211856075265944077e-03,
                4.14856118683748331666e-01,
                -3.72207876035701323847e-01,
                3.18346619901161753674e-01,
                -1.10894694282396677476e-01,
                3.54783043256182359371e-02,
                -2.16637559486879084300e-03,
            ],
        );
        let q = one
            + s * horner(
                s,
                &[
                    1.06420880400844228286e-01,
                    5.40397917702171048937e-01,
                    7.18286544141962662868e-02,
                    1.26171219808761642112e-01,
                    1.36370839120290507362e-02,
                    1.19844998467991074170e-02,
                ],
            );
        let erfc = one - c(8.45062911510467529297e-01) - p / q;
        y = R::select(middle, flip(x.is_sign_negative(), one - erfc), y);
    }

    // 1.25 <= |x| < 6: 1 − exp(−z² − 0.5625)·exp((z − |x|)(z + |x|) + R/S)/|x|,
    // z being |x| with the low 32 bits of its mantissa cleared. Below
    // 1/0.35 one pair of rational functions, above it another, one term
    // shorter: written with a zero term, which changes no bit (c + s·0 = c).
    let tail = a.ge(c(1.25)) & a.lt(c(6.0));
    if R::any(tail) {
        let s = one / (a * a);
        let near = a.lt(c(f64::from_bits(0x4006_db6d_0000_0000)));
        let pick = |ra: [f64; 8], rb: [f64; 8]| -> [R; 8] {
            std::array::from_fn(|i| R::select(near, c(ra[i]), c(rb[i])))
        };
        let rational = |p: [R; 8]| p.iter().rev().fold(c::<R>(0.0), |acc, k| *k + s * acc);
        let r = rational(pick(
            [
                -9.86494403484714822705e-03,
                -6.93858572707181764372e-01,
                -1.05586262253232909814e+01,
                -6.23753324503260060396e+01,
                -1.62396669462573470355e+02,
                -1.84605092906711035994e+02,
                -8.12874355063065934246e+01,
                -9.81432934416914548592e+00,
            ],
            [
                -9.86494292470009928597e-03,
                -7.99283237680523006574e-01,
                -1.77579549177547519889e+01,
                -1.60636384855821916062e+02,
                -6.37566443368389627722e+02,
                -1.02509513161107724954e+03,
                -4.83519191608651397019e+02,
                0.0,
            ],
        ));
        let big_s = one
            + s * rational(pick(
                [
                    1.96512716674392571292e+01,
                    1.37657754143519042600e+02,
                    4.34565877475229228821e+02,
                    6.45387271733267880336e+02,
                    4.29008140027567833386e+02,
                    1.08635005541779435134e+02,
                    6.57024977031928170135e+00,
                    -6.04244152148580987438e-02,
                ],
                [
                    3.03380607434824582924e+01,
                    3.25792512996573918826e+02,
                    1.53672958608443695994e+03,
                    3.19985821950859553908e+03,
                    2.55305040643316442583e+03,
                    4.74528541206955367215e+02,
                    -2.24409524465858183362e+01,
                    0.0,
                ],
            ));
        let z = a.clear_low_word();
        let erfc = exp(-z * z - c(0.5625)) * exp((z - a) * (z + a) + r / big_s) / a;
        y = R::select(tail, flip(x.is_sign_negative(), one - erfc), y);
    }

    // |x| >= 6 (infinity included): ±(1 − 2^-1022), which rounds to ±1.
    let flat = a.ge(c(6.0));
    let top = one - c(f64::from_bits(0x0010_0000_0000_0000));
    // NaN stays NaN: no mask above holds for it, and y started as NaN.
    R::select(flat, flip(x.is_sign_negative(), top), y)
}

/// arcsin: rational approximations of Cephes on |x| < 0.625 and, through
/// `asin x = π/2 − 2·asin(√((1 − x)/2))`, above.
#[inline(always)]
pub fn asin<R: Real>(x: R) -> R {
    const R_: [f64; 5] = [
        2.853665548261061424989E1,
        -2.556901049652824852289E1,
        6.968710824104713396794E0,
        -5.634242780008963776856E-1,
        2.967721961301243206100E-3,
    ];
    const S_: [f64; 4] = [
        3.424398657913078477438E2,
        -3.838770957603691357202E2,
        1.470656354026814941758E2,
        -2.194779531642920639778E1,
    ];
    const P_: [f64; 6] = [
        -8.198089802484824371615E0,
        1.956261983317594739197E1,
        -1.626247967210700244449E1,
        5.444622390564711410273E0,
        -6.019598008014123785661E-1,
        4.253011369004428248960E-3,
    ];
    const Q_: [f64; 5] = [
        -4.918853881490881290097E1,
        1.395105614657485689735E2,
        -1.471791292232726029859E2,
        7.049610280856842141659E1,
        -1.474091372988853791896E1,
    ];
    let xa = x.abs();
    let big = xa.ge(c(0.625));
    let x1 = R::select(big, c::<R>(1.0) - xa, xa * xa);
    let x2 = x1 * x1;
    let x3 = x2 * x1;
    let x4 = x2 * x2;
    let x5 = x4 * x1;
    let (mut v, mut w) = (c::<R>(0.0), c::<R>(0.0));
    if R::any(big) {
        let rx = x3.mul_add(c(R_[3]), x2 * c(R_[2]))
            + x4.mul_add(c(R_[4]), x1.mul_add(c(R_[1]), c(R_[0])));
        let sx = x3.mul_add(c(S_[3]), x4) + x2.mul_add(c(S_[2]), x1.mul_add(c(S_[1]), c(S_[0])));
        v = rx;
        w = sx;
    }
    if !R::all(big) {
        let px = x3.mul_add(c(P_[3]), c(P_[0]))
            + x4.mul_add(c(P_[4]), x1 * c(P_[1]))
            + x5.mul_add(c(P_[5]), x2 * c(P_[2]));
        let qx = x4.mul_add(c(Q_[4]), x5)
            + x3.mul_add(c(Q_[3]), x1 * c(Q_[1]))
            + x2.mul_add(c(Q_[2]), c(Q_[0]));
        v = R::select(big, v, px);
        w = R::select(big, w, qx);
    }
    let y1 = v / w * x1;
    let far = {
        let xb = (x1 + x1).sqrt();
        c::<R>(std::f64::consts::FRAC_PI_2) - xb.mul_add(y1, xb)
    };
    let near = xa.mul_add(y1, xa);
    flip(x.is_sign_negative(), R::select(big, far, near))
}

/// The angle of the point `(x, y)`, in (−π, π]: the first octant by
/// swapping and taking absolute values, then Cephes' atan on three ranges
/// of `t = y/x`, then back. Signed zeros and infinities as `f64::atan2`.
#[inline(always)]
pub fn atan2<R: Real>(y: R, x: R) -> R {
    const P: [f64; 5] = [
        -6.485021904942025371773E1,
        -1.228866684490136173410E2,
        -7.500855792314704667340E1,
        -1.615753718733365076637E1,
        -8.750608600031904122785E-1,
    ];
    const Q: [f64; 5] = [
        1.945506571482613964425E2,
        4.853903996359136964868E2,
        4.328810604912902668951E2,
        1.650270098316988542046E2,
        2.485846490142306297962E1,
    ];
    const MORE_BITS: f64 = 6.123233995736765886130E-17;
    let (x1, y1) = (x.abs(), y.abs());
    let swap = y1.gt(x1);
    let mut x2 = R::select(swap, y1, x1);
    let mut y2 = R::select(swap, x1, y1);
    // Both infinite: the ratio of two ones, as the octant's diagonal.
    let both_infinite = !x.is_finite() & !x.is_nan() & !y.is_finite() & !y.is_nan();
    if R::any(both_infinite) {
        x2 = R::select(both_infinite, c(1.0), x2);
        y2 = R::select(both_infinite, c(1.0), y2);
    }
    let t = y2 / x2;
    let not_big = t.le(c(std::f64::consts::SQRT_2 + 1.0));
    let not_small = t.ge(c(0.66));
    let zero = c::<R>(0.0);
    let s = R::select(
        not_small,
        R::select(
            not_big,
            c(std::f64::consts::FRAC_PI_4),
            c(std::f64::consts::FRAC_PI_2),
        ),
        zero,
    );
    let fac = R::select(
        not_small,
        R::select(not_big, c(MORE_BITS * 0.5), c(MORE_BITS)),
        zero,
    );
    // small: z = t; medium: (t − 1)/(t + 1); big: −1/t.
    let a = R::select(not_big, t, zero);
    let a = R::select(not_small, a - c(1.0), a);
    let b = R::select(not_big, c(1.0), zero);
    let b = R::select(not_small, b + t, b);
    let z = a / b;
    let zz = z * z;
    let re = (poly4(zz, P) / poly5_monic(zz, Q)).mul_add(z * zz, z) + (s + fac);
    let re = R::select(swap, c::<R>(std::f64::consts::FRAC_PI_2) - re, re);
    let re = R::select(x.equal(zero) & y.equal(zero), zero, re);
    let re = R::select(x.is_sign_negative(), c::<R>(std::f64::consts::PI) - re, re);
    flip(y.is_sign_negative(), re)
}
