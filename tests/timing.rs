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
