//! The divider of the effect units: an exactly rounded quotient (the reference-grade unit), or
//! a reciprocal of the divisor ([`Reciprocal`]: seed table + Newton) and one multiply, as
//! hardware divides.

use serde::{Deserialize, Serialize};

use super::recip::{RecipConfig, Reciprocal};
use crate::cost::{Datapath, Op};
use crate::error::KeyError;
use crate::fixed::{div_round, round_shift, Rounding};

/// How the effect units divide.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DivideMethod {
    /// An exactly rounded quotient.
    #[default]
    Exact,
    /// num × 1/den, the reciprocal by a seed table and Newton steps (`lut_bits`,
    /// `newton_steps`, `work_frac_bits`), one rounding of the product.
    Reciprocal,
}

/// `effects.divide`: the division method and the widths of its reciprocal unit (read by the
/// `reciprocal` method only; kept with `exact` so that a sweep can switch the method alone).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DivideConfig {
    pub method: DivideMethod,
    /// Index bits of the seed table (2^k entries).
    pub lut_bits: u32,
    /// Newton–Raphson steps y ← y·(2 − m·y).
    pub newton_steps: u32,
    /// Fraction bits of the normalised divisor and of the iteration.
    pub work_frac_bits: u32,
}

impl Default for DivideConfig {
    fn default() -> Self {
        DivideConfig {
            method: DivideMethod::Exact,
            lut_bits: 8,
            newton_steps: 1,
            work_frac_bits: 32,
        }
    }
}

impl DivideConfig {
    fn recip(&self) -> RecipConfig {
        RecipConfig {
            lut_bits: self.lut_bits,
            newton_steps: self.newton_steps,
            work_frac_bits: self.work_frac_bits,
        }
    }

    /// Check the widths (whatever the method, so that a file is valid for both).
    pub fn validate(&self) -> Result<(), KeyError> {
        self.recip().validate()
    }
}

/// A built divider.
#[derive(Clone, Debug, Default)]
pub enum Divider {
    #[default]
    Exact,
    Reciprocal(Reciprocal),
}

/// Bits of the numerator kept before the multiply (the product must fit an i128).
const PRODUCT_BITS: u32 = 126;

impl Divider {
    pub fn new(cfg: &DivideConfig) -> Result<Self, KeyError> {
        cfg.validate()?;
        Ok(match cfg.method {
            DivideMethod::Exact => Divider::Exact,
            DivideMethod::Reciprocal => Divider::Reciprocal(Reciprocal::new(cfg.recip())?),
        })
    }

    /// The unit of a validated configuration (the model file refuses bad widths, naming the
    /// key; a configuration that was never validated and fails falls back to the exact unit).
    pub fn of(cfg: &DivideConfig) -> Self {
        Self::new(cfg).unwrap_or_default()
    }

    /// num/den (den > 0) rounded with `rounding`: exactly ([`div_round`]), or num·(1/den)
    /// with the reciprocal's relative error. A quotient beyond an i128 saturates (the caller's
    /// format counts it).
    #[inline]
    pub fn div_round(&self, num: i128, den: i128, rounding: Rounding) -> i128 {
        match self {
            Divider::Exact => div_round(num, den, rounding),
            Divider::Reciprocal(u) => {
                if num == 0 {
                    return 0;
                }
                if den == 0 {
                    // No caller divides by 0 (each guards it first); a divide-by-zero flag
                    // would saturate, and so does this (the caller's format counts it).
                    return if num < 0 { i128::MIN } else { i128::MAX };
                }
                // 1/den ≈ y·2^−frac with y < 2^(w+1), frac = w + bits(den) − 1 ≥ 0.
                let (y, frac) = u.recip_mantissa(den.unsigned_abs(), 0);
                let ybits = 128 - y.leading_zeros();
                let nbits = 128 - num.unsigned_abs().leading_zeros();
                // Drop the numerator's low bits where the product would not fit (a relative
                // perturbation below 2^−(126 − w − 2)).
                let drop = (nbits + ybits).saturating_sub(PRODUCT_BITS);
                let n = num >> drop;
                let prod = n * y as i128;
                let shift = frac - drop as i64;
                let q = if shift >= 0 {
                    round_shift(prod, shift.min(127) as u32, rounding)
                } else {
                    crate::stages::roughness::shl_sat(prod, -shift)
                };
                if den < 0 {
                    -q
                } else {
                    q
                }
            }
        }
    }

    /// The relative error of a quotient beyond its one rounding: 0 for the exact divider, the
    /// reciprocal's bound (with the numerator's dropped bits) otherwise.
    pub fn max_rel_error(&self) -> f64 {
        match self {
            Divider::Exact => 0.0,
            Divider::Reciprocal(u) => {
                let w = u.config().work_frac_bits as f64;
                u.max_rel_error() + (-(PRODUCT_BITS as f64 - w - 3.0)).exp2()
            }
        }
    }
}

