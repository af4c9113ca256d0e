//! The recorder's float rasterizer: clip-space clipping, coverage with the top-left rule,
//! nearest-primitive visibility, and the fragment-quad orders.
//!
//! Clipping (Sutherland–Hodgman, in clip space) keeps w ≥ 0.999·near and the guard band
//! |x| ≤ 2w, |y| ≤ 2w, so every screen coordinate lies in [−W/2, 1.5W] × [−H/2, 1.5H]. New
//! vertices interpolate all attributes linearly in clip space, computed from the inside endpoint
//! so that an edge shared by two triangles is cut at exactly the same point in both.
//!
//! Coverage: a pixel is covered when its centre is inside the triangle (f64 edge functions, either
//! winding, top-left rule). Edge functions are evaluated with the endpoints in a canonical order,
//! so the two triangles sharing an edge get exactly opposite values there and a centre on the
//! edge belongs to exactly one of them.

use glam::{DVec2, DVec4};

use crate::trace::{FragmentOrder, TILE_QUADS};

/// A clip-space vertex with its texture coordinates, in f64 while clipping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipVertex {
    pub clip: DVec4,
    pub uv: DVec2,
    /// Shading geometry (world space): normal, t_u, t_v, to_eye.
    pub geom: [glam::DVec3; 4],
}

impl ClipVertex {
    fn lerp(self, other: ClipVertex, t: f64) -> ClipVertex {
        ClipVertex {
            clip: self.clip + (other.clip - self.clip) * t,
            uv: self.uv + (other.uv - self.uv) * t,
            geom: [0, 1, 2, 3].map(|k| self.geom[k] + (other.geom[k] - self.geom[k]) * t),
        }
    }
}

/// The guard band: |x|, |y| ≤ GUARD_BAND·w.
pub const GUARD_BAND: f64 = 2.0;
/// The near clip plane sits at w = NEAR_CLIP_FACTOR·near.
pub const NEAR_CLIP_FACTOR: f64 = 0.999;

/// One clip plane: inside when `distance ≥ 0`; `snap` puts a new vertex exactly on it.
#[derive(Clone, Copy)]
enum Plane {
    Near(f64),
    /// sign·coord ≤ GUARD_BAND·w, coord 0 = x, 1 = y.
    Guard {
        coord: usize,
        sign: f64,
    },
}

impl Plane {
    fn distance(self, c: DVec4) -> f64 {
        match self {
            Plane::Near(w_min) => c.w - w_min,
            Plane::Guard { coord, sign } => GUARD_BAND * c.w - sign * c[coord],
        }
    }

    fn snap(self, c: &mut DVec4) {
        match self {
            Plane::Near(w_min) => c.w = w_min,
            Plane::Guard { coord, sign } => c[coord] = sign * GUARD_BAND * c.w,
        }
    }
}

/// Clip a triangle to the near plane and the guard band; returns the polygon (0 or ≥ 3 vertices).
pub fn clip_triangle(tri: [ClipVertex; 3], near: f64) -> Vec<ClipVertex> {
    let planes = [
        Plane::Near(NEAR_CLIP_FACTOR * near),
        Plane::Guard {
            coord: 0,
            sign: 1.0,
        },
        Plane::Guard {
            coord: 0,
            sign: -1.0,
        },
        Plane::Guard {
            coord: 1,
            sign: 1.0,
        },
        Plane::Guard {
            coord: 1,
            sign: -1.0,
        },
    ];
    let mut poly = tri.to_vec();
    for plane in planes {
        if poly.is_empty() {
            break;
        }
        let mut out = Vec::with_capacity(poly.len() + 1);
        for i in 0..poly.len() {
            let cur = poly[i];
            let next = poly[(i + 1) % poly.len()];
            let (dc, dn) = (plane.distance(cur.clip), plane.distance(next.clip));
            if dc >= 0.0 {
                out.push(cur);
            }
            if (dc >= 0.0) != (dn >= 0.0) {
                // Interpolate from the inside endpoint: the same cut for both owners of an edge.
                let (inside, outside, di, dout) = if dc >= 0.0 {
                    (cur, next, dc, dn)
                } else {
                    (next, cur, dn, dc)
                };
                let mut v = inside.lerp(outside, di / (di - dout));
                plane.snap(&mut v.clip);
                out.push(v);
            }
        }
        poly = out;
    }
    if poly.len() < 3 {
        poly.clear();
    }
    poly
}

