//! A set-associative texture cache level: tags, the cycle each line's data arrives, and LRU or
//! tree pseudo-LRU replacement.
//!
//! Contract: the tags are updated when a miss is detected, the data arrives later (Igehy et
//! al.'s prefetching cache). A hit on a line whose data is still in flight waits for it. Lines
//! that queued fragments still need are not protected from eviction (not modelled).

use serde::Serialize;
use texsim_models::config::{CacheConfig, Replacement};

/// Counters of one cache level.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CacheCounters {
    pub accesses: u64,
    pub hits: u64,
    pub misses: u64,
    pub evictions: u64,
}

texsim_models::merge_fields!(CacheCounters {
    accesses,
    hits,
    misses,
    evictions
});

/// The outcome of a lookup.
pub enum Lookup {
    /// The data is (or will be) there at this tick.
    Hit(u64),
    /// Not present: fill `slot` once the next level answers.
    Miss(usize),
}

const INVALID: u64 = u64::MAX;

/// One cache level.
///
/// The hot path (a hit) does no division and no allocation: with a power-of-two number of sets
/// (every preset) the set is a mask of the line and the tag a shift, both precomputed; other
/// set counts keep `%` and `/`. The accesses are not counted one by one: they are the hits plus
/// the misses ([`Cache::counters`]). A lookup of the line the previous lookup found (common:
/// consecutive bilinear samples of a footprint often read the same line) skips the tag compare,
/// since nothing but a miss changes the tags and a miss records its own line as the last.
#[derive(Clone, Debug)]
pub struct Cache {
    sets: u64,
    /// `sets − 1` and log2(sets) when `sets` is a power of two.
    set_mask: Option<(u64, u32)>,
    ways: usize,
    replacement: Replacement,
    /// Lookup latency in ticks.
    pub latency: u64,
    tags: Vec<u64>,
    ready: Vec<u64>,
    /// LRU: last use stamp per slot. PLRU: unused.
    stamp: Vec<u64>,
    /// PLRU: tree bits per set.
    tree: Vec<u64>,
    clock: u64,
    ideal: bool,
    /// The line of the previous lookup and its (set, way), while it is present.
    last: Option<(u64, usize, usize)>,
    /// Accesses are hits + misses.
    counters: CacheCounters,
}

impl Cache {
    pub fn new(cfg: &CacheConfig, line_bytes: u32, ticks_per_cycle: u64) -> Self {
        let ways = cfg.ways as usize;
        let sets = (cfg.size_bytes / line_bytes / cfg.ways).max(1) as u64;
        let slots = sets as usize * ways;
        Cache {
            sets,
            set_mask: sets
                .is_power_of_two()
                .then(|| (sets - 1, sets.trailing_zeros())),
            ways,
            replacement: cfg.replacement,
            latency: cfg.latency_cycles as u64 * ticks_per_cycle,
            tags: vec![INVALID; slots],
            ready: vec![0; slots],
            stamp: vec![0; slots],
            tree: vec![0; sets as usize],
            clock: 0,
            ideal: cfg.ideal,
            last: None,
            counters: CacheCounters::default(),
        }
    }

    /// The counters so far (accesses = hits + misses).
    pub fn counters(&self) -> CacheCounters {
        CacheCounters {
            accesses: self.counters.hits + self.counters.misses,
            ..self.counters.clone()
        }
    }

    /// The set and tag of `line`.
    #[inline(always)]
    fn set_tag(&self, line: u64) -> (usize, u64) {
        match self.set_mask {
            Some((mask, shift)) => ((line & mask) as usize, line >> shift),
            None => ((line % self.sets) as usize, line / self.sets),
        }
    }

