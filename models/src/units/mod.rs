//! Functional units as hardware builds them, each with its own widths: reciprocal (LUT + Newton),
//! log2 (leading one + mantissa LUT), square root, CORDIC, the vector unit (dot, cross,
//! normalise), reciprocal square root (LUT + Newton) with the normaliser and the divider built on
//! it, and the environment texels' stored formats. Multipliers are plain `i128` products
//! requantized to a named output [`Format`](crate::fixed::Format). Each unit lists its operators
//! for the cost model (`datapath`).

pub mod cordic;
pub mod divide;
pub mod hdr;
pub mod log2;
pub mod recip;
pub mod rsqrt;
pub mod sqrt;
pub mod vector;

pub use divide::{DivideConfig, DivideMethod, Divider};
pub use hdr::EnvEncoding;
pub use log2::{Log2, Log2Config};
pub use recip::{RecipConfig, Reciprocal};
pub use rsqrt::{NormalizeConfig, NormalizeMethod, Normalizer, Rsqrt};

use crate::fixed::{round_shift, Format};

/// Requantize `raw` with a fraction-bit count that may be negative or larger than any format's
/// (`from_frac` as i64): a helper for units whose result exponent is data-dependent.
#[inline]
pub(crate) fn requantize_exp(out: &Format, raw: i128, from_frac: i64, overflows: &mut u64) -> i64 {
    let to = out.frac_bits as i64;
    if from_frac >= to {
        match u32::try_from(from_frac) {
            // `requantize` has the i64 fast path (the common case: a unit's mantissa).
            Ok(from) => out.requantize(raw, from, overflows),
            Err(_) => {
                let shift = (from_frac - to).min(127) as u32;
                out.fit(round_shift(raw, shift, out.rounding), overflows)
            }
        }
    } else {
        let shift = to - from_frac;
        if raw == 0 {
            return 0;
        }
        if shift > 125 - (128 - raw.unsigned_abs().leading_zeros()) as i64 {
            // Would not fit even an i128: certainly beyond the format.
            return out.fit(if raw < 0 { i128::MIN } else { i128::MAX }, overflows);
        }
        out.fit(raw << shift, overflows)
    }
}
