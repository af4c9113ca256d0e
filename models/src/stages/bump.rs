//! The bump and roughness pyramid and its fetch (math.md, "The roughness pyramid").
//!
//! A bump map's level 0 is a field of offset vectors f = (f_u, f_v) (f32, as the scene made them
//! from a height field or a normal map: see `docs/effects.md` for the sign convention). Both
//! twins build the pyramid by the paper's recursion ([`super::roughness`]) and then store each
//! texel in the model's roughness format:
//!
//! - `off`: f only; K = 0, and the fetch returns the filtered mean alone (a plain filtered bump
//!   map, the seed's "mirror" failure),
//! - `iso`: f and σ = √λmax; K = σ²·I,
//! - `aniso`: f and the factor D (d1, d2, d3); K = D·Dᵀ.
//!
//! The fixed twin stores what its widths can hold (f at `roughness.bump`, D or σ at
//! `roughness.factor`) and decodes K once per texel when the map is built, as a texture unit's
//! decoder would on every read. The fetch visits the footprint's texels with their weights
//! ([`super::fetch`]) and blends them by the law of total covariance, rounded once.

use super::words::Fields;
use super::Fx;
use crate::cost::{bits, Datapath, Op};
use crate::error::MapError;
use serde::{Deserialize, Serialize};

use super::aniso::AnisoOut;
use super::fetch::{clamp_selection, footprint_texels_f64, footprint_total_weight, Levels};
use super::interp::FragmentUv;
use super::probe::ProbeUnit;
use super::roughness::{
    blend_f64, blend_weight_drop, build_pyramid, lambda_max_f64, reduce_f64, BlendSums, Cov,
    PyramidLevel, RoughTexel, RoughnessConfig,
};
use super::sampler::{Work, Wrap};
use super::{max_diff, Checks, Evaluated, FetchIn, Io, Num, Scratch, Stage};
use crate::config::FilterKind;
use crate::fixed::from_f32;
use crate::signals::{Saturations, Signal};

/// What the roughness pyramid stores besides the mean bump vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoughnessMode {
    /// Nothing: the bumps are filtered, their roughness is lost.
    Off,
    /// σ = √λmax: the largest direction's roughness in every direction.
    Iso,
    /// D with D·Dᵀ = K.
    #[default]
    Aniso,
}

impl RoughnessMode {
    pub fn name(self) -> &'static str {
        match self {
            RoughnessMode::Off => "off",
            RoughnessMode::Iso => "iso",
            RoughnessMode::Aniso => "aniso",
        }
    }

    /// Stored bits per texel: two bump components plus 0, 1 or 3 factor components.
    pub fn texel_bits(self, cfg: &RoughnessConfig) -> u32 {
        let extra = match self {
            RoughnessMode::Off => 0,
            RoughnessMode::Iso => 1,
            RoughnessMode::Aniso => 3,
        };
        2 * cfg.bump.total_bits() + extra * cfg.factor.total_bits()
    }

    /// Stored bytes per texel (bits rounded up to whole bytes).
    pub fn texel_bytes(self, cfg: &RoughnessConfig) -> u32 {
        self.texel_bits(cfg).div_ceil(8)
    }
}

/// A bump map in both number systems, stored in one roughness mode.
#[derive(Clone, Debug)]
pub struct BumpMap {
    pub mode: RoughnessMode,
    pub float: Vec<PyramidLevel<RoughTexel<f64>>>,
    pub fixed: Vec<PyramidLevel<RoughTexel<i64>>>,
    pub cfg: RoughnessConfig,
    /// Saturations while the fixed pyramid was built (quantising f, the recursion, the factor).
    pub build_saturations: u64,
}

impl Levels for BumpMap {
    #[inline]
    fn level_size(&self, level: u32) -> (u32, u32) {
        let l = &self.fixed[(level as usize).min(self.fixed.len() - 1)];
        (l.width, l.height)
    }
}

