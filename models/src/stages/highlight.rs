//! The Blinn-Phong highlight with roughness (stage "shade"; math.md, "Shading with roughness").
//! The half vector h is
//! given in the tangent frame (e1, e2, n') of the perturbed normal: h = (d1, d2, cos α) with
//! |h| = 1, so cos²α = 1 − |d|².
//!
//! - Isotropic, as printed: cos²α' = λ²·cos²α / (1 − cos²α + λ²·cos²α), i.e. tan α' = tan α / λ.
//!   (Checked: for λ = 1.5 this gives 0.905590 at cos α = 0.9 and 0.428571 at cos α = 0.5, the
//!   design's numbers.)
//! - Anisotropic: tan²α' = tan²α·|d|²/(dᵀKd) in the literal form; the default scale uses
//!   λ²(d̂) = 1 + s·d̂ᵀKd̂ so that K = 0 leaves the lobe unchanged.
//! - Energy normalisation of the default scale: 1/λ² (isotropic), 1/√det(I + s·K) (anisotropic).
//! - Guards: |d| = 0 → α' = 0; cos α ≤ 0 → no highlight; nothing divides by dᵀKd or det K.

use super::words::Fields;
use super::Fx;
use crate::cost::{bits, Datapath, Op};
use crate::units::divide::divide_datapath;
use serde::{Deserialize, Serialize};

use super::bump::RoughnessMode;
use super::frame::{FrameUnit, LocalFrame};
use super::radiance::{Lighting, LightingFixed, MaterialLight};
use super::roughness::{Cov, RoughTexel, RoughnessConfig};
use super::sampler::Work;
use super::surface::Surface;
use super::{Checks, Evaluated, Io, Num, Scratch, Stage};
use crate::config::EffectsConfig;
use crate::error::KeyError;
use crate::fixed::Format;
use crate::signals::{Saturations, Signal};
use crate::units::sqrt::sqrt_ratio;
use crate::units::vector::{self, IVec3};
use crate::units::{Divider, Normalizer};

/// How the stored roughness becomes the lobe's widening.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoughnessScale {
    /// λ² = 1 + s·σ² (anisotropic: 1 + s·d̂ᵀKd̂), with energy normalisation.
    #[default]
    Variance,
    /// The paper's literal use: λ = σ (anisotropic: tan²α' = tan²α·|d|²/(dᵀKd)), no energy
    /// normalisation.
    Literal,
}

/// cos²α' = λ²c / (1 − c + λ²c) for c = cos²α, guarded: c ≤ 0 → 0, c ≥ 1 → 1.
pub fn iso_cos2_f64(cos2: f64, lambda2: f64) -> f64 {
    if !(cos2 > 0.0) {
        return 0.0;
    }
    if cos2 >= 1.0 {
        return 1.0;
    }
    let num = lambda2.max(0.0) * cos2;
    num / (1.0 - cos2 + num)
}

/// λ² for the isotropic lobe from the stored variance σ² (e.g. λmax) and the exponent s.
pub fn iso_lambda2_f64(s: f64, sigma2: f64, scale: RoughnessScale) -> f64 {
    match scale {
        RoughnessScale::Variance => 1.0 + s * sigma2.max(0.0),
        RoughnessScale::Literal => sigma2.max(0.0),
    }
}

/// The isotropic highlight (cos²α')^(s/2) times the energy normalisation, for cos α = n'·h.
pub fn iso_highlight_f64(cos_alpha: f64, s: f64, sigma2: f64, scale: RoughnessScale) -> f64 {
    if !(cos_alpha > 0.0) {
        return 0.0;
    }
    let l2 = iso_lambda2_f64(s, sigma2, scale);
    let c2 = iso_cos2_f64((cos_alpha * cos_alpha).min(1.0), l2);
    let energy = match scale {
        RoughnessScale::Variance => 1.0 / l2,
        RoughnessScale::Literal => 1.0,
    };
    c2.powf(0.5 * s) * energy
}

/// dᵀKd.
#[inline]
pub fn quad_form(k: &Cov<f64>, d: [f64; 2]) -> f64 {
    k.k11 * d[0] * d[0] + 2.0 * k.k12 * d[0] * d[1] + k.k22 * d[1] * d[1]
}

