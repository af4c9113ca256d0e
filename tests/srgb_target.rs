//! An sRGB render target (`output.encoding = "srgb"`): clean compares at every preset, the
//! codes it writes, and quality measured in sRGB levels (docs/decisions.md).

use serde_json::Value;
use texsim_models::stages::output::SrgbEncoder;

use crate::common::{compare_clean_with, json_file as json, moon_plane_scene as shaded_scene};
use crate::common::{texsim, trace_path, Scratch};

const SRGB: &str = "output.encoding=\"srgb\"";

#[test]
fn an_srgb_target_compares_clean_at_every_preset() {
    let s = Scratch::new();
    let (shaded, _) = shaded_scene(&s);
    let checker = trace_path("checker-plane").display().to_string();
    let mut flips = 0;
    for m in ["d3d11", "vulkan-core", "vulkan-1.4", "texram", "wide"] {
        for (trace, filter) in [
            (&checker, "trilinear"),
            (&checker, "footprint"),
            (&shaded, "footprint"),
        ] {
            let c = compare_clean_with(&s, trace, m, filter, SRGB);
            flips += c["final"]["decision_flip"].as_u64().unwrap();
        }
    }
    // The encoder's steep dark end turns small linear differences into code flips: the compare
    // sees them (and explains them).
    assert!(flips > 0);
}

/// The sRGB image holds the codes of the linear one's colours (brighter in the darks, equal at
/// the ends), its background is the encoded linear background, and its PSNR is measured
/// against the truth encoded the same way.
#[test]
fn an_srgb_target_writes_codes_and_is_measured_in_them() {
    let s = Scratch::new();
    let (trace, truth) = shaded_scene(&s);
    let run = |extra: &[&str], name: &str| -> (image::RgbaImage, Value) {
        let (png, stats) = (
            s.out(&format!("{name}.png")),
            s.out(&format!("{name}.json")),
        );
        let mut args = vec![
            "replay",
            &trace,
            "--no-timing",
            "--truth",
            &truth,
            "-o",
            &png,
            "--stats",
            &stats,
        ];
        args.extend_from_slice(extra);
        let r = texsim(&args);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        (image::open(&png).unwrap().to_rgba8(), json(&stats))
    };
    let (linear, linear_stats) = run(&[], "linear");
    let (encoded, stats) = run(&["--set", SRGB], "srgb");
    let mut covered = 0;
    for (l, e) in linear.pixels().zip(encoded.pixels()) {
        for c in 0..3 {
            // A rounded linear level against the code of its exact value: within the codes
            // the half-level rounding can span (the slope of the encoding, ≤ 12.92 codes per
            // level, clamped at the ends).
            let around = |d: f64| SrgbEncoder::encode_f64((l[c] as f64 + d).clamp(0.0, 255.0));
            assert!(
                e[c].saturating_add(1) >= around(-0.5) && e[c] <= around(0.5).saturating_add(1),
                "linear {l:?} srgb {e:?}"
            );
            assert!(e[c] >= l[c], "encoding never darkens: {l:?} {e:?}");
        }
        assert_eq!(e[3], l[3]);
        covered += 1;
    }
    assert_eq!(covered, 32 * 32);
    // The top-left pixel is background in this scene (the plane is seen from above the
    // horizon): its code is the encoded linear background.
    let (l0, e0) = (linear.get_pixel(0, 0).0, encoded.get_pixel(0, 0).0);
    for c in 0..3 {
        assert_eq!(
            e0[c],
            SrgbEncoder::encode_f64(l0[c] as f64),
            "{l0:?} {e0:?}"
        );
    }
    // PSNR of the codes against the truth's exact sRGB values, over the whole frame.
    let t = texsim::commands::replay::load_truth(std::path::Path::new(&truth), 32, 32).unwrap();
    let mut se = 0.0;
    for (p, t) in encoded.pixels().zip(&t) {
        for c in 0..3 {
            let d = p[c] as f64 - SrgbEncoder::level_f64(t[c]);
            se += d * d;
        }
    }
    let want = 10.0 * (255.0f64 * 255.0 / (se / (3.0 * 1024.0))).log10();
    let got = stats["quality"]["whole"]["psnr_db"].as_f64().unwrap();
    assert!((got - want).abs() < 1e-9, "psnr {got} against {want}");
    assert_ne!(
        got,
        linear_stats["quality"]["whole"]["psnr_db"]
            .as_f64()
            .unwrap()
    );
    // The cost lists the encoder.
    assert!(
        stats["cost"]["gates"].as_f64().unwrap() > linear_stats["cost"]["gates"].as_f64().unwrap()
    );
}
