//! The orthonormal main-direction frame for bump mapping (math.md, "Local frames", system 3):
//! e1 = (m × n̂)/|m × n̂| (east-west), e2 = n̂ × e1 (south-north), so (e1, e2, n̂) is right-handed
//! and orthonormal. At the poles (|m̂ × n̂|² below a threshold) no continuous frame exists: the
//! frame falls back to the branchless orthonormal basis of Duff et al. 2017 ("Building an
//! Orthonormal Basis, Revisited") and the fallback is counted. Float reference only (no fixed
//! kernel yet).

use super::words::Fields;
use super::Fx;
use crate::cost::{bits, Datapath, Op};
use serde::{Deserialize, Serialize};

use crate::config::EffectsConfig;
use crate::fixed::{from_f32, Format, Quantizer, WideQuantizer};
use crate::signals::{Saturations, Signal};
use crate::units::sqrt::isqrt;
use crate::units::vector::{self, IVec3};
use crate::units::{Divider, Normalizer};

use super::interp::FragmentUv;
use super::sampler::Work;
use super::{max_diff, norm3, Checks, Evaluated, Io, Num, Same, Scratch, Stage};

/// A tangent frame: e1, e2 tangent, n the unit normal; e1 × e2 = n.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub e1: [f64; 3],
    pub e2: [f64; 3],
    pub n: [f64; 3],
    pub fallback: bool,
}

/// How many fragments built a frame and how many fell back at a pole.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FrameStats {
    pub fragments: u64,
    pub fallbacks: u64,
}

/// The pole threshold on |m̂ × n̂|² (a sine² of the angle between m and n).
pub const DEFAULT_POLE_THRESHOLD: f64 = 1e-8;

#[inline]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// a/|a|, or None for a zero or non-finite vector.
#[inline]
fn normalize(a: [f64; 3]) -> Option<[f64; 3]> {
    let l2 = dot(a, a);
    if !(l2 > 0.0) || !l2.is_finite() {
        return None;
    }
    let inv = 1.0 / l2.sqrt();
    Some(a.map(|x| x * inv))
}

/// Duff et al. 2017: an orthonormal (b1, b2) with b1 × b2 = n for unit n, branchless apart from
/// the sign.
pub fn duff_basis(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let sign = 1.0f64.copysign(n[2]);
    let a = -1.0 / (sign + n[2]);
    let b = n[0] * n[1] * a;
    (
        [1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]],
        [b, sign + n[1] * n[1] * a, -n[1]],
    )
}

/// The main-direction frame of normal `n` (any length) for main direction `m` (any length).
/// A zero or non-finite n uses n̂ = (0, 0, 1); a zero m or |m̂ × n̂|² < `threshold` falls back to
/// [`duff_basis`]. Always finite and orthonormal; fallbacks are counted in `stats`.
pub fn main_frame_f64(n: [f64; 3], m: [f64; 3], threshold: f64, stats: &mut FrameStats) -> Frame {
    stats.fragments += 1;
    let nn = normalize(n);
    let n_hat = nn.unwrap_or([0.0, 0.0, 1.0]);
    let c = normalize(m).map(|mh| cross(mh, n_hat));
    match c {
        Some(c) if nn.is_some() && dot(c, c) >= threshold => {
            // |c|² ≥ threshold > 0 guarantees a finite normalisation.
            let e1 = normalize(c).unwrap_or([1.0, 0.0, 0.0]);
            let e2 = cross(n_hat, e1);
            Frame {
                e1,
                e2,
                n: n_hat,
                fallback: false,
            }
        }
        _ => {
            stats.fallbacks += 1;
            let (e1, e2) = duff_basis(n_hat);
            Frame {
                e1,
                e2,
                n: n_hat,
                fallback: true,
            }
        }
    }
}

/// The perturbed normal n' = n̂ + f_u·e1 + f_v·e2 (unnormalised).
pub fn perturb(frame: &Frame, f: [f64; 2]) -> [f64; 3] {
    [0, 1, 2].map(|i| frame.n[i] + f[0] * frame.e1[i] + f[1] * frame.e2[i])
}

/// Which local frame a material uses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FrameKind {
    /// Natural system, directions and lengths interpolated separately.
    #[default]
    Natural,
    /// Natural system with unit axes.
    NaturalNormalized,
    /// Orthonormal system around a main direction (e.g. a globe's axis).
    MainDirection,
}

/// The shading geometry of one vertex, in world space (so that the environment map and the
/// light are world-fixed): normal, natural tangent axes, and the vector from the vertex to the
/// eye (affine over a triangle, so its interpolation is exact).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct VertexGeom {
    pub normal: [f32; 3],
    pub tangent_u: [f32; 3],
    pub tangent_v: [f32; 3],
    pub to_eye: [f32; 3],
}

