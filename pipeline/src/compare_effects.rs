//! The compare of the effect stages (see `compare.rs` for the method): for a shaded quad the
//! fixed chain, the float chain and the shadow (the float stage on the fixed stage's dequantized
//! inputs) run side by side for the local frame, the bump fetch, the perturbed normal and
//! reflection, the environment footprint, the environment fetch and the radiance.
//!
//! Local bounds (ours, from the roundings each stage makes; docs/effects.md):
//! - frame: every component is one exactly rounded normalisation of exactly interpolated
//!   attributes: 4 ulp of the vector format (n, view), and for the axes 4 ulp of the tangent
//!   format plus 4 vector ulp times the axis length (main direction: times 1 + 2/|m̂ × n̂|, the
//!   cross product's amplification of n's rounding near the poles); a differing pole fallback is
//!   a decision;
//! - bump and environment fetch: the shadow blends the fixed map's own texels with float
//!   weights at the fixed selection, so the difference is the weights' coordinate rounding
//!   (texel-coordinate ulp plus the probe position's uv rounding, in texels) times the spread of
//!   the texels read, plus the one final rounding;
//! - surface: n' is one exactly rounded normalisation (½ ulp per component) and r one rounding
//!   of an exact sum in which n' enters twice (|∂r/∂n'| ≤ 4): 8 vector ulp;
//! - environment footprint: (u, v) within twice the CORDIC unit's error bound plus one uv ulp;
//!   the major axis within eight CORDIC errors (quad differences of angles), 2^−8 of its
//!   magnitude (the Jacobian's quotients and the square roots) and two deriv ulp; the minor axis
//!   additionally within 2·√(2ε), ε the error of Σ's entries, because √(det Σ/λ1) is
//!   ill-conditioned for nearly rank-1 footprints; and both axes turn by up to 2ε/(λ1 − λ2),
//!   ill-conditioned for nearly isotropic ones;
//! - radiance: one rounding of exact products: 2 radiance ulp.

use texsim_models::config::FilterKind;
use texsim_models::fixed::{rounding_error_ulps, Format};
use texsim_models::signals::Saturations;
use texsim_models::stages::aniso::AnisoOut;
use texsim_models::stages::bump::{BumpMap, RoughnessMode};
use texsim_models::stages::envmap::{EnvIn, EnvMap};
use texsim_models::stages::fetch::{clamp_selection, footprint_texels_f64, Levels};
use texsim_models::stages::frame::{FrameUnit, LocalFrame, PrimGeom};
use texsim_models::stages::interp::FragmentUv;
use texsim_models::stages::lod::{LodOut, TexDims};
use texsim_models::stages::roughness::{blend_f64, Cov, RoughTexel};
use texsim_models::stages::sampler::{SampleWork, Wrap};
use texsim_models::stages::shade::{
    highlight_f64, radiance_f64, surface_f64, surface_unbumped_f64, Surface,
};

use crate::effects::{env_inputs, EffectMaps, PixelFixed, PixelFloat, ShadedPrim, Tee};
use crate::run::{dims_of, Stages};
use crate::scene::ShadingIn;

/// One shaded quad's values in the three evaluations, per pixel.
pub(crate) struct ShadedQuad {
    pub fixed: [PixelFixed; 4],
    pub float: [PixelFloat; 4],
    /// Local differences per pixel and signal: (difference, bound, saturated, flipped).
    pub locals: [Vec<(usize, f64, f64, bool, bool)>; 4],
    pub env_fx: Option<[FragmentUv<i64>; 4]>,
    pub env_fl: Option<[FragmentUv<f64>; 4]>,
    /// Selection flips (fixed vs float level or probe count) per pixel, bump and environment.
    pub flips: [bool; 4],
}

/// Signal indices into the compare report (after the colour chain's, names in compare.rs).
pub(crate) const S_FRAME_N: usize = 9;
pub(crate) const S_FRAME_T: usize = 10;
pub(crate) const S_BUMP_F: usize = 11;
pub(crate) const S_BUMP_K: usize = 12;
pub(crate) const S_REFLECT: usize = 13;
pub(crate) const S_ENV_UV: usize = 14;
pub(crate) const S_ENV_DERIV: usize = 15;
pub(crate) const S_ENV_COLOR: usize = 16;
pub(crate) const S_RADIANCE: usize = 17;
pub(crate) const S_HIGHLIGHT: usize = 18;

