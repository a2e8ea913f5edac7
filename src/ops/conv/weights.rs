//! A convolution's weights on the device, packed for the algorithm it runs with: 64 KiB uniform
//! windows for the direct kernel, or the Winograd-transformed taps and the bias window.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::ops::conv::choose::{choose, gemm_oc4, unsupported, Role, Winograd, MAX_COUT4};
use crate::ops::conv::kernel::{MAX_OC4, WINDOW, WINDOW_MATS};
use crate::ops::conv::slabs::Slabs;
use crate::ops::conv::variant::{transform, Variant};
use crate::ops::node::DeviceLayer;
use crate::spec::{ConvSpec, ConvWeights};

/// Bytes of a Winograd convolution's bias window (64 vec4).
pub(crate) const BIAS_BYTES: u64 = MAX_COUT4 as u64 * 16;

/// Weights packed into 64 KiB uniform windows, one per (output tile, input chunk), or
/// transformed for a Winograd convolution (see [`crate::ops::conv::winograd`]).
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
    pub(crate) slabs: Option<Arc<Slabs>>,
    pub(crate) buffer: wgpu::Buffer,
    /// Byte offset of window (tile, chunk), tile-major (Winograd: (tile, tap window), then
    /// the bias window).
    pub(crate) offsets: Vec<u64>,
    pub(crate) bias: Vec<f32>,
}

impl GpuConvWeights {
    /// The weights of `cw` for the algorithm the engine picks for `spec` at `role` in the
    /// network under `policy` ([`choose`]): Winograd where it applies and pays (running in
    /// `slabs`), else direct.
    pub fn for_spec(gpu: &Gpu, cw: &ConvWeights, spec: &ConvSpec, role: Role, policy: Winograd, slabs: &Arc<Slabs>) -> Result<GpuConvWeights> {
        match choose(cw, spec, slabs, role, policy) {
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

/// Transformed taps per weight window for `cin4` input groups at `oc4` output groups.
pub(crate) fn taps_per_window(variant: Variant, cin4: u32, oc4: u32) -> u32 {
    (WINDOW_MATS / (cin4 * oc4)).min(variant.taps())
}

impl GpuConvWeights {
    /// `cw` transformed and packed for the Winograd convolution `variant`: per output tile,
    /// 64 KiB uniform windows of mat4x4 blocks [tap][input group][output group], as many taps
    /// a window as fit, then the bias (64 vec4).
    /// The convolution runs in `slabs` (which it keeps alive).
    pub fn winograd(gpu: &Gpu, cw: &ConvWeights, spec: &ConvSpec, variant: Variant, slabs: &Arc<Slabs>) -> Result<GpuConvWeights> {
        cw.check()?;
        if let Some(why) = unsupported(cw, spec, variant, slabs) {
            return Err(Error::InvalidArgument(format!("{variant} cannot compute this convolution: {why}")));
        }
        let (cin4, cout4) = (cw.cin.div_ceil(4), cw.cout.div_ceil(4));
        let oc4 = gemm_oc4(cout4);
        let tiles = cout4.div_ceil(oc4);
        let taps = variant.taps();
        let per = taps_per_window(variant, cin4, oc4);
        let u = transform(cw, variant);
        let (cout, cin) = (cw.cout, cw.cin);
        let mut data: Vec<f32> = Vec::new();
        let mut offsets = Vec::new();
        for t in 0..tiles {
            for x0 in (0..taps).step_by(per as usize) {
                offsets.push((data.len() * 4) as u64);
                for xi in x0..(x0 + per).min(taps) {
                    for g in 0..cin4 {
                        for j in 0..oc4 {
                            for k in 0..4 {
                                for r in 0..4 {
                                    let o = 4 * (t * oc4 + j) + r;
                                    let i = 4 * g + k;
                                    let v = if o < cout && i < cin { u[((xi * cout + o) * cin + i) as usize] } else { 0.0 };
                                    data.push(v as f32);
                                }
                            }
                        }
                    }
                }
                while !(data.len() * 4).is_multiple_of(256) {
                    data.push(0.0);
                }
            }
        }
        // the bias window, then room for the last weight window's full binding
        let bias_offset = (data.len() * 4) as u64;
        let mut bias = cw.bias.clone().unwrap_or_default();
        bias.resize((MAX_COUT4 * 4) as usize, 0.0);
        data.extend_from_slice(&bias);
        let total = (offsets.last().unwrap() + WINDOW).max(bias_offset + BIAS_BYTES);
        data.resize((total / 4) as usize, 0.0);
        offsets.push(bias_offset);
        use wgpu::util::DeviceExt;
        let buffer = gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("winograd weights"),
            contents: bytemuck::cast_slice(&data),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        Ok(GpuConvWeights {
            cout,
            cin,
            k: cw.k,
            oc4,
            chunk_groups: cin4,
            chunks: 1,
            tiles,
            winograd: Some(variant),
            slabs: Some(slabs.clone()),
            buffer,
            offsets,
            bias: cw.bias.clone().unwrap_or_default(),
        })
    }
}


impl DeviceLayer for GpuConvWeights {
    fn bytes(&self) -> u64 {
        GpuConvWeights::bytes(self)
    }

    fn uses_slabs(&self) -> bool {
        self.winograd.is_some()
    }
}
