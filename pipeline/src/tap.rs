//! The fixed model with a tap on chosen stages: the chain evaluated exactly as the fixed
//! pipeline does, and at each call of a chosen stage's kernel the tap sees the stage, its
//! context, its fixed input and the output the kernel made. Test vectors record what the tap
//! sees; the per-stage verifier re-evaluates a stage on another implementation's inputs. Both
//! therefore come from the very kernel calls that make the image.
//!
//! It runs in trace order on one thread (the bytes do not depend on the thread count), and
//! keeps no pixels: what it gives is the tap's.

use texsim_models::stages::filter::{
    self, Filter, FilterFor, FilterVisitor, FloatOnlyFilter, Twins,
};
use texsim_models::stages::interp::QUAD_PIXELS;
use texsim_models::stages::setup::Planes;
use texsim_models::stages::{EffectMap, Eval, Facts, FetchIn, Fx, Repr, Stage};

use crate::chain::{self, check_primitive, Chain, Evaluator, PrimState};
use crate::counters::Counters;
use crate::effects::EffectMaps;
use crate::fixed::FixedEval;
use crate::scene::{PrimitiveIn, QuadIn, SceneData, SceneError, Sink};
use crate::stages::Stages;
use crate::timing::NoTiming;

/// Every stage with a fixed kernel, by its unit name (`Stage::UNIT`), in pipeline order.
pub const UNITS: &[&str] = &[
    "setup",
    "geom",
    "interp",
    "lod",
    "aniso",
    "sampler",
    "probe",
    "frame",
    "bump",
    "bump-groups",
    "surface",
    "env",
    "env-fetch",
    "env-mixture",
    "highlight",
    "radiance",
    "output",
    "display",
];

/// Where a stage call happens: the primitive, and for a quad's stages the quad and (for a
/// fragment's) the pixel of the quad.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Place {
    pub primitive: usize,
    /// The quad's upper-left pixel.
    pub quad: Option<(u32, u32)>,
    /// The pixel of the quad (0..4, coverage-bit order).
    pub pixel: Option<usize>,
}

impl Place {
    /// What the stage works per: `primitive`, `quad` or `fragment`.
    pub fn per(&self) -> &'static str {
        match (self.quad, self.pixel) {
            (None, _) => "primitive",
            (Some(_), None) => "quad",
            (Some(_), Some(_)) => "fragment",
        }
    }

    /// The screen position of a fragment's pixel.
    pub fn pixel_xy(&self) -> Option<(u32, u32)> {
        let ((x, y), k) = (self.quad?, self.pixel?);
        let (dx, dy) = QUAD_PIXELS[k];
        Some((x + dx, y + dy))
    }
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "primitive {}", self.primitive)?;
        if let Some((x, y)) = self.quad {
            write!(f, ", quad ({x}, {y})")?;
        }
        if let (Some(k), Some((x, y))) = (self.pixel, self.pixel_xy()) {
            write!(f, ", pixel {k} at ({x}, {y})")?;
        }
        Ok(())
    }
}

/// What sees the chosen stages' calls.
pub trait Tap {
    /// Whether the calls of stage `unit` are wanted now (false once a stage has enough).
    fn wants(&self, unit: &str) -> bool;
    /// Whether no stage wants more calls (the remaining quads are skipped).
    fn done(&self) -> bool;
    /// One call of a wanted stage: its input `x` and the output `y` its kernel made from it.
    fn observe<S: Stage>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<S::In>,
        y: &Fx<S::Out>,
        at: Place,
    );
}

/// The pixels whose quads are evaluated: X0, Y0, X1, Y1 inclusive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl Window {
    /// Whether a quad has a covered pixel in the window.
    fn holds(&self, q: &QuadIn) -> bool {
        QUAD_PIXELS.iter().enumerate().any(|(k, (dx, dy))| {
            let (x, y) = (q.x + dx, q.y + dy);
            q.coverage >> k & 1 == 1
                && (self.x0..=self.x1).contains(&x)
                && (self.y0..=self.y1).contains(&y)
        })
    }
}

/// The fixed model's evaluator with a tap.
pub struct TapEval<'a, P> {
    inner: FixedEval<'a, NoTiming>,
    tap: P,
    at: Place,
}

