//! `texsim sweep`: the run set, the CSV and JSON, resuming from the journal, sharding and
//! merging, refusing bad keys, and the same rows for 1 and 2 threads. Small grids on
//! checker-plane; the truth is rendered once per process.

use std::path::{Path, PathBuf};

use texsim::commands::sweep::output::{columns, WALL_COLUMNS};
use texsim::commands::sweep::plot::{font, pareto_front};
use texsim::commands::sweep::{merge, sweep, Grid, Row, SweepOptions};

fn trace() -> PathBuf {
    crate::common::repo().join("traces/checker-plane.trace")
}

/// 2 filters × 2 probe caps = 4 combinations; footprint with 3 probes is refused by the model
/// validation (not a power of two), so 3 runs.
const SMALL: &str = r#"
base = "d3d11"
[values]
"filter.kind" = ["trilinear", "footprint"]
"filter.max_probes" = [3, 4]
"#;

fn write_grid(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn opts(grid: &Path, out: &Path) -> SweepOptions {
    let mut o = SweepOptions::new(vec![trace()], grid.to_path_buf(), out.to_path_buf());
    o.plots = false;
    o
}

fn no_wall(rows: &[Row]) -> Vec<Row> {
    rows.iter().map(Row::without_wall_time).collect()
}

/// The CSV without its wall-time columns.
fn csv_no_wall(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !WALL_COLUMNS.contains(&header[i]))
        .collect();
    std::iter::once(header.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        .chain(lines.map(|l| l.split(',').map(String::from).collect()))
        .map(|cells: Vec<String>| keep.iter().map(|&i| cells[i].clone()).collect())
        .collect()
}

#[test]
fn csv_and_json_have_one_row_per_valid_run() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "small.toml", SMALL);
    let out = dir.path().join("res.csv");
    let mut o = opts(&grid, &out);
    o.plots = true;
    let s = sweep(&o).unwrap();
    // Run r is combination r of the product (one trace): the skipped combination 2 leaves a gap.
    assert_eq!((s.combinations, s.models, s.runs_in_grid), (4, 3, 4));
    assert_eq!((s.ran, s.resumed), (3, 0));
    assert_eq!(s.skipped.len(), 1, "{:?}", s.skipped);
    assert_eq!(s.skipped[0].1, 1);
    assert!(
        s.skipped[0].0.contains("filter.max_probes") && s.skipped[0].0.contains("power of two"),
        "{:?}",
        s.skipped
    );

    // CSV: the header and one line per run in grid order.
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let keys = vec!["filter.kind".to_string(), "filter.max_probes".to_string()];
    assert_eq!(lines[0], columns(&keys).join(","));
    for c in [
        "final_bit_exact_share",
        "color_max_ulp",
        "psnr_db",
        "band_psnr_db",
        "mean_error",
        "cycles_per_fragment",
        "texel_reads_per_fragment",
        "probes_per_fragment",
        "l1_misses",
        "memory_bytes",
        "saturations",
        "wall_seconds",
    ] {
        assert!(lines[0].split(',').any(|h| h == c), "column {c} missing");
    }
    assert_eq!(lines.len(), 4);
    let ncol = lines[0].split(',').count();
    let expect = [
        ("0", "trilinear", "3"),
        ("1", "trilinear", "4"),
        ("3", "footprint", "4"),
    ];
    for (line, (run, kind, probes)) in lines[1..].iter().zip(expect) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), ncol, "{line}");
        assert_eq!(
            (cells[0], cells[4], cells[5]),
            (run, kind, probes),
            "{line}"
        );
    }

    // The measurements make sense.
    let r = &s.rows;
    assert_eq!(r[2].filter, "footprint-4");
    for row in r {
        assert!(
            row.band_psnr_db.is_finite() && row.band_psnr_db > 10.0,
            "{row:?}"
        );
        assert!(row.final_bit_exact_share > 0.5 && row.final_bit_exact_share <= 1.0);
        assert!(row.cycles_per_fragment > 0.0 && row.memory_bytes > 0 && row.l1_misses > 0);
        // d3d11 has no second cache level.
        assert_eq!((row.l2_accesses, row.l2_misses), (0, 0));
        assert_eq!(row.final_unexplained, 0);
    }
    // The probe cap means nothing to trilinear; footprint assembly costs probes and cycles and
    // buys quality in the horizon band.
    assert_eq!(
        (
            r[0].final_bit_exact_share,
            r[0].band_psnr_db,
            r[0].total_cycles
        ),
        (
            r[1].final_bit_exact_share,
            r[1].band_psnr_db,
            r[1].total_cycles
        )
    );
    assert_ne!(r[0].run_id, r[1].run_id);
    // The cost columns: footprint's probe loop costs gates that trilinear does not have; the
    // probe cap alone changes the count bits of the fragment FIFO and selection, not trilinear.
    for row in r {
        assert!(row.gates > 1e5 && row.storage_bits > 100_000, "{row:?}");
        // Against `wide` (run with the run's filter): a d3d11 image differs from it a little.
        assert!(row.against_psnr_db > 30.0, "{row:?}");
    }
    assert!(r[2].gates > r[0].gates);
    assert_eq!(r[0].gates, r[1].gates);
    assert!(lines[0].contains(",gates,storage_bits,against_psnr_db,"));
    assert!(r[2].probes_per_fragment > r[0].probes_per_fragment);
    assert!(r[2].cycles_per_fragment > r[0].cycles_per_fragment);
    assert!(r[2].band_psnr_db > r[0].band_psnr_db);

    // The JSON holds the same rows, the grid and the skipped combination.
    let f = texsim::commands::sweep::output::read_part(&out).unwrap();
    assert_eq!(f.rows, s.rows);
    assert_eq!(f.grid.keys, keys);
    assert_eq!(f.skipped.len(), 1);
    assert_eq!(f.runs_in_grid, 4);
    assert!(f
        .pareto
        .iter()
        .any(|p| p.metric == "band_psnr_db" && p.runs == vec![0, 3]));

    // Plots, PNG and SVG, when a font is there.
    if font().is_some() {
        for name in [
            "psnr-vs-cycles",
            "exact-vs-cycles",
            "psnr-vs-gates",
            "exact-vs-storage",
            "psnr-vs-memory",
        ] {
            for ext in ["png", "svg"] {
                let p = dir.path().join(format!("res-checker-plane-{name}.{ext}"));
                assert!(s.plots.contains(&p), "{p:?} not in {:?}", s.plots);
                let bytes = std::fs::read(&p).unwrap();
                match ext {
                    "png" => assert_eq!(&bytes[..4], b"\x89PNG"),
                    _ => assert!(String::from_utf8_lossy(&bytes).contains("<svg")),
                }
            }
        }
    } else {
        assert!(s.plot_note.unwrap().contains("TEXSIM_FONT"));
    }
}

