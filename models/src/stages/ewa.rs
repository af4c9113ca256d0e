//! Elliptical weighted average (Heckbert 1989, as pbrt-v4's MIPMap implements it): the float
//! quality reference for the anisotropic filters. No fixed-point model.
//!
//! The ellipse comes from the screen derivatives plus a unit reconstruction filter (the +1 in A
//! and C); Gaussian weights exp(−2r²) − exp(−2) over the texels with r² < 1; an eccentricity
//! beyond `max_anisotropy` is clamped by widening the minor axis; the level comes from the minor
//! axis, blended between the two nearest levels.

use super::interp::FragmentUv;
use crate::texture::{bilinear_f64, Level, Texture};

use super::aniso::AnisoOut;
use super::filter::{FilterUnits, FloatOnlyFilter};
use super::lod::TexDims;
use super::sampler::Wrap;
use super::sampler::{SampleWork, TexelSource};
use super::{Num, ReferenceEval, ReferenceStage};

/// The EWA-filtered colour (texel units) at (u, v) with the fragment's derivatives. `work`
/// counts one probe per fragment and every texel the kernel weighs (inside the ellipse, on
/// both levels); a fallback to one bilinear sample counts that sample's four texels.
pub fn ewa_sample(
    tex: &Texture,
    wrap: Wrap,
    f: &FragmentUv<f64>,
    max_anisotropy: f64,
    work: &mut SampleWork,
) -> [f64; 4] {
    work.probes += 1;
    let bilinear = |level: &Level, work: &mut SampleWork| {
        work.bilinear_samples += 1;
        work.texel_reads += 4;
        bilinear_f64(level, f.u, f.v, wrap.u, wrap.v)
    };
    let (w0, h0) = (tex.width() as f64, tex.height() as f64);
    let mut major = [f.dudx, f.dvdx];
    let mut minor = [f.dudy, f.dvdy];
    // Lengths in level-0 texels decide which is which.
    let len = |d: [f64; 2]| (d[0] * w0).hypot(d[1] * h0);
    if len(major) < len(minor) {
        std::mem::swap(&mut major, &mut minor);
    }
    let (major_len, mut minor_len) = (len(major), len(minor));
    if !(major_len.is_finite() && minor_len.is_finite()) {
        return bilinear(tex.levels.last().unwrap(), work);
    }
    // Clamp the ellipse's eccentricity by widening the minor axis.
    if minor_len * max_anisotropy < major_len && minor_len > 0.0 {
        let scale = major_len / (minor_len * max_anisotropy);
        minor = minor.map(|x| x * scale);
        minor_len *= scale;
    }
    if minor_len == 0.0 {
        return bilinear(&tex.levels[0], work);
    }
    let top = (tex.level_count() - 1) as f64;
    let lod = minor_len.log2().clamp(0.0, top);
    let level = lod.floor() as usize;
    let frac = lod - level as f64;
    let c0 = ewa_level(&tex.levels[level], wrap, f.u, f.v, major, minor, work);
    if frac == 0.0 || level + 1 >= tex.levels.len() {
        return c0;
    }
    let c1 = ewa_level(&tex.levels[level + 1], wrap, f.u, f.v, major, minor, work);
    [0, 1, 2, 3].map(|c| c0[c] + frac * (c1[c] - c0[c]))
}

