//! Fixed-point model against float reference, stage by stage, with every mismatch explained.
//!
//! Three evaluations run side by side for each stage: the fixed model on its own inputs, the
//! float reference on *its* own inputs (the end-to-end comparison), and the float reference on
//! the fixed model's inputs, dequantized (the *shadow*). The end-to-end difference is what the
//! widths cost; the shadow isolates what one stage adds. A stage's difference is explained when:
//! - its local difference (fixed vs shadow) is within the stage's error bound, which the widths
//!   imply (each stage's `local_bound`), or
//! - the stage saturated on this item (counted per signal), or
//! - a discrete decision flipped (a rejected primitive).
//!
//! Then every end-to-end difference is a propagation of explained local differences. A final
//! colour mismatch whose colours differ by less than one output level is a *decision flip* of
//! the output rounding (the float value lies within the output resolution of the rounding
//! boundary, and the fixed value fell on the other side); a larger one is *arithmetic*. Anything
//! with an unexplained local difference is reported as unexplained, with examples.

use serde::Serialize;
use texsim_models::config::FilterKind;
use texsim_models::fixed::{grid_of_f64, rounding_error_ulps, Format};
use texsim_models::stages::aniso::AnisoOut;
use texsim_models::stages::interp::{FragmentUv, QUAD_PIXELS};
use texsim_models::stages::lod::{LodOut, TexDims};
use texsim_models::stages::output::output_float;
use texsim_models::stages::probe::float_probes;
use texsim_models::stages::sampler::{float_sample, SampleWork, Wrap};
use texsim_models::stages::setup::Planes;
use texsim_models::texture::Texture;

use crate::compare_effects::{shaded_pixel, shaded_quad};
use crate::counters::Counters;
use crate::effects::ShadedPrim;
use crate::effects::{bary_input, radiance_to_rgba8_f64, radiance_to_rgba8_fixed, EffectMaps};
use crate::run::{check_primitive, check_quad, tex_dims, Stages};
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};
use texsim_models::stages::frame::FrameUnit;
use texsim_models::stages::roughness::RoughTexel;

/// Where a value was computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Where {
    /// Index of the fragment in trace order (covered pixels only), or of the primitive for setup.
    pub fragment: u64,
    pub x: u32,
    pub y: u32,
    pub primitive: u32,
}

/// How a stage's own (local) differences were explained.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LocalStats {
    pub within_bound: u64,
    pub saturated: u64,
    pub decision_flip: u64,
    pub unexplained: u64,
    /// Largest local difference as a share of its bound (≤ 1 when within).
    pub worst_bound_share: f64,
}

/// End-to-end and local statistics of one signal.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SignalStats {
    pub signal: String,
    /// Values compared (a signal may have several components per fragment).
    pub values: u64,
    pub bit_exact: u64,
    pub bit_exact_share: f64,
    /// Histogram of |fixed − float| in ULPs of the signal's format: bucket 0 holds 0, bucket k
    /// holds [2^(k−1), 2^k), the last bucket everything larger.
    pub ulp_histogram: Vec<u64>,
    pub max_ulp: f64,
    pub max_at: Option<Where>,
    pub local: LocalStats,
}

const HISTOGRAM_BUCKETS: usize = 33;

impl SignalStats {
    fn new(name: &str) -> Self {
        SignalStats {
            signal: name.to_string(),
            ulp_histogram: vec![0; HISTOGRAM_BUCKETS],
            ..Default::default()
        }
    }

    /// Record one value: fixed raw vs the float reference on the format's grid.
    fn end_to_end(&mut self, fmt: &Format, fixed: i64, float: f64, at: Where) -> bool {
        self.values += 1;
        let ulp = match grid_of_f64(fmt, float) {
            Some(g) => (fixed as i128 - g).unsigned_abs() as f64,
            None => f64::INFINITY,
        };
        if ulp == 0.0 {
            self.bit_exact += 1;
            self.ulp_histogram[0] += 1;
            return false;
        }
        let bucket = if ulp.is_finite() {
            (ulp.log2().floor() as usize + 1).min(HISTOGRAM_BUCKETS - 1)
        } else {
            HISTOGRAM_BUCKETS - 1
        };
        self.ulp_histogram[bucket] += 1;
        if ulp > self.max_ulp {
            self.max_ulp = ulp;
            self.max_at = Some(at);
        }
        true
    }

