//! Stored formats of environment texels (`effects.env_encoding`): the working fixed format
//! itself, RGB9E5 (three 9-bit mantissas with a shared 5-bit exponent, 32 bits a texel) and
//! FP16 (three IEEE half floats, 48 bits a texel). Encoding and decoding use integer
//! operations only; a decoded texel is given in the unit's fixed-point working format
//! (`effects.env_texel`), rounded with its rounding where the stored value has finer bits, and
//! saturated (counted) where it is beyond the format.
//!
//! RGB9E5 follows EXT_texture_shared_exponent: channels clamped to [0, 65408], the shared
//! exponent from the largest channel (raised by one when its mantissa would round to 512),
//! mantissas rounded half up. FP16 follows IEEE 754 binary16: round to nearest even, subnormals
//! down to 2^−24, finite values beyond 65504 saturate to 65504 (counted; no infinities).

use serde::{Deserialize, Serialize};

use super::requantize_exp;
use crate::fixed::{round_shift, Format, Rounding};

/// How an environment map's texels are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnvEncoding {
    /// Three channels in the working format `effects.env_texel` (u10.10 by default: 60 bits).
    #[default]
    Fixed,
    /// Shared exponent: 9-bit mantissas and a 5-bit exponent, 32 bits.
    Rgb9e5,
    /// Three half floats, 48 bits.
    Fp16,
}

impl EnvEncoding {
    pub fn name(self) -> &'static str {
        match self {
            EnvEncoding::Fixed => "fixed",
            EnvEncoding::Rgb9e5 => "rgb9e5",
            EnvEncoding::Fp16 => "fp16",
        }
    }

    /// Stored bits of one RGB texel.
    pub fn texel_bits(self, working: &Format) -> u32 {
        match self {
            EnvEncoding::Fixed => 3 * working.total_bits(),
            EnvEncoding::Rgb9e5 => 32,
            EnvEncoding::Fp16 => 48,
        }
    }
}

/// An exact non-negative value mant·2^exp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Exact {
    pub mant: u128,
    pub exp: i32,
}

impl Exact {
    /// The exact value of a finite non-negative f32 (integer decoding of its bits); negative
    /// values, NaN and infinities are refused by the map before (they give 0 here).
    pub fn of_f32(x: f32) -> Exact {
        let bits = x.to_bits();
        let e = ((bits >> 23) & 0xff) as i32;
        let f = (bits & 0x7f_ffff) as u128;
        if bits >> 31 == 1 || e == 0xff {
            return Exact { mant: 0, exp: 0 };
        }
        if e == 0 {
            Exact { mant: f, exp: -149 }
        } else {
            Exact {
                mant: f | 1 << 23,
                exp: e - 150,
            }
        }
    }

    /// A raw value at `frac` fraction bits (non-negative).
    pub fn of_raw(raw: i128, frac: u32) -> Exact {
        Exact {
            mant: raw.max(0) as u128,
            exp: -(frac as i32),
        }
    }

    /// floor(log2(value)), for a nonzero value.
    fn log2_floor(&self) -> i32 {
        (127 - self.mant.leading_zeros()) as i32 + self.exp
    }

    /// round(value·2^−q) with `rounding` (q the quantum's exponent), as an integer.
    fn quantize(&self, q: i32, rounding: Rounding) -> u128 {
        let shift = q - self.exp; // value·2^−q = mant·2^(exp − q)
        if shift <= 0 {
            // The value is a multiple of the quantum (callers keep this below 2^64).
            self.mant << (-shift).min(64) as u32
        } else {
            round_shift(self.mant as i128, shift.min(127) as u32, rounding) as u128
        }
    }
}

/// The largest RGB9E5 channel value, (511/512)·2^16.
pub const RGB9E5_MAX: u32 = 511 << 7;