/// A division's operators: exact, a digit recurrence of `digits` quotient bits over a `bits`-bit
/// remainder; by reciprocal, the divisor's normalising shift, the seed table, each Newton step's
/// two multiplies and subtract, the numerator's multiply by 1/d and the rounding.
pub fn divide_datapath(
    dp: &mut Datapath,
    what: &str,
    digits: u32,
    bits: u32,
    how: &DivideConfig,
    count: u64,
) {
    match how.method {
        DivideMethod::Exact => {
            dp.add(what, Op::Recurrence { digits, bits }, count);
        }
        DivideMethod::Reciprocal => {
            let w = how.work_frac_bits;
            let steps = how.newton_steps as u64;
            dp.add(
                &format!("{what}: normalise d"),
                Op::Normalize { bits },
                count,
            )
            .add(
                &format!("{what}: seed"),
                Op::Rom {
                    entries: 1 << how.lut_bits,
                    width: w,
                },
                count,
            )
            .mul(&format!("{what}: Newton d·y"), w + 1, w + 1, count * steps)
            .adder(&format!("{what}: Newton 2 − d·y"), w + 2, count * steps)
            .mul(
                &format!("{what}: Newton y·(2 − d·y)"),
                w + 1,
                w + 2,
                count * steps,
            )
            .mul(&format!("{what}: n · 1/d"), bits, w + 1, count)
            .add(&format!("{what}: round"), Op::Round { bits: digits }, count);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn unit(k: u32, n: u32, w: u32) -> Divider {
        Divider::new(&DivideConfig {
            method: DivideMethod::Reciprocal,
            lut_bits: k,
            newton_steps: n,
            work_frac_bits: w,
        })
        .unwrap()
    }

    /// |q − num/den| ≤ |num/den|·ε + one rounding, for operands of every size.
    #[test]
    fn quotient_within_bound() {
        let mut runner = crate::test_support::seeded_runner(71, 4000);
        for (k, n, w) in [(8, 1, 32), (4, 0, 16), (8, 2, 56), (6, 1, 24)] {
            let d = unit(k, n, w);
            let eps = d.max_rel_error();
            for rounding in [Rounding::HalfEven, Rounding::Truncate] {
                runner
                    .run(
                        &(any::<i128>(), 0u32..128, any::<u128>(), 0u32..128),
                        |(num, a, den, b)| {
                            let num = num >> a;
                            let den = ((den >> b).max(1) >> 1).max(1) as i128;
                            let q = d.div_round(num, den, rounding);
                            let want = num as f64 / den as f64;
                            if want.abs() >= 2f64.powi(120) {
                                // Near the top of an i128 the quotient may saturate; its sign
                                // holds.
                                prop_assert!(q.signum() == num.signum());
                                return Ok(());
                            }
                            let err = (q as f64 - want).abs();
                            let slack = want.abs() * 1e-15 + 1.0;
                            prop_assert!(
                                err <= want.abs() * eps + slack,
                                "{}/{}: {} vs {}",
                                num,
                                den,
                                q,
                                want
                            );
                            Ok(())
                        },
                    )
                    .unwrap();
            }
        }
    }

    #[test]
    fn exact_is_div_round_and_reciprocal_is_close() {
        let e = Divider::new(&DivideConfig::default()).unwrap();
        assert_eq!(e.max_rel_error(), 0.0);
        let r = unit(8, 2, 40);
        assert!(r.max_rel_error() < 1e-8 && r.max_rel_error() > 0.0);
        for (n, d) in [
            (7i128, 3i128),
            (-7, 3),
            (1 << 100, 12345),
            (3 << 40, 1 << 20),
        ] {
            assert_eq!(
                e.div_round(n, d, Rounding::HalfEven),
                div_round(n, d, Rounding::HalfEven)
            );
            let want = n as f64 / d as f64;
            let got = r.div_round(n, d, Rounding::HalfEven) as f64;
            assert!((got - want).abs() <= want.abs() * 1e-8 + 1.0, "{n}/{d}");
        }
        // A zero divisor saturates (no panic).
        assert_eq!(r.div_round(5, 0, Rounding::HalfEven), i128::MAX);
        assert_eq!(r.div_round(-5, 0, Rounding::HalfEven), i128::MIN);
        // Powers of two divide with no error after enough steps.
        assert_eq!(r.div_round(3 << 40, 1 << 20, Rounding::HalfEven), 3 << 20);
    }

    #[test]
    fn bad_widths_name_the_key() {
        let c = DivideConfig {
            lut_bits: 17,
            ..Default::default()
        };
        assert_eq!(Divider::new(&c).unwrap_err().key, "lut_bits");
        let c = DivideConfig {
            method: DivideMethod::Reciprocal,
            work_frac_bits: 61,
            ..Default::default()
        };
        assert_eq!(Divider::new(&c).unwrap_err().key, "work_frac_bits");
    }
}
