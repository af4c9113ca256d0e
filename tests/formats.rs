//! Texel formats (`docs/texel-formats.md`): every format recorded, replayed and compared at every
//! preset; their bytes in the cycle model; float texels beyond the colour format (∞, NaN,
//! negatives, denormals); the decoders a model must have; the scene keys and their errors;
//! two-channel normal maps; 16-bit height maps.

use std::path::Path;

use serde_json::Value;
use texsim::scene::{bump_field, TextureSpec};
use texsim::trace::BumpKind;
use texsim_models::formats::{ColorSpace, TexelFormat};

use crate::common::{repo, texsim, Scratch};

const ALL_DECODERS: &str =
    r#"sampler.decoders=["bc1","bc3","bc4","bc5","bc7","srgb","unorm16","half","rgb9e5"]"#;

/// `traces/scenes/formats-plane.toml` with its texture stored as `format` in `space`, recorded
/// into the scratch directory (the grass photograph is copied beside it).
fn record(s: &Scratch, format: &str, space: &str) -> String {
    let scene = std::fs::read_to_string(repo().join("traces/scenes/formats-plane.toml")).unwrap();
    let scene = scene
        .replace("format = \"bc1\"", &format!("format = \"{format}\""))
        .replace(
            "color_space = \"srgb\"",
            &format!("color_space = \"{space}\""),
        )
        .replace("../textures/grass.png", "grass.png");
    std::fs::copy(
        repo().join("traces/textures/grass.png"),
        s.input.join("grass.png"),
    )
    .unwrap();
    let path = s.write(&format!("plane-{format}-{space}.toml"), scene);
    let trace = s.out(&format!("plane-{format}-{space}.trace"));
    let r = texsim(&["record", &path.display().to_string(), "-o", &trace]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    trace
}

fn json(path: &str) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Timed replay's stats at d3d11 (which has every decoder).
fn timed_stats(s: &Scratch, trace: &str) -> Value {
    let (img, stats) = (s.out("img.png"), s.out("stats.json"));
    let r = texsim(&[
        "replay", trace, "-m", "d3d11", "-o", &img, "--stats", &stats,
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    json(&stats)
}

/// The memory bytes of the plane stored linear in `format` (timed replay at d3d11).
fn memory_bytes(s: &Scratch, format: &str) -> u64 {
    let t = record(s, format, "linear");
    timed_stats(s, &t)["timing"]["memory"]["bytes"]
        .as_u64()
        .unwrap()
}

#[test]
fn compressed_texels_cost_their_bits_in_memory() {
    let s = Scratch::new();
    let bytes = |format: &str| memory_bytes(&s, format);
    let (rgba8, bc1, bc3, r8) = (bytes("rgba8"), bytes("bc1"), bytes("bc3"), bytes("r8"));
    // BC1 stores an eighth of RGBA8's bits, BC3 and R8 a quarter. Measured 0.152 and 0.283 of
    // RGBA8's bytes (a line of BC1 covers 16×8 texels, so footprints fetch a little more around
    // them than with 4×4 RGBA8 lines): well under the half a 16-bit format would give.
    assert!(bc1 > 0 && bc1 * 5 < rgba8, "bc1 {bc1} vs rgba8 {rgba8}");
    assert!(
        bc3 > bc1 && bc3 * 5 < rgba8 * 2,
        "bc3 {bc3} vs rgba8 {rgba8}"
    );
    // R8 and BC3 both store 8 bits per texel: the same lines, the same bytes.
    assert_eq!(r8, bc3);
}

#[test]
fn compressed_srgb_compares_clean_at_every_preset() {
    let s = Scratch::new();
    let trace = record(&s, "bc1", "srgb");
    for m in presets() {
        for filter in ["trilinear", "footprint"] {
            compare_clean(&s, &trace, &m, filter);
        }
    }
}

/// The presets `texsim models` lists.
fn presets() -> Vec<String> {
    let models = texsim(&["models"]);
    let presets: Vec<String> = models
        .stdout
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(String::from))
        .collect();
    assert!(presets.len() >= 4, "{}", models.stdout);
    presets
}

/// `texsim compare` of a trace at model `m` (with every decoder) has no unexplained
/// difference; returns the report.
fn compare_clean(s: &Scratch, trace: &str, m: &str, filter: &str) -> Value {
    crate::common::compare_clean_with(s, trace, m, filter, ALL_DECODERS)
}

#[test]
fn sixteen_bit_float_and_bc7_formats_compare_clean_at_every_preset() {
    let s = Scratch::new();
    let presets = presets();
    for (format, space) in [
        ("bc7", "srgb"),
        ("r16", "linear"),
        ("rg16", "linear"),
        ("rgba16f", "linear"),
        ("rgb9e5", "linear"),
    ] {
        let trace = record(&s, format, space);
        for m in &presets {
            compare_clean(&s, &trace, m, "footprint");
        }
        compare_clean(&s, &trace, "d3d11", "trilinear");
    }
}

#[test]
fn sixteen_bit_and_float_texels_cost_their_bits() {
    let s = Scratch::new();
    let bytes = |format: &str| memory_bytes(&s, format);
    // Formats of equal bits per texel lay out equal lines: the same bytes.
    let rgba8 = bytes("rgba8");
    assert_eq!(bytes("rg16"), rgba8, "rg16, 32 bits");
    assert_eq!(bytes("rgb9e5"), rgba8, "rgb9e5, 32 bits");
    assert_eq!(bytes("r16"), bytes("rg8"), "16 bits");
    assert_eq!(bytes("bc7"), bytes("bc3"), "8 bits");
    // RGBA16F's 64 bits: measured 1.95× RGBA8's bytes (a line holds 8 texels, not 16).
    let f16 = bytes("rgba16f");
    assert!(
        f16 > rgba8 * 18 / 10 && f16 <= rgba8 * 2,
        "{f16} vs {rgba8}"
    );
}

#[test]
fn float_texels_beyond_the_colour_format_saturate_counted() {
    // An EXR with a half's hard values: 0.5, 3 (beyond the colour format's 255.996 texel
    // units), −0.25, +∞, NaN, 1e-6 (a half denormal) and 65504 (the largest half).
    let s = Scratch::new();
    let hard = [
        0.5f32,
        3.0,
        -0.25,
        f32::INFINITY,
        f32::NAN,
        1e-6,
        65504.0,
        0.0,
    ];
    image::ImageBuffer::<image::Rgba<f32>, _>::from_fn(64, 64, |x, y| {
        let v = hard[((x / 8 + y / 8) % 8) as usize];
        image::Rgba([v, 0.25, v, 1.0])
    })
    .save(s.input.join("hard.exr"))
    .unwrap();
    let scene = std::fs::read_to_string(repo().join("traces/scenes/formats-plane.toml")).unwrap();
    let scene = scene
        .replace("format = \"bc1\"", "format = \"rgba16f\"")
        .replace("color_space = \"srgb\"", "color_space = \"linear\"")
        .replace("../textures/grass.png", "hard.exr")
        .replace("uv_scale = [250.0, 250.0]", "uv_scale = [25.0, 25.0]");
    let path = s.write("hard.toml", scene);
    let trace = s.out("hard.trace");
    let r = texsim(&["record", &path.display().to_string(), "-o", &trace]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    // The fixed decoder clamps ∞, 3, 65504 and negatives to the colour format and NaN to 0,
    // counting each: the compare explains every difference by them.
    let c = compare_clean(&s, &trace, "d3d11", "trilinear");
    let sat = &c["fixed_counters"]["saturations"]["sampler.color"];
    assert!(sat.as_u64().unwrap_or(0) > 0, "{}", c["fixed_counters"]);
    compare_clean(&s, &trace, "wide", "footprint");
}

#[test]
fn a_model_without_the_decoder_is_refused_with_the_fix() {
    let s = Scratch::new();
    let trace = record(&s, "bc1", "srgb");
    let img = s.out("img.png");
    // The paper's unit (texram) has no decoders.
    let r = texsim(&["replay", &trace, "-m", "texram", "-o", &img]);
    assert_ne!(r.code, Some(0));
    assert!(r.stderr.contains("bc1 sRGB"), "{}", r.stderr);
    let fix = r#"sampler.decoders=["bc1","srgb"]"#;
    assert!(r.stderr.contains(fix), "{}", r.stderr);
    assert!(!Path::new(&img).exists(), "no image from a refused replay");
    let r = texsim(&["replay", &trace, "-m", "texram", "--set", fix, "-o", &img]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    // A half-float texture needs the half decoder.
    let trace = record(&s, "rgba16f", "linear");
    let r = texsim(&["replay", &trace, "-m", "texram", "-o", &img]);
    assert_ne!(r.code, Some(0));
    assert!(
        r.stderr.contains(r#"sampler.decoders=["half"]"#),
        "{}",
        r.stderr
    );
}

#[test]
fn srgb_textures_filter_in_linear_light() {
    // The same codes stored as sRGB are decoded to linear light before filtering and written
    // to the linear (UNORM) target: the image holds linear values, darker than the codes.
    // (That the decode comes before the filter is the sampler's unit test.)
    let s = Scratch::new();
    let mean = |space: &str| {
        let t = record(&s, "rgba8", space);
        let img = s.out(&format!("{space}.png"));
        let r = texsim(&["replay", &t, "-m", "d3d11", "--no-timing", "-o", &img]);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        let im = image::open(&img).unwrap().to_rgba8();
        // The ground only (below the horizon at row 102.4).
        let rows = 110..256u32;
        let sum: u64 = rows
            .clone()
            .flat_map(|y| (0..256).map(move |x| (x, y)))
            .map(|(x, y)| im.get_pixel(x, y)[1] as u64)
            .sum();
        sum as f64 / (rows.len() * 256) as f64
    };
    let (linear, srgb) = (mean("linear"), mean("srgb"));
    // sRGB → linear maps every code but 0 and 255 below itself (code 128 → 55).
    assert!(srgb < 0.8 * linear, "srgb {srgb} vs linear {linear}");
    assert!(srgb > 0.1 * linear, "srgb {srgb} vs linear {linear}");
}

#[test]
fn scene_keys_are_checked() {
    let s = Scratch::new();
    let scene = std::fs::read_to_string(repo().join("traces/scenes/formats-plane.toml")).unwrap();
    for (from, to, says) in [
        (
            "format = \"bc1\"",
            "format = \"bc9\"",
            "unknown variant `bc9`",
        ),
        (
            "color_space = \"srgb\"",
            "color_space = \"gamma\"",
            "unknown variant `gamma`",
        ),
        ("format = \"bc1\"", "format = \"bc4\"", "no sRGB variant"),
        (
            "format = \"bc1\"",
            "format = \"rgba16f\"",
            "no sRGB variant",
        ),
    ] {
        let p = s.write("bad.toml", scene.replace(from, to));
        let r = texsim(&[
            "record",
            &p.display().to_string(),
            "-o",
            &s.out("bad.trace"),
        ]);
        assert_ne!(r.code, Some(0), "{to}");
        assert!(r.stderr.contains(says), "{to}: {}", r.stderr);
        assert!(r.stderr.contains("textures[0]"), "{to}: {}", r.stderr);
    }
}

#[test]
fn two_channel_normal_maps_rebuild_z() {
    // A normal stored as codes (150, 110, 230): bc5 keeps only x and y, so z is rebuilt as
    // √(1 − x² − y²); reading its zero blue channel as z would clamp z to 1/16.
    let spec = TextureSpec::Constant {
        size: [16, 16],
        color: [150, 110, 230, 255],
    };
    let dir = Path::new(".");
    let field = |format| {
        let t = spec.load_stored(dir, format, ColorSpace::Linear).unwrap();
        bump_field(&t, BumpKind::Normal, 1.0).unwrap()
    };
    let (rgba8, bc5) = (field(TexelFormat::Rgba8), field(TexelFormat::Bc5));
    let (a, b) = (rgba8.f[0], bc5.f[0]);
    // n = (0.176, −0.137, z): z = 0.804 stored, 0.975 rebuilt (the stored normal is not unit).
    for c in 0..2 {
        assert!(
            a[c] != 0.0 && (b[c] / a[c] - 0.804 / 0.975).abs() < 0.01,
            "{a:?} {b:?}"
        );
    }
    // An sRGB texture is no bump source.
    let t = spec
        .load_stored(dir, TexelFormat::Rgba8, ColorSpace::Srgb)
        .unwrap();
    let e = bump_field(&t, BumpKind::Normal, 1.0).unwrap_err();
    assert!(format!("{e:#}").contains("must be linear"), "{e:#}");
}

#[test]
fn sixteen_bit_height_maps_keep_their_bits() {
    // A gentle ramp, 3/65535 per texel along x: at 8 bits it is flat with a step every 86
    // texels; kept at 16 bits every texel has the same slope.
    let s = Scratch::new();
    let path = s.input.join("ramp16.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_fn(64, 64, |x, _| {
        image::Luma([30000 + 3 * x as u16])
    })
    .save(&path)
    .unwrap();
    let spec = TextureSpec::File {
        path: "ramp16.png".into(),
    };
    let tex = spec.load(&s.input).unwrap();
    assert_eq!(tex.source16.as_ref().map(|v| v[5]), Some(30015));
    let field = bump_field(&tex, BumpKind::Height, 1.0).unwrap();
    // f_u = −(h[x+1] − h[x−1])·W/2 = −(6/65535)·32 on every interior texel.
    let want = -(6.0 / 65535.0) * 32.0;
    for x in 1..63 {
        let f = field.f[(10 * 64 + x) as usize][0] as f64;
        assert!((f - want).abs() < 1e-6, "x = {x}: {f} vs {want}");
    }
    // The 16 bits are part of the texture's identity: the same codes at 8 bits hash apart.
    let path8 = s.input.join("ramp8.png");
    image::ImageBuffer::<image::Luma<u8>, _>::from_fn(64, 64, |x, _| {
        image::Luma([((30000 + 3 * x) as f64 / 257.0).round() as u8])
    })
    .save(&path8)
    .unwrap();
    let tex8 = TextureSpec::File {
        path: "ramp8.png".into(),
    }
    .load(&s.input)
    .unwrap();
    assert_eq!(tex8.levels[0].texels, tex.levels[0].texels);
    assert_ne!(tex8.content_hash(), tex.content_hash());
    assert!(tex8.source16.is_none());
    // Stored as R16 the texture itself keeps the 16 bits (the sampler reads them), and a
    // height bump map reads them too: the same slopes.
    let r16 = spec
        .load_stored(&s.input, TexelFormat::R16, ColorSpace::Linear)
        .unwrap();
    assert_eq!(r16.levels[0].wide.as_ref().unwrap().codes[5][0], 30015);
    let f16 = bump_field(&r16, BumpKind::Height, 1.0).unwrap();
    for x in 1..63 {
        let f = f16.f[(10 * 64 + x) as usize][0] as f64;
        assert!((f - want).abs() < 1e-6, "r16 x = {x}: {f} vs {want}");
    }
}

/// A 64×64 DDS file of `format` with one level of pseudo-random blocks (every BC7 mode), as an
/// external encoder might write it.
fn write_dds(path: &Path, format: ddsfile::DxgiFormat, block_bytes: usize) -> Vec<u8> {
    let mut dds = ddsfile::Dds::new_dxgi(ddsfile::NewDxgiParams {
        height: 64,
        width: 64,
        depth: None,
        format,
        mipmap_levels: Some(1),
        array_layers: None,
        caps2: None,
        is_cubemap: false,
        resource_dimension: ddsfile::D3D10ResourceDimension::Texture2D,
        alpha_mode: ddsfile::AlphaMode::Straight,
    })
    .unwrap();
    let mut x = 0x1234_5678_9abc_def1u64;
    let data: Vec<u8> = (0..16 * 16 * block_bytes)
        .map(|i| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            // Byte 0 of each block: a mode bit in 0..8, never zero.
            if i % block_bytes == 0 {
                (x as u8) | (1 << (x % 8))
            } else {
                x as u8
            }
        })
        .collect();
    dds.get_mut_data(0).unwrap().copy_from_slice(&data);
    let mut f = std::fs::File::create(path).unwrap();
    dds.write(&mut f).unwrap();
    data
}

#[test]
fn dds_files_keep_their_own_blocks_and_format() {
    let s = Scratch::new();
    let data = write_dds(
        &s.input.join("t.dds"),
        ddsfile::DxgiFormat::BC7_UNorm_sRGB,
        16,
    );
    let tex = TextureSpec::File {
        path: "t.dds".into(),
    }
    .load(&s.input)
    .unwrap();
    // The file's format and colour space, its blocks decoded as they are (not re-encoded), and
    // the missing levels made from level 0.
    assert_eq!(tex.format, TexelFormat::Bc7);
    assert_eq!(tex.color_space(), ColorSpace::Srgb);
    assert_eq!(tex.levels.len(), 7);
    let block5 = texsim_models::bc7::decode(&data[5 * 16..6 * 16]);
    for i in 0..16u32 {
        assert_eq!(tex.levels[0].texel(20 + i % 4, i / 4), block5[i as usize]);
    }
    // Recorded, the trace names the file's format; replayed and compared clean.
    let scene = std::fs::read_to_string(repo().join("traces/scenes/formats-plane.toml")).unwrap();
    let scene = scene
        .replace("format = \"bc1\"\n", "")
        .replace("color_space = \"srgb\"\n", "")
        .replace("../textures/grass.png", "t.dds");
    let path = s.write("dds.toml", scene.clone());
    let trace = s.out("dds.trace");
    let r = texsim(&["record", &path.display().to_string(), "-o", &trace]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let info = texsim(&["trace", "info", &trace]);
    assert!(info.stdout.contains("bc7 sRGB"), "{}", info.stdout);
    compare_clean(&s, &trace, "d3d11", "footprint");
    // A scene that asks for another format is refused, and so is a truncated file.
    let bad = s.write(
        "bad.toml",
        scene.replace("path = \"t.dds\"", "path = \"t.dds\"\nformat = \"bc1\""),
    );
    let r = texsim(&[
        "record",
        &bad.display().to_string(),
        "-o",
        &s.out("bad.trace"),
    ]);
    assert_ne!(r.code, Some(0));
    assert!(r.stderr.contains("holds bc7 sRGB texels"), "{}", r.stderr);
    let bytes = std::fs::read(s.input.join("t.dds")).unwrap();
    std::fs::write(s.input.join("t.dds"), &bytes[..bytes.len() - 100]).unwrap();
    let r = texsim(&[
        "record",
        &path.display().to_string(),
        "-o",
        &s.out("short.trace"),
    ]);
    assert_ne!(r.code, Some(0));
    assert!(r.stderr.contains("t.dds"), "{}", r.stderr);
}

/// A minimal KTX2 file (no key-value data, an empty data format descriptor) of one level.
fn write_ktx2(path: &Path, vk_format: u32, width: u32, height: u32, data: &[u8]) {
    let mut f = Vec::new();
    f.extend_from_slice(&[
        0xAB, b'K', b'T', b'X', b' ', b'2', b'0', 0xBB, b'\r', b'\n', 0x1A, b'\n',
    ]);
    for v in [vk_format, 1, width, height, 0, 0, 1, 1, 0] {
        f.extend_from_slice(&v.to_le_bytes());
    }
    let level_index = 80u64;
    let dfd = level_index + 24;
    let data_at = dfd + 4;
    // dfdByteOffset, dfdByteLength, kvdByteOffset, kvdByteLength, sgdByteOffset, sgdByteLength.
    f.extend_from_slice(&(dfd as u32).to_le_bytes());
    f.extend_from_slice(&4u32.to_le_bytes());
    f.extend_from_slice(&0u32.to_le_bytes());
    f.extend_from_slice(&0u32.to_le_bytes());
    f.extend_from_slice(&0u64.to_le_bytes());
    f.extend_from_slice(&0u64.to_le_bytes());
    for v in [data_at, data.len() as u64, data.len() as u64] {
        f.extend_from_slice(&v.to_le_bytes());
    }
    f.extend_from_slice(&4u32.to_le_bytes());
    f.extend_from_slice(data);
    std::fs::write(path, f).unwrap();
}

#[test]
fn ktx2_files_keep_their_own_texels() {
    // R16G16B16A16_SFLOAT (VkFormat 97), 8×8: halves with values above 1 and a denormal.
    let s = Scratch::new();
    let halves = [0x3c00u16, 0x4200, 0x0001, 0x3800]; // 1, 3, 2^−24, 0.5
    let data: Vec<u8> = (0..64)
        .flat_map(|i| {
            let h = halves[i % 4];
            [h, h, h, 0x3c00].into_iter().flat_map(|x| x.to_le_bytes())
        })
        .collect();
    write_ktx2(&s.input.join("t.ktx2"), 97, 8, 8, &data);
    let tex = TextureSpec::File {
        path: "t.ktx2".into(),
    }
    .load(&s.input)
    .unwrap();
    assert_eq!(tex.format, TexelFormat::Rgba16f);
    assert_eq!(tex.levels.len(), 4);
    let codes = &tex.levels[0].wide.as_ref().unwrap().codes;
    assert_eq!(codes[1], [0x4200, 0x4200, 0x4200, 0x3c00]);
    assert_eq!(tex.levels[0].texel_f64(1, 0)[0], 3.0 * 255.0);
    // A BC7 sRGB file (VkFormat 146) of the DDS test's random blocks decodes as they are.
    let blocks = write_dds(
        &s.input.join("unused.dds"),
        ddsfile::DxgiFormat::BC7_UNorm,
        16,
    );
    write_ktx2(&s.input.join("b.ktx2"), 146, 64, 64, &blocks);
    let tex = TextureSpec::File {
        path: "b.ktx2".into(),
    }
    .load(&s.input)
    .unwrap();
    assert_eq!(
        (tex.format, tex.color_space()),
        (TexelFormat::Bc7, ColorSpace::Srgb)
    );
    let block0 = texsim_models::bc7::decode(&blocks[..16]);
    assert_eq!(tex.levels[0].texel(3, 3), block0[15]);
    // A format texsim lacks (ETC2, 147) is refused with what it has.
    write_ktx2(&s.input.join("e.ktx2"), 147, 4, 4, &[0; 8]);
    let e = TextureSpec::File {
        path: "e.ktx2".into(),
    }
    .load(&s.input)
    .unwrap_err();
    assert!(
        format!("{e:#}").contains("not a texel format texsim has"),
        "{e:#}"
    );
}

#[test]
fn float_slope_maps_are_bump_sources() {
    // An EXR of precalculated slopes (signed, beyond 1) stored as RGBA16F: the bump map's
    // offset vectors are the stored halves times the strength, with no differencing.
    let s = Scratch::new();
    image::ImageBuffer::<image::Rgba<f32>, _>::from_fn(8, 8, |x, y| {
        image::Rgba([x as f32 * 0.375 - 1.0, 2.5 - y as f32, 0.0, 1.0])
    })
    .save(s.input.join("slopes.exr"))
    .unwrap();
    let tex = TextureSpec::File {
        path: "slopes.exr".into(),
    }
    .load_stored(&s.input, TexelFormat::Rgba16f, ColorSpace::Linear)
    .unwrap();
    let field = bump_field(&tex, BumpKind::Slope, 2.0).unwrap();
    for (x, y) in [(0u32, 0u32), (3, 5), (7, 7)] {
        let f = field.f[(y * 8 + x) as usize];
        // Every value here is exact in binary16.
        assert_eq!(f[0], 2.0 * (x as f32 * 0.375 - 1.0), "({x}, {y})");
        assert_eq!(f[1], 2.0 * (2.5 - y as f32), "({x}, {y})");
    }
}

#[test]
fn trace_info_names_the_bump_maps_and_the_environment() {
    let trace = repo().join("traces/gltf-cube.trace");
    let info = texsim(&["trace", "info", &trace.display().to_string()]);
    assert_eq!(info.code, Some(0), "{}", info.stderr);
    // The committed glTF scene: a BC7 sRGB base colour, a BC5 glTF normal map, a cube sky.
    assert!(info.stdout.contains("bc7 sRGB"), "{}", info.stdout);
    assert!(
        info.stdout.contains("texture 2 normal-green-up strength 1"),
        "{}",
        info.stdout
    );
    assert!(
        info.stdout
            .contains("environment:  cube from 512×256 (built-in \"env/sunset.exr\")"),
        "{}",
        info.stdout
    );
}
