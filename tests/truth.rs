//! The ground truth's ray casting (BVH against brute force) and its sampling options.

use std::path::Path;

use texsim::commands::load_scene;
use texsim::scene::{builtin_scene_names, Scene};
use texsim::truth::{render_truth, RayCaster, TruthOptions};

const BENCH_SCENE: &str = "tests/scenes/sphere-plane-3k.toml";

fn splitmix(x: &mut u64) -> f64 {
    *x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// Every hit of the BVH equals the brute-force loop's (triangle, t, uv, barycentrics, extents),
/// on random screen points (also off screen) and on the pixel grid's corners and half points,
/// where rays run along shared edges and the tie rule decides.
fn assert_bvh_matches(scene: &Scene, name: &str, random_rays: usize) {
    let textures = scene.load_textures().unwrap();
    let caster = RayCaster::new(scene, &textures);
    let (w, h) = (scene.width as f64, scene.height as f64);
    let mut seed = 0x5eed_u64;
    let mut hits = 0;
    let mut check = |sx: f64, sy: f64| {
        let a = caster.hit(sx, sy);
        let b = caster.hit_brute_force(sx, sy);
        assert_eq!(a, b, "{name}: ray through ({sx}, {sy})");
        hits += a.is_some() as usize;
    };
    for _ in 0..random_rays {
        let sx = (splitmix(&mut seed) * 1.2 - 0.1) * w;
        let sy = (splitmix(&mut seed) * 1.2 - 0.1) * h;
        check(sx, sy);
    }
    for y in (0..=2 * scene.height).step_by(7) {
        for x in (0..=2 * scene.width).step_by(5) {
            check(x as f64 * 0.5, y as f64 * 0.5);
        }
    }
    assert!(
        hits > random_rays / 10,
        "{name}: only {hits} hits: the test sees too little"
    );
}

#[test]
fn bvh_gives_the_brute_force_hits_on_every_scene() {
    for name in builtin_scene_names() {
        let scene = load_scene(name).unwrap();
        assert_bvh_matches(&scene, name, 3000);
    }
    let scene = load_scene(BENCH_SCENE).unwrap();
    assert_bvh_matches(&scene, BENCH_SCENE, 3000);
}

#[test]
fn bvh_breaks_ties_to_the_earlier_triangle() {
    // Two coincident quads with different materials: every hit ties in t; the earlier wins.
    let text = r#"
name = "ties"
[output]
width = 32
height = 32
[camera]
position = [0.0, 0.0, 2.0]
look_at = [0.0, 0.0, 0.0]
fov_y_deg = 60.0
near = 0.1
[[textures]]
name = "a"
kind = "constant"
size = [4, 4]
color = [255, 0, 0, 255]
[[textures]]
name = "b"
kind = "constant"
size = [4, 4]
color = [0, 0, 255, 255]
[[materials]]
name = "a"
texture = "a"
[[materials]]
name = "b"
texture = "b"
[[objects]]
kind = "plane"
material = "b"
origin = [-1.0, -1.0, 0.0]
edge_u = [2.0, 0.0, 0.0]
edge_v = [0.0, 2.0, 0.0]
[[objects]]
kind = "plane"
material = "a"
origin = [-1.0, -1.0, 0.0]
edge_u = [2.0, 0.0, 0.0]
edge_v = [0.0, 2.0, 0.0]
"#;
    let scene = Scene::from_toml_str(text, Path::new(".")).unwrap();
    assert_eq!(scene.triangles.len(), 4);
    assert_bvh_matches(&scene, "ties", 2000);
    let textures = scene.load_textures().unwrap();
    let caster = RayCaster::new(&scene, &textures);
    let hit = caster.hit(16.3, 16.7).unwrap();
    assert!(
        hit.triangle < 2,
        "the first plane's triangles win: {}",
        hit.triangle
    );
}

#[test]
fn bench_scene_has_about_3000_triangles() {
    let scene = load_scene(BENCH_SCENE).unwrap();
    assert_eq!(scene.triangles.len(), 2 + 48 * (2 * 32 - 2));
}

#[test]
fn truth_is_the_same_on_one_and_two_threads() {
    // A shaded scene (bumps, environment) through the BVH, cropped for speed.
    for name in ["moon-lake", "earth"] {
        let scene = load_scene(name).unwrap().with_resolution(48, 36).unwrap();
        let textures = scene.load_textures().unwrap();
        let opts = TruthOptions::default();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| render_truth(&scene, &textures, &opts).unwrap())
        };
        let one = run(1);
        assert_eq!(one, run(2), "{name}");
        assert_eq!(one, run(3), "{name}");
    }
}

