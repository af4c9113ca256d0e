//! Hard cases of `docs/hard-cases.md` that need more than one stage, or that the stage modules'
//! own tests do not cover: the probe loop's invariants (9, 10), LOD fractions (11), setup
//! hazards (21), small and non-power-of-two textures (22), random widths through the whole
//! chain (24). Cases 1–8, 19, 20 live beside the anisotropic selection
//! (`models/src/stages/aniso/tests.rs`), the trilinear invariants beside the sampler.
//! Every random test is seeded and prints its seed.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use texsim_models::config::{preset, FilterKind, ModelConfig};
use texsim_models::fixed::{grid_of_f64, Format, Rounding};
use texsim_models::signals::{Saturations, Signal};
use texsim_models::stages::aniso::AnisoUnit;
use texsim_models::stages::interp::FragmentUv;
use texsim_models::stages::lod::{float_lod, LodUnit, TexDims};
use texsim_models::stages::probe::{float_probes, ProbeUnit};
use texsim_models::stages::sampler::{float_sample, SampleWork, SamplerUnit, Wrap};
use texsim_models::stages::setup::{SetupInput, SetupUnit};
use texsim_models::texture::{noise_texture as noise, Texture, WrapMode};

fn runner(seed: u8, cases: u32) -> TestRunner {
    eprintln!("proptest seed: [{seed}; 32]");
    TestRunner::new_with_rng(
        Config {
            cases,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
    )
}

fn dims(t: &Texture) -> TexDims {
    TexDims {
        width: t.width(),
        height: t.height(),
        levels: t.level_count(),
    }
}

fn aniso_model(kind: FilterKind, name: &str) -> ModelConfig {
    let mut m = preset(name).unwrap();
    m.filter.kind = kind;
    m.filter.max_probes = 16;
    m
}

/// A fragment with derivatives `d` (normalised units) at (u, v), fixed and float.
fn fragment(m: &ModelConfig, u: f64, v: f64, d: [f64; 4]) -> (FragmentUv<i64>, FragmentUv<f64>) {
    let gu = |x: f64| grid_of_f64(&m.interp.uv, x).unwrap() as i64;
    let gd = |x: f64| grid_of_f64(&m.interp.deriv, x).unwrap() as i64;
    let fx = FragmentUv {
        u: gu(u),
        v: gu(v),
        dudx: gd(d[0]),
        dvdx: gd(d[1]),
        dudy: gd(d[2]),
        dvdy: gd(d[3]),
    };
    let (uf, df) = (m.interp.uv, m.interp.deriv);
    let fl = FragmentUv {
        u: uf.to_f64(fx.u),
        v: uf.to_f64(fx.v),
        dudx: df.to_f64(fx.dudx),
        dvdx: df.to_f64(fx.dvdx),
        dudy: df.to_f64(fx.dudy),
        dvdy: df.to_f64(fx.dvdy),
    };
    (fx, fl)
}

#[test]
fn case_09_constant_texture_through_the_probe_loop_fixed_and_float() {
    let tex = Texture::from_rgba8(40, 24, vec![[3, 141, 59, 26]; 960]).unwrap();
    runner(9, 600)
        .run(
            &(
                0usize..2,
                0usize..5,
                -4.0f64..4.0,
                -4.0f64..4.0,
                prop::array::uniform4(-2.0f64..2.0),
                0usize..3,
            ),
            |(k, p, u, v, d, w)| {
                let kind = [FilterKind::Footprint, FilterKind::Ext][k];
                let m = aniso_model(
                    kind,
                    ["vulkan-core", "vulkan-1.4", "d3d11", "texram", "wide"][p],
                );
                let (a, pr) = (AnisoUnit::new(&m).unwrap(), ProbeUnit::new(&m));
                let (fx, fl) = fragment(&m, u, v, d);
                let wrap = [WrapMode::Repeat, WrapMode::Clamp, WrapMode::Mirror][w];
                let wrap = Wrap { u: wrap, v: wrap };
                let mut sat = Saturations::default();
                let sel = a.run_fixed(&fx, dims(&tex), &mut sat);
                let c = pr.run_fixed(
                    &tex,
                    wrap,
                    fx.u,
                    fx.v,
                    &sel,
                    &mut sat,
                    &mut SampleWork::default(),
                );
                let cf = m.sampler.color.frac_bits;
                prop_assert_eq!(c, [3i64, 141, 59, 26].map(|x| x << cf));
                let r = float_probes(kind, &tex, wrap, fl.u, fl.v, &a.run_float(&fl, dims(&tex)));
                for (got, want) in r.iter().zip([3.0, 141.0, 59.0, 26.0]) {
                    prop_assert!((got - want).abs() < 1e-9);
                }
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn case_10_probe_loop_result_within_the_texels_of_its_levels() {
    let tex = noise(32, 16, 10);
    runner(10, 600)
        .run(
            &(
                0usize..2,
                0usize..5,
                -2.0f64..2.0,
                -2.0f64..2.0,
                prop::array::uniform4(-0.5f64..0.5),
            ),
            |(k, p, u, v, d)| {
                let kind = [FilterKind::Footprint, FilterKind::Ext][k];
                let m = aniso_model(
                    kind,
                    ["vulkan-core", "vulkan-1.4", "d3d11", "texram", "wide"][p],
                );
                let (a, pr) = (AnisoUnit::new(&m).unwrap(), ProbeUnit::new(&m));
                let (fx, fl) = fragment(&m, u, v, d);
                let mut sat = Saturations::default();
                let sel = a.run_fixed(&fx, dims(&tex), &mut sat);
                let c = pr.run_fixed(
                    &tex,
                    Wrap::default(),
                    fx.u,
                    fx.v,
                    &sel,
                    &mut sat,
                    &mut SampleWork::default(),
                );
                // Every probe reads texels of the same one or two levels: the average of probes each
                // within those levels' range lies within it too.
                let levels = if sel.lod.frac == 0 { 1 } else { 2 };
                let cf = m.sampler.color.frac_bits;
                for ch in 0..4 {
                    let texels = (0..levels).flat_map(|l| {
                        tex.levels[(sel.lod.level + l) as usize]
                            .texels
                            .iter()
                            .map(move |t| t[ch] as i64)
                    });
                    let (lo, hi) =
                        texels.fold((i64::MAX, i64::MIN), |(lo, hi), t| (lo.min(t), hi.max(t)));
                    prop_assert!(
                        c[ch] >= lo << cf && c[ch] <= hi << cf,
                        "ch {}: {} not in [{}, {}]",
                        ch,
                        c[ch],
                        lo << cf,
                        hi << cf
                    );
                }
                let r = float_probes(
                    kind,
                    &tex,
                    Wrap::default(),
                    fl.u,
                    fl.v,
                    &a.run_float(&fl, dims(&tex)),
                );
                prop_assert!(r.iter().all(|x| x.is_finite() && *x >= 0.0 && *x <= 255.0));
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn case_11_lod_fractions_at_8_bits_exact_and_log2_error_apart() {
    // λ = k/256 exactly representable: the weight is k when λ arrives exactly; the log2 unit's
    // own error is measured separately against f64 and stays within its stated bound.
    let m = preset("d3d11").unwrap();
    let lod = LodUnit::new(&m.lod, m.interp.deriv).unwrap();
    let tex = TexDims {
        width: 256,
        height: 256,
        levels: 9,
    };
    let mut worst_log2: f64 = 0.0;
    for k in 0..256 {
        let lambda = 2.0 + k as f64 / 256.0;
        let (fx, fl) = fragment(&m, 0.0, 0.0, [lambda.exp2() / 256.0, 0.0, 0.0, 0.0]);
        let mut sat = Saturations::default();
        let out = lod.run_fixed(&fx, tex, &mut sat);
        // The float reference on the same (quantized) derivative.
        let want = float_lod(&m.lod, &fl, tex);
        // Weight quantization: |frac_fixed − frac_float| ≤ one LOD ULP (rounding) plus the log2
        // unit's error, both reported apart.
        let weight_err = (m.lod.lambda.to_f64(out.lambda) - want.lambda).abs();
        let unit_err = lod.log2_unit().max_abs_error();
        assert!(
            weight_err <= 0.5 / 256.0 + 0.5 * unit_err + 1e-12,
            "k = {k}: {weight_err}"
        );
        assert_eq!(out.level, 2);
        worst_log2 = worst_log2.max((want.lambda - lambda).abs());
    }
    // The float reference itself is exact to f64 precision at these points.
    assert!(worst_log2 < 1e-9, "{worst_log2}");
    // The unit's bound is reported and is tighter than one LOD step at these widths.
    assert!(lod.log2_unit().max_abs_error() < 1.0 / 256.0);
}

#[test]
fn case_21_vertex_near_the_eye_plane_and_sliver_triangles() {
    let m = preset("d3d11").unwrap();
    let unit = SetupUnit::new(&m.setup, 256, 256).unwrap();
    // w → 0⁺: q = 1/w exceeds vertex_q's range; it saturates and is counted.
    let near = SetupInput {
        clip: [
            [0.0, 0.0, 0.0, 1e-7],
            [1.0, 0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0, 1.0],
        ],
        uv: [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
    };
    let mut sat = Saturations::default();
    let p = unit.run_fixed(&near, &mut sat);
    assert!(sat.get(Signal::VertexQ) > 0, "q saturation counted");
    assert!(sat.get(Signal::ScreenXy) > 0 || p.rejected || sat.total() > 0);
    let f = unit.run_float(&near);
    assert!(
        f.q.dx.is_finite() && f.uq.dy.is_finite(),
        "float reference finite"
    );
    // A sliver of ~1e-6 px²: after snapping to 8 sub-pixel bits its area is 0 (rejected), or its
    // 1/area saturates; never an infinity.
    let sliver = SetupInput {
        clip: [
            [0.0, 0.0, 0.0, 1.0],
            [0.5, 0.0, 0.0, 1.0],
            [0.25, 1e-8, 0.0, 1.0],
        ],
        uv: [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
    };
    let mut sat = Saturations::default();
    let p = unit.run_fixed(&sliver, &mut sat);
    assert!(
        p.rejected
            || sat.get(Signal::InvArea) + sat.get(Signal::AttrGrad) + sat.get(Signal::QGrad) > 0
    );
    let f = unit.run_float(&sliver);
    assert!(f.rejected || (f.uq.dx.is_finite() && f.vq.dy.is_finite()));
}

#[test]
fn case_22_tiny_and_non_power_of_two_textures() {
    let m = preset("vulkan-1.4").unwrap();
    let sampler = SamplerUnit::new(&m.sampler, m.interp.uv, m.lod.lambda.frac_bits);
    let lod = LodUnit::new(&m.lod, m.interp.deriv).unwrap();
    // 1×1: one level; every coordinate and wrap mode returns the texel; LOD clamps to 0.
    let one = Texture::from_rgba8(1, 1, vec![[77, 88, 99, 111]]).unwrap();
    assert_eq!(one.level_count(), 1);
    for (u, v, d) in [(0.3, 0.9, 10.0), (-5.2, 7.7, 1e-3), (100.0, -100.0, 1e3)] {
        let (fx, fl) = fragment(&m, u, v, [d, 0.0, 0.0, d]);
        let mut sat = Saturations::default();
        let l = lod.run_fixed(&fx, dims(&one), &mut sat);
        assert_eq!((l.level, l.frac), (0, 0));
        for mode in [WrapMode::Repeat, WrapMode::Clamp, WrapMode::Mirror] {
            let c = sampler.run_fixed(
                &one,
                Wrap { u: mode, v: mode },
                fx.u,
                fx.v,
                &l,
                &mut sat,
                &mut SampleWork::default(),
            );
            assert_eq!(
                c,
                [77i64, 88, 99, 111].map(|x| x << m.sampler.color.frac_bits)
            );
            let r = float_sample(
                &one,
                Wrap { u: mode, v: mode },
                fl.u,
                fl.v,
                &float_lod(&m.lod, &fl, dims(&one)),
            );
            assert_eq!(r, [77.0, 88.0, 99.0, 111.0]);
        }
    }
    // 3×1000: ten levels (1000 → 500 → … → 1 on v, 3 → 1 on u); a footprint far beyond the
    // pyramid clamps to the last level with weight 0.
    let npot = noise(3, 1000, 22);
    assert_eq!(npot.level_count(), 10);
    assert_eq!((npot.levels[9].width, npot.levels[9].height), (1, 1));
    let (fx, fl) = fragment(&m, 0.4, 0.6, [0.0, 50.0, 0.0, 50.0]);
    let mut sat = Saturations::default();
    let l = lod.run_fixed(&fx, dims(&npot), &mut sat);
    assert_eq!((l.level, l.frac), (9, 0));
    let c = sampler.run_fixed(
        &npot,
        Wrap::default(),
        fx.u,
        fx.v,
        &l,
        &mut sat,
        &mut SampleWork::default(),
    );
    assert_eq!(
        c,
        npot.levels[9].texels[0].map(|x| (x as i64) << m.sampler.color.frac_bits)
    );
    assert_eq!(float_lod(&m.lod, &fl, dims(&npot)).level, 9);
}

/// A random valid format for a signal (signed as required), with any rounding and overflow.
fn random_format(rng: &mut u64, signed: bool, min_int: u32, max_frac: u32) -> Format {
    let mut next = |n: u32| {
        *rng ^= *rng << 13;
        *rng ^= *rng >> 7;
        *rng ^= *rng << 17;
        (*rng % n as u64) as u32
    };
    let frac = next(max_frac + 1);
    let int = (min_int + next(62 - min_int + 1))
        .min(62 - frac)
        .max(min_int);
    let rounding = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven][next(3) as usize];
    let overflow = [
        texsim_models::fixed::Overflow::Saturate,
        texsim_models::fixed::Overflow::Wrap,
    ][next(2) as usize];
    Format {
        int_bits: int,
        frac_bits: frac,
        signed,
        rounding,
        overflow,
    }
}

#[test]
fn case_24_random_widths_run_the_whole_chain_without_panic() {
    // Every format drawn between its minimum and the 62-bit maximum; the chain runs on a quad of
    // the checker plane, results stay in range and saturations are counted, never a panic.
    let mut seed = 0x2400_0000_0000_0001u64;
    eprintln!("seed: {seed:#x}");
    let tex = noise(64, 64, 24);
    let mut runs = 0;
    let mut saturated_runs = 0;
    for i in 0..300 {
        let mut m = aniso_model(
            [
                FilterKind::Trilinear,
                FilterKind::Footprint,
                FilterKind::Ext,
            ][i % 3],
            "d3d11",
        );
        let s = &mut m.setup;
        for f in [
            &mut s.clip_in,
            &mut s.attr_in,
            &mut s.attr_q,
            &mut s.grad_num,
            &mut s.inv_area,
            &mut s.q_grad,
            &mut s.attr_grad,
        ] {
            *f = random_format(&mut seed, true, 0, 62);
        }
        s.vertex_q = random_format(&mut seed, false, 0, 62);
        s.screen_xy = random_format(&mut seed, true, 2, 20);
        if s.screen_xy.frac_bits == 0 {
            s.screen_xy.frac_bits = 1;
        }
        let ip = &mut m.interp;
        for f in [
            &mut ip.q,
            &mut ip.attr_q,
            &mut ip.w,
            &mut ip.uv,
            &mut ip.deriv,
        ] {
            *f = random_format(&mut seed, true, 0, 62);
        }
        m.lod.deriv_texels = random_format(&mut seed, true, 0, 62);
        m.lod.deriv_sq = random_format(&mut seed, false, 0, 62);
        m.lod.lambda = random_format(&mut seed, true, 1, 30);
        m.sampler.texel_coord = random_format(&mut seed, true, 0, 40);
        m.sampler.color = random_format(&mut seed, false, 8, 40);
        m.filter.probe_step = random_format(&mut seed, true, 0, 62);
        m.filter.accum = random_format(&mut seed, false, 12, 40);
        if m.validate().is_err() {
            continue;
        }
        runs += 1;
        let stages = texsim_pipeline::Stages::new(&m, 64, 64).unwrap();
        let input = SetupInput {
            clip: [
                [-0.9, -0.2, 0.0, 1.0],
                [2.0, -0.5, 0.0, 9.0],
                [0.3, 0.9, 0.0, 3.0],
            ],
            uv: [[0.0, 0.0], [40.0, 0.0], [0.0, 7.0]],
        };
        let mut sat = Saturations::default();
        let planes = stages.setup.run_fixed(&input, &mut sat);
        if !planes.rejected {
            for (qx, qy) in [(20u32, 30u32), (40, 10), (0, 62)] {
                let frags = stages.interp.run_fixed(&planes, qx, qy, &mut sat);
                for f in &frags {
                    let color = match m.filter.kind {
                        FilterKind::Trilinear => {
                            let l = stages.filter.lod.run_fixed(f, dims(&tex), &mut sat);
                            assert!(l.level < tex.level_count());
                            stages.filter.sampler.run_fixed(
                                &tex,
                                Wrap::default(),
                                f.u,
                                f.v,
                                &l,
                                &mut sat,
                                &mut SampleWork::default(),
                            )
                        }
                        _ => {
                            let a = stages.filter.aniso.run_fixed(f, dims(&tex), &mut sat);
                            assert!(
                                a.probes >= 1 && a.probes <= 16 && a.lod.level < tex.level_count()
                            );
                            stages.filter.probe.run_fixed(
                                &tex,
                                Wrap::default(),
                                f.u,
                                f.v,
                                &a,
                                &mut sat,
                                &mut SampleWork::default(),
                            )
                        }
                    };
                    let cf = m.sampler.color;
                    assert!(color
                        .iter()
                        .all(|&c| c >= cf.min_raw() && c <= cf.max_raw()));
                }
            }
        }
        saturated_runs += (sat.total() > 0) as u32;
    }
    eprintln!("{runs} valid random models, {saturated_runs} of them saturated somewhere");
    assert!(runs > 100, "too few valid models: {runs}");
    assert!(
        saturated_runs > 0,
        "random narrow widths must saturate somewhere"
    );
}
