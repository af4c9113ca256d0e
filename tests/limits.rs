//! The resource budget (`src/limits.rs`, `docs/hostile-input.md` "Resource limits"): every
//! documented maximum, one at a time, either runs within the cap below or is refused up front
//! with a message naming the input, the limit and the `--limit` key; never an abort, never a
//! hang. Each command runs in a child process under `prlimit --as` (2 GiB of address space) with
//! a deadline.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::common::{listing, reflective_plane_scene, trace_path, Run, Scratch};
use crate::hostile::{committed_bytes, scene_with, with_header};

/// The memory cap of every command here.
const CAP_BYTES: u64 = 2 << 30;
/// The time cap of every command here.
const DEADLINE: Duration = Duration::from_secs(90);

/// Run texsim under the memory cap; fail on the deadline.
fn capped(args: &[&str]) -> Run {
    let mut child = Command::new("prlimit")
        .arg(format!("--as={CAP_BYTES}"))
        .arg("--")
        .arg(env!("CARGO_BIN_EXE_texsim"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("prlimit runs");
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > DEADLINE {
            let _ = child.kill();
            panic!("texsim {} did not finish in {DEADLINE:?}", args.join(" "));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let o = child.wait_with_output().unwrap();
    Run {
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// Refused under the cap: status 2, no panic, the needles, the `--limit` key if given, fast.
fn refused_up_front(what: &str, args: &[&str], needles: &[&str]) {
    let start = Instant::now();
    let r = capped(args);
    let ctx = format!("{what}: texsim {}\n{}", args.join(" "), r.stderr);
    assert_eq!(r.code, Some(2), "{ctx}");
    assert!(
        !r.stderr.contains("panicked") && r.stderr.starts_with("error: "),
        "{ctx}"
    );
    for n in needles {
        assert!(r.stderr.contains(n), "lacks {n:?}: {ctx}");
    }
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "{ctx}: took {:?}",
        start.elapsed()
    );
}

/// Runs under the cap: status 0.
fn runs(what: &str, args: &[&str]) -> Run {
    let r = capped(args);
    assert_eq!(
        r.code,
        Some(0),
        "{what}: texsim {}\n{}",
        args.join(" "),
        r.stderr
    );
    r
}

/// checker-plane's texture block.
const CHECKER_BLOCK: &str = "kind = \"checker\"\nsize = [256, 256]\nsquares = 8\ncolors = [[0, 0, 0, 255], [255, 255, 255, 255]]";

fn checker_texture(size: &str) -> String {
    scene_with("size = [256, 256]", &format!("size = {size}"))
}

#[test]
fn output_texture_and_bump_maxima_run_or_are_refused_up_front() {
    let s = Scratch::new();
    let out = s.out("t.trace");
    let rec = |name: &str, text: &str| s.write(name, text).display().to_string();
    // The output side at its maximum, one side at a time.
    let wide = rec(
        "wide.toml",
        &scene_with("width = 256", "width = 8192").replace("height = 256", "height = 16"),
    );
    runs("width 8192", &["record", &wide, "-o", &out]);
    let tall = rec(
        "tall.toml",
        &scene_with("width = 256", "width = 16").replace("height = 256", "height = 8192"),
    );
    runs("height 8192", &["record", &tall, "-o", &out]);
    // A generated texture at the side limit and within the map budget (16384 × 8192, 1 GiB
    // estimated); 16384² is over it.
    let big = rec("big.toml", &checker_texture("[16384, 8192]"));
    runs("texture 16384 × 8192", &["record", &big, "-o", &out]);
    runs(
        "replay of it",
        &["replay", &out, "--no-timing", "-o", &s.out("x.png")],
    );
    let over = rec("over.toml", &checker_texture("[16384, 16384]"));
    refused_up_front(
        "texture over the map budget",
        &["record", &over, "-o", &out],
        &[
            "texture \"checker\"",
            "limit of 1342177280",
            "--limit map-bytes=N",
        ],
    );
    // A valid 12000² RGBA PNG (576 MB of texels; once refused by the image decoder's own limit
    // as "Memory limit exceeded") is decoded and recorded.
    let png = s.input.join("big.png");
    write_constant_png(&png, 12000, 12000);
    let file = rec(
        "file.toml",
        &scene_with(CHECKER_BLOCK, "kind = \"file\"\npath = \"big.png\""),
    );
    runs("12000² PNG", &["record", &file, "-o", &out]);
    std::fs::remove_file(&png).unwrap();
    // A bump map of 2048² (the largest square one within the budget) compares; 4096² is over.
    let moon = |side: u32| MOON_LAKE.replacen("size = 256\n", &format!("size = {side}\n"), 1);
    let bump = rec("bump.toml", &moon(2048));
    runs("bump map 2048²", &["record", &bump, "-o", &out]);
    runs("compare of it", &["compare", &out]);
    let bump = rec("bump2.toml", &moon(4096));
    refused_up_front(
        "bump map 4096²",
        &["record", &bump, "-o", &out],
        &["bump map \"", "--limit map-bytes=N"],
    );
    assert!(listing(&s.out)
        .iter()
        .all(|n| !n.starts_with(".texsim-tmp")));
}

#[test]
fn geometry_generator_and_environment_maxima_run_or_are_refused_up_front() {
    let s = Scratch::new();
    let out = s.out("t.trace");
    let rec = |name: &str, text: &str| s.write(name, text).display().to_string();
    // A sphere at its documented maxima: 33 M triangles, refused before one is made (it once
    // asked for 11.5 GB); at the triangle budget it records.
    let sphere = |segments: u32, rings: u32| {
        CHECKER_SPHERE
            .replace("SEGMENTS", &segments.to_string())
            .replace("RINGS", &rings.to_string())
    };
    let huge = rec("huge.toml", &sphere(4096, 4096));
    refused_up_front(
        "sphere 4096 × 4096",
        &["record", &huge, "-o", &out],
        &["objects[0] (line", "33554432", "--limit triangles=N"],
    );
    refused_up_front(
        "truth of it",
        &["truth", &huge, "-o", &s.out("t.exr")],
        &["--limit triangles=N"],
    );
    let budget = rec("budget.toml", &sphere(1024, 512));
    runs(
        "sphere 1024 × 512 (the budget, 2^20)",
        &["record", &budget, "-o", &out],
    );
    // A waves texture at its maximum side with 3,000 waves (about 30 minutes of work before):
    // the map budget refuses it, and within that budget the work budget does.
    let waves = |size: u32, n: usize| {
        let list = (1..=n)
            .map(|k| format!("[{k}, {}, 1]", k % 7))
            .collect::<Vec<_>>()
            .join(", ");
        scene_with(
            CHECKER_BLOCK,
            &format!("kind = \"waves\"\nsize = {size}\nwaves = [{list}]"),
        )
    };
    let w1 = rec("w1.toml", &waves(16384, 3000));
    refused_up_front(
        "waves 16384² × 3000",
        &["record", &w1, "-o", &out],
        &["--limit map-bytes=N"],
    );
    let w2 = rec("w2.toml", &waves(4096, 3000));
    refused_up_front(
        "waves 4096² × 3000",
        &["record", &w2, "-o", &out],
        &["3000 waves", "--limit generator-work=N"],
    );
    let w3 = rec("w3.toml", &waves(4096, 64));
    runs(
        "waves at the work budget (4096² × 64 = 2^30)",
        &["record", &w3, "-o", &out],
    );
    // An environment of 4096 × 2048 records and replays (the fixed-point maps are made at
    // replay: about 75 bytes a texel); 8192 × 4096 is over the budget.
    let env = rec("env.toml", &moon_sky("[4096, 2048]"));
    runs("environment 4096 × 2048", &["record", &env, "-o", &out]);
    runs(
        "replay of it",
        &["replay", &out, "--no-timing", "-o", &s.out("x.png")],
    );
    let env = rec("env2.toml", &moon_sky("[8192, 4096]"));
    refused_up_front(
        "environment 8192 × 4096",
        &["record", &env, "-o", &out],
        &["environment (moon-sky 8192x4096)", "--limit map-bytes=N"],
    );
    assert!(listing(&s.out)
        .iter()
        .all(|n| !n.starts_with(".texsim-tmp")));
}

const MOON_LAKE: &str = include_str!("../traces/scenes/moon-lake.toml");

/// A `w`×`h` RGBA8 PNG of one colour, quickly compressed.
fn write_constant_png(path: &Path, w: u32, h: u32) {
    use image::ImageEncoder;
    let pixels = vec![128u8; w as usize * h as usize * 4];
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    image::codecs::png::PngEncoder::new_with_quality(
        file,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::NoFilter,
    )
    .write_image(&pixels, w, h, image::ExtendedColorType::Rgba8)
    .unwrap();
}

/// checker-plane's texture on a sphere of SEGMENTS × RINGS.
const CHECKER_SPHERE: &str = r#"
name = "sphere"
[output]
width = 64
height = 64
[camera]
position = [0.0, 0.0, 3.0]
look_at = [0.0, 0.0, 0.0]
fov_y_deg = 60.0
near = 0.1
[[textures]]
name = "c"
kind = "checker"
size = [64, 64]
squares = 8
colors = [[0, 0, 0, 255], [255, 255, 255, 255]]
[[materials]]
name = "m"
texture = "c"
[[objects]]
kind = "sphere"
material = "m"
center = [0.0, 0.0, 0.0]
radius = 1.0
axis = [0.0, 1.0, 0.0]
start = [1.0, 0.0, 0.0]
segments = SEGMENTS
rings = RINGS
"#;

/// A reflective plane under a moon sky of `size`.
fn moon_sky(size: &str) -> String {
    reflective_plane_scene(&format!(
        "[environment]\nkind = \"moon-sky\"\nsize = {size}\nzenith = [0.0, 0.0, 0.1]\nhorizon = [0.1, 0.1, 0.2]\nground = [0.0, 0.0, 0.0]\nmoon = [5.0, 5.0, 4.0]\nmoon_center = [100, 50]\nmoon_radius = 8"
    ))
}

#[test]
fn header_maxima_are_refused_before_anything_is_made() {
    let s = Scratch::new();
    let img = s.out("x.png");
    // Eight unused 16384² textures declared by a 2.5 kB header (8 GB if made).
    let b = with_header(&committed_bytes(), |v| {
        let t = v["textures"][0].clone();
        for k in 0..8 {
            let mut big = t.clone();
            big["name"] = Value::from(format!("big{k}"));
            big["width"] = Value::from(16384);
            big["height"] = Value::from(16384);
            big["source"]["size"] = serde_json::json!([16384, 16384]);
            v["textures"].as_array_mut().unwrap().push(big);
        }
    });
    assert!(b.len() < 100_000);
    let p = s.write("eight.trace", &b);
    let t = p.to_str().unwrap();
    for args in [
        vec!["trace", "info", t],
        vec!["replay", t, "-o", &img],
        vec!["compare", t],
    ] {
        refused_up_front(
            "eight 16384² textures",
            &args,
            &["texture 1 (`big0`) of the header", "--limit map-bytes=N"],
        );
    }
    // A 16384² environment (3.1 GB, 35 s to build before it was found stale).
    let moon = std::fs::read(trace_path("moon-lake")).unwrap();
    let b = with_header(&moon, |v| {
        v["environment"]["width"] = Value::from(16384);
        v["environment"]["height"] = Value::from(16384);
        v["environment"]["source"]["size"] = serde_json::json!([16384, 16384]);
    });
    let p = s.write("env.trace", &b);
    refused_up_front(
        "16384² environment",
        &["replay", p.to_str().unwrap(), "-o", &img],
        &["environment map of the header", "--limit map-bytes=N"],
    );
    // Within the budget but stale: refused by its size before it is made.
    let b = with_header(&moon, |v| {
        v["environment"]["source"]["size"] = serde_json::json!([4096, 4096])
    });
    let p = s.write("stale.trace", &b);
    refused_up_front(
        "stale 4096² environment",
        &["replay", p.to_str().unwrap(), "-o", &img],
        &["the environment map is stale: it is now 4096x4096"],
    );
    // The trace resolution at its format maximum: 16384 × 256 replays, 16384² is refused.
    let b = with_header(&committed_bytes(), |v| v["width"] = Value::from(16384));
    let p = s.write("wide.trace", &b);
    runs(
        "16384 × 256 trace",
        &["replay", p.to_str().unwrap(), "-o", &img],
    );
    std::fs::remove_file(s.out.join("x.png")).unwrap();
    let b = with_header(&committed_bytes(), |v| {
        v["width"] = Value::from(16384);
        v["height"] = Value::from(16384);
    });
    let p = s.write("huge.trace", &b);
    refused_up_front(
        "16384² trace",
        &["compare", p.to_str().unwrap()],
        &["16384×16384", "--limit pixels=N"],
    );
    // A texture file of 16384² (2 GiB estimated): refused by the map budget from its header
    // alone (the file holds nothing else).
    let png = s.input.join("big.png");
    write_png_header(&png, 16384, 16384);
    let scene = s.write(
        "file.toml",
        scene_with(CHECKER_BLOCK, "kind = \"file\"\npath = \"big.png\""),
    );
    refused_up_front(
        "16384² PNG",
        &["record", scene.to_str().unwrap(), "-o", &s.out("t.trace")],
        &["16384×16384", "--limit map-bytes=N"],
    );
    assert!(listing(&s.out).is_empty(), "{:?}", listing(&s.out));
}

/// The signature and IHDR chunk of a PNG of `w`×`h` RGBA8 (no pixel data): what a reader sees
/// of a large file before it decodes.
fn write_png_header(path: &Path, w: u32, h: u32) {
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 6, 0, 0, 0]);
    let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
    bytes.extend_from_slice(&13u32.to_be_bytes());
    bytes.extend_from_slice(&ihdr);
    bytes.extend_from_slice(&crc32fast::hash(&ihdr).to_be_bytes());
    // An empty IDAT ends the header part a reader parses for the size.
    bytes.extend_from_slice(&0u32.to_be_bytes());
    bytes.extend_from_slice(b"IDAT");
    bytes.extend_from_slice(&crc32fast::hash(b"IDAT").to_be_bytes());
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn files_are_refused_by_type_and_size_before_they_are_read() {
    let s = Scratch::new();
    let checker = trace_path("checker-plane");
    let t = checker.to_str().unwrap();
    let img = s.out("x.png");
    refused_up_front(
        "-m /dev/zero",
        &["replay", t, "-m", "/dev/zero", "-o", &img],
        &[
            "model file /dev/zero",
            "a character device, not a regular file",
        ],
    );
    refused_up_front(
        "scene /dev/zero",
        &["record", "/dev/zero", "-o", &s.out("t.trace")],
        &["scene file /dev/zero", "character device"],
    );
    let grid = s.write(
        "g.toml",
        "base = \"/dev/zero\"\n[values]\n\"filter.kind\" = [\"trilinear\"]\n",
    );
    refused_up_front(
        "grid base /dev/zero",
        &[
            "sweep",
            t,
            "--grid",
            grid.to_str().unwrap(),
            "-o",
            &s.out("r.csv"),
        ],
        &["/dev/zero", "character device"],
    );
    // A FIFO as trace, model or texture blocks nothing.
    let fifo = s.input.join("fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let f = fifo.to_str().unwrap();
    refused_up_front("FIFO trace", &["replay", f, "-o", &img], &["FIFO or pipe"]);
    refused_up_front("FIFO trace info", &["trace", "info", f], &["FIFO or pipe"]);
    refused_up_front(
        "FIFO model",
        &["replay", t, "-m", f, "-o", &img],
        &["FIFO or pipe"],
    );
    let scene = s.write(
        "fifo.toml",
        scene_with(CHECKER_BLOCK, "kind = \"file\"\npath = \"fifo\""),
    );
    refused_up_front(
        "FIFO texture",
        &["record", scene.to_str().unwrap(), "-o", &s.out("t.trace")],
        &["texture \"checker\"", "FIFO or pipe"],
    );
    // A model file beyond the size cap (16 MiB) is not read to its end.
    let big = s.input.join("big.toml");
    let mut text = include_str!("../models/presets/d3d11.toml").to_string();
    text.push_str(&"#".repeat(17 << 20));
    std::fs::write(&big, text).unwrap();
    refused_up_front(
        "17 MiB model file",
        &["replay", t, "-m", big.to_str().unwrap(), "-o", &img],
        &[
            "larger than the limit of 16777216 bytes",
            "--limit file-bytes=N",
        ],
    );
    assert!(listing(&s.out).is_empty(), "{:?}", listing(&s.out));
}

#[test]
fn threads_and_grid_products_are_bounded_before_the_work() {
    let s = Scratch::new();
    let puzzle = trace_path("puzzle");
    let t = puzzle.to_str().unwrap();
    refused_up_front(
        "--threads 5000",
        &["replay", t, "--threads", "5000", "-o", &s.out("x.png")],
        &["--threads 5000", "limit of 256", "--limit threads=N"],
    );
    runs(
        "--threads 256",
        &[
            "replay",
            t,
            "--no-timing",
            "--threads",
            "256",
            "-o",
            &s.out("x.png"),
        ],
    );
    // 729 M combinations: refused up front whole; a shard enumerates only its own runs.
    let keys = [
        "setup.vertex_q",
        "setup.screen_xy",
        "setup.attr_q",
        "interp.q",
        "interp.uv",
        "lod.deriv_texels",
        "lod.deriv_sq",
        "lod.lambda",
        "sampler.texel_coord",
    ];
    let mut grid = String::from("base = \"d3d11\"\n[values]\n");
    for (i, k) in keys.iter().enumerate() {
        let n = if i < 3 { 9 } else { 10 };
        let values: Vec<String> = (0..n).map(|v| (10 + v).to_string()).collect();
        grid.push_str(&format!("\"{k}.frac_bits\" = [{}]\n", values.join(", ")));
    }
    let g = s.write("big.toml", grid);
    let g = g.to_str().unwrap();
    let csv = s.out("r.csv");
    refused_up_front(
        "729 M combinations",
        &["sweep", t, "--grid", g, "-o", &csv, "--no-truth"],
        &["729000000", "--limit sweep-runs=N", "--shard"],
    );
    let r = runs(
        "shard 0/100000000",
        &[
            "sweep",
            t,
            "--grid",
            g,
            "-o",
            &csv,
            "--no-truth",
            "--no-plots",
            "--shard",
            "0/100000000",
        ],
    );
    assert!(r.stdout.contains("729000000 runs"), "{}", r.stdout);
    let f: Value = serde_json::from_slice(&std::fs::read(s.out.join("r.json")).unwrap()).unwrap();
    assert_eq!(f["runs_in_grid"], 729_000_000);
    let n = f["rows"].as_array().unwrap().len() + f["skipped"].as_array().unwrap().len();
    assert_eq!(n, 8, "runs 0, 10^8, …, 7·10^8");
}
