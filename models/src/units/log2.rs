//! Log2 unit: the leading one's position gives the integer part; the mantissa's fraction indexes a
//! LUT of log2(1 + i/2^k), optionally with linear interpolation between entries.

use crate::cost::{Datapath, Op};
use crate::error::KeyError;
use serde::{Deserialize, Serialize};

use crate::fixed::{leading_one, round_shift, round_shift_i64, Rounding};
use crate::stages::Rom;

/// Widths of a log2 unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Log2Config {
    /// Index bits of the mantissa table (2^k + 1 entries).
    pub lut_bits: u32,
    /// Linear interpolation between neighbouring entries (else the nearest entry).
    #[serde(default = "default_true")]
    pub interpolate: bool,
    /// Fraction bits of the unit's result.
    pub out_frac_bits: u32,
}

fn default_true() -> bool {
    true
}

impl Log2Config {
    /// The unit's operators for an unsigned input of `in_bits` bits: the leading one (the
    /// integer part) and the mantissa's normalising shift, the table of 2^k + 1 entries, the
    /// interpolation's subtract, multiply and add (or the index rounding), the final rounding.
    pub fn datapath(&self, dp: &mut Datapath, in_bits: u32) {
        let g = self.out_frac_bits + GUARD_BITS;
        let rest = MANTISSA_BITS - self.lut_bits;
        dp.add("leading one, normalise", Op::Normalize { bits: in_bits }, 1)
            .add(
                "table",
                Op::Rom {
                    entries: (1 << self.lut_bits) + 1,
                    width: g,
                },
                1,
            );
        if self.interpolate {
            dp.adder("b − a", g + 1, 1)
                .mul("(b − a)·rest", g + 1, rest, 1)
                .adder("a + …", g + 1, 1);
        } else {
            dp.adder("index rounding", self.lut_bits + 1, 1);
        }
        dp.adder("integer part + fraction", g + 8, 1).add(
            "round",
            Op::Round {
                bits: self.out_frac_bits + 8,
            },
            1,
        );
    }

    pub fn validate(&self) -> Result<(), KeyError> {
        if !(1..=16).contains(&self.lut_bits) {
            return Err(KeyError::new(
                "lut_bits",
                format!("= {} is out of range (expected 1..=16)", self.lut_bits),
            ));
        }
        if !(1..=40).contains(&self.out_frac_bits) {
            return Err(KeyError::new(
                "out_frac_bits",
                format!("= {} is out of range (expected 1..=40)", self.out_frac_bits),
            ));
        }
        Ok(())
    }
}

/// Fraction bits of the mantissa the table is indexed with.
const MANTISSA_BITS: u32 = 48;
/// Extra fraction bits the table entries carry beyond the output.
const GUARD_BITS: u32 = 4;

/// A built log2 unit.
#[derive(Clone, Debug)]
pub struct Log2 {
    cfg: Log2Config,
    /// log2(1 + i/2^k) at out_frac_bits + GUARD_BITS fraction bits, i = 0..=2^k.
    lut: Vec<i64>,
    /// The interpolation's product (b − a)·rest fits an i64 (every table step times a
    /// remainder below 2^(MANTISSA_BITS − k)): inputs that fit a u64 take [`Self::log2_u64`].
    narrow: bool,
}

impl Log2 {
    pub fn new(cfg: Log2Config) -> Result<Self, KeyError> {
        cfg.validate()?;
        let g = cfg.out_frac_bits + GUARD_BITS;
        let k = cfg.lut_bits;
        let lut = (0..=1u128 << k)
            .map(|i| {
                // 1 + i/2^k at 62 fraction bits, its log by repeated squaring (integers only).
                let y = (1u128 << 62) + (i << (62 - k));
                let extra = 8;
                round_shift(log2_bits(y, g + extra) as i128, extra, Rounding::HalfEven) as i64
            })
            .collect::<Vec<i64>>();
        let step_bits = lut
            .windows(2)
            .map(|p| 64 - (p[1] - p[0]).unsigned_abs().leading_zeros())
            .max()
            .unwrap_or(0);
        let narrow = step_bits + (MANTISSA_BITS - k) <= 62;
        Ok(Log2 { cfg, lut, narrow })
    }

    pub fn config(&self) -> &Log2Config {
        &self.cfg
    }

    /// The mantissa table as a ROM: log2(1 + i/2^k) for i = 0..=2^k at out_frac_bits + 4 guard
    /// fraction bits; the last entry is exactly 1, so one bit wider than the fraction.
    pub fn rom(&self) -> Rom {
        let g = self.cfg.out_frac_bits + GUARD_BITS;
        Rom {
            name: "log2",
            width: g + 1,
            frac_bits: g,
            entries: self.lut.iter().map(|&e| e as u64).collect(),
        }
    }

