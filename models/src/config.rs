//! The model file: every width, rounding mode and algorithm choice of the stage models, as plain
//! serde structs. Loaded from TOML and validated before any work; an error names the key.

use crate::cost::{Datapath, Op};
use serde::{Deserialize, Serialize};

use crate::error::KeyError;
use crate::fixed::Format;
pub use crate::stages::filter::{FilterConfig, FilterKind, MinorAxis};
pub use crate::stages::interp::{DerivativeMode, InterpConfig};
pub use crate::stages::lod::LodConfig;
pub use crate::stages::output::OutputConfig;
pub use crate::stages::sampler::SamplerConfig;
pub use crate::stages::setup::SetupConfig;
pub use crate::timing_config::{
    DistributionConfig, DramConfig, DramMapping, EffectTimingConfig, EffectUnitTiming, TexelOrder,
};

/// One model file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub setup: SetupConfig,
    pub interp: InterpConfig,
    pub lod: LodConfig,
    pub sampler: SamplerConfig,
    #[serde(default)]
    pub filter: FilterConfig,
    #[serde(default)]
    pub output: OutputConfig,
    /// Cycle model parameters (used by the pipeline's timing mode only).
    #[serde(default)]
    pub timing: TimingConfig,
    /// Bump, roughness, environment and shading widths (used only by scenes with those
    /// effects).
    #[serde(default)]
    pub effects: EffectsConfig,
    /// The hardware cost model's per-cell figures (reports only; `docs/cost-model.md`).
    #[serde(default)]
    pub cost: crate::cost::CostConfig,
}

/// Widths and choices of the effect stages: local frame, bump/roughness fetch, environment
/// lookup and shading. No preset's source specifies these; the defaults are ours
/// (`docs/effects.md` gives the reasons).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EffectsConfig {
    /// What the roughness pyramid stores: `off`, `iso` (√λmax) or `aniso` (D).
    pub roughness_mode: crate::stages::bump::RoughnessMode,
    /// Widths of the stored bump vectors, the covariance and its factor.
    pub roughness: crate::stages::roughness::RoughnessConfig,
    /// Per-vertex shading attributes from the trace (normals, tangent axes, eye positions).
    pub attr: Format,
    /// Unit vectors: normals, view and reflected directions.
    pub vector: Format,
    /// Tangent axes with their lengths, and the reflection's derivatives along them.
    pub tangent: Format,
    /// The direction-to-angle unit of the latitude-longitude lookup.
    pub cordic: crate::units::cordic::CordicConfig,
    /// Entries of the environment footprint's Jacobian and covariance (map units).
    pub footprint: Format,
    /// Environment texels (linear radiance, unsigned): the working format the fetch blends in,
    /// and the stored format with the `fixed` encoding.
    pub env_texel: Format,
    /// How environment texels are stored: `fixed` (in `env_texel`), `rgb9e5` (shared
    /// exponent, 32 bits) or `fp16` (half floats, 48 bits); decoded into `env_texel`.
    pub env_encoding: crate::units::hdr::EnvEncoding,
    /// Bits kept of each weight factor (bilinear s, t and the level weight) of the bump and
    /// environment fetches.
    pub fetch_weight_bits: u32,
    /// How unit vectors are normalised: `exact` (exactly rounded √ ratios) or `rsqrt` (a
    /// reciprocal square root by table and Newton steps, times each component).
    pub normalize: crate::units::rsqrt::NormalizeConfig,
    /// How the effect units divide: `exact` or `reciprocal` (table and Newton, then a
    /// multiply).
    pub divide: crate::units::divide::DivideConfig,
    /// Shaded radiance per channel (unsigned).
    pub radiance: Format,
    /// The highlight's cos α, λ² and cos²α' (also the highlight value and its energy factor).
    pub shading: crate::stages::highlight::ShadingConfig,
    /// Main-direction frames fall back when |m̂ × n̂|² is below this raw value at
    /// 2·vector.frac_bits (default 2^20 at 40 fraction bits: sin < 2^−10, where the fixed
    /// cross product keeps fewer than 10 significant bits).
    pub pole_threshold_raw: i64,
    /// The environment footprint is Σ = pixel part + cone_scale·C, C the roughness cone's
    /// covariance in map units. 12 would give the footprint's box the cone's variance; the
    /// default 8 is calibrated on moon-lake and zebra, because the probes' own trilinear kernel
    /// already adds blur (docs/effects.md has the measurements). A real number; the fixed
    /// model holds it at `cone_scale_frac_bits` fraction bits and refuses a value that the
    /// grid does not hold exactly (the float twin uses the same number).
    pub cone_scale: f64,
    /// Fraction bits of the fixed-point cone scale (0..=8).
    pub cone_scale_frac_bits: u32,
    /// Which filter the environment lookup uses: `colour` (the colour texture's, today's
    /// behaviour), or its own `trilinear`, `footprint` or `ext` selection.
    pub env_filter: EnvFilter,
    /// The environment lookup's probe cap; 0 = the colour filter's `filter.max_probes`.
    pub env_max_probes: u32,
    /// Which spread makes the environment footprint: `sum` (quad differences of r plus the
    /// roughness cone, today's), `pixel` (quad differences alone) or `cone` (the roughness
    /// lobe alone, falling back to the pixel part where the chain has no bump map).
    pub env_footprint: EnvFootprint,
    /// How the environment's probes along the footprint's major axis are weighted: `box`
    /// (equal weights, today's) or `gauss` (the roughness lobe's Gaussian, from a per-probe-count
    /// weight table normalised to 2^`env_weight_bits` exactly).
    pub env_weights: EnvWeights,
    /// Bits of the Gaussian probe weights (`gauss` only): each probe count's table entries sum
    /// to exactly 2^env_weight_bits (2..=16).
    pub env_weight_bits: u32,
    /// The Gaussian's standard deviation in units of half the major axis (`gauss` only): probe
    /// t ∈ (−1, 1) along the axis weighs exp(−t²/(2σ²)); 0.5 puts the axis' ends at ±2σ.
    pub env_lobe_sigma: f64,
    /// How the environment lookup integrates the roughness lobe: `single` (one lookup on the
    /// footprint-averaged normal with the whole covariance K, today's) or `mixture` (one
    /// lookup per group of the bump footprint's probes, each on its group's own normal with its
    /// group's covariance only, averaged by the groups' probe counts).
    pub env_lobe: EnvLobe,
    /// Environment lookups per fragment of the `mixture` lobe (its probe groups): a power of
    /// two, 1..=16; a footprint of fewer probes makes one group per probe.
    pub env_mixture_lookups: u32,
    /// Fraction bits of a cube map's face coordinates s, t (the face projection's divider
    /// quotient, signed with 4 integer bits; 8..=44).
    pub cube_coord_frac_bits: u32,
}

