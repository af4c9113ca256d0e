//! CORDIC in vectoring mode: atan2(y, x) by shifts and adds, the angle in *turns* (1.0 = 2π)
//! at `angle_frac_bits`, so that a latitude-longitude lookup's u = φ/2π + ½ needs no constant
//! multiply and the seam at φ = ±π is the two's-complement wrap of the angle.
//!
//! The arctangent table atan(2^−i)/2π is computed once from exact integer series (atan(1) = π/4
//! is 1/8 turn exactly; π itself from Machin's formula), so no platform `atan` enters the fixed
//! model and the table is the same bits on every machine.

use crate::cost::{Datapath, Op};
use crate::error::KeyError;
use serde::{Deserialize, Serialize};

/// Fraction bits of the table computation.
const SERIES_FRAC: u32 = 62;

/// Widths of the CORDIC unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CordicConfig {
    /// Fraction bits of the angle in turns.
    pub angle_frac_bits: u32,
    /// Micro-rotations (each adds about one bit of angle).
    pub iterations: u32,
    /// Fraction bits of the x, y datapath (inputs are scaled to this).
    pub work_frac_bits: u32,
}

impl Default for CordicConfig {
    fn default() -> Self {
        CordicConfig {
            angle_frac_bits: 24,
            iterations: 24,
            work_frac_bits: 32,
        }
    }
}

impl CordicConfig {
    /// The unit's operators, unrolled (one stage per micro-rotation, the shifts wired): the
    /// input's normalising shift to the work width, the half-plane negation, per iteration two
    /// x/y add-subtracts at the work width (plus the gain's guard bits) and one angle
    /// add-subtract, and the arctangent constants.
    pub fn datapath(&self, dp: &mut Datapath, in_bits: u32) {
        let xy = self.work_frac_bits + 3;
        let n = self.iterations as u64;
        dp.add("normalise x, y", Op::Normalize { bits: in_bits }, 2)
            .adder("half-plane negate", xy, 2)
            .adder("x, y micro-rotation", xy, 2 * n)
            .adder("angle", self.angle_frac_bits + 1, n)
            .add(
                "atan(2^−i) constants",
                Op::Rom {
                    entries: n,
                    width: self.angle_frac_bits,
                },
                1,
            );
    }

    pub fn validate(&self) -> Result<(), KeyError> {
        if !(4..=40).contains(&self.angle_frac_bits) {
            return Err(KeyError::new(
                "angle_frac_bits",
                format!(
                    "= {} is out of range (expected 4..=40)",
                    self.angle_frac_bits
                ),
            ));
        }
        if !(1..=48).contains(&self.iterations) {
            return Err(KeyError::new(
                "iterations",
                format!("= {} is out of range (expected 1..=48)", self.iterations),
            ));
        }
        if !(8..=48).contains(&self.work_frac_bits) {
            return Err(KeyError::new(
                "work_frac_bits",
                format!(
                    "= {} is out of range (expected 8..=48)",
                    self.work_frac_bits
                ),
            ));
        }
        Ok(())
    }
}

/// atan(1/m) at SERIES_FRAC by its Taylor series (m ≥ 2), integers only.
fn atan_inv(m: i128) -> i128 {
    let one = 1i128 << SERIES_FRAC;
    let mut power = one / m; // (1/m)^(2k+1)
    let mut sum = 0i128;
    let mut k = 0i128;
    while power != 0 {
        let term = power / (2 * k + 1);
        sum += if k % 2 == 0 { term } else { -term };
        power /= m * m;
        k += 1;
    }
    sum
}

/// atan(2^−i) at SERIES_FRAC, i ≥ 1: x^(2k+1) is an exact shift.
fn atan_pow2(i: u32) -> i128 {
    let mut sum = 0i128;
    let mut k = 0u32;
    loop {
        let shift = i * (2 * k + 1);
        if shift >= SERIES_FRAC {
            break;
        }
        let term = (1i128 << (SERIES_FRAC - shift)) / (2 * k as i128 + 1);
        sum += if k.is_multiple_of(2) { term } else { -term };
        k += 1;
    }
    sum
}

/// 2π at SERIES_FRAC: π = 16·atan(1/5) − 4·atan(1/239) (Machin).
fn two_pi_series() -> i128 {
    2 * (16 * atan_inv(5) - 4 * atan_inv(239))
}