/// One texel in RGB9E5: ([r, g, b] mantissas, shared exponent field 0..=31). The value of a
/// channel is mantissa·2^(exponent − 24). Channels above [`RGB9E5_MAX`] clamp (counted).
pub fn encode_rgb9e5(c: [Exact; 3], clamped: &mut u64) -> ([u32; 3], u32) {
    let max = Exact {
        mant: RGB9E5_MAX as u128,
        exp: 0,
    };
    let c = c.map(|x| {
        if gt(&x, &max) {
            *clamped += 1;
            max
        } else {
            x
        }
    });
    // The largest channel sets the exponent.
    let big = c
        .iter()
        .filter(|x| x.mant != 0)
        .map(|x| x.log2_floor())
        .max();
    let mut e = match big {
        None => 0,
        Some(l) => l.max(-16) + 1 + 15,
    };
    let largest = c.iter().copied().fold(
        Exact { mant: 0, exp: 0 },
        |a, b| {
            if gt(&b, &a) {
                b
            } else {
                a
            }
        },
    );
    if largest.mant != 0 && largest.quantize(e - 24, Rounding::HalfUp) == 512 {
        e += 1;
    }
    let m = c.map(|x| {
        if x.mant == 0 {
            0
        } else {
            (x.quantize(e - 24, Rounding::HalfUp) as u32).min(511)
        }
    });
    (m, e as u32)
}

/// a > b for exact values.
fn gt(a: &Exact, b: &Exact) -> bool {
    if a.mant == 0 || b.mant == 0 {
        return a.mant > b.mant;
    }
    let (la, lb) = (a.log2_floor(), b.log2_floor());
    if la != lb {
        return la > lb;
    }
    // The same leading bit: aligned at the smaller exponent both have the same length.
    if a.exp >= b.exp {
        (a.mant << (a.exp - b.exp) as u32) > b.mant
    } else {
        a.mant > (b.mant << (b.exp - a.exp) as u32)
    }
}

/// The RGB9E5 texel decoded into `out` (one rounding where the quantum is below out's ulp).
pub fn decode_rgb9e5(m: [u32; 3], e: u32, out: &Format, overflows: &mut u64) -> [i64; 3] {
    // value = m·2^(e − 24): raw = m·2^(e − 24 + frac), i.e. m at 24 − e fraction bits.
    m.map(|x| requantize_exp(out, x as i128, 24 - e as i64, overflows))
}

/// The largest finite half float, 65504.
pub const FP16_MAX: u32 = 65504;

/// One channel in binary16 (its 16 bits; sign 0). Beyond 65504 (after rounding) saturates to
/// 65504, counted.
pub fn encode_fp16(x: Exact, saturated: &mut u64) -> u16 {
    if x.mant == 0 {
        return 0;
    }
    let l = x.log2_floor();
    if l < -14 {
        // Subnormal: quantum 2^−24 (rounding up to 2^10 gives the smallest normal, the same
        // bits).
        return x.quantize(-24, Rounding::HalfEven) as u16;
    }
    // Normal: 11 significant bits, quantum 2^(l − 10).
    let mut q = x.quantize(l - 10, Rounding::HalfEven);
    let mut l = l;
    if q == 1 << 11 {
        q = 1 << 10;
        l += 1;
    }
    if l > 15 {
        *saturated += 1;
        return 0x7bff;
    }
    (((l + 15) as u16) << 10) | (q as u16 & 0x3ff)
}

/// A binary16 channel (finite, non-negative) decoded into `out`.
pub fn decode_fp16(h: u16, out: &Format, overflows: &mut u64) -> i64 {
    let e = ((h >> 10) & 0x1f) as i64;
    let f = (h & 0x3ff) as i128;
    // value = f·2^−24 (subnormal) or (2^10 + f)·2^(e − 25).
    let (m, frac) = if e == 0 {
        (f, 24)
    } else {
        (f | 1 << 10, 25 - e)
    };
    requantize_exp(out, m, frac, overflows)
}

