//! BC7 (BPTC UNORM) blocks: the decoder of every mode, exactly as the D3D11 format spec gives it
//! (and Vulkan's BC7_UNORM_BLOCK), and the encoder texsim stores BC7 textures with.
//!
//! A block is 128 bits, read least significant bit first. Its mode (0..=7) is the position of
//! the lowest set bit of byte 0; then the partition, rotation and index-selection fields, the
//! endpoints (all R, then all G, B, A), the p-bits, the primary and the secondary indices. An
//! anchor texel (texel 0 and each further subset's anchor) stores its index with one bit fewer
//! (its top bit is 0). Endpoints are widened to 8 bits by replicating their top bits, and the
//! palette entries are ((64 − w)·e0 + w·e1 + 32) >> 6 with the spec's weights. A block whose
//! byte 0 is 0 (no mode) decodes to transparent black, as D3D requires.
//!
//! The partition and anchor tables are the spec's data.

/// Per mode: subsets, partition bits, rotation bits, index-selection bits, colour bits, alpha
/// bits, p-bits per endpoint, p-bits shared per subset, primary index bits, secondary index bits.
struct Mode {
    subsets: usize,
    partition_bits: u32,
    rotation_bits: u32,
    index_select_bits: u32,
    color_bits: u32,
    alpha_bits: u32,
    endpoint_pbits: bool,
    shared_pbits: bool,
    index_bits: u32,
    index2_bits: u32,
}

#[allow(clippy::too_many_arguments)] // one row of the spec's mode table
const fn mode(
    subsets: usize,
    partition_bits: u32,
    rotation_bits: u32,
    index_select_bits: u32,
    color_bits: u32,
    alpha_bits: u32,
    endpoint_pbits: bool,
    shared_pbits: bool,
    index_bits: u32,
    index2_bits: u32,
) -> Mode {
    Mode {
        subsets,
        partition_bits,
        rotation_bits,
        index_select_bits,
        color_bits,
        alpha_bits,
        endpoint_pbits,
        shared_pbits,
        index_bits,
        index2_bits,
    }
}

const MODES: [Mode; 8] = [
    mode(3, 4, 0, 0, 4, 0, true, false, 3, 0),
    mode(2, 6, 0, 0, 6, 0, false, true, 3, 0),
    mode(3, 6, 0, 0, 5, 0, false, false, 2, 0),
    mode(2, 6, 0, 0, 7, 0, true, false, 2, 0),
    mode(1, 0, 2, 1, 5, 6, false, false, 2, 3),
    mode(1, 0, 2, 0, 7, 8, false, false, 2, 2),
    mode(1, 0, 0, 0, 7, 7, true, false, 4, 0),
    mode(2, 6, 0, 0, 5, 5, true, false, 2, 0),
];

const WEIGHTS2: [u32; 4] = [0, 21, 43, 64];
const WEIGHTS3: [u32; 8] = [0, 9, 18, 27, 37, 46, 55, 64];
const WEIGHTS4: [u32; 16] = [0, 4, 9, 13, 17, 21, 26, 30, 34, 38, 43, 47, 51, 55, 60, 64];

fn weights(bits: u32) -> &'static [u32] {
    match bits {
        2 => &WEIGHTS2,
        3 => &WEIGHTS3,
        _ => &WEIGHTS4,
    }
}

