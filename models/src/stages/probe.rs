//! The footprint-assembly probe loop: N trilinear probes through the same sampler along the
//! major axis, accumulated at the accumulator's width and averaged with equal weights.
//!
//! Probe i sits at centre + half_step·k_i ([`probe_multiplier`]); its position is rounded to the
//! uv format. The sum is kept in `filter.accum`; the average divides by N once, rounding with the
//! colour format's mode (a shift when N is a power of two, as footprint assembly chooses it).
//! With N = 1 the loop is exactly the trilinear sampler.

use super::aniso::{probe_multiplier, AnisoOut};
use super::filter::{Filter, FilterUnits};
use super::interp::align_add;
use super::interp::FragmentUv;
use super::lod::LodOut;
use super::lod::TexDims;
use super::sampler::{check_color, TexelSource};
use super::sampler::{float_sample, SamplerUnit, Work, Wrap};
use super::words::Fields;
use super::Fx;
use super::{Checks, Eval, Evaluated, FetchIn, Io, Num, Scratch, Stage};
use crate::config::{FilterKind, ModelConfig};
use crate::fixed::{div_round, div_round_i64, rounding_error_ulps, Format, LaneRounder, Packed};
use crate::fixed::{Quantizer, Rounder};
use crate::signals::{Saturations, Signal};
use crate::texture::Texture;

/// The built probe-loop unit.
#[derive(Clone, Debug)]
pub struct ProbeUnit {
    pub sampler: SamplerUnit,
    pub kind: FilterKind,
    pub(crate) uv: Format,
    step: Format,
    pub accum: Format,
    /// centre + half_step·k at max(uv, step) fraction bits into the uv format.
    position_q: Quantizer,
    /// A probe's colour into the accumulator.
    accum_q: Quantizer,
    /// Up to this many probes the accumulator provably holds the sum (every colour lies in
    /// 0..=color.max and enters by an exact shift): plain adds, nothing to count. 0 when the
    /// accumulator has fewer fraction bits than the colour.
    accum_exact_probes: u32,
    /// The accumulator's fraction bits beyond the colour's.
    accum_shift: u32,
    /// With the unchecked sum, the average of 2^k probes: a rounded shift by k + `accum_shift`
    /// (entry k), whose result (a mean of colours) is a colour.
    average_shifts: Vec<Rounder>,
    /// The unchecked sum and its average in 32-bit lanes, where the sampler's level lerp has
    /// them.
    packed: Option<PackedProbes>,
    /// Bits kept of each weight factor of an effect map's fetch (`effects.fetch_weight_bits`).
    pub(crate) weight_bits: u32,
}

impl ProbeUnit {
    pub fn new(cfg: &ModelConfig) -> Self {
        let accum_shift = cfg
            .filter
            .accum
            .frac_bits
            .saturating_sub(cfg.sampler.color.frac_bits);
        let sampler = SamplerUnit::new(&cfg.sampler, cfg.interp.uv, cfg.lod.lambda.frac_bits);
        ProbeUnit {
            packed: PackedProbes::new(&sampler, accum_shift),
            sampler,
            kind: cfg.filter.kind,
            uv: cfg.interp.uv,
            step: cfg.filter.probe_step,
            accum: cfg.filter.accum,
            position_q: Quantizer::new(
                cfg.interp.uv.frac_bits.max(cfg.filter.probe_step.frac_bits),
                cfg.interp.uv,
            ),
            accum_q: Quantizer::new(cfg.sampler.color.frac_bits, cfg.filter.accum),
            accum_exact_probes: accum_exact_probes(&cfg.sampler.color, &cfg.filter.accum),
            accum_shift,
            average_shifts: (0..=MAX_AVERAGE_LOG2)
                .map(|k| k + accum_shift)
                .take_while(|&shift| shift < 63)
                .map(|shift| Rounder::new(shift, cfg.sampler.color.rounding))
                .collect(),
            weight_bits: cfg
                .effects
                .fetch_weight_bits
                .clamp(1, super::fetch::MAX_WEIGHT_BITS),
        }
    }

