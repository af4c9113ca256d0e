//! Triangle setup: per primitive, plane equations of q = 1/w and of u·q, v·q in screen space.
//!
//! Planes are stored relative to vertex 0: f(x, y) = f0 + A·(x − x0) + B·(y − y0), with
//! A = (Δf1·Δy2 − Δf2·Δy1) / (2·area) and B = (Δf2·Δx1 − Δf1·Δx2) / (2·area). Referencing vertex 0
//! keeps the constant term in the range of the vertex values instead of extrapolating to the
//! screen origin.

use super::sampler::Work;
use super::words::Fields;
use super::Fx;
use super::{Checks, Evaluated, Io, Num, Rom, Same, Scratch, Stage};
use crate::cost::{bits, Datapath, Op};
use crate::error::KeyError;
use crate::fixed::check_formats;
use crate::fixed::{from_f32, round_shift, rounding_error_ulps, Format, Rounding};
use crate::signals::{Saturations, Signal};
use crate::units::RecipConfig;
use crate::units::Reciprocal;
use serde::{Deserialize, Serialize};

/// Triangle setup: plane equations of q = 1/w and of u·q, v·q.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetupConfig {
    /// Clip-space x, y, w as received from the trace.
    pub clip_in: Format,
    /// Vertex texture coordinates as received.
    pub attr_in: Format,
    /// q = 1/w per vertex (also the reference value of the q plane).
    pub vertex_q: Format,
    /// Vertex screen positions (sub-pixel precision = frac_bits, at least 1).
    pub screen_xy: Format,
    /// u·q and v·q per vertex (reference values of their planes).
    pub attr_q: Format,
    /// Edge cross products Δf·Δy − Δf·Δy before the division by the area.
    pub grad_num: Format,
    /// 1 / (2·area).
    pub inv_area: Format,
    /// ∂q/∂x, ∂q/∂y.
    pub q_grad: Format,
    /// ∂(u·q)/∂x etc.
    pub attr_grad: Format,
    pub recip: RecipConfig,
}

impl SetupConfig {
    /// The setup unit's operators, one primitive at a time: the vertices' conversions, three
    /// reciprocals of w and the position and attribute products, the edge deltas and twice the
    /// area, its reciprocal, and per plane (q, u·q, v·q) the two gradient cross products and
    /// their products with 1/area.
    pub fn datapath(&self, dp: &mut Datapath) {
        let clip = bits(&self.clip_in);
        let attr = bits(&self.attr_in);
        let q = bits(&self.vertex_q);
        let screen = bits(&self.screen_xy);
        dp.add(
            "x, y, w from float",
            Op::Shift {
                bits: clip,
                range: clip,
            },
            9,
        )
        .round("x, y, w", &self.clip_in, 9)
        .add(
            "u, v from float",
            Op::Shift {
                bits: attr,
                range: attr,
            },
            6,
        )
        .round("u, v", &self.attr_in, 6);
        dp.within("recip q = 1/w", 3, |dp| {
            self.recip.datapath(dp, clip, &self.vertex_q)
        });
        dp.mul("x·q, y·q", clip, q, 6)
            .mul("viewport scale", clip + q, 16, 6)
            .round("screen x, y", &self.screen_xy, 6)
            .mul("u·q, v·q", attr, q, 6)
            .round("u·q, v·q", &self.attr_q, 6)
            .adder("edge deltas", screen + 1, 4)
            .mul("area cross products", screen + 1, screen + 1, 2)
            .adder("2·area", 2 * screen + 3, 1);
        dp.within("recip 1/area", 1, |dp| {
            self.recip.datapath(dp, 2 * screen + 3, &self.inv_area)
        });
        for (plane, f, grad) in [
            ("q", &self.vertex_q, &self.q_grad),
            ("u·q", &self.attr_q, &self.attr_grad),
            ("v·q", &self.attr_q, &self.attr_grad),
        ] {
            let v = bits(f);
            dp.adder(&format!("{plane} deltas"), v + 1, 2)
                .mul(
                    &format!("{plane} gradient cross products"),
                    v + 1,
                    screen + 1,
                    4,
                )
                .adder(&format!("{plane} gradient numerators"), v + screen + 3, 2)
                .round(&format!("{plane} numerators"), &self.grad_num, 2)
                .mul(
                    &format!("{plane} numerator·(1/area)"),
                    bits(&self.grad_num),
                    bits(&self.inv_area),
                    2,
                )
                .round(&format!("{plane} gradients"), grad, 2)
                .reg(&format!("{plane} plane out"), (2 * bits(grad) + v) as u64);
        }
    }

