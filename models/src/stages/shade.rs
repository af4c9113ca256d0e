//! The shading stage of bumped, environment-mapped surfaces: the perturbed normal
//! n' = normalize(n̂ + f_u·t_u + f_v·t_v), the reflected direction r = 2(n'·v)·n' − v with its
//! derivatives along the bump vector (∂r/∂f = 2[(t·v)·n' + (n'·v)·t], first order, what the
//! environment footprint needs), and the final radiance
//!   L = albedo·(ambient + light·max(0, n'·l)) + reflectance·E,
//! with albedo the filtered colour texel / 255 and E the filtered environment radiance.
//!
//! The fixed twin keeps n', r at the vector format, ∂r/∂f at the tangent format and L at the
//! radiance format, one rounding each (products summed exactly in i128 first).

use super::frame::LocalFrame;
use crate::config::EffectsConfig;
use crate::fixed::{div_round, from_f32, Format};
use crate::signals::{Saturations, Signal};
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
}

/// The lighting in fixed point.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LightingFixed {
    pub ambient: [i64; 3],
    pub light: [i64; 3],
    pub light_dir: IVec3,
    pub reflectance: [i64; 3],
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
}

impl ShadeUnit {
    pub fn new(e: &EffectsConfig, color: Format) -> Self {
        ShadeUnit {
            vector: e.vector,
            tangent: e.tangent,
            bump: e.roughness.bump,
            radiance: e.radiance,
            color,
        }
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
        let nv = vector::dot(n, fr.view); // frac 2·fv
                                          // r = 2(n'·v)·n' − v at frac 3·fv, rounded once.
        let r = [0, 1, 2].map(|i| {
            let x = 2 * nv * n[i] as i128 - ((fr.view[i] as i128) << (2 * fv));
            self.vector.requantize(x, 3 * fv, sat.slot(slot))
        });
        // ∂r/∂f = 2[(t·v)·n' + (n'·v)·t] at frac ft + 2·fv, rounded once to the tangent format.
        let deriv = |t: IVec3, sat: &mut Saturations| {
            let tv = vector::dot(t, fr.view); // frac ft + fv
            [0, 1, 2].map(|i| {
                let x = 2 * (tv * n[i] as i128 + nv * t[i] as i128);
                self.tangent
                    .requantize(x, ft + 2 * fv, sat.slot(Signal::FrameTangent))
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
    pub fn radiance_fixed(
        &self,
        s: &Surface<i64>,
        light: &LightingFixed,
        color: &[i64; 4],
        env: &[i64; 3],
        env_fmt: &Format,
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
            self.radiance
                .requantize(sum, frac, sat.slot(Signal::ShadeRadiance))
        })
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

/// Float twin of [`ShadeUnit::radiance_fixed`] (colour in texel units 0..=255).
pub fn radiance_f64(
    s: &Surface<f64>,
    light: &Lighting,
    color: &[f64; 4],
    env: &[f64; 3],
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
        color[ch] / 255.0 * irr + light.reflectance[ch] as f64 * env[ch]
    })
}
