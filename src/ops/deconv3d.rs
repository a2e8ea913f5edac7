//! Transposed conv3d, kernel 3, stride 2, padding 1, output_padding 1 (the cost filter's
//! "deconv": D/8 -> D/4), with the folded batch-norm, ReLU and a residual add after it fused.
//! CPU reference: `reference::conv::deconv3d`.
//!
//! Along each axis an output position `o = 2i - 1 + k` gets kernel tap k = 1 from input
//! `o / 2` when o is even, and taps k = 2 (input `(o - 1) / 2`) and k = 0 (input `(o + 1) / 2`)
//! when o is odd. So the eight output parity classes are eight ordinary stride-1
//! convolutions of the input with 1- or 2-tap kernels, and each runs as the conv kernel
//! (`shaders/conv.wgsl`) writing its class's positions `2 * grid + parity`. No work is spent
//! on the zeros a zero-insertion formulation would multiply, and the one tuned inner loop
//! serves both ops.

use crate::error::Result;
use crate::gpu::kernel::Op;
use crate::gpu::tensor::{Shape, Tensor, View};
use crate::gpu::Gpu;
use crate::ops::check::{poisoned, seeded, upload, Check};
use crate::ops::conv::direct::{check_shapes, encode_conv, scratch_for, scratch_shape, Placement, ResidualAt};
use crate::ops::conv::{ConvSpec, ConvWeights, GpuConvWeights};
use crate::ops::node::{CpuArgs, DeviceLayer, DeviceLayers, GpuArgs, GraphOp, PackArgs, ScratchArgs};
use crate::ops::node::OpDecl;
use crate::reference;
pub use crate::spec::conv::DeconvWeights;

/// Kernel taps of parity `p` along one axis, in the order the class convolution reads its
/// inputs (input offset 0, then +1): p = 0 -> [1]; p = 1 -> [2, 0].
fn taps(p: u32) -> &'static [u32] {
    if p == 0 {
        &[1]
    } else {
        &[2, 0]
    }
}

/// The eight parity-class convolutions, packed for the GPU.
pub struct GpuDeconvWeights {
    pub cin: u32,
    pub cout: u32,
    /// Class (pd, ph, pw) at index `pd * 4 + ph * 2 + pw`.
    classes: Vec<GpuConvWeights>,
}

impl GpuDeconvWeights {
    pub fn new(gpu: &Gpu, dw: &DeconvWeights) -> Result<GpuDeconvWeights> {
        dw.check()?;
        let mut classes = Vec::with_capacity(8);
        for class in 0..8u32 {
            let (pd, ph, pw) = (class >> 2, (class >> 1) & 1, class & 1);
            let (td, th, tw) = (taps(pd), taps(ph), taps(pw));
            let k = [td.len() as u32, th.len() as u32, tw.len() as u32];
            let mut weight = Vec::with_capacity((dw.cout * dw.cin * k.iter().product::<u32>()) as usize);
            for o in 0..dw.cout {
                for i in 0..dw.cin {
                    for &a in td {
                        for &b in th {
                            for &c in tw {
                                weight.push(dw.w(i, o, a, b, c));
                            }
                        }
                    }
                }
            }
            let cw = ConvWeights { cout: dw.cout, cin: dw.cin, k, weight, bias: dw.bias.clone() };
            classes.push(GpuConvWeights::new(gpu, &cw)?);
        }
        Ok(GpuDeconvWeights { cin: dw.cin, cout: dw.cout, classes })
    }

    pub fn bytes(&self) -> u64 {
        self.classes.iter().map(|c| c.bytes()).sum()
    }
}

impl DeviceLayer for GpuDeconvWeights {
    fn bytes(&self) -> u64 {
        GpuDeconvWeights::bytes(self)
    }

    fn uses_slabs(&self) -> bool {
        false
    }
}

/// Scratch a deconvolution needs (when its input channels are split into chunks).
pub fn deconv_scratch_shape(w: &GpuDeconvWeights, out: Shape) -> Option<Shape> {
    w.classes.iter().find_map(|c| scratch_shape(c, out))
}

