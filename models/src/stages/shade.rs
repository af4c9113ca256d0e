//! The shading stage of bumped, environment-mapped surfaces: the perturbed normal
//! n' = normalize(n̂ + f_u·t_u + f_v·t_v), the reflected direction r = 2(n'·v)·n' − v with its
//! derivatives along the bump vector (∂r/∂f = 2[(t·v)·n' + (n'·v)·t], first order, what the
//! environment footprint needs), and the final radiance
//!   L = albedo·(ambient + light·max(0, n'·l)) + reflectance·E,
//! with albedo the filtered colour texel / 255 and E the filtered environment radiance, plus
//! specular·light·H, H the Blinn-Phong highlight with roughness ([`ShadeUnit::highlight_fixed`]).
//!
//! The fixed twin keeps n', r at the vector format, ∂r/∂f at the tangent format and L at the
//! radiance format, one rounding each (products summed exactly in i128 first).

use super::frame::LocalFrame;
use crate::config::EffectsConfig;
use crate::fixed::{div_round, from_f32, Format, WideQuantizer};
use crate::signals::{Saturations, Signal};
use crate::units::sqrt::sqrt_ratio;
use crate::units::vector::{self, IVec3};

/// The lighting of a material, in the trace as f32.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Lighting {
    /// Radiance added to every albedo.
    pub ambient: [f32; 3],
    /// Directional light radiance and its unit direction (towards the light, eye space).
    pub light: [f32; 3],
    pub light_dir: [f32; 3],
    /// Weight of the environment reflection.
    pub reflectance: [f32; 3],
    /// Weight of the light's Blinn-Phong highlight (0: no highlight stage).
    #[serde(default, skip_serializing_if = "is_zero3")]
    pub specular: [f32; 3],
    /// The Blinn-Phong exponent s (an integer: the fixed power is a multiplier loop).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub shininess: u32,
}

fn is_zero3(x: &[f32; 3]) -> bool {
    *x == [0.0; 3]
}

fn is_zero(x: &u32) -> bool {
    *x == 0
}

impl Lighting {
    /// Whether the highlight stage runs.
    pub fn has_highlight(&self) -> bool {
        self.specular != [0.0; 3] && self.light != [0.0; 3]
    }
}

/// The lighting in fixed point.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LightingFixed {
    pub ambient: [i64; 3],
    pub light: [i64; 3],
    pub light_dir: IVec3,
    pub reflectance: [i64; 3],
    pub specular: [i64; 3],
    pub shininess: u32,
}

/// The perturbed normal and the reflection.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Surface<T> {
    pub normal: [T; 3],
    pub r: [T; 3],
    pub dr_du: [T; 3],
    pub dr_dv: [T; 3],
}

/// The built shading unit.
#[derive(Clone, Debug)]
pub struct ShadeUnit {
    pub vector: Format,
    pub tangent: Format,
    pub bump: Format,
    pub radiance: Format,
    pub color: Format,
    pub highlight: super::shading::ShadingConfig,
    pub roughness: super::roughness::RoughnessConfig,
    pub mode: super::bump::RoughnessMode,
    /// The reflection r from frac 3·vector into the vector format.
    r_out: WideQuantizer,
    /// ∂r/∂f from frac tangent + 2·vector into the tangent format.
    dr_out: WideQuantizer,
}

impl ShadeUnit {
    pub fn new(e: &EffectsConfig, color: Format) -> Self {
        let (fv, ft) = (e.vector.frac_bits, e.tangent.frac_bits);
        ShadeUnit {
            r_out: WideQuantizer::new(3 * fv, e.vector, 127).narrow_when_fits(),
            dr_out: WideQuantizer::new(ft + 2 * fv, e.tangent, 127).narrow_when_fits(),
            vector: e.vector,
            tangent: e.tangent,
            bump: e.roughness.bump,
            radiance: e.radiance,
            color,
            highlight: e.shading,
            roughness: e.roughness,
            mode: e.roughness_mode,
        }
    }

