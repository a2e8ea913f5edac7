//! Fused disparity regression (Eq. 1, table rows 63-64): trilinear upsampling of a
//! P x h x w cost to N x H x W (align_corners=False), softmax over the N disparities of
//! `-cost`, and the expectation `sum_d d * p(d)`, in one pass per output pixel with an online
//! softmax; the N x H x W volume is never stored.
//! Kernel: `shaders/regression.wgsl`; CPU reference: `reference::regression`.
//!
//! Every channel of the input is regressed independently (the network's `Pred_k` has two:
//! left and right view), into the same channels of the output.
//!
//! [`Regression::ModeWindow`] (not in the paper) restricts the expectation to the
//! disparities near the most likely one, so a two-peaked distribution (a pixel at a depth
//! edge, or a repeated texture) gives one of its peaks instead of a disparity between them.

use crate::device::Gpu;
use crate::error::{Error, Result};
use crate::kernel::{groups, Dispatch, Op};
use crate::ops::elementwise::{check_not_in_place, check_output};
use crate::tensor::View;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    src: [u32; 4],
    dst: [u32; 4],
    scale: [f32; 4],
    c: [u32; 4],
}

/// Which disparities the expectation of the regression runs over.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Regression {
    /// All of `0..maxdisp` (Eq. 1 of the paper).
    #[default]
    SoftArgmax,
    /// Only `d` with `|d - d*| <= radius`, `d*` the most likely disparity (the first largest
    /// `-up(cost)`), the softmax renormalised over them: "sub-pixel MAP" (Tulyakov et al.,
    /// Practical Deep Stereo, NeurIPS 2018). `radius` 4 spans one cost-volume plane either
    /// side at the network's x4 upsampling.
    ModeWindow { radius: u32 },
}

impl std::fmt::Display for Regression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Regression::SoftArgmax => write!(f, "soft-argmax"),
            Regression::ModeWindow { radius } => write!(f, "mode window +-{radius}"),
        }
    }
}

/// Records `output(c, 0, y, x) = sum_d d * softmax_d(-up(cost)(c, d, y, x))` for `d` in
/// `0..maxdisp` (or the mode window of `how`), `up` = trilinear upsampling of `cost`
/// (C x P x h x w) to `maxdisp x H x W`, H and W being `output`'s size (C x 1 x H x W).
pub fn regression(gpu: &Gpu, cost: View<'_>, output: View<'_>, maxdisp: u32, how: Regression) -> Result<Op> {
    let (si, so) = (cost.shape(), output.shape());
    if si.c != so.c || so.d != 1 || maxdisp == 0 {
        return Err(Error::shape(
            "regression",
            format!("cost {si}, output {so}, maxdisp {maxdisp}: need C x P x h x w -> C x 1 x H x W, maxdisp > 0"),
        ));
    }
    check_output("regression", output)?;
    check_not_in_place("regression", output.tensor, &[cost.tensor])?;
    let pipeline = gpu.pipelines.get(gpu, "regression", &[], "main", &[])?;
    let scale = |i: u32, o: u32| i as f32 / o as f32;
    let params = Params {
        src: [si.w, si.h, si.d, cost.group],
        dst: [so.w, so.h, maxdisp, output.group],
        scale: [scale(si.d, maxdisp), scale(si.h, so.h), scale(si.w, so.w), 0.0],
        c: match how {
            Regression::SoftArgmax => [so.c, 0, 0, 0],
            Regression::ModeWindow { radius } => [so.c, 1, radius, 0],
        },
    };
    let ubuf = gpu.uniform(&params, "regression params");
    let bind_group = gpu.bind_group(&pipeline, &[
        (0, wgpu::BindingResource::TextureView(&cost.tensor.view)),
        (1, ubuf.as_entire_binding()),
        (2, wgpu::BindingResource::TextureView(&output.tensor.view)),
    ]);
    Ok(Op {
        name: match how {
            Regression::SoftArgmax => format!("regression {si} -> {maxdisp}x{}x{}", so.h, so.w),
            _ => format!("regression ({how}) {si} -> {maxdisp}x{}x{}", so.h, so.w),
        },
        kind: "regression",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c4()] }],
        macs: 0,
        owned: Vec::new(),
    })
}
