//! Hostile input through the command line: bad model files, bad scenes and damaged traces must
//! each be refused with exit status 2, a message on stderr that says what and where, no panic,
//! and no output file (nor temporary file) written. Also: models with every width at its
//! minimum and at its maximum replay without panic and report their saturations, and the
//! seeded trace mutation command finds no panic.
//!
//! The trace reader's own unit tests (every validation rule, every bit flip, every truncation
//! offset of a small synthetic trace) are in tests/trace_format.rs; this file drives the CLI.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::common::{listing, texsim, Scratch};

use serde_json::Value;
use texsim::trace::{encode_chunk, CHUNK_CRC_SIZE, CHUNK_HEADER_SIZE, PREAMBLE_SIZE};
use texsim_models::config::{preset, ModelConfig};

// ---------------------------------------------------------------------------------------------
// Helpers.

fn checker_trace() -> PathBuf {
    crate::common::repo().join("traces/checker-plane.trace")
}

const D3D11: &str = include_str!("../models/presets/d3d11.toml");
const CHECKER_SCENE: &str = include_str!("../traces/scenes/checker-plane.toml");

/// Run `args` and check the refusal: exit status 2, every needle on stderr, no panic, nothing
/// new in the output directory or next to the inputs.
pub(crate) fn refused(s: &Scratch, what: &str, args: &[&str], needles: &[&str]) -> String {
    let before_in = listing(&s.input);
    let r = texsim(args);
    let ctx = format!(
        "{what}: texsim {}\nstdout: {}\nstderr: {}",
        args.join(" "),
        r.stdout,
        r.stderr
    );
    assert_eq!(r.code, Some(2), "{ctx}");
    assert!(!r.stderr.contains("panicked"), "{ctx}");
    assert!(r.stderr.starts_with("error: "), "{ctx}");
    for n in needles {
        assert!(r.stderr.contains(n), "stderr lacks {n:?}\n{ctx}");
    }
    assert!(
        listing(&s.out).is_empty(),
        "output written: {:?}\n{ctx}",
        listing(&s.out)
    );
    assert_eq!(listing(&s.input), before_in, "{ctx}");
    r.stderr
}

/// Replay and compare (with every output option) must both refuse.
fn replay_and_compare_refuse(
    s: &Scratch,
    what: &str,
    trace: &str,
    model: &[&str],
    needles: &[&str],
) {
    let (img, stats) = (s.out("img.png"), s.out("stats.json"));
    let mut a = vec!["replay", trace];
    a.extend_from_slice(model);
    a.extend_from_slice(&["-o", &img, "--stats", &stats]);
    let e = refused(s, what, &a, needles);
    println!("{what}: {}", e.trim_end());
    let (report, diff) = (s.out("report.json"), s.out("diff.png"));
    let mut a = vec!["compare", trace];
    a.extend_from_slice(model);
    a.extend_from_slice(&["--report", &report, "--diff", &diff]);
    refused(s, what, &a, needles);
}

// ---------------------------------------------------------------------------------------------
// Model files.

/// A d3d11 model file with one line replaced (the line must exist).
fn model_with(from: &str, to: &str) -> String {
    assert!(D3D11.contains(from), "{from}");
    D3D11.replacen(from, to, 1)
}

