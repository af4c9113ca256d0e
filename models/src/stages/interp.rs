//! Perspective-correct interpolation per 2×2 quad: q, u·q, v·q from the planes at each pixel
//! centre, w = 1/q from the reciprocal unit, u = (u·q)·w, and the screen derivatives of u and v
//! (quad differences or analytic, a model option). All four pixels are interpolated, covered or
//! not (helper pixels), because the derivatives need them.

use super::sampler::Work;
use super::setup::SetupConfig;
use super::setup::{Plane, Planes};
use super::words::Fields;
use super::Fx;
use super::F64_SLACK;
use super::{Checks, Evaluated, Io, Num, Rom, Scratch, Stage};
use crate::cost::{bits, Datapath};
use crate::error::KeyError;
use crate::fixed::check_formats;
use crate::fixed::{
    round_shift, rounding_error_ulps, ExpQuantizer, Format, Rounding, WideQuantizer,
};
use crate::signals::{Saturations, Signal};
use crate::units::RecipConfig;
use crate::units::Reciprocal;
use serde::{Deserialize, Serialize};

/// How screen derivatives of u, v are formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DerivativeMode {
    /// Differences across the 2×2 quad, per row and per column ("fine" derivatives).
    #[default]
    Quad,
    /// ∂u/∂x = (A_uq − u·A_q)·w from the planes.
    Analytic,
}

/// Perspective-correct interpolation per quad.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InterpConfig {
    #[serde(default)]
    pub derivatives: DerivativeMode,
    /// q at the pixel centre.
    pub q: Format,
    /// u·q, v·q at the pixel centre.
    pub attr_q: Format,
    /// w = 1/q.
    pub w: Format,
    /// u, v (normalised: 1.0 = one texture width).
    pub uv: Format,
    /// ∂u/∂x, ∂u/∂y, ∂v/∂x, ∂v/∂y (normalised units per pixel).
    pub deriv: Format,
    pub recip: RecipConfig,
}

impl InterpConfig {
    /// The interpolator's operators for one quad (`setup` gives the plane formats): per plane
    /// the first pixel's two gradient products and sum, three steps to the other pixels and the
    /// four roundings; per pixel w = 1/q and u·w, v·w; the derivatives as quad differences (or,
    /// analytic, from the gradients and w); the quad register out.
    pub fn datapath(&self, dp: &mut Datapath, setup: &SetupConfig) {
        let screen = bits(&setup.screen_xy) + 1;
        for (plane, grad, out) in [
            ("q", &setup.q_grad, &self.q),
            ("u·q", &setup.attr_grad, &self.attr_q),
            ("v·q", &setup.attr_grad, &self.attr_q),
        ] {
            let wide = bits(grad) + screen + 2;
            dp.mul(&format!("{plane} gradient·offset"), bits(grad), screen, 2)
                .adder(&format!("{plane} at the first pixel"), wide, 2)
                .adder(&format!("{plane} steps"), wide, 3)
                .round(&format!("{plane} per pixel"), out, 4);
        }
        dp.within("recip w = 1/q", 4, |dp| {
            self.recip.datapath(dp, bits(&self.q), &self.w)
        });
        dp.mul("u·w, v·w", bits(&self.attr_q), bits(&self.w), 8)
            .round("u, v", &self.uv, 8);
        match self.derivatives {
            DerivativeMode::Quad => {
                dp.adder("quad differences", bits(&self.uv) + 1, 8).round(
                    "derivatives",
                    &self.deriv,
                    8,
                );
            }
            DerivativeMode::Analytic => {
                let grad = bits(&setup.attr_grad);
                dp.mul("u·∂q", bits(&self.uv), bits(&setup.q_grad), 16)
                    .adder("∂(u·q) − u·∂q", grad + 1, 16)
                    .round("attribute gradient", &setup.attr_grad, 16)
                    .mul("·w", grad, bits(&self.w), 16)
                    .round("derivatives", &self.deriv, 16);
            }
        }
        dp.reg(
            "quad out",
            4 * (2 * bits(&self.uv) + 4 * bits(&self.deriv)) as u64,
        );
    }

