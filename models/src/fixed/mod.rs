//! Fixed-point formats with run-time widths.
//!
//! A value is a raw integer (`i64`, products in `i128`) in units of 2^-frac_bits; its [`Format`]
//! travels beside it, not inside it. Every operation names its output format, so rounding and
//! overflow handling happen exactly where the hardware would round. Only integer arithmetic is used
//! here; the `f64` helpers at the bottom exist for reports and for the compare, never for results.

use serde::{Deserialize, Serialize};

use crate::error::KeyError;

mod convert;
mod lanes;
mod quantizer;
pub use convert::*;
pub use lanes::{LaneLerp, LaneRounder, Packed};
pub use quantizer::{ExpQuantizer, Quantizer, Rounder, WideQuantizer};

/// How bits below the output's resolution are dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Rounding {
    /// Drop the bits (towards −∞ in two's complement): the cheapest hardware.
    Truncate,
    /// Add half an output ULP, then drop the bits.
    HalfUp,
    /// Round to nearest, ties to the even neighbour (unbiased).
    #[default]
    HalfEven,
}

/// What happens to a value outside the format's range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Overflow {
    /// Clamp to the nearest representable value (and count it).
    #[default]
    Saturate,
    /// Keep the low bits, as an unguarded adder would (and count it).
    Wrap,
}

/// The largest `int_bits + frac_bits` a format may have: raw magnitudes stay below 2^62, so a
/// product of two raws fits an `i128` with room for sums of up to eight products.
pub const MAX_MAGNITUDE_BITS: u32 = 62;

/// A fixed-point format: `int_bits` integer and `frac_bits` fraction bits, plus a sign bit when
/// `signed`. Raw range: signed [−2^(i+f), 2^(i+f) − 1], unsigned [0, 2^(i+f) − 1].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Format {
    pub int_bits: u32,
    pub frac_bits: u32,
    #[serde(default)]
    pub signed: bool,
    #[serde(default)]
    pub rounding: Rounding,
    #[serde(default)]
    pub overflow: Overflow,
}

/// Check a stage's formats: each valid, and signed where its value can be negative. The keys
/// are the formats' (relative to the stage's table).
pub fn check_formats(formats: &[(&str, &Format, bool)]) -> Result<(), KeyError> {
    for &(key, f, must_be_signed) in formats {
        f.validate().map_err(|e| e.within(key))?;
        if must_be_signed && !f.signed {
            return Err(KeyError::new(
                key,
                "must be signed (the value can be negative)",
            ));
        }
    }
    Ok(())
}

impl Format {
    pub const fn new(int_bits: u32, frac_bits: u32, signed: bool) -> Self {
        Format {
            int_bits,
            frac_bits,
            signed,
            rounding: Rounding::HalfEven,
            overflow: Overflow::Saturate,
        }
    }

    pub const fn with_rounding(mut self, rounding: Rounding) -> Self {
        self.rounding = rounding;
        self
    }

    pub const fn with_overflow(mut self, overflow: Overflow) -> Self {
        self.overflow = overflow;
        self
    }

    /// Check the widths; the message names the offending field and the valid range (the
    /// caller places the error at the format's key).
    pub fn validate(&self) -> Result<(), KeyError> {
        if self.frac_bits > MAX_MAGNITUDE_BITS {
            return Err(KeyError::new(
                "frac_bits",
                format!(
                    "= {} is out of range (expected 0..={MAX_MAGNITUDE_BITS})",
                    self.frac_bits
                ),
            ));
        }
        if self.int_bits > MAX_MAGNITUDE_BITS {
            return Err(KeyError::new(
                "int_bits",
                format!(
                    "= {} is out of range (expected 0..={MAX_MAGNITUDE_BITS})",
                    self.int_bits
                ),
            ));
        }
        let total = self.int_bits + self.frac_bits;
        if total == 0 || total > MAX_MAGNITUDE_BITS {
            return Err(KeyError::value(format!(
                "int_bits + frac_bits = {total} is out of range (expected 1..={MAX_MAGNITUDE_BITS})"
            )));
        }
        Ok(())
    }

