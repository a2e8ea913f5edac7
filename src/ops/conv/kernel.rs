//! The convolution shader's interface (`shaders/conv.wgsl.in`, rendered by the build script):
//! its uniform structs, flags and register tile, shared by the direct convolution (entry
//! `main`) and the Winograd convolution's batched GEMM (entries `gemm_x4`, `gemm_x8`).

use crate::gpu::shader::{Interface, Shader};
use crate::ops::conv::variant;
use crate::gpu::shader::{wgsl_consts, wgsl_struct};

mod tile {
    include!("tile.rs");
}
pub(crate) use tile::MAX_OC4;

/// Bytes of one weight window (a uniform binding).
pub(crate) const WINDOW: u64 = 64 << 10;
/// 4x4 weight blocks in one window.
pub(crate) const WINDOW_MATS: u32 = (WINDOW / 64) as u32;

wgsl_struct! {
    /// The direct convolution's parameters (entry `main`).
    pub(crate) struct Params {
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

wgsl_struct! {
    /// The batched GEMM's parameters (the `gemm_x4` / `gemm_x8` entries).
    pub(crate) struct GemmParams {
        /// input channel groups, output channel groups, transformed taps, 0
        dims: [u32; 4],
        /// taps in this weight window, first tap of the window, first output group, 0
        win: [u32; 4],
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

wgsl_consts! { WINO_CONSTS:
    VW: u32 = variant::VW,
    VH: u32 = variant::VH,
}

fn interface() -> Interface {
    Interface::of::<Params>().and::<GemmParams>().constants(CONSTS).constants(WINO_CONSTS)
}

/// The convolution kernel, rendered from `shaders/conv.wgsl.in` by the build script.
pub static SHADER: Shader = Shader { name: "conv", source: include_str!(concat!(env!("OUT_DIR"), "/conv.wgsl")), interface };