    /// Check every width; keys relative to `interp`.
    pub fn validate(&self) -> Result<(), KeyError> {
        check_formats(&[
            ("q", &self.q, true),
            ("attr_q", &self.attr_q, true),
            ("w", &self.w, true),
            ("uv", &self.uv, true),
            ("deriv", &self.deriv, true),
        ])?;
        self.recip.validate().map_err(|e| e.within("recip"))
    }
}

/// Interpolated texture coordinates of one fragment and their screen derivatives.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FragmentUv<T> {
    pub u: T,
    pub v: T,
    pub dudx: T,
    pub dudy: T,
    pub dvdx: T,
    pub dvdy: T,
}

impl FragmentUv<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        f.num(format_args!("{p}u"), "interp.uv", &mut self.u);
        f.num(format_args!("{p}v"), "interp.uv", &mut self.v);
        f.num(format_args!("{p}dudx"), "interp.deriv", &mut self.dudx);
        f.num(format_args!("{p}dudy"), "interp.deriv", &mut self.dudy);
        f.num(format_args!("{p}dvdx"), "interp.deriv", &mut self.dvdx);
        f.num(format_args!("{p}dvdy"), "interp.deriv", &mut self.dvdy);
    }
}

/// Pixel offsets of the quad's pixels, in coverage-bit order.
pub const QUAD_PIXELS: [(u32, u32); 4] = [(0, 0), (1, 0), (0, 1), (1, 1)];

/// The built interpolation unit.
#[derive(Clone, Debug)]
pub struct InterpUnit {
    pub cfg: InterpConfig,
    /// Formats of the incoming planes (from the setup config).
    screen: Format,
    q_ref: Format,
    q_grad: Format,
    attr_ref: Format,
    attr_grad: Format,
    recip: Reciprocal,
    /// Left shifts that align a plane's reference value to its gradient products' fraction
    /// (q plane, attribute planes), when `align_add` is exact for every value there: then a
    /// plane's sums at the quad's four pixels are the first pixel's plus dx·2^sf and dy·2^sf,
    /// the same integers as evaluating each pixel. `None`: evaluate each pixel.
    aligned: Option<(u32, u32)>,
    /// Requantizations chosen once (bit for bit `Format::requantize`).
    q_out: WideQuantizer,
    attr_q_out: WideQuantizer,
    uv_out: WideQuantizer,
    deriv_out: WideQuantizer,
    w_out: ExpQuantizer,
}

