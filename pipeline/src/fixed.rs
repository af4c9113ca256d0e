//! The fixed-point texture unit: the chain evaluated in the fixed model, functional (counting
//! the work) or with the cycle model.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rayon::prelude::*;
use texsim_models::config::TimingConfig;
use texsim_models::stages::filter::{
    self, Filter, FilterFor, FilterVisitor, FloatOnlyFilter, Twins,
};
use texsim_models::stages::sampler::NoReads;
use texsim_models::stages::setup::Planes;
use texsim_models::stages::{EffectMap, Eval, Facts, FetchIn, Fx, Io, Repr, Scratch, Stage};

use crate::chain::{self, check_primitive, Chain, Evaluator, PrimState};
use crate::counters::Counters;
use crate::effects::{radiance_levels, EffectMaps, Tee};
use crate::frame::Frame;
use crate::run::{Replay, ReplayResult, TimingResult};
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};
use crate::stages::Stages;
use crate::timing::deferred::Deferred;
use crate::timing::{CycleModel, NoTiming, Timer};

/// A pixel a quad wrote: position, display colour, and the unrounded colour (radiance · 255 of
/// a shaded pixel, the filtered colour of an unshaded one) when the replay keeps it.
type PixelOut = (u32, u32, [u8; 4], Option<[f64; 4]>);

/// Where a fixed evaluator's pixels go: into the frame (the pipeline's own evaluator), or into
/// a buffer that is applied in order afterwards (a parallel task's).
enum Pixels {
    Frame {
        frame: Frame,
        /// Unclamped colours, when the scene has effects.
        unrounded: Option<Vec<[f64; 4]>>,
    },
    Buffer {
        pixels: Vec<PixelOut>,
        keep_unrounded: bool,
    },
}

impl Pixels {
    #[inline(always)]
    fn keeps_unrounded(&self) -> bool {
        match self {
            Pixels::Frame { unrounded, .. } => unrounded.is_some(),
            Pixels::Buffer { keep_unrounded, .. } => *keep_unrounded,
        }
    }

    #[inline(always)]
    fn put(&mut self, p: PixelOut) {
        match self {
            Pixels::Frame { frame, unrounded } => {
                let (x, y, rgba, kept) = p;
                frame.set(x, y, rgba);
                if let (Some(buf), Some(v)) = (unrounded.as_mut(), kept) {
                    buf[(y * frame.width + x) as usize] = v;
                }
            }
            Pixels::Buffer { pixels, .. } => pixels.push(p),
        }
    }
}

/// The fixed model as the chain's evaluator: counters, the timer every texel read goes to, and
/// where the pixels go.
pub struct FixedEval<'a, T> {
    stages: &'a Stages,
    counters: Counters,
    timer: T,
    scratch: Scratch,
    pixels: Pixels,
}

impl<'a, T: Timer> FixedEval<'a, T> {
    fn new(stages: &'a Stages, timer: T, pixels: Pixels) -> Self {
        FixedEval {
            stages,
            counters: Counters::default(),
            timer,
            scratch: Scratch::default(),
            pixels,
        }
    }
}

impl<'a> FixedEval<'a, NoTiming> {
    /// A functional evaluator whose pixels are not kept (the caller keeps what it needs, and
    /// must not write pixels through it).
    pub(crate) fn detached(stages: &'a Stages) -> Self {
        let pixels = Pixels::Buffer {
            pixels: Vec::new(),
            keep_unrounded: false,
        };
        FixedEval::new(stages, NoTiming::default(), pixels)
    }
}

