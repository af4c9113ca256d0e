//! Criterion benches of each stage kernel, fixed point against its float (f64) twin, on the
//! inputs the stage really sees when `traces/checker-plane.trace` (256×256, d3d11 widths) is
//! replayed: the trace's primitives for setup, its quads for interpolation, its covered
//! fragments for the per-fragment stages. Inputs are computed once, outside the timing; every
//! iteration runs the kernel over the whole input set, so throughput is in elements
//! (primitives, quads or fragments) per second.
//!
//! `cargo bench --bench stages`; a group alone: `cargo bench --bench stages -- lod`.

mod common;

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use common::Collect;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion, Throughput};
use texsim::replay::{with_filter, TraceJob};
use texsim_models::config::{preset, FilterKind};
use texsim_models::signals::Saturations;
use texsim_models::stages::aniso::AnisoOut;
use texsim_models::stages::interp::{FragmentUv, QUAD_PIXELS};
use texsim_models::stages::lod::{LodOut, TexDims};
use texsim_models::stages::probe::float_probes;
use texsim_models::stages::sampler::{float_sample, SampleWork, Wrap};
use texsim_models::stages::setup::{Planes, SetupInput};
use texsim_models::texture::Texture;
use texsim_pipeline::Stages;

/// Probe count of the probe-loop group.
const PROBES: u32 = 16;

/// The per-stage inputs of one trace, in both number systems.
struct Inputs {
    tri: Stages,
    fp: Stages,
    texture: Texture,
    wrap: Wrap,
    dims: TexDims,
    setup_in: Vec<SetupInput>,
    /// (primitive index, quad x, quad y) of the quads of accepted primitives.
    quads: Vec<(usize, u32, u32)>,
    planes_fixed: Vec<Planes<i64>>,
    planes_float: Vec<Planes<f64>>,
    frags_fixed: Vec<FragmentUv<i64>>,
    frags_float: Vec<FragmentUv<f64>>,
    lod_fixed: Vec<LodOut<i64>>,
    lod_float: Vec<LodOut<f64>>,
    /// Footprint-16 selections with the probe count forced to [`PROBES`].
    probe_fixed: Vec<AnisoOut<i64>>,
    probe_float: Vec<AnisoOut<f64>>,
}

fn inputs() -> Inputs {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces/checker-plane.trace");
    let job = TraceJob::open(&path).expect("open checker-plane.trace");
    let mut items = Collect::default();
    job.run(&mut items).expect("read checker-plane.trace");
    let (w, h) = (job.header.width, job.header.height);
    let model = preset("d3d11").expect("d3d11 preset");
    let fp_model = with_filter(model.clone(), FilterKind::Footprint, Some(PROBES)).unwrap();
    let tri = Stages::new(&model, w, h).expect("stages");
    let fp = Stages::new(&fp_model, w, h).expect("stages");
    assert_eq!(job.scene.materials.len(), 1, "one material expected");
    let mat = job.scene.materials[0];
    let texture = job.scene.textures[mat.texture].clone();
    let dims = TexDims {
        width: texture.width(),
        height: texture.height(),
        levels: texture.level_count(),
    };

    let mut sat = Saturations::default();
    let setup_in: Vec<SetupInput> = items.prims.iter().map(|p| p.setup).collect();
    let planes_fixed: Vec<_> = setup_in
        .iter()
        .map(|s| tri.setup.run_fixed(s, &mut sat))
        .collect();
    let planes_float: Vec<_> = setup_in.iter().map(|s| tri.setup.run_float(s)).collect();
    let quads: Vec<(usize, u32, u32)> = items
        .quads
        .iter()
        .map(|q| (q.primitive as usize, q.x, q.y))
        .filter(|&(p, _, _)| !planes_fixed[p].rejected && !planes_float[p].rejected)
        .collect();
    let mut frags_fixed = Vec::new();
    let mut frags_float = Vec::new();
    for q in &items.quads {
        let p = q.primitive as usize;
        if planes_fixed[p].rejected || planes_float[p].rejected {
            continue;
        }
        let fx = tri.interp.run_fixed(&planes_fixed[p], q.x, q.y, &mut sat);
        let fl = tri.interp.run_float(&planes_float[p], q.x, q.y);
        for (k, &(ix, iy)) in QUAD_PIXELS.iter().enumerate() {
            let inside = q.x + ix < w && q.y + iy < h;
            if q.coverage >> k & 1 == 1 && inside {
                frags_fixed.push(fx[k]);
                frags_float.push(fl[k]);
            }
        }
    }
    let lod_fixed = frags_fixed
        .iter()
        .map(|f| tri.filter.lod.run_fixed(f, dims, &mut sat))
        .collect();
    let lod_float = frags_float
        .iter()
        .map(|f| tri.filter.lod.run_float(f, dims))
        .collect();
    // The probe loop at N = 16 on every fragment: the footprint-16 selection's major axis and
    // LOD, with the spacing rescaled from its own N to 16 (half_step = major / 2N).
    let probe_fixed = frags_fixed
        .iter()
        .map(|f| {
            let mut a = fp.filter.aniso.run_fixed(f, dims, &mut sat);
            a.half_step = a
                .half_step
                .map(|s| (s as i128 * a.probes as i128 / PROBES as i128) as i64);
            a.probes = PROBES;
            a
        })
        .collect();
    let probe_float = frags_float
        .iter()
        .map(|f| {
            let mut a = fp.filter.aniso.run_float(f, dims);
            a.half_step = a.half_step.map(|s| s * a.probes as f64 / PROBES as f64);
            a.probes = PROBES;
            a
        })
        .collect();
    Inputs {
        tri,
        fp,
        texture,
        wrap: mat.wrap,
        dims,
        setup_in,
        quads,
        planes_fixed,
        planes_float,
        frags_fixed,
        frags_float,
        lod_fixed,
        lod_float,
        probe_fixed,
        probe_float,
    }
}