/// The subset of each texel (two bits per texel, texel 0 lowest) of the 64 two- and
/// three-subset partitions, and the anchors of their second (and third) subsets.
const PARTITIONS2: [u32; 64] = [
    0x50505050, 0x40404040, 0x54545454, 0x54505040, 0x50404000, 0x55545450, 0x55545040, 0x54504000,
    0x50400000, 0x55555450, 0x55544000, 0x54400000, 0x55555440, 0x55550000, 0x55555500, 0x55000000,
    0x55150100, 0x00004054, 0x15010000, 0x00405054, 0x00004050, 0x15050100, 0x05010000, 0x40505054,
    0x00404050, 0x05010100, 0x14141414, 0x05141450, 0x01155440, 0x00555500, 0x15014054, 0x05414150,
    0x44444444, 0x55005500, 0x11441144, 0x05055050, 0x05500550, 0x11114444, 0x41144114, 0x44111144,
    0x15055054, 0x01055040, 0x05041050, 0x05455150, 0x14414114, 0x50050550, 0x41411414, 0x00141400,
    0x00041504, 0x00105410, 0x10541000, 0x04150400, 0x50410514, 0x41051450, 0x05415014, 0x14054150,
    0x41050514, 0x41505014, 0x40011554, 0x54150140, 0x50505500, 0x00555050, 0x15151010, 0x54540404,
];
const PARTITIONS3: [u32; 64] = [
    0xaa685050, 0x6a5a5040, 0x5a5a4200, 0x5450a0a8, 0xa5a50000, 0xa0a05050, 0x5555a0a0, 0x5a5a5050,
    0xaa550000, 0xaa555500, 0xaaaa5500, 0x90909090, 0x94949494, 0xa4a4a4a4, 0xa9a59450, 0x2a0a4250,
    0xa5945040, 0x0a425054, 0xa5a5a500, 0x55a0a0a0, 0xa8a85454, 0x6a6a4040, 0xa4a45000, 0x1a1a0500,
    0x0050a4a4, 0xaaa59090, 0x14696914, 0x69691400, 0xa08585a0, 0xaa821414, 0x50a4a450, 0x6a5a0200,
    0xa9a58000, 0x5090a0a8, 0xa8a09050, 0x24242424, 0x00aa5500, 0x24924924, 0x24499224, 0x50a50a50,
    0x500aa550, 0xaaaa4444, 0x66660000, 0xa5a0a5a0, 0x50a050a0, 0x69286928, 0x44aaaa44, 0x66666600,
    0xaa444444, 0x54a854a8, 0x95809580, 0x96969600, 0xa85454a8, 0x80959580, 0xaa141414, 0x96960000,
    0xaaaa1414, 0xa05050a0, 0xa0a5a5a0, 0x96000000, 0x40804080, 0xa9a8a9a8, 0xaaaaaa44, 0x2a4a5254,
];
const ANCHOR2: [u8; 64] = [
    15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 15, 2, 8, 2, 2, 8, 8, 15, 2, 8,
    2, 2, 8, 8, 2, 2, 15, 15, 6, 8, 2, 8, 15, 15, 2, 8, 2, 2, 2, 15, 15, 6, 6, 2, 6, 8, 15, 15, 2,
    2, 15, 15, 15, 15, 15, 2, 2, 15,
];
const ANCHOR3_SECOND: [u8; 64] = [
    3, 3, 15, 15, 8, 3, 15, 15, 8, 8, 6, 6, 6, 5, 3, 3, 3, 3, 8, 15, 3, 3, 6, 10, 5, 8, 8, 6, 8, 5,
    15, 15, 8, 15, 3, 5, 6, 10, 8, 15, 15, 3, 15, 5, 15, 15, 15, 15, 3, 15, 5, 5, 5, 8, 5, 10, 5,
    10, 8, 13, 15, 12, 3, 3,
];
const ANCHOR3_THIRD: [u8; 64] = [
    15, 8, 8, 3, 15, 15, 3, 8, 15, 15, 15, 15, 15, 15, 15, 8, 15, 8, 15, 3, 15, 8, 15, 8, 3, 15, 6,
    10, 15, 15, 10, 8, 15, 3, 15, 10, 10, 8, 9, 10, 6, 15, 8, 15, 3, 6, 6, 8, 15, 3, 15, 15, 15,
    15, 15, 15, 15, 15, 15, 15, 3, 15, 15, 8,
];

/// A 128-bit block read (or written) least significant bit first.
struct Bits {
    value: u128,
    at: u32,
}

impl Bits {
    fn read(&mut self, n: u32) -> u32 {
        let v = ((self.value >> self.at) & ((1u128 << n) - 1)) as u32;
        self.at += n;
        v
    }

