//! Reciprocal square root unit, and the normaliser built on it: v/|v| as each component times
//! an estimate of 1/|v|, as hardware normalises (one square sum, one 1/√ unit, three
//! multipliers) instead of the exactly rounded √ ratios of [`super::vector::normalize`].
//!
//! The unit normalises |v|² = m·2^e by its leading one (e even, m in [1, 4)), looks up a seed
//! of 1/√m in a table indexed by the exponent's parity and the top `lut_bits − 1` mantissa bits
//! (the entry is 1/√ of the interval's midpoint, rounded to nearest), refines it by
//! Newton–Raphson steps y ← y·(3 − m·y²)/2 at `work_frac_bits` (each step about squares the
//! relative error: ε ← 3ε²/2 + ε³/2, plus the truncations), and shifts back by −e/2.
//! The table is built with integer arithmetic (exactly rounded square-root ratios).

use serde::{Deserialize, Serialize};

use super::requantize_exp;
use super::sqrt::sqrt_ratio;
use super::vector::IVec3;
use crate::error::KeyError;
use crate::fixed::{leading_one, Format, Rounding};

/// How a unit vector is normalised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalizeMethod {
    /// Every component one exactly rounded √(v_i²/|v|²) (no hardware builds this; the
    /// reference-grade unit).
    #[default]
    Exact,
    /// Each component times 1/|v| from a seed table and Newton steps (`lut_bits`,
    /// `newton_steps`, `work_frac_bits`).
    Rsqrt,
}

/// `effects.normalize`: the normalisation method and the widths of its reciprocal square root.
/// The widths are read by the `rsqrt` method only (they are kept with `exact`, so a sweep can
/// switch the method alone).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NormalizeConfig {
    pub method: NormalizeMethod,
    /// Index bits of the seed table (2^k entries: the exponent's parity and k − 1 mantissa
    /// bits).
    pub lut_bits: u32,
    /// Newton–Raphson steps.
    pub newton_steps: u32,
    /// Fraction bits of the normalised |v|² and of the iteration.
    pub work_frac_bits: u32,
}

impl Default for NormalizeConfig {
    fn default() -> Self {
        NormalizeConfig {
            method: NormalizeMethod::Exact,
            lut_bits: 7,
            newton_steps: 1,
            work_frac_bits: 28,
        }
    }
}

impl NormalizeConfig {
    /// Check the widths (whatever the method, so that a file is valid for both).
    pub fn validate(&self) -> Result<(), KeyError> {
        if !(1..=12).contains(&self.lut_bits) {
            return Err(KeyError::new(
                "lut_bits",
                format!("= {} is out of range (expected 1..=12)", self.lut_bits),
            ));
        }
        if self.newton_steps > 4 {
            return Err(KeyError::new(
                "newton_steps",
                format!("= {} is out of range (expected 0..=4)", self.newton_steps),
            ));
        }
        let lo = self.lut_bits + 2;
        if !(lo..=56).contains(&self.work_frac_bits) {
            return Err(KeyError::new(
                "work_frac_bits",
                format!(
                    "= {} is out of range (expected {lo}..=56)",
                    self.work_frac_bits
                ),
            ));
        }
        Ok(())
    }
}

/// A built reciprocal square root unit (its seed table filled).
#[derive(Clone, Debug)]
pub struct Rsqrt {
    cfg: NormalizeConfig,
    lut: Vec<u64>,
    /// The largest relative error of a seed over its interval (from the rounded entries).
    seed_error: f64,
}

