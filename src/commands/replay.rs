//! `texsim replay TRACE --model MODEL -o IMAGE [--stats STATS.json] [--reference] [--truth T]`.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::say;
use serde::Serialize;
use texsim_models::config::ModelConfig;
use texsim_models::cost::CostTotals;
use texsim_pipeline::timing::{Miss, TimingReport};
use texsim_pipeline::{
    fixed_replay, float_replay, timed_replay_with, Counters, Frame, ReplayResult, Stages,
};

use crate::quality::{quality, QualityReport, Regions};
use crate::replay::TraceJob;

/// What `--stats` writes.
#[derive(Serialize)]
pub struct ReplayStats {
    pub trace: String,
    pub scene: String,
    pub model: String,
    /// "fixed" (the model) or "reference" (the float reference).
    pub mode: &'static str,
    pub resolution: [u32; 2],
    pub counters: Counters,
    pub texel_reads_per_fragment: f64,
    pub probes_per_fragment: f64,
    /// The hardware cost of the stages this trace uses (`docs/cost-model.md`).
    pub cost: CostTotals,
    /// The cycle model's counters (timing mode only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<TimingReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quality: Option<QualityReport>,
    /// The image against a reference model's (`--against`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub against: Option<crate::quality::ImageDiff>,
    /// Linear-radiance quality (scenes with shaded materials).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radiance_quality: Option<crate::quality::RadianceReport>,
    pub wall_seconds: f64,
    /// Unclamped colours (radiance · 255 of shaded pixels), when the scene has shaded materials.
    #[serde(skip)]
    pub hdr: Option<Vec<[f64; 4]>>,
    /// The last-level misses in cycle order (timing mode with `--miss-trace`).
    #[serde(skip)]
    pub misses: Vec<Miss>,
}

/// The formats of a miss trace (`--miss-trace`), one last-level miss (a cache line read) a line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissTraceFormat {
    /// DRAMsim3's trace: `0x<address> READ <cycle>`.
    Dramsim3,
    /// Ramulator 2's `LoadStoreTrace` frontend: `LD 0x<address>` (in cycle order; the format has
    /// no cycles: the frontend issues as fast as the memory accepts).
    Ramulator2,
}

/// A miss trace's text.
pub fn miss_trace(misses: &[Miss], format: MissTraceFormat) -> String {
    use std::fmt::Write;
    let mut out = String::with_capacity(misses.len() * 24);
    for m in misses {
        let _ = match format {
            MissTraceFormat::Dramsim3 => writeln!(out, "0x{:x} READ {}", m.address, m.cycle),
            MissTraceFormat::Ramulator2 => writeln!(out, "LD 0x{:x}", m.address),
        };
    }
    out
}

/// How a replay runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// The fixed-point model, functional (no timing).
    Fixed,
    /// The fixed-point model with the cycle model.
    Timed,
    /// The float reference.
    Reference,
}

/// Replay a trace through one model, functional; returns the frame and its stats.
pub fn replay(
    job: &TraceJob,
    model: &ModelConfig,
    reference: bool,
) -> Result<(Frame, ReplayStats)> {
    replay_mode(
        job,
        model,
        if reference {
            Mode::Reference
        } else {
            Mode::Fixed
        },
    )
}

/// Replay a trace in the given mode.
pub fn replay_mode(
    job: &TraceJob,
    model: &ModelConfig,
    mode: Mode,
) -> Result<(Frame, ReplayStats)> {
    replay_mode_with(job, model, mode, false)
}

/// Replay a trace in the given mode, keeping the last-level misses in the stats' `misses` when
/// `record_misses` is set (timing mode).
pub fn replay_mode_with(
    job: &TraceJob,
    model: &ModelConfig,
    mode: Mode,
    record_misses: bool,
) -> Result<(Frame, ReplayStats)> {
    let h = &job.header;
    let stages = Stages::new(model, h.width, h.height).context("building the model")?;
    let start = Instant::now();
    let mut pipeline = match mode {
        Mode::Reference => float_replay(&stages, &job.scene)?,
        Mode::Fixed => fixed_replay(&stages, &job.scene)?,
        Mode::Timed => timed_replay_with(&stages, &job.scene, &model.timing, record_misses)?,
    };
    job.run(pipeline.as_mut())?;
    let ReplayResult {
        frame,
        counters,
        timing,
        color,
        misses,
    } = pipeline.finish();
    let hdr = color.filter(|_| job.scene.has_effects());
    let frags = counters.sampler.fragments.max(1) as f64;
    let stats = ReplayStats {
        trace: job.path.display().to_string(),
        scene: h.scene_name.clone(),
        model: model.name.clone(),
        mode: match mode {
            Mode::Reference => "reference",
            Mode::Fixed => "fixed",
            Mode::Timed => "fixed+timing",
        },
        resolution: [h.width, h.height],
        texel_reads_per_fragment: counters.sampler.work.texel_reads as f64 / frags,
        probes_per_fragment: counters.sampler.work.probes as f64 / frags,
        cost: crate::replay::chain_cost(model, job),
        counters,
        timing,
        quality: None,
        against: None,
        radiance_quality: None,
        wall_seconds: start.elapsed().as_secs_f64(),
        hdr,
        misses,
    };
    Ok((frame, stats))
}

