//! Bumps that stay rough (issue 4): the effect stages on the committed moon-lake, zebra, cylinder
//! and earth traces: every mismatch explained at every preset, the roughness pyramid's gain
//! against the supersampled truth, what each roughness format costs, and the effect stages
//! staying out of scenes that do not use them.

use texsim::commands::compare::compare;
use texsim::commands::replay::{replay, replay_mode, Mode};
use texsim::quality::radiance_quality;
use texsim::replay::{with_filter, TraceJob};
use texsim::scene::Scene;
use texsim::truth::{render_truth, TruthOptions};
use texsim_models::config::{preset, FilterKind, ModelConfig, PRESETS};

fn model(name: &str, kind: FilterKind, roughness: &str) -> ModelConfig {
    let m = with_filter(preset(name).unwrap(), kind, Some(16)).unwrap();
    m.with_overrides(&[format!("effects.roughness_mode=\"{roughness}\"")])
        .unwrap()
}

#[test]
fn every_effect_mismatch_is_explained_at_every_preset() {
    for scene in ["moon-lake", "zebra", "cylinder", "earth"] {
        let j = crate::common::job(scene);
        for (name, _) in PRESETS {
            let m = model(name, FilterKind::Footprint, "aniso");
            let r = compare(&j, &m).unwrap().report;
            assert!(
                r.all_explained(),
                "{scene} {}: {:?}",
                m.name,
                r.unexplained_examples
            );
            // Every effect stage was compared.
            for sig in [
                "frame.normal",
                "bump.k",
                "shade.reflect",
                "env.uv",
                "env.color",
                "shade.radiance",
            ] {
                let s = r
                    .signal(sig)
                    .unwrap_or_else(|| panic!("{scene} {name}: no {sig}"));
                assert!(
                    s.values > 0 && s.local.within_bound > 0,
                    "{scene} {name} {sig}"
                );
            }
        }
    }
}

#[test]
fn other_filters_and_formats_are_explained_too() {
    let j = crate::common::job("zebra");
    for kind in [FilterKind::Trilinear, FilterKind::Ext] {
        for rough in ["off", "iso", "aniso"] {
            let m = model("vulkan-core", kind, rough);
            let r = compare(&j, &m).unwrap().report;
            assert!(
                r.all_explained(),
                "{}: {:?}",
                m.name,
                r.unexplained_examples
            );
        }
    }
}

/// The truth of a built-in scene, rendered once for all the tests here, with the footprint grid
/// alone (`tolerance = 0`): these tests rank models against the truth, which the refined truth's
/// extra samples (about 8× the time on these scenes) do not change; the refinement itself is
/// tested in `truth.rs`.
fn scene_truth(scene: &str) -> std::sync::Arc<Vec<[f64; 4]>> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    type Truths = HashMap<String, Arc<Vec<[f64; 4]>>>;
    static CACHE: OnceLock<Mutex<Truths>> = OnceLock::new();
    let mut cache = CACHE.get_or_init(Default::default).lock().unwrap();
    cache
        .entry(scene.to_string())
        .or_insert_with(|| {
            let path = crate::common::repo().join(format!("traces/scenes/{scene}.toml"));
            let s = Scene::load(&path).unwrap();
            let textures = s.load_textures().unwrap();
            let opts = TruthOptions {
                tolerance: 0.0,
                ..TruthOptions::default()
            };
            Arc::new(render_truth(&s, &textures, &opts).unwrap().rgba)
        })
        .clone()
}

/// (far-half PSNR in dB, energy ratio) of one replay against the truth.
fn far_half(j: &TraceJob, truth: &[[f64; 4]], kind: FilterKind, rough: &str) -> (f64, f64) {
    let (frame, stats) = replay(j, &model("d3d11", kind, rough), false).unwrap();
    let hdr = stats.hdr.expect("shaded scenes keep their radiance");
    let r = radiance_quality(frame.width, &hdr, truth, &frame.covered);
    (r.far_half.psnr_db, r.far_energy_ratio)
}

#[test]
fn anisotropic_roughness_keeps_the_far_field_rough() {
    // The result, on both scenes: anisotropic roughness with footprint assembly beats
    // roughness off by ≥ 10 dB in the far half and keeps the energy within 10%; isotropic lies
    // between them.
    for scene in ["moon-lake", "zebra"] {
        let truth = scene_truth(scene);
        let j = crate::common::job(scene);
        let (off, off_e) = far_half(&j, &truth, FilterKind::Footprint, "off");
        let (iso, _) = far_half(&j, &truth, FilterKind::Footprint, "iso");
        let (aniso, aniso_e) = far_half(&j, &truth, FilterKind::Footprint, "aniso");
        eprintln!("{scene}: off {off:.2} dB ({off_e:.3}), iso {iso:.2} dB, aniso {aniso:.2} dB ({aniso_e:.3})");
        assert!(aniso >= off + 10.0, "{scene}: aniso {aniso} vs off {off}");
        assert!(
            (aniso_e - 1.0).abs() <= 0.1,
            "{scene}: energy ratio {aniso_e}"
        );
        assert!(iso > off, "{scene}: iso {iso} vs off {off}");
        // Footprint assembly for the bump and roughness fetch beats trilinear selection.
        let (tri, _) = far_half(&j, &truth, FilterKind::Trilinear, "aniso");
        assert!(aniso > tri, "{scene}: footprint {aniso} vs trilinear {tri}");
    }
}

