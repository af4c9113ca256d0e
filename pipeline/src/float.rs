//! The float reference texture unit: the same chain in f64.

use texsim_models::stages::filter::{self, Filter, FilterFor, FilterVisitor, FloatOnly};
use texsim_models::stages::filter::{FloatOnlyFilter, Twins};
use texsim_models::stages::setup::Planes;
use texsim_models::stages::{
    EffectMap, Eval, Facts, FetchIn, Fl, ReferenceEval, ReferenceStage, Repr, Scratch, Stage,
};

use crate::chain::{self, check_primitive, Chain, Evaluator, PrimState};
use crate::counters::Counters;
use crate::effects::{radiance_levels, EffectMaps};
use crate::frame::Frame;
use crate::run::{Replay, ReplayResult};
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};
use crate::stages::Stages;
use crate::timing::NoTiming;

/// The float reference as the chain's evaluator. It has no texel addresses, so it counts its
/// reads from the selections it makes.
pub struct FloatEval {
    pub counters: Counters,
    scratch: Scratch,
    width: u32,
    frame: Frame,
    /// The unrounded colour of every pixel (texel units; radiance · 255 for shaded pixels),
    /// background where nothing was drawn.
    color: Vec<[f64; 4]>,
}

impl Eval for FloatEval {
    type V<X: Repr> = Fl<X>;

    #[inline]
    fn run<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Fl<S::In>) -> Fl<S::Out> {
        s.float(ctx, x, &mut self.scratch)
    }

    #[inline]
    fn run_quiet<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Fl<S::In>) -> Fl<S::Out> {
        s.float(ctx, x, &mut self.scratch)
    }

    #[inline]
    fn sample<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fl<FetchIn>,
    ) -> Fl<S::Out> {
        let sel = &x.1;
        let probes = sel.probes.max(1) as u64;
        let work = &mut self.counters.sampler.work;
        work.charge_trilinear(sel.lod.frac != 0.0, probes);
        s.float(ctx, x, &mut self.scratch)
    }

    #[inline]
    fn fetch<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fl<FetchIn>,
        map: EffectMap,
    ) -> Fl<S::Out> {
        let sel = &x.1;
        let probes = sel.probes.max(1) as u64;
        let effects = &mut self.counters.effects;
        let work = match map {
            EffectMap::Bump => &mut effects.bump,
            EffectMap::Env => &mut effects.env,
        };
        work.charge_trilinear(sel.lod.frac != 0.0, probes);
        s.float(ctx, x, &mut self.scratch)
    }

    #[inline]
    fn zip2<A: Repr, B: Repr>(a: &Fl<A>, b: &Fl<B>) -> Fl<(A, B)> {
        (*a, *b)
    }
    #[inline]
    fn zip3<A: Repr, B: Repr, C: Repr>(a: &Fl<A>, b: &Fl<B>, c: &Fl<C>) -> Fl<(A, B, C)> {
        (*a, *b, *c)
    }
    #[inline]
    fn zip4<A: Repr, B: Repr, C: Repr, D: Repr>(
        a: &Fl<A>,
        b: &Fl<B>,
        c: &Fl<C>,
        d: &Fl<D>,
    ) -> Fl<(A, B, C, D)> {
        (*a, *b, *c, *d)
    }
    #[inline]
    fn pick<A: Repr, const N: usize>(x: &Fl<[A; N]>, i: usize) -> Fl<A>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        x[i]
    }
    #[inline]
    fn gather<A: Repr, const N: usize>(xs: &[Fl<A>; N]) -> Fl<[A; N]>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        *xs
    }
    #[inline]
    fn lift<X: Repr>(_: X::Fixed, float: Fl<X>, _: Fl<X>) -> Fl<X> {
        float
    }
    #[inline]
    fn facts<X: Facts>(x: &Fl<X>) -> X::Facts {
        X::of_float(x)
    }
}

impl ReferenceEval for FloatEval {
    #[inline]
    fn reference<S: ReferenceStage>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fl<S::In>,
    ) -> Fl<S::Out> {
        s.float(ctx, x, &mut self.counters.sampler.work)
    }
}

impl Evaluator for FloatEval {
    type PrimTag = ();

    #[inline]
    fn counters(&mut self) -> &mut Counters {
        &mut self.counters
    }
    #[inline]
    fn skip(planes: &Planes<f64>) -> bool {
        planes.rejected
    }

    fn write_color(&mut self, x: u32, y: u32, rgba: &[u8; 4], color: &[f64; 4]) {
        self.frame.set(x, y, *rgba);
        self.color[(y * self.width + x) as usize] = *color;
    }

    fn write_radiance(&mut self, x: u32, y: u32, rgba: &[u8; 4], l: &[f64; 3]) {
        self.frame.set(x, y, *rgba);
        self.color[(y * self.width + x) as usize] = radiance_levels(l);
    }
}

/// The float reference texture unit: the same chain in f64.
pub struct FloatPipeline<'a, F> {
    pub stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    eval: FloatEval,
    prims: Vec<PrimState<FloatEval>>,
    _filter: std::marker::PhantomData<F>,
}

impl<'a, F: FilterFor<FloatEval>> FloatPipeline<'a, F> {
    pub fn new(stages: &'a Stages, scene: &'a SceneData) -> Result<Self, SceneError> {
        scene.validate()?;
        let bg = scene.background.map(|c| c as f64);
        let mut counters = Counters::default();
        let maps = if scene.has_effects() {
            let m = scene.effect_maps(&stages.effects)?;
            let cfg = &stages.effects.cfg;
            m.register(cfg, &mut NoTiming::default(), &mut counters.effects);
            Some(m)
        } else {
            None
        };
        Ok(FloatPipeline {
            stages,
            scene,
            maps,
            eval: FloatEval {
                counters,
                scratch: Scratch::default(),
                width: scene.width,
                frame: Frame::for_output(
                    scene.width,
                    scene.height,
                    scene.background,
                    &stages.output.cfg,
                ),
                color: vec![bg; scene.width as usize * scene.height as usize],
            },
            prims: Vec::new(),
            _filter: std::marker::PhantomData,
        })
    }
}

impl<F: FilterFor<FloatEval>> Sink for FloatPipeline<'_, F> {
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

impl<F: FilterFor<FloatEval>> Replay for FloatPipeline<'_, F> {
    fn finish(self: Box<Self>) -> ReplayResult {
        ReplayResult {
            frame: self.eval.frame,
            counters: self.eval.counters,
            color: Some(self.eval.color),
            timing: None,
            misses: Vec::new(),
        }
    }
}

/// Builds the float reference of the filter a model chooses.
struct FloatFor<'a> {
    stages: &'a Stages,
    scene: &'a SceneData,
}

impl<'a> FilterVisitor for FloatFor<'a> {
    type Output = Result<Box<dyn Replay + 'a>, SceneError>;

    fn twins<F: Filter>(self) -> Self::Output {
        Ok(Box::new(FloatPipeline::<Twins<F>>::new(
            self.stages,
            self.scene,
        )?))
    }

    fn float_only<F: FloatOnlyFilter>(self) -> Self::Output {
        Ok(Box::new(FloatPipeline::<FloatOnly<F>>::new(
            self.stages,
            self.scene,
        )?))
    }
}

/// The float reference for the model's filter, chosen once.
pub fn float_replay<'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
) -> Result<Box<dyn Replay + 'a>, SceneError> {
    filter::visit(stages.filter.cfg.kind, FloatFor { stages, scene })
}
