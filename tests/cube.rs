//! Cube-map environments (issue 20, item 2): a cube scene recorded at a small size, replayed and
//! compared at every preset with nothing unexplained, and the cube and lat-long versions of the
//! same sky agreeing within a measured PSNR.

use texsim::commands::compare::compare;
use texsim::commands::replay::replay;
use texsim::quality::image_diff;
use texsim::replay::{with_filter, TraceJob};
use texsim_models::config::{preset, FilterKind, PRESETS};

/// moon-lake at 64×48 with its sky in `layout`.
fn lake(layout: &str) -> String {
    let src = std::fs::read_to_string(crate::common::repo().join("traces/scenes/moon-lake.toml"))
        .unwrap();
    src.replace("width = 256", "width = 64")
        .replace("height = 192", "height = 48")
        .replace(
            "[environment]\n",
            &format!("[environment]\nlayout = \"{layout}\"\n"),
        )
}

fn record(s: &crate::common::Scratch, layout: &str) -> TraceJob {
    let scene = s.write(&format!("{layout}.toml"), lake(layout));
    let trace = s.out(&format!("{layout}.trace"));
    let r = crate::common::texsim(&["record", scene.to_str().unwrap(), "-o", &trace]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    TraceJob::open(std::path::Path::new(&trace)).unwrap()
}

#[test]
fn a_cube_sky_is_explained_at_every_preset_and_agrees_with_its_lat_long_map() {
    let s = crate::common::Scratch::new();
    let cube = record(&s, "cube");
    let lat = record(&s, "lat-long");
    assert_eq!(
        cube.header
            .environment
            .as_ref()
            .map(|e| e.layout.is_lat_long()),
        Some(false)
    );
    // The layout is in the cube trace's header alone: a lat-long header has no `layout` key
    // (its bytes are those of traces written before cube maps).
    let has_layout = |j: &TraceJob| {
        let bytes = std::fs::read(&j.path).unwrap();
        bytes.windows(8).any(|w| w == b"\"layout\"")
    };
    assert!(has_layout(&cube) && !has_layout(&lat));
    for (name, _) in PRESETS {
        for kind in [FilterKind::Trilinear, FilterKind::Footprint] {
            let m = with_filter(preset(name).unwrap(), kind, Some(16)).unwrap();
            let r = compare(&cube, &m).unwrap().report;
            assert!(
                r.all_explained(),
                "{name} {kind:?}: {:?}",
                r.unexplained_examples
            );
            let env = r.signal("env.color").unwrap();
            assert!(env.values > 0 && env.local.within_bound > 0, "{name}");
        }
    }
    // The two layouts of one sky: the same image within a margin (measured 2026-12-17 at
    // d3d11/footprint), and not the same bytes (the lookup differs).
    let m = with_filter(preset("d3d11").unwrap(), FilterKind::Footprint, Some(16)).unwrap();
    let (a, _) = replay(&cube, &m, false).unwrap();
    let (b, _) = replay(&lat, &m, false).unwrap();
    let d = image_diff("lat-long", &a.rgba, &b.rgba, None);
    eprintln!("cube vs lat-long: {:.2} dB", d.psnr_db);
    assert!(d.psnr_db >= PSNR_FLOOR_DB, "{} dB", d.psnr_db);
    assert_ne!(a.rgba, b.rgba);
}

/// The measured agreement (28.83 dB at d3d11/footprint, 64×48, 2026-12-17) less a margin of
/// about 1.8 dB.
const PSNR_FLOOR_DB: f64 = 27.0;
