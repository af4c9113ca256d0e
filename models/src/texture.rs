//! Texture memory contents: the texels of each MIP level as the texture unit reads them, and the
//! box-filtered pyramid built at load.
//!
//! Both the fixed-point model and the float reference read these same stored texels: the pyramid
//! is data in texture memory (as a driver would generate it), not arithmetic of the texture unit.
//! It is built with integer arithmetic only, so it is the same on every machine. A texture of a
//! block format keeps its texels decoded (`formats`), so the filter reads 8-bit codes whatever
//! the format; the format's bits per texel are what the cycle model stores.

use serde::{Deserialize, Serialize};

use crate::formats::{ColorSpace, TexelFormat};
use crate::wide::WideLevel;

/// How texel indices outside a level are mapped back into it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WrapMode {
    #[default]
    Repeat,
    Clamp,
    Mirror,
}

impl WrapMode {
    /// Map an integer texel index into `0..size` (size ≥ 1).
    #[inline]
    pub fn apply(self, index: i64, size: u32) -> u32 {
        let n = size as i64;
        let i = match self {
            // Power-of-two sizes wrap with a mask (two's complement makes it a true modulo).
            WrapMode::Repeat if size.is_power_of_two() => index & (n - 1),
            WrapMode::Repeat => index.rem_euclid(n),
            WrapMode::Clamp => index.clamp(0, n - 1),
            WrapMode::Mirror => {
                // Period 2n: 0..n forwards, n..2n backwards (mirrored repeat).
                let m = index.rem_euclid(2 * n);
                if m < n {
                    m
                } else {
                    2 * n - 1 - m
                }
            }
        };
        i as u32
    }

    /// The indices `index` and `index + 1`, mapped: a bilinear footprint's two columns (or
    /// rows). One test of the mode and size for both.
    #[inline(always)]
    pub fn pair(self, index: i64, size: u32) -> [u32; 2] {
        if self == WrapMode::Repeat && size.is_power_of_two() {
            let mask = size as i64 - 1;
            return [(index & mask) as u32, ((index + 1) & mask) as u32];
        }
        [self.apply(index, size), self.apply(index + 1, size)]
    }
}

/// One MIP level: `width`×`height` texels of four 8-bit codes, row-major. In an sRGB level the
/// RGB codes are sRGB-encoded (the sampler decodes them); alpha is always linear. A level of a
/// 16-bit or float format also keeps its channels' codes (`wide`): those are what the sampler
/// and the float reference read, and `texels` is their 8-bit view.
#[derive(Clone, Debug, PartialEq)]
pub struct Level {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[u8; 4]>,
    pub color_space: ColorSpace,
    pub wide: Option<WideLevel>,
}

impl Level {
    #[inline]
    pub fn texel(&self, x: u32, y: u32) -> [u8; 4] {
        self.texels[(y * self.width + x) as usize]
    }

    /// A texel in linear texel units (0..=255): sRGB RGB codes decoded exactly, in f64 (the
    /// float reference and the truth).
    #[inline]
    pub fn texel_f64(&self, x: u32, y: u32) -> [f64; 4] {
        if let Some(w) = &self.wide {
            let c = w.codes[(y * self.width + x) as usize];
            return c.map(|code| crate::wide::decode_f64(w.kind, code));
        }
        let t = self.texel(x, y);
        match self.color_space {
            ColorSpace::Linear => t.map(|c| c as f64),
            ColorSpace::Srgb => {
                let lin = crate::srgb::linear_table_f64();
                [
                    lin[t[0] as usize],
                    lin[t[1] as usize],
                    lin[t[2] as usize],
                    t[3] as f64,
                ]
            }
        }
    }
}

/// A texture with its full MIP pyramid, level 0 first, down to 1×1.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub levels: Vec<Level>,
    /// How the texels are stored in memory (the cycle model's bytes; decoded in `levels`).
    pub format: TexelFormat,
    /// Level 0's first channel at 16 bits, when the source had 16 bits per channel (a 16-bit
    /// PNG): what a `height` bump map reads instead of the 8-bit texels. Part of the hash.
    pub source16: Option<Vec<u16>>,
}

