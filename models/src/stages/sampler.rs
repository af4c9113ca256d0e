//! Trilinear sampling: two bilinear samples on levels ⌊λ⌋ and ⌊λ⌋ + 1 blended by frac(λ).
//!
//! The filter is a tree of lerps, a + w·(b − a), each rounded once to the colour format. A lerp
//! of equal inputs returns them exactly and a lerp stays between its inputs for any rounding
//! mode, so a constant texture filters to exactly that constant and the result lies within the
//! texels read (the two invariants D3D11 asks for) by construction.

use super::aniso::AnisoOut;
use super::filter::{Filter, FilterUnits};
use super::interp::FragmentUv;
use super::lod::LodOut;
use super::lod::TexDims;
use super::words::Fields;
use super::Fx;
use super::F64_SLACK;
use super::{Checks, Eval, Evaluated, FetchIn, Io, Num, Scratch, Stage};
use crate::cost::{bits, Datapath, Op};
use crate::error::KeyError;
use crate::fixed::check_formats;
use crate::fixed::{round_shift, rounding_error_ulps, Format, LaneLerp, LaneRounder, Packed};
use crate::fixed::{Quantizer, Rounder};
use crate::formats::{ColorSpace, Decoder};
use crate::signals::{Saturations, Signal};
use crate::texture::{bilinear_f64, Level, Texture, WrapMode};
use crate::wide::WideLevel;
use serde::{Deserialize, Serialize};

/// Trilinear sampling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerConfig {
    /// Texel coordinate s = u·W − ½; `frac_bits` is the sub-texel (bilinear weight) precision.
    pub texel_coord: Format,
    /// Filtered colour in texel units (0..=255): int_bits ≥ 8, unsigned.
    pub color: Format,
    /// Fraction bits of the sRGB decode table's linear values (texel units, round to nearest):
    /// 0..=16; a table wider than `color.frac_bits` is cut to it (the extra bits could not
    /// reach the filter). Used only by sRGB textures.
    #[serde(default = "default_srgb_frac_bits")]
    pub srgb_frac_bits: u32,
    /// Fraction bits (texel units) of a 16-bit or float texel as its decoder gives it to the
    /// filter, rounded to nearest once: 0..=16, cut to `color.frac_bits` like the sRGB table.
    /// Used only by textures of `r16`, `rg16`, `rgba16f`, `rgb9e5`.
    #[serde(default = "default_wide_frac_bits")]
    pub wide_frac_bits: u32,
    /// The texel decoders the unit has (`bc1`, `bc3`, `bc4`, `bc5`, `bc7`, `srgb`, `unorm16`,
    /// `half`, `rgb9e5`); a trace with a texture that needs another is refused. The 8-bit
    /// linear formats need none.
    #[serde(default)]
    pub decoders: Vec<Decoder>,
}

fn default_srgb_frac_bits() -> u32 {
    4
}

fn default_wide_frac_bits() -> u32 {
    8
}

/// Widest `wide_frac_bits`.
pub const MAX_WIDE_FRAC_BITS: u32 = 16;

impl SamplerConfig {
    /// One bilinear unit's operators: the two texel coordinates (u·size − ½ rounded), the wrap
    /// of both neighbours, four texel addresses, and per channel two row lerps and the column
    /// lerp (difference, product by the weight, sum, rounding). `uv` is the coordinate format
    /// in; `address_bits` the width of a texel address. With the sRGB decoder the row lerps take
    /// texels of 8 + `srgb_frac_bits` bits.
    pub fn bilinear_datapath(&self, dp: &mut Datapath, uv: &Format, address_bits: u32) {
        let int = self.texel_coord.int_bits + 1;
        let frac = self.texel_coord.frac_bits;
        let color = bits(&self.color);
        // The widest texel a decoder hands the row lerps: 8-bit codes, sRGB at 8 + its table's
        // fraction bits, a 16-bit or float texel at the colour format's integer bits + its own.
        let srgb = match self.decoders.contains(&Decoder::Srgb) {
            true => 9 + self.srgb_table_frac_bits(),
            false => 9,
        };
        let wide = match self.decoders.iter().any(|d| d.wide()) {
            true => self.color.int_bits + 1 + self.wide_decode_frac_bits(),
            false => 9,
        };
        let texel_diff = srgb.max(wide);
        dp.mul("u·size, v·size", bits(uv), 16, 2)
            .adder("− ½", bits(uv) + 17, 2)
            .round("texel coordinates", &self.texel_coord, 2)
            .adder("neighbour", int, 2)
            .cmp("wrap", int, 4)
            .add(
                "wrap select",
                Op::Mux {
                    bits: int,
                    inputs: 3,
                },
                4,
            )
            .mul("texel address: row·pitch", int, int, 4)
            .adder("texel address", address_bits, 4)
            .adder("row lerp: b − a", texel_diff, 8)
            .mul("row lerp: (b − a)·w", texel_diff, frac, 8)
            .adder("row lerp: a + …", color, 8)
            .round("row lerp", &self.color, 8)
            .adder("column lerp: b − a", color + 1, 4)
            .mul("column lerp: (b − a)·w", color + 1, frac, 4)
            .adder("column lerp: a + …", color, 4)
            .round("column lerp", &self.color, 4)
            .reg("colour out", 4 * color as u64);
    }

    /// The trilinear blend of two bilinear results by the LOD weight (`lod_frac_bits`), per
    /// channel.
    pub fn level_lerp_datapath(&self, dp: &mut Datapath, lod_frac_bits: u32) {
        let color = bits(&self.color);
        dp.adder("b − a", color + 1, 4)
            .mul("(b − a)·λ frac", color + 1, lod_frac_bits, 4)
            .adder("a + …", color, 4)
            .round("level lerp", &self.color, 4);
    }

    /// Check every width; keys relative to `sampler`.
    pub fn validate(&self) -> Result<(), KeyError> {
        check_formats(&[
            ("texel_coord", &self.texel_coord, true),
            ("color", &self.color, false),
        ])?;
        let c = &self.color;
        if c.signed || c.int_bits < 8 {
            let message = format!(
                "must be unsigned with int_bits >= 8 to hold 0..=255 (got int_bits = {})",
                c.int_bits
            );
            return Err(KeyError::new("color", message));
        }
        let max = crate::srgb::MAX_SRGB_FRAC_BITS;
        if self.srgb_frac_bits > max {
            let message = format!(
                "= {} is out of range (expected 0..={max})",
                self.srgb_frac_bits
            );
            return Err(KeyError::new("srgb_frac_bits", message));
        }
        if self.wide_frac_bits > MAX_WIDE_FRAC_BITS {
            let message = format!(
                "= {} is out of range (expected 0..={MAX_WIDE_FRAC_BITS})",
                self.wide_frac_bits
            );
            return Err(KeyError::new("wide_frac_bits", message));
        }
        Ok(())
    }

