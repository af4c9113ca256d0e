//! Helpers shared by the integration tests: where the repository is, the committed traces, and
//! the texsim binary.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

use texsim::replay::TraceJob;

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A committed trace's path, by scene name (`traces/NAME.trace`).
pub fn trace_path(name: &str) -> PathBuf {
    repo().join(format!("traces/{name}.trace"))
}

/// A committed trace, opened.
pub fn job(name: &str) -> TraceJob {
    TraceJob::open(&trace_path(name)).unwrap_or_else(|e| panic!("traces/{name}.trace: {e:#}"))
}

/// The texsim binary, as a command to add arguments to.
pub fn texsim_command() -> Command {
    Command::new(env!("CARGO_BIN_EXE_texsim"))
}
