//! Rows 36-37 fused: the first cost-filtering convolution (3x3x3, stride 1, padding 1, folded
//! batch norm, ReLU) of the cost volume by subtraction ([`crate::ops::cost_volume`]), computed
//! from 2D convolutions of the two feature maps without building the volume.
//! Kernel: `shaders/cost_conv.wgsl`; CPU reference: `reference::cost_volume` then
//! `reference::conv` (the definition; the tests compare the two).
//!
//! The volume's first half at plane d' is fL(x') - fR(x' - d') (0 where x' < d'), its second
//! half fR(x') - fL(x' + d') (0 where x' + d' >= W). With W1, W2 the weights on the two halves,
//! an output voxel (d, y, x) away from the volume's borders and from those masks' edges is
//!
//! ```text
//! out = bias + PA(y, x) - Q(y, x - d) + RB(y, x) - S(y, x + d)
//! PA = conv3x3(fL, sum_kd W1[kd])     RB = conv3x3(fR, sum_kd W2[kd])
//! Q(y, u) = sum W1[kd, ky, kx] fR(y + ky - 1, u + kx - kd)      (a 3x5 convolution of fR)
//! S(y, v) = sum W2[kd, ky, kx] fL(y + ky - 1, v + kx + kd - 2)  (a 3x5 convolution of fL)
//! ```
//!
//! because at tap (kd, kx) the shifted operand fR(x' - d') is fR at column (x - d) + kx - kd,
//! which depends on x - d alone (and fL(x' + d') on x + d alone). Near the planes 0 and P - 1, the columns 0 and W - 1 and the
//! masks' edges (|x - d| and |x + d - W| within 2: about 8 % of the voxels at the network's
//! size) the kernel sums tap by tap from 3x1 maps per (kd, kx) instead, so the result is the
//! convolution of the volume exactly, everywhere, with float sums in another order.
//!
//! At 960x544, maxdisp 192 this does 5.2 GMac of 2D convolutions where the 3D convolution
//! does 86.6 GMac, and the 401 MB volume is never stored.

use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::tensor::{check_not_in_place, check_output, Shape, Tensor, View};
use crate::gpu::Gpu;
use crate::ops::check::{conv_weights, poisoned, seeded, upload, Check};
use crate::ops::conv::direct::check_scratch;
use crate::ops::conv::{conv, ConvSpec, ConvWeights, GpuConvWeights, Role, Slabs, Winograd};
use crate::ops::node::{CpuArgs, DeviceLayer, DeviceLayers, GpuArgs, GraphOp, PackArgs, ScratchArgs};
use crate::ops::node::OpDecl;
use crate::reference;
use crate::gpu::shader::wgsl_struct;
use std::sync::Arc;

