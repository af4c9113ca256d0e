//! One run of a sweep (a trace through one model: compare against the float reference, a timed
//! replay, quality against the truth), its row, and the journal that makes a sweep resumable.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use texsim_models::config::{FilterKind, ModelConfig};

use super::grid::{fnv1a, fnv1a_update, FNV1A_START};
use super::truth_cache;
use crate::commands::compare::compare;
use crate::commands::replay::{
    diff_against, frame_quality, replay_mode, Against, Mode, ReplayStats,
};
use crate::replay::TraceJob;
use crate::scene::{record, EnvSpec, RecordOptions, Scene, TextureSpec};
use crate::trace::{open_trace, FragmentOrder, TraceChunk, TraceHeader};
use crate::truth::{render_truth, TruthImage, TruthOptions};
use texsim_pipeline::Frame;

/// Serialize f64 that may be infinite (a PSNR of an exact image) or NaN: JSON has no such
/// numbers, so they are written as the strings "inf", "-inf" and "nan".
pub mod real {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else if v.is_nan() {
            s.serialize_str("nan")
        } else if *v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum NumOrStr {
        Num(f64),
        Str(String),
        Null(()),
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(match NumOrStr::deserialize(d)? {
            NumOrStr::Num(x) => x,
            NumOrStr::Str(s) => match s.as_str() {
                "inf" => f64::INFINITY,
                "-inf" => f64::NEG_INFINITY,
                _ => f64::NAN,
            },
            NumOrStr::Null(()) => f64::NAN,
        })
    }
}

/// One row of a sweep: what ran and what it measured. Quality columns are NaN when the sweep
/// ran without a truth (`--no-truth`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Index in the run set (traces × models, grid order).
    pub run: usize,
    /// Hash of the trace's bytes, the complete model and the truth's scene: the journal's key
    /// (never a path or a name, so a changed trace or scene runs again).
    pub run_id: String,
    pub trace: String,
    pub scene: String,
    /// The grid key values of this run.
    pub values: BTreeMap<String, serde_json::Value>,
    /// `trilinear`, `footprint-N` or `ext-N`.
    pub filter: String,
    pub fragments: u64,
    /// Final RGBA8 colour bit-exact against the float reference.
    pub final_bit_exact_share: f64,
    pub final_arithmetic: u64,
    pub final_decision_flips: u64,
    pub final_unexplained: u64,
    /// Largest difference of `sampler.color` against the float reference, in its ULPs.
    pub color_max_ulp: f64,
    #[serde(with = "real")]
    pub psnr_db: f64,
    #[serde(with = "real")]
    pub band_psnr_db: f64,
    #[serde(with = "real")]
    pub mean_error: f64,
    #[serde(with = "real")]
    pub band_mean_error: f64,
    /// The float reference of the same model against the truth (the algorithm's own error).
    #[serde(with = "real")]
    pub float_psnr_db: f64,
    #[serde(with = "real")]
    pub float_band_psnr_db: f64,
    pub cycles_per_fragment: f64,
    pub total_cycles: u64,
    pub texel_reads_per_fragment: f64,
    pub probes_per_fragment: f64,
    pub l1_accesses: u64,
    pub l1_misses: u64,
    /// The second cache level's counters (0 without one; `default` reads older journals).
    #[serde(default)]
    pub l2_accesses: u64,
    #[serde(default)]
    pub l2_misses: u64,
    pub memory_bytes: u64,
    /// The hardware cost of the stages the trace uses: logic in gate equivalents, storage bits
    /// (`docs/cost-model.md`).
    pub gates: f64,
    pub storage_bits: u64,
    /// The image against the `--against` reference (`wide` by default): PSNR (linear radiance
    /// for shaded scenes, as `psnr_db`), the largest difference in output levels and the pixels
    /// that differ; `nan` / 0 without a reference.
    #[serde(with = "real")]
    pub against_psnr_db: f64,
    pub against_max_difference: u64,
    pub against_differing_pixels: u64,
    /// Saturation (or wrap) events of the timed replay, all signals.
    pub saturations: u64,
    /// The non-zero ones: `signal:count` joined by `;`.
    pub saturated_signals: String,
    /// The simulator's wall time for the whole run (compare and timed replay).
    pub wall_seconds: f64,
    /// The timed replay's own wall time.
    pub replay_wall_seconds: f64,
}