/// Anisotropic cos²α' for h = (d1, d2, cos α) in the tangent frame.
/// Literal: cos²α' = c·q / (c·q + |d|⁴), q = dᵀKd; Variance: cos²α' = c·λ² / (c·λ² + |d|²) with
/// c·λ² = c + s·c·q/|d|². Neither divides by q or det K; |d| = 0 → 1; cos α ≤ 0 → 0.
pub fn aniso_cos2_f64(h: [f64; 3], k: &Cov<f64>, s: f64, scale: RoughnessScale) -> f64 {
    if !(h[2] > 0.0) {
        return 0.0;
    }
    let d = [h[0], h[1]];
    let dd = d[0] * d[0] + d[1] * d[1];
    if dd == 0.0 {
        return 1.0;
    }
    let c = h[2] * h[2];
    let q = quad_form(k, d).max(0.0);
    let (num, rest) = match scale {
        RoughnessScale::Literal => (c * q, dd * dd),
        RoughnessScale::Variance => (c + s * c * q / dd, dd),
    };
    let den = num + rest;
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// det(I + s·K), ≥ 1 for positive semi-definite K.
pub fn det_i_plus_sk(k: &Cov<f64>, s: f64) -> f64 {
    (1.0 + s * k.k11) * (1.0 + s * k.k22) - s * s * k.k12 * k.k12
}

/// The anisotropic highlight with the energy normalisation of the scale.
pub fn aniso_highlight_f64(h: [f64; 3], k: &Cov<f64>, s: f64, scale: RoughnessScale) -> f64 {
    let c2 = aniso_cos2_f64(h, k, s, scale);
    let energy = match scale {
        RoughnessScale::Variance => 1.0 / det_i_plus_sk(k, s).max(1.0).sqrt(),
        RoughnessScale::Literal => 1.0,
    };
    c2.powf(0.5 * s) * energy
}

/// The physical check: a LEAN-style Gaussian lobe in slope space with covariance I/s + K,
/// exp(−½·xᵀ(I/s + K)⁻¹x) / √det(I + s·K), x = d / cos α. At K = 0 it is exp(−(s/2)·tan²α).
pub fn gaussian_lobe_f64(h: [f64; 3], k: &Cov<f64>, s: f64) -> f64 {
    if !(h[2] > 0.0) || !(s > 0.0) {
        return 0.0;
    }
    let x = [h[0] / h[2], h[1] / h[2]];
    let (a, b, c) = (1.0 / s + k.k11, k.k12, 1.0 / s + k.k22);
    let det = a * c - b * b; // ≥ 1/s² > 0 for PSD K
    if !(det > 0.0) {
        return 0.0;
    }
    let e = (c * x[0] * x[0] - 2.0 * b * x[0] * x[1] + a * x[1] * x[1]) / det;
    (-0.5 * e).exp() / det_i_plus_sk(k, s).max(1.0).sqrt()
}

/// Widths of the fixed-point isotropic shading path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShadingConfig {
    /// cos α = n'·h (values above 1 are clamped to 1, ≤ 0 gives no highlight).
    pub cos: Format,
    /// λ².
    pub lambda2: Format,
    /// cos²α' (and the energy factor 1/λ²).
    pub out: Format,
}

impl Default for ShadingConfig {
    fn default() -> Self {
        ShadingConfig {
            cos: Format::new(1, 16, true),
            lambda2: Format::new(12, 16, false),
            out: Format::new(1, 20, false),
        }
    }
}

impl ShadingConfig {
    /// Limits that keep every product inside an i128.
    pub fn validate(&self) -> Result<(), KeyError> {
        for (name, f) in [
            ("cos", &self.cos),
            ("lambda2", &self.lambda2),
            ("out", &self.out),
        ] {
            f.validate().map_err(|e| e.within(name))?;
        }
        for (name, ok, limit) in [
            ("cos", self.cos.frac_bits <= 30, "frac_bits ≤ 30"),
            (
                "lambda2",
                self.lambda2.magnitude_bits() <= 32,
                "int_bits + frac_bits ≤ 32",
            ),
            ("out", self.out.frac_bits <= 32, "frac_bits ≤ 32"),
        ] {
            if !ok {
                return Err(KeyError::new(name, format!("expected {limit}")));
            }
        }
        Ok(())
    }

    /// λ² = 1 + s·σ² at `lambda2`, σ² a raw at `sigma2_fmt` (negative σ² counts as 0).
    pub fn lambda2_fixed(&self, s: u32, sigma2: i64, sigma2_fmt: &Format, sat: &mut u64) -> i64 {
        let fs = sigma2_fmt.frac_bits;
        let v = (1i128 << fs) + s as i128 * sigma2.max(0) as i128;
        self.lambda2.requantize(v, fs, sat)
    }

    /// The isotropic cos²α' at `out` from cos α at `cos` and λ² at `lambda2`: the exact rational
    /// λ²c / (1 − c + λ²c) rounded once (an exact divider), so the error is one output rounding
    /// of the formula on the quantised inputs.
    pub fn iso_cos2_fixed(&self, cos: i64, lambda2: i64, sat: &mut u64) -> i64 {
        self.iso_cos2_with(&Divider::Exact, cos, lambda2, sat)
    }

    /// [`Self::iso_cos2_fixed`] with the divider `div` (exact, or reciprocal and multiply).
    pub fn iso_cos2_with(&self, div: &Divider, cos: i64, lambda2: i64, sat: &mut u64) -> i64 {
        if cos <= 0 {
            return 0;
        }
        let fc = self.cos.frac_bits;
        let fl = self.lambda2.frac_bits;
        let fo = self.out.frac_bits;
        let one_c = 1i128 << (2 * fc);
        let c2 = ((cos as i128) * (cos as i128)).min(one_c); // frac 2·fc
        let num = lambda2.max(0) as i128 * c2; // frac fl + 2·fc
        let den = ((one_c - c2) << fl) + num;
        if den == 0 {
            // cos α = 1 and λ² = 0: α = 0, so α' = 0.
            return self.out.fit(1i128 << fo, sat);
        }
        self.out
            .fit(div.div_round(num << fo, den, self.out.rounding), sat)
    }

    /// The energy factor 1/λ² at `out` (λ² ≥ 1 by construction of the default scale).
    pub fn energy_fixed(&self, lambda2: i64, sat: &mut u64) -> i64 {
        self.energy_with(&Divider::Exact, lambda2, sat)
    }

