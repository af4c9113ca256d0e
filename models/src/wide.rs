//! 16-bit and float texels: UNORM16 (`r16`, `rg16`), half floats (`rgba16f`) and the
//! shared-exponent `rgb9e5`. Their values do not fit the 8-bit codes the plain filter path reads,
//! so a level of one of these formats keeps each channel's 16-bit code ([`WideKind`] says how to
//! read it), and the sampler's decoder turns codes into the colour format.
//!
//! Three readings of a code, one per consumer:
//! - [`decode_f64`]: its exact value in texel units (1.0 = 255), what the float reference and the
//!   truth read;
//! - [`decode_fixed`]: what the texture unit's decoder gives, the value in texel units at `d`
//!   fraction bits, rounded to nearest once (ties up), with integer arithmetic only;
//! - [`to_code8`]: the nearest 8-bit code of the value clamped to [0, 1], the 8-bit view that bump
//!   maps and the level's `texels` hold.
//!
//! The encoders ([`unorm16`], [`half`], [`rgb9e5`]) make the codes from f64 source values, as a
//! driver would upload them: correctly rounded (round to nearest, ties to even for halves; the
//! EXT_texture_shared_exponent algorithm for RGB9E5), deterministic on every machine.

/// How a level's 16-bit channel codes are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WideKind {
    /// c is c/65535.
    Unorm16,
    /// IEEE 754 binary16 bits.
    Half,
    /// A 9-bit mantissa m and the texel's shared 5-bit exponent e as (e << 9) | m: m·2^(e−24).
    Rgb9e5,
}

/// The codes of one wide level, row-major, four channels (missing ones as Vulkan fills them:
/// 0, and 1 for alpha).
#[derive(Clone, Debug, PartialEq)]
pub struct WideLevel {
    pub kind: WideKind,
    pub codes: Vec<[u16; 4]>,
}

/// Texel units per 1.0.
const UNIT: f64 = 255.0;

/// Largest finite half: 65504.
pub const HALF_MAX: f64 = 65504.0;

/// Largest RGB9E5 value: 511/512 · 2^16 = 65408.
pub const RGB9E5_MAX: f64 = 65408.0;

/// The code of 1.0 in each kind (what a missing alpha reads).
pub fn one(kind: WideKind) -> u16 {
    match kind {
        WideKind::Unorm16 => 65535,
        WideKind::Half => 0x3c00,
        WideKind::Rgb9e5 => (16 << 9) | 256,
    }
}

/// The UNORM16 code of `x`: round(clamp(x, 0, 1)·65535); NaN is 0.
pub fn unorm16(x: f64) -> u16 {
    if x.is_nan() || x <= 0.0 {
        return 0;
    }
    let y = x.min(1.0) * 65535.0;
    round_half_even(y) as u16
}

/// y ≥ 0 rounded to the nearest integer, ties to even, exactly (y < 2^53).
fn round_half_even(y: f64) -> u64 {
    let f = y.floor();
    let rest = y - f; // exact: f and y share their exponent or f = 0
    let n = f as u64;
    if rest > 0.5 || (rest == 0.5 && n & 1 == 1) {
        n + 1
    } else {
        n
    }
}

