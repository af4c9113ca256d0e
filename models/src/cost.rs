//! The hardware cost model: every stage lists its datapath (the operators, tables, registers and
//! memories its fixed kernel implies at the model's widths) and the formulas below price each
//! operator in gate equivalents (GE, one 2-input NAND) and storage bits. First order by design:
//! the formulas are textbook cell counts whose per-cell figures are model keys (`[cost]`), so an
//! architect can put in a library's own figures; `docs/cost-model.md` gives the sources and the
//! limits.
//!
//! Each stage's list lives beside its kernel (`datapath` on its config); this module only holds
//! the operator vocabulary, the formulas and the totals.

use serde::{Deserialize, Serialize};

use crate::config::{FilterKind, ModelConfig};
use crate::error::KeyError;
use crate::fixed::Format;
use crate::stages::bump::BumpMap;
use crate::stages::envmap::{EnvMap, EnvUnit};
use crate::stages::frame::{FrameUnit, GeomUnit};
use crate::stages::highlight::HighlightUnit;
use crate::stages::radiance::{DisplayUnit, RadianceUnit};
use crate::stages::surface::SurfaceUnit;

/// Per-cell figures of the formulas, in gate equivalents. Defaults: typical of a generic
/// standard-cell library (a full adder about 6 NAND2, a scan-less D flip-flop about 5.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostConfig {
    /// One full-adder cell (sum and carry).
    pub full_adder_ge: f64,
    /// One half-adder cell (an incrementer's bit).
    pub half_adder_ge: f64,
    /// One AND2 (a multiplier's partial-product bit, a tree node of a leading-one detector).
    pub and_ge: f64,
    /// One 2:1 multiplexer bit (shifters, selects, digit-recurrence steps).
    pub mux2_ge: f64,
    /// One flip-flop (pipeline registers).
    pub flip_flop_ge: f64,
    /// Adders: `ripple` (n full adders) or `prefix` (Kogge–Stone style: n full adders plus
    /// n·⌈log₂ n⌉ carry cells of `and_ge` + `mux2_ge`).
    pub adder: AdderKind,
    /// Width of a texel's byte address (cache tags are this minus the line offset and the set
    /// index).
    pub address_bits: u32,
}

/// How an n-bit adder is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AdderKind {
    #[default]
    Ripple,
    Prefix,
}

impl Default for CostConfig {
    fn default() -> Self {
        CostConfig {
            full_adder_ge: 6.0,
            half_adder_ge: 3.0,
            and_ge: 1.25,
            mux2_ge: 2.25,
            flip_flop_ge: 5.5,
            adder: AdderKind::Ripple,
            address_bits: 32,
        }
    }
}

impl CostConfig {
    /// Each figure finite and ≥ 0, the address width in 8..=64; keys relative to `cost`.
    pub fn validate(&self) -> Result<(), KeyError> {
        for (k, v) in [
            ("full_adder_ge", self.full_adder_ge),
            ("half_adder_ge", self.half_adder_ge),
            ("and_ge", self.and_ge),
            ("mux2_ge", self.mux2_ge),
            ("flip_flop_ge", self.flip_flop_ge),
        ] {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                return Err(KeyError::new(
                    k,
                    format!("= {v} is out of range (expected 0..=1000 gate equivalents)"),
                ));
            }
        }
        if !(8..=64).contains(&self.address_bits) {
            return Err(KeyError::new(
                "address_bits",
                format!("= {} is out of range (expected 8..=64)", self.address_bits),
            ));
        }
        Ok(())
    }
}

/// One hardware operator. Widths are in bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "op", rename_all = "kebab-case")]
pub enum Op {
    /// An a × b array multiplier: a·b partial-product ANDs, (a − 1)·b full adders.
    Mul { a: u32, b: u32 },
    /// An n-bit adder or subtractor.
    Add { bits: u32 },
    /// An n-bit magnitude comparator (a subtractor's carry chain).
    Cmp { bits: u32 },
    /// An n-bit barrel shifter over `range` positions: n·⌈log₂ range⌉ multiplexers.
    Shift { bits: u32, range: u32 },
    /// A leading-one detector and normalising shift of n bits.
    Normalize { bits: u32 },
    /// Rounding and saturation to an n-bit result: an incrementer and a clamp select.
    Round { bits: u32 },
    /// An n-bit select among `inputs` values.
    Mux { bits: u32, inputs: u32 },
    /// A digit-recurrence divider or square root of `digits` result bits over an n-bit partial
    /// remainder, unrolled: one n-bit subtractor and select per digit.
    Recurrence { digits: u32, bits: u32 },
    /// A lookup table (storage bits; its read logic is not counted).
    Rom { entries: u64, width: u32 },
    /// A pipeline register (logic: flip-flops).
    Reg { bits: u64 },
    /// A RAM: cache data, tags and state, FIFOs (storage bits).
    Ram { bits: u64 },
}