    /// Look `line` up at tick `t`. The hit path is inlined into the fetch; a miss (a few per
    /// cent of the lookups) goes out of line.
    #[inline(always)]
    pub fn lookup(&mut self, line: u64, t: u64) -> Lookup {
        if self.ideal {
            self.counters.hits += 1;
            return Lookup::Hit(t + self.latency);
        }
        if let Some((last, set, w)) = self.last {
            if last == line {
                // The previous lookup made this way the most recent: a touch would leave the
                // replacement order as it is.
                self.counters.hits += 1;
                return Lookup::Hit((t + self.latency).max(self.ready[set * self.ways + w]));
            }
        }
        let (set, tag) = self.set_tag(line);
        let base = set * self.ways;
        let hit = match self.ways {
            2 => self.find::<2>(base, tag),
            4 => self.find::<4>(base, tag),
            8 => self.find::<8>(base, tag),
            16 => self.find::<16>(base, tag),
            _ => {
                // Every way is compared, without an early exit: where a hit lies is data, and a
                // loop that stops there mispredicts about once a lookup. Walking the ways
                // backwards leaves the first match, as the early exit found.
                let ways = &self.tags[base..base + self.ways];
                let mut hit = usize::MAX;
                for (w, &stored) in ways.iter().enumerate().rev() {
                    hit = if stored == tag { w } else { hit };
                }
                hit
            }
        };
        if hit != usize::MAX {
            self.last = Some((line, set, hit));
            return self.hit(set, hit, t);
        }
        self.last = None;
        self.miss(line, set, tag)
    }

    /// The first way of the `N` at `base` holding `tag` (`usize::MAX`: none): all `N` compared
    /// at once into a mask, unrolled, with no branch on where the match lies.
    #[inline(always)]
    fn find<const N: usize>(&self, base: usize, tag: u64) -> usize {
        let Some(ways) = self
            .tags
            .get(base..base + N)
            .and_then(|w| <&[u64; N]>::try_from(w).ok())
        else {
            return usize::MAX;
        };
        let mut mask = 0u32;
        for (w, &stored) in ways.iter().enumerate() {
            mask |= ((stored == tag) as u32) << w;
        }
        if mask == 0 {
            usize::MAX
        } else {
            mask.trailing_zeros() as usize
        }
    }

    #[inline(always)]
    fn hit(&mut self, set: usize, w: usize, t: u64) -> Lookup {
        self.counters.hits += 1;
        self.touch(set, w);
        Lookup::Hit((t + self.latency).max(self.ready[set * self.ways + w]))
    }

    /// Allocate a way for `tag` in `set`: the tags are updated now, the data arrives at `fill`.
    #[cold]
    #[inline(never)]
    fn miss(&mut self, line: u64, set: usize, tag: u64) -> Lookup {
        let base = set * self.ways;
        self.counters.misses += 1;
        let w = self.victim(set);
        if self.tags[base + w] != INVALID {
            self.counters.evictions += 1;
        }
        self.tags[base + w] = tag;
        self.ready[base + w] = u64::MAX; // until `fill`
        self.touch(set, w);
        self.last = Some((line, set, w));
        Lookup::Miss(base + w)
    }

    /// `n` lookups of the line the previous lookup found, at the previous lookup's tick: hits
    /// with the previous lookup's data tick that change nothing else (the way is already the
    /// most recent, so a new LRU stamp or PLRU walk would leave the order as it is), so only
    /// the hits are counted.
    #[inline]
    pub fn repeat_hits(&mut self, n: u32) {
        self.counters.hits += n as u64;
    }

    /// The data of a missed line arrives at `arrival`.
    #[inline]
    pub fn fill(&mut self, slot: usize, arrival: u64) {
        self.ready[slot] = arrival;
    }

    #[inline]
    fn touch(&mut self, set: usize, way: usize) {
        match self.replacement {
            Replacement::Lru => {
                self.clock += 1;
                self.stamp[set * self.ways + way] = self.clock;
            }
            Replacement::PseudoLru => {
                // Walk from the root; each node's bit points away from the way just used.
                let (mut node, mut lo, mut span) = (0usize, 0usize, self.ways);
                while span > 1 {
                    span /= 2;
                    let right = way >= lo + span;
                    if right {
                        self.tree[set] &= !(1 << node);
                        lo += span;
                        node = 2 * node + 2;
                    } else {
                        self.tree[set] |= 1 << node;
                        node = 2 * node + 1;
                    }
                }
            }
        }
    }