/// The environment probes' weights along the major axis (`effects.env_weights`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EnvWeights {
    /// Equal weights (the default).
    #[default]
    Box,
    /// The lobe's Gaussian, exp(−t²/(2σ²)).
    Gauss,
}

/// The environment lookup's filter (`effects.env_filter`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EnvFilter {
    /// The colour texture's filter kind (EWA: trilinear selection), the default.
    #[default]
    Colour,
    Trilinear,
    Footprint,
    Ext,
}

/// How the environment lookup integrates the roughness lobe (`effects.env_lobe`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EnvLobe {
    /// One lookup on the averaged normal, the whole K in its cone (the default).
    #[default]
    Single,
    /// One lookup per probe group of the bump footprint, each with its group's K.
    Mixture,
}

/// The environment footprint's source (`effects.env_footprint`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EnvFootprint {
    /// Σ = dX·dXᵀ + dY·dYᵀ + c·C (the default).
    #[default]
    Sum,
    /// Σ = dX·dXᵀ + dY·dYᵀ: the quad differences of the reflected direction alone.
    Pixel,
    /// Σ = c·C: the roughness lobe alone (a chain without a bump map uses the pixel part).
    Cone,
}

impl EffectsConfig {
    /// The format of a cube map's face coordinates (`cube_coord_frac_bits`).
    pub fn cube_coord(&self) -> Format {
        Format::new(4, self.cube_coord_frac_bits, true)
    }

    /// The cone scale at `cone_scale_frac_bits` fraction bits (validated to be exact).
    pub fn cone_scale_raw(&self) -> i64 {
        (self.cone_scale * (1u64 << self.cone_scale_frac_bits) as f64).round() as i64
    }

    /// The environment lookup's filter settings: the colour filter's with the environment's
    /// kind and probe cap, or `None` when they are the colour filter's own (today's path).
    pub fn env_filter_config(&self, colour: &FilterConfig) -> Option<FilterConfig> {
        let kind = match self.env_filter {
            EnvFilter::Colour => colour.kind,
            EnvFilter::Trilinear => FilterKind::Trilinear,
            EnvFilter::Footprint => FilterKind::Footprint,
            EnvFilter::Ext => FilterKind::Ext,
        };
        let max_probes = if self.env_max_probes == 0 {
            colour.max_probes
        } else {
            self.env_max_probes
        };
        if kind == colour.kind && max_probes == colour.max_probes {
            return None;
        }
        // EWA with its own probe cap: the map selection is trilinear (EWA's own rule).
        let kind = if kind == FilterKind::Ewa {
            FilterKind::Trilinear
        } else {
            kind
        };
        let minor_axis = if self.env_filter == EnvFilter::Colour {
            colour.minor_axis
        } else {
            None
        };
        Some(FilterConfig {
            kind,
            max_probes,
            minor_axis,
            ..colour.clone()
        })
    }
}

impl Default for EffectsConfig {
    fn default() -> Self {
        EffectsConfig {
            roughness_mode: Default::default(),
            roughness: Default::default(),
            attr: Format::new(12, 20, true),
            vector: Format::new(1, 20, true),
            tangent: Format::new(8, 20, true),
            cordic: Default::default(),
            footprint: Format::new(12, 44, true),
            env_texel: Format::new(10, 10, false),
            env_encoding: Default::default(),
            fetch_weight_bits: crate::stages::fetch::WEIGHT_BITS,
            normalize: Default::default(),
            divide: Default::default(),
            radiance: Format::new(10, 12, false),
            shading: Default::default(),
            pole_threshold_raw: 1 << 20,
            cone_scale: 8.0,
            cone_scale_frac_bits: 4,
            env_filter: EnvFilter::Colour,
            env_max_probes: 0,
            env_footprint: EnvFootprint::Sum,
            env_weights: EnvWeights::Box,
            env_weight_bits: 12,
            env_lobe_sigma: 0.5,
            env_lobe: EnvLobe::Single,
            env_mixture_lookups: 4,
            cube_coord_frac_bits: 32,
        }
    }
}