impl VertexGeom {
    /// Its fields in a test vector word (the trace's binary32 numbers), named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        f.binary32s(format_args!("{p}normal"), &mut self.normal);
        f.binary32s(format_args!("{p}tangent_u"), &mut self.tangent_u);
        f.binary32s(format_args!("{p}tangent_v"), &mut self.tangent_v);
        f.binary32s(format_args!("{p}to_eye"), &mut self.to_eye);
    }
}

/// What the frame stage gives the shading: unit normal, tangent axes, unit view vector.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LocalFrame<T> {
    pub n: [T; 3],
    pub t_u: [T; 3],
    pub t_v: [T; 3],
    pub view: [T; 3],
    pub fallback: bool,
}

impl LocalFrame<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        f.nums(format_args!("{p}n"), "effects.vector", &mut self.n);
        f.nums(format_args!("{p}t_u"), "effects.tangent", &mut self.t_u);
        f.nums(format_args!("{p}t_v"), "effects.tangent", &mut self.t_v);
        f.nums(format_args!("{p}view"), "effects.vector", &mut self.view);
        f.flag(format_args!("{p}fallback"), &mut self.fallback);
    }
}

/// A primitive's vertex geometry prepared by the frame unit's per-primitive part: attributes at
/// the attr format, the natural axes split into unit directions and lengths.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PrimGeom<T> {
    pub normal: [[T; 3]; 3],
    pub to_eye: [[T; 3]; 3],
    pub dir_u: [[T; 3]; 3],
    pub dir_v: [[T; 3]; 3],
    pub len_u: [T; 3],
    pub len_v: [T; 3],
}

impl PrimGeom<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        for i in 0..3 {
            f.nums(
                format_args!("{p}v{i}.normal"),
                "effects.attr",
                &mut self.normal[i],
            );
            f.nums(
                format_args!("{p}v{i}.to_eye"),
                "effects.attr",
                &mut self.to_eye[i],
            );
            f.nums(
                format_args!("{p}v{i}.dir_u"),
                "effects.vector",
                &mut self.dir_u[i],
            );
            f.nums(
                format_args!("{p}v{i}.dir_v"),
                "effects.vector",
                &mut self.dir_v[i],
            );
        }
        f.nums(format_args!("{p}len_u"), "effects.tangent", &mut self.len_u);
        f.nums(format_args!("{p}len_v"), "effects.tangent", &mut self.len_v);
    }
}

/// The per-primitive part of the frame unit: the vertex attributes quantised once, the natural
/// axes split into unit directions and lengths.
#[derive(Clone, Debug)]
pub struct GeomUnit {
    pub attr: Format,
    pub vector: Format,
    pub tangent: Format,
    /// The normaliser of the axes' directions (`effects.normalize`).
    pub norm: Normalizer,
}

impl GeomUnit {
    pub fn new(e: &EffectsConfig) -> Self {
        GeomUnit {
            attr: e.attr,
            vector: e.vector,
            tangent: e.tangent,
            norm: Normalizer::of(&e.normalize),
        }
    }

    /// Per primitive: quantise the vertex attributes and split the axes.
    pub fn prepare_fixed(&self, v: &[VertexGeom; 3], sat: &mut Saturations) -> PrimGeom<i64> {
        let mut g = PrimGeom::default();
        let fa = self.attr.frac_bits;
        for i in 0..3 {
            let q = |x: [f32; 3], sat: &mut Saturations| {
                x.map(|c| from_f32(&self.attr, c, sat.slot(Signal::GeomAttr)))
            };
            g.normal[i] = q(v[i].normal, sat);
            g.to_eye[i] = q(v[i].to_eye, sat);
            let tu = q(v[i].tangent_u, sat);
            let tv = q(v[i].tangent_v, sat);
            let split = |t: IVec3, sat: &mut Saturations| -> (IVec3, i64) {
                let wide = t.map(|x| x as i128);
                let dir = self
                    .norm
                    .normalize(wide, &self.vector, sat.slot(Signal::FrameVector))
                    .unwrap_or([0; 3]);
                let len2 = vector::dot(t, t).max(0) as u128; // frac 2·fa
                let len = self.tangent.requantize(
                    isqrt(len2) as i128,
                    fa,
                    sat.slot(Signal::FrameTangent),
                );
                (dir, len)
            };
            (g.dir_u[i], g.len_u[i]) = split(tu, sat);
            (g.dir_v[i], g.len_v[i]) = split(tv, sat);
        }
        g
    }

