//! The hardware cost on the command line, the error against a reference model, and the width
//! search.

use crate::common::{texsim, trace_path};
use texsim::commands::narrow::{narrow, NarrowOptions};
use texsim::commands::replay::{replay_mode, Mode};
use texsim::replay::{load_model, TraceJob};

#[test]
fn cost_prints_every_stage_and_totals_and_follows_the_widths() {
    let r = texsim(&["cost", "d3d11", "--filter", "footprint"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    for stage in [
        "setup",
        "interp",
        "lod",
        "filter",
        "output",
        "memories",
        "frame",
        "env",
        "highlight",
    ] {
        assert!(
            r.stdout.contains(&format!("\n{stage:<10} = stage")),
            "no {stage} line in\n{}",
            r.stdout
        );
    }
    assert!(
        r.stdout.contains("total, colour chain")
            && r.stdout.contains("total, with the effect stages")
    );
    let total = |args: &[&str]| -> f64 {
        let r = texsim(&[&["cost", "d3d11", "--json"], args].concat());
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
        v["colour"]["gates"].as_f64().unwrap()
    };
    let base = total(&[]);
    assert!(total(&["--set", "lod.lambda.frac_bits=12"]) > base);
    assert!(total(&["--set", "sampler.texel_coord.frac_bits=6"]) < base);
    // A bad key is an error naming it, not a panic.
    let bad = texsim(&["cost", "d3d11", "--set", "cost.full_adder_ge=-1"]);
    assert_eq!(bad.code, Some(2));
    assert!(bad.stderr.contains("cost.full_adder_ge"), "{}", bad.stderr);
}

/// `--environment cube` prices the cube lookup in the env stage instead of the angles; the
/// colour chain does not change.
#[test]
fn cost_prices_a_cube_environment_on_request() {
    let run = |args: &[&str]| -> serde_json::Value {
        let r = texsim(&[&["cost", "d3d11", "--json"], args].concat());
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        serde_json::from_str(&r.stdout).unwrap()
    };
    let parts = |v: &serde_json::Value| -> Vec<String> {
        let env = v["report"]["stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["stage"] == "env")
            .expect("an env stage");
        env["parts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["what"].as_str().unwrap().to_string())
            .collect()
    };
    let (lat, cube) = (run(&[]), run(&["--environment", "cube"]));
    assert_eq!(lat["environment"], "lat-long");
    assert_eq!(cube["environment"], "cube");
    let (lp, cp) = (parts(&lat), parts(&cube));
    assert!(cp.iter().any(|n| n.starts_with("face select")), "{cp:?}");
    assert!(!lp.iter().any(|n| n.starts_with("face select")), "{lp:?}");
    assert_ne!(
        lat["report"]["totals"]["gates"],
        cube["report"]["totals"]["gates"]
    );
    assert_eq!(lat["colour"], cube["colour"]);
    let table = texsim(&["cost", "d3d11", "--environment", "cube"]);
    assert_eq!(table.code, Some(0), "{}", table.stderr);
    assert!(
        table.stdout.contains("with a cube-map environment"),
        "{}",
        table.stdout
    );
    let bad = texsim(&["cost", "d3d11", "--environment", "sphere"]);
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
}

#[test]
fn replay_against_a_model_measures_the_difference() {
    let dir = tempfile::tempdir().unwrap();
    let stats = dir.path().join("s.json");
    let run = |set: &str| {
        let r = texsim(&[
            "replay",
            trace_path("checker-plane").to_str().unwrap(),
            "-m",
            "d3d11",
            "--no-timing",
            "--set",
            set,
            "-o",
            dir.path().join("a.png").to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
            "--against",
            "d3d11",
        ]);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        v["against"].clone()
    };
    // Against itself: identical (PSNR infinite, written as null).
    let same = run("sampler.texel_coord.frac_bits=8");
    assert_eq!(same["differing_pixels"], 0);
    assert!(same["psnr_db"].is_null());
    assert_eq!(same["histogram"][0]["pixels"], same["pixels"]);
    // Four sub-texel bits instead of eight: some pixels move by a few levels.
    let narrow = run("sampler.texel_coord.frac_bits=4");
    let differing = narrow["differing_pixels"].as_u64().unwrap();
    assert!(differing > 100, "{narrow}");
    let hist: u64 = narrow["histogram"]
        .as_array()
        .unwrap()
        .iter()
        .skip(1)
        .map(|b| b["pixels"].as_u64().unwrap())
        .sum();
    assert_eq!(hist, differing);
    assert!(narrow["psnr_db"].as_f64().unwrap() > 30.0);
    assert!((1..=16).contains(&narrow["max_difference"].as_u64().unwrap()));
}

/// The search on one trace and two keys: the result passes its criterion, is verified against
/// the truth, costs less, and a rerun resumes from the journal without replaying.
#[test]
fn narrow_finds_a_cheaper_model_within_the_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let base = load_model("d3d11").unwrap();
    let opts = NarrowOptions {
        traces: vec![trace_path("checker-plane")],
        base: base.clone(),
        against: "wide".into(),
        tolerance_db: 0.1,
        keys: vec![
            "sampler.texel_coord.frac_bits".into(),
            "lod.lambda.frac_bits".into(),
        ],
        output: dir.path().join("n.toml"),
        fresh: false,
    };
    let (s, text) = narrow(&opts).unwrap();
    assert!(s.narrow_gates < s.base_gates, "{s:?}");
    assert!(!s.joint.is_empty());
    for (k, v) in &s.joint {
        let r = s.per_key.iter().find(|r| &r.key == k).unwrap();
        assert!(
            *v >= r.narrowed_bits && *v < r.base_bits,
            "{k}: {v} ({r:?})"
        );
    }
    // The written model loads, and replayed it is within 0.1 dB of wide against the truth.
    let file = dir.path().join("narrow.toml");
    std::fs::write(&file, &text).unwrap();
    let m = load_model(file.to_str().unwrap()).unwrap();
    let job = TraceJob::open(&trace_path("checker-plane")).unwrap();
    let truth = texsim::commands::sweep::run::truth_for(&job, &Default::default()).unwrap();
    let psnr = |model| {
        let (frame, _) = replay_mode(&job, model, Mode::Fixed).unwrap();
        texsim::commands::replay::frame_quality(&frame, &truth.image.rgba)
            .whole
            .psnr_db
    };
    let wide = texsim::commands::replay::Against::load("wide", &base).unwrap();
    let texsim::commands::replay::Against::Model(wide) = wide else {
        unreachable!()
    };
    assert!(
        psnr(&m) >= psnr(&wide) - 0.1,
        "{} vs {}",
        psnr(&m),
        psnr(&wide)
    );
    for (k, v) in &s.joint {
        assert!(
            text.contains(&format!("#   {k}: ")),
            "{k}={v} not in the header"
        );
    }
    // A rerun replays nothing: every candidate is in the journal.
    let (again, text2) = narrow(&opts).unwrap();
    assert_eq!(again.evaluations, 0);
    assert_eq!(text2, text);
}
