//! Reciprocal unit: normalise by the leading one, look up a k-bit LUT of midpoint reciprocals,
//! refine by Newton steps at `work_frac_bits`, shift back by the exponent.

use crate::cost::{Datapath, Op};
use crate::error::KeyError;
use serde::{Deserialize, Serialize};

use super::requantize_exp;
use crate::fixed::{leading_one, ExpQuantizer, Format};
use crate::stages::Rom;

/// Widths of a reciprocal unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecipConfig {
    /// Index bits of the seed table (2^k entries).
    pub lut_bits: u32,
    /// Newton–Raphson steps y ← y·(2 − m·y); each about squares the relative error.
    pub newton_steps: u32,
    /// Fraction bits of the normalised mantissa and of the iteration.
    pub work_frac_bits: u32,
}

impl RecipConfig {
    /// The unit's operators for an input of `in_bits` bits rounded into `out`: normalise to a
    /// mantissa in [1, 2), the seed table, each Newton step's two multiplies and subtract at the
    /// working width, the exponent shift and the final rounding.
    pub fn datapath(&self, dp: &mut Datapath, in_bits: u32, out: &Format) {
        let w = self.work_frac_bits + 1;
        let steps = self.newton_steps as u64;
        dp.add("normalise", Op::Normalize { bits: in_bits }, 1)
            .add(
                "seed",
                Op::Rom {
                    entries: 1 << self.lut_bits,
                    width: self.work_frac_bits,
                },
                1,
            )
            .mul("Newton m·y", w, w, steps)
            .adder("Newton 2 − m·y", w + 1, steps)
            .mul("Newton y·(2 − m·y)", w, w + 1, steps)
            .add(
                "exponent",
                Op::Shift {
                    bits: out.total_bits(),
                    range: 64,
                },
                1,
            )
            .round("round", out, 1);
    }

    pub fn validate(&self) -> Result<(), KeyError> {
        if !(1..=16).contains(&self.lut_bits) {
            return Err(KeyError::new(
                "lut_bits",
                format!("= {} is out of range (expected 1..=16)", self.lut_bits),
            ));
        }
        if self.newton_steps > 4 {
            return Err(KeyError::new(
                "newton_steps",
                format!("= {} is out of range (expected 0..=4)", self.newton_steps),
            ));
        }
        if !(self.lut_bits + 2..=60).contains(&self.work_frac_bits) {
            return Err(KeyError::new(
                "work_frac_bits",
                format!(
                    "= {} is out of range (expected {}..=60)",
                    self.work_frac_bits,
                    self.lut_bits + 2
                ),
            ));
        }
        Ok(())
    }
}

/// A built reciprocal unit (its seed table filled).
#[derive(Clone, Debug)]
pub struct Reciprocal {
    cfg: RecipConfig,
    lut: Vec<u64>,
}

impl Reciprocal {
    pub fn new(cfg: RecipConfig) -> Result<Self, KeyError> {
        cfg.validate()?;
        let (k, w) = (cfg.lut_bits, cfg.work_frac_bits);
        // Entry i: 1 / (1 + (i + ½)/2^k) at w fraction bits, rounded to nearest:
        // 2^w · 2^(k+1) / (2^(k+1) + 2i + 1).
        let lut = (0..1u128 << k)
            .map(|i| {
                let num = 1u128 << (w + k + 1);
                let den = (1u128 << (k + 1)) + 2 * i + 1;
                ((2 * num + den) / (2 * den)) as u64
            })
            .collect();
        Ok(Reciprocal { cfg, lut })
    }

    pub fn config(&self) -> &RecipConfig {
        &self.cfg
    }

    /// The seed table as a ROM: 2^lut_bits entries at work_frac_bits fraction bits, each below
    /// 1 (entry i is 1/(1 + (i + ½)/2^k), rounded), so work_frac_bits wide.
    pub fn rom(&self) -> Rom {
        Rom {
            name: "recip_seed",
            width: self.cfg.work_frac_bits,
            frac_bits: self.cfg.work_frac_bits,
            entries: self.lut.clone(),
        }
    }

