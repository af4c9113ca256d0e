//! glTF 2.0 files (`.gltf` with its buffers, or `.glb`): meshes with their materials, and
//! cameras. Read with the `gltf` crate; documented in `docs/scene-format.md` (`kind = "gltf"`
//! objects and `[camera] gltf = …`), the choices in `docs/decisions.md`.
//!
//! Geometry is read in f32 (as stored) and transformed in f64 by the nodes' transforms (a
//! node's matrix, or T·R·S of its translation, rotation and scale) and the object's own
//! `transform`. Images referenced by a relative URI become `file` textures (the image file
//! itself); embedded ones (a buffer view, a `data:` URI, a .glb's binary chunk) become
//! `gltf` textures that name the glTF file and the image's index, so a trace can make them again.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use glam::{DMat3, DMat4, DQuat, DVec2, DVec3, DVec4};
use texsim_models::texture::WrapMode;

use super::camera::Camera;
use super::TextureSpec;

/// A parsed glTF file with its buffers loaded.
pub struct GltfFile {
    pub document: gltf::Document,
    pub buffers: Vec<gltf::buffer::Data>,
}

/// Read a `.gltf` or `.glb` file (at most `file-bytes` bytes) and the buffers it references.
pub fn open(path: &Path) -> Result<GltfFile> {
    let shown = path.display();
    let bytes = read_bytes(path).with_context(|| format!("glTF file {shown}"))?;
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_slice(&bytes).map_err(|e| anyhow!("glTF file {shown}: {e}"))?;
    let cap = crate::limits::budget().file_bytes;
    for b in document.buffers() {
        crate::limits::check(
            format_args!("glTF file {shown}: buffer {}", b.index()),
            b.length() as u64,
            cap,
            "file-bytes",
        )?;
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let buffers = gltf::import_buffers(&document, Some(dir), blob)
        .map_err(|e| anyhow!("glTF file {shown}: loading its buffers: {e}"))?;
    Ok(GltfFile { document, buffers })
}

/// A file's bytes, at most the `file-bytes` budget.
fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    crate::limits::check_regular(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let cap = crate::limits::budget().file_bytes;
    let mut bytes = Vec::new();
    file.take(cap.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > cap {
        bail!(
            "{} is larger than the limit of {cap} bytes (`--limit file-bytes=N` raises it)",
            path.display()
        );
    }
    Ok(bytes)
}

/// How a glTF image is found again: a relative URI (the file beside the glTF file, `uri`
/// percent-decoded) or embedded (a buffer view or a `data:` URI).
#[derive(Clone, Debug, PartialEq)]
pub enum ImageSource {
    File(String),
    Embedded,
}

/// The image `index` of a glTF file: where it is.
pub fn image_source(file: &GltfFile, index: usize) -> Result<ImageSource> {
    let image = file
        .document
        .images()
        .nth(index)
        .with_context(|| format!("the file has no image {index}"))?;
    Ok(match image.source() {
        gltf::image::Source::View { .. } => ImageSource::Embedded,
        gltf::image::Source::Uri { uri, .. } if uri.starts_with("data:") => ImageSource::Embedded,
        gltf::image::Source::Uri { uri, .. } => ImageSource::File(percent_decode(uri)?),
    })
}

/// The encoded bytes (PNG, ...) of image `index` of the glTF file at `path`.
pub fn image_bytes(path: &Path, index: u32) -> Result<Vec<u8>> {
    let file = open(path)?;
    let shown = path.display();
    let image = file
        .document
        .images()
        .nth(index as usize)
        .with_context(|| {
            format!(
                "glTF file {shown} has no image {index} (it has {})",
                file.document.images().len()
            )
        })?;
    match image.source() {
        gltf::image::Source::View { view, .. } => {
            let data = &file.buffers[view.buffer().index()];
            let (start, len) = (view.offset(), view.length());
            data.get(start..start + len)
                .map(<[u8]>::to_vec)
                .with_context(|| {
                    format!("glTF file {shown}: image {index}'s buffer view is outside its buffer")
                })
        }
        gltf::image::Source::Uri { uri, .. } => {
            if let Some(rest) = uri.strip_prefix("data:") {
                let (_, data) = rest.split_once(";base64,").with_context(|| {
                    format!("glTF file {shown}: image {index}'s data URI is not base64")
                })?;
                base64_decode(data)
                    .with_context(|| format!("glTF file {shown}: image {index}'s data URI"))
            } else {
                let dir = path.parent().unwrap_or(Path::new("."));
                read_bytes(&dir.join(percent_decode(uri)?))
                    .with_context(|| format!("glTF file {shown}: image {index}"))
            }
        }
    }
}

/// `%XX` escapes of a URI reference decoded (UTF-8); a path with `..` segments is kept.
fn percent_decode(uri: &str) -> Result<String> {
    if uri.contains("://") {
        bail!("image URI `{uri}` is not a relative file reference");
    }
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            let hex = std::str::from_utf8(&b[i + 1..i + 3]).ok();
            if let Some(v) = hex.and_then(|h| u8::from_str_radix(h, 16).ok()) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8(out).map_err(|_| anyhow!("image URI `{uri}` is not UTF-8 once decoded"))
}

/// Standard base64 (RFC 4648, padding optional, whitespace refused).
fn base64_decode(s: &str) -> Result<Vec<u8>> {
    let value = |c: u8| -> Result<u32> {
        Ok(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => bail!("`{}` is not a base64 character", c as char),
        } as u32)
    };
    let s = s.trim_end_matches('=').as_bytes();
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    for chunk in s.chunks(4) {
        if chunk.len() == 1 {
            bail!("base64 data ends in a lone character");
        }
        let mut acc = 0u32;
        for (k, &c) in chunk.iter().enumerate() {
            acc |= value(c)? << (18 - 6 * k);
        }
        let bytes = acc.to_be_bytes();
        out.extend_from_slice(&bytes[1..chunk.len()]);
    }
    Ok(out)
}

/// A node's local transform in f64: its matrix, or T·R·S.
fn local_matrix(node: &gltf::Node) -> DMat4 {
    match node.transform() {
        gltf::scene::Transform::Matrix { matrix } => {
            DMat4::from_cols_array_2d(&matrix.map(|c| c.map(f64::from)))
        }
        gltf::scene::Transform::Decomposed {
            translation,
            rotation,
            scale,
        } => {
            let [x, y, z, w] = rotation.map(f64::from);
            DMat4::from_scale_rotation_translation(
                DVec3::from_array(scale.map(f64::from)),
                DQuat::from_xyzw(x, y, z, w).normalize(),
                DVec3::from_array(translation.map(f64::from)),
            )
        }
    }
}

/// The scene to read: `scene` if given, else the file's default scene, else scene 0.
fn pick_scene<'a>(doc: &'a gltf::Document, scene: Option<u32>) -> Result<gltf::Scene<'a>> {
    let count = doc.scenes().len();
    match scene {
        Some(i) => doc
            .scenes()
            .nth(i as usize)
            .with_context(|| format!("scene = {i}: the file has {count} scene(s)")),
        None => doc
            .default_scene()
            .or_else(|| doc.scenes().next())
            .context("the file has no scene"),
    }
}

