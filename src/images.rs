//! Image files: PNG and EXR, written atomically (temporary file, then rename).

use std::io::Cursor;
use std::path::Path;

use anyhow::{bail, Context, Result};
use image::{DynamicImage, ImageFormat, RgbaImage};
use texsim_pipeline::Frame;

use crate::atomic::{extension_of, write_atomic_bytes};

/// The extensions an RGBA8 image output may have (compared case-insensitively).
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "exr"];

/// Write an RGBA8 frame as PNG.
pub fn write_png(path: &Path, frame: &Frame) -> Result<()> {
    write_rgba8(path, frame.width, frame.height, frame.bytes())
}

pub fn write_rgba8(path: &Path, width: u32, height: u32, bytes: Vec<u8>) -> Result<()> {
    write_atomic_bytes(path, &encode_rgba8(path, width, height, bytes)?)
}

/// RGBA8 pixels encoded in the format `path`'s extension names: PNG (also without an extension,
/// and for `-`, stdout) or EXR (as float).
pub fn encode_rgba8(path: &Path, width: u32, height: u32, bytes: Vec<u8>) -> Result<Vec<u8>> {
    let img =
        RgbaImage::from_raw(width, height, bytes).context("image buffer has the wrong size")?;
    match extension_of(path).as_deref() {
        Some("png") | None => {
            let mut buf = Cursor::new(Vec::new());
            img.write_to(&mut buf, ImageFormat::Png)
                .with_context(|| format!("encoding {}", path.display()))?;
            Ok(buf.into_inner())
        }
        Some("exr") => {
            let f = image::DynamicImage::ImageRgba8(img).to_rgba32f();
            encode_exr(f.width(), f.height(), f.into_raw())
        }
        Some(other) => bail!(
            "cannot write `{other}` images (use .png or .exr): {}",
            path.display()
        ),
    }
}

/// Write float RGBA (any range) as OpenEXR.
pub fn write_exr(path: &Path, width: u32, height: u32, data: Vec<f32>) -> Result<()> {
    let bytes =
        encode_exr(width, height, data).with_context(|| format!("encoding {}", path.display()))?;
    write_atomic_bytes(path, &bytes)
}

/// Float RGBA (any range) as OpenEXR: ZIP-compressed scan lines of 16 rows in increasing order,
/// compressed on this thread, so the same pixels give the same bytes on every run (the exr
/// crate's parallel writer may emit the blocks in any order).
pub fn encode_exr(width: u32, height: u32, data: Vec<f32>) -> Result<Vec<u8>> {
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
        .context("encoding OpenEXR")?;
    Ok(buf.into_inner())
}

/// Read a float RGBA image (EXR or PNG) as f32 values; `check` sees its size (read from the
/// file's header) before anything is decoded.
pub fn read_rgba32f(
    path: &Path,
    check: impl FnOnce(u32, u32) -> Result<()>,
) -> Result<(u32, u32, Vec<f32>)> {
    let img = decode_image_file(path, check)
        .with_context(|| format!("cannot read image {}", path.display()))?;
    let f = img.to_rgba32f();
    Ok((f.width(), f.height(), f.into_raw()))
}

/// Decode an image file: refused by type before it is opened (a FIFO would block, a device
/// never end), its size read from its header and given to `check` before anything is decoded,
/// then decoded with the image crate's allocation limit set to fit that size (its default of
/// 512 MB would refuse valid files the texel budget allows).
pub fn decode_image_file(
    path: &Path,
    check: impl FnOnce(u32, u32) -> Result<()>,
) -> Result<DynamicImage> {
    crate::limits::check_regular(path)?;
    decode_checked(|| image::ImageReader::open(path), check)
}

/// Decode an image held in memory (an embedded asset), as [`decode_image_file`].
pub fn decode_image_bytes(
    bytes: &[u8],
    check: impl FnOnce(u32, u32) -> Result<()>,
) -> Result<DynamicImage> {
    decode_checked(|| Ok(image::ImageReader::new(Cursor::new(bytes))), check)
}

/// The size of an image file from its header (nothing decoded).
pub fn image_file_size(path: &Path) -> Result<(u32, u32)> {
    crate::limits::check_regular(path)?;
    Ok(image::ImageReader::open(path)?
        .with_guessed_format()?
        .into_dimensions()?)
}

/// The size of an image in memory from its header.
pub fn image_bytes_size(bytes: &[u8]) -> Result<(u32, u32)> {
    Ok(image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()?
        .into_dimensions()?)
}

fn decode_checked<R: std::io::BufRead + std::io::Seek>(
    open: impl Fn() -> std::io::Result<image::ImageReader<R>>,
    check: impl FnOnce(u32, u32) -> Result<()>,
) -> Result<DynamicImage> {
    let (w, h) = open()?.with_guessed_format()?.into_dimensions()?;
    check(w, h)?;
    let mut reader = open()?.with_guessed_format()?;
    let mut limits = image::Limits::no_limits();
    // The decoded image (at most 16 bytes a pixel, RGBA f32) and the decoder's own buffers.
    limits.max_alloc = Some(
        (w as u64 * h as u64)
            .saturating_mul(32)
            .saturating_add(64 << 20),
    );
    reader.limits(limits);
    Ok(reader.decode()?)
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
