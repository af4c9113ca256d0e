//! What a replay produces, and the pipelines that produce it: the fixed-point texture unit
//! (`fixed.rs`, functional or with the cycle model) and the float reference (`float.rs`), both
//! driving the one chain of `chain.rs`. Each is chosen once per trace from the model's filter
//! kind (`texsim_models::stages::filter::visit`), outside the per-fragment loop.

use crate::counters::Counters;
use crate::frame::Frame;
use crate::scene::Sink;
use crate::timing::{CycleModel, Miss, NoTiming, TimingReport};

/// What a replay produces.
pub struct ReplayResult {
    pub frame: Frame,
    pub counters: Counters,
    /// Unrounded colours (texel units): the float reference's always, and the fixed model's
    /// when the scene has shaded materials (radiance · 255 of shaded pixels, the filtered
    /// colour of unshaded ones; the display image clamps it).
    pub color: Option<Vec<[f64; 4]>>,
    /// The cycle model's counters, in timing mode.
    pub timing: Option<TimingReport>,
    /// The last-level misses in cycle order, when the cycle model kept them.
    pub misses: Vec<Miss>,
}

/// A pipeline that consumes a trace and yields its result.
pub trait Replay: Sink {
    fn finish(self: Box<Self>) -> ReplayResult;
}

/// A timer's final report, if it keeps time, and the misses it kept.
pub trait TimingResult {
    fn timing(&mut self, fragments: u64) -> Option<TimingReport>;
    fn misses(&mut self) -> Vec<Miss> {
        Vec::new()
    }
}

impl TimingResult for NoTiming {
    fn timing(&mut self, _: u64) -> Option<TimingReport> {
        None
    }
}

impl TimingResult for CycleModel {
    fn timing(&mut self, fragments: u64) -> Option<TimingReport> {
        Some(self.report(fragments))
    }
    fn misses(&mut self) -> Vec<Miss> {
        self.take_misses()
    }
}