#[test]
fn a_rerun_skips_finished_runs() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "small.toml", SMALL);
    let out = dir.path().join("res.csv");
    let first = sweep(&opts(&grid, &out)).unwrap();
    assert_eq!((first.ran, first.resumed), (3, 0));
    let journal = std::fs::read_to_string(&first.journal).unwrap();
    assert_eq!(journal.lines().count(), 3);

    // Everything finished: nothing runs again, and the rows are the journal's.
    let again = sweep(&opts(&grid, &out)).unwrap();
    assert_eq!((again.ran, again.resumed), (0, 3));
    assert_eq!(again.rows, first.rows);

    // Interrupted after one run, in the middle of writing the second line.
    let mut lines = journal.lines();
    let torn = format!("{}\n{{\"run\":1,\"run_id\":\"", lines.next().unwrap());
    std::fs::write(&first.journal, torn).unwrap();
    std::fs::remove_file(&out).unwrap();
    let resumed = sweep(&opts(&grid, &out)).unwrap();
    assert_eq!((resumed.ran, resumed.resumed), (2, 1));
    assert_eq!(no_wall(&resumed.rows), no_wall(&first.rows));
    assert_eq!(
        std::fs::read_to_string(&first.journal)
            .unwrap()
            .lines()
            .count(),
        3
    );

    // --fresh discards the journal.
    let mut o = opts(&grid, &out);
    o.fresh = true;
    let fresh = sweep(&o).unwrap();
    assert_eq!((fresh.ran, fresh.resumed), (3, 0));
    assert_eq!(no_wall(&fresh.rows), no_wall(&first.rows));

    // A grid extended by one value reuses the runs it shares with the old one.
    let bigger = SMALL.replace("[3, 4]", "[3, 4, 8]");
    let grid2 = write_grid(dir.path(), "small.toml", &bigger);
    let ext = sweep(&opts(&grid2, &out)).unwrap();
    assert_eq!(ext.runs_in_grid, 6);
    assert_eq!((ext.ran, ext.resumed), (2, 3));
}