#[test]
fn the_fixed_model_tracks_its_float_reference() {
    let j = crate::common::job("moon-lake");
    let m = model("d3d11", FilterKind::Footprint, "aniso");
    let (f, fs) = replay(&j, &m, false).unwrap();
    let (_, rs) = replay(&j, &m, true).unwrap();
    let q = radiance_quality(f.width, &fs.hdr.unwrap(), &rs.hdr.unwrap(), &f.covered);
    // Measured 45.2 dB (radiance 1 as the peak; the moon's glints reach 7): selection flips at
    // the glints dominate; the energy is the same to 1e−3.
    assert!(
        q.whole.psnr_db > 40.0,
        "fixed vs float {} dB",
        q.whole.psnr_db
    );
    assert!((q.far_energy_ratio - 1.0).abs() < 1e-3);
}

#[test]
fn roughness_formats_cost_bytes_and_cycles() {
    let j = crate::common::job("moon-lake");
    let mut last = (0u32, 0u64);
    for rough in ["off", "iso", "aniso"] {
        let (_, s) = replay_mode(
            &j,
            &model("d3d11", FilterKind::Footprint, rough),
            Mode::Timed,
        )
        .unwrap();
        let bytes = s.counters.effects.bump_texel_bytes.0;
        let mem = s.timing.unwrap().memory.bytes;
        assert!(
            bytes > last.0 && mem > last.1,
            "{rough}: {bytes} B/texel, {mem} B of memory"
        );
        last = (bytes, mem);
    }
}

#[test]
fn a_diffuse_scene_runs_no_effect_stage() {
    let j = crate::common::job("checker-plane");
    let (_, s) = replay_mode(&j, &preset("d3d11").unwrap(), Mode::Timed).unwrap();
    assert!(s.counters.effects.is_empty());
    assert!(s.hdr.is_none());
    let json = serde_json::to_value(&s).unwrap();
    assert!(
        json["counters"].get("effects").is_none(),
        "{}",
        json["counters"]
    );
    // And a shaded one lists them.
    let (_, s) = replay_mode(
        &crate::common::job("moon-lake"),
        &preset("d3d11").unwrap(),
        Mode::Timed,
    )
    .unwrap();
    let json = serde_json::to_value(&s).unwrap();
    assert!(
        json["counters"]["effects"]["bump"]["texel_reads"]
            .as_u64()
            .unwrap()
            > 0
    );
}

#[test]
fn effects_are_deterministic_across_thread_counts() {
    let j = crate::common::job("zebra");
    let m = model("d3d11", FilterKind::Footprint, "aniso");
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| replay(&j, &m, false).unwrap())
    };
    let (a, sa) = run(1);
    let (b, sb) = run(3);
    assert_eq!(a.rgba, b.rgba);
    assert_eq!(sa.counters, sb.counters);
    assert_eq!(sa.hdr, sb.hdr);
}

#[test]
fn main_direction_frames_fall_back_at_the_poles_and_count_it() {
    // Earth's frame: with a pole threshold of sin² < 0.01 the fragments around the visible
    // north pole fall back (hard case 18 in the pipeline), and the image stays finite.
    let j = crate::common::job("earth");
    let m = preset("d3d11")
        .unwrap()
        .with_overrides(&["effects.pole_threshold_raw=10995116277".into()])
        .unwrap();
    let (_, s) = replay(&j, &m, false).unwrap();
    let e = &s.counters.effects;
    assert!(
        e.frame_fallbacks > 0 && e.frame_fallbacks < e.frames / 10,
        "{e:?}"
    );
    assert!(s.hdr.unwrap().iter().flatten().all(|x| x.is_finite()));
    let r = compare(&j, &m).unwrap().report;
    assert!(r.all_explained(), "{:?}", r.unexplained_examples);
}

#[test]
fn bump_fields_from_height_and_normal_maps() {
    use texsim::trace::BumpKind;
    use texsim_models::texture::Texture;
    // A tangent-space normal map encoding n = (0.6, 0, 0.8): f = strength·(n_x, n_y)/n_z.
    let c = |x: f64| ((x + 1.0) / 2.0 * 255.0).round() as u8;
    let t = Texture::from_rgba8(4, 4, vec![[c(0.6), c(0.0), c(0.8), 255]; 16]).unwrap();
    let f = texsim::scene::bump_field(&t, BumpKind::Normal, 2.0).unwrap();
    let n = |v: u8| 2.0 * v as f64 / 255.0 - 1.0;
    let want = [2.0 * n(c(0.6)) / n(c(0.8)), 2.0 * n(c(0.0)) / n(c(0.8))];
    for v in &f.f {
        assert!((v[0] as f64 - want[0]).abs() < 1e-6 && (v[1] as f64 - want[1]).abs() < 1e-6);
    }
    assert!((want[0] - 1.5).abs() < 0.02);
    // A height ramp along u of one level per texel: ∂h/∂u = W/255 per unit of u, f = −strength·that
    // (central differences; the wrap at the edge sees the jump back).
    let w = 16u32;
    let ramp: Vec<[u8; 4]> = (0..w * w).map(|i| [(i % w) as u8, 0, 0, 255]).collect();
    let t = Texture::from_rgba8(w, w, ramp).unwrap();
    let f = texsim::scene::bump_field(&t, BumpKind::Height, 0.5).unwrap();
    let inner = f.f[(3 * w + 7) as usize];
    assert!((inner[0] as f64 + 0.5 * w as f64 / 255.0).abs() < 1e-6 && inner[1] == 0.0);
    // Non-power-of-two textures are refused.
    let odd = Texture::from_rgba8(3, 4, vec![[0; 4]; 12]).unwrap();
    assert!(texsim::scene::bump_field(&odd, BumpKind::Height, 1.0).is_err());
}

