//! The texture filters: which stages select the colour texture's levels and sample it, and which
//! selection the effect maps' fetches use.
//!
//! A filter is a type implementing [`Filter`] (every stage has a fixed kernel and a float twin)
//! or [`FloatOnlyFilter`] (a float reference only, such as EWA), in the file of its sampling
//! stage. Registering it is one arm of [`visit`] and one `FilterKind` variant; the pipeline's
//! chain, the float reference and the compare run it without further change.

use super::lod::LodConfig;
use crate::cost::{bits, Datapath, Op};
use crate::error::KeyError;
use std::marker::PhantomData;

use super::aniso::{AnisoOut, AnisoUnit};
use super::ewa::Ewa;
use super::interp::FragmentUv;
use super::lod::{LodUnit, TexDims};
use super::probe::{Anisotropic, ProbeUnit};
use super::sampler::{SamplerUnit, TexelSource, Trilinear};
use super::{Eval, FetchIn, Num, ReferenceEval, SelectionFacts};
use serde::{Deserialize, Serialize};

use crate::config::ModelConfig;
use crate::fixed::{check_formats, Format};

/// Which texture filter the texture unit runs. Only this choice (and the effects a scene uses)
/// changes the structure of the pipeline; everything else is data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// Isotropic trilinear: one probe, λ from the longer footprint axis.
    #[default]
    Trilinear,
    /// Footprint assembly (Schilling, Texram): N = 2^⌈log2 ratio⌉ trilinear probes along the
    /// major axis at ((i + ½)/N − ½)·major, equal weights, averaged by a shift.
    Footprint,
    /// Vulkan/EXT anisotropic: N = min(⌈ratio⌉, max) probes at (i/(N + 1) − ½)·major.
    Ext,
    /// Elliptical weighted average (Heckbert; as pbrt-v4): float reference only.
    Ewa,
}

/// How the footprint's minor width is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MinorAxis {
    /// The parallelogram's height det/Pmax (footprint assembly's default).
    Height,
    /// The shorter of the two derivative vectors (the Vulkan/EXT rule).
    Shorter,
}

/// The texture filter and the widths of the anisotropic probe loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    #[serde(default)]
    pub kind: FilterKind,
    /// Largest probe count (a power of two for `footprint`), 1..=64.
    #[serde(default = "default_max_probes")]
    pub max_probes: u32,
    /// Minor width; default: `height` for footprint, `shorter` for ext.
    #[serde(default)]
    pub minor_axis: Option<MinorAxis>,
    /// Half the distance between probes, in normalised texture coordinates.
    #[serde(default = "default_probe_step")]
    pub probe_step: Format,
    /// Sum of the probe colours (texel units): int_bits ≥ 8 + log2(max_probes).
    #[serde(default = "default_accum")]
    pub accum: Format,
    /// EWA's eccentricity clamp (float reference only).
    #[serde(default = "default_ewa_aniso")]
    pub ewa_max_anisotropy: f64,
}

fn default_max_probes() -> u32 {
    16
}
fn default_probe_step() -> Format {
    Format::new(14, 40, true)
}
fn default_accum() -> Format {
    Format::new(14, 16, false)
}
fn default_ewa_aniso() -> f64 {
    16.0
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            kind: FilterKind::Trilinear,
            max_probes: default_max_probes(),
            minor_axis: None,
            probe_step: default_probe_step(),
            accum: default_accum(),
            ewa_max_anisotropy: default_ewa_aniso(),
        }
    }
}

impl FilterConfig {
    /// The minor-axis rule in force.
    pub fn minor(&self) -> MinorAxis {
        self.minor_axis.unwrap_or(match self.kind {
            FilterKind::Ext => MinorAxis::Shorter,
            FilterKind::Footprint | FilterKind::Trilinear | FilterKind::Ewa => MinorAxis::Height,
        })
    }
}

