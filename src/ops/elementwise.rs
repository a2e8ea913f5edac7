//! Element-wise ops (abs-difference, add, sigmoid, ReLU, the refinement's output) and a
//! channel concat/copy at any channel alignment. Kernel: `shaders/elementwise.wgsl`; CPU
//! reference: `reference::elementwise`.
//!
//! Inputs are [`Chans`]: any channel range of a tensor, starting at any channel (channel 1
//! of a 2-channel disparity tensor, say). Outputs are [`View`]s (they start at a multiple of
//! four): texels are written whole, since storage textures are write-only, with lanes past
//! the view's channel count written as 0. Because of that, a view whose channel count is
//! not a multiple of four must end at its tensor's last channel (checked), and a copy into
//! channels that do not start at a multiple of four is a [`concat`] of every part that
//! shares those texels (e.g. `[Ep (3 ch), IL (3 ch)] -> 6 ch`). No op runs in place: an
//! output tensor may not also be an input (wgpu forbids the texture being both).

use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::tensor::{check_not_in_place, check_output, Chans, Shape, Tensor, View};
use crate::ops::check::{poisoned, seeded, upload, Check};
use crate::ops::node::{CpuArgs, GpuArgs, GraphOp};
use crate::ops::node::OpDecl;
use crate::reference;
use crate::gpu::shader::{wgsl_consts, wgsl_struct};

/// Element-wise op of one input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unary {
    Copy,
    Relu,
    Sigmoid,
}

/// Element-wise op of two inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    Add,
    /// |a - b|
    AbsDiff,
    /// max(0, a + b)
    AddRelu,
}

wgsl_struct! {
    struct Params {
        /// W, H, D, output channels
        size: [u32; 4],
        /// output group offset, mode, 0, 0
        io: [u32; 4],
        /// operand a: first channel, texture layers, 0, 0
        a: [u32; 4],
        /// operand b: first channel, texture layers, 0, 0
        b: [u32; 4],
    }
}

wgsl_consts! { MODES:
    M_COPY: u32 = 0,
    M_RELU: u32 = 1,
    M_SIGMOID: u32 = 2,
    M_ADD: u32 = 3,
    M_ABSDIFF: u32 = 4,
    M_ADD_RELU: u32 = 5,
}

wgsl_struct! {
    /// Output channel o (relative to the output view) comes from the part k with
    /// `dst0_k <= o < dst0_k + n_k`: channel `src0_k + o - dst0_k` of source texture k.
    struct ConcatParams {
        /// W, H, D, output channels
        size: [u32; 4],
        /// output group offset, number of parts, 0, 0
        io: [u32; 4],
        /// parts: source texture index (0..3), first source channel, first output channel, count
        part: [[u32; 4]; 8],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>().and::<ConcatParams>().constants(MODES)
}

/// `shaders/elementwise.wgsl`.
pub static SHADER: Shader = Shader { name: "elementwise", source: include_str!("../../shaders/elementwise.wgsl"), interface };

fn dispatch_of(gpu: &Gpu, mode: u32, a: Chans<'_>, b: Chans<'_>, out: View<'_>) -> Result<Dispatch> {
    let so = out.shape();
    for (what, s) in [("a", a.shape()), ("b", b.shape())] {
        if s != so {
            return Err(Error::shape("elementwise", format!("input {what} is {s}, output is {so}")));
        }
    }
    check_output("elementwise", out)?;
    check_not_in_place("elementwise", out.tensor, &[a.tensor, b.tensor])?;
    let pipeline = gpu.pipeline(&SHADER, &[], "main", &[])?;
    let params = Params { size: [so.w, so.h, so.d, so.c], io: [out.group, mode, 0, 0], a: a.uniform(), b: b.uniform() };
    let ubuf = gpu.uniform(&params, "elementwise params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("ta", wgpu::BindingResource::TextureView(&a.tensor.view)),
        ("tb", wgpu::BindingResource::TextureView(&b.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&out.tensor.view)),
    ])?;
    Ok(Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c4() * so.d] })
}

