//! `texsim trace info`: a verified summary of a whole trace, and a text dump for small traces.

use std::fmt;
use std::io::{Read, Write};

use serde::Serialize;

use super::codec::{TraceChunk, TraceError, TraceReader};
use super::types::{TraceHeader, TILE_QUADS};
use crate::scene::TextureSpec;

/// Counts over a whole trace, gathered while streaming (and so verifying) it.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceSummary {
    pub header: TraceHeader,
    /// Size of the trace in bytes (everything the reader consumed).
    pub file_bytes: u64,
    /// Number of chunks, HEAD and END included.
    pub chunks: u64,
    pub primitives: u64,
    pub quads: u64,
    /// Pixels whose coverage bit is set (fragments the texture unit shades).
    pub covered_fragments: u64,
    /// Pixels of the quads whose coverage bit is clear (helper pixels, computed for derivatives).
    pub helper_pixels: u64,
    /// Quads per material, indexed like `header.materials`.
    pub quads_per_material: Vec<u64>,
    /// Primitives per material, indexed like `header.materials`.
    pub primitives_per_material: Vec<u64>,
    /// Pixel bounding box of all quads, `[x0, y0, x1, y1]` with x1, y1 exclusive; `None` without quads.
    pub bbox: Option<[u32; 4]>,
}

/// Stream the whole trace, verifying it, and count what it holds.
///
/// Memory: one chunk plus one u16 per primitive (to attribute quads to materials).
pub fn summarize<R: Read>(mut reader: TraceReader<R>) -> Result<TraceSummary, TraceError> {
    let header = reader.header().clone();
    let materials = header.materials.len();
    let mut s = TraceSummary {
        file_bytes: 0,
        chunks: 0,
        primitives: 0,
        quads: 0,
        covered_fragments: 0,
        helper_pixels: 0,
        quads_per_material: vec![0; materials],
        primitives_per_material: vec![0; materials],
        bbox: None,
        header,
    };
    let mut material_of: Vec<u16> = Vec::new();
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0u32, 0u32);
    while let Some(chunk) = reader.next_chunk()? {
        match chunk {
            TraceChunk::Primitives(ps) => {
                for p in ps {
                    // The reader validated material < materials.
                    if let Some(c) = s.primitives_per_material.get_mut(p.material as usize) {
                        *c += 1;
                    }
                    material_of.push(p.material);
                }
                s.primitives += ps.len() as u64;
            }
            TraceChunk::Quads(qs) => {
                for q in qs {
                    let covered = q.coverage.count_ones() as u64;
                    s.covered_fragments += covered;
                    s.helper_pixels += 4 - covered;
                    // The reader validated the primitive index.
                    if let Some(&m) = material_of.get(q.primitive as usize) {
                        if let Some(c) = s.quads_per_material.get_mut(m as usize) {
                            *c += 1;
                        }
                    }
                    let (x, y) = (q.x as u32, q.y as u32);
                    x0 = x0.min(x);
                    y0 = y0.min(y);
                    x1 = x1.max(x + 2);
                    y1 = y1.max(y + 2);
                }
                s.quads += qs.len() as u64;
            }
        }
    }
    if s.quads > 0 {
        s.bbox = Some([x0, y0, x1, y1]);
    }
    s.file_bytes = reader.offset();
    s.chunks = reader.chunks_read();
    Ok(s)
}

/// A serde enum's kebab-case name (`FragmentOrder::Tiled` → `tiled`).
fn serde_name<T: Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => "?".into(),
    }
}

/// What an environment's source is, in a few words.
fn describe_env(spec: &crate::scene::EnvSpec) -> String {
    use crate::scene::EnvSpec;
    match spec {
        EnvSpec::File { path } => format!("file {path:?}"),
        EnvSpec::Builtin { name } => format!("built-in {name:?}"),
        EnvSpec::MoonSky { .. } => "moon-sky generator".into(),
        EnvSpec::Ramp { colors, .. } => format!("ramp of {} colours", colors.len()),
    }
}

