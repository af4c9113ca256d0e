//! The effect stages of a shaded material, chained after the colour filter: barycentric
//! interpolation of the vertex geometry, the local frame, the bump/roughness fetch (with the
//! colour filter's selection rule on the bump map's own size), the perturbed normal and
//! reflection, the environment lookup with the roughness cone, and the radiance.
//!
//! A scene without shaded materials never builds [`EffectMaps`] and never enters this module.
//! A shaded material's stages are its [`Chain`], fixed per material: without a bump map there
//! are no tangent axes, no fetch, no perturbation and no roughness cone (n' = n̂, K = 0);
//! without an environment map no footprint and no lookup (E = 0); without a specular weight no
//! highlight.
//!
//! Timing: all four pixels of a quad need their bump vector (the reflection's quad differences
//! use the helper pixels too), so the quad's bump reads are issued inside the window of its
//! first covered fragment; each covered fragment then issues its colour and environment reads.
//! Every read reaches the cache model; only the attribution of the helpers' bump reads to a
//! fragment is a simplification.

use serde::Serialize;
use std::sync::Arc;

use texsim_models::config::{EffectsConfig, EnvLobe};
use texsim_models::error::KeyError;
use texsim_models::fixed::{from_f32, Format};
use texsim_models::signals::{Saturations, Signal};
use texsim_models::stages::bump::{BumpMap, RoughnessMode};
use texsim_models::stages::envmap::{EnvMap, EnvUnit};
use texsim_models::stages::fetch::Levels;
use texsim_models::stages::filter::FilterUnits;
use texsim_models::stages::frame::{FrameUnit, GeomUnit, MainDirection};
use texsim_models::stages::highlight::HighlightUnit;
use texsim_models::stages::lobe::LobeWeights;
use texsim_models::stages::lod::TexDims;
use texsim_models::stages::mixture::{BumpGroups, EnvMixture};
use texsim_models::stages::radiance::{DisplayUnit, MaterialLight, RadianceUnit};
use texsim_models::stages::roughness::RoughnessConfig;
use texsim_models::stages::sampler::{SampleWork, Work};
use texsim_models::stages::setup::SetupInput;
use texsim_models::stages::surface::SurfaceUnit;
use texsim_models::tally::Largest;
use texsim_models::units::hdr::EnvEncoding;
use texsim_models::units::vector;

use crate::scene::{PrimitiveIn, SceneData, SceneError};
use crate::timing::Timer;

/// The effect units of one model.
#[derive(Clone, Debug)]
pub struct EffectStages {
    pub cfg: EffectsConfig,
    pub geom: GeomUnit,
    pub frame: FrameUnit,
    pub surface: SurfaceUnit,
    pub env: EnvUnit,
    /// The environment lookup's own selection and probe loop (`effects.env_filter`,
    /// `effects.env_max_probes`); `None`: the colour filter's (the default).
    pub env_filter: Option<FilterUnits>,
    pub highlight: HighlightUnit,
    pub radiance: RadianceUnit,
    pub display: DisplayUnit,
    /// The mixture lobe's probe groups and average (`effects.env_lobe = "mixture"`); `None`:
    /// the single lobe (the default).
    pub mixture: Option<(BumpGroups, EnvMixture)>,
}

