//! conv2d and conv3d: direct convolution with fused bias (folded batch-norm), residual add
//! and ReLU. Kernel: `shaders/conv.wgsl`; CPU reference: `reference::conv`.
//!
//! conv2d is conv3d with D = 1 and a 1-deep kernel, so both run the same WGSL: one pipeline
//! (per output tile width) for every convolution of the network, hence one shader compile.

use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::tensor::{Shape, Tensor, View};
use crate::ops::winograd::{self, Variant};
use crate::{wgsl_consts, wgsl_struct};
pub use crate::spec::conv::{ConvSpec, ConvWeights};

/// Weights packed into 64 KiB uniform windows, one per (output tile, input chunk), or
/// transformed for a Winograd convolution (`winograd`; see [`crate::ops::winograd`]).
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
    /// The Winograd algorithm the weights are transformed for; None: the direct convolution.
    pub winograd: Option<Variant>,
    /// The Winograd convolution's slab buffers (shared by the layers of a network).
    pub(crate) slabs: Option<std::sync::Arc<winograd::Slabs>>,
    pub(crate) buffer: wgpu::Buffer,
    /// Byte offset of window (tile, chunk), tile-major (Winograd: (tile, tap window), then
    /// the bias window).
    pub(crate) offsets: Vec<u64>,
    pub(crate) bias: Vec<f32>,
}

mod tile {
    include!("conv_tile.rs");
}
pub(crate) use tile::MAX_OC4;
pub(crate) const WINDOW: u64 = 64 << 10;
pub(crate) const WINDOW_MATS: u32 = (WINDOW / 64) as u32;

impl GpuConvWeights {
    /// The weights of `cw` for the algorithm the engine picks for `spec` at `role` in the
    /// network ([`winograd::choose`]): Winograd where it applies and pays (running in
    /// `slabs`), else direct.
    pub fn for_spec(gpu: &Gpu, cw: &ConvWeights, spec: &ConvSpec, role: winograd::Role, slabs: &std::sync::Arc<winograd::Slabs>) -> Result<GpuConvWeights> {
        match winograd::choose(cw, spec, slabs, role) {
            Some(v) => GpuConvWeights::winograd(gpu, cw, spec, v, slabs),
            None => GpuConvWeights::new(gpu, cw),
        }
    }

    /// The weights packed for the direct convolution.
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
            winograd: None,
            slabs: None,
            buffer,
            offsets,
            bias,
        })
    }

    /// Device memory of the packed weights (not counting the slabs a Winograd convolution
    /// shares with others).
    pub fn bytes(&self) -> u64 {
        self.buffer.size()
    }
}

wgsl_struct! {
    struct Params {
        /// input W, H, D, first input layer of this chunk ((c4 offset + first group) * D)
        src: [u32; 4],
        /// output W, H, D, output channel groups of the op
        dst: [u32; 4],
        /// KW, KH, KD, taps (KW * KH * KD)
        ksize: [u32; 4],
        /// stride W, H, D, input channel groups in this chunk
        stride: [u32; 4],
        /// dilation W, H, D, flags
        dil: [u32; 4],
        /// padding W, H, D, 0
        pad: [i32; 4],
        /// first output group of this dispatch, group offset of the written texture,
        /// group offset of the partial-sum texture, group offset of the residual texture
        oc: [u32; 4],
        /// output position = computed position * step + offset (step 1 except for the parity
        /// classes of a transposed convolution); w: depth of the written tensor
        ostep: [u32; 4],
        ooff: [u32; 4],
        bias: [[f32; 4]; 4],
    }
}

wgsl_consts! { CONSTS:
    F_RELU: u32 = 1,
    F_RESIDUAL: u32 = 2,
    F_ACCUMULATE: u32 = 4,
    F_BIAS: u32 = 8,
    F_LAST: u32 = 16,
    F_ADD_AFTER: u32 = 32,
    XT: u32 = tile::XT,
}

fn interface() -> Interface {
    Interface::of::<Params>().and::<winograd::GemmParams>().constants(CONSTS).constants(winograd::WINO_CONSTS)
}

/// The convolution kernel, rendered from `shaders/conv.wgsl.in` by the build script.
pub static SHADER: Shader = Shader { name: "conv", source: include_str!(concat!(env!("OUT_DIR"), "/conv.wgsl")), interface };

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

/// Records `output = relu?(conv(input, w) + bias + residual?)`.
///
/// `input`, `output` and `residual` may be channel slices of larger tensors. When the weights
/// are split into several input chunks a scratch tensor of [`scratch_shape`] is needed: pass
/// one (to share memory between layers) or `None` to let the op own one. Weights packed for a
/// Winograd convolution ([`GpuConvWeights::winograd`]) run it.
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
    let mut dispatches = Vec::new();
    match w.winograd {
        Some(v) => {
            if let Some(why) = winograd::unsupported_spec(spec, v) {
                return Err(Error::InvalidArgument(format!("conv: weights packed for {v}, but {why}")));
            }
            let slabs = w.slabs.as_deref().expect("Winograd weights carry their slabs");
            winograd::encode(gpu, input, output, w, v, spec, residual, slabs, &mut dispatches)?;
        }
        None => {
            let scratch = scratch_for(gpu, scratch_shape(w, so), scratch, &mut owned)?;
            let at = Placement { grid: [so.d, so.h, so.w], step: [1; 3], offset: [0; 3] };
            encode_conv(gpu, input, output, w, spec, &at, residual.map(|r| (r, ResidualAt::BeforeRelu)), scratch, &mut dispatches)?;
        }
    }
    let taps = w.k.iter().product::<u32>() as u64;
    Ok(Op {
        name: match w.winograd {
            Some(v) => format!("conv {si} k{:?} -> {so} winograd {v}", w.k),
            None => format!("conv {si} k{:?} -> {so}", w.k),
        },
        kind: w.winograd.map_or("conv", Variant::kind),
        dispatches,
        macs: w.cout as u64 * w.cin as u64 * taps * (so.d * so.h * so.w) as u64,
        owned,
    })
}