    /// The wide texels' decoded width as built: `wide_frac_bits`, at most the colour format's.
    pub fn wide_decode_frac_bits(&self) -> u32 {
        self.wide_frac_bits.min(self.color.frac_bits)
    }

    /// The sRGB table's width as built: `srgb_frac_bits`, at most the colour format's.
    pub fn srgb_table_frac_bits(&self) -> u32 {
        self.srgb_frac_bits.min(self.color.frac_bits)
    }

    /// The texel decoders: per texel of a bilinear quad, the BC block decoders' palettes and
    /// index selects, and per texel and colour channel the sRGB table (a ROM of 256 linear
    /// values at 8 + `srgb_frac_bits` bits).
    pub fn decoder_datapath(&self, dp: &mut Datapath) {
        for d in &self.decoders {
            match d {
                Decoder::Bc1 | Decoder::Bc3 => {
                    // Two interpolants per channel: 2a + b (10 bits) and the constant ÷3.
                    dp.adder("bc1 palette: 2a + b", 10, 4 * 6)
                        .mul("bc1 palette: ÷3 (constant)", 10, 9, 4 * 6)
                        .cmp("bc1 mode: c0 > c1", 16, 4)
                        .add(
                            "bc1 index select",
                            Op::Mux {
                                bits: 25,
                                inputs: 4,
                            },
                            4,
                        );
                    if *d == Decoder::Bc3 {
                        bc4_channel_datapath(dp, "bc3 alpha", 1);
                    }
                }
                Decoder::Bc4 => bc4_channel_datapath(dp, "bc4", 1),
                Decoder::Bc5 => bc4_channel_datapath(dp, "bc5", 2),
                Decoder::Srgb => {
                    dp.add(
                        "srgb decode table",
                        Op::Rom {
                            entries: 256,
                            width: 8 + self.srgb_table_frac_bits(),
                        },
                        4 * 3,
                    );
                }
                Decoder::Bc7 => bc7_datapath(dp),
                Decoder::Unorm16 | Decoder::Half | Decoder::Rgb9e5 => {
                    self.wide_datapath(dp, *d);
                }
            }
        }
    }

    /// A 16-bit or float decoder, per texel of a bilinear quad and channel of the widest
    /// format it serves (UNORM16: R16 and RG16, two; half: RGBA16F, four; RGB9E5: three):
    /// UNORM16 is a constant multiply by 255/65535 at the decoded width; a half or RGB9E5
    /// channel a multiply of its mantissa by 255, a barrel shift by its exponent, the rounding
    /// and the clamp to the colour format (a half's ∞/NaN detect beside it).
    fn wide_datapath(&self, dp: &mut Datapath, d: Decoder) {
        let out = self.color.int_bits + self.wide_decode_frac_bits();
        let channels = crate::formats::ALL_FORMATS
            .iter()
            .filter(|f| f.decoder() == Some(d))
            .map(|f| f.channels() as u64)
            .max()
            .unwrap_or(4);
        let n = 4 * channels;
        match d {
            Decoder::Unorm16 => {
                dp.mul("unorm16 decode: c·255/65535 (constant)", 16, out + 1, n)
                    .add("unorm16 decode: round", Op::Round { bits: out }, n);
            }
            _ => {
                let (what, mant, exp) = match d {
                    Decoder::Half => ("half", 11, 5),
                    _ => ("rgb9e5", 9, 5),
                };
                dp.mul(&format!("{what} decode: m·255 (constant)"), mant, 8, n)
                    .add(
                        &format!("{what} decode: shift by the exponent"),
                        Op::Shift {
                            bits: out.max(mant + 8),
                            range: 1 << exp,
                        },
                        n,
                    )
                    .add(&format!("{what} decode: round"), Op::Round { bits: out }, n)
                    .cmp(&format!("{what} decode: clamp"), out, n);
                if d == Decoder::Half {
                    dp.cmp("half decode: ∞/NaN", 5, n);
                }
            }
        }
    }
}

/// A BC7 decoder per texel of a bilinear quad: the mode's priority encoder, the partition and
/// anchor tables, the index's extraction from its variable position, the weight tables, the
/// endpoint select, the palette interpolation ((64 − w)·e0 + w·e1 + 32) >> 6 per channel (colour
/// and alpha weights apart) and the rotation's channel swap.
fn bc7_datapath(dp: &mut Datapath) {
    let n = 4;
    dp.cmp("bc7 mode: priority encoder", 8, n)
        .add(
            "bc7 partition table",
            Op::Rom {
                entries: 128,
                width: 32,
            },
            n,
        )
        .add(
            "bc7 anchor table",
            Op::Rom {
                entries: 64,
                width: 12,
            },
            n,
        )
        .add(
            "bc7 index extraction",
            Op::Shift {
                bits: 4,
                range: 128,
            },
            2 * n,
        )
        .add(
            "bc7 weight table",
            Op::Rom {
                entries: 16,
                width: 7,
            },
            2 * n,
        )
        .add(
            "bc7 endpoint select",
            Op::Mux {
                bits: 64,
                inputs: 3,
            },
            n,
        )
        .mul("bc7 palette: w·e", 8, 7, 4 * 2 * n)
        .adder("bc7 palette: sum + 32", 15, 4 * n)
        .add("bc7 rotation", Op::Mux { bits: 8, inputs: 4 }, 4 * n);
}

/// A BC4 channel decoder per texel of a bilinear quad: six interpolants w0·a + w1·b (3-bit
/// weights) and the constant ÷7 or ÷5, the mode compare, the 8-way index select.
fn bc4_channel_datapath(dp: &mut Datapath, what: &str, channels: u64) {
    let n = 4 * channels;
    dp.mul(&format!("{what} palette: w·e"), 8, 3, n * 12)
        .adder(&format!("{what} palette: sum"), 11, n * 6)
        .mul(
            &format!("{what} palette: ÷7 or ÷5 (constant)"),
            11,
            9,
            n * 6,
        )
        .cmp(&format!("{what} mode: e0 > e1"), 8, n)
        .add(
            &format!("{what} index select"),
            Op::Mux { bits: 8, inputs: 8 },
            n,
        );
}

