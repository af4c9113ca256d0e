//! Quality against the ground truth: PSNR, mean and max error over the whole image, over the
//! surface (the pixels with geometry), over the band of surface rows nearest the horizon (or the
//! rows a user gives) and over a user's mask.

use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::Serialize;

/// Where quality is measured besides the whole frame, and the radiance peak: the defaults are
/// texsim's own rules; `--mask`, `--band` and `--peak` replace them with a user's.
#[derive(Clone, Debug, PartialEq)]
pub struct Regions {
    /// A user's mask (true = measured) and its file, for the report.
    pub mask: Option<Mask>,
    /// Surface rows (first, last; inclusive; row 0 at the top) that replace the horizon band
    /// (8-bit quality) and the far half (linear radiance).
    pub band: Option<[u32; 2]>,
    /// The linear radiance that is the PSNR peak (1.0 = output level 255).
    pub peak: f64,
}

impl Default for Regions {
    fn default() -> Self {
        Regions {
            mask: None,
            band: None,
            peak: 1.0,
        }
    }
}

/// A user's mask: a PNG of the frame's size, measured where a colour channel is 128 or more.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    pub file: String,
    pub keep: Vec<bool>,
}

impl Mask {
    /// Read a mask for a `width`×`height` frame.
    pub fn load(path: &Path, width: u32, height: u32) -> Result<Mask> {
        let img = image::open(path)
            .with_context(|| format!("cannot read the mask {}", path.display()))?
            .to_rgba8();
        if img.dimensions() != (width, height) {
            bail!(
                "the mask {} is {}x{}, the trace is {width}x{height}",
                path.display(),
                img.width(),
                img.height()
            );
        }
        let keep: Vec<bool> = img
            .pixels()
            .map(|p| p.0[..3].iter().any(|&c| c >= 128))
            .collect();
        if !keep.iter().any(|&k| k) {
            bail!(
                "the mask {} keeps no pixel (white, any colour channel >= 128, is measured)",
                path.display()
            );
        }
        Ok(Mask {
            file: path.display().to_string(),
            keep,
        })
    }
}

/// `--band FIRST-LAST`: rows, inclusive, checked against the frame's height.
pub fn parse_band(spec: &str, height: u32) -> Result<[u32; 2]> {
    let parse = |x: &str| {
        x.trim()
            .parse::<u32>()
            .with_context(|| format!("--band {spec}: `{x}` is not a row number"))
    };
    let (a, b) = spec
        .split_once('-')
        .with_context(|| format!("--band {spec}: expected FIRST-LAST, e.g. 96-191"))?;
    let (first, last) = (parse(a)?, parse(b)?);
    if first > last || last >= height {
        bail!("--band {spec}: expected 0 <= FIRST <= LAST < {height} (the frame's height)");
    }
    Ok([first, last])
}

/// `--peak`: a finite positive radiance.
pub fn check_peak(peak: f64) -> Result<f64> {
    if !(peak.is_finite() && peak > 0.0) {
        bail!("--peak {peak}: expected a finite radiance above 0 (1 = output level 255)");
    }
    Ok(peak)
}

/// The first and last of the rows with geometry in the band: `share` of them nearest the
/// horizon (the topmost), or the rows a user gave.
fn band_rows(
    width: usize,
    covered: &[bool],
    share: f64,
    given: Option<[u32; 2]>,
) -> Option<[u32; 2]> {
    if given.is_some() {
        return given;
    }
    let rows: Vec<u32> = (0..covered.len() / width)
        .filter(|&y| covered[y * width..(y + 1) * width].iter().any(|&c| c))
        .map(|y| y as u32)
        .collect();
    let band = ((rows.len() as f64 * share).ceil() as usize).min(rows.len());
    (band > 0).then(|| [rows[0], rows[band - 1]])
}

/// Errors of an 8-bit image against a float truth (both in 0..=255 levels), RGB channels.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Quality {
    pub pixels: u64,
    pub psnr_db: f64,
    pub mean_abs_error: f64,
    pub max_abs_error: f64,
}

/// Image quality over the whole frame, the horizon band and (given) a user's mask.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct QualityReport {
    /// Every pixel, the background included.
    pub whole: Quality,
    /// The pixels with geometry.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surface: Option<Quality>,
    /// The surface pixels of `band_rows`: by default the `BAND_SHARE` of surface rows nearest
    /// the horizon (the topmost rows with geometry), or the rows of `--band`.
    pub horizon_band: Quality,
    pub band_rows: [u32; 2],
    /// How the band was chosen: `share 0.15` or `--band`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_rule: Option<String>,
    /// The pixels of a user's mask (`--mask`), background included where the mask says so.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mask: Option<MaskQuality>,
}