    /// [`Self::energy_fixed`] with the divider `div`.
    pub fn energy_with(&self, div: &Divider, lambda2: i64, sat: &mut u64) -> i64 {
        if lambda2 <= 0 {
            return self.out.fit(i128::MAX, sat);
        }
        let (fl, fo) = (self.lambda2.frac_bits, self.out.frac_bits);
        self.out.fit(
            div.div_round(1i128 << (fl + fo), lambda2 as i128, self.out.rounding),
            sat,
        )
    }
}

/// The built highlight unit.
#[derive(Clone, Debug)]
pub struct HighlightUnit {
    pub vector: Format,
    pub tangent: Format,
    pub roughness: RoughnessConfig,
    pub mode: RoughnessMode,
    pub shading: ShadingConfig,
    /// The normaliser of h and e1 (`effects.normalize`) and the divider of cos²α' and the
    /// energy (`effects.divide`).
    pub norm: Normalizer,
    pub div: Divider,
}

impl HighlightUnit {
    pub fn new(e: &EffectsConfig) -> Self {
        HighlightUnit {
            vector: e.vector,
            tangent: e.tangent,
            roughness: e.roughness,
            mode: e.roughness_mode,
            shading: e.shading,
            norm: Normalizer::of(&e.normalize),
            div: Divider::of(&e.divide),
        }
    }

    /// The Blinn-Phong highlight with roughness (math.md, "Shading with roughness"), default
    /// scale with the lobe's energy kept, at `shading.out`: h = normalize(l + v); the tangent
    /// frame (e1, e2) of n' from t_u; K in that frame, K_o = B·K·Bᵀ with B the axes' components;
    /// iso: λ² = 1 + s·λmax(K_o), anisotropic: cos²α' = c(|d|² + s·dᵀK_o·d)/(c(|d|² + s·q) + |d|⁴),
    /// one exact division each; the power (cos²α')^(s/2) by repeated squaring (one rounding per
    /// multiply) and √ for odd s; times the energy 1/λ² or 1/√det(I + s·K_o).
    pub fn highlight_fixed(
        &self,
        frames: &super::frame::FrameUnit,
        su: &Surface<i64>,
        fr: &LocalFrame<i64>,
        k: &super::roughness::Cov<i64>,
        light: &LightingFixed,
        sat: &mut Saturations,
    ) -> i64 {
        let hc = &self.shading;
        let (fv, ft, fk) = (
            self.vector.frac_bits,
            self.tangent.frac_bits,
            self.roughness.cov.frac_bits,
        );
        let (fc, fo) = (hc.cos.frac_bits, hc.out.frac_bits);
        let slot = Signal::ShadeHighlight;
        let n = su.normal;
        let hw = [0, 1, 2].map(|i| light.light_dir[i] as i128 + fr.view[i] as i128);
        let Some(h) = self.norm.normalize(hw, &self.vector, sat.slot(slot)) else {
            return 0;
        };
        // e1 ∥ t_u − (t_u·n)·n at frac ft + 2·fv, e2 = n × e1.
        let tn = vector::dot(fr.t_u, n); // ft + fv
        let ew = [0, 1, 2].map(|i| ((fr.t_u[i] as i128) << (2 * fv)) - tn * n[i] as i128);
        let (e1, e2) = match self.norm.normalize(ew, &self.vector, sat.slot(slot)) {
            Some(e1) => {
                let e2 =
                    vector::cross(n, e1).map(|x| self.vector.requantize(x, 2 * fv, sat.slot(slot)));
                (e1, e2)
            }
            None => frames.duff_fixed(n, sat),
        };
        let cos = |a: IVec3, sat: &mut Saturations| {
            hc.cos.requantize(vector::dot(a, h), 2 * fv, sat.slot(slot))
        };
        let c = cos(n, sat);
        if c <= 0 {
            return 0;
        }
        let d = [cos(e1, sat), cos(e2, sat)];
        let sh = light.shininess;
        // K in the frame: B = [[e1·t_u, e1·t_v], [e2·t_u, e2·t_v]] at ft; K_o = B·K·Bᵀ at fk.
        let b = |e: IVec3, t: IVec3, sat: &mut Saturations| {
            self.tangent
                .requantize(vector::dot(e, t), fv + ft, sat.slot(slot)) as i128
        };
        let bm = [
            [b(e1, fr.t_u, sat), b(e1, fr.t_v, sat)],
            [b(e2, fr.t_u, sat), b(e2, fr.t_v, sat)],
        ];
        let km = [
            [k.k11 as i128, k.k12 as i128],
            [k.k12 as i128, k.k22 as i128],
        ];
        let cov = &self.roughness.cov;
        let mut bk = [[0i128; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                bk[i][j] = cov.requantize(
                    bm[i][0] * km[0][j] + bm[i][1] * km[1][j],
                    ft + fk,
                    sat.slot(slot),
                ) as i128;
            }
        }
        let ko = |i: usize, j: usize, sat: &mut Saturations| {
            cov.requantize(
                bk[i][0] * bm[j][0] + bk[i][1] * bm[j][1],
                fk + ft,
                sat.slot(slot),
            )
        };
        let kf = super::roughness::Cov {
            k11: ko(0, 0, sat),
            k12: ko(0, 1, sat),
            k22: ko(1, 1, sat),
        };
        let out = &hc.out;
        let (cos2, energy) = match self.mode {
            RoughnessMode::Iso => {
                let sigma = self.roughness.sqrt_lambda_max_fixed(&kf, sat.slot(slot));
                let fd = self.roughness.factor.frac_bits;
                let s2 = (sigma as i128 * sigma as i128) as i64; // frac 2·fd
                let l2 = hc.lambda2_fixed(sh, s2, &Format::new(4, 2 * fd, false), sat.slot(slot));
                (
                    hc.iso_cos2_with(&self.div, c, l2, sat.slot(slot)),
                    hc.energy_with(&self.div, l2, sat.slot(slot)),
                )
            }
            _ => {
                let c2 = c as i128 * c as i128; // 2·fc
                let dd = d[0] as i128 * d[0] as i128 + d[1] as i128 * d[1] as i128; // 2·fc
                                                                                    // 1/√det(I + s·K_o): det at 2·fk, ≥ 1 for positive semi-definite K.
                let one = 1i128 << fk;
                let s_ = sh as i128;
                let det = (one + s_ * kf.k11 as i128) * (one + s_ * kf.k22 as i128)
                    - s_ * s_ * kf.k12 as i128 * kf.k12 as i128;
                let det = det.max(one * one) as u128;
                let e = sqrt_ratio(1u128 << (2 * fo + 2 * fk).min(126), det, out.rounding);
                let energy = out.fit(e as i128, sat.slot(slot));
                let cos2 = if dd == 0 {
                    // h = n': α = 0, so α' = 0.
                    out.fit(1i128 << fo, sat.slot(slot))
                } else {
                    let q = kf.k11 as i128 * d[0] as i128 * d[0] as i128
                        + 2 * kf.k12 as i128 * d[0] as i128 * d[1] as i128
                        + kf.k22 as i128 * d[1] as i128 * d[1] as i128; // 2·fc + fk
                    let inner = (dd << fk) + sh as i128 * q.max(0); // 2·fc + fk
                                                                    // c²·inner against |d|⁴·2^fk, both scaled down by the same 2^−2·min(fc, 8).
                    let g = fc.min(8);
                    let num = (c2 >> g) * (inner >> g);
                    let d4 = ((dd >> g) * (dd >> g)) << fk;
                    let den = num + d4;
                    if den > 0 {
                        out.fit(
                            self.div.div_round(num << fo, den, out.rounding),
                            sat.slot(slot),
                        )
                    } else {
                        0
                    }
                };
                (cos2, energy)
            }
        };
        // (cos²α')^(s/2) by repeated squaring, one rounding per multiply.
        let mul = |a: i64, b: i64, sat: &mut Saturations| {
            out.requantize(a as i128 * b as i128, 2 * fo, sat.slot(slot))
        };
        let mut result = out.fit(1i128 << fo, sat.slot(slot));
        let mut base = cos2;
        let mut e = sh / 2;
        while e > 0 {
            if e & 1 == 1 {
                result = mul(result, base, sat);
            }
            e >>= 1;
            if e > 0 {
                base = mul(base, base, sat);
            }
        }
        if sh % 2 == 1 {
            let r = crate::units::sqrt::sqrt_fixed(cos2 as i128, fo, out, sat.slot(slot));
            result = mul(result, r, sat);
        }
        mul(result, energy, sat)
    }
}

