//! The mixture lobe (`effects.env_lobe = "mixture"`, ours, issue 18): the environment lookup
//! samples the slope distribution inside the footprint instead of its Gaussian fit.
//!
//! The `single` lobe reflects one footprint-averaged bumped normal and blurs the lookup with the
//! whole covariance K = within-probe K + between-probe spread (the law of total covariance). The
//! mixture splits the bump footprint's N probes along the major axis into G = min(lookups, N)
//! groups of consecutive probes (probe i in group ⌊i·G/N⌋, `env_mixture_lookups` = a power of
//! two ≤ 16), blends each group's texels by the law of total covariance on its own
//! ([`BumpGroups`]: the group's mean f and its K, which holds the within-group part only), and
//! gives each group its own perturbed normal, reflection, environment footprint (the cone from
//! the group's K) and environment lookup. The G radiances are averaged by the groups' probe
//! counts m_g ([`EnvMixture`]: Σ m_g·E_g / N, one rounding), so a constant environment stays
//! exactly constant. The highlight and the diffuse term keep the averaged normal and the whole K.
//!
//! Hardware view (priced in `cost`): the bump fetch's walk feeds G blend accumulators instead of
//! one (the texels are read once); the surface, environment footprint and environment fetch
//! units are time-multiplexed over the G groups (no extra lanes; the cycle model charges the
//! extra passes and every extra environment probe through the cache); the average is one
//! multiply-add lane and a division by the probe count (a constant table, as the fetches').

use super::aniso::AnisoOut;
use super::bump::{BumpMap, MapFetchCtx};
use super::fetch::{clamp_selection, footprint_probe_texels_f64};
use super::interp::FragmentUv;
use super::roughness::{blend_f64, Cov, RoughTexel, RoughnessConfig};
use super::sampler::Work;
use super::words::Fields;
use super::{max_diff, Checks, Evaluated, FetchIn, Fx, Io, Num, Scratch, Stage};
use crate::cost::{bits, Datapath, Op};
use crate::fixed::{div_round, Format};
use crate::signals::{Saturations, Signal};

/// The most environment lookups of a mixture (`env_mixture_lookups`).
pub const MAX_LOOKUPS: usize = 16;

/// The groups of a footprint of `probes` probes: G = min(lookups, N).
#[inline]
pub fn groups(probes: u32, lookups: u32) -> u32 {
    lookups.min(probes.max(1)).max(1)
}

/// The group of probe `i` of `n` among `g` groups.
#[inline]
pub fn group_of(i: u32, n: u32, g: u32) -> usize {
    (i as u64 * g as u64 / n.max(1) as u64) as usize
}

/// The probe count of group `j` of `g` over `n` probes (0 for j ≥ g).
#[inline]
pub fn group_probes(j: u32, n: u32, g: u32) -> u32 {
    if j >= g {
        return 0;
    }
    let n = n.max(1) as u64;
    let (g64, j64) = (g as u64, j as u64);
    // Probe i is in group j when j·n ≤ i·g < (j + 1)·n.
    let first = (j64 * n).div_ceil(g64);
    let end = ((j64 + 1) * n).div_ceil(g64);
    (end - first) as u32
}

/// The bump fetch's probe groups: one law-of-total-covariance blend per group. Slots beyond the
/// footprint's groups repeat slot (j mod G) (only a neighbour's quad difference may read them;
/// they are never looked up).
#[derive(Clone, Copy, Debug)]
pub struct BumpGroups {
    pub lookups: u32,
    /// The bump maps' widths (every map of a model has the same).
    pub cfg: RoughnessConfig,
}

impl BumpGroups {
    fn fill<T: Copy>(out: &mut [T; MAX_LOOKUPS], g: usize) {
        for j in g..MAX_LOOKUPS {
            out[j] = out[j % g];
        }
    }

