//! From model to RTL: per-stage test vectors, their re-evaluation from the decoded words, the
//! Icarus Verilog co-simulation of the units in `rtl/`, and `verify` of images made elsewhere.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use texsim::vectors::{Checker, StageCheck};
use texsim_models::config::ModelConfig;
use texsim_pipeline::tap::tapped_replay;
use texsim_pipeline::Stages;

use crate::common::{job, repo, texsim, trace_path, Scratch};

/// The colour chain of the trilinear filter, the anisotropic filter's stages, and the effect
/// chain (on earth, whose material has every effect).
const TRILINEAR: &str = "setup,interp,lod,sampler,output";
const ANISO: &str = "aniso,probe";
const EFFECTS: &str =
    "setup,geom,interp,frame,bump,surface,env,env-fetch,highlight,radiance,display";

/// `texsim vectors` into `dir`; panics with texsim's message on failure.
fn vectors(trace: &str, model: &[&str], stages: &str, dir: &Path, max: u32) -> Value {
    let tp = trace_path(trace);
    let d = dir.display().to_string();
    let max = max.to_string();
    let mut args = vec![
        "vectors",
        tp.to_str().unwrap(),
        "--stage",
        stages,
        "-o",
        &d,
        "--max",
        &max,
    ];
    args.extend_from_slice(model);
    let r = texsim(&args);
    assert_eq!(r.code, Some(0), "texsim {args:?}: {}", r.stderr);
    let text = std::fs::read_to_string(dir.join("vectors.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn stage<'a>(desc: &'a Value, name: &str) -> &'a Value {
    desc["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == name)
        .unwrap_or_else(|| panic!("no stage {name} in the vectors"))
}

/// Re-read a vectors directory and re-evaluate each stage's kernel on every decoded input.
fn recheck(trace: &str, dir: &Path, max: u32) -> Vec<StageCheck> {
    let model = ModelConfig::load(&dir.join("model.toml")).unwrap();
    let j = job(trace);
    let stages = Stages::new(&model, j.header.width, j.header.height).unwrap();
    let checker = Checker::new(&model, dir, Some(max as u64)).unwrap();
    let mut run = tapped_replay(&stages, &j.scene, checker, None).unwrap();
    j.run(run.as_mut()).unwrap();
    run.finish().finish().unwrap()
}

#[test]
fn vectors_of_every_stage_decode_and_re_evaluate_to_the_same_outputs() {
    let cases: [(&str, &[&str], &str); 4] = [
        ("checker-plane", &["-m", "d3d11"], TRILINEAR),
        (
            "checker-plane",
            &["-m", "d3d11", "--filter", "footprint"],
            ANISO,
        ),
        ("earth", &["-m", "texram"], EFFECTS),
        // The mixture lobe's two stages (effects.env_lobe = "mixture").
        (
            "moon-lake",
            &[
                "-m",
                "d3d11",
                "--filter",
                "footprint",
                "--set",
                "effects.env_lobe=mixture",
            ],
            "bump-groups,env-mixture",
        ),
    ];
    let mut seen = Vec::new();
    for (trace, model, stages) in cases {
        let s = Scratch::new();
        let desc = vectors(trace, model, stages, &s.out, 300);
        let checks = recheck(trace, &s.out, 300);
        for name in stages.split(',') {
            let c = checks.iter().find(|c| c.stage == name).unwrap();
            let items = stage(&desc, name)["items"].as_u64().unwrap();
            assert!(items > 0, "{trace} {name}: no items");
            assert_eq!(c.items, items, "{trace} {name}: every line re-read");
            assert_eq!(c.mismatches, 0, "{trace} {name}: {:?}", c.first);
            assert_eq!((c.missing, c.extra), (0, false), "{trace} {name}");
            seen.push(name);
        }
    }
    for unit in texsim_pipeline::tap::UNITS {
        assert!(seen.contains(unit), "stage {unit} has no vectors test");
    }
}

#[test]
fn a_changed_output_word_is_found_at_its_stage_and_line() {
    let s = Scratch::new();
    vectors("checker-plane", &["-m", "d3d11"], TRILINEAR, &s.out, 200);
    // Flip the lowest bit of the 7th LOD output word.
    let path = s.out.join("lod.out.hex");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let last = lines[6].pop().unwrap().to_digit(16).unwrap() ^ 1;
    lines[6].push(char::from_digit(last, 16).unwrap());
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let checks = recheck("checker-plane", &s.out, 200);
    let first = Checker::first_difference(&checks).expect("the change is found");
    assert_eq!((first.stage, first.line), ("lod", 7));
    assert!(!first.input_differs);
    let lod = checks.iter().find(|c| c.stage == "lod").unwrap();
    assert_eq!(lod.mismatches, 1);
    assert!(first.dumped[0].starts_with("lambda = ") && first.dumped[0] != first.model[0]);
}

#[test]
fn vectors_are_the_same_bytes_on_every_thread_count() {
    let runs: Vec<Scratch> = ["1", "2"]
        .iter()
        .map(|threads| {
            let s = Scratch::new();
            let tp = trace_path("checker-plane");
            let d = s.out.display().to_string();
            let r = texsim(&[
                "--threads",
                threads,
                "vectors",
                tp.to_str().unwrap(),
                "-m",
                "d3d11",
                "--stage",
                TRILINEAR,
                "-o",
                &d,
                "--max",
                "500",
                "--pixels",
                "40,120,200,250",
            ]);
            assert_eq!(r.code, Some(0), "{}", r.stderr);
            s
        })
        .collect();
    let names = crate::common::listing(&runs[0].out);
    // Three files a stage, the ROMs of setup, interp and lod, the command files of lod and
    // output, the description and the model.
    assert_eq!(names.len(), 5 * 3 + 3 + 2 + 2, "{names:?}");
    assert_eq!(names, crate::common::listing(&runs[1].out));
    for n in &names {
        let a = std::fs::read(runs[0].out.join(n)).unwrap();
        let b = std::fs::read(runs[1].out.join(n)).unwrap();
        assert!(a == b, "{n} differs between 1 and 2 threads");
    }
}

#[test]
fn the_window_and_the_item_cap_bound_the_vectors() {
    let s = Scratch::new();
    let tp = trace_path("checker-plane");
    let d = s.out.display().to_string();
    let r = texsim(&[
        "vectors",
        tp.to_str().unwrap(),
        "-m",
        "d3d11",
        "--stage",
        "lod,output",
        "-o",
        &d,
        "--pixels",
        "100,150,103,153",
        "--max",
        "1000",
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    // Four 2×2 quads cover the 4×4 window: at most 16 fragments, each inside it.
    let items = std::fs::read_to_string(s.out.join("lod.items.txt")).unwrap();
    assert!(!items.is_empty() && items.lines().count() <= 16, "{items}");
    for line in items.lines() {
        let v: Vec<&str> = line.split(' ').collect();
        let (qx, qy): (u32, u32) = (v[1].parse().unwrap(), v[2].parse().unwrap());
        assert!(
            (100..=103).contains(&qx) && (150..=153).contains(&qy),
            "{line}"
        );
    }
    let s2 = Scratch::new();
    let desc = vectors("checker-plane", &["-m", "d3d11"], "lod", &s2.out, 7);
    assert_eq!(stage(&desc, "lod")["items"], 7);
    let lines = std::fs::read_to_string(s2.out.join("lod.in.hex")).unwrap();
    assert_eq!(lines.lines().count(), 7);
}

#[test]
fn the_description_gives_every_field_its_offset_width_and_key() {
    let s = Scratch::new();
    let desc = vectors(
        "checker-plane",
        &["-m", "vulkan-core"],
        "lod,output",
        &s.out,
        5,
    );
    let model = texsim_models::config::preset("vulkan-core").unwrap();
    let out = &stage(&desc, "lod")["output"];
    let fields = out["fields"].as_array().unwrap();
    let lambda = &fields[0];
    assert_eq!(lambda["name"], "lambda");
    assert_eq!(lambda["key"], "lod.lambda");
    assert_eq!(lambda["offset"], 0);
    assert_eq!(lambda["width"], model.lod.lambda.total_bits());
    assert_eq!(lambda["frac_bits"], model.lod.lambda.frac_bits);
    assert_eq!(lambda["signed"], true);
    // Fields are packed from bit 0 without gaps; the word is their sum.
    let mut next = 0;
    for f in fields {
        assert_eq!(f["offset"], next, "{f}");
        next += f["width"].as_u64().unwrap();
    }
    assert_eq!(out["width"], next);
    let hex = std::fs::read_to_string(s.out.join("lod.out.hex")).unwrap();
    assert!(hex.lines().all(|l| l.len() as u64 == next.div_ceil(4)));
    // The model file is the resolved model.
    let toml = std::fs::read_to_string(s.out.join("model.toml")).unwrap();
    assert_eq!(toml, model.to_toml());
}

#[test]
fn bad_requests_are_refused_and_write_nothing() {
    let s = Scratch::new();
    let tp = trace_path("checker-plane");
    let d = s.out.join("v").display().to_string();
    let t = tp.to_str().unwrap();
    for (args, message) in [
        (vec!["--stage", "lod,nope"], "--stage nope: no such stage"),
        (vec!["--stage", "lod,lod"], "named twice"),
        // The trilinear filter runs no probe loop.
        (vec!["--stage", "lod,probe"], "stage `probe` was not run"),
        (
            vec!["--stage", "lod", "--pixels", "5,5,1,1"],
            "X0 must be <= X1",
        ),
        (
            vec!["--stage", "lod", "--pixels", "1,2,3"],
            "expected X0,Y0,X1,Y1",
        ),
        (vec!["--stage", "lod", "--max", "0"], "--max 0"),
    ] {
        let mut all = vec!["vectors", t, "-m", "d3d11", "-o", &d];
        all.extend(args);
        let r = texsim(&all);
        assert_eq!(r.code, Some(2), "{all:?}: {}", r.stderr);
        assert!(r.stderr.contains(message), "{all:?}: {}", r.stderr);
        assert!(!s.out.join("v").exists(), "{all:?} wrote something");
    }
}

// ---- The Icarus Verilog co-simulation ----

/// The Verilog sources of the units and the testbench.
fn rtl_sources() -> Vec<PathBuf> {
    [
        "round_shift.v",
        "srgb_encoder.v",
        "lod_lengths.v",
        "log2_unit.v",
        "lod_finish.v",
        "lod_unit.v",
        "aniso_unit.v",
        "output_unit.v",
        "display_unit.v",
        "tb/tb_unit.v",
    ]
    .iter()
    .map(|f| repo().join("rtl").join(f))
    .collect()
}

/// Compile the testbench for `unit` with the command file `texsim vectors` wrote beside the
/// vectors in `dir` (the unit's define and parameters), run it on them, and return what it
/// printed. `mutate`: replace a line of a source
/// first (text to find in the file, exactly once, and its replacement).
fn cosim(dir: &Path, unit: &str, mutate: Option<(&str, &str, &str)>) -> String {
    let text = std::fs::read_to_string(dir.join("vectors.json")).unwrap();
    let desc: Value = serde_json::from_str(&text).unwrap();
    let s = stage(&desc, unit);
    let mut sources = rtl_sources();
    if let Some((file, from, to)) = mutate {
        let src = repo().join("rtl").join(file);
        let text = std::fs::read_to_string(&src).unwrap();
        assert_eq!(text.matches(from).count(), 1, "{file}: `{from}` once");
        let copy = dir.join(file.replace('/', "-"));
        std::fs::write(&copy, text.replace(from, to)).unwrap();
        let i = sources.iter().position(|p| *p == src).unwrap();
        sources[i] = copy;
    }
    // The unit's define and parameters, as `texsim vectors` wrote them.
    let bench = s["testbench"]
        .as_str()
        .unwrap_or_else(|| panic!("{unit}: no command file: {}", s["testbench_missing"]));
    let sim = dir.join("sim.vvp");
    let mut c = Command::new("iverilog");
    c.arg("-g2005")
        .arg("-s")
        .arg("tb")
        .arg("-I")
        .arg(repo().join("rtl"))
        .arg("-c")
        .arg(dir.join(bench))
        .arg("-o")
        .arg(&sim);
    c.args(&sources);
    let o = c
        .output()
        .expect("iverilog runs (install the Debian package `iverilog`; .ci/run does)");
    assert!(
        o.status.success(),
        "iverilog: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    // In the vectors directory, where the command file's ROM names resolve.
    let o = Command::new("vvp")
        .current_dir(dir)
        .arg("-n")
        .arg(&sim)
        .arg(format!(
            "+in={}",
            dir.join(format!("{unit}.in.hex")).display()
        ))
        .arg(format!(
            "+out={}",
            dir.join(format!("{unit}.out.hex")).display()
        ))
        .output()
        .expect("vvp runs");
    assert!(
        o.status.success(),
        "vvp: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Pixels near the checker-plane's horizon (X0,Y0,X1,Y1).
const HORIZON: &str = "0,114,255,180";

/// Of the colour channels in an output input file at 16-bit (8.8) channels: how many have a
/// fraction above one half, and how many exactly one half.
fn fractions_of_8_8(path: &Path) -> (usize, usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let fracs: Vec<u32> = text
        .lines()
        .flat_map(|l| {
            (0..4).map(move |c| u32::from_str_radix(&l[c * 4..c * 4 + 4], 16).unwrap() & 0xff)
        })
        .collect();
    let above = fracs.iter().filter(|&&f| f > 0x80).count();
    let ties = fracs.iter().filter(|&&f| f == 0x80).count();
    (above, ties)
}

#[test]
fn the_verilog_output_unit_matches_the_vectors_at_two_presets_and_a_third_rounding() {
    // Rows near the horizon, where the filtered colours have fractions (below them the
    // checkerboard is magnified and every colour is a whole texel value).
    for model in [
        &["-m", "d3d11", "--pixels", HORIZON][..],
        &["-m", "wide", "--pixels", HORIZON],
        &[
            "-m",
            "d3d11",
            "--pixels",
            HORIZON,
            "--set",
            "output.rounding=half-up",
        ],
    ] {
        let s = Scratch::new();
        let desc = vectors("checker-plane", model, "output", &s.out, 2000);
        let n = stage(&desc, "output")["items"].as_u64().unwrap();
        let log = cosim(&s.out, "output", None);
        assert!(log.contains(&format!("PASS {n} items")), "{model:?}: {log}");
    }
}

#[test]
fn the_verilog_display_unit_matches_the_vectors_at_two_presets() {
    for preset in ["texram", "d3d11"] {
        let s = Scratch::new();
        let desc = vectors("earth", &["-m", preset], "display", &s.out, 2000);
        let n = stage(&desc, "display")["items"].as_u64().unwrap();
        let log = cosim(&s.out, "display", None);
        assert!(log.contains(&format!("PASS {n} items")), "{preset}: {log}");
    }
}

/// The threshold ROM beside an sRGB target's vectors: 255 entries, the model's table.
fn check_srgb_rom(dir: &Path, unit: &str, frac_bits: u32) {
    let text = std::fs::read_to_string(dir.join(format!("{unit}.srgb.hex"))).unwrap();
    let entries: Vec<u64> = text
        .lines()
        .map(|l| u64::from_str_radix(l, 16).unwrap())
        .collect();
    assert_eq!(
        entries,
        texsim_models::srgb::encode_thresholds(frac_bits),
        "{unit}"
    );
}

/// A ROM file as `texsim vectors` wrote it: one entry a line, ⌈width/4⌉ hexadecimal digits.
fn rom_entries(dir: &Path, rom: &Value) -> Vec<u64> {
    let text = std::fs::read_to_string(dir.join(rom["file"].as_str().unwrap())).unwrap();
    let width = rom["width"].as_u64().unwrap() as u32;
    let digits = width.div_ceil(4) as usize;
    let entries: Vec<u64> = text
        .lines()
        .map(|l| {
            assert_eq!(l.len(), digits, "{}: `{l}`", rom["file"]);
            u64::from_str_radix(l, 16).unwrap()
        })
        .collect();
    assert_eq!(entries.len() as u64, rom["entries"].as_u64().unwrap());
    assert!(entries.iter().all(|&e| e >> width == 0), "{}", rom["file"]);
    entries
}

#[test]
fn the_units_tables_are_written_beside_their_vectors() {
    use texsim_models::units::{log2::Log2, recip::Reciprocal};
    let s = Scratch::new();
    let desc = vectors(
        "checker-plane",
        &["-m", "d3d11"],
        "setup,interp,lod,sampler",
        &s.out,
        50,
    );
    let model = ModelConfig::load(&s.out.join("model.toml")).unwrap();
    let roms = |unit: &str| stage(&desc, unit)["roms"].as_array().cloned();
    assert_eq!(roms("sampler"), None, "a linear sampler reads no table");
    for (unit, recip) in [("setup", model.setup.recip), ("interp", model.interp.recip)] {
        let [rom] = &roms(unit).unwrap()[..] else {
            panic!("{unit}: one ROM")
        };
        assert_eq!(rom["name"], "recip_seed");
        let entries = rom_entries(&s.out, rom);
        assert_eq!(
            entries,
            Reciprocal::new(recip).unwrap().rom().entries,
            "{unit}"
        );
        // Entry i is 1/(1 + (i + ½)/2^k) at work_frac_bits: the first just below 1.
        let (k, w) = (recip.lut_bits, recip.work_frac_bits);
        assert_eq!(entries.len(), 1 << k);
        let first = entries[0] as f64 / (w as f64).exp2();
        assert!((first - 1.0 / (1.0 + 0.5 / (k as f64).exp2())).abs() < 1e-12);
    }
    let [rom] = &roms("lod").unwrap()[..] else {
        panic!("lod: one ROM")
    };
    assert_eq!(rom["name"], "log2");
    let entries = rom_entries(&s.out, rom);
    assert_eq!(entries, Log2::new(model.lod.log2).unwrap().rom().entries);
    // log2(1) = 0 and log2(2) = 1 at the table's fraction bits.
    let frac = rom["frac_bits"].as_u64().unwrap();
    assert_eq!((entries[0], *entries.last().unwrap()), (0, 1 << frac));
}

#[test]
fn command_files_are_written_for_the_verilog_units_and_refused_with_a_reason() {
    let s = Scratch::new();
    let desc = vectors(
        "checker-plane",
        &["-m", "d3d11", "--filter", "footprint"],
        "aniso,probe,output",
        &s.out,
        50,
    );
    for (unit, bench) in [("aniso", true), ("probe", false), ("output", true)] {
        let d = stage(&desc, unit);
        assert_eq!(d["testbench"].is_string(), bench, "{unit}: {d}");
        if bench {
            let text = std::fs::read_to_string(s.out.join(d["testbench"].as_str().unwrap()));
            let text = text.unwrap();
            assert!(text.starts_with(&format!("+define+UNIT_{}\n", unit.to_uppercase())));
            assert!(text.contains("+parameter+tb.N=50\n"), "{text}");
        }
    }
    // gltf-cube's materials read textures of four sizes: no single testbench state.
    let g = Scratch::new();
    let desc = vectors("gltf-cube", &["-m", "d3d11"], "lod", &g.out, 100_000);
    let d = stage(&desc, "lod");
    assert_eq!(d["context_varies"], true, "{d}");
    assert!(
        d["testbench"].is_null() && d.get("context").is_none(),
        "{d}"
    );
    let why = d["testbench_missing"].as_str().unwrap();
    assert!(why.contains("textures of different sizes"), "{why}");
    assert!(!g.out.join("lod.iverilog").exists());
}

#[test]
fn the_verilog_srgb_encoder_matches_the_vectors_of_an_srgb_target() {
    let srgb = ["--set", "output.encoding=srgb"];
    // Output: 8 fraction bits (the table's own width) and 50 (cut to 16 first); display:
    // radiance·255 at texram's 12 fraction bits.
    for (trace, unit, model, table_frac) in [
        (
            "checker-plane",
            "output",
            &["-m", "d3d11", "--pixels", HORIZON][..],
            8,
        ),
        (
            "checker-plane",
            "output",
            &["-m", "wide", "--pixels", HORIZON],
            16,
        ),
        ("earth", "display", &["-m", "texram"], 12),
    ] {
        let s = Scratch::new();
        let args = [model, &srgb].concat();
        let desc = vectors(trace, &args, unit, &s.out, 2000);
        check_srgb_rom(&s.out, unit, table_frac);
        let n = stage(&desc, unit)["items"].as_u64().unwrap();
        let log = cosim(&s.out, unit, None);
        assert!(log.contains(&format!("PASS {n} items")), "{args:?}: {log}");
    }
}

/// `texsim vectors` of a selection stage (`lod`, `aniso`) on checker-plane; the testbench's
/// state, the texture's size and level count, recorded with them.
fn selection_vectors(unit: &str, model: &[&str], dir: &Path) -> u64 {
    // A band of columns across every row: from the magnified foreground to the horizon.
    let args = [model, &["--pixels", "100,0,107,255"]].concat();
    let desc = vectors("checker-plane", &args, unit, dir, 40000);
    let t = &job("checker-plane").scene.textures[0];
    let context = &stage(&desc, unit)["context"];
    assert_eq!(
        [&context["width"], &context["height"], &context["levels"]],
        [t.width(), t.height(), t.level_count()]
            .map(Value::from)
            .each_ref()
    );
    stage(&desc, unit)["items"].as_u64().unwrap()
}

fn lod_vectors(model: &[&str], dir: &Path) -> u64 {
    selection_vectors("lod", model, dir)
}

/// Bits offset..offset + width of a word's hexadecimal line (most significant digit first).
fn word_bits(line: &str, offset: usize, width: usize) -> u64 {
    let digits: Vec<u32> = line
        .chars()
        .rev()
        .map(|c| c.to_digit(16).unwrap())
        .collect();
    (0..width).fold(0, |acc, i| {
        let bit = offset + i;
        acc | ((((digits[bit / 4] >> (bit % 4)) & 1) as u64) << i)
    })
}

#[test]
fn the_verilog_aniso_unit_matches_the_vectors_of_both_rules() {
    for model in [
        &["-m", "d3d11", "--filter", "footprint"][..],
        &["-m", "vulkan-core", "--filter", "ext"],
        &["-m", "wide", "--filter", "footprint", "--max-probes", "64"],
        &[
            "-m",
            "texram",
            "--filter",
            "footprint",
            "--max-probes",
            "8",
            "--set",
            "filter.minor_axis=shorter",
            "--set",
            "filter.probe_step.rounding=truncate",
            "--set",
            "lod.bias=0.5",
        ],
        &[
            "-m",
            "d3d11",
            "--filter",
            "ext",
            "--max-probes",
            "11",
            "--set",
            "filter.minor_axis=height",
            "--set",
            "filter.probe_step.frac_bits=44",
        ],
    ] {
        let s = Scratch::new();
        let n = selection_vectors("aniso", model, &s.out);
        // The vectors hold several probe counts (the anisotropic part is exercised).
        let desc: Value =
            serde_json::from_str(&std::fs::read_to_string(s.out.join("vectors.json")).unwrap())
                .unwrap();
        let probes = &stage(&desc, "aniso")["output"]["fields"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["name"] == "probes")
            .unwrap()["offset"];
        let out = std::fs::read_to_string(s.out.join("aniso.out.hex")).unwrap();
        let counts: std::collections::BTreeSet<u64> = out
            .lines()
            .map(|l| word_bits(l, probes.as_u64().unwrap() as usize, 7))
            .collect();
        assert!(counts.len() >= 3, "{model:?}: probe counts {counts:?}");
        let log = cosim(&s.out, "aniso", None);
        assert!(log.contains(&format!("PASS {n} items")), "{model:?}: {log}");
    }
}

#[test]
fn a_mutated_aniso_unit_fails_the_co_simulation() {
    let (footprint, ext) = (Scratch::new(), Scratch::new());
    selection_vectors(
        "aniso",
        &["-m", "d3d11", "--filter", "footprint"],
        &footprint.out,
    );
    selection_vectors("aniso", &["-m", "d3d11", "--filter", "ext"], &ext.out);
    for (dir, mutation) in [
        // The probe count one power of two short (the cover test at 2N).
        (
            &footprint.out,
            ("aniso_unit.v", "n * d >= p", "2 * n * d >= p"),
        ),
        // log2 N left out of λ.
        (
            &footprint.out,
            ("aniso_unit.v", "half_log2 - count_term", "half_log2"),
        ),
        // EXT's half step over 2N instead of 2(N + 1).
        (
            &ext.out,
            ("aniso_unit.v", "EXT ? 2 * (n + 1) : 2 * n", "2 * n"),
        ),
    ] {
        let log = cosim(dir, "aniso", Some(mutation));
        assert!(
            log.contains("FAIL") && log.contains("MISMATCH"),
            "{mutation:?}: {log}"
        );
    }
}

#[test]
fn the_verilog_lod_unit_matches_the_vectors_at_three_presets_and_other_keys() {
    for model in [
        &["-m", "d3d11"][..],
        &["-m", "vulkan-core"],
        &["-m", "wide"],
        &[
            "-m",
            "d3d11",
            "--set",
            "lod.bias=-0.75",
            "--set",
            "lod.min_lod=0.5",
            "--set",
            "lod.max_lod=4.25",
            "--set",
            "lod.lambda.rounding=truncate",
            "--set",
            "lod.deriv_sq.rounding=half-up",
            "--set",
            "lod.log2.interpolate=false",
        ],
    ] {
        let s = Scratch::new();
        let n = lod_vectors(model, &s.out);
        let log = cosim(&s.out, "lod", None);
        assert!(log.contains(&format!("PASS {n} items")), "{model:?}: {log}");
    }
}

#[test]
fn a_mutated_lod_unit_fails_the_co_simulation() {
    let s = Scratch::new();
    lod_vectors(&["-m", "d3d11"], &s.out);
    for mutation in [
        // The table's interpolation dropped (the nearest-below entry).
        (
            "log2_unit.v",
            "frac = a + (((b - a) * rest) >>> REST);",
            "frac = a;",
        ),
        // The longer axis chosen on the x axis alone.
        (
            "lod_unit.v",
            "longest = (sx > sy) ? sx : sy;",
            "longest = sx;",
        ),
        // λ = log2 instead of ½·log2.
        (
            "lod_finish.v",
            "clamped = (l <<< (WIDE - UNIT_F))",
            "clamped = (l <<< (WIDE - UNIT_F + 1))",
        ),
    ] {
        let log = cosim(&s.out, "lod", Some(mutation));
        assert!(
            log.contains("FAIL") && log.contains("MISMATCH"),
            "{mutation:?}: {log}"
        );
    }
}

#[test]
fn a_mutated_srgb_encoder_fails_the_co_simulation() {
    let srgb = ["--set", "output.encoding=srgb"];
    let (d3d11, wide) = (Scratch::new(), Scratch::new());
    for (model, dir) in [("d3d11", &d3d11.out), ("wide", &wide.out)] {
        let args = ["-m", model, "--pixels", HORIZON, srgb[0], srgb[1]];
        vectors("checker-plane", &args, "output", dir, 2000);
    }
    for (dir, mutation) in [
        // The linear path on an sRGB target's vectors.
        (
            &d3d11.out,
            ("output_unit.v", "ENCODING == 1 && c < 3", "0 && c < 3"),
        ),
        // The threshold above the candidate instead of the one below it.
        (
            &d3d11.out,
            (
                "srgb_encoder.v",
                "thresholds[next - 8'd1]",
                "thresholds[next]",
            ),
        ),
        // 50 fraction bits compared without the cut to the table's 16.
        (
            &wide.out,
            (
                "srgb_encoder.v",
                "$unsigned(level >>> (F - TF))",
                "$unsigned(level)",
            ),
        ),
    ] {
        let log = cosim(dir, "output", Some(mutation));
        assert!(
            log.contains("FAIL") && log.contains("MISMATCH"),
            "{mutation:?}: {log}"
        );
    }
}

#[test]
fn a_mutated_verilog_line_fails_the_co_simulation() {
    let s = Scratch::new();
    vectors(
        "checker-plane",
        &["-m", "d3d11", "--pixels", HORIZON],
        "output",
        &s.out,
        2000,
    );
    // The vectors hold what the mutations change: fractions above one half, and ties.
    let (above, ties) = fractions_of_8_8(&s.out.join("output.in.hex"));
    assert!(
        above > 100 && ties > 0,
        "{above} above one half, {ties} ties"
    );
    let e = Scratch::new();
    vectors("earth", &["-m", "texram"], "display", &e.out, 2000);
    for (dir, unit, mutation) in [
        // The rounding's increment dropped: truncation instead of the model's half-even.
        (
            &s.out,
            "output",
            ("output_unit.v", ".ROUNDING(ROUNDING)", ".ROUNDING(0)"),
        ),
        // Ties rounded up instead of to even.
        (
            &s.out,
            "output",
            ("round_shift.v", "(rem == HALF && fl[0])", "(rem == HALF)"),
        ),
        // Radiance scaled by 256 instead of 255.
        (
            &e.out,
            "display",
            ("display_unit.v", "10'sd255", "10'sd256"),
        ),
    ] {
        let log = cosim(dir, unit, Some(mutation));
        assert!(
            log.contains("FAIL") && log.contains("MISMATCH"),
            "{mutation:?}: {log}"
        );
    }
}

// ---- verify ----

fn replay(trace: &str, model: &[&str], out: &str) {
    let tp = trace_path(trace);
    let mut args = vec!["replay", tp.to_str().unwrap(), "--no-timing", "-o", out];
    args.extend_from_slice(model);
    let r = texsim(&args);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
}

fn verify(image: &str, trace: &str, extra: &[&str]) -> crate::common::Run {
    let tp = trace_path(trace);
    let mut args = vec!["verify", image, "--trace", tp.to_str().unwrap()];
    args.extend_from_slice(extra);
    texsim(&args)
}

#[test]
fn verify_accepts_the_models_own_image_and_names_a_changed_pixel() {
    let s = Scratch::new();
    let own = s.out("own.png");
    replay("checker-plane", &["-m", "d3d11"], &own);
    let r = verify(&own, "checker-plane", &["-m", "d3d11"]);
    assert_eq!(r.code, Some(0), "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("all 65536 pixels match"), "{}", r.stdout);
    // One pixel changed by one level.
    let img = image::open(&own).unwrap().to_rgba8();
    let mut changed = img.clone();
    let p = changed.get_pixel_mut(77, 201);
    p[1] = p[1].wrapping_add(1);
    let bad = s.out("bad.png");
    changed.save(&bad).unwrap();
    let r = verify(&bad, "checker-plane", &["-m", "d3d11"]);
    assert_eq!(r.code, Some(1), "{}{}", r.stdout, r.stderr);
    assert!(
        r.stdout.contains("1 of 65536 pixels differ"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("pixel (77, 201)"), "{}", r.stdout);
    // An image of another size is refused.
    let small = s.out("small.png");
    image::RgbaImage::new(8, 8).save(&small).unwrap();
    let r = verify(&small, "checker-plane", &["-m", "d3d11"]);
    assert_eq!(r.code, Some(2));
    assert!(r.stderr.contains("the image is 8x8"), "{}", r.stderr);
}

#[test]
fn verify_names_the_stage_of_a_wrong_unit_first() {
    // The "implementation": the model with a deliberately wrong log2 unit (a 2-entry table,
    // no interpolation). Its image and its per-stage dumps.
    let wrong = [
        "-m",
        "d3d11",
        "--set",
        "lod.log2.lut_bits=1",
        "--set",
        "lod.log2.interpolate=false",
    ];
    let s = Scratch::new();
    let image = s.out("wrong.png");
    replay("checker-plane", &wrong, &image);
    let window = ["--pixels", "100,160,131,191", "--max", "300"];
    let tp = trace_path("checker-plane");
    let dumps = s.out.join("dumps");
    let d = dumps.display().to_string();
    let mut args = vec![
        "vectors",
        tp.to_str().unwrap(),
        "--stage",
        TRILINEAR,
        "-o",
        &d,
    ];
    args.extend_from_slice(&wrong);
    args.extend_from_slice(&window);
    let r = texsim(&args);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let mut extra = vec!["-m", "d3d11", "--per-stage", &d];
    extra.extend_from_slice(&window);
    let r = verify(&image, "checker-plane", &extra);
    assert_eq!(r.code, Some(1), "{}{}", r.stdout, r.stderr);
    let out = &r.stdout;
    assert!(out.contains("pixels differ from the model"), "{out}");
    assert!(
        out.contains("first stage that differs: lod (line 1"),
        "{out}"
    );
    // The stages after it agree with the model on the dumped (wrong) inputs.
    for ok in ["interp", "sampler", "output"] {
        assert!(
            out.lines()
                .any(|l| l.starts_with(&format!("stage {ok} ")) && l.ends_with(" 0 differ")),
            "{ok}: {out}"
        );
    }
    assert!(out.contains("* lambda = "), "decoded fields: {out}");
    // The model's own dumps pass.
    let own = s.out.join("own");
    let o = own.display().to_string();
    let mut args = vec![
        "vectors",
        tp.to_str().unwrap(),
        "--stage",
        TRILINEAR,
        "-o",
        &o,
        "-m",
        "d3d11",
    ];
    args.extend_from_slice(&window);
    assert_eq!(texsim(&args).code, Some(0));
    let own_image = s.out("own.png");
    replay("checker-plane", &["-m", "d3d11"], &own_image);
    let mut extra = vec!["-m", "d3d11", "--per-stage", &o];
    extra.extend_from_slice(&window);
    let r = verify(&own_image, "checker-plane", &extra);
    assert_eq!(r.code, Some(0), "{}{}", r.stdout, r.stderr);
    assert!(
        r.stdout.contains("every dumped output matches"),
        "{}",
        r.stdout
    );
}

#[test]
fn spec_bounds_accept_another_conformant_precision_and_refuse_a_wrong_filter() {
    let s = Scratch::new();
    // Vulkan's minimum precisions (4 sub-texel and 4 mipmap bits): not the d3d11 model's bits,
    // but within what the spec allows.
    let vk = s.out("vk.png");
    replay("checker-plane", &["-m", "vulkan-core"], &vk);
    let r = verify(&vk, "checker-plane", &["-m", "d3d11"]);
    assert_eq!(r.code, Some(1), "not bit-exact: {}", r.stdout);
    let r = verify(&vk, "checker-plane", &["-m", "d3d11", "--bounds", "spec"]);
    assert_eq!(r.code, Some(0), "{}{}", r.stdout, r.stderr);
    // The wrong log2 unit moves λ by up to half a level: outside the spec's mipmap precision.
    let wrong = s.out("wrong.png");
    replay(
        "checker-plane",
        &[
            "-m",
            "d3d11",
            "--set",
            "lod.log2.lut_bits=1",
            "--set",
            "lod.log2.interpolate=false",
        ],
        &wrong,
    );
    let r = verify(
        &wrong,
        "checker-plane",
        &["-m", "d3d11", "--bounds", "spec"],
    );
    assert_eq!(r.code, Some(1), "{}", r.stdout);
    assert!(r.stdout.contains("accepted"), "{}", r.stdout);
}

#[test]
fn bad_dumps_are_refused_naming_the_file_and_line() {
    let s = Scratch::new();
    let image = s.out("own.png");
    replay("checker-plane", &["-m", "d3d11"], &image);
    let dumps = s.out.join("dumps");
    vectors("checker-plane", &["-m", "d3d11"], "lod,output", &dumps, 20);
    let d = dumps.display().to_string();
    // The window and cap come from the dumps' vectors.json: the model's own dumps pass.
    let r = verify(&image, "checker-plane", &["-m", "d3d11", "--per-stage", &d]);
    assert_eq!(r.code, Some(0), "{}{}", r.stdout, r.stderr);
    // Dumps at other widths than the model's.
    let r = verify(
        &image,
        "checker-plane",
        &["-m", "vulkan-core", "--per-stage", &d],
    );
    assert_eq!(r.code, Some(2), "{}", r.stdout);
    assert!(
        r.stderr.contains("lod.out.hex line 1") && r.stderr.contains("hex digits"),
        "{}",
        r.stderr
    );
    // A line that is not hexadecimal.
    let path = dumps.join("lod.in.hex");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[2] = "g".repeat(lines[2].len());
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let r = verify(&image, "checker-plane", &["-m", "d3d11", "--per-stage", &d]);
    assert_eq!(r.code, Some(2), "{}", r.stdout);
    assert!(
        r.stderr.contains("lod.in.hex line 3") && r.stderr.contains("not hexadecimal"),
        "{}",
        r.stderr
    );
    // A directory without dumps.
    let r = verify(
        &image,
        "checker-plane",
        &["-m", "d3d11", "--per-stage", &s.out("none")],
    );
    assert_eq!(r.code, Some(2));
    assert!(r.stderr.contains("no stage's dumps"), "{}", r.stderr);
}