impl<T: Timer> Eval for FixedEval<'_, T> {
    type V<X: Repr> = Fx<X>;

    #[inline]
    fn run<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Fx<S::In>) -> Fx<S::Out> {
        let mut io = Io {
            sat: &mut self.counters.saturations,
            work: &mut NoReads,
            scratch: &mut self.scratch,
        };
        s.fixed(ctx, x, &mut io)
    }

    #[inline]
    fn run_quiet<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Fx<S::In>) -> Fx<S::Out> {
        self.run(s, ctx, x)
    }

    #[inline]
    fn sample<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<FetchIn>,
    ) -> Fx<S::Out> {
        let mut io = Io {
            sat: &mut self.counters.saturations,
            work: &mut self.timer,
            scratch: &mut self.scratch,
        };
        s.fixed(ctx, x, &mut io)
    }

    #[inline]
    fn fetch<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<FetchIn>,
        map: EffectMap,
    ) -> Fx<S::Out> {
        let effects = &mut self.counters.effects;
        let mut tee = Tee {
            inner: &mut self.timer,
            count: match map {
                EffectMap::Bump => &mut effects.bump,
                EffectMap::Env => &mut effects.env,
            },
        };
        let mut io = Io {
            sat: &mut self.counters.saturations,
            work: &mut tee,
            scratch: &mut self.scratch,
        };
        s.fixed(ctx, x, &mut io)
    }

    #[inline]
    fn zip2<A: Repr, B: Repr>(a: &Fx<A>, b: &Fx<B>) -> Fx<(A, B)> {
        (*a, *b)
    }
    #[inline]
    fn zip3<A: Repr, B: Repr, C: Repr>(a: &Fx<A>, b: &Fx<B>, c: &Fx<C>) -> Fx<(A, B, C)> {
        (*a, *b, *c)
    }
    #[inline]
    fn zip4<A: Repr, B: Repr, C: Repr, D: Repr>(
        a: &Fx<A>,
        b: &Fx<B>,
        c: &Fx<C>,
        d: &Fx<D>,
    ) -> Fx<(A, B, C, D)> {
        (*a, *b, *c, *d)
    }
    #[inline]
    fn pick<A: Repr, const N: usize>(x: &Fx<[A; N]>, i: usize) -> Fx<A>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        x[i]
    }
    #[inline]
    fn gather<A: Repr, const N: usize>(xs: &[Fx<A>; N]) -> Fx<[A; N]>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        *xs
    }
    #[inline]
    fn lift<X: Repr>(fixed: Fx<X>, _: X::Float, _: X::Float) -> Fx<X> {
        fixed
    }
    #[inline]
    fn facts<X: Facts>(x: &Fx<X>) -> X::Facts {
        X::of_fixed(x)
    }
}

impl<T: Timer> Evaluator for FixedEval<'_, T> {
    type PrimTag = ();

    #[inline]
    fn counters(&mut self) -> &mut Counters {
        &mut self.counters
    }
    #[inline]
    fn skip(planes: &Planes<i64>) -> bool {
        planes.rejected
    }
    #[inline]
    fn quad_event(&mut self, primitive: u32, x: u32, y: u32) {
        self.timer.quad(primitive, x, y);
    }
    #[inline]
    fn effect_ops(&mut self, ops: &crate::timing::effects::Ops) {
        self.timer.effect_ops(ops);
    }
    #[inline]
    fn begin_fragment(&mut self, texture: usize) {
        self.timer.begin_fragment(texture);
    }
    #[inline]
    fn texture(&mut self, id: usize) {
        self.timer.texture(id);
    }
    #[inline]
    fn end_fragment(&mut self) {
        self.timer.end_fragment();
    }

    #[inline(always)]
    fn write_color(&mut self, x: u32, y: u32, rgba: &[u8; 4], color: &[i64; 4]) {
        let kept = self.pixels.keeps_unrounded().then(|| {
            let f = &self.stages.filter.sampler.cfg.color;
            color.map(|c| f.to_f64(c))
        });
        self.pixels.put((x, y, *rgba, kept));
    }

    #[inline(always)]
    fn write_radiance(&mut self, x: u32, y: u32, rgba: &[u8; 4], l: &[i64; 3]) {
        let f = &self.stages.effects.cfg.radiance;
        let kept = radiance_levels(&l.map(|c| f.to_f64(c)));
        self.pixels.put((x, y, *rgba, Some(kept)));
    }
}