/// A selection in the filter the model uses (trilinear: one probe).
pub(crate) fn select_fixed(
    s: &Stages,
    f: &FragmentUv<i64>,
    dims: TexDims,
    sat: &mut Saturations,
) -> AnisoOut<i64> {
    match s.filter.kind {
        FilterKind::Trilinear => AnisoOut {
            lod: s.lod.run_fixed(f, dims, sat),
            probes: 1,
            half_step: [0, 0],
        },
        _ => s.aniso.run_fixed(f, dims, sat),
    }
}

pub(crate) fn select_f64(s: &Stages, f: &FragmentUv<f64>, dims: TexDims) -> AnisoOut<f64> {
    match s.filter.kind {
        FilterKind::Trilinear => AnisoOut {
            lod: s.lod.run_float(f, dims),
            probes: 1,
            half_step: [0.0, 0.0],
        },
        _ => s.aniso.run_float(f, dims),
    }
}

/// The fixed selection dequantized (levels and probe count kept).
pub(crate) fn sel_to_f64(s: &Stages, a: &AnisoOut<i64>) -> AnisoOut<f64> {
    match s.filter.kind {
        FilterKind::Trilinear => AnisoOut {
            lod: LodOut {
                lambda: s.lod.cfg.lambda.to_f64(a.lod.lambda),
                level: a.lod.level,
                frac: s.lod.cfg.lambda.to_f64(a.lod.frac),
            },
            probes: 1,
            half_step: [0.0, 0.0],
        },
        _ => {
            let mut d = s.aniso.to_f64(a);
            d.lod.level = a.lod.level;
            d.probes = a.probes;
            d
        }
    }
}

fn e(f: &Format) -> f64 {
    rounding_error_ulps(f.rounding).max(0.5) * f.ulp()
}

fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The weights' error in texels: the texel-coordinate rounding plus the probe position's uv
/// rounding scaled to the largest level read.
fn weight_error(s: &Stages, size: u32, probes: u32) -> f64 {
    let tc = &s.sampler.cfg.texel_coord;
    // Weight factors are truncated to WEIGHT_BITS, and blend_fixed keeps 24 bits of the total.
    let kept = (-(texsim_models::stages::fetch::WEIGHT_BITS as f64)).exp2() + 2f64.powi(-17);
    e(tc).max(0.0) + kept + e(&s.interp.cfg.uv) * size as f64 * (probes as f64 + 1.0) + 1e-9
}

/// The shadow of the bump fetch: the fixed map's texels, float weights, the fixed selection.
fn bump_shadow(
    s: &Stages,
    map: &BumpMap,
    wrap: Wrap,
    u: f64,
    v: f64,
    sel: &AnisoOut<f64>,
    scratch: &mut Vec<(f64, RoughTexel<f64>)>,
) -> (RoughTexel<f64>, f64, f64) {
    scratch.clear();
    let cfg = &map.cfg;
    let (mut lo, mut hi) = ([f64::MAX; 5], [f64::MIN; 5]);
    let sel = clamp_selection(sel, map.level_count());
    footprint_texels_f64(s.probe.kind, map, wrap, u, v, &sel, |l, x, y, w| {
        let level = &map.fixed[l as usize];
        let t = cfg.texel_to_f64(&level.texels[(y * level.width + x) as usize]);
        for (i, c) in [t.f[0], t.f[1], t.k.k11, t.k.k12, t.k.k22]
            .into_iter()
            .enumerate()
        {
            lo[i] = lo[i].min(c);
            hi[i] = hi[i].max(c);
        }
        scratch.push((w, t));
    });
    let mut t = blend_f64(scratch);
    if map.mode == RoughnessMode::Off {
        t.k = Cov::default();
    }
    let spread = |i: usize| if hi[i] >= lo[i] { hi[i] - lo[i] } else { 0.0 };
    let sf = spread(0).max(spread(1));
    let sk = spread(2).max(spread(3)).max(spread(4));
    let (w, _) = map.level_size(sel.lod.level);
    let ew = weight_error(s, w.max(map.level_size(sel.lod.level).1), sel.probes);
    let bound_f = 4.0 * ew * sf + 2.0 * e(&cfg.bump);
    let bound_k = 4.0 * ew * (sk + 4.0 * sf * sf) + 3.0 * e(&cfg.cov) + 2.0 * sf * e(&cfg.bump);
    (t, bound_f, bound_k)
}

