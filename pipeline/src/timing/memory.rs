//! The memory behind the texture cache: a channel of given bandwidth, a fixed latency and a
//! bounded number of misses in flight. Requests are served in order.

use std::collections::VecDeque;

use serde::Serialize;
use texsim_models::config::MemoryConfig;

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
        }
    }

    /// A line requested at tick `t`; returns the tick its data arrives.
    #[inline]
    pub fn request(&mut self, t: u64) -> u64 {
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
        start = start.max(self.channel_free);
        self.channel_free = start + self.transfer;
        let arrival = start + self.transfer + self.latency;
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
        assert_eq!(m.request(7), 7 + 4 + 100);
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
        assert_eq!(m.request(0), 11);
        assert_eq!(m.request(0), 12);
        // A third must wait for the first to arrive (two in flight at most).
        assert_eq!(m.request(0), 11 + 1 + 10);
        assert_eq!(m.counters.wait_ticks, 11);
        assert_eq!(m.counters.bytes, 3 * 64);
    }
}