impl HighlightUnit {
    /// What the approximate units add to the highlight's bound (0 for the exact ones): h and
    /// e1 each normalised with relative error ε_n move cos α and d by a few ε_n, which the power
    /// amplifies by s (as the vector format's rounding); cos²α' and the energy are quotients
    /// with relative error ε_d, the power raising cos²α' to s/2 (and √ for odd s), and the
    /// pole fallback's division moves the frame by ε_d.
    pub fn units_bound(&self, s: f64) -> f64 {
        let (en, ed) = (self.norm.max_rel_error(), self.div.max_rel_error());
        if en == 0.0 && ed == 0.0 {
            return 0.0;
        }
        32.0 * (s + 1.0) * en + (16.0 * s + 4.0) * ed
    }
}

/// Float twin of [`ShadeUnit::highlight_fixed`].
pub fn highlight_f64(
    su: &Surface<f64>,
    fr: &LocalFrame<f64>,
    k: &super::roughness::Cov<f64>,
    light: &Lighting,
    mode: super::bump::RoughnessMode,
) -> f64 {
    use super::frame::{cross, dot};
    let unit = |v: [f64; 3]| {
        let l = dot(v, v).sqrt();
        (l > 0.0 && l.is_finite()).then(|| v.map(|x| x / l))
    };
    let n = su.normal;
    let ld = unit(light.light_dir.map(|x| x as f64)).unwrap_or([0.0; 3]);
    let Some(h) = unit([0, 1, 2].map(|i| ld[i] + fr.view[i])) else {
        return 0.0;
    };
    let tn = dot(fr.t_u, n);
    let (e1, e2) = match unit([0, 1, 2].map(|i| fr.t_u[i] - tn * n[i])) {
        Some(e1) => (e1, cross(n, e1)),
        None => super::frame::duff_basis(n),
    };
    let hf = [dot(h, e1), dot(h, e2), dot(h, n)];
    if !(hf[2] > 0.0) {
        return 0.0;
    }
    let bm = [
        [dot(e1, fr.t_u), dot(e1, fr.t_v)],
        [dot(e2, fr.t_u), dot(e2, fr.t_v)],
    ];
    let km = [[k.k11, k.k12], [k.k12, k.k22]];
    let mut bk = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            bk[i][j] = bm[i][0] * km[0][j] + bm[i][1] * km[1][j];
        }
    }
    let ko = |i: usize, j: usize| bk[i][0] * bm[j][0] + bk[i][1] * bm[j][1];
    let kf = super::roughness::Cov {
        k11: ko(0, 0),
        k12: ko(0, 1),
        k22: ko(1, 1),
    };
    let s = light.shininess as f64;
    match mode {
        super::bump::RoughnessMode::Iso => iso_highlight_f64(
            hf[2].min(1.0),
            s,
            super::roughness::lambda_max_f64(&kf),
            RoughnessScale::Variance,
        ),
        _ => aniso_highlight_f64(hf, &kf, s, RoughnessScale::Variance),
    }
}

