//! Texture memory contents: RGBA8 texels and the box-filtered MIP pyramid built at load.
//!
//! Both the fixed-point model and the float reference read these same stored texels: the pyramid
//! is data in texture memory (as a driver would generate it), not arithmetic of the texture unit.
//! It is built with integer arithmetic only, so it is the same on every machine.

use serde::{Deserialize, Serialize};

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
}

/// One MIP level: `width`×`height` RGBA8 texels, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Level {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[u8; 4]>,
}

impl Level {
    #[inline]
    pub fn texel(&self, x: u32, y: u32) -> [u8; 4] {
        self.texels[(y * self.width + x) as usize]
    }
}

/// A texture with its full MIP pyramid, level 0 first, down to 1×1.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub levels: Vec<Level>,
}

/// Why a texture could not be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TextureError {
    #[error("texture size {width}x{height} is invalid (expected 1..=65536 on each side)")]
    BadSize { width: u32, height: u32 },
    #[error("texture data has {got} texels, expected {expected} for {width}x{height}")]
    BadLength {
        got: usize,
        expected: usize,
        width: u32,
        height: u32,
    },
}

impl Texture {
    /// Build a texture and its pyramid from level-0 texels (row-major).
    pub fn from_rgba8(width: u32, height: u32, texels: Vec<[u8; 4]>) -> Result<Self, TextureError> {
        if width == 0 || height == 0 || width > 65536 || height > 65536 {
            return Err(TextureError::BadSize { width, height });
        }
        let expected = width as usize * height as usize;
        if texels.len() != expected {
            return Err(TextureError::BadLength {
                got: texels.len(),
                expected,
                width,
                height,
            });
        }
        let mut levels = vec![Level {
            width,
            height,
            texels,
        }];
        while {
            let last = levels.last().unwrap();
            last.width > 1 || last.height > 1
        } {
            let next = downsample(levels.last().unwrap());
            levels.push(next);
        }
        Ok(Texture { levels })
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

    /// FNV-1a (64 bit) over the size and level-0 texels: what a trace records to detect a stale
    /// texture.
    pub fn content_hash(&self) -> u64 {
        let l0 = &self.levels[0];
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |b: u8| {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        };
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
        h
    }
}

/// Next level: size ⌊n/2⌋ (at least 1) on each axis, each texel the box-filtered average of the
/// source area it covers. For even sizes that is the plain 2×2 average; for odd sizes a texel
/// covers a fractional number of source texels and the overlaps are the weights. Weights are
/// exact integers (source coordinates scaled by the destination size), rounding is half-up.
fn downsample(src: &Level) -> Level {
    let w = (src.width / 2).max(1);
    let h = (src.height / 2).max(1);
    let wx = box_weights(src.width, w);
    let wy = box_weights(src.height, h);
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
                        acc[c] += wgt * t[c] as u64;
                    }
                    total += wgt;
                }
            }
            let mut out = [0u8; 4];
            for c in 0..4 {
                out[c] = ((2 * acc[c] + total) / (2 * total)) as u8;
            }
            texels.push(out);
        }
    }
    Level {
        width: w,
        height: h,
        texels,
    }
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

/// Float bilinear reconstruction of one level at normalised coordinates (u, v), in texel units
/// (0..=255 per channel). Texel centres sit at (i + ½)/width. Used by the ground truth and by the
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
        level.texel(x0, y0),
        level.texel(x1, y0),
        level.texel(x0, y1),
        level.texel(x1, y1),
    );
    let mut out = [0.0; 4];
    for c in 0..4 {
        let top = t00[c] as f64 + a * (t10[c] as f64 - t00[c] as f64);
        let bot = t01[c] as f64 + a * (t11[c] as f64 - t01[c] as f64);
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
    fn bad_sizes_are_errors() {
        assert!(Texture::from_rgba8(0, 4, vec![]).is_err());
        assert!(Texture::from_rgba8(2, 2, vec![[0; 4]; 3]).is_err());
    }
}
