//! Anisotropic MIP-level selection: the probe count N, the LOD and the probe step along the
//! footprint's major axis, for footprint assembly (the paper's, after Texram) and the Vulkan/EXT
//! rule.
//!
//! The ratio is never divided out: N is the smallest allowed count with N·det ≥ Pmax² (minor =
//! parallelogram height det/Pmax) or N²·Pmin² ≥ Pmax² (minor = shorter axis), so parallel or zero
//! derivatives (det = 0) simply reach the probe cap (hard cases 2–4). λ = ½·log2(Pmax²) − log2 N,
//! then bias and clamps as for trilinear.

use super::interp::FragmentUv;
use super::lod::{float_finish, products_fit_i64, Lambda, LodOut, LodUnit, TexDims};
use super::sampler::Work;
use super::words::Fields;
use super::Fx;
use super::F64_SLACK;
use super::{Checks, Decision, Evaluated, Io, Num, Rom, Scratch, Stage};
use crate::config::{FilterKind, MinorAxis, ModelConfig};
use crate::error::KeyError;
use crate::fixed::{div_round, rounding_error_ulps, Format, Quantizer};
use crate::signals::{Saturations, Signal};

/// The selection's result: the level pair, the probe count and half the probe spacing.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct AnisoOut<T> {
    pub lod: LodOut<T>,
    pub probes: u32,
    /// Half the distance between neighbouring probes along the major axis, in normalised
    /// texture coordinates (probe_step format for the fixed model). Probe i sits at
    /// centre + half_step·k_i (see [`probe_multiplier`]).
    pub half_step: [T; 2],
}

/// Bits of a probe count in a test vector word (1..=64).
pub const PROBE_COUNT_BITS: u32 = 7;

impl AnisoOut<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        self.lod.fields(p, f);
        f.uint(
            format_args!("{p}probes"),
            PROBE_COUNT_BITS,
            &mut self.probes,
        );
        f.nums(
            format_args!("{p}half_step"),
            "filter.probe_step",
            &mut self.half_step,
        );
    }
}

/// The odd (footprint) or even (ext) multiple of the half step of probe i.
/// Footprint: (i + ½)/N − ½ of the major vector = (2i + 1 − N)·major/(2N).
/// Ext: i'/(N + 1) − ½ with i' = i + 1 = (2i' − N − 1)·major/(2(N + 1)).
#[inline]
pub fn probe_multiplier(kind: FilterKind, n: u32, i: u32) -> i64 {
    match kind {
        FilterKind::Ext => 2 * (i as i64 + 1) - (n as i64 + 1),
        // A single probe (trilinear, and the trilinear selection EWA's maps use) sits at the
        // centre under either rule.
        FilterKind::Footprint | FilterKind::Trilinear | FilterKind::Ewa => {
            2 * i as i64 + 1 - n as i64
        }
    }
}

/// The divisor of the major vector that gives the half step.
#[inline]
fn step_divisor(kind: FilterKind, n: u32) -> i128 {
    match kind {
        FilterKind::Ext => 2 * (n as i128 + 1),
        FilterKind::Footprint | FilterKind::Trilinear | FilterKind::Ewa => 2 * n as i128,
    }
}

/// The built anisotropic selection unit.
#[derive(Clone, Debug)]
pub struct AnisoUnit {
    pub lod: LodUnit,
    pub kind: FilterKind,
    pub minor: MinorAxis,
    pub max_probes: u32,
    pub step: Format,
    deriv_in: Format,
    /// The half step for a power-of-two divisor 2^j (footprint assembly's 2N), index j: the
    /// major vector requantized from deriv + j fraction bits into the step format, the same
    /// integers and counts as the rounded division (which shifts for a power of two).
    half_step_pow2: Vec<Quantizer>,
}

