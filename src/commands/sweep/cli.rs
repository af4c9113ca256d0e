//! The `texsim sweep` command line: arguments, and the printed summary.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Result};

use super::output::{self, ParetoInfo};
use super::run::Row;
use super::{merge, parse_shard, short_label, sweep, SweepOptions};
use crate::say;

/// `texsim sweep`: run a grid of models over traces (or `texsim sweep merge`).
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepCli {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// Traces to sweep.
    #[arg(required = true)]
    pub traces: Vec<PathBuf>,
    /// The grid file (base model and values per dotted key; see docs/sweeps.md).
    #[arg(long, required = true)]
    pub grid: Option<PathBuf>,
    /// The CSV (or the JSON) to write; the other, the journal and the plots go beside it.
    #[arg(short, long, required = true)]
    pub output: Option<PathBuf>,
    /// Run only the runs whose index % n == i (`--shard 0/4`); merge the parts with `sweep merge`.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Discard the journal of an earlier (interrupted) sweep and run everything again.
    #[arg(long)]
    pub fresh: bool,
    /// Do not draw the plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Do not render the ground truth (the quality columns are then `nan`).
    #[arg(long)]
    pub no_truth: bool,
    /// A scene file the traces may have been recorded from, tried before the scenes beside
    /// them (repeatable; each trace takes the first scene that records to it): for the truth,
    /// and to record a trace in the other orders of `trace.order`.
    #[arg(long, value_name = "FILE")]
    pub scene: Vec<PathBuf>,
    /// A rendered truth (`texsim truth SCENE -o TRUTH.exr`) to measure against instead of
    /// rendering one: one per trace, in the traces' order.
    #[arg(long, value_name = "FILE", conflicts_with = "no_truth")]
    pub truth: Vec<PathBuf>,
    /// Where rendered truths are kept for later sweeps (default `$XDG_CACHE_HOME/texsim/truth`,
    /// else `~/.cache/texsim/truth`).
    #[arg(long, value_name = "DIR")]
    pub truth_cache: Option<PathBuf>,
    /// Keep rendered truths in memory only.
    #[arg(long, conflicts_with = "truth_cache")]
    pub no_truth_cache: bool,
    /// Measure every run in full, also those whose model differs from another's only in
    /// `timing` and `cost` keys (by default they reuse its image, compare and quality).
    #[arg(long)]
    pub no_reuse: bool,
    /// The `against_*` columns: each image against this model's, run with the run's filter
    /// (`wide`), or the float reference's (`float`); `none` leaves them out (`nan`).
    #[arg(long, default_value = "wide", value_name = "MODEL|float|none")]
    pub against: String,
    /// Draw a tolerance line this many dB below the floor on the band-PSNR plots.
    #[arg(long, value_name = "DB")]
    pub tolerance: Option<f64>,
}

#[derive(clap::Subcommand, Debug)]
pub enum SweepCommand {
    /// Merge the outputs of `sweep --shard` runs (their CSVs or JSONs) into one.
    Merge {
        parts: Vec<PathBuf>,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long)]
        no_plots: bool,
    },
}

fn print_pareto(
    rows: &[Row],
    fronts: &[ParetoInfo],
    keys: &[String],
    values: &BTreeMap<String, Vec<serde_json::Value>>,
) -> Result<()> {
    let by_run: HashMap<usize, &Row> = rows.iter().map(|r| (r.run, r)).collect();
    for f in fronts {
        say!(
            "Pareto front on {} ({} vs cycles per fragment):",
            f.scene,
            f.metric
        );
        say!(
            "  {:>5} {:>8} {:>10} {:>10} {:>8}  configuration",
            "run",
            "cyc/frag",
            "band dB",
            "bit-exact",
            "ULP"
        );
        for r in f.runs.iter().filter_map(|i| by_run.get(i)) {
            say!(
                "  {:>5} {:>8.3} {:>10.2} {:>9.3}% {:>8}  {}",
                r.run,
                r.cycles_per_fragment,
                r.band_psnr_db,
                100.0 * r.final_bit_exact_share,
                r.color_max_ulp,
                short_label(keys, values, r)
            );
        }
    }
    Ok(())
}