#[test]
fn shards_merge_to_the_unsharded_result() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "small.toml", SMALL);
    let whole = sweep(&opts(&grid, &dir.path().join("whole.csv"))).unwrap();
    let mut parts = Vec::new();
    for i in 0..2 {
        let out = dir.path().join(format!("part{i}.csv"));
        let mut o = opts(&grid, &out);
        o.shard = Some((i, 2));
        let s = sweep(&o).unwrap();
        assert_eq!(s.runs_in_grid, 4);
        // Shard 0 has runs 0 and 2 (combination 2 is skipped), shard 1 runs 1 and 3.
        assert_eq!(s.selected, if i == 0 { 1 } else { 2 });
        assert!(s.rows.iter().all(|r| r.run % 2 == i));
        parts.push(out);
    }
    // A CSV or its JSON names a part.
    let merged_csv = dir.path().join("merged.csv");
    let m = merge(
        &[parts[1].with_extension("json"), parts[0].clone()],
        &merged_csv,
        false,
    )
    .unwrap();
    assert_eq!(no_wall(&m.rows), no_wall(&whole.rows));
    assert_eq!(csv_no_wall(&merged_csv), csv_no_wall(&whole.csv));

    // Missing a shard is refused, and so is a part of another grid.
    let e = merge(&parts[..1], &dir.path().join("half.csv"), false).unwrap_err();
    assert!(format!("{e:#}").contains("missing 2"), "{e:#}");
    let other = write_grid(
        dir.path(),
        "other.toml",
        &SMALL.replace("\"d3d11\"", "\"vulkan-core\""),
    );
    let mut o = opts(&other, &dir.path().join("other1.csv"));
    o.shard = Some((1, 2));
    sweep(&o).unwrap();
    let e = merge(
        &[parts[0].clone(), dir.path().join("other1.csv")],
        &dir.path().join("bad.csv"),
        false,
    )
    .unwrap_err();
    assert!(format!("{e:#}").contains("another grid"), "{e:#}");
    assert!(!dir.path().join("bad.csv").exists());
}

#[test]
fn bad_grid_keys_are_refused_up_front_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("\"lod.lamda.frac_bits\" = [4, 6]", "lod.lamda.frac_bits"),
        (
            "\"sampler.texel_coord.frac_bit\" = [4]",
            "sampler.texel_coord.frac_bit",
        ),
        (
            "\"filter.kind\" = [\"trilinear\", \"trilnear\"]",
            "filter.kind",
        ),
        ("\"filter.kind.x\" = [1]", "filter.kind.x"),
        ("\"timing.l1.size_bytes\" = []", "timing.l1.size_bytes"),
        // A value no combination accepts is refused too (a grid typo, not a skipped run).
        ("\"lod.lambda.frac_bits\" = [4, 99]", "lod.lambda.frac_bits"),
        ("\"filter.kind\" = [\"ewa\"]", "filter.kind"),
    ];
    for (n, (line, key)) in cases.iter().enumerate() {
        let text = format!("base = \"d3d11\"\n[values]\n\"filter.max_probes\" = [2, 4]\n{line}\n");
        let grid = write_grid(dir.path(), &format!("bad{n}.toml"), &text);
        let out = dir.path().join(format!("bad{n}.csv"));
        let e = sweep(&opts(&grid, &out)).unwrap_err();
        let msg = format!("{e:#}");
        assert!(msg.contains(&format!("`{key}`")), "{line}: {msg}");
        // Nothing ran and nothing was written.
        assert!(!out.exists() && !dir.path().join(format!("bad{n}.csv.journal")).exists());
    }
    // An exclude rule may only name swept keys.
    let text = format!("{SMALL}\n[[exclude]]\n\"lod.lambda.frac_bits\" = 4\n");
    let grid = write_grid(dir.path(), "bad-exclude.toml", &text);
    let e = sweep(&opts(&grid, &dir.path().join("x.csv"))).unwrap_err();
    assert!(format!("{e:#}").contains("`lod.lambda.frac_bits`"), "{e:#}");
}

#[test]
fn rows_are_the_same_with_1_and_2_threads() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "small.toml", SMALL);
    let mut results = Vec::new();
    for n in [1, 2] {
        let out = dir.path().join(format!("t{n}.csv"));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        let s = pool.install(|| sweep(&opts(&grid, &out))).unwrap();
        assert_eq!(s.ran, 3);
        results.push((no_wall(&s.rows), csv_no_wall(&out)));
    }
    assert_eq!(results[0], results[1]);
}