/// Round a clipped vertex to the f32 the trace stores, keeping it inside the clip volume
/// (f32 rounding must not push it past the guard band or the near plane).
pub fn to_f32_clip(v: &ClipVertex, near: f64) -> ([f32; 4], [f32; 2]) {
    let w_min = NEAR_CLIP_FACTOR * near;
    let w = v.clip.w.max(w_min);
    let mut w32 = w as f32;
    if (w32 as f64) < w_min {
        w32 = next_up(w32);
    }
    let band = (GUARD_BAND * w32 as f64) as f32; // exact: ×2 of an f32
    let x = (v.clip.x as f32).clamp(-band, band);
    let y = (v.clip.y as f32).clamp(-band, band);
    ([x, y, v.clip.z as f32, w32], [v.uv.x as f32, v.uv.y as f32])
}

fn next_up(x: f32) -> f32 {
    f32::from_bits(x.to_bits() + 1) // x > 0 and finite here
}

/// A triangle in screen space, oriented so that its edge functions are positive inside.
#[derive(Clone, Copy, Debug)]
pub struct ScreenTriangle {
    pub p: [DVec2; 3],
    /// 1/w at each vertex.
    pub q: [f64; 3],
    /// Twice the signed area after orientation (> 0).
    pub area2: f64,
}

impl ScreenTriangle {
    /// Orient the triangle; `None` when its screen area is 0 (or not finite).
    pub fn new(p: [DVec2; 3], q: [f64; 3]) -> Option<ScreenTriangle> {
        let (mut p, mut q) = (p, q);
        let mut area2 = edge_fn(p[0], p[1], p[2]);
        if !area2.is_finite() || area2 == 0.0 {
            return None;
        }
        if area2 < 0.0 {
            p.swap(1, 2);
            q.swap(1, 2);
            area2 = -area2;
        }
        Some(ScreenTriangle { p, q, area2 })
    }

    /// Visit the covered pixel centres inside `width`×`height` with 1/w at each.
    pub fn for_each_covered(&self, width: u32, height: u32, mut visit: impl FnMut(u32, u32, f64)) {
        let [a, b, c] = self.p;
        let min = a.min(b).min(c);
        let max = a.max(b).max(c);
        // Pixel centres px + ½ within [min.x, max.x].
        let x0 = ((min.x - 0.5).ceil().max(0.0)) as i64;
        let x1 = ((max.x - 0.5).floor()).min(width as f64 - 1.0) as i64;
        let y0 = ((min.y - 0.5).ceil().max(0.0)) as i64;
        let y1 = ((max.y - 0.5).floor()).min(height as f64 - 1.0) as i64;
        if x0 > x1 || y0 > y1 {
            return;
        }
        let edges = [Edge::new(b, c), Edge::new(c, a), Edge::new(a, b)];
        let inv_area = 1.0 / self.area2;
        for py in y0..=y1 {
            for px in x0..=x1 {
                let centre = DVec2::new(px as f64 + 0.5, py as f64 + 0.5);
                let e = edges.map(|edge| edge.eval(centre));
                if !(0..3).all(|i| edges[i].includes(e[i])) {
                    continue;
                }
                let q = (e[0] * self.q[0] + e[1] * self.q[1] + e[2] * self.q[2]) * inv_area;
                visit(px as u32, py as u32, q);
            }
        }
    }
}

/// One oriented edge from → to of a triangle whose inside is where the edge function is > 0.
#[derive(Clone, Copy, Debug)]
struct Edge {
    /// Endpoints in canonical (lexicographic) order and the sign that restores the orientation.
    lo: DVec2,
    hi: DVec2,
    sign: f64,
    /// A centre exactly on the edge is inside: a top edge (horizontal, inside below) or a left
    /// edge (inside to the right) in y-down screen space.
    top_left: bool,
}

impl Edge {
    fn new(from: DVec2, to: DVec2) -> Edge {
        let d = to - from;
        let top_left = d.y < 0.0 || (d.y == 0.0 && d.x > 0.0);
        let forward = (from.x, from.y) < (to.x, to.y);
        let (lo, hi, sign) = if forward {
            (from, to, 1.0)
        } else {
            (to, from, -1.0)
        };
        Edge {
            lo,
            hi,
            sign,
            top_left,
        }
    }

    #[inline]
    fn eval(&self, p: DVec2) -> f64 {
        self.sign * edge_fn(self.lo, self.hi, p)
    }

    #[inline]
    fn includes(&self, e: f64) -> bool {
        e > 0.0 || (e == 0.0 && self.top_left)
    }
}

