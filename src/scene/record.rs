//! The recorder: scene → trace header, clipped primitives and fragment quads.
//!
//! 1. Every object triangle is transformed to clip space, clipped (near plane, guard band) and
//!    fan-triangulated; the vertices are rounded to the f32 the trace stores, and coverage is
//!    computed from those rounded values, so replay sees exactly the recorded triangles.
//! 2. Triangles of zero screen area or covering no pixel centre are dropped; the rest are the
//!    primitives, numbered in submission order.
//! 3. Visibility: each pixel goes to the nearest primitive covering its centre (largest 1/w, ties
//!    to the earlier primitive).
//! 4. For each primitive in order, the 2×2 quads holding at least one pixel it won are emitted
//!    in the fragment order.

use std::io::Write;
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};
use glam::{DVec2, DVec4};
use texsim_models::texture::Texture;

use super::camera::clip_to_screen;
use super::raster::{clip_triangle, order_key, to_f32_clip, ClipVertex, ScreenTriangle};
use super::{Scene, TextureSpec};
use crate::trace::{
    BumpMapRef, Effects, EnvRef, FragmentOrder, MaterialRef, Primitive, Quad, TextureRef,
    TraceHeader, TraceWriter, Vertex,
};
use texsim_models::stages::frame::VertexGeom;

/// What a trace holds, in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedScene {
    pub header: TraceHeader,
    pub primitives: Vec<Primitive>,
    pub quads: Vec<Quad>,
}

/// How to record.
#[derive(Clone, Debug, Default)]
pub struct RecordOptions {
    /// Overrides the scene's `output.order`.
    pub order: Option<FragmentOrder>,
    /// The directory the trace will be written to: texture file paths in the header are made
    /// relative to it. `None` keeps them relative to the scene's directory (the same thing when
    /// the trace is written next to the scene).
    pub trace_dir: Option<PathBuf>,
}

/// Record a scene. `textures` are `scene.load_textures()`, in the scene's texture order.
pub fn record(scene: &Scene, textures: &[Texture], opts: &RecordOptions) -> Result<RecordedScene> {
    if textures.len() != scene.textures.len() {
        bail!(
            "record: {} textures given for the {} the scene declares",
            textures.len(),
            scene.textures.len()
        );
    }
    let order = opts.order.unwrap_or(scene.order);
    let (w, h) = (scene.width, scene.height);

    let candidates = clipped_primitives(scene)?;
    let (owner, covered) = resolve_visibility(&candidates, w, h);

    // Keep the primitives that cover a pixel centre, renumbered in submission order.
    let mut new_index = vec![u32::MAX; candidates.len()];
    let mut primitives = Vec::new();
    for (i, (prim, _)) in candidates.iter().enumerate() {
        if covered[i] {
            new_index[i] = primitives.len() as u32;
            primitives.push(*prim);
        }
    }
    let quads = emit_quads(&owner, &new_index, w, h, order);

    // Bump maps are made again at replay; refuse one that cannot be made now.
    scene.load_bump_fields(textures)?;
    let shading = scene.materials.iter().any(|m| m.shading.is_some());
    let environment = match &scene.environment {
        Some(spec) => {
            let (ew, eh, rgb) = spec.load(&scene.base_dir).context("environment")?;
            Some(EnvRef {
                source: spec.clone(),
                width: ew,
                height: eh,
                content_hash: super::env_hash(ew, eh, &rgb),
                layout: scene.env_layout,
            })
        }
        None => None,
    };
    let mut header = TraceHeader {
        scene_name: scene.name.clone(),
        width: w,
        height: h,
        order,
        effects: Effects {
            color_texture: !scene.materials.is_empty(),
            bump: scene
                .materials
                .iter()
                .any(|m| m.shading.is_some_and(|s| s.bump.is_some())),
            roughness: scene
                .materials
                .iter()
                .any(|m| m.shading.is_some_and(|s| s.bump.is_some())),
            environment: shading && environment.is_some(),
            shading,
        },
        background: scene.background,
        textures: scene
            .textures
            .iter()
            .zip(textures)
            .map(|(t, tex)| TextureRef {
                name: t.name.clone(),
                source: t.spec.clone(),
                width: tex.width(),
                height: tex.height(),
                // The texture's own: a DDS file says how its texels are stored.
                format: tex.format,
                color_space: tex.color_space(),
                content_hash: tex.content_hash(),
                flip_v: t.flip_v,
            })
            .collect(),
        materials: scene
            .materials
            .iter()
            .map(|m| MaterialRef {
                name: m.name.clone(),
                texture: m.texture,
                wrap_u: m.wrap_u,
                wrap_v: m.wrap_v,
                shading: m.shading,
            })
            .collect(),
        bump_maps: scene
            .bump_maps
            .iter()
            .map(|b| BumpMapRef {
                name: b.name.clone(),
                texture: b.texture,
                kind: b.kind,
                strength: b.strength,
            })
            .collect(),
        environment,
        primitive_count: primitives.len() as u64,
        quad_count: quads.len() as u64,
    };
    if let Some(dir) = &opts.trace_dir {
        relocate_paths(&mut header, &scene.base_dir, dir)?;
    }
    Ok(RecordedScene {
        header,
        primitives,
        quads,
    })
}

