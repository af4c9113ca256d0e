//! Helpers shared by the integration tests: where the repository is, the committed traces, and
//! the texsim binary.

#![allow(dead_code)]

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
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

pub struct Run {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// Run texsim with `args` to completion.
pub fn texsim(args: &[&str]) -> Run {
    let o = crate::common::texsim_command()
        .args(args)
        .output()
        .expect("the texsim binary runs");
    Run {
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// The names in a directory (empty if it does not exist).
pub fn listing(dir: &Path) -> BTreeSet<String> {
    match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect(),
        Err(_) => BTreeSet::new(),
    }
}

/// A scratch directory with `in/` for inputs and an empty `out/` for outputs.
pub struct Scratch {
    pub _dir: tempfile::TempDir,
    pub input: PathBuf,
    pub out: PathBuf,
}

impl Scratch {
    pub fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in");
        let out = dir.path().join("out");
        std::fs::create_dir_all(&input).unwrap();
        std::fs::create_dir_all(&out).unwrap();
        Scratch {
            _dir: dir,
            input,
            out,
        }
    }

    pub fn write(&self, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
        let p = self.input.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    pub fn out(&self, name: &str) -> String {
        self.out.join(name).display().to_string()
    }
}

/// A 32×32 scene: a reflective plane under the camera, with `environment` (a TOML
/// `[environment]` table) reflected in it.
pub fn reflective_plane_scene(environment: &str) -> String {
    format!(
        r#"name = "env"
[output]
width = 32
height = 32
[camera]
position = [0.0, 1.0, 0.0]
look_at = [0.0, 0.0, -5.0]
fov_y_deg = 60.0
near = 0.1
{environment}
[[textures]]
name = "c"
kind = "constant"
size = [4, 4]
color = [200, 200, 200, 255]
[[materials]]
name = "m"
texture = "c"
reflectance = [0.5, 0.5, 0.5]
[[objects]]
kind = "plane"
material = "m"
origin = [-10.0, 0.0, 10.0]
edge_u = [20.0, 0.0, 0.0]
edge_v = [0.0, 0.0, -40.0]
"#
    )
}

/// A 32×32 shaded plane under a moon-sky (`reflective_plane_scene`), recorded, with its truth:
/// (trace, truth) paths in `s`.
pub fn moon_plane_scene(s: &Scratch) -> (String, String) {
    let scene = s.write(
        "env.toml",
        reflective_plane_scene(
            "[environment]\nkind = \"moon-sky\"\nsize = [64, 32]\nzenith = [0.0, 0.0, 0.1]\nhorizon = [0.1, 0.1, 0.2]\nground = [0.0, 0.0, 0.0]\nmoon = [5.0, 5.0, 4.0]\nmoon_center = [32, 16]\nmoon_radius = 6",
        ),
    );
    let scene = scene.display().to_string();
    let (trace, truth) = (s.out("env.trace"), s.out("env-truth.exr"));
    let r = texsim(&["record", &scene, "-o", &trace]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let r = texsim(&["truth", &scene, "-o", &truth]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    (trace, truth)
}

/// A JSON file.
pub fn json_file(path: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// `texsim compare` of a trace at model `m` with `filter` and one `--set` has no unexplained
/// difference, final or local; returns the report.
pub fn compare_clean_with(
    s: &Scratch,
    trace: &str,
    m: &str,
    filter: &str,
    set: &str,
) -> serde_json::Value {
    let report = s.out(&format!("{m}-{filter}.json"));
    let r = texsim(&[
        "compare", trace, "-m", m, "--filter", filter, "--set", set, "--report", &report,
    ]);
    assert_eq!(r.code, Some(0), "{trace} {m} {filter}: {}", r.stderr);
    let c = json_file(&report);
    assert_eq!(c["final"]["unexplained"], 0, "{trace} {m} {filter}");
    for sig in c["signals"].as_array().unwrap() {
        assert_eq!(
            sig["local"]["unexplained"], 0,
            "{trace} {m} {filter}: {sig}"
        );
    }
    c
}
