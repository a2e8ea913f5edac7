//! The direct convolution: every conv2d, conv3d and (through the parity classes of
//! [`crate::ops::deconv3d`]) transposed conv3d of the network on one kernel, the `main` entry of
//! `shaders/conv.wgsl.in`, with fused bias (folded batch-norm), residual add and ReLU.
//! Each invocation keeps a 4 x OC4 channel x XT position register tile; weights come from
//! 64 KiB uniform windows, input channels split into chunks when one window cannot hold a
//! layer's weights (partial sums in a scratch tensor).

use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch};
use crate::gpu::tensor::{Shape, Tensor, View};
use crate::gpu::Gpu;
use crate::ops::conv::kernel::{Params, F_ACCUMULATE, F_ADD_AFTER, F_BIAS, F_LAST, F_RELU, F_RESIDUAL, MAX_OC4, SHADER, WINDOW, XT};
use crate::ops::conv::weights::GpuConvWeights;
use crate::spec::ConvSpec;

/// Scratch tensor a convolution needs for its partial sums, if it splits its input channels
/// (a Winograd convolution needs none: its slabs come with its weights).
pub fn scratch_shape(w: &GpuConvWeights, out: Shape) -> Option<Shape> {
    (w.winograd.is_none() && w.chunks > 1).then_some(out.with_c(w.cout))
}

/// Where a kernel run computes and writes: the computed grid (D, H, W) and how grid positions
/// map to output positions (`out = grid * step + offset`, per axis (D, H, W)).
pub(crate) struct Placement {
    pub grid: [u32; 3],
    pub step: [u32; 3],
    pub offset: [u32; 3],
}

/// Checks that a caller's scratch tensor `t` holds shape `s` (its first channels).
pub(crate) fn check_scratch(op: &str, t: &Tensor, s: Shape) -> Result<()> {
    if t.shape.c < s.c || t.shape.with_c(s.c) != s {
        return Err(Error::shape(op, format!("scratch is {}, needs {s}", t.shape)));
    }
    Ok(())
}

/// Checks a caller's scratch tensor, or allocates one into `owned`.
pub(crate) fn scratch_for<'a>(
    gpu: &Gpu,
    need: Option<Shape>,
    given: Option<&'a Tensor>,
    owned: &'a mut Vec<Tensor>,
) -> Result<Option<&'a Tensor>> {
    match (need, given) {
        (None, _) => Ok(None),
        (Some(s), Some(t)) => {
            check_scratch("conv", t, s)?;
            Ok(Some(t))
        }
        (Some(s), None) => {
            owned.push(Tensor::new(gpu, s, "conv scratch")?);
            Ok(owned.last())
        }
    }
}

/// Where a residual is added: before the ReLU (the convolutions) or after it (the transposed
/// convolution, whose output the network adds to row 38 after its ReLU).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ResidualAt {
    BeforeRelu,
    AfterRelu,
}

