//! The Winograd convolution (Lavin & Gray 2016) of the 3x3x3 and 3x3 stride-1 convolutions
//! ([`crate::ops::conv::variant`] has the algorithms, [`crate::ops::conv::choose`] which layer
//! runs which). CPU reference: `reference::conv` (the same convolution; the tests compare the
//! two).
//!
//! Three kernels per slab of tiles, in the batched-GEMM form:
//! 1. input transform (`shaders/winograd.wgsl.in`, `in_*`): per tile and input channel group,
//!    V = BT d B along each axis into the transformed-input tensor;
//! 2. one channel GEMM per transformed tap xi, M[xi] = U[xi] V[xi] (the `gemm_x4` / `gemm_x8`
//!    entries of `shaders/conv.wgsl.in`: the direct kernel's 16-channel register tile at 4 or 8
//!    positions a lane, [`gemm_tile`], and subgroup-broadcast weights), U the weights
//!    transformed on the CPU (G g GT, f64);
//! 3. output transform (`out_*`): per tile and output channel group, AT m A, bias, residual,
//!    ReLU, the outputs inside the output tensor.
//!
//! Dilation is handled on the dilated grid: a tile is m outputs `dilation` apart. Tiles are cut
//! into slabs so that the transformed tensors V and M fit two storage buffers of fixed size
//! ([`Slabs`], 54 + 27 MiB) whatever the layer; every Winograd layer of a network shares them.

use crate::error::{Error, Result};
use crate::gpu::kernel::Dispatch;
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::tensor::View;
use crate::gpu::Gpu;
use crate::ops::conv::kernel::{self, GemmParams, CONSTS, F_BIAS, F_RELU, F_RESIDUAL, WINDOW};
use crate::ops::conv::slabs::{Slabs, BLOCK};
use crate::ops::conv::variant::{Variant, VH};
use crate::ops::conv::weights::{taps_per_window, GpuConvWeights, BIAS_BYTES};
use crate::spec::ConvSpec;
use crate::gpu::shader::wgsl_struct;

