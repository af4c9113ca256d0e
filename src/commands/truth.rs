//! `texsim truth SCENE -o TRUTH.exr [--png PNG] [--check]`.

use std::path::Path;

use anyhow::Result;

use crate::scene::Scene;
use crate::truth::{render_truth, truth_convergence, TruthImage, TruthOptions};

pub fn truth(scene: &Scene, opts: &TruthOptions) -> Result<TruthImage> {
    let textures = scene.load_textures()?;
    render_truth(scene, &textures, opts)
}

/// (max, mean) change of the truth in 8-bit levels when the sample density doubles.
pub fn convergence(scene: &Scene, opts: &TruthOptions) -> Result<(f64, f64)> {
    let textures = scene.load_textures()?;
    truth_convergence(scene, &textures, opts)
}

/// The truth as EXR bytes (levels / 255, so it displays as the PNGs do).
pub fn truth_exr(t: &TruthImage) -> Result<Vec<u8>> {
    let data: Vec<f32> = t
        .rgba
        .iter()
        .flat_map(|p| p.map(|x| (x / 255.0) as f32))
        .collect();
    crate::images::encode_exr(t.width, t.height, data)
}

/// The truth rounded to 8 bits, encoded as `path`'s extension says (PNG or EXR).
pub fn truth_png(t: &TruthImage, path: &Path) -> Result<Vec<u8>> {
    let bytes = t
        .rgba
        .iter()
        .flat_map(|p| p.map(|x| x.round_ties_even().clamp(0.0, 255.0) as u8))
        .collect();
    crate::images::encode_rgba8(path, t.width, t.height, bytes)
}

/// Write the truth as EXR and optionally PNG, all or nothing.
pub fn write_truth(t: &TruthImage, exr: &Path, png: Option<&Path>) -> Result<()> {
    let mut outs = crate::atomic::Outputs::new();
    let e = outs.add("-o", exr, &[])?;
    let p = png
        .map(|p| outs.add("--png", p, crate::images::IMAGE_EXTENSIONS))
        .transpose()?;
    outs.write_bytes(e, &truth_exr(t)?)?;
    if let (Some(id), Some(path)) = (p, png) {
        outs.write_bytes(id, &truth_png(t, path)?)?;
    }
    outs.commit()
}