    /// Position of probe i (uv format).
    #[inline]
    pub(crate) fn position(
        &self,
        centre: i64,
        half_step: i64,
        k: i64,
        sat: &mut Saturations,
    ) -> i64 {
        // The exact sum in i64 while it fits (the aligned operands and the sum), else
        // `align_add` in i128: the same integer either way.
        let (fu, fs) = (self.uv.frac_bits, self.step.frac_bits);
        let offset = half_step.checked_mul(k);
        let exact = offset.and_then(|o| {
            if fu <= fs {
                shl_exact(centre, fs - fu)?.checked_add(o)
            } else {
                centre.checked_add(shl_exact(o, fu - fs)?)
            }
        });
        if let Some(sum) = exact {
            return self.position_q.apply(sum, sat.slot(Signal::ProbeUv));
        }
        let (sum, frac) = align_add(
            centre as i128,
            self.uv.frac_bits,
            half_step as i128 * k as i128,
            self.step.frac_bits,
        );
        self.uv.requantize(sum, frac, sat.slot(Signal::ProbeUv))
    }

    /// The positions of a footprint's probes along one coordinate. Probe i's exact sum is
    /// C + H·k_i with k_i = 2i + 1 − N for both filters ([`probe_multiplier`]), C and H the
    /// centre and the half step at max(uv, step) fraction bits: one multiply-add per probe once
    /// both end probes' sums fit an i64 (then every sum between them does, and `position`
    /// would quantize the same integers), else each probe through [`Self::position`].
    #[inline]
    pub(crate) fn probe_line(&self, centre: i64, half_step: i64, n: u32) -> ProbeLine {
        let (fu, fs) = (self.uv.frac_bits, self.step.frac_bits);
        let aligned = if fu <= fs {
            shl_exact(centre, fs - fu).map(|c| (c, half_step))
        } else {
            shl_exact(half_step, fu - fs).map(|h| (centre, h))
        };
        let k0 = 1 - n as i64;
        let stepped = aligned.and_then(|(c, h)| {
            let first = c.checked_add(h.checked_mul(k0)?)?;
            let last = c.checked_add(h.checked_mul(-k0)?)?;
            // |i·2H| ≤ |last − first| for every probe i.
            last.checked_sub(first)?;
            Some((
                first,
                h.checked_mul(2)?,
                self.position_q.keeps(first) && self.position_q.keeps(last),
            ))
        });
        ProbeLine {
            centre,
            half_step,
            n,
            stepped: stepped.map(|(first, step, _)| (first, step)),
            exact: stepped.is_some_and(|(_, _, exact)| exact),
        }
    }

    /// Probe i's coordinate on `line` (uv format), as [`Self::position`] gives it.
    #[inline(always)]
    pub(crate) fn probe_at(&self, line: &ProbeLine, i: u32, sat: &mut Saturations) -> i64 {
        match line.stepped {
            Some((first, step)) if line.exact => first + i as i64 * step,
            Some((first, step)) => self
                .position_q
                .apply(first + i as i64 * step, sat.slot(Signal::ProbeUv)),
            None => self.position(
                line.centre,
                line.half_step,
                probe_multiplier(self.kind, line.n, i),
                sat,
            ),
        }
    }

