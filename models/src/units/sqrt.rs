//! Square-root unit: exact `floor(√x)` (a seed ROM and Newton steps from above, the last unit
//! decided by a multiply), and an exactly rounded `√(num/den)` built on it (the remainder
//! decides the rounding, as a hardware square-root/divide unit's final remainder test does).

use crate::fixed::{Format, Rounding};

/// `floor(√x)` by restoring digit-by-digit steps, for the tables (compile time).
const fn isqrt_digits(x: u128) -> u128 {
    let (mut rem, mut root) = (x, 0u128);
    let mut bit = 1u128 << 126;
    while bit != 0 {
        if rem >= root + bit {
            rem -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    root
}

/// `floor(√i)` for i < 256: small inputs directly.
const SMALL: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = isqrt_digits(i as u128) as u8;
        i += 1;
    }
    t
};

/// The seed ROM: for a normalised x in [i·2^54, (i+1)·2^54), i in 256..1024 (its top ten
/// bits), `floor(√((i+1)·2^54)) + 1` is above √x and within 2^−9 of it (for the top interval
/// 2^32 − 1, which is at least floor(√x) for any x < 2^64 and fits the ROM's 32 bits).
const SEED: [u32; 768] = {
    let mut t = [0u32; 768];
    let mut i = 0;
    while i < 768 {
        let up = isqrt_digits(((i as u128) + 257) << 54) + 1;
        t[i] = if up > u32::MAX as u128 {
            u32::MAX
        } else {
            up as u32
        };
        i += 1;
    }
    t
};

/// `floor(√x)` exactly for x < 2^64. x is shifted left by an even amount into [2^62, 2^64);
/// the seed ROM gives an upper bound within 2^−9, two Newton steps from above,
/// y ← (y + x/y)/2, bring it within one of the floor (relative error 2^−19, then 2^−39, on a
/// 32-bit root), and a multiply decides the last unit. Two 64-bit divisions in all.
#[inline]
fn isqrt_u64(x: u64) -> u64 {
    if x < 256 {
        return SMALL[x as usize] as u64;
    }
    let lz = x.leading_zeros() & !1;
    let xn = x << lz;
    let mut y = SEED[(xn >> 54) as usize - 256] as u64;
    // Newton from above stays at or above floor(√xn): (y + ⌊xn/y⌋)/2 ≥ √xn by AM–GM.
    y = (y + xn / y) >> 1;
    y = (y + xn / y) >> 1;
    while (y as u128) * (y as u128) > xn as u128 {
        y -= 1;
    }
    // floor(√x) = floor(floor(√xn) / 2^(lz/2)).
    y >> (lz / 2)
}

/// `floor(√x)` exactly. Below 2^64 the 64-bit path; above, one Newton step in 128 bits from
/// the 64-bit root of x's top bits (relative error below 2^−31, then about 2^−63 on a root
/// below 2^64, i.e. a few units at most), and a multiply loop takes off the last units.
#[inline]
pub fn isqrt(x: u128) -> u128 {
    if x <= u64::MAX as u128 {
        return isqrt_u64(x as u64) as u128;
    }
    // x >> 2k lands in [2^62, 2^64).
    let k = (128 - x.leading_zeros() - 63) / 2;
    // √x < √((x >> 2k) + 1)·2^k ≤ (floor(√(x >> 2k)) + 1)·2^k, at most 2^64.
    let mut y = (isqrt_u64((x >> (2 * k)) as u64) as u128 + 1) << k;
    y = (y + x / y) >> 1;
    // y can be just above 2^64, so y² is compared in 256 bits.
    while wide_mul(y, y) > (0, x) {
        y -= 1;
    }
    y
}

/// A lower bound of √x from its top bits: (S, k) with S = floor(√(x >> 2k))·2^k ≤ √x and
/// √x − S < 2^(k+1); k = 0 (S exact) below 2^64. One 64-bit root, no 128-bit division.
#[inline]
pub(crate) fn isqrt_lower_bound(x: u128) -> (u128, u32) {
    if x <= u64::MAX as u128 {
        return (isqrt_u64(x as u64) as u128, 0);
    }
    let k = (128 - x.leading_zeros() - 63) / 2;
    ((isqrt_u64((x >> (2 * k)) as u64) as u128) << k, k)
}

/// a·b as a 256-bit (hi, lo) pair.
#[inline]
fn wide_mul(a: u128, b: u128) -> (u128, u128) {
    let mask = u64::MAX as u128;
    let (a0, a1) = (a & mask, a >> 64);
    let (b0, b1) = (b & mask, b >> 64);
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 64) + (p01 & mask) + (p10 & mask);
    let lo = (p00 & mask) | (mid << 64);
    let hi = p11 + (p01 >> 64) + (p10 >> 64) + (mid >> 64);
    (hi, lo)
}

