//! The resource budget: what one command may allocate or compute, checked *before* it allocates
//! or computes, so that a small input inside the formats' limits cannot exhaust memory or time.
//! Every refusal names the input, the limit, and the `--limit KEY=N` that raises it. The limits
//! and their defaults are listed in `docs/hostile-input.md` ("Resource limits").
//!
//! Also: input files are refused by type before they are opened (a FIFO would block, a device
//! would never end), and text inputs (model, scene and grid files) are read with a size cap.

use std::fs::{File, Metadata};
use std::io::Read;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{bail, Context, Result};

/// The limits in force.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Budget {
    /// Estimated bytes of the maps one scene or trace makes: its textures, bump maps and
    /// environment map, at [`MapKind::bytes_per_texel`].
    pub map_bytes: u64,
    /// Pixels of one frame (a trace's or a scene's resolution).
    pub pixels: u64,
    /// Triangles a scene's objects make.
    pub triangles: u64,
    /// Texel-wave evaluations of one generated texture (a `waves` texture costs waves × texels).
    pub generator_work: u64,
    /// Bytes of one model, scene or grid file.
    pub file_bytes: u64,
    /// Worker threads (`--threads`).
    pub threads: u64,
    /// Runs one `sweep` enumerates and validates (its shard's part of traces × combinations).
    pub sweep_runs: u64,
}

impl Default for Budget {
    fn default() -> Budget {
        Budget {
            map_bytes: 5 << 28,
            pixels: 1 << 26,
            triangles: 1 << 20,
            generator_work: 1 << 30,
            file_bytes: 16 << 20,
            threads: 256,
            sweep_runs: 1 << 20,
        }
    }
}

/// The keys of `--limit KEY=N`, with what they bound.
pub const KEYS: &[(&str, &str)] = &[
    (
        "map-bytes",
        "estimated bytes of the textures, bump maps and environment of one scene or trace",
    ),
    ("pixels", "pixels of one frame"),
    ("triangles", "triangles of one scene"),
    ("generator-work", "waves × texels of one generated texture"),
    ("file-bytes", "bytes of one model, scene or grid file"),
    ("threads", "worker threads"),
    (
        "sweep-runs",
        "runs (traces × grid combinations) one sweep or shard enumerates",
    ),
];

static BUDGET: OnceLock<Budget> = OnceLock::new();

/// The budget in force (the defaults unless `set` was called).
pub fn budget() -> &'static Budget {
    BUDGET.get_or_init(Budget::default)
}

impl Budget {
    /// The defaults with `KEY=N` overrides applied.
    pub fn with_overrides(overrides: &[String]) -> Result<Budget> {
        let mut b = Budget::default();
        for o in overrides {
            let (key, value) = o
                .split_once('=')
                .with_context(|| format!("--limit {o}: expected KEY=N"))?;
            let n: u64 = value
                .trim()
                .replace('_', "")
                .parse()
                .with_context(|| format!("--limit {o}: `{value}` is not a whole number"))?;
            if n == 0 {
                bail!("--limit {o}: a limit must be at least 1");
            }
            let slot = match key.trim() {
                "map-bytes" => &mut b.map_bytes,
                "pixels" => &mut b.pixels,
                "triangles" => &mut b.triangles,
                "generator-work" => &mut b.generator_work,
                "file-bytes" => &mut b.file_bytes,
                "threads" => &mut b.threads,
                "sweep-runs" => &mut b.sweep_runs,
                other => bail!(
                    "--limit {o}: unknown key `{other}` (keys: {})",
                    KEYS.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", ")
                ),
            };
            *slot = n;
        }
        Ok(b)
    }

    /// Put a budget in force for the rest of the process (once, at start-up).
    pub fn install(self) -> Result<()> {
        BUDGET
            .set(self)
            .map_err(|_| anyhow::anyhow!("the resource budget is already set"))
    }
}

/// Refuse `amount` beyond `limit`: "`what` is `amount`; the limit is `limit` (--limit key=N)".
pub fn check(what: impl std::fmt::Display, amount: u64, limit: u64, key: &str) -> Result<()> {
    if amount > limit {
        bail!("{what} is {amount}, beyond the limit of {limit} (`--limit {key}=N` raises it)");
    }
    Ok(())
}