    /// The fixed-point kernel: the filtered colour in the sampler's colour format.
    #[allow(clippy::too_many_arguments)]
    pub fn run_fixed(
        &self,
        tex: &Texture,
        wrap: Wrap,
        u: i64,
        v: i64,
        a: &AnisoOut<i64>,
        sat: &mut Saturations,
        work: &mut impl Work,
    ) -> [i64; 4] {
        let n = a.probes;
        if n <= 1 {
            return self.sampler.run_fixed(tex, wrap, u, v, &a.lod, sat, work);
        }
        let color = &self.sampler.cfg.color;
        let (lo, hi) = (self.accum.min_raw(), self.accum.max_raw());
        let mut acc = [0i64; 4];
        let (line_u, line_v) = (
            self.probe_line(u, a.half_step[0], n),
            self.probe_line(v, a.half_step[1], n),
        );
        let exact = n <= self.accum_exact_probes;
        if exact {
            if let Some(p) = &self.packed {
                // The exact path's integers in lanes: the sums below 2^32, then the average's
                // rounded shift per lane.
                if let Some(average) = p.average.get(n.trailing_zeros() as usize) {
                    if n.is_power_of_two() && n <= p.max_probes {
                        let mut acc = Packed::default();
                        for i in 0..n {
                            let ui = self.probe_at(&line_u, i, sat);
                            let vi = self.probe_at(&line_v, i, sat);
                            let c = self
                                .sampler
                                .run_packed(tex, wrap, ui, vi, &a.lod, sat, work, &p.level);
                            acc = acc.add_shifted(c, self.accum_shift);
                        }
                        return average.shift(acc).channels();
                    }
                }
            }
        }
        for i in 0..n {
            let ui = self.probe_at(&line_u, i, sat);
            let vi = self.probe_at(&line_v, i, sat);
            let c = self.sampler.run_fixed(tex, wrap, ui, vi, &a.lod, sat, work);
            if exact {
                // The checked path's integers, with no check that could fire.
                for ch in 0..4 {
                    acc[ch] += c[ch] << self.accum_shift;
                }
                continue;
            }
            let slot = sat.slot(Signal::ProbeAccum);
            for ch in 0..4 {
                let x = self.accum_q.apply(c[ch], slot);
                // Both terms are accumulator values (below 2^62): the sum cannot overflow.
                let s = acc[ch] + x;
                acc[ch] = if s >= lo && s <= hi {
                    s
                } else {
                    self.accum.fit(s as i128, slot)
                };
            }
        }
        // Average: acc·2^(C−A)/N, rounded once. After the unchecked sum, for N = 2^k, a rounded
        // shift (what `div_round` does for a power of two) with nothing to clamp.
        if exact && n.is_power_of_two() {
            if let Some(r) = self.average_shifts.get(n.trailing_zeros() as usize) {
                return acc.map(|s| r.apply(s));
            }
        }
        // Else a 64-bit division while the numerator fits.
        let (cf, af) = (color.frac_bits, self.accum.frac_bits);
        let (num_shift, den_shift) = (cf.saturating_sub(af), af.saturating_sub(cf));
        let den = (n as i128) << den_shift;
        let slot = sat.slot(Signal::SamplerColor);
        acc.map(|s| {
            let q = match (shl_exact(s, num_shift), i64::try_from(den)) {
                (Some(num), Ok(den)) => div_round_i64(num, den, color.rounding) as i128,
                _ => div_round((s as i128) << num_shift, den, color.rounding),
            };
            color.fit(q, slot)
        })
    }

    /// Bound on |fixed − float| given the same centre, half step, N and LOD: the worst probe's
    /// sampler bound with its position rounding, plus the accumulator's and the average's
    /// roundings.
    pub fn local_bound(&self, tex: &Texture, wrap: Wrap, u: f64, v: f64, a: &AnisoOut<f64>) -> f64 {
        if a.probes <= 1 {
            return self.sampler.local_bound(tex, wrap, u, v, &a.lod);
        }
        let e = |f: &Format| rounding_error_ulps(f.rounding) * f.ulp();
        let e_pos = e(&self.uv) + (u.abs() + v.abs() + 1.0) * super::F64_SLACK;
        let worst = (0..a.probes)
            .map(|i| {
                let k = probe_multiplier(self.kind, a.probes, i) as f64;
                self.sampler.local_bound_moved(
                    tex,
                    wrap,
                    u + a.half_step[0] * k,
                    v + a.half_step[1] * k,
                    &a.lod,
                    e_pos,
                )
            })
            .fold(0.0, f64::max);
        worst + e(&self.accum) + e(&self.sampler.cfg.color)
    }
}

/// The probe loop's colours in 32-bit lanes ([`Packed`]).
#[derive(Clone, Debug)]
struct PackedProbes {
    /// The sampler's level lerp.
    level: LaneRounder,
    /// The average of 2^k probes: a rounded shift by k + the accumulator's extra fraction bits.
    average: Vec<LaneRounder>,
    /// The most probes whose sum keeps every lane below 2^32.
    max_probes: u32,
}

