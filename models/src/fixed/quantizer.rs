//! Roundings chosen once: a stage unit that always brings values from the same fraction width
//! into the same format builds a [`Quantizer`] (or, for a bare shift, a [`Rounder`]) when it is
//! created, so that the hot loop does no `match` on the rounding mode and no shift arithmetic
//! on the widths; it does a shift, a mask, an add and a compare, the same for every mode. The
//! results are bit for bit those of [`Format::requantize`] and [`super::round_shift_i64`].

use super::{Format, Rounding};

/// Shift right by a fixed amount with a fixed rounding, branch-free for every mode:
/// `floor + ((rem + (floor & odd)) > thresh)`, with (odd, thresh) = (0, 2^s − 1) for truncation
/// (never up), (0, half − 1) for half-up (up when rem ≥ half) and (1, half) for half-even (up
/// above half, or at half from an odd floor).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rounder {
    shift: u32,
    mask: i64,
    odd: i64,
    thresh: i64,
}

/// The (odd, thresh) pair of the rounding formula for a right shift by `shift` (< 127) bits.
fn round_constants(shift: u32, rounding: Rounding) -> (i128, i128) {
    if shift == 0 {
        // rem is 0: never round up (thresh 1 also covers odd = 0 or 1).
        return (0, 1);
    }
    let half = 1i128 << (shift - 1);
    match rounding {
        Rounding::Truncate => (0, (1i128 << shift) - 1),
        Rounding::HalfUp => (0, half - 1),
        Rounding::HalfEven => (1, half),
    }
}

impl Rounder {
    /// A right shift by `shift` (< 63) bits with `rounding`.
    pub fn new(shift: u32, rounding: Rounding) -> Self {
        assert!(shift < 63, "Rounder shift {shift} is beyond an i64");
        let (odd, thresh) = round_constants(shift, rounding);
        Rounder {
            shift,
            mask: (1i64 << shift) - 1,
            odd: odd as i64,
            thresh: thresh as i64,
        }
    }

    pub fn shift(&self) -> u32 {
        self.shift
    }

    /// (odd, bias) with `apply(raw) = floor + ((rem + (floor & odd) + bias) >> shift)`: the
    /// compare as a carry out of the remainder, for arithmetic that rounds several lanes of a
    /// word at once (`lanes`). rem + 1 + bias < 2^(shift + 1), so the carry is 0 or 1.
    pub fn carry_constants(&self) -> (i64, i64) {
        (self.odd, self.mask - self.thresh.min(self.mask))
    }

    /// `round_shift_i64(raw, shift, rounding)`: rem + 1 ≤ 2^shift, so nothing overflows.
    #[inline(always)]
    pub fn apply(&self, raw: i64) -> i64 {
        let floor = raw >> self.shift;
        let rem = raw & self.mask;
        floor + ((rem + (floor & self.odd)) > self.thresh) as i64
    }
}

/// Requantization from a fixed fraction width into a fixed format: rounding by a [`Rounder`]
/// (or an exact left shift into a finer format), then the range check; out-of-range results go
/// through [`Format::fit`] (counted, saturated or wrapped as the format says). Inputs are i64
/// (the fast path of [`Format::requantize`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Quantizer {
    format: Format,
    from_frac: u32,
    shift: Shift,
    lo: i64,
    /// hi − lo: q is in range when q − lo, wrapped to a u64, is at most this (one compare).
    span: u64,
}

/// How a [`Quantizer`] brings its input to the format's resolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Shift {
    /// Fewer fraction bits: a rounded right shift (1 to 62 bits).
    Right(Rounder),
    /// More (or the same) fraction bits: an exact left shift (below 63 bits) while no bit
    /// leaves the i64.
    Left(u32),
    /// Anything else: [`Format::requantize`].
    General,
}

impl Quantizer {
    pub fn new(from_frac: u32, format: Format) -> Self {
        let shift = if from_frac >= format.frac_bits {
            match from_frac - format.frac_bits {
                // The same fraction bits: nothing to round, an exact shift by 0 (cheaper than
                // the rounding formula, and no third arm in the hot match).
                0 => Shift::Left(0),
                s if s < 63 => Shift::Right(Rounder::new(s, format.rounding)),
                _ => Shift::General,
            }
        } else {
            match format.frac_bits - from_frac {
                s if s < 63 => Shift::Left(s),
                _ => Shift::General,
            }
        };
        Quantizer {
            format,
            from_frac,
            shift,
            lo: format.min_raw(),
            span: format.max_raw().wrapping_sub(format.min_raw()) as u64,
        }
    }