impl Rsqrt {
    pub fn new(cfg: NormalizeConfig) -> Result<Self, KeyError> {
        cfg.validate()?;
        let (k, w) = (cfg.lut_bits, cfg.work_frac_bits);
        let half = 1u128 << (k - 1);
        let mut lut = Vec::with_capacity(1 << k);
        let mut seed_error = 0f64;
        for odd in 0..2u32 {
            for j in 0..half {
                // Interval [a, b) = [(1 + j/2^(k−1))·2^odd, (1 + (j + 1)/2^(k−1))·2^odd); its
                // midpoint c = (2^k + 2j + 1)·2^odd / 2^k. Entry: 2^w/√c, exactly rounded.
                let num = 1u128 << (2 * w + k);
                let den = ((1u128 << k) + 2 * j + 1) << odd;
                let y = sqrt_ratio(num, den, Rounding::HalfEven) as u64;
                lut.push(y);
                // The bound only (f64 is allowed there): |y·√m − 1| is largest at the ends.
                let yf = y as f64 * (-(w as f64)).exp2();
                for end in [j, j + 1] {
                    let m = (1.0 + end as f64 / half as f64) * (1u32 << odd) as f64;
                    seed_error = seed_error.max((yf * m.sqrt() - 1.0).abs());
                }
            }
        }
        Ok(Rsqrt {
            cfg,
            lut,
            seed_error,
        })
    }

    pub fn config(&self) -> &NormalizeConfig {
        &self.cfg
    }

    /// 1/√len2 for an integer len2 > 0, as (y, frac): 1/√len2 ≈ y·2^−frac (len2 = 0, which
    /// the normaliser never passes, saturates to 2^64).
    #[inline]
    pub fn rsqrt(&self, len2: u128) -> (u128, i64) {
        if len2 == 0 {
            return (1 << 64, 0);
        }
        let (k, w) = (self.cfg.lut_bits, self.cfg.work_frac_bits);
        let p = leading_one(len2);
        // e even: len2 = m·2^e, m in [1, 4); m at w fraction bits (low bits truncated), in
        // [2^w, 2^(w+2)).
        let e = p & !1;
        let m = if e >= w {
            len2 >> (e - w)
        } else {
            len2 << (w - e)
        };
        // odd: m ≥ 2. The index: odd and the top k − 1 fraction bits of m/2^odd in [1, 2).
        let odd = (p - e) as usize;
        let j = ((m >> (w + odd as u32 - (k - 1))) - (1 << (k - 1))) as usize;
        let mut y = self.lut[(odd << (k - 1)) | j] as u128;
        let three = 3u128 << w;
        for _ in 0..self.cfg.newton_steps {
            // y ≤ 2^w·(1 + ε): y² < 2^(2w+1), m·(y² >> w) < 2^(2w+3); everything fits a u128.
            let y2 = (y * y) >> w;
            let my2 = (m * y2) >> w; // ≈ 1 at w fraction bits
            y = (y * three.saturating_sub(my2)) >> (w + 1);
        }
        // 1/√len2 = (y/2^w)·2^(−e/2).
        (y, w as i64 + (e / 2) as i64)
    }

    /// Bound on the relative error |y·√len2 − 1| before any output rounding: the seed's error
    /// (with the mantissa's truncation), each Newton step's 3ε²/2 + ε³/2 plus its truncations.
    pub fn max_rel_error(&self) -> f64 {
        let ulp = (-(self.cfg.work_frac_bits as f64)).exp2();
        let mut eps = self.seed_error + ulp;
        for _ in 0..self.cfg.newton_steps {
            eps = 1.5 * eps * eps + 0.5 * eps * eps * eps + 8.0 * ulp;
        }
        eps + 2.0 * ulp
    }

    /// v/|v| at `out`: each component |v_i|·y rounded once (sign applied after, so the result
    /// is symmetric), None for v = 0. Overflows (a component at 1 + ε beyond the format) are
    /// saturated and counted.
    pub fn normalize(&self, v: [i128; 3], out: &Format, overflows: &mut u64) -> Option<IVec3> {
        let big = v.iter().map(|x| x.unsigned_abs()).max().unwrap_or(0);
        if big == 0 {
            return None;
        }
        // At most 60 bits per component: |v|² < 2^122 and |v_i|·y < 2^118.
        let drop = (128 - big.leading_zeros()).saturating_sub(60);
        let w = v.map(|x| x >> drop);
        let len2: u128 = w.iter().map(|&x| (x * x) as u128).sum();
        if len2 == 0 {
            return None;
        }
        let (y, frac) = self.rsqrt(len2);
        let mut unit = [0i64; 3];
        for i in 0..3 {
            let m = requantize_exp(out, (w[i].unsigned_abs() * y) as i128, frac, overflows);
            unit[i] = if w[i] < 0 { -m } else { m };
        }
        Some(unit)
    }
}

