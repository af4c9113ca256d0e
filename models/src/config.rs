//! The model file: every width, rounding mode and algorithm choice of the stage models, as plain
//! serde structs. Loaded from TOML and validated before any work; an error names the key.

use serde::{Deserialize, Serialize};

use crate::fixed::{Format, Rounding};
use crate::units::{Log2Config, RecipConfig};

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
    /// Environment texels (linear radiance, unsigned).
    pub env_texel: Format,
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
    /// already adds blur (docs/effects.md has the measurements).
    pub cone_scale: u32,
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
            radiance: Format::new(10, 12, false),
            shading: Default::default(),
            pole_threshold_raw: 1 << 20,
            cone_scale: 8,
        }
    }
}

impl EffectsConfig {
    pub fn validate(&self) -> Result<(), (String, String)> {
        let err = |k: &str, m: String| Err((format!("effects.{k}"), m));
        self.roughness
            .validate()
            .map_err(|e| ("effects.roughness".to_string(), e))?;
        self.cordic
            .validate()
            .map_err(|e| ("effects.cordic".to_string(), e))?;
        self.shading
            .validate()
            .map_err(|e| ("effects.shading".to_string(), e))?;
        for (k, f, max_mag, need_sign) in [
            ("attr", &self.attr, 48, true),
            ("vector", &self.vector, 28, true),
            ("tangent", &self.tangent, 44, true),
            ("footprint", &self.footprint, 62, true),
            ("env_texel", &self.env_texel, 40, false),
            ("radiance", &self.radiance, 40, false),
        ] {
            f.validate().map_err(|e| (format!("effects.{k}"), e.0))?;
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
        if self.cone_scale > 64 {
            return err(
                "cone_scale",
                format!("= {} is out of range (expected 0..=64)", self.cone_scale),
            );
        }
        if self.pole_threshold_raw < 0 {
            return err("pole_threshold_raw", "must be ≥ 0".into());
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
            l1: CacheConfig {
                size_bytes: 16384,
                ways: 4,
                replacement: Replacement::Lru,
                latency_cycles: 4,
                ideal: false,
            },
            l2: None,
            layout: LayoutConfig {
                block_texels: 4,
                morton: false,
            },
            memory: MemoryConfig {
                bandwidth_bytes_per_cycle: 32,
                latency_cycles: 200,
                max_outstanding: 64,
            },
        }
    }
}

impl TimingConfig {
    /// Bytes in one cache line (RGBA8 texels).
    pub fn line_bytes(&self) -> u32 {
        self.layout.block_texels * self.layout.block_texels * 4
    }

    pub fn validate(&self) -> Result<(), (String, String)> {
        let err = |k: &str, m: String| Err((k.to_string(), m));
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

/// Triangle setup: plane equations of q = 1/w and of u·q, v·q.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetupConfig {
    /// Clip-space x, y, w as received from the trace.
    pub clip_in: Format,
    /// Vertex texture coordinates as received.
    pub attr_in: Format,
    /// q = 1/w per vertex (also the reference value of the q plane).
    pub vertex_q: Format,
    /// Vertex screen positions (sub-pixel precision = frac_bits, at least 1).
    pub screen_xy: Format,
    /// u·q and v·q per vertex (reference values of their planes).
    pub attr_q: Format,
    /// Edge cross products Δf·Δy − Δf·Δy before the division by the area.
    pub grad_num: Format,
    /// 1 / (2·area).
    pub inv_area: Format,
    /// ∂q/∂x, ∂q/∂y.
    pub q_grad: Format,
    /// ∂(u·q)/∂x etc.
    pub attr_grad: Format,
    pub recip: RecipConfig,
}

/// How screen derivatives of u, v are formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DerivativeMode {
    /// Differences across the 2×2 quad, per row and per column ("fine" derivatives).
    #[default]
    Quad,
    /// ∂u/∂x = (A_uq − u·A_q)·w from the planes.
    Analytic,
}

/// Perspective-correct interpolation per quad.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InterpConfig {
    #[serde(default)]
    pub derivatives: DerivativeMode,
    /// q at the pixel centre.
    pub q: Format,
    /// u·q, v·q at the pixel centre.
    pub attr_q: Format,
    /// w = 1/q.
    pub w: Format,
    /// u, v (normalised: 1.0 = one texture width).
    pub uv: Format,
    /// ∂u/∂x, ∂u/∂y, ∂v/∂x, ∂v/∂y (normalised units per pixel).
    pub deriv: Format,
    pub recip: RecipConfig,
}

