//! Issue 19, "nothing lost, nothing hangs": each reproduction of the issue as a test. Sweeps
//! keyed by content, outputs all or nothing, only regular files replaced, temporaries removed on
//! SIGINT/SIGTERM, a closed stdout, messages that say where, escaped header strings, and traces
//! of built-in scenes that do not depend on the checkout. The resource limits are in
//! tests/limits.rs.

use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use texsim::commands::sweep::{sweep, Row, SweepOptions};

use crate::common::{
    listing, reflective_plane_scene, repo, texsim, texsim_command, trace_path, Scratch,
};
use crate::hostile::{committed_bytes, refused, scene_with, with_header};

const TWO_FILTERS: &str =
    "base = \"d3d11\"\n[values]\n\"filter.kind\" = [\"trilinear\", \"footprint\"]\n";

fn sweep_opts(traces: Vec<PathBuf>, grid: &Path, out: &Path, truth: bool) -> SweepOptions {
    let mut o = SweepOptions::new(traces, grid.to_path_buf(), out.to_path_buf());
    o.plots = false;
    o.truth = truth;
    o
}

/// The rows without their wall times, as JSON (quality columns may be NaN, which `==` on a
/// `Row` never accepts).
fn no_wall(rows: &[Row]) -> String {
    let rows: Vec<Row> = rows.iter().map(Row::without_wall_time).collect();
    serde_json::to_string(&rows).unwrap()
}

// ---------------------------------------------------------------------------------------------
// 1, 2: sweeps keyed by content.

#[test]
fn a_sweep_reruns_a_trace_whose_content_changed() {
    let s = Scratch::new();
    let t = s.input.join("t.trace");
    std::fs::copy(trace_path("checker-plane"), &t).unwrap();
    let grid = s.write("g.toml", TWO_FILTERS);
    let out = s.out.join("r.csv");
    let first = sweep(&sweep_opts(vec![t.clone()], &grid, &out, false)).unwrap();
    assert!(first.rows.iter().all(|r| r.scene == "checker-plane"));
    // The same path, another trace: the journal's rows are not reused, and the sweep says so.
    std::fs::copy(trace_path("rotated-plane"), &t).unwrap();
    let again = sweep(&sweep_opts(vec![t.clone()], &grid, &out, false)).unwrap();
    assert_eq!((again.ran, again.resumed, again.stale), (2, 0, 2));
    assert!(again.rows.iter().all(|r| r.scene == "rotated-plane"));
    let mut fresh = sweep_opts(vec![t.clone()], &grid, &s.out.join("fresh.csv"), false);
    fresh.fresh = true;
    assert_eq!(no_wall(&again.rows), no_wall(&sweep(&fresh).unwrap().rows));
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(
        !csv.contains("checker-plane") && csv.contains("rotated-plane"),
        "{csv}"
    );
    // Unchanged content resumes, whatever it is called.
    let third = sweep(&sweep_opts(vec![t], &grid, &out, false)).unwrap();
    assert_eq!((third.ran, third.resumed, third.stale), (0, 2, 0));
}