fn ceil_log2(n: u64) -> u32 {
    if n <= 1 {
        0
    } else {
        64 - (n - 1).leading_zeros()
    }
}

impl Op {
    /// Gate equivalents of the operator's logic.
    pub fn gates(&self, c: &CostConfig) -> f64 {
        let adder = |n: u32| {
            let n = n as f64;
            match c.adder {
                AdderKind::Ripple => n * c.full_adder_ge,
                AdderKind::Prefix => {
                    n * c.full_adder_ge + n * ceil_log2(n as u64) as f64 * (c.and_ge + c.mux2_ge)
                }
            }
        };
        match *self {
            Op::Mul { a, b } => {
                if a == 0 || b == 0 {
                    return 0.0;
                }
                (a as f64 * b as f64) * c.and_ge + ((a - 1) as f64 * b as f64) * c.full_adder_ge
            }
            Op::Add { bits } | Op::Cmp { bits } => adder(bits),
            Op::Shift { bits, range } => bits as f64 * ceil_log2(range as u64) as f64 * c.mux2_ge,
            Op::Normalize { bits } => {
                let levels = ceil_log2(bits as u64) as f64;
                bits as f64 * levels * c.mux2_ge + bits as f64 * c.and_ge
            }
            Op::Round { bits } => bits as f64 * (c.half_adder_ge + c.mux2_ge),
            Op::Mux { bits, inputs } => bits as f64 * inputs.saturating_sub(1) as f64 * c.mux2_ge,
            Op::Recurrence { digits, bits } => {
                digits as f64 * (adder(bits) + bits as f64 * c.mux2_ge)
            }
            Op::Rom { .. } | Op::Ram { .. } => 0.0,
            Op::Reg { bits } => bits as f64 * c.flip_flop_ge,
        }
    }

    /// Storage bits (tables and RAMs).
    pub fn storage_bits(&self) -> u64 {
        match *self {
            Op::Rom { entries, width } => entries * width as u64,
            Op::Ram { bits } => bits,
            _ => 0,
        }
    }

    /// Flip-flop bits (pipeline registers).
    pub fn register_bits(&self) -> u64 {
        match *self {
            Op::Reg { bits } => bits,
            _ => 0,
        }
    }

    /// The operator as a table cell: `mul 24×16`, `add 32`, `rom 256×10`.
    pub fn describe(&self) -> String {
        match *self {
            Op::Mul { a, b } => format!("mul {a}×{b}"),
            Op::Add { bits } => format!("add {bits}"),
            Op::Cmp { bits } => format!("cmp {bits}"),
            Op::Shift { bits, range } => format!("shift {bits}<<{range}"),
            Op::Normalize { bits } => format!("normalize {bits}"),
            Op::Round { bits } => format!("round {bits}"),
            Op::Mux { bits, inputs } => format!("mux {inputs}:1 ×{bits}"),
            Op::Recurrence { digits, bits } => format!("recurrence {digits}×{bits}"),
            Op::Rom { entries, width } => format!("rom {entries}×{width}"),
            Op::Reg { bits } => format!("reg {bits}"),
            Op::Ram { bits } => format!("ram {bits}"),
        }
    }
}

/// Bits of a signal in a format (sign included).
pub fn bits(f: &Format) -> u32 {
    f.total_bits()
}

/// One line of a stage's datapath: `count` copies of an operator in a named unit.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Part {
    /// The functional unit (`recip`, `log2`, `bilinear`, `l1`).
    pub unit: String,
    /// What the operator computes (`u·q`, `seed table`, `tags`).
    pub what: String,
    #[serde(flatten)]
    pub op: Op,
    pub count: u64,
}

/// A stage's datapath under construction: parts are added unit by unit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Datapath {
    pub parts: Vec<Part>,
    unit: String,
    /// Copies of every part added from now on (lanes of a replicated unit).
    lanes: u64,
}

impl Datapath {
    pub fn new() -> Self {
        Datapath {
            parts: Vec::new(),
            unit: String::new(),
            lanes: 1,
        }
    }

    /// Parts added from now on belong to `unit`, replicated `lanes` times.
    pub fn unit(&mut self, unit: &str, lanes: u64) -> &mut Self {
        self.unit = unit.to_string();
        self.lanes = lanes.max(1);
        self
    }

    /// Add `count` copies (per lane) of `op`, computing `what`. Operators of width 0 are
    /// dropped (a format with no bits has no hardware).
    pub fn add(&mut self, what: &str, op: Op, count: u64) -> &mut Self {
        let empty = match op {
            Op::Mul { a, b } => a == 0 || b == 0,
            Op::Add { bits }
            | Op::Cmp { bits }
            | Op::Round { bits }
            | Op::Normalize { bits }
            | Op::Mux { bits, .. }
            | Op::Shift { bits, .. } => bits == 0,
            Op::Recurrence { digits, bits } => digits == 0 || bits == 0,
            Op::Rom { entries, width } => entries == 0 || width == 0,
            Op::Reg { bits } | Op::Ram { bits } => bits == 0,
        };
        if !empty && count > 0 {
            self.parts.push(Part {
                unit: self.unit.clone(),
                what: what.to_string(),
                op,
                count: count * self.lanes,
            });
        }
        self
    }

