//! The cycle model: texture units as chains of units joined by bounded FIFOs, each with its own
//! L1, sharing the setup unit, an optional L2 (behind an arbiter of given bandwidth) and the
//! memory (fixed latency, or a DRAM of channels, banks and open rows).
//!
//! ```text
//!                  ┌▶ interp ─[quad FIFO]─▶ effects ─▶ address ─[fragment FIFO]─▶ filter ─▶ effects ─▶ output   unit 0
//! setup ─ tiles ──┤                                     L1 (banks) ─┐
//!  per prim        └▶ … unit N−1                                     ├─▶ L2 port ─▶ L2 ─▶ memory / DRAM
//! ```
//!
//! Time is kept in ticks (1/64 cycle) so that units taking several items per cycle stay exact
//! in integers. Items flow in order through each texture unit; for each item and unit the model
//! computes `start = max(input available, unit free, space in the FIFO after it)` and the unit
//! is busy for its occupancy; the result is available `latency` cycles after the occupancy ends.
//! The filter additionally waits for the fragment's texels: misses are issued when the address
//! unit finishes (the prefetching architecture of Igehy et al. 1998), so later fragments proceed
//! while misses are in flight, as far as the fragment FIFO allows.
//!
//! With several texture units, each unit's items are queued in trace order and the shared
//! levels see the units' lookups in the order of their ticks: the unit whose next lookup is
//! earliest goes next, once every unit has one waiting (or [`PENDING_LIMIT`] fragments wait).
//!
//! Timing never changes results: the fixed-point kernels run exactly as in functional mode and
//! only report their texel reads through [`Work`] and their effect operations through
//! [`Timer::effect_ops`].

pub mod cache;
pub mod deferred;
pub mod effects;
pub mod memory;

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use serde::Serialize;
use texsim_models::config::{EffectsConfig, TexelOrder, TimingConfig};
use texsim_models::stages::sampler::{SampleWork, Work};
use texsim_models::texture::Texture;

use cache::{Cache, CacheCounters, Lookup};
use effects::{EffectsReport, FxUnit, Ops};
use memory::{DramCounters, Memory, MemoryCounters};

/// Ticks per cycle.
pub const TICKS: u64 = 64;

/// Lines of the current fragment held inline by the cycle model (more spill into a vector).
const FRAG_LINES: usize = 256;

/// Levels of a map the fast mapping copies (a map with more uses the general mapping); a
/// power of two.
const MAX_LEVELS: usize = 32;
const _: () = assert!(MAX_LEVELS.is_power_of_two());

/// No line (lines are numbered from 0 up; the last is far below this).
const NONE_LINE: u64 = u64::MAX;

/// Fragments that may wait for the other units before the earliest is served anyway (bounds the
/// queues when the tiles leave a unit without work for long).
pub const PENDING_LIMIT: usize = 4096;

/// What the pipeline tells its timer. The functional mode's timer only counts.
pub trait Timer: Work {
    /// Register an effect map (sizes per level, bytes per texel) after the colour textures.
    fn add_map(&mut self, _levels: &[(u32, u32)], _texel_bytes: u32) {}
    fn primitive(&mut self);
    /// A quad of `primitive` at pixel (x, y) (its top-left pixel).
    fn quad(&mut self, primitive: u32, x: u32, y: u32);
    fn begin_fragment(&mut self, texture: usize);
    /// Operations the current fragment asks of the effect units (a shaded quad's per-quad work
    /// comes with its first fragment).
    fn effect_ops(&mut self, _ops: &Ops) {}
    fn end_fragment(&mut self);
    /// The sampler work counted so far.
    fn work(&self) -> SampleWork;
    /// A fresh timer for an independent part of the work (parallel functional replay), or
    /// `None` when time must flow through one timer in order (the cycle model).
    fn fork(&self) -> Option<Self>
    where
        Self: Sized;
    /// Fold a forked timer's counts back in.
    fn merge(&mut self, other: Self)
    where
        Self: Sized;
}

/// Functional mode: counts the work, no time.
#[derive(Default)]
pub struct NoTiming {
    pub work: SampleWork,
}

impl Work for NoTiming {
    #[inline]
    fn probe(&mut self) {
        self.work.probe();
    }
    #[inline]
    fn bilinear(&mut self, level: u32, x: [u32; 2], y: [u32; 2]) {
        self.work.bilinear(level, x, y);
    }
}

impl Timer for NoTiming {
    #[inline]
    fn primitive(&mut self) {}
    #[inline]
    fn quad(&mut self, _: u32, _: u32, _: u32) {}
    #[inline]
    fn begin_fragment(&mut self, _: usize) {}
    #[inline]
    fn end_fragment(&mut self) {}
    fn work(&self) -> SampleWork {
        self.work
    }
    fn fork(&self) -> Option<Self> {
        Some(NoTiming::default())
    }
    fn merge(&mut self, other: Self) {
        self.work += other.work;
    }
}

/// Where each level of each texture starts, in cache lines.
#[derive(Clone, Debug)]
struct TexLayout {
    /// Per level: (first line, blocks per row).
    levels: Vec<(u64, u64)>,
    /// log2 of a line's block width and height in texels.
    shift_x: u32,
    shift_y: u32,
}

/// The address work of the cycle model: texel → cache line (and L1 bank). It depends only on the
/// maps' layout, not on time, so the forked timers of a parallel timed replay run it in their
/// tasks ([`deferred`]) and the in-order cycle model gets line addresses.
#[derive(Clone, Debug)]
pub struct AddressMap {
    layouts: Vec<TexLayout>,
    morton: bool,
    /// L1 banks (1: no bank model) and `banks − 1` when a power of two.
    banks: u64,
    bank_mask: Option<u64>,
    texel_order: TexelOrder,
}