/// Every node under the scene's roots with its world matrix, depth first in file order. A node
/// met twice (a cycle) is an error.
fn walk<'a>(scene: &gltf::Scene<'a>, root: DMat4) -> Result<Vec<(gltf::Node<'a>, DMat4)>> {
    let mut out = Vec::new();
    let mut stack: Vec<(gltf::Node, DMat4, usize)> = scene.nodes().map(|n| (n, root, 0)).collect();
    stack.reverse();
    let mut seen = Vec::new();
    while let Some((node, parent, depth)) = stack.pop() {
        // glTF nodes have at most one parent: a node met twice is a cycle or a shared child,
        // refused before it can multiply the work.
        if seen.len() <= node.index() {
            seen.resize(node.index() + 1, false);
        }
        if std::mem::replace(&mut seen[node.index()], true) {
            bail!(
                "node {} is reached twice (glTF nodes have one parent; a cycle?)",
                node.index()
            );
        }
        if depth > 1024 {
            bail!(
                "node {}: the node hierarchy is deeper than 1024",
                node.index()
            );
        }
        let world = parent * local_matrix(&node);
        let children: Vec<_> = node.children().collect();
        for c in children.into_iter().rev() {
            stack.push((c, world, depth + 1));
        }
        out.push((node, world));
    }
    Ok(out)
}