/// What an image is measured against besides the truth: a model (run functional with the
/// measured model's filter, so that only the widths and units differ) or the float reference of
/// the measured model.
#[derive(Clone, Debug)]
pub enum Against {
    Model(Box<ModelConfig>),
    Float,
}

impl Against {
    /// `float`, a preset name or a model file; a model takes `measured`'s filter kind, probe cap
    /// and minor-axis rule.
    pub fn load(spec: &str, measured: &ModelConfig) -> Result<Against> {
        if spec == "float" {
            return Ok(Against::Float);
        }
        let mut m = crate::replay::load_model(spec)?;
        m.filter.kind = measured.filter.kind;
        m.filter.max_probes = measured.filter.max_probes;
        m.filter.minor_axis = measured.filter.minor_axis;
        m.validate()
            .map_err(|e| anyhow::anyhow!("--against {spec} with the measured filter: {e}"))?;
        Ok(Against::Model(Box::new(m)))
    }

    /// The label in reports: the model's name, or `float`.
    pub fn label(&self) -> String {
        match self {
            Against::Model(m) => m.name.clone(),
            Against::Float => "float".into(),
        }
    }

    /// Replay the reference: its frame and (shaded scenes) its unclamped radiance.
    pub fn render(&self, job: &TraceJob, measured: &ModelConfig) -> Result<(Frame, ReplayStats)> {
        match self {
            Against::Model(m) => replay_mode(job, m, Mode::Fixed),
            Against::Float => replay_mode(job, measured, Mode::Reference),
        }
        .with_context(|| format!("replaying the reference {}", self.label()))
    }
}

/// `frame` (with `stats`' radiance) against a reference replay.
pub fn diff_against(
    label: &str,
    frame: &Frame,
    stats: &ReplayStats,
    reference: &(Frame, ReplayStats),
) -> crate::quality::ImageDiff {
    let hdr = match (&stats.hdr, &reference.1.hdr) {
        (Some(a), Some(b)) => Some((a.as_slice(), b.as_slice(), frame.covered.as_slice())),
        _ => None,
    };
    crate::quality::image_diff(label, &frame.rgba, &reference.0.rgba, hdr)
}

/// Load a truth image written by `texsim truth` (EXR, levels / 255) as levels.
pub fn load_truth(path: &Path, width: u32, height: u32) -> Result<Vec<[f64; 4]>> {
    let (_, _, data) = crate::images::read_rgba32f(path, |w, h| {
        if (w, h) != (width, height) {
            anyhow::bail!(
                "truth {} is {w}x{h}, the trace is {width}x{height}",
                path.display()
            );
        }
        Ok(())
    })?;
    Ok(data
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]].map(|x| x as f64 * 255.0))
        .collect())
}

/// Quality of a frame against a truth image.
pub fn frame_quality(frame: &Frame, truth: &[[f64; 4]]) -> QualityReport {
    let truth = truth_as_written(frame, truth);
    quality(frame.width, &frame.rgba, &truth, &frame.covered)
}

/// Quality of a frame against a truth image in a user's regions.
pub fn frame_quality_in(frame: &Frame, truth: &[[f64; 4]], regions: &Regions) -> QualityReport {
    let truth = truth_as_written(frame, truth);
    crate::quality::quality_in(frame.width, &frame.rgba, &truth, &frame.covered, regions)
}

/// The truth (linear levels) in the frame's encoding: an sRGB target is measured in sRGB
/// levels, against the truth's exact sRGB values (what a viewer sees of both; decisions.md).
fn truth_as_written<'t>(frame: &Frame, truth: &'t [[f64; 4]]) -> std::borrow::Cow<'t, [[f64; 4]]> {
    use texsim_models::stages::output::{OutputEncoding, SrgbEncoder};
    match frame.encoding {
        OutputEncoding::Linear => std::borrow::Cow::Borrowed(truth),
        OutputEncoding::Srgb => truth
            .iter()
            .map(|t| {
                let e = SrgbEncoder::level_f64;
                [e(t[0]), e(t[1]), e(t[2]), t[3]]
            })
            .collect(),
    }
}

/// Set the quality fields of `stats` against a truth (and the radiance quality when the replay
/// kept unclamped colours), in `regions`.
pub fn measure_quality(
    stats: &mut ReplayStats,
    frame: &Frame,
    truth: &[[f64; 4]],
    regions: &Regions,
) {
    stats.quality = Some(frame_quality_in(frame, truth, regions));
    stats.radiance_quality = stats.hdr.as_ref().map(|img| {
        crate::quality::radiance_quality_in(frame.width, img, truth, &frame.covered, regions)
    });
}