/// Per-fragment work of the sampler, charged later by the cycle model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SampleWork {
    /// Trilinear probes (1 per fragment for trilinear, N for anisotropic filters).
    pub probes: u64,
    pub bilinear_samples: u64,
    pub texel_reads: u64,
}

impl SampleWork {
    /// Charge `probes` trilinear probes that read one level (or two when `two_levels`).
    #[inline]
    pub fn charge_trilinear(&mut self, two_levels: bool, probes: u64) {
        let levels = 1 + two_levels as u64;
        self.probes += probes;
        self.bilinear_samples += probes * levels;
        self.texel_reads += 4 * probes * levels;
    }
}

crate::merge_fields!(SampleWork {
    probes,
    bilinear_samples,
    texel_reads
});

/// What the sampler reports of the work it does: every trilinear probe and every bilinear
/// sample with the texels it reads. Counting it is the functional mode; the cycle model also
/// turns the texels into cache-line accesses. Implementations are inlined into the kernel.
pub trait Work {
    /// The following reads go to map `id` (colour textures first, then the effect maps).
    #[inline]
    fn texture(&mut self, _id: usize) {}
    fn probe(&mut self);
    /// A bilinear sample on `level` reading texels (x[i], y[j]) for i, j in 0..2.
    fn bilinear(&mut self, level: u32, x: [u32; 2], y: [u32; 2]);
}

/// The work sink of a stage that reads no texels.
pub struct NoReads;

impl Work for NoReads {
    #[inline]
    fn probe(&mut self) {}
    #[inline]
    fn bilinear(&mut self, _level: u32, _x: [u32; 2], _y: [u32; 2]) {}
}

impl Work for SampleWork {
    #[inline]
    fn probe(&mut self) {
        self.probes += 1;
    }

    #[inline]
    fn bilinear(&mut self, _level: u32, _x: [u32; 2], _y: [u32; 2]) {
        self.bilinear_samples += 1;
        self.texel_reads += 4;
    }
}

/// What a bilinear sample is delivered as: four channels, or the same in 32-bit lanes
/// ([`Packed`]); one filter for both.
trait Sample: Copy {
    fn channels(c: [i64; 4]) -> Self;
    fn lanes(lanes: &LaneLerp, texels: &[[u8; 4]; 4], a: i64, b: i64) -> Self;
}

impl Sample for [i64; 4] {
    #[inline(always)]
    fn channels(c: [i64; 4]) -> Self {
        c
    }
    #[inline(always)]
    fn lanes(lanes: &LaneLerp, texels: &[[u8; 4]; 4], a: i64, b: i64) -> Self {
        lanes.bilinear(texels, a, b)
    }
}

impl Sample for Packed {
    #[inline(always)]
    fn channels(c: [i64; 4]) -> Self {
        Packed::from_channels(c)
    }
    #[inline(always)]
    fn lanes(lanes: &LaneLerp, texels: &[[u8; 4]; 4], a: i64, b: i64) -> Self {
        lanes.bilinear_packed(texels, a, b)
    }
}

/// How a texture is addressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Wrap {
    pub u: WrapMode,
    pub v: WrapMode,
}

/// The built sampler unit.
#[derive(Clone, Debug)]
pub struct SamplerUnit {
    pub cfg: SamplerConfig,
    uv_in: Format,
    lod_frac_bits: u32,
    /// The lerp products fit an i64 at these widths (the fast path).
    narrow: bool,
    /// The lerps' roundings by the texel-coordinate and the LOD fraction, chosen once.
    lerp_coord: Rounder,
    lerp_lod: Rounder,
    /// 2·u·size − 2^uf at uf + 1 fraction bits into the texel-coordinate format.
    coord_q: Quantizer,
    /// The lerps between texels, chosen once from the widths.
    texel_lerp: TexelLerp,
    /// The same lerps four channels at a time, where the widths let every lane fit.
    lanes: Option<LaneLerp>,
    /// The level lerp likewise, where the bilinear lerps have lanes and a colour times the
    /// LOD weight's 2^lod_frac_bits fits a 32-bit lane.
    level_lanes: Option<LaneRounder>,
    /// sRGB textures: the decode table (linear texel units at `srgb_frac_bits`) and the lerps
    /// between decoded texels.
    srgb_table: Box<[u32; 256]>,
    srgb_lerp: TexelLerp,
    /// The products of decoded texel differences and weights fit an i64 at these widths.
    srgb_narrow: bool,
    /// 16-bit and float textures: the lerps between decoded texels, whether their products fit
    /// an i64, and the colour format's largest value at the decoded width (the clamp).
    wide_lerp: TexelLerp,
    wide_narrow: bool,
    wide_max: i64,
}

/// The fields of a texel-reading stage's input word: the fragment, then the selection.
pub fn fetch_in_fields(x: &mut Fx<FetchIn>, f: &mut dyn Fields) {
    x.0.fields("", f);
    x.1.fields("", f);
}

/// A lerp between two texels a, b (integers at d fraction bits: d = 0 for 8-bit codes, the
/// decode table's width for sRGB, so their colour-format values A·2^(cf−d) have cf − d zero low
/// bits) by a weight at t fraction bits: A·2^(cf−d) + round((B − A)·w·2^(cf−d) / 2^t). When
/// cf ≥ t + d nothing is dropped and the lerp is exact; otherwise the zero bits take no part in
/// the rounding and it is a rounding of (B − A)·w by t + d − cf bits. The same integers as the
/// general lerp of the shifted texels, with fewer operations.
#[derive(Clone, Copy, Debug)]
enum TexelLerp {
    Exact { left: u32 },
    Rounded(Rounder),
}

impl TexelLerp {
    fn new(color: &Format, coord_frac_bits: u32, texel_frac_bits: u32) -> Self {
        let cf = color.frac_bits;
        match cf.checked_sub(coord_frac_bits + texel_frac_bits) {
            Some(left) => TexelLerp::Exact { left },
            None => TexelLerp::Rounded(Rounder::new(
                coord_frac_bits + texel_frac_bits - cf,
                color.rounding,
            )),
        }
    }
}

