//! Textures a tool has already stored: DDS files (the `ddsfile` crate) and KTX2 files (the
//! `ktx2` crate), read with their own format, colour space, blocks and MIP levels, so that what
//! is simulated is exactly what an external encoder wrote.
//!
//! A container is recognised by its extension (`.dds`, `.ktx2`). Its format (DXGI or the legacy
//! FourCCs `DXT1`/`DXT5` for DDS, VkFormat for KTX2) names the texsim format; array layer 0 (face
//! 0) of a 2D texture is read; levels the file lacks are made from its last level
//! (`Texture::from_stored_levels`). Supercompressed KTX2 files (Basis, zstd) are refused.

use std::path::Path;

use anyhow::{bail, Context, Result};
use ddsfile::{D3DFormat, Dds, DxgiFormat};
use texsim_models::formats::{ColorSpace, TexelFormat};
use texsim_models::texture::Texture;

/// Whether a texture file is a container texsim reads itself (by extension).
pub fn is_container(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("dds") || e.eq_ignore_ascii_case("ktx2"))
}

fn is_ktx2(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("ktx2"))
}

/// A container's level 0 size, format and colour space, and its levels' bytes (level 0 first).
struct Stored {
    width: u32,
    height: u32,
    format: TexelFormat,
    space: ColorSpace,
    levels: Vec<Vec<u8>>,
}

const FORMATS_WE_HAVE: &str = "R8G8B8A8_UNORM/SRGB, R8_UNORM, R8G8_UNORM, BC1/BC3/BC7 UNORM/SRGB, BC4/BC5_UNORM, R16_UNORM, R16G16_UNORM, R16G16B16A16 float, RGB9E5 (and DDS's DXT1, DXT5)";

/// The texsim format and colour space of a KTX2 file's VkFormat, if texsim has it.
fn ktx2_format(f: ktx2::Format) -> Option<(TexelFormat, ColorSpace)> {
    use ktx2::Format as F;
    use ColorSpace::{Linear, Srgb};
    Some(match f {
        F::R8G8B8A8_UNORM => (TexelFormat::Rgba8, Linear),
        F::R8G8B8A8_SRGB => (TexelFormat::Rgba8, Srgb),
        F::R8_UNORM => (TexelFormat::R8, Linear),
        F::R8G8_UNORM => (TexelFormat::Rg8, Linear),
        F::BC1_RGBA_UNORM_BLOCK | F::BC1_RGB_UNORM_BLOCK => (TexelFormat::Bc1, Linear),
        F::BC1_RGBA_SRGB_BLOCK | F::BC1_RGB_SRGB_BLOCK => (TexelFormat::Bc1, Srgb),
        F::BC3_UNORM_BLOCK => (TexelFormat::Bc3, Linear),
        F::BC3_SRGB_BLOCK => (TexelFormat::Bc3, Srgb),
        F::BC4_UNORM_BLOCK => (TexelFormat::Bc4, Linear),
        F::BC5_UNORM_BLOCK => (TexelFormat::Bc5, Linear),
        F::BC7_UNORM_BLOCK => (TexelFormat::Bc7, Linear),
        F::BC7_SRGB_BLOCK => (TexelFormat::Bc7, Srgb),
        F::R16_UNORM => (TexelFormat::R16, Linear),
        F::R16G16_UNORM => (TexelFormat::Rg16, Linear),
        F::R16G16B16A16_SFLOAT => (TexelFormat::Rgba16f, Linear),
        F::E5B9G9R9_UFLOAT_PACK32 => (TexelFormat::Rgb9e5, Linear),
        _ => return None,
    })
}

