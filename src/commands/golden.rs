//! `texsim golden check|bless [--dir tests/golden]`: golden-image regression.
//!
//! `tests/golden/cases.toml` lists scene × model pairs (a committed trace and a preset or model
//! file, optionally with another filter). For each case the directory holds two references:
//! `CASE.png`, the fixed-point image, and `CASE.json`, the key stats as a flat map (every
//! counter of the replay stats, compared key by key) plus a per-stage summary of the compare
//! report (per signal: values, bit-exact count and share, max ULP, local classification).
//! `check` replays every case and compares the image bit for bit and every stored number
//! exactly; a mismatch writes the actual image and a difference image to the output directory
//! and names the first stage whose compare summary moved. `bless` rewrites the references and
//! says what changed. `docs/golden.md` is the user's guide.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use texsim_models::config::{FilterKind, ModelConfig};
use texsim_pipeline::compare::CompareReport;
use texsim_pipeline::Frame;

use crate::commands::compare::{compare, diff_image};
use crate::commands::replay::{replay_mode, Mode, ReplayStats};
use crate::replay::{load_model, with_filter, TraceJob};

/// The case list file inside the golden directory.
pub const CASES_FILE: &str = "cases.toml";

/// Replay-stats fields that are descriptive or not deterministic, left out of the golden stats.
const NOT_GOLDEN: &[&str] = &["trace", "scene", "model", "mode", "wall_seconds", "quality"];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CasesFile {
    #[serde(rename = "case", default)]
    cases: Vec<CaseSpec>,
}

/// One `[[case]]` of `cases.toml`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseSpec {
    /// Unique; names the reference files (`NAME.png`, `NAME.json`).
    pub name: String,
    /// Trace file, relative to the golden directory.
    pub trace: String,
    /// Preset name, or a model file relative to the golden directory.
    pub model: String,
    /// Replace the model's filter (`trilinear`, `footprint`, `ext`).
    #[serde(default)]
    pub filter: Option<FilterKind>,
    /// Replace the model's probe cap.
    #[serde(default)]
    pub max_probes: Option<u32>,
    /// Why the case is there (shown nowhere; for the reader of the file).
    #[serde(default)]
    pub description: String,
}

/// What `check` and `bless` work on.
#[derive(Clone, Debug)]
pub struct GoldenOptions {
    /// The golden directory (`cases.toml` and the references).
    pub dir: PathBuf,
    /// Where a failing check writes the actual image, the difference image and the actual JSON.
    pub out_dir: PathBuf,
    /// Only these cases (all when empty).
    pub cases: Vec<String>,
}

impl GoldenOptions {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        GoldenOptions {
            dir: dir.into(),
            out_dir: PathBuf::from("target/golden-diff"),
            cases: Vec::new(),
        }
    }
}

/// The stored reference of one case (`CASE.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Reference {
    pub case: String,
    pub trace: String,
    /// The model's name after the filter replacement (informative).
    pub model: String,
    pub width: u32,
    pub height: u32,
    /// Flat map of the replay stats, compared key by key.
    pub stats: BTreeMap<String, Value>,
    /// Per-signal summary of the compare report, in pipeline order.
    pub stages: Vec<StageEntry>,
}

/// One signal of the per-stage summary: its name and numbers compared key by key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageEntry {
    pub signal: String,
    #[serde(flatten)]
    pub numbers: BTreeMap<String, Value>,
}

/// Fresh results of one case.
struct Actual {
    reference: Reference,
    frame: Frame,
}

/// How one case ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaseStatus {
    Pass,
    Fail,
    /// A reference was missing and has been written: a failure until reviewed and committed.
    New,
}

/// One case's result and what it printed.
#[derive(Clone, Debug)]
pub struct CaseOutcome {
    pub name: String,
    pub status: CaseStatus,
    /// Human lines (without the leading status line).
    pub lines: Vec<String>,
    /// The first pipeline stage whose compare summary moved, when one did.
    pub first_stage: Option<String>,
}

