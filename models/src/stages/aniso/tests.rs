//! Hard cases 1–8, 19, 20 of `docs/hard-cases.md` for the anisotropic selection, in the fixed
//! model and the float reference, plus seeded property sweeps around them.

use super::*;
use crate::config::preset;
use crate::fixed::grid_of_f64;
use proptest::prelude::*;

/// A 1024² texture with 11 levels: derivatives in level-0 texels stay readable.
const TEX: TexDims = TexDims {
    width: 1024,
    height: 1024,
    levels: 11,
};

fn unit(kind: FilterKind, preset_name: &str) -> (AnisoUnit, Format) {
    let mut cfg = preset(preset_name).unwrap();
    cfg.filter.kind = kind;
    cfg.filter.max_probes = 16;
    (AnisoUnit::new(&cfg).unwrap(), cfg.interp.deriv)
}

/// Fixed and float fragments for derivatives given in level-0 texels.
fn frag(dx: [f64; 2], dy: [f64; 2], fmt: &Format) -> (FragmentUv<i64>, FragmentUv<f64>) {
    let g = |x: f64| grid_of_f64(fmt, x / 1024.0).unwrap() as i64;
    let fx = FragmentUv {
        u: 0,
        v: 0,
        dudx: g(dx[0]),
        dvdx: g(dx[1]),
        dudy: g(dy[0]),
        dvdy: g(dy[1]),
    };
    let d = |r: i64| fmt.to_f64(r);
    let fl = FragmentUv {
        u: 0.0,
        v: 0.0,
        dudx: d(fx.dudx),
        dvdx: d(fx.dvdx),
        dudy: d(fx.dudy),
        dvdy: d(fx.dvdy),
    };
    (fx, fl)
}

/// (N, λ before clamps) of the fixed model, and the same of the float reference, with λ read
/// back from a model whose clamps are wide open (min_lod far below 0 is not allowed, so the
/// unclamped λ is recovered with a positive bias instead).
fn select(kind: FilterKind, dx: [f64; 2], dy: [f64; 2]) -> ((u32, f64), (u32, f64)) {
    let mut cfg = preset("d3d11").unwrap();
    cfg.filter.kind = kind;
    cfg.filter.max_probes = 16;
    cfg.lod.bias = 4.0; // λ + 4 stays inside [0, 10] for every case here
    let u = AnisoUnit::new(&cfg).unwrap();
    let (fx, fl) = frag(dx, dy, &cfg.interp.deriv);
    let mut sat = Saturations::default();
    let a = u.to_f64(&u.run_fixed(&fx, TEX, &mut sat));
    let b = u.run_float(&fl, TEX);
    (
        (a.probes, a.lod.lambda - 4.0),
        (b.probes, b.lod.lambda - 4.0),
    )
}

fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
    assert!((got - want).abs() <= tol, "{what}: got {got}, want {want}");
}

#[test]
fn case_01_long_thin_footprint() {
    for kind in [FilterKind::Footprint, FilterKind::Ext] {
        let ((nf, lf), (nr, lr)) = select(kind, [64.0, 0.0], [0.0, 1.0]);
        assert_eq!((nf, nr), (16, 16), "{kind:?}");
        assert_close(lf, 2.0, 1.0 / 256.0, "fixed λ");
        assert_close(lr, 2.0, 1e-12, "float λ");
    }
}

#[test]
fn case_02_parallel_derivatives_clamp_before_dividing() {
    // det = 0: the power-of-two rule reaches the cap; EXT measures the shorter side: N = 2.
    let ((nf, lf), (nr, lr)) = select(FilterKind::Ext, [3.0, 4.0], [6.0, 8.0]);
    assert_eq!((nf, nr), (2, 2));
    assert_close(lr, 10f64.log2() - 1.0, 1e-12, "float λ");
    assert_close(lf, 2.3219, 1.0 / 128.0, "fixed λ");
    let ((nf, lf), (nr, lr)) = select(FilterKind::Footprint, [3.0, 4.0], [6.0, 8.0]);
    assert_eq!((nf, nr), (16, 16));
    assert!(lf.is_finite() && lr.is_finite());
}