#[test]
fn grids_expand_in_file_order() {
    let text = r#"
base = "d3d11"
set = ["timing.l1.ways=8"]
[values]
"sampler.texel_coord.frac_bits" = [4, 8]
filter.kind = ["trilinear", "footprint"]
"lod.lambda.frac_bits" = 6
[[exclude]]
"filter.kind" = "footprint"
"sampler.texel_coord.frac_bits" = [4]
"#;
    let g = Grid::from_toml_str(text, Path::new("inline.toml")).unwrap();
    let keys: Vec<&str> = g.keys.iter().map(|k| k.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "sampler.texel_coord.frac_bits",
            "filter.kind",
            "lod.lambda.frac_bits"
        ]
    );
    assert_eq!(g.base.timing.l1.ways, 8);
    assert_eq!(g.combinations(), 4);
    let (models, skipped) = g.expand().unwrap();
    let got: Vec<String> = models
        .iter()
        .map(|m| g.overrides(&m.values).join(" "))
        .collect();
    assert_eq!(
        got,
        [
            "sampler.texel_coord.frac_bits=4 filter.kind=\"trilinear\" lod.lambda.frac_bits=6",
            "sampler.texel_coord.frac_bits=8 filter.kind=\"trilinear\" lod.lambda.frac_bits=6",
            "sampler.texel_coord.frac_bits=8 filter.kind=\"footprint\" lod.lambda.frac_bits=6",
        ]
    );
    assert_eq!(models[2].model.sampler.texel_coord.frac_bits, 8);
    assert_eq!(skipped.len(), 1);
    assert!(skipped[0].reason.contains("exclude rule 1"));
    // The same grid written differently has the same fingerprint; another value does not.
    let again = Grid::from_toml_str(text, Path::new("elsewhere/inline.toml")).unwrap();
    assert_eq!(again.hash, g.hash);
    let other =
        Grid::from_toml_str(&text.replace("[4, 8]", "[4, 6]"), Path::new("x.toml")).unwrap();
    assert_ne!(other.hash, g.hash);
}

#[test]
fn the_pareto_front_keeps_the_cheapest_point_of_each_quality_step() {
    // (cycles, quality)
    let pts = [
        (1.0, 18.0),
        (1.0, 17.0), // same cost, worse
        (1.5, 17.5), // dearer and worse than the first
        (2.0, 25.0),
        (2.0, 25.0), // a tie: the first one is kept
        (3.0, 24.0),
        (4.0, 31.0),
        (f64::NAN, 40.0),
    ];
    assert_eq!(pareto_front(&pts), vec![0, 3, 6]);
}

#[test]
fn a_second_cache_level_has_its_own_columns() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(
        dir.path(),
        "l2.toml",
        r#"
base = "d3d11"
set = ["timing.l2={ size_bytes = 8192, ways = 8, latency_cycles = 20 }"]
[values]
"filter.kind" = ["footprint"]
"timing.l1.size_bytes" = [2048, 16384]
"#,
    );
    let out = dir.path().join("l2.csv");
    let s = sweep(&opts(&grid, &out)).unwrap();
    assert_eq!(s.rows.len(), 2);
    for row in &s.rows {
        // Every L1 miss looks the line up in the L2; some of those miss too.
        assert_eq!(row.l2_accesses, row.l1_misses, "{row:?}");
        assert!(
            row.l2_misses > 0 && row.l2_misses < row.l2_accesses,
            "{row:?}"
        );
    }
    // A smaller L1 sends more to the L2.
    assert!(s.rows[0].l2_accesses > s.rows[1].l2_accesses);
    let header = std::fs::read_to_string(&out).unwrap();
    let header = header.lines().next().unwrap();
    assert!(header.contains(",l2_accesses,l2_misses,"), "{header}");
}

#[test]
fn the_output_may_be_named_by_its_json_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "small.toml", SMALL);
    let s = sweep(&opts(&grid, &dir.path().join("res.json"))).unwrap();
    assert_eq!(s.rows.len(), 3);
    let csv = std::fs::read_to_string(dir.path().join("res.csv")).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("res.json")).unwrap())
            .unwrap();
    assert_eq!(csv.lines().count(), 4);
    assert_eq!(json["rows"].as_array().unwrap().len(), 3);
    let err = sweep(&opts(&grid, &dir.path().join("res.txt"))).unwrap_err();
    assert!(format!("{err:#}").contains(".csv or .json"), "{err:#}");
    assert!(!dir.path().join("res.txt").exists());
}

/// Filter × L1 size × a cost figure: 8 models with 2 functional parts (one per filter).
const TIMING_ONLY: &str = r#"
base = "d3d11"
set = ["filter.max_probes=4"]
[values]
"filter.kind" = ["trilinear", "footprint"]
"timing.l1.size_bytes" = [1024, 16384]
"cost.full_adder_ge" = [7.0, 9.0]
"#;

