//! Environment lookup with roughness (math.md, "Environment mapping with roughness").
//!
//! Per quad: the reflected direction r of each pixel maps to latitude-longitude coordinates
//! u = ½ + atan2(r_x, −r_z)/2π (u = ½ looks down −z), v = atan2(ρ, r_y)/π (v = 0 at the zenith),
//! ρ = √(r_x² + r_z²). The pixel footprint is the quad difference of (u, v), with du taken modulo
//! one turn so the seam at u = 0 ≡ 1 costs nothing. The roughness cone adds the covariance
//! C = M·K·Mᵀ of the bump vectors' spread K pushed through M = ∂(u, v)/∂f, the Jacobian of the
//! lookup coordinates with respect to the bump vector (reflection doubles the angles; `a`, `b`
//! are ∂r/∂f_u, ∂r/∂f_v):
//!   ∂u/∂f = (−r_z·a_x + r_x·a_z)/(2π·ρ²),   ∂v/∂f = −a_y/(π·ρ).
//! A box of covariance Σ has derivative vectors with Σ_box = (dX·dXᵀ + dY·dYᵀ)/12, so the
//! footprint handed to the filter is Σ = dX·dXᵀ + dY·dYᵀ + c·C with c = `effects.cone_scale`
//! (12 gives the box the cone's variance), turned back into two
//! derivative vectors along its eigenvectors (major = √λ1·ê1, minor = √λ2·ê2) **(ours)**. The
//! filter (LOD or footprint assembly) then selects levels and probes for the map as for a colour
//! texture, and the texels are averaged with their exact weights, rounded once.
//!
//! Near the poles ρ → 0 and the Jacobian grows without bound: the fixed twin saturates the
//! footprint format (counted) and the filter's clamps (top level, probe cap) keep the lookup
//! finite; the float twin guards ρ ≥ 2^−30.

use super::aniso::AnisoOut;
use super::cube::{
    cube_texels, face_coords_f64, face_coords_i, select_face, stacked_index, CubeAddr, CubeTexels,
    EnvLayout, FACES,
};
use super::fetch::{clamp_selection, footprint_texels_f64, footprint_texels_weighted_f64, Levels};
use super::interp::FragmentUv;
use super::lobe::LobeWeights;
use super::probe::ProbeUnit;
use super::roughness::{shl_sat, Cov, RoughTexel};
use super::sampler::{Work, Wrap};
use super::surface::Surface;
use super::words::Fields;
use super::Fx;
use super::{max_diff, Checks, Evaluated, FetchIn, Io, Num, Scratch, Stage};
use crate::config::{EffectsConfig, EnvFootprint, EnvWeights, FilterKind, ModelConfig};
use crate::cost::{bits, Datapath, Op};
use crate::error::{KeyError, MapError};
use crate::fixed::{div_round, from_f32, Format};
use crate::signals::{Saturations, Signal};
use crate::texture::WrapMode;
use crate::units::cordic::{inv_two_pi_raw, Cordic};
use crate::units::hdr::{self, EnvEncoding, Exact};
use crate::units::sqrt::{isqrt, sqrt_ratio};
use crate::units::vector::IVec3;

/// Latitude-longitude maps repeat around the horizon and clamp at the poles.
pub const ENV_WRAP: Wrap = Wrap {
    u: WrapMode::Repeat,
    v: WrapMode::Clamp,
};

/// Fraction bits of the 1/2π constant.
const INV_TWO_PI_FRAC: u32 = 60;

/// One level of an environment pyramid, row-major RGB.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvLevel<T> {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[T; 3]>,
}

/// An environment map in both number systems: float texels and the model's texel format.
#[derive(Clone, Debug)]
pub struct EnvMap {
    pub float: Vec<EnvLevel<f64>>,
    /// The stored texels decoded into the working format `texel` (as the unit's decoder would
    /// on every read).
    pub fixed: Vec<EnvLevel<i64>>,
    pub texel: Format,
    /// How the texels are stored (`effects.env_encoding`).
    pub encoding: EnvEncoding,
    /// Texels that saturated the texel format when the map was built.
    pub build_saturations: u64,
    /// The probes' weights along the major axis: `None` equal (`effects.env_weights = "box"`),
    /// else the lobe's Gaussian table (`lobe.rs`).
    pub lobe: Option<LobeWeights>,
    /// Latitude-longitude, or a cube whose levels hold the six n×n faces stacked (n×6n).
    pub layout: EnvLayout,
}

impl Levels for EnvMap {
    /// A level's size as the filter sees it: the map, or one cube face.
    #[inline]
    fn level_size(&self, level: u32) -> (u32, u32) {
        let l = &self.fixed[(level as usize).min(self.fixed.len() - 1)];
        match self.layout {
            EnvLayout::LatLong => (l.width, l.height),
            EnvLayout::Cube => (l.width, l.width),
        }
    }
}

/// Box-filter a level over 2×2 children (a dimension at 1 repeats its child).
fn reduce<T: Copy>(l: &EnvLevel<T>, mut avg: impl FnMut([[T; 3]; 4]) -> [T; 3]) -> EnvLevel<T> {
    let (w, h) = ((l.width / 2).max(1), (l.height / 2).max(1));
    let at =
        |x: u32, y: u32| l.texels[(y.min(l.height - 1) * l.width + x.min(l.width - 1)) as usize];
    let mut texels = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let (x0, y0) = (2 * x, 2 * y);
            texels.push(avg([
                at(x0, y0),
                at(x0 + 1, y0),
                at(x0, y0 + 1),
                at(x0 + 1, y0 + 1),
            ]));
        }
    }
    EnvLevel {
        width: w,
        height: h,
        texels,
    }
}

impl EnvMap {
    /// Build both pyramids from linear RGB radiance (`width`×`height`, powers of two). The fixed
    /// level 0 rounds each f32 once into `texel` (integer decoding of the bits); each coarser
    /// texel is the exact sum of its children rounded once.
    pub fn new(
        width: u32,
        height: u32,
        rgb: &[[f32; 3]],
        texel: &Format,
    ) -> Result<EnvMap, MapError> {
        Self::encoded(width, height, rgb, texel, EnvEncoding::Fixed)
    }

    /// [`Self::new`] with the texels stored in `encoding`: each fixed texel (level 0 from the
    /// f32, a coarser one from the exact sum of its decoded children) is encoded once and
    /// decoded into `texel`, in integer arithmetic (`units::hdr`). `Fixed` is [`Self::new`].
    pub fn encoded(
        width: u32,
        height: u32,
        rgb: &[[f32; 3]],
        texel: &Format,
        encoding: EnvEncoding,
    ) -> Result<EnvMap, MapError> {
        Self::build(width, height, rgb, texel, encoding, EnvLayout::LatLong)
    }

    /// A cube map of six n×n faces (n a power of two), `rgb` the faces stacked in the order
    /// +x, −x, +y, −y, +z, −z (n×6n, row-major): each level is made as [`Self::encoded`]'s,
    /// face by face (a 2×2 block never straddles two faces), down to 1×1 faces.
    pub fn cube(
        n: u32,
        rgb: &[[f32; 3]],
        texel: &Format,
        encoding: EnvEncoding,
    ) -> Result<EnvMap, MapError> {
        Self::build(n, 6 * n, rgb, texel, encoding, EnvLayout::Cube)
    }

    /// The environment `layout` makes of `width`×`height` radiance: a lat-long map as it is,
    /// or a cube resampled from it ([`super::cube::cube_from_lat_long`]).
    pub fn of_layout(
        width: u32,
        height: u32,
        rgb: &[[f32; 3]],
        texel: &Format,
        encoding: EnvEncoding,
        layout: EnvLayout,
    ) -> Result<EnvMap, MapError> {
        match layout {
            EnvLayout::LatLong => Self::encoded(width, height, rgb, texel, encoding),
            EnvLayout::Cube => {
                let (n, faces) = super::cube::cube_from_lat_long(width, height, rgb);
                Self::cube(n, &faces, texel, encoding)
            }
        }
    }

    fn build(
        width: u32,
        height: u32,
        rgb: &[[f32; 3]],
        texel: &Format,
        encoding: EnvEncoding,
        layout: EnvLayout,
    ) -> Result<EnvMap, MapError> {
        let map = "environment map";
        let cube = layout == EnvLayout::Cube;
        let sides_ok = if cube {
            width.is_power_of_two() && height == 6 * width
        } else {
            width.is_power_of_two() && height.is_power_of_two()
        };
        if !sides_ok {
            return Err(MapError::NotPowerOfTwo { map, width, height });
        }
        if rgb.len() != (width as usize) * (height as usize) {
            let given = rgb.len();
            return Err(MapError::WrongLength {
                map,
                width,
                height,
                given,
            });
        }
        let bad = rgb
            .iter()
            .flatten()
            .position(|x| !x.is_finite() || *x < 0.0);
        if let Some(i) = bad {
            let value = rgb[i / 3][i % 3];
            return Err(MapError::BadTexel {
                map,
                index: i / 3,
                value,
            });
        }
        let mut float = vec![EnvLevel {
            width,
            height,
            texels: rgb.iter().map(|t| t.map(|x| x as f64)).collect(),
        }];
        let mut sat = 0u64;
        let stored = |c: [Exact; 3], sat: &mut u64| hdr::store(encoding, c, texel, sat);
        let mut fixed = vec![EnvLevel {
            width,
            height,
            texels: rgb
                .iter()
                .map(|t| match encoding {
                    EnvEncoding::Fixed => t.map(|x| from_f32(texel, x, &mut sat)),
                    _ => stored(t.map(Exact::of_f32), &mut sat),
                })
                .collect(),
        }];
        while float
            .last()
            .is_some_and(|l| l.width > 1 || (!cube && l.height > 1))
        {
            let next = reduce(float.last().unwrap(), |c| {
                [0, 1, 2].map(|ch| 0.25 * (c[0][ch] + c[1][ch] + c[2][ch] + c[3][ch]))
            });
            float.push(next);
            let next = reduce(fixed.last().unwrap(), |c| {
                let sum = |ch: usize| c.iter().map(|t| t[ch] as i128).sum::<i128>();
                match encoding {
                    EnvEncoding::Fixed => [0, 1, 2]
                        .map(|ch| texel.fit(div_round(sum(ch), 4, texel.rounding), &mut sat)),
                    // The mean Σ/4 exactly: the sum at two more fraction bits.
                    _ => stored(
                        [0, 1, 2].map(|ch| Exact::of_raw(sum(ch), texel.frac_bits + 2)),
                        &mut sat,
                    ),
                }
            });
            fixed.push(next);
        }
        Ok(EnvMap {
            float,
            fixed,
            texel: *texel,
            encoding,
            build_saturations: sat,
            lobe: None,
            layout,
        })
    }

    /// The map with its probes weighted by `lobe` (`None`: equal weights).
    pub fn with_lobe(mut self, lobe: Option<LobeWeights>) -> Self {
        self.lobe = lobe;
        self
    }

    pub fn level_count(&self) -> u32 {
        self.fixed.len() as u32
    }

    /// The stored levels' sizes in memory (a cube's six faces stacked: n×6n).
    pub fn memory_levels(&self) -> Vec<(u32, u32)> {
        self.fixed.iter().map(|l| (l.width, l.height)).collect()
    }

    pub fn is_cube(&self) -> bool {
        self.layout == EnvLayout::Cube
    }