/// The fixed-point texture unit, generic over its filter and its timer (functional or cycle).
pub struct FixedPipeline<'a, F, T: Timer> {
    pub stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    eval: FixedEval<'a, T>,
    prims: Vec<PrimState<FixedEval<'a, T>>>,
    _filter: std::marker::PhantomData<F>,
}

impl<'a, F, T: Timer> FixedPipeline<'a, F, T> {
    pub fn new(stages: &'a Stages, scene: &'a SceneData, mut timer: T) -> Result<Self, SceneError> {
        scene.validate()?;
        scene.check_decoders(&stages.filter.sampler.cfg.decoders)?;
        let mut counters = Counters::default();
        let maps = if scene.has_effects() {
            let m = scene.effect_maps(&stages.effects)?;
            counters.saturations += &m.build;
            m.register(&stages.effects.cfg, &mut timer, &mut counters.effects);
            Some(m)
        } else {
            None
        };
        let n = scene.width as usize * scene.height as usize;
        let bg = scene.background.map(|c| c as f64);
        let pixels = Pixels::Frame {
            frame: Frame::for_output(
                scene.width,
                scene.height,
                scene.background,
                &stages.output.cfg,
            ),
            unrounded: maps.as_ref().map(|_| vec![bg; n]),
        };
        let mut eval = FixedEval::new(stages, timer, pixels);
        eval.counters = counters;
        Ok(FixedPipeline {
            stages,
            scene,
            maps,
            eval,
            prims: Vec::new(),
            _filter: std::marker::PhantomData,
        })
    }

    fn chain(&self) -> Chain<'_> {
        Chain {
            stages: self.stages,
            scene: self.scene,
            maps: self.maps.as_deref(),
        }
    }
}

/// Primitives per parallel task (a primitive's setup costs about as much as a few quads).
const PRIMS_PER_TASK: usize = 64;
/// Quads per parallel task: large enough to amortise the task, small enough to balance.
const QUADS_PER_TASK: usize = 256;

impl<'a, F, T> FixedPipeline<'a, F, T>
where
    F: FilterFor<FixedEval<'a, T>> + Sync,
    T: Timer + Send + Sync,
{
    /// Whether a run of `n` items is split over the rayon pool: functional mode only (a timer
    /// that forks), more than one thread, more than one task's worth of items.
    fn split(&self, n: usize, per_task: usize) -> bool {
        rayon::current_num_threads() > 1 && n > per_task && self.eval.timer.fork().is_some()
    }

    /// A fresh evaluator for a parallel task (its own counters, timer and pixel buffer).
    fn fork(&self, pixels: usize) -> FixedEval<'a, T> {
        let timer = self.eval.timer.fork().expect("checked by split");
        let buffer = Pixels::Buffer {
            pixels: Vec::with_capacity(pixels),
            keep_unrounded: self.eval.pixels.keeps_unrounded(),
        };
        FixedEval::new(self.stages, timer, buffer)
    }
}

