//! Vector unit: dot and cross products as exact integer sums of products, and normalisation in
//! which every component is one exactly rounded √(v_i²/|v|²) with v_i's sign (the square-root
//! unit's ratio mode), so a unit vector's components are each within one rounding of the exact
//! v/|v| and no reciprocal square root is approximated.

use crate::cost::{Datapath, Op};
use crate::fixed::{Format, Rounding};
use crate::stages::roughness::scaled_ratio;
use crate::units::sqrt::{isqrt_lower_bound, sqrt_ratio};

pub type IVec3 = [i64; 3];

/// a·b, exact, at frac(a) + frac(b).
#[inline]
pub fn dot(a: IVec3, b: IVec3) -> i128 {
    a[0] as i128 * b[0] as i128 + a[1] as i128 * b[1] as i128 + a[2] as i128 * b[2] as i128
}

/// a × b, exact, at frac(a) + frac(b).
#[inline]
pub fn cross(a: IVec3, b: IVec3) -> [i128; 3] {
    let m = |x: i64, y: i64| x as i128 * y as i128;
    [
        m(a[1], b[2]) - m(a[2], b[1]),
        m(a[2], b[0]) - m(a[0], b[2]),
        m(a[0], b[1]) - m(a[1], b[0]),
    ]
}

/// The normaliser's operators for a 3-vector of `in_bits`-bit components into `out`. Exact:
/// the three squares and their sum, one digit-recurrence square root of |v|², per component a
/// digit-recurrence quotient R/√L and the two products of its rounding test, and the rounding.
/// Reciprocal square root: the squares and sum, the normalising shift of |v|², the seed table,
/// each Newton step's three multiplies and subtract, and per component a multiply by 1/|v|, a
/// shift and the rounding.
pub fn normalize_datapath(
    dp: &mut Datapath,
    in_bits: u32,
    out: &Format,
    how: &crate::units::rsqrt::NormalizeConfig,
) {
    let n = in_bits.min(61);
    let o = out.total_bits();
    if how.method == crate::units::rsqrt::NormalizeMethod::Rsqrt {
        let w = how.work_frac_bits;
        let steps = how.newton_steps as u64;
        dp.mul("squares", n, n, 3)
            .adder("|v|²", 2 * n + 2, 2)
            .add("normalise |v|²", Op::Normalize { bits: 2 * n + 2 }, 1)
            .add(
                "rsqrt seed",
                Op::Rom {
                    entries: 1 << how.lut_bits,
                    width: w,
                },
                1,
            )
            .mul("Newton y²", w + 1, w + 1, steps)
            .mul("Newton m·y²", w + 2, w + 1, steps)
            .adder("Newton 3 − m·y²", w + 3, steps)
            .mul("Newton y·(3 − m·y²)/2", w + 1, w + 3, steps)
            .mul("component · 1/|v|", n, w + 1, 3)
            .add("exponent", Op::Shift { bits: o, range: n }, 3)
            .round("unit vector", out, 3);
        return;
    }
    dp.mul("squares", n, n, 3)
        .adder("|v|²", 2 * n + 2, 2)
        .add(
            "√|v|²",
            Op::Recurrence {
                digits: n + 1,
                bits: 2 * n + 2,
            },
            1,
        )
        .add(
            "component / |v|",
            Op::Recurrence {
                digits: o,
                bits: n + 2,
            },
            3,
        )
        .mul("rounding test", o + 1, n + 1, 6)
        .round("unit vector", out, 3);
}

/// a·b of two 3-vectors: three products and their sum.
pub fn dot_datapath(dp: &mut Datapath, a_bits: u32, b_bits: u32) {
    dp.mul("dot products", a_bits, b_bits, 3)
        .adder("dot sum", a_bits + b_bits + 2, 2);
}

/// a × b of two 3-vectors: six products and three differences.
pub fn cross_datapath(dp: &mut Datapath, a_bits: u32, b_bits: u32) {
    dp.mul("cross products", a_bits, b_bits, 6)
        .adder("cross differences", a_bits + b_bits + 1, 3);
}

