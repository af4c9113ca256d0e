//! `texsim demo [--out DIR]`: the main job. Records the built-in scenes, renders their ground
//! truth, compares every preset's fixed-point model with the float reference on checker-plane,
//! measures every filter against the truth on checker-plane and puzzle, the roughness formats
//! on moon-lake and zebra, and writes images, reports and a summary table (stdout and
//! `summary.md`).

use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use texsim_models::config::{preset, FilterKind, PRESETS};
use texsim_pipeline::Frame;

use super::compare::{compare, diff_image, CompareFile};
use super::replay::{frame_quality, replay};
use super::{load_scene, write_json};
use crate::images::{labelled_column, write_png, write_rgba8};
use crate::replay::{with_filter, TraceJob};
use crate::truth::{TruthImage, TruthOptions};

/// The filters the demo measures: (label, kind, probe cap).
const FILTERS: &[(&str, FilterKind, u32)] = &[
    ("trilinear", FilterKind::Trilinear, 1),
    ("footprint-2", FilterKind::Footprint, 2),
    ("footprint-4", FilterKind::Footprint, 4),
    ("footprint-8", FilterKind::Footprint, 8),
    ("footprint-16", FilterKind::Footprint, 16),
    ("ext-16", FilterKind::Ext, 16),
    ("ewa", FilterKind::Ewa, 16),
];

/// The preset the filter comparison runs at.
const FILTER_PRESET: &str = "d3d11";

fn step(msg: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(ProgressStyle::with_template("{spinner} {msg} ({elapsed})").unwrap());
    pb.set_message(msg.to_string());
    pb.enable_steady_tick(Duration::from_millis(120));
    pb
}

/// A recorded scene with its truth.
struct Prepared {
    name: &'static str,
    job: TraceJob,
    truth: TruthImage,
}

fn prepare(name: &'static str, out: &Path) -> Result<Prepared> {
    let scene = load_scene(name)?;
    let trace = out.join(format!("{name}.trace"));
    let pb = step(&format!("recording {name}"));
    let (prims, quads) = super::record::record_scene(&scene, &trace, None)?;
    pb.finish_with_message(format!(
        "recorded {} ({prims} primitives, {quads} quads)",
        trace.display()
    ));
    let pb = step(&format!("rendering the ground truth of {name}"));
    let truth = super::truth::truth(&scene, &TruthOptions::default())?;
    super::truth::write_truth(
        &truth,
        &out.join(format!("{name}-truth.exr")),
        Some(&out.join(format!("{name}-truth.png"))),
    )?;
    pb.finish_with_message(format!(
        "ground truth of {name}: {} samples, up to {} per pixel",
        truth.samples_total, truth.samples_max_per_pixel
    ));
    Ok(Prepared {
        name,
        job: TraceJob::open(&trace)?,
        truth,
    })
}

/// The preset table: every preset's fixed-point model against the float reference.
fn preset_table(p: &Prepared, out: &Path, all_explained: &mut bool) -> Result<String> {
    let mut t = String::new();
    writeln!(t, "| model | filter | final colour bit-exact | unexplained | decision flips | arithmetic | max colour ULP | PSNR vs truth (dB) | horizon band (dB) | texel reads / fragment |")?;
    writeln!(t, "|---|---|---|---|---|---|---|---|---|---|")?;
    let mut float_row = None;
    for (name, _) in PRESETS {
        let model = preset(name).expect("preset");
        let pb = step(&format!(
            "comparing `{name}` with the float reference on {}",
            p.name
        ));
        let cmp = compare(&p.job, &model)?;
        pb.finish_and_clear();
        *all_explained &= cmp.report.all_explained();
        let fq = frame_quality(&cmp.fixed, &p.truth.rgba);
        let flq = frame_quality(&cmp.float, &p.truth.rgba);
        write_png(
            &out.join(format!("{}-fixed-{name}.png", p.name)),
            &cmp.fixed,
        )?;
        let (w, h, d) = diff_image(cmp.fixed.width, cmp.fixed.height, &cmp.diff);
        write_rgba8(&out.join(format!("{}-diff-{name}.png", p.name)), w, h, d)?;
        let r = &cmp.report;
        let frags = r.fixed_counters.sampler.fragments.max(1) as f64;
        let color = r.signal("sampler.color").map(|s| s.max_ulp).unwrap_or(0.0);
        writeln!(
            t,
            "| {name} | {:?} | {:.4}% | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} |",
            model.filter.kind,
            100.0 * r.final_color.bit_exact_share,
            r.final_color.unexplained,
            r.final_color.decision_flip,
            r.final_color.arithmetic,
            color,
            fq.whole.psnr_db,
            fq.horizon_band.psnr_db,
            r.fixed_counters.sampler.work.texel_reads as f64 / frags
        )?;
        if model.filter.kind == FilterKind::Trilinear && float_row.is_none() {
            write_png(&out.join(format!("{}-float.png", p.name)), &cmp.float)?;
            float_row = Some(format!(
                "| float reference | Trilinear | — | — | — | — | — | {:.2} | {:.2} | — |",
                flq.whole.psnr_db, flq.horizon_band.psnr_db
            ));
        }
        let file = CompareFile {
            trace: p.job.path.display().to_string(),
            cost: crate::replay::chain_cost(&model, &p.job),
            report: cmp.report,
            fixed_vs_truth: Some(fq),
            float_vs_truth: Some(flq),
        };
        write_json(&out.join(format!("{}-compare-{name}.json", p.name)), &file)?;
    }
    writeln!(t, "{}", float_row.unwrap_or_default())?;
    Ok(t)
}

