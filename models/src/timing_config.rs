//! The cycle model's keys for a texture *subsystem* rather than one unit: several texture units
//! fed by screen tiles, banked L1s, a shared L2 behind an arbiter, a DRAM of channels, banks
//! and open rows, and the effect units' arithmetic. Every key here has a default that leaves
//! the single-unit model of `TimingConfig` exactly as it was (one unit, no banks, no L2 port
//! limit, the fixed-latency memory); only the effect units' timing is on by default.

use serde::{Deserialize, Serialize};

use crate::error::KeyError;

/// How quads are spread over the texture units: screen tiles of `tile_pixels`² pixels,
/// interleaved so that tile (tx, ty) goes to unit (tx + ty) mod units (each row starts one unit
/// further on, so any run of `units` tiles in a row or a column meets every unit).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistributionConfig {
    /// Tile side in pixels: a power of two in 2..=4096.
    pub tile_pixels: u32,
}

impl Default for DistributionConfig {
    fn default() -> Self {
        DistributionConfig { tile_pixels: 16 }
    }
}

/// The timing of one effect unit. Throughput and latency follow from the unit's iterations (a
/// CORDIC's micro-rotations, a root's or a quotient's digits, one pass for a multiply-add
/// datapath) and from these keys: each operation needs ⌈iterations / steps_per_cycle⌉ passes;
/// a pipelined unit starts `lanes` operations per cycle and delivers each after its passes, an
/// iterative one keeps a lane for all its passes (throughput lanes / passes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EffectUnitTiming {
    /// Parallel lanes: a power of two in 1..=64.
    pub lanes: u32,
    /// Iterations one pass does (stages unrolled per cycle), 1..=64.
    pub steps_per_cycle: u32,
    /// One operation enters per lane per cycle (else a lane is busy for all its passes).
    pub pipelined: bool,
    /// Cycles from the last operation's start to its result, replacing the derived latency.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_cycles: Option<u32>,
}

impl Default for EffectUnitTiming {
    /// A quad's four pixels side by side, four iterations per cycle, pipelined.
    fn default() -> Self {
        EffectUnitTiming {
            lanes: 4,
            steps_per_cycle: 4,
            pipelined: true,
            latency_cycles: None,
        }
    }
}

impl EffectUnitTiming {
    fn validate(&self) -> Result<(), KeyError> {
        if !(self.lanes.is_power_of_two() && self.lanes <= 64) {
            return Err(KeyError::new(
                "lanes",
                format!(
                    "= {} is invalid (expected a power of two in 1..=64)",
                    self.lanes
                ),
            ));
        }
        if !(1..=64).contains(&self.steps_per_cycle) {
            return Err(KeyError::new(
                "steps_per_cycle",
                format!(
                    "= {} is out of range (expected 1..=64)",
                    self.steps_per_cycle
                ),
            ));
        }
        if let Some(l) = self.latency_cycles {
            if l > 100_000 {
                return Err(KeyError::new(
                    "latency_cycles",
                    format!("= {l} is out of range (expected 0..=100000)"),
                ));
            }
        }
        Ok(())
    }
}

/// The effect units (the arithmetic of shaded materials) in the cycle model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EffectTimingConfig {
    /// Book the effect arithmetic's cycles (off: only its texel reads cost time, as before).
    pub enabled: bool,
    /// The local frame's multiply-add datapath (cross products, interpolation), per pixel.
    pub frame: EffectUnitTiming,
    /// The normaliser (every unit vector of the frame and the perturbed normal).
    pub normalize: EffectUnitTiming,
    /// The reflection and its derivatives along the bump vector, per pixel.
    pub shading: EffectUnitTiming,
    /// The direction-to-angle CORDIC of the environment lookup (two per pixel).
    pub cordic: EffectUnitTiming,
    /// The environment footprint: Jacobian, covariance and its eigen split, per pixel.
    pub environment: EffectUnitTiming,
    /// The highlight: half vector and tangent normalisations and the lobe's division, per
    /// fragment.
    pub highlight: EffectUnitTiming,
    /// The radiance sum, per fragment.
    pub radiance: EffectUnitTiming,
}

