//! The roughness pyramid (math.md, "The roughness pyramid"): bump vectors f = (f_u, f_v) with a
//! covariance K per texel, reduced over 2×2 children by
//! K = ¼·Σ K_c + ¼·Σ (f_c − f̄)(f_c − f̄)ᵀ, f̄ = ¼·Σ f_c,
//! stored as the lower-triangular factor D = [[d1, 0], [d2, d3]] (D·Dᵀ = K) or as the isotropic
//! √λmax, and blended by the law of total covariance wherever a filter mixes texels.
//!
//! The fixed kernels round once per stored value: the reduction sums the children's K and the
//! spread of their f around the *exact* mean f̄ in one wide integer sum, so a diagonal entry is a
//! rounding of a non-negative exact value and cannot go negative (LEAN-style moments M − f̄·f̄ᵀ at
//! 8 bits can: see [`lean_covariance_fixed`]). Every d is one exactly rounded square root of a
//! ratio of integer products ([`sqrt_ratio`]), so no divider and no cancellation are involved.
//! Saturations are counted in a plain `&mut u64` (the signal table has no roughness slots yet).

use super::words::Fields;
use crate::error::{KeyError, MapError};
use serde::{Deserialize, Serialize};

use crate::fixed::{div_round, rounding_error_ulps, Format};
use crate::units::sqrt::{isqrt, sqrt_fixed, sqrt_ratio};

/// A symmetric 2×2 covariance [[k11, k12], [k12, k22]].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Cov<T> {
    pub k11: T,
    pub k12: T,
    pub k22: T,
}

/// One pyramid texel: the mean bump vector and the covariance of the bumps under it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RoughTexel<T> {
    pub f: [T; 2],
    pub k: Cov<T>,
}

impl RoughTexel<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        f.nums(format_args!("{p}f"), "effects.roughness.bump", &mut self.f);
        f.num(
            format_args!("{p}k11"),
            "effects.roughness.cov",
            &mut self.k.k11,
        );
        f.num(
            format_args!("{p}k12"),
            "effects.roughness.cov",
            &mut self.k.k12,
        );
        f.num(
            format_args!("{p}k22"),
            "effects.roughness.cov",
            &mut self.k.k22,
        );
    }
}

/// The stored factor D = [[d1, 0], [d2, d3]], D·Dᵀ = K, with d1, d3 ≥ 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Factor<T> {
    pub d1: T,
    pub d2: T,
    pub d3: T,
    /// k11 ≈ 0: d1 = d2 = 0, d3 = √k22.
    pub fallback: bool,
}

impl Factor<f64> {
    /// K = D·Dᵀ.
    pub fn to_cov(&self) -> Cov<f64> {
        Cov {
            k11: self.d1 * self.d1,
            k12: self.d1 * self.d2,
            k22: self.d2 * self.d2 + self.d3 * self.d3,
        }
    }
}

/// One level of a pyramid, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct PyramidLevel<T> {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<T>,
}

/// Build every level from level 0 by `reduce` over 2×2 children. Dimensions must be powers of
/// two; a dimension that has reached 1 repeats its child (equal weights, so the reduction still
/// equals the covariance of the level-0 texels under the parent).
pub fn build_pyramid<T: Copy>(
    width: u32,
    height: u32,
    level0: &[T],
    mut reduce: impl FnMut(&[T; 4]) -> T,
) -> Result<Vec<PyramidLevel<T>>, MapError> {
    let map = "roughness pyramid";
    if !width.is_power_of_two() || !height.is_power_of_two() {
        return Err(MapError::NotPowerOfTwo { map, width, height });
    }
    if level0.len() != (width as usize) * (height as usize) {
        let given = level0.len();
        return Err(MapError::WrongLength {
            map,
            width,
            height,
            given,
        });
    }
    let mut levels = vec![PyramidLevel {
        width,
        height,
        texels: level0.to_vec(),
    }];
    while let Some(l) = levels.last().filter(|l| l.width > 1 || l.height > 1) {
        let (w, h) = ((l.width / 2).max(1), (l.height / 2).max(1));
        let at = |x: u32, y: u32| {
            l.texels[(y.min(l.height - 1) * l.width + x.min(l.width - 1)) as usize]
        };
        let mut texels = Vec::with_capacity((w * h) as usize);
        for y in 0..h {
            for x in 0..w {
                let (x0, y0) = (2 * x, 2 * y);
                texels.push(reduce(&[
                    at(x0, y0),
                    at(x0 + 1, y0),
                    at(x0, y0 + 1),
                    at(x0 + 1, y0 + 1),
                ]));
            }
        }
        levels.push(PyramidLevel {
            width: w,
            height: h,
            texels,
        });
    }
    Ok(levels)
}

// ---------------------------------------------------------------------------------------------
// Float reference
// ---------------------------------------------------------------------------------------------

/// The recursion on f64.
pub fn reduce_f64(c: &[RoughTexel<f64>; 4]) -> RoughTexel<f64> {
    let fu = 0.25 * c.iter().map(|t| t.f[0]).sum::<f64>();
    let fv = 0.25 * c.iter().map(|t| t.f[1]).sum::<f64>();
    let mut k: Cov<f64> = Cov::default();
    for t in c {
        let (du, dv) = (t.f[0] - fu, t.f[1] - fv);
        k.k11 += 0.25 * (t.k.k11 + du * du);
        k.k12 += 0.25 * (t.k.k12 + du * dv);
        k.k22 += 0.25 * (t.k.k22 + dv * dv);
    }
    RoughTexel { f: [fu, fv], k }
}

/// The float pyramid of a bump field (K = 0 at level 0).
pub fn pyramid_f64(
    width: u32,
    height: u32,
    bumps: &[[f64; 2]],
) -> Result<Vec<PyramidLevel<RoughTexel<f64>>>, MapError> {
    let level0: Vec<_> = bumps
        .iter()
        .map(|&f| RoughTexel {
            f,
            k: Cov::default(),
        })
        .collect();
    build_pyramid(width, height, &level0, reduce_f64)
}

/// The direct (population) covariance of a set of texels: the mean of their K plus the
/// covariance of their f, two-pass.
pub fn direct_covariance_f64(texels: &[RoughTexel<f64>]) -> RoughTexel<f64> {
    let n = texels.len().max(1) as f64;
    let fu = texels.iter().map(|t| t.f[0]).sum::<f64>() / n;
    let fv = texels.iter().map(|t| t.f[1]).sum::<f64>() / n;
    let mut k: Cov<f64> = Cov::default();
    for t in texels {
        let (du, dv) = (t.f[0] - fu, t.f[1] - fv);
        k.k11 += t.k.k11 + du * du;
        k.k12 += t.k.k12 + du * dv;
        k.k22 += t.k.k22 + dv * dv;
    }
    k.k11 /= n;
    k.k12 /= n;
    k.k22 /= n;
    RoughTexel { f: [fu, fv], k }
}