/// What a pixel's highlight is computed with: the frame unit (its fallback basis) and the
/// material's light.
#[derive(Clone, Copy, Debug)]
pub struct HighlightCtx<'a> {
    pub frames: &'a FrameUnit,
    pub light: &'a MaterialLight,
}

/// The Blinn-Phong highlight with roughness of a pixel, from its surface, frame and bump texel
/// (its covariance K).
/// Bits of the largest Blinn-Phong exponent the power unit raises to (s ≤ 255): the repeated
/// squaring has this many squaring and multiply steps.
pub const SHININESS_BITS: u32 = 8;

impl HighlightUnit {
    /// Per fragment: the half vector and its normaliser, its coordinates in the perturbed
    /// frame, cos²α, λ² from the roughness, the roughened cos²α' (one division), the energy
    /// factor (a division; anisotropic: a determinant and a square root too) and the power
    /// (cos²α')^(s/2) by repeated squaring.
    pub fn datapath(e: &EffectsConfig, dp: &mut Datapath) {
        let v = bits(&e.vector);
        let (c, l2, out) = (
            bits(&e.shading.cos),
            bits(&e.shading.lambda2),
            bits(&e.shading.out),
        );
        let k = bits(&e.roughness.cov);
        dp.adder("l + v", v + 1, 3);
        dp.within("normalise h", 1, |dp| {
            vector::normalize_datapath(dp, v + 1, &e.vector, &e.normalize)
        });
        dp.within("h in the frame", 3, |dp| vector::dot_datapath(dp, v, v));
        dp.round("cos α, d", &e.shading.cos, 3)
            .mul("cos², |d|²", c, c, 3)
            .adder("cos²α", 2 * c + 1, 1)
            .mul("s·σ²", SHININESS_BITS, k, 1)
            .adder("λ² = 1 + s·σ²", l2 + 1, 1)
            .round("λ²", &e.shading.lambda2, 1)
            .mul("dᵀKd", c, k, 4)
            .adder("dᵀKd sums", c + k + 2, 2)
            .mul("λ²·cos²α", l2, 2 * c, 1)
            .adder("1 − cos²α + λ²·cos²α", l2 + 2 * c + 1, 1);
        divide_datapath(dp, "cos²α' division", out, l2 + 2 * c + 2, &e.divide, 1);
        divide_datapath(dp, "energy 1/λ²", out, l2 + 1, &e.divide, 1);
        dp.mul("det(I + s·K)", k, k, 2)
            .add(
                "√det",
                Op::Recurrence {
                    digits: out,
                    bits: 2 * k + 2,
                },
                1,
            )
            .mul(
                "power: squarings and products",
                out,
                out,
                2 * SHININESS_BITS as u64,
            )
            .round("power steps", &e.shading.out, 2 * SHININESS_BITS as u64)
            .mul("· energy", out, out, 1)
            .round("highlight", &e.shading.out, 1)
            .reg("highlight out", out as u64);
    }
}

impl Stage for HighlightUnit {
    const NAME: &'static str = "shade";
    type Ctx<'a> = HighlightCtx<'a>;
    type In = (Surface<Num>, LocalFrame<Num>, RoughTexel<Num>);
    type Out = Num;
    const UNIT: &'static str = "highlight";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        x.0.fields("surface.", f);
        x.1.fields("frame.", f);
        x.2.fields("bump.", f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        f.num(format_args!("highlight"), "effects.shading.out", y);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        ctx: HighlightCtx<'_>,
        (su, fr, bump): &(Surface<i64>, LocalFrame<i64>, RoughTexel<i64>),
        io: &mut Io<'_, W>,
    ) -> i64 {
        self.highlight_fixed(ctx.frames, su, fr, &bump.k, &ctx.light.fixed, io.sat)
    }

    fn float(
        &self,
        ctx: HighlightCtx<'_>,
        (su, fr, bump): &(Surface<f64>, LocalFrame<f64>, RoughTexel<f64>),
        _: &mut Scratch,
    ) -> f64 {
        highlight_f64(su, fr, &bump.k, &ctx.light.float, self.mode)
    }

    /// The float highlight of the fixed surface, frame and K, with the fixed lighting.
    fn shadow(
        &self,
        ctx: HighlightCtx<'_>,
        (su, fr, bump): &(Surface<f64>, LocalFrame<f64>, RoughTexel<f64>),
        _: &mut Scratch,
    ) -> f64 {
        highlight_f64(su, fr, &bump.k, &ctx.light.dequantized, self.mode)
    }

    fn dequantize(&self, h: &i64) -> f64 {
        self.shading.out.to_f64(*h)
    }