    pub fn mul(&mut self, what: &str, a: u32, b: u32, count: u64) -> &mut Self {
        self.add(what, Op::Mul { a, b }, count)
    }
    pub fn adder(&mut self, what: &str, bits: u32, count: u64) -> &mut Self {
        self.add(what, Op::Add { bits }, count)
    }
    pub fn cmp(&mut self, what: &str, bits: u32, count: u64) -> &mut Self {
        self.add(what, Op::Cmp { bits }, count)
    }
    /// Rounding and saturation of a result into `out`.
    pub fn round(&mut self, what: &str, out: &Format, count: u64) -> &mut Self {
        self.add(what, Op::Round { bits: bits(out) }, count)
    }
    pub fn reg(&mut self, what: &str, bits: u64) -> &mut Self {
        self.add(what, Op::Reg { bits }, 1)
    }

    /// Add a sub-unit's parts under its own name (`recip w`), `count` copies of it per lane.
    pub fn within(&mut self, unit: &str, count: u64, parts: impl FnOnce(&mut Self)) -> &mut Self {
        let (outer, lanes) = (
            std::mem::replace(&mut self.unit, unit.to_string()),
            self.lanes,
        );
        self.lanes = lanes * count;
        if count > 0 {
            parts(self);
        }
        self.unit = outer;
        self.lanes = lanes;
        self
    }
}

/// The priced parts of one stage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageCost {
    pub stage: String,
    pub parts: Vec<PricedPart>,
    pub gates: f64,
    pub storage_bits: u64,
    pub register_bits: u64,
}

/// A part with its price.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PricedPart {
    #[serde(flatten)]
    pub part: Part,
    pub gates: f64,
    pub storage_bits: u64,
}

/// The cost of a whole model: every stage, and the totals.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CostReport {
    pub model: String,
    pub stages: Vec<StageCost>,
    pub totals: CostTotals,
}

/// What a run's reports carry: the totals of the stages it used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CostTotals {
    /// Logic in gate equivalents (arithmetic and pipeline registers).
    pub gates: f64,
    /// Tables, caches and FIFOs.
    pub storage_bits: u64,
    /// Pipeline-register bits (their gates are in `gates`).
    pub register_bits: u64,
    /// The colour filter has no fixed-point model (EWA, a float reference): its own datapath
    /// is not priced, and the filter stage shown is the trilinear one that the bump and
    /// environment fetches use.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub filter_unpriced: bool,
}

impl StageCost {
    /// Price a stage's datapath.
    pub fn price(stage: &str, dp: Datapath, c: &CostConfig) -> StageCost {
        let parts: Vec<PricedPart> = dp
            .parts
            .into_iter()
            .map(|part| PricedPart {
                gates: part.op.gates(c) * part.count as f64,
                storage_bits: part.op.storage_bits() * part.count,
                part,
            })
            .collect();
        StageCost {
            stage: stage.to_string(),
            gates: parts.iter().map(|p| p.gates).sum(),
            storage_bits: parts.iter().map(|p| p.storage_bits).sum(),
            register_bits: parts
                .iter()
                .map(|p| p.part.op.register_bits() * p.part.count)
                .sum(),
            parts,
        }
    }
}

impl CostReport {
    pub fn new(model: &str, stages: Vec<StageCost>) -> Self {
        let totals = CostTotals {
            gates: stages.iter().map(|s| s.gates).sum(),
            storage_bits: stages.iter().map(|s| s.storage_bits).sum(),
            register_bits: stages.iter().map(|s| s.register_bits).sum(),
            filter_unpriced: false,
        };
        CostReport {
            model: model.to_string(),
            stages,
            totals,
        }
    }
}

/// Which stages a run uses: the colour chain always, the effect stages for a scene with them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Chain {
    Colour,
    Shaded,
    /// The shaded chain with a cube-map environment (`EnvUnit::cube_datapath`).
    ShadedCube,
}

