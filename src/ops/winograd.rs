//! Winograd convolution (Lavin & Gray 2016) of the 3x3x3 and 3x3 stride-1 convolutions:
//! F(2x4x4, 3x3x3) does 144 multiplies for 32 outputs (864 direct), F(2x2x2, 3x3x3) 64 for 8
//! (216), F(4x4x4, 3x3x3) 216 for 64 (1728), F(4x4, 3x3) 36 for 16 (144), F(2x2, 3x3) 16 for 4
//! (36). Which one a layer runs: [`choose`]. CPU reference: `reference::conv` (the same
//! convolution; the tests compare the two).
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
use crate::ops::conv::{ConvSpec, ConvWeights, GpuConvWeights, CONSTS, WINDOW, WINDOW_MATS};
use crate::{wgsl_consts, wgsl_struct};
use std::sync::Arc;

#[allow(dead_code)]
mod mats {
    include!("winograd_mats.rs");
}
use mats::VARIANTS;

/// The Winograd algorithms the engine has: F(m x m (x m), 3 x 3 (x 3)) for m = 2, 4, and
/// F(2x4x4, 3x3x3) (F(2, 3) along the depth, F(4, 3) along the height and width).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variant {
    /// F(2x2x2, 3x3x3), for 3x3x3 convolutions.
    F2x2x2,
    /// F(2x2, 3x3), for 3x3 convolutions.
    F2x2,
    /// F(4x4, 3x3), for 3x3 convolutions.
    F4x4,
    /// F(4x4x4, 3x3x3), for 3x3x3 convolutions.
    F4x4x4,
    /// F(2x4x4, 3x3x3), for 3x3x3 convolutions: 144 multiplies for 32 outputs (F(2x2x2): 256).
    F2x4x4,
}

impl Variant {
    pub const ALL: [Variant; 5] = [Variant::F2x2x2, Variant::F2x4x4, Variant::F4x4x4, Variant::F2x2, Variant::F4x4];

    /// Its index in `mats::VARIANTS`.
    fn index(self) -> usize {
        match self {
            Variant::F2x2x2 => 0,
            Variant::F2x2 => 1,
            Variant::F4x4 => 2,
            Variant::F4x4x4 => 3,
            Variant::F2x4x4 => 4,
        }
    }

    fn axes(self) -> [mats::Axis; 3] {
        self.tile().map(mats::axis)
    }

    /// The kernel size (KD, KH, KW) it computes.
    pub fn kernel(self) -> [u32; 3] {
        self.tile().map(|m| if m == 1 { 1 } else { 3 })
    }

    /// Outputs per tile along (D, H, W).
    pub fn tile(self) -> [u32; 3] {
        VARIANTS[self.index()].2
    }

    /// Transformed taps: multiplies per tile and channel pair.
    pub fn taps(self) -> u32 {
        self.tile().iter().map(|&m| if m == 1 { 1 } else { m + 2 }).product()
    }

    /// The kind of a convolution op that runs it (`Op::kind`; `bench --per-layer` prints it).
    pub fn kind(self) -> &'static str {
        match self {
            Variant::F2x2x2 => "conv F(2x2x2)",
            Variant::F2x2 => "conv F(2x2)",
            Variant::F4x4 => "conv F(4x4)",
            Variant::F4x4x4 => "conv F(4x4x4)",
            Variant::F2x4x4 => "conv F(2x4x4)",
        }
    }

    /// The entry points of its input and output transforms.
    fn entries(self) -> (&'static str, &'static str) {
        let (input, output, _) = VARIANTS[self.index()];
        (input, output)
    }
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [d, h, w] = self.tile();
        if d == 1 {
            write!(f, "F({h}x{w},3x3)")
        } else {
            write!(f, "F({d}x{h}x{w},3x3x3)")
        }
    }
}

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

wgsl_struct! {
    /// The batched GEMM's parameters (the `gemm_x4` / `gemm_x8` entries of shaders/conv.wgsl.in).
    pub(crate) struct GemmParams {
        /// input channel groups, output channel groups, transformed taps, 0
        dims: [u32; 4],
        /// taps in this weight window, first tap of the window, first output group, 0
        win: [u32; 4],
    }
}