    /// The fixed fetch: Σ w·texel / Σ w over the footprint, rounded once to the texel format.
    /// With lobe weights each probe's samples are scaled by its table weight (the row sums to
    /// 2^bits, so Σ w is still a power of two).
    #[allow(clippy::too_many_arguments)]
    pub fn fetch_fixed(
        &self,
        probe: &ProbeUnit,
        u: i64,
        v: i64,
        sel: &AnisoOut<i64>,
        sat: &mut Saturations,
        work: &mut impl Work,
    ) -> [i64; 3] {
        if self.is_cube() {
            return self.fetch_cube_fixed(probe, u, v, sel, sat, work);
        }
        let sel = clamp_selection(sel, self.level_count());
        let mut acc = [0i128; 3];
        // Σ w·t = Σ_samples wl·Σ_texels (wx·wy)·t: the inner sums stay below
        // 2^(2·coord_frac)·2^abs_bits(texel), on 64 bits when that fits.
        let (tf, _) = probe.weight_frac_bits();
        let narrow = 2 * tf + self.texel.abs_bits() <= 63;
        let n = sel.probes.max(1);
        let lobe = self.lobe.as_ref();
        let total = probe.footprint_texels(self, ENV_WRAP, u, v, &sel, sat, work, |st| {
            let level = &self.fixed[st.level as usize];
            // The probe's table weight (1 for equal weights): wl·w_i ≤ 2^(19 + 16).
            let pw = lobe.map_or(1, |l| l.fixed(probe.kind, n, st.probe)) as i128;
            if narrow {
                let mut inner = [0i64; 3];
                for (jy, &y) in st.y.iter().enumerate() {
                    for (ix, &x) in st.x.iter().enumerate() {
                        let w = (st.wx[ix] * st.wy[jy]) as i64;
                        let t = level.texels[(y * level.width + x) as usize];
                        for ch in 0..3 {
                            inner[ch] += w * t[ch];
                        }
                    }
                }
                for ch in 0..3 {
                    acc[ch] += st.wl as i128 * pw * inner[ch] as i128;
                }
            } else {
                // w < 2^57, w_i ≤ 2^16, t < 2^40: below 2^113, and 2^9 samples.
                st.for_each_texel(|x, y, w| {
                    let t = level.texels[(y * level.width + x) as usize];
                    for ch in 0..3 {
                        acc[ch] += w as i128 * pw * t[ch] as i128;
                    }
                });
            }
        });
        // Equal weights: N probes of one each; lobe weights: one probe's total times 2^bits.
        let total = match lobe {
            None => total.max(1) as i128,
            Some(l) => ((total / n as u64) as i128) << l.bits,
        };
        acc.map(|s| {
            self.texel.fit(
                div_round(s, total, self.texel.rounding),
                sat.slot(Signal::EnvTexel),
            )
        })
    }

    /// The cube fetch: the same footprint on the face the lookup chose (u = 2·face + s), its
    /// texels resolved seamlessly (`cube.rs`); each texel weighs 3 and a corner's three texels
    /// 1 each, so the corner average joins the one rounding: Σ w·t / (3·Σ w).
    fn fetch_cube_fixed(
        &self,
        probe: &ProbeUnit,
        u: i64,
        v: i64,
        sel: &AnisoOut<i64>,
        sat: &mut Saturations,
        work: &mut impl Work,
    ) -> [i64; 3] {
        let sel = clamp_selection(sel, self.level_count());
        let (face, s) = split_face(u, probe.sampler.uv_format().frac_bits);
        let mut acc = [0i128; 3];
        let n = sel.probes.max(1);
        let lobe = self.lobe.as_ref();
        let total = probe.footprint_texels(self, CubeAddr { face }, s, v, &sel, sat, work, |st| {
            let level = &self.fixed[st.level as usize];
            let pw = lobe.map_or(1, |l| l.fixed(probe.kind, n, st.probe)) as i128;
            st.for_each_texel(|x, y, w| {
                let t3 = self.texel3_fixed(level, face, x, y);
                for ch in 0..3 {
                    acc[ch] += w as i128 * pw * t3[ch];
                }
            });
        });
        let total = match lobe {
            None => total.max(1) as i128,
            Some(l) => ((total / n as u64) as i128) << l.bits,
        };
        acc.map(|s| {
            self.texel.fit(
                div_round(s, 3 * total, self.texel.rounding),
                sat.slot(Signal::EnvTexel),
            )
        })
    }

    /// Three times the texel at extended index (x − 1, y − 1) of `face`, or a corner's three
    /// texels summed.
    #[inline]
    fn texel3_fixed(&self, level: &EnvLevel<i64>, face: usize, x: u32, y: u32) -> [i128; 3] {
        let n = level.width;
        let at = |t| level.texels[stacked_index(n, t)].map(|c| c as i128);
        match cube_texels(face, x as i64 - 1, y as i64 - 1, n) {
            CubeTexels::One(t) => at(t).map(|c| 3 * c),
            CubeTexels::Corner([a, b, c]) => {
                let (a, b, c) = (at(a), at(b), at(c));
                [0, 1, 2].map(|ch| a[ch] + b[ch] + c[ch])
            }
        }
    }

    /// Each texel a cube footprint's extended index (x − 1, y − 1) of `face` reads, with its
    /// share of the weight (1, or ⅓ at a corner), from `levels`.
    #[inline]
    fn cube_visit<T: Copy>(
        levels: &[EnvLevel<T>],
        l: u32,
        face: usize,
        x: u32,
        y: u32,
        w: f64,
        mut visit: impl FnMut(f64, [T; 3]),
    ) {
        let level = &levels[l as usize];
        let n = level.width;
        match cube_texels(face, x as i64 - 1, y as i64 - 1, n) {
            CubeTexels::One(t) => visit(w, level.texels[stacked_index(n, t)]),
            CubeTexels::Corner(ts) => {
                for t in ts {
                    visit(w / 3.0, level.texels[stacked_index(n, t)]);
                }
            }
        }
    }

    /// The float twin of [`fetch_fixed`](Self::fetch_fixed).
    pub fn fetch_f64(&self, kind: FilterKind, u: f64, v: f64, sel: &AnisoOut<f64>) -> [f64; 3] {
        let sel = clamp_selection(sel, self.level_count());
        let mut acc = [0.0; 3];
        if self.is_cube() {
            let (face, s) = split_face_f64(u);
            self.texels_f64(kind, CubeAddr { face }, s, v, &sel, |l, x, y, w| {
                Self::cube_visit(&self.float, l, face, x, y, w, |w, t| {
                    for ch in 0..3 {
                        acc[ch] += w * t[ch];
                    }
                })
            });
            return acc;
        }
        self.texels_f64(kind, ENV_WRAP, u, v, &sel, |l, x, y, w| {
            let level = &self.float[l as usize];
            let t = level.texels[(y * level.width + x) as usize];
            for ch in 0..3 {
                acc[ch] += w * t[ch];
            }
        });
        acc
    }

    /// The footprint's texels with the float twin's weights: equal probes, or the lobe's exact
    /// Gaussian weights.
    fn texels_f64<A: super::fetch::Addressing>(
        &self,
        kind: FilterKind,
        addr: A,
        u: f64,
        v: f64,
        sel: &AnisoOut<f64>,
        visit: impl FnMut(u32, u32, u32, f64),
    ) {
        match &self.lobe {
            None => footprint_texels_f64(kind, self, addr, u, v, sel, visit),
            Some(l) => {
                let n = sel.probes.max(1);
                let w = |i: u32| (l.float(kind, n, i), 1.0);
                footprint_texels_weighted_f64(kind, self, addr, u, v, sel, w, visit)
            }
        }
    }

    /// A bilinear lookup of level 0 at the exact direction (for the supersampled truth).
    pub fn finest_f64(&self, r: [f64; 3]) -> [f64; 3] {
        if self.is_cube() {
            return self.finest_cube_f64(r);
        }
        let [u, v] = dir_to_uv_f64(r);
        let l = &self.float[0];
        let mut out = [0.0; 3];
        for (x, y, w) in
            crate::texture::bilinear_fn(l.width, l.height, u, v, ENV_WRAP.u, ENV_WRAP.v)
        {
            let t = l.texels[(y * l.width + x) as usize];
            for ch in 0..3 {
                out[ch] += w * t[ch];
            }
        }
        out
    }
}

impl EnvMap {
    /// The cube's bilinear lookup of level 0 at the exact direction, seamless across edges and
    /// corners.
    fn finest_cube_f64(&self, r: [f64; 3]) -> [f64; 3] {
        let (face, s, t) = super::cube::dir_to_face_st_f64(r);
        let n = self.float[0].width;
        let (x, y) = (s * n as f64 - 0.5, t * n as f64 - 0.5);
        let (x0, y0) = (x.floor(), y.floor());
        let (a, b) = (x - x0, y - y0);
        let addr = CubeAddr { face };
        let mut out = [0.0; 3];
        for (dj, wy) in [(0, 1.0 - b), (1, b)] {
            for (di, wx) in [(0, 1.0 - a), (1, a)] {
                let xi = super::fetch::Addressing::x(&addr, x0 as i64 + di, n);
                let yi = super::fetch::Addressing::y(&addr, y0 as i64 + dj, n);
                Self::cube_visit(&self.float, 0, face, xi, yi, wx * wy, |w, t| {
                    for ch in 0..3 {
                        out[ch] += w * t[ch];
                    }
                });
            }
        }
        out
    }
}

/// The face and face-local coordinate of a cube lookup's u = 2·face + s (raw at `frac`).
#[inline]
pub fn split_face(u: i64, frac: u32) -> (usize, i64) {
    let face = (u >> (frac + 1)).clamp(0, 5);
    (face as usize, u - (face << (frac + 1)))
}

/// The float twin of [`split_face`].
#[inline]
pub fn split_face_f64(u: f64) -> (usize, f64) {
    let face = ((u * 0.5).floor() as i64).clamp(0, 5);
    (face as usize, u - 2.0 * face as f64)
}

/// The latitude-longitude coordinates of a direction (any length).
pub fn dir_to_uv_f64(r: [f64; 3]) -> [f64; 2] {
    let rho = r[0].hypot(r[2]);
    let u = 0.5 + r[0].atan2(-r[2]) / std::f64::consts::TAU;
    let v = rho.atan2(r[1]) / std::f64::consts::PI;
    [u.rem_euclid(1.0), v]
}

/// One fragment's input to the lookup: the reflected direction r (unit), its derivatives a, b
/// with respect to the bump vector components, and the fetched bump covariance K.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnvIn<T> {
    pub r: [T; 3],
    pub a: [T; 3],
    pub b: [T; 3],
    pub k: Cov<T>,
}

/// The built environment unit.
#[derive(Clone, Debug)]
pub struct EnvUnit {
    pub cordic: Cordic,
    vector: Format,
    tangent: Format,
    cov: Format,
    footprint: Format,
    uv: Format,
    deriv: Format,
    inv_two_pi: i64,
    /// Σ = pixel part + cone_scale·C (12 matches a box's variance to the cone's): the scale
    /// raw at `cone_frac` fraction bits.
    pub cone_raw: i64,
    pub cone_frac: u32,
    /// Which spread makes the footprint (`effects.env_footprint`).
    pub source: EnvFootprint,
    /// The divider of the Jacobian's quotients and of λ2 = det/λ1 (`effects.divide`).
    pub div: crate::units::Divider,
    /// A cube map's face coordinates (`effects.cube_coord_frac_bits`).
    pub coord: Format,
}

/// a − b modulo one turn, in [−½, ½) turns (raw at `frac`).
#[inline]
fn wrap_diff(a: i64, b: i64, frac: u32) -> i64 {
    let full = 1i64 << frac;
    let d = (a - b).rem_euclid(full);
    if d >= full / 2 {
        d - full
    } else {
        d
    }
}

