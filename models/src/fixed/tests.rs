use super::*;
use proptest::prelude::*;
use proptest::test_runner::TestRunner;

/// num / den (den > 0) rounded by the definition of each mode: the nearest integers below and
/// above with their distances as exact rationals over den (numerators only).
fn expected_ratio(num: i128, den: i128, mode: Rounding) -> i128 {
    let lo = num.div_euclid(den);
    let d_lo = num - lo * den;
    let d_hi = (lo + 1) * den - num;
    match mode {
        Rounding::Truncate => lo,
        Rounding::HalfUp => {
            if d_hi <= d_lo {
                lo + 1
            } else {
                lo
            }
        }
        Rounding::HalfEven => {
            if d_hi < d_lo || (d_hi == d_lo && lo.rem_euclid(2) == 1) {
                lo + 1
            } else {
                lo
            }
        }
    }
}

/// raw / 2^k rounded by definition.
fn expected(raw: i128, k: u32, mode: Rounding) -> i128 {
    expected_ratio(raw, 1i128 << k, mode)
}

fn runner(seed: u8) -> TestRunner {
    crate::test_support::seeded_runner(seed, 4000)
}

#[test]
fn round_shift_matches_exact_rationals() {
    // Narrow and wide inputs (|raw| < 2^126), shifts on both sides of 64, and exact ties.
    let mut r = runner(1);
    r.run(
        &(
            any::<i128>(),
            2u32..128,
            1u32..127,
            0usize..3,
            any::<bool>(),
        ),
        |(raw, drop, k, m, tie)| {
            let mode = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven][m];
            let mut raw = raw >> drop;
            if tie {
                raw = (raw >> k << k) | (1i128 << (k - 1));
            }
            prop_assert_eq!(round_shift(raw, k, mode), expected(raw, k, mode));
            Ok(())
        },
    )
    .unwrap();
}

#[test]
fn ties_round_as_named() {
    // 2.5 → 2 (even), 3.5 → 4, −2.5 → −2 with half-even; half-up: 2.5 → 3, −2.5 → −2.
    let h = |x: i128| round_shift(x, 1, Rounding::HalfEven);
    assert_eq!((h(5), h(7), h(-5)), (2, 4, -2));
    let u = |x: i128| round_shift(x, 1, Rounding::HalfUp);
    assert_eq!((u(5), u(7), u(-5)), (3, 4, -2));
    let t = |x: i128| round_shift(x, 1, Rounding::Truncate);
    assert_eq!((t(5), t(-5)), (2, -3));
}

#[test]
fn saturation_and_wrap_are_counted() {
    let f = Format::new(3, 2, true); // raw range −32..=31
    let mut n = 0;
    assert_eq!(f.fit(40, &mut n), 31);
    assert_eq!(f.fit(-100, &mut n), -32);
    assert_eq!(f.fit(7, &mut n), 7);
    assert_eq!(n, 2);
    let w = f.with_overflow(Overflow::Wrap);
    // 6 bits two's complement: 40 = 0b101000 → −24.
    assert_eq!(w.fit(40, &mut n), -24);
    assert_eq!(n, 3);
    let u = Format::new(4, 0, false);
    assert_eq!(u.fit(-1, &mut n), 0);
    assert_eq!(u.with_overflow(Overflow::Wrap).fit(17, &mut n), 1);
}

#[test]
fn requantize_rounds_then_fits() {
    let f = Format::new(2, 4, false); // 0 ..= 63/16
    let mut n = 0;
    // 1.53125 = 49/32 at 5 frac bits → 24.5/16 → 24 (half-even) or 25 (half-up).
    assert_eq!(f.requantize(49, 5, &mut n), 24);
    assert_eq!(
        f.with_rounding(Rounding::HalfUp).requantize(49, 5, &mut n),
        25
    );
    // Widening is exact.
    assert_eq!(f.requantize(3, 1, &mut n), 24);
    assert_eq!(n, 0);
    // 5.0 does not fit 2 integer bits.
    assert_eq!(f.requantize(5, 0, &mut n), 63);
    assert_eq!(n, 1);
}

