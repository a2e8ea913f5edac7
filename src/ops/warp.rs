//! Horizontal warp of a map by a disparity map: `W(X, D)(y, x) = X(y, x - D(y, x))`,
//! bilinear in x, with the sample position clamped to `[0, W - 1]` (as the reference
//! model's `warp`: `xs = clamp(x - D, 0, W - 1)`, `x0 = floor(xs)`, `x1 = min(x0 + 1, W - 1)`,
//! `f = xs - x0`, `(1 - f) X(x0) + f X(x1)`).
//! Kernel: `shaders/warp.wgsl`; CPU reference: `reference::warp`.
//!
//! The refinement warps the 3-channel right image and the 1-channel right disparity (channel
//! 1 of d3) by the left disparity (channel 0 of d3): `x` and `disp` are [`Chans`], so they
//! may start at any channel.

use crate::gpu::shader::{Interface, Shader};
use crate::gpu::shader::wgsl_struct;
use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::tensor::{check_not_in_place, check_output, Chans};
use crate::gpu::tensor::{Shape, View};
use crate::ops::check::{poisoned, seeded, upload, Check};
use crate::ops::node::{CpuArgs, GpuArgs, GraphOp};
use crate::ops::node::OpDecl;
use crate::reference;

wgsl_struct! {
    struct Params {
        /// W, H, output channels, output group offset
        size: [u32; 4],
        /// X: first channel, texture layers; D: channel, 0
        src: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>()
}

/// `shaders/warp.wgsl`.
pub static SHADER: Shader = Shader { name: "warp", source: include_str!("../../shaders/warp.wgsl"), interface };

/// Records `output = W(x, disp)`; `disp` is one channel, all three are 2D maps of one size.
pub fn warp(gpu: &Gpu, x: Chans<'_>, disp: Chans<'_>, output: View<'_>) -> Result<Op> {
    let (sx, sd, so) = (x.shape(), disp.shape(), output.shape());
    if sx != so || sd.c != 1 || sd.with_c(so.c) != so || so.d != 1 {
        return Err(Error::shape("warp", format!("input {sx}, disparity {sd}, output {so}: need equal 2D maps, 1-channel disparity")));
    }
    check_output("warp", output)?;
    check_not_in_place("warp", output.tensor, &[x.tensor, disp.tensor])?;
    let pipeline = gpu.pipeline(&SHADER, &[], "main", &[])?;
    let params = Params { size: [so.w, so.h, so.c, output.group], src: [x.begin, x.tensor.shape.layers(), disp.begin, 0] };
    let ubuf = gpu.uniform(&params, "warp params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("xt", wgpu::BindingResource::TextureView(&x.tensor.view)),
        ("dt", wgpu::BindingResource::TextureView(&disp.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
    ])?;
    Ok(Op {
        name: format!("warp {sx}"),
        kind: "warp",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c4()] }],
        macs: 0,
        owned: Vec::new(),
    })
}

/// The refinement's warp of a map by the left disparity: inputs `[x, disparity (1 channel)]`,
/// output `[x sampled at (y, x - d)]`.
#[derive(Clone, Debug)]
pub struct Warp;

impl GraphOp for Warp {
    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        warp(at.gpu, at.chans(0)?, at.chans(1)?, at.output(0)?)
    }

    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        Ok(vec![reference::warp::warp(at.values(0)?, at.shape(0)?, at.values(1)?)])
    }
}

/// A 3-channel image by channel 1 of a 2-channel disparity, past both borders.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let s3 = Shape::map(3, 9, 11);
    let img = seeded(12, s3.numel());
    let d: Vec<f32> = seeded(13, 2 * 9 * 11).into_iter().map(|v| (v + 1.0) * 0.5 * 19.0 - 4.0).collect();
    let want = reference::warp::warp(&img, s3, &d[9 * 11..]);
    let (ti, td) = (upload(gpu, s3, &img, "image")?, upload(gpu, Shape::map(2, 9, 11), &d, "disp")?);
    let out = poisoned(gpu, s3, "warped")?;
    let op = warp(gpu, (&ti).into(), Chans::channel(&td, 1)?, (&out).into())?;
    Ok(vec![Check::new("warp", op, out, want, vec![ti, td])])
}

pub static DECL: OpDecl = OpDecl { name: "warp", shaders: &[&SHADER], checks };
