//! Quality against the ground truth: PSNR, mean and max error over the whole image and over the
//! band of surface rows nearest the horizon.

use serde::Serialize;

/// Errors of an 8-bit image against a float truth (both in 0..=255 levels), RGB channels.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Quality {
    pub pixels: u64,
    pub psnr_db: f64,
    pub mean_abs_error: f64,
    pub max_abs_error: f64,
}

/// Image quality over the whole frame and over the horizon band.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct QualityReport {
    pub whole: Quality,
    /// The `band_share` of surface rows nearest the horizon (the topmost rows with geometry).
    pub horizon_band: Quality,
    pub band_rows: [u32; 2],
}

/// Share of surface rows in the horizon band.
pub const BAND_SHARE: f64 = 0.15;

fn measure(img: &[[u8; 4]], truth: &[[f64; 4]], keep: impl Fn(usize) -> bool) -> Quality {
    let mut n = 0u64;
    let mut se = 0.0;
    let mut ae = 0.0;
    let mut max: f64 = 0.0;
    for (i, (a, t)) in img.iter().zip(truth).enumerate() {
        if !keep(i) {
            continue;
        }
        n += 1;
        for c in 0..3 {
            let d = a[c] as f64 - t[c];
            se += d * d;
            ae += d.abs();
            max = max.max(d.abs());
        }
    }
    let count = (3 * n).max(1) as f64;
    let mse = se / count;
    Quality {
        pixels: n,
        psnr_db: if mse > 0.0 {
            10.0 * (255.0 * 255.0 / mse).log10()
        } else {
            f64::INFINITY
        },
        mean_abs_error: ae / count,
        max_abs_error: max,
    }
}

/// `covered` marks the pixels that show geometry (the band is chosen from those rows).
pub fn quality(width: u32, img: &[[u8; 4]], truth: &[[f64; 4]], covered: &[bool]) -> QualityReport {
    let w = width as usize;
    let rows: Vec<u32> = (0..img.len() / w)
        .filter(|&y| covered[y * w..(y + 1) * w].iter().any(|&c| c))
        .map(|y| y as u32)
        .collect();
    let band = ((rows.len() as f64 * BAND_SHARE).ceil() as usize).min(rows.len());
    let (lo, hi) = if band > 0 {
        (rows[0], rows[band - 1])
    } else {
        (0, 0)
    };
    QualityReport {
        whole: measure(img, truth, |_| true),
        horizon_band: measure(img, truth, |i| {
            let y = (i / w) as u32;
            band > 0 && covered[i] && y >= lo && y <= hi
        }),
        band_rows: [lo, hi],
    }
}

/// Linear-radiance quality of a shaded image (radiance · 255 per channel, unclamped) against
/// the truth, over the whole frame and over the far half of the surface (the half of the rows
/// with geometry nearest the horizon). PSNR takes radiance 1.0 (255) as its peak; the energy
/// ratio is Σ radiance / Σ truth radiance over the far half (1 = the reflection's energy kept).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RadianceReport {
    pub whole: Quality,
    pub far_half: Quality,
    pub far_rows: [u32; 2],
    pub far_energy_ratio: f64,
}

fn measure_f64(
    img: &[[f64; 4]],
    truth: &[[f64; 4]],
    keep: impl Fn(usize) -> bool,
) -> (Quality, f64) {
    let mut n = 0u64;
    let (mut se, mut ae, mut max) = (0.0, 0.0, 0.0f64);
    let (mut e_img, mut e_truth) = (0.0, 0.0);
    for (i, (a, t)) in img.iter().zip(truth).enumerate() {
        if !keep(i) {
            continue;
        }
        n += 1;
        for c in 0..3 {
            let d = a[c] - t[c];
            se += d * d;
            ae += d.abs();
            max = max.max(d.abs());
            e_img += a[c];
            e_truth += t[c];
        }
    }
    let count = (3 * n).max(1) as f64;
    let mse = se / count;
    let q = Quality {
        pixels: n,
        psnr_db: if mse > 0.0 {
            10.0 * (255.0 * 255.0 / mse).log10()
        } else {
            f64::INFINITY
        },
        mean_abs_error: ae / count,
        max_abs_error: max,
    };
    (
        q,
        if e_truth > 0.0 {
            e_img / e_truth
        } else {
            f64::NAN
        },
    )
}

