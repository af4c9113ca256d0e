//! The radiance (stage "shade") and its display mapping (stage "output"):
//!   L = albedo·(ambient + light·max(0, n'·l)) + reflectance·E + specular·light·H,
//! with albedo the filtered colour texel / 255, E the filtered environment radiance and H the
//! Blinn-Phong highlight with roughness (`highlight.rs`); then L · 255 to RGBA8 for display.
//!
//! The fixed twin keeps L at the radiance format, one rounding (products summed exactly in i128
//! first); the lighting constants are quantised once per material.

use super::words::Fields;
use super::Fx;
use crate::config::EffectsConfig;
use crate::cost::{bits, Datapath, Op};
use crate::fixed::{div_round, from_f32, round_shift, Format, Rounding};
use crate::signals::{Saturations, Signal};
use crate::units::vector::{self, IVec3};

use super::output::{OutputEncoding, SrgbEncoder};
use super::sampler::Work;
use super::surface::Surface;
use super::{max_diff, Checks, Evaluated, Io, Num, Rom, Same, Scratch, Stage};

/// The lighting of a material, in the trace as f32.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Lighting {
    /// Radiance added to every albedo.
    pub ambient: [f32; 3],
    /// Directional light radiance and its unit direction (towards the light, eye space).
    pub light: [f32; 3],
    pub light_dir: [f32; 3],
    /// Weight of the environment reflection.
    pub reflectance: [f32; 3],
    /// Weight of the light's Blinn-Phong highlight (0: no highlight stage).
    #[serde(default, skip_serializing_if = "is_zero3")]
    pub specular: [f32; 3],
    /// The Blinn-Phong exponent s (an integer: the fixed power is a multiplier loop).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub shininess: u32,
}

fn is_zero3(x: &[f32; 3]) -> bool {
    *x == [0.0; 3]
}

fn is_zero(x: &u32) -> bool {
    *x == 0
}

impl Lighting {
    /// Whether the highlight stage runs.
    pub fn has_highlight(&self) -> bool {
        self.specular != [0.0; 3] && self.light != [0.0; 3]
    }
}

/// The lighting in fixed point.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LightingFixed {
    pub ambient: [i64; 3],
    pub light: [i64; 3],
    pub light_dir: IVec3,
    pub reflectance: [i64; 3],
    pub specular: [i64; 3],
    pub shininess: u32,
}

/// The built radiance unit.
#[derive(Clone, Debug)]
pub struct RadianceUnit {
    pub vector: Format,
    pub radiance: Format,
    /// The filtered colour's format (the sampler's).
    pub color: Format,
    /// The highlight's format.
    pub highlight: Format,
    /// The environment texels' format.
    pub env_texel: Format,
}

impl RadianceUnit {
    pub fn new(e: &EffectsConfig, color: Format) -> Self {
        RadianceUnit {
            vector: e.vector,
            radiance: e.radiance,
            color,
            highlight: e.shading.out,
            env_texel: e.env_texel,
        }
    }

    /// The lighting at the model's widths (light direction normalised).
    pub fn lighting_fixed(&self, l: &Lighting, sat: &mut Saturations) -> LightingFixed {
        let rad = |x: [f32; 3], sat: &mut Saturations| {
            x.map(|c| from_f32(&self.radiance, c, sat.slot(Signal::ShadeRadiance)))
        };
        let dir = l
            .light_dir
            .map(|c| from_f32(&self.vector, c, sat.slot(Signal::ShadeVector)) as i128);
        LightingFixed {
            ambient: rad(l.ambient, sat),
            light: rad(l.light, sat),
            light_dir: vector::normalize(dir, &self.vector, sat.slot(Signal::ShadeVector))
                .unwrap_or([0; 3]),
            reflectance: rad(l.reflectance, sat),
            specular: rad(l.specular, sat),
            shininess: l.shininess,
        }
    }

