//! The ground truth: a float render that integrates each pixel square (box filter) by stratified
//! supersampling of the finest texture level.
//!
//! Rays are cast through the scene's world-space triangles (the object triangles, unclipped;
//! through a BVH, `bvh`, with the brute-force closest-hit rule), the uv of a hit is perspective exact (barycentric in world space)
//! and its colour is `bilinear_f64` of level 0; a ray that hits nothing sees the background.
//!
//! The sample count adapts to the texel footprint. Per pixel, nine probe rays (corners, edge
//! midpoints, centre) measure the screen-space uv derivatives by ray differentials on the hit
//! triangle's plane; the largest lengths of ∂(u,v)/∂x and ∂(u,v)/∂y in level-0 texels give
//! n_x = clamp(⌈extent_x·density⌉, 1, cap) and n_y likewise, so an anisotropic footprint gets an
//! anisotropic n_x × n_y grid. A pixel whose probes see a geometry edge (hit and miss, or two
//! materials) gets at least ⌈edge_samples_per_axis·density⌉ per axis so that silhouettes are
//! integrated too. The grid then refines per pixel while its error estimate (half the difference
//! of its two checkerboard halves) exceeds `TruthOptions::tolerance`. Each sample sits in its own grid cell, jittered by a hash of (pixel, sample):
//! the output is the same on every run and for every thread count.

use anyhow::{Context, Result};
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use texsim_models::config::EffectsConfig;
use texsim_models::stages::bump::{BumpMap, RoughnessMode};
use texsim_models::stages::envmap::EnvMap;
use texsim_models::stages::frame::{FrameUnit, PrimGeom};
use texsim_models::stages::highlight::highlight_f64;
use texsim_models::stages::radiance::radiance_f64;
use texsim_models::stages::sampler::Wrap;
use texsim_models::stages::surface::surface_f64;
use texsim_models::texture::{bilinear_f64, Texture};

pub mod bvh;

use crate::scene::camera::Rays;
use crate::scene::raster::NEAR_CLIP_FACTOR;
use crate::scene::Scene;
use bvh::{Aabb, Bvh};

/// How densely to sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthOptions {
    /// Cap on samples per pixel along each screen axis.
    pub max_samples_per_axis: u32,
    /// Samples per level-0 texel along each axis (1.0; 2.0 for the convergence check).
    pub density: f64,
    /// Minimum samples per axis (before `density`) in pixels that contain a geometry edge.
    pub edge_samples_per_axis: u32,
    /// Minimum samples per axis (before `density`) in every pixel. 1 = the texel-driven count
    /// alone. The default 4 integrates magnified texture detail (a pixel smaller than a texel,
    /// where one jittered sample would land anywhere on a bilinear edge ramp): on checker-plane it
    /// cuts the density 1-vs-2 difference from 0.93 to 0.28 levels in mean, for 30% more samples.
    pub min_samples_per_axis: u32,
    /// Target of the estimated error of a pixel's mean, in 8-bit levels (largest channel), at
    /// density 1; density d aims at `tolerance / d`. A pixel refines (doubles its grid per axis,
    /// fresh jitter) while half the difference between its two interleaved half-estimates
    /// exceeds the target, up to the cap. 0 = no refinement (the footprint-driven grid alone).
    pub tolerance: f64,
}

impl Default for TruthOptions {
    fn default() -> Self {
        TruthOptions {
            max_samples_per_axis: 64,
            density: 1.0,
            edge_samples_per_axis: 8,
            min_samples_per_axis: 4,
            tolerance: 0.1,
        }
    }
}

/// Largest accepted `max_samples_per_axis` (4096² samples in one pixel already takes minutes).
pub const MAX_SAMPLES_PER_AXIS: u32 = 4096;

impl TruthOptions {
    /// A clear error for options the renderer cannot honour.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_SAMPLES_PER_AXIS).contains(&self.max_samples_per_axis) {
            anyhow::bail!(
                "max samples per axis = {} is invalid (expected 1..={MAX_SAMPLES_PER_AXIS})",
                self.max_samples_per_axis
            );
        }
        if !(self.density.is_finite() && self.density > 0.0 && self.density <= 1024.0) {
            anyhow::bail!(
                "density = {} is invalid (expected a number in (0, 1024])",
                self.density
            );
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            anyhow::bail!(
                "tolerance = {} is invalid (expected a finite number of levels ≥ 0)",
                self.tolerance
            );
        }
        Ok(())
    }

    /// The same truth twice as fine: double density (which also halves the error target).
    pub fn doubled(&self) -> TruthOptions {
        TruthOptions {
            density: 2.0 * self.density,
            ..*self
        }
    }
}