impl EnvUnit {
    pub fn new(cfg: &ModelConfig) -> Result<Self, KeyError> {
        let e: &EffectsConfig = &cfg.effects;
        Ok(EnvUnit {
            cordic: Cordic::new(e.cordic).map_err(|e| e.within("effects.cordic"))?,
            vector: e.vector,
            tangent: e.tangent,
            cov: e.roughness.cov,
            footprint: e.footprint,
            uv: cfg.interp.uv,
            deriv: cfg.interp.deriv,
            inv_two_pi: inv_two_pi_raw(INV_TWO_PI_FRAC),
            cone_raw: e.cone_scale_raw(),
            cone_frac: e.cone_scale_frac_bits,
            source: e.env_footprint,
            div: crate::units::Divider::new(&e.divide).map_err(|e| e.within("effects.divide"))?,
            coord: e.cube_coord(),
        })
    }

    /// (u, v) in turns-based raw units at the CORDIC angle width: u in [0, 1), v in [0, 1].
    fn angles(&self, r: IVec3) -> (i64, i64) {
        let a = self.cordic.cfg.angle_frac_bits;
        let phi = self.cordic.atan2_turns(r[0] as i128, -(r[2] as i128));
        let u = phi + (1i64 << (a - 1));
        let rho2 = (r[0] as i128 * r[0] as i128 + r[2] as i128 * r[2] as i128) as u128;
        let rho = isqrt(rho2) as i128;
        // θ lies in [0, ½] turn (ρ ≥ 0); the unit's range [−½, ½) returns ½ as −½.
        let theta = self.cordic.atan2_turns(rho, r[1] as i128);
        let theta = if theta < -(1i64 << (a - 2)) {
            theta + (1i64 << a)
        } else {
            theta.max(0)
        };
        (u, 2 * theta)
    }

    /// The lookup coordinates and footprint of the quad's fragments (fixed point). Every pixel's
    /// angles enter the quad differences; only the `looked_up` pixels (the covered ones: the
    /// environment is fetched for those alone) get a footprint, the others a default value.
    /// `CONE`: whether the footprint has the roughness cone's term (a chain with a bump map);
    /// without it Σ is the pixel part alone and the Jacobian M is not computed.
    pub fn quad_fixed<const CONE: bool>(
        &self,
        frags: &[EnvIn<i64>; 4],
        looked_up: [bool; 4],
        sat: &mut Saturations,
    ) -> [FragmentUv<i64>; 4] {
        let a = self.cordic.cfg.angle_frac_bits;
        let uv: [(i64, i64); 4] = frags.map(|f| self.angles(f.r));
        let mut out = [FragmentUv::default(); 4];
        for (k, f) in frags.iter().enumerate() {
            if !looked_up[k] {
                continue;
            }
            let row = k & 2;
            let col = k & 1;
            let d_x = [
                wrap_diff(uv[row + 1].0, uv[row].0, a),
                uv[row + 1].1 - uv[row].1,
            ];
            let d_y = [
                wrap_diff(uv[2 + col].0, uv[col].0, a),
                uv[2 + col].1 - uv[col].1,
            ];
            out[k] = self.fragment_fixed::<CONE>(f, uv[k], d_x, d_y, sat);
        }
        out
    }

    fn fragment_fixed<const CONE: bool>(
        &self,
        f: &EnvIn<i64>,
        uv: (i64, i64),
        d_x: [i64; 2],
        d_y: [i64; 2],
        sat: &mut Saturations,
    ) -> FragmentUv<i64> {
        let a = self.cordic.cfg.angle_frac_bits;
        let fv = self.vector.frac_bits as i64;
        let ft = self.tangent.frac_bits as i64;
        let ff = self.footprint.frac_bits as i64;
        let fc = INV_TWO_PI_FRAC as i64;
        let r = f.r;
        let c = if CONE && self.source != EnvFootprint::Pixel {
            // The Jacobian M = ∂(u, v)/∂f at the footprint format.
            let rho2 = r[0] as i128 * r[0] as i128 + r[2] as i128 * r[2] as i128; // frac 2·fv
            let rho = isqrt(rho2 as u128) as i128; // frac fv
            let c = self.inv_two_pi as i128;
            let column = |t: IVec3, sat: &mut Saturations| -> [i64; 2] {
                let nu = -(r[2] as i128) * t[0] as i128 + r[0] as i128 * t[2] as i128; // fv + ft
                                                                                       // du = nu·c/ρ²: frac (fv + ft + fc) − 2·fv → shift to ff.
                let du = self.ratio_fixed(nu * c, rho2, ff - (ft + fc - fv), sat);
                // dv = −t_y·2c/ρ: frac (ft + fc) − fv.
                let dv = self.ratio_fixed(-(t[1] as i128) * 2 * c, rho, ff - (ft + fc - fv), sat);
                [du, dv]
            };
            let m0 = column(f.a, sat); // ∂(u, v)/∂f_u
            let m1 = column(f.b, sat); // ∂(u, v)/∂f_v
            self.cone_cov_fixed(m0, m1, &f.k, sat)
        } else {
            (0, 0, 0)
        };
        let (major, minor) = self.footprint_axes_fixed::<CONE>(d_x, d_y, a, c, sat);
        let to_uv = |x: i64, sat: &mut Saturations| {
            self.uv.requantize(x as i128, a, sat.slot(Signal::EnvAngle))
        };
        FragmentUv {
            u: to_uv(uv.0, sat),
            v: to_uv(uv.1, sat),
            dudx: major[0],
            dvdx: major[1],
            dudy: minor[0],
            dvdy: minor[1],
        }
    }

    /// num·2^shift / den at the footprint format, saturating (den = 0 at a pole).
    fn ratio_fixed(&self, num: i128, den: i128, shift: i64, sat: &mut Saturations) -> i64 {
        let fp = &self.footprint;
        let slot = Signal::EnvFootprint;
        if den == 0 {
            return fp.fit(
                if num < 0 {
                    i128::MIN
                } else if num > 0 {
                    i128::MAX
                } else {
                    0
                },
                sat.slot(slot),
            );
        }
        let (n, d) = if shift >= 0 {
            (shl_sat(num, shift), den)
        } else {
            (num, shl_sat(den, -shift))
        };
        fp.fit(self.div.div_round(n, d, fp.rounding), sat.slot(slot))
    }

    /// The roughness cone's covariance C = M·K·Mᵀ at the footprint format, from the Jacobian's
    /// columns m0 = ∂(u, v)/∂f_u and m1 = ∂(u, v)/∂f_v: M·K (2×2) at ff, one rounding per
    /// entry; then C = (MK)·Mᵀ at ff.
    fn cone_cov_fixed(
        &self,
        m0: [i64; 2],
        m1: [i64; 2],
        kc: &Cov<i64>,
        sat: &mut Saturations,
    ) -> (i128, i128, i128) {
        let fp = &self.footprint;
        let ff = self.footprint.frac_bits as i64;
        let fk = self.cov.frac_bits as i64;
        let slot = Signal::EnvFootprint;
        let k = [
            [kc.k11 as i128, kc.k12 as i128],
            [kc.k12 as i128, kc.k22 as i128],
        ];
        let m = [
            [m0[0] as i128, m1[0] as i128],
            [m0[1] as i128, m1[1] as i128],
        ];
        let mut mk = [[0i64; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                mk[i][j] = fp.requantize(
                    m[i][0] * k[0][j] + m[i][1] * k[1][j],
                    (ff + fk) as u32,
                    sat.slot(slot),
                );
            }
        }
        let cij = |i: usize, j: usize, sat: &mut Saturations| -> i128 {
            fp.requantize(
                mk[i][0] as i128 * m[j][0] + mk[i][1] as i128 * m[j][1],
                (2 * ff) as u32,
                sat.slot(slot),
            ) as i128
        };
        (cij(0, 0, sat), cij(0, 1, sat), cij(1, 1, sat))
    }

    /// Σ = dX·dXᵀ + dY·dYᵀ + c·C at ff (the pixel part from differences at `d_frac`), the sum
    /// at ff + cone_frac and rounded once (exact when c·2^cone_frac ≡ 0 mod 2^cone_frac), and
    /// its axes. The `cone` source drops the pixel part where the chain has a cone.
    fn footprint_axes_fixed<const CONE: bool>(
        &self,
        d_x: [i64; 2],
        d_y: [i64; 2],
        d_frac: u32,
        (c11, c12, c22): (i128, i128, i128),
        sat: &mut Saturations,
    ) -> ([i64; 2], [i64; 2]) {
        let fp = &self.footprint;
        let ff = self.footprint.frac_bits as i64;
        let slot = Signal::EnvFootprint;
        let cone = self.cone_raw as i128;
        let cf = self.cone_frac;
        let use_pixel = !(CONE && self.source == EnvFootprint::Cone);
        let px = |p: i64, q: i64| p as i128 * q as i128;
        let pix = |p: i128, sat: &mut Saturations| {
            if use_pixel {
                fp.requantize(p, 2 * d_frac, sat.slot(slot)) as i128
            } else {
                0
            }
        };
        let sum = |p: i128, c: i128, sat: &mut Saturations| {
            fp.requantize(
                shl_sat(p, cf as i64) + cone * c,
                ff as u32 + cf,
                sat.slot(slot),
            ) as i128
        };
        let p11 = pix(px(d_x[0], d_x[0]) + px(d_y[0], d_y[0]), sat);
        let p12 = pix(px(d_x[0], d_x[1]) + px(d_y[0], d_y[1]), sat);
        let p22 = pix(px(d_x[1], d_x[1]) + px(d_y[1], d_y[1]), sat);
        let s11 = sum(p11, c11, sat);
        let s12 = sum(p12, c12, sat);
        let s22 = sum(p22, c22, sat);
        self.axes_fixed(s11, s12, s22, sat)
    }

    /// Eigen-axes of Σ = [[s11, s12], [s12, s22]] (at the footprint format) as derivative vectors
    /// at the deriv format: √λ1 along ê1 and √λ2 along ê1⊥. λ2 = det/λ1 avoids cancellation.
    fn axes_fixed(
        &self,
        s11: i128,
        s12: i128,
        s22: i128,
        sat: &mut Saturations,
    ) -> ([i64; 2], [i64; 2]) {
        let ff = self.footprint.frac_bits as i64;
        let fd = self.deriv.frac_bits as i64;
        let dm = s11 - s22;
        let h2 = isqrt((dm * dm) as u128 + 4 * (s12 * s12) as u128) as i128; // 2·hypot, frac ff
        let l1x2 = (s11 + s22 + h2).max(0); // 2·λ1 at ff
        let det = (s11 * s22 - s12 * s12).max(0); // frac 2·ff
                                                  // Eigenvector of λ1: (λ1 − s22, s12) or (s12, λ1 − s11), the better conditioned one.
        let v = if s11 >= s22 {
            [l1x2 - 2 * s22, 2 * s12]
        } else {
            [2 * s12, l1x2 - 2 * s11]
        };
        let v = if v == [0, 0] { [1, 0] } else { v };
        let big = v[0].unsigned_abs().max(v[1].unsigned_abs());
        let drop = (128 - big.leading_zeros()).saturating_sub(30);
        let v = v.map(|x| x >> drop);
        let len2 = (v[0] * v[0] + v[1] * v[1]) as u128;
        let slot = Signal::EnvFootprint;
        let comp = |lam: u128, lam_frac: i64, x: i128, sat: &mut Saturations| -> i64 {
            // sign(x)·√(λ·x²/|v|²) at fd, λ = lam·2^−lam_frac.
            let num = lam.saturating_mul((x * x) as u128);
            let m = self.deriv.fit(
                sqrt_scaled(num, len2.max(1), 2 * fd - lam_frac, self.deriv.rounding) as i128,
                sat.slot(slot),
            );
            if x < 0 {
                -m
            } else {
                m
            }
        };
        let major = [
            comp(l1x2 as u128, ff + 1, v[0], sat),
            comp(l1x2 as u128, ff + 1, v[1], sat),
        ];
        // λ2 = det/λ1 = 2·det/(2λ1) at ff.
        let l2 = if l1x2 == 0 {
            0
        } else {
            self.div
                .div_round(2 * det, l1x2, self.footprint.rounding)
                .max(0)
        };
        let minor = [
            comp(l2 as u128, ff, -v[1], sat),
            comp(l2 as u128, ff, v[0], sat),
        ];
        (major, minor)
    }