impl AddressMap {
    fn new(cfg: &TimingConfig) -> Self {
        let banks = cfg.l1.banks.max(1) as u64;
        AddressMap {
            layouts: Vec::new(),
            morton: cfg.layout.morton,
            banks,
            bank_mask: banks.is_power_of_two().then(|| banks - 1),
            texel_order: cfg.layout.texel_order,
        }
    }

    /// The four texels of a bilinear sample of map `texture` become one access per distinct
    /// line, pushed onto `lines` in texel order (x0, y0), (x1, y0), (x0, y1), (x1, y1); returns
    /// the sample's bank conflicts and whether its first line was left out as a repeat. A line
    /// is one block of texels and blocks map to lines one to one, so two texels share a line
    /// exactly when they share a block column and a block row: the distinct lines follow from
    /// comparing the two columns and the two rows, with no search.
    ///
    /// `lines[from..]` are the current fragment's lines so far. When the sample's first line is
    /// the last of them (consecutive samples of a footprint often read the same line) it is not
    /// pushed but counted (returned `true`): a fragment's lookups all happen at one tick, so a
    /// lookup of the line just looked up is a hit with the same data tick and leaves the cache
    /// as it was (its way is already the most recent), and the cycle model books it as a hit
    /// without looking it up ([`Cache::repeat_hits`]). Only the first line can repeat: the
    /// sample's own lines are distinct.
    #[inline(always)]
    pub fn bilinear(
        &self,
        texture: usize,
        level: u32,
        x: [u32; 2],
        y: [u32; 2],
        lines: &mut Vec<u64>,
        from: usize,
    ) -> (u64, bool) {
        let layout = &self.layouts[texture];
        let (base, bx_count) = layout.levels[level as usize];
        let bx = x.map(|x| (x >> layout.shift_x) as u64);
        let by = y.map(|y| (y >> layout.shift_y) as u64);
        let morton_order = self.morton;
        let line = |bx: u64, by: u64| {
            base + if morton_order {
                morton(bx, by)
            } else {
                by * bx_count + bx
            }
        };
        let (new_column, new_row) = (bx[1] != bx[0], by[1] != by[0]);
        let l00 = line(bx[0], by[0]);
        let repeat = lines.len() > from && lines.last() == Some(&l00);
        if !repeat {
            lines.push(l00);
        }
        if new_column {
            lines.push(line(bx[1], by[0]));
        }
        if new_row {
            lines.push(line(bx[0], by[1]));
            if new_column {
                lines.push(line(bx[1], by[1]));
            }
        }
        if self.banks > 1 {
            // The line of each texel in texel order.
            let l10 = line(bx[1], by[0]);
            let texel_lines = [l00, l10, line(bx[0], by[1]), line(bx[1], by[1])];
            (self.bank_conflicts(layout, texel_lines, x, y), repeat)
        } else {
            (0, repeat)
        }
    }

    /// Bank conflicts of one bilinear sample: its distinct texels by bank; a bank read k times
    /// costs k − 1 conflicts (the largest such k over the banks, the reads being parallel).
    #[inline]
    fn bank_conflicts(&self, layout: &TexLayout, lines: [u64; 4], x: [u32; 2], y: [u32; 2]) -> u64 {
        let (mx, my) = ((1u32 << layout.shift_x) - 1, (1u32 << layout.shift_y) - 1);
        let per_line = 1u64 << (layout.shift_x + layout.shift_y);
        let mut seen: [(u32, u32); 4] = [(u32::MAX, u32::MAX); 4];
        let mut count = [0u8; 64];
        let mut worst = 0u8;
        for (k, (xx, yy)) in [(x[0], y[0]), (x[1], y[0]), (x[0], y[1]), (x[1], y[1])]
            .into_iter()
            .enumerate()
        {
            if seen[..k].contains(&(xx, yy)) {
                continue;
            }
            seen[k] = (xx, yy);
            let (ix, iy) = ((xx & mx) as u64, (yy & my) as u64);
            let within = match self.texel_order {
                TexelOrder::RowMajor => (iy << layout.shift_x) + ix,
                TexelOrder::Morton => morton(ix, iy),
            };
            let word = lines[k] * per_line + within;
            let bank = match self.bank_mask {
                Some(mask) => word & mask,
                None => word % self.banks,
            } as usize;
            count[bank] += 1;
            worst = worst.max(count[bank]);
        }
        worst.saturating_sub(1) as u64
    }
}

/// The block of texels one line holds: line bits / texel bits rounded down to a power of two,
/// as square as possible (wider when the exponent is odd). A block-compressed format (4 bits
/// per texel, 8 for BC3 and BC5) packs more texels in a line; replay refuses lines smaller than
/// one compressed block, so the shape always covers whole 4×4 blocks.
fn block_shape(line_bytes: u32, texel_bits: u32) -> (u32, u32) {
    let per_line = (8 * line_bytes / texel_bits.max(1)).max(1);
    let k = 31 - per_line.leading_zeros();
    (k.div_ceil(2), k / 2)
}

/// Busy and stall time of one unit.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct UnitTicks {
    pub items: u64,
    pub busy: u64,
    /// Waiting for input (the upstream FIFO was empty).
    pub input_empty: u64,
    /// Blocked because the FIFO after it was full.
    pub output_full: u64,
    /// Filter only: waiting for texels from the cache or memory.
    pub texel_wait: u64,
}
texsim_models::merge_fields!(UnitTicks {
    items,
    busy,
    input_empty,
    output_full,
    texel_wait
});

/// One unit's counters as reported, in cycles.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct UnitReport {
    pub items: u64,
    pub busy_cycles: f64,
    pub stalled_input_empty_cycles: f64,
    pub stalled_output_full_cycles: f64,
    #[serde(skip_serializing_if = "is_zero")]
    pub waiting_for_texels_cycles: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl UnitReport {
    fn of(u: &UnitTicks) -> Self {
        let c = |t: u64| t as f64 / TICKS as f64;
        UnitReport {
            items: u.items,
            busy_cycles: c(u.busy),
            stalled_input_empty_cycles: c(u.input_empty),
            stalled_output_full_cycles: c(u.output_full),
            waiting_for_texels_cycles: c(u.texel_wait),
        }
    }
}