wgsl_consts! { WINO_CONSTS:
    VW: u32 = mats::VW,
    VH: u32 = mats::VH,
}

fn interface() -> Interface {
    Interface::of::<WinoParams>().constants(CONSTS).constants(WINO_CONSTS)
}

/// The transforms, rendered from `shaders/winograd.wgsl.in` by the build script.
pub static SHADER: Shader = Shader { name: "winograd", source: include_str!(concat!(env!("OUT_DIR"), "/winograd.wgsl")), interface };

/// Most output channel groups (the bias window: 64 vec4).
const MAX_COUT4: u32 = 64;
const BIAS_BYTES: u64 = 64 * 16;
/// Positions of one block of a slab.
const BLOCK: u32 = mats::VW * mats::VH;

/// The two storage buffers a Winograd convolution works in, one slab of tiles at a time: the
/// transformed input V and the GEMM's result M, `array<vec4<f32>>` each, laid out in blocks of
/// VW x VH positions (see shaders/winograd.wgsl.in). Storage buffers, not textures: on lavapipe
/// a store to an rgba32float storage texture costs about twice a storage-buffer store, and the
/// transforms store as many values as the GEMM multiplies per channel pair. Every Winograd
/// layer of a network shares one pair (its dispatches run one after the other).
pub struct Slabs {
    v: wgpu::Buffer,
    m: wgpu::Buffer,
}

/// Bytes of one block of tiles of `groups` channel groups at `taps` transformed taps in V or M.
const fn block_bytes(groups: u64, taps: u64) -> u64 {
    groups * taps * BLOCK as u64 * 16
}

/// The default sizes, sized to the network's layers (54 + 27 MiB): V holds two blocks of the
/// 96 -> 32 F(2x4x4) layers (rows 44, 52, 60; 144 taps) and so also two of row 34 (704 -> 128)
/// at F(2x2) and one at F(4x4); M holds three blocks of a 32 -> 32 F(2x4x4) layer, the most
/// common. Where input and output channels are equal, M bounds a slab; V bounds it on the
/// 96 -> 32 and 704 -> 128 layers. Sized so (64 + 32 MiB before), the network's peak device
/// memory at 960x540 refined stays under 1.0 GB with F(4x4)'s larger weights on rows 23-28.
const V_BYTES: u64 = 2 * block_bytes(96 / 4, 144);
const M_BYTES: u64 = 3 * block_bytes(32 / 4, 144);

impl Slabs {
    /// The default pair (81 MiB; less where the device binds less).
    pub fn new(gpu: &Gpu) -> Result<Slabs> {
        let max = gpu.limits.max_storage_buffer_binding_size;
        Slabs::with_sizes(gpu, V_BYTES.min(max), M_BYTES.min(max))
    }

    /// A pair of the given byte sizes (tests use small ones to cut volumes into many slabs).
    pub fn with_sizes(gpu: &Gpu, v_bytes: u64, m_bytes: u64) -> Result<Slabs> {
        let max = gpu.limits.max_storage_buffer_binding_size;
        if v_bytes > max || m_bytes > max || v_bytes < 16 || m_bytes < 16 {
            return Err(Error::InvalidArgument(format!("Winograd slabs of {v_bytes} / {m_bytes} bytes (the device binds at most {max})")));
        }
        let buffer = |size: u64, label| {
            gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: size & !15, usage: wgpu::BufferUsages::STORAGE, mapped_at_creation: false })
        };
        Ok(Slabs { v: buffer(v_bytes, "winograd V"), m: buffer(m_bytes, "winograd M") })
    }

    pub fn bytes(&self) -> u64 {
        self.v.size() + self.m.size()
    }

    pub fn largest_buffer(&self) -> u64 {
        self.v.size().max(self.m.size())
    }

    /// Blocks of tiles one slab holds for `cin4` -> `cout4` channel groups at `taps` taps.
    fn blocks(&self, cin4: u32, cout4: u32, taps: u32) -> u32 {
        let per_block = |groups: u32| block_bytes(groups as u64, taps as u64);
        (self.v.size() / per_block(cin4)).min(self.m.size() / per_block(cout4)).min(u32::MAX as u64) as u32
    }
}

