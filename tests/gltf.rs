//! glTF objects and cameras, camera matrices, the texture origin and `flip_v`, `--texture-dir`
//! (`docs/scene-format.md`; the asset is `traces/gltf/`, made by `traces/gltf/make_asset.py`).

use std::path::{Path, PathBuf};

use glam::DVec3;
use texsim::commands::compare::compare;
use texsim::replay::TraceJob;
use texsim::scene::camera::Lens;
use texsim::scene::{Scene, TextureSpec};
use texsim::trace::BumpKind;
use texsim_models::config::preset;
use texsim_models::formats::ColorSpace;
use texsim_models::texture::WrapMode;

use crate::common::{repo, texsim, Scratch};

fn scenes_dir() -> PathBuf {
    repo().join("traces/scenes")
}

fn gltf_tile() -> Scene {
    Scene::load(&scenes_dir().join("gltf-tile.toml")).expect("gltf-tile loads")
}

/// A scene in traces/scenes/ (so `../gltf/tile.gltf` resolves) with `objects` and `camera`.
fn scene_with(camera: &str, objects: &str) -> anyhow::Result<Scene> {
    let text = format!(
        r#"name = "t"
[output]
width = 64
height = 64
[camera]
{camera}
[[textures]]
name = "white"
kind = "constant"
size = [1, 1]
color = [255, 255, 255, 255]
[[materials]]
name = "lit"
texture = "white"
ambient = [0.5, 0.5, 0.5]
light = [0.5, 0.5, 0.5]
{objects}
"#
    );
    Scene::from_toml_str(&text, &scenes_dir())
}

const LOOK: &str =
    "position = [0.0, 1.6, 2.2]\nlook_at = [0.0, 0.0, -0.5]\nfov_y_deg = 50.0\nnear = 0.05";

fn close(a: DVec3, b: DVec3) -> bool {
    (a - b).length() < 1e-6
}

fn texture_named<'a>(scene: &'a Scene, name: &str) -> &'a texsim::scene::NamedTexture {
    scene
        .textures
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("no texture {name}"))
}

#[test]
fn the_asset_loads_with_its_transforms_and_materials() {
    let scene = gltf_tile();
    // 16×16 grid quads of the tile + three marker quads.
    assert_eq!(scene.triangles.len(), 512 + 6);
    // Tile vertex 0: local (−1, 0, −1), node scale (1.5, 1, 1.5), parent translation z −0.5.
    let first = scene.triangles[0];
    assert!(
        close(first.positions[0], DVec3::new(-1.5, 0.0, -2.0)),
        "{:?}",
        first.positions[0]
    );
    assert_eq!(first.uvs[0].to_array(), [0.0, 0.0]);
    // The glTF TANGENT (+x) with the natural length, t_v along +v (+z), both ⟂ the normal.
    let [tu, tv] = first.tangents[0];
    assert!(tu.normalize().dot(DVec3::X) > 0.99 && tv.normalize().dot(DVec3::Z) > 0.99);

    // Material 0: the sRGB base colour (a URI: a file texture), the normal map (linear, a
    // green-up normal bump map with the normal texture's scale), the lighting of `lit`.
    let m = scene
        .materials
        .iter()
        .find(|m| m.name == "gltf0/material0")
        .unwrap();
    let base = &scene.textures[m.texture as usize];
    assert_eq!(base.color_space, ColorSpace::Srgb);
    assert_eq!(
        base.spec,
        TextureSpec::File {
            path: "../gltf/tile-color.png".into()
        }
    );
    let sh = m.shading.expect("lit makes it shaded");
    assert_eq!(sh.lighting.ambient, [0.25; 3]);
    let bump = &scene.bump_maps[sh.bump.unwrap() as usize];
    assert_eq!(bump.kind, BumpKind::NormalGreenUp);
    assert_eq!(bump.strength, 1.0);
    assert_eq!(
        scene.textures[bump.texture as usize].color_space,
        ColorSpace::Linear
    );

    // The embedded image (a buffer view): a gltf texture naming the file and image 2, with the
    // sampler's clamp / mirrored-repeat.
    let m1 = scene
        .materials
        .iter()
        .find(|m| m.name == "gltf0/material1")
        .unwrap();
    assert_eq!(
        scene.textures[m1.texture as usize].spec,
        TextureSpec::Gltf {
            path: "../gltf/tile.gltf".into(),
            image: 2
        }
    );
    assert_eq!((m1.wrap_u, m1.wrap_v), (WrapMode::Clamp, WrapMode::Mirror));
    // The untextured material: a constant of its baseColorFactor [0.8, 0.2, 0.1, 1].
    let paint = texture_named(&scene, "gltf0/material3/color");
    assert_eq!(
        paint.spec,
        TextureSpec::Constant {
            size: [1, 1],
            color: [204, 51, 26, 255]
        }
    );
    // Every texture is made, the data-URI one (image 3) too.
    let textures = scene.load_textures().unwrap();
    let i3 = scene
        .textures
        .iter()
        .position(|t| t.name == "gltf0/image3")
        .unwrap();
    assert_eq!((textures[i3].width(), textures[i3].height()), (4, 4));
}

