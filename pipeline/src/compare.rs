//! Fixed-point model against float reference, stage by stage, with every mismatch explained.
//!
//! The compare is an evaluator of the chain (`chain.rs`) that runs three evaluations of every
//! stage side by side: the fixed model on its own inputs, the float reference on *its* own
//! inputs (the end-to-end comparison), and the float reference on the fixed model's inputs,
//! dequantized (the *shadow*). The end-to-end difference is what the widths cost; the shadow
//! isolates what one stage adds. Each stage's compare rule (`Stage::check`, in the stage's own
//! file) reports its signals; a local difference (fixed vs shadow) is explained when:
//! - it is within the stage's error bound, which the widths imply, or
//! - the stage, or one before it on the same fragment, saturated (counted per signal), or
//! - a discrete decision of the stage flipped (a rejected primitive, a probe count at its
//!   boundary, a pole fallback).
//!
//! Then every end-to-end difference is a propagation of explained local differences. A final
//! colour mismatch whose unrounded colours differ by less than one output level, or whose
//! effect maps' selections chose different levels or probe counts, is a *decision flip*; a
//! larger one is *arithmetic*. Anything with an unexplained local difference is reported as
//! unexplained, with examples.

use serde::Serialize;
use texsim_models::fixed::{grid_of_f64, Format};
use texsim_models::signals::{Saturations, Signal};
use texsim_models::stages::filter::Twins;
use texsim_models::stages::filter::{self, Filter, FilterFor, FilterVisitor, FloatOnlyFilter};
use texsim_models::stages::sampler::{NoReads, SampleWork, Work};
use texsim_models::stages::setup::Planes;
use texsim_models::stages::{
    Checks, Decision, EffectMap, Eval, Evaluated, Facts, FetchIn, Fl, Fx, Io, Num, Repr, Same,
    Scratch, Stage,
};