impl BumpMap {
    /// Build both pyramids from a level-0 field (`width`×`height`, powers of two).
    pub fn new(
        width: u32,
        height: u32,
        field: &[[f32; 2]],
        mode: RoughnessMode,
        cfg: &RoughnessConfig,
    ) -> Result<BumpMap, MapError> {
        cfg.validate().map_err(|e| e.within("effects.roughness"))?;
        let level0_f: Vec<RoughTexel<f64>> = field
            .iter()
            .map(|f| RoughTexel {
                f: [f[0] as f64, f[1] as f64],
                k: Cov::default(),
            })
            .collect();
        let mut float = build_pyramid(width, height, &level0_f, reduce_f64)?;
        for level in &mut float {
            for t in &mut level.texels {
                t.k = store_f64(mode, &t.k);
            }
        }
        let mut sat = 0u64;
        let level0_i: Vec<RoughTexel<i64>> = field
            .iter()
            .map(|f| RoughTexel {
                f: [
                    from_f32(&cfg.bump, f[0], &mut sat),
                    from_f32(&cfg.bump, f[1], &mut sat),
                ],
                k: Cov::default(),
            })
            .collect();
        let mut fixed = cfg.pyramid_fixed(width, height, &level0_i, &mut sat)?;
        for level in &mut fixed {
            for t in &mut level.texels {
                t.k = store_fixed(cfg, mode, &t.k, &mut sat);
            }
        }
        Ok(BumpMap {
            mode,
            float,
            fixed,
            cfg: *cfg,
            build_saturations: sat,
        })
    }

    pub fn level_count(&self) -> u32 {
        self.fixed.len() as u32
    }

    /// The fixed fetch: every texel of the footprint, blended by the law of total covariance
    /// with one rounding per value. `scratch` is reused (no allocation once warm).
    #[allow(clippy::too_many_arguments)]
    pub fn fetch_fixed(
        &self,
        probe: &ProbeUnit,
        wrap: Wrap,
        u: i64,
        v: i64,
        sel: &AnisoOut<i64>,
        sat: &mut Saturations,
        work: &mut impl Work,
        scratch: &mut Vec<(u64, RoughTexel<i64>)>,
    ) -> RoughTexel<i64> {
        let sel = clamp_selection(sel, self.level_count());
        let mut t = if self.cfg.blend_sums_fit_i64() {
            // The blend's sums gathered during the walk (the weights' total, hence their
            // shift, is known before it).
            let total = footprint_total_weight(probe, sel.probes);
            let drop = blend_weight_drop(total as u128).min(63);
            let mut sums = BlendSums::default();
            probe.footprint_texels(self, wrap, u, v, &sel, sat, work, |st| {
                let level = &self.fixed[st.level as usize];
                st.for_each_texel(|x, y, w| {
                    sums.add(
                        (w >> drop) as i64,
                        &level.texels[(y * level.width + x) as usize],
                    )
                });
            });
            self.cfg.blend_from_sums(&sums, sat.slot(Signal::BumpBlend))
        } else {
            scratch.clear();
            probe.footprint_texels(self, wrap, u, v, &sel, sat, work, |st| {
                let level = &self.fixed[st.level as usize];
                st.for_each_texel(|x, y, w| {
                    scratch.push((w, level.texels[(y * level.width + x) as usize]))
                });
            });
            self.cfg.blend_fixed(scratch, sat.slot(Signal::BumpBlend))
        };
        if self.mode == RoughnessMode::Off {
            // A plain filtered bump map: the mean only, no roughness from the spread either.
            t.k = Cov::default();
        }
        t
    }