    /// `format.requantize(raw, from_frac, overflows)`, bit for bit.
    #[inline(always)]
    pub fn apply(&self, raw: i64, overflows: &mut u64) -> i64 {
        let q = match self.shift {
            Shift::Right(r) => r.apply(raw),
            Shift::Left(s) => {
                let q = raw << s;
                if q >> s != raw {
                    return self.general(raw, overflows);
                }
                q
            }
            Shift::General => return self.general(raw, overflows),
        };
        if q.wrapping_sub(self.lo) as u64 <= self.span {
            q
        } else {
            self.out_of_range(q, overflows)
        }
    }

    /// Whether `apply(raw)` is raw itself, with nothing counted: no fraction bits change and
    /// raw lies in the format's range. Since rounding is monotonic and the range an interval,
    /// a caller that knows this of two values knows it of every value between them.
    #[inline]
    pub fn keeps(&self, raw: i64) -> bool {
        self.shift == Shift::Left(0) && raw.wrapping_sub(self.lo) as u64 <= self.span
    }

    #[cold]
    #[inline(never)]
    fn general(&self, raw: i64, overflows: &mut u64) -> i64 {
        self.format
            .requantize(raw as i128, self.from_frac, overflows)
    }

    #[cold]
    #[inline(never)]
    fn out_of_range(&self, q: i64, overflows: &mut u64) -> i64 {
        self.format.fit(q as i128, overflows)
    }
}

/// [`Quantizer`] for `i128` inputs (products of two raws, plane sums): the same rounding formula
/// on 128 bits, for right shifts below 127; other shifts go through [`Format::requantize`].
/// The results are bit for bit those of `format.requantize(raw, from_frac, ..)`.
///
/// The caller gives a bound on its inputs (|raw| < 2^input_bits, from the formats that make
/// them): when that is at most 63 bits every input takes the i64 path, with no test per value.
/// The width class is chosen once per model, not per value, so the choice is not a branch the
/// machine running the simulator has to predict. A caller whose inputs are bounded wide but
/// nearly always small (texel-space derivatives) can ask for a test per value instead
/// ([`WideQuantizer::narrow_when_fits`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WideQuantizer {
    format: Format,
    from_frac: u32,
    path: Path,
    shift: u32,
    mask: i128,
    odd: i128,
    thresh: i128,
    lo: i128,
    /// hi − lo.
    span: u128,
    /// The same requantization on i64 (the `Narrow` and `Tested` paths).
    narrow: Quantizer,
}

/// How a [`WideQuantizer`] works, chosen at construction (one `match` per value).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Path {
    /// Every input fits an i64, and the shift is to the right below 63 or to the left.
    Narrow,
    /// As `Narrow` for each input that fits an i64, else `Low`.
    Tested,
    /// A right shift below 64: the remainder, odd bit and threshold fit a u64.
    Low,
    /// A right shift from 64 to 126.
    High,
    /// A left shift of a wider input, or a shift beyond 126: [`Format::requantize`].
    General,
}

impl WideQuantizer {
    /// Requantize inputs at `from_frac` fraction bits with |raw| < 2^input_bits into `format`.
    pub fn new(from_frac: u32, format: Format, input_bits: u32) -> Self {
        let shift = from_frac.saturating_sub(format.frac_bits);
        let right = from_frac >= format.frac_bits && shift < 127;
        let path = match (right, shift) {
            // A left shift of an i64 input: the i64 quantizer's exact shift.
            (false, _) if input_bits <= 63 => Path::Narrow,
            (false, _) => Path::General,
            (true, 0..=62) if input_bits <= 63 => Path::Narrow,
            (true, 0..=63) => Path::Low,
            (true, _) => Path::High,
        };
        let mask = if right { (1i128 << shift) - 1 } else { 0 };
        let (odd, thresh) = if right {
            round_constants(shift, format.rounding)
        } else {
            (0, 1)
        };
        WideQuantizer {
            format,
            from_frac,
            path,
            shift,
            mask,
            odd,
            thresh,
            lo: format.min_raw() as i128,
            span: (format.max_raw() - format.min_raw()) as u128,
            narrow: Quantizer::new(from_frac, format),
        }
    }