/// Run the `sweep` command line.
pub fn main(cli: SweepCli) -> Result<ExitCode> {
    if let Some(SweepCommand::Merge {
        parts,
        output,
        no_plots,
    }) = cli.command
    {
        let m = merge(&parts, &output, !no_plots)?;
        say!(
            "merged {} parts: {} rows of {} runs → {} and {}",
            m.parts,
            m.rows.len(),
            m.runs_in_grid,
            m.csv.display(),
            m.json.display()
        );
        report_plots(&m.plots, &m.plot_note)?;
        let f = output::read_part(&m.json)?;
        print_pareto(&m.rows, &m.pareto, &f.grid.keys, &f.grid.values)?;
        return Ok(ExitCode::SUCCESS);
    }
    let grid = cli
        .grid
        .ok_or_else(|| anyhow!("sweep: --grid is required"))?;
    let output = cli.output.ok_or_else(|| anyhow!("sweep: -o is required"))?;
    let opts = SweepOptions {
        traces: cli.traces,
        grid,
        output,
        shard: cli.shard,
        fresh: cli.fresh,
        plots: !cli.no_plots,
        truth: !cli.no_truth,
        truth_sources: super::TruthSources {
            scenes: cli.scene,
            cache_dir: if cli.no_truth_cache {
                None
            } else {
                cli.truth_cache.or_else(super::truth_cache::default_dir)
            },
        },
        truth_files: cli.truth,
        reuse: !cli.no_reuse,
        against: (cli.against != "none").then_some(cli.against),
        progress: true,
        tolerance_db: cli.tolerance,
    };
    let s = sweep(&opts)?;
    let skipped: usize = s.skipped.iter().map(|(_, n)| n).sum();
    let part = if opts.shard.is_some() {
        " (of this shard's)"
    } else {
        ""
    };
    say!(
        "grid {}: {} combinations; {} valid models and {skipped} skipped{part}",
        opts.grid.display(),
        s.combinations,
        s.models,
    );
    for (reason, n) in &s.skipped {
        say!("  skipped {n}: {reason}");
    }
    let shard = match opts.shard {
        Some((i, n)) => format!(" (shard {i}/{n}: {} of them)", s.selected),
        None => String::new(),
    };
    say!(
        "{} runs ({} traces × {} combinations){shard}: {} from the journal, {} run now, in {:.2} s on {} threads",
        s.runs_in_grid,
        opts.traces.len(),
        s.combinations,
        s.resumed,
        s.ran,
        s.wall_seconds,
        rayon::current_num_threads()
    );
    if s.reused > 0 {
        say!(
            "  {} of the runs now differ from another only in `timing`/`cost` keys or `trace.order`: they ran their timed replay alone and reused its image, compare and quality",
            s.reused
        );
    }
    for (scene, origin) in &s.truths {
        say!("truth: {}", super::describe_truth(scene, origin));
    }
    for r in &s.recorded {
        say!("trace: {}", super::describe_recorded(r));
    }
    if s.stale > 0 {
        say!(
            "  {} of the runs had journal rows made from other content (the trace, its truth's scene or the model changed since): run again",
            s.stale
        );
    }
    say!(
        "wrote {} and {} (journal {})",
        s.csv.display(),
        s.json.display(),
        s.journal.display()
    );
    report_plots(&s.plots, &s.plot_note)?;
    let f = output::read_part(&s.json)?;
    print_pareto(&s.rows, &s.pareto, &f.grid.keys, &f.grid.values)?;
    Ok(ExitCode::SUCCESS)
}

fn report_plots(plots: &[PathBuf], note: &Option<String>) -> Result<()> {
    if !plots.is_empty() {
        say!("plots:");
        for p in plots {
            say!("  {}", p.display());
        }
    }
    if let Some(n) = note {
        say!("{n}");
    }
    Ok(())
}
