//! Footprint assembly and its rivals on the committed traces: every mismatch explained at
//! every preset, and the quality that the filters buy against the supersampled truth.

use texsim::commands::compare::compare;
use texsim::commands::replay::{frame_quality, replay};
use texsim::replay::{with_filter, TraceJob};
use texsim::truth::{render_truth, TruthOptions};
use texsim_models::config::{preset, FilterKind, PRESETS};

#[test]
fn footprint_and_ext_explain_every_mismatch_at_every_preset() {
    for scene in ["checker-plane", "puzzle"] {
        let j = crate::common::job(scene);
        for (name, _) in PRESETS {
            for kind in [FilterKind::Footprint, FilterKind::Ext] {
                let model = with_filter(preset(name).unwrap(), kind, Some(16)).unwrap();
                let r = compare(&j, &model).unwrap().report;
                assert!(
                    r.all_explained(),
                    "{scene} {}: {:?}",
                    model.name,
                    r.unexplained_examples
                );
                // The anisotropic chain ran: its signals are in the report, and probes were taken.
                assert!(r.signal("lod.probes").is_some(), "{scene} {}", model.name);
                assert!(
                    r.fixed_counters.sampler.work.probes > r.fixed_counters.sampler.fragments,
                    "{scene} {}",
                    model.name
                );
            }
        }
    }
}

/// PSNR in the horizon band against the truth: (fixed, float) for one filter.
fn band_db(j: &TraceJob, truth: &[[f64; 4]], kind: FilterKind, probes: u32) -> (f64, f64) {
    let model = with_filter(preset("d3d11").unwrap(), kind, Some(probes)).unwrap();
    if kind == FilterKind::Ewa {
        let (f, _) = replay(j, &model, true).unwrap();
        let q = frame_quality(&f, truth).horizon_band.psnr_db;
        return (q, q);
    }
    let out = compare(j, &model).unwrap();
    (
        frame_quality(&out.fixed, truth).horizon_band.psnr_db,
        frame_quality(&out.float, truth).horizon_band.psnr_db,
    )
}

#[test]
fn footprint_16_beats_trilinear_far_away() {
    for scene in ["checker-plane", "puzzle"] {
        let s = texsim::commands::load_scene(scene).unwrap();
        let textures = s.load_textures().unwrap();
        let truth = render_truth(&s, &textures, &TruthOptions::default())
            .unwrap()
            .rgba;
        let j = crate::common::job(scene);
        let (tri, _) = band_db(&j, &truth, FilterKind::Trilinear, 1);
        let (fp16, fp16_float) = band_db(&j, &truth, FilterKind::Footprint, 16);
        let (fp4, _) = band_db(&j, &truth, FilterKind::Footprint, 4);
        let (ext16, _) = band_db(&j, &truth, FilterKind::Ext, 16);
        eprintln!("{scene}: band PSNR trilinear {tri:.2}, footprint-4 {fp4:.2}, footprint-16 {fp16:.2} (float {fp16_float:.2}), ext-16 {ext16:.2}");
        assert!(
            fp16 > tri + 10.0,
            "{scene}: footprint-16 {fp16:.2} dB vs trilinear {tri:.2} dB"
        );
        assert!(fp16 > fp4, "{scene}: more probes, more quality");
        assert!(
            (fp16 - fp16_float).abs() < 0.5,
            "{scene}: d3d11 fixed {fp16:.2} vs its float reference {fp16_float:.2}"
        );
        assert!(
            ext16 > tri + 5.0,
            "{scene}: ext-16 {ext16:.2} vs trilinear {tri:.2}"
        );
    }
}