/// "a directory", "a FIFO or pipe", … for messages about a path that is not a regular file.
pub fn file_kind(m: &Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = m.file_type();
        if t.is_fifo() {
            return "a FIFO or pipe";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if m.is_dir() {
        "a directory"
    } else if m.is_file() {
        "a regular file"
    } else {
        "not a regular file"
    }
}

/// Refuse an input that is not a regular file (symlinks followed), before opening it: a FIFO
/// blocks the open, a device never ends.
pub fn check_regular(path: &Path) -> std::io::Result<()> {
    let m = std::fs::metadata(path)?;
    if m.is_file() {
        return Ok(());
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("it is {}, not a regular file", file_kind(&m)),
    ))
}

/// Read a text input (`what`: "model file", "scene file", "grid") of at most `file-bytes` bytes.
pub fn read_text(path: &Path, what: &str) -> Result<String> {
    let shown = path.display();
    check_regular(path).with_context(|| format!("cannot read {what} {shown}"))?;
    let file = File::open(path).with_context(|| format!("cannot read {what} {shown}"))?;
    let cap = budget().file_bytes;
    let mut bytes = Vec::new();
    file.take(cap.saturating_add(1))
        .read_to_end(&mut bytes)
        .with_context(|| format!("cannot read {what} {shown}"))?;
    if bytes.len() as u64 > cap {
        bail!(
            "{what} {shown} is larger than the limit of {cap} bytes (`--limit file-bytes=N` raises it)"
        );
    }
    String::from_utf8(bytes).with_context(|| format!("{what} {shown} is not UTF-8 text"))
}

/// What a map is, for its memory estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapKind {
    /// A colour texture: RGBA8 and its MIP pyramid.
    Texture,
    /// A bump map: its f32 offset field and the pyramids of offsets and roughness at the model's
    /// widths (replay, compare).
    Bump,
    /// The environment map: f32 RGB and its fixed-point pyramid.
    Environment,
}

impl MapKind {
    /// Bytes per level-0 texel, rounded up from peak resident memory measured at replay and
    /// compare (`docs/hostile-input.md`, "Resource limits"): 5.5, 190 and 75.
    pub fn bytes_per_texel(self) -> u64 {
        match self {
            MapKind::Texture => 8,
            MapKind::Bump => 256,
            MapKind::Environment => 96,
        }
    }
}

/// The estimated memory of the maps one scene or trace makes, against the `map-bytes` limit.
#[derive(Debug, Default)]
pub struct MapTally {
    total: u64,
}

impl MapTally {
    /// Add a `w`×`h` map of `what`; refuse when the total passes the limit.
    pub fn add(
        &mut self,
        what: impl std::fmt::Display,
        kind: MapKind,
        w: u32,
        h: u32,
    ) -> Result<()> {
        self.total = self.total.saturating_add(map_bytes(kind, w, h));
        let limit = budget().map_bytes;
        if self.total > limit {
            bail!(
                "{what} ({w}×{h}) brings the estimated memory of the scene's maps to {} bytes, beyond the limit of {limit} (`--limit map-bytes=N` raises it)",
                self.total
            );
        }
        Ok(())
    }
}

/// The estimated bytes of one `w`×`h` map.
pub fn map_bytes(kind: MapKind, w: u32, h: u32) -> u64 {
    (w as u64 * h as u64).saturating_mul(kind.bytes_per_texel())
}

/// Refuse one map beyond the `map-bytes` limit on its own.
pub fn check_map(what: impl std::fmt::Display, kind: MapKind, w: u32, h: u32) -> Result<()> {
    check(
        format_args!("{what} ({w}×{h}): the estimated memory of the map in bytes"),
        map_bytes(kind, w, h),
        budget().map_bytes,
        "map-bytes",
    )
}

/// Refuse a frame of more than `pixels` pixels.
pub fn check_pixels(what: impl std::fmt::Display, width: u32, height: u32) -> Result<()> {
    check(
        format_args!("{what} {width}×{height}: the frame's pixel count"),
        width as u64 * height as u64,
        budget().pixels,
        "pixels",
    )
}