/// Why `variant` cannot compute `cw` with `spec` in `slabs`, if it cannot.
pub fn unsupported(cw: &ConvWeights, spec: &ConvSpec, variant: Variant, slabs: &Slabs) -> Option<String> {
    let (cin4, cout4) = (cw.cin.div_ceil(4), cw.cout.div_ceil(4));
    if cw.k != variant.kernel() {
        return Some(format!("kernel {:?}, {variant} computes {:?}", cw.k, variant.kernel()));
    }
    if let Some(why) = unsupported_spec(spec, variant) {
        return Some(why);
    }
    if cout4 > MAX_COUT4 {
        return Some(format!("{} output channels (at most {})", cw.cout, 4 * MAX_COUT4));
    }
    if cin4 * gemm_oc4(cout4) > WINDOW_MATS {
        return Some(format!("{} input channels: one tap's weights exceed a 64 KiB window", cw.cin));
    }
    if slabs.blocks(cin4, cout4, variant.taps()) == 0 {
        return Some(format!("{} -> {} channels x {} taps: one block of tiles exceeds the slab buffers", cw.cin, cw.cout, variant.taps()));
    }
    None
}

/// Why `variant` cannot run a convolution of geometry `spec`, if it cannot.
pub fn unsupported_spec(spec: &ConvSpec, variant: Variant) -> Option<String> {
    if spec.stride != [1; 3] {
        return Some(format!("stride {:?} (Winograd here is stride 1 only)", spec.stride));
    }
    if variant.kernel()[0] == 1 && (spec.dilation[0] != 1 || spec.pad[0] != 0) {
        return Some("a 2D variant with depth dilation or padding".into());
    }
    None
}

/// The GEMM's output groups per invocation, as the direct kernel picks them.
fn gemm_oc4(cout4: u32) -> u32 {
    [4, 2, 1].into_iter().find(|&t| t <= crate::ops::conv::MAX_OC4 && t <= cout4).unwrap_or(1)
}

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

/// Where in the network a convolution sits, as far as its float error matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Before the disparity regression: its error reaches the soft-argmax over the cost
    /// volume, which amplifies it (feature extraction, pooling, cost filtering).
    BeforeRegression,
    /// The feature extractor's 128-channel residual blocks (rows 23-28): before the
    /// regression too, but F(4x4)'s error there keeps every output within its bounds, where
    /// on the 32- and 64-channel stages or on the pooling's convolutions it does not
    /// (measured layer group by layer group: docs/performance.md).
    Features128,
    /// After it (the refinement network): its error adds to the outputs directly.
    AfterRegression,
}

/// The algorithm the engine runs a convolution with: a Winograd variant where one applies and
/// pays (measured on lavapipe: docs/performance.md), else None (the direct kernel).
///
/// By default, before the disparity regression, F(2x4x4, 3x3x3) for the 3x3x3 convolutions and
/// F(2x2, 3x3) for the 3x3 ones, except the 128-channel feature blocks; there and after the
/// regression (the refinement network), F(4x4, 3x3). These keep the network's outputs within
/// the bounds it is tested to against PyTorch and against the CPU reference graph: the larger
/// float error of F(4, 3) is benign along two axes of the cost filtering, on the 128-channel
/// feature blocks and after the regression, but not on the rest of the 2D layers the cost
/// volume is built from (docs/performance.md has the measurements). `DRNET_WINOGRAD=off` runs
/// every layer with the direct kernel, `f2` every layer with F(2), `f4` every layer with F(4)
/// (faster, and over those bounds on the random-weight golden networks: docs/usage.md).
pub fn choose(cw: &ConvWeights, spec: &ConvSpec, slabs: &Slabs, role: Role) -> Option<Variant> {
    // tiny channel counts: the transforms' loads and stores outweigh the multiplies saved
    if cw.cin < 16 || cw.cout < 16 {
        return None;
    }
    use Variant::*;
    let mode = std::env::var("DRNET_WINOGRAD").unwrap_or_default();
    // anything else is the default
    let mode = ["off", "f2", "f4"].into_iter().find(|&m| m == mode).unwrap_or("");
    let candidates: &[Variant] = match (cw.k, mode, role) {
        (_, "off", _) => &[],
        ([3, 3, 3], "f2", _) => &[F2x2x2],
        ([3, 3, 3], "f4", _) => &[F4x4x4, F2x2x2],
        ([3, 3, 3], _, _) => &[F2x4x4, F2x2x2],
        ([1, 3, 3], "f2", _) | ([1, 3, 3], "", Role::BeforeRegression) => &[F2x2],
        ([1, 3, 3], _, _) => &[F4x4, F2x2],
        _ => &[],
    };
    candidates.iter().copied().find(|&v| unsupported(cw, spec, v, slabs).is_none())
}

