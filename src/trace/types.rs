//! The data a trace carries. The binary encoding is in `codec.rs`, documented in
//! `docs/trace-format.md`.

use serde::{Deserialize, Serialize};
use texsim_models::formats::{ColorSpace, TexelFormat};
use texsim_models::stages::cube::EnvLayout;
use texsim_models::texture::WrapMode;

use crate::scene::TextureSpec;

/// Magic bytes at offset 0 of every trace file.
pub const MAGIC: [u8; 8] = *b"TEXSIMTR";
/// Format version; a reader refuses any other. Version 2 chains the chunk checksums (each
/// seeded with the previous chunk's), so removed, repeated or reordered chunks are refused.
/// Version 3 adds shaded materials, bump maps, the environment map and per-vertex shading
/// geometry (present when `effects.shading`). Version 4 adds each texture's texel `format` and
/// `color_space`.
pub const VERSION: u32 = 4;

/// The order in which the recorder emitted fragment quads. It decides cache behaviour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FragmentOrder {
    /// Row by row of quads, left to right, top to bottom, one primitive after another.
    #[default]
    Scanline,
    /// Screen tiles of `TILE_QUADS`×`TILE_QUADS` quads in scanline order of tiles, scanline inside.
    Tiled,
    /// Quads in Morton (Z) order over the whole screen.
    Morton,
}

/// Which effects the scene uses: the pipeline instantiates only these stages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Effects {
    /// A colour texture filtered by the sampler.
    pub color_texture: bool,
    /// A bump map (local frame + bump fetch).
    #[serde(default)]
    pub bump: bool,
    /// A roughness pyramid (every bump map has one; the model file chooses off/iso/aniso).
    #[serde(default)]
    pub roughness: bool,
    /// An environment map lookup.
    #[serde(default)]
    pub environment: bool,
    /// Shaded materials: primitive records carry per-vertex shading geometry.
    #[serde(default)]
    pub shading: bool,
}

/// How a bump map is made from a texture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BumpKind {
    /// The red channel is a height h in [0, 1]; f = −strength·∂h/∂(u, v) by central differences.
    Height,
    /// As `Height` with 16 bits: h = (R·256 + G)/65535.
    Height16,
    /// RGB is a tangent-space unit normal n (2·c/255 − 1); f = strength·(n_x, n_y)/n_z.
    Normal,
    /// As `Normal` with green pointing up the image (towards v = 0, the top row): glTF's (and
    /// OpenGL's, for images stored bottom-up) convention; f = strength·(n_x, −n_y)/n_z.
    NormalGreenUp,
    /// R and G are the precalculated slopes themselves, f = strength·(R, G) in the texture's
    /// values (1.0 = full scale): a float (`rgba16f`) slope map, the paper's stored derivatives.
    /// Linear 8-bit textures read c/255 (slopes 0..1 only).
    Slope,
}

/// A bump map the trace refers to: which texture it is made from and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BumpMapRef {
    pub name: String,
    /// Index into `TraceHeader::textures`.
    pub texture: u32,
    pub kind: BumpKind,
    pub strength: f32,
}

/// The environment map: how to make it again and the hash of its texels at record time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvRef {
    pub source: crate::scene::EnvSpec,
    pub width: u32,
    pub height: u32,
    pub content_hash: u64,
    /// `lat-long` (absent: the default, so older headers read unchanged) or `cube` (resampled
    /// from the source at replay).
    #[serde(default, skip_serializing_if = "EnvLayout::is_lat_long")]
    pub layout: EnvLayout,
}

/// How a shaded material is bumped and lit (see `docs/effects.md`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShadingRef {
    /// Index into `TraceHeader::bump_maps`.
    pub bump: Option<u32>,
    pub bump_wrap_u: WrapMode,
    pub bump_wrap_v: WrapMode,
    pub frame: texsim_models::stages::frame::FrameKind,
    pub main_direction: [f32; 3],
    pub lighting: texsim_models::stages::radiance::Lighting,
}