impl PackedProbes {
    fn new(sampler: &SamplerUnit, accum_shift: u32) -> Option<Self> {
        let color = &sampler.cfg.color;
        let one = (color.max_raw() as u64).checked_shl(accum_shift)?;
        if one == 0 || one.leading_zeros() < 32 {
            return None;
        }
        Some(PackedProbes {
            level: *sampler.level_lanes()?,
            average: (0..=MAX_AVERAGE_LOG2)
                .map_while(|k| LaneRounder::new(k + accum_shift, color.rounding))
                .collect(),
            max_probes: (u32::MAX as u64 / one) as u32,
        })
    }
}

/// The probes of one coordinate of a footprint ([`ProbeUnit::probe_line`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct ProbeLine {
    centre: i64,
    half_step: i64,
    n: u32,
    /// The first probe's exact sum and the step between probes, when every sum fits an i64.
    stepped: Option<(i64, i64)>,
    /// The position quantizer keeps the first and the last probe's sums (`Quantizer::keeps`),
    /// so it keeps every probe's: the positions are the sums, with nothing to round or count.
    exact: bool,
}

/// The largest probe count's log2 the unchecked average has a rounded shift for.
const MAX_AVERAGE_LOG2: u32 = 16;

/// How many colours (each in 0..=color.max) the accumulator sums without leaving its range,
/// when a colour enters it by an exact left shift; 0 otherwise.
fn accum_exact_probes(color: &Format, accum: &Format) -> u32 {
    let Some(shift) = accum.frac_bits.checked_sub(color.frac_bits) else {
        return 0;
    };
    let one = (color.max_raw() as i128) << shift.min(64);
    if color.min_raw() < 0 || accum.min_raw() > 0 || one <= 0 || shift >= 63 {
        return 0;
    }
    (accum.max_raw() as i128 / one).min(u32::MAX as i128) as u32
}

/// x·2^s when it fits an i64 exactly.
#[inline]
fn shl_exact(x: i64, s: u32) -> Option<i64> {
    let y = x.checked_shl(s)?;
    (y >> s == x).then_some(y)
}

/// The float reference probe loop.
pub fn float_probes(
    kind: FilterKind,
    tex: &Texture,
    wrap: Wrap,
    u: f64,
    v: f64,
    a: &AnisoOut<f64>,
) -> [f64; 4] {
    let n = a.probes.max(1);
    let mut acc = [0.0; 4];
    for i in 0..n {
        let k = probe_multiplier(kind, n, i) as f64;
        let lod = LodOut { ..a.lod };
        let c = float_sample(
            tex,
            wrap,
            u + a.half_step[0] * k,
            v + a.half_step[1] * k,
            &lod,
        );
        for ch in 0..4 {
            acc[ch] += c[ch];
        }
    }
    acc.map(|s| s / n as f64)
}

/// The probe loop: N trilinear probes along the major axis, averaged.
impl Stage for ProbeUnit {
    const NAME: &'static str = "sampler";
    type Ctx<'a> = TexelSource<'a>;
    type In = FetchIn;
    type Out = [Num; 4];
    const UNIT: &'static str = "probe";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        super::sampler::fetch_in_fields(x, f);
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
        self.run_fixed(src.tex, src.wrap, f.u, f.v, sel, io.sat, io.work)
    }

    fn float(
        &self,
        src: TexelSource<'_>,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        _: &mut Scratch,
    ) -> [f64; 4] {
        float_probes(self.kind, src.tex, src.wrap, f.u, f.v, sel)
    }

    fn dequantize(&self, c: &[i64; 4]) -> [f64; 4] {
        self.sampler.to_f64(c)
    }

    fn check<C: Checks>(&self, src: TexelSource<'_>, r: &Evaluated<'_, Self>, c: &mut C) {
        let (f, sel) = r.shadow_in;
        let bound = self.local_bound(src.tex, src.wrap, f.u, f.v, sel);
        check_color(&self.sampler.cfg.color, bound, r, c);
    }
}

