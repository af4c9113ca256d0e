//! Cube-map environments: face selection, face coordinates and the seamless texel addressing
//! (Vulkan's "Cube Map Face Selection" and "Cube Map Edge Handling").
//!
//! A direction r selects the face of its major axis: x when |r_x| ≥ |r_y| and |r_x| ≥ |r_z|,
//! else y when |r_y| ≥ |r_z|, else z (ties go to the earlier axis, in the order x, y, z), and
//! the sign of that component picks + or −. The face's (sc, tc, ma) come from Vulkan's table
//! ([`FACES`]) and its coordinates are s = ½(sc/|ma| + 1), t = ½(tc/|ma| + 1).
//!
//! A face of n×n texels is addressed on its extended grid −1..=n: a bilinear sample that
//! leaves the face reads the neighbour face's texel on the other side of the edge (Vulkan's
//! edge rule: the texel beyond the edge is the adjacent face's edge texel at the same place
//! along the edge). A corner texel (outside in both i and j) has no unique neighbour; it is the
//! average of the three texels that meet at the corner (this face's corner texel and the two
//! neighbours' ones), which the fixed fetch folds into its one rounding (every other texel
//! weighs 3, a corner's three texels 1 each, and the sum is divided by 3·Σw). Vulkan leaves the
//! corner's value to the implementation and suggests this average (`docs/decisions.md`).
//!
//! The six faces of each pyramid level are stored in one image, face after face (face f's rows
//! at f·n..(f+1)·n), so each face is its own contiguous run of memory.

use serde::{Deserialize, Serialize};

use super::fetch::Addressing;
use super::sampler::Work;

/// How an environment is laid out (scene `[environment] layout`, trace header).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EnvLayout {
    /// A latitude-longitude map (the default).
    #[default]
    LatLong,
    /// Six square faces (+x, −x, +y, −y, +z, −z).
    Cube,
}

impl EnvLayout {
    pub fn is_lat_long(&self) -> bool {
        *self == EnvLayout::LatLong
    }
}

/// One face of Vulkan's selection table: the major axis and its sign, and the axes and signs
/// of sc and tc (sc = s_sign·r[s_axis], tc = t_sign·r[t_axis], |ma| = major_sign·r[major]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Face {
    pub major: usize,
    pub major_sign: i64,
    pub s_axis: usize,
    pub s_sign: i64,
    pub t_axis: usize,
    pub t_sign: i64,
}

const fn face(major: usize, major_sign: i64, s: (usize, i64), t: (usize, i64)) -> Face {
    Face {
        major,
        major_sign,
        s_axis: s.0,
        s_sign: s.1,
        t_axis: t.0,
        t_sign: t.1,
    }
}

/// Vulkan's table, faces in layer order +x, −x, +y, −y, +z, −z.
pub const FACES: [Face; 6] = [
    face(0, 1, (2, -1), (1, -1)),  // +x: sc = −r_z, tc = −r_y
    face(0, -1, (2, 1), (1, -1)),  // −x: sc = +r_z, tc = −r_y
    face(1, 1, (0, 1), (2, 1)),    // +y: sc = +r_x, tc = +r_z
    face(1, -1, (0, 1), (2, -1)),  // −y: sc = +r_x, tc = −r_z
    face(2, 1, (0, 1), (1, -1)),   // +z: sc = +r_x, tc = −r_y
    face(2, -1, (0, -1), (1, -1)), // −z: sc = −r_x, tc = −r_y
];

/// The faces' names in layer order.
pub const FACE_NAMES: [&str; 6] = ["+x", "-x", "+y", "-y", "+z", "-z"];

/// The face a direction selects: its major axis (ties in the order x, y, z), + for a
/// component ≥ 0. The same comparisons in both number systems.
#[inline]
pub fn select_face<T: Copy + PartialOrd + Default + std::ops::Neg<Output = T>>(r: [T; 3]) -> usize {
    let abs = r.map(|c| if c < T::default() { -c } else { c });
    let axis = if abs[0] >= abs[1] && abs[0] >= abs[2] {
        0
    } else if abs[1] >= abs[2] {
        1
    } else {
        2
    };
    2 * axis + (r[axis] < T::default()) as usize
}

/// (sc, tc, ma) of a direction on `face` (ma signed: positive on the face's own side).
#[inline]
pub fn face_coords_i(face: usize, r: [i64; 3]) -> (i128, i128, i128) {
    let f = &FACES[face];
    (
        (f.s_sign * r[f.s_axis]) as i128,
        (f.t_sign * r[f.t_axis]) as i128,
        (f.major_sign * r[f.major]) as i128,
    )
}

/// The float twin of [`face_coords_i`].
#[inline]
pub fn face_coords_f64(face: usize, r: [f64; 3]) -> (f64, f64, f64) {
    let f = &FACES[face];
    (
        f.s_sign as f64 * r[f.s_axis],
        f.t_sign as f64 * r[f.t_axis],
        f.major_sign as f64 * r[f.major],
    )
}

