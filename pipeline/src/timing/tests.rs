//! The cycle model, tested like a spec: exact arrival of a miss, the work bound of an ideal
//! unit chain, conservation of cache counters, bandwidth and FIFO-depth behaviour.

use super::*;
use texsim_models::config::{
    CacheConfig, EffectsConfig, LayoutConfig, MemoryConfig, Replacement, TexelOrder, TimingConfig,
    UnitTiming,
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
            ..CacheConfig::default()
        },
        l2: None,
        layout: LayoutConfig {
            block_texels: 4,
            morton: false,
            texel_order: TexelOrder::RowMajor,
        },
        memory: MemoryConfig {
            bandwidth_bytes_per_cycle: 64,
            latency_cycles: 0,
            max_outstanding: 16,
        },
        ..TimingConfig::default()
    }
}

fn texture() -> Vec<Texture> {
    vec![Texture::from_rgba8(64, 64, vec![[0; 4]; 4096]).unwrap()]
}

/// One quad of `frags` fragments, each doing the given bilinear samples on level 0 at texel
/// (x, y) (x, x+1, y, y+1).
fn run(cfg: &TimingConfig, quads: &[Vec<Vec<(u32, u32)>>]) -> TimingReport {
    let mut m = CycleModel::new(cfg, &EffectsConfig::default(), &texture());
    m.primitive();
    let mut fragments = 0;
    for q in quads {
        m.quad(0, 0, 0);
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
        ..CacheConfig::default()
    };
    cfg.l2 = Some(CacheConfig {
        size_bytes: 4096,
        ways: 4,
        replacement: Replacement::Lru,
        latency_cycles: 10,
        ideal: false,
        ..CacheConfig::default()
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
        ..CacheConfig::default()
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
                texel_order: TexelOrder::RowMajor,
            };
            let textures: Vec<Texture> = sizes
                .iter()
                .map(|&(w, h)| Texture::from_rgba8(w, h, vec![[0; 4]; (w * h) as usize]).unwrap())
                .collect();
            let mut m = CycleModel::new(&cfg, &EffectsConfig::default(), &textures);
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
                            assert_eq!(
                                m.fragment_lines(),
                                want,
                                "map {t} level {level} at ({x0}, {y0})"
                            );
                        }
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The texture subsystem: effect units, several units sharing an L2, banks, DRAM pages, misses.

/// A quad at a pixel position: its fragments, each a list of bilinear samples at (x, y).
type PlacedQuad = ((u32, u32), Vec<Vec<(u32, u32)>>);

/// Quads at pixel positions, each of 4 fragments with the given bilinear samples, and the
/// effect operations of a shaded quad when `ops` is given (front with the first fragment, back
/// with every fragment).
fn run_at(
    cfg: &TimingConfig,
    fx: &EffectsConfig,
    quads: &[PlacedQuad],
    ops: Option<(Ops, Ops)>,
) -> TimingReport {
    let mut m = CycleModel::new(cfg, fx, &texture());
    m.primitive();
    let mut fragments = 0;
    for ((x, y), q) in quads {
        m.quad(0, *x, *y);
        for (k, f) in q.iter().enumerate() {
            m.begin_fragment(0);
            m.probe();
            for &(x, y) in f {
                m.bilinear(0, [x, x + 1], [y, y + 1]);
            }
            if let Some((front, back)) = &ops {
                if k == 0 {
                    m.effect_ops(front);
                }
                m.effect_ops(back);
            }
            m.end_fragment();
            fragments += 1;
        }
    }
    m.report(fragments)
}

use super::effects::{fragment_back, quad_front, Ops};

/// `n` quads in one place, each fragment one bilinear sample in one line.
fn quads_here(n: usize) -> Vec<PlacedQuad> {
    (0..n).map(|_| ((0, 0), vec![vec![(1, 1)]; 4])).collect()
}

#[test]
fn the_effect_arithmetic_costs_cycles_at_an_ideal_cache() {
    let mut cfg = base();
    cfg.l1.ideal = true;
    let fx = EffectsConfig::default();
    let quads = quads_here(100);
    let shaded = (quad_front(true, true, false), fragment_back(true));
    let plain = run_at(&cfg, &fx, &quads, None);
    let with = run_at(&cfg, &fx, &quads, Some(shaded));
    assert!(
        with.total_cycles > plain.total_cycles,
        "{} vs {}",
        with.total_cycles,
        plain.total_cycles
    );
    assert!(plain.effects.is_none());
    let e = with.effects.clone().expect("the effect units worked");
    // Per quad: 16 normalisations (n̂, view, e1, n' per pixel), 4 lanes pipelined: 4 cycles,
    // the bottleneck (interp takes one cycle per quad, the filter four).
    let n = e.normalize.unwrap();
    assert_eq!(n.ops, 100 * 16);
    assert_eq!(n.busy_cycles, 100.0 * 4.0);
    assert_eq!(n.iterations, fx.vector.magnitude_bits());
    // Off, the same quads cost what they cost without effects.
    cfg.effects.enabled = false;
    assert_eq!(
        run_at(&cfg, &fx, &quads, Some(shaded)).total_cycles,
        plain.total_cycles
    );
}

#[test]
fn an_iterative_units_cycles_follow_its_iterations() {
    let mut cfg = base();
    cfg.l1.ideal = true;
    // One CORDIC lane, one micro-rotation per cycle, not pipelined: a lane is busy for all of
    // an operation's iterations, and the CORDIC bounds the run (8 angles per quad).
    cfg.effects.cordic.lanes = 1;
    cfg.effects.cordic.steps_per_cycle = 1;
    cfg.effects.cordic.pipelined = false;
    let quads = quads_here(20);
    let ops = (quad_front(false, true, false), fragment_back(false));
    let mut fx = EffectsConfig::default();
    let mut totals = vec![];
    for iterations in [12, 24, 36] {
        fx.cordic.iterations = iterations;
        let r = run_at(&cfg, &fx, &quads, Some(ops));
        let c = r.effects.unwrap().cordic.unwrap();
        assert_eq!(c.ops, 20 * 8);
        assert_eq!(c.busy_cycles, (20 * 8 * iterations) as f64, "{iterations}");
        assert_eq!(c.ops_per_cycle, 1.0 / iterations as f64);
        totals.push(r.total_cycles);
    }
    // Each 12 more iterations cost exactly 20 quads × 8 angles × 12 cycles.
    assert_eq!(totals[1] - totals[0], 20 * 8 * 12, "{totals:?}");
    assert_eq!(totals[2] - totals[1], 20 * 8 * 12, "{totals:?}");
    // Pipelined, with four steps per cycle, the iterations are latency: one quad alone takes
    // ⌈iterations / 4⌉ cycles more of CORDIC, exactly.
    cfg.effects.cordic.pipelined = true;
    cfg.effects.cordic.steps_per_cycle = 4;
    let one = quads_here(1);
    let at = |iterations: u32| {
        let mut fx = EffectsConfig::default();
        fx.cordic.iterations = iterations;
        run_at(&cfg, &fx, &one, Some(ops)).total_cycles
    };
    assert_eq!(at(32) - at(16), (32 - 16) / 4);
    // And wider: two lanes halve an iterative unit's cycles.
    cfg.effects.cordic.pipelined = false;
    cfg.effects.cordic.steps_per_cycle = 1;
    fx.cordic.iterations = 24;
    let one_lane = run_at(&cfg, &fx, &quads, Some(ops))
        .effects
        .unwrap()
        .cordic
        .unwrap();
    cfg.effects.cordic.lanes = 2;
    let two = run_at(&cfg, &fx, &quads, Some(ops))
        .effects
        .unwrap()
        .cordic
        .unwrap();
    assert_eq!(two.busy_cycles * 2.0, one_lane.busy_cycles);
}

/// Quads covering a `w`×`h`-pixel screen (2×2 pixels each), each fragment `samples` bilinear
/// samples in one line of the 64×64 texture.
fn screen(w: u32, h: u32, samples: usize) -> Vec<PlacedQuad> {
    let mut quads = vec![];
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(2) {
            let t = ((x / 2) % 15, (y / 2) % 15);
            quads.push(((x, y), vec![vec![(t.0 * 4 + 1, t.1 * 4 + 1); samples]; 4]));
        }
    }
    quads
}

