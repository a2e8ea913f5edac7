//! Average pooling for the vortex pooling rows 29-32: a k x k box average (stride 1,
//! same-size output) and the global average of a map broadcast back to every pixel.
//! Kernel: `shaders/pool.wgsl`; CPU reference: `reference::pool`.
//!
//! Edge rule: PyTorch's `AvgPool2d(k, stride=1, padding=k // 2, count_include_pad=False)`.
//! The window is clipped to the image and the average is over the pixels inside it only
//! (a corner pixel of a 3x3 pool averages 4 pixels, not 9 with zeros). `k` must be odd.
//! Both ops write into a [`View`], e.g. their slice of the 704-channel concatenation.

use crate::gpu::shader::{Interface, Shader};
use crate::gpu::shader::wgsl_struct;
use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::tensor::{check_not_in_place, check_output};
use crate::gpu::tensor::{Shape, Tensor, View};
use crate::ops::check::{poisoned, seeded, upload, Check};
use crate::ops::node::{CpuArgs, GpuArgs, GraphOp, ScratchArgs};
use crate::ops::node::OpDecl;
use crate::reference;

wgsl_struct! {
    struct Params {
        /// W, H, D, channels of the output view
        size: [u32; 4],
        /// input group offset, output group offset, radius (k / 2), 0
        io: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>()
}

/// `shaders/pool.wgsl`.
pub static SHADER: Shader = Shader { name: "pool", source: include_str!("../../shaders/pool.wgsl"), interface };

fn check_same(op: &str, si: Shape, so: Shape) -> Result<()> {
    if si != so {
        return Err(Error::shape(op, format!("input is {si}, output is {so}")));
    }
    Ok(())
}

/// Scratch tensor [`avg_pool`] needs for its horizontal pass on an input of shape `s`.
pub fn avg_pool_scratch_shape(s: Shape) -> Shape {
    s
}

/// Records `output = AvgPool2d(k, 1, k / 2, count_include_pad=False)(input)`, per depth
/// plane when D > 1. Two passes (horizontal sums into a scratch tensor, then vertical sums
/// and the division); pass a scratch tensor of at least [`avg_pool_scratch_shape`]'s
/// channels and size to share memory, or `None` to let the op own one.
pub fn avg_pool(gpu: &Gpu, input: View<'_>, output: View<'_>, k: u32, scratch: Option<&Tensor>) -> Result<Op> {
    let (si, so) = (input.shape(), output.shape());
    check_same("avg_pool", si, so)?;
    if k == 0 || k.is_multiple_of(2) {
        return Err(Error::InvalidArgument(format!("avg_pool: kernel size {k} must be odd")));
    }
    check_output("avg_pool", output)?;
    check_not_in_place("avg_pool", output.tensor, &[input.tensor])?;
    let need = avg_pool_scratch_shape(si);
    let mut owned = Vec::new();
    let scratch = match scratch {
        Some(t) => {
            if t.shape.c < need.c || t.shape.with_c(need.c) != need {
                return Err(Error::shape("avg_pool", format!("scratch is {}, needs {need}", t.shape)));
            }
            check_not_in_place("avg_pool", t, &[input.tensor, output.tensor])?;
            t
        }
        None => {
            owned.push(Tensor::new(gpu, need, "avg_pool scratch")?);
            &owned[0]
        }
    };
    let r = k / 2;
    let wg = [groups(so.w, 8), groups(so.h, 8), so.c4() * so.d];
    let mut dispatches = Vec::new();
    for (entry, src, src_group, dst, dst_group) in [
        ("box_h", input.tensor, input.group, scratch, 0),
        ("box_v", scratch, 0, output.tensor, output.group),
    ] {
        let pipeline = gpu.pipeline(&SHADER, &[], entry, &[])?;
        let params = Params { size: [so.w, so.h, so.d, so.c], io: [src_group, dst_group, r, 0] };
        let ubuf = gpu.uniform(&params, "pool params");
        let bind_group = gpu.bind_group(&pipeline, &[
            ("src", wgpu::BindingResource::TextureView(&src.view)),
            ("p", ubuf.as_entire_binding()),
            ("dst", wgpu::BindingResource::TextureView(&dst.view)),
        ])?;
        dispatches.push(Dispatch { pipeline, bind_group, workgroups: wg });
    }
    let name = format!("avg_pool {k}x{k} {si}");
    Ok(Op { name, kind: "pool", dispatches, macs: 0, owned })
}

/// Records `output(c, y, x) = mean over (y', x') of input(c, y', x')` for a 2D map (D = 1):
/// a reduction pass (one workgroup per channel group, into a small buffer the op owns),
/// then a broadcast pass.
pub fn global_avg_pool(gpu: &Gpu, input: View<'_>, output: View<'_>) -> Result<Op> {
    let (si, so) = (input.shape(), output.shape());
    check_same("global_avg_pool", si, so)?;
    if si.d != 1 {
        return Err(Error::shape("global_avg_pool", format!("input {si} is not a 2D map")));
    }
    check_output("global_avg_pool", output)?;
    // the reduction and the broadcast are separate dispatches, so the output may be another
    // slice of the input's tensor (row 29 reads row 28 and writes beside it in row 33's concat)
    let same = std::ptr::eq(output.tensor, input.tensor);
    if same && output.group < input.group + si.c4() && input.group < output.group + so.c4() {
        return Err(Error::InvalidArgument("global_avg_pool: output overlaps its input".into()));
    }
    let means = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("global_avg_pool means"),
        size: si.c4() as u64 * 16,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let params = Params { size: [so.w, so.h, 1, so.c], io: [input.group, output.group, 0, 0] };
    let ubuf = gpu.uniform(&params, "global_avg_pool params");
    let reduce = gpu.pipeline(&SHADER, &[], "gap_reduce", &[])?;
    let bg_reduce = gpu.bind_group(&reduce, &[
        ("src", wgpu::BindingResource::TextureView(&input.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("means", means.as_entire_binding()),
    ])?;
    let bcast = gpu.pipeline(&SHADER, &[], "gap_broadcast", &[])?;
    let bg_bcast = gpu.bind_group(&bcast, &[
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
        ("means", means.as_entire_binding()),
    ])?;
    let dispatches = vec![
        Dispatch { pipeline: reduce, bind_group: bg_reduce, workgroups: [si.c4(), 1, 1] },
        Dispatch { pipeline: bcast, bind_group: bg_bcast, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c4()] },
    ];
    Ok(Op { name: format!("global_avg_pool {si}"), kind: "pool", dispatches, macs: 0, owned: Vec::new() })
}

/// The vortex pooling's averages (rows 29-32): input `[x]`, output `[pooled]` (same shape).
#[derive(Clone, Debug)]
pub enum Pool {
    /// k x k average, stride 1, same size, count_include_pad = false (rows 30-32).
    Avg { k: u32 },
    /// The mean over H x W broadcast back (row 29).
    Global,
}

impl GraphOp for Pool {
    fn scratch(&self, at: &ScratchArgs<'_>) -> Result<Vec<Shape>> {
        Ok(match self {
            Pool::Avg { .. } => vec![avg_pool_scratch_shape(at.output)],
            Pool::Global => Vec::new(),
        })
    }

    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        match self {
            Pool::Avg { k } => avg_pool(at.gpu, at.input(0)?, at.output(0)?, *k, at.scratch.first().copied()),
            Pool::Global => global_avg_pool(at.gpu, at.input(0)?, at.output(0)?),
        }
    }

    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        let (x, s) = (at.values(0)?, at.shape(0)?);
        Ok(vec![match self {
            Pool::Avg { k } => reference::pool::avg_pool(x, s, *k),
            Pool::Global => reference::pool::global_avg_pool(x, s),
        }])
    }
}

/// Average pool 5x5 (horizontal then vertical pass) and global average pool (a reduction in
/// workgroup memory, then a broadcast).
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let s = Shape::map(5, 9, 11);
    let x = seeded(14, s.numel());
    let tx = upload(gpu, s, &x, "x")?;
    let out = poisoned(gpu, s, "pooled")?;
    let op = avg_pool(gpu, (&tx).into(), (&out).into(), 5, None)?;
    let avg = Check::new("avg_pool 5x5", op, out, reference::pool::avg_pool(&x, s, 5), vec![tx]);
    let tx = upload(gpu, s, &x, "x")?;
    let out = poisoned(gpu, s, "gap")?;
    let op = global_avg_pool(gpu, (&tx).into(), (&out).into())?;
    let global = Check::new("global_avg_pool", op, out, reference::pool::global_avg_pool(&x, s), vec![tx]);
    Ok(vec![avg, global])
}

pub static DECL: OpDecl = OpDecl { name: "pool", shaders: &[&SHADER], checks };