/// The datapath and price of every stage of `cfg` that `chain` uses. Lanes: the interpolator
/// is replicated `timing.interp.per_cycle` times, the LOD and selection units and the effect
/// stages `timing.address.per_cycle` times (fragments per cycle), the bilinear units
/// `timing.filter.per_cycle` times, the output `timing.output.per_cycle` times.
pub fn model_cost(cfg: &ModelConfig, chain: Chain) -> CostReport {
    let c = &cfg.cost;
    let t = &cfg.timing;
    let fragments = t.address.per_cycle as u64;
    let bilinears = t.filter.per_cycle as u64;
    let ext = cfg.filter.kind == FilterKind::Ext;
    let mut stages = Vec::new();
    let mut stage = |name: &str, lanes: u64, build: &dyn Fn(&mut Datapath)| {
        let mut dp = Datapath::new();
        dp.unit(name, lanes);
        build(&mut dp);
        stages.push(StageCost::price(name, dp, c));
    };
    stage("setup", 1, &|dp| cfg.setup.datapath(dp));
    stage("interp", t.interp.per_cycle as u64, &|dp| {
        cfg.interp.datapath(dp, &cfg.setup)
    });
    let selection = |dp: &mut Datapath| {
        dp.within("lod", 1, |dp| cfg.lod.datapath(dp, &cfg.interp.deriv));
        dp.within("selection", 1, |dp| {
            cfg.filter.selection_datapath(dp, &cfg.lod, &cfg.interp.uv)
        });
    };
    stage("lod", fragments, &selection);
    stage("filter", 1, &|dp| {
        if !cfg.sampler.decoders.is_empty() {
            dp.within("texel decoders", bilinears, |dp| {
                cfg.sampler.decoder_datapath(dp)
            });
        }
        dp.within("bilinear", bilinears, |dp| {
            cfg.sampler
                .bilinear_datapath(dp, &cfg.interp.uv, c.address_bits)
        });
        dp.within("level lerp", (bilinears / 2).max(1), |dp| {
            cfg.sampler
                .level_lerp_datapath(dp, cfg.lod.lambda.frac_bits)
        });
        dp.within("accumulator", fragments, |dp| {
            cfg.filter.accumulator_datapath(dp, &cfg.sampler.color)
        });
    });
    stage("output", t.output.per_cycle as u64, &|dp| {
        cfg.output.datapath(dp, &cfg.sampler.color)
    });
    let uv = bits(&cfg.interp.uv) as u64;
    let quad_entry = 4 * (2 * uv + 4 * bits(&cfg.interp.deriv) as u64) + 32;
    // A fragment waits with its λ, coordinates and position, and (probe loops) its probe count
    // and half step.
    let probe_state = match cfg.filter.kind {
        FilterKind::Footprint | FilterKind::Ext => {
            (32 - cfg.filter.max_probes.leading_zeros()) as u64
                + 2 * bits(&cfg.filter.probe_step) as u64
        }
        FilterKind::Trilinear | FilterKind::Ewa => 0,
    };
    let fragment_entry = bits(&cfg.lod.lambda) as u64 + 4 + probe_state + 2 * uv + 32;
    stage("memories", 1, &|dp| {
        t.datapath(dp, c.address_bits, quad_entry, fragment_entry)
    });
    if chain != Chain::Colour {
        let e = &cfg.effects;
        let texels = 4 * bilinears;
        // The fetch weights keep at most `fetch_weight_bits` of the coordinate and LOD fractions.
        let weight_bits = e.fetch_weight_bits.min(
            cfg.sampler
                .texel_coord
                .frac_bits
                .max(cfg.lod.lambda.frac_bits),
        );
        stage("geom", 1, &|dp| GeomUnit::datapath(e, dp));
        stage("frame", fragments, &|dp| {
            FrameUnit::datapath(e, &cfg.interp.uv, dp)
        });
        stage("surface", fragments, &|dp| {
            SurfaceUnit::datapath(e, dp);
            dp.within("bump fetch", 1, |dp| {
                BumpMap::datapath(e, weight_bits, ext, dp, texels / fragments.max(1))
            });
            if e.env_lobe == crate::config::EnvLobe::Mixture {
                crate::stages::mixture::BumpGroups::datapath(e, weight_bits, dp);
            }
        });
        let cube = chain == Chain::ShadedCube;
        stage("env", fragments, &|dp| {
            if cube {
                EnvUnit::cube_datapath(e, dp);
            } else {
                EnvUnit::datapath(e, dp);
            }
            if e.env_lobe == crate::config::EnvLobe::Mixture {
                crate::stages::mixture::EnvMixture::datapath(e, dp);
            }
            // The environment's own selection (`effects.env_filter`) is a second LOD and
            // selection unit of its kind and probe cap; its probes share the bilinear units.
            match e.env_filter_config(&cfg.filter) {
                None => {
                    selection(dp);
                    dp.within("env fetch", 1, |dp| {
                        EnvMap::datapath(
                            e,
                            weight_bits,
                            cfg.filter.kind,
                            cfg.filter.max_probes,
                            dp,
                            texels / fragments.max(1),
                        );
                        if cube {
                            EnvMap::cube_datapath(e, dp, texels / fragments.max(1));
                        }
                    });
                }
                Some(env) => {
                    dp.within("lod", 1, |dp| cfg.lod.datapath(dp, &cfg.interp.deriv));
                    dp.within("selection", 1, |dp| {
                        env.selection_datapath(dp, &cfg.lod, &cfg.interp.uv)
                    });
                    dp.within("env fetch", 1, |dp| {
                        EnvMap::datapath(
                            e,
                            weight_bits,
                            env.kind,
                            env.max_probes,
                            dp,
                            texels / fragments.max(1),
                        );
                        if cube {
                            EnvMap::cube_datapath(e, dp, texels / fragments.max(1));
                        }
                    });
                }
            }
        });
        stage("highlight", fragments, &|dp| HighlightUnit::datapath(e, dp));

        stage("radiance", fragments, &|dp| {
            RadianceUnit::datapath(e, &cfg.sampler.color, dp);
            dp.within("display", 1, |dp| {
                DisplayUnit::datapath(e, cfg.output.encoding, dp)
            });
        });
    }
    let mut report = CostReport::new(&cfg.name, stages);
    report.totals.filter_unpriced = cfg.filter.kind == FilterKind::Ewa;
    report
}

