//! Running a [`Graph`] on the GPU: weights packed once per engine, textures planned by
//! lifetime once per input size, every node recorded once as an [`Op`]; a run is one
//! command buffer (one compute pass per stage) and one submission.

use crate::error::{Error, Result};
use crate::gpu::kernel::Op;
use crate::gpu::tensor::{Shape, Tensor};
use crate::gpu::Gpu;
use crate::model::graph::{Graph, GraphOptions, GraphOutput, Node};
use crate::model::plan::{plan, Plan};
use crate::model::Network;
use crate::ops::conv::{Slabs, Winograd};
use crate::ops::node::Part;
use crate::ops::{DeviceLayers, GpuArgs, PackArgs, ScratchArgs};

/// The network's weights on the device: every layer packed for the algorithm it runs with
/// under `policy` (direct or Winograd, which depends on the layer's geometry and on where it
/// sits in the network: [`crate::ops::conv::GpuConvWeights::for_spec`]), by the graph's nodes.
pub fn pack(gpu: &Gpu, net: &Network, policy: Winograd) -> Result<DeviceLayers> {
    // the layers' geometry does not depend on the input size: read it off the smallest graph
    let m = net.config.pad_multiple;
    let graph = crate::model::graph::build(&net.config, m, m, GraphOptions { all_heads: true, ..Default::default() })?;
    let slabs = std::sync::Arc::new(Slabs::new(gpu)?);
    let at = PackArgs { gpu, host: net, policy, slabs: &slabs };
    let mut layers = DeviceLayers::default();
    for node in &graph.nodes {
        node.kind.op().pack(&at, &mut layers).map_err(|e| e.context(format!("packing {}", node.name)))?;
    }
    layers.keep_slabs(slabs);
    Ok(layers)
}

/// One stage of recorded ops (a compute pass; timed as a unit).
pub struct Stage {
    pub name: &'static str,
    pub ops: Vec<Op>,
}

/// A graph bound to planned device memory and recorded.
pub struct GpuGraph {
    pub graph: Graph,
    /// Every graph tensor (scratch tensors follow), aliasing the planned textures.
    pub tensors: Vec<Tensor>,
    pub stages: Vec<Stage>,
    pub plan: Plan,
}

/// A graph's memory: every tensor's shape (the graph's, then the scratch tensors of the nodes
/// that need some), the lifetime-based plan and which node owns which scratch tensors.
struct Layout {
    shapes: Vec<Shape>,
    scratch: Vec<Vec<usize>>,
    plan: Plan,
}

impl Layout {
    /// `max_allocation`: the device's largest allocation (what an op may split its scratch by).
    fn of(layers: &DeviceLayers, graph: &Graph, max_allocation: u64) -> Result<Layout> {
        let n = graph.nodes.len();
        let mut shapes: Vec<Shape> = graph.tensors.iter().map(|t| t.shape).collect();
        let mut live: Vec<Option<(usize, usize)>> = vec![None; shapes.len()];
        let touch = |live: &mut Vec<Option<(usize, usize)>>, t: usize, i: usize| {
            live[t] = Some(match live[t] {
                None => (i, i),
                Some((a, b)) => (a.min(i), b.max(i)),
            });
        };
        touch(&mut live, graph.left, 0);
        touch(&mut live, graph.right, 0);
        // scratch tensors of nodes that need some, appended after the graph's tensors
        let mut scratch: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, node) in graph.nodes.iter().enumerate() {
            for s in node.inputs.iter().chain(&node.outputs) {
                touch(&mut live, s.t, i);
            }
            let at = ScratchArgs { layers, inputs: node.inputs.iter().map(|s| slice_shape(graph, *s)).collect(), output: slice_shape(graph, node.outputs[0]), max_allocation };
            let need = node.kind.op().scratch(&at)?;
            for s in need {
                shapes.push(s);
                live.push(Some((i, i)));
                scratch[i].push(shapes.len() - 1);
            }
        }
        for t in graph.outputs.values() {
            touch(&mut live, *t, n);
        }
        // the inputs stay readable after a run too: the post-processing reads them
        touch(&mut live, graph.left, n);
        touch(&mut live, graph.right, n);
        let live: Vec<(usize, usize)> = live
            .iter()
            .enumerate()
            .map(|(t, l)| l.ok_or_else(|| Error::Gpu(format!("tensor '{}' is never used (graph bug)", graph.tensors[t].name))))
            .collect::<Result<_>>()?;
        let plan = plan(&shapes, &live);
        Ok(Layout { shapes, scratch, plan })
    }

    /// The name of physical texture `i`: its largest tenant's (ties: the first), so an error
    /// about it names a tensor of the graph.
    fn texture_name(&self, graph: &Graph, i: usize) -> String {
        let name = |t: usize| match graph.tensors.get(t) {
            Some(x) => x.name.clone(),
            None => match self.scratch.iter().position(|s| s.contains(&t)) {
                Some(n) => format!("scratch of {}", graph.nodes[n].name),
                None => "scratch".to_string(),
            },
        };
        let tenant = (0..self.shapes.len()).filter(|&t| self.plan.slot[t] == i).max_by_key(|&t| (self.shapes[t].bytes(), std::cmp::Reverse(t)));
        match tenant {
            Some(t) => format!("texture {i} ({})", name(t)),
            None => format!("texture {i}"),
        }
    }
}