/// 1/(2π) rounded to nearest at `frac` fraction bits (frac ≤ 60), from integers only.
pub fn inv_two_pi_raw(frac: u32) -> i64 {
    let two_pi = two_pi_series();
    let num = 1i128 << (SERIES_FRAC + frac.min(60));
    ((2 * num + two_pi) / (2 * two_pi)) as i64
}

/// The built unit.
#[derive(Clone, Debug)]
pub struct Cordic {
    pub cfg: CordicConfig,
    /// atan(2^−i) in turns at angle_frac_bits, rounded to nearest.
    table: Vec<i64>,
}

impl Cordic {
    pub fn new(cfg: CordicConfig) -> Result<Self, KeyError> {
        cfg.validate()?;
        let two_pi = two_pi_series();
        let a = cfg.angle_frac_bits;
        let table = (0..cfg.iterations)
            .map(|i| {
                if i == 0 {
                    return 1i64 << (a - 3); // π/4 = 1/8 turn exactly
                }
                // atan(2^−i)/2π · 2^a, rounded to nearest.
                let num = atan_pow2(i) << a;
                ((2 * num + two_pi) / (2 * two_pi)) as i64
            })
            .collect();
        Ok(Cordic { cfg, table })
    }

    /// atan2(y, x) in turns at `angle_frac_bits`, in [−½, ½). x, y are integers at any common
    /// scale; (0, 0) gives 0. Error: about 2^−iterations radians plus the table roundings.
    pub fn atan2_turns(&self, y: i128, x: i128) -> i64 {
        if x == 0 && y == 0 {
            return 0;
        }
        let a = self.cfg.angle_frac_bits;
        let half = 1i64 << (a - 1);
        // Scale the larger magnitude to the work width (2 guard bits below i64's top).
        let big = x.unsigned_abs().max(y.unsigned_abs());
        let target = self.cfg.work_frac_bits as i64;
        let have = 127 - big.leading_zeros() as i64;
        let shift = target - have;
        let scale = |v: i128| -> i64 {
            if shift >= 0 {
                (v << shift) as i64
            } else {
                (v >> (-shift)) as i64
            }
        };
        let (mut x, mut y) = (scale(x), scale(y));
        // Bring the vector into the right half-plane: rotate by ½ turn.
        let mut z = 0i64;
        if x < 0 {
            x = -x;
            y = -y;
            z = -half; // wraps to +½ below when needed
        }
        for (i, &t) in self.table.iter().enumerate() {
            let (dx, dy) = (y >> i, x >> i);
            // Rotate towards y = 0: d = +1 when y > 0, else −1, as a mask (all ones for −1) so
            // that the direction, which is data, costs no branch: (v ^ m) − m is v or −v.
            // (y − 1) >> 63 is that mask: |y| < 2^50 (the work width plus the CORDIC gain).
            let m = (y - 1) >> 63;
            x += (dx ^ m) - m;
            y -= (dy ^ m) - m;
            z += (t ^ m) - m;
        }
        // Wrap into [−½, ½): the angle is modular by definition.
        let full = 1i64 << a;
        let w = z.rem_euclid(full);
        if w >= half {
            w - full
        } else {
            w
        }
    }