/// One texture unit of several.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TexUnitReport {
    pub quads: u64,
    pub fragments: u64,
    /// When its last fragment left the output.
    pub finish_cycles: f64,
    pub filter_busy_cycles: f64,
    pub l1: CacheCounters,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub l1_bank_conflicts: Option<u64>,
}

/// How evenly the work spread over the texture units (1 = perfectly even).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Imbalance {
    /// The busiest unit's fragments over the mean.
    pub fragments_max_over_mean: f64,
    /// The last unit's finish over the mean finish.
    pub finish_max_over_mean: f64,
}

/// The L1s' banks.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BankReport {
    pub banks: u32,
    /// Extra bank reads: a sample whose texels put k reads on one bank counts k − 1.
    pub conflicts: u64,
    pub conflict_cycles: f64,
}

/// The shared L2's port (the arbiter of the units' L1 misses).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PortReport {
    pub bandwidth_bytes_per_cycle: u32,
    pub busy_cycles: f64,
    /// Cycles requests queued for the port.
    pub wait_cycles: f64,
}

/// Everything the cycle model measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TimingReport {
    pub total_cycles: u64,
    pub cycles_per_fragment: f64,
    pub setup: UnitReport,
    pub interp: UnitReport,
    pub address: UnitReport,
    pub filter: UnitReport,
    pub output: UnitReport,
    pub l1: CacheCounters,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub l2: Option<CacheCounters>,
    pub memory: MemoryCounters,
    pub memory_busy_cycles: f64,
    pub memory_wait_cycles: f64,
    /// memory bytes / total cycles.
    pub achieved_bytes_per_cycle: f64,
    pub line_bytes: u32,
    /// The effect units that worked (shaded scenes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub effects: Option<EffectsReport>,
    /// L1 banks (when `timing.l1.banks` > 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub l1_banks: Option<BankReport>,
    /// The L2 port (when `timing.l2.bandwidth_bytes_per_cycle` is set).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub l2_port: Option<PortReport>,
    /// The DRAM's rows (with `timing.dram`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dram: Option<DramCounters>,
    /// Per texture unit (`timing.units` > 1), by index; the unit counters above are their sums.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub per_unit: Option<BTreeMap<String, TexUnitReport>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imbalance: Option<Imbalance>,
}

/// A last-level miss: the cycle its request left for memory and its byte address.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Miss {
    pub cycle: u64,
    pub address: u64,
}

/// A fragment waiting in its texture unit's queue.
#[derive(Clone, Debug)]
struct Frag {
    lines: u32,
    /// Lookups of the line just looked up, left out of `lines` ([`AddressMap::bilinear`]).
    repeats: u32,
    bilinears: u64,
    conflicts: u64,
    ops: Ops,
    has_ops: bool,
}

#[derive(Clone, Debug)]
enum Event {
    Quad(u32),
    Frag(Frag),
}

const INTERP: usize = 0;
const ADDRESS: usize = 1;
const FILTER: usize = 2;
const OUTPUT: usize = 3;

/// One texture unit: its pipeline, FIFOs, effect units and L1, and the items it has queued.
struct TexUnit {
    l1: Cache,
    interp_free: u64,
    address_free: u64,
    filter_free: u64,
    output_free: u64,
    fx_free: [u64; effects::COUNT],
    /// Address start of the quads in the quad FIFO window (oldest first).
    quad_window: VecDeque<u64>,
    /// Filter start of the fragments in the fragment FIFO window (oldest first).
    frag_window: VecDeque<u64>,
    /// When the current quad's fragments are available to the address unit.
    quad_avail: u64,
    quad_first_address: Option<u64>,
    /// When the current quad's front effect units are done (0: none).
    quad_effects: u64,
    ticks: [UnitTicks; 4],
    fx: [UnitTicks; effects::COUNT],
    last_done: u64,
    quads: u64,
    fragments: u64,
    conflicts: u64,
    events: VecDeque<Event>,
    /// The queued fragments' lines, oldest first, from `lines_head` on (a vector and a cursor,
    /// compacted when half consumed; unused with one unit, whose fragments are served where
    /// they were mapped: [`CycleModel::serve_now`]).
    lines: Vec<u64>,
    lines_head: usize,
    /// The head fragment after its address phase: (lookup tick, addressed tick).
    addressed: Option<(u64, u64)>,
}

impl TexUnit {
    fn new(l1: Cache) -> Self {
        TexUnit {
            l1,
            interp_free: 0,
            address_free: 0,
            filter_free: 0,
            output_free: 0,
            fx_free: [0; effects::COUNT],
            quad_window: VecDeque::new(),
            frag_window: VecDeque::new(),
            quad_avail: 0,
            quad_first_address: None,
            quad_effects: 0,
            ticks: Default::default(),
            fx: Default::default(),
            last_done: 0,
            quads: 0,
            fragments: 0,
            conflicts: 0,
            events: VecDeque::new(),
            lines: Vec::with_capacity(64),
            lines_head: 0,
            addressed: None,
        }
    }
}

/// The L2's port: requests enter it at its bandwidth, in order.
struct Port {
    bandwidth: u32,
    transfer: u64,
    free: u64,
    busy: u64,
    wait: u64,
}

/// What the texture units share behind their L1s.
struct Shared {
    l2: Option<Cache>,
    port: Option<Port>,
    mem: Memory,
    misses: Option<Vec<Miss>>,
    line_bytes: u64,
}

