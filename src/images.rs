//! Image files: PNG and EXR, written atomically (temporary file, then rename).

use std::io::Cursor;
use std::path::Path;

use anyhow::{bail, Context, Result};
use image::{ImageFormat, RgbaImage};
use texsim_pipeline::Frame;

use crate::atomic::write_atomic_bytes;

/// Write an RGBA8 frame as PNG.
pub fn write_png(path: &Path, frame: &Frame) -> Result<()> {
    write_rgba8(path, frame.width, frame.height, frame.bytes())
}

pub fn write_rgba8(path: &Path, width: u32, height: u32, bytes: Vec<u8>) -> Result<()> {
    let img =
        RgbaImage::from_raw(width, height, bytes).context("image buffer has the wrong size")?;
    let mut buf = Cursor::new(Vec::new());
    let fmt = match path.extension().and_then(|e| e.to_str()) {
        Some("png") | None => ImageFormat::Png,
        Some("exr") => {
            let f = image::DynamicImage::ImageRgba8(img).to_rgba32f();
            return write_exr(path, f.width(), f.height(), f.into_raw());
        }
        Some(other) => bail!(
            "cannot write `{other}` images (use .png or .exr): {}",
            path.display()
        ),
    };
    img.write_to(&mut buf, fmt)
        .with_context(|| format!("encoding {}", path.display()))?;
    write_atomic_bytes(path, buf.get_ref())
}

/// Write float RGBA (any range) as OpenEXR: ZIP-compressed scan lines of 16 rows in increasing
/// order, compressed on this thread, so the same pixels give the same bytes on every run (the
/// exr crate's parallel writer may emit the blocks in any order).
pub fn write_exr(path: &Path, width: u32, height: u32, data: Vec<f32>) -> Result<()> {
    use exr::prelude::{Encoding, Image, Layer, LayerAttributes, SpecificChannels, WritableImage};
    let (w, h) = (width as usize, height as usize);
    if data.len() != w * h * 4 {
        bail!("image buffer has the wrong size");
    }
    let pixels = |p: exr::math::Vec2<usize>| {
        let i = (p.y() * w + p.x()) * 4;
        (data[i], data[i + 1], data[i + 2], data[i + 3])
    };
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        SpecificChannels::rgba(pixels),
    );
    let mut buf = Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .non_parallel()
        .to_buffered(&mut buf)
        .with_context(|| format!("encoding {}", path.display()))?;
    write_atomic_bytes(path, buf.get_ref())
}

/// Read a float RGBA image (EXR or PNG) as f32 values.
pub fn read_rgba32f(path: &Path) -> Result<(u32, u32, Vec<f32>)> {
    let img = image::open(path).with_context(|| format!("cannot read image {}", path.display()))?;
    let f = img.to_rgba32f();
    Ok((f.width(), f.height(), f.into_raw()))
}

/// Panels stacked vertically, each under a label in the built-in font (for side-by-side
/// figures such as the solved puzzle). Each panel is (label, width, height, RGBA8 bytes).
pub fn labelled_column(panels: &[(String, u32, u32, Vec<u8>)]) -> (u32, u32, Vec<u8>) {
    use crate::scene::font::{glyph, text_pixel, GLYPH_H};
    const SCALE: u32 = 2;
    const PAD: u32 = 4;
    let label_h = GLYPH_H * SCALE + 2 * PAD;
    let width = panels.iter().map(|p| p.1).max().unwrap_or(1);
    let height: u32 = panels.iter().map(|p| p.2 + label_h).sum();
    let mut out = vec![255u8; (width * height * 4) as usize];
    let mut y0 = 0;
    for (label, w, h, bytes) in panels {
        let glyphs: Vec<_> = label.chars().map(|c| glyph(c).unwrap_or([0; 7])).collect();
        for y in 0..GLYPH_H * SCALE {
            for x in 0..width - PAD {
                if text_pixel(&glyphs, x / SCALE, y / SCALE) {
                    let i = (((y0 + PAD + y) * width + PAD + x) * 4) as usize;
                    if i + 3 < out.len() {
                        out[i..i + 3].copy_from_slice(&[0, 0, 0]);
                    }
                }
            }
        }
        y0 += label_h;
        for y in 0..*h {
            let src = &bytes[(y * w * 4) as usize..((y + 1) * w * 4) as usize];
            let dst = ((y0 + y) * width * 4) as usize;
            out[dst..dst + src.len()].copy_from_slice(src);
        }
        y0 += h;
    }
    (width, height, out)
}
