//! The stage interface: what every stage of the texture unit, colour or effect, provides, and
//! what evaluates a chain of them.
//!
//! A stage is written once, in its own file, as an implementation of [`Stage`]: its fixed-point
//! kernel, its float (f64) twin of the same algorithm, the dequantization of its outputs, and
//! its compare rule (the signals it reports and the local error bound its widths imply). The
//! quad loop that chains the stages (`texsim-pipeline`'s `chain`) is written once too, generic
//! over an [`Eval`]uator: the fixed model (with or without the cycle model), the float
//! reference, or the compare, which runs all three evaluations of every stage side by side.
//!
//! Contract for every stage:
//! - `fixed` uses integer arithmetic only, names the output format of every rounding, counts
//!   every saturation in `io.sat`, reports every texel it reads to `io.work`, never panics on
//!   any input and allocates nothing (buffers it needs are in `io.scratch`);
//! - `float` computes the same algorithm on f64 with no quantization;
//! - `dequantize` gives the numbers the fixed outputs stand for (discrete outputs such as a
//!   level or a probe count are kept as they are);
//! - `shadow` is the float twin evaluated on the fixed model's dequantized inputs (a stage that
//!   reads tables built at the model's widths reads those, dequantized);
//! - `check` reports, for the compare, each output signal end to end (fixed against float) and
//!   locally (dequantized fixed against shadow, with the bound the widths imply).
//! - `input_fields` and `output_fields` list every field of the fixed input and output (name,
//!   model key of its format, value) in a fixed order, for test vectors (`words`); `UNIT` names
//!   the stage there, uniquely.

use std::fmt::Debug;
use std::marker::PhantomData;

use super::aniso::AnisoOut;
use super::frame::{LocalFrame, PrimGeom};
use super::interp::FragmentUv;
use super::lod::LodOut;
use super::roughness::{Cov, RoughTexel};
use super::sampler::Work;
use super::setup::Planes;
use super::surface::Surface;
use super::words::Fields;
use crate::fixed::Format;
use crate::signals::{Saturations, Signal};

/// A value of the chain in both number systems: `Fixed` in the fixed-point model (raw integers
/// at their formats), `Float` in the float reference.
pub trait Repr: 'static {
    type Fixed: Copy + Default + Debug;
    type Float: Copy + Default + Debug;
}

/// The fixed model's raw value of a value.
pub type Fx<X> = <X as Repr>::Fixed;
/// The float reference's value of a value.
pub type Fl<X> = <X as Repr>::Float;

/// A number: `i64` raw in the fixed model, `f64` in the float reference. The chain's generic
/// structs take it as their parameter to name their representation: `FragmentUv<Num>` is a
/// `FragmentUv<i64>` in the fixed model and a `FragmentUv<f64>` in the reference.
pub enum Num {}

impl Repr for Num {
    type Fixed = i64;
    type Float = f64;
}

/// A value that is the same in both number systems (trace inputs, output levels).
pub struct Same<T>(PhantomData<T>);

impl<T: Copy + Default + Debug + 'static> Repr for Same<T> {
    type Fixed = T;
    type Float = T;
}

impl<A: Repr, const N: usize> Repr for [A; N]
where
    [A::Fixed; N]: Default,
    [A::Float; N]: Default,
{
    type Fixed = [A::Fixed; N];
    type Float = [A::Float; N];
}

macro_rules! tuple_repr {
    ($($t:ident),+) => {
        impl<$($t: Repr),+> Repr for ($($t,)+) {
            type Fixed = ($($t::Fixed,)+);
            type Float = ($($t::Float,)+);
        }
    };
}
tuple_repr!(A, B);
tuple_repr!(A, B, C);
tuple_repr!(A, B, C, D);

macro_rules! numeric_repr {
    ($($t:ident),*) => {
        $(impl Repr for $t<Num> {
            type Fixed = $t<i64>;
            type Float = $t<f64>;
        })*
    };
}
numeric_repr!(Planes, FragmentUv, LodOut, AnisoOut, PrimGeom, LocalFrame, RoughTexel, Cov, Surface);

/// A texel-reading stage's input: the fragment (its coordinates) and the selection made for the
/// map it reads (levels, probe count, probe step).
pub type FetchIn = (FragmentUv<Num>, AnisoOut<Num>);

/// Reusable buffers of the kernels that need a list (the law-of-total-covariance blend of a
/// footprint's roughness texels), so that no stage allocates per fragment.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    pub rough_fixed: Vec<(u64, RoughTexel<i64>)>,
    pub rough_float: Vec<(f64, RoughTexel<f64>)>,
}

/// What a fixed kernel writes besides its result: saturation counters, texel reads, and the
/// scratch buffers it may reuse.
pub struct Io<'a, W> {
    pub sat: &'a mut Saturations,
    pub work: &'a mut W,
    pub scratch: &'a mut Scratch,
}

