//! Running a [`Graph`] on the GPU: weights packed once per engine, textures planned by
//! lifetime once per input size, every node recorded once as an [`Op`]; a run is one
//! command buffer (one compute pass per stage) and one submission.

use std::collections::BTreeMap;

use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::Op;
use crate::model::graph::{Graph, GraphOutput, Kind, Slice, FEATURES_128, REFINEMENT};
use crate::model::Network;
use crate::model::plan::{plan, Plan};
use crate::ops::conv::{conv, scratch_shape, GpuConvWeights};
use crate::ops::winograd::{Role, Slabs};
use crate::ops::deconv3d::{deconv3d, deconv_scratch_shape, GpuDeconvWeights};
use crate::gpu::tensor::Chans;
use crate::ops::elementwise;
use crate::ops::cost_conv::{self, GpuCostConvWeights};
use crate::ops::{cost_volume, pool, regression, warp};
use crate::gpu::tensor::{Shape, Tensor, View};

/// The network's weights on the device.
pub struct GpuWeights {
    pub convs: BTreeMap<String, GpuConvWeights>,
    pub deconvs: BTreeMap<String, GpuDeconvWeights>,
    /// The convolutions of the cost volume computed without it (row 37).
    pub cost_convs: BTreeMap<String, GpuCostConvWeights>,
    /// The slab buffers every Winograd layer works in (None when no layer is Winograd).
    pub slabs: Option<std::sync::Arc<Slabs>>,
}

impl GpuWeights {
    /// Each convolution packed for the algorithm it runs with (direct or Winograd, which
    /// depends on the layer's geometry and on whether it comes after the disparity
    /// regression: [`GpuConvWeights::for_spec`]).
    pub fn new(gpu: &Gpu, net: &Network) -> Result<GpuWeights> {
        // the layers' geometry does not depend on the input size: read it off the smallest graph
        let m = net.config.pad_multiple;
        let opts = crate::model::graph::GraphOptions { all_heads: true, ..Default::default() };
        let nodes = crate::model::graph::build(&net.config, m, m, opts)?.nodes;
        let fused: Vec<String> = nodes.iter().filter_map(|n| match &n.kind {
            Kind::CostConv { layer, .. } => Some(layer.clone()),
            _ => None,
        }).collect();
        let specs: BTreeMap<String, (crate::spec::ConvSpec, Role)> = nodes
            .into_iter()
            .filter_map(|n| match n.kind {
                Kind::Conv { layer, spec } => {
                    let role = if n.stage == REFINEMENT {
                        Role::AfterRegression
                    } else if layer.starts_with(FEATURES_128) {
                        Role::Features128
                    } else {
                        Role::BeforeRegression
                    };
                    Some((layer, (spec, role)))
                }
                _ => None,
            })
            .collect();
        let slabs = std::sync::Arc::new(Slabs::new(gpu)?);
        let mut convs = BTreeMap::new();
        let mut cost_convs = BTreeMap::new();
        for (name, w) in &net.convs {
            if fused.contains(name) {
                cost_convs.insert(name.clone(), GpuCostConvWeights::new(gpu, w, true, &slabs)?);
                continue;
            }
            let packed = match specs.get(name) {
                Some((spec, role)) => GpuConvWeights::for_spec(gpu, w, spec, *role, &slabs)?,
                None => GpuConvWeights::new(gpu, w)?,
            };
            convs.insert(name.clone(), packed);
        }
        let mut deconvs = BTreeMap::new();
        for (name, w) in &net.deconvs {
            deconvs.insert(name.clone(), GpuDeconvWeights::new(gpu, w)?);
        }
        let slabs = (convs.values().any(|w| w.winograd.is_some()) || cost_convs.values().any(|w| w.uses_slabs())).then_some(slabs);
        Ok(GpuWeights { convs, deconvs, cost_convs, slabs })
    }

    /// Device memory of the weights and of the Winograd slabs.
    pub fn bytes(&self) -> u64 {
        let slabs = self.slabs.as_ref().map_or(0, |s| s.bytes());
        self.convs.values().map(|w| w.bytes()).sum::<u64>()
            + self.deconvs.values().map(|w| w.bytes()).sum::<u64>()
            + self.cost_convs.values().map(|w| w.bytes()).sum::<u64>()
            + slabs
    }

