//! Texel formats: how a texture's texels are stored in memory, and how the texture unit decodes
//! them for its filter.
//!
//! The 8-bit and block-compressed formats decode to four 8-bit codes per texel (missing channels
//! as Vulkan fills them: G = B = 0, A = 255). Block-compressed formats (BC1, BC3, BC4, BC5, BC7)
//! decode with exact integer rules (`docs/texel-formats.md` gives them and why), so the
//! fixed-point model, the float reference and an RTL decoder read the same texels. The 16-bit and
//! float formats (R16, RG16, RGBA16F, RGB9E5) keep each channel's 16-bit code (`wide`), which the
//! sampler decodes into its colour format. sRGB is a colour space on top of a format: its RGB
//! codes are decoded to linear by the sampler (`srgb`), before filtering.
//!
//! The memory holds the encoded bits: `bits_per_texel` and `block` are what the cycle model
//! lays out in cache lines.

use serde::{Deserialize, Serialize};

use crate::wide::{self, WideKind};

/// How a texel is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TexelFormat {
    /// Four 8-bit UNORM channels.
    #[default]
    Rgba8,
    /// One 8-bit channel (R); decodes to (r, 0, 0, 255).
    R8,
    /// Two 8-bit channels; decodes to (r, g, 0, 255).
    Rg8,
    /// 4×4 blocks of 64 bits: two RGB565 endpoints, 2-bit indices, 1-bit alpha mode.
    Bc1,
    /// 4×4 blocks of 128 bits: a BC4 alpha block, then a four-colour BC1 colour block.
    Bc3,
    /// 4×4 blocks of 64 bits: one channel (R) of two 8-bit endpoints and 3-bit indices.
    Bc4,
    /// 4×4 blocks of 128 bits: two BC4 blocks (R, then G).
    Bc5,
    /// 4×4 blocks of 128 bits: BPTC, eight modes of partitions, endpoints and indices (`bc7`).
    Bc7,
    /// One 16-bit UNORM channel; decodes to (r, 0, 0, 1).
    R16,
    /// Two 16-bit UNORM channels; decodes to (r, g, 0, 1).
    Rg16,
    /// Four binary16 floats.
    Rgba16f,
    /// Three 9-bit mantissas with a shared 5-bit exponent (no alpha: 1).
    Rgb9e5,
}

/// Every format, in the order messages list them.
pub const ALL_FORMATS: [TexelFormat; 12] = [
    TexelFormat::Rgba8,
    TexelFormat::R8,
    TexelFormat::Rg8,
    TexelFormat::Bc1,
    TexelFormat::Bc3,
    TexelFormat::Bc4,
    TexelFormat::Bc5,
    TexelFormat::Bc7,
    TexelFormat::R16,
    TexelFormat::Rg16,
    TexelFormat::Rgba16f,
    TexelFormat::Rgb9e5,
];

/// How a texel's RGB codes relate to light: stored as they are (linear), or sRGB-encoded
/// (decoded to linear before filtering, alpha always linear).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ColorSpace {
    #[default]
    Linear,
    Srgb,
}