impl AnisoUnit {
    pub fn new(cfg: &ModelConfig) -> Result<Self, KeyError> {
        Ok(AnisoUnit {
            lod: LodUnit::new(&cfg.lod, cfg.interp.deriv)?,
            kind: cfg.filter.kind,
            minor: cfg.filter.minor(),
            max_probes: cfg.filter.max_probes,
            step: cfg.filter.probe_step,
            deriv_in: cfg.interp.deriv,
            half_step_pow2: (0..16)
                .map(|j| Quantizer::new(cfg.interp.deriv.frac_bits + j, cfg.filter.probe_step))
                .collect(),
        })
    }

    /// The half step along the major vector: each component divided by `div` (rounded) into
    /// the step format.
    #[inline(always)]
    fn half_step(&self, major: [i64; 2], div: i128, sat: &mut Saturations) -> [i64; 2] {
        let pow2 = (div > 0 && div & (div - 1) == 0)
            .then(|| self.half_step_pow2.get(div.trailing_zeros() as usize))
            .flatten();
        match pow2 {
            Some(q) => {
                let slot = sat.slot(Signal::LodProbeStep);
                major.map(|m| q.apply(m, slot))
            }
            None => self.half_step_divided(major, div, sat),
        }
    }

    /// [`Self::half_step`] by the rounded division, for any divisor.
    fn half_step_divided(&self, major: [i64; 2], div: i128, sat: &mut Saturations) -> [i64; 2] {
        let (df, sf) = (self.deriv_in.frac_bits, self.step.frac_bits);
        major.map(|m| {
            let q = if sf >= df {
                div_round((m as i128) << (sf - df), div, self.step.rounding)
            } else {
                div_round(m as i128, div << (df - sf), self.step.rounding)
            };
            self.step.fit(q, sat.slot(Signal::LodProbeStep))
        })
    }

    /// Smallest allowed N with `covers(N)`, capped at max_probes.
    #[inline]
    fn count(&self, covers: impl Fn(i128) -> bool) -> u32 {
        let mut n = 1u32;
        while n < self.max_probes && !covers(n as i128) {
            n = if self.kind == FilterKind::Ext {
                n + 1
            } else {
                n * 2
            };
        }
        n.min(self.max_probes)
    }

    /// [`Self::count`] of the doubling counts (all but EXT) under the parallelogram-height
    /// rule, `n·d ≥ p` with d = det (`None`: +∞), without the loop: the smallest k with d·2^k ≥ p
    /// from the leading ones' positions (d shifted left to p's leading one is at least p, or the
    /// next k is), then N = min(2^k, max_probes), which is where the loop stops (it also stops
    /// at the first power of two ≥ max_probes, and the cap takes that to max_probes). Inputs
    /// outside the proof (a negative raw of a signed, wrapping deriv_sq) take the loop.
    #[inline(always)]
    fn doubling_height_count(&self, p: i64, det: Option<i64>) -> u32 {
        let Some(d) = det else {
            // +∞ covers at N = 1.
            return 1;
        };
        if p <= 0 || d < 0 {
            let (p, d) = (p as i128, d as i128);
            return self.count(|n| n * d >= p);
        }
        if d == 0 {
            return self.max_probes;
        }
        let (p, d) = (p as u64, d as u64);
        let k = if d >= p {
            0
        } else {
            // d < p: d's leading one at or below p's; aligned, d·2^s < 2·p never overflows.
            let s = d.leading_zeros() - p.leading_zeros();
            s + ((d << s) < p) as u32
        };
        if k >= 31 {
            self.max_probes
        } else {
            (1u32 << k).min(self.max_probes)
        }
    }