/// `x` rounded to 15 significant digits. The JSON reader (serde_json without its exact float
/// parser) reads such numbers back bit for bit, so rows from the journal or from a merged part
/// equal freshly computed ones.
pub fn sig15(x: f64) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    format!("{x:.14e}").parse().unwrap_or(x)
}

impl Row {
    /// Every real column rounded to 15 significant digits (see [`sig15`]).
    pub fn rounded(mut self) -> Row {
        for x in [
            &mut self.final_bit_exact_share,
            &mut self.color_max_ulp,
            &mut self.psnr_db,
            &mut self.band_psnr_db,
            &mut self.mean_error,
            &mut self.band_mean_error,
            &mut self.float_psnr_db,
            &mut self.float_band_psnr_db,
            &mut self.cycles_per_fragment,
            &mut self.texel_reads_per_fragment,
            &mut self.probes_per_fragment,
            &mut self.gates,
            &mut self.against_psnr_db,
            &mut self.wall_seconds,
            &mut self.replay_wall_seconds,
        ] {
            *x = sig15(*x);
        }
        self
    }

    /// Take the functional columns (those that [`measure_functional`] sets: compare, quality,
    /// `--against`) from a run of a model with the same functional part.
    pub fn take_functional(&mut self, from: &Row) {
        self.final_bit_exact_share = from.final_bit_exact_share;
        self.final_arithmetic = from.final_arithmetic;
        self.final_decision_flips = from.final_decision_flips;
        self.final_unexplained = from.final_unexplained;
        self.color_max_ulp = from.color_max_ulp;
        self.psnr_db = from.psnr_db;
        self.band_psnr_db = from.band_psnr_db;
        self.mean_error = from.mean_error;
        self.band_mean_error = from.band_mean_error;
        self.float_psnr_db = from.float_psnr_db;
        self.float_band_psnr_db = from.float_band_psnr_db;
        self.against_psnr_db = from.against_psnr_db;
        self.against_max_difference = from.against_max_difference;
        self.against_differing_pixels = from.against_differing_pixels;
    }

    /// The row without its wall-time columns (what must be identical between runs).
    pub fn without_wall_time(&self) -> Row {
        Row {
            wall_seconds: 0.0,
            replay_wall_seconds: 0.0,
            ..self.clone()
        }
    }
}

/// The filter label of a model.
pub fn filter_label(model: &ModelConfig) -> String {
    match model.filter.kind {
        FilterKind::Trilinear => "trilinear".into(),
        FilterKind::Footprint => format!("footprint-{}", model.filter.max_probes),
        FilterKind::Ext => format!("ext-{}", model.filter.max_probes),
        FilterKind::Ewa => "ewa".into(),
    }
}

/// The journal key of a run: the content of everything it depends on.
pub fn run_id(
    trace_content: &str,
    model_fingerprint: &str,
    truth_key: Option<&str>,
    against: Option<&str>,
) -> String {
    let text = format!(
        "texsim-sweep-run/3\n{trace_content}\n{model_fingerprint}\n{}\n{}\n",
        truth_key.unwrap_or("no truth"),
        against.unwrap_or("against nothing")
    );
    format!("{:016x}", fnv1a(text.as_bytes()))
}

/// FNV-1a of a file's bytes (hex), read in pieces.
pub fn file_hash(path: &Path) -> Result<String> {
    use std::io::Read;
    crate::limits::check_regular(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mut f = File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut h = FNV1A_START;
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f
            .read(&mut buf)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            return Ok(format!("{h:016x}"));
        }
        h = fnv1a_update(h, &buf[..n]);
    }
}

/// A trace opened once for all its runs, with its truth: a trace given on the command line, or
/// one recorded from its scene in another fragment order (`trace.order`).
pub struct PreparedTrace {
    /// The path as given on the command line (shown in the rows, not part of the run id); a
    /// recorded trace has the name of the trace it was recorded for.
    pub name: String,
    pub job: TraceJob,
    /// Hash of the trace file's bytes (of the recorded trace's, for one recorded).
    pub content: String,
    pub truth: Option<PreparedTruth>,
}

