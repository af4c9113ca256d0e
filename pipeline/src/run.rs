//! The replay loop: primitives through setup, quads through interpolation, then the texture
//! filter and output, in the fixed-point model or in the float reference.
//!
//! The chain is chosen once per trace, outside the per-fragment loop: [`fixed_replay`] and
//! [`float_replay`] match the model's filter kind once and return a pipeline monomorphised over
//! a [`Filter`] (trilinear, anisotropic probe loop, or EWA for the float reference), so a stage
//! the chain does not contain costs nothing per fragment. The per-fragment path allocates
//! nothing.

use texsim_models::config::{FilterKind, ModelConfig, TimingConfig};
use texsim_models::signals::Saturations;
use texsim_models::stages::aniso::{AnisoOut, AnisoUnit};
use texsim_models::stages::ewa::ewa_sample;
use texsim_models::stages::interp::{FragmentUv, InterpUnit, QUAD_PIXELS};
use texsim_models::stages::lod::{LodOut, LodUnit, TexDims};
use texsim_models::stages::output::{output_float, OutputUnit};
use texsim_models::stages::probe::{float_probes, ProbeUnit};
use texsim_models::stages::sampler::{float_sample, SamplerUnit, Work, Wrap};
use texsim_models::stages::setup::{Planes, SetupUnit};
use texsim_models::texture::Texture;

use rayon::prelude::*;

use crate::counters::Counters;
use crate::effects::{
    bary_input, env_inputs, radiance_to_rgba8_f64, radiance_to_rgba8_fixed, Chain, EffectMaps,
    EffectStages, PixelFixed, PixelFloat, ShadedPrim, Tee,
};
use crate::frame::Frame;
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};
use crate::timing::{CycleModel, NoTiming, Timer, TimingReport};
use texsim_models::stages::frame::FrameUnit;
use texsim_models::stages::roughness::RoughTexel;
use texsim_models::stages::shade::{
    highlight_f64, radiance_f64, surface_f64, surface_unbumped_f64,
};

/// The built stage units of one model for one frame size.
#[derive(Clone, Debug)]
pub struct Stages {
    pub setup: SetupUnit,
    pub interp: InterpUnit,
    pub lod: LodUnit,
    pub sampler: SamplerUnit,
    pub aniso: AnisoUnit,
    pub probe: ProbeUnit,
    pub output: OutputUnit,
    pub filter: texsim_models::config::FilterConfig,
    pub effects: EffectStages,
}

impl Stages {
    pub fn new(cfg: &ModelConfig, width: u32, height: u32) -> Result<Self, String> {
        // The units rely on validated widths (e.g. fraction bits ≤ 62 for their roundings).
        cfg.validate()
            .map_err(|(key, msg)| format!("model `{}`: key `{key}`: {msg}", cfg.name))?;
        Ok(Stages {
            setup: SetupUnit::new(&cfg.setup, width, height)?,
            interp: InterpUnit::new(&cfg.interp, &cfg.setup)?,
            lod: LodUnit::new(&cfg.lod, cfg.interp.deriv)?,
            sampler: SamplerUnit::new(&cfg.sampler, cfg.interp.uv, cfg.lod.lambda.frac_bits),
            aniso: AnisoUnit::new(cfg)?,
            probe: ProbeUnit::new(cfg),
            output: OutputUnit::new(&cfg.output, &cfg.sampler.color),
            filter: cfg.filter.clone(),
            effects: EffectStages::new(cfg)?,
        })
    }
}

/// Calls `$f::<$g.., BUMP, ENV, HIGHLIGHT>($args..)` with a material's [`Chain`] flags as
/// constants: one match per quad on the material's chain, none per fragment or stage.
macro_rules! with_chain {
    ($chain:expr, $f:ident::<$($g:ty),*>($($arg:expr),* $(,)?)) => {{
        let chain: Chain = $chain;
        match (chain.bump, chain.env, chain.highlight) {
            (false, false, false) => $f::<$($g,)* false, false, false>($($arg),*),
            (false, false, true) => $f::<$($g,)* false, false, true>($($arg),*),
            (false, true, false) => $f::<$($g,)* false, true, false>($($arg),*),
            (false, true, true) => $f::<$($g,)* false, true, true>($($arg),*),
            (true, false, false) => $f::<$($g,)* true, false, false>($($arg),*),
            (true, false, true) => $f::<$($g,)* true, false, true>($($arg),*),
            (true, true, false) => $f::<$($g,)* true, true, false>($($arg),*),
            (true, true, true) => $f::<$($g,)* true, true, true>($($arg),*),
        }
    }};
}

/// Texture dimensions as the LOD stages need them.
pub fn tex_dims(t: &Texture) -> TexDims {
    TexDims {
        width: t.width(),
        height: t.height(),
        levels: t.level_count(),
    }
}

