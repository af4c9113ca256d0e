//! Making a texture from its [`TextureSpec`]: decode a PNG/EXR file or run a generator.
//!
//! Files become RGBA8: 8-bit images as they are, 16-bit ones scaled by the `image` crate, float
//! images (EXR) clamped to [0, 1] and scaled by 255 with rounding. Generators are exact integer
//! functions of the texel position, so a trace can recreate them bit for bit.

use std::path::Path;

use anyhow::{bail, Context, Result};
use image::DynamicImage;
use texsim_models::formats::{ColorSpace, TexelFormat};
use texsim_models::texture::Texture;

use super::{EnvSpec, TextureSpec};

/// Largest generated texture side; files are bounded by `Texture::from_rgba8` (65536).
const MAX_GENERATED_SIDE: u32 = 16384;

/// Largest side of a texture file.
const MAX_FILE_SIDE: u32 = 65536;

impl TextureSpec {
    /// The texture's size without making it: a generator's from its parameters, a file's from
    /// its header (nothing decoded). Sizes outside the limits are refused here.
    pub fn probe_size(&self, base_dir: &Path) -> Result<[u32; 2]> {
        let size = match self {
            TextureSpec::File { path } => {
                let full = base_dir.join(path);
                let (w, h) = if super::container::is_container(&full) {
                    super::container::probe(&full)
                        .with_context(|| format!("loading texture file {}", full.display()))?
                } else {
                    crate::images::image_file_size(&full)
                        .with_context(|| format!("loading texture file {}", full.display()))?
                };
                check_file_size(&format!("texture file {}", full.display()), w, h)?;
                [w, h]
            }
            TextureSpec::Builtin { name } => {
                let (w, h) = crate::images::image_bytes_size(builtin_asset(name)?)?;
                [w, h]
            }
            TextureSpec::Gltf { path, image } => gltf_image_size(&base_dir.join(path), *image)?,
            TextureSpec::Checker { size, .. }
            | TextureSpec::Constant { size, .. }
            | TextureSpec::Text { size, .. } => *size,
            TextureSpec::Waves { size, .. } | TextureSpec::Stripes { size, .. } => [*size, *size],
        };
        if !matches!(
            self,
            TextureSpec::File { .. } | TextureSpec::Builtin { .. } | TextureSpec::Gltf { .. }
        ) {
            check_size(size)?;
        }
        Ok(size)
    }

    /// Make the texture as RGBA8 linear (level 0 and its pyramid). `base_dir` resolves relative
    /// file paths. Refused before any work: sizes beyond the limits, a texture beyond the
    /// `map-bytes` budget, a generator costing more than the `generator-work` budget.
    pub fn load(&self, base_dir: &Path) -> Result<Texture> {
        self.load_stored(base_dir, TexelFormat::Rgba8, ColorSpace::Linear)
    }

