//! conv2d and conv3d, with fused bias (folded batch-norm), residual add and ReLU: the
//! network's convolutions, on one of two algorithms. CPU reference: `reference::conv`.
//!
//! The files, bottom up:
//! * `kernel.rs`: the convolution shader's interface (`shaders/conv.wgsl.in`, rendered by the
//!   build script with its register tile `tile.rs`): the direct kernel and the Winograd GEMM;
//! * `variant.rs`: the Winograd algorithms and their weight transform (`winograd_mats.rs`);
//! * `slabs.rs`: the buffers the Winograd layers of a network share;
//! * `choose.rs`: which algorithm a layer runs ([`Winograd`], [`Role`], [`choose`]);
//! * `weights.rs`: [`GpuConvWeights`], packed for the chosen algorithm;
//! * `direct.rs`, `winograd.rs`: the two algorithms' dispatches;
//! * this file: the op, [`conv`], which runs whichever the weights are packed for.
//!
//! conv2d is conv3d with D = 1 and a 1-deep kernel, so both run the same WGSL: one pipeline
//! (per output tile width) for every direct convolution of the network, hence one shader
//! compile.

pub mod choose;
pub mod direct;
pub mod kernel;
pub mod slabs;
pub mod variant;
pub mod weights;
pub mod winograd;

use crate::error::{Error, Result};
use crate::gpu::kernel::Op;
use crate::gpu::tensor::{Shape, Tensor, View};
use crate::gpu::Gpu;
use crate::ops::check::{conv_weights, poisoned, seeded, upload, Check};
use crate::ops::node::{CpuArgs, DeviceLayers, GpuArgs, GraphOp, PackArgs, ScratchArgs};
use crate::ops::node::OpDecl;
use crate::reference;
use direct::{check_shapes, encode_conv, scratch_for, scratch_shape, Placement, ResidualAt};