    /// Bits of magnitude (without the sign bit).
    #[inline]
    pub fn magnitude_bits(&self) -> u32 {
        self.int_bits + self.frac_bits
    }

    /// Bits that bound any raw value's magnitude: |raw| < 2^abs_bits (|min_raw| is 2^magnitude).
    #[inline]
    pub fn abs_bits(&self) -> u32 {
        self.magnitude_bits() + 1
    }

    /// Total storage bits, sign included.
    pub fn total_bits(&self) -> u32 {
        self.magnitude_bits() + self.signed as u32
    }

    #[inline]
    pub fn max_raw(&self) -> i64 {
        (1i64 << self.magnitude_bits()) - 1
    }

    #[inline]
    pub fn min_raw(&self) -> i64 {
        if self.signed {
            -(1i64 << self.magnitude_bits())
        } else {
            0
        }
    }

    /// The raw value of 1.0 (may exceed the range when int_bits = 0).
    #[inline]
    pub fn one_raw(&self) -> i128 {
        1i128 << self.frac_bits
    }

    /// Bring a raw value with `from_frac` fraction bits into this format: round to `frac_bits`
    /// with this format's rounding mode, then handle overflow. `overflows` counts out-of-range
    /// results (saturated or wrapped).
    #[inline(always)]
    pub fn requantize(&self, raw: i128, from_frac: u32, overflows: &mut u64) -> i64 {
        if from_frac >= self.frac_bits {
            let shift = from_frac - self.frac_bits;
            // Fast path: the value fits an i64 (the common case at realistic widths).
            if shift < 63 && raw == raw as i64 as i128 {
                let r = round_shift_i64(raw as i64, shift, self.rounding);
                if r >= self.min_raw() && r <= self.max_raw() {
                    return r;
                }
                return self.fit(r as i128, overflows);
            }
            self.fit(round_shift(raw, shift, self.rounding), overflows)
        } else {
            self.fit(raw << (self.frac_bits - from_frac), overflows)
        }
    }

    /// Handle overflow of a raw value already at this format's resolution.
    #[inline]
    pub fn fit(&self, raw: i128, overflows: &mut u64) -> i64 {
        let (lo, hi) = (self.min_raw(), self.max_raw());
        if raw >= lo as i128 && raw <= hi as i128 {
            return raw as i64;
        }
        *overflows += 1;
        match self.overflow {
            Overflow::Saturate => {
                if raw < lo as i128 {
                    lo
                } else {
                    hi
                }
            }
            Overflow::Wrap => {
                let bits = self.total_bits();
                let mask = (1i128 << bits) - 1;
                let low = raw & mask;
                if self.signed && (low >> (bits - 1)) & 1 == 1 {
                    (low - (1i128 << bits)) as i64
                } else {
                    low as i64
                }
            }
        }
    }

    /// The value of a raw number (for reports and the compare only).
    #[inline]
    pub fn to_f64(&self, raw: i64) -> f64 {
        raw as f64 * self.ulp()
    }

    /// Size of one unit in the last place.
    #[inline]
    pub fn ulp(&self) -> f64 {
        (-(self.frac_bits as f64)).exp2()
    }

    /// The error bound of one rounding into this format, in value units.
    #[inline]
    pub fn rounding_error(&self) -> f64 {
        convert::rounding_error_ulps(self.rounding) * self.ulp()
    }

    /// Largest representable value.
    pub fn max_value(&self) -> f64 {
        self.to_f64(self.max_raw())
    }
}