    /// Make the texture stored in `format` and `space` (`Texture::stored`).
    pub fn load_stored(
        &self,
        base_dir: &Path,
        format: TexelFormat,
        space: ColorSpace,
    ) -> Result<Texture> {
        let [w, h] = self.probe_size(base_dir)?;
        let budget = crate::limits::budget();
        crate::limits::check_map("the texture", crate::limits::MapKind::Texture, w, h)?;
        if let TextureSpec::Waves { waves, .. } = self {
            crate::limits::check(
                format_args!(
                    "waves: {} waves × {w}×{h} texels, the generator's work",
                    waves.len()
                ),
                (waves.len() as u64).saturating_mul(w as u64 * h as u64),
                budget.generator_work,
                "generator-work",
            )?;
        }
        if let TextureSpec::File { path } = self {
            let full = base_dir.join(path);
            if super::container::is_container(&full) {
                return super::container::load(&full, format, space)
                    .with_context(|| format!("loading texture file {}", full.display()));
            }
        }
        let mut source16 = None;
        // A 16-bit or float format is stored from the file's own precision.
        let mut wide = None;
        let (width, height, texels) = match self {
            TextureSpec::File { path } => {
                let full = base_dir.join(path);
                let img = crate::images::decode_image_file(&full, |_, _| Ok(()))
                    .with_context(|| format!("loading texture file {}", full.display()))?;
                source16 = first_channel16(&img);
                wide = format.wide().map(|_| values_of(&img));
                texels_of(img)
            }
            TextureSpec::Gltf { path, image } => {
                let img = gltf_image(&base_dir.join(path), *image)?;
                source16 = first_channel16(&img);
                texels_of(img)
            }
            TextureSpec::Builtin { name } => {
                let img = crate::images::decode_image_bytes(builtin_asset(name)?, |_, _| Ok(()))
                    .with_context(|| format!("decoding built-in texture {name}"))?;
                source16 = first_channel16(&img);
                wide = format.wide().map(|_| values_of(&img));
                texels_of(img)
            }
            TextureSpec::Checker {
                size,
                squares,
                colors,
            } => {
                check_size(*size)?;
                if *squares == 0 {
                    bail!("checker: squares = 0 is invalid (expected >= 1)");
                }
                let [w, h] = *size;
                let texels = (0..h)
                    .flat_map(|y| {
                        (0..w).map(move |x| {
                            let sx = (x as u64 * *squares as u64) / w as u64;
                            let sy = (y as u64 * *squares as u64) / h as u64;
                            colors[((sx + sy) & 1) as usize]
                        })
                    })
                    .collect();
                (w, h, texels)
            }
            TextureSpec::Text {
                size,
                text,
                scale,
                colors,
            } => {
                check_size(*size)?;
                let glyphs = text
                    .chars()
                    .map(|c| {
                        super::font::glyph(c).with_context(|| {
                            format!("text: the built-in font has no glyph for {c:?}")
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                let [sx, sy] = *scale;
                if sx == 0 || sy == 0 {
                    bail!("text: scale = [{sx}, {sy}] is invalid (expected >= 1 on each axis)");
                }
                let [w, h] = *size;
                let text_w = (glyphs.len() as u64 * super::font::ADVANCE as u64).saturating_sub(1)
                    * sx as u64;
                let text_h = super::font::GLYPH_H as u64 * sy as u64;
                if text_w > w as u64 || text_h > h as u64 {
                    bail!(
                        "text: {text_w}x{text_h} texels of writing do not fit the {w}x{h} texture"
                    );
                }
                let (x0, y0) = ((w as u64 - text_w) / 2, (h as u64 - text_h) / 2);
                let texels = (0..h as u64)
                    .flat_map(|y| {
                        let glyphs = &glyphs;
                        (0..w as u64).map(move |x| {
                            let inside = x >= x0 && y >= y0 && x < x0 + text_w && y < y0 + text_h;
                            let ink = inside
                                && super::font::text_pixel(
                                    glyphs,
                                    ((x - x0) / sx as u64) as u32,
                                    ((y - y0) / sy as u64) as u32,
                                );
                            colors[ink as usize]
                        })
                    })
                    .collect();
                (w, h, texels)
            }
            TextureSpec::Waves { size, waves } => {
                let w = *size;
                check_size([w, w])?;
                if !w.is_power_of_two() {
                    bail!("waves: size = {w} must be a power of two");
                }
                if waves.is_empty() || waves.iter().any(|k| k[2] <= 0) {
                    bail!("waves: give at least one [k_x, k_y, a] with a > 0");
                }
                (w, w, wave_texels(w, waves))
            }
            TextureSpec::Stripes { size, periods } => {
                let w = *size;
                check_size([w, w])?;
                if !w.is_power_of_two() || *periods == 0 {
                    bail!("stripes: size = {w} must be a power of two and periods >= 1");
                }
                (w, w, wave_texels(w, &[[*periods as i32, 0, 1]]))
            }
            TextureSpec::Constant { size, color } => {
                check_size(*size)?;
                (
                    size[0],
                    size[1],
                    vec![*color; size[0] as usize * size[1] as usize],
                )
            }
        };
        if let Some(values) = wide {
            return Ok(Texture::stored_wide(width, height, values, format)?);
        }
        let mut tex = Texture::stored(width, height, texels, format, space)?;
        tex.source16 = source16;
        Ok(tex)
    }
}

/// The 16-bit triangle-wave height field of `TextureSpec::Waves`, exact integers.
fn wave_texels(w: u32, waves: &[[i32; 3]]) -> Vec<[u8; 4]> {
    let wi = w as i64;
    let total: i64 = waves.iter().map(|k| k[2] as i64).sum::<i64>() * wi;
    (0..wi)
        .flat_map(|y| {
            (0..wi).map(move |x| {
                let s: i64 = waves
                    .iter()
                    .map(|k| {
                        let p = (k[0] as i64 * x + k[1] as i64 * y).rem_euclid(wi);
                        k[2] as i64 * (2 * p - wi).abs()
                    })
                    .sum();
                let h = ((s * 65535 + total / 2) / total) as u16;
                let [lo, hi] = h.to_le_bytes();
                [hi, lo, hi, 255]
            })
        })
        .collect()
}

impl EnvSpec {
    /// What messages call this map: its file, or its generator and size.
    pub fn label(&self, base_dir: &Path) -> String {
        match self {
            EnvSpec::File { path } => format!("environment file {}", base_dir.join(path).display()),
            EnvSpec::Builtin { name } => format!("built-in environment {name}"),
            EnvSpec::MoonSky { size, .. } => {
                format!("environment (moon-sky {}x{})", size[0], size[1])
            }
            EnvSpec::Ramp { size, .. } => format!("environment (ramp {}x{})", size[0], size[1]),
        }
    }

    /// The map's size without making it (a file's from its header). Sides that are not powers
    /// of two are refused here.
    pub fn probe_size(&self, base_dir: &Path) -> Result<[u32; 2]> {
        let [w, h] = match self {
            EnvSpec::File { path } => {
                let full = base_dir.join(path);
                let (w, h) = crate::images::image_file_size(&full)
                    .with_context(|| format!("loading environment file {}", full.display()))?;
                [w, h]
            }
            EnvSpec::Builtin { name } => {
                let (w, h) = crate::images::image_bytes_size(builtin_asset(name)?)?;
                [w, h]
            }
            EnvSpec::MoonSky { size, .. } | EnvSpec::Ramp { size, .. } => {
                check_size(*size)?;
                *size
            }
        };
        if !(w.is_power_of_two() && h.is_power_of_two()) {
            bail!(
                "{} is {w}x{h}: sides must be powers of two",
                self.label(base_dir)
            );
        }
        Ok([w, h])
    }

    /// Make the map: (width, height, linear RGB texels). `base_dir` resolves file paths.
    pub fn load(&self, base_dir: &Path) -> Result<(u32, u32, Vec<[f32; 3]>)> {
        let [pw, ph] = self.probe_size(base_dir)?;
        crate::limits::check_map(
            self.label(base_dir),
            crate::limits::MapKind::Environment,
            pw,
            ph,
        )?;
        // Slightly negative values (encoder ringing) are no radiance: clamp them to 0.
        let rgb_of = |img: DynamicImage| -> Vec<[f32; 3]> {
            img.to_rgb32f()
                .pixels()
                .map(|p| p.0.map(|x| if x < 0.0 { 0.0 } else { x }))
                .collect()
        };
        let (w, h, rgb) = match self {
            EnvSpec::File { path } => {
                let full = base_dir.join(path);
                let img = crate::images::decode_image_file(&full, |_, _| Ok(()))
                    .with_context(|| format!("decoding environment file {}", full.display()))?;
                (img.width(), img.height(), rgb_of(img))
            }
            EnvSpec::Builtin { name } => {
                let img = crate::images::decode_image_bytes(builtin_asset(name)?, |_, _| Ok(()))
                    .with_context(|| format!("decoding built-in environment {name}"))?;
                (img.width(), img.height(), rgb_of(img))
            }
            EnvSpec::MoonSky {
                size,
                zenith,
                horizon,
                ground,
                moon,
                moon_center,
                moon_radius,
            } => {
                check_size(*size)?;
                let [w, h] = *size;
                let half = (h / 2).max(1);
                let (cx, cy, r) = (
                    moon_center[0] as i64,
                    moon_center[1] as i64,
                    *moon_radius as i64,
                );
                let rgb = (0..h)
                    .flat_map(|y| {
                        (0..w).map(move |x| {
                            let (dx, dy) = (x as i64 - cx, y as i64 - cy);
                            if dx * dx + dy * dy <= r * r {
                                return *moon;
                            }
                            if y >= half {
                                return *ground;
                            }
                            let t = y as f64 / (half.max(2) - 1) as f64;
                            [0, 1, 2].map(|c| {
                                (zenith[c] as f64 + t * (horizon[c] as f64 - zenith[c] as f64))
                                    as f32
                            })
                        })
                    })
                    .collect();
                (w, h, rgb)
            }
            EnvSpec::Ramp { size, colors } => {
                check_size(*size)?;
                if colors.is_empty() {
                    bail!("ramp: colors is empty");
                }
                let [w, h] = *size;
                let n = colors.len();
                let rgb = (0..h)
                    .flat_map(|y| {
                        // Band centres at (i + ½)/n of the height; blend between neighbours.
                        let s = ((y as f64 + 0.5) / h as f64) * n as f64 - 0.5;
                        let i0 = (s.floor().max(0.0) as usize).min(n - 1);
                        let i1 = (i0 + 1).min(n - 1);
                        let t = (s - i0 as f64).clamp(0.0, 1.0);
                        let c = [0, 1, 2].map(|c| {
                            (colors[i0][c] as f64
                                + t * (colors[i1][c] as f64 - colors[i0][c] as f64))
                                as f32
                        });
                        (0..w).map(move |_| c)
                    })
                    .collect();
                (w, h, rgb)
            }
        };
        if let Some((i, c)) = rgb
            .iter()
            .flatten()
            .enumerate()
            .find(|(_, x)| !x.is_finite() || **x < 0.0)
        {
            let texel = i / 3;
            bail!(
                "{}: texel ({}, {}) channel {} = {c} is not a finite radiance >= 0",
                self.label(base_dir),
                texel % w as usize,
                texel / w as usize,
                ["R", "G", "B"][i % 3]
            );
        }
        Ok((w, h, rgb))
    }
}

/// The size of image `image` of the glTF file `path` (from the image's header).
fn gltf_image_size(path: &Path, image: u32) -> Result<[u32; 2]> {
    let what = || format!("glTF file {} image {image}", path.display());
    let bytes = super::gltf::image_bytes(path, image)?;
    let (w, h) = crate::images::image_bytes_size(&bytes).with_context(what)?;
    check_file_size(&what(), w, h)?;
    Ok([w, h])
}

/// Image `image` of the glTF file `path`, decoded.
fn gltf_image(path: &Path, image: u32) -> Result<DynamicImage> {
    let bytes = super::gltf::image_bytes(path, image)?;
    crate::images::decode_image_bytes(&bytes, |_, _| Ok(()))
        .with_context(|| format!("decoding glTF file {} image {image}", path.display()))
}

/// An embedded asset by name, or an error naming the known ones.
fn builtin_asset(name: &str) -> Result<&'static [u8]> {
    super::assets::asset(name).with_context(|| {
        format!(
            "no built-in file `{name}` (built-in: {})",
            super::assets::asset_names().join(", ")
        )
    })
}

/// Refuse a texture file with a side beyond 65536.
fn check_file_size(what: &str, w: u32, h: u32) -> Result<()> {
    if w == 0 || h == 0 || w > MAX_FILE_SIDE || h > MAX_FILE_SIDE {
        bail!("{what} is {w}x{h}: sides must be in 1..={MAX_FILE_SIDE}");
    }
    Ok(())
}

/// FNV-1a over the size and the f32 bits of an environment map.
pub fn env_hash(w: u32, h: u32, rgb: &[[f32; 3]]) -> u64 {
    let mut x: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        x ^= b as u64;
        x = x.wrapping_mul(0x0000_0100_0000_01b3);
    };
    for b in w.to_le_bytes().into_iter().chain(h.to_le_bytes()) {
        eat(b);
    }
    for t in rgb {
        for c in t {
            for b in c.to_bits().to_le_bytes() {
                eat(b);
            }
        }
    }
    x
}

fn check_size(size: [u32; 2]) -> Result<()> {
    let ok = |s: u32| (1..=MAX_GENERATED_SIDE).contains(&s);
    if !ok(size[0]) || !ok(size[1]) {
        bail!(
            "size = [{}, {}] is invalid (expected 1..={MAX_GENERATED_SIDE} on each side)",
            size[0],
            size[1]
        );
    }
    Ok(())
}

/// A 16-bit image's first channel at 16 bits (what `height` bump maps read); `None` for other
/// depths.
fn first_channel16(img: &DynamicImage) -> Option<Vec<u16>> {
    // Channel 0 of each pixel, without converting the whole image.
    Some(match img {
        DynamicImage::ImageLuma16(b) => b.pixels().map(|p| p.0[0]).collect(),
        DynamicImage::ImageLumaA16(b) => b.pixels().map(|p| p.0[0]).collect(),
        DynamicImage::ImageRgb16(b) => b.pixels().map(|p| p.0[0]).collect(),
        DynamicImage::ImageRgba16(b) => b.pixels().map(|p| p.0[0]).collect(),
        _ => return None,
    })
}

/// An image's texels at their own precision, 1.0 = full scale: 8-bit codes c/255, 16-bit
/// c/65535, float images' values as they are (what a 16-bit or float format is stored from).
fn values_of(img: &DynamicImage) -> Vec<[f64; 4]> {
    match img {
        DynamicImage::ImageRgb32F(_) | DynamicImage::ImageRgba32F(_) => img
            .to_rgba32f()
            .pixels()
            .map(|p| p.0.map(|x| x as f64))
            .collect(),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_)
        | DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_) => img
            .to_rgba16()
            .pixels()
            .map(|p| p.0.map(|c| c as f64 / 65535.0))
            .collect(),
        _ => img
            .to_rgba8()
            .pixels()
            .map(|p| p.0.map(|c| c as f64 / 255.0))
            .collect(),
    }
}

