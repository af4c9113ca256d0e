//! Isotropic MIP-level selection: λ = log2(max(|dX|, |dY|)) + bias, clamped, in level-0 texels.
//!
//! The longer axis is chosen on squared lengths and λ = ½·log2(max(|dX|², |dY|²)), which needs no
//! square root. The bias is added before the clamps and a saturated input stays saturated
//! (±∞), so a bias can never pull a clamped LOD back into range (D3D11 rule; hard case 19).

use super::aniso::{selection_flipped, AnisoOut};
use super::interp::FragmentUv;
use super::sampler::Work;
use super::words::Fields;
use super::Fx;
use super::{Checks, Decision, Evaluated, Io, Num, Rom, Scratch, Stage};
use crate::cost::{bits, Datapath};
use crate::error::KeyError;
use crate::fixed::check_formats;
use crate::fixed::{grid_of_f64, rounding_error_ulps, Format, Quantizer, WideQuantizer};
use crate::signals::{Saturations, Signal};
use crate::units::Log2;
use crate::units::Log2Config;
use serde::{Deserialize, Serialize};

/// Isotropic MIP-level selection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LodConfig {
    /// Derivatives scaled to level-0 texels.
    pub deriv_texels: Format,
    /// Squared footprint axis lengths |dX|², |dY|².
    pub deriv_sq: Format,
    /// λ after bias and clamps; `frac_bits` is the LOD fraction (trilinear weight) precision.
    pub lambda: Format,
    pub log2: Log2Config,
    /// Added to λ before the clamps (D3D11 order: a saturated λ stays saturated).
    #[serde(default)]
    pub bias: f64,
    #[serde(default)]
    pub min_lod: f64,
    #[serde(default = "default_max_lod")]
    pub max_lod: f64,
}

fn default_max_lod() -> f64 {
    1000.0
}

impl LodConfig {
    /// The LOD unit's operators for one fragment: the four derivatives scaled to texels, the two
    /// squared axis lengths, the longer one, its log2, the bias and the clamps, the rounding of
    /// λ and its split into level and weight. `deriv` is the interpolator's derivative format.
    pub fn datapath(&self, dp: &mut Datapath, deriv: &Format) {
        let t = bits(&self.deriv_texels);
        let sq = bits(&self.deriv_sq);
        let lambda = bits(&self.lambda);
        dp.mul("derivative·texture size", bits(deriv), 16, 4)
            .round("texel derivatives", &self.deriv_texels, 4)
            .mul("squares", t, t, 4)
            .adder("squared lengths", 2 * t + 1, 2)
            .round("squared lengths", &self.deriv_sq, 2)
            .cmp("longer axis", sq, 1);
        dp.within("log2", 1, |dp| self.log2.datapath(dp, sq));
        dp.adder("½·log2 + bias", lambda + 2, 1)
            .cmp("min/max LOD clamps", lambda, 2)
            .round("λ", &self.lambda, 1)
            .reg("level, weight out", (lambda + 4) as u64);
    }

    /// Check every width and range; keys relative to `lod`.
    pub fn validate(&self) -> Result<(), KeyError> {
        check_formats(&[
            ("deriv_texels", &self.deriv_texels, true),
            ("deriv_sq", &self.deriv_sq, false),
            ("lambda", &self.lambda, true),
        ])?;
        self.log2.validate().map_err(|e| e.within("log2"))?;
        let l = &self.lambda;
        if !(l.int_bits >= 1 && l.frac_bits <= 30) {
            let message = format!(
                "needs int_bits >= 1 and frac_bits <= 30 (got {}.{})",
                l.int_bits, l.frac_bits
            );
            return Err(KeyError::new("lambda", message));
        }
        for (key, v) in [
            ("bias", self.bias),
            ("min_lod", self.min_lod),
            ("max_lod", self.max_lod),
        ] {
            if !(v.is_finite() && v.abs() <= 1000.0) {
                let message =
                    format!("= {v} is out of range (expected a finite number in -1000..=1000)");
                return Err(KeyError::new(key, message));
            }
        }
        if self.min_lod > self.max_lod {
            let message = format!("= {} is above lod.max_lod = {}", self.min_lod, self.max_lod);
            return Err(KeyError::new("min_lod", message));
        }
        Ok(())
    }
}

