//! The footprint as a list of weighted texels, for maps whose texels are not colours: the bump
//! and roughness pyramid and the environment map.
//!
//! A colour filter can be a tree of lerps, but a roughness texel must be blended by the law of
//! total covariance (math.md, "The roughness pyramid"), which is not a lerp of its parts. So
//! these maps go through the same selection (LOD or footprint assembly) and the same probe
//! positions and texel coordinates as the colour texture, but the sampler hands out every texel
//! with its exact integer weight w = w_s·w_t·w_λ (bilinear weights at the texel-coordinate
//! fraction bits, the level weight at the LOD fraction bits); the map's own blend then rounds
//! once. The weights of one fragment sum to N·2^(2·coord_frac + lod_frac) exactly; fractions
//! wider than `effects.fetch_weight_bits` (default [`WEIGHT_BITS`]) are truncated to it first
//! (so the products fit a u64 at any width).
//!
//! The float twin visits the same texels with real weights summing to 1.

use super::aniso::{probe_multiplier, AnisoOut};
use super::probe::ProbeUnit;
use super::sampler::{Work, Wrap};
use crate::config::FilterKind;
use crate::signals::Saturations;

/// Bits kept of each weight factor (bilinear s, t and the level weight) by default
/// (`effects.fetch_weight_bits`).
pub const WEIGHT_BITS: u32 = 18;

/// The widest weight factors: 64 probes of three factors of 2^19 keep the total below 2^64.
pub const MAX_WEIGHT_BITS: u32 = 19;

/// How a footprint's integer texel indices become the indices a map reads, and how a
/// bilinear sample's reads are reported to the work counter: a [`Wrap`] (the index wrapped
/// into the level, the 2×2 reported as one sample), or a cube face's extended grid
/// (`cube::CubeAddr`: the indices kept one texel beyond the face, resolved by the map).
pub trait Addressing: Copy {
    fn x(&self, i: i64, w: u32) -> u32;
    fn y(&self, j: i64, h: u32) -> u32;
    /// Report the sample's reads (`x`, `y` as [`Self::x`] and [`Self::y`] returned them).
    fn report(&self, work: &mut impl Work, level: u32, size: (u32, u32), x: [u32; 2], y: [u32; 2]);
}

impl Addressing for Wrap {
    #[inline(always)]
    fn x(&self, i: i64, w: u32) -> u32 {
        self.u.apply(i, w)
    }
    #[inline(always)]
    fn y(&self, j: i64, h: u32) -> u32 {
        self.v.apply(j, h)
    }
    #[inline(always)]
    fn report(&self, work: &mut impl Work, level: u32, _: (u32, u32), x: [u32; 2], y: [u32; 2]) {
        work.bilinear(level, x, y);
    }
}

/// Width and height of each level of a map.
pub trait Levels {
    fn level_size(&self, level: u32) -> (u32, u32);
}

/// A selection made for another map's level count, limited to `levels` (the last level reads
/// alone).
pub fn clamp_selection<T: Copy + Default>(sel: &AnisoOut<T>, levels: u32) -> AnisoOut<T> {
    let mut s = *sel;
    if s.lod.level + 1 >= levels {
        s.lod.level = levels - 1;
        s.lod.frac = T::default();
    }
    s
}

/// One bilinear sample of a footprint: texel (x[i], y[j]) of `level` weighs wx[i]·wy[j]·wl.
/// A map may combine the four texels before it applies the level weight (the same integers,
/// fewer wide products).
#[derive(Clone, Copy, Debug)]
pub struct SampleTexels {
    /// The probe (0..N) the sample belongs to.
    pub probe: u32,
    pub level: u32,
    pub x: [u32; 2],
    pub y: [u32; 2],
    pub wx: [u64; 2],
    pub wy: [u64; 2],
    pub wl: u64,
}

impl SampleTexels {
    /// Each texel with a nonzero weight: (x, y, w), rows outer, columns inner.
    #[inline]
    pub fn for_each_texel(&self, mut visit: impl FnMut(u32, u32, u64)) {
        for (jy, &yy) in self.y.iter().enumerate() {
            for (ix, &xx) in self.x.iter().enumerate() {
                let weight = self.wx[ix] * self.wy[jy] * self.wl;
                if weight != 0 {
                    visit(xx, yy, weight);
                }
            }
        }
    }
}

/// The total weight of a footprint of `probes` probes (each probe's bilinear and level weights
/// sum to one at their fraction bits), as [`ProbeUnit::footprint_texels`] returns it.
pub fn footprint_total_weight(probe: &ProbeUnit, probes: u32) -> u64 {
    let (tf, lf) = probe.weight_frac_bits();
    probes.max(1) as u64 * (1u64 << (2 * tf + lf))
}

impl ProbeUnit {
    /// Fraction bits of the bilinear and level weight factors of [`Self::footprint_texels`].
    pub fn weight_frac_bits(&self) -> (u32, u32) {
        (
            self.sampler.cfg.texel_coord.frac_bits.min(self.weight_bits),
            self.sampler.lod_frac_bits().min(self.weight_bits),
        )
    }

