//! Blinn-Phong shading with roughness (math.md, "Shading with roughness"). The half vector h is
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

use serde::{Deserialize, Serialize};

use super::roughness::Cov;
use crate::fixed::{div_round, Format};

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
    pub fn validate(&self) -> Result<(), String> {
        for (name, f) in [
            ("cos", &self.cos),
            ("lambda2", &self.lambda2),
            ("out", &self.out),
        ] {
            f.validate().map_err(|e| format!("shading.{name}: {e}"))?;
        }
        if self.cos.frac_bits > 30 || self.lambda2.magnitude_bits() > 32 || self.out.frac_bits > 32
        {
            return Err(
                "shading: expected cos.frac_bits ≤ 30, lambda2 int_bits + frac_bits ≤ 32, \
                 out.frac_bits ≤ 32"
                    .into(),
            );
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
            .fit(div_round(num << fo, den, self.out.rounding), sat)
    }

    /// The energy factor 1/λ² at `out` (λ² ≥ 1 by construction of the default scale).
    pub fn energy_fixed(&self, lambda2: i64, sat: &mut u64) -> i64 {
        if lambda2 <= 0 {
            return self.out.fit(i128::MAX, sat);
        }
        let (fl, fo) = (self.lambda2.frac_bits, self.out.frac_bits);
        self.out.fit(
            div_round(1i128 << (fl + fo), lambda2 as i128, self.out.rounding),
            sat,
        )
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
        assert_eq!(cfg.energy_fixed(l2, &mut sat), (1 << 20) / 5 + 0);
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