impl InterpUnit {
    pub fn new(cfg: &InterpConfig, setup: &crate::config::SetupConfig) -> Result<Self, KeyError> {
        let sf = setup.screen_xy.frac_bits;
        let (q_pf, attr_pf) = (setup.q_grad.frac_bits + sf, setup.attr_grad.frac_bits + sf);
        // `align_add(a, fa, b, fb)` with an i64 `a` takes its exact branch for every value when
        // fa ≤ fb and fb − fa < 62 (|a| < 2^63 leaves the two bits of headroom it asks for).
        let exact = |fa: u32, fb: u32| fb.checked_sub(fa).filter(|&s| s < 62);
        let aligned =
            exact(setup.vertex_q.frac_bits, q_pf).zip(exact(setup.attr_q.frac_bits, attr_pf));
        // Bounds on the plane sums: |offset| < 2^offset_bits for any u32 pixel and reference,
        // then the reference term and two gradient products, each below 2^(largest term).
        let offset_bits = (33 + sf).max(setup.screen_xy.abs_bits()) + 1;
        let sum_bits = |reference: &Format, grad: &Format, pf: u32| {
            let aligned_ref = reference.abs_bits() + pf.saturating_sub(reference.frac_bits);
            aligned_ref.max(grad.abs_bits() + offset_bits) + 2
        };
        let (uv_f, w_f) = (cfg.uv, cfg.w);
        Ok(InterpUnit {
            aligned,
            q_out: WideQuantizer::new(q_pf, cfg.q, sum_bits(&setup.vertex_q, &setup.q_grad, q_pf)),
            attr_q_out: WideQuantizer::new(
                attr_pf,
                cfg.attr_q,
                sum_bits(&setup.attr_q, &setup.attr_grad, attr_pf),
            ),
            uv_out: WideQuantizer::new(
                cfg.attr_q.frac_bits + w_f.frac_bits,
                uv_f,
                cfg.attr_q.magnitude_bits() + w_f.magnitude_bits() + 1,
            ),
            // A difference of two uv values.
            deriv_out: WideQuantizer::new(uv_f.frac_bits, cfg.deriv, uv_f.magnitude_bits() + 1),
            w_out: ExpQuantizer::new(w_f),
            cfg: cfg.clone(),
            screen: setup.screen_xy,
            q_ref: setup.vertex_q,
            q_grad: setup.q_grad,
            attr_ref: setup.attr_q,
            attr_grad: setup.attr_grad,
            recip: Reciprocal::new(cfg.recip).map_err(|e| e.within("interp.recip"))?,
        })
    }