#[test]
fn timing_only_runs_reuse_and_give_the_rows_of_a_full_recompute() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "timing.toml", TIMING_ONLY);
    let reused = sweep(&opts(&grid, &dir.path().join("reused.csv"))).unwrap();
    let mut o = opts(&grid, &dir.path().join("full.csv"));
    o.reuse = false;
    let full = sweep(&o).unwrap();
    // One run per filter measures its compare and quality; the other 6 reuse them.
    assert_eq!((reused.ran, reused.reused), (8, 6));
    assert_eq!((full.ran, full.reused), (8, 0));
    assert_eq!(no_wall(&reused.rows), no_wall(&full.rows));
    assert_eq!(
        csv_no_wall(&dir.path().join("reused.csv")),
        csv_no_wall(&dir.path().join("full.csv"))
    );
    // The JSON too, apart from the wall times.
    let json_rows = |name: &str| -> Vec<serde_json::Value> {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(name)).unwrap()).unwrap();
        let mut rows = v["rows"].as_array().unwrap().clone();
        for r in &mut rows {
            for w in WALL_COLUMNS {
                r.as_object_mut().unwrap().remove(*w);
            }
        }
        rows
    };
    assert_eq!(json_rows("reused.json"), json_rows("full.json"));
    // What the reused runs took is theirs where it should be: the cache size moves the
    // cycles and misses, the cost figure the gates, within each filter.
    let r = &reused.rows;
    assert!(r[0].l1_misses > r[2].l1_misses, "1 KiB vs 16 KiB L1");
    assert_ne!(r[0].total_cycles, r[2].total_cycles);
    assert!(r[1].gates > r[0].gates, "full adders at 9 vs 7 GE");
    assert_eq!(r[0].final_bit_exact_share, r[3].final_bit_exact_share);
    assert_ne!(r[0].filter, r[4].filter);
    assert_ne!(r[0].band_psnr_db, r[4].band_psnr_db);
}

/// A one-run grid for the command-line tests.
const ONE: &str = r#"
base = "d3d11"
[values]
"filter.kind" = ["trilinear"]
"#;

fn sweep_cli(args: &[&str]) -> crate::common::Run {
    let mut all = vec!["sweep", "--no-plots", "--threads", "2"];
    all.extend_from_slice(args);
    let r = crate::common::texsim(&all);
    assert_eq!(r.code, Some(0), "texsim {all:?}: {}{}", r.stdout, r.stderr);
    r
}

#[test]
fn a_second_invocation_on_the_same_scene_renders_no_truth() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "one.toml", ONE);
    let cache = dir.path().join("cache");
    let (t, g, c) = (
        trace().display().to_string(),
        grid.display().to_string(),
        cache.display().to_string(),
    );
    let out = |n: &str| dir.path().join(n).display().to_string();
    let first = sweep_cli(&[&t, "--grid", &g, "-o", &out("a.csv"), "--truth-cache", &c]);
    assert!(
        first.stdout.contains("truth: rendered from"),
        "{}",
        first.stdout
    );
    // Not on a terminal: progress lines on stderr.
    assert!(first.stderr.contains("sweep: 1/1 runs"), "{}", first.stderr);
    let files = crate::common::listing(&cache);
    assert_eq!(files.len(), 1, "{files:?}");

    let second = sweep_cli(&[&t, "--grid", &g, "-o", &out("b.csv"), "--truth-cache", &c]);
    assert!(
        second.stdout.contains("via the truth cache") && !second.stdout.contains("rendered"),
        "{}",
        second.stdout
    );
    assert_eq!(
        csv_no_wall(&dir.path().join("a.csv")),
        csv_no_wall(&dir.path().join("b.csv"))
    );

    // Any change to the scene's text is another truth; a cache file that does not read back
    // is rendered again.
    let tdir = dir.path().join("copy");
    std::fs::create_dir(&tdir).unwrap();
    std::fs::copy(trace(), tdir.join("checker-plane.trace")).unwrap();
    let scene =
        std::fs::read_to_string(crate::common::repo().join("traces/scenes/checker-plane.toml"))
            .unwrap();
    std::fs::write(
        tdir.join("checker-plane.toml"),
        format!("{scene}\n# edited\n"),
    )
    .unwrap();
    let t2 = tdir.join("checker-plane.trace").display().to_string();
    let third = sweep_cli(&[&t2, "--grid", &g, "-o", &out("c.csv"), "--truth-cache", &c]);
    assert!(
        third.stdout.contains("truth: rendered from scene file"),
        "{}",
        third.stdout
    );
    assert_eq!(crate::common::listing(&cache).len(), 2);
    let f = cache.join(files.iter().next().unwrap());
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() - 8]).unwrap();
    let fourth = sweep_cli(&[&t, "--grid", &g, "-o", &out("d.csv"), "--truth-cache", &c]);
    assert!(
        fourth.stdout.contains("truth: rendered from"),
        "{}",
        fourth.stdout
    );
    assert_eq!(std::fs::read(&f).unwrap(), bytes, "rewritten whole");
}

