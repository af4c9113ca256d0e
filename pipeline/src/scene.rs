//! What the pipeline consumes: the scene's textures and materials, then primitives and quads.

use texsim_models::formats::{ColorSpace, Decoder};
use texsim_models::stages::frame::{FrameKind, VertexGeom};
use texsim_models::stages::radiance::Lighting;
use texsim_models::stages::sampler::Wrap;
use texsim_models::stages::setup::SetupInput;
use texsim_models::texture::Texture;

/// A material as the texture unit sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialIn {
    /// Index into `SceneData::textures`.
    pub texture: usize,
    pub wrap: Wrap,
    /// Bump mapping, lighting and environment reflection; `None` for a plain textured surface.
    pub shading: Option<ShadingIn>,
}

/// How a shaded material is lit and bumped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadingIn {
    /// Index into `SceneData::bump_fields`.
    pub bump: Option<usize>,
    pub bump_wrap: Wrap,
    pub frame: FrameKind,
    /// The main direction of `FrameKind::MainDirection` (world space).
    pub main_direction: [f32; 3],
    pub lighting: Lighting,
}

/// A bump map's level 0: offset vectors (f_u, f_v), row-major, powers-of-two sides.
#[derive(Clone, Debug, PartialEq)]
pub struct BumpField {
    pub width: u32,
    pub height: u32,
    pub f: Vec<[f32; 2]>,
}

/// A latitude-longitude environment map: linear RGB radiance, powers-of-two sides.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSource {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<[f32; 3]>,
    /// Lat-long as given, or a cube resampled from it (`EnvMap::of_layout`).
    pub layout: texsim_models::stages::cube::EnvLayout,
}

/// The effect maps already built for this scene, by effects configuration: replays of the same
/// scene with the same `[effects]` widths (bench cells, sweep rows, compare and replay of one
/// model) share them instead of rebuilding the pyramids. Holds the last few configurations.
///
/// The maps (and the materials' chains and constants in them) are the scene's as it was when
/// they were built: change a scene before its first replay, or change a clone, whose cache
/// starts empty.
/// Beside the whole configurations, the pyramids by the keys they are built from
/// (`effects::MapParts`), so that configurations differing elsewhere share them.
#[derive(Debug, Default)]
pub struct MapCache(std::sync::Arc<std::sync::Mutex<MapCacheLists>>);

#[derive(Debug, Default)]
struct MapCacheLists {
    whole: Vec<CachedMaps>,
    parts: crate::effects::MapParts,
}

/// One configuration's maps in the cache.
type CachedMaps = (
    texsim_models::config::EffectsConfig,
    std::sync::Arc<crate::effects::EffectMaps>,
);

/// How many configurations the cache keeps (each holds the scene's pyramids).
const MAP_CACHE_ENTRIES: usize = 4;

impl Clone for MapCache {
    /// An empty cache: a cloned scene may be changed, so it builds its own maps.
    fn clone(&self) -> Self {
        MapCache::default()
    }
}

/// Everything fixed for the whole trace.
#[derive(Clone, Debug)]
pub struct SceneData {
    pub width: u32,
    pub height: u32,
    pub background: [u8; 4],
    pub textures: Vec<Texture>,
    pub materials: Vec<MaterialIn>,
    pub bump_fields: Vec<BumpField>,
    pub environment: Option<EnvSource>,
    /// Effect maps built so far (filled on demand by [`SceneData::effect_maps`]).
    pub maps: MapCache,
}

/// One primitive, in trace order.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PrimitiveIn {
    pub material: u16,
    pub setup: SetupInput,
    /// Shading geometry of the vertices (present when the trace has effects).
    pub geom: Option<[VertexGeom; 3]>,
}

/// One 2×2 quad; `primitive` indexes the primitives received so far.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct QuadIn {
    pub x: u32,
    pub y: u32,
    pub coverage: u8,
    pub primitive: u32,
}

