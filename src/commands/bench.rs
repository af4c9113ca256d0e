//! `texsim bench [--trace T]... [--seconds S] [--model M] [--no-hd]`: how fast the simulator
//! replays traces, in fragments per second, per mode.
//!
//! Every (trace, mode) cell is replayed again and again until `S` seconds have passed (at least
//! once) and the best run is kept. A run is what `texsim replay` times: the pipeline is created,
//! the trace is streamed from its file (read and verified chunk by chunk) through it, and the
//! frame and counters are taken out; building the stage units (tables) and recreating the
//! textures happen once per cell, outside the timing. Everything runs in a rayon pool of
//! `threads` workers (default 1: the targets are per core; `texsim --threads N bench`
//! measures N).
//!
//! Besides the committed traces, a 1920×1080 recording of `checker-plane` is made in a
//! temporary directory (unless `--no-hd`), a workload large enough for stable numbers.
//!
//! Thread scaling is measured in the same run: the functional and timed modes replayed again in
//! a pool of one thread and in one of `scaling_threads`, with the outputs (frame, radiance, counters)
//! compared.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use texsim_models::config::{FilterKind, ModelConfig};
use texsim_pipeline::{
    fixed_replay, float_replay, timed_replay, PrimitiveIn, QuadIn, ReplayResult, SceneData,
    SceneError, ShadingIn, Sink, Stages,
};

use crate::replay::{load_model, with_filter, TraceJob};

/// What `texsim bench` is asked to do.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Traces to bench; empty means the built-in ones ([`builtin_traces`]).
    pub traces: Vec<PathBuf>,
    /// Minimum wall time spent on each (trace, mode) cell.
    pub seconds: f64,
    /// The base model (its filter is replaced per mode).
    pub model: String,
    /// Also record and bench the 1920×1080 checker-plane.
    pub hd: bool,
    /// Worker threads of the pool the replays run in (functional replay splits quad runs over
    /// it; the cycle model and the float reference are sequential).
    pub threads: usize,
    /// Also time the functional and timed modes in a pool of 1 and of this many threads (0: skip).
    pub scaling_threads: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            traces: Vec::new(),
            seconds: 2.0,
            model: "d3d11".to_string(),
            hd: true,
            threads: 1,
            scaling_threads: 2,
        }
    }
}

/// The simulator modes that are benched, in table order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Functional fixed-point model, isotropic trilinear, widths from the model file.
    FixedTrilinear,
    /// The float (f64) reference, trilinear.
    FloatTrilinear,
    /// Functional fixed-point model, footprint assembly with up to 16 probes.
    FixedFootprint16,
    /// The float reference, footprint assembly with up to 16 probes.
    FloatFootprint16,
    /// Footprint-16 through the cycle model with the model file's caches and memory
    /// (`timed_replay`, `[timing]` of the model): the "cycle + cache" mode.
    TimedFootprint16,
    /// Footprint-16 with every effect the trace uses (bump, anisotropic roughness,
    /// environment) through the cycle model with an L1 and a 256 KiB L2: the issue's
    /// "full effects" mode. Only on traces with shaded materials.
    TimedFullEffects,
    /// The same geometry with the effects stripped (every material a plain texture),
    /// functional footprint-16: the "diffuse-only" side of the effects' cost. Only on traces
    /// with shaded materials (elsewhere it is `FixedFootprint16`).
    FixedDiffuseOnly,
    /// The same trace with the bump maps removed (lighting and environment kept), functional
    /// footprint-16: what a material's chain without the frame, bump and roughness stages
    /// costs. Only on traces with shaded materials.
    FixedUnbumped,
    /// The same trace lit but without bump maps and without the environment (ambient and the
    /// light only): a diffuse-lit scene's chain. Functional footprint-16, shaded traces only.
    FixedDiffuseLit,
}

/// Which pipeline a mode replays through.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PipelineKind {
    Functional,
    Reference,
    Timed,
}

