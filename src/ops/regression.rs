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
pub use crate::spec::{Regression, CONFIDENCE_RADIUS};

wgsl_struct! {
    struct Params {
        /// w, h, P, input group offset
        src: [u32; 4],
        /// W, H, N, output group offset
        dst: [u32; 4],
        /// scale P / N, h / H, w / W, confidence radius (px)
        scale: [f32; 4],
        /// output channels, mode window on (1) / off (0), window radius, confidence group offset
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
    record(gpu, cost, output, None, maxdisp, how)
}

/// [`regression`], and into `confidence` (the output's shape) each answer's confidence: the
/// mass of the full softmax within about `radius` px of it ([`CONFIDENCE_RADIUS`]).
pub fn regression_with_confidence(gpu: &Gpu, cost: View<'_>, output: View<'_>, confidence: View<'_>, maxdisp: u32, how: Regression, radius: f32) -> Result<Op> {
    if confidence.shape() != output.shape() {
        return Err(Error::shape("regression", format!("confidence is {}, output is {}", confidence.shape(), output.shape())));
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(Error::InvalidArgument(format!("regression: confidence radius {radius} must be positive")));
    }
    check_output("regression", confidence)?;
    check_not_in_place("regression", confidence.tensor, &[cost.tensor, output.tensor])?;
    record(gpu, cost, output, Some((confidence, radius)), maxdisp, how)
}

fn record(gpu: &Gpu, cost: View<'_>, output: View<'_>, confidence: Option<(View<'_>, f32)>, maxdisp: u32, how: Regression) -> Result<Op> {
    let (si, so) = (cost.shape(), output.shape());
    if si.c != so.c || so.d != 1 || maxdisp == 0 {
        return Err(Error::shape(
            "regression",
            format!("cost {si}, output {so}, maxdisp {maxdisp}: need C x P x h x w -> C x 1 x H x W, maxdisp > 0"),
        ));
    }
    check_output("regression", output)?;
    check_not_in_place("regression", output.tensor, &[cost.tensor])?;
    let entry = if confidence.is_some() { "with_confidence" } else { "main" };
    let pipeline = gpu.pipeline(&SHADER, &[], entry, &[])?;
    let scale = |i: u32, o: u32| i as f32 / o as f32;
    let (conf_group, radius) = confidence.map_or((0, 0.0), |(v, r)| (v.group, r));
    let params = Params {
        src: [si.w, si.h, si.d, cost.group],
        dst: [so.w, so.h, maxdisp, output.group],
        scale: [scale(si.d, maxdisp), scale(si.h, so.h), scale(si.w, so.w), radius],
        c: match how {
            Regression::SoftArgmax => [so.c, 0, 0, conf_group],
            Regression::ModeWindow { radius } => [so.c, 1, radius, conf_group],
        },
    };
    let ubuf = gpu.uniform(&params, "regression params");
    let mut entries = vec![
        ("cost", wgpu::BindingResource::TextureView(&cost.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
    ];
    if let Some((c, _)) = &confidence {
        entries.push(("conf_dst", wgpu::BindingResource::TextureView(&c.tensor.view)));
    }
    let bind_group = gpu.bind_group(&pipeline, &entries)?;
    let what = if confidence.is_some() { " with confidence" } else { "" };
    Ok(Op {
        name: match how {
            Regression::SoftArgmax => format!("regression{what} {si} -> {maxdisp}x{}x{}", so.h, so.w),
            _ => format!("regression ({how}){what} {si} -> {maxdisp}x{}x{}", so.h, so.w),
        },
        kind: "regression",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c4()] }],
        macs: 0,
        owned: Vec::new(),
    })
}

/// Rows 63-64, the disparity regression of a head's cost over `maxdisp` disparities: input
/// `[cost]` (2 channels: left, right view, at D/4 x H/4 x W/4), output `[disparity]` (2
/// channels at H x W), or with `confidence` `[disparity, confidence]` (each answer's
/// confidence, [`CONFIDENCE_RADIUS`]; not in the paper).
#[derive(Clone, Debug)]
pub struct Regress {
    pub maxdisp: u32,
    pub how: Regression,
    pub confidence: bool,
}

impl GraphOp for Regress {
    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        if self.confidence {
            regression_with_confidence(at.gpu, at.input(0)?, at.output(0)?, at.output(1)?, self.maxdisp, self.how, CONFIDENCE_RADIUS)
        } else {
            regression(at.gpu, at.input(0)?, at.output(0)?, self.maxdisp, self.how)
        }
    }

    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        let out = *at.outputs.first().ok_or_else(|| Error::Gpu("regression node without an output (graph bug)".into()))?;
        let radius = if self.confidence { CONFIDENCE_RADIUS } else { 0.0 };
        let (d, c) = reference::regression::regression_with_confidence(at.values(0)?, at.shape(0)?, self.maxdisp, out.h, out.w, self.how, radius);
        Ok(if self.confidence { vec![d, c] } else { vec![d] })
    }
}

/// The soft-argmax, and the mode window with the confidence: 2 channels, 6 planes of 5 x 7
/// upsampled x4 to 24 x 20 x 28.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let s = Shape::new(2, 6, 5, 7);
    let cost: Vec<f32> = seeded(11, s.numel()).into_iter().map(|v| 4.0 * v).collect();
    let want = reference::regression::regression(&cost, s, 24, 20, 28, Regression::SoftArgmax);
    let tc = upload(gpu, s, &cost, "cost")?;
    let out = poisoned(gpu, Shape::map(2, 20, 28), "disp")?;
    let op = regression(gpu, (&tc).into(), (&out).into(), 24, Regression::SoftArgmax)?;
    let soft = Check::new("regression soft-argmax x4", op, out, want, vec![tc]);
    let how = Regression::ModeWindow { radius: 4 };
    let (_, want) = reference::regression::regression_with_confidence(&cost, s, 24, 20, 28, how, CONFIDENCE_RADIUS);
    let tc = upload(gpu, s, &cost, "cost")?;
    let (disp, conf) = (poisoned(gpu, Shape::map(2, 20, 28), "disp")?, poisoned(gpu, Shape::map(2, 20, 28), "confidence")?);
    let op = regression_with_confidence(gpu, (&tc).into(), (&disp).into(), (&conf).into(), 24, how, CONFIDENCE_RADIUS)?;
    let confident = Check::new("regression mode window, confidence", op, conf, want, vec![tc, disp]);
    Ok(vec![soft, confident])
}

pub static DECL: OpDecl = OpDecl { name: "regression", shaders: &[&SHADER], checks };
