//! The scene file as written: serde structs of the TOML, before validation.
//!
//! Every table rejects unknown keys. `[[textures]]` entries are read as raw tables and split into
//! `name` plus a [`TextureSpec`] by hand, because serde cannot combine `flatten` with
//! `deny_unknown_fields`. The layout is documented in `docs/scene-format.md`.

use serde::Deserialize;
use texsim_models::texture::WrapMode;

use crate::trace::FragmentOrder;

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    pub name: String,
    pub output: OutputSection,
    pub camera: CameraSection,
    /// Raw tables with their spans, split into name + spec by hand (see the module comment).
    #[serde(default)]
    pub textures: Vec<toml::Spanned<toml::Table>>,
    #[serde(default)]
    pub materials: Vec<toml::Spanned<MaterialSection>>,
    /// Raw tables with their spans, so that errors can give the line.
    #[serde(default)]
    pub objects: Vec<toml::Spanned<toml::Table>>,
    /// Bump maps made from textures.
    #[serde(default)]
    pub bump_maps: Vec<BumpMapSection>,
    /// The latitude-longitude environment map (a raw table, read as an `EnvSpec`).
    #[serde(default)]
    pub environment: Option<toml::Table>,
}

/// `[[bump_maps]]`: a bump map made from a `[[textures]]` entry.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BumpMapSection {
    pub name: String,
    pub texture: String,
    /// `height` (red channel), `height16` (R·256 + G) or `normal` (tangent-space RGB).
    pub kind: crate::trace::BumpKind,
    #[serde(default = "one_f32")]
    pub strength: f32,
}

fn one_f32() -> f32 {
    1.0
}

/// `[output]`: the image the recorder rasterizes.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    pub width: u32,
    pub height: u32,
    /// RGBA8 of pixels no geometry covers.
    #[serde(default = "default_background")]
    pub background: [u8; 4],
    /// Fragment order of the recorded quads.
    #[serde(default)]
    pub order: FragmentOrder,
}

fn default_background() -> [u8; 4] {
    [0, 0, 0, 255]
}

/// `[camera]`: a pinhole camera, given in one of three ways (checked when the scene is built):
/// look-at (`position`, `look_at`, `up`, `fov_y_deg`, `near`), matrices (`view` and
/// `projection` or `frustum`), or a glTF file's camera (`gltf`, optional `index`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    pub position: Option<[f64; 3]>,
    pub look_at: Option<[f64; 3]>,
    pub up: Option<[f64; 3]>,
    pub fov_y_deg: Option<f64>,
    pub near: Option<f64>,
    /// World → view, four rows of four (row-major as written; acts on column vectors).
    pub view: Option<[[f64; 4]; 4]>,
    /// View → clip, four rows of four.
    pub projection: Option<[[f64; 4]; 4]>,
    /// A GL frustum with the far plane at infinity, instead of `projection`.
    pub frustum: Option<FrustumSection>,
    /// A glTF file (relative to the scene) whose camera is used.
    pub gltf: Option<String>,
    /// Which of the file's cameras (index into its `cameras`; default: the first camera node
    /// met walking the scene).
    pub index: Option<u32>,
}

/// `camera.frustum`: glFrustum's left, right, bottom, top at distance near.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrustumSection {
    pub left: f64,
    pub right: f64,
    pub bottom: f64,
    pub top: f64,
    pub near: f64,
}

/// `[[materials]]`: a colour texture and how it wraps.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSection {
    pub name: String,
    /// Name of a `[[textures]]` entry.
    pub texture: String,
    #[serde(default)]
    pub wrap_u: WrapMode,
    #[serde(default)]
    pub wrap_v: WrapMode,
    /// Shading: a material that sets any of `bump`, `ambient`, `light` or `reflectance` is
    /// shaded (radiance = albedo·(ambient + light·max(0, n'·l)) + reflectance·environment).
    #[serde(default)]
    pub bump: Option<String>,
    #[serde(default)]
    pub bump_wrap_u: WrapMode,
    #[serde(default)]
    pub bump_wrap_v: WrapMode,
    #[serde(default)]
    pub frame: texsim_models::stages::frame::FrameKind,
    #[serde(default = "default_up_f32")]
    pub main_direction: [f32; 3],
    #[serde(default)]
    pub ambient: Option<[f32; 3]>,
    #[serde(default)]
    pub light: Option<[f32; 3]>,
    #[serde(default = "default_up_f32")]
    pub light_dir: [f32; 3],
    #[serde(default)]
    pub reflectance: Option<[f32; 3]>,
    /// Weight of the light's Blinn-Phong highlight with roughness.
    #[serde(default)]
    pub specular: Option<[f32; 3]>,
    /// The Blinn-Phong exponent (an integer, 0..=4096).
    #[serde(default)]
    pub shininess: u32,
}