    /// Check every width; keys relative to `setup`.
    pub fn validate(&self) -> Result<(), KeyError> {
        check_formats(&[
            ("clip_in", &self.clip_in, true),
            ("attr_in", &self.attr_in, true),
            ("vertex_q", &self.vertex_q, false),
            ("screen_xy", &self.screen_xy, false),
            ("attr_q", &self.attr_q, true),
            ("grad_num", &self.grad_num, true),
            ("inv_area", &self.inv_area, true),
            ("q_grad", &self.q_grad, true),
            ("attr_grad", &self.attr_grad, true),
        ])?;
        let xy = &self.screen_xy;
        if !(xy.signed && xy.frac_bits >= 1) {
            let message = "must be signed with frac_bits >= 1 (pixel centres sit at .5)";
            return Err(KeyError::new("screen_xy", message));
        }
        if xy.int_bits < 2 {
            let message = format!("= {} is too small (expected >= 2)", xy.int_bits);
            return Err(KeyError::new("screen_xy.int_bits", message));
        }
        self.recip.validate().map_err(|e| e.within("recip"))
    }
}

/// What setup receives per primitive (straight from the trace).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SetupInput {
    /// Clip-space (x, y, z, w) per vertex.
    pub clip: [[f32; 4]; 3],
    /// Normalised texture coordinates per vertex.
    pub uv: [[f32; 2]; 3],
}

impl SetupInput {
    /// Its fields in a test vector word: the trace's binary32 numbers.
    pub fn fields(&mut self, f: &mut dyn Fields) {
        for (i, c) in self.clip.iter_mut().enumerate() {
            f.binary32s(format_args!("v{i}.clip"), c);
        }
        for (i, uv) in self.uv.iter_mut().enumerate() {
            f.binary32s(format_args!("v{i}.uv"), uv);
        }
    }
}

/// A plane f(x, y) = at_ref + dx·(x − x0) + dy·(y − y0).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Plane<T> {
    pub dx: T,
    pub dy: T,
    pub at_ref: T,
}

/// Setup's result: the reference point and three planes.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Planes<T> {
    /// Screen position of vertex 0.
    pub ref_xy: [T; 2],
    pub q: Plane<T>,
    pub uq: Plane<T>,
    pub vq: Plane<T>,
    /// The fixed-point area was zero (or the float area not finite and non-zero): no fragments.
    pub rejected: bool,
}

impl Planes<i64> {
    /// Its fields in a test vector word, named after prefix `p`.
    pub fn fields(&mut self, p: &str, f: &mut dyn Fields) {
        f.nums(
            format_args!("{p}ref_xy"),
            "setup.screen_xy",
            &mut self.ref_xy,
        );
        for (name, plane, grad, at_ref) in [
            ("q", &mut self.q, "setup.q_grad", "setup.vertex_q"),
            ("uq", &mut self.uq, "setup.attr_grad", "setup.attr_q"),
            ("vq", &mut self.vq, "setup.attr_grad", "setup.attr_q"),
        ] {
            f.num(format_args!("{p}{name}.dx"), grad, &mut plane.dx);
            f.num(format_args!("{p}{name}.dy"), grad, &mut plane.dy);
            f.num(format_args!("{p}{name}.at_ref"), at_ref, &mut plane.at_ref);
        }
        f.flag(format_args!("{p}rejected"), &mut self.rejected);
    }
}

/// The built setup unit: formats, its reciprocal unit and the viewport.
#[derive(Clone, Debug)]
pub struct SetupUnit {
    pub cfg: SetupConfig,
    recip: Reciprocal,
    width: u32,
    height: u32,
}

