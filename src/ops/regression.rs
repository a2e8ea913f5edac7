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

use crate::gpu::shader::{Interface, Shader};
use crate::wgsl_struct;
use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::tensor::{check_not_in_place, check_output};
use crate::gpu::tensor::View;
pub use crate::spec::Regression;

wgsl_struct! {
    struct Params {
        /// w, h, P, input group offset
        src: [u32; 4],
        /// W, H, N, output group offset
        dst: [u32; 4],
        /// scale P / N, h / H, w / W, 0
        scale: [f32; 4],
        /// output channels, mode window on (1) / off (0), window radius, 0
        c: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>()
}

/// `shaders/regression.wgsl`.
pub static SHADER: Shader = Shader { name: "regression", source: include_str!("../../shaders/regression.wgsl"), interface };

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
    let pipeline = gpu.pipeline(&SHADER, &[], "main", &[])?;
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
        ("cost", wgpu::BindingResource::TextureView(&cost.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
    ])?;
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
