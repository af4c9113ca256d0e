//! Output: the filtered colour (texel units, 0..=255 with fraction bits) to RGBA8.

use crate::config::OutputConfig;
use crate::fixed::{round_shift_i64, Format};
use crate::signals::{Saturations, Signal};

/// Fixed: round the colour to an integer level with the output rounding mode and clamp.
#[inline]
pub fn output_fixed(
    cfg: &OutputConfig,
    color_fmt: &Format,
    c: &[i64; 4],
    sat: &mut Saturations,
) -> [u8; 4] {
    let mut out = [0u8; 4];
    for ch in 0..4 {
        let r = round_shift_i64(c[ch], color_fmt.frac_bits, cfg.rounding);
        if !(0..=255).contains(&r) {
            *sat.slot(Signal::OutputRgba8) += 1;
        }
        out[ch] = r.clamp(0, 255) as u8;
    }
    out
}

/// Float reference: round half-even and clamp.
#[inline]
pub fn output_float(c: &[f64; 4]) -> [u8; 4] {
    c.map(|x| x.round_ties_even().clamp(0.0, 255.0) as u8)
}