/// Why a texture could not be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TextureError {
    #[error("texture size {width}x{height} is invalid (expected 1..=65536 on each side)")]
    BadSize { width: u32, height: u32 },
    #[error(
        "format {0} has no sRGB variant (color_space = \"srgb\" needs rgba8, r8, rg8, bc1, bc3 or bc7)"
    )]
    NoSrgb(&'static str),
    #[error("level {level} has {got} bytes of data, expected {need}")]
    ShortLevel { level: u32, got: usize, need: usize },
    #[error("texture data has {got} texels, expected {expected} for {width}x{height}")]
    BadLength {
        got: usize,
        expected: usize,
        width: u32,
        height: u32,
    },
}

impl Texture {
    /// Build an RGBA8 linear texture and its pyramid from level-0 texels (row-major).
    pub fn from_rgba8(width: u32, height: u32, texels: Vec<[u8; 4]>) -> Result<Self, TextureError> {
        Self::stored(
            width,
            height,
            texels,
            TexelFormat::Rgba8,
            ColorSpace::Linear,
        )
    }

    /// Build a texture of `format` in `space` from RGBA8 source texels: the source pyramid is
    /// box-filtered (in linear light for sRGB), then each level is stored in the format, as a
    /// driver makes the levels of a compressed texture.
    pub fn stored(
        width: u32,
        height: u32,
        texels: Vec<[u8; 4]>,
        format: TexelFormat,
        space: ColorSpace,
    ) -> Result<Self, TextureError> {
        check_level(width, height, texels.len())?;
        if space == ColorSpace::Srgb && !format.allows_srgb() {
            return Err(TextureError::NoSrgb(format.name()));
        }
        if format.wide().is_some() {
            // Widen the 8-bit source exactly (c/255) and store it in the wide format.
            let values = texels.iter().map(|t| t.map(|c| c as f64 / 255.0)).collect();
            return Self::stored_wide(width, height, values, format);
        }
        let mut source = Level {
            width,
            height,
            texels,
            color_space: space,
            wide: None,
        };
        let mut levels = Vec::new();
        loop {
            let next = (source.width > 1 || source.height > 1).then(|| downsample(&source));
            let stored = match format {
                TexelFormat::Rgba8 => source.texels,
                _ => format.store(source.width, source.height, &source.texels),
            };
            levels.push(Level {
                texels: stored,
                ..source
            });
            match next {
                Some(n) => source = n,
                None => break,
            }
        }
        Ok(Texture {
            levels,
            format,
            source16: None,
        })
    }

    /// Build a texture of a 16-bit or float `format` from level-0 source values (1.0 = full
    /// scale, row-major RGBA; an 8-bit source is c/255, a 16-bit one c/65535, a float file's
    /// values as they are): the source pyramid is box-filtered in f64 (the same weights as the
    /// 8-bit pyramid's), and each level encoded once. Linear only: these formats have no sRGB
    /// variant.
    pub fn stored_wide(
        width: u32,
        height: u32,
        values: Vec<[f64; 4]>,
        format: TexelFormat,
    ) -> Result<Self, TextureError> {
        check_level(width, height, values.len())?;
        let kind = format
            .wide()
            .expect("stored_wide of a format with 8-bit codes");
        let (mut w, mut h, mut source) = (width, height, values);
        let mut levels = Vec::new();
        loop {
            let (codes, texels) = format.store_wide(&source);
            levels.push(Level {
                width: w,
                height: h,
                texels,
                color_space: ColorSpace::Linear,
                wide: Some(WideLevel { kind, codes }),
            });
            if w == 1 && h == 1 {
                break;
            }
            (source, w, h) = downsample_f64(&source, w, h);
        }
        Ok(Texture {
            levels,
            format,
            source16: None,
        })
    }