/// a·b − c·d with one rounding's worth of error (Kahan's fma algorithm).
#[inline]
pub fn diff_of_products(a: f64, b: f64, c: f64, d: f64) -> f64 {
    let w = c * d;
    let e = (-c).mul_add(d, w); // exact: w − c·d
    a.mul_add(b, -w) + e
}

/// det K by a careful difference of products.
pub fn det_f64(k: &Cov<f64>) -> f64 {
    diff_of_products(k.k11, k.k22, k.k12, k.k12)
}

/// D with D·Dᵀ = K: d1 = √k11, d2 = k12/d1, d3 = √(det K / k11) clamped at 0; when
/// k11 ≤ `k11_min` (or is not a number) the fallback d1 = d2 = 0, d3 = √k22. Never NaN for
/// finite input.
pub fn factor_f64(k: &Cov<f64>, k11_min: f64) -> Factor<f64> {
    // `!(a > b)` also catches NaN.
    if !(k.k11 > k11_min.max(0.0)) {
        return Factor {
            d1: 0.0,
            d2: 0.0,
            d3: k.k22.max(0.0).sqrt(),
            fallback: true,
        };
    }
    let d1 = k.k11.sqrt();
    let d2 = k.k12 / d1;
    let d3 = (det_f64(k).max(0.0) / k.k11).sqrt();
    Factor {
        d1,
        d2,
        d3,
        fallback: false,
    }
}

/// λmax = (k11 + k22)/2 + hypot((k11 − k22)/2, k12).
pub fn lambda_max_f64(k: &Cov<f64>) -> f64 {
    0.5 * (k.k11 + k.k22) + (0.5 * (k.k11 - k.k22)).hypot(k.k12)
}

/// λmin = det K / λmax (no cancellation), 0 when λmax = 0, clamped at 0.
pub fn lambda_min_f64(k: &Cov<f64>) -> f64 {
    let lmax = lambda_max_f64(k);
    if lmax > 0.0 {
        (det_f64(k) / lmax).max(0.0)
    } else {
        0.0
    }
}

/// The isotropic roughness √λmax.
pub fn sqrt_lambda_max_f64(k: &Cov<f64>) -> f64 {
    lambda_max_f64(k).max(0.0).sqrt()
}

/// Blend texels with weights by the law of total covariance: blend the means and the second
/// moments M = K + f·fᵀ, then K = M − f̄·f̄ᵀ. Weights need not sum to one.
pub fn blend_f64(items: &[(f64, RoughTexel<f64>)]) -> RoughTexel<f64> {
    let w: f64 = items.iter().map(|x| x.0).sum();
    if !(w > 0.0) {
        return RoughTexel::default();
    }
    let mut f = [0.0; 2];
    let mut m: Cov<f64> = Cov::default();
    for (wi, t) in items {
        f[0] += wi * t.f[0];
        f[1] += wi * t.f[1];
        m.k11 += wi * (t.k.k11 + t.f[0] * t.f[0]);
        m.k12 += wi * (t.k.k12 + t.f[0] * t.f[1]);
        m.k22 += wi * (t.k.k22 + t.f[1] * t.f[1]);
    }
    let f = [f[0] / w, f[1] / w];
    RoughTexel {
        f,
        k: Cov {
            k11: m.k11 / w - f[0] * f[0],
            k12: m.k12 / w - f[0] * f[1],
            k22: m.k22 / w - f[1] * f[1],
        },
    }
}

// ---------------------------------------------------------------------------------------------
// Fixed point
// ---------------------------------------------------------------------------------------------

/// Widths of the roughness pyramid and its factor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoughnessConfig {
    /// The bump vector components f_u, f_v (signed).
    pub bump: Format,
    /// k11, k12, k22 (signed: k12 may be negative).
    pub cov: Format,
    /// d1, d2, d3 and √λmax (signed: d2 may be negative).
    pub factor: Format,
    /// k11 below this raw value (at `cov`) takes the fallback d1 = d2 = 0, d3 = √k22.
    #[serde(default = "one")]
    pub k11_min_raw: i64,
}

fn one() -> i64 {
    1
}

impl Default for RoughnessConfig {
    fn default() -> Self {
        RoughnessConfig {
            bump: Format::new(1, 14, true),
            cov: Format::new(2, 24, true),
            factor: Format::new(2, 16, true),
            k11_min_raw: 1,
        }
    }
}

impl RoughnessConfig {
    pub fn validate(&self) -> Result<(), KeyError> {
        for (name, f) in [
            ("bump", &self.bump),
            ("cov", &self.cov),
            ("factor", &self.factor),
        ] {
            f.validate().map_err(|e| e.within(name))?;
            if !f.signed {
                return Err(KeyError::new(name, "must be signed"));
            }
        }
        if self.bump.magnitude_bits() > 40 {
            let bits = self.bump.magnitude_bits();
            let message =
                format!("int_bits + frac_bits = {bits} is out of range (expected 1..=40)");
            return Err(KeyError::new("bump", message));
        }
        Ok(())
    }
}

/// The right shift of every weight of a blend whose weights sum to `total`, so that the
/// shifted weights sum below 2^24 (the shifted-out bits truncated).
#[inline]
pub fn blend_weight_drop(total: u128) -> u32 {
    (128 - total.leading_zeros()).saturating_sub(24)
}

/// The one-pass sums of a blend on 64 bits: W = Σw, S = Σw·f, A = Σw·K, M = Σw·f·fᵀ, for
/// weights already shifted by [`blend_weight_drop`] and formats that bound the sums there
/// ([`RoughnessConfig::blend_sums_fit_i64`]). A fetch adds its texels as it visits them.
#[derive(Clone, Copy, Debug, Default)]
pub struct BlendSums {
    w: i64,
    s: [i64; 2],
    a: [i64; 3],
    m: [i64; 3],
}

impl BlendSums {
    #[inline]
    pub fn add(&mut self, wi: i64, t: &RoughTexel<i64>) {
        let [fu, fv] = t.f;
        self.w += wi;
        self.s[0] += wi * fu;
        self.s[1] += wi * fv;
        self.a[0] += wi * t.k.k11;
        self.a[1] += wi * t.k.k12;
        self.a[2] += wi * t.k.k22;
        self.m[0] += wi * (fu * fu);
        self.m[1] += wi * (fu * fv);
        self.m[2] += wi * (fv * fv);
    }