    fn write(&mut self, v: u32, n: u32) {
        debug_assert!(n == 32 || v >> n == 0);
        self.value |= (v as u128) << self.at;
        self.at += n;
    }
}

/// An endpoint channel of `bits` bits widened to 8 by replicating its top bits.
#[inline]
fn widen(v: u32, bits: u32) -> u8 {
    if bits >= 8 {
        return v as u8;
    }
    ((v << (8 - bits)) | (v >> (2 * bits - 8).min(bits))) as u8
}

fn interpolate(e0: u8, e1: u8, w: u32) -> u8 {
    (((64 - w) * e0 as u32 + w * e1 as u32 + 32) >> 6) as u8
}

/// The subset (0..3) of texel `i` in `partition` of a mode with `subsets` subsets.
fn subset_of(subsets: usize, partition: usize, i: usize) -> usize {
    match subsets {
        1 => 0,
        2 => ((PARTITIONS2[partition] >> (2 * i)) & 3) as usize,
        _ => ((PARTITIONS3[partition] >> (2 * i)) & 3) as usize,
    }
}

fn is_anchor(subsets: usize, partition: usize, i: usize) -> bool {
    i == 0
        || match subsets {
            2 => i == ANCHOR2[partition] as usize,
            3 => i == ANCHOR3_SECOND[partition] as usize || i == ANCHOR3_THIRD[partition] as usize,
            _ => false,
        }
}

/// The 16 texels (row-major) of one BC7 block.
pub fn decode(block: &[u8]) -> [[u8; 4]; 16] {
    let value = u128::from_le_bytes(block[..16].try_into().expect("a BC7 block is 16 bytes"));
    if value & 0xff == 0 {
        return [[0; 4]; 16];
    }
    let m = (value as u8).trailing_zeros() as usize;
    let mode = &MODES[m];
    let mut b = Bits {
        value,
        at: m as u32 + 1,
    };
    let partition = b.read(mode.partition_bits) as usize;
    let rotation = b.read(mode.rotation_bits);
    let index_select = b.read(mode.index_select_bits);
    let n = 2 * mode.subsets;
    // Raw endpoints: [endpoint][channel].
    let mut raw = [[0u32; 4]; 6];
    for ch in 0..3 {
        for e in raw.iter_mut().take(n) {
            e[ch] = b.read(mode.color_bits);
        }
    }
    if mode.alpha_bits > 0 {
        for e in raw.iter_mut().take(n) {
            e[3] = b.read(mode.alpha_bits);
        }
    }
    let mut pbits = [0u32; 6];
    if mode.endpoint_pbits {
        for p in pbits.iter_mut().take(n) {
            *p = b.read(1);
        }
    } else if mode.shared_pbits {
        for s in 0..mode.subsets {
            let p = b.read(1);
            pbits[2 * s] = p;
            pbits[2 * s + 1] = p;
        }
    }
    let has_p = mode.endpoint_pbits || mode.shared_pbits;
    let mut ends = [[0u8; 4]; 6];
    for e in 0..n {
        for ch in 0..4 {
            let bits = if ch < 3 {
                mode.color_bits
            } else {
                mode.alpha_bits
            };
            ends[e][ch] = if bits == 0 {
                255
            } else if has_p {
                widen((raw[e][ch] << 1) | pbits[e], bits + 1)
            } else {
                widen(raw[e][ch], bits)
            };
        }
    }
    let mut index = [0u32; 16];
    for (i, x) in index.iter_mut().enumerate() {
        *x = b.read(mode.index_bits - is_anchor(mode.subsets, partition, i) as u32);
    }
    let mut index2 = [0u32; 16];
    if mode.index2_bits > 0 {
        for (i, x) in index2.iter_mut().enumerate() {
            *x = b.read(mode.index2_bits - (i == 0) as u32);
        }
    }
    std::array::from_fn(|i| {
        let s = subset_of(mode.subsets, partition, i);
        let (e0, e1) = (ends[2 * s], ends[2 * s + 1]);
        let (ci, cb, ai, ab) = if mode.index2_bits == 0 {
            (index[i], mode.index_bits, index[i], mode.index_bits)
        } else if index_select == 0 {
            (index[i], mode.index_bits, index2[i], mode.index2_bits)
        } else {
            (index2[i], mode.index2_bits, index[i], mode.index_bits)
        };
        let (wc, wa) = (weights(cb)[ci as usize], weights(ab)[ai as usize]);
        let mut t = [
            interpolate(e0[0], e1[0], wc),
            interpolate(e0[1], e1[1], wc),
            interpolate(e0[2], e1[2], wc),
            interpolate(e0[3], e1[3], wa),
        ];
        match rotation {
            1 => t.swap(0, 3),
            2 => t.swap(1, 3),
            3 => t.swap(2, 3),
            _ => {}
        }
        t
    })
}