    /// Build a texture from levels already stored in `format` (a DDS file's data: each level's
    /// bytes as the memory holds them, level 0 first, little-endian), decoded as the texture
    /// unit reads them. Levels the file does not have are made from its last one as
    /// [`Self::stored`] makes a pyramid. Refused: a level whose bytes are short.
    pub fn from_stored_levels(
        width: u32,
        height: u32,
        format: TexelFormat,
        space: ColorSpace,
        data: &[&[u8]],
    ) -> Result<Self, TextureError> {
        if width == 0 || height == 0 || width > 65536 || height > 65536 {
            return Err(TextureError::BadSize { width, height });
        }
        if space == ColorSpace::Srgb && !format.allows_srgb() {
            return Err(TextureError::NoSrgb(format.name()));
        }
        let mut levels: Vec<Level> = Vec::new();
        for (i, bytes) in data.iter().enumerate() {
            let (w, h) = ((width >> i).max(1), (height >> i).max(1));
            let need = format.level_bytes(w, h);
            if bytes.len() < need {
                return Err(TextureError::ShortLevel {
                    level: i as u32,
                    got: bytes.len(),
                    need,
                });
            }
            let (texels, wide) = format.decode_level(w, h, &bytes[..need]);
            levels.push(Level {
                width: w,
                height: h,
                texels,
                color_space: space,
                wide,
            });
            if w == 1 && h == 1 {
                break;
            }
        }
        let last = levels.last().expect("at least one level");
        if last.width > 1 || last.height > 1 {
            // The rest of the chain from the last level, as a driver would make it.
            let rest = match format.wide() {
                Some(_) => {
                    let values = (0..last.height)
                        .flat_map(|y| (0..last.width).map(move |x| (x, y)))
                        .map(|(x, y)| last.texel_f64(x, y).map(|c| c / 255.0))
                        .collect();
                    Self::stored_wide(last.width, last.height, values, format)?
                }
                None => Self::stored(last.width, last.height, last.texels.clone(), format, space)?,
            };
            levels.extend(rest.levels.into_iter().skip(1));
        }
        Ok(Texture {
            levels,
            format,
            source16: None,
        })
    }

    pub fn color_space(&self) -> ColorSpace {
        self.levels[0].color_space
    }

    pub fn level_count(&self) -> u32 {
        self.levels.len() as u32
    }

    pub fn width(&self) -> u32 {
        self.levels[0].width
    }

    pub fn height(&self) -> u32 {
        self.levels[0].height
    }

    /// FNV-1a (64 bit) over the size and level-0 texels (as stored and decoded), preceded by
    /// the format and colour space unless they are RGBA8 linear: what a trace records to detect
    /// a stale texture.
    pub fn content_hash(&self) -> u64 {
        let l0 = &self.levels[0];
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |b: u8| {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        };
        if (self.format, l0.color_space) != (TexelFormat::Rgba8, ColorSpace::Linear) {
            let srgb = if l0.color_space == ColorSpace::Srgb {
                "-srgb"
            } else {
                ""
            };
            for b in self.format.name().bytes().chain(srgb.bytes()).chain([0]) {
                eat(b);
            }
        }
        for b in l0
            .width
            .to_le_bytes()
            .into_iter()
            .chain(l0.height.to_le_bytes())
        {
            eat(b);
        }
        for t in &l0.texels {
            for &b in t {
                eat(b);
            }
        }
        for c in l0.wide.iter().flat_map(|w| &w.codes) {
            for b in c.iter().flat_map(|x| x.to_le_bytes()) {
                eat(b);
            }
        }
        for v in self.source16.iter().flatten() {
            for b in v.to_le_bytes() {
                eat(b);
            }
        }
        h
    }
}

/// A level 0 of `width`×`height` (each side 1..=65536) with `len` texels.
fn check_level(width: u32, height: u32, len: usize) -> Result<(), TextureError> {
    if width == 0 || height == 0 || width > 65536 || height > 65536 {
        return Err(TextureError::BadSize { width, height });
    }
    let expected = width as usize * height as usize;
    if len != expected {
        return Err(TextureError::BadLength {
            got: len,
            expected,
            width,
            height,
        });
    }
    Ok(())
}

