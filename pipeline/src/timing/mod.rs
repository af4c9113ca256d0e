//! The cycle model: the texture unit as a chain of units joined by bounded FIFOs, with the
//! texture cache and memory behind the addressing unit.
//!
//! ```text
//! setup ─▶ interp ─[quad FIFO]─▶ address ─[fragment FIFO]─▶ filter ─▶ output
//!  per prim   per quad            per fragment: tag lookups,     ⌈bilinears / units⌉
//!                                 misses go to L2 / memory
//! ```
//!
//! Time is kept in ticks (1/64 cycle) so that units taking several items per cycle stay exact
//! in integers. Items flow in order; for each item and unit the model computes
//! `start = max(input available, unit free, space in the FIFO after it)` and the unit is busy
//! for its occupancy; the result is available `latency` cycles after the occupancy ends. The
//! filter additionally waits for the fragment's texels: misses are issued when the address unit
//! finishes (the prefetching architecture of Igehy et al. 1998), so later fragments proceed
//! while misses are in flight, as far as the fragment FIFO allows.
//!
//! Timing never changes results: the fixed-point kernels run exactly as in functional mode and
//! only report their texel reads through [`Work`].

pub mod cache;
pub mod memory;

use std::collections::VecDeque;

use serde::Serialize;
use texsim_models::config::TimingConfig;
use texsim_models::stages::sampler::{SampleWork, Work};
use texsim_models::texture::Texture;

use cache::{Cache, CacheCounters, Lookup};
use memory::{Memory, MemoryCounters};

/// Ticks per cycle.
pub const TICKS: u64 = 64;

/// What the pipeline tells its timer. The functional mode's timer only counts.
pub trait Timer: Work {
    /// Register an effect map (sizes per level, bytes per texel) after the colour textures.
    fn add_map(&mut self, _levels: &[(u32, u32)], _texel_bytes: u32) {}
    fn primitive(&mut self);
    fn quad(&mut self, primitive: u32);
    fn begin_fragment(&mut self, texture: usize);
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
    fn quad(&mut self, _: u32) {}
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

/// The block of texels one line holds: line_bytes / texel_bytes rounded down to a power of two,
/// as square as possible (wider when the exponent is odd).
fn block_shape(line_bytes: u32, texel_bytes: u32) -> (u32, u32) {
    let per_line = (line_bytes / texel_bytes.max(1)).max(1);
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
}

/// The cycle model of one trace.
pub struct CycleModel {
    cfg: TimingConfig,
    layouts: Vec<TexLayout>,
    /// The first line after the maps laid out so far.
    next_line: u64,
    l1: Cache,
    l2: Option<Cache>,
    mem: Memory,
    // Occupancy per item in ticks and latencies in ticks.
    setup_ticks: u64,
    interp_ticks: u64,
    address_ticks: u64,
    output_ticks: u64,
    // When each unit is free again.
    setup_free: u64,
    interp_free: u64,
    address_free: u64,
    filter_free: u64,
    output_free: u64,
    /// Setup completion per primitive.
    prim_done: Vec<u64>,
    /// Address start of the quads in the quad FIFO window (oldest first).
    quad_window: VecDeque<u64>,
    /// Filter start of the fragments in the fragment FIFO window (oldest first).
    frag_window: VecDeque<u64>,
    /// When the current quad's fragments are available to the address unit.
    quad_avail: u64,
    quad_first_address: Option<u64>,
    /// The current fragment: texture and the lines its bilinear samples touch.
    texture: usize,
    lines: Vec<u64>,
    bilinears: u64,
    work: SampleWork,
    last_done: u64,
    pub units: [UnitTicks; 5],
}

const SETUP: usize = 0;
const INTERP: usize = 1;
const ADDRESS: usize = 2;
const FILTER: usize = 3;
const OUTPUT: usize = 4;

impl CycleModel {
    pub fn new(cfg: &TimingConfig, textures: &[Texture]) -> Self {
        let line = cfg.line_bytes();
        let per = |u: &texsim_models::config::UnitTiming| TICKS / u.per_cycle as u64;
        let mut model = CycleModel {
            cfg: cfg.clone(),
            layouts: Vec::new(),
            next_line: 0,
            l1: Cache::new(&cfg.l1, line, TICKS),
            l2: cfg.l2.as_ref().map(|c| Cache::new(c, line, TICKS)),
            mem: Memory::new(&cfg.memory, line, TICKS),
            setup_ticks: cfg.setup_cycles as u64 * TICKS,
            interp_ticks: per(&cfg.interp),
            address_ticks: per(&cfg.address),
            output_ticks: per(&cfg.output),
            setup_free: 0,
            interp_free: 0,
            address_free: 0,
            filter_free: 0,
            output_free: 0,
            prim_done: Vec::new(),
            quad_window: VecDeque::new(),
            frag_window: VecDeque::new(),
            quad_avail: 0,
            quad_first_address: None,
            texture: 0,
            lines: Vec::with_capacity(64),
            bilinears: 0,
            work: SampleWork::default(),
            last_done: 0,
            units: Default::default(),
        };
        for t in textures {
            let sizes: Vec<_> = t.levels.iter().map(|l| (l.width, l.height)).collect();
            model.add_layout(&sizes, 4);
        }
        model
    }