/// The truth image in texel units (0..=255 per channel), row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthImage {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<[f64; 4]>,
    pub samples_total: u64,
    pub samples_max_per_pixel: u32,
}

impl TruthImage {
    pub fn pixel(&self, x: u32, y: u32) -> [f64; 4] {
        self.rgba[(y * self.width + x) as usize]
    }
}

/// The nearest intersection of a primary ray with the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index into `Scene::triangles`.
    pub triangle: usize,
    /// Ray parameter = view depth w of the hit.
    pub t: f64,
    /// Perspective-exact texture coordinates.
    pub uv: DVec2,
    /// Barycentric coordinates of the hit (weights of vertices 1 and 2).
    pub bary: DVec2,
    /// World-space hit point.
    pub point: DVec3,
    /// Length in level-0 texels of ∂(u,v)/∂x and ∂(u,v)/∂y (screen pixels).
    pub extent_texels: DVec2,
}

/// A triangle prepared for ray casting from the fixed camera origin.
struct PreparedTriangle {
    normal: DVec3,
    /// normal · (p0 − origin).
    plane_offset: f64,
    /// Dual basis: b1 = g1·(P − p0), b2 = g2·(P − p0).
    g1: DVec3,
    g2: DVec3,
    /// g1·(origin − p0), g2·(origin − p0).
    g1_origin: f64,
    g2_origin: f64,
    uv0: DVec2,
    duv1: DVec2,
    duv2: DVec2,
    /// Level-0 size of the triangle's texture, to measure footprints in texels.
    texels: DVec2,
}

/// Primary rays of a scene's camera against its triangles.
pub struct RayCaster<'a> {
    scene: &'a Scene,
    rays: Rays,
    ddx: DVec3,
    ddy: DVec3,
    t_min: f64,
    triangles: Vec<Option<PreparedTriangle>>,
    bvh: Bvh,
}

