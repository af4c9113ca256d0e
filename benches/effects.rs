//! Criterion benches of the effect stages, fixed point against the float (f64) twin, on the
//! inputs they really see when `traces/moon-lake.trace` (256×132, one bumped, environment-mapped
//! material) is replayed with d3d11 widths and footprint assembly (up to 16 probes): the local
//! frame, the bump/roughness fetch, the perturbed normal and reflection, the environment
//! footprint (per quad) and the environment fetch. Inputs are computed once, outside the
//! timing, the way the pipeline computes them; every iteration runs the kernel over the whole
//! input set, so throughput is in pixels (or quads).
//!
//! `cargo bench --bench effects`; a group alone: `cargo bench --bench effects -- env`.

mod common;

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use common::Collect;
use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion, Throughput};
use texsim::replay::{with_filter, TraceJob};
use texsim_models::config::{preset, FilterKind};
use texsim_models::signals::Saturations;
use texsim_models::stages::aniso::AnisoOut;
use texsim_models::stages::envmap::env_inputs;
use texsim_models::stages::envmap::EnvIn;
use texsim_models::stages::fetch::Levels;
use texsim_models::stages::frame::GeomUnit;
use texsim_models::stages::frame::{FrameKind, FrameUnit, LocalFrame, PrimGeom};
use texsim_models::stages::interp::FragmentUv;
use texsim_models::stages::lod::TexDims;
use texsim_models::stages::roughness::RoughTexel;
use texsim_models::stages::sampler::{SampleWork, Wrap};
use texsim_models::stages::surface::{surface_f64, Surface};
use texsim_pipeline::effects::{bary_input, EffectMaps};
use texsim_pipeline::Stages;

/// One pixel of a shaded quad (helpers included, as the chain runs them), both twins.
struct Pixel {
    prim: usize,
    bary_fixed: (i64, i64),
    bary_float: (f64, f64),
    uv_fixed: FragmentUv<i64>,
    uv_float: FragmentUv<f64>,
}

struct Inputs {
    stages: Stages,
    maps: EffectMaps,
    wrap: Wrap,
    frame_kind: FrameKind,
    main_fixed: [i64; 3],
    main_float: [f64; 3],
    pole_threshold: f64,
    geom_fixed: Vec<PrimGeom<i64>>,
    geom_float: Vec<PrimGeom<f64>>,
    pixels: Vec<Pixel>,
    frames_fixed: Vec<LocalFrame<i64>>,
    frames_float: Vec<LocalFrame<f64>>,
    bump_sel_fixed: Vec<AnisoOut<i64>>,
    bump_sel_float: Vec<AnisoOut<f64>>,
    bumps_fixed: Vec<RoughTexel<i64>>,
    bumps_float: Vec<RoughTexel<f64>>,
    /// Per quad (every four pixels).
    env_in_fixed: Vec<[EnvIn<i64>; 4]>,
    env_in_float: Vec<[EnvIn<f64>; 4]>,
    /// Per pixel: the environment coordinates and their selection.
    env_fixed: Vec<(FragmentUv<i64>, AnisoOut<i64>)>,
    env_float: Vec<(FragmentUv<f64>, AnisoOut<f64>)>,
}

fn dims<L: Levels>(m: &L, levels: u32) -> TexDims {
    let (width, height) = m.level_size(0);
    TexDims {
        width,
        height,
        levels,
    }
}

