//! Temporary files that must not outlive the process: the staged outputs of `atomic`, the
//! traces a sweep records (and their scratch directory). A temporary is registered while it
//! exists; on SIGINT or SIGTERM a handler thread removes every
//! registered temporary and exits with 130 or 143 (128 + the signal). A commit holds the registry
//! while it renames, so a signal sees either every output of a command renamed or none.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// The registry, locked (a panic elsewhere does not stop the cleanup).
pub fn registry() -> MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Register a temporary file, to be removed if a signal ends the process.
pub fn register(path: &Path) {
    registry().push(path.to_path_buf());
}

/// Forget a temporary (renamed into place, or removed by its owner).
pub fn unregister_locked(live: &mut Vec<PathBuf>, path: &Path) {
    if let Some(i) = live.iter().position(|p| p == path) {
        live.swap_remove(i);
    }
}

/// Forget a temporary.
pub fn unregister(path: &Path) {
    unregister_locked(&mut registry(), path);
}

/// Start the handler thread for SIGINT and SIGTERM (once, at start-up).
#[cfg(unix)]
pub fn install_signal_cleanup() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    std::thread::Builder::new()
        .name("texsim-signals".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                // Taking the lock waits for a commit in progress to finish.
                let live = registry();
                for p in live.iter() {
                    let _ = std::fs::remove_file(p);
                }
                // Registered directories (a sweep's scratch directory), once their files are
                // gone; `remove_dir` removes only an empty one.
                for p in live.iter() {
                    let _ = std::fs::remove_dir(p);
                }
                std::process::exit(128 + sig);
            }
        })?;
    Ok(())
}

#[cfg(not(unix))]
pub fn install_signal_cleanup() -> std::io::Result<()> {
    Ok(())
}