#[test]
fn a_sweep_scores_against_the_scene_the_trace_was_recorded_from() {
    let s = Scratch::new();
    // checker-plane with only its camera moved, recorded beside its own scene file.
    let scene = s.write(
        "checker-plane.toml",
        scene_with("position = [0.0, 1.0, 0.0]", "position = [0.0, 1.5, 0.0]"),
    );
    let t = s.input.join("c.trace");
    let r = texsim(&["record", scene.to_str().unwrap(), "-o", t.to_str().unwrap()]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let grid = s.write("g.toml", TWO_FILTERS);
    let swept = sweep(&sweep_opts(
        vec![t.clone()],
        &grid,
        &s.out.join("r.csv"),
        true,
    ))
    .unwrap();
    // Its own truth, through `truth` and `replay --truth`.
    let (exr, stats) = (s.input.join("t.exr"), s.input.join("s.json"));
    let r = texsim(&[
        "truth",
        scene.to_str().unwrap(),
        "-o",
        exr.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let r = texsim(&[
        "replay",
        t.to_str().unwrap(),
        "--no-timing",
        "-o",
        s.input.join("x.png").to_str().unwrap(),
        "--truth",
        exr.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let v: Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    let own = v["quality"]["whole"]["psnr_db"].as_f64().unwrap();
    let row = &swept.rows[0];
    assert_eq!(row.filter, "trilinear");
    // The truth file holds f32 (levels / 255); the sweep's truth is f64. The built-in scene's
    // truth once gave 4.22 dB against 25.65 dB here.
    assert!(
        (row.psnr_db - own).abs() < 1e-6 * own,
        "sweep {} vs own truth {own}",
        row.psnr_db
    );
    // Without its scene file, the built-in scene of the same name records another trace: no
    // truth is found by name alone.
    std::fs::remove_file(&scene).unwrap();
    let e = sweep(&sweep_opts(vec![t], &grid, &s.out.join("r2.csv"), true)).unwrap_err();
    let e = format!("{e:#}");
    assert!(
        e.contains("built-in scene `checker-plane` records another trace")
            && e.contains("--no-truth"),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------------
// 4, 5, 12: outputs all or nothing, regular files only, `-` for stdout.

#[test]
fn a_failing_command_leaves_none_of_its_outputs() {
    let s = Scratch::new();
    let checker = trace_path("checker-plane");
    let t = checker.to_str().unwrap();
    let d = s.out.join("d");
    let (img, exr) = (d.join("img.png"), d.join("img.exr"));
    let r = refused(
        &s,
        "--exr of an unshaded trace",
        &[
            "replay",
            t,
            "-o",
            img.to_str().unwrap(),
            "--exr",
            exr.to_str().unwrap(),
        ],
        &["--exr needs a scene with shaded materials"],
    );
    assert!(!r.contains("panicked"));
    // An impossible --stats path (under a regular file).
    let file = s.write("file.txt", "x");
    let stats = file.join("stats.json");
    refused(
        &s,
        "impossible --stats",
        &[
            "replay",
            t,
            "-o",
            &s.out("img.png"),
            "--stats",
            stats.to_str().unwrap(),
        ],
        &["--stats", "stats.json"],
    );
    refused(
        &s,
        "compare --diff then a bad --report",
        &[
            "compare",
            t,
            "--diff",
            &s.out("diff.png"),
            "--report",
            stats.to_str().unwrap(),
        ],
        &["--report"],
    );
    refused(
        &s,
        "truth -o then a bad --png",
        &[
            "truth",
            "checker-plane",
            "-o",
            &s.out("t.exr"),
            "--png",
            stats.to_str().unwrap(),
        ],
        &["--png"],
    );
    // Refused before the work: a wrong extension, and two flags naming one file.
    let start = Instant::now();
    refused(
        &s,
        "-o out.txt",
        &["replay", t, "-o", &s.out("out.txt")],
        &["expected a .png or .exr file"],
    );
    refused(
        &s,
        "-o X --stats X",
        &[
            "replay",
            t,
            "-o",
            &s.out("x.png"),
            "--stats",
            &format!("{}/./x.png", s.out.display()),
        ],
        &["name the same file"],
    );
    assert!(start.elapsed() < Duration::from_secs(5));
}

#[test]
fn outputs_replace_only_regular_files_and_write_through_symlinks() {
    let s = Scratch::new();
    let checker = trace_path("checker-plane");
    let t = checker.to_str().unwrap();
    // A FIFO at the output path is refused, not replaced (as is a device: texsim run as root
    // once turned one into a PNG file).
    let fifo = s.out.join("fifo.png");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let r = texsim(&["replay", t, "--no-timing", "-o", fifo.to_str().unwrap()]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        r.stderr
            .contains("is a FIFO or pipe: texsim only replaces regular files"),
        "{}",
        r.stderr
    );
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    std::fs::remove_file(&fifo).unwrap();
    // A character device (made where the test may: as root, a copy of /dev/null).
    let dev = s.out.join("null.png");
    let made = std::process::Command::new("mknod")
        .args([dev.to_str().unwrap(), "c", "1", "3"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|st| st.success());
    if made {
        let r = texsim(&["replay", t, "--no-timing", "-o", dev.to_str().unwrap()]);
        assert_eq!(r.code, Some(2), "{}", r.stderr);
        assert!(r.stderr.contains("is a character device"), "{}", r.stderr);
        assert!(std::fs::symlink_metadata(&dev)
            .unwrap()
            .file_type()
            .is_char_device());
        std::fs::remove_file(&dev).unwrap();
    }
    // A symlink is written through: the link stays, its target gets the image.
    let real = s.out.join("real.png");
    std::fs::write(&real, b"old").unwrap();
    let link = s.out.join("link.png");
    std::os::unix::fs::symlink("real.png", &link).unwrap();
    let r = texsim(&["replay", t, "--no-timing", "-o", link.to_str().unwrap()]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(std::fs::read(&real).unwrap().starts_with(b"\x89PNG"));
    // Upper-case extensions are extensions.
    let upper = s.out.join("out.PNG");
    let r = texsim(&["replay", t, "--no-timing", "-o", upper.to_str().unwrap()]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(std::fs::read(&upper).unwrap().starts_with(b"\x89PNG"));
    // `-o -`: the image on stdout, the summary on stderr.
    let o = texsim_command()
        .args(["replay", t, "--no-timing", "-o", "-"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert!(o.stdout.starts_with(b"\x89PNG"));
    assert_eq!(o.stdout, std::fs::read(&real).unwrap());
    assert!(String::from_utf8_lossy(&o.stderr).contains("fragments"));
    let names = listing(&s.out);
    assert!(
        names.iter().all(|n| !n.starts_with(".texsim-tmp")),
        "{names:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// 6: SIGINT and SIGTERM.

/// Start texsim with `args`, wait until a staged temporary exists in `dir`, send `signal`, and
/// return the exit status.
fn interrupt(args: &[&str], dir: &Path, signal: &str) -> Option<i32> {
    let mut child: Child = texsim_command()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !listing(dir).iter().any(|n| n.starts_with(".texsim-tmp-")) {
        assert!(
            Instant::now() < deadline,
            "no temporary appeared for {args:?}"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("{args:?} ended ({status}) before it could be interrupted");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let ok = std::process::Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    child.wait().unwrap().code()
}

#[test]
fn sigint_and_sigterm_leave_no_temporary_and_no_output() {
    let s = Scratch::new();
    // A recording long enough to be interrupted: checker-plane at 2048².
    let scene = s.write(
        "big.toml",
        scene_with("width = 256", "width = 2048").replace("height = 256", "height = 2048"),
    );
    let trace = s.out.join("big.trace");
    let code = interrupt(
        &[
            "record",
            scene.to_str().unwrap(),
            "-o",
            trace.to_str().unwrap(),
        ],
        &s.out,
        "-INT",
    );
    assert_eq!(code, Some(130));
    assert!(listing(&s.out).is_empty(), "{:?}", listing(&s.out));
    // A timed replay of the largest committed trace, terminated.
    let earth = trace_path("earth");
    let code = interrupt(
        &[
            "replay",
            earth.to_str().unwrap(),
            "-o",
            &s.out("e.png"),
            "--stats",
            &s.out("e.json"),
        ],
        &s.out,
        "-TERM",
    );
    assert_eq!(code, Some(143));
    assert!(listing(&s.out).is_empty(), "{:?}", listing(&s.out));
}

#[test]
fn an_interrupted_sweep_leaves_no_temporary_and_resumes() {
    let s = Scratch::new();
    let grid = s.write(
        "g.toml",
        "base = \"d3d11\"\n[values]\n\"filter.kind\" = [\"trilinear\", \"footprint\"]\n\"lod.lambda.frac_bits\" = [4, 5, 6, 7, 8, 9, 10, 11]\n",
    );
    let t = trace_path("moon-lake");
    let out = s.out.join("r.csv");
    let journal = s.out.join("r.csv.journal");
    let mut child = texsim_command()
        .args([
            "sweep",
            t.to_str().unwrap(),
            "--grid",
            grid.to_str().unwrap(),
        ])
        .args([
            "-o",
            out.to_str().unwrap(),
            "--no-truth",
            "--no-plots",
            "--threads",
            "1",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    // Complete (newline-terminated) rows: a signal may tear the last one.
    let lines = |p: &Path| std::fs::read_to_string(p).map_or(0, |t| t.matches('\n').count());
    while lines(&journal) < 2 {
        assert!(Instant::now() < deadline, "the sweep wrote no journal rows");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before the signal"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(130));
    let names = listing(&s.out);
    assert_eq!(
        names,
        ["r.csv.journal".to_string()].into_iter().collect(),
        "{names:?}"
    );
    let done = lines(&journal);
    assert!((2..16).contains(&done), "{done} rows");
    // Resumed, it runs only the rest, and gives the rows of an uninterrupted sweep.
    let resumed = sweep(&sweep_opts(vec![t.clone()], &grid, &out, false)).unwrap();
    assert_eq!((resumed.resumed, resumed.ran), (done, 16 - done));
    let whole = sweep(&sweep_opts(vec![t], &grid, &s.out.join("whole.csv"), false)).unwrap();
    assert_eq!(no_wall(&resumed.rows), no_wall(&whole.rows));
}

// ---------------------------------------------------------------------------------------------
// 7: a closed stdout.

#[test]
fn a_closed_stdout_ends_quietly_with_status_141() {
    let s = Scratch::new();
    let earth = trace_path("earth");
    let checker = trace_path("checker-plane");
    let (e, c) = (earth.to_str().unwrap(), checker.to_str().unwrap());
    let img = s.out("img.png");
    let cases: Vec<Vec<&str>> = vec![
        vec!["trace", "info", e],
        vec!["models"],
        vec!["replay", c, "--no-timing", "-o", &img],
        vec!["compare", c],
        vec!["fuzz-trace", c, "--count", "20", "--seed", "1"],
    ];
    for args in cases {
        let mut child = texsim_command()
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take()); // closed before texsim writes anything
        let o = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(141), "{args:?}: {stderr}");
        assert!(
            !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
            "{args:?}: {stderr}"
        );
    }
    // The replay's image was still written: its outputs are committed before the summary.
    assert!(std::fs::read(s.out.join("img.png"))
        .unwrap()
        .starts_with(b"\x89PNG"));
}

// ---------------------------------------------------------------------------------------------
// 8: EXR bytes.

#[test]
fn two_runs_write_identical_exr_bytes() {
    let s = Scratch::new();
    let t = trace_path("moon-lake");
    let run = |name: &str| {
        let exr = s.out.join(name);
        let r = texsim(&[
            "replay",
            t.to_str().unwrap(),
            "--no-timing",
            "-o",
            &s.out(&format!("{name}.png")),
            "--exr",
            exr.to_str().unwrap(),
        ]);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        std::fs::read(exr).unwrap()
    };
    let a = run("a.exr");
    assert!(a.starts_with(&[0x76, 0x2f, 0x31, 0x01]), "not an EXR");
    assert_eq!(a, run("b.exr"));
}

// ---------------------------------------------------------------------------------------------
// 9, 11, 13: messages that say where, escaped header strings, the zero main direction.

/// A float RGB EXR of `w`×`h` with `bad` at texel (3, 1) (if it fits).
fn env_exr(path: &Path, w: u32, h: u32, bad: f32) {
    let img = image::Rgb32FImage::from_fn(w, h, |x, y| {
        image::Rgb(if (x, y) == (3, 1) {
            [0.5, bad, 0.5]
        } else {
            [0.5; 3]
        })
    });
    image::DynamicImage::ImageRgb32F(img).save(path).unwrap();
}

#[test]
fn messages_name_the_file_the_object_and_the_texel() {
    let s = Scratch::new();
    let scene = s.write(
        "env.toml",
        reflective_plane_scene("[environment]\nkind = \"file\"\npath = \"sky.exr\""),
    );
    let sc = scene.to_str().unwrap();
    let sky = s.input.join("sky.exr");
    let out = s.out("e.trace");
    env_exr(&sky, 64, 32, f32::NAN);
    refused(
        &s,
        "NaN environment",
        &["record", sc, "-o", &out],
        &[sky.to_str().unwrap(), "texel (3, 1) channel G = NaN"],
    );
    env_exr(&sky, 64, 32, f32::INFINITY);
    refused(
        &s,
        "infinite environment",
        &["record", sc, "-o", &out],
        &["texel (3, 1) channel G = inf"],
    );
    env_exr(&sky, 60, 30, 0.5);
    refused(
        &s,
        "60x30 environment",
        &["record", sc, "-o", &out],
        &[
            sky.to_str().unwrap(),
            "is 60x30: sides must be powers of two",
        ],
    );
    // Texture coordinates beyond f32: the object and its line.
    let far = s.write(
        "far.toml",
        scene_with("uv_scale = [250.0, 250.0]", "uv_scale = [1e300, 1e300]"),
    );
    refused(
        &s,
        "f32 overflow",
        &["record", far.to_str().unwrap(), "-o", &out],
        &["objects[0] (line", "overflow the trace's f32", "far.toml"],
    );
    // A piped trace is refused by type, not as "truncated at byte offset 0".
    let mut child = texsim_command()
        .args(["replay", "/dev/stdin", "-o", &s.out("x.png")])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        use std::io::Write;
        let _ = stdin.write_all(&committed_bytes());
    });
    let o = child.wait_with_output().unwrap();
    writer.join().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("it is a FIFO or pipe, not a regular file"),
        "{e}"
    );
    assert!(listing(&s.out).is_empty());
}

#[test]
fn trace_info_prints_header_strings_escaped() {
    let s = Scratch::new();
    let b = with_header(&committed_bytes(), |v| {
        v["scene_name"] = Value::from("\u{1b}[31mred\u{0}\nline");
        v["textures"][0]["name"] = Value::from("tex\u{7}\u{202e}");
    });
    let p = s.write("esc.trace", &b);
    let r = texsim(&["trace", "info", p.to_str().unwrap()]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    for raw in ['\u{1b}', '\u{0}', '\u{7}', '\u{202e}'] {
        assert!(
            !r.stdout.contains(raw),
            "{raw:?} printed raw:\n{}",
            r.stdout
        );
    }
    assert!(
        r.stdout
            .contains("scene:        \\u{1b}[31mred\\u{0}\\u{a}line"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.lines().count() > 5 && !r.stdout.contains("\nline"));
}

#[test]
fn a_trace_with_a_zero_main_direction_is_refused() {
    let s = Scratch::new();
    let b = std::fs::read(trace_path("zebra")).unwrap();
    let b = with_header(&b, |v| {
        let m = v["materials"].as_array_mut().unwrap();
        let shaded = m.iter_mut().find(|m| m.get("shading").is_some()).unwrap();
        shaded["shading"]["frame"] = Value::from("main-direction");
        shaded["shading"]["main_direction"] = serde_json::json!([0.0, 0.0, 0.0]);
    });
    let p = s.write("zero.trace", &b);
    let t = p.to_str().unwrap();
    refused(
        &s,
        "zero main direction",
        &["trace", "info", t],
        &["main_direction is the zero vector"],
    );
    refused(
        &s,
        "zero main direction",
        &["replay", t, "-o", &s.out("x.png")],
        &["main_direction is the zero vector"],
    );
}

// ---------------------------------------------------------------------------------------------
// 14: built-in scenes' textures.

#[test]
fn a_trace_of_a_builtin_scene_replays_wherever_it_is_moved() {
    let s = Scratch::new();
    let a = s.input.join("a/cylinder.trace");
    let r = texsim(&["record", "cylinder", "-o", a.to_str().unwrap()]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let header = texsim::trace::open_trace(&a).unwrap().header().clone();
    let text = serde_json::to_string(&header).unwrap();
    let checkout = repo().display().to_string();
    assert!(!text.contains(&checkout) && !text.contains(".."), "{text}");
    assert!(
        text.contains(r#"{"kind":"builtin","name":"textures/gravel.png"}"#),
        "{text}"
    );
    assert!(
        text.contains(r#"{"kind":"builtin","name":"env/sunset.exr"}"#),
        "{text}"
    );
    // Moved to a directory of another depth, it replays, to the image of the committed trace.
    let b = s.input.join("b/c/d/moved.trace");
    std::fs::create_dir_all(b.parent().unwrap()).unwrap();
    std::fs::rename(&a, &b).unwrap();
    let r = texsim(&[
        "replay",
        b.to_str().unwrap(),
        "--no-timing",
        "-o",
        &s.out("moved.png"),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let committed = trace_path("cylinder");
    let r = texsim(&[
        "replay",
        committed.to_str().unwrap(),
        "--no-timing",
        "-o",
        &s.out("committed.png"),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(
        std::fs::read(s.out.join("moved.png")).unwrap(),
        std::fs::read(s.out.join("committed.png")).unwrap()
    );
}
