//! The bilinear lerps of four 8-bit channels in one machine word (SWAR), for the widths where
//! every intermediate fits its lane: the same integers as the channel-by-channel lerps of the
//! sampler, in a third of the instructions.
//!
//! The row lerp of texels p, q by a weight a at t fraction bits, p·2^t + (q − p)·a, is
//! p·(2^t − a) + q·a: two products of non-negative lanes, at most 255·2^t, so with t ≤ 8 the
//! four channels' rows fit four 16-bit lanes of a `u64` and no lane carries into the next (the
//! lanes hold channels 0, 2, 1, 3: the cheapest spread of a texel's bytes). The column lerp
//! r0 + round((r1 − r0)·b / 2^t) is taken from S = r0·(2^t − b) + r1·b (< 2^24, in two 32-bit
//! lanes per word: the even 16-bit lanes, channels 0 and 1, and the odd ones, 2 and 3): S has
//! the low bits and, up to r0, the high bits of the signed product, so the rounding is the
//! [`Rounder`]'s own formula applied per lane (the parity the ties-to-even rule needs is that
//! of ⌊S / 2^t⌋ − r0).
//!
//! The same lanes serve the colours after the filter ([`Packed`]): the trilinear lerp between
//! two levels and a probe loop's sum and rounded average ([`LaneRounder`]), where the colour
//! format and the LOD fraction leave every lane below 2^32.

use super::{Rounder, Rounding};

/// Every 16-bit lane's low byte (one channel of a texel per lane).
const BYTE_LANES: u64 = 0x00FF_00FF_00FF_00FF;
/// The even 16-bit lanes (0 and 2), each the low half of a 32-bit lane.
const EVEN_LANES: u64 = 0x0000_FFFF_0000_FFFF;
/// Each 32-bit lane's bit 0.
const LOW_BIT_LANES: u64 = 0x0000_0001_0000_0001;

/// Which column lerp the widths give.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Column {
    /// The colour format has exactly the weights' fraction bits: the column lerp rounds by t.
    Rounded(LaneRounder),
    /// The colour format has at least twice the weights' fraction bits beyond the texels':
    /// the column lerp drops nothing, and the result is S·2^(cf − 2t).
    Exact { left: u32 },
}

/// Four colour channels in two words of 32-bit lanes: `lo` holds channels 0 and 1, `hi`
/// channels 2 and 3 (the layout the column lerp leaves them in), each in 0..2^32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Packed {
    lo: u64,
    hi: u64,
}

impl Packed {
    /// Channels 0..=3, each in 0..2^32.
    #[inline(always)]
    pub fn from_channels(c: [i64; 4]) -> Self {
        let lane = |x: i64| x as u64 & 0xFFFF_FFFF;
        Packed {
            lo: lane(c[0]) | lane(c[1]) << 32,
            hi: lane(c[2]) | lane(c[3]) << 32,
        }
    }

    #[inline(always)]
    pub fn channels(self) -> [i64; 4] {
        [
            self.lo & 0xFFFF_FFFF,
            self.lo >> 32,
            self.hi & 0xFFFF_FFFF,
            self.hi >> 32,
        ]
        .map(|x| x as i64)
    }

    /// self + other·2^shift, lane by lane: the caller keeps every lane's sum below 2^32.
    #[inline(always)]
    pub fn add_shifted(self, other: Packed, shift: u32) -> Packed {
        Packed {
            lo: self.lo + (other.lo << shift),
            hi: self.hi + (other.hi << shift),
        }
    }
}

/// A right shift by t (1..=31) bits of every 32-bit lane with a [`Rounder`]'s rounding, its
/// compare taken as a carry out of the remainder (`Rounder::carry_constants`): rem + 1 + bias
/// < 2^(t + 1) ≤ 2^32, so no lane carries into the next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LaneRounder {
    t: u32,
    /// Per lane: the tie rule's parity mask (1 for ties to even, else 0) and the bias.
    odd: u64,
    bias: u64,
    /// Per lane: the quotient's 32 − t bits and the remainder's t bits.
    floor_mask: u64,
    rem_mask: u64,
}

impl LaneRounder {
    /// `None` for shifts outside 1..=31.
    pub fn new(t: u32, rounding: Rounding) -> Option<Self> {
        if !(1..=31).contains(&t) {
            return None;
        }
        let (odd, bias) = Rounder::new(t, rounding).carry_constants();
        let per_lane = |x: u64| x * LOW_BIT_LANES;
        Some(LaneRounder {
            t,
            odd: per_lane(odd as u64),
            bias: per_lane(bias as u64),
            floor_mask: per_lane((1 << (32 - t)) - 1),
            rem_mask: per_lane((1 << t) - 1),
        })
    }