#[test]
fn n_units_with_an_ideal_l2_give_n_times_the_throughput_on_an_even_scene() {
    let mut cfg = base();
    cfg.l1.size_bytes = 1024;
    cfg.l1.latency_cycles = 2;
    cfg.l2 = Some(CacheConfig {
        size_bytes: 65536,
        ways: 8,
        latency_cycles: 20,
        ideal: true,
        ..CacheConfig::default()
    });
    cfg.fragment_fifo_depth = 64;
    cfg.distribution.tile_pixels = 8;
    let fx = EffectsConfig::default();
    // 64×64 pixels: 8×8 tiles of 8 pixels, spread evenly over 1, 2, 4 or 8 units; the filter
    // (4 samples per fragment, one per cycle) bounds each unit.
    let quads = screen(64, 64, 4);
    let one = run_at(&cfg, &fx, &quads, None);
    assert!(one.per_unit.is_none() && one.imbalance.is_none());
    for n in [2u32, 4, 8] {
        cfg.units = n;
        let r = run_at(&cfg, &fx, &quads, None);
        let speedup = one.total_cycles as f64 / r.total_cycles as f64;
        assert!(
            (speedup - n as f64).abs() < 0.02 * n as f64,
            "{n} units: {} vs {} cycles (×{speedup:.3})",
            r.total_cycles,
            one.total_cycles
        );
        let i = r.imbalance.unwrap();
        assert_eq!(i.fragments_max_over_mean, 1.0, "{n} units");
        let per = r.per_unit.unwrap();
        assert_eq!(per.len(), n as usize);
        // The units' counters sum to the totals.
        let frags: u64 = per.values().map(|u| u.fragments).sum();
        assert_eq!(frags, 32 * 32 * 4);
        assert_eq!(
            per.values().map(|u| u.l1.accesses).sum::<u64>(),
            r.l1.accesses
        );
        assert_eq!(r.filter.items, frags);
    }
}