    /// Float twin of the per-primitive preparation.
    pub fn prepare_f64(v: &[VertexGeom; 3]) -> PrimGeom<f64> {
        let mut g = PrimGeom::default();
        for i in 0..3 {
            let d = |x: [f32; 3]| x.map(|c| c as f64);
            g.normal[i] = d(v[i].normal);
            g.to_eye[i] = d(v[i].to_eye);
            let split = |t: [f64; 3]| {
                let l = dot(t, t).sqrt();
                (normalize(t).unwrap_or([0.0; 3]), l)
            };
            (g.dir_u[i], g.len_u[i]) = split(d(v[i].tangent_u));
            (g.dir_v[i], g.len_v[i]) = split(d(v[i].tangent_v));
        }
        g
    }

    /// Dequantize a prepared geometry.
    pub fn to_f64(&self, g: &PrimGeom<i64>) -> PrimGeom<f64> {
        let v3 = |f: &Format, a: [i64; 3]| a.map(|x| f.to_f64(x));
        let mut o = PrimGeom::<f64>::default();
        for k in 0..3 {
            o.normal[k] = v3(&self.attr, g.normal[k]);
            o.to_eye[k] = v3(&self.attr, g.to_eye[k]);
            o.dir_u[k] = v3(&self.vector, g.dir_u[k]);
            o.dir_v[k] = v3(&self.vector, g.dir_v[k]);
            o.len_u[k] = self.tangent.to_f64(g.len_u[k]);
            o.len_v[k] = self.tangent.to_f64(g.len_v[k]);
        }
        o
    }
}

/// The built local-frame unit.
#[derive(Clone, Debug)]
pub struct FrameUnit {
    pub attr: Format,
    pub vector: Format,
    pub tangent: Format,
    /// Barycentric weights' format (the interpolation unit's uv format).
    pub bary: Format,
    /// 2^bary.frac_bits (validated ≤ 62): a multiply instead of a 128-bit shift.
    bary_one: i64,
    pub pole_threshold_raw: i64,
    /// The normaliser (`effects.normalize`) and the divider of the pole fallback
    /// (`effects.divide`).
    pub norm: Normalizer,
    pub div: Divider,
    /// A natural axis, unit direction × interpolated length (frac vector + tangent + bary),
    /// into the tangent format.
    axis_out: WideQuantizer,
    /// A unit vector (frac vector) into the tangent format.
    unit_to_tangent: Quantizer,
    /// A product of two unit vectors (frac 2·vector) into the vector format.
    cross_out: WideQuantizer,
}

impl FrameUnit {
    pub fn new(e: &EffectsConfig, bary: Format) -> Self {
        let fv = e.vector.frac_bits;
        FrameUnit {
            axis_out: WideQuantizer::new(fv + e.tangent.frac_bits + bary.frac_bits, e.tangent, 127),
            unit_to_tangent: Quantizer::new(fv, e.tangent),
            cross_out: WideQuantizer::new(2 * fv, e.vector, 127).narrow_when_fits(),
            attr: e.attr,
            vector: e.vector,
            tangent: e.tangent,
            bary,
            bary_one: 1i64 << bary.frac_bits.min(62),
            pole_threshold_raw: e.pole_threshold_raw,
            norm: Normalizer::of(&e.normalize),
            div: Divider::of(&e.divide),
        }
    }

    /// Barycentric interpolation of one scalar given at `frac`, result at `frac` + bary frac.
    #[inline]
    fn lerp3(&self, a: [i64; 3], b1: i64, b2: i64) -> i128 {
        let base = a[0] as i128 * self.bary_one as i128; // a0·2^(bary frac)
                                                         // Vertex differences that fit an i64 make each product one 64 × 64-bit multiply.
        match (a[1].checked_sub(a[0]), a[2].checked_sub(a[0])) {
            (Some(d1), Some(d2)) => base + b1 as i128 * d1 as i128 + b2 as i128 * d2 as i128,
            _ => {
                base + b1 as i128 * (a[1] as i128 - a[0] as i128)
                    + b2 as i128 * (a[2] as i128 - a[0] as i128)
            }
        }
    }

    #[inline]
    fn lerp_vec(&self, a: &[[i64; 3]; 3], b1: i64, b2: i64) -> [i128; 3] {
        let mut out = [0i128; 3];
        for (c, o) in out.iter_mut().enumerate() {
            *o = self.lerp3([a[0][c], a[1][c], a[2][c]], b1, b2);
        }
        out
    }

    /// The unit normal and view vector alone, for a chain without a bump map (no tangent axes:
    /// t_u = t_v = 0, no fallback).
    pub fn normal_view_fixed(
        &self,
        g: &PrimGeom<i64>,
        b1: i64,
        b2: i64,
        sat: &mut Saturations,
    ) -> LocalFrame<i64> {
        let vf = &self.vector;
        let up = [0, 0, vf.one_raw() as i64];
        let n = self
            .norm
            .normalize(
                self.lerp_vec(&g.normal, b1, b2),
                vf,
                sat.slot(Signal::FrameVector),
            )
            .unwrap_or(up);
        let e = self.lerp_vec(&g.to_eye, b1, b2);
        let view = self
            .norm
            .normalize(e, vf, sat.slot(Signal::FrameVector))
            .unwrap_or(up);
        LocalFrame {
            n,
            view,
            ..Default::default()
        }
    }

