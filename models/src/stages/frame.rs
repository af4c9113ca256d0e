//! The orthonormal main-direction frame for bump mapping (math.md, "Local frames", system 3):
//! e1 = (m × n̂)/|m × n̂| (east-west), e2 = n̂ × e1 (south-north), so (e1, e2, n̂) is right-handed
//! and orthonormal. At the poles (|m̂ × n̂|² below a threshold) no continuous frame exists: the
//! frame falls back to the branchless orthonormal basis of Duff et al. 2017 ("Building an
//! Orthonormal Basis, Revisited") and the fallback is counted. Float reference only (no fixed
//! kernel yet).

use serde::{Deserialize, Serialize};

/// A tangent frame: e1, e2 tangent, n the unit normal; e1 × e2 = n.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub e1: [f64; 3],
    pub e2: [f64; 3],
    pub n: [f64; 3],
    pub fallback: bool,
}

/// How many fragments built a frame and how many fell back at a pole.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FrameStats {
    pub fragments: u64,
    pub fallbacks: u64,
}

/// The pole threshold on |m̂ × n̂|² (a sine² of the angle between m and n).
pub const DEFAULT_POLE_THRESHOLD: f64 = 1e-8;

#[inline]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// a/|a|, or None for a zero or non-finite vector.
#[inline]
fn normalize(a: [f64; 3]) -> Option<[f64; 3]> {
    let l2 = dot(a, a);
    if !(l2 > 0.0) || !l2.is_finite() {
        return None;
    }
    let inv = 1.0 / l2.sqrt();
    Some(a.map(|x| x * inv))
}

/// Duff et al. 2017: an orthonormal (b1, b2) with b1 × b2 = n for unit n, branchless apart from
/// the sign.
pub fn duff_basis(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let sign = 1.0f64.copysign(n[2]);
    let a = -1.0 / (sign + n[2]);
    let b = n[0] * n[1] * a;
    (
        [1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]],
        [b, sign + n[1] * n[1] * a, -n[1]],
    )
}

/// The main-direction frame of normal `n` (any length) for main direction `m` (any length).
/// A zero or non-finite n uses n̂ = (0, 0, 1); a zero m or |m̂ × n̂|² < `threshold` falls back to
/// [`duff_basis`]. Always finite and orthonormal; fallbacks are counted in `stats`.
pub fn main_frame_f64(n: [f64; 3], m: [f64; 3], threshold: f64, stats: &mut FrameStats) -> Frame {
    stats.fragments += 1;
    let nn = normalize(n);
    let n_hat = nn.unwrap_or([0.0, 0.0, 1.0]);
    let c = normalize(m).map(|mh| cross(mh, n_hat));
    match c {
        Some(c) if nn.is_some() && dot(c, c) >= threshold => {
            // |c|² ≥ threshold > 0 guarantees a finite normalisation.
            let e1 = normalize(c).unwrap_or([1.0, 0.0, 0.0]);
            let e2 = cross(n_hat, e1);
            Frame {
                e1,
                e2,
                n: n_hat,
                fallback: false,
            }
        }
        _ => {
            stats.fallbacks += 1;
            let (e1, e2) = duff_basis(n_hat);
            Frame {
                e1,
                e2,
                n: n_hat,
                fallback: true,
            }
        }
    }
}