impl Mode {
    pub const ALL: &'static [Mode] = &[
        Mode::FixedTrilinear,
        Mode::FloatTrilinear,
        Mode::FixedFootprint16,
        Mode::FloatFootprint16,
        Mode::TimedFootprint16,
        Mode::TimedFullEffects,
        Mode::FixedUnbumped,
        Mode::FixedDiffuseLit,
        Mode::FixedDiffuseOnly,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Mode::FixedTrilinear => "fixed trilinear",
            Mode::FloatTrilinear => "float trilinear",
            Mode::FixedFootprint16 => "fixed footprint-16",
            Mode::FloatFootprint16 => "float footprint-16",
            Mode::TimedFootprint16 => "fixed footprint-16 + cycle/cache",
            Mode::TimedFullEffects => "full effects + cycle/L1+L2",
            Mode::FixedDiffuseOnly => "fixed footprint-16, effects stripped",
            Mode::FixedUnbumped => "fixed footprint-16, bump maps removed",
            Mode::FixedDiffuseLit => "fixed footprint-16, diffuse-lit (no bump, no environment)",
        }
    }

    fn pipeline(self) -> PipelineKind {
        match self {
            Mode::FixedTrilinear
            | Mode::FixedFootprint16
            | Mode::FixedDiffuseOnly
            | Mode::FixedUnbumped
            | Mode::FixedDiffuseLit => PipelineKind::Functional,
            Mode::FloatTrilinear | Mode::FloatFootprint16 => PipelineKind::Reference,
            Mode::TimedFootprint16 | Mode::TimedFullEffects => PipelineKind::Timed,
        }
    }

    /// The base model with this mode's filter.
    pub fn model(self, base: &ModelConfig) -> Result<ModelConfig> {
        match self {
            Mode::FixedTrilinear | Mode::FloatTrilinear => {
                with_filter(base.clone(), FilterKind::Trilinear, None)
            }
            Mode::FixedFootprint16
            | Mode::FloatFootprint16
            | Mode::TimedFootprint16
            | Mode::FixedDiffuseOnly
            | Mode::FixedUnbumped
            | Mode::FixedDiffuseLit => with_filter(base.clone(), FilterKind::Footprint, Some(16)),
            Mode::TimedFullEffects => Ok(with_filter(
                base.clone(),
                FilterKind::Footprint,
                Some(16),
            )?
            .with_overrides(&[
                "effects.roughness_mode=\"aniso\"".into(),
                "timing.l2={ size_bytes = 262144, ways = 8, latency_cycles = 20 }".into(),
            ])?),
        }
    }

    /// Whether the mode says something on this trace.
    fn applies(self, shaded: bool) -> bool {
        !matches!(
            self,
            Mode::TimedFullEffects
                | Mode::FixedDiffuseOnly
                | Mode::FixedUnbumped
                | Mode::FixedDiffuseLit
        ) || shaded
    }
}

/// One measured cell of the table.
#[derive(Clone, Debug)]
pub struct BenchRow {
    pub trace: String,
    pub mode: Mode,
    pub fragments: u64,
    /// The best run's wall time.
    pub best: Duration,
    pub runs: u32,
    /// This mode's best time divided by fixed trilinear's on the same trace.
    pub time_vs_fixed_trilinear: Option<f64>,
}

impl BenchRow {
    pub fn mfrag_per_s(&self) -> f64 {
        self.fragments as f64 / self.best.as_secs_f64() / 1e6
    }
}

/// Per trace: the cost of streaming the trace alone (into a sink that does nothing), best of
/// a tenth of the per-cell time.
#[derive(Clone, Debug)]
pub struct StreamRow {
    pub trace: String,
    pub quads: u64,
    pub best: Duration,
}

/// One mode replayed with 1 and with N threads: the best wall time of each, and the process
/// CPU time of that best run.
#[derive(Clone, Debug)]
pub struct ScalingRow {
    pub trace: String,
    pub mode: Mode,
    pub threads: usize,
    pub one: Duration,
    pub many: Duration,
    pub one_cpu: Duration,
    pub many_cpu: Duration,
    /// Frame bytes, the radiance of shaded scenes and every counter equal between the two.
    pub identical: bool,
}

impl ScalingRow {
    pub fn speedup(&self) -> f64 {
        self.one.as_secs_f64() / self.many.as_secs_f64()
    }
}

