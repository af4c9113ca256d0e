//! Timed replay on every core. The cycle model must see the trace's events in trace order, one
//! after another; the functional work that produces them need not. [`Deferred`] is a timer that
//! either forwards to the cycle model (the pipeline's own timer) or, forked for a parallel task,
//! logs every call it gets. Merging a task's timer replays its log into the cycle model, and the
//! pipeline merges tasks in trace order: the cycle model gets exactly the calls of a sequential
//! run, so its counters and every output byte are the same for every thread count.

use texsim_models::stages::sampler::{SampleWork, Work};

use super::effects::Ops;
use super::{CycleModel, Miss, Timer, TimingReport};
use crate::run::TimingResult;

/// One call a task made of its timer.
#[derive(Clone, Copy, Debug)]
enum Call {
    Primitive,
    Quad {
        primitive: u32,
        x: u32,
        y: u32,
    },
    BeginFragment(usize),
    EffectOps(Ops),
    Texture(usize),
    Probe,
    Bilinear {
        level: u32,
        x: [u32; 2],
        y: [u32; 2],
    },
    EndFragment,
}

/// The cycle model, or a log of calls for it.
pub struct Deferred {
    model: Option<Box<CycleModel>>,
    log: Vec<Call>,
}

impl Deferred {
    pub fn new(model: CycleModel) -> Self {
        Deferred {
            model: Some(Box::new(model)),
            log: Vec::new(),
        }
    }

    #[inline(always)]
    fn call(&mut self, call: Call) {
        match &mut self.model {
            Some(m) => apply(m, call),
            None => self.log.push(call),
        }
    }

    fn model(&mut self) -> &mut CycleModel {
        self.model
            .as_mut()
            .expect("only the pipeline's own timer reports")
    }
}

#[inline(always)]
fn apply(m: &mut CycleModel, call: Call) {
    match call {
        Call::Primitive => m.primitive(),
        Call::Quad { primitive, x, y } => m.quad(primitive, x, y),
        Call::BeginFragment(t) => m.begin_fragment(t),
        Call::EffectOps(ops) => m.effect_ops(&ops),
        Call::Texture(id) => m.texture(id),
        Call::Probe => m.probe(),
        Call::Bilinear { level, x, y } => m.bilinear(level, x, y),
        Call::EndFragment => m.end_fragment(),
    }
}

impl Work for Deferred {
    #[inline(always)]
    fn texture(&mut self, id: usize) {
        self.call(Call::Texture(id));
    }
    #[inline(always)]
    fn probe(&mut self) {
        self.call(Call::Probe);
    }
    #[inline(always)]
    fn bilinear(&mut self, level: u32, x: [u32; 2], y: [u32; 2]) {
        self.call(Call::Bilinear { level, x, y });
    }
}

impl Timer for Deferred {
    fn add_map(&mut self, levels: &[(u32, u32)], texel_bytes: u32) {
        self.model().add_map(levels, texel_bytes);
    }
    fn primitive(&mut self) {
        self.call(Call::Primitive);
    }
    #[inline]
    fn quad(&mut self, primitive: u32, x: u32, y: u32) {
        self.call(Call::Quad { primitive, x, y });
    }
    #[inline(always)]
    fn begin_fragment(&mut self, texture: usize) {
        self.call(Call::BeginFragment(texture));
    }
    #[inline(always)]
    fn effect_ops(&mut self, ops: &Ops) {
        self.call(Call::EffectOps(*ops));
    }
    #[inline(always)]
    fn end_fragment(&mut self) {
        self.call(Call::EndFragment);
    }
    fn work(&self) -> SampleWork {
        self.model
            .as_ref()
            .map(|m| m.work())
            .expect("only the pipeline's own timer reports")
    }
    fn fork(&self) -> Option<Self> {
        Some(Deferred {
            model: None,
            log: Vec::new(),
        })
    }
    /// Replay a task's log, in the order the pipeline merges (trace order).
    fn merge(&mut self, other: Self) {
        match &mut self.model {
            Some(m) => other.log.into_iter().for_each(|c| apply(m, c)),
            None => self.log.extend(other.log),
        }
    }
}

impl TimingResult for Deferred {
    fn timing(&mut self, fragments: u64) -> Option<TimingReport> {
        self.model().timing(fragments)
    }
    fn misses(&mut self) -> Vec<Miss> {
        self.model().misses()
    }
}
