//! `texsim narrow`: the cheapest model (by the hardware cost model) whose images stay within a
//! tolerance of a reference on every trace. One key at a time (a bisection of each width between
//! 1 bit and the base's), then jointly: the per-key minima together, verified, and widened one
//! bit at a time where they do not combine (the key whose bit buys the most error per gate
//! first). Every evaluation is a deterministic functional replay, journaled by content, so a
//! rerun resumes. `docs/cost-model.md` ("Finding the narrowest model") gives the criterion.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use texsim_models::config::ModelConfig;
use texsim_models::cost::{model_cost, width_keys, Chain};

use super::replay::{replay_mode, Mode};
use super::sweep::grid::{fnv1a, model_fingerprint};
use super::sweep::run::{file_hash, truth_for};
use crate::replay::TraceJob;

pub struct NarrowOptions {
    pub traces: Vec<PathBuf>,
    pub base: ModelConfig,
    pub against: String,
    pub tolerance_db: f64,
    /// Keys to narrow; empty: every width key that changes the cost.
    pub keys: Vec<String>,
    pub output: PathBuf,
    /// Start afresh (discard the journal).
    pub fresh: bool,
}

/// One trace, prepared once: its reference image and the scale of the criterion.
struct Prepared {
    job: TraceJob,
    content: String,
    /// The reference image in the measured space (8-bit levels as reals, or linear radiance ·
    /// 255 for a shaded scene) and the pixels that count.
    reference: Vec<[f64; 4]>,
    mask: Vec<bool>,
    /// The largest mean squared error a candidate may have against the reference.
    budget: f64,
    /// The reference's own error against the truth (the criterion's scale).
    reference_mse: f64,
    truth: std::sync::Arc<crate::truth::TruthImage>,
}

/// An evaluated candidate: its error on each trace and whether it passes.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Eval {
    /// Against the reference.
    mse: Vec<f64>,
    /// Against the truth (the verification).
    truth_mse: Vec<f64>,
}

/// A step of the search, as printed and written into the output's header.
#[derive(Clone, Debug, Serialize)]
pub struct KeyResult {
    pub key: String,
    pub base_bits: i64,
    pub narrowed_bits: i64,
    /// Gate equivalents and storage bits the key alone saves at its narrowed width.
    pub gates_saved: f64,
    pub storage_saved: i64,
}