impl<'a> RayCaster<'a> {
    /// `textures` = `scene.load_textures()` (used for their sizes).
    pub fn new(scene: &'a Scene, textures: &[Texture]) -> RayCaster<'a> {
        assert_eq!(
            textures.len(),
            scene.textures.len(),
            "RayCaster: textures must be scene.load_textures()"
        );
        let cam = &scene.camera;
        let rays = cam.rays(scene.width, scene.height);
        let (ddx, ddy) = rays.derivatives();
        let origin = cam.position;
        let triangles = scene
            .triangles
            .iter()
            .map(|tri| {
                let [p0, p1, p2] = tri.positions;
                let (e1, e2) = (p1 - p0, p2 - p0);
                let normal = e1.cross(e2);
                let nn = normal.length_squared();
                if !(nn > 0.0 && nn.is_finite()) {
                    return None; // degenerate: never hit
                }
                let g1 = e2.cross(normal) / nn;
                let g2 = normal.cross(e1) / nn;
                let mat = &scene.materials[tri.material as usize];
                let tex = &textures[mat.texture as usize];
                // Shaded materials vary with the bump map's texels too: count the finer.
                let bump = mat
                    .shading
                    .and_then(|s| s.bump)
                    .map(|b| &textures[scene.bump_maps[b as usize].texture as usize]);
                let (tw, th) = bump.map_or((tex.width(), tex.height()), |b| {
                    (tex.width().max(b.width()), tex.height().max(b.height()))
                });
                Some(PreparedTriangle {
                    normal,
                    plane_offset: normal.dot(p0 - origin),
                    g1,
                    g2,
                    g1_origin: g1.dot(origin - p0),
                    g2_origin: g2.dot(origin - p0),
                    uv0: tri.uvs[0],
                    duv1: tri.uvs[1] - tri.uvs[0],
                    duv2: tri.uvs[2] - tri.uvs[0],
                    texels: DVec2::new(tw as f64, th as f64),
                })
            })
            .collect::<Vec<_>>();
        let boxes: Vec<Option<Aabb>> = scene
            .triangles
            .iter()
            .zip(&triangles)
            .map(|(tri, prep)| prep.as_ref().map(|_| Aabb::of_points(&tri.positions)))
            .collect();
        RayCaster {
            scene,
            rays,
            ddx,
            ddy,
            t_min: NEAR_CLIP_FACTOR * cam.near,
            bvh: Bvh::build(&boxes),
            triangles,
        }
    }

    /// The nearest hit through screen point (sx, sy) (pixel centres at +½), ties to the earlier
    /// triangle; only hits at depth ≥ the recorder's near clip plane count. Through the BVH.
    pub fn hit(&self, sx: f64, sy: f64) -> Option<Hit> {
        self.hit_with(sx, sy, true)
    }

    /// `extents` = false leaves `extent_texels` zero (a sample needs no footprint).
    fn hit_with(&self, sx: f64, sy: f64, extents: bool) -> Option<Hit> {
        let d = self.direction(sx, sy);
        let (i, t, (b1, b2)) = self
            .bvh
            .closest(self.scene.camera.position, d, |i, bound| {
                self.intersect(i, d, bound)
            })?;
        Some(self.finish(i, t, b1, b2, d, extents))
    }

    /// [`hit`](Self::hit) by testing every triangle in order: the reference the BVH must match.
    pub fn hit_brute_force(&self, sx: f64, sy: f64) -> Option<Hit> {
        let d = self.direction(sx, sy);
        let mut best: Option<(usize, f64, f64, f64)> = None;
        for i in 0..self.triangles.len() {
            if let Some((t, (b1, b2))) = self.intersect(i, d, f64::INFINITY) {
                if best.is_none_or(|b| t < b.1) {
                    best = Some((i, t, b1, b2));
                }
            }
        }
        let (i, t, b1, b2) = best?;
        Some(self.finish(i, t, b1, b2, d, true))
    }

    fn direction(&self, sx: f64, sy: f64) -> DVec3 {
        self.rays.direction(sx, sy)
    }

    /// Triangle i's hit by direction d: (t, barycentrics), inside and beyond the near plane;
    /// none too for t > `bound` (it cannot be the closest).
    fn intersect(&self, i: usize, d: DVec3, bound: f64) -> Option<(f64, (f64, f64))> {
        let tri = self.triangles[i].as_ref()?;
        let denom = tri.normal.dot(d);
        if denom == 0.0 {
            return None;
        }
        let t = tri.plane_offset / denom;
        if t.is_nan() || t < self.t_min || t > bound {
            return None;
        }
        let b1 = tri.g1_origin + t * tri.g1.dot(d);
        let b2 = tri.g2_origin + t * tri.g2.dot(d);
        (b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0).then_some((t, (b1, b2)))
    }

    fn finish(&self, i: usize, t: f64, b1: f64, b2: f64, d: DVec3, extents: bool) -> Hit {
        let s = self.scene;
        let tri = self.triangles[i].as_ref().unwrap();
        // Ray differentials: dP/ds = t·(dd/ds − d·(n·dd/ds)/(n·d)) on the triangle's plane.
        let nd = tri.normal.dot(d);
        let extent = |dd: DVec3| {
            let dp = (dd - d * (tri.normal.dot(dd) / nd)) * t;
            let duv = tri.duv1 * tri.g1.dot(dp) + tri.duv2 * tri.g2.dot(dp);
            (duv * tri.texels).length()
        };
        Hit {
            triangle: i,
            t,
            uv: tri.uv0 + tri.duv1 * b1 + tri.duv2 * b2,
            bary: DVec2::new(b1, b2),
            point: s.camera.position + d * t,
            extent_texels: if extents {
                DVec2::new(extent(self.ddx), extent(self.ddy))
            } else {
                DVec2::ZERO
            },
        }
    }
}

/// What the truth needs of a shaded scene: the finest bump level and the environment's level 0.
pub struct TruthShading {
    bumps: Vec<BumpMap>,
    env: Option<EnvMap>,
    pole_threshold: f64,
}

impl TruthShading {
    pub fn new(scene: &Scene, textures: &[Texture]) -> Result<Option<TruthShading>> {
        if scene.materials.iter().all(|m| m.shading.is_none()) {
            return Ok(None);
        }
        let cfg = EffectsConfig::default();
        let bumps = scene
            .load_bump_fields(textures)?
            .iter()
            .map(|b| BumpMap::new(b.width, b.height, &b.f, RoughnessMode::Off, &cfg.roughness))
            .collect::<Result<Vec<_>, _>>()?;
        let env = match scene.load_environment()? {
            Some(e) => Some(
                EnvMap::of_layout(
                    e.width,
                    e.height,
                    &e.rgb,
                    &cfg.env_texel,
                    texsim_models::units::hdr::EnvEncoding::Fixed,
                    e.layout,
                )
                .context("environment")?,
            ),
            None => None,
        };
        let pole_threshold =
            cfg.pole_threshold_raw as f64 * (-2.0 * cfg.vector.frac_bits as f64).exp2();
        Ok(Some(TruthShading {
            bumps,
            env,
            pole_threshold,
        }))
    }