/// Records the dispatches of one convolution run of the kernel (no shape validation).
#[allow(clippy::too_many_arguments)]
pub(crate) fn encode_conv(
    gpu: &Gpu,
    input: View<'_>,
    output: View<'_>,
    w: &GpuConvWeights,
    spec: &ConvSpec,
    at: &Placement,
    residual: Option<(View<'_>, ResidualAt)>,
    scratch: Option<&Tensor>,
    dispatches: &mut Vec<Dispatch>,
) -> Result<()> {
    let si = input.shape();
    let so = output.shape();
    let defines = gpu.conv_defines();
    // 3-tap rows at x dilation and stride 1 share one texel window (see the shader); it pays
    // where texel loads bound the kernel, the narrow tiles (measured: 1.7x at OC4 = 1, no
    // gain at OC4 = 4, so those keep the smaller pipeline)
    let row3 = w.k[2] == 3 && spec.dilation[2] == 1 && spec.stride[2] == 1 && w.oc4 < MAX_OC4;
    let constants = [("OC4", w.oc4 as f64), ("ROW3", if row3 { 1.0 } else { 0.0 })];
    let pipeline = gpu.pipeline(&SHADER, defines, "main", &constants)?;
    let taps = w.k.iter().product::<u32>();
    let cin4 = w.cin.div_ceil(4);
    let cout4 = w.cout.div_ceil(4);
    let [gd, gh, gw] = at.grid;
    for t in 0..w.tiles {
        for c in 0..w.chunks {
            let last = c + 1 == w.chunks;
            // chunk c writes to the output when (chunks - 1 - c) is even, else to scratch,
            // so that the last chunk lands in the output
            let to_out = (w.chunks - 1 - c).is_multiple_of(2);
            let g0 = c * w.chunk_groups;
            let gn = w.chunk_groups.min(cin4 - g0);
            let mut flags = 0;
            if spec.relu {
                flags |= F_RELU;
            }
            match residual {
                Some((_, ResidualAt::BeforeRelu)) => flags |= F_RESIDUAL,
                Some((_, ResidualAt::AfterRelu)) => flags |= F_ADD_AFTER,
                None => {}
            }
            if c > 0 {
                flags |= F_ACCUMULATE;
            }
            if c == 0 && !w.bias.is_empty() {
                flags |= F_BIAS;
            }
            if last {
                flags |= F_LAST;
            }
            let mut bias = [[0.0f32; 4]; 4];
            if !w.bias.is_empty() {
                for (j, b) in bias.iter_mut().enumerate().take(w.oc4 as usize) {
                    for (r, v) in b.iter_mut().enumerate() {
                        *v = w.bias[(t * w.oc4) as usize * 4 + j * 4 + r];
                    }
                }
            }
            let scratch = || scratch.expect("scratch checked by the caller");
            let (dst, dst_group) = if to_out { (output.tensor, output.group) } else { (scratch(), 0) };
            let (part, part_group) = if c == 0 {
                (gpu.placeholder(), 0)
            } else if to_out {
                (&scratch().view, 0)
            } else {
                (&output.tensor.view, output.group)
            };
            let params = Params {
                src: [si.w, si.h, si.d, (input.group + g0) * si.d],
                dst: [gw, gh, gd, cout4],
                ksize: [w.k[2], w.k[1], w.k[0], taps],
                stride: [spec.stride[2], spec.stride[1], spec.stride[0], gn],
                dil: [spec.dilation[2], spec.dilation[1], spec.dilation[0], flags],
                pad: [spec.pad[2] as i32, spec.pad[1] as i32, spec.pad[0] as i32, 0],
                oc: [t * w.oc4, dst_group, part_group, residual.map_or(0, |r| r.0.group)],
                ostep: [at.step[2], at.step[1], at.step[0], so.d],
                ooff: [at.offset[2], at.offset[1], at.offset[0], 0],
                bias,
            };
            let ubuf = gpu.uniform(&params, "conv params");
            let res = residual.map_or(gpu.placeholder(), |r| &r.0.tensor.view);
            let off = w.offsets[(t * w.chunks + c) as usize];
            let bind_group = gpu.bind_group(&pipeline, &[
                ("src", wgpu::BindingResource::TextureView(&input.tensor.view)),
                ("w", wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: &w.buffer, offset: off, size: std::num::NonZeroU64::new(WINDOW) })),
                ("p", ubuf.as_entire_binding()),
                ("dst", wgpu::BindingResource::TextureView(&dst.view)),
                ("partial", wgpu::BindingResource::TextureView(part)),
                ("residual", wgpu::BindingResource::TextureView(res)),
            ])?;
            dispatches.push(Dispatch {
                pipeline: pipeline.clone(),
                bind_group,
                workgroups: [groups(groups(gw, XT), 8), groups(gh, 8), gd],
            });
        }
    }
    Ok(())
}

/// Checks a convolution's input channels, output shape and residual shape.
pub(crate) fn check_shapes(op: &str, si: Shape, cin: u32, so: Shape, want: Shape, residual: Option<View<'_>>) -> Result<()> {
    if si.c != cin {
        return Err(Error::shape(op, format!("input has {} channels, weights expect {cin}", si.c)));
    }
    if so != want {
        return Err(Error::shape(op, format!("output is {so}, the input {si} gives {want}")));
    }
    if let Some(r) = residual.filter(|r| r.shape() != so) {
        return Err(Error::shape(op, format!("residual is {}, output is {so}", r.shape())));
    }
    Ok(())
}