    /// Fraction bits of [`log2`](Self::log2)'s result.
    pub fn out_frac_bits(&self) -> u32 {
        self.cfg.out_frac_bits
    }

    /// log2(x) for x = mag · 2^−in_frac > 0, at `out_frac_bits` fraction bits (rounded
    /// half-even). `None` for x = 0 (log2 is −∞; the caller decides what that means).
    #[inline(always)]
    pub fn log2(&self, mag: u128, in_frac: u32) -> Option<i64> {
        if mag == 0 {
            return None;
        }
        // (p − in_frac)·2^g fits an i64 while in_frac is below 2^12 (g ≤ 44).
        if let (Ok(m), true) = (u64::try_from(mag), self.narrow && in_frac < 1 << 12) {
            return Some(self.log2_u64(m, in_frac));
        }
        Some(self.log2_wide(mag, in_frac))
    }

    /// [`Self::log2`] of a non-zero input on 128 bits.
    fn log2_wide(&self, mag: u128, in_frac: u32) -> i64 {
        let k = self.cfg.lut_bits;
        let g = self.cfg.out_frac_bits + GUARD_BITS;
        let p = leading_one(mag);
        // Fraction of the mantissa in [0, 1) at MANTISSA_BITS bits (low bits truncated).
        let f = if p >= MANTISSA_BITS {
            (mag >> (p - MANTISSA_BITS)) - (1 << MANTISSA_BITS)
        } else {
            (mag << (MANTISSA_BITS - p)) - (1 << MANTISSA_BITS)
        };
        let rest_bits = MANTISSA_BITS - k;
        let i = (f >> rest_bits) as usize;
        let rest = f & ((1 << rest_bits) - 1);
        let frac = if self.cfg.interpolate {
            let (a, b) = (self.lut[i] as i128, self.lut[i + 1] as i128);
            a + (((b - a) * rest as i128) >> rest_bits)
        } else {
            // Nearest entry: round the index.
            let up = rest >= 1 << (rest_bits - 1);
            self.lut[i + up as usize] as i128
        };
        let int_part = p as i128 - in_frac as i128;
        let total = (int_part << g) + frac;
        round_shift(total, GUARD_BITS, Rounding::HalfEven) as i64
    }

    /// [`Self::log2`] of a non-zero input on 64 bits: the same steps, the same integers (the
    /// table steps are non-negative, so the interpolation's shift is the same floor).
    #[inline(always)]
    fn log2_u64(&self, mag: u64, in_frac: u32) -> i64 {
        let k = self.cfg.lut_bits;
        let g = self.cfg.out_frac_bits + GUARD_BITS;
        let p = 63 - mag.leading_zeros();
        let f = if p >= MANTISSA_BITS {
            (mag >> (p - MANTISSA_BITS)) - (1 << MANTISSA_BITS)
        } else {
            (mag << (MANTISSA_BITS - p)) - (1 << MANTISSA_BITS)
        };
        let rest_bits = MANTISSA_BITS - k;
        let i = (f >> rest_bits) as usize;
        let rest = (f & ((1 << rest_bits) - 1)) as i64;
        let frac = if self.cfg.interpolate {
            let (a, b) = (self.lut[i], self.lut[i + 1]);
            a + (((b - a) * rest) >> rest_bits)
        } else {
            let up = rest >= 1 << (rest_bits - 1);
            self.lut[i + up as usize]
        };
        let total = ((p as i64 - in_frac as i64) << g) + frac;
        round_shift_i64(total, GUARD_BITS, Rounding::HalfEven)
    }

    /// Bound on |result − log2(x)| in value units.
    pub fn max_abs_error(&self) -> f64 {
        let h = (-(self.cfg.lut_bits as f64)).exp2();
        let ln2 = std::f64::consts::LN_2;
        let table = if self.cfg.interpolate {
            // Linear interpolation of a function with |f''| ≤ 1/ln2.
            h * h / (8.0 * ln2)
        } else {
            // Half a step at the steepest slope (1/ln2 at the start of the octave).
            h / (2.0 * ln2)
        };
        let g = self.cfg.out_frac_bits + GUARD_BITS;
        let entry_and_interp = 1.5 * (-(g as f64)).exp2();
        let mantissa = (-(MANTISSA_BITS as f64)).exp2() / ln2;
        let output = 0.5 * (-(self.cfg.out_frac_bits as f64)).exp2();
        table + entry_and_interp + mantissa + output
    }
}