impl SetupUnit {
    pub fn new(cfg: &SetupConfig, width: u32, height: u32) -> Result<Self, KeyError> {
        Ok(SetupUnit {
            cfg: cfg.clone(),
            recip: Reciprocal::new(cfg.recip).map_err(|e| e.within("setup.recip"))?,
            width,
            height,
        })
    }

    pub fn recip(&self) -> &Reciprocal {
        &self.recip
    }

    /// The fixed-point kernel.
    pub fn run_fixed(&self, input: &SetupInput, sat: &mut Saturations) -> Planes<i64> {
        let c = &self.cfg;
        let (cf, qf, sf) = (
            c.clip_in.frac_bits,
            c.vertex_q.frac_bits,
            c.screen_xy.frac_bits,
        );
        let mut q = [0i64; 3];
        let mut sx = [0i64; 3];
        let mut sy = [0i64; 3];
        let mut uq = [0i64; 3];
        let mut vq = [0i64; 3];
        let (w_px, h_px) = (self.width as i128, self.height as i128);
        for i in 0..3 {
            let [x, y, _, w] = input.clip[i];
            let x = from_f32(&c.clip_in, x, sat.slot(Signal::ClipIn)) as i128;
            let y = from_f32(&c.clip_in, y, sat.slot(Signal::ClipIn)) as i128;
            let w = from_f32(&c.clip_in, w, sat.slot(Signal::ClipIn)) as i128;
            q[i] = self
                .recip
                .recip(w, cf, &c.vertex_q, sat.slot(Signal::VertexQ));
            // screen_x = (x·q + 1)·W/2, screen_y = (1 − y·q)·H/2. The NDC value keeps at most
            // NDC_FRAC fraction bits (far finer than any screen format) so the scaling by the
            // viewport stays inside an i128; beyond that the value saturates.
            let nf = (cf + qf).min(NDC_FRAC);
            let ndc_x = round_shift(x * q[i] as i128, cf + qf - nf, Rounding::HalfEven);
            let ndc_y = round_shift(y * q[i] as i128, cf + qf - nf, Rounding::HalfEven);
            let one = 1i128 << nf;
            let scale = |a: i128, px: i128| {
                a.checked_mul(px)
                    .unwrap_or(if a < 0 { i128::MIN } else { i128::MAX })
            };
            sx[i] = c.screen_xy.requantize(
                scale(ndc_x + one, w_px),
                nf + 1,
                sat.slot(Signal::ScreenXy),
            );
            sy[i] = c.screen_xy.requantize(
                scale(one - ndc_y, h_px),
                nf + 1,
                sat.slot(Signal::ScreenXy),
            );
            let [u, v] = input.uv[i];
            let u = from_f32(&c.attr_in, u, sat.slot(Signal::AttrIn)) as i128;
            let v = from_f32(&c.attr_in, v, sat.slot(Signal::AttrIn)) as i128;
            let af = c.attr_in.frac_bits + qf;
            uq[i] = c
                .attr_q
                .requantize(u * q[i] as i128, af, sat.slot(Signal::AttrQ));
            vq[i] = c
                .attr_q
                .requantize(v * q[i] as i128, af, sat.slot(Signal::AttrQ));
        }
        let d = |a: &[i64; 3], k: usize| a[k] as i128 - a[0] as i128;
        let (dx1, dx2, dy1, dy2) = (d(&sx, 1), d(&sx, 2), d(&sy, 1), d(&sy, 2));
        // 2·area, exact at 2·sf fraction bits (saturated only for absurd screen formats).
        let area2 = cross(dx1, dy2, dx2, dy1);
        let mut planes = Planes {
            ref_xy: [sx[0], sy[0]],
            ..Default::default()
        };
        if area2 == 0 {
            planes.rejected = true;
            return planes;
        }
        let inv = self
            .recip
            .recip(area2, 2 * sf, &c.inv_area, sat.slot(Signal::InvArea)) as i128;
        let plane =
            |f: &[i64; 3], f_frac: u32, grad: &Format, sig: Signal, sat: &mut Saturations| {
                let (df1, df2) = (d(f, 1), d(f, 2));
                let nf = f_frac + sf;
                let num_x =
                    c.grad_num
                        .requantize(cross(df1, dy2, df2, dy1), nf, sat.slot(Signal::GradNum));
                let num_y =
                    c.grad_num
                        .requantize(cross(df2, dx1, df1, dx2), nf, sat.slot(Signal::GradNum));
                let pf = c.grad_num.frac_bits + c.inv_area.frac_bits;
                Plane {
                    dx: grad.requantize(num_x as i128 * inv, pf, sat.slot(sig)),
                    dy: grad.requantize(num_y as i128 * inv, pf, sat.slot(sig)),
                    at_ref: f[0],
                }
            };
        planes.q = plane(&q, qf, &c.q_grad, Signal::QGrad, sat);
        planes.uq = plane(&uq, c.attr_q.frac_bits, &c.attr_grad, Signal::AttrGrad, sat);
        planes.vq = plane(&vq, c.attr_q.frac_bits, &c.attr_grad, Signal::AttrGrad, sat);
        planes
    }