/// A texel given exactly, stored in `enc` and decoded into the working format `out`
/// (`Fixed`: rounded once into `out`). Saturations of the encoding and of the decode are
/// counted in `sat`.
pub fn store(enc: EnvEncoding, c: [Exact; 3], out: &Format, sat: &mut u64) -> [i64; 3] {
    match enc {
        EnvEncoding::Fixed => c.map(|x| {
            let raw = x.quantize(-(out.frac_bits as i32), out.rounding);
            out.fit(raw.min(i128::MAX as u128) as i128, sat)
        }),
        EnvEncoding::Rgb9e5 => {
            let (m, e) = encode_rgb9e5(c, sat);
            decode_rgb9e5(m, e, out, sat)
        }
        EnvEncoding::Fp16 => c.map(|x| decode_fp16(encode_fp16(x, sat), out, sat)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ex(x: f32) -> Exact {
        Exact::of_f32(x)
    }

    /// Known half-float bit patterns, both ways.
    #[test]
    fn fp16_known_encodings() {
        let mut s = 0;
        for (x, bits) in [
            (0.0f32, 0x0000u16),
            (1.0, 0x3c00),
            (0.5, 0x3800),
            (2.0, 0x4000),
            (65504.0, 0x7bff),
            (0.333_333_34, 0x3555),
            (6.103_515_6e-5, 0x0400),     // smallest normal 2^−14
            (5.960_464_5e-8, 0x0001),     // smallest subnormal 2^−24
            (1.0 + 1.0 / 2048.0, 0x3c00), // a tie: to even
            (1.0 + 3.0 / 2048.0, 0x3c02), // a tie: to even (up)
            (12.0, 0x4a00),
            (2.0e-8, 0x0000), // below half the smallest subnormal
        ] {
            assert_eq!(encode_fp16(ex(x), &mut s), bits, "{x}");
        }
        assert_eq!(s, 0);
        assert_eq!(encode_fp16(ex(70000.0), &mut s), 0x7bff);
        assert_eq!(encode_fp16(ex(65520.0), &mut s), 0x7bff); // rounds to 65536: saturates
        assert_eq!(s, 2);
        // Decode into a wide format: exact values.
        let out = Format::new(17, 30, false);
        let mut ov = 0;
        for (bits, v) in [
            (0x3c00u16, 1.0f64),
            (0x3555, 0.333_251_953_125),
            (0x7bff, 65504.0),
            (0x0400, 2f64.powi(-14)),
            (0x0001, 2f64.powi(-24)),
            (0x4a00, 12.0),
        ] {
            let raw = decode_fp16(bits, &out, &mut ov);
            assert_eq!(raw as f64 * 2f64.powi(-30), v, "{bits:#x}");
        }
        assert_eq!(ov, 0);
    }

    /// Every finite non-negative half float decodes to its value and encodes back to itself.
    #[test]
    fn fp16_round_trips_exhaustively() {
        let out = Format::new(17, 30, false);
        let mut ov = 0;
        for h in 0u16..0x7c00 {
            let raw = decode_fp16(h, &out, &mut ov);
            let e = ((h >> 10) & 0x1f) as i32;
            let f = (h & 0x3ff) as f64;
            let want = if e == 0 {
                f * 2f64.powi(-24)
            } else {
                (1024.0 + f) * 2f64.powi(e - 25)
            };
            // 2^−24 needs 24 fraction bits: exact at 30.
            assert_eq!(raw as f64 * 2f64.powi(-30), want, "{h:#x}");
            assert_eq!(encode_fp16(Exact::of_raw(raw as i128, 30), &mut ov), h);
        }
        assert_eq!(ov, 0);
    }

    /// Known shared-exponent encodings (values chosen so that the spec's steps are visible).
    #[test]
    fn rgb9e5_known_encodings() {
        let mut s = 0;
        // 1.0: exponent floor(log2 1) + 1 + 15 = 16, mantissa 1·2^(24 − 16) = 256.
        assert_eq!(
            encode_rgb9e5([ex(1.0), ex(0.5), ex(0.0)], &mut s),
            ([256, 128, 0], 16)
        );
        // The largest value.
        assert_eq!(
            encode_rgb9e5([ex(65408.0), ex(1.0), ex(0.0)], &mut s),
            ([511, 0, 0], 31)
        );
        assert_eq!(s, 0);
        // Beyond the largest: clamped, counted.
        assert_eq!(
            encode_rgb9e5([ex(1e6), ex(0.0), ex(0.0)], &mut s),
            ([511, 0, 0], 31)
        );
        assert_eq!(s, 1);
        // A mantissa that rounds to 512 raises the exponent: 1.999 → 2 at exponent 17.
        assert_eq!(
            encode_rgb9e5([ex(1.999), ex(0.0), ex(0.0)], &mut s),
            ([256, 0, 0], 17)
        );
        // 12 (the moon) with a small neighbour: the small channel loses its low bits.
        let (m, e) = encode_rgb9e5([ex(12.0), ex(0.01), ex(0.3)], &mut s);
        assert_eq!((m, e), ([384, 0, 10], 19));
        // Zero.
        assert_eq!(encode_rgb9e5([ex(0.0); 3], &mut s), ([0, 0, 0], 0));
        // Decoding: m·2^(e − 24).
        let out = Format::new(17, 30, false);
        let mut ov = 0;
        let d = decode_rgb9e5([384, 0, 10], 19, &out, &mut ov);
        assert_eq!(d.map(|x| x as f64 * 2f64.powi(-30)), [12.0, 0.0, 0.3125]);
        let d = decode_rgb9e5([1, 0, 0], 0, &out, &mut ov);
        assert_eq!(d[0] as f64 * 2f64.powi(-30), 2f64.powi(-24));
        assert_eq!(ov, 0);
    }

    /// Decoding into a narrow working format rounds and saturates, counted.
    #[test]
    fn decode_rounds_and_saturates_into_the_working_format() {
        let out = Format::new(10, 10, false);
        let mut ov = 0;
        // 2^−24 is below half an ulp of u10.10: 0.
        assert_eq!(decode_fp16(0x0001, &out, &mut ov), 0);
        // 65504 is beyond u10.10: saturated, counted.
        assert_eq!(decode_fp16(0x7bff, &out, &mut ov), out.max_raw());
        assert_eq!(ov, 1);
        let s = store(
            EnvEncoding::Rgb9e5,
            [ex(3000.0), ex(1.0), ex(0.0)],
            &out,
            &mut ov,
        );
        assert_eq!(s[0], out.max_raw());
        assert_eq!(ov, 2);
        // The fixed encoding is one rounding into the working format (as from_f32).
        let mut a = 0;
        for x in [0.0f32, 0.3, 12.0, 1023.9, 5000.0, 1e-9] {
            let want = crate::fixed::from_f32(&out, x, &mut a);
            assert_eq!(
                store(EnvEncoding::Fixed, [ex(x); 3], &out, &mut ov)[0],
                want
            );
        }
    }

    /// Relative error of a stored channel: at most half a quantum of its format.
    #[test]
    fn stored_values_are_within_half_a_quantum() {
        let out = Format::new(17, 40, false);
        let mut ov = 0;
        let mut x = 1u32;
        for _ in 0..3000 {
            x = x.wrapping_mul(1664525).wrapping_add(1013904223);
            let v = [0, 1, 2].map(|i| ((x >> (3 * i)) & 0xffff) as f32 / 997.0 + 1e-3);
            let c = v.map(ex);
            let h = store(EnvEncoding::Fp16, c, &out, &mut ov);
            let r = store(EnvEncoding::Rgb9e5, c, &out, &mut ov);
            let maxv = v.iter().copied().fold(0.0f32, f32::max) as f64;
            for i in 0..3 {
                let want = v[i] as f64;
                let got_h = h[i] as f64 * 2f64.powi(-40);
                assert!(
                    (got_h - want).abs() <= want * 2f64.powi(-11) + 1e-9,
                    "fp16 {want}"
                );
                let got_r = r[i] as f64 * 2f64.powi(-40);
                // The shared quantum is the largest channel's: 2^(floor(log2 max) − 8).
                assert!(
                    (got_r - want).abs() <= maxv * 2f64.powi(-9) * 1.01 + 1e-9,
                    "9e5 {want}"
                );
            }
        }
        assert_eq!(ov, 0);
    }
}