    #[allow(clippy::type_complexity)]
    fn widen(&self) -> (i128, [i128; 2], [i128; 3], [i128; 3]) {
        let wide = |x: [i64; 3]| x.map(|v| v as i128);
        (
            self.w as i128,
            [self.s[0] as i128, self.s[1] as i128],
            wide(self.a),
            wide(self.m),
        )
    }
}

/// x · 2^s (s may be negative: then rounded down), saturating at the i128 range.
#[inline]
pub(crate) fn shl_sat(x: i128, s: i64) -> i128 {
    if s <= 0 {
        return x >> (-s).min(127);
    }
    if x == 0 {
        return 0;
    }
    let room = (x.unsigned_abs().leading_zeros() as i64) - 2;
    if s > room {
        if x < 0 {
            i128::MIN
        } else {
            i128::MAX
        }
    } else {
        x << s
    }
}

/// num/den · 2^shift (num, den ≥ 0) as the pair handed to [`sqrt_ratio`], saturating.
#[inline]
pub(crate) fn scaled_ratio(num: u128, den: u128, shift: i64) -> (u128, u128) {
    if shift >= 0 {
        let s = shift as u32;
        if num != 0 && s >= num.leading_zeros() {
            (u128::MAX, den.max(1))
        } else {
            (num << s, den)
        }
    } else {
        let s = (-shift) as u32;
        if den != 0 && s >= den.leading_zeros() {
            // The ratio is below 2^−(127 − bits(num)): far below any ulp, but keep the sign
            // of nonzero-ness only through `num`.
            (num >> s.min(127), den)
        } else {
            (num, den << s)
        }
    }
}

impl RoughnessConfig {
    /// The recursion in fixed point: one rounding per stored value. The spread is summed around
    /// the exact mean ¼·Σ f_c (2 extra fraction bits), so four equal children give K = ΣK_c/4
    /// exactly (0 for K_c = 0) and diagonal entries are never negative for non-negative K_c.
    pub fn reduce_fixed(&self, c: &[RoughTexel<i64>; 4], sat: &mut u64) -> RoughTexel<i64> {
        let fb = self.bump.frac_bits as i64;
        let fk = self.cov.frac_bits as i64;
        let su: i128 = c.iter().map(|t| t.f[0] as i128).sum();
        let sv: i128 = c.iter().map(|t| t.f[1] as i128).sum();
        // X = 4·f_c − S at frac fb + 2; ¼·Σ δδᵀ = Σ X·Xᵀ at frac 2·fb + 6.
        let (mut x11, mut x12, mut x22) = (0i128, 0i128, 0i128);
        let (mut a11, mut a12, mut a22) = (0i128, 0i128, 0i128);
        for t in c {
            let xu = 4 * t.f[0] as i128 - su;
            let xv = 4 * t.f[1] as i128 - sv;
            x11 += xu * xu;
            x12 += xu * xv;
            x22 += xv * xv;
            a11 += t.k.k11 as i128;
            a12 += t.k.k12 as i128;
            a22 += t.k.k22 as i128;
        }
        // Common fraction F for the exact sum: ¼·ΣK_c is at frac fk + 2.
        let f_common = (2 * fb + 6).max(fk + 2);
        let to = |x: i128, a: i128, sat: &mut u64| {
            let v = shl_sat(x, f_common - 2 * fb - 6).saturating_add(shl_sat(a, f_common - fk - 2));
            self.cov.requantize(v, f_common as u32, sat)
        };
        RoughTexel {
            f: [
                self.bump.requantize(su, fb as u32 + 2, sat),
                self.bump.requantize(sv, fb as u32 + 2, sat),
            ],
            k: Cov {
                k11: to(x11, a11, sat),
                k12: to(x12, a12, sat),
                k22: to(x22, a22, sat),
            },
        }
    }

    /// The fixed pyramid of a level-0 field (f at `bump`, K at `cov`, e.g. 0).
    pub fn pyramid_fixed(
        &self,
        width: u32,
        height: u32,
        level0: &[RoughTexel<i64>],
        sat: &mut u64,
    ) -> Result<Vec<PyramidLevel<RoughTexel<i64>>>, MapError> {
        build_pyramid(width, height, level0, |c| self.reduce_fixed(c, sat))
    }

    /// D at the `factor` format, each d one exactly rounded square root:
    /// d1 = √k11, |d2| = √(k12²/k11) with k12's sign, d3 = √(max(det K, 0)/k11) where
    /// det K = k11·k22 − k12² is exact in integers. The fallback (k11 < `k11_min_raw`, or d1
    /// rounding to 0) gives d1 = d2 = 0, d3 = √k22. d1, d3 ≥ 0 always; a negative k22 in the
    /// fallback is clamped to 0 and counted.
    pub fn factor_fixed(&self, k: &Cov<i64>, sat: &mut u64) -> Factor<i64> {
        let fk = self.cov.frac_bits as i64;
        let fd = self.factor.frac_bits as i64;
        let r = self.factor.rounding;
        // result_raw = √(value · 2^(2·fd)), value at frac fk: scale by 2^(2·fd − fk).
        let shift = 2 * fd - fk;
        let fallback = |sat: &mut u64| Factor {
            d1: 0,
            d2: 0,
            d3: sqrt_fixed(k.k22 as i128, fk as u32, &self.factor, sat),
            fallback: true,
        };
        if k.k11 < self.k11_min_raw.max(1) {
            return fallback(sat);
        }
        let d1 = sqrt_fixed(k.k11 as i128, fk as u32, &self.factor, sat);
        if d1 == 0 {
            return fallback(sat);
        }
        let k11 = k.k11 as u128;
        let k12sq = (k.k12 as i128 * k.k12 as i128) as u128;
        let (n, d) = scaled_ratio(k12sq, k11, shift);
        let d2m = self.factor.fit(sqrt_ratio(n, d, r) as i128, sat);
        let d2 = if k.k12 < 0 { -d2m } else { d2m };
        let det = (k.k11 as i128 * k.k22 as i128 - k.k12 as i128 * k.k12 as i128).max(0) as u128;
        let (n, d) = scaled_ratio(det, k11, shift);
        let d3 = self.factor.fit(sqrt_ratio(n, d, r) as i128, sat);
        Factor {
            d1,
            d2,
            d3,
            fallback: false,
        }
    }

