//! `texsim sweep TRACE... --grid GRID.toml -o RESULTS.csv [--shard i/n]` and
//! `texsim sweep merge PART... -o RESULTS.csv`: accuracy-vs-cost sweeps over model keys.
//!
//! The grid (`grid.rs`) names a base model and values per dotted key; the run set is every
//! trace × every valid combination, in grid order. Runs go in parallel (rayon) and each finished
//! row is appended to a journal beside the output (`run.rs`), so an interrupted sweep rerun with
//! the same arguments skips what is done. The CSV and JSON (`output.rs`) are written atomically
//! at the end, with plots (`plot.rs`). `docs/sweeps.md` is the user's guide.

mod cli;
pub(crate) mod draw;
pub mod grid;
mod merge;
pub mod output;
pub mod plot;
mod progress;
pub mod run;
pub mod truth_cache;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rayon::prelude::*;

use crate::replay::TraceJob;
use crate::trace::FragmentOrder;
pub use cli::{main, SweepCli, SweepCommand};
pub use grid::Grid;
pub use merge::{merge, MergeSummary};
pub use output::{ParetoInfo, SweepFile};
use run::{run_id, run_one, Functional, Journal, PreparedTrace};
pub use run::{Row, TruthOrigin, TruthSources};

/// What `sweep` does.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    pub traces: Vec<PathBuf>,
    pub grid: PathBuf,
    /// The CSV or the JSON; the other goes beside it, the journal too (`.csv.journal`).
    pub output: PathBuf,
    /// `(i, n)`: only runs whose index % n == i.
    pub shard: Option<(usize, usize)>,
    /// Discard the journal and run everything again.
    pub fresh: bool,
    pub plots: bool,
    /// Measure quality against the ground truth (rendered once per scene).
    pub truth: bool,
    /// Scene files to find the truths' scenes in, and the truth cache on disk.
    pub truth_sources: TruthSources,
    /// Rendered truths (`texsim truth`), one per trace in order (`--truth`): nothing rendered.
    pub truth_files: Vec<PathBuf>,
    /// Runs of models with the same functional part reuse the first one's image, compare and
    /// quality (only their timed replays run); `false` measures every run in full.
    pub reuse: bool,
    /// Measure each image against this model's (run with the run's filter) or `float`'s;
    /// `None`: no such columns.
    pub against: Option<String>,
    /// Progress on stderr (a bar on a terminal, lines otherwise).
    pub progress: bool,
    /// The plots' tolerance line: this many dB below the floor (`--tolerance`).
    pub tolerance_db: Option<f64>,
}

impl SweepOptions {
    pub fn new(traces: Vec<PathBuf>, grid: PathBuf, output: PathBuf) -> SweepOptions {
        SweepOptions {
            traces,
            grid,
            output,
            shard: None,
            fresh: false,
            plots: true,
            truth: true,
            truth_sources: TruthSources::default(),
            truth_files: Vec::new(),
            reuse: true,
            against: Some("wide".into()),
            progress: false,
            tolerance_db: None,
        }
    }
}

/// What a sweep did.
#[derive(Clone, Debug)]
pub struct SweepSummary {
    /// Combinations in the grid's cartesian product.
    pub combinations: usize,
    /// Valid models among the combinations this sweep validated (all of them, or its shard's).
    pub models: usize,
    /// Skipped combinations by reason, with their counts.
    pub skipped: Vec<(String, usize)>,
    /// Runs in the whole grid (traces × combinations, skipped ones included).
    pub runs_in_grid: usize,
    /// Runs of this shard.
    pub selected: usize,
    /// Of those: taken from the journal, and run now.
    pub resumed: usize,
    /// Of the runs now: those the journal held for the same trace path and values but other
    /// content (a changed trace, truth scene or model).
    pub stale: usize,
    pub ran: usize,
    /// Of the runs now: those that reused another run's image, compare and quality.
    pub reused: usize,
    /// Each trace's truth: the scene (or truth file) and how it was obtained.
    pub truths: Vec<(String, TruthOrigin)>,
    /// The traces recorded in another fragment order (`trace.order`), in the order recorded.
    pub recorded: Vec<Recorded>,
    pub rows: Vec<Row>,
    pub csv: PathBuf,
    pub json: PathBuf,
    pub journal: PathBuf,
    pub plots: Vec<PathBuf>,
    /// Why the plots were not written, if they were not.
    pub plot_note: Option<String>,
    pub pareto: Vec<ParetoInfo>,
    pub wall_seconds: f64,
}

