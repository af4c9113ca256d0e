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

/// What a slot holds besides its tag (together: a hit reads and writes both, one bounds check).
#[derive(Clone, Copy, Debug, Default)]
struct Meta {
    /// The tick the slot's data is there.
    ready: u64,
    /// LRU: last use stamp (0: never filled). PLRU: unused.
    stamp: u64,
}
/// No previous line (lines are numbered from 0 up; the last is far below this).
const NONE: u64 = u64::MAX;

/// One cache level.
///
/// The hot path (a hit) does no division and no allocation: with a power-of-two number of sets
/// (every preset) the set is a mask of the line, precomputed; other set counts keep `%`. A slot
/// holds its whole line as the tag (the set is a function of the line, so this tells the lines
/// apart as the line's high part would, and the compare needs no shift). The accesses are not counted one by one: they are the hits plus
/// the misses ([`Cache::counters`]). A lookup of the line the previous lookup found (common:
/// consecutive bilinear samples of a footprint often read the same line) skips the tag compare,
/// since nothing but a miss changes the tags and a miss records its own line as the last.
#[derive(Clone, Debug)]
pub struct Cache {
    sets: u64,
    /// `sets − 1` when `sets` is a power of two.
    set_mask: Option<u64>,
    ways: usize,
    replacement: Replacement,
    /// Lookup latency in ticks.
    pub latency: u64,
    tags: Vec<u64>,
    /// Per slot: the tick its data is there, and (LRU) its last use stamp.
    meta: Vec<Meta>,
    /// PLRU: tree bits per set.
    tree: Vec<u64>,
    /// Per set: the slot touched last (its most recent way).
    mru: Vec<u32>,
    clock: u64,
    ideal: bool,
    /// The line of the previous lookup ([`NONE`]: none, or no longer present) and its slot.
    last_line: u64,
    last_slot: usize,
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
            set_mask: sets.is_power_of_two().then(|| sets - 1),
            ways,
            replacement: cfg.replacement,
            latency: cfg.latency_cycles as u64 * ticks_per_cycle,
            tags: vec![INVALID; slots],
            meta: vec![Meta::default(); slots],
            tree: vec![0; sets as usize],
            mru: (0..sets as usize).map(|s| (s * ways) as u32).collect(),
            clock: 0,
            ideal: cfg.ideal,
            last_line: NONE,
            last_slot: 0,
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