impl ShadingRef {
    /// What is wrong with a shaded material, if anything: the rules scene files and trace
    /// headers share.
    pub fn problem(&self) -> Option<String> {
        let l = &self.lighting;
        let values = [
            l.ambient,
            l.light,
            l.light_dir,
            l.reflectance,
            l.specular,
            self.main_direction,
        ];
        if l.shininess > 4096 {
            return Some(format!(
                "shininess = {} is out of range (expected 0..=4096)",
                l.shininess
            ));
        }
        if values.iter().flatten().any(|x| !x.is_finite()) {
            return Some(
                "ambient, light, light_dir, reflectance, specular and main_direction must be finite"
                    .into(),
            );
        }
        if self.frame == texsim_models::stages::frame::FrameKind::MainDirection
            && self.main_direction == [0.0; 3]
        {
            return Some(
                "main_direction is the zero vector (the main-direction frame needs a direction)"
                    .into(),
            );
        }
        None
    }
}

/// A texture the trace refers to: how to make it again and the hash of what it was at record time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TextureRef {
    pub name: String,
    /// How to recreate the texels; file paths are relative to the trace file's directory.
    pub source: TextureSpec,
    pub width: u32,
    pub height: u32,
    /// How the texels are stored (absent: `rgba8`).
    #[serde(default, skip_serializing_if = "is_default")]
    pub format: TexelFormat,
    /// What the RGB codes mean (absent: `linear`).
    #[serde(default, skip_serializing_if = "is_default")]
    pub color_space: ColorSpace,
    /// `Texture::content_hash()` of level 0 at record time; replay refuses a stale texture.
    pub content_hash: u64,
    /// The source's rows are flipped (its last row is v = 0) before the texture is made
    /// (absent: false).
    #[serde(default, skip_serializing_if = "is_default")]
    pub flip_v: bool,
}

fn is_default<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
}

/// A material as the texture unit sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MaterialRef {
    pub name: String,
    /// Index into `TraceHeader::textures`.
    pub texture: u32,
    pub wrap_u: WrapMode,
    pub wrap_v: WrapMode,
    /// Bump mapping, lighting and reflection; absent for a plain textured material.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shading: Option<ShadingRef>,
}

/// Everything before the first primitive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceHeader {
    pub scene_name: String,
    pub width: u32,
    pub height: u32,
    pub order: FragmentOrder,
    pub effects: Effects,
    /// RGBA8 colour of pixels no fragment covers.
    pub background: [u8; 4],
    pub textures: Vec<TextureRef>,
    pub materials: Vec<MaterialRef>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bump_maps: Vec<BumpMapRef>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment: Option<EnvRef>,
    pub primitive_count: u64,
    pub quad_count: u64,
}

/// One vertex as the texture unit receives it: clip-space position and texture coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Vertex {
    /// (x, y, z, w) in clip space, after clipping (w > 0).
    pub clip: [f32; 4],
    /// Normalised texture coordinates (1.0 = one texture width).
    pub uv: [f32; 2],
    /// Shading geometry (world space), stored when the header's `effects.shading` is set.
    pub geom: texsim_models::stages::frame::VertexGeom,
}

/// A triangle after clipping. Primitives are numbered in file order from 0.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Primitive {
    /// Index into `TraceHeader::materials`.
    pub material: u16,
    pub vertices: [Vertex; 3],
}

/// A 2×2 fragment quad. Pixel (x + i, y + j) is covered when bit (j·2 + i) of `coverage` is set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Quad {
    /// Top-left pixel; always even.
    pub x: u16,
    pub y: u16,
    /// Covered pixels, bits 0..4: bit 0 = (x, y), 1 = (x+1, y), 2 = (x, y+1), 3 = (x+1, y+1).
    pub coverage: u8,
    /// Index of the primitive this quad belongs to; it precedes the quad in the file.
    pub primitive: u32,
}

/// Quads per tile side in `FragmentOrder::Tiled` (8×8 quads = 16×16 pixels).
pub const TILE_QUADS: u32 = 8;