/// The result of `check` or `bless`.
#[derive(Clone, Debug)]
pub struct GoldenOutcome {
    pub verb: &'static str,
    pub cases: Vec<CaseOutcome>,
    /// Notes that do not fail the run (e.g. reference files no case lists).
    pub notes: Vec<String>,
}

impl GoldenOutcome {
    /// Whether every case passed (for bless: always).
    pub fn passed(&self) -> bool {
        self.cases.iter().all(|c| c.status == CaseStatus::Pass)
    }

    /// The report as printed by the CLI.
    pub fn render(&self) -> String {
        let mut s = String::new();
        for c in &self.cases {
            let tag = match (self.verb, c.status) {
                ("bless", _) => "bless",
                (_, CaseStatus::Pass) => "ok",
                (_, CaseStatus::Fail) => "FAIL",
                (_, CaseStatus::New) => "NEW",
            };
            let _ = writeln!(s, "{tag:<5} {}", c.name);
            for l in &c.lines {
                let _ = writeln!(s, "      {l}");
            }
        }
        for n in &self.notes {
            let _ = writeln!(s, "note: {n}");
        }
        let count = |st: CaseStatus| self.cases.iter().filter(|c| c.status == st).count();
        if self.verb == "check" {
            let _ = writeln!(
                s,
                "golden check: {} passed, {} failed, {} new (of {} cases)",
                count(CaseStatus::Pass),
                count(CaseStatus::Fail),
                count(CaseStatus::New),
                self.cases.len()
            );
            if count(CaseStatus::New) > 0 {
                let _ = writeln!(
                    s,
                    "new references were written: verify them and commit them"
                );
            }
            if count(CaseStatus::Fail) > 0 {
                let _ = writeln!(
                    s,
                    "if the change is deliberate, run `texsim golden bless` and commit the references"
                );
            }
        } else {
            let _ = writeln!(
                s,
                "golden bless: {} cases, {} references rewritten",
                self.cases.len(),
                self.cases
                    .iter()
                    .filter(|c| c.status != CaseStatus::Pass)
                    .count()
            );
        }
        s
    }
}

/// Read and validate `cases.toml`.
pub fn load_cases(dir: &Path) -> Result<Vec<CaseSpec>> {
    let path = dir.join(CASES_FILE);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read the golden case list {}", path.display()))?;
    let file: CasesFile =
        toml::from_str(&text).with_context(|| format!("golden case list {}", path.display()))?;
    let mut seen = std::collections::BTreeSet::new();
    for (i, c) in file.cases.iter().enumerate() {
        let ok = !c.name.is_empty()
            && c.name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || "-_.".contains(ch))
            && !c.name.starts_with('.');
        if !ok {
            bail!(
                "golden case list {}: case[{i}] name `{}` is invalid (expected letters, digits, `-`, `_` or `.`)",
                path.display(),
                c.name
            );
        }
        if !seen.insert(c.name.clone()) {
            bail!(
                "golden case list {}: case[{i}] name `{}` appears twice",
                path.display(),
                c.name
            );
        }
    }
    if file.cases.is_empty() {
        bail!("golden case list {} lists no [[case]]", path.display());
    }
    Ok(file.cases)
}

/// The model of a case: preset or file (relative to the golden directory), filter replaced.
pub fn case_model(dir: &Path, c: &CaseSpec) -> Result<ModelConfig> {
    let file = dir.join(&c.model);
    let spec = if file.is_file() {
        file.display().to_string()
    } else {
        c.model.clone()
    };
    let m = load_model(&spec).with_context(|| format!("golden case `{}`", c.name))?;
    match (c.filter, c.max_probes) {
        (None, None) => Ok(m),
        (f, n) => {
            let kind = f.unwrap_or(m.filter.kind);
            with_filter(m, kind, n).with_context(|| format!("golden case `{}`", c.name))
        }
    }
}

/// Flatten a JSON value into dotted keys (arrays by index).
fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, Value>) {
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                flatten(&key(k), v, out);
            }
        }
        Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                flatten(&key(&i.to_string()), v, out);
            }
        }
        leaf => {
            out.insert(prefix.to_string(), leaf.clone());
        }
    }
}