use crate::chain::{self, check_primitive, Chain, Evaluator, PrimState};
use crate::counters::Counters;
use crate::effects::EffectMaps;
use crate::frame::Frame;
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};
use crate::stages::Stages;
use crate::timing::NoTiming;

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
    /// The model key of the signal's format (what to widen).
    pub key: String,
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
    fn new(signal: Signal) -> Self {
        SignalStats {
            signal: signal.name().to_string(),
            key: signal.key().to_string(),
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
    /// |dequantized fixed − shadow| (the largest component's, for a vector).
    pub difference: f64,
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

const MAX_EXAMPLES: usize = 20;

/// A value in the three evaluations: fixed, float, and the fixed value dequantized (what the
/// next stage's shadow runs on).
pub struct Tri<X: Repr> {
    fx: X::Fixed,
    fl: X::Float,
    dq: X::Float,
}

impl<X: Repr> Clone for Tri<X> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<X: Repr> Copy for Tri<X> {}

/// One fragment's state during its quad.
#[derive(Clone, Copy, Debug, Default)]
struct PixelState {
    covered: bool,
    at: Where,
    /// The first stage whose outputs differed end to end.
    first: Option<&'static str>,
    unexplained: bool,
    /// An effect map's selection took a different decision.
    flip: bool,
    /// A stage of this fragment saturated.
    saturated: bool,
}

/// Whether a primitive's setup diverged or had an unexplained difference.
#[derive(Clone, Copy, Debug, Default)]
pub struct PrimTag {
    diverged: bool,
    unexplained: bool,
}

/// Where the records of the stage being checked go.
#[derive(Clone, Copy, Debug)]
enum Target {
    Primitive,
    Quad,
    Pixel(usize),
}

/// Collects the stages' records into the report.
struct Checker {
    stats: Vec<SignalStats>,
    report: CompareReport,
    prim: PrimTag,
    prim_at: Where,
    px: [PixelState; 4],
    /// Where the stage being evaluated works (set by the chain), and where its records go (the
    /// stage may move it to each pixel of its quad).
    scope: Target,
    target: Target,
    /// The stage being checked, and whether its fixed kernel saturated.
    stage: &'static str,
    stage_saturated: bool,
}

impl Checker {
    fn record_target(&mut self) -> Option<(Where, bool)> {
        match self.target {
            Target::Primitive => Some((self.prim_at, self.stage_saturated)),
            Target::Pixel(k) => {
                let p = &self.px[k];
                p.covered
                    .then_some((p.at, self.stage_saturated || p.saturated))
            }
            Target::Quad => None,
        }
    }

    fn example(&mut self, signal: Signal, at: Where, difference: f64, bound: f64) {
        if self.report.unexplained_examples.len() < MAX_EXAMPLES {
            self.report.unexplained_examples.push(Example {
                signal: signal.name().to_string(),
                at,
                difference,
                bound,
            });
        }
    }
}

impl Checks for Checker {
    fn pixel(&mut self, k: usize) {
        self.target = Target::Pixel(k);
    }

    fn end_to_end(&mut self, signal: Signal, fmt: &Format, fixed: i64, float: f64) {
        let Some((at, _)) = self.record_target() else {
            return;
        };
        let differs = self.stats[signal as usize].end_to_end(fmt, fixed, float, at);
        match self.target {
            Target::Primitive => self.prim.diverged |= differs,
            Target::Pixel(k) if differs && self.px[k].first.is_none() => {
                self.px[k].first = Some(self.stage);
            }
            _ => {}
        }
    }

    fn local(&mut self, signal: Signal, diff: f64, bound: f64, flip: bool) {
        let Some((at, saturated)) = self.record_target() else {
            return;
        };
        if !self.stats[signal as usize].local(diff, bound, saturated, flip) {
            return;
        }
        match self.target {
            Target::Primitive => self.prim.unexplained = true,
            Target::Pixel(k) => self.px[k].unexplained = true,
            Target::Quad => {}
        }
        self.example(signal, at, diff, bound);
    }

    fn decision(&mut self, d: Decision, flipped: bool) {
        if self.record_target().is_none() {
            return;
        }
        let r = &mut self.report;
        match d {
            Decision::LodLevel => r.lod_level_flips += flipped as u64,
            Decision::ProbeCount => r.probe_count_flips += flipped as u64,
        }
    }

    fn output(&mut self, fixed: [u8; 4], float: [u8; 4], unrounded_diff: f64) {
        let Target::Pixel(k) = self.target else {
            return;
        };
        let p = self.px[k];
        if !p.covered {
            return;
        }
        let fin = &mut self.report.final_color;
        fin.fragments += 1;
        if fixed == float {
            fin.bit_exact += 1;
            return;
        }
        if p.unexplained {
            fin.unexplained += 1;
        } else if unrounded_diff < 1.0 || p.flip {
            fin.decision_flip += 1;
        } else {
            fin.arithmetic += 1;
        }
        *fin.first_divergence
            .entry(p.first.unwrap_or("output").to_string())
            .or_default() += 1;
    }
}

/// The compare as the chain's evaluator.
pub struct CompareEval {
    counters: Counters,
    scratch: Scratch,
    checker: Checker,
    fragments: u64,
    width: u32,
    /// |fixed − float| of the final colour per pixel, in levels (max over channels).
    diff: Vec<u8>,
    fixed_frame: Frame,
    float_frame: Frame,
}

impl CompareEval {
    /// Evaluate a stage three times; check it unless `quiet` (then record its decision flip).
    fn evaluate<S: Stage, W: Work>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Tri<S::In>,
        work: &mut W,
        quiet: bool,
    ) -> Tri<S::Out> {
        let sat: &mut Saturations = &mut self.counters.saturations;
        let before = sat.total();
        let mut io = Io {
            sat,
            work,
            scratch: &mut self.scratch,
        };
        let fx = s.fixed(ctx, &x.fx, &mut io);
        let saturated = self.counters.saturations.total() > before;
        let fl = s.float(ctx, &x.fl, &mut self.scratch);
        let dq = s.dequantize(&fx);
        let ch = &mut self.checker;
        if quiet {
            if let Target::Pixel(k) = ch.scope {
                ch.px[k].flip |= s.flipped(&fx, &fl);
            }
        } else {
            let sh = s.shadow(ctx, &x.dq, &mut self.scratch);
            ch.stage = S::NAME;
            ch.stage_saturated = saturated;
            ch.target = ch.scope;
            let r = Evaluated {
                fixed_in: &x.fx,
                float_in: &x.fl,
                shadow_in: &x.dq,
                fixed: &fx,
                float: &fl,
                shadow: &sh,
                dequantized: &dq,
            };
            s.check(ctx, &r, ch);
        }
        if saturated {
            // Saturation explains differences downstream on the same fragments.
            match ch.scope {
                Target::Pixel(k) => ch.px[k].saturated = true,
                Target::Quad => ch.px.iter_mut().for_each(|p| p.saturated = true),
                Target::Primitive => {}
            }
        }
        Tri { fx, fl, dq }
    }
}

impl Eval for CompareEval {
    type V<X: Repr> = Tri<X>;

    fn run<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Tri<S::In>) -> Tri<S::Out> {
        self.evaluate(s, ctx, x, &mut NoReads, false)
    }

    fn run_quiet<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Tri<S::In>) -> Tri<S::Out> {
        self.evaluate(s, ctx, x, &mut NoReads, true)
    }

    fn sample<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Tri<FetchIn>,
    ) -> Tri<S::Out> {
        let mut work = SampleWork::default();
        let out = self.evaluate(s, ctx, x, &mut work, false);
        self.counters.sampler.work += work;
        out
    }

    fn fetch<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Tri<FetchIn>,
        map: EffectMap,
    ) -> Tri<S::Out> {
        let mut work = SampleWork::default();
        let out = self.evaluate(s, ctx, x, &mut work, false);
        let effects = &mut self.counters.effects;
        match map {
            EffectMap::Bump => effects.bump += work,
            EffectMap::Env => effects.env += work,
        }
        out
    }

    fn zip2<A: Repr, B: Repr>(a: &Tri<A>, b: &Tri<B>) -> Tri<(A, B)> {
        Tri {
            fx: (a.fx, b.fx),
            fl: (a.fl, b.fl),
            dq: (a.dq, b.dq),
        }
    }
    fn zip3<A: Repr, B: Repr, C: Repr>(a: &Tri<A>, b: &Tri<B>, c: &Tri<C>) -> Tri<(A, B, C)> {
        Tri {
            fx: (a.fx, b.fx, c.fx),
            fl: (a.fl, b.fl, c.fl),
            dq: (a.dq, b.dq, c.dq),
        }
    }
    fn zip4<A: Repr, B: Repr, C: Repr, D: Repr>(
        a: &Tri<A>,
        b: &Tri<B>,
        c: &Tri<C>,
        d: &Tri<D>,
    ) -> Tri<(A, B, C, D)> {
        Tri {
            fx: (a.fx, b.fx, c.fx, d.fx),
            fl: (a.fl, b.fl, c.fl, d.fl),
            dq: (a.dq, b.dq, c.dq, d.dq),
        }
    }
    fn pick<A: Repr, const N: usize>(x: &Tri<[A; N]>, i: usize) -> Tri<A>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        Tri {
            fx: x.fx[i],
            fl: x.fl[i],
            dq: x.dq[i],
        }
    }
    fn gather<A: Repr, const N: usize>(xs: &[Tri<A>; N]) -> Tri<[A; N]>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        Tri {
            fx: xs.map(|x| x.fx),
            fl: xs.map(|x| x.fl),
            dq: xs.map(|x| x.dq),
        }
    }
    fn lift<X: Repr>(fixed: Fx<X>, float: Fl<X>, dequantized: Fl<X>) -> Tri<X> {
        Tri {
            fx: fixed,
            fl: float,
            dq: dequantized,
        }
    }
    /// The compare counts the fixed model.
    fn facts<X: Facts>(x: &Tri<X>) -> X::Facts {
        X::of_fixed(&x.fx)
    }
}

