//! Scene files: camera, objects, materials and textures; the recorder that rasterizes them.
//!
//! A scene is parsed from TOML (`format.rs`, documented in `docs/scene-format.md`), validated into
//! a [`Scene`] of world-space triangles, and recorded ([`record`]) into a trace's header,
//! primitives and fragment quads.

pub mod camera;
pub(crate) mod font;
mod format;
pub mod raster;
mod record;
mod texture_spec;
mod textures;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use glam::{DVec2, DVec3};
use serde::Deserialize;
use texsim_models::texture::{Texture, WrapMode};

pub use camera::Camera;
pub use record::{record, relocate_paths, write_trace, RecordOptions, RecordedScene};
pub use texture_spec::TextureSpec;

use crate::trace::FragmentOrder;
use format::{ObjectSection, SceneFile};

/// Largest image side the recorder accepts.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// A texture declared by the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTexture {
    pub name: String,
    pub spec: TextureSpec,
}

/// A material: a colour texture (index into `Scene::textures`) and its wrap modes.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    pub texture: u32,
    pub wrap_u: WrapMode,
    pub wrap_v: WrapMode,
}

/// A world-space triangle of an object, in submission order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangle {
    pub positions: [DVec3; 3],
    /// Normalised texture coordinates (1.0 = one texture width).
    pub uvs: [DVec2; 3],
    /// Index into `Scene::materials`.
    pub material: u16,
}

/// A parsed and validated scene. The fields are checked at load; code that changes them keeps
/// them valid (e.g. [`Scene::with_resolution`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub background: [u8; 4],
    pub order: FragmentOrder,
    pub camera: Camera,
    pub textures: Vec<NamedTexture>,
    pub materials: Vec<Material>,
    pub triangles: Vec<Triangle>,
    /// Directory that relative texture paths are resolved against (the scene file's).
    pub base_dir: PathBuf,
}

impl Scene {
    /// Parse and validate a scene; `base_dir` resolves texture file paths.
    pub fn from_toml_str(text: &str, base_dir: &Path) -> Result<Scene> {
        let file: SceneFile = toml::from_str(text).map_err(|e| anyhow!("{e}"))?;
        build(file, text, base_dir)
    }

    /// Read, parse and validate a scene file.
    pub fn load(path: &Path) -> Result<Scene> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading scene file {}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Scene::from_toml_str(&text, dir)
            .with_context(|| format!("in scene file {}", path.display()))
    }

    /// Make every texture, in the order of `Scene::textures` (= the trace header's order).
    pub fn load_textures(&self) -> Result<Vec<Texture>> {
        self.textures
            .iter()
            .map(|t| {
                t.spec
                    .load(&self.base_dir)
                    .with_context(|| format!("texture \"{}\"", t.name))
            })
            .collect()
    }

    /// The same scene rendered at another resolution (the camera's fov_y is kept).
    pub fn with_resolution(&self, width: u32, height: u32) -> Result<Scene> {
        check_resolution(width, height)?;
        Ok(Scene {
            width,
            height,
            ..self.clone()
        })
    }
}

/// The built-in scenes, by name (`traces/scenes/<name>.toml`).
const BUILTIN: &[(&str, &str)] = &[
    (
        "checker-plane",
        include_str!("../../traces/scenes/checker-plane.toml"),
    ),
    ("puzzle", include_str!("../../traces/scenes/puzzle.toml")),
    (
        "rotated-plane",
        include_str!("../../traces/scenes/rotated-plane.toml"),
    ),
];

/// The TOML text of a built-in scene.
pub fn builtin_scene(name: &str) -> Option<&'static str> {
    BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| *text)
}

/// Names of the built-in scenes.
pub fn builtin_scene_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

fn check_resolution(width: u32, height: u32) -> Result<()> {
    for (key, v) in [("width", width), ("height", height)] {
        if !(1..=MAX_IMAGE_SIDE).contains(&v) {
            bail!("output.{key} = {v} is invalid (expected 1..={MAX_IMAGE_SIDE})");
        }
    }
    Ok(())
}