/// One stage of the texture unit. See the module documentation for the contract.
pub trait Stage {
    /// The stage's name in the compare report ("the first stage whose outputs differed").
    const NAME: &'static str;
    /// The stage's own name, unique among the stages: its test vectors' name (`NAME` groups
    /// several stages in the compare report).
    const UNIT: &'static str;
    /// What the stage reads besides its inputs, the same in every evaluation: a texture and its
    /// addressing, a map's size, a quad's position, a material's constants.
    type Ctx<'a>: Copy;
    type In: Repr;
    type Out: Repr;

    /// The fixed-point kernel.
    fn fixed<W: Work>(
        &self,
        ctx: Self::Ctx<'_>,
        x: &Fx<Self::In>,
        io: &mut Io<'_, W>,
    ) -> Fx<Self::Out>;

    /// The float twin: the same algorithm in f64.
    fn float(&self, ctx: Self::Ctx<'_>, x: &Fl<Self::In>, scratch: &mut Scratch) -> Fl<Self::Out>;

    /// The numbers the fixed outputs stand for.
    fn dequantize(&self, y: &Fx<Self::Out>) -> Fl<Self::Out>;

    /// The float twin on the fixed model's dequantized inputs.
    fn shadow(&self, ctx: Self::Ctx<'_>, x: &Fl<Self::In>, scratch: &mut Scratch) -> Fl<Self::Out> {
        self.float(ctx, x, scratch)
    }

    /// Compare: report every output signal end to end and locally.
    fn check<C: Checks>(&self, ctx: Self::Ctx<'_>, r: &Evaluated<'_, Self>, c: &mut C);

    /// List the fields of a fixed input word for test vectors (`words`): the same fields in the
    /// same order whatever the values. What the stage reads besides (`Ctx`: a texture, a quad's
    /// position, a material's constants) is not part of the word.
    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields);

    /// List the fields of a fixed output word, as [`input_fields`](Self::input_fields).
    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields);

    /// The tables (ROMs) the unit reads besides its words, the same for every item: their
    /// entries go beside the stage's test vectors, for a testbench to load (`docs/rtl.md`).
    fn roms(&self) -> Vec<Rom> {
        Vec::new()
    }

    /// The values of the context a testbench must hold as its own state to run the unit (a
    /// texture's size), by name; none for most stages. Recorded with the test vectors.
    fn context(&self, _ctx: Self::Ctx<'_>) -> Vec<(&'static str, u64)> {
        Vec::new()
    }

    /// Whether the fixed and float outputs took a discrete decision differently (a level or a
    /// probe count). Recorded for stages whose signals are not compared themselves (a map's
    /// selection), as an explanation of the final colour.
    fn flipped(&self, _fixed: &Fx<Self::Out>, _float: &Fl<Self::Out>) -> bool {
        false
    }
}

/// A table a unit reads (a ROM): unsigned entries of `width` bits, each standing for
/// entry / 2^`frac_bits`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rom {
    /// The table's name, unique within its stage (the vectors' file is `STAGE.NAME.hex`).
    pub name: &'static str,
    pub width: u32,
    pub frac_bits: u32,
    pub entries: Vec<u64>,
}

/// One stage's three evaluations, for its compare rule.
pub struct Evaluated<'a, S: Stage + ?Sized> {
    pub fixed_in: &'a Fx<S::In>,
    pub float_in: &'a Fl<S::In>,
    /// The fixed input dequantized: what the shadow ran on.
    pub shadow_in: &'a Fl<S::In>,
    pub fixed: &'a Fx<S::Out>,
    pub float: &'a Fl<S::Out>,
    pub shadow: &'a Fl<S::Out>,
    /// The fixed output dequantized.
    pub dequantized: &'a Fl<S::Out>,
}

/// Discrete decisions the compare counts separately.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// The colour selection chose a different level pair.
    LodLevel,
    /// The colour selection chose a different probe count.
    ProbeCount,
}

/// What a stage's compare rule reports to (the compare in `texsim-pipeline` implements it).
pub trait Checks {
    /// The following values belong to pixel `k` of the quad (for stages that work per quad;
    /// values of pixels that are not covered are not compared).
    fn pixel(&mut self, k: usize);
    /// One value end to end: the fixed raw value at `fmt` against the float reference.
    fn end_to_end(&mut self, signal: Signal, fmt: &Format, fixed: i64, float: f64);
    /// One local difference (dequantized fixed against the shadow) and the bound the widths
    /// imply; `flip`: a discrete decision of this stage lies at its boundary.
    fn local(&mut self, signal: Signal, diff: f64, bound: f64, flip: bool);
    /// A counted decision and whether fixed and float took it differently.
    fn decision(&mut self, d: Decision, flipped: bool);
    /// The final colour of the fragment in both systems, and the largest difference (in output
    /// levels) of the unrounded values over the channels where they differ.
    fn output(&mut self, fixed: [u8; 4], float: [u8; 4], unrounded_diff: f64);
}