impl SamplerUnit {
    pub fn new(cfg: &SamplerConfig, uv_in: Format, lod_frac_bits: u32) -> Self {
        let weight_bits = cfg.texel_coord.frac_bits.max(lod_frac_bits);
        let narrow = cfg.color.magnitude_bits() + 1 + weight_bits <= 62;
        let r = cfg.color.rounding;
        let lanes = LaneLerp::new(cfg.texel_coord.frac_bits, cfg.color.frac_bits, r);
        SamplerUnit {
            cfg: cfg.clone(),
            uv_in,
            lod_frac_bits,
            narrow,
            lerp_coord: Rounder::new(cfg.texel_coord.frac_bits, r),
            lerp_lod: Rounder::new(lod_frac_bits, r),
            coord_q: Quantizer::new(uv_in.frac_bits + 1, cfg.texel_coord),
            texel_lerp: TexelLerp::new(&cfg.color, cfg.texel_coord.frac_bits, 0),
            level_lanes: match (lanes, narrow) {
                (Some(_), true) if cfg.color.magnitude_bits() + lod_frac_bits <= 32 => {
                    LaneRounder::new(lod_frac_bits, r)
                }
                _ => None,
            },
            lanes,
            srgb_table: Box::new(crate::srgb::decode_table(cfg.srgb_table_frac_bits())),
            srgb_lerp: TexelLerp::new(
                &cfg.color,
                cfg.texel_coord.frac_bits,
                cfg.srgb_table_frac_bits(),
            ),
            srgb_narrow: 8 + cfg.srgb_table_frac_bits() + 1 + cfg.texel_coord.frac_bits <= 62,
            wide_lerp: TexelLerp::new(
                &cfg.color,
                cfg.texel_coord.frac_bits,
                cfg.wide_decode_frac_bits(),
            ),
            wide_narrow: cfg.color.int_bits
                + cfg.wide_decode_frac_bits()
                + 1
                + cfg.texel_coord.frac_bits
                <= 62,
            wide_max: cfg.color.max_raw() >> (cfg.color.frac_bits - cfg.wide_decode_frac_bits()),
        }
    }

    /// The format of the coordinates it receives (the interpolation's uv).
    pub fn uv_format(&self) -> Format {
        self.uv_in
    }

    pub fn lod_frac_bits(&self) -> u32 {
        self.lod_frac_bits
    }

    /// a + w·(b − a), w at `rounder.shift()` fraction bits. The result lies between a and b for
    /// any rounding, so it cannot leave the colour format: no overflow check is needed.
    #[inline(always)]
    fn lerp(&self, a: i64, b: i64, w: i64, rounder: &Rounder) -> i64 {
        if self.narrow {
            a + rounder.apply((b - a) * w)
        } else {
            self.lerp_wide(a, b, w, rounder.shift())
        }
    }

    /// The lerp at colour widths whose products need an i128 (out of line, so that its 128-bit
    /// shift set-up is not hoisted into the common path).
    #[cold]
    #[inline(never)]
    fn lerp_wide(&self, a: i64, b: i64, w: i64, shift: u32) -> i64 {
        let r = self.cfg.color.rounding;
        (a as i128 + round_shift((b as i128 - a as i128) * w as i128, shift, r)) as i64
    }

    /// Texel coordinate s = u·size − ½ at the texel_coord format.
    #[inline(always)]
    pub(crate) fn coord(&self, u: i64, size: u32, sat: &mut Saturations) -> (i64, i64) {
        let uf = self.uv_in.frac_bits;
        let tc = &self.cfg.texel_coord;
        // One more fraction bit holds the ½ exactly at any uv width: 2·u·size − 2^uf at uf + 1.
        // In i64 while it fits (always at realistic coordinates), else in i128: the same value.
        let slot = sat.slot(Signal::SamplerCoord);
        let s = match (u.checked_mul(2 * size as i64)).and_then(|x| x.checked_sub(1i64 << uf)) {
            Some(x) => self.coord_q.apply(x, slot),
            None => tc.requantize(
                ((u as i128 * size as i128) << 1) - (1i128 << uf),
                uf + 1,
                slot,
            ),
        };
        let t = tc.frac_bits;
        (s >> t, s & ((1i64 << t) - 1))
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn bilinear<C: Sample>(
        &self,
        level: &Level,
        level_index: u32,
        wrap: Wrap,
        u: i64,
        v: i64,
        sat: &mut Saturations,
        work: &mut impl Work,
    ) -> C {
        let (i0, a) = self.coord(u, level.width, sat);
        let (j0, b) = self.coord(v, level.height, sat);
        let [x0, x1] = wrap.u.pair(i0, level.width);
        let [y0, y1] = wrap.v.pair(j0, level.height);
        work.bilinear(level_index, [x0, x1], [y0, y1]);
        if let Some(w) = &level.wide {
            let at = |x: u32, y: u32| (y * level.width + x) as usize;
            let at = [at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1)];
            return C::channels(self.bilinear_wide(w, at, a, b, sat));
        }
        let texels = [
            level.texel(x0, y0),
            level.texel(x1, y0),
            level.texel(x0, y1),
            level.texel(x1, y1),
        ];
        let cf = self.cfg.color.frac_bits;
        if level.color_space == ColorSpace::Srgb {
            return C::channels(self.bilinear_srgb(texels, a, b));
        }
        if let Some(lanes) = &self.lanes {
            return C::lanes(lanes, &texels, a, b);
        }
        // Products of a texel difference (|B − A| ≤ 255) and a weight always fit an i64.
        // One match per sample; each arm is its own loop.
        C::channels(match self.texel_lerp {
            TexelLerp::Exact { left } => {
                self.filter(&texels, b, |p, q| (p << cf) + (((q - p) * a) << left))
            }
            TexelLerp::Rounded(round) => {
                self.filter(&texels, b, |p, q| (p << cf) + round.apply((q - p) * a))
            }
        })
    }