#[test]
fn bad_model_files_are_refused_naming_file_and_key() {
    let s = Scratch::new();
    let trace = checker_trace();
    let trace = trace.to_str().unwrap();
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "unknown top-level key",
            format!("colour_bits = 3\n{D3D11}"),
            vec!["unknown field `colour_bits`", "line 1"],
        ),
        (
            "unknown key in a section",
            model_with("[lod]\n", "[lod]\nlod_bais = 1.0\n"),
            vec!["unknown field `lod_bais`"],
        ),
        (
            "unknown key in a format",
            model_with(
                "vertex_q  = { int_bits = 5, frac_bits = 48 }",
                "vertex_q  = { int_bits = 5, frac_bits = 48, sign = true }",
            ),
            vec!["unknown field `sign`"],
        ),
        (
            "frac_bits 99",
            model_with(
                "vertex_q  = { int_bits = 5, frac_bits = 48 }",
                "vertex_q  = { int_bits = 5, frac_bits = 99 }",
            ),
            vec!["setup.vertex_q.frac_bits", "= 99", "0..=62"],
        ),
        (
            "int + frac > 62",
            model_with(
                "deriv_sq     = { int_bits = 46, frac_bits = 16 }",
                "deriv_sq     = { int_bits = 46, frac_bits = 17 }",
            ),
            vec!["lod.deriv_sq", "= 63", "1..=62"],
        ),
        (
            "zero width",
            model_with(
                "q      = { int_bits = 6, frac_bits = 54, signed = true }",
                "q      = { int_bits = 0, frac_bits = 0, signed = true }",
            ),
            vec!["interp.q", "= 0", "1..=62"],
        ),
        (
            "negative width",
            model_with(
                "q      = { int_bits = 6, frac_bits = 54, signed = true }",
                "q      = { int_bits = -6, frac_bits = 54, signed = true }",
            ),
            vec!["int_bits", "line"],
        ),
        (
            "sampler.color int_bits < 8",
            model_with(
                "color       = { int_bits = 8, frac_bits = 8 }",
                "color       = { int_bits = 7, frac_bits = 8 }",
            ),
            vec!["sampler.color", "int_bits >= 8", "got int_bits = 7"],
        ),
        (
            "signed colour",
            model_with(
                "color       = { int_bits = 8, frac_bits = 8 }",
                "color       = { int_bits = 8, frac_bits = 8, signed = true }",
            ),
            vec!["sampler.color", "unsigned"],
        ),
        (
            "unsigned texel coordinate",
            model_with(
                "texel_coord = { int_bits = 18, frac_bits = 8, signed = true }",
                "texel_coord = { int_bits = 18, frac_bits = 8 }",
            ),
            vec!["sampler.texel_coord", "must be signed"],
        ),
        (
            "screen_xy without sub-pixel bits",
            model_with(
                "screen_xy = { int_bits = 14, frac_bits = 8, signed = true }",
                "screen_xy = { int_bits = 14, frac_bits = 0, signed = true }",
            ),
            vec!["setup.screen_xy", "frac_bits >= 1"],
        ),
        (
            "lambda fraction > 30",
            model_with(
                "lambda       = { int_bits = 7, frac_bits = 8, signed = true }",
                "lambda       = { int_bits = 7, frac_bits = 31, signed = true }",
            ),
            vec!["lod.lambda", "frac_bits <= 30"],
        ),
        (
            "reciprocal table of 0 bits",
            model_with(
                "recip     = { lut_bits = 8, newton_steps = 2, work_frac_bits = 56 }",
                "recip     = { lut_bits = 0, newton_steps = 2, work_frac_bits = 56 }",
            ),
            vec!["setup.recip.lut_bits", "= 0", "1..=16"],
        ),
        (
            "reciprocal work width 61",
            model_with(
                "recip  = { lut_bits = 8, newton_steps = 2, work_frac_bits = 56 }",
                "recip  = { lut_bits = 8, newton_steps = 2, work_frac_bits = 61 }",
            ),
            vec!["interp.recip.work_frac_bits", "= 61"],
        ),
        (
            "log2 output of 41 bits",
            model_with(
                "out_frac_bits = 16",
                "out_frac_bits = 41",
            ),
            vec!["lod.log2.out_frac_bits", "= 41", "1..=40"],
        ),
        (
            "lod.bias NaN",
            model_with("[lod]\n", "[lod]\nbias = nan\n"),
            vec!["lod.bias", "NaN"],
        ),
        (
            "min_lod above max_lod",
            model_with("[lod]\n", "[lod]\nmin_lod = 5.0\nmax_lod = 2.0\n"),
            vec!["lod.min_lod", "above lod.max_lod"],
        ),
        (
            "filter.max_probes 0",
            format!("{D3D11}\n[filter]\nkind = \"ext\"\nmax_probes = 0\n"),
            vec!["filter.max_probes", "= 0", "1..=64"],
        ),
        (
            "filter.max_probes 3 for footprint",
            format!("{D3D11}\n[filter]\nkind = \"footprint\"\nmax_probes = 3\n"),
            vec!["filter.max_probes", "= 3", "power of two"],
        ),
        (
            "filter.max_probes 65",
            format!("{D3D11}\n[filter]\nkind = \"ext\"\nmax_probes = 65\n"),
            vec!["filter.max_probes", "= 65", "1..=64"],
        ),
        (
            "accumulator too narrow for the probes",
            format!(
                "{D3D11}\n[filter]\nkind = \"footprint\"\nmax_probes = 16\naccum = {{ int_bits = 11, frac_bits = 16 }}\n"
            ),
            vec!["filter.accum", "int_bits >= 12"],
        ),
        (
            "unknown filter kind",
            format!("{D3D11}\n[filter]\nkind = \"anisotropic\"\n"),
            vec!["unknown variant `anisotropic`"],
        ),
        (
            "unknown rounding mode",
            model_with(
                "rounding = \"half-even\"",
                "rounding = \"half-odd\"",
            ),
            vec!["unknown variant `half-odd`"],
        ),
        (
            "wrong type",
            model_with(
                "color       = { int_bits = 8, frac_bits = 8 }",
                "color       = { int_bits = 8, frac_bits = \"eight\" }",
            ),
            vec!["frac_bits", "expected u32"],
        ),
        (
            "missing section",
            D3D11.replace("[sampler]", "[sampler_]"),
            vec!["sampler"],
        ),
        (
            "not TOML at all",
            "\u{0}\u{1}PK\u{3}\u{4} binary garbage ]]]".to_string(),
            vec!["model file"],
        ),
    ];
    for (i, (what, text, needles)) in cases.iter().enumerate() {
        let path = s.write(&format!("model-{i}.toml"), text);
        let p = path.to_str().unwrap();
        let mut n = needles.clone();
        n.push(p);
        replay_and_compare_refuse(&s, what, trace, &["--model", p], &n);
    }
    // A model that is neither a file nor a preset.
    replay_and_compare_refuse(
        &s,
        "no such model",
        trace,
        &["--model", "no-such-model.toml"],
        &["no-such-model.toml", "neither a file nor a preset", "d3d11"],
    );
}

#[test]
fn a_directory_named_like_a_preset_does_not_hide_the_preset() {
    let s = Scratch::new();
    let work = s.input.join("work");
    std::fs::create_dir_all(work.join("d3d11")).unwrap();
    let trace = checker_trace();
    let out = s.out("x.png");
    // `-m d3d11` from `work`, where something named d3d11 exists.
    let replay = || {
        crate::common::texsim_command()
            .current_dir(&work)
            .args([
                "replay",
                trace.to_str().unwrap(),
                "-m",
                "d3d11",
                "--no-timing",
            ])
            .args(["-o", &out])
            .output()
            .unwrap()
    };
    let o = replay();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::path::Path::new(&out).is_file());
    // A file of that name is still the user's model, and is read as one.
    std::fs::remove_dir(work.join("d3d11")).unwrap();
    std::fs::write(work.join("d3d11"), "not a model").unwrap();
    let o = replay();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("model file"));
}

#[test]
fn bad_probe_caps_on_the_command_line_are_refused() {
    let s = Scratch::new();
    let trace = checker_trace();
    let trace = trace.to_str().unwrap();
    for (filter, n, needles) in [
        ("ext", "0", vec!["filter.max_probes", "= 0", "1..=64"]),
        (
            "footprint",
            "3",
            vec!["filter.max_probes", "= 3", "power of two"],
        ),
        ("ext", "65", vec!["filter.max_probes", "= 65", "1..=64"]),
        ("footprint", "-1", vec!["--max-probes", "-1"]),
    ] {
        replay_and_compare_refuse(
            &s,
            &format!("--filter {filter} --max-probes {n}"),
            trace,
            &[
                "--model",
                "d3d11",
                "--filter",
                filter,
                &format!("--max-probes={n}"),
            ],
            &needles,
        );
    }
}