    /// The float reference: the same algorithm in f64.
    pub fn run_float(&self, input: &SetupInput) -> Planes<f64> {
        float_setup(input, self.width, self.height)
    }

    /// Dequantize fixed planes (for reports and as the next stage's shadow input).
    pub fn to_f64(&self, p: &Planes<i64>) -> Planes<f64> {
        let c = &self.cfg;
        let pl = |p: &Plane<i64>, g: &Format, r: &Format| Plane {
            dx: g.to_f64(p.dx),
            dy: g.to_f64(p.dy),
            at_ref: r.to_f64(p.at_ref),
        };
        Planes {
            ref_xy: [
                c.screen_xy.to_f64(p.ref_xy[0]),
                c.screen_xy.to_f64(p.ref_xy[1]),
            ],
            q: pl(&p.q, &c.q_grad, &c.vertex_q),
            uq: pl(&p.uq, &c.attr_grad, &c.attr_q),
            vq: pl(&p.vq, &c.attr_grad, &c.attr_q),
            rejected: p.rejected,
        }
    }

    /// First-order bound on |fixed − float| for each gradient (in value units), from the roundings
    /// this stage makes, evaluated at the float values. Doubled to cover second-order terms.
    /// Returns (q gradient bound, attribute gradient bound).
    pub fn local_bound(&self, input: &SetupInput, float: &Planes<f64>) -> (f64, f64) {
        let c = &self.cfg;
        let e = |f: &Format| rounding_error_ulps(f.rounding) * f.ulp();
        let eps_r = self.recip.max_rel_error();
        let (w_px, h_px) = (self.width as f64, self.height as f64);
        let mut e_q = [0.0; 3];
        let mut e_xy = [0.0f64; 3];
        let mut e_attr = [0.0f64; 3];
        let mut qv = [0.0; 3];
        for i in 0..3 {
            let [x, y, _, w] = input.clip[i].map(|v| v as f64);
            let q = 1.0 / w;
            qv[i] = q;
            e_q[i] = q * q * e(&c.clip_in) + eps_r * q + e(&c.vertex_q);
            let ex = 0.5 * w_px * (x.abs() * e_q[i] + q * e(&c.clip_in)) + e(&c.screen_xy);
            let ey = 0.5 * h_px * (y.abs() * e_q[i] + q * e(&c.clip_in)) + e(&c.screen_xy);
            e_xy[i] = ex.max(ey);
            let [u, v] = input.uv[i].map(|v| (v as f64).abs());
            e_attr[i] = u.max(v) * e_q[i] + q * e(&c.attr_in) + e(&c.attr_q);
        }
        let (xs, ys) = screen_positions(input, self.width, self.height);
        let dx = [xs[1] - xs[0], xs[2] - xs[0]];
        let dy = [ys[1] - ys[0], ys[2] - ys[0]];
        let e_pos = 2.0 * e_xy.iter().cloned().fold(0.0, f64::max);
        let area2 = dx[0] * dy[1] - dx[1] * dy[0];
        let span = dx[0].abs() + dx[1].abs() + dy[0].abs() + dy[1].abs();
        let inv = 1.0 / area2;
        let e_area = e_pos * span;
        let e_inv = inv * inv * e_area + eps_r * inv.abs() + e(&c.inv_area);
        let grad_bound = |vals: [f64; 3], e_f: f64, grad: &Format, g_max: f64| {
            let df = [vals[1] - vals[0], vals[2] - vals[0]];
            let num = (df[0] * dy[1] - df[1] * dy[0])
                .abs()
                .max((df[1] * dx[0] - df[0] * dx[1]).abs());
            let e_num = 2.0 * e_f * span + e_pos * (df[0].abs() + df[1].abs()) + e(&c.grad_num);
            let b = e_num * inv.abs() + num * e_inv + e(grad);
            2.0 * b + g_max * super::F64_SLACK * 16.0
        };
        let e_qmax = e_q.iter().cloned().fold(0.0, f64::max);
        let e_amax = e_attr.iter().cloned().fold(0.0, f64::max);
        let gq = float.q.dx.abs().max(float.q.dy.abs());
        let ga = [float.uq.dx, float.uq.dy, float.vq.dx, float.vq.dy]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let uqv = [0, 1, 2].map(|i| qv[i] * input.uv[i][0] as f64);
        let vqv = [0, 1, 2].map(|i| qv[i] * input.uv[i][1] as f64);
        let attr_b = grad_bound(uqv, e_amax, &c.attr_grad, ga).max(grad_bound(
            vqv,
            e_amax,
            &c.attr_grad,
            ga,
        ));
        (grad_bound(qv, e_qmax, &c.q_grad, gq), attr_b)
    }
}

