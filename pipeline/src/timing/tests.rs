//! The cycle model, tested like a spec: exact arrival of a miss, the work bound of an ideal
//! unit chain, conservation of cache counters, bandwidth and FIFO-depth behaviour.

use super::*;
use texsim_models::config::{
    CacheConfig, LayoutConfig, MemoryConfig, Replacement, TimingConfig, UnitTiming,
};

/// A chain where every unit takes one item per cycle and nothing has latency, and one 64×64
/// texture (4×4-texel lines: 16×16 lines on level 0).
fn base() -> TimingConfig {
    let unit = UnitTiming {
        per_cycle: 1,
        latency_cycles: 0,
    };
    TimingConfig {
        setup_cycles: 0,
        interp: unit,
        address: unit,
        filter: unit,
        output: unit,
        quad_fifo_depth: 4,
        fragment_fifo_depth: 16,
        l1: CacheConfig {
            size_bytes: 4096,
            ways: 4,
            replacement: Replacement::Lru,
            latency_cycles: 0,
            ideal: false,
        },
        l2: None,
        layout: LayoutConfig {
            block_texels: 4,
            morton: false,
        },
        memory: MemoryConfig {
            bandwidth_bytes_per_cycle: 64,
            latency_cycles: 0,
            max_outstanding: 16,
        },
    }
}

fn texture() -> Vec<Texture> {
    vec![Texture::from_rgba8(64, 64, vec![[0; 4]; 4096]).unwrap()]
}

/// One quad of `frags` fragments, each doing the given bilinear samples on level 0 at texel
/// (x, y) (x, x+1, y, y+1).
fn run(cfg: &TimingConfig, quads: &[Vec<Vec<(u32, u32)>>]) -> TimingReport {
    let mut m = CycleModel::new(cfg, &texture());
    m.primitive();
    let mut fragments = 0;
    for q in quads {
        m.quad(0);
        for f in q {
            m.begin_fragment(0);
            m.probe();
            for &(x, y) in f {
                m.bilinear(0, [x, x + 1], [y, y + 1]);
            }
            m.end_fragment();
            fragments += 1;
        }
    }
    m.report(fragments)
}

#[test]
fn a_single_miss_returns_after_exactly_l1_latency_plus_memory_latency_plus_transfer() {
    let mut cfg = base();
    cfg.l1.latency_cycles = 3;
    cfg.memory.latency_cycles = 100;
    cfg.memory.bandwidth_bytes_per_cycle = 16; // 64-byte line: 4 cycles of transfer
                                               // One fragment, one bilinear inside one line. Timeline in cycles:
                                               // interp [0, 1), address [1, 2), lookup at 2, data at 2 + 3 + 4 + 100 = 109,
                                               // filter [109, 110), output [110, 111).
    let r = run(&cfg, &[vec![vec![(1, 1)]]]);
    assert_eq!(r.total_cycles, 111);
    assert_eq!((r.l1.accesses, r.l1.misses, r.memory.requests), (1, 1, 1));
    // Not a cycle earlier: one cycle less of memory latency is one cycle less in total.
    cfg.memory.latency_cycles = 99;
    assert_eq!(run(&cfg, &[vec![vec![(1, 1)]]]).total_cycles, 110);
    // And the filter waited for the data the whole time in between.
    assert_eq!(r.filter.waiting_for_texels_cycles, 109.0 - 2.0);
}

#[test]
fn a_second_level_adds_its_latency_on_a_miss_and_serves_hits_without_memory() {
    let mut cfg = base();
    cfg.l1 = CacheConfig {
        size_bytes: 64,
        ways: 1,
        replacement: Replacement::Lru,
        latency_cycles: 2,
        ideal: false,
    };
    cfg.l2 = Some(CacheConfig {
        size_bytes: 4096,
        ways: 4,
        replacement: Replacement::Lru,
        latency_cycles: 10,
        ideal: false,
    });
    cfg.memory.latency_cycles = 50;
    // Line A, then line B (evicts A from the 1-line L1), then A again: an L2 hit.
    let r = run(&cfg, &[vec![vec![(0, 0)], vec![(8, 0)], vec![(0, 0)]]]);
    let l2 = r.l2.clone().unwrap();
    assert_eq!(
        (r.l1.misses, l2.accesses, l2.hits, r.memory.requests),
        (3, 3, 1, 2)
    );
    // First fragment alone: lookup at 2, data at 2 + 2 + 10 + 1 + 50 = 65.
    let one = run(&cfg, &[vec![vec![(0, 0)]]]);
    assert_eq!(one.total_cycles, 65 + 2);
}

