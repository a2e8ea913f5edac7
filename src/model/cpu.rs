//! Running a [`Graph`] with the CPU reference kernels: slow, obviously correct, and node for
//! node the same graph the GPU runs, so a difference can be traced to its first layer.

use crate::error::{Error, Result};
use crate::model::graph::{Graph, GraphOutput, Kind, Slice};
use crate::model::Network;
use crate::reference;
use crate::spec::Shape;

/// Every tensor's values (C, D, H, W order) after a CPU run.
pub struct CpuRun {
    pub values: Vec<Vec<f32>>,
}

impl CpuRun {
    pub fn output<'a>(&'a self, graph: &Graph, name: GraphOutput) -> Option<&'a [f32]> {
        graph.output(name).map(|t| self.values[t].as_slice())
    }
}

/// The weights of `layer` in `m`.
fn loaded<'a, T>(m: &'a std::collections::BTreeMap<String, T>, layer: &str) -> Result<&'a T> {
    m.get(layer).ok_or_else(|| Error::Weights(format!("layer '{layer}' not loaded")))
}

fn per_channel(s: Shape) -> usize {
    (s.d * s.h * s.w) as usize
}

/// Runs `graph` on normalised, padded images `left`, `right` (3 x H x W each).
/// `visit(node index, outputs)` sees every node's results as they are computed.
pub fn run(net: &Network, graph: &Graph, left: &[f32], right: &[f32], mut visit: impl FnMut(usize, &[Vec<f32>])) -> Result<CpuRun> {
    let mut values: Vec<Vec<f32>> = graph.tensors.iter().map(|t| vec![f32::NAN; t.shape.numel()]).collect();
    let n_in = graph.shape(graph.left).numel();
    if left.len() != n_in || right.len() != n_in {
        return Err(Error::shape("cpu run", format!("inputs of {} / {} values, expected {n_in}", left.len(), right.len())));
    }
    values[graph.left].copy_from_slice(left);
    values[graph.right].copy_from_slice(right);
    for (idx, node) in graph.nodes.iter().enumerate() {
        let get = |s: Slice| -> (Vec<f32>, Shape) {
            let full = graph.shape(s.t);
            let pc = per_channel(full);
            (values[s.t][s.c0 as usize * pc..(s.c0 + s.c) as usize * pc].to_vec(), full.with_c(s.c))
        };
        let (x, sx) = get(node.inputs[0]);
        let results: Vec<Vec<f32>> = match &node.kind {
            Kind::Conv { layer, spec } => {
                let w = loaded(&net.convs, layer)?;
                let res = node.inputs.get(1).map(|r| get(*r).0);
                vec![reference::conv::conv(&x, sx, w, spec, res.as_deref()).0]
            }
            Kind::Deconv { layer } => {
                let w = loaded(&net.deconvs, layer)?;
                let add = node.inputs.get(1).map(|r| get(*r).0);
                vec![reference::conv::deconv3d(&x, sx, w, true, add.as_deref()).0]
            }
            Kind::AvgPool { k } => vec![reference::pool::avg_pool(&x, sx, *k)],
            Kind::GlobalAvgPool => vec![reference::pool::global_avg_pool(&x, sx)],
            Kind::CostVolume { planes } => vec![reference::cost_volume::cost_volume(&x, &get(node.inputs[1]).0, sx, *planes).0],
            Kind::CostConv { layer, planes } => {
                // by its definition: the volume, then the convolution
                let w = loaded(&net.convs, layer)?;
                let (volume, sv) = reference::cost_volume::cost_volume(&x, &get(node.inputs[1]).0, sx, *planes);
                vec![reference::conv::conv(&volume, sv, w, &crate::spec::ConvSpec::d3(3, 1, 1, true), None).0]
            }
            Kind::Add => vec![reference::elementwise::add(&x, &get(node.inputs[1]).0)],
            Kind::AbsDiff => vec![reference::elementwise::abs_diff(&x, &get(node.inputs[1]).0)],
            Kind::Regression { maxdisp, how } => {
                vec![reference::regression::regression(&x, sx, *maxdisp, graph.height, graph.width, *how)]
            }
            Kind::Warp => vec![reference::warp::warp(&x, sx, &get(node.inputs[1]).0)],
            Kind::Concat => {
                let parts: Vec<Vec<f32>> = node.inputs.iter().map(|s| get(*s).0).collect();
                let refs: Vec<&[f32]> = parts.iter().map(|p| p.as_slice()).collect();
                vec![reference::elementwise::concat(&refs)]
            }
            Kind::RefineOutput => {
                let r = get(node.inputs[1]).0;
                let logit = get(node.inputs[2]).0;
                vec![reference::elementwise::add_relu(&x, &r), reference::elementwise::sigmoid(&logit)]
            }
        };
        for (s, v) in node.outputs.iter().zip(&results) {
            let pc = per_channel(graph.shape(s.t));
            values[s.t][s.c0 as usize * pc..(s.c0 + s.c) as usize * pc].copy_from_slice(v);
        }
        visit(idx, &results);
    }
    Ok(CpuRun { values })
}
