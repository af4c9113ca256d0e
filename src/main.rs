//! The `texsim` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use texsim::commands::{self, compare, replay, write_json};
use texsim::replay::{load_model, with_filter, TraceJob};
use texsim::trace::{self, FragmentOrder};
use texsim::truth::TruthOptions;
use texsim_models::config::FilterKind;

#[derive(Parser)]
#[command(
    name = "texsim",
    version,
    about = "Cycle-level, bit-accurate simulator of a hardware texture unit"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Order {
    Scanline,
    Tiled,
    Morton,
}

#[derive(Clone, Copy, ValueEnum)]
enum FilterArg {
    Trilinear,
    Footprint,
    Ext,
    Ewa,
}

impl From<FilterArg> for FilterKind {
    fn from(f: FilterArg) -> Self {
        match f {
            FilterArg::Trilinear => FilterKind::Trilinear,
            FilterArg::Footprint => FilterKind::Footprint,
            FilterArg::Ext => FilterKind::Ext,
            FilterArg::Ewa => FilterKind::Ewa,
        }
    }
}

/// Model selection shared by replay and compare.
#[derive(clap::Args)]
struct ModelArgs {
    /// Model file or preset name.
    #[arg(short, long, default_value = "d3d11")]
    model: String,
    /// Replace the model's texture filter.
    #[arg(long, value_enum)]
    filter: Option<FilterArg>,
    /// Replace the model's probe cap (with --filter footprint or ext).
    #[arg(long)]
    max_probes: Option<u32>,
}

impl ModelArgs {
    fn load(&self) -> Result<texsim_models::config::ModelConfig> {
        let m = load_model(&self.model)?;
        match (self.filter, self.max_probes) {
            (None, None) => Ok(m),
            (f, n) => {
                let kind = f.map(FilterKind::from).unwrap_or(m.filter.kind);
                with_filter(m, kind, n)
            }
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Record, replay, compare and measure the built-in checker-plane scene (the main job).
    Demo {
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
    },
    /// Rasterize a scene (file or built-in name) into a trace.
    Record {
        scene: String,
        #[arg(short, long)]
        output: PathBuf,
        /// Fragment order (default: the scene's).
        #[arg(long, value_enum)]
        order: Option<Order>,
    },
    /// Inspect a trace.
    Trace {
        #[command(subcommand)]
        command: TraceCommand,
    },
    /// Run a trace through the fixed-point model (or, with --reference, the float reference).
    Replay {
        trace: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long)]
        stats: Option<PathBuf>,
        #[arg(long)]
        reference: bool,
        /// Ground truth from `texsim truth` (EXR) to measure quality against.
        #[arg(long)]
        truth: Option<PathBuf>,
    },
    /// Run the fixed-point model and the float reference side by side, stage by stage.
    Compare {
        trace: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        #[arg(long)]
        report: Option<PathBuf>,
        /// Write |fixed − float| × 32 as a PNG.
        #[arg(long)]
        diff: Option<PathBuf>,
        #[arg(long)]
        truth: Option<PathBuf>,
    },
    /// Render the supersampled ground truth of a scene (file or built-in name).
    Truth {
        scene: String,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long)]
        png: Option<PathBuf>,
        /// Also render at double density and report how much the truth moves.
        #[arg(long)]
        check: bool,
        #[arg(long, default_value_t = 64)]
        max_samples: u32,
    },
    /// List the model presets.
    Models,
}