impl EffectStages {
    pub fn new(cfg: &texsim_models::config::ModelConfig) -> Result<Self, KeyError> {
        let e = &cfg.effects;
        Ok(EffectStages {
            cfg: e.clone(),
            geom: GeomUnit::new(e),
            frame: FrameUnit::new(e, cfg.interp.uv),
            surface: SurfaceUnit::new(e),
            env: EnvUnit::new(cfg)?,
            env_filter: match e.env_filter_config(&cfg.filter) {
                Some(filter) => {
                    let env_cfg = texsim_models::config::ModelConfig {
                        filter,
                        ..cfg.clone()
                    };
                    Some(FilterUnits::new(&env_cfg).map_err(|e| e.within("effects.env_filter"))?)
                }
                None => None,
            },
            highlight: HighlightUnit::new(e),
            radiance: RadianceUnit::new(e, cfg.sampler.color),
            display: DisplayUnit::new(e.radiance, cfg.output.encoding),
            mixture: (e.env_lobe == EnvLobe::Mixture).then(|| {
                let lookups = e.env_mixture_lookups;
                (
                    BumpGroups {
                        lookups,
                        cfg: e.roughness,
                    },
                    EnvMixture {
                        lookups,
                        texel: e.env_texel,
                    },
                )
            }),
        })
    }
}

/// Counters of the effect stages. The stats list a stage's counters only when it ran (see the
/// `Serialize` impl): an unbumped chain has no frames and no bump fetch, a scene without an
/// environment map no environment fetch.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EffectsCounters {
    /// Fragments shaded (covered pixels of shaded materials).
    pub fragments: u64,
    /// Pixels whose tangent frame was built (covered and helper pixels of bumped chains).
    pub frames: u64,
    /// Main-direction frames that fell back at a pole.
    pub frame_fallbacks: u64,
    /// Reads of the bump/roughness pyramid.
    pub bump: SampleWork,
    /// Reads of the environment map.
    pub env: SampleWork,
    /// Bytes per bump texel in the model's roughness format.
    pub bump_texel_bytes: Largest<u32>,
    /// Bytes per environment texel.
    pub env_texel_bytes: Largest<u32>,
}

impl EffectsCounters {
    pub fn is_empty(&self) -> bool {
        self.fragments == 0 && self.frames == 0
    }
}

impl Serialize for EffectsCounters {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let frames = self.frames > 0;
        let bump = self.bump != SampleWork::default();
        let env = self.env != SampleWork::default();
        let (bump_bytes, env_bytes) = (self.bump_texel_bytes.0 > 0, self.env_texel_bytes.0 > 0);
        let n = [true, frames, frames, bump, env, bump_bytes, env_bytes]
            .iter()
            .filter(|&&x| x)
            .count();
        let mut st = s.serialize_struct("EffectsCounters", n)?;
        st.serialize_field("fragments", &self.fragments)?;
        if frames {
            st.serialize_field("frames", &self.frames)?;
            st.serialize_field("frame_fallbacks", &self.frame_fallbacks)?;
        }
        if bump {
            st.serialize_field("bump", &self.bump)?;
        }
        if env {
            st.serialize_field("env", &self.env)?;
        }
        if bump_bytes {
            st.serialize_field("bump_texel_bytes", &self.bump_texel_bytes)?;
        }
        if env_bytes {
            st.serialize_field("env_texel_bytes", &self.env_texel_bytes)?;
        }
        st.end()
    }
}

texsim_models::merge_fields!(EffectsCounters {
    fragments,
    frames,
    frame_fallbacks,
    bump,
    env,
    bump_texel_bytes,
    env_texel_bytes,
});

/// The effect stages of one shaded material's chain, decided once per material from the scene
/// before any fragment. The pipelines run a quad through a chain monomorphised over these flags
/// (`with_chain!` in `run.rs`), so a stage the material does not use is not in its code at all.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Chain {
    /// A bump map: the tangent axes, the bump/roughness fetch, the perturbed normal and its
    /// derivatives, and the roughness cone in the environment footprint. Without it the surface
    /// is the interpolated normal itself (`ShadeUnit::surface_unbumped_fixed`).
    pub bump: bool,
    /// An environment map: the reflection's footprint and the environment fetch.
    pub env: bool,
    /// A highlight (a specular weight and a light).
    pub highlight: bool,
}

impl Chain {
    pub fn of(scene: &SceneData, sh: &crate::scene::ShadingIn) -> Self {
        Chain {
            bump: sh.bump.is_some(),
            env: scene.environment.is_some(),
            highlight: sh.lighting.has_highlight(),
        }
    }
}