    /// Radiance · 255 of one sample: the float twin's frame, the finest bump level (bilinear),
    /// the exact reflection and a bilinear lookup of the environment's level 0.
    fn shade(&self, scene: &Scene, hit: &Hit, color: [f64; 4]) -> [f64; 4] {
        let tri = &scene.triangles[hit.triangle];
        let m = &scene.materials[tri.material as usize];
        let Some(sh) = m.shading else { return color };
        let eye = scene.camera.position;
        let mut g = PrimGeom::<f64>::default();
        for k in 0..3 {
            g.normal[k] = tri.normals[k].to_array();
            g.to_eye[k] = (eye - tri.positions[k]).to_array();
            let split = |t: DVec3| (t.normalize_or_zero().to_array(), t.length());
            (g.dir_u[k], g.len_u[k]) = split(tri.tangents[k][0]);
            (g.dir_v[k], g.len_v[k]) = split(tri.tangents[k][1]);
        }
        // The exact eye vector at the hit (interpolating to_eye is exact too).
        let main = sh.main_direction.map(|x| x as f64);
        let mut frame = FrameUnit::run_f64(
            sh.frame,
            main,
            &g,
            hit.bary.x,
            hit.bary.y,
            self.pole_threshold,
        );
        frame.view = (eye - hit.point).normalize_or_zero().to_array();
        let f = match sh.bump {
            Some(b) => self.bumps[b as usize].finest_f64(
                Wrap {
                    u: sh.bump_wrap_u,
                    v: sh.bump_wrap_v,
                },
                hit.uv.x,
                hit.uv.y,
            ),
            None => [0.0; 2],
        };
        let surface = surface_f64(&frame, f);
        let env = self
            .env
            .as_ref()
            .map_or([0.0; 3], |e| e.finest_f64(surface.r));
        // The truth's bumps are resolved: the highlight of the finest level has no roughness.
        let highlight = if sh.lighting.has_highlight() {
            highlight_f64(
                &surface,
                &frame,
                &Default::default(),
                &sh.lighting,
                RoughnessMode::Off,
            )
        } else {
            0.0
        };
        let l = radiance_f64(&surface, &sh.lighting, &color, &env, highlight);
        [l[0] * 255.0, l[1] * 255.0, l[2] * 255.0, 255.0]
    }
}

/// Render the ground truth. `textures` = `scene.load_textures()`. Shaded materials give
/// radiance · 255 (linear), plain ones their texel colour.
pub fn render_truth(
    scene: &Scene,
    textures: &[Texture],
    opts: &TruthOptions,
) -> Result<TruthImage> {
    opts.validate()?;
    let shading = TruthShading::new(scene, textures)?;
    let caster = RayCaster::new(scene, textures);
    let (w, h) = (scene.width, scene.height);
    let mut rgba = vec![[0.0; 4]; w as usize * h as usize];
    let (samples_total, samples_max_per_pixel) = rgba
        .par_chunks_mut(w as usize)
        .enumerate()
        .map(|(py, row)| {
            let mut total = 0u64;
            let mut max = 0u32;
            for (px, out) in row.iter_mut().enumerate() {
                let (colour, n) = render_pixel(
                    &caster,
                    textures,
                    shading.as_ref(),
                    opts,
                    px as u32,
                    py as u32,
                );
                *out = colour;
                total += n as u64;
                max = max.max(n);
            }
            (total, max)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1.max(b.1)));
    Ok(TruthImage {
        width: w,
        height: h,
        rgba,
        samples_total,
        samples_max_per_pixel,
    })
}

/// Samples per axis for pixel (px, py): from the probes' footprints, at least the edge minimum
/// where the probes see a geometry edge.
fn sample_grid(caster: &RayCaster, opts: &TruthOptions, px: u32, py: u32) -> (u32, u32) {
    let cap = opts.max_samples_per_axis.max(1);
    let count = |texels: f64| (texels * opts.density).ceil().clamp(1.0, cap as f64) as u32;
    let mut extent = DVec2::ZERO;
    let (mut hits, mut misses) = (0, 0);
    let mut material = None;
    let mut mixed_materials = false;
    for j in 0..3 {
        for i in 0..3 {
            let (sx, sy) = (px as f64 + 0.5 * i as f64, py as f64 + 0.5 * j as f64);
            match caster.hit(sx, sy) {
                Some(hit) => {
                    hits += 1;
                    let m = caster.scene.triangles[hit.triangle].material;
                    mixed_materials |= material.is_some_and(|prev| prev != m);
                    material = Some(m);
                    if hit.extent_texels.is_finite() {
                        extent = extent.max(hit.extent_texels);
                    } else {
                        extent = DVec2::splat(f64::INFINITY);
                    }
                }
                None => misses += 1,
            }
        }
    }
    let floor = count(opts.min_samples_per_axis as f64);
    let (mut nx, mut ny) = (count(extent.x).max(floor), count(extent.y).max(floor));
    if (hits > 0 && misses > 0) || mixed_materials {
        let edge = count(opts.edge_samples_per_axis as f64);
        nx = nx.max(edge);
        ny = ny.max(edge);
    }
    (nx, ny)
}

/// One pixel's box-filtered colour and the samples it cast: the footprint-driven grid, refined
/// while its error estimate exceeds the target (see [`TruthOptions::tolerance`]).
fn render_pixel(
    caster: &RayCaster,
    textures: &[Texture],
    shading: Option<&TruthShading>,
    opts: &TruthOptions,
    px: u32,
    py: u32,
) -> ([f64; 4], u32) {
    let cap = opts.max_samples_per_axis.max(1);
    let target = opts.tolerance / opts.density;
    let (mut nx, mut ny) = sample_grid(caster, opts, px, py);
    let mut spent = 0u32;
    for round in 0u32.. {
        let (mean, error) = sample_pixel(caster, textures, shading, px, py, (nx, ny), round);
        spent = spent.saturating_add(nx * ny);
        let done = target == 0.0 || error <= target || (nx >= cap && ny >= cap);
        if done {
            return (mean, spent);
        }
        (nx, ny) = ((2 * nx).min(cap), (2 * ny).min(cap));
    }
    unreachable!("the grid reaches the cap")
}

/// The mean over a jittered nx × ny grid and its error estimate: half the largest channel
/// difference between the two checkerboard halves of the grid (infinite for one sample).
fn sample_pixel(
    caster: &RayCaster,
    textures: &[Texture],
    shading: Option<&TruthShading>,
    px: u32,
    py: u32,
    (nx, ny): (u32, u32),
    round: u32,
) -> ([f64; 4], f64) {
    let scene = caster.scene;
    let background = scene.background.map(f64::from);
    let mut sum = [[0.0; 4]; 2];
    let mut count = [0u32; 2];
    for j in 0..ny {
        for i in 0..nx {
            let (rx, ry) = jitter(px, py, (j * nx + i) as u64 | (round as u64) << 32);
            let sx = px as f64 + (i as f64 + rx) / nx as f64;
            let sy = py as f64 + (j as f64 + ry) / ny as f64;
            let c = match caster.hit_with(sx, sy, false) {
                Some(hit) => {
                    let m = &scene.materials[scene.triangles[hit.triangle].material as usize];
                    let level = &textures[m.texture as usize].levels[0];
                    let c = bilinear_f64(level, hit.uv.x, hit.uv.y, m.wrap_u, m.wrap_v);
                    match shading {
                        Some(sh) if m.shading.is_some() => sh.shade(scene, &hit, c),
                        _ => c,
                    }
                }
                None => background,
            };
            let half = ((i + j) & 1) as usize;
            count[half] += 1;
            for k in 0..4 {
                sum[half][k] += c[k];
            }
        }
    }
    let n = (count[0] + count[1]) as f64;
    let mean = std::array::from_fn(|k| (sum[0][k] + sum[1][k]) / n);
    let error = if count[1] == 0 {
        f64::INFINITY
    } else {
        (0..4)
            .map(|k| 0.5 * (sum[0][k] / count[0] as f64 - sum[1][k] / count[1] as f64).abs())
            .fold(0.0, f64::max)
    };
    (mean, error)
}

/// Two numbers in [0, 1) from (pixel, sample): splitmix64. `sample` = index in the grid, plus
/// the refinement round in the high 32 bits (round 0 = the sample of the unrefined grid).
fn jitter(px: u32, py: u32, sample: u64) -> (f64, f64) {
    let a = splitmix64(((px as u64) << 32) | py as u64);
    let b = splitmix64(a ^ sample);
    let c = splitmix64(b);
    let unit = |x: u64| (x >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    (unit(b), unit(c))
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The convergence check: the truth at `opts.density` against `2·opts.density`, in 8-bit levels.
/// Per pixel the difference is the largest over the four channels; returns its maximum and mean
/// over the image.
pub fn truth_convergence(
    scene: &Scene,
    textures: &[Texture],
    opts: &TruthOptions,
) -> Result<(f64, f64)> {
    let a = render_truth(scene, textures, opts)?;
    let b = render_truth(scene, textures, &opts.doubled())?;
    let diffs: Vec<f64> = a
        .rgba
        .iter()
        .zip(&b.rgba)
        .map(|(p, q)| (0..4).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
        .collect();
    let max = diffs.iter().copied().fold(0.0, f64::max);
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    Ok((max, mean))
}
