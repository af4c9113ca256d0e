//! Plots of a sweep (plotters; PNG and SVG beside the CSV):
//!
//! - `STEM-SCENE-psnr-vs-cycles`: band PSNR vs truth against cycles per fragment, points
//!   coloured by filter, the Pareto front (fewest cycles for the best quality) as a line with
//!   its points ringed and labelled;
//! - `STEM-SCENE-exact-vs-cycles`: the same with the final colour's bit-exact share against
//!   the float reference;
//! - the same two against the hardware cost: `…-vs-gates` (logic in gate equivalents),
//!   `…-vs-storage` (storage bits) and `…-vs-memory` (memory bytes per fragment);
//! - `STEM-SCENE-KEY`: for each numeric swept key, the metric against the key's value, one line
//!   per combination of the other keys, coloured by filter (band PSNR and bit-exact share for
//!   width keys; cycles per fragment for `timing.*` keys).
//!
//! Text needs a TrueType font: `TEXSIM_FONT`, else DejaVu Sans or Liberation Sans from the usual
//! system places. Without one the plots are skipped (the CSV and JSON are still written).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::Result;
use plotters::prelude::*;

use super::draw::{draw_key_figure, draw_scatter, render, KeyFigure, KeyLine, KeyPanel, Scatter};
use super::run::Row;

const W: u32 = 900;
const H: u32 = 600;
pub(crate) const FONT: &str = "sans-serif";

/// Distinct colours for the filters (Tableau 10).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
    "/Library/Fonts/Arial.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Register a font for plotters once; the path it came from, or None if there is none.
pub fn font() -> Option<&'static str> {
    static FONT_FOUND: OnceLock<Option<String>> = OnceLock::new();
    FONT_FOUND
        .get_or_init(|| {
            let env = std::env::var("TEXSIM_FONT").ok();
            let candidates = env
                .iter()
                .map(String::as_str)
                .chain(FONT_PATHS.iter().copied());
            for p in candidates {
                if let Ok(bytes) = std::fs::read(p) {
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok() {
                        return Some(p.to_string());
                    }
                }
            }
            None
        })
        .as_deref()
}

/// Rows of one scene that can be plotted: (cost, metric, row).
fn points<'a>(
    rows: &[&'a Row],
    cost: fn(&Row) -> f64,
    metric: fn(&Row) -> f64,
) -> Vec<(f64, f64, &'a Row)> {
    rows.iter()
        .map(|r| (cost(r), metric(r), *r))
        .filter(|(x, y, _)| x.is_finite() && y.is_finite())
        .collect()
}

/// The Pareto front of (cost, quality) points, lower cost and higher quality better: indices
/// into `pts` in order of increasing cost. Ties are broken by index, so the front is
/// deterministic.
pub fn pareto_front(pts: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..pts.len())
        .filter(|&i| pts[i].0.is_finite() && pts[i].1.is_finite())
        .collect();
    order.sort_by(|&a, &b| {
        pts[a]
            .0
            .total_cmp(&pts[b].0)
            .then(pts[b].1.total_cmp(&pts[a].1))
            .then(a.cmp(&b))
    });
    let mut front = Vec::new();
    let mut best = f64::NEG_INFINITY;
    for i in order {
        if pts[i].1 > best {
            best = pts[i].1;
            front.push(i);
        }
    }
    front
}

/// Band PSNR vs truth.
pub fn band_psnr(r: &Row) -> f64 {
    r.band_psnr_db
}

/// Final-colour bit-exact share, in percent.
pub fn exact_pct(r: &Row) -> f64 {
    100.0 * r.final_bit_exact_share
}

fn cycles(r: &Row) -> f64 {
    r.cycles_per_fragment
}

fn gates(r: &Row) -> f64 {
    r.gates
}

fn storage(r: &Row) -> f64 {
    r.storage_bits as f64
}

fn memory_per_fragment(r: &Row) -> f64 {
    r.memory_bytes as f64 / r.fragments.max(1) as f64
}

/// A value of a row to plot.
type Metric = fn(&Row) -> f64;

/// The cost axes of the scatters: (file suffix, axis label, value).
const COST_AXES: [(&str, &str, Metric); 4] = [
    ("cycles", "cycles per fragment", cycles),
    ("gates", "logic (gate equivalents)", gates),
    ("storage", "storage bits", storage),
    ("memory", "memory bytes per fragment", memory_per_fragment),
];