    /// 1/x for x = raw · 2^−in_frac, rounded into `out`. Zero saturates to the format's maximum
    /// (counted in `overflows`), as a divide-by-zero flag would.
    pub fn recip(&self, raw: i128, in_frac: u32, out: &Format, overflows: &mut u64) -> i64 {
        self.recip_into(raw, in_frac, &ExpQuantizer::new(*out), overflows)
    }

    /// [`Self::recip`] into an output quantizer built once (the per-fragment path, inlined:
    /// its call frame was a tenth of its cost).
    #[inline(always)]
    pub fn recip_into(
        &self,
        raw: i128,
        in_frac: u32,
        out: &ExpQuantizer,
        overflows: &mut u64,
    ) -> i64 {
        if raw == 0 {
            *overflows += 1;
            return out.format().max_raw();
        }
        let (y, frac) = self.recip_mantissa(raw.unsigned_abs(), in_frac);
        match i64::try_from(y) {
            // y < 2^(w + 1) ≤ 2^61 at every valid width: always this arm.
            Ok(y) => out.apply(if raw < 0 { -y } else { y }, frac, overflows),
            Err(_) => {
                let signed = if raw < 0 { -(y as i128) } else { y as i128 };
                requantize_exp(out.format(), signed, frac, overflows)
            }
        }
    }

    /// The unrounded result: y at `frac` fraction bits (frac may be negative), for |x| > 0.
    #[inline]
    pub(crate) fn recip_mantissa(&self, mag: u128, in_frac: u32) -> (u128, i64) {
        let w = self.cfg.work_frac_bits;
        let k = self.cfg.lut_bits;
        // m ∈ [2^w, 2^(w+1)): the mantissa in [1, 2) at w fraction bits (low bits truncated),
        // on 64 bits for inputs that fit them (every i64 operand: the common case).
        let (p, m) = match u64::try_from(mag) {
            Ok(mag) => {
                let p = 63 - mag.leading_zeros();
                let m = if p >= w {
                    mag >> (p - w)
                } else {
                    mag << (w - p)
                };
                (p, m as u128)
            }
            Err(_) => {
                let p = leading_one(mag);
                (
                    p,
                    if p >= w {
                        mag >> (p - w)
                    } else {
                        mag << (w - p)
                    },
                )
            }
        };
        let idx = ((m >> (w - k)) - (1 << k)) as usize;
        let mut y = self.lut[idx] as u128;
        // w ≤ 60: 2^(w + 1) fits a u64.
        let two = (2u64 << w) as u128;
        for _ in 0..self.cfg.newton_steps {
            // Operands stay below 2^61: 64×64 → 128-bit multiplies suffice.
            let e = ((m as u64 as u128) * (y as u64 as u128)) >> w; // m·y ≈ 1
            y = ((y as u64 as u128) * (two.saturating_sub(e) as u64 as u128)) >> w;
        }
        // x = (m / 2^w) · 2^(p − in_frac), so 1/x = (y / 2^w) · 2^(in_frac − p).
        (y, w as i64 + p as i64 - in_frac as i64)
    }