impl<'a, F, T> Sink for FixedPipeline<'a, F, T>
where
    F: FilterFor<FixedEval<'a, T>> + Sync,
    T: Timer + Send + Sync,
{
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        check_primitive(self.scene, self.prims.len(), p)?;
        self.eval.timer.primitive();
        let cx = Chain {
            stages: self.stages,
            scene: self.scene,
            maps: self.maps.as_deref(),
        };
        let state = chain::primitive(cx, &mut self.eval, self.prims.len(), p);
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
            self.eval.timer.primitive();
        }
        let cx = self.chain();
        let base = self.prims.len();
        let parts: Vec<(Counters, Vec<PrimState<FixedEval<'a, T>>>)> = ps
            .par_chunks(PRIMS_PER_TASK)
            .enumerate()
            .map(|(i, chunk)| {
                let mut e = self.fork(0);
                let states = chunk
                    .iter()
                    .enumerate()
                    .map(|(j, p)| chain::primitive(cx, &mut e, base + i * PRIMS_PER_TASK + j, p))
                    .collect();
                (e.counters, states)
            })
            .collect();
        for (c, states) in parts {
            self.eval.counters += &c;
            self.prims.extend(states);
        }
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

    /// A run of quads, split over the rayon pool when there is more than one thread: every task
    /// has its own counters, timer (a forked one: see `timing::deferred` for the cycle model)
    /// and pixel buffer; the tasks are merged in task order, each as soon as it and those before
    /// it are done, so the bits do not depend on the thread count.
    fn quads(&mut self, qs: &[QuadIn]) -> Result<(), SceneError> {
        if !self.split(qs.len(), QUADS_PER_TASK) {
            for q in qs {
                self.quad(q)?;
            }
            return Ok(());
        }
        // The chain from the fields it borrows, so that the evaluator stays free to merge into.
        let cx = Chain {
            stages: self.stages,
            scene: self.scene,
            maps: self.maps.as_deref(),
        };
        let prims = &self.prims;
        let stages = self.stages;
        let keep_unrounded = self.eval.pixels.keeps_unrounded();
        let task = |chunk: &[QuadIn], timer: T| -> Result<FixedEval<'a, T>, SceneError> {
            let buffer = Pixels::Buffer {
                pixels: Vec::with_capacity(chunk.len() * 4),
                keep_unrounded,
            };
            let mut e = FixedEval::new(stages, timer, buffer);
            for q in chunk {
                chain::quad::<_, F>(cx, &mut e, prims, q)?;
            }
            Ok(e)
        };
        let chunks: Vec<&[QuadIn]> = qs.chunks(QUADS_PER_TASK).collect();
        let timers: Vec<Mutex<Option<T>>> = chunks
            .iter()
            .map(|_| Mutex::new(Some(self.eval.timer.fork().expect("checked by split"))))
            .collect();
        // Whoever finishes the next task in order merges it and any finished ones after it,
        // while the other workers go on with theirs: the in-order part (the cycle model's replay
        // of the logs) overlaps the functional work without a thread that only waits. The
        // workers take the tasks in trace order (a shared counter, not rayon's halving of the
        // range), so the tasks finish about in order and each is merged soon after it is done,
        // instead of the second half's logs waiting for the first half and being replayed at
        // the end, alone.
        let order = Mutex::new(MergeOrder {
            next: 0,
            done: BTreeMap::new(),
            merging: false,
        });
        let merged = Mutex::new((&mut self.eval, None::<SceneError>));
        // A finished task: queue it, and merge what is next in order unless another worker is.
        let finish = |i: usize, result: Result<FixedEval<'a, T>, SceneError>| {
            let mut o = order.lock().expect("no task panics");
            o.done.insert(i, result);
            if o.merging {
                return;
            }
            o.merging = true;
            loop {
                let next = o.next;
                let Some(result) = o.done.remove(&next) else {
                    o.merging = false;
                    return;
                };
                o.next += 1;
                drop(o);
                {
                    // Only the task holding `merging` gets here: this lock is never contended.
                    let mut m = merged.lock().expect("no task panics");
                    let (eval, error) = &mut *m;
                    match result {
                        Ok(e) if error.is_none() => absorb(eval, e),
                        Ok(_) => {}
                        Err(err) => {
                            error.get_or_insert(err);
                        }
                    }
                }
                o = order.lock().expect("no task panics");
            }
        };
        let dispatch = AtomicUsize::new(0);
        let workers = rayon::current_num_threads().min(chunks.len());
        (0..workers).into_par_iter().for_each(|_| loop {
            let i = dispatch.fetch_add(1, Ordering::Relaxed);
            let Some(chunk) = chunks.get(i) else { return };
            let Some(timer) = timers[i].lock().expect("no task panics").take() else {
                return;
            };
            finish(i, task(chunk, timer));
        });
        let (_, error) = merged.into_inner().expect("no task panics");
        error.map_or(Ok(()), Err)
    }
}