/// A value as it reads back from a JSON file (so that fresh and stored floats compare exactly:
/// both went through the same text).
fn normalise(v: Value) -> Value {
    serde_json::to_string(&v)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(v)
}

/// The golden stats of a replay: every deterministic field, flattened.
pub fn golden_stats(stats: &ReplayStats) -> Result<BTreeMap<String, Value>> {
    let mut v = serde_json::to_value(stats)?;
    if let Value::Object(m) = &mut v {
        for k in NOT_GOLDEN {
            m.remove(*k);
        }
    }
    let mut out = BTreeMap::new();
    flatten("", &v, &mut out);
    Ok(out.into_iter().map(|(k, v)| (k, normalise(v))).collect())
}

fn num(x: f64) -> Value {
    normalise(serde_json::to_value(x).unwrap_or(Value::Null))
}

/// The per-stage summary of a compare report: one entry per signal in pipeline order, then the
/// LOD selection flips (after the last `lod.*` signal) and the final colour.
pub fn stage_summary(r: &CompareReport) -> Vec<StageEntry> {
    let mut out = Vec::new();
    let entry = |signal: &str, fields: Vec<(String, Value)>| StageEntry {
        signal: signal.to_string(),
        numbers: fields.into_iter().collect(),
    };
    let f = |k: &str, v: Value| (k.to_string(), v);
    let last_lod = r.signals.iter().rposition(|s| s.signal.starts_with("lod."));
    for (i, s) in r.signals.iter().enumerate() {
        out.push(entry(
            &s.signal,
            vec![
                f("values", s.values.into()),
                f("bit_exact", s.bit_exact.into()),
                f("bit_exact_share", num(s.bit_exact_share)),
                f("max_ulp", num(s.max_ulp)),
                f("within_bound", s.local.within_bound.into()),
                f("saturated", s.local.saturated.into()),
                f("decision_flip", s.local.decision_flip.into()),
                f("unexplained", s.local.unexplained.into()),
            ],
        ));
        if Some(i) == last_lod {
            out.push(entry(
                "lod.selection",
                vec![
                    f("level_flips", r.lod_level_flips.into()),
                    f("probe_count_flips", r.probe_count_flips.into()),
                ],
            ));
        }
    }
    let fc = &r.final_color;
    let mut fields = vec![
        f("fragments", fc.fragments.into()),
        f("bit_exact", fc.bit_exact.into()),
        f("bit_exact_share", num(fc.bit_exact_share)),
        f("arithmetic", fc.arithmetic.into()),
        f("decision_flip", fc.decision_flip.into()),
        f("unexplained", fc.unexplained.into()),
    ];
    fields.extend(
        fc.first_divergence
            .iter()
            .map(|(k, v)| (format!("first_divergence.{k}"), Value::from(*v))),
    );
    out.push(entry("final", fields));
    out
}

/// The stage a summary entry belongs to (`sampler.color` → `sampler`).
fn stage_of(signal: &str) -> &str {
    signal.split('.').next().unwrap_or(signal)
}

/// Run one case: the fixed-point replay with timing (image and stats) and the compare (stage
/// summary).
fn run_case(
    dir: &Path,
    c: &CaseSpec,
    mutate: &(dyn Fn(&CaseSpec, &mut ModelConfig) + Sync),
) -> Result<Actual> {
    let mut model = case_model(dir, c)?;
    mutate(c, &mut model);
    let trace = dir.join(&c.trace);
    let job = TraceJob::open(&trace).with_context(|| format!("golden case `{}`", c.name))?;
    // The replay as `texsim replay` runs it by default: fixed point with the cycle model, so
    // the stats include cycles, cache misses and memory bytes.
    let (frame, stats) = replay_mode(&job, &model, Mode::Timed)
        .with_context(|| format!("golden case `{}`", c.name))?;
    let cmp = compare(&job, &model).with_context(|| format!("golden case `{}`", c.name))?;
    let reference = Reference {
        case: c.name.clone(),
        trace: c.trace.clone(),
        model: model.name.clone(),
        width: frame.width,
        height: frame.height,
        stats: golden_stats(&stats)?,
        stages: stage_summary(&cmp.report),
    };
    Ok(Actual { reference, frame })
}