/// The ground truth of a trace, and what identifies it.
#[derive(Clone)]
pub struct PreparedTruth {
    pub image: Arc<TruthImage>,
    /// Hash of the scene's text, the header's content (textures, materials, resolution) and
    /// the truth's options, or of a `--truth` file's bytes: the truth cache's key, part of the
    /// run id.
    pub key: String,
    /// Where the scene came from (a file, or a built-in name), or the truth file, for messages.
    pub scene: String,
    pub origin: TruthOrigin,
}

/// How a sweep got a truth.
#[derive(Clone, Debug, PartialEq)]
pub enum TruthOrigin {
    /// Rendered now, in this many seconds (and stored in the disk cache, if any, at this path).
    Rendered(f64, Option<PathBuf>),
    /// Rendered earlier by this process.
    Memory,
    /// Read from the disk cache.
    Disk(PathBuf),
    /// Read from a `--truth` file.
    File(PathBuf),
}

/// Where a sweep's truths come from besides the scenes beside the traces.
#[derive(Clone, Debug, Default)]
pub struct TruthSources {
    /// Scene files tried first for every trace (`--scene`), before those beside it.
    pub scenes: Vec<PathBuf>,
    /// The truth cache's directory (`--truth-cache`); `None`: the truths live in memory only.
    pub cache_dir: Option<PathBuf>,
}

/// Truths by [`PreparedTruth::key`].
type TruthCache = Mutex<HashMap<String, Arc<TruthImage>>>;

fn truth_cache() -> &'static TruthCache {
    static CACHE: OnceLock<TruthCache> = OnceLock::new();
    CACHE.get_or_init(Default::default)
}

/// A header with its texture and environment sources blanked: what a scene recorded elsewhere
/// (or from its built-in copy) must give again.
fn without_sources(h: &TraceHeader) -> TraceHeader {
    let mut h = h.clone();
    for t in &mut h.textures {
        t.source = TextureSpec::File {
            path: String::new(),
        };
    }
    if let Some(e) = &mut h.environment {
        e.source = EnvSpec::File {
            path: String::new(),
        };
    }
    h
}

/// Whether recording `scene` gives the trace's content (header up to its file paths, every
/// primitive and quad).
fn records_to(scene: &Scene, job: &TraceJob) -> Result<bool> {
    let h = &job.header;
    let textures = scene.load_textures()?;
    let dir = job.path.parent().unwrap_or(Path::new("")).to_path_buf();
    let rec = record(
        scene,
        &textures,
        &RecordOptions {
            order: Some(h.order),
            trace_dir: Some(dir),
        },
    )?;
    if without_sources(&rec.header) != without_sources(h) {
        return Ok(false);
    }
    let mut reader = open_trace(&job.path)?;
    let (mut p, mut q) = (0, 0);
    while let Some(chunk) = reader.next_chunk()? {
        let same = match chunk {
            TraceChunk::Primitives(ps) => {
                p += ps.len();
                rec.primitives.get(p - ps.len()..p) == Some(ps)
            }
            TraceChunk::Quads(qs) => {
                q += qs.len();
                rec.quads.get(q - qs.len()..q) == Some(qs)
            }
        };
        if !same {
            return Ok(false);
        }
    }
    Ok(p == rec.primitives.len() && q == rec.quads.len())
}