fn vec3(key: &str, v: [f64; 3]) -> Result<DVec3> {
    let d = DVec3::from_array(v);
    if !d.is_finite() {
        bail!("{key} = {v:?} is not finite");
    }
    Ok(d)
}

fn vec2(key: &str, v: [f64; 2]) -> Result<DVec2> {
    let d = DVec2::from_array(v);
    if !d.is_finite() {
        bail!("{key} = {v:?} is not finite");
    }
    Ok(d)
}

/// Names must be non-empty and unique; returns name → index.
fn index_names<'a>(
    section: &str,
    names: impl Iterator<Item = &'a str>,
) -> Result<HashMap<&'a str, usize>> {
    let mut map = HashMap::new();
    for (i, name) in names.enumerate() {
        if name.is_empty() {
            bail!("{section}[{i}].name is empty");
        }
        if map.insert(name, i).is_some() {
            bail!("{section}[{i}].name = \"{name}\" is defined twice");
        }
    }
    Ok(map)
}

fn known(map: &HashMap<&str, usize>) -> String {
    let mut names: Vec<&str> = map.keys().copied().collect();
    names.sort_unstable();
    if names.is_empty() {
        "none are defined".into()
    } else {
        format!("known: {}", names.join(", "))
    }
}

/// "line N" of a byte offset into the scene text.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

fn build(file: SceneFile, text: &str, base_dir: &Path) -> Result<Scene> {
    if file.name.is_empty() {
        bail!("name is empty");
    }
    check_resolution(file.output.width, file.output.height)?;
    let c = &file.camera;
    let camera = Camera::new(
        vec3("camera.position", c.position)?,
        vec3("camera.look_at", c.look_at)?,
        vec3("camera.up", c.up)?,
        c.fov_y_deg,
        c.near,
    )?;

    let textures = file
        .textures
        .into_iter()
        .enumerate()
        .map(|(i, table)| {
            let line = line_of(text, table.span().start);
            parse_texture(i, line, table.into_inner())
        })
        .collect::<Result<Vec<_>>>()?;
    let texture_index = index_names("textures", textures.iter().map(|t| t.name.as_str()))?;

    let material_index = index_names(
        "materials",
        file.materials.iter().map(|m| m.get_ref().name.as_str()),
    )?;
    if file.materials.len() > u16::MAX as usize {
        bail!(
            "{} materials are too many (at most {})",
            file.materials.len(),
            u16::MAX
        );
    }
    let materials = file
        .materials
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let line = line_of(text, m.span().start);
            let m = m.get_ref();
            let texture = *texture_index.get(m.texture.as_str()).ok_or_else(|| {
                anyhow!(
                    "materials[{i}] (\"{}\", line {line}): texture = \"{}\" is not defined in \
                     [[textures]] ({})",
                    m.name,
                    m.texture,
                    known(&texture_index)
                )
            })?;
            Ok(Material {
                name: m.name.clone(),
                texture: texture as u32,
                wrap_u: m.wrap_u,
                wrap_v: m.wrap_v,
            })
        })
        .collect::<Result<Vec<_>>>()?;

    let mut triangles = Vec::new();
    for (i, table) in file.objects.into_iter().enumerate() {
        let at = format!("objects[{i}] (line {})", line_of(text, table.span().start));
        let object = ObjectSection::deserialize(toml::Value::Table(table.into_inner()))
            .map_err(|e| anyhow!("{at}: {}", e.message()))?;
        let material = *material_index.get(object.material()).ok_or_else(|| {
            anyhow!(
                "{at}: material = \"{}\" is not defined in [[materials]] ({})",
                object.material(),
                known(&material_index)
            )
        })? as u16;
        object_triangles(&object, material, &mut triangles).map_err(|e| anyhow!("{at}: {e}"))?;
    }

    Ok(Scene {
        name: file.name,
        width: file.output.width,
        height: file.output.height,
        background: file.output.background,
        order: file.output.order,
        camera,
        textures,
        materials,
        triangles,
        base_dir: base_dir.to_path_buf(),
    })
}