    /// Float twin of [`EnvUnit::quad_fixed`]; `cone` as its `CONE`.
    pub fn quad_f64(
        &self,
        frags: &[EnvIn<f64>; 4],
        cone: bool,
        looked_up: [bool; 4],
    ) -> [FragmentUv<f64>; 4] {
        let (pixel, cone_scale) = self.weights_f64(cone);
        let uv: [[f64; 2]; 4] = frags.map(|f| dir_to_uv_f64(f.r));
        let wrap = |d: f64| d - (d + 0.5).floor();
        let mut out = [FragmentUv::default(); 4];
        for (k, f) in frags.iter().enumerate() {
            if !looked_up[k] {
                continue;
            }
            let (row, col) = (k & 2, k & 1);
            let d_x = [
                wrap(uv[row + 1][0] - uv[row][0]),
                uv[row + 1][1] - uv[row][1],
            ];
            let d_y = [
                wrap(uv[2 + col][0] - uv[col][0]),
                uv[2 + col][1] - uv[col][1],
            ];
            out[k] = fragment_f64(f, uv[k], d_x, d_y, pixel, cone_scale);
        }
        out
    }
}

/// The cube lookup (`cube.rs`, docs/effects.md "Cube maps"): per pixel the face of its major
/// axis and the face coordinates (s, t) = ((sc + ma)/(2·ma), (tc + ma)/(2·ma)), one division
/// each; the quad differences in the face of the pixel whose footprint they make (its row and
/// column neighbours' directions projected onto that face's plane, so a quad straddling an edge
/// keeps one coordinate system); the cone's Jacobian by the quotient rule,
///   ∂s/∂f = (s_sign·t_s·ma − sc·major_sign·t_m)/(2·ma²)   (t = ∂r/∂f_u or ∂r/∂f_v),
/// the same for t; then Σ and its axes as for the lat-long map. The face rides in u's integer
/// part: u = 2·face + s.
impl EnvUnit {
    /// (s, t) of direction `r` on `face` at the cube coordinate format; a direction on the
    /// face's far side (ma ≤ 0: only a neighbour's projection) saturates it (counted).
    fn face_st_fixed(&self, face: usize, r: IVec3, sat: &mut Saturations) -> [i64; 2] {
        let (sc, tc, ma) = face_coords_i(face, r);
        let cf = self.coord.frac_bits;
        let slot = sat.slot(Signal::EnvAngle);
        if ma <= 0 {
            return [sc, tc].map(|c| {
                self.coord
                    .fit(if c < 0 { i128::MIN } else { i128::MAX }, slot)
            });
        }
        [sc, tc].map(|c| {
            let q = self
                .div
                .div_round(shl_sat(c + ma, cf as i64), 2 * ma, self.coord.rounding);
            self.coord.fit(q, slot)
        })
    }

    /// The cube twin of [`Self::quad_fixed`].
    pub fn cube_quad_fixed<const CONE: bool>(
        &self,
        frags: &[EnvIn<i64>; 4],
        looked_up: [bool; 4],
        sat: &mut Saturations,
    ) -> [FragmentUv<i64>; 4] {
        let faces = frags.map(|f| select_face(f.r));
        // Each (face, pixel) projection once per quad.
        let mut memo = [[None::<[i64; 2]>; 4]; 6];
        let mut proj = |face: usize, j: usize, sat: &mut Saturations| -> [i64; 2] {
            *memo[face][j].get_or_insert_with(|| self.face_st_fixed(face, frags[j].r, sat))
        };
        let mut out = [FragmentUv::default(); 4];
        for k in 0..4 {
            if !looked_up[k] {
                continue;
            }
            let face = faces[k];
            let (row, col) = (k & 2, k & 1);
            let (x0, x1) = (proj(face, row, sat), proj(face, row + 1, sat));
            let (y0, y1) = (proj(face, col, sat), proj(face, 2 + col, sat));
            let d_x = [x1[0] - x0[0], x1[1] - x0[1]];
            let d_y = [y1[0] - y0[0], y1[1] - y0[1]];
            let own = proj(face, k, sat);
            out[k] = self.cube_fragment_fixed::<CONE>(&frags[k], face, own, d_x, d_y, sat);
        }
        out
    }

    fn cube_fragment_fixed<const CONE: bool>(
        &self,
        f: &EnvIn<i64>,
        face: usize,
        st: [i64; 2],
        d_x: [i64; 2],
        d_y: [i64; 2],
        sat: &mut Saturations,
    ) -> FragmentUv<i64> {
        let cf = self.coord.frac_bits;
        let fv = self.vector.frac_bits as i64;
        let ft = self.tangent.frac_bits as i64;
        let ff = self.footprint.frac_bits as i64;
        let c = if CONE && self.source != EnvFootprint::Pixel {
            let fc = &FACES[face];
            let (sc, tc, ma) = face_coords_i(face, f.r);
            let den = 2 * ma * ma; // frac 2·fv
            let column = |t: IVec3, sat: &mut Saturations| -> [i64; 2] {
                let tm = fc.major_sign as i128 * t[fc.major] as i128;
                let ns = fc.s_sign as i128 * t[fc.s_axis] as i128 * ma - sc * tm; // fv + ft
                let nt = fc.t_sign as i128 * t[fc.t_axis] as i128 * ma - tc * tm;
                // (fv + ft) − 2·fv → ff.
                let shift = ff - (ft - fv);
                [
                    self.ratio_fixed(ns, den, shift, sat),
                    self.ratio_fixed(nt, den, shift, sat),
                ]
            };
            let m0 = column(f.a, sat);
            let m1 = column(f.b, sat);
            self.cone_cov_fixed(m0, m1, &f.k, sat)
        } else {
            (0, 0, 0)
        };
        let (major, minor) = self.footprint_axes_fixed::<CONE>(d_x, d_y, cf, c, sat);
        let uvf = self.uv.frac_bits;
        let u = self
            .uv
            .requantize(st[0] as i128, cf, sat.slot(Signal::EnvAngle)) as i128
            + ((face as i128) << (uvf + 1));
        FragmentUv {
            u: self.uv.fit(u, sat.slot(Signal::EnvAngle)),
            v: self
                .uv
                .requantize(st[1] as i128, cf, sat.slot(Signal::EnvAngle)),
            dudx: major[0],
            dvdx: major[1],
            dudy: minor[0],
            dvdy: minor[1],
        }
    }

    /// The float twin of [`Self::cube_quad_fixed`].
    pub fn cube_quad_f64(
        &self,
        frags: &[EnvIn<f64>; 4],
        cone: bool,
        looked_up: [bool; 4],
    ) -> [FragmentUv<f64>; 4] {
        let (pixel, cone_scale) = self.weights_f64(cone);
        let faces = frags.map(|f| select_face(f.r));
        let mut out = [FragmentUv::default(); 4];
        for k in 0..4 {
            if !looked_up[k] {
                continue;
            }
            let face = faces[k];
            let p = |j: usize| face_st_f64(face, frags[j].r);
            let (row, col) = (k & 2, k & 1);
            let (x0, x1, y0, y1) = (p(row), p(row + 1), p(col), p(2 + col));
            let d_x = [x1[0] - x0[0], x1[1] - x0[1]];
            let d_y = [y1[0] - y0[0], y1[1] - y0[1]];
            let st = p(k);
            let f = &frags[k];
            let fc = &FACES[face];
            let (sc, tc, ma) = face_coords_f64(face, f.r);
            let den = 2.0 * ma * ma;
            let column = |t: [f64; 3]| {
                let tm = fc.major_sign as f64 * t[fc.major];
                [
                    (fc.s_sign as f64 * t[fc.s_axis] * ma - sc * tm) / den,
                    (fc.t_sign as f64 * t[fc.t_axis] * ma - tc * tm) / den,
                ]
            };
            let (major, minor) =
                footprint_axes_f64(column(f.a), column(f.b), &f.k, d_x, d_y, pixel, cone_scale);
            out[k] = FragmentUv {
                u: 2.0 * face as f64 + st[0],
                v: st[1],
                dudx: major[0],
                dvdx: major[1],
                dudy: minor[0],
                dvdy: minor[1],
            };
        }
        out
    }
}

/// The float twin of `EnvUnit::face_st_fixed` (ma guarded at 2^−30, where the fixed
/// coordinates saturate).
pub fn face_st_f64(face: usize, r: [f64; 3]) -> [f64; 2] {
    let (sc, tc, ma) = face_coords_f64(face, r);
    let ma = ma.max(2f64.powi(-30));
    [(sc + ma) / (2.0 * ma), (tc + ma) / (2.0 * ma)]
}

impl EnvUnit {
    /// The float twin's weights of the pixel part and the cone in Σ (`cone`: the chain has
    /// one).
    pub fn weights_f64(&self, cone: bool) -> (f64, f64) {
        let scale = self.cone_raw as f64 / (1u64 << self.cone_frac) as f64;
        match (cone, self.source) {
            (false, _) | (true, EnvFootprint::Pixel) => (1.0, 0.0),
            (true, EnvFootprint::Sum) => (1.0, scale),
            (true, EnvFootprint::Cone) => (0.0, scale),
        }
    }
}

/// √(num·2^shift / den), exactly rounded while num·2^shift fits 127 bits; beyond that the low
/// bits of den are dropped instead (a relative perturbation below 2^−60), and a quotient beyond
/// any format returns u128::MAX (the caller's format saturates and counts it).
fn sqrt_scaled(num: u128, den: u128, shift: i64, rounding: crate::fixed::Rounding) -> u128 {
    if num == 0 {
        return 0;
    }
    let (n, d) = if shift >= 0 {
        let room = num.leading_zeros() as i64 - 1;
        if shift <= room {
            (num << shift, den)
        } else {
            let d = den >> ((shift - room).min(127) as u32);
            if d == 0 {
                return u128::MAX;
            }
            (num << room, d)
        }
    } else {
        let room = den.leading_zeros() as i64 - 1;
        if -shift <= room {
            (num, den << (-shift))
        } else {
            (num >> ((-shift - room).min(127) as u32), den << room)
        }
    };
    sqrt_ratio(n, d.max(1), rounding)
}

/// The float footprint of one fragment (see the module comment).
pub fn fragment_f64(
    f: &EnvIn<f64>,
    uv: [f64; 2],
    d_x: [f64; 2],
    d_y: [f64; 2],
    pixel: f64,
    cone: f64,
) -> FragmentUv<f64> {
    let r = f.r;
    let rho2 = (r[0] * r[0] + r[2] * r[2]).max(2f64.powi(-60));
    let rho = rho2.sqrt();
    let c = 1.0 / std::f64::consts::TAU;
    let column = |t: [f64; 3]| {
        [
            (-r[2] * t[0] + r[0] * t[2]) * c / rho2,
            -t[1] * 2.0 * c / rho,
        ]
    };
    let m0 = column(f.a);
    let m1 = column(f.b);
    let (major, minor) = footprint_axes_f64(m0, m1, &f.k, d_x, d_y, pixel, cone);
    FragmentUv {
        u: uv[0],
        v: uv[1],
        dudx: major[0],
        dvdx: major[1],
        dudy: minor[0],
        dvdy: minor[1],
    }
}

