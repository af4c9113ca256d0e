//! Scene files: camera, objects, materials and textures; the recorder that rasterizes them.
//!
//! A scene is parsed from TOML (`format.rs`, documented in `docs/scene-format.md`), validated into
//! a [`Scene`] of world-space triangles, and recorded ([`record`]) into a trace's header,
//! primitives and fragment quads.

mod assets;
pub mod camera;
mod container;
pub(crate) mod font;
mod format;
pub mod gltf;
pub mod raster;
mod record;
mod texture_spec;
mod textures;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use glam::{DMat4, DVec2, DVec3};
use serde::Deserialize;
use texsim_models::formats::{ColorSpace, TexelFormat};
use texsim_models::texture::{Texture, WrapMode};

pub use camera::Camera;
pub use record::{record, relocate_paths, write_trace, RecordOptions, RecordedScene};
pub use texsim_models::stages::cube::EnvLayout;
pub use texture_spec::{EnvSpec, TextureSpec};
pub use textures::env_hash;

use crate::trace::FragmentOrder;
use crate::trace::{BumpKind, ShadingRef};
use format::{ObjectSection, SceneFile};
use texsim_models::stages::radiance::Lighting;

/// Largest image side the recorder accepts.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// A texture declared by the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTexture {
    pub name: String,
    pub spec: TextureSpec,
    /// How its texels are stored (`format`) and what their codes mean (`color_space`).
    pub format: TexelFormat,
    pub color_space: ColorSpace,
    /// Flip the source's rows (`flip_v = true`): its last row becomes v = 0.
    pub flip_v: bool,
}

/// A material: a colour texture (index into `Scene::textures`) and its wrap modes, and for a
/// shaded material its bump map and lighting.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    pub texture: u32,
    pub wrap_u: WrapMode,
    pub wrap_v: WrapMode,
    pub shading: Option<ShadingRef>,
}

/// A bump map declared by the scene: made from texture `texture` (index into
/// `Scene::textures`).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneBump {
    pub name: String,
    pub texture: u32,
    pub kind: BumpKind,
    pub strength: f32,
}

/// A world-space triangle of an object, in submission order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangle {
    pub positions: [DVec3; 3],
    /// Normalised texture coordinates (1.0 = one texture width).
    pub uvs: [DVec2; 3],
    /// Index into `Scene::materials`.
    pub material: u16,
    /// Vertex normals (unit; facing the camera for planes and meshes without normals).
    pub normals: [DVec3; 3],
    /// The natural bump axes (t_u, t_v) at each vertex: (p_v × n̂, n̂ × p_u)/|p_u × p_v|, zero
    /// where the parameterisation degenerates (a sphere's poles).
    pub tangents: [[DVec3; 2]; 3],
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
    pub bump_maps: Vec<SceneBump>,
    pub environment: Option<EnvSpec>,
    /// How the environment is laid out (`[environment] layout`: `lat-long`, or `cube`
    /// resampled from the source).
    pub env_layout: EnvLayout,
    /// Directory that relative texture paths are resolved against (the scene file's).
    pub base_dir: PathBuf,
    /// Where each object's triangles start in `triangles`, with the object's label for
    /// messages (`objects[2] (line 40)`), in order.
    pub object_starts: Vec<(usize, String)>,
}

impl Scene {
    /// Parse and validate a scene; `base_dir` resolves texture file paths.
    pub fn from_toml_str(text: &str, base_dir: &Path) -> Result<Scene> {
        let file: SceneFile = toml::from_str(text).map_err(|e| anyhow!("{e}"))?;
        build(file, text, base_dir)
    }

    /// Read, parse and validate a scene file.
    pub fn load(path: &Path) -> Result<Scene> {
        let text = crate::limits::read_text(path, "scene file")?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Scene::from_toml_str(&text, dir)
            .with_context(|| format!("in scene file {}", path.display()))
    }

    /// A built-in scene: its file textures become the embedded files they name, so that nothing
    /// depends on the checkout texsim was built in.
    pub fn builtin(name: &str, text: &str) -> Result<Scene> {
        let mut scene = Scene::from_toml_str(text, Path::new("."))?;
        let embed = |path: &str| {
            assets::asset_for_scene_path(path)
                .map(str::to_string)
                .with_context(|| format!("built-in scene `{name}`: `{path}` is not embedded"))
        };
        for t in &mut scene.textures {
            if let TextureSpec::File { path } = &t.spec {
                t.spec = TextureSpec::Builtin { name: embed(path)? };
            }
        }
        if let Some(EnvSpec::File { path }) = &scene.environment {
            scene.environment = Some(EnvSpec::Builtin { name: embed(path)? });
        }
        Ok(scene)
    }