    #[inline]
    fn victim(&self, set: usize) -> usize {
        let base = set * self.ways;
        match self.replacement {
            // A way never filled keeps stamp 0 and a filled one has a stamp ≥ 1, so the first
            // least recent way is the first empty one while one is left.
            Replacement::Lru => (0..self.ways)
                .min_by_key(|&w| self.stamp[base + w])
                .unwrap_or(0),
            Replacement::PseudoLru => {
                if let Some(w) = (0..self.ways).find(|&w| self.tags[base + w] == INVALID) {
                    return w;
                }
                let (mut node, mut lo, mut span) = (0usize, 0usize, self.ways);
                while span > 1 {
                    span /= 2;
                    if self.tree[set] >> node & 1 == 1 {
                        lo += span;
                        node = 2 * node + 2;
                    } else {
                        node = 2 * node + 1;
                    }
                }
                lo
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cache(size: u32, ways: u32, r: Replacement) -> Cache {
        Cache::new(
            &CacheConfig {
                size_bytes: size,
                ways,
                replacement: r,
                latency_cycles: 1,
                ideal: false,
                ..CacheConfig::default()
            },
            64,
            1,
        )
    }

    #[test]
    fn lru_evicts_the_least_recently_used() {
        // One set of 2 ways: A, B, A, C evicts B; then B misses, A hits.
        let mut c = cache(128, 2, Replacement::Lru);
        for (line, hit) in [
            (0, false),
            (1, false),
            (0, true),
            (2, false),
            (1, false),
            (0, false),
        ] {
            let got = matches!(c.lookup(line, 0), Lookup::Hit(_));
            assert_eq!(got, hit, "line {line}");
        }
        assert_eq!(c.counters().accesses, 6);
        assert_eq!(c.counters.hits + c.counters.misses, c.counters().accesses);
        assert_eq!(c.counters.evictions, 3);
    }

    #[test]
    fn pseudo_lru_never_evicts_the_most_recent() {
        let mut c = cache(64 * 8, 8, Replacement::PseudoLru);
        let mut x = 7u64;
        let mut last = u64::MAX;
        for _ in 0..2000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let line = (x >> 33) % 20;
            c.lookup(line, 0);
            if last != u64::MAX && last != line {
                // The line used just before this one must still be present.
                let set_has = |c: &Cache, l: u64| c.tags.contains(&l);
                assert!(set_has(&c, last), "evicted the previous line {last}");
            }
            last = line;
        }
        assert_eq!(c.counters.hits + c.counters.misses, c.counters().accesses);
    }

    /// LRU against a reference model (per set, the lines in order of use): the same hits,
    /// misses and evictions, while sets are still filling and after, for several shapes: sets
    /// a power of two (mask and shift) or not (`%` and `/`), ways unrolled (2, 4, 8, 16) or not.
    #[test]
    fn lru_matches_a_recency_list_model() {
        for (sets, ways) in [
            (1usize, 2usize),
            (4, 4),
            (8, 8),
            (2, 16),
            (3, 4),
            (6, 3),
            (5, 1),
            (7, 8),
        ] {
            let mut c = cache((64 * sets * ways) as u32, ways as u32, Replacement::Lru);
            let mut model: Vec<Vec<u64>> = vec![Vec::new(); sets];
            let (mut hits, mut evictions) = (0u64, 0u64);
            let mut x = 11u64;
            for _ in 0..5000 {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let line = (x >> 33) % (3 * (sets * ways) as u64 / 2);
                let got = matches!(c.lookup(line, 0), Lookup::Hit(_));
                let list = &mut model[(line % sets as u64) as usize];
                let want = match list.iter().position(|&l| l == line) {
                    Some(i) => {
                        list.remove(i);
                        true
                    }
                    None => {
                        if list.len() == ways {
                            list.remove(0);
                            evictions += 1;
                        }
                        false
                    }
                };
                list.push(line);
                hits += want as u64;
                assert_eq!(got, want, "{sets}×{ways}: line {line}");
            }
            assert_eq!(
                (c.counters.hits, c.counters.evictions),
                (hits, evictions),
                "{sets}×{ways}"
            );
        }
    }

    #[test]
    fn hit_on_a_line_in_flight_waits_for_its_data() {
        let mut c = cache(128, 2, Replacement::Lru);
        let Lookup::Miss(slot) = c.lookup(5, 10) else {
            panic!("cold cache")
        };
        c.fill(slot, 300);
        match c.lookup(5, 20) {
            Lookup::Hit(t) => assert_eq!(t, 300),
            Lookup::Miss(_) => panic!("the tag was written at the miss"),
        }
        match c.lookup(5, 400) {
            Lookup::Hit(t) => assert_eq!(t, 401),
            Lookup::Miss(_) => panic!(),
        }
    }
}
