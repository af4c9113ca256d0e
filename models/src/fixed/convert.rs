//! Conversions at the edges of the fixed-point world: IEEE inputs from a trace (integer-only
//! decoding of the bits) and the float reference's values rounded onto a format's grid (for the
//! compare).

use super::{round_shift, Format, Rounding};

/// Convert an `f32` input (from a trace) to `format` using only integer operations on its bits:
/// the exact value m·2^e is rounded with the format's rounding mode and fitted. NaN becomes 0 and
/// counts as an overflow (the trace reader refuses NaN, so this is a last line of defence);
/// infinities saturate.
pub fn from_f32(format: &Format, x: f32, overflows: &mut u64) -> i64 {
    let bits = x.to_bits();
    let negative = bits >> 31 == 1;
    let exp_field = ((bits >> 23) & 0xff) as i32;
    let frac_field = (bits & 0x7f_ffff) as i128;
    if exp_field == 0xff {
        *overflows += 1;
        if frac_field != 0 {
            return 0;
        }
        return if negative {
            format.min_raw()
        } else {
            format.max_raw()
        };
    }
    // value = mantissa · 2^(exp), mantissa an integer of up to 24 bits.
    let (mantissa, exp) = if exp_field == 0 {
        (frac_field, -149)
    } else {
        (frac_field | (1 << 23), exp_field - 150)
    };
    let signed_mantissa = if negative { -mantissa } else { mantissa };
    // raw = value · 2^frac = mantissa · 2^(exp + frac)
    let shift = exp + format.frac_bits as i32;
    let raw = if shift >= 0 {
        if shift > 100 {
            // Far beyond any format's range.
            *overflows += 1;
            return if negative {
                format.min_raw()
            } else {
                format.max_raw()
            };
        }
        signed_mantissa << shift
    } else {
        round_shift(signed_mantissa, (-shift) as u32, format.rounding)
    };
    format.fit(raw, overflows)
}

/// The float reference's value on `format`'s grid, rounded half-even as the compare requires,
/// without range limits (so an out-of-range reference shows as a large difference, not a clamp).
/// Returns `None` for NaN.
pub fn grid_of_f64(format: &Format, x: f64) -> Option<i128> {
    if x.is_nan() {
        return None;
    }
    let scaled = x * (format.frac_bits as f64).exp2();
    let r = scaled.round_ties_even();
    if r >= i128::MAX as f64 {
        Some(i128::MAX)
    } else if r <= i128::MIN as f64 {
        Some(i128::MIN)
    } else {
        Some(r as i128)
    }
}

/// Saturating conversion of a grid value to the format's raw range (for reports).
pub fn clamp_to_format(format: &Format, raw: i128) -> i64 {
    raw.clamp(format.min_raw() as i128, format.max_raw() as i128) as i64
}

/// The rounding error bound of one rounding step, in ULPs of the output.
pub fn rounding_error_ulps(rounding: Rounding) -> f64 {
    match rounding {
        Rounding::Truncate => 1.0,
        Rounding::HalfUp | Rounding::HalfEven => 0.5,
    }
}