    /// The triangles, map memory and pixels of the scene against the budget, before
    /// anything is made (file textures are measured by their headers).
    pub fn check_budget(&self) -> Result<()> {
        crate::limits::check_pixels("output", self.width, self.height)?;
        use crate::limits::MapKind;
        let mut tally = crate::limits::MapTally::default();
        let mut sizes = Vec::with_capacity(self.textures.len());
        for t in &self.textures {
            let what = format!("texture \"{}\"", t.name);
            let [w, h] = t
                .spec
                .probe_size(&self.base_dir)
                .with_context(|| what.clone())?;
            tally.add(&what, MapKind::Texture, w, h)?;
            sizes.push([w, h]);
        }
        for b in &self.bump_maps {
            let [w, h] = sizes[b.texture as usize];
            tally.add(format_args!("bump map \"{}\"", b.name), MapKind::Bump, w, h)?;
        }
        if let Some(e) = &self.environment {
            let [w, h] = e.probe_size(&self.base_dir).context("environment")?;
            tally.add(e.label(&self.base_dir), MapKind::Environment, w, h)?;
        }
        Ok(())
    }

    /// The label of the object that made triangle `index`.
    pub fn object_of(&self, index: usize) -> &str {
        self.object_starts
            .iter()
            .rev()
            .find(|(start, _)| *start <= index)
            .map_or("an object", |(_, label)| label.as_str())
    }

    /// Make every texture, in the order of `Scene::textures` (= the trace header's order),
    /// after checking the scene against the budget.
    pub fn load_textures(&self) -> Result<Vec<Texture>> {
        self.check_budget()?;
        self.textures
            .iter()
            .map(|t| {
                load_texture(&t.spec, &self.base_dir, t.format, t.color_space, t.flip_v)
                    .with_context(|| format!("texture \"{}\"", t.name))
            })
            .collect()
    }

    /// Make every bump map's level 0 from its texture (`textures` = `load_textures()`).
    pub fn load_bump_fields(
        &self,
        textures: &[Texture],
    ) -> Result<Vec<texsim_pipeline::BumpField>> {
        self.bump_maps
            .iter()
            .map(|b| {
                bump_field(&textures[b.texture as usize], b.kind, b.strength)
                    .with_context(|| format!("bump map \"{}\"", b.name))
            })
            .collect()
    }

