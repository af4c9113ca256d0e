//! Vector unit: dot and cross products as exact integer sums of products, and normalisation in
//! which every component is one exactly rounded √(v_i²/|v|²) with v_i's sign (the square-root
//! unit's ratio mode), so a unit vector's components are each within one rounding of the exact
//! v/|v| and no reciprocal square root is approximated.

use crate::fixed::Format;
use crate::stages::roughness::scaled_ratio;
use crate::units::sqrt::sqrt_ratio;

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
    let len2: u128 = w.iter().map(|&x| (x * x) as u128).sum();
    if len2 == 0 {
        return None;
    }
    let shift = 2 * out.frac_bits as i64;
    Some(w.map(|x| {
        let (n, d) = scaled_ratio((x * x) as u128, len2, shift);
        let m = out.fit(sqrt_ratio(n, d, out.rounding) as i128, overflows);
        if x < 0 {
            -m
        } else {
            m
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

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