/// The finished tasks waiting for their turn to be merged.
struct MergeOrder<E> {
    next: usize,
    done: BTreeMap<usize, Result<E, SceneError>>,
    /// A task is merging (and will take what arrives meanwhile).
    merging: bool,
}

/// Fold a finished task into the pipeline's evaluator: its counters, its timer (in task order)
/// and the pixels it wrote.
fn absorb<'a, T: Timer>(eval: &mut FixedEval<'a, T>, e: FixedEval<'a, T>) {
    eval.counters += &e.counters;
    eval.timer.merge(e.timer);
    if let Pixels::Buffer { pixels, .. } = e.pixels {
        pixels.into_iter().for_each(|p| eval.pixels.put(p));
    }
}

impl<'a, F, T> Replay for FixedPipeline<'a, F, T>
where
    F: FilterFor<FixedEval<'a, T>> + Sync,
    T: Timer + TimingResult + Send + Sync,
{
    fn finish(self: Box<Self>) -> ReplayResult {
        let mut counters = self.eval.counters;
        // The timer saw every read; the sampler's share is what the effect maps did not read.
        let mut work = self.eval.timer.work();
        for w in [counters.effects.bump, counters.effects.env] {
            work.probes -= w.probes.min(work.probes);
            work.bilinear_samples -= w.bilinear_samples.min(work.bilinear_samples);
            work.texel_reads -= w.texel_reads.min(work.texel_reads);
        }
        counters.sampler.work = work;
        let mut timer = self.eval.timer;
        let timing = timer.timing(counters.sampler.fragments);
        let misses = timer.misses();
        let Pixels::Frame { frame, unrounded } = self.eval.pixels else {
            unreachable!("the pipeline's own evaluator writes into the frame")
        };
        ReplayResult {
            frame,
            counters,
            color: unrounded,
            timing,
            misses,
        }
    }
}

/// Builds the fixed pipeline of the filter a model chooses.
struct FixedFor<'a, T> {
    stages: &'a Stages,
    scene: &'a SceneData,
    timer: T,
}

impl<'a, T: Timer + TimingResult + Send + Sync + 'a> FilterVisitor for FixedFor<'a, T> {
    type Output = Result<Box<dyn Replay + 'a>, SceneError>;

    fn twins<F: Filter>(self) -> Self::Output {
        Ok(Box::new(FixedPipeline::<Twins<F>, T>::new(
            self.stages,
            self.scene,
            self.timer,
        )?))
    }

    fn float_only<F: FloatOnlyFilter>(self) -> Self::Output {
        Err(SceneError::NoFixedModel { filter: F::NAME })
    }
}

/// The fixed-point texture unit for the model's filter, chosen once: functional (no timing).
pub fn fixed_replay<'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
) -> Result<Box<dyn Replay + 'a>, SceneError> {
    let timer = NoTiming::default();
    filter::visit(
        stages.filter.cfg.kind,
        FixedFor {
            stages,
            scene,
            timer,
        },
    )
}

/// The fixed-point texture unit with the cycle model (the same image, plus timing counters).
pub fn timed_replay<'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
    timing: &TimingConfig,
) -> Result<Box<dyn Replay + 'a>, SceneError> {
    timed_replay_with(stages, scene, timing, false)
}

/// The fixed-point texture unit with the cycle model, keeping the last-level misses (in the
/// result's `misses`) when `record_misses` is set.
pub fn timed_replay_with<'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
    timing: &TimingConfig,
    record_misses: bool,
) -> Result<Box<dyn Replay + 'a>, SceneError> {
    scene.check_line_bytes(timing.line_bytes())?;
    let mut model = CycleModel::new(timing, &stages.effects.cfg, &scene.textures);
    if record_misses {
        model.record_misses();
    }
    filter::visit(
        stages.filter.cfg.kind,
        FixedFor {
            stages,
            scene,
            timer: Deferred::new(model),
        },
    )
}
