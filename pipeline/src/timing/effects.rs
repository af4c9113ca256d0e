//! The effect units in the cycle model: what a shaded quad asks of each unit, and each unit's
//! passes per operation, derived from the model's widths and iteration counts.
//!
//! Front units work per quad between interpolation and addressing (the environment lookup's
//! coordinates need the reflection): frame → normalize → shading → cordic → environment. Back
//! units work per fragment between the filter and the output: highlight → radiance.

use serde::Serialize;
use texsim_models::config::{EffectUnitTiming, EffectsConfig};

use super::{UnitReport, TICKS};

/// The effect units, in the order the chain uses them (the index into [`Ops`]).
pub const FRAME: usize = 0;
pub const NORMALIZE: usize = 1;
pub const SHADING: usize = 2;
pub const CORDIC: usize = 3;
pub const ENVIRONMENT: usize = 4;
pub const HIGHLIGHT: usize = 5;
pub const RADIANCE: usize = 6;
/// Units before addressing; the rest follow the filter.
pub const FRONT: std::ops::Range<usize> = 0..5;
pub const BACK: std::ops::Range<usize> = 5..7;
pub const COUNT: usize = 7;

/// Operations per unit.
pub type Ops = [u32; COUNT];

/// What one shaded quad asks of the front units (all four pixels: the quad differences of the
/// reflection need the helper pixels too). Per pixel: a frame; the normaliser for n̂ and the
/// view vector, the tangent axes of a bumped chain (two natural axes, or e1 of the
/// main-direction frame) and the perturbed normal; the reflection; with an environment, two
/// CORDIC angles and the footprint.
pub fn quad_front(bump: bool, env: bool, natural_axes: bool) -> Ops {
    let mut ops = [0; COUNT];
    let axes = match (bump, natural_axes) {
        (false, _) => 0,
        (true, true) => 2,
        (true, false) => 1,
    };
    ops[FRAME] = 4;
    ops[NORMALIZE] = 4 * (2 + axes + bump as u32);
    ops[SHADING] = 4;
    if env {
        ops[CORDIC] = 8;
        ops[ENVIRONMENT] = 4;
    }
    ops
}

/// What the mixture lobe's `slots` probe groups of a quad (`effects.env_lobe = "mixture"`,
/// `mixture.rs`) ask of the front units beyond the single lobe's: the single lobe's
/// surface and footprint run once per group on the time-multiplexed units, so each group after
/// the first adds per pixel a perturbed normal's normalisation, a reflection, two CORDIC angles
/// and a footprint.
pub fn mixture_front(slots: u32) -> Ops {
    let mut ops = [0; COUNT];
    let extra = slots.saturating_sub(1);
    ops[NORMALIZE] = 4 * extra;
    ops[SHADING] = 4 * extra;
    ops[CORDIC] = 8 * extra;
    ops[ENVIRONMENT] = 4 * extra;
    ops
}

/// What one covered fragment asks of the back units: the highlight (when the chain has one)
/// and the radiance sum.
pub fn fragment_back(highlight: bool) -> Ops {
    let mut ops = [0; COUNT];
    ops[HIGHLIGHT] = highlight as u32;
    ops[RADIANCE] = 1;
    ops
}

/// Iterations of one operation of each unit, from the model: one pass for a multiply-add
/// datapath; the root's digits for the normaliser (one result bit per iteration of the exact
/// √ ratio); the micro-rotations of the CORDIC; the eigenvalue root's digits of the footprint;
/// the highlight's two normalisations and its quotient's digits in sequence.
pub fn iterations(e: &EffectsConfig) -> [u32; COUNT] {
    let vector = e.vector.magnitude_bits();
    [
        1,
        vector,
        1,
        e.cordic.iterations,
        e.footprint.magnitude_bits().div_ceil(2),
        2 * vector + e.shading.out.magnitude_bits(),
        1,
    ]
}

/// One effect unit's timing, in ticks.
#[derive(Clone, Copy, Debug)]
pub struct FxUnit {
    pub iterations: u32,
    pub passes: u64,
    pub lanes: u64,
    /// Ticks between operations entering one lane.
    pub interval: u64,
    /// Ticks from an operation's start to its result.
    pub latency: u64,
}

impl FxUnit {
    pub fn new(iterations: u32, t: &EffectUnitTiming) -> Self {
        let passes = iterations.div_ceil(t.steps_per_cycle).max(1) as u64;
        let interval = if t.pipelined { TICKS } else { passes * TICKS };
        FxUnit {
            iterations,
            passes,
            lanes: t.lanes as u64,
            interval,
            latency: t
                .latency_cycles
                .map_or(passes * TICKS, |l| l as u64 * TICKS),
        }
    }

    /// `n` operations started at `start`: (occupancy, result tick). A lane takes an operation
    /// every `interval`; `lanes` lanes take `lanes` of them per interval, so n operations hold
    /// the unit n · interval / lanes (exact in ticks: lanes divide 64), and the last one, started
    /// interval / lanes before the end, delivers `latency` after its start.
    #[inline]
    pub fn run(&self, n: u32, start: u64) -> (u64, u64) {
        let occupancy = n as u64 * self.interval / self.lanes;
        let last = start + occupancy - self.interval / self.lanes;
        (occupancy, last + self.latency)
    }
}

/// One effect unit as reported.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EffectUnitReport {
    pub iterations: u32,
    /// Operations the unit starts per cycle at most (lanes / interval).
    pub ops_per_cycle: f64,
    pub latency_cycles: f64,
    pub ops: u64,
    pub busy_cycles: f64,
    pub stalled_input_empty_cycles: f64,
}

/// The effect units that worked, by key.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EffectsReport {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<EffectUnitReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub normalize: Option<EffectUnitReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shading: Option<EffectUnitReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cordic: Option<EffectUnitReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub environment: Option<EffectUnitReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub highlight: Option<EffectUnitReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radiance: Option<EffectUnitReport>,
}

impl EffectsReport {
    pub fn new(units: &[FxUnit; COUNT], ticks: &[UnitReport; COUNT]) -> Option<Self> {
        let one = |i: usize| {
            let (u, r) = (&units[i], &ticks[i]);
            (r.items > 0).then(|| EffectUnitReport {
                iterations: u.iterations,
                ops_per_cycle: u.lanes as f64 * TICKS as f64 / u.interval as f64,
                latency_cycles: u.latency as f64 / TICKS as f64,
                ops: r.items,
                busy_cycles: r.busy_cycles,
                stalled_input_empty_cycles: r.stalled_input_empty_cycles,
            })
        };
        let r = EffectsReport {
            frame: one(FRAME),
            normalize: one(NORMALIZE),
            shading: one(SHADING),
            cordic: one(CORDIC),
            environment: one(ENVIRONMENT),
            highlight: one(HIGHLIGHT),
            radiance: one(RADIANCE),
        };
        (r != EffectsReport::default()).then_some(r)
    }
}