    /// cos α, d and K_o are each one rounding; the power amplifies a relative error by s/2 and
    /// rounds once per multiply; the energy factor one more. Approximate units add theirs
    /// ([`HighlightUnit::units_bound`]).
    fn check<C: Checks>(&self, ctx: HighlightCtx<'_>, r: &Evaluated<'_, Self>, c: &mut C) {
        let ho = &self.shading.out;
        c.end_to_end(Signal::ShadeHighlight, ho, *r.fixed, *r.float);
        let s = ctx.light.fixed.shininess as f64;
        let bound = (s + 8.0) * ho.rounding_error()
            + 4.0 * s * self.shading.cos.rounding_error()
            + 4.0 * s * s * self.roughness.cov.rounding_error()
            + 16.0 * s * self.vector.rounding_error()
            + self.units_bound(s);
        let diff = (r.dequantized - r.shadow).abs();
        c.local(Signal::ShadeHighlight, diff, bound, false);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CASES: [(f64, f64); 4] = [
        (0.9, 0.905_590_062),
        (0.5, 0.428_571_429),
        (1.0, 1.0),
        (0.0, 0.0),
    ];

    #[test]
    fn case_17_isotropic_float() {
        for (c, want) in CASES {
            let got = iso_cos2_f64(c * c, 1.5 * 1.5);
            assert!((got - want).abs() < 1e-8, "cos α = {c}: {got}");
            // tan α' = tan α / λ.
            if c > 0.0 && c < 1.0 {
                let t = (1.0 - c * c).sqrt() / c / 1.5;
                assert!((got - 1.0 / (1.0 + t * t)).abs() < 1e-15);
            }
        }
        for i in 0..=100 {
            let c2 = i as f64 / 100.0;
            assert!((iso_cos2_f64(c2, 1.0) - c2).abs() < 1e-15);
        }
        assert_eq!(iso_cos2_f64(-0.5, 2.25), 0.0);
    }

    #[test]
    fn case_17_isotropic_fixed() {
        let cfg = ShadingConfig::default();
        cfg.validate().unwrap();
        let mut sat = 0;
        let l2 = (2.25 * 65536.0) as i64;
        for (c, want) in CASES {
            let cr = (c * 65536.0f64).round() as i64;
            let got = cfg.out.to_f64(cfg.iso_cos2_fixed(cr, l2, &mut sat));
            let exact = iso_cos2_f64(cfg.cos.to_f64(cr).powi(2), 2.25);
            assert!((got - exact).abs() <= 0.5 * cfg.out.ulp() + 1e-15);
            assert!((got - want).abs() < 2e-5, "cos α = {c}: {got}");
        }
        // λ = 1: identity within one output rounding.
        let one = 1i64 << 16;
        for cr in (0..=one).step_by(997) {
            let got = cfg.out.to_f64(cfg.iso_cos2_fixed(cr, one, &mut sat));
            let c2 = cfg.cos.to_f64(cr).powi(2);
            assert!((got - c2).abs() <= 0.5 * cfg.out.ulp() + 1e-15);
        }
        assert_eq!(cfg.iso_cos2_fixed(-5, l2, &mut sat), 0);
        assert_eq!(cfg.iso_cos2_fixed(one, 0, &mut sat), 1 << 20);
        // λ² = 1 + s·σ² and 1/λ².
        let sig = Format::new(2, 24, true);
        let l2 = cfg.lambda2_fixed(32, 1 << 21, &sig, &mut sat); // σ² = 1/8 → λ² = 5
        assert_eq!(l2, 5 << 16);
        assert_eq!(cfg.energy_fixed(l2, &mut sat), ((1 << 20) / 5));
        assert_eq!(sat, 0);
    }

    #[test]
    fn case_14_shading_guards() {
        let zero = Cov::default();
        let rank1 = Cov {
            k11: 1.0,
            k12: 1.0,
            k22: 1.0,
        };
        let s = 64.0;
        let r = 0.2f64;
        // d in rank-1 K's null space (dᵀKd = 0), along it, and d = 0.
        for d in [[r, -r], [r, r], [0.0, 0.0], [r, 0.0]] {
            let h = [d[0], d[1], (1.0 - d[0] * d[0] - d[1] * d[1]).sqrt()];
            for k in [zero, rank1] {
                for scale in [RoughnessScale::Variance, RoughnessScale::Literal] {
                    let c2 = aniso_cos2_f64(h, &k, s, scale);
                    let v = aniso_highlight_f64(h, &k, s, scale);
                    assert!(c2.is_finite() && (0.0..=1.0).contains(&c2), "{d:?} {k:?}");
                    assert!(v.is_finite() && v >= 0.0);
                    assert!(gaussian_lobe_f64(h, &k, s).is_finite());
                }
                // Variance scale at K = 0 leaves the lobe unchanged.
                let c2 = aniso_cos2_f64(h, &zero, s, RoughnessScale::Variance);
                assert!((c2 - h[2] * h[2]).abs() < 1e-15);
            }
            // Literal with dᵀKd = 0 and |d| > 0: no highlight (α' = 90°), not a division by 0.
            if d == [r, -r] {
                assert_eq!(aniso_cos2_f64(h, &rank1, s, RoughnessScale::Literal), 0.0);
            }
            if d == [0.0, 0.0] {
                assert_eq!(aniso_cos2_f64(h, &rank1, s, RoughnessScale::Literal), 1.0);
            }
        }
        // cos α ≤ 0: no highlight.
        assert_eq!(
            aniso_highlight_f64([0.0, 0.6, -0.8], &rank1, s, RoughnessScale::Variance),
            0.0
        );
        assert_eq!(
            iso_highlight_f64(0.0, s, 0.1, RoughnessScale::Variance),
            0.0
        );
    }

    #[test]
    fn anisotropic_matches_isotropic_for_isotropic_k() {
        let (s, sig2) = (50.0, 0.02);
        let k = Cov {
            k11: sig2,
            k12: 0.0,
            k22: sig2,
        };
        for i in 1..20 {
            let t = i as f64 * 0.04;
            let h = [t * 0.6, t * 0.8, (1.0 - t * t).sqrt()];
            let a = aniso_cos2_f64(h, &k, s, RoughnessScale::Variance);
            let b = iso_cos2_f64(
                h[2] * h[2],
                iso_lambda2_f64(s, sig2, RoughnessScale::Variance),
            );
            assert!((a - b).abs() < 1e-14);
            // Energy normalisations agree: 1/√det(I + sK) = 1/λ² for K = σ²I.
            let ea = aniso_highlight_f64(h, &k, s, RoughnessScale::Variance);
            let eb = iso_highlight_f64(h[2], s, sig2, RoughnessScale::Variance);
            assert!((ea - eb).abs() < 1e-12);
            // Gaussian lobe at K = 0 is exp(−(s/2)·tan²α).
            let g = gaussian_lobe_f64(h, &Cov::default(), s);
            let tan2 = (1.0 - h[2] * h[2]) / (h[2] * h[2]);
            assert!((g - (-0.5 * s * tan2).exp()).abs() < 1e-14);
        }
    }
}

/// The highlight unit with the surface and radiance units it takes its inputs from.
#[cfg(test)]
mod unit_tests {
    use super::*;
    use crate::stages::radiance::RadianceUnit;
    use crate::stages::surface::{surface_f64, surface_unbumped_f64, SurfaceUnit};