/// One texture filter: MIP selection plus sampling, in both number systems. Implementations
/// are zero-sized; the pipeline is generic over them. The fixed kernel reports its texel reads
/// to `work` (counted in functional mode, turned into cache accesses in cycle mode).
pub trait Filter {
    /// The selection alone (levels, probes, step) for a map of size `dims`: the bump and
    /// environment fetches use the colour filter's rule on their own maps.
    fn select_fixed(
        st: &Stages,
        f: &FragmentUv<i64>,
        dims: TexDims,
        sat: &mut Saturations,
    ) -> AnisoOut<i64>;
    fn select_float(st: &Stages, f: &FragmentUv<f64>, dims: TexDims) -> AnisoOut<f64>;
    fn fixed<W: Work>(
        st: &Stages,
        tex: &Texture,
        wrap: Wrap,
        f: &FragmentUv<i64>,
        dims: TexDims,
        c: &mut Counters,
        work: &mut W,
    ) -> [i64; 4];
    fn float(
        st: &Stages,
        tex: &Texture,
        wrap: Wrap,
        f: &FragmentUv<f64>,
        dims: TexDims,
        c: &mut Counters,
    ) -> [f64; 4];
}

/// Isotropic trilinear: the LOD stage, then one trilinear probe.
pub struct Trilinear;
/// Footprint assembly or EXT: the anisotropic selection, then the probe loop.
pub struct Anisotropic;
/// EWA: float reference only.
pub struct Ewa;

/// A one-probe selection from a LOD.
fn single<T: Default>(lod: LodOut<T>) -> AnisoOut<T> {
    AnisoOut {
        lod,
        probes: 1,
        half_step: [T::default(), T::default()],
    }
}

impl Filter for Trilinear {
    #[inline]
    fn select_fixed(
        st: &Stages,
        f: &FragmentUv<i64>,
        dims: TexDims,
        sat: &mut Saturations,
    ) -> AnisoOut<i64> {
        single(st.lod.run_fixed(f, dims, sat))
    }

    #[inline]
    fn select_float(st: &Stages, f: &FragmentUv<f64>, dims: TexDims) -> AnisoOut<f64> {
        single(st.lod.run_float(f, dims))
    }

    #[inline]
    fn fixed<W: Work>(
        st: &Stages,
        tex: &Texture,
        wrap: Wrap,
        f: &FragmentUv<i64>,
        dims: TexDims,
        c: &mut Counters,
        work: &mut W,
    ) -> [i64; 4] {
        let lod = st.lod.run_fixed(f, dims, &mut c.saturations);
        c.lod.single_level += (lod.frac == 0) as u64;
        c.sampler.probe_histogram.record(1);
        st.sampler
            .run_fixed(tex, wrap, f.u, f.v, &lod, &mut c.saturations, work)
    }

    #[inline]
    fn float(
        st: &Stages,
        tex: &Texture,
        wrap: Wrap,
        f: &FragmentUv<f64>,
        dims: TexDims,
        c: &mut Counters,
    ) -> [f64; 4] {
        let lod = st.lod.run_float(f, dims);
        c.lod.single_level += (lod.frac == 0.0) as u64;
        c.sampler.work.charge_trilinear(lod.frac != 0.0, 1);
        c.sampler.probe_histogram.record(1);
        float_sample(tex, wrap, f.u, f.v, &lod)
    }
}

impl Filter for Anisotropic {
    #[inline]
    fn select_fixed(
        st: &Stages,
        f: &FragmentUv<i64>,
        dims: TexDims,
        sat: &mut Saturations,
    ) -> AnisoOut<i64> {
        st.aniso.run_fixed(f, dims, sat)
    }

    #[inline]
    fn select_float(st: &Stages, f: &FragmentUv<f64>, dims: TexDims) -> AnisoOut<f64> {
        st.aniso.run_float(f, dims)
    }

    #[inline]
    fn fixed<W: Work>(
        st: &Stages,
        tex: &Texture,
        wrap: Wrap,
        f: &FragmentUv<i64>,
        dims: TexDims,
        c: &mut Counters,
        work: &mut W,
    ) -> [i64; 4] {
        let sel = st.aniso.run_fixed(f, dims, &mut c.saturations);
        c.lod.single_level += (sel.lod.frac == 0) as u64;
        c.sampler.probe_histogram.record(sel.probes as u64);
        st.probe
            .run_fixed(tex, wrap, f.u, f.v, &sel, &mut c.saturations, work)
    }

    #[inline]
    fn float(
        st: &Stages,
        tex: &Texture,
        wrap: Wrap,
        f: &FragmentUv<f64>,
        dims: TexDims,
        c: &mut Counters,
    ) -> [f64; 4] {
        let sel = st.aniso.run_float(f, dims);
        c.lod.single_level += (sel.lod.frac == 0.0) as u64;
        c.sampler.probe_histogram.record(sel.probes as u64);
        c.sampler
            .work
            .charge_trilinear(sel.lod.frac != 0.0, sel.probes as u64);
        float_probes(st.filter.kind, tex, wrap, f.u, f.v, &sel)
    }
}

impl Filter for Ewa {
    fn select_fixed(
        _: &Stages,
        _: &FragmentUv<i64>,
        _: TexDims,
        _: &mut Saturations,
    ) -> AnisoOut<i64> {
        unreachable!("fixed_replay refuses EWA before any fragment")
    }

    /// EWA filters the colour texture only; bump and environment maps use trilinear selection
    /// (an EWA over roughness texels would need the law-of-total-covariance blend with Gaussian
    /// weights, which the reference does not model).
    fn select_float(st: &Stages, f: &FragmentUv<f64>, dims: TexDims) -> AnisoOut<f64> {
        single(st.lod.run_float(f, dims))
    }

