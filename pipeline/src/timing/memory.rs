//! The memory behind the texture cache: a channel of given bandwidth, a fixed latency and a
//! bounded number of misses in flight; or, with `timing.dram`, channels of banks with open rows
//! whose latency depends on the row each line lies in. Requests are served in order.

use std::collections::VecDeque;

use serde::Serialize;
use texsim_models::config::{DramConfig, DramMapping, MemoryConfig};

/// Memory counters (ticks are converted to cycles by the reporter).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MemoryCounters {
    pub requests: u64,
    pub bytes: u64,
    #[serde(skip)]
    pub busy_ticks: u64,
    /// Ticks requests waited for a free miss slot.
    #[serde(skip)]
    pub wait_ticks: u64,
}

#[derive(Clone, Debug)]
pub struct Memory {
    line_bytes: u64,
    /// Ticks to move one line over the channel.
    pub transfer: u64,
    pub latency: u64,
    max_outstanding: usize,
    channel_free: u64,
    /// Arrival ticks of the misses in flight, oldest first (non-decreasing).
    in_flight: VecDeque<u64>,
    pub counters: MemoryCounters,
    dram: Option<Dram>,
}

/// Row-buffer outcomes of a DRAM.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DramCounters {
    pub row_hits: u64,
    /// The bank had no open row.
    pub row_misses: u64,
    /// Another row was open.
    pub row_conflicts: u64,
}
texsim_models::merge_fields!(DramCounters {
    row_hits,
    row_misses,
    row_conflicts
});

/// Channels of banks with open rows (open-page policy).
#[derive(Clone, Debug)]
struct Dram {
    cfg: DramConfig,
    line_bytes: u64,
    ticks: u64,
    channel_free: Vec<u64>,
    bank_free: Vec<u64>,
    open_row: Vec<u64>,
    counters: DramCounters,
}

const NO_ROW: u64 = u64::MAX;

impl Dram {
    fn new(cfg: &DramConfig, line_bytes: u32, ticks: u64) -> Self {
        let banks = (cfg.channels * cfg.banks) as usize;
        Dram {
            cfg: *cfg,
            line_bytes: line_bytes as u64,
            ticks,
            channel_free: vec![0; cfg.channels as usize],
            bank_free: vec![0; banks],
            open_row: vec![NO_ROW; banks],
            counters: DramCounters::default(),
        }
    }

    /// (channel, bank within the channel, row) of a line.
    fn decode(&self, line: u64) -> (usize, usize, u64) {
        let (channels, banks) = (self.cfg.channels as u64, self.cfg.banks as u64);
        let row_bytes = self.cfg.row_bytes as u64;
        let (channel, rows) = match self.cfg.mapping {
            DramMapping::RowBankChannelColumn => {
                let rows = line * self.line_bytes / row_bytes;
                (rows % channels, rows / channels)
            }
            DramMapping::RowBankColumnChannel => (
                line % channels,
                (line / channels) * self.line_bytes / row_bytes,
            ),
        };
        (channel as usize, (rows % banks) as usize, rows / banks)
    }

    /// A line requested at `t` (its miss slot granted): when its data has crossed the channel.
    fn request(&mut self, t: u64, line: u64, transfer: u64) -> u64 {
        let (c, b, row) = self.decode(line);
        let bank = c * self.cfg.banks as usize + b;
        let start = t.max(self.bank_free[bank]);
        let open = self.open_row[bank];
        let cycles = if open == row {
            self.counters.row_hits += 1;
            self.cfg.row_hit_cycles
        } else if open == NO_ROW {
            self.counters.row_misses += 1;
            self.cfg.row_miss_cycles
        } else {
            self.counters.row_conflicts += 1;
            self.cfg.row_conflict_cycles
        };
        let data = start + cycles as u64 * self.ticks;
        self.open_row[bank] = row;
        self.bank_free[bank] = data;
        let bus = data.max(self.channel_free[c]);
        self.channel_free[c] = bus + transfer;
        bus + transfer
    }
}

impl Memory {
    pub fn new(cfg: &MemoryConfig, line_bytes: u32, ticks_per_cycle: u64) -> Self {
        let bw = cfg.bandwidth_bytes_per_cycle as u64;
        Memory {
            line_bytes: line_bytes as u64,
            transfer: (line_bytes as u64 * ticks_per_cycle).div_ceil(bw),
            latency: cfg.latency_cycles as u64 * ticks_per_cycle,
            max_outstanding: cfg.max_outstanding as usize,
            channel_free: 0,
            in_flight: VecDeque::with_capacity(cfg.max_outstanding as usize),
            counters: MemoryCounters::default(),
            dram: None,
        }
    }