#[derive(Subcommand)]
enum TraceCommand {
    /// Summarise a trace (and verify every chunk).
    Info { trace: PathBuf },
    /// Print the items of a small trace, one per line.
    Dump {
        trace: PathBuf,
        #[arg(long, default_value_t = 100)]
        max: usize,
    },
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Demo { out } => {
            let ok = commands::demo::demo(&out)?;
            Ok(if ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Record {
            scene,
            output,
            order,
        } => {
            let s = commands::load_scene(&scene)?;
            let order = order.map(|o| match o {
                Order::Scanline => FragmentOrder::Scanline,
                Order::Tiled => FragmentOrder::Tiled,
                Order::Morton => FragmentOrder::Morton,
            });
            let (p, q) = commands::record::record_scene(&s, &output, order)?;
            println!("recorded {}: {p} primitives, {q} quads", output.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Trace { command } => {
            match command {
                TraceCommand::Info { trace: path } => {
                    let r = trace::open_trace(&path)
                        .with_context(|| format!("cannot read trace {}", path.display()))?;
                    let s =
                        trace::summarize(r).with_context(|| format!("trace {}", path.display()))?;
                    println!("{s}");
                }
                TraceCommand::Dump { trace: path, max } => {
                    let r = trace::open_trace(&path)
                        .with_context(|| format!("cannot read trace {}", path.display()))?;
                    let stdout = std::io::stdout();
                    trace::dump(r, &mut stdout.lock(), max)
                        .with_context(|| format!("trace {}", path.display()))?;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay {
            trace,
            model,
            output,
            stats,
            reference,
            truth,
        } => {
            let model = model.load()?;
            let job = TraceJob::open(&trace)?;
            let (frame, mut s) = replay::replay(&job, &model, reference)?;
            if let Some(t) = truth {
                let t = replay::load_truth(&t, frame.width, frame.height)?;
                s.quality = Some(replay::frame_quality(&frame, &t));
            }
            texsim::images::write_png(&output, &frame)?;
            if let Some(p) = stats {
                write_json(&p, &s)?;
            }
            replay::print_summary(&s);
            Ok(ExitCode::SUCCESS)
        }
        Command::Compare {
            trace,
            model,
            report,
            diff,
            truth,
        } => {
            let model = model.load()?;
            let job = TraceJob::open(&trace)?;
            let out = compare::compare(&job, &model)?;
            compare::print_report(&out.report);
            let (fixed_q, float_q) = match truth {
                Some(t) => {
                    let t = replay::load_truth(&t, out.fixed.width, out.fixed.height)?;
                    let (a, b) = (
                        replay::frame_quality(&out.fixed, &t),
                        replay::frame_quality(&out.float, &t),
                    );
                    println!("  fixed vs truth: {:.2} dB (band {:.2} dB); float vs truth: {:.2} dB (band {:.2} dB)", a.whole.psnr_db, a.horizon_band.psnr_db, b.whole.psnr_db, b.horizon_band.psnr_db);
                    (Some(a), Some(b))
                }
                None => (None, None),
            };
            if let Some(d) = diff {
                let (w, h, bytes) =
                    compare::diff_image(out.fixed.width, out.fixed.height, &out.diff);
                texsim::images::write_rgba8(&d, w, h, bytes)?;
            }
            let explained = out.report.all_explained();
            if let Some(p) = report {
                let file = compare::CompareFile {
                    trace: trace.display().to_string(),
                    report: out.report,
                    fixed_vs_truth: fixed_q,
                    float_vs_truth: float_q,
                };
                write_json(&p, &file)?;
            }
            if !explained {
                eprintln!("error: some differences between the fixed-point model and the float reference are unexplained");
                return Ok(ExitCode::from(1));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Truth {
            scene,
            output,
            png,
            check,
            max_samples,
        } => {
            let s = commands::load_scene(&scene)?;
            let opts = TruthOptions {
                max_samples_per_axis: max_samples,
                ..TruthOptions::default()
            };
            let t = commands::truth::truth(&s, &opts)?;
            commands::truth::write_truth(&t, &output, png.as_deref())?;
            println!(
                "truth {}: {} samples, up to {} per pixel",
                output.display(),
                t.samples_total,
                t.samples_max_per_pixel
            );
            if check {
                let (max, mean) = commands::truth::convergence(&s, &opts)?;
                println!(
                    "convergence (density 1 vs 2): max {max:.3} levels, mean {mean:.4} levels"
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Models => {
            for (name, _) in texsim_models::config::PRESETS {
                let m = texsim_models::config::preset(name).expect("preset");
                println!("{name:<12} {}", m.description);
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