    /// Take the i64 path for each input that fits one (a test per value), where the bound alone
    /// does not allow it.
    pub fn narrow_when_fits(mut self) -> Self {
        if self.path == Path::Low && self.shift < 63 {
            self.path = Path::Tested;
        }
        self
    }

    pub fn format(&self) -> &Format {
        &self.format
    }

    /// `format.requantize(raw, from_frac, overflows)`, bit for bit.
    #[inline(always)]
    pub fn apply(&self, raw: i128, overflows: &mut u64) -> i64 {
        let q = match self.path {
            Path::Narrow => {
                debug_assert_eq!(raw, raw as i64 as i128, "input beyond the declared bound");
                return self.narrow.apply(raw as i64, overflows);
            }
            Path::Tested if raw == raw as i64 as i128 => {
                return self.narrow.apply(raw as i64, overflows);
            }
            Path::Tested | Path::Low => {
                // shift < 64 here; the mask tells the compiler so (a two-word shift, no select).
                let floor = raw >> (self.shift & 63);
                let rem = raw as u64 & self.mask as u64;
                floor + ((rem + (floor as u64 & self.odd as u64)) > self.thresh as u64) as i128
            }
            Path::High => {
                let floor = raw >> self.shift;
                floor + (((raw & self.mask) + (floor & self.odd)) > self.thresh) as i128
            }
            Path::General => return self.format.requantize(raw, self.from_frac, overflows),
        };
        // lo ≤ q ≤ hi as one unsigned comparison.
        if (q.wrapping_sub(self.lo) as u128) <= self.span {
            q as i64
        } else {
            self.out_of_range(q, overflows)
        }
    }

    /// `apply(raw as i128, overflows)`, bit for bit, for an input the caller has on an i64:
    /// the i64 quantizer directly where the path would take it for such an input (no 128-bit
    /// value is made or tested), else [`Self::apply`].
    #[inline(always)]
    pub fn apply_i64(&self, raw: i64, overflows: &mut u64) -> i64 {
        match self.path {
            Path::Narrow | Path::Tested => self.narrow.apply(raw, overflows),
            _ => self.apply(raw as i128, overflows),
        }
    }

    #[cold]
    #[inline(never)]
    fn out_of_range(&self, q: i128, overflows: &mut u64) -> i64 {
        self.format.fit(q, overflows)
    }
}

/// Requantization into a fixed format from a fraction width known only per value: a unit whose
/// result exponent is data-dependent (the reciprocal's mantissa at `w + p − in_frac` fraction
/// bits). Right shifts below 63 of an i64 take the [`Rounder`] formula with its constants made
/// from the shift per value, (odd, thresh) = (e, (2^s − 1) >> d + e) with (d, e) = (0, 0) for
/// truncation, (1, 0) half-up and (1, 1) half-even, which at s = 0 never rounds up; anything
/// else goes through `requantize_exp`. Bit for bit `requantize_exp(format, raw, from_frac, ..)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExpQuantizer {
    format: Format,
    /// d: the threshold is the mask shifted right by this (0 or 1).
    half: u32,
    /// e: the odd bit taken into the compare (half-even) and added to the threshold.
    odd: i64,
    lo: i64,
    span: u64,
}

impl ExpQuantizer {
    pub fn new(format: Format) -> Self {
        let (half, odd) = match format.rounding {
            Rounding::Truncate => (0, 0),
            Rounding::HalfUp => (1, 0),
            Rounding::HalfEven => (1, 1),
        };
        ExpQuantizer {
            format,
            half,
            odd,
            lo: format.min_raw(),
            span: format.max_raw().wrapping_sub(format.min_raw()) as u64,
        }
    }

    pub fn format(&self) -> &Format {
        &self.format
    }