    struct Units {
        surface: SurfaceUnit,
        radiance: RadianceUnit,
        highlight: HighlightUnit,
    }

    fn setup(mode: RoughnessMode) -> (Units, FrameUnit, EffectsConfig) {
        let cfg = EffectsConfig {
            roughness_mode: mode,
            ..EffectsConfig::default()
        };
        let unit = Units {
            surface: SurfaceUnit::new(&cfg),
            radiance: RadianceUnit::new(&cfg, Format::new(8, 8, false)),
            highlight: HighlightUnit::new(&cfg),
        };
        let frames = FrameUnit::new(&cfg, Format::new(14, 40, true));
        (unit, frames, cfg)
    }

    /// A flat surface facing +z, the eye along `view`, the light along `light`.
    fn scene(view: [f64; 3], light: [f32; 3], s: u32) -> (LocalFrame<f64>, Surface<f64>, Lighting) {
        let l = |v: [f64; 3]| {
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / n)
        };
        let fr = LocalFrame {
            n: [0.0, 0.0, 1.0],
            t_u: [1.0, 0.0, 0.0],
            t_v: [0.0, 1.0, 0.0],
            view: l(view),
            fallback: false,
        };
        let su = surface_f64(&fr, [0.0, 0.0]);
        let lighting = Lighting {
            light: [1.0; 3],
            light_dir: light,
            specular: [1.0; 3],
            shininess: s,
            ..Lighting::default()
        };
        (fr, su, lighting)
    }

    fn fixed_of(
        unit: &Units,
        frames: &FrameUnit,
        cfg: &EffectsConfig,
        fr: &LocalFrame<f64>,
        k: &Cov<f64>,
        lighting: &Lighting,
    ) -> f64 {
        let v =
            |x: [f64; 3], f: &Format| x.map(|c| crate::fixed::grid_of_f64(f, c).unwrap() as i64);
        let fx = LocalFrame {
            n: v(fr.n, &cfg.vector),
            t_u: v(fr.t_u, &cfg.tangent),
            t_v: v(fr.t_v, &cfg.tangent),
            view: v(fr.view, &cfg.vector),
            fallback: false,
        };
        let mut sat = Saturations::default();
        let su = unit.surface.surface_fixed(&fx, [0, 0], &mut sat);
        let lf = unit.radiance.lighting_fixed(lighting, &mut sat);
        let q = |x: f64| crate::fixed::grid_of_f64(&cfg.roughness.cov, x).unwrap() as i64;
        let kf = Cov {
            k11: q(k.k11),
            k12: q(k.k12),
            k22: q(k.k22),
        };
        let h = unit
            .highlight
            .highlight_fixed(frames, &su, &fx, &kf, &lf, &mut sat);
        assert_eq!(sat.total(), 0);
        cfg.shading.out.to_f64(h)
    }

    #[test]
    fn highlight_without_roughness_is_blinn_phong() {
        let (unit, frames, cfg) = setup(RoughnessMode::Aniso);
        for (view, light, s) in [
            ([0.3, 0.0, 1.0], [-0.2f32, 0.1, 1.0], 40u32),
            ([0.0, 0.5, 1.0], [0.0, 0.4, 1.0], 7),
        ] {
            let (fr, su, lt) = scene(view, light, s);
            let h = highlight_f64(&su, &fr, &Cov::default(), &lt, RoughnessMode::Aniso);
            // cos α = n·h for the half vector h.
            let lv = light.map(|x| x as f64);
            let ll = (lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2]).sqrt();
            let hv = [0, 1, 2].map(|i| lv[i] / ll + fr.view[i]);
            let c = hv[2] / (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt();
            assert!(
                (h - c.powi(s as i32)).abs() < 1e-12,
                "{h} vs {}",
                c.powi(s as i32)
            );
            let hf = fixed_of(&unit, &frames, &cfg, &fr, &Cov::default(), &lt);
            assert!(
                (hf - h).abs()
                    < (s as f64 + 8.0) * cfg.shading.out.ulp()
                        + 4.0 * s as f64 * cfg.shading.cos.ulp(),
                "{hf} vs {h}"
            );
        }
    }