/// Every width key of a model (`…int_bits`, `…frac_bits`): the keys of its formats and
/// of its units' working widths, dotted. `effects.cube_coord_frac_bits` is left out: it is
/// read only by cube-map environments, which the shaded chain these keys are priced and
/// narrowed on does not have (a cube trace's narrowing is not implemented).
pub fn width_keys(model: &ModelConfig) -> Vec<String> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(t) => walk(&key, t, out),
                toml::Value::Integer(_) if k == "int_bits" || k.ends_with("frac_bits") => {
                    out.push(key)
                }
                _ => {}
            }
        }
    }
    let mut out = Vec::new();
    if let Ok(t) = toml::Table::try_from(model) {
        walk("", &t, &mut out);
    }
    out.retain(|k| k != "effects.cube_coord_frac_bits");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_follow_their_cells() {
        let c = CostConfig::default();
        // 8×8 array: 64 ANDs and 56 full adders.
        let m = Op::Mul { a: 8, b: 8 }.gates(&c);
        assert_eq!(m, 64.0 * c.and_ge + 56.0 * c.full_adder_ge);
        assert_eq!(Op::Add { bits: 16 }.gates(&c), 16.0 * c.full_adder_ge);
        assert_eq!(
            Op::Shift {
                bits: 16,
                range: 16
            }
            .gates(&c),
            16.0 * 4.0 * c.mux2_ge
        );
        assert_eq!(
            Op::Rom {
                entries: 256,
                width: 10
            }
            .storage_bits(),
            2560
        );
        assert_eq!(
            Op::Rom {
                entries: 256,
                width: 10
            }
            .gates(&c),
            0.0
        );
        let prefix = CostConfig {
            adder: AdderKind::Prefix,
            ..c.clone()
        };
        assert!(Op::Add { bits: 32 }.gates(&prefix) > Op::Add { bits: 32 }.gates(&c));
    }

    #[test]
    fn wider_operands_never_cost_less() {
        let c = CostConfig::default();
        for a in 1..40 {
            for b in 1..40 {
                let m = Op::Mul { a, b }.gates(&c);
                assert!(Op::Mul { a: a + 1, b }.gates(&c) > m);
                assert!(Op::Mul { a, b: b + 1 }.gates(&c) > m);
            }
            for op in [
                |n| Op::Add { bits: n },
                |n| Op::Normalize { bits: n },
                |n| Op::Round { bits: n },
                |n| Op::Recurrence { digits: n, bits: n },
            ] {
                assert!(op(a + 1).gates(&c) > op(a).gates(&c), "{:?}", op(a));
            }
        }
    }

    /// Widening any width key by one bit never lowers the logic or the storage, and raises the
    /// logic (every width feeds at least a rounding, most a multiplier), for every preset with
    /// each fixed filter (footprint and ext price the probe loop's formats too).
    #[test]
    fn widening_any_width_raises_the_cost() {
        // The approximate units' widths are kept with the exact method too, but price nothing
        // then: each preset is checked with the exact units and with both approximate ones.
        let inactive = |m: &ModelConfig, key: &str| {
            (key.starts_with("effects.normalize.")
                && m.effects.normalize.method == crate::units::rsqrt::NormalizeMethod::Exact)
                || (key.starts_with("effects.divide.")
                    && m.effects.divide.method == crate::units::divide::DivideMethod::Exact)
                // A power-of-two cone scale is a shift at any fraction bits (its low bits of
                // the sum are zeros that no adder keeps).
                || (key == "effects.cone_scale_frac_bits"
                    && m.effects.cone_scale_raw().unsigned_abs().is_power_of_two())
                // The sRGB table's width matters only with the sRGB decoder, and is cut to the
                // colour format's fraction bits.
                // (Its table is storage; its gates are the row lerps' width, which a 16-bit or
                // float decoder's texels may set instead.)
                || (key == "sampler.srgb_frac_bits"
                    && (!m.sampler.decoders.contains(&crate::formats::Decoder::Srgb)
                        || m.sampler.srgb_frac_bits >= m.sampler.color.frac_bits
                        || (m.sampler.decoders.iter().any(|d| d.wide())
                            && 9 + m.sampler.srgb_table_frac_bits()
                                <= m.sampler.color.int_bits + 1 + m.sampler.wide_decode_frac_bits())))
                // Likewise the 16-bit and float decoders' width.
                || (key == "sampler.wide_frac_bits"
                    && (!m.sampler.decoders.iter().any(|d| d.wide())
                        || m.sampler.wide_frac_bits >= m.sampler.color.frac_bits))
        };
        let units = [
            vec![],
            vec![
                "effects.normalize.method=\"rsqrt\"".to_string(),
                "effects.divide.method=\"reciprocal\"".to_string(),
            ],
        ];
        for (name, _) in crate::config::PRESETS {
            for (kind, set) in ["footprint", "ext"]
                .iter()
                .flat_map(|k| units.iter().map(move |u| (k, u)))
            {
                let mut sets = set.clone();
                sets.push(format!("filter.kind=\"{kind}\""));
                let base = crate::config::preset(name)
                    .unwrap()
                    .with_overrides(&sets)
                    .unwrap();
                let before = model_cost(&base, Chain::Shaded).totals;
                let keys = width_keys(&base);
                assert!(keys.len() > 60, "{name}: only {} width keys", keys.len());
                let mut checked = 0;
                let table = toml::Value::Table(toml::Table::try_from(&base).unwrap());
                for key in keys.into_iter().filter(|k| !inactive(&base, k)) {
                    let old = key
                        .split('.')
                        .try_fold(&table, |v, k| v.get(k))
                        .and_then(|v| v.as_integer())
                        .unwrap();
                    // A width at its limit cannot widen (the model refuses it), one at its
                    // least cannot narrow: compare with whichever neighbour is a valid model.
                    for step in [1, -1] {
                        let Ok(other) = base.with_overrides(&[format!("{key}={}", old + step)])
                        else {
                            continue;
                        };
                        checked += 1;
                        let t = model_cost(&other, Chain::Shaded).totals;
                        let (lo, hi) = if step > 0 {
                            (&before, &t)
                        } else {
                            (&t, &before)
                        };
                        assert!(
                            hi.gates > lo.gates,
                            "{name}/{kind}: {key} {old} → {}: {} GE against {}",
                            old + step,
                            t.gates,
                            before.gates
                        );
                        assert!(hi.storage_bits >= lo.storage_bits, "{name}/{kind}: {key}");
                    }
                }
                assert!(
                    checked > 60,
                    "{name}/{kind}: only {checked} neighbours checked"
                );
            }
        }
    }

    /// `wide` is the yardstick: at least as wide as every other preset in every width key,
    /// the effect stages and the probe loop included.
    #[test]
    fn wide_is_at_least_as_wide_as_every_preset() {
        let value = |m: &ModelConfig, key: &str| {
            let t = toml::Value::Table(toml::Table::try_from(m).unwrap());
            key.split('.')
                .try_fold(&t, |v, k| v.get(k))
                .and_then(|v| v.as_integer())
        };
        let wide = crate::config::preset("wide").unwrap();
        let mut narrower = Vec::new();
        for (name, _) in crate::config::PRESETS {
            let m = crate::config::preset(name).unwrap();
            for key in width_keys(&m) {
                let (a, w) = (value(&m, &key).unwrap(), value(&wide, &key).unwrap());
                if w < a {
                    narrower.push(format!("{key}: wide {w} < {name} {a}"));
                }
            }
        }
        assert!(narrower.is_empty(), "{}", narrower.join("\n"));
    }

    #[test]
    fn the_environment_options_are_priced() {
        let env = |m: &ModelConfig| {
            model_cost(m, Chain::Shaded)
                .stages
                .into_iter()
                .find(|x| x.stage == "env")
                .unwrap()
                .gates
        };
        let base = crate::config::preset("d3d11").unwrap();
        let with = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            base.with_overrides(&sets).unwrap()
        };
        // The default scale 8 is a shift; 7.5 needs a constant multiplier.
        assert_eq!(env(&with(&["effects.cone_scale_frac_bits=8"])), env(&base));
        assert!(env(&with(&["effects.cone_scale=7.5"])) > env(&base));
        // Trilinear colour with the environment's own probe loop: a selection unit with a
        // probe count, and ext's divider in the fetch.
        let fp = with(&["effects.env_filter=\"footprint\""]);
        let ext = with(&["effects.env_filter=\"ext\""]);
        assert!(env(&fp) > env(&base), "{} vs {}", env(&fp), env(&base));
        assert!(env(&ext) > env(&fp));
        // A wider probe cap widens the probe counter.
        assert!(
            env(&with(&[
                "effects.env_filter=\"footprint\"",
                "effects.env_max_probes=64"
            ])) > env(&fp)
        );
        // Lobe weights: a table (storage) and a multiplier per texel lane; with EXT they make Σw
        // a power of two, so the fetch's divider becomes a shift. Inactive with a trilinear
        // environment (one probe), and the table's keys are inactive with equal weights.
        let storage = |m: &ModelConfig| {
            model_cost(m, Chain::Shaded)
                .stages
                .into_iter()
                .find(|x| x.stage == "env")
                .unwrap()
                .storage_bits
        };
        let gauss = |m: &ModelConfig, more: &[&str]| {
            let mut sets = vec!["effects.env_weights=\"gauss\"".to_string()];
            sets.extend(more.iter().map(|s| s.to_string()));
            m.with_overrides(&sets).unwrap()
        };
        let fp_g = gauss(&fp, &[]);
        assert!(env(&fp_g) > env(&fp));
        // Footprint-16 (d3d11's cap): rows 2, 4, 8, 16 hold 1 + 2 + 4 + 8 entries of 12 bits,
        // once per fragment lane.
        let lanes = (storage(&fp_g) - storage(&fp)) / (15 * 12);
        assert!(lanes >= 1 && storage(&fp_g) - storage(&fp) == lanes * 15 * 12);
        assert!(env(&gauss(&fp, &["effects.env_weight_bits=16"])) > env(&fp_g));
        assert_eq!(env(&gauss(&base, &[])), env(&base));
        assert_eq!(
            env(&with(&[
                "effects.env_weight_bits=16",
                "effects.env_lobe_sigma=2"
            ])),
            env(&base)
        );
        let fetch = |m: &ModelConfig| {
            model_cost(m, Chain::Shaded)
                .stages
                .into_iter()
                .find(|x| x.stage == "env")
                .unwrap()
                .parts
                .into_iter()
                .filter(|p| p.part.unit == "env fetch")
                .map(|p| p.gates)
                .sum::<f64>()
        };
        assert!(fetch(&gauss(&ext, &[])) < fetch(&ext));
        // The mixture lobe: group sums and blends in the surface stage, the average in env;
        // more lookups hold more sums, texels and radiances. Its lookup count is inactive with
        // the single lobe.
        let total = |m: &ModelConfig| model_cost(m, Chain::Shaded).totals.gates;
        let mix = |n: &str| {
            with(&[
                "effects.env_lobe=\"mixture\"",
                &format!("effects.env_mixture_lookups={n}"),
            ])
        };
        assert!(env(&mix("4")) > env(&base));
        assert!(total(&mix("8")) > total(&mix("4")));
        assert!(total(&mix("4")) > total(&base));
        assert!(total(&mix("4")) < 1.05 * total(&base));
        assert_eq!(
            total(&with(&["effects.env_mixture_lookups=16"])),
            total(&base)
        );
    }

    #[test]
    fn a_multiplier_input_raises_its_stage() {
        let base = crate::config::preset("d3d11").unwrap();
        assert!(base
            .sampler
            .decoders
            .contains(&crate::formats::Decoder::Srgb));
        let stage = |m: &ModelConfig, s: &str| {
            model_cost(m, Chain::Colour)
                .stages
                .into_iter()
                .find(|x| x.stage == s)
                .unwrap()
                .gates
        };
        let wider = base
            .with_overrides(&["sampler.texel_coord.frac_bits=9".into()])
            .unwrap();
        // Texel-coordinate fraction bits are the lerp weights: 12 multipliers per bilinear unit
        // grow by one row each. The row lerps' texel differences are 9 bits, 17 with d3d11's
        // sRGB table (8 fraction bits).
        let d = 9 + base.sampler.srgb_table_frac_bits();
        let per_bilinear = 8.0
            * (Op::Mul { a: d, b: 9 }.gates(&base.cost) - Op::Mul { a: d, b: 8 }.gates(&base.cost))
            + 4.0
                * (Op::Mul { a: 17, b: 9 }.gates(&base.cost)
                    - Op::Mul { a: 17, b: 8 }.gates(&base.cost));
        let grown = stage(&wider, "filter") - stage(&base, "filter");
        let units = base.timing.filter.per_cycle as f64;
        // The rounding of the texel coordinates widens too (2 per unit, one bit each).
        let rounding = 2.0 * (base.cost.half_adder_ge + base.cost.mux2_ge);
        assert!(
            (grown - units * (per_bilinear + rounding)).abs() < 1e-6,
            "filter grew by {grown} GE"
        );
    }

    #[test]
    fn cache_and_fifo_bits_follow_their_parameters() {
        let mut m = crate::config::preset("d3d11").unwrap();
        let report = |m: &ModelConfig| {
            model_cost(m, Chain::Colour)
                .stages
                .into_iter()
                .find(|x| x.stage == "memories")
                .unwrap()
        };
        let part = |s: &StageCost, unit: &str, what: &str| {
            s.parts
                .iter()
                .find(|p| p.part.unit == unit && p.part.what == what)
                .map(|p| p.storage_bits)
                .unwrap_or(0)
        };
        // 16 KiB, 4 ways, 64-byte lines: 256 lines in 64 sets; a 32-bit address keeps
        // 32 − 6 − 6 = 20 tag bits; true LRU keeps 2 bits per way.
        let s = report(&m);
        assert_eq!(part(&s, "l1", "data"), 16384 * 8);
        assert_eq!(part(&s, "l1", "tags"), 256 * 20);
        assert_eq!(part(&s, "l1", "valid"), 256);
        assert_eq!(part(&s, "l1", "replacement state"), 64 * 4 * 2);
        // 8 ways of pseudo-LRU over 32 KiB with 8×8-texel (256-byte) lines and a 40-bit
        // address: 128 lines, 16 sets, 40 − 8 − 4 = 28 tag bits, 7 state bits per set.
        m = m
            .with_overrides(&[
                "timing.l1.size_bytes=32768".into(),
                "timing.l1.ways=8".into(),
                "timing.l1.replacement=\"pseudo-lru\"".into(),
                "timing.layout.block_texels=8".into(),
                "cost.address_bits=40".into(),
                "timing.fragment_fifo_depth=32".into(),
            ])
            .unwrap();
        let s = report(&m);
        assert_eq!(part(&s, "l1", "data"), 32768 * 8);
        assert_eq!(part(&s, "l1", "tags"), 128 * 28);
        assert_eq!(part(&s, "l1", "replacement state"), 16 * 7);
        let d = report(&crate::config::preset("d3d11").unwrap());
        let entry = part(&d, "fragment fifo", "entries") / 128;
        assert_eq!(part(&s, "fragment fifo", "entries"), 32 * entry);
        assert!(entry > 0);
        // An L2 adds its own memories.
        let with_l2 = m
            .with_overrides(&[
                "timing.l2 = { size_bytes = 262144, ways = 16, latency_cycles = 20 }".into(),
            ])
            .unwrap();
        let s2 = report(&with_l2);
        assert_eq!(part(&s2, "l2", "data"), 262144 * 8);
        assert_eq!(
            s2.storage_bits - s.storage_bits,
            s2.parts
                .iter()
                .filter(|p| p.part.unit == "l2")
                .map(|p| p.storage_bits)
                .sum::<u64>()
        );
    }

    /// A cube environment prices its own lookup: no CORDIC in the env stage, wider face
    /// coordinates cost more there, the fetch's edge remap is listed, and the other stages are
    /// the lat-long chain's.
    #[test]
    fn a_cube_environment_prices_its_own_lookup() {
        let m = crate::config::preset("d3d11").unwrap();
        let lat = model_cost(&m, Chain::Shaded);
        let cube = model_cost(&m, Chain::ShadedCube);
        let env = |r: &CostReport| r.stages.iter().find(|s| s.stage == "env").unwrap().clone();
        let names = |s: &StageCost| {
            s.parts
                .iter()
                .map(|p| format!("{:?}", p.part))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let (el, ec) = (env(&lat), env(&cube));
        assert!(names(&el).contains("cordic") && !names(&ec).contains("cordic"));
        assert!(names(&ec).contains("cube edge remap") && names(&ec).contains("face select"));
        for (a, b) in lat.stages.iter().zip(&cube.stages) {
            if a.stage != "env" {
                assert_eq!(a, b);
            }
        }
        let wider = m
            .with_overrides(&["effects.cube_coord_frac_bits=40".into()])
            .unwrap();
        assert!(env(&model_cost(&wider, Chain::ShadedCube)).gates > ec.gates);
        assert_eq!(env(&model_cost(&wider, Chain::Shaded)).gates, el.gates);
    }

    #[test]
    fn effect_stages_cost_only_in_a_shaded_chain() {
        let m = crate::config::preset("d3d11").unwrap();
        let colour = model_cost(&m, Chain::Colour);
        let shaded = model_cost(&m, Chain::Shaded);
        assert!(colour.stages.iter().all(|s| s.stage != "frame"));
        assert!(shaded.totals.gates > colour.totals.gates);
        // More CORDIC micro-rotations cost more in the environment stage only.
        let more = m
            .with_overrides(&["effects.cordic.iterations=30".into()])
            .unwrap();
        let env = |r: &CostReport| r.stages.iter().find(|s| s.stage == "env").unwrap().gates;
        assert!(env(&model_cost(&more, Chain::Shaded)) > env(&shaded));
        assert_eq!(
            model_cost(&more, Chain::Colour).totals,
            colour.totals,
            "the colour chain has no CORDIC"
        );
    }

    #[test]
    fn lanes_multiply_and_empty_operators_are_dropped() {
        let mut dp = Datapath::new();
        dp.unit("lerp", 4)
            .mul("w·d", 8, 9, 3)
            .adder("nothing", 0, 5);
        assert_eq!(dp.parts.len(), 1);
        assert_eq!(dp.parts[0].count, 12);
        let s = StageCost::price("filter", dp, &CostConfig::default());
        assert_eq!(
            s.gates,
            12.0 * Op::Mul { a: 8, b: 9 }.gates(&CostConfig::default())
        );
    }
}