fn ewa_level(
    level: &Level,
    wrap: Wrap,
    u: f64,
    v: f64,
    d0: [f64; 2],
    d1: [f64; 2],
    work: &mut SampleWork,
) -> [f64; 4] {
    let (w, h) = (level.width as f64, level.height as f64);
    let (s, t) = (u * w - 0.5, v * h - 0.5);
    let (du0, dv0, du1, dv1) = (d0[0] * w, d0[1] * h, d1[0] * w, d1[1] * h);
    // Compute the ellipse coefficients, normalised so that r² = 1 is its boundary.
    let mut a = dv0 * dv0 + dv1 * dv1 + 1.0;
    let mut b = -2.0 * (du0 * dv0 + du1 * dv1);
    let mut c = du0 * du0 + du1 * du1 + 1.0;
    let inv_f = 1.0 / (a * c - b * b * 0.25);
    a *= inv_f;
    b *= inv_f;
    c *= inv_f;
    // The ellipse's bounding box in texels.
    let det = -b * b + 4.0 * a * c;
    let inv_det = 1.0 / det;
    let (u_sqrt, v_sqrt) = ((det * c).sqrt(), (a * det).sqrt());
    let (s0, s1) = (
        (s - 2.0 * inv_det * u_sqrt).ceil() as i64,
        (s + 2.0 * inv_det * u_sqrt).floor() as i64,
    );
    let (t0, t1) = (
        (t - 2.0 * inv_det * v_sqrt).ceil() as i64,
        (t + 2.0 * inv_det * v_sqrt).floor() as i64,
    );
    let edge = (-2.0f64).exp();
    let mut sum = [0.0; 4];
    let mut wsum = 0.0;
    for it in t0..=t1 {
        let tt = it as f64 - t;
        for is in s0..=s1 {
            let ss = is as f64 - s;
            let r2 = a * ss * ss + b * ss * tt + c * tt * tt;
            if r2 < 1.0 {
                let wgt = (-2.0 * r2).exp() - edge;
                // Linear values (sRGB decoded, 16-bit and float texels exact).
                let tx = level.texel_f64(
                    wrap.u.apply(is, level.width),
                    wrap.v.apply(it, level.height),
                );
                for ch in 0..4 {
                    sum[ch] += wgt * tx[ch];
                }
                wsum += wgt;
                work.texel_reads += 1;
            }
        }
    }
    if wsum <= 0.0 {
        work.bilinear_samples += 1;
        work.texel_reads += 4;
        return bilinear_f64(level, u, v, wrap.u, wrap.v);
    }
    sum.map(|x| x / wsum)
}

/// The EWA sample of the colour texture, a reference-only stage.
pub struct EwaSampler {
    pub max_anisotropy: f64,
}

impl ReferenceStage for EwaSampler {
    type Ctx<'a> = TexelSource<'a>;
    type In = FragmentUv<Num>;
    type Out = [Num; 4];

    fn float(&self, src: TexelSource<'_>, f: &FragmentUv<f64>, work: &mut SampleWork) -> [f64; 4] {
        ewa_sample(src.tex, src.wrap, f, self.max_anisotropy, work)
    }
}

/// EWA: a float reference of the colour filter only. The bump and environment maps use the
/// trilinear selection (an EWA over roughness texels would need the law-of-total-covariance
/// blend with Gaussian weights, which the reference does not model).
pub struct Ewa;

impl FloatOnlyFilter for Ewa {
    const NAME: &'static str = "ewa";

    fn colour<E: ReferenceEval>(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        frag: &E::V<FragmentUv<Num>>,
    ) -> E::V<[Num; 4]> {
        let ewa = EwaSampler {
            max_anisotropy: u.cfg.ewa_max_anisotropy,
        };
        e.reference(&ewa, src, frag)
    }