    /// Make the environment map, if the scene has one.
    pub fn load_environment(&self) -> Result<Option<texsim_pipeline::EnvSource>> {
        self.environment
            .as_ref()
            .map(|e| {
                let (width, height, rgb) = e.load(&self.base_dir).context("environment")?;
                Ok(texsim_pipeline::EnvSource {
                    width,
                    height,
                    rgb,
                    layout: self.env_layout,
                })
            })
            .transpose()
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

/// Make a texture as [`TextureSpec::load_stored`] does; with `flip_v` the source's rows are
/// flipped first (its last row becomes row 0, v = 0), a 16-bit first channel with them. The
/// source is read as RGBA8 codes, flipped, then stored in `format` and `space`.
pub fn load_texture(
    spec: &TextureSpec,
    base_dir: &Path,
    format: TexelFormat,
    space: ColorSpace,
    flip_v: bool,
) -> Result<Texture> {
    if !flip_v {
        return spec.load_stored(base_dir, format, space);
    }
    // The flip goes through the RGBA8 source: a container's stored blocks and a 16-bit or
    // float source's extra bits would not survive it, so those are refused, not degraded.
    let container =
        matches!(spec, TextureSpec::File { path } if container::is_container(&base_dir.join(path)));
    if container || format.wide().is_some() {
        bail!(
            "flip_v is not available for {} (flip the file's rows instead)",
            if container {
                "a DDS or KTX2 file"
            } else {
                "a 16-bit or float format"
            }
        );
    }
    let raw = spec.load_stored(base_dir, TexelFormat::Rgba8, ColorSpace::Linear)?;
    let l = &raw.levels[0];
    let w = l.width as usize;
    let texels = l.texels.chunks_exact(w).rev().flatten().copied().collect();
    let mut tex = Texture::stored(l.width, l.height, texels, format, space)?;
    tex.source16 = raw
        .source16
        .as_ref()
        .map(|s| s.chunks_exact(w).rev().flatten().copied().collect());
    Ok(tex)
}

/// A bump map's level 0 from a texture: offset vectors f (see `docs/effects.md`). Heights use
/// central differences with repeat wrap, per unit of u and v: f = −strength·(h[x+1] − h[x−1])·W/2.
/// Normal maps: n = 2·c/255 − 1 per channel, f = strength·(n_x, n_y)/max(n_z, 1/16).
/// Exact f64 arithmetic on integers, rounded once to f32: the same bits on every machine.
pub fn bump_field(
    tex: &Texture,
    kind: BumpKind,
    strength: f32,
) -> Result<texsim_pipeline::BumpField> {
    let l = &tex.levels[0];
    let (w, h) = (l.width, l.height);
    if !w.is_power_of_two() || !h.is_power_of_two() {
        bail!("its texture is {w}x{h}: bump maps need power-of-two sides");
    }
    if l.color_space == ColorSpace::Srgb {
        bail!("its texture is sRGB: a bump map reads heights or normals, so its texture must be linear");
    }
    // Two-channel normal maps (rg8, bc5) store x and y; z = √(1 − x² − y²) (IEEE sqrt, exact
    // to the last bit on every machine).
    let two_channel = tex.format.channels() == 2;
    // A 16-bit file keeps its 16 bits for `height` (the 8-bit texels would triple the slope
    // error of a smooth height field).
    let wide = tex.source16.as_deref();
    // A 16-bit or float format's texels are read at their own precision (1.0 = full scale).
    let exact = |x: u32, y: u32| l.texel_f64(x, y).map(|c| c / 255.0);
    let height = |x: i64, y: i64| -> f64 {
        let (x, y) = (x.rem_euclid(w as i64) as u32, y.rem_euclid(h as i64) as u32);
        let t = l.texel(x, y);
        match (kind, wide) {
            (BumpKind::Height16, _) => (t[0] as f64 * 256.0 + t[1] as f64) / 65535.0,
            (_, Some(v)) => v[(y * w + x) as usize] as f64 / 65535.0,
            _ if l.wide.is_some() => exact(x, y)[0],
            _ => t[0] as f64 / 255.0,
        }
    };
    let s = strength as f64;
    let f = (0..h as i64)
        .flat_map(|y| (0..w as i64).map(move |x| (x, y)))
        .map(|(x, y)| match kind {
            BumpKind::Height | BumpKind::Height16 => {
                let du = (height(x + 1, y) - height(x - 1, y)) * w as f64 * 0.5;
                let dv = (height(x, y + 1) - height(x, y - 1)) * h as f64 * 0.5;
                [(-s * du) as f32, (-s * dv) as f32]
            }
            BumpKind::Normal | BumpKind::NormalGreenUp => {
                let t = match l.wide {
                    Some(_) => exact(x as u32, y as u32),
                    None => l.texel(x as u32, y as u32).map(|c| c as f64 / 255.0),
                };
                let n = |c: f64| 2.0 * c - 1.0;
                let z = if two_channel {
                    let (x, y) = (n(t[0]), n(t[1]));
                    (1.0 - x * x - y * y).max(0.0).sqrt()
                } else {
                    n(t[2])
                };
                let nz = z.max(1.0 / 16.0);
                let ny = if kind == BumpKind::NormalGreenUp {
                    -n(t[1])
                } else {
                    n(t[1])
                };
                [(s * n(t[0]) / nz) as f32, (s * ny / nz) as f32]
            }
            BumpKind::Slope => {
                let t = exact(x as u32, y as u32);
                [(s * t[0]) as f32, (s * t[1]) as f32]
            }
        })
        .collect();
    Ok(texsim_pipeline::BumpField {
        width: w,
        height: h,
        f,
    })
}

/// The built-in scenes, by name (`traces/scenes/<name>.toml`).
const BUILTIN: &[(&str, &str)] = &[
    (
        "checker-plane",
        include_str!("../../traces/scenes/checker-plane.toml"),
    ),
    ("puzzle", include_str!("../../traces/scenes/puzzle.toml")),
    (
        "moon-lake",
        include_str!("../../traces/scenes/moon-lake.toml"),
    ),
    ("zebra", include_str!("../../traces/scenes/zebra.toml")),
    (
        "cylinder",
        include_str!("../../traces/scenes/cylinder.toml"),
    ),
    ("earth", include_str!("../../traces/scenes/earth.toml")),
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
    let camera = build_camera(&file.camera, base_dir)?;

    let mut textures = file
        .textures
        .into_iter()
        .enumerate()
        .map(|(i, table)| {
            let line = line_of(text, table.span().start);
            parse_texture(i, line, table.into_inner())
        })
        .collect::<Result<Vec<_>>>()?;
    let texture_index = index_names("textures", textures.iter().map(|t| t.name.as_str()))?;

    let bump_index = index_names("bump_maps", file.bump_maps.iter().map(|b| b.name.as_str()))?;
    let mut bump_maps = file
        .bump_maps
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let texture = *texture_index.get(b.texture.as_str()).ok_or_else(|| {
                anyhow!(
                    "bump_maps[{i}] (\"{}\"): texture = \"{}\" is not defined in [[textures]] ({})",
                    b.name,
                    b.texture,
                    known(&texture_index)
                )
            })? as u32;
            if !b.strength.is_finite() {
                bail!(
                    "bump_maps[{i}] (\"{}\"): strength = {} is not finite",
                    b.name,
                    b.strength
                );
            }
            Ok(SceneBump {
                name: b.name.clone(),
                texture,
                kind: b.kind,
                strength: b.strength,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let mut env_layout = EnvLayout::LatLong;
    let environment = match file.environment {
        Some(mut t) => {
            if let Some(l) = t.remove("layout") {
                env_layout = EnvLayout::deserialize(l).map_err(|e| {
                    anyhow!(
                        "[environment] layout: {} (expected \"lat-long\" or \"cube\")",
                        e.message()
                    )
                })?;
            }
            Some(
                EnvSpec::deserialize(toml::Value::Table(t))
                    .map_err(|e| anyhow!("[environment]: {}", e.message()))?,
            )
        }
        None => None,
    };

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
    let mut materials = file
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
            let at = format!("materials[{i}] (\"{}\", line {line})", m.name);
            let bump = match &m.bump {
                Some(b) => Some(*bump_index.get(b.as_str()).ok_or_else(|| {
                    anyhow!(
                        "{at}: bump = \"{b}\" is not defined in [[bump_maps]] ({})",
                        known(&bump_index)
                    )
                })? as u32),
                None => None,
            };
            let shaded = bump.is_some()
                || m.ambient.is_some()
                || m.light.is_some()
                || m.reflectance.is_some()
                || m.specular.is_some();
            let lighting = Lighting {
                ambient: m.ambient.unwrap_or_default(),
                light: m.light.unwrap_or_default(),
                light_dir: m.light_dir,
                reflectance: m.reflectance.unwrap_or_default(),
                specular: m.specular.unwrap_or_default(),
                shininess: m.shininess,
            };
            let shading = ShadingRef {
                bump,
                bump_wrap_u: m.bump_wrap_u,
                bump_wrap_v: m.bump_wrap_v,
                frame: m.frame,
                main_direction: m.main_direction,
                lighting,
            };
            if let Some(problem) = shading.problem() {
                bail!("{at}: {problem}");
            }
            Ok(Material {
                name: m.name.clone(),
                texture: texture as u32,
                wrap_u: m.wrap_u,
                wrap_v: m.wrap_v,
                shading: shaded.then_some(shading),
            })
        })
        .collect::<Result<Vec<_>>>()?;

    let mut triangles = Vec::new();
    let mut object_starts = Vec::new();
    for (i, table) in file.objects.into_iter().enumerate() {
        let at = format!("objects[{i}] (line {})", line_of(text, table.span().start));
        let object = ObjectSection::deserialize(toml::Value::Table(table.into_inner()))
            .map_err(|e| anyhow!("{at}: {}", e.message()))?;
        if let ObjectSection::Gltf { .. } = &object {
            object_starts.push((triangles.len(), at.clone()));
            let mut lists = SceneLists {
                textures: &mut textures,
                materials: &mut materials,
                bump_maps: &mut bump_maps,
                declared_materials: &material_index,
            };
            gltf_object(
                i,
                &object,
                base_dir,
                &mut lists,
                camera.position,
                &mut triangles,
            )
            .map_err(|e| anyhow!("{at}: {e:#}"))?;
            continue;
        }
        // Counted before any is made: a sphere of 4096 × 4096 would be 11 GB of triangles.
        let count = object.triangle_count();
        crate::limits::check(
            format_args!("{at}: the scene's triangle count with this object's {count}"),
            (triangles.len() as u64).saturating_add(count),
            crate::limits::budget().triangles,
            "triangles",
        )?;
        triangles.reserve(count as usize);
        object_starts.push((triangles.len(), at.clone()));
        let material = *material_index.get(object.material()).ok_or_else(|| {
            anyhow!(
                "{at}: material = \"{}\" is not defined in [[materials]] ({})",
                object.material(),
                known(&material_index)
            )
        })? as u16;
        object_triangles(&object, material, camera.position, &mut triangles)
            .map_err(|e| anyhow!("{at}: {e}"))?;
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
        bump_maps,
        environment,
        env_layout,
        base_dir: base_dir.to_path_buf(),
        object_starts,
    })
}

/// The `[camera]` section: look-at keys, matrices, or a glTF file's camera (exactly one way).
fn build_camera(c: &format::CameraSection, base_dir: &Path) -> Result<Camera> {
    let look_at_keys = [
        ("position", c.position.is_some()),
        ("look_at", c.look_at.is_some()),
        ("up", c.up.is_some()),
        ("fov_y_deg", c.fov_y_deg.is_some()),
        ("near", c.near.is_some()),
    ];
    let matrix_keys = [
        ("view", c.view.is_some()),
        ("projection", c.projection.is_some()),
        ("frustum", c.frustum.is_some()),
    ];
    let gltf_keys = [("gltf", c.gltf.is_some()), ("index", c.index.is_some())];
    let set = |keys: &[(&'static str, bool)]| -> Vec<&'static str> {
        keys.iter().filter(|k| k.1).map(|k| k.0).collect()
    };
    let (l, m, g) = (set(&look_at_keys), set(&matrix_keys), set(&gltf_keys));
    let ways = [!l.is_empty(), !m.is_empty(), !g.is_empty()];
    if ways.iter().filter(|w| **w).count() > 1 {
        let mut all = l.clone();
        all.extend(&m);
        all.extend(&g);
        bail!(
            "[camera] mixes {}: give a look-at camera (position, look_at, up, fov_y_deg, near), matrices (view with projection or frustum) or a glTF camera (gltf, index), one of them",
            all.join(", ")
        );
    }
    if ways[2] {
        let Some(path) = &c.gltf else {
            bail!("camera.index needs camera.gltf (the file whose cameras it indexes)");
        };
        return gltf::camera(&base_dir.join(path), c.index).context("[camera]");
    }
    if ways[1] {
        let Some(view) = c.view else {
            bail!(
                "[camera] has {} but no `view` (the world → view matrix)",
                m.join(", ")
            );
        };
        let projection = match (&c.projection, &c.frustum) {
            (Some(p), None) => matrix_rows(p),
            (None, Some(f)) => Camera::frustum(f.left, f.right, f.bottom, f.top, f.near)?,
            (Some(_), Some(_)) => {
                bail!("[camera] has both `projection` and `frustum`: give one")
            }
            (None, None) => bail!("[camera] has `view` but neither `projection` nor `frustum`"),
        };
        return Camera::from_matrices(matrix_rows(&view), projection);
    }
    let need = |key: &str, v: Option<[f64; 3]>| {
        v.with_context(|| format!("[camera]: missing key `{key}` (a look-at camera needs position, look_at, fov_y_deg and near; or give view and projection matrices, or gltf)"))
    };
    let position = need("position", c.position)?;
    let look_at = need("look_at", c.look_at)?;
    let fov = c.fov_y_deg.context("[camera]: missing key `fov_y_deg`")?;
    let near = c.near.context("[camera]: missing key `near`")?;
    Camera::new(
        vec3("camera.position", position)?,
        vec3("camera.look_at", look_at)?,
        vec3("camera.up", c.up.unwrap_or([0.0, 1.0, 0.0]))?,
        fov,
        near,
    )
}

/// A matrix written as four rows (as in the scene file) → `DMat4` (column-major storage).
pub(crate) fn matrix_rows(rows: &[[f64; 4]; 4]) -> DMat4 {
    DMat4::from_cols_array_2d(rows).transpose()
}

/// A `[[textures]]` table: `name` plus the fields of a [`TextureSpec`].
fn parse_texture(i: usize, line: usize, mut table: toml::Table) -> Result<NamedTexture> {
    let name = match table.remove("name") {
        Some(toml::Value::String(s)) => s,
        Some(other) => bail!("textures[{i}] (line {line}): name = {other} is not a string"),
        None => bail!("textures[{i}] (line {line}): missing key `name`"),
    };
    let at = format!("textures[{i}] (\"{name}\", line {line})");
    // `format` and `color_space` say how the texels are stored, not how they are made: taken
    // out before the source is read.
    let mut storage = toml::Table::new();
    for key in ["format", "color_space", "flip_v"] {
        if let Some(v) = table.remove(key) {
            storage.insert(key.into(), v);
        }
    }
    let storage = TextureStorage::deserialize(toml::Value::Table(storage))
        .map_err(|e| anyhow!("{at}: {}", e.message()))?;
    if storage.color_space == ColorSpace::Srgb && !storage.format.allows_srgb() {
        bail!(
            "{at}: format = \"{}\" has no sRGB variant (color_space = \"srgb\" needs rgba8, r8, rg8, bc1, bc3 or bc7)",
            storage.format.name()
        );
    }
    let spec = TextureSpec::deserialize(toml::Value::Table(table))
        .map_err(|e| anyhow!("{at}: {}", e.message()))?;
    match &spec {
        TextureSpec::File { path } | TextureSpec::Gltf { path, .. } if path.is_empty() => {
            bail!("{at}: path is empty")
        }
        TextureSpec::Checker { size, squares, .. } if *squares == 0 || size.contains(&0) => {
            bail!("{at}: size and squares must be >= 1")
        }
        TextureSpec::Constant { size, .. } if size.contains(&0) => {
            bail!("{at}: size must be >= 1 on each side")
        }
        _ => {}
    }
    Ok(NamedTexture {
        name,
        spec,
        format: storage.format,
        color_space: storage.color_space,
        flip_v: storage.flip_v,
    })
}

/// The storage keys of a `[[textures]]` table.
#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
struct TextureStorage {
    format: TexelFormat,
    color_space: ColorSpace,
    flip_v: bool,
}

/// The lists a glTF object adds its textures, materials and bump maps to.
struct SceneLists<'a, 'b> {
    textures: &'a mut Vec<NamedTexture>,
    materials: &'a mut Vec<Material>,
    bump_maps: &'a mut Vec<SceneBump>,
    /// The `[[materials]]` entries by name.
    declared_materials: &'a HashMap<&'b str, usize>,
}

impl SceneLists<'_, '_> {
    /// The index of texture `name`, adding it if new (names are unique across the scene).
    fn texture(&mut self, t: NamedTexture) -> u32 {
        match self.textures.iter().position(|x| x.name == t.name) {
            Some(k) => k as u32,
            None => {
                self.textures.push(t);
                self.textures.len() as u32 - 1
            }
        }
    }
}

/// A texel of a linear colour factor in [0, 1]: round(c·255).
fn factor_code(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// A `kind = "gltf"` object: its triangles, and the textures, bump maps and materials of its
/// glTF materials (named `<name>/…`), appended to the scene's.
fn gltf_object(
    index: usize,
    object: &ObjectSection,
    base_dir: &Path,
    lists: &mut SceneLists,
    eye: DVec3,
    out: &mut Vec<Triangle>,
) -> Result<()> {
    let ObjectSection::Gltf {
        path,
        name,
        transform,
        scene,
        node,
        material,
        gltf_textures,
        base_color_format,
        normal_format,
    } = object
    else {
        unreachable!("gltf_object takes glTF objects");
    };
    if path.is_empty() {
        bail!("path is empty");
    }
    let prefix = name.clone().unwrap_or_else(|| format!("gltf{index}"));
    if prefix.is_empty() {
        bail!("name is empty");
    }
    let transform = match transform {
        None => DMat4::IDENTITY,
        Some(t) => object_transform(t)?,
    };
    let entry = match material {
        Some(m) => Some(*lists.declared_materials.get(m.as_str()).ok_or_else(|| {
            anyhow!(
                "material = \"{m}\" is not defined in [[materials]] ({})",
                known(lists.declared_materials)
            )
        })?),
        None => None,
    };
    if !gltf_textures && entry.is_none() {
        bail!("gltf_textures = false needs `material` (the [[materials]] entry every primitive then uses)");
    }
    let full = base_dir.join(path);
    let file = gltf::open(&full)?;
    let req = gltf::ObjectRequest {
        path: &full,
        transform,
        scene: *scene,
        node: *node,
    };
    let meshes = gltf::meshes(&file, &req)?;
    crate::limits::check(
        format_args!(
            "the scene's triangle count with this object's {}",
            meshes.triangles.len()
        ),
        (out.len() as u64).saturating_add(meshes.triangles.len() as u64),
        crate::limits::budget().triangles,
        "triangles",
    )?;
    let base_format = base_color_format.unwrap_or_default();
    if !base_format.allows_srgb() {
        bail!(
            "base_color_format = \"{}\" has no sRGB variant (glTF base colours are sRGB: rgba8, r8, rg8, bc1 or bc3)",
            base_format.name()
        );
    }
    let normal_format = normal_format.unwrap_or_default();
    // Material slot k of the file → index into the scene's materials.
    let mut slots = Vec::with_capacity(meshes.materials.len());
    for gm in &meshes.materials {
        if !gltf_textures {
            slots.push(entry.unwrap());
            continue;
        }
        let (texture, wrap_u, wrap_v) = match &gm.base_color {
            Some(t) => {
                let tex = lists.texture(NamedTexture {
                    name: format!("{prefix}/image{}", t.image),
                    spec: gltf::image_spec(path, t),
                    format: base_format,
                    color_space: ColorSpace::Srgb,
                    flip_v: false,
                });
                (tex, t.wrap_u, t.wrap_v)
            }
            None => {
                let tex = lists.texture(NamedTexture {
                    name: format!("{prefix}/{}/color", gm.label),
                    spec: TextureSpec::Constant {
                        size: [1, 1],
                        color: gm.base_color_factor.map(factor_code),
                    },
                    format: TexelFormat::Rgba8,
                    color_space: ColorSpace::Linear,
                    flip_v: false,
                });
                (tex, WrapMode::Repeat, WrapMode::Repeat)
            }
        };
        let mut shading = entry.and_then(|k| lists.materials[k].shading);
        if let Some(sh) = &mut shading {
            sh.bump = None;
            if let Some((t, scale)) = &gm.normal {
                let bump_name = format!("{prefix}/normal{}", t.image);
                let tex = lists.texture(NamedTexture {
                    name: bump_name.clone(),
                    spec: gltf::image_spec(path, t),
                    format: normal_format,
                    color_space: ColorSpace::Linear,
                    flip_v: false,
                });
                let bump_name = format!("{bump_name}@{scale}");
                let b = match lists.bump_maps.iter().position(|b| b.name == bump_name) {
                    Some(b) => b,
                    None => {
                        lists.bump_maps.push(SceneBump {
                            name: bump_name,
                            texture: tex,
                            kind: BumpKind::NormalGreenUp,
                            strength: *scale,
                        });
                        lists.bump_maps.len() - 1
                    }
                };
                sh.bump = Some(b as u32);
                sh.bump_wrap_u = t.wrap_u;
                sh.bump_wrap_v = t.wrap_v;
            }
        }
        let mat_name = format!("{prefix}/{}", gm.label);
        if lists.materials.iter().any(|m| m.name == mat_name) {
            bail!("material name \"{mat_name}\" is taken (give the object another `name`)");
        }
        if lists.materials.len() >= u16::MAX as usize {
            bail!("too many materials (at most {})", u16::MAX);
        }
        lists.materials.push(Material {
            name: mat_name,
            texture,
            wrap_u,
            wrap_v,
            shading,
        });
        slots.push(lists.materials.len() - 1);
    }
    out.reserve(meshes.triangles.len());
    for t in &meshes.triangles {
        let mut tri = flat_triangle(t.positions, t.uvs, slots[t.material] as u16, eye);
        let (pu, pv) = flat_tangents(tri.positions, tri.uvs);
        for k in 0..3 {
            if let Some(ns) = &t.normals {
                if ns[k] != DVec3::ZERO {
                    tri.normals[k] = ns[k];
                }
            }
            let n = tri.normals[k];
            let natural = natural_axes(pu, pv, n);
            tri.tangents[k] = match &t.tangents {
                // glTF's frame: tangent along +u, bitangent (n × t)·w along −v (up the image);
                // texsim's t_v points along +v, so it is −bitangent. Lengths stay the natural
                // axes' (per unit of u and v).
                Some(ts) => {
                    let tt = ts[k].truncate();
                    let tu = (tt - n * n.dot(tt)).normalize_or_zero();
                    let bitangent = n.cross(tu) * ts[k].w.signum();
                    [tu * natural[0].length(), -bitangent * natural[1].length()]
                }
                None => natural,
            };
        }
        out.push(tri);
    }
    Ok(())
}

/// A glTF object's `transform`: `matrix`, or T·S from `translate` and `scale`.
fn object_transform(t: &format::TransformSection) -> Result<DMat4> {
    let m = match (&t.matrix, &t.translate, &t.scale) {
        (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
            bail!("transform: give `matrix` or `translate`/`scale`, not both")
        }
        (Some(rows), None, None) => {
            let m = matrix_rows(rows);
            let r = m.transpose().to_cols_array_2d();
            if r[3] != [0.0, 0.0, 0.0, 1.0] {
                bail!("transform.matrix's last row is {:?}: expected [0, 0, 0, 1] (an affine transform)", r[3]);
            }
            m
        }
        (None, tr, sc) => {
            let tr = vec3("transform.translate", tr.unwrap_or([0.0; 3]))?;
            let sc = match sc {
                None => DVec3::ONE,
                Some(format::Scale::Uniform(s)) => DVec3::splat(*s),
                Some(format::Scale::PerAxis(s)) => DVec3::from_array(*s),
            };
            DMat4::from_translation(tr) * DMat4::from_scale(sc)
        }
    };
    if !m.is_finite() {
        bail!("transform has a value that is not finite");
    }
    let det = glam::DMat3::from_mat4(m).determinant();
    if !(det != 0.0 && det.is_finite()) {
        bail!("transform is singular (determinant {det}): it must be invertible");
    }
    Ok(m)
}

/// The natural bump axes for tangents p_u, p_v and unit normal n (zero when p_u × p_v
/// vanishes).
fn natural_axes(pu: DVec3, pv: DVec3, n: DVec3) -> [DVec3; 2] {
    let area = pu.cross(pv).length();
    let scale = pu.length_squared().max(pv.length_squared());
    // A parameterisation degenerate to 1e-6 of its scale (a sphere's pole) has no natural frame.
    if !(area > 1e-6 * scale) || !area.is_finite() {
        return [DVec3::ZERO; 2];
    }
    [pv.cross(n) / area, n.cross(pu) / area]
}

/// A flat triangle's tangents from its positions and uvs (p_u, p_v with P = p0 + p_u·Δu + p_v·Δv).
fn flat_tangents(p: [DVec3; 3], uv: [DVec2; 3]) -> (DVec3, DVec3) {
    let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
    let (d1, d2) = (uv[1] - uv[0], uv[2] - uv[0]);
    let det = d1.x * d2.y - d2.x * d1.y;
    if det == 0.0 || !det.is_finite() {
        return (DVec3::ZERO, DVec3::ZERO);
    }
    ((e1 * d2.y - e2 * d1.y) / det, (e2 * d1.x - e1 * d2.x) / det)
}

/// A flat triangle facing `eye`, with its natural axes.
fn flat_triangle(p: [DVec3; 3], uvs: [DVec2; 3], material: u16, eye: DVec3) -> Triangle {
    let mut n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
    if n.dot(eye - p[0]) < 0.0 {
        n = -n;
    }
    let (pu, pv) = flat_tangents(p, uvs);
    let t = natural_axes(pu, pv, n);
    Triangle {
        positions: p,
        uvs,
        material,
        normals: [n; 3],
        tangents: [t; 3],
    }
}

/// A unit vector perpendicular to `axis` from `start` (Gram-Schmidt), and axis × it.
fn frame_around(axis: DVec3, start: DVec3) -> Result<(DVec3, DVec3, DVec3)> {
    let a = axis.normalize_or_zero();
    if a == DVec3::ZERO {
        bail!("axis is the zero vector");
    }
    let e1 = (start - a * start.dot(a)).normalize_or_zero();
    if e1 == DVec3::ZERO {
        bail!("start must not be parallel to the axis");
    }
    Ok((a, e1, a.cross(e1)))
}

fn object_triangles(
    object: &ObjectSection,
    material: u16,
    eye: DVec3,
    out: &mut Vec<Triangle>,
) -> Result<()> {
    match object {
        ObjectSection::Gltf { .. } => bail!("a glTF object is made by gltf_object"),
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
                out.push(flat_triangle(
                    [p[a], p[b], p[c]],
                    [uv[a], uv[b], uv[c]],
                    material,
                    eye,
                ));
            }
        }
        ObjectSection::Mesh {
            positions,
            uvs,
            indices,
            normals,
            ..
        } => {
            if let Some(n) = normals.as_ref().filter(|n| n.len() != positions.len()) {
                bail!(
                    "normals has {} entries but positions has {} (expected one per position)",
                    n.len(),
                    positions.len()
                );
            }
            let nv = normals
                .iter()
                .flatten()
                .enumerate()
                .map(|(k, v)| vec3(&format!("normals[{k}]"), *v).map(|n| n.normalize_or_zero()))
                .collect::<Result<Vec<_>>>()?;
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
                let mut flat = flat_triangle([p[a], p[b], p[c]], [t[a], t[b], t[c]], material, eye);
                if !nv.is_empty() {
                    let (pu, pv) = flat_tangents(flat.positions, flat.uvs);
                    for (k, &i) in [a, b, c].iter().enumerate() {
                        flat.normals[k] = nv[i];
                        flat.tangents[k] = natural_axes(pu, pv, nv[i]);
                    }
                }
                out.push(flat);
            }
        }
        ObjectSection::Cylinder {
            base,
            axis,
            start,
            radius,
            length,
            segments,
            uv_scale,
            sweep,
            ..
        } => {
            let b = vec3("base", *base)?;
            let (a, e1, e2) = frame_around(vec3("axis", *axis)?, vec3("start", *start)?)?;
            let scale = vec2("uv_scale", *uv_scale)?;
            if !(*radius > 0.0 && radius.is_finite() && *length > 0.0 && length.is_finite()) {
                bail!("radius and length must be finite and > 0");
            }
            if !((3..=4096).contains(segments) && *sweep > 0.0 && *sweep <= 1.0) {
                bail!("segments must be in 3..=4096 and sweep in (0, 1]");
            }
            let turn = sweep * std::f64::consts::TAU;
            let vert = |i: u32, s: f64| {
                let phi = turn * i as f64 / *segments as f64;
                let radial = e1 * phi.cos() + e2 * phi.sin();
                let pu = (e2 * phi.cos() - e1 * phi.sin()) * (*radius * turn / scale.x);
                let pv = a * (*length / scale.y);
                let uv = DVec2::new(scale.x * i as f64 / *segments as f64, scale.y * s);
                (
                    b + radial * *radius + a * (s * *length),
                    uv,
                    radial,
                    natural_axes(pu, pv, radial),
                )
            };
            for i in 0..*segments {
                let q = [
                    vert(i, 0.0),
                    vert(i + 1, 0.0),
                    vert(i + 1, 1.0),
                    vert(i, 1.0),
                ];
                for [x, y, z] in [[0, 1, 2], [0, 2, 3]] {
                    out.push(Triangle {
                        positions: [q[x].0, q[y].0, q[z].0],
                        uvs: [q[x].1, q[y].1, q[z].1],
                        material,
                        normals: [q[x].2, q[y].2, q[z].2],
                        tangents: [q[x].3, q[y].3, q[z].3],
                    });
                }
            }
        }
        ObjectSection::Sphere {
            center,
            radius,
            axis,
            start,
            segments,
            rings,
            ..
        } => {
            let c = vec3("center", *center)?;
            let (a, e1, e2) = frame_around(vec3("axis", *axis)?, vec3("start", *start)?)?;
            if !(*radius > 0.0 && radius.is_finite()) {
                bail!("radius must be finite and > 0");
            }
            if !(3..=4096).contains(segments) || !(2..=4096).contains(rings) {
                bail!("segments must be in 3..=4096 and rings in 2..=4096");
            }
            let r = *radius;
            let vert = |i: u32, j: u32| {
                let phi = std::f64::consts::TAU * i as f64 / *segments as f64;
                let theta = std::f64::consts::PI * j as f64 / *rings as f64;
                let around = e1 * phi.cos() + e2 * phi.sin();
                let n = around * theta.sin() + a * theta.cos();
                let pu =
                    (e2 * phi.cos() - e1 * phi.sin()) * (std::f64::consts::TAU * r * theta.sin());
                let pv = (around * theta.cos() - a * theta.sin()) * (std::f64::consts::PI * r);
                let uv = DVec2::new(i as f64 / *segments as f64, j as f64 / *rings as f64);
                (c + n * r, uv, n, natural_axes(pu, pv, n))
            };
            for j in 0..*rings {
                for i in 0..*segments {
                    let q = [
                        vert(i, j),
                        vert(i + 1, j),
                        vert(i + 1, j + 1),
                        vert(i, j + 1),
                    ];
                    for [x, y, z] in [[0, 3, 2], [0, 2, 1]] {
                        let p = [q[x].0, q[y].0, q[z].0];
                        if (p[1] - p[0]).cross(p[2] - p[0]).length() <= 1e-12 * r * r {
                            continue; // the degenerate half of a polar quad
                        }
                        out.push(Triangle {
                            positions: p,
                            uvs: [q[x].1, q[y].1, q[z].1],
                            material,
                            normals: [q[x].2, q[y].2, q[z].2],
                            tangents: [q[x].3, q[y].3, q[z].3],
                        });
                    }
                }
            }
        }
    }
    Ok(())
}