/// The padded range of some values.
pub(super) fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.06 * (hi - lo)
    } else {
        0.05 * hi.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// Colours by filter label, in sorted label order.
fn filter_colors(rows: &[&Row]) -> BTreeMap<String, RGBColor> {
    let mut labels: Vec<&str> = rows.iter().map(|r| r.filter.as_str()).collect();
    labels.sort_by_key(|l| filter_sort_key(l));
    labels.dedup();
    labels
        .into_iter()
        .enumerate()
        .map(|(i, l)| (l.to_string(), PALETTE[i % PALETTE.len()]))
        .collect()
}

/// trilinear first, then by kind and probe count.
pub(super) fn filter_sort_key(label: &str) -> (String, u32) {
    match label.rsplit_once('-') {
        Some((kind, n)) => (kind.to_string(), n.parse().unwrap_or(0)),
        None => (String::new(), 0),
    }
}

/// Whether two key values are the same (numbers by value: `8` and `8.0` are one width).
fn same_value(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// The colour group of a run: the swept keys where it differs from the base model (`base` for
/// none, `KEY + KEY` for several), prefixed by the filter when the runs use several filters
/// and the filter is not itself a swept key. Without the base's values: the filter.
pub fn colour_group(
    keys: &[String],
    base_values: &BTreeMap<String, serde_json::Value>,
    several_filters: bool,
    row: &Row,
) -> String {
    if base_values.is_empty() {
        return row.filter.clone();
    }
    let differing: Vec<&String> = keys
        .iter()
        .filter(|k| match (row.values.get(*k), base_values.get(*k)) {
            (Some(v), Some(b)) => !same_value(v, b),
            _ => false,
        })
        .collect();
    let filter_swept = keys.iter().any(|k| k.starts_with("filter."));
    let what = match differing.as_slice() {
        [] => "base".to_string(),
        [k] => k.to_string(),
        ks => ks
            .iter()
            .map(|k| short_key(k))
            .collect::<Vec<_>>()
            .join(" + "),
    };
    if several_filters && !filter_swept {
        format!("{}: {what}", row.filter)
    } else {
        what
    }
}

/// More colour groups than this and the scatters colour by filter instead (a legend of
/// dozens of key combinations names nothing).
const MAX_GROUPS: usize = PALETTE.len();

/// A horizontal line drawn across a scatter: its label, value and colour.
pub struct RefLine {
    pub label: String,
    pub y: f64,
    pub color: RGBColor,
    pub dashed: bool,
}

/// The colour of the floor line (the reference's own error) and of the tolerance line.
pub const FLOOR_COLOR: RGBColor = RGBColor(90, 90, 90);
pub const TOLERANCE_COLOR: RGBColor = RGBColor(200, 0, 0);

/// The floor of the band-PSNR plots and the tolerance line below it: the float reference's
/// band PSNR against the truth (what the algorithm costs with no rounding at all; `wide`
/// matches it bit for bit, so it is also the `--against wide` reference's), one per filter
/// when the filters differ. The tolerance line is the floor minus `tolerance_db`: a run below
/// it loses more than the tolerance to its widths. `docs/sweeps.md` says why this floor.
pub fn floor_lines(rows: &[&Row], tolerance_db: Option<f64>) -> Vec<RefLine> {
    let mut floors: BTreeMap<(String, u32), (String, f64)> = BTreeMap::new();
    for r in rows {
        if r.float_band_psnr_db.is_finite() {
            floors
                .entry(filter_sort_key(&r.filter))
                .or_insert_with(|| (r.filter.clone(), r.float_band_psnr_db));
        }
    }
    let values: Vec<(String, f64)> = floors.into_values().collect();
    // One line when every filter's floor is the same (a width-only sweep).
    let one = values.iter().all(|v| (v.1 - values[0].1).abs() < 1e-9);
    let values: Vec<(String, f64)> = if one {
        values
            .into_iter()
            .take(1)
            .map(|(_, y)| (String::new(), y))
            .collect()
    } else {
        values
            .into_iter()
            .map(|(f, y)| (format!(" ({f})"), y))
            .collect()
    };
    let mut out = Vec::new();
    for (which, y) in values {
        out.push(RefLine {
            label: format!("floor: float reference vs truth{which}, {y:.2} dB"),
            y,
            color: FLOOR_COLOR,
            dashed: true,
        });
        if let Some(t) = tolerance_db {
            out.push(RefLine {
                label: format!("tolerance: floor − {t} dB{which}"),
                y: y - t,
                color: TOLERANCE_COLOR,
                dashed: false,
            });
        }
    }
    out
}

/// The runs drawn in one set of figures: one trace (or all the traces of a scene).
struct Unit<'a> {
    /// File name part and title.
    name: String,
    title: String,
    rows: Vec<&'a Row>,
}

/// One unit per trace. A trace whose scene no other trace shares keeps the scene's name
/// (`STEM-SCENE-…`); traces of a shared scene add the trace's file stem.
fn units<'a>(rows: &'a [Row]) -> Vec<Unit<'a>> {
    let mut traces: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r.scene.as_str(), r.trace.as_str()))
        .collect();
    traces.sort();
    traces.dedup();
    traces
        .iter()
        .map(|&(scene, trace)| {
            let shared = traces.iter().filter(|t| t.0 == scene).count() > 1;
            let stem = Path::new(trace)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| trace.to_string());
            let (name, title) = if shared {
                (format!("{scene}-{stem}"), format!("{scene} ({stem})"))
            } else {
                (scene.to_string(), scene.to_string())
            };
            Unit {
                name,
                title,
                rows: rows.iter().filter(|r| r.trace == trace).collect(),
            }
        })
        .collect()
}

