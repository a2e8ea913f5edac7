//! conv2d and conv3d: direct convolution with fused bias (folded batch-norm), residual add
//! and ReLU. Kernel: `shaders/conv.wgsl`; CPU reference: `reference::conv`.
//!
//! conv2d is conv3d with D = 1 and a 1-deep kernel, so both run the same WGSL: one pipeline
//! (per output tile width) for every convolution of the network, hence one shader compile.

use crate::device::Gpu;
use crate::error::{Error, Result};
use crate::kernel::{groups, Dispatch, Op};
use crate::tensor::{Shape, Tensor, View};

/// Convolution weights on the CPU in PyTorch layout.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvWeights {
    pub cout: u32,
    pub cin: u32,
    /// Kernel size (KD, KH, KW); (1, KH, KW) for 2D.
    pub k: [u32; 3],
    /// `cout x cin x KD x KH x KW`, row-major (PyTorch's Conv3d / Conv2d weight).
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
}

impl ConvWeights {
    pub fn taps(&self) -> u32 {
        self.k.iter().product()
    }
    pub fn w(&self, o: u32, i: u32, tap: u32) -> f32 {
        self.weight[((o * self.cin + i) * self.taps() + tap) as usize]
    }
    pub fn check(&self) -> Result<()> {
        let n = (self.cout * self.cin * self.taps()) as usize;
        if self.weight.len() != n || self.bias.as_ref().is_some_and(|b| b.len() != self.cout as usize) {
            return Err(Error::shape("conv weights", format!(
                "{} weights / {:?} biases for {}x{}x{:?}", self.weight.len(),
                self.bias.as_ref().map(|b| b.len()), self.cout, self.cin, self.k)));
        }
        Ok(())
    }
}

/// Geometry and epilogue of a convolution. Per-axis values are (D, H, W).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    pub stride: [u32; 3],
    pub pad: [u32; 3],
    pub dilation: [u32; 3],
    pub relu: bool,
}

impl ConvSpec {
    /// 2D: kernel `k`, "same" padding `dilation * (k / 2)`.
    pub fn d2(k: u32, stride: u32, dilation: u32, relu: bool) -> ConvSpec {
        let p = dilation * (k / 2);
        ConvSpec { stride: [1, stride, stride], pad: [0, p, p], dilation: [1, dilation, dilation], relu }
    }
    /// 3D: kernel `k` in every axis, "same" padding.
    pub fn d3(k: u32, stride: u32, dilation: u32, relu: bool) -> ConvSpec {
        let p = dilation * (k / 2);
        ConvSpec { stride: [stride; 3], pad: [p; 3], dilation: [dilation; 3], relu }
    }
    /// Output shape for an input of shape `s` and kernel size `k`.
    pub fn out_shape(&self, s: Shape, cout: u32, k: [u32; 3]) -> Result<Shape> {
        let dims = [s.d, s.h, s.w];
        let mut o = [0u32; 3];
        for a in 0..3 {
            let span = self.dilation[a] * (k[a] - 1) + 1;
            let padded = dims[a] + 2 * self.pad[a];
            if padded < span || self.stride[a] == 0 {
                return Err(Error::shape("conv", format!("input {s} too small for kernel {k:?}")));
            }
            o[a] = (padded - span) / self.stride[a] + 1;
        }
        Ok(Shape::new(cout, o[0], o[1], o[2]))
    }
}

/// Weights packed into 64 KiB uniform windows, one per (output tile, input chunk).
pub struct GpuConvWeights {
    pub cout: u32,
    pub cin: u32,
    pub k: [u32; 3],
    /// Output channel groups per invocation (1, 2 or 4): the `OC4` override.
    pub oc4: u32,
    /// Input channel groups per chunk.
    pub chunk_groups: u32,
    pub chunks: u32,
    pub tiles: u32,
    buffer: wgpu::Buffer,
    /// Byte offset of window (tile, chunk), tile-major.
    offsets: Vec<u64>,
    bias: Vec<f32>,
}

/// Most output channel groups one invocation computes (the shader's register tile).
const MAX_OC4: u32 = 4;
const WINDOW: u64 = 64 << 10;
const WINDOW_MATS: u32 = (WINDOW / 64) as u32;