#[test]
fn zero_size_caches_and_impossible_timing_are_refused() {
    let s = Scratch::new();
    let trace = checker_trace();
    let trace = trace.to_str().unwrap();
    // Through --set overrides.
    for (set, needles) in [
        (
            "timing.l1.size_bytes=0",
            vec!["timing.l1.size_bytes", "= 0", "positive multiple"],
        ),
        (
            "timing.l1.size_bytes=1000",
            vec!["timing.l1.size_bytes", "= 1000", "positive multiple"],
        ),
        ("timing.l1.ways=0", vec!["timing.l1.ways", "= 0", "1..=64"]),
        (
            "timing.l2={ size_bytes = 0, ways = 8, latency_cycles = 20 }",
            vec!["timing.l2.size_bytes", "= 0"],
        ),
        (
            "timing.l2={ size_bytes = 262144, ways = 8, latency_cycles = 20, colour = 1 }",
            vec!["unknown field `colour`"],
        ),
        (
            "timing.memory.bandwidth_bytes_per_cycle=0",
            vec!["timing.memory.bandwidth_bytes_per_cycle", "= 0"],
        ),
        (
            "timing.memory.max_outstanding=0",
            vec!["timing.memory.max_outstanding", "= 0"],
        ),
        (
            "timing.fragment_fifo_depth=0",
            vec!["timing.fragment_fifo_depth", "= 0"],
        ),
        (
            "timing.quad_fifo_depth=0",
            vec!["timing.quad_fifo_depth", "= 0"],
        ),
        (
            "timing.layout.block_texels=3",
            vec!["timing.layout.block_texels", "= 3", "power of two"],
        ),
        (
            "timing.filter.per_cycle=0",
            vec!["timing.filter.per_cycle", "= 0"],
        ),
        ("timing.l1.size_bytes=-1", vec!["size_bytes"]),
        ("timing.l1.sise_bytes=16384", vec!["sise_bytes"]),
        (
            "lod.lambda.frac_bits=99",
            vec!["lod.lambda.frac_bits", "= 99"],
        ),
        ("no-equals-sign", vec!["no-equals-sign", "KEY=VALUE"]),
    ] {
        replay_and_compare_refuse(
            &s,
            &format!("--set {set}"),
            trace,
            &["--model", "d3d11", "--set", set],
            &needles,
        );
    }
    // Through a model file with a [timing] section.
    let full = toml::to_string(&preset("d3d11").unwrap()).unwrap();
    let l1 = full
        .find("[timing.l1]")
        .expect("the timing section is written");
    let (head, tail) = full.split_at(l1);
    let tail = tail.replacen("size_bytes = 16384", "size_bytes = 0", 1);
    assert!(tail.contains("size_bytes = 0"), "{tail}");
    let p = s.write("zero-cache.toml", format!("{head}{tail}"));
    let p = p.to_str().unwrap();
    replay_and_compare_refuse(
        &s,
        "zero-size L1 in a model file",
        trace,
        &["--model", p],
        &[p, "timing.l1.size_bytes", "= 0"],
    );
}

// ---------------------------------------------------------------------------------------------
// Scenes.

pub(crate) fn scene_with(from: &str, to: &str) -> String {
    assert!(CHECKER_SCENE.contains(from), "{from}");
    CHECKER_SCENE.replacen(from, to, 1)
}