    /// Per fragment, from the barycentrics (b1, b2) at the bary format: the normal, the view
    /// vector and the tangent axes of `kind`.
    pub fn run_fixed(
        &self,
        kind: FrameKind,
        main: IVec3,
        g: &PrimGeom<i64>,
        b1: i64,
        b2: i64,
        sat: &mut Saturations,
    ) -> (LocalFrame<i64>, bool) {
        let LocalFrame { n, view, .. } = self.normal_view_fixed(g, b1, b2, sat);
        let vf = &self.vector;
        let fv = vf.frac_bits;
        let mut fallback = false;
        let (t_u, t_v) = match kind {
            FrameKind::Natural | FrameKind::NaturalNormalized => {
                let axis = |dir: &[[i64; 3]; 3], len: [i64; 3], sat: &mut Saturations| -> IVec3 {
                    let d = self
                        .norm
                        .normalize(
                            self.lerp_vec(dir, b1, b2),
                            vf,
                            sat.slot(Signal::FrameVector),
                        )
                        .unwrap_or([0; 3]);
                    if kind == FrameKind::NaturalNormalized {
                        return d.map(|x| {
                            self.unit_to_tangent
                                .apply(x, sat.slot(Signal::FrameTangent))
                        });
                    }
                    let l = self.lerp3(len, b1, b2); // frac ft + fb
                    d.map(|x| {
                        self.axis_out
                            .apply(x as i128 * l, sat.slot(Signal::FrameTangent))
                    })
                };
                (axis(&g.dir_u, g.len_u, sat), axis(&g.dir_v, g.len_v, sat))
            }
            FrameKind::MainDirection => {
                let c = vector::cross(main, n); // frac 2·fv (main at vector format)
                let c2 = c.iter().map(|x| (x >> fv) * (x >> fv)).sum::<i128>(); // ≈ frac 2·fv
                let e1 = if c2 >= self.pole_threshold_raw as i128 {
                    self.norm.normalize(c, vf, sat.slot(Signal::FrameVector))
                } else {
                    None
                };
                let (e1, e2) = match e1 {
                    Some(e1) => {
                        let e2 = vector::cross(n, e1)
                            .map(|x| self.cross_out.apply(x, sat.slot(Signal::FrameVector)));
                        (e1, e2)
                    }
                    None => {
                        fallback = true;
                        self.duff_fixed(n, sat)
                    }
                };
                let t = |e: IVec3, sat: &mut Saturations| {
                    e.map(|x| {
                        self.unit_to_tangent
                            .apply(x, sat.slot(Signal::FrameTangent))
                    })
                };
                (t(e1, sat), t(e2, sat))
            }
        };
        (
            LocalFrame {
                n,
                t_u,
                t_v,
                view,
                fallback,
            },
            fallback,
        )
    }

    /// Duff et al.'s basis in fixed point: a = −1/(s + n_z) = −s/(1 + |n_z|), one division.
    pub(crate) fn duff_fixed(&self, n: IVec3, sat: &mut Saturations) -> (IVec3, IVec3) {
        let vf = &self.vector;
        let f = vf.frac_bits;
        let one = 1i128 << f;
        let s: i128 = if n[2] < 0 { -1 } else { 1 };
        // a = −1/(s + n_z) = −s/(1 + |n_z|): a positive divisor ≥ 1.
        let a = self
            .div
            .div_round(-s * (one << f), one + (n[2] as i128).abs(), vf.rounding); // frac f
        let (nx, ny) = (n[0] as i128, n[1] as i128);
        let b = (nx * ny * a) >> (2 * f); // frac f (truncated: b only feeds two components)
        let q = |x: i128, sat: &mut Saturations| vf.fit(x, sat.slot(Signal::FrameVector));
        let e1 = [
            q(one + ((s * nx * nx * a) >> (2 * f)), sat),
            q(s * b, sat),
            q(-s * nx, sat),
        ];
        let e2 = [
            q(b, sat),
            q(s * one + ((ny * ny * a) >> (2 * f)), sat),
            q(-ny, sat),
        ];
        (e1, e2)
    }

    /// Float twin of [`FrameUnit::normal_view_fixed`].
    pub fn normal_view_f64(g: &PrimGeom<f64>, b1: f64, b2: f64) -> LocalFrame<f64> {
        let l3 = |a: [f64; 3]| a[0] + b1 * (a[1] - a[0]) + b2 * (a[2] - a[0]);
        let lv = |a: &[[f64; 3]; 3]| [0, 1, 2].map(|c| l3([a[0][c], a[1][c], a[2][c]]));
        let up = [0.0, 0.0, 1.0];
        LocalFrame {
            n: normalize(lv(&g.normal)).unwrap_or(up),
            view: normalize(lv(&g.to_eye)).unwrap_or(up),
            ..Default::default()
        }
    }