fn inputs() -> Inputs {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces/moon-lake.trace");
    let job = TraceJob::open(&path).expect("open moon-lake.trace");
    let mut items = Collect::default();
    job.run(&mut items).expect("read moon-lake.trace");
    let (w, h) = (job.header.width, job.header.height);
    let model = with_filter(preset("d3d11").unwrap(), FilterKind::Footprint, Some(16)).unwrap();
    let st = Stages::new(&model, w, h).expect("stages");
    let maps =
        EffectMaps::build(&st.effects, &job.scene, &mut Default::default()).expect("effect maps");
    let sh = job.scene.materials[0].shading.expect("a shaded material");
    let bump = &maps.bumps[sh.bump.expect("a bump map")];
    let env = maps.env.as_deref().expect("an environment map");
    let mut sat = Saturations::default();

    let mut geom_fixed = Vec::new();
    let mut geom_float = Vec::new();
    let mut bary_fixed = Vec::new();
    let mut bary_float = Vec::new();
    let mut planes = Vec::new();
    for p in &items.prims {
        let g = p.geom.expect("shading geometry");
        geom_fixed.push(st.effects.geom.prepare_fixed(&g, &mut sat));
        geom_float.push(GeomUnit::prepare_f64(&g));
        bary_fixed.push(st.setup.run_fixed(&bary_input(p), &mut sat));
        bary_float.push(st.setup.run_float(&bary_input(p)));
        planes.push((
            st.setup.run_fixed(&p.setup, &mut sat),
            st.setup.run_float(&p.setup),
        ));
    }
    let mut pixels = Vec::new();
    for q in &items.quads {
        let p = q.primitive as usize;
        if planes[p].0.rejected || planes[p].1.rejected {
            continue;
        }
        let bf = st.interp.run_fixed(&bary_fixed[p], q.x, q.y, &mut sat);
        let bl = st.interp.run_float(&bary_float[p], q.x, q.y);
        let uf = st.interp.run_fixed(&planes[p].0, q.x, q.y, &mut sat);
        let ul = st.interp.run_float(&planes[p].1, q.x, q.y);
        for k in 0..4 {
            pixels.push(Pixel {
                prim: p,
                bary_fixed: (bf[k].u, bf[k].v),
                bary_float: (bl[k].u, bl[k].v),
                uv_fixed: uf[k],
                uv_float: ul[k],
            });
        }
    }
    let ef = &st.effects;
    let mfix = &maps.materials[0];
    let main = sh.main_direction.map(|x| x as f64);
    let threshold = ef.frame.pole_threshold_f64();
    let frames_fixed: Vec<_> = pixels
        .iter()
        .map(|px| {
            let (b1, b2) = px.bary_fixed;
            let g = &geom_fixed[px.prim];
            ef.frame
                .run_fixed(sh.frame, mfix.main.fixed, g, b1, b2, &mut sat)
                .0
        })
        .collect();
    let frames_float: Vec<_> = pixels
        .iter()
        .map(|px| {
            let (b1, b2) = px.bary_float;
            FrameUnit::run_f64(sh.frame, main, &geom_float[px.prim], b1, b2, threshold)
        })
        .collect();
    let bd = dims(bump, bump.level_count());
    let bump_sel_fixed: Vec<_> = pixels
        .iter()
        .map(|px| st.filter.aniso.run_fixed(&px.uv_fixed, bd, &mut sat))
        .collect();
    let bump_sel_float: Vec<_> = pixels
        .iter()
        .map(|px| st.filter.aniso.run_float(&px.uv_float, bd))
        .collect();
    let (mut scratch_i, mut scratch_f) = (Vec::new(), Vec::new());
    let mut work = SampleWork::default();
    let bumps_fixed: Vec<_> = pixels
        .iter()
        .zip(&bump_sel_fixed)
        .map(|(px, sel)| {
            let (u, v) = (px.uv_fixed.u, px.uv_fixed.v);
            let wrap = sh.bump_wrap;
            bump.fetch_fixed(
                &st.filter.probe,
                wrap,
                u,
                v,
                sel,
                &mut sat,
                &mut work,
                &mut scratch_i,
            )
        })
        .collect();
    let bumps_float: Vec<_> = pixels
        .iter()
        .zip(&bump_sel_float)
        .map(|(px, sel)| {
            let (u, v) = (px.uv_float.u, px.uv_float.v);
            bump.fetch_f64(
                st.filter.probe.kind,
                sh.bump_wrap,
                u,
                v,
                sel,
                &mut scratch_f,
            )
        })
        .collect();
    let surfaces_fixed: Vec<_> = frames_fixed
        .iter()
        .zip(&bumps_fixed)
        .map(|(fr, b)| ef.surface.surface_fixed(fr, b.f, &mut sat))
        .collect();
    let surfaces_float: Vec<_> = frames_float
        .iter()
        .zip(&bumps_float)
        .map(|(fr, b)| surface_f64(fr, b.f))
        .collect();
    let quad_of = |s: &[Surface<i64>], b: &[RoughTexel<i64>], q: usize| {
        env_inputs(
            &[s[4 * q], s[4 * q + 1], s[4 * q + 2], s[4 * q + 3]],
            &[b[4 * q], b[4 * q + 1], b[4 * q + 2], b[4 * q + 3]],
        )
    };
    let nq = pixels.len() / 4;
    let env_in_fixed: Vec<_> = (0..nq)
        .map(|q| quad_of(&surfaces_fixed, &bumps_fixed, q))
        .collect();
    let env_in_float: Vec<_> = (0..nq)
        .map(|q| {
            let s = &surfaces_float;
            let b = &bumps_float;
            env_inputs(
                &[s[4 * q], s[4 * q + 1], s[4 * q + 2], s[4 * q + 3]],
                &[b[4 * q], b[4 * q + 1], b[4 * q + 2], b[4 * q + 3]],
            )
        })
        .collect();
    let ed = dims(env, env.level_count());
    let env_uv: Vec<_> = env_in_fixed
        .iter()
        .flat_map(|ins| ef.env.quad_fixed::<true>(ins, [true; 4], &mut sat))
        .collect();
    let env_fixed: Vec<_> = env_uv
        .into_iter()
        .map(|uv| (uv, st.filter.aniso.run_fixed(&uv, ed, &mut sat)))
        .collect();
    let env_float: Vec<_> = env_in_float
        .iter()
        .flat_map(|ins| ef.env.quad_f64(ins, true, [true; 4]))
        .map(|uv| (uv, st.filter.aniso.run_float(&uv, ed)))
        .collect();
    Inputs {
        wrap: sh.bump_wrap,
        frame_kind: sh.frame,
        main_fixed: mfix.main.fixed,
        main_float: main,
        pole_threshold: threshold,
        stages: st,
        maps,
        geom_fixed,
        geom_float,
        pixels,
        frames_fixed,
        frames_float,
        bump_sel_fixed,
        bump_sel_float,
        bumps_fixed,
        bumps_float,
        env_in_fixed,
        env_in_float,
        env_fixed,
        env_float,
    }
}