#[test]
fn validation_names_the_field_and_range() {
    let e = Format::new(10, 70, true).validate().unwrap_err();
    assert_eq!(e.key, "frac_bits");
    assert!(
        e.message.contains("70") && e.message.contains("0..=62"),
        "{e}"
    );
    assert_eq!(e.within("lod.lambda").key, "lod.lambda.frac_bits");
    // The sum is a problem of the format as a whole: the format's own key.
    let e = Format::new(40, 30, true).validate().unwrap_err();
    assert_eq!(e.key, "");
    assert!(e.message.contains("int_bits + frac_bits = 70"), "{e}");
    assert_eq!(e.within("sampler.color").key, "sampler.color");
    assert!(Format::new(0, 0, false).validate().is_err());
    assert!(Format::new(0, 1, false).validate().is_ok());
    assert!(Format::new(30, 32, true).validate().is_ok());
}

#[test]
fn from_f32_is_exact_rounding_of_the_value() {
    let mut r = runner(2);
    r.run(&(any::<f32>(), 0u32..40, 0usize..3), |(x, frac, m)| {
        prop_assume!(x.is_finite());
        let mode = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven][m];
        let f = Format::new(62 - frac, frac, true).with_rounding(mode);
        let mut n = 0;
        let got = from_f32(&f, x, &mut n);
        // The exact value x·2^frac as a rational p / 2^k (f32 values are dyadic).
        let scaled = x as f64 * (frac as f64).exp2();
        if scaled.abs() < 2f64.powi(61) {
            // f64 holds x·2^frac exactly; its integer neighbours bracket the rounding.
            let lo = scaled.floor();
            let want = match mode {
                Rounding::Truncate => lo,
                Rounding::HalfUp => (scaled + 0.5).floor(),
                Rounding::HalfEven => scaled.round_ties_even(),
            };
            prop_assert_eq!(got as f64, want);
            prop_assert_eq!(n, 0);
        }
        Ok(())
    })
    .unwrap();
}

#[test]
fn from_f32_handles_non_finite_inputs() {
    let f = Format::new(4, 4, true);
    let mut n = 0;
    assert_eq!(from_f32(&f, f32::NAN, &mut n), 0);
    assert_eq!(from_f32(&f, f32::INFINITY, &mut n), f.max_raw());
    assert_eq!(from_f32(&f, f32::NEG_INFINITY, &mut n), f.min_raw());
    assert_eq!(from_f32(&f, 1e30, &mut n), f.max_raw());
    assert_eq!(n, 4);
    assert_eq!(from_f32(&f, 1e-30, &mut n), 0);
}

#[test]
fn div_round_matches_exact_rationals() {
    let mut r = runner(5);
    // Numerators and denominators on both sides of the 64-bit fast path: small ones, ones
    // near i64's limits (where 2·r would overflow an i64) and 128-bit ones.
    let num = prop_oneof![
        any::<i64>().prop_map(|x| x as i128),
        (i64::MAX - 4..=i64::MAX).prop_map(|x| x as i128),
        (i64::MIN..i64::MIN + 4).prop_map(|x| x as i128),
        any::<i64>().prop_map(|x| (x as i128) << 40),
    ];
    let den = prop_oneof![
        1i128..1000,
        (i64::MAX / 2 - 2..=i64::MAX / 2 + 2).prop_map(|x| x as i128),
        (i64::MAX - 4..=i64::MAX).prop_map(|x| x as i128),
        (1i128 << 62..1i128 << 90),
    ];
    r.run(
        &(num, den, 0usize..3, any::<bool>()),
        |(num, den, m, tie)| {
            let mode = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven][m];
            // Half the cases moved onto (or next to, for an odd den) a tie.
            let num = if tie {
                num.div_euclid(den) * den + den / 2
            } else {
                num
            };
            let got = div_round(num, den, mode);
            // The definition, and the shift-based rounding when den is a power of two.
            let want = expected_ratio(num, den, mode);
            prop_assert_eq!(got, want);
            if (den as u128).is_power_of_two() {
                prop_assert_eq!(got, round_shift(num, den.trailing_zeros(), mode));
            }
            Ok(())
        },
    )
    .unwrap();
}

#[test]
fn round_shift_i64_matches_the_i128_version() {
    let mut r = runner(6);
    r.run(
        &(-(1i64 << 61)..(1i64 << 61), 0u32..62, 0usize..3),
        |(raw, k, m)| {
            let mode = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven][m];
            prop_assert_eq!(
                round_shift_i64(raw, k, mode) as i128,
                round_shift(raw as i128, k, mode)
            );
            Ok(())
        },
    )
    .unwrap();
}