    fn fixed<W: Work>(
        _: &Stages,
        _: &Texture,
        _: Wrap,
        _: &FragmentUv<i64>,
        _: TexDims,
        _: &mut Counters,
        _: &mut W,
    ) -> [i64; 4] {
        unreachable!("fixed_replay refuses EWA before any fragment")
    }

    #[inline]
    fn float(
        st: &Stages,
        tex: &Texture,
        wrap: Wrap,
        f: &FragmentUv<f64>,
        _: TexDims,
        _: &mut Counters,
    ) -> [f64; 4] {
        ewa_sample(tex, wrap, f, st.filter.ewa_max_anisotropy)
    }
}

/// Shared checks of incoming items, so every pipeline refuses the same inputs.
pub(crate) fn check_primitive(
    scene: &SceneData,
    index: usize,
    p: &PrimitiveIn,
) -> Result<(), SceneError> {
    if p.material as usize >= scene.materials.len() {
        return Err(SceneError::BadMaterial {
            index,
            material: p.material,
            count: scene.materials.len(),
        });
    }
    if scene.materials[p.material as usize].shading.is_some() && p.geom.is_none() {
        return Err(SceneError::NoGeometry {
            index,
            material: p.material,
        });
    }
    Ok(())
}

pub(crate) fn check_quad(scene: &SceneData, prims: usize, q: &QuadIn) -> Result<(), SceneError> {
    if q.primitive as usize >= prims {
        return Err(SceneError::BadPrimitive {
            x: q.x,
            y: q.y,
            primitive: q.primitive,
            count: prims,
        });
    }
    if q.x >= scene.width || q.y >= scene.height {
        return Err(SceneError::OutsideFrame {
            x: q.x,
            y: q.y,
            width: scene.width,
            height: scene.height,
        });
    }
    Ok(())
}

/// Covered pixels of a quad that lie inside the frame.
#[inline]
pub(crate) fn covered(scene: &SceneData, q: &QuadIn, k: usize) -> Option<(u32, u32)> {
    let (ix, iy) = QUAD_PIXELS[k];
    let (x, y) = (q.x + ix, q.y + iy);
    (q.coverage >> k & 1 == 1 && x < scene.width && y < scene.height).then_some((x, y))
}

/// What a replay produces.
pub struct ReplayResult {
    pub frame: Frame,
    pub counters: Counters,
    /// Unrounded colours (texel units): the float reference's always, and the fixed model's
    /// radiance · 255 when the scene has shaded materials (the display image clamps it).
    pub color: Option<Vec<[f64; 4]>>,
    /// The cycle model's counters, in timing mode.
    pub timing: Option<TimingReport>,
}

/// A pipeline that consumes a trace and yields its result.
pub trait Replay: Sink {
    fn finish(self: Box<Self>) -> ReplayResult;
}

/// The fixed-point texture unit for the model's filter, chosen once: functional (no timing).
pub fn fixed_replay<'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
) -> Result<Box<dyn Replay + 'a>, SceneError> {
    Ok(match stages.filter.kind {
        FilterKind::Trilinear => Box::new(FixedPipeline::<Trilinear, NoTiming>::new(
            stages,
            scene,
            NoTiming::default(),
        )?),
        FilterKind::Footprint | FilterKind::Ext => Box::new(
            FixedPipeline::<Anisotropic, NoTiming>::new(stages, scene, NoTiming::default())?,
        ),
        FilterKind::Ewa => return Err(SceneError::NoFixedModel { filter: "ewa" }),
    })
}

/// The fixed-point texture unit with the cycle model (the same image, plus timing counters).
pub fn timed_replay<'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
    timing: &TimingConfig,
) -> Result<Box<dyn Replay + 'a>, SceneError> {
    let model = CycleModel::new(timing, &scene.textures);
    Ok(match stages.filter.kind {
        FilterKind::Trilinear => Box::new(FixedPipeline::<Trilinear, CycleModel>::new(
            stages, scene, model,
        )?),
        FilterKind::Footprint | FilterKind::Ext => Box::new(FixedPipeline::<
            Anisotropic,
            CycleModel,
        >::new(stages, scene, model)?),
        FilterKind::Ewa => return Err(SceneError::NoFixedModel { filter: "ewa" }),
    })
}

/// The float reference for the model's filter, chosen once.
pub fn float_replay<'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
) -> Result<Box<dyn Replay + 'a>, SceneError> {
    Ok(match stages.filter.kind {
        FilterKind::Trilinear => Box::new(FloatPipeline::<Trilinear>::new(stages, scene)?),
        FilterKind::Footprint | FilterKind::Ext => {
            Box::new(FloatPipeline::<Anisotropic>::new(stages, scene)?)
        }
        FilterKind::Ewa => Box::new(FloatPipeline::<Ewa>::new(stages, scene)?),
    })
}

/// A primitive after setup.
#[derive(Clone, Debug)]
pub struct PrimState<T> {
    pub planes: Planes<T>,
    pub material: u16,
    /// Barycentric planes and vertex geometry of a shaded material.
    pub shaded: Option<ShadedPrim<T>>,
}