    /// A chain without a bump map has no tangent axes: its surface is n̂ itself with n̂'s
    /// reflection (no dependence on f), and its highlight (K = 0, the frame from the fallback
    /// basis) is Blinn-Phong, in both number systems.
    #[test]
    fn an_unbumped_surface_reflects_and_highlights_without_axes() {
        for mode in [RoughnessMode::Off, RoughnessMode::Iso, RoughnessMode::Aniso] {
            let (unit, frames, cfg) = setup(mode);
            for (view, light, s) in [
                ([0.3, 0.0, 1.0], [-0.2f32, 0.1, 1.0], 40u32),
                ([0.0, 0.5, 1.0], [0.0, 0.4, 1.0], 7),
                ([-0.4, 0.2, 0.6], [0.5, -0.3, 1.0], 12),
            ] {
                let (fr, bumped, lt) = scene(view, light, s);
                let fr = LocalFrame {
                    t_u: [0.0; 3],
                    t_v: [0.0; 3],
                    ..fr
                };
                let su = surface_unbumped_f64(&fr);
                assert_eq!(su.normal, fr.n);
                assert_eq!((su.dr_du, su.dr_dv), ([0.0; 3], [0.0; 3]));
                for i in 0..3 {
                    assert!((su.r[i] - bumped.r[i]).abs() < 1e-12, "{:?}", su.r);
                }
                let h = highlight_f64(&su, &fr, &Cov::default(), &lt, mode);
                let lv = light.map(|x| x as f64);
                let ll = (lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2]).sqrt();
                let hv = [0, 1, 2].map(|i| lv[i] / ll + fr.view[i]);
                let c = hv[2] / (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt();
                assert!((h - c.powi(s as i32)).abs() < 1e-12, "{mode:?}: {h}");
                // The fixed twin: n' is n̂'s own bits, r one rounding of the exact reflection.
                let v = |x: [f64; 3]| {
                    x.map(|c| crate::fixed::grid_of_f64(&cfg.vector, c).unwrap() as i64)
                };
                let fx = LocalFrame {
                    n: v(fr.n),
                    view: v(fr.view),
                    ..LocalFrame::default()
                };
                let mut sat = Saturations::default();
                let su_fx = unit.surface.surface_unbumped_fixed(&fx, &mut sat);
                assert_eq!(su_fx.normal, fx.n);
                assert_eq!((su_fx.dr_du, su_fx.dr_dv), ([0; 3], [0; 3]));
                let vf = &cfg.vector;
                let (n, w) = (fx.n.map(|x| vf.to_f64(x)), fx.view.map(|x| vf.to_f64(x)));
                let nv = n[0] * w[0] + n[1] * w[1] + n[2] * w[2];
                for i in 0..3 {
                    let exact = 2.0 * nv * n[i] - w[i];
                    assert!((vf.to_f64(su_fx.r[i]) - exact).abs() <= 0.5 * vf.ulp() + 1e-15);
                }
                let lf = unit.radiance.lighting_fixed(&lt, &mut sat);
                let hf = unit.highlight.highlight_fixed(
                    &frames,
                    &su_fx,
                    &fx,
                    &Cov::default(),
                    &lf,
                    &mut sat,
                );
                assert_eq!(sat.total(), 0);
                let bound = (s as f64 + 8.0) * cfg.shading.out.ulp()
                    + 4.0 * s as f64 * cfg.shading.cos.ulp()
                    + 16.0 * s as f64 * vf.ulp();
                let hf = cfg.shading.out.to_f64(hf);
                assert!((hf - h).abs() < bound, "{mode:?}: {hf} vs {h}");
            }
        }
    }

    #[test]
    fn roughness_widens_the_lobe_and_lowers_its_peak() {
        for mode in [RoughnessMode::Iso, RoughnessMode::Aniso] {
            let (unit, frames, cfg) = setup(mode);
            // At the mirror direction (h = n) the peak is the energy factor alone.
            let (fr, su, lt) = scene([0.2, 0.0, 1.0], [-0.2, 0.0, 1.0], 50);
            let k = Cov {
                k11: 0.01,
                k12: 0.0,
                k22: 0.01,
            };
            let peak = highlight_f64(&su, &fr, &k, &lt, mode);
            assert!(
                (peak - 1.0 / (1.0 + 50.0 * 0.01)).abs() < 1e-9,
                "{mode:?}: {peak}"
            );
            // 20° off the peak the rough lobe is brighter than the smooth one (it is wider).
            let (fr2, su2, lt2) = scene([1.19, 0.0, 1.0], [-0.176, 0.0, 1.0], 50);
            let rough = highlight_f64(&su2, &fr2, &k, &lt2, mode);
            let smooth = highlight_f64(&su2, &fr2, &Cov::default(), &lt2, mode);
            assert!(rough > smooth, "{mode:?}: {rough} vs {smooth}");
            for (f, s, l) in [(&fr, &su, &lt), (&fr2, &su2, &lt2)] {
                let want = highlight_f64(s, f, &k, l, mode);
                let got = fixed_of(&unit, &frames, &cfg, f, &k, l);
                assert!((got - want).abs() < 1e-3, "{mode:?}: {got} vs {want}");
            }
        }
    }
}