    /// The float twin of [`fetch_fixed`](Self::fetch_fixed).
    #[allow(clippy::too_many_arguments)]
    pub fn fetch_f64(
        &self,
        kind: FilterKind,
        wrap: Wrap,
        u: f64,
        v: f64,
        sel: &AnisoOut<f64>,
        scratch: &mut Vec<(f64, RoughTexel<f64>)>,
    ) -> RoughTexel<f64> {
        scratch.clear();
        let sel = clamp_selection(sel, self.level_count());
        footprint_texels_f64(kind, self, wrap, u, v, &sel, |l, x, y, w| {
            let level = &self.float[l as usize];
            scratch.push((w, level.texels[(y * level.width + x) as usize]));
        });
        let mut t = blend_f64(scratch);
        if self.mode == RoughnessMode::Off {
            t.k = Cov::default();
        }
        t
    }

    /// Level-0 lookup (nearest texel) of the float field, for the supersampled truth.
    pub fn finest_f64(&self, wrap: Wrap, u: f64, v: f64) -> [f64; 2] {
        let l = &self.float[0];
        let bl = crate::texture::bilinear_fn(l.width, l.height, u, v, wrap.u, wrap.v);
        let mut f = [0.0; 2];
        for (x, y, w) in bl {
            let t = l.texels[(y * l.width + x) as usize];
            f[0] += w * t.f[0];
            f[1] += w * t.f[1];
        }
        f
    }
}

/// What a stored float texel decodes to.
fn store_f64(mode: RoughnessMode, k: &Cov<f64>) -> Cov<f64> {
    match mode {
        RoughnessMode::Off => Cov::default(),
        // D·Dᵀ = K exactly in the reference.
        RoughnessMode::Aniso => *k,
        RoughnessMode::Iso => {
            let l = lambda_max_f64(k).max(0.0);
            Cov {
                k11: l,
                k12: 0.0,
                k22: l,
            }
        }
    }
}

/// Encode K in the stored format and decode it again (products rounded once to `cov`).
fn store_fixed(
    cfg: &RoughnessConfig,
    mode: RoughnessMode,
    k: &Cov<i64>,
    sat: &mut u64,
) -> Cov<i64> {
    let fd = cfg.factor.frac_bits;
    let sq = |a: i64, b: i64, sat: &mut u64| cfg.cov.requantize(a as i128 * b as i128, 2 * fd, sat);
    match mode {
        RoughnessMode::Off => Cov::default(),
        RoughnessMode::Aniso => {
            let d = cfg.factor_fixed(k, sat);
            let k22 = cfg.cov.requantize(
                d.d2 as i128 * d.d2 as i128 + d.d3 as i128 * d.d3 as i128,
                2 * fd,
                sat,
            );
            Cov {
                k11: sq(d.d1, d.d1, sat),
                k12: sq(d.d1, d.d2, sat),
                k22,
            }
        }
        RoughnessMode::Iso => {
            let s = cfg.sqrt_lambda_max_fixed(k, sat);
            let l = sq(s, s, sat);
            Cov {
                k11: l,
                k12: 0,
                k22: l,
            }
        }
    }
}

/// What a map's fetch walks with: the probe unit (probe positions, texel coordinates and their
/// weights, the selection's rule) and the map's addressing.
#[derive(Clone, Copy, Debug)]
pub struct MapFetchCtx<'a> {
    pub probe: &'a ProbeUnit,
    pub wrap: Wrap,
}

impl BumpMap {
    /// The fixed pyramid's texels of a footprint, dequantized, with the float twin's weights.
    fn fixed_texels_f64(
        &self,
        ctx: MapFetchCtx<'_>,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        mut visit: impl FnMut(f64, RoughTexel<f64>),
    ) {
        let sel = clamp_selection(sel, self.level_count());
        footprint_texels_f64(
            ctx.probe.kind,
            self,
            ctx.wrap,
            f.u,
            f.v,
            &sel,
            |l, x, y, w| {
                let level = &self.fixed[l as usize];
                visit(
                    w,
                    self.cfg
                        .texel_to_f64(&level.texels[(y * level.width + x) as usize]),
                );
            },
        );
    }
}