/// `out = f(a)`.
pub fn unary(gpu: &Gpu, f: Unary, a: Chans<'_>, out: View<'_>) -> Result<Op> {
    let mode = match f {
        Unary::Copy => M_COPY,
        Unary::Relu => M_RELU,
        Unary::Sigmoid => M_SIGMOID,
    };
    let d = dispatch_of(gpu, mode, a, a, out)?;
    Ok(Op::single(format!("{f:?} {}", out.shape()), "elementwise", d))
}

/// `out = f(a, b)`.
pub fn binary(gpu: &Gpu, f: Binary, a: Chans<'_>, b: Chans<'_>, out: View<'_>) -> Result<Op> {
    let mode = match f {
        Binary::Add => M_ADD,
        Binary::AbsDiff => M_ABSDIFF,
        Binary::AddRelu => M_ADD_RELU,
    };
    let d = dispatch_of(gpu, mode, a, b, out)?;
    Ok(Op::single(format!("{f:?} {}", out.shape()), "elementwise", d))
}

pub fn relu(gpu: &Gpu, a: Chans<'_>, out: View<'_>) -> Result<Op> {
    unary(gpu, Unary::Relu, a, out)
}
pub fn sigmoid(gpu: &Gpu, a: Chans<'_>, out: View<'_>) -> Result<Op> {
    unary(gpu, Unary::Sigmoid, a, out)
}
pub fn add(gpu: &Gpu, a: Chans<'_>, b: Chans<'_>, out: View<'_>) -> Result<Op> {
    binary(gpu, Binary::Add, a, b, out)
}
pub fn abs_diff(gpu: &Gpu, a: Chans<'_>, b: Chans<'_>, out: View<'_>) -> Result<Op> {
    binary(gpu, Binary::AbsDiff, a, b, out)
}

/// The refinement's last step: `dref = max(0, dl + residual)`, `occlusion = sigmoid(logit)`
/// (residual and logit are channels 0 and 1 of the final conv's output).
pub fn refine_output(
    gpu: &Gpu,
    dl: Chans<'_>,
    residual: Chans<'_>,
    logit: Chans<'_>,
    dref: View<'_>,
    occlusion: View<'_>,
) -> Result<Op> {
    let a = dispatch_of(gpu, M_ADD_RELU, dl, residual, dref)?;
    let b = dispatch_of(gpu, M_SIGMOID, logit, logit, occlusion)?;
    Ok(Op { name: format!("refine output {}", dref.shape()), kind: "elementwise", dispatches: vec![a, b], macs: 0, owned: Vec::new() })
}

/// Most parts one [`concat`] takes, and most distinct source tensors.
pub const CONCAT_MAX_PARTS: usize = 8;
pub const CONCAT_MAX_SOURCES: usize = 4;

/// Writes `parts` one after the other on channels into `out` (their channel counts must add
/// up to `out.c`), at any alignment of the parts' channels. A single part is a copy.
pub fn concat(gpu: &Gpu, parts: &[Chans<'_>], out: View<'_>) -> Result<Op> {
    let so = out.shape();
    if parts.is_empty() || parts.len() > CONCAT_MAX_PARTS {
        return Err(Error::InvalidArgument(format!("concat takes 1 to {CONCAT_MAX_PARTS} parts, got {}", parts.len())));
    }
    let total: u32 = parts.iter().map(|p| p.c).sum();
    if total != so.c {
        return Err(Error::shape("concat", format!("parts have {total} channels, output has {}", so.c)));
    }
    check_output("concat", out)?;
    let mut sources: Vec<&Tensor> = Vec::new();
    let mut table = [[0u32; 4]; 8];
    let mut o = 0;
    for (i, p) in parts.iter().enumerate() {
        if p.shape().with_c(so.c) != so {
            return Err(Error::shape("concat", format!("part {i} is {}, output is {so}", p.shape())));
        }
        let k = match sources.iter().position(|t| t.texture == p.tensor.texture) {
            Some(k) => k,
            None => {
                sources.push(p.tensor);
                sources.len() - 1
            }
        };
        if k >= CONCAT_MAX_SOURCES {
            return Err(Error::InvalidArgument(format!("concat reads at most {CONCAT_MAX_SOURCES} distinct tensors")));
        }
        table[i] = [k as u32, p.begin, o, p.c];
        o += p.c;
    }
    check_not_in_place("concat", out.tensor, &sources)?;
    let src = |k: usize| sources.get(k).map_or(gpu.placeholder(), |t| &t.view);
    let pipeline = gpu.pipeline(&SHADER, &[], "concat", &[])?;
    let params = ConcatParams { size: [so.w, so.h, so.d, so.c], io: [out.group, parts.len() as u32, 0, 0], part: table };
    let ubuf = gpu.uniform(&params, "concat params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("ta", wgpu::BindingResource::TextureView(src(0))),
        ("tb", wgpu::BindingResource::TextureView(src(1))),
        ("dst", wgpu::BindingResource::TextureView(&out.tensor.view)),
        ("s2", wgpu::BindingResource::TextureView(src(2))),
        ("s3", wgpu::BindingResource::TextureView(src(3))),
        ("q", ubuf.as_entire_binding()),
    ])?;
    let d = Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c4() * so.d] };
    Ok(Op::single(format!("concat {} parts -> {so}", parts.len()), "concat", d))
}