    /// Evaluate a fixed plane at screen offset (ox, oy) (screen format) into `out`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn eval(
        &self,
        p: &Plane<i64>,
        ref_f: &Format,
        grad_f: &Format,
        ox: i128,
        oy: i128,
        out: &Format,
        o: &mut u64,
    ) -> i64 {
        let pf = grad_f.frac_bits + self.screen.frac_bits;
        let prod = p.dx as i128 * ox + p.dy as i128 * oy;
        let (sum, frac) = align_add(p.at_ref as i128, ref_f.frac_bits, prod, pf);
        out.requantize(sum, frac, o)
    }

    /// q, u·q and v·q at the quad's four pixels.
    #[inline]
    fn plane_values(
        &self,
        planes: &Planes<i64>,
        x: u32,
        y: u32,
        sat: &mut Saturations,
    ) -> [[i64; 4]; 3] {
        // A valid format has at most 62 fraction bits: the mask only tells the compiler that
        // these 128-bit shifts are below 64 (a two-word shift, no select).
        let sf = self.screen.frac_bits & 63;
        let half = 1i128 << (sf - 1);
        let offset = |x: u32, ix: u32, r: i64| (((x + ix) as i128) << sf) + half - r as i128;
        let mut out = [[0i64; 4]; 3];
        if let Some((q_shift, attr_shift)) = self.aligned {
            let (ox, oy) = (
                offset(x, 0, planes.ref_xy[0]),
                offset(y, 0, planes.ref_xy[1]),
            );
            let sums = |p: &Plane<i64>, ref_shift: u32| {
                let first = ((p.at_ref as i128) << (ref_shift & 63))
                    + p.dx as i128 * ox
                    + p.dy as i128 * oy;
                let (step_x, step_y) = ((p.dx as i128) << sf, (p.dy as i128) << sf);
                [
                    first,
                    first + step_x,
                    first + step_y,
                    first + step_x + step_y,
                ]
            };
            let evals = [
                (sums(&planes.q, q_shift), &self.q_out, Signal::InterpQ),
                (
                    sums(&planes.uq, attr_shift),
                    &self.attr_q_out,
                    Signal::InterpAttrQ,
                ),
                (
                    sums(&planes.vq, attr_shift),
                    &self.attr_q_out,
                    Signal::InterpAttrQ,
                ),
            ];
            for (o, (sum, quantizer, signal)) in out.iter_mut().zip(evals) {
                let slot = sat.slot(signal);
                for k in 0..4 {
                    o[k] = quantizer.apply(sum[k], slot);
                }
            }
        } else {
            let c = &self.cfg;
            for (k, &(ix, iy)) in QUAD_PIXELS.iter().enumerate() {
                let ox = offset(x, ix, planes.ref_xy[0]);
                let oy = offset(y, iy, planes.ref_xy[1]);
                let (q, a) = (
                    (&self.q_ref, &self.q_grad),
                    (&self.attr_ref, &self.attr_grad),
                );
                let evals = [
                    (&planes.q, q, &c.q, Signal::InterpQ),
                    (&planes.uq, a, &c.attr_q, Signal::InterpAttrQ),
                    (&planes.vq, a, &c.attr_q, Signal::InterpAttrQ),
                ];
                for (o, (p, (ref_f, grad_f), f, signal)) in out.iter_mut().zip(evals) {
                    o[k] = self.eval(p, ref_f, grad_f, ox, oy, f, sat.slot(signal));
                }
            }
        }
        out
    }

    /// The fixed-point kernel for the quad whose top-left pixel is (x, y).
    pub fn run_fixed(
        &self,
        planes: &Planes<i64>,
        x: u32,
        y: u32,
        sat: &mut Saturations,
    ) -> [FragmentUv<i64>; 4] {
        let c = &self.cfg;
        let [q, uq, vq] = self.plane_values(planes, x, y, sat);
        let mut u = [0i64; 4];
        let mut v = [0i64; 4];
        let mut w = [0i64; 4];
        for k in 0..4 {
            w[k] = self.recip.recip_into(
                q[k] as i128,
                c.q.frac_bits,
                &self.w_out,
                sat.slot(Signal::InterpW),
            );
            let slot = sat.slot(Signal::InterpUv);
            u[k] = self.uv_out.apply(uq[k] as i128 * w[k] as i128, slot);
            v[k] = self.uv_out.apply(vq[k] as i128 * w[k] as i128, slot);
        }
        let mut out = [FragmentUv::default(); 4];
        match c.derivatives {
            DerivativeMode::Quad => {
                let slot = sat.slot(Signal::InterpDeriv);
                let mut d = |a: i64, b: i64| self.deriv_out.apply(b as i128 - a as i128, slot);
                // Row differences for ∂/∂x, column differences for ∂/∂y ("fine" derivatives).
                let dudx = [d(u[0], u[1]), d(u[2], u[3])];
                let dvdx = [d(v[0], v[1]), d(v[2], v[3])];
                let dudy = [d(u[0], u[2]), d(u[1], u[3])];
                let dvdy = [d(v[0], v[2]), d(v[1], v[3])];
                for (k, &(ix, iy)) in QUAD_PIXELS.iter().enumerate() {
                    let (ix, iy) = (ix as usize, iy as usize);
                    out[k] = FragmentUv {
                        u: u[k],
                        v: v[k],
                        dudx: dudx[iy],
                        dvdx: dvdx[iy],
                        dudy: dudy[ix],
                        dvdy: dvdy[ix],
                    };
                }
            }
            DerivativeMode::Analytic => {
                for k in 0..4 {
                    let d = |a: i64, uk: i64, q_grad: i64, sat: &mut Saturations| {
                        // (A_aq − a·A_q) at the attribute-gradient format, then · w.
                        let prod = -(uk as i128 * q_grad as i128);
                        let (t, tf) = align_add(
                            a as i128,
                            self.attr_grad.frac_bits,
                            prod,
                            c.uv.frac_bits + self.q_grad.frac_bits,
                        );
                        let t = self
                            .attr_grad
                            .requantize(t, tf, sat.slot(Signal::InterpDeriv));
                        c.deriv.requantize(
                            t as i128 * w[k] as i128,
                            self.attr_grad.frac_bits + c.w.frac_bits,
                            sat.slot(Signal::InterpDeriv),
                        )
                    };
                    out[k] = FragmentUv {
                        u: u[k],
                        v: v[k],
                        dudx: d(planes.uq.dx, u[k], planes.q.dx, sat),
                        dudy: d(planes.uq.dy, u[k], planes.q.dy, sat),
                        dvdx: d(planes.vq.dx, v[k], planes.q.dx, sat),
                        dvdy: d(planes.vq.dy, v[k], planes.q.dy, sat),
                    };
                }
            }
        }
        out
    }

    pub fn to_f64(&self, f: &FragmentUv<i64>) -> FragmentUv<f64> {
        let c = &self.cfg;
        FragmentUv {
            u: c.uv.to_f64(f.u),
            v: c.uv.to_f64(f.v),
            dudx: c.deriv.to_f64(f.dudx),
            dudy: c.deriv.to_f64(f.dudy),
            dvdx: c.deriv.to_f64(f.dvdx),
            dvdy: c.deriv.to_f64(f.dvdy),
        }
    }

    /// The float reference.
    pub fn run_float(&self, planes: &Planes<f64>, x: u32, y: u32) -> [FragmentUv<f64>; 4] {
        float_interp(planes, x, y, self.cfg.derivatives)
    }

    /// Bound on |fixed − float| per output (u/v bound, derivative bound) for the fragment at
    /// pixel offset k of the quad, given the float evaluation on the same (dequantized) planes:
    /// the roundings of q, u·q, w and u, with the reciprocal's error, to first order and doubled;
    /// plus f64's own error, which grows with the cancellation in the plane sums.
    pub fn local_bound(&self, planes: &Planes<f64>, x: u32, y: u32) -> (f64, f64) {
        let c = &self.cfg;
        let e = |f: &Format| rounding_error_ulps(f.rounding) * f.ulp();
        let eps_r = self.recip.max_rel_error();
        let mut e_u_max: f64 = 0.0;
        let mut e_d_max: f64 = 0.0;
        for &(ix, iy) in QUAD_PIXELS.iter() {
            let ox = (x + ix) as f64 + 0.5 - planes.ref_xy[0];
            let oy = (y + iy) as f64 + 0.5 - planes.ref_xy[1];
            let mag = |p: &Plane<f64>| p.at_ref.abs() + (p.dx * ox).abs() + (p.dy * oy).abs();
            let val = |p: &Plane<f64>| p.at_ref + p.dx * ox + p.dy * oy;
            let (q, uq, vq) = (val(&planes.q), val(&planes.uq), val(&planes.vq));
            let w = 1.0 / q;
            let (u, v) = (uq * w, vq * w);
            let e_q = e(&c.q) + mag(&planes.q) * F64_SLACK;
            let e_w = eps_r * w.abs() + w * w * e_q + e(&c.w);
            let e_aq = e(&c.attr_q) + mag(&planes.uq).max(mag(&planes.vq)) * F64_SLACK;
            let e_u = w.abs() * e_aq
                + uq.abs().max(vq.abs()) * e_w
                + e(&c.uv)
                + u.abs().max(v.abs()) * F64_SLACK;
            e_u_max = e_u_max.max(e_u);
            let e_d = match c.derivatives {
                DerivativeMode::Quad => 2.0 * e_u + e(&c.deriv),
                DerivativeMode::Analytic => {
                    let t = planes
                        .uq
                        .dx
                        .abs()
                        .max(planes.vq.dx.abs())
                        .max(planes.uq.dy.abs())
                        .max(planes.vq.dy.abs())
                        + u.abs().max(v.abs()) * planes.q.dx.abs().max(planes.q.dy.abs());
                    let e_t = planes.q.dx.abs().max(planes.q.dy.abs()) * e_u
                        + e(&self.attr_grad)
                        + t * F64_SLACK;
                    w.abs() * e_t + t * e_w + e(&c.deriv)
                }
            };
            e_d_max = e_d_max.max(e_d);
        }
        (2.0 * e_u_max, 2.0 * e_d_max)
    }
}