/// The binary16 bits of `x`, correctly rounded (to nearest, ties to even), with IEEE's
/// overflow to infinity and gradual underflow; NaN is the quiet NaN 0x7e00.
pub fn half(x: f64) -> u16 {
    if x.is_nan() {
        return 0x7e00;
    }
    let sign = if x.is_sign_negative() { 0x8000u16 } else { 0 };
    let a = x.abs();
    if a.is_infinite() {
        return sign | 0x7c00;
    }
    if a == 0.0 {
        return sign;
    }
    let bits = a.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i64;
    // a = m·2^(e − 52) with m < 2^53 (subnormal f64s are far below half's range).
    let (m, e) = if biased == 0 {
        (bits & ((1 << 52) - 1), -1022)
    } else {
        ((bits & ((1 << 52) - 1)) | (1 << 52), biased - 1023)
    };
    // Normal halves have e ≥ −14 and 10 mantissa bits; below that the step is 2^−24.
    let shift = if e >= -14 { 42 } else { 52 - 24 - e } as u32;
    let q = if shift >= 64 {
        0
    } else {
        let kept = m >> shift;
        let rest = m & ((1u64 << shift) - 1);
        let halfway = 1u64 << (shift - 1);
        if rest > halfway || (rest == halfway && kept & 1 == 1) {
            kept + 1
        } else {
            kept
        }
    };
    if e < -14 {
        // A subnormal; q = 1024 carries into the smallest normal by itself.
        return sign | q as u16;
    }
    // q in 1024..=2048: 2048 carries into the exponent.
    let (q, e) = if q == 2048 { (1024, e + 1) } else { (q, e) };
    if e > 15 {
        return sign | 0x7c00;
    }
    sign | (((e + 15) as u16) << 10) | (q as u16 & 0x3ff)
}

/// The value of binary16 bits (NaN for NaNs, ±∞ for infinities).
pub fn half_to_f64(h: u16) -> f64 {
    let s = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let e = ((h >> 10) & 31) as i32;
    let m = (h & 0x3ff) as f64;
    match e {
        0 => s * m * 2f64.powi(-24),
        31 if m == 0.0 => s * f64::INFINITY,
        31 => f64::NAN,
        _ => s * (1024.0 + m) * 2f64.powi(e - 25),
    }
}

/// RGB9E5 codes of (r, g, b) per EXT_texture_shared_exponent: each channel clamped to
/// [0, 65408] (NaN to 0), the shared exponent from the largest, mantissas rounded to nearest
/// (ties up), the exponent raised when the largest mantissa rounds to 512.
pub fn rgb9e5(rgb: [f64; 3]) -> [u16; 3] {
    let c = rgb.map(|x| {
        if x.is_nan() {
            0.0
        } else {
            x.clamp(0.0, RGB9E5_MAX)
        }
    });
    let max = c[0].max(c[1]).max(c[2]);
    // floor(log2(max)) exactly from the exponent bits (max is 0 or a normal f64).
    let floor_log2 = if max == 0.0 {
        -16
    } else {
        (((max.to_bits() >> 52) & 0x7ff) as i32 - 1023).max(-16)
    };
    let mut e = floor_log2 + 1 + 15; // 0..=31
    let mant = |x: f64, e: i32| -> u32 {
        // floor(x / 2^(e − 24) + ½), exact: the scaling is a power of two.
        let y = x * 2f64.powi(24 - e);
        let f = y.floor();
        f as u32 + (y - f >= 0.5) as u32
    };
    if mant(max, e) == 512 {
        e += 1;
    }
    c.map(|x| ((e as u16) << 9) | mant(x, e) as u16)
}

/// The exact value of a code in texel units (1.0 = 255). The float reference cannot filter an
/// infinity (∞·0 is NaN), so ±∞ reads as the largest finite half and a NaN as 0, the values the
/// fixed decoder saturates them to.
pub fn decode_f64(kind: WideKind, code: u16) -> f64 {
    let x = match kind {
        WideKind::Unorm16 => code as f64 / 65535.0,
        WideKind::Half => {
            let v = half_to_f64(code);
            if v.is_nan() {
                0.0
            } else {
                v.clamp(-HALF_MAX, HALF_MAX)
            }
        }
        WideKind::Rgb9e5 => (code & 511) as f64 * 2f64.powi((code >> 9) as i32 - 24),
    };
    x * UNIT
}