/// Records `output = relu?(deconv3d(input) + bias) + residual?`: the residual is added after
/// the ReLU, as the network adds row 38 to a cost-filtering block's output (rows 46, 54, 62).
pub fn deconv3d(
    gpu: &Gpu,
    input: View<'_>,
    output: View<'_>,
    w: &GpuDeconvWeights,
    relu: bool,
    residual: Option<View<'_>>,
    scratch: Option<&Tensor>,
) -> Result<Op> {
    let si = input.shape();
    let so = output.shape();
    check_shapes("deconv3d", si, w.cin, so, Shape::new(w.cout, 2 * si.d, 2 * si.h, 2 * si.w), residual)?;
    let mut owned = Vec::new();
    let scratch = scratch_for(gpu, deconv_scratch_shape(w, so), scratch, &mut owned)?;
    let mut dispatches = Vec::new();
    for (class, cw) in w.classes.iter().enumerate() {
        let parity = [(class >> 2) as u32, ((class >> 1) & 1) as u32, (class & 1) as u32];
        // class grid = input positions; padding 0; odd classes read input offsets 0 and +1,
        // and the last +1 falls outside the input, where the kernel reads zero
        let spec = ConvSpec { stride: [1; 3], pad: [0; 3], dilation: [1; 3], relu };
        let at = Placement { grid: [si.d, si.h, si.w], step: [2; 3], offset: parity };
        encode_conv(gpu, input, output, cw, &spec, &at, residual.map(|r| (r, ResidualAt::AfterRelu)), scratch, &mut dispatches)?;
    }
    Ok(Op {
        name: format!("deconv3d {si} -> {so}"),
        kind: "deconv3d",
        dispatches,
        // multiply-accumulates actually needed: each input voxel meets all 27 taps once
        macs: w.cin as u64 * w.cout as u64 * 27 * (si.d * si.h * si.w) as u64,
        owned,
    })
}

/// A cost-filtering block's transposed convolution (+ folded batch-norm, ReLU): inputs `[x]`,
/// or `[x, y]` to add `y` after the ReLU; output `[up]`.
#[derive(Clone, Debug)]
pub struct Deconv {
    /// The layer whose weights it reads.
    pub layer: String,
}

impl GraphOp for Deconv {
    fn pack(&self, at: &PackArgs<'_>, layers: &mut DeviceLayers) -> Result<()> {
        if !layers.contains(&self.layer) {
            layers.insert(&self.layer, GpuDeconvWeights::new(at.gpu, at.host.deconv(&self.layer)?)?);
        }
        Ok(())
    }

    fn scratch(&self, at: &ScratchArgs<'_>) -> Result<Vec<Shape>> {
        Ok(deconv_scratch_shape(at.layers.get(&self.layer)?, at.output).into_iter().collect())
    }

    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        deconv3d(at.gpu, at.input(0)?, at.output(0)?, at.layers.get(&self.layer)?, true, at.optional_input(1)?, at.scratch.first().copied())
    }

    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        let w = at.layers.deconv(&self.layer)?;
        Ok(vec![reference::conv::deconv3d(at.values(0)?, at.shape(0)?, w, true, at.optional(1)).0])
    }
}

/// Stride 2 through the convolution kernel's eight parity classes: 8 -> 16 channels, bias and
/// ReLU, on 2 x 3 x 5.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let s = Shape::new(8, 2, 3, 5);
    let scale = 1.0 / (8.0f32 * 27.0).sqrt();
    let dw = DeconvWeights {
        cin: 8,
        cout: 16,
        weight: seeded(6, 8 * 16 * 27).into_iter().map(|v| v * scale).collect(),
        bias: Some(seeded(7, 16)),
    };
    let so = dw.out_shape(s);
    let x = seeded(8, s.numel());
    let (want, _) = reference::conv::deconv3d(&x, s, &dw, true, None);
    let tx = upload(gpu, s, &x, "x")?;
    let out = poisoned(gpu, so, "y")?;
    let w = GpuDeconvWeights::new(gpu, &dw)?;
    let op = deconv3d(gpu, (&tx).into(), (&out).into(), &w, true, None, None)?;
    Ok(vec![Check::new("deconv3d 8->16 stride 2 relu", op, out, want, vec![tx])])
}

/// The transposed convolution's declaration (it runs the convolution's shader).
pub static DECL: OpDecl = OpDecl { name: "deconv3d", shaders: &[], checks };