#[test]
fn an_uneven_scene_measures_its_imbalance() {
    let mut cfg = base();
    cfg.l1.ideal = true;
    cfg.units = 4;
    cfg.distribution.tile_pixels = 16;
    let fx = EffectsConfig::default();
    // 32×32 pixels in 16-pixel tiles: (0,0)→0, (1,0)→1, (0,1)→1, (1,1)→2; unit 3 gets nothing,
    // unit 1 half the screen.
    let r = run_at(&cfg, &fx, &screen(32, 32, 2), None);
    let per = r.per_unit.unwrap();
    let frags: Vec<u64> = per.values().map(|u| u.fragments).collect();
    assert_eq!(frags, vec![256, 512, 256, 0]);
    let i = r.imbalance.unwrap();
    assert_eq!(i.fragments_max_over_mean, 2.0);
    assert!(i.finish_max_over_mean > 1.5, "{i:?}");
    // The busiest unit sets the total: half the screen's filter work plus the fill.
    assert!(r.total_cycles as f64 >= 512.0 * 2.0);
    assert!(
        (r.total_cycles as f64) < 512.0 * 2.0 * 1.05,
        "{}",
        r.total_cycles
    );
}

#[test]
fn the_l2_port_saturates_at_its_stated_bandwidth() {
    let mut cfg = base();
    // L1s of one line: every access misses into an ideal L2 behind a port of 16 bytes per
    // cycle, so a 64-byte line takes 4 cycles of the port.
    cfg.l1.size_bytes = 64;
    cfg.l1.ways = 1;
    cfg.units = 4;
    cfg.distribution.tile_pixels = 2;
    cfg.fragment_fifo_depth = 256;
    let fx = EffectsConfig::default();
    let mut l2 = CacheConfig {
        size_bytes: 65536,
        ways: 8,
        latency_cycles: 10,
        ideal: true,
        bandwidth_bytes_per_cycle: Some(16),
        ..CacheConfig::default()
    };
    cfg.l2 = Some(l2);
    // Each fragment reads a different line than the one before (in each unit).
    let quads: Vec<_> = (0..256u32)
        .map(|q| {
            (
                (q % 16 * 2, q / 16 * 2),
                (0..4).map(|f| vec![(((q * 4 + f) % 16) * 4, 0)]).collect(),
            )
        })
        .collect();
    let r = run_at(&cfg, &fx, &quads, None);
    let misses = r.l1.misses;
    assert_eq!(misses, 1024);
    let port = r.l2_port.clone().unwrap();
    assert_eq!(port.busy_cycles, misses as f64 * 4.0);
    // The port is the bottleneck: the run takes the port's work and little more.
    let t = r.total_cycles as f64;
    assert!(
        t >= port.busy_cycles && t < port.busy_cycles * 1.03,
        "{t} vs {}",
        port.busy_cycles
    );
    // Twice the bandwidth: half the time (another unit bounds it only later).
    l2.bandwidth_bytes_per_cycle = Some(32);
    cfg.l2 = Some(l2);
    let r2 = run_at(&cfg, &fx, &quads, None);
    let half = r2.total_cycles as f64 / t;
    assert!((half - 0.5).abs() < 0.03, "{} vs {t}", r2.total_cycles);
    // Unlimited: the units' own work bounds it (4 units × 1 sample per cycle).
    cfg.l2 = Some(CacheConfig {
        bandwidth_bytes_per_cycle: None,
        ..l2
    });
    let free = run_at(&cfg, &fx, &quads, None);
    assert!(free.l2_port.is_none());
    assert!(
        (free.total_cycles as f64) < 1024.0 / 4.0 * 1.3,
        "{}",
        free.total_cycles
    );
}

