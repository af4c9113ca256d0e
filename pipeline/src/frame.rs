//! The output image of a replay.

use texsim_models::stages::output::{OutputConfig, OutputEncoding};

/// An RGBA8 frame, row-major, with the pixels that fragments wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<[u8; 4]>,
    /// Pixels a fragment wrote.
    pub covered: Vec<bool>,
    /// How the RGB levels encode the linear colour (an sRGB target's are sRGB codes).
    pub encoding: OutputEncoding,
}

impl Frame {
    /// A linear frame filled with `background`.
    pub fn new(width: u32, height: u32, background: [u8; 4]) -> Self {
        let n = width as usize * height as usize;
        Frame {
            width,
            height,
            rgba: vec![background; n],
            covered: vec![false; n],
            encoding: OutputEncoding::Linear,
        }
    }

    /// The frame an output unit writes: its encoding, and the (linear) scene background as
    /// that output writes it.
    pub fn for_output(width: u32, height: u32, background: [u8; 4], out: &OutputConfig) -> Self {
        Frame {
            encoding: out.encoding,
            ..Frame::new(width, height, out.background(background))
        }
    }

    #[inline]
    pub fn set(&mut self, x: u32, y: u32, c: [u8; 4]) {
        let i = (y * self.width + x) as usize;
        self.rgba[i] = c;
        self.covered[i] = true;
    }

    pub fn get(&self, x: u32, y: u32) -> [u8; 4] {
        self.rgba[(y * self.width + x) as usize]
    }

    /// Raw bytes, RGBA order.
    pub fn bytes(&self) -> Vec<u8> {
        self.rgba.iter().flatten().copied().collect()
    }
}
