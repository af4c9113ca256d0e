//! The truth cache on disk: a sweep renders the ground truth of a scene once and later sweeps
//! (other processes) read it back bit for bit.
//!
//! One file per truth, `DIR/KEY.truth`, KEY being the truth's key (the scene's text, the
//! content of its textures and environment as the trace header hashes them, the resolution
//! and the truth options: `run::truth_key`). The file also records a hash of the simulator's
//! executable: a truth cached by another build (whose renderer may differ) is rendered again
//! and the file replaced. Files are written atomically (`crate::atomic`), so a reader sees a
//! whole file or none; a file that does not read back (torn, foreign, another size) is a miss.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, Result};

use super::grid::{fnv1a_update, FNV1A_START};
use crate::truth::TruthImage;

const MAGIC: &[u8] = b"texsim-truth-cache/1\n";

/// The default directory: `$XDG_CACHE_HOME/texsim/truth`, else `$HOME/.cache/texsim/truth`;
/// `None` when neither is set.
pub fn default_dir() -> Option<PathBuf> {
    let nonempty = |v: &str| {
        std::env::var_os(v)
            .filter(|s| !s.is_empty())
            .map(PathBuf::from)
    };
    nonempty("XDG_CACHE_HOME")
        .or_else(|| nonempty("HOME").map(|h| h.join(".cache")))
        .map(|d| d.join("texsim").join("truth"))
}

/// A hash of the running executable's bytes (once per process); `None` if it cannot be read,
/// and then nothing is cached on disk.
fn simulator_hash() -> Option<&'static str> {
    static HASH: OnceLock<Option<String>> = OnceLock::new();
    HASH.get_or_init(|| {
        let exe = std::env::current_exe().ok()?;
        super::run::file_hash(&exe).ok()
    })
    .as_deref()
}

/// The cache file of a key.
pub fn path_of(dir: &Path, key: &str) -> PathBuf {
    dir.join(format!("{key}.truth"))
}

fn header(key: &str, simulator: &str) -> Vec<u8> {
    let mut h = MAGIC.to_vec();
    h.extend_from_slice(format!("{key}\n{simulator}\n").as_bytes());
    h
}

/// The cached truth of `key` at `width`×`height`, if there is a good one.
pub fn load(dir: &Path, key: &str, width: u32, height: u32) -> Option<TruthImage> {
    let simulator = simulator_hash()?;
    let path = path_of(dir, key);
    let pixels = width as usize * height as usize;
    let head = header(key, simulator);
    let expected = head.len() + 8 + 8 + 4 + pixels * 32;
    // The size is checked before reading, so a foreign file is never read whole.
    if std::fs::metadata(&path).ok()?.len() != expected as u64 {
        return None;
    }
    let bytes = std::fs::read(&path).ok()?;
    let body = bytes.strip_prefix(head.as_slice())?;
    let u32_at = |i: usize| u32::from_le_bytes(body[i..i + 4].try_into().unwrap());
    if (u32_at(0), u32_at(4)) != (width, height) {
        return None;
    }
    let samples_total = u64::from_le_bytes(body[8..16].try_into().unwrap());
    let samples_max_per_pixel = u32_at(16);
    let rgba = body[20..]
        .chunks_exact(32)
        .map(|p| {
            let f = |i: usize| f64::from_bits(u64::from_le_bytes(p[i..i + 8].try_into().unwrap()));
            [f(0), f(8), f(16), f(24)]
        })
        .collect();
    Some(TruthImage {
        width,
        height,
        rgba,
        samples_total,
        samples_max_per_pixel,
    })
}

/// Store a truth under `key` (atomically; the directory is created). Returns the file, or
/// `None` when the executable cannot be hashed.
pub fn store(dir: &Path, key: &str, t: &TruthImage) -> Result<Option<PathBuf>> {
    let Some(simulator) = simulator_hash() else {
        return Ok(None);
    };
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the truth cache {}", dir.display()))?;
    let mut bytes = header(key, simulator);
    bytes.reserve(20 + t.rgba.len() * 32);
    bytes.extend_from_slice(&t.width.to_le_bytes());
    bytes.extend_from_slice(&t.height.to_le_bytes());
    bytes.extend_from_slice(&t.samples_total.to_le_bytes());
    bytes.extend_from_slice(&t.samples_max_per_pixel.to_le_bytes());
    for p in &t.rgba {
        for x in p {
            bytes.extend_from_slice(&x.to_bits().to_le_bytes());
        }
    }
    let path = path_of(dir, key);
    crate::atomic::write_atomic_bytes(&path, &bytes)
        .with_context(|| format!("cannot write the truth cache {}", path.display()))?;
    Ok(Some(path))
}

/// FNV-1a of some text (hex), for keys.
pub fn text_hash(text: &str) -> String {
    format!("{:016x}", fnv1a_update(FNV1A_START, text.as_bytes()))
}