    /// Classify a local difference; returns true when unexplained.
    fn local(&mut self, diff: f64, bound: f64, saturated: bool, flipped: bool) -> bool {
        let share = if bound > 0.0 {
            diff / bound
        } else if diff == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        if share <= 1.0 {
            self.local.within_bound += 1;
            self.local.worst_bound_share = self.local.worst_bound_share.max(share);
            false
        } else if saturated {
            self.local.saturated += 1;
            false
        } else if flipped {
            self.local.decision_flip += 1;
            false
        } else {
            self.local.unexplained += 1;
            true
        }
    }

    fn finish(&mut self) {
        self.bit_exact_share = if self.values > 0 {
            self.bit_exact as f64 / self.values as f64
        } else {
            1.0
        };
    }
}

/// Final colour mismatches by cause.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FinalStats {
    pub fragments: u64,
    pub bit_exact: u64,
    pub bit_exact_share: f64,
    pub arithmetic: u64,
    pub decision_flip: u64,
    pub unexplained: u64,
    /// For each mismatching fragment, the first stage whose outputs differed end to end.
    pub first_divergence: std::collections::BTreeMap<String, u64>,
}

/// An unexplained local difference, for the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Example {
    pub signal: String,
    pub at: Where,
    pub fixed: f64,
    pub shadow: f64,
    pub bound: f64,
}

/// The compare report.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CompareReport {
    pub model: String,
    pub primitives: u64,
    pub signals: Vec<SignalStats>,
    #[serde(rename = "final")]
    pub final_color: FinalStats,
    /// Fragments whose fixed and float LOD chose different level pairs (continuous across the
    /// switch for trilinear; counted as decision flips of the level selection).
    pub lod_level_flips: u64,
    /// Fragments whose fixed and float anisotropic selection chose different probe counts.
    pub probe_count_flips: u64,
    pub unexplained_examples: Vec<Example>,
    pub fixed_counters: Counters,
}

impl CompareReport {
    /// Whether every difference was explained.
    pub fn all_explained(&self) -> bool {
        self.final_color.unexplained == 0 && self.signals.iter().all(|s| s.local.unexplained == 0)
    }

    pub fn signal(&self, name: &str) -> Option<&SignalStats> {
        self.signals.iter().find(|s| s.signal == name)
    }
}

// Indices into `CompareReport::signals`, in pipeline order.
const S_QGRAD: usize = 0;
const S_AGRAD: usize = 1;
const S_UV: usize = 2;
const S_DERIV: usize = 3;
const S_LAMBDA: usize = 4;
const S_PROBES: usize = 5;
const S_STEP: usize = 6;
const S_COLOR: usize = 7;
const S_RGBA8: usize = 8;
const SIGNAL_NAMES: [&str; 19] = [
    "setup.q_grad",
    "setup.attr_grad",
    "interp.uv",
    "interp.deriv",
    "lod.lambda",
    "lod.probes",
    "lod.probe_step",
    "sampler.color",
    "output.rgba8",
    // The effect stages (compare_effects.rs).
    "frame.normal",
    "frame.tangent",
    "bump.f",
    "bump.k",
    "shade.reflect",
    "env.uv",
    "env.deriv",
    "env.color",
    "shade.radiance",
    "shade.highlight",
];
const MAX_EXAMPLES: usize = 20;

/// (fixed colour, float colour, shadow colour, dequantized fixed colour, local bound, saturated)
type FilterResult = ([i64; 4], [f64; 4], [f64; 4], [f64; 4], f64, bool);

struct PrimRecord {
    fixed: Planes<i64>,
    float: Planes<f64>,
    material: u16,
    diverged: bool,
    unexplained: bool,
    /// Barycentric planes and geometry of a shaded primitive (fixed, float).
    shaded: Option<(ShadedPrim<i64>, ShadedPrim<f64>)>,
}

/// Runs the fixed model, the float reference and the shadow side by side.
pub struct Comparer<'a> {
    stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    scratch_i: Vec<(u64, RoughTexel<i64>)>,
    scratch_f: Vec<(f64, RoughTexel<f64>)>,
    prims: Vec<PrimRecord>,
    fragments: u64,
    pub report: CompareReport,
    /// |fixed − float| of the final colour per pixel, in levels (max over channels).
    pub diff: Vec<u8>,
    pub fixed_frame: crate::Frame,
    pub float_frame: crate::Frame,
}

impl Sink for Comparer<'_> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        Comparer::primitive(self, p)
    }
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        Comparer::quad(self, q)
    }
}