fn group<'a>(c: &'a mut Criterion, name: &str, n: usize) -> BenchmarkGroup<'a, WallTime> {
    let mut g = c.benchmark_group(name);
    g.throughput(Throughput::Elements(n as u64))
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    g
}

fn effects(c: &mut Criterion) {
    let i = inputs();
    let st = &i.stages;
    let ef = &st.effects;
    let n = i.pixels.len();

    let mut g = group(c, "frame", n);
    g.bench_function("fixed", |b| {
        b.iter(|| {
            let mut sat = Saturations::default();
            for px in &i.pixels {
                let (b1, b2) = px.bary_fixed;
                let g = &i.geom_fixed[px.prim];
                black_box(
                    ef.frame
                        .run_fixed(i.frame_kind, i.main_fixed, g, b1, b2, &mut sat),
                );
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for px in &i.pixels {
                let (b1, b2) = px.bary_float;
                let g = &i.geom_float[px.prim];
                let (kind, main, t) = (i.frame_kind, i.main_float, i.pole_threshold);
                black_box(FrameUnit::run_f64(kind, main, g, b1, b2, t));
            }
        })
    });
    g.finish();

    let bump = &i.maps.bumps[0];
    let mut g = group(c, "bump_fetch", n);
    g.bench_function("fixed", |b| {
        let mut scratch = Vec::new();
        b.iter(|| {
            let (mut sat, mut work) = (Saturations::default(), SampleWork::default());
            for (px, sel) in i.pixels.iter().zip(&i.bump_sel_fixed) {
                let (u, v) = (px.uv_fixed.u, px.uv_fixed.v);
                let w = i.wrap;
                black_box(bump.fetch_fixed(
                    &st.filter.probe,
                    w,
                    u,
                    v,
                    sel,
                    &mut sat,
                    &mut work,
                    &mut scratch,
                ));
            }
        })
    });
    g.bench_function("float", |b| {
        let mut scratch = Vec::new();
        b.iter(|| {
            for (px, sel) in i.pixels.iter().zip(&i.bump_sel_float) {
                let (u, v) = (px.uv_float.u, px.uv_float.v);
                black_box(bump.fetch_f64(st.filter.probe.kind, i.wrap, u, v, sel, &mut scratch));
            }
        })
    });
    g.finish();

    let mut g = group(c, "surface", n);
    g.bench_function("fixed", |b| {
        b.iter(|| {
            let mut sat = Saturations::default();
            for (fr, t) in i.frames_fixed.iter().zip(&i.bumps_fixed) {
                black_box(ef.surface.surface_fixed(fr, t.f, &mut sat));
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for (fr, t) in i.frames_float.iter().zip(&i.bumps_float) {
                black_box(surface_f64(fr, t.f));
            }
        })
    });
    g.finish();

    let mut g = group(c, "env_footprint_quads", i.env_in_fixed.len());
    g.bench_function("fixed", |b| {
        b.iter(|| {
            let mut sat = Saturations::default();
            for ins in &i.env_in_fixed {
                black_box(ef.env.quad_fixed::<true>(ins, [true; 4], &mut sat));
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for ins in &i.env_in_float {
                black_box(ef.env.quad_f64(ins, true, [true; 4]));
            }
        })
    });
    g.finish();

    let env = i.maps.env.as_ref().unwrap();
    let mut g = group(c, "env_fetch", n);
    g.bench_function("fixed", |b| {
        b.iter(|| {
            let (mut sat, mut work) = (Saturations::default(), SampleWork::default());
            for (uv, sel) in &i.env_fixed {
                black_box(env.fetch_fixed(&st.filter.probe, uv.u, uv.v, sel, &mut sat, &mut work));
            }
        })
    });
    g.bench_function("float", |b| {
        b.iter(|| {
            for (uv, sel) in &i.env_float {
                black_box(env.fetch_f64(st.filter.probe.kind, uv.u, uv.v, sel));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, effects);
criterion_main!(benches);