/// An 8-bit endpoint as a 7-bit value and the p-bit shared by its channels: the p-bit whose
/// nearest 7-bit values are closest (squared error, ties to p = 0).
fn endpoint7(t: [u8; 4]) -> ([u32; 4], u32) {
    let fit = |p: u32| -> ([u32; 4], u32) {
        let mut err = 0;
        let v = t.map(|c| {
            let q = (c as u32).saturating_sub(p).div_ceil(2);
            let q = q.min(127);
            let d = c as i32 - ((q << 1) | p) as i32;
            err += (d * d) as u32;
            q
        });
        (v, err)
    };
    let (v0, e0) = fit(0);
    let (v1, e1) = fit(1);
    if e1 < e0 {
        (v1, 1)
    } else {
        (v0, 0)
    }
}

/// Encode one 4×4 block (row-major RGBA8) in mode 6 (one subset, RGBA, 7-bit endpoints with a
/// p-bit each, 4-bit indices): the bounding box of the texels, its diagonal chosen by the sign
/// of each channel's covariance with the widest one, the nearest palette entry per texel (ties
/// to the lower index). Deterministic integer arithmetic.
pub fn encode(block: &[[u8; 4]; 16]) -> [u8; 16] {
    let (mut lo, mut hi) = ([255u8; 4], [0u8; 4]);
    for t in block {
        for c in 0..4 {
            lo[c] = lo[c].min(t[c]);
            hi[c] = hi[c].max(t[c]);
        }
    }
    let widest = (0..4).max_by_key(|&c| (hi[c] - lo[c], 4 - c)).unwrap();
    let sum = |c: usize| block.iter().map(|t| t[c] as i64).sum::<i64>();
    for c in (0..4).filter(|&c| c != widest) {
        let sxy: i64 = block.iter().map(|t| t[c] as i64 * t[widest] as i64).sum();
        if 16 * sxy - sum(c) * sum(widest) < 0 {
            std::mem::swap(&mut lo[c], &mut hi[c]);
        }
    }
    let (mut q0, mut p0) = endpoint7(lo);
    let (mut q1, mut p1) = endpoint7(hi);
    let palette = |q0: [u32; 4], p0: u32, q1: [u32; 4], p1: u32| -> [[u8; 4]; 16] {
        let e0 = q0.map(|v| ((v << 1) | p0) as u8);
        let e1 = q1.map(|v| ((v << 1) | p1) as u8);
        std::array::from_fn(|k| std::array::from_fn(|c| interpolate(e0[c], e1[c], WEIGHTS4[k])))
    };
    let pal = palette(q0, p0, q1, p1);
    let mut index: [u32; 16] = std::array::from_fn(|i| {
        (0..16)
            .min_by_key(|&k| {
                let d: u32 = (0..4)
                    .map(|c| (pal[k][c] as i32 - block[i][c] as i32).pow(2) as u32)
                    .sum();
                (d, k)
            })
            .unwrap() as u32
    });
    // Texel 0 is the anchor: its index's top bit must be 0. Swapping the endpoints and
    // mirroring every index gives the same colours (the weights are symmetric).
    if index[0] >= 8 {
        std::mem::swap(&mut q0, &mut q1);
        std::mem::swap(&mut p0, &mut p1);
        index = index.map(|k| 15 - k);
    }
    let mut b = Bits { value: 0, at: 0 };
    b.write(1 << 6, 7);
    for c in 0..4 {
        b.write(q0[c], 7);
        b.write(q1[c], 7);
    }
    b.write(p0, 1);
    b.write(p1, 1);
    for (i, &k) in index.iter().enumerate() {
        b.write(k, if i == 0 { 3 } else { 4 });
    }
    debug_assert_eq!(b.at, 128);
    b.value.to_le_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random blocks of each mode (the mode bits forced, the rest random), and the empty mode.
    fn random_blocks(per_mode: usize) -> Vec<[u8; 16]> {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut out = vec![[0u8; 16]];
        for m in 0..8 {
            for _ in 0..per_mode {
                let mut b = [0u8; 16];
                b[..8].copy_from_slice(&next().to_le_bytes());
                b[8..].copy_from_slice(&next().to_le_bytes());
                let below = ((2u16 << m) - 1) as u8; // the mode bit and the bits under it
                b[0] = (b[0] & !below) | (1 << m);
                out.push(b);
            }
        }
        out
    }

    #[test]
    fn every_mode_decodes_as_an_independent_decoder_does() {
        for block in random_blocks(2000) {
            let ours = decode(&block);
            let mut theirs = [0u8; 64];
            bcdec_rs::bc7(&block, &mut theirs, 16);
            for i in 0..16 {
                assert_eq!(
                    ours[i],
                    [
                        theirs[4 * i],
                        theirs[4 * i + 1],
                        theirs[4 * i + 2],
                        theirs[4 * i + 3]
                    ],
                    "mode {} block {block:02x?} texel {i}",
                    block[0].trailing_zeros()
                );
            }
        }
    }

    #[test]
    fn widening_and_the_palette_ends() {
        // 5-bit 31 → 255, 0 → 0, 7 bits + p-bit = 8 bits as they are.
        assert_eq!(widen(31, 5), 255);
        assert_eq!(widen(0, 5), 0);
        assert_eq!(widen(16, 5), 132);
        assert_eq!(widen(0b1010101, 7), 0b1010_1011);
        assert_eq!(widen(200, 8), 200);
        // The weights' ends reproduce the endpoints exactly.
        for (a, b) in [(0u8, 255u8), (255, 0), (13, 200)] {
            assert_eq!(interpolate(a, b, 0), a);
            assert_eq!(interpolate(a, b, 64), b);
        }
    }

    #[test]
    fn the_encoder_round_trips_flat_blocks_and_bounds_two_colour_error() {
        for t in [[0u8, 0, 0, 0], [255, 255, 255, 255], [17, 200, 99, 128]] {
            let d = decode(&encode(&[t; 16]));
            for x in d {
                for c in 0..4 {
                    // 7 bits plus a p-bit shared by the channels: within one code.
                    assert!((x[c] as i32 - t[c] as i32).abs() <= 1, "{t:?} → {x:?}");
                }
            }
        }
        let (a, b) = ([250u8, 10, 130, 255], [20u8, 240, 60, 40]);
        let block: [[u8; 4]; 16] = std::array::from_fn(|i| if i % 3 == 0 { a } else { b });
        let d = decode(&encode(&block));
        for (g, s) in d.iter().zip(&block) {
            for c in 0..4 {
                assert!((g[c] as i32 - s[c] as i32).abs() <= 1, "{g:?} vs {s:?}");
            }
        }
        // A block whose first texel is nearer the high end still gets a valid anchor.
        let ramp: [[u8; 4]; 16] = std::array::from_fn(|i| [255 - 16 * i as u8, 0, 0, 255]);
        let d = decode(&encode(&ramp));
        assert!(d
            .iter()
            .zip(&ramp)
            .all(|(g, s)| (g[0] as i32 - s[0] as i32).abs() <= 9));
    }

    #[test]
    fn no_mode_is_transparent_black() {
        assert_eq!(decode(&[0u8; 16]), [[0u8; 4]; 16]);
    }
}