/// A trace's materials without their bump maps (the same geometry, lighting and environment).
fn unbumped(name: &str) -> TraceJob {
    let mut j = crate::common::job(name);
    for m in &mut j.scene.materials {
        if let Some(sh) = m.shading.as_mut() {
            sh.bump = None;
        }
    }
    j
}

#[test]
fn a_material_without_a_bump_map_runs_no_frame_bump_or_roughness_stage() {
    let m = model("d3d11", FilterKind::Footprint, "aniso");
    let (bumped_img, bumped) =
        replay_mode(&crate::common::job("moon-lake"), &m, Mode::Timed).unwrap();
    let j = unbumped("moon-lake");
    let (img, s) = replay_mode(&j, &m, Mode::Timed).unwrap();
    let e = &s.counters.effects;
    // Shading and the environment ran; no tangent frame, no bump read.
    assert_eq!(e.fragments, bumped.counters.effects.fragments);
    assert_eq!((e.frames, e.bump.texel_reads, e.bump.probes), (0, 0, 0));
    assert!(e.env.texel_reads > 0);
    // The stats list only those stages.
    let json = serde_json::to_value(&s).unwrap();
    let fx = &json["counters"]["effects"];
    for absent in ["frames", "frame_fallbacks", "bump", "bump_texel_bytes"] {
        assert!(fx.get(absent).is_none(), "{absent} in {fx}");
    }
    assert!(fx["env"]["texel_reads"].as_u64().unwrap() > 0, "{fx}");
    // No cycles and no memory traffic for the stages that are not there.
    let (t, tb) = (s.timing.unwrap(), bumped.timing.unwrap());
    assert!(t.memory.bytes < tb.memory.bytes && t.total_cycles < tb.total_cycles);
    // A flat mirror: not the bumped image, and not the unlit texture either.
    assert_ne!(img.rgba, bumped_img.rgba);
    let mut diffuse = crate::common::job("moon-lake");
    for m in &mut diffuse.scene.materials {
        m.shading = None;
    }
    let (plain, _) = replay_mode(&diffuse, &m, Mode::Fixed).unwrap();
    assert_ne!(img.rgba, plain.rgba);
    // The functional mode gives the same image, and its float reference is compared stage by
    // stage with every mismatch explained; the bump stages are absent from the compare too.
    let (functional, _) = replay_mode(&j, &m, Mode::Fixed).unwrap();
    assert_eq!(functional.rgba, img.rgba);
    for kind in [FilterKind::Trilinear, FilterKind::Footprint] {
        let r = compare(&j, &model("d3d11", kind, "aniso")).unwrap().report;
        assert!(r.all_explained(), "{kind:?}: {:?}", r.unexplained_examples);
        for sig in [
            "frame.normal",
            "shade.reflect",
            "env.uv",
            "env.color",
            "shade.radiance",
        ] {
            assert!(
                r.signal(sig).is_some_and(|x| x.values > 0),
                "{kind:?}: no {sig}"
            );
        }
        for sig in ["frame.tangent", "bump.f", "bump.k"] {
            assert!(
                r.signal(sig).is_none_or(|x| x.values == 0),
                "{kind:?}: {sig}"
            );
        }
    }
}

#[test]
fn an_unbumped_highlight_and_a_lit_only_chain_are_explained() {
    // Earth has a light and a highlight: without its bump map the chain keeps the highlight
    // (K = 0, the fallback frame); without the environment too it is lit only.
    let m = model("d3d11", FilterKind::Footprint, "aniso");
    let mut j = unbumped("earth");
    let r = compare(&j, &m).unwrap().report;
    assert!(r.all_explained(), "{:?}", r.unexplained_examples);
    assert!(r.signal("shade.highlight").is_some_and(|x| x.values > 0));
    // A clone of a replayed scene starts without its maps, so it may be changed.
    let mut scene = j.scene.clone();
    scene.environment = None;
    j.scene = scene;
    let r = compare(&j, &m).unwrap().report;
    assert!(r.all_explained(), "{:?}", r.unexplained_examples);
    let (_, s) = replay_mode(&j, &m, Mode::Fixed).unwrap();
    let e = &s.counters.effects;
    assert!(e.fragments > 0);
    assert_eq!((e.frames, e.bump.probes, e.env.probes), (0, 0, 0));
}

#[test]
fn a_scene_without_an_environment_map_runs_no_environment_stage() {
    let m = model("d3d11", FilterKind::Footprint, "iso");
    let mut j = crate::common::job("zebra");
    j.scene.environment = None;
    let (_, s) = replay_mode(&j, &m, Mode::Timed).unwrap();
    let e = &s.counters.effects;
    assert!(e.fragments > 0 && e.bump.texel_reads > 0);
    assert_eq!((e.env.probes, e.env.texel_reads), (0, 0));
    let json = serde_json::to_value(&s).unwrap();
    let fx = &json["counters"]["effects"];
    assert!(
        fx.get("env").is_none() && fx.get("env_texel_bytes").is_none(),
        "{fx}"
    );
    let r = compare(&j, &m).unwrap().report;
    assert!(r.all_explained(), "{:?}", r.unexplained_examples);
    assert!(r.signal("env.color").is_none_or(|x| x.values == 0));
}