    /// The Blinn-Phong highlight with roughness (math.md, "Shading with roughness"), default
    /// scale with the lobe's energy kept, at `shading.out`: h = normalize(l + v); the tangent
    /// frame (e1, e2) of n' from t_u; K in that frame, K_o = B·K·Bᵀ with B the axes' components;
    /// iso: λ² = 1 + s·λmax(K_o), anisotropic: cos²α' = c(|d|² + s·dᵀK_o·d)/(c(|d|² + s·q) + |d|⁴),
    /// one exact division each; the power (cos²α')^(s/2) by repeated squaring (one rounding per
    /// multiply) and √ for odd s; times the energy 1/λ² or 1/√det(I + s·K_o).
    pub fn highlight_fixed(
        &self,
        frames: &super::frame::FrameUnit,
        su: &Surface<i64>,
        fr: &LocalFrame<i64>,
        k: &super::roughness::Cov<i64>,
        light: &LightingFixed,
        sat: &mut Saturations,
    ) -> i64 {
        use super::bump::RoughnessMode;
        let hc = &self.highlight;
        let (fv, ft, fk) = (
            self.vector.frac_bits,
            self.tangent.frac_bits,
            self.roughness.cov.frac_bits,
        );
        let (fc, fo) = (hc.cos.frac_bits, hc.out.frac_bits);
        let slot = Signal::ShadeHighlight;
        let n = su.normal;
        let hw = [0, 1, 2].map(|i| light.light_dir[i] as i128 + fr.view[i] as i128);
        let Some(h) = vector::normalize(hw, &self.vector, sat.slot(slot)) else {
            return 0;
        };
        // e1 ∥ t_u − (t_u·n)·n at frac ft + 2·fv, e2 = n × e1.
        let tn = vector::dot(fr.t_u, n); // ft + fv
        let ew = [0, 1, 2].map(|i| ((fr.t_u[i] as i128) << (2 * fv)) - tn * n[i] as i128);
        let (e1, e2) = match vector::normalize(ew, &self.vector, sat.slot(slot)) {
            Some(e1) => {
                let e2 =
                    vector::cross(n, e1).map(|x| self.vector.requantize(x, 2 * fv, sat.slot(slot)));
                (e1, e2)
            }
            None => frames.duff_fixed(n, sat),
        };
        let cos = |a: IVec3, sat: &mut Saturations| {
            hc.cos.requantize(vector::dot(a, h), 2 * fv, sat.slot(slot))
        };
        let c = cos(n, sat);
        if c <= 0 {
            return 0;
        }
        let d = [cos(e1, sat), cos(e2, sat)];
        let sh = light.shininess;
        // K in the frame: B = [[e1·t_u, e1·t_v], [e2·t_u, e2·t_v]] at ft; K_o = B·K·Bᵀ at fk.
        let b = |e: IVec3, t: IVec3, sat: &mut Saturations| {
            self.tangent
                .requantize(vector::dot(e, t), fv + ft, sat.slot(slot)) as i128
        };
        let bm = [
            [b(e1, fr.t_u, sat), b(e1, fr.t_v, sat)],
            [b(e2, fr.t_u, sat), b(e2, fr.t_v, sat)],
        ];
        let km = [
            [k.k11 as i128, k.k12 as i128],
            [k.k12 as i128, k.k22 as i128],
        ];
        let cov = &self.roughness.cov;
        let mut bk = [[0i128; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                bk[i][j] = cov.requantize(
                    bm[i][0] * km[0][j] + bm[i][1] * km[1][j],
                    ft + fk,
                    sat.slot(slot),
                ) as i128;
            }
        }
        let ko = |i: usize, j: usize, sat: &mut Saturations| {
            cov.requantize(
                bk[i][0] * bm[j][0] + bk[i][1] * bm[j][1],
                fk + ft,
                sat.slot(slot),
            )
        };
        let kf = super::roughness::Cov {
            k11: ko(0, 0, sat),
            k12: ko(0, 1, sat),
            k22: ko(1, 1, sat),
        };
        let out = &hc.out;
        let (cos2, energy) = match self.mode {
            RoughnessMode::Iso => {
                let sigma = self.roughness.sqrt_lambda_max_fixed(&kf, sat.slot(slot));
                let fd = self.roughness.factor.frac_bits;
                let s2 = (sigma as i128 * sigma as i128) as i64; // frac 2·fd
                let l2 = hc.lambda2_fixed(sh, s2, &Format::new(4, 2 * fd, false), sat.slot(slot));
                (
                    hc.iso_cos2_fixed(c, l2, sat.slot(slot)),
                    hc.energy_fixed(l2, sat.slot(slot)),
                )
            }
            _ => {
                let c2 = c as i128 * c as i128; // 2·fc
                let dd = d[0] as i128 * d[0] as i128 + d[1] as i128 * d[1] as i128; // 2·fc
                                                                                    // 1/√det(I + s·K_o): det at 2·fk, ≥ 1 for positive semi-definite K.
                let one = 1i128 << fk;
                let s_ = sh as i128;
                let det = (one + s_ * kf.k11 as i128) * (one + s_ * kf.k22 as i128)
                    - s_ * s_ * kf.k12 as i128 * kf.k12 as i128;
                let det = det.max(one * one) as u128;
                let e = sqrt_ratio(1u128 << (2 * fo + 2 * fk).min(126), det, out.rounding);
                let energy = out.fit(e as i128, sat.slot(slot));
                let cos2 = if dd == 0 {
                    // h = n': α = 0, so α' = 0.
                    out.fit(1i128 << fo, sat.slot(slot))
                } else {
                    let q = kf.k11 as i128 * d[0] as i128 * d[0] as i128
                        + 2 * kf.k12 as i128 * d[0] as i128 * d[1] as i128
                        + kf.k22 as i128 * d[1] as i128 * d[1] as i128; // 2·fc + fk
                    let inner = (dd << fk) + sh as i128 * q.max(0); // 2·fc + fk
                                                                    // c²·inner against |d|⁴·2^fk, both scaled down by the same 2^−2·min(fc, 8).
                    let g = fc.min(8);
                    let num = (c2 >> g) * (inner >> g);
                    let d4 = ((dd >> g) * (dd >> g)) << fk;
                    let den = num + d4;
                    if den > 0 {
                        out.fit(div_round(num << fo, den, out.rounding), sat.slot(slot))
                    } else {
                        0
                    }
                };
                (cos2, energy)
            }
        };
        // (cos²α')^(s/2) by repeated squaring, one rounding per multiply.
        let mul = |a: i64, b: i64, sat: &mut Saturations| {
            out.requantize(a as i128 * b as i128, 2 * fo, sat.slot(slot))
        };
        let mut result = out.fit(1i128 << fo, sat.slot(slot));
        let mut base = cos2;
        let mut e = sh / 2;
        while e > 0 {
            if e & 1 == 1 {
                result = mul(result, base, sat);
            }
            e >>= 1;
            if e > 0 {
                base = mul(base, base, sat);
            }
        }
        if sh % 2 == 1 {
            let r = crate::units::sqrt::sqrt_fixed(cos2 as i128, fo, out, sat.slot(slot));
            result = mul(result, r, sat);
        }
        mul(result, energy, sat)
    }