/// The whole measurement.
#[derive(Clone, Debug)]
pub struct BenchReport {
    pub rows: Vec<BenchRow>,
    pub streams: Vec<StreamRow>,
    pub scaling: Vec<ScalingRow>,
    pub model: String,
    pub seconds: f64,
    pub threads: usize,
}

/// The committed traces of the built-in scenes.
pub fn builtin_traces() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces");
    // earth: the one built-in scene with a light, a highlight and a main-direction frame.
    [
        "checker-plane.trace",
        "puzzle.trace",
        "moon-lake.trace",
        "earth.trace",
    ]
    .iter()
    .map(|n| dir.join(n))
    .collect()
}

/// Record checker-plane at 1920×1080 into `dir`; returns the trace's path.
pub fn record_hd(dir: &Path) -> Result<PathBuf> {
    let scene = super::load_scene("checker-plane")?.with_resolution(1920, 1080)?;
    let path = dir.join("checker-plane-1080p.trace");
    super::record::record_scene(&scene, &path, None).context("recording checker-plane 1080p")?;
    Ok(path)
}

/// One timed replay; returns the fragment count.
fn run_once(
    job: &TraceJob,
    stages: &Stages,
    model: &ModelConfig,
    kind: PipelineKind,
) -> Result<(u64, Duration)> {
    let (result, elapsed) = run_result(job, stages, model, kind)?;
    let fragments = result.counters.sampler.fragments;
    black_box(result);
    Ok((fragments, elapsed))
}

/// One timed replay and its result.
fn run_result(
    job: &TraceJob,
    stages: &Stages,
    model: &ModelConfig,
    kind: PipelineKind,
) -> Result<(ReplayResult, Duration)> {
    let start = Instant::now();
    let mut pipeline = match kind {
        PipelineKind::Functional => fixed_replay(stages, &job.scene)?,
        PipelineKind::Reference => float_replay(stages, &job.scene)?,
        PipelineKind::Timed => timed_replay(stages, &job.scene, &model.timing)?,
    };
    job.run(pipeline.as_mut())?;
    let result = pipeline.finish();
    Ok((result, start.elapsed()))
}

/// Fewest replays per pool in the thread-scaling measurement (unless `seconds` is 0).
const SCALING_MIN_RUNS: u32 = 8;

/// How many turns the cells of one trace take at the budget (one for a smoke run of 0 s).
const ROUNDS: u32 = 3;

fn rounds_for(seconds: f64) -> u32 {
    if seconds > 0.0 {
        ROUNDS
    } else {
        1
    }
}

/// The functional and timed modes of one trace with 1 and with `threads` workers, best of
/// each.
fn bench_scaling(
    path: &Path,
    base: &ModelConfig,
    seconds: f64,
    threads: usize,
    rows: &mut Vec<ScalingRow>,
) -> Result<()> {
    let job = TraceJob::open(path)?;
    let (w, h) = (job.header.width, job.header.height);
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .context("starting a thread pool")
    };
    let (one_pool, many_pool) = (pool(1)?, pool(threads)?);
    let shaded = job.scene.has_effects();
    for mode in [
        Mode::FixedTrilinear,
        Mode::FixedFootprint16,
        Mode::TimedFootprint16,
        Mode::TimedFullEffects,
    ] {
        if !mode.applies(shaded) {
            continue;
        }
        let model = mode.model(base)?;
        let stages = Stages::new(&model, w, h)?;
        let kind = mode.pipeline();
        // The run's wall time and the process's CPU time over it.
        let run = |pool: &rayon::ThreadPool| {
            let cpu = cpu_time::ProcessTime::now();
            let (result, wall) = pool.install(|| run_result(&job, &stages, &model, kind))?;
            Ok::<_, anyhow::Error>((result, (wall, cpu.elapsed())))
        };
        let (first_one, mut one) = run(&one_pool)?;
        let (first_many, mut many) = run(&many_pool)?;
        let identical = first_one.frame.bytes() == first_many.frame.bytes()
            && first_one.color == first_many.color
            && first_one.counters == first_many.counters;
        // Blocks per pool: idle rayon workers spin for a while after a run, and on a two-core
        // machine a spinning worker of the other pool would slow the next run. The pools take
        // turns in ROUNDS blocks each (a burst of other load then hits both), with at least
        // SCALING_MIN_RUNS runs per pool in all: a best of two or three runs of a large trace
        // is at the mercy of the machine's other load.
        let rounds = rounds_for(seconds);
        let min_runs = SCALING_MIN_RUNS.div_ceil(rounds);
        for _ in 0..rounds {
            for (pool, best) in [(&one_pool, &mut one), (&many_pool, &mut many)] {
                let start = Instant::now();
                let mut runs = 0;
                while start.elapsed().as_secs_f64() < seconds / rounds as f64
                    || (seconds > 0.0 && runs < min_runs)
                {
                    let t = run(pool)?.1;
                    if t.0 < best.0 {
                        *best = t;
                    }
                    runs += 1;
                }
            }
        }
        rows.push(ScalingRow {
            trace: trace_name(path),
            mode,
            threads,
            one: one.0,
            many: many.0,
            one_cpu: one.1,
            many_cpu: many.1,
            identical,
        });
    }
    Ok(())
}