    /// The largest of these buffers.
    pub fn largest_buffer(&self) -> u64 {
        let slabs = self.slabs.as_ref().map_or(0, |s| s.largest_buffer());
        self.convs
            .values()
            .map(|w| w.bytes())
            .chain(self.deconvs.values().map(|w| w.bytes()))
            .chain(self.cost_convs.values().map(|w| w.largest_buffer()))
            .fold(slabs, u64::max)
    }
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

fn lookup<'a, T>(m: &'a BTreeMap<String, T>, layer: &str) -> Result<&'a T> {
    m.get(layer).ok_or_else(|| Error::Weights(format!("layer '{layer}' has no device weights")))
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
    fn of(weights: &GpuWeights, graph: &Graph, max_allocation: u64) -> Result<Layout> {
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
            let out = graph.shape(node.outputs[0].t).with_c(node.outputs[0].c);
            let need: Vec<Shape> = match &node.kind {
                Kind::Conv { layer, .. } => scratch_shape(lookup(&weights.convs, layer)?, out).into_iter().collect(),
                Kind::Deconv { layer } => deconv_scratch_shape(lookup(&weights.deconvs, layer)?, out).into_iter().collect(),
                Kind::AvgPool { .. } => vec![pool::avg_pool_scratch_shape(out)],
                Kind::CostConv { layer, .. } => cost_conv::scratch_shapes(lookup(&weights.cost_convs, layer)?, graph.shape(node.inputs[0].t), max_allocation),
                _ => Vec::new(),
            };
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
    pub fn memory_plan(gpu: &Gpu, weights: &GpuWeights, graph: &Graph) -> Result<(Plan, String, u64)> {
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

    pub fn new(gpu: &Gpu, weights: &GpuWeights, graph: Graph) -> Result<GpuGraph> {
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
        for (i, stage) in self.stages.iter().enumerate() {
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

fn view<'a>(tensors: &'a [Tensor], s: Slice) -> Result<View<'a>> {
    tensors[s.t].slice(s.c0, s.c)
}

fn chans<'a>(tensors: &'a [Tensor], s: Slice) -> Result<Chans<'a>> {
    Chans::new(&tensors[s.t], s.c0, s.c)
}

/// Records one node.
/// Records one node; `scratch` are the tensors the plan gave it (see `Layout`).
fn record(gpu: &Gpu, w: &GpuWeights, t: &[Tensor], node: &crate::model::graph::Node, scratches: &[&Tensor]) -> Result<Op> {
    let scratch = scratches.first().copied();
    let i = &node.inputs;
    let out = view(t, node.outputs[0])?;
    match &node.kind {
        Kind::Conv { layer, spec } => {
            let residual = match i.get(1) {
                Some(r) => Some(view(t, *r)?),
                None => None,
            };
            conv(gpu, view(t, i[0])?, out, lookup(&w.convs, layer)?, spec, residual, scratch)
        }
        Kind::Deconv { layer } => {
            let add = match i.get(1) {
                Some(r) => Some(view(t, *r)?),
                None => None,
            };
            deconv3d(gpu, view(t, i[0])?, out, lookup(&w.deconvs, layer)?, true, add, scratch)
        }
        Kind::AvgPool { k } => pool::avg_pool(gpu, view(t, i[0])?, out, *k, scratch),
        Kind::GlobalAvgPool => pool::global_avg_pool(gpu, view(t, i[0])?, out),
        Kind::CostVolume { .. } => cost_volume::cost_volume(gpu, view(t, i[0])?, view(t, i[1])?, out),
        Kind::CostConv { layer, .. } => cost_conv::cost_conv(gpu, view(t, i[0])?, view(t, i[1])?, out, lookup(&w.cost_convs, layer)?, scratches),
        Kind::Add => elementwise::add(gpu, chans(t, i[0])?, chans(t, i[1])?, out),
        Kind::AbsDiff => elementwise::abs_diff(gpu, chans(t, i[0])?, chans(t, i[1])?, out),
        Kind::Regression { maxdisp, how } => regression::regression(gpu, view(t, i[0])?, out, *maxdisp, *how),
        Kind::Warp => warp::warp(gpu, chans(t, i[0])?, chans(t, i[1])?, out),
        Kind::Concat => {
            let parts: Vec<Chans> = i.iter().map(|s| chans(t, *s)).collect::<Result<_>>()?;
            elementwise::concat(gpu, &parts, out)
        }
        Kind::RefineOutput => {
            let occ = view(t, node.outputs[1])?;
            elementwise::refine_output(gpu, chans(t, i[0])?, chans(t, i[1])?, chans(t, i[2])?, out, occ)
        }
    }
}