impl EffectsConfig {
    /// Check every width and range; keys relative to `effects`.
    pub fn validate(&self) -> Result<(), KeyError> {
        let err = |k: &str, m: String| Err(KeyError::new(k, m));
        self.roughness
            .validate()
            .map_err(|e| e.within("roughness"))?;
        self.cordic.validate().map_err(|e| e.within("cordic"))?;
        self.shading.validate().map_err(|e| e.within("shading"))?;
        self.normalize
            .validate()
            .map_err(|e| e.within("normalize"))?;
        self.divide.validate().map_err(|e| e.within("divide"))?;
        if !(1..=crate::stages::fetch::MAX_WEIGHT_BITS).contains(&self.fetch_weight_bits) {
            return err(
                "fetch_weight_bits",
                format!(
                    "= {} is out of range (expected 1..={})",
                    self.fetch_weight_bits,
                    crate::stages::fetch::MAX_WEIGHT_BITS
                ),
            );
        }
        for (k, f, max_mag, need_sign) in [
            ("attr", &self.attr, 48, true),
            ("vector", &self.vector, 28, true),
            ("tangent", &self.tangent, 44, true),
            ("footprint", &self.footprint, 62, true),
            ("env_texel", &self.env_texel, 40, false),
            ("radiance", &self.radiance, 40, false),
        ] {
            f.validate().map_err(|e| e.within(k))?;
            if f.magnitude_bits() > max_mag {
                return err(
                    k,
                    format!(
                        "int_bits + frac_bits = {} is out of range (expected 1..={max_mag})",
                        f.magnitude_bits()
                    ),
                );
            }
            if need_sign && !f.signed {
                return err(k, "must be signed".into());
            }
        }
        if self.vector.int_bits < 1 || self.vector.frac_bits < 2 {
            return err(
                "vector",
                "needs int_bits ≥ 1 and frac_bits ≥ 2 (unit vectors and their doubles)".into(),
            );
        }
        if !(8..=44).contains(&self.cube_coord_frac_bits) {
            return err(
                "cube_coord_frac_bits",
                format!(
                    "= {} is out of range (expected 8..=44)",
                    self.cube_coord_frac_bits
                ),
            );
        }
        if self.cone_scale_frac_bits > 8 {
            return err(
                "cone_scale_frac_bits",
                format!(
                    "= {} is out of range (expected 0..=8)",
                    self.cone_scale_frac_bits
                ),
            );
        }
        let c = self.cone_scale;
        if !(c.is_finite() && (0.0..=64.0).contains(&c)) {
            return err(
                "cone_scale",
                format!("= {c} is out of range (expected 0..=64)"),
            );
        }
        let step = 1.0 / (1u64 << self.cone_scale_frac_bits) as f64;
        if (self.cone_scale_raw() as f64) * step != c {
            let near = self.cone_scale_raw() as f64 * step;
            return err(
                "cone_scale",
                format!(
                    "= {c} is not a multiple of 2^-{} (effects.cone_scale_frac_bits): \
                     use {near} or raise cone_scale_frac_bits",
                    self.cone_scale_frac_bits
                ),
            );
        }
        let n = self.env_max_probes;
        if n > 64 {
            return err(
                "env_max_probes",
                format!("= {n} is out of range (expected 0..=64; 0 = filter.max_probes)"),
            );
        }
        if self.env_filter == EnvFilter::Footprint && n != 0 && !n.is_power_of_two() {
            return err(
                "env_max_probes",
                format!("= {n} must be a power of two for env_filter = \"footprint\""),
            );
        }
        if self.pole_threshold_raw < 0 {
            return err("pole_threshold_raw", "must be ≥ 0".into());
        }
        if !(2..=16).contains(&self.env_weight_bits) {
            return err(
                "env_weight_bits",
                format!(
                    "= {} is out of range (expected 2..=16)",
                    self.env_weight_bits
                ),
            );
        }
        let s = self.env_lobe_sigma;
        if !(s.is_finite() && (0.0625..=4.0).contains(&s)) {
            return err(
                "env_lobe_sigma",
                format!("= {s} is out of range (expected 0.0625..=4)"),
            );
        }
        let g = self.env_mixture_lookups;
        if !(1..=crate::stages::mixture::MAX_LOOKUPS as u32).contains(&g) || !g.is_power_of_two() {
            return err(
                "env_mixture_lookups",
                format!("= {g} must be a power of two in 1..=16"),
            );
        }
        Ok(())
    }
}

/// Throughput and latency of one pipeline unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitTiming {
    /// Items per cycle: 1, 2, 4, …, 64.
    pub per_cycle: u32,
    /// Cycles from an item's start until its result is available downstream.
    pub latency_cycles: u32,
}

/// Cache replacement policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Replacement {
    #[default]
    Lru,
    /// Tree pseudo-LRU (ways a power of two).
    PseudoLru,
}

/// One texture cache level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CacheConfig {
    pub size_bytes: u32,
    pub ways: u32,
    #[serde(default)]
    pub replacement: Replacement,
    /// Cycles from a lookup to the data (hit) or to the miss going on.
    pub latency_cycles: u32,
    /// Every access hits (the compute bound, for sanity checks and what-if runs).
    #[serde(default)]
    pub ideal: bool,
    /// L1 only: data banks, a power of two (1: one access serves a bilinear sample's texels,
    /// no conflicts). Texel i of a line is in bank (line · texels per line + i) mod banks.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub banks: u32,
    /// L1 only: cycles each bank conflict adds to the filter (a bank read twice for a sample).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub bank_conflict_cycles: u32,
    /// L2 only: bytes per cycle its port (the arbiter of the units' L1 misses) moves; absent,
    /// the port is unlimited.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bandwidth_bytes_per_cycle: Option<u32>,
}

impl Default for CacheConfig {
    /// The default L1: 16 KiB, 4-way, LRU, 4 cycles, one bank.
    fn default() -> Self {
        CacheConfig {
            size_bytes: 16384,
            ways: 4,
            replacement: Replacement::Lru,
            latency_cycles: 4,
            ideal: false,
            banks: 1,
            bank_conflict_cycles: 1,
            bandwidth_bytes_per_cycle: None,
        }
    }
}

fn one() -> u32 {
    1
}

fn is_one(x: &u32) -> bool {
    *x == 1
}

/// How texels are laid out in memory: square blocks of `block_texels`² texels per cache line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayoutConfig {
    /// Block side in texels (a power of two): a line holds block² texels.
    pub block_texels: u32,
    /// Blocks within a level in Morton order (else row-major).
    #[serde(default)]
    pub morton: bool,
    /// Texels within a line: `row-major` or `morton` (decides the L1 bank of a texel).
    #[serde(default)]
    pub texel_order: TexelOrder,
}