    /// The lighting at the model's widths (light direction normalised).
    pub fn lighting_fixed(&self, l: &Lighting, sat: &mut Saturations) -> LightingFixed {
        let rad = |x: [f32; 3], sat: &mut Saturations| {
            x.map(|c| from_f32(&self.radiance, c, sat.slot(Signal::ShadeRadiance)))
        };
        let dir = l
            .light_dir
            .map(|c| from_f32(&self.vector, c, sat.slot(Signal::ShadeVector)) as i128);
        LightingFixed {
            ambient: rad(l.ambient, sat),
            light: rad(l.light, sat),
            light_dir: vector::normalize(dir, &self.vector, sat.slot(Signal::ShadeVector))
                .unwrap_or([0; 3]),
            reflectance: rad(l.reflectance, sat),
            specular: rad(l.specular, sat),
            shininess: l.shininess,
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
        let n = vector::normalize(wide, &self.vector, sat.slot(slot)).unwrap_or(fr.n);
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

    /// L = albedo·(ambient + light·max(0, n'·l)) + reflectance·E at the radiance format. The
    /// colour is at the sampler's colour format (texel units 0..=255), E at `env` format.
    #[allow(clippy::too_many_arguments)]
    pub fn radiance_fixed(
        &self,
        s: &Surface<i64>,
        light: &LightingFixed,
        color: &[i64; 4],
        env: &[i64; 3],
        env_fmt: &Format,
        highlight: i64,
        sat: &mut Saturations,
    ) -> [i64; 3] {
        let fv = self.vector.frac_bits;
        let fr = self.radiance.frac_bits;
        let fc = self.color.frac_bits;
        let fe = env_fmt.frac_bits;
        let ndl = vector::dot(s.normal, light.light_dir).max(0); // frac 2·fv
        [0, 1, 2].map(|ch| {
            // irradiance = ambient + light·(n'·l) at frac fr + 2·fv.
            let irr = ((light.ambient[ch] as i128) << (2 * fv)) + light.light[ch] as i128 * ndl;
            // albedo·irr = colour·irr/255 at frac fc + fr + 2·fv.
            let diffuse = div_round(color[ch] as i128 * irr, 255, self.radiance.rounding);
            let diffuse_frac = fc + fr + 2 * fv;
            // reflectance·E at frac fr + fe, brought to the diffuse term's fraction.
            let spec = light.reflectance[ch] as i128 * env[ch] as i128;
            let (sum, frac) =
                crate::stages::interp::align_add(diffuse, diffuse_frac, spec, fr + fe);
            // specular·light·H at frac 2·fr + fh.
            let fh = self.highlight.out.frac_bits;
            let hl = light.specular[ch] as i128 * light.light[ch] as i128 * highlight as i128;
            let (sum, frac) = crate::stages::interp::align_add(sum, frac, hl, 2 * fr + fh);
            self.radiance
                .requantize(sum, frac, sat.slot(Signal::ShadeRadiance))
        })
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

/// Float twin of [`ShadeUnit::highlight_fixed`].
pub fn highlight_f64(
    su: &Surface<f64>,
    fr: &LocalFrame<f64>,
    k: &super::roughness::Cov<f64>,
    light: &Lighting,
    mode: super::bump::RoughnessMode,
) -> f64 {
    use super::frame::{cross, dot};
    use super::shading::{aniso_highlight_f64, iso_highlight_f64, RoughnessScale};
    let unit = |v: [f64; 3]| {
        let l = dot(v, v).sqrt();
        (l > 0.0 && l.is_finite()).then(|| v.map(|x| x / l))
    };
    let n = su.normal;
    let ld = unit(light.light_dir.map(|x| x as f64)).unwrap_or([0.0; 3]);
    let Some(h) = unit([0, 1, 2].map(|i| ld[i] + fr.view[i])) else {
        return 0.0;
    };
    let tn = dot(fr.t_u, n);
    let (e1, e2) = match unit([0, 1, 2].map(|i| fr.t_u[i] - tn * n[i])) {
        Some(e1) => (e1, cross(n, e1)),
        None => super::frame::duff_basis(n),
    };
    let hf = [dot(h, e1), dot(h, e2), dot(h, n)];
    if !(hf[2] > 0.0) {
        return 0.0;
    }
    let bm = [
        [dot(e1, fr.t_u), dot(e1, fr.t_v)],
        [dot(e2, fr.t_u), dot(e2, fr.t_v)],
    ];
    let km = [[k.k11, k.k12], [k.k12, k.k22]];
    let mut bk = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            bk[i][j] = bm[i][0] * km[0][j] + bm[i][1] * km[1][j];
        }
    }
    let ko = |i: usize, j: usize| bk[i][0] * bm[j][0] + bk[i][1] * bm[j][1];
    let kf = super::roughness::Cov {
        k11: ko(0, 0),
        k12: ko(0, 1),
        k22: ko(1, 1),
    };
    let s = light.shininess as f64;
    match mode {
        super::bump::RoughnessMode::Iso => iso_highlight_f64(
            hf[2].min(1.0),
            s,
            super::roughness::lambda_max_f64(&kf),
            RoughnessScale::Variance,
        ),
        _ => aniso_highlight_f64(hf, &kf, s, RoughnessScale::Variance),
    }
}

/// Float twin of [`ShadeUnit::radiance_fixed`] (colour in texel units 0..=255).
pub fn radiance_f64(
    s: &Surface<f64>,
    light: &Lighting,
    color: &[f64; 4],
    env: &[f64; 3],
    highlight: f64,
) -> [f64; 3] {
    let ld = light.light_dir.map(|x| x as f64);
    let ll = super::frame::dot(ld, ld).sqrt();
    let ld = if ll > 0.0 {
        ld.map(|x| x / ll)
    } else {
        [0.0; 3]
    };
    let ndl = super::frame::dot(s.normal, ld).max(0.0);
    [0, 1, 2].map(|ch| {
        let irr = light.ambient[ch] as f64 + light.light[ch] as f64 * ndl;
        color[ch] / 255.0 * irr
            + light.reflectance[ch] as f64 * env[ch]
            + light.specular[ch] as f64 * light.light[ch] as f64 * highlight
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::EffectsConfig;
    use crate::stages::bump::RoughnessMode;
    use crate::stages::frame::FrameUnit;
    use crate::stages::roughness::Cov;

    fn setup(mode: RoughnessMode) -> (ShadeUnit, FrameUnit, EffectsConfig) {
        let cfg = EffectsConfig {
            roughness_mode: mode,
            ..EffectsConfig::default()
        };
        let unit = ShadeUnit::new(&cfg, Format::new(8, 8, false));
        let frames = FrameUnit::new(&cfg, Format::new(14, 40, true));
        (unit, frames, cfg)
    }

    /// A flat surface facing +z, the eye along `view`, the light along `light`.
    fn scene(view: [f64; 3], light: [f32; 3], s: u32) -> (LocalFrame<f64>, Surface<f64>, Lighting) {
        let l = |v: [f64; 3]| {
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / n)
        };
        let fr = LocalFrame {
            n: [0.0, 0.0, 1.0],
            t_u: [1.0, 0.0, 0.0],
            t_v: [0.0, 1.0, 0.0],
            view: l(view),
            fallback: false,
        };
        let su = surface_f64(&fr, [0.0, 0.0]);
        let lighting = Lighting {
            light: [1.0; 3],
            light_dir: light,
            specular: [1.0; 3],
            shininess: s,
            ..Lighting::default()
        };
        (fr, su, lighting)
    }

    fn fixed_of(
        unit: &ShadeUnit,
        frames: &FrameUnit,
        cfg: &EffectsConfig,
        fr: &LocalFrame<f64>,
        k: &Cov<f64>,
        lighting: &Lighting,
    ) -> f64 {
        let v =
            |x: [f64; 3], f: &Format| x.map(|c| crate::fixed::grid_of_f64(f, c).unwrap() as i64);
        let fx = LocalFrame {
            n: v(fr.n, &cfg.vector),
            t_u: v(fr.t_u, &cfg.tangent),
            t_v: v(fr.t_v, &cfg.tangent),
            view: v(fr.view, &cfg.vector),
            fallback: false,
        };
        let mut sat = Saturations::default();
        let su = unit.surface_fixed(&fx, [0, 0], &mut sat);
        let lf = unit.lighting_fixed(lighting, &mut sat);
        let q = |x: f64| crate::fixed::grid_of_f64(&cfg.roughness.cov, x).unwrap() as i64;
        let kf = Cov {
            k11: q(k.k11),
            k12: q(k.k12),
            k22: q(k.k22),
        };
        let h = unit.highlight_fixed(frames, &su, &fx, &kf, &lf, &mut sat);
        assert_eq!(sat.total(), 0);
        cfg.shading.out.to_f64(h)
    }

    #[test]
    fn highlight_without_roughness_is_blinn_phong() {
        let (unit, frames, cfg) = setup(RoughnessMode::Aniso);
        for (view, light, s) in [
            ([0.3, 0.0, 1.0], [-0.2f32, 0.1, 1.0], 40u32),
            ([0.0, 0.5, 1.0], [0.0, 0.4, 1.0], 7),
        ] {
            let (fr, su, lt) = scene(view, light, s);
            let h = highlight_f64(&su, &fr, &Cov::default(), &lt, RoughnessMode::Aniso);
            // cos α = n·h for the half vector h.
            let lv = light.map(|x| x as f64);
            let ll = (lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2]).sqrt();
            let hv = [0, 1, 2].map(|i| lv[i] / ll + fr.view[i]);
            let c = hv[2] / (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt();
            assert!(
                (h - c.powi(s as i32)).abs() < 1e-12,
                "{h} vs {}",
                c.powi(s as i32)
            );
            let hf = fixed_of(&unit, &frames, &cfg, &fr, &Cov::default(), &lt);
            assert!(
                (hf - h).abs()
                    < (s as f64 + 8.0) * cfg.shading.out.ulp()
                        + 4.0 * s as f64 * cfg.shading.cos.ulp(),
                "{hf} vs {h}"
            );
        }
    }

    /// A chain without a bump map has no tangent axes: its surface is n̂ itself with n̂'s
    /// reflection (no dependence on f), and its highlight (K = 0, the frame from the fallback
    /// basis) is Blinn-Phong, in both number systems.
    #[test]
    fn an_unbumped_surface_reflects_and_highlights_without_axes() {
        for mode in [RoughnessMode::Off, RoughnessMode::Iso, RoughnessMode::Aniso] {
            let (unit, frames, cfg) = setup(mode);
            for (view, light, s) in [
                ([0.3, 0.0, 1.0], [-0.2f32, 0.1, 1.0], 40u32),
                ([0.0, 0.5, 1.0], [0.0, 0.4, 1.0], 7),
                ([-0.4, 0.2, 0.6], [0.5, -0.3, 1.0], 12),
            ] {
                let (fr, bumped, lt) = scene(view, light, s);
                let fr = LocalFrame {
                    t_u: [0.0; 3],
                    t_v: [0.0; 3],
                    ..fr
                };
                let su = surface_unbumped_f64(&fr);
                assert_eq!(su.normal, fr.n);
                assert_eq!((su.dr_du, su.dr_dv), ([0.0; 3], [0.0; 3]));
                for i in 0..3 {
                    assert!((su.r[i] - bumped.r[i]).abs() < 1e-12, "{:?}", su.r);
                }
                let h = highlight_f64(&su, &fr, &Cov::default(), &lt, mode);
                let lv = light.map(|x| x as f64);
                let ll = (lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2]).sqrt();
                let hv = [0, 1, 2].map(|i| lv[i] / ll + fr.view[i]);
                let c = hv[2] / (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt();
                assert!((h - c.powi(s as i32)).abs() < 1e-12, "{mode:?}: {h}");
                // The fixed twin: n' is n̂'s own bits, r one rounding of the exact reflection.
                let v = |x: [f64; 3]| {
                    x.map(|c| crate::fixed::grid_of_f64(&cfg.vector, c).unwrap() as i64)
                };
                let fx = LocalFrame {
                    n: v(fr.n),
                    view: v(fr.view),
                    ..LocalFrame::default()
                };
                let mut sat = Saturations::default();
                let su_fx = unit.surface_unbumped_fixed(&fx, &mut sat);
                assert_eq!(su_fx.normal, fx.n);
                assert_eq!((su_fx.dr_du, su_fx.dr_dv), ([0; 3], [0; 3]));
                let vf = &cfg.vector;
                let (n, w) = (fx.n.map(|x| vf.to_f64(x)), fx.view.map(|x| vf.to_f64(x)));
                let nv = n[0] * w[0] + n[1] * w[1] + n[2] * w[2];
                for i in 0..3 {
                    let exact = 2.0 * nv * n[i] - w[i];
                    assert!((vf.to_f64(su_fx.r[i]) - exact).abs() <= 0.5 * vf.ulp() + 1e-15);
                }
                let lf = unit.lighting_fixed(&lt, &mut sat);
                let hf = unit.highlight_fixed(&frames, &su_fx, &fx, &Cov::default(), &lf, &mut sat);
                assert_eq!(sat.total(), 0);
                let bound = (s as f64 + 8.0) * cfg.shading.out.ulp()
                    + 4.0 * s as f64 * cfg.shading.cos.ulp()
                    + 16.0 * s as f64 * vf.ulp();
                let hf = cfg.shading.out.to_f64(hf);
                assert!((hf - h).abs() < bound, "{mode:?}: {hf} vs {h}");
            }
        }
    }

    #[test]
    fn roughness_widens_the_lobe_and_lowers_its_peak() {
        for mode in [RoughnessMode::Iso, RoughnessMode::Aniso] {
            let (unit, frames, cfg) = setup(mode);
            // At the mirror direction (h = n) the peak is the energy factor alone.
            let (fr, su, lt) = scene([0.2, 0.0, 1.0], [-0.2, 0.0, 1.0], 50);
            let k = Cov {
                k11: 0.01,
                k12: 0.0,
                k22: 0.01,
            };
            let peak = highlight_f64(&su, &fr, &k, &lt, mode);
            assert!(
                (peak - 1.0 / (1.0 + 50.0 * 0.01)).abs() < 1e-9,
                "{mode:?}: {peak}"
            );
            // 20° off the peak the rough lobe is brighter than the smooth one (it is wider).
            let (fr2, su2, lt2) = scene([1.19, 0.0, 1.0], [-0.176, 0.0, 1.0], 50);
            let rough = highlight_f64(&su2, &fr2, &k, &lt2, mode);
            let smooth = highlight_f64(&su2, &fr2, &Cov::default(), &lt2, mode);
            assert!(rough > smooth, "{mode:?}: {rough} vs {smooth}");
            for (f, s, l) in [(&fr, &su, &lt), (&fr2, &su2, &lt2)] {
                let want = highlight_f64(s, f, &k, l, mode);
                let got = fixed_of(&unit, &frames, &cfg, f, &k, l);
                assert!((got - want).abs() < 1e-3, "{mode:?}: {got} vs {want}");
            }
        }
    }
}