/// Shift right by `shift` bits with the given rounding. Exact integer arithmetic.
#[inline]
pub fn round_shift(raw: i128, shift: u32, rounding: Rounding) -> i128 {
    if shift == 0 {
        return raw;
    }
    if shift >= 127 {
        // Everything is below the resolution: the result is 0 or −1 (truncate) or 0 (nearest).
        return match rounding {
            Rounding::Truncate if raw < 0 => -1,
            _ => 0,
        };
    }
    let floor = raw >> shift;
    if shift < 64 {
        // The remainder and the half fit a u64 (rem + 1 ≤ 2^63 cannot overflow).
        let rem = raw as u64 & (u64::MAX >> (64 - shift));
        let half = 1u64 << (shift - 1);
        return floor
            + match rounding {
                Rounding::Truncate => 0,
                Rounding::HalfUp => (rem >= half) as i128,
                Rounding::HalfEven => ((rem + (floor as u64 & 1)) > half) as i128,
            };
    }
    match rounding {
        Rounding::Truncate => floor,
        Rounding::HalfUp => {
            floor + ((raw & ((1i128 << shift) - 1)) >= (1i128 << (shift - 1))) as i128
        }
        Rounding::HalfEven => {
            // Up when rem > half, or rem == half and floor is odd: one comparison, no branch.
            let rem = raw & ((1i128 << shift) - 1);
            floor + ((rem + (floor & 1)) > (1i128 << (shift - 1))) as i128
        }
    }
}

/// [`round_shift`] on an `i64` (shift < 63): the same rounding, cheaper where widths allow.
#[inline]
pub fn round_shift_i64(raw: i64, shift: u32, rounding: Rounding) -> i64 {
    if shift == 0 {
        return raw;
    }
    let floor = raw >> shift;
    match rounding {
        Rounding::Truncate => floor,
        // floor + (rem ≥ half): no addition that could overflow.
        Rounding::HalfUp => floor + ((raw & ((1i64 << shift) - 1)) >= (1i64 << (shift - 1))) as i64,
        Rounding::HalfEven => {
            let rem = raw & ((1i64 << shift) - 1);
            floor + ((rem + (floor & 1)) > (1i64 << (shift - 1))) as i64
        }
    }
}

/// num / den (den > 0) rounded with `rounding`, exactly: a divider by a small integer.
#[inline]
pub fn div_round(num: i128, den: i128, rounding: Rounding) -> i128 {
    debug_assert!(den > 0);
    // Most quotients of the effect stages have 64-bit operands: one hardware division for
    // them instead of the 128-bit library routine (the same integers).
    if let (Ok(n), Ok(d)) = (i64::try_from(num), i64::try_from(den)) {
        return div_round_i64(n, d, rounding) as i128;
    }
    if den & (den - 1) == 0 {
        return round_shift(num, den.trailing_zeros(), rounding);
    }
    // The floor quotient and its remainder (den > 0).
    let (mut q, mut r) = (num / den, num % den);
    if r < 0 {
        q -= 1;
        r += den;
    }
    // r against den − r rather than 2·r against den: nothing can overflow. `|` and `&`, not
    // `||` and `&&`: the tie test is data and should cost no branch.
    let rest = den - r;
    let up = match rounding {
        Rounding::Truncate => false,
        Rounding::HalfUp => r >= rest,
        Rounding::HalfEven => (r > rest) | ((r == rest) & (q & 1 == 1)),
    };
    q + up as i128
}

/// [`div_round`] on 64 bits.
#[inline]
pub fn div_round_i64(num: i64, den: i64, rounding: Rounding) -> i64 {
    // A power of two (N probes of footprint assembly, their weights' total): the shift rounds
    // the same, without the division's latency.
    if den & (den - 1) == 0 {
        return round_shift_i64(num, den.trailing_zeros(), rounding);
    }
    // One hardware division gives both (den > 0); then the floor.
    let (mut q, mut r) = (num / den, num % den);
    if r < 0 {
        q -= 1;
        r += den;
    }
    let rest = den - r;
    let up = match rounding {
        Rounding::Truncate => false,
        Rounding::HalfUp => r >= rest,
        Rounding::HalfEven => (r > rest) | ((r == rest) & (q & 1 == 1)),
    };
    q + up as i64
}

/// Position of the most significant set bit of a positive value (0 for 1).
#[inline]
pub fn leading_one(x: u128) -> u32 {
    debug_assert!(x > 0);
    127 - x.leading_zeros()
}

#[cfg(test)]
mod tests;
