//! Atomic output files: write to a temporary file next to the target, sync, then rename over it.
//! An interrupted or failed write leaves the target untouched and no temporary behind.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::Context;

/// Write `path` atomically: `write` fills a temporary file in the same directory, which is flushed,
/// synced and renamed over `path`. On any error the temporary is removed and `path` is unchanged.
/// The parent directory is created if missing.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => Path::new(".").to_path_buf(),
    };
    if path.file_name().is_none() {
        anyhow::bail!("cannot write {}: not a file path", path.display());
    }
    fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create directory {}", dir.display()))?;
    let tmp = tempfile::Builder::new()
        .prefix(".texsim-tmp-")
        .tempfile_in(&dir)
        .with_context(|| format!("cannot create a temporary file in {}", dir.display()))?;
    // From here on, returning early drops `tmp`, which deletes the temporary file.
    let mut out = BufWriter::new(tmp);
    write(&mut out).with_context(|| format!("writing {}", path.display()))?;
    let tmp = out
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("writing {}", path.display()))?;
    set_output_permissions(&tmp, path);
    tmp.as_file()
        .sync_all()
        .with_context(|| format!("syncing {}", path.display()))?;
    tmp.persist(path)
        .map_err(|e| e.error)
        .with_context(|| format!("cannot rename the temporary file to {}", path.display()))?;
    // Make the rename itself durable (best effort; not possible on every platform).
    if let Ok(d) = fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// `write_atomic` for a byte slice.
pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_atomic(path, |w| {
        w.write_all(bytes)?;
        Ok(())
    })
}

/// Temporary files are created private (0600); give the output the target's existing permissions,
/// or ordinary file permissions (0644) for a new file.
fn set_output_permissions(tmp: &tempfile::NamedTempFile, target: &Path) {
    let perms = match fs::metadata(target) {
        Ok(m) => m.permissions(),
        Err(_) => {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                fs::Permissions::from_mode(0o644)
            }
            #[cfg(not(unix))]
            {
                return;
            }
        }
    };
    let _ = tmp.as_file().set_permissions(perms);
}