#[test]
fn a_truth_file_or_a_scene_elsewhere_can_be_given() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write_grid(dir.path(), "one.toml", ONE);
    let g = grid.display().to_string();
    // A scene that is not built in, kept away from its trace.
    let scene =
        std::fs::read_to_string(crate::common::repo().join("traces/scenes/checker-plane.toml"))
            .unwrap()
            .replace("name = \"checker-plane\"", "name = \"elsewhere-plane\"")
            .replace("width = 256\nheight = 256", "width = 64\nheight = 64");
    for d in ["scenes", "traces"] {
        std::fs::create_dir(dir.path().join(d)).unwrap();
    }
    let scene_path = dir.path().join("scenes/elsewhere-plane.toml");
    std::fs::write(&scene_path, scene).unwrap();
    let trace_path = dir.path().join("traces/elsewhere-plane.trace");
    let (s, t) = (
        scene_path.display().to_string(),
        trace_path.display().to_string(),
    );
    let r = crate::common::texsim(&["record", &s, "-o", &t]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let out = |n: &str| dir.path().join(n).display().to_string();

    let r = crate::common::texsim(&[
        "sweep",
        &t,
        "--grid",
        &g,
        "-o",
        &out("x.csv"),
        "--no-truth-cache",
    ]);
    assert_ne!(r.code, Some(0));
    assert!(r.stderr.contains("--scene FILE"), "{}", r.stderr);
    assert!(!dir.path().join("x.csv").exists());

    let rendered = sweep_cli(&[
        &t,
        "--grid",
        &g,
        "-o",
        &out("s.csv"),
        "--scene",
        &s,
        "--no-truth-cache",
    ]);
    assert!(
        rendered.stdout.contains("truth: rendered from --scene"),
        "{}",
        rendered.stdout
    );

    // A truth rendered by `texsim truth`: nothing is rendered, and the quality is the same up
    // to the EXR's f32 rounding.
    let exr = out("truth.exr");
    let r = crate::common::texsim(&["truth", &s, "-o", &exr]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let cache = dir.path().join("cache");
    let c = cache.display().to_string();
    let given = sweep_cli(&[
        &t,
        "--grid",
        &g,
        "-o",
        &out("f.csv"),
        "--truth",
        &exr,
        "--truth-cache",
        &c,
    ]);
    assert!(
        given.stdout.contains("truth: read from"),
        "{}",
        given.stdout
    );
    assert!(crate::common::listing(&cache).is_empty());
    let psnr = |n: &str| -> f64 {
        let f: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(n)).unwrap()).unwrap();
        f["rows"][0]["band_psnr_db"].as_f64().unwrap()
    };
    let (a, b) = (psnr("s.json"), psnr("f.json"));
    assert!(a.is_finite() && (a - b).abs() < 0.01, "{a} vs {b}");
    // Two traces need two truth files.
    let r = crate::common::texsim(&[
        "sweep",
        &t,
        &t,
        "--grid",
        &g,
        "-o",
        &out("y.csv"),
        "--truth",
        &exr,
    ]);
    assert_ne!(r.code, Some(0));
    assert!(r.stderr.contains("one per trace"), "{}", r.stderr);
}

/// `trace.order` in the middle of the product: 2 filters × 3 orders × 2 L1 sizes on puzzle.
const ORDERS: &str = r#"
base = "d3d11"
set = ["filter.max_probes=4"]
[values]
"filter.kind" = ["trilinear", "footprint"]
"trace.order" = ["scanline", "tiled", "morton"]
"timing.l1.size_bytes" = [2048, 16384]
"#;

/// The same grid without the order: for the hand-recorded traces.
const ORDERS_BY_HAND: &str = r#"
base = "d3d11"
set = ["filter.max_probes=4"]
[values]
"filter.kind" = ["trilinear", "footprint"]
"timing.l1.size_bytes" = [2048, 16384]
"#;

/// A CSV as rows of (column, cell), the columns named in `drop` left out.
fn csv_cells(path: &Path, drop: &[&str]) -> Vec<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .filter(|(h, _)| !drop.contains(h) && !WALL_COLUMNS.contains(h))
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect()
}