impl BumpMap {
    /// Texel (x, y) of `level`: of the float pyramid, or the fixed one dequantized.
    #[inline]
    pub fn texel_f64(&self, fixed: bool, level: u32, x: u32, y: u32) -> RoughTexel<f64> {
        if fixed {
            let l = &self.fixed[level as usize];
            self.cfg.texel_to_f64(&l.texels[(y * l.width + x) as usize])
        } else {
            let l = &self.float[level as usize];
            l.texels[(y * l.width + x) as usize]
        }
    }

    /// A level of the fixed pyramid.
    #[inline]
    pub fn fixed_level(&self, level: u32) -> &PyramidLevel<RoughTexel<i64>> {
        &self.fixed[level as usize]
    }

    /// The compare's local bounds of a fetch's f and K at the fixed selection (`x`: the
    /// shadow's input): the weights' error times the spread of the texels read, plus the
    /// roundings.
    pub fn fetch_bounds(
        &self,
        ctx: MapFetchCtx<'_>,
        x: &(FragmentUv<f64>, AnisoOut<f64>),
    ) -> (f64, f64) {
        let (mut lo, mut hi) = ([f64::MAX; 5], [f64::MIN; 5]);
        self.fixed_texels_f64(ctx, x, |_, t| {
            for (i, v) in [t.f[0], t.f[1], t.k.k11, t.k.k12, t.k.k22]
                .into_iter()
                .enumerate()
            {
                lo[i] = lo[i].min(v);
                hi[i] = hi[i].max(v);
            }
        });
        self.bounds_of_spread(ctx, x, lo, hi)
    }

    fn bounds_of_spread(
        &self,
        ctx: MapFetchCtx<'_>,
        x: &(FragmentUv<f64>, AnisoOut<f64>),
        lo: [f64; 5],
        hi: [f64; 5],
    ) -> (f64, f64) {
        let cfg = &self.cfg;
        let spread = |i: usize| if hi[i] >= lo[i] { hi[i] - lo[i] } else { 0.0 };
        let sf = spread(0).max(spread(1));
        let sk = spread(2).max(spread(3)).max(spread(4));
        let sel = clamp_selection(&x.1, self.level_count());
        let (w, h) = self.level_size(sel.lod.level);
        let ew = ctx.probe.weight_error(w.max(h), sel.probes);
        let bound_f = 4.0 * ew * sf + 2.0 * cfg.bump.rounding_error();
        let bound_k = 4.0 * ew * (sk + 4.0 * sf * sf)
            + 3.0 * cfg.cov.rounding_error()
            + 2.0 * sf * cfg.bump.rounding_error();
        (bound_f, bound_k)
    }
}

/// The bump/roughness fetch: the footprint's texels blended by the law of total covariance.
impl BumpMap {
    /// One texel lane of the blend by the law of total covariance: the texel's weight
    /// w_s·w_t·w_λ, then Σw, Σw·f and (with roughness) Σw·K and Σw·f·fᵀ; and once per
    /// fragment the division by Σw (a shift when the weights' total is a power of two, which
    /// footprint's and trilinear's are) and K = M − f̄·f̄ᵀ. `ext` divides by N + 1 probes' total.
    pub fn datapath(
        e: &crate::config::EffectsConfig,
        weight_bits: u32,
        ext: bool,
        dp: &mut Datapath,
        lanes: u64,
    ) {
        let (f, k) = (bits(&e.roughness.bump), bits(&e.roughness.cov));
        let w = 3 * weight_bits;
        let rough = e.roughness_mode != RoughnessMode::Off;
        dp.within("texel weights", lanes, |dp| {
            dp.mul("w_s·w_t", weight_bits, weight_bits, 1)
                .mul("·w_λ", 2 * weight_bits, weight_bits, 1)
                .adder("Σw", w + 8, 1)
                .mul("w·f", w, f, 2)
                .adder("Σw·f", w + f + 8, 2);
            // The stored factor decoded to K on every read: D·Dᵀ (three products) or σ².
            let d = bits(&e.roughness.factor);
            match e.roughness_mode {
                RoughnessMode::Aniso => {
                    dp.mul("decode D·Dᵀ", d, d, 3)
                        .adder("decode sums", 2 * d + 1, 1);
                }
                RoughnessMode::Iso => {
                    dp.mul("decode σ²", d, d, 1);
                }
                RoughnessMode::Off => {}
            }
            if rough {
                dp.mul("f·fᵀ", f, f, 3)
                    .mul("w·(K + f·fᵀ)", w, k.max(2 * f) + 1, 3)
                    .adder("Σw·(K + f·fᵀ)", w + k.max(2 * f) + 9, 3);
            }
        });
        let divide = if ext {
            Op::Recurrence {
                digits: k.max(f),
                bits: w + 9,
            }
        } else {
            Op::Shift {
                bits: w + k.max(f),
                range: w + 8,
            }
        };
        Self::blend_finish_datapath(e, divide, "", ("bump texel out", 1), dp);
    }