    /// The error of a footprint's weights in texels, for a compare bound: the texel-coordinate
    /// rounding, the weight factors' truncation to `fetch_weight_bits` (and the 24 bits the roughness
    /// blend keeps of the total), and the probe position's uv rounding scaled to the largest
    /// level read (`size` texels).
    pub fn weight_error(&self, size: u32, probes: u32) -> f64 {
        let tc = &self.sampler.cfg.texel_coord;
        let kept = (-(self.weight_bits as f64)).exp2() + 2f64.powi(-17);
        tc.rounding_error().max(0.0)
            + kept
            + self.uv.rounding_error() * size as f64 * (probes as f64 + 1.0)
            + 1e-9
    }

    /// Visit every bilinear sample of the footprint `a` around (u, v) with its integer weights;
    /// returns the total weight ([`footprint_total_weight`]). Reports the reads to `work`.
    #[allow(clippy::too_many_arguments)]
    pub fn footprint_texels<L: Levels, A: Addressing>(
        &self,
        map: &L,
        wrap: A,
        u: i64,
        v: i64,
        a: &AnisoOut<i64>,
        sat: &mut Saturations,
        work: &mut impl Work,
        mut visit: impl FnMut(&SampleTexels),
    ) -> u64 {
        let n = a.probes.max(1);
        let tf_in = self.sampler.cfg.texel_coord.frac_bits;
        let lf_in = self.sampler.lod_frac_bits();
        let (tf, lf) = self.weight_frac_bits();
        let one_t = 1u64 << tf;
        let one_l = 1u64 << lf;
        let frac_l = (a.lod.frac as u64) >> (lf_in - lf);
        let levels = if a.lod.frac == 0 { 1 } else { 2 };
        // The levels' sizes and weights, the same for every probe.
        let level_weights = if levels == 1 {
            [one_l, 0]
        } else {
            [one_l - frac_l, frac_l]
        };
        let sizes = [0, 1].map(|l| map.level_size(a.lod.level + l));
        let lines = (n > 1).then(|| {
            [
                self.probe_line(u, a.half_step[0], n),
                self.probe_line(v, a.half_step[1], n),
            ]
        });
        for i in 0..n {
            let (ui, vi) = match &lines {
                None => (u, v),
                Some([line_u, line_v]) => {
                    (self.probe_at(line_u, i, sat), self.probe_at(line_v, i, sat))
                }
            };
            work.probe();
            for l in 0..levels {
                let level = a.lod.level + l;
                let wl = level_weights[l as usize];
                let (w, h) = sizes[l as usize];
                let (i0, fa) = self.sampler.coord(ui, w, sat);
                let (j0, fb) = self.sampler.coord(vi, h, sat);
                let (fa, fb) = (fa >> (tf_in - tf), fb >> (tf_in - tf));
                let x = [wrap.x(i0, w), wrap.x(i0 + 1, w)];
                let y = [wrap.y(j0, h), wrap.y(j0 + 1, h)];
                wrap.report(work, level, (w, h), x, y);
                visit(&SampleTexels {
                    probe: i,
                    level,
                    x,
                    y,
                    wx: [one_t - fa as u64, fa as u64],
                    wy: [one_t - fb as u64, fb as u64],
                    wl,
                });
            }
        }
        n as u64 * (one_t * one_t * one_l)
    }
}

/// The float twin of [`ProbeUnit::footprint_texels`]: the same texels, real weights summing to
/// 1 (zero weights skipped).
#[allow(clippy::too_many_arguments)]
pub fn footprint_texels_f64<L: Levels, A: Addressing>(
    kind: FilterKind,
    map: &L,
    wrap: A,
    u: f64,
    v: f64,
    a: &AnisoOut<f64>,
    visit: impl FnMut(u32, u32, u32, f64),
) {
    let n = a.probes.max(1);
    footprint_texels_weighted_f64(kind, map, wrap, u, v, a, |_| (1.0, n as f64), visit)
}

/// [`footprint_texels_f64`] with probe i weighing m/d for (m, d) = `probe_weight(i)` (the
/// weights of the N probes summing to 1) instead of 1/N (= (1, N), the same f64 operations as
/// the plain walk).
#[allow(clippy::too_many_arguments)]
pub fn footprint_texels_weighted_f64<L: Levels, A: Addressing>(
    kind: FilterKind,
    map: &L,
    wrap: A,
    u: f64,
    v: f64,
    a: &AnisoOut<f64>,
    probe_weight: impl Fn(u32) -> (f64, f64),
    mut visit: impl FnMut(u32, u32, u32, f64),
) {
    footprint_probe_texels_f64(kind, map, wrap, u, v, a, probe_weight, |_, l, x, y, w| {
        visit(l, x, y, w)
    })
}