fn default_up_f32() -> [f32; 3] {
    [0.0, 1.0, 0.0]
}

/// `[[objects]]`, tagged by `kind`.
#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ObjectSection {
    /// A parallelogram `origin + a·edge_u + b·edge_v`, a, b in [0, 1]: two triangles.
    Plane {
        material: String,
        origin: [f64; 3],
        edge_u: [f64; 3],
        edge_v: [f64; 3],
        /// Texture repeats across `edge_u` and `edge_v`.
        #[serde(default = "default_uv_scale")]
        uv_scale: [f64; 2],
        /// uv at `origin`.
        #[serde(default)]
        uv_offset: [f64; 2],
    },
    /// An indexed triangle mesh with one uv per position (and optionally one normal).
    Mesh {
        material: String,
        positions: Vec<[f64; 3]>,
        uvs: Vec<[f64; 2]>,
        indices: Vec<[u32; 3]>,
        #[serde(default)]
        normals: Option<Vec<[f64; 3]>>,
    },
    /// The side of a cylinder: `segments` facets around `axis` (unit after normalising) through
    /// `base`, radius `radius`, length `length`; u runs around (from `start` towards
    /// `axis × start`), v along the axis, both times `uv_scale`. Smooth normals.
    Cylinder {
        material: String,
        base: [f64; 3],
        axis: [f64; 3],
        start: [f64; 3],
        radius: f64,
        length: f64,
        segments: u32,
        #[serde(default = "default_uv_scale")]
        uv_scale: [f64; 2],
        /// Fraction of the full turn the side covers (1 = closed).
        #[serde(default = "one_f64")]
        sweep: f64,
    },
    /// The meshes of a glTF 2.0 file (`.gltf` or `.glb`, relative to the scene), with their
    /// materials (`docs/scene-format.md`).
    Gltf {
        path: String,
        /// Prefix of the textures, bump maps and materials the object adds (default `gltf<i>`).
        #[serde(default)]
        name: Option<String>,
        #[serde(default)]
        transform: Option<TransformSection>,
        /// Index of the glTF scene (default: the file's default scene, else 0).
        #[serde(default)]
        scene: Option<u32>,
        /// Only this node's subtree (its ancestors' transforms applied).
        #[serde(default)]
        node: Option<u32>,
        /// A `[[materials]]` entry: its lighting and frame for every primitive (with the glTF
        /// textures when `gltf_textures`, else the entry as it is).
        #[serde(default)]
        material: Option<String>,
        #[serde(default = "yes")]
        gltf_textures: bool,
        /// Storage of the base-colour textures (default rgba8; always sRGB).
        #[serde(default)]
        base_color_format: Option<texsim_models::formats::TexelFormat>,
        /// Storage of the normal textures (default rgba8; linear).
        #[serde(default)]
        normal_format: Option<texsim_models::formats::TexelFormat>,
    },
    /// A UV sphere: `segments` around the `axis` (north), `rings` from pole to pole; u = longitude
    /// (from `start`, eastwards), v = colatitude from the north pole.
    Sphere {
        material: String,
        center: [f64; 3],
        radius: f64,
        axis: [f64; 3],
        start: [f64; 3],
        segments: u32,
        rings: u32,
    },
}

fn yes() -> bool {
    true
}

/// A glTF object's placement: `matrix` (four rows), or `translate` and `scale` (applied as
/// T·S).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformSection {
    #[serde(default)]
    pub matrix: Option<[[f64; 4]; 4]>,
    #[serde(default)]
    pub translate: Option<[f64; 3]>,
    #[serde(default)]
    pub scale: Option<Scale>,
}

/// A uniform scale or one per axis.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum Scale {
    Uniform(f64),
    PerAxis([f64; 3]),
}

fn one_f64() -> f64 {
    1.0
}

fn default_uv_scale() -> [f64; 2] {
    [1.0, 1.0]
}

impl ObjectSection {
    /// How many triangles the object makes (at most: a sphere drops its degenerate polar ones).
    pub fn triangle_count(&self) -> u64 {
        match self {
            ObjectSection::Plane { .. } => 2,
            ObjectSection::Gltf { .. } => 0, // counted when the file is read
            ObjectSection::Mesh { indices, .. } => indices.len() as u64,
            ObjectSection::Cylinder { segments, .. } => 2 * *segments as u64,
            ObjectSection::Sphere {
                segments, rings, ..
            } => 2 * *segments as u64 * *rings as u64,
        }
    }

    pub fn material(&self) -> &str {
        match self {
            ObjectSection::Plane { material, .. }
            | ObjectSection::Mesh { material, .. }
            | ObjectSection::Cylinder { material, .. }
            | ObjectSection::Sphere { material, .. } => material,
            ObjectSection::Gltf { material, .. } => material.as_deref().unwrap_or(""),
        }
    }
}