    /// Lay out a map after the previous ones: blocked (or Morton-ordered blocks) per level.
    fn add_layout(&mut self, levels: &[(u32, u32)], texel_bytes: u32) {
        let (sx, sy) = block_shape(self.cfg.line_bytes(), texel_bytes);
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
        self.layouts.push(TexLayout {
            levels,
            shift_x: sx,
            shift_y: sy,
        });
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

    /// The line that holds texel (x, y) of `level` of the current map (the definition the
    /// per-sample de-duplication in `bilinear` is tested against).
    #[cfg(test)]
    fn line_of(&self, level: u32, x: u32, y: u32) -> u64 {
        let layout = &self.layouts[self.texture];
        let (base, bx_count) = layout.levels[level as usize];
        let (bx, by) = ((x >> layout.shift_x) as u64, (y >> layout.shift_y) as u64);
        let index = if self.cfg.layout.morton {
            morton(bx, by)
        } else {
            by * bx_count + bx
        };
        base + index
    }

    /// Fetch a line at tick `t` through the hierarchy; returns when its data is there.
    #[inline]
    fn fetch(&mut self, line: u64, t: u64) -> u64 {
        match self.l1.lookup(line, t) {
            Lookup::Hit(ready) => ready,
            Lookup::Miss(slot) => {
                let t2 = t + self.l1.latency;
                let arrival = match self.l2.as_mut() {
                    None => self.mem.request(t2),
                    Some(l2) => match l2.lookup(line, t2) {
                        Lookup::Hit(ready) => ready,
                        Lookup::Miss(slot2) => {
                            let a = self.mem.request(t2 + l2.latency);
                            l2.fill(slot2, a);
                            a
                        }
                    },
                };
                self.l1.fill(slot, arrival);
                arrival
            }
        }
    }

    /// Close the model: the counters in cycles.
    pub fn report(&self, fragments: u64) -> TimingReport {
        let c = |t: u64| t as f64 / TICKS as f64;
        let unit = |u: &UnitTicks| UnitReport {
            items: u.items,
            busy_cycles: c(u.busy),
            stalled_input_empty_cycles: c(u.input_empty),
            stalled_output_full_cycles: c(u.output_full),
            waiting_for_texels_cycles: c(u.texel_wait),
        };
        let total = self.last_done.div_ceil(TICKS);
        TimingReport {
            total_cycles: total,
            cycles_per_fragment: total as f64 / fragments.max(1) as f64,
            setup: unit(&self.units[SETUP]),
            interp: unit(&self.units[INTERP]),
            address: unit(&self.units[ADDRESS]),
            filter: unit(&self.units[FILTER]),
            output: unit(&self.units[OUTPUT]),
            l1: self.l1.counters.clone(),
            l2: self.l2.as_ref().map(|l| l.counters.clone()),
            memory: self.mem.counters.clone(),
            memory_busy_cycles: c(self.mem.counters.busy_ticks),
            memory_wait_cycles: c(self.mem.counters.wait_ticks),
            achieved_bytes_per_cycle: self.mem.counters.bytes as f64 / total.max(1) as f64,
            line_bytes: self.cfg.line_bytes(),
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
        self.texture = id;
    }

    #[inline]
    fn probe(&mut self) {
        self.work.probe();
    }

    /// The four texels of a bilinear sample become one access per distinct line, in texel
    /// order (x0, y0), (x1, y0), (x0, y1), (x1, y1). A line is one block of texels and blocks map
    /// to lines one to one, so two texels share a line exactly when they share a block column
    /// and a block row: the distinct lines follow from comparing the two columns and the two
    /// rows, with no search.
    #[inline]
    fn bilinear(&mut self, level: u32, x: [u32; 2], y: [u32; 2]) {
        self.work.bilinear(level, x, y);
        self.bilinears += 1;
        let layout = &self.layouts[self.texture];
        let (base, bx_count) = layout.levels[level as usize];
        let bx = x.map(|x| (x >> layout.shift_x) as u64);
        let by = y.map(|y| (y >> layout.shift_y) as u64);
        let morton_order = self.cfg.layout.morton;
        let line = |bx: u64, by: u64| {
            base + if morton_order {
                morton(bx, by)
            } else {
                by * bx_count + bx
            }
        };
        let (new_column, new_row) = (bx[1] != bx[0], by[1] != by[0]);
        self.lines.push(line(bx[0], by[0]));
        if new_column {
            self.lines.push(line(bx[1], by[0]));
        }
        if new_row {
            self.lines.push(line(bx[0], by[1]));
            if new_column {
                self.lines.push(line(bx[1], by[1]));
            }
        }
    }
}

impl Timer for CycleModel {
    fn add_map(&mut self, levels: &[(u32, u32)], texel_bytes: u32) {
        self.add_layout(levels, texel_bytes);
    }

    fn primitive(&mut self) {
        let u = &mut self.units[SETUP];
        let start = Self::schedule(u, self.setup_free, 0, 0);
        u.busy += self.setup_ticks;
        self.setup_free = start + self.setup_ticks;
        self.prim_done.push(self.setup_free);
    }

    fn quad(&mut self, primitive: u32) {
        let input = self.prim_done.get(primitive as usize).copied().unwrap_or(0);
        // The quad FIFO holds `depth` quads: quad j may start once quad j − depth has started
        // addressing.
        let depth = self.cfg.quad_fifo_depth as usize;
        let space = if self.quad_window.len() >= depth {
            self.quad_window.pop_front().unwrap_or(0)
        } else {
            0
        };
        let u = &mut self.units[INTERP];
        let start = Self::schedule(u, self.interp_free, input, space);
        u.busy += self.interp_ticks;
        self.interp_free = start + self.interp_ticks;
        self.quad_avail = self.interp_free + self.cfg.interp.latency_cycles as u64 * TICKS;
        self.quad_first_address = None;
    }

    #[inline]
    fn begin_fragment(&mut self, texture: usize) {
        self.texture = texture;
        self.lines.clear();
        self.bilinears = 0;
    }

    fn end_fragment(&mut self) {
        // Address unit: waits for the quad and for room in the fragment FIFO.
        let depth = self.cfg.fragment_fifo_depth as usize;
        let space = if self.frag_window.len() >= depth {
            self.frag_window.pop_front().unwrap_or(0)
        } else {
            0
        };
        let u = &mut self.units[ADDRESS];
        let a_start = Self::schedule(u, self.address_free, self.quad_avail, space);
        u.busy += self.address_ticks;
        self.address_free = a_start + self.address_ticks;
        if self.quad_first_address.is_none() {
            self.quad_first_address = Some(a_start);
            self.quad_window.push_back(a_start);
        }
        // Tag lookups at the end of addressing; misses go out now.
        let lookup = self.address_free;
        let mut data = 0;
        for i in 0..self.lines.len() {
            let line = self.lines[i];
            data = data.max(self.fetch(line, lookup));
        }
        let addressed = self.address_free + self.cfg.address.latency_cycles as u64 * TICKS;
        // Filter unit: per_cycle bilinear samples per cycle.
        let occupancy = (self.bilinears * TICKS).div_ceil(self.cfg.filter.per_cycle as u64);
        let u = &mut self.units[FILTER];
        let ready = addressed.max(data);
        let f_start = Self::schedule(u, self.filter_free, ready, 0);
        if data > addressed && f_start > self.filter_free.max(addressed) {
            u.texel_wait += f_start - self.filter_free.max(addressed);
        }
        u.busy += occupancy;
        self.filter_free = f_start + occupancy;
        self.frag_window.push_back(f_start);
        let filtered = self.filter_free + self.cfg.filter.latency_cycles as u64 * TICKS;
        // Output unit.
        let u = &mut self.units[OUTPUT];
        let o_start = Self::schedule(u, self.output_free, filtered, 0);
        u.busy += self.output_ticks;
        self.output_free = o_start + self.output_ticks;
        self.last_done = self
            .last_done
            .max(self.output_free + self.cfg.output.latency_cycles as u64 * TICKS);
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