/// The memory behind the texture cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemoryConfig {
    pub bandwidth_bytes_per_cycle: u32,
    pub latency_cycles: u32,
    /// Misses in flight at once; a further miss waits for the oldest.
    pub max_outstanding: u32,
}

/// The cycle model: units joined by bounded FIFOs, caches, memory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// Cycles the setup unit spends per primitive.
    pub setup_cycles: u32,
    /// Interpolation, per quad.
    pub interp: UnitTiming,
    /// MIP selection and texel addressing, per fragment (tag lookups happen here).
    pub address: UnitTiming,
    /// The filter unit: `per_cycle` bilinear samples per cycle; a fragment occupies it for
    /// ⌈bilinear samples / per_cycle⌉ cycles.
    pub filter: UnitTiming,
    /// Output, per fragment.
    pub output: UnitTiming,
    /// Quads waiting between interpolation and addressing.
    pub quad_fifo_depth: u32,
    /// Fragments waiting for their texels between addressing and filtering (the prefetching
    /// FIFO of Igehy et al.): it hides memory latency once it covers it.
    pub fragment_fifo_depth: u32,
    pub l1: CacheConfig,
    #[serde(default)]
    pub l2: Option<CacheConfig>,
    pub layout: LayoutConfig,
    pub memory: MemoryConfig,
    /// Texture units, each with its own pipeline, FIFOs and L1, sharing the setup unit, the L2
    /// and the memory: 1..=64.
    #[serde(default = "one")]
    pub units: u32,
    /// How quads are spread over the units (screen tiles).
    #[serde(default)]
    pub distribution: DistributionConfig,
    /// The effect units' throughput and latency.
    #[serde(default)]
    pub effects: EffectTimingConfig,
    /// A DRAM of channels, banks and open rows in place of the fixed-latency memory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dram: Option<DramConfig>,
}

impl Default for TimingConfig {
    /// A plausible mid-range texture unit: one quad per cycle in, four bilinear units, a 16 KiB
    /// 4-way L1 of 4×4-texel lines, 32 bytes per cycle of memory at 200 cycles.
    fn default() -> Self {
        TimingConfig {
            setup_cycles: 8,
            interp: UnitTiming {
                per_cycle: 1,
                latency_cycles: 4,
            },
            address: UnitTiming {
                per_cycle: 4,
                latency_cycles: 8,
            },
            filter: UnitTiming {
                per_cycle: 4,
                latency_cycles: 8,
            },
            output: UnitTiming {
                per_cycle: 4,
                latency_cycles: 2,
            },
            quad_fifo_depth: 4,
            fragment_fifo_depth: 128,
            l1: CacheConfig::default(),
            l2: None,
            layout: LayoutConfig {
                block_texels: 4,
                morton: false,
                texel_order: TexelOrder::RowMajor,
            },
            memory: MemoryConfig {
                bandwidth_bytes_per_cycle: 32,
                latency_cycles: 200,
                max_outstanding: 64,
            },
            units: 1,
            distribution: DistributionConfig::default(),
            effects: EffectTimingConfig::default(),
            dram: None,
        }
    }
}

impl CacheConfig {
    /// The level's memories: data, and per line its tag (the address above the line offset
    /// and the set index) and valid bit, and per set the replacement state (true LRU: each
    /// way's age, ⌈log₂ ways⌉ bits; tree pseudo-LRU: ways − 1 bits). An `ideal` cache is
    /// priced as configured.
    pub fn datapath(&self, dp: &mut Datapath, line_bytes: u32, address_bits: u32) {
        let lines = (self.size_bytes / line_bytes.max(1)).max(1) as u64;
        let sets = (lines / self.ways.max(1) as u64).max(1);
        let offset = line_bytes.max(1).trailing_zeros();
        let index = sets.trailing_zeros();
        let tag = address_bits.saturating_sub(offset + index) as u64;
        let ways = self.ways.max(1) as u64;
        let state = match self.replacement {
            Replacement::Lru => ways * ways.next_power_of_two().trailing_zeros() as u64,
            Replacement::PseudoLru => ways - 1,
        };
        dp.add(
            "data",
            Op::Ram {
                bits: self.size_bytes as u64 * 8,
            },
            1,
        )
        .add("tags", Op::Ram { bits: lines * tag }, 1)
        .add("valid", Op::Ram { bits: lines }, 1)
        .add("replacement state", Op::Ram { bits: sets * state }, 1)
        .cmp("tag compare", tag as u32, ways);
    }
}

impl TimingConfig {
    /// The memories of the cycle model: the caches and the two FIFOs, `quad_entry_bits` and
    /// `fragment_entry_bits` wide (what the stages before them pass on).
    pub fn datapath(
        &self,
        dp: &mut Datapath,
        address_bits: u32,
        quad_entry_bits: u64,
        fragment_entry_bits: u64,
    ) {
        let line = self.line_bytes();
        dp.within("l1", 1, |dp| self.l1.datapath(dp, line, address_bits));
        if let Some(l2) = &self.l2 {
            dp.within("l2", 1, |dp| l2.datapath(dp, line, address_bits));
        }
        dp.within("quad fifo", 1, |dp| {
            dp.add(
                "entries",
                Op::Ram {
                    bits: self.quad_fifo_depth as u64 * quad_entry_bits,
                },
                1,
            );
        });
        dp.within("fragment fifo", 1, |dp| {
            dp.add(
                "entries",
                Op::Ram {
                    bits: self.fragment_fifo_depth as u64 * fragment_entry_bits,
                },
                1,
            );
        });
    }

    /// Bytes in one cache line (RGBA8 texels).
    pub fn line_bytes(&self) -> u32 {
        self.layout.block_texels * self.layout.block_texels * 4
    }