#[test]
fn bad_truth_options_are_clear_errors() {
    let scene = load_scene("checker-plane")
        .unwrap()
        .with_resolution(8, 8)
        .unwrap();
    let textures = scene.load_textures().unwrap();
    let bad = [
        (
            TruthOptions {
                density: 0.0,
                ..TruthOptions::default()
            },
            "density = 0 is invalid",
        ),
        (
            TruthOptions {
                density: f64::NAN,
                ..TruthOptions::default()
            },
            "density = NaN is invalid",
        ),
        (
            TruthOptions {
                tolerance: -1.0,
                ..TruthOptions::default()
            },
            "tolerance = -1 is invalid",
        ),
        (
            TruthOptions {
                max_samples_per_axis: 0,
                ..TruthOptions::default()
            },
            "max samples per axis = 0 is invalid",
        ),
    ];
    for (opts, want) in bad {
        let err = render_truth(&scene, &textures, &opts)
            .unwrap_err()
            .to_string();
        assert!(err.contains(want), "{err}");
    }
}

#[test]
fn refinement_follows_the_error_target() {
    // moon-lake shrunk: the reflected moon's glints are the pixels the footprint grid misses.
    let scene = load_scene("moon-lake")
        .unwrap()
        .with_resolution(32, 24)
        .unwrap();
    let textures = scene.load_textures().unwrap();
    // The default target and cap against the same cap with no refinement. Shrunk this far most
    // pixels already reach the cap in the footprint grid, so refinement has little room left:
    // measured 0.720 → 0.469 levels.
    let adaptive = TruthOptions::default();
    let fixed = TruthOptions {
        tolerance: 0.0,
        ..adaptive
    };
    let change = |opts: &TruthOptions| {
        let a = render_truth(&scene, &textures, opts).unwrap();
        let b = render_truth(&scene, &textures, &opts.doubled()).unwrap();
        let mean = a
            .rgba
            .iter()
            .zip(&b.rgba)
            .map(|(p, q)| (0..4).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
            .sum::<f64>()
            / a.rgba.len() as f64;
        (mean, a.samples_total)
    };
    let (mean_fixed, n_fixed) = change(&fixed);
    let (mean_adaptive, n_adaptive) = change(&adaptive);
    println!("fixed grid: {mean_fixed:.3} levels, {n_fixed} samples; adaptive: {mean_adaptive:.3}, {n_adaptive}");
    assert!(n_adaptive > n_fixed, "refinement cast no extra samples");
    assert!(
        mean_adaptive < 0.75 * mean_fixed,
        "refinement should cut the change by a quarter at least: {mean_adaptive} vs {mean_fixed}"
    );
    // Tolerance 0 is the footprint grid alone: every pixel keeps its round-0 grid, so the
    // adaptive image agrees with it wherever round 0 met the target.
    let a = render_truth(&scene, &textures, &fixed).unwrap();
    let b = render_truth(&scene, &textures, &adaptive).unwrap();
    let same = a.rgba.iter().zip(&b.rgba).filter(|(p, q)| p == q).count();
    assert!(
        same > 0 && same < a.rgba.len(),
        "{same} of {} pixels unchanged",
        a.rgba.len()
    );
}