/// The scenes a trace may have been recorded from, in the order they are tried: the `--scene`
/// files, a scene file
/// named like the trace's scene beside the trace (or in `scenes/` beside it), then the built-in
/// scene of that name. Each is (label, text, directory its paths are relative to, built-in).
fn scene_candidates(
    job: &TraceJob,
    given: &[PathBuf],
) -> Result<Vec<(String, String, PathBuf, bool)>> {
    let name = &job.header.scene_name;
    let mut out = Vec::new();
    for p in given {
        let text = crate::limits::read_text(p, "scene file")?;
        let base = p.parent().unwrap_or(Path::new("")).to_path_buf();
        out.push((format!("--scene {}", p.display()), text, base, false));
    }
    // A name from the header is not a path: no separators, no `..`.
    let plain = !name.is_empty() && !name.contains(['/', '\\']) && name != ".." && name != ".";
    if plain {
        let dir = job.path.parent().unwrap_or(Path::new(""));
        for p in [
            dir.join(format!("{name}.toml")),
            dir.join("scenes").join(format!("{name}.toml")),
        ] {
            if p.exists() {
                let text = crate::limits::read_text(&p, "scene file")?;
                let base = p.parent().unwrap_or(Path::new("")).to_path_buf();
                out.push((format!("scene file {}", p.display()), text, base, false));
            }
        }
    }
    if let Some(text) = crate::scene::builtin_scene(name) {
        out.push((
            format!("built-in scene `{name}`"),
            text.to_string(),
            PathBuf::new(),
            true,
        ));
    }
    Ok(out)
}

/// The key of a truth: the scene's text, the header without its file paths and fragment
/// order (the texture and environment content hashes, materials, resolution stay; the truth
/// does not depend on the order quads were rasterized in) and the truth options.
fn truth_key(scene_text: &str, h: &TraceHeader, opts: &TruthOptions) -> Result<String> {
    let mut h = without_sources(h);
    h.order = Default::default();
    let key_text = format!(
        "texsim-truth/2\n{scene_text}\n{}\n{opts:?}\n",
        serde_json::to_string(&h)?
    );
    Ok(format!("{:016x}", fnv1a(key_text.as_bytes())))
}

/// A scene that records to exactly a trace: where it came from, its text, and the scene (at
/// the trace's resolution).
pub struct FoundScene {
    /// `--scene FILE`, `scene file PATH` or `built-in scene `NAME``, for messages.
    pub label: String,
    pub text: String,
    pub scene: Scene,
}

/// The first candidate scene (see [`scene_candidates`]) that records to exactly this trace, or
/// each candidate tried and why it was not taken.
pub fn find_scene(
    job: &TraceJob,
    given: &[PathBuf],
) -> Result<std::result::Result<FoundScene, Vec<String>>> {
    let h = &job.header;
    let mut tried = Vec::new();
    for (label, text, base, builtin) in scene_candidates(job, given)? {
        let parsed = if builtin {
            Scene::builtin(&h.scene_name, &text)
        } else {
            Scene::from_toml_str(&text, &base)
        };
        // A trace recorded at another resolution than the scene file's: the same camera, resized.
        let scene = parsed.and_then(|s| {
            if (s.width, s.height) != (h.width, h.height) {
                s.with_resolution(h.width, h.height)
            } else {
                Ok(s)
            }
        });
        let matched = scene.and_then(|s| records_to(&s, job).map(|m| (s, m)));
        match matched {
            Ok((scene, true)) => return Ok(Ok(FoundScene { label, text, scene })),
            Ok((_, false)) => tried.push(format!("{label} records another trace")),
            Err(e) => tried.push(format!("{label}: {e:#}")),
        }
    }
    Ok(Err(tried))
}

/// Why no candidate scene was taken, for an error message.
pub fn no_scene_reason(tried: &[String]) -> String {
    if tried.is_empty() {
        "there is no scene file beside the trace and no built-in scene of that name".to_string()
    } else {
        tried.join("; ")
    }
}

/// The truth of a trace's scene: the first candidate scene (see [`scene_candidates`]) that
/// records to exactly this trace, rendered once per process and content, and once per
/// content across processes with a disk cache.
pub fn truth_for(job: &TraceJob, sources: &TruthSources) -> Result<PreparedTruth> {
    match find_scene(job, &sources.scenes)? {
        Ok(found) => truth_of_scene(job, &found, sources),
        Err(tried) => Err(no_truth_scene(job, &tried)),
    }
}