/// v/|v| at `out` for v given as wide integers at any common scale. Returns None for v = 0.
/// Each component is sign(v_i)·√(v_i²·2^(2·frac)/|v|²) rounded once with `out`'s rounding.
pub fn normalize(v: [i128; 3], out: &Format, overflows: &mut u64) -> Option<IVec3> {
    // Bring the components to at most 61 − frac bits, so that v_i²·2^(2·frac) and |v|² fit a
    // u128 (the dropped bits change the direction by less than 2^−(60 − frac)).
    let big = v.iter().map(|x| x.unsigned_abs()).max().unwrap_or(0);
    if big == 0 {
        return None;
    }
    let bits = 128 - big.leading_zeros();
    let drop = bits.saturating_sub(61u32.saturating_sub(out.frac_bits).max(8));
    let w = v.map(|x| x >> drop);
    // |w_i| < 2^61 after the drop: each square is one 64 × 64-bit product.
    let sq = |x: i128| (x as i64).unsigned_abs() as u128 * (x as i64).unsigned_abs() as u128;
    let len2: u128 = sq(w[0]) + sq(w[1]) + sq(w[2]);
    if len2 == 0 {
        return None;
    }
    let shift = 2 * out.frac_bits as i64;
    let magnitude = match OneRoot::new(len2, out.frac_bits) {
        // One root of |v|² for the whole vector, then a 64-bit quotient per component.
        Some(unit) => unit.component(w, out.rounding),
        None => w.map(|x| {
            let (n, d) = scaled_ratio((x * x) as u128, len2, shift);
            sqrt_ratio(n, d, out.rounding)
        }),
    };
    // Loops, not `array::map`: the compiler keeps these inline.
    let mut unit = [0i64; 3];
    for i in 0..3 {
        let m = out.fit(magnitude[i] as i128, overflows);
        unit[i] = if w[i] < 0 { -m } else { m };
    }
    Some(unit)
}

/// The components' magnitudes |w_i|·2^f/√L (L = |w|²) from one square root of L: with a lower
/// bound S ≤ √L, √L − S < 2^(k+1) (from L's top bits), floor(R/S) for R = |w_i|·2^f is at or
/// above the wanted floor(R/√L) and, when S ≥ 2^(f+k+1), at most two above it (the excess is
/// below 2^f·(√L − S)/S + 1); multiplies take it off and decide the rounding (s²·L ≤ R² and
/// 4R² against (2s + 1)²·L): the same integers as [`sqrt_ratio`] on (w_i²·2^(2f), L). Applies
/// when every product fits a u128 (R² < 2^124). (A tie, R/√L = s + ½, cannot occur for a
/// 3-vector: it needs 4^(f+1) − (2s+1)² ≡ 7 mod 8 to be a sum of two squares.)
struct OneRoot {
    len2: u128,
    root: u64,
    frac: u32,
}

impl OneRoot {
    fn new(len2: u128, frac: u32) -> Option<Self> {
        // |w_i| ≤ √L, so R² = w_i²·2^(2f) ≤ L·2^(2f) < 2^124 bounds every product below.
        if 128 - len2.leading_zeros() + 2 * frac > 124 {
            return None;
        }
        let (root, k) = isqrt_lower_bound(len2);
        (frac + k < 62 && root >= 1u128 << (frac + k + 1)).then_some(OneRoot {
            len2,
            root: root as u64,
            frac,
        })
    }

    fn component(&self, w: [i128; 3], rounding: Rounding) -> [u128; 3] {
        let mut out = [0u128; 3];
        for (o, &x) in out.iter_mut().zip(&w) {
            *o = self.component_one(x, rounding);
        }
        out
    }