fn png_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.png"))
}

fn json_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.json"))
}

fn reference_text(r: &Reference) -> Result<String> {
    let mut t = serde_json::to_string_pretty(r)?;
    t.push('\n');
    Ok(t)
}

fn read_reference(path: &Path) -> Result<Reference> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read golden reference {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("golden reference {}", path.display()))
}

/// Read a reference image as (width, height, RGBA8 bytes).
fn read_png(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = image::open(path)
        .with_context(|| format!("cannot read golden image {}", path.display()))?
        .to_rgba8();
    Ok((img.width(), img.height(), img.into_raw()))
}

fn show(v: Option<&Value>) -> String {
    match v {
        None => "absent".into(),
        Some(v) => v.to_string(),
    }
}

/// Keys whose values differ between two flat maps: (key, old, new).
fn moved_keys<'a>(
    old: &'a BTreeMap<String, Value>,
    new: &'a BTreeMap<String, Value>,
) -> Vec<(&'a str, Option<&'a Value>, Option<&'a Value>)> {
    let keys: std::collections::BTreeSet<&str> =
        old.keys().chain(new.keys()).map(String::as_str).collect();
    keys.into_iter()
        .filter_map(|k| {
            let (a, b) = (old.get(k), new.get(k));
            (a != b).then_some((k, a, b))
        })
        .collect()
}

/// One moved compare signal: its name and the (key, old, new) that moved.
type MovedSignal = (String, Vec<(String, Option<Value>, Option<Value>)>);

/// Compare stage summaries; returns the moved signals in pipeline order (fresh order, then
/// signals only the reference has).
fn moved_stages(old: &[StageEntry], new: &[StageEntry]) -> Vec<MovedSignal> {
    let empty = BTreeMap::new();
    let find = |v: &[StageEntry], name: &str| -> Option<BTreeMap<String, Value>> {
        v.iter()
            .find(|e| e.signal == name)
            .map(|e| e.numbers.clone())
    };
    let mut out = Vec::new();
    let names = new.iter().map(|e| e.signal.clone()).chain(
        old.iter()
            .map(|e| e.signal.clone())
            .filter(|n| find(new, n).is_none()),
    );
    for name in names {
        let (a, b) = (find(old, &name), find(new, &name));
        let moved: Vec<_> = moved_keys(a.as_ref().unwrap_or(&empty), b.as_ref().unwrap_or(&empty))
            .into_iter()
            .map(|(k, x, y)| (k.to_string(), x.cloned(), y.cloned()))
            .collect();
        if !moved.is_empty() {
            out.push((name, moved));
        }
    }
    out
}

/// One line per moved signal, the most telling numbers first.
fn describe_signal(name: &str, moved: &[(String, Option<Value>, Option<Value>)]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let pick = |k: &str| moved.iter().find(|(key, _, _)| key == k);
    let pct = |v: &Option<Value>| match v.as_ref().and_then(Value::as_f64) {
        Some(x) => format!("{:.4}%", 100.0 * x),
        None => show(v.as_ref()),
    };
    if let Some((_, a, b)) = pick("bit_exact_share") {
        parts.push(format!("bit-exact {} → {}", pct(a), pct(b)));
    }
    if let Some((_, a, b)) = pick("max_ulp") {
        parts.push(format!(
            "max ULP {} → {}",
            show(a.as_ref()),
            show(b.as_ref())
        ));
    }
    for (k, a, b) in moved {
        if k != "bit_exact_share" && k != "max_ulp" {
            parts.push(format!("{k} {} → {}", show(a.as_ref()), show(b.as_ref())));
        }
    }
    format!("{name}: {}", parts.join(", "))
}

/// Pixel differences between the reference and the fresh frame.
struct ImageDiff {
    pixels: usize,
    max_level: u8,
    bbox: (u32, u32, u32, u32),
    per_pixel: Vec<u8>,
}