wgsl_struct! {
    struct Params {
        /// W, H, planes P, output channel groups G
        size: [u32; 4],
        /// first layer of the fL maps' slice, output group offset, ReLU?, 0
        io: [u32; 4],
        /// first layer of the fR maps' slice, 0, 0, 0
        rb: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>()
}

/// `shaders/cost_conv.wgsl`.
pub static SHADER: Shader = Shader { name: "cost_conv", source: include_str!("../../shaders/cost_conv.wgsl"), interface };

/// Maps the kernel reads per view, `cout` channels each: PA, S and the tap maps A1, B2 from
/// fL; RB, Q, A2, B1 from fR.
const MAPS: u32 = 20;

/// The derived 2D convolutions of one row-37 layer, packed for the GPU.
pub struct GpuCostConvWeights {
    /// Channels of one feature map (C; the volume has 2C).
    pub c: u32,
    pub cout: u32,
    pub relu: bool,
    /// PA (from fL), RB (fR), Q (fR), S (fL): see the module docs.
    pa: GpuConvWeights,
    rb: GpuConvWeights,
    q: GpuConvWeights,
    s: GpuConvWeights,
    /// The tap maps of both views (the same weights: A1 | B2 on fL, A2 | B1 on fR).
    taps: GpuConvWeights,
    /// The bias (256 values, zeros past cout, all zeros for weights without one).
    bias: wgpu::Buffer,
}

/// The 2D weights (cout x c x 1 x kh x kw) whose entry (o, i, ky, t) sums `w` over the
/// (kd, kx) that `col(kd, kx)` sends to column t (None: not taken), input channel `i0 + i`.
fn derived(cw: &ConvWeights, c: u32, i0: u32, kw: u32, col: impl Fn(u32, u32) -> Option<u32>) -> ConvWeights {
    let mut sum = vec![0.0f64; (cw.cout * c * 3 * kw) as usize];
    for o in 0..cw.cout {
        for i in 0..c {
            for kd in 0..3 {
                for ky in 0..3 {
                    for kx in 0..3 {
                        if let Some(t) = col(kd, kx) {
                            sum[(((o * c + i) * 3 + ky) * kw + t) as usize] += cw.w(o, i0 + i, (kd * 3 + ky) * 3 + kx) as f64;
                        }
                    }
                }
            }
        }
    }
    ConvWeights { cout: cw.cout, cin: c, k: [1, 3, kw], weight: sum.into_iter().map(|v| v as f32).collect(), bias: None }
}

/// The 3x1 tap maps of two weight halves stacked: output channel (f * 9 + kd * 3 + kx) * cout
/// + o is W_f[o, i, kd, ky, kx] over ky, with W_f the half of input channels `halves[f]`.
fn tap_maps(cw: &ConvWeights, c: u32, halves: [u32; 2]) -> ConvWeights {
    let cout = cw.cout;
    let mut weight = Vec::with_capacity((18 * cout * c * 3) as usize);
    for i0 in halves {
        for k in 0..9 {
            let (kd, kx) = (k / 3, k % 3);
            for o in 0..cout {
                for i in 0..c {
                    for ky in 0..3 {
                        weight.push(cw.w(o, i0 + i, (kd * 3 + ky) * 3 + kx));
                    }
                }
            }
        }
    }
    ConvWeights { cout: 18 * cout, cin: c, k: [1, 3, 1], weight, bias: None }
}

/// The geometry of the derived convolutions: "same" height, width preserved, kernel width `kw`.
fn spec(kw: u32) -> ConvSpec {
    ConvSpec { stride: [1; 3], pad: [0, 1, kw / 2], dilation: [1; 3], relu: false }
}

impl GpuCostConvWeights {
    /// `cw` (cout x 2C x 3 x 3 x 3, folded bias) split into the derived 2D convolutions; the
    /// 3x3 ones run as Winograd convolutions in `slabs` where `policy` picks that.
    pub fn new(gpu: &Gpu, cw: &ConvWeights, relu: bool, policy: Winograd, slabs: &Arc<Slabs>) -> Result<GpuCostConvWeights> {
        cw.check()?;
        if cw.k != [3, 3, 3] || !cw.cin.is_multiple_of(2) || !cw.cout.is_multiple_of(4) || cw.cout > 256 {
            return Err(Error::InvalidArgument(format!(
                "cost_conv: needs 3x3x3 weights on 2C channels with cout a multiple of 4 up to 256, got {}x{}x{:?}",
                cw.cout, cw.cin, cw.k
            )));
        }
        let c = cw.cin / 2;
        let pack3 = |w: &ConvWeights| GpuConvWeights::for_spec(gpu, w, &spec(3), Role::BeforeRegression, policy, slabs);
        let pa = pack3(&derived(cw, c, 0, 3, |_, kx| Some(kx)))?;
        let rb = pack3(&derived(cw, c, c, 3, |_, kx| Some(kx)))?;
        let q = GpuConvWeights::new(gpu, &derived(cw, c, 0, 5, |kd, kx| Some(kx + 2 - kd)))?;
        let s = GpuConvWeights::new(gpu, &derived(cw, c, c, 5, |kd, kx| Some(kx + kd)))?;
        let taps = GpuConvWeights::new(gpu, &tap_maps(cw, c, [0, c]))?;
        let mut b = cw.bias.clone().unwrap_or_default();
        b.resize(256, 0.0);
        let bias = gpu.uniform(&<[f32; 256]>::try_from(b.as_slice()).expect("256 values"), "cost_conv bias");
        Ok(GpuCostConvWeights { c, cout: cw.cout, relu, pa, rb, q, s, taps, bias })
    }

    /// Whether some of its convolutions run in the Winograd slabs.
    pub fn uses_slabs(&self) -> bool {
        self.parts().iter().any(|w| w.winograd.is_some())
    }

    fn parts(&self) -> [&GpuConvWeights; 5] {
        [&self.pa, &self.rb, &self.q, &self.s, &self.taps]
    }

    pub fn bytes(&self) -> u64 {
        self.parts().iter().map(|w| w.bytes()).sum::<u64>() + self.bias.size()
    }

    pub fn largest_buffer(&self) -> u64 {
        self.parts().iter().map(|w| w.bytes()).max().unwrap_or(0)
    }
}

impl DeviceLayer for GpuCostConvWeights {
    fn bytes(&self) -> u64 {
        GpuCostConvWeights::bytes(self)
    }

    fn largest_buffer(&self) -> u64 {
        GpuCostConvWeights::largest_buffer(self)
    }

    fn uses_slabs(&self) -> bool {
        GpuCostConvWeights::uses_slabs(self)
    }
}

/// The scratch tensors the op needs for `features` of shape C x H x W: the maps made from fL
/// and those made from fR, in one tensor, or in two when one would be larger than
/// `max_allocation` (the device's largest allocation: a 4K pair on lavapipe). One where it fits,
/// since a second tensor of the same size class can cost a texture of its own in the plan.
pub fn scratch_shapes(w: &GpuCostConvWeights, features: Shape, max_allocation: u64) -> Vec<Shape> {
    let one = Shape::map(2 * MAPS * w.cout, features.h, features.w);
    if one.bytes() <= max_allocation {
        vec![one]
    } else {
        vec![Shape::map(MAPS * w.cout, features.h, features.w); 2]
    }
}

/// Output shape for features of `features`' shape and `planes` planes.
pub fn out_shape(w: &GpuCostConvWeights, features: Shape, planes: u32) -> Shape {
    Shape::new(w.cout, planes, features.h, features.w)
}

/// Records `output = relu?(conv3d(cost_volume(left, right), w) + bias)` for a cost volume of
/// `output.d` planes. `scratch` holds the maps: one tensor for both views' maps or two (fL's,
/// fR's), of the shapes [`scratch_shapes`] gives, to share memory between layers; or none, to
/// let the op own them.
pub fn cost_conv(gpu: &Gpu, left: View<'_>, right: View<'_>, output: View<'_>, w: &GpuCostConvWeights, scratch: &[&Tensor]) -> Result<Op> {
    let (sl, sr, so) = (left.shape(), right.shape(), output.shape());
    if sl != sr || sl.d != 1 || sl.c != w.c {
        return Err(Error::shape("cost_conv", format!("features are {sl} and {sr}; need two equal 2D maps of {} channels", w.c)));
    }
    let want = out_shape(w, sl, so.d);
    if so != want || so.d == 0 {
        return Err(Error::shape("cost_conv", format!("output is {so}, features {sl} give {want}")));
    }
    check_output("cost_conv", output)?;
    check_not_in_place("cost_conv", output.tensor, &[left.tensor, right.tensor])?;
    let n = w.cout;
    let half = Shape::map(MAPS * n, sl.h, sl.w);
    let mut owned = Vec::new();
    // the two views' maps: a tensor each, and the first map's channel in it
    let maps: [(&Tensor, u32); 2] = match scratch {
        [] => {
            for s in scratch_shapes(w, sl, gpu.memory().max_allocation) {
                owned.push(Tensor::new(gpu, s, "cost_conv maps")?);
            }
            match owned.as_slice() {
                [one] => [(one, 0), (one, MAPS * n)],
                [l, r] => [(l, 0), (r, 0)],
                _ => unreachable!("one or two map tensors"),
            }
        }
        [one] => {
            check_scratch("cost_conv", one, half.with_c(2 * MAPS * n))?;
            [(*one, 0), (*one, MAPS * n)]
        }
        [l, r] => {
            check_scratch("cost_conv", l, half)?;
            check_scratch("cost_conv", r, half)?;
            [(*l, 0), (*r, 0)]
        }
        _ => return Err(Error::InvalidArgument(format!("cost_conv: {} scratch tensors (needs 1, 2 or none)", scratch.len()))),
    };
    let mut dispatches = Vec::new();
    // (input, weights, maps texture (0: fL's, 1: fR's), first map, maps, kernel width)
    for (input, weights, tex, at, count, kw) in [
        (left, &w.pa, 0, 0, 1, 3),
        (left, &w.s, 0, 1, 1, 5),
        (left, &w.taps, 0, 2, 18, 1),
        (right, &w.rb, 1, 0, 1, 3),
        (right, &w.q, 1, 1, 1, 5),
        (right, &w.taps, 1, 2, 18, 1),
    ] {
        let (t, c0) = maps[tex];
        let op = conv(gpu, input, t.slice(c0 + at * n, count * n)?, weights, &spec(kw), None, None)?;
        if !op.owned.is_empty() {
            return Err(Error::Gpu("cost_conv: a derived convolution needs scratch (not planned for)".into()));
        }
        dispatches.extend(op.dispatches);
    }
    let defines: &[&str] = if gpu.use_subgroups() { &["SUBGROUPS"] } else { &[] };
    let pipeline = gpu.pipeline(&SHADER, defines, "main", &[])?;
    let cout4 = n / 4;
    let params = Params { size: [so.w, so.h, so.d, cout4], io: [maps[0].1 / 4, output.group, w.relu as u32, 0], rb: [maps[1].1 / 4, 0, 0, 0] };
    let ubuf = gpu.uniform(&params, "cost_conv params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("maps_l", wgpu::BindingResource::TextureView(&maps[0].0.view)),
        ("maps_r", wgpu::BindingResource::TextureView(&maps[1].0.view)),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("bias", w.bias.as_entire_binding()),
    ])?;
    dispatches.push(Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), cout4] });
    // the work counted is the 3D convolution's (as a Winograd convolution counts the direct
    // one's), so rates compare across algorithms; the derived convolutions do about 6 % of it
    let macs = n as u64 * 2 * w.c as u64 * 27 * (so.d * so.h * so.w) as u64;
    Ok(Op { name: format!("cost_conv {sl} x {} planes -> {so}", so.d), kind: "cost_conv", dispatches, macs, owned })
}