/// The cycle model's counters beyond the single unit's table (effect units, banks, the L2 port,
/// the DRAM, several units), for the reporter.
#[derive(Serialize)]
struct Subsystem<'a> {
    #[serde(skip_serializing_if = "Option::is_none")]
    effects: &'a Option<texsim_pipeline::timing::effects::EffectsReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    l1_banks: &'a Option<texsim_pipeline::timing::BankReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    l2_port: &'a Option<texsim_pipeline::timing::PortReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    dram: &'a Option<texsim_pipeline::timing::memory::DramCounters>,
    #[serde(skip_serializing_if = "Option::is_none")]
    imbalance: &'a Option<texsim_pipeline::timing::Imbalance>,
    #[serde(skip_serializing_if = "Option::is_none")]
    per_unit:
        &'a Option<std::collections::BTreeMap<String, texsim_pipeline::timing::TexUnitReport>>,
}

/// A short human summary of a replay.
pub fn print_summary(s: &ReplayStats) -> Result<()> {
    let c = &s.counters;
    say!(
        "replay {} ({}x{}) with model `{}` [{}]",
        s.trace,
        s.resolution[0],
        s.resolution[1],
        s.model,
        s.mode
    );
    crate::report::print_counters(c, c.sampler.fragments)?;
    if c.saturations.total() == 0 {
        say!("  saturations: none");
    } else {
        say!(
            "  saturations: {} events (counted per signal above)",
            c.saturations.total()
        );
    }
    if let Some(t) = &s.timing {
        say!(
            "  cycles     {:>10}   ({:.3} per fragment)",
            t.total_cycles,
            t.cycles_per_fragment
        );
        say!(
            "  {:<9} {:>8} {:>12} {:>14} {:>14}",
            "unit",
            "items",
            "busy",
            "input empty",
            "output full"
        );
        for (name, u) in [
            ("setup", &t.setup),
            ("interp", &t.interp),
            ("address", &t.address),
            ("filter", &t.filter),
            ("output", &t.output),
        ] {
            say!(
                "  {:<9} {:>8} {:>12.1} {:>14.1} {:>14.1}",
                name,
                u.items,
                u.busy_cycles,
                u.stalled_input_empty_cycles,
                u.stalled_output_full_cycles
            );
        }
        let hit = |c: &texsim_pipeline::timing::cache::CacheCounters| {
            100.0 * c.hits as f64 / c.accesses.max(1) as f64
        };
        say!(
            "  L1: {} accesses, {:.2}% hits, {} misses, {} evictions",
            t.l1.accesses,
            hit(&t.l1),
            t.l1.misses,
            t.l1.evictions
        );
        if let Some(l2) = &t.l2 {
            say!(
                "  L2: {} accesses, {:.2}% hits, {} misses",
                l2.accesses,
                hit(l2),
                l2.misses
            );
        }
        say!(
            "  memory: {} bytes ({:.1} per fragment), {:.2} bytes/cycle achieved",
            t.memory.bytes,
            t.memory.bytes as f64 / c.sampler.fragments.max(1) as f64,
            t.achieved_bytes_per_cycle
        );
        let subsystem = Subsystem {
            effects: &t.effects,
            l1_banks: &t.l1_banks,
            l2_port: &t.l2_port,
            dram: &t.dram,
            imbalance: &t.imbalance,
            per_unit: &t.per_unit,
        };
        if !crate::report::leaves(&subsystem).is_empty() {
            crate::report::print_counters(&subsystem, c.sampler.fragments)?;
        }
    }
    if let Some(q) = &s.quality {
        say!(
            "  vs truth: PSNR {:.2} dB (horizon band, rows {}..={}: {:.2} dB), mean error {:.3}",
            q.whole.psnr_db,
            q.band_rows[0],
            q.band_rows[1],
            q.horizon_band.psnr_db,
            q.whole.mean_abs_error
        );
        if let Some(surface) = &q.surface {
            say!("  vs truth, surface only: PSNR {:.2} dB", surface.psnr_db);
        }
        if let Some(m) = &q.mask {
            say!(
                "  vs truth, mask {} ({} pixels): PSNR {:.2} dB",
                m.file,
                m.quality.pixels,
                m.quality.psnr_db
            );
        }
    }
    if let Some(d) = &s.against {
        let radiance = d
            .radiance_psnr_db
            .map(|p| format!(", linear radiance {p:.2} dB"))
            .unwrap_or_default();
        say!(
            "  vs {}: PSNR {:.2} dB{radiance}, {} of {} pixels differ, by at most {} levels",
            d.against,
            d.psnr_db,
            d.differing_pixels,
            d.pixels,
            d.max_difference
        );
    }
    if let Some(r) = &s.radiance_quality {
        let region = if r.band_rule.is_some() {
            "band"
        } else {
            "far half"
        };
        say!(
            "  vs truth, linear radiance (peak {}): PSNR {:.2} dB, {region} (rows {}..={}) {:.2} dB, energy ratio {:.3}",
            r.peak.unwrap_or(1.0), r.whole.psnr_db, r.far_rows[0], r.far_rows[1], r.far_half.psnr_db, r.far_energy_ratio
        );
        if let Some(m) = &r.mask {
            say!(
                "  vs truth, linear radiance in the mask: PSNR {:.2} dB, energy ratio {:.3}",
                m.quality.psnr_db,
                m.energy_ratio.unwrap_or(f64::NAN)
            );
        }
    }
    say!("  wall time {:.3} s", s.wall_seconds);
    Ok(())
}
