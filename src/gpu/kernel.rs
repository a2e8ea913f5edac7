//! The recorded form of an op.
//!
//! Every op constructor in [`crate::ops`] (and the fusion kernels) returns an [`Op`]: the
//! pipelines, bind groups and workgroup counts of its dispatches, built once. Encoding an op
//! into a compute pass is then only `set_pipeline` / `set_bind_group` /
//! `dispatch_workgroups`, so a graph built once per input size runs with no allocation.

use std::sync::Arc;

use crate::error::Result;
use crate::gpu::device::Gpu;
use crate::gpu::pipeline::Pipeline;
use crate::gpu::tensor::Tensor;

/// One recorded dispatch.
pub struct Dispatch {
    pub pipeline: Arc<Pipeline>,
    pub bind_group: wgpu::BindGroup,
    pub workgroups: [u32; 3],
}

impl Dispatch {
    /// Encodes the dispatch; one of zero workgroups (a no-op) sets nothing.
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        if self.workgroups.iter().all(|&n| n > 0) {
            pass.set_pipeline(&self.pipeline.compute);
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.dispatch_workgroups(self.workgroups[0], self.workgroups[1], self.workgroups[2]);
        }
    }
}

/// One recorded dispatch whose workgroup counts an earlier kernel of the same submission
/// writes: three u32 at `offset` in `args` (a buffer with `INDIRECT` usage). How a kernel runs
/// over a number of items only the device knows (the fusion volume's blocks of a frame).
pub struct IndirectDispatch {
    pub pipeline: Arc<Pipeline>,
    pub bind_group: wgpu::BindGroup,
    pub args: wgpu::Buffer,
    pub offset: u64,
}

impl IndirectDispatch {
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.set_pipeline(&self.pipeline.compute);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.dispatch_workgroups_indirect(&self.args, self.offset);
    }
}

/// A recorded op: one or more dispatches, ready to encode any number of times.
pub struct Op {
    /// Human name (the layer's name in a graph).
    pub name: String,
    /// Kernel kind ("conv", "cost_volume", ...).
    pub kind: &'static str,
    pub dispatches: Vec<Dispatch>,
    /// Multiply-accumulates of useful work (padding and tile waste not counted).
    pub macs: u64,
    /// Tensors the op owns (scratch space); kept alive with it.
    pub owned: Vec<Tensor>,
}

impl Op {
    /// An op of one dispatch that does no multiply-accumulates and owns nothing.
    pub fn single(name: impl Into<String>, kind: &'static str, d: Dispatch) -> Op {
        Op { name: name.into(), kind, dispatches: vec![d], macs: 0, owned: Vec::new() }
    }

    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        for d in &self.dispatches {
            d.encode(pass);
        }
    }

    pub fn with_name(mut self, name: impl Into<String>) -> Op {
        self.name = name.into();
        self
    }
}

/// Encodes `ops` in order into one compute pass, submits and waits.
pub fn run(gpu: &Gpu, ops: &[&Op]) -> Result<()> {
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        for op in ops {
            op.encode(&mut pass);
        }
    }
    gpu.queue.submit([enc.finish()]);
    gpu.wait()
}

/// Workgroups needed to cover `n` items with groups of `per`.
pub fn groups(n: u32, per: u32) -> u32 {
    n.div_ceil(per)
}