/// See [`RadianceReport`]. `covered` marks the pixels with geometry.
pub fn radiance_quality(
    width: u32,
    img: &[[f64; 4]],
    truth: &[[f64; 4]],
    covered: &[bool],
) -> RadianceReport {
    let w = width as usize;
    let rows: Vec<u32> = (0..img.len() / w)
        .filter(|&y| covered[y * w..(y + 1) * w].iter().any(|&c| c))
        .map(|y| y as u32)
        .collect();
    let half = rows.len().div_ceil(2);
    let (lo, hi) = if half > 0 {
        (rows[0], rows[half - 1])
    } else {
        (0, 0)
    };
    let (whole, _) = measure_f64(img, truth, |i| covered[i]);
    let (far_half, ratio) = measure_f64(img, truth, |i| {
        let y = (i / w) as u32;
        half > 0 && covered[i] && y >= lo && y <= hi
    });
    RadianceReport {
        whole,
        far_half,
        far_rows: [lo, hi],
        far_energy_ratio: ratio,
    }
}

/// An image against a reference image of the same trace (another model's, by default `wide`,
/// or the float reference's): what a narrower model gives up against the exact one, apart from
/// the truth's own noise. RGB channels of every pixel, in 8-bit output levels.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ImageDiff {
    /// The reference: a model name, or `float` for the float reference.
    pub against: String,
    pub pixels: u64,
    /// PSNR over RGB (peak 255); `null` in JSON (infinite) when the images are identical.
    pub psnr_db: f64,
    /// The largest difference of any channel, in output levels.
    pub max_difference: u8,
    /// Pixels with any channel different.
    pub differing_pixels: u64,
    /// Pixels by their largest channel difference: 0, 1, 2, 3–4, 5–8, …, 129–255.
    pub histogram: Vec<DiffBucket>,
    /// Shaded scenes: PSNR of the unclamped linear radiance (·255) of the shaded pixels, peak
    /// 255 (radiance 1.0), against the reference's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radiance_psnr_db: Option<f64>,
}

/// One bucket of [`ImageDiff::histogram`]: pixels whose largest difference is in `from..=to`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DiffBucket {
    pub from: u8,
    pub to: u8,
    pub pixels: u64,
}

/// The histogram's bucket of a difference: 0, 1, 2, then powers of two.
fn bucket_of(d: u8) -> usize {
    match d {
        0 => 0,
        d => (u8::BITS - (d - 1).leading_zeros()) as usize + 1,
    }
}

/// The unclamped radiance images of a shaded scene (measured, reference) and the pixels that
/// have one.
pub type RadiancePair<'a> = (&'a [[f64; 4]], &'a [[f64; 4]], &'a [bool]);