/// The camera of a glTF file: camera `index` (default: the first camera node met walking the
/// default scene). Perspective only; yfov and znear are used, zfar is dropped (texsim's far plane
/// is at infinity) and the aspect ratio is the image's (as glTF says for a camera without
/// `aspectRatio`; a file's `aspectRatio` is not applied).
pub fn camera(path: &Path, index: Option<u32>) -> Result<Camera> {
    let file = open(path)?;
    let shown = path.display();
    let scene = pick_scene(&file.document, None).with_context(|| format!("glTF file {shown}"))?;
    let nodes = walk(&scene, DMat4::IDENTITY)?;
    let found = nodes.iter().find(|(n, _)| {
        n.camera()
            .is_some_and(|c| index.is_none_or(|i| c.index() == i as usize))
    });
    let Some((node, world)) = found else {
        let what = match index {
            Some(i) => format!("node with camera {i}"),
            None => "node with a camera".into(),
        };
        bail!(
            "glTF file {shown}: its scene has no {what} (the file has {} camera(s))",
            file.document.cameras().len()
        );
    };
    let cam = node.camera().unwrap();
    let at = format!(
        "glTF file {shown}: camera {} (node {})",
        cam.index(),
        node.index()
    );
    let p = match cam.projection() {
        gltf::camera::Projection::Perspective(p) => p,
        gltf::camera::Projection::Orthographic(_) => {
            bail!("{at} is orthographic: texsim takes perspective cameras only")
        }
    };
    let position = world.transform_point3(DVec3::ZERO);
    let forward = world.transform_vector3(-DVec3::Z);
    let up = world.transform_vector3(DVec3::Y);
    let fov = (p.yfov() as f64).to_degrees();
    Camera::new(position, position + forward, up, fov, p.znear() as f64).with_context(|| at)
}

/// What the scene file says about a glTF object (`kind = "gltf"`).
pub struct ObjectRequest<'a> {
    pub path: &'a Path,
    pub transform: DMat4,
    pub scene: Option<u32>,
    pub node: Option<u32>,
}

/// One triangle of a glTF mesh in world space.
#[derive(Clone, Debug)]
pub struct GltfTriangle {
    pub positions: [DVec3; 3],
    pub normals: Option<[DVec3; 3]>,
    /// xyz the tangent (world space), w the bitangent's sign (bitangent = (n × t)·w).
    pub tangents: Option<[DVec4; 3]>,
    pub uvs: [DVec2; 3],
    /// Index into `GltfMeshes::materials`.
    pub material: usize,
}

/// A texture slot of a glTF material.
#[derive(Clone, Debug, PartialEq)]
pub struct GltfTexture {
    /// Index into the file's images.
    pub image: usize,
    pub source: ImageSource,
    pub wrap_u: WrapMode,
    pub wrap_v: WrapMode,
}

/// A glTF material as texsim uses it.
#[derive(Clone, Debug, PartialEq)]
pub struct GltfMaterial {
    /// `material{k}` for the file's material k, `default` for glTF's default material.
    pub label: String,
    pub base_color: Option<GltfTexture>,
    pub base_color_factor: [f32; 4],
    /// The normal texture and its `scale`.
    pub normal: Option<(GltfTexture, f32)>,
}

/// The triangles and materials of a glTF object.
pub struct GltfMeshes {
    pub triangles: Vec<GltfTriangle>,
    pub materials: Vec<GltfMaterial>,
}

fn wrap(mode: gltf::texture::WrappingMode) -> WrapMode {
    match mode {
        gltf::texture::WrappingMode::Repeat => WrapMode::Repeat,
        gltf::texture::WrappingMode::ClampToEdge => WrapMode::Clamp,
        gltf::texture::WrappingMode::MirroredRepeat => WrapMode::Mirror,
    }
}

fn texture_slot(file: &GltfFile, t: gltf::texture::Texture, at: &str) -> Result<GltfTexture> {
    let image = t.source().index();
    let sampler = t.sampler();
    Ok(GltfTexture {
        image,
        source: image_source(file, image).with_context(|| format!("{at}: image {image}"))?,
        wrap_u: wrap(sampler.wrap_s()),
        wrap_v: wrap(sampler.wrap_t()),
    })
}