/// [`footprint_texels_weighted_f64`] telling the visitor each texel's probe index first (the
/// mixture lobe's probe groups, `mixture.rs`).
#[allow(clippy::too_many_arguments)]
pub fn footprint_probe_texels_f64<L: Levels, A: Addressing>(
    kind: FilterKind,
    map: &L,
    wrap: A,
    u: f64,
    v: f64,
    a: &AnisoOut<f64>,
    probe_weight: impl Fn(u32) -> (f64, f64),
    mut visit: impl FnMut(u32, u32, u32, u32, f64),
) {
    let n = a.probes.max(1);
    let levels = if a.lod.frac == 0.0 { 1 } else { 2 };
    for i in 0..n {
        let k = probe_multiplier(kind, n, i) as f64;
        let (pm, pd) = probe_weight(i);
        let (ui, vi) = if n == 1 {
            (u, v)
        } else {
            (u + a.half_step[0] * k, v + a.half_step[1] * k)
        };
        for l in 0..levels {
            let level = a.lod.level + l;
            let wl = match (levels, l) {
                (1, _) => 1.0,
                (_, 0) => 1.0 - a.lod.frac,
                _ => a.lod.frac,
            };
            let (w, h) = map.level_size(level);
            let s = ui * w as f64 - 0.5;
            let t = vi * h as f64 - 0.5;
            let (i0, j0) = (s.floor(), t.floor());
            let (fa, fb) = (s - i0, t - j0);
            let (i0, j0) = (i0 as i64, j0 as i64);
            let x = [wrap.x(i0, w), wrap.x(i0 + 1, w)];
            let y = [wrap.y(j0, h), wrap.y(j0 + 1, h)];
            let wx = [1.0 - fa, fa];
            let wy = [1.0 - fb, fb];
            for (jy, &yy) in y.iter().enumerate() {
                for (ix, &xx) in x.iter().enumerate() {
                    let weight = wx[ix] * wy[jy] * wl * pm / pd;
                    if weight != 0.0 {
                        visit(i, level, xx, yy, weight);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;
    use crate::fixed::grid_of_f64;
    use crate::stages::aniso::AnisoUnit;
    use crate::stages::interp::FragmentUv;
    use crate::stages::lod::TexDims;
    use crate::stages::sampler::SampleWork;

    struct Pyr(u32, u32, u32);
    impl Levels for Pyr {
        fn level_size(&self, l: u32) -> (u32, u32) {
            ((self.0 >> l).max(1), (self.1 >> l).max(1))
        }
    }

    #[test]
    fn weights_sum_exactly_and_match_the_float_twin() {
        for kind in [
            FilterKind::Trilinear,
            FilterKind::Footprint,
            FilterKind::Ext,
        ] {
            let mut cfg = preset("d3d11").unwrap();
            cfg.filter.kind = match kind {
                FilterKind::Trilinear => FilterKind::Footprint,
                k => k,
            };
            if kind == FilterKind::Trilinear {
                cfg.filter.max_probes = 1;
            }
            let aniso = AnisoUnit::new(&cfg).unwrap();
            let probe = ProbeUnit::new(&cfg);
            let map = Pyr(64, 32, 7);
            let dims = TexDims {
                width: 64,
                height: 32,
                levels: map.2,
            };
            let q = |x: f64, f: &crate::fixed::Format| grid_of_f64(f, x).unwrap() as i64;
            let ff = FragmentUv {
                u: 0.3137,
                v: 0.61,
                dudx: 0.21,
                dvdx: 0.013,
                dudy: -0.002,
                dvdy: 0.011,
            };
            let fi = FragmentUv {
                u: q(ff.u, &cfg.interp.uv),
                v: q(ff.v, &cfg.interp.uv),
                dudx: q(ff.dudx, &cfg.interp.deriv),
                dvdx: q(ff.dvdx, &cfg.interp.deriv),
                dudy: q(ff.dudy, &cfg.interp.deriv),
                dvdy: q(ff.dvdy, &cfg.interp.deriv),
            };
            let mut sat = Saturations::default();
            let sel = aniso.run_fixed(&fi, dims, &mut sat);
            let mut work = SampleWork::default();
            let mut sum = 0u64;
            let mut fixed = std::collections::BTreeMap::new();
            let total = probe.footprint_texels(
                &map,
                Wrap::default(),
                fi.u,
                fi.v,
                &sel,
                &mut sat,
                &mut work,
                |st| {
                    st.for_each_texel(|x, y, w| {
                        sum += w;
                        *fixed.entry((st.level, x, y)).or_insert(0.0) += w as f64;
                    })
                },
            );
            assert_eq!(sum, total);
            assert_eq!(total, footprint_total_weight(&probe, sel.probes));
            assert_eq!(work.probes, sel.probes as u64);
            let fsel = aniso.to_f64(&sel);
            let mut float = std::collections::BTreeMap::new();
            let mut fsum = 0.0;
            footprint_texels_f64(
                probe.kind,
                &map,
                Wrap::default(),
                ff.u,
                ff.v,
                &fsel,
                |l, x, y, w| {
                    fsum += w;
                    *float.entry((l, x, y)).or_insert(0.0) += w;
                },
            );
            assert!((fsum - 1.0).abs() < 1e-12);
            // The same texels, with weights within the coordinate rounding.
            for (key, w) in &fixed {
                let f = float.get(key).copied().unwrap_or(0.0);
                assert!((w / total as f64 - f).abs() < 0.02, "{kind:?} {key:?}");
            }
            assert_eq!(sat.total(), 0);
        }
    }
}