#[test]
fn a_bank_conflict_costs_exactly_its_stated_cycles() {
    let mut cfg = base();
    cfg.l1.ideal = true;
    let fx = EffectsConfig::default();
    // One fragment, one bilinear sample of texels (1..=2, 1..=2) inside one 4×4 line.
    let one = vec![((0, 0), vec![vec![(1, 1)]])];
    let unbanked = run_at(&cfg, &fx, &one, None).total_cycles;
    cfg.l1.banks = 4;
    cfg.l1.bank_conflict_cycles = 3;
    // Row-major texels: bank = x mod 4, so (1, 1) and (1, 2) share bank 1, (2, ·) bank 2: one
    // conflict.
    let r = run_at(&cfg, &fx, &one, None);
    assert_eq!(r.l1_banks.clone().unwrap().conflicts, 1);
    assert_eq!(r.total_cycles, unbanked + 3);
    // Morton texels: the four texels of any 2×2 footprint are in four banks.
    cfg.layout.texel_order = TexelOrder::Morton;
    let m = run_at(&cfg, &fx, &one, None);
    assert_eq!(
        (m.l1_banks.unwrap().conflicts, m.total_cycles),
        (0, unbanked)
    );
    // Over every footprint position of a line pair: Morton never conflicts, row-major always.
    let every: Vec<_> = (0..8)
        .flat_map(|y| (0..8).map(move |x| ((0, 0), vec![vec![(x, y)]])))
        .collect();
    let m = run_at(&cfg, &fx, &every, None);
    assert_eq!(m.l1_banks.unwrap().conflicts, 0);
    cfg.layout.texel_order = TexelOrder::RowMajor;
    let r = run_at(&cfg, &fx, &every, None);
    assert_eq!(r.l1_banks.unwrap().conflicts, 64);
}

#[test]
fn dram_row_hits_and_misses_follow_the_stated_latencies_through_the_unit() {
    let mut cfg = base();
    cfg.l1.latency_cycles = 3;
    cfg.memory.bandwidth_bytes_per_cycle = 16; // 4 cycles per line
    cfg.dram = Some(texsim_models::config::DramConfig {
        channels: 1,
        banks: 4,
        row_bytes: 2048,
        row_hit_cycles: 20,
        row_miss_cycles: 50,
        row_conflict_cycles: 80,
        mapping: Default::default(),
    });
    let fx = EffectsConfig::default();
    // One miss to a closed bank: interp [0, 1), address [1, 2), lookup at 2, data at
    // 2 + 3 + 50 + 4 = 59, filter [59, 60), output [60, 61).
    let one = vec![((0, 0), vec![vec![(1, 1)]])];
    let r = run_at(&cfg, &fx, &one, None);
    assert_eq!(r.total_cycles, 61);
    assert_eq!(r.dram.unwrap().row_misses, 1);
    // The next line of the same row, after the first: a row hit, 30 cycles sooner.
    let two = vec![((0, 0), vec![vec![(1, 1)]]), ((0, 0), vec![vec![(5, 1)]])];
    let r2 = run_at(&cfg, &fx, &two, None);
    let d = r2.dram.unwrap();
    assert_eq!((d.row_misses, d.row_hits), (1, 1));
}

