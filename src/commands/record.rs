//! `texsim record SCENE -o TRACE`.

use std::path::Path;

use anyhow::{Context, Result};

use crate::atomic::write_atomic;
use crate::scene::{record, write_trace, RecordOptions, Scene};
use crate::trace::FragmentOrder;

/// Record a scene into a trace file; returns (primitives, quads).
pub fn record_scene(scene: &Scene, out: &Path, order: Option<FragmentOrder>) -> Result<(u64, u64)> {
    let textures = scene.load_textures()?;
    let out_dir = out
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let rec = record(
        scene,
        &textures,
        &RecordOptions {
            order,
            trace_dir: Some(out_dir.to_path_buf()),
        },
    )?;
    let counts = (rec.header.primitive_count, rec.header.quad_count);
    write_atomic(out, |w| write_trace(&rec, w))
        .with_context(|| format!("writing trace {}", out.display()))?;
    Ok(counts)
}