/// Fraction bits kept by the NDC product x·q before the viewport scaling.
const NDC_FRAC: u32 = 64;

/// a·b − c·d, exact whenever the result fits an i128 (the products may not), else saturated to
/// the sign of the exact result (the requantization that follows then saturates and counts it).
#[inline]
fn cross(a: i128, b: i128, c: i128, d: i128) -> i128 {
    if let (Some(p), Some(q)) = (a.checked_mul(b), c.checked_mul(d)) {
        if let Some(r) = p.checked_sub(q) {
            return r;
        }
    }
    // Exact 256-bit arithmetic on sign and magnitude.
    let neg_p = (a < 0) != (b < 0) && a != 0 && b != 0;
    let neg_q = (c < 0) != (d < 0) && c != 0 && d != 0;
    let (p, q) = (
        wide_mul(a.unsigned_abs(), b.unsigned_abs()),
        wide_mul(c.unsigned_abs(), d.unsigned_abs()),
    );
    // r = ±p ∓ q: the magnitude and sign of the difference.
    let (mag, negative) = if neg_p != neg_q {
        let (lo, carry) = p.1.overflowing_add(q.1);
        ((p.0 + q.0 + carry as u128, lo), neg_p)
    } else if p >= q {
        let (lo, borrow) = p.1.overflowing_sub(q.1);
        ((p.0 - q.0 - borrow as u128, lo), neg_p)
    } else {
        let (lo, borrow) = q.1.overflowing_sub(p.1);
        ((q.0 - p.0 - borrow as u128, lo), !neg_p)
    };
    match (mag.0, negative) {
        (0, false) if mag.1 <= i128::MAX as u128 => mag.1 as i128,
        (0, true) if mag.1 <= i128::MAX as u128 + 1 => (mag.1 as i128).wrapping_neg(),
        (_, false) => i128::MAX,
        (_, true) => i128::MIN,
    }
}

/// The full 256-bit product of two u128 as (high, low) words: ordered like the product.
fn wide_mul(a: u128, b: u128) -> (u128, u128) {
    let (a1, a0) = (a >> 64, a & u64::MAX as u128);
    let (b1, b0) = (b >> 64, b & u64::MAX as u128);
    let (lo, mid1, mid2, hi) = (a0 * b0, a1 * b0, a0 * b1, a1 * b1);
    let (mid, carry_mid) = mid1.overflowing_add(mid2);
    let (lo2, carry_lo) = lo.overflowing_add(mid << 64);
    let hi2 = hi + (mid >> 64) + ((carry_mid as u128) << 64) + carry_lo as u128;
    (hi2, lo2)
}

