//! The plots that answer the width question: the floor and tolerance lines, a colour and a
//! legend entry per varied key, a set of plots per trace, `--tolerance` checked, and the plot
//! `narrow` writes. Small grids on checker-plane (the truth is rendered once per process).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use texsim::commands::narrow::{KeyResult, NarrowSummary};
use texsim::commands::narrow_plot::{plot_base, plotted_keys, write_plot};
use texsim::commands::sweep::plot::{colour_group, floor_lines, font};
use texsim::commands::sweep::{sweep, SweepOptions};

fn trace() -> PathBuf {
    crate::common::repo().join("traces/checker-plane.trace")
}

/// Two keys, each narrowed alone: the base, sub-texel 4 bits, LOD fraction 4 bits (3 runs).
const ONE_AT_A_TIME: &str = r#"
base = "d3d11"
[values]
"sampler.texel_coord.frac_bits" = [4, 8]
"lod.lambda.frac_bits" = [4, 8]
[[exclude]]
"sampler.texel_coord.frac_bits" = 4
"lod.lambda.frac_bits" = 4
"#;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The horizontal polylines of one stroke colour in an SVG: (y, x extent) of each.
fn horizontal_lines(svg: &str, stroke: &str) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for el in svg.split('<').filter(|e| e.starts_with("polyline")) {
        if !el.contains(&format!("stroke=\"{stroke}\"")) {
            continue;
        }
        let Some(pts) = el
            .split("points=\"")
            .nth(1)
            .and_then(|p| p.split('"').next())
        else {
            continue;
        };
        let xy: Vec<(f64, f64)> = pts
            .split_whitespace()
            .filter_map(|p| {
                let (x, y) = p.split_once(',')?;
                Some((x.parse().ok()?, y.parse().ok()?))
            })
            .collect();
        if xy.len() >= 2 && xy.iter().all(|p| p.1 == xy[0].1) {
            let (lo, hi) = xy
                .iter()
                .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
            out.push((xy[0].1, hi - lo));
        }
    }
    out
}

#[test]
fn each_run_is_coloured_by_its_key_and_the_tolerance_line_is_below_the_floor() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "one.toml", ONE_AT_A_TIME);
    let out = dir.path().join("res.csv");
    let mut o = SweepOptions::new(vec![trace()], grid, out.clone());
    o.against = None;
    o.tolerance_db = Some(0.5);
    let s = sweep(&o).unwrap();
    assert_eq!(s.rows.len(), 3);

    // The base's values are in the JSON; each run differs from them in one key, or none.
    let f = texsim::commands::sweep::output::read_part(&out).unwrap();
    let texel = "sampler.texel_coord.frac_bits";
    let lambda = "lod.lambda.frac_bits";
    assert_eq!(f.grid.base_values[texel], serde_json::json!(8));
    assert_eq!(f.grid.base_values[lambda], serde_json::json!(8));
    let groups: Vec<String> = s
        .rows
        .iter()
        .map(|r| colour_group(&f.grid.keys, &f.grid.base_values, false, r))
        .collect();
    assert_eq!(
        groups,
        [
            "sampler.texel_coord.frac_bits",
            "lod.lambda.frac_bits",
            "base"
        ]
    );
    // Without the base's values (a JSON of an older version): by filter.
    assert_eq!(
        colour_group(&f.grid.keys, &BTreeMap::new(), false, &s.rows[0]),
        "trilinear"
    );

    // The floor is the float reference's band PSNR (the same for every width), the tolerance
    // line that minus 0.5 dB.
    let rows: Vec<_> = s.rows.iter().collect();
    let lines = floor_lines(&rows, Some(0.5));
    assert_eq!(lines.len(), 2);
    let floor = s.rows[2].float_band_psnr_db;
    assert!(floor.is_finite());
    assert_eq!(lines[0].y, floor);
    assert!((lines[1].y - (floor - 0.5)).abs() < 1e-12);
    assert!(floor_lines(&rows, None).len() == 1);

    if font().is_none() {
        assert!(s.plot_note.unwrap().contains("TEXSIM_FONT"));
        return;
    }
    let svg =
        std::fs::read_to_string(dir.path().join("res-checker-plane-psnr-vs-gates.svg")).unwrap();
    // The legend names both keys, the base, the floor and the tolerance.
    for text in [
        texel,
        lambda,
        "floor: float reference vs truth",
        "tolerance: floor − 0.5 dB",
    ] {
        assert!(svg.contains(text), "{text} not in the legend");
    }
    // plotters writes a text's content on a line of its own.
    assert!(
        svg.lines().any(|l| l.trim() == "base"),
        "base not in the legend"
    );
    // Drawn across the plot: the tolerance line (red) below the floor (grey, dashed).
    let tol: Vec<_> = horizontal_lines(&svg, "#C80000")
        .into_iter()
        .filter(|l| l.1 > 200.0)
        .collect();
    let floor_y: Vec<f64> = horizontal_lines(&svg, "#5A5A5A")
        .into_iter()
        .map(|l| l.0)
        .collect();
    assert_eq!(tol.len(), 1, "one tolerance line across the plot");
    // The dashes of the floor share one y (the legend's sample has its own).
    let fy = floor_y
        .iter()
        .copied()
        .max_by_key(|&y| floor_y.iter().filter(|&&z| z == y).count())
        .unwrap();
    let dashes = floor_y.iter().filter(|&&y| y == fy).count();
    assert!(dashes > 10, "the floor is dashed: {floor_y:?}");
    assert!(tol[0].0 > fy, "the tolerance line is below the floor");
    // The bit-exact plot has neither line.
    let exact =
        std::fs::read_to_string(dir.path().join("res-checker-plane-exact-vs-gates.svg")).unwrap();
    assert!(!exact.contains("tolerance:"));

    // Metric against a key: a legend entry per line, naming the other key's value.
    let key_svg = std::fs::read_to_string(
        dir.path()
            .join("res-checker-plane-sampler-texel_coord-frac_bits.svg"),
    )
    .unwrap();
    for text in ["lod.lambda.frac_bits = 4", "lod.lambda.frac_bits = 8"] {
        assert!(key_svg.contains(text), "{text} not in the legend");
    }
}