/// √(num/den) rounded to an integer with `rounding`, exactly (den > 0). Results at or above
/// 2^63 are returned as `u64::MAX as u128 + 1` (the caller's format saturates them).
///
/// With q, r = num div den, num mod den and s = floor(√q) (= floor(√(num/den))), the value is
/// at or above s + ½ when 4q + 4r/den ≥ (2s + 1)², i.e. 4e + 4r/den ≥ 1 for e = q − s² − s:
/// always when e > 0, never when e < 0 (4r/den < 4), and when e = 0 exactly when 4r ≥ den,
/// with the tie at 4r = den. The division's remainder decides it; no second division and no
/// multiply in 256 bits.
pub fn sqrt_ratio(num: u128, den: u128, rounding: Rounding) -> u128 {
    debug_assert!(den > 0);
    let den = den.max(1);
    // floor(√floor(y)) = floor(√y) for real y ≥ 0: the floor of the quotient loses nothing.
    let (q, r) = div_rem(num, den);
    let s = isqrt(q);
    if s >= 1u128 << 63 {
        return 1u128 << 64;
    }
    if rounding == Rounding::Truncate {
        return s;
    }
    // s² ≤ q < (s + 1)², so e lies in [−s, s] (|e| < 2^63).
    let e = (q - s * s) as i128 - s as i128;
    // 4r ≥ den and 4r = den without forming 4r (den may exceed 2^126).
    let quarter = den >> 2;
    let at_least_quarter = r > quarter || (r == quarter && den & 3 == 0);
    let tie = e == 0 && r == quarter && den & 3 == 0;
    let up = e > 0 || (e == 0 && at_least_quarter);
    // A tie goes up under half-up and to the even neighbour under half-even.
    let up = up && !(tie && rounding == Rounding::HalfEven && s & 1 == 0);
    s + up as u128
}

/// floor(a / b) and a mod b, on 64 bits when both fit (b > 0).
#[inline]
fn div_rem(a: u128, b: u128) -> (u128, u128) {
    if (a | b) <= u64::MAX as u128 {
        let (a, b) = (a as u64, b as u64);
        ((a / b) as u128, (a % b) as u128)
    } else {
        (a / b, a % b)
    }
}