pub use crate::spec::conv::{ConvSpec, ConvWeights};
pub use choose::{choose, Role, Winograd};
pub use slabs::Slabs;
pub use variant::Variant;
pub use weights::GpuConvWeights;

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
            if let Some(why) = choose::unsupported_spec(spec, v) {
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

/// A convolution of the network (+ folded batch-norm, + residual, + ReLU): inputs `[x]` or
/// `[x, residual]` (the residual added before the ReLU), output `[y]`.
#[derive(Clone, Debug)]
pub struct Conv {
    /// The layer whose weights it reads.
    pub layer: String,
    pub spec: ConvSpec,
    /// Where it sits in the network, for the choice of algorithm ([`choose`]).
    pub role: Role,
}

impl GraphOp for Conv {
    fn pack(&self, at: &PackArgs<'_>, layers: &mut DeviceLayers) -> Result<()> {
        if !layers.contains(&self.layer) {
            let w = GpuConvWeights::for_spec(at.gpu, at.host.conv(&self.layer)?, &self.spec, self.role, at.policy, at.slabs)?;
            layers.insert(&self.layer, w);
        }
        Ok(())
    }

    fn scratch(&self, at: &ScratchArgs<'_>) -> Result<Vec<Shape>> {
        Ok(scratch_shape(at.layers.get::<GpuConvWeights>(&self.layer)?, at.output).into_iter().collect())
    }

    fn record(&self, at: &GpuArgs<'_>) -> Result<Op> {
        let w = at.layers.get(&self.layer)?;
        conv(at.gpu, at.input(0)?, at.output(0)?, w, &self.spec, at.optional_input(1)?, at.scratch.first().copied())
    }

    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>> {
        let w = at.layers.conv(&self.layer)?;
        Ok(vec![reference::conv::conv(at.values(0)?, at.shape(0)?, w, &self.spec, at.optional(1)).0])
    }
}

/// Both algorithms as the network runs them: the direct kernel's two tiles, the network's main
/// one (4 output groups an invocation) and the heads' narrow one (one group, 3-tap rows
/// sharing a texel window), on 3 x 9 x 11 (x tiles of 8 and rows of 8 both partial); and both
/// Winograd GEMM tiles, F(2x2, 3x3) (4 positions a lane) and F(2x4x4, 3x3x3) (8), 16 -> 16
/// channels with bias and ReLU, partial tiles on every axis.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let mut v = Vec::new();
    // 8 -> 16 channels, 3x3x3, bias, residual and ReLU
    {
        let s = Shape::new(8, 3, 9, 11);
        let cw = conv_weights(1, 8, 16, [3, 3, 3]);
        let spec = ConvSpec::d3(3, 1, 1, true);
        let so = spec.out_shape(s, 16, cw.k)?;
        let x = seeded(2, s.numel());
        let res = seeded(3, so.numel());
        let (want, _) = reference::conv::conv(&x, s, &cw, &spec, Some(&res));
        let (tx, tr) = (upload(gpu, s, &x, "x")?, upload(gpu, so, &res, "residual")?);
        let out = poisoned(gpu, so, "y")?;
        let w = GpuConvWeights::new(gpu, &cw)?;
        let op = conv(gpu, (&tx).into(), (&out).into(), &w, &spec, Some((&tr).into()), None)?;
        v.push(Check::new("conv3d 8->16 3x3x3 +residual relu", op, out, want, vec![tx, tr]));
    }
    // the Winograd tiles the network uses: F(2x2) and F(4x4) (the GEMM at 4 positions a lane)
    // and F(2x4x4) (8)
    for (variant, s, k, spec) in [
        (Variant::F2x2, Shape::map(16, 9, 13), [1, 3, 3], ConvSpec::d2(3, 1, 1, true)),
        (Variant::F4x4, Shape::map(16, 9, 13), [1, 3, 3], ConvSpec::d2(3, 1, 1, true)),
        (Variant::F2x4x4, Shape::new(16, 3, 7, 9), [3, 3, 3], ConvSpec::d3(3, 1, 1, true)),
    ] {
        let cw = conv_weights(15, 16, 16, k);
        let so = spec.out_shape(s, 16, cw.k)?;
        let x = seeded(16, s.numel());
        let (want, _) = reference::conv::conv(&x, s, &cw, &spec, None);
        let tx = upload(gpu, s, &x, "x")?;
        let out = poisoned(gpu, so, "y")?;
        let slabs = std::sync::Arc::new(Slabs::with_sizes(gpu, 6 << 20, 6 << 20)?);
        let w = GpuConvWeights::winograd(gpu, &cw, &spec, variant, &slabs)?;
        let op = conv(gpu, (&tx).into(), (&out).into(), &w, &spec, None, None)?;
        let name = match variant {
            Variant::F2x2 => "conv2d 16->16 3x3 winograd F(2x2)",
            Variant::F4x4 => "conv2d 16->16 3x3 winograd F(4x4)",
            _ => "conv3d 16->16 3x3x3 winograd F(2x4x4)",
        };
        v.push(Check::new(name, op, out, want, vec![tx]));
    }
    // 8 -> 2 channels, dilation 1, no ReLU
    {
        let s = Shape::new(8, 3, 9, 11);
        let cw = conv_weights(4, 8, 2, [3, 3, 3]);
        let spec = ConvSpec::d3(3, 1, 1, false);
        let so = spec.out_shape(s, 2, cw.k)?;
        let x = seeded(5, s.numel());
        let (want, _) = reference::conv::conv(&x, s, &cw, &spec, None);
        let tx = upload(gpu, s, &x, "x")?;
        let out = poisoned(gpu, so, "y")?;
        let w = GpuConvWeights::new(gpu, &cw)?;
        let op = conv(gpu, (&tx).into(), (&out).into(), &w, &spec, None, None)?;
        v.push(Check::new("conv3d 8->2 3x3x3 (narrow tile)", op, out, want, vec![tx]));
    }
    Ok(v)
}

/// The convolution's declaration: its two shaders (the direct kernel and the Winograd GEMM in
/// one, the Winograd transforms) and its self-check runs.
pub static DECL: OpDecl = OpDecl { name: "conv", shaders: &[&kernel::SHADER, &winograd::SHADER], checks };
