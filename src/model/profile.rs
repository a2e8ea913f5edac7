//! Timing a recorded graph: per stage or per layer, each unit in its own compute pass, from
//! GPU timestamps at the pass's begin and end when the adapter has them, else from the wall
//! clock around submitting the unit alone. Used by `drnet-wgpu bench` and `benches/network.rs`.

use std::time::Instant;

use crate::gpu::Gpu;
use crate::gpu::kernel::Op;
use crate::model::gpu::GpuGraph;

/// One timed compute pass: a stage's ops, or one op.
pub struct Unit<'a> {
    pub stage: &'static str,
    pub name: String,
    pub kind: &'static str,
    pub ops: Vec<&'a Op>,
    pub macs: u64,
}

/// The graph's timed units: each stage, or each layer with `per_layer`.
pub fn units(g: &GpuGraph, per_layer: bool) -> Vec<Unit<'_>> {
    g.stages.iter().flat_map(|s| stage_units(s.name, &s.ops, per_layer)).collect()
}

/// The timed units of a stage made of `ops`: the whole stage, or one per op with `per_layer`.
pub fn stage_units<'a>(stage: &'static str, ops: &'a [Op], per_layer: bool) -> Vec<Unit<'a>> {
    if per_layer {
        ops.iter().map(|op| Unit { stage, name: op.name.clone(), kind: op.kind, ops: vec![op], macs: op.macs }).collect()
    } else {
        vec![Unit { stage, name: stage.to_string(), kind: "stage", ops: ops.iter().collect(), macs: ops.iter().map(|o| o.macs).sum() }]
    }
}

/// Query set and buffers for two timestamps per unit.
pub struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    count: u32,
    period_ns: f64,
}

impl Timestamps {
    pub fn new(gpu: &Gpu, units: usize) -> Timestamps {
        let count = 2 * units as u32;
        let size = 8 * count as u64;
        let buffer = |label, usage| {
            gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage, mapped_at_creation: false })
        };
        Timestamps {
            set: gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("bench timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count,
            }),
            resolve: buffer("bench timestamps", wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC),
            readback: buffer("bench timestamps readback", wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ),
            count,
            period_ns: gpu.queue.get_timestamp_period() as f64,
        }
    }
}

/// One run: the ms of every unit and the wall-clock ms of the whole run.
pub fn run_once(gpu: &Gpu, units: &[Unit], ts: Option<&Timestamps>) -> crate::error::Result<(Vec<f64>, f64)> {
    let start = Instant::now();
    match ts {
        Some(ts) => {
            let mut enc = gpu.device.create_command_encoder(&Default::default());
            for (i, u) in units.iter().enumerate() {
                let tw = wgpu::ComputePassTimestampWrites {
                    query_set: &ts.set,
                    beginning_of_pass_write_index: Some(2 * i as u32),
                    end_of_pass_write_index: Some(2 * i as u32 + 1),
                };
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(&u.name),
                    timestamp_writes: Some(tw),
                });
                for op in &u.ops {
                    op.encode(&mut pass);
                }
            }
            enc.resolve_query_set(&ts.set, 0..ts.count, &ts.resolve, 0);
            enc.copy_buffer_to_buffer(&ts.resolve, 0, &ts.readback, 0, 8 * ts.count as u64);
            gpu.queue.submit([enc.finish()]);
            gpu.wait()?;
            let wall = start.elapsed().as_secs_f64() * 1e3;
            let bytes = crate::gpu::tensor::map_read(gpu, &ts.readback)?;
            let ticks: Vec<u64> =
                bytes.chunks_exact(8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8]))).collect();
            let ms = (0..units.len())
                .map(|i| ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * ts.period_ns * 1e-6)
                .collect();
            Ok((ms, wall))
        }
        None => {
            let mut ms = Vec::with_capacity(units.len());
            for u in units {
                let t = Instant::now();
                let mut enc = gpu.device.create_command_encoder(&Default::default());
                {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&u.name), timestamp_writes: None });
                    for op in &u.ops {
                        op.encode(&mut pass);
                    }
                }
                gpu.queue.submit([enc.finish()]);
                gpu.wait()?;
                ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            Ok((ms, start.elapsed().as_secs_f64() * 1e3))
        }
    }
}