    /// The fixed-point kernel.
    pub fn run_fixed(
        &self,
        f: &FragmentUv<i64>,
        tex: TexDims,
        sat: &mut Saturations,
    ) -> AnisoOut<i64> {
        let lod = &self.lod;
        let d = lod.texel_derivs_i64(f, tex, sat);
        // The squares and the determinant on i64 where they fit (the rule), else on i128: the
        // same integers.
        let (sx, sy, det) = if products_fit_i64(&d) {
            let [ux, vx, uy, vy] = d;
            (
                lod.squared_i64(ux * ux + vx * vx, sat),
                lod.squared_i64(uy * uy + vy * vy, sat),
                lod.squared_i64((ux * vy - uy * vx).abs(), sat),
            )
        } else {
            self.lengths_wide(d, sat)
        };
        // None stands for a saturated (+∞) length, which is then the major axis.
        let x_major = match (sx, sy) {
            (None, _) => true,
            (_, None) => false,
            (Some(a), Some(b)) => a >= b,
        };
        let (pmax2, pmin2) = if x_major { (sx, sy) } else { (sy, sx) };
        let probes = match pmax2 {
            None => self.max_probes,
            Some(0) => 1,
            Some(p) if self.kind != FilterKind::Ext && self.minor == MinorAxis::Height => {
                self.doubling_height_count(p, det)
            }
            Some(p) => {
                let p = p as i128;
                match self.minor {
                    MinorAxis::Height => {
                        let d = det.map_or(i128::MAX / 128, |d| d as i128);
                        self.count(|n| n * d >= p)
                    }
                    MinorAxis::Shorter => {
                        let m = pmin2.map_or(i128::MAX / 8192, |m| m as i128);
                        self.count(|n| n * n * m >= p)
                    }
                }
            }
        };
        let lambda = match lod.half_log2(pmax2) {
            Lambda::Value(l) => Lambda::Value(l - self.log2_count(probes)),
            other => other,
        };
        let lod_out = lod.finish(lambda, tex, sat);
        let major = if x_major {
            [f.dudx, f.dvdx]
        } else {
            [f.dudy, f.dvdy]
        };
        let half_step = self.half_step(major, step_divisor(self.kind, probes), sat);
        AnisoOut {
            lod: lod_out,
            probes,
            half_step,
        }
    }

    /// The squared axis lengths and the determinant on i128, for derivatives whose products
    /// may not fit an i64 (kept out of line: footprints of 2^31 texels and more are rare).
    #[cold]
    #[inline(never)]
    fn lengths_wide(
        &self,
        d: [i64; 4],
        sat: &mut Saturations,
    ) -> (Option<i64>, Option<i64>, Option<i64>) {
        let lod = &self.lod;
        let [ux, vx, uy, vy] = d.map(|x| x as i128);
        (
            lod.squared(ux * ux + vx * vx, sat),
            lod.squared(uy * uy + vy * vy, sat),
            lod.squared((ux * vy - uy * vx).abs(), sat),
        )
    }

    /// log2 N at the unclamped-λ resolution: exact for powers of two, the log2 unit otherwise.
    #[inline]
    fn log2_count(&self, n: u32) -> i128 {
        let frac = self.lod.lambda_frac();
        // On i64 (frac ≤ 41, log2 N ≤ 6: far inside), widened once.
        if n.is_power_of_two() {
            ((n.trailing_zeros() as i64) << (frac & 63)) as i128
        } else {
            (self.lod.log2_unit().log2(n as u128, 0).unwrap_or(0) << 1) as i128
        }
    }

    /// The float reference.
    pub fn run_float(&self, f: &FragmentUv<f64>, tex: TexDims) -> AnisoOut<f64> {
        let (w, h) = (tex.width as f64, tex.height as f64);
        let (ux, vx, uy, vy) = (f.dudx * w, f.dvdx * h, f.dudy * w, f.dvdy * h);
        let (sx, sy) = (ux * ux + vx * vx, uy * uy + vy * vy);
        let x_major = sx >= sy;
        let (pmax2, pmin2) = if x_major { (sx, sy) } else { (sy, sx) };
        let det = (ux * vy - uy * vx).abs();
        let probes = if !pmax2.is_finite() {
            self.max_probes
        } else if pmax2 == 0.0 {
            1
        } else {
            match self.minor {
                MinorAxis::Height => self.count(|n| n as f64 * det >= pmax2),
                MinorAxis::Shorter => self.count(|n| (n * n) as f64 * pmin2 >= pmax2),
            }
        };
        let lod = float_finish(
            &self.lod.cfg,
            0.5 * pmax2.log2() - (probes as f64).log2(),
            tex,
        );
        let major = if x_major {
            [f.dudx, f.dvdx]
        } else {
            [f.dudy, f.dvdy]
        };
        let div = step_divisor(self.kind, probes) as f64;
        AnisoOut {
            lod,
            probes,
            half_step: major.map(|m| m / div),
        }
    }