/// Write a recorded scene as a trace file: the header, all primitives, then all quads.
pub fn write_trace(rec: &RecordedScene, out: impl Write) -> Result<()> {
    let mut writer = TraceWriter::new(out, &rec.header)?;
    for p in &rec.primitives {
        writer.primitive(p)?;
    }
    for q in &rec.quads {
        writer.quad(q)?;
    }
    writer.finish()?;
    Ok(())
}

/// Every clipped, fan-triangulated triangle with non-zero screen area, in submission order, as
/// the trace stores it and as the rasterizer sees it.
fn clipped_primitives(scene: &Scene) -> Result<Vec<(Primitive, ScreenTriangle)>> {
    let (w, h) = (scene.width, scene.height);
    let vp = scene.camera.view_projection(w, h);
    let near = scene.camera.near;
    let mut out = Vec::new();
    for (index, tri) in scene.triangles.iter().enumerate() {
        let eye = scene.camera.position;
        let verts: [ClipVertex; 3] = std::array::from_fn(|k| ClipVertex {
            clip: vp * tri.positions[k].extend(1.0),
            uv: tri.uvs[k],
            geom: [
                tri.normals[k],
                tri.tangents[k][0],
                tri.tangents[k][1],
                eye - tri.positions[k],
            ],
        });
        let poly = clip_triangle(verts, near);
        let shaded = scene.materials[tri.material as usize].shading.is_some();
        let stored: Vec<Vertex> = poly
            .iter()
            .map(|v| {
                let (clip, uv) = to_f32_clip(v, near);
                let g = |k: usize| v.geom[k].to_array().map(|c| c as f32);
                let geom = if shaded {
                    VertexGeom {
                        normal: g(0),
                        tangent_u: g(1),
                        tangent_v: g(2),
                        to_eye: g(3),
                    }
                } else {
                    VertexGeom::default()
                };
                Vertex { clip, uv, geom }
            })
            .collect();
        let finite = |v: &Vertex| {
            let g = &v.geom;
            v.clip
                .iter()
                .chain(&v.uv)
                .chain(&g.normal)
                .chain(&g.tangent_u)
                .chain(&g.tangent_v)
                .chain(&g.to_eye)
                .all(|c| c.is_finite())
        };
        if !stored.iter().all(finite) {
            bail!(
                "{}: triangle {index} of the scene: its clip coordinates, uv or shading geometry overflow the trace's f32",
                scene.object_of(index)
            );
        }
        for k in 1..stored.len().saturating_sub(1) {
            let vertices = [stored[0], stored[k], stored[k + 1]];
            let screen = vertices.map(|v| {
                let c = DVec4::from_array(v.clip.map(f64::from));
                let (x, y) = clip_to_screen(c, w, h);
                DVec2::new(x, y)
            });
            let q = vertices.map(|v| 1.0 / v.clip[3] as f64);
            if let Some(st) = ScreenTriangle::new(screen, q) {
                let prim = Primitive {
                    material: tri.material,
                    vertices,
                };
                out.push((prim, st));
            }
        }
    }
    Ok(out)
}

/// Per pixel the index of the nearest candidate covering its centre (`u32::MAX`: none), and per
/// candidate whether it covers any pixel centre.
fn resolve_visibility(
    candidates: &[(Primitive, ScreenTriangle)],
    w: u32,
    h: u32,
) -> (Vec<u32>, Vec<bool>) {
    let n = w as usize * h as usize;
    let mut owner = vec![u32::MAX; n];
    let mut best_q = vec![f64::NEG_INFINITY; n];
    let mut covered = vec![false; candidates.len()];
    for (i, (_, st)) in candidates.iter().enumerate() {
        st.for_each_covered(w, h, |x, y, q| {
            covered[i] = true;
            let p = (y * w + x) as usize;
            // Larger 1/w is nearer; strictly nearer replaces, so ties stay with the earlier one.
            if q > best_q[p] {
                best_q[p] = q;
                owner[p] = i as u32;
            }
        });
    }
    (owner, covered)
}