/// Timer/layout index of bump map `b` and of the environment map: after the colour textures.
fn bump_map_id(scene: &SceneData, b: usize) -> usize {
    scene.textures.len() + b
}
fn env_map_id(scene: &SceneData) -> usize {
    scene.textures.len() + scene.bump_fields.len()
}

/// Map sizes per level, for the cycle model's layout.
fn level_sizes<L: texsim_models::stages::fetch::Levels>(m: &L, levels: u32) -> Vec<(u32, u32)> {
    (0..levels).map(|l| m.level_size(l)).collect()
}

/// The fixed-point texture unit, generic over its filter and its timer (functional or cycle).
pub struct FixedPipeline<'a, F: Filter, T: Timer> {
    pub stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    prims: Vec<PrimState<i64>>,
    pub frame: Frame,
    /// Unclamped radiance · 255 of shaded pixels (reports only), when the scene has effects.
    radiance: Option<Vec<[f64; 4]>>,
    scratch: Vec<(u64, RoughTexel<i64>)>,
    pub counters: Counters,
    pub timer: T,
    _filter: std::marker::PhantomData<F>,
}

impl<'a, F: Filter, T: Timer> FixedPipeline<'a, F, T> {
    pub fn new(stages: &'a Stages, scene: &'a SceneData, mut timer: T) -> Result<Self, SceneError> {
        scene.validate()?;
        let mut counters = Counters::default();
        let maps = if scene.has_effects() {
            let m = scene.effect_maps(&stages.effects)?;
            counters.saturations += &m.build;
            let cfg = &stages.effects.cfg;
            let bump_bytes = cfg.roughness_mode.texel_bytes(&cfg.roughness);
            for b in &m.bumps {
                timer.add_map(&level_sizes(b, b.level_count()), bump_bytes);
            }
            if let Some(e) = &m.env {
                timer.add_map(
                    &level_sizes(e, e.level_count()),
                    crate::effects::env_texel_bytes(cfg),
                );
            }
            // The texel sizes of the maps the chains read (listed only for those).
            if m.uses_bump() {
                counters.effects.bump_texel_bytes = bump_bytes;
            }
            if m.env.is_some() {
                counters.effects.env_texel_bytes = crate::effects::env_texel_bytes(cfg);
            }
            Some(m)
        } else {
            None
        };
        let n = scene.width as usize * scene.height as usize;
        let bg = scene.background.map(|c| c as f64);
        Ok(FixedPipeline {
            stages,
            scene,
            radiance: maps.as_ref().map(|_| vec![bg; n]),
            maps,
            prims: Vec::new(),
            frame: Frame::new(scene.width, scene.height, scene.background),
            scratch: Vec::new(),
            counters,
            timer,
            _filter: std::marker::PhantomData,
        })
    }
}

/// A pixel a quad wrote: position, display colour, and the radiance of a shaded pixel.
type PixelOut = (u32, u32, [u8; 4], Option<[i64; 3]>);

/// Run one quad through interpolation, the filter and output; `write` receives each covered
/// pixel. Shared by the sequential and the parallel paths, so both compute the same bits.
#[allow(clippy::too_many_arguments)]
#[inline]
fn fixed_quad<F: Filter, T: Timer>(
    s: &Stages,
    scene: &SceneData,
    maps: Option<&EffectMaps>,
    prims: &[PrimState<i64>],
    q: &QuadIn,
    c: &mut Counters,
    timer: &mut T,
    scratch: &mut Vec<(u64, RoughTexel<i64>)>,
    mut write: impl FnMut(PixelOut),
) -> Result<(), SceneError> {
    check_quad(scene, prims.len(), q)?;
    let prim = &prims[q.primitive as usize];
    if prim.planes.rejected {
        return Ok(());
    }
    timer.quad(q.primitive);
    let frags = s
        .interp
        .run_fixed(&prim.planes, q.x, q.y, &mut c.saturations);
    c.interp.quads += 1;
    c.interp.pixels += 4;
    let mat = &scene.materials[prim.material as usize];
    if let (Some(sp), Some(maps)) = (&prim.shaded, maps) {
        let chain = maps.materials[prim.material as usize].chain;
        with_chain!(
            chain,
            shade_quad_fixed::<F, T>(s, scene, maps, prim, sp, q, &frags, c, timer, scratch, write)
        );
        return Ok(());
    }
    let tex = &scene.textures[mat.texture];
    let dims = tex_dims(tex);
    for (k, f) in frags.iter().enumerate() {
        let Some((x, y)) = covered(scene, q, k) else {
            c.interp.helper_pixels += 1;
            continue;
        };
        c.lod.fragments += 1;
        timer.begin_fragment(mat.texture);
        let color = F::fixed(s, tex, mat.wrap, f, dims, c, timer);
        timer.end_fragment();
        c.sampler.fragments += 1;
        let rgba = s.output.run_fixed(&color, &mut c.saturations);
        c.output.fragments += 1;
        write((x, y, rgba, None));
    }
    Ok(())
}