impl TexelFormat {
    pub fn name(self) -> &'static str {
        match self {
            TexelFormat::Rgba8 => "rgba8",
            TexelFormat::R8 => "r8",
            TexelFormat::Rg8 => "rg8",
            TexelFormat::Bc1 => "bc1",
            TexelFormat::Bc3 => "bc3",
            TexelFormat::Bc4 => "bc4",
            TexelFormat::Bc5 => "bc5",
            TexelFormat::Bc7 => "bc7",
            TexelFormat::R16 => "r16",
            TexelFormat::Rg16 => "rg16",
            TexelFormat::Rgba16f => "rgba16f",
            TexelFormat::Rgb9e5 => "rgb9e5",
        }
    }

    /// Storage bits per texel in memory (a block format's block bits over its 16 texels).
    pub fn bits_per_texel(self) -> u32 {
        match self {
            TexelFormat::Rgba8 => 32,
            TexelFormat::R8 => 8,
            TexelFormat::Rg8 | TexelFormat::R16 => 16,
            TexelFormat::Rg16 | TexelFormat::Rgb9e5 => 32,
            TexelFormat::Rgba16f => 64,
            TexelFormat::Bc1 | TexelFormat::Bc4 => 4,
            TexelFormat::Bc3 | TexelFormat::Bc5 | TexelFormat::Bc7 => 8,
        }
    }

    /// The block of texels stored together (1×1 for uncompressed formats).
    pub fn block(self) -> (u32, u32) {
        if self.compressed() {
            (4, 4)
        } else {
            (1, 1)
        }
    }

    pub fn compressed(self) -> bool {
        matches!(
            self,
            TexelFormat::Bc1
                | TexelFormat::Bc3
                | TexelFormat::Bc4
                | TexelFormat::Bc5
                | TexelFormat::Bc7
        )
    }

    /// Whether the format has an sRGB variant (Vulkan and D3D have none for BC4, BC5, the
    /// 16-bit and the float formats).
    pub fn allows_srgb(self) -> bool {
        matches!(
            self,
            TexelFormat::Rgba8
                | TexelFormat::R8
                | TexelFormat::Rg8
                | TexelFormat::Bc1
                | TexelFormat::Bc3
                | TexelFormat::Bc7
        )
    }

    /// How a level of a 16-bit or float format keeps its codes (`wide`); `None` for the formats
    /// that decode to 8-bit codes.
    pub fn wide(self) -> Option<WideKind> {
        match self {
            TexelFormat::R16 | TexelFormat::Rg16 => Some(WideKind::Unorm16),
            TexelFormat::Rgba16f => Some(WideKind::Half),
            TexelFormat::Rgb9e5 => Some(WideKind::Rgb9e5),
            _ => None,
        }
    }

    /// The channels a format stores (the others read as 0, alpha as 1).
    pub fn channels(self) -> usize {
        match self {
            TexelFormat::R8 | TexelFormat::Bc4 | TexelFormat::R16 => 1,
            TexelFormat::Rg8 | TexelFormat::Bc5 | TexelFormat::Rg16 => 2,
            TexelFormat::Rgb9e5 => 3,
            _ => 4,
        }
    }

    /// Bytes of a `width`×`height` level in memory (whole blocks for block formats).
    pub fn level_bytes(self, width: u32, height: u32) -> usize {
        let (bw, bh) = self.block();
        let blocks = width.div_ceil(bw) as usize * height.div_ceil(bh) as usize;
        blocks * (bw * bh * self.bits_per_texel()) as usize / 8
    }

    /// Decode one level's bytes as the memory holds them (little-endian words; RGB9E5 as
    /// R in bits 0..9, G 9..18, B 18..27, the exponent 27..32): the 8-bit texels and, for a wide
    /// format, the channel codes. `bytes` has [`Self::level_bytes`] bytes.
    pub fn decode_level(
        self,
        width: u32,
        height: u32,
        bytes: &[u8],
    ) -> (Vec<[u8; 4]>, Option<crate::wide::WideLevel>) {
        let n = (width * height) as usize;
        let u16_at = |i: usize| u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]);
        if let Some(kind) = self.wide() {
            let one = wide::one(kind);
            let codes: Vec<[u16; 4]> = (0..n)
                .map(|i| match self {
                    TexelFormat::R16 => [u16_at(i), 0, 0, one],
                    TexelFormat::Rg16 => [u16_at(2 * i), u16_at(2 * i + 1), 0, one],
                    TexelFormat::Rgba16f => std::array::from_fn(|c| u16_at(4 * i + c)),
                    _ => {
                        let w = u32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().unwrap());
                        let e = ((w >> 27) as u16) << 9;
                        let m = |k: u32| e | ((w >> (9 * k)) & 511) as u16;
                        [m(0), m(1), m(2), one]
                    }
                })
                .collect();
            let view = codes
                .iter()
                .map(|c| c.map(|x| wide::to_code8(wide::decode_f64(kind, x))))
                .collect();
            return (view, Some(crate::wide::WideLevel { kind, codes }));
        }
        let texels = match self {
            TexelFormat::Rgba8 => bytes
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect(),
            TexelFormat::R8 => bytes.iter().map(|&r| [r, 0, 0, 255]).collect(),
            TexelFormat::Rg8 => bytes
                .chunks_exact(2)
                .map(|c| [c[0], c[1], 0, 255])
                .collect(),
            _ => {
                let block_bytes = (16 * self.bits_per_texel() / 8) as usize;
                let across = width.div_ceil(4) as usize;
                let mut out = vec![[0u8; 4]; n];
                for (k, block) in bytes.chunks_exact(block_bytes).enumerate() {
                    let (bx, by) = ((k % across) as u32 * 4, (k / across) as u32 * 4);
                    for (i, t) in decode_block(self, block).iter().enumerate() {
                        let (x, y) = (bx + i as u32 % 4, by + i as u32 / 4);
                        if x < width && y < height {
                            out[(y * width + x) as usize] = *t;
                        }
                    }
                }
                out
            }
        };
        (texels, None)
    }

    /// Store one level of a wide format from source values (1.0 = full scale, row-major RGBA):
    /// the codes the memory holds, and their 8-bit view.
    pub fn store_wide(self, values: &[[f64; 4]]) -> (Vec<[u16; 4]>, Vec<[u8; 4]>) {
        let kind = self
            .wide()
            .expect("store_wide of a format with 8-bit codes");
        let n = self.channels();
        let one = wide::one(kind);
        let codes: Vec<[u16; 4]> = values
            .iter()
            .map(|v| {
                let mut c = match kind {
                    WideKind::Unorm16 => v.map(wide::unorm16),
                    WideKind::Half => v.map(wide::half),
                    WideKind::Rgb9e5 => {
                        let m = wide::rgb9e5([v[0], v[1], v[2]]);
                        [m[0], m[1], m[2], one]
                    }
                };
                for (ch, x) in c.iter_mut().enumerate().skip(n) {
                    *x = if ch == 3 { one } else { 0 };
                }
                c
            })
            .collect();
        let view = codes
            .iter()
            .map(|c| c.map(|x| wide::to_code8(wide::decode_f64(kind, x))))
            .collect();
        (codes, view)
    }

    /// The decoder the texture unit needs for this format, if any (uncompressed formats only
    /// route channels).
    pub fn decoder(self) -> Option<Decoder> {
        match self {
            TexelFormat::Rgba8 | TexelFormat::R8 | TexelFormat::Rg8 => None,
            TexelFormat::Bc1 => Some(Decoder::Bc1),
            TexelFormat::Bc3 => Some(Decoder::Bc3),
            TexelFormat::Bc4 => Some(Decoder::Bc4),
            TexelFormat::Bc5 => Some(Decoder::Bc5),
            TexelFormat::Bc7 => Some(Decoder::Bc7),
            TexelFormat::R16 | TexelFormat::Rg16 => Some(Decoder::Unorm16),
            TexelFormat::Rgba16f => Some(Decoder::Half),
            TexelFormat::Rgb9e5 => Some(Decoder::Rgb9e5),
        }
    }

    /// Store one level: the texels the memory would hold, decoded back as the texture unit
    /// reads them. Uncompressed formats keep their channels (the others read as 0 and 255);
    /// block formats are encoded (`encode_block`) and decoded block by block.
    pub fn store(self, width: u32, height: u32, texels: &[[u8; 4]]) -> Vec<[u8; 4]> {
        match self {
            TexelFormat::Rgba8 => texels.to_vec(),
            TexelFormat::R8 => texels.iter().map(|t| [t[0], 0, 0, 255]).collect(),
            TexelFormat::Rg8 => texels.iter().map(|t| [t[0], t[1], 0, 255]).collect(),
            f if f.wide().is_some() => panic!("store of a wide format (store_wide)"),
            _ => {
                let mut out = vec![[0u8; 4]; texels.len()];
                for by in 0..height.div_ceil(4) {
                    for bx in 0..width.div_ceil(4) {
                        // Texels past the edge repeat the last row or column (what the encoder
                        // sees); the decoder's texels there are never read.
                        let block: [[u8; 4]; 16] = std::array::from_fn(|i| {
                            let x = (bx * 4 + i as u32 % 4).min(width - 1);
                            let y = (by * 4 + i as u32 / 4).min(height - 1);
                            texels[(y * width + x) as usize]
                        });
                        let decoded = decode_block(self, &encode_block(self, &block));
                        for (i, t) in decoded.iter().enumerate() {
                            let (x, y) = (bx * 4 + i as u32 % 4, by * 4 + i as u32 / 4);
                            if x < width && y < height {
                                out[(y * width + x) as usize] = *t;
                            }
                        }
                    }
                }
                out
            }
        }
    }
}