/// Isotropic MIP-level selection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LodConfig {
    /// Derivatives scaled to level-0 texels.
    pub deriv_texels: Format,
    /// Squared footprint axis lengths |dX|², |dY|².
    pub deriv_sq: Format,
    /// λ after bias and clamps; `frac_bits` is the LOD fraction (trilinear weight) precision.
    pub lambda: Format,
    pub log2: Log2Config,
    /// Added to λ before the clamps (D3D11 order: a saturated λ stays saturated).
    #[serde(default)]
    pub bias: f64,
    #[serde(default)]
    pub min_lod: f64,
    #[serde(default = "default_max_lod")]
    pub max_lod: f64,
}

fn default_max_lod() -> f64 {
    1000.0
}

/// Trilinear sampling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerConfig {
    /// Texel coordinate s = u·W − ½; `frac_bits` is the sub-texel (bilinear weight) precision.
    pub texel_coord: Format,
    /// Filtered colour in texel units (0..=255): int_bits ≥ 8, unsigned.
    pub color: Format,
}

/// Conversion of the filtered colour to RGBA8.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    #[serde(default)]
    pub rounding: Rounding,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            rounding: Rounding::HalfEven,
        }
    }
}

/// A model file that cannot be used: the key and what is wrong with it.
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
}

impl ModelConfig {
    /// Parse and validate; `origin` names the file in messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: ModelConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        cfg.validate()
            .map_err(|(key, message)| ConfigError::Invalid {
                path: origin.to_string(),
                key,
                message,
            })?;
        Ok(cfg)
    }

    /// A copy with `key=value` overrides applied (dotted keys into the model file's tables, the
    /// value in TOML syntax, e.g. `lod.lambda.frac_bits=6`, `filter.kind="footprint"` or
    /// `timing.l1.size_bytes=32768`; a bare word is taken as a string). Unknown keys and bad
    /// values are refused as in a model file, naming the key.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self, ConfigError> {
        let origin = format!("{} + overrides", self.name);
        let invalid = |key: &str, message: String| ConfigError::Invalid {
            path: origin.clone(),
            key: key.to_string(),
            message,
        };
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
        let cfg: ModelConfig =
            root.try_into()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    path: origin.clone(),
                    message: e.to_string(),
                })?;
        cfg.validate()
            .map_err(|(key, message)| invalid(&key, message))?;
        Ok(cfg)
    }

    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Check every width and range; the error is (dotted key, message with the valid range).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let fmt = |key: &str, f: &Format| f.validate().map_err(|e| (key.to_string(), e.0));
        let s = &self.setup;
        for (k, f) in [
            ("setup.clip_in", &s.clip_in),
            ("setup.attr_in", &s.attr_in),
            ("setup.vertex_q", &s.vertex_q),
            ("setup.screen_xy", &s.screen_xy),
            ("setup.attr_q", &s.attr_q),
            ("setup.grad_num", &s.grad_num),
            ("setup.inv_area", &s.inv_area),
            ("setup.q_grad", &s.q_grad),
            ("setup.attr_grad", &s.attr_grad),
            ("interp.q", &self.interp.q),
            ("interp.attr_q", &self.interp.attr_q),
            ("interp.w", &self.interp.w),
            ("interp.uv", &self.interp.uv),
            ("interp.deriv", &self.interp.deriv),
            ("lod.deriv_texels", &self.lod.deriv_texels),
            ("lod.deriv_sq", &self.lod.deriv_sq),
            ("lod.lambda", &self.lod.lambda),
            ("sampler.texel_coord", &self.sampler.texel_coord),
            ("sampler.color", &self.sampler.color),
            ("filter.probe_step", &self.filter.probe_step),
            ("filter.accum", &self.filter.accum),
        ] {
            fmt(k, f)?;
        }
        let need = |ok: bool, key: &str, msg: String| {
            if ok {
                Ok(())
            } else {
                Err((key.to_string(), msg))
            }
        };
        s.recip
            .validate()
            .map_err(|e| ("setup.recip".to_string(), e))?;
        self.effects.validate()?;
        self.interp
            .recip
            .validate()
            .map_err(|e| ("interp.recip".to_string(), e))?;
        self.lod
            .log2
            .validate()
            .map_err(|e| ("lod.log2".to_string(), e))?;
        need(
            s.screen_xy.signed && s.screen_xy.frac_bits >= 1,
            "setup.screen_xy",
            "must be signed with frac_bits >= 1 (pixel centres sit at .5)".into(),
        )?;
        need(
            s.screen_xy.int_bits >= 2,
            "setup.screen_xy.int_bits",
            format!("= {} is too small (expected >= 2)", s.screen_xy.int_bits),
        )?;
        for (k, f) in [
            ("setup.clip_in", &s.clip_in),
            ("setup.attr_in", &s.attr_in),
            ("setup.attr_q", &s.attr_q),
            ("setup.grad_num", &s.grad_num),
            ("setup.inv_area", &s.inv_area),
            ("setup.q_grad", &s.q_grad),
            ("setup.attr_grad", &s.attr_grad),
            ("interp.attr_q", &self.interp.attr_q),
            ("interp.q", &self.interp.q),
            ("interp.w", &self.interp.w),
            ("interp.uv", &self.interp.uv),
            ("interp.deriv", &self.interp.deriv),
            ("lod.deriv_texels", &self.lod.deriv_texels),
            ("lod.lambda", &self.lod.lambda),
            ("sampler.texel_coord", &self.sampler.texel_coord),
        ] {
            need(
                f.signed,
                k,
                "must be signed (the value can be negative)".into(),
            )?;
        }
        let c = &self.sampler.color;
        need(
            !c.signed && c.int_bits >= 8,
            "sampler.color",
            format!(
                "must be unsigned with int_bits >= 8 to hold 0..=255 (got int_bits = {})",
                c.int_bits
            ),
        )?;
        let l = &self.lod;
        need(
            l.lambda.int_bits >= 1 && l.lambda.frac_bits <= 30,
            "lod.lambda",
            format!(
                "needs int_bits >= 1 and frac_bits <= 30 (got {}.{})",
                l.lambda.int_bits, l.lambda.frac_bits
            ),
        )?;
        for (k, v) in [
            ("lod.bias", l.bias),
            ("lod.min_lod", l.min_lod),
            ("lod.max_lod", l.max_lod),
        ] {
            need(
                v.is_finite() && v.abs() <= 1000.0,
                k,
                format!("= {v} is out of range (expected a finite number in -1000..=1000)"),
            )?;
        }
        need(
            l.min_lod <= l.max_lod,
            "lod.min_lod",
            format!("= {} is above lod.max_lod = {}", l.min_lod, l.max_lod),
        )?;
        self.timing.validate()?;
        let fl = &self.filter;
        need(
            (1..=64).contains(&fl.max_probes),
            "filter.max_probes",
            format!("= {} is out of range (expected 1..=64)", fl.max_probes),
        )?;
        need(
            fl.kind != FilterKind::Footprint || fl.max_probes.is_power_of_two(),
            "filter.max_probes",
            format!(
                "= {} must be a power of two for the footprint filter",
                fl.max_probes
            ),
        )?;
        need(
            fl.probe_step.signed,
            "filter.probe_step",
            "must be signed (the value can be negative)".into(),
        )?;
        let probe_bits = 32 - (fl.max_probes - 1).leading_zeros();
        need(
            !fl.accum.signed && fl.accum.int_bits >= 8 + probe_bits,
            "filter.accum",
            format!("must be unsigned with int_bits >= {} to hold {} probes of 0..=255 (got int_bits = {})", 8 + probe_bits, fl.max_probes, fl.accum.int_bits),
        )?;
        need(
            fl.ewa_max_anisotropy.is_finite() && fl.ewa_max_anisotropy >= 1.0,
            "filter.ewa_max_anisotropy",
            format!(
                "= {} is out of range (expected >= 1)",
                fl.ewa_max_anisotropy
            ),
        )?;
        Ok(())
    }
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

    #[test]
    fn bad_overrides_name_the_key() {
        let base = preset("d3d11").unwrap();
        let e = base
            .with_overrides(&["lod.lambda.frac_bits=99".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("lod.lambda") && e.contains("frac_bits = 99"),
            "{e}"
        );
        let e = base
            .with_overrides(&["lod.lamda.frac_bits=6".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("lamda"), "{e}");
        let e = base
            .with_overrides(&["timing.l1.size_bytes=1000".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("timing.l1.size_bytes"), "{e}");
        assert!(base.with_overrides(&["novalue".into()]).is_err());
    }
}
