//! What a node of the network graph asks of its op: the GPU executor (`model::gpu`) packs its
//! layer's weights, plans its scratch tensors and records it, the CPU executor (`model::cpu`) computes it with the CPU
//! references. Each op implements [`GraphOp`] in its own file; [`crate::ops::Kind`] (the op
//! table) lists them.

use std::any::Any;
use std::collections::BTreeMap;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::kernel::Op;
use crate::gpu::tensor::{Chans, Shape, Tensor, View};
use crate::gpu::shader::Shader;
use crate::gpu::Gpu;
use crate::ops::check::Check;
use crate::ops::conv::choose::Winograd;
use crate::ops::conv::slabs::Slabs;
use crate::spec::{ConvWeights, DeconvWeights};

/// What an op declares for the engine beyond its node type (one per op file, listed in the op
/// table, [`crate::ops::OPS`]).
pub struct OpDecl {
    /// The op's name (its file's).
    pub name: &'static str,
    /// Its shaders (none of its own: the transposed convolution runs the convolution's).
    pub shaders: &'static [&'static Shader],
    /// Its runs in the start-up self-check: seeded inputs, the CPU reference's answers.
    pub checks: fn(&Gpu) -> Result<Vec<Check>>,
}

/// A graph node's op and its parameters (which layer's weights, kernel size, ...).
pub trait GraphOp {
    /// Packs the weights of the layer the node reads for the device into `layers` (once: a
    /// layer both views read is packed by the first node that reads it). None by default.
    fn pack(&self, _at: &PackArgs<'_>, _layers: &mut DeviceLayers) -> Result<()> {
        Ok(())
    }

    /// The scratch tensors the GPU op needs beyond its inputs and outputs; the memory plan
    /// places them by lifetime like the graph's own tensors (none by default).
    fn scratch(&self, _at: &ScratchArgs<'_>) -> Result<Vec<Shape>> {
        Ok(Vec::new())
    }

    /// Records the op on the GPU.
    fn record(&self, at: &GpuArgs<'_>) -> Result<Op>;

    /// Computes its outputs (in order, each in (C, D, H, W) order) with the CPU references.
    fn reference(&self, at: &CpuArgs<'_>) -> Result<Vec<Vec<f32>>>;
}

/// The network's layers on the host (batch-norm folded), by the names the graph's nodes give.
pub trait HostLayers {
    fn conv(&self, layer: &str) -> Result<&ConvWeights>;
    fn deconv(&self, layer: &str) -> Result<&DeconvWeights>;
}

/// The error of a layer a node names and the weights lack (a graph or weight-file bug).
pub fn missing_layer(layer: &str) -> Error {
    Error::Weights(format!("layer '{layer}' has no weights loaded"))
}

/// One layer's weights packed for the device (each op's own type: [`crate::ops::conv::GpuConvWeights`], ...).
pub trait DeviceLayer: Any + Send + Sync {
    /// Device memory of the packed weights (not counting the Winograd slabs they share).
    fn bytes(&self) -> u64;
    /// The largest of its buffers.
    fn largest_buffer(&self) -> u64 {
        self.bytes()
    }
    /// Whether it runs in the network's Winograd slabs.
    fn uses_slabs(&self) -> bool;
}

/// What packing a layer needs.
pub struct PackArgs<'a> {
    pub gpu: &'a Gpu,
    pub host: &'a dyn HostLayers,
    /// The convolution algorithms the engine runs.
    pub policy: Winograd,
    /// The slab buffers every Winograd layer of the network shares.
    pub slabs: &'a Arc<Slabs>,
}

/// The network's layers on the device, by the names the graph's nodes give, and the Winograd
/// slabs they share (when any layer runs Winograd).
#[derive(Default)]
pub struct DeviceLayers {
    layers: BTreeMap<String, Box<dyn DeviceLayer>>,
    slabs: Option<Arc<Slabs>>,
}

impl DeviceLayers {
    pub fn contains(&self, layer: &str) -> bool {
        self.layers.contains_key(layer)
    }

    /// Adds a packed layer (see [`GraphOp::pack`]).
    pub fn insert(&mut self, layer: &str, packed: impl DeviceLayer) {
        self.layers.insert(layer.to_string(), Box::new(packed));
    }

    /// Keeps `slabs` when a layer runs in them, else drops them.
    pub fn keep_slabs(&mut self, slabs: Arc<Slabs>) {
        self.slabs = self.layers.values().any(|l| l.uses_slabs()).then_some(slabs);
    }

