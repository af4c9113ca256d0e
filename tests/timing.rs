//! The cycle model on real traces: it never changes the image, and its cache behaves as the
//! literature says on a rotated texture.

use texsim::commands::replay::{replay_mode, Mode};
use texsim::replay::{with_filter, TraceJob};
use texsim_models::config::{preset, FilterKind};

#[test]
fn timing_never_changes_results() {
    for scene in ["checker-plane", "puzzle"] {
        let j = crate::common::job(scene);
        for kind in [FilterKind::Trilinear, FilterKind::Footprint] {
            let model = with_filter(preset("d3d11").unwrap(), kind, Some(16)).unwrap();
            let (a, sa) = replay_mode(&j, &model, Mode::Fixed).unwrap();
            let (b, sb) = replay_mode(&j, &model, Mode::Timed).unwrap();
            assert_eq!(a.rgba, b.rgba, "{scene} {kind:?}");
            assert_eq!(sa.counters, sb.counters, "{scene} {kind:?}");
            assert!(sa.timing.is_none());
            let t = sb.timing.expect("timing mode reports cycles");
            // Every resource's work bounds the cycles from below.
            for u in [&t.interp, &t.address, &t.filter, &t.output] {
                assert!(t.total_cycles as f64 >= u.busy_cycles, "{scene} {kind:?}");
            }
            assert!(t.total_cycles as f64 >= t.memory_busy_cycles);
            assert_eq!(t.l1.hits + t.l1.misses, t.l1.accesses);
            assert_eq!(t.memory.bytes, t.l1.misses * t.line_bytes as u64);
            // Accesses merge the texels of one line: never more than the texel reads.
            assert!(t.l1.accesses <= sb.counters.sampler.work.texel_reads);
        }
    }
}

#[test]
fn tiled_and_morton_orders_hit_more_than_scanline_on_a_rotated_texture() {
    let dir = tempfile::tempdir().unwrap();
    let scene = texsim::commands::load_scene("rotated-plane").unwrap();
    let model = preset("d3d11")
        .unwrap()
        .with_overrides(&["timing.l1.size_bytes=2048".into()])
        .unwrap();
    let mut hit = vec![];
    for order in [
        texsim::trace::FragmentOrder::Scanline,
        texsim::trace::FragmentOrder::Tiled,
        texsim::trace::FragmentOrder::Morton,
    ] {
        let path = dir.path().join(format!("{order:?}.trace"));
        texsim::commands::record::record_scene(&scene, &path, Some(order)).unwrap();
        let (_, s) = replay_mode(&TraceJob::open(&path).unwrap(), &model, Mode::Timed).unwrap();
        let t = s.timing.unwrap();
        hit.push(t.l1.hits as f64 / t.l1.accesses as f64);
    }
    eprintln!("L1 hit rates scanline / tiled / morton: {hit:?}");
    assert!(hit[1] > hit[0] + 0.03 && hit[2] > hit[0] + 0.03, "{hit:?}");
}

/// moon-lake with every material's shading removed: the same quads, colour texture only.
fn unshaded(name: &str) -> TraceJob {
    let mut j = crate::common::job(name);
    for m in &mut j.scene.materials {
        m.shading = None;
    }
    j
}

#[test]
fn a_shaded_scene_costs_more_cycles_than_its_unshaded_copy_at_an_ideal_cache() {
    let ideal = |extra: &[&str]| {
        let mut o: Vec<String> = vec!["timing.l1.ideal=true".into()];
        o.extend(extra.iter().map(|s| s.to_string()));
        preset("d3d11").unwrap().with_overrides(&o).unwrap()
    };
    let shaded = crate::common::job("moon-lake");
    let (_, s) = replay_mode(&shaded, &ideal(&[]), Mode::Timed).unwrap();
    let (_, u) = replay_mode(&unshaded("moon-lake"), &ideal(&[]), Mode::Timed).unwrap();
    let (_, off) = replay_mode(
        &shaded,
        &ideal(&["timing.effects.enabled=false"]),
        Mode::Timed,
    )
    .unwrap();
    let (ts, tu, toff) = (s.timing.unwrap(), u.timing.unwrap(), off.timing.unwrap());
    assert_eq!(s.counters.sampler.fragments, u.counters.sampler.fragments);
    eprintln!(
        "moon-lake at an ideal cache: shaded {} cycles, effect units off {}, unshaded {}",
        ts.total_cycles, toff.total_cycles, tu.total_cycles
    );
    assert!(ts.total_cycles > toff.total_cycles && toff.total_cycles >= tu.total_cycles);
    assert!(tu.effects.is_none() && toff.effects.is_none());
    let fx = ts.effects.expect("the effect units worked");
    assert!(fx.normalize.is_some() && fx.cordic.is_some() && fx.environment.is_some());
    // The effect units cannot beat their own work.
    for u in [&fx.normalize, &fx.cordic, &fx.environment] {
        assert!(ts.total_cycles as f64 >= u.as_ref().unwrap().busy_cycles);
    }
    // More CORDIC iterations, one step per pass, iterative: more cycles, by the CORDIC's work.
    let slow = ideal(&[
        "timing.effects.cordic.steps_per_cycle=1",
        "timing.effects.cordic.pipelined=false",
        "timing.effects.cordic.lanes=1",
    ]);
    let mut slower = slow.clone();
    slower.effects.cordic.iterations = 32;
    let (_, a) = replay_mode(&shaded, &slow, Mode::Timed).unwrap();
    let (_, b) = replay_mode(&shaded, &slower, Mode::Timed).unwrap();
    let (ca, cb) = (a.timing.unwrap(), b.timing.unwrap());
    let (wa, wb) = (
        ca.effects.unwrap().cordic.unwrap(),
        cb.effects.unwrap().cordic.unwrap(),
    );
    assert_eq!(wb.busy_cycles * 24.0, wa.busy_cycles * 32.0);
    assert!(cb.total_cycles > ca.total_cycles);
}

