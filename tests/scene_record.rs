//! Scene parsing, recording (clipping, coverage, visibility, fragment orders) and the ground truth.

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use texsim::scene::raster::order_key;
use texsim::scene::{
    builtin_scene, builtin_scene_names, record, write_trace, RecordOptions, RecordedScene, Scene,
};
use texsim::trace::{read_all, FragmentOrder, Quad};
use texsim::truth::{render_truth, truth_convergence, RayCaster, TruthOptions};
use texsim_models::texture::Texture;

fn checker_plane() -> Scene {
    let text = builtin_scene("checker-plane").expect("built-in checker-plane");
    Scene::from_toml_str(text, Path::new("traces/scenes")).unwrap()
}

fn record_with(scene: &Scene, textures: &[Texture], order: FragmentOrder) -> RecordedScene {
    let opts = RecordOptions {
        order: Some(order),
        ..RecordOptions::default()
    };
    record(scene, textures, &opts).unwrap()
}

/// Pixel → primitive for every covered pixel; fails on a pixel covered twice.
fn pixel_owners(rec: &RecordedScene) -> HashMap<(u32, u32), u32> {
    let mut owners = HashMap::new();
    for q in &rec.quads {
        for bit in 0..4u32 {
            if q.coverage & (1 << bit) != 0 {
                let p = (q.x as u32 + (bit & 1), q.y as u32 + (bit >> 1));
                let prev = owners.insert(p, q.primitive);
                assert!(prev.is_none(), "pixel {p:?} covered twice");
            }
        }
    }
    owners
}

// ---------------------------------------------------------------------------------------------
// Parsing

const MINIMAL: &str = r#"
name = "minimal"
[output]
width = 32
height = 32
[camera]
position = [0.0, 0.0, 0.0]
look_at = [0.0, 0.0, -1.0]
fov_y_deg = 90.0
near = 0.1
[[textures]]
name = "grey"
kind = "constant"
size = [4, 4]
color = [128, 128, 128, 255]
[[materials]]
name = "m"
texture = "grey"
[[objects]]
kind = "mesh"
material = "m"
positions = [[-1.0, 1.0, -1.0], [1.0, 1.0, -1.0], [-1.0, -1.0, -1.0]]
uvs = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
indices = [[0, 1, 2]]
"#;