    /// The memory with a DRAM of open rows in place of the fixed latency.
    pub fn with_dram(mut self, cfg: Option<&DramConfig>, ticks_per_cycle: u64) -> Self {
        self.dram = cfg.map(|d| Dram::new(d, self.line_bytes as u32, ticks_per_cycle));
        self
    }

    /// The DRAM's row counters, when there is one.
    pub fn dram_counters(&self) -> Option<DramCounters> {
        self.dram.as_ref().map(|d| d.counters.clone())
    }

    /// Line `line` requested at tick `t`; returns the tick its data arrives.
    #[inline]
    pub fn request(&mut self, t: u64, line: u64) -> u64 {
        while self.in_flight.front().is_some_and(|&a| a <= t) {
            self.in_flight.pop_front();
        }
        let mut start = t;
        if self.in_flight.len() >= self.max_outstanding {
            let oldest = self.in_flight.pop_front().unwrap_or(t);
            if oldest > start {
                self.counters.wait_ticks += oldest - start;
                start = oldest;
            }
        }
        let arrival = match self.dram.as_mut() {
            Some(d) => d.request(start, line, self.transfer),
            None => {
                start = start.max(self.channel_free);
                self.channel_free = start + self.transfer;
                start + self.transfer + self.latency
            }
        };
        self.in_flight.push_back(arrival);
        self.counters.requests += 1;
        self.counters.bytes += self.line_bytes;
        self.counters.busy_ticks += self.transfer;
        arrival
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_request_arrives_after_transfer_plus_latency() {
        let mut m = Memory::new(
            &MemoryConfig {
                bandwidth_bytes_per_cycle: 16,
                latency_cycles: 100,
                max_outstanding: 4,
            },
            64,
            1,
        );
        assert_eq!(m.request(7, 0), 7 + 4 + 100);
    }

    #[test]
    fn bandwidth_serialises_and_outstanding_limits() {
        let mut m = Memory::new(
            &MemoryConfig {
                bandwidth_bytes_per_cycle: 64,
                latency_cycles: 10,
                max_outstanding: 2,
            },
            64,
            1,
        );
        // Back to back at t = 0: the channel takes one line per cycle.
        assert_eq!(m.request(0, 0), 11);
        assert_eq!(m.request(0, 1), 12);
        // A third must wait for the first to arrive (two in flight at most).
        assert_eq!(m.request(0, 2), 11 + 1 + 10);
        assert_eq!(m.counters.wait_ticks, 11);
        assert_eq!(m.counters.bytes, 3 * 64);
    }

    fn dram(mapping: DramMapping) -> Memory {
        Memory::new(
            &MemoryConfig {
                bandwidth_bytes_per_cycle: 64,
                latency_cycles: 999, // not used with a DRAM
                max_outstanding: 16,
            },
            64,
            1,
        )
        .with_dram(
            Some(&DramConfig {
                channels: 2,
                banks: 4,
                row_bytes: 1024,
                row_hit_cycles: 10,
                row_miss_cycles: 25,
                row_conflict_cycles: 40,
                mapping,
            }),
            1,
        )
    }

    /// Row hit, miss and conflict cost exactly their stated cycles (plus the line's transfer).
    #[test]
    fn row_hits_misses_and_conflicts_follow_the_stated_latencies() {
        let mut m = dram(DramMapping::RowBankChannelColumn);
        // 1024-byte rows of 16 lines; rows alternate the 2 channels, then the 4 banks: line 0 is
        // channel 0 bank 0 row 0; line 1 the same row; line 16 × 2 × 4 = 128 is bank 0 row 1.
        assert_eq!(m.request(0, 0), 25 + 1, "closed bank: a row miss");
        assert_eq!(m.request(100, 1), 100 + 10 + 1, "same row: a hit");
        assert_eq!(m.request(200, 128), 200 + 40 + 1, "another row: a conflict");
        assert_eq!(
            m.request(300, 16),
            300 + 25 + 1,
            "channel 1 is closed: a miss"
        );
        let c = m.dram_counters().unwrap();
        assert_eq!((c.row_hits, c.row_misses, c.row_conflicts), (1, 2, 1));
        let mut m = dram(DramMapping::RowBankColumnChannel);
        // Consecutive lines alternate channels: lines 0 and 1 are both row misses, in parallel.
        assert_eq!((m.request(0, 0), m.request(0, 1)), (26, 26));
        // Line 2 is channel 0's row again: a hit, once the bank has delivered line 0 (at 25).
        assert_eq!(m.request(0, 2), 25 + 10 + 1);
    }
}