    pub fn run_f64(
        kind: FrameKind,
        main: [f64; 3],
        g: &PrimGeom<f64>,
        b1: f64,
        b2: f64,
        pole_threshold: f64,
    ) -> LocalFrame<f64> {
        let l3 = |a: [f64; 3]| a[0] + b1 * (a[1] - a[0]) + b2 * (a[2] - a[0]);
        let lv = |a: &[[f64; 3]; 3]| [0, 1, 2].map(|c| l3([a[0][c], a[1][c], a[2][c]]));
        let LocalFrame { n, view, .. } = Self::normal_view_f64(g, b1, b2);
        let (t_u, t_v, fallback) = match kind {
            FrameKind::Natural | FrameKind::NaturalNormalized => {
                let axis = |dir: &[[f64; 3]; 3], len: [f64; 3]| {
                    let d = normalize(lv(dir)).unwrap_or([0.0; 3]);
                    let l = if kind == FrameKind::Natural {
                        l3(len)
                    } else {
                        1.0
                    };
                    d.map(|x| x * l)
                };
                (axis(&g.dir_u, g.len_u), axis(&g.dir_v, g.len_v), false)
            }
            FrameKind::MainDirection => {
                let mut st = FrameStats::default();
                let f = main_frame_f64(n, main, pole_threshold, &mut st);
                (f.e1, f.e2, f.fallback)
            }
        };
        LocalFrame {
            n,
            t_u,
            t_v,
            view,
            fallback,
        }
    }
}

/// The vertex geometry of a shaded primitive, prepared once per primitive. Its values are
/// compared through the frames built from them.
impl GeomUnit {
    /// Per primitive: the 12 attribute components of each vertex from float, and each
    /// tangent axis split into a unit direction (a normaliser) and a length (a dot product and
    /// an integer square root).
    pub fn datapath(e: &EffectsConfig, dp: &mut Datapath) {
        let a = bits(&e.attr);
        dp.add("attributes from float", Op::Shift { bits: a, range: a }, 36)
            .round("attributes", &e.attr, 36);
        dp.within("axis direction", 6, |dp| {
            vector::normalize_datapath(dp, a, &e.vector, &e.normalize)
        });
        dp.within("axis length", 6, |dp| {
            vector::dot_datapath(dp, a, a);
            dp.add(
                "√",
                Op::Recurrence {
                    digits: a + 1,
                    bits: 2 * a + 2,
                },
                1,
            )
            .round("length", &e.tangent, 1);
        });
    }
}

impl FrameUnit {
    /// Per fragment: the 14 attribute components interpolated with the barycentric weights
    /// (`uv` their format), the normal and view vectors normalised; with a bump map the main
    /// direction frame: m × n̂, the pole test, e1 normalised, n̂ × e1, the fallback basis and its
    /// select.
    pub fn datapath(e: &EffectsConfig, uv: &Format, dp: &mut Datapath) {
        let (a, v) = (bits(&e.attr), bits(&e.vector));
        dp.mul("barycentric products", a, bits(uv), 28)
            .adder("barycentric sums", a + bits(uv) + 1, 28)
            .round("attributes at the pixel", &e.attr, 14);
        dp.within("normalise n, v", 2, |dp| {
            vector::normalize_datapath(dp, a, &e.vector, &e.normalize)
        });
        dp.within("m × n̂", 1, |dp| vector::cross_datapath(dp, v, v));
        dp.within("pole test", 1, |dp| {
            vector::dot_datapath(dp, 2 * v, 2 * v);
            dp.cmp("|m × n̂|² < threshold", 4 * v + 2, 1);
        });
        dp.within("normalise e1", 1, |dp| {
            vector::normalize_datapath(dp, 2 * v + 1, &e.vector, &e.normalize)
        });
        dp.within("n̂ × e1", 1, |dp| {
            vector::cross_datapath(dp, v, v);
            dp.round("e2", &e.vector, 3);
        });
        dp.within("fallback basis", 1, |dp| {
            crate::units::divide::divide_datapath(dp, "1/(1 + |z|)", v, v + 2, &e.divide, 1);
            dp.mul("basis products", v, v, 6)
                .adder("basis sums", 2 * v + 1, 4)
                .round("basis", &e.vector, 6)
                .add("frame select", Op::Mux { bits: v, inputs: 2 }, 6);
        });
        dp.reg("frame out", 9 * v as u64);
    }
}