/// An image's texels as RGBA8 (float images clamped and rounded). The decoded image is consumed
/// (not copied) so that a large file holds its texels at most twice.
fn texels_of(img: DynamicImage) -> (u32, u32, Vec<[u8; 4]>) {
    let (w, h) = (img.width(), img.height());
    let texels = match img {
        DynamicImage::ImageRgb32F(_) | DynamicImage::ImageRgba32F(_) => img
            .to_rgba32f()
            .pixels()
            .map(|p| p.0.map(float_to_u8))
            .collect(),
        other => {
            let raw = other.into_rgba8().into_raw();
            raw.chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect()
        }
    };
    (w, h, texels)
}

/// EXR value → 8 bits: clamp to [0, 1], ×255, round half away from zero; NaN becomes 0.
fn float_to_u8(v: f32) -> u8 {
    if v.is_nan() {
        return 0;
    }
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checker_squares() {
        let spec = TextureSpec::Checker {
            size: [4, 2],
            squares: 2,
            colors: [[0; 4], [255; 4]],
        };
        let t = spec.load(Path::new(".")).unwrap();
        let l = &t.levels[0];
        let row0: Vec<u8> = (0..4).map(|x| l.texel(x, 0)[0]).collect();
        let row1: Vec<u8> = (0..4).map(|x| l.texel(x, 1)[0]).collect();
        assert_eq!(row0, [0, 0, 255, 255]);
        assert_eq!(row1, [255, 255, 0, 0]);
    }

    #[test]
    fn float_conversion() {
        assert_eq!(float_to_u8(-1.0), 0);
        assert_eq!(float_to_u8(0.5), 128);
        assert_eq!(float_to_u8(7.0), 255);
        assert_eq!(float_to_u8(f32::NAN), 0);
    }

    #[test]
    fn bad_generator_sizes_are_errors() {
        let spec = TextureSpec::Constant {
            size: [0, 4],
            color: [0; 4],
        };
        assert!(spec.load(Path::new(".")).is_err());
    }
}