#[test]
fn case_03_zero_derivatives_magnify() {
    for kind in [FilterKind::Footprint, FilterKind::Ext] {
        let (u, fmt) = unit(kind, "d3d11");
        let (fx, fl) = frag([0.0; 2], [0.0; 2], &fmt);
        let mut sat = Saturations::default();
        let a = u.run_fixed(&fx, TEX, &mut sat);
        let b = u.run_float(&fl, TEX);
        assert_eq!(
            (a.probes, a.lod.level, a.lod.frac, a.half_step),
            (1, 0, 0, [0, 0])
        );
        assert_eq!(
            (b.probes, b.lod.level, b.lod.frac, b.half_step),
            (1, 0, 0.0, [0.0, 0.0])
        );
    }
}

#[test]
fn case_04_one_zero_axis() {
    for kind in [FilterKind::Footprint, FilterKind::Ext] {
        let ((nf, lf), (nr, lr)) = select(kind, [8.0, 0.0], [0.0, 0.0]);
        assert_eq!((nf, nr), (16, 16), "{kind:?}");
        assert_close(lr, -1.0, 1e-12, "float λ");
        assert_close(lf, -1.0, 1.0 / 256.0, "fixed λ");
    }
}

#[test]
fn case_05_isotropic_diamond() {
    let ((nf, lf), (nr, lr)) = select(FilterKind::Footprint, [0.5, 0.5], [-0.5, 0.5]);
    assert_eq!((nf, nr), (1, 1));
    assert_close(lr, -0.5, 1e-12, "float λ");
    assert_close(lf, -0.5, 1.0 / 256.0, "fixed λ");
}

#[test]
fn case_06_ratio_100_clamps_to_16() {
    let ((nf, lf), (nr, lr)) = select(FilterKind::Footprint, [100.0, 100.0], [1.0, -1.0]);
    assert_eq!((nf, nr), (16, 16));
    let want = (100f64 * 2f64.sqrt() / 16.0).log2();
    assert_close(lr, want, 1e-12, "float λ");
    assert_close(lf, want, 1.0 / 128.0, "fixed λ");
}

#[test]
fn case_07_extreme_derivatives_saturate_without_wrap() {
    let (u, fmt) = unit(FilterKind::Footprint, "vulkan-core");
    // The largest and smallest values the derivative format holds.
    for (d, probes_max) in [(fmt.max_raw(), true), (1, false), (fmt.min_raw(), true)] {
        let fx = FragmentUv {
            u: 0,
            v: 0,
            dudx: d,
            dvdx: d,
            dudy: d / 3,
            dvdy: -d / 5,
        };
        let mut sat = Saturations::default();
        let a = u.run_fixed(&fx, TEX, &mut sat);
        assert!(a.lod.level < TEX.levels && a.probes >= 1 && a.probes <= 16);
        if probes_max {
            assert_eq!(a.lod.level, TEX.levels - 1, "huge footprint: top level");
            assert!(
                sat.get(Signal::LodDerivTexels) + sat.get(Signal::LodDerivSq) > 0,
                "saturations counted"
            );
        } else {
            assert_eq!(a.lod.level, 0, "tiny footprint: level 0");
        }
    }
    // Float reference at 1e30 and 1e-30: finite, top and bottom.
    for (x, level) in [(1e30, TEX.levels - 1), (1e-30, 0)] {
        let fl = FragmentUv {
            u: 0.0,
            v: 0.0,
            dudx: x,
            dvdx: x,
            dudy: x / 3.0,
            dvdy: -x / 5.0,
        };
        let b = u.run_float(&fl, TEX);
        assert_eq!(b.lod.level, level);
        assert!(b.lod.lambda.is_finite() && b.half_step.iter().all(|s| s.is_finite()));
    }
}

#[test]
fn case_08_probe_offsets_exact() {
    let offsets = |kind, n: u32, div: f64| {
        (0..n)
            .map(|i| probe_multiplier(kind, n, i) as f64 / div)
            .collect::<Vec<_>>()
    };
    assert_eq!(
        offsets(FilterKind::Ext, 4, 10.0),
        vec![-0.3, -0.1, 0.1, 0.3]
    );
    assert_eq!(
        offsets(FilterKind::Footprint, 4, 8.0),
        vec![-0.375, -0.125, 0.125, 0.375]
    );
    // The fixed half step is major/(2N) exactly when the format has the bits: a major vector of
    // 1/4 with N = 4 gives 1/32, at ±1, ±3 half steps: ±1/32, ±3/32 = ±0.125·¼, ±0.375·¼.
    let (u, fmt) = unit(FilterKind::Footprint, "d3d11");
    let (fx, _) = frag([256.0, 0.0], [0.0, 64.0], &fmt);
    let mut sat = Saturations::default();
    let a = u.run_fixed(&fx, TEX, &mut sat);
    assert_eq!(a.probes, 4);
    assert_eq!(u.step.to_f64(a.half_step[0]), 0.25 / 8.0);
    assert_eq!(a.half_step[1], 0);
}