/// A map's size as the selection stages need it.
pub(crate) fn dims_of<L: texsim_models::stages::fetch::Levels>(m: &L, levels: u32) -> TexDims {
    let (width, height) = m.level_size(0);
    TexDims {
        width,
        height,
        levels,
    }
}

/// The effect chain of one quad of a shaded material (fixed point); see `effects.rs`. The
/// stages present are the material's [`Chain`], as constants.
#[allow(clippy::too_many_arguments)]
fn shade_quad_fixed<
    F: Filter,
    T: Timer,
    const BUMP: bool,
    const ENV: bool,
    const HIGHLIGHT: bool,
>(
    s: &Stages,
    scene: &SceneData,
    maps: &EffectMaps,
    prim: &PrimState<i64>,
    sp: &ShadedPrim<i64>,
    q: &QuadIn,
    frags: &[FragmentUv<i64>; 4],
    c: &mut Counters,
    timer: &mut T,
    scratch: &mut Vec<(u64, RoughTexel<i64>)>,
    mut write: impl FnMut(PixelOut),
) {
    let e = &s.effects;
    let mat = &scene.materials[prim.material as usize];
    let Some(sh) = mat.shading else { return };
    let Some(first) = (0..4).find(|&k| covered(scene, q, k).is_some()) else {
        c.interp.helper_pixels += 4;
        return;
    };
    let mfix = &maps.materials[prim.material as usize];
    let bary = s.interp.run_fixed(&sp.bary, q.x, q.y, &mut c.saturations);
    timer.begin_fragment(mat.texture);
    let mut px = [PixelFixed::default(); 4];
    for k in 0..4 {
        let (b1, b2) = (bary[k].u, bary[k].v);
        if !BUMP {
            let frame = e
                .frame
                .normal_view_fixed(&sp.geom, b1, b2, &mut c.saturations);
            px[k] = PixelFixed {
                frame,
                bump: RoughTexel::default(),
                surface: e.shade.surface_unbumped_fixed(&frame, &mut c.saturations),
            };
            continue;
        }
        let (frame, fell_back) = e.frame.run_fixed(
            sh.frame,
            mfix.main_direction,
            &sp.geom,
            b1,
            b2,
            &mut c.saturations,
        );
        c.effects.frames += 1;
        c.effects.frame_fallbacks += fell_back as u64;
        let map = &maps.bumps[sh.bump.unwrap_or(0)];
        let sel = F::select_fixed(
            s,
            &frags[k],
            dims_of(map, map.level_count()),
            &mut c.saturations,
        );
        timer.texture(bump_map_id(scene, sh.bump.unwrap_or(0)));
        let mut tee = Tee {
            inner: timer,
            count: &mut c.effects.bump,
        };
        let bump = map.fetch_fixed(
            &s.probe,
            sh.bump_wrap,
            frags[k].u,
            frags[k].v,
            &sel,
            &mut c.saturations,
            &mut tee,
            scratch,
        );
        let surface = e.shade.surface_fixed(&frame, bump.f, &mut c.saturations);
        px[k] = PixelFixed {
            frame,
            bump,
            surface,
        };
    }
    let looked_up = [0, 1, 2, 3].map(|k| covered(scene, q, k).is_some());
    let env_uv = ENV.then(|| {
        e.env.quad_fixed::<BUMP>(
            &env_inputs(&px.map(|p| p.surface), px.map(|p| p.bump.k)),
            looked_up,
            &mut c.saturations,
        )
    });
    let tex = &scene.textures[mat.texture];
    let dims = tex_dims(tex);
    for k in 0..4 {
        let Some((x, y)) = covered(scene, q, k) else {
            c.interp.helper_pixels += 1;
            continue;
        };
        if k != first {
            timer.begin_fragment(mat.texture);
        } else {
            timer.texture(mat.texture);
        }
        c.lod.fragments += 1;
        let color = F::fixed(s, tex, mat.wrap, &frags[k], dims, c, timer);
        c.sampler.fragments += 1;
        let env = match (&maps.env, &env_uv) {
            (Some(map), Some(uv)) if ENV => {
                let sel = F::select_fixed(
                    s,
                    &uv[k],
                    dims_of(map, map.level_count()),
                    &mut c.saturations,
                );
                timer.texture(env_map_id(scene));
                let mut tee = Tee {
                    inner: timer,
                    count: &mut c.effects.env,
                };
                map.fetch_fixed(
                    &s.probe,
                    uv[k].u,
                    uv[k].v,
                    &sel,
                    &mut c.saturations,
                    &mut tee,
                )
            }
            _ => [0; 3],
        };
        timer.end_fragment();
        let highlight = if HIGHLIGHT {
            e.shade.highlight_fixed(
                &e.frame,
                &px[k].surface,
                &px[k].frame,
                &px[k].bump.k,
                &mfix.lighting,
                &mut c.saturations,
            )
        } else {
            0
        };
        let l = e.shade.radiance_fixed(
            &px[k].surface,
            &mfix.lighting,
            &color,
            &env,
            &e.cfg.env_texel,
            highlight,
            &mut c.saturations,
        );
        c.effects.fragments += 1;
        c.output.fragments += 1;
        write((x, y, radiance_to_rgba8_fixed(&l, &e.cfg.radiance), Some(l)));
    }
}

