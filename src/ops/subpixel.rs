//! Sub-pixel refinement of the disparity by block matching around it: a classical polish
//! after the network (not in the paper; off unless asked for). The network regresses
//! disparity from a cost volume at a quarter of the resolution; on real photographs its
//! answer inside objects is often off by a fraction of a pixel. This stage matches the
//! full-resolution images again, as block matchers refine their integer disparities: for
//! pixel p with disparity d, the 9 x 9 window of grey values around p in the left image
//! against the right image sampled (linearly) at the same pixels shifted by d + o,
//! o = -1, 0, +1; c(o) = 1 - ZNCC. Where the window has texture (grey variance over
//! [`MIN_VARIANCE`]) and the three costs are convex (c(-1) - 2 c(0) + c(1) over
//! [`MIN_CURVATURE`]), d moves to the vertex of the parabola through them, at most 1 px.
//! Window pixels whose samples would leave the right image do not count; a pixel whose own
//! samples would is copied.
//!
//! ZNCC is invariant to gain and offset between the views. The stage cannot fix errors of
//! more than about a pixel, and in textureless or occluded areas it leaves the network's
//! answer alone (or, where the costs happen to be convex, moves it by noise).
//!
//! Kernel: `shaders/subpixel.wgsl`; CPU reference: `reference::subpixel`; Python mirror:
//! `weights-tools/evaluate.py: subpixel_refine`.

use crate::device::Gpu;
use crate::error::{Error, Result};
use crate::kernel::{groups, Dispatch, Op};
use crate::ops::elementwise::{check_not_in_place, Chans};
use crate::tensor::{Tensor, View};

/// Half-size of the matching window (9 x 9).
pub const RADIUS: u32 = 4;
/// Least `c(-1) - 2 c(0) + c(1)` (cost = 1 - ZNCC, in 0..2) for the step to be taken.
pub const MIN_CURVATURE: f32 = 0.05;
/// Least variance of the left window's grey values (in [0, 1] units).
pub const MIN_VARIANCE: f32 = 1e-4;
/// Grey from RGB.
pub const GREY: [f32; 3] = [0.299, 0.587, 0.114];

/// How `infer` and `eval` describe the stage.
pub const DESCRIPTION: &str = "sub-pixel refinement (9x9 ZNCC block matching, parabola, at most 1 px)";

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    size: [u32; 4],
    scale: [f32; 4],
    gate: [f32; 4],
}

/// Records `out = refine(disp)` over the top-left `h x w` of the padded maps: `disp` one
/// channel, `left`/`right` the normalised 3-channel images (`(rgb - mean) / std`; the kernel
/// multiplies by `std`), `out` a 1-channel map of the padded size (only its top-left
/// `h x w` is written).
#[allow(clippy::too_many_arguments)]
pub fn refine(gpu: &Gpu, disp: Chans<'_>, left: View<'_>, right: View<'_>, std: [f32; 3], out: &Tensor, h: u32, w: u32) -> Result<Op> {
    let (sd, sl, sr, so) = (disp.shape(), left.shape(), right.shape(), out.shape);
    let same = |a: crate::tensor::Shape, b: crate::tensor::Shape| a.d == 1 && b.d == 1 && a.h == b.h && a.w == b.w;
    if sd.c != 1 || sl.c != 3 || sr.c != 3 || so.c != 1 || left.group != 0 || right.group != 0
        || !same(sd, sl) || !same(sd, sr) || !same(sd, so) || h == 0 || w == 0 || h > sd.h || w > sd.w {
        return Err(Error::shape("subpixel", format!("disparity {sd}, left {sl}, right {sr}, output {so}, image {h}x{w}: need a 1-channel disparity, two 3-channel images and a 1-channel output, 2D maps of one size, at least the image's")));
    }
    check_not_in_place("subpixel", out, &[disp.tensor, left.tensor, right.tensor])?;
    let pipeline = gpu.pipelines.get(gpu, "subpixel", &[], "main", &[])?;
    let params = Params {
        size: [w, h, RADIUS, disp.begin],
        scale: [std[0], std[1], std[2], 0.0],
        gate: [MIN_CURVATURE, MIN_VARIANCE, 0.0, 0.0],
    };
    let ubuf = gpu.uniform(&params, "subpixel params");
    let bind_group = gpu.bind_group(&pipeline, &[
        (0, wgpu::BindingResource::TextureView(&disp.tensor.view)),
        (1, wgpu::BindingResource::TextureView(&left.tensor.view)),
        (2, wgpu::BindingResource::TextureView(&right.tensor.view)),
        (3, ubuf.as_entire_binding()),
        (4, wgpu::BindingResource::TextureView(&out.view)),
    ]);
    Ok(Op {
        name: format!("subpixel {h}x{w}"),
        kind: "subpixel",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(w, 8), groups(h, 8), 1] }],
        macs: 0,
        owned: Vec::new(),
    })
}