/// The counted facts of a value, from whichever evaluation an evaluator counts (the fixed
/// model's, or the float reference's in a reference run).
pub trait Facts: Repr {
    type Facts;
    fn of_fixed(x: &Self::Fixed) -> Self::Facts;
    fn of_float(x: &Self::Float) -> Self::Facts;
}

/// What a selection's counters need: whether it reads two levels, and its probe count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SelectionFacts {
    pub two_levels: bool,
    pub probes: u32,
}

impl Facts for AnisoOut<Num> {
    type Facts = SelectionFacts;
    fn of_fixed(x: &AnisoOut<i64>) -> SelectionFacts {
        SelectionFacts {
            two_levels: x.lod.frac != 0,
            probes: x.probes,
        }
    }
    fn of_float(x: &AnisoOut<f64>) -> SelectionFacts {
        SelectionFacts {
            two_levels: x.lod.frac != 0.0,
            probes: x.probes,
        }
    }
}

impl Facts for Planes<Num> {
    /// Whether the primitive was rejected (zero area).
    type Facts = bool;
    fn of_fixed(x: &Planes<i64>) -> bool {
        x.rejected
    }
    fn of_float(x: &Planes<f64>) -> bool {
        x.rejected
    }
}

impl Facts for LocalFrame<Num> {
    /// Whether a main-direction frame fell back at a pole.
    type Facts = bool;
    fn of_fixed(x: &LocalFrame<i64>) -> bool {
        x.fallback
    }
    fn of_float(x: &LocalFrame<f64>) -> bool {
        x.fallback
    }
}

/// Which effect map a fetch reads (for its counters and the cycle model).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EffectMap {
    Bump,
    Env,
}

/// What evaluates a chain of stages: the fixed model, the float reference, or the compare of
/// the two. `V<X>` is a value as the evaluator carries it.
pub trait Eval {
    type V<X: Repr>: Copy;

    /// Evaluate a stage (and, in the compare, check it).
    fn run<S: Stage>(&mut self, s: &S, ctx: S::Ctx<'_>, x: &Self::V<S::In>) -> Self::V<S::Out>;
    /// Evaluate a stage whose outputs are compared only through the stages after it (its
    /// discrete decisions are recorded).
    fn run_quiet<S: Stage>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Self::V<S::In>,
    ) -> Self::V<S::Out>;
    /// Evaluate a stage that reads the colour texture.
    fn sample<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Self::V<FetchIn>,
    ) -> Self::V<S::Out>;
    /// Evaluate a stage that reads an effect map.
    fn fetch<S: Stage<In = FetchIn>>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Self::V<FetchIn>,
        map: EffectMap,
    ) -> Self::V<S::Out>;

    fn zip2<A: Repr, B: Repr>(a: &Self::V<A>, b: &Self::V<B>) -> Self::V<(A, B)>;
    fn zip3<A: Repr, B: Repr, C: Repr>(
        a: &Self::V<A>,
        b: &Self::V<B>,
        c: &Self::V<C>,
    ) -> Self::V<(A, B, C)>;
    fn zip4<A: Repr, B: Repr, C: Repr, D: Repr>(
        a: &Self::V<A>,
        b: &Self::V<B>,
        c: &Self::V<C>,
        d: &Self::V<D>,
    ) -> Self::V<(A, B, C, D)>;
    /// Element `i` of an array value.
    fn pick<A: Repr, const N: usize>(x: &Self::V<[A; N]>, i: usize) -> Self::V<A>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default;
    /// An array value of its elements.
    fn gather<A: Repr, const N: usize>(xs: &[Self::V<A>; N]) -> Self::V<[A; N]>
    where
        [A::Fixed; N]: Default,
        [A::Float; N]: Default;
    /// A value known in both systems (a constant): fixed raw, float, and the fixed raw
    /// dequantized.
    fn lift<X: Repr>(fixed: Fx<X>, float: Fl<X>, dequantized: Fl<X>) -> Self::V<X>;
    /// The counted facts of a value.
    fn facts<X: Facts>(x: &Self::V<X>) -> X::Facts;
}

/// A stage with a float reference only (EWA): only a reference evaluator runs it.
pub trait ReferenceStage {
    type Ctx<'a>: Copy;
    type In: Repr;
    type Out: Repr;
    /// The stage's float result; it counts the texels it reads in `work`.
    fn float(
        &self,
        ctx: Self::Ctx<'_>,
        x: &Fl<Self::In>,
        work: &mut crate::stages::sampler::SampleWork,
    ) -> Fl<Self::Out>;
}

/// An evaluator of the float reference alone, which can also run reference-only stages.
pub trait ReferenceEval: Eval {
    fn reference<S: ReferenceStage>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Self::V<S::In>,
    ) -> Self::V<S::Out>;
}

/// The largest componentwise difference of two vectors.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The Euclidean length of a 3-vector.
pub fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