#[derive(Clone, Debug, Serialize)]
pub struct NarrowSummary {
    pub base: String,
    pub against: String,
    pub tolerance_db: f64,
    pub per_key: Vec<KeyResult>,
    /// The joint model's widths (keys that ended below the base).
    pub joint: BTreeMap<String, i64>,
    /// Keys widened again because the per-key minima did not combine.
    pub widened: Vec<String>,
    pub base_gates: f64,
    pub narrow_gates: f64,
    pub base_storage_bits: u64,
    pub narrow_storage_bits: u64,
    /// Per trace: the narrow model against the reference and the truth.
    pub traces: Vec<TraceResult>,
    pub evaluations: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct TraceResult {
    pub trace: String,
    pub psnr_vs_reference_db: f64,
    /// The drop against the truth the search estimated (see [`budget_for`]).
    pub drop_estimate_db: f64,
    /// Measured: the narrow model and the reference against the truth.
    pub psnr_vs_truth_db: f64,
    pub reference_psnr_vs_truth_db: f64,
}

fn mse(a: &[[f64; 4]], b: &[[f64; 4]], mask: &[bool]) -> f64 {
    let (mut se, mut n) = (0.0, 0u64);
    for ((x, y), &keep) in a.iter().zip(b).zip(mask) {
        if keep {
            for c in 0..3 {
                se += (x[c] - y[c]) * (x[c] - y[c]);
            }
            n += 3;
        }
    }
    se / n.max(1) as f64
}

fn psnr(mse: f64) -> f64 {
    if mse > 0.0 {
        10.0 * (255.0 * 255.0 / mse).log10()
    } else {
        f64::INFINITY
    }
}

/// The image a replay is measured by: 8-bit levels for plain scenes, linear radiance · 255 of
/// the shaded pixels for shaded ones (as the sweep's quality columns).
fn measured(job: &TraceJob, model: &ModelConfig, mode: Mode) -> Result<(Vec<[f64; 4]>, Vec<bool>)> {
    Ok(in_measured_space(job, replay_mode(job, model, mode)?))
}

/// A replay's image in the measured space (see [`measured`]).
fn in_measured_space(
    job: &TraceJob,
    (frame, stats): (texsim_pipeline::Frame, super::replay::ReplayStats),
) -> (Vec<[f64; 4]>, Vec<bool>) {
    match stats.hdr {
        Some(hdr) if job.scene.has_effects() => (hdr, frame.covered),
        _ => (
            frame.rgba.iter().map(|p| p.map(|c| c as f64)).collect(),
            vec![true; frame.rgba.len()],
        ),
    }
}

/// The largest error against the reference that keeps the PSNR against the truth within `tol`
/// dB of the reference's when the narrowing's error is independent of the reference's own
/// (rounding noise against filtering error): MSE(M, T) ≈ MSE_R + e, so e ≤ MSE_R·(10^(tol/10) − 1).
/// The search decides by this estimate, free of the truth's sampling noise; the result is then
/// verified against the truth itself.
pub fn budget_for(reference_mse: f64, tolerance_db: f64) -> f64 {
    reference_mse * (10f64.powf(tolerance_db / 10.0) - 1.0)
}

/// The estimated drop an error `e` against a reference of truth error `r` causes.
pub fn drop_estimate(e: f64, r: f64) -> f64 {
    if r <= 0.0 {
        return if e > 0.0 { f64::INFINITY } else { 0.0 };
    }
    10.0 * (1.0 + e / r).log10()
}

/// The journal of evaluated candidates beside the output: one JSON line per candidate.
struct Journal {
    file: Mutex<File>,
    path: PathBuf,
}

impl Journal {
    fn open(output: &Path, fresh: bool) -> Result<(Journal, HashMap<String, Eval>)> {
        let mut name = output.file_name().unwrap_or_default().to_os_string();
        name.push(".journal");
        let path = output.with_file_name(name);
        let mut done = HashMap::new();
        if fresh && path.exists() {
            std::fs::remove_file(&path)
                .with_context(|| format!("cannot remove journal {}", path.display()))?;
        }
        if path.exists() {
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read journal {}", path.display()))?;
            for line in text.lines().filter(|l| !l.trim().is_empty()) {
                // A torn last line (the process died writing it) is evaluated again.
                if let Ok((id, e)) = serde_json::from_str::<(String, Eval)>(line) {
                    done.insert(id, e);
                }
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot open journal {}", path.display()))?;
        Ok((
            Journal {
                file: Mutex::new(file),
                path,
            },
            done,
        ))
    }

    fn append(&self, id: &str, e: &Eval) -> Result<()> {
        let mut line = serde_json::to_string(&(id, e))?;
        line.push('\n');
        let mut f = self.file.lock().unwrap_or_else(|e| e.into_inner());
        f.write_all(line.as_bytes())
            .and_then(|_| f.flush())
            .with_context(|| format!("cannot append to journal {}", self.path.display()))
    }
}

struct Search<'a> {
    traces: Vec<Prepared>,
    against: &'a str,
    journal: Journal,
    done: Mutex<HashMap<String, Eval>>,
    evaluations: Mutex<usize>,
    chain: Chain,
}

impl Search<'_> {
    /// Errors of a model on every trace (from the journal when it was evaluated before).
    fn eval(&self, model: &ModelConfig) -> Result<Eval> {
        let mut text = format!(
            "texsim-narrow/1\n{}\n{}\n",
            model_fingerprint(model)?,
            self.against
        );
        for t in &self.traces {
            text.push_str(&t.content);
            text.push('\n');
        }
        let id = format!("{:016x}", fnv1a(text.as_bytes()));
        if let Some(e) = self.done.lock().unwrap_or_else(|e| e.into_inner()).get(&id) {
            return Ok(e.clone());
        }
        let both = self
            .traces
            .iter()
            .map(|t| {
                let (img, _) = measured(&t.job, model, Mode::Fixed)?;
                Ok((
                    mse(&img, &t.reference, &t.mask),
                    mse(&img, &t.truth.rgba, &t.mask),
                ))
            })
            .collect::<Result<Vec<(f64, f64)>>>()?;
        let e = Eval {
            mse: both.iter().map(|b| b.0).collect(),
            truth_mse: both.iter().map(|b| b.1).collect(),
        };
        self.journal.append(&id, &e)?;
        self.done
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(id, e.clone());
        *self.evaluations.lock().unwrap_or_else(|e| e.into_inner()) += 1;
        Ok(e)
    }