#[test]
fn the_file_camera_and_object_transform_are_applied() {
    let scene = gltf_tile();
    let c = &scene.camera;
    assert!(
        close(c.position, DVec3::new(0.0, 1.6, 2.2)),
        "{:?}",
        c.position
    );
    let forward = c.frame().forward;
    assert!(
        close(forward, DVec3::new(0.0, -1.6, -2.7).normalize()),
        "{forward:?}"
    );
    let Lens::LookAt { fov_y_deg, .. } = c.lens else {
        panic!("a glTF camera is a look-at camera")
    };
    assert!((fov_y_deg - 0.9f64.to_degrees()).abs() < 1e-4);
    assert!((c.near - 0.05).abs() < 1e-6);

    let moved = scene_with(
        LOOK,
        "[[objects]]\nkind = \"gltf\"\npath = \"../gltf/tile.gltf\"\ntransform = { translate = [0.0, 1.0, 0.0], scale = 2.0 }",
    )
    .unwrap();
    assert!(close(
        moved.triangles[0].positions[0],
        DVec3::new(-3.0, 1.0, -4.0)
    ));
    // One node: the markers' 6 triangles.
    let node = scene_with(
        LOOK,
        "[[objects]]\nkind = \"gltf\"\npath = \"../gltf/tile.gltf\"\nnode = 2",
    )
    .unwrap();
    assert_eq!(node.triangles.len(), 6);
    // gltf_textures = false: the entry as it is on every primitive.
    let plain = scene_with(
        LOOK,
        "[[objects]]\nkind = \"gltf\"\npath = \"../gltf/tile.gltf\"\nmaterial = \"lit\"\ngltf_textures = false",
    )
    .unwrap();
    assert!(plain.triangles.iter().all(|t| t.material == 0));
    assert_eq!(plain.textures.len(), 1);
}

fn err(r: anyhow::Result<Scene>) -> String {
    match r {
        Ok(_) => panic!("accepted"),
        Err(e) => format!("{e:#}"),
    }
}

/// A one-triangle glTF with a data-URI buffer; `mode` is the primitive's mode.
fn tiny_gltf(mode: u32) -> String {
    use std::fmt::Write;
    let floats = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let mut bytes = Vec::new();
    for f in floats {
        bytes.extend_from_slice(&f.to_le_bytes());
    }
    const T: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut b64 = String::new();
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..=c.len() {
            write!(b64, "{}", T[(n >> (18 - 6 * k) & 63) as usize] as char).unwrap();
        }
    }
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"mode":{mode}}}]}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}}],
"bufferViews":[{{"buffer":0,"byteLength":36}}],
"buffers":[{{"byteLength":36,"uri":"data:application/octet-stream;base64,{b64}"}}]}}"#
    )
}

