//! `texsim demo [--out DIR]`: the main job on the built-in checker-plane scene. Records it,
//! renders the ground truth, compares every preset's fixed-point model with the float reference,
//! and writes images, reports and a summary table.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use texsim_models::config::{preset, PRESETS};

use super::compare::{compare, diff_image, print_report, CompareFile};
use super::replay::{frame_quality, replay};
use super::{load_scene, write_json};
use crate::images::{write_png, write_rgba8};
use crate::replay::TraceJob;
use crate::truth::TruthOptions;

const SCENE: &str = "checker-plane";

fn step(msg: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(ProgressStyle::with_template("{spinner} {msg} ({elapsed})").unwrap());
    pb.set_message(msg.to_string());
    pb.enable_steady_tick(Duration::from_millis(120));
    pb
}

/// Runs the demo; returns false when some mismatch was unexplained.
pub fn demo(out: &Path) -> Result<bool> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let scene = load_scene(SCENE)?;
    let trace = out.join(format!("{SCENE}.trace"));

    let pb = step("recording the checker-plane scene");
    let (prims, quads) = super::record::record_scene(&scene, &trace, None)?;
    pb.finish_with_message(format!("recorded {} ({prims} primitives, {quads} quads)", trace.display()));

    let pb = step("rendering the supersampled ground truth");
    let opts = TruthOptions::default();
    let truth = super::truth::truth(&scene, &opts)?;
    super::truth::write_truth(&truth, &out.join("truth.exr"), Some(&out.join("truth.png")))?;
    pb.finish_with_message(format!(
        "ground truth: {} samples, up to {} per pixel",
        truth.samples_total, truth.samples_max_per_pixel
    ));

    let job = TraceJob::open(&trace)?;
    let mut table = String::new();
    writeln!(table, "| model | final colour bit-exact | unexplained | decision flips | arithmetic | max colour ULP | PSNR vs truth (dB) | horizon band (dB) | texel reads / fragment |")?;
    writeln!(table, "|---|---|---|---|---|---|---|---|---|")?;
    let mut all_explained = true;
    let mut float_row = None;
    for (name, _) in PRESETS {
        let model = preset(name).expect("preset");
        let pb = step(&format!("comparing `{name}` with the float reference"));
        let cmp = compare(&job, &model)?;
        pb.finish_and_clear();
        print_report(&cmp.report);
        all_explained &= cmp.report.all_explained();
        let fq = frame_quality(&cmp.fixed, &truth.rgba);
        let flq = frame_quality(&cmp.float, &truth.rgba);
        write_png(&out.join(format!("fixed-{name}.png")), &cmp.fixed)?;
        let (w, h, d) = diff_image(cmp.fixed.width, cmp.fixed.height, &cmp.diff);
        write_rgba8(&out.join(format!("diff-{name}.png")), w, h, d)?;
        let r = &cmp.report;
        let frags = r.fixed_counters.sampler.fragments.max(1) as f64;
        let color = r.signal("sampler.color").map(|s| s.max_ulp).unwrap_or(0.0);
        writeln!(
            table,
            "| {name} | {:.4}% | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} |",
            100.0 * r.final_color.bit_exact_share,
            r.final_color.unexplained,
            r.final_color.decision_flip,
            r.final_color.arithmetic,
            color,
            fq.whole.psnr_db,
            fq.horizon_band.psnr_db,
            r.fixed_counters.sampler.work.texel_reads as f64 / frags
        )?;
        if float_row.is_none() {
            write_png(&out.join("float.png"), &cmp.float)?;
            float_row = Some(format!("| float reference | — | — | — | — | — | {:.2} | {:.2} | — |", flq.whole.psnr_db, flq.horizon_band.psnr_db));
        }
        let file = CompareFile { trace: trace.display().to_string(), report: cmp.report, fixed_vs_truth: Some(fq), float_vs_truth: Some(flq) };
        write_json(&out.join(format!("compare-{name}.json")), &file)?;
    }
    writeln!(table, "{}", float_row.unwrap_or_default())?;

    // Stats of a plain replay at the D3D11 design point.
    let model = preset("d3d11").expect("preset");
    let (frame, mut stats) = replay(&job, &model, false)?;
    stats.quality = Some(frame_quality(&frame, &truth.rgba));
    write_json(&out.join("stats-d3d11.json"), &stats)?;

    let summary = format!(
        "# texsim demo: {SCENE}\n\nTrace `{}` ({}x{}, {prims} primitives, {quads} quads). Images: `truth.png`, `float.png`, `fixed-MODEL.png`, `diff-MODEL.png` (|fixed − float| × 32).\n\n{table}\nArithmetic error (fixed vs float) is in the first columns; algorithmic error (float vs truth) in the float reference row.\n",
        trace.display(),
        job.header.width,
        job.header.height
    );
    println!("\n{summary}");
    crate::atomic::write_atomic_bytes(&out.join("summary.md"), summary.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(all_explained)
}