fn open_ktx2(path: &Path) -> Result<Stored> {
    let bytes = std::fs::read(path)?;
    let r = ktx2::Reader::new(&bytes[..]).map_err(|e| anyhow::anyhow!("not a KTX2 file: {e:?}"))?;
    let h = r.header();
    if let Some(scheme) = h.supercompression_scheme {
        bail!(
            "{}: supercompressed KTX2 ({scheme:?}) is not read; store the blocks uncompressed",
            path.display(),
        );
    }
    if h.pixel_depth > 1 {
        bail!(
            "{}: a volume texture (depth {}) is not a 2D texture",
            path.display(),
            h.pixel_depth
        );
    }
    let (format, space) = h.format.and_then(ktx2_format).with_context(|| {
        format!(
            "{}: {:?} is not a texel format texsim has ({FORMATS_WE_HAVE})",
            path.display(),
            h.format
        )
    })?;
    let (width, height) = (h.pixel_width, h.pixel_height.max(1));
    // Each level holds layers × faces images; the first is layer 0, face 0.
    let levels = r
        .levels()
        .enumerate()
        .map(|(i, l)| {
            let n = format.level_bytes((width >> i).max(1), (height >> i).max(1));
            l.data[..n.min(l.data.len())].to_vec()
        })
        .collect();
    Ok(Stored {
        width,
        height,
        format,
        space,
        levels,
    })
}

fn open_dds(path: &Path) -> Result<Stored> {
    let dds = read(path)?;
    let (format, space) = describe(path, &dds)?;
    let (width, height) = (dds.get_width(), dds.get_height());
    let data = dds
        .get_data(0)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut levels = Vec::new();
    let mut at = 0usize;
    for i in 0..dds.get_num_mipmap_levels().max(1) {
        let n = format.level_bytes((width >> i).max(1), (height >> i).max(1));
        let end = (at + n).min(data.len());
        levels.push(data[at..end].to_vec());
        at = end;
        if (width >> i) <= 1 && (height >> i) <= 1 {
            break;
        }
    }
    Ok(Stored {
        width,
        height,
        format,
        space,
        levels,
    })
}

fn open(path: &Path) -> Result<Stored> {
    // A regular file no larger than the maps' budget: its bytes are read whole.
    crate::limits::check_regular(path)?;
    let len = std::fs::metadata(path)?.len();
    crate::limits::check(
        format_args!("texture file {}: {len} bytes", path.display()),
        len,
        crate::limits::budget().map_bytes,
        "map-bytes",
    )?;
    if is_ktx2(path) {
        open_ktx2(path)
    } else {
        open_dds(path)
    }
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

/// A container's level-0 size from its header alone (the data is neither read nor decoded).
pub fn probe(path: &Path) -> Result<(u32, u32)> {
    use std::io::Read;
    crate::limits::check_regular(path)?;
    let mut file = std::fs::File::open(path)?;
    if is_ktx2(path) {
        let mut head = [0u8; ktx2::Header::LENGTH];
        file.read_exact(&mut head)
            .map_err(|_| anyhow::anyhow!("not a KTX2 file: shorter than its header"))?;
        let h = ktx2::Header::from_bytes(&head)
            .map_err(|e| anyhow::anyhow!("not a KTX2 file: {e:?}"))?;
        return Ok((h.pixel_width, h.pixel_height.max(1)));
    }
    let mut magic = [0u8; 4];
    file.read_exact(&mut magic)?;
    if &magic != b"DDS " {
        bail!("not a DDS file: no DDS magic number");
    }
    let h = ddsfile::Header::read(std::io::BufReader::new(file))
        .map_err(|e| anyhow::anyhow!("not a DDS file: {e}"))?;
    Ok((h.width, h.height))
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
            "{}: {name} is not a texel format texsim has ({FORMATS_WE_HAVE})",
            path.display()
        )
    })
}

/// Load a container's texture. A scene's `format` and `color_space`, when not the defaults,
/// must be the file's: the file says how its texels are stored.
pub fn load(path: &Path, format: TexelFormat, space: ColorSpace) -> Result<Texture> {
    let s = open(path)?;
    let asked = (format, space);
    let srgb = |c: ColorSpace| if c == ColorSpace::Srgb { " sRGB" } else { "" };
    if asked != (TexelFormat::Rgba8, ColorSpace::Linear) && asked != (s.format, s.space) {
        bail!(
            "{} holds {}{} texels; the scene asks for {}{} (leave `format` and `color_space` out, or give the file's)",
            path.display(),
            s.format.name(),
            srgb(s.space),
            format.name(),
            srgb(space),
        );
    }
    let levels: Vec<&[u8]> = s.levels.iter().map(|l| &l[..]).collect();
    Texture::from_stored_levels(s.width, s.height, s.format, s.space, &levels)
        .with_context(|| format!("{} is truncated or malformed", path.display()))
}