/// `img` against `reference` (same size); `hdr` the two unclamped radiance images of a shaded
/// scene with the pixels that have one.
pub fn image_diff(
    against: &str,
    img: &[[u8; 4]],
    reference: &[[u8; 4]],
    hdr: Option<RadiancePair>,
) -> ImageDiff {
    let mut histogram: Vec<DiffBucket> = (0..10)
        .map(|b| {
            let (from, to) = match b {
                0 => (0, 0),
                1 => (1, 1),
                b => (
                    (1u16 << (b - 2)) as u8 + 1,
                    ((1u16 << (b - 1)).min(255)) as u8,
                ),
            };
            DiffBucket {
                from,
                to,
                pixels: 0,
            }
        })
        .collect();
    let (mut se, mut max, mut differing) = (0u64, 0u8, 0u64);
    for (a, b) in img.iter().zip(reference) {
        let mut px = 0u8;
        for c in 0..3 {
            let d = a[c].abs_diff(b[c]);
            se += d as u64 * d as u64;
            px = px.max(d);
        }
        max = max.max(px);
        differing += (px > 0) as u64;
        histogram[bucket_of(px)].pixels += 1;
    }
    let n = img.len().min(reference.len()) as u64;
    let psnr = |se: f64, count: f64| {
        if se > 0.0 {
            10.0 * (255.0 * 255.0 * count / se).log10()
        } else {
            f64::INFINITY
        }
    };
    let radiance_psnr_db = hdr.map(|(a, b, shaded)| {
        let (mut se, mut count) = (0.0, 0.0);
        for ((x, y), &keep) in a.iter().zip(b).zip(shaded) {
            if keep {
                for c in 0..3 {
                    se += (x[c] - y[c]) * (x[c] - y[c]);
                }
                count += 3.0;
            }
        }
        psnr(se, count)
    });
    ImageDiff {
        against: against.to_string(),
        pixels: n,
        psnr_db: psnr(se as f64, (3 * n).max(1) as f64),
        max_difference: max,
        differing_pixels: differing,
        histogram,
        radiance_psnr_db,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_diff_counts_levels_pixels_and_buckets() {
        let reference = vec![[100u8, 100, 100, 255]; 8];
        let mut img = reference.clone();
        img[1][0] = 101; // 1 level
        img[2][1] = 97; // 3 levels
        img[3][2] = 200; // 100 levels
        img[4][3] = 0; // alpha is not compared
        let d = image_diff("wide", &img, &reference, None);
        assert_eq!(
            (d.pixels, d.differing_pixels, d.max_difference),
            (8, 3, 100)
        );
        let mse = (1.0 + 9.0 + 10000.0) / 24.0;
        assert!((d.psnr_db - 10.0 * (255.0f64 * 255.0 / mse).log10()).abs() < 1e-9);
        let counts: Vec<(u8, u8, u64)> = d
            .histogram
            .iter()
            .filter(|b| b.pixels > 0)
            .map(|b| (b.from, b.to, b.pixels))
            .collect();
        assert_eq!(counts, vec![(0, 0, 5), (1, 1, 1), (3, 4, 1), (65, 128, 1)]);
        assert_eq!(d.histogram.last().map(|b| (b.from, b.to)), Some((129, 255)));
        assert_eq!(
            image_diff("wide", &reference, &reference, None).psnr_db,
            f64::INFINITY
        );
        // Radiance over the shaded pixels only.
        let a = vec![[10.0, 10.0, 10.0, 0.0]; 2];
        let b = vec![[10.0, 10.0, 11.0, 0.0], [99.0, 0.0, 0.0, 0.0]];
        let r = image_diff(
            "wide",
            &img[..2],
            &reference[..2],
            Some((&a, &b, &[true, false])),
        );
        let want = 10.0 * (255.0f64 * 255.0 * 3.0).log10();
        assert!((r.radiance_psnr_db.unwrap() - want).abs() < 1e-9);
    }

    #[test]
    fn psnr_of_known_error() {
        // Every channel off by 1 level: MSE 1, PSNR = 20·log10(255) ≈ 48.13 dB.
        let img = vec![[11u8, 11, 11, 255]; 16];
        let truth = vec![[10.0, 10.0, 10.0, 255.0]; 16];
        let q = quality(4, &img, &truth, &[true; 16]);
        assert!((q.whole.psnr_db - 48.1308).abs() < 1e-3);
        assert_eq!(q.whole.max_abs_error, 1.0);
        // 4 rows covered: the band is ⌈0.6⌉ = 1 row.
        assert_eq!(q.band_rows, [0, 0]);
        assert_eq!(q.horizon_band.pixels, 4);
    }

    #[test]
    fn radiance_far_half_and_energy() {
        // 4 rows of 2 pixels; rows 0 and 1 are the far half. The image is 10% too bright there.
        let truth = vec![[100.0, 100.0, 100.0, 255.0]; 8];
        let mut img = truth.clone();
        for p in &mut img[..4] {
            *p = [110.0, 110.0, 110.0, 255.0];
        }
        let r = radiance_quality(2, &img, &truth, &[true; 8]);
        assert_eq!(r.far_rows, [0, 1]);
        assert_eq!(r.far_half.pixels, 4);
        assert!((r.far_energy_ratio - 1.1).abs() < 1e-12);
        assert!((r.far_half.psnr_db - 10.0 * (255.0f64 * 255.0 / 100.0).log10()).abs() < 1e-9);
        assert!((r.whole.psnr_db - r.far_half.psnr_db - 10.0 * 2f64.log10()).abs() < 1e-9);
    }
}
