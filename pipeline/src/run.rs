//! The replay loop: primitives through setup, quads through interpolation, then the texture
//! filter and output, in the fixed-point model or in the float reference.
//!
//! The chain is chosen once per trace, outside the per-fragment loop: [`fixed_replay`] and
//! [`float_replay`] match the model's filter kind once and return a pipeline monomorphised over
//! a [`Filter`] (trilinear, anisotropic probe loop, or EWA for the float reference), so a stage
//! the chain does not contain costs nothing per fragment. The per-fragment path allocates
//! nothing.

use texsim_models::config::{FilterKind, ModelConfig, OutputConfig, TimingConfig};
use texsim_models::stages::aniso::AnisoUnit;
use texsim_models::stages::ewa::ewa_sample;
use texsim_models::stages::interp::{FragmentUv, InterpUnit, QUAD_PIXELS};
use texsim_models::stages::lod::{LodUnit, TexDims};
use texsim_models::stages::output::{output_fixed, output_float};
use texsim_models::stages::probe::{float_probes, ProbeUnit};
use texsim_models::stages::sampler::{float_sample, SamplerUnit, Work, Wrap};
use texsim_models::stages::setup::{Planes, SetupUnit};
use texsim_models::texture::Texture;

use rayon::prelude::*;

use crate::counters::Counters;
use crate::frame::Frame;
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};
use crate::timing::{CycleModel, NoTiming, Timer, TimingReport};

/// The built stage units of one model for one frame size.
#[derive(Clone, Debug)]
pub struct Stages {
    pub setup: SetupUnit,
    pub interp: InterpUnit,
    pub lod: LodUnit,
    pub sampler: SamplerUnit,
    pub aniso: AnisoUnit,
    pub probe: ProbeUnit,
    pub output: OutputConfig,
    pub filter: texsim_models::config::FilterConfig,
}

impl Stages {
    pub fn new(cfg: &ModelConfig, width: u32, height: u32) -> Result<Self, String> {
        Ok(Stages {
            setup: SetupUnit::new(&cfg.setup, width, height)?,
            interp: InterpUnit::new(&cfg.interp, &cfg.setup)?,
            lod: LodUnit::new(&cfg.lod, cfg.interp.deriv)?,
            sampler: SamplerUnit::new(&cfg.sampler, cfg.interp.uv, cfg.lod.lambda.frac_bits),
            aniso: AnisoUnit::new(cfg)?,
            probe: ProbeUnit::new(cfg),
            output: cfg.output.clone(),
            filter: cfg.filter.clone(),
        })
    }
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

impl Filter for Trilinear {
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
    /// The float reference's unrounded colours (texel units), when it ran.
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

/// The fixed-point texture unit, generic over its filter and its timer (functional or cycle).
pub struct FixedPipeline<'a, F: Filter, T: Timer> {
    pub stages: &'a Stages,
    scene: &'a SceneData,
    prims: Vec<(Planes<i64>, u16)>,
    pub frame: Frame,
    pub counters: Counters,
    pub timer: T,
    _filter: std::marker::PhantomData<F>,
}

impl<'a, F: Filter, T: Timer> FixedPipeline<'a, F, T> {
    pub fn new(stages: &'a Stages, scene: &'a SceneData, timer: T) -> Result<Self, SceneError> {
        scene.validate()?;
        Ok(FixedPipeline {
            stages,
            scene,
            prims: Vec::new(),
            frame: Frame::new(scene.width, scene.height, scene.background),
            counters: Counters::default(),
            timer,
            _filter: std::marker::PhantomData,
        })
    }
}

/// Run one quad through interpolation, the filter and output; `write` receives each covered
/// pixel. Shared by the sequential and the parallel paths, so both compute the same bits.
#[allow(clippy::too_many_arguments)]
#[inline]
fn fixed_quad<F: Filter, T: Timer>(
    s: &Stages,
    scene: &SceneData,
    prims: &[(Planes<i64>, u16)],
    q: &QuadIn,
    c: &mut Counters,
    timer: &mut T,
    mut write: impl FnMut(u32, u32, [u8; 4]),
) -> Result<(), SceneError> {
    check_quad(scene, prims.len(), q)?;
    let (planes, material) = &prims[q.primitive as usize];
    if planes.rejected {
        return Ok(());
    }
    timer.quad(q.primitive);
    let frags = s.interp.run_fixed(planes, q.x, q.y, &mut c.saturations);
    c.interp.quads += 1;
    c.interp.pixels += 4;
    let mat = &scene.materials[*material as usize];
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
        let rgba = output_fixed(&s.output, &s.sampler.cfg.color, &color, &mut c.saturations);
        c.output.fragments += 1;
        write(x, y, rgba);
    }
    Ok(())
}