/// Rows 36-37 fused: the first 3x3x3 convolution (+ folded batch-norm, ReLU) of the cost
/// volume of `planes` planes, without the volume: inputs `[fL, fR]`, output `[row 37]`.
#[derive(Clone, Debug)]
pub struct CostConv {
    /// The layer whose weights it reads (a 3x3x3 convolution of the 2C-channel volume).
    pub layer: String,
    pub planes: u32,
}

impl GraphOp for CostConv {
    fn pack(&self, at: &PackArgs<'_>, layers: &mut DeviceLayers) -> Result<()> {
        if !layers.contains(&self.layer) {
            layers.insert(&self.layer, GpuCostConvWeights::new(at.gpu, at.host.conv(&self.layer)?, true, at.policy, at.slabs)?);
        }
        Ok(())
    }

    fn scratch(&self, at: &ScratchArgs<'_>) -> Result<Vec<Shape>> {
        let features = *at.inputs.first().ok_or_else(|| Error::Gpu("cost_conv node without inputs (graph bug)".into()))?;
        Ok(scratch_shapes(at.layers.get(&self.layer)?, features, at.max_allocation))
    }

    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        cost_conv(at.gpu, at.input(0)?, at.input(1)?, at.output(0)?, at.layers.get(&self.layer)?, &at.scratch)
    }

    /// By its definition: the volume, then the convolution.
    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        let w = at.layers.conv(&self.layer)?;
        let (volume, sv) = reference::cost_volume::cost_volume(at.values(0)?, at.values(1)?, at.shape(0)?, self.planes);
        Ok(vec![reference::conv::conv(&volume, sv, w, &ConvSpec::d3(3, 1, 1, true), None).0])
    }
}