impl Stage for GeomUnit {
    const NAME: &'static str = "frame";
    type Ctx<'a> = ();
    type In = Same<[VertexGeom; 3]>;
    type Out = PrimGeom<Num>;
    const UNIT: &'static str = "geom";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        for (i, v) in x.iter_mut().enumerate() {
            v.fields(&format!("v{i}."), f);
        }
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        y.fields("", f);
    }

    #[inline(always)]
    fn fixed<W: Work>(&self, _: (), v: &[VertexGeom; 3], io: &mut Io<'_, W>) -> PrimGeom<i64> {
        self.prepare_fixed(v, io.sat)
    }

    fn float(&self, _: (), v: &[VertexGeom; 3], _: &mut Scratch) -> PrimGeom<f64> {
        Self::prepare_f64(v)
    }

    fn dequantize(&self, g: &PrimGeom<i64>) -> PrimGeom<f64> {
        self.to_f64(g)
    }

    fn check<C: Checks>(&self, _: (), _: &Evaluated<'_, Self>, _: &mut C) {}
}

/// The main direction of a material's frame in both systems.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MainDirection {
    pub fixed: IVec3,
    pub float: [f64; 3],
    /// The fixed direction dequantized (the shadow's).
    pub dequantized: [f64; 3],
}

/// What a pixel's frame is built with: the material's axes (none in a chain without a bump
/// map: the normal and the view vector only) and main direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameCtx {
    pub axes: Option<FrameKind>,
    pub main: MainDirection,
}

impl FrameUnit {
    /// The float twins' pole threshold on |m̂ × n̂|² (the fixed raw value's meaning).
    pub fn pole_threshold_f64(&self) -> f64 {
        self.pole_threshold_raw as f64 * (-2.0 * self.vector.frac_bits as f64).exp2()
    }

    pub fn to_f64(&self, f: &LocalFrame<i64>) -> LocalFrame<f64> {
        LocalFrame {
            n: f.n.map(|x| self.vector.to_f64(x)),
            t_u: f.t_u.map(|x| self.tangent.to_f64(x)),
            t_v: f.t_v.map(|x| self.tangent.to_f64(x)),
            view: f.view.map(|x| self.vector.to_f64(x)),
            fallback: f.fallback,
        }
    }

    fn frame_f64(
        &self,
        ctx: FrameCtx,
        main: [f64; 3],
        (g, bary): &(PrimGeom<f64>, FragmentUv<f64>),
    ) -> LocalFrame<f64> {
        match ctx.axes {
            None => Self::normal_view_f64(g, bary.u, bary.v),
            Some(kind) => Self::run_f64(kind, main, g, bary.u, bary.v, self.pole_threshold_f64()),
        }
    }
}

/// A pixel's local frame from the primitive's geometry and its barycentrics (b1, b2) = (u, v).
impl Stage for FrameUnit {
    const NAME: &'static str = "frame";
    type Ctx<'a> = FrameCtx;
    type In = (PrimGeom<Num>, FragmentUv<Num>);
    type Out = LocalFrame<Num>;
    const UNIT: &'static str = "frame";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        x.0.fields("geom.", f);
        x.1.fields("bary.", f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        y.fields("", f);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        ctx: FrameCtx,
        (g, bary): &(PrimGeom<i64>, FragmentUv<i64>),
        io: &mut Io<'_, W>,
    ) -> LocalFrame<i64> {
        match ctx.axes {
            None => self.normal_view_fixed(g, bary.u, bary.v, io.sat),
            Some(kind) => {
                self.run_fixed(kind, ctx.main.fixed, g, bary.u, bary.v, io.sat)
                    .0
            }
        }
    }

    fn float(
        &self,
        ctx: FrameCtx,
        x: &(PrimGeom<f64>, FragmentUv<f64>),
        _: &mut Scratch,
    ) -> LocalFrame<f64> {
        self.frame_f64(ctx, ctx.main.float, x)
    }

    fn shadow(
        &self,
        ctx: FrameCtx,
        x: &(PrimGeom<f64>, FragmentUv<f64>),
        _: &mut Scratch,
    ) -> LocalFrame<f64> {
        self.frame_f64(ctx, ctx.main.dequantized, x)
    }

    fn dequantize(&self, f: &LocalFrame<i64>) -> LocalFrame<f64> {
        self.to_f64(f)
    }