/// The quads of each primitive, primitives in order, quads in `order` within a primitive.
fn emit_quads(owner: &[u32], new_index: &[u32], w: u32, h: u32, order: FragmentOrder) -> Vec<Quad> {
    let quads_x = w.div_ceil(2);
    let quads_y = h.div_ceil(2);
    let mut keyed: Vec<(u32, u64, Quad)> = Vec::new();
    for qy in 0..quads_y {
        for qx in 0..quads_x {
            // Up to four primitives share a quad; each gets the bits of the pixels it won.
            let mut here: [(u32, u8); 4] = [(u32::MAX, 0); 4];
            let mut count = 0;
            for bit in 0..4u32 {
                let (x, y) = (2 * qx + (bit & 1), 2 * qy + (bit >> 1));
                if x >= w || y >= h {
                    continue;
                }
                let o = owner[(y * w + x) as usize];
                if o == u32::MAX {
                    continue;
                }
                let prim = new_index[o as usize];
                match here[..count].iter_mut().find(|(p, _)| *p == prim) {
                    Some(entry) => entry.1 |= 1 << bit,
                    None => {
                        here[count] = (prim, 1 << bit);
                        count += 1;
                    }
                }
            }
            let key = order_key(order, qx, qy, quads_x);
            for &(primitive, coverage) in &here[..count] {
                let quad = Quad {
                    x: (2 * qx) as u16,
                    y: (2 * qy) as u16,
                    coverage,
                    primitive,
                };
                keyed.push((primitive, key, quad));
            }
        }
    }
    keyed.sort_unstable_by_key(|&(p, k, _)| (p, k));
    keyed.into_iter().map(|(_, _, q)| q).collect()
}

/// Rewrite the header's texture file paths, relative to `scene_dir`, to be relative to
/// `trace_dir` (the directory the trace file will be written to). Generators are unchanged.
pub fn relocate_paths(header: &mut TraceHeader, scene_dir: &Path, trace_dir: &Path) -> Result<()> {
    let trace_abs = absolute(trace_dir)?;
    for t in &mut header.textures {
        if let TextureSpec::File { path } | TextureSpec::Gltf { path, .. } = &mut t.source {
            let file = absolute(&scene_dir.join(&*path))
                .with_context(|| format!("texture \"{}\": resolving {path}", t.name))?;
            *path = relative_path(&file, &trace_abs);
        }
    }
    if let Some(e) = &mut header.environment {
        if let super::EnvSpec::File { path } = &mut e.source {
            let file = absolute(&scene_dir.join(&*path))
                .with_context(|| format!("environment: resolving {path}"))?;
            *path = relative_path(&file, &trace_abs);
        }
    }
    Ok(())
}

/// An absolute, normalised path: the canonical form of its longest existing ancestor (symlinks
/// resolved) followed by the lexically normalised rest.
fn absolute(p: &Path) -> Result<PathBuf> {
    if let Ok(c) = p.canonicalize() {
        return Ok(c);
    }
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    };
    let mut lexical = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                lexical.pop();
            }
            other => lexical.push(other),
        }
    }
    let mut rest = Vec::new();
    let mut head = lexical.as_path();
    loop {
        if let Ok(c) = head.canonicalize() {
            return Ok(rest
                .iter()
                .rev()
                .fold(c, |acc: PathBuf, part| acc.join(part)));
        }
        match (head.parent(), head.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                head = parent;
            }
            _ => return Ok(lexical),
        }
    }
}

/// `file` relative to directory `dir` (both absolute), with `/` separators; absolute if they
/// share no root.
fn relative_path(file: &Path, dir: &Path) -> String {
    let f: Vec<Component> = file.components().collect();
    let d: Vec<Component> = dir.components().collect();
    let common = f.iter().zip(&d).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return file.to_string_lossy().into_owned();
    }
    let mut parts: Vec<String> = vec!["..".into(); d.len() - common];
    parts.extend(
        f[common..]
            .iter()
            .map(|c| c.as_os_str().to_string_lossy().into_owned()),
    );
    parts.join("/")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths() {
        let rel = |f: &str, d: &str| relative_path(Path::new(f), Path::new(d));
        assert_eq!(rel("/a/b/tex.png", "/a/b"), "tex.png");
        assert_eq!(rel("/a/b/tex.png", "/a/c/d"), "../../b/tex.png");
        assert_eq!(rel("/a/tex.png", "/a/b"), "../tex.png");
    }
}