/// Primitives per parallel task (a primitive's setup costs about as much as a few quads).
const PRIMS_PER_TASK: usize = 64;

/// The per-primitive state of the fixed pipeline: the setup planes, and for a shaded material
/// the barycentric planes and the prepared vertex geometry. Counts into `c`.
fn fixed_prim(
    stages: &Stages,
    scene: &SceneData,
    has_maps: bool,
    p: &PrimitiveIn,
    c: &mut Counters,
) -> PrimState<i64> {
    let sat = &mut c.saturations;
    let planes = stages.setup.run_fixed(&p.setup, sat);
    c.setup.primitives += 1;
    c.setup.rejected += planes.rejected as u64;
    let shaded = match p.geom {
        Some(g) if has_maps && scene.materials[p.material as usize].shading.is_some() => {
            Some(ShadedPrim {
                bary: stages.setup.run_fixed(&bary_input(p), sat),
                geom: stages.effects.frame.prepare_fixed(&g, sat),
            })
        }
        _ => None,
    };
    PrimState {
        planes,
        material: p.material,
        shaded,
    }
}

/// Quads per parallel task: large enough to amortise the task, small enough to balance.
const QUADS_PER_TASK: usize = 256;

impl<F: Filter + Sync, T: Timer + Send + Sync> FixedPipeline<'_, F, T> {
    /// Whether a run of `n` items is split over the rayon pool: functional mode only (a timer
    /// that forks), more than one thread, more than one task's worth of items.
    fn split(&self, n: usize, per_task: usize) -> bool {
        rayon::current_num_threads() > 1 && n > per_task && self.timer.fork().is_some()
    }

    fn put(&mut self, (x, y, rgba, l): PixelOut) {
        self.frame.set(x, y, rgba);
        if let (Some(buf), Some(l)) = (self.radiance.as_mut(), l) {
            let f = &self.stages.effects.cfg.radiance;
            let v = l.map(|c| f.to_f64(c) * 255.0);
            buf[(y * self.scene.width + x) as usize] = [v[0], v[1], v[2], 255.0];
        }
    }
}

impl<F: Filter + Sync, T: Timer + Send + Sync> Sink for FixedPipeline<'_, F, T> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        self.timer.primitive();
        let state = fixed_prim(
            self.stages,
            self.scene,
            self.maps.is_some(),
            p,
            &mut self.counters,
        );
        self.prims.push(state);
        Ok(())
    }

    /// A chunk of primitives: in parallel in functional mode (each primitive's setup is its own;
    /// the counters are sums, merged in order), in order through the cycle model.
    fn primitives(&mut self, ps: &[PrimitiveIn]) -> Result<(), SceneError> {
        if !self.split(ps.len(), PRIMS_PER_TASK) {
            for p in ps {
                self.primitive(p)?;
            }
            return Ok(());
        }
        // Refuse a bad primitive before any is set up, naming the first one.
        for (i, p) in ps.iter().enumerate() {
            check_primitive(self.scene, self.prims.len() + i, p)?;
            self.timer.primitive();
        }
        let (stages, scene, shaded) = (self.stages, self.scene, self.maps.is_some());
        let parts: Vec<(Counters, Vec<PrimState<i64>>)> = ps
            .par_chunks(PRIMS_PER_TASK)
            .map(|chunk| {
                let mut c = Counters::default();
                let states = chunk
                    .iter()
                    .map(|p| fixed_prim(stages, scene, shaded, p, &mut c))
                    .collect();
                (c, states)
            })
            .collect();
        for (c, states) in parts {
            self.counters += &c;
            self.prims.extend(states);
        }
        Ok(())
    }

    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        let mut out: [Option<PixelOut>; 4] = [None; 4];
        let mut n = 0;
        fixed_quad::<F, T>(
            self.stages,
            self.scene,
            self.maps.as_deref(),
            &self.prims,
            q,
            &mut self.counters,
            &mut self.timer,
            &mut self.scratch,
            |p| {
                out[n] = Some(p);
                n += 1;
            },
        )?;
        for p in out.into_iter().flatten() {
            self.put(p);
        }
        Ok(())
    }

    /// A run of quads. Functional mode splits it over the rayon pool: every task has its own
    /// counters and timer, the pixels it writes are applied and the counters merged in task
    /// order, so the bits do not depend on the thread count. The cycle model is sequential.
    fn quads(&mut self, qs: &[QuadIn]) -> Result<(), SceneError> {
        if !self.split(qs.len(), QUADS_PER_TASK) {
            for q in qs {
                self.quad(q)?;
            }
            return Ok(());
        }
        let (stages, scene, prims, maps) =
            (self.stages, self.scene, &self.prims, self.maps.as_deref());
        let proto = &self.timer;
        type TaskOut<T> = (Counters, T, Vec<PixelOut>);
        let results: Vec<Result<TaskOut<T>, SceneError>> = qs
            .par_chunks(QUADS_PER_TASK)
            .map(|chunk| {
                let mut c = Counters::default();
                let mut t = proto.fork().expect("checked above");
                let mut pixels = Vec::with_capacity(chunk.len() * 4);
                let mut scratch = Vec::new();
                for q in chunk {
                    fixed_quad::<F, T>(
                        stages,
                        scene,
                        maps,
                        prims,
                        q,
                        &mut c,
                        &mut t,
                        &mut scratch,
                        |p| pixels.push(p),
                    )?;
                }
                Ok((c, t, pixels))
            })
            .collect();
        for r in results {
            let (c, t, pixels) = r?;
            self.counters += &c;
            self.timer.merge(t);
            for p in pixels {
                self.put(p);
            }
        }
        Ok(())
    }
}