/// Quality inside a user's mask.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MaskQuality {
    pub file: String,
    pub quality: Quality,
    /// Linear radiance only: Σ radiance / Σ truth radiance inside the mask.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub energy_ratio: Option<f64>,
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

/// `covered` marks the pixels that show geometry (the band is chosen from those rows). The
/// default regions, reported as before (whole frame and band only).
pub fn quality(width: u32, img: &[[u8; 4]], truth: &[[f64; 4]], covered: &[bool]) -> QualityReport {
    let w = width as usize;
    let rows = band_rows(w, covered, BAND_SHARE, None);
    let [lo, hi] = rows.unwrap_or([0, 0]);
    QualityReport {
        whole: measure(img, truth, |_| true),
        horizon_band: measure(img, truth, |i| {
            let y = (i / w) as u32;
            rows.is_some() && covered[i] && y >= lo && y <= hi
        }),
        band_rows: [lo, hi],
        ..Default::default()
    }
}

/// [`quality`] with a user's regions: the surface, the band's rule and the mask reported too.
pub fn quality_in(
    width: u32,
    img: &[[u8; 4]],
    truth: &[[f64; 4]],
    covered: &[bool],
    regions: &Regions,
) -> QualityReport {
    let w = width as usize;
    let rows = band_rows(w, covered, BAND_SHARE, regions.band);
    let [lo, hi] = rows.unwrap_or([0, 0]);
    QualityReport {
        whole: measure(img, truth, |_| true),
        surface: Some(measure(img, truth, |i| covered[i])),
        horizon_band: measure(img, truth, |i| {
            let y = (i / w) as u32;
            rows.is_some() && covered[i] && y >= lo && y <= hi
        }),
        band_rows: [lo, hi],
        band_rule: Some(match regions.band {
            Some(_) => "--band".into(),
            None => format!("share {BAND_SHARE}"),
        }),
        mask: regions.mask.as_ref().map(|m| MaskQuality {
            file: m.file.clone(),
            quality: measure(img, truth, |i| m.keep[i]),
            energy_ratio: None,
        }),
    }
}

/// Linear-radiance quality of a shaded image (radiance · 255 per channel, unclamped) against
/// the truth, over the surface (`whole`: the pixels with geometry) and over the far half of the
/// surface (the half of the rows with geometry nearest the horizon, or the rows of `--band`).
/// PSNR takes radiance `peak` (default 1.0 = output level 255) as its peak; the energy ratio is
/// Σ radiance / Σ truth radiance over the far half (1 = the reflection's energy kept).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RadianceReport {
    pub whole: Quality,
    pub far_half: Quality,
    pub far_rows: [u32; 2],
    pub far_energy_ratio: f64,
    /// The PSNR's peak radiance, when not 1 (`--peak`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak: Option<f64>,
    /// `--band` when it chose `far_rows`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_rule: Option<String>,
    /// The pixels of a user's mask, with their energy ratio.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mask: Option<MaskQuality>,
}

fn measure_f64(
    img: &[[f64; 4]],
    truth: &[[f64; 4]],
    peak: f64,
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
            10.0 * ((255.0 * peak).powi(2) / mse).log10()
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
    radiance_quality_in(width, img, truth, covered, &Regions::default())
}

/// [`radiance_quality`] with a user's regions and peak.
pub fn radiance_quality_in(
    width: u32,
    img: &[[f64; 4]],
    truth: &[[f64; 4]],
    covered: &[bool],
    regions: &Regions,
) -> RadianceReport {
    let w = width as usize;
    let rows = band_rows(w, covered, 0.5, regions.band);
    let [lo, hi] = rows.unwrap_or([0, 0]);
    let peak = regions.peak;
    let (whole, _) = measure_f64(img, truth, peak, |i| covered[i]);
    let (far_half, ratio) = measure_f64(img, truth, peak, |i| {
        let y = (i / w) as u32;
        rows.is_some() && covered[i] && y >= lo && y <= hi
    });
    RadianceReport {
        whole,
        far_half,
        far_rows: [lo, hi],
        far_energy_ratio: ratio,
        peak: (peak != 1.0).then_some(peak),
        band_rule: regions.band.map(|_| "--band".into()),
        mask: regions.mask.as_ref().map(|m| {
            let (quality, ratio) = measure_f64(img, truth, peak, |i| m.keep[i]);
            MaskQuality {
                file: m.file.clone(),
                quality,
                energy_ratio: Some(ratio),
            }
        }),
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