impl Shared {
    /// An L1 miss of `line` leaving the L1 at tick `t`: when its data is back in the L1.
    #[inline]
    fn miss(&mut self, line: u64, t: u64) -> u64 {
        let Some(l2) = self.l2.as_mut() else {
            return self.memory(line, t);
        };
        let (t, transfer) = match self.port.as_mut() {
            None => (t, 0),
            Some(p) => {
                let start = t.max(p.free);
                p.wait += start - t;
                p.free = start + p.transfer;
                p.busy += p.transfer;
                (start, p.transfer)
            }
        };
        let arrival = match l2.lookup(line, t) {
            Lookup::Hit(ready) => ready,
            Lookup::Miss(slot) => {
                let t2 = t + l2.latency;
                let a = match self.misses.as_mut() {
                    Some(m) => {
                        m.push(Miss {
                            cycle: t2 / TICKS,
                            address: line * self.line_bytes,
                        });
                        self.mem.request(t2, line)
                    }
                    None => self.mem.request(t2, line),
                };
                l2.fill(slot, a);
                a
            }
        };
        arrival + transfer
    }

    #[inline]
    fn memory(&mut self, line: u64, t: u64) -> u64 {
        if let Some(m) = self.misses.as_mut() {
            m.push(Miss {
                cycle: t / TICKS,
                address: line * self.line_bytes,
            });
        }
        self.mem.request(t, line)
    }
}

/// The cycle model of one trace.
pub struct CycleModel {
    cfg: TimingConfig,
    map: Arc<AddressMap>,
    /// The first line after the maps laid out so far.
    next_line: u64,
    units: Vec<TexUnit>,
    shared: Shared,
    fx: [FxUnit; effects::COUNT],
    // Occupancy per item in ticks.
    setup_ticks: u64,
    interp_ticks: u64,
    address_ticks: u64,
    output_ticks: u64,
    setup_free: u64,
    setup: UnitTicks,
    /// Setup completion per primitive.
    prim_done: Vec<u64>,
    /// The unit the current quad went to.
    unit: usize,
    /// The current fragment: texture, the lines its bilinear samples touch, bank conflicts and
    /// effect operations. Its lines are `lines` followed by `buf[..n]`: samples mapped here go
    /// to the inline buffer (no capacity check per line), which spills into `lines` when it is
    /// nearly full and before lines mapped elsewhere are appended ([`CycleModel::mapped`]).
    texture: usize,
    lines: Vec<u64>,
    buf: [u64; FRAG_LINES],
    n: usize,
    /// The fragment's last line so far ([`NONE_LINE`]: none).
    last: u64,
    /// The current map's levels (first line, blocks per row) and line shape, when the fast
    /// mapping applies ([`CycleModel::fast_map`]); `cur_count` levels are valid (0: use the
    /// general [`AddressMap::bilinear`]).
    cur_levels: [(u64, u64); MAX_LEVELS],
    cur_count: usize,
    cur_shift: (u32, u32),
    /// Repeated lines left out of `lines`.
    repeats: u32,
    bilinears: u64,
    conflicts: u64,
    ops: Ops,
    has_ops: bool,
    pending: usize,
    work: SampleWork,
}

impl CycleModel {
    pub fn new(cfg: &TimingConfig, effects_cfg: &EffectsConfig, textures: &[Texture]) -> Self {
        let line = cfg.line_bytes();
        let per = |u: &texsim_models::config::UnitTiming| TICKS / u.per_cycle as u64;
        let iterations = effects::iterations(effects_cfg);
        let units = cfg.effects.units();
        let fx = std::array::from_fn(|i| FxUnit::new(iterations[i], units[i].1));
        let l2 = cfg.l2.as_ref().map(|c| Cache::new(c, line, TICKS));
        let port = cfg
            .l2
            .as_ref()
            .and_then(|c| c.bandwidth_bytes_per_cycle)
            .map(|bw| Port {
                bandwidth: bw,
                transfer: (line as u64 * TICKS).div_ceil(bw as u64),
                free: 0,
                busy: 0,
                wait: 0,
            });
        let mut model = CycleModel {
            cfg: cfg.clone(),
            map: Arc::new(AddressMap::new(cfg)),
            next_line: 0,
            units: (0..cfg.units)
                .map(|_| TexUnit::new(Cache::new(&cfg.l1, line, TICKS)))
                .collect(),
            shared: Shared {
                l2,
                port,
                mem: Memory::new(&cfg.memory, line, TICKS).with_dram(cfg.dram.as_ref(), TICKS),
                misses: None,
                line_bytes: line as u64,
            },
            fx,
            setup_ticks: cfg.setup_cycles as u64 * TICKS,
            interp_ticks: per(&cfg.interp),
            address_ticks: per(&cfg.address),
            output_ticks: per(&cfg.output),
            setup_free: 0,
            setup: UnitTicks::default(),
            prim_done: Vec::new(),
            unit: 0,
            texture: 0,
            lines: Vec::with_capacity(64),
            buf: [0; FRAG_LINES],
            n: 0,
            last: NONE_LINE,
            cur_levels: [(0, 0); MAX_LEVELS],
            cur_count: 0,
            cur_shift: (0, 0),
            repeats: 0,
            bilinears: 0,
            conflicts: 0,
            ops: [0; effects::COUNT],
            has_ops: false,
            pending: 0,
            work: SampleWork::default(),
        };
        for t in textures {
            let sizes: Vec<_> = t.levels.iter().map(|l| (l.width, l.height)).collect();
            model.add_layout(&sizes, t.format.bits_per_texel());
        }
        model.select(0);
        model
    }

    /// Map `texture` is current: its levels copied for the fast mapping when it applies
    /// (row-major blocks, no bank model, at most [`MAX_LEVELS`] levels), else none.
    #[inline(never)]
    fn select(&mut self, texture: usize) {
        self.texture = texture;
        self.cur_count = 0;
        let map = &self.map;
        if map.morton || map.banks > 1 {
            return;
        }
        let Some(layout) = map.layouts.get(texture) else {
            return;
        };
        if layout.levels.len() > MAX_LEVELS {
            return;
        }
        self.cur_levels[..layout.levels.len()].copy_from_slice(&layout.levels);
        self.cur_count = layout.levels.len();
        self.cur_shift = (layout.shift_x, layout.shift_y);
    }

