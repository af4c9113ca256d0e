//! The binary trace format: a chunked writer and a validating streaming reader.
//!
//! Layout, validation rules and error messages are documented in `docs/trace-format.md`; keep the
//! two in step. In short: `MAGIC`, `VERSION` (u32 LE), then chunks
//! `tag [u8;4] | payload length u32 | item count u32 | payload | CRC32 u32`, the CRC covering
//! everything before it in the chunk. One `HEAD` (header JSON) first, then `PRIM` and `QUAD` chunks
//! in item order, then `END ` (totals), then end of file.
//!
//! The reader holds one chunk at a time (payload bytes plus decoded items, buffers reused), so its
//! memory does not grow with the trace; it never panics on any input.

use std::fmt;
use std::fs::File;
use std::io::{self, BufReader, ErrorKind, Read, Write};
use std::path::{Path, PathBuf};

use super::types::{Primitive, Quad, TraceHeader, Vertex, MAGIC, VERSION};

/// Tag of the header chunk (payload: the `TraceHeader` as JSON).
pub const TAG_HEAD: [u8; 4] = *b"HEAD";
/// Tag of a chunk of primitives.
pub const TAG_PRIM: [u8; 4] = *b"PRIM";
/// Tag of a chunk of fragment quads.
pub const TAG_QUAD: [u8; 4] = *b"QUAD";
/// Tag of the final chunk (payload: totals).
pub const TAG_END: [u8; 4] = *b"END ";

/// Bytes before the first chunk: magic + version.
pub const PREAMBLE_SIZE: usize = 12;
/// Bytes of a chunk's fixed header: tag + payload length + item count.
pub const CHUNK_HEADER_SIZE: usize = 12;
/// Bytes of a chunk's trailing checksum.
pub const CHUNK_CRC_SIZE: usize = 4;
/// Bytes of one encoded primitive: material u16 + 3 × (4 + 2) f32.
pub const PRIMITIVE_RECORD_SIZE: usize = 2 + 3 * 6 * 4;
/// Extra bytes of a primitive record when the header says the vertices carry shading geometry
/// (`effects.shading`): per vertex normal, tangent_u, tangent_v and to_eye, 12 f32.
pub const GEOMETRY_RECORD_SIZE: usize = 3 * 12 * 4;

/// The size of one primitive record under `header`.
pub fn primitive_record_size(header: &TraceHeader) -> usize {
    PRIMITIVE_RECORD_SIZE
        + if header.effects.shading {
            GEOMETRY_RECORD_SIZE
        } else {
            0
        }
}
/// Bytes of one encoded quad: x u16, y u16, coverage u8, primitive u32 (packed).
pub const QUAD_RECORD_SIZE: usize = 9;
/// Bytes of the END payload: total primitives u64 + total quads u64.
pub const END_RECORD_SIZE: usize = 16;
/// Largest accepted payload of any chunk (16 MiB); refused before allocating.
pub const MAX_PAYLOAD: u32 = 16 << 20;
/// Largest accepted header JSON (1 MiB); refused before allocating.
pub const MAX_HEADER_JSON: u32 = 1 << 20;
/// Largest accepted screen width or height.
pub const MAX_RESOLUTION: u32 = 16384;
/// Largest accepted number of materials (a primitive's material is a u16).
pub const MAX_MATERIALS: usize = 65535;
/// Largest accepted number of primitives (a quad's primitive index is a u32).
pub const MAX_PRIMITIVES: u64 = 1 << 32;
/// Items per chunk the writer emits at most.
pub const CHUNK_ITEMS: usize = 4096;

/// A chunk tag, displayed as a quoted string with non-printable bytes escaped (`"QU\x00D"`).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Tag(pub [u8; 4]);

impl fmt::Display for Tag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "\"{}\"", escape_bytes(&self.0))
    }
}

impl fmt::Debug for Tag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

/// Printable ASCII as is, everything else (and `"`/`\`) as `\xNN`.
pub fn escape_bytes(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len());
    for &b in bytes {
        if (0x20..0x7f).contains(&b) && b != b'"' && b != b'\\' {
            s.push(b as char);
        } else {
            s.push_str(&format!("\\x{b:02x}"));
        }
    }
    s
}

/// Text from a file made safe to print: control characters (terminal escapes, NUL, newlines)
/// and bidirectional overrides shown as `\u{..}`, backslashes doubled; the rest as it is.
pub fn escape_text(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        let bidi = matches!(c, '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}');
        if c == '\\' {
            out.push_str("\\\\");
        } else if c.is_control() || bidi {
            out.push_str(&format!("\\u{{{:x}}}", c as u32));
        } else {
            out.push(c);
        }
    }
    out
}

fn hex_bytes(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Which kind of item an error or count is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ItemKind {
    Primitive,
    Quad,
}

impl fmt::Display for ItemKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ItemKind::Primitive => "primitive",
            ItemKind::Quad => "quad",
        })
    }
}

/// Where an item is: its chunk, its index among items of its kind, its record's byte offset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ItemLocation {
    /// Chunk index in the file (0 = HEAD).
    pub chunk: u64,
    /// Index of the item among all items of its kind (primitive number / quad number).
    pub index: u64,
    /// Index of the item inside its chunk.
    pub in_chunk: u64,
    /// Byte offset of the item's record in the file.
    pub offset: u64,
}

impl fmt::Display for ItemLocation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "chunk {}, item {} of the chunk, byte offset {}",
            self.chunk, self.in_chunk, self.offset
        )
    }
}

/// What is semantically wrong with a header.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HeaderProblem {
    Resolution {
        width: u32,
        height: u32,
    },
    TooManyMaterials {
        count: usize,
    },
    MaterialTexture {
        material: usize,
        name: String,
        texture: u32,
        textures: usize,
    },
    TextureSize {
        texture: usize,
        name: String,
        width: u32,
        height: u32,
    },
    TooManyPrimitives {
        count: u64,
    },
    /// An inconsistent shading part: bump map or texture indices, flags.
    Shading(String),
}

impl fmt::Display for HeaderProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HeaderProblem::Shading(m) => write!(f, "{m}"),
            HeaderProblem::Resolution { width, height } => write!(
                f,
                "resolution {width}×{height}: width and height must be in 1..={MAX_RESOLUTION}"
            ),
            HeaderProblem::TooManyMaterials { count } => {
                write!(f, "{count} materials, at most {MAX_MATERIALS} allowed")
            }
            HeaderProblem::MaterialTexture { material, name, texture, textures } => write!(
                f,
                "material {material} ({name:?}) uses texture {texture}, but there are only {textures} textures"
            ),
            HeaderProblem::TextureSize { texture, name, width, height } => write!(
                f,
                "texture {texture} ({name:?}) has size {width}×{height}; both must be at least 1"
            ),
            HeaderProblem::TooManyPrimitives { count } => write!(
                f,
                "primitive count {count} exceeds the maximum {MAX_PRIMITIVES}"
            ),
        }
    }
}

