//! `texsim compare TRACE --model MODEL --report REPORT.json [--diff DIFF.png] [--truth T]`.

use anyhow::{Context, Result};

use crate::say;
use serde::Serialize;
use texsim_models::config::ModelConfig;
use texsim_pipeline::compare::{CompareReport, Comparer};
use texsim_pipeline::{Frame, Stages};

use crate::quality::QualityReport;
use crate::replay::TraceJob;

/// The compare report as written to JSON: the pipeline's report plus quality numbers.
#[derive(Serialize)]
pub struct CompareFile {
    pub trace: String,
    #[serde(flatten)]
    pub report: CompareReport,
    /// The hardware cost of the stages this trace uses.
    pub cost: texsim_models::cost::CostTotals,
    /// Arithmetic error stays apart from algorithmic error: fixed vs truth and float vs truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fixed_vs_truth: Option<QualityReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub float_vs_truth: Option<QualityReport>,
}

pub struct CompareOutput {
    pub report: CompareReport,
    /// Per pixel |fixed − float| of the final colour, in levels.
    pub diff: Vec<u8>,
    pub fixed: Frame,
    pub float: Frame,
}

pub fn compare(job: &TraceJob, model: &ModelConfig) -> Result<CompareOutput> {
    let h = &job.header;
    let stages = Stages::new(model, h.width, h.height).context("building the model")?;
    let mut c = Comparer::new(&stages, &job.scene, &model.name)?;
    job.run(&mut c)?;
    let (report, diff, fixed, float) = c.finish();
    Ok(CompareOutput {
        report,
        diff,
        fixed,
        float,
    })
}

/// A difference image: grey = |fixed − float| × 32 levels (saturating), black where equal.
pub fn diff_image(width: u32, height: u32, diff: &[u8]) -> (u32, u32, Vec<u8>) {
    let bytes = diff.iter().flat_map(|&d| {
        let g = (d as u32 * 32).min(255) as u8;
        [g, g, g, 255]
    });
    (width, height, bytes.collect())
}

fn pct(x: f64) -> String {
    format!("{:.4}%", 100.0 * x)
}

/// The human table: one row per signal, then the final colour.
pub fn print_report(r: &CompareReport) -> Result<()> {
    say!(
        "compare with model `{}`: {} primitives, {} fragments",
        r.model,
        r.primitives,
        r.final_color.fragments
    );
    say!(
        "  {:<18} {:>10} {:>12} {:>10} {:>10} {:>10} {:>9} {:>11}",
        "signal",
        "values",
        "bit-exact",
        "max ULP",
        "in bound",
        "saturated",
        "flips",
        "unexplained"
    );
    for s in &r.signals {
        say!(
            "  {:<18} {:>10} {:>12} {:>10} {:>10} {:>10} {:>9} {:>11}",
            s.signal,
            s.values,
            pct(s.bit_exact_share),
            s.max_ulp,
            s.local.within_bound,
            s.local.saturated,
            s.local.decision_flip,
            s.local.unexplained
        );
    }
    let f = &r.final_color;
    say!(
        "  final colour: {} bit-exact; mismatches: {} arithmetic, {} decision flips, {} unexplained; LOD level flips {}, probe count flips {}",
        pct(f.bit_exact_share),
        f.arithmetic,
        f.decision_flip,
        f.unexplained,
        r.lod_level_flips,
        r.probe_count_flips
    );
    if !f.first_divergence.is_empty() {
        let d: Vec<_> = f
            .first_divergence
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        say!(
            "  first diverging stage of mismatching fragments: {}",
            d.join(", ")
        );
    }
    for e in r.unexplained_examples.iter().take(5) {
        say!(
            "  UNEXPLAINED {} at fragment {} pixel ({}, {}): |fixed − shadow| = {:e} (bound {:e})",
            e.signal,
            e.at.fragment,
            e.at.x,
            e.at.y,
            e.difference,
            e.bound
        );
    }
    Ok(())
}