    /// Move the inline lines to `lines` (the buffer is nearly full, or lines mapped elsewhere
    /// follow).
    #[cold]
    #[inline(never)]
    fn spill(&mut self) {
        self.lines.extend_from_slice(&self.buf[..self.n]);
        self.n = 0;
    }

    /// The current fragment's lines so far, in order.
    #[cfg(test)]
    fn fragment_lines(&self) -> Vec<u64> {
        let mut v = self.lines.clone();
        v.extend_from_slice(&self.buf[..self.n]);
        v
    }

    /// Keep every last-level miss (for `--miss-trace`).
    pub fn record_misses(&mut self) {
        self.shared.misses = Some(Vec::new());
    }

    /// The last-level misses so far, in the order of their cycles.
    pub fn take_misses(&mut self) -> Vec<Miss> {
        self.flush();
        let mut m = self.shared.misses.take().unwrap_or_default();
        m.sort();
        m
    }

    /// Lay out a map after the previous ones: blocked (or Morton-ordered blocks) per level.
    fn add_layout(&mut self, levels: &[(u32, u32)], texel_bits: u32) {
        let (sx, sy) = block_shape(self.cfg.line_bytes(), texel_bits);
        let levels = levels
            .iter()
            .map(|&(w, h)| {
                let (bx, by) = ((w as u64).div_ceil(1 << sx), (h as u64).div_ceil(1 << sy));
                let lines = if self.cfg.layout.morton {
                    bx.max(by).next_power_of_two().pow(2)
                } else {
                    bx * by
                };
                let base = self.next_line;
                self.next_line += lines;
                (base, bx)
            })
            .collect();
        Arc::make_mut(&mut self.map).layouts.push(TexLayout {
            levels,
            shift_x: sx,
            shift_y: sy,
        });
        // A map added later is laid out after this one: the current map's copy stays valid, but
        // it is refreshed all the same (one per map).
        self.select(self.texture);
    }

    /// Schedule one item on a unit: returns its start tick and books the stall it saw.
    #[inline]
    fn schedule(unit: &mut UnitTicks, free: u64, input: u64, space: u64) -> u64 {
        let start = free.max(input).max(space);
        if start > free {
            if space > input && space > free {
                unit.output_full += start - free.max(input);
                unit.input_empty += input.saturating_sub(free);
            } else {
                unit.input_empty += start - free;
            }
        }
        unit.items += 1;
        start
    }

    /// Run `ops` through the effect units `range` in order from tick `input`: when the first
    /// starts and when the last is done (`input` for both when none has work).
    #[inline]
    fn effect_chain(
        fx: &[FxUnit; effects::COUNT],
        u: &mut TexUnit,
        ops: &Ops,
        range: std::ops::Range<usize>,
        mut input: u64,
    ) -> (u64, u64) {
        let mut first = None;
        for i in range {
            let n = ops[i];
            if n == 0 {
                continue;
            }
            let t = &mut u.fx[i];
            let start = Self::schedule(t, u.fx_free[i], input, 0);
            t.items += n as u64 - 1;
            let (occupancy, done) = fx[i].run(n, start);
            t.busy += occupancy;
            u.fx_free[i] = start + occupancy;
            first.get_or_insert(start);
            input = done;
        }
        (first.unwrap_or(input), input)
    }

    /// The line that holds texel (x, y) of `level` of the current map (the definition the
    /// per-sample de-duplication in `bilinear` is tested against).
    #[cfg(test)]
    fn line_of(&self, level: u32, x: u32, y: u32) -> u64 {
        let layout = &self.map.layouts[self.texture];
        let (base, bx_count) = layout.levels[level as usize];
        let (bx, by) = ((x >> layout.shift_x) as u64, (y >> layout.shift_y) as u64);
        let index = if self.cfg.layout.morton {
            morton(bx, by)
        } else {
            by * bx_count + bx
        };
        base + index
    }

    /// The unit a quad at pixel (x, y) goes to: its screen tile, interleaved.
    #[inline]
    fn unit_of(&self, x: u32, y: u32) -> usize {
        let n = self.units.len() as u32;
        if n == 1 {
            return 0;
        }
        let t = self.cfg.distribution.tile_pixels;
        ((x / t + y / t) % n) as usize
    }

    /// Work a unit's queue up to its next lookup: quads, then the head fragment's address phase.
    fn prepare(&mut self, ui: usize) {
        let cfg = &self.cfg;
        let u = &mut self.units[ui];
        while u.addressed.is_none() {
            match u.events.front() {
                None => return,
                Some(Event::Quad(primitive)) => {
                    let input = self
                        .prim_done
                        .get(*primitive as usize)
                        .copied()
                        .unwrap_or(0);
                    u.events.pop_front();
                    // The quad FIFO holds `depth` quads: quad j may start once quad j − depth
                    // has started addressing.
                    let depth = cfg.quad_fifo_depth as usize;
                    let space = if u.quad_window.len() >= depth {
                        u.quad_window.pop_front().unwrap_or(0)
                    } else {
                        0
                    };
                    let t = &mut u.ticks[INTERP];
                    let start = Self::schedule(t, u.interp_free, input, space);
                    t.busy += self.interp_ticks;
                    u.interp_free = start + self.interp_ticks;
                    u.quad_avail = u.interp_free + cfg.interp.latency_cycles as u64 * TICKS;
                    u.quad_first_address = None;
                    u.quad_effects = 0;
                    u.quads += 1;
                }
                Some(Event::Frag(f)) => {
                    let (has_ops, ops) = (f.has_ops, f.ops);
                    u.addressed = Some(Self::address(
                        cfg,
                        &self.fx,
                        self.address_ticks,
                        u,
                        has_ops,
                        &ops,
                    ));
                }
            }
        }
    }

