//! Textures a tool has already stored: DDS files (through the `ddsfile` crate), read with their
//! own format, colour space, blocks and MIP levels, so that what is simulated is exactly what an
//! external encoder wrote.
//!
//! A DDS file is recognised by its extension (`.dds`). Its DXGI format (or the legacy FourCC
//! `DXT1`/`DXT5`/`ATI1`/`ATI2`) names the texsim format; array layer 0 of a 2D texture is read;
//! levels the file lacks are made from its last level (`Texture::from_stored_levels`).

use std::path::Path;

use anyhow::{bail, Context, Result};
use ddsfile::{D3DFormat, Dds, DxgiFormat};
use texsim_models::formats::{ColorSpace, TexelFormat};
use texsim_models::texture::Texture;

/// Whether a texture file is a container texsim reads itself (by extension).
pub fn is_container(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("dds"))
}

/// The texsim format and colour space of a DDS file's format, if texsim has it.
fn format_of(dds: &Dds) -> Option<(TexelFormat, ColorSpace)> {
    use ColorSpace::{Linear, Srgb};
    if let Some(f) = dds.get_dxgi_format() {
        return Some(match f {
            DxgiFormat::R8G8B8A8_UNorm => (TexelFormat::Rgba8, Linear),
            DxgiFormat::R8G8B8A8_UNorm_sRGB => (TexelFormat::Rgba8, Srgb),
            DxgiFormat::R8_UNorm => (TexelFormat::R8, Linear),
            DxgiFormat::R8G8_UNorm => (TexelFormat::Rg8, Linear),
            DxgiFormat::BC1_UNorm => (TexelFormat::Bc1, Linear),
            DxgiFormat::BC1_UNorm_sRGB => (TexelFormat::Bc1, Srgb),
            DxgiFormat::BC3_UNorm => (TexelFormat::Bc3, Linear),
            DxgiFormat::BC3_UNorm_sRGB => (TexelFormat::Bc3, Srgb),
            DxgiFormat::BC4_UNorm => (TexelFormat::Bc4, Linear),
            DxgiFormat::BC5_UNorm => (TexelFormat::Bc5, Linear),
            DxgiFormat::BC7_UNorm => (TexelFormat::Bc7, Linear),
            DxgiFormat::BC7_UNorm_sRGB => (TexelFormat::Bc7, Srgb),
            DxgiFormat::R16_UNorm => (TexelFormat::R16, Linear),
            DxgiFormat::R16G16_UNorm => (TexelFormat::Rg16, Linear),
            DxgiFormat::R16G16B16A16_Float => (TexelFormat::Rgba16f, Linear),
            DxgiFormat::R9G9B9E5_SharedExp => (TexelFormat::Rgb9e5, Linear),
            _ => return None,
        });
    }
    Some(match dds.get_d3d_format()? {
        D3DFormat::DXT1 => (TexelFormat::Bc1, Linear),
        D3DFormat::DXT5 => (TexelFormat::Bc3, Linear),
        _ => return None,
    })
}

/// A DDS file's header: its size, format and colour space (the data is read, not decoded).
pub fn probe_dds(path: &Path) -> Result<(u32, u32, TexelFormat, ColorSpace)> {
    let dds = read(path)?;
    let (format, space) = describe(path, &dds)?;
    Ok((dds.get_width(), dds.get_height(), format, space))
}

fn read(path: &Path) -> Result<Dds> {
    let file = std::fs::File::open(path)?;
    Dds::read(std::io::BufReader::new(file)).map_err(|e| anyhow::anyhow!("not a DDS file: {e}"))
}

fn describe(path: &Path, dds: &Dds) -> Result<(TexelFormat, ColorSpace)> {
    if dds.get_depth() > 1 {
        bail!(
            "{}: a volume texture (depth {}) is not a 2D texture",
            path.display(),
            dds.get_depth()
        );
    }
    format_of(dds).with_context(|| {
        let name = match (dds.get_dxgi_format(), dds.get_d3d_format()) {
            (Some(f), _) => format!("{f:?}"),
            (None, Some(f)) => format!("{f:?}"),
            _ => "an unknown format".into(),
        };
        format!(
            "{}: {name} is not a texel format texsim has (R8G8B8A8_UNORM[_SRGB], R8_UNORM, R8G8_UNORM, BC1/BC3/BC7_UNORM[_SRGB], BC4/BC5_UNORM, R16_UNORM, R16G16_UNORM, R16G16B16A16_FLOAT, R9G9B9E5_SHAREDEXP, DXT1, DXT5)",
            path.display()
        )
    })
}

/// Load a DDS texture. A scene's `format` and `color_space`, when not the defaults, must be the
/// file's: the file says how its texels are stored.
pub fn load_dds(path: &Path, format: TexelFormat, space: ColorSpace) -> Result<Texture> {
    let dds = read(path)?;
    let (file_format, file_space) = describe(path, &dds)?;
    let asked = (format, space);
    if asked != (TexelFormat::Rgba8, ColorSpace::Linear) && asked != (file_format, file_space) {
        bail!(
            "{} holds {}{} texels; the scene asks for {}{} (leave `format` and `color_space` out, or give the file's)",
            path.display(),
            file_format.name(),
            if file_space == ColorSpace::Srgb { " sRGB" } else { "" },
            format.name(),
            if space == ColorSpace::Srgb { " sRGB" } else { "" },
        );
    }
    let (w, h) = (dds.get_width(), dds.get_height());
    let data = dds
        .get_data(0)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut levels = Vec::new();
    let mut at = 0usize;
    for i in 0..dds.get_num_mipmap_levels().max(1) {
        let n = file_format.level_bytes((w >> i).max(1), (h >> i).max(1));
        let end = (at + n).min(data.len());
        levels.push(&data[at..end]);
        at = end;
        if (w >> i) <= 1 && (h >> i) <= 1 {
            break;
        }
    }
    Texture::from_stored_levels(w, h, file_format, file_space, &levels)
        .with_context(|| format!("{} is truncated or malformed", path.display()))
}