fn image_diff(width: u32, reference: &[u8], fresh: &[u8]) -> Option<ImageDiff> {
    let mut d = ImageDiff {
        pixels: 0,
        max_level: 0,
        bbox: (u32::MAX, u32::MAX, 0, 0),
        per_pixel: vec![0; fresh.len() / 4],
    };
    for (i, (a, b)) in reference
        .chunks_exact(4)
        .zip(fresh.chunks_exact(4))
        .enumerate()
    {
        let m = a
            .iter()
            .zip(b)
            .map(|(x, y)| x.abs_diff(*y))
            .max()
            .unwrap_or(0);
        if a != b {
            let (x, y) = (i as u32 % width, i as u32 / width);
            d.pixels += 1;
            d.max_level = d.max_level.max(m);
            d.per_pixel[i] = m.max(1);
            d.bbox = (
                d.bbox.0.min(x),
                d.bbox.1.min(y),
                d.bbox.2.max(x + 1),
                d.bbox.3.max(y + 1),
            );
        }
    }
    (d.pixels > 0).then_some(d)
}

/// What moved between a stored reference and fresh results, as lines; the first moved stage.
struct Delta {
    lines: Vec<String>,
    image: Option<ImageDiff>,
    image_size_changed: bool,
    first_stage: Option<String>,
    moved: bool,
}

fn delta(stored: &Reference, stored_png: Option<&(u32, u32, Vec<u8>)>, fresh: &Actual) -> Delta {
    let mut lines = Vec::new();
    let mut moved = false;
    let fresh_bytes = fresh.frame.bytes();
    let (mut image, mut image_size_changed) = (None, false);
    match stored_png {
        Some((w, h, _)) if (*w, *h) != (fresh.frame.width, fresh.frame.height) => {
            image_size_changed = true;
            moved = true;
            lines.push(format!(
                "image: size {w}x{h} → {}x{}",
                fresh.frame.width, fresh.frame.height
            ));
        }
        Some((_, _, bytes)) => {
            if let Some(d) = image_diff(fresh.frame.width, bytes, &fresh_bytes) {
                moved = true;
                let total = fresh.frame.width as usize * fresh.frame.height as usize;
                lines.push(format!(
                    "image: {} of {total} pixels differ (up to {} levels), in x {}..{}, y {}..{}",
                    d.pixels, d.max_level, d.bbox.0, d.bbox.2, d.bbox.1, d.bbox.3
                ));
                image = Some(d);
            }
        }
        None => {}
    }
    let stats = moved_keys(&stored.stats, &fresh.reference.stats);
    if !stats.is_empty() {
        moved = true;
        let shown: Vec<String> = stats
            .iter()
            .take(12)
            .map(|(k, a, b)| format!("{k} {} → {}", show(*a), show(*b)))
            .collect();
        lines.push(format!(
            "stats: {} keys moved: {}{}",
            stats.len(),
            shown.join(", "),
            if stats.len() > 12 { ", …" } else { "" }
        ));
    }
    if stats.is_empty() && moved {
        lines.push(format!("stats: all {} keys unchanged", stored.stats.len()));
    }
    let stages = moved_stages(&stored.stages, &fresh.reference.stages);
    let first_stage = stages.first().map(|(s, _)| stage_of(s).to_string());
    if let Some((sig, _)) = stages.first() {
        moved = true;
        lines.push(format!(
            "first stage that moved: {} (compare signal {sig}; fixed vs float summary per stage below)",
            stage_of(sig)
        ));
        for (name, m) in &stages {
            lines.push(format!("  {}", describe_signal(name, m)));
        }
    } else if image.is_some() || image_size_changed {
        lines.push(
            "no stage of the compare summary moved: the fixed model and the float reference \
             changed alike (the trace, its textures, or an algorithm both share)"
                .into(),
        );
    } else if moved {
        lines.push(
            "no stage of the compare summary moved and the image is identical: only the replay \
             stats changed (counters or the cycle model)"
                .into(),
        );
    }
    Delta {
        lines,
        image,
        image_size_changed,
        first_stage,
        moved,
    }
}