    /// The address phase of a unit's next fragment (its quad processed): returns its
    /// (lookup tick, addressed tick).
    #[inline(always)]
    fn address(
        cfg: &TimingConfig,
        fx: &[FxUnit; effects::COUNT],
        address_ticks: u64,
        u: &mut TexUnit,
        has_ops: bool,
        ops: &Ops,
    ) -> (u64, u64) {
        // A shaded quad leaves the quad FIFO into the front effect units (their pipelines hold
        // it until addressing); a plain one into the address unit.
        let mut left_fifo = None;
        if has_ops && ops[effects::FRONT].iter().any(|&n| n > 0) {
            let (first, done) = Self::effect_chain(fx, u, ops, effects::FRONT, u.quad_avail);
            u.quad_effects = done;
            left_fifo = Some(first);
        }
        // Address unit: waits for the quad and for room in the fragment FIFO.
        let depth = cfg.fragment_fifo_depth as usize;
        let space = if u.frag_window.len() >= depth {
            u.frag_window.pop_front().unwrap_or(0)
        } else {
            0
        };
        let input = u.quad_avail.max(u.quad_effects);
        let t = &mut u.ticks[ADDRESS];
        let a_start = Self::schedule(t, u.address_free, input, space);
        t.busy += address_ticks;
        u.address_free = a_start + address_ticks;
        if u.quad_first_address.is_none() {
            u.quad_first_address = Some(a_start);
            u.quad_window.push_back(left_fifo.unwrap_or(a_start));
        }
        let addressed = u.address_free + cfg.address.latency_cycles as u64 * TICKS;
        // Tag lookups at the end of addressing; misses go out then.
        (u.address_free, addressed)
    }

    /// One unit: the current fragment goes through at once, its lines read where they were
    /// mapped. With one unit every fragment is served as soon as it ends ([`advance`] serves
    /// while the unit has one addressed), so the queue holds only the quads since, which
    /// [`CycleModel::prepare`] works first: the same steps, in the same order, as queueing the
    /// fragment and serving it (`one_unit_serves_as_the_queue_did` compares the two).
    ///
    /// [`advance`]: CycleModel::advance
    #[inline(always)]
    fn serve_now(&mut self, f: &Frag) {
        self.prepare(0);
        debug_assert!(self.units[0].events.is_empty() && self.units[0].addressed.is_none());
        if !self.lines.is_empty() {
            self.spill();
        }
        let u = &mut self.units[0];
        let (lookup, addressed) = Self::address(
            &self.cfg,
            &self.fx,
            self.address_ticks,
            u,
            f.has_ops,
            &f.ops,
        );
        let shared = &mut self.shared;
        let lines: &[u64] = if self.lines.is_empty() {
            &self.buf[..self.n]
        } else {
            &self.lines
        };
        let data =
            u.l1.lookup_all(lines, lookup, |line, t| shared.miss(line, t));
        Self::serve(
            &self.cfg,
            &self.fx,
            self.output_ticks,
            u,
            f,
            addressed,
            data,
        );
    }

    /// Serve the head fragment of unit `ui` (addressed): its lookups, filter, back effect
    /// units and output.
    fn complete(&mut self, ui: usize) {
        let cfg = &self.cfg;
        let u = &mut self.units[ui];
        let Some((lookup, addressed)) = u.addressed.take() else {
            return;
        };
        let Some(Event::Frag(f)) = u.events.pop_front() else {
            return;
        };
        self.pending -= 1;
        let (head, end) = (u.lines_head, u.lines_head + f.lines as usize);
        let shared = &mut self.shared;
        let data =
            u.l1.lookup_all(&u.lines[head..end], lookup, |line, t| shared.miss(line, t));
        if end == u.lines.len() {
            u.lines.clear();
            u.lines_head = 0;
        } else if end > u.lines.len() / 2 {
            u.lines.drain(..end);
            u.lines_head = 0;
        } else {
            u.lines_head = end;
        }
        Self::serve(cfg, &self.fx, self.output_ticks, u, &f, addressed, data);
    }

    /// The rest of serving a fragment once its lines are looked up (their data at `data`):
    /// the repeats' hits, the filter, back effect units and output.
    #[inline(always)]
    fn serve(
        cfg: &TimingConfig,
        fx: &[FxUnit; effects::COUNT],
        output_ticks: u64,
        u: &mut TexUnit,
        f: &Frag,
        addressed: u64,
        data: u64,
    ) {
        u.l1.repeat_hits(f.repeats);
        // Filter unit: per_cycle bilinear samples per cycle, plus the bank conflicts' cycles.
        let occupancy = (f.bilinears * TICKS).div_ceil(cfg.filter.per_cycle as u64)
            + f.conflicts * cfg.l1.bank_conflict_cycles as u64 * TICKS;
        let t = &mut u.ticks[FILTER];
        let ready = addressed.max(data);
        let f_start = Self::schedule(t, u.filter_free, ready, 0);
        if data > addressed && f_start > u.filter_free.max(addressed) {
            t.texel_wait += f_start - u.filter_free.max(addressed);
        }
        t.busy += occupancy;
        u.filter_free = f_start + occupancy;
        u.frag_window.push_back(f_start);
        let mut filtered = u.filter_free + cfg.filter.latency_cycles as u64 * TICKS;
        if f.has_ops {
            filtered = Self::effect_chain(fx, u, &f.ops, effects::BACK, filtered).1;
        }
        // Output unit.
        let t = &mut u.ticks[OUTPUT];
        let o_start = Self::schedule(t, u.output_free, filtered, 0);
        t.busy += output_ticks;
        u.output_free = o_start + output_ticks;
        u.last_done = u
            .last_done
            .max(u.output_free + cfg.output.latency_cycles as u64 * TICKS);
        u.fragments += 1;
        u.conflicts += f.conflicts;
    }