    /// Bound on the relative error |y·x − 1| before the output rounding: the seed's midpoint
    /// error, squared by each Newton step, plus the truncations at `work_frac_bits`.
    pub fn max_rel_error(&self) -> f64 {
        let ulp = (-(self.cfg.work_frac_bits as f64)).exp2();
        let mut eps = (-(self.cfg.lut_bits as f64 + 1.0)).exp2() + ulp;
        for _ in 0..self.cfg.newton_steps {
            eps = eps * eps + 3.0 * ulp;
        }
        // The mantissa's truncation adds its own relative error.
        eps + ulp
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixed::Rounding;

    fn unit(k: u32, n: u32, w: u32) -> Reciprocal {
        Reciprocal::new(RecipConfig {
            lut_bits: k,
            newton_steps: n,
            work_frac_bits: w,
        })
        .unwrap()
    }

    /// Checks |r − 1/x| ≤ bound·(1/x) + one output rounding, across the input range.
    fn check_bound(u: &Reciprocal, in_frac: u32, out: Format, inputs: impl Iterator<Item = i128>) {
        let bound = u.max_rel_error();
        let out_err = crate::fixed::rounding_error_ulps(out.rounding) * out.ulp();
        for raw in inputs {
            let mut n = 0;
            let got = out.to_f64(u.recip(raw, in_frac, &out, &mut n));
            let x = raw as f64 * (-(in_frac as f64)).exp2();
            let want = 1.0 / x;
            if n > 0 {
                assert!(
                    want.abs() >= out.max_value() * (1.0 - bound),
                    "saturated at {x}"
                );
                continue;
            }
            let err = (got - want).abs();
            assert!(
                err <= bound * want.abs() * 1.000001 + out_err,
                "1/{x}: got {got}, want {want}, err {err:e}, bound {:e}",
                bound * want.abs() + out_err
            );
        }
    }

    #[test]
    fn error_bound_holds_exhaustively_on_16_bit_inputs() {
        for &(k, n, w) in &[(4, 0, 20), (4, 1, 24), (6, 2, 40), (8, 2, 56), (1, 3, 30)] {
            let u = unit(k, n, w);
            let out = Format::new(8, 40, true);
            check_bound(&u, 8, out, (1..1 << 16).map(|x| x as i128));
            check_bound(&u, 8, out, (1..1 << 16).map(|x| -(x as i128)));
        }
    }

    #[test]
    fn error_bound_holds_across_wide_range() {
        let u = unit(8, 2, 56);
        let out = Format::new(20, 42, false).with_rounding(Rounding::Truncate);
        let mut x: i128 = 1;
        let mut seq = vec![];
        while x < 1i128 << 100 {
            seq.extend([x, x + 1, x * 3 / 2 + 7, x * 2 - 1]);
            x *= 2;
        }
        check_bound(&u, 40, out, seq.into_iter().filter(|&v| v > 0));
    }

    #[test]
    fn newton_steps_shrink_the_error() {
        let e: Vec<f64> = (0..4).map(|n| unit(6, n, 60).max_rel_error()).collect();
        assert!(
            e[0] > 1e-2 / 2.0 && e[1] < 1e-4 && e[2] < 1e-8 && e[3] < 1e-16,
            "{e:?}"
        );
    }

    #[test]
    fn powers_of_two_are_exact_with_enough_steps() {
        // Two steps from an 8-bit seed reach only 2^-36; three reach the 48-bit working precision.
        let u = unit(8, 3, 48);
        let out = Format::new(10, 30, false);
        let mut n = 0;
        for p in 0..20 {
            let got = u.recip(1i128 << p, 10, &out, &mut n);
            let want = 1i64 << (30 + 10 - p);
            assert!((got - want).abs() <= 1, "2^{p}: {got} vs {want}");
        }
    }

    #[test]
    fn zero_saturates_and_counts() {
        let u = unit(4, 1, 20);
        let out = Format::new(4, 10, false);
        let mut n = 0;
        assert_eq!(u.recip(0, 0, &out, &mut n), out.max_raw());
        assert_eq!(n, 1);
    }

    #[test]
    fn bad_widths_name_the_key() {
        let e = Reciprocal::new(RecipConfig {
            lut_bits: 20,
            newton_steps: 1,
            work_frac_bits: 30,
        })
        .unwrap_err();
        assert_eq!(e.key, "lut_bits");
        assert!(
            e.message.contains("20") && e.message.contains("1..=16"),
            "{e}"
        );
    }
}