/// Footprint assembly or EXT (the selection unit's rule): the anisotropic selection, then the
/// probe loop.
pub struct Anisotropic;

impl Filter for Anisotropic {
    const NAME: &'static str = "anisotropic";

    #[inline]
    fn select<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
        quiet: bool,
    ) -> E::V<AnisoOut<Num>> {
        if quiet {
            e.run_quiet(&u.aniso, dims, frag)
        } else {
            e.run(&u.aniso, dims, frag)
        }
    }

    #[inline]
    fn sample<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        x: &E::V<FetchIn>,
    ) -> E::V<[Num; 4]> {
        e.sample(&u.probe, src, x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;
    use crate::fixed::{grid_of_f64, Rounding};
    use crate::stages::aniso::AnisoUnit;
    use crate::stages::interp::FragmentUv;
    use crate::stages::lod::TexDims;
    use crate::stages::sampler::SampleWork;

    fn setup(kind: FilterKind, name: &str) -> (AnisoUnit, ProbeUnit, ModelConfig) {
        let mut cfg = preset(name).unwrap();
        cfg.filter.kind = kind;
        (AnisoUnit::new(&cfg).unwrap(), ProbeUnit::new(&cfg), cfg)
    }

    /// A 64×64 texture's dimensions.
    const DIMS_64: TexDims = TexDims {
        width: 64,
        height: 64,
        levels: 7,
    };

    /// A fragment on a 64×64 texture whose footprint is `ratio` texels long along u and one
    /// along v.
    fn stretched_fragment(cfg: &ModelConfig, ratio: f64) -> FragmentUv<i64> {
        let g = |x: f64| grid_of_f64(&cfg.interp.deriv, x).unwrap() as i64;
        FragmentUv {
            u: 1 << 30,
            v: 3 << 28,
            dudx: g(ratio / 64.0),
            dvdx: 0,
            dudy: 0,
            dvdy: g(1.0 / 64.0),
        }
    }

    fn stripes(w: u32, h: u32) -> Texture {
        Texture::from_rgba8(
            w,
            h,
            (0..w * h)
                .map(|i| {
                    if (i % w).is_multiple_of(2) {
                        [0, 0, 0, 255]
                    } else {
                        [255, 255, 255, 255]
                    }
                })
                .collect(),
        )
        .unwrap()
    }

    /// Stepped probe positions are `position`'s, for both filters, every probe count, uv and
    /// step formats on either side of each other, and centres and steps up to the i64 limits
    /// (where the stepping gives way to `position`).
    #[test]
    fn stepped_probe_positions_equal_position() {
        use proptest::prelude::*;
        // Lines whose positions are their exact sums (`ProbeLine::exact`), and lines that are
        // not though the quantizer does not round (an end out of the uv range).
        let (exact, kept_not) = (std::cell::Cell::new(0), std::cell::Cell::new(0));
        for (seed, kind) in [(71, FilterKind::Footprint), (72, FilterKind::Ext)] {
            let mut runner = crate::test_support::seeded_runner(seed, 3000);
            let cases = (
                (0u32..40, 0u32..40, 1u32..30),
                prop_oneof![any::<i64>(), (-1i64 << 40..1i64 << 40)],
                prop_oneof![any::<i64>(), (-1i64 << 30..1i64 << 30)],
                1u32..=32,
            );
            runner
                .run(&cases, |((fu, fs, iu), centre, half_step, n)| {
                    let mut cfg = preset("d3d11").unwrap();
                    cfg.filter.kind = kind;
                    // A valid uv format: at most 62 magnitude bits.
                    cfg.interp.uv = Format::new(iu.min(62 - fu), fu, true);
                    prop_assert!(cfg.interp.uv.validate().is_ok());
                    cfg.filter.probe_step = Format::new(4, fs, true);
                    let p = ProbeUnit::new(&cfg);
                    let line = p.probe_line(centre, half_step, n);
                    exact.set(exact.get() + line.exact as u32);
                    let rounds = fs > fu;
                    kept_not.set(kept_not.get() + (!rounds && !line.exact) as u32);
                    for i in 0..n {
                        prop_assert_eq!(probe_multiplier(kind, n, i), 2 * i as i64 + 1 - n as i64);
                        let (mut a, mut b) = (Saturations::default(), Saturations::default());
                        let k = probe_multiplier(kind, n, i);
                        prop_assert_eq!(
                            p.probe_at(&line, i, &mut a),
                            p.position(centre, half_step, k, &mut b)
                        );
                        prop_assert_eq!(a.total(), b.total());
                    }
                    Ok(())
                })
                .unwrap();
        }
        assert!(
            exact.get() > 200 && kept_not.get() > 300,
            "{} exact lines, {} not",
            exact.get(),
            kept_not.get()
        );
    }

    /// The unchecked sum (taken while the accumulator provably holds it) gives the checked
    /// path's colours and counts, at accumulators from too narrow for two probes to wide,
    /// with white texels (the largest sums).
    #[test]
    fn unchecked_accumulation_equals_the_checked_one() {
        let tex = stripes(64, 64);
        let white = Texture::from_rgba8(64, 64, vec![[255; 4]; 4096]).unwrap();
        let dims = DIMS_64;
        let mut fast_paths = 0;
        for (int_bits, frac_bits) in [(8, 8), (9, 8), (10, 8), (12, 8), (12, 10), (20, 8), (9, 6)] {
            let (a, _, mut cfg) = setup(FilterKind::Footprint, "d3d11");
            cfg.filter.accum = Format::new(int_bits, frac_bits, false);
            let p = ProbeUnit::new(&cfg);
            let mut checked = p.clone();
            checked.accum_exact_probes = 0;
            let exact = p.accum_exact_probes;
            assert_eq!(
                exact as i128,
                if frac_bits >= 8 {
                    // The colour format's largest value, 8.8: 2^16 − 1.
                    p.accum.max_raw() as i128 / (((1i128 << 16) - 1) << (frac_bits - 8))
                } else {
                    0
                },
                "accumulator {int_bits}.{frac_bits}"
            );
            for (tex, ratio) in [(&tex, 3.0), (&white, 7.0), (&white, 20.0), (&tex, 300.0)] {
                let f = stretched_fragment(&cfg, ratio);
                let mut sat = Saturations::default();
                let sel = a.run_fixed(&f, dims, &mut sat);
                fast_paths += (sel.probes > 1 && sel.probes <= exact) as u32;
                let run = |unit: &ProbeUnit| {
                    let mut sat = Saturations::default();
                    let c = unit.run_fixed(
                        tex,
                        Wrap::default(),
                        f.u,
                        f.v,
                        &sel,
                        &mut sat,
                        &mut SampleWork::default(),
                    );
                    (c, sat.total())
                };
                assert_eq!(
                    run(&p),
                    run(&checked),
                    "{int_bits}.{frac_bits} ratio {ratio}"
                );
            }
        }
        assert!(
            fast_paths > 4,
            "the unchecked sum was taken {fast_paths} times"
        );
    }

    /// The probe loop in 32-bit lanes gives the channel-by-channel loop's colours, counts and
    /// work: 8-bit, sRGB and half-float textures, every rounding, LOD fractions and
    /// accumulators up to the lanes' limits (where the lanes give way to the channel loop).
    #[test]
    fn packed_probe_loop_equals_the_channel_loop() {
        use crate::formats::ColorSpace;
        use crate::formats::TexelFormat;
        use crate::texture::noise_texture;
        let noise = noise_texture(64, 64, 99);
        let srgb = Texture::stored(
            64,
            64,
            noise.levels[0].texels.clone(),
            TexelFormat::Rgba8,
            ColorSpace::Srgb,
        )
        .unwrap();
        let half = Texture::stored_wide(
            64,
            64,
            noise.levels[0]
                .texels
                .iter()
                .map(|t| t.map(|c| c as f64 / 200.0))
                .collect(),
            TexelFormat::Rgba16f,
        )
        .unwrap();
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move |m: u64| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng % m
        };
        let (mut packed_runs, mut channel_runs) = (0, 0);
        for rounding in [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven] {
            let widths = [
                (8, (14, 16)),
                (4, (14, 16)),
                (12, (10, 8)),
                (8, (20, 20)),
                (8, (18, 22)),
            ];
            for (lod_frac, accum) in widths {
                let (_, _, mut cfg) = setup(FilterKind::Footprint, "d3d11");
                cfg.sampler.color = cfg.sampler.color.with_rounding(rounding);
                cfg.lod.lambda.frac_bits = lod_frac;
                cfg.filter.accum = Format::new(accum.0, accum.1, false);
                let a = AnisoUnit::new(&cfg).unwrap();
                let p = ProbeUnit::new(&cfg);
                let lanes = p.packed.as_ref().expect("d3d11's widths have lanes");
                let mut channels = p.clone();
                channels.packed = None;
                for tex in [&noise, &srgb, &half] {
                    for _ in 0..60 {
                        let ratio = 1.0 + next(40) as f64;
                        let g = |x: f64| grid_of_f64(&cfg.interp.deriv, x).unwrap() as i64;
                        let f = FragmentUv {
                            u: next(1 << 40) as i64,
                            v: next(1 << 40) as i64,
                            dudx: g(ratio / 64.0),
                            dvdx: g(next(5) as f64 / 64.0),
                            dudy: g(-(next(3) as f64) / 64.0),
                            dvdy: g((1 + next(4)) as f64 / 64.0),
                        };
                        let sel = a.run_fixed(&f, DIMS_64, &mut Saturations::default());
                        let n = sel.probes;
                        if n > 1 && n.is_power_of_two() && n <= lanes.max_probes {
                            packed_runs += 1;
                        } else if n > 1 {
                            // Beyond the lanes' limit: the channel loop.
                            channel_runs += 1;
                        }
                        let run = |unit: &ProbeUnit| {
                            let (mut sat, mut work) =
                                (Saturations::default(), SampleWork::default());
                            let c = unit.run_fixed(
                                tex,
                                Wrap::default(),
                                f.u,
                                f.v,
                                &sel,
                                &mut sat,
                                &mut work,
                            );
                            (c, sat.total(), work)
                        };
                        assert_eq!(
                            run(&p),
                            run(&channels),
                            "{rounding:?} lod {lod_frac} accum {accum:?} n {n}"
                        );
                    }
                }
            }
        }
        assert!(
            packed_runs > 300 && channel_runs > 50,
            "{packed_runs} packed, {channel_runs} not"
        );
    }

    #[test]
    fn constant_texture_stays_constant_through_every_probe_count() {
        let tex = Texture::from_rgba8(64, 64, vec![[9, 99, 199, 255]; 4096]).unwrap();
        let dims = DIMS_64;
        for kind in [FilterKind::Footprint, FilterKind::Ext] {
            for name in ["vulkan-core", "d3d11"] {
                let (a, p, cfg) = setup(kind, name);
                for ratio in [1.0, 3.0, 7.0, 20.0, 300.0] {
                    let f = stretched_fragment(&cfg, ratio);
                    let mut sat = Saturations::default();
                    let sel = a.run_fixed(&f, dims, &mut sat);
                    let mut work = SampleWork::default();
                    let c = p.run_fixed(&tex, Wrap::default(), f.u, f.v, &sel, &mut sat, &mut work);
                    let cf = cfg.sampler.color.frac_bits;
                    assert_eq!(
                        c,
                        [9i64, 99, 199, 255].map(|x| x << cf),
                        "{kind:?} {name} ratio {ratio}"
                    );
                    assert_eq!(work.probes, sel.probes as u64);
                }
            }
        }
    }

    #[test]
    fn probes_read_the_detail_one_probe_blurs() {
        // Stripes one texel wide along u, a footprint 8 texels long along u and 1 along v.
        // Trilinear reads level 3, where the stripes have averaged to grey; footprint-8 reads 8
        // probes on level 0, and a probe centred on a texel returns that texel's stripe.
        let tex = stripes(64, 64);
        let dims = DIMS_64;
        let (a, p, cfg) = setup(FilterKind::Footprint, "d3d11");
        let g = |x: f64| grid_of_f64(&cfg.interp.deriv, x).unwrap() as i64;
        let f = FragmentUv {
            u: grid_of_f64(&cfg.interp.uv, 16.0 / 64.0).unwrap() as i64,
            v: grid_of_f64(&cfg.interp.uv, 0.5 / 64.0).unwrap() as i64,
            dudx: g(8.0 / 64.0),
            dvdx: 0,
            dudy: 0,
            dvdy: g(1.0 / 64.0),
        };
        let mut sat = Saturations::default();
        let sel = a.run_fixed(&f, dims, &mut sat);
        assert_eq!((sel.probes, sel.lod.level, sel.lod.frac), (8, 0, 0));
        // Probes at u·W = 16 + (2i − 7)·0.5 = 12.5, 13.5, …: the centres of texels 12..=19.
        let mut work = SampleWork::default();
        let mut one = sel;
        for i in 0..8 {
            one.probes = 1;
            let k = probe_multiplier(FilterKind::Footprint, 8, i);
            let ui = p.position(f.u, sel.half_step[0], k, &mut sat);
            let c = p.sampler.run_fixed(
                &tex,
                Wrap::default(),
                ui,
                f.v,
                &one.lod,
                &mut sat,
                &mut work,
            );
            let want = if (12 + i) % 2 == 0 {
                0
            } else {
                255 << cfg.sampler.color.frac_bits
            };
            assert_eq!(c[0], want, "probe {i}");
        }
        let avg = p.run_fixed(&tex, Wrap::default(), f.u, f.v, &sel, &mut sat, &mut work);
        assert_eq!(
            avg[0],
            255 << (cfg.sampler.color.frac_bits - 1),
            "four black and four white probes average to 127.5"
        );
    }

    #[test]
    fn fixed_within_bound_of_float_on_noise() {
        let tex = crate::texture::noise_texture(32, 32, 12345);
        let dims = TexDims {
            width: 32,
            height: 32,
            levels: 6,
        };
        for kind in [FilterKind::Footprint, FilterKind::Ext] {
            for name in ["vulkan-core", "d3d11", "wide"] {
                let (a, p, cfg) = setup(kind, name);
                for i in 0..200 {
                    let t = i as f64;
                    let g = |x: f64| grid_of_f64(&cfg.interp.deriv, x).unwrap() as i64;
                    let gu = |x: f64| grid_of_f64(&cfg.interp.uv, x).unwrap() as i64;
                    let f = FragmentUv {
                        u: gu((t * 0.37) % 2.0),
                        v: gu((t * 0.61) % 1.0),
                        dudx: g((t % 13.0) / 32.0),
                        dvdx: g(((t * 7.0) % 5.0) / 32.0),
                        dudy: g(-0.3 / 32.0),
                        dvdy: g(0.9 / 32.0),
                    };
                    let mut sat = Saturations::default();
                    let sel = a.run_fixed(&f, dims, &mut sat);
                    let c = p.sampler.to_f64(&p.run_fixed(
                        &tex,
                        Wrap::default(),
                        f.u,
                        f.v,
                        &sel,
                        &mut sat,
                        &mut SampleWork::default(),
                    ));
                    let self_f = a.to_f64(&sel);
                    let (uf, vf) = (cfg.interp.uv.to_f64(f.u), cfg.interp.uv.to_f64(f.v));
                    let r = float_probes(kind, &tex, Wrap::default(), uf, vf, &self_f);
                    let b = p.local_bound(&tex, Wrap::default(), uf, vf, &self_f);
                    for ch in 0..4 {
                        assert!(
                            (c[ch] - r[ch]).abs() <= b,
                            "{kind:?} {name} #{i} N={}: {} vs {} bound {b}",
                            sel.probes,
                            c[ch],
                            r[ch]
                        );
                    }
                }
            }
        }
    }
}