/// The lines of a metric-against-key figure over some rows: one per combination of the other
/// keys (and filter), sorted by filter then grid order, labelled by the filter and the other
/// varying keys' values. None when the key is not numeric or has one value.
fn key_lines<'a>(input: &PlotInput, rows: &[&'a Row], key: &str) -> Option<Vec<KeyLine<'a>>> {
    let nums: Vec<f64> = input
        .values
        .get(key)?
        .iter()
        .map(number)
        .collect::<Option<_>>()?;
    if nums.len() < 2 {
        return None;
    }
    let others: Vec<&String> = input.keys.iter().filter(|k| *k != key).collect();
    let mut groups: BTreeMap<String, Line> = BTreeMap::new();
    for r in rows {
        let Some(x) = r.values.get(key).and_then(number) else {
            continue;
        };
        let gk: Vec<String> = others
            .iter()
            .map(|k| r.values.get(*k).map(|v| v.to_string()).unwrap_or_default())
            .collect();
        let gk = format!("{}|{}|{}", r.trace, r.filter, gk.join("|"));
        groups
            .entry(gk)
            .or_insert_with(|| (r.filter.clone(), Vec::new()))
            .1
            .push((x, *r));
    }
    let mut lines: Vec<Line> = groups.into_values().collect();
    for (_, l) in &mut lines {
        l.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    // By filter, then in grid order.
    lines.sort_by_key(|(f, pts)| (filter_sort_key(f), pts.first().map(|p| p.1.run)));
    let varying: Vec<&String> = others
        .iter()
        .copied()
        .filter(|k| !k.starts_with("filter."))
        .filter(|k| input.values.get(*k).is_some_and(|v| v.len() > 1))
        .collect();
    Some(
        lines
            .into_iter()
            .map(|(filter, pts)| {
                let mut parts = vec![filter.clone()];
                for k in &varying {
                    parts.push(format!("{k} = {}", cell(pts[0].1.values.get(*k))));
                }
                KeyLine {
                    filter,
                    pts,
                    label: parts.join(", "),
                    color: BLACK,
                }
            })
            .collect(),
    )
}

/// Colour the lines: one colour each when they are few enough to tell apart (and then a legend
/// entry each), else by filter. Returns whether each line got its own colour.
fn colour_lines(lines: &mut [KeyLine], by_filter: &BTreeMap<String, RGBColor>) -> bool {
    let per_line = lines.len() > 1 && lines.len() <= PALETTE.len();
    for (i, l) in lines.iter_mut().enumerate() {
        l.color = if per_line {
            PALETTE[i]
        } else {
            by_filter.get(&l.filter).copied().unwrap_or(BLACK)
        };
    }
    per_line
}

/// Whether a key's axis is log2 (positive values spanning 8× or more).
fn log2_axis(input: &PlotInput, key: &str) -> bool {
    let nums: Vec<f64> = input
        .values
        .get(key)
        .map(|v| v.iter().filter_map(number).collect())
        .unwrap_or_default();
    let lo = nums.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = nums.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    lo > 0.0 && hi / lo >= 8.0
}