impl<F: Filter + Sync, T: Timer + TimingResult + Send + Sync> Replay for FixedPipeline<'_, F, T> {
    fn finish(self: Box<Self>) -> ReplayResult {
        let mut counters = self.counters;
        // The timer saw every read; the sampler's share is what the effect maps did not read.
        let mut work = self.timer.work();
        for w in [counters.effects.bump, counters.effects.env] {
            work.probes -= w.probes.min(work.probes);
            work.bilinear_samples -= w.bilinear_samples.min(work.bilinear_samples);
            work.texel_reads -= w.texel_reads.min(work.texel_reads);
        }
        counters.sampler.work = work;
        let timing = self.timer.timing(counters.sampler.fragments);
        ReplayResult {
            frame: self.frame,
            counters,
            color: self.radiance,
            timing,
        }
    }
}

/// A timer's final report, if it keeps time.
pub trait TimingResult {
    fn timing(&self, fragments: u64) -> Option<TimingReport>;
}

impl TimingResult for NoTiming {
    fn timing(&self, _: u64) -> Option<TimingReport> {
        None
    }
}

impl TimingResult for CycleModel {
    fn timing(&self, fragments: u64) -> Option<TimingReport> {
        Some(self.report(fragments))
    }
}

/// The float reference texture unit: the same chain in f64.
pub struct FloatPipeline<'a, F: Filter> {
    pub stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    prims: Vec<PrimState<f64>>,
    pub frame: Frame,
    /// The unrounded colour of every pixel (texel units; radiance · 255 for shaded pixels),
    /// background where nothing was drawn.
    pub color: Vec<[f64; 4]>,
    scratch: Vec<(f64, RoughTexel<f64>)>,
    pub counters: Counters,
    _filter: std::marker::PhantomData<F>,
}

impl<'a, F: Filter> FloatPipeline<'a, F> {
    pub fn new(stages: &'a Stages, scene: &'a SceneData) -> Result<Self, SceneError> {
        scene.validate()?;
        let bg = scene.background.map(|c| c as f64);
        let mut counters = Counters::default();
        let maps = if scene.has_effects() {
            let cfg = &stages.effects.cfg;
            let m = scene.effect_maps(&stages.effects)?;
            if m.uses_bump() {
                counters.effects.bump_texel_bytes = cfg.roughness_mode.texel_bytes(&cfg.roughness);
            }
            if m.env.is_some() {
                counters.effects.env_texel_bytes = crate::effects::env_texel_bytes(cfg);
            }
            Some(m)
        } else {
            None
        };
        Ok(FloatPipeline {
            stages,
            scene,
            maps,
            prims: Vec::new(),
            frame: Frame::new(scene.width, scene.height, scene.background),
            color: vec![bg; scene.width as usize * scene.height as usize],
            scratch: Vec::new(),
            counters,
            _filter: std::marker::PhantomData,
        })
    }

    /// The effect chain of one quad (float twin of `shade_quad_fixed`), the material's chain
    /// chosen once per quad.
    fn shade_quad(&mut self, q: &QuadIn, frags: &[FragmentUv<f64>; 4]) {
        let maps = self.maps.as_ref().expect("shaded quads come with maps");
        let material = self.prims[q.primitive as usize].material as usize;
        let chain = maps.materials[material].chain;
        with_chain!(chain, shade_quad_float::<F>(self, q, frags));
    }
}