/// The hardware-style unit options (`effects.normalize`, `effects.divide`,
/// `effects.fetch_weight_bits`, `effects.env_encoding`), each alone and all together at their
/// coarsest tested settings.
const UNIT_OPTIONS: &[&[&str]] = &[
    &["effects.normalize.method=rsqrt"],
    &[
        "effects.normalize.method=rsqrt",
        "effects.normalize.lut_bits=4",
        "effects.normalize.newton_steps=0",
        "effects.normalize.work_frac_bits=16",
    ],
    &["effects.divide.method=reciprocal"],
    &[
        "effects.divide.method=reciprocal",
        "effects.divide.lut_bits=5",
        "effects.divide.newton_steps=0",
        "effects.divide.work_frac_bits=16",
    ],
    &["effects.fetch_weight_bits=4"],
    &["effects.env_encoding=rgb9e5"],
    &["effects.env_encoding=fp16"],
];

/// Every option of the coarse set at once.
const ALL_COARSE: &[&str] = &[
    "effects.normalize.method=rsqrt",
    "effects.normalize.lut_bits=4",
    "effects.normalize.newton_steps=0",
    "effects.normalize.work_frac_bits=16",
    "effects.divide.method=reciprocal",
    "effects.divide.lut_bits=5",
    "effects.divide.newton_steps=0",
    "effects.divide.work_frac_bits=16",
    "effects.fetch_weight_bits=4",
    "effects.env_encoding=rgb9e5",
];

fn with_units(m: &ModelConfig, opts: &[&str]) -> ModelConfig {
    let opts: Vec<String> = opts.iter().map(|s| s.to_string()).collect();
    m.with_overrides(&opts).unwrap()
}

/// Zero unexplained mismatches on each of `scenes`: for `all` options together at every preset
/// (filter `all_kind`, anisotropic roughness), and for each of `each` alone at d3d11 with
/// footprint and anisotropic roughness and with trilinear and isotropic roughness.
fn assert_options_explained(scenes: &[&str], all: &[&str], all_kind: FilterKind, each: &[&[&str]]) {
    for scene in scenes {
        let j = crate::common::job(scene);
        for (name, _) in PRESETS {
            let m = with_units(&model(name, all_kind, "aniso"), all);
            let r = compare(&j, &m).unwrap().report;
            assert!(
                r.all_explained(),
                "{scene} {name} all options: {:?}",
                r.unexplained_examples
            );
        }
        for opts in each {
            for (kind, rough) in [
                (FilterKind::Footprint, "aniso"),
                (FilterKind::Trilinear, "iso"),
            ] {
                let m = with_units(&model("d3d11", kind, rough), opts);
                let r = compare(&j, &m).unwrap().report;
                assert!(
                    r.all_explained(),
                    "{scene} {opts:?} {kind:?} {rough}: {:?}",
                    r.unexplained_examples
                );
            }
        }
    }
}

/// The approximate units' errors are covered by the stages' local bounds: zero unexplained
/// mismatches for every option on moon-lake (bumps, the environment) and earth (main-direction
/// frames at the poles, the highlight), all options together at every preset.
#[test]
fn every_unit_option_is_explained() {
    assert_options_explained(
        &["moon-lake", "earth"],
        ALL_COARSE,
        FilterKind::Footprint,
        UNIT_OPTIONS,
    );
}

/// Each option changes the image (a narrower unit is not free), stays close to the exact unit's
/// image, and the stored environment formats cost what they say in bytes per texel.
#[test]
fn unit_options_change_the_image_and_the_texel_bytes() {
    let j = crate::common::job("moon-lake");
    let base = model("d3d11", FilterKind::Footprint, "aniso");
    let (exact, es) = replay_mode(&j, &base, Mode::Fixed).unwrap();
    assert_eq!(es.counters.effects.env_texel_bytes.0, 8);
    for (opts, bytes) in [
        (&["effects.normalize.method=rsqrt"][..], 8),
        (&["effects.divide.method=reciprocal"][..], 8),
        (&["effects.fetch_weight_bits=4"][..], 8),
        (&["effects.env_encoding=rgb9e5"][..], 4),
        (&["effects.env_encoding=fp16"][..], 6),
    ] {
        let (f, s) = replay_mode(&j, &with_units(&base, opts), Mode::Fixed).unwrap();
        assert_eq!(s.counters.effects.env_texel_bytes.0, bytes, "{opts:?}");
        let differ = f
            .rgba
            .iter()
            .zip(&exact.rgba)
            .filter(|(a, b)| a != b)
            .count();
        let biggest = f
            .rgba
            .iter()
            .zip(&exact.rgba)
            .flat_map(|(a, b)| (0..3).map(move |c| a[c].abs_diff(b[c])))
            .max()
            .unwrap();
        eprintln!("{opts:?}: {differ} pixels differ, largest {biggest} levels");
        assert!(differ > 0, "{opts:?} changed nothing");
        assert!(
            differ * 4 < f.rgba.len(),
            "{opts:?}: {differ} pixels differ"
        );
    }
    // The default keys are the exact units: the same image as a model that names them.
    let named = with_units(
        &base,
        &[
            "effects.normalize.method=exact",
            "effects.divide.method=exact",
            "effects.fetch_weight_bits=18",
            "effects.env_encoding=fixed",
        ],
    );
    assert_eq!(replay_mode(&j, &named, Mode::Fixed).unwrap().0, exact);
}