    /// The largest error of `atan2_turns` in turns: the residual angle after the last
    /// micro-rotation (≤ atan(2^−(n−1)) turns), the table roundings (½ ulp each) and the
    /// truncation of the shifts in the datapath (about n·2^−work radians).
    pub fn max_error_turns(&self) -> f64 {
        let n = self.cfg.iterations as f64;
        let residual = (2f64.powf(1.0 - n)).atan() / std::f64::consts::TAU;
        let table = 0.5 * n * (-(self.cfg.angle_frac_bits as f64)).exp2();
        let datapath = 2.0 * n * (-(self.cfg.work_frac_bits as f64)).exp2();
        residual + table + datapath + (-(self.cfg.angle_frac_bits as f64)).exp2()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_two_pi() {
        let r = inv_two_pi_raw(40) as f64 / 2f64.powi(40);
        assert!((r - 1.0 / std::f64::consts::TAU).abs() < 1e-12);
    }

    #[test]
    fn table_matches_atan() {
        let c = Cordic::new(CordicConfig::default()).unwrap();
        let a = c.cfg.angle_frac_bits as f64;
        for (i, &t) in c.table.iter().enumerate() {
            let want = (2f64.powi(-(i as i32))).atan() / std::f64::consts::TAU * a.exp2();
            assert!(
                (t as f64 - want).abs() <= 0.5 + 1e-6,
                "i = {i}: {t} vs {want}"
            );
        }
    }

    /// The micro-rotations by their definition: d = +1 when y > 0, else −1.
    fn atan2_by_definition(c: &Cordic, y: i128, x: i128) -> i64 {
        if x == 0 && y == 0 {
            return 0;
        }
        let a = c.cfg.angle_frac_bits;
        let half = 1i64 << (a - 1);
        let big = x.unsigned_abs().max(y.unsigned_abs());
        let shift = c.cfg.work_frac_bits as i64 - (127 - big.leading_zeros() as i64);
        let scale = |v: i128| (if shift >= 0 { v << shift } else { v >> -shift }) as i64;
        let (mut x, mut y, mut z) = (scale(x), scale(y), 0i64);
        if x < 0 {
            (x, y, z) = (-x, -y, -half);
        }
        for (i, &t) in c.table.iter().enumerate() {
            let (dx, dy) = (y >> i, x >> i);
            if y > 0 {
                (x, y, z) = (x + dx, y - dy, z + t);
            } else {
                (x, y, z) = (x - dx, y + dy, z - t);
            }
        }
        let w = z.rem_euclid(1i64 << a);
        if w >= half {
            w - (1i64 << a)
        } else {
            w
        }
    }

    /// The branchless direction mask gives the definition's angles for every width and input
    /// size (y = 0 and y < 0 included).
    #[test]
    fn mask_rotations_equal_the_definition() {
        use proptest::prelude::*;
        let mut runner = crate::test_support::seeded_runner(7, 4000);
        runner
            .run(
                &(
                    any::<i64>(),
                    any::<i64>(),
                    0u32..80,
                    4u32..=40,
                    1u32..=48,
                    8u32..=48,
                ),
                |(y, x, sh, angle, iterations, work)| {
                    let cfg = CordicConfig {
                        angle_frac_bits: angle,
                        iterations,
                        work_frac_bits: work,
                    };
                    let c = Cordic::new(cfg).unwrap();
                    let (y, x) = ((y as i128) << sh.min(60) >> 20, (x as i128) >> (sh % 64));
                    prop_assert_eq!(c.atan2_turns(y, x), atan2_by_definition(&c, y, x));
                    prop_assert_eq!(c.atan2_turns(0, x), atan2_by_definition(&c, 0, x));
                    prop_assert_eq!(c.atan2_turns(y, 0), atan2_by_definition(&c, y, 0));
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn atan2_within_its_bound_everywhere_and_wraps_at_the_seam() {
        let c = Cordic::new(CordicConfig::default()).unwrap();
        let ulp = (-(c.cfg.angle_frac_bits as f64)).exp2();
        let bound = c.max_error_turns();
        let mut worst: f64 = 0.0;
        for k in 0..3600 {
            let t = k as f64 / 3600.0 * std::f64::consts::TAU - std::f64::consts::PI + 1e-4;
            for r in [1.0, 1e-3, 3e4] {
                let (x, y) = (r * t.cos(), r * t.sin());
                let got = c.atan2_turns((y * 1e9) as i128, (x * 1e9) as i128) as f64 * ulp;
                let want = (y * 1e9).trunc().atan2((x * 1e9).trunc()) / std::f64::consts::TAU;
                let mut d = (got - want).abs();
                d = d.min(1.0 - d); // modular
                worst = worst.max(d);
                assert!((-0.5..0.5).contains(&got));
            }
        }
        assert!(worst <= bound, "worst {worst} > bound {bound}");
        // Across the seam: just above and below φ = π stay near ±½.
        let above = c.atan2_turns(1, -1_000_000) as f64 * ulp;
        let below = c.atan2_turns(-1, -1_000_000) as f64 * ulp;
        assert!((above - 0.5).abs() < 1e-5 || (above + 0.5).abs() < 1e-5);
        assert!((below + 0.5).abs() < 1e-5);
        assert_eq!(c.atan2_turns(0, 0), 0);
        assert_eq!(c.atan2_turns(0, 5), 0);
        assert_eq!(c.atan2_turns(5, 0) as f64 * ulp, 0.25);
    }
}
