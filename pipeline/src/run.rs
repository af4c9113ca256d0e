//! The replay loop: primitives through setup, quads through interpolation, LOD, sampling and
//! output, in the fixed-point model or in the float reference.
//!
//! The chain is chosen once per trace: today every material is a diffuse colour texture with
//! trilinear filtering, so the chain is setup → interp → lod → sampler → output. Later effects
//! (bump, roughness, environment) become further stages selected here, outside the per-fragment
//! loop. The per-fragment path allocates nothing.

use texsim_models::config::{ModelConfig, OutputConfig};
use texsim_models::stages::interp::{InterpUnit, QUAD_PIXELS};
use texsim_models::stages::lod::{LodUnit, TexDims};
use texsim_models::stages::output::{output_fixed, output_float};
use texsim_models::stages::sampler::{float_sample, SamplerUnit};
use texsim_models::stages::setup::{Planes, SetupUnit};

use crate::counters::Counters;
use crate::frame::Frame;
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};

/// The built stage units of one model for one frame size.
#[derive(Clone, Debug)]
pub struct Stages {
    pub setup: SetupUnit,
    pub interp: InterpUnit,
    pub lod: LodUnit,
    pub sampler: SamplerUnit,
    pub output: OutputConfig,
}

impl Stages {
    pub fn new(cfg: &ModelConfig, width: u32, height: u32) -> Result<Self, String> {
        Ok(Stages {
            setup: SetupUnit::new(&cfg.setup, width, height)?,
            interp: InterpUnit::new(&cfg.interp, &cfg.setup)?,
            lod: LodUnit::new(&cfg.lod, cfg.interp.deriv)?,
            sampler: SamplerUnit::new(&cfg.sampler, cfg.interp.uv, cfg.lod.lambda.frac_bits),
            output: cfg.output.clone(),
        })
    }
}

/// Texture dimensions as the LOD stage needs them.
pub fn tex_dims(t: &texsim_models::texture::Texture) -> TexDims {
    TexDims { width: t.width(), height: t.height(), levels: t.level_count() }
}

/// Shared checks of incoming items, so both pipelines refuse the same inputs.
fn check_primitive(scene: &SceneData, index: usize, p: &PrimitiveIn) -> Result<(), SceneError> {
    if p.material as usize >= scene.materials.len() {
        return Err(SceneError::BadMaterial { index, material: p.material, count: scene.materials.len() });
    }
    Ok(())
}

fn check_quad(scene: &SceneData, prims: usize, q: &QuadIn) -> Result<(), SceneError> {
    if q.primitive as usize >= prims {
        return Err(SceneError::BadPrimitive { x: q.x, y: q.y, primitive: q.primitive, count: prims });
    }
    if q.x >= scene.width || q.y >= scene.height {
        return Err(SceneError::OutsideFrame { x: q.x, y: q.y, width: scene.width, height: scene.height });
    }
    Ok(())
}

/// Covered pixels of a quad that lie inside the frame.
#[inline]
fn covered(scene: &SceneData, q: &QuadIn, k: usize) -> Option<(u32, u32)> {
    let (ix, iy) = QUAD_PIXELS[k];
    let (x, y) = (q.x + ix, q.y + iy);
    (q.coverage >> k & 1 == 1 && x < scene.width && y < scene.height).then_some((x, y))
}

/// The fixed-point texture unit, functional (no timing).
pub struct FixedPipeline<'a> {
    pub stages: &'a Stages,
    scene: &'a SceneData,
    prims: Vec<(Planes<i64>, u16)>,
    pub frame: Frame,
    pub counters: Counters,
}

impl Sink for FixedPipeline<'_> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        FixedPipeline::primitive(self, p)
    }
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        FixedPipeline::quad(self, q)
    }
}

impl<'a> FixedPipeline<'a> {
    pub fn new(stages: &'a Stages, scene: &'a SceneData) -> Result<Self, SceneError> {
        scene.validate()?;
        Ok(FixedPipeline {
            stages,
            scene,
            prims: Vec::new(),
            frame: Frame::new(scene.width, scene.height, scene.background),
            counters: Counters::default(),
        })
    }

    pub fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        let planes = self.stages.setup.run_fixed(&p.setup, &mut self.counters.saturations);
        self.counters.setup.primitives += 1;
        self.counters.setup.rejected += planes.rejected as u64;
        self.prims.push((planes, p.material));
        Ok(())
    }

    pub fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        check_quad(self.scene, self.prims.len(), q)?;
        let (planes, material) = &self.prims[q.primitive as usize];
        if planes.rejected {
            return Ok(());
        }
        let s = self.stages;
        let c = &mut self.counters;
        let sat = &mut c.saturations;
        let frags = s.interp.run_fixed(planes, q.x, q.y, sat);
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
            let lod = s.lod.run_fixed(f, dims, sat);
            c.lod.fragments += 1;
            c.lod.single_level += (lod.frac == 0) as u64;
            let color = s.sampler.run_fixed(tex, mat.wrap, f.u, f.v, &lod, sat, &mut c.sampler.work);
            c.sampler.fragments += 1;
            let rgba = output_fixed(&s.output, &s.sampler.cfg.color, &color, sat);
            c.output.fragments += 1;
            self.frame.set(x, y, rgba);
        }
        Ok(())
    }
}

/// The float reference texture unit: the same chain in f64.
pub struct FloatPipeline<'a> {
    pub stages: &'a Stages,
    scene: &'a SceneData,
    prims: Vec<(Planes<f64>, u16)>,
    pub frame: Frame,
    /// The unrounded colour of every pixel (texel units), background where nothing was drawn.
    pub color: Vec<[f64; 4]>,
    pub counters: Counters,
}

impl Sink for FloatPipeline<'_> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        FloatPipeline::primitive(self, p)
    }
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        FloatPipeline::quad(self, q)
    }
}

impl<'a> FloatPipeline<'a> {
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
        })
    }

    pub fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        let planes = self.stages.setup.run_float(&p.setup);
        self.counters.setup.primitives += 1;
        self.counters.setup.rejected += planes.rejected as u64;
        self.prims.push((planes, p.material));
        Ok(())
    }

    pub fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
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
            let lod = s.lod.run_float(f, dims);
            c.lod.fragments += 1;
            c.lod.single_level += (lod.frac == 0.0) as u64;
            let color = float_sample(tex, mat.wrap, f.u, f.v, &lod);
            let reads = if lod.frac == 0.0 { 1 } else { 2 };
            c.sampler.fragments += 1;
            c.sampler.work.bilinear_samples += reads;
            c.sampler.work.texel_reads += 4 * reads;
            c.output.fragments += 1;
            self.frame.set(x, y, output_float(&color));
            self.color[(y * self.scene.width + x) as usize] = color;
        }
        Ok(())
    }
}