#[test]
fn bad_scenes_are_refused_by_record() {
    let s = Scratch::new();
    let checker_texture = "kind = \"checker\"\nsize = [256, 256]\nsquares = 8\ncolors = [[0, 0, 0, 255], [255, 255, 255, 255]]";
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "missing texture file",
            scene_with(checker_texture, "kind = \"file\"\npath = \"no-such-texture.png\""),
            vec!["no-such-texture.png", "\"checker\""],
        ),
        (
            "texture file that is not an image",
            scene_with(checker_texture, "kind = \"file\"\npath = \"garbage.png\""),
            vec!["garbage.png", "\"checker\""],
        ),
        (
            "unknown key",
            scene_with("near = 0.1", "near = 0.1\nfar = 3.0"),
            vec!["unknown field `far`", "line"],
        ),
        (
            "unknown key in a texture",
            scene_with("squares = 8", "sqaures = 8"),
            vec!["sqaures"],
        ),
        (
            "look_at equals position",
            scene_with(
                "look_at = [0.0, 0.8845299461620748, -1.0]",
                "look_at = [0.0, 1.0, 0.0]",
            ),
            vec!["camera.look_at", "equals camera.position"],
        ),
        (
            "up parallel to the view direction",
            scene_with(
                "look_at = [0.0, 0.8845299461620748, -1.0]",
                "look_at = [0.0, 5.0, 0.0]",
            ),
            vec!["camera.up", "parallel"],
        ),
        (
            "up is zero",
            scene_with("up = [0.0, 1.0, 0.0]", "up = [0.0, 0.0, 0.0]"),
            vec!["camera.up", "zero"],
        ),
        (
            "NaN camera position",
            scene_with("position = [0.0, 1.0, 0.0]", "position = [0.0, nan, 0.0]"),
            vec!["camera.position", "not finite"],
        ),
        (
            "infinite camera position",
            scene_with("position = [0.0, 1.0, 0.0]", "position = [0.0, inf, 0.0]"),
            vec!["camera.position", "not finite"],
        ),
        (
            "field of view 180",
            scene_with("fov_y_deg = 60.0", "fov_y_deg = 180.0"),
            vec!["camera.fov_y_deg", "180"],
        ),
        (
            "near plane 0",
            scene_with("near = 0.1", "near = 0.0"),
            vec!["camera.near", "> 0"],
        ),
        (
            "width 100000",
            scene_with("width = 256", "width = 100000"),
            vec!["output.width = 100000", "1..=8192"],
        ),
        (
            "height 0",
            scene_with("height = 256", "height = 0"),
            vec!["output.height = 0", "1..=8192"],
        ),
        (
            "width beyond u32",
            scene_with("width = 256", "width = 99999999999"),
            vec!["width", "line"],
        ),
        (
            "texture of 100000 texels",
            scene_with("size = [256, 256]", "size = [100000, 256]"),
            vec!["size = [100000, 256]", "16384"],
        ),
        (
            "material naming a missing texture",
            scene_with("texture = \"checker\"", "texture = \"chequer\""),
            vec!["chequer"],
        ),
        (
            "plane without area",
            scene_with("edge_v = [0.0, 0.0, 2000.0]", "edge_v = [4000.0, 0.0, 0.0]"),
            vec!["edge"],
        ),
        (
            "mesh index out of range",
            format!(
                "{}\n[[objects]]\nkind = \"mesh\"\nmaterial = \"ground\"\npositions = [[0.0, 0.0, -2.0], [1.0, 0.0, -2.0], [0.0, 1.0, -2.0]]\nuvs = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\nindices = [[0, 1, 3]]\n",
                CHECKER_SCENE
            ),
            vec!["3"],
        ),
        ("not TOML", "name = \"x\"\n[output\n".to_string(), vec!["line"]),
        (
            "material naming a missing bump map",
            scene_with("wrap_v = \"repeat\"", "wrap_v = \"repeat\"\nbump = \"waves\""),
            vec!["bump = \"waves\"", "[[bump_maps]]"],
        ),
        (
            "bump map from a non-power-of-two texture",
            format!(
                "{}\n[[bump_maps]]\nname = \"b\"\ntexture = \"odd\"\nkind = \"height\"\n[[textures]]\nname = \"odd\"\nkind = \"constant\"\nsize = [3, 4]\ncolor = [1, 2, 3, 255]\n",
                scene_with("wrap_v = \"repeat\"", "wrap_v = \"repeat\"\nbump = \"b\"")
            ),
            vec!["bump map \"b\"", "power-of-two"],
        ),
        (
            "missing environment file",
            format!("{}\n[environment]\nkind = \"file\"\npath = \"no-sky.exr\"\n", scene_with("wrap_v = \"repeat\"", "wrap_v = \"repeat\"\nreflectance = [0.5, 0.5, 0.5]")),
            vec!["environment", "no-sky.exr"],
        ),
        (
            "environment of a non-power-of-two size",
            format!("{}\n[environment]\nkind = \"ramp\"\nsize = [60, 30]\ncolors = [[1.0, 0.0, 0.0]]\n", scene_with("wrap_v = \"repeat\"", "wrap_v = \"repeat\"\nreflectance = [0.5, 0.5, 0.5]")),
            vec!["60x30", "powers of two"],
        ),
        (
            "unknown environment kind",
            format!("{}\n[environment]\nkind = \"cube\"\n", CHECKER_SCENE),
            vec!["[environment]", "cube"],
        ),
        (
            "infinite reflectance",
            scene_with("wrap_v = \"repeat\"", "wrap_v = \"repeat\"\nreflectance = [inf, 0.5, 0.5]"),
            vec!["reflectance", "finite"],
        ),
    ];
    s.write("garbage.png", b"this is not a PNG file");
    for (i, (what, text, needles)) in cases.iter().enumerate() {
        let path = s.write(&format!("scene-{i}.toml"), text);
        let trace = s.out("t.trace");
        let e = refused(
            &s,
            what,
            &["record", path.to_str().unwrap(), "-o", &trace],
            needles,
        );
        println!("{what}: {}", e.trim_end());
    }
    // Neither a file nor a built-in scene.
    let trace = s.out("t.trace");
    refused(
        &s,
        "unknown scene",
        &["record", "no-such-scene", "-o", &trace],
        &["no-such-scene", "checker-plane"],
    );
    // The same scene errors stop `truth` too.
    let bad = s.write(
        "cam.toml",
        scene_with(
            "look_at = [0.0, 0.8845299461620748, -1.0]",
            "look_at = [0.0, 1.0, 0.0]",
        ),
    );
    let exr = s.out("t.exr");
    refused(
        &s,
        "truth with a degenerate camera",
        &["truth", bad.to_str().unwrap(), "-o", &exr],
        &["camera.look_at"],
    );
}

// ---------------------------------------------------------------------------------------------
// Traces.

/// (start, end, tag) of every chunk of a valid trace.
fn chunks(bytes: &[u8]) -> Vec<(usize, usize, [u8; 4])> {
    let mut out = Vec::new();
    let mut at = PREAMBLE_SIZE;
    while at < bytes.len() {
        let tag = [bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]];
        let len = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap()) as usize;
        let end = at + CHUNK_HEADER_SIZE + len + CHUNK_CRC_SIZE;
        out.push((at, end, tag));
        at = end;
    }
    assert_eq!(at, bytes.len());
    out
}

/// Recompute the chained checksums after an edit (v2 seeds each chunk's CRC with the previous
/// one, so every chunk from the edited one on changes).
fn fix_crc(bytes: &mut [u8], _start: usize, _end: usize) {
    texsim::trace::reseal_checksums(bytes);
}

