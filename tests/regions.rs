//! Where quality is measured (`--mask`, `--band`, `--peak`), the probe cap refused where no
//! filter uses it, and EWA's work counted and its cost marked unpriced (`docs/reports.md`).

use serde_json::Value;

use crate::common::{moon_plane_scene as shaded_scene, texsim, trace_path, Scratch};

/// A 32×32 mask, white where `keep(x, y)`.
fn mask(s: &Scratch, name: &str, size: u32, keep: impl Fn(u32, u32) -> bool) -> String {
    let img = image::RgbaImage::from_fn(size, size, |x, y| {
        let v = if keep(x, y) { 255 } else { 0 };
        image::Rgba([v, v, v, 255])
    });
    let p = s.input.join(name);
    img.save(&p).unwrap();
    p.display().to_string()
}

fn replay_stats(s: &Scratch, trace: &str, extra: &[&str]) -> Value {
    let (image, stats) = (s.out("img.png"), s.out("stats.json"));
    let mut args = vec![
        "replay",
        trace,
        "--no-timing",
        "-o",
        &image,
        "--stats",
        &stats,
    ];
    args.extend_from_slice(extra);
    let r = texsim(&args);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap()
}

#[test]
fn mask_band_and_peak_measure_where_the_user_says() {
    let s = Scratch::new();
    let (trace, truth) = shaded_scene(&s);
    let plain = replay_stats(&s, &trace, &["--truth", &truth]);
    let q = &plain["quality"];
    assert_eq!(q["band_rule"], "share 0.15");
    assert!(q["mask"].is_null());
    // The surface is the plane's pixels only, fewer than the whole frame.
    let surface = q["surface"]["pixels"].as_u64().unwrap();
    assert!(surface > 0 && surface < 32 * 32, "{surface}");

    // The left half of the frame as a mask; the band rows 20..=27; radiance peak 2.
    let left = mask(&s, "left.png", 32, |x, _| x < 16);
    let given = replay_stats(
        &s,
        &trace,
        &[
            "--truth", &truth, "--mask", &left, "--band", "20-27", "--peak", "2",
        ],
    );
    let q = &given["quality"];
    assert_eq!(q["mask"]["quality"]["pixels"], 16 * 32);
    assert_eq!(q["mask"]["file"], left.as_str());
    assert_eq!(q["band_rows"], serde_json::json!([20, 27]));
    assert_eq!(q["band_rule"], "--band");
    // The band holds the surface pixels of its rows only.
    assert!(q["horizon_band"]["pixels"].as_u64().unwrap() <= 8 * 32);
    // The 8-bit measures do not depend on the peak.
    assert_eq!(q["whole"], plain["quality"]["whole"]);
    let r = &given["radiance_quality"];
    assert_eq!(r["peak"], 2.0);
    assert_eq!(r["far_rows"], serde_json::json!([20, 27]));
    // Twice the peak is 20·log10(2) dB more.
    let p1 = plain["radiance_quality"]["whole"]["psnr_db"]
        .as_f64()
        .unwrap();
    let p2 = r["whole"]["psnr_db"].as_f64().unwrap();
    assert!((p2 - p1 - 20.0 * 2f64.log10()).abs() < 1e-9, "{p1} {p2}");
    let ratio = r["mask"]["energy_ratio"].as_f64().unwrap();
    assert!(ratio.is_finite() && ratio > 0.0, "{ratio}");

    // A mask of every pixel is the whole frame, background included.
    let all = mask(&s, "all.png", 32, |_, _| true);
    let every = replay_stats(&s, &trace, &["--truth", &truth, "--mask", &all]);
    assert_eq!(
        every["quality"]["mask"]["quality"],
        every["quality"]["whole"]
    );
}

#[test]
fn bad_regions_and_probe_caps_are_refused_before_any_output() {
    let s = Scratch::new();
    let (trace, truth) = shaded_scene(&s);
    let small = mask(&s, "small.png", 16, |_, _| true);
    let black = mask(&s, "black.png", 32, |_, _| false);
    let img = s.out("refused.png");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--truth", &truth, "--mask", &small],
            "is 16x16, the trace is 32x32",
        ),
        (vec!["--truth", &truth, "--mask", &black], "keeps no pixel"),
        (
            vec!["--truth", &truth, "--band", "9-3"],
            "FIRST <= LAST < 32",
        ),
        (
            vec!["--truth", &truth, "--band", "0-32"],
            "FIRST <= LAST < 32",
        ),
        (vec!["--truth", &truth, "--band", "x-3"], "not a row number"),
        (vec!["--truth", &truth, "--peak", "0"], "above 0"),
        (vec!["--truth", &truth, "--peak", "inf"], "above 0"),
        (vec!["--band", "1-2"], "give --truth too"),
        (
            vec!["--filter", "trilinear", "--max-probes", "8"],
            "trilinear filter has no probe loop",
        ),
    ];
    for (extra, message) in cases {
        let mut args = vec!["replay", trace.as_str(), "-o", &img];
        args.extend_from_slice(&extra);
        let r = texsim(&args);
        assert_eq!(r.code, Some(2), "{extra:?}: {}", r.stderr);
        assert!(r.stderr.contains(message), "{extra:?}: {}", r.stderr);
        assert!(
            !std::path::Path::new(&img).exists(),
            "{extra:?} wrote an image"
        );
    }
    let r = texsim(&["cost", "d3d11", "--filter", "ewa", "--max-probes", "4"]);
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr.contains("ewa filter has no probe loop"),
        "{}",
        r.stderr
    );
}

#[test]
fn ewa_counts_the_texels_its_kernel_weighs_and_is_not_priced() {
    let s = Scratch::new();
    let trace = trace_path("checker-plane").display().to_string();
    let ewa = replay_stats(&s, &trace, &["--filter", "ewa", "--reference"]);
    let tri = replay_stats(&s, &trace, &["--filter", "trilinear", "--reference"]);
    let c = &ewa["counters"]["sampler"];
    let fragments = c["fragments"].as_u64().unwrap();
    // One kernel per fragment, and on this receding plane many more texels than trilinear's
    // eight at most.
    assert_eq!(c["probes"].as_u64().unwrap(), fragments);
    let reads = c["texel_reads"].as_u64().unwrap();
    let tri_reads = tri["counters"]["sampler"]["texel_reads"].as_u64().unwrap();
    assert!(reads > 2 * tri_reads, "ewa {reads}, trilinear {tri_reads}");
    assert_eq!(ewa["cost"]["filter_unpriced"], true);
    assert!(tri["cost"].get("filter_unpriced").is_none());
    let r = texsim(&["cost", "d3d11", "--filter", "ewa"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(
        r.stdout.contains("not priced: the ewa colour filter"),
        "{}",
        r.stdout
    );
}