#[test]
fn unshaded_scenes_keep_their_cycles_and_the_miss_trace_has_a_line_per_last_level_miss() {
    let j = crate::common::job("checker-plane");
    let d3d11 = preset("d3d11").unwrap();
    let (_, plain) = replay_mode(&j, &d3d11, Mode::Timed).unwrap();
    let (_, kept) =
        texsim::commands::replay::replay_mode_with(&j, &d3d11, Mode::Timed, true).unwrap();
    let t = kept.timing.clone().unwrap();
    assert_eq!(plain.timing.unwrap().total_cycles, t.total_cycles);
    assert!(t.effects.is_none());
    assert_eq!(kept.misses.len() as u64, t.l1.misses);
    use texsim::commands::replay::{miss_trace, MissTraceFormat};
    let text = miss_trace(&kept.misses, MissTraceFormat::Dramsim3);
    assert_eq!(text.lines().count() as u64, t.memory.requests);
    let first = text.lines().next().unwrap();
    let parts: Vec<&str> = first.split(' ').collect();
    assert!(
        parts.len() == 3 && parts[0].starts_with("0x") && parts[1] == "READ",
        "{first}"
    );
    let ram = miss_trace(&kept.misses, MissTraceFormat::Ramulator2);
    assert!(ram.lines().all(|l| l.starts_with("LD 0x")));
    // With a shared L2 and four units: the L2's misses.
    let m = d3d11
        .with_overrides(&[
            "timing.units=4".into(),
            "timing.l2={ size_bytes = 65536, ways = 8, latency_cycles = 20 }".into(),
        ])
        .unwrap();
    let (_, s) = texsim::commands::replay::replay_mode_with(&j, &m, Mode::Timed, true).unwrap();
    let t = s.timing.unwrap();
    assert_eq!(s.misses.len() as u64, t.l2.unwrap().misses);
    assert_eq!(t.per_unit.unwrap().len(), 4);
}

#[test]
fn subsystem_keys_refuse_bad_values_naming_the_key() {
    let d3d11 = preset("d3d11").unwrap();
    for (set, key) in [
        ("timing.units=0", "timing.units"),
        ("timing.units=65", "timing.units"),
        ("timing.distribution.tile_pixels=3", "timing.distribution.tile_pixels"),
        ("timing.l1.banks=3", "timing.l1.banks"),
        ("timing.l1.bandwidth_bytes_per_cycle=8", "timing.l1.bandwidth_bytes_per_cycle"),
        ("timing.effects.cordic.lanes=3", "timing.effects.cordic.lanes"),
        ("timing.effects.normalize.steps_per_cycle=0", "timing.effects.normalize.steps_per_cycle"),
        (
            "timing.dram={ channels = 2, banks = 8, row_bytes = 32, row_hit_cycles = 10, row_miss_cycles = 20, row_conflict_cycles = 30 }",
            "timing.dram.row_bytes",
        ),
    ] {
        match d3d11.with_overrides(&[set.into()]) {
            Err(texsim_models::config::ConfigError::Invalid { key: k, .. }) => {
                assert_eq!(k, key, "{set}")
            }
            other => panic!("{set}: {other:?}"),
        }
    }
    let e = d3d11
        .with_overrides(&[
            "timing.l2={ size_bytes = 65536, ways = 8, latency_cycles = 20, banks = 2 }".into(),
        ])
        .unwrap_err();
    assert!(e.to_string().contains("timing.l2.banks"), "{e}");
}