    /// The blend's finalisation from its sums: the division by Σw (`divide`), f̄ and, with
    /// roughness, K = M − f̄·f̄ᵀ, and the register of the blended texels (`out`: its name and
    /// how many texels it holds). `sub` subscripts the labels (the mixture's groups: "_g").
    pub(crate) fn blend_finish_datapath(
        e: &crate::config::EffectsConfig,
        divide: Op,
        sub: &str,
        out: (&str, u64),
        dp: &mut Datapath,
    ) {
        let (f, k) = (bits(&e.roughness.bump), bits(&e.roughness.cov));
        let rough = e.roughness_mode != RoughnessMode::Off;
        let sums = if rough { 5 } else { 2 };
        dp.add(&format!("/ Σw{sub}"), divide, sums)
            .round(&format!("f̄{sub}"), &e.roughness.bump, 2);
        if rough {
            dp.mul(&format!("f̄{sub}·f̄{sub}ᵀ"), f, f, 3)
                .adder(&format!("M{sub} − f̄{sub}·f̄{sub}ᵀ"), k + 1, 3)
                .round(&format!("K{sub}"), &e.roughness.cov, 3);
        }
        dp.reg(
            out.0,
            out.1 * (2 * f + if rough { 3 * k } else { 0 }) as u64,
        );
    }
}