    fn passes(&self, e: &Eval) -> bool {
        e.mse.iter().zip(&self.traces).all(|(m, t)| *m <= t.budget)
    }

    /// The measured check: against the truth, within the tolerance of the reference.
    fn verified(&self, e: &Eval, tolerance_db: f64) -> bool {
        let k = 10f64.powf(tolerance_db / 10.0);
        e.truth_mse
            .iter()
            .zip(&self.traces)
            .all(|(m, t)| *m <= t.reference_mse * k)
    }

    /// Whether `model` with `key = bits` is a valid model that passes.
    fn try_width(
        &self,
        model: &ModelConfig,
        key: &str,
        bits: i64,
    ) -> Result<Option<(ModelConfig, Eval)>> {
        let Ok(m) = model.with_overrides(&[format!("{key}={bits}")]) else {
            return Ok(None);
        };
        let e = self.eval(&m)?;
        Ok(self.passes(&e).then_some((m, e)))
    }

    fn gates(&self, m: &ModelConfig) -> f64 {
        model_cost(m, self.chain).totals.gates
    }
}

fn width_of(model: &ModelConfig, key: &str) -> Option<i64> {
    let t = toml::Value::Table(toml::Table::try_from(model).ok()?);
    key.split('.')
        .try_fold(&t, |v, k| v.get(k))
        .and_then(|v| v.as_integer())
}

pub fn narrow(opts: &NarrowOptions) -> Result<(NarrowSummary, String)> {
    if !(opts.tolerance_db.is_finite() && opts.tolerance_db > 0.0 && opts.tolerance_db <= 60.0) {
        bail!(
            "--tolerance {} is out of range (expected a number of dB in (0, 60])",
            opts.tolerance_db
        );
    }
    if opts.traces.is_empty() {
        bail!("narrow needs at least one trace");
    }
    let base = &opts.base;
    // What the candidates are measured against: a model or the float reference (as replay's
    // `--against`), or the truth itself (None).
    let reference = match opts.against.as_str() {
        "truth" => None,
        spec => Some(super::replay::Against::load(spec, base)?),
    };
    let mut traces = Vec::new();
    let mut shaded = false;
    for path in &opts.traces {
        let job = TraceJob::open(path)?;
        shaded |= job.scene.has_effects();
        let truth = truth_for(&job, &Default::default())?;
        let (base_img, mask) = measured(&job, base, Mode::Fixed)?;
        let t = &truth.image.rgba;
        let (reference_img, reference_mse, budget) = match &reference {
            None => {
                // The truth itself: the base's error may grow by tol dB.
                let b = mse(&base_img, t, &mask);
                (t.clone(), b, b * 10f64.powf(opts.tolerance_db / 10.0))
            }
            Some(a) => {
                let (img, _) = in_measured_space(&job, a.render(&job, base)?);
                let r = mse(&img, t, &mask);
                (img, r, budget_for(r, opts.tolerance_db))
            }
        };
        traces.push(Prepared {
            truth: truth.image.clone(),
            content: file_hash(path)?,
            job,
            reference: reference_img,
            mask,
            budget,
            reference_mse,
        });
    }
    let (journal, done) = Journal::open(&opts.output, opts.fresh)?;
    let search = Search {
        traces,
        against: &opts.against,
        journal,
        done: Mutex::new(done),
        evaluations: Mutex::new(0),
        chain: if shaded { Chain::Shaded } else { Chain::Colour },
    };
    let base_eval = search.eval(base)?;
    if !(search.passes(&base_eval) && search.verified(&base_eval, opts.tolerance_db)) {
        bail!(
            "the base model {} is itself outside the tolerance against {} (errors {:?}, budgets {:?}): narrowing cannot help; widen the base or the tolerance",
            base.name,
            opts.against,
            base_eval.mse,
            search.traces.iter().map(|t| t.budget).collect::<Vec<_>>()
        );
    }
    let base_gates = search.gates(base);
    // The keys: as given, or every width key whose narrowing lowers the cost.
    let keys: Vec<String> = if opts.keys.is_empty() {
        width_keys(base)
            .into_iter()
            .filter(|k| !k.starts_with("timing.") && !k.starts_with("cost."))
            .filter(|k| {
                let v = width_of(base, k).unwrap_or(0);
                base.with_overrides(&[format!("{k}={}", v - 1)])
                    .map(|m| search.gates(&m) < base_gates)
                    .unwrap_or(false)
            })
            .collect()
    } else {
        for k in &opts.keys {
            if width_of(base, k).is_none() {
                bail!(
                    "--keys: {k} is not a width key of model {} (see texsim models show)",
                    base.name
                );
            }
        }
        opts.keys.clone()
    };
    // One key at a time: the least width that passes, by bisection (the error is taken to grow
    // as a width shrinks; `docs/cost-model.md` says where that can fail).
    let minima: Vec<Result<(String, i64, i64)>> = keys
        .par_iter()
        .map(|k| {
            let top = width_of(base, k).unwrap_or(0);
            let (mut lo, mut hi) = (0i64, top); // lo fails (or is invalid), hi passes
            while hi - lo > 1 {
                let mid = (lo + hi) / 2;
                if search.try_width(base, k, mid)?.is_some() {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            Ok((k.clone(), top, hi))
        })
        .collect();
    let minima = minima.into_iter().collect::<Result<Vec<_>>>()?;
    let mut per_key = Vec::new();
    for (k, top, min) in &minima {
        let m = base.with_overrides(&[format!("{k}={min}")])?;
        let c0 = model_cost(base, search.chain).totals;
        let c1 = model_cost(&m, search.chain).totals;
        per_key.push(KeyResult {
            key: k.clone(),
            base_bits: *top,
            narrowed_bits: *min,
            gates_saved: c0.gates - c1.gates,
            storage_saved: c0.storage_bits as i64 - c1.storage_bits as i64,
        });
    }
    // Jointly: every minimum at once. Where they do not combine (their errors add), widen by one
    // bit the key whose own error, per gate its bit costs, is largest (each key's error alone at
    // its current width is measured once per width), until the joint model passes and the truth
    // confirms it. Two replays per step instead of one per key.
    let mut joint: BTreeMap<String, i64> = minima
        .iter()
        .filter(|(_, top, min)| min < top)
        .map(|(k, _, min)| (k.clone(), *min))
        .collect();
    let tops: HashMap<String, i64> = minima.iter().map(|(k, t, _)| (k.clone(), *t)).collect();
    let build = |j: &BTreeMap<String, i64>| -> Result<ModelConfig> {
        let sets: Vec<String> = j.iter().map(|(k, v)| format!("{k}={v}")).collect();
        Ok(base.with_overrides(&sets)?)
    };
    // A key's share of the budget alone (the worst trace), at a width.
    let share = |k: &str, v: i64| -> Result<f64> {
        let e = search.eval(&base.with_overrides(&[format!("{k}={v}")])?)?;
        Ok(e.mse
            .iter()
            .zip(&search.traces)
            .map(|(m, t)| m / t.budget.max(f64::MIN_POSITIVE))
            .fold(0.0f64, f64::max))
    };
    let mut widened = Vec::new();
    let mut model = build(&joint)?;
    let mut eval = search.eval(&model)?;
    while !(search.passes(&eval) && search.verified(&eval, opts.tolerance_db)) {
        let here = search.gates(&model);
        let mut best: Option<(f64, String)> = None;
        for (k, &v) in &joint {
            let mut j = joint.clone();
            j.insert(k.clone(), v + 1);
            let price = (search.gates(&build(&j)?) - here).max(1e-9);
            let score = share(k, v)? / price;
            // Ties go to the key first in name order (deterministic).
            if best.as_ref().is_none_or(|b| score > b.0) {
                best = Some((score, k.clone()));
            }
        }
        let Some((_, k)) = best else {
            bail!(
                "the joint search ran out of keys to widen (the base itself passes: this is a bug)"
            );
        };
        let v = joint[&k] + 1;
        if v >= tops[&k] {
            joint.remove(&k);
        } else {
            joint.insert(k.clone(), v);
        }
        model = build(&joint)?;
        eval = search.eval(&model)?;
        widened.push(format!("{k}={v}"));
    }
    let base_cost = model_cost(base, search.chain).totals;
    let narrow_cost = model_cost(&model, search.chain).totals;
    let summary = NarrowSummary {
        base: base.name.clone(),
        against: opts.against.clone(),
        tolerance_db: opts.tolerance_db,
        per_key,
        joint: joint.clone(),
        widened,
        base_gates: base_cost.gates,
        narrow_gates: narrow_cost.gates,
        base_storage_bits: base_cost.storage_bits,
        narrow_storage_bits: narrow_cost.storage_bits,
        traces: search
            .traces
            .iter()
            .zip(eval.mse.iter().zip(&eval.truth_mse))
            .map(|(t, (&m, &tm))| TraceResult {
                trace: t.job.path.display().to_string(),
                psnr_vs_reference_db: psnr(m),
                drop_estimate_db: match reference {
                    None => 10.0 * (m / t.reference_mse.max(f64::MIN_POSITIVE)).log10(),
                    _ => drop_estimate(m, t.reference_mse),
                },
                psnr_vs_truth_db: psnr(tm),
                reference_psnr_vs_truth_db: psnr(t.reference_mse),
            })
            .collect(),
        evaluations: *search.evaluations.lock().unwrap_or_else(|e| e.into_inner()),
    };
    // The model file: complete (every key resolved), named after its base, the search in its
    // header.
    let mut out = model.clone();
    out.name = format!("{}-narrow", base.name);
    out.description = format!(
        "{} narrowed within {} dB of {} on {} trace(s)",
        base.name,
        opts.tolerance_db,
        opts.against,
        opts.traces.len()
    );
    let mut text = format!(
        "# Written by texsim narrow: {} against {} at {} dB.\n",
        base.name, opts.against, opts.tolerance_db
    );
    for (k, v) in &joint {
        text.push_str(&format!(
            "#   {k}: {} -> {v}\n",
            width_of(base, k).unwrap_or(0)
        ));
    }
    text.push_str(&format!(
        "# gate equivalents {:.0} -> {:.0}, storage bits {} -> {}\n",
        base_cost.gates, narrow_cost.gates, base_cost.storage_bits, narrow_cost.storage_bits
    ));
    text.push_str(&out.to_toml());
    Ok((summary, text))
}

/// The table `narrow` prints: per key its base width, its minimum alone and its joint width,
/// and the gates and storage that key alone saves at its minimum.
pub fn render(s: &NarrowSummary) -> String {
    let mut t = format!(
        "narrow {} within {} dB of {}: {} evaluations\n\n{:<36} {:>5} {:>6} {:>6} {:>12} {:>10}\n",
        s.base,
        s.tolerance_db,
        s.against,
        s.evaluations,
        "key",
        "base",
        "alone",
        "joint",
        "GE saved",
        "storage"
    );
    for k in &s.per_key {
        let joint = s.joint.get(&k.key).copied().unwrap_or(k.base_bits);
        t.push_str(&format!(
            "{:<36} {:>5} {:>6} {:>6} {:>12.0} {:>10}\n",
            k.key, k.base_bits, k.narrowed_bits, joint, k.gates_saved, k.storage_saved
        ));
    }
    if !s.widened.is_empty() {
        t.push_str(&format!(
            "\nthe per-key minima did not combine: {} one-bit widenings to the joint widths\n",
            s.widened.len()
        ));
    }
    t.push_str(&format!(
        "\njoint: {} keys narrowed; gate equivalents {:.0} -> {:.0} ({:.1}% saved), storage bits {} -> {}\n",
        s.joint.len(),
        s.base_gates,
        s.narrow_gates,
        100.0 * (s.base_gates - s.narrow_gates) / s.base_gates.max(1.0),
        s.base_storage_bits,
        s.narrow_storage_bits
    ));
    for tr in &s.traces {
        t.push_str(&format!(
            "  {}: PSNR against {} {:.2} dB (estimated drop {:.3} dB); against the truth {:.3} dB, the reference {:.3} dB\n",
            tr.trace,
            s.against,
            tr.psnr_vs_reference_db,
            tr.drop_estimate_db,
            tr.psnr_vs_truth_db,
            tr.reference_psnr_vs_truth_db
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_is_the_tolerance_for_independent_errors() {
        for r in [0.5, 6.0, 40.0] {
            for tol in [0.05, 0.1, 1.0] {
                let e = budget_for(r, tol);
                assert!((drop_estimate(e, r) - tol).abs() < 1e-9);
                // Independent errors add their MSEs: the PSNR falls by exactly tol.
                assert!((psnr(r) - psnr(r + e) - tol).abs() < 1e-9);
            }
        }
        assert_eq!(drop_estimate(0.0, 0.0), 0.0);
    }
}