    /// The bilinear lerps of sRGB texels: RGB decoded by the table to linear texel units at
    /// `srgb_frac_bits`, alpha (linear) shifted to the same width; then the same lerps. Out of
    /// line, so that the 8-bit path's code stays as it was.
    #[inline(never)]
    fn bilinear_srgb(&self, texels: [[u8; 4]; 4], a: i64, b: i64) -> [i64; 4] {
        let d = self.cfg.srgb_table_frac_bits();
        let base = self.cfg.color.frac_bits - d;
        let table = &self.srgb_table;
        let texels = texels.map(|t| {
            [
                table[t[0] as usize] as i64,
                table[t[1] as usize] as i64,
                table[t[2] as usize] as i64,
                (t[3] as i64) << d,
            ]
        });
        // |B − A| < 2^(8 + d) and the weight < 2^t.
        self.decoded_lerps(&texels, a, b, self.srgb_lerp, self.srgb_narrow, base)
    }

    /// The bilinear lerps of decoded texels (integers at `cf − base` fraction bits): in i64
    /// while the products fit (`narrow`), else in i128 (the same integers).
    #[inline(always)]
    fn decoded_lerps(
        &self,
        texels: &[[i64; 4]; 4],
        a: i64,
        b: i64,
        lerp: TexelLerp,
        narrow: bool,
        base: u32,
    ) -> [i64; 4] {
        let r = self.cfg.color.rounding;
        match (lerp, narrow) {
            (TexelLerp::Exact { left }, true) => {
                self.filter(texels, b, |p, q| (p << base) + (((q - p) * a) << left))
            }
            (TexelLerp::Rounded(round), true) => {
                self.filter(texels, b, |p, q| (p << base) + round.apply((q - p) * a))
            }
            (TexelLerp::Exact { left }, false) => self.filter(texels, b, |p, q| {
                (p << base) + ((((q - p) as i128 * a as i128) << left) as i64)
            }),
            (TexelLerp::Rounded(round), false) => self.filter(texels, b, |p, q| {
                (p << base) + round_shift((q - p) as i128 * a as i128, round.shift(), r) as i64
            }),
        }
    }

    /// The bilinear lerps of 16-bit and float texels: each channel's code decoded (`wide`) to
    /// texel units at `wide_frac_bits`, clamped to the colour format (an ∞, a NaN, a negative
    /// or too large value counts as a saturation of `sampler.color`); then the same lerps.
    #[inline(never)]
    fn bilinear_wide(
        &self,
        w: &WideLevel,
        at: [usize; 4],
        a: i64,
        b: i64,
        sat: &mut Saturations,
    ) -> [i64; 4] {
        let d = self.cfg.wide_decode_frac_bits();
        let base = self.cfg.color.frac_bits - d;
        let slot = sat.slot(Signal::SamplerColor);
        let texels = at.map(|i| {
            w.codes[i].map(|code| {
                let (v, special) = crate::wide::decode_fixed(w.kind, code, d);
                let c = v.clamp(0, self.wide_max);
                *slot += (special || c != v) as u64;
                c
            })
        });
        self.decoded_lerps(&texels, a, b, self.wide_lerp, self.wide_narrow, base)
    }

    /// The rows' lerps (texel to texel), then the lerp between the rows by `b`, per channel.
    #[inline(always)]
    fn filter<T: Copy + Into<i64>>(
        &self,
        texels: &[[T; 4]; 4],
        b: i64,
        row_lerp: impl Fn(i64, i64) -> i64,
    ) -> [i64; 4] {
        let mut out = [0i64; 4];
        for (ch, o) in out.iter_mut().enumerate() {
            let t = texels.map(|t| t[ch].into());
            *o = self.lerp(
                row_lerp(t[0], t[1]),
                row_lerp(t[2], t[3]),
                b,
                &self.lerp_coord,
            );
        }
        out
    }

    /// The fixed-point kernel: colour in the colour format (texel units, 0..=255). Inlined into
    /// its callers (the probe loop calls it per probe): the call's frame cost more than its body's
    /// duplication.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn run_fixed(
        &self,
        tex: &Texture,
        wrap: Wrap,
        u: i64,
        v: i64,
        lod: &LodOut<i64>,
        sat: &mut Saturations,
        work: &mut impl Work,
    ) -> [i64; 4] {
        work.probe();
        let l = lod.level;
        let c0: [i64; 4] = self.bilinear(&tex.levels[l as usize], l, wrap, u, v, sat, work);
        if lod.frac == 0 {
            return c0;
        }
        let c1: [i64; 4] = self.bilinear(&tex.levels[l as usize + 1], l + 1, wrap, u, v, sat, work);
        let mut out = [0i64; 4];
        for ch in 0..4 {
            out[ch] = self.lerp(c0[ch], c1[ch], lod.frac, &self.lerp_lod);
        }
        out
    }

    /// The fixed-point kernel with its colours in 32-bit lanes, at the widths that allow it
    /// ([`level_lanes`](Self::level_lanes)): the same integers as [`run_fixed`](Self::run_fixed)'s
    /// channel-by-channel path.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn run_packed(
        &self,
        tex: &Texture,
        wrap: Wrap,
        u: i64,
        v: i64,
        lod: &LodOut<i64>,
        sat: &mut Saturations,
        work: &mut impl Work,
        lanes: &LaneRounder,
    ) -> Packed {
        work.probe();
        let l = lod.level;
        let c0: Packed = self.bilinear(&tex.levels[l as usize], l, wrap, u, v, sat, work);
        if lod.frac == 0 {
            return c0;
        }
        let c1: Packed = self.bilinear(&tex.levels[l as usize + 1], l + 1, wrap, u, v, sat, work);
        lanes.lerp(c0, c1, lod.frac as u64)
    }

    /// The level lerp four channels at a time ([`run_packed`](Self::run_packed)), where the
    /// colour format and the LOD fraction fit 32-bit lanes; `None` otherwise.
    pub fn level_lanes(&self) -> Option<&LaneRounder> {
        self.level_lanes.as_ref()
    }

    pub fn to_f64(&self, c: &[i64; 4]) -> [f64; 4] {
        c.map(|x| self.cfg.color.to_f64(x))
    }

    /// Bound on |fixed − float| per channel given the same u, v and LOD: the coordinate
    /// rounding moves each bilinear weight by at most e(texel_coord), which moves a lerp by that
    /// times the spread of the texels around the sample (the 4×4 neighbourhood covers a texel
    /// index that flipped at a boundary); plus one colour rounding per lerp.
    pub fn local_bound(&self, tex: &Texture, wrap: Wrap, u: f64, v: f64, lod: &LodOut<f64>) -> f64 {
        self.local_bound_moved(tex, wrap, u, v, lod, 0.0)
    }

    /// As [`local_bound`](Self::local_bound), when u and v themselves may be off by `uv_err`
    /// (normalised units), e.g. a probe position rounded to the uv format.
    pub fn local_bound_moved(
        &self,
        tex: &Texture,
        wrap: Wrap,
        u: f64,
        v: f64,
        lod: &LodOut<f64>,
        uv_err: f64,
    ) -> f64 {
        let e_c = rounding_error_ulps(self.cfg.color.rounding) * self.cfg.color.ulp();
        let tc = &self.cfg.texel_coord;
        let e_t = rounding_error_ulps(tc.rounding) * tc.ulp();
        let mut worst: f64 = 0.0;
        let levels = if lod.frac == 0.0 { 1 } else { 2 };
        for l in 0..levels {
            let level = &tex.levels[(lod.level + l) as usize];
            let s = u * level.width as f64 - 0.5;
            let t = v * level.height as f64 - 0.5;
            let e_st = e_t
                + uv_err * level.width.max(level.height) as f64
                + (s.abs() + t.abs() + 1.0) * F64_SLACK;
            let spread = neighbourhood_spread(level, wrap, s, t);
            worst = worst.max(2.0 * spread * e_st + 3.0 * e_c);
        }
        // sRGB: every decoded texel is within half a table step of its exact linear value, and
        // the lerps' weights sum to one, so the result moves by at most that.
        // 16-bit and float texels likewise, at their decoded width.
        let e_decode = match (tex.color_space(), tex.format.wide()) {
            (_, Some(_)) => 0.5 / (1u64 << self.cfg.wide_decode_frac_bits()) as f64,
            (ColorSpace::Srgb, _) => 0.5 / (1u64 << self.cfg.srgb_table_frac_bits()) as f64,
            (ColorSpace::Linear, None) => 0.0,
        };
        worst + e_c + e_decode + 256.0 * F64_SLACK
    }
}