impl<'a> Comparer<'a> {
    pub fn new(
        stages: &'a Stages,
        scene: &'a SceneData,
        model_name: &str,
    ) -> Result<Self, SceneError> {
        scene.validate()?;
        if stages.filter.kind == FilterKind::Ewa {
            return Err(SceneError::NoFixedModel { filter: "ewa" });
        }
        let report = CompareReport {
            model: model_name.to_string(),
            signals: SIGNAL_NAMES.iter().map(|n| SignalStats::new(n)).collect(),
            ..Default::default()
        };
        let mut fixed_counters = Counters::default();
        let maps = if scene.has_effects() {
            // The maps' build saturations and texel sizes, as the fixed pipeline counts them.
            let m = scene.effect_maps(&stages.effects)?;
            fixed_counters.saturations += &m.build;
            let cfg = &stages.effects.cfg;
            if m.uses_bump() {
                fixed_counters.effects.bump_texel_bytes =
                    cfg.roughness_mode.texel_bytes(&cfg.roughness);
            }
            if m.env.is_some() {
                fixed_counters.effects.env_texel_bytes = crate::effects::env_texel_bytes(cfg);
            }
            Some(m)
        } else {
            None
        };
        let mut report = report;
        report.fixed_counters = fixed_counters;
        Ok(Comparer {
            stages,
            scene,
            maps,
            scratch_i: Vec::new(),
            scratch_f: Vec::new(),
            prims: Vec::new(),
            fragments: 0,
            report,
            diff: vec![0; (scene.width * scene.height) as usize],
            fixed_frame: crate::Frame::new(scene.width, scene.height, scene.background),
            float_frame: crate::Frame::new(scene.width, scene.height, scene.background),
        })
    }

    fn example(&mut self, signal: usize, at: Where, fixed: f64, shadow: f64, bound: f64) {
        if self.report.unexplained_examples.len() < MAX_EXAMPLES {
            self.report.unexplained_examples.push(Example {
                signal: SIGNAL_NAMES[signal].to_string(),
                at,
                fixed,
                shadow,
                bound,
            });
        }
    }