/// The trace with its header JSON edited (HEAD re-encoded with a valid length and checksum).
pub(crate) fn with_header(bytes: &[u8], edit: impl FnOnce(&mut Value)) -> Vec<u8> {
    let (s, e, tag) = chunks(bytes)[0];
    assert_eq!(&tag, b"HEAD");
    let mut v: Value =
        serde_json::from_slice(&bytes[s + CHUNK_HEADER_SIZE..e - CHUNK_CRC_SIZE]).unwrap();
    edit(&mut v);
    let mut chunk = Vec::new();
    encode_chunk(*b"HEAD", 1, &serde_json::to_vec(&v).unwrap(), 0, &mut chunk);
    let mut out = bytes[..s].to_vec();
    out.extend_from_slice(&chunk);
    out.extend_from_slice(&bytes[e..]);
    texsim::trace::reseal_checksums(&mut out);
    out
}

/// Every way to consume a trace on the command line must refuse it the same way.
fn all_commands_refuse(s: &Scratch, what: &str, trace: &Path, needles: &[&str]) {
    let t = trace.to_str().unwrap();
    let mut n = needles.to_vec();
    n.push(t);
    replay_and_compare_refuse(s, what, t, &["--model", "d3d11"], &n);
    refused(s, what, &["trace", "info", t], &n);
}

/// `trace info` only (the header and chunk checks are the reader's; replay and compare get the
/// same reader errors, checked at the chunk boundaries above).
fn info_refuses(s: &Scratch, what: &str, trace: &Path, needles: &[&str]) -> String {
    let t = trace.to_str().unwrap();
    let mut n = needles.to_vec();
    n.push(t);
    refused(s, what, &["trace", "info", t], &n)
}

pub(crate) fn committed_bytes() -> Vec<u8> {
    std::fs::read(checker_trace()).unwrap()
}

#[test]
fn traces_truncated_at_every_chunk_boundary_are_refused_by_every_command() {
    let s = Scratch::new();
    let bytes = committed_bytes();
    let layout = chunks(&bytes);
    assert!(layout.len() >= 4, "{layout:?}");
    let mut cuts: BTreeSet<usize> = [0, 4, 8, 10, PREAMBLE_SIZE].into_iter().collect();
    for &(start, end, _) in &layout {
        for c in [
            start,
            start + 1,
            start + 6,
            start + CHUNK_HEADER_SIZE + 3,
            end - 2,
        ] {
            cuts.insert(c);
        }
    }
    cuts.remove(&bytes.len());
    for cut in cuts {
        let p = s.write("cut.trace", &bytes[..cut]);
        let at = format!("byte offset {cut}");
        all_commands_refuse(&s, &format!("cut at {cut}"), &p, &["truncated", &at]);
    }
}

/// SplitMix64 for seeded test data.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

#[test]
fn random_truncations_and_bit_flips_are_refused_by_every_command() {
    let seed = 0x7e55_0001;
    println!("seed {seed:#x}");
    let mut rng = Rng(seed);
    let s = Scratch::new();
    let bytes = committed_bytes();
    for _ in 0..12 {
        let cut = rng.below(bytes.len());
        let p = s.write("cut.trace", &bytes[..cut]);
        let at = format!("byte offset {cut}");
        all_commands_refuse(&s, &format!("cut at {cut}"), &p, &["truncated", &at]);
    }
    for _ in 0..12 {
        let mut b = bytes.clone();
        let (at, bit) = (
            PREAMBLE_SIZE + rng.below(bytes.len() - PREAMBLE_SIZE),
            rng.below(8),
        );
        b[at] ^= 1 << bit;
        let p = s.write("flip.trace", &b);
        // A flipped length field reads as a truncation or an oversized chunk; anything else is
        // a checksum mismatch. Each names a byte offset.
        all_commands_refuse(&s, &format!("bit {bit} of byte {at}"), &p, &["byte offset"]);
    }
}

#[test]
fn wrong_magic_version_and_empty_files_are_refused() {
    let s = Scratch::new();
    let bytes = committed_bytes();
    let mut b = bytes.clone();
    b[..8].copy_from_slice(b"PK\x03\x04zip!");
    let p = s.write("magic.trace", &b);
    all_commands_refuse(
        &s,
        "wrong magic",
        &p,
        &["not a texsim trace", "byte offset 0", "PK\\x03\\x04zip!"],
    );
    let mut b = bytes.clone();
    b[8..12].copy_from_slice(&(texsim::trace::VERSION + 1).to_le_bytes());
    let p = s.write("version.trace", &b);
    all_commands_refuse(
        &s,
        "wrong version",
        &p,
        &[
            &format!(
                "unsupported trace format version {}",
                texsim::trace::VERSION + 1
            ),
            "byte offset 8",
            "re-record",
        ],
    );
    let p = s.write("empty.trace", b"");
    all_commands_refuse(&s, "empty file", &p, &["truncated", "byte offset 0"]);
    let missing = s.input.join("no-such.trace");
    let t = missing.to_str().unwrap();
    refused(
        &s,
        "missing trace",
        &["trace", "info", t],
        &["cannot open trace", t],
    );
    refused(
        &s,
        "missing trace",
        &["replay", t, "-o", &s.out("x.png")],
        &["cannot open trace", t],
    );
    // A directory where a trace should be.
    let d = s.input.display().to_string();
    refused(&s, "directory", &["trace", "info", &d], &[&d]);
}