#[test]
fn bad_gltf_inputs_and_cameras_are_refused_with_a_message() {
    let s = Scratch::new();
    s.write("lines.gltf", tiny_gltf(1));
    s.write("tri.gltf", tiny_gltf(4));
    s.write(
        "cycle.gltf",
        tiny_gltf(4).replace(
            r#""nodes":[{"mesh":0}]"#,
            r#""nodes":[{"mesh":0,"children":[1]},{"children":[0]}]"#,
        ),
    );
    let in_dir = |objects: &str, camera: &str| {
        let text = format!(
            "name = \"t\"\n[output]\nwidth = 8\nheight = 8\n[camera]\n{camera}\n[[textures]]\nname = \"w\"\nkind = \"constant\"\nsize = [1, 1]\ncolor = [255, 255, 255, 255]\n[[materials]]\nname = \"m\"\ntexture = \"w\"\n{objects}"
        );
        Scene::from_toml_str(&text, &s.input)
    };
    let look =
        "position = [0.0, 0.0, 2.0]\nlook_at = [0.0, 0.0, 0.0]\nfov_y_deg = 60.0\nnear = 0.1";
    // A tiny file is read (the default material: a white constant).
    let ok = in_dir("[[objects]]\nkind = \"gltf\"\npath = \"tri.gltf\"", look).unwrap();
    assert_eq!(ok.triangles.len(), 1);
    let e = err(in_dir(
        "[[objects]]\nkind = \"gltf\"\npath = \"lines.gltf\"",
        look,
    ));
    assert!(
        e.contains("objects[0]") && e.contains("Lines") && e.contains("TRIANGLES"),
        "{e}"
    );
    let e = err(in_dir(
        "[[objects]]\nkind = \"gltf\"\npath = \"none.gltf\"",
        look,
    ));
    assert!(e.contains("none.gltf"), "{e}");
    let e = err(in_dir(
        "[[objects]]\nkind = \"gltf\"\npath = \"cycle.gltf\"",
        look,
    ));
    assert!(e.contains("reached twice"), "{e}");
    let e = err(in_dir(
        "[[objects]]\nkind = \"gltf\"\npath = \"tri.gltf\"\nnode = 7",
        look,
    ));
    assert!(e.contains("node = 7"), "{e}");
    let e = err(in_dir(
        "[[objects]]\nkind = \"gltf\"\npath = \"tri.gltf\"\ntransform = { scale = 0.0 }",
        look,
    ));
    assert!(e.contains("singular"), "{e}");
    // A glTF file without a camera node.
    let e = err(in_dir("", "gltf = \"tri.gltf\""));
    assert!(
        e.contains("[camera]") && e.contains("no node with a camera"),
        "{e}"
    );

    // A missing image: the tile with image 0 renamed.
    let text = std::fs::read_to_string(repo().join("traces/gltf/tile.gltf")).unwrap();
    let dir = repo().join("traces/gltf");
    let moved = text
        .replace("\"tile-color.png\"", "\"missing.png\"")
        .replace(
            "\"tile.bin\"",
            &format!("{:?}", dir.join("tile.bin").display().to_string()),
        );
    s.write("broken.gltf", moved);
    let scene = in_dir("[[objects]]\nkind = \"gltf\"\npath = \"broken.gltf\"", look).unwrap();
    let e = format!("{:#}", scene.load_textures().unwrap_err());
    assert!(
        e.contains("missing.png") && e.contains("gltf0/image0"),
        "{e}"
    );

    // Bad matrices.
    let id =
        "[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -2.0], [0.0, 0.0, 0.0, 1.0]]";
    let proj = "[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.2], [0.0, 0.0, -1.0, 0.0]]";
    let cases: &[(String, &[&str])] = &[
        (format!("view = {id}"), &["neither `projection` nor `frustum`"]),
        (format!("projection = {proj}"), &["no `view`"]),
        (
            format!("view = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]\nprojection = {proj}"),
            &["camera.view", "not invertible"],
        ),
        (
            format!("view = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]]\nprojection = {proj}"),
            &["camera.view", "affine"],
        ),
        (
            format!("view = {id}\nprojection = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.2], [0.0, 0.0, 1.0, 0.0]]"),
            &["camera.projection", "w > 0 in front"],
        ),
        (
            format!("view = {id}\nprojection = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.2], [0.0, 0.0, -1.0, 0.0]]"),
            &["camera.projection", "near plane"],
        ),
        (
            format!("view = {id}\nprojection = [[nan, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.2], [0.0, 0.0, -1.0, 0.0]]"),
            &["camera.projection", "not finite"],
        ),
        (
            format!("view = {id}\nfrustum = {{ left = 1.0, right = -1.0, bottom = -1.0, top = 1.0, near = 0.1 }}"),
            &["camera.frustum", "empty"],
        ),
        (format!("{look}\nview = {id}"), &["mixes", "view"]),
    ];
    for (camera, words) in cases {
        let e = err(in_dir("", camera));
        for w in *words {
            assert!(e.contains(w), "{camera}: `{e}` lacks `{w}`");
        }
    }
}