    /// Serve fragments while every unit has one addressed (or too many wait), earliest lookup
    /// first; `all` serves every queued fragment.
    fn advance(&mut self, all: bool) {
        if self.units.len() == 1 {
            // One unit: its addressed fragment is always the earliest, every unit has one.
            loop {
                self.prepare(0);
                if self.units[0].addressed.is_none() {
                    return;
                }
                self.complete(0);
            }
        }
        loop {
            let mut best: Option<(u64, usize)> = None;
            let mut every = true;
            for ui in 0..self.units.len() {
                self.prepare(ui);
                match self.units[ui].addressed {
                    Some((t, _)) => {
                        if best.is_none_or(|(b, _)| t < b) {
                            best = Some((t, ui));
                        }
                    }
                    None => every = false,
                }
            }
            let Some((_, ui)) = best else { return };
            if !(every || all || self.pending > PENDING_LIMIT) {
                return;
            }
            self.complete(ui);
        }
    }

    fn flush(&mut self) {
        self.advance(true);
    }

    /// Close the model: the counters in cycles.
    pub fn report(&mut self, fragments: u64) -> TimingReport {
        self.flush();
        let c = |t: u64| t as f64 / TICKS as f64;
        let mut sum: [UnitTicks; 4] = Default::default();
        let mut fx: [UnitTicks; effects::COUNT] = Default::default();
        let mut l1 = CacheCounters::default();
        let mut conflicts = 0;
        let mut last_done = 0;
        for u in &self.units {
            for (s, t) in sum.iter_mut().zip(&u.ticks) {
                *s += t;
            }
            for (s, t) in fx.iter_mut().zip(&u.fx) {
                *s += t;
            }
            l1 += &u.l1.counters();
            conflicts += u.conflicts;
            last_done = last_done.max(u.last_done);
        }
        let total = last_done.div_ceil(TICKS);
        let mem = &self.shared.mem;
        let n = self.units.len();
        let (per_unit, imbalance) = if n > 1 {
            let per: BTreeMap<String, TexUnitReport> = self
                .units
                .iter()
                .enumerate()
                .map(|(i, u)| {
                    (
                        format!("unit_{i:02}"),
                        TexUnitReport {
                            quads: u.quads,
                            fragments: u.fragments,
                            finish_cycles: c(u.last_done),
                            filter_busy_cycles: c(u.ticks[FILTER].busy),
                            l1: u.l1.counters(),
                            l1_bank_conflicts: (self.cfg.l1.banks > 1).then_some(u.conflicts),
                        },
                    )
                })
                .collect();
            let frags: Vec<f64> = self.units.iter().map(|u| u.fragments as f64).collect();
            let finish: Vec<f64> = self.units.iter().map(|u| c(u.last_done)).collect();
            let ratio = |v: &[f64]| {
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                let max = v.iter().cloned().fold(0.0, f64::max);
                if mean > 0.0 {
                    max / mean
                } else {
                    1.0
                }
            };
            (
                Some(per),
                Some(Imbalance {
                    fragments_max_over_mean: ratio(&frags),
                    finish_max_over_mean: ratio(&finish),
                }),
            )
        } else {
            (None, None)
        };
        let fx_reports: [UnitReport; effects::COUNT] =
            std::array::from_fn(|i| UnitReport::of(&fx[i]));
        TimingReport {
            total_cycles: total,
            cycles_per_fragment: total as f64 / fragments.max(1) as f64,
            setup: UnitReport::of(&self.setup),
            interp: UnitReport::of(&sum[INTERP]),
            address: UnitReport::of(&sum[ADDRESS]),
            filter: UnitReport::of(&sum[FILTER]),
            output: UnitReport::of(&sum[OUTPUT]),
            l1,
            l2: self.shared.l2.as_ref().map(|l| l.counters()),
            memory: mem.counters.clone(),
            memory_busy_cycles: c(mem.counters.busy_ticks),
            memory_wait_cycles: c(mem.counters.wait_ticks),
            achieved_bytes_per_cycle: mem.counters.bytes as f64 / total.max(1) as f64,
            line_bytes: self.cfg.line_bytes(),
            effects: EffectsReport::new(&self.fx, &fx_reports),
            l1_banks: (self.cfg.l1.banks > 1).then(|| BankReport {
                banks: self.cfg.l1.banks,
                conflicts,
                conflict_cycles: (conflicts * self.cfg.l1.bank_conflict_cycles as u64) as f64,
            }),
            l2_port: self.shared.port.as_ref().map(|p| PortReport {
                bandwidth_bytes_per_cycle: p.bandwidth,
                busy_cycles: c(p.busy),
                wait_cycles: c(p.wait),
            }),
            dram: mem.dram_counters(),
            per_unit,
            imbalance,
        }
    }
}

/// Interleave the bits of x and y (x in the even bits).
#[inline]
pub fn morton(x: u64, y: u64) -> u64 {
    fn spread(mut v: u64) -> u64 {
        v &= 0xffff_ffff;
        v = (v | (v << 16)) & 0x0000_ffff_0000_ffff;
        v = (v | (v << 8)) & 0x00ff_00ff_00ff_00ff;
        v = (v | (v << 4)) & 0x0f0f_0f0f_0f0f_0f0f;
        v = (v | (v << 2)) & 0x3333_3333_3333_3333;
        (v | (v << 1)) & 0x5555_5555_5555_5555
    }
    spread(x) | (spread(y) << 1)
}

impl Work for CycleModel {
    #[inline]
    fn texture(&mut self, id: usize) {
        if id != self.texture {
            self.select(id);
        }
    }