/// floor(log2(y) · 2^bits) (up to a few units of 2^−60) for y ∈ [1, 2) at 62 fraction bits, by
/// repeated squaring: each square doubles the log; an overflow past 2 yields a 1 bit.
fn log2_bits(mut y: u128, bits: u32) -> u128 {
    let mut r = 0u128;
    for _ in 0..bits {
        y = (y * y) >> 62;
        r <<= 1;
        if y >= 2u128 << 62 {
            y >>= 1;
            r |= 1;
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(k: u32, interpolate: bool, out: u32) -> Log2 {
        Log2::new(Log2Config {
            lut_bits: k,
            interpolate,
            out_frac_bits: out,
        })
        .unwrap()
    }

    fn check(u: &Log2, in_frac: u32, inputs: impl Iterator<Item = u128>) -> f64 {
        let bound = u.max_abs_error();
        let mut worst: f64 = 0.0;
        for x in inputs {
            let got = u.log2(x, in_frac).unwrap() as f64 * (-(u.out_frac_bits() as f64)).exp2();
            let want = (x as f64).log2() - in_frac as f64;
            let err = (got - want).abs();
            worst = worst.max(err);
            assert!(
                err <= bound,
                "log2({x}·2^-{in_frac}): got {got}, want {want}, err {err:e} > {bound:e}"
            );
        }
        worst
    }

    #[test]
    fn error_bound_holds_exhaustively_on_18_bit_inputs() {
        for &(k, interp, out) in &[
            (3, true, 8),
            (4, false, 8),
            (6, true, 16),
            (8, true, 24),
            (1, false, 4),
        ] {
            let u = unit(k, interp, out);
            let worst = check(&u, 10, 1..1u128 << 18);
            // The bound is not vacuous: the worst case uses a good part of it.
            assert!(
                worst > u.max_abs_error() / 8.0,
                "k={k}: worst {worst:e} vs bound {:e}",
                u.max_abs_error()
            );
        }
    }

    #[test]
    fn the_64_bit_path_is_the_128_bit_path() {
        let mut narrow_units = 0;
        for k in [1, 3, 6, 8, 12, 16] {
            for out in [1, 8, 16, 24, 40] {
                for interpolate in [true, false] {
                    let u = unit(k, interpolate, out);
                    if !u.narrow {
                        continue;
                    }
                    narrow_units += 1;
                    let mut x: u64 = 1;
                    while x < u64::MAX / 3 {
                        for m in [x, x + 1, x | (x >> 1), x.wrapping_mul(0x9e37_79b9) | 1] {
                            for in_frac in [0, 16, 48, 100, 4095] {
                                assert_eq!(
                                    u.log2_u64(m, in_frac),
                                    u.log2_wide(m as u128, in_frac),
                                    "k {k} out {out} interpolate {interpolate} x {m} in_frac {in_frac}"
                                );
                            }
                        }
                        x = x * 3 / 2 + 1;
                    }
                }
            }
        }
        // Most configurations, d3d11's (k 6, 16 bits) among them, take the 64-bit path.
        assert!(unit(6, true, 16).narrow);
        assert!(narrow_units >= 40, "{narrow_units}");
    }

    #[test]
    fn error_bound_holds_on_wide_inputs() {
        let u = unit(10, true, 30);
        let mut seq = vec![];
        let mut x: u128 = 3;
        while x < 1u128 << 120 {
            seq.extend([x, x + 1, x * 5 / 3, x * 2 - 1]);
            x = x * 7 / 4 + 1;
        }
        check(&u, 60, seq.into_iter());
    }

    #[test]
    fn powers_of_two_are_exact() {
        let u = unit(4, true, 12);
        for p in 0..100u32 {
            let got = u.log2(1u128 << p, 20).unwrap();
            assert_eq!(got, (p as i64 - 20) << 12);
        }
    }

    #[test]
    fn zero_has_no_log() {
        assert_eq!(unit(4, true, 8).log2(0, 0), None);
    }

    #[test]
    fn table_is_integer_exact_at_known_points() {
        // log2(1.5) = 0.5849625007211562; at 20 + 4 fraction bits.
        let u = unit(1, true, 20);
        let want = (0.5849625007211562f64 * (24f64).exp2()).round() as i64;
        assert!((u.lut[1] - want).abs() <= 1, "{} vs {want}", u.lut[1]);
        assert_eq!(u.lut[0], 0);
        assert_eq!(u.lut[2], 1 << 24);
    }
}
