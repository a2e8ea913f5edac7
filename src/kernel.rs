//! Shaders, the pipeline cache, and the recorded form of an op.
//!
//! Every op constructor in [`crate::ops`] returns an [`Op`]: the pipelines, bind groups and
//! workgroup counts of its dispatches, built once. Encoding an op into a compute pass is then
//! only `set_pipeline` / `set_bind_group` / `dispatch_workgroups`, so a graph built once per
//! input size runs with no allocation. Shapes reach the kernels through small uniform buffers,
//! never through the shader text, so one pipeline serves every layer of a kind (each distinct
//! pipeline costs a shader compile at first use on lavapipe).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::device::Gpu;
use crate::error::{Error, Result};
use crate::tensor::{Shape, Tensor};

/// The WGSL sources, by name (`shaders/<name>.wgsl`).
pub const SHADERS: &[(&str, &str)] = &[
    ("conv", include_str!("../shaders/conv.wgsl")),
    ("elementwise", include_str!("../shaders/elementwise.wgsl")),
    ("pool", include_str!("../shaders/pool.wgsl")),
    ("cost_volume", include_str!("../shaders/cost_volume.wgsl")),
    ("regression", include_str!("../shaders/regression.wgsl")),
    ("warp", include_str!("../shaders/warp.wgsl")),
    ("image", include_str!("../shaders/image.wgsl")),
    ("median", include_str!("../shaders/median.wgsl")),
    ("subpixel", include_str!("../shaders/subpixel.wgsl")),
];

pub fn shader_source(name: &str) -> Option<&'static str> {
    SHADERS.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// Keeps the lines of `src` that the defines select. Directives are comment lines:
/// `// #if NAME`, `// #if !NAME`, `// #else`, `// #endif` (nestable). The result is what
/// naga and the driver see; tests validate every variant.
pub fn preprocess(src: &str, defines: &[&str]) -> String {
    let mut out = String::with_capacity(src.len());
    // one entry per open #if: (this branch is kept, the enclosing block is kept)
    let mut stack: Vec<(bool, bool)> = Vec::new();
    let active = |st: &Vec<(bool, bool)>| st.last().is_none_or(|&(keep, outer)| keep && outer);
    for line in src.lines() {
        let t = line.trim_start();
        if let Some(cond) = t.strip_prefix("// #if ") {
            let cond = cond.trim();
            let (neg, name) = match cond.strip_prefix('!') {
                Some(n) => (true, n.trim()),
                None => (false, cond),
            };
            let outer = active(&stack);
            stack.push((defines.contains(&name) != neg, outer));
        } else if t.starts_with("// #else") {
            let top = stack.last_mut().expect("#else without #if");
            top.0 = !top.0;
        } else if t.starts_with("// #endif") {
            stack.pop().expect("#endif without #if");
        } else if active(&stack) {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(stack.is_empty(), "unterminated #if");
    out
}

type ModuleKey = (&'static str, Vec<&'static str>);
type PipelineKey = (ModuleKey, &'static str, Vec<(&'static str, u64)>);

/// Compute pipelines, built on first use and shared by every op that needs them.
#[derive(Default)]
pub struct PipelineCache {
    modules: Mutex<HashMap<ModuleKey, wgpu::ShaderModule>>,
    pipelines: Mutex<HashMap<PipelineKey, Arc<wgpu::ComputePipeline>>>,
    dummy: Mutex<Option<Arc<Tensor>>>,
}

impl PipelineCache {
    /// The pipeline of `entry` in shader `name`, preprocessed with `defines`, with override
    /// constants `constants`.
    pub fn get(
        &self,
        gpu: &Gpu,
        name: &'static str,
        defines: &[&'static str],
        entry: &'static str,
        constants: &[(&'static str, f64)],
    ) -> Result<Arc<wgpu::ComputePipeline>> {
        let mkey: ModuleKey = (name, defines.to_vec());
        let key: PipelineKey =
            (mkey.clone(), entry, constants.iter().map(|(k, v)| (*k, v.to_bits())).collect());
        if let Some(p) = self.pipelines.lock().unwrap().get(&key) {
            return Ok(p.clone());
        }
        let module = {
            let mut modules = self.modules.lock().unwrap();
            if !modules.contains_key(&mkey) {
                let src = shader_source(name)
                    .ok_or_else(|| Error::Gpu(format!("no shader named '{name}'")))?;
                let m = gpu.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(name),
                    source: wgpu::ShaderSource::Wgsl(preprocess(src, defines).into()),
                });
                modules.insert(mkey.clone(), m);
            }
            modules[&mkey].clone()
        };
        let consts: Vec<(&str, f64)> = constants.to_vec();
        let pipeline = gpu.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(name),
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &consts,
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        let p = Arc::new(pipeline);
        self.pipelines.lock().unwrap().insert(key, p.clone());
        Ok(p)
    }

    /// A 1x1x1 tensor bound where a kernel's optional input is absent.
    pub fn dummy(&self, gpu: &Gpu) -> Result<Arc<Tensor>> {
        let mut d = self.dummy.lock().unwrap();
        if d.is_none() {
            let t = Tensor::from_data(gpu, Shape::new(4, 1, 1, 1), &[0.0; 4], "dummy")?;
            *d = Some(Arc::new(t));
        }
        Ok(d.as_ref().unwrap().clone())
    }
}

/// One recorded dispatch.
pub struct Dispatch {
    pub pipeline: Arc<wgpu::ComputePipeline>,
    pub bind_group: wgpu::BindGroup,
    pub workgroups: [u32; 3],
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
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        for d in &self.dispatches {
            if d.workgroups.iter().all(|&n| n > 0) {
                pass.set_pipeline(&d.pipeline);
                pass.set_bind_group(0, &d.bind_group, &[]);
                pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
            }
        }
    }

    pub fn with_name(mut self, name: impl Into<String>) -> Op {
        self.name = name.into();
        self
    }
}

impl Gpu {
    /// Encodes `ops` in order into one compute pass, submits and waits.
    pub fn run(&self, ops: &[&Op]) -> Result<()> {
        let mut enc = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for op in ops {
                op.encode(&mut pass);
            }
        }
        self.queue.submit([enc.finish()]);
        self.wait()
    }

    /// A uniform buffer holding `value`.
    pub fn uniform<T: bytemuck::Pod>(&self, value: &T, label: &str) -> wgpu::Buffer {
        use wgpu::util::DeviceExt;
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::bytes_of(value),
            usage: wgpu::BufferUsages::UNIFORM,
        })
    }

    /// A bind group for group 0 of `pipeline` from (binding, resource) pairs.
    pub fn bind_group(
        &self,
        pipeline: &wgpu::ComputePipeline,
        entries: &[(u32, wgpu::BindingResource<'_>)],
    ) -> wgpu::BindGroup {
        let layout = pipeline.get_bind_group_layout(0);
        let entries: Vec<wgpu::BindGroupEntry> = entries
            .iter()
            .map(|(b, r)| wgpu::BindGroupEntry { binding: *b, resource: r.clone() })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &layout,
            entries: &entries,
        })
    }
}

/// Workgroups needed to cover `n` items with groups of `per`.
pub fn groups(n: u32, per: u32) -> u32 {
    n.div_ceil(per)
}