#[test]
fn the_miss_record_has_one_entry_per_last_level_miss_in_cycle_order() {
    for l2 in [false, true] {
        let mut cfg = base();
        cfg.l1.size_bytes = 256;
        if l2 {
            cfg.l2 = Some(CacheConfig {
                size_bytes: 1024,
                ways: 4,
                latency_cycles: 5,
                ..CacheConfig::default()
            });
        }
        cfg.units = 2;
        let mut m = CycleModel::new(&cfg, &EffectsConfig::default(), &texture());
        m.record_misses();
        m.primitive();
        for ((x, y), q) in screen(32, 32, 1) {
            m.quad(0, x, y);
            for f in q {
                m.begin_fragment(0);
                for (x, y) in f {
                    m.bilinear(0, [x, x + 1], [y, y + 1]);
                }
                m.end_fragment();
            }
        }
        let misses = m.take_misses();
        let r = m.report(1024);
        let last_level = r.l2.map_or(r.l1.misses, |c| c.misses);
        assert_eq!(misses.len() as u64, last_level, "l2 {l2}");
        assert_eq!(r.memory.requests, last_level);
        assert!(misses.windows(2).all(|w| w[0].cycle <= w[1].cycle));
        assert!(misses.iter().all(|m| m.address % r.line_bytes as u64 == 0));
    }
}

/// One call of the timer interface, for driving a timer from a list.
#[derive(Clone, Copy)]
enum Drive {
    Quad(u32, u32),
    Begin(usize),
    Texture(usize),
    Probe,
    Bilinear(u32, u32, u32),
    Ops(Ops),
    End,
}

use crate::run::TimingResult;

fn drive(t: &mut impl Timer, calls: &[Drive]) {
    for c in calls {
        match *c {
            Drive::Quad(x, y) => t.quad(0, x, y),
            Drive::Begin(tex) => t.begin_fragment(tex),
            Drive::Texture(tex) => t.texture(tex),
            Drive::Probe => t.probe(),
            Drive::Bilinear(level, x, y) => t.bilinear(level, [x, x + 1], [y, y + 1]),
            Drive::Ops(ops) => t.effect_ops(&ops),
            Drive::End => t.end_fragment(),
        }
    }
}

/// Timed replay on several threads: forked timers map texels to lines in their tasks and log
/// line addresses; replaying their logs in order gives the cycle model exactly the state of
/// direct calls. Split anywhere, even inside a fragment (a task whose first reads come before
/// it names a map), the report, the misses and the work counts are those of one timer.
#[test]
fn forked_timers_that_map_lines_in_their_tasks_replay_to_the_same_report() {
    let mut cfg = base();
    cfg.units = 2;
    cfg.l1.size_bytes = 1024; // misses and evictions
    cfg.l1.banks = 4;
    cfg.l1.bank_conflict_cycles = 1;
    cfg.memory.latency_cycles = 20;
    let fx = EffectsConfig::default();
    // Fragments reading the texture and, between, a second map (an effect map of 32×32).
    let mut calls = vec![];
    let mut x = 5u32;
    let mut fragments = 0;
    for q in 0..40u32 {
        calls.push(Drive::Quad((q % 8) * 2, (q / 8) * 2));
        for k in 0..4 {
            calls.push(Drive::Begin(0));
            calls.push(Drive::Probe);
            for s in 0..(1 + (q + k) % 5) {
                x = x.wrapping_mul(1103515245).wrapping_add(12345);
                let (tx, ty) = ((x >> 8) % 63, (x >> 20) % 63);
                if s == 2 {
                    calls.push(Drive::Texture(1));
                    calls.push(Drive::Bilinear(1, tx % 15, ty % 15));
                    calls.push(Drive::Texture(0));
                } else {
                    calls.push(Drive::Bilinear(0, tx, ty));
                }
            }
            if k == 0 && q % 3 == 0 {
                calls.push(Drive::Ops(quad_front(true, true, false)));
            }
            calls.push(Drive::Ops(fragment_back(q % 2 == 0)));
            calls.push(Drive::End);
            fragments += 1;
        }
    }
    let model = || {
        let mut m = CycleModel::new(&cfg, &fx, &texture());
        m.record_misses();
        let mut d = deferred::Deferred::new(m);
        d.add_map(&[(32, 32), (16, 16)], 4);
        d.primitive();
        d
    };
    let mut direct = model();
    drive(&mut direct, &calls);
    let want = (direct.work(), direct.timing(fragments), direct.misses());
    assert!(want.1.as_ref().unwrap().l1.misses > 0);
    assert!(
        want.1
            .as_ref()
            .unwrap()
            .l1_banks
            .as_ref()
            .unwrap()
            .conflicts
            > 0
    );
    for chunk in [1, 2, 3, 7, 50, 1000] {
        let mut main = model();
        for part in calls.chunks(chunk) {
            let mut f = main.fork().expect("a deferred timer forks");
            drive(&mut f, part);
            main.merge(f);
        }
        let got = (main.work(), main.timing(fragments), main.misses());
        assert_eq!(got.0, want.0, "work, tasks of {chunk} calls");
        assert_eq!(got.1, want.1, "report, tasks of {chunk} calls");
        assert_eq!(got.2, want.2, "misses, tasks of {chunk} calls");
    }
}