/// Copies `src` into `out` (same channel count); any alignment of `src`.
pub fn copy(gpu: &Gpu, src: Chans<'_>, out: View<'_>) -> Result<Op> {
    concat(gpu, &[src], out)
}

/// The graph's element-wise nodes.
#[derive(Clone, Debug)]
pub enum Elementwise {
    /// inputs `[a, b]`, output `[a + b]`.
    Add,
    /// inputs `[a, b]`, output `[|a - b|]`.
    AbsDiff,
    /// inputs concatenated on channels into the output (any alignment).
    Concat,
    /// The refinement's rows 15-16: inputs `[dl, residual, logit]`, outputs
    /// `[dref = max(0, dl + residual), sigmoid(logit)]`.
    RefineOutput,
}

impl GraphOp for Elementwise {
    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        let gpu = at.gpu;
        match self {
            Elementwise::Add => add(gpu, at.chans(0)?, at.chans(1)?, at.output(0)?),
            Elementwise::AbsDiff => abs_diff(gpu, at.chans(0)?, at.chans(1)?, at.output(0)?),
            Elementwise::Concat => concat(gpu, &at.all_chans()?, at.output(0)?),
            Elementwise::RefineOutput => refine_output(gpu, at.chans(0)?, at.chans(1)?, at.chans(2)?, at.output(0)?, at.output(1)?),
        }
    }

    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        use reference::elementwise as r;
        Ok(match self {
            Elementwise::Add => vec![r::add(at.values(0)?, at.values(1)?)],
            Elementwise::AbsDiff => vec![r::abs_diff(at.values(0)?, at.values(1)?)],
            Elementwise::Concat => {
                let parts: Vec<&[f32]> = (0..at.inputs.len()).map(|i| at.values(i)).collect::<Result<_>>()?;
                vec![r::concat(&parts)]
            }
            Elementwise::RefineOutput => vec![r::add_relu(at.values(0)?, at.values(1)?), r::sigmoid(at.values(2)?)],
        })
    }
}

/// Add then ReLU, and a concat of unaligned channel ranges.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let s = Shape::map(5, 9, 11);
    let (a, b) = (seeded(15, s.numel()), seeded(16, s.numel()));
    let (ta, tb) = (upload(gpu, s, &a, "a")?, upload(gpu, s, &b, "b")?);
    let out = poisoned(gpu, s, "sum")?;
    let op = binary(gpu, Binary::AddRelu, (&ta).into(), (&tb).into(), (&out).into())?;
    let sum = Check::new("add_relu", op, out, reference::elementwise::add_relu(&a, &b), vec![ta, tb]);
    let (ta, tb) = (upload(gpu, s, &a, "a")?, upload(gpu, s, &b, "b")?);
    let out = poisoned(gpu, Shape::map(6, 9, 11), "cat")?;
    let op = concat(gpu, &[Chans::new(&ta, 1, 3)?, Chans::new(&tb, 2, 3)?], (&out).into())?;
    let want = reference::elementwise::concat(&[
        &reference::elementwise::channels(&a, s, 1, 3),
        &reference::elementwise::channels(&b, s, 2, 3),
    ]);
    Ok(vec![sum, Check::new("concat", op, out, want, vec![ta, tb])])
}

pub static DECL: OpDecl = OpDecl { name: "elementwise", shaders: &[&SHADER], checks };