/// √x for x = raw · 2^−in_frac, rounded once into `out` with its rounding mode. A negative input
/// returns 0 and counts in `overflows` (a hardware unit's invalid flag); results beyond the format
/// saturate (counted).
pub fn sqrt_fixed(raw: i128, in_frac: u32, out: &Format, overflows: &mut u64) -> i64 {
    if raw < 0 {
        *overflows += 1;
        return 0;
    }
    // result_raw = √(raw · 2^(2·of − in_frac)).
    let shift = 2 * out.frac_bits as i64 - in_frac as i64;
    let (num, den) = if shift >= 0 {
        let lz = (raw as u128).leading_zeros() as i64;
        if raw != 0 && shift > lz - 1 {
            // Beyond 2^127 before the root: far beyond any format (≤ 62 magnitude bits).
            return out.fit(i128::MAX, overflows);
        }
        ((raw as u128) << shift, 1u128)
    } else if -shift < 127 {
        (raw as u128, 1u128 << (-shift))
    } else {
        return 0;
    };
    let r = sqrt_ratio(num, den, out.rounding);
    out.fit(r as i128, overflows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    use crate::test_support::seeded_runner as runner;

    #[test]
    fn isqrt_small_and_edges() {
        for x in 0u128..10_000 {
            let s = isqrt(x);
            assert!(s * s <= x && (s + 1) * (s + 1) > x, "x = {x}");
        }
        assert_eq!(isqrt(u128::MAX), u64::MAX as u128);
        // Both sides of the 64-bit path.
        for x in [
            u64::MAX as u128,
            u64::MAX as u128 + 1,
            (1u128 << 64) - 2,
            (1 << 62) - 1,
            1 << 62,
        ] {
            let s = isqrt(x);
            assert!(s * s <= x && (s + 1) * (s + 1) > x, "x = {x}");
        }
        for k in 1u128..=(1 << 16) {
            for x in [k * k - 1, k * k, k * k + 1, (k << 16) * (k << 16) - 1] {
                let s = isqrt(x);
                assert!(s * s <= x && (s + 1) * (s + 1) > x, "x = {x}");
            }
        }
        // Both ends of every seed-ROM interval, at every even normalising shift.
        for i in 256u128..1024 {
            for shift in (0..=54).step_by(2) {
                for x in [i << 54, ((i + 1) << 54) - 1, (i << 54) | (1 << 53)] {
                    let x = x >> shift;
                    let s = isqrt(x);
                    assert!(s * s <= x && (s + 1) * (s + 1) > x, "x = {x}");
                }
            }
        }
        assert_eq!(isqrt(1u128 << 126), 1u128 << 63);
        assert_eq!(isqrt((1u128 << 126) - 1), (1u128 << 63) - 1);
    }

    #[test]
    fn isqrt_is_floor_sqrt_random() {
        runner(31, 2000)
            .run(&(any::<u128>(), 0u32..128), |(x, sh)| {
                let x = x >> sh;
                let s = isqrt(x);
                prop_assert!(s * s <= x);
                let s1 = s + 1;
                prop_assert!(s1.checked_mul(s1).is_none_or(|q| q > x));
                Ok(())
            })
            .unwrap();
    }

    #[test]
    fn sqrt_ratio_rounds_to_nearest() {
        runner(32, 2000)
            .run(&(0u64..u64::MAX, 1u64..1 << 40), |(n, d)| {
                let (n, d) = ((n as u128) << 20, d as u128);
                let r = sqrt_ratio(n, d, Rounding::HalfEven);
                let t = sqrt_ratio(n, d, Rounding::Truncate);
                let exact = ((n as f64) / (d as f64)).sqrt();
                prop_assert!((r as f64 - exact).abs() <= 0.5 + 1e-9 * exact.max(1.0));
                prop_assert!(t as f64 <= exact * (1.0 + 1e-12) + 1e-12);
                prop_assert!((t + 1) as f64 > exact * (1.0 - 1e-12));
                Ok(())
            })
            .unwrap();
    }

    /// √(num/den) to nearest by comparing 4·num with (2s + 1)²·den in 256 bits: the
    /// definition the remainder test must match.
    fn sqrt_ratio_by_product(num: u128, den: u128, rounding: Rounding) -> u128 {
        let s = isqrt(num / den);
        if s >= 1u128 << 63 {
            return 1u128 << 64;
        }
        let t = 2 * s + 1;
        let ord = (num >> 126, num << 2).cmp(&wide_mul(t * t, den));
        let up = match ord {
            std::cmp::Ordering::Greater => true,
            std::cmp::Ordering::Less => false,
            std::cmp::Ordering::Equal => rounding == Rounding::HalfUp || s & 1 == 1,
        };
        s + up as u128
    }

    /// The remainder test of the nearest roundings gives the integers of the 256-bit
    /// comparison, ties included, over the whole input range.
    #[test]
    fn sqrt_ratio_nearest_equals_the_product_comparison() {
        let modes = [Rounding::HalfUp, Rounding::HalfEven];
        let check = |n: u128, d: u128| {
            for r in modes {
                assert_eq!(
                    sqrt_ratio(n, d, r),
                    sqrt_ratio_by_product(n, d, r),
                    "{r:?} num {n} den {d}"
                );
            }
        };
        runner(33, 4000)
            .run(
                &(any::<u128>(), 0u32..128, any::<u128>(), 0u32..128),
                |(n, a, d, b)| {
                    let (n, d) = (n >> a, (d >> b).max(1));
                    check(n, d);
                    Ok(())
                },
            )
            .unwrap();
        // Exact ties √(num/den) = s + ½ (num = (2s + 1)²·k, den = 4k) and their neighbours.
        runner(34, 4000)
            .run(&(0u64..1 << 40, 1u64..1 << 40), |(s, k)| {
                let (t, k) = (2 * s as u128 + 1, k as u128);
                for n in [t * t * k - 1, t * t * k, t * t * k + 1] {
                    check(n, 4 * k);
                }
                check(t * t, 4);
                Ok(())
            })
            .unwrap();
        for (n, d) in [
            (0, 1),
            (1, 4),
            (9, 4),
            (25, 4),
            (1 << 125, 1),
            ((1 << 126) - 1, 3),
            (u128::MAX, 1 << 127),
            (u128::MAX, u128::MAX),
            (u128::MAX - 1, (1 << 127) + 1),
            (1 << 127, (1 << 127) + 4),
        ] {
            check(n, d);
        }
    }

    #[test]
    fn sqrt_fixed_formats() {
        let mut ov = 0;
        let out = Format::new(4, 16, false);
        // √2 at 16 fraction bits from 2.0 at 10 fraction bits.
        let r = sqrt_fixed(2 << 10, 10, &out, &mut ov);
        assert_eq!(r, (2f64.sqrt() * 65536.0).round() as i64);
        // Odd input fraction, fewer input bits than the output needs: exact 0.25 → 0.5.
        assert_eq!(sqrt_fixed(1, 2, &out, &mut ov), 1 << 15);
        // Input finer than twice the output's fraction.
        let coarse = Format::new(4, 2, false);
        assert_eq!(sqrt_fixed(9 << 20, 20, &coarse, &mut ov), 3 << 2);
        assert_eq!(ov, 0);
        // Negative: 0 and counted; huge: saturated and counted.
        assert_eq!(sqrt_fixed(-5, 0, &out, &mut ov), 0);
        assert_eq!(ov, 1);
        assert_eq!(sqrt_fixed(i128::MAX, 0, &out, &mut ov), out.max_raw());
        assert_eq!(ov, 2);
        assert_eq!(sqrt_fixed(0, 0, &out, &mut ov), 0);
    }
}
