//! The logical shape of a tensor, and what it takes as the engine stores it (see
//! `crate::gpu::tensor`: four channels a texel, channel group `g` at depth `d` in layer
//! `g * D + d`).

/// Bytes of one texel (rgba32float).
pub const TEXEL_BYTES: u32 = 16;

/// Logical shape (C, D, H, W) of a tensor. 2D maps have `d == 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Shape {
    pub c: u32,
    pub d: u32,
    pub h: u32,
    pub w: u32,
}

impl Shape {
    pub const fn new(c: u32, d: u32, h: u32, w: u32) -> Shape {
        Shape { c, d, h, w }
    }
    /// A 2D map of `c` channels.
    pub const fn map(c: u32, h: u32, w: u32) -> Shape {
        Shape { c, d: 1, h, w }
    }
    /// Channel groups of four.
    pub const fn c4(&self) -> u32 {
        self.c.div_ceil(4)
    }
    /// Texture layers.
    pub const fn layers(&self) -> u32 {
        self.c4() * self.d
    }
    pub const fn numel(&self) -> usize {
        self.c as usize * self.d as usize * self.h as usize * self.w as usize
    }
    /// Device memory of the texture in bytes.
    pub const fn bytes(&self) -> u64 {
        self.layers() as u64 * self.h as u64 * self.w as u64 * TEXEL_BYTES as u64
    }
    pub fn with_c(self, c: u32) -> Shape {
        Shape { c, ..self }
    }
}

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.d == 1 {
            write!(f, "{}x{}x{}", self.c, self.h, self.w)
        } else {
            write!(f, "{}x{}x{}x{}", self.c, self.d, self.h, self.w)
        }
    }
}