/// The float twin of `EnvUnit::cone_cov_fixed` and `footprint_axes_fixed`: Σ from the quad
/// differences and the cone M·K·Mᵀ (M's columns m0, m1), and its axes.
pub fn footprint_axes_f64(
    m0: [f64; 2],
    m1: [f64; 2],
    kc: &Cov<f64>,
    d_x: [f64; 2],
    d_y: [f64; 2],
    pixel: f64,
    cone: f64,
) -> ([f64; 2], [f64; 2]) {
    let m = [[m0[0], m1[0]], [m0[1], m1[1]]];
    let k = [[kc.k11, kc.k12], [kc.k12, kc.k22]];
    let mut mk = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            mk[i][j] = m[i][0] * k[0][j] + m[i][1] * k[1][j];
        }
    }
    let cij = |i: usize, j: usize| mk[i][0] * m[j][0] + mk[i][1] * m[j][1];
    let s11 = pixel * (d_x[0] * d_x[0] + d_y[0] * d_y[0]) + cone * cij(0, 0);
    let s12 = pixel * (d_x[0] * d_x[1] + d_y[0] * d_y[1]) + cone * cij(0, 1);
    let s22 = pixel * (d_x[1] * d_x[1] + d_y[1] * d_y[1]) + cone * cij(1, 1);
    axes_f64(s11, s12, s22)
}

/// The float twin of `EnvUnit::axes_fixed`.
pub fn axes_f64(s11: f64, s12: f64, s22: f64) -> ([f64; 2], [f64; 2]) {
    let h2 = (s11 - s22).hypot(2.0 * s12);
    let l1x2 = (s11 + s22 + h2).max(0.0);
    let det = (s11 * s22 - s12 * s12).max(0.0);
    let v = if s11 >= s22 {
        [l1x2 - 2.0 * s22, 2.0 * s12]
    } else {
        [2.0 * s12, l1x2 - 2.0 * s11]
    };
    let v = if v == [0.0, 0.0] { [1.0, 0.0] } else { v };
    let len = v[0].hypot(v[1]);
    let l1 = 0.5 * l1x2;
    let l2 = if l1x2 > 0.0 { 2.0 * det / l1x2 } else { 0.0 };
    let (s1, s2) = (l1.sqrt() / len, l2.sqrt() / len);
    ([v[0] * s1, v[1] * s1], [-v[1] * s2, v[0] * s2])
}

/// Convert a float-twin direction to the fixed vector format (for tests and the compare).
pub fn vec_to_fixed(f: &Format, v: [f64; 3]) -> IVec3 {
    v.map(|x| crate::fixed::grid_of_f64(f, x).map_or(0, |r| crate::fixed::clamp_to_format(f, r)))
}

/// The environment lookup inputs of a quad: each pixel's reflection, its derivatives and the
/// fetched bump covariance.
pub fn env_inputs<T: Copy>(px: &[Surface<T>; 4], bump: &[RoughTexel<T>; 4]) -> [EnvIn<T>; 4] {
    [0, 1, 2, 3].map(|i| EnvIn {
        r: px[i].r,
        a: px[i].dr_du,
        b: px[i].dr_dv,
        k: bump[i].k,
    })
}

/// Which pixels of a quad look the environment up (the covered ones), and whether the
/// footprint has the roughness cone's term (a chain with a bump map).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EnvQuadCtx {
    pub looked_up: [bool; 4],
    pub cone: bool,
    /// The environment is a cube map (`cube.rs`): the lookup is the face projection.
    pub cube: bool,
}

impl EnvUnit {
    pub fn frag_to_f64(&self, f: &FragmentUv<i64>) -> FragmentUv<f64> {
        FragmentUv {
            u: self.uv.to_f64(f.u),
            v: self.uv.to_f64(f.v),
            dudx: self.deriv.to_f64(f.dudx),
            dudy: self.deriv.to_f64(f.dudy),
            dvdx: self.deriv.to_f64(f.dvdx),
            dvdy: self.deriv.to_f64(f.dvdy),
        }
    }
}

/// The environment footprint of a quad: lookup coordinates and the footprint's axes as the
/// selection's derivatives, from the pixels' reflections (quad differences) and the roughness
/// cone.
impl EnvUnit {
    /// Per fragment: the direction to latitude-longitude angles (two CORDICs and ρ), the quad
    /// differences, the Jacobian of the lookup against the bump vector (products and the
    /// divisions by 2πρ² and πρ), the cone's covariance M·K·Mᵀ, Σ and its two axes (the
    /// eigen-decomposition's square roots and normalisation). The selection of levels and
    /// probes for the map is a second LOD unit, priced with the colour chain's.
    pub fn datapath(e: &EffectsConfig, dp: &mut Datapath) {
        let (v, t, fp) = (bits(&e.vector), bits(&e.tangent), bits(&e.footprint));
        let angle = e.cordic.angle_frac_bits + 1;
        dp.within("cordic", 2, |dp| e.cordic.datapath(dp, 2 * v + 2));
        dp.mul("r_x², r_z²", v, v, 2)
            .adder("ρ²", 2 * v + 1, 1)
            .add(
                "ρ = √ρ²",
                Op::Recurrence {
                    digits: v + 1,
                    bits: 2 * v + 2,
                },
                1,
            )
            .adder("quad differences", angle, 4)
            .round("pixel footprint", &e.footprint, 4)
            .mul("Jacobian products", v, t, 6)
            .adder("Jacobian sums", v + t + 1, 2);
        crate::units::divide::divide_datapath(dp, "/ 2πρ², / πρ", fp, v + t + 2, &e.divide, 4);
        Self::footprint_datapath(e, dp);
        dp.reg("env footprint out", (2 * angle + 4 * fp) as u64);
    }

    /// The cube lookup per fragment: |r| and the major axis by three comparators; the face's
    /// (sc, tc, ma) by muxes for its own direction and its two neighbours' (each projection
    /// once per quad: three per fragment), (sc + ma, tc + ma) and their divisions by 2·ma (a
    /// shift of the divisor) into `cube_coord_frac_bits`; the quad differences; the quotient
    /// rule's products, ma², and the four divisions by 2·ma²; then Σ and its axes as the
    /// lat-long lookup's. No CORDIC, no ρ.
    pub fn cube_datapath(e: &EffectsConfig, dp: &mut Datapath) {
        let (v, t, fp) = (bits(&e.vector), bits(&e.tangent), bits(&e.footprint));
        let cc = bits(&e.cube_coord());
        dp.add("|r_x|, |r_y|, |r_z|", Op::Add { bits: v }, 3)
            .add("face select: major axis", Op::Cmp { bits: v }, 3)
            .add("face axes: sc, tc, ma", Op::Mux { bits: v, inputs: 6 }, 9)
            .adder("sc + ma, tc + ma", v + 1, 6);
        crate::units::divide::divide_datapath(dp, "(sc + ma)/(2·ma)", cc, v + 2, &e.divide, 6);
        dp.adder("quad differences", cc, 4)
            .round("pixel footprint", &e.footprint, 4)
            .mul("Jacobian products", v, t, 8)
            .mul("ma²", v, v, 1)
            .adder("Jacobian sums", v + t + 1, 4);
        crate::units::divide::divide_datapath(dp, "/ 2·ma²", fp, v + t + 2, &e.divide, 4);
        Self::footprint_datapath(e, dp);
        dp.reg("env footprint out", (2 * cc + 3 + 4 * fp) as u64);
    }

    /// The Jacobian's rounding, the cone M·K·Mᵀ, Σ and its eigen-axes (both layouts).
    fn footprint_datapath(e: &EffectsConfig, dp: &mut Datapath) {
        let fp = bits(&e.footprint);
        dp.round("Jacobian", &e.footprint, 4)
            .mul("M·K·Mᵀ", fp, bits(&e.roughness.cov).max(fp), 12)
            .adder("M·K·Mᵀ sums", 2 * fp + 2, 6)
            .mul("d·dᵀ", fp, fp, 6);
        // c·C: a shift when the scale's raw value is a power of two (the default 8), else a
        // constant multiplier of the scale's bits.
        let raw = e.cone_scale_raw().unsigned_abs();
        if raw != 0 && !raw.is_power_of_two() {
            let scale_bits = 64 - raw.leading_zeros();
            dp.mul("cone_scale·C", fp, scale_bits, 3);
        }
        dp.adder("Σ", 2 * fp + 4, 6)
            .round("Σ", &e.footprint, 3)
            .mul("eigen: ((a − c)/2)², b²", fp, fp, 2)
            .adder("eigen sums", 2 * fp + 2, 4)
            .add(
                "eigen: √ discriminant, √λ1, √λ2, axis norm",
                Op::Recurrence {
                    digits: fp,
                    bits: 2 * fp + 2,
                },
                4,
            )
            .mul("axis vectors", fp, fp, 4)
            .round("derivative vectors", &e.footprint, 4);
    }
}

impl EnvMap {
    /// One texel lane of the environment fetch: the texel's weight and Σw·t per channel; once
    /// per fragment the division by Σw (a shift for power-of-two totals, a divider for `ext`)
    /// and the rounding to the texel format.
    /// With lobe weights (`effects.env_weights = "gauss"`): the weight table (one entry of
    /// `env_weight_bits` per mirrored probe pair of each probe count the selection can make)
    /// and one multiplier per sample of the level weight by the probe's weight; Σw is then a
    /// power of two for either rule, so the division is a shift.
    #[allow(clippy::too_many_arguments)]
    pub fn datapath(
        e: &EffectsConfig,
        weight_bits: u32,
        kind: FilterKind,
        max_probes: u32,
        dp: &mut Datapath,
        lanes: u64,
    ) {
        let tx = bits(&e.env_texel);
        let entries = match e.env_weights {
            EnvWeights::Gauss => LobeWeights::rom_entries(kind, max_probes),
            EnvWeights::Box => 0,
        };
        let lobe_bits = if entries > 0 { e.env_weight_bits } else { 0 };
        let ext = kind == FilterKind::Ext && entries == 0;
        let w = 3 * weight_bits + lobe_bits;
        if entries > 0 {
            dp.add(
                "lobe weight table",
                Op::Rom {
                    entries,
                    width: e.env_weight_bits,
                },
                1,
            );
        }
        if e.env_encoding != crate::units::hdr::EnvEncoding::Fixed {
            // RGB9E5 and FP16 texels decode on every read: a mantissa shifted by its exponent
            // into the working format, rounded, per channel.
            dp.within("texel decode", lanes, |dp| {
                dp.add(
                    "mantissa << exponent",
                    Op::Shift {
                        bits: tx,
                        range: 32,
                    },
                    3,
                )
                .round("decoded", &e.env_texel, 3);
            });
        }
        dp.within("texel weights", lanes, |dp| {
            dp.mul("w_s·w_t", weight_bits, weight_bits, 1).mul(
                "·w_λ",
                2 * weight_bits,
                weight_bits,
                1,
            );
            if lobe_bits > 0 {
                dp.mul("·w_probe", 3 * weight_bits, lobe_bits, 1);
            }
            dp.mul("w·t", w, tx, 3).adder("Σw·t", w + tx + 8, 3);
        });
        let divide = if ext {
            Op::Recurrence {
                digits: tx,
                bits: w + 9,
            }
        } else {
            Op::Shift {
                bits: w + tx,
                range: w + 8,
            }
        };
        dp.add("/ Σw", divide, 3)
            .round("environment radiance", &e.env_texel, 3)
            .reg("env radiance out", 3 * tx as u64);
    }
}