/// The flow-shop bound of an in-order chain with no latency: the first item's time through the
/// units before the bottleneck, the bottleneck's total work, the last item's time after it.
#[test]
fn an_ideal_cache_with_zero_latency_gives_exactly_the_work_bound() {
    let mut cfg = base();
    cfg.l1.ideal = true;
    cfg.filter.per_cycle = 1;
    cfg.address.per_cycle = 4;
    cfg.output.per_cycle = 4;
    cfg.interp.per_cycle = 1;
    // 50 quads of 4 fragments with 3 bilinear samples each: the filter is the bottleneck
    // (3 cycles per fragment; interp 1 cycle per quad = ¼ per fragment).
    let quads: Vec<Vec<Vec<(u32, u32)>>> = (0..50)
        .map(|q| (0..4).map(|f| vec![((q * 4 + f) % 60, 0); 3]).collect())
        .collect();
    let r = run(&cfg, &quads);
    let frags: f64 = 200.0;
    let fill: f64 = 1.0 + 0.25; // the first fragment's interp (1 cycle) and address (¼ cycle)
    let drain = 0.25; // the last fragment's output
    let bound = fill + 3.0 * frags + drain;
    assert_eq!(r.total_cycles as f64, bound.ceil());
    assert_eq!(r.filter.busy_cycles, 3.0 * frags);
    assert_eq!(
        r.filter.stalled_input_empty_cycles, fill,
        "the bottleneck starves only during the fill"
    );
    // Every resource's work bounds the total from below.
    for u in [&r.interp, &r.address, &r.filter, &r.output] {
        assert!(r.total_cycles as f64 >= u.busy_cycles);
    }
}

#[test]
fn cache_counters_are_conserved_and_bytes_follow_misses() {
    let mut cfg = base();
    cfg.l2 = Some(CacheConfig {
        size_bytes: 8192,
        ways: 8,
        replacement: Replacement::PseudoLru,
        latency_cycles: 5,
        ideal: false,
    });
    let mut x = 1u32;
    let quads: Vec<_> = (0..200)
        .map(|_| {
            (0..4)
                .map(|_| {
                    x = x.wrapping_mul(1103515245).wrapping_add(12345);
                    vec![((x >> 8) % 63, (x >> 20) % 63)]
                })
                .collect()
        })
        .collect();
    let r = run(&cfg, &quads);
    let l2 = r.l2.unwrap();
    assert_eq!(r.l1.hits + r.l1.misses, r.l1.accesses);
    assert_eq!(l2.hits + l2.misses, l2.accesses);
    assert_eq!(l2.accesses, r.l1.misses, "every L1 miss asks L2");
    assert_eq!(r.memory.requests, l2.misses);
    assert_eq!(r.memory.bytes, l2.misses * r.line_bytes as u64);
    assert!(r.l1.misses > 0 && r.l1.hits > 0);
}

/// Each fragment touches a new line: memory-bound.
fn streaming(n: u32) -> Vec<Vec<Vec<(u32, u32)>>> {
    (0..n)
        .map(|q| {
            (0..4)
                .map(|f| vec![(((q * 4 + f) % 16) * 4, ((q * 4 + f) / 16 % 16) * 4)])
                .collect()
        })
        .collect()
}