impl GpuConvWeights {
    pub fn new(gpu: &Gpu, cw: &ConvWeights) -> Result<GpuConvWeights> {
        cw.check()?;
        let taps = cw.taps();
        let cout4 = cw.cout.div_ceil(4);
        let cin4 = cw.cin.div_ceil(4);
        // the widest output tile (1, 2 or 4 groups) the layer fills. 8 groups were measured too:
        // faster on D/8 volumes, slower on D/4 ones (the 3x3x3 weights of 32 channels then
        // need two input chunks, and the partial sums cost more than the reuse gains)
        let oc4 = [4, 2, 1].into_iter().find(|&t| t <= MAX_OC4 && t <= cout4).unwrap_or(1);
        let max_groups = WINDOW_MATS / (taps * oc4);
        if max_groups == 0 {
            return Err(Error::InvalidArgument(format!("conv kernel {:?} too large", cw.k)));
        }
        let chunks = cin4.div_ceil(max_groups);
        let chunk_groups = cin4.div_ceil(chunks);
        let tiles = cout4.div_ceil(oc4);
        let mut data: Vec<f32> = Vec::new();
        let mut offsets = Vec::new();
        for t in 0..tiles {
            for c in 0..chunks {
                let off = (data.len() * 4) as u64;
                offsets.push(off);
                let g0 = c * chunk_groups;
                let gn = chunk_groups.min(cin4 - g0);
                for g in 0..gn {
                    for tap in 0..taps {
                        for j in 0..oc4 {
                            for k in 0..4 {
                                for r in 0..4 {
                                    let o = 4 * (t * oc4 + j) + r;
                                    let i = 4 * (g0 + g) + k;
                                    let v = if o < cw.cout && i < cw.cin { cw.w(o, i, tap) } else { 0.0 };
                                    data.push(v);
                                }
                            }
                        }
                    }
                }
                // next window starts 256-byte aligned
                while !(data.len() * 4).is_multiple_of(256) {
                    data.push(0.0);
                }
            }
        }
        // every window is bound with the full 64 KiB the shader declares
        let total = offsets.last().unwrap() + WINDOW;
        data.resize((total / 4) as usize, 0.0);
        use wgpu::util::DeviceExt;
        let buffer = gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("conv weights"),
            contents: bytemuck::cast_slice(&data),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut bias = cw.bias.clone().unwrap_or_default();
        let has_bias = !bias.is_empty();
        if has_bias {
            bias.resize((tiles * oc4 * 4) as usize, 0.0);
        }
        Ok(GpuConvWeights {
            cout: cw.cout,
            cin: cw.cin,
            k: cw.k,
            oc4,
            chunk_groups,
            chunks,
            tiles,
            buffer,
            offsets,
            bias,
        })
    }