    /// Every component is one exactly rounded normalisation of exactly interpolated attributes:
    /// 4 ulp of the vector format (n, view), and for the axes 4 ulp of the tangent format plus
    /// 4 vector ulp times the axis length (main direction: times 1 + 2/|m̂ × n̂|, the cross
    /// product's amplification of n's rounding near the poles); a differing pole fallback is a
    /// decision.
    fn check<C: Checks>(&self, ctx: FrameCtx, r: &Evaluated<'_, Self>, c: &mut C) {
        let (fx, fl, sh, dq) = (r.fixed, r.float, r.shadow, r.dequantized);
        let ev = self.vector.rounding_error();
        let flip = sh.fallback != fx.fallback;
        for i in 0..3 {
            c.end_to_end(Signal::FrameNormal, &self.vector, fx.n[i], fl.n[i]);
        }
        // A normaliser by reciprocal square root adds its relative error (components ≤ 1).
        let en = self.norm.max_rel_error();
        let d_n = max_diff(&dq.n, &sh.n).max(max_diff(&dq.view, &sh.view));
        c.local(Signal::FrameNormal, d_n, 4.0 * ev + 2.0 * en, flip);
        let Some(kind) = ctx.axes else { return };
        for i in 0..3 {
            c.end_to_end(Signal::FrameTangent, &self.tangent, fx.t_u[i], fl.t_u[i]);
        }
        let tlen = norm3(&sh.t_u).max(norm3(&sh.t_v));
        let amplify = if kind == FrameKind::MainDirection {
            let m = ctx.main.dequantized;
            let ml = norm3(&m).max(1e-300);
            let mn = cross(m.map(|x| x / ml), sh.n);
            1.0 + 2.0 / norm3(&mn).max(2f64.powi(-10))
        } else {
            1.0
        };
        let d_t = max_diff(&dq.t_u, &sh.t_u).max(max_diff(&dq.t_v, &sh.t_v));
        // The approximate units: the axis's normalisation (and, for the main direction, n's
        // and c's through the cross products) and the pole fallback's division.
        let units = 4.0 * en * amplify + 4.0 * self.div.max_rel_error();
        let bound = 4.0 * self.tangent.rounding_error() + (4.0 * ev + units) * tlen * amplify;
        c.local(Signal::FrameTangent, d_t, bound, flip);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    use crate::test_support::seeded_runner as runner;

    /// Barycentric interpolation is a0·2^fb + b1·(a1 − a0) + b2·(a2 − a0) exactly, whether or
    /// not the vertex differences fit an i64.
    #[test]
    fn lerp3_is_exact_for_any_vertex_values() {
        let mut r = runner(12, 3000);
        r.run(
            &(
                any::<[i64; 3]>(),
                any::<i64>(),
                any::<i64>(),
                0u32..=62,
                0u32..64,
            ),
            |(a, b1, b2, fb, sh)| {
                let cfg = EffectsConfig::default();
                let unit = FrameUnit::new(&cfg, Format::new(0, fb, true));
                let a = a.map(|x| x >> sh); // small and large differences
                let (b1, b2) = (b1 >> (63 - fb), b2 >> (63 - fb));
                let want = ((a[0] as i128) << fb)
                    + b1 as i128 * (a[1] as i128 - a[0] as i128)
                    + b2 as i128 * (a[2] as i128 - a[0] as i128);
                prop_assert_eq!(unit.lerp3(a, b1, b2), want);
                Ok(())
            },
        )
        .unwrap();
    }

    fn check_orthonormal(f: &Frame) {
        for v in [f.e1, f.e2, f.n] {
            assert!(v.iter().all(|x| x.is_finite()), "{f:?}");
            assert!((dot(v, v) - 1.0).abs() < 1e-12, "{f:?}");
        }
        assert!(dot(f.e1, f.e2).abs() < 1e-12 && dot(f.e1, f.n).abs() < 1e-12);
        assert!(dot(f.e2, f.n).abs() < 1e-12);
        let c = cross(f.e1, f.e2);
        assert!((0..3).all(|i| (c[i] - f.n[i]).abs() < 1e-12), "{f:?}");
    }

    #[test]
    fn case_18_poles_and_equator() {
        let m = [0.3, -0.5, 0.8];
        let mut st = FrameStats::default();
        let th = DEFAULT_POLE_THRESHOLD;
        let eps = [1e-6 / 3f64.sqrt(); 3];
        let near = [m[0] + eps[0], m[1] + eps[1], m[2] + eps[2]];
        let perp = cross(m, [1.0, 0.0, 0.0]);
        let cases = [
            (m, true),
            (m.map(|x| -x), true),
            (near, true),
            (perp, false),
            ([0.0; 3], true),
        ];
        for (n, fb) in cases {
            let f = main_frame_f64(n, m, th, &mut st);
            check_orthonormal(&f);
            assert_eq!(f.fallback, fb, "n = {n:?}");
        }
        assert_eq!(
            st,
            FrameStats {
                fragments: 5,
                fallbacks: 4
            }
        );
        // n ⟂ m: e2 lies in the plane of n and m, pointing towards m.
        let f = main_frame_f64(perp, m, th, &mut st);
        let mh = normalize(m).unwrap();
        assert!((dot(f.e2, mh) - 1.0).abs() < 1e-12);
        // Zero main direction: fallback, still orthonormal.
        let f = main_frame_f64([0.0, 0.0, -1.0], [0.0; 3], th, &mut st);
        check_orthonormal(&f);
        assert!(f.fallback);
        // Duff at both poles of its own axis.
        for n in [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]] {
            let (e1, e2) = duff_basis(n);
            check_orthonormal(&Frame {
                e1,
                e2,
                n,
                fallback: true,
            });
        }
    }