/// Next level: size ⌊n/2⌋ (at least 1) on each axis, each texel the box-filtered average of the
/// source area it covers. For even sizes that is the plain 2×2 average; for odd sizes a texel
/// covers a fractional number of source texels and the overlaps are the weights. Weights are
/// exact integers (source coordinates scaled by the destination size), rounding is half-up.
/// An sRGB level's RGB is averaged in linear light (the decode table at 16 fraction bits) and
/// encoded back to the nearest code.
fn downsample(src: &Level) -> Level {
    let w = (src.width / 2).max(1);
    let h = (src.height / 2).max(1);
    let wx = box_weights(src.width, w);
    let wy = box_weights(src.height, h);
    let srgb = (src.color_space == ColorSpace::Srgb).then(|| {
        let f = crate::srgb::MAX_SRGB_FRAC_BITS;
        (
            crate::srgb::decode_table(f),
            crate::srgb::encode_thresholds(f),
        )
    });
    let mut texels = Vec::with_capacity((w * h) as usize);
    for row_w in &wy {
        for col_w in &wx {
            let mut acc = [0u64; 4];
            let mut total = 0u64;
            for &(sy, wyv) in row_w {
                for &(sx, wxv) in col_w {
                    let wgt = wxv * wyv;
                    let t = src.texel(sx, sy);
                    for c in 0..4 {
                        let v = match &srgb {
                            Some((decode, _)) if c < 3 => decode[t[c] as usize] as u64,
                            _ => t[c] as u64,
                        };
                        acc[c] += wgt * v;
                    }
                    total += wgt;
                }
            }
            let mut out = [0u8; 4];
            for c in 0..4 {
                let mean = (2 * acc[c] + total) / (2 * total);
                out[c] = match &srgb {
                    Some((_, thresholds)) if c < 3 => crate::srgb::encode(mean, thresholds),
                    _ => mean as u8,
                };
            }
            texels.push(out);
        }
    }
    Level {
        width: w,
        height: h,
        texels,
        color_space: src.color_space,
        wide: None,
    }
}

/// [`downsample`] of f64 source values: the same box weights, the weighted sum divided once
/// (IEEE arithmetic, the same on every machine).
fn downsample_f64(src: &[[f64; 4]], sw: u32, sh: u32) -> (Vec<[f64; 4]>, u32, u32) {
    let w = (sw / 2).max(1);
    let h = (sh / 2).max(1);
    let wx = box_weights(sw, w);
    let wy = box_weights(sh, h);
    let mut out = Vec::with_capacity((w * h) as usize);
    for row_w in &wy {
        for col_w in &wx {
            let mut acc = [0f64; 4];
            let mut total = 0u64;
            for &(sy, wyv) in row_w {
                for &(sx, wxv) in col_w {
                    let wgt = wxv * wyv;
                    let t = src[(sy * sw + sx) as usize];
                    for c in 0..4 {
                        acc[c] += wgt as f64 * t[c];
                    }
                    total += wgt;
                }
            }
            out.push(acc.map(|a| a / total as f64));
        }
    }
    (out, w, h)
}

/// For each destination texel, the source texels it overlaps and the overlap, in units of
/// 1/dst of a source texel: destination texel i covers [i·src, (i+1)·src) and source texel k
/// covers [k·dst, (k+1)·dst) in those units.
fn box_weights(src: u32, dst: u32) -> Vec<Vec<(u32, u64)>> {
    (0..dst)
        .map(|i| {
            let lo = i as u64 * src as u64;
            let hi = lo + src as u64;
            let first = (lo / dst as u64) as u32;
            let last = ((hi - 1) / dst as u64) as u32;
            (first..=last)
                .map(|k| {
                    let a = (k as u64 * dst as u64).max(lo);
                    let b = ((k as u64 + 1) * dst as u64).min(hi);
                    (k, b - a)
                })
                .collect()
        })
        .collect()
}