    /// Check every unit, FIFO, cache and memory parameter; keys are full (`timing.l1.ways`).
    pub fn validate(&self) -> Result<(), KeyError> {
        let err = |k: &str, m: String| Err(KeyError::new(k, m));
        for (k, u) in [
            ("timing.interp", &self.interp),
            ("timing.address", &self.address),
            ("timing.filter", &self.filter),
            ("timing.output", &self.output),
        ] {
            if !(u.per_cycle.is_power_of_two() && u.per_cycle <= 64) {
                return err(
                    &format!("{k}.per_cycle"),
                    format!(
                        "= {} is invalid (expected a power of two in 1..=64)",
                        u.per_cycle
                    ),
                );
            }
            if u.latency_cycles > 100_000 {
                return err(
                    &format!("{k}.latency_cycles"),
                    format!(
                        "= {} is out of range (expected 0..=100000)",
                        u.latency_cycles
                    ),
                );
            }
        }
        for (k, d) in [
            ("timing.quad_fifo_depth", self.quad_fifo_depth),
            ("timing.fragment_fifo_depth", self.fragment_fifo_depth),
        ] {
            if !(1..=1 << 20).contains(&d) {
                return err(k, format!("= {d} is out of range (expected 1..=1048576)"));
            }
        }
        let b = self.layout.block_texels;
        if !(b.is_power_of_two() && b <= 64) {
            return err(
                "timing.layout.block_texels",
                format!("= {b} is invalid (expected a power of two in 1..=64)"),
            );
        }
        let line = self.line_bytes();
        for (k, c) in [
            ("timing.l1", Some(&self.l1)),
            ("timing.l2", self.l2.as_ref()),
        ] {
            let Some(c) = c else { continue };
            if c.ways == 0 || c.ways > 64 {
                return err(
                    &format!("{k}.ways"),
                    format!("= {} is out of range (expected 1..=64)", c.ways),
                );
            }
            if c.replacement == Replacement::PseudoLru && !c.ways.is_power_of_two() {
                return err(
                    &format!("{k}.ways"),
                    format!("= {} must be a power of two for pseudo-lru", c.ways),
                );
            }
            let set_bytes = line as u64 * c.ways as u64;
            if c.size_bytes == 0 || !(c.size_bytes as u64).is_multiple_of(set_bytes) {
                return err(
                    &format!("{k}.size_bytes"),
                    format!(
                        "= {} must be a positive multiple of ways × line bytes = {set_bytes}",
                        c.size_bytes
                    ),
                );
            }
            if c.latency_cycles > 100_000 {
                return err(
                    &format!("{k}.latency_cycles"),
                    format!(
                        "= {} is out of range (expected 0..=100000)",
                        c.latency_cycles
                    ),
                );
            }
            let l1 = k == "timing.l1";
            if !(c.banks.is_power_of_two() && c.banks <= 64) || (!l1 && c.banks != 1) {
                return err(
                    &format!("{k}.banks"),
                    if l1 {
                        format!(
                            "= {} is invalid (expected a power of two in 1..=64)",
                            c.banks
                        )
                    } else {
                        "is an L1 key (the L2 has a port bandwidth instead)".into()
                    },
                );
            }
            if c.bank_conflict_cycles > 1000 {
                return err(
                    &format!("{k}.bank_conflict_cycles"),
                    format!(
                        "= {} is out of range (expected 0..=1000)",
                        c.bank_conflict_cycles
                    ),
                );
            }
            match c.bandwidth_bytes_per_cycle {
                Some(_) if l1 => {
                    return err(
                        &format!("{k}.bandwidth_bytes_per_cycle"),
                        "is an L2 key (the shared port's bandwidth)".into(),
                    )
                }
                Some(b) if b == 0 || b > 1 << 16 => {
                    return err(
                        &format!("{k}.bandwidth_bytes_per_cycle"),
                        format!("= {b} is out of range (expected 1..=65536)"),
                    )
                }
                _ => {}
            }
        }
        if !(1..=64).contains(&self.units) {
            return err(
                "timing.units",
                format!("= {} is out of range (expected 1..=64)", self.units),
            );
        }
        let t = self.distribution.tile_pixels;
        if !(t.is_power_of_two() && (2..=4096).contains(&t)) {
            return err(
                "timing.distribution.tile_pixels",
                format!("= {t} is invalid (expected a power of two in 2..=4096)"),
            );
        }
        self.effects
            .validate()
            .map_err(|e| e.within("timing.effects"))?;
        if let Some(d) = &self.dram {
            d.validate(line).map_err(|e| e.within("timing.dram"))?;
        }
        let m = &self.memory;
        if m.bandwidth_bytes_per_cycle == 0 || m.bandwidth_bytes_per_cycle > 1 << 16 {
            return err(
                "timing.memory.bandwidth_bytes_per_cycle",
                format!(
                    "= {} is out of range (expected 1..=65536)",
                    m.bandwidth_bytes_per_cycle
                ),
            );
        }
        if m.max_outstanding == 0 || m.max_outstanding > 1 << 16 {
            return err(
                "timing.memory.max_outstanding",
                format!(
                    "= {} is out of range (expected 1..=65536)",
                    m.max_outstanding
                ),
            );
        }
        if m.latency_cycles > 1_000_000 {
            return err(
                "timing.memory.latency_cycles",
                format!(
                    "= {} is out of range (expected 0..=1000000)",
                    m.latency_cycles
                ),
            );
        }
        Ok(())
    }
}

/// A model file that cannot be used: which file, and the key and what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("model file {path}: {message}")]
    Parse { path: String, message: String },
    #[error("model file {path}: key `{key}`: {message}")]
    Invalid {
        path: String,
        key: String,
        message: String,
    },
    #[error("model file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("model file {path}: base `{base}` is neither a preset ({presets}) nor a model file")]
    UnknownBase {
        path: String,
        base: String,
        presets: String,
    },
    #[error("model file {path}: more than {MAX_BASE_DEPTH} bases in a chain (a cycle?)")]
    BaseTooDeep { path: String },
}