/// A tolerance is a positive number of dB, at most 60 (as `narrow --tolerance`).
pub fn check_tolerance(t: f64) -> Result<()> {
    if !(t.is_finite() && t > 0.0 && t <= 60.0) {
        bail!("--tolerance {t} is out of range (expected a number of dB in (0, 60])");
    }
    Ok(())
}

/// Parse `i/n`.
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}`: expected i/n, e.g. 0/4"))?;
    let i: usize = i.trim().parse().map_err(|_| format!("`{s}`: bad index"))?;
    let n: usize = n.trim().parse().map_err(|_| format!("`{s}`: bad count"))?;
    if n == 0 || i >= n {
        return Err(format!("`{s}`: need 0 <= i < n"));
    }
    Ok((i, n))
}

/// Skip reasons with their counts, most frequent first (then by text).
fn count_reasons(skipped: &[grid::Skipped]) -> Vec<(String, usize)> {
    let mut m: BTreeMap<&str, usize> = BTreeMap::new();
    for s in skipped {
        *m.entry(&s.reason).or_default() += 1;
    }
    let mut v: Vec<(String, usize)> = m.into_iter().map(|(k, n)| (k.to_string(), n)).collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    v
}

/// A short label of a run for plots and tables: the filter, then the other swept keys that
/// vary (`texel_coord 6, lambda 4`).
pub fn short_label(
    keys: &[String],
    values: &BTreeMap<String, Vec<serde_json::Value>>,
    row: &Row,
) -> String {
    let mut parts = vec![row.filter.clone()];
    for k in keys {
        if k.starts_with("filter.kind") || k == "filter.max_probes" {
            continue;
        }
        if values.get(k).map(|v| v.len() <= 1).unwrap_or(true) {
            continue;
        }
        parts.push(format!(
            "{} {}",
            plot::short_key(k),
            plot::cell(row.values.get(k))
        ));
    }
    parts.join(", ")
}

/// The Pareto fronts of some rows, per scene, for band PSNR and bit-exact share.
pub fn pareto_fronts(rows: &[Row]) -> Vec<ParetoInfo> {
    let mut scenes: Vec<&str> = rows.iter().map(|r| r.scene.as_str()).collect();
    scenes.sort();
    scenes.dedup();
    let mut out = Vec::new();
    for scene in scenes {
        let rs: Vec<&Row> = rows.iter().filter(|r| r.scene == scene).collect();
        for (metric, f) in [
            ("band_psnr_db", plot::band_psnr as fn(&Row) -> f64),
            ("final_bit_exact_share", plot::exact_pct),
        ] {
            let pts: Vec<(f64, f64)> = rs.iter().map(|r| (r.cycles_per_fragment, f(r))).collect();
            let front = plot::pareto_front(&pts);
            if front.is_empty() {
                continue;
            }
            out.push(ParetoInfo {
                scene: scene.to_string(),
                metric: metric.to_string(),
                runs: front.iter().map(|&i| rs[i].run).collect(),
            });
        }
    }
    out
}

fn write_plots_for(
    file: &SweepFile,
    csv: &Path,
    tolerance_db: Option<f64>,
) -> (Vec<PathBuf>, Option<String>) {
    let label = |r: &Row| short_label(&file.grid.keys, &file.grid.values, r);
    let input = plot::PlotInput {
        csv,
        keys: &file.grid.keys,
        values: &file.grid.values,
        rows: &file.rows,
        label: &label,
        base_values: &file.grid.base_values,
        tolerance_db,
    };
    match plot::write_plots(&input) {
        Ok(p) => (p, None),
        Err(e) => (Vec::new(), Some(format!("plots not written: {e:#}"))),
    }
}

/// Run a sweep.
pub fn sweep(opts: &SweepOptions) -> Result<SweepSummary> {
    let start = Instant::now();
    if opts.traces.is_empty() {
        bail!("sweep: no trace given");
    }
    if let Some(t) = opts.tolerance_db {
        check_tolerance(t)?;
    }
    let grid = Grid::load(&opts.grid)?;
    let combinations = grid.combinations();
    let runs_in_grid = opts.traces.len().saturating_mul(combinations);
    let (shard_i, shard_n) = opts.shard.unwrap_or((0, 1));
    // Run r is trace r / C, combination r % C; a shard's runs are enumerated directly, so only
    // its own combinations are validated (never the whole product).
    let selected_runs: Vec<(usize, usize)> = {
        let count = match runs_in_grid.checked_sub(shard_i) {
            Some(left) if left > 0 => (left - 1) / shard_n + 1,
            _ => 0,
        };
        crate::limits::check(
            format_args!(
                "grid {}: the runs this sweep validates ({} traces × {combinations} combinations{})",
                opts.grid.display(),
                opts.traces.len(),
                opts.shard.map(|(i, n)| format!(", shard {i}/{n}")).unwrap_or_default()
            ),
            count as u64,
            crate::limits::budget().sweep_runs,
            "sweep-runs",
        )
        .context("`--shard i/n` splits a grid into parts that are validated apart")?;
        (shard_i..runs_in_grid)
            .step_by(shard_n)
            .map(|r| (r / combinations, r % combinations))
            .collect()
    };
    // The models of the combinations these runs use, validated once each.
    let (models, skipped): (BTreeMap<usize, grid::ModelSpec>, Vec<grid::Skipped>) =
        if opts.shard.is_none() {
            let (m, s) = grid.expand()?;
            (m.into_iter().map(|m| (m.combo, m)).collect(), s)
        } else {
            let combos: std::collections::BTreeSet<usize> =
                selected_runs.iter().map(|&(_, c)| c).collect();
            let (mut m, mut s) = (BTreeMap::new(), Vec::new());
            for c in combos {
                match grid.model_of(c)? {
                    Ok(spec) => {
                        m.insert(c, spec);
                    }
                    Err(skip) => s.push(skip),
                }
            }
            (m, s)
        };
    if models.is_empty() && opts.shard.is_none() {
        let reasons = count_reasons(&skipped)
            .iter()
            .map(|(r, n)| format!("{n}× {r}"))
            .collect::<Vec<_>>()
            .join("; ");
        bail!(
            "grid {}: none of its {} combinations is a valid model ({reasons})",
            opts.grid.display(),
            combinations
        );
    }
    let csv = output::csv_path_of(&opts.output)?;

    if !opts.truth_files.is_empty() {
        if !opts.truth {
            bail!("sweep: --truth FILE and --no-truth contradict each other");
        }
        if opts.truth_files.len() != opts.traces.len() {
            bail!(
                "sweep: {} --truth files for {} traces (give one per trace, in the traces' order)",
                opts.truth_files.len(),
                opts.traces.len()
            );
        }
    }
    let show = progress::Show::of(opts.progress);

    // Open every trace (and get its truth) before running anything. With `trace.order`, each
    // trace is wanted in the orders of this shard's valid combinations: in its own, as given;
    // in another, recorded from its scene (the one its truth is found by) into a scratch
    // directory removed at the end.
    let mut traces: Vec<PreparedTrace> = Vec::new();
    let mut variant_of: HashMap<(usize, FragmentOrder), usize> = HashMap::new();
    let mut given_orders: Vec<FragmentOrder> = Vec::new();
    let mut truths = Vec::new();
    let mut recorded = Vec::new();
    let mut scratch: Option<Scratch> = None;
    for (ti, t) in opts.traces.iter().enumerate() {
        let job = TraceJob::open(t)?;
        let content = run::file_hash(t)?;
        let own = job.header.order;
        given_orders.push(own);
        let mut orders: Vec<FragmentOrder> = Vec::new();
        if grid.order_key.is_some() {
            for &(rt, c) in &selected_runs {
                if let (true, Some(spec)) = (rt == ti, models.get(&c)) {
                    let o = grid.order_of(&spec.values).unwrap_or(own);
                    if !orders.contains(&o) {
                        orders.push(o);
                    }
                }
            }
        }
        let records = orders.iter().any(|&o| o != own);
        let wants_truth = opts.truth && opts.truth_files.get(ti).is_none();
        let found = if records || wants_truth {
            let pb = show.step(&if wants_truth {
                format!(
                    "the ground truth of {} (scene `{}`)",
                    t.display(),
                    job.header.scene_name
                )
            } else {
                format!(
                    "the scene of {} (`{}`), to record it in other orders",
                    t.display(),
                    job.header.scene_name
                )
            });
            let found = run::find_scene(&job, &opts.truth_sources.scenes)?;
            let found = match found {
                Ok(f) => f,
                Err(tried) if wants_truth => {
                    pb.finish_and_clear();
                    return Err(run::no_truth_scene(&job, &tried));
                }
                Err(tried) => {
                    pb.finish_and_clear();
                    let name = crate::trace::escape_text(&job.header.scene_name);
                    let other: Vec<&str> = orders
                        .iter()
                        .filter(|&&o| o != own)
                        .map(|&o| grid::order_name(o))
                        .collect();
                    bail!(
                        "grid {}: `{}` wants trace {} (recorded in {} order) in {} order, which needs the scene `{name}` it was recorded from to record it again, and no candidate records to this trace ({}); put that scene file beside the trace as {name}.toml or name it with --scene FILE",
                        opts.grid.display(),
                        grid::ORDER_KEY,
                        t.display(),
                        grid::order_name(own),
                        other.join(" and "),
                        run::no_scene_reason(&tried)
                    );
                }
            };
            let truth = if wants_truth {
                Some(run::truth_of_scene(&job, &found, &opts.truth_sources)?)
            } else {
                None
            };
            pb.finish_and_clear();
            Some((found, truth))
        } else {
            None
        };
        let truth = if !opts.truth {
            None
        } else if let Some(f) = opts.truth_files.get(ti) {
            Some(run::truth_from_file(&job, f)?)
        } else {
            found.as_ref().and_then(|(_, t)| t.clone())
        };
        if let Some(tr) = &truth {
            show.line(&format!(
                "truth of {}: {}",
                t.display(),
                describe_truth(&tr.scene, &tr.origin)
            ));
            truths.push((tr.scene.clone(), tr.origin.clone()));
        }
        for &o in orders.iter().filter(|&&o| o != own) {
            let (found, _) = found.as_ref().expect("a scene was found to record from");
            let dir = match &mut scratch {
                Some(s) => s,
                None => scratch.insert(Scratch::new()?),
            };
            let path = dir.file(&format!("{ti}-{}.trace", grid::order_name(o)));
            let what = format!("{} in {} order", t.display(), grid::order_name(o));
            let pb = show.step(&format!("recording {what} from {}", found.label));
            let started = Instant::now();
            let rjob = run::record_in_order(&job, found, o, &path)
                .with_context(|| format!("recording {what} (`{}`)", grid::ORDER_KEY))?;
            let seconds = started.elapsed().as_secs_f64();
            pb.finish_and_clear();
            let r = Recorded {
                trace: t.display().to_string(),
                order: o,
                scene: found.label.clone(),
                quads: rjob.header.quad_count,
                seconds,
            };
            show.line(&describe_recorded(&r));
            recorded.push(r);
            variant_of.insert((ti, o), traces.len());
            traces.push(PreparedTrace {
                name: t.display().to_string(),
                content: run::file_hash(&path)?,
                job: rjob,
                truth: truth.clone(),
            });
        }
        variant_of.insert((ti, own), traces.len());
        traces.push(PreparedTrace {
            name: t.display().to_string(),
            job,
            content,
            truth,
        });
    }

    // This shard's runs of valid models, in run order.
    struct Planned<'a> {
        run: usize,
        /// The trace as given (its index in `opts.traces`), and the trace run (in `traces`:
        /// that one, or one recorded from its scene in another order).
        given: usize,
        trace: usize,
        spec: &'a grid::ModelSpec,
        id: String,
    }
    let selected: Vec<Planned> = selected_runs
        .iter()
        .filter_map(|&(ti, c)| {
            let spec = models.get(&c)?;
            let order = grid.order_of(&spec.values).unwrap_or(given_orders[ti]);
            let v = variant_of[&(ti, order)];
            let t = &traces[v];
            Some(Planned {
                run: ti * combinations + c,
                given: ti,
                trace: v,
                spec,
                id: run_id(
                    &t.content,
                    &spec.fingerprint,
                    t.truth.as_ref().map(|t| t.key.as_str()),
                    opts.against.as_deref(),
                ),
            })
        })
        .collect();

    let journal_path = Journal::path_for(&csv);
    let (journal, done) = Journal::open(&journal_path, opts.fresh)?;
    let values_of = |p: &Planned| -> BTreeMap<String, serde_json::Value> {
        grid.values_json(&p.spec.values).into_iter().collect()
    };
    let mut rows: Vec<Option<Row>> = selected
        .iter()
        .map(|p| {
            done.get(&p.id).map(|r| Row {
                run: p.run,
                values: values_of(p),
                ..r.clone()
            })
        })
        .collect();
    let resumed = rows.iter().filter(|r| r.is_some()).count();
    // Journal rows of the same trace path and values but another run id were made from other
    // content (the trace, its truth's scene or the model changed): they are run again.
    let by_name: std::collections::HashSet<(String, String)> = done
        .values()
        .map(|r| {
            (
                r.trace.clone(),
                serde_json::to_string(&r.values).unwrap_or_default(),
            )
        })
        .collect();
    let stale = selected
        .iter()
        .zip(&rows)
        .filter(|(p, r)| {
            r.is_none()
                && by_name.contains(&(
                    traces[p.trace].name.clone(),
                    serde_json::to_string(&values_of(p)).unwrap_or_default(),
                ))
        })
        .count();
    let pending: Vec<(usize, &Planned)> = selected
        .iter()
        .enumerate()
        .filter(|(i, _)| rows[*i].is_none())
        .collect();

    // Runs of one trace whose models have the same functional part draw the same image and
    // compare the same: the first pending run of each such group measures it in full, the
    // others run only their timed replay and take the rest from it. A trace recorded in
    // another order (`trace.order`) is in its given trace's groups: the recorder decides each
    // pixel's primitive before it emits any quad, so the order moves the quads, never a
    // pixel's colour (each reusing run checks that its image is the same bit for bit).
    let mut groups: Vec<Vec<(usize, &Planned)>> = Vec::new();
    let mut group_of: HashMap<(usize, &str), usize> = HashMap::new();
    for &(slot, p) in &pending {
        if !opts.reuse {
            groups.push(vec![(slot, p)]);
            continue;
        }
        let g = *group_of
            .entry((p.given, p.spec.functional.as_str()))
            .or_insert_with(|| {
                groups.push(Vec::new());
                groups.len() - 1
            });
        groups[g].push((slot, p));
    }

    let pb = progress::RunProgress::new(show, pending.len());
    let failures = AtomicUsize::new(0);
    let reused = AtomicUsize::new(0);
    let run_planned = |slot: usize, p: &Planned, reuse: Option<&Functional>| {
        let t = &traces[p.trace];
        let res = run_one(
            t,
            &p.spec.model,
            opts.against.as_deref(),
            p.run,
            p.id.clone(),
            values_of(p),
            reuse,
        )
        .with_context(|| {
            format!(
                "run {} ({} with {})",
                p.run,
                t.name,
                grid.overrides(&p.spec.values).join(" ")
            )
        })
        .and_then(|(row, f)| journal.append(&row).map(|_| (row, f)));
        match &res {
            Err(_) => {
                failures.fetch_add(1, Ordering::Relaxed);
            }
            Ok(_) if reuse.is_some() => {
                reused.fetch_add(1, Ordering::Relaxed);
            }
            Ok(_) => {}
        }
        pb.finished(&grid.overrides(&p.spec.values).join(" "));
        (slot, res)
    };
    let results: Vec<(usize, Result<Row>)> = groups
        .par_iter()
        .map(|g| {
            let (&(slot, first), rest) = g.split_first().expect("groups are not empty");
            let (slot, first) = run_planned(slot, first, None);
            let functional = first.as_ref().ok().map(|(_, f)| f.clone());
            let mut out: Vec<(usize, Result<Row>)> = rest
                .par_iter()
                .map(|&(slot, p)| {
                    let (slot, r) = run_planned(slot, p, functional.as_ref());
                    (slot, r.map(|(row, _)| row))
                })
                .collect();
            out.push((slot, first.map(|(row, _)| row)));
            out
        })
        .collect::<Vec<_>>()
        .into_iter()
        .flatten()
        .collect();
    pb.finish();
    let ran = results.len();
    let mut errors = Vec::new();
    for (slot, res) in results {
        match res {
            Ok(row) => rows[slot] = Some(row),
            Err(e) => errors.push(e),
        }
    }
    if !errors.is_empty() {
        let n = errors.len();
        let first = errors.swap_remove(0);
        return Err(first.context(format!(
            "{n} of {ran} runs failed (the {} finished ones are in the journal {}; rerun to retry the rest)",
            ran - n + resumed,
            journal_path.display()
        )));
    }
    let rows: Vec<Row> = rows
        .into_iter()
        .map(|r| r.expect("every run finished"))
        .collect();

    let file = SweepFile {
        format: output::FORMAT.to_string(),
        grid: output::GridInfo::of(&grid),
        traces: traces.iter().map(|t| t.name.clone()).collect(),
        shard: opts.shard.map(|(i, n)| [i, n]),
        runs_in_grid,
        combinations,
        skipped: skipped
            .iter()
            .map(|s| output::SkippedInfo::of(&grid, s))
            .collect(),
        columns: output::columns(&file_keys(&grid)),
        pareto: pareto_fronts(&rows),
        rows,
    };
    let json = output::write_outputs(&csv, &file)?;
    let (plots, plot_note) = if !opts.plots {
        (Vec::new(), None)
    } else if opts.shard.is_some() {
        (
            Vec::new(),
            Some("plots are drawn by `sweep merge`, not per shard".to_string()),
        )
    } else {
        write_plots_for(&file, &csv, opts.tolerance_db)
    };
    Ok(SweepSummary {
        combinations,
        models: models.len(),
        stale,
        skipped: count_reasons(&skipped),
        runs_in_grid,
        selected: selected.len(),
        resumed,
        ran,
        reused: reused.into_inner(),
        truths,
        recorded,
        pareto: file.pareto.clone(),
        rows: file.rows,
        csv: csv.clone(),
        json,
        journal: journal_path,
        plots,
        plot_note,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

fn file_keys(grid: &Grid) -> Vec<String> {
    grid.keys.iter().map(|k| k.key.clone()).collect()
}

/// A trace recorded again in another fragment order, for `trace.order`.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    /// The trace it was recorded for, as given.
    pub trace: String,
    pub order: FragmentOrder,
    /// The scene it was recorded from (`built-in scene `puzzle``, `scene file …`).
    pub scene: String,
    pub quads: u64,
    pub seconds: f64,
}

/// A recording, for the progress lines and the summary.
pub fn describe_recorded(r: &Recorded) -> String {
    format!(
        "recorded {} in {} order from {}: {} quads in {:.2} s",
        r.trace,
        grid::order_name(r.order),
        r.scene,
        r.quads,
        r.seconds
    )
}

/// The scratch directory of the traces a sweep records (`trace.order`): removed with its files
/// when the sweep ends, and on SIGINT/SIGTERM (`crate::cleanup`).
struct Scratch {
    dir: tempfile::TempDir,
    files: Vec<PathBuf>,
}

impl Scratch {
    fn new() -> Result<Scratch> {
        let dir = tempfile::Builder::new()
            .prefix("texsim-sweep-")
            .tempdir()
            .context("cannot create a scratch directory for the recorded traces")?;
        crate::cleanup::register(dir.path());
        Ok(Scratch {
            dir,
            files: Vec::new(),
        })
    }

    /// A file in it (registered for the signal cleanup by its writer).
    fn file(&mut self, name: &str) -> PathBuf {
        let p = self.dir.path().join(name);
        self.files.push(p.clone());
        p
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        for f in &self.files {
            let _ = std::fs::remove_file(f);
            crate::cleanup::unregister(f);
        }
        crate::cleanup::unregister(self.dir.path());
    }
}

/// How a truth was obtained, for the progress lines and the summary.
pub fn describe_truth(scene: &str, origin: &TruthOrigin) -> String {
    match origin {
        TruthOrigin::Rendered(secs, Some(p)) => format!(
            "rendered from {scene} in {secs:.1} s, cached as {}",
            p.display()
        ),
        TruthOrigin::Rendered(secs, None) => {
            format!("rendered from {scene} in {secs:.1} s")
        }
        TruthOrigin::Memory => format!("from {scene}, rendered earlier in this process"),
        TruthOrigin::Disk(p) => format!("from {scene} via the truth cache {}", p.display()),
        TruthOrigin::File(p) => format!("read from {}", p.display()),
    }
}