/// A filter's image in the demo figure: its label, the frame and its band PSNR.
type FilterImage = (String, Frame, f64);

/// The filter table of one scene; returns it and the fixed frames by filter label.
fn filter_table(
    p: &Prepared,
    out: &Path,
    all_explained: &mut bool,
) -> Result<(String, Vec<FilterImage>)> {
    let mut t = String::new();
    writeln!(t, "| filter | fixed vs truth (dB) | horizon band (dB) | float band (dB) | fixed − float in band (dB) | probes / fragment | texel reads / fragment | unexplained |")?;
    writeln!(t, "|---|---|---|---|---|---|---|---|")?;
    let mut frames = Vec::new();
    for &(label, kind, probes) in FILTERS {
        let model = with_filter(preset(FILTER_PRESET).expect("preset"), kind, Some(probes))?;
        let pb = step(&format!("{}: {label}", p.name));
        if kind == FilterKind::Ewa {
            let (frame, stats) = replay(&p.job, &model, true)?;
            pb.finish_and_clear();
            let q = frame_quality(&frame, &p.truth.rgba);
            let _ = stats;
            writeln!(
                t,
                "| {label} (float only) | {:.2} | {:.2} | {:.2} | — | — | — | — |",
                q.whole.psnr_db, q.horizon_band.psnr_db, q.horizon_band.psnr_db
            )?;
            write_png(&out.join(format!("{}-{label}.png", p.name)), &frame)?;
            frames.push((label.to_string(), frame, q.whole.psnr_db));
            continue;
        }
        let cmp = compare(&p.job, &model)?;
        pb.finish_and_clear();
        *all_explained &= cmp.report.all_explained();
        let fq = frame_quality(&cmp.fixed, &p.truth.rgba);
        let flq = frame_quality(&cmp.float, &p.truth.rgba);
        let c = &cmp.report.fixed_counters;
        let frags = c.sampler.fragments.max(1) as f64;
        writeln!(
            t,
            "| {label} | {:.2} | {:.2} | {:.2} | {:+.2} | {:.2} | {:.2} | {} |",
            fq.whole.psnr_db,
            fq.horizon_band.psnr_db,
            flq.horizon_band.psnr_db,
            fq.horizon_band.psnr_db - flq.horizon_band.psnr_db,
            c.sampler.work.probes as f64 / frags,
            c.sampler.work.texel_reads as f64 / frags,
            cmp.report.final_color.unexplained
        )?;
        write_png(&out.join(format!("{}-{label}.png", p.name)), &cmp.fixed)?;
        frames.push((label.to_string(), cmp.fixed, fq.whole.psnr_db));
    }
    Ok((t, frames))
}