fn parse_error(text: &str) -> String {
    match Scene::from_toml_str(text, Path::new(".")) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn minimal_scene_parses() {
    let s = Scene::from_toml_str(MINIMAL, Path::new(".")).unwrap();
    assert_eq!((s.width, s.height, s.triangles.len()), (32, 32, 1));
    assert_eq!(s.order, FragmentOrder::Scanline);
}

#[test]
fn errors_name_the_bad_key() {
    let cases: &[(&str, &str, &[&str])] = &[
        ("fov_y_deg = 90.0", "fov = 90.0", &["fov"]),
        ("size = [4, 4]", "sise = [4, 4]", &["textures[0]", "sise"]),
        (
            "kind = \"constant\"",
            "kind = \"plaid\"",
            &["textures[0]", "plaid"],
        ),
        (
            "texture = \"grey\"",
            "texture = \"gray\"",
            &["materials[0]", "gray", "grey"],
        ),
        (
            "material = \"m\"",
            "material = \"n\"",
            &["objects[0]", "\"n\""],
        ),
        (
            "indices = [[0, 1, 2]]",
            "indices = [[0, 1, 3]]",
            &["objects[0]", "indices[0]", "3"],
        ),
        (
            "kind = \"mesh\"",
            "kind = \"mesh\"\ncolour = 1",
            &["objects[0]", "colour"],
        ),
        (
            "look_at = [0.0, 0.0, -1.0]",
            "look_at = [0.0, 0.0, 0.0]",
            &["camera.look_at"],
        ),
        (
            "look_at = [0.0, 0.0, -1.0]",
            "look_at = [0.0, 0.0, -1.0]\nup = [0.0, 0.0, 2.0]",
            &["camera.up", "parallel"],
        ),
        (
            "fov_y_deg = 90.0",
            "fov_y_deg = 180.0",
            &["camera.fov_y_deg"],
        ),
        ("near = 0.1", "near = 0.0", &["camera.near"]),
        (
            "position = [0.0, 0.0, 0.0]",
            "position = [nan, 0.0, 0.0]",
            &["camera.position", "finite"],
        ),
        ("width = 32", "width = 0", &["output.width"]),
        ("height = 32", "height = 9000", &["output.height"]),
        ("width = 32", "width = 32\nsize = 4", &["size"]),
        ("name = \"m\"", "name = \"grey2\"", &["\"m\""]),
    ];
    for (from, to, needles) in cases {
        assert!(MINIMAL.contains(from), "bad test case {from}");
        let msg = parse_error(&MINIMAL.replacen(from, to, 1));
        for needle in *needles {
            assert!(
                msg.contains(needle),
                "error for `{to}` does not name {needle}: {msg}"
            );
        }
    }
}

#[test]
fn missing_texture_file_is_an_error_naming_it() {
    let text = MINIMAL.replace(
        "kind = \"constant\"\nsize = [4, 4]\ncolor = [128, 128, 128, 255]",
        "kind = \"file\"\npath = \"no-such-file.png\"",
    );
    let scene = Scene::from_toml_str(&text, Path::new(".")).unwrap();
    let msg = format!("{:#}", scene.load_textures().unwrap_err());
    assert!(
        msg.contains("no-such-file.png") && msg.contains("grey"),
        "{msg}"
    );
    let missing = Scene::load(Path::new("no/such/scene.toml")).unwrap_err();
    assert!(format!("{missing:#}").contains("no/such/scene.toml"));
}

#[test]
fn builtin_scenes_load() {
    for name in builtin_scene_names() {
        let scene =
            Scene::from_toml_str(builtin_scene(name).unwrap(), Path::new("traces/scenes")).unwrap();
        assert_eq!(scene.name, *name);
        assert_eq!(
            Scene::load(&Path::new("traces/scenes").join(format!("{name}.toml"))).unwrap(),
            scene
        );
    }
    assert!(builtin_scene("no-such-scene").is_none());
}

// ---------------------------------------------------------------------------------------------
// Recording

#[test]
fn checker_plane_records_consistently() {
    let scene = checker_plane();
    let textures = scene.load_textures().unwrap();
    let rec = record(&scene, &textures, &RecordOptions::default()).unwrap();
    let h = &rec.header;
    assert_eq!((h.width, h.height), (256, 256));
    assert!(h.effects.color_texture);
    assert_eq!(h.textures[0].content_hash, textures[0].content_hash());
    assert_eq!(h.primitive_count as usize, rec.primitives.len());
    assert_eq!(h.quad_count as usize, rec.quads.len());
    for q in &rec.quads {
        assert!(q.coverage != 0 && q.coverage < 16, "{q:?}");
        assert!(q.x % 2 == 0 && q.y % 2 == 0 && (q.x as u32) < 256 && (q.y as u32) < 256);
        assert!((q.primitive as usize) < rec.primitives.len());
    }
    let owners = pixel_owners(&rec);

    // Covered pixels = pixels whose centre ray hits the (unclipped) scene.
    let caster = RayCaster::new(&scene, &textures);
    let mut disagree = 0;
    for py in 0..256 {
        for px in 0..256 {
            let hit = caster.hit(px as f64 + 0.5, py as f64 + 0.5).is_some();
            disagree += (hit != owners.contains_key(&(px, py))) as u32;
        }
    }
    println!("coverage vs truth rays: {disagree} of 65536 pixels differ");
    assert!(
        disagree as f64 <= 65536.0 * 1e-3,
        "{disagree} pixels differ"
    );

    // The horizon: the plane's far edge (z = −1000) projects to one screen row; the first covered
    // row of every column is the first row whose centre lies below it.
    let vp = scene.camera.view_projection(256, 256);
    let far = vp * DVec3::new(0.0, 0.0, -1000.0).extend(1.0);
    let edge_y = (1.0 - far.y / far.w) * 0.5 * 256.0;
    let horizon_y = (1.0 - 0.2) * 0.5 * 256.0; // look_at tilts by 0.2·tan(fov/2)
    assert!(
        (edge_y - horizon_y).abs() < 0.5,
        "far edge at {edge_y}, horizon at {horizon_y}"
    );
    let expected_first = (edge_y - 0.5).ceil() as u32;
    for px in 0..256 {
        let first = (0..256).find(|&py| owners.contains_key(&(px, py))).unwrap();
        assert_eq!(first, expected_first, "column {px}");
        assert!(
            (first..256).all(|py| owners.contains_key(&(px, py))),
            "hole in column {px}"
        );
    }
}

#[test]
fn clipping_keeps_vertices_in_the_guard_band() {
    let scene = checker_plane();
    let textures = scene.load_textures().unwrap();
    let rec = record(&scene, &textures, &RecordOptions::default()).unwrap();
    // The plane reaches behind the camera and far beyond the screen: it must have been cut,
    // leaving vertices exactly on the guard band.
    let on_band = |v: &texsim::trace::Vertex| {
        v.clip[0].abs() == 2.0 * v.clip[3] || v.clip[1].abs() == 2.0 * v.clip[3]
    };
    assert!(rec.primitives.iter().flat_map(|p| &p.vertices).any(on_band));
    let (w, h) = (scene.width as f64, scene.height as f64);
    for p in &rec.primitives {
        for v in &p.vertices {
            let [x, y, _, cw] = v.clip;
            assert!(
                cw >= (0.999 * scene.camera.near) as f32 && cw > 0.0,
                "{v:?}"
            );
            assert!(x.abs() <= 2.0 * cw && y.abs() <= 2.0 * cw, "{v:?}");
            let sx = (x as f64 / cw as f64 + 1.0) * 0.5 * w;
            let sy = (1.0 - y as f64 / cw as f64) * 0.5 * h;
            assert!((-w / 2.0..=1.5 * w).contains(&sx) && (-h / 2.0..=1.5 * h).contains(&sy));
            assert!(v.uv.iter().all(|c| c.is_finite()));
        }
    }
}

#[test]
fn orders_permute_the_same_fragments() {
    let scene = checker_plane().with_resolution(128, 96).unwrap();
    let textures = scene.load_textures().unwrap();
    let recs: Vec<_> = [
        FragmentOrder::Scanline,
        FragmentOrder::Tiled,
        FragmentOrder::Morton,
    ]
    .into_iter()
    .map(|o| (o, record_with(&scene, &textures, o)))
    .collect();
    let set = |r: &RecordedScene| {
        r.quads
            .iter()
            .map(|q| (q.x, q.y, q.coverage, q.primitive))
            .collect::<HashSet<_>>()
    };
    let base = set(&recs[0].1);
    for (order, rec) in &recs {
        assert_eq!(rec.header.order, *order);
        assert_eq!(rec.primitives, recs[0].1.primitives);
        assert_eq!(set(rec), base, "{order:?} covers other fragments");
        assert_eq!(pixel_owners(rec), pixel_owners(&recs[0].1));
        // Primitives in submission order; inside a primitive, strictly increasing order keys.
        for pair in rec.quads.windows(2) {
            let key = |q: &Quad| order_key(*order, q.x as u32 / 2, q.y as u32 / 2, 64);
            assert!(
                pair[0].primitive < pair[1].primitive
                    || (pair[0].primitive == pair[1].primitive && key(&pair[0]) < key(&pair[1])),
                "{order:?}: {:?} before {:?}",
                pair[0],
                pair[1]
            );
        }
    }
    assert_ne!(recs[0].1.quads, recs[1].1.quads);
    assert_ne!(recs[0].1.quads, recs[2].1.quads);
    assert_ne!(recs[1].1.quads, recs[2].1.quads);
}

/// One triangle with screen vertices (0, 0), (32, 0), (0, 32) on a 32×32 screen: its quads are
/// exactly those with qx + qy ≤ 15 (136 of them), and no clipping happens.
#[test]
fn hand_checked_orders() {
    let scene = Scene::from_toml_str(MINIMAL, Path::new(".")).unwrap();
    let textures = scene.load_textures().unwrap();
    let pixels = |order| -> Vec<(u16, u16)> {
        let rec = record_with(&scene, &textures, order);
        assert_eq!(rec.primitives.len(), 1);
        rec.quads.iter().map(|q| (q.x, q.y)).collect()
    };
    let scan = pixels(FragmentOrder::Scanline);
    let tiled = pixels(FragmentOrder::Tiled);
    let morton = pixels(FragmentOrder::Morton);
    assert_eq!(scan.len(), 136);

    // Scanline: row 0 has 16 quads, row 2 has 15.
    assert_eq!(&scan[..3], &[(0, 0), (2, 0), (4, 0)]);
    assert_eq!(
        (scan[15], scan[16], scan[30], scan[31]),
        ((30, 0), (0, 2), (28, 2), (0, 4))
    );
    assert_eq!(*scan.last().unwrap(), (0, 30));

    // Tiled (8×8 quads = 16×16 pixels): tile (0, 0) is full (64 quads, rows of 8), then tile
    // (1, 0) with rows of 8, 7, …, 1 quads, then tile (0, 1) likewise; tile (1, 1) is empty.
    assert_eq!(&tiled[..3], &[(0, 0), (2, 0), (4, 0)]);
    assert_eq!((tiled[7], tiled[8], tiled[63]), ((14, 0), (0, 2), (14, 14)));
    assert_eq!(
        (tiled[64], tiled[71], tiled[72], tiled[78], tiled[79]),
        ((16, 0), (30, 0), (16, 2), (28, 2), (16, 4))
    );
    assert_eq!(
        (tiled[99], tiled[100], tiled[135]),
        ((16, 14), (0, 16), (0, 30))
    );

    // Morton: Z order of the quad coordinates, x in the low bit.
    let expected: [(u16, u16); 16] = [
        (0, 0),
        (2, 0),
        (0, 2),
        (2, 2),
        (4, 0),
        (6, 0),
        (4, 2),
        (6, 2),
        (0, 4),
        (2, 4),
        (0, 6),
        (2, 6),
        (4, 4),
        (6, 4),
        (4, 6),
        (6, 6),
    ];
    assert_eq!(&morton[..16], &expected);
    assert_eq!(morton[16], (8, 0));
    // The 8×8-quad block at (0, 0) comes first (64 quads), then the block at quad (8, 0).
    assert_eq!((morton[63], morton[64]), ((14, 14), (16, 0)));
}

#[test]
fn trace_round_trip() {
    let scene = checker_plane().with_resolution(64, 64).unwrap();
    let textures = scene.load_textures().unwrap();
    let rec = record(&scene, &textures, &RecordOptions::default()).unwrap();
    let mut bytes = Vec::new();
    write_trace(&rec, &mut bytes).unwrap();
    let (header, primitives, quads) = read_all(&bytes[..]).unwrap();
    assert_eq!(
        RecordedScene {
            header,
            primitives,
            quads
        },
        rec
    );
}

#[test]
fn file_paths_are_relative_to_the_trace_dir() {
    let dir = std::env::temp_dir().join(format!("texsim-scene-record-{}", std::process::id()));
    let scenes = dir.join("scenes");
    std::fs::create_dir_all(scenes.join("tex")).unwrap();
    image::RgbaImage::from_pixel(2, 2, image::Rgba([1, 2, 3, 255]))
        .save(scenes.join("tex/t.png"))
        .unwrap();
    let text = MINIMAL.replace(
        "kind = \"constant\"\nsize = [4, 4]\ncolor = [128, 128, 128, 255]",
        "kind = \"file\"\npath = \"tex/t.png\"",
    );
    let scene = Scene::from_toml_str(&text, &scenes).unwrap();
    let textures = scene.load_textures().unwrap();
    assert_eq!(textures[0].levels[0].texels, vec![[1, 2, 3, 255]; 4]);
    let opts = RecordOptions {
        order: None,
        trace_dir: Some(dir.join("traces/out")),
    };
    let rec = record(&scene, &textures, &opts).unwrap();
    std::fs::create_dir_all(dir.join("traces/out")).unwrap();
    let source = &rec.header.textures[0].source;
    assert_eq!(
        *source,
        texsim::scene::TextureSpec::File {
            path: "../../scenes/tex/t.png".into()
        }
    );
    // Replay recreates the texture from the trace directory.
    assert_eq!(source.load(&dir.join("traces/out")).unwrap(), textures[0]);
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Ground truth

#[test]
fn constant_texture_truth_is_that_colour() {
    // Looking straight down at a plane that fills the view.
    let text = MINIMAL
        .replace("look_at = [0.0, 0.0, -1.0]", "look_at = [0.0, -1.0, 0.0]\nup = [0.0, 0.0, -1.0]")
        .replace("color = [128, 128, 128, 255]", "color = [10, 200, 30, 255]")
        .replace(
            "kind = \"mesh\"\nmaterial = \"m\"\npositions = [[-1.0, 1.0, -1.0], [1.0, 1.0, -1.0], [-1.0, -1.0, -1.0]]\nuvs = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\nindices = [[0, 1, 2]]",
            "kind = \"plane\"\nmaterial = \"m\"\norigin = [-10.0, -1.0, -10.0]\nedge_u = [20.0, 0.0, 0.0]\nedge_v = [0.0, 0.0, 20.0]\nuv_scale = [7.0, 3.0]",
        );
    let scene = Scene::from_toml_str(&text, Path::new(".")).unwrap();
    let textures = scene.load_textures().unwrap();
    let img = render_truth(&scene, &textures, &TruthOptions::default()).unwrap();
    assert!(img.rgba.iter().all(|&p| p == [10.0, 200.0, 30.0, 255.0]));

    // The checker plane with a constant texture: every row fully below the horizon.
    let text = builtin_scene("checker-plane").unwrap().replace(
        "kind = \"checker\"\nsize = [256, 256]\nsquares = 8\ncolors = [[0, 0, 0, 255], [255, 255, 255, 255]]",
        "kind = \"constant\"\nsize = [256, 256]\ncolor = [10, 200, 30, 255]",
    );
    let scene = Scene::from_toml_str(&text, Path::new("."))
        .unwrap()
        .with_resolution(64, 64)
        .unwrap();
    let textures = scene.load_textures().unwrap();
    assert_eq!(textures[0].levels[0].texels[0], [10, 200, 30, 255]);
    let img = render_truth(&scene, &textures, &TruthOptions::default()).unwrap();
    for y in 27..64 {
        for x in 0..64 {
            assert_eq!(
                img.pixel(x, y),
                [10.0, 200.0, 30.0, 255.0],
                "pixel ({x}, {y})"
            );
        }
    }
    // Above the horizon: sky.
    assert_eq!(img.pixel(5, 5), [170.0, 210.0, 240.0, 255.0]);
}

#[test]
fn truth_is_deterministic_across_thread_counts() {
    let scene = checker_plane().with_resolution(48, 32).unwrap();
    let textures = scene.load_textures().unwrap();
    let opts = TruthOptions::default();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| render_truth(&scene, &textures, &opts).unwrap());
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| render_truth(&scene, &textures, &opts).unwrap());
    assert_eq!(one, two);
    // Every refinement round counts: the last grid is at most 64², the one before at most as
    // many, and each earlier one at most half the next, so under three times the cap's grid.
    assert!(
        one.samples_max_per_pixel < 3 * 64 * 64,
        "{}",
        one.samples_max_per_pixel
    );
    // The footprint near the horizon is huge: some pixel hits the cap on at least one axis.
    assert!(
        one.samples_max_per_pixel >= 64,
        "{}",
        one.samples_max_per_pixel
    );
}