#[test]
fn bad_unit_keys_are_refused_by_name() {
    let m = preset("d3d11").unwrap();
    for (set, key) in [
        (
            "effects.normalize.lut_bits=13",
            "effects.normalize.lut_bits",
        ),
        (
            "effects.normalize.newton_steps=9",
            "effects.normalize.newton_steps",
        ),
        (
            "effects.divide.work_frac_bits=3",
            "effects.divide.work_frac_bits",
        ),
        ("effects.fetch_weight_bits=0", "effects.fetch_weight_bits"),
        ("effects.fetch_weight_bits=20", "effects.fetch_weight_bits"),
    ] {
        match m.with_overrides(&[set.to_string()]) {
            Err(texsim_models::config::ConfigError::Invalid { key: k, .. }) => {
                assert_eq!(k, key, "{set}")
            }
            other => panic!("{set}: {other:?}"),
        }
    }
    for set in [
        "effects.normalize.method=newton",
        "effects.env_encoding=rgbe8",
    ] {
        assert!(m.with_overrides(&[set.to_string()]).is_err(), "{set}");
    }
}

/// Issue 18: the environment lookup's own filter kind and probe cap, the footprint's source and
/// a real cone scale. Each alone, and all together.
const ENV_OPTIONS: &[&[&str]] = &[
    &["effects.env_filter=footprint"],
    &["effects.env_filter=ext", "effects.env_max_probes=8"],
    &["effects.env_filter=trilinear"],
    &["effects.env_max_probes=32"],
    &["effects.env_footprint=cone"],
    &["effects.env_footprint=pixel"],
    &["effects.cone_scale=7.5"],
    &[
        "effects.cone_scale=6.3125",
        "effects.cone_scale_frac_bits=4",
    ],
    &["effects.env_weights=gauss"],
    &[
        "effects.env_weights=gauss",
        "effects.env_weight_bits=4",
        "effects.env_lobe_sigma=0.25",
    ],
    &["effects.env_lobe=mixture"],
    &[
        "effects.env_lobe=mixture",
        "effects.env_mixture_lookups=16",
        "effects.env_footprint=cone",
        "effects.cone_scale=8.5",
    ],
];
const ENV_ALL: &[&str] = &[
    "effects.env_filter=footprint",
    "effects.env_max_probes=32",
    "effects.env_footprint=cone",
    "effects.cone_scale=9.75",
    "effects.env_weights=gauss",
    "effects.env_lobe_sigma=1.5",
    "effects.env_lobe=mixture",
    "effects.env_mixture_lookups=4",
];

/// The fixed model against its float twin: zero unexplained mismatches for every new option
/// (moon-lake: bumps and the environment; trilinear colour with isotropic roughness, footprint
/// with anisotropic), and all of them together at every preset.
#[test]
fn every_environment_option_is_explained() {
    assert_options_explained(&["moon-lake"], ENV_ALL, FilterKind::Trilinear, ENV_OPTIONS);
}

/// The defaults are today's behaviour: a model that names them (the colour filter's kind and
/// cap, the sum, the scale 8 at any fraction bits) gives the same image; each option changes it.
#[test]
fn environment_options_default_to_todays_bits_and_each_changes_the_image() {
    let j = crate::common::job("moon-lake");
    for kind in [FilterKind::Footprint, FilterKind::Trilinear] {
        let base = model("d3d11", kind, "aniso");
        let (img, _) = replay_mode(&j, &base, Mode::Fixed).unwrap();
        for named in [
            &["effects.env_filter=colour", "effects.env_max_probes=16"][..],
            &["effects.env_footprint=sum", "effects.cone_scale=8"][..],
            &["effects.cone_scale=8.0", "effects.cone_scale_frac_bits=0"][..],
            &["effects.cone_scale_frac_bits=8"][..],
            // The lobe table's keys are inactive with equal weights.
            &[
                "effects.env_weights=box",
                "effects.env_weight_bits=16",
                "effects.env_lobe_sigma=2",
            ][..],
            // The mixture's lookup count is inactive with the single lobe.
            &["effects.env_lobe=single", "effects.env_mixture_lookups=16"][..],
        ] {
            let (f, _) = replay_mode(&j, &with_units(&base, named), Mode::Fixed).unwrap();
            assert_eq!(f, img, "{kind:?} {named:?}");
        }
        for opts in ENV_OPTIONS {
            // Naming the colour filter's own kind (and cap) is the default path.
            let own = match kind {
                FilterKind::Footprint => "effects.env_filter=footprint",
                _ => "effects.env_filter=trilinear",
            };
            let (f, _) = replay_mode(&j, &with_units(&base, opts), Mode::Fixed).unwrap();
            let same = f.rgba == img.rgba;
            // A probe cap alone, or probe weights alone, change nothing for a trilinear
            // environment (one probe).
            // The mixture of a one-probe bump footprint (trilinear colour) is one group: the
            // single lobe, bit for bit.
            let cap_only = kind == FilterKind::Trilinear
                && (opts == &["effects.env_max_probes=32"]
                    || opts[0] == "effects.env_weights=gauss"
                    || opts == &["effects.env_lobe=mixture"]);
            assert_eq!(
                same,
                opts == &[own] || cap_only,
                "{kind:?} {opts:?}: same image {same}"
            );
        }
    }
}