/// The panels of a key's figure: cycles per fragment for `timing.*` keys, else band PSNR and
/// bit-exact share side by side.
fn key_panels<'a>(key: &str, lines: &'a [KeyLine<'a>], title: Option<String>) -> Vec<KeyPanel<'a>> {
    if key.starts_with("timing.") {
        vec![KeyPanel {
            title,
            y_desc: "cycles per fragment",
            metric: cycles,
            lines,
        }]
    } else {
        vec![
            KeyPanel {
                title: title.clone(),
                y_desc: "band PSNR vs truth (dB)",
                metric: band_psnr,
                lines,
            },
            KeyPanel {
                title,
                y_desc: "bit-exact vs float reference (%)",
                metric: exact_pct,
                lines,
            },
        ]
    }
}

/// A run's colour group, as the scatters are coloured.
type GroupOf<'a> = Box<dyn Fn(&Row) -> String + 'a>;

/// A scatter figure: (file name part, y axis, title part, metric).
type ScatterSpec = (&'static str, &'static str, &'static str, fn(&Row) -> f64);

/// A line of a metric-vs-key figure: its filter and its points (key value, row).
type Line<'a> = (String, Vec<(f64, &'a Row)>);

/// What the plots need to know about the grid.
pub struct PlotInput<'a> {
    /// The CSV path: plots go beside it, named after its stem.
    pub csv: &'a Path,
    pub keys: &'a [String],
    /// All key values per key (grid order), to tell numeric keys.
    pub values: &'a BTreeMap<String, Vec<serde_json::Value>>,
    pub rows: &'a [Row],
    /// A short label per run (for the Pareto points).
    pub label: &'a dyn Fn(&Row) -> String,
    /// Each swept key's value in the base model; empty: unknown (colour by filter).
    pub base_values: &'a BTreeMap<String, serde_json::Value>,
    /// `sweep --tolerance`: the largest PSNR drop below the floor, drawn as a line.
    pub tolerance_db: Option<f64>,
}

/// A short name of a dotted key for labels: `sampler.texel_coord.frac_bits` → `texel_coord`,
/// `timing.l1.size_bytes` → `l1.size_bytes`.
pub fn short_key(k: &str) -> String {
    let comps: Vec<&str> = k.split('.').collect();
    match comps.as_slice() {
        [.., parent, "frac_bits"] => parent.to_string(),
        [.., parent, "int_bits"] => format!("{parent}.int"),
        [.., parent, last] => format!("{parent}.{last}"),
        _ => k.to_string(),
    }
}

/// A key value as text (strings bare).
pub fn cell(v: Option<&serde_json::Value>) -> String {
    match v {
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(o) => o.to_string(),
        None => String::new(),
    }
}

fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

fn number(v: &serde_json::Value) -> Option<f64> {
    v.as_f64()
}