#[test]
fn case_19_bias_cannot_unclamp() {
    let mut cfg = preset("vulkan-core").unwrap();
    cfg.filter.kind = FilterKind::Footprint;
    cfg.lod.bias = -16.0;
    cfg.lod.deriv_sq = Format::new(20, 16, false);
    let u = AnisoUnit::new(&cfg).unwrap();
    let (fx, _) = frag([4.0e5, 0.0], [0.0, 4.0e5], &cfg.interp.deriv);
    let mut sat = Saturations::default();
    assert_eq!(u.run_fixed(&fx, TEX, &mut sat).lod.level, TEX.levels - 1);
    cfg.lod.bias = 16.0;
    let u = AnisoUnit::new(&cfg).unwrap();
    let (fx, _) = frag([0.0, 0.0], [0.0, 0.0], &cfg.interp.deriv);
    assert_eq!(
        u.run_fixed(&fx, TEX, &mut sat).lod.level,
        0,
        "zero footprint stays at the bottom with bias +16"
    );
}

#[test]
fn case_20_edge_on_plane_1000_to_1_and_beyond() {
    for ratio in [1000.0, 1e5, 1e7] {
        for kind in [FilterKind::Footprint, FilterKind::Ext] {
            let ((nf, lf), (nr, lr)) =
                select(kind, [0.0, 2.0 * ratio / 1000.0], [2.0 / 1000.0, 0.0]);
            assert_eq!((nf, nr), (16, 16), "{kind:?} at {ratio}");
            // The minor axis is widened: λ comes from the major axis / 16, not from the minor.
            // (λ is read back through a bias of 4 and the clamp at level 10.)
            let want = (2.0 * ratio / 1000.0 / 16.0f64).log2().min(6.0);
            assert!(
                lf.is_finite()
                    && lr.is_finite()
                    && (lf - want).abs() < 0.01
                    && (lr - want).abs() < 1e-9,
                "{lf} {lr} {want}"
            );
        }
    }
}

/// Property sweep around the cases: fixed and float agree on N except within the rounding of
/// the boundary, and λ within the local bound when N agrees. Seeded.
#[test]
fn sweep_fixed_agrees_with_float() {
    let mut runner = crate::test_support::seeded_runner(7, 3000);
    let units: Vec<Vec<(AnisoUnit, Format)>> = [FilterKind::Footprint, FilterKind::Ext]
        .iter()
        .map(|&k| {
            ["vulkan-core", "vulkan-1.4", "d3d11", "wide"]
                .iter()
                .map(|n| unit(k, n))
                .collect()
        })
        .collect();
    runner
        .run(
            &(
                -200.0f64..200.0,
                -200.0f64..200.0,
                -20.0f64..20.0,
                -20.0f64..20.0,
                0usize..2,
                0usize..4,
            ),
            |(a, b, c, d, k, p)| {
                let (u, fmt) = &units[k][p];
                let (fx, fl) = frag([a, b], [c, d], fmt);
                let mut sat = Saturations::default();
                let x = u.to_f64(&u.run_fixed(&fx, TEX, &mut sat));
                let y = u.run_float(&fl, TEX);
                prop_assert!(x.probes >= 1 && x.probes <= 16 && x.lod.lambda.is_finite());
                if x.probes != y.probes {
                    prop_assert!(
                        u.count_flip_explained(&fl, TEX, x.probes, y.probes),
                        "N {} vs {} unexplained",
                        x.probes,
                        y.probes
                    );
                } else {
                    let (bl, bs) = u.local_bound(&fl, TEX);
                    prop_assert!(
                        (x.lod.lambda - y.lod.lambda).abs() <= bl,
                        "λ {} vs {} (bound {})",
                        x.lod.lambda,
                        y.lod.lambda,
                        bl
                    );
                    for i in 0..2 {
                        prop_assert!((x.half_step[i] - y.half_step[i]).abs() <= bs);
                    }
                }
                Ok(())
            },
        )
        .unwrap();
}