/// Frames of the given filters and the truth, one under the other, labelled with their PSNR.
fn figure(
    p: &Prepared,
    frames: &[(String, Frame, f64)],
    labels: &[&str],
    path: &Path,
) -> Result<()> {
    let mut panels = Vec::new();
    for label in labels {
        let (_, f, db) = frames
            .iter()
            .find(|(l, _, _)| l == label)
            .with_context(|| format!("{label} did not run"))?;
        panels.push((
            format!("{} {db:.1} DB", label.to_uppercase()),
            f.width,
            f.height,
            f.bytes(),
        ));
    }
    let t = &p.truth;
    let truth_bytes = t
        .rgba
        .iter()
        .flat_map(|px| px.map(|x| x.round_ties_even().clamp(0.0, 255.0) as u8))
        .collect();
    panels.push(("TRUTH".to_string(), t.width, t.height, truth_bytes));
    let (w, h, bytes) = labelled_column(&panels);
    write_rgba8(path, w, h, bytes)
}

/// Tone map for figures of shaded scenes: L/(1 + L) of the linear radiance (255 = 1), the same
/// curve for every panel and the truth, so that the moon's path does not just clip.
fn tone_mapped(hdr: &[[f64; 4]], background: &[[u8; 4]], covered: &[bool]) -> Vec<u8> {
    hdr.iter()
        .zip(background)
        .zip(covered)
        .flat_map(|((p, bg), &c)| {
            if !c {
                return *bg;
            }
            let t = |x: f64| {
                let l = (x / 255.0).max(0.0);
                (l / (1.0 + l) * 255.0).round().clamp(0.0, 255.0) as u8
            };
            [t(p[0]), t(p[1]), t(p[2]), 255]
        })
        .collect()
}

/// The roughness comparison of a shaded scene: off / iso / aniso with footprint assembly (and
/// aniso with trilinear selection) against the truth in the far half of the surface, with what
/// each costs. Writes `<scene>-roughness.png`.
fn roughness_table(p: &Prepared, out: &Path, all_explained: &mut bool) -> Result<String> {
    use super::replay::{replay_mode, Mode};
    use crate::quality::radiance_quality;
    let mut t = String::new();
    writeln!(t, "| roughness | selection | far-half PSNR (dB) | energy ratio | whole PSNR (dB) | bump bytes / texel | memory bytes / fragment | cycles / fragment | unexplained |")?;
    writeln!(t, "|---|---|---|---|---|---|---|---|---|")?;
    let mut panels = Vec::new();
    for (rough, kind) in [
        ("off", FilterKind::Footprint),
        ("iso", FilterKind::Footprint),
        ("aniso", FilterKind::Footprint),
        ("aniso", FilterKind::Trilinear),
    ] {
        let model = with_filter(preset(FILTER_PRESET).expect("preset"), kind, Some(16))?
            .with_overrides(&[format!("effects.roughness_mode=\"{rough}\"")])?;
        let label = format!(
            "{rough}, {}",
            if kind == FilterKind::Trilinear {
                "trilinear"
            } else {
                "footprint-16"
            }
        );
        let pb = step(&format!("{}: {label}", p.name));
        let (frame, stats) = replay_mode(&p.job, &model, Mode::Timed)?;
        let hdr = stats
            .hdr
            .as_ref()
            .context("a shaded scene keeps its radiance")?;
        let q = radiance_quality(frame.width, hdr, &p.truth.rgba, &frame.covered);
        let cmp = compare(&p.job, &model)?;
        let unexplained = cmp.report.final_color.unexplained;
        *all_explained &= cmp.report.all_explained();
        let timing = stats.timing.as_ref().context("timed replay")?;
        let frags = stats.counters.sampler.fragments.max(1) as f64;
        writeln!(
            t,
            "| {rough} | {} | {:.2} | {:.3} | {:.2} | {} | {:.1} | {:.2} | {unexplained} |",
            if kind == FilterKind::Trilinear {
                "trilinear"
            } else {
                "footprint-16"
            },
            q.far_half.psnr_db,
            q.far_energy_ratio,
            q.whole.psnr_db,
            stats.counters.effects.bump_texel_bytes.0,
            timing.memory.bytes as f64 / frags,
            timing.cycles_per_fragment
        )?;
        write_png(
            &out.join(format!(
                "{}-{rough}-{}.png",
                p.name,
                if kind == FilterKind::Trilinear {
                    "trilinear"
                } else {
                    "footprint"
                }
            )),
            &frame,
        )?;
        if kind == FilterKind::Footprint {
            panels.push((
                format!("{} {:.1} DB", rough.to_uppercase(), q.far_half.psnr_db),
                frame.width,
                frame.height,
                tone_mapped(hdr, &frame.rgba, &frame.covered),
            ));
        }
        pb.finish_with_message(format!(
            "{} {label}: far half {:.2} dB",
            p.name, q.far_half.psnr_db
        ));
    }
    let covered: Vec<bool> = p.truth.rgba.iter().map(|_| true).collect();
    let bg = vec![[0u8, 0, 0, 255]; covered.len()];
    panels.push((
        "TRUTH".into(),
        p.truth.width,
        p.truth.height,
        tone_mapped(&p.truth.rgba, &bg, &covered),
    ));
    let (w, h, bytes) = labelled_column(&panels);
    write_rgba8(&out.join(format!("{}-roughness.png", p.name)), w, h, bytes)?;
    Ok(t)
}