#[test]
fn a_bad_tolerance_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "one.toml", ONE_AT_A_TIME);
    let out = dir.path().join("res.csv");
    for bad in [0.0, -1.0, f64::NAN, 61.0] {
        let mut o = SweepOptions::new(vec![trace()], grid.clone(), out.clone());
        o.tolerance_db = Some(bad);
        let e = format!("{:#}", sweep(&o).unwrap_err());
        assert!(e.contains("--tolerance") && e.contains("(0, 60]"), "{e}");
        assert!(!out.exists());
    }
    // And on the command line.
    let o = crate::common::texsim_command()
        .args(["sweep", trace().to_str().unwrap(), "--grid"])
        .arg(&grid)
        .arg("-o")
        .arg(&out)
        .args(["--tolerance=-0.1", "--no-truth"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--tolerance"));
    assert!(!out.exists());
}

#[test]
fn two_traces_of_one_scene_get_their_own_plots() {
    if font().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let grid = write(
        dir.path(),
        "g.toml",
        "base = \"d3d11\"\n[values]\n\"filter.kind\" = [\"trilinear\"]\n",
    );
    let copy = dir.path().join("second.trace");
    std::fs::copy(trace(), &copy).unwrap();
    let out = dir.path().join("res.csv");
    let mut o = SweepOptions::new(vec![trace(), copy], grid, out);
    o.truth = false;
    o.against = None;
    let s = sweep(&o).unwrap();
    assert_eq!(s.rows.len(), 2);
    let mut titles = Vec::new();
    for stem in ["checker-plane", "second"] {
        let p = dir
            .path()
            .join(format!("res-checker-plane-{stem}-exact-vs-cycles.svg"));
        assert!(s.plots.contains(&p), "{p:?} not in {:?}", s.plots);
        let svg = std::fs::read_to_string(&p).unwrap();
        assert!(svg.contains(&format!("checker-plane ({stem})")));
        titles.push(svg);
    }
    assert_ne!(titles[0], titles[1]);
    // No plot mixes the two traces under the scene's name alone.
    assert!(!dir
        .path()
        .join("res-checker-plane-exact-vs-cycles.svg")
        .exists());
}

fn key(k: &str, base: i64, narrowed: i64, gates: f64) -> KeyResult {
    KeyResult {
        key: k.into(),
        base_bits: base,
        narrowed_bits: narrowed,
        gates_saved: gates,
        storage_saved: 0,
    }
}

#[test]
fn the_narrow_plot_lists_the_narrowed_keys_by_gates_saved() {
    let s = NarrowSummary {
        base: "d3d11".into(),
        against: "wide".into(),
        tolerance_db: 0.1,
        per_key: vec![
            key("interp.uv.frac_bits", 40, 13, 750_000.0),
            key("lod.lambda.frac_bits", 8, 8, 0.0),
            key("effects.vector.frac_bits", 20, 9, 2_170_000.0),
            key("sampler.texel_coord.frac_bits", 8, 4, 15_000.0),
        ],
        joint: [("interp.uv.frac_bits".to_string(), 16)].into(),
        widened: vec![],
        base_gates: 15e6,
        narrow_gates: 5e6,
        base_storage_bits: 1000,
        narrow_storage_bits: 900,
        traces: vec![],
        evaluations: 4,
    };
    let order: Vec<&str> = plotted_keys(&s).iter().map(|k| k.key.as_str()).collect();
    // Most gates first; a key left at its base width is not drawn.
    assert_eq!(
        order,
        [
            "effects.vector.frac_bits",
            "interp.uv.frac_bits",
            "sampler.texel_coord.frac_bits"
        ]
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("n.toml");
    assert_eq!(plot_base(&out), dir.path().join("n-keys"));
    if font().is_none() {
        assert!(write_plot(&s, &out).is_err());
        return;
    }
    let files = write_plot(&s, &out).unwrap();
    assert_eq!(
        files,
        [dir.path().join("n-keys.png"), dir.path().join("n-keys.svg")]
    );
    let svg = std::fs::read_to_string(&files[1]).unwrap();
    // Each drawn key is named, top to bottom in that order; the unchanged key is not.
    let at: Vec<usize> = order.iter().map(|k| svg.find(k).unwrap()).collect();
    let ys: Vec<f64> = order
        .iter()
        .map(|k| {
            let before = &svg[..svg.find(k).unwrap()];
            let tag = &before[before.rfind("<text").unwrap()..];
            let y = tag.split("y=\"").nth(1).unwrap().split('"').next().unwrap();
            y.parse().unwrap()
        })
        .collect();
    assert!(at.iter().all(|&i| i > 0));
    assert!(ys.windows(2).all(|w| w[0] < w[1]), "{ys:?}");
    assert!(!svg.contains("lod.lambda.frac_bits"));
    assert!(svg.contains("15.00 M GE → 5.00 M GE"));

    // Nothing narrowed: refused, and no file.
    let none = NarrowSummary {
        per_key: vec![key("lod.lambda.frac_bits", 8, 8, 0.0)],
        ..s
    };
    let out2 = dir.path().join("m.toml");
    assert!(write_plot(&none, &out2).is_err());
    assert!(!dir.path().join("m-keys.png").exists());
}