#[test]
fn bad_environment_keys_are_refused_by_name() {
    let m = preset("d3d11").unwrap();
    let fp = with_filter(preset("d3d11").unwrap(), FilterKind::Footprint, Some(16)).unwrap();
    for (model, set, key) in [
        (&m, &["effects.cone_scale=7.3"][..], "effects.cone_scale"),
        (&m, &["effects.cone_scale=-1"][..], "effects.cone_scale"),
        (&m, &["effects.cone_scale=65"][..], "effects.cone_scale"),
        (
            &m,
            &["effects.cone_scale=7.5", "effects.cone_scale_frac_bits=0"][..],
            "effects.cone_scale",
        ),
        (
            &m,
            &["effects.cone_scale_frac_bits=9"][..],
            "effects.cone_scale_frac_bits",
        ),
        (
            &m,
            &["effects.env_max_probes=65"][..],
            "effects.env_max_probes",
        ),
        (
            &m,
            &["effects.env_filter=footprint", "effects.env_max_probes=12"][..],
            "effects.env_max_probes",
        ),
        (
            &m,
            &["effects.env_weight_bits=1"][..],
            "effects.env_weight_bits",
        ),
        (
            &m,
            &["effects.env_weight_bits=17"][..],
            "effects.env_weight_bits",
        ),
        (
            &m,
            &["effects.env_lobe_sigma=0"][..],
            "effects.env_lobe_sigma",
        ),
        (
            &m,
            &["effects.env_lobe_sigma=5"][..],
            "effects.env_lobe_sigma",
        ),
        (
            &m,
            &["effects.env_mixture_lookups=3"][..],
            "effects.env_mixture_lookups",
        ),
        (
            &m,
            &["effects.env_mixture_lookups=0"][..],
            "effects.env_mixture_lookups",
        ),
        (
            &m,
            &["effects.env_mixture_lookups=32"][..],
            "effects.env_mixture_lookups",
        ),
        // The colour filter's kind (footprint) with a cap that is no power of two.
        (
            &fp,
            &["effects.env_max_probes=12"][..],
            "effects.env_max_probes",
        ),
    ] {
        let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        match model.with_overrides(&set) {
            Err(texsim_models::config::ConfigError::Invalid { key: k, .. }) => {
                assert_eq!(k, key, "{set:?}")
            }
            other => panic!("{set:?}: {other:?}"),
        }
    }
    for set in [
        "effects.env_filter=ewa",
        "effects.env_footprint=max",
        "effects.env_weights=tent",
        "effects.env_lobe=gauss",
    ] {
        assert!(m.with_overrides(&[set.to_string()]).is_err(), "{set}");
    }
}

/// Issue 18, part 1: trilinear colour with roughness collapsed the reflected energy because the
/// environment took one isotropic level from the footprint's long axis (moon-lake: 0.48 iso,
/// 0.65 aniso). With the environment's own `ext` probe loop the far half keeps it within 15%
/// on both scenes, and its extra probes cost cycles and memory traffic in the cycle model.
#[test]
fn trilinear_colour_keeps_the_reflected_energy_with_an_anisotropic_environment_filter() {
    for scene in ["moon-lake", "zebra"] {
        let truth = scene_truth(scene);
        let j = crate::common::job(scene);
        for rough in ["iso", "aniso"] {
            let m = with_units(
                &model("d3d11", FilterKind::Trilinear, rough),
                &["effects.env_filter=ext"],
            );
            let (frame, stats) = replay(&j, &m, false).unwrap();
            let hdr = stats.hdr.expect("shaded scenes keep their radiance");
            let e = radiance_quality(frame.width, &hdr, &truth, &frame.covered).far_energy_ratio;
            eprintln!("{scene} trilinear {rough} env ext: energy {e:.3}");
            assert!((e - 1.0).abs() <= 0.15, "{scene} {rough}: energy {e}");
        }
    }
    // The environment's probe loop is priced in the cycle model: more env probes, more cycles
    // and memory bytes than the colour filter's single trilinear probe.
    let j = crate::common::job("moon-lake");
    let m = model("d3d11", FilterKind::Trilinear, "aniso");
    let (_, plain) = replay_mode(&j, &m, Mode::Timed).unwrap();
    let (_, own) = replay_mode(
        &j,
        &with_units(&m, &["effects.env_filter=ext"]),
        Mode::Timed,
    )
    .unwrap();
    let (pt, ot) = (plain.timing.unwrap(), own.timing.unwrap());
    assert!(
        own.counters.effects.env.probes > 4 * plain.counters.effects.env.probes,
        "{:?} vs {:?}",
        own.counters.effects.env,
        plain.counters.effects.env
    );
    assert!(ot.cycles_per_fragment > 2.0 * pt.cycles_per_fragment);
    assert!(ot.memory.bytes > pt.memory.bytes);
}