/// The power-of-two half step (a requantization) gives the rounded division's integers and
/// counts at every divisor, width relation, rounding and overflow mode.
#[test]
fn power_of_two_half_steps_are_the_rounded_division() {
    let mut runner = crate::test_support::seeded_runner(62, 3000);
    runner
        .run(
            &(
                any::<i64>(),
                0u32..64,
                0u32..16,
                0usize..3,
                any::<bool>(),
                2u32..30,
                0u32..50,
            ),
            |(m, sh, j, mode, wrap, ib, fb)| {
                let mut cfg = preset("d3d11").unwrap();
                cfg.filter.probe_step = crate::test_support::test_format(ib, fb, true, mode, wrap);
                let unit = AnisoUnit::new(&cfg).unwrap();
                let major = [m >> sh, -(m >> sh) / 3];
                let (mut a, mut b) = (Saturations::default(), Saturations::default());
                let div = 1i128 << j;
                prop_assert_eq!(
                    unit.half_step(major, div, &mut a),
                    unit.half_step_divided(major, div, &mut b)
                );
                prop_assert_eq!(a.get(Signal::LodProbeStep), b.get(Signal::LodProbeStep));
                Ok(())
            },
        )
        .unwrap();
}

/// The selection as it was before its i64 fast paths, the general path kept as the reference:
/// the texel derivatives, squares and determinant on i128 and the probe count by its loop.
fn run_fixed_general(
    u: &AnisoUnit,
    f: &FragmentUv<i64>,
    tex: TexDims,
    sat: &mut Saturations,
) -> AnisoOut<i64> {
    let lod = &u.lod;
    let [ux, vx, uy, vy] = lod.texel_derivs(f, tex, sat);
    let sx = lod.squared(ux * ux + vx * vx, sat);
    let sy = lod.squared(uy * uy + vy * vy, sat);
    let x_major = match (sx, sy) {
        (None, _) => true,
        (_, None) => false,
        (Some(a), Some(b)) => a >= b,
    };
    let (pmax2, pmin2) = if x_major { (sx, sy) } else { (sy, sx) };
    let det = lod.squared((ux * vy - uy * vx).abs(), sat);
    let probes = match pmax2 {
        None => u.max_probes,
        Some(0) => 1,
        Some(p) => {
            let p = p as i128;
            match u.minor {
                MinorAxis::Height => {
                    let d = det.map_or(i128::MAX / 128, |d| d as i128);
                    u.count(|n| n * d >= p)
                }
                MinorAxis::Shorter => {
                    let m = pmin2.map_or(i128::MAX / 8192, |m| m as i128);
                    u.count(|n| n * n * m >= p)
                }
            }
        }
    };
    let lambda = match lod.half_log2(pmax2) {
        Lambda::Value(l) => Lambda::Value(l - u.log2_count(probes)),
        other => other,
    };
    let lod_out = lod.finish(lambda, tex, sat);
    let major = if x_major {
        [f.dudx, f.dvdx]
    } else {
        [f.dudy, f.dvdy]
    };
    let half_step = u.half_step_divided(major, step_divisor(u.kind, probes), sat);
    AnisoOut {
        lod: lod_out,
        probes,
        half_step,
    }
}

