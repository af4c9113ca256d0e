//! The `texsim` subcommands. Each returns an exit status; errors bubble up as `anyhow` chains.

pub mod bench;
pub mod compare;
pub mod cost;
pub mod demo;
pub mod fuzz;
pub mod golden;
pub mod narrow;
pub mod narrow_plot;
pub mod record;
pub mod replay;
pub mod sweep;
pub mod truth;
pub mod vectors;
pub mod verify;

use std::path::Path;

use anyhow::{Context, Result};

use crate::scene::{builtin_scene, builtin_scene_names, Scene};

/// A scene named on the command line: a file, or the name of a built-in scene.
pub fn load_scene(spec: &str) -> Result<Scene> {
    let path = Path::new(spec);
    if path.exists() {
        return Scene::load(path).with_context(|| format!("scene {}", path.display()));
    }
    match builtin_scene(spec) {
        Some(text) => {
            Scene::builtin(spec, text).with_context(|| format!("built-in scene `{spec}`"))
        }
        None => anyhow::bail!(
            "scene `{spec}` is neither a file nor a built-in scene (built-in: {})",
            builtin_scene_names().join(", ")
        ),
    }
}

/// A serializable value as pretty JSON with a final newline.
pub fn json_bytes(value: &impl serde::Serialize) -> Result<Vec<u8>> {
    let mut text = serde_json::to_string_pretty(value)?;
    text.push('\n');
    Ok(text.into_bytes())
}

/// Write a serializable value as pretty JSON, atomically.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    crate::atomic::write_atomic_bytes(path, &json_bytes(value)?)
}