    /// L = albedo·(ambient + light·max(0, n'·l)) + reflectance·E + specular·light·H at the
    /// radiance format. The colour is at the sampler's colour format (texel units 0..=255), E at
    /// the environment texel format, H at the highlight format.
    pub fn radiance_fixed(
        &self,
        s: &Surface<i64>,
        light: &LightingFixed,
        color: &[i64; 4],
        env: &[i64; 3],
        highlight: i64,
        sat: &mut Saturations,
    ) -> [i64; 3] {
        let fv = self.vector.frac_bits;
        let fr = self.radiance.frac_bits;
        let fc = self.color.frac_bits;
        let fe = self.env_texel.frac_bits;
        let ndl = vector::dot(s.normal, light.light_dir).max(0); // frac 2·fv
                                                                 // |irr| < 2^(radiance bits + 2·fv + 2); the product with the colour stays below 2^124.
        let irr_bits = self.radiance.total_bits() + 2 * fv + 2;
        let drop = (self.color.total_bits() + irr_bits).saturating_sub(124);
        [0, 1, 2].map(|ch| {
            // irradiance = ambient + light·(n'·l) at frac fr + 2·fv.
            let irr = ((light.ambient[ch] as i128) << (2 * fv)) + light.light[ch] as i128 * ndl;
            // albedo·irr = colour·irr/255 at frac fc + fr + 2·fv − drop: irr gives up the low
            // bits a 128-bit product cannot hold (none at any preset's widths but `wide`'s,
            // and then below 2^−58 of irr).
            let irr = round_shift(irr, drop, Rounding::HalfEven);
            let diffuse = div_round(color[ch] as i128 * irr, 255, self.radiance.rounding);
            let diffuse_frac = fc + fr + 2 * fv - drop;
            // reflectance·E at frac fr + fe, brought to the diffuse term's fraction.
            let spec = light.reflectance[ch] as i128 * env[ch] as i128;
            let (sum, frac) =
                crate::stages::interp::align_add(diffuse, diffuse_frac, spec, fr + fe);
            // specular·light·H at frac 2·fr + fh.
            let fh = self.highlight.frac_bits;
            let hl = light.specular[ch] as i128 * light.light[ch] as i128 * highlight as i128;
            let (sum, frac) = crate::stages::interp::align_add(sum, frac, hl, 2 * fr + fh);
            self.radiance
                .requantize(sum, frac, sat.slot(Signal::ShadeRadiance))
        })
    }
}

/// Float twin of [`ShadeUnit::radiance_fixed`] (colour in texel units 0..=255).
pub fn radiance_f64(
    s: &Surface<f64>,
    light: &Lighting,
    color: &[f64; 4],
    env: &[f64; 3],
    highlight: f64,
) -> [f64; 3] {
    let ld = light.light_dir.map(|x| x as f64);
    let ll = super::frame::dot(ld, ld).sqrt();
    let ld = if ll > 0.0 {
        ld.map(|x| x / ll)
    } else {
        [0.0; 3]
    };
    let ndl = super::frame::dot(s.normal, ld).max(0.0);
    [0, 1, 2].map(|ch| {
        let irr = light.ambient[ch] as f64 + light.light[ch] as f64 * ndl;
        color[ch] / 255.0 * irr
            + light.reflectance[ch] as f64 * env[ch]
            + light.specular[ch] as f64 * light.light[ch] as f64 * highlight
    })
}

/// A material's lighting in both systems, quantised once per material.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MaterialLight {
    pub fixed: LightingFixed,
    pub float: Lighting,
    /// The fixed constants dequantized (what the shadows use).
    pub dequantized: Lighting,
}

impl RadianceUnit {
    /// The fixed lighting dequantized, as the trace's f32 (the float twin's input type).
    pub fn lighting_to_f64(&self, l: &LightingFixed) -> Lighting {
        let rf = &self.radiance;
        Lighting {
            ambient: l.ambient.map(|x| rf.to_f64(x) as f32),
            light: l.light.map(|x| rf.to_f64(x) as f32),
            light_dir: l.light_dir.map(|x| self.vector.to_f64(x) as f32),
            reflectance: l.reflectance.map(|x| rf.to_f64(x) as f32),
            specular: l.specular.map(|x| rf.to_f64(x) as f32),
            shininess: l.shininess,
        }
    }

    /// A material's lighting in both systems.
    pub fn material_light(&self, l: &Lighting, sat: &mut Saturations) -> MaterialLight {
        let fixed = self.lighting_fixed(l, sat);
        MaterialLight {
            fixed,
            float: *l,
            dequantized: self.lighting_to_f64(&fixed),
        }
    }
}

