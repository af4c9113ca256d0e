//! Criterion benches of whole-trace replay. `traces/checker-plane.trace` (256×256, 39 168
//! fragments) streamed from its file through the functional fixed-point model (trilinear,
//! d3d11 widths given at run time), the float reference, the fixed-point model with footprint
//! assembly (up to 16 probes), and footprint-16 through the cycle model with the model's cache
//! and memory; `traces/moon-lake.trace` (33 792 fragments, a bumped, environment-mapped
//! material) through the fixed model and the float reference with every effect. Throughput is
//! in fragments.
//!
//! A replay here is what `texsim replay` times: create the pipeline, stream the trace file
//! (read and verified chunk by chunk) through it, take the frame and counters. Building the
//! stage units and recreating the textures (and the effect maps, cached per scene) happen
//! once, outside the timing.
//!
//! `cargo bench --bench replay`. `texsim bench` prints the same measurement as a table, for
//! more traces and modes. Every replay runs on one worker thread.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use texsim::replay::{load_model, with_filter, TraceJob};
use texsim_models::config::{FilterKind, ModelConfig};
use texsim_pipeline::{fixed_replay, float_replay, timed_replay, Stages};

/// Which pipeline a bench replays through.
#[derive(Clone, Copy)]
enum Kind {
    Fixed,
    Float,
    Timed,
}

/// One whole replay; returns the fragment count.
fn replay_once(job: &TraceJob, stages: &Stages, model: &ModelConfig, kind: Kind) -> u64 {
    let mut pipeline = match kind {
        Kind::Float => float_replay(stages, &job.scene).expect("float pipeline"),
        Kind::Fixed => fixed_replay(stages, &job.scene).expect("fixed pipeline"),
        Kind::Timed => timed_replay(stages, &job.scene, &model.timing).expect("timed pipeline"),
    };
    job.run(pipeline.as_mut()).expect("replay");
    let r = pipeline.finish();
    let n = r.counters.sampler.fragments;
    black_box(r);
    n
}

/// One group: the trace's replays in each (name, model, pipeline) mode.
fn group(c: &mut Criterion, trace: &str, modes: &[(&str, ModelConfig, Kind)]) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("traces/{trace}.trace"));
    let job = TraceJob::open(&path).expect("open the trace");
    let (w, h) = (job.header.width, job.header.height);
    let built: Vec<_> = modes
        .iter()
        .map(|(name, m, kind)| (*name, m, Stages::new(m, w, h).expect("stages"), *kind))
        .collect();
    let fragments = replay_once(&job, &built[0].2, built[0].1, Kind::Fixed);

    let mut g = c.benchmark_group(format!("replay_{}", trace.replace('-', "_")));
    g.throughput(Throughput::Elements(fragments))
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    // One worker thread, as `texsim bench` measures: functional replay would otherwise spread
    // over every core while the float reference and the cycle model run on one.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a thread pool");
    for (name, model, stages, kind) in &built {
        g.bench_function(*name, |b| {
            b.iter(|| {
                let n = one.install(|| replay_once(&job, stages, model, *kind));
                assert_eq!(n, fragments);
            })
        });
    }
    g.finish();
}

fn replay(c: &mut Criterion) {
    let base = load_model("d3d11").expect("d3d11 preset");
    let trilinear = with_filter(base.clone(), FilterKind::Trilinear, None).unwrap();
    let footprint = with_filter(base, FilterKind::Footprint, Some(16)).unwrap();
    group(
        c,
        "checker-plane",
        &[
            ("fixed_trilinear", trilinear.clone(), Kind::Fixed),
            ("float_trilinear", trilinear.clone(), Kind::Float),
            ("fixed_footprint16", footprint.clone(), Kind::Fixed),
            ("timed_footprint16", footprint.clone(), Kind::Timed),
        ],
    );
    group(
        c,
        "moon-lake",
        &[
            ("fixed_trilinear", trilinear.clone(), Kind::Fixed),
            ("float_trilinear", trilinear, Kind::Float),
            ("fixed_footprint16", footprint.clone(), Kind::Fixed),
            ("float_footprint16", footprint, Kind::Float),
        ],
    );
}

criterion_group!(benches, replay);
criterion_main!(benches);