    /// The float groups over the float pyramid (`fixed_map`: the fixed pyramid's texels,
    /// dequantized, for the shadow).
    #[allow(clippy::too_many_arguments)]
    fn groups_f64(
        &self,
        map: &BumpMap,
        ctx: MapFetchCtx<'_>,
        f: &FragmentUv<f64>,
        sel: &AnisoOut<f64>,
        fixed_map: bool,
        items: &mut Vec<(f64, RoughTexel<f64>)>,
    ) -> [RoughTexel<f64>; MAX_LOOKUPS] {
        let sel = clamp_selection(sel, map.level_count());
        let n = sel.probes.max(1);
        let g = groups(n, self.lookups);
        let mut out = [RoughTexel::default(); MAX_LOOKUPS];
        let mut group = 0usize;
        items.clear();
        let mut flush = |items: &mut Vec<(f64, RoughTexel<f64>)>, group: usize| {
            let mut t = blend_f64(items);
            if map.mode == super::bump::RoughnessMode::Off {
                t.k = Cov::default();
            }
            out[group] = t;
            items.clear();
        };
        footprint_probe_texels_f64(
            ctx.probe.kind,
            map,
            ctx.wrap,
            f.u,
            f.v,
            &sel,
            |_| (1.0, n as f64),
            |i, l, x, y, w| {
                let gi = group_of(i, n, g);
                if gi != group {
                    flush(items, group);
                    group = gi;
                }
                items.push((w, map.texel_f64(fixed_map, l, x, y)));
            },
        );
        flush(items, group);
        Self::fill(&mut out, g as usize);
        out
    }
}

impl Stage for BumpGroups {
    const NAME: &'static str = "bump";
    const UNIT: &'static str = "bump-groups";
    type Ctx<'a> = (&'a BumpMap, MapFetchCtx<'a>);
    type In = FetchIn;
    type Out = [RoughTexel<Num>; MAX_LOOKUPS];

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        super::sampler::fetch_in_fields(x, f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        for (j, t) in y.iter_mut().enumerate() {
            t.fields(&format!("group{j}."), f);
        }
    }

    /// One walk of the footprint (its reads are the bump fetch's, reported there; this walk's
    /// probe-position saturations are the fetch's too and not counted again), the texels of
    /// each group blended with one rounding per value.
    fn fixed<W: Work>(
        &self,
        (map, ctx): Self::Ctx<'_>,
        (f, sel): &(FragmentUv<i64>, AnisoOut<i64>),
        io: &mut Io<'_, W>,
    ) -> [RoughTexel<i64>; MAX_LOOKUPS] {
        let sel = clamp_selection(sel, map.level_count());
        let n = sel.probes.max(1);
        let g = groups(n, self.lookups);
        let items = &mut io.scratch.rough_fixed;
        items.clear();
        let mut ends = [0usize; MAX_LOOKUPS];
        let mut walk_sat = Saturations::default();
        ctx.probe.footprint_texels(
            map,
            ctx.wrap,
            f.u,
            f.v,
            &sel,
            &mut walk_sat,
            &mut super::sampler::NoReads,
            |st| {
                let gi = group_of(st.probe, n, g);
                let level = map.fixed_level(st.level);
                st.for_each_texel(|x, y, w| {
                    items.push((w, level.texels[(y * level.width + x) as usize]))
                });
                ends[gi] = items.len();
            },
        );
        let mut out = [RoughTexel::default(); MAX_LOOKUPS];
        let mut start = 0;
        for j in 0..g as usize {
            let end = ends[j].max(start);
            let mut t = map
                .cfg
                .blend_fixed(&items[start..end], io.sat.slot(Signal::BumpBlend));
            if map.mode == super::bump::RoughnessMode::Off {
                t.k = Cov::default();
            }
            out[j] = t;
            start = end;
        }
        Self::fill(&mut out, g as usize);
        out
    }

    fn float(
        &self,
        (map, ctx): Self::Ctx<'_>,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        scratch: &mut Scratch,
    ) -> [RoughTexel<f64>; MAX_LOOKUPS] {
        self.groups_f64(map, ctx, f, sel, false, &mut scratch.rough_float)
    }

    fn shadow(
        &self,
        (map, ctx): Self::Ctx<'_>,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        scratch: &mut Scratch,
    ) -> [RoughTexel<f64>; MAX_LOOKUPS] {
        self.groups_f64(map, ctx, f, sel, true, &mut scratch.rough_float)
    }

    fn dequantize(&self, y: &[RoughTexel<i64>; MAX_LOOKUPS]) -> [RoughTexel<f64>; MAX_LOOKUPS] {
        y.map(|t| self.cfg.texel_to_f64(&t))
    }

