//! Compute pipelines, built on first use and shared by every op of a device.
//!
//! Each distinct pipeline costs a shader compile at its first dispatch on lavapipe, so shapes
//! reach kernels through uniforms, never through the shader text: one pipeline serves every
//! layer of a kind. Where the device has one, the driver's own pipeline cache
//! ([`crate::gpu::disk_cache`]: kept in a file across processes) is handed to every pipeline.

use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::gpu::shader::Shader;

/// A compute pipeline with the binding numbers of its module's globals, so that bind groups
/// are made by name.
pub struct Pipeline {
    pub compute: wgpu::ComputePipeline,
    /// `shader:entry`, for messages.
    pub label: String,
    bindings: Arc<BTreeMap<String, u32>>,
}

impl Pipeline {
    /// A bind group for group 0 from (global name, resource) pairs; a name the shader does not
    /// declare is an error (the numbers live in the shader only).
    pub fn bind_group(&self, device: &wgpu::Device, entries: &[(&str, wgpu::BindingResource<'_>)]) -> Result<wgpu::BindGroup> {
        let layout = self.compute.get_bind_group_layout(0);
        let entries = entries
            .iter()
            .map(|(name, r)| {
                let binding = *self.bindings.get(*name).ok_or_else(|| {
                    Error::Gpu(format!("{}: the shader declares no binding '{name}' (it has {:?})", self.label, self.bindings.keys().collect::<Vec<_>>()))
                })?;
                Ok(wgpu::BindGroupEntry { binding, resource: r.clone() })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(&self.label), layout: &layout, entries: &entries }))
    }
}

struct Module {
    module: wgpu::ShaderModule,
    bindings: Arc<BTreeMap<String, u32>>,
}

type ModuleKey = (&'static str, Vec<&'static str>);
type PipelineKey = (ModuleKey, &'static str, Vec<(&'static str, u64)>);

/// The pipelines built so far on one device.
#[derive(Default)]
pub struct PipelineCache {
    modules: Mutex<HashMap<ModuleKey, Module>>,
    pipelines: Mutex<HashMap<PipelineKey, Arc<Pipeline>>>,
    /// The driver's pipeline cache every pipeline is created with, when the device has one.
    driver: Option<wgpu::PipelineCache>,
    /// Pipelines created so far.
    created: AtomicUsize,
}

/// Binding numbers of the group-0 globals of a WGSL module, by name.
pub fn reflect_bindings(wgsl: &str) -> std::result::Result<BTreeMap<String, u32>, String> {
    let module = naga::front::wgsl::parse_str(wgsl).map_err(|e| e.emit_to_string(wgsl))?;
    Ok(module
        .global_variables
        .iter()
        .filter_map(|(_, g)| match (&g.name, &g.binding) {
            (Some(n), Some(b)) if b.group == 0 => Some((n.clone(), b.binding)),
            _ => None,
        })
        .collect())
}

impl PipelineCache {
    /// An empty cache whose pipelines are created with the driver's cache `driver`.
    pub fn with_driver_cache(driver: Option<wgpu::PipelineCache>) -> PipelineCache {
        PipelineCache { driver, ..Default::default() }
    }

    /// The driver's pipeline cache, if the device has one.
    pub fn driver_cache(&self) -> Option<&wgpu::PipelineCache> {
        self.driver.as_ref()
    }

    /// How many pipelines this cache has created.
    pub fn created(&self) -> usize {
        self.created.load(Ordering::Relaxed)
    }

    /// The pipeline of `entry` in `shader` composed with `defines`, with override constants
    /// `constants`.
    pub fn get(
        &self,
        device: &wgpu::Device,
        shader: &'static Shader,
        defines: &[&'static str],
        entry: &'static str,
        constants: &[(&'static str, f64)],
    ) -> Result<Arc<Pipeline>> {
        let mkey: ModuleKey = (shader.name, defines.to_vec());
        let key: PipelineKey = (mkey.clone(), entry, constants.iter().map(|(k, v)| (*k, v.to_bits())).collect());
        if let Some(p) = self.pipelines.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
            return Ok(p.clone());
        }
        let (module, bindings) = {
            let mut modules = self.modules.lock().unwrap_or_else(|e| e.into_inner());
            if !modules.contains_key(&mkey) {
                let src = shader.compose(defines)?;
                let bindings = reflect_bindings(&src).map_err(|e| Error::Gpu(format!("shader '{}' {defines:?}: {e}", shader.name)))?;
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(shader.name),
                    source: wgpu::ShaderSource::Wgsl(src.into()),
                });
                modules.insert(mkey.clone(), Module { module, bindings: Arc::new(bindings) });
            }
            let m = &modules[&mkey];
            (m.module.clone(), m.bindings.clone())
        };
        let label = format!("{}:{entry}", shader.name);
        let t0 = web_time::Instant::now(); // (std's clock panics in a browser)
        let compute = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(&label),
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions { constants, zero_initialize_workgroup_memory: false },
            cache: self.driver.as_ref(),
        });
        self.created.fetch_add(1, Ordering::Relaxed);
        log::debug!("pipeline {label} {defines:?} {constants:?}: created in {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
        let p = Arc::new(Pipeline { compute, label, bindings });
        // two threads may have missed the same key and both created it: the first inserted is
        // the one every caller gets
        Ok(self.pipelines.lock().unwrap_or_else(|e| e.into_inner()).entry(key).or_insert(p).clone())
    }
}