/// A pixel's radiance from its surface, filtered colour, environment radiance and highlight.
impl RadianceUnit {
    /// Per fragment: n'·l and its clamp, and per channel albedo·(ambient + light·n'·l) +
    /// reflectance·E + specular·light·H summed exactly and rounded once. `color` is the
    /// filtered albedo's format.
    pub fn datapath(e: &EffectsConfig, color: &Format, dp: &mut Datapath) {
        let (v, r) = (bits(&e.vector), bits(&e.radiance));
        vector::dot_datapath(dp, v, v);
        dp.cmp("max(0, n'·l)", 2 * v + 2, 1)
            .mul("light·n'·l", r, 2 * v + 2, 1)
            .mul("albedo·(ambient + …)", bits(color), r + 1, 3)
            .mul("reflectance·E", r, bits(&e.env_texel), 3)
            .mul("specular·light·H", r, bits(&e.shading.out), 3)
            .adder("sum", 2 * r + 8, 9)
            .round("radiance", &e.radiance, 3)
            .reg("radiance out", 3 * r as u64);
    }
}

impl DisplayUnit {
    /// The display of `radiance` values written with `encoding`.
    pub fn new(radiance: Format, encoding: OutputEncoding) -> Self {
        DisplayUnit {
            radiance,
            srgb: (encoding == OutputEncoding::Srgb).then(|| SrgbEncoder::new(radiance.frac_bits)),
        }
    }

    /// Per fragment: radiance·255 per channel, rounded and clamped to 8 bits (or encoded).
    pub fn datapath(e: &EffectsConfig, encoding: OutputEncoding, dp: &mut Datapath) {
        let r = bits(&e.radiance);
        dp.mul("·255", r, 8, 3).cmp("clamp", r + 8, 3);
        match encoding {
            OutputEncoding::Linear => {
                dp.add("round to 8 bits", Op::Round { bits: 8 }, 3);
            }
            OutputEncoding::Srgb => SrgbEncoder::new(e.radiance.frac_bits).datapath(dp, 3),
        }
    }
}

impl Stage for RadianceUnit {
    const NAME: &'static str = "shade";
    type Ctx<'a> = &'a MaterialLight;
    type In = (Surface<Num>, [Num; 4], [Num; 3], Num);
    type Out = [Num; 3];
    const UNIT: &'static str = "radiance";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        x.0.fields("surface.", f);
        f.nums(format_args!("color"), "sampler.color", &mut x.1);
        f.nums(format_args!("env"), "effects.env_texel", &mut x.2);
        f.num(format_args!("highlight"), "effects.shading.out", &mut x.3);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        f.nums(format_args!("radiance"), "effects.radiance", y);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        light: &MaterialLight,
        (su, color, env, h): &(Surface<i64>, [i64; 4], [i64; 3], i64),
        io: &mut Io<'_, W>,
    ) -> [i64; 3] {
        self.radiance_fixed(su, &light.fixed, color, env, *h, io.sat)
    }

    fn float(
        &self,
        light: &MaterialLight,
        (su, color, env, h): &(Surface<f64>, [f64; 4], [f64; 3], f64),
        _: &mut Scratch,
    ) -> [f64; 3] {
        radiance_f64(su, &light.float, color, env, *h)
    }

    /// The float radiance of the fixed inputs and the fixed lighting constants.
    fn shadow(
        &self,
        light: &MaterialLight,
        (su, color, env, h): &(Surface<f64>, [f64; 4], [f64; 3], f64),
        _: &mut Scratch,
    ) -> [f64; 3] {
        radiance_f64(su, &light.dequantized, color, env, *h)
    }

    fn dequantize(&self, l: &[i64; 3]) -> [f64; 3] {
        l.map(|x| self.radiance.to_f64(x))
    }

    /// One rounding of exact products: 2 radiance ulp, plus the f32 round trip of the
    /// dequantized constants (up to 2^−24 relative).
    fn check<C: Checks>(&self, _: &MaterialLight, r: &Evaluated<'_, Self>, c: &mut C) {
        for i in 0..3 {
            c.end_to_end(
                Signal::ShadeRadiance,
                &self.radiance,
                r.fixed[i],
                r.float[i],
            );
        }
        let mag = r.shadow.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let bound = 2.0 * self.radiance.rounding_error() + 1e-6 * mag;
        let diff = max_diff(r.dequantized, r.shadow);
        c.local(Signal::ShadeRadiance, diff, bound, false);
    }
}