impl EnvMap {
    /// What a cube adds to each texel lane of the fetch: the seamless address (is the index
    /// off the face: two comparators per axis; the neighbour's face, x and y by muxes among
    /// the edge cases), the texel ×3 or a corner's three texels summed (two adders per
    /// channel); and once per fragment the division of the sum by 3·Σw (a constant divider by
    /// 3 before the shift).
    pub fn cube_datapath(e: &EffectsConfig, dp: &mut Datapath, lanes: u64) {
        let tx = bits(&e.env_texel);
        dp.within("cube edge remap", lanes, |dp| {
            dp.add("off the face?", Op::Cmp { bits: 16 }, 4)
                .add("neighbour face", Op::Mux { bits: 3, inputs: 4 }, 1)
                .add(
                    "neighbour x, y",
                    Op::Mux {
                        bits: 16,
                        inputs: 4,
                    },
                    2,
                )
                .adder("3·t or t1 + t2 + t3", tx + 2, 6);
        });
        dp.add(
            "/ 3 (corner average)",
            Op::Recurrence {
                digits: tx,
                bits: tx + 3,
            },
            3,
        );
    }
}

impl Stage for EnvUnit {
    const NAME: &'static str = "env";
    type Ctx<'a> = EnvQuadCtx;
    type In = ([Surface<Num>; 4], [RoughTexel<Num>; 4]);
    type Out = [FragmentUv<Num>; 4];
    const UNIT: &'static str = "env";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        for (k, s) in x.0.iter_mut().enumerate() {
            s.fields(&format!("px{k}.surface."), f);
        }
        for (k, t) in x.1.iter_mut().enumerate() {
            t.fields(&format!("px{k}.bump."), f);
        }
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        for (k, p) in y.iter_mut().enumerate() {
            p.fields(&format!("px{k}."), f);
        }
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        ctx: EnvQuadCtx,
        (su, bump): &([Surface<i64>; 4], [RoughTexel<i64>; 4]),
        io: &mut Io<'_, W>,
    ) -> [FragmentUv<i64>; 4] {
        let ins = env_inputs(su, bump);
        match (ctx.cube, ctx.cone) {
            (false, true) => self.quad_fixed::<true>(&ins, ctx.looked_up, io.sat),
            (false, false) => self.quad_fixed::<false>(&ins, ctx.looked_up, io.sat),
            (true, true) => self.cube_quad_fixed::<true>(&ins, ctx.looked_up, io.sat),
            (true, false) => self.cube_quad_fixed::<false>(&ins, ctx.looked_up, io.sat),
        }
    }

    fn float(
        &self,
        ctx: EnvQuadCtx,
        (su, bump): &([Surface<f64>; 4], [RoughTexel<f64>; 4]),
        _: &mut Scratch,
    ) -> [FragmentUv<f64>; 4] {
        if ctx.cube {
            self.cube_quad_f64(&env_inputs(su, bump), ctx.cone, ctx.looked_up)
        } else {
            self.quad_f64(&env_inputs(su, bump), ctx.cone, ctx.looked_up)
        }
    }

    fn dequantize(&self, y: &[FragmentUv<i64>; 4]) -> [FragmentUv<f64>; 4] {
        y.map(|f| self.frag_to_f64(&f))
    }

    /// (u, v) within twice the CORDIC unit's error bound plus one uv ulp; the major axis within
    /// eight CORDIC errors (quad differences of angles), 2^−8 of its magnitude (the Jacobian's
    /// quotients and the square roots) and two deriv ulp; the minor axis additionally within
    /// 2·√(2ε), ε the error of Σ's entries, because √(det Σ/λ1) is ill-conditioned for nearly
    /// rank-1 footprints; and both axes turn by up to 2ε/(λ1 − λ2), ill-conditioned for nearly
    /// isotropic ones (where the axes are a free choice: a decision).
    ///
    /// A cube lookup: the same bounds with the CORDIC's error replaced by a face coordinate's
    /// (one quotient rounding at `effects.cube_coord_frac_bits` plus the divider's relative
    /// error at the largest |s| a format holds, 8), no modular u and no ρ term; a face chosen
    /// differently (which cannot happen on equal inputs: the comparisons are exact) is a
    /// decision.
    fn check<C: Checks>(&self, ctx: EnvQuadCtx, r: &Evaluated<'_, Self>, c: &mut C) {
        let ed = self.div.max_rel_error();
        let ea = if ctx.cube {
            self.coord.rounding_error() + 8.0 * ed
        } else {
            self.cordic.max_error_turns()
        };
        let (e_uv, e_deriv) = (self.uv.rounding_error(), self.deriv.rounding_error());
        for k in (0..4).filter(|&k| ctx.looked_up[k]) {
            c.pixel(k);
            let (fx, fl) = (&r.fixed[k], &r.float[k]);
            c.end_to_end(Signal::EnvUv, &self.uv, fx.u, fl.u);
            c.end_to_end(Signal::EnvUv, &self.uv, fx.v, fl.v);
            c.end_to_end(Signal::EnvDeriv, &self.deriv, fx.dudx, fl.dudx);
            c.end_to_end(Signal::EnvDeriv, &self.deriv, fx.dvdy, fl.dvdy);
            let (dq, sh) = (&r.dequantized[k], &r.shadow[k]);
            if ctx.cube {
                let (fa, sa) = split_face_f64(dq.u);
                let (fb, sb) = split_face_f64(sh.u);
                let d_uv = (sa - sb).abs().max((dq.v - sh.v).abs());
                c.local(Signal::EnvUv, d_uv, 2.0 * ea + 2.0 * e_uv, fa != fb);
            } else {
                let mut du = (dq.u - sh.u).abs();
                du = du.min((1.0 - du).abs()); // u is modular
                let d_uv = du.max((dq.v - sh.v).abs());
                // ρ = ⌊√(r_x² + r_z²)⌋ is up to one vector ulp short: θ, hence v = θ/π, moves
                // by up to that over π (|r| = 1), which the CORDIC's own bound does not hold
                // once its angle is finer than the vector.
                let e_rho = self.vector.ulp() / std::f64::consts::PI;
                c.local(Signal::EnvUv, d_uv, 2.0 * ea + 2.0 * e_uv + e_rho, false);
            }
            let a = [dq.dudx, dq.dvdx, dq.dudy, dq.dvdy];
            let b = [sh.dudx, sh.dvdx, sh.dudy, sh.dvdy];
            let mag = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            // The eigen-axes' signs are a convention: compare the axes up to sign.
            let d_ax = max_diff(&a[..2], &b[..2]).min(max_diff(&a[..2], &[-b[0], -b[1]]));
            let d_mi = max_diff(&a[2..], &b[2..]).min(max_diff(&a[2..], &[-b[2], -b[3]]));
            // A divider by reciprocal adds its relative error to the Jacobian's quotients
            // (through Σ) and to λ2 (0 for the exact divider).
            let bound = 8.0 * ea + (2f64).powi(-8) * mag + 2.0 * e_deriv + 4.0 * ed * mag;
            let eps_sigma = 4.0 * mag * (2.0 * ea + e_uv)
                + 2.0 * self.footprint.rounding_error()
                + 4.0 * ed * mag * mag;
            let bound_minor = bound + 2.0 * (2.0 * eps_sigma).sqrt();
            let (l1, l2) = (b[0] * b[0] + b[1] * b[1], b[2] * b[2] + b[3] * b[3]);
            let turn = (2.0 * eps_sigma / (l1 - l2).max(1e-300)).min(2.0);
            let bound = bound + l1.sqrt() * turn;
            let bound_minor = bound_minor + l2.sqrt() * turn;
            let iso = {
                let l1 = b[0].hypot(b[1]);
                let l2 = b[2].hypot(b[3]);
                l1 > 0.0 && (l1 - l2).abs() <= 2f64.powi(-6) * l1
            };
            c.local(Signal::EnvDeriv, d_ax, bound, iso);
            c.local(Signal::EnvDeriv, d_mi, bound_minor, iso);
        }
    }
}

/// The environment fetch: Σ w·texel / Σ w over the footprint.
impl Stage for EnvMap {
    const NAME: &'static str = "env";
    type Ctx<'a> = &'a ProbeUnit;
    type In = FetchIn;
    type Out = [Num; 3];
    const UNIT: &'static str = "env-fetch";

    fn input_fields(&self, x: &mut Fx<Self::In>, f: &mut dyn Fields) {
        super::sampler::fetch_in_fields(x, f);
    }

    fn output_fields(&self, y: &mut Fx<Self::Out>, f: &mut dyn Fields) {
        f.nums(format_args!("color"), "effects.env_texel", y);
    }

    #[inline(always)]
    fn fixed<W: Work>(
        &self,
        probe: &ProbeUnit,
        (f, sel): &(FragmentUv<i64>, AnisoOut<i64>),
        io: &mut Io<'_, W>,
    ) -> [i64; 3] {
        self.fetch_fixed(probe, f.u, f.v, sel, io.sat, io.work)
    }

    fn float(
        &self,
        probe: &ProbeUnit,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        _: &mut Scratch,
    ) -> [f64; 3] {
        self.fetch_f64(probe.kind, f.u, f.v, sel)
    }

    /// The fixed map's own texels with float weights at the fixed selection.
    fn shadow(
        &self,
        probe: &ProbeUnit,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        _: &mut Scratch,
    ) -> [f64; 3] {
        let mut acc = [0.0; 3];
        self.fixed_texels_f64(probe, f, sel, |w, t| {
            for ch in 0..3 {
                acc[ch] += w * t[ch];
            }
        });
        acc
    }

    fn dequantize(&self, t: &[i64; 3]) -> [f64; 3] {
        t.map(|x| self.texel.to_f64(x))
    }