/// Runs the demo; returns false when some mismatch was unexplained.
pub fn demo(out: &Path) -> Result<bool> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let checker = prepare("checker-plane", out)?;
    let puzzle = prepare("puzzle", out)?;
    let moon = prepare("moon-lake", out)?;
    let zebra = prepare("zebra", out)?;
    let mut all_explained = true;
    let moon_table = roughness_table(&moon, out, &mut all_explained)?;
    let zebra_table = roughness_table(&zebra, out, &mut all_explained)?;

    let presets = preset_table(&checker, out, &mut all_explained)?;
    let (checker_filters, checker_frames) = filter_table(&checker, out, &mut all_explained)?;
    let (puzzle_filters, puzzle_frames) = filter_table(&puzzle, out, &mut all_explained)?;

    // Side-by-side figures: the puzzle solved, and the checker plane under every kind of filter.
    figure(
        &puzzle,
        &puzzle_frames,
        &["trilinear", "footprint-16"],
        &out.join("puzzle-solved.png"),
    )?;
    figure(
        &checker,
        &checker_frames,
        &["trilinear", "footprint-16", "ext-16", "ewa"],
        &out.join("checker-plane-filters.png"),
    )?;

    // Stats of a plain replay at the D3D11 design point.
    let model = preset("d3d11").expect("preset");
    let (frame, mut stats) = replay(&checker.job, &model, false)?;
    stats.quality = Some(frame_quality(&frame, &checker.truth.rgba));
    write_json(&out.join("checker-plane-stats-d3d11.json"), &stats)?;

    let summary = format!(
        "# texsim demo\n\n\
         Scenes: `checker-plane` ({}x{}) and `puzzle` ({}x{}), recorded to `*.trace`, ground truth in `*-truth.png`.\n\n\
         ## Every preset against the float reference (checker-plane)\n\n{presets}\n\
         Arithmetic error (fixed vs float) is in the first columns; algorithmic error (float vs truth) in the float reference row.\n\n\
         ## Filters against the truth at `{FILTER_PRESET}` widths: checker-plane\n\n{checker_filters}\n\
         ## Filters against the truth at `{FILTER_PRESET}` widths: puzzle\n\n{puzzle_filters}\n\
         `puzzle-solved.png` shows the secret writing with trilinear filtering, with footprint-16 and in the truth.\n\
         The horizon band is the 15% of surface rows nearest the horizon.\n\n\
         ## Bumps that stay rough: moon-lake at `{FILTER_PRESET}` widths\n\n{moon_table}\n\
         ## Bumps that stay rough: zebra at `{FILTER_PRESET}` widths\n\n{zebra_table}\n\
         Linear-radiance PSNR (radiance 1 as the peak) in the far half of the lake (the half of the surface rows nearest the horizon); energy ratio = the image's radiance over the truth's there. \
         `moon-lake-roughness.png` and `zebra-roughness.png` show roughness off, iso and aniso (footprint-16) and the truth, tone-mapped L/(1 + L).\n",
        checker.job.header.width, checker.job.header.height, puzzle.job.header.width, puzzle.job.header.height
    );
    crate::say!("\n{summary}");
    crate::atomic::write_atomic_bytes(&out.join("summary.md"), summary.as_bytes())?;
    crate::say!("wrote {}", out.display());
    Ok(all_explained)
}