/// a + b for a at `fa` and b at `fb` fraction bits: exact at the finer fraction when that fits an
/// i128, else at the coarser one with the finer operand rounded (only absurd width choices).
#[inline]
pub(crate) fn align_add(a: i128, fa: u32, b: i128, fb: u32) -> (i128, u32) {
    let fits = |x: i128, shift: u32| {
        shift < 64 && (x.unsigned_abs().leading_zeros() as i64 - 2) > shift as i64
    };
    if fa <= fb && fits(a, fb - fa) {
        ((a << (fb - fa)) + b, fb)
    } else if fb < fa && fits(b, fa - fb) {
        (a + (b << (fa - fb)), fa)
    } else if fa <= fb {
        (a + round_shift(b, fb - fa, Rounding::HalfEven), fa)
    } else {
        (round_shift(a, fa - fb, Rounding::HalfEven) + b, fb)
    }
}

/// The float reference interpolation.
pub fn float_interp(
    planes: &Planes<f64>,
    x: u32,
    y: u32,
    mode: DerivativeMode,
) -> [FragmentUv<f64>; 4] {
    let mut u = [0.0; 4];
    let mut v = [0.0; 4];
    let mut w = [0.0; 4];
    for (k, &(ix, iy)) in QUAD_PIXELS.iter().enumerate() {
        let ox = (x + ix) as f64 + 0.5 - planes.ref_xy[0];
        let oy = (y + iy) as f64 + 0.5 - planes.ref_xy[1];
        let val = |p: &Plane<f64>| p.at_ref + p.dx * ox + p.dy * oy;
        w[k] = 1.0 / val(&planes.q);
        u[k] = val(&planes.uq) * w[k];
        v[k] = val(&planes.vq) * w[k];
    }
    let mut out = [FragmentUv::default(); 4];
    for (k, &(ix, iy)) in QUAD_PIXELS.iter().enumerate() {
        let (ix, iy) = (ix as usize, iy as usize);
        out[k] = match mode {
            DerivativeMode::Quad => FragmentUv {
                u: u[k],
                v: v[k],
                dudx: u[iy * 2 + 1] - u[iy * 2],
                dvdx: v[iy * 2 + 1] - v[iy * 2],
                dudy: u[2 + ix] - u[ix],
                dvdy: v[2 + ix] - v[ix],
            },
            DerivativeMode::Analytic => FragmentUv {
                u: u[k],
                v: v[k],
                dudx: (planes.uq.dx - u[k] * planes.q.dx) * w[k],
                dudy: (planes.uq.dy - u[k] * planes.q.dy) * w[k],
                dvdx: (planes.vq.dx - v[k] * planes.q.dx) * w[k],
                dvdy: (planes.vq.dy - v[k] * planes.q.dy) * w[k],
            },
        };
    }
    out
}

