//! Output: the filtered colour (texel units, 0..=255 with fraction bits) to RGBA8.

use super::sampler::Work;
use super::words::Fields;
use super::Fx;
use super::{Checks, Evaluated, Io, Num, Same, Scratch, Stage};
use crate::cost::{Datapath, Op};
use crate::fixed::rounding_error_ulps;
use crate::fixed::{Format, Rounder, Rounding};
use crate::signals::{Saturations, Signal};
use serde::{Deserialize, Serialize};

/// Conversion of the filtered colour to RGBA8.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    #[serde(default)]
    pub rounding: Rounding,
}

impl OutputConfig {
    /// Per fragment: the colour rounded to 8 bits per channel, the pixel register.
    pub fn datapath(&self, dp: &mut Datapath, color: &Format) {
        dp.add("round to 8 bits", Op::Round { bits: 8 }, 4)
            .cmp("half/sticky of the dropped bits", color.frac_bits, 4)
            .reg("RGBA8 out", 32);
    }
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            rounding: Rounding::HalfEven,
        }
    }
}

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

/// The displayed RGBA8 of a filtered colour.
impl Stage for OutputUnit {
    const NAME: &'static str = "output";
    type Ctx<'a> = ();
    type In = [Num; 4];
    type Out = Same<[u8; 4]>;
    const UNIT: &'static str = "output";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        f.nums(format_args!("color"), "sampler.color", x);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        f.levels(format_args!("rgba"), y);
    }

    #[inline(always)]
    fn fixed<W: Work>(&self, _: (), c: &[i64; 4], io: &mut Io<'_, W>) -> [u8; 4] {
        self.run_fixed(c, io.sat)
    }

    fn float(&self, _: (), c: &[f64; 4], _: &mut Scratch) -> [u8; 4] {
        output_float(c)
    }

    fn dequantize(&self, y: &[u8; 4]) -> [u8; 4] {
        *y
    }

    /// Each level against the unrounded float colour; locally, one rounding of the fixed colour.
    fn check<C: Checks>(&self, _: (), r: &Evaluated<'_, Self>, c: &mut C) {
        let levels = Format::new(8, 0, false);
        let bound = rounding_error_ulps(self.cfg.rounding);
        let (fx, fl) = (*r.fixed, *r.float);
        let mut unrounded_diff: f64 = 0.0;
        for ch in 0..4 {
            let want = r.float_in[ch].clamp(0.0, 255.0);
            c.end_to_end(Signal::OutputRgba8, &levels, fx[ch] as i64, want);
            let clamped = r.shadow_in[ch].clamp(0.0, 255.0);
            c.local(
                Signal::OutputRgba8,
                (fx[ch] as f64 - clamped).abs(),
                bound,
                false,
            );
            if fx[ch] != fl[ch] {
                unrounded_diff = unrounded_diff.max((r.shadow_in[ch] - r.float_in[ch]).abs());
            }
        }
        c.output(fx, fl, unrounded_diff);
    }
}
