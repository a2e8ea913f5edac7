//! The joint weighted median filter's settings (the op: `crate::ops::median`).

use crate::error::{Error, Result};

/// The filter's settings. Only the radius is chosen: the grid has at most 11 x 11 samples
/// (`step = ceil(radius / 5)` px apart), `ss = 0.7 radius`, `sc = 0.1` (RGB in [0, 1]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MedianFilter {
    /// Half-size of the window in pixels (>= 1).
    pub radius: u32,
}

/// Colour sigma of the weights (RGB in [0, 1], Euclidean).
pub const SIGMA_COLOR: f32 = 0.1;
/// Largest grid half-size in samples (the kernel's private arrays hold (2 n + 1)^2).
pub const MAX_N: u32 = 5;
/// The GPU's bisection stops when the bracket is this narrow (px).
pub const BRACKET: f32 = 1.0 / 1024.0;

impl MedianFilter {
    pub fn new(radius: u32) -> Result<MedianFilter> {
        if radius == 0 || radius > 64 {
            return Err(Error::InvalidArgument(format!("median filter radius {radius}: need 1..=64 px")));
        }
        Ok(MedianFilter { radius })
    }
    /// Pixels between samples.
    pub fn step(&self) -> u32 {
        self.radius.div_ceil(MAX_N)
    }
    /// Samples either side of the centre on each axis.
    pub fn n(&self) -> u32 {
        self.radius / self.step()
    }
    pub fn sigma_space(&self) -> f32 {
        0.7 * self.radius as f32
    }
}

impl std::fmt::Display for MedianFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "weighted median r{} (every {} px, sigma space {:.1} px, colour {})", self.radius, self.step(), self.sigma_space(), SIGMA_COLOR)
    }
}
