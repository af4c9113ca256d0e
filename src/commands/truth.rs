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

/// Write the truth as EXR (levels / 255, so it displays as the PNGs do) and optionally PNG.
pub fn write_truth(t: &TruthImage, exr: &Path, png: Option<&Path>) -> Result<()> {
    let data: Vec<f32> = t
        .rgba
        .iter()
        .flat_map(|p| p.map(|x| (x / 255.0) as f32))
        .collect();
    crate::images::write_exr(exr, t.width, t.height, data)?;
    if let Some(png) = png {
        let bytes = t
            .rgba
            .iter()
            .flat_map(|p| p.map(|x| x.round_ties_even().clamp(0.0, 255.0) as u8))
            .collect();
        crate::images::write_rgba8(png, t.width, t.height, bytes)?;
    }
    Ok(())
}