/// The shadow of the environment fetch, and its bound.
fn env_shadow(s: &Stages, map: &EnvMap, u: f64, v: f64, sel: &AnisoOut<f64>) -> ([f64; 3], f64) {
    let sel = clamp_selection(sel, map.level_count());
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    let mut acc = [0.0; 3];
    footprint_texels_f64(
        s.probe.kind,
        map,
        texsim_models::stages::envmap::ENV_WRAP,
        u,
        v,
        &sel,
        |l, x, y, w| {
            let level = &map.fixed[l as usize];
            let t = level.texels[(y * level.width + x) as usize];
            for ch in 0..3 {
                let c = map.texel.to_f64(t[ch]);
                lo = lo.min(c);
                hi = hi.max(c);
                acc[ch] += w * c;
            }
        },
    );
    let (w, h) = map.level_size(sel.lod.level);
    let ew = weight_error(s, w.max(h), sel.probes);
    let spread = if hi >= lo { hi - lo } else { 0.0 };
    (acc, 4.0 * ew * spread + 2.0 * e(&map.texel))
}

/// Dequantize a fixed primitive geometry for the frame's shadow.
fn geom_to_f64(s: &Stages, g: &PrimGeom<i64>) -> PrimGeom<f64> {
    let fu = &s.effects.frame;
    let v3 = |f: &Format, a: [i64; 3]| a.map(|x| f.to_f64(x));
    let mut o = PrimGeom::<f64>::default();
    for k in 0..3 {
        o.normal[k] = v3(&fu.attr, g.normal[k]);
        o.to_eye[k] = v3(&fu.attr, g.to_eye[k]);
        o.dir_u[k] = v3(&fu.vector, g.dir_u[k]);
        o.dir_v[k] = v3(&fu.vector, g.dir_v[k]);
        o.len_u[k] = fu.tangent.to_f64(g.len_u[k]);
        o.len_v[k] = fu.tangent.to_f64(g.len_v[k]);
    }
    o
}

fn frame_to_f64(s: &Stages, f: &LocalFrame<i64>) -> LocalFrame<f64> {
    let fu = &s.effects.frame;
    LocalFrame {
        n: f.n.map(|x| fu.vector.to_f64(x)),
        t_u: f.t_u.map(|x| fu.tangent.to_f64(x)),
        t_v: f.t_v.map(|x| fu.tangent.to_f64(x)),
        view: f.view.map(|x| fu.vector.to_f64(x)),
        fallback: f.fallback,
    }
}