impl FilterConfig {
    /// The anisotropic selection's operators beside the LOD unit's, for one fragment (none for
    /// trilinear, which selects by λ alone, and for EWA, a float reference with no hardware):
    /// the determinant (footprint's minor height) or the shorter axis, the probe count's
    /// compares, log2 N off λ, the half step (a shift for footprint's powers of two, a divider
    /// for ext's N + 1) and the probe position generator.
    pub fn selection_datapath(&self, dp: &mut Datapath, lod: &LodConfig, uv: &Format) {
        if matches!(self.kind, FilterKind::Trilinear | FilterKind::Ewa) {
            return;
        }
        let t = bits(&lod.deriv_texels);
        let sq = bits(&lod.deriv_sq);
        let count_bits = 32 - self.max_probes.leading_zeros();
        if self.minor() == MinorAxis::Height {
            dp.mul("determinant products", t, t, 2)
                .adder("determinant", 2 * t + 1, 1)
                .round("determinant", &lod.deriv_sq, 1);
        }
        let step = bits(&self.probe_step);
        dp.add(
            "N·minor",
            Op::Shift {
                bits: sq + 2 * count_bits,
                range: 2 * count_bits,
            },
            1,
        )
        .cmp("probe count", sq + 2 * count_bits, count_bits as u64)
        .adder("λ − log2 N", bits(&lod.lambda) + 2, 1);
        match self.kind {
            FilterKind::Ext => {
                dp.add(
                    "major / 2(N + 1)",
                    Op::Recurrence {
                        digits: step,
                        bits: step + count_bits + 1,
                    },
                    2,
                );
            }
            _ => {
                dp.add(
                    "major / 2N",
                    Op::Shift {
                        bits: step,
                        range: count_bits + 1,
                    },
                    2,
                );
            }
        }
        dp.round("half step", &self.probe_step, 2)
            .adder("probe positions", bits(uv).max(step) + 1, 2)
            .reg("selection out", (2 * step + count_bits) as u64);
    }

    /// The probe loop's accumulator and average, for one fragment: per channel the colour into
    /// the accumulator and the sum, then the division by N (a shift for powers of two, a divider
    /// for ext).
    pub fn accumulator_datapath(&self, dp: &mut Datapath, color: &Format) {
        if matches!(self.kind, FilterKind::Trilinear | FilterKind::Ewa) {
            return;
        }
        let acc = bits(&self.accum);
        let count_bits = 32 - self.max_probes.leading_zeros();
        dp.round("colour into accumulator", &self.accum, 4)
            .adder("sum", acc, 4)
            .reg("accumulators", 4 * acc as u64);
        match self.kind {
            FilterKind::Ext => dp.add(
                "average: sum / N",
                Op::Recurrence {
                    digits: bits(color),
                    bits: acc + 1,
                },
                4,
            ),
            _ => dp.add(
                "average: sum / N",
                Op::Shift {
                    bits: acc,
                    range: count_bits,
                },
                4,
            ),
        };
        dp.round("average", color, 4);
    }
}

impl FilterConfig {
    /// Check the probe cap and the loop's widths; keys relative to `filter`.
    pub fn validate(&self) -> Result<(), KeyError> {
        check_formats(&[
            ("probe_step", &self.probe_step, true),
            ("accum", &self.accum, false),
        ])?;
        let n = self.max_probes;
        if !(1..=64).contains(&n) {
            let message = format!("= {n} is out of range (expected 1..=64)");
            return Err(KeyError::new("max_probes", message));
        }
        if self.kind == FilterKind::Footprint && !n.is_power_of_two() {
            let message = format!("= {n} must be a power of two for the footprint filter");
            return Err(KeyError::new("max_probes", message));
        }
        let probe_bits = 32 - (n - 1).leading_zeros();
        if self.accum.signed || self.accum.int_bits < 8 + probe_bits {
            let message = format!(
                "must be unsigned with int_bits >= {} to hold {n} probes of 0..=255 (got int_bits = {})",
                8 + probe_bits,
                self.accum.int_bits
            );
            return Err(KeyError::new("accum", message));
        }
        let e = self.ewa_max_anisotropy;
        if !(e.is_finite() && e >= 1.0) {
            let message = format!("= {e} is out of range (expected >= 1)");
            return Err(KeyError::new("ewa_max_anisotropy", message));
        }
        Ok(())
    }
}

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
    pub fn new(cfg: &ModelConfig) -> Result<Self, KeyError> {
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