    /// Each group as the bump fetch's check, with the whole footprint's bound (its spread bounds
    /// every group's).
    fn check<C: Checks>(&self, (map, ctx): Self::Ctx<'_>, r: &Evaluated<'_, Self>, c: &mut C) {
        let cfg = &map.cfg;
        let n = r.fixed_in.1.probes.max(1);
        let g = groups(n, self.lookups) as usize;
        let (bound_f, bound_k) = map.fetch_bounds(ctx, r.shadow_in);
        for j in 0..g {
            let (fx, fl, sh) = (&r.fixed[j], &r.float[j], &r.shadow[j]);
            let dq = cfg.texel_to_f64(fx);
            for i in 0..2 {
                c.end_to_end(Signal::BumpF, &cfg.bump, fx.f[i], fl.f[i]);
            }
            let kf = [fx.k.k11, fx.k.k12, fx.k.k22];
            let kl = [fl.k.k11, fl.k.k12, fl.k.k22];
            for i in 0..3 {
                c.end_to_end(Signal::BumpK, &cfg.cov, kf[i], kl[i]);
            }
            c.local(Signal::BumpF, max_diff(&dq.f, &sh.f), bound_f, false);
            let kd = [dq.k.k11, dq.k.k12, dq.k.k22];
            let ks = [sh.k.k11, sh.k.k12, sh.k.k22];
            c.local(Signal::BumpK, max_diff(&kd, &ks), bound_k, false);
        }
    }
}

/// The mixture's average: Σ m_g·E_g / N over the footprint's groups (ctx: the bump
/// footprint's probe count N), one rounding into the environment texel format.
#[derive(Clone, Copy, Debug)]
pub struct EnvMixture {
    pub lookups: u32,
    pub texel: Format,
}

impl EnvMixture {
    /// The per-slot weights m_g of a footprint of `probes` probes.
    pub fn weights(&self, probes: u32) -> [u32; MAX_LOOKUPS] {
        let n = probes.max(1);
        let g = groups(n, self.lookups);
        std::array::from_fn(|j| group_probes(j as u32, n, g))
    }

    pub fn average_f64(&self, probes: u32, e: &[[f64; 3]; MAX_LOOKUPS]) -> [f64; 3] {
        let w = self.weights(probes);
        let n = probes.max(1) as f64;
        let mut acc = [0.0; 3];
        for (j, x) in e.iter().enumerate() {
            for ch in 0..3 {
                acc[ch] += w[j] as f64 * x[ch];
            }
        }
        acc.map(|s| s / n)
    }
}

impl Stage for EnvMixture {
    const NAME: &'static str = "env";
    const UNIT: &'static str = "env-mixture";
    type Ctx<'a> = u32;
    type In = [[Num; 3]; MAX_LOOKUPS];
    type Out = [Num; 3];

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        for (j, e) in x.iter_mut().enumerate() {
            f.nums(format_args!("env{j}"), "effects.env_texel", e);
        }
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        f.nums(format_args!("color"), "effects.env_texel", y);
    }

    fn fixed<W: Work>(
        &self,
        probes: u32,
        e: &[[i64; 3]; MAX_LOOKUPS],
        io: &mut Io<'_, W>,
    ) -> [i64; 3] {
        let w = self.weights(probes);
        let mut acc = [0i128; 3];
        for (j, x) in e.iter().enumerate() {
            for ch in 0..3 {
                acc[ch] += w[j] as i128 * x[ch] as i128;
            }
        }
        let n = probes.max(1) as i128;
        acc.map(|s| {
            self.texel.fit(
                div_round(s, n, self.texel.rounding),
                io.sat.slot(Signal::EnvTexel),
            )
        })
    }

    fn float(&self, probes: u32, e: &[[f64; 3]; MAX_LOOKUPS], _: &mut Scratch) -> [f64; 3] {
        self.average_f64(probes, e)
    }

    fn dequantize(&self, y: &[i64; 3]) -> [f64; 3] {
        y.map(|x| self.texel.to_f64(x))
    }

    /// One rounding of an exact weighted mean of the fetched (checked) lookups.
    fn check<C: Checks>(&self, _: u32, r: &Evaluated<'_, Self>, c: &mut C) {
        for ch in 0..3 {
            c.end_to_end(Signal::EnvColor, &self.texel, r.fixed[ch], r.float[ch]);
        }
        c.local(
            Signal::EnvColor,
            max_diff(r.dequantized, r.shadow),
            self.texel.rounding_error() + 1e-12,
            false,
        );
    }
}