/// max − min over all channels of the 4×4 texels around (s, t), in linear texel units.
fn neighbourhood_spread(level: &Level, wrap: Wrap, s: f64, t: f64) -> f64 {
    let (i0, j0) = (s.floor() as i64, t.floor() as i64);
    let mut lo = [f64::MAX; 4];
    let mut hi = [0f64; 4];
    for dj in -1..=2 {
        for di in -1..=2 {
            let tx = level.texel_f64(
                wrap.u.apply(i0 + di, level.width),
                wrap.v.apply(j0 + dj, level.height),
            );
            for c in 0..4 {
                lo[c] = lo[c].min(tx[c]);
                hi[c] = hi[c].max(tx[c]);
            }
        }
    }
    (0..4).map(|c| hi[c] - lo[c]).fold(0.0, f64::max)
}

/// The float reference trilinear sample.
pub fn float_sample(tex: &Texture, wrap: Wrap, u: f64, v: f64, lod: &LodOut<f64>) -> [f64; 4] {
    let c0 = bilinear_f64(&tex.levels[lod.level as usize], u, v, wrap.u, wrap.v);
    if lod.frac == 0.0 {
        return c0;
    }
    let c1 = bilinear_f64(&tex.levels[lod.level as usize + 1], u, v, wrap.u, wrap.v);
    [0, 1, 2, 3].map(|c| c0[c] + lod.frac * (c1[c] - c0[c]))
}

/// The colour texture a sampling stage reads, how it is addressed, and its size.
#[derive(Clone, Copy, Debug)]
pub struct TexelSource<'a> {
    pub tex: &'a Texture,
    pub wrap: Wrap,
    pub dims: TexDims,
}

impl<'a> TexelSource<'a> {
    pub fn new(tex: &'a Texture, wrap: Wrap) -> Self {
        TexelSource {
            tex,
            wrap,
            dims: TexDims::of(tex),
        }
    }
}

/// One trilinear probe at the fragment's coordinates.
impl Stage for SamplerUnit {
    const NAME: &'static str = "sampler";
    type Ctx<'a> = TexelSource<'a>;
    type In = FetchIn;
    type Out = [Num; 4];
    const UNIT: &'static str = "sampler";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        fetch_in_fields(x, f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        f.nums(format_args!("color"), "sampler.color", y);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        src: TexelSource<'_>,
        (f, sel): &(FragmentUv<i64>, AnisoOut<i64>),
        io: &mut Io<'_, W>,
    ) -> [i64; 4] {
        self.run_fixed(src.tex, src.wrap, f.u, f.v, &sel.lod, io.sat, io.work)
    }

    fn float(
        &self,
        src: TexelSource<'_>,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        _: &mut Scratch,
    ) -> [f64; 4] {
        float_sample(src.tex, src.wrap, f.u, f.v, &sel.lod)
    }

    fn dequantize(&self, c: &[i64; 4]) -> [f64; 4] {
        self.to_f64(c)
    }

    fn check<C: Checks>(&self, src: TexelSource<'_>, r: &Evaluated<'_, Self>, c: &mut C) {
        let (f, sel) = r.shadow_in;
        let bound = self.local_bound(src.tex, src.wrap, f.u, f.v, &sel.lod);
        check_color(&self.cfg.color, bound, r, c);
    }
}