    #[inline]
    fn probe(&mut self) {
        self.work.probe();
    }

    /// The four texels of a bilinear sample become one access per distinct line
    /// ([`AddressMap::bilinear`]).
    #[inline(always)]
    fn bilinear(&mut self, level: u32, x: [u32; 2], y: [u32; 2]) {
        self.work.bilinear(level, x, y);
        self.bilinears += 1;
        let l = level as usize;
        if l < self.cur_count {
            // `cur_count` ≤ MAX_LEVELS, a power of two: the mask only drops a bounds check.
            self.fast_map(l & (MAX_LEVELS - 1), x, y);
        } else {
            self.general_map(level, x, y);
        }
    }
}

impl CycleModel {
    /// A bilinear sample by the general mapping ([`AddressMap::bilinear`], after the inline
    /// lines so far).
    #[inline(never)]
    fn general_map(&mut self, level: u32, x: [u32; 2], y: [u32; 2]) {
        if self.n > 0 {
            self.spill();
        }
        let (conflicts, repeat) = self
            .map
            .bilinear(self.texture, level, x, y, &mut self.lines, 0);
        self.conflicts += conflicts;
        self.repeats += repeat as u32;
        if let Some(&last) = self.lines.last() {
            self.last = last;
        }
    }
}

impl CycleModel {
    /// [`AddressMap::bilinear`] for row-major blocks without banks on level `l` of the current
    /// map (copied by [`CycleModel::select`]), into the inline buffer: the four candidate lines
    /// are written at once and the count advances by what is new, with no branch on the texels
    /// and no capacity check per line. The lines in texel order are (x0, y0), (x1, y0) when the
    /// columns differ, (x0, y1) when the rows differ and (x1, y1) when both do; the first is
    /// left out when it is the fragment's last line (a repeat). The last line of a sample is
    /// always that of (x1, y1). Tested against the general mapping
    /// (`the_fast_mapping_gives_the_general_mappings_lines`).
    #[inline(always)]
    fn fast_map(&mut self, l: usize, x: [u32; 2], y: [u32; 2]) {
        let (base, stride) = self.cur_levels[l];
        let (sx, sy) = self.cur_shift;
        let (bx0, bx1) = ((x[0] >> sx) as u64, (x[1] >> sx) as u64);
        let (r0, r1) = (
            base + (y[0] >> sy) as u64 * stride,
            base + (y[1] >> sy) as u64 * stride,
        );
        let (l00, l10, l01, l11) = (r0 + bx0, r0 + bx1, r1 + bx0, r1 + bx1);
        let (new_column, new_row) = ((bx0 != bx1) as usize, (r0 != r1) as usize);
        if self.n > FRAG_LINES - 4 {
            self.spill();
        }
        let n = self.n;
        let Some(s) = self.buf.get_mut(n..n + 4) else {
            return;
        };
        let repeat = l00 == self.last;
        s[0] = l00;
        let mut k = !repeat as usize;
        s[k & 3] = l10;
        k += new_column;
        s[k & 3] = l01;
        k += new_row;
        s[k & 3] = l11;
        k += new_column & new_row;
        self.n = n + k;
        self.last = l11;
        self.repeats += repeat as u32;
    }

    /// Bilinear samples of the current fragment already mapped to their lines (by a forked
    /// timer, [`deferred`]): the same state as [`Work::bilinear`] on each would leave.
    #[inline]
    fn mapped(&mut self, lines: &[u64], repeats: u32, bilinears: u64, conflicts: u64) {
        self.spill();
        self.lines.extend_from_slice(lines);
        if let Some(&last) = lines.last() {
            self.last = last;
        }
        self.repeats += repeats;
        self.bilinears += bilinears;
        self.conflicts += conflicts;
    }
}

impl Timer for CycleModel {
    fn add_map(&mut self, levels: &[(u32, u32)], texel_bytes: u32) {
        self.add_layout(levels, 8 * texel_bytes);
    }

    fn primitive(&mut self) {
        let u = &mut self.setup;
        let start = Self::schedule(u, self.setup_free, 0, 0);
        u.busy += self.setup_ticks;
        self.setup_free = start + self.setup_ticks;
        self.prim_done.push(self.setup_free);
    }

    fn quad(&mut self, primitive: u32, x: u32, y: u32) {
        self.unit = self.unit_of(x, y);
        self.units[self.unit]
            .events
            .push_back(Event::Quad(primitive));
    }

    #[inline]
    fn begin_fragment(&mut self, texture: usize) {
        if texture != self.texture {
            self.select(texture);
        }
        self.lines.clear();
        self.n = 0;
        self.last = NONE_LINE;
        self.repeats = 0;
        self.bilinears = 0;
        self.conflicts = 0;
        self.ops = [0; effects::COUNT];
        self.has_ops = false;
    }

    #[inline]
    fn effect_ops(&mut self, ops: &Ops) {
        if self.cfg.effects.enabled {
            for (a, b) in self.ops.iter_mut().zip(ops) {
                *a += b;
            }
            self.has_ops = true;
        }
    }

    fn end_fragment(&mut self) {
        let f = Frag {
            lines: (self.lines.len() + self.n) as u32,
            repeats: self.repeats,
            bilinears: self.bilinears,
            conflicts: self.conflicts,
            ops: self.ops,
            has_ops: self.has_ops,
        };
        if self.units.len() == 1 {
            self.serve_now(&f);
            return;
        }
        let u = &mut self.units[self.unit];
        u.lines.extend_from_slice(&self.lines);
        u.lines.extend_from_slice(&self.buf[..self.n]);
        u.events.push_back(Event::Frag(f));
        self.pending += 1;
        self.advance(false);
    }

    fn work(&self) -> SampleWork {
        self.work
    }
    fn fork(&self) -> Option<Self> {
        None
    }
    fn merge(&mut self, _: Self) {}
}

#[cfg(test)]
mod tests;