/// What is wrong with a primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum PrimitiveProblem {
    MaterialOutOfRange {
        material: u16,
        materials: usize,
    },
    NonFinite {
        vertex: usize,
        component: &'static str,
        value: f32,
    },
    NonPositiveW {
        vertex: usize,
        w: f32,
    },
}

impl fmt::Display for PrimitiveProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PrimitiveProblem::MaterialOutOfRange {
                material,
                materials,
            } => write!(
                f,
                "material {material} out of range (the header has {materials} materials)"
            ),
            PrimitiveProblem::NonFinite {
                vertex,
                component,
                value,
            } => {
                write!(f, "vertex {vertex} {component} is not finite ({value})")
            }
            PrimitiveProblem::NonPositiveW { vertex, w } => {
                write!(f, "vertex {vertex} has clip w = {w}, must be > 0")
            }
        }
    }
}

/// What is wrong with a quad.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum QuadProblem {
    OddPosition {
        x: u16,
        y: u16,
    },
    OutsideResolution {
        x: u16,
        y: u16,
        width: u32,
        height: u32,
    },
    CoveredPixelOutside {
        x: u32,
        y: u32,
        width: u32,
        height: u32,
    },
    Coverage {
        coverage: u8,
    },
    UndefinedPrimitive {
        primitive: u32,
        defined: u64,
    },
}

impl fmt::Display for QuadProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QuadProblem::OddPosition { x, y } => {
                write!(f, "position ({x}, {y}) is not even")
            }
            QuadProblem::OutsideResolution {
                x,
                y,
                width,
                height,
            } => write!(
                f,
                "position ({x}, {y}) is outside the {width}×{height} screen"
            ),
            QuadProblem::CoveredPixelOutside {
                x,
                y,
                width,
                height,
            } => write!(
                f,
                "covered pixel ({x}, {y}) is outside the {width}×{height} screen"
            ),
            QuadProblem::Coverage { coverage } => {
                write!(f, "coverage {coverage:#x} must be in 0x1..=0xf")
            }
            QuadProblem::UndefinedPrimitive { primitive, defined } => write!(
                f,
                "refers to primitive {primitive}, but only {defined} primitives precede it"
            ),
        }
    }
}

/// Everything that can go wrong reading or writing a trace. Messages say what and where.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("cannot open trace {}: {source}", path.display())]
    Open { path: PathBuf, source: io::Error },
    #[error("I/O error reading the trace at byte offset {offset}: {source}")]
    Io { offset: u64, source: io::Error },
    #[error("I/O error writing the trace: {0}")]
    Write(#[source] io::Error),
    #[error(
        "not a texsim trace: magic at byte offset 0 is \"{}\" (hex {}), expected \"TEXSIMTR\"",
        escape_bytes(found),
        hex_bytes(found)
    )]
    BadMagic { found: [u8; 8] },
    #[error(
        "unsupported trace format version {found} at byte offset 8 (this texsim reads version \
         {supported} only); re-record the trace"
    )]
    UnsupportedVersion { found: u32, supported: u32 },
    #[error(
        "trace truncated: the file ends at byte offset {end} inside {inside} \
         (needed {needed} bytes from offset {start}, found {got})"
    )]
    Truncated {
        start: u64,
        end: u64,
        inside: String,
        needed: u64,
        got: u64,
    },
    #[error(
        "checksum mismatch in chunk {chunk} (tag {tag}) at byte offset {offset}: \
         stored {stored:#010x}, computed {computed:#010x} (the file is corrupt)"
    )]
    ChecksumMismatch {
        chunk: u64,
        tag: Tag,
        offset: u64,
        stored: u32,
        computed: u32,
    },
    #[error("unknown chunk tag {tag} in chunk {chunk} at byte offset {offset}")]
    UnknownTag { chunk: u64, tag: Tag, offset: u64 },
    #[error(
        "chunk {chunk} (tag {tag}) at byte offset {offset}: payload length {length} exceeds the \
         limit of {limit} bytes"
    )]
    ChunkTooLarge {
        chunk: u64,
        tag: Tag,
        offset: u64,
        length: u32,
        limit: u32,
    },
    #[error(
        "chunk {chunk} (tag {tag}) at byte offset {offset}: payload length {length} is not item \
         count {count} × record size {record_size}"
    )]
    BadChunkLength {
        chunk: u64,
        tag: Tag,
        offset: u64,
        length: u32,
        count: u32,
        record_size: u32,
    },
    #[error(
        "chunk {chunk} (tag {tag}) at byte offset {offset}: item count {count}, expected {expected}"
    )]
    BadChunkCount {
        chunk: u64,
        tag: Tag,
        offset: u64,
        count: u32,
        expected: &'static str,
    },
    #[error("the first chunk (byte offset {offset}) has tag {tag}, expected \"HEAD\"")]
    MissingHeader { tag: Tag, offset: u64 },
    #[error("a second HEAD chunk: chunk {chunk} at byte offset {offset}")]
    DuplicateHeader { chunk: u64, offset: u64 },
    #[error("the header JSON (payload at byte offset {offset}) is invalid: {source}")]
    HeaderJson {
        offset: u64,
        source: serde_json::Error,
    },
    #[error("invalid trace header (payload at byte offset {offset}): {problem}")]
    InvalidHeader { offset: u64, problem: HeaderProblem },
    #[error("invalid primitive {} ({at}): {problem}", at.index)]
    InvalidPrimitive {
        at: ItemLocation,
        problem: PrimitiveProblem,
    },
    #[error("invalid quad {} ({at}): {problem}", at.index)]
    InvalidQuad {
        at: ItemLocation,
        problem: QuadProblem,
    },
    #[error("{kind} {} ({at}) is more than the header's {kind} count {header}", at.index)]
    TooManyItems {
        at: ItemLocation,
        kind: ItemKind,
        header: u64,
    },
    #[error(
        "END chunk {chunk} at byte offset {offset}: total {kind}s {end} disagrees with the header \
         ({header}) or with the {kind}s read ({read})"
    )]
    EndMismatch {
        chunk: u64,
        offset: u64,
        kind: ItemKind,
        end: u64,
        header: u64,
        read: u64,
    },
    #[error("data after the END chunk, starting at byte offset {offset}")]
    DataAfterEnd { offset: u64 },
    #[error("the header announces {header} {kind}s but {written} were written")]
    CountMismatch {
        kind: ItemKind,
        header: u64,
        written: u64,
    },
    #[error("the trace {what} already failed at byte offset {offset}; it cannot continue")]
    Failed { what: &'static str, offset: u64 },
}

