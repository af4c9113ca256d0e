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
use texsim_models::config::EffectsConfig;
use texsim_models::fixed::from_f32;
use texsim_models::signals::{Saturations, Signal};
use texsim_models::stages::bump::BumpMap;
use texsim_models::stages::envmap::{EnvIn, EnvMap, EnvUnit};
use texsim_models::stages::frame::{FrameUnit, LocalFrame, PrimGeom};
use texsim_models::stages::roughness::RoughTexel;
use texsim_models::stages::sampler::{SampleWork, Work};
use texsim_models::stages::setup::{Planes, SetupInput};
use texsim_models::stages::shade::{self, LightingFixed, ShadeUnit};
use texsim_models::units::vector::{self, IVec3};

use crate::scene::{PrimitiveIn, SceneData, SceneError};

/// The effect units of one model.
#[derive(Clone, Debug)]
pub struct EffectStages {
    pub cfg: EffectsConfig,
    pub frame: FrameUnit,
    pub shade: ShadeUnit,
    pub env: EnvUnit,
}

impl EffectStages {
    pub fn new(cfg: &texsim_models::config::ModelConfig) -> Result<Self, String> {
        Ok(EffectStages {
            cfg: cfg.effects.clone(),
            frame: FrameUnit::new(&cfg.effects, cfg.interp.uv),
            shade: ShadeUnit::new(&cfg.effects, cfg.sampler.color),
            env: EnvUnit::new(cfg)?,
        })
    }

    /// The float twin's pole threshold on |m̂ × n̂|² (the fixed raw value's meaning).
    pub fn pole_threshold(&self) -> f64 {
        self.cfg.pole_threshold_raw as f64 * (-2.0 * self.cfg.vector.frac_bits as f64).exp2()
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
    pub bump_texel_bytes: u32,
    /// Bytes per environment texel.
    pub env_texel_bytes: u32,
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
        let (bump_bytes, env_bytes) = (self.bump_texel_bytes > 0, self.env_texel_bytes > 0);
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

impl std::ops::AddAssign<&EffectsCounters> for EffectsCounters {
    fn add_assign(&mut self, o: &EffectsCounters) {
        self.fragments += o.fragments;
        self.frames += o.frames;
        self.frame_fallbacks += o.frame_fallbacks;
        self.bump += o.bump;
        self.env += o.env;
        self.bump_texel_bytes = self.bump_texel_bytes.max(o.bump_texel_bytes);
        self.env_texel_bytes = self.env_texel_bytes.max(o.env_texel_bytes);
    }
}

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

/// Per-material constants of the fixed twin, and the material's chain (both twins).
#[derive(Clone, Copy, Debug, Default)]
pub struct MaterialFixed {
    pub lighting: LightingFixed,
    pub main_direction: IVec3,
    pub chain: Chain,
}

/// The maps of one scene at one model's widths (built once per replay).
#[derive(Clone, Debug)]
pub struct EffectMaps {
    pub bumps: Vec<BumpMap>,
    pub env: Option<EnvMap>,
    pub materials: Vec<MaterialFixed>,
    /// Saturations while the maps and constants were built.
    pub build: Saturations,
}

impl EffectMaps {
    /// Whether any material's chain fetches from a bump map.
    pub fn uses_bump(&self) -> bool {
        self.materials.iter().any(|m| m.chain.bump)
    }
}

/// Bytes of one environment texel: three channels of the texel format.
pub fn env_texel_bytes(cfg: &EffectsConfig) -> u32 {
    (3 * cfg.env_texel.total_bits()).div_ceil(8)
}

impl EffectMaps {
    pub fn build(st: &EffectStages, scene: &SceneData) -> Result<Self, SceneError> {
        let mut build = Saturations::default();
        let bumps = scene
            .bump_fields
            .iter()
            .map(|b| {
                BumpMap::new(
                    b.width,
                    b.height,
                    &b.f,
                    st.cfg.roughness_mode,
                    &st.cfg.roughness,
                )
                .map_err(SceneError::Effects)
            })
            .collect::<Result<Vec<_>, _>>()?;
        for b in &bumps {
            *build.slot(Signal::BumpBlend) += b.build_saturations;
        }
        let env = match &scene.environment {
            Some(e) => {
                let m = EnvMap::new(e.width, e.height, &e.rgb, &st.cfg.env_texel)
                    .map_err(SceneError::Effects)?;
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
                    let lighting = st.shade.lighting_fixed(&s.lighting, &mut build);
                    let vf = &st.cfg.vector;
                    let md = s
                        .main_direction
                        .map(|c| from_f32(vf, c, build.slot(Signal::FrameVector)) as i128);
                    MaterialFixed {
                        lighting,
                        main_direction: vector::normalize(md, vf, build.slot(Signal::FrameVector))
                            .unwrap_or([0; 3]),
                        chain: Chain::of(scene, s),
                    }
                }
                None => MaterialFixed::default(),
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

/// What a shaded primitive keeps after setup.
#[derive(Clone, Debug, Default)]
pub struct ShadedPrim<T> {
    pub bary: Planes<T>,
    pub geom: PrimGeom<T>,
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

/// The float display mapping shared by both twins: linear radiance × 255, clamped.
#[inline]
pub fn radiance_to_rgba8_f64(l: &[f64; 3]) -> [u8; 4] {
    let c = |x: f64| (x * 255.0).round().clamp(0.0, 255.0) as u8;
    [c(l[0]), c(l[1]), c(l[2]), 255]
}

/// The fixed display mapping: radiance raw · 255, rounded half-even, clamped to 0..=255 (a
/// display clamp, not a format overflow: the radiance itself is kept and reported).
#[inline]
pub fn radiance_to_rgba8_fixed(l: &[i64; 3], radiance: &texsim_models::fixed::Format) -> [u8; 4] {
    let f = radiance.frac_bits;
    let c = |x: i64| {
        let v = texsim_models::fixed::round_shift(
            x as i128 * 255,
            f,
            texsim_models::fixed::Rounding::HalfEven,
        );
        v.clamp(0, 255) as u8
    };
    [c(l[0]), c(l[1]), c(l[2]), 255]
}

/// One pixel's frame, bump texel and surface (fixed).
#[derive(Clone, Copy, Debug, Default)]
pub struct PixelFixed {
    pub frame: LocalFrame<i64>,
    pub bump: RoughTexel<i64>,
    pub surface: shade::Surface<i64>,
}

/// One pixel's frame, bump texel and surface (float).
#[derive(Clone, Copy, Debug, Default)]
pub struct PixelFloat {
    pub frame: LocalFrame<f64>,
    pub bump: RoughTexel<f64>,
    pub surface: shade::Surface<f64>,
}

/// The environment lookup inputs of a quad.
pub fn env_inputs<T: Copy>(
    px: &[shade::Surface<T>; 4],
    k: [texsim_models::stages::roughness::Cov<T>; 4],
) -> [EnvIn<T>; 4] {
    [0, 1, 2, 3].map(|i| EnvIn {
        r: px[i].r,
        a: px[i].dr_du,
        b: px[i].dr_dv,
        k: k[i],
    })
}