fn material_of(file: &GltfFile, m: &gltf::Material) -> Result<GltfMaterial> {
    let label = match m.index() {
        Some(k) => format!("material{k}"),
        None => "default".into(),
    };
    let at = format!(
        "material {}",
        m.index().map_or("(default)".into(), |k| k.to_string())
    );
    let pbr = m.pbr_metallic_roughness();
    let base_color = match pbr.base_color_texture() {
        Some(info) => {
            if info.tex_coord() != 0 {
                bail!("{at}: its base colour texture reads TEXCOORD_{} (texsim reads TEXCOORD_0 only)", info.tex_coord());
            }
            Some(texture_slot(file, info.texture(), &at)?)
        }
        None => None,
    };
    let normal = match m.normal_texture() {
        Some(n) => {
            if n.tex_coord() != 0 {
                bail!(
                    "{at}: its normal texture reads TEXCOORD_{} (texsim reads TEXCOORD_0 only)",
                    n.tex_coord()
                );
            }
            if !n.scale().is_finite() {
                bail!(
                    "{at}: its normal texture's scale {} is not finite",
                    n.scale()
                );
            }
            Some((texture_slot(file, n.texture(), &at)?, n.scale()))
        }
        None => None,
    };
    let base_color_factor = pbr.base_color_factor();
    if base_color_factor.iter().any(|c| !c.is_finite()) {
        bail!("{at}: baseColorFactor {base_color_factor:?} is not finite");
    }
    Ok(GltfMaterial {
        label,
        base_color,
        base_color_factor,
        normal,
    })
}

/// The triangles under the chosen scene (or node) with every transform applied, and the
/// materials they use (each once, in order of first use).
pub fn meshes(file: &GltfFile, req: &ObjectRequest) -> Result<GltfMeshes> {
    let doc = &file.document;
    let scene = pick_scene(doc, req.scene)?;
    let mut nodes = walk(&scene, req.transform)?;
    if let Some(k) = req.node {
        let Some(pos) = nodes.iter().position(|(n, _)| n.index() == k as usize) else {
            bail!(
                "node = {k} is not in scene {} (the file has {} node(s))",
                scene.index(),
                doc.nodes().len()
            );
        };
        // The chosen node's subtree: the nodes after it that descend from it.
        let root = nodes[pos].0.clone();
        let mut inside = vec![root.index()];
        let mut keep = vec![nodes[pos].clone()];
        for (n, m) in nodes.drain(..).skip(pos + 1) {
            let parent_inside = doc.nodes().any(|p| {
                inside.contains(&p.index()) && p.children().any(|c| c.index() == n.index())
            });
            if !parent_inside {
                continue;
            }
            inside.push(n.index());
            keep.push((n, m));
        }
        nodes = keep;
    }
    let mut materials: Vec<(Option<usize>, GltfMaterial)> = Vec::new();
    let mut triangles = Vec::new();
    for (node, world) in &nodes {
        let Some(mesh) = node.mesh() else { continue };
        let det = DMat3::from_mat4(*world).determinant();
        if !(det.is_finite() && det != 0.0) {
            bail!(
                "node {}: its transform is singular (determinant {det})",
                node.index()
            );
        }
        let normal_matrix = DMat3::from_mat4(*world).inverse().transpose();
        let linear = DMat3::from_mat4(*world);
        for prim in mesh.primitives() {
            let at = format!(
                "mesh {}{} primitive {}",
                mesh.index(),
                mesh.name().map_or(String::new(), |n| format!(" (\"{n}\")")),
                prim.index()
            );
            if prim.mode() != gltf::mesh::Mode::Triangles {
                bail!(
                    "{at}: mode {:?} is not supported (texsim reads TRIANGLES primitives only)",
                    prim.mode()
                );
            }
            let reader = prim.reader(|b| file.buffers.get(b.index()).map(|d| &d.0[..]));
            let positions: Vec<[f32; 3]> = reader
                .read_positions()
                .with_context(|| format!("{at}: no POSITION attribute"))?
                .collect();
            let n = positions.len();
            let normals: Option<Vec<[f32; 3]>> = reader.read_normals().map(|r| r.collect());
            let tangents: Option<Vec<[f32; 4]>> = reader.read_tangents().map(|r| r.collect());
            let uvs: Option<Vec<[f32; 2]>> =
                reader.read_tex_coords(0).map(|r| r.into_f32().collect());
            for (name, len) in [
                ("NORMAL", normals.as_ref().map(Vec::len)),
                ("TANGENT", tangents.as_ref().map(Vec::len)),
                ("TEXCOORD_0", uvs.as_ref().map(Vec::len)),
            ] {
                if let Some(len) = len.filter(|&l| l != n) {
                    bail!("{at}: {name} has {len} entries but POSITION has {n}");
                }
            }
            let m = prim.material();
            let slot = match materials.iter().position(|(k, _)| *k == m.index()) {
                Some(s) => s,
                None => {
                    materials.push((
                        m.index(),
                        material_of(file, &m).with_context(|| at.clone())?,
                    ));
                    materials.len() - 1
                }
            };
            let textured = {
                let gm = &materials[slot].1;
                gm.base_color.is_some() || gm.normal.is_some()
            };
            if textured && uvs.is_none() {
                bail!("{at}: its material has textures but the primitive has no TEXCOORD_0");
            }
            let indices: Vec<u32> = match reader.read_indices() {
                Some(r) => r.into_u32().collect(),
                None => (0..n as u32).collect(),
            };
            if !indices.len().is_multiple_of(3) {
                bail!(
                    "{at}: {} indices is not a whole number of triangles",
                    indices.len()
                );
            }
            crate::limits::check(
                format_args!("{at}: the glTF object's triangle count"),
                (triangles.len() + indices.len() / 3) as u64,
                crate::limits::budget().triangles,
                "triangles",
            )?;
            for (t, tri) in indices.chunks_exact(3).enumerate() {
                if let Some(&bad) = tri.iter().find(|&&i| i as usize >= n) {
                    bail!("{at}: triangle {t}: index {bad} is out of range ({n} vertices)");
                }
                let idx = [tri[0] as usize, tri[1] as usize, tri[2] as usize];
                let f = |v: [f32; 3]| DVec3::from_array(v.map(f64::from));
                let positions = idx.map(|i| world.transform_point3(f(positions[i])));
                let normals = normals
                    .as_ref()
                    .map(|ns| idx.map(|i| (normal_matrix * f(ns[i])).normalize_or_zero()));
                let tangents = tangents.as_ref().map(|ts| {
                    idx.map(|i| {
                        let [x, y, z, w] = ts[i].map(f64::from);
                        let t = (linear * DVec3::new(x, y, z)).normalize_or_zero();
                        // A mirroring transform flips the frame's handedness.
                        t.extend(if det < 0.0 { -w } else { w })
                    })
                });
                let uvs = idx.map(|i| {
                    uvs.as_ref()
                        .map_or(DVec2::ZERO, |u| DVec2::from_array(u[i].map(f64::from)))
                });
                let all_finite = positions.iter().all(|p| p.is_finite())
                    && uvs.iter().all(|u| u.is_finite())
                    && normals.is_none_or(|ns| ns.iter().all(|v| v.is_finite()))
                    && tangents.is_none_or(|ts| ts.iter().all(|v| v.is_finite()));
                if !all_finite {
                    bail!("{at}: triangle {t} has a value that is not finite");
                }
                triangles.push(GltfTriangle {
                    positions,
                    normals,
                    tangents,
                    uvs,
                    material: slot,
                });
            }
        }
    }
    Ok(GltfMeshes {
        triangles,
        materials: materials.into_iter().map(|(_, m)| m).collect(),
    })
}