    /// √λmax at the `factor` format. The hypot is a floor square root with up to 16 guard bits
    /// below the cov resolution, so the result is within one rounding of the factor format plus
    /// a 2^−(fk+17)-sized perturbation of λmax.
    pub fn sqrt_lambda_max_fixed(&self, k: &Cov<i64>, sat: &mut u64) -> i64 {
        let fk = self.cov.frac_bits;
        let dd = k.k11 as i128 - k.k22 as i128;
        // H = (k11 − k22)² + 4·k12² at frac 2·fk; hypot = √H / 2 at frac fk.
        let h = (dd * dd) as u128 + 4 * (k.k12 as i128 * k.k12 as i128) as u128;
        let g = if h == 0 {
            16
        } else {
            (((h.leading_zeros() as i64) - 2) / 2).clamp(0, 16) as u32
        };
        // hypot at frac fk + 1 + g: √(H · 2^(2g)) at frac fk + g, halved.
        let hyp = isqrt(h << (2 * g)) as i128;
        let lmax = shl_sat(k.k11 as i128 + k.k22 as i128, g as i64) + hyp;
        sqrt_fixed(lmax.max(0), fk + 1 + g, &self.factor, sat)
    }

    /// Blend texels with non-negative integer weights (any scale; the sum W normalises) by the
    /// law of total covariance, as blended K plus the weighted spread of the f's:
    /// K = Σw·K/W + Σw·(W·f − S)(W·f − S)ᵀ/W³, S = Σw·f, each part one exactly rounded
    /// division, so a diagonal entry cannot go negative. Total weights beyond 2^24 are first
    /// scaled down (weights truncated). Allocates nothing.
    pub fn blend_fixed(&self, items: &[(u64, RoughTexel<i64>)], sat: &mut u64) -> RoughTexel<i64> {
        if let Some(t) = self.blend_fixed_one_pass(items, sat) {
            return t;
        }
        self.blend_fixed_two_pass(items, sat)
    }

    /// Whether the one-pass sums of any blend fit an i64: the weights sum below 2^24 after
    /// [`blend_weight_drop`], so Σw·f² < 2^(24 + 2·bump bits) and Σw·k < 2^(24 + cov bits).
    #[inline]
    pub fn blend_sums_fit_i64(&self) -> bool {
        24 + 2 * self.bump.magnitude_bits() <= 62 && 24 + self.cov.magnitude_bits() <= 62
    }

    /// The blend of the texels summed into `sums` (weights already shifted by
    /// [`blend_weight_drop`]; only when [`Self::blend_sums_fit_i64`]): the same integers as
    /// [`Self::blend_fixed`] over those texels.
    pub fn blend_from_sums(&self, sums: &BlendSums, sat: &mut u64) -> RoughTexel<i64> {
        let (w, s, a, m) = sums.widen();
        // With the sums in i64 range the spread W·(W·M − S·Sᵀ) stays below 2^110 (each entry
        // of W·M − S·Sᵀ is at most W·M_ii < 2^86 in magnitude, W < 2^24), so the checked
        // products cannot fail; were they to, the covariance saturates, counted.
        self.blend_spread(w, s, a, m, sat).unwrap_or_else(|| {
            *sat += 1;
            RoughTexel {
                f: s.map(|si| self.bump.fit(div_round(si, w, self.bump.rounding), sat)),
                k: Cov {
                    k11: self.cov.max_raw(),
                    k12: 0,
                    k22: self.cov.max_raw(),
                },
            }
        })
    }

    /// The same blend in one pass, by the exact integer identity
    /// Σw·(W·f − S)(W·f − S)ᵀ = W·(W·Σw·f·fᵀ − S·Sᵀ): integers do not cancel, so the result is
    /// bit for bit the two-pass one. `None` when a product would overflow an i128 (very wide
    /// bump formats); then the two-pass form with its saturating sums runs.
    fn blend_fixed_one_pass(
        &self,
        items: &[(u64, RoughTexel<i64>)],
        sat: &mut u64,
    ) -> Option<RoughTexel<i64>> {
        let total: u128 = items.iter().map(|x| x.0 as u128).sum();
        let drop = blend_weight_drop(total);
        if let Some((w, s, a, m)) = self.blend_sums_i64(items, drop) {
            return self.blend_spread(w, s, a, m, sat);
        }
        let w_of = |w: u64| (w >> drop.min(63)) as i128;
        let mut w = 0i128;
        let mut s = [0i128; 2];
        let mut a = [0i128; 3];
        let mut m = [0i128; 3];
        for (wi, t) in items {
            let wi = w_of(*wi);
            let (fu, fv) = (t.f[0] as i128, t.f[1] as i128);
            w += wi;
            s[0] += wi * fu;
            s[1] += wi * fv;
            a[0] = a[0].checked_add(wi.checked_mul(t.k.k11 as i128)?)?;
            a[1] = a[1].checked_add(wi.checked_mul(t.k.k12 as i128)?)?;
            a[2] = a[2].checked_add(wi.checked_mul(t.k.k22 as i128)?)?;
            m[0] = m[0].checked_add((fu * fu).checked_mul(wi)?)?;
            m[1] = m[1].checked_add((fu * fv).checked_mul(wi)?)?;
            m[2] = m[2].checked_add((fv * fv).checked_mul(wi)?)?;
        }
        self.blend_spread(w, s, a, m, sat)
    }

    /// The one-pass sums in i64, when the formats bound them there: the weights sum below 2^24
    /// after `drop`, so Σw·f² < 2^(24 + 2·bump bits) and Σw·k < 2^(24 + cov bits). The same
    /// integers as the i128 loop, with one-word products and no overflow checks.
    #[inline]
    #[allow(clippy::type_complexity)]
    fn blend_sums_i64(
        &self,
        items: &[(u64, RoughTexel<i64>)],
        drop: u32,
    ) -> Option<(i128, [i128; 2], [i128; 3], [i128; 3])> {
        if !self.blend_sums_fit_i64() {
            return None;
        }
        let drop = drop.min(63);
        let mut sums = BlendSums::default();
        for (wi, t) in items {
            sums.add((*wi >> drop) as i64, t);
        }
        Some(sums.widen())
    }

    /// B = W·(W·M − S·Sᵀ) from the one-pass sums, then the rounded mean and covariance.
    fn blend_spread(
        &self,
        w: i128,
        s: [i128; 2],
        a: [i128; 3],
        m: [i128; 3],
        sat: &mut u64,
    ) -> Option<RoughTexel<i64>> {
        if w == 0 {
            return Some(RoughTexel::default());
        }
        let spread = |mi: i128, si: i128, sj: i128| -> Option<i128> {
            w.checked_mul(w.checked_mul(mi)?.checked_sub(si.checked_mul(sj)?)?)
        };
        let b = [
            spread(m[0], s[0], s[0])?,
            spread(m[1], s[0], s[1])?,
            spread(m[2], s[1], s[1])?,
        ];
        Some(self.blend_finish(w, s, a, b, sat))
    }