    fn select_map<E: ReferenceEval>(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
    ) -> E::V<AnisoOut<Num>> {
        e.run_quiet(&u.lod, dims, frag)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_texture_is_constant_and_weights_stay_inside() {
        let tex = Texture::from_rgba8(16, 16, vec![[50, 60, 70, 255]; 256]).unwrap();
        for (dx, dy) in [
            ([0.0, 0.0], [0.0, 0.0]),
            ([0.5, 0.0], [0.0, 0.01]),
            ([0.1, 0.1], [-0.02, 0.02]),
            ([1e-3, 0.0], [0.0, 1e-3]),
        ] {
            let f = FragmentUv {
                u: 0.3,
                v: 0.7,
                dudx: dx[0],
                dvdx: dx[1],
                dudy: dy[0],
                dvdy: dy[1],
            };
            let c = ewa_sample(&tex, Wrap::default(), &f, 16.0, &mut SampleWork::default());
            for (got, want) in c.iter().zip([50.0, 60.0, 70.0, 255.0]) {
                assert!((got - want).abs() < 1e-9, "{c:?}");
            }
        }
    }

    #[test]
    fn anisotropic_footprint_averages_stripes_along_its_major_axis_only() {
        // Vertical stripes (along v) one texel wide: a footprint long in u averages them to grey,
        // one long in v keeps the stripe it sits on.
        let tex = Texture::from_rgba8(
            64,
            64,
            (0..4096)
                .map(|i| if i % 2 == 0 { [0; 4] } else { [255; 4] })
                .collect(),
        )
        .unwrap();
        let along_u = FragmentUv {
            u: 20.5 / 64.0,
            v: 0.5,
            dudx: 16.0 / 64.0,
            dvdx: 0.0,
            dudy: 0.0,
            dvdy: 1.0 / 64.0,
        };
        let along_v = FragmentUv {
            u: 20.5 / 64.0,
            v: 0.5,
            dudx: 0.0,
            dvdx: 16.0 / 64.0,
            dudy: 0.5 / 64.0,
            dvdy: 0.0,
        };
        let a = ewa_sample(
            &tex,
            Wrap::default(),
            &along_u,
            16.0,
            &mut SampleWork::default(),
        )[0];
        let b = ewa_sample(
            &tex,
            Wrap::default(),
            &along_v,
            16.0,
            &mut SampleWork::default(),
        )[0];
        assert!((a - 127.5).abs() < 20.0, "along u: {a}");
        // The unit reconstruction filter lets the neighbouring white stripes in a little.
        assert!(
            b < 90.0 && b < a - 40.0,
            "along v stays near the black stripe: {b} (along u {a})"
        );
    }

    #[test]
    fn the_work_counts_the_texels_the_kernel_weighs() {
        let tex = Texture::from_rgba8(64, 64, vec![[9; 4]; 4096]).unwrap();
        let frag = |dudx: f64, dvdy: f64| FragmentUv {
            u: 0.5,
            v: 0.5,
            dudx,
            dvdx: 0.0,
            dudy: 0.0,
            dvdy,
        };
        // No footprint: one bilinear sample, its four texels.
        let mut w = SampleWork::default();
        ewa_sample(&tex, Wrap::default(), &frag(0.0, 0.0), 16.0, &mut w);
        assert_eq!((w.probes, w.bilinear_samples, w.texel_reads), (1, 1, 4));
        // One texel across on level 0 (no second level): the ellipse with the unit
        // reconstruction filter, radius √2 texels, holds the texels with r² < 1, counted one by
        // one and compared with a direct count.
        let one = 1.0 / 64.0;
        let mut w = SampleWork::default();
        ewa_sample(&tex, Wrap::default(), &frag(one, one), 16.0, &mut w);
        let (s, t) = (0.5 * 64.0 - 0.5, 0.5 * 64.0 - 0.5);
        let inside = (0..64i64)
            .flat_map(|y| (0..64i64).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let (ds, dt) = (x as f64 - s, y as f64 - t);
                (ds * ds + dt * dt) / 2.0 < 1.0
            })
            .count() as u64;
        assert_eq!(
            (w.probes, w.bilinear_samples, w.texel_reads),
            (1, 0, inside)
        );
        assert!(inside >= 4, "{inside}");
        // A footprint eight times longer in u weighs more texels.
        let mut long = SampleWork::default();
        ewa_sample(
            &tex,
            Wrap::default(),
            &frag(8.0 * one, one),
            16.0,
            &mut long,
        );
        assert!(
            long.texel_reads > 4 * inside,
            "{} vs {inside}",
            long.texel_reads
        );
    }
}
