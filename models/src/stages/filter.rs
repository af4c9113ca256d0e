//! The texture filters: which stages select the colour texture's levels and sample it, and which
//! selection the effect maps' fetches use.
//!
//! A filter is a type implementing [`Filter`] (every stage has a fixed kernel and a float twin)
//! or [`FloatOnlyFilter`] (a float reference only, such as EWA), in the file of its sampling
//! stage. Registering it is one arm of [`visit`] and one `FilterKind` variant; the pipeline's
//! chain, the float reference and the compare run it without further change.

use std::marker::PhantomData;

use super::aniso::{AnisoOut, AnisoUnit};
use super::ewa::Ewa;
use super::interp::FragmentUv;
use super::lod::{LodUnit, TexDims};
use super::probe::{Anisotropic, ProbeUnit};
use super::sampler::{SamplerUnit, TexelSource, Trilinear};
use super::{Eval, FetchIn, Num, ReferenceEval, SelectionFacts};
use crate::config::{FilterConfig, FilterKind, ModelConfig};

/// The built units every filter may use: the isotropic LOD, the anisotropic selection, the
/// trilinear sampler and the probe loop (which also walks the effect maps' footprints).
#[derive(Clone, Debug)]
pub struct FilterUnits {
    pub cfg: FilterConfig,
    pub lod: LodUnit,
    pub aniso: AnisoUnit,
    pub sampler: SamplerUnit,
    pub probe: ProbeUnit,
}

impl FilterUnits {
    pub fn new(cfg: &ModelConfig) -> Result<Self, String> {
        Ok(FilterUnits {
            cfg: cfg.filter.clone(),
            lod: LodUnit::new(&cfg.lod, cfg.interp.deriv)?,
            aniso: AnisoUnit::new(cfg)?,
            sampler: SamplerUnit::new(&cfg.sampler, cfg.interp.uv, cfg.lod.lambda.frac_bits),
            probe: ProbeUnit::new(cfg),
        })
    }
}

/// A filter with a fixed-point model: a selection stage and a sampling stage, evaluated by any
/// evaluator.
pub trait Filter: 'static {
    const NAME: &'static str;
    /// The selection (levels, probe count, probe step) for a map of size `dims`; `quiet` for an
    /// effect map's selection, which the compare judges through the fetch it feeds.
    fn select<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
        quiet: bool,
    ) -> E::V<AnisoOut<Num>>;
    /// The colour texture's filtered colour at the selection.
    fn sample<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        x: &E::V<FetchIn>,
    ) -> E::V<[Num; 4]>;
}

/// A filter with a float reference only: a reference evaluator runs it, the fixed pipelines and
/// the compare refuse it before any fragment.
pub trait FloatOnlyFilter: 'static {
    const NAME: &'static str;
    /// The colour texture's filtered colour.
    fn colour<E: ReferenceEval>(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        frag: &E::V<FragmentUv<Num>>,
    ) -> E::V<[Num; 4]>;
    /// The selection the effect maps use.
    fn select_map<E: ReferenceEval>(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
    ) -> E::V<AnisoOut<Num>>;
}

/// What the chain calls: a filter as evaluator `E` runs it.
pub trait FilterFor<E: Eval> {
    const NAME: &'static str;
    /// The colour texture's filtered colour, and the facts of its selection if it made one.
    fn colour(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        frag: &E::V<FragmentUv<Num>>,
    ) -> (E::V<[Num; 4]>, Option<SelectionFacts>);
    /// The selection an effect map's fetch uses, for the map's size.
    fn select_map(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
    ) -> E::V<AnisoOut<Num>>;
}

/// A [`Filter`] as the chain runs it (with every evaluator).
pub struct Twins<F>(PhantomData<fn() -> F>);

/// A [`FloatOnlyFilter`] as the chain runs it (with reference evaluators only).
pub struct FloatOnly<F>(PhantomData<fn() -> F>);

impl<E: Eval, F: Filter> FilterFor<E> for Twins<F> {
    const NAME: &'static str = F::NAME;

    #[inline]
    fn colour(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        frag: &E::V<FragmentUv<Num>>,
    ) -> (E::V<[Num; 4]>, Option<SelectionFacts>) {
        let sel = F::select(e, u, src.dims, frag, false);
        let facts = E::facts(&sel);
        (F::sample(e, u, src, &E::zip2(frag, &sel)), Some(facts))
    }

    #[inline]
    fn select_map(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
    ) -> E::V<AnisoOut<Num>> {
        F::select(e, u, dims, frag, true)
    }
}

impl<E: ReferenceEval, F: FloatOnlyFilter> FilterFor<E> for FloatOnly<F> {
    const NAME: &'static str = F::NAME;

    fn colour(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        frag: &E::V<FragmentUv<Num>>,
    ) -> (E::V<[Num; 4]>, Option<SelectionFacts>) {
        (F::colour(e, u, src, frag), None)
    }

    fn select_map(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
    ) -> E::V<AnisoOut<Num>> {
        F::select_map(e, u, dims, frag)
    }
}

/// What is done with the filter a model chooses.
pub trait FilterVisitor {
    type Output;
    fn twins<F: Filter>(self) -> Self::Output;
    fn float_only<F: FloatOnlyFilter>(self) -> Self::Output;
}

/// The one place where a filter kind becomes a filter type.
pub fn visit<V: FilterVisitor>(kind: FilterKind, v: V) -> V::Output {
    match kind {
        FilterKind::Trilinear => v.twins::<Trilinear>(),
        FilterKind::Footprint | FilterKind::Ext => v.twins::<Anisotropic>(),
        FilterKind::Ewa => v.float_only::<Ewa>(),
    }
}