/// Issue 18, part 2: the probes along the major axis weighted by the lobe's Gaussian
/// (`env_weights = "gauss"`) against today's box, footprint-16 aniso on moon-lake, far half.
/// Measured with the CLI's refined truth (`docs/results.md`, "Lobe-weighted probes"): box 21.78
/// dB / 1.018, gauss σ = 1.5 at cone_scale 8.5 with the cone alone 22.02 dB / 1.038; at the same
/// cone scale 8.5 and sum, gauss σ = 1.5 gains 0.35 dB over the box. Here against the suite's
/// footprint-grid truth, with margins below the measured gains. The cycle model counts the same
/// environment probes and cycles (the weights change no read).
#[test]
fn gauss_probe_weights_improve_the_far_half_over_the_box() {
    let truth = scene_truth("moon-lake");
    let j = crate::common::job("moon-lake");
    let base = model("d3d11", FilterKind::Footprint, "aniso");
    let far = |m: &ModelConfig| {
        let (frame, stats) = replay(&j, m, false).unwrap();
        let hdr = stats.hdr.expect("shaded scenes keep their radiance");
        let r = radiance_quality(frame.width, &hdr, &truth, &frame.covered);
        (r.far_half.psnr_db, r.far_energy_ratio)
    };
    let gauss = ["effects.env_weights=gauss", "effects.env_lobe_sigma=1.5"];
    let (boxed, box_e) = far(&base);
    let at85 = with_units(&base, &["effects.cone_scale=8.5"]);
    let (box85, _) = far(&at85);
    let (g85, g85_e) = far(&with_units(&at85, &gauss));
    let best = with_units(&at85, &[gauss[0], gauss[1], "effects.env_footprint=cone"]);
    let (g, g_e) = far(&best);
    eprintln!(
        "moon-lake far half: box {boxed:.2} dB ({box_e:.3}), box 8.5 {box85:.2}, \
         gauss 8.5 {g85:.2} ({g85_e:.3}), gauss 8.5 cone {g:.2} ({g_e:.3})"
    );
    assert!(g85 >= box85 + GAUSS_MARGIN_SAME_SCALE, "{g85} vs {box85}");
    assert!(g >= boxed + GAUSS_MARGIN_BEST, "{g} vs {boxed}");
    for e in [g85_e, g_e] {
        assert!((e - 1.0).abs() <= 0.05, "energy {e}");
    }
    let (_, plain) = replay_mode(&j, &at85, Mode::Timed).unwrap();
    let (_, weighted) = replay_mode(&j, &with_units(&at85, &gauss), Mode::Timed).unwrap();
    let (pe, we) = (&plain.counters.effects.env, &weighted.counters.effects.env);
    assert_eq!(pe.probes, we.probes);
    assert!(we.probes > 0);
    let (pt, wt) = (plain.timing.unwrap(), weighted.timing.unwrap());
    assert_eq!(pt.cycles_per_fragment, wt.cycles_per_fragment);
}
/// Measured against the suite's truth: +0.30 dB (box 8.5 21.01, gauss 21.31).
const GAUSS_MARGIN_SAME_SCALE: f64 = 0.2;
/// Measured against the suite's truth: +0.20 dB (box 21.24, gauss 8.5 cone 21.44).
const GAUSS_MARGIN_BEST: f64 = 0.1;

/// Issue 18's last "done when": the mixture lobe (`env_lobe = "mixture"`: one environment
/// lookup per group of the bump footprint's probes, each on its group's own normal with its
/// group's covariance) against the single lobe, footprint-16 aniso on moon-lake, far half.
/// Measured with the CLI's refined truth (`docs/results.md`, "The mixture lobe"): single 21.78
/// dB / 1.018; mixture of 8 at today's cone scale 8 23.01 dB / 1.023; of 16 with the cone alone at
/// 8.5 23.55 dB / 1.032. Here against the suite's footprint-grid truth, with margins below the
/// measured gains. The cycle model reads the extra lookups' texels and spends more cycles.
#[test]
fn the_mixture_lobe_beats_the_single_lobe_in_the_far_half() {
    let truth = scene_truth("moon-lake");
    let j = crate::common::job("moon-lake");
    let base = model("d3d11", FilterKind::Footprint, "aniso");
    let far = |m: &ModelConfig| {
        let (frame, stats) = replay(&j, m, false).unwrap();
        let hdr = stats.hdr.expect("shaded scenes keep their radiance");
        let r = radiance_quality(frame.width, &hdr, &truth, &frame.covered);
        (r.far_half.psnr_db, r.far_energy_ratio)
    };
    let mix8 = with_units(
        &base,
        &["effects.env_lobe=mixture", "effects.env_mixture_lookups=8"],
    );
    let best = with_units(
        &base,
        &[
            "effects.env_lobe=mixture",
            "effects.env_mixture_lookups=16",
            "effects.env_footprint=cone",
            "effects.cone_scale=8.5",
        ],
    );
    let (single, single_e) = far(&base);
    let (m8, m8_e) = far(&mix8);
    let (mb, mb_e) = far(&best);
    eprintln!(
        "moon-lake far half: single {single:.2} dB ({single_e:.3}), mixture 8 {m8:.2} \
         ({m8_e:.3}), mixture 16 cone 8.5 {mb:.2} ({mb_e:.3})"
    );
    assert!(m8 >= single + MIXTURE_MARGIN_8, "{m8} vs {single}");
    assert!(mb >= single + MIXTURE_MARGIN_BEST, "{mb} vs {single}");
    for e in [m8_e, mb_e] {
        assert!((e - 1.0).abs() <= 0.05, "energy {e}");
    }
    let (_, one) = replay_mode(&j, &base, Mode::Timed).unwrap();
    let (_, mixed) = replay_mode(&j, &mix8, Mode::Timed).unwrap();
    let (oe, me) = (&one.counters.effects.env, &mixed.counters.effects.env);
    assert!(me.probes > 2 * oe.probes, "{} vs {}", me.probes, oe.probes);
    // The bump texels are read once either way.
    assert_eq!(one.counters.effects.bump, mixed.counters.effects.bump);
    let (ot, mt) = (one.timing.unwrap(), mixed.timing.unwrap());
    assert!(mt.cycles_per_fragment > ot.cycles_per_fragment);
}
/// Measured against the suite's truth: +0.98 dB (single 21.24 / 1.019, mixture 8 22.22 / 1.024).
const MIXTURE_MARGIN_8: f64 = 0.8;
/// Measured against the suite's truth: +1.42 dB (mixture 16, cone at 8.5: 22.66 / 1.033).
const MIXTURE_MARGIN_BEST: f64 = 1.2;