/// Where a quad is: the screen position of its top-left pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QuadAt {
    pub x: u32,
    pub y: u32,
}

impl Stage for InterpUnit {
    const NAME: &'static str = "interp";
    type Ctx<'a> = QuadAt;
    type In = Planes<Num>;
    type Out = [FragmentUv<Num>; 4];
    const UNIT: &'static str = "interp";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        x.fields("", f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        for (k, p) in y.iter_mut().enumerate() {
            p.fields(&format!("px{k}."), f);
        }
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        at: QuadAt,
        planes: &Planes<i64>,
        io: &mut Io<'_, W>,
    ) -> [FragmentUv<i64>; 4] {
        self.run_fixed(planes, at.x, at.y, io.sat)
    }

    fn float(&self, at: QuadAt, planes: &Planes<f64>, _: &mut Scratch) -> [FragmentUv<f64>; 4] {
        self.run_float(planes, at.x, at.y)
    }

    fn roms(&self) -> Vec<Rom> {
        vec![self.recip.rom()]
    }

    fn dequantize(&self, y: &[FragmentUv<i64>; 4]) -> [FragmentUv<f64>; 4] {
        y.map(|f| self.to_f64(&f))
    }

    /// The coordinates and their derivatives of each pixel.
    fn check<C: Checks>(&self, at: QuadAt, r: &Evaluated<'_, Self>, c: &mut C) {
        let (bound_uv, bound_d) = self.local_bound(r.shadow_in, at.x, at.y);
        let fixed = |f: &FragmentUv<i64>| [f.u, f.v, f.dudx, f.dudy, f.dvdx, f.dvdy];
        let float = |f: &FragmentUv<f64>| [f.u, f.v, f.dudx, f.dudy, f.dvdx, f.dvdy];
        for k in 0..4 {
            c.pixel(k);
            let (fx, fl) = (fixed(&r.fixed[k]), float(&r.float[k]));
            let (dq, sh) = (float(&r.dequantized[k]), float(&r.shadow[k]));
            for i in 0..6 {
                let (sig, fmt, bound) = if i < 2 {
                    (Signal::InterpUv, &self.cfg.uv, bound_uv)
                } else {
                    (Signal::InterpDeriv, &self.cfg.deriv, bound_d)
                };
                c.end_to_end(sig, fmt, fx[i], fl[i]);
                c.local(sig, (dq[i] - sh[i]).abs(), bound, false);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;
    use proptest::prelude::*;

    /// The quad-step evaluation (first pixel plus steps) gives the same integers, saturation
    /// counts included, as evaluating each pixel with `align_add`, for planes anywhere in their
    /// formats' ranges and for several models.
    #[test]
    fn stepped_planes_equal_per_pixel_evaluation() {
        for (seed, name) in [(23, "d3d11"), (24, "texram"), (25, "vulkan-core")] {
            // A fresh runner per preset: a runner counts its passed cases across runs.
            let mut runner = crate::test_support::seeded_runner(seed, 3000);
            let model = preset(name).unwrap();
            let stepped = InterpUnit::new(&model.interp, &model.setup).unwrap();
            assert!(
                stepped.aligned.is_some(),
                "{name}: the presets align exactly"
            );
            let mut per_pixel = stepped.clone();
            per_pixel.aligned = None;
            let s = &model.setup;
            let raw = |f: &Format| f.min_raw()..=f.max_raw();
            let plane = |r: &Format, g: &Format| {
                (raw(g), raw(g), raw(r)).prop_map(|(dx, dy, at_ref)| Plane { dx, dy, at_ref })
            };
            let strategy = (
                raw(&s.screen_xy),
                raw(&s.screen_xy),
                plane(&s.vertex_q, &s.q_grad),
                plane(&s.attr_q, &s.attr_grad),
                plane(&s.attr_q, &s.attr_grad),
                0u32..4096,
                0u32..4096,
                0u32..8,
            );
            runner
                .run(&strategy, |(rx, ry, q, uq, vq, x, y, scale)| {
                    // Gradients scaled down too, so that not every value saturates.
                    let small = |p: Plane<i64>| Plane {
                        dx: p.dx >> (8 * scale),
                        dy: p.dy >> (8 * scale),
                        at_ref: p.at_ref >> (4 * scale),
                    };
                    let planes = Planes {
                        ref_xy: [rx, ry],
                        q: small(q),
                        uq: small(uq),
                        vq: small(vq),
                        rejected: false,
                    };
                    let (mut sa, mut sb) = (Saturations::default(), Saturations::default());
                    let a = stepped.run_fixed(&planes, x, y, &mut sa);
                    let b = per_pixel.run_fixed(&planes, x, y, &mut sb);
                    prop_assert_eq!(a, b);
                    prop_assert_eq!(sa, sb);
                    Ok(())
                })
                .unwrap();
        }
    }
}