/// Write every plot; returns the files written.
pub fn write_plots(input: &PlotInput) -> Result<Vec<PathBuf>> {
    if font().is_none() {
        anyhow::bail!(
            "no TrueType font found for the plots (set TEXSIM_FONT to a .ttf file; looked in {})",
            FONT_PATHS.join(", ")
        );
    }
    let dir = input.csv.parent().unwrap_or(Path::new(""));
    let stem = input
        .csv
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sweep".into());
    let mut written = Vec::new();
    for unit in units(input.rows) {
        let rows = &unit.rows;
        let scene = &unit.title;
        // Colour by the key each run varies (by filter without the base's values, or when the
        // key combinations are too many to name).
        let mut filters: Vec<&str> = rows.iter().map(|r| r.filter.as_str()).collect();
        filters.sort();
        filters.dedup();
        let group_of = |r: &Row| colour_group(input.keys, input.base_values, filters.len() > 1, r);
        let mut groups: Vec<String> = rows.iter().map(|r| group_of(r)).collect();
        groups.sort();
        groups.dedup();
        let by_key = groups.len() <= MAX_GROUPS && !input.base_values.is_empty();
        let (colors, group): (BTreeMap<String, RGBColor>, GroupOf) = if by_key {
            // `base` first, then the keys in grid order.
            let pos = |g: &String| {
                input
                    .keys
                    .iter()
                    .position(|k| g.ends_with(k.as_str()))
                    .unwrap_or(usize::MAX)
            };
            groups.sort_by_key(|g| (g != "base", pos(g), g.clone()));
            let colors = groups
                .iter()
                .enumerate()
                .map(|(i, g)| (g.clone(), PALETTE[i % PALETTE.len()]))
                .collect();
            (colors, Box::new(group_of))
        } else {
            (filter_colors(rows), Box::new(|r: &Row| r.filter.clone()))
        };
        let order: Vec<String> = if by_key {
            groups.clone()
        } else {
            let mut v: Vec<String> = colors.keys().cloned().collect();
            v.sort_by_key(|k| filter_sort_key(k));
            v
        };
        let scatters: [ScatterSpec; 2] = [
            (
                "psnr-vs-cycles",
                "horizon-band PSNR vs truth (dB)",
                "band PSNR vs truth",
                band_psnr,
            ),
            (
                "exact-vs-cycles",
                "final colour bit-exact vs float reference (%)",
                "bit-exact share vs float reference",
                exact_pct,
            ),
        ];
        for (name, y_desc, what, metric) in scatters {
            let lines = if name.starts_with("psnr") {
                floor_lines(rows, input.tolerance_db)
            } else {
                Vec::new()
            };
            for (axis, x_desc, cost) in COST_AXES {
                let pts = points(rows, cost, metric);
                if pts.is_empty() {
                    continue;
                }
                let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
                let front = pareto_front(&xy);
                let labels = front.iter().map(|&i| (input.label)(pts[i].2)).collect();
                let s = Scatter {
                    title: format!("{scene}: {what} against {x_desc}"),
                    x_desc,
                    y_desc,
                    groups: pts.iter().map(|p| group(p.2)).collect(),
                    pts,
                    front,
                    labels,
                    colors: colors.clone(),
                    order: order.clone(),
                    lines: &lines,
                };
                // `…-psnr-vs-cycles` keeps its name; the other axes are new files.
                let name = name.replace("cycles", axis);
                let base = dir.join(format!("{stem}-{}-{name}", slug(&unit.name)));
                written.extend(render(
                    &base,
                    |a| draw_scatter(a, &s),
                    |a| draw_scatter(a, &s),
                    (W, H),
                )?);
            }
        }
        // Metric against each numeric swept key.
        for key in input.keys {
            let Some(mut lines) = key_lines(input, rows, key) else {
                continue;
            };
            let per_line = colour_lines(&mut lines, &filter_colors(rows));
            let timing = key.starts_with("timing.");
            let what = if timing {
                "cycles per fragment"
            } else {
                "error"
            };
            let fig = KeyFigure {
                title: format!("{scene}: {what} against {key}"),
                key,
                legend_per_line: per_line,
                log2_x: log2_axis(input, key),
                legend_upper: timing,
                panels: key_panels(key, &lines, None),
            };
            let size = (if fig.panels.len() > 1 { 1300 } else { W }, 560);
            let base = dir.join(format!("{stem}-{}-{}", slug(&unit.name), slug(key)));
            written.extend(render(
                &base,
                |a| draw_key_figure(a, &fig),
                |a| draw_key_figure(a, &fig),
                size,
            )?);
        }
    }
    // A `timing.*` key over several traces: the traces side by side in one figure
    // (`STEM-all-KEY`), one panel each, the same colours in every panel.
    let units = units(input.rows);
    if units.len() > 1 {
        for key in input.keys.iter().filter(|k| k.starts_with("timing.")) {
            let mut per_unit: Vec<(String, Vec<KeyLine>)> = Vec::new();
            for u in &units {
                if let Some(lines) = key_lines(input, &u.rows, key) {
                    per_unit.push((u.title.clone(), lines));
                }
            }
            if per_unit.len() < 2 {
                continue;
            }
            // Colour by label, the same across panels.
            let all_rows: Vec<&Row> = input.rows.iter().collect();
            let mut labels: Vec<String> = Vec::new();
            for (_, lines) in &per_unit {
                for l in lines {
                    if !labels.contains(&l.label) {
                        labels.push(l.label.clone());
                    }
                }
            }
            let per_line = labels.len() <= PALETTE.len();
            let by_filter = filter_colors(&all_rows);
            for (_, lines) in &mut per_unit {
                for l in lines.iter_mut() {
                    l.color = if per_line {
                        PALETTE[labels.iter().position(|x| *x == l.label).unwrap_or(0)]
                    } else {
                        by_filter.get(&l.filter).copied().unwrap_or(BLACK)
                    };
                }
            }
            let panels = per_unit
                .iter()
                .map(|(title, lines)| KeyPanel {
                    title: Some(title.clone()),
                    y_desc: "cycles per fragment",
                    metric: cycles,
                    lines,
                })
                .collect::<Vec<_>>();
            let fig = KeyFigure {
                title: format!("cycles per fragment against {key}"),
                key,
                legend_per_line: per_line,
                log2_x: log2_axis(input, key),
                legend_upper: true,
                panels,
            };
            let size = (480 * fig.panels.len() as u32, 520);
            let base = dir.join(format!("{stem}-all-{}", slug(key)));
            written.extend(render(
                &base,
                |a| draw_key_figure(a, &fig),
                |a| draw_key_figure(a, &fig),
                size,
            )?);
        }
    }
    Ok(written)
}
