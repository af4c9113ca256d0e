//! `texsim record SCENE -o TRACE`.

use std::path::Path;

use anyhow::{Context, Result};

use crate::atomic::{OutputId, Outputs};
use crate::scene::{record, write_trace, RecordOptions, Scene};
use crate::trace::FragmentOrder;

/// Record a scene into the staged output `id` of `outs` (the trace file `out`, or `-`);
/// returns (primitives, quads). Texture file paths in the header are made relative to `out`'s
/// directory (the working directory for stdout).
pub fn record_into(
    scene: &Scene,
    outs: &mut Outputs,
    id: OutputId,
    out: &Path,
    order: Option<FragmentOrder>,
) -> Result<(u64, u64)> {
    let textures = scene.load_textures()?;
    let out_dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() && out.as_os_str() != "-" => p,
        _ => Path::new("."),
    };
    let rec = record(
        scene,
        &textures,
        &RecordOptions {
            order,
            trace_dir: Some(out_dir.to_path_buf()),
        },
    )?;
    let counts = (rec.header.primitive_count, rec.header.quad_count);
    outs.write(id, |w| write_trace(&rec, w))
        .with_context(|| format!("writing trace {}", out.display()))?;
    Ok(counts)
}

/// Record a scene into a trace file (all or nothing); returns (primitives, quads).
pub fn record_scene(scene: &Scene, out: &Path, order: Option<FragmentOrder>) -> Result<(u64, u64)> {
    let mut outs = Outputs::new();
    let id = outs.add("-o", out, &[])?;
    let counts = record_into(scene, &mut outs, id, out, order)?;
    outs.commit()?;
    Ok(counts)
}
