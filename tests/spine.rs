//! End-to-end checks of the spine: trace → fixed-point pipeline → image, against the float
//! reference, on the committed checker-plane trace and on small scenes made here.

use std::path::{Path, PathBuf};
use std::process::Command;

use texsim::commands::compare::compare;
use texsim::commands::replay::replay;
use texsim::replay::{load_model, TraceJob};
use texsim::scene::Scene;
use texsim_models::config::{preset, ConfigError, ModelConfig, PRESETS};

fn checker_trace() -> TraceJob {
    TraceJob::open(&crate::common::repo().join("traces/checker-plane.trace"))
        .expect("committed trace opens")
}

#[test]
fn compare_explains_every_mismatch_at_every_preset() {
    let job = checker_trace();
    for (name, _) in PRESETS {
        let out = compare(&job, &preset(name).unwrap()).unwrap();
        let r = &out.report;
        assert!(r.all_explained(), "{name}: {:?}", r.unexplained_examples);
        assert_eq!(r.final_color.fragments, 39168, "{name}");
        // Every fragment is either bit-exact or classified.
        let f = &r.final_color;
        assert_eq!(
            f.bit_exact + f.arithmetic + f.decision_flip + f.unexplained,
            f.fragments,
            "{name}"
        );
    }
}

#[test]
fn wide_matches_the_float_reference() {
    let out = compare(&checker_trace(), &preset("wide").unwrap()).unwrap();
    let f = &out.report.final_color;
    assert!(
        f.bit_exact_share >= 0.9999,
        "wide bit-exact share {}",
        f.bit_exact_share
    );
    assert_eq!(
        f.arithmetic, 0,
        "at wide every mismatch must be a decision flip"
    );
}

#[test]
fn fewer_bits_cost_accuracy() {
    // The sub-texel and LOD widths are what separate the presets: fewer bits, more mismatches.
    let job = checker_trace();
    let share = |n: &str| {
        compare(&job, &preset(n).unwrap())
            .unwrap()
            .report
            .final_color
            .bit_exact_share
    };
    let (core, v14, wide) = (share("vulkan-core"), share("vulkan-1.4"), share("wide"));
    assert!(
        core < v14 && v14 < wide,
        "vulkan-core {core}, vulkan-1.4 {v14}, wide {wide}"
    );
}

#[test]
fn replay_is_deterministic() {
    let job = checker_trace();
    let model = preset("d3d11").unwrap();
    let (a, sa) = replay(&job, &model, false).unwrap();
    let (b, sb) = replay(&job, &model, false).unwrap();
    assert_eq!(a.rgba, b.rgba);
    assert_eq!(sa.counters, sb.counters);
    // The float reference too.
    let (c, _) = replay(&job, &model, true).unwrap();
    let (d, _) = replay(&job, &model, true).unwrap();
    assert_eq!(c.rgba, d.rgba);
}

const CONSTANT_SCENE: &str = r#"
name = "constant"
[output]
width = 48
height = 32
background = [0, 0, 0, 0]
[camera]
position = [0.0, 1.0, 0.0]
look_at = [0.0, 0.7, -1.0]
up = [0.0, 1.0, 0.0]
fov_y_deg = 60.0
near = 0.1
[[textures]]
name = "flat"
kind = "constant"
size = [5, 3]
color = [37, 150, 201, 255]
[[materials]]
name = "m"
texture = "flat"
wrap_u = "mirror"
wrap_v = "clamp"
[[objects]]
kind = "plane"
material = "m"
origin = [-100.0, 0.0, -100.0]
edge_u = [200.0, 0.0, 0.0]
edge_v = [0.0, 0.0, 200.0]
uv_scale = [40.0, 40.0]
"#;

fn record_to(dir: &Path, name: &str, scene_text: &str) -> PathBuf {
    let scene = Scene::from_toml_str(scene_text, dir).unwrap();
    let path = dir.join(format!("{name}.trace"));
    texsim::commands::record::record_scene(&scene, &path, None).unwrap();
    path
}

#[test]
fn constant_texture_renders_exactly_constant_at_every_preset() {
    let dir = tempfile::tempdir().unwrap();
    let job = TraceJob::open(&record_to(dir.path(), "constant", CONSTANT_SCENE)).unwrap();
    for (name, _) in PRESETS {
        let (frame, stats) = replay(&job, &preset(name).unwrap(), false).unwrap();
        assert!(
            stats.counters.output.fragments > 300,
            "{name}: too few fragments to mean anything"
        );
        for (c, &covered) in frame.rgba.iter().zip(&frame.covered) {
            if covered {
                assert_eq!(*c, [37, 150, 201, 255], "{name}");
            }
        }
    }
}

#[test]
fn committed_traces_rerecord_identically() {
    let names = texsim::scene::builtin_scene_names();
    assert!(names.len() >= 2);
    // Committed traces of scenes that are files, not built in (their assets are files).
    let files = ["gltf-cube"];
    for name in names.iter().copied().chain(files) {
        let scene = if files.contains(&name) {
            let path = crate::common::repo().join(format!("traces/scenes/{name}.toml"));
            texsim::commands::load_scene(path.to_str().unwrap()).unwrap()
        } else {
            texsim::commands::load_scene(name).unwrap()
        };
        // Recorded as if written to traces/, so that file paths come out relative to it.
        let textures = scene.load_textures().unwrap();
        let opts = texsim::scene::RecordOptions {
            order: None,
            trace_dir: Some(crate::common::repo().join("traces")),
        };
        let rec = texsim::scene::record(&scene, &textures, &opts).unwrap();
        let mut fresh = Vec::new();
        texsim::scene::write_trace(&rec, &mut fresh).unwrap();
        let committed = std::fs::read(crate::common::repo().join(format!("traces/{name}.trace")))
            .unwrap_or_default();
        assert!(fresh == committed, "traces/{name}.trace is out of date: re-record it with `texsim record {name} -o traces/{name}.trace`");
    }
}