    /// The set of `line`.
    #[inline(always)]
    fn set_of(&self, line: u64) -> usize {
        match self.set_mask {
            Some(mask) => (line & mask) as usize,
            None => (line % self.sets) as usize,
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
        if line == self.last_line {
            // The previous lookup made this way the most recent: a touch would leave the
            // replacement order as it is.
            self.counters.hits += 1;
            return Lookup::Hit((t + self.latency).max(self.meta[self.last_slot].ready));
        }
        let set = self.set_of(line);
        let base = set * self.ways;
        let hit = match self.ways {
            2 => self.find::<2>(base, line),
            4 => self.find::<4>(base, line),
            8 => self.find::<8>(base, line),
            16 => self.find::<16>(base, line),
            _ => {
                // Every way is compared, without an early exit: where a hit lies is data, and a
                // loop that stops there mispredicts about once a lookup. Walking the ways
                // backwards leaves the first match, as the early exit found.
                let ways = &self.tags[base..base + self.ways];
                let mut hit = usize::MAX;
                for (w, &stored) in ways.iter().enumerate().rev() {
                    hit = if stored == line { w } else { hit };
                }
                hit
            }
        };
        if hit != usize::MAX {
            self.last_line = line;
            self.last_slot = base + hit;
            return self.hit(set, hit, t);
        }
        Lookup::Miss(self.miss(line, set))
    }

    /// Look up a fragment's `lines` in order at tick `t`, exactly as [`Cache::lookup`] on each
    /// would; a miss asks `next(line, tick)` (the tick the miss leaves, `t` + latency) for the
    /// tick its data arrives. Returns the latest tick any line's data is there (0: no lines).
    ///
    /// The loop is specialised on the number of ways (the common counts) and the replacement,
    /// for a power-of-two number of sets (every preset), and keeps the clock, the previous line
    /// and the hits in locals: one dispatch per fragment instead of several per lookup. Other
    /// shapes look each line up in turn.
    #[inline]
    pub fn lookup_all(&mut self, lines: &[u64], t: u64, next: impl FnMut(u64, u64) -> u64) -> u64 {
        if self.ideal {
            self.counters.hits += lines.len() as u64;
            return if lines.is_empty() {
                0
            } else {
                t + self.latency
            };
        }
        let lru = self.replacement == Replacement::Lru;
        match (self.set_mask, self.ways, lru) {
            (Some(m), 2, true) => self.lookup_n::<2, true>(lines, t, m, next),
            (Some(m), 4, true) => self.lookup_n::<4, true>(lines, t, m, next),
            (Some(m), 8, true) => self.lookup_n::<8, true>(lines, t, m, next),
            (Some(m), 16, true) => self.lookup_n::<16, true>(lines, t, m, next),
            (Some(m), 2, false) => self.lookup_n::<2, false>(lines, t, m, next),
            (Some(m), 4, false) => self.lookup_n::<4, false>(lines, t, m, next),
            (Some(m), 8, false) => self.lookup_n::<8, false>(lines, t, m, next),
            (Some(m), 16, false) => self.lookup_n::<16, false>(lines, t, m, next),
            _ => {
                let mut next = next;
                let mut data = 0;
                for &line in lines {
                    let ready = match self.lookup(line, t) {
                        Lookup::Hit(ready) => ready,
                        Lookup::Miss(slot) => {
                            let arrival = next(line, t + self.latency);
                            self.fill(slot, arrival);
                            arrival
                        }
                    };
                    data = data.max(ready);
                }
                data
            }
        }
    }

    /// [`Cache::lookup_all`] for `N` ways (`N` = `self.ways`), LRU or not, and `sets − 1`;
    /// not ideal. The hits run in an inner loop on the tag and slot arrays and locals (no call
    /// in it, so its state stays in the registers); a miss leaves it for [`Cache::miss`] and
    /// `next`. The hits are the lookups less the misses.
    ///
    /// Every line's data tick is at least `t` + latency (a hit's is the later of that and its
    /// slot's; a miss's data comes from the next level later still), so the latest starts
    /// there.
    ///
    /// Each set keeps the slot it touched last (`mru`): a lookup whose line is there is a hit
    /// that needs neither the compare of the set's ways nor a touch (that way is already the
    /// most recent: a new LRU stamp or PLRU walk would leave the order as it is), only its data
    /// tick. A repeat of the line just looked up is such a hit (a lookup, hit or miss, leaves
    /// its line its set's most recent). On the ratio scene about two lookups in three take
    /// this path (docs/performance.md).
    #[inline(always)]
    fn lookup_n<const N: usize, const LRU: bool>(
        &mut self,
        lines: &[u64],
        t: u64,
        mask: u64,
        mut next: impl FnMut(u64, u64) -> u64,
    ) -> u64 {
        if lines.is_empty() {
            return 0;
        }
        let hit_at = t + self.latency;
        let misses_before = self.counters.misses;
        let mut data = hit_at;
        let (mut clock, mut last_line, mut last_slot) =
            (self.clock, self.last_line, self.last_slot);
        let mut i = 0;
        loop {
            let tags = &self.tags[..];
            let meta = &mut self.meta[..tags.len()];
            let tree = &mut self.tree[..];
            let mru = &mut self.mru[..];
            let missed = loop {
                let Some(&line) = lines.get(i) else {
                    break None;
                };
                i += 1;
                let set = (line & mask) as usize;
                // The set's most recent way: a hit there leaves the order as it is (an LRU
                // stamp above the set's others stays so, a tree walk sets the bits it set).
                // The previous lookup's line is always its set's most recent, so a repeat of
                // it takes this path too.
                if let Some(&s) = mru.get(set) {
                    let s = s as usize;
                    if tags.get(s) == Some(&line) {
                        if let Some(m) = meta.get(s) {
                            data = data.max(m.ready);
                        }
                        (last_line, last_slot) = (line, s);
                        continue;
                    }
                }
                let base = set * N;
                let w = Self::find_in::<N>(tags, base, line);
                if w == usize::MAX {
                    break Some((line, set));
                }
                let slot = base + w;
                if let Some(s) = mru.get_mut(set) {
                    *s = slot as u32;
                }
                let m = &mut meta[slot];
                if LRU {
                    clock += 1;
                    m.stamp = clock;
                } else if let Some(node) = tree.get_mut(set) {
                    plru_touch(node, N, w);
                }
                data = data.max(m.ready);
                (last_line, last_slot) = (line, slot);
            };
            let Some((line, set)) = missed else {
                break;
            };
            self.clock = clock;
            let arrival = self.miss_from::<N, LRU, _>(line, set, hit_at, &mut next);
            clock = self.clock;
            data = data.max(arrival);
            (last_line, last_slot) = (line, self.last_slot);
        }
        (self.clock, self.last_line, self.last_slot) = (clock, last_line, last_slot);
        self.counters.hits += lines.len() as u64 - (self.counters.misses - misses_before);
        data
    }

    /// The first way of the `N` at `base` holding `line` (`usize::MAX`: none): all `N`
    /// compared at once into a mask, unrolled, with no branch on where the match lies (and the
    /// way taken below `N`, so that the slot needs no bounds check).
    #[inline(always)]
    fn find<const N: usize>(&self, base: usize, line: u64) -> usize {
        Self::find_in::<N>(&self.tags, base, line)
    }

    /// [`Cache::find`] in `tags`.
    #[inline(always)]
    fn find_in<const N: usize>(tags: &[u64], base: usize, line: u64) -> usize {
        let Some(ways) = tags
            .get(base..base + N)
            .and_then(|w| <&[u64; N]>::try_from(w).ok())
        else {
            return usize::MAX;
        };
        let mut mask = 0u32;
        for (w, &stored) in ways.iter().enumerate() {
            mask |= ((stored == line) as u32) << w;
        }
        if mask == 0 {
            usize::MAX
        } else {
            mask.trailing_zeros() as usize & (N - 1)
        }
    }

    #[inline(always)]
    fn hit(&mut self, set: usize, w: usize, t: u64) -> Lookup {
        self.counters.hits += 1;
        self.touch(set, w);
        Lookup::Hit((t + self.latency).max(self.meta[set * self.ways + w].ready))
    }

    /// Allocate a way for `line` in its `set`: the tags are updated now, the data arrives at
    /// `fill`. Returns the slot.
    #[cold]
    #[inline(never)]
    fn miss(&mut self, line: u64, set: usize) -> usize {
        let w = self.victim(set);
        self.allocate(line, set, w)
    }

    /// A miss of [`Cache::lookup_n`], out of its loop in one call: a way allocated
    /// ([`Cache::miss_n`]), the next level asked at `hit_at`, the slot filled; returns the tick
    /// the data arrives (the last line and slot are the missed line's).
    #[inline(never)]
    fn miss_from<const N: usize, const LRU: bool, F: FnMut(u64, u64) -> u64>(
        &mut self,
        line: u64,
        set: usize,
        hit_at: u64,
        next: &mut F,
    ) -> u64 {
        let slot = self.miss_n::<N, LRU>(line, set);
        let arrival = next(line, hit_at);
        debug_assert!(arrival >= hit_at, "data before the miss left");
        self.meta[slot].ready = arrival;
        arrival
    }

    /// [`Cache::miss`] for `N` ways (`N` = `self.ways`), LRU or not: the LRU victim found by
    /// an unrolled search of the set's stamps without a branch on them (the first of the
    /// least recent, as [`Cache::victim`]).
    #[inline(always)]
    fn miss_n<const N: usize, const LRU: bool>(&mut self, line: u64, set: usize) -> usize {
        let base = set * N;
        let stamps = self
            .meta
            .get(base..base + N)
            .and_then(|w| <&[Meta; N]>::try_from(w).ok());
        let (true, Some(stamps)) = (LRU, stamps) else {
            return self.miss(line, set);
        };
        let (mut victim, mut oldest) = (0, stamps[0].stamp);
        for (w, m) in stamps.iter().enumerate().skip(1) {
            let older = m.stamp < oldest;
            victim = if older { w } else { victim };
            oldest = if older { m.stamp } else { oldest };
        }
        self.allocate(line, set, victim)
    }

    /// Way `w` of `set` (the victim) takes `line`: returns its slot.
    #[inline(always)]
    fn allocate(&mut self, line: u64, set: usize, w: usize) -> usize {
        let base = set * self.ways;
        self.counters.misses += 1;
        if self.tags[base + w] != INVALID {
            self.counters.evictions += 1;
        }
        self.tags[base + w] = line;
        self.meta[base + w].ready = u64::MAX; // until `fill`
        self.touch(set, w);
        self.last_line = line;
        self.last_slot = base + w;
        base + w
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
        self.meta[slot].ready = arrival;
    }

    #[inline]
    fn touch(&mut self, set: usize, way: usize) {
        self.mru[set] = (set * self.ways + way) as u32;
        match self.replacement {
            Replacement::Lru => {
                self.clock += 1;
                self.meta[set * self.ways + way].stamp = self.clock;
            }
            Replacement::PseudoLru => plru_touch(&mut self.tree[set], self.ways, way),
        }
    }

    #[inline]
    fn victim(&self, set: usize) -> usize {
        let base = set * self.ways;
        match self.replacement {
            // A way never filled keeps stamp 0 and a filled one has a stamp ≥ 1, so the first
            // least recent way is the first empty one while one is left.
            // The first of the least recent (a strict `<`), in one slice: one bounds check.
            Replacement::Lru => {
                let (mut victim, mut oldest) = (0, u64::MAX);
                for (w, m) in self.meta[base..base + self.ways].iter().enumerate() {
                    if m.stamp < oldest {
                        (victim, oldest) = (w, m.stamp);
                    }
                }
                victim
            }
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

/// Tree pseudo-LRU: `way` of `ways` used, in a set's tree bits. Walk from the root; each
/// node's bit points away from the way just used.
#[inline]
fn plru_touch(tree: &mut u64, ways: usize, way: usize) {
    let (mut node, mut lo, mut span) = (0usize, 0usize, ways);
    while span > 1 {
        span /= 2;
        let right = way >= lo + span;
        if right {
            *tree &= !(1 << node);
            lo += span;
            node = 2 * node + 2;
        } else {
            *tree |= 1 << node;
            node = 2 * node + 1;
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

    /// A fragment's lines looked up at once ([`Cache::lookup_all`], the specialised loops)
    /// against the same lines looked up one by one as the cycle model did before: the same data
    /// tick per fragment, the same counters, and the same cache afterwards (the next fragments
    /// agree too), for LRU and PLRU, every unrolled way count and others, power-of-two set
    /// counts and not, an ideal cache, with runs of a repeated line and lines still in flight.
    #[test]
    fn a_fragments_lookups_at_once_match_lookups_one_by_one() {
        let arrival = |line: u64, t: u64| t + 40 + (line % 7) * 13;
        for r in [Replacement::Lru, Replacement::PseudoLru] {
            for (sets, ways) in [
                (4usize, 2usize),
                (8, 4),
                (2, 8),
                (4, 16),
                (1, 4),
                (3, 4),
                (4, 3),
                (5, 1),
            ] {
                for ideal in [false, true] {
                    let mut cfg = CacheConfig {
                        size_bytes: (64 * sets * ways) as u32,
                        ways: ways as u32,
                        replacement: r,
                        latency_cycles: 2,
                        ideal,
                        ..CacheConfig::default()
                    };
                    cfg.ideal = ideal;
                    let (mut one, mut all) = (Cache::new(&cfg, 64, 1), Cache::new(&cfg, 64, 1));
                    let mut x = 3u64;
                    let mut t = 0;
                    for fragment in 0..3000 {
                        let mut lines = Vec::new();
                        for _ in 0..fragment % 9 {
                            x = x
                                .wrapping_mul(6364136223846793005)
                                .wrapping_add(1442695040888963407);
                            let line = (x >> 33) % (2 * (sets * ways) as u64 + 1);
                            lines.push(line);
                            if x >> 60 == 0 {
                                lines.push(line); // a repeat
                            }
                        }
                        t += 1 + (x >> 40) % 30;
                        let mut want = 0;
                        for &line in &lines {
                            let ready = match one.lookup(line, t) {
                                Lookup::Hit(ready) => ready,
                                Lookup::Miss(slot) => {
                                    let a = arrival(line, t + one.latency);
                                    one.fill(slot, a);
                                    a
                                }
                            };
                            want = want.max(ready);
                        }
                        let got = all.lookup_all(&lines, t, arrival);
                        assert_eq!(
                            got, want,
                            "{r:?} {sets}×{ways} ideal {ideal}: fragment {fragment}"
                        );
                        assert_eq!(all.counters(), one.counters(), "{r:?} {sets}×{ways}");
                    }
                    assert!(ideal || one.counters().misses > 0);
                    assert!(one.counters().hits > 0);
                }
            }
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