/// A look-at camera written again as its view and projection matrices (`{:?}` prints f64s that
/// read back exactly) records the same trace, byte for byte.
#[test]
fn matrices_equal_to_the_look_at_camera_record_an_identical_trace() {
    let look = "position = [0.3, 1.6, 2.2]\nlook_at = [0.0, 0.0, -0.5]\nup = [0.1, 1.0, 0.0]\nfov_y_deg = 50.0\nnear = 0.05";
    let object = "[[objects]]\nkind = \"gltf\"\npath = \"../gltf/tile.gltf\"\nmaterial = \"lit\"";
    let a = scene_with(look, object).unwrap();
    let rows = |m: glam::DMat4| {
        let r = m.transpose().to_cols_array_2d();
        format!(
            "[{}]",
            r.iter()
                .map(|row| format!("[{:?}, {:?}, {:?}, {:?}]", row[0], row[1], row[2], row[3]))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let cam = format!(
        "view = {}\nprojection = {}",
        rows(a.camera.view()),
        rows(a.camera.projection(1.0))
    );
    let b = scene_with(&cam, object).unwrap();
    assert!(matches!(b.camera.lens, Lens::Matrices { .. }));
    assert!((b.camera.near - 0.05).abs() < 1e-12);
    let bytes = |s: &Scene| {
        let t = s.load_textures().unwrap();
        let rec = texsim::scene::record(s, &t, &Default::default()).unwrap();
        let mut out = Vec::new();
        texsim::scene::write_trace(&rec, &mut out).unwrap();
        (rec.primitives.len(), out)
    };
    let (na, ta) = bytes(&a);
    let (nb, tb) = bytes(&b);
    assert!(na > 400);
    assert_eq!(na, nb);
    assert!(ta == tb, "the traces differ");

    // The truth's rays agree too (to rounding): the same triangle and uv at a few pixels.
    let ta_ = a.load_textures().unwrap();
    let (ra, rb) = (
        texsim::truth::RayCaster::new(&a, &ta_),
        texsim::truth::RayCaster::new(&b, &ta_),
    );
    for (x, y) in [(5.5, 40.5), (32.5, 32.5), (60.5, 50.5)] {
        let (ha, hb) = (ra.hit(x, y).unwrap(), rb.hit(x, y).unwrap());
        assert_eq!(ha.triangle, hb.triangle);
        assert!((ha.uv - hb.uv).length() < 1e-9 && (ha.t - hb.t).abs() < 1e-9);
    }

    // A GL frustum equal to the field of view: the same primitives (rounding aside).
    let t = (25.0f64).to_radians().tan() * 0.05;
    let frustum = format!(
        "view = {}\nfrustum = {{ left = {:?}, right = {:?}, bottom = {:?}, top = {:?}, near = 0.05 }}",
        rows(a.camera.view()),
        -t,
        t,
        -t,
        t
    );
    let c = scene_with(&frustum, object).unwrap();
    assert_eq!(bytes(&c).0, na);
}

/// v = 0 is the file's top row; `flip_v = true` makes it the bottom row. glTF's uv origin is
/// the image's top-left too, so its textures need no flip.
#[test]
fn texture_origin_and_flip_v() {
    let s = Scratch::new();
    // 2×3: rows red, green, blue from the top.
    let rows: [[u8; 4]; 3] = [[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255]];
    let bytes: Vec<u8> = rows.iter().flat_map(|r| [*r, *r]).flatten().collect();
    let png = texsim::images::encode_rgba8(Path::new("a.png"), 2, 3, bytes).unwrap();
    s.write("rows.png", &png);
    let scene = |flip: &str| {
        let text = format!(
            "name = \"t\"\n[output]\nwidth = 8\nheight = 8\n[camera]\nposition = [0.0, 0.0, 2.0]\nlook_at = [0.0, 0.0, 0.0]\nfov_y_deg = 60.0\nnear = 0.1\n[[textures]]\nname = \"rows\"\nkind = \"file\"\npath = \"rows.png\"\n{flip}\n"
        );
        Scene::from_toml_str(&text, &s.input).unwrap()
    };
    let plain = scene("").load_textures().unwrap();
    let flipped = scene("flip_v = true").load_textures().unwrap();
    let (p, f) = (&plain[0].levels[0], &flipped[0].levels[0]);
    assert_eq!(p.texel(0, 0), rows[0]);
    assert_eq!(p.texel(1, 2), rows[2]);
    assert_eq!(f.texel(0, 0), rows[2]);
    assert_eq!(f.texel(1, 2), rows[0]);
    assert_ne!(plain[0].content_hash(), flipped[0].content_hash());

    // glTF: the tile's texture row 0 is the PNG's top row (greenest), and the tile's far edge
    // (v = 0) is where the camera sees it: uv.y grows towards the camera.
    let tile = gltf_tile();
    let textures = tile.load_textures().unwrap();
    let k = tile
        .textures
        .iter()
        .position(|t| t.name == "gltf0/image0")
        .unwrap();
    let l = &textures[k].levels[0];
    assert!(
        l.texel(30, 0)[1] > l.texel(30, 63)[1] + 150,
        "top row is the greenest"
    );
    let rays = texsim::truth::RayCaster::new(&tile, &textures);
    let far = rays.hit(128.5, 95.5).expect("far edge");
    let near = rays.hit(128.5, 225.5).expect("near edge");
    assert!(
        far.uv.y < 0.3 && near.uv.y > 0.8,
        "{:?} {:?}",
        far.uv,
        near.uv
    );
}

fn record_tile(dir: &Path) -> PathBuf {
    let path = dir.join("gltf-tile.trace");
    texsim::commands::record::record_scene(&gltf_tile(), &path, None).unwrap();
    path
}

#[test]
fn the_gltf_scene_records_replays_and_compares_with_nothing_unexplained() {
    let s = Scratch::new();
    let trace = record_tile(&s.out);
    let job = TraceJob::open(&trace).unwrap();
    assert_eq!(
        job.header
            .textures
            .iter()
            .filter(|t| t.color_space == ColorSpace::Srgb)
            .count(),
        3
    );
    let out = compare(&job, &preset("vulkan-core").unwrap()).unwrap();
    assert!(
        out.report.all_explained(),
        "{:?}",
        out.report.unexplained_examples
    );
    assert!(out.report.final_color.fragments > 30_000);
    let r = texsim(&[
        "replay",
        trace.to_str().unwrap(),
        "-m",
        "d3d11",
        "-o",
        &s.out("r.png"),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
}

#[test]
fn texture_dir_finds_moved_textures_and_says_where_it_looked() {
    let s = Scratch::new();
    let trace = record_tile(&s.out);
    // Moved one level deeper: the trace's relative paths no longer resolve.
    let deeper = s.out.join("a/b");
    std::fs::create_dir_all(&deeper).unwrap();
    let moved = deeper.join("gltf-tile.trace");
    std::fs::rename(&trace, &moved).unwrap();
    let m = moved.to_str().unwrap();
    let r = texsim(&["replay", m, "-m", "vulkan-core", "-o", &s.out("x.png")]);
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr.contains("not found; looked in:")
            && r.stderr.contains("tile-color.png")
            && r.stderr.contains("--texture-dir"),
        "{}",
        r.stderr
    );
    let elsewhere = s.out.join("nothing-here");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let r = texsim(&[
        "compare",
        m,
        "-m",
        "vulkan-core",
        "--texture-dir",
        elsewhere.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr
            .contains(&elsewhere.join("tile-color.png").display().to_string()),
        "{}",
        r.stderr
    );
    let dir = repo().join("traces/gltf");
    let d = dir.to_str().unwrap();
    let r = texsim(&[
        "replay",
        m,
        "-m",
        "vulkan-core",
        "--texture-dir",
        elsewhere.to_str().unwrap(),
        "--texture-dir",
        d,
        "-o",
        &s.out("x.png"),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let r = texsim(&["compare", m, "-m", "vulkan-core", "--texture-dir", d]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
}

/// The asset as a .glb (JSON + the binary chunk; images 0 and 1 stay files beside it) loads the
/// same triangles and its embedded image from the binary chunk.
#[test]
fn a_glb_file_loads_like_the_gltf() {
    let s = Scratch::new();
    let dir = repo().join("traces/gltf");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("tile.gltf")).unwrap()).unwrap();
    json["buffers"][0].as_object_mut().unwrap().remove("uri");
    let mut j = serde_json::to_vec(&json).unwrap();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut bin = std::fs::read(dir.join("tile.bin")).unwrap();
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let mut glb = Vec::new();
    glb.extend_from_slice(b"glTF");
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
    glb.extend_from_slice(&(j.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&j);
    glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"BIN\0");
    glb.extend_from_slice(&bin);
    s.write("tile.glb", glb);
    for f in ["tile-color.png", "tile-normal.png"] {
        std::fs::copy(dir.join(f), s.input.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(scenes_dir().join("gltf-tile.toml"))
        .unwrap()
        .replace("../gltf/tile.gltf", "tile.glb");
    let scene = Scene::from_toml_str(&text, &s.input).unwrap();
    let reference = gltf_tile();
    assert_eq!(scene.triangles, reference.triangles);
    let a = scene.load_textures().unwrap();
    let b = reference.load_textures().unwrap();
    let hashes = |t: &[texsim_models::texture::Texture]| {
        t.iter().map(|t| t.content_hash()).collect::<Vec<_>>()
    };
    assert_eq!(hashes(&a), hashes(&b));
}

/// `normal-green-up` (glTF's normal maps) is `normal` with n_y negated: the same tilt along u,
/// the opposite along v.
#[test]
fn green_up_normal_maps_negate_the_v_slope() {
    use texsim::scene::bump_field;
    // A normal tilted towards +x and up the image (green > 128).
    let t =
        texsim_models::texture::Texture::from_rgba8(4, 4, vec![[200, 180, 220, 255]; 16]).unwrap();
    let gl = bump_field(&t, BumpKind::NormalGreenUp, 1.0).unwrap();
    let plain = bump_field(&t, BumpKind::Normal, 1.0).unwrap();
    assert_eq!(gl.f[0][0], plain.f[0][0]);
    assert!(plain.f[0][1] > 0.0);
    assert_eq!(gl.f[0][1], -plain.f[0][1]);
}

/// The object's format keys: BC1 (sRGB) base colours and a BC5 normal map compare with nothing
/// unexplained; a base-colour format without an sRGB variant is refused.
#[test]
fn block_compressed_gltf_textures_compare_explained() {
    let s = Scratch::new();
    let text = std::fs::read_to_string(scenes_dir().join("gltf-tile.toml")).unwrap();
    let bc = text.replace(
        "material = \"lit\"",
        "material = \"lit\"\nbase_color_format = \"bc1\"\nnormal_format = \"bc5\"",
    );
    let scene = Scene::from_toml_str(&bc, &scenes_dir()).unwrap();
    let path = s.out.join("bc.trace");
    texsim::commands::record::record_scene(&scene, &path, None).unwrap();
    let job = TraceJob::open(&path).unwrap();
    let formats: Vec<_> = job
        .header
        .textures
        .iter()
        .map(|t| t.format.name())
        .collect();
    assert_eq!(formats, ["rgba8", "bc1", "bc5", "bc1", "bc1", "rgba8"]);
    let out = compare(&job, &preset("d3d11").unwrap()).unwrap();
    assert!(
        out.report.all_explained(),
        "{:?}",
        out.report.unexplained_examples
    );

    let bad = text.replace(
        "material = \"lit\"",
        "material = \"lit\"\nbase_color_format = \"bc5\"",
    );
    let e = err(Scene::from_toml_str(&bad, &scenes_dir()));
    assert!(e.contains("base_color_format") && e.contains("sRGB"), "{e}");
}