/// Repeat `f` until `seconds` have passed (at least once); the best time and the run count.
fn best_of<T>(
    seconds: f64,
    mut f: impl FnMut() -> Result<(T, Duration)>,
) -> Result<(T, Duration, u32)> {
    let budget = Duration::from_secs_f64(seconds.max(0.0));
    let start = Instant::now();
    let (mut out, mut best) = f()?;
    let mut runs = 1;
    while start.elapsed() < budget {
        let (o, t) = f()?;
        if t < best {
            best = t;
        }
        out = o;
        runs += 1;
    }
    Ok((out, best, runs))
}

/// A sink that only counts, to time the trace streaming by itself.
#[derive(Default)]
struct NullSink {
    quads: u64,
}

impl Sink for NullSink {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        black_box(p);
        Ok(())
    }
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        black_box(q);
        self.quads += 1;
        Ok(())
    }
}

fn trace_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// Bench one trace in every mode.
fn bench_trace(
    path: &Path,
    base: &ModelConfig,
    seconds: f64,
    rows: &mut Vec<BenchRow>,
    streams: &mut Vec<StreamRow>,
) -> Result<()> {
    let job = TraceJob::open(path)?;
    let shaded = job.scene.has_effects();
    // The same trace with every material a plain texture; with the bump maps removed
    // (lighting and environment kept); lit only (no bump map, environment or highlight).
    let variant = |change: &dyn Fn(&mut SceneData)| -> Result<TraceJob> {
        let mut j = TraceJob::open(path)?;
        change(&mut j.scene);
        Ok(j)
    };
    let shading = |s: &mut SceneData, f: &dyn Fn(&mut ShadingIn)| {
        s.materials
            .iter_mut()
            .filter_map(|m| m.shading.as_mut())
            .for_each(f)
    };
    let diffuse = variant(&|s| s.materials.iter_mut().for_each(|m| m.shading = None))?;
    let unbumped = variant(&|s| shading(s, &|sh| sh.bump = None))?;
    let lit = variant(&|s| {
        s.environment = None;
        shading(s, &|sh| {
            sh.bump = None;
            sh.lighting.specular = [0.0; 3];
        })
    })?;
    let name = trace_name(path);
    let (w, h) = (job.header.width, job.header.height);
    let first = rows.len();
    let mut cells = Vec::new();
    for &mode in Mode::ALL {
        if !mode.applies(shaded) {
            continue;
        }
        let job = match mode {
            Mode::FixedDiffuseOnly => &diffuse,
            Mode::FixedUnbumped => &unbumped,
            Mode::FixedDiffuseLit => &lit,
            _ => &job,
        };
        let model = mode.model(base)?;
        let stages = Stages::new(&model, w, h)
            .with_context(|| format!("building model `{}`", model.name))?;
        cells.push((mode, job, model, stages));
    }
    // The cells take turns, ROUNDS times a share of the budget each, so that a burst of other
    // load on the machine lowers several cells a little instead of one a lot.
    let rounds = rounds_for(seconds);
    for round in 0..rounds {
        for (i, (mode, job, model, stages)) in cells.iter().enumerate() {
            let (fragments, best, runs) = best_of(seconds / rounds as f64, || {
                run_once(job, stages, model, mode.pipeline())
            })
            .with_context(|| format!("{name}, {}", mode.label()))?;
            if round == 0 {
                rows.push(BenchRow {
                    trace: name.clone(),
                    mode: *mode,
                    fragments,
                    best,
                    runs,
                    time_vs_fixed_trilinear: None,
                });
            } else {
                let row = &mut rows[first + i];
                anyhow::ensure!(
                    row.fragments == fragments,
                    "{name}, {}: {} fragments in one round, {fragments} in another",
                    mode.label(),
                    row.fragments
                );
                row.best = row.best.min(best);
                row.runs += runs;
            }
        }
    }
    if let Some(base_t) = rows[first..]
        .iter()
        .find(|r| r.mode == Mode::FixedTrilinear)
        .map(|r| r.best.as_secs_f64())
    {
        for r in &mut rows[first..] {
            r.time_vs_fixed_trilinear = Some(r.best.as_secs_f64() / base_t);
        }
    }
    let (quads, best, _) = best_of(seconds / 10.0, || {
        let start = Instant::now();
        let mut sink = NullSink::default();
        job.run(&mut sink)?;
        Ok((sink.quads, start.elapsed()))
    })?;
    streams.push(StreamRow {
        trace: name,
        quads,
        best,
    });
    Ok(())
}