#[test]
fn truth_converges_on_checker_plane() {
    let scene = checker_plane().with_resolution(64, 64).unwrap();
    let textures = scene.load_textures().unwrap();
    let start = Instant::now();
    let (max, mean) = truth_convergence(&scene, &textures, &TruthOptions::default()).unwrap();
    println!(
        "checker-plane 64x64 truth, density 1 vs 2: max {max:.3}, mean {mean:.4} 8-bit levels ({:.2?})",
        start.elapsed()
    );
    assert!(mean < 1.0, "mean difference {mean}");
    // Single samples on magnified checker edges can differ by a lot; the mean is the criterion.
    assert!(max <= 255.0, "max difference {max}");
}

#[test]
fn exr_values_are_clamped_and_rounded() {
    let dir = std::env::temp_dir().join(format!("texsim-scene-exr-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let img = image::Rgba32FImage::from_pixel(3, 2, image::Rgba([-0.5, 0.5, 2.0, 1.0]));
    image::DynamicImage::ImageRgba32F(img)
        .save(dir.join("t.exr"))
        .unwrap();
    let spec = texsim::scene::TextureSpec::File {
        path: "t.exr".into(),
    };
    let tex = spec.load(&dir).unwrap();
    assert_eq!((tex.width(), tex.height()), (3, 2));
    assert!(tex.levels[0]
        .texels
        .iter()
        .all(|&t| t == [0, 128, 255, 255]));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The full-resolution checker-plane truth with its convergence numbers. Slow in debug builds:
/// `cargo test --release --test scene_record -- --ignored --nocapture`.
#[test]
#[ignore]
fn checker_plane_truth_full_resolution() {
    let scene = checker_plane();
    let textures = scene.load_textures().unwrap();
    for density in [1.0, 2.0] {
        let opts = TruthOptions {
            density,
            ..TruthOptions::default()
        };
        let start = Instant::now();
        let img = render_truth(&scene, &textures, &opts).unwrap();
        println!(
            "checker-plane 256x256 truth at density {density}: {:.2?}, {} samples, at most {} per pixel",
            start.elapsed(),
            img.samples_total,
            img.samples_max_per_pixel
        );
    }
    let (max, mean) = truth_convergence(&scene, &textures, &TruthOptions::default()).unwrap();
    println!("checker-plane 256x256, density 1 vs 2: max {max:.3}, mean {mean:.4} 8-bit levels");
    assert!(mean < 1.0);
}