/// A block decoder of the texture unit (what the cost model prices).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decoder {
    Bc1,
    Bc3,
    Bc4,
    Bc5,
    Bc7,
    /// The sRGB-to-linear table of the sampler.
    Srgb,
    /// UNORM16 to the colour format (a constant multiplier by 255/65535).
    Unorm16,
    /// binary16 to the colour format (a shifter; ∞ and NaN flagged).
    Half,
    /// RGB9E5 to the colour format (a shifter by the shared exponent).
    Rgb9e5,
}

impl Decoder {
    /// Whether it decodes 16-bit or float texels (into the colour format, not 8-bit codes).
    pub fn wide(self) -> bool {
        matches!(self, Decoder::Unorm16 | Decoder::Half | Decoder::Rgb9e5)
    }

    pub fn name(self) -> &'static str {
        match self {
            Decoder::Bc1 => "bc1",
            Decoder::Bc3 => "bc3",
            Decoder::Bc4 => "bc4",
            Decoder::Bc5 => "bc5",
            Decoder::Bc7 => "bc7",
            Decoder::Srgb => "srgb",
            Decoder::Unorm16 => "unorm16",
            Decoder::Half => "half",
            Decoder::Rgb9e5 => "rgb9e5",
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Block decoding (exact integer rules).

/// An RGB565 endpoint widened to 8 bits per channel by bit replication (so 0 → 0, 31 → 255).
pub fn expand_565(c: u16) -> [u8; 3] {
    let r = ((c >> 11) & 31) as u8;
    let g = ((c >> 5) & 63) as u8;
    let b = (c & 31) as u8;
    [
        (r << 3) | (r >> 2),
        (g << 2) | (g >> 4),
        (b << 3) | (b >> 2),
    ]
}

/// The four colours of a BC1 colour block. `four_always` is BC3's rule (the colour block
/// interpolates four colours whatever the endpoints' order); BC1 uses three colours and
/// transparent black when c0 ≤ c1. Interpolants round to nearest: (2a + b + 1) / 3 and
/// (a + b + 1) / 2.
pub fn bc1_palette(c0: u16, c1: u16, four_always: bool) -> [[u8; 4]; 4] {
    let (a, b) = (expand_565(c0), expand_565(c1));
    let mix = |wa: u32, wb: u32, d: u32| -> [u8; 4] {
        let m = |i: usize| ((wa * a[i] as u32 + wb * b[i] as u32 + d / 2) / d) as u8;
        [m(0), m(1), m(2), 255]
    };
    let opaque = |c: [u8; 3]| [c[0], c[1], c[2], 255];
    if c0 > c1 || four_always {
        [opaque(a), opaque(b), mix(2, 1, 3), mix(1, 2, 3)]
    } else {
        [opaque(a), opaque(b), mix(1, 1, 2), [0, 0, 0, 0]]
    }
}

/// The eight values of a BC4 block: six interpolants when e0 > e1, else four, 0 and 255.
/// Interpolants round to nearest ((w0·e0 + w1·e1 + d/2) / d, never a tie for d = 7 or 5).
pub fn bc4_palette(e0: u8, e1: u8) -> [u8; 8] {
    let (a, b) = (e0 as u32, e1 as u32);
    let mut p = [e0, e1, 0, 0, 0, 0, 0, 0];
    if e0 > e1 {
        for i in 2..8u32 {
            p[i as usize] = (((8 - i) * a + (i - 1) * b + 3) / 7) as u8;
        }
    } else {
        for i in 2..6u32 {
            p[i as usize] = (((6 - i) * a + (i - 1) * b + 2) / 5) as u8;
        }
        p[6] = 0;
        p[7] = 255;
    }
    p
}

/// One channel of a BC4 block (8 bytes: e0, e1, 48 bits of 3-bit indices, texel 0 lowest).
fn decode_bc4_channel(b: &[u8]) -> [u8; 16] {
    let p = bc4_palette(b[0], b[1]);
    let bits = u64::from_le_bytes([b[2], b[3], b[4], b[5], b[6], b[7], 0, 0]);
    std::array::from_fn(|i| p[((bits >> (3 * i)) & 7) as usize])
}

/// A BC1 colour block (8 bytes: c0, c1 little-endian, 32 bits of 2-bit indices).
fn decode_bc1_colors(b: &[u8], four_always: bool) -> [[u8; 4]; 16] {
    let c0 = u16::from_le_bytes([b[0], b[1]]);
    let c1 = u16::from_le_bytes([b[2], b[3]]);
    let p = bc1_palette(c0, c1, four_always);
    let bits = u32::from_le_bytes([b[4], b[5], b[6], b[7]]);
    std::array::from_fn(|i| p[((bits >> (2 * i)) & 3) as usize])
}

/// The 16 texels (row-major in the block) of one encoded block.
pub fn decode_block(format: TexelFormat, block: &[u8]) -> [[u8; 4]; 16] {
    match format {
        TexelFormat::Bc1 => decode_bc1_colors(&block[..8], false),
        TexelFormat::Bc3 => {
            let alpha = decode_bc4_channel(&block[..8]);
            let mut c = decode_bc1_colors(&block[8..16], true);
            for (t, a) in c.iter_mut().zip(alpha) {
                t[3] = a;
            }
            c
        }
        TexelFormat::Bc4 => decode_bc4_channel(&block[..8]).map(|r| [r, 0, 0, 255]),
        TexelFormat::Bc5 => {
            let r = decode_bc4_channel(&block[..8]);
            let g = decode_bc4_channel(&block[8..16]);
            std::array::from_fn(|i| [r[i], g[i], 0, 255])
        }
        TexelFormat::Bc7 => crate::bc7::decode(block),
        _ => panic!("decode_block of an uncompressed format"),
    }
}

// ---------------------------------------------------------------------------------------------
// Block encoding: what texsim stores for a block format made from RGBA8 texels. A simple,
// deterministic integer encoder (bounding-box endpoints, nearest index, ties to the lower
// index); its quality is not the hardware's concern, its decoded texels are what is simulated.

/// An 8-bit colour to RGB565, rounding each channel to nearest.
fn to_565(c: [u8; 3]) -> u16 {
    let q = |v: u8, max: u32| (v as u32 * max + 127) / 255;
    ((q(c[0], 31) << 11) | (q(c[1], 63) << 5) | q(c[2], 31)) as u16
}

/// Index of the palette entry nearest to `t` (squared distance over `channels`), ties to the
/// lower index.
fn nearest<const N: usize>(palette: &[[u8; 4]; N], t: &[u8; 4], channels: &[usize]) -> usize {
    let d = |p: &[u8; 4]| -> u32 {
        channels
            .iter()
            .map(|&c| (p[c] as i32 - t[c] as i32).pow(2) as u32)
            .sum()
    };
    (0..N).min_by_key(|&i| (d(&palette[i]), i)).unwrap()
}

/// A BC1 colour block. `alpha_mode`: texels with alpha < 128 become transparent (three-colour
/// mode); otherwise (and always for BC3) the four-colour mode.
fn encode_bc1_colors(block: &[[u8; 4]; 16], alpha_mode: bool) -> [u8; 8] {
    let transparent = alpha_mode && block.iter().any(|t| t[3] < 128);
    let (mut lo, mut hi) = ([255u8; 3], [0u8; 3]);
    for t in block.iter().filter(|t| !transparent || t[3] >= 128) {
        for c in 0..3 {
            lo[c] = lo[c].min(t[c]);
            hi[c] = hi[c].max(t[c]);
        }
    }
    if lo[0] > hi[0] {
        // Every texel transparent.
        (lo, hi) = ([0; 3], [0; 3]);
    }
    // The box's diagonal that follows the colours: a channel falling while the widest channel
    // rises (negative covariance, exact integer sums) swaps its ends.
    let used: Vec<&[u8; 4]> = block
        .iter()
        .filter(|t| !transparent || t[3] >= 128)
        .collect();
    let widest = (0..3).max_by_key(|&c| (hi[c] - lo[c], 3 - c)).unwrap();
    let n = used.len().max(1) as i64;
    let sum = |c: usize| used.iter().map(|t| t[c] as i64).sum::<i64>();
    for c in (0..3).filter(|&c| c != widest) {
        // n²·cov = n·Σ x·y − Σx·Σy.
        let sxy: i64 = used.iter().map(|t| t[c] as i64 * t[widest] as i64).sum();
        if n * sxy - sum(c) * sum(widest) < 0 {
            std::mem::swap(&mut lo[c], &mut hi[c]);
        }
    }
    let (mut c0, mut c1) = (to_565(hi), to_565(lo));
    // The mode is the endpoints' order: c0 > c1 is four colours, c0 ≤ c1 three and transparent.
    if transparent == (c0 > c1) {
        std::mem::swap(&mut c0, &mut c1);
    }
    let palette = bc1_palette(c0, c1, !alpha_mode);
    let mut bits = 0u32;
    for (i, t) in block.iter().enumerate() {
        let index = if transparent && t[3] < 128 {
            3
        } else if transparent {
            nearest(&[palette[0], palette[1], palette[2]], t, &[0, 1, 2])
        } else {
            nearest(&palette, t, &[0, 1, 2])
        };
        bits |= (index as u32) << (2 * i);
    }
    let mut out = [0u8; 8];
    out[..2].copy_from_slice(&c0.to_le_bytes());
    out[2..4].copy_from_slice(&c1.to_le_bytes());
    out[4..].copy_from_slice(&bits.to_le_bytes());
    out
}

/// A BC4 block of channel `ch` (eight-value mode, e0 = max > e1 = min; a flat block uses
/// index 0 throughout).
fn encode_bc4_channel(block: &[[u8; 4]; 16], ch: usize) -> [u8; 8] {
    let hi = block.iter().map(|t| t[ch]).max().unwrap();
    let lo = block.iter().map(|t| t[ch]).min().unwrap();
    let p = bc4_palette(hi, lo);
    let mut bits = 0u64;
    for (i, t) in block.iter().enumerate() {
        let index = (0..8)
            .min_by_key(|&k| ((p[k] as i32 - t[ch] as i32).unsigned_abs(), k))
            .unwrap();
        bits |= (index as u64) << (3 * i);
    }
    let mut out = [0u8; 8];
    out[0] = hi;
    out[1] = lo;
    out[2..].copy_from_slice(&bits.to_le_bytes()[..6]);
    out
}

/// Encode one 4×4 block (row-major texels) of a block format.
pub fn encode_block(format: TexelFormat, block: &[[u8; 4]; 16]) -> Vec<u8> {
    match format {
        TexelFormat::Bc1 => encode_bc1_colors(block, true).to_vec(),
        TexelFormat::Bc3 => [
            encode_bc4_channel(block, 3),
            encode_bc1_colors(block, false),
        ]
        .concat(),
        TexelFormat::Bc4 => encode_bc4_channel(block, 0).to_vec(),
        TexelFormat::Bc5 => [encode_bc4_channel(block, 0), encode_bc4_channel(block, 1)].concat(),
        TexelFormat::Bc7 => crate::bc7::encode(block).to_vec(),
        _ => panic!("encode_block of an uncompressed format"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_widen_by_replication() {
        assert_eq!(expand_565(0), [0, 0, 0]);
        assert_eq!(expand_565(0xffff), [255, 255, 255]);
        // r = 16 → 0b10000_100 = 132; g = 32 → 0b100000_10 = 130.
        assert_eq!(expand_565((16 << 11) | (32 << 5) | 16), [132, 130, 132]);
    }

    #[test]
    fn bc1_modes_follow_the_endpoints_order() {
        let white = 0xffffu16;
        // Four colours: c0 > c1, thirds rounded to nearest (255·2/3 = 170, 255/3 = 85).
        let p = bc1_palette(white, 0, false);
        assert_eq!(p[2], [170, 170, 170, 255]);
        assert_eq!(p[3], [85, 85, 85, 255]);
        // Three colours and transparent black: c0 ≤ c1, the midpoint rounds half up.
        let p = bc1_palette(0, white, false);
        assert_eq!(p[2], [128, 128, 128, 255]);
        assert_eq!(p[3], [0, 0, 0, 0]);
        // Equal endpoints are the three-colour mode in BC1 …
        assert_eq!(bc1_palette(7, 7, false)[3], [0, 0, 0, 0]);
        // … and four opaque colours in BC3's colour block.
        assert_eq!(bc1_palette(0, white, true)[3][3], 255);
        assert_eq!(bc1_palette(0, white, true)[2], [85, 85, 85, 255]);
    }

    #[test]
    fn bc4_modes_and_limits() {
        // Eight values, e0 > e1: sevenths, rounded to nearest.
        assert_eq!(bc4_palette(255, 0), [255, 0, 219, 182, 146, 109, 73, 36]);
        // Six values, e0 ≤ e1: fifths, then the exact 0 and 255.
        assert_eq!(bc4_palette(0, 255), [0, 255, 51, 102, 153, 204, 0, 255]);
        assert_eq!(bc4_palette(9, 9), [9, 9, 9, 9, 9, 9, 0, 255]);
    }

    #[test]
    fn index_bits_are_little_endian_texel_zero_first() {
        // BC4: e0 = 200, e1 = 100, texel 0 index 1 (100), texel 15 index 7.
        let bits: u64 = 1 | (7 << 45);
        let mut b = vec![200u8, 100];
        b.extend_from_slice(&bits.to_le_bytes()[..6]);
        let t = decode_block(TexelFormat::Bc4, &b);
        assert_eq!(t[0], [100, 0, 0, 255]);
        assert_eq!(t[1], [200, 0, 0, 255]);
        assert_eq!(t[15], [bc4_palette(200, 100)[7], 0, 0, 255]);
    }

    #[test]
    fn flat_blocks_round_trip_exactly_where_the_format_can_hold_them() {
        for (format, texel, expect) in [
            (TexelFormat::Bc1, [255, 0, 255, 255], [255, 0, 255, 255]),
            (TexelFormat::Bc3, [0, 255, 0, 77], [0, 255, 0, 77]),
            (TexelFormat::Bc4, [123, 9, 9, 9], [123, 0, 0, 255]),
            (TexelFormat::Bc5, [1, 254, 9, 9], [1, 254, 0, 255]),
        ] {
            let got = format.store(4, 4, &[texel; 16]);
            assert!(got.iter().all(|&t| t == expect), "{format:?}: {:?}", got[0]);
        }
    }

    #[test]
    fn bc1_transparent_texels_survive() {
        let mut block = [[200, 100, 50, 255]; 16];
        block[5] = [0, 0, 0, 0];
        let got = TexelFormat::Bc1.store(4, 4, &block);
        assert_eq!(got[5], [0, 0, 0, 0]);
        assert_eq!(got[0][3], 255);
    }

    #[test]
    fn encoder_error_is_bounded_on_two_colour_blocks() {
        // Two colours per block are the endpoints: the only error is the 565 rounding (at most
        // half a 5-bit step, 4.1 of 255) for BC1, none for BC4.
        let (a, b) = ([250u8, 10, 130, 255], [20u8, 240, 60, 255]);
        let block: Vec<[u8; 4]> = (0..16).map(|i| if i % 3 == 0 { a } else { b }).collect();
        let got = TexelFormat::Bc1.store(4, 4, &block);
        for (g, s) in got.iter().zip(&block) {
            for c in 0..3 {
                assert!((g[c] as i32 - s[c] as i32).abs() <= 4, "{g:?} vs {s:?}");
            }
        }
        let got = TexelFormat::Bc4.store(4, 4, &block);
        assert!(got.iter().zip(&block).all(|(g, s)| g[0] == s[0]));
    }

    #[test]
    fn partial_blocks_at_the_edges() {
        // A 5×3 level: two blocks across, one down; every texel decodes, none past the edge.
        let texels: Vec<[u8; 4]> = (0..15).map(|i| [i as u8 * 17, 0, 0, 255]).collect();
        let got = TexelFormat::Bc4.store(5, 3, &texels);
        assert_eq!(got.len(), 15);
        // The lone column of the second block holds three values: each one is an endpoint or
        // an interpolant of its own block, within a seventh of the block's range.
        for y in 0..3 {
            let (g, s) = (got[y * 5 + 4][0] as i32, texels[y * 5 + 4][0] as i32);
            assert!((g - s).abs() <= (255 / 7), "{g} vs {s}");
        }
    }

    #[test]
    fn bits_per_texel() {
        // BC1 is an eighth of RGBA8; BC3 and BC5 a quarter.
        assert_eq!(
            TexelFormat::Rgba8.bits_per_texel(),
            8 * TexelFormat::Bc1.bits_per_texel()
        );
        assert_eq!(
            TexelFormat::Rgba8.bits_per_texel(),
            4 * TexelFormat::Bc3.bits_per_texel()
        );
        assert_eq!(TexelFormat::Bc5.block(), (4, 4));
        assert_eq!(TexelFormat::R8.block(), (1, 1));
    }
}
