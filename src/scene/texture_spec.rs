//! How a scene names a texture: a file, or a built-in generator with its parameters.

use serde::{Deserialize, Serialize};

/// The source of a texture's level-0 texels. Stored in scene files and in trace headers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TextureSpec {
    /// A PNG or EXR file. The path is relative to the file that names it (scene or trace).
    File { path: String },
    /// A checkerboard of `squares`×`squares` squares over `size` texels.
    Checker {
        size: [u32; 2],
        squares: u32,
        colors: [[u8; 4]; 2],
    },
    /// One colour everywhere.
    Constant { size: [u32; 2], color: [u8; 4] },
    /// One line of text in the built-in 5×7 font, centred, each font pixel `scale` = [sx, sy]
    /// texels (sy ≠ sx stretches the writing), `colors` = [background, ink].
    Text {
        size: [u32; 2],
        text: String,
        scale: [u32; 2],
        colors: [[u8; 4]; 2],
    },
}