impl Evaluator for CompareEval {
    type PrimTag = PrimTag;

    fn counters(&mut self) -> &mut Counters {
        &mut self.counters
    }

    /// A primitive rejected by either system draws nothing in the compare.
    fn skip(planes: &Tri<Planes<Num>>) -> bool {
        planes.fx.rejected || planes.fl.rejected
    }

    fn begin_primitive(&mut self, index: usize) {
        let ch = &mut self.checker;
        ch.report.primitives += 1;
        ch.prim = PrimTag::default();
        ch.prim_at = Where {
            fragment: index as u64,
            x: 0,
            y: 0,
            primitive: index as u32,
        };
        ch.scope = Target::Primitive;
    }

    fn end_primitive(&mut self) -> PrimTag {
        self.checker.prim
    }

    fn begin_quad(&mut self, q: &QuadIn, covered: &[Option<(u32, u32)>; 4], tag: &PrimTag) {
        for (k, c) in covered.iter().enumerate() {
            let mut p = PixelState {
                unexplained: tag.unexplained,
                first: tag.diverged.then_some("setup"),
                ..Default::default()
            };
            if let Some((x, y)) = *c {
                p.covered = true;
                p.at = Where {
                    fragment: self.fragments,
                    x,
                    y,
                    primitive: q.primitive,
                };
                self.fragments += 1;
            }
            self.checker.px[k] = p;
        }
        self.checker.scope = Target::Quad;
    }