/// The mixture lobe keeps a constant environment exactly constant: every group's lookup of a
/// constant map is the constant, and the probe-count-weighted average of equal values is that
/// value with no rounding; the diffuse term and the highlight keep the averaged normal. So on
/// moon-lake with a constant sky the mixture's image and radiance equal the single lobe's, bit
/// for bit in the fixed model and to the last place in the float twin, while it still reads more
/// environment texels (the lookups really ran).
#[test]
fn the_mixture_keeps_a_constant_environment_exactly_constant() {
    let mut j = crate::common::job("moon-lake");
    let env = j.scene.environment.as_mut().expect("moon-lake has a sky");
    for t in &mut env.rgb {
        *t = [0.75, 1.5, 0.3125];
    }
    let base = model("d3d11", FilterKind::Footprint, "aniso");
    let mix = with_units(
        &base,
        &["effects.env_lobe=mixture", "effects.env_mixture_lookups=8"],
    );
    for mode in [Mode::Fixed, Mode::Reference] {
        let (a, sa) = replay_mode(&j, &base, mode).unwrap();
        let (b, sb) = replay_mode(&j, &mix, mode).unwrap();
        assert_eq!(a.rgba, b.rgba, "{mode:?}");
        let (ha, hb) = (sa.hdr.as_ref().unwrap(), sb.hdr.as_ref().unwrap());
        if mode == Mode::Fixed {
            assert_eq!(ha, hb);
        } else {
            // The float twin's sums of equal values round in the last place only.
            let d = ha
                .iter()
                .zip(hb)
                .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
                .fold(0.0, f64::max);
            assert!(d < 1e-9, "{d}");
        }
        let (ea, eb) = (&sa.counters.effects.env, &sb.counters.effects.env);
        assert!(
            eb.probes > ea.probes,
            "{mode:?}: {} vs {}",
            eb.probes,
            ea.probes
        );
    }
}

#[test]
fn configurations_that_differ_outside_the_maps_keys_share_the_pyramids() {
    use std::sync::Arc;
    let job = crate::common::job("moon-lake");
    let (w, h) = (job.header.width, job.header.height);
    let model = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        preset("d3d11").unwrap().with_overrides(&sets).unwrap()
    };
    let maps = |sets: &[&str]| {
        let st = texsim_pipeline::Stages::new(&model(sets), w, h).unwrap();
        job.scene.effect_maps(&st.effects).unwrap()
    };
    let base = maps(&[]);
    // A cone scale and the mixture's lookups are not read by the pyramids: both shared.
    let cone = maps(&["effects.cone_scale=8.5"]);
    let mix = maps(&[
        "effects.env_lobe=\"mixture\"",
        "effects.env_mixture_lookups=8",
    ]);
    for other in [&cone, &mix] {
        assert!(!Arc::ptr_eq(&base, other), "another configuration's maps");
        assert!(Arc::ptr_eq(&base.bumps, &other.bumps));
        assert!(Arc::ptr_eq(
            base.env.as_ref().unwrap(),
            other.env.as_ref().unwrap()
        ));
    }
    // The environment's encoding rebuilds the environment only; the bump format the bumps.
    let texel = maps(&["effects.env_encoding=\"rgb9e5\""]);
    assert!(Arc::ptr_eq(&base.bumps, &texel.bumps));
    assert!(!Arc::ptr_eq(
        base.env.as_ref().unwrap(),
        texel.env.as_ref().unwrap()
    ));
    let bump = maps(&["effects.roughness.bump.frac_bits=12"]);
    assert!(!Arc::ptr_eq(&base.bumps, &bump.bumps));
    assert!(Arc::ptr_eq(
        base.env.as_ref().unwrap(),
        bump.env.as_ref().unwrap()
    ));
    // A replay on the shared pyramids draws what a replay on a fresh scene draws.
    let m = model(&[
        "effects.cone_scale=8.5",
        "effects.roughness.bump.frac_bits=12",
    ]);
    let (shared, _) = replay_mode(&job, &m, Mode::Fixed).unwrap();
    let (fresh, _) = replay_mode(&crate::common::job("moon-lake"), &m, Mode::Fixed).unwrap();
    assert!(shared.rgba == fresh.rgba);
}