    pub fn to_f64(&self, a: &AnisoOut<i64>) -> AnisoOut<f64> {
        AnisoOut {
            lod: self.lod.to_f64(&a.lod),
            probes: a.probes,
            half_step: a.half_step.map(|s| self.step.to_f64(s)),
        }
    }

    /// Bounds on |λ_fixed − λ_float| and on |half_step_fixed − half_step_float| given the same
    /// derivatives and the same N.
    pub fn local_bound(&self, f: &FragmentUv<f64>, tex: TexDims) -> (f64, f64) {
        let lambda = self.lod.local_bound(f, tex) + self.lod.log2_unit().max_abs_error();
        let step = rounding_error_ulps(self.step.rounding) * self.step.ulp()
            + (f.dudx.abs() + f.dvdx.abs() + f.dudy.abs() + f.dvdy.abs()) * F64_SLACK;
        (lambda, step)
    }

    /// Whether the major axis (the longer of dX, dY) can differ between fixed and shadow by
    /// rounding alone: their squared lengths lie within the squared lengths' rounding error.
    /// Then the probe line runs along the other axis: a decision, not an arithmetic error.
    pub fn axis_tie(&self, f: &FragmentUv<f64>, tex: TexDims) -> bool {
        let (w, h) = (tex.width as f64, tex.height as f64);
        let (ux, vx, uy, vy) = (f.dudx * w, f.dvdx * h, f.dudy * w, f.dvdy * h);
        let (sx, sy) = (ux * ux + vx * vx, uy * uy + vy * vy);
        let e = |fmt: &Format| rounding_error_ulps(fmt.rounding) * fmt.ulp();
        let c = &self.lod.cfg;
        let len = sx.max(sy).sqrt();
        let e_len = 2.0 * e(&c.deriv_texels);
        let e_sq = 2.0 * len * e_len + e_len * e_len + e(&c.deriv_sq);
        (sx - sy).abs() <= 4.0 * e_sq + 1e-12 * sx.max(sy)
    }

    /// Whether fixed and shadow probe counts can differ by rounding alone: the shadow's ratio
    /// lies within the squared lengths' relative error of the boundary between the two counts.
    pub fn count_flip_explained(
        &self,
        f: &FragmentUv<f64>,
        tex: TexDims,
        n_fixed: u32,
        n_shadow: u32,
    ) -> bool {
        let (w, h) = (tex.width as f64, tex.height as f64);
        let (ux, vx, uy, vy) = (f.dudx * w, f.dvdx * h, f.dudy * w, f.dvdy * h);
        let (sx, sy) = (ux * ux + vx * vx, uy * uy + vy * vy);
        let (pmax2, pmin2) = (sx.max(sy), sx.min(sy));
        let det = (ux * vy - uy * vx).abs();
        let e = |fmt: &Format| rounding_error_ulps(fmt.rounding) * fmt.ulp();
        let c = &self.lod.cfg;
        let len = pmax2.sqrt();
        let e_len = 2.0 * e(&c.deriv_texels);
        let e_sq = 2.0 * len * e_len + e_len * e_len + e(&c.deriv_sq);
        // The ratio measure N is compared against (squared for the shorter-axis rule), and its
        // relative error from the roundings of the squared lengths.
        let (metric, e_metric, squared) = match self.minor {
            MinorAxis::Height => (
                pmax2 / det,
                e_sq / pmax2 + (2.0 * len * e_len + e(&c.deriv_sq)) / det,
                false,
            ),
            MinorAxis::Shorter => (pmax2 / pmin2, e_sq / pmax2 + e_sq / pmin2, true),
        };
        // Some boundary between the two counts must lie within that error of the measure.
        let bound = |n: u32| {
            if squared {
                (n as f64).powi(2)
            } else {
                n as f64
            }
        };
        let (lo_b, hi_b) = (bound(n_fixed.min(n_shadow)), bound(n_fixed.max(n_shadow)));

        !metric.is_finite()
            || (metric >= lo_b * (1.0 - 4.0 * e_metric) - 1e-9
                && metric <= hi_b * (1.0 + 4.0 * e_metric) + 1e-9)
    }
}