/// A shaded material's constants in both systems (its lighting and main direction), and its
/// chain.
#[derive(Clone, Copy, Debug, Default)]
pub struct MaterialConsts {
    pub light: MaterialLight,
    pub main: MainDirection,
    pub chain: Chain,
}

/// The maps of one scene at one model's widths (built once per replay).
#[derive(Clone, Debug)]
pub struct EffectMaps {
    /// Shared with other configurations' maps that the same keys build (`MapParts`).
    pub bumps: Arc<Vec<BumpMap>>,
    pub env: Option<Arc<EnvMap>>,
    pub materials: Vec<MaterialConsts>,
    /// Saturations while the maps and constants were built.
    pub build: Saturations,
}

impl EffectMaps {
    /// Whether any material's chain fetches from a bump map.
    pub fn uses_bump(&self) -> bool {
        self.materials.iter().any(|m| m.chain.bump)
    }
}

impl EffectMaps {
    /// Register the maps with the cycle model (after the colour textures: the bump maps, then
    /// the environment) and note the texel sizes of the maps the chains read.
    pub(crate) fn register(
        &self,
        cfg: &EffectsConfig,
        timer: &mut impl Timer,
        counters: &mut EffectsCounters,
    ) {
        let levels = |m: &dyn Levels, n: u32| (0..n).map(|l| m.level_size(l)).collect::<Vec<_>>();
        let bump_bytes = cfg.roughness_mode.texel_bytes(&cfg.roughness);
        for b in self.bumps.iter() {
            timer.add_map(&levels(b, b.level_count()), bump_bytes);
        }
        if let Some(e) = &self.env {
            timer.add_map(&e.memory_levels(), env_texel_bytes(cfg));
        }
        if self.uses_bump() {
            counters.bump_texel_bytes = Largest(bump_bytes);
        }
        if self.env.is_some() {
            counters.env_texel_bytes = Largest(env_texel_bytes(cfg));
        }
    }
}

/// A radiance as texel-unit levels (× 255) with alpha 255, for the unrounded colour buffers.
#[inline]
pub(crate) fn radiance_levels(l: &[f64; 3]) -> [f64; 4] {
    [l[0] * 255.0, l[1] * 255.0, l[2] * 255.0, 255.0]
}

/// Bytes of one environment texel: three channels of the texel format (`fixed`), 4 (`rgb9e5`)
/// or 6 (`fp16`).
pub fn env_texel_bytes(cfg: &EffectsConfig) -> u32 {
    cfg.env_encoding.texel_bits(&cfg.env_texel).div_ceil(8)
}

/// What the scene's bump pyramids are built from: exactly `BumpMap::new`'s arguments besides
/// the scene's fields.
type BumpKey = (RoughnessMode, RoughnessConfig);
/// What the environment map is built from: `EnvMap::of_layout`'s arguments besides the
/// scene's radiance, and the lobe weights it carries.
type EnvKey = (Format, EnvEncoding, Option<LobeWeights>);

/// The scene's pyramids already built, by the keys they are built from: configurations that
/// differ only in keys the maps do not read (a cone scale, the mixture's lookups, a shading
/// width) share them, so an effects sweep builds each pyramid once. Holds the last few of each.
#[derive(Debug, Default)]
pub struct MapParts {
    bumps: Vec<(BumpKey, Arc<Vec<BumpMap>>)>,
    envs: Vec<(EnvKey, Arc<EnvMap>)>,
}

/// How many of each the parts keep (each holds a scene's pyramids).
const PART_ENTRIES: usize = 4;