/// The float twin of [`shade_quad_fixed`], over the same chain constants.
fn shade_quad_float<F: Filter, const BUMP: bool, const ENV: bool, const HIGHLIGHT: bool>(
    p: &mut FloatPipeline<'_, F>,
    q: &QuadIn,
    frags: &[FragmentUv<f64>; 4],
) {
    let s = p.stages;
    let e = &s.effects;
    let scene = p.scene;
    let maps = p.maps.as_ref().expect("shaded quads come with maps");
    let prim = &p.prims[q.primitive as usize];
    let sp = prim.shaded.as_ref().expect("checked by the caller");
    let mat = &scene.materials[prim.material as usize];
    let Some(sh) = mat.shading else { return };
    let c = &mut p.counters;
    if (0..4).all(|k| covered(scene, q, k).is_none()) {
        c.interp.helper_pixels += 4;
        return;
    }
    let bary = s.interp.run_float(&sp.bary, q.x, q.y);
    let main = sh.main_direction.map(|x| x as f64);
    let threshold = e.pole_threshold();
    let mut px = [PixelFloat::default(); 4];
    for k in 0..4 {
        let (b1, b2) = (bary[k].u, bary[k].v);
        if !BUMP {
            let frame = FrameUnit::normal_view_f64(&sp.geom, b1, b2);
            px[k] = PixelFloat {
                frame,
                bump: RoughTexel::default(),
                surface: surface_unbumped_f64(&frame),
            };
            continue;
        }
        let frame = FrameUnit::run_f64(sh.frame, main, &sp.geom, b1, b2, threshold);
        c.effects.frames += 1;
        c.effects.frame_fallbacks += frame.fallback as u64;
        let map = &maps.bumps[sh.bump.unwrap_or(0)];
        let sel = F::select_float(s, &frags[k], dims_of(map, map.level_count()));
        c.effects
            .bump
            .charge_trilinear(sel.lod.frac != 0.0, sel.probes.max(1) as u64);
        let bump = map.fetch_f64(
            s.probe.kind,
            sh.bump_wrap,
            frags[k].u,
            frags[k].v,
            &sel,
            &mut p.scratch,
        );
        px[k] = PixelFloat {
            frame,
            bump,
            surface: surface_f64(&frame, bump.f),
        };
    }
    let looked_up = [0, 1, 2, 3].map(|k| covered(scene, q, k).is_some());
    let env_uv = ENV.then(|| {
        e.env.quad_f64(
            &env_inputs(&px.map(|p| p.surface), px.map(|p| p.bump.k)),
            BUMP,
            looked_up,
        )
    });
    let tex = &scene.textures[mat.texture];
    let dims = tex_dims(tex);
    for k in 0..4 {
        let Some((x, y)) = covered(scene, q, k) else {
            c.interp.helper_pixels += 1;
            continue;
        };
        c.lod.fragments += 1;
        let color = F::float(s, tex, mat.wrap, &frags[k], dims, c);
        c.sampler.fragments += 1;
        let env = match (&maps.env, &env_uv) {
            (Some(map), Some(uv)) if ENV => {
                let sel = F::select_float(s, &uv[k], dims_of(map, map.level_count()));
                c.effects
                    .env
                    .charge_trilinear(sel.lod.frac != 0.0, sel.probes.max(1) as u64);
                map.fetch_f64(s.probe.kind, uv[k].u, uv[k].v, &sel)
            }
            _ => [0.0; 3],
        };
        let highlight = if HIGHLIGHT {
            highlight_f64(
                &px[k].surface,
                &px[k].frame,
                &px[k].bump.k,
                &sh.lighting,
                e.cfg.roughness_mode,
            )
        } else {
            0.0
        };
        let l = radiance_f64(&px[k].surface, &sh.lighting, &color, &env, highlight);
        c.effects.fragments += 1;
        c.output.fragments += 1;
        p.frame.set(x, y, radiance_to_rgba8_f64(&l));
        p.color[(y * scene.width + x) as usize] = [l[0] * 255.0, l[1] * 255.0, l[2] * 255.0, 255.0];
    }
}

impl<F: Filter> Sink for FloatPipeline<'_, F> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        let planes = self.stages.setup.run_float(&p.setup);
        self.counters.setup.primitives += 1;
        self.counters.setup.rejected += planes.rejected as u64;
        let shaded = match (&self.maps, p.geom) {
            (Some(_), Some(g)) if self.scene.materials[p.material as usize].shading.is_some() => {
                Some(ShadedPrim {
                    bary: self.stages.setup.run_float(&bary_input(p)),
                    geom: FrameUnit::prepare_f64(&g),
                })
            }
            _ => None,
        };
        self.prims.push(PrimState {
            planes,
            material: p.material,
            shaded,
        });
        Ok(())
    }

    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        check_quad(self.scene, self.prims.len(), q)?;
        let prim = &self.prims[q.primitive as usize];
        if prim.planes.rejected {
            return Ok(());
        }
        let s = self.stages;
        let frags = s.interp.run_float(&prim.planes, q.x, q.y);
        self.counters.interp.quads += 1;
        self.counters.interp.pixels += 4;
        if prim.shaded.is_some() && self.maps.is_some() {
            self.shade_quad(q, &frags);
            return Ok(());
        }
        let c = &mut self.counters;
        let mat = &self.scene.materials[prim.material as usize];
        let tex = &self.scene.textures[mat.texture];
        let dims = tex_dims(tex);
        for (k, f) in frags.iter().enumerate() {
            let Some((x, y)) = covered(self.scene, q, k) else {
                c.interp.helper_pixels += 1;
                continue;
            };
            c.lod.fragments += 1;
            let color = F::float(s, tex, mat.wrap, f, dims, c);
            c.sampler.fragments += 1;
            c.output.fragments += 1;
            self.frame.set(x, y, output_float(&color));
            self.color[(y * self.scene.width + x) as usize] = color;
        }
        Ok(())
    }
}

impl<F: Filter> Replay for FloatPipeline<'_, F> {
    fn finish(self: Box<Self>) -> ReplayResult {
        ReplayResult {
            frame: self.frame,
            counters: self.counters,
            color: Some(self.color),
            timing: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_refuse_an_invalid_model_instead_of_panicking() {
        let mut cfg = texsim_models::config::preset("d3d11").unwrap();
        cfg.lod.lambda.frac_bits = 70;
        let err = Stages::new(&cfg, 64, 64)
            .err()
            .expect("an invalid width is refused");
        assert!(err.contains("lod.lambda") && err.contains("70"), "{err}");
    }
}
