//! Running a [`Graph`] with the CPU reference kernels: slow, obviously correct, and node for
//! node the same graph the GPU runs, so a difference can be traced to its first layer.

use crate::error::{Error, Result};
use crate::model::graph::{Graph, GraphOutput, Slice};
use crate::model::Network;
use crate::ops::CpuArgs;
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
        let at = CpuArgs {
            layers: net,
            inputs: node.inputs.iter().map(|s| get(*s)).collect(),
            outputs: node.outputs.iter().map(|s| graph.shape(s.t).with_c(s.c)).collect(),
        };
        let results = node.kind.op().reference(&at).map_err(|e| e.context(format!("CPU reference of {}", node.name)))?;
        for (s, v) in node.outputs.iter().zip(&results) {
            let pc = per_channel(graph.shape(s.t));
            values[s.t][s.c0 as usize * pc..(s.c0 + s.c) as usize * pc].copy_from_slice(v);
        }
        visit(idx, &results);
    }
    Ok(CpuRun { values })
}