/// (face, s, t) of a direction in f64 (the truth and the resampling).
pub fn dir_to_face_st_f64(r: [f64; 3]) -> (usize, f64, f64) {
    let f = select_face(r);
    let (sc, tc, ma) = face_coords_f64(f, r);
    let ma = ma.max(f64::MIN_POSITIVE);
    (f, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0))
}

/// The direction (not normalised) through the point (s, t) of `face`.
pub fn face_st_to_dir(face: usize, s: f64, t: f64) -> [f64; 3] {
    let f = &FACES[face];
    let mut d = [0.0; 3];
    d[f.major] = f.major_sign as f64;
    d[f.s_axis] = f.s_sign as f64 * (2.0 * s - 1.0);
    d[f.t_axis] = f.t_sign as f64 * (2.0 * t - 1.0);
    d
}

/// A texel of a face of n×n: (face, x, y).
pub type CubeTexel = (usize, u32, u32);

/// The texels an extended-grid index (i, j) ∈ −1..=n² of `face` reads: one texel (on this face
/// or, one beyond an edge, the neighbour's edge texel), or at a corner the three texels that
/// meet there (each weighing a third).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CubeTexels {
    One(CubeTexel),
    Corner([CubeTexel; 3]),
}

/// A texel at most one beyond one edge of `face` on its own face: the direction through the
/// texel's centre in half-texel units (the face plane at ±n, centres at odd offsets) is folded
/// over the edge (the component beyond the plane moves onto it, the major component one
/// texel in from the edge), and the folded direction's face and coordinates are the texel.
/// Integer operations only.
fn fold(face: usize, i: i64, j: i64, n: i64) -> CubeTexel {
    let f = &FACES[face];
    let (mut sc, mut tc, mut ma) = (2 * i + 1 - n, 2 * j + 1 - n, n);
    if sc.abs() > n || tc.abs() > n {
        if sc.abs() > n {
            sc = sc.signum() * n;
        } else {
            tc = tc.signum() * n;
        }
        ma = n - 1;
    }
    let mut d = [0i64; 3];
    d[f.major] = f.major_sign * ma;
    d[f.s_axis] = f.s_sign * sc;
    d[f.t_axis] = f.t_sign * tc;
    let g = select_face(d);
    let (s2, t2, _) = face_coords_i(g, d);
    let at = |c: i128| ((c as i64 + n - 1) / 2).clamp(0, n - 1) as u32;
    (g, at(s2), at(t2))
}

/// The texels of extended-grid index (i, j) of `face` on a level of n×n faces (see
/// [`CubeTexels`]).
#[inline]
pub fn cube_texels(face: usize, i: i64, j: i64, n: u32) -> CubeTexels {
    let n = n as i64;
    let inside = |c: i64| (0..n).contains(&c);
    match (inside(i), inside(j)) {
        (true, true) => CubeTexels::One((face, i as u32, j as u32)),
        (false, true) | (true, false) => CubeTexels::One(fold(face, i, j, n)),
        (false, false) => {
            let (ic, jc) = (i.clamp(0, n - 1), j.clamp(0, n - 1));
            CubeTexels::Corner([
                (face, ic as u32, jc as u32),
                fold(face, i, jc, n),
                fold(face, ic, j, n),
            ])
        }
    }
}

/// The index of texel (face, x, y) in a stored level of n×n faces.
#[inline]
pub fn stacked_index(n: u32, (face, x, y): CubeTexel) -> usize {
    ((face as u32 * n + y) * n + x) as usize
}

/// The addressing of one face: indices clamped to the extended grid −1..=n and offset by one
/// (so they stay unsigned); the map resolves them with [`cube_texels`]. A probe further off
/// the face than one texel reads the face's border ring (**ours**: Vulkan defines the seamless
/// rule for the bilinear footprint only). Reads are reported as one bilinear sample when the
/// 2×2 lies on the face, else one per texel read (their memory rows are the stacked image's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CubeAddr {
    pub face: usize,
}

impl Addressing for CubeAddr {
    #[inline]
    fn x(&self, i: i64, w: u32) -> u32 {
        (i.clamp(-1, w as i64) + 1) as u32
    }
    #[inline]
    fn y(&self, j: i64, h: u32) -> u32 {
        (j.clamp(-1, h as i64) + 1) as u32
    }
    fn report(
        &self,
        work: &mut impl Work,
        level: u32,
        (n, _): (u32, u32),
        x: [u32; 2],
        y: [u32; 2],
    ) {
        let inside = |c: u32| (1..=n).contains(&c);
        if x.iter().chain(&y).all(|&c| inside(c)) {
            let row = self.face as u32 * n;
            work.bilinear(level, x.map(|c| c - 1), y.map(|c| c - 1 + row));
            return;
        }
        let mut one = |(f, tx, ty): CubeTexel| {
            let row = f as u32 * n + ty;
            work.bilinear(level, [tx, tx], [row, row]);
        };
        for &yy in &y {
            for &xx in &x {
                match cube_texels(self.face, xx as i64 - 1, yy as i64 - 1, n) {
                    CubeTexels::One(t) => one(t),
                    CubeTexels::Corner(ts) => ts.into_iter().for_each(&mut one),
                }
            }
        }
    }
}