/// The weights transformed for `variant`, U[xi][o][i] = (G g GT)[xi], in f64.
fn transform(cw: &ConvWeights, variant: Variant) -> Vec<f64> {
    let [az, ay, ax] = &variant.axes();
    let k = cw.k;
    let taps = variant.taps() as usize;
    let (cout, cin) = (cw.cout as usize, cw.cin as usize);
    let mut u = vec![0.0f64; taps * cout * cin];
    for o in 0..cout {
        for i in 0..cin {
            for c in 0..az.alpha() as usize {
                for b in 0..ay.alpha() as usize {
                    for a in 0..ax.alpha() as usize {
                        let mut s = 0.0;
                        for kz in 0..k[0] as usize {
                            for ky in 0..k[1] as usize {
                                for kx in 0..k[2] as usize {
                                    let tap = ((kz * k[1] as usize + ky) * k[2] as usize + kx) as u32;
                                    s += az.g[c][kz] * ay.g[b][ky] * ax.g[a][kx] * cw.w(o as u32, i as u32, tap) as f64;
                                }
                            }
                        }
                        let xi = (c * ay.alpha() as usize + b) * ax.alpha() as usize + a;
                        u[(xi * cout + o) * cin + i] = s;
                    }
                }
            }
        }
    }
    u
}

/// Transformed taps per weight window for `cin4` input groups at `oc4` output groups.
fn taps_per_window(variant: Variant, cin4: u32, oc4: u32) -> u32 {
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
    let p_gemm = gpu.pipeline(&crate::ops::conv::SHADER, defines, entry, &[("OC4", w.oc4 as f64)])?;
    let mut flags = 0;
    if spec.relu {
        flags |= crate::ops::conv::F_RELU;
    }
    if residual.is_some() {
        flags |= crate::ops::conv::F_RESIDUAL;
    }
    if !w.bias.is_empty() {
        flags |= crate::ops::conv::F_BIAS;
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
        dispatches.push(Dispatch { pipeline: p_in.clone(), bind_group, workgroups: [1, mats::VH, nblk * cin4] });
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
        dispatches.push(Dispatch { pipeline: p_out.clone(), bind_group, workgroups: [1, mats::VH, nblk * cout4] });
        p0 += slab;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// F(m, 3) in one dimension equals the direct 3-tap correlation (Lavin & Gray's F(4, 3)
    /// points too).
    #[test]
    fn one_dimensional_transforms_are_exact() {
        for axis in [mats::axis(2), mats::axis(4), mats::toom_cook(4, &[0.0, 1.0, -1.0, 2.0, -2.0])] {
            let (m, alpha) = (axis.m as usize, axis.alpha() as usize);
            let d: Vec<f64> = (0..alpha).map(|i| (i as f64 * 0.7 - 1.3).sin()).collect();
            let g = [0.3, -1.1, 0.45];
            let gg: Vec<f64> = (0..alpha).map(|r| (0..3).map(|k| axis.g[r][k] * g[k]).sum()).collect();
            let bd: Vec<f64> = (0..alpha).map(|r| (0..alpha).map(|k| axis.bt[r][k] * d[k]).sum()).collect();
            for i in 0..m {
                let y: f64 = (0..alpha).map(|r| axis.at[i][r] * gg[r] * bd[r]).sum();
                let want: f64 = (0..3).map(|k| g[k] * d[i + k]).sum();
                assert!((y - want).abs() < 1e-12, "F({m},3) output {i}: {y} vs {want}");
            }
        }
    }
}
