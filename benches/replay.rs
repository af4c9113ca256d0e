//! Criterion benches of whole-trace replay: `traces/checker-plane.trace` (256×256, 39 168
//! fragments) streamed from its file through the functional fixed-point model (trilinear,
//! d3d11 widths given at run time), the float reference, and the fixed-point model with
//! footprint assembly (up to 16 probes). Throughput is in fragments.
//!
//! A replay here is what `texsim replay` times: create the pipeline, stream the trace file
//! (read and verified chunk by chunk) through it, take the frame and counters. Building the
//! stage units and recreating the textures happen once, outside the timing.
//!
//! `cargo bench --bench replay`. `texsim bench` prints the same measurement as a table, for
//! more traces and modes.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use texsim::replay::{load_model, with_filter, TraceJob};
use texsim_models::config::{FilterKind, ModelConfig};
use texsim_pipeline::{fixed_replay, float_replay, Stages};

/// One whole replay; returns the fragment count.
fn replay_once(job: &TraceJob, stages: &Stages, reference: bool) -> u64 {
    let mut pipeline = if reference {
        float_replay(stages, &job.scene).expect("float pipeline")
    } else {
        fixed_replay(stages, &job.scene).expect("fixed pipeline")
    };
    job.run(pipeline.as_mut()).expect("replay");
    let r = pipeline.finish();
    let n = r.counters.sampler.fragments;
    black_box(r);
    n
}

fn replay(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces/checker-plane.trace");
    let job = TraceJob::open(&path).expect("open checker-plane.trace");
    let (w, h) = (job.header.width, job.header.height);
    let base = load_model("d3d11").expect("d3d11 preset");
    let trilinear = with_filter(base.clone(), FilterKind::Trilinear, None).unwrap();
    let footprint = with_filter(base, FilterKind::Footprint, Some(16)).unwrap();
    let modes: [(&str, &ModelConfig, bool); 3] = [
        ("fixed_trilinear", &trilinear, false),
        ("float_trilinear", &trilinear, true),
        ("fixed_footprint16", &footprint, false),
    ];
    let built: Vec<_> = modes
        .iter()
        .map(|&(name, m, reference)| (name, Stages::new(m, w, h).expect("stages"), reference))
        .collect();
    let fragments = replay_once(&job, &built[0].1, false);

    let mut g = c.benchmark_group("replay_checker_plane");
    g.throughput(Throughput::Elements(fragments))
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    for (name, stages, reference) in &built {
        g.bench_function(*name, |b| {
            b.iter(|| {
                let n = replay_once(&job, stages, *reference);
                assert_eq!(n, fragments);
            })
        });
    }
    g.finish();
}

criterion_group!(benches, replay);
criterion_main!(benches);