/// The level pair the sampler reads and the blend between them.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LodOut<T> {
    /// λ after bias and all clamps (the lambda format's raw value for the fixed model).
    pub lambda: T,
    /// The finer level, ⌊λ⌋.
    pub level: u32,
    /// Weight of level + 1: frac(λ) (raw at lambda.frac_bits for the fixed model). 0 at the top
    /// level and under magnification.
    pub frac: T,
}

/// Bits of a level number in a test vector word (levels of a texture up to 2^32 texels wide).
pub const LEVEL_BITS: u32 = 6;

impl LodOut<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        f.num(format_args!("{p}lambda"), "lod.lambda", &mut self.lambda);
        f.uint(format_args!("{p}level"), LEVEL_BITS, &mut self.level);
        f.num(format_args!("{p}frac"), "lod.lambda", &mut self.frac);
    }
}

/// The built LOD unit for one texture size.
#[derive(Clone, Debug)]
pub struct LodUnit {
    pub cfg: LodConfig,
    log2: Log2,
    /// The max LOD on the lambda format's grid (converted once at load).
    max_raw: i64,
    /// Requantizations chosen once: derivatives × size into texels, squared lengths, and λ
    /// from the working resolution of `finish`.
    texels_out: WideQuantizer,
    /// Derivatives times a power-of-two size 2^s (index s): the same requantization from s
    /// fewer fraction bits, with no product (d·2^s at f fraction bits is d at f − s).
    texels_pow2: Vec<Quantizer>,
    sq_out: WideQuantizer,
    lambda_out: WideQuantizer,
    /// `finish` works at the finer of the log2 unit's resolution (plus the ½) and the lambda
    /// format's: the bias and the lower clamp (the min LOD, at least 0) there, made once.
    bias_wide: i128,
    lo_wide: i128,
    /// `finish` may work on i64: the bias, the lower clamp and the max LOD at the working
    /// resolution are below 2^52 in magnitude, and so is the top level's λ (below 2^wide).
    narrow_finish: bool,
    /// A λ value below this in magnitude, shifted to the working resolution and biased, stays
    /// below 2^62 (the i64 `finish`).
    narrow_value_limit: u128,
}

/// An unclamped λ: a value at `LodUnit::lambda_frac()` fraction bits, or an infinity that a
/// saturated (or zero) footprint stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lambda {
    NegInf,
    Value(i128),
    PosInf,
}

/// Texture size and level count the LOD is computed for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexDims {
    pub width: u32,
    pub height: u32,
    pub levels: u32,
}

impl TexDims {
    /// As a testbench's state (`Stage::context`).
    pub fn context(&self) -> Vec<(&'static str, u64)> {
        vec![
            ("width", self.width as u64),
            ("height", self.height as u64),
            ("levels", self.levels as u64),
        ]
    }

    /// The dimensions of a colour texture.
    #[inline]
    pub fn of(t: &crate::texture::Texture) -> Self {
        TexDims {
            width: t.width(),
            height: t.height(),
            levels: t.level_count(),
        }
    }
}

impl LodUnit {
    pub fn new(cfg: &LodConfig, deriv_in: Format) -> Result<Self, KeyError> {
        let to_grid = |x: f64| grid_of_f64(&cfg.lambda, x).unwrap_or(0) as i64;
        let log2 = Log2::new(cfg.log2).map_err(|e| e.within("lod.log2"))?;
        let wide = (log2.out_frac_bits() + 1).max(cfg.lambda.frac_bits);
        let up = wide - cfg.lambda.frac_bits;
        let bias_wide = (to_grid(cfg.bias) as i128) << up;
        let lo_wide = (to_grid(cfg.min_lod).max(0) as i128) << up;
        let below_2_52 = |x: i128| x.unsigned_abs() < 1 << 52;
        let narrow_finish = wide <= 51
            && below_2_52(bias_wide)
            && below_2_52(lo_wide)
            && below_2_52((to_grid(cfg.max_lod) as i128) << up);
        let narrow_value_limit = 1u128 << (61 - (wide - (log2.out_frac_bits() + 1)).min(61));
        Ok(LodUnit {
            // |derivative| ≤ 2^m times a u32 size; a sum of two squares ≤ 2^(2m + 1);
            // λ after the clamps, within the lambda format's range at the working resolution.
            // Footprints of a few texels are the rule, far inside the first two bounds.
            texels_out: WideQuantizer::new(
                deriv_in.frac_bits,
                cfg.deriv_texels,
                deriv_in.magnitude_bits() + 33,
            )
            .narrow_when_fits(),
            texels_pow2: (0..=deriv_in.frac_bits.min(31))
                .map(|s| Quantizer::new(deriv_in.frac_bits - s, cfg.deriv_texels))
                .collect(),
            sq_out: WideQuantizer::new(
                2 * cfg.deriv_texels.frac_bits,
                cfg.deriv_sq,
                2 * cfg.deriv_texels.magnitude_bits() + 2,
            )
            .narrow_when_fits(),
            lambda_out: WideQuantizer::new(
                wide,
                cfg.lambda,
                cfg.lambda.abs_bits() + (wide - cfg.lambda.frac_bits),
            ),
            bias_wide,
            lo_wide,
            narrow_finish,
            narrow_value_limit,
            cfg: cfg.clone(),
            log2,
            max_raw: to_grid(cfg.max_lod),
        })
    }

