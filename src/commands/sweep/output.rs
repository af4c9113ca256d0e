//! The sweep's outputs: the CSV, the JSON (the same rows plus what the grid was), and reading
//! JSON outputs back for `sweep merge`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::grid::{display_value, Grid, Skipped};
use super::run::Row;

/// Version 2: a run's index is trace × combinations + combination (skipped combinations leave
/// gaps), and `combinations` is stored.
pub const FORMAT: &str = "texsim-sweep/2";

/// The columns after the key columns, in CSV order (the names of `Row`'s fields).
pub const METRIC_COLUMNS: &[&str] = &[
    "filter",
    "fragments",
    "final_bit_exact_share",
    "final_arithmetic",
    "final_decision_flips",
    "final_unexplained",
    "color_max_ulp",
    "psnr_db",
    "band_psnr_db",
    "mean_error",
    "band_mean_error",
    "float_psnr_db",
    "float_band_psnr_db",
    "cycles_per_fragment",
    "total_cycles",
    "texel_reads_per_fragment",
    "probes_per_fragment",
    "l1_accesses",
    "l1_misses",
    "l2_accesses",
    "l2_misses",
    "memory_bytes",
    "gates",
    "storage_bits",
    "against_psnr_db",
    "against_max_difference",
    "against_differing_pixels",
    "saturations",
    "saturated_signals",
    "wall_seconds",
    "replay_wall_seconds",
];

/// Columns that are not deterministic.
pub const WALL_COLUMNS: &[&str] = &["wall_seconds", "replay_wall_seconds"];

/// What the grid was, in the JSON output (merge refuses parts whose grids differ).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridInfo {
    pub file: String,
    pub hash: String,
    pub base: String,
    pub base_model: String,
    pub description: String,
    pub set: Vec<String>,
    /// The swept keys in grid order.
    pub keys: Vec<String>,
    pub values: BTreeMap<String, Vec<serde_json::Value>>,
    /// Each swept key's value in the base model (with `set`): the plots colour a run by the
    /// keys where it differs from these. `trace.order`, which no model holds, counts its
    /// first listed value as the base. Absent in files of older versions.
    #[serde(default)]
    pub base_values: BTreeMap<String, serde_json::Value>,
}

/// The value of a dotted key in a model, as JSON (None where the model has no such key).
fn model_value(model: &texsim_models::config::ModelConfig, key: &str) -> Option<serde_json::Value> {
    let t = toml::Value::Table(toml::Table::try_from(model).ok()?);
    key.split('.')
        .try_fold(&t, |v, k| v.get(k))
        .map(super::grid::value_to_json)
}