impl Stage for BumpMap {
    const NAME: &'static str = "bump";
    type Ctx<'a> = MapFetchCtx<'a>;
    type In = FetchIn;
    type Out = RoughTexel<Num>;
    const UNIT: &'static str = "bump";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        super::sampler::fetch_in_fields(x, f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        y.fields("", f);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        ctx: MapFetchCtx<'_>,
        (f, sel): &(FragmentUv<i64>, AnisoOut<i64>),
        io: &mut Io<'_, W>,
    ) -> RoughTexel<i64> {
        let scratch = &mut io.scratch.rough_fixed;
        self.fetch_fixed(ctx.probe, ctx.wrap, f.u, f.v, sel, io.sat, io.work, scratch)
    }

    fn float(
        &self,
        ctx: MapFetchCtx<'_>,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        scratch: &mut Scratch,
    ) -> RoughTexel<f64> {
        let kind = ctx.probe.kind;
        self.fetch_f64(kind, ctx.wrap, f.u, f.v, sel, &mut scratch.rough_float)
    }

    /// The fixed pyramid's own texels blended with float weights at the fixed selection.
    fn shadow(
        &self,
        ctx: MapFetchCtx<'_>,
        x: &(FragmentUv<f64>, AnisoOut<f64>),
        scratch: &mut Scratch,
    ) -> RoughTexel<f64> {
        let items = &mut scratch.rough_float;
        items.clear();
        self.fixed_texels_f64(ctx, x, |w, t| items.push((w, t)));
        let mut t = blend_f64(items);
        if self.mode == RoughnessMode::Off {
            t.k = Cov::default();
        }
        t
    }

    fn dequantize(&self, t: &RoughTexel<i64>) -> RoughTexel<f64> {
        self.cfg.texel_to_f64(t)
    }

    /// The shadow differs from the fixed fetch by the weights' coordinate rounding (texel
    /// coordinate ulp plus the probe position's uv rounding, in texels) times the spread of the
    /// texels read, plus the one final rounding.
    fn check<C: Checks>(&self, ctx: MapFetchCtx<'_>, r: &Evaluated<'_, Self>, c: &mut C) {
        let cfg = &self.cfg;
        let (fx, fl, sh, dq) = (r.fixed, r.float, r.shadow, r.dequantized);
        for i in 0..2 {
            c.end_to_end(Signal::BumpF, &cfg.bump, fx.f[i], fl.f[i]);
        }
        let kf = [fx.k.k11, fx.k.k12, fx.k.k22];
        let kl = [fl.k.k11, fl.k.k12, fl.k.k22];
        for i in 0..3 {
            c.end_to_end(Signal::BumpK, &cfg.cov, kf[i], kl[i]);
        }
        let (mut lo, mut hi) = ([f64::MAX; 5], [f64::MIN; 5]);
        self.fixed_texels_f64(ctx, r.shadow_in, |_, t| {
            for (i, v) in [t.f[0], t.f[1], t.k.k11, t.k.k12, t.k.k22]
                .into_iter()
                .enumerate()
            {
                lo[i] = lo[i].min(v);
                hi[i] = hi[i].max(v);
            }
        });
        let (bound_f, bound_k) = self.bounds_of_spread(ctx, r.shadow_in, lo, hi);
        c.local(Signal::BumpF, max_diff(&dq.f, &sh.f), bound_f, false);
        let kd = [dq.k.k11, dq.k.k12, dq.k.k22];
        let ks = [sh.k.k11, sh.k.k12, sh.k.k22];
        c.local(Signal::BumpK, max_diff(&kd, &ks), bound_k, false);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::roughness::direct_covariance_f64;

    fn field(w: u32, h: u32) -> Vec<[f32; 2]> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                [
                    ((x * 0.37 + y * 0.11) % 1.0) - 0.5,
                    ((x * 0.07 - y * 0.29) % 0.8) * 0.5,
                ]
            })
            .collect()
    }

    #[test]
    fn stored_pyramid_matches_direct_covariance() {
        let (w, h) = (16, 8);
        let f = field(w, h);
        let cfg = RoughnessConfig::default();
        let map = BumpMap::new(w, h, &f, RoughnessMode::Aniso, &cfg).unwrap();
        // Level 2 texel (1, 0) covers level-0 texels x in 4..8, y in 0..4.
        let under: Vec<RoughTexel<f64>> = (0..4)
            .flat_map(|y| (4..8).map(move |x| (x, y)))
            .map(|(x, y)| RoughTexel {
                f: [
                    f[(y * w + x) as usize][0] as f64,
                    f[(y * w + x) as usize][1] as f64,
                ],
                k: Cov::default(),
            })
            .collect();
        let direct = direct_covariance_f64(&under);
        let t = map.float[2].texels[1];
        for (a, b) in [
            (t.k.k11, direct.k.k11),
            (t.k.k12, direct.k.k12),
            (t.k.k22, direct.k.k22),
        ] {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-3), "{a} vs {b}");
        }
        // The fixed stored K (encoded as D and decoded) lies within its bound plus the factor's
        // rounding.
        let tf = cfg.texel_to_f64(&map.fixed[2].texels[1]);
        let bound = cfg.pyramid_bound(2, 1.0) + 8.0 * cfg.factor.ulp();
        assert!((tf.k.k11 - direct.k.k11).abs() <= bound);
        assert!((tf.k.k22 - direct.k.k22).abs() <= bound);
        assert_eq!(map.build_saturations, 0);
    }

    #[test]
    fn modes_store_what_they_say() {
        let (w, h) = (8, 8);
        let f = field(w, h);
        let cfg = RoughnessConfig::default();
        let off = BumpMap::new(w, h, &f, RoughnessMode::Off, &cfg).unwrap();
        let iso = BumpMap::new(w, h, &f, RoughnessMode::Iso, &cfg).unwrap();
        let an = BumpMap::new(w, h, &f, RoughnessMode::Aniso, &cfg).unwrap();
        for l in 0..off.level_count() as usize {
            for i in 0..off.float[l].texels.len() {
                assert_eq!(off.float[l].texels[i].k, Cov::default());
                assert_eq!(off.fixed[l].texels[i].k, Cov::default());
                let ki = iso.float[l].texels[i].k;
                let ka = an.float[l].texels[i].k;
                // The isotropic σ² is the largest eigenvalue: it dominates K in every direction.
                assert!(ki.k11 + 1e-15 >= ka.k11 && ki.k22 + 1e-15 >= ka.k22);
                assert_eq!(ki.k12, 0.0);
            }
        }
        assert_eq!(RoughnessMode::Off.texel_bytes(&cfg), 4);
        // 2 × 16 bump bits + 3 × 19 factor bits = 89 bits.
        assert_eq!(RoughnessMode::Aniso.texel_bytes(&cfg), 12);
    }

    /// The fetch gathers the blend's sums while it walks (when they fit an i64): the same
    /// texel and saturation count as the blend of the footprint's collected texels.
    #[test]
    fn fetch_equals_the_blend_of_the_footprint_texels() {
        use crate::config::preset;
        use crate::fixed::Format;
        use crate::stages::sampler::SampleWork;
        use proptest::prelude::*;
        // The default widths (64-bit sums), and 30-bit bump vectors (the collected texels).
        for (seed, bump, fits) in [
            (61, None, true),
            (62, Some(Format::new(2, 28, true)), false),
        ] {
            let mut runner = crate::test_support::seeded_runner(seed, 300);
            let mut model = preset("d3d11").unwrap();
            model.filter.kind = FilterKind::Footprint;
            model.filter.max_probes = 16;
            let probe = ProbeUnit::new(&model);
            let mut cfg = RoughnessConfig::default();
            if let Some(b) = bump {
                cfg.bump = b;
            }
            assert_eq!(cfg.blend_sums_fit_i64(), fits);
            let (w, h) = (32, 16);
            let map = BumpMap::new(w, h, &field(w, h), RoughnessMode::Aniso, &cfg).unwrap();
            let cases =
                crate::test_support::footprint_cases(&model, 6, probe.sampler.lod_frac_bits());
            runner
                .run(&cases, |(u, v, sel)| {
                    let wrap = Wrap::default();
                    let mut sat = Saturations::default();
                    let mut scratch = Vec::new();
                    let got = map.fetch_fixed(
                        &probe,
                        wrap,
                        u,
                        v,
                        &sel,
                        &mut sat,
                        &mut SampleWork::default(),
                        &mut scratch,
                    );
                    let mut items = Vec::new();
                    probe.footprint_texels(
                        &map,
                        wrap,
                        u,
                        v,
                        &clamp_selection(&sel, map.level_count()),
                        &mut Saturations::default(),
                        &mut SampleWork::default(),
                        |st| {
                            let l = &map.fixed[st.level as usize];
                            st.for_each_texel(|x, y, w| {
                                items.push((w, l.texels[(y * l.width + x) as usize]))
                            })
                        },
                    );
                    let mut blend_sat = 0;
                    let want = cfg.blend_fixed(&items, &mut blend_sat);
                    prop_assert_eq!(got, want);
                    prop_assert_eq!(*sat.slot(Signal::BumpBlend), blend_sat);
                    Ok(())
                })
                .unwrap();
        }
    }
}