fn describe_source(spec: &TextureSpec) -> String {
    match spec {
        TextureSpec::File { path } => format!("file {path:?}"),
        TextureSpec::Builtin { name } => format!("built-in {name:?}"),
        TextureSpec::Gltf { path, image } => format!("glTF {path:?} image {image}"),
        TextureSpec::Checker {
            size,
            squares,
            colors,
        } => format!(
            "checker {}×{}, {squares}×{squares} squares, colours #{} #{}",
            size[0],
            size[1],
            rgba_hex(colors[0]),
            rgba_hex(colors[1])
        ),
        TextureSpec::Constant { size, color } => {
            format!("constant {}×{} #{}", size[0], size[1], rgba_hex(*color))
        }
        TextureSpec::Waves { size, waves } => {
            format!(
                "waves {size}×{size}, {} triangle waves (16-bit height)",
                waves.len()
            )
        }
        TextureSpec::Stripes { size, periods } => {
            format!("stripes {size}×{size}, {periods} periods (16-bit height)")
        }
        TextureSpec::Text {
            size, text, scale, ..
        } => {
            format!(
                "text {}×{} {text:?}, font pixel {}×{} texels",
                size[0], size[1], scale[0], scale[1]
            )
        }
    }
}

fn rgba_hex(c: [u8; 4]) -> String {
    format!("{:02x}{:02x}{:02x}{:02x}", c[0], c[1], c[2], c[3])
}

fn percent(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        100.0 * part as f64 / whole as f64
    }
}

impl fmt::Display for TraceSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let h = &self.header;
        writeln!(
            f,
            "scene:        {}",
            super::codec::escape_text(&h.scene_name)
        )?;
        writeln!(f, "resolution:   {}×{} pixels", h.width, h.height)?;
        let order = serde_name(&h.order);
        if h.order == super::types::FragmentOrder::Tiled {
            let t = TILE_QUADS * 2;
            writeln!(f, "order:        {order} ({t}×{t}-pixel tiles)")?;
        } else {
            writeln!(f, "order:        {order}")?;
        }
        let e = &h.effects;
        let mut effects: Vec<&str> = Vec::new();
        for (on, name) in [
            (e.color_texture, "color-texture"),
            (e.bump, "bump"),
            (e.roughness, "roughness"),
            (e.environment, "environment"),
        ] {
            if on {
                effects.push(name);
            }
        }
        let effects = if effects.is_empty() {
            "none".to_string()
        } else {
            effects.join(", ")
        };
        writeln!(f, "effects:      {effects}")?;
        writeln!(f, "background:   #{}", rgba_hex(h.background))?;
        writeln!(f, "textures:     {}", h.textures.len())?;
        for (i, t) in h.textures.iter().enumerate() {
            writeln!(
                f,
                "  [{i}] {:?} {}×{} {}{} hash {:#018x} ({})",
                t.name,
                t.width,
                t.height,
                t.format.name(),
                match t.color_space {
                    texsim_models::formats::ColorSpace::Srgb => " sRGB",
                    texsim_models::formats::ColorSpace::Linear => "",
                },
                t.content_hash,
                describe_source(&t.source)
            )?;
        }
        writeln!(f, "materials:    {}", h.materials.len())?;
        for (i, m) in h.materials.iter().enumerate() {
            let prims = self.primitives_per_material.get(i).copied().unwrap_or(0);
            let quads = self.quads_per_material.get(i).copied().unwrap_or(0);
            writeln!(
                f,
                "  [{i}] {:?} texture {} wrap {}/{}: {prims} primitives, {quads} quads ({:.1}%)",
                m.name,
                m.texture,
                serde_name(&m.wrap_u),
                serde_name(&m.wrap_v),
                percent(quads, self.quads)
            )?;
        }
        if !h.bump_maps.is_empty() {
            writeln!(f, "bump maps:    {}", h.bump_maps.len())?;
            for (i, b) in h.bump_maps.iter().enumerate() {
                writeln!(
                    f,
                    "  [{i}] {:?} texture {} {} strength {}",
                    b.name,
                    b.texture,
                    serde_name(&b.kind),
                    b.strength
                )?;
            }
        }
        if let Some(e) = &h.environment {
            writeln!(
                f,
                "environment:  {} from {}×{} ({}) hash {:#018x}",
                serde_name(&e.layout),
                e.width,
                e.height,
                describe_env(&e.source),
                e.content_hash
            )?;
        }
        writeln!(f, "primitives:   {}", self.primitives)?;
        writeln!(f, "quads:        {}", self.quads)?;
        let pixels = self.covered_fragments + self.helper_pixels;
        writeln!(
            f,
            "fragments:    {} covered, {} helper pixels ({:.1}% of quad pixels covered)",
            self.covered_fragments,
            self.helper_pixels,
            percent(self.covered_fragments, pixels)
        )?;
        let screen = h.width as u64 * h.height as u64;
        writeln!(
            f,
            "overdraw:     {:.2} covered fragments per screen pixel",
            if screen == 0 {
                0.0
            } else {
                self.covered_fragments as f64 / screen as f64
            }
        )?;
        match self.bbox {
            Some([x0, y0, x1, y1]) => writeln!(
                f,
                "bounding box: x {x0}..{x1}, y {y0}..{y1} (pixels, end exclusive)"
            )?,
            None => writeln!(f, "bounding box: none (no quads)")?,
        }
        let per_quad = if self.quads == 0 {
            String::new()
        } else {
            format!(
                ", {:.2} bytes per quad",
                self.file_bytes as f64 / self.quads as f64
            )
        };
        write!(
            f,
            "file:         {} bytes in {} chunks{per_quad}",
            self.file_bytes, self.chunks
        )
    }
}