/// A fragment's consecutive samples in one line are one lookup and repeats counted as hits
/// (the mapping leaves them out, [`AddressMap::bilinear`]): the L1 still counts every access.
/// A line read again after another is looked up again. Direct calls and forked timers (whose
/// tasks map the lines) agree, split anywhere.
#[test]
fn a_fragments_repeated_lines_are_counted_as_accesses_and_hits() {
    let cfg = base();
    // 64-byte lines of 4×4 RGBA8 texels: samples at (0, 0), (1, 1), (2, 2) all read line 0;
    // (4, 0) reads the next line.
    let r = run(&cfg, &[vec![vec![(0, 0), (1, 1), (2, 2)]]]);
    assert_eq!((r.l1.accesses, r.l1.hits, r.l1.misses), (3, 2, 1));
    let r = run(&cfg, &[vec![vec![(0, 0), (4, 0), (0, 0)]]]);
    assert_eq!((r.l1.accesses, r.l1.hits, r.l1.misses), (3, 1, 2));
    // The mapped list holds each run once.
    let mut m = CycleModel::new(&cfg, &EffectsConfig::default(), &texture());
    m.begin_fragment(0);
    for (x, y) in [(0, 0), (1, 1), (4, 0), (5, 1), (6, 2), (0, 0)] {
        m.bilinear(0, [x, x + 1], [y, y + 1]);
    }
    assert_eq!(
        (m.fragment_lines().len(), m.repeats),
        (3, 3),
        "{:?}",
        m.fragment_lines()
    );
    // Through forked timers: fragments of runs, cut into tasks of every size.
    let mut calls = vec![Drive::Quad(0, 0)];
    let mut fragments = 0;
    for f in 0..24u32 {
        calls.push(Drive::Begin(0));
        for s in 0..(2 + f % 5) {
            let (x, y) = (4 * (f % 3) + s % 2, (f / 3) % 8 * 4 + s / 3 % 2);
            calls.push(Drive::Bilinear(0, x, y));
        }
        calls.push(Drive::End);
        fragments += 1;
    }
    let model = || {
        let mut d =
            deferred::Deferred::new(CycleModel::new(&cfg, &EffectsConfig::default(), &texture()));
        d.primitive();
        d
    };
    let mut direct = model();
    drive(&mut direct, &calls);
    let want = direct.timing(fragments);
    let l1 = &want.as_ref().unwrap().l1;
    assert!(l1.hits > l1.misses && l1.accesses == l1.hits + l1.misses);
    for chunk in [1, 2, 3, 5, 1000] {
        let mut main = model();
        for part in calls.chunks(chunk) {
            let mut f = main.fork().expect("a deferred timer forks");
            drive(&mut f, part);
            main.merge(f);
        }
        assert_eq!(main.timing(fragments), want, "tasks of {chunk} calls");
    }
}