impl<P: Tap> TapEval<'_, P> {
    #[inline]
    fn seen<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Fx<S::In>, y: &Fx<S::Out>) {
        if self.tap.wants(S::UNIT) {
            self.tap.observe(s, ctx, x, y, self.at);
        }
    }
}

type Inner<'a> = FixedEval<'a, NoTiming>;

impl<P: Tap> Eval for TapEval<'_, P> {
    type V<X: Repr> = Fx<X>;

    fn run<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Fx<S::In>) -> Fx<S::Out> {
        let y = self.inner.run(s, ctx, x);
        self.seen(s, ctx, x, &y);
        y
    }

    fn run_quiet<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Fx<S::In>) -> Fx<S::Out> {
        self.run(s, ctx, x)
    }

    fn sample<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<FetchIn>,
    ) -> Fx<S::Out> {
        let y = self.inner.sample(s, ctx, x);
        self.seen(s, ctx, x, &y);
        y
    }

    fn fetch<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<FetchIn>,
        map: EffectMap,
    ) -> Fx<S::Out> {
        let y = self.inner.fetch(s, ctx, x, map);
        self.seen(s, ctx, x, &y);
        y
    }

    fn zip2<A: Repr, B: Repr>(a: &Fx<A>, b: &Fx<B>) -> Fx<(A, B)> {
        Inner::zip2::<A, B>(a, b)
    }
    fn zip3<A: Repr, B: Repr, C: Repr>(a: &Fx<A>, b: &Fx<B>, c: &Fx<C>) -> Fx<(A, B, C)> {
        Inner::zip3::<A, B, C>(a, b, c)
    }
    fn zip4<A: Repr, B: Repr, C: Repr, D: Repr>(
        a: &Fx<A>,
        b: &Fx<B>,
        c: &Fx<C>,
        d: &Fx<D>,
    ) -> Fx<(A, B, C, D)> {
        Inner::zip4::<A, B, C, D>(a, b, c, d)
    }
    fn pick<A: Repr, const N: usize>(x: &Fx<[A; N]>, i: usize) -> Fx<A>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        Inner::pick::<A, N>(x, i)
    }
    fn gather<A: Repr, const N: usize>(xs: &[Fx<A>; N]) -> Fx<[A; N]>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default,
    {
        Inner::gather::<A, N>(xs)
    }
    fn lift<X: Repr>(fixed: Fx<X>, float: X::Float, dequantized: X::Float) -> Fx<X> {
        Inner::lift::<X>(fixed, float, dequantized)
    }
    fn facts<X: Facts>(x: &Fx<X>) -> X::Facts {
        Inner::facts::<X>(x)
    }
}

impl<P: Tap> Evaluator for TapEval<'_, P> {
    type PrimTag = ();

    fn counters(&mut self) -> &mut Counters {
        self.inner.counters()
    }
    fn skip(planes: &Planes<i64>) -> bool {
        planes.rejected
    }
    fn begin_primitive(&mut self, index: usize) {
        self.at = Place {
            primitive: index,
            quad: None,
            pixel: None,
        };
    }
    fn begin_quad(&mut self, q: &QuadIn, _: &[Option<(u32, u32)>; 4], _: &()) {
        self.at = Place {
            primitive: q.primitive as usize,
            quad: Some((q.x, q.y)),
            pixel: None,
        };
    }
    fn at_pixel(&mut self, k: usize) {
        self.at.pixel = Some(k);
    }
    fn at_quad(&mut self) {
        self.at.pixel = None;
    }
    // The tap keeps what it needs; no pixels are kept.
    fn write_color(&mut self, _: u32, _: u32, _: &[u8; 4], _: &[i64; 4]) {}
    fn write_radiance(&mut self, _: u32, _: u32, _: &[u8; 4], _: &[i64; 3]) {}
}

/// A trace's run through the tapped model: a sink, and at the end the tap.
pub trait TapRun<P>: Sink {
    fn finish(self: Box<Self>) -> P;
}

struct TapPipeline<'a, F, P: Tap> {
    stages: &'a Stages,
    scene: &'a SceneData,
    maps: Option<std::sync::Arc<EffectMaps>>,
    eval: TapEval<'a, P>,
    prims: Vec<PrimState<TapEval<'a, P>>>,
    window: Option<Window>,
    _filter: std::marker::PhantomData<F>,
}