/// The normaliser of the effect units: exact or by a reciprocal square root.
#[derive(Clone, Debug, Default)]
pub enum Normalizer {
    #[default]
    Exact,
    Rsqrt(Rsqrt),
}

impl Normalizer {
    pub fn new(cfg: &NormalizeConfig) -> Result<Self, KeyError> {
        Ok(match cfg.method {
            NormalizeMethod::Exact => {
                cfg.validate()?;
                Normalizer::Exact
            }
            NormalizeMethod::Rsqrt => Normalizer::Rsqrt(Rsqrt::new(*cfg)?),
        })
    }

    /// The unit of a validated configuration (the model file refuses bad widths, naming the
    /// key; a configuration that was never validated and fails falls back to the exact unit).
    pub fn of(cfg: &NormalizeConfig) -> Self {
        Self::new(cfg).unwrap_or_default()
    }

    /// v/|v| at `out` (None for v = 0).
    #[inline]
    pub fn normalize(&self, v: [i128; 3], out: &Format, overflows: &mut u64) -> Option<IVec3> {
        match self {
            Normalizer::Exact => super::vector::normalize(v, out, overflows),
            Normalizer::Rsqrt(u) => u.normalize(v, out, overflows),
        }
    }

    /// The relative error a normalised component has beyond its one output rounding: 0 for
    /// the exact unit, the reciprocal square root's bound otherwise. Compare bounds add it
    /// (times the component's magnitude, at most 1).
    pub fn max_rel_error(&self) -> f64 {
        match self {
            Normalizer::Exact => 0.0,
            Normalizer::Rsqrt(u) => u.max_rel_error(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn unit(k: u32, n: u32, w: u32) -> Rsqrt {
        Rsqrt::new(NormalizeConfig {
            method: NormalizeMethod::Rsqrt,
            lut_bits: k,
            newton_steps: n,
            work_frac_bits: w,
        })
        .unwrap()
    }

    /// |y·√x − 1| within the stated bound, exhaustively on small inputs and at every scale.
    #[test]
    fn rsqrt_within_its_bound() {
        for (k, n, w) in [
            (1, 0, 10),
            (4, 0, 20),
            (7, 1, 28),
            (6, 1, 24),
            (5, 2, 40),
            (8, 2, 52),
            (12, 0, 30),
            (3, 3, 56),
        ] {
            let u = unit(k, n, w);
            let bound = u.max_rel_error();
            let check = |x: u128| {
                let (y, frac) = u.rsqrt(x);
                let got = y as f64 * (-(frac as f64)).exp2();
                let err = (got * (x as f64).sqrt() - 1.0).abs();
                assert!(
                    err <= bound * (1.0 + 1e-9) + 1e-15,
                    "k {k} n {n} w {w}: 1/√{x}: rel err {err:e} > {bound:e}"
                );
            };
            (1u128..1 << 16).for_each(check);
            let mut x = 1u128 << 16;
            while x < 1u128 << 122 {
                for d in [0, 1, x / 3, x / 2 + 7, x - 1] {
                    check(x + d);
                }
                x <<= 1;
            }
        }
    }

    #[test]
    fn steps_shrink_the_error_and_the_bound_is_tight() {
        let e: Vec<f64> = (0..4).map(|n| unit(6, n, 56).max_rel_error()).collect();
        assert!(e[0] < 2f64.powi(-6) && e[1] < 2f64.powi(-11), "{e:?}");
        assert!(e[2] < 2f64.powi(-22) && e[3] < 2f64.powi(-44), "{e:?}");
        // The seed bound is met within a factor of two somewhere.
        let u = unit(6, 0, 40);
        let worst = (1u128..1 << 14)
            .map(|x| {
                let (y, f) = u.rsqrt(x);
                (y as f64 * (-(f as f64)).exp2() * (x as f64).sqrt() - 1.0).abs()
            })
            .fold(0.0, f64::max);
        assert!(worst > 0.5 * u.max_rel_error(), "{worst:e}");
    }

    /// Unit vectors from the rsqrt normaliser: each component within |v_i|/|v|·ε plus one
    /// output rounding of the exact v_i/|v|, over random vectors of every size.
    #[test]
    fn normalize_within_bound() {
        let mut runner = crate::test_support::seeded_runner(61, 4000);
        for (k, n, w) in [(7, 1, 28), (4, 0, 20), (8, 2, 48)] {
            let u = unit(k, n, w);
            let eps = u.max_rel_error();
            for out in [Format::new(1, 20, true), Format::new(1, 12, true)] {
                runner
                    .run(
                        &(any::<[i64; 3]>(), [0u32..64, 0u32..64, 0u32..64], 0u32..50),
                        |(v, sh, up)| {
                            let v = [0, 1, 2].map(|i| ((v[i] >> sh[i]) as i128) << up);
                            let mut ov = 0;
                            let Some(got) = u.normalize(v, &out, &mut ov) else {
                                prop_assert!(v == [0; 3]);
                                return Ok(());
                            };
                            let vf = v.map(|x| x as f64);
                            let l = (vf[0] * vf[0] + vf[1] * vf[1] + vf[2] * vf[2]).sqrt();
                            for i in 0..3 {
                                let want = vf[i] / l;
                                let g = out.to_f64(got[i]);
                                let bound = want.abs() * eps + out.ulp() + 1e-12;
                                prop_assert!(
                                    (g - want).abs() <= bound || ov > 0,
                                    "{:?}: {} vs {}",
                                    v,
                                    g,
                                    want
                                );
                            }
                            Ok(())
                        },
                    )
                    .unwrap();
            }
        }
        let mut ov = 0;
        let u = unit(7, 1, 28);
        assert_eq!(
            u.normalize([0; 3], &Format::new(1, 20, true), &mut ov),
            None
        );
        // Symmetric: −v gives −(v/|v|).
        let out = Format::new(1, 20, true);
        let a = u.normalize([3, -4, 12], &out, &mut ov).unwrap();
        let b = u.normalize([-3, 4, -12], &out, &mut ov).unwrap();
        assert_eq!(a, b.map(|x| -x));
        assert_eq!(ov, 0);
    }

    /// A seed table of 2^k entries with no Newton step overestimates by up to 1 + ε: a unit
    /// format with no room above 1 saturates, counted, and never panics.
    #[test]
    fn overshoot_saturates_and_counts() {
        let u = unit(2, 0, 12);
        let out = Format::new(0, 16, true);
        let mut ov = 0;
        let mut any = false;
        for x in 1i128..2000 {
            let r = u.normalize([x, 0, 0], &out, &mut ov).unwrap();
            assert!(r[0] <= out.max_raw());
            any |= ov > 0;
        }
        assert!(any);
    }

    #[test]
    fn bad_widths_name_the_key() {
        let bad = |f: fn(&mut NormalizeConfig)| {
            let mut c = NormalizeConfig {
                method: NormalizeMethod::Rsqrt,
                ..Default::default()
            };
            f(&mut c);
            Normalizer::new(&c).unwrap_err().key
        };
        assert_eq!(bad(|c| c.lut_bits = 0), "lut_bits");
        assert_eq!(bad(|c| c.lut_bits = 13), "lut_bits");
        assert_eq!(bad(|c| c.newton_steps = 5), "newton_steps");
        assert_eq!(bad(|c| c.work_frac_bits = 8), "work_frac_bits");
        assert_eq!(bad(|c| c.work_frac_bits = 57), "work_frac_bits");
        // The exact method validates its (unused) widths too.
        let c = NormalizeConfig {
            lut_bits: 0,
            ..Default::default()
        };
        assert_eq!(Normalizer::new(&c).unwrap_err().key, "lut_bits");
    }
}