/// The cached value of `key`, or `make`'s, kept (the oldest dropped beyond PART_ENTRIES).
fn cached<K: PartialEq, V>(
    list: &mut Vec<(K, Arc<V>)>,
    key: K,
    make: impl FnOnce() -> Result<V, SceneError>,
) -> Result<Arc<V>, SceneError> {
    if let Some((_, v)) = list.iter().find(|(k, _)| *k == key) {
        return Ok(v.clone());
    }
    let v = Arc::new(make()?);
    if list.len() >= PART_ENTRIES {
        list.remove(0);
    }
    list.push((key, v.clone()));
    Ok(v)
}

impl EffectMaps {
    /// The maps of `st`'s configuration for `scene`, the pyramids taken from `parts` where
    /// they were built before.
    pub fn build(
        st: &EffectStages,
        scene: &SceneData,
        parts: &mut MapParts,
    ) -> Result<Self, SceneError> {
        let mut build = Saturations::default();
        let cfg = &st.cfg;
        let bumps = cached(
            &mut parts.bumps,
            (cfg.roughness_mode, cfg.roughness),
            || {
                scene
                    .bump_fields
                    .iter()
                    .map(|b| {
                        BumpMap::new(b.width, b.height, &b.f, cfg.roughness_mode, &cfg.roughness)
                            .map_err(SceneError::Map)
                    })
                    .collect()
            },
        )?;
        for b in bumps.iter() {
            *build.slot(Signal::BumpBlend) += b.build_saturations;
        }
        let env = match &scene.environment {
            Some(e) => {
                let (texel, encoding) = (cfg.env_texel, cfg.env_encoding);
                let lobe = LobeWeights::of(cfg);
                let m = cached(&mut parts.envs, (texel, encoding, lobe.clone()), || {
                    Ok(
                        EnvMap::of_layout(e.width, e.height, &e.rgb, &texel, encoding, e.layout)
                            .map_err(SceneError::Map)?
                            .with_lobe(lobe),
                    )
                })?;
                *build.slot(Signal::EnvTexel) += m.build_saturations;
                Some(m)
            }
            None => None,
        };
        let materials = scene
            .materials
            .iter()
            .map(|m| match &m.shading {
                Some(s) => {
                    let light = st.radiance.material_light(&s.lighting, &mut build);
                    let vf = &st.cfg.vector;
                    let md = s
                        .main_direction
                        .map(|c| from_f32(vf, c, build.slot(Signal::FrameVector)) as i128);
                    let fixed = vector::normalize(md, vf, build.slot(Signal::FrameVector))
                        .unwrap_or([0; 3]);
                    MaterialConsts {
                        light,
                        main: MainDirection {
                            fixed,
                            float: s.main_direction.map(|x| x as f64),
                            dequantized: fixed.map(|x| vf.to_f64(x)),
                        },
                        chain: Chain::of(scene, s),
                    }
                }
                None => MaterialConsts::default(),
            })
            .collect();
        Ok(EffectMaps {
            bumps,
            env,
            materials,
            build,
        })
    }
}

/// The barycentric setup input of a primitive: its clip positions with (b1, b2) as texture
/// coordinates, so the setup and interpolation units deliver perspective-correct barycentrics.
pub fn bary_input(p: &PrimitiveIn) -> SetupInput {
    SetupInput {
        clip: p.setup.clip,
        uv: [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
    }
}

/// Reports reads both to the timer and to a per-map counter.
pub(crate) struct Tee<'a, W: Work> {
    pub inner: &'a mut W,
    pub count: &'a mut SampleWork,
}

impl<W: Work> Work for Tee<'_, W> {
    #[inline]
    fn probe(&mut self) {
        self.inner.probe();
        self.count.probe();
    }
    #[inline]
    fn bilinear(&mut self, level: u32, x: [u32; 2], y: [u32; 2]) {
        self.inner.bilinear(level, x, y);
        self.count.bilinear(level, x, y);
    }
}

/// The size of an effect map as the selection stages need it.
pub(crate) fn map_dims(size: (u32, u32), levels: u32) -> TexDims {
    TexDims {
        width: size.0,
        height: size.1,
        levels,
    }
}