/// The texture spec of a glTF image: the image's file (relative to `scene_dir`, the directory
/// the scene's paths are relative to) or the glTF file and the image's index.
pub fn image_spec(gltf_path_in_scene: &str, tex: &GltfTexture) -> TextureSpec {
    match &tex.source {
        ImageSource::File(uri) => {
            let dir = Path::new(gltf_path_in_scene)
                .parent()
                .unwrap_or(Path::new(""));
            let joined = dir.join(uri);
            TextureSpec::File {
                path: joined.to_string_lossy().replace('\\', "/"),
            }
        }
        ImageSource::Embedded => TextureSpec::Gltf {
            path: gltf_path_in_scene.to_string(),
            image: tex.image as u32,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_round_trip() {
        assert_eq!(base64_decode("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(base64_decode("aGVsbG8").unwrap(), b"hello");
        assert_eq!(base64_decode("AAEC").unwrap(), [0, 1, 2]);
        assert!(base64_decode("a").is_err());
        assert!(base64_decode("a b=").is_err());
    }

    #[test]
    fn uri_decoding() {
        assert_eq!(percent_decode("a%20b.png").unwrap(), "a b.png");
        assert_eq!(percent_decode("x%2").unwrap(), "x%2");
        assert!(percent_decode("http://example/x.png").is_err());
    }
}