fn group<'a>(
    c: &'a mut Criterion,
    name: &str,
    elements: usize,
) -> BenchmarkGroup<'a, criterion::measurement::WallTime> {
    let mut g = c.benchmark_group(name);
    g.throughput(Throughput::Elements(elements as u64))
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    g
}

fn stages(c: &mut Criterion) {
    let inp = inputs();
    let (tex, wrap, dims) = (&inp.texture, inp.wrap, inp.dims);

    // Setup, per primitive (checker-plane has only a few, so the set is replayed 1000 times).
    const SETUP_REPEAT: usize = 1000;
    let mut g = group(c, "setup", inp.setup_in.len() * SETUP_REPEAT);
    g.bench_function("fixed", |b| {
        let mut sat = Saturations::default();
        b.iter(|| {
            for _ in 0..SETUP_REPEAT {
                for s in &inp.setup_in {
                    black_box(inp.tri.setup.run_fixed(black_box(s), &mut sat));
                }
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for _ in 0..SETUP_REPEAT {
                for s in &inp.setup_in {
                    black_box(inp.tri.setup.run_float(black_box(s)));
                }
            }
        })
    });
    g.finish();

    // Interpolation, per quad (helper pixels included, as the pipeline does).
    let mut g = group(c, "interp", inp.quads.len());
    g.bench_function("fixed", |b| {
        let mut sat = Saturations::default();
        b.iter(|| {
            for &(p, x, y) in &inp.quads {
                black_box(
                    inp.tri
                        .interp
                        .run_fixed(&inp.planes_fixed[p], x, y, &mut sat),
                );
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for &(p, x, y) in &inp.quads {
                black_box(inp.tri.interp.run_float(&inp.planes_float[p], x, y));
            }
        })
    });
    g.finish();

    // Isotropic LOD, per fragment.
    let mut g = group(c, "lod", inp.frags_fixed.len());
    g.bench_function("fixed", |b| {
        let mut sat = Saturations::default();
        b.iter(|| {
            for f in &inp.frags_fixed {
                black_box(inp.tri.filter.lod.run_fixed(f, dims, &mut sat));
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for f in &inp.frags_float {
                black_box(inp.tri.filter.lod.run_float(f, dims));
            }
        })
    });
    g.finish();

    // Trilinear sample, per fragment (one or two levels, as the LOD chose).
    let mut g = group(c, "sample_trilinear", inp.frags_fixed.len());
    g.bench_function("fixed", |b| {
        let mut sat = Saturations::default();
        let mut work = SampleWork::default();
        b.iter(|| {
            for (f, l) in inp.frags_fixed.iter().zip(&inp.lod_fixed) {
                black_box(
                    inp.tri
                        .filter
                        .sampler
                        .run_fixed(tex, wrap, f.u, f.v, l, &mut sat, &mut work),
                );
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for (f, l) in inp.frags_float.iter().zip(&inp.lod_float) {
                black_box(float_sample(tex, wrap, f.u, f.v, l));
            }
        })
    });
    g.finish();

    // Anisotropic (footprint-16) selection, per fragment.
    let mut g = group(c, "aniso_footprint16", inp.frags_fixed.len());
    g.bench_function("fixed", |b| {
        let mut sat = Saturations::default();
        b.iter(|| {
            for f in &inp.frags_fixed {
                black_box(inp.fp.filter.aniso.run_fixed(f, dims, &mut sat));
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for f in &inp.frags_float {
                black_box(inp.fp.filter.aniso.run_float(f, dims));
            }
        })
    });
    g.finish();

    // The probe loop with N = 16, per fragment (16 trilinear probes each), on every
    // PROBE_STRIDE-th fragment to keep an iteration short.
    const PROBE_STRIDE: usize = 8;
    let mut g = group(
        c,
        "probe_loop16",
        inp.frags_fixed.len().div_ceil(PROBE_STRIDE),
    );
    g.bench_function("fixed", |b| {
        let mut sat = Saturations::default();
        let mut work = SampleWork::default();
        b.iter(|| {
            let pairs = inp.frags_fixed.iter().zip(&inp.probe_fixed);
            for (f, a) in pairs.step_by(PROBE_STRIDE) {
                black_box(
                    inp.fp
                        .filter
                        .probe
                        .run_fixed(tex, wrap, f.u, f.v, a, &mut sat, &mut work),
                );
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            let pairs = inp.frags_float.iter().zip(&inp.probe_float);
            for (f, a) in pairs.step_by(PROBE_STRIDE) {
                black_box(float_probes(inp.fp.filter.cfg.kind, tex, wrap, f.u, f.v, a));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, stages);
criterion_main!(benches);
