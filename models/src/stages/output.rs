//! Output: the filtered colour (texel units, 0..=255 with fraction bits) to RGBA8, written
//! linear (the colour rounded) or sRGB-encoded (`output.encoding = "srgb"`: RGB through the
//! encoder below, alpha linear).

use super::sampler::Work;
use super::words::Fields;
use super::Fx;
use super::{Checks, Evaluated, Io, Num, Rom, Same, Scratch, Stage};
use crate::cost::{Datapath, Op};
use crate::fixed::rounding_error_ulps;
use crate::fixed::{Format, Rounder, Rounding};
use crate::signals::{Saturations, Signal};
use crate::srgb::{self, MAX_SRGB_FRAC_BITS};
use serde::{Deserialize, Serialize};

/// How the output writes colour channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OutputEncoding {
    /// The linear colour rounded to 8 bits (the image holds linear values).
    #[default]
    Linear,
    /// An sRGB render target: RGB encoded to sRGB codes, round to nearest in the sRGB domain;
    /// alpha linear.
    Srgb,
}

impl OutputEncoding {
    pub fn is_linear(&self) -> bool {
        *self == OutputEncoding::Linear
    }
}

/// Conversion of the filtered colour to RGBA8.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// The linear channels' rounding (all four when linear, alpha when sRGB).
    #[serde(default)]
    pub rounding: Rounding,
    /// Written only when not linear, so that a linear model serializes (and fingerprints) as
    /// it did before the key existed.
    #[serde(default, skip_serializing_if = "OutputEncoding::is_linear")]
    pub encoding: OutputEncoding,
}

impl OutputConfig {
    /// Per fragment: the colour rounded to 8 bits per channel (or the RGB encoder), the pixel
    /// register.
    pub fn datapath(&self, dp: &mut Datapath, color: &Format) {
        match self.encoding {
            OutputEncoding::Linear => {
                dp.add("round to 8 bits", Op::Round { bits: 8 }, 4).cmp(
                    "half/sticky of the dropped bits",
                    color.frac_bits,
                    4,
                );
            }
            OutputEncoding::Srgb => {
                dp.add("alpha: round to 8 bits", Op::Round { bits: 8 }, 1)
                    .cmp("alpha: half/sticky of the dropped bits", color.frac_bits, 1);
                SrgbEncoder::new(color.frac_bits).datapath(dp, 3);
            }
        }
        dp.reg("RGBA8 out", 32);
    }

    /// The frame's background as this output writes it: the scene's colour is linear, like
    /// every colour texsim computes, so an sRGB target encodes its RGB (exactly: an integer
    /// level is on every threshold table's grid).
    pub fn background(&self, bg: [u8; 4]) -> [u8; 4] {
        match self.encoding {
            OutputEncoding::Linear => bg,
            OutputEncoding::Srgb => {
                let e = SrgbEncoder::new(0);
                [
                    e.encode(bg[0] as i128, 0),
                    e.encode(bg[1] as i128, 0),
                    e.encode(bg[2] as i128, 0),
                    bg[3],
                ]
            }
        }
    }
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            rounding: Rounding::HalfEven,
            encoding: OutputEncoding::Linear,
        }
    }
}

/// The sRGB encoder of an output: a linear level (texel units, 0..=255) to the sRGB code that
/// rounds its encoded value to nearest. It compares the level, cut to `frac_bits` = the
/// input's fraction bits but at most 16 (where the threshold table is the same on every
/// machine, `srgb::tables_have_no_near_ties`), with the 255 thresholds (`srgb::encode_thresholds`):
/// exact for inputs of at most 16 fraction bits; wider inputs are truncated first, which moves a
/// code only for a level within 2^-16 below a threshold.
#[derive(Clone, Debug)]
pub struct SrgbEncoder {
    frac_bits: u32,
    thresholds: Vec<u64>,
}

impl SrgbEncoder {
    pub fn new(input_frac_bits: u32) -> Self {
        let frac_bits = input_frac_bits.min(MAX_SRGB_FRAC_BITS);
        SrgbEncoder {
            frac_bits,
            thresholds: srgb::encode_thresholds(frac_bits),
        }
    }

    /// The code of a linear level `raw` at `from_frac` (≥ the encoder's) fraction bits;
    /// negative levels give 0, levels beyond 255 give 255.
    #[inline]
    pub fn encode(&self, raw: i128, from_frac: u32) -> u8 {
        if raw <= 0 {
            return 0;
        }
        let x = raw >> (from_frac - self.frac_bits).min(127);
        srgb::encode(u64::try_from(x).unwrap_or(u64::MAX), &self.thresholds)
    }

    /// The float twin: the code of a real linear level (the count of the exact thresholds at
    /// or below it).
    pub fn encode_f64(level: f64) -> u8 {
        let t = float_thresholds();
        t.partition_point(|&t| t <= level) as u8
    }