#[test]
fn a_swept_fragment_order_gives_the_rows_of_hand_recorded_traces() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The committed puzzle trace (scanline), away from its scene: the built-in scene records it.
    let given = d.join("puzzle.trace");
    std::fs::copy(crate::common::trace_path("puzzle"), &given).unwrap();
    let grid = write_grid(d, "orders.toml", ORDERS);
    let mut o = SweepOptions::new(vec![given.clone()], grid.clone(), d.join("orders.csv"));
    o.plots = false;
    let swept = sweep(&o).unwrap();
    // Scanline is the trace as given; tiled and Morton are recorded, once each.
    let rec: Vec<&str> = swept
        .recorded
        .iter()
        .map(|r| texsim::commands::sweep::grid::order_name(r.order))
        .collect();
    assert_eq!(rec, ["tiled", "morton"]);
    assert!(swept
        .recorded
        .iter()
        .all(|r| r.scene == "built-in scene `puzzle`"));
    // One compare per filter: the other 10 runs (other orders, other L1) reuse it.
    assert_eq!((swept.ran, swept.reused), (12, 10));

    // The same traces recorded by hand, beside the given one, swept without the order key.
    let mut traces = vec![given.clone()];
    for order in ["tiled", "morton"] {
        let t = d.join(format!("puzzle-{order}.trace"));
        let r = crate::common::texsim(&[
            "record",
            "puzzle",
            "--order",
            order,
            "-o",
            &t.display().to_string(),
        ]);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        traces.push(t);
    }
    let hand_grid = write_grid(d, "by-hand.toml", ORDERS_BY_HAND);
    let mut o = SweepOptions::new(traces, hand_grid, d.join("by-hand.csv"));
    o.plots = false;
    o.reuse = false;
    let hand = sweep(&o).unwrap();
    assert_eq!(hand.ran, 12);

    // Row for row: run (filter f, order k, L1 l) of the order sweep is run (trace k, filter f,
    // L1 l) of the hand sweep; every column but the run index, the trace's name and the key
    // columns is the same, the run id too (the recorded bytes are those of `texsim record`).
    let a = csv_cells(&d.join("orders.csv"), &["run", "trace", "trace.order"]);
    let b = csv_cells(&d.join("by-hand.csv"), &["run", "trace"]);
    assert_eq!((a.len(), b.len()), (12, 12));
    let orders = ["scanline", "tiled", "morton"];
    let swept_csv = csv_cells(&d.join("orders.csv"), &[]);
    for f in 0..2 {
        for (k, order) in orders.iter().enumerate() {
            for l in 0..2 {
                let (i, j) = (f * 6 + k * 2 + l, k * 4 + f * 2 + l);
                assert_eq!(a[i], b[j], "order sweep run {i} vs hand-recorded run {j}");
                assert_eq!(swept_csv[i]["trace.order"], *order);
                assert_eq!(swept_csv[i]["trace"], given.display().to_string());
            }
        }
    }
    // The order moves the cycles and the cache traffic, not the image: the functional columns
    // are the same in every order; with the 2 KiB L1 the misses and cycles are not.
    let r = &swept.rows;
    for f in 0..2 {
        let (scan, tiled, morton) = (&r[f * 6], &r[f * 6 + 2], &r[f * 6 + 4]);
        assert_eq!(scan.band_psnr_db, tiled.band_psnr_db);
        assert_eq!(scan.final_bit_exact_share, morton.final_bit_exact_share);
        assert_ne!(scan.l1_misses, tiled.l1_misses, "filter {f}");
        assert_ne!(tiled.l1_misses, morton.l1_misses, "filter {f}");
        assert_ne!(scan.total_cycles, morton.total_cycles, "filter {f}");
        assert_ne!(scan.run_id, tiled.run_id);
        assert_ne!(tiled.run_id, morton.run_id);
    }

    // A rerun records again, to the same bytes: every run comes from the journal.
    let mut o = SweepOptions::new(vec![given.clone()], grid, d.join("orders.csv"));
    o.plots = false;
    let again = sweep(&o).unwrap();
    assert_eq!((again.resumed, again.ran), (12, 0));
    assert_eq!(no_wall(&again.rows), no_wall(&swept.rows));
}