/// The error of a truth whose scene was not found ([`find_scene`]'s candidates and why).
pub fn no_truth_scene(job: &TraceJob, tried: &[String]) -> anyhow::Error {
    let name = crate::trace::escape_text(&job.header.scene_name);
    anyhow::anyhow!(
        "the ground truth of trace {} needs the scene `{name}` it was recorded from, and no candidate records to this trace ({}); put that scene file beside the trace as {name}.toml, name it with --scene FILE, give a rendered truth with --truth FILE, or use --no-truth",
        job.path.display(),
        no_scene_reason(tried)
    )
}

/// The truth of a trace from the scene it was recorded from ([`find_scene`]).
pub fn truth_of_scene(
    job: &TraceJob,
    found: &FoundScene,
    sources: &TruthSources,
) -> Result<PreparedTruth> {
    let h = &job.header;
    let scene = &found.scene;
    let opts = TruthOptions::default();
    let key = truth_key(&found.text, h, &opts)?;
    // Held while rendering, so that concurrent sweeps render a truth once.
    let mut cache = truth_cache().lock().unwrap_or_else(|e| e.into_inner());
    let (image, origin) = match cache.get(&key) {
        Some(t) => (t.clone(), TruthOrigin::Memory),
        None => {
            let disk = sources
                .cache_dir
                .as_deref()
                .and_then(|d| truth_cache::load(d, &key, h.width, h.height).map(|t| (d, t)));
            let (t, origin) = match disk {
                Some((d, t)) => (t, TruthOrigin::Disk(truth_cache::path_of(d, &key))),
                None => {
                    let start = Instant::now();
                    let textures = scene.load_textures()?;
                    let t = render_truth(scene, &textures, &opts)?;
                    let secs = start.elapsed().as_secs_f64();
                    let stored = match &sources.cache_dir {
                        Some(d) => truth_cache::store(d, &key, &t)?,
                        None => None,
                    };
                    (t, TruthOrigin::Rendered(secs, stored))
                }
            };
            let t = Arc::new(t);
            cache.insert(key.clone(), t.clone());
            (t, origin)
        }
    };
    Ok(PreparedTruth {
        image,
        key,
        scene: found.label.clone(),
        origin,
    })
}

/// Record a trace's scene ([`find_scene`]) again in another fragment order, into the file
/// `path`: the header's texture and environment paths are relative to the given trace's
/// directory (as `texsim record SCENE --order ORDER` writing beside that trace gives them, so
/// the bytes are the same as that command's, and the same on every run). The recording must
/// be of the same scene: the same header as the trace's but for the order (the content the
/// truth's key hashes), the same primitives, as many quads. Returns the trace, opened.
pub fn record_in_order(
    job: &TraceJob,
    found: &FoundScene,
    order: FragmentOrder,
    path: &Path,
) -> Result<TraceJob> {
    let dir = job.path.parent().unwrap_or(Path::new("")).to_path_buf();
    let textures = found.scene.load_textures()?;
    let rec = record(
        &found.scene,
        &textures,
        &RecordOptions {
            order: Some(order),
            trace_dir: Some(dir.clone()),
        },
    )?;
    let content = |h: &TraceHeader| {
        let mut h = without_sources(h);
        h.order = Default::default();
        h
    };
    if content(&rec.header) != content(&job.header) {
        anyhow::bail!(
            "{} recorded in {} order is not the scene of trace {} (its header differs in more than the order)",
            found.label,
            super::grid::order_name(order),
            job.path.display()
        );
    }
    let mut reader = open_trace(&job.path)?;
    let mut p = 0;
    while let Some(chunk) = reader.next_chunk()? {
        if let TraceChunk::Primitives(ps) = chunk {
            p += ps.len();
            if rec.primitives.get(p - ps.len()..p) != Some(ps) {
                anyhow::bail!(
                    "{} recorded in {} order is not the scene of trace {} (its primitives differ)",
                    found.label,
                    super::grid::order_name(order),
                    job.path.display()
                );
            }
        }
    }
    if p != rec.primitives.len() || rec.header.quad_count != job.header.quad_count {
        anyhow::bail!(
            "{} recorded in {} order is not the scene of trace {} (another number of primitives or quads)",
            found.label,
            super::grid::order_name(order),
            job.path.display()
        );
    }
    crate::cleanup::register(path);
    let written = File::create(path)
        .map_err(anyhow::Error::from)
        .and_then(|f| {
            let mut w = std::io::BufWriter::new(f);
            crate::scene::write_trace(&rec, &mut w)?;
            w.flush()?;
            Ok(())
        })
        .with_context(|| format!("cannot write the recorded trace {}", path.display()));
    written?;
    let header = open_trace(path)
        .with_context(|| format!("cannot read the recorded trace {}", path.display()))?
        .header()
        .clone();
    let scene = crate::replay::scene_data_with(&header, &dir, &[]).with_context(|| {
        format!(
            "trace {} in {} order",
            job.path.display(),
            super::grid::order_name(order)
        )
    })?;
    Ok(TraceJob {
        path: path.to_path_buf(),
        header,
        scene,
    })
}