#[test]
fn absurd_counts_and_resolutions_are_refused() {
    let s = Scratch::new();
    let bytes = committed_bytes();
    let cases: Vec<(&str, Vec<u8>, Vec<&str>)> = vec![
        (
            "quad count 2^64 - 1",
            with_header(&bytes, |v| v["quad_count"] = Value::from(u64::MAX)),
            vec!["END chunk", "18446744073709551615"],
        ),
        (
            "primitive count 2^40",
            with_header(&bytes, |v| v["primitive_count"] = Value::from(1u64 << 40)),
            vec!["invalid trace header", "primitive count 1099511627776"],
        ),
        (
            "quad count one too small",
            with_header(&bytes, |v| v["quad_count"] = Value::from(9922)),
            vec!["more than the header's quad count 9922"],
        ),
        (
            "width 0",
            with_header(&bytes, |v| v["width"] = Value::from(0)),
            vec!["invalid trace header", "resolution 0×256", "1..=16384"],
        ),
        (
            "width 100000",
            with_header(&bytes, |v| v["width"] = Value::from(100_000)),
            vec!["resolution 100000×256"],
        ),
        (
            "width beyond u32",
            with_header(&bytes, |v| v["width"] = Value::from(1u64 << 33)),
            vec!["header JSON", "8589934592", "expected u32", "column"],
        ),
        (
            "smaller screen than the quads",
            with_header(&bytes, |v| v["height"] = Value::from(100)),
            vec!["invalid quad", "outside the 256×100 screen"],
        ),
        (
            "texture of size 0",
            with_header(&bytes, |v| v["textures"][0]["width"] = Value::from(0)),
            vec!["texture 0 (\"checker\")", "size 0×256"],
        ),
        (
            "material with a missing texture",
            with_header(&bytes, |v| v["materials"][0]["texture"] = Value::from(7)),
            vec!["material 0 (\"ground\") uses texture 7"],
        ),
        (
            "unknown texture kind",
            with_header(&bytes, |v| {
                v["textures"][0]["source"]["kind"] = Value::from("noise")
            }),
            vec!["header JSON", "noise"],
        ),
    ];
    for (what, b, needles) in &cases {
        let p = s.write("absurd.trace", b);
        let e = info_refuses(&s, what, &p, needles);
        println!("{what}: {}", e.trim_end());
    }
    // A chunk whose item count is absurd behind a valid checksum.
    let mut b = bytes.clone();
    let (qs, qe, tag) = chunks(&bytes)[2];
    assert_eq!(&tag, b"QUAD");
    b[qs + 8..qs + 12].copy_from_slice(&u32::MAX.to_le_bytes());
    fix_crc(&mut b, qs, qe);
    let p = s.write("count.trace", &b);
    all_commands_refuse(
        &s,
        "QUAD count 2^32 - 1",
        &p,
        &[
            "chunk 2 (tag \"QUAD\")",
            "item count 4294967295",
            &format!("byte offset {qs}"),
        ],
    );
    // A chunk length of 4 GiB (not allocated: refused before reading).
    let mut b = bytes.clone();
    b[qs + 4..qs + 8].copy_from_slice(&u32::MAX.to_le_bytes());
    let p = s.write("length.trace", &b);
    all_commands_refuse(
        &s,
        "QUAD length 2^32 - 1",
        &p,
        &["payload length 4294967295 exceeds the limit"],
    );
}

#[test]
fn non_finite_vertex_data_is_refused() {
    let s = Scratch::new();
    let bytes = committed_bytes();
    let (ps, pe, tag) = chunks(&bytes)[1];
    assert_eq!(&tag, b"PRIM");
    // Record 0 starts after the chunk header; vertex v at 2 + 24·v; clip x y z w then u v.
    let rec = ps + CHUNK_HEADER_SIZE;
    for (what, field, value, needle) in [
        (
            "NaN clip x",
            2,
            f32::NAN,
            "vertex 0 clip x is not finite (NaN)",
        ),
        (
            "infinite v",
            2 + 24 + 20,
            f32::INFINITY,
            "vertex 1 v is not finite (inf)",
        ),
        (
            "negative infinite w",
            2 + 48 + 12,
            f32::NEG_INFINITY,
            "vertex 2 clip w is not finite",
        ),
        ("zero w", 2 + 12, 0.0, "vertex 0 has clip w = 0"),
        ("negative w", 2 + 12, -1.0, "vertex 0 has clip w = -1"),
    ] {
        let mut b = bytes.clone();
        b[rec + field..rec + field + 4].copy_from_slice(&value.to_le_bytes());
        fix_crc(&mut b, ps, pe);
        let p = s.write("nan.trace", &b);
        let at = format!("invalid primitive 0 (chunk 1, item 0 of the chunk, byte offset {rec})");
        all_commands_refuse(&s, what, &p, &[&at, needle]);
    }
}