fn surface_to_f64(s: &Stages, x: &Surface<i64>) -> Surface<f64> {
    let c = &s.effects.cfg;
    Surface {
        normal: x.normal.map(|v| c.vector.to_f64(v)),
        r: x.r.map(|v| c.vector.to_f64(v)),
        dr_du: x.dr_du.map(|v| c.tangent.to_f64(v)),
        dr_dv: x.dr_dv.map(|v| c.tangent.to_f64(v)),
    }
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Run the effect chain of a quad in the three evaluations. `uv_fx`/`uv_fl` are the colour
/// interpolation's fragments (fixed and float); `sat` takes the fixed saturations.
#[allow(clippy::too_many_arguments)]
pub(crate) fn shaded_quad(
    s: &Stages,
    maps: &EffectMaps,
    material: usize,
    sh: &ShadingIn,
    prim: &(ShadedPrim<i64>, ShadedPrim<f64>),
    q: (u32, u32),
    looked_up: [bool; 4],
    uv_fx: &[FragmentUv<i64>; 4],
    uv_fl: &[FragmentUv<f64>; 4],
    sat: &mut Saturations,
    work: &mut SampleWork,
    scratch_i: &mut Vec<(u64, RoughTexel<i64>)>,
    scratch_f: &mut Vec<(f64, RoughTexel<f64>)>,
) -> ShadedQuad {
    let ef = &s.effects;
    let cfg = &ef.cfg;
    let (spx, spf) = prim;
    let mfix = &maps.materials[material];
    let chain = mfix.chain;
    let main = sh.main_direction.map(|x| x as f64);
    let threshold = ef.pole_threshold();
    let bary_fx = s.interp.run_fixed(&spx.bary, q.0, q.1, sat);
    let bary_fl = s.interp.run_float(&spf.bary, q.0, q.1);
    let geom_dq = geom_to_f64(s, &spx.geom);
    let mut out = ShadedQuad {
        fixed: [PixelFixed::default(); 4],
        float: [PixelFloat::default(); 4],
        locals: Default::default(),
        env_fx: None,
        env_fl: None,
        flips: [false; 4],
    };
    let ev = e(&cfg.vector);
    let et = e(&cfg.tangent);
    let mut bump_sat = [false; 4];
    for k in 0..4 {
        let before = sat.total();
        let (b1_fx, b2_fx) = (bary_fx[k].u, bary_fx[k].v);
        let b1 = s.interp.cfg.uv.to_f64(b1_fx);
        let b2 = s.interp.cfg.uv.to_f64(b2_fx);
        let loc = &mut out.locals[k];
        if !chain.bump {
            // The unbumped chain: the normal and the view vector only.
            let fr_fx = ef.frame.normal_view_fixed(&spx.geom, b1_fx, b2_fx, sat);
            let frame_sat = sat.total() > before;
            let fr_fl = FrameUnit::normal_view_f64(&spf.geom, bary_fl[k].u, bary_fl[k].v);
            let fr_sh = FrameUnit::normal_view_f64(&geom_dq, b1, b2);
            let fr_dq = frame_to_f64(s, &fr_fx);
            loc.push((
                S_FRAME_N,
                max_diff(&fr_dq.n, &fr_sh.n).max(max_diff(&fr_dq.view, &fr_sh.view)),
                4.0 * ev,
                frame_sat,
                false,
            ));
            let before = sat.total();
            let su_fx = ef.shade.surface_unbumped_fixed(&fr_fx, sat);
            let su_sat = sat.total() > before;
            let su_sh = surface_unbumped_f64(&fr_dq);
            let su_dq = surface_to_f64(s, &su_fx);
            let d_r = max_diff(&su_dq.r, &su_sh.r).max(max_diff(&su_dq.normal, &su_sh.normal));
            loc.push((S_REFLECT, d_r, 8.0 * ev, su_sat, false));
            out.fixed[k] = PixelFixed {
                frame: fr_fx,
                surface: su_fx,
                ..Default::default()
            };
            out.float[k] = PixelFloat {
                frame: fr_fl,
                surface: surface_unbumped_f64(&fr_fl),
                ..Default::default()
            };
            continue;
        }
        let (fr_fx, _) = ef.frame.run_fixed(
            sh.frame,
            mfix.main_direction,
            &spx.geom,
            bary_fx[k].u,
            bary_fx[k].v,
            sat,
        );
        let frame_sat = sat.total() > before;
        let fr_fl = FrameUnit::run_f64(
            sh.frame,
            main,
            &spf.geom,
            bary_fl[k].u,
            bary_fl[k].v,
            threshold,
        );
        let main_dq = mfix.main_direction.map(|x| cfg.vector.to_f64(x));
        let fr_sh = FrameUnit::run_f64(sh.frame, main_dq, &geom_dq, b1, b2, threshold);
        let fr_dq = frame_to_f64(s, &fr_fx);
        let flip = fr_sh.fallback != fr_fx.fallback;
        let tlen = norm3(&fr_sh.t_u).max(norm3(&fr_sh.t_v));
        // The main-direction axes amplify n's rounding by 1/|m̂ × n̂| near the poles.
        let amplify = if sh.frame == texsim_models::stages::frame::FrameKind::MainDirection {
            let m = main_dq;
            let ml = norm3(&m).max(1e-300);
            let c = texsim_models::stages::frame::cross(m.map(|x| x / ml), fr_sh.n);
            1.0 + 2.0 / norm3(&c).max(2f64.powi(-10))
        } else {
            1.0
        };
        loc.push((
            S_FRAME_N,
            max_diff(&fr_dq.n, &fr_sh.n).max(max_diff(&fr_dq.view, &fr_sh.view)),
            4.0 * ev,
            frame_sat,
            flip,
        ));
        let dt = max_diff(&fr_dq.t_u, &fr_sh.t_u).max(max_diff(&fr_dq.t_v, &fr_sh.t_v));
        loc.push((
            S_FRAME_T,
            dt,
            4.0 * et + 4.0 * ev * tlen * amplify,
            frame_sat,
            flip,
        ));

        // Bump fetch.
        let (bump_fx, bump_fl) = match sh.bump {
            Some(b) => {
                let map = &maps.bumps[b];
                let d = dims_of(map, map.level_count());
                let before = sat.total();
                let sel = select_fixed(s, &uv_fx[k], d, sat);
                let mut reads = SampleWork::default();
                let mut tee = Tee {
                    inner: &mut reads,
                    count: work,
                };
                let t_fx = map.fetch_fixed(
                    &s.probe,
                    sh.bump_wrap,
                    uv_fx[k].u,
                    uv_fx[k].v,
                    &sel,
                    sat,
                    &mut tee,
                    scratch_i,
                );
                bump_sat[k] = sat.total() > before;
                let sel_fl = select_f64(s, &uv_fl[k], d);
                out.flips[k] |= sel_fl.probes != sel.probes || sel_fl.lod.level != sel.lod.level;
                let t_fl = map.fetch_f64(
                    s.probe.kind,
                    sh.bump_wrap,
                    uv_fl[k].u,
                    uv_fl[k].v,
                    &sel_fl,
                    scratch_f,
                );
                let sel_dq = sel_to_f64(s, &sel);
                let u = s.interp.cfg.uv.to_f64(uv_fx[k].u);
                let v = s.interp.cfg.uv.to_f64(uv_fx[k].v);
                let (t_sh, bf, bk) = bump_shadow(s, map, sh.bump_wrap, u, v, &sel_dq, scratch_f);
                let t_dq = map.cfg.texel_to_f64(&t_fx);
                loc.push((S_BUMP_F, max_diff(&t_dq.f, &t_sh.f), bf, bump_sat[k], false));
                let kd = [t_dq.k.k11, t_dq.k.k12, t_dq.k.k22];
                let ks = [t_sh.k.k11, t_sh.k.k12, t_sh.k.k22];
                loc.push((S_BUMP_K, max_diff(&kd, &ks), bk, bump_sat[k], false));
                (t_fx, t_fl)
            }
            None => (RoughTexel::default(), RoughTexel::default()),
        };

        // Perturbed normal and reflection.
        let before = sat.total();
        let su_fx = ef.shade.surface_fixed(&fr_fx, bump_fx.f, sat);
        let su_sat = sat.total() > before;
        let su_fl = surface_f64(&fr_fl, bump_fl.f);
        let f_dq = [
            cfg.roughness.bump.to_f64(bump_fx.f[0]),
            cfg.roughness.bump.to_f64(bump_fx.f[1]),
        ];
        let su_sh = surface_f64(&fr_dq, f_dq);
        let su_dq = surface_to_f64(s, &su_fx);
        let d_r = max_diff(&su_dq.r, &su_sh.r).max(max_diff(&su_dq.normal, &su_sh.normal));
        loc.push((S_REFLECT, d_r, 8.0 * ev, su_sat, false));
        out.fixed[k] = PixelFixed {
            frame: fr_fx,
            bump: bump_fx,
            surface: su_fx,
        };
        out.float[k] = PixelFloat {
            frame: fr_fl,
            bump: bump_fl,
            surface: su_fl,
        };
    }

    // Environment footprint (per quad).
    if maps.env.is_some() {
        let before = sat.total();
        let ins_fx = env_inputs(&out.fixed.map(|p| p.surface), out.fixed.map(|p| p.bump.k));
        let env_fx = if chain.bump {
            ef.env.quad_fixed::<true>(&ins_fx, looked_up, sat)
        } else {
            ef.env.quad_fixed::<false>(&ins_fx, looked_up, sat)
        };
        let env_sat = sat.total() > before;
        let env_fl = ef.env.quad_f64(
            &env_inputs(&out.float.map(|p| p.surface), out.float.map(|p| p.bump.k)),
            chain.bump,
            looked_up,
        );
        let ins_dq: [EnvIn<f64>; 4] = [0, 1, 2, 3].map(|k| {
            let sd = surface_to_f64(s, &out.fixed[k].surface);
            EnvIn {
                r: sd.r,
                a: sd.dr_du,
                b: sd.dr_dv,
                k: cfg.roughness.cov_to_f64(&out.fixed[k].bump.k),
            }
        });
        let env_sh = ef.env.quad_f64(&ins_dq, chain.bump, looked_up);
        let ea = ef.env.cordic.max_error_turns();
        let uvf = &s.interp.cfg.uv;
        let df = &s.interp.cfg.deriv;
        // The footprints of the pixels looked up (the covered ones).
        for k in (0..4).filter(|&k| looked_up[k]) {
            let dq = s.interp.to_f64(&env_fx[k]);
            let sh_ = &env_sh[k];
            let mut du = (dq.u - sh_.u).abs();
            du = du.min((1.0 - du).abs()); // u is modular
            let d_uv = du.max((dq.v - sh_.v).abs());
            out.locals[k].push((S_ENV_UV, d_uv, 2.0 * ea + 2.0 * e(uvf), env_sat, false));
            let a = [dq.dudx, dq.dvdx, dq.dudy, dq.dvdy];
            let b = [sh_.dudx, sh_.dvdx, sh_.dudy, sh_.dvdy];
            let mag = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            // The eigen-axes' signs are a convention: compare the axes up to sign.
            let d_ax = max_diff(&a[..2], &b[..2]).min(max_diff(&a[..2], &[-b[0], -b[1]]));
            let d_mi = max_diff(&a[2..], &b[2..]).min(max_diff(&a[2..], &[-b[2], -b[3]]));
            let bound = 8.0 * ea + (2f64).powi(-8) * mag + 2.0 * e(df);
            // The minor axis is √λ2 with λ2 = det Σ/λ1: an absolute error ε of Σ's entries moves
            // it by up to √(2ε) when the footprint is nearly rank 1 (ill-conditioned).
            let eps_sigma = 4.0 * mag * (2.0 * ea + e(uvf)) + 2.0 * e(&cfg.footprint);
            let bound_minor = bound + 2.0 * (2.0 * eps_sigma).sqrt();
            // The axes' direction moves by ε/(λ1 − λ2): ill-conditioned when nearly isotropic.
            let (l1, l2) = (b[0] * b[0] + b[1] * b[1], b[2] * b[2] + b[3] * b[3]);
            let turn = (2.0 * eps_sigma / (l1 - l2).max(1e-300)).min(2.0);
            let bound = bound + l1.sqrt() * turn;
            let bound_minor = bound_minor + l2.sqrt() * turn;
            // Near-degenerate footprints (λ1 ≈ λ2) choose their axes freely: a decision.
            let iso = {
                let l1 = b[0].hypot(b[1]);
                let l2 = b[2].hypot(b[3]);
                l1 > 0.0 && (l1 - l2).abs() <= 2f64.powi(-6) * l1
            };
            out.locals[k].push((S_ENV_DERIV, d_ax, bound, env_sat, iso));
            out.locals[k].push((S_ENV_DERIV, d_mi, bound_minor, env_sat, iso));
        }
        out.env_fx = Some(env_fx);
        out.env_fl = Some(env_fl);
    }
    out
}

/// The environment fetch and the radiance of one covered pixel; returns the fixed radiance, the
/// float radiance, and appends its local comparisons to `locals`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn shaded_pixel(
    s: &Stages,
    maps: &EffectMaps,
    material: usize,
    sh: &ShadingIn,
    quad: &mut ShadedQuad,
    k: usize,
    color_fx: &[i64; 4],
    color_fl: &[f64; 4],
    sat: &mut Saturations,
    work: &mut SampleWork,
) -> ([i64; 3], [f64; 3], [i64; 3], [f64; 3], i64, f64) {
    let ef = &s.effects;
    let cfg = &ef.cfg;
    let mfix = &maps.materials[material];
    let (env_fx, env_fl, env_sh_in) = match (&maps.env, &quad.env_fx, &quad.env_fl) {
        (Some(map), Some(ufx), Some(ufl)) => {
            let d = dims_of(map, map.level_count());
            let before = sat.total();
            let sel = select_fixed(s, &ufx[k], d, sat);
            let mut reads = SampleWork::default();
            let mut tee = Tee {
                inner: &mut reads,
                count: work,
            };
            let e_fx = map.fetch_fixed(&s.probe, ufx[k].u, ufx[k].v, &sel, sat, &mut tee);
            let fsat = sat.total() > before;
            let sel_fl = select_f64(s, &ufl[k], d);
            quad.flips[k] |= sel_fl.probes != sel.probes || sel_fl.lod.level != sel.lod.level;
            let e_fl = map.fetch_f64(s.probe.kind, ufl[k].u, ufl[k].v, &sel_fl);
            let sel_dq = sel_to_f64(s, &sel);
            let u = s.interp.cfg.uv.to_f64(ufx[k].u);
            let v = s.interp.cfg.uv.to_f64(ufx[k].v);
            let (e_sh, b) = env_shadow(s, map, u, v, &sel_dq);
            let e_dq = e_fx.map(|x| map.texel.to_f64(x));
            quad.locals[k].push((S_ENV_COLOR, max_diff(&e_dq, &e_sh), b, fsat, false));
            (e_fx, e_fl, e_dq)
        }
        _ => ([0; 3], [0.0; 3], [0.0; 3]),
    };
    let before = sat.total();
    let has_hl = sh.lighting.has_highlight();
    let px = &quad.fixed[k];
    let h_fx = if has_hl {
        ef.shade.highlight_fixed(
            &ef.frame,
            &px.surface,
            &px.frame,
            &px.bump.k,
            &mfix.lighting,
            sat,
        )
    } else {
        0
    };
    let hsat = sat.total() > before;
    let before = sat.total();
    let l_fx = ef.shade.radiance_fixed(
        &quad.fixed[k].surface,
        &mfix.lighting,
        color_fx,
        &env_fx,
        &cfg.env_texel,
        h_fx,
        sat,
    );
    let rsat = sat.total() > before;
    let pf = &quad.float[k];
    let h_fl = if has_hl {
        highlight_f64(
            &pf.surface,
            &pf.frame,
            &pf.bump.k,
            &sh.lighting,
            cfg.roughness_mode,
        )
    } else {
        0.0
    };
    let l_fl = radiance_f64(
        &quad.float[k].surface,
        &sh.lighting,
        color_fl,
        &env_fl,
        h_fl,
    );
    // Shadow: the float radiance of the fixed inputs (the fixed lighting constants dequantized).
    let sd = surface_to_f64(s, &quad.fixed[k].surface);
    let rf = &cfg.radiance;
    let lt = texsim_models::stages::shade::Lighting {
        ambient: mfix.lighting.ambient.map(|x| rf.to_f64(x) as f32),
        light: mfix.lighting.light.map(|x| rf.to_f64(x) as f32),
        light_dir: mfix.lighting.light_dir.map(|x| cfg.vector.to_f64(x) as f32),
        reflectance: mfix.lighting.reflectance.map(|x| rf.to_f64(x) as f32),
        specular: mfix.lighting.specular.map(|x| rf.to_f64(x) as f32),
        shininess: mfix.lighting.shininess,
    };
    let ho = &cfg.shading.out;
    let h_dq = ho.to_f64(h_fx);
    if has_hl {
        // The highlight's shadow: the float highlight of the fixed surface, frame and K.
        let fd = frame_to_f64(s, &px.frame);
        let kd = cfg.roughness.cov_to_f64(&px.bump.k);
        let h_sh = highlight_f64(&sd, &fd, &kd, &lt, cfg.roughness_mode);
        // cos α, d and K_o are each one rounding; the power amplifies a relative error by s/2
        // and rounds once per multiply; the energy factor one more.
        let sh_ = mfix.lighting.shininess as f64;
        let bound = (sh_ + 8.0) * e(ho)
            + 4.0 * sh_ * e(&cfg.shading.cos)
            + 4.0 * sh_ * sh_ * e(&cfg.roughness.cov)
            + 16.0 * sh_ * e(&cfg.vector);
        quad.locals[k].push((S_HIGHLIGHT, (h_dq - h_sh).abs(), bound, hsat, false));
    }
    let c_dq = color_fx.map(|x| s.sampler.cfg.color.to_f64(x));
    let l_sh = radiance_f64(&sd, &lt, &c_dq, &env_sh_in, h_dq);
    let l_dq = l_fx.map(|x| rf.to_f64(x));
    // The f32 round trip of the dequantized constants costs up to 2^−24 relative.
    let mag = l_sh.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    quad.locals[k].push((
        S_RADIANCE,
        max_diff(&l_dq, &l_sh),
        2.0 * e(rf) + 1e-6 * mag,
        rsat,
        false,
    ));
    (l_fx, l_fl, env_fx, env_fl, h_fx, h_fl)
}
