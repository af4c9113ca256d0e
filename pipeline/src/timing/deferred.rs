//! Timed replay on every core. The cycle model must see the trace's events in trace order, one
//! after another; the functional work that produces them need not. [`Deferred`] is a timer that
//! either forwards to the cycle model (the pipeline's own timer) or, forked for a parallel task,
//! logs the calls it gets. Merging a task's timer replays its log into the cycle model, and the
//! pipeline merges tasks in trace order: the cycle model gets exactly the calls of a sequential
//! run, so its counters and every output byte are the same for every thread count.
//!
//! The address work is done in the task, not in the replay: a forked timer maps each bilinear
//! sample's texels to cache lines itself (the same [`AddressMap`] the cycle model uses, shared),
//! so its log holds line addresses and per-fragment counts, and the in-order part is left the
//! lookups and the schedule. The sampler's work counts (probes, bilinear samples) are sums, kept
//! by the task and added at the merge.

use std::sync::Arc;

use texsim_models::stages::sampler::{SampleWork, Work};

use super::effects::Ops;
use super::{AddressMap, CycleModel, Miss, Timer, TimingReport};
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
    /// A bilinear sample the task could not map (no map chosen yet in the task): the cycle
    /// model maps it with the map its state names, as in a sequential run.
    Bilinear {
        level: u32,
        x: [u32; 2],
        y: [u32; 2],
    },
    /// Bilinear samples the task mapped: the next `lines` of the log's lines, their count and
    /// bank conflicts, added to the current fragment's.
    Lines {
        lines: u32,
        repeats: u32,
        bilinears: u32,
        conflicts: u32,
    },
    EndFragment,
}

/// A forked timer's log: the calls, the lines of the mapped samples, and the state the mapping
/// needs.
struct Log {
    map: Arc<AddressMap>,
    calls: Vec<Call>,
    lines: Vec<u64>,
    /// Where the lines mapped since the last `Lines` call start, and their samples and
    /// conflicts.
    pending_from: usize,
    repeats: u32,
    bilinears: u32,
    conflicts: u64,
    /// The map the following reads go to, once the task has named one.
    texture: Option<usize>,
    work: SampleWork,
}

impl Log {
    fn new(map: Arc<AddressMap>) -> Self {
        Log {
            map,
            calls: Vec::new(),
            lines: Vec::new(),
            pending_from: 0,
            repeats: 0,
            bilinears: 0,
            conflicts: 0,
            texture: None,
            work: SampleWork::default(),
        }
    }

    /// Log the samples mapped since the last `Lines` call (before a call that starts or ends a
    /// fragment, and at the end of the log).
    #[inline]
    fn flush(&mut self) {
        if self.bilinears > 0 {
            self.calls.push(Call::Lines {
                lines: (self.lines.len() - self.pending_from) as u32,
                repeats: self.repeats,
                bilinears: self.bilinears,
                conflicts: self.conflicts as u32,
            });
            self.pending_from = self.lines.len();
            self.repeats = 0;
            self.bilinears = 0;
            self.conflicts = 0;
        }
    }

    #[inline(always)]
    fn call(&mut self, call: Call) {
        match call {
            Call::Probe => self.work.probe(),
            Call::Bilinear { level, x, y } => match self.texture {
                Some(t) => {
                    self.work.bilinear(level, x, y);
                    self.bilinears += 1;
                    let (conflicts, repeat) =
                        self.map
                            .bilinear(t, level, x, y, &mut self.lines, self.pending_from);
                    self.conflicts += conflicts;
                    self.repeats += repeat as u32;
                }
                None => self.calls.push(call),
            },
            // The mapped samples belong to the current fragment, which only these two end.
            Call::BeginFragment(t) => {
                self.flush();
                self.texture = Some(t);
                self.calls.push(call);
            }
            Call::EndFragment => {
                self.flush();
                self.calls.push(call);
            }
            Call::Texture(t) => {
                self.texture = Some(t);
                self.calls.push(call);
            }
            _ => self.calls.push(call),
        }
    }

    /// Append a later task's log (merging into a forked timer).
    fn extend(&mut self, mut other: Log) {
        self.flush();
        other.flush();
        self.calls.extend(other.calls);
        self.lines.extend(other.lines);
        self.pending_from = self.lines.len();
        self.work += other.work;
        if other.texture.is_some() {
            self.texture = other.texture;
        }
    }

    /// Replay the log into the cycle model.
    fn replay(mut self, m: &mut CycleModel) {
        self.flush();
        let mut at = 0;
        for call in self.calls {
            match call {
                Call::Lines {
                    lines,
                    repeats,
                    bilinears,
                    conflicts,
                } => {
                    let end = at + lines as usize;
                    m.mapped(
                        &self.lines[at..end],
                        repeats,
                        bilinears as u64,
                        conflicts as u64,
                    );
                    at = end;
                }
                c => apply(m, c),
            }
        }
        m.work += self.work;
    }
}

/// The cycle model, or a log of calls for it.
pub struct Deferred {
    model: Option<Box<CycleModel>>,
    log: Option<Log>,
    map: Arc<AddressMap>,
}

impl Deferred {
    pub fn new(model: CycleModel) -> Self {
        let map = model.map.clone();
        Deferred {
            model: Some(Box::new(model)),
            log: None,
            map,
        }
    }

    #[inline(always)]
    fn call(&mut self, call: Call) {
        match (&mut self.model, &mut self.log) {
            (Some(m), _) => apply(m, call),
            (None, Some(log)) => log.call(call),
            (None, None) => {}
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
        Call::Lines { .. } => unreachable!("only a log holds mapped lines"),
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
        let m = self.model();
        m.add_map(levels, texel_bytes);
        self.map = m.map.clone();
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
            log: Some(Log::new(self.map.clone())),
            map: self.map.clone(),
        })
    }
    /// Replay a task's log, in the order the pipeline merges (trace order).
    fn merge(&mut self, other: Self) {
        let Some(log) = other.log else { return };
        match (&mut self.model, &mut self.log) {
            (Some(m), _) => log.replay(m),
            (None, Some(mine)) => mine.extend(log),
            (None, None) => {}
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
