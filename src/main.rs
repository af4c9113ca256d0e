//! The `texsim` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use texsim::atomic::Outputs;
use texsim::commands::{self, compare, json_bytes, replay};
use texsim::images::IMAGE_EXTENSIONS;
use texsim::replay::{load_model, with_filter, TraceJob};
use texsim::trace::{self, FragmentOrder};
use texsim::truth::TruthOptions;
use texsim::{say, say_raw};
use texsim_models::config::FilterKind;
use texsim_models::stages::cube::EnvLayout;

#[derive(Parser)]
#[command(
    name = "texsim",
    version,
    about = "Cycle-level, bit-accurate simulator of a hardware texture unit"
)]
struct Cli {
    /// Worker threads for replay (timed too) and sweeps (default: all cores; `bench`: one).
    /// Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// Raise (or lower) a resource limit, e.g. `--limit texels=268435456` (keys and defaults:
    /// docs/hostile-input.md, "Resource limits").
    #[arg(long = "limit", global = true, value_name = "KEY=N")]
    limits: Vec<String>,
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
enum BoundsArg {
    Exact,
    Spec,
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

/// The environment layout `cost` prices the shaded chain with.
#[derive(Clone, Copy, ValueEnum)]
enum EnvironmentArg {
    /// A latitude-longitude map (CORDIC angles).
    LatLong,
    /// A cube map (face selection, a divider, seamless edges).
    Cube,
}

#[derive(Clone, Copy, ValueEnum)]
enum MissTraceArg {
    /// `0x<address> READ <cycle>` (DRAMsim3's trace files).
    Dramsim3,
    /// `LD 0x<address>` (Ramulator 2's LoadStoreTrace frontend).
    Ramulator2,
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
    /// Override any model key: `--set lod.lambda.frac_bits=6 --set timing.l1.size_bytes=32768`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

impl ModelArgs {
    fn load(&self) -> Result<texsim_models::config::ModelConfig> {
        let mut m = load_model(&self.model)?;
        if !self.set.is_empty() {
            m = m.with_overrides(&self.set)?;
        }
        match (self.filter, self.max_probes) {
            (None, None) => Ok(m),
            (f, n) => {
                let kind = f.map(FilterKind::from).unwrap_or(m.filter.kind);
                texsim::replay::check_probe_cap(kind, n)?;
                with_filter(m, kind, n)
            }
        }
    }
}

/// Where quality against the truth is measured (with `--truth`), beside texsim's own regions.
#[derive(clap::Args)]
struct RegionArgs {
    /// Also measure inside a mask: a PNG of the trace's size; white (a colour channel >= 128)
    /// is measured, black is not.
    #[arg(long, value_name = "FILE.png")]
    mask: Option<PathBuf>,
    /// Surface rows, inclusive (row 0 at the top), that replace the horizon band (15% of the
    /// surface rows nearest the horizon) and, for shaded scenes, the far half.
    #[arg(long, value_name = "FIRST-LAST")]
    band: Option<String>,
    /// The linear radiance taken as the PSNR peak of shaded scenes (default 1 = output level
    /// 255).
    #[arg(long, value_name = "RADIANCE")]
    peak: Option<f64>,
}

impl RegionArgs {
    fn load(&self, truth: bool, width: u32, height: u32) -> Result<texsim::quality::Regions> {
        use texsim::quality::{check_peak, parse_band, Mask, Regions};
        if !truth && (self.mask.is_some() || self.band.is_some() || self.peak.is_some()) {
            anyhow::bail!("--mask, --band and --peak say where to measure against the truth: give --truth too");
        }
        Ok(Regions {
            mask: self
                .mask
                .as_ref()
                .map(|p| Mask::load(p, width, height))
                .transpose()?,
            band: self
                .band
                .as_ref()
                .map(|b| parse_band(b, height))
                .transpose()?,
            peak: self.peak.map(check_peak).transpose()?.unwrap_or(1.0),
        })
    }
}

/// `texsim models` subcommands.
#[derive(Subcommand)]
enum ModelsCommand {
    /// Print a model (a preset name or a model file) with every key resolved: its bases and the
    /// defaults merged in, as a model file.
    Show { model: String },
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
        /// Functional mode: no cycle model (the same image, bit for bit).
        #[arg(long)]
        no_timing: bool,
        /// Ground truth from `texsim truth` (EXR) to measure quality against.
        #[arg(long)]
        truth: Option<PathBuf>,
        #[command(flatten)]
        regions: RegionArgs,
        /// Also write the unclamped linear radiance of a shaded scene as EXR: plain radiance,
        /// where 1.0 is what shows as output level 255.
        #[arg(long)]
        exr: Option<PathBuf>,
        /// Measure the image against another model's (run with this model's filter) or the
        /// float reference's: `wide`, `float`, any model.
        #[arg(long, value_name = "MODEL|float")]
        against: Option<String>,
        /// Write the last-level cache misses with their cycles, for a DRAM simulator (timing
        /// mode only).
        #[arg(long)]
        miss_trace: Option<PathBuf>,
        /// The miss trace's format.
        #[arg(long, value_enum, default_value = "dramsim3")]
        miss_trace_format: MissTraceArg,
        /// A directory to look for the trace's texture and environment files in when they are
        /// not where the trace says (relative to its directory); repeatable, tried in order.
        #[arg(long, value_name = "DIR")]
        texture_dir: Vec<PathBuf>,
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
        /// Ground truth from `texsim truth` (EXR) to measure both images against.
        #[arg(long)]
        truth: Option<PathBuf>,
        #[command(flatten)]
        regions: RegionArgs,
        /// A directory to look for the trace's texture and environment files in (as replay).
        #[arg(long, value_name = "DIR")]
        texture_dir: Vec<PathBuf>,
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
        /// Cap on samples per pixel along each screen axis (1..=4096).
        #[arg(long, default_value_t = 64)]
        max_samples: u32,
        /// Samples per level-0 texel along each axis; also divides the error target.
        #[arg(long, default_value_t = 1.0)]
        density: f64,
        /// Error target of a pixel's mean in 8-bit levels at density 1 (0 = no refinement).
        #[arg(long, default_value_t = TruthOptions::default().tolerance)]
        tolerance: f64,
    },
    /// List the model presets, or print one model resolved (`models show NAME|FILE`).
    Models {
        #[command(subcommand)]
        command: Option<ModelsCommand>,
    },
    /// Golden-image regression: replay the cases of tests/golden/cases.toml against their references.
    Golden {
        #[command(subcommand)]
        command: GoldenCommand,
    },
    /// Mutate a valid trace N times and feed each mutant to the reader and the replay; exits 1 on a panic.
    FuzzTrace {
        trace: PathBuf,
        #[arg(long, default_value_t = 1000)]
        count: u64,
        /// RNG seed (printed; default: from the clock).
        #[arg(long)]
        seed: Option<u64>,
        /// Model for replaying the mutants the reader accepts.
        #[arg(short, long, default_value = "d3d11")]
        model: String,
    },
    /// Run a grid of models over traces in parallel (resumable, shardable); `sweep merge` joins shards.
    Sweep(commands::sweep::SweepCli),
    /// The cheapest model within a tolerance of a reference on every trace.
    Narrow {
        #[arg(required = true)]
        traces: Vec<PathBuf>,
        #[command(flatten)]
        model: ModelArgs,
        /// `wide` (default), `float`, `truth` or any model.
        #[arg(long, default_value = "wide")]
        against: String,
        /// Largest PSNR drop against the truth, in dB, that the narrowing may cause.
        #[arg(long)]
        tolerance: f64,
        /// Keys to narrow, comma-separated (default: every width key that has a cost).
        #[arg(long, value_delimiter = ',')]
        keys: Vec<String>,
        #[arg(short, long)]
        output: PathBuf,
        /// Discard the journal of an earlier search.
        #[arg(long)]
        fresh: bool,
        /// Also write the search's summary as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Do not draw the per-key plot (`OUT-keys.png` / `.svg` beside `-o`).
        #[arg(long)]
        no_plots: bool,
    },
    /// The hardware cost of a model: gate equivalents and storage bits per stage and unit.
    Cost {
        /// A preset name or a model file.
        model: String,
        #[arg(long, value_enum)]
        filter: Option<FilterArg>,
        #[arg(long)]
        max_probes: Option<u32>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// The environment map's layout the effect stages are priced with.
        #[arg(long, value_enum, default_value = "lat-long")]
        environment: EnvironmentArg,
        /// Print the whole report as JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Per-stage test vectors for an RTL testbench: each chosen stage's fixed input and expected
    /// output words, hexadecimal at the model's widths (`$readmemh`), and their fields in JSON.
    Vectors {
        trace: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        /// Stages (comma-separated): setup, geom, interp, lod, aniso, sampler, probe, frame,
        /// bump, surface, env, env-fetch, highlight, radiance, output, display.
        #[arg(long = "stage", value_delimiter = ',', required = true)]
        stages: Vec<String>,
        /// The directory the files go to.
        #[arg(short, long)]
        output: PathBuf,
        /// Only the quads with a covered pixel in X0,Y0,X1,Y1 (inclusive).
        #[arg(long)]
        pixels: Option<String>,
        /// At most N items per stage.
        #[arg(long)]
        max: Option<u64>,
        /// A directory to look for the trace's texture and environment files in (as replay).
        #[arg(long, value_name = "DIR")]
        texture_dir: Vec<PathBuf>,
    },
    /// Check an image made by another implementation of the model (RTL simulation, FPGA,
    /// another simulator) against the model; exits 1 on a difference.
    Verify {
        image: PathBuf,
        #[arg(long)]
        trace: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        /// A directory of per-stage dumps in the vectors' format (STAGE.in.hex, STAGE.out.hex):
        /// names the first stage whose output differs from the model's on the same input.
        #[arg(long)]
        per_stage: Option<PathBuf>,
        /// The --pixels the dumps were made with (default: as their vectors.json says, if any).
        #[arg(long)]
        pixels: Option<String>,
        /// The --max the dumps were made with (default: as their vectors.json says, if any).
        #[arg(long)]
        max: Option<u64>,
        /// `exact` (bit for bit, the default) or `spec` (the precision the APIs allow).
        #[arg(long, value_enum, default_value = "exact")]
        bounds: BoundsArg,
        /// A directory to look for the trace's texture and environment files in (as replay).
        #[arg(long, value_name = "DIR")]
        texture_dir: Vec<PathBuf>,
    },
    /// Measure replay speed (fragments per second) per mode on the built-in traces (one thread
    /// unless `--threads N` is given).
    Bench {
        /// Trace to bench (repeatable; default: the built-in traces).
        #[arg(long = "trace")]
        traces: Vec<PathBuf>,
        /// Minimum seconds per (trace, mode); the best run is kept.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Base model file or preset (its filter is replaced per mode).
        #[arg(short, long, default_value = "d3d11")]
        model: String,
        /// Skip the 1920x1080 checker-plane recorded in a temporary directory.
        #[arg(long)]
        no_hd: bool,
        /// Also time the functional and timed modes with 1 and with N worker threads, output compared byte
        /// for byte (0 skips it).
        #[arg(long, default_value_t = 2)]
        scaling_threads: usize,
    },
}

#[derive(Subcommand)]
enum GoldenCommand {
    /// Compare every case with its reference; exits 1 on any difference or missing reference.
    Check {
        #[command(flatten)]
        args: GoldenArgs,
        /// Where a failing case writes its actual image, difference image and stats.
        #[arg(long, default_value = "target/golden-diff")]
        out: PathBuf,
    },
    /// Rewrite the references after a deliberate change, and say what changed.
    Bless {
        #[command(flatten)]
        args: GoldenArgs,
    },
}

#[derive(clap::Args)]
struct GoldenArgs {
    /// The golden directory (cases.toml and the references).
    #[arg(long, default_value = "tests/golden")]
    dir: PathBuf,
    /// Only this case (repeatable).
    #[arg(long = "case")]
    cases: Vec<String>,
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
            let mut outs = Outputs::new();
            let id = outs.add("-o", &output, &[])?;
            let s = commands::load_scene(&scene)?;
            let order = order.map(|o| match o {
                Order::Scanline => FragmentOrder::Scanline,
                Order::Tiled => FragmentOrder::Tiled,
                Order::Morton => FragmentOrder::Morton,
            });
            let (p, q) = commands::record::record_into(&s, &mut outs, id, &output, order)
                .with_context(|| format!("scene {scene}"))?;
            outs.commit()?;
            say!("recorded {}: {p} primitives, {q} quads", output.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Trace { command } => {
            match command {
                TraceCommand::Info { trace: path } => {
                    let r = trace::open_trace(&path)
                        .with_context(|| format!("cannot read trace {}", path.display()))?;
                    texsim::replay::check_header_budget(r.header())
                        .with_context(|| format!("trace {}", path.display()))?;
                    let s =
                        trace::summarize(r).with_context(|| format!("trace {}", path.display()))?;
                    say!("{s}");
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
            no_timing,
            truth,
            regions,
            exr,
            against,
            miss_trace,
            miss_trace_format,
            texture_dir,
        } => {
            let mut outs = Outputs::new();
            let image = outs.add("-o", &output, IMAGE_EXTENSIONS)?;
            let exr_out = exr.map(|p| outs.add("--exr", &p, &[])).transpose()?;
            if miss_trace.is_some() && (reference || no_timing) {
                anyhow::bail!(
                    "--miss-trace needs the cycle model (not --reference or --no-timing)"
                );
            }
            let miss_out = miss_trace
                .map(|p| outs.add("--miss-trace", &p, &[]))
                .transpose()?;
            let stats_out = stats.map(|p| outs.add("--stats", &p, &[])).transpose()?;
            let model = model.load()?;
            let job = TraceJob::open_with(&trace, &texture_dir)?;
            if exr_out.is_some() && !job.scene.has_effects() {
                anyhow::bail!("--exr needs a scene with shaded materials (this one has none)");
            }
            let mode = match (reference, no_timing) {
                (true, _) => replay::Mode::Reference,
                (false, true) => replay::Mode::Fixed,
                (false, false) => replay::Mode::Timed,
            };
            let regions = regions.load(truth.is_some(), job.header.width, job.header.height)?;
            let truth = truth
                .map(|t| replay::load_truth(&t, job.header.width, job.header.height))
                .transpose()?;
            let against = against
                .map(|a| replay::Against::load(&a, &model))
                .transpose()?;
            let (frame, mut s) = replay::replay_mode_with(&job, &model, mode, miss_out.is_some())?;
            if let Some(t) = &truth {
                replay::measure_quality(&mut s, &frame, t, &regions);
            }
            if let Some(a) = &against {
                let reference = a.render(&job, &model)?;
                s.against = Some(replay::diff_against(&a.label(), &frame, &s, &reference));
            }
            let png =
                texsim::images::encode_rgba8(&output, frame.width, frame.height, frame.bytes())?;
            outs.write_bytes(image, &png)?;
            if let Some(id) = exr_out {
                let hdr = s.hdr.as_ref().context("the replay kept no radiance")?;
                let data = hdr
                    .iter()
                    .flat_map(|p| p.map(|x| (x / 255.0) as f32))
                    .collect();
                outs.write_bytes(
                    id,
                    &texsim::images::encode_exr(frame.width, frame.height, data)?,
                )?;
            }
            if let Some(id) = stats_out {
                outs.write_bytes(id, &json_bytes(&s)?)?;
            }
            if let Some(id) = miss_out {
                let format = match miss_trace_format {
                    MissTraceArg::Dramsim3 => replay::MissTraceFormat::Dramsim3,
                    MissTraceArg::Ramulator2 => replay::MissTraceFormat::Ramulator2,
                };
                outs.write_bytes(id, replay::miss_trace(&s.misses, format).as_bytes())?;
            }
            outs.commit()?;
            replay::print_summary(&s)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Compare {
            trace,
            model,
            report,
            diff,
            truth,
            regions,
            texture_dir,
        } => {
            let mut outs = Outputs::new();
            let report_out = report.map(|p| outs.add("--report", &p, &[])).transpose()?;
            let diff_out = diff
                .as_ref()
                .map(|p| outs.add("--diff", p, IMAGE_EXTENSIONS))
                .transpose()?;
            let model = model.load()?;
            let job = TraceJob::open_with(&trace, &texture_dir)?;
            let regions = regions.load(truth.is_some(), job.header.width, job.header.height)?;
            let truth = truth
                .map(|t| replay::load_truth(&t, job.header.width, job.header.height))
                .transpose()?;
            let out = compare::compare(&job, &model)?;
            let (fixed_q, float_q) = match &truth {
                Some(t) => (
                    Some(replay::frame_quality_in(&out.fixed, t, &regions)),
                    Some(replay::frame_quality_in(&out.float, t, &regions)),
                ),
                None => (None, None),
            };
            if let (Some(id), Some(path)) = (diff_out, &diff) {
                let (w, h, bytes) =
                    compare::diff_image(out.fixed.width, out.fixed.height, &out.diff);
                outs.write_bytes(id, &texsim::images::encode_rgba8(path, w, h, bytes)?)?;
            }
            let explained = out.report.all_explained();
            let file = compare::CompareFile {
                trace: trace.display().to_string(),
                cost: texsim::replay::chain_cost(&model, &job),
                report: out.report,
                fixed_vs_truth: fixed_q,
                float_vs_truth: float_q,
            };
            if let Some(id) = report_out {
                outs.write_bytes(id, &json_bytes(&file)?)?;
            }
            outs.commit()?;
            compare::print_report(&file.report)?;
            if let (Some(a), Some(b)) = (&file.fixed_vs_truth, &file.float_vs_truth) {
                say!("  fixed vs truth: {:.2} dB (band {:.2} dB); float vs truth: {:.2} dB (band {:.2} dB)", a.whole.psnr_db, a.horizon_band.psnr_db, b.whole.psnr_db, b.horizon_band.psnr_db);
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
            density,
            tolerance,
        } => {
            let opts = TruthOptions {
                max_samples_per_axis: max_samples,
                density,
                tolerance,
                ..TruthOptions::default()
            };
            opts.validate()?;
            let mut outs = Outputs::new();
            let exr_out = outs.add("-o", &output, &[])?;
            let png_out = png
                .as_ref()
                .map(|p| outs.add("--png", p, IMAGE_EXTENSIONS))
                .transpose()?;
            let s = commands::load_scene(&scene)?;
            let t = commands::truth::truth(&s, &opts).with_context(|| format!("scene {scene}"))?;
            outs.write_bytes(exr_out, &commands::truth::truth_exr(&t)?)?;
            if let (Some(id), Some(path)) = (png_out, &png) {
                outs.write_bytes(id, &commands::truth::truth_png(&t, path)?)?;
            }
            outs.commit()?;
            say!(
                "truth {}: {} samples, up to {} per pixel",
                output.display(),
                t.samples_total,
                t.samples_max_per_pixel
            );
            if check {
                let (max, mean) = commands::truth::convergence(&s, &opts)?;
                say!(
                    "convergence (density {} vs {}): max {max:.3} levels, mean {mean:.4} levels",
                    opts.density,
                    opts.doubled().density
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Golden { command } => {
            use commands::golden;
            let (outcome, is_check) = match command {
                GoldenCommand::Check { args, out } => {
                    let mut o = golden::GoldenOptions::new(args.dir);
                    o.out_dir = out;
                    o.cases = args.cases;
                    (golden::check(&o)?, true)
                }
                GoldenCommand::Bless { args } => {
                    let mut o = golden::GoldenOptions::new(args.dir);
                    o.cases = args.cases;
                    (golden::bless(&o)?, false)
                }
            };
            say_raw!("{}", outcome.render());
            Ok(if is_check && !outcome.passed() {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            })
        }
        Command::FuzzTrace {
            trace,
            count,
            seed,
            model,
        } => {
            let opts = commands::fuzz::FuzzOptions {
                count,
                seed: seed.unwrap_or_else(commands::fuzz::clock_seed),
                model: load_model(&model)?,
            };
            let report = commands::fuzz::fuzz_trace(&trace, &opts)?;
            say_raw!("{}", report.render());
            Ok(if report.panics.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Models { command: None } => {
            for (name, _) in texsim_models::config::PRESETS {
                let m = texsim_models::config::preset(name).expect("preset");
                say!("{name:<12} {}", m.description);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Models {
            command: Some(ModelsCommand::Show { model }),
        } => {
            // Every key, with the bases and defaults it was built on merged in.
            say!("{}", texsim::replay::load_model(&model)?.to_toml());
            Ok(ExitCode::SUCCESS)
        }
        Command::Sweep(args) => commands::sweep::main(args),
        Command::Narrow {
            traces,
            model,
            against,
            tolerance,
            keys,
            output,
            fresh,
            json,
            no_plots,
        } => {
            let mut outs = Outputs::new();
            let toml_out = outs.add("-o", &output, &[])?;
            let json_out = json.map(|p| outs.add("--json", &p, &[])).transpose()?;
            let opts = commands::narrow::NarrowOptions {
                traces,
                base: model.load()?,
                against,
                tolerance_db: tolerance,
                keys,
                output: output.clone(),
                fresh,
            };
            let (summary, text) = commands::narrow::narrow(&opts)?;
            outs.write_bytes(toml_out, text.as_bytes())?;
            if let Some(id) = json_out {
                outs.write_bytes(id, &json_bytes(&summary)?)?;
            }
            outs.commit()?;
            say_raw!("{}", commands::narrow::render(&summary));
            if !no_plots {
                match commands::narrow_plot::write_plot(&summary, &output) {
                    Ok(files) => {
                        for f in files {
                            say!("plot: {}", f.display());
                        }
                    }
                    Err(e) => say!("plot not written: {e:#}"),
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Cost {
            model,
            filter,
            max_probes,
            set,
            environment,
            json,
        } => {
            let model = ModelArgs {
                model,
                filter,
                max_probes,
                set,
            }
            .load()?;
            let layout = match environment {
                EnvironmentArg::LatLong => EnvLayout::LatLong,
                EnvironmentArg::Cube => EnvLayout::Cube,
            };
            let out = commands::cost::cost(&model, layout);
            if json {
                let bytes = commands::json_bytes(&out)?;
                say_raw!("{}", String::from_utf8_lossy(&bytes));
            } else {
                say_raw!("{}", commands::cost::render(&out));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Vectors {
            trace,
            model,
            stages,
            output,
            pixels,
            max,
            texture_dir,
        } => {
            let opts = commands::vectors::VectorsOptions {
                trace,
                model: model.load()?,
                stages,
                out: output.clone(),
                pixels: pixels
                    .as_deref()
                    .map(commands::vectors::parse_window)
                    .transpose()?,
                max,
                texture_dirs: texture_dir,
            };
            let desc = commands::vectors::vectors(&opts)?;
            for s in &desc.stages {
                say!(
                    "{:<10} {:>8} items per {:<9} input {:>4} bits, output {:>4} bits",
                    s.stage,
                    s.items,
                    s.per,
                    s.input.width,
                    s.output.width
                );
            }
            say!("wrote {}", output.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Verify {
            image,
            trace,
            model,
            per_stage,
            pixels,
            max,
            bounds,
            texture_dir,
        } => {
            use commands::verify;
            let opts = verify::VerifyOptions {
                image,
                trace,
                model: model.load()?,
                per_stage,
                pixels: pixels
                    .as_deref()
                    .map(commands::vectors::parse_window)
                    .transpose()?,
                max,
                bounds: match bounds {
                    BoundsArg::Exact => verify::Bounds::Exact,
                    BoundsArg::Spec => verify::Bounds::Spec,
                },
                texture_dirs: texture_dir,
            };
            let v = verify::verify(&opts)?;
            say_raw!("{}", verify::render(&v, opts.bounds));
            Ok(if v.passed() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Bench {
            traces,
            seconds,
            model,
            no_hd,
            scaling_threads,
        } => {
            let opts = commands::bench::BenchOptions {
                traces,
                seconds,
                model,
                hd: !no_hd,
                threads: cli.threads.unwrap_or(1),
                scaling_threads,
            };
            let report = commands::bench::bench(&opts)?;
            say_raw!("{}", commands::bench::render(&report));
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The error and its causes on one line, each cause once: errors that already print their
/// source in their own message are not repeated by the chain.
fn error_chain(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !msg.contains(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match start(&cli).and_then(|()| run(cli)) {
        Ok(code) => code,
        // A closed stdout (`texsim … | head -1`) ends the program quietly.
        Err(e) if texsim::console::is_broken_pipe(&e) => {
            ExitCode::from(texsim::console::BROKEN_PIPE_STATUS)
        }
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::from(2)
        }
    }
}

/// Before any command: the resource budget, the worker threads, the signal cleanup.
fn start(cli: &Cli) -> Result<()> {
    texsim::limits::Budget::with_overrides(&cli.limits)?.install()?;
    if let Some(n) = cli.threads {
        texsim::limits::check(
            format_args!("--threads {n}: the number of worker threads"),
            n as u64,
            texsim::limits::budget().threads,
            "threads",
        )?;
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .with_context(|| format!("cannot start {n} threads"))?;
    }
    texsim::cleanup::install_signal_cleanup().context("cannot install the signal handlers")?;
    Ok(())
}