    pub fn log2_unit(&self) -> &Log2 {
        &self.log2
    }

    /// Derivatives in level-0 texels: (ux, vx, uy, vy) at deriv_texels.frac_bits.
    #[inline(always)]
    pub fn texel_derivs(
        &self,
        f: &FragmentUv<i64>,
        tex: TexDims,
        sat: &mut Saturations,
    ) -> [i128; 4] {
        self.texel_derivs_i64(f, tex, sat).map(|d| d as i128)
    }

    /// [`Self::texel_derivs`] as the quantizers give them, on i64 (every deriv_texels value
    /// fits one).
    #[inline(always)]
    pub fn texel_derivs_i64(
        &self,
        f: &FragmentUv<i64>,
        tex: TexDims,
        sat: &mut Saturations,
    ) -> [i64; 4] {
        let slot = sat.slot(Signal::LodDerivTexels);
        let pow2 = |size: u32| {
            size.is_power_of_two()
                .then(|| self.texels_pow2.get(size.trailing_zeros() as usize))
                .flatten()
        };
        if let (Some(qw), Some(qh)) = (pow2(tex.width), pow2(tex.height)) {
            return [
                qw.apply(f.dudx, slot),
                qh.apply(f.dvdx, slot),
                qw.apply(f.dudy, slot),
                qh.apply(f.dvdy, slot),
            ];
        }
        let mut scale = |d: i64, size: u32| self.texels_out.apply(d as i128 * size as i128, slot);
        [
            scale(f.dudx, tex.width),
            scale(f.dvdx, tex.height),
            scale(f.dudy, tex.width),
            scale(f.dvdy, tex.height),
        ]
    }

    /// A squared length (or any texel² quantity at 2·deriv_texels.frac_bits) in the deriv_sq
    /// format; `None` when it saturated high (then it stands for +∞).
    #[inline]
    pub fn squared(&self, raw: i128, sat: &mut Saturations) -> Option<i64> {
        let slot = sat.slot(Signal::LodDerivSq);
        let before = *slot;
        let v = self.sq_out.apply(raw, slot);
        (*slot == before || v != self.cfg.deriv_sq.max_raw()).then_some(v)
    }

    /// [`Self::squared`] of a raw the caller has on an i64, bit for bit.
    #[inline(always)]
    pub fn squared_i64(&self, raw: i64, sat: &mut Saturations) -> Option<i64> {
        let slot = sat.slot(Signal::LodDerivSq);
        let before = *slot;
        let v = self.sq_out.apply_i64(raw, slot);
        (*slot == before || v != self.cfg.deriv_sq.max_raw()).then_some(v)
    }

    /// ½·log2 of a squared length in deriv_sq format, at `lambda_frac()` fraction bits.
    #[inline]
    pub fn half_log2(&self, sq: Option<i64>) -> Lambda {
        match sq {
            None => Lambda::PosInf,
            Some(v) => match self.log2.log2(v as u128, self.cfg.deriv_sq.frac_bits) {
                None => Lambda::NegInf,
                Some(l) => Lambda::Value(l as i128),
            },
        }
    }

    /// Fraction bits of an unclamped [`Lambda::Value`]: the log2 unit's plus one (the ½).
    pub fn lambda_frac(&self) -> u32 {
        self.log2.out_frac_bits() + 1
    }