wgsl_struct! {
    /// The transforms' parameters (see shaders/winograd.wgsl.in).
    struct WinoParams {
        /// input W, H, D, first layer of the input's channel slice (in_); M's W, H, layers (out_)
        src: [u32; 4],
        /// output W, H, D, first layer of the output's channel slice (out_)
        dst: [u32; 4],
        /// tiles along W, H, D; tiles in all
        tiles: [u32; 4],
        /// dilation W, H, D; flags (out_: F_BIAS, F_RESIDUAL, F_RELU)
        dil: [u32; 4],
        /// padding W, H, D, 0
        pad: [i32; 4],
        /// first tile of the slab, channel groups (input's for in_, output's for out_), first
        /// layer of the residual's channel slice, 0
        slab: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<WinoParams>().constants(CONSTS).constants(kernel::WINO_CONSTS)
}

/// The transforms, rendered from `shaders/winograd.wgsl.in` by the build script.
pub static SHADER: Shader = Shader { name: "winograd", source: include_str!(concat!(env!("OUT_DIR"), "/winograd.wgsl")), interface };

/// The batched GEMM's positions a lane for `variant` and its entry point (rendered by build.rs
/// for each of its `GEMM_XT`): 4 for the 2D variants, 8 for the 3D ones. Measured on
/// lavapipe (Mesa 25.0.7, AVX2): the 128 -> 128 F(2x2) GEMM at 136 x 240 takes 130-137 ms at 4
/// against 152-166 ms at 8 (LLVM spills most of the 128 accumulators of the 8-position tile),
/// while the 3D cost filtering ran about 7 % slower at 4.
fn gemm_tile(variant: Variant) -> (u32, &'static str) {
    if variant.kernel()[0] == 1 {
        (4, "gemm_x4")
    } else {
        (8, "gemm_x8")
    }
}

/// Tiles along one axis: `out` outputs at dilation `dil`, `m` a tile.
fn axis_tiles(out: u32, dil: u32, m: u32) -> u32 {
    out.div_ceil(dil).div_ceil(m) * dil
}

/// Records the slabs of one Winograd convolution (shapes checked by the caller).
#[allow(clippy::too_many_arguments)]
pub(crate) fn encode(
    gpu: &Gpu,
    input: View<'_>,
    output: View<'_>,
    w: &GpuConvWeights,
    variant: Variant,
    spec: &ConvSpec,
    residual: Option<View<'_>>,
    slabs: &Slabs,
    dispatches: &mut Vec<Dispatch>,
) -> Result<()> {
    let si = input.shape();
    let so = output.shape();
    let (cin4, cout4) = (w.cin.div_ceil(4), w.cout.div_ceil(4));
    let taps = variant.taps();
    let m = variant.tile();
    let dil = spec.dilation;
    // (W, H, D) order from here on, as the shaders index
    let tiles = [axis_tiles(so.w, dil[2], m[2]), axis_tiles(so.h, dil[1], m[1]), axis_tiles(so.d, dil[0], m[0])];
    let total = tiles[0] * tiles[1] * tiles[2];
    let slab = slabs.blocks(cin4, cout4, taps).saturating_mul(BLOCK);
    if slab == 0 {
        return Err(Error::InvalidArgument(format!("winograd conv: {} -> {} channels do not fit the slab buffers", w.cin, w.cout)));
    }
    let defines = gpu.conv_defines();
    let (in_entry, out_entry) = variant.entries();
    let p_in = gpu.pipeline(&SHADER, &[], in_entry, &[])?;
    let p_out = gpu.pipeline(&SHADER, &[], out_entry, &[])?;
    let (gxt, entry) = gemm_tile(variant);
    let p_gemm = gpu.pipeline(&kernel::SHADER, defines, entry, &[("OC4", w.oc4 as f64)])?;
    let mut flags = 0;
    if spec.relu {
        flags |= F_RELU;
    }
    if residual.is_some() {
        flags |= F_RESIDUAL;
    }
    if !w.bias.is_empty() {
        flags |= F_BIAS;
    }
    let pad = [spec.pad[2] as i32, spec.pad[1] as i32, spec.pad[0] as i32, 0];
    let per = taps_per_window(variant, cin4, w.oc4);
    let windows = taps.div_ceil(per);
    let bias_off = *w.offsets.last().expect("bias window");
    let res_view = residual.map_or(gpu.placeholder(), |r| &r.tensor.view);
    let mut p0 = 0;
    while p0 < total {
        let nblk = (total - p0).min(slab).div_ceil(BLOCK);
        // 1. input transform
        let params = WinoParams {
            src: [si.w, si.h, si.d, input.group * si.d],
            dst: [so.w, so.h, so.d, 0],
            tiles: [tiles[0], tiles[1], tiles[2], total],
            dil: [dil[2], dil[1], dil[0], 0],
            pad,
            slab: [p0, cin4, 0, 0],
        };
        let ubuf = gpu.uniform(&params, "winograd in params");
        let bind_group = gpu.bind_group(&p_in, &[
            ("src", wgpu::BindingResource::TextureView(&input.tensor.view)),
            ("vbuf", slabs.v.as_entire_binding()),
            ("p", ubuf.as_entire_binding()),
        ])?;
        dispatches.push(Dispatch { pipeline: p_in.clone(), bind_group, workgroups: [1, VH, nblk * cin4] });
        // 2. one GEMM per transformed tap, as many taps a dispatch as a weight window holds
        for t in 0..w.tiles {
            for win in 0..windows {
                let x0 = win * per;
                let n = per.min(taps - x0);
                let gp = GemmParams { dims: [cin4, cout4, taps, 0], win: [n, x0, t * w.oc4, 0] };
                let ubuf = gpu.uniform(&gp, "winograd gemm params");
                let off = w.offsets[(t * windows + win) as usize];
                let bind_group = gpu.bind_group(&p_gemm, &[
                    ("vin", slabs.v.as_entire_binding()),
                    ("w", wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: &w.buffer, offset: off, size: std::num::NonZeroU64::new(WINDOW) })),
                    ("mout", slabs.m.as_entire_binding()),
                    ("gp", ubuf.as_entire_binding()),
                ])?;
                dispatches.push(Dispatch { pipeline: p_gemm.clone(), bind_group, workgroups: [8 / gxt, 1, nblk * n] });
            }
        }
        // 3. output transform, bias, residual, ReLU
        let params = WinoParams {
            src: [si.w, si.h, si.d, 0],
            dst: [so.w, so.h, so.d, output.group * so.d],
            tiles: [tiles[0], tiles[1], tiles[2], total],
            dil: [dil[2], dil[1], dil[0], flags],
            pad,
            slab: [p0, cout4, residual.map_or(0, |r| r.group * so.d), 0],
        };
        let ubuf = gpu.uniform(&params, "winograd out params");
        let bind_group = gpu.bind_group(&p_out, &[
            ("mbuf", slabs.m.as_entire_binding()),
            ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
            ("p", ubuf.as_entire_binding()),
            ("residual", wgpu::BindingResource::TextureView(res_view)),
            ("bias", wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: &w.buffer, offset: bias_off, size: std::num::NonZeroU64::new(BIAS_BYTES) })),
        ])?;
        dispatches.push(Dispatch { pipeline: p_out.clone(), bind_group, workgroups: [1, VH, nblk * cout4] });
        p0 += slab;
    }
    Ok(())
}