    /// Per lane, ⌊s / 2^t⌋ rounded up as the rounding says, where the tie's parity is that of
    /// ⌊s / 2^t⌋ − base: `base` holds the lanes of a value whose multiple of 2^t is in s (a
    /// lerp's first operand), 0 for a plain shift.
    #[inline(always)]
    fn round(&self, s: u64, base: u64) -> u64 {
        let t = self.t;
        let floor = (s >> t) & self.floor_mask;
        let rem = s & self.rem_mask;
        // ⌊(s − base·2^t) / 2^t⌋ = floor − base: its parity is floor's xor base's.
        let parity = (floor ^ base) & self.odd;
        floor + (((rem + parity + self.bias) >> t) & LOW_BIT_LANES)
    }

    /// Each channel shifted right by t with the rounding (`Rounder::apply` per channel).
    #[inline(always)]
    pub fn shift(&self, p: Packed) -> Packed {
        Packed {
            lo: self.round(p.lo, 0),
            hi: self.round(p.hi, 0),
        }
    }

    /// a + round((b − a)·w / 2^t) per channel, w in 0..=2^t (the sampler's level lerp), for
    /// channels below 2^(32 − t): a·(2^t − w) + b·w is a·2^t + (b − a)·w, below 2^32.
    #[inline(always)]
    pub fn lerp(&self, a: Packed, b: Packed, w: u64) -> Packed {
        let v = (1u64 << self.t) - w;
        Packed {
            lo: self.round(a.lo * v + b.lo * w, a.lo),
            hi: self.round(a.hi * v + b.hi * w, a.hi),
        }
    }
}

/// The four-channel bilinear filter of 8-bit texels, where the widths allow it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LaneLerp {
    /// The weights' fraction bits (the texel coordinate's), 1..=8.
    weight_bits: u32,
    column: Column,
}

impl LaneLerp {
    /// The filter at weights of `weight_bits` fraction bits into a colour format of
    /// `color_frac_bits` with `rounding`, or `None` where a lane could overflow or the rows'
    /// results are shifted (those widths keep the channel-by-channel lerps).
    pub fn new(weight_bits: u32, color_frac_bits: u32, rounding: Rounding) -> Option<Self> {
        if !(1..=8).contains(&weight_bits) {
            return None;
        }
        let t = weight_bits;
        let column = if color_frac_bits == t {
            Column::Rounded(LaneRounder::new(t, rounding)?)
        } else if color_frac_bits >= 2 * t {
            Column::Exact {
                left: color_frac_bits - 2 * t,
            }
        } else {
            return None;
        };
        Some(LaneLerp {
            weight_bits,
            column,
        })
    }

    /// The texels (x0,y0), (x1,y0), (x0,y1), (x1,y1) filtered by the weights a (along x) and
    /// b (along y), both in 0..2^t: per channel, the colour-format value the sampler's lerps
    /// give.
    #[inline(always)]
    pub fn bilinear(&self, texels: &[[u8; 4]; 4], a: i64, b: i64) -> [i64; 4] {
        let (lo, hi) = self.columns(texels, a, b);
        let out = Packed { lo, hi }.channels();
        match self.column {
            Column::Exact { left } => out.map(|x| x << left),
            Column::Rounded(_) => out,
        }
    }

    /// As [`bilinear`](Self::bilinear), packed: for colour formats of at most 24 fraction bits
    /// (an exact column lerp's S·2^(cf − 2t) is below 2^(8 + cf)).
    #[inline(always)]
    pub fn bilinear_packed(&self, texels: &[[u8; 4]; 4], a: i64, b: i64) -> Packed {
        let (lo, hi) = self.columns(texels, a, b);
        match self.column {
            Column::Exact { left } => Packed {
                lo: lo << left,
                hi: hi << left,
            },
            Column::Rounded(_) => Packed { lo, hi },
        }
    }

    /// The column lerps' results in two words of 32-bit lanes (before an exact lerp's shift).
    #[inline(always)]
    fn columns(&self, texels: &[[u8; 4]; 4], a: i64, b: i64) -> (u64, u64) {
        let t = self.weight_bits;
        let one = 1u64 << t;
        let (a, b) = (a as u64, b as u64);
        let [p0, q0, p1, q1] = texels.map(spread);
        // The rows in 16-bit lanes (each < 2^16), then split into 32-bit lanes, two channels a
        // word.
        let r0 = p0 * (one - a) + q0 * a;
        let r1 = p1 * (one - a) + q1 * a;
        let (r0_lo, r0_hi) = (r0 & EVEN_LANES, (r0 >> 16) & EVEN_LANES);
        let (r1_lo, r1_hi) = (r1 & EVEN_LANES, (r1 >> 16) & EVEN_LANES);
        let s_lo = r0_lo * (one - b) + r1_lo * b;
        let s_hi = r0_hi * (one - b) + r1_hi * b;
        match self.column {
            Column::Rounded(round) => (round.round(s_lo, r0_lo), round.round(s_hi, r0_hi)),
            Column::Exact { .. } => (s_lo, s_hi),
        }
    }
}