    pub fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        let s = self.stages;
        let sat = &mut self.report.fixed_counters.saturations;
        let before = sat.total();
        let fixed = s.setup.run_fixed(&p.setup, sat);
        let saturated = sat.total() > before;
        let float = s.setup.run_float(&p.setup);
        self.report.fixed_counters.setup.primitives += 1;
        self.report.fixed_counters.setup.rejected += fixed.rejected as u64;
        self.report.primitives += 1;
        let index = self.prims.len() as u32;
        let at = Where {
            fragment: index as u64,
            x: 0,
            y: 0,
            primitive: index,
        };
        let mut diverged = false;
        let mut unexplained = false;
        let flipped = fixed.rejected != float.rejected;
        if !fixed.rejected && !float.rejected {
            let (bq, ba) = s.setup.local_bound(&p.setup, &float);
            let deq = s.setup.to_f64(&fixed);
            let c = &s.setup.cfg;
            let pairs = [
                (S_QGRAD, &c.q_grad, fixed.q.dx, float.q.dx, deq.q.dx, bq),
                (S_QGRAD, &c.q_grad, fixed.q.dy, float.q.dy, deq.q.dy, bq),
                (
                    S_AGRAD,
                    &c.attr_grad,
                    fixed.uq.dx,
                    float.uq.dx,
                    deq.uq.dx,
                    ba,
                ),
                (
                    S_AGRAD,
                    &c.attr_grad,
                    fixed.uq.dy,
                    float.uq.dy,
                    deq.uq.dy,
                    ba,
                ),
                (
                    S_AGRAD,
                    &c.attr_grad,
                    fixed.vq.dx,
                    float.vq.dx,
                    deq.vq.dx,
                    ba,
                ),
                (
                    S_AGRAD,
                    &c.attr_grad,
                    fixed.vq.dy,
                    float.vq.dy,
                    deq.vq.dy,
                    ba,
                ),
            ];
            for (sig, fmt, fx, fl, dq, b) in pairs {
                let st = &mut self.report.signals[sig];
                diverged |= st.end_to_end(fmt, fx, fl, at);
                // Setup's inputs are the trace's: its shadow is the float reference itself.
                if st.local((dq - fl).abs(), b, saturated, false) {
                    unexplained = true;
                    self.example(sig, at, dq, fl, b);
                }
            }
        } else if flipped {
            diverged = true;
            let st = &mut self.report.signals[S_QGRAD];
            st.local(f64::INFINITY, 0.0, saturated, true);
        }
        let shaded = match (&self.maps, p.geom) {
            (Some(_), Some(g)) if self.scene.materials[p.material as usize].shading.is_some() => {
                let sat = &mut self.report.fixed_counters.saturations;
                Some((
                    ShadedPrim {
                        bary: s.setup.run_fixed(&bary_input(p), sat),
                        geom: s.effects.frame.prepare_fixed(&g, sat),
                    },
                    ShadedPrim {
                        bary: s.setup.run_float(&bary_input(p)),
                        geom: FrameUnit::prepare_f64(&g),
                    },
                ))
            }
            _ => None,
        };
        self.prims.push(PrimRecord {
            fixed,
            float,
            material: p.material,
            diverged,
            unexplained,
            shaded,
        });
        Ok(())
    }

    pub fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        check_quad(self.scene, self.prims.len(), q)?;
        let s = self.stages;
        let scene = self.scene;
        let rec = &self.prims[q.primitive as usize];
        if rec.fixed.rejected || rec.float.rejected {
            return Ok(());
        }
        let (prim_diverged, prim_unexplained) = (rec.diverged, rec.unexplained);
        let mat = scene.materials[rec.material as usize];
        let tex = &scene.textures[mat.texture];
        let dims = tex_dims(tex);
        let fixed_planes = rec.fixed;
        let float_planes = rec.float;
        let shadow_planes = s.setup.to_f64(&fixed_planes);

        let counters = &mut self.report.fixed_counters;
        let before = counters.saturations.total();
        let fx = s
            .interp
            .run_fixed(&fixed_planes, q.x, q.y, &mut counters.saturations);
        let interp_saturated = counters.saturations.total() > before;
        let fl = s.interp.run_float(&float_planes, q.x, q.y);
        let sh = s.interp.run_float(&shadow_planes, q.x, q.y);
        let (bound_uv, bound_d) = s.interp.local_bound(&shadow_planes, q.x, q.y);
        counters.interp.quads += 1;
        counters.interp.pixels += 4;
        let ic = s.interp.cfg.clone();
        let maps_arc = self.maps.clone();
        let material = rec.material as usize;
        let shading = mat.shading.filter(|_| maps_arc.is_some());
        let mut shaded = match (&shading, &rec.shaded, &maps_arc) {
            (Some(sh), Some(sp), Some(maps)) => Some(shaded_quad(
                s,
                maps,
                material,
                sh,
                sp,
                (q.x, q.y),
                [0, 1, 2, 3].map(|k| crate::run::covered(self.scene, q, k).is_some()),
                &fx,
                &fl,
                &mut counters.saturations,
                &mut counters.effects.bump,
                &mut self.scratch_i,
                &mut self.scratch_f,
            )),
            _ => None,
        };
        // The tangent frames a bumped chain builds (every pixel of the quad), as the fixed
        // pipeline counts them.
        if let (Some(sq), Some(maps)) = (&shaded, &maps_arc) {
            if maps.materials[material].chain.bump {
                let e = &mut self.report.fixed_counters.effects;
                e.frames += 4;
                e.frame_fallbacks += sq.fixed.iter().filter(|p| p.frame.fallback).count() as u64;
            }
        }

        for k in 0..4 {
            let (ix, iy) = QUAD_PIXELS[k];
            let (x, y) = (q.x + ix, q.y + iy);
            if q.coverage >> k & 1 == 0 || x >= scene.width || y >= scene.height {
                self.report.fixed_counters.interp.helper_pixels += 1;
                continue;
            }
            let at = Where {
                fragment: self.fragments,
                x,
                y,
                primitive: q.primitive,
            };
            self.fragments += 1;
            let mut unexplained = prim_unexplained;
            let mut first: Option<&'static str> = prim_diverged.then_some("setup");

            // Interpolation.
            let dq = s.interp.to_f64(&fx[k]);
            let comps = |f: &FragmentUv<f64>| [f.u, f.v, f.dudx, f.dudy, f.dvdx, f.dvdy];
            let fxr = [
                fx[k].u, fx[k].v, fx[k].dudx, fx[k].dudy, fx[k].dvdx, fx[k].dvdy,
            ];
            let (flc, shc, dqc) = (comps(&fl[k]), comps(&sh[k]), comps(&dq));
            let mut interp_div = false;
            for i in 0..6 {
                let (sig, fmt, b) = if i < 2 {
                    (S_UV, &ic.uv, bound_uv)
                } else {
                    (S_DERIV, &ic.deriv, bound_d)
                };
                let st = &mut self.report.signals[sig];
                interp_div |= st.end_to_end(fmt, fxr[i], flc[i], at);
                if st.local((dqc[i] - shc[i]).abs(), b, interp_saturated, false) {
                    unexplained = true;
                    self.example(sig, at, dqc[i], shc[i], b);
                }
            }
            if interp_div && first.is_none() {
                first = Some("interp");
            }

            // MIP selection and filtering, by filter kind.
            let lod_first = &mut first;
            let (c_fx, c_fl, c_sh, c_dq, bound, saturated) = match s.filter.kind {
                FilterKind::Trilinear => self.trilinear(
                    &fx[k],
                    &fl[k],
                    &dq,
                    dims,
                    tex,
                    mat.wrap,
                    at,
                    interp_saturated,
                    lod_first,
                    &mut unexplained,
                ),
                FilterKind::Footprint | FilterKind::Ext => self.anisotropic(
                    &fx[k],
                    &fl[k],
                    &dq,
                    dims,
                    tex,
                    mat.wrap,
                    at,
                    interp_saturated,
                    lod_first,
                    &mut unexplained,
                ),
                FilterKind::Ewa => unreachable!("Comparer::new refuses EWA"),
            };
            let mut sampler_div = false;
            for ch in 0..4 {
                let st = &mut self.report.signals[S_COLOR];
                sampler_div |= st.end_to_end(&s.sampler.cfg.color, c_fx[ch], c_fl[ch], at);
                if st.local(
                    (c_dq[ch] - c_sh[ch]).abs(),
                    bound,
                    saturated || interp_saturated,
                    false,
                ) {
                    unexplained = true;
                    self.example(S_COLOR, at, c_dq[ch], c_sh[ch], bound);
                }
            }
            if sampler_div && first.is_none() {
                first = Some("sampler");
            }

            if let (Some(sq), Some(sh), Some(maps)) = (shaded.as_mut(), &shading, &maps_arc) {
                let counters = &mut self.report.fixed_counters;
                let (l_fx, l_fl, env_fx, env_fl, h_fx, h_fl) = shaded_pixel(
                    s,
                    maps,
                    material,
                    sh,
                    sq,
                    k,
                    &c_fx,
                    &c_fl,
                    &mut counters.saturations,
                    &mut counters.effects.env,
                );
                counters.effects.fragments += 1;
                counters.output.fragments += 1;
                // End to end, stage by stage.
                let cfg = &s.effects.cfg;
                let (pf, pl) = (&sq.fixed[k], &sq.float[k]);
                let mut e2e: Vec<(usize, &Format, i64, f64, &'static str)> = Vec::new();
                for i in 0..3 {
                    e2e.push((
                        crate::compare_effects::S_FRAME_N,
                        &cfg.vector,
                        pf.frame.n[i],
                        pl.frame.n[i],
                        "frame",
                    ));
                    if sh.bump.is_some() {
                        // Tangent axes exist in bumped chains only.
                        e2e.push((
                            crate::compare_effects::S_FRAME_T,
                            &cfg.tangent,
                            pf.frame.t_u[i],
                            pl.frame.t_u[i],
                            "frame",
                        ));
                    }
                    e2e.push((
                        crate::compare_effects::S_REFLECT,
                        &cfg.vector,
                        pf.surface.r[i],
                        pl.surface.r[i],
                        "shade",
                    ));
                    e2e.push((
                        crate::compare_effects::S_RADIANCE,
                        &cfg.radiance,
                        l_fx[i],
                        l_fl[i],
                        "shade",
                    ));
                }
                if sh.lighting.has_highlight() {
                    e2e.push((
                        crate::compare_effects::S_HIGHLIGHT,
                        &cfg.shading.out,
                        h_fx,
                        h_fl,
                        "shade",
                    ));
                }
                if sh.bump.is_some() {
                    for i in 0..2 {
                        e2e.push((
                            crate::compare_effects::S_BUMP_F,
                            &cfg.roughness.bump,
                            pf.bump.f[i],
                            pl.bump.f[i],
                            "bump",
                        ));
                    }
                    let kf = [pf.bump.k.k11, pf.bump.k.k12, pf.bump.k.k22];
                    let kl = [pl.bump.k.k11, pl.bump.k.k12, pl.bump.k.k22];
                    for i in 0..3 {
                        e2e.push((
                            crate::compare_effects::S_BUMP_K,
                            &cfg.roughness.cov,
                            kf[i],
                            kl[i],
                            "bump",
                        ));
                    }
                }
                if let (Some(ufx), Some(ufl)) = (&sq.env_fx, &sq.env_fl) {
                    for i in 0..3 {
                        e2e.push((
                            crate::compare_effects::S_ENV_COLOR,
                            &cfg.env_texel,
                            env_fx[i],
                            env_fl[i],
                            "env",
                        ));
                    }
                    e2e.push((
                        crate::compare_effects::S_ENV_UV,
                        &ic.uv,
                        ufx[k].u,
                        ufl[k].u,
                        "env",
                    ));
                    e2e.push((
                        crate::compare_effects::S_ENV_UV,
                        &ic.uv,
                        ufx[k].v,
                        ufl[k].v,
                        "env",
                    ));
                    e2e.push((
                        crate::compare_effects::S_ENV_DERIV,
                        &ic.deriv,
                        ufx[k].dudx,
                        ufl[k].dudx,
                        "env",
                    ));
                    e2e.push((
                        crate::compare_effects::S_ENV_DERIV,
                        &ic.deriv,
                        ufx[k].dvdy,
                        ufl[k].dvdy,
                        "env",
                    ));
                }
                for (sig, fmt, a, b, stage) in e2e {
                    if self.report.signals[sig].end_to_end(fmt, a, b, at) && first.is_none() {
                        first = Some(stage);
                    }
                }
                let locals = std::mem::take(&mut sq.locals[k]);
                for (sig, diff, bound, saturated, flipped) in locals {
                    if self.report.signals[sig].local(diff, bound, saturated, flipped) {
                        unexplained = true;
                        self.example(sig, at, diff, 0.0, bound);
                    }
                }
                let o_fx = radiance_to_rgba8_fixed(&l_fx, &cfg.radiance);
                let o_fl = radiance_to_rgba8_f64(&l_fl);
                let out_fmt = Format::new(8, 0, false);
                let mut max_level_diff = 0u8;
                let mut max_color_diff: f64 = 0.0;
                for ch in 0..4 {
                    let st = &mut self.report.signals[S_RGBA8];
                    let want = if ch < 3 {
                        (l_fl[ch] * 255.0).clamp(0.0, 255.0)
                    } else {
                        255.0
                    };
                    st.end_to_end(&out_fmt, o_fx[ch] as i64, want, at);
                    if o_fx[ch] != o_fl[ch] {
                        max_level_diff = max_level_diff.max(o_fx[ch].abs_diff(o_fl[ch]));
                        if ch < 3 {
                            let d = (cfg.radiance.to_f64(l_fx[ch]) - l_fl[ch]).abs() * 255.0;
                            max_color_diff = max_color_diff.max(d);
                        }
                    }
                }
                let fin = &mut self.report.final_color;
                fin.fragments += 1;
                if o_fx != o_fl {
                    if unexplained {
                        fin.unexplained += 1;
                    } else if max_color_diff < 1.0 || sq.flips[k] {
                        fin.decision_flip += 1;
                    } else {
                        fin.arithmetic += 1;
                    }
                    *fin.first_divergence
                        .entry(first.unwrap_or("output").to_string())
                        .or_default() += 1;
                } else {
                    fin.bit_exact += 1;
                }
                self.diff[(y * scene.width + x) as usize] = max_level_diff;
                self.fixed_frame.set(x, y, o_fx);
                self.float_frame.set(x, y, o_fl);
                continue;
            }

            // Output.
            let counters = &mut self.report.fixed_counters;
            let o_fx = s.output.run_fixed(&c_fx, &mut counters.saturations);
            counters.output.fragments += 1;
            let o_fl = output_float(&c_fl);
            let out_fmt = Format::new(8, 0, false);
            let out_bound = rounding_error_ulps(s.output.cfg.rounding);
            let mut mismatch = false;
            let mut max_color_diff: f64 = 0.0;
            let mut max_level_diff = 0u8;
            for ch in 0..4 {
                let st = &mut self.report.signals[S_RGBA8];
                if st.end_to_end(&out_fmt, o_fx[ch] as i64, c_fl[ch].clamp(0.0, 255.0), at) {
                    mismatch |= o_fx[ch] != o_fl[ch];
                }
                let clamped = c_dq[ch].clamp(0.0, 255.0);
                if st.local((o_fx[ch] as f64 - clamped).abs(), out_bound, false, false) {
                    unexplained = true;
                    self.example(S_RGBA8, at, o_fx[ch] as f64, clamped, out_bound);
                }
                if o_fx[ch] != o_fl[ch] {
                    max_color_diff = max_color_diff.max((c_dq[ch] - c_fl[ch]).abs());
                    max_level_diff = max_level_diff.max(o_fx[ch].abs_diff(o_fl[ch]));
                }
            }
            let fin = &mut self.report.final_color;
            fin.fragments += 1;
            if mismatch {
                if unexplained {
                    fin.unexplained += 1;
                } else if max_color_diff < 1.0 {
                    fin.decision_flip += 1;
                } else {
                    fin.arithmetic += 1;
                }
                *fin.first_divergence
                    .entry(first.unwrap_or("output").to_string())
                    .or_default() += 1;
            } else {
                fin.bit_exact += 1;
            }
            self.diff[(y * scene.width + x) as usize] = max_level_diff;
            self.fixed_frame.set(x, y, o_fx);
            self.float_frame.set(x, y, o_fl);
        }
        Ok(())
    }

    /// Trilinear: the isotropic LOD stage, then one probe. Returns the fixed colour, the float
    /// colour, the shadow colour, the dequantized fixed colour, the sampler's local bound and
    /// whether the fixed filter saturated.
    #[allow(clippy::too_many_arguments)]
    fn trilinear(
        &mut self,
        fx: &FragmentUv<i64>,
        fl: &FragmentUv<f64>,
        dq: &FragmentUv<f64>,
        dims: TexDims,
        tex: &Texture,
        wrap: Wrap,
        at: Where,
        interp_saturated: bool,
        first: &mut Option<&'static str>,
        unexplained: &mut bool,
    ) -> FilterResult {
        let s = self.stages;
        let counters = &mut self.report.fixed_counters;
        let before = counters.saturations.total();
        let lod_fx = s.lod.run_fixed(fx, dims, &mut counters.saturations);
        let lod_saturated = counters.saturations.total() > before;
        counters.lod.fragments += 1;
        counters.lod.single_level += (lod_fx.frac == 0) as u64;
        let lod_fl = s.lod.run_float(fl, dims);
        let lod_sh = s.lod.run_float(dq, dims);
        let lod_dq = s.lod.to_f64(&lod_fx);
        let b = s.lod.local_bound(dq, dims);
        let st = &mut self.report.signals[S_LAMBDA];
        if st.end_to_end(&s.lod.cfg.lambda, lod_fx.lambda, lod_fl.lambda, at) && first.is_none() {
            *first = Some("lod");
        }
        if st.local(
            (lod_dq.lambda - lod_sh.lambda).abs(),
            b,
            lod_saturated || interp_saturated,
            false,
        ) {
            *unexplained = true;
            self.example(S_LAMBDA, at, lod_dq.lambda, lod_sh.lambda, b);
        }
        self.report.lod_level_flips += (lod_fx.level != lod_fl.level) as u64;

        let counters = &mut self.report.fixed_counters;
        let before = counters.saturations.total();
        let mut work = SampleWork::default();
        let c_fx = s.sampler.run_fixed(
            tex,
            wrap,
            fx.u,
            fx.v,
            &lod_fx,
            &mut counters.saturations,
            &mut work,
        );
        let saturated = counters.saturations.total() > before;
        counters.sampler.fragments += 1;
        counters.sampler.work += work;
        counters.sampler.probe_histogram.record(work.probes);
        let c_fl = float_sample(tex, wrap, fl.u, fl.v, &lod_fl);
        let lod_in = LodOut {
            lambda: lod_dq.lambda,
            level: lod_fx.level,
            frac: lod_dq.frac,
        };
        let c_sh = float_sample(tex, wrap, dq.u, dq.v, &lod_in);
        let bound = s.sampler.local_bound(tex, wrap, dq.u, dq.v, &lod_in);
        (c_fx, c_fl, c_sh, s.sampler.to_f64(&c_fx), bound, saturated)
    }

    /// Footprint assembly or EXT: the anisotropic selection, then the probe loop.
    #[allow(clippy::too_many_arguments)]
    fn anisotropic(
        &mut self,
        fx: &FragmentUv<i64>,
        fl: &FragmentUv<f64>,
        dq: &FragmentUv<f64>,
        dims: TexDims,
        tex: &Texture,
        wrap: Wrap,
        at: Where,
        interp_saturated: bool,
        first: &mut Option<&'static str>,
        unexplained: &mut bool,
    ) -> FilterResult {
        let s = self.stages;
        let counters = &mut self.report.fixed_counters;
        let before = counters.saturations.total();
        let sel_fx = s.aniso.run_fixed(fx, dims, &mut counters.saturations);
        let sel_saturated = counters.saturations.total() > before || interp_saturated;
        counters.lod.fragments += 1;
        counters.lod.single_level += (sel_fx.lod.frac == 0) as u64;
        counters
            .sampler
            .probe_histogram
            .record(sel_fx.probes as u64);
        let sel_fl = s.aniso.run_float(fl, dims);
        let sel_sh = s.aniso.run_float(dq, dims);
        let sel_dq = s.aniso.to_f64(&sel_fx);
        let (b_lambda, b_step) = s.aniso.local_bound(dq, dims);
        // A different N in the shadow is a decision flip when the ratio sits at the boundary.
        let count_flip = sel_sh.probes != sel_fx.probes;
        let flip_ok = count_flip
            && s.aniso
                .count_flip_explained(dq, dims, sel_fx.probes, sel_sh.probes);
        let axis_tie = s.aniso.axis_tie(dq, dims);
        let mut diverged = false;
        let st = &mut self.report.signals[S_PROBES];
        diverged |= st.end_to_end(
            &Format::new(7, 0, false),
            sel_fx.probes as i64,
            sel_fl.probes as f64,
            at,
        );
        let n_diff = if count_flip { f64::INFINITY } else { 0.0 };
        let mut bad = st.local(n_diff, 0.0, sel_saturated, flip_ok);
        let st = &mut self.report.signals[S_LAMBDA];
        diverged |= st.end_to_end(&s.lod.cfg.lambda, sel_fx.lod.lambda, sel_fl.lod.lambda, at);
        let l_diff = if count_flip {
            f64::INFINITY
        } else {
            (sel_dq.lod.lambda - sel_sh.lod.lambda).abs()
        };
        bad |= st.local(l_diff, b_lambda, sel_saturated, flip_ok);
        for i in 0..2 {
            let st = &mut self.report.signals[S_STEP];
            diverged |= st.end_to_end(&s.aniso.step, sel_fx.half_step[i], sel_fl.half_step[i], at);
            let d = if count_flip {
                f64::INFINITY
            } else {
                (sel_dq.half_step[i] - sel_sh.half_step[i]).abs()
            };
            bad |= st.local(d, b_step, sel_saturated, flip_ok || axis_tie);
        }
        if bad {
            *unexplained = true;
            self.example(S_LAMBDA, at, sel_dq.lod.lambda, sel_sh.lod.lambda, b_lambda);
        }
        if diverged && first.is_none() {
            *first = Some("lod");
        }
        self.report.lod_level_flips += (sel_fx.lod.level != sel_fl.lod.level) as u64;
        self.report.probe_count_flips += (sel_fx.probes != sel_fl.probes) as u64;

        let counters = &mut self.report.fixed_counters;
        let before = counters.saturations.total();
        let mut work = SampleWork::default();
        let c_fx = s.probe.run_fixed(
            tex,
            wrap,
            fx.u,
            fx.v,
            &sel_fx,
            &mut counters.saturations,
            &mut work,
        );
        let saturated = counters.saturations.total() > before;
        counters.sampler.fragments += 1;
        counters.sampler.work += work;
        let kind = s.filter.kind;
        let c_fl = float_probes(kind, tex, wrap, fl.u, fl.v, &sel_fl);
        let sel_in = AnisoOut {
            lod: LodOut {
                lambda: sel_dq.lod.lambda,
                level: sel_fx.lod.level,
                frac: sel_dq.lod.frac,
            },
            probes: sel_fx.probes,
            half_step: sel_dq.half_step,
        };
        let c_sh = float_probes(kind, tex, wrap, dq.u, dq.v, &sel_in);
        let bound = s.probe.local_bound(tex, wrap, dq.u, dq.v, &sel_in);
        (c_fx, c_fl, c_sh, s.sampler.to_f64(&c_fx), bound, saturated)
    }

    /// Close the report.
    pub fn finish(mut self) -> (CompareReport, Vec<u8>, crate::Frame, crate::Frame) {
        for s in &mut self.report.signals {
            s.finish();
        }
        // Signals of stages the chain does not contain are left out.
        self.report.signals.retain(|s| s.values > 0);
        let f = &mut self.report.final_color;
        f.bit_exact_share = if f.fragments > 0 {
            f.bit_exact as f64 / f.fragments as f64
        } else {
            1.0
        };
        (self.report, self.diff, self.fixed_frame, self.float_frame)
    }
}
