//! The perturbed normal and the reflection (stage "shade"): n' = normalize(n̂ + f_u·t_u +
//! f_v·t_v), r = 2(n'·v)·n' − v with its derivatives along the bump vector (∂r/∂f =
//! 2[(t·v)·n' + (n'·v)·t], first order, what the environment footprint needs). A chain without a
//! bump map takes n' = n̂ and ∂r/∂f = 0.
//!
//! The fixed twin keeps n', r at the vector format and ∂r/∂f at the tangent format, one
//! rounding each (products summed exactly in i128 first).

use super::frame::LocalFrame;
use super::roughness::RoughTexel;
use super::sampler::Work;
use super::words::Fields;
use super::Fx;
use super::{max_diff, Checks, Evaluated, Io, Num, Scratch, Stage};
use crate::config::EffectsConfig;
use crate::cost::{bits, Datapath};
use crate::fixed::{Format, WideQuantizer};
use crate::signals::{Saturations, Signal};
use crate::units::vector::{self, IVec3};
use crate::units::Normalizer;

/// The perturbed normal and the reflection.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Surface<T> {
    pub normal: [T; 3],
    pub r: [T; 3],
    pub dr_du: [T; 3],
    pub dr_dv: [T; 3],
}

impl Surface<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        f.nums(
            format_args!("{p}normal"),
            "effects.vector",
            &mut self.normal,
        );
        f.nums(format_args!("{p}r"), "effects.vector", &mut self.r);
        f.nums(format_args!("{p}dr_du"), "effects.tangent", &mut self.dr_du);
        f.nums(format_args!("{p}dr_dv"), "effects.tangent", &mut self.dr_dv);
    }
}

/// The built surface unit.
#[derive(Clone, Debug)]
pub struct SurfaceUnit {
    pub vector: Format,
    pub tangent: Format,
    pub bump: Format,
    /// The normaliser of n' (`effects.normalize`).
    pub norm: Normalizer,
    /// The reflection r from frac 3·vector into the vector format.
    r_out: WideQuantizer,
    /// ∂r/∂f from frac tangent + 2·vector into the tangent format.
    dr_out: WideQuantizer,
}

impl SurfaceUnit {
    pub fn new(e: &EffectsConfig) -> Self {
        let (fv, ft) = (e.vector.frac_bits, e.tangent.frac_bits);
        SurfaceUnit {
            r_out: WideQuantizer::new(3 * fv, e.vector, 127).narrow_when_fits(),
            dr_out: WideQuantizer::new(ft + 2 * fv, e.tangent, 127).narrow_when_fits(),
            vector: e.vector,
            tangent: e.tangent,
            bump: e.roughness.bump,
            norm: Normalizer::of(&e.normalize),
        }
    }

    /// r = 2(n·v)·n − v at frac 3·vector, rounded once; also n·v (frac 2·vector).
    #[inline]
    fn reflect_fixed(&self, n: IVec3, view: IVec3, sat: &mut Saturations) -> (IVec3, i128) {
        let fv = self.vector.frac_bits;
        let nv = vector::dot(n, view);
        let slot = sat.slot(Signal::ShadeVector);
        let r = [0, 1, 2].map(|i| {
            let x = 2 * nv * n[i] as i128 - ((view[i] as i128) << (2 * fv));
            self.r_out.apply(x, slot)
        });
        (r, nv)
    }

    /// The surface of a chain without a bump map: n' = n̂ (no perturbation to renormalise), r,
    /// and no dependence on a bump vector (∂r/∂f = 0).
    pub fn surface_unbumped_fixed(
        &self,
        fr: &LocalFrame<i64>,
        sat: &mut Saturations,
    ) -> Surface<i64> {
        let (r, _) = self.reflect_fixed(fr.n, fr.view, sat);
        Surface {
            normal: fr.n,
            r,
            dr_du: [0; 3],
            dr_dv: [0; 3],
        }
    }

    /// n', r and ∂r/∂f for bump vector `f` (at the bump format).
    pub fn surface_fixed(
        &self,
        fr: &LocalFrame<i64>,
        f: [i64; 2],
        sat: &mut Saturations,
    ) -> Surface<i64> {
        let fv = self.vector.frac_bits;
        let ft = self.tangent.frac_bits;
        let fb = self.bump.frac_bits;
        // n̂ + f_u·t_u + f_v·t_v exactly at frac fb + ft.
        let wide = [0, 1, 2].map(|i| {
            let n_at = if fb + ft >= fv {
                (fr.n[i] as i128) << (fb + ft - fv)
            } else {
                (fr.n[i] as i128) >> (fv - fb - ft)
            };
            n_at + f[0] as i128 * fr.t_u[i] as i128 + f[1] as i128 * fr.t_v[i] as i128
        });
        let slot = Signal::ShadeVector;
        let n = self
            .norm
            .normalize(wide, &self.vector, sat.slot(slot))
            .unwrap_or(fr.n);
        let (r, nv) = self.reflect_fixed(n, fr.view, sat);
        // ∂r/∂f = 2[(t·v)·n' + (n'·v)·t] at frac ft + 2·fv, rounded once to the tangent format.
        let deriv = |t: IVec3, sat: &mut Saturations| {
            let tv = vector::dot(t, fr.view); // frac ft + fv
            [0, 1, 2].map(|i| {
                let x = 2 * (tv * n[i] as i128 + nv * t[i] as i128);
                self.dr_out.apply(x, sat.slot(Signal::FrameTangent))
            })
        };
        Surface {
            normal: n,
            r,
            dr_du: deriv(fr.t_u, sat),
            dr_dv: deriv(fr.t_v, sat),
        }
    }
}

