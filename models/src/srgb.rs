//! sRGB ↔ linear: the decode table the sampler reads before filtering, and the encode used when
//! a MIP level of an sRGB texture is made (box filtering in linear light, as drivers do).
//!
//! Both are tables of integers, in texel units (0..=255) at `frac_bits` fraction bits. The
//! entries are computed once from the sRGB transfer function; to be the same on every machine
//! they must not depend on the last bits of `powf`, so [`decode_table`] is checked (test
//! `tables_have_no_near_ties`) to keep every entry at least 1e-6 away from a rounding tie for
//! every width texsim accepts: any `powf` accurate to 1e-12 gives the same integers.

/// Largest decode width (fraction bits of the linear value) a model may ask for.
pub const MAX_SRGB_FRAC_BITS: u32 = 16;

/// The sRGB transfer function (IEC 61966-2-1): code in [0, 1] → linear in [0, 1].
pub fn to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear in [0, 1] → sRGB value in [0, 1] (the inverse of [`to_linear`]).
pub fn to_srgb(l: f64) -> f64 {
    if l <= 0.0031308 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// The exact linear value of code `c` in texel units: 255·to_linear(c / 255).
pub fn linear_f64(c: u8) -> f64 {
    255.0 * to_linear(c as f64 / 255.0)
}

/// The 256 linear values in texel units, as f64 (the float reference's decode).
pub fn linear_table_f64() -> &'static [f64; 256] {
    static TABLE: std::sync::OnceLock<[f64; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|c| linear_f64(c as u8)))
}

/// The decode table: code → round(255·to_linear(code/255)·2^frac_bits), round to nearest.
pub fn decode_table(frac_bits: u32) -> [u32; 256] {
    let scale = (1u64 << frac_bits) as f64;
    std::array::from_fn(|c| (linear_f64(c as u8) * scale).round() as u32)
}

/// The 255 thresholds of the encoder at `frac_bits`: entry k is the smallest linear value
/// (texel units at `frac_bits`) that encodes to code k + 1, i.e. the ceiling of the linear
/// value of the midpoint code k + ½. Encoding is then a count, exactly round-to-nearest in the
/// sRGB domain of the integer linear value.
pub fn encode_thresholds(frac_bits: u32) -> Vec<u64> {
    let scale = (1u64 << frac_bits) as f64;
    (0..255)
        .map(|k| (255.0 * to_linear((k as f64 + 0.5) / 255.0) * scale).ceil() as u64)
        .collect()
}

/// Encode a linear value (texel units at the thresholds' width) to an sRGB code.
pub fn encode(linear: u64, thresholds: &[u64]) -> u8 {
    thresholds.partition_point(|&t| t <= linear) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_have_no_near_ties() {
        for f in 0..=MAX_SRGB_FRAC_BITS {
            let scale = (1u64 << f) as f64;
            for c in 0..=255u8 {
                let x = linear_f64(c) * scale;
                let frac = x - x.floor();
                assert!((frac - 0.5).abs() > 1e-6, "decode c = {c} f = {f}: {x}");
            }
            for k in 0..255 {
                let x = 255.0 * to_linear((k as f64 + 0.5) / 255.0) * scale;
                let frac = x - x.floor();
                assert!(
                    frac > 1e-6 && frac < 1.0 - 1e-6,
                    "encode k = {k} f = {f}: {x}"
                );
            }
        }
    }

    #[test]
    fn ends_and_linear_segment() {
        let t = decode_table(4);
        assert_eq!(t[0], 0);
        assert_eq!(t[255], 255 << 4);
        // Code 10 is on the linear segment: 10/12.92 = 0.774 texel units → 12.38/16 → 12.
        assert_eq!(t[10], 12);
        // Monotonic at every width.
        for f in 0..=MAX_SRGB_FRAC_BITS {
            let t = decode_table(f);
            assert!(t.windows(2).all(|w| w[0] <= w[1]), "f = {f}");
        }
        // At 8 fraction bits every code decodes to a distinct value.
        let t = decode_table(8);
        assert!(t.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn encode_inverts_decode() {
        for f in [8, 12, 16] {
            let (d, th) = (decode_table(f), encode_thresholds(f));
            for c in 0..=255u8 {
                assert_eq!(encode(d[c as usize] as u64, &th), c, "f = {f}");
            }
            assert_eq!(encode(0, &th), 0);
            assert_eq!(encode(u64::MAX, &th), 255);
        }
        // Mid-grey in linear light (0.5) is sRGB 188 (0.7354·255 = 187.5 → 188).
        let th = encode_thresholds(16);
        assert_eq!(encode(((127.5) * 65536.0) as u64, &th), 188);
    }
}
