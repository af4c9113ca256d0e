//! The environment probes' lobe weights (`effects.env_weights = "gauss"`) **(ours)**.
//!
//! Footprint assembly and EXT place N probes along the footprint's major axis and average them
//! with equal weights: a box over the axis. The roughness lobe is a Gaussian, so `gauss` weighs
//! probe i by g(t_i) = exp(−t_i²/(2σ²)), t_i ∈ (−1, 1) its position in units of half the major
//! axis (footprint: t = k_i/N, EXT: t = k_i/(N + 1), k_i = [`probe_multiplier`]) and σ =
//! `effects.env_lobe_sigma`.
//!
//! The fixed model reads the weights from a table (a ROM in hardware) with one row per probe
//! count: the integers w_i of row N sum to exactly 2^B (B = `effects.env_weight_bits`), so the
//! fetch's division by the total weight stays a shift, and a constant environment filters to
//! the constant exactly. Each row is the exact weights 2^B·g_i/Σg rounded by largest remainder
//! (symmetric: mirrored probes share a weight; an odd row's centre takes the odd unit). The
//! float twin uses the exact weights g_i/Σg. The table's error is known from its entries:
//! [`LobeWeights::l1_error`] = Σ_i |w_i/2^B − g_i/Σg| per row, and since both rows sum to one,
//! |Σ_i (w_i/2^B − g_i/Σg)·c_i| ≤ ½·l1·(max c − min c) for any probe colours c_i.
//!
//! The exponential is a Taylor series in f64 with only +, ×, ÷ (no platform `exp`), so the table
//! is the same on every machine.

use super::aniso::probe_multiplier;
use crate::config::{EffectsConfig, EnvWeights, FilterKind};

/// The largest probe count a table row exists for (the probe caps' limit).
pub const MAX_PROBES: u32 = 64;

/// exp(−x) for x ≥ 0 by halving x until it is below 1/16, a 20-term Taylor series, and
/// squaring back: basic IEEE operations only, so the same bits on every platform (relative
/// error below 1e-12 for the table's x ≤ 128: each squaring doubles it).
pub fn exp_neg(x: f64) -> f64 {
    assert!(x >= 0.0 && x.is_finite(), "exp_neg({x})");
    let mut y = x;
    let mut halvings = 0;
    while y > 1.0 / 16.0 {
        y *= 0.5;
        halvings += 1;
    }
    let (mut term, mut sum) = (1.0f64, 1.0f64);
    for n in 1..20 {
        term *= -y / n as f64;
        sum += term;
    }
    for _ in 0..halvings {
        sum *= sum;
    }
    sum
}

/// The table of both probe rules' rows, for N = 1..=[`MAX_PROBES`].
#[derive(Clone, Debug, PartialEq)]
pub struct LobeWeights {
    pub bits: u32,
    pub sigma: f64,
    /// [rule][N − 1][i]: rule 0 footprint assembly (t = k/N), rule 1 EXT (t = k/(N + 1)).
    fixed: [Vec<Vec<u64>>; 2],
    float: [Vec<Vec<f64>>; 2],
    l1: [Vec<f64>; 2],
}

fn rule(kind: FilterKind) -> usize {
    (kind == FilterKind::Ext) as usize
}

impl LobeWeights {
    /// The table of `e`, or `None` for equal weights.
    pub fn of(e: &EffectsConfig) -> Option<Self> {
        (e.env_weights == EnvWeights::Gauss).then(|| Self::new(e.env_weight_bits, e.env_lobe_sigma))
    }

    pub fn new(bits: u32, sigma: f64) -> Self {
        let mut fixed: [Vec<Vec<u64>>; 2] = Default::default();
        let mut float: [Vec<Vec<f64>>; 2] = Default::default();
        let mut l1: [Vec<f64>; 2] = Default::default();
        for (r, kind) in [FilterKind::Footprint, FilterKind::Ext]
            .into_iter()
            .enumerate()
        {
            for n in 1..=MAX_PROBES {
                let span = if r == 0 { n } else { n + 1 } as f64;
                let g: Vec<f64> = (0..n)
                    .map(|i| {
                        let t = probe_multiplier(kind, n, i) as f64 / span;
                        exp_neg(t * t / (2.0 * sigma * sigma))
                    })
                    .collect();
                let total: f64 = g.iter().sum();
                let exact: Vec<f64> = g.iter().map(|x| x / total).collect();
                let row = round_row(&exact, bits);
                let one = (1u64 << bits) as f64;
                l1[r].push(
                    row.iter()
                        .zip(&exact)
                        .map(|(&w, &x)| (w as f64 / one - x).abs())
                        .sum(),
                );
                fixed[r].push(row);
                float[r].push(exact);
            }
        }
        LobeWeights {
            bits,
            sigma,
            fixed,
            float,
            l1,
        }
    }

    /// Probe i's integer weight out of 2^bits among n probes.
    #[inline(always)]
    pub fn fixed(&self, kind: FilterKind, n: u32, i: u32) -> u64 {
        self.fixed[rule(kind)][(n.clamp(1, MAX_PROBES) - 1) as usize][i as usize]
    }