    #[test]
    fn case_18_continuous_away_from_poles() {
        let m = [0.0, 0.0, 1.0];
        runner(51, 500)
            .run(
                &(-1.0f64..1.0, -1.0f64..1.0, -0.95f64..0.95, -1e-7f64..1e-7),
                |(x, y, z, dz)| {
                    let n = [x, y, z];
                    let nl = dot(n, n).sqrt();
                    prop_assume!(nl > 0.1);
                    let nh = n.map(|v| v / nl);
                    // Away from the poles: sin² ≥ 0.05.
                    prop_assume!(nh[2].abs() < 0.95);
                    let mut st = FrameStats::default();
                    let a = main_frame_f64(nh, m, DEFAULT_POLE_THRESHOLD, &mut st);
                    let b = main_frame_f64(
                        [nh[0], nh[1], nh[2] + dz],
                        m,
                        DEFAULT_POLE_THRESHOLD,
                        &mut st,
                    );
                    prop_assert_eq!(st.fallbacks, 0);
                    check_orthonormal(&a);
                    // A perturbation of 1e−7 moves the frame by at most ~1e−7 / sin(angle).
                    for (u, v) in [(a.e1, b.e1), (a.e2, b.e2)] {
                        let d = (0..3).map(|i| (u[i] - v[i]).abs()).fold(0.0, f64::max);
                        prop_assert!(d < 2e-6, "{:?} {:?}", u, v);
                    }
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn case_18_fixed_twin_at_the_poles() {
        let cfg = crate::config::EffectsConfig::default();
        let unit = FrameUnit::new(&cfg, crate::fixed::Format::new(14, 40, true));
        let vf = cfg.vector;
        let q = |v: [f64; 3]| {
            let l = dot(v, v).sqrt();
            v.map(|x| (x / l * vf.one_raw() as f64).round() as i64)
        };
        let m = [0.3, -0.5, 0.8];
        let mi = q(m);
        let eps = [1e-6, -1e-6, 1e-6];
        let near = [m[0] + eps[0], m[1] + eps[1], m[2] + eps[2]];
        let perp = cross(m, [1.0, 0.0, 0.0]);
        for (n, pole) in [
            (m, true),
            (m.map(|x| -x), true),
            (near, true),
            (perp, false),
        ] {
            let mut sat = Saturations::default();
            let v = VertexGeom {
                normal: n.map(|x| x as f32),
                to_eye: [0.0, 0.0, 1.0],
                ..VertexGeom::default()
            };
            let g = GeomUnit::new(&cfg).prepare_fixed(&[v; 3], &mut sat);
            let (f, fell) = unit.run_fixed(FrameKind::MainDirection, mi, &g, 0, 0, &mut sat);
            assert_eq!(fell, pole, "n = {n:?}");
            assert_eq!(sat.total(), 0);
            let d = |a: [i64; 3]| a.map(|x| vf.to_f64(x));
            let (e1, e2, nn) = (d(f.t_u), d(f.t_v), d(f.n));
            for e in [e1, e2, nn] {
                assert!((dot(e, e) - 1.0).abs() < 1e-5, "{n:?}: {e:?}");
            }
            assert!(
                dot(e1, e2).abs() < 1e-5 && dot(e1, nn).abs() < 1e-5 && dot(e2, nn).abs() < 1e-5
            );
            // Away from the pole the fixed frame is the float frame within a few ulp.
            if !pole {
                let mut st = FrameStats::default();
                let fl = main_frame_f64(n, m, DEFAULT_POLE_THRESHOLD, &mut st);
                for i in 0..3 {
                    assert!((e1[i] - fl.e1[i]).abs() < 8.0 * vf.ulp());
                    assert!((e2[i] - fl.e2[i]).abs() < 8.0 * vf.ulp());
                }
            }
        }
    }

    #[test]
    fn perturbed_normal() {
        let mut st = FrameStats::default();
        let f = main_frame_f64(
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            DEFAULT_POLE_THRESHOLD,
            &mut st,
        );
        // m × n = z × x = y: east-west along +y, e2 = n × e1 = x × y = z.
        assert_eq!(f.e1, [0.0, 1.0, 0.0]);
        assert_eq!(f.e2, [0.0, 0.0, 1.0]);
        assert_eq!(perturb(&f, [0.5, -0.25]), [1.0, 0.5, -0.25]);
    }
}