impl GpuGraph {
    /// The memory plan of `graph` with `weights`, without allocating anything: what
    /// [`GpuGraph::new`] will allocate ([`Plan::bytes`]) and its largest texture (name,
    /// bytes), for checking that a run fits before it starts. A planned texture past the
    /// device's 3D texture limit is the [`Error::TensorTooLarge`] that allocating it would be.
    pub fn memory_plan(gpu: &Gpu, weights: &DeviceLayers, graph: &Graph) -> Result<(Plan, String, u64)> {
        let layout = Layout::of(weights, graph, gpu.memory().max_allocation)?;
        let limit = gpu.limits.max_texture_dimension_3d;
        let mut largest = (0, 0);
        for (i, &(w, h, layers)) in layout.plan.textures.iter().enumerate() {
            let s = Shape::new(4 * layers, 1, h, w);
            if w > limit || h > limit || layers > limit {
                return Err(Error::TensorTooLarge { label: layout.texture_name(graph, i), shape: s.to_string(), w, h, layers, limit });
            }
            if s.bytes() > largest.1 {
                largest = (i, s.bytes());
            }
        }
        let name = layout.texture_name(graph, largest.0);
        Ok((layout.plan, name, largest.1))
    }

    pub fn new(gpu: &Gpu, weights: &DeviceLayers, graph: Graph) -> Result<GpuGraph> {
        let layout = Layout::of(weights, &graph, gpu.memory().max_allocation)?;
        let names: Vec<String> = (0..layout.plan.textures.len()).map(|i| layout.texture_name(&graph, i)).collect();
        let Layout { shapes, scratch, plan } = layout;
        let mut physical = Vec::with_capacity(plan.textures.len());
        for (i, &(w, h, layers)) in plan.textures.iter().enumerate() {
            physical.push(Tensor::new(gpu, Shape::new(4 * layers, 1, h, w), &names[i])?);
        }
        let tensors: Vec<Tensor> = shapes
            .iter()
            .enumerate()
            .map(|(t, s)| {
                let label = graph.tensors.get(t).map_or("scratch", |i| i.name.as_str());
                physical[plan.slot[t]].alias(*s, label)
            })
            .collect();
        let mut stages: Vec<Stage> = Vec::new();
        for (i, node) in graph.nodes.iter().enumerate() {
            let own: Vec<&Tensor> = scratch[i].iter().map(|&s| &tensors[s]).collect();
            let op = record(gpu, weights, &tensors, node, &own)?.with_name(node.name.clone());
            match stages.last_mut() {
                Some(s) if s.name == node.stage => s.ops.push(op),
                _ => stages.push(Stage { name: node.stage, ops: vec![op] }),
            }
        }
        Ok(GpuGraph { graph, tensors, stages, plan })
    }

    /// Device memory of the planned activations.
    pub fn activation_bytes(&self) -> u64 {
        self.plan.bytes()
    }

    /// The network input tensors (normalised, padded images).
    pub fn inputs(&self) -> (&Tensor, &Tensor) {
        (&self.tensors[self.graph.left], &self.tensors[self.graph.right])
    }

    pub fn output(&self, name: GraphOutput) -> Option<&Tensor> {
        self.graph.output(name).map(|t| &self.tensors[t])
    }

    /// Records the whole network, one compute pass per stage. With `timestamps`, pass `i`
    /// writes its begin and end into queries `2i` and `2i + 1`.
    pub fn encode(&self, enc: &mut wgpu::CommandEncoder, timestamps: Option<&wgpu::QuerySet>) {
        self.encode_stages(enc, timestamps, |_| true)
    }

    /// [`GpuGraph::encode`] of the stages whose name `keep` accepts, in order (the automatic
    /// scale runs a candidate without the refinement stage, and the refinement only for the
    /// candidate it keeps); stage `i`'s timestamps go to queries `2i` and `2i + 1` still.
    pub fn encode_stages(&self, enc: &mut wgpu::CommandEncoder, timestamps: Option<&wgpu::QuerySet>, keep: impl Fn(&str) -> bool) {
        for (i, stage) in self.stages.iter().enumerate().filter(|(_, s)| keep(s.name)) {
            let tw = timestamps.map(|q| wgpu::ComputePassTimestampWrites {
                query_set: q,
                beginning_of_pass_write_index: Some(2 * i as u32),
                end_of_pass_write_index: Some(2 * i as u32 + 1),
            });
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(stage.name), timestamp_writes: tw });
            for op in &stage.ops {
                op.encode(&mut pass);
            }
        }
    }

    /// Multiply-accumulates of one run.
    pub fn macs(&self) -> u64 {
        self.stages.iter().flat_map(|s| &s.ops).map(|o| o.macs).sum()
    }
}

/// The shape of a node's slice of a graph tensor.
fn slice_shape(graph: &Graph, s: crate::model::graph::Slice) -> Shape {
    graph.shape(s.t).with_c(s.c)
}

/// Records one node; `scratch` are the tensors the plan gave it (see `Layout`).
fn record(gpu: &Gpu, layers: &DeviceLayers, t: &[Tensor], node: &Node, scratch: &[&Tensor]) -> Result<Op> {
    let part = |s: &crate::model::graph::Slice| Part { tensor: &t[s.t], c0: s.c0, c: s.c };
    let at = GpuArgs {
        gpu,
        layers,
        inputs: node.inputs.iter().map(part).collect(),
        outputs: node.outputs.iter().map(part).collect(),
        scratch: scratch.to_vec(),
    };
    node.kind.op().record(&at)
}