/// Twice the signed area of (a, b, p): positive when p is to the left of a → b in y-up terms.
#[inline]
fn edge_fn(a: DVec2, b: DVec2, p: DVec2) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Position of quad (qx, qy) (quad coordinates = pixel / 2) in `order` on a screen `quads_x`
/// quads wide. Sorting a primitive's quads by this key gives the emission order.
pub fn order_key(order: FragmentOrder, qx: u32, qy: u32, quads_x: u32) -> u64 {
    match order {
        FragmentOrder::Scanline => qy as u64 * quads_x as u64 + qx as u64,
        FragmentOrder::Tiled => {
            let t = TILE_QUADS;
            let tiles_x = quads_x.div_ceil(t) as u64;
            let tile = (qy / t) as u64 * tiles_x + (qx / t) as u64;
            let inner = (qy % t) as u64 * t as u64 + (qx % t) as u64;
            tile * (t as u64 * t as u64) + inner
        }
        FragmentOrder::Morton => spread_bits(qx) | (spread_bits(qy) << 1),
    }
}

/// Put bit i of `v` at bit 2i.
fn spread_bits(v: u32) -> u64 {
    let mut x = v as u64;
    x = (x | (x << 16)) & 0x0000_ffff_0000_ffff;
    x = (x | (x << 8)) & 0x00ff_00ff_00ff_00ff;
    x = (x | (x << 4)) & 0x0f0f_0f0f_0f0f_0f0f;
    x = (x | (x << 2)) & 0x3333_3333_3333_3333;
    x = (x | (x << 1)) & 0x5555_5555_5555_5555;
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, w: f64) -> ClipVertex {
        ClipVertex {
            clip: DVec4::new(x, y, 0.0, w),
            uv: DVec2::new(x, y),
            geom: [glam::DVec3::new(x, y, w); 4],
        }
    }

    #[test]
    fn inside_triangle_is_unchanged() {
        let tri = [v(0.0, 0.0, 1.0), v(1.0, 0.0, 1.0), v(0.0, 1.0, 1.0)];
        assert_eq!(clip_triangle(tri, 0.1), tri.to_vec());
    }

    #[test]
    fn guard_band_cut_lies_on_the_plane() {
        let tri = [v(0.0, 0.0, 1.0), v(10.0, 0.0, 1.0), v(0.0, 1.0, 1.0)];
        let poly = clip_triangle(tri, 0.1);
        assert_eq!(poly.len(), 4);
        assert!(poly.iter().all(|p| p.clip.x <= 2.0 * p.clip.w));
        assert!(poly.iter().any(|p| p.clip.x == 2.0 && p.uv.x == 2.0));
    }

    #[test]
    fn behind_the_camera_is_removed() {
        let tri = [v(0.0, 0.0, -1.0), v(1.0, 0.0, -1.0), v(0.0, 1.0, -2.0)];
        assert!(clip_triangle(tri, 0.1).is_empty());
    }

    #[test]
    fn shared_edge_pixels_belong_to_one_triangle() {
        // A 4×4 square split along its diagonal, with centres exactly on the diagonal.
        let p = [
            DVec2::new(0.0, 0.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 4.0),
            DVec2::new(0.0, 4.0),
        ];
        let t1 = ScreenTriangle::new([p[0], p[1], p[2]], [1.0; 3]).unwrap();
        let t2 = ScreenTriangle::new([p[0], p[2], p[3]], [1.0; 3]).unwrap();
        let mut count = [0u32; 16];
        for t in [t1, t2] {
            t.for_each_covered(4, 4, |x, y, _| count[(y * 4 + x) as usize] += 1);
        }
        assert!(count.iter().all(|&c| c == 1), "{count:?}");
    }

    #[test]
    fn morton_and_tiled_keys() {
        let seq = |order| {
            let mut q: Vec<(u32, u32)> = (0..4).flat_map(|y| (0..4).map(move |x| (x, y))).collect();
            q.sort_by_key(|&(x, y)| order_key(order, x, y, 4));
            q
        };
        let morton = seq(FragmentOrder::Morton);
        assert_eq!(
            &morton[..8],
            &[
                (0, 0),
                (1, 0),
                (0, 1),
                (1, 1),
                (2, 0),
                (3, 0),
                (2, 1),
                (3, 1)
            ]
        );
        assert_eq!(order_key(FragmentOrder::Tiled, 8, 0, 20), 64);
        assert_eq!(order_key(FragmentOrder::Tiled, 0, 1, 20), 8);
        assert_eq!(order_key(FragmentOrder::Tiled, 0, 8, 20), 3 * 64);
    }
}
