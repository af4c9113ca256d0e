//! `texsim fuzz-trace TRACE --count N --seed S`: a seeded mutation test of the trace reader and
//! the replay behind it.
//!
//! Each mutant is the valid trace with one to three mutations stacked: bit flips, byte and word
//! overwrites (interesting integers and floats: 0, ±1, 2³¹, NaN, ±∞, denormals), truncations
//! (at chunk boundaries and anywhere), insertions, deletions, chunk duplication, deletion and
//! swaps, garbage after the END chunk, and edits of the header JSON (a field replaced by an
//! absurd value, removed, or an unknown field added). Half of the mutants then get their chunk
//! checksums repaired, so that the semantic validation behind the CRC is exercised too.
//!
//! Every mutant goes through the trace reader in memory; a mutant the reader accepts goes
//! through texture recreation (content hashes) and a full fixed-point replay
//! (`texsim_pipeline::fixed_replay`). Everything runs under `catch_unwind`; the report counts
//! refusals by kind, accepted mutants (content-identical to the original, or different but
//! valid and replayed), and panics, which must be zero. `docs/hostile-input.md` has the numbers.

use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Cursor;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::Value;
use texsim_models::config::ModelConfig;
use texsim_models::stages::setup::SetupInput;
use texsim_pipeline::{fixed_replay, PrimitiveIn, QuadIn, SceneData, Stages};

use crate::replay::scene_data;
use crate::scene::TextureSpec;
use crate::trace::{
    encode_chunk, encode_primitive, encode_quad, reseal_checksums, TraceError, TraceHeader,
    TraceItem, TraceReader, CHUNK_CRC_SIZE, CHUNK_HEADER_SIZE, PREAMBLE_SIZE, TAG_HEAD,
};

/// Mutants whose frame or textures exceed this many pixels are read but not replayed (the
/// fuzzer's own memory and time budget; the CLI replays them).
const REPLAY_PIXEL_LIMIT: u64 = 1 << 22;

/// What to run.
#[derive(Clone, Debug)]
pub struct FuzzOptions {
    pub count: u64,
    pub seed: u64,
    /// The model accepted mutants are replayed with.
    pub model: ModelConfig,
}

/// A seed from the clock (printed in the report, so any run can be repeated).
pub fn clock_seed() -> u64 {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0x5eed);
    SplitMix(t).next_u64()
}

/// SplitMix64: small, seedable, good enough for choosing mutations.
#[derive(Clone, Debug)]
pub struct SplitMix(pub u64);

impl SplitMix {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }

    fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len() as u64) as usize]
    }

    fn chance(&mut self, num: u64, den: u64) -> bool {
        self.below(den) < num
    }
}

/// A panic caught while processing a mutant.
#[derive(Clone, Debug)]
pub struct PanicRecord {
    /// Index of the mutant (0-based); with the seed it reproduces the mutant.
    pub mutant: u64,
    pub mutations: String,
    pub message: String,
}

/// What a fuzz run found.
#[derive(Clone, Debug, Default)]
pub struct FuzzReport {
    pub trace: String,
    pub seed: u64,
    pub count: u64,
    /// Size of the original trace.
    pub bytes: usize,
    /// How often each mutation was applied.
    pub mutations: BTreeMap<&'static str, u64>,
    /// Mutants refused by the trace reader, by `TraceError` variant.
    pub refused: BTreeMap<String, u64>,
    /// Mutants the reader accepted but replay refused (stale texture, model, pipeline), by kind.
    pub refused_at_replay: BTreeMap<String, u64>,
    /// Accepted mutants whose header and items are bit-identical to the original.
    pub accepted_identical: u64,
    /// Accepted mutants with different content (a valid trace).
    pub accepted_different: u64,
    /// Of those, without a checksum repair, by the mutation that produced them.
    pub accepted_different_unrepaired: BTreeMap<String, u64>,
    /// Accepted mutants replayed to the end through the fixed-point pipeline.
    pub replayed: u64,
    /// Accepted mutants not replayed because their frame or a texture is larger than the limit.
    pub too_large_to_replay: u64,
    pub panics: Vec<PanicRecord>,
    /// The first message of every refusal kind (reader and replay), for the report.
    pub examples: BTreeMap<String, String>,
    pub wall_seconds: f64,
}