    /// Layer `layer`, packed as a `T`.
    pub fn get<T: DeviceLayer>(&self, layer: &str) -> Result<&T> {
        let l = self.layers.get(layer).ok_or_else(|| missing_layer(layer))?;
        let any: &dyn Any = l.as_ref();
        any.downcast_ref::<T>().ok_or_else(|| Error::Weights(format!("layer '{layer}' is not packed as {} (graph bug)", std::any::type_name::<T>())))
    }

    /// Device memory of the layers and of the Winograd slabs.
    pub fn bytes(&self) -> u64 {
        self.layers.values().map(|l| l.bytes()).sum::<u64>() + self.slabs.as_ref().map_or(0, |s| s.bytes())
    }

    /// The largest of these buffers.
    pub fn largest_buffer(&self) -> u64 {
        let slabs = self.slabs.as_ref().map_or(0, |s| s.largest_buffer());
        self.layers.values().map(|l| l.largest_buffer()).fold(slabs, u64::max)
    }
}

/// What the memory plan tells an op about its node.
pub struct ScratchArgs<'a> {
    pub layers: &'a DeviceLayers,
    /// The shapes of the node's input slices.
    pub inputs: Vec<Shape>,
    /// The shape of its first output slice.
    pub output: Shape,
    /// The device's largest allocation (what an op may split its scratch by).
    pub max_allocation: u64,
}

/// Channels `c0 .. c0 + c` of a tensor.
#[derive(Clone, Copy)]
pub struct Part<'a> {
    pub tensor: &'a Tensor,
    pub c0: u32,
    pub c: u32,
}

/// What the GPU executor gives an op to record it with: its node's tensors and scratch.
pub struct GpuArgs<'a> {
    pub gpu: &'a Gpu,
    pub layers: &'a DeviceLayers,
    pub inputs: Vec<Part<'a>>,
    pub outputs: Vec<Part<'a>>,
    /// The scratch tensors its [`GraphOp::scratch`] asked for, in that order.
    pub scratch: Vec<&'a Tensor>,
}

impl<'a> GpuArgs<'a> {
    /// Input `i` as a view (its channels start at a multiple of four).
    pub fn input(&self, i: usize) -> Result<View<'a>> {
        let p = self.part(&self.inputs, i, "input")?;
        p.tensor.slice(p.c0, p.c)
    }

    /// Input `i` as a channel range starting at any channel.
    pub fn chans(&self, i: usize) -> Result<Chans<'a>> {
        let p = self.part(&self.inputs, i, "input")?;
        Chans::new(p.tensor, p.c0, p.c)
    }

    /// Input `i` as a view, if the node has it (optional residuals).
    pub fn optional_input(&self, i: usize) -> Result<Option<View<'a>>> {
        if i < self.inputs.len() {
            self.input(i).map(Some)
        } else {
            Ok(None)
        }
    }

    /// Every input as a channel range.
    pub fn all_chans(&self) -> Result<Vec<Chans<'a>>> {
        (0..self.inputs.len()).map(|i| self.chans(i)).collect()
    }

    /// Output `i` as a view.
    pub fn output(&self, i: usize) -> Result<View<'a>> {
        let p = self.part(&self.outputs, i, "output")?;
        p.tensor.slice(p.c0, p.c)
    }

    fn part(&self, parts: &[Part<'a>], i: usize, what: &str) -> Result<Part<'a>> {
        parts.get(i).copied().ok_or_else(|| Error::Gpu(format!("node has no {what} {i} (graph bug)")))
    }
}

/// What the CPU executor gives an op to compute it with: its inputs' values and the shapes of
/// its outputs.
pub struct CpuArgs<'a> {
    pub layers: &'a dyn HostLayers,
    /// Each input slice's values (C, D, H, W order) and shape.
    pub inputs: Vec<(Vec<f32>, Shape)>,
    pub outputs: Vec<Shape>,
}

impl CpuArgs<'_> {
    /// Input `i`'s values.
    pub fn values(&self, i: usize) -> Result<&[f32]> {
        self.inputs.get(i).map(|v| v.0.as_slice()).ok_or_else(|| Error::Gpu(format!("node has no input {i} (graph bug)")))
    }

    /// Input `i`'s shape.
    pub fn shape(&self, i: usize) -> Result<Shape> {
        self.inputs.get(i).map(|v| v.1).ok_or_else(|| Error::Gpu(format!("node has no input {i} (graph bug)")))
    }

    /// Input `i`'s values, if the node has it.
    pub fn optional(&self, i: usize) -> Option<&[f32]> {
        self.inputs.get(i).map(|v| v.0.as_slice())
    }
}
