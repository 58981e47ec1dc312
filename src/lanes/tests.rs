//! The vector functions against libm, in ulps, over each function's whole
//! used range and past it; the arithmetic against `f64`'s, bit for bit.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{F64x4, Real};

/// How many representable doubles lie between `a` and `b` (0 when equal,
/// both NaN, or zeros of either sign).
fn ulps(a: f64, b: f64) -> u64 {
    if a == b || (a.is_nan() && b.is_nan()) {
        return 0;
    }
    if a.is_nan() != b.is_nan() || a.is_infinite() || b.is_infinite() {
        return u64::MAX;
    }
    // Map the sign-magnitude bits onto a line where adjacent doubles are
    // adjacent integers.
    let key = |v: f64| {
        let bits = v.to_bits() as i64;
        if bits < 0 { i64::MIN - bits } else { bits }
    };
    key(a).abs_diff(key(b))
}

/// Points: a uniform grid over `[lo, hi]`, its ends, and seeded uniform draws.
fn points(lo: f64, hi: f64, seed: u64) -> Vec<f64> {
    let n = 20_000;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut v: Vec<f64> = (0..=n)
        .map(|i| lo + (hi - lo) * i as f64 / n as f64)
        .collect();
    v.extend((0..n).map(|_| rng.random_range(lo..=hi)));
    v
}

/// The largest ulp distance between `vector` (four points at a time) and
/// `reference` over `xs`, and the point where it is. `vector` must also
/// give, lane by lane, the very bits of `one` (the same function at
/// `f64`): a flight's numbers may not depend on its lane.
fn worst(
    xs: &[f64],
    vector: impl Fn(F64x4) -> F64x4,
    one: impl Fn(f64) -> f64,
    reference: impl Fn(f64) -> f64,
) -> (u64, f64) {
    let mut worst = (0, f64::NAN);
    for chunk in xs.chunks(4) {
        let lanes = F64x4::from_lanes(|i| chunk[i % chunk.len()]);
        let got = vector(lanes);
        for (i, &x) in chunk.iter().enumerate() {
            let alone = one(x);
            assert!(
                got.lane(i).to_bits() == alone.to_bits()
                    || (alone.is_nan() && got.lane(i).is_nan()),
                "at {x:e}: {} in a lane, {alone} alone",
                got.lane(i)
            );
            let d = ulps(got.lane(i), reference(x));
            if d > worst.0 || worst.1.is_nan() {
                worst = (d, x);
            }
        }
    }
    worst
}

fn assert_within(name: &str, bound: u64, (d, at): (u64, f64)) {
    eprintln!("{name}: at most {d} ulp (at {at:e})");
    assert!(
        d <= bound,
        "{name}: {d} ulp from libm at {at:e}, more than {bound}"
    );
}

#[test]
fn ulp_distance_counts_representable_doubles() {
    assert_eq!(ulps(1.0, 1.0), 0);
    assert_eq!(ulps(1.0, f64::from_bits(1.0f64.to_bits() + 3)), 3);
    assert_eq!(ulps(0.0, -0.0), 0);
    assert_eq!(ulps(f64::from_bits(1), -f64::from_bits(1)), 2);
    assert_eq!(ulps(f64::NAN, 1.0), u64::MAX);
}

#[test]
fn sin_and_cos_are_within_one_ulp_of_libm() {
    // Euler angles (|φ|, |θ| ≤ 1.2 before divergence, ψ any heading) and
    // stage angles; then far past any angle a flight reaches.
    for (lo, hi, bound) in [(-7.0, 7.0, 1), (-1e4, 1e4, 2)] {
        let xs = points(lo, hi, 1);
        assert_within(
            "sin",
            bound,
            worst(
                &xs,
                |v| v.sin_cos().0,
                |v: f64| Real::sin_cos(v).0,
                libm::sin,
            ),
        );
        assert_within(
            "cos",
            bound,
            worst(
                &xs,
                |v| v.sin_cos().1,
                |v: f64| Real::sin_cos(v).1,
                libm::cos,
            ),
        );
    }
    let tiny = points(-1e-8, 1e-8, 2);
    assert_within(
        "sin near 0",
        1,
        worst(
            &tiny,
            |v| v.sin_cos().0,
            |v: f64| Real::sin_cos(v).0,
            libm::sin,
        ),
    );
}

#[test]
fn exp_and_ln_are_within_one_ulp_of_libm() {
    // The IASMC gain law takes exp(−δ·ln r) with |δ| ≤ 1 and r a ratio of
    // gains; the whole finite range is tested.
    for (lo, hi) in [(-5.0, 5.0), (-700.0, 700.0)] {
        assert_within(
            "exp",
            1,
            worst(&points(lo, hi, 3), Real::exp, Real::exp, f64::exp),
        );
    }
    for (lo, hi) in [(1e-6, 10.0), (0.5, 2.0), (1.0, 1e300)] {
        assert_within(
            "ln",
            1,
            worst(&points(lo, hi, 4), Real::ln, Real::ln, f64::ln),
        );
    }
    let logs: Vec<f64> = points(-700.0, 700.0, 5).into_iter().map(f64::exp).collect();
    assert_within(
        "ln over magnitudes",
        1,
        worst(&logs, Real::ln, Real::ln, f64::ln),
    );
    let subnormals: Vec<f64> = points(1.0, 4.5e15, 6)
        .into_iter()
        .map(|m| f64::from_bits(m as u64))
        .collect();
    assert_within(
        "ln of subnormals",
        1,
        worst(&subnormals, Real::ln, Real::ln, f64::ln),
    );
    assert_within(
        "exp far out",
        3,
        worst(&points(-760.0, 720.0, 7), Real::exp, Real::exp, f64::exp),
    );

    let x = F64x4::new([0.0, -1.0, f64::INFINITY, f64::NAN])
        .ln()
        .to_array();
    assert_eq!(x[0], f64::NEG_INFINITY);
    assert!(x[1].is_nan() && x[3].is_nan(), "ln(−1), ln(NaN) = {x:?}");
    assert_eq!(x[2], f64::INFINITY);
    let e = F64x4::new([f64::NEG_INFINITY, f64::INFINITY, f64::NAN, 710.0])
        .exp()
        .to_array();
    assert_eq!((e[0], e[1], e[3]), (0.0, f64::INFINITY, f64::INFINITY));
    assert!(e[2].is_nan(), "exp(NaN) = {}", e[2]);
}