fn screen_positions(input: &SetupInput, width: u32, height: u32) -> ([f64; 3], [f64; 3]) {
    let mut xs = [0.0; 3];
    let mut ys = [0.0; 3];
    for i in 0..3 {
        let [x, y, _, w] = input.clip[i].map(|v| v as f64);
        let q = 1.0 / w;
        xs[i] = (x * q + 1.0) * 0.5 * width as f64;
        ys[i] = (1.0 - y * q) * 0.5 * height as f64;
    }
    (xs, ys)
}

/// The float reference setup.
pub fn float_setup(input: &SetupInput, width: u32, height: u32) -> Planes<f64> {
    let (xs, ys) = screen_positions(input, width, height);
    let q: [f64; 3] = [0, 1, 2].map(|i| 1.0 / input.clip[i][3] as f64);
    let uq = [0, 1, 2].map(|i| input.uv[i][0] as f64 * q[i]);
    let vq = [0, 1, 2].map(|i| input.uv[i][1] as f64 * q[i]);
    let (dx1, dx2, dy1, dy2) = (xs[1] - xs[0], xs[2] - xs[0], ys[1] - ys[0], ys[2] - ys[0]);
    let area2 = dx1 * dy2 - dx2 * dy1;
    let mut planes = Planes {
        ref_xy: [xs[0], ys[0]],
        ..Default::default()
    };
    if area2 == 0.0 || !area2.is_finite() {
        planes.rejected = true;
        return planes;
    }
    let inv = 1.0 / area2;
    let plane = |f: &[f64; 3]| {
        let (df1, df2) = (f[1] - f[0], f[2] - f[0]);
        Plane {
            dx: (df1 * dy2 - df2 * dy1) * inv,
            dy: (df2 * dx1 - df1 * dx2) * inv,
            at_ref: f[0],
        }
    };
    planes.q = plane(&q);
    planes.uq = plane(&uq);
    planes.vq = plane(&vq);
    planes
}