/// Why a scene cannot be simulated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SceneError {
    #[error("material {material} refers to texture {texture}, but there are only {count}")]
    BadTexture {
        material: usize,
        texture: usize,
        count: usize,
    },
    #[error("quad at ({x}, {y}) refers to primitive {primitive}, but only {count} were received")]
    BadPrimitive {
        x: u32,
        y: u32,
        primitive: u32,
        count: usize,
    },
    #[error("primitive {index} uses material {material}, but there are only {count}")]
    BadMaterial {
        index: usize,
        material: u16,
        count: usize,
    },
    #[error("the `{filter}` filter has no fixed-point model; replay it with --reference")]
    NoFixedModel { filter: &'static str },
    #[error("material {material} refers to bump map {bump}, but there are only {count}")]
    BadBump {
        material: usize,
        bump: usize,
        count: usize,
    },
    #[error("primitive {index} uses shaded material {material} but carries no shading geometry")]
    NoGeometry { index: usize, material: u16 },
    #[error("the effect maps could not be built: {0}")]
    Map(#[from] texsim_models::error::MapError),
    #[error("texture {texture} is {needs} but the model has no {decoder} decoder (add it to `sampler.decoders`: --set 'sampler.decoders={with}')")]
    NoDecoder {
        texture: usize,
        needs: String,
        decoder: &'static str,
        /// The model's decoders with the missing ones added, as a TOML array.
        with: String,
    },
    #[error("texture {texture} is {format}: a cache line of {line_bytes} bytes is smaller than its 4x4 block of {block_bytes} bytes (raise timing.layout.block_texels)")]
    LineBelowBlock {
        texture: usize,
        format: &'static str,
        line_bytes: u32,
        block_bytes: u32,
    },
    #[error("quad at ({x}, {y}) lies outside the {width}x{height} frame")]
    OutsideFrame {
        x: u32,
        y: u32,
        width: u32,
        height: u32,
    },
}

impl SceneData {
    /// The effect maps of this scene at the widths of `st`, built once per configuration.
    pub fn effect_maps(
        &self,
        st: &crate::effects::EffectStages,
    ) -> Result<std::sync::Arc<crate::effects::EffectMaps>, SceneError> {
        let mut cache = self.maps.0.lock().unwrap_or_else(|e| e.into_inner());
        let MapCacheLists { whole, parts } = &mut *cache;
        if let Some((_, m)) = whole.iter().find(|(c, _)| *c == st.cfg) {
            return Ok(m.clone());
        }
        let m = std::sync::Arc::new(crate::effects::EffectMaps::build(st, self, parts)?);
        if whole.len() >= MAP_CACHE_ENTRIES {
            whole.remove(0);
        }
        whole.push((st.cfg.clone(), m.clone()));
        Ok(m)
    }

    /// Whether any material is shaded (bump, lighting or environment): the pipeline then
    /// instantiates the effect stages.
    pub fn has_effects(&self) -> bool {
        self.materials.iter().any(|m| m.shading.is_some())
    }

    /// Whether a model with `decoders` can read every texture: a block format needs its
    /// decoder and an sRGB texture the sRGB table.
    pub fn check_decoders(&self, decoders: &[Decoder]) -> Result<(), SceneError> {
        let needed = |t: &Texture| {
            let srgb = t.color_space() == ColorSpace::Srgb;
            t.format
                .decoder()
                .into_iter()
                .chain(srgb.then_some(Decoder::Srgb))
        };
        for (i, t) in self.textures.iter().enumerate() {
            if let Some(d) = needed(t).find(|d| !decoders.contains(d)) {
                let mut with: Vec<Decoder> = decoders.to_vec();
                for d in self.textures.iter().flat_map(needed) {
                    if !with.contains(&d) {
                        with.push(d);
                    }
                }
                let names: Vec<String> = with.iter().map(|d| format!("\"{}\"", d.name())).collect();
                let srgb = t.color_space() == ColorSpace::Srgb;
                return Err(SceneError::NoDecoder {
                    texture: i,
                    needs: format!("{}{}", t.format.name(), if srgb { " sRGB" } else { "" }),
                    decoder: d.name(),
                    with: format!("[{}]", names.join(",")),
                });
            }
        }
        Ok(())
    }

    /// Whether a cache line of `line_bytes` holds whole blocks of every compressed texture.
    pub fn check_line_bytes(&self, line_bytes: u32) -> Result<(), SceneError> {
        for (i, t) in self.textures.iter().enumerate() {
            let (bw, bh) = t.format.block();
            let block_bytes = bw * bh * t.format.bits_per_texel() / 8;
            if t.format.compressed() && line_bytes < block_bytes {
                return Err(SceneError::LineBelowBlock {
                    texture: i,
                    format: t.format.name(),
                    line_bytes,
                    block_bytes,
                });
            }
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<(), SceneError> {
        for (i, m) in self.materials.iter().enumerate() {
            if m.texture >= self.textures.len() {
                return Err(SceneError::BadTexture {
                    material: i,
                    texture: m.texture,
                    count: self.textures.len(),
                });
            }
            if let Some(b) = m.shading.and_then(|s| s.bump) {
                if b >= self.bump_fields.len() {
                    return Err(SceneError::BadBump {
                        material: i,
                        bump: b,
                        count: self.bump_fields.len(),
                    });
                }
            }
        }
        Ok(())
    }
}

/// Anything that consumes a trace's items in order: the fixed pipeline, the float reference,
/// the comparer.
pub trait Sink {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError>;
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError>;
    /// A run of consecutive primitives (one trace chunk); a sink may set them up in parallel
    /// as long as the result is the same as one by one.
    fn primitives(&mut self, ps: &[PrimitiveIn]) -> Result<(), SceneError> {
        for p in ps {
            self.primitive(p)?;
        }
        Ok(())
    }
    /// A run of consecutive quads (one trace chunk); a sink may process it in parallel as long
    /// as the result is the same as quad by quad.
    fn quads(&mut self, qs: &[QuadIn]) -> Result<(), SceneError> {
        for q in qs {
            self.quad(q)?;
        }
        Ok(())
    }
}