impl FuzzReport {
    pub fn refused_total(&self) -> u64 {
        self.refused.values().sum()
    }

    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "fuzz-trace {} ({} bytes): {} mutants, seed {}",
            self.trace, self.bytes, self.count, self.seed
        );
        let list = |m: &BTreeMap<String, u64>| {
            let mut v: Vec<_> = m.iter().collect();
            v.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
            v.iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let muts: BTreeMap<String, u64> = self
            .mutations
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect();
        let _ = writeln!(s, "  mutations applied: {}", list(&muts));
        let _ = writeln!(
            s,
            "  refused by the reader: {} ({})",
            self.refused_total(),
            list(&self.refused)
        );
        let at_replay: u64 = self.refused_at_replay.values().sum();
        let _ = writeln!(
            s,
            "  accepted by the reader: {} (content-identical {}, different but valid {})",
            self.accepted_identical + self.accepted_different,
            self.accepted_identical,
            self.accepted_different
        );
        if !self.accepted_different_unrepaired.is_empty() {
            let _ = writeln!(
                s,
                "    different content without a checksum repair or header edit: {}",
                list(&self.accepted_different_unrepaired)
            );
        }
        let _ = writeln!(
            s,
            "  replayed in full: {}; refused at replay: {at_replay}{}; too large to replay here: {}",
            self.replayed,
            if at_replay > 0 {
                format!(" ({})", list(&self.refused_at_replay))
            } else {
                String::new()
            },
            self.too_large_to_replay
        );
        if !self.examples.is_empty() {
            let _ = writeln!(s, "  first message of each kind:");
            for (k, m) in &self.examples {
                let short: String = m.chars().take(220).collect();
                let _ = writeln!(s, "    {k}: {short}");
            }
        }
        let _ = writeln!(s, "  panics: {}", self.panics.len());
        for p in self.panics.iter().take(10) {
            let _ = writeln!(
                s,
                "    PANIC mutant {} [{}]: {}",
                p.mutant, p.mutations, p.message
            );
        }
        let rate = self.count as f64 / self.wall_seconds.max(1e-9);
        let _ = writeln!(
            s,
            "  wall time {:.2} s ({rate:.0} mutants/s)",
            self.wall_seconds
        );
        s
    }
}

// ---------------------------------------------------------------------------------------------
// Panic capture: a hook installed once that records the message of panics on a fuzzing thread
// (instead of printing them) and defers to the previous hook everywhere else.

thread_local! {
    static FUZZING: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

fn install_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if FUZZING.with(Cell::get) {
                let msg = match info.payload().downcast_ref::<&str>() {
                    Some(s) => s.to_string(),
                    None => info
                        .payload()
                        .downcast_ref::<String>()
                        .cloned()
                        .unwrap_or_else(|| "(non-string panic payload)".into()),
                };
                let at = info
                    .location()
                    .map(|l| format!(" at {}:{}", l.file(), l.line()))
                    .unwrap_or_default();
                LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{msg}{at}")));
            } else {
                prev(info);
            }
        }));
    });
}

// ---------------------------------------------------------------------------------------------
// Mutations.

/// Chunk frames of a (possibly damaged) trace: (start, end) of every chunk that fits.
fn frames(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = PREAMBLE_SIZE;
    while at + CHUNK_HEADER_SIZE <= bytes.len() {
        let len = u32::from_le_bytes([bytes[at + 4], bytes[at + 5], bytes[at + 6], bytes[at + 7]])
            as usize;
        let end = match at
            .checked_add(CHUNK_HEADER_SIZE + CHUNK_CRC_SIZE)
            .and_then(|x| x.checked_add(len))
        {
            Some(e) if e <= bytes.len() => e,
            _ => break,
        };
        out.push((at, end));
        at = end;
    }
    out
}

/// Recompute the CRC of every chunk that fits (a mutation "behind a valid checksum").
fn repair_checksums(bytes: &mut [u8]) {
    reseal_checksums(bytes);
}

const INTERESTING_U32: &[u32] = &[
    0,
    1,
    2,
    3,
    4,
    8,
    9,
    16,
    74,
    255,
    256,
    4095,
    4096,
    4097,
    16383,
    16384,
    16385,
    65535,
    65536,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
    1 << 20,
    (1 << 20) + 1,
    16 << 20,
    (16 << 20) + 1,
];