/// Run the whole measurement, printing progress to stderr.
pub fn bench(opts: &BenchOptions) -> Result<BenchReport> {
    let base = load_model(&opts.model)?;
    let mut traces = if opts.traces.is_empty() {
        builtin_traces()
    } else {
        opts.traces.clone()
    };
    let tmp = tempfile::tempdir().context("creating a temporary directory")?;
    if opts.hd {
        let start = Instant::now();
        let p = record_hd(tmp.path())?;
        eprintln!(
            "recorded {} in {:.2} s",
            trace_name(&p),
            start.elapsed().as_secs_f64()
        );
        traces.push(p);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()
        .context("starting the bench's thread pool")?;
    let mut rows = Vec::new();
    let mut streams = Vec::new();
    for t in &traces {
        eprintln!("benching {} ...", t.display());
        pool.install(|| bench_trace(t, &base, opts.seconds, &mut rows, &mut streams))?;
    }
    let mut scaling = Vec::new();
    if opts.scaling_threads > 1 {
        for t in &traces {
            eprintln!(
                "thread scaling (1 vs {}) on {} ...",
                opts.scaling_threads,
                t.display()
            );
            bench_scaling(t, &base, opts.seconds, opts.scaling_threads, &mut scaling)?;
        }
    }
    Ok(BenchReport {
        rows,
        streams,
        scaling,
        model: base.name.clone(),
        seconds: opts.seconds,
        threads: opts.threads.max(1),
    })
}

fn time_of(report: &BenchReport, trace: &str, mode: Mode) -> Option<f64> {
    report
        .rows
        .iter()
        .find(|r| r.trace == trace && r.mode == mode)
        .map(|r| r.best.as_secs_f64())
}

/// The table as Markdown, then the ratios per trace.
pub fn render(report: &BenchReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "model `{}`, best of ≥ {} s per cell in {} turns, {} thread{}\n\n",
        report.model,
        report.seconds,
        rounds_for(report.seconds),
        report.threads,
        if report.threads == 1 { "" } else { "s" }
    ));
    s.push_str("| trace | mode | fragments | Mfrag/s | time ÷ fixed trilinear | runs |\n");
    s.push_str("|---|---|---:|---:|---:|---:|\n");
    for r in &report.rows {
        let ratio = r
            .time_vs_fixed_trilinear
            .map_or("-".to_string(), |x| format!("{x:.2}"));
        s.push_str(&format!(
            "| {} | {} | {} | {:.2} | {} | {} |\n",
            r.trace,
            r.mode.label(),
            r.fragments,
            r.mfrag_per_s(),
            ratio,
            r.runs
        ));
    }
    s.push('\n');
    let mut seen = Vec::new();
    for r in &report.rows {
        if seen.contains(&r.trace) {
            continue;
        }
        seen.push(r.trace.clone());
        let t = |m| time_of(report, &r.trace, m);
        let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => format!("{:.2}", a / b),
            _ => "-".to_string(),
        };
        s.push_str(&format!(
            "{}: fixed/float time: trilinear {}, footprint-16 {} (target ≤ 2); footprint-16/trilinear time: fixed {}, float {}; cycle/cache ÷ functional (footprint-16) {}\n",
            r.trace,
            ratio(t(Mode::FixedTrilinear), t(Mode::FloatTrilinear)),
            ratio(t(Mode::FixedFootprint16), t(Mode::FloatFootprint16)),
            ratio(t(Mode::FixedFootprint16), t(Mode::FixedTrilinear)),
            ratio(t(Mode::FloatFootprint16), t(Mode::FloatTrilinear)),
            ratio(t(Mode::TimedFootprint16), t(Mode::FixedFootprint16)),
        ));
    }
    for st in &report.streams {
        let frags = report
            .rows
            .iter()
            .find(|r| r.trace == st.trace)
            .map_or(0, |r| r.fragments);
        let share = time_of(report, &st.trace, Mode::FixedTrilinear).map_or(String::new(), |t| {
            format!(
                ", {:.1}% of fixed trilinear's time",
                100.0 * st.best.as_secs_f64() / t
            )
        });
        s.push_str(&format!(
            "{}: streaming the trace alone (null sink): {:.3} ms for {} quads, {:.1} Mfrag/s{}\n",
            st.trace,
            st.best.as_secs_f64() * 1e3,
            st.quads,
            frags as f64 / st.best.as_secs_f64() / 1e6,
            share
        ));
    }
    if !report.scaling.is_empty() {
        s.push_str("\n| trace | mode | threads | 1 thread, Mfrag/s | N threads, Mfrag/s | speed-up | CPU s, 1 thread | CPU s, N threads | identical output |\n");
        s.push_str("|---|---|---:|---:|---:|---:|---:|---:|---|\n");
        for r in &report.scaling {
            let frags = report
                .rows
                .iter()
                .find(|x| x.trace == r.trace && x.mode == r.mode)
                .map_or(0, |x| x.fragments) as f64;
            s.push_str(&format!(
                "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.3} | {:.3} | {} |\n",
                r.trace,
                r.mode.label(),
                r.threads,
                frags / r.one.as_secs_f64() / 1e6,
                frags / r.many.as_secs_f64() / 1e6,
                r.speedup(),
                r.one_cpu.as_secs_f64(),
                r.many_cpu.as_secs_f64(),
                if r.identical { "yes" } else { "NO" }
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_mode_replays_every_fragment_and_the_table_names_them() {
        // No timing is asserted: only that each mode ran the whole trace once.
        let opts = BenchOptions {
            traces: vec![builtin_traces()[0].clone()],
            seconds: 0.0,
            hd: false,
            scaling_threads: 2,
            ..BenchOptions::default()
        };
        let report = bench(&opts).unwrap();
        // checker-plane has no shaded material: the effects modes do not apply to it.
        let modes: Vec<Mode> = Mode::ALL
            .iter()
            .copied()
            .filter(|m| m.applies(false))
            .collect();
        assert_eq!(modes.len(), Mode::ALL.len() - 4);
        assert_eq!(report.rows.len(), modes.len());
        assert_eq!(report.streams.len(), 1);
        for (row, &mode) in report.rows.iter().zip(&modes) {
            assert_eq!(row.mode, mode);
            assert_eq!(row.fragments, 39168, "{}", mode.label());
            assert!(row.runs >= 1);
        }
        assert_eq!(report.rows[0].time_vs_fixed_trilinear, Some(1.0));
        let text = render(&report);
        for mode in modes {
            assert!(text.contains(mode.label()), "{text}");
        }
        assert!(text.contains("fixed/float time"), "{text}");
        // Thread scaling: the functional modes and the timed one, same bytes with 1 and 2
        // threads.
        assert_eq!(report.scaling.len(), 3);
        assert!(report.scaling.iter().all(|r| r.identical && r.threads == 2));
        assert!(text.contains("identical output"), "{text}");
    }
}