#[test]
fn a_swept_order_needs_the_scene_and_names_what_it_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let g = write_grid(
        d,
        "o.toml",
        "base = \"d3d11\"\n[values]\n\"trace.order\" = [\"tiled\"]\n",
    )
    .display()
    .to_string();
    // A scene that is not built in, kept away from its trace (recorded in scanline order).
    let scene =
        std::fs::read_to_string(crate::common::repo().join("traces/scenes/checker-plane.toml"))
            .unwrap()
            .replace("name = \"checker-plane\"", "name = \"elsewhere-plane\"")
            .replace("width = 256\nheight = 256", "width = 64\nheight = 64");
    for sub in ["scenes", "traces"] {
        std::fs::create_dir(d.join(sub)).unwrap();
    }
    let s = d.join("scenes/elsewhere-plane.toml");
    std::fs::write(&s, &scene).unwrap();
    let t = d.join("traces/elsewhere-plane.trace");
    let (s, t) = (s.display().to_string(), t.display().to_string());
    let r = crate::common::texsim(&["record", &s, "-o", &t]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let out = |n: &str| d.join(n).display().to_string();

    // Without the truth, the scene is still needed to record the tiled trace.
    let r = crate::common::texsim(&[
        "sweep",
        &t,
        "--grid",
        &g,
        "-o",
        &out("x.csv"),
        "--no-truth",
        "--no-plots",
    ]);
    assert_eq!(r.code, Some(2), "{}{}", r.stdout, r.stderr);
    assert!(
        r.stderr.contains("`trace.order`")
            && r.stderr.contains("in tiled order")
            && r.stderr.contains("--scene FILE"),
        "{}",
        r.stderr
    );
    assert!(!d.join("x.csv").exists());
    // Another scene of the same name records another trace: refused, saying so.
    let other = d.join("other/elsewhere-plane.toml");
    std::fs::create_dir(d.join("other")).unwrap();
    std::fs::write(
        &other,
        scene.replace("fov_y_deg = 60.0", "fov_y_deg = 50.0"),
    )
    .unwrap();
    let r = crate::common::texsim(&[
        "sweep",
        &t,
        "--grid",
        &g,
        "-o",
        &out("y.csv"),
        "--no-truth",
        "--no-plots",
        "--scene",
        &other.display().to_string(),
    ]);
    assert_eq!(r.code, Some(2), "{}{}", r.stdout, r.stderr);
    assert!(r.stderr.contains("records another trace"), "{}", r.stderr);

    // With the scene: recorded, and the progress lines and the summary say so.
    let ok = sweep_cli(&[
        &t,
        "--grid",
        &g,
        "-o",
        &out("z.csv"),
        "--no-truth",
        "--scene",
        &s,
    ]);
    assert!(
        ok.stdout.contains(&format!(
            "trace: recorded {t} in tiled order from --scene {s}"
        )),
        "{}",
        ok.stdout
    );
    assert!(
        ok.stderr.contains("sweep: recording") && ok.stderr.contains("sweep: recorded"),
        "{}",
        ok.stderr
    );
    let csv = std::fs::read_to_string(d.join("z.csv")).unwrap();
    assert!(
        csv.lines().next().unwrap().contains(",trace.order,"),
        "{csv}"
    );
    assert!(csv.lines().nth(1).unwrap().contains(",tiled,"), "{csv}");
    // No recorded trace is left behind beside the outputs or the trace.
    assert_eq!(
        crate::common::listing(&d.join("traces")).len(),
        1,
        "{:?}",
        crate::common::listing(&d.join("traces"))
    );

    // Bad order values and other `trace.*` keys are refused with the grid, naming the key.
    for (text, want) in [
        (
            "\"trace.order\" = [\"zigzag\"]",
            "`trace.order` = \"zigzag\"",
        ),
        ("\"trace.order\" = [3]", "unknown fragment order"),
        (
            "\"trace.width\" = [64]",
            "the only trace key is `trace.order`",
        ),
    ] {
        let p = d.join("bad.toml");
        std::fs::write(&p, format!("base = \"d3d11\"\n[values]\n{text}\n")).unwrap();
        let e = Grid::load(&p).unwrap_err();
        assert!(format!("{e:#}").contains(want), "{text}: {e:#}");
    }
    // The order is a key of the product like any (exclude rules may name it), and no model
    // override: two orders of one filter are the same model.
    let p = d.join("excl.toml");
    std::fs::write(
        &p,
        "base = \"d3d11\"\n[values]\n\"trace.order\" = [\"scanline\", \"morton\"]\n\"filter.kind\" = [\"trilinear\", \"footprint\"]\n[[exclude]]\n\"trace.order\" = \"morton\"\n\"filter.kind\" = \"footprint\"\n",
    )
    .unwrap();
    let grid = Grid::load(&p).unwrap();
    let (models, skipped) = grid.expand().unwrap();
    assert_eq!((models.len(), skipped.len()), (3, 1));
    assert_eq!(skipped[0].combo, 3);
    let order = |m: &texsim::commands::sweep::grid::ModelSpec| {
        texsim::commands::sweep::grid::order_name(grid.order_of(&m.values).unwrap())
    };
    assert_eq!(
        models.iter().map(order).collect::<Vec<_>>(),
        ["scanline", "scanline", "morton"]
    );
    assert_eq!(models[0].fingerprint, models[2].fingerprint);
    assert_eq!(
        grid.model_overrides(&models[2].values),
        ["filter.kind=\"trilinear\""]
    );
}