/// Resample a latitude-longitude map (`width`×`height`) into six faces of n = max(1, width/4)
/// texels (the equator's texel density): each face texel is the lat-long map's bilinear value
/// in the direction through its centre. The faces are stacked (n×6n, face after face).
pub fn cube_from_lat_long(width: u32, height: u32, rgb: &[[f32; 3]]) -> (u32, Vec<[f32; 3]>) {
    let n = (width / 4).max(1);
    let wrap = super::envmap::ENV_WRAP;
    let mut out = Vec::with_capacity((6 * n * n) as usize);
    for face in 0..6 {
        for y in 0..n {
            for x in 0..n {
                let s = (x as f64 + 0.5) / n as f64;
                let t = (y as f64 + 0.5) / n as f64;
                let [u, v] = super::envmap::dir_to_uv_f64(face_st_to_dir(face, s, t));
                let mut acc = [0.0f64; 3];
                for (tx, ty, w) in crate::texture::bilinear_fn(width, height, u, v, wrap.u, wrap.v)
                {
                    let c = rgb[(ty * width + tx) as usize];
                    for ch in 0..3 {
                        acc[ch] += w * c[ch] as f64;
                    }
                }
                out.push(acc.map(|c| c.max(0.0) as f32));
            }
        }
    }
    (n, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_go_to_the_earlier_axis() {
        assert_eq!(select_face([1i64, 1, 1]), 0);
        assert_eq!(select_face([-1i64, 1, -1]), 1);
        assert_eq!(select_face([0i64, -5, 5]), 3);
        assert_eq!(select_face([0i64, 0, -5]), 5);
        assert_eq!(select_face([0i64, 0, 0]), 0);
        assert_eq!(select_face([0.5f64, 0.5, -0.5]), 0);
        assert_eq!(select_face([0.1f64, -0.7, 0.7]), 3);
        assert_eq!(select_face([0.1f64, 0.2, -0.7]), 5);
        // Both number systems agree on exact ties.
        for r in [[3i64, -3, 3], [-2, 2, 1], [1, -4, -4], [0, 7, -7]] {
            assert_eq!(select_face(r), select_face(r.map(|c| c as f64)), "{r:?}");
        }
    }

    #[test]
    fn face_table_inverts() {
        for f in 0..6 {
            for (s, t) in [(0.5, 0.5), (0.1, 0.9), (0.99, 0.01)] {
                let (g, s2, t2) = dir_to_face_st_f64(face_st_to_dir(f, s, t));
                assert_eq!(g, f);
                assert!((s - s2).abs() < 1e-12 && (t - t2).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn texels_beyond_edges_are_the_neighbours_edge_texels() {
        let n = 8u32;
        // Just off +X's right edge (s = 1 looks toward −z): −Z's left column, the same row.
        assert_eq!(cube_texels(0, 8, 3, n), CubeTexels::One((5, 0, 3)));
        // Just off +X's left edge (s = 0 looks toward +z): +Z's right column.
        assert_eq!(cube_texels(0, -1, 3, n), CubeTexels::One((4, 7, 3)));
        // Off +X's top (t = 0 looks toward +y): +Y's right column (s = +x = 1), t = +z.
        assert_eq!(cube_texels(0, 2, -1, n), CubeTexels::One((2, 7, 5)));
        // Off −Z's left edge back onto +X's right column.
        assert_eq!(cube_texels(5, -1, 3, n), CubeTexels::One((0, 7, 3)));
        // Every edge texel folds to a texel whose own fold comes back: the edge is one seam.
        for f in 0..6 {
            for k in 0..n as i64 {
                for (i, j) in [(-1, k), (n as i64, k), (k, -1), (k, n as i64)] {
                    let CubeTexels::One((g, x, y)) = cube_texels(f, i, j, n) else {
                        panic!()
                    };
                    assert_ne!(g, f);
                    // The texel's centre direction and the out-of-face point's are neighbours:
                    // their angle is about one texel.
                    let d = |f: usize, a: f64, b: f64| {
                        let v = face_st_to_dir(f, (a + 0.5) / n as f64, (b + 0.5) / n as f64);
                        let l = v.iter().map(|c| c * c).sum::<f64>().sqrt();
                        v.map(|c| c / l)
                    };
                    let p = d(
                        f,
                        i.clamp(0, n as i64 - 1) as f64,
                        j.clamp(0, n as i64 - 1) as f64,
                    );
                    let q = d(g, x as f64, y as f64);
                    let cos = p.iter().zip(&q).map(|(a, b)| a * b).sum::<f64>();
                    assert!(
                        cos > (2.0 / n as f64).cos(),
                        "{f} ({i},{j}) -> {g} ({x},{y})"
                    );
                }
            }
        }
        // A corner reads three faces.
        let CubeTexels::Corner(ts) = cube_texels(0, -1, -1, n) else {
            panic!()
        };
        let mut faces: Vec<usize> = ts.iter().map(|t| t.0).collect();
        faces.sort();
        assert_eq!(faces, vec![0, 2, 4]);
        // A one-texel face: its neighbours' only texels.
        assert_eq!(cube_texels(0, 1, 0, 1), CubeTexels::One((5, 0, 0)));
    }
}