impl TraceError {
    /// Byte offset the error is about, when it has one.
    pub fn offset(&self) -> Option<u64> {
        use TraceError::*;
        match self {
            Open { .. } | Write(_) | CountMismatch { .. } => None,
            BadMagic { .. } => Some(0),
            UnsupportedVersion { .. } => Some(8),
            Io { offset, .. }
            | ChecksumMismatch { offset, .. }
            | UnknownTag { offset, .. }
            | ChunkTooLarge { offset, .. }
            | BadChunkLength { offset, .. }
            | BadChunkCount { offset, .. }
            | MissingHeader { offset, .. }
            | DuplicateHeader { offset, .. }
            | HeaderJson { offset, .. }
            | InvalidHeader { offset, .. }
            | EndMismatch { offset, .. }
            | DataAfterEnd { offset }
            | Failed { offset, .. } => Some(*offset),
            Truncated { end, .. } => Some(*end),
            InvalidPrimitive { at, .. } | InvalidQuad { at, .. } | TooManyItems { at, .. } => {
                Some(at.offset)
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Validation shared by writer and reader.

/// Check a header's semantic rules (resolution, materials, textures, counts).
pub fn validate_header(h: &TraceHeader) -> Result<(), HeaderProblem> {
    if h.width == 0 || h.height == 0 || h.width > MAX_RESOLUTION || h.height > MAX_RESOLUTION {
        return Err(HeaderProblem::Resolution {
            width: h.width,
            height: h.height,
        });
    }
    if h.materials.len() > MAX_MATERIALS {
        return Err(HeaderProblem::TooManyMaterials {
            count: h.materials.len(),
        });
    }
    for (i, t) in h.textures.iter().enumerate() {
        if t.width == 0 || t.height == 0 {
            return Err(HeaderProblem::TextureSize {
                texture: i,
                name: t.name.clone(),
                width: t.width,
                height: t.height,
            });
        }
    }
    for (i, m) in h.materials.iter().enumerate() {
        if m.texture as usize >= h.textures.len() {
            return Err(HeaderProblem::MaterialTexture {
                material: i,
                name: m.name.clone(),
                texture: m.texture,
                textures: h.textures.len(),
            });
        }
    }
    for (i, b) in h.bump_maps.iter().enumerate() {
        if b.texture as usize >= h.textures.len() || !b.strength.is_finite() {
            return Err(HeaderProblem::Shading(format!(
                "bump map {i} ({:?}) uses texture {} of {} with strength {}",
                b.name,
                b.texture,
                h.textures.len(),
                b.strength
            )));
        }
    }
    for (i, m) in h.materials.iter().enumerate() {
        let Some(sh) = &m.shading else { continue };
        if !h.effects.shading {
            return Err(HeaderProblem::Shading(format!(
                "material {i} ({:?}) is shaded but effects.shading is not set",
                m.name
            )));
        }
        if let Some(b) = sh.bump.filter(|&b| b as usize >= h.bump_maps.len()) {
            return Err(HeaderProblem::Shading(format!(
                "material {i} ({:?}) uses bump map {b}, but there are only {}",
                m.name,
                h.bump_maps.len()
            )));
        }
        if let Some(problem) = sh.problem() {
            return Err(HeaderProblem::Shading(format!(
                "material {i} ({:?}): {problem}",
                m.name
            )));
        }
    }
    if let Some(e) = &h.environment {
        if !(e.width.is_power_of_two() && e.height.is_power_of_two()) {
            return Err(HeaderProblem::Shading(format!(
                "environment {}×{}: sides must be powers of two",
                e.width, e.height
            )));
        }
    }
    if h.primitive_count > MAX_PRIMITIVES {
        return Err(HeaderProblem::TooManyPrimitives {
            count: h.primitive_count,
        });
    }
    Ok(())
}

/// Check one primitive against a header with `materials` materials.
pub fn check_primitive(p: &Primitive, materials: usize) -> Result<(), PrimitiveProblem> {
    if p.material as usize >= materials {
        return Err(PrimitiveProblem::MaterialOutOfRange {
            material: p.material,
            materials,
        });
    }
    const NAMES: [&str; 6] = ["clip x", "clip y", "clip z", "clip w", "u", "v"];
    const GEOM: [&str; 4] = ["normal", "tangent_u", "tangent_v", "to_eye"];
    for (vi, v) in p.vertices.iter().enumerate() {
        let vals = [v.clip[0], v.clip[1], v.clip[2], v.clip[3], v.uv[0], v.uv[1]];
        for (c, &value) in vals.iter().enumerate() {
            if !value.is_finite() {
                return Err(PrimitiveProblem::NonFinite {
                    vertex: vi,
                    component: NAMES[c],
                    value,
                });
            }
        }
        let g = &v.geom;
        for (c, vec) in [g.normal, g.tangent_u, g.tangent_v, g.to_eye]
            .iter()
            .enumerate()
        {
            if let Some(&value) = vec.iter().find(|x| !x.is_finite()) {
                return Err(PrimitiveProblem::NonFinite {
                    vertex: vi,
                    component: GEOM[c],
                    value,
                });
            }
        }
        // `!(w > 0)` also catches NaN, already refused above.
        if v.clip[3] <= 0.0 {
            return Err(PrimitiveProblem::NonPositiveW {
                vertex: vi,
                w: v.clip[3],
            });
        }
    }
    Ok(())
}

/// Check one quad on a `width`×`height` screen after `defined` primitives.
#[inline]
pub fn check_quad(q: &Quad, width: u32, height: u32, defined: u64) -> Result<(), QuadProblem> {
    let (x, y) = (q.x as u32, q.y as u32);
    // Fast path: one combined test for the common valid case.
    let right_ok = x + 1 < width || q.coverage & 0b1010 == 0;
    let bottom_ok = y + 1 < height || q.coverage & 0b1100 == 0;
    if (x | y) & 1 == 0
        && x < width
        && y < height
        && q.coverage.wrapping_sub(1) < 15
        && (q.primitive as u64) < defined
        && right_ok
        && bottom_ok
    {
        return Ok(());
    }
    if (x | y) & 1 != 0 {
        return Err(QuadProblem::OddPosition { x: q.x, y: q.y });
    }
    if x >= width || y >= height {
        return Err(QuadProblem::OutsideResolution {
            x: q.x,
            y: q.y,
            width,
            height,
        });
    }
    if q.coverage == 0 || q.coverage > 15 {
        return Err(QuadProblem::Coverage {
            coverage: q.coverage,
        });
    }
    for bit in 0..4u32 {
        let (px, py) = (x + (bit & 1), y + (bit >> 1));
        if q.coverage & (1 << bit) != 0 && (px >= width || py >= height) {
            return Err(QuadProblem::CoveredPixelOutside {
                x: px,
                y: py,
                width,
                height,
            });
        }
    }
    Err(QuadProblem::UndefinedPrimitive {
        primitive: q.primitive,
        defined,
    })
}

// ---------------------------------------------------------------------------------------------
// Encoding.

/// Append one primitive record (`PRIMITIVE_RECORD_SIZE` bytes, plus `GEOMETRY_RECORD_SIZE`
/// with `geometry`) to `out`.
pub fn encode_primitive(p: &Primitive, geometry: bool, out: &mut Vec<u8>) {
    out.extend_from_slice(&p.material.to_le_bytes());
    for v in &p.vertices {
        for c in v.clip.iter().chain(v.uv.iter()) {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    if geometry {
        for v in &p.vertices {
            let g = &v.geom;
            for c in g
                .normal
                .iter()
                .chain(&g.tangent_u)
                .chain(&g.tangent_v)
                .chain(&g.to_eye)
            {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
}

/// Append one quad record (`QUAD_RECORD_SIZE` bytes) to `out`.
pub fn encode_quad(q: &Quad, out: &mut Vec<u8>) {
    out.extend_from_slice(&q.x.to_le_bytes());
    out.extend_from_slice(&q.y.to_le_bytes());
    out.push(q.coverage);
    out.extend_from_slice(&q.primitive.to_le_bytes());
}

/// The checksum of one chunk's bytes (header and payload), chained: seeded with the previous
/// chunk's checksum (0 for the first), so that removed, repeated or reordered chunks fail too.
pub fn chunk_crc(previous: u32, bytes: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new_with_initial(previous);
    h.update(bytes);
    h.finalize()
}

/// Append a complete chunk (header, payload, CRC chained on `previous`) to `out` and return its
/// checksum. No validation: tests use it to build raw, possibly invalid traces.
pub fn encode_chunk(
    tag: [u8; 4],
    count: u32,
    payload: &[u8],
    previous: u32,
    out: &mut Vec<u8>,
) -> u32 {
    let start = out.len();
    out.extend_from_slice(&tag);
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&count.to_le_bytes());
    out.extend_from_slice(payload);
    let crc = chunk_crc(previous, &out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
    crc
}

/// Recompute every chunk's chained checksum in place, walking the chunk lengths from the
/// preamble on (for tests and the fuzzer: a mutation "behind valid checksums"). Returns false
/// (and stops) when a chunk's declared length runs past the end of the file.
pub fn reseal_checksums(bytes: &mut [u8]) -> bool {
    let mut at = PREAMBLE_SIZE;
    let mut previous = 0u32;
    while at + CHUNK_HEADER_SIZE <= bytes.len() {
        let len = u32::from_le_bytes([bytes[at + 4], bytes[at + 5], bytes[at + 6], bytes[at + 7]])
            as usize;
        let Some(end) = (at + CHUNK_HEADER_SIZE).checked_add(len) else {
            return false;
        };
        if end + CHUNK_CRC_SIZE > bytes.len() {
            return false;
        }
        previous = chunk_crc(previous, &bytes[at..end]);
        bytes[end..end + CHUNK_CRC_SIZE].copy_from_slice(&previous.to_le_bytes());
        at = end + CHUNK_CRC_SIZE;
    }
    true
}

/// The 12 bytes every trace starts with.
pub fn preamble() -> [u8; PREAMBLE_SIZE] {
    let mut p = [0u8; PREAMBLE_SIZE];
    p[..8].copy_from_slice(&MAGIC);
    p[8..].copy_from_slice(&VERSION.to_le_bytes());
    p
}

/// The END payload for the given totals.
pub fn end_payload(primitives: u64, quads: u64) -> [u8; END_RECORD_SIZE] {
    let mut p = [0u8; END_RECORD_SIZE];
    p[..8].copy_from_slice(&primitives.to_le_bytes());
    p[8..].copy_from_slice(&quads.to_le_bytes());
    p
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Pending {
    None,
    Primitives,
    Quads,
}

/// Writes a trace: buffers items into chunks of up to `CHUNK_ITEMS`, one kind at a time, so chunk
/// order is item order. Refuses invalid items and wrong totals.
pub struct TraceWriter<W: Write> {
    out: W,
    width: u32,
    height: u32,
    materials: usize,
    /// Primitive records carry shading geometry.
    geometry: bool,
    header_primitives: u64,
    header_quads: u64,
    primitives: u64,
    quads: u64,
    pending: Pending,
    pending_count: u32,
    payload: Vec<u8>,
    /// Bytes written so far.
    offset: u64,
    /// Index of the next chunk to be written.
    chunk: u64,
    /// Checksum of the last chunk written (the next one's seed).
    previous_crc: u32,
    failed: bool,
}

impl<W: Write> TraceWriter<W> {
    /// Validate `header`, then write magic, version and the HEAD chunk.
    pub fn new(out: W, header: &TraceHeader) -> Result<Self, TraceError> {
        let payload_offset = (PREAMBLE_SIZE + CHUNK_HEADER_SIZE) as u64;
        validate_header(header).map_err(|problem| TraceError::InvalidHeader {
            offset: payload_offset,
            problem,
        })?;
        let json = serde_json::to_vec(header).map_err(|source| TraceError::HeaderJson {
            offset: payload_offset,
            source,
        })?;
        if json.len() > MAX_HEADER_JSON as usize {
            return Err(TraceError::ChunkTooLarge {
                chunk: 0,
                tag: Tag(TAG_HEAD),
                offset: PREAMBLE_SIZE as u64,
                length: u32::try_from(json.len()).unwrap_or(u32::MAX),
                limit: MAX_HEADER_JSON,
            });
        }
        let mut w = TraceWriter {
            out,
            width: header.width,
            height: header.height,
            materials: header.materials.len(),
            geometry: header.effects.shading,
            header_primitives: header.primitive_count,
            header_quads: header.quad_count,
            primitives: 0,
            quads: 0,
            pending: Pending::None,
            pending_count: 0,
            payload: Vec::with_capacity(CHUNK_ITEMS * primitive_record_size(header)),
            offset: 0,
            chunk: 0,
            previous_crc: 0,
            failed: false,
        };
        w.write_raw(&preamble())?;
        w.write_chunk(TAG_HEAD, 1, &json)?;
        Ok(w)
    }

    fn write_raw(&mut self, bytes: &[u8]) -> Result<(), TraceError> {
        if let Err(e) = self.out.write_all(bytes) {
            self.failed = true;
            return Err(TraceError::Write(e));
        }
        self.offset += bytes.len() as u64;
        Ok(())
    }

    fn write_chunk(&mut self, tag: [u8; 4], count: u32, payload: &[u8]) -> Result<(), TraceError> {
        let mut head = [0u8; CHUNK_HEADER_SIZE];
        head[..4].copy_from_slice(&tag);
        head[4..8].copy_from_slice(&(payload.len() as u32).to_le_bytes());
        head[8..].copy_from_slice(&count.to_le_bytes());
        let mut h = crc32fast::Hasher::new_with_initial(self.previous_crc);
        h.update(&head);
        h.update(payload);
        let crc = h.finalize();
        self.write_raw(&head)?;
        self.write_raw(payload)?;
        self.write_raw(&crc.to_le_bytes())?;
        self.previous_crc = crc;
        self.chunk += 1;
        Ok(())
    }

    fn flush_pending(&mut self) -> Result<(), TraceError> {
        let tag = match self.pending {
            Pending::None => return Ok(()),
            Pending::Primitives => TAG_PRIM,
            Pending::Quads => TAG_QUAD,
        };
        let payload = std::mem::take(&mut self.payload);
        let r = self.write_chunk(tag, self.pending_count, &payload);
        self.payload = payload;
        self.payload.clear();
        self.pending = Pending::None;
        self.pending_count = 0;
        r
    }

    fn check_alive(&self) -> Result<(), TraceError> {
        if self.failed {
            Err(TraceError::Failed {
                what: "writer",
                offset: self.offset,
            })
        } else {
            Ok(())
        }
    }

    /// Where the next item of kind `kind` will be written.
    fn next_location(&self, kind: Pending, index: u64) -> ItemLocation {
        let (chunk, in_chunk, chunk_start) = if self.pending == kind {
            (self.chunk, self.pending_count as u64, self.offset)
        } else if self.pending == Pending::None {
            (self.chunk, 0, self.offset)
        } else {
            // The other kind's pending chunk is written first.
            let other = (CHUNK_HEADER_SIZE + self.payload.len() + CHUNK_CRC_SIZE) as u64;
            (self.chunk + 1, 0, self.offset + other)
        };
        let size = if kind == Pending::Primitives {
            PRIMITIVE_RECORD_SIZE
                + if self.geometry {
                    GEOMETRY_RECORD_SIZE
                } else {
                    0
                }
        } else {
            QUAD_RECORD_SIZE
        };
        ItemLocation {
            chunk,
            index,
            in_chunk,
            offset: chunk_start + CHUNK_HEADER_SIZE as u64 + in_chunk * size as u64,
        }
    }

    fn start_item(&mut self, kind: Pending) -> Result<(), TraceError> {
        if self.pending != kind {
            self.flush_pending()?;
            self.pending = kind;
        }
        Ok(())
    }

    fn end_item(&mut self) -> Result<(), TraceError> {
        self.pending_count += 1;
        if self.pending_count as usize >= CHUNK_ITEMS {
            self.flush_pending()?;
        }
        Ok(())
    }

    /// Add a primitive (it gets the next primitive number).
    pub fn primitive(&mut self, p: &Primitive) -> Result<(), TraceError> {
        self.check_alive()?;
        if self.primitives >= self.header_primitives {
            return Err(TraceError::TooManyItems {
                at: self.next_location(Pending::Primitives, self.primitives),
                kind: ItemKind::Primitive,
                header: self.header_primitives,
            });
        }
        if let Err(problem) = check_primitive(p, self.materials) {
            return Err(TraceError::InvalidPrimitive {
                at: self.next_location(Pending::Primitives, self.primitives),
                problem,
            });
        }
        self.start_item(Pending::Primitives)?;
        encode_primitive(p, self.geometry, &mut self.payload);
        self.primitives += 1;
        self.end_item()
    }

    /// Add a quad; its primitive must already have been added.
    pub fn quad(&mut self, q: &Quad) -> Result<(), TraceError> {
        self.check_alive()?;
        if self.quads >= self.header_quads {
            return Err(TraceError::TooManyItems {
                at: self.next_location(Pending::Quads, self.quads),
                kind: ItemKind::Quad,
                header: self.header_quads,
            });
        }
        if let Err(problem) = check_quad(q, self.width, self.height, self.primitives) {
            return Err(TraceError::InvalidQuad {
                at: self.next_location(Pending::Quads, self.quads),
                problem,
            });
        }
        self.start_item(Pending::Quads)?;
        encode_quad(q, &mut self.payload);
        self.quads += 1;
        self.end_item()
    }

    /// Items written so far: (primitives, quads).
    pub fn counts(&self) -> (u64, u64) {
        (self.primitives, self.quads)
    }

    /// Write the pending chunk and END, flush, and return the output. Fails (without writing END)
    /// when the totals differ from the header's counts.
    pub fn finish(mut self) -> Result<W, TraceError> {
        self.check_alive()?;
        if self.primitives != self.header_primitives {
            return Err(TraceError::CountMismatch {
                kind: ItemKind::Primitive,
                header: self.header_primitives,
                written: self.primitives,
            });
        }
        if self.quads != self.header_quads {
            return Err(TraceError::CountMismatch {
                kind: ItemKind::Quad,
                header: self.header_quads,
                written: self.quads,
            });
        }
        self.flush_pending()?;
        let end = end_payload(self.primitives, self.quads);
        self.write_chunk(TAG_END, 1, &end)?;
        self.out.flush().map_err(TraceError::Write)?;
        Ok(self.out)
    }
}

/// Encode a whole trace in memory (validating like `TraceWriter`).
pub fn encode_trace(
    header: &TraceHeader,
    primitives: &[Primitive],
    quads: &[Quad],
) -> Result<Vec<u8>, TraceError> {
    let mut w = TraceWriter::new(Vec::new(), header)?;
    for p in primitives {
        w.primitive(p)?;
    }
    for q in quads {
        w.quad(q)?;
    }
    w.finish()
}

// ---------------------------------------------------------------------------------------------
// Decoding.

/// One decoded chunk of items, borrowed from the reader until its next call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TraceChunk<'a> {
    Primitives(&'a [Primitive]),
    Quads(&'a [Quad]),
}

/// One item, as returned by `TraceReader::next_item` (by value: items are read one at a time,
/// so the size of the larger variant costs nothing).
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum TraceItem {
    Primitive(Primitive),
    Quad(Quad),
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum State {
    Chunks,
    Done,
    Failed,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Current {
    None,
    Primitives,
    Quads,
}

/// Reads a trace as a stream of chunks, validating everything; memory is bounded by one chunk.
pub struct TraceReader<R: Read> {
    input: R,
    header: TraceHeader,
    offset: u64,
    /// Index of the next chunk to read.
    chunk: u64,
    /// Checksum of the last chunk read (the next one's seed).
    previous_crc: u32,
    primitives: u64,
    quads: u64,
    payload: Vec<u8>,
    prims: Vec<Primitive>,
    quad_buf: Vec<Quad>,
    current: Current,
    cursor: usize,
    state: State,
}

impl<R: Read> fmt::Debug for TraceReader<R> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TraceReader")
            .field("scene", &self.header.scene_name)
            .field("offset", &self.offset)
            .field("chunks_read", &self.chunk)
            .field("primitives", &self.primitives)
            .field("quads", &self.quads)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

impl<W: Write> fmt::Debug for TraceWriter<W> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TraceWriter")
            .field("offset", &self.offset)
            .field("chunks_written", &self.chunk)
            .field("primitives", &self.primitives)
            .field("quads", &self.quads)
            .finish_non_exhaustive()
    }
}

/// Read until `buf` is full or end of input; returns the number of bytes read.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

struct RawChunk {
    tag: [u8; 4],
    count: u32,
    /// Byte offset of the chunk's tag.
    start: u64,
    /// Chunk index.
    index: u64,
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn decode_primitive(r: &[u8]) -> Primitive {
    // `r` is exactly PRIMITIVE_RECORD_SIZE bytes, or that plus GEOMETRY_RECORD_SIZE (from
    // chunks_exact).
    let mut p = Primitive {
        material: u16::from_le_bytes([r[0], r[1]]),
        ..Primitive::default()
    };
    for (vi, v) in p.vertices.iter_mut().enumerate() {
        let base = 2 + vi * 24;
        *v = Vertex {
            clip: [
                f32_at(r, base),
                f32_at(r, base + 4),
                f32_at(r, base + 8),
                f32_at(r, base + 12),
            ],
            uv: [f32_at(r, base + 16), f32_at(r, base + 20)],
            ..Vertex::default()
        };
    }
    if r.len() >= PRIMITIVE_RECORD_SIZE + GEOMETRY_RECORD_SIZE {
        for (vi, v) in p.vertices.iter_mut().enumerate() {
            let base = PRIMITIVE_RECORD_SIZE + vi * 48;
            let at = |k: usize| [0, 1, 2].map(|c| f32_at(r, base + 4 * (3 * k + c)));
            v.geom = texsim_models::stages::frame::VertexGeom {
                normal: at(0),
                tangent_u: at(1),
                tangent_v: at(2),
                to_eye: at(3),
            };
        }
    }
    p
}

#[inline]
fn decode_quad(r: &[u8]) -> Quad {
    Quad {
        x: u16::from_le_bytes([r[0], r[1]]),
        y: u16::from_le_bytes([r[2], r[3]]),
        coverage: r[4],
        primitive: u32::from_le_bytes([r[5], r[6], r[7], r[8]]),
    }
}

impl<R: Read> TraceReader<R> {
    /// Read and validate magic, version and the HEAD chunk.
    pub fn new(mut input: R) -> Result<Self, TraceError> {
        let mut pre = [0u8; PREAMBLE_SIZE];
        let got = read_full(&mut input, &mut pre[..8])
            .map_err(|source| TraceError::Io { offset: 0, source })?;
        if got < 8 {
            return Err(TraceError::Truncated {
                start: 0,
                end: got as u64,
                inside: "the magic bytes".into(),
                needed: 8,
                got: got as u64,
            });
        }
        let mut magic = [0u8; 8];
        magic.copy_from_slice(&pre[..8]);
        if magic != MAGIC {
            return Err(TraceError::BadMagic { found: magic });
        }
        let got = read_full(&mut input, &mut pre[8..])
            .map_err(|source| TraceError::Io { offset: 8, source })?;
        if got < 4 {
            return Err(TraceError::Truncated {
                start: 8,
                end: 8 + got as u64,
                inside: "the format version".into(),
                needed: 4,
                got: got as u64,
            });
        }
        let version = u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]]);
        if version != VERSION {
            return Err(TraceError::UnsupportedVersion {
                found: version,
                supported: VERSION,
            });
        }
        let mut r = TraceReader {
            input,
            header: TraceHeader {
                scene_name: String::new(),
                width: 0,
                height: 0,
                order: Default::default(),
                effects: Default::default(),
                background: [0; 4],
                textures: Vec::new(),
                materials: Vec::new(),
                bump_maps: Vec::new(),
                environment: None,
                primitive_count: 0,
                quad_count: 0,
            },
            offset: PREAMBLE_SIZE as u64,
            chunk: 0,
            previous_crc: 0,
            primitives: 0,
            quads: 0,
            payload: Vec::new(),
            prims: Vec::new(),
            quad_buf: Vec::new(),
            current: Current::None,
            cursor: 0,
            state: State::Chunks,
        };
        let raw = r.read_raw_chunk()?;
        if raw.tag != TAG_HEAD {
            return Err(TraceError::MissingHeader {
                tag: Tag(raw.tag),
                offset: raw.start,
            });
        }
        if raw.count != 1 {
            return Err(TraceError::BadChunkCount {
                chunk: raw.index,
                tag: Tag(raw.tag),
                offset: raw.start,
                count: raw.count,
                expected: "1 (one header)",
            });
        }
        let payload_offset = raw.start + CHUNK_HEADER_SIZE as u64;
        let header: TraceHeader =
            serde_json::from_slice(&r.payload).map_err(|source| TraceError::HeaderJson {
                offset: payload_offset,
                source,
            })?;
        validate_header(&header).map_err(|problem| TraceError::InvalidHeader {
            offset: payload_offset,
            problem,
        })?;
        r.header = header;
        r.payload = Vec::new(); // release the JSON bytes; item payloads are sized on demand
        Ok(r)
    }

    /// The validated header.
    pub fn header(&self) -> &TraceHeader {
        &self.header
    }

    /// Bytes consumed so far (after a complete read: the file size).
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// Items read so far: (primitives, quads).
    pub fn counts(&self) -> (u64, u64) {
        (self.primitives, self.quads)
    }

    /// Chunks read so far, HEAD included (= the index of the next chunk).
    pub fn chunks_read(&self) -> u64 {
        self.chunk
    }

    /// Read one chunk's bytes into `self.payload` and verify its checksum and size limits.
    fn read_raw_chunk(&mut self) -> Result<RawChunk, TraceError> {
        let start = self.offset;
        let index = self.chunk;
        let mut head = [0u8; CHUNK_HEADER_SIZE];
        let got = read_full(&mut self.input, &mut head).map_err(|source| TraceError::Io {
            offset: start,
            source,
        })?;
        if got < CHUNK_HEADER_SIZE {
            let inside = if index == 0 {
                "the HEAD chunk's header".to_string()
            } else if got == 0 {
                format!("chunk {index}'s header (no END chunk yet)")
            } else {
                format!("chunk {index}'s header")
            };
            return Err(TraceError::Truncated {
                start,
                end: start + got as u64,
                inside,
                needed: CHUNK_HEADER_SIZE as u64,
                got: got as u64,
            });
        }
        let tag = [head[0], head[1], head[2], head[3]];
        let length = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        let count = u32::from_le_bytes([head[8], head[9], head[10], head[11]]);
        let limit = if tag == TAG_HEAD {
            MAX_HEADER_JSON
        } else {
            MAX_PAYLOAD
        };
        if length > limit {
            return Err(TraceError::ChunkTooLarge {
                chunk: index,
                tag: Tag(tag),
                offset: start,
                length,
                limit,
            });
        }
        let payload_start = start + CHUNK_HEADER_SIZE as u64;
        // length ≤ 16 MiB, checked above: the allocation is bounded.
        self.payload.resize(length as usize, 0);
        let got =
            read_full(&mut self.input, &mut self.payload).map_err(|source| TraceError::Io {
                offset: payload_start,
                source,
            })?;
        if got < length as usize {
            return Err(TraceError::Truncated {
                start: payload_start,
                end: payload_start + got as u64,
                inside: format!("the payload of chunk {index} (tag {})", Tag(tag)),
                needed: length as u64,
                got: got as u64,
            });
        }
        let crc_start = payload_start + length as u64;
        let mut crc = [0u8; CHUNK_CRC_SIZE];
        let got = read_full(&mut self.input, &mut crc).map_err(|source| TraceError::Io {
            offset: crc_start,
            source,
        })?;
        if got < CHUNK_CRC_SIZE {
            return Err(TraceError::Truncated {
                start: crc_start,
                end: crc_start + got as u64,
                inside: format!("the checksum of chunk {index} (tag {})", Tag(tag)),
                needed: CHUNK_CRC_SIZE as u64,
                got: got as u64,
            });
        }
        let stored = u32::from_le_bytes(crc);
        let mut h = crc32fast::Hasher::new_with_initial(self.previous_crc);
        h.update(&head);
        h.update(&self.payload);
        let computed = h.finalize();
        if stored != computed {
            return Err(TraceError::ChecksumMismatch {
                chunk: index,
                tag: Tag(tag),
                offset: start,
                stored,
                computed,
            });
        }
        self.offset = crc_start + CHUNK_CRC_SIZE as u64;
        self.previous_crc = stored;
        self.chunk += 1;
        Ok(RawChunk {
            tag,
            count,
            start,
            index,
        })
    }

    fn check_length(raw: &RawChunk, length: usize, record_size: usize) -> Result<(), TraceError> {
        let expected = (raw.count as u64).checked_mul(record_size as u64);
        if raw.count == 0 && raw.tag != TAG_END {
            return Err(TraceError::BadChunkCount {
                chunk: raw.index,
                tag: Tag(raw.tag),
                offset: raw.start,
                count: raw.count,
                expected: "at least 1 (empty chunks are not written)",
            });
        }
        if expected != Some(length as u64) {
            return Err(TraceError::BadChunkLength {
                chunk: raw.index,
                tag: Tag(raw.tag),
                offset: raw.start,
                length: length as u32,
                count: raw.count,
                record_size: record_size as u32,
            });
        }
        Ok(())
    }

    fn too_many(&self, raw: &RawChunk, kind: ItemKind, done: u64, header: u64) -> TraceError {
        let in_chunk = header.saturating_sub(done);
        let size = match kind {
            ItemKind::Primitive => primitive_record_size(&self.header),
            ItemKind::Quad => QUAD_RECORD_SIZE,
        } as u64;
        TraceError::TooManyItems {
            at: ItemLocation {
                chunk: raw.index,
                index: header,
                in_chunk,
                offset: raw.start + CHUNK_HEADER_SIZE as u64 + in_chunk.saturating_mul(size),
            },
            kind,
            header,
        }
    }

    fn decode_primitives(&mut self, raw: &RawChunk) -> Result<(), TraceError> {
        let record = primitive_record_size(&self.header);
        Self::check_length(raw, self.payload.len(), record)?;
        let total = self.primitives.saturating_add(raw.count as u64);
        if total > self.header.primitive_count {
            return Err(self.too_many(
                raw,
                ItemKind::Primitive,
                self.primitives,
                self.header.primitive_count,
            ));
        }
        let materials = self.header.materials.len();
        self.prims.clear();
        self.prims.reserve(raw.count as usize);
        for (i, rec) in self.payload.chunks_exact(record).enumerate() {
            let p = decode_primitive(rec);
            if let Err(problem) = check_primitive(&p, materials) {
                return Err(TraceError::InvalidPrimitive {
                    at: ItemLocation {
                        chunk: raw.index,
                        index: self.primitives + i as u64,
                        in_chunk: i as u64,
                        offset: raw.start + (CHUNK_HEADER_SIZE + i * record) as u64,
                    },
                    problem,
                });
            }
            self.prims.push(p);
        }
        self.primitives = total;
        Ok(())
    }

    fn decode_quads(&mut self, raw: &RawChunk) -> Result<(), TraceError> {
        Self::check_length(raw, self.payload.len(), QUAD_RECORD_SIZE)?;
        let total = self.quads.saturating_add(raw.count as u64);
        if total > self.header.quad_count {
            return Err(self.too_many(raw, ItemKind::Quad, self.quads, self.header.quad_count));
        }
        let (w, h, defined) = (self.header.width, self.header.height, self.primitives);
        self.quad_buf.clear();
        self.quad_buf.reserve(raw.count as usize);
        let mut bad = None;
        for (i, rec) in self.payload.chunks_exact(QUAD_RECORD_SIZE).enumerate() {
            let q = decode_quad(rec);
            if let Err(problem) = check_quad(&q, w, h, defined) {
                bad = Some((i, problem));
                break;
            }
            self.quad_buf.push(q);
        }
        if let Some((i, problem)) = bad {
            return Err(TraceError::InvalidQuad {
                at: ItemLocation {
                    chunk: raw.index,
                    index: self.quads + i as u64,
                    in_chunk: i as u64,
                    offset: raw.start + (CHUNK_HEADER_SIZE + i * QUAD_RECORD_SIZE) as u64,
                },
                problem,
            });
        }
        self.quads = total;
        Ok(())
    }

    fn check_end(&mut self, raw: &RawChunk) -> Result<(), TraceError> {
        if raw.count != 1 {
            return Err(TraceError::BadChunkCount {
                chunk: raw.index,
                tag: Tag(raw.tag),
                offset: raw.start,
                count: raw.count,
                expected: "1 (one totals record)",
            });
        }
        Self::check_length(raw, self.payload.len(), END_RECORD_SIZE)?;
        let p = &self.payload;
        let end_prims = u64::from_le_bytes([p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]]);
        let end_quads = u64::from_le_bytes([p[8], p[9], p[10], p[11], p[12], p[13], p[14], p[15]]);
        let checks = [
            (
                ItemKind::Primitive,
                end_prims,
                self.header.primitive_count,
                self.primitives,
            ),
            (
                ItemKind::Quad,
                end_quads,
                self.header.quad_count,
                self.quads,
            ),
        ];
        for (kind, end, header, read) in checks {
            if end != header || end != read {
                return Err(TraceError::EndMismatch {
                    chunk: raw.index,
                    offset: raw.start,
                    kind,
                    end,
                    header,
                    read,
                });
            }
        }
        let mut probe = [0u8; 1];
        let got = read_full(&mut self.input, &mut probe).map_err(|source| TraceError::Io {
            offset: self.offset,
            source,
        })?;
        if got != 0 {
            return Err(TraceError::DataAfterEnd {
                offset: self.offset,
            });
        }
        Ok(())
    }

    /// Read the next chunk into the item buffers. `Ok(false)` after a valid END.
    fn load_chunk(&mut self) -> Result<bool, TraceError> {
        self.current = Current::None;
        self.cursor = 0;
        match self.state {
            State::Done => return Ok(false),
            State::Failed => {
                return Err(TraceError::Failed {
                    what: "reader",
                    offset: self.offset,
                });
            }
            State::Chunks => {}
        }
        let r = self.load_chunk_inner();
        match &r {
            Err(_) => self.state = State::Failed,
            Ok(false) => self.state = State::Done,
            Ok(true) => {}
        }
        r
    }

    fn load_chunk_inner(&mut self) -> Result<bool, TraceError> {
        let raw = self.read_raw_chunk()?;
        match raw.tag {
            TAG_PRIM => {
                self.decode_primitives(&raw)?;
                self.current = Current::Primitives;
                Ok(true)
            }
            TAG_QUAD => {
                self.decode_quads(&raw)?;
                self.current = Current::Quads;
                Ok(true)
            }
            TAG_END => {
                self.check_end(&raw)?;
                self.payload = Vec::new();
                self.prims = Vec::new();
                self.quad_buf = Vec::new();
                Ok(false)
            }
            TAG_HEAD => Err(TraceError::DuplicateHeader {
                chunk: raw.index,
                offset: raw.start,
            }),
            tag => Err(TraceError::UnknownTag {
                chunk: raw.index,
                tag: Tag(tag),
                offset: raw.start,
            }),
        }
    }

    /// The next chunk of items (the rest of it, if `next_item` already took some), or `None`
    /// after a valid END with nothing after it.
    pub fn next_chunk(&mut self) -> Result<Option<TraceChunk<'_>>, TraceError> {
        let remaining = match self.current {
            Current::None => 0,
            Current::Primitives => self.prims.len() - self.cursor.min(self.prims.len()),
            Current::Quads => self.quad_buf.len() - self.cursor.min(self.quad_buf.len()),
        };
        if remaining == 0 && !self.load_chunk()? {
            return Ok(None);
        }
        let from = self.cursor;
        match self.current {
            Current::Primitives => {
                self.cursor = self.prims.len();
                Ok(Some(TraceChunk::Primitives(
                    self.prims.get(from..).unwrap_or(&[]),
                )))
            }
            Current::Quads => {
                self.cursor = self.quad_buf.len();
                Ok(Some(TraceChunk::Quads(
                    self.quad_buf.get(from..).unwrap_or(&[]),
                )))
            }
            Current::None => Ok(None),
        }
    }

    /// The next item, or `None` after a valid END.
    pub fn next_item(&mut self) -> Result<Option<TraceItem>, TraceError> {
        loop {
            let item = match self.current {
                Current::Primitives => self
                    .prims
                    .get(self.cursor)
                    .map(|p| TraceItem::Primitive(*p)),
                Current::Quads => self.quad_buf.get(self.cursor).map(|q| TraceItem::Quad(*q)),
                Current::None => None,
            };
            if let Some(item) = item {
                self.cursor += 1;
                return Ok(Some(item));
            }
            if !self.load_chunk()? {
                return Ok(None);
            }
        }
    }

    /// Read (and so verify) everything that is left. Returns the totals (primitives, quads).
    pub fn verify_rest(&mut self) -> Result<(u64, u64), TraceError> {
        while self.next_chunk()?.is_some() {}
        Ok(self.counts())
    }
}

/// Open a trace file for streaming and validate its preamble and header.
///
/// A trace must be a regular file (refused by type before opening): a FIFO would block the open,
/// and replay reads the trace twice (the header, then the items), which a pipe cannot give.
pub fn open_trace(path: &Path) -> Result<TraceReader<BufReader<File>>, TraceError> {
    crate::limits::check_regular(path).map_err(|source| TraceError::Open {
        path: path.to_owned(),
        source,
    })?;
    let file = File::open(path).map_err(|source| TraceError::Open {
        path: path.to_owned(),
        source,
    })?;
    TraceReader::new(BufReader::with_capacity(1 << 16, file))
}

/// Read a whole trace into memory (tests and small tools; replay should stream instead).
pub fn read_all<R: Read>(input: R) -> Result<(TraceHeader, Vec<Primitive>, Vec<Quad>), TraceError> {
    let mut r = TraceReader::new(input)?;
    let (mut prims, mut quads) = (Vec::new(), Vec::new());
    while let Some(chunk) = r.next_chunk()? {
        match chunk {
            TraceChunk::Primitives(p) => prims.extend_from_slice(p),
            TraceChunk::Quads(q) => quads.extend_from_slice(q),
        }
    }
    Ok((r.header, prims, quads))
}