fn selected(opts: &GoldenOptions) -> Result<Vec<CaseSpec>> {
    let cases = load_cases(&opts.dir)?;
    for n in &opts.cases {
        if !cases.iter().any(|c| &c.name == n) {
            bail!(
                "no golden case `{n}` in {} (cases: {})",
                opts.dir.join(CASES_FILE).display(),
                cases
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    Ok(cases
        .into_iter()
        .filter(|c| opts.cases.is_empty() || opts.cases.contains(&c.name))
        .collect())
}

/// Reference files in the directory that no case lists.
fn orphans(dir: &Path, cases: &[CaseSpec]) -> Vec<String> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    let mut names: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    names.sort();
    for n in names {
        let stem = n
            .strip_suffix(".png")
            .or_else(|| n.strip_suffix(".json"))
            .map(str::to_string);
        if let Some(stem) = stem {
            if !cases.iter().any(|c| c.name == stem) {
                out.push(format!(
                    "{} belongs to no case in {CASES_FILE}",
                    dir.join(&n).display()
                ));
            }
        }
    }
    out
}

fn no_mutation(_: &CaseSpec, _: &mut ModelConfig) {}

/// `texsim golden check`.
pub fn check(opts: &GoldenOptions) -> Result<GoldenOutcome> {
    check_with(opts, &no_mutation)
}

/// `check` with each case's model altered in memory by `mutate` first (for tests that prove a
/// broken stage is caught).
pub fn check_with(
    opts: &GoldenOptions,
    mutate: &(dyn Fn(&CaseSpec, &mut ModelConfig) + Sync),
) -> Result<GoldenOutcome> {
    let cases = selected(opts)?;
    let results: Vec<Result<CaseOutcome>> = cases
        .par_iter()
        .map(|c| check_case(opts, c, mutate))
        .collect();
    let cases_out = results.into_iter().collect::<Result<Vec<_>>>()?;
    let notes = if opts.cases.is_empty() {
        orphans(&opts.dir, &cases)
    } else {
        Vec::new()
    };
    Ok(GoldenOutcome {
        verb: "check",
        cases: cases_out,
        notes,
    })
}

fn check_case(
    opts: &GoldenOptions,
    c: &CaseSpec,
    mutate: &(dyn Fn(&CaseSpec, &mut ModelConfig) + Sync),
) -> Result<CaseOutcome> {
    let fresh = run_case(&opts.dir, c, mutate)?;
    let (png, json) = (png_path(&opts.dir, &c.name), json_path(&opts.dir, &c.name));
    let mut outcome = CaseOutcome {
        name: c.name.clone(),
        status: CaseStatus::Pass,
        lines: Vec::new(),
        first_stage: None,
    };
    let label = format!("{} × {}", c.trace, fresh.reference.model);
    if !png.exists() || !json.exists() {
        // Write what is missing; the case fails until someone has looked at it.
        let mut written = Vec::new();
        if !png.exists() {
            crate::images::write_png(&png, &fresh.frame)?;
            written.push(png.display().to_string());
        }
        if !json.exists() {
            crate::atomic::write_atomic_bytes(&json, reference_text(&fresh.reference)?.as_bytes())?;
            written.push(json.display().to_string());
        }
        outcome.status = CaseStatus::New;
        outcome.lines.push(format!(
            "{label}: no reference yet; wrote {}: verify it and commit it",
            written.join(" and ")
        ));
        return Ok(outcome);
    }
    let stored = read_reference(&json)?;
    let stored_png = read_png(&png)?;
    let d = delta(&stored, Some(&stored_png), &fresh);
    if !d.moved {
        outcome.lines.push(format!(
            "{label}: image and {} stats identical",
            stored.stats.len() + stored.stages.iter().map(|m| m.numbers.len()).sum::<usize>()
        ));
        return Ok(outcome);
    }
    outcome.status = CaseStatus::Fail;
    outcome.first_stage = d.first_stage.clone();
    outcome.lines.push(format!("{label}: moved"));
    outcome.lines.extend(d.lines);
    // The evidence: actual image, difference image, actual reference JSON.
    let actual_png = png_path(&opts.out_dir, &c.name);
    crate::images::write_png(&actual_png, &fresh.frame)?;
    let actual_json = json_path(&opts.out_dir, &c.name);
    crate::atomic::write_atomic_bytes(&actual_json, reference_text(&fresh.reference)?.as_bytes())?;
    let mut wrote = format!(
        "wrote the actual image {} and stats {}",
        actual_png.display(),
        actual_json.display()
    );
    if let Some(img) = &d.image {
        let diff_png = opts.out_dir.join(format!("{}-diff.png", c.name));
        let (w, h, bytes) = diff_image(fresh.frame.width, fresh.frame.height, &img.per_pixel);
        crate::images::write_rgba8(&diff_png, w, h, bytes)?;
        let _ = write!(
            wrote,
            ", difference {} (grey = |reference − actual| × 32 levels, at least 32)",
            diff_png.display()
        );
    } else if d.image_size_changed {
        wrote.push_str(" (no difference image: the sizes differ)");
    }
    outcome.lines.push(wrote);
    Ok(outcome)
}

/// `texsim golden bless`: rewrite every selected reference, saying what changed. Files whose
/// content did not change are left alone.
pub fn bless(opts: &GoldenOptions) -> Result<GoldenOutcome> {
    let cases = selected(opts)?;
    let results: Vec<Result<CaseOutcome>> = cases.par_iter().map(|c| bless_case(opts, c)).collect();
    let cases_out = results.into_iter().collect::<Result<Vec<_>>>()?;
    let notes = if opts.cases.is_empty() {
        orphans(&opts.dir, &cases)
    } else {
        Vec::new()
    };
    Ok(GoldenOutcome {
        verb: "bless",
        cases: cases_out,
        notes,
    })
}

fn bless_case(opts: &GoldenOptions, c: &CaseSpec) -> Result<CaseOutcome> {
    let fresh = run_case(&opts.dir, c, &no_mutation)?;
    let (png, json) = (png_path(&opts.dir, &c.name), json_path(&opts.dir, &c.name));
    let stored = json.exists().then(|| read_reference(&json)).transpose();
    let stored_png = png.exists().then(|| read_png(&png)).transpose();
    let mut outcome = CaseOutcome {
        name: c.name.clone(),
        status: CaseStatus::Pass,
        lines: Vec::new(),
        first_stage: None,
    };
    let label = format!("{} × {}", c.trace, fresh.reference.model);
    let (stored, stored_png) = match (stored, stored_png) {
        (Ok(s), Ok(p)) => (s, p),
        // An unreadable reference is simply replaced.
        _ => (None, None),
    };
    let png_same = stored_png.as_ref().is_some_and(|(w, h, b)| {
        (*w, *h) == (fresh.frame.width, fresh.frame.height) && *b == fresh.frame.bytes()
    });
    let text = reference_text(&fresh.reference)?;
    let json_same = std::fs::read_to_string(&json).is_ok_and(|t| t == text);
    match &stored {
        None => outcome.lines.push(format!("{label}: new reference")),
        Some(s) => {
            let d = delta(s, stored_png.as_ref(), &fresh);
            if d.moved {
                outcome.lines.push(format!("{label}: changed"));
                outcome.lines.extend(d.lines);
                outcome.first_stage = d.first_stage;
            } else {
                outcome.lines.push(format!("{label}: unchanged"));
            }
        }
    }
    if !png_same {
        crate::images::write_png(&png, &fresh.frame)?;
        outcome.lines.push(format!("wrote {}", png.display()));
        outcome.status = CaseStatus::New;
    }
    if !json_same {
        crate::atomic::write_atomic_bytes(&json, text.as_bytes())?;
        let why = if outcome.lines.iter().any(|l| l.ends_with(": unchanged")) {
            " (the numbers are unchanged: layout only)"
        } else {
            ""
        };
        outcome.lines.push(format!("wrote {}{why}", json.display()));
        outcome.status = CaseStatus::New;
    }
    Ok(outcome)
}