#[test]
fn doubling_bandwidth_speeds_up_a_bandwidth_bound_run_until_another_unit_bounds_it() {
    let mut cfg = base();
    cfg.l1.size_bytes = 256; // 4 lines: every access misses
    cfg.l1.ways = 4;
    cfg.memory.latency_cycles = 20;
    cfg.memory.max_outstanding = 1024;
    cfg.fragment_fifo_depth = 1024;
    let mut last = u64::MAX;
    let mut cycles = vec![];
    for bw in [4, 8, 16, 32, 64, 128, 256] {
        cfg.memory.bandwidth_bytes_per_cycle = bw;
        let r = run(&cfg, &streaming(64));
        cycles.push((bw, r.total_cycles));
        assert!(r.total_cycles <= last, "{cycles:?}");
        last = r.total_cycles;
    }
    // 256 fragments × 64 bytes: at 4 B/cycle the channel needs 4096 cycles, at 8 half of it.
    assert!(
        cycles[0].1 >= 4096 && cycles[1].1 <= cycles[0].1 / 2 + 40,
        "{cycles:?}"
    );
    // From 64 B/cycle on, a line per cycle is faster than the address unit needs: no gain.
    assert_eq!(cycles[5].1, cycles[6].1, "{cycles:?}");
}

#[test]
fn a_deeper_fragment_fifo_hides_memory_latency() {
    let mut cfg = base();
    cfg.l1.size_bytes = 256;
    cfg.memory.latency_cycles = 300;
    cfg.memory.bandwidth_bytes_per_cycle = 64;
    cfg.memory.max_outstanding = 4096;
    let mut results = vec![];
    for depth in [1, 4, 16, 64, 256, 512, 1024] {
        cfg.fragment_fifo_depth = depth;
        results.push((depth, run(&cfg, &streaming(256)).total_cycles));
    }
    // Shallow FIFO: every miss exposes the full latency. Once the FIFO covers the latency
    // (about 300 fragments in flight at one per cycle), the run is bound by the units.
    assert!(results[0].1 > 1024 * 300 / 2, "{results:?}");
    assert!(results.windows(2).all(|w| w[1].1 <= w[0].1), "{results:?}");
    let deep = results.last().unwrap().1;
    assert!(deep < 1024 + 300 + 20, "latency hidden: {results:?}");
    assert_eq!(
        results[5].1, results[6].1,
        "beyond the latency, depth buys nothing: {results:?}"
    );
}

/// A bilinear sample's lines are its texels' distinct lines in texel order, for every layout,
/// block shape, level size and wrap-around pair (x1 < x0), as a search over the four would find.
#[test]
fn a_bilinear_sample_reads_each_distinct_line_once_in_texel_order() {
    let sizes = [(64u32, 64u32), (37, 5), (1, 1), (3, 200)];
    for morton in [false, true] {
        for block_texels in [1, 2, 4, 8] {
            let mut cfg = base();
            cfg.layout = LayoutConfig {
                block_texels,
                morton,
            };
            let textures: Vec<Texture> = sizes
                .iter()
                .map(|&(w, h)| Texture::from_rgba8(w, h, vec![[0; 4]; (w * h) as usize]).unwrap())
                .collect();
            let mut m = CycleModel::new(&cfg, &textures);
            for (t, tex) in textures.iter().enumerate() {
                for (level, l) in tex.levels.iter().enumerate() {
                    let level = level as u32;
                    let (w, h) = (l.width, l.height);
                    for x0 in 0..w.min(12) {
                        for y0 in 0..h.min(12) {
                            // The right and lower neighbours, wrapping at the edge.
                            let (x, y) = ([x0, (x0 + 1) % w], [y0, (y0 + 1) % h]);
                            m.begin_fragment(t);
                            m.bilinear(level, x, y);
                            let mut want = Vec::new();
                            for &yy in &y {
                                for &xx in &x {
                                    let line = m.line_of(level, xx, yy);
                                    if !want.contains(&line) {
                                        want.push(line);
                                    }
                                }
                            }
                            assert_eq!(m.lines, want, "map {t} level {level} at ({x0}, {y0})");
                        }
                    }
                }
            }
        }
    }
}