#[test]
fn stale_textures_are_refused_by_replay_and_compare() {
    let s = Scratch::new();
    let bytes = committed_bytes();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        (
            "content hash + 1",
            with_header(&bytes, |v| {
                let h = v["textures"][0]["content_hash"].as_u64().unwrap();
                v["textures"][0]["content_hash"] = Value::from(h.wrapping_add(1));
            }),
        ),
        (
            "generator changed",
            with_header(&bytes, |v| {
                v["textures"][0]["source"]["squares"] = Value::from(4)
            }),
        ),
        (
            "size changed",
            with_header(&bytes, |v| v["textures"][0]["width"] = Value::from(128)),
        ),
    ];
    for (what, b) in &cases {
        let p = s.write("stale.trace", b);
        let t = p.to_str().unwrap();
        replay_and_compare_refuse(
            &s,
            what,
            t,
            &["--model", "d3d11"],
            &["texture 0 (`checker`) is stale", "re-record", t],
        );
    }
    // A texture file that changed or vanished after recording.
    let png = s.input.join("tex.png");
    image::RgbaImage::from_fn(8, 8, |x, y| {
        image::Rgba([(x * 30) as u8, (y * 30) as u8, 7, 255])
    })
    .save(&png)
    .unwrap();
    let scene = s.write(
        "file.toml",
        scene_with(
            "kind = \"checker\"\nsize = [256, 256]\nsquares = 8\ncolors = [[0, 0, 0, 255], [255, 255, 255, 255]]",
            "kind = \"file\"\npath = \"tex.png\"",
        )
        .replace("width = 256", "width = 32")
        .replace("height = 256", "height = 32"),
    );
    let trace = s.input.join("file.trace");
    let r = texsim(&[
        "record",
        scene.to_str().unwrap(),
        "-o",
        trace.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    image::RgbaImage::from_pixel(8, 8, image::Rgba([1, 2, 3, 255]))
        .save(&png)
        .unwrap();
    let t = trace.to_str().unwrap();
    replay_and_compare_refuse(
        &s,
        "texture file changed",
        t,
        &["--model", "d3d11"],
        &["stale", "`checker`"],
    );
    std::fs::remove_file(&png).unwrap();
    replay_and_compare_refuse(
        &s,
        "texture file removed",
        t,
        &["--model", "d3d11"],
        &["texture 0 (`checker`)", "tex.png"],
    );
    // A shaded material naming a bump map the header does not have.
    let b = with_header(&bytes, |v| {
        v["effects"]["shading"] = Value::Bool(true);
        v["materials"][0]["shading"] = serde_json::json!({
            "bump": 3,
            "bump_wrap_u": "repeat",
            "bump_wrap_v": "repeat",
            "frame": "natural",
            "main_direction": [0.0, 1.0, 0.0],
            "lighting": {
                "ambient": [1.0, 1.0, 1.0],
                "light": [0.0, 0.0, 0.0],
                "light_dir": [0.0, 1.0, 0.0],
                "reflectance": [0.0, 0.0, 0.0]
            }
        });
    });
    let p = s.write("bump.trace", &b);
    replay_and_compare_refuse(
        &s,
        "missing bump map",
        p.to_str().unwrap(),
        &["--model", "d3d11"],
        &["uses bump map 3, but there are only 0"],
    );
    // Shading geometry announced but the primitive records are the short ones.
    let b = with_header(&bytes, |v| v["effects"]["shading"] = Value::Bool(true));
    let p = s.write("short.trace", &b);
    replay_and_compare_refuse(
        &s,
        "records without geometry",
        p.to_str().unwrap(),
        &["--model", "d3d11"],
        &["chunk"],
    );
}

#[test]
fn record_refuses_an_output_it_cannot_write_and_leaves_nothing() {
    let s = Scratch::new();
    // The output path is an existing directory.
    let target = s.out.join("dir.trace");
    std::fs::create_dir(&target).unwrap();
    let r = texsim(&["record", "checker-plane", "-o", target.to_str().unwrap()]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(!r.stderr.contains("panicked"), "{}", r.stderr);
    assert!(r.stderr.contains("dir.trace"), "{}", r.stderr);
    assert_eq!(
        listing(&s.out),
        ["dir.trace".to_string()].into_iter().collect()
    );
    assert!(listing(&target).is_empty());
}

// ---------------------------------------------------------------------------------------------
// Widths at their minimum and maximum (hard case 24).

fn probe_bits(max_probes: u32) -> u32 {
    32 - (max_probes - 1).leading_zeros()
}

/// The d3d11 preset with every format set by `rule(key, format) -> (int_bits, frac_bits)` and
/// the units by `units(key, unit)`.
fn every_format(
    base: &ModelConfig,
    rule: &dyn Fn(&str, &Value) -> (u32, u32),
    units: &dyn Fn(&str, &mut Value),
) -> ModelConfig {
    fn walk(
        path: &str,
        v: &mut Value,
        rule: &dyn Fn(&str, &Value) -> (u32, u32),
        units: &dyn Fn(&str, &mut Value),
    ) {
        // The effect stages have their own range limits and their own extreme-width test.
        if path.starts_with("effects") {
            return;
        }
        if let Value::Object(m) = v {
            if m.contains_key("int_bits") && m.contains_key("frac_bits") {
                let (i, f) = rule(path, v);
                v["int_bits"] = Value::from(i);
                v["frac_bits"] = Value::from(f);
                return;
            }
            if m.contains_key("lut_bits") {
                units(path, v);
                return;
            }
            for (k, x) in m.iter_mut() {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                walk(&p, x, rule, units);
            }
        }
    }
    let mut v = serde_json::to_value(base).unwrap();
    walk("", &mut v, rule, units);
    let m: ModelConfig = serde_json::from_value(v).unwrap();
    if let Err(e) = m.validate() {
        panic!("{}: {e}", m.name);
    }
    m
}

/// The smallest legal integer part of each format.
fn min_int(key: &str, probes: u32) -> u32 {
    match key {
        "setup.screen_xy" => 2,
        "sampler.color" => 8,
        "lod.lambda" => 1,
        "filter.accum" => 8 + probe_bits(probes),
        _ => 0,
    }
}

/// (name, model, must report saturations, must draw every fragment of the trace).
fn extreme_models() -> Vec<(String, ModelConfig, bool, bool)> {
    let base = preset("d3d11").unwrap();
    let probes = base.filter.max_probes;
    let min_units = |key: &str, u: &mut Value| {
        u["lut_bits"] = Value::from(1);
        if key.ends_with("recip") {
            u["newton_steps"] = Value::from(0);
            u["work_frac_bits"] = Value::from(3);
        } else {
            u["out_frac_bits"] = Value::from(1);
            u["interpolate"] = Value::Bool(false);
        }
    };
    let max_units = |key: &str, u: &mut Value| {
        u["lut_bits"] = Value::from(16);
        if key.ends_with("recip") {
            u["newton_steps"] = Value::from(4);
            u["work_frac_bits"] = Value::from(60);
        } else {
            u["out_frac_bits"] = Value::from(40);
            u["interpolate"] = Value::Bool(true);
        }
    };
    let minimum = every_format(&base, &|k, _| (min_int(k, probes), 1), &min_units);
    // Setup and interpolation as in the preset (so that every fragment reaches the texture
    // stages), everything in texture space at its minimum.
    let texture_space = |k: &str| {
        ["lod.", "sampler.", "filter."]
            .iter()
            .any(|p| k.starts_with(p))
    };
    let minimum_texture_space = every_format(
        &base,
        &|k, f| {
            if texture_space(k) {
                (min_int(k, probes), 1)
            } else {
                let g = |n: &str| f[n].as_u64().unwrap() as u32;
                (g("int_bits"), g("frac_bits"))
            }
        },
        &|k, u| {
            if texture_space(k) {
                min_units(k, u)
            }
        },
    );
    // All 62 bits in the fraction (λ: at most 30).
    let max_frac = every_format(
        &base,
        &|k, _| {
            let i = min_int(k, probes).max(if k == "lod.lambda" { 32 } else { 0 });
            (i, 62 - i)
        },
        &max_units,
    );
    // All 62 bits in the integer part, one fraction bit.
    let max_int = every_format(&base, &|_, _| (61, 1), &max_units);
    // The preset's integer bits, the rest of the 62 in the fraction.
    let max_balanced = every_format(
        &base,
        &|k, f| {
            let i = f["int_bits"].as_u64().unwrap() as u32;
            let i = i.max(if k == "lod.lambda" { 32 } else { 0 });
            (i, 62 - i)
        },
        &max_units,
    );
    vec![
        ("minimum".into(), minimum, true, false),
        (
            "minimum-texture-space".into(),
            minimum_texture_space,
            true,
            true,
        ),
        ("max-fraction".into(), max_frac, false, false),
        ("max-integer".into(), max_int, false, false),
        ("max-balanced".into(), max_balanced, false, true),
    ]
}

#[test]
fn widths_at_minimum_and_maximum_replay_and_report_saturations() {
    let s = Scratch::new();
    let trace = checker_trace();
    let trace = trace.to_str().unwrap();
    for (name, model, must_saturate, all_fragments) in extreme_models() {
        let file = s.write(&format!("{name}.toml"), toml::to_string(&model).unwrap());
        for filter in ["trilinear", "footprint"] {
            let (img, stats) = (
                s.out(&format!("{name}-{filter}.png")),
                s.out(&format!("{name}-{filter}.json")),
            );
            let r = texsim(&[
                "replay",
                trace,
                "--model",
                file.to_str().unwrap(),
                "--filter",
                filter,
                "-o",
                &img,
                "--stats",
                &stats,
            ]);
            let ctx = format!(
                "{name} {filter}\nstdout: {}\nstderr: {}",
                r.stdout, r.stderr
            );
            assert!(!r.stderr.contains("panicked"), "{ctx}");
            assert_eq!(r.code, Some(0), "{ctx}");
            let v: Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
            let sats = v["counters"]["saturations"].as_object().unwrap();
            let frags = &v["counters"]["output"]["fragments"];
            println!("{name} {filter}: {frags} fragments, saturations {sats:?}");
            if all_fragments {
                assert_eq!(*frags, Value::from(39168), "{ctx}");
            }
            if must_saturate {
                assert!(!sats.is_empty(), "{ctx}");
                assert!(
                    r.stdout.contains("saturations:") && !r.stdout.contains("saturations: none"),
                    "{ctx}"
                );
            }
        }
        // And compare explains every mismatch even there (exit 0), without a panic.
        let r = texsim(&["compare", trace, "--model", file.to_str().unwrap()]);
        let fin = r
            .stdout
            .lines()
            .find(|l| l.contains("final colour"))
            .unwrap_or("");
        println!("{name} compare (exit {:?}): {}", r.code, fin.trim());
        assert!(
            !r.stderr.contains("panicked"),
            "{name} compare: {}",
            r.stderr
        );
        assert!(r.code == Some(0), "{name} compare: {}", r.stderr);
    }
}

// ---------------------------------------------------------------------------------------------
// The mutation command.

#[test]
fn thousands_of_mutated_traces_cause_no_panic() {
    use texsim::commands::fuzz::{fuzz_trace, FuzzOptions};
    let seed = 0x00c0_ffee;
    println!("seed {seed}");
    let opts = FuzzOptions {
        count: 4000,
        seed,
        model: preset("d3d11").unwrap(),
    };
    let r = fuzz_trace(&crate::common::repo().join("traces/puzzle.trace"), &opts).unwrap();
    println!("{}", r.render());
    assert!(r.panics.is_empty(), "{}", r.render());
    assert_eq!(
        r.refused_total() + r.accepted_identical + r.accepted_different + r.panics.len() as u64,
        4000
    );
    // The mutants reach every part: checksums, structure, the semantic rules behind a valid
    // checksum, the texture hashes, and full replays of valid variants.
    for kind in [
        "ChecksumMismatch",
        "Truncated",
        "HeaderJson",
        "InvalidQuad",
        "InvalidPrimitive",
    ] {
        assert!(
            r.refused.get(kind).copied().unwrap_or(0) > 0,
            "no {kind}\n{}",
            r.render()
        );
    }
    assert!(r.replayed > 10, "{}", r.render());
    assert!(
        r.refused_at_replay.contains_key("stale texture"),
        "{}",
        r.render()
    );
}

#[test]
fn fuzz_trace_command_prints_its_seed_and_counts() {
    let r = texsim(&[
        "fuzz-trace",
        crate::common::repo()
            .join("traces/checker-plane.trace")
            .to_str()
            .unwrap(),
        "--count",
        "300",
        "--seed",
        "42",
    ]);
    assert_eq!(r.code, Some(0), "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("300 mutants, seed 42"), "{}", r.stdout);
    assert!(r.stdout.contains("panics: 0"), "{}", r.stdout);
    // The same seed gives the same counts.
    let again = texsim(&[
        "fuzz-trace",
        crate::common::repo()
            .join("traces/checker-plane.trace")
            .to_str()
            .unwrap(),
        "--count",
        "300",
        "--seed",
        "42",
    ]);
    let strip = |s: &str| {
        s.lines()
            .filter(|l| !l.contains("wall time"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&r.stdout), strip(&again.stdout));
    // A broken input is an error, not a fuzz run.
    let s = Scratch::new();
    let bad = s.write("bad.trace", b"TEXSIMTR");
    refused(
        &s,
        "fuzz a broken trace",
        &["fuzz-trace", bad.to_str().unwrap(), "--count", "10"],
        &["must be valid", "truncated"],
    );
}