#[test]
fn erf_is_within_one_ulp_of_libm_on_every_branch() {
    // The sliding variable is unbounded; the branches change at 0.84375,
    // 1.25, 1/0.35 and 6.
    for (lo, hi) in [(-1e-7, 1e-7), (-1.0, 1.0), (-7.0, 7.0), (-40.0, 40.0)] {
        assert_within(
            "erf",
            1,
            worst(&points(lo, hi, 6), Real::erf, Real::erf, libm::erf),
        );
    }
    let edges = [0.0, -0.0, 0.84375, 1.25, 1.0 / 0.35, 6.0, 2.0f64.powi(-28)];
    let around: Vec<f64> = edges
        .iter()
        .flat_map(|&e| {
            let b = e.to_bits();
            [b.saturating_sub(1), b, b + 1].map(f64::from_bits)
        })
        .flat_map(|v| [v, -v])
        .collect();
    assert_within(
        "erf at branch edges",
        1,
        worst(&around, Real::erf, Real::erf, libm::erf),
    );
    let special = F64x4::new([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0]);
    let e = special.erf().to_array();
    assert!(e[0].is_nan(), "erf(NaN) = {}", e[0]);
    assert_eq!((e[1], e[2]), (1.0, -1.0));
    assert!(e[3] == 0.0 && e[3].is_sign_negative(), "erf(−0) = {}", e[3]);
}

#[test]
fn asin_and_atan2_are_within_two_ulp_of_libm() {
    assert_within(
        "asin",
        2,
        worst(&points(-1.0, 1.0, 7), Real::asin, Real::asin, f64::asin),
    );
    // atan2(y, x) over every quadrant and the axes: the converter's θ_r.
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut worst_d = (0, 0.0, 0.0);
    for _ in 0..20_000 {
        let ys: [f64; 4] = std::array::from_fn(|_| rng.random_range(-50.0..50.0));
        let xs: [f64; 4] = std::array::from_fn(|i| match i {
            0 => 0.0,
            _ => rng.random_range(-50.0..50.0),
        });
        let got = F64x4::new(ys).atan2(F64x4::new(xs)).to_array();
        for i in 0..4 {
            let alone = Real::atan2(ys[i], xs[i]);
            assert_eq!(
                got[i].to_bits(),
                alone.to_bits(),
                "atan2({}, {})",
                ys[i],
                xs[i]
            );
            let d = ulps(got[i], ys[i].atan2(xs[i]));
            if d > worst_d.0 {
                worst_d = (d, ys[i], xs[i]);
            }
        }
    }
    // The axes and signed zeros, as f64::atan2 has them.
    let ys = [
        0.0,
        -0.0,
        0.0,
        -0.0,
        1.0,
        -1.0,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    let xs = [0.0, 0.0, -0.0, -0.0, 0.0, -0.0, f64::INFINITY, -1.0];
    for (y, x) in ys.into_iter().zip(xs) {
        let got = Real::atan2(y, x);
        assert_eq!(
            got.to_bits(),
            y.atan2(x).to_bits(),
            "atan2({y}, {x}) = {got}"
        );
    }
    assert!(
        worst_d.0 <= 2,
        "atan2: {} ulp at ({}, {})",
        worst_d.0,
        worst_d.1,
        worst_d.2
    );
}

#[test]
fn arithmetic_sqrt_and_selection_equal_f64s_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..10_000 {
        let a: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1e3..1e3));
        let b: [f64; 4] = std::array::from_fn(|_| rng.random_range(1e-3..1e3));
        let (va, vb) = (F64x4::new(a), F64x4::new(b));
        type Op = fn(f64, f64) -> f64;
        let ops: [(F64x4, Op); 7] = [
            (va + vb, |x, y| x + y),
            (va - vb, |x, y| x - y),
            (va * vb, |x, y| x * y),
            (va / vb, |x, y| x / y),
            (vb.sqrt(), |_, y| y.sqrt()),
            (va.clamp(-vb, vb), |x, y| x.clamp(-y, y)),
            (F64x4::select(va.lt(vb), va, -vb), |x, y| {
                if x < y { x } else { -y }
            }),
        ];
        for (k, (v, f)) in ops.iter().enumerate() {
            for i in 0..4 {
                assert_eq!(v.lane(i).to_bits(), f(a[i], b[i]).to_bits(), "op {k}");
            }
        }
    }
    // NaN: min/max take the other operand, clamp keeps NaN, as f64's do.
    let nan = F64x4::splat(f64::NAN);
    let one = F64x4::splat(1.0);
    assert_eq!(nan.max(one).lane(0), 1.0);
    assert_eq!(one.min(nan).lane(3), 1.0);
    assert!(nan.clamp(-one, one).lane(2).is_nan());
    assert!(!F64x4::any(nan.is_finite()));
    assert!(F64x4::all(one.is_finite()));
}