const INTERESTING_F32: &[f32] = &[
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1e-45,
    -1e-45,
    f32::MIN_POSITIVE,
    f32::MAX,
    f32::MIN,
    1e20,
    -1e20,
    65536.0,
    1e-20,
];

fn interesting_json(rng: &mut SplitMix) -> Value {
    match rng.below(12) {
        0 => Value::from(0),
        1 => Value::from(-1),
        2 => Value::from(u64::MAX),
        3 => Value::from(1u64 << 32),
        4 => Value::from(*rng.pick(INTERESTING_U32)),
        5 => Value::from(1e300),
        6 => Value::from(""),
        7 => Value::from("../../no/such/texture.png"),
        8 => Value::Bool(rng.chance(1, 2)),
        9 => Value::Null,
        10 => Value::Array(Vec::new()),
        _ => Value::from(rng.next_u64() >> rng.below(64)),
    }
}

/// All paths to leaves and objects of a JSON value.
fn json_paths(v: &Value, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                prefix.push(k.clone());
                out.push(prefix.clone());
                json_paths(x, prefix, out);
                prefix.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push(i.to_string());
                out.push(prefix.clone());
                json_paths(x, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

fn json_at<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    let mut cur = v;
    for p in path {
        cur = match cur {
            Value::Object(m) => m.get_mut(p)?,
            Value::Array(a) => a.get_mut(p.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// Edit the header JSON: replace a field by an interesting value, remove it, or add an unknown
/// field; the HEAD chunk is re-encoded with a correct length and checksum.
fn edit_header(bytes: &mut Vec<u8>, rng: &mut SplitMix) -> bool {
    let fr = frames(bytes);
    let Some(&(s, e)) = fr.first() else {
        return false;
    };
    if bytes[s..s + 4] != TAG_HEAD {
        return false;
    }
    let payload = &bytes[s + CHUNK_HEADER_SIZE..e - CHUNK_CRC_SIZE];
    let Ok(mut v) = serde_json::from_slice::<Value>(payload) else {
        return false;
    };
    let mut paths = Vec::new();
    json_paths(&v, &mut Vec::new(), &mut paths);
    if paths.is_empty() {
        return false;
    }
    let path = rng.pick(&paths).clone();
    match rng.below(8) {
        0 => {
            // Remove the field (or array element).
            let (last, parent) = path.split_last().expect("non-empty path");
            match json_at(&mut v, parent) {
                Some(Value::Object(m)) => {
                    m.remove(last);
                }
                Some(Value::Array(a)) => {
                    if let Ok(i) = last.parse::<usize>() {
                        if i < a.len() {
                            a.remove(i);
                        }
                    }
                }
                _ => {}
            }
        }
        1 => {
            // An unknown field next to it.
            let parent = &path[..path.len() - 1];
            if let Some(Value::Object(m)) = json_at(&mut v, parent) {
                m.insert("unknown_field".into(), interesting_json(rng));
            }
        }
        2 => {
            // A number nudged by one (counts, sizes, hashes that no longer match).
            if let Some(x) = json_at(&mut v, &path) {
                if let Some(n) = x.as_u64() {
                    *x = Value::from(if rng.chance(1, 2) {
                        n.wrapping_add(1)
                    } else {
                        n.wrapping_sub(1)
                    });
                }
            }
        }
        _ => {
            if let Some(x) = json_at(&mut v, &path) {
                *x = interesting_json(rng);
            }
        }
    }
    let Ok(json) = serde_json::to_vec(&v) else {
        return false;
    };
    let mut chunk = Vec::new();
    encode_chunk(TAG_HEAD, 1, &json, 0, &mut chunk);
    bytes.splice(s..e, chunk);
    // The chunks after HEAD are chained on its checksum.
    reseal_checksums(bytes);
    true
}

/// Where a truncation falls: at a chunk boundary (±2 bytes) half the time, anywhere otherwise.
fn truncation_point(bytes: &[u8], rng: &mut SplitMix) -> usize {
    let fr = frames(bytes);
    if !fr.is_empty() && rng.chance(1, 2) {
        let (s, e) = *rng.pick(&fr);
        let b = if rng.chance(1, 2) { s } else { e };
        let j = rng.below(5) as i64 - 2;
        return (b as i64 + j).clamp(0, bytes.len() as i64) as usize;
    }
    rng.below(bytes.len() as u64 + 1) as usize
}

/// Apply one mutation; returns its name (None when it did not apply).
fn mutate(bytes: &mut Vec<u8>, rng: &mut SplitMix) -> Option<&'static str> {
    let n = bytes.len();
    if n == 0 {
        bytes.extend_from_slice(&rng.next_u64().to_le_bytes()[..rng.below(9) as usize]);
        return Some("insert");
    }
    let at = rng.below(n as u64) as usize;
    Some(match rng.below(16) {
        0..=2 => {
            bytes[at] ^= 1 << rng.below(8);
            "bit-flip"
        }
        3 => {
            bytes[at] = if rng.chance(1, 2) {
                *rng.pick(&[0u8, 1, 0x7f, 0x80, 0xfe, 0xff])
            } else {
                rng.next_u64() as u8
            };
            "byte-overwrite"
        }
        4 | 5 => {
            // An interesting u32, or an f32 (NaN, infinities, denormals, huge) in a record.
            let w = if rng.chance(1, 2) {
                rng.pick(INTERESTING_U32).to_le_bytes()
            } else {
                rng.pick(INTERESTING_F32).to_le_bytes()
            };
            let at = at.min(n.saturating_sub(4));
            for (i, b) in w.iter().enumerate() {
                if at + i < n {
                    bytes[at + i] = *b;
                }
            }
            "word-overwrite"
        }
        6 | 7 => {
            let t = truncation_point(bytes, rng);
            bytes.truncate(t);
            "truncate"
        }
        8 => {
            let k = 1 + rng.below(16) as usize;
            let ins: Vec<u8> = (0..k).map(|_| rng.next_u64() as u8).collect();
            bytes.splice(at..at, ins);
            "insert"
        }
        9 => {
            let k = (1 + rng.below(32) as usize).min(n - at);
            bytes.drain(at..at + k);
            "delete"
        }
        10 => {
            let fr = frames(bytes);
            if fr.is_empty() {
                return None;
            }
            let (s, e) = *rng.pick(&fr);
            let c = bytes[s..e].to_vec();
            let (_, e2) = *rng.pick(&fr);
            bytes.splice(e2..e2, c);
            "chunk-duplicate"
        }
        11 => {
            let fr = frames(bytes);
            if fr.len() < 2 {
                return None;
            }
            let i = rng.below(fr.len() as u64) as usize;
            let j = rng.below(fr.len() as u64) as usize;
            let (i, j) = (i.min(j), i.max(j));
            if i == j {
                return None;
            }
            let (a, b) = (fr[i], fr[j]);
            let mut out = bytes[..a.0].to_vec();
            out.extend_from_slice(&bytes[b.0..b.1]);
            out.extend_from_slice(&bytes[a.1..b.0]);
            out.extend_from_slice(&bytes[a.0..a.1]);
            out.extend_from_slice(&bytes[b.1..]);
            *bytes = out;
            "chunk-swap"
        }
        12 => {
            let fr = frames(bytes);
            if fr.is_empty() {
                return None;
            }
            let (s, e) = *rng.pick(&fr);
            bytes.drain(s..e);
            "chunk-delete"
        }
        13 => {
            let k = 1 + rng.below(40) as usize;
            bytes.extend((0..k).map(|_| rng.next_u64() as u8));
            "append"
        }
        _ => {
            if !edit_header(bytes, rng) {
                return None;
            }
            "header-edit"
        }
    })
}

// ---------------------------------------------------------------------------------------------
// Processing one mutant.

/// The original trace, decoded once.
struct Original {
    header: TraceHeader,
    items: Vec<u8>,
    scene: SceneData,
    stages: Stages,
}

enum Verdict {
    /// (kind, message)
    Refused(String, String),
    RefusedAtReplay(String, String),
    Identical,
    /// Different content; replayed (true) or too large (false).
    Different(bool),
}

/// The `TraceError` variant's name (`Truncated`, `ChecksumMismatch`, ...).
fn error_kind(e: &TraceError) -> String {
    let d = format!("{e:?}");
    d.split(|c: char| !c.is_ascii_alphanumeric())
        .next()
        .unwrap_or("?")
        .to_string()
}

fn encode_items(items: &[TraceItem], geometry: bool) -> Vec<u8> {
    let mut out = Vec::new();
    for it in items {
        match it {
            TraceItem::Primitive(p) => encode_primitive(p, geometry, &mut out),
            TraceItem::Quad(q) => encode_quad(q, &mut out),
        }
    }
    out
}

fn read_mutant(bytes: &[u8]) -> Result<(TraceHeader, Vec<TraceItem>), TraceError> {
    let mut r = TraceReader::new(Cursor::new(bytes))?;
    let mut items = Vec::new();
    while let Some(it) = r.next_item()? {
        items.push(it);
    }
    Ok((r.header().clone(), items))
}

fn texture_pixels(h: &TraceHeader) -> u64 {
    h.textures
        .iter()
        .map(|t| {
            let size = match &t.source {
                TextureSpec::Checker { size, .. }
                | TextureSpec::Constant { size, .. }
                | TextureSpec::Text { size, .. } => *size,
                TextureSpec::Waves { size, .. } | TextureSpec::Stripes { size, .. } => {
                    [*size, *size]
                }
                TextureSpec::File { .. }
                | TextureSpec::Builtin { .. }
                | TextureSpec::Gltf { .. } => [t.width, t.height],
            };
            (size[0] as u64 * size[1] as u64).max(t.width as u64 * t.height as u64)
        })
        .max()
        .unwrap_or(0)
}

fn replay_items(
    stages: &Stages,
    scene: &SceneData,
    items: &[TraceItem],
) -> std::result::Result<(), String> {
    let mut p = fixed_replay(stages, scene).map_err(|e| format!("{e:?}"))?;
    for it in items {
        match it {
            TraceItem::Primitive(pr) => p
                .primitive(&PrimitiveIn {
                    material: pr.material,
                    setup: SetupInput {
                        clip: pr.vertices.map(|v| v.clip),
                        uv: pr.vertices.map(|v| v.uv),
                    },
                    geom: scene.has_effects().then(|| pr.vertices.map(|v| v.geom)),
                })
                .map_err(|e| format!("{e:?}"))?,
            TraceItem::Quad(q) => p
                .quad(&QuadIn {
                    x: q.x as u32,
                    y: q.y as u32,
                    coverage: q.coverage,
                    primitive: q.primitive,
                })
                .map_err(|e| format!("{e:?}"))?,
        }
    }
    let r = p.finish();
    // Touch the result so that the whole replay is needed.
    std::hint::black_box(r.frame.rgba.len());
    Ok(())
}

fn kind_of(msg: &str) -> String {
    msg.split(|c: char| !c.is_ascii_alphanumeric())
        .next()
        .unwrap_or("?")
        .to_string()
}

fn process(bytes: &[u8], orig: &Original, model: &ModelConfig, trace_dir: &Path) -> Verdict {
    let (header, items) = match read_mutant(bytes) {
        Ok(x) => x,
        Err(e) => return Verdict::Refused(error_kind(&e), e.to_string()),
    };
    if header == orig.header && encode_items(&items, header.effects.shading) == orig.items {
        return Verdict::Identical;
    }
    let pixels = header.width as u64 * header.height as u64;
    if pixels > REPLAY_PIXEL_LIMIT || texture_pixels(&header) > REPLAY_PIXEL_LIMIT {
        return Verdict::Different(false);
    }
    let fresh;
    let (scene, stages) = if header == orig.header {
        (&orig.scene, &orig.stages)
    } else {
        let scene = match scene_data(&header, trace_dir) {
            Ok(s) => s,
            Err(e) => {
                let m = format!("{e:#}");
                let kind = if m.contains("is stale") {
                    "stale texture"
                } else if m.contains("not simulated") {
                    "unsupported effect"
                } else {
                    "texture or scene"
                };
                return Verdict::RefusedAtReplay(kind.into(), m);
            }
        };
        let stages = match Stages::new(model, header.width, header.height) {
            Ok(s) => s,
            Err(e) => return Verdict::RefusedAtReplay("model".into(), e.to_string()),
        };
        fresh = (scene, stages);
        (&fresh.0, &fresh.1)
    };
    match replay_items(stages, scene, items.as_slice()) {
        Ok(()) => Verdict::Different(true),
        Err(e) => Verdict::RefusedAtReplay(kind_of(&e), e),
    }
}

/// Fuzz the trace file at `path`.
pub fn fuzz_trace(path: &Path, opts: &FuzzOptions) -> Result<FuzzReport> {
    let bytes =
        std::fs::read(path).with_context(|| format!("cannot read trace {}", path.display()))?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut r =
        fuzz_bytes(&bytes, &dir, opts).with_context(|| format!("trace {}", path.display()))?;
    r.trace = path.display().to_string();
    Ok(r)
}

/// Fuzz a valid trace held in memory; file textures resolve relative to `trace_dir`.
pub fn fuzz_bytes(original: &[u8], trace_dir: &Path, opts: &FuzzOptions) -> Result<FuzzReport> {
    let start = Instant::now();
    let (header, items) = read_mutant(original).context("the original trace must be valid")?;
    let geometry = header.effects.shading;
    let scene = scene_data(&header, trace_dir)?;
    let stages =
        Stages::new(&opts.model, header.width, header.height).context("building the model")?;
    replay_items(&stages, &scene, &items)
        .map_err(anyhow::Error::msg)
        .context("the original trace must replay")?;
    let orig = Original {
        header,
        items: encode_items(&items, geometry),
        scene,
        stages,
    };
    install_hook();
    let mut rep = FuzzReport {
        seed: opts.seed,
        count: opts.count,
        bytes: original.len(),
        ..FuzzReport::default()
    };
    let mut rng = SplitMix(opts.seed);
    for m in 0..opts.count {
        let mut bytes = original.to_vec();
        let mut names: Vec<&'static str> = Vec::new();
        let stack = 1 + rng.below(3);
        let mut tries = 0;
        while (names.len() as u64) < stack && tries < 10 {
            tries += 1;
            if let Some(n) = mutate(&mut bytes, &mut rng) {
                names.push(n);
            }
        }
        let repaired = rng.chance(1, 2);
        if repaired {
            repair_checksums(&mut bytes);
        }
        for n in &names {
            *rep.mutations.entry(n).or_default() += 1;
        }
        if repaired {
            *rep.mutations.entry("(checksums repaired)").or_default() += 1;
        }
        FUZZING.with(|f| f.set(true));
        let verdict = catch_unwind(AssertUnwindSafe(|| {
            process(&bytes, &orig, &opts.model, trace_dir)
        }));
        FUZZING.with(|f| f.set(false));
        // Header edits re-encode the HEAD chunk with a valid checksum themselves.
        if !repaired && !names.contains(&"header-edit") {
            if let Ok(Verdict::Different(_) | Verdict::RefusedAtReplay(..)) = &verdict {
                *rep.accepted_different_unrepaired
                    .entry(names.join("+"))
                    .or_default() += 1;
            }
        }
        match verdict {
            Ok(Verdict::Refused(k, msg)) => {
                rep.examples.entry(k.clone()).or_insert(msg);
                *rep.refused.entry(k).or_default() += 1;
            }
            Ok(Verdict::RefusedAtReplay(k, msg)) => {
                rep.accepted_different += 1;
                rep.examples.entry(format!("at replay: {k}")).or_insert(msg);
                *rep.refused_at_replay.entry(k).or_default() += 1;
            }
            Ok(Verdict::Identical) => rep.accepted_identical += 1,
            Ok(Verdict::Different(replayed)) => {
                rep.accepted_different += 1;
                if replayed {
                    rep.replayed += 1;
                } else {
                    rep.too_large_to_replay += 1;
                }
            }
            Err(_) => {
                let message = LAST_PANIC
                    .with(|p| p.borrow_mut().take())
                    .unwrap_or_else(|| "(no message)".into());
                rep.panics.push(PanicRecord {
                    mutant: m,
                    mutations: names.join(" + ") + if repaired { " + crc repair" } else { "" },
                    message,
                });
            }
        }
    }
    rep.wall_seconds = start.elapsed().as_secs_f64();
    Ok(rep)
}