impl GridInfo {
    pub fn of(grid: &Grid) -> GridInfo {
        GridInfo {
            file: grid.path.display().to_string(),
            hash: grid.hash.clone(),
            base: grid.base_spec.clone(),
            base_model: grid.base.name.clone(),
            description: grid.description.clone(),
            set: grid.set.clone(),
            keys: grid.keys.iter().map(|k| k.key.clone()).collect(),
            values: grid
                .keys
                .iter()
                .map(|k| {
                    (
                        k.key.clone(),
                        k.values.iter().map(super::grid::value_to_json).collect(),
                    )
                })
                .collect(),
            base_values: grid
                .keys
                .iter()
                .filter_map(|k| {
                    let base = if super::grid::is_trace_key(&k.key) {
                        k.values.first().map(super::grid::value_to_json)?
                    } else {
                        model_value(&grid.base, &k.key)?
                    };
                    Some((k.key.clone(), base))
                })
                .collect(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkippedInfo {
    pub combination: usize,
    pub values: BTreeMap<String, serde_json::Value>,
    pub reason: String,
}

impl SkippedInfo {
    pub fn of(grid: &Grid, s: &Skipped) -> SkippedInfo {
        SkippedInfo {
            combination: s.combo,
            values: grid.values_json(&s.values).into_iter().collect(),
            reason: s.reason.clone(),
        }
    }
}

/// A Pareto front: the runs (in order of increasing cycles) that no other run beats on both
/// cycles per fragment and the metric.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParetoInfo {
    pub scene: String,
    /// `band_psnr_db` or `final_bit_exact_share` (higher is better).
    pub metric: String,
    pub runs: Vec<usize>,
}

/// The JSON output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepFile {
    pub format: String,
    pub grid: GridInfo,
    /// The traces as given, in order.
    pub traces: Vec<String>,
    /// `[i, n]` for a shard; absent for a whole sweep or a merge.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<[usize; 2]>,
    /// Runs in the whole grid (traces × combinations, skipped ones included), over all shards.
    pub runs_in_grid: usize,
    /// Combinations of the grid: run r is trace r / combinations, combination r % combinations.
    pub combinations: usize,
    /// Combinations of the grid that are not run, and why (a shard lists those of its runs).
    pub skipped: Vec<SkippedInfo>,
    pub columns: Vec<String>,
    #[serde(default)]
    pub pareto: Vec<ParetoInfo>,
    pub rows: Vec<Row>,
}

/// The CSV header: run, run_id, trace, scene, the grid keys, then the metrics.
pub fn columns(keys: &[String]) -> Vec<String> {
    let mut c: Vec<String> = ["run", "run_id", "trace", "scene"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    c.extend(keys.iter().cloned());
    c.extend(METRIC_COLUMNS.iter().map(|s| s.to_string()));
    c
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn json_cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => String::new(),
        other => match serde_json::from_value::<toml::Value>(other.clone()) {
            Ok(t) => display_value(&t),
            Err(_) => other.to_string(),
        },
    }
}

/// The CSV text of some rows.
pub fn csv_text(keys: &[String], rows: &[Row]) -> Result<String> {
    let cols = columns(keys);
    let mut out = cols
        .iter()
        .map(|c| csv_field(c))
        .collect::<Vec<_>>()
        .join(",");
    out.push('\n');
    for row in rows {
        let obj = match serde_json::to_value(row)? {
            serde_json::Value::Object(m) => m,
            _ => unreachable!("a row serializes to an object"),
        };
        let mut cells = Vec::with_capacity(cols.len());
        for c in &cols {
            let cell = if let Some(v) = obj.get(c.as_str()).filter(|_| !keys.contains(c)) {
                json_cell(v)
            } else {
                row.values.get(c).map(json_cell).unwrap_or_default()
            };
            cells.push(csv_field(&cell));
        }
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    Ok(out)
}

/// The CSV path of an output given as `RESULTS.csv` or `RESULTS.json` (both are written, side
/// by side); anything else is refused.
pub fn csv_path_of(output: &Path) -> Result<PathBuf> {
    match output.extension().and_then(|e| e.to_str()) {
        Some("csv") => Ok(output.to_path_buf()),
        Some("json") => Ok(output.with_extension("csv")),
        _ => bail!(
            "the output {} should be a .csv or .json file (the other is written beside it)",
            output.display()
        ),
    }
}

/// The JSON output beside a CSV output: `RESULTS.csv` → `RESULTS.json`.
pub fn json_path(csv: &Path) -> PathBuf {
    csv.with_extension("json")
}

/// Write the CSV and the JSON, both or neither.
pub fn write_outputs(csv: &Path, file: &SweepFile) -> Result<PathBuf> {
    let json = json_path(csv);
    let mut outs = crate::atomic::Outputs::new();
    let (c, j) = (outs.add("-o", csv, &[])?, outs.add("-o", &json, &[])?);
    outs.write_bytes(c, csv_text(&file.grid.keys, &file.rows)?.as_bytes())?;
    outs.write_bytes(j, &crate::commands::json_bytes(file)?)?;
    outs.commit()?;
    Ok(json)
}

/// Read a sweep output (the JSON, or the JSON beside a given CSV).
pub fn read_part(path: &Path) -> Result<SweepFile> {
    let json = if path.extension().is_some_and(|e| e == "json") {
        path.to_path_buf()
    } else {
        json_path(path)
    };
    let text = std::fs::read_to_string(&json).with_context(|| {
        format!(
            "cannot read sweep output {} (merge reads the JSON written beside each CSV)",
            json.display()
        )
    })?;
    let file: SweepFile = serde_json::from_str(&text)
        .with_context(|| format!("sweep output {} is not a sweep's JSON", json.display()))?;
    if file.format != FORMAT {
        bail!(
            "sweep output {} has format `{}`, expected `{FORMAT}`",
            json.display(),
            file.format
        );
    }
    Ok(file)
}
