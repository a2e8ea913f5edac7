//! Cost volume by subtraction for both views (table row 36).
//! Kernel: `shaders/cost_volume.wgsl`; CPU reference: `reference::cost_volume`.
//!
//! From left and right feature maps fL, fR (C channels, H x W, D = 1) it builds a tensor of
//! 2C channels x P planes x H x W: channels `0..C` of plane `d` are `fL(x) - fR(x - d)`
//! (0 where `x - d < 0`), channels `C..2C` are `fR(x) - fL(x + d)` (0 where `x + d >= W`),
//! for `d = 0..P` (P = maxdisp / 4 in the network: 32 + 32 channels, 48 planes).

use crate::gpu::shader::{Interface, Shader};
use crate::wgsl_struct;
use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::tensor::{check_not_in_place, check_output};
use crate::gpu::tensor::{Shape, View};

wgsl_struct! {
    struct Params {
        /// W, H, planes P, C
        size: [u32; 4],
        /// fL group offset, fR group offset, output group offset, output groups
        io: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>()
}

/// `shaders/cost_volume.wgsl`.
pub static SHADER: Shader = Shader { name: "cost_volume", source: include_str!("../../shaders/cost_volume.wgsl"), interface };

/// Shape of the cost volume of `C`-channel maps of `h x w` with `planes` planes.
pub fn out_shape(features: Shape, planes: u32) -> Shape {
    Shape::new(2 * features.c, planes, features.h, features.w)
}

/// Records the cost volume of `left` and `right` into `output` (shape [`out_shape`]).
pub fn cost_volume(gpu: &Gpu, left: View<'_>, right: View<'_>, output: View<'_>) -> Result<Op> {
    let (sl, sr, so) = (left.shape(), right.shape(), output.shape());
    if sl != sr || sl.d != 1 {
        return Err(Error::shape("cost_volume", format!("features are {sl} and {sr}; need two equal 2D maps")));
    }
    let want = out_shape(sl, so.d);
    if so != want || so.d == 0 {
        return Err(Error::shape("cost_volume", format!("output is {so}, features {sl} give {want}")));
    }
    check_output("cost_volume", output)?;
    check_not_in_place("cost_volume", output.tensor, &[left.tensor, right.tensor])?;
    let pipeline = gpu.pipeline(&SHADER, &[], "main", &[])?;
    let params = Params { size: [so.w, so.h, so.d, sl.c], io: [left.group, right.group, output.group, so.c4()] };
    let ubuf = gpu.uniform(&params, "cost_volume params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("fl", wgpu::BindingResource::TextureView(&left.tensor.view)),
        ("fr", wgpu::BindingResource::TextureView(&right.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
    ])?;
    Ok(Op {
        name: format!("cost_volume {sl} x {} planes", so.d),
        kind: "cost_volume",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c4()] }],
        macs: 0,
        owned: Vec::new(),
    })
}