/// The display mapping of a shaded pixel: linear radiance × 255 to RGBA8, rounded half-even and
/// clamped (a display clamp, not a format overflow: the radiance itself is kept and reported).
#[derive(Clone, Debug)]
pub struct DisplayUnit {
    pub radiance: Format,
    /// An sRGB target's encoder (of radiance·255 at the radiance's fraction bits).
    srgb: Option<SrgbEncoder>,
}

/// The float display mapping: linear radiance × 255, clamped.
#[inline]
pub fn radiance_to_rgba8_f64(l: &[f64; 3]) -> [u8; 4] {
    let c = |x: f64| (x * 255.0).round().clamp(0.0, 255.0) as u8;
    [c(l[0]), c(l[1]), c(l[2]), 255]
}

/// The fixed display mapping: radiance raw · 255, rounded half-even, clamped to 0..=255.
#[inline]
pub fn radiance_to_rgba8_fixed(l: &[i64; 3], radiance: &Format) -> [u8; 4] {
    let f = radiance.frac_bits;
    let c = |x: i64| {
        let v = round_shift(x as i128 * 255, f, Rounding::HalfEven);
        v.clamp(0, 255) as u8
    };
    [c(l[0]), c(l[1]), c(l[2]), 255]
}

impl Stage for DisplayUnit {
    const NAME: &'static str = "output";
    type Ctx<'a> = ();
    type In = [Num; 3];
    type Out = Same<[u8; 4]>;
    const UNIT: &'static str = "display";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        f.nums(format_args!("radiance"), "effects.radiance", x);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        f.levels(format_args!("rgba"), y);
    }

    #[inline(always)]
    fn fixed<W: Work>(&self, _: (), l: &[i64; 3], _: &mut Io<'_, W>) -> [u8; 4] {
        match &self.srgb {
            None => radiance_to_rgba8_fixed(l, &self.radiance),
            Some(e) => {
                let f = self.radiance.frac_bits;
                let c = |x: i64| e.encode(x as i128 * 255, f);
                [c(l[0]), c(l[1]), c(l[2]), 255]
            }
        }
    }

    fn float(&self, _: (), l: &[f64; 3], _: &mut Scratch) -> [u8; 4] {
        match self.srgb {
            None => radiance_to_rgba8_f64(l),
            Some(_) => {
                let c = |x: f64| SrgbEncoder::encode_f64(x * 255.0);
                [c(l[0]), c(l[1]), c(l[2]), 255]
            }
        }
    }

    fn dequantize(&self, y: &[u8; 4]) -> [u8; 4] {
        *y
    }

    fn roms(&self) -> Vec<Rom> {
        self.srgb.iter().map(SrgbEncoder::rom).collect()
    }

    /// Each level against the unrounded float radiance × 255 (alpha is 255 in both).
    fn check<C: Checks>(&self, _: (), r: &Evaluated<'_, Self>, c: &mut C) {
        let levels = Format::new(8, 0, false);
        let (fx, fl) = (*r.fixed, *r.float);
        let mut unrounded_diff: f64 = 0.0;
        for ch in 0..4 {
            let want = match (ch < 3, &self.srgb) {
                (false, _) => 255.0,
                (true, None) => (r.float_in[ch] * 255.0).clamp(0.0, 255.0),
                (true, Some(_)) => SrgbEncoder::level_f64(r.float_in[ch] * 255.0),
            };
            c.end_to_end(Signal::OutputRgba8, &levels, fx[ch] as i64, want);
            if fx[ch] != fl[ch] && ch < 3 {
                let d = match self.srgb {
                    None => (r.shadow_in[ch] - r.float_in[ch]).abs() * 255.0,
                    Some(_) => (SrgbEncoder::level_f64(r.shadow_in[ch] * 255.0) - want).abs(),
                };
                unrounded_diff = unrounded_diff.max(d);
            }
        }
        c.output(fx, fl, unrounded_diff);
    }
}