    /// The blend's two-pass form (saturating): the spread summed around the exact mean.
    fn blend_fixed_two_pass(
        &self,
        items: &[(u64, RoughTexel<i64>)],
        sat: &mut u64,
    ) -> RoughTexel<i64> {
        let total: u128 = items.iter().map(|x| x.0 as u128).sum();
        let drop = blend_weight_drop(total);
        let w_of = |w: u64| (w >> drop.min(63)) as i128;
        let w: i128 = items.iter().map(|x| w_of(x.0)).sum();
        if w == 0 {
            return RoughTexel::default();
        }
        let mut s = [0i128; 2];
        let mut a = [0i128; 3];
        for (wi, t) in items {
            let wi = w_of(*wi);
            s[0] += wi * t.f[0] as i128;
            s[1] += wi * t.f[1] as i128;
            a[0] = a[0].saturating_add(wi * t.k.k11 as i128);
            a[1] = a[1].saturating_add(wi * t.k.k12 as i128);
            a[2] = a[2].saturating_add(wi * t.k.k22 as i128);
        }
        let mut b = [0i128; 3];
        for (wi, t) in items {
            let wi = w_of(*wi);
            let xu = w * t.f[0] as i128 - s[0];
            let xv = w * t.f[1] as i128 - s[1];
            b[0] = b[0].saturating_add((xu * xu).saturating_mul(wi));
            b[1] = b[1].saturating_add((xu * xv).saturating_mul(wi));
            b[2] = b[2].saturating_add((xv * xv).saturating_mul(wi));
        }
        self.blend_finish(w, s, a, b, sat)
    }

    /// Mean S/W, K = A/W + B/W³, each part one exactly rounded division.
    fn blend_finish(
        &self,
        w: i128,
        s: [i128; 2],
        a: [i128; 3],
        b: [i128; 3],
        sat: &mut u64,
    ) -> RoughTexel<i64> {
        let fb = self.bump.frac_bits as i64;
        let fk = self.cov.frac_bits as i64;
        let (rb, rk) = (self.bump.rounding, self.cov.rounding);
        let w3 = w * w * w;
        // B/W³ at frac 2·fb, brought to frac fk.
        let (num_shift, den_shift) = if fk >= 2 * fb {
            (fk - 2 * fb, 0)
        } else {
            (0, 2 * fb - fk)
        };
        let den = shl_sat(w3, den_shift);
        let part = |ai: i128, bi: i128, sat: &mut u64| {
            let kp = self.cov.fit(div_round(ai, w, rk), sat);
            let sp = self
                .cov
                .fit(div_round(shl_sat(bi, num_shift), den, rk), sat);
            self.cov.fit(kp as i128 + sp as i128, sat)
        };
        RoughTexel {
            f: [
                self.bump.fit(div_round(s[0], w, rb), sat),
                self.bump.fit(div_round(s[1], w, rb), sat),
            ],
            k: Cov {
                k11: part(a[0], b[0], sat),
                k12: part(a[1], b[1], sat),
                k22: part(a[2], b[2], sat),
            },
        }
    }

    /// Bound on |K_fixed − K_direct| per entry at pyramid level `level`, where K_direct is the
    /// exact covariance of the stored level-0 texels under the texel (with K = 0 at level 0) and
    /// `range` bounds the spread max − min of each f component over the field. Each level adds
    /// one K rounding e_k and one mean rounding e_b; the children's mean errors μ (≤ (l−1)·e_b)
    /// perturb the spread by at most 4·range·μ + 4·μ²:
    /// E_l = E_{l−1} + e_k + 4·range·μ_{l−1} + 4·μ_{l−1}², μ_l = μ_{l−1} + e_b.
    pub fn pyramid_bound(&self, level: u32, range: f64) -> f64 {
        let e_k = rounding_error_ulps(self.cov.rounding) * self.cov.ulp();
        let e_b = rounding_error_ulps(self.bump.rounding) * self.bump.ulp();
        let (mut e, mut mu) = (0.0f64, 0.0f64);
        for _ in 0..level {
            e += e_k + 4.0 * range * mu + 4.0 * mu * mu;
            mu += e_b;
        }
        e
    }

    pub fn cov_to_f64(&self, k: &Cov<i64>) -> Cov<f64> {
        Cov {
            k11: self.cov.to_f64(k.k11),
            k12: self.cov.to_f64(k.k12),
            k22: self.cov.to_f64(k.k22),
        }
    }

    pub fn texel_to_f64(&self, t: &RoughTexel<i64>) -> RoughTexel<f64> {
        RoughTexel {
            f: [self.bump.to_f64(t.f[0]), self.bump.to_f64(t.f[1])],
            k: self.cov_to_f64(&t.k),
        }
    }

    pub fn factor_to_f64(&self, d: &Factor<i64>) -> Factor<f64> {
        Factor {
            d1: self.factor.to_f64(d.d1),
            d2: self.factor.to_f64(d.d2),
            d3: self.factor.to_f64(d.d3),
            fallback: d.fallback,
        }
    }
}

