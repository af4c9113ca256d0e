//! Output: the filtered colour (texel units, 0..=255 with fraction bits) to RGBA8.

use crate::config::OutputConfig;
use crate::fixed::{Format, Rounder};
use crate::signals::{Saturations, Signal};

/// The built output unit: the colour format's fraction bits dropped with the output rounding.
#[derive(Clone, Debug)]
pub struct OutputUnit {
    pub cfg: OutputConfig,
    rounder: Rounder,
}

impl OutputUnit {
    /// `color` is the sampler's colour format (validated: at most 62 fraction bits).
    pub fn new(cfg: &OutputConfig, color: &Format) -> Self {
        OutputUnit {
            cfg: cfg.clone(),
            rounder: Rounder::new(color.frac_bits, cfg.rounding),
        }
    }

    /// Fixed: round the colour to an integer level with the output rounding mode and clamp.
    #[inline]
    pub fn run_fixed(&self, c: &[i64; 4], sat: &mut Saturations) -> [u8; 4] {
        let mut out = [0u8; 4];
        for ch in 0..4 {
            let r = self.rounder.apply(c[ch]);
            if !(0..=255).contains(&r) {
                *sat.slot(Signal::OutputRgba8) += 1;
            }
            out[ch] = r.clamp(0, 255) as u8;
        }
        out
    }
}

/// Float reference: round half-even and clamp.
#[inline]
pub fn output_float(c: &[f64; 4]) -> [u8; 4] {
    c.map(|x| x.round_ties_even().clamp(0.0, 255.0) as u8)
}