impl Default for EffectTimingConfig {
    fn default() -> Self {
        let u = EffectUnitTiming::default();
        EffectTimingConfig {
            enabled: true,
            frame: u,
            normalize: u,
            shading: u,
            cordic: u,
            environment: u,
            highlight: u,
            radiance: u,
        }
    }
}

impl EffectTimingConfig {
    /// The units by key, in the order the chain uses them.
    pub fn units(&self) -> [(&'static str, &EffectUnitTiming); 7] {
        [
            ("frame", &self.frame),
            ("normalize", &self.normalize),
            ("shading", &self.shading),
            ("cordic", &self.cordic),
            ("environment", &self.environment),
            ("highlight", &self.highlight),
            ("radiance", &self.radiance),
        ]
    }

    pub fn validate(&self) -> Result<(), KeyError> {
        for (k, u) in self.units() {
            u.validate().map_err(|e| e.within(k))?;
        }
        Ok(())
    }
}

/// How a line address maps to DRAM coordinates, most significant field first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DramMapping {
    /// Row, bank, channel, column: a row's bytes are consecutive in one channel.
    #[default]
    RowBankChannelColumn,
    /// Row, bank, column, channel: consecutive lines alternate channels.
    RowBankColumnChannel,
}

/// A DRAM of channels and banks with open rows (open-page policy), in place of the
/// fixed-latency memory. Each channel moves `timing.memory.bandwidth_bytes_per_cycle`;
/// `timing.memory.max_outstanding` still bounds the misses in flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DramConfig {
    /// Channels: a power of two in 1..=64.
    pub channels: u32,
    /// Banks per channel: a power of two in 1..=256.
    pub banks: u32,
    /// Bytes per row (page): a power of two, at least one line, at most 1 MiB.
    pub row_bytes: u32,
    /// Cycles to the data when the row is open (column access).
    pub row_hit_cycles: u32,
    /// Cycles when the bank has no open row (activate + column access).
    pub row_miss_cycles: u32,
    /// Cycles when another row is open (precharge + activate + column access).
    pub row_conflict_cycles: u32,
    #[serde(default)]
    pub mapping: DramMapping,
}

impl DramConfig {
    pub fn validate(&self, line_bytes: u32) -> Result<(), KeyError> {
        let pow2 = |k: &str, v: u32, max: u32| {
            if v.is_power_of_two() && v <= max {
                Ok(())
            } else {
                Err(KeyError::new(
                    k,
                    format!("= {v} is invalid (expected a power of two in 1..={max})"),
                ))
            }
        };
        pow2("channels", self.channels, 64)?;
        pow2("banks", self.banks, 256)?;
        pow2("row_bytes", self.row_bytes, 1 << 20)?;
        if self.row_bytes < line_bytes {
            return Err(KeyError::new(
                "row_bytes",
                format!(
                    "= {} is smaller than a cache line ({line_bytes} bytes)",
                    self.row_bytes
                ),
            ));
        }
        for (k, v) in [
            ("row_hit_cycles", self.row_hit_cycles),
            ("row_miss_cycles", self.row_miss_cycles),
            ("row_conflict_cycles", self.row_conflict_cycles),
        ] {
            if v > 1_000_000 {
                return Err(KeyError::new(
                    k,
                    format!("= {v} is out of range (expected 0..=1000000)"),
                ));
            }
        }
        Ok(())
    }
}

/// Texel order inside a cache line, which decides the L1 bank of each texel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TexelOrder {
    /// Texels of a line row by row: bank = x mod banks for 4 banks and 4-texel rows, so the two
    /// rows of a 2×2 footprint share banks.
    #[default]
    RowMajor,
    /// Texels of a line in Morton order: any aligned or unaligned 2×2 footprint inside a line
    /// meets four different banks of four.
    Morton,
}