#[test]
fn bad_model_files_name_the_key() {
    let text = include_str!("../models/presets/d3d11.toml");
    let bad = text.replace(
        "vertex_q  = { int_bits = 5, frac_bits = 48 }",
        "vertex_q  = { int_bits = 5, frac_bits = 99 }",
    );
    assert_ne!(bad, text);
    let invalid_key = |e: ConfigError| match e {
        ConfigError::Invalid { key, message, .. } => (key, message),
        other => panic!("not an invalid key: {other}"),
    };
    let (key, message) = invalid_key(ModelConfig::from_toml_str(&bad, "bad.toml").unwrap_err());
    assert_eq!(key, "setup.vertex_q.frac_bits");
    assert!(
        message.contains("99") && message.contains("0..=62"),
        "{message}"
    );
    let unknown = text.replace("[lod]", "[lod]\nlod_bais = 1.0");
    match ModelConfig::from_toml_str(&unknown, "typo.toml") {
        Err(ConfigError::Parse { message, .. }) => {
            assert!(message.contains("lod_bais"), "{message}")
        }
        other => panic!("{other:?}"),
    }
    let color = text.replace(
        "color       = { int_bits = 8, frac_bits = 8 }",
        "color       = { int_bits = 4, frac_bits = 8 }",
    );
    let (key, message) = invalid_key(ModelConfig::from_toml_str(&color, "c.toml").unwrap_err());
    assert_eq!(key, "sampler.color");
    assert!(message.contains("int_bits >= 8"), "{message}");
    assert!(load_model("no-such-model")
        .unwrap_err()
        .to_string()
        .contains("vulkan-core"));
}

fn texsim_cli() -> Command {
    crate::common::texsim_command()
}

#[test]
fn corrupt_trace_is_refused_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes =
        std::fs::read(crate::common::repo().join("traces/checker-plane.trace")).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x10;
    let bad = dir.path().join("flipped.trace");
    std::fs::write(&bad, &bytes).unwrap();
    let out_png = dir.path().join("out.png");
    let stats = dir.path().join("stats.json");
    let o = texsim_cli()
        .args([
            "replay",
            bad.to_str().unwrap(),
            "--model",
            "d3d11",
            "-o",
            out_png.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("checksum") && err.contains("flipped.trace"),
        "{err}"
    );
    assert!(!out_png.exists() && !stats.exists());
    // No temporary file is left behind either.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

    let truncated = dir.path().join("short.trace");
    std::fs::write(&truncated, &bytes[..n / 3]).unwrap();
    let o = texsim_cli()
        .args(["trace", "info", truncated.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("truncated"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn stale_texture_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let img = image::RgbaImage::from_fn(8, 8, |x, y| {
        image::Rgba([(x * 30) as u8, (y * 30) as u8, 0, 255])
    });
    img.save(dir.path().join("tex.png")).unwrap();
    let scene = CONSTANT_SCENE.replace(
        "kind = \"constant\"\nsize = [5, 3]\ncolor = [37, 150, 201, 255]",
        "kind = \"file\"\npath = \"tex.png\"",
    );
    let trace = record_to(dir.path(), "file", &scene);
    assert!(TraceJob::open(&trace).is_ok());
    let mut changed = img.clone();
    changed.put_pixel(3, 3, image::Rgba([1, 2, 3, 255]));
    changed.save(dir.path().join("tex.png")).unwrap();
    let e = format!(
        "{:#}",
        TraceJob::open(&trace)
            .err()
            .expect("stale texture must be refused")
    );
    assert!(e.contains("stale") && e.contains("tex"), "{e}");
}

#[test]
fn demo_writes_its_outputs_and_explains_everything() {
    let dir = tempfile::tempdir().unwrap();
    let ok = texsim::commands::demo::demo(dir.path()).unwrap();
    assert!(ok, "the demo found unexplained mismatches");
    for f in [
        "summary.md",
        "checker-plane-truth.png",
        "puzzle-truth.exr",
        "checker-plane-float.png",
        "checker-plane-fixed-d3d11.png",
        "checker-plane-diff-vulkan-core.png",
        "checker-plane-compare-wide.json",
        "checker-plane-stats-d3d11.json",
        "puzzle-footprint-16.png",
        "puzzle-solved.png",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    let summary = std::fs::read_to_string(dir.path().join("summary.md")).unwrap();
    for (name, _) in PRESETS {
        assert!(
            summary.contains(&format!("| {name} |")),
            "{name} missing from the summary"
        );
    }
}

#[test]
fn models_show_prints_a_derived_model_resolved() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small.toml");
    std::fs::write(&small, "base = \"d3d11\"\n[timing.l1]\nsize_bytes = 2048\n").unwrap();
    let smaller = dir.path().join("smaller.toml");
    let text = "base = \"small.toml\"\nname = \"smaller\"\n[lod.lambda]\nfrac_bits = 6\n";
    std::fs::write(&smaller, text).unwrap();
    let out = crate::common::texsim_command()
        .args(["models", "show", smaller.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let shown = ModelConfig::from_toml_str(std::str::from_utf8(&out.stdout).unwrap(), "shown")
        .expect("the resolved model is a model file");
    let mut want = preset("d3d11").unwrap();
    want.name = "smaller".into();
    want.timing.l1.size_bytes = 2048;
    want.lod.lambda.frac_bits = 6;
    assert_eq!(shown, want);
    assert_eq!(load_model(smaller.to_str().unwrap()).unwrap(), want);
}