    fn at_pixel(&mut self, k: usize) {
        self.checker.scope = Target::Pixel(k);
    }

    fn at_quad(&mut self) {
        self.checker.scope = Target::Quad;
    }

    fn write_color(&mut self, x: u32, y: u32, rgba: &Tri<Same<[u8; 4]>>, _: &Tri<[Num; 4]>) {
        self.write(x, y, rgba);
    }

    fn write_radiance(&mut self, x: u32, y: u32, rgba: &Tri<Same<[u8; 4]>>, _: &Tri<[Num; 3]>) {
        self.write(x, y, rgba);
    }
}

impl CompareEval {
    fn write(&mut self, x: u32, y: u32, rgba: &Tri<Same<[u8; 4]>>) {
        let diff = (0..4).map(|ch| rgba.fx[ch].abs_diff(rgba.fl[ch])).max();
        self.diff[(y * self.width + x) as usize] = diff.unwrap_or(0);
        self.fixed_frame.set(x, y, rgba.fx);
        self.float_frame.set(x, y, rgba.fl);
    }
}

/// The compare of one model on one scene, for the filter the model chooses.
trait CompareSink: Sink {
    fn finish(self: Box<Self>) -> CompareEval;
}

/// Runs the fixed model, the float reference and the shadow side by side.
pub struct Comparer<'a> {
    inner: Box<dyn CompareSink + 'a>,
}

struct FilterCompare<'a, F> {
    stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    eval: CompareEval,
    prims: Vec<PrimState<CompareEval>>,
    _filter: std::marker::PhantomData<F>,
}

impl<F: FilterFor<CompareEval>> Sink for FilterCompare<'_, F> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        let cx = Chain {
            stages: self.stages,
            scene: self.scene,
            maps: self.maps.as_deref(),
        };
        let state = chain::primitive(cx, &mut self.eval, self.prims.len(), p);
        self.prims.push(state);
        Ok(())
    }

    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        let cx = Chain {
            stages: self.stages,
            scene: self.scene,
            maps: self.maps.as_deref(),
        };
        chain::quad::<_, F>(cx, &mut self.eval, &self.prims, q)
    }
}

impl<F: FilterFor<CompareEval>> CompareSink for FilterCompare<'_, F> {
    fn finish(self: Box<Self>) -> CompareEval {
        self.eval
    }
}

/// Builds the compare of the filter a model chooses.
struct CompareFor<'a> {
    stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    eval: CompareEval,
}