/// A `[[textures]]` table: `name` plus the fields of a [`TextureSpec`].
fn parse_texture(i: usize, line: usize, mut table: toml::Table) -> Result<NamedTexture> {
    let name = match table.remove("name") {
        Some(toml::Value::String(s)) => s,
        Some(other) => bail!("textures[{i}] (line {line}): name = {other} is not a string"),
        None => bail!("textures[{i}] (line {line}): missing key `name`"),
    };
    let at = format!("textures[{i}] (\"{name}\", line {line})");
    let spec = TextureSpec::deserialize(toml::Value::Table(table))
        .map_err(|e| anyhow!("{at}: {}", e.message()))?;
    match &spec {
        TextureSpec::File { path } if path.is_empty() => bail!("{at}: path is empty"),
        TextureSpec::Checker { size, squares, .. } if *squares == 0 || size.contains(&0) => {
            bail!("{at}: size and squares must be >= 1")
        }
        TextureSpec::Constant { size, .. } if size.contains(&0) => {
            bail!("{at}: size must be >= 1 on each side")
        }
        _ => {}
    }
    Ok(NamedTexture { name, spec })
}

fn object_triangles(object: &ObjectSection, material: u16, out: &mut Vec<Triangle>) -> Result<()> {
    match object {
        ObjectSection::Plane {
            origin,
            edge_u,
            edge_v,
            uv_scale,
            uv_offset,
            ..
        } => {
            let o = vec3("origin", *origin)?;
            let eu = vec3("edge_u", *edge_u)?;
            let ev = vec3("edge_v", *edge_v)?;
            let scale = vec2("uv_scale", *uv_scale)?;
            let offset = vec2("uv_offset", *uv_offset)?;
            if scale.x <= 0.0 || scale.y <= 0.0 {
                bail!("uv_scale = {uv_scale:?} is invalid (expected > 0 on each axis)");
            }
            if eu.cross(ev).length() <= 1e-12 * eu.length() * ev.length()
                || eu.length() == 0.0
                || ev.length() == 0.0
            {
                bail!(
                    "edge_u = {edge_u:?} and edge_v = {edge_v:?} span no area (zero or parallel)"
                );
            }
            let p = [o, o + eu, o + eu + ev, o + ev];
            let uv = [
                offset,
                offset + DVec2::new(scale.x, 0.0),
                offset + scale,
                offset + DVec2::new(0.0, scale.y),
            ];
            for [a, b, c] in [[0, 1, 2], [0, 2, 3]] {
                out.push(Triangle {
                    positions: [p[a], p[b], p[c]],
                    uvs: [uv[a], uv[b], uv[c]],
                    material,
                });
            }
        }
        ObjectSection::Mesh {
            positions,
            uvs,
            indices,
            ..
        } => {
            if positions.len() != uvs.len() {
                bail!(
                    "positions has {} entries but uvs has {} (expected one uv per position)",
                    positions.len(),
                    uvs.len()
                );
            }
            let p = positions
                .iter()
                .enumerate()
                .map(|(k, v)| vec3(&format!("positions[{k}]"), *v))
                .collect::<Result<Vec<_>>>()?;
            let t = uvs
                .iter()
                .enumerate()
                .map(|(k, v)| vec2(&format!("uvs[{k}]"), *v))
                .collect::<Result<Vec<_>>>()?;
            for (k, tri) in indices.iter().enumerate() {
                if let Some(&bad) = tri.iter().find(|&&i| i as usize >= p.len()) {
                    bail!("indices[{k}] = {tri:?}: index {bad} is out of range (there are {} positions)", p.len());
                }
                let [a, b, c] = tri.map(|i| i as usize);
                out.push(Triangle {
                    positions: [p[a], p[b], p[c]],
                    uvs: [t[a], t[b], t[c]],
                    material,
                });
            }
        }
    }
    Ok(())
}