impl BumpGroups {
    /// What the mixture adds to the bump fetch (`cost`): the texel lanes' products are shared,
    /// each group after the first has its own bank of blend sums (Σw, Σw·f, Σw·(K + f·fᵀ)) and
    /// holds its blended texel; the blends' finalisation (the division by the group's Σw, which
    /// is m_g probes' total and so no shift in general, f̄·f̄ᵀ and M − f̄·f̄ᵀ) is one unit
    /// time-multiplexed over the groups, priced once.
    pub fn datapath(e: &crate::config::EffectsConfig, weight_bits: u32, dp: &mut Datapath) {
        let lookups = e.env_mixture_lookups as u64;
        let (f, k) = (bits(&e.roughness.bump), bits(&e.roughness.cov));
        let w = 3 * weight_bits;
        let rough = e.roughness_mode != super::bump::RoughnessMode::Off;
        dp.within("mixture group sums", lookups - 1, |dp| {
            dp.adder("Σw", w + 8, 1).adder("Σw·f", w + f + 8, 2);
            if rough {
                dp.adder("Σw·(K + f·fᵀ)", w + k.max(2 * f) + 9, 3);
            }
            dp.reg(
                "group sums",
                ((w + 8) + 2 * (w + f + 8) + if rough { 3 * (w + k.max(2 * f) + 9) } else { 0 })
                    as u64,
            );
        });
        // The bump fetch's own finalisation, one unit over the groups.
        let divide = Op::Recurrence {
            digits: k.max(f),
            bits: w + 9,
        };
        dp.within("mixture group blend", 1, |dp| {
            super::bump::BumpMap::blend_finish_datapath(
                e,
                divide,
                "_g",
                ("group texels", lookups),
                dp,
            );
        });
    }
}

impl EnvMixture {
    /// The average (`cost`): the G lookups' radiances held, m_g·E_g and their sum per channel,
    /// and the division by the probe count N (a small divider, as the `ext` fetch's) rounded
    /// to the texel format. The surface, footprint and environment fetch units are
    /// time-multiplexed over the groups: no extra lanes (their passes are the cycle model's).
    pub fn datapath(e: &crate::config::EffectsConfig, dp: &mut Datapath) {
        let lookups = e.env_mixture_lookups;
        let tx = bits(&e.env_texel);
        let m = usize::BITS - MAX_LOOKUPS.leading_zeros();
        dp.within("mixture average", 1, |dp| {
            dp.reg("group radiances", (lookups as u64) * 3 * tx as u64)
                .mul("m_g·E_g", tx, m, 3)
                .adder("Σ m_g·E_g", tx + m + 4, 3)
                .add(
                    "/ N",
                    Op::Recurrence {
                        digits: tx,
                        bits: tx + m + 4,
                    },
                    3,
                )
                .round("mixed radiance", &e.env_texel, 3);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_partition_the_probes() {
        for n in 1..=64u32 {
            for lookups in [1u32, 2, 4, 8, 16] {
                let g = groups(n, lookups);
                let total: u32 = (0..MAX_LOOKUPS as u32).map(|j| group_probes(j, n, g)).sum();
                assert_eq!(total, n, "n {n} lookups {lookups}");
                for j in 0..g {
                    let m = group_probes(j, n, g);
                    assert!(m >= 1, "n {n} g {g} j {j}");
                    let count = (0..n).filter(|&i| group_of(i, n, g) == j as usize).count();
                    assert_eq!(count as u32, m);
                }
            }
        }
    }

    #[test]
    fn a_constant_environment_stays_exactly_constant() {
        let texel = Format::new(10, 10, false);
        for lookups in [1u32, 2, 4, 8, 16] {
            let mix = EnvMixture { lookups, texel };
            for n in 1..=16u32 {
                for c in [0i64, 1, 777, 12 << 10, (1 << 20) - 1] {
                    let mut sat = Saturations::default();
                    let mut scratch = Scratch::default();
                    let mut io = Io {
                        sat: &mut sat,
                        work: &mut super::super::sampler::NoReads,
                        scratch: &mut scratch,
                    };
                    // Slots beyond the groups hold garbage: they weigh nothing.
                    let mut e = [[c; 3]; MAX_LOOKUPS];
                    for (j, x) in e.iter_mut().enumerate() {
                        if j as u32 >= groups(n, lookups) {
                            *x = [12345; 3];
                        }
                    }
                    assert_eq!(mix.fixed(n, &e, &mut io), [c; 3], "n {n} lookups {lookups}");
                    let ef = e.map(|x| x.map(|v| texel.to_f64(v)));
                    let fl = mix.average_f64(n, &ef);
                    assert_eq!(fl, [texel.to_f64(c); 3]);
                    assert_eq!(sat, Saturations::default());
                }
            }
        }
    }
}