impl Stage for SetupUnit {
    const NAME: &'static str = "setup";
    type Ctx<'a> = ();
    type In = Same<SetupInput>;
    type Out = Planes<Num>;
    const UNIT: &'static str = "setup";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        x.fields(f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        y.fields("", f);
    }

    #[inline(always)]
    fn fixed<W: Work>(&self, _: (), x: &SetupInput, io: &mut Io<'_, W>) -> Planes<i64> {
        self.run_fixed(x, io.sat)
    }

    fn float(&self, _: (), x: &SetupInput, _: &mut Scratch) -> Planes<f64> {
        self.run_float(x)
    }

    fn roms(&self) -> Vec<Rom> {
        vec![self.recip.rom()]
    }

    fn dequantize(&self, y: &Planes<i64>) -> Planes<f64> {
        self.to_f64(y)
    }

    /// The plane gradients. Setup's inputs are the trace's, so its shadow is the float reference
    /// itself; a primitive rejected by one system only is a decision (its quads are skipped).
    fn check<C: Checks>(&self, _: (), r: &Evaluated<'_, Self>, c: &mut C) {
        let (fx, fl, dq) = (r.fixed, r.float, r.dequantized);
        if fx.rejected || fl.rejected {
            if fx.rejected != fl.rejected {
                c.local(Signal::QGrad, f64::INFINITY, 0.0, true);
            }
            return;
        }
        let (bq, ba) = self.local_bound(r.float_in, fl);
        let cfg = &self.cfg;
        let (q, a) = (Signal::QGrad, Signal::AttrGrad);
        for (sig, fmt, fixed, float, deq, bound) in [
            (q, &cfg.q_grad, fx.q.dx, fl.q.dx, dq.q.dx, bq),
            (q, &cfg.q_grad, fx.q.dy, fl.q.dy, dq.q.dy, bq),
            (a, &cfg.attr_grad, fx.uq.dx, fl.uq.dx, dq.uq.dx, ba),
            (a, &cfg.attr_grad, fx.uq.dy, fl.uq.dy, dq.uq.dy, ba),
            (a, &cfg.attr_grad, fx.vq.dx, fl.vq.dx, dq.vq.dx, ba),
            (a, &cfg.attr_grad, fx.vq.dy, fl.vq.dy, dq.vq.dy, ba),
        ] {
            c.end_to_end(sig, fmt, fixed, float);
            c.local(sig, (deq - float).abs(), bound, false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;

    fn tri() -> SetupInput {
        SetupInput {
            clip: [
                [-0.5, -0.5, 0.0, 1.0],
                [1.0, -1.0, 0.0, 2.0],
                [0.0, 2.0, 0.0, 4.0],
            ],
            uv: [[0.0, 0.0], [2.0, 0.0], [0.0, 3.0]],
        }
    }

    /// Evaluate a float plane at a screen point.
    fn at(p: &Plane<f64>, r: [f64; 2], x: f64, y: f64) -> f64 {
        p.at_ref + p.dx * (x - r[0]) + p.dy * (y - r[1])
    }

    #[test]
    fn float_planes_reproduce_vertex_values() {
        let input = tri();
        let p = float_setup(&input, 64, 32);
        let (xs, ys) = screen_positions(&input, 64, 32);
        for i in 0..3 {
            let q = 1.0 / input.clip[i][3] as f64;
            assert!((at(&p.q, p.ref_xy, xs[i], ys[i]) - q).abs() < 1e-12);
            let u = at(&p.uq, p.ref_xy, xs[i], ys[i]) / at(&p.q, p.ref_xy, xs[i], ys[i]);
            assert!((u - input.uv[i][0] as f64).abs() < 1e-12);
        }
    }

    #[test]
    fn fixed_planes_within_local_bound_at_every_preset() {
        for name in ["vulkan-core", "vulkan-1.4", "d3d11", "wide"] {
            let cfg = preset(name).unwrap();
            let unit = SetupUnit::new(&cfg.setup, 64, 32).unwrap();
            let input = tri();
            let mut sat = Saturations::default();
            let fx = unit.to_f64(&unit.run_fixed(&input, &mut sat));
            let fl = unit.run_float(&input);
            let (bq, ba) = unit.local_bound(&input, &fl);
            assert_eq!(sat.total(), 0, "{name}");
            for (a, b, bound) in [
                (fx.q.dx, fl.q.dx, bq),
                (fx.q.dy, fl.q.dy, bq),
                (fx.uq.dx, fl.uq.dx, ba),
                (fx.vq.dy, fl.vq.dy, ba),
            ] {
                assert!(
                    (a - b).abs() <= bound,
                    "{name}: {a} vs {b}, bound {bound:e}"
                );
                // The bound is meaningful: far below the value itself.
                assert!(
                    bound < 1e-2 * b.abs().max(1e-3),
                    "{name}: bound {bound:e} for {b}"
                );
            }
        }
    }

    #[test]
    fn cross_products_saturate_with_the_right_sign() {
        let big = 1i128 << 100;
        assert_eq!(cross(3, 4, 2, 5), 2);
        assert_eq!(cross(big, big, 1, 1), i128::MAX);
        assert_eq!(cross(1, 1, big, big), i128::MIN);
        // The products overflow, the result fits: exact.
        assert_eq!(cross(big, big, big, big - 1), big);
        assert_eq!(cross(-big, big, big, -(big - 1)), -big);
        assert_eq!(cross(big, big, -big, big), i128::MAX);
        assert_eq!(wide_mul(u128::MAX, 2), (1, u128::MAX - 1));
    }

    #[test]
    fn degenerate_triangle_is_rejected_not_divided() {
        let cfg = preset("d3d11").unwrap();
        let unit = SetupUnit::new(&cfg.setup, 64, 64).unwrap();
        let mut input = tri();
        input.clip[2] = input.clip[1];
        let mut sat = Saturations::default();
        assert!(unit.run_fixed(&input, &mut sat).rejected);
        assert!(unit.run_float(&input).rejected);
    }
}