/// The fast mapping (row-major blocks, no banks: [`CycleModel::fast_map`], into the inline
/// buffer) gives the general mapping's lines, repeats and counts, sample by sample, on every
/// level of maps of odd sizes, with wrapping neighbours, texture switches inside a fragment
/// and fragments long enough to spill the inline buffer.
#[test]
fn the_fast_mapping_gives_the_general_mappings_lines() {
    let sizes = [(64u32, 64u32), (37, 5), (1, 1), (3, 200)];
    let textures: Vec<Texture> = sizes
        .iter()
        .map(|&(w, h)| Texture::from_rgba8(w, h, vec![[0; 4]; (w * h) as usize]).unwrap())
        .collect();
    for block_texels in [1, 2, 4, 8] {
        let mut cfg = base();
        cfg.layout.block_texels = block_texels;
        let mut m = CycleModel::new(&cfg, &EffectsConfig::default(), &textures);
        assert!(m.cur_count > 0, "the fast mapping applies");
        let map = m.map.clone();
        let mut seed = 7u32;
        for fragment in 0..200u32 {
            let t0 = (fragment % 4) as usize;
            m.begin_fragment(t0);
            let mut t = t0;
            let mut want = Vec::new();
            let (mut repeats, mut bilinears) = (0u32, 0u64);
            // Up to 4 · 120 lines: past the inline buffer's capacity.
            for s in 0..(1 + fragment % 120) {
                if s % 17 == 16 {
                    t = (t + 1) % textures.len();
                    m.texture(t);
                }
                seed = seed.wrapping_mul(1103515245).wrapping_add(12345);
                let levels = &textures[t].levels;
                let level = (seed >> 4) as usize % levels.len();
                let (w, h) = (levels[level].width, levels[level].height);
                // Runs of samples on one spot (repeats) and jumps.
                let (x0, y0) = if s % 3 == 0 {
                    ((seed >> 8) % w, (seed >> 20) % h)
                } else {
                    ((s / 3) % w, (s / 5) % h)
                };
                let (x, y) = ([x0, (x0 + 1) % w], [y0, (y0 + 1) % h]);
                let (_, repeat) = map.bilinear(t, level as u32, x, y, &mut want, 0);
                repeats += repeat as u32;
                bilinears += 1;
                m.bilinear(level as u32, x, y);
            }
            assert_eq!(
                m.fragment_lines(),
                want,
                "block {block_texels}, fragment {fragment}"
            );
            assert_eq!((m.repeats, m.bilinears), (repeats, bilinears));
        }
    }
}

/// With one unit a fragment is served as it ends, reading its lines where they were mapped
/// ([`CycleModel::serve_now`]); two units whose second never gets a quad (tiles wider than
/// the screen) take every fragment through the queue instead. The two give the same counters
/// and cycles for the one busy unit, with misses, evictions, effect units and FIFO stalls.
#[test]
fn one_unit_serves_as_the_queue_did() {
    let mut cfg = base();
    cfg.l1.size_bytes = 1024;
    cfg.memory.latency_cycles = 30;
    cfg.fragment_fifo_depth = 3;
    cfg.quad_fifo_depth = 2;
    cfg.distribution.tile_pixels = 1 << 20;
    cfg.effects.enabled = true;
    let fx = EffectsConfig::default();
    let mut calls = vec![];
    let mut seed = 3u32;
    let mut fragments = 0;
    for q in 0..60u32 {
        calls.push(Drive::Quad((q % 8) * 2, (q / 8) * 2));
        for k in 0..4 {
            calls.push(Drive::Begin(0));
            calls.push(Drive::Probe);
            for _ in 0..(1 + (q + k) % 9) {
                seed = seed.wrapping_mul(1103515245).wrapping_add(12345);
                calls.push(Drive::Bilinear(0, (seed >> 8) % 63, (seed >> 20) % 63));
            }
            if k == 0 && q % 3 == 0 {
                calls.push(Drive::Ops(quad_front(true, true, false)));
            }
            calls.push(Drive::Ops(fragment_back(q % 2 == 0)));
            calls.push(Drive::End);
            fragments += 1;
        }
    }
    let report = |units: u32| {
        let mut cfg = cfg.clone();
        cfg.units = units;
        let mut m = CycleModel::new(&cfg, &fx, &texture());
        m.primitive();
        drive(&mut m, &calls);
        m.report(fragments)
    };
    let (one, two) = (report(1), report(2));
    let busy = &two.per_unit.as_ref().unwrap()["unit_00"];
    assert_eq!(busy.fragments, fragments);
    assert!(one.l1.misses > 0 && one.l1.evictions > 0 && one.l1.hits > 0);
    assert!(
        one.address.stalled_output_full_cycles > 0.0,
        "the fragment FIFO fills"
    );
    assert!(one.effects.is_some());
    assert_eq!(one.l1, busy.l1);
    assert_eq!(one.total_cycles, two.total_cycles);
    assert_eq!(
        (
            &one.interp,
            &one.address,
            &one.filter,
            &one.output,
            &one.memory
        ),
        (
            &two.interp,
            &two.address,
            &two.filter,
            &two.output,
            &two.memory
        )
    );
    assert_eq!(one.effects, two.effects);
}