/// A texel's four channels into the low bytes of four 16-bit lanes: channels 0, 2, 1, 3 in
/// lanes 0 to 3 (bytes 0..3 and, shifted by 24, 3..6: every other byte kept).
#[inline(always)]
fn spread(texel: [u8; 4]) -> u64 {
    let x = u32::from_le_bytes(texel) as u64;
    (x | (x << 24)) & BYTE_LANES
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sampler's channel-by-channel lerps (`SamplerUnit::filter` with an exact row lerp).
    fn scalar(texels: &[[u8; 4]; 4], a: i64, b: i64, t: u32, cf: u32, r: Rounding) -> [i64; 4] {
        let rounder = Rounder::new(t, r);
        let left = cf - t;
        let row = |p: i64, q: i64| (p << cf) + (((q - p) * a) << left);
        [0, 1, 2, 3].map(|ch| {
            let c = texels.map(|t| t[ch] as i64);
            let (r0, r1) = (row(c[0], c[1]), row(c[2], c[3]));
            r0 + rounder.apply((r1 - r0) * b)
        })
    }

    /// A small deterministic generator (no dependency for a test's random texels).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            self.0 >> 33
        }
    }

    #[test]
    fn lanes_equal_the_channel_lerps_at_every_width_and_rounding() {
        let mut rng = Lcg(7);
        let mut checked = 0;
        for rounding in [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven] {
            for t in 1..=8 {
                for cf in t..=2 * t + 3 {
                    let Some(lanes) = LaneLerp::new(t, cf, rounding) else {
                        assert!(cf > t && cf < 2 * t, "t {t} cf {cf} refused");
                        continue;
                    };
                    for i in 0..4000 {
                        // Extremes first (0 and 255 in every channel, every weight's ends),
                        // then random texels.
                        let texels: [[u8; 4]; 4] = if i < 16 {
                            std::array::from_fn(|k| [if (i >> k) & 1 == 1 { 255 } else { 0 }; 4])
                        } else {
                            std::array::from_fn(|_| std::array::from_fn(|_| rng.next() as u8))
                        };
                        let w = 1u64 << t;
                        let (a, b) = match i % 5 {
                            0 => (0, 0),
                            1 => (w as i64 - 1, w as i64 - 1),
                            _ => ((rng.next() % w) as i64, (rng.next() % w) as i64),
                        };
                        assert_eq!(
                            lanes.bilinear(&texels, a, b),
                            scalar(&texels, a, b, t, cf, rounding),
                            "t {t} cf {cf} {rounding:?} a {a} b {b} texels {texels:?}"
                        );
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 100_000);
    }

    /// The lanes' rounded shift and lerp are the [`Rounder`]'s, per channel, at every shift and
    /// rounding, with lane values at their limits (a carry into the next lane would show).
    #[test]
    fn lane_rounder_is_the_rounder_per_channel() {
        let mut rng = Lcg(11);
        let mut checked = 0;
        for rounding in [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven] {
            assert_eq!(LaneRounder::new(0, rounding), None);
            assert_eq!(LaneRounder::new(32, rounding), None);
            for t in 1..=31u32 {
                let lanes = LaneRounder::new(t, rounding).unwrap();
                let r = Rounder::new(t, rounding);
                // Colours below 2^(32 − t), so that a lerp's a·(2^t − w) + b·w stays in a lane.
                let top = (1u64 << (32 - t)) - 1;
                for i in 0..600 {
                    let pick = |rng: &mut Lcg, m: u64| match i % 4 {
                        0 => m,
                        1 => 0,
                        _ => (rng.next() << 31 | rng.next()) % (m + 1),
                    };
                    let a: [i64; 4] = std::array::from_fn(|_| pick(&mut rng, top) as i64);
                    let b: [i64; 4] = std::array::from_fn(|_| pick(&mut rng, top) as i64);
                    let w = pick(&mut rng, 1 << t) as i64;
                    let got =
                        lanes.lerp(Packed::from_channels(a), Packed::from_channels(b), w as u64);
                    let want: [i64; 4] =
                        std::array::from_fn(|ch| a[ch] + r.apply((b[ch] - a[ch]) * w));
                    assert_eq!(
                        got.channels(),
                        want,
                        "t {t} {rounding:?} a {a:?} b {b:?} w {w}"
                    );
                    // Any lane value for the plain shift.
                    let s: [i64; 4] =
                        std::array::from_fn(|_| pick(&mut rng, u32::MAX as u64) as i64);
                    let got = lanes.shift(Packed::from_channels(s)).channels();
                    assert_eq!(got, s.map(|x| r.apply(x)), "t {t} {rounding:?} s {s:?}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 50_000);
    }

    #[test]
    fn wide_weights_and_shifted_rows_keep_the_channel_lerps() {
        assert_eq!(LaneLerp::new(9, 9, Rounding::HalfEven), None);
        assert_eq!(LaneLerp::new(0, 8, Rounding::HalfEven), None);
        assert_eq!(LaneLerp::new(4, 6, Rounding::HalfEven), None);
        assert!(LaneLerp::new(4, 8, Rounding::HalfEven).is_some());
        assert!(LaneLerp::new(8, 8, Rounding::Truncate).is_some());
    }
}