/// A texture of deterministic xorshift noise (every channel, alpha included): the worst case for
/// filters and bounds, used by tests and benches.
pub fn noise_texture(width: u32, height: u32, seed: u64) -> Texture {
    let mut x = seed | 1;
    let texels = (0..width as u64 * height as u64)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let b = x.to_le_bytes();
            [b[0], b[1], b[2], b[3]]
        })
        .collect();
    Texture::from_rgba8(width, height, texels).expect("noise texture size")
}

/// Float bilinear reconstruction of one level at normalised coordinates (u, v), in linear texel
/// units (0..=255 per channel, sRGB decoded). Texel centres sit at (i + ½)/width. Used by the ground truth and by the
/// float reference sampler.
pub fn bilinear_f64(level: &Level, u: f64, v: f64, wrap_u: WrapMode, wrap_v: WrapMode) -> [f64; 4] {
    let s = u * level.width as f64 - 0.5;
    let t = v * level.height as f64 - 0.5;
    let s0 = s.floor();
    let t0 = t.floor();
    let a = s - s0;
    let b = t - t0;
    let (i0, j0) = (s0 as i64, t0 as i64);
    let x0 = wrap_u.apply(i0, level.width);
    let x1 = wrap_u.apply(i0 + 1, level.width);
    let y0 = wrap_v.apply(j0, level.height);
    let y1 = wrap_v.apply(j0 + 1, level.height);
    let (t00, t10, t01, t11) = (
        level.texel_f64(x0, y0),
        level.texel_f64(x1, y0),
        level.texel_f64(x0, y1),
        level.texel_f64(x1, y1),
    );
    let mut out = [0.0; 4];
    for c in 0..4 {
        let top = t00[c] + a * (t10[c] - t00[c]);
        let bot = t01[c] + a * (t11[c] - t01[c]);
        out[c] = top + b * (bot - top);
    }
    out
}