    /// Device memory of the packed weights.
    pub fn bytes(&self) -> u64 {
        self.buffer.size()
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    src: [u32; 4],
    dst: [u32; 4],
    ksize: [u32; 4],
    stride: [u32; 4],
    dil: [u32; 4],
    pad: [i32; 4],
    oc: [u32; 4],
    ostep: [u32; 4],
    ooff: [u32; 4],
    bias: [[f32; 4]; 4],
}

const F_RELU: u32 = 1;
const F_RESIDUAL: u32 = 2;
const F_ACCUMULATE: u32 = 4;
const F_BIAS: u32 = 8;
const F_LAST: u32 = 16;
const XT: u32 = 8;

/// Scratch tensor a convolution needs for its partial sums, if it splits its input channels.
pub fn scratch_shape(w: &GpuConvWeights, out: Shape) -> Option<Shape> {
    (w.chunks > 1).then_some(out.with_c(w.cout))
}

/// Where a kernel run computes and writes: the computed grid (D, H, W) and how grid positions
/// map to output positions (`out = grid * step + offset`, per axis (D, H, W)).
pub(crate) struct Placement {
    pub grid: [u32; 3],
    pub step: [u32; 3],
    pub offset: [u32; 3],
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
            if t.shape.c < s.c || t.shape.with_c(s.c) != s {
                return Err(Error::shape("conv", format!("scratch is {}, needs {s}", t.shape)));
            }
            Ok(Some(t))
        }
        (Some(s), None) => {
            owned.push(Tensor::new(gpu, s, "conv scratch")?);
            Ok(owned.last())
        }
    }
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
    residual: Option<View<'_>>,
    scratch: Option<&Tensor>,
    dispatches: &mut Vec<Dispatch>,
) -> Result<()> {
    let si = input.shape();
    let so = output.shape();
    let defines: &[&str] = if gpu.use_subgroups() { &["SUBGROUPS"] } else { &[] };
    // 3-tap rows at x dilation and stride 1 share one texel window (see the shader); it pays
    // where texel loads bound the kernel, the narrow tiles (measured: 1.7x at OC4 = 1, no
    // gain at OC4 = 4, so those keep the smaller pipeline)
    let row3 = w.k[2] == 3 && spec.dilation[2] == 1 && spec.stride[2] == 1 && w.oc4 < MAX_OC4;
    let constants = [("OC4", w.oc4 as f64), ("ROW3", if row3 { 1.0 } else { 0.0 })];
    let pipeline = gpu.pipelines.get(gpu, "conv", defines, "main", &constants)?;
    let dummy = gpu.pipelines.dummy(gpu)?;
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
            if residual.is_some() {
                flags |= F_RESIDUAL;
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
                (&*dummy, 0)
            } else if to_out {
                (scratch(), 0)
            } else {
                (output.tensor, output.group)
            };
            let params = Params {
                src: [si.w, si.h, si.d, (input.group + g0) * si.d],
                dst: [gw, gh, gd, cout4],
                ksize: [w.k[2], w.k[1], w.k[0], taps],
                stride: [spec.stride[2], spec.stride[1], spec.stride[0], gn],
                dil: [spec.dilation[2], spec.dilation[1], spec.dilation[0], flags],
                pad: [spec.pad[2] as i32, spec.pad[1] as i32, spec.pad[0] as i32, 0],
                oc: [t * w.oc4, dst_group, part_group, residual.map_or(0, |r| r.group)],
                ostep: [at.step[2], at.step[1], at.step[0], so.d],
                ooff: [at.offset[2], at.offset[1], at.offset[0], 0],
                bias,
            };
            let ubuf = gpu.uniform(&params, "conv params");
            let res = residual.map_or(&*dummy, |r| r.tensor);
            let off = w.offsets[(t * w.chunks + c) as usize];
            let bind_group = gpu.bind_group(&pipeline, &[
                (0, wgpu::BindingResource::TextureView(&input.tensor.view)),
                (1, wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &w.buffer,
                    offset: off,
                    size: std::num::NonZeroU64::new(WINDOW),
                })),
                (2, ubuf.as_entire_binding()),
                (3, wgpu::BindingResource::TextureView(&dst.view)),
                (4, wgpu::BindingResource::TextureView(&part.view)),
                (5, wgpu::BindingResource::TextureView(&res.view)),
            ]);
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

/// Records `output = relu?(conv(input, w) + bias + residual?)`.
///
/// `input`, `output` and `residual` may be channel slices of larger tensors. When the weights
/// are split into several input chunks a scratch tensor of [`scratch_shape`] is needed: pass
/// one (to share memory between layers) or `None` to let the op own one.
pub fn conv(
    gpu: &Gpu,
    input: View<'_>,
    output: View<'_>,
    w: &GpuConvWeights,
    spec: &ConvSpec,
    residual: Option<View<'_>>,
    scratch: Option<&Tensor>,
) -> Result<Op> {
    let si = input.shape();
    let so = output.shape();
    let want = if si.c == w.cin { spec.out_shape(si, w.cout, w.k)? } else { so };
    check_shapes("conv", si, w.cin, so, want, residual)?;
    let mut owned = Vec::new();
    let scratch = scratch_for(gpu, scratch_shape(w, so), scratch, &mut owned)?;
    let at = Placement { grid: [so.d, so.h, so.w], step: [1; 3], offset: [0; 3] };
    let mut dispatches = Vec::new();
    encode_conv(gpu, input, output, w, spec, &at, residual, scratch, &mut dispatches)?;
    let taps = w.k.iter().product::<u32>() as u64;
    Ok(Op {
        name: format!("conv {si} k{:?} -> {so}", w.k),
        kind: "conv",
        dispatches,
        macs: w.cout as u64 * w.cin as u64 * taps * (so.d * so.h * so.w) as u64,
        owned,
    })
}