impl ConfigError {
    fn invalid(path: &str, e: KeyError) -> Self {
        ConfigError::Invalid {
            path: path.to_string(),
            key: e.key,
            message: e.message,
        }
    }

    fn parse(path: &str, e: impl std::fmt::Display) -> Self {
        ConfigError::Parse {
            path: path.to_string(),
            message: e.to_string(),
        }
    }
}

/// How many `base` links a model file may follow.
pub const MAX_BASE_DEPTH: usize = 8;

/// Reads a model file a `base` key names (the caller decides how files are read).
pub type ReadModelFile<'a> = dyn FnMut(&std::path::Path) -> Result<String, ConfigError> + 'a;

/// Merge `over` into `base`: tables key by key, recursively; any other value replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The defaults a model file builds on when it names no base: the tables that have defaults
/// (filter, output, timing, effects, cost), so that a partial table is merged over them.
fn defaults_table() -> toml::Table {
    let mut t = toml::Table::new();
    let mut put = |k: &str, v: Result<toml::Table, toml::ser::Error>| {
        t.insert(
            k.to_string(),
            toml::Value::Table(v.expect("defaults serialize")),
        );
    };
    put("filter", toml::Table::try_from(FilterConfig::default()));
    put("output", toml::Table::try_from(OutputConfig::default()));
    put("timing", toml::Table::try_from(TimingConfig::default()));
    put("effects", toml::Table::try_from(EffectsConfig::default()));
    put(
        "cost",
        toml::Table::try_from(crate::cost::CostConfig::default()),
    );
    t
}

impl ModelConfig {
    /// Parse and validate a model file that names no other file (its `base`, if any, is a
    /// preset); `origin` names the file in messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let mut no_files = |p: &std::path::Path| {
            Err(ConfigError::UnknownBase {
                path: origin.to_string(),
                base: p.display().to_string(),
                presets: preset_names(),
            })
        };
        Self::compose(text, origin, None, &mut no_files)
    }

    /// Parse a model file, resolve its `base` (a preset name, or a model file relative to
    /// `dir`, read by `read`) and merge it over the base, table by table; then validate. A file
    /// without a base is merged over the defaults of the tables that have them, so a partial
    /// `[timing.l1]` changes only the keys it names. A derived file without a `name` is named
    /// after its file.
    pub fn compose(
        text: &str,
        origin: &str,
        dir: Option<&std::path::Path>,
        read: &mut ReadModelFile<'_>,
    ) -> Result<Self, ConfigError> {
        let table = Self::resolve(text, origin, dir, read, 0)?;
        let cfg: ModelConfig = table
            .try_into()
            .map_err(|e| ConfigError::parse(origin, Self::located(text).unwrap_or(e)))?;
        cfg.validate()
            .map_err(|e| ConfigError::invalid(origin, e))?;
        Ok(cfg)
    }

    /// The error of a model file's own text, with its line and column, where the text alone
    /// shows it (an unknown key, a value of the wrong type; not a key it leaves to its base or
    /// to the defaults). The merged table has no positions to report.
    fn located(text: &str) -> Option<toml::de::Error> {
        // Blank the `base` line (before the first table) so the lines keep their numbers.
        let mut in_root = true;
        let own: Vec<&str> = text
            .lines()
            .map(|l| {
                in_root &= !l.trim_start().starts_with('[');
                let is_base = l
                    .trim_start()
                    .strip_prefix("base")
                    .is_some_and(|r| r.trim_start().starts_with('='));
                if in_root && is_base {
                    ""
                } else {
                    l
                }
            })
            .collect();
        toml::from_str::<ModelConfig>(&own.join("\n"))
            .err()
            .filter(|e| !e.message().starts_with("missing field"))
    }

    /// The merged table of a model file and its chain of bases.
    fn resolve(
        text: &str,
        origin: &str,
        dir: Option<&std::path::Path>,
        read: &mut ReadModelFile<'_>,
        depth: usize,
    ) -> Result<toml::Table, ConfigError> {
        let mut own: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::parse(origin, e))?;
        let mut table = match own.remove("base") {
            None => defaults_table(),
            Some(toml::Value::String(base)) => {
                if depth >= MAX_BASE_DEPTH {
                    return Err(ConfigError::BaseTooDeep {
                        path: origin.to_string(),
                    });
                }
                if !own.contains_key("name") {
                    let stem = std::path::Path::new(origin)
                        .file_stem()
                        .map_or_else(|| origin.to_string(), |s| s.to_string_lossy().into());
                    own.insert("name".into(), toml::Value::String(stem));
                }
                match PRESETS.iter().find(|(n, _)| *n == base) {
                    Some((n, text)) => {
                        let origin = format!("preset {n}");
                        Self::resolve(text, &origin, None, read, depth + 1)?
                    }
                    None => {
                        let path = dir.map_or_else(|| base.clone().into(), |d| d.join(&base));
                        let text = read(&path)?;
                        let origin = path.display().to_string();
                        Self::resolve(&text, &origin, path.parent(), read, depth + 1)?
                    }
                }
            }
            Some(_) => {
                let e = KeyError::new("base", "must be a preset name or a model file path");
                return Err(ConfigError::invalid(origin, e));
            }
        };
        merge(&mut table, own);
        Ok(table)
    }

    /// A copy with `key=value` overrides applied (dotted keys into the model file's tables, the
    /// value in TOML syntax, e.g. `lod.lambda.frac_bits=6`, `filter.kind="footprint"` or
    /// `timing.l1.size_bytes=32768`; a bare word is taken as a string). Unknown keys and bad
    /// values are refused as in a model file, naming the key.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self, ConfigError> {
        let origin = format!("{} + overrides", self.name);
        let invalid =
            |key: &str, message: String| ConfigError::invalid(&origin, KeyError::new(key, message));
        let mut root = toml::Table::try_from(self).map_err(|e| invalid("", e.to_string()))?;
        for o in overrides {
            let (key, value) = o
                .split_once('=')
                .ok_or_else(|| invalid(o, "expected KEY=VALUE".into()))?;
            let (key, value) = (key.trim(), value.trim());
            let value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
                Ok(mut t) => t
                    .remove("v")
                    .unwrap_or(toml::Value::String(value.to_string())),
                Err(_) => toml::Value::String(value.to_string()),
            };
            let parts: Vec<&str> = key.split('.').collect();
            let mut table = &mut root;
            for (i, part) in parts.iter().enumerate() {
                if i + 1 == parts.len() {
                    table.insert(part.to_string(), value.clone());
                } else {
                    let entry = table
                        .entry(part.to_string())
                        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                    table = entry
                        .as_table_mut()
                        .ok_or_else(|| invalid(key, format!("`{part}` is not a table")))?;
                }
            }
        }
        let cfg: ModelConfig = root
            .try_into()
            .map_err(|e| ConfigError::parse(&origin, e))?;
        cfg.validate()
            .map_err(|e| ConfigError::invalid(&origin, e))?;
        Ok(cfg)
    }

    /// Load a model file, resolving file bases relative to it.
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let mut read = |p: &std::path::Path| {
            std::fs::read_to_string(p).map_err(|source| ConfigError::Io {
                path: p.display().to_string(),
                source,
            })
        };
        let text = read(path)?;
        Self::compose(&text, &path.display().to_string(), path.parent(), &mut read)
    }

    /// The part of the model that decides the images and the compare: the model with its
    /// cycle model (`timing`) and its cost figures (`cost`) reset to their defaults and its
    /// name and description blanked. Two models with equal functional parts draw the same
    /// pixels, saturate the same signals and compare the same against the float reference;
    /// only their cycles, cache traffic and hardware cost may differ. This is the one place
    /// that says which keys are "timing-only": everything under `timing.` and `cost.`, by the
    /// structure of the model rather than by key names, so a new key elsewhere is functional
    /// by default (`docs/sweeps.md`, "Runs that reuse").
    pub fn functional_part(&self) -> ModelConfig {
        ModelConfig {
            name: String::new(),
            description: String::new(),
            timing: TimingConfig::default(),
            cost: crate::cost::CostConfig::default(),
            ..self.clone()
        }
    }

    /// The model as a model file (every key, resolved).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a model serializes")
    }

    /// Check every width and range; the error names the dotted key and the valid range.
    pub fn validate(&self) -> Result<(), KeyError> {
        self.setup.validate().map_err(|e| e.within("setup"))?;
        self.interp.validate().map_err(|e| e.within("interp"))?;
        self.lod.validate().map_err(|e| e.within("lod"))?;
        self.sampler.validate().map_err(|e| e.within("sampler"))?;
        self.filter.validate().map_err(|e| e.within("filter"))?;
        self.effects.validate().map_err(|e| e.within("effects"))?;
        if let Some(env) = self.effects.env_filter_config(&self.filter) {
            if env.kind == FilterKind::Footprint && !env.max_probes.is_power_of_two() {
                return Err(KeyError::new(
                    "effects.env_max_probes",
                    format!(
                        "= {} must be a power of two for the footprint filter",
                        env.max_probes
                    ),
                ));
            }
        }
        self.cost.validate().map_err(|e| e.within("cost"))?;
        self.timing.validate()
    }
}