/// The four texels and weights of a float bilinear sample at (u, v) on a `width`×`height`
/// level (texel centres at (i + ½)/width), for maps whose texels are not RGBA8.
pub fn bilinear_fn(
    width: u32,
    height: u32,
    u: f64,
    v: f64,
    wrap_u: WrapMode,
    wrap_v: WrapMode,
) -> [(u32, u32, f64); 4] {
    let s = u * width as f64 - 0.5;
    let t = v * height as f64 - 0.5;
    let (s0, t0) = (s.floor(), t.floor());
    let (a, b) = (s - s0, t - t0);
    let (i0, j0) = (s0 as i64, t0 as i64);
    let x = [wrap_u.apply(i0, width), wrap_u.apply(i0 + 1, width)];
    let y = [wrap_v.apply(j0, height), wrap_v.apply(j0 + 1, height)];
    [
        (x[0], y[0], (1.0 - a) * (1.0 - b)),
        (x[1], y[0], a * (1.0 - b)),
        (x[0], y[1], (1.0 - a) * b),
        (x[1], y[1], a * b),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_sizes_for_non_power_of_two() {
        let t = Texture::from_rgba8(3, 1000, vec![[10, 20, 30, 255]; 3000]).unwrap();
        let sizes: Vec<_> = t.levels.iter().map(|l| (l.width, l.height)).collect();
        assert_eq!(sizes[0], (3, 1000));
        assert_eq!(sizes[1], (1, 500));
        assert_eq!(*sizes.last().unwrap(), (1, 1));
        assert_eq!(t.level_count(), 10); // 1000 → 500 → … → 1: ⌊log2 1000⌋ + 1
                                         // A constant texture stays constant on every level.
        assert!(t
            .levels
            .iter()
            .all(|l| l.texels.iter().all(|&x| x == [10, 20, 30, 255])));
    }

    #[test]
    fn two_by_two_average_rounds_half_up() {
        let t = Texture::from_rgba8(2, 2, vec![[0; 4], [1; 4], [0; 4], [1; 4]]).unwrap();
        // (0 + 1 + 0 + 1) / 4 = 0.5 → 1 with half-up.
        assert_eq!(t.levels[1].texels, vec![[1; 4]]);
    }

    #[test]
    fn odd_size_weights_cover_source_exactly() {
        let w = box_weights(3, 1);
        assert_eq!(w, vec![vec![(0, 1), (1, 1), (2, 1)]]);
        let w = box_weights(5, 2);
        // Destination 0 covers source [0, 2.5): texels 0, 1 fully and half of 2.
        assert_eq!(w[0], vec![(0, 2), (1, 2), (2, 1)]);
        assert_eq!(w[1], vec![(2, 1), (3, 2), (4, 2)]);
    }

    #[test]
    fn wrap_modes() {
        assert_eq!(WrapMode::Repeat.apply(-1, 4), 3);
        assert_eq!(WrapMode::Clamp.apply(-1, 4), 0);
        assert_eq!(WrapMode::Clamp.apply(9, 4), 3);
        assert_eq!(WrapMode::Mirror.apply(4, 4), 3);
        assert_eq!(WrapMode::Mirror.apply(-1, 4), 0);
        assert_eq!(WrapMode::Mirror.apply(8, 4), 0);
        assert_eq!(WrapMode::Repeat.apply(5, 1), 0);
    }

    #[test]
    fn wrap_pairs_are_two_applies() {
        for mode in [WrapMode::Repeat, WrapMode::Clamp, WrapMode::Mirror] {
            for size in [1u32, 2, 3, 4, 5, 8, 12, 16, 1024] {
                for index in -70i64..70 {
                    let i = index * (size as i64 + 3) / 7;
                    assert_eq!(
                        mode.pair(i, size),
                        [mode.apply(i, size), mode.apply(i + 1, size)],
                        "{mode:?} size {size} index {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn srgb_levels_average_in_linear_light() {
        // Black and white average to linear 127.5, which is sRGB code 188 (not 128); alpha is
        // averaged as it is.
        let t = Texture::stored(
            2,
            2,
            vec![[0, 0, 0, 0], [255; 4], [255; 4], [0, 0, 0, 0]],
            TexelFormat::Rgba8,
            ColorSpace::Srgb,
        )
        .unwrap();
        assert_eq!(t.levels[1].texels, vec![[188, 188, 188, 128]]);
        assert_eq!(t.levels[1].color_space, ColorSpace::Srgb);
        // The same codes in linear space average to 128.
        let t = Texture::from_rgba8(2, 2, vec![[0; 4], [255; 4], [255; 4], [0; 4]]).unwrap();
        assert_eq!(t.levels[1].texels, vec![[128; 4]]);
    }

    #[test]
    fn formats_change_the_hash_but_rgba8_linear_keeps_it() {
        let texels = vec![[10, 20, 30, 255]; 16];
        let plain = Texture::from_rgba8(4, 4, texels.clone()).unwrap();
        let same = Texture::stored(4, 4, texels.clone(), TexelFormat::Rgba8, ColorSpace::Linear);
        assert_eq!(plain.content_hash(), same.unwrap().content_hash());
        let srgb = Texture::stored(4, 4, texels.clone(), TexelFormat::Rgba8, ColorSpace::Srgb);
        assert_ne!(plain.content_hash(), srgb.unwrap().content_hash());
        let bc1 = Texture::stored(4, 4, texels, TexelFormat::Bc1, ColorSpace::Linear).unwrap();
        assert_ne!(plain.content_hash(), bc1.content_hash());
        assert_eq!(bc1.format, TexelFormat::Bc1);
    }

    #[test]
    fn bc4_and_bc5_have_no_srgb() {
        let e = Texture::stored(4, 4, vec![[0; 4]; 16], TexelFormat::Bc4, ColorSpace::Srgb);
        assert_eq!(e, Err(TextureError::NoSrgb("bc4")));
    }

    #[test]
    fn bad_sizes_are_errors() {
        assert!(Texture::from_rgba8(0, 4, vec![]).is_err());
        assert!(Texture::from_rgba8(2, 2, vec![[0; 4]; 3]).is_err());
    }
}
