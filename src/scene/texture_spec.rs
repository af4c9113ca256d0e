//! How a scene names a texture: a file, or a built-in generator with its parameters.

use serde::{Deserialize, Serialize};

/// The source of a texture's level-0 texels. Stored in scene files and in trace headers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TextureSpec {
    /// A PNG or EXR file. The path is relative to the file that names it (scene or trace).
    File { path: String },
    /// Image `image` (index into the file's `images`) of a glTF file (`.gltf` or `.glb`; the path
    /// relative to the file that names it): an image embedded in a buffer view or a `data:` URI.
    Gltf { path: String, image: u32 },
    /// A file embedded in texsim (the built-in scenes' textures), by name (`textures/grass.png`).
    Builtin { name: String },
    /// A checkerboard of `squares`×`squares` squares over `size` texels.
    Checker {
        size: [u32; 2],
        squares: u32,
        colors: [[u8; 4]; 2],
    },
    /// One colour everywhere.
    Constant { size: [u32; 2], color: [u8; 4] },
    /// A 16-bit height field (high byte in R and B, low byte in G, for `height16` bump maps):
    /// a sum of triangle waves h = Σ a·|2·p − W|/W with p = (k_x·x + k_y·y) mod W, each
    /// `waves` entry [k_x, k_y, a] (integer wave numbers per texture, so it tiles), normalised
    /// to 0..=65535. Square power-of-two `size` = W.
    Waves { size: u32, waves: Vec<[i32; 3]> },
    /// A 16-bit triangle-wave stripe profile along u (like `waves` with one wave [periods, 0, 1]).
    Stripes { size: u32, periods: u32 },
    /// One line of text in the built-in 5×7 font, centred, each font pixel `scale` = [sx, sy]
    /// texels (sy ≠ sx stretches the writing), `colors` = [background, ink].
    Text {
        size: [u32; 2],
        text: String,
        scale: [u32; 2],
        colors: [[u8; 4]; 2],
    },
}

/// The source of a latitude-longitude environment map (world space, +y up; u = ½ looks down
/// −z, v = 0 is the zenith). Linear RGB radiance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum EnvSpec {
    /// An OpenEXR file (RGB float), relative to the file that names it.
    File { path: String },
    /// An environment map embedded in texsim, by name (`env/night.exr`).
    Builtin { name: String },
    /// A night sky: the upper half blends from `zenith` (top row) to `horizon` (middle row),
    /// the lower half is `ground`; a disc of radiance `moon` with radius `moon_radius` texels
    /// around texel `moon_center`.
    MoonSky {
        size: [u32; 2],
        zenith: [f32; 3],
        horizon: [f32; 3],
        ground: [f32; 3],
        moon: [f32; 3],
        moon_center: [u32; 2],
        moon_radius: u32,
    },
    /// Horizontal bands of colour: `colors` from the zenith to the nadir, blended linearly in
    /// v between band centres.
    Ramp {
        size: [u32; 2],
        colors: Vec<[f32; 3]>,
    },
}