/// What the decoder gives for a code: the value in texel units at `d` fraction bits, rounded to
/// nearest (ties up), and whether it is not a number the decoder can give (a half's ∞ or NaN:
/// ∞ reads as ±`i64::MAX`/`MIN` for the caller's saturation, NaN as 0). Values beyond the
/// colour format are the caller's to clamp.
#[inline]
pub fn decode_fixed(kind: WideKind, code: u16, d: u32) -> (i64, bool) {
    let d = d as i32;
    // value = ±n·2^k texel units at 0 fraction bits.
    let (neg, n, k) = match kind {
        WideKind::Unorm16 => {
            // c·255/65535 = c/257 at d bits: (c·2^(d+1) + 257) / 514, never a tie (257 is odd).
            let v = ((code as i64) << (d + 1)).saturating_add(257) / 514;
            return (v, false);
        }
        WideKind::Half => {
            let e = ((code >> 10) & 31) as i32;
            let m = (code & 0x3ff) as i64;
            let neg = code & 0x8000 != 0;
            if e == 31 {
                return match (m, neg) {
                    (0, false) => (i64::MAX, true),
                    (0, true) => (i64::MIN, true),
                    _ => (0, true),
                };
            }
            let (n, k) = if e == 0 { (m, -24) } else { (m | 1024, e - 25) };
            (neg, n * 255, k)
        }
        WideKind::Rgb9e5 => (false, (code & 511) as i64 * 255, (code >> 9) as i32 - 24),
    };
    let s = k + d;
    let v = if s >= 0 {
        // n < 2^19 and s ≤ 7 + 16: no overflow.
        n << s
    } else {
        let s = (-s) as u32;
        if s >= 63 {
            0
        } else {
            (n + (1i64 << (s - 1))) >> s
        }
    };
    (if neg { -v } else { v }, false)
}

