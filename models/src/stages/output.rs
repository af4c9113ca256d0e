//! Output: the filtered colour (texel units, 0..=255 with fraction bits) to RGBA8.

use crate::config::OutputConfig;
use crate::fixed::{round_shift, Format};
use crate::signals::{Saturations, Signal};

/// Fixed: round the colour to an integer level with the output rounding mode and clamp.
#[inline]
pub fn output_fixed(
    cfg: &OutputConfig,
    color_fmt: &Format,
    c: &[i64; 4],
    sat: &mut Saturations,
) -> [u8; 4] {
    c.map(|x| {
        let r = round_shift(x as i128, color_fmt.frac_bits, cfg.rounding);
        if !(0..=255).contains(&r) {
            *sat.slot(Signal::OutputRgba8) += 1;
        }
        r.clamp(0, 255) as u8
    })
}

/// Float reference: round half-even and clamp.
#[inline]
pub fn output_float(c: &[f64; 4]) -> [u8; 4] {
    c.map(|x| x.round_ties_even().clamp(0.0, 255.0) as u8)
}