/// The filtered colour's compare: each channel end to end and within the sampling's bound.
pub fn check_color<S, C>(color: &Format, bound: f64, r: &Evaluated<'_, S>, c: &mut C)
where
    S: Stage<Out = [Num; 4]> + ?Sized,
    C: Checks,
{
    for ch in 0..4 {
        c.end_to_end(Signal::SamplerColor, color, r.fixed[ch], r.float[ch]);
        let diff = (r.dequantized[ch] - r.shadow[ch]).abs();
        c.local(Signal::SamplerColor, diff, bound, false);
    }
}

/// Isotropic trilinear filtering: the LOD stage, then one trilinear probe.
pub struct Trilinear;

impl Filter for Trilinear {
    const NAME: &'static str = "trilinear";

    #[inline]
    fn select<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
        quiet: bool,
    ) -> E::V<AnisoOut<Num>> {
        if quiet {
            e.run_quiet(&u.lod, dims, frag)
        } else {
            e.run(&u.lod, dims, frag)
        }
    }

    #[inline]
    fn sample<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        x: &E::V<FetchIn>,
    ) -> E::V<[Num; 4]> {
        e.sample(&u.sampler, src, x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;
    use crate::fixed::grid_of_f64;
    use crate::texture::noise_texture;
    use proptest::prelude::*;

    use crate::test_support::seeded_runner as runner;

    /// Random widths in the valid range, any rounding.
    fn sampler_with(
        coord_frac: u32,
        color_frac: u32,
        lod_bits: u32,
        rounding: usize,
    ) -> SamplerUnit {
        let mut cfg = preset("d3d11").unwrap();
        let r = [
            crate::fixed::Rounding::Truncate,
            crate::fixed::Rounding::HalfUp,
            crate::fixed::Rounding::HalfEven,
        ][rounding];
        cfg.sampler.texel_coord = Format::new(18, coord_frac, true).with_rounding(r);
        cfg.sampler.color = Format::new(8, color_frac, false).with_rounding(r);
        SamplerUnit::new(&cfg.sampler, cfg.interp.uv, lod_bits)
    }

    /// The sampler's texel lerps (exact or rounded by the weight's bits beyond the colour's)
    /// give the integers of the general lerp tree on the texels at the colour format, a + the
    /// rounded w·(b − a), at every width pair and rounding mode.
    /// A 16-bit or float decoder is priced for the channels of the widest format it serves,
    /// per texel of the bilinear quad: UNORM16 two (R16, RG16), RGB9E5 three, half four.
    #[test]
    fn wide_decoders_are_priced_per_channel_of_their_formats() {
        for (d, channels) in [
            (Decoder::Unorm16, 2),
            (Decoder::Rgb9e5, 3),
            (Decoder::Half, 4),
        ] {
            let mut cfg = preset("d3d11").unwrap().sampler;
            cfg.decoders = vec![d];
            let mut dp = Datapath::new();
            cfg.decoder_datapath(&mut dp);
            assert!(!dp.parts.is_empty());
            for p in &dp.parts {
                assert_eq!(p.count, 4 * channels, "{d:?}: {}", p.what);
            }
        }
    }

    #[test]
    fn texel_lerps_equal_the_general_lerp_tree() {
        let tex = noise_texture(16, 8, 5);
        let level = &tex.levels[0];
        let wrap = Wrap::default();
        runner(11, 3000)
            .run(
                &(1u32..=20, 0u32..=20, 0usize..3, any::<i32>(), any::<i32>()),
                |(cf, colf, r, u, v)| {
                    let s = sampler_with(cf, colf, 8, r);
                    let (u, v) = (u as i64 >> 8, v as i64 >> 8);
                    let mut sat = Saturations::default();
                    let got: [i64; 4] =
                        s.bilinear(level, 0, wrap, u, v, &mut sat, &mut SampleWork::default());
                    // The same sample in 32-bit lanes (colours below 2^28 here).
                    let packed: Packed = s.bilinear(
                        level,
                        0,
                        wrap,
                        u,
                        v,
                        &mut Saturations::default(),
                        &mut SampleWork::default(),
                    );
                    prop_assert_eq!(packed.channels(), got);
                    let (i0, a) = s.coord(u, level.width, &mut sat);
                    let (j0, b) = s.coord(v, level.height, &mut sat);
                    let (x, y) = (
                        [i0, i0 + 1].map(|i| wrap.u.apply(i, level.width)),
                        [j0, j0 + 1].map(|j| wrap.v.apply(j, level.height)),
                    );
                    let color = s.cfg.color;
                    let lerp = |p: i64, q: i64, w: i64| {
                        p + round_shift(((q - p) * w) as i128, cf, color.rounding) as i64
                    };
                    for ch in 0..4 {
                        let t = |i: usize, j: usize| (level.texel(x[i], y[j])[ch] as i64) << colf;
                        let want = lerp(lerp(t(0, 0), t(1, 0), a), lerp(t(0, 1), t(1, 1), a), b);
                        prop_assert_eq!(got[ch], want, "channel {}", ch);
                    }
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn constant_texture_gives_exactly_the_constant() {
        // Hard case 9, over random widths, rounding modes, coordinates and LODs.
        let tex = Texture::from_rgba8(12, 7, vec![[17, 200, 0, 255]; 84]).unwrap();
        runner(3, 3000)
            .run(
                &(
                    1u32..=20,
                    0u32..=20,
                    1u32..=12,
                    0usize..3,
                    -50.0f64..50.0,
                    -50.0f64..50.0,
                    0u32..4,
                    any::<u16>(),
                ),
                |(cf, colf, lb, r, u, v, level, fr)| {
                    let s = sampler_with(cf, colf, lb, r);
                    let uv = &preset("d3d11").unwrap().interp.uv;
                    let (u, v) = (
                        grid_of_f64(uv, u).unwrap() as i64,
                        grid_of_f64(uv, v).unwrap() as i64,
                    );
                    let frac = (fr as i64) & ((1 << lb) - 1);
                    let lod = LodOut {
                        lambda: 0,
                        level: level.min(2),
                        frac,
                    };
                    let mut sat = Saturations::default();
                    let mut work = SampleWork::default();
                    let c = s.run_fixed(&tex, Wrap::default(), u, v, &lod, &mut sat, &mut work);
                    let want = [17, 200, 0, 255].map(|x: i64| x << colf);
                    prop_assert_eq!(c, want);
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn result_lies_within_the_texels_read() {
        // Hard case 10: within min/max of the (up to eight) texels read, per channel.
        let tex = noise_texture(16, 8, 99);
        runner(4, 3000)
            .run(
                &(
                    1u32..=16,
                    0u32..=16,
                    1u32..=10,
                    0usize..3,
                    -3.0f64..3.0,
                    -3.0f64..3.0,
                    0u32..3,
                    any::<u16>(),
                    0usize..3,
                ),
                |(cf, colf, lb, r, u, v, level, fr, wm)| {
                    let s = sampler_with(cf, colf, lb, r);
                    let uvf = preset("d3d11").unwrap().interp.uv;
                    let (ur, vr) = (
                        grid_of_f64(&uvf, u).unwrap() as i64,
                        grid_of_f64(&uvf, v).unwrap() as i64,
                    );
                    let frac = (fr as i64) & ((1 << lb) - 1);
                    let lod = LodOut {
                        lambda: 0,
                        level,
                        frac,
                    };
                    let mode = [WrapMode::Repeat, WrapMode::Clamp, WrapMode::Mirror][wm];
                    let wrap = Wrap { u: mode, v: mode };
                    let mut sat = Saturations::default();
                    let mut work = SampleWork::default();
                    let c = s.run_fixed(&tex, wrap, ur, vr, &lod, &mut sat, &mut work);
                    // The texels read: the 2×2 of each level used, as the fixed model addresses them.
                    let mut lo = [i64::MAX; 4];
                    let mut hi = [i64::MIN; 4];
                    let levels = if frac == 0 { 1 } else { 2 };
                    for l in 0..levels {
                        let lev = &tex.levels[(level + l) as usize];
                        let (i0, _) = s.coord(ur, lev.width, &mut sat);
                        let (j0, _) = s.coord(vr, lev.height, &mut sat);
                        for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            let t = lev.texel(
                                mode.apply(i0 + di, lev.width),
                                mode.apply(j0 + dj, lev.height),
                            );
                            for ch in 0..4 {
                                lo[ch] = lo[ch].min((t[ch] as i64) << colf);
                                hi[ch] = hi[ch].max((t[ch] as i64) << colf);
                            }
                        }
                    }
                    for ch in 0..4 {
                        prop_assert!(
                            lo[ch] <= c[ch] && c[ch] <= hi[ch],
                            "ch {}: {} not in [{}, {}]",
                            ch,
                            c[ch],
                            lo[ch],
                            hi[ch]
                        );
                    }
                    prop_assert_eq!(work.texel_reads, 4 * levels as u64);
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn fixed_within_local_bound_of_float() {
        let tex = noise_texture(32, 32, 5);
        for name in ["vulkan-core", "d3d11", "wide"] {
            let cfg = preset(name).unwrap();
            let s = SamplerUnit::new(&cfg.sampler, cfg.interp.uv, cfg.lod.lambda.frac_bits);
            for i in 0..500 {
                let u = (i as f64 * 0.6180339887) % 3.0 - 1.0;
                let v = (i as f64 * 0.41421356) % 2.0;
                let ur = grid_of_f64(&cfg.interp.uv, u).unwrap() as i64;
                let vr = grid_of_f64(&cfg.interp.uv, v).unwrap() as i64;
                let lf = cfg.lod.lambda.frac_bits;
                let lod = LodOut {
                    lambda: 0,
                    level: (i % 3) as u32,
                    frac: (i as i64 * 7) & ((1 << lf) - 1),
                };
                let mut sat = Saturations::default();
                let c = s.to_f64(&s.run_fixed(
                    &tex,
                    Wrap::default(),
                    ur,
                    vr,
                    &lod,
                    &mut sat,
                    &mut SampleWork::default(),
                ));
                let lodf = LodOut {
                    lambda: 0.0,
                    level: lod.level,
                    frac: cfg.lod.lambda.to_f64(lod.frac),
                };
                let (uf, vf) = (cfg.interp.uv.to_f64(ur), cfg.interp.uv.to_f64(vr));
                let f = float_sample(&tex, Wrap::default(), uf, vf, &lodf);
                let b = s.local_bound(&tex, Wrap::default(), uf, vf, &lodf);
                for ch in 0..4 {
                    assert!(
                        (c[ch] - f[ch]).abs() <= b,
                        "{name} #{i}: {} vs {} bound {b}",
                        c[ch],
                        f[ch]
                    );
                }
            }
        }
    }

    #[test]
    fn point_on_texel_centre_returns_the_texel() {
        let tex = noise_texture(8, 8, 11);
        let cfg = preset("vulkan-core").unwrap();
        let s = SamplerUnit::new(&cfg.sampler, cfg.interp.uv, 4);
        for (x, y) in [(0u32, 0u32), (3, 5), (7, 7)] {
            let u = grid_of_f64(&cfg.interp.uv, (x as f64 + 0.5) / 8.0).unwrap() as i64;
            let v = grid_of_f64(&cfg.interp.uv, (y as f64 + 0.5) / 8.0).unwrap() as i64;
            let mut sat = Saturations::default();
            let c = s.run_fixed(
                &tex,
                Wrap::default(),
                u,
                v,
                &LodOut::default(),
                &mut sat,
                &mut SampleWork::default(),
            );
            let t = tex.levels[0].texel(x, y);
            assert_eq!(c, t.map(|x| (x as i64) << cfg.sampler.color.frac_bits));
        }
    }

    #[test]
    fn srgb_texels_are_decoded_before_the_lerps() {
        // Codes 0 and 255 are linear 0 and 255 in either space; their midpoint is linear 127.5
        // when decoded first (sRGB code 188), but only 54 if the filtered code 127.5 were
        // decoded afterwards. Alpha is linear. Exact at every table width.
        let texels = vec![[0, 0, 0, 0], [255, 255, 255, 255]];
        let tex = Texture::stored(
            2,
            1,
            texels,
            crate::formats::TexelFormat::Rgba8,
            ColorSpace::Srgb,
        )
        .unwrap();
        for srgb_frac_bits in [0, 4, 8] {
            let mut cfg = preset("d3d11").unwrap();
            cfg.sampler.srgb_frac_bits = srgb_frac_bits;
            let s = SamplerUnit::new(&cfg.sampler, cfg.interp.uv, 8);
            let uv = &cfg.interp.uv;
            let u = grid_of_f64(uv, 0.5).unwrap() as i64;
            let lod = LodOut {
                lambda: 0,
                level: 0,
                frac: 0,
            };
            let (mut sat, mut work) = (Saturations::default(), SampleWork::default());
            let c = s.run_fixed(&tex, Wrap::default(), u, u, &lod, &mut sat, &mut work);
            let half = 255 << (cfg.sampler.color.frac_bits - 1);
            assert_eq!(c, [half; 4], "srgb_frac_bits = {srgb_frac_bits}");
            // The float twin decodes exactly: the same midpoint.
            let lodf = LodOut {
                lambda: 0.0,
                level: 0,
                frac: 0.0,
            };
            let f = float_sample(&tex, Wrap::default(), 0.5, 0.5, &lodf);
            assert!(f.iter().all(|&x| (x - 127.5).abs() < 1e-9), "{f:?}");
        }
        // A mid code decodes below itself, with the table's rounding: 128 → 55.04 (linear
        // 0.2158), so 55 at 0 fraction bits and 55.04·16 = 880.6 → 881 at 4.
        assert_eq!(crate::srgb::decode_table(0)[128], 55);
        assert_eq!(crate::srgb::decode_table(4)[128], 881);
    }
}
