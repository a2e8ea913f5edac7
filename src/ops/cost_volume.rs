//! Cost volume by subtraction for both views (table row 36).
//! Kernel: `shaders/cost_volume.wgsl`; CPU reference: `reference::cost_volume`.
//!
//! From left and right feature maps fL, fR (C channels, H x W, D = 1) it builds a tensor of
//! 2C channels x P planes x H x W: channels `0..C` of plane `d` are `fL(x) - fR(x - d)`
//! (0 where `x - d < 0`), channels `C..2C` are `fR(x) - fL(x + d)` (0 where `x + d >= W`),
//! for `d = 0..P` (P = maxdisp / 4 in the network: 32 + 32 channels, 48 planes).

use crate::gpu::shader::{Interface, Shader};
use crate::gpu::shader::wgsl_struct;
use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::tensor::{check_not_in_place, check_output};
use crate::gpu::tensor::{Shape, View};
use crate::ops::check::{poisoned, seeded, upload, Check};
use crate::ops::node::{CpuArgs, GpuArgs, GraphOp};
use crate::ops::node::OpDecl;
use crate::reference;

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

/// Row 36, the cost volume by subtraction of both views with `planes` planes: inputs `[fL,
/// fR]`, output `[volume]` (built only when a graph keeps its intermediates: row 37 is
/// computed without it, [`crate::ops::cost_conv`]).
#[derive(Clone, Debug)]
pub struct CostVolume {
    pub planes: u32,
}

impl GraphOp for CostVolume {
    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        cost_volume(at.gpu, at.input(0)?, at.input(1)?, at.output(0)?)
    }

    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        Ok(vec![reference::cost_volume::cost_volume(at.values(0)?, at.values(1)?, at.shape(0)?, self.planes).0])
    }
}

/// 5 channels (the concatenation's groups straddle left and right), 6 planes.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let s = Shape::map(5, 9, 11);
    let (fl, fr) = (seeded(9, s.numel()), seeded(10, s.numel()));
    let (want, so) = reference::cost_volume::cost_volume(&fl, &fr, s, 6);
    let (tl, tr) = (upload(gpu, s, &fl, "left")?, upload(gpu, s, &fr, "right")?);
    let out = poisoned(gpu, so, "cost")?;
    let op = cost_volume(gpu, (&tl).into(), (&tr).into(), (&out).into())?;
    Ok(vec![Check::new("cost_volume 5 ch x 6 planes", op, out, want, vec![tl, tr])])
}

pub static DECL: OpDecl = OpDecl { name: "cost_volume", shaders: &[&SHADER], checks };
