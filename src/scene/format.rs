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

/// `[camera]`: a pinhole camera.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    pub position: [f64; 3],
    pub look_at: [f64; 3],
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    pub fov_y_deg: f64,
    pub near: f64,
}

fn default_up() -> [f64; 3] {
    [0.0, 1.0, 0.0]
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
    /// An indexed triangle mesh with one uv per position.
    Mesh {
        material: String,
        positions: Vec<[f64; 3]>,
        uvs: Vec<[f64; 2]>,
        indices: Vec<[u32; 3]>,
    },
}

fn default_uv_scale() -> [f64; 2] {
    [1.0, 1.0]
}

impl ObjectSection {
    pub fn material(&self) -> &str {
        match self {
            ObjectSection::Plane { material, .. } | ObjectSection::Mesh { material, .. } => {
                material
            }
        }
    }
}