    /// The weights' coordinate rounding times the spread of the texels read, plus the one final
    /// rounding.
    fn check<C: Checks>(&self, probe: &ProbeUnit, r: &Evaluated<'_, Self>, c: &mut C) {
        for ch in 0..3 {
            c.end_to_end(Signal::EnvColor, &self.texel, r.fixed[ch], r.float[ch]);
        }
        let (f, sel) = r.shadow_in;
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        self.fixed_texels_f64(probe, f, sel, |_, t| {
            for v in t {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        });
        let sel = clamp_selection(sel, self.level_count());
        let (w, h) = self.level_size(sel.lod.level);
        let ew = probe.weight_error(w.max(h), sel.probes);
        let spread = if hi >= lo { hi - lo } else { 0.0 };
        // The lobe table's rounding: its row's Σ|w_i − exact_i| times the spread (½ would do:
        // both rows sum to one).
        let table = self
            .lobe
            .as_ref()
            .map_or(0.0, |l| l.l1_error(probe.kind, sel.probes));
        let bound = (4.0 * ew + table) * spread + 2.0 * self.texel.rounding_error();
        c.local(
            Signal::EnvColor,
            max_diff(r.dequantized, r.shadow),
            bound,
            false,
        );
    }
}

impl EnvMap {
    /// The fixed map's texels of a footprint, dequantized, with the float twin's weights.
    fn fixed_texels_f64(
        &self,
        probe: &ProbeUnit,
        f: &FragmentUv<f64>,
        sel: &AnisoOut<f64>,
        mut visit: impl FnMut(f64, [f64; 3]),
    ) {
        let sel = clamp_selection(sel, self.level_count());
        if self.is_cube() {
            let (face, s) = split_face_f64(f.u);
            self.texels_f64(probe.kind, CubeAddr { face }, s, f.v, &sel, |l, x, y, w| {
                Self::cube_visit(&self.fixed, l, face, x, y, w, |w, t| {
                    visit(w, t.map(|c| self.texel.to_f64(c)))
                })
            });
            return;
        }
        self.texels_f64(probe.kind, ENV_WRAP, f.u, f.v, &sel, |l, x, y, w| {
            let level = &self.fixed[l as usize];
            let t = level.texels[(y * level.width + x) as usize];
            visit(w, t.map(|c| self.texel.to_f64(c)));
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::preset;

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|x| x / l)
    }

    #[test]
    fn direction_mapping_fixed_matches_float() {
        let cfg = preset("d3d11").unwrap();
        let unitf = EnvUnit::new(&cfg).unwrap();
        let vf = cfg.effects.vector;
        let a = unitf.cordic.cfg.angle_frac_bits;
        let tol = unitf.cordic.max_error_turns() * 2.0 + 4.0 * vf.ulp();
        for r in [
            [0.3, 0.2, -0.9],
            [-0.7, -0.1, 0.7],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [1e-7, 0.5, 0.8],
        ] {
            let r = unit(r);
            let [u, v] = dir_to_uv_f64(r);
            let (ui, vi) = unitf.angles(vec_to_fixed(&vf, r));
            let (uf, vf2) = (
                ui as f64 / 2f64.powi(a as i32),
                vi as f64 / 2f64.powi(a as i32),
            );
            let du = (uf - u).abs().min(1.0 - (uf - u).abs());
            assert!(du <= tol || r[0].hypot(r[2]) < 1e-6, "{r:?}: u {uf} vs {u}");
            assert!((vf2 - v).abs() <= tol, "{r:?}: v {vf2} vs {v}");
        }
    }

    #[test]
    fn case_23_poles_and_seam() {
        // Hard case 23: at the poles and across the seam the footprint stays finite, and the
        // seam costs no spurious width.
        let cfg = preset("d3d11").unwrap();
        let unitf = EnvUnit::new(&cfg).unwrap();
        let vf = cfg.effects.vector;
        let tf = cfg.effects.tangent;
        let k = Cov {
            k11: 0.01,
            k12: 0.0,
            k22: 0.01,
        };
        let kf = Cov {
            k11: crate::fixed::grid_of_f64(&cfg.effects.roughness.cov, 0.01).unwrap() as i64,
            k12: 0,
            k22: crate::fixed::grid_of_f64(&cfg.effects.roughness.cov, 0.01).unwrap() as i64,
        };
        // A quad straddling the seam (−z·… no: +z is u = 0 ≡ 1): r ≈ +z with small ±x.
        let seam = [
            [-0.001, 0.1, 1.0],
            [0.001, 0.1, 1.0],
            [-0.001, 0.102, 1.0],
            [0.001, 0.102, 1.0],
        ];
        // A quad at the zenith.
        let pole = [
            [1e-9, 1.0, 0.0],
            [2e-3, 1.0, 0.0],
            [0.0, 1.0, 2e-3],
            [2e-3, 1.0, 2e-3],
        ];
        for quad in [seam, pole] {
            let ins: [EnvIn<f64>; 4] = quad.map(|r| EnvIn {
                r: unit(r),
                a: [0.5, 0.0, 0.1],
                b: [0.0, 0.3, 0.2],
                k,
            });
            let fl = unitf.quad_f64(&ins, true, [true; 4]);
            let mut sat = Saturations::default();
            let fixed_ins = ins.map(|e| EnvIn {
                r: vec_to_fixed(&vf, e.r),
                a: vec_to_fixed(&tf, e.a),
                b: vec_to_fixed(&tf, e.b),
                k: kf,
            });
            let fx = unitf.quad_fixed::<true>(&fixed_ins, [true; 4], &mut sat);
            // A flat surface (no bump: ∂r/∂f = 0, K = 0) has no cone term: the footprint
            // without it is the full computation's, in both number systems, saturations too.
            let flat = fixed_ins.map(|e| EnvIn {
                a: [0; 3],
                b: [0; 3],
                k: Cov::default(),
                ..e
            });
            let (mut s_full, mut s_flat) = (Saturations::default(), Saturations::default());
            assert_eq!(
                unitf.quad_fixed::<true>(&flat, [true; 4], &mut s_full),
                unitf.quad_fixed::<false>(&flat, [true; 4], &mut s_flat)
            );
            assert_eq!(s_full, s_flat);
            let flat_f = ins.map(|e| EnvIn {
                a: [0.0; 3],
                b: [0.0; 3],
                k: Cov::default(),
                ..e
            });
            assert_eq!(
                unitf.quad_f64(&flat_f, true, [true; 4]),
                unitf.quad_f64(&flat_f, false, [true; 4])
            );
            // A pixel left out keeps its angles in its neighbours' differences: the others'
            // footprints are the same.
            let mut s_some = Saturations::default();
            let some = unitf.quad_fixed::<true>(&fixed_ins, [true, false, true, true], &mut s_some);
            assert_eq!([some[0], some[2], some[3]], [fx[0], fx[2], fx[3]]);
            assert_eq!(some[1], FragmentUv::default());
            let some_f = unitf.quad_f64(&ins, true, [true, false, true, true]);
            assert_eq!([some_f[0], some_f[2], some_f[3]], [fl[0], fl[2], fl[3]]);
            for (f, x) in fl.iter().zip(&fx) {
                for d in [f.u, f.v, f.dudx, f.dvdx, f.dudy, f.dvdy] {
                    assert!(d.is_finite());
                }
                assert!((0.0..1.0).contains(&f.u) && (0.0..=1.0).contains(&f.v));
                let _ = x;
            }
            if quad == seam {
                // Pixel spread across the seam is 0.002/2π turns, not ~1.
                for f in &fl {
                    assert!(f.dudx.hypot(f.dvdx) < 0.05, "{f:?}");
                }
                for x in &fx {
                    assert!(cfg.interp.deriv.to_f64(x.dudx).abs() < 0.05, "{x:?}");
                }
            }
        }
    }

    /// The fetch sums each bilinear sample's four texels before it applies the level weight
    /// (on 64 bits when the formats allow): the same integers as Σ w·t over every texel.
    #[test]
    fn fetch_equals_the_per_texel_weighted_sum() {
        use crate::stages::sampler::SampleWork;
        use proptest::prelude::*;
        // d3d11 (64-bit inner sums), and 40-bit texels with 12-bit texel coordinates (128-bit).
        for (wide_texels, narrow) in [(false, true), (true, false)] {
            // A fresh runner per case: a runner counts its passed cases across runs.
            let mut runner = crate::test_support::seeded_runner(23 + wide_texels as u8, 400);
            let mut cfg = preset("d3d11").unwrap();
            cfg.filter.kind = FilterKind::Footprint;
            cfg.filter.max_probes = 16;
            if wide_texels {
                cfg.effects.env_texel = Format::new(20, 20, false);
                cfg.sampler.texel_coord.frac_bits = 12;
            }
            let probe = ProbeUnit::new(&cfg);
            let texel = cfg.effects.env_texel;
            assert_eq!(
                2 * probe.weight_frac_bits().0 + texel.abs_bits() <= 63,
                narrow
            );
            let mut x = 12345u32;
            let rgb: Vec<[f32; 3]> = (0..32 * 16)
                .map(|_| {
                    [0, 1, 2].map(|_| {
                        x = x.wrapping_mul(1664525).wrapping_add(1013904223);
                        (x >> 8) as f32 / (1u32 << 24) as f32 * 900.0
                    })
                })
                .collect();
            let map = EnvMap::new(32, 16, &rgb, &texel).unwrap();
            let cases =
                crate::test_support::footprint_cases(&cfg, 7, probe.sampler.lod_frac_bits());
            runner
                .run(&cases, |(u, v, sel)| {
                    let mut sat = Saturations::default();
                    let got =
                        map.fetch_fixed(&probe, u, v, &sel, &mut sat, &mut SampleWork::default());
                    let mut acc = [0i128; 3];
                    let total = probe.footprint_texels(
                        &map,
                        ENV_WRAP,
                        u,
                        v,
                        &clamp_selection(&sel, map.level_count()),
                        &mut Saturations::default(),
                        &mut SampleWork::default(),
                        |st| {
                            let l = &map.fixed[st.level as usize];
                            st.for_each_texel(|x, y, w| {
                                let t = l.texels[(y * l.width + x) as usize];
                                for ch in 0..3 {
                                    acc[ch] += w as i128 * t[ch] as i128;
                                }
                            })
                        },
                    );
                    let mut overflows = 0;
                    let want = acc.map(|s| {
                        texel.fit(div_round(s, total as i128, texel.rounding), &mut overflows)
                    });
                    prop_assert_eq!(got, want);
                    prop_assert_eq!(*sat.slot(Signal::EnvTexel), overflows);
                    Ok(())
                })
                .unwrap();
        }
    }

    /// With Gaussian lobe weights a constant environment filters to the constant exactly (each
    /// table row sums to 2^bits, so the weighted sum is the constant times the total), for both
    /// probe rules, narrow and wide inner sums and several weight widths and σ; and the fixed
    /// fetch of a noisy map stays within the compare's bound of the float twin's exact weights.
    #[test]
    fn gauss_weights_keep_a_constant_environment_constant() {
        use crate::stages::sampler::SampleWork;
        use proptest::prelude::*;
        for (kind, wide_texels, bits, sigma) in [
            (FilterKind::Footprint, false, 12, 0.5),
            (FilterKind::Footprint, true, 16, 1.5),
            (FilterKind::Ext, false, 6, 0.3),
            (FilterKind::Ext, true, 12, 2.0),
        ] {
            let mut runner = crate::test_support::seeded_runner(29 + bits as u8, 300);
            let mut cfg = preset("d3d11").unwrap();
            cfg.filter.kind = kind;
            cfg.filter.max_probes = 16;
            cfg.effects.env_weights = crate::config::EnvWeights::Gauss;
            cfg.effects.env_weight_bits = bits;
            cfg.effects.env_lobe_sigma = sigma;
            if wide_texels {
                cfg.effects.env_texel = Format::new(20, 20, false);
                cfg.sampler.texel_coord.frac_bits = 12;
            }
            let probe = ProbeUnit::new(&cfg);
            let aniso = crate::stages::aniso::AnisoUnit::new(&cfg).unwrap();
            let texel = cfg.effects.env_texel;
            let lobe = LobeWeights::of(&cfg.effects);
            assert!(lobe.is_some());
            let value = [3.25f32, 0.0078125, 900.5];
            let flat = EnvMap::new(32, 16, &vec![value; 32 * 16], &texel)
                .unwrap()
                .with_lobe(lobe.clone());
            let want = value.map(|x| from_f32(&texel, x, &mut 0));
            let mut x = 777u32;
            let rgb: Vec<[f32; 3]> = (0..32 * 16)
                .map(|_| {
                    [0, 1, 2].map(|_| {
                        x = x.wrapping_mul(1664525).wrapping_add(1013904223);
                        (x >> 8) as f32 / (1u32 << 24) as f32 * 9.0
                    })
                })
                .collect();
            let noisy = EnvMap::new(32, 16, &rgb, &texel).unwrap().with_lobe(lobe);
            let cases =
                crate::test_support::footprint_cases(&cfg, 7, probe.sampler.lod_frac_bits());
            let spread_probes = std::cell::Cell::new(0u32);
            runner
                .run(&cases, |(u, v, sel)| {
                    let mut sat = Saturations::default();
                    let mut work = SampleWork::default();
                    let got = flat.fetch_fixed(&probe, u, v, &sel, &mut sat, &mut work);
                    prop_assert_eq!(got, want, "{:?} N={}", kind, sel.probes);
                    prop_assert_eq!(sat.total(), 0);
                    // Fixed against the float twin at the same selection: within the stage's
                    // bound (weights' coordinate error, the table's L1 error, two roundings).
                    let fixed = noisy.fetch_fixed(&probe, u, v, &sel, &mut sat, &mut work);
                    let fsel = aniso.to_f64(&sel);
                    let (uf, vf) = (cfg.interp.uv.to_f64(u), cfg.interp.uv.to_f64(v));
                    let float = noisy.fetch_f64(kind, uf, vf, &fsel);
                    let csel = clamp_selection(&sel, noisy.level_count());
                    let (w, h) = noisy.level_size(csel.lod.level);
                    let ew = probe.weight_error(w.max(h), sel.probes);
                    let table = noisy.lobe.as_ref().unwrap().l1_error(kind, sel.probes);
                    let bound = (4.0 * ew + table) * 9.0 + 2.0 * texel.rounding_error();
                    for ch in 0..3 {
                        let d = (texel.to_f64(fixed[ch]) - float[ch]).abs();
                        prop_assert!(
                            d <= bound,
                            "{:?} N={} ch {}: {} > {}",
                            kind,
                            sel.probes,
                            ch,
                            d,
                            bound
                        );
                    }
                    spread_probes.set(spread_probes.get() + (sel.probes > 1) as u32);
                    Ok(())
                })
                .unwrap();
            assert!(
                spread_probes.get() > 0,
                "{kind:?}: no case had several probes"
            );
        }
    }

    /// A constant cube map filters to the constant everywhere, across edges and corners
    /// (the corner's three texels and the ×3 weights keep the sum exact), in both number
    /// systems, for every filter's footprints; a noisy cube stays within the fetch's bound of
    /// its float twin.
    #[test]
    fn constant_cube_filters_to_the_constant_across_edges_and_corners() {
        use crate::stages::sampler::SampleWork;
        use proptest::prelude::*;
        for kind in [
            FilterKind::Trilinear,
            FilterKind::Footprint,
            FilterKind::Ext,
        ] {
            let mut runner = crate::test_support::seeded_runner(41, 400);
            let mut cfg = preset("d3d11").unwrap();
            cfg.filter.kind = kind;
            cfg.filter.max_probes = 16;
            let probe = ProbeUnit::new(&cfg);
            let aniso = crate::stages::aniso::AnisoUnit::new(&cfg).unwrap();
            let texel = cfg.effects.env_texel;
            let n = 16u32;
            let value = [3.25f32, 0.0078125, 900.5];
            let flat = EnvMap::cube(
                n,
                &vec![value; (6 * n * n) as usize],
                &texel,
                EnvEncoding::Fixed,
            )
            .unwrap();
            assert_eq!(flat.level_count(), 5);
            assert_eq!(flat.level_size(0), (16, 16));
            let want = value.map(|x| from_f32(&texel, x, &mut 0));
            let mut x = 99u32;
            let rgb: Vec<[f32; 3]> = (0..6 * n * n)
                .map(|_| {
                    [0, 1, 2].map(|_| {
                        x = x.wrapping_mul(1664525).wrapping_add(1013904223);
                        (x >> 8) as f32 / (1u32 << 24) as f32 * 9.0
                    })
                })
                .collect();
            let noisy = EnvMap::cube(n, &rgb, &texel, EnvEncoding::Fixed).unwrap();
            let uf = cfg.interp.uv.frac_bits;
            let one = 1i64 << uf;
            let cases =
                crate::test_support::footprint_cases(&cfg, 7, probe.sampler.lod_frac_bits());
            let crossed = std::cell::Cell::new(0u32);
            runner
                .run(&(cases, 0usize..6), |((u, v, sel), face)| {
                    let (s, t) = (u.clamp(0, one), v.clamp(0, one));
                    let uenc = s + ((face as i64) << (uf + 1));
                    let mut sat = Saturations::default();
                    let mut work = SampleWork::default();
                    let got = flat.fetch_fixed(&probe, uenc, t, &sel, &mut sat, &mut work);
                    prop_assert_eq!(got, want, "{:?} face {} N={}", kind, face, sel.probes);
                    prop_assert_eq!(sat.total(), 0);
                    let fsel = aniso.to_f64(&sel);
                    let (uf64, vf64) = (cfg.interp.uv.to_f64(uenc), cfg.interp.uv.to_f64(t));
                    let f = flat.fetch_f64(kind, uf64, vf64, &fsel);
                    for ch in 0..3 {
                        let rel = (f[ch] - value[ch] as f64).abs() / value[ch] as f64;
                        prop_assert!(rel < 1e-12, "{:?} float {:?}", kind, f);
                    }
                    // Noisy: fixed within the stage's bound of the float twin.
                    let fixed = noisy.fetch_fixed(&probe, uenc, t, &sel, &mut sat, &mut work);
                    let float = noisy.fetch_f64(kind, uf64, vf64, &fsel);
                    let csel = clamp_selection(&sel, noisy.level_count());
                    let (w, _) = noisy.level_size(csel.lod.level);
                    let ew = probe.weight_error(w, sel.probes);
                    let bound = 4.0 * ew * 9.0 + 2.0 * texel.rounding_error();
                    for ch in 0..3 {
                        let d = (texel.to_f64(fixed[ch]) - float[ch]).abs();
                        prop_assert!(d <= bound, "{:?} ch {}: {} > {}", kind, ch, d, bound);
                    }
                    let w0 = w as i64;
                    let edge = |c: i64| {
                        let x = (c * w0 * 2 - one) >> (uf + 1);
                        x < 0 || x + 1 >= w0
                    };
                    crossed.set(crossed.get() + (edge(s) || edge(t)) as u32);
                    Ok(())
                })
                .unwrap();
            assert!(crossed.get() > 20, "{kind:?}: few samples crossed an edge");
        }
    }

    /// The cube lookup on directions exactly on an edge and at a corner: the faces the tie
    /// rule picks, finite coordinates and footprints, fixed within the compare's bounds of the
    /// float twin; and a flat cube's lookup there is the constant.
    #[test]
    fn cube_lookup_on_edges_and_corners_is_stable() {
        use crate::stages::sampler::SampleWork;
        for name in ["d3d11", "wide", "vulkan-core"] {
            let cfg = preset(name).unwrap();
            let unitf = EnvUnit::new(&cfg).unwrap();
            let (vf, tf) = (cfg.effects.vector, cfg.effects.tangent);
            let k = Cov {
                k11: 0.01,
                k12: 0.002,
                k22: 0.02,
            };
            let kq =
                |x: f64| crate::fixed::grid_of_f64(&cfg.effects.roughness.cov, x).unwrap() as i64;
            let kf = Cov {
                k11: kq(0.01),
                k12: kq(0.002),
                k22: kq(0.02),
            };
            let e = 1e-3;
            // Centred on the +x/−z edge, the +x/+y/+z corner, and a quad inside +z.
            let quads = [
                [
                    [1.0, 0.0, -1.0],
                    [1.0, 0.0, -1.0 - e],
                    [1.0, e, -1.0],
                    [1.0, e, -1.0 - e],
                ],
                [
                    [1.0, 1.0, 1.0],
                    [1.0 - e, 1.0, 1.0],
                    [1.0, 1.0 - e, 1.0],
                    [1.0, 1.0, 1.0 - e],
                ],
                [
                    [0.1, 0.2, 1.0],
                    [0.1 + e, 0.2, 1.0],
                    [0.1, 0.2 + e, 1.0],
                    [0.1 + e, 0.2 + e, 1.0],
                ],
            ];
            let flat = EnvMap::cube(
                8,
                &[[2.0f32, 1.0, 0.5]; 6 * 64],
                &cfg.effects.env_texel,
                EnvEncoding::Fixed,
            )
            .unwrap();
            let probe = ProbeUnit::new(&cfg);
            for (qi, quad) in quads.iter().enumerate() {
                let ins: [EnvIn<f64>; 4] = quad.map(|r| EnvIn {
                    r: unit(r),
                    a: [0.5, 0.0, 0.1],
                    b: [0.0, 0.3, 0.2],
                    k,
                });
                let fixed_ins = ins.map(|e| EnvIn {
                    r: vec_to_fixed(&vf, e.r),
                    a: vec_to_fixed(&tf, e.a),
                    b: vec_to_fixed(&tf, e.b),
                    k: kf,
                });
                let mut sat = Saturations::default();
                let fx = unitf.cube_quad_fixed::<true>(&fixed_ins, [true; 4], &mut sat);
                // The shadow: the float twin on the fixed inputs.
                let deq = fixed_ins.map(|e| EnvIn {
                    r: e.r.map(|c| vf.to_f64(c)),
                    a: e.a.map(|c| tf.to_f64(c)),
                    b: e.b.map(|c| tf.to_f64(c)),
                    k: Cov {
                        k11: cfg.effects.roughness.cov.to_f64(e.k.k11),
                        k12: cfg.effects.roughness.cov.to_f64(e.k.k12),
                        k22: cfg.effects.roughness.cov.to_f64(e.k.k22),
                    },
                });
                let sh = unitf.cube_quad_f64(&deq, true, [true; 4]);
                assert_eq!(sat.total(), 0, "{name} quad {qi}");
                let first = fx[0];
                let (face, _) = split_face(first.u, cfg.interp.uv.frac_bits);
                assert_eq!(face, [0, 0, 4][qi], "{name} quad {qi}");
                for (x, f) in fx.iter().zip(&sh) {
                    let d = unitf.frag_to_f64(x);
                    let (fa, sa) = split_face_f64(d.u);
                    let (fb, sb) = split_face_f64(f.u);
                    assert_eq!(fa, fb);
                    assert!(
                        (sa - sb).abs() < 1e-6 && (d.v - f.v).abs() < 1e-6,
                        "{d:?} {f:?}"
                    );
                    for c in [f.dudx, f.dvdx, f.dudy, f.dvdy] {
                        assert!(c.is_finite() && c.abs() < 1.0, "{f:?}");
                    }
                    let mag = [f.dudx.hypot(f.dvdx), f.dudy.hypot(f.dvdy)];
                    let dm = [d.dudx.hypot(d.dvdx), d.dudy.hypot(d.dvdy)];
                    assert!(
                        (mag[0] - dm[0]).abs() <= 1e-3 * mag[0] + 1e-9,
                        "{name} {dm:?} {mag:?}"
                    );
                    // The flat cube reads its constant at the lookup, whatever the footprint.
                    let sel = AnisoOut::<i64> {
                        probes: 1,
                        ..Default::default()
                    };
                    let mut work = SampleWork::default();
                    let c = flat.fetch_fixed(&probe, x.u, x.v, &sel, &mut sat, &mut work);
                    assert_eq!(
                        c,
                        [2.0f32, 1.0, 0.5].map(|v| from_f32(&cfg.effects.env_texel, v, &mut 0))
                    );
                }
                // The edge quad's pixel footprint (no cone) is a few thousandths of a face, not a
                // face.
                if qi == 0 {
                    let px = unitf.cube_quad_fixed::<false>(&fixed_ins, [true; 4], &mut sat);
                    let d = unitf.frag_to_f64(&px[0]);
                    assert!(d.dudx.hypot(d.dvdx) < 0.01, "{d:?}");
                }
            }
        }
    }

    #[test]
    fn axes_reproduce_the_covariance() {
        for (a, b, c) in [
            (4.0, 1.0, 2.0),
            (1.0, 0.0, 1.0),
            (0.0, 0.0, 0.0),
            (1e-6, 3e-7, 9e-6),
            (2.0, -1.9, 2.0),
        ] {
            let (m, n) = axes_f64(a, b, c);
            let s11 = m[0] * m[0] + n[0] * n[0];
            let s12 = m[0] * m[1] + n[0] * n[1];
            let s22 = m[1] * m[1] + n[1] * n[1];
            let scale = a + c + 1e-30;
            assert!(
                (s11 - a).abs() / scale < 1e-9
                    && (s12 - b).abs() / scale < 1e-9
                    && (s22 - c).abs() / scale < 1e-9
            );
        }
    }
}