/// 8 + 8 channels, 7 planes, the volume's borders and masks' edges overlapping at this width
/// (every path of the kernel runs).
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let s = Shape::map(8, 9, 19);
    let (fl, fr) = (seeded(12, s.numel()), seeded(13, s.numel()));
    let (volume, sv) = reference::cost_volume::cost_volume(&fl, &fr, s, 7);
    let cw = conv_weights(14, 16, 8, [3, 3, 3]);
    let (want, so) = reference::conv::conv(&volume, sv, &cw, &ConvSpec::d3(3, 1, 1, true), None);
    let (tl, tr) = (upload(gpu, s, &fl, "left")?, upload(gpu, s, &fr, "right")?);
    let out = poisoned(gpu, so, "row 37")?;
    // 8 channels: the derived convolutions run direct, the slabs stay unused
    let slabs = Arc::new(Slabs::with_sizes(gpu, 1 << 12, 1 << 12)?);
    let w = GpuCostConvWeights::new(gpu, &cw, true, Winograd::Default, &slabs)?;
    let op = cost_conv(gpu, (&tl).into(), (&tr).into(), (&out).into(), &w, &[])?;
    Ok(vec![Check::new("cost volume + conv3d 16->8 fused", op, out, want, vec![tl, tr])])
}

pub static DECL: OpDecl = OpDecl { name: "cost_conv", shaders: &[&SHADER], checks };