/// A truth given as a file (`texsim truth SCENE -o TRUTH.exr`): nothing is rendered; its key
/// is the file's content, so another file gives other run ids.
pub fn truth_from_file(job: &TraceJob, path: &Path) -> Result<PreparedTruth> {
    let h = &job.header;
    let rgba = crate::commands::replay::load_truth(path, h.width, h.height)
        .with_context(|| format!("--truth {}", path.display()))?;
    let key = format!(
        "{:016x}",
        fnv1a(format!("texsim-truth-file/1\n{}\n", file_hash(path)?).as_bytes())
    );
    Ok(PreparedTruth {
        image: Arc::new(TruthImage {
            width: h.width,
            height: h.height,
            rgba,
            samples_total: 0,
            samples_max_per_pixel: 0,
        }),
        key,
        scene: format!("truth file {}", path.display()),
        origin: TruthOrigin::File(path.to_path_buf()),
    })
}

/// A reference model's functional replay of a trace, once per process, trace content and model.
fn reference_frame(trace: &PreparedTrace, m: &ModelConfig) -> Result<Arc<(Frame, ReplayStats)>> {
    type Cache = Mutex<HashMap<String, Arc<(Frame, ReplayStats)>>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let key = format!("{}\n{}", trace.content, super::grid::model_fingerprint(m)?);
    if let Some(r) = CACHE
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .get(&key)
    {
        return Ok(r.clone());
    }
    let r = Arc::new(replay_mode(&trace.job, m, Mode::Fixed).context("reference replay")?);
    CACHE
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(key, r.clone());
    Ok(r)
}

/// What a run measured that depends only on its model's functional part
/// (`ModelConfig::functional_part`): the image it was measured on (a hash), and the row whose
/// functional columns ([`Row::take_functional`]) every model with that functional part shares.
#[derive(Clone, Debug)]
pub struct Functional {
    pub image: u64,
    pub row: Row,
}

/// A hash of what a timed replay drew: the RGBA8 pixels, the coverage and, for a shaded
/// scene, the linear radiance (which its quality is measured on).
fn image_hash(frame: &Frame, hdr: Option<&[[f64; 4]]>) -> u64 {
    let mut h = fnv1a_update(FNV1A_START, &frame.width.to_le_bytes());
    h = fnv1a_update(h, &frame.height.to_le_bytes());
    for (p, c) in frame.rgba.iter().zip(&frame.covered) {
        h = fnv1a_update(h, p);
        h = fnv1a_update(h, &[*c as u8]);
    }
    for p in hdr.unwrap_or_default() {
        for x in p {
            h = fnv1a_update(h, &x.to_bits().to_le_bytes());
        }
    }
    h
}