    /// `requantize_exp(format, raw, from_frac, overflows)`, bit for bit.
    #[inline(always)]
    pub fn apply(&self, raw: i64, from_frac: i64, overflows: &mut u64) -> i64 {
        let shift = from_frac.wrapping_sub(self.format.frac_bits as i64);
        if shift as u64 >= 63 {
            return self.general(raw, from_frac, overflows);
        }
        let mask = (1i64 << shift) - 1;
        let floor = raw >> shift;
        let q =
            floor + (((raw & mask) + (floor & self.odd)) > (mask >> self.half) + self.odd) as i64;
        if q.wrapping_sub(self.lo) as u64 <= self.span {
            q
        } else {
            self.format.fit(q as i128, overflows)
        }
    }

    #[cold]
    #[inline(never)]
    fn general(&self, raw: i64, from_frac: i64, overflows: &mut u64) -> i64 {
        crate::units::requantize_exp(&self.format, raw as i128, from_frac, overflows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixed::{round_shift_i64 as reference, Overflow};
    use proptest::prelude::*;

    const MODES: [Rounding; 3] = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven];

    #[test]
    fn rounder_is_round_shift_at_every_shift_and_tie() {
        for rounding in MODES {
            for shift in 0..63 {
                let r = Rounder::new(shift, rounding);
                let one = 1i64 << shift;
                let half = one >> 1;
                for base in [-3i64, -2, -1, 0, 1, 2, 3, 1 << 20, -(1 << 20)] {
                    let Some(b) = base.checked_mul(one) else {
                        continue;
                    };
                    for off in [0, 1, half - 1, half, half + 1, one - 1] {
                        let Some(x) = b.checked_add(off.max(0)) else {
                            continue;
                        };
                        assert_eq!(
                            r.apply(x),
                            reference(x, shift, rounding),
                            "{rounding:?} shift {shift} x {x}"
                        );
                    }
                }
                for x in [i64::MIN, i64::MAX, i64::MIN + 1, i64::MAX - 1] {
                    assert_eq!(r.apply(x), reference(x, shift, rounding));
                }
            }
        }
    }

    #[test]
    fn quantizer_is_requantize() {
        let mut runner = crate::test_support::seeded_runner(57, 4000);
        runner
            .run(
                &(
                    any::<i64>(),
                    0u32..64,
                    1u32..20,
                    0u32..20,
                    0usize..3,
                    any::<bool>(),
                    any::<bool>(),
                    0u32..64,
                ),
                |(raw, sh, ib, fb, mode, signed, wrap, from)| {
                    let raw = raw >> sh;
                    let format = crate::test_support::test_format(ib, fb, signed, mode, wrap);
                    let q = Quantizer::new(from, format);
                    let (mut a, mut b) = (0, 0);
                    prop_assert_eq!(
                        q.apply(raw, &mut a),
                        format.requantize(raw as i128, from, &mut b)
                    );
                    prop_assert_eq!(a, b);
                    Ok(())
                },
            )
            .unwrap();
    }

    /// The same fraction bits (no rounding, `Shift::Left(0)`): every mode, at and beyond the
    /// range's edges, counted and saturated or wrapped as `requantize` does.
    #[test]
    fn quantizer_without_shift_is_requantize() {
        let mut checked = 0;
        for mode in 0..3 {
            for (signed, wrap) in [(false, false), (true, false), (true, true), (false, true)] {
                let format = crate::test_support::test_format(6, 5, signed, mode, wrap);
                let q = Quantizer::new(5, format);
                assert_eq!(q.shift, Shift::Left(0));
                let (lo, hi) = (format.min_raw(), format.max_raw());
                for edge in [lo, hi, 0, i64::MIN / 2, i64::MAX / 2] {
                    for raw in edge.saturating_sub(3)..=edge.saturating_add(3) {
                        let (mut a, mut b) = (0, 0);
                        let got = q.apply(raw, &mut a);
                        assert_eq!(got, format.requantize(raw as i128, 5, &mut b), "{raw}");
                        assert_eq!(a, b, "{raw}");
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 300);
    }

    #[test]
    fn exp_quantizer_is_requantize_exp() {
        let mut runner = crate::test_support::seeded_runner(59, 6000);
        runner
            .run(
                &(
                    any::<i64>(),
                    0u32..64,
                    1u32..30,
                    0u32..40,
                    0usize..3,
                    any::<bool>(),
                    any::<bool>(),
                    -80i64..140,
                ),
                |(raw, sh, ib, fb, mode, signed, wrap, from)| {
                    let raw = raw >> sh;
                    let format = crate::test_support::test_format(ib, fb, signed, mode, wrap);
                    let q = ExpQuantizer::new(format);
                    let (mut a, mut b) = (0, 0);
                    prop_assert_eq!(
                        q.apply(raw, from, &mut a),
                        crate::units::requantize_exp(&format, raw as i128, from, &mut b)
                    );
                    prop_assert_eq!(a, b);
                    Ok(())
                },
            )
            .unwrap();
        // Exact ties and their neighbours at every shift the fast path takes, and its edges.
        for rounding in MODES {
            let format = Format::new(20, 4, true).with_rounding(rounding);
            let q = ExpQuantizer::new(format);
            // Shifts below 63 (the fast path; the property test above covers the rest).
            for shift in 0..63i64 {
                let one = 1i64 << shift;
                for base in [-3i64, -2, -1, 0, 1, 2, 3] {
                    for off in [0, 1, (one >> 1) - 1, one >> 1, (one >> 1) + 1, one - 1] {
                        let Some(x) = base
                            .checked_mul(one)
                            .and_then(|b| b.checked_add(off.max(0)))
                        else {
                            continue;
                        };
                        let (mut a, mut b) = (0, 0);
                        assert_eq!(
                            q.apply(x, 4 + shift, &mut a),
                            crate::units::requantize_exp(&format, x as i128, 4 + shift, &mut b),
                            "{rounding:?} shift {shift} x {x}"
                        );
                        assert_eq!(a, b);
                    }
                }
            }
        }
    }

    #[test]
    fn wide_quantizer_is_requantize() {
        let mut runner = crate::test_support::seeded_runner(58, 6000);
        runner
            .run(
                &(
                    any::<i128>(),
                    0u32..128,
                    1u32..40,
                    0u32..40,
                    0usize..3,
                    any::<bool>(),
                    any::<bool>(),
                    0u32..140,
                ),
                |(raw, sh, ib, fb, mode, signed, wrap, from)| {
                    let raw = raw >> sh;
                    let format = Format::new(ib.min(62 - fb.min(61)), fb.min(61), signed)
                        .with_rounding(MODES[mode])
                        .with_overflow(if wrap {
                            Overflow::Wrap
                        } else {
                            Overflow::Saturate
                        });
                    let bits = 128 - raw.unsigned_abs().leading_zeros();
                    // The bound as declared (tight), and a loose one (the 128-bit path).
                    for q in [
                        WideQuantizer::new(from, format, bits),
                        WideQuantizer::new(from, format, 127),
                        WideQuantizer::new(from, format, 127).narrow_when_fits(),
                    ] {
                        let (mut a, mut b) = (0, 0);
                        prop_assert_eq!(q.apply(raw, &mut a), format.requantize(raw, from, &mut b));
                        prop_assert_eq!(a, b);
                    }
                    Ok(())
                },
            )
            .unwrap();
        // Exact ties and their neighbours at every shift and mode.
        for rounding in MODES {
            let format = Format::new(10, 4, true).with_rounding(rounding);
            for shift in 0..127u32 {
                let one = 1i128 << shift;
                for base in [-3i128, -2, -1, 0, 1, 2, 3] {
                    let Some(b) = base.checked_mul(one) else {
                        continue;
                    };
                    for off in [0, 1, (one >> 1) - 1, one >> 1, (one >> 1) + 1, one - 1] {
                        let Some(x) = b.checked_add(off.max(0)) else {
                            continue;
                        };
                        let bits = 128 - x.unsigned_abs().leading_zeros();
                        for q in [
                            WideQuantizer::new(4 + shift, format, bits),
                            WideQuantizer::new(4 + shift, format, 127),
                            WideQuantizer::new(4 + shift, format, 127).narrow_when_fits(),
                        ] {
                            let (mut a, mut b) = (0, 0);
                            assert_eq!(
                                q.apply(x, &mut a),
                                format.requantize(x, 4 + shift, &mut b),
                                "{rounding:?} shift {shift} x {x}"
                            );
                            assert_eq!(a, b);
                        }
                    }
                }
            }
        }
    }
}