    /// The real sRGB value (0..=255) of a linear level, clamped: what a code approximates.
    pub fn level_f64(level: f64) -> f64 {
        255.0 * srgb::to_srgb((level / 255.0).clamp(0.0, 1.0))
    }

    /// Bound on |code − level_f64(x)| for the fixed encode of x at `from_frac` fraction bits:
    /// half a code, plus the truncation's 2^-frac_bits at the steepest slope (12.92 codes per
    /// level, the linear segment) when the input had more bits.
    pub fn bound(&self, from_frac: u32) -> f64 {
        let cut = if from_frac > self.frac_bits {
            12.92 * (-(self.frac_bits as f64)).exp2()
        } else {
            0.0
        };
        0.5 + cut + 1e-9
    }

    /// The threshold table as a ROM: 255 entries of 8 + frac_bits bits (the largest is below
    /// 255·2^frac_bits).
    pub fn rom(&self) -> Rom {
        Rom {
            name: "srgb",
            width: 8 + self.frac_bits,
            frac_bits: self.frac_bits,
            entries: self.thresholds.clone(),
        }
    }

    /// `channels` encoders: the threshold table and a binary search of eight comparisons of
    /// 8 + frac_bits bits.
    pub fn datapath(&self, dp: &mut Datapath, channels: u64) {
        let w = 8 + self.frac_bits;
        dp.add(
            "sRGB encode thresholds",
            Op::Rom {
                entries: 255,
                width: w,
            },
            channels,
        )
        .cmp("sRGB encode: binary search", w, 8 * channels);
    }
}

/// 255·to_linear((k + ½)/255) for k in 0..255: the float encoder's thresholds.
fn float_thresholds() -> &'static [f64; 255] {
    static T: std::sync::OnceLock<[f64; 255]> = std::sync::OnceLock::new();
    T.get_or_init(|| std::array::from_fn(|k| 255.0 * srgb::to_linear((k as f64 + 0.5) / 255.0)))
}

/// The built output unit: the colour format's fraction bits dropped with the output rounding.
#[derive(Clone, Debug)]
pub struct OutputUnit {
    pub cfg: OutputConfig,
    rounder: Rounder,
    /// An sRGB target's encoder, and the colour's fraction bits it reads.
    srgb: Option<SrgbEncoder>,
    color_frac_bits: u32,
}

impl OutputUnit {
    /// `color` is the sampler's colour format (validated: at most 62 fraction bits).
    pub fn new(cfg: &OutputConfig, color: &Format) -> Self {
        OutputUnit {
            cfg: cfg.clone(),
            rounder: Rounder::new(color.frac_bits, cfg.rounding),
            srgb: (cfg.encoding == OutputEncoding::Srgb).then(|| SrgbEncoder::new(color.frac_bits)),
            color_frac_bits: color.frac_bits,
        }
    }

    /// Fixed: round the colour to an integer level with the output rounding mode and clamp.
    #[inline(always)]
    pub fn run_fixed(&self, c: &[i64; 4], sat: &mut Saturations) -> [u8; 4] {
        let r = c.map(|x| self.rounder.apply(x));
        // A colour beyond the 8-bit range counts in either encoding (one count a channel).
        let beyond = r.iter().filter(|v| !(0..=255).contains(*v)).count();
        if beyond > 0 {
            *sat.slot(Signal::OutputRgba8) += beyond as u64;
        }
        let mut out = r.map(|v| v.clamp(0, 255) as u8);
        if let Some(e) = &self.srgb {
            for ch in 0..3 {
                out[ch] = e.encode(c[ch] as i128, self.color_frac_bits);
            }
        }
        out
    }

    /// Float reference: round half-even and clamp, or encode RGB.
    pub fn run_float(&self, c: &[f64; 4]) -> [u8; 4] {
        let linear = output_float(c);
        match self.cfg.encoding {
            OutputEncoding::Linear => linear,
            OutputEncoding::Srgb => {
                let e = SrgbEncoder::encode_f64;
                [e(c[0]), e(c[1]), e(c[2]), linear[3]]
            }
        }
    }
}