/// Run one (trace, model) and measure it. With `reuse` (a run of a model with the same
/// functional part), only the timed replay runs: the compare, the float reference, the
/// quality and the image against the reference are taken from `reuse`, after checking that
/// the timed replay drew the same image bit for bit.
pub fn run_one(
    trace: &PreparedTrace,
    model: &ModelConfig,
    against: Option<&str>,
    run: usize,
    run_id: String,
    values: BTreeMap<String, serde_json::Value>,
    reuse: Option<&Functional>,
) -> Result<(Row, Functional)> {
    let start = Instant::now();
    let (frame, stats) = replay_mode(&trace.job, model, Mode::Timed).context("timed replay")?;
    let image = image_hash(&frame, stats.hdr.as_deref());
    if let Some(f) = reuse {
        if f.image != image {
            anyhow::bail!(
                "the timed replay drew another image than run {} of the same functional model: a key under `timing` or `cost`, or the fragment order, changed the image, which none may (a simulator bug; `--no-reuse` measures every run in full)",
                f.row.run
            );
        }
    }
    let timing = stats
        .timing
        .as_ref()
        .context("the timed replay gave no timing report")?;
    let nan = f64::NAN;
    let c = &stats.counters;
    let frags = c.sampler.fragments.max(1) as f64;
    let mut row = Row {
        run,
        run_id,
        trace: trace.name.clone(),
        scene: trace.job.header.scene_name.clone(),
        values,
        filter: filter_label(model),
        fragments: c.sampler.fragments,
        final_bit_exact_share: nan,
        final_arithmetic: 0,
        final_decision_flips: 0,
        final_unexplained: 0,
        color_max_ulp: nan,
        psnr_db: nan,
        band_psnr_db: nan,
        mean_error: nan,
        band_mean_error: nan,
        float_psnr_db: nan,
        float_band_psnr_db: nan,
        cycles_per_fragment: timing.cycles_per_fragment,
        total_cycles: timing.total_cycles,
        texel_reads_per_fragment: c.sampler.work.texel_reads as f64 / frags,
        probes_per_fragment: c.sampler.work.probes as f64 / frags,
        l1_accesses: timing.l1.accesses,
        l1_misses: timing.l1.misses,
        l2_accesses: timing.l2.as_ref().map_or(0, |l| l.accesses),
        l2_misses: timing.l2.as_ref().map_or(0, |l| l.misses),
        memory_bytes: timing.memory.bytes,
        gates: stats.cost.gates,
        storage_bits: stats.cost.storage_bits,
        against_psnr_db: nan,
        against_max_difference: 0,
        against_differing_pixels: 0,
        saturations: c.saturations.total(),
        saturated_signals: c
            .saturations
            .named()
            .iter()
            .map(|(n, v)| format!("{n}:{v}"))
            .collect::<Vec<_>>()
            .join(";"),
        wall_seconds: 0.0,
        replay_wall_seconds: stats.wall_seconds,
    };
    match reuse {
        Some(f) => row.take_functional(&f.row),
        None => measure_functional(trace, model, against, &frame, &stats, &mut row)?,
    }
    row.wall_seconds = start.elapsed().as_secs_f64();
    let row = row.rounded();
    Ok((row.clone(), Functional { image, row }))
}