    /// Bias, then the clamps, then the split into level and weight (D3D11 order).
    ///
    /// On i64 where the unit's constants and the value allow ([`LodUnit::narrow_finish`]: every
    /// term below 2^52, a shifted value below 2^61, so no sum leaves an i64), else on i128: the
    /// same integers either way.
    #[inline(always)]
    pub fn finish(&self, lambda: Lambda, tex: TexDims, sat: &mut Saturations) -> LodOut<i64> {
        let value_fits = match lambda {
            Lambda::Value(l) => l.unsigned_abs() < self.narrow_value_limit,
            _ => true,
        };
        if !(self.narrow_finish && value_fits) {
            return self.finish_wide(lambda, tex, sat);
        }
        let c = &self.cfg;
        let lf = c.lambda.frac_bits;
        let unit = self.lambda_frac();
        let wide = unit.max(lf);
        // top ≥ −2^lf and the min with the max LOD is at most the max LOD: below 2^52 in
        // magnitude after the shift either way. The masks tell the compiler the shifts are
        // below 64.
        let top = (tex.levels as i64 - 1) << lf;
        let lo = self.lo_wide as i64;
        let hi = (self.max_raw.min(top) << ((wide - lf) & 63)).max(lo);
        let clamped = match lambda {
            Lambda::PosInf => hi,
            Lambda::NegInf => lo,
            Lambda::Value(l) => {
                (((l as i64) << ((wide - unit) & 63)) + self.bias_wide as i64).clamp(lo, hi)
            }
        };
        let lam = self
            .lambda_out
            .apply_i64(clamped, sat.slot(Signal::LodLambda));
        split(lam, lf, tex.levels)
    }

    /// [`Self::finish`] on i128, for any unit and value.
    #[inline(never)]
    pub fn finish_wide(&self, lambda: Lambda, tex: TexDims, sat: &mut Saturations) -> LodOut<i64> {
        let c = &self.cfg;
        let lf = c.lambda.frac_bits;
        // Work at the finer of the unit's and the lambda format's resolution.
        let unit = self.lambda_frac();
        let wide = unit.max(lf);
        let top = (tex.levels as i64 - 1) << lf;
        let lo = self.lo_wide;
        // Both shifts are below 64 (wide ≤ 62): the masks tell the compiler so.
        let hi = ((self.max_raw.min(top) as i128) << ((wide - lf) & 63)).max(lo);
        let clamped = match lambda {
            Lambda::PosInf => hi,
            Lambda::NegInf => lo,
            Lambda::Value(l) => ((l << ((wide - unit) & 63)) + self.bias_wide).clamp(lo, hi),
        };
        let lam = self.lambda_out.apply(clamped, sat.slot(Signal::LodLambda));
        split(lam, lf, tex.levels)
    }

    /// The fixed-point kernel: λ from the longer of the two footprint axes.
    #[inline(always)]
    pub fn run_fixed(
        &self,
        f: &FragmentUv<i64>,
        tex: TexDims,
        sat: &mut Saturations,
    ) -> LodOut<i64> {
        let d = self.texel_derivs_i64(f, tex, sat);
        let (sx, sy) = if products_fit_i64(&d) {
            let [ux, vx, uy, vy] = d;
            (
                self.squared_i64(ux * ux + vx * vx, sat),
                self.squared_i64(uy * uy + vy * vy, sat),
            )
        } else {
            self.lengths_wide(d, sat)
        };
        // A saturated (None) length is the longer one.
        let longest = match (sx, sy) {
            (Some(a), Some(b)) => Some(a.max(b)),
            _ => None,
        };
        self.finish(self.half_log2(longest), tex, sat)
    }

    /// The squared axis lengths on i128, for derivatives whose products may not fit an i64
    /// (kept out of line: footprints of 2^31 texels and more are rare).
    #[cold]
    #[inline(never)]
    fn lengths_wide(&self, d: [i64; 4], sat: &mut Saturations) -> (Option<i64>, Option<i64>) {
        let [ux, vx, uy, vy] = d.map(|x| x as i128);
        (
            self.squared(ux * ux + vx * vx, sat),
            self.squared(uy * uy + vy * vy, sat),
        )
    }

    /// The float reference.
    pub fn run_float(&self, f: &FragmentUv<f64>, tex: TexDims) -> LodOut<f64> {
        float_lod(&self.cfg, f, tex)
    }

    pub fn to_f64(&self, l: &LodOut<i64>) -> LodOut<f64> {
        LodOut {
            lambda: self.cfg.lambda.to_f64(l.lambda),
            level: l.level,
            frac: self.cfg.lambda.to_f64(l.frac),
        }
    }