/// The nearest 8-bit code of a value in texel units, clamped to 0..=255.
pub fn to_code8(units: f64) -> u8 {
    round_half_even(units.clamp(0.0, UNIT)) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_encoding_matches_the_half_crate_on_hard_values() {
        // Ends, ties, subnormals, overflow, and a sweep through every binade.
        let mut values = vec![
            0.0,
            -0.0,
            1.0,
            65504.0,
            65519.99,
            65520.0,
            1e9,
            6.1e-5,
            2f64.powi(-14),
            2f64.powi(-24),
            2f64.powi(-25),
            2f64.powi(-25) * 1.000001,
            3.0 * 2f64.powi(-26),
            1.0 + 2f64.powi(-11),
            1.0 + 3.0 * 2f64.powi(-11),
            f64::INFINITY,
            -f64::INFINITY,
        ];
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..20000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let e = (x % 50) as i32 - 30;
            let m = 1.0 + (x >> 20) as f64 / (1u64 << 44) as f64;
            values.push(if x & 1 == 0 { m } else { -m } * 2f64.powi(e));
        }
        for v in values {
            assert_eq!(half(v), ::half::f16::from_f64(v).to_bits(), "{v:e}");
        }
        assert_eq!(half(f64::NAN) & 0x7c00, 0x7c00);
    }

    #[test]
    fn half_round_trips_every_finite_code() {
        for h in 0..=u16::MAX {
            let v = half_to_f64(h);
            if v.is_finite() {
                let back = half(v);
                // ±0 both round-trip to themselves.
                assert_eq!(back, h, "{h:#06x}");
            }
        }
    }

    #[test]
    fn fixed_half_decode_is_exact_where_the_width_allows_and_rounds_once_else() {
        for d in [0u32, 4, 8, 16] {
            for h in 0..=u16::MAX {
                let (v, special) = decode_fixed(WideKind::Half, h, d);
                let exact = half_to_f64(h);
                if !exact.is_finite() {
                    assert!(special);
                    continue;
                }
                assert!(!special);
                let want = exact * 255.0 * 2f64.powi(d as i32);
                // Rounded to nearest, ties up (away from zero for negatives: the magnitude is
                // rounded).
                let mag = want.abs();
                let r = (mag + 0.5).floor();
                assert_eq!(v.unsigned_abs() as f64, r, "{h:#06x} at d = {d}");
            }
        }
        // Subnormals: the smallest is 255·2^−24 texel units, 0 at 8 bits, exact at 24.
        assert_eq!(decode_fixed(WideKind::Half, 1, 8), (0, false));
        assert_eq!(decode_fixed(WideKind::Half, 0x7c00, 8), (i64::MAX, true));
        assert_eq!(decode_fixed(WideKind::Half, 0xfc00, 8), (i64::MIN, true));
        assert_eq!(decode_fixed(WideKind::Half, 0x7e00, 8), (0, true));
    }

    #[test]
    fn unorm16_decode_ends_and_rounding() {
        assert_eq!(decode_fixed(WideKind::Unorm16, 0, 8).0, 0);
        assert_eq!(decode_fixed(WideKind::Unorm16, 65535, 8).0, 255 << 8);
        assert_eq!(decode_fixed(WideKind::Unorm16, 65535, 0).0, 255);
        for c in (0..=65535u32).step_by(7) {
            for d in [0u32, 3, 8, 16] {
                let (v, _) = decode_fixed(WideKind::Unorm16, c as u16, d);
                let want = c as f64 * 255.0 / 65535.0 * 2f64.powi(d as i32);
                assert!((v as f64 - want).abs() < 0.5, "{c} at {d}");
            }
        }
        assert_eq!(unorm16(1.0), 65535);
        assert_eq!(unorm16(-3.0), 0);
        assert_eq!(unorm16(f64::NAN), 0);
        for c in 0..=255u32 {
            // 8-bit sources widen exactly: c/255 → c·257.
            assert_eq!(unorm16(c as f64 / 255.0) as u32, c * 257);
        }
    }

    #[test]
    fn rgb9e5_exponent_limits() {
        let value = |c: u16| (c & 511) as f64 * 2f64.powi((c >> 9) as i32 - 24);
        // The largest value, and beyond it clamped.
        assert_eq!(
            rgb9e5([RGB9E5_MAX, 0.0, 0.0]),
            [(31 << 9) | 511, 31 << 9, 31 << 9]
        );
        assert_eq!(rgb9e5([1e30, 0.0, 0.0])[0], (31 << 9) | 511);
        // Zero and negatives: exponent 0.
        assert_eq!(rgb9e5([0.0, -1.0, f64::NAN]), [0, 0, 0]);
        // The smallest step is 2^−24, at exponent 0.
        assert_eq!(rgb9e5([2f64.powi(-24), 0.0, 0.0])[0], 1);
        assert_eq!(rgb9e5([2f64.powi(-26), 0.0, 0.0])[0], 0);
        // A mantissa that rounds to 512 raises the exponent: 511.5·2^−8 → 256·2^−7.
        let c = rgb9e5([511.5 / 256.0, 0.0, 0.0])[0];
        assert_eq!(c >> 9, 17);
        assert_eq!(value(c), 2.0);
        // 1.0 is (16, 256); the small channel shares the exponent.
        // A half step of the shared exponent rounds up (1/512 at exponent 16 is 1/256).
        let c = rgb9e5([1.0, 0.25, 1.0 / 512.0]);
        assert_eq!(c[0], one(WideKind::Rgb9e5));
        assert_eq!(value(c[1]), 0.25);
        assert_eq!(value(c[2]), 1.0 / 256.0);
        // Every value within half a step of its source.
        let mut x = 12345u64;
        for _ in 0..5000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let v = [(x >> 11) % 100000, (x >> 27) % 1000, (x >> 43) % 10].map(|k| k as f64 / 37.0);
            let c = rgb9e5(v);
            let step = 2f64.powi((c[0] >> 9) as i32 - 24);
            for i in 0..3 {
                assert!((value(c[i]) - v[i].min(RGB9E5_MAX)).abs() <= step / 2.0 + 1e-12);
            }
        }
        // The fixed decode of the largest value at 0 bits: 65408·255.
        assert_eq!(
            decode_fixed(WideKind::Rgb9e5, (31 << 9) | 511, 0).0,
            65408 * 255
        );
    }
}