/// Print the header and one line per item (at most `max_items` items), with chunk boundaries; the
/// rest of the trace is still read and verified, and the number of items not shown is printed.
pub fn dump<R: Read>(
    mut reader: TraceReader<R>,
    out: &mut dyn Write,
    max_items: usize,
) -> Result<(), TraceError> {
    let w =
        |out: &mut dyn Write, s: fmt::Arguments<'_>| out.write_fmt(s).map_err(TraceError::Write);
    let json = serde_json::to_string(reader.header()).unwrap_or_else(|e| e.to_string());
    w(
        out,
        format_args!("chunk 0 HEAD at byte offset 12: {json}\n"),
    )?;
    let mut shown = 0usize;
    let mut hidden = 0u64;
    let (mut prim_index, mut quad_index) = (0u64, 0u64);
    loop {
        let chunk_offset = reader.offset();
        let chunk_index = reader.chunks_read();
        let Some(chunk) = reader.next_chunk()? else {
            break;
        };
        let (tag, n) = match chunk {
            TraceChunk::Primitives(p) => ("PRIM", p.len()),
            TraceChunk::Quads(q) => ("QUAD", q.len()),
        };
        if shown < max_items {
            w(
                out,
                format_args!(
                    "chunk {chunk_index} {tag} at byte offset {chunk_offset}: {n} items\n"
                ),
            )?;
        }
        match chunk {
            TraceChunk::Primitives(ps) => {
                for p in ps {
                    if shown < max_items {
                        let v = &p.vertices;
                        w(
                            out,
                            format_args!(
                                "  prim {prim_index} material {}: {} | {} | {}\n",
                                p.material,
                                vertex_text(&v[0]),
                                vertex_text(&v[1]),
                                vertex_text(&v[2])
                            ),
                        )?;
                        shown += 1;
                    } else {
                        hidden += 1;
                    }
                    prim_index += 1;
                }
            }
            TraceChunk::Quads(qs) => {
                for q in qs {
                    if shown < max_items {
                        w(
                            out,
                            format_args!(
                                "  quad {quad_index} ({}, {}) coverage {:04b} prim {}\n",
                                q.x, q.y, q.coverage, q.primitive
                            ),
                        )?;
                        shown += 1;
                    } else {
                        hidden += 1;
                    }
                    quad_index += 1;
                }
            }
        }
    }
    if hidden > 0 {
        w(out, format_args!("... {hidden} more items not shown\n"))?;
    }
    w(
        out,
        format_args!(
            "END: {prim_index} primitives, {quad_index} quads, {} bytes, trace verified\n",
            reader.offset()
        ),
    )?;
    Ok(())
}

fn vertex_text(v: &super::types::Vertex) -> String {
    format!(
        "clip ({}, {}, {}, {}) uv ({}, {})",
        v.clip[0], v.clip[1], v.clip[2], v.clip[3], v.uv[0], v.uv[1]
    )
}