    /// Probe i's exact weight among n probes (the row sums to 1).
    #[inline(always)]
    pub fn float(&self, kind: FilterKind, n: u32, i: u32) -> f64 {
        self.float[rule(kind)][(n.clamp(1, MAX_PROBES) - 1) as usize][i as usize]
    }

    /// Σ_i |w_i/2^bits − exact_i| of row n.
    pub fn l1_error(&self, kind: FilterKind, n: u32) -> f64 {
        self.l1[rule(kind)][(n.clamp(1, MAX_PROBES) - 1) as usize]
    }

    /// Table entries a unit with this probe rule and cap stores (mirrored probes share one):
    /// footprint rows are the powers of two up to the cap, EXT rows every count.
    /// A trilinear selection (one probe) stores none.
    pub fn rom_entries(kind: FilterKind, max_probes: u32) -> u64 {
        if !matches!(kind, FilterKind::Footprint | FilterKind::Ext) {
            return 0;
        }
        let max = max_probes.clamp(1, MAX_PROBES);
        (2..=max)
            .filter(|n| kind == FilterKind::Ext || n.is_power_of_two())
            .map(|n| n.div_ceil(2) as u64)
            .sum()
    }
}

/// Exact weights (summing to 1) as integers summing to 2^bits: floors, then the remaining units
/// to the largest remainders, mirrored pairs together (an odd row's centre takes an odd unit).
fn round_row(exact: &[f64], bits: u32) -> Vec<u64> {
    let n = exact.len();
    let one = 1u64 << bits;
    if n == 1 {
        return vec![one];
    }
    let half = n / 2;
    // The mirrored pairs' exact value (their mean: the rule is symmetric, so they are equal up
    // to the f64 rounding of the positions).
    let pair = |i: usize| 0.5 * (exact[i] + exact[n - 1 - i]) * one as f64;
    let mut w = vec![0u64; n];
    let mut rem: Vec<(f64, usize)> = Vec::with_capacity(half);
    for i in 0..half {
        let x = pair(i);
        let f = x.floor();
        w[i] = f as u64;
        w[n - 1 - i] = f as u64;
        rem.push((x - f, i));
    }
    let mut left = one - w.iter().sum::<u64>();
    if n % 2 == 1 {
        let x = exact[half] * one as f64;
        let f = x.floor() as u64;
        w[half] = f.min(left);
        left -= w[half];
        if left % 2 == 1 {
            w[half] += 1;
            left -= 1;
        }
    }
    // Largest remainders first; ties to the pair nearer the centre.
    rem.sort_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
    let mut k = 0;
    while left >= 2 {
        let i = rem[k % rem.len()].1;
        w[i] += 1;
        w[n - 1 - i] += 1;
        left -= 2;
        k += 1;
    }
    if left == 1 {
        // Only an odd row can be left with one unit, and its centre took it above.
        w[half] += 1;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_neg_matches_the_platform_exp() {
        for i in 0..2000 {
            let x = i as f64 * 0.013;
            let (a, b) = (exp_neg(x), (-x).exp());
            assert!((a - b).abs() <= 1e-12 * b, "{x}: {a} vs {b}");
        }
    }

    #[test]
    fn rows_sum_to_a_power_of_two_and_are_symmetric_and_close() {
        for bits in [2, 6, 12, 16] {
            for sigma in [0.0625, 0.3, 0.5, 1.0, 4.0] {
                let l = LobeWeights::new(bits, sigma);
                for kind in [FilterKind::Footprint, FilterKind::Ext] {
                    for n in 1..=MAX_PROBES {
                        let row: Vec<u64> = (0..n).map(|i| l.fixed(kind, n, i)).collect();
                        assert_eq!(row.iter().sum::<u64>(), 1 << bits, "{bits} {sigma} {n}");
                        for i in 0..n as usize {
                            assert_eq!(row[i], row[n as usize - 1 - i]);
                            let x = l.float(kind, n, i as u32) * (1u64 << bits) as f64;
                            // Floors plus at most one unit per entry.
                            assert!((row[i] as f64 - x).abs() <= 2.0, "{bits} {sigma} {n} {i}");
                        }
                        let fsum: f64 = (0..n).map(|i| l.float(kind, n, i)).sum();
                        assert!((fsum - 1.0).abs() < 1e-12);
                        assert!(l.l1_error(kind, n) <= 2.0 * n as f64 / (1u64 << bits) as f64);
                    }
                }
            }
        }
        // The centre outweighs the ends.
        let l = LobeWeights::new(12, 0.5);
        assert!(l.fixed(FilterKind::Footprint, 16, 7) > 4 * l.fixed(FilterKind::Footprint, 16, 0));
        assert_eq!(
            LobeWeights::rom_entries(FilterKind::Footprint, 16),
            1 + 2 + 4 + 8
        );
        assert_eq!(LobeWeights::rom_entries(FilterKind::Ext, 4), 1 + 2 + 2);
        assert_eq!(LobeWeights::rom_entries(FilterKind::Trilinear, 16), 0);
    }
}