/// The fast paths (i64 squares and determinant, the closed-form doubling count, the
/// power-of-two half step) give the general path's outputs and saturation counts bit for bit,
/// at every kind, minor-axis rule, probe cap, texel and squared-length format (widths,
/// roundings, wrap or saturate, a signed deriv_sq too) and texture size, with derivatives from
/// a fraction of a texel to far beyond 2^31 texel units (both sides of the i64 test).
#[test]
fn fast_selection_is_the_general_path() {
    let mut runner = crate::test_support::seeded_runner(63, 4000);
    let presets = ["vulkan-core", "vulkan-1.4", "d3d11", "wide"];
    let kinds = [
        FilterKind::Footprint,
        FilterKind::Ext,
        FilterKind::Trilinear,
    ];
    runner
        .run(
            &(
                (0usize..4, 0usize..3, any::<bool>(), 0u32..7, 1u32..65),
                (4u32..40, 0u32..40, 8u32..62, 0u32..40, any::<bool>()),
                (0usize..3, any::<bool>(), 0u32..64, 0u32..64),
                (any::<[i64; 4]>(), 0u32..64, 0u32..4, 0u32..4),
                (0u32..12, 1u32..3000),
            ),
            |(
                (pi, ki, shorter, cap_log, cap_any),
                (tib, tfb, sib, sfb, sq_signed),
                (mode, wrap, sh, spread),
                (raw, tweak, ax, bx),
                (size_log, odd),
            )| {
                let mut cfg = preset(presets[pi]).unwrap();
                cfg.filter.kind = kinds[ki];
                cfg.filter.minor_axis = Some(if shorter {
                    MinorAxis::Shorter
                } else {
                    MinorAxis::Height
                });
                cfg.filter.max_probes = if kinds[ki] == FilterKind::Footprint {
                    1 << cap_log
                } else {
                    cap_any
                };
                let t = crate::test_support::test_format;
                cfg.lod.deriv_texels = t(tib, tfb, true, mode, wrap);
                cfg.lod.deriv_sq = t(sib, sfb, sq_signed, 2 - mode, !wrap);
                let u = AnisoUnit::new(&cfg).unwrap();
                // Derivatives of several magnitudes; some equal or opposite (det = 0, ties).
                let mut d = raw.map(|x| x >> (sh + (spread & 7)).min(63));
                d[1] >>= spread / 8;
                d[3] >>= spread % 16;
                if tweak == 1 {
                    d[ax as usize] = d[bx as usize];
                } else if tweak == 2 {
                    d[ax as usize] = 0;
                }
                let f = FragmentUv {
                    u: 0,
                    v: 0,
                    dudx: d[0],
                    dvdx: d[1],
                    dudy: d[2],
                    dvdy: d[3],
                };
                for (width, height) in [(1u32 << size_log, 1u32 << size_log), (odd, 1 << size_log)]
                {
                    let tex = TexDims {
                        width,
                        height,
                        levels: size_log + 1,
                    };
                    let (mut a, mut b) = (Saturations::default(), Saturations::default());
                    let fast = u.run_fixed(&f, tex, &mut a);
                    let general = run_fixed_general(&u, &f, tex, &mut b);
                    prop_assert_eq!(fast, general, "{:?} {}x{}", d, width, height);
                    prop_assert_eq!(a, b);
                }
                Ok(())
            },
        )
        .unwrap();
}

/// The closed-form doubling count is the loop's at the boundaries d·2^k = p ± 1 and between,
/// for every cap (powers of two, and any cap for the non-footprint doubling kinds), with +∞
/// and zero determinants and the negative raws a wrapping signed deriv_sq can give.
#[test]
fn doubling_count_is_the_loop() {
    for kind in [FilterKind::Footprint, FilterKind::Trilinear] {
        for cap in 1..=64u32 {
            if kind == FilterKind::Footprint && !cap.is_power_of_two() {
                continue;
            }
            let mut cfg = preset("d3d11").unwrap();
            cfg.filter.kind = kind;
            cfg.filter.max_probes = cap;
            let u = AnisoUnit::new(&cfg).unwrap();
            let loop_count = |p: i64, det: Option<i64>| {
                let (p, d) = (p as i128, det.map_or(i128::MAX / 128, |d| d as i128));
                u.count(|n| n * d >= p)
            };
            let mut ds = vec![None, Some(0), Some(1), Some(2), Some(3), Some(-1), Some(-5)];
            ds.extend((0..63).flat_map(|b| [Some(1i64 << b), Some((1i64 << b) + 1)]));
            ds.push(Some(i64::MAX));
            for &det in &ds {
                let mut ps = vec![1i64, 2, 3, 0, -1, i64::MAX, i64::MIN];
                if let Some(d) = det.filter(|&d| d > 0) {
                    for k in 0..64u32 {
                        if let Some(x) = d.checked_mul(1i64 << k.min(62)) {
                            ps.extend([x - 1, x, x.saturating_add(1)]);
                        }
                    }
                }
                for p in ps.into_iter().filter(|&p| p != 0) {
                    assert_eq!(
                        u.doubling_height_count(p, det),
                        loop_count(p, det),
                        "{kind:?} cap {cap} p {p} det {det:?}"
                    );
                }
            }
        }
    }
}