impl<'a, F: FilterFor<TapEval<'a, P>>, P: Tap> Sink for TapPipeline<'a, F, P> {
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

    /// A quad outside the window, or after every stage has its items, is checked and skipped:
    /// no quad depends on another.
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        if self.eval.tap.done() || self.window.is_some_and(|w| !w.holds(q)) {
            return chain::check_quad(self.scene, self.prims.len(), q);
        }
        let cx = Chain {
            stages: self.stages,
            scene: self.scene,
            maps: self.maps.as_deref(),
        };
        chain::quad::<_, F>(cx, &mut self.eval, &self.prims, q)
    }
}

impl<'a, F: FilterFor<TapEval<'a, P>>, P: Tap> TapRun<P> for TapPipeline<'a, F, P> {
    fn finish(self: Box<Self>) -> P {
        self.eval.tap
    }
}

struct TapFor<'a, P> {
    stages: &'a Stages,
    scene: &'a SceneData,
    tap: P,
    window: Option<Window>,
}

impl<'a, P: Tap + 'a> FilterVisitor for TapFor<'a, P> {
    type Output = Result<Box<dyn TapRun<P> + 'a>, SceneError>;

    fn twins<F: Filter>(self) -> Self::Output {
        self.scene.validate()?;
        self.scene
            .check_decoders(&self.stages.filter.sampler.cfg.decoders)?;
        let maps = if self.scene.has_effects() {
            Some(self.scene.effect_maps(&self.stages.effects)?)
        } else {
            None
        };
        Ok(Box::new(TapPipeline::<Twins<F>, P> {
            stages: self.stages,
            scene: self.scene,
            maps,
            eval: TapEval {
                inner: FixedEval::detached(self.stages),
                tap: self.tap,
                at: Place::default(),
            },
            prims: Vec::new(),
            window: self.window,
            _filter: std::marker::PhantomData,
        }))
    }

    fn float_only<F: FloatOnlyFilter>(self) -> Self::Output {
        Err(SceneError::NoFixedModel { filter: F::NAME })
    }
}

/// The fixed model of the model's filter with `tap` on its stages; with a window, only the
/// quads with a covered pixel in it are evaluated (every primitive is set up).
pub fn tapped_replay<'a, P: Tap + 'a>(
    stages: &'a Stages,
    scene: &'a SceneData,
    tap: P,
    window: Option<Window>,
) -> Result<Box<dyn TapRun<P> + 'a>, SceneError> {
    filter::visit(
        stages.filter.cfg.kind,
        TapFor {
            stages,
            scene,
            tap,
            window,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use texsim_models::stages::aniso::AnisoUnit;
    use texsim_models::stages::bump::BumpMap;
    use texsim_models::stages::envmap::{EnvMap, EnvUnit};
    use texsim_models::stages::frame::{FrameUnit, GeomUnit};
    use texsim_models::stages::highlight::HighlightUnit;
    use texsim_models::stages::interp::InterpUnit;
    use texsim_models::stages::lod::LodUnit;
    use texsim_models::stages::mixture::{BumpGroups, EnvMixture};
    use texsim_models::stages::output::OutputUnit;
    use texsim_models::stages::probe::ProbeUnit;
    use texsim_models::stages::radiance::{DisplayUnit, RadianceUnit};
    use texsim_models::stages::sampler::SamplerUnit;
    use texsim_models::stages::setup::SetupUnit;
    use texsim_models::stages::surface::SurfaceUnit;

    #[test]
    fn the_unit_list_names_every_stage_once() {
        let units = [
            SetupUnit::UNIT,
            GeomUnit::UNIT,
            InterpUnit::UNIT,
            LodUnit::UNIT,
            AnisoUnit::UNIT,
            SamplerUnit::UNIT,
            ProbeUnit::UNIT,
            FrameUnit::UNIT,
            BumpMap::UNIT,
            BumpGroups::UNIT,
            SurfaceUnit::UNIT,
            EnvUnit::UNIT,
            EnvMap::UNIT,
            EnvMixture::UNIT,
            HighlightUnit::UNIT,
            RadianceUnit::UNIT,
            OutputUnit::UNIT,
            DisplayUnit::UNIT,
        ];
        assert_eq!(units.as_slice(), UNITS);
    }
}
