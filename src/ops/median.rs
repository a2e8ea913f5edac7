//! Joint weighted median filter of the disparity, guided by the left image: an
//! edge-aligning post-filter (not in the paper; off unless asked for). Each output pixel
//! takes the weighted median of the disparities on a `(2n + 1)^2` grid of samples around it,
//! weighted by colour similarity and distance:
//! `w(q) = exp(-|I(q) - I(p)|^2 / (2 sc^2) - |q - p|^2 / (2 ss^2))`, samples outside the
//! image dropped. Where the network's disparity spills a few pixels across an object's
//! outline, the samples of the right colour outvote it; a median, unlike a mean, does not
//! blend the two depths. (Ma et al., "Constant Time Weighted Median Filtering for Stereo
//! Matching and Beyond", ICCV 2013, use it the same way.)
//!
//! Kernel: `shaders/median.wgsl`; CPU reference: `reference::median`.

use crate::device::Gpu;
use crate::error::{Error, Result};
use crate::kernel::{groups, Dispatch, Op};
use crate::ops::elementwise::{check_not_in_place, Chans};
use crate::tensor::{Tensor, View};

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

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    size: [u32; 4],
    src: [u32; 4],
    scale: [f32; 4],
    space: [f32; 4],
}

/// Records `out = median(disp)` over the top-left `h x w` of the padded maps: `disp` one
/// channel, `guide` the normalised 3-channel image (`(rgb - mean) / std`, so the kernel
/// multiplies by `std` to compare colours in [0, 1] units), `out` a 1-channel map of the
/// padded size (only its top-left `h x w` is written).
#[allow(clippy::too_many_arguments)]
pub fn weighted_median(gpu: &Gpu, disp: Chans<'_>, guide: View<'_>, std: [f32; 3], out: &Tensor, h: u32, w: u32, filter: MedianFilter) -> Result<Op> {
    let (sd, sg, so) = (disp.shape(), guide.shape(), out.shape);
    let same = |a: crate::tensor::Shape, b: crate::tensor::Shape| a.d == 1 && b.d == 1 && a.h == b.h && a.w == b.w;
    if sd.c != 1 || sg.c != 3 || so.c != 1 || !same(sd, sg) || !same(sd, so) || h == 0 || w == 0 || h > sd.h || w > sd.w {
        return Err(Error::shape("weighted_median", format!("disparity {sd}, guide {sg}, output {so}, image {h}x{w}: need 1-, 3- and 1-channel 2D maps of one size, at least the image's")));
    }
    check_not_in_place("weighted_median", out, &[disp.tensor, guide.tensor])?;
    let pipeline = gpu.pipelines.get(gpu, "median", &[], "main", &[])?;
    let ss = filter.sigma_space();
    let params = Params {
        size: [w, h, filter.step(), filter.n()],
        src: [disp.begin, guide.group, 0, 0],
        scale: [std[0], std[1], std[2], 1.0 / (2.0 * SIGMA_COLOR * SIGMA_COLOR)],
        space: [1.0 / (2.0 * ss * ss), BRACKET, 0.0, 0.0],
    };
    let ubuf = gpu.uniform(&params, "median params");
    let bind_group = gpu.bind_group(&pipeline, &[
        (0, wgpu::BindingResource::TextureView(&disp.tensor.view)),
        (1, wgpu::BindingResource::TextureView(&guide.tensor.view)),
        (2, ubuf.as_entire_binding()),
        (3, wgpu::BindingResource::TextureView(&out.view)),
    ]);
    Ok(Op {
        name: format!("{filter} {h}x{w}"),
        kind: "median",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(w, 8), groups(h, 8), 1] }],
        macs: 0,
        owned: Vec::new(),
    })
}