impl<T: Default> AnisoOut<T> {
    /// A one-probe selection of a LOD.
    pub fn single(lod: LodOut<T>) -> Self {
        AnisoOut {
            lod,
            probes: 1,
            half_step: [T::default(), T::default()],
        }
    }
}

/// Whether two selections read different levels or a different number of probes.
pub fn selection_flipped(fixed: &AnisoOut<i64>, float: &AnisoOut<f64>) -> bool {
    fixed.probes != float.probes || fixed.lod.level != float.lod.level
}

/// Footprint assembly's and EXT's selection: the probe count, the LOD and the probe step.
impl Stage for AnisoUnit {
    const NAME: &'static str = "lod";
    type Ctx<'a> = TexDims;
    type In = FragmentUv<Num>;
    type Out = AnisoOut<Num>;
    const UNIT: &'static str = "aniso";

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
        self.run_fixed(f, dims, io.sat)
    }

    fn float(&self, dims: TexDims, f: &FragmentUv<f64>, _: &mut Scratch) -> AnisoOut<f64> {
        self.run_float(f, dims)
    }

    fn context(&self, tex: TexDims) -> Vec<(&'static str, u64)> {
        tex.context()
    }

    fn roms(&self) -> Vec<Rom> {
        vec![self.lod.log2_unit().rom()]
    }

    fn dequantize(&self, y: &AnisoOut<i64>) -> AnisoOut<f64> {
        self.to_f64(y)
    }

    /// The probe count, λ and the half step. A different count in the shadow is a decision flip
    /// when the footprint's ratio sits at the boundary between the counts (then λ and the step
    /// differ with it); a step along the other axis is one when the axes' lengths tie.
    fn check<C: Checks>(&self, dims: TexDims, r: &Evaluated<'_, Self>, c: &mut C) {
        let (fx, fl, sh, dq) = (r.fixed, r.float, r.shadow, r.dequantized);
        let f = r.shadow_in;
        let (b_lambda, b_step) = self.local_bound(f, dims);
        let count_flip = sh.probes != fx.probes;
        let flip_ok = count_flip && self.count_flip_explained(f, dims, fx.probes, sh.probes);
        let axis_tie = self.axis_tie(f, dims);
        // After a count flip nothing else is comparable.
        let diff = |d: f64| if count_flip { f64::INFINITY } else { d };
        let probes_fmt = Format::new(7, 0, false);
        c.end_to_end(
            Signal::LodProbes,
            &probes_fmt,
            fx.probes as i64,
            fl.probes as f64,
        );
        c.local(Signal::LodProbes, diff(0.0), 0.0, flip_ok);
        c.end_to_end(
            Signal::LodLambda,
            &self.lod.cfg.lambda,
            fx.lod.lambda,
            fl.lod.lambda,
        );
        let d_lambda = diff((dq.lod.lambda - sh.lod.lambda).abs());
        c.local(Signal::LodLambda, d_lambda, b_lambda, flip_ok);
        for i in 0..2 {
            let sig = Signal::LodProbeStep;
            c.end_to_end(sig, &self.step, fx.half_step[i], fl.half_step[i]);
            let d = diff((dq.half_step[i] - sh.half_step[i]).abs());
            c.local(sig, d, b_step, flip_ok || axis_tie);
        }
        c.decision(Decision::LodLevel, fx.lod.level != fl.lod.level);
        c.decision(Decision::ProbeCount, fx.probes != fl.probes);
    }

    fn flipped(&self, fixed: &AnisoOut<i64>, float: &AnisoOut<f64>) -> bool {
        selection_flipped(fixed, float)
    }
}

#[cfg(test)]
mod tests;