impl<'a> FilterVisitor for CompareFor<'a> {
    type Output = Result<Box<dyn CompareSink + 'a>, SceneError>;

    fn twins<F: Filter>(self) -> Self::Output {
        Ok(Box::new(FilterCompare::<Twins<F>> {
            stages: self.stages,
            scene: self.scene,
            maps: self.maps,
            eval: self.eval,
            prims: Vec::new(),
            _filter: std::marker::PhantomData,
        }))
    }

    fn float_only<F: FloatOnlyFilter>(self) -> Self::Output {
        Err(SceneError::NoFixedModel { filter: F::NAME })
    }
}

impl Sink for Comparer<'_> {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        self.inner.primitive(p)
    }
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        self.inner.quad(q)
    }
}

impl<'a> CompareFor<'a> {
    fn new(stages: &'a Stages, scene: &'a SceneData, model_name: &str) -> Result<Self, SceneError> {
        scene.validate()?;
        scene.check_decoders(&stages.filter.sampler.cfg.decoders)?;
        let mut counters = Counters::default();
        let maps = if scene.has_effects() {
            let m = scene.effect_maps(&stages.effects)?;
            counters.saturations += &m.build;
            m.register(
                &stages.effects.cfg,
                &mut NoTiming::default(),
                &mut counters.effects,
            );
            Some(m)
        } else {
            None
        };
        let report = CompareReport {
            model: model_name.to_string(),
            ..Default::default()
        };
        let checker = Checker {
            stats: Signal::ALL.iter().map(|s| SignalStats::new(*s)).collect(),
            report,
            prim: PrimTag::default(),
            prim_at: Where::default(),
            px: [PixelState::default(); 4],
            scope: Target::Primitive,
            target: Target::Primitive,
            stage: "",
            stage_saturated: false,
        };
        let (w, h) = (scene.width, scene.height);
        let eval = CompareEval {
            counters,
            scratch: Scratch::default(),
            checker,
            fragments: 0,
            width: w,
            diff: vec![0; (w * h) as usize],
            fixed_frame: Frame::for_output(w, h, scene.background, &stages.output.cfg),
            float_frame: Frame::for_output(w, h, scene.background, &stages.output.cfg),
        };
        Ok(CompareFor {
            stages,
            scene,
            maps,
            eval,
        })
    }
}

impl<'a> Comparer<'a> {
    /// The compare for the model's filter.
    pub fn new(
        stages: &'a Stages,
        scene: &'a SceneData,
        model_name: &str,
    ) -> Result<Self, SceneError> {
        let v = CompareFor::new(stages, scene, model_name)?;
        Ok(Comparer {
            inner: filter::visit(stages.filter.cfg.kind, v)?,
        })
    }

    /// The compare of filter `F`, whatever the model's filter kind (a filter that is not
    /// registered, such as a test's).
    pub fn with_filter<F: Filter>(
        stages: &'a Stages,
        scene: &'a SceneData,
        model_name: &str,
    ) -> Result<Self, SceneError> {
        let v = CompareFor::new(stages, scene, model_name)?;
        Ok(Comparer {
            inner: v.twins::<F>()?,
        })
    }

    /// Close the report: (report, |fixed − float| per pixel, fixed frame, float frame).
    pub fn finish(self) -> (CompareReport, Vec<u8>, Frame, Frame) {
        let e = self.inner.finish();
        let mut report = e.checker.report;
        report.fixed_counters = e.counters;
        // Signals of stages the chain does not contain are left out.
        report.signals = e
            .checker
            .stats
            .into_iter()
            .filter(|s| s.values > 0)
            .map(|mut s| {
                s.finish();
                s
            })
            .collect();
        let f = &mut report.final_color;
        f.bit_exact_share = if f.fragments > 0 {
            f.bit_exact as f64 / f.fragments as f64
        } else {
            1.0
        };
        (report, e.diff, e.fixed_frame, e.float_frame)
    }
}