    /// Bound on |λ_fixed − λ_float| given the same derivatives: the relative error of the squared
    /// length (texel scaling and squaring roundings) through log2, the log2 unit's own error,
    /// the final rounding, and f64 slack.
    pub fn local_bound(&self, f: &FragmentUv<f64>, tex: TexDims) -> f64 {
        let c = &self.cfg;
        let e = |fmt: &Format| rounding_error_ulps(fmt.rounding) * fmt.ulp();
        let lx = (f.dudx * tex.width as f64).hypot(f.dvdx * tex.height as f64);
        let ly = (f.dudy * tex.width as f64).hypot(f.dvdy * tex.height as f64);
        let len = lx.max(ly);
        if len == 0.0 {
            return e(&c.lambda);
        }
        let e_len = 2.0 * e(&c.deriv_texels);
        let e_sq = 2.0 * len * e_len + e_len * e_len + e(&c.deriv_sq);
        let rel = e_sq / (len * len);
        let ln2 = std::f64::consts::LN_2;
        // log2 of (1 ± rel) is at most rel/ln2 (for small rel); beyond that the bound is loose.
        let from_sq = if rel < 0.5 {
            rel / ln2
        } else {
            (1.0 / (1.0 - rel.min(0.999))).log2()
        };
        0.5 * (from_sq + self.log2.max_abs_error()) + e(&c.lambda) + 64.0 * f64::EPSILON
    }
}

/// Whether the texel derivatives' squares, their sums of two and the determinant's products
/// and difference all fit an i64: every |d| < 2^31, so each product is below 2^62 and each sum
/// or difference of two below 2^63 (the OR of the magnitudes is below 2^31 exactly when each
/// is). Footprints of a few texels are the rule, far inside this.
#[inline(always)]
pub fn products_fit_i64(d: &[i64; 4]) -> bool {
    (d[0].unsigned_abs() | d[1].unsigned_abs() | d[2].unsigned_abs() | d[3].unsigned_abs())
        < 1 << 31
}

/// Split a clamped λ (raw, lf fraction bits, within [0, levels − 1]) into level and weight.
#[inline]
fn split(lambda: i64, lf: u32, levels: u32) -> LodOut<i64> {
    let level = (lambda.max(0) >> lf) as u32;
    if level + 1 >= levels {
        return LodOut {
            lambda,
            level: levels - 1,
            frac: 0,
        };
    }
    LodOut {
        lambda,
        level,
        frac: lambda.max(0) & ((1 << lf) - 1),
    }
}

/// The float reference LOD.
pub fn float_lod(c: &LodConfig, f: &FragmentUv<f64>, tex: TexDims) -> LodOut<f64> {
    let (ux, vx) = (f.dudx * tex.width as f64, f.dvdx * tex.height as f64);
    let (uy, vy) = (f.dudy * tex.width as f64, f.dvdy * tex.height as f64);
    let longest = (ux * ux + vx * vx).max(uy * uy + vy * vy);
    float_finish(c, 0.5 * longest.log2(), tex)
}

/// Float bias, clamps and split of an unclamped λ (±∞ allowed).
pub fn float_finish(c: &LodConfig, unclamped: f64, tex: TexDims) -> LodOut<f64> {
    let top = tex.levels as f64 - 1.0;
    let lo = c.min_lod.max(0.0);
    let hi = c.max_lod.min(top).max(lo);
    let lambda = (unclamped + c.bias).clamp(lo, hi);
    let lambda = if lambda.is_nan() { hi } else { lambda };
    let level = lambda.floor() as u32;
    if level + 1 >= tex.levels {
        return LodOut {
            lambda,
            level: tex.levels - 1,
            frac: 0.0,
        };
    }
    LodOut {
        lambda,
        level,
        frac: lambda - level as f64,
    }
}