/// The perturbed normal n' = n̂ + f_u·e1 + f_v·e2 (unnormalised).
pub fn perturb(frame: &Frame, f: [f64; 2]) -> [f64; 3] {
    [0, 1, 2].map(|i| frame.n[i] + f[0] * frame.e1[i] + f[1] * frame.e2[i])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

    fn runner(seed: u8, cases: u32) -> TestRunner {
        eprintln!("proptest seed: [{seed}; 32]");
        TestRunner::new_with_rng(
            Config {
                cases,
                ..Config::default()
            },
            TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
        )
    }

    fn check_orthonormal(f: &Frame) {
        for v in [f.e1, f.e2, f.n] {
            assert!(v.iter().all(|x| x.is_finite()), "{f:?}");
            assert!((dot(v, v) - 1.0).abs() < 1e-12, "{f:?}");
        }
        assert!(dot(f.e1, f.e2).abs() < 1e-12 && dot(f.e1, f.n).abs() < 1e-12);
        assert!(dot(f.e2, f.n).abs() < 1e-12);
        let c = cross(f.e1, f.e2);
        assert!((0..3).all(|i| (c[i] - f.n[i]).abs() < 1e-12), "{f:?}");
    }

    #[test]
    fn case_18_poles_and_equator() {
        let m = [0.3, -0.5, 0.8];
        let mut st = FrameStats::default();
        let th = DEFAULT_POLE_THRESHOLD;
        let eps = [1e-6 / 3f64.sqrt(); 3];
        let near = [m[0] + eps[0], m[1] + eps[1], m[2] + eps[2]];
        let perp = cross(m, [1.0, 0.0, 0.0]);
        let cases = [
            (m, true),
            (m.map(|x| -x), true),
            (near, true),
            (perp, false),
            ([0.0; 3], true),
        ];
        for (n, fb) in cases {
            let f = main_frame_f64(n, m, th, &mut st);
            check_orthonormal(&f);
            assert_eq!(f.fallback, fb, "n = {n:?}");
        }
        assert_eq!(
            st,
            FrameStats {
                fragments: 5,
                fallbacks: 4
            }
        );
        // n ⟂ m: e2 lies in the plane of n and m, pointing towards m.
        let f = main_frame_f64(perp, m, th, &mut st);
        let mh = normalize(m).unwrap();
        assert!((dot(f.e2, mh) - 1.0).abs() < 1e-12);
        // Zero main direction: fallback, still orthonormal.
        let f = main_frame_f64([0.0, 0.0, -1.0], [0.0; 3], th, &mut st);
        check_orthonormal(&f);
        assert!(f.fallback);
        // Duff at both poles of its own axis.
        for n in [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]] {
            let (e1, e2) = duff_basis(n);
            check_orthonormal(&Frame {
                e1,
                e2,
                n,
                fallback: true,
            });
        }
    }

    #[test]
    fn case_18_continuous_away_from_poles() {
        let m = [0.0, 0.0, 1.0];
        runner(51, 500)
            .run(
                &(-1.0f64..1.0, -1.0f64..1.0, -0.95f64..0.95, -1e-7f64..1e-7),
                |(x, y, z, dz)| {
                    let n = [x, y, z];
                    let nl = dot(n, n).sqrt();
                    prop_assume!(nl > 0.1);
                    let nh = n.map(|v| v / nl);
                    // Away from the poles: sin² ≥ 0.05.
                    prop_assume!(nh[2].abs() < 0.95);
                    let mut st = FrameStats::default();
                    let a = main_frame_f64(nh, m, DEFAULT_POLE_THRESHOLD, &mut st);
                    let b = main_frame_f64(
                        [nh[0], nh[1], nh[2] + dz],
                        m,
                        DEFAULT_POLE_THRESHOLD,
                        &mut st,
                    );
                    prop_assert_eq!(st.fallbacks, 0);
                    check_orthonormal(&a);
                    // A perturbation of 1e−7 moves the frame by at most ~1e−7 / sin(angle).
                    for (u, v) in [(a.e1, b.e1), (a.e2, b.e2)] {
                        let d = (0..3).map(|i| (u[i] - v[i]).abs()).fold(0.0, f64::max);
                        prop_assert!(d < 2e-6, "{:?} {:?}", u, v);
                    }
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn perturbed_normal() {
        let mut st = FrameStats::default();
        let f = main_frame_f64(
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            DEFAULT_POLE_THRESHOLD,
            &mut st,
        );
        // m × n = z × x = y: east-west along +y, e2 = n × e1 = x × y = z.
        assert_eq!(f.e1, [0.0, 1.0, 0.0]);
        assert_eq!(f.e2, [0.0, 0.0, 1.0]);
        assert_eq!(perturb(&f, [0.5, -0.25]), [1.0, 0.5, -0.25]);
    }
}