/// The names of the presets, for messages.
fn preset_names() -> String {
    PRESETS
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The model presets shipped with texsim (`models/presets/*.toml`), by name.
pub const PRESETS: &[(&str, &str)] = &[
    ("vulkan-core", include_str!("../presets/vulkan-core.toml")),
    ("vulkan-1.4", include_str!("../presets/vulkan-1.4.toml")),
    ("d3d11", include_str!("../presets/d3d11.toml")),
    ("texram", include_str!("../presets/texram.toml")),
    ("wide", include_str!("../presets/wide.toml")),
];

/// A preset by name.
pub fn preset(name: &str) -> Option<ModelConfig> {
    PRESETS.iter().find(|(n, _)| *n == name).map(|(n, text)| {
        ModelConfig::from_toml_str(text, &format!("preset {n}")).expect("shipped presets are valid")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_change_exactly_the_named_keys() {
        let base = preset("d3d11").unwrap();
        let m = base
            .with_overrides(&[
                "lod.lambda.frac_bits=6".into(),
                "filter.kind=\"footprint\"".into(),
                "timing.l1.size_bytes=32768".into(),
                "timing.l2={ size_bytes = 262144, ways = 8, latency_cycles = 20 }".into(),
            ])
            .unwrap();
        assert_eq!(m.lod.lambda.frac_bits, 6);
        assert_eq!(m.filter.kind, FilterKind::Footprint);
        assert_eq!(m.timing.l1.size_bytes, 32768);
        assert_eq!(m.timing.l2.unwrap().ways, 8);
        assert_eq!(m.sampler, base.sampler);
        // A bare word is a string.
        assert_eq!(
            base.with_overrides(&["filter.kind=ext".into()])
                .unwrap()
                .filter
                .kind,
            FilterKind::Ext
        );
    }

    /// The key of an `Invalid` error.
    fn invalid_key(e: ConfigError) -> String {
        match e {
            ConfigError::Invalid { key, .. } => key,
            other => panic!("not an invalid key: {other}"),
        }
    }

    #[test]
    fn bad_overrides_name_the_key() {
        let base = preset("d3d11").unwrap();
        let e = base.with_overrides(&["lod.lambda.frac_bits=99".into()]);
        assert_eq!(invalid_key(e.unwrap_err()), "lod.lambda.frac_bits");
        // An unknown key is a parse error naming it.
        match base.with_overrides(&["lod.lamda.frac_bits=6".into()]) {
            Err(ConfigError::Parse { message, .. }) => assert!(message.contains("lamda")),
            other => panic!("{other:?}"),
        }
        let e = base.with_overrides(&["timing.l1.size_bytes=1000".into()]);
        assert_eq!(invalid_key(e.unwrap_err()), "timing.l1.size_bytes");
        let e = base.with_overrides(&["novalue".into()]);
        assert_eq!(invalid_key(e.unwrap_err()), "novalue");
    }

    /// Reads model files from a table of (path, text).
    fn files<'a>(
        texts: &'a [(&'a str, &'a str)],
    ) -> impl FnMut(&std::path::Path) -> Result<String, ConfigError> + 'a {
        move |p: &std::path::Path| {
            let name = p.to_str().unwrap();
            texts
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| t.to_string())
                .ok_or_else(|| ConfigError::Io {
                    path: name.into(),
                    source: std::io::ErrorKind::NotFound.into(),
                })
        }
    }

    #[test]
    fn a_model_builds_on_a_preset_or_a_file_and_overrides_what_it_names() {
        let d3d11 = preset("d3d11").unwrap();
        let texts = [
            (
                "m/small.toml",
                "base = \"d3d11\"\n[timing.l1]\nsize_bytes = 2048\n[lod.lambda]\nfrac_bits = 6",
            ),
            (
                "m/smaller.toml",
                "base = \"small.toml\"\nname = \"tiny\"\n[filter]\nkind = \"ext\"",
            ),
        ];
        let mut read = files(&texts);
        let small = ModelConfig::compose(texts[0].1, "m/small.toml", Some("m".as_ref()), &mut read)
            .unwrap();
        // Named after its file; the keys it names changed, every other key the preset's.
        assert_eq!(small.name, "small");
        assert_eq!(small.timing.l1.size_bytes, 2048);
        assert_eq!(small.lod.lambda.frac_bits, 6);
        assert_eq!(small.timing.l1.ways, d3d11.timing.l1.ways);
        assert_eq!(small.lod.lambda.int_bits, d3d11.lod.lambda.int_bits);
        assert_eq!(
            (&small.setup, &small.sampler),
            (&d3d11.setup, &d3d11.sampler)
        );
        // A chain of bases: the file relative to the one naming it.
        let tiny =
            ModelConfig::compose(texts[1].1, "m/smaller.toml", Some("m".as_ref()), &mut read)
                .unwrap();
        assert_eq!(tiny.name, "tiny");
        assert_eq!(tiny.filter.kind, FilterKind::Ext);
        assert_eq!(tiny.timing.l1.size_bytes, 2048);
        // The resolved model is a model file of its own (`texsim models show`).
        assert_eq!(
            ModelConfig::from_toml_str(&tiny.to_toml(), "shown").unwrap(),
            tiny
        );
    }

    #[test]
    fn a_partial_table_without_a_base_is_merged_over_the_defaults() {
        let mut text = PRESETS[2].1.to_string();
        text.push_str("\n[timing.l1]\nsize_bytes = 4096\n");
        let m = ModelConfig::from_toml_str(&text, "partial.toml").unwrap();
        assert_eq!(m.timing.l1.size_bytes, 4096);
        assert_eq!(m.timing.l1.ways, TimingConfig::default().l1.ways);
        assert_eq!(m.timing.memory, TimingConfig::default().memory);
    }

    #[test]
    fn bad_bases_are_refused_by_kind() {
        let mut read = files(&[
            ("a.toml", "base = \"b.toml\""),
            ("b.toml", "base = \"a.toml\""),
        ]);
        let e = ModelConfig::compose("base = \"a.toml\"", "top.toml", None, &mut read);
        assert!(matches!(e, Err(ConfigError::BaseTooDeep { .. })), "{e:?}");
        let e = ModelConfig::compose("base = \"nowhere.toml\"", "top.toml", None, &mut read);
        assert!(matches!(e, Err(ConfigError::Io { ref path, .. }) if path == "nowhere.toml"));
        let e = ModelConfig::from_toml_str("base = \"d3d12\"", "top.toml");
        assert!(matches!(e, Err(ConfigError::UnknownBase { ref base, .. }) if base == "d3d12"));
        let e = ModelConfig::from_toml_str("base = 3", "top.toml");
        assert_eq!(invalid_key(e.unwrap_err()), "base");
    }

    #[test]
    fn every_preset_round_trips_through_its_resolved_file() {
        for (name, _) in PRESETS {
            let m = preset(name).unwrap();
            assert_eq!(
                ModelConfig::from_toml_str(&m.to_toml(), name).unwrap(),
                m,
                "{name}"
            );
        }
    }

    #[test]
    fn timing_and_cost_keys_leave_the_functional_part_alone() {
        let base = preset("d3d11").unwrap();
        let f = base.functional_part();
        for o in [
            "timing.l1.size_bytes=2048",
            "timing.memory.bandwidth_bytes_per_cycle=4",
            "timing.units=4",
            "cost.full_adder_ge=9",
        ] {
            let m = base.with_overrides(&[o.to_string()]).unwrap();
            assert_ne!(m, base, "{o} changes the model");
            assert_eq!(m.functional_part(), f, "{o} is timing-only");
        }
        for o in [
            "lod.lambda.frac_bits=4",
            "filter.kind=\"footprint\"",
            "effects.fetch_weight_bits=10",
            "output.rounding=\"truncate\"",
        ] {
            let m = base.with_overrides(&[o.to_string()]).unwrap();
            assert_ne!(m.functional_part(), f, "{o} is functional");
        }
        let renamed = ModelConfig {
            name: "other".into(),
            ..base.clone()
        };
        assert_eq!(renamed.functional_part(), f);
    }
}