/// Trilinear selection: the LOD alone, as a one-probe selection (the colour filter's, and the
/// effect maps' rule when the colour filter is trilinear or EWA).
impl Stage for LodUnit {
    const NAME: &'static str = "lod";
    type Ctx<'a> = TexDims;
    type In = FragmentUv<Num>;
    type Out = AnisoOut<Num>;
    const UNIT: &'static str = "lod";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        x.fields("", f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        y.fields("", f);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        dims: TexDims,
        f: &FragmentUv<i64>,
        io: &mut Io<'_, W>,
    ) -> AnisoOut<i64> {
        AnisoOut::single(self.run_fixed(f, dims, io.sat))
    }

    fn float(&self, dims: TexDims, f: &FragmentUv<f64>, _: &mut Scratch) -> AnisoOut<f64> {
        AnisoOut::single(self.run_float(f, dims))
    }

    fn context(&self, tex: TexDims) -> Vec<(&'static str, u64)> {
        tex.context()
    }

    fn roms(&self) -> Vec<Rom> {
        vec![self.log2.rom()]
    }

    fn dequantize(&self, y: &AnisoOut<i64>) -> AnisoOut<f64> {
        AnisoOut::single(self.to_f64(&y.lod))
    }

    fn check<C: Checks>(&self, dims: TexDims, r: &Evaluated<'_, Self>, c: &mut C) {
        let (fx, fl) = (&r.fixed.lod, &r.float.lod);
        let bound = self.local_bound(r.shadow_in, dims);
        c.end_to_end(Signal::LodLambda, &self.cfg.lambda, fx.lambda, fl.lambda);
        let diff = (r.dequantized.lod.lambda - r.shadow.lod.lambda).abs();
        c.local(Signal::LodLambda, diff, bound, false);
        c.decision(Decision::LodLevel, fx.level != fl.level);
    }

    fn flipped(&self, fixed: &AnisoOut<i64>, float: &AnisoOut<f64>) -> bool {
        selection_flipped(fixed, float)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;
    use proptest::prelude::*;

    /// The power-of-two sizes' shifted requantization gives the product's integers and counts,
    /// at every size class, rounding and overflow mode.
    #[test]
    fn texel_derivatives_are_the_requantized_products() {
        let mut runner = crate::test_support::seeded_runner(61, 3000);
        runner
            .run(
                &(
                    any::<i64>(),
                    0u32..64,
                    0u32..32,
                    1u32..5000,
                    0usize..3,
                    any::<bool>(),
                    4u32..30,
                    0u32..30,
                ),
                |(d, sh, s, odd, mode, wrap, ib, fb)| {
                    let mut cfg = preset("d3d11").unwrap();
                    cfg.lod.deriv_texels =
                        crate::test_support::test_format(ib, fb, true, mode, wrap);
                    let deriv_in = cfg.interp.deriv;
                    let unit = LodUnit::new(&cfg.lod, deriv_in).unwrap();
                    let d = d >> sh;
                    let f = FragmentUv {
                        u: 0,
                        v: 0,
                        dudx: d,
                        dvdx: -d,
                        dudy: d / 3,
                        dvdy: d >> 7,
                    };
                    // A power of two and a size that is not one, in both orders.
                    for (width, height) in
                        [(1u32 << s, odd), (odd, 1u32 << s), (1 << s, 1 << (31 - s))]
                    {
                        let tex = TexDims {
                            width,
                            height,
                            levels: 1,
                        };
                        let mut sat = Saturations::default();
                        let got = unit.texel_derivs(&f, tex, &mut sat);
                        let mut n = 0;
                        let want = [
                            (f.dudx, width),
                            (f.dvdx, height),
                            (f.dudy, width),
                            (f.dvdy, height),
                        ]
                        .map(|(d, size)| {
                            cfg.lod.deriv_texels.requantize(
                                d as i128 * size as i128,
                                deriv_in.frac_bits,
                                &mut n,
                            ) as i128
                        });
                        prop_assert_eq!(got, want, "{}x{}", width, height);
                        prop_assert_eq!(sat.get(Signal::LodDerivTexels), n);
                    }
                    Ok(())
                },
            )
            .unwrap();
    }

    /// The LOD as it was before its i64 squares: the general path, kept as the reference.
    fn run_fixed_general(
        unit: &LodUnit,
        f: &FragmentUv<i64>,
        tex: TexDims,
        sat: &mut Saturations,
    ) -> LodOut<i64> {
        let [ux, vx, uy, vy] = unit.texel_derivs(f, tex, sat);
        let sx = unit.squared(ux * ux + vx * vx, sat);
        let sy = unit.squared(uy * uy + vy * vy, sat);
        let longest = match (sx, sy) {
            (Some(a), Some(b)) => Some(a.max(b)),
            _ => None,
        };
        unit.finish(unit.half_log2(longest), tex, sat)
    }

    /// The i64 squares give the general path's λ, level, weight and saturation counts bit for
    /// bit, on both sides of the 2^31 test, at random texel and squared-length formats.
    #[test]
    fn fast_lod_is_the_general_path() {
        let mut runner = crate::test_support::seeded_runner(64, 4000);
        runner
            .run(
                &(
                    (0usize..3, 4u32..40, 0u32..40, 8u32..62, 0u32..40),
                    (0usize..3, any::<bool>(), any::<bool>()),
                    (any::<[i64; 4]>(), 0u32..64, 0u32..64, 0u32..12, 1u32..3000),
                ),
                |(
                    (pi, tib, tfb, sib, sfb),
                    (mode, wrap, sq_signed),
                    (raw, sh, spread, sl, odd),
                )| {
                    let mut cfg = preset(["vulkan-core", "d3d11", "wide"][pi]).unwrap();
                    let t = crate::test_support::test_format;
                    cfg.lod.deriv_texels = t(tib, tfb, true, mode, wrap);
                    cfg.lod.deriv_sq = t(sib, sfb, sq_signed, 2 - mode, !wrap);
                    let unit = LodUnit::new(&cfg.lod, cfg.interp.deriv).unwrap();
                    let mut d = raw.map(|x| x >> (sh + (spread & 7)).min(63));
                    d[1] >>= spread / 8;
                    d[3] >>= spread % 16;
                    let f = FragmentUv {
                        u: 0,
                        v: 0,
                        dudx: d[0],
                        dvdx: d[1],
                        dudy: d[2],
                        dvdy: d[3],
                    };
                    for (width, height) in [(1u32 << sl, 1u32 << sl), (odd, 1 << sl)] {
                        let tex = TexDims {
                            width,
                            height,
                            levels: sl + 1,
                        };
                        let (mut a, mut b) = (Saturations::default(), Saturations::default());
                        let fast = unit.run_fixed(&f, tex, &mut a);
                        let general = run_fixed_general(&unit, &f, tex, &mut b);
                        prop_assert_eq!(fast, general, "{:?} {}x{}", d, width, height);
                        prop_assert_eq!(a, b);
                    }
                    Ok(())
                },
            )
            .unwrap();
    }

    fn frag(
        ux: f64,
        vx: f64,
        uy: f64,
        vy: f64,
        fmt: &Format,
    ) -> (FragmentUv<i64>, FragmentUv<f64>) {
        let g = |x: f64| grid_of_f64(fmt, x).unwrap() as i64;
        let fx = FragmentUv {
            u: 0,
            v: 0,
            dudx: g(ux),
            dvdx: g(vx),
            dudy: g(uy),
            dvdy: g(vy),
        };
        let fl = FragmentUv {
            u: 0.0,
            v: 0.0,
            dudx: fmt.to_f64(fx.dudx),
            dvdx: fmt.to_f64(fx.dvdx),
            dudy: fmt.to_f64(fx.dudy),
            dvdy: fmt.to_f64(fx.dvdy),
        };
        (fx, fl)
    }

    const TEX: TexDims = TexDims {
        width: 256,
        height: 256,
        levels: 9,
    };

    #[test]
    fn lambda_is_log2_of_longer_axis_within_bound() {
        for name in ["vulkan-core", "d3d11", "wide"] {
            let cfg = preset(name).unwrap();
            let unit = LodUnit::new(&cfg.lod, cfg.interp.deriv).unwrap();
            for &(ux, vx, uy, vy) in &[
                (4.0, 0.0, 0.0, 1.0),
                (0.5, 0.5, -0.5, 0.5),
                (3.0, 4.0, 1.0, 0.0),
                (0.01, 0.0, 0.0, 0.01),
            ] {
                let (fx, fl) = frag(
                    ux / 256.0,
                    vx / 256.0,
                    uy / 256.0,
                    vy / 256.0,
                    &cfg.interp.deriv,
                );
                let mut sat = Saturations::default();
                let a = unit.to_f64(&unit.run_fixed(&fx, TEX, &mut sat));
                let b = unit.run_float(&fl, TEX);
                assert!(
                    (a.lambda - b.lambda).abs() <= unit.local_bound(&fl, TEX),
                    "{name} {ux}: {} vs {}",
                    a.lambda,
                    b.lambda
                );
            }
        }
    }

    /// The i64 `finish` gives the i128 one's λ, level, weight and counts bit for bit, at random
    /// lambda formats, log2 resolutions, biases and LOD clamps, for values from 0 to far beyond
    /// the i64 limit and both infinities.
    #[test]
    fn narrow_finish_is_the_wide_one() {
        let mut runner = crate::test_support::seeded_runner(65, 4000);
        runner
            .run(
                &(
                    (1u32..20, 0u32..31, 0usize..3, any::<bool>(), 1u32..41),
                    (-1000.0f64..1000.0, -1000.0f64..1000.0, -1000.0f64..1000.0),
                    (any::<i64>(), 0u32..128, 0usize..4, 1u32..40),
                ),
                |((ib, fb, mode, wrap, out), (bias, a, b), (raw, sh, inf, levels))| {
                    let mut cfg = preset("d3d11").unwrap();
                    cfg.lod.lambda = crate::test_support::test_format(ib, fb, true, mode, wrap);
                    cfg.lod.log2.out_frac_bits = out;
                    cfg.lod.bias = bias;
                    cfg.lod.min_lod = a.min(b);
                    cfg.lod.max_lod = a.max(b);
                    let unit = LodUnit::new(&cfg.lod, cfg.interp.deriv).unwrap();
                    let v = ((raw as i128) << 40) >> sh;
                    let lambda = match inf {
                        0 => Lambda::PosInf,
                        1 => Lambda::NegInf,
                        _ => Lambda::Value(v),
                    };
                    let tex = TexDims {
                        width: 1,
                        height: 1,
                        levels,
                    };
                    let (mut x, mut y) = (Saturations::default(), Saturations::default());
                    let narrow = unit.finish(lambda, tex, &mut x);
                    let wide = unit.finish_wide(lambda, tex, &mut y);
                    prop_assert_eq!(narrow, wide, "{:?} at {} levels", lambda, levels);
                    prop_assert_eq!(x, y);
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn bias_cannot_unclamp_a_saturated_lod() {
        // Hard case 19: derivatives far beyond the deriv_sq range, bias −16: still the top level.
        let mut cfg = preset("vulkan-core").unwrap();
        cfg.lod.bias = -16.0;
        cfg.lod.deriv_sq = Format::new(20, 16, false); // |dX|² ≈ 1e12 does not fit 2^20
        let unit = LodUnit::new(&cfg.lod, cfg.interp.deriv).unwrap();
        let (fx, fl) = frag(4000.0, 0.0, 0.0, 4000.0, &cfg.interp.deriv);
        let mut sat = Saturations::default();
        let out = unit.run_fixed(&fx, TEX, &mut sat);
        assert_eq!(out.level, 8);
        assert!(sat.get(Signal::LodDerivSq) > 0);
        // The float reference has no saturation: λ = log2(4000·256) − 16 ≈ 3.97: the float
        // reference and the fixed model disagree exactly where the fixed format saturated, which
        // the compare reports as a saturation.
        assert!(unit.run_float(&fl, TEX).level < 8);
    }

    #[test]
    fn zero_derivatives_magnify_without_nan() {
        let cfg = preset("d3d11").unwrap();
        let unit = LodUnit::new(&cfg.lod, cfg.interp.deriv).unwrap();
        let (fx, fl) = frag(0.0, 0.0, 0.0, 0.0, &cfg.interp.deriv);
        let mut sat = Saturations::default();
        assert_eq!(
            unit.run_fixed(&fx, TEX, &mut sat),
            LodOut {
                lambda: 0,
                level: 0,
                frac: 0
            }
        );
        let f = unit.run_float(&fl, TEX);
        assert_eq!((f.lambda, f.level, f.frac), (0.0, 0, 0.0));
    }

    #[test]
    fn lod_fractions_are_exact_at_their_bits() {
        // Hard case 11: derivatives that give λ = 1 + k/2^lf exactly (within the log2 error)
        // produce weight k.
        let cfg = preset("d3d11").unwrap();
        let unit = LodUnit::new(&cfg.lod, cfg.interp.deriv).unwrap();
        for k in [0, 1, 64, 128, 255] {
            let lambda = 1.0 + k as f64 / 256.0;
            let len = lambda.exp2() / 256.0;
            let (fx, _) = frag(len, 0.0, 0.0, 0.0, &cfg.interp.deriv);
            let mut sat = Saturations::default();
            let out = unit.run_fixed(&fx, TEX, &mut sat);
            assert_eq!((out.level, out.frac), (1, k), "k = {k}");
        }
    }
}