/// Quads per parallel task: large enough to amortise the task, small enough to balance.
const QUADS_PER_TASK: usize = 256;

impl<F: Filter + Sync, T: Timer + Send + Sync> Sink for FixedPipeline<'_, F, T> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        self.timer.primitive();
        let planes = self
            .stages
            .setup
            .run_fixed(&p.setup, &mut self.counters.saturations);
        self.counters.setup.primitives += 1;
        self.counters.setup.rejected += planes.rejected as u64;
        self.prims.push((planes, p.material));
        Ok(())
    }

    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        let frame = &mut self.frame;
        fixed_quad::<F, T>(
            self.stages,
            self.scene,
            &self.prims,
            q,
            &mut self.counters,
            &mut self.timer,
            |x, y, c| frame.set(x, y, c),
        )
    }

    /// A run of quads. Functional mode splits it over the rayon pool: every task has its own
    /// counters and timer, the pixels it writes are applied and the counters merged in task
    /// order, so the bits do not depend on the thread count. The cycle model is sequential.
    fn quads(&mut self, qs: &[QuadIn]) -> Result<(), SceneError> {
        if rayon::current_num_threads() <= 1
            || qs.len() <= QUADS_PER_TASK
            || self.timer.fork().is_none()
        {
            for q in qs {
                self.quad(q)?;
            }
            return Ok(());
        }
        let (stages, scene, prims) = (self.stages, self.scene, &self.prims);
        let proto = &self.timer;
        let results: Vec<Result<(Counters, T, Vec<(u32, u32, [u8; 4])>), SceneError>> = qs
            .par_chunks(QUADS_PER_TASK)
            .map(|chunk| {
                let mut c = Counters::default();
                let mut t = proto.fork().expect("checked above");
                let mut pixels = Vec::with_capacity(chunk.len() * 4);
                for q in chunk {
                    fixed_quad::<F, T>(stages, scene, prims, q, &mut c, &mut t, |x, y, rgba| {
                        pixels.push((x, y, rgba))
                    })?;
                }
                Ok((c, t, pixels))
            })
            .collect();
        for r in results {
            let (c, t, pixels) = r?;
            self.counters += &c;
            self.timer.merge(t);
            for (x, y, rgba) in pixels {
                self.frame.set(x, y, rgba);
            }
        }
        Ok(())
    }
}

impl<F: Filter + Sync, T: Timer + TimingResult + Send + Sync> Replay for FixedPipeline<'_, F, T> {
    fn finish(self: Box<Self>) -> ReplayResult {
        let mut counters = self.counters;
        counters.sampler.work = self.timer.work();
        let timing = self.timer.timing(counters.sampler.fragments);
        ReplayResult {
            frame: self.frame,
            counters,
            color: None,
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
    prims: Vec<(Planes<f64>, u16)>,
    pub frame: Frame,
    /// The unrounded colour of every pixel (texel units), background where nothing was drawn.
    pub color: Vec<[f64; 4]>,
    pub counters: Counters,
    _filter: std::marker::PhantomData<F>,
}

impl<'a, F: Filter> FloatPipeline<'a, F> {
    pub fn new(stages: &'a Stages, scene: &'a SceneData) -> Result<Self, SceneError> {
        scene.validate()?;
        let bg = scene.background.map(|c| c as f64);
        Ok(FloatPipeline {
            stages,
            scene,
            prims: Vec::new(),
            frame: Frame::new(scene.width, scene.height, scene.background),
            color: vec![bg; scene.width as usize * scene.height as usize],
            counters: Counters::default(),
            _filter: std::marker::PhantomData,
        })
    }
}

impl<F: Filter> Sink for FloatPipeline<'_, F> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        let planes = self.stages.setup.run_float(&p.setup);
        self.counters.setup.primitives += 1;
        self.counters.setup.rejected += planes.rejected as u64;
        self.prims.push((planes, p.material));
        Ok(())
    }

    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        check_quad(self.scene, self.prims.len(), q)?;
        let (planes, material) = &self.prims[q.primitive as usize];
        if planes.rejected {
            return Ok(());
        }
        let s = self.stages;
        let c = &mut self.counters;
        let frags = s.interp.run_float(planes, q.x, q.y);
        c.interp.quads += 1;
        c.interp.pixels += 4;
        let mat = &self.scene.materials[*material as usize];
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
