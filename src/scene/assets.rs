//! The files the built-in scenes use, embedded in the binary: a trace recorded from a built-in
//! scene names them as `{"kind": "builtin", "name": "textures/grass.png"}`, not by the path of the
//! checkout texsim was built in, so it replays wherever the binary runs.

/// Asset name (its path under `traces/`) and bytes.
const ASSETS: &[(&str, &[u8])] = &[
    (
        "textures/grass.png",
        include_bytes!("../../traces/textures/grass.png"),
    ),
    (
        "textures/gravel.png",
        include_bytes!("../../traces/textures/gravel.png"),
    ),
    (
        "env/night.exr",
        include_bytes!("../../traces/env/night.exr"),
    ),
    (
        "env/sunset.exr",
        include_bytes!("../../traces/env/sunset.exr"),
    ),
];

/// The bytes of an embedded asset.
pub fn asset(name: &str) -> Option<&'static [u8]> {
    ASSETS.iter().find(|(n, _)| *n == name).map(|(_, b)| *b)
}

/// The names of the embedded assets.
pub fn asset_names() -> Vec<&'static str> {
    ASSETS.iter().map(|(n, _)| *n).collect()
}

/// The asset a built-in scene's file path names (relative to `traces/scenes/`, as written in
/// the scene: `../textures/grass.png` → `textures/grass.png`).
pub fn asset_for_scene_path(path: &str) -> Option<&'static str> {
    let mut parts: Vec<&str> = vec!["scenes"];
    for p in path.split('/') {
        match p {
            "" | "." => {}
            ".." => {
                parts.pop()?;
            }
            other => parts.push(other),
        }
    }
    let name = parts.join("/");
    ASSETS.iter().map(|(n, _)| *n).find(|n| *n == name)
}