/// The functional columns of a run: the compare against the float reference, the quality of
/// the image and of the float reference against the truth, the image against `--against`.
fn measure_functional(
    trace: &PreparedTrace,
    model: &ModelConfig,
    against: Option<&str>,
    frame: &Frame,
    stats: &ReplayStats,
    row: &mut Row,
) -> Result<()> {
    let cmp = compare(&trace.job, model).context("compare")?;
    // Shaded scenes are measured in linear radiance, the band being the far half of the
    // surface (`docs/effects.md`); plain ones in 8-bit levels with the horizon band.
    let truth = trace.truth.as_ref().map(|t| &t.image);
    let (q, fq) = match (truth, &stats.hdr) {
        (Some(t), Some(hdr)) => {
            let (_, rs) = replay_mode(&trace.job, model, Mode::Reference).context("reference")?;
            let float_hdr = rs.hdr.context("the reference kept no radiance")?;
            let r = |img: &[[f64; 4]]| {
                let r = crate::quality::radiance_quality(frame.width, img, &t.rgba, &frame.covered);
                crate::quality::QualityReport {
                    whole: r.whole,
                    horizon_band: r.far_half,
                    band_rows: r.far_rows,
                    ..Default::default()
                }
            };
            (Some(r(hdr)), Some(r(&float_hdr)))
        }
        (Some(t), None) => (
            Some(frame_quality(frame, &t.rgba)),
            Some(frame_quality(&cmp.float, &t.rgba)),
        ),
        (None, _) => (None, None),
    };
    let diff = match against {
        Some(spec) => {
            let a = Against::load(spec, model)?;
            let reference = match &a {
                Against::Float => Arc::new(
                    replay_mode(&trace.job, model, Mode::Reference).context("float reference")?,
                ),
                Against::Model(m) => reference_frame(trace, m)?,
            };
            Some(diff_against(&a.label(), frame, stats, &reference))
        }
        None => None,
    };
    let r = &cmp.report;
    let nan = f64::NAN;
    row.final_bit_exact_share = r.final_color.bit_exact_share;
    row.final_arithmetic = r.final_color.arithmetic;
    row.final_decision_flips = r.final_color.decision_flip;
    row.final_unexplained = r.final_color.unexplained;
    row.color_max_ulp = r.signal("sampler.color").map(|s| s.max_ulp).unwrap_or(nan);
    if let (Some(q), Some(fq)) = (q, fq) {
        row.psnr_db = q.whole.psnr_db;
        row.band_psnr_db = q.horizon_band.psnr_db;
        row.mean_error = q.whole.mean_abs_error;
        row.band_mean_error = q.horizon_band.mean_abs_error;
        row.float_psnr_db = fq.whole.psnr_db;
        row.float_band_psnr_db = fq.horizon_band.psnr_db;
    }
    if let Some(d) = diff {
        row.against_psnr_db = d.radiance_psnr_db.unwrap_or(d.psnr_db);
        row.against_max_difference = d.max_difference as u64;
        row.against_differing_pixels = d.differing_pixels;
    }
    Ok(())
}

/// The journal: one JSON row per finished run, appended as runs finish, so that an interrupted
/// sweep rerun with the same arguments skips them. It is kept after the sweep (rerunning is then
/// instant); `--fresh` discards it.
pub struct Journal {
    pub path: PathBuf,
    file: Mutex<File>,
}

impl Journal {
    /// The journal beside an output file: `RESULTS.csv.journal`.
    pub fn path_for(output: &Path) -> PathBuf {
        let mut name = output.file_name().unwrap_or_default().to_os_string();
        name.push(".journal");
        output.with_file_name(name)
    }

    /// Open (or create) a journal and read its finished rows by run id. A torn last line (the
    /// process died while writing it) is dropped and the file rewritten without it.
    pub fn open(path: &Path, fresh: bool) -> Result<(Journal, HashMap<String, Row>)> {
        let mut done = HashMap::new();
        if fresh && path.exists() {
            std::fs::remove_file(path)
                .with_context(|| format!("cannot remove journal {}", path.display()))?;
        }
        if path.exists() {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read journal {}", path.display()))?;
            let mut good = String::new();
            let mut torn = false;
            for (n, line) in text.split_inclusive('\n').enumerate() {
                let complete = line.ends_with('\n');
                match serde_json::from_str::<Row>(line.trim_end()) {
                    Ok(row) if complete => {
                        good.push_str(line);
                        done.insert(row.run_id.clone(), row);
                    }
                    _ if line.trim().is_empty() => {}
                    Ok(_) => torn = true,
                    Err(_) if !complete => torn = true,
                    Err(e) => anyhow::bail!(
                        "journal {} line {}: {e} (remove it or rerun with --fresh)",
                        path.display(),
                        n + 1
                    ),
                }
            }
            if torn {
                crate::atomic::write_atomic_bytes(path, good.as_bytes())?;
            }
        } else if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create directory {}", dir.display()))?;
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("cannot open journal {}", path.display()))?;
        Ok((
            Journal {
                path: path.to_path_buf(),
                file: Mutex::new(file),
            },
            done,
        ))
    }

    /// Append a finished row (one write of one line, flushed).
    pub fn append(&self, row: &Row) -> Result<()> {
        let mut line = serde_json::to_string(row)?;
        line.push('\n');
        let mut f = self.file.lock().unwrap();
        f.write_all(line.as_bytes())
            .and_then(|_| f.flush())
            .with_context(|| format!("cannot append to journal {}", self.path.display()))
    }
}