/// Float twin of [`ShadeUnit::surface_unbumped_fixed`].
pub fn surface_unbumped_f64(fr: &LocalFrame<f64>) -> Surface<f64> {
    let nv = super::frame::dot(fr.n, fr.view);
    Surface {
        normal: fr.n,
        r: [0, 1, 2].map(|i| 2.0 * nv * fr.n[i] - fr.view[i]),
        dr_du: [0.0; 3],
        dr_dv: [0.0; 3],
    }
}

/// Float twin of [`ShadeUnit::surface_fixed`].
pub fn surface_f64(fr: &LocalFrame<f64>, f: [f64; 2]) -> Surface<f64> {
    use super::frame::dot;
    let raw = [0, 1, 2].map(|i| fr.n[i] + f[0] * fr.t_u[i] + f[1] * fr.t_v[i]);
    let l = dot(raw, raw).sqrt();
    let n = if l > 0.0 && l.is_finite() {
        raw.map(|x| x / l)
    } else {
        fr.n
    };
    let nv = dot(n, fr.view);
    let r = [0, 1, 2].map(|i| 2.0 * nv * n[i] - fr.view[i]);
    let deriv = |t: [f64; 3]| {
        let tv = dot(t, fr.view);
        [0, 1, 2].map(|i| 2.0 * (tv * n[i] + nv * t[i]))
    };
    Surface {
        normal: n,
        r,
        dr_du: deriv(fr.t_u),
        dr_dv: deriv(fr.t_v),
    }
}

impl SurfaceUnit {
    pub fn to_f64(&self, x: &Surface<i64>) -> Surface<f64> {
        Surface {
            normal: x.normal.map(|v| self.vector.to_f64(v)),
            r: x.r.map(|v| self.vector.to_f64(v)),
            dr_du: x.dr_du.map(|v| self.tangent.to_f64(v)),
            dr_dv: x.dr_dv.map(|v| self.tangent.to_f64(v)),
        }
    }
}

/// The perturbed normal and the reflection of a pixel, from its frame and its bump texel (in a
/// chain without a bump map, `bumped` is false and the texel is not read).
impl SurfaceUnit {
    /// Per fragment: n̂ + f_u·t_u + f_v·t_v and its normaliser, r = 2(n'·v)·n' − v, and its two
    /// derivatives 2[(t·v)·n' + (n'·v)·t] along the bump vector.
    pub fn datapath(e: &EffectsConfig, dp: &mut Datapath) {
        let (v, t, f) = (bits(&e.vector), bits(&e.tangent), bits(&e.roughness.bump));
        dp.mul("f·t", f, t, 6).adder("n̂ + f·t", f + t + 2, 6);
        dp.within("normalise n'", 1, |dp| {
            vector::normalize_datapath(dp, f + t + 2, &e.vector, &e.normalize)
        });
        dp.within("reflection", 1, |dp| {
            vector::dot_datapath(dp, v, v);
            dp.mul("2(n'·v)·n'", 2 * v + 2, v, 3)
                .adder("− v", 3 * v + 3, 3)
                .round("r", &e.vector, 3);
        });
        dp.within("∂r/∂f", 2, |dp| {
            vector::dot_datapath(dp, t, v);
            dp.mul("(t·v)·n'", t + v + 2, v, 3)
                .mul("(n'·v)·t", 2 * v + 2, t, 3)
                .adder("sum", 2 * v + t + 3, 3)
                .round("∂r/∂f", &e.tangent, 3);
        });
        dp.reg("surface out", (6 * v + 6 * t) as u64);
    }
}

impl Stage for SurfaceUnit {
    const NAME: &'static str = "shade";
    type Ctx<'a> = bool;
    type In = (LocalFrame<Num>, RoughTexel<Num>);
    type Out = Surface<Num>;
    const UNIT: &'static str = "surface";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        x.0.fields("frame.", f);
        x.1.fields("bump.", f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        y.fields("", f);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        bumped: bool,
        (fr, bump): &(LocalFrame<i64>, RoughTexel<i64>),
        io: &mut Io<'_, W>,
    ) -> Surface<i64> {
        if bumped {
            self.surface_fixed(fr, bump.f, io.sat)
        } else {
            self.surface_unbumped_fixed(fr, io.sat)
        }
    }

    fn float(
        &self,
        bumped: bool,
        (fr, bump): &(LocalFrame<f64>, RoughTexel<f64>),
        _: &mut Scratch,
    ) -> Surface<f64> {
        if bumped {
            surface_f64(fr, bump.f)
        } else {
            surface_unbumped_f64(fr)
        }
    }

    fn dequantize(&self, x: &Surface<i64>) -> Surface<f64> {
        self.to_f64(x)
    }

    /// n' is one exactly rounded normalisation (½ ulp per component) and r one rounding of an
    /// exact sum in which n' enters twice (|∂r/∂n'| ≤ 4): 8 vector ulp; a normaliser by
    /// reciprocal square root adds its relative error the same way.
    fn check<C: Checks>(&self, _: bool, r: &Evaluated<'_, Self>, c: &mut C) {
        for i in 0..3 {
            c.end_to_end(
                Signal::ShadeReflect,
                &self.vector,
                r.fixed.r[i],
                r.float.r[i],
            );
        }
        let (dq, sh) = (r.dequantized, r.shadow);
        let d = max_diff(&dq.r, &sh.r).max(max_diff(&dq.normal, &sh.normal));
        let bound = 8.0 * self.vector.rounding_error() + 8.0 * self.norm.max_rel_error();
        c.local(Signal::ShadeReflect, d, bound, false);
    }
}