/// For comparison only: LEAN-style moments over four children. Each child stores its second
/// moments M_c = f_c·f_cᵀ rounded to `moment` (as a LEAN map does); the parent's covariance is
/// M̄ − f̄·f̄ᵀ with M̄, f̄ exact averages, rounded once to `moment`. The difference cancels, and the
/// stored moments' rounding can leave it negative.
pub fn lean_covariance_fixed(
    bump: &Format,
    moment: &Format,
    children: &[[i64; 2]; 4],
    sat: &mut u64,
) -> Cov<i64> {
    let fb = bump.frac_bits;
    let fm = moment.frac_bits;
    let m = |a: i64, b: i64, sat: &mut u64| moment.requantize(a as i128 * b as i128, 2 * fb, sat);
    let mut msum = [0i128; 3];
    let mut s = [0i128; 2];
    for c in children {
        msum[0] += m(c[0], c[0], sat) as i128;
        msum[1] += m(c[0], c[1], sat) as i128;
        msum[2] += m(c[1], c[1], sat) as i128;
        s[0] += c[0] as i128;
        s[1] += c[1] as i128;
    }
    // M̄ at frac fm + 2, f̄·f̄ᵀ = S·Sᵀ/16 at frac 2·fb + 4; common frac F.
    let f = (fm as i64 + 2).max(2 * fb as i64 + 4);
    let k = |mi: i128, p: i128, sat: &mut u64| {
        let v = shl_sat(mi, f - fm as i64 - 2) - shl_sat(p, f - 2 * fb as i64 - 4);
        moment.requantize(v, f as u32, sat)
    };
    Cov {
        k11: k(msum[0], s[0] * s[0], sat),
        k12: k(msum[1], s[0] * s[1], sat),
        k22: k(msum[2], s[1] * s[1], sat),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixed::Rounding;
    use proptest::prelude::*;

    use crate::test_support::seeded_runner as runner;

    fn cov(k11: f64, k12: f64, k22: f64) -> Cov<f64> {
        Cov { k11, k12, k22 }
    }

    fn to_raw(cfg: &RoughnessConfig, k: &Cov<f64>) -> Cov<i64> {
        let q = |x: f64| (x * (cfg.cov.frac_bits as f64).exp2()).round() as i64;
        Cov {
            k11: q(k.k11),
            k12: q(k.k12),
            k22: q(k.k22),
        }
    }

    fn bump_raw(cfg: &RoughnessConfig, x: f64) -> i64 {
        (x * (cfg.bump.frac_bits as f64).exp2()).round() as i64
    }

    fn texel(f: [f64; 2]) -> RoughTexel<f64> {
        RoughTexel {
            f,
            k: Cov::default(),
        }
    }

    #[test]
    fn case_12_factor_and_lambda() {
        let k = cov(4.0, 2.0, 2.0);
        let d = factor_f64(&k, 0.0);
        assert_eq!((d.d1, d.d2, d.d3, d.fallback), (2.0, 1.0, 1.0, false));
        let s = sqrt_lambda_max_f64(&k);
        assert!((s - (3.0 + 5f64.sqrt()).sqrt()).abs() < 1e-15);
        assert!((s - 2.288).abs() < 5e-4);
        // Fixed: the factor is exact; √λmax within one factor rounding (+ the guard bits).
        let cfg = RoughnessConfig {
            cov: Format::new(4, 20, true),
            factor: Format::new(3, 16, true),
            ..Default::default()
        };
        let mut sat = 0;
        let kr = to_raw(&cfg, &k);
        let df = cfg.factor_fixed(&kr, &mut sat);
        let one = 1i64 << 16;
        assert_eq!((df.d1, df.d2, df.d3), (2 * one, one, one));
        let sf = cfg.factor.to_f64(cfg.sqrt_lambda_max_fixed(&kr, &mut sat));
        assert!((sf - s).abs() <= 0.5 * cfg.factor.ulp() + 1e-6);
        assert_eq!(sat, 0);
    }

    #[test]
    fn case_13_near_singular() {
        let k = cov(1e-8, 1e-4, 1.0 + 1e-9);
        let d = factor_f64(&k, 0.0);
        assert!(!d.fallback);
        assert!((d.d3 - 3.162e-5).abs() < 1e-8, "d3 = {}", d.d3);
        assert!((d.d3 - 1e-9f64.sqrt()).abs() < 1e-12);
        // Fixed at several widths (narrower than the problem needs): ≥ 0, never NaN (integers),
        // each a valid factor.
        for (cf, df) in [
            (8u32, 6u32),
            (16, 8),
            (20, 12),
            (30, 16),
            (40, 24),
            (56, 28),
        ] {
            let cfg = RoughnessConfig {
                cov: Format::new(2, cf, true),
                factor: Format::new(2, df, true),
                ..Default::default()
            };
            let mut sat = 0;
            let f = cfg.factor_fixed(&to_raw(&cfg, &k), &mut sat);
            assert!(f.d1 >= 0 && f.d3 >= 0, "cov frac {cf}: {f:?}");
            let ff = cfg.factor_to_f64(&f);
            let kk = ff.to_cov();
            assert!(kk.k11.is_finite() && kk.k22.is_finite());
            // Each d is one rounding of the factor of the *stored* K. At these widths the
            // stored K is no longer positive definite (k11's quantisation moves k11·k22 by far
            // more than det K = 1e−17), so d3 clamps to 0 there: narrow paths lose d3, never
            // produce a negative or NaN.
            let ks = cfg.cov_to_f64(&to_raw(&cfg, &k));
            let d = factor_f64(&ks, 0.0);
            let e = 0.5 * cfg.factor.ulp() * (1.0 + 1e-9) + 1e-12;
            if !d.fallback {
                assert!((ff.d1 - d.d1).abs() <= e, "{cf}: {ff:?} vs {d:?}");
                assert!(
                    (ff.d2 - d.d2).abs() <= e + 1e-9 * d.d2.abs(),
                    "{cf}: {ff:?} vs {d:?}"
                );
                assert!((ff.d3 - d.d3).abs() <= e + 1e-6, "{cf}: {ff:?} vs {d:?}");
            } else {
                assert!(ff.fallback && ff.d1 == 0.0 && (ff.d3 - ks.k22.sqrt()).abs() <= e);
            }
            let sl = cfg.sqrt_lambda_max_fixed(&to_raw(&cfg, &k), &mut sat);
            assert!(sl >= 0);
            assert_eq!(sat, 0);
        }
    }

    #[test]
    fn case_14_zero_and_rank_one() {
        for k in [cov(0.0, 0.0, 0.0), cov(1.0, 1.0, 1.0)] {
            let d = factor_f64(&k, 0.0);
            assert_eq!(d.d3, 0.0);
            assert_eq!(lambda_min_f64(&k), 0.0);
            assert!(d.d1.is_finite() && d.d2.is_finite());
            let cfg = RoughnessConfig::default();
            let mut sat = 0;
            let f = cfg.factor_fixed(&to_raw(&cfg, &k), &mut sat);
            assert_eq!(f.d3, 0);
            assert_eq!(sat, 0);
        }
        assert!(factor_f64(&cov(0.0, 0.0, 0.0), 0.0).fallback);
        let d = factor_f64(&cov(1.0, 1.0, 1.0), 0.0);
        assert_eq!((d.d1, d.d2), (1.0, 1.0));
        assert_eq!(sqrt_lambda_max_f64(&cov(1.0, 1.0, 1.0)), 2f64.sqrt());
    }

    #[test]
    fn case_15_cross_children() {
        let fs = [[0.1, 0.0], [-0.1, 0.0], [0.0, 0.2], [0.0, -0.2]];
        let c = fs.map(texel);
        let r = reduce_f64(&c);
        let d = direct_covariance_f64(&c);
        for k in [r.k, d.k] {
            assert!((k.k11 - 0.005).abs() < 1e-17 && (k.k22 - 0.02).abs() < 1e-17);
            assert_eq!(k.k12, 0.0);
        }
        // Fixed: one rounding of the exact spread of the stored children.
        let cfg = RoughnessConfig::default();
        let mut sat = 0;
        let cf = fs.map(|f| RoughTexel {
            f: [bump_raw(&cfg, f[0]), bump_raw(&cfg, f[1])],
            k: Cov::default(),
        });
        let rf = cfg.reduce_fixed(&cf, &mut sat);
        let exact = direct_covariance_f64(&cf.map(|t| cfg.texel_to_f64(&t)));
        let kf = cfg.cov_to_f64(&rf.k);
        let e = 0.5 * cfg.cov.ulp() + 1e-15;
        assert!((kf.k11 - exact.k.k11).abs() <= e && (kf.k22 - exact.k.k22).abs() <= e);
        assert_eq!(rf.k.k12, 0);
        assert!((kf.k11 - 0.005).abs() < 1e-4 && (kf.k22 - 0.02).abs() < 1e-4);
        assert_eq!(rf.f, [0, 0]);
        assert_eq!(sat, 0);
    }

    #[test]
    fn case_16_equal_children_exact_zero() {
        let r = reduce_f64(&[texel([0.9, 0.9]); 4]);
        assert_eq!(r.k, Cov::default());
        for bits in [4u32, 8, 14, 30] {
            for rounding in [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven] {
                let cfg = RoughnessConfig {
                    bump: Format::new(1, bits, true).with_rounding(rounding),
                    cov: Format::new(2, bits, true).with_rounding(rounding),
                    ..Default::default()
                };
                let t = RoughTexel {
                    f: [bump_raw(&cfg, 0.9); 2],
                    k: Cov::default(),
                };
                let mut sat = 0;
                let r = cfg.reduce_fixed(&[t; 4], &mut sat);
                assert_eq!(r.k, Cov::default(), "{bits} bits, {rounding:?}");
                assert_eq!(r.f, t.f);
                let b = cfg.blend_fixed(&[(3, t), (5, t), (7, t), (1, t)], &mut sat);
                assert_eq!(b.k, Cov::default());
                assert_eq!(sat, 0);
            }
        }
        // LEAN-style moments at 8 bits: M = f² stored truncated (206/256 for f = 230/256) is
        // below f̄² = 0.80719…, so M − f̄·f̄ᵀ is negative. With nearest rounding it still goes
        // negative for f = 231/256 (f² = 208.44/256 stores as 208).
        let mut sat = 0;
        let b8 = Format::new(1, 8, true);
        let f = (0.9f64 * 256.0).round() as i64;
        let m8 = Format::new(1, 8, true).with_rounding(Rounding::Truncate);
        let k = lean_covariance_fixed(&b8, &m8, &[[f, f]; 4], &mut sat);
        assert!(k.k11 < 0 && k.k22 < 0, "{k:?}");
        // With nearest rounding everywhere the deficit is under ½ ulp of the 8-bit moment and
        // rounds to 0 (f = 231/256: −0.44 ulp): the cancellation is still there, only hidden.
        let m8n = Format::new(1, 8, true);
        let k = lean_covariance_fixed(&b8, &m8n, &[[231, 231]; 4], &mut sat);
        assert!(k.k11 <= 0, "{k:?}");
        assert_eq!(sat, 0);
        // The recursion at the same 8 bits cannot.
        let cfg = RoughnessConfig {
            bump: b8,
            cov: m8,
            ..Default::default()
        };
        let t = RoughTexel {
            f: [231, 231],
            k: Cov::default(),
        };
        assert_eq!(cfg.reduce_fixed(&[t; 4], &mut sat).k, Cov::default());
    }

    fn bump_field(seed: u64, n: usize) -> Vec<[f64; 2]> {
        let mut x = seed | 1;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        (0..n * n).map(|_| [0.9 * next(), 0.9 * next()]).collect()
    }

    fn block(level0: &[RoughTexel<f64>], n: u32, l: u32, x: u32, y: u32) -> Vec<RoughTexel<f64>> {
        let s = 1 << l;
        let mut v = Vec::new();
        for j in 0..s {
            for i in 0..s {
                v.push(level0[((y * s + j) * n + x * s + i) as usize]);
            }
        }
        v
    }

    #[test]
    fn recursion_equals_direct_covariance_float() {
        let n = 16u32;
        for seed in [1u64, 2, 3] {
            let field = bump_field(seed, n as usize);
            let p = pyramid_f64(n, n, &field).unwrap();
            assert_eq!(p.len(), 5);
            for (l, level) in p.iter().enumerate() {
                for y in 0..level.height {
                    for x in 0..level.width {
                        let t = level.texels[(y * level.width + x) as usize];
                        let d = direct_covariance_f64(&block(&p[0].texels, n, l as u32, x, y));
                        let scale = d.k.k11 + d.k.k22 + 1e-300;
                        for (a, b) in [
                            (t.k.k11, d.k.k11),
                            (t.k.k12, d.k.k12),
                            (t.k.k22, d.k.k22),
                            (t.f[0], d.f[0]),
                            (t.f[1], d.f[1]),
                        ] {
                            assert!((a - b).abs() <= 1e-12 * scale, "level {l}: {a} vs {b}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn recursion_equals_direct_covariance_fixed_within_bound() {
        let n = 16u32;
        for (seed, fb, fk, r) in [
            (7u64, 14u32, 24u32, Rounding::HalfEven),
            (8, 8, 12, Rounding::Truncate),
            (9, 6, 10, Rounding::HalfUp),
        ] {
            let cfg = RoughnessConfig {
                bump: Format::new(1, fb, true).with_rounding(r),
                cov: Format::new(2, fk, true).with_rounding(r),
                ..Default::default()
            };
            let field = bump_field(seed, n as usize);
            let level0: Vec<_> = field
                .iter()
                .map(|f| RoughTexel {
                    f: [bump_raw(&cfg, f[0]), bump_raw(&cfg, f[1])],
                    k: Cov::default(),
                })
                .collect();
            let mut sat = 0;
            let p = cfg.pyramid_fixed(n, n, &level0, &mut sat).unwrap();
            assert_eq!(sat, 0);
            let l0f: Vec<_> = level0.iter().map(|t| cfg.texel_to_f64(t)).collect();
            let range = 1.8;
            for (l, level) in p.iter().enumerate() {
                let bound = cfg.pyramid_bound(l as u32, range);
                for y in 0..level.height {
                    for x in 0..level.width {
                        let t = cfg.texel_to_f64(&level.texels[(y * level.width + x) as usize]);
                        let d = direct_covariance_f64(&block(&l0f, n, l as u32, x, y));
                        assert!(t.k.k11 >= 0.0 && t.k.k22 >= 0.0);
                        for (a, b) in [(t.k.k11, d.k.k11), (t.k.k12, d.k.k12), (t.k.k22, d.k.k22)] {
                            assert!(
                                (a - b).abs() <= bound + 1e-12,
                                "{fb}/{fk} level {l}: {a} vs {b}, bound {bound}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn one_wide_dimension_pyramid() {
        let field = bump_field(4, 4);
        let p = pyramid_f64(16, 1, &field[..16]).unwrap();
        assert_eq!(p.len(), 5);
        let d = direct_covariance_f64(&p[0].texels);
        let t = p[4].texels[0];
        assert!((t.k.k11 - d.k.k11).abs() < 1e-12 && (t.k.k22 - d.k.k22).abs() < 1e-12);
        assert!(pyramid_f64(3, 4, &field[..12]).is_err());
    }

    #[test]
    fn one_pass_blend_equals_two_pass_bit_for_bit() {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for fb in [6u32, 14, 24] {
            let cfg = RoughnessConfig {
                bump: Format::new(1, fb, true),
                ..RoughnessConfig::default()
            };
            let mut sat = 0;
            for _ in 0..500 {
                let n = 1 + (next() % 40) as usize;
                let items: Vec<(u64, RoughTexel<i64>)> = (0..n)
                    .map(|_| {
                        let f = |r: u64| (r % (1 << (fb + 1))) as i64 - (1 << fb);
                        let k = |r: u64| (r % (1 << 20)) as i64;
                        (
                            next() % (1 << 28),
                            RoughTexel {
                                f: [f(next()), f(next())],
                                k: Cov {
                                    k11: k(next()),
                                    k12: k(next()) - (1 << 19),
                                    k22: k(next()),
                                },
                            },
                        )
                    })
                    .collect();
                let one = cfg
                    .blend_fixed_one_pass(&items, &mut sat)
                    .expect("no overflow here");
                let two = cfg.blend_fixed_two_pass(&items, &mut sat);
                assert_eq!(one, two);
            }
        }
    }

    #[test]
    fn blend_total_covariance() {
        runner(41, 200)
            .run(
                &proptest::collection::vec(
                    (
                        1u64..1000,
                        -0.9f64..0.9,
                        -0.9f64..0.9,
                        0.0f64..0.05,
                        0.0f64..0.05,
                        -1.0f64..1.0,
                    ),
                    1..9,
                ),
                |items| {
                    let cfg = RoughnessConfig::default();
                    let fl: Vec<(f64, RoughTexel<f64>)> = items
                        .iter()
                        .map(|&(w, fu, fv, a, b, c)| {
                            let k12 = c * (a * b).sqrt();
                            (
                                w as f64,
                                RoughTexel {
                                    f: [fu, fv],
                                    k: cov(a, k12, b),
                                },
                            )
                        })
                        .collect();
                    let fx: Vec<(u64, RoughTexel<i64>)> = fl
                        .iter()
                        .map(|(w, t)| {
                            (
                                *w as u64,
                                RoughTexel {
                                    f: [bump_raw(&cfg, t.f[0]), bump_raw(&cfg, t.f[1])],
                                    k: to_raw(&cfg, &t.k),
                                },
                            )
                        })
                        .collect();
                    // Float: moments form equals blended K + weighted spread.
                    let b = blend_f64(&fl);
                    let w: f64 = fl.iter().map(|x| x.0).sum();
                    let mut k11 = 0.0;
                    for (wi, t) in &fl {
                        k11 += wi * (t.k.k11 + (t.f[0] - b.f[0]).powi(2)) / w;
                    }
                    prop_assert!((b.k.k11 - k11).abs() < 1e-12);
                    // Fixed: within two cov roundings of the exact blend of the stored values.
                    let mut sat = 0;
                    let bf = cfg.blend_fixed(&fx, &mut sat);
                    prop_assert_eq!(sat, 0);
                    let exact = blend_f64(
                        &fx.iter()
                            .map(|(w, t)| (*w as f64, cfg.texel_to_f64(t)))
                            .collect::<Vec<_>>(),
                    );
                    let got = cfg.cov_to_f64(&bf.k);
                    prop_assert!(bf.k.k11 >= 0 && bf.k.k22 >= 0);
                    let e = cfg.cov.ulp() + 1e-12;
                    prop_assert!((got.k11 - exact.k.k11).abs() <= e);
                    prop_assert!((got.k12 - exact.k.k12).abs() <= e);
                    prop_assert!((got.k22 - exact.k.k22).abs() <= e);
                    let ef = 0.5 * cfg.bump.ulp() + 1e-12;
                    prop_assert!((cfg.bump.to_f64(bf.f[0]) - exact.f[0]).abs() <= ef);
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn factor_fixed_matches_float_random() {
        runner(42, 1000)
            .run(&(0.0f64..2.0, 0.0f64..2.0, -1.0f64..1.0), |(a, b, c)| {
                let cfg = RoughnessConfig::default();
                let kr = to_raw(&cfg, &cov(a, c * (a * b).sqrt(), b));
                let mut sat = 0;
                let f = cfg.factor_fixed(&kr, &mut sat);
                prop_assert_eq!(sat, 0);
                prop_assert!(f.d1 >= 0 && f.d3 >= 0);
                let d = factor_f64(&cfg.cov_to_f64(&kr), 0.0);
                let ff = cfg.factor_to_f64(&f);
                // Each d one rounding of the exact value of the stored K.
                let e = 0.5 * cfg.factor.ulp() * (1.0 + 1e-9) + 1e-12;
                prop_assert!((ff.d1 - d.d1).abs() <= e);
                if d.d1 > 1e-3 {
                    prop_assert!((ff.d2 - d.d2).abs() <= e + 1e-9 * d.d2.abs());
                    prop_assert!((ff.d3 - d.d3).abs() <= e + 1e-6);
                }
                Ok(())
            })
            .unwrap();
    }

    #[test]
    fn extreme_widths_never_panic() {
        for (b, k, d) in [(1u32, 1u32, 1u32), (39, 60, 60), (1, 60, 1), (20, 2, 60)] {
            let cfg = RoughnessConfig {
                bump: Format::new(1, b, true),
                cov: Format::new(2, k, true),
                factor: Format::new(2, d, true),
                k11_min_raw: 1,
            };
            cfg.validate().unwrap();
            let mut sat = 0;
            let t = RoughTexel {
                f: [cfg.bump.max_raw(), cfg.bump.min_raw()],
                k: Cov {
                    k11: cfg.cov.max_raw(),
                    k12: cfg.cov.min_raw(),
                    k22: cfg.cov.max_raw(),
                },
            };
            let z = RoughTexel::default();
            let r = cfg.reduce_fixed(&[t, z, t, z], &mut sat);
            let _ = cfg.factor_fixed(&r.k, &mut sat);
            let _ = cfg.factor_fixed(&t.k, &mut sat);
            let _ = cfg.sqrt_lambda_max_fixed(&t.k, &mut sat);
            let _ = cfg.blend_fixed(&[(u64::MAX, t), (u64::MAX, z)], &mut sat);
        }
    }
}
