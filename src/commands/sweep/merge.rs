//! `texsim sweep merge PART... -o RESULTS.csv`: join the outputs of `sweep --shard` runs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use super::output::{self, ParetoInfo, SweepFile};
use super::run::Row;
use super::{pareto_fronts, write_plots_for};

/// What a merge did.
#[derive(Clone, Debug)]
pub struct MergeSummary {
    pub parts: usize,
    pub rows: Vec<Row>,
    pub runs_in_grid: usize,
    pub csv: PathBuf,
    pub json: PathBuf,
    pub plots: Vec<PathBuf>,
    pub plot_note: Option<String>,
    pub pareto: Vec<ParetoInfo>,
}

/// Merge shard outputs (their JSON files, or the CSVs with the JSON beside them) into one.
/// Refuses parts of different grids or traces, conflicting rows and missing runs.
pub fn merge(parts: &[PathBuf], output: &Path, plots: bool) -> Result<MergeSummary> {
    if parts.is_empty() {
        bail!("sweep merge: no part given");
    }
    let csv = output::csv_path_of(output)?;
    let output = csv.as_path();
    let files: Vec<SweepFile> = parts
        .iter()
        .map(|p| output::read_part(p))
        .collect::<Result<_>>()?;
    let first = &files[0];
    for (p, f) in parts.iter().zip(&files).skip(1) {
        if f.grid.hash != first.grid.hash || f.grid.keys != first.grid.keys {
            bail!(
                "{} was made with another grid ({} `{}`) than {} ({} `{}`): refusing to merge",
                p.display(),
                f.grid.hash,
                f.grid.file,
                parts[0].display(),
                first.grid.hash,
                first.grid.file
            );
        }
        if f.traces != first.traces {
            bail!(
                "{} swept other traces ({}) than {} ({}): refusing to merge",
                p.display(),
                f.traces.join(" "),
                parts[0].display(),
                first.traces.join(" ")
            );
        }
    }
    let mut by_run: BTreeMap<usize, (Row, &Path)> = BTreeMap::new();
    for (p, f) in parts.iter().zip(&files) {
        for r in &f.rows {
            match by_run.get(&r.run) {
                Some((old, from)) if old.without_wall_time() != r.without_wall_time() => bail!(
                    "run {} differs between {} and {}: refusing to merge",
                    r.run,
                    from.display(),
                    p.display()
                ),
                Some(_) => {}
                None => {
                    by_run.insert(r.run, (r.clone(), p.as_path()));
                }
            }
        }
    }
    // Skipped combinations, from every part (a shard lists those of its own runs).
    let mut skipped: BTreeMap<usize, output::SkippedInfo> = BTreeMap::new();
    for f in &files {
        for s in &f.skipped {
            skipped.entry(s.combination).or_insert_with(|| s.clone());
        }
    }
    let combinations = first.combinations.max(1);
    let missing: Vec<usize> = (0..first.runs_in_grid)
        .filter(|i| !by_run.contains_key(i) && !skipped.contains_key(&(i % combinations)))
        .collect();
    if !missing.is_empty() {
        let mut shards: Vec<String> = files
            .iter()
            .filter_map(|f| f.shard.map(|[_, n]| n))
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .flat_map(|n| {
                let missing = &missing;
                (0..n)
                    .filter(move |i| missing.iter().any(|m| m % n == *i))
                    .map(move |i| format!("{i}/{n}"))
            })
            .collect();
        shards.dedup();
        bail!(
            "the parts cover {} of the grid's {} runs; missing {} (e.g. run {}){}",
            by_run.len(),
            first.runs_in_grid,
            missing.len(),
            missing[0],
            if shards.is_empty() {
                String::new()
            } else {
                format!("; shards with missing runs: {}", shards.join(", "))
            }
        );
    }
    if let Some(extra) = by_run.keys().find(|&&r| r >= first.runs_in_grid) {
        bail!(
            "run {extra} is beyond the grid's {} runs",
            first.runs_in_grid
        );
    }
    let rows: Vec<Row> = by_run.into_values().map(|(r, _)| r).collect();
    let file = SweepFile {
        shard: None,
        skipped: skipped.into_values().collect(),
        pareto: pareto_fronts(&rows),
        rows,
        ..first.clone()
    };
    let json = output::write_outputs(output, &file)?;
    let (plots, plot_note) = if plots {
        write_plots_for(&file, output, None)
    } else {
        (Vec::new(), None)
    };
    Ok(MergeSummary {
        parts: parts.len(),
        runs_in_grid: file.runs_in_grid,
        pareto: file.pareto.clone(),
        rows: file.rows,
        csv: output.to_path_buf(),
        json,
        plots,
        plot_note,
    })
}