/// Float reference of a linear output: round half-even and clamp.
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
        self.run_float(c)
    }

    fn dequantize(&self, y: &[u8; 4]) -> [u8; 4] {
        *y
    }

    fn roms(&self) -> Vec<Rom> {
        self.srgb.iter().map(SrgbEncoder::rom).collect()
    }

    /// Each level against the unrounded float colour; locally, one rounding of the fixed colour.
    /// An sRGB target's RGB is measured in the sRGB domain: against the encoded value of the
    /// float colour, and locally the encoder's bound.
    fn check<C: Checks>(&self, _: (), r: &Evaluated<'_, Self>, c: &mut C) {
        let levels = Format::new(8, 0, false);
        let (fx, fl) = (*r.fixed, *r.float);
        let mut unrounded_diff: f64 = 0.0;
        for ch in 0..4 {
            let (float_in, shadow_in) = (r.float_in[ch], r.shadow_in[ch]);
            // The compared values (clamped), the local bound, and the unrounded difference.
            let (want, shadow, bound, diff) = match &self.srgb {
                Some(e) if ch < 3 => {
                    let (want, shadow) = (
                        SrgbEncoder::level_f64(float_in),
                        SrgbEncoder::level_f64(shadow_in),
                    );
                    let bound = e.bound(self.color_frac_bits);
                    (want, shadow, bound, (shadow - want).abs())
                }
                _ => (
                    float_in.clamp(0.0, 255.0),
                    shadow_in.clamp(0.0, 255.0),
                    rounding_error_ulps(self.cfg.rounding),
                    (shadow_in - float_in).abs(),
                ),
            };
            c.end_to_end(Signal::OutputRgba8, &levels, fx[ch] as i64, want);
            c.local(
                Signal::OutputRgba8,
                (fx[ch] as f64 - shadow).abs(),
                bound,
                false,
            );
            if fx[ch] != fl[ch] {
                unrounded_diff = unrounded_diff.max(diff);
            }
        }
        c.output(fx, fl, unrounded_diff);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At up to 16 fraction bits the fixed encoder is the float one of the same real level, for
    /// every level of the grid; a wider input differs only within 2^-16 below a threshold.
    #[test]
    fn the_encoder_is_exact_to_16_bits_and_bounded_beyond() {
        for f in [0, 4, 8, 16] {
            let e = SrgbEncoder::new(f);
            let scale = (1i128 << f) as f64;
            for raw in 0..=(256i128 << f) {
                let x = raw as f64 / scale;
                assert_eq!(
                    e.encode(raw, f),
                    SrgbEncoder::encode_f64(x),
                    "f {f} raw {raw}"
                );
            }
        }
        let e = SrgbEncoder::new(50);
        let step = (-16f64).exp2();
        let mut moved = 0;
        for k in 0..255 {
            let t = 255.0 * srgb::to_linear((k as f64 + 0.5) / 255.0);
            for x in [
                t - 3.0 * step,
                t - step / 3.0,
                t,
                t + step / 3.0,
                t + 3.0 * step,
            ] {
                let raw = (x * (50f64).exp2()) as i128;
                let (fixed, float) = (
                    e.encode(raw, 50),
                    SrgbEncoder::encode_f64(raw as f64 / (50f64).exp2()),
                );
                if fixed != float {
                    moved += 1;
                    assert!(x < t + step && x >= t - step, "k {k} x {x}");
                }
                assert!((fixed as f64 - SrgbEncoder::level_f64(x)).abs() <= e.bound(50));
            }
        }
        assert!(moved > 0, "the truncation never showed");
        // Below 0 and above 255.
        assert_eq!(e.encode(-5, 50), 0);
        assert_eq!(SrgbEncoder::new(8).encode(300 << 8, 8), 255);
    }

    /// Every code's decoded value encodes back to the code; mid-grey is 188; the background of
    /// an sRGB target is encoded, alpha kept; a linear output writes it unchanged.
    #[test]
    fn codes_round_trip_and_the_background_is_encoded() {
        let e = SrgbEncoder::new(16);
        let table = srgb::decode_table(16);
        for c in 0..=255u8 {
            assert_eq!(e.encode(table[c as usize] as i128, 16), c);
        }
        assert_eq!(e.encode(((255i128 << 16) + 1) / 2, 16), 188);
        let srgb_out = OutputConfig {
            encoding: OutputEncoding::Srgb,
            ..OutputConfig::default()
        };
        assert_eq!(srgb_out.background([0, 255, 128, 77]), [0, 255, 188, 77]);
        assert_eq!(
            OutputConfig::default().background([1, 2, 3, 4]),
            [1, 2, 3, 4]
        );
        let unit = OutputUnit::new(&srgb_out, &Format::new(8, 8, false));
        let mut sat = Saturations::default();
        assert_eq!(
            unit.run_fixed(&[128 << 8, 0, 255 << 8, 100 << 8], &mut sat),
            [SrgbEncoder::encode_f64(128.0), 0, 255, 100]
        );
        assert_eq!(
            unit.run_float(&[128.0, 0.0, 255.0, 100.0]),
            [SrgbEncoder::encode_f64(128.0), 0, 255, 100]
        );
        // Out of range counts as it does for a linear output.
        unit.run_fixed(&[256 << 8, 0, 0, 0], &mut sat);
        assert_eq!(sat.total(), 1);
    }
}