    #[inline]
    fn component_one(&self, x: i128, rounding: Rounding) -> u128 {
        // R < √L·2^f < 2^62.
        let r = (x.unsigned_abs() as u64) << self.frac;
        let r2 = r as u128 * r as u128;
        let mut s = (r / self.root) as u128;
        // s ≤ 2^(f+1) + 2, s² < 2^126 / L·L: the products fit (see `new`).
        let mut s2l = s * s * self.len2;
        while s2l > r2 {
            s -= 1;
            s2l = s * s * self.len2;
        }
        if rounding == Rounding::Truncate {
            return s;
        }
        // Round up when 4R² ≥ (2s + 1)²·L, i.e. 4e ≥ (4s + 1)·L for e = R² − s²·L. Now
        // s ≤ R/√L ≤ 2^f and L < 2^(124 − 2f), so (4s + 1)·L < 2^126 + 2^124, and
        // e < (2s + 1)·L makes 4e < 2^127 + 2^126: both fit a u128.
        let e4 = 4 * (r2 - s2l);
        let rhs = (4 * s + 1) * self.len2;
        let (up, tie) = (e4 >= rhs, e4 == rhs);
        let up = up && !(tie && rounding == Rounding::HalfEven && s & 1 == 0);
        s + up as u128
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The per-component definition: sqrt_ratio of (w_i²·2^(2f), |w|²) for each component.
    fn normalize_per_component(v: [i128; 3], out: &Format, overflows: &mut u64) -> Option<IVec3> {
        let big = v.iter().map(|x| x.unsigned_abs()).max().unwrap_or(0);
        if big == 0 {
            return None;
        }
        let bits = 128 - big.leading_zeros();
        let w = v.map(|x| x >> bits.saturating_sub(61u32.saturating_sub(out.frac_bits).max(8)));
        let len2: u128 = w.iter().map(|&x| (x * x) as u128).sum();
        if len2 == 0 {
            return None;
        }
        Some(w.map(|x| {
            let (n, d) = scaled_ratio((x * x) as u128, len2, 2 * out.frac_bits as i64);
            let m = out.fit(sqrt_ratio(n, d, out.rounding) as i128, overflows);
            if x < 0 {
                -m
            } else {
                m
            }
        }))
    }

    /// One root per vector gives the per-component integers and overflow counts, for vectors
    /// of every size (the one-root path and its fallback), every rounding and output width.
    #[test]
    fn one_root_equals_the_per_component_roots() {
        let mut runner = crate::test_support::seeded_runner(41, 6000);
        let modes = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven];
        runner
            .run(
                &(
                    any::<[i128; 3]>(),
                    [0u32..128, 0u32..128, 0u32..128],
                    0u32..40,
                    0usize..3,
                ),
                |(v, sh, frac, mode)| {
                    let v = [v[0] >> sh[0], v[1] >> sh[1], v[2] >> sh[2]];
                    let out = Format::new(1, frac, true).with_rounding(modes[mode]);
                    let (mut a, mut b) = (0, 0);
                    prop_assert_eq!(
                        normalize(v, &out, &mut a),
                        normalize_per_component(v, &out, &mut b)
                    );
                    prop_assert_eq!(a, b);
                    Ok(())
                },
            )
            .unwrap();
        // Axis-aligned and diagonal vectors: exact results and ties of the rounding.
        for frac in [0, 1, 8, 20, 30] {
            for mode in modes {
                let out = Format::new(1, frac, true).with_rounding(mode);
                for v in [
                    [1i128, 0, 0],
                    [3, 4, 0],
                    [1, 1, 0],
                    [1, 1, 1],
                    [-5, 12, 0],
                    [2, 1, 2],
                ] {
                    for scale in [0, 20, 40, 60, 90] {
                        let v = v.map(|x| x << scale);
                        let (mut a, mut b) = (0, 0);
                        assert_eq!(
                            normalize(v, &out, &mut a),
                            normalize_per_component(v, &out, &mut b),
                            "{v:?} frac {frac} {mode:?}"
                        );
                        assert_eq!(a, b);
                    }
                }
            }
        }
    }

    #[test]
    fn normalize_is_within_one_rounding() {
        let out = Format::new(1, 20, true);
        let mut ov = 0;
        for v in [
            [3i128, 4, 0],
            [-1, 1, 1],
            [1 << 70, -(1 << 69), 5],
            [0, 0, -7],
        ] {
            let n = normalize(v, &out, &mut ov).unwrap();
            let l = ((v[0] as f64).powi(2) + (v[1] as f64).powi(2) + (v[2] as f64).powi(2)).sqrt();
            for i in 0..3 {
                let want = v[i] as f64 / l;
                let got = out.to_f64(n[i]);
                assert!(
                    (got - want).abs() <= 0.5 * out.ulp() + 1e-12,
                    "{v:?}: {got} vs {want}"
                );
            }
        }
        assert_eq!(ov, 0);
        assert!(normalize([0, 0, 0], &out, &mut ov).is_none());
    }
}
