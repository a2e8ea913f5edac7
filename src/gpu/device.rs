//! Adapter selection and the device the engine runs on.
//!
//! Headless: no surface is needed. By default a real GPU is preferred (discrete, then
//! integrated, then virtual) and a CPU adapter (Mesa lavapipe) is the fallback. The user can
//! choose with [`AdapterChoice`], from the `DRNET_ADAPTER` environment variable or the CLI's
//! `--adapter` flag: `auto`, `cpu`, a backend (`vulkan`, `metal`, `dx12`, `gl`) or any part of
//! an adapter's name (`llvmpipe`, `nvidia`, ...).

use std::sync::{Arc, OnceLock};

use crate::error::{Error, Result};
use crate::gpu::pipeline::{Pipeline, PipelineCache};
use crate::gpu::shader::Shader;

/// Environment variable read by [`AdapterChoice::from_env`].
pub const ADAPTER_ENV: &str = "DRNET_ADAPTER";

/// Which adapter to run on.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub enum AdapterChoice {
    /// Best real GPU, else a CPU adapter.
    #[default]
    Auto,
    /// A CPU adapter (lavapipe / llvmpipe, WARP, SwiftShader).
    Cpu,
    /// Best adapter of one backend.
    Backend(wgpu::Backends),
    /// First adapter whose name contains this text (case-insensitive).
    Name(String),
}

impl std::str::FromStr for AdapterChoice {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        let l = s.trim().to_ascii_lowercase();
        Ok(match l.as_str() {
            "" | "auto" => AdapterChoice::Auto,
            "cpu" => AdapterChoice::Cpu,
            "vulkan" | "vk" => AdapterChoice::Backend(wgpu::Backends::VULKAN),
            "metal" => AdapterChoice::Backend(wgpu::Backends::METAL),
            "dx12" | "d3d12" => AdapterChoice::Backend(wgpu::Backends::DX12),
            "gl" | "gles" | "opengl" => AdapterChoice::Backend(wgpu::Backends::GL),
            _ => AdapterChoice::Name(l),
        })
    }
}

impl AdapterChoice {
    /// The choice in `DRNET_ADAPTER`, or `Auto`.
    pub fn from_env() -> Self {
        std::env::var(ADAPTER_ENV).map(|s| s.parse().unwrap()).unwrap_or_default()
    }
}

/// Options for [`Gpu::new`].
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    pub adapter: AdapterChoice,
    /// Do not use optional features (f16, subgroups, timestamps) even when offered:
    /// exercises the fallback paths.
    pub no_optional_features: bool,
    /// Request a lower `max_storage_buffer_binding_size` than the adapter offers (tests).
    pub max_storage_buffer_binding_size: Option<u64>,
    /// Request a lower `max_texture_dimension_3d` than the adapter offers (tests).
    pub max_texture_dimension_3d: Option<u32>,
}

/// Optional device features the engine uses when present.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EngineFeatures {
    pub shader_f16: bool,
    pub subgroups: bool,
    pub timestamps: bool,
    /// Timestamps may be written inside compute passes (per-layer timing).
    pub timestamps_in_passes: bool,
}

/// Smallest limits the engine's kernels rely on.
const NEED_UNIFORM_BINDING: u64 = 64 << 10;
const NEED_TEXTURE_3D: u32 = 256;

/// The device the engine runs on.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub features: EngineFeatures,
    /// Pipelines built so far, shared by every op on this device.
    pub pipelines: PipelineCache,
    /// A 1x1x1 zero texture bound where a kernel's optional input is absent.
    placeholder: OnceLock<wgpu::TextureView>,
}

/// A short human description of an adapter.
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    }
}

fn new_instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    if std::env::var("WGPU_BACKEND").is_err() {
        desc.backends = wgpu::Backends::all();
    }
    wgpu::Instance::new(desc)
}

/// All adapters wgpu can see, best first by the `Auto` ranking.
pub fn list_adapters() -> Vec<wgpu::Adapter> {
    let instance = new_instance();
    let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    adapters.sort_by_key(|a| {
        let i = a.get_info();
        (type_rank(i.device_type), backend_rank(i.backend))
    });
    adapters
}

fn no_adapter(choice: &AdapterChoice, seen: &[wgpu::AdapterInfo]) -> Error {
    let searched = if seen.is_empty() {
        "Vulkan, Metal, DX12 and GL: none reported an adapter".to_string()
    } else {
        let names: Vec<String> = seen.iter().map(describe).collect();
        format!("wanted {choice:?}; found {}", names.join(", "))
    };
    Error::NoAdapter {
        searched,
        hint: "On a machine without a GPU install Mesa's CPU Vulkan driver (Debian/Ubuntu: \
               `apt-get install mesa-vulkan-drivers`), or pick another adapter with \
               --adapter / DRNET_ADAPTER (auto, cpu, vulkan, metal, dx12, gl, or part of a name; \
               `drnet-wgpu info` lists them)."
            .to_string(),
    }
}

/// Picks the adapter for `choice` from `adapters` (already ranked best first).
fn pick(adapters: Vec<wgpu::Adapter>, choice: &AdapterChoice) -> Result<wgpu::Adapter> {
    let infos: Vec<wgpu::AdapterInfo> = adapters.iter().map(|a| a.get_info()).collect();
    let idx = infos.iter().position(|i| match choice {
        AdapterChoice::Auto => true,
        AdapterChoice::Cpu => i.device_type == wgpu::DeviceType::Cpu,
        AdapterChoice::Backend(b) => b.contains(wgpu::Backends::from(i.backend)),
        AdapterChoice::Name(n) => i.name.to_ascii_lowercase().contains(n.as_str()),
    });
    match idx {
        Some(i) => Ok(adapters.into_iter().nth(i).unwrap()),
        None => Err(no_adapter(choice, &infos)),
    }
}

impl Gpu {
    /// Opens the adapter `opts.adapter` names and creates a device on it.
    pub fn new(opts: &GpuOptions) -> Result<Gpu> {
        let adapter = pick(list_adapters(), &opts.adapter)?;
        Self::from_adapter(&adapter, opts)
    }

    /// The adapter chosen by `DRNET_ADAPTER` (or the best one).
    pub fn from_env() -> Result<Gpu> {
        Self::new(&GpuOptions { adapter: AdapterChoice::from_env(), ..Default::default() })
    }

    /// Creates the engine's device on `adapter`.
    pub fn from_adapter(adapter: &wgpu::Adapter, opts: &GpuOptions) -> Result<Gpu> {
        let info = adapter.get_info();
        let offered = adapter.features();
        let mut want = wgpu::Features::empty();
        if !opts.no_optional_features {
            for f in [
                wgpu::Features::SHADER_F16,
                wgpu::Features::SUBGROUP,
                wgpu::Features::TIMESTAMP_QUERY,
                wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES,
                wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS,
            ] {
                if offered.contains(f) {
                    want |= f;
                }
            }
        }
        let mut limits = adapter.limits();
        if let Some(l) = opts.max_storage_buffer_binding_size {
            limits.max_storage_buffer_binding_size = limits.max_storage_buffer_binding_size.min(l);
        }
        if let Some(l) = opts.max_texture_dimension_3d {
            limits.max_texture_dimension_3d = limits.max_texture_dimension_3d.min(l);
        }
        check_limits(&info, &limits)?;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("drnet-wgpu"),
            required_features: want,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|source| Error::RequestDevice { adapter: describe(&info), source })?;
        Ok(Self::from_device(device, queue, info))
    }

    /// Wraps a device and queue the application already has. The engine uses the optional
    /// features the device was created with and respects its limits.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Gpu {
        let f = device.features();
        let features = EngineFeatures {
            shader_f16: f.contains(wgpu::Features::SHADER_F16),
            subgroups: f.contains(wgpu::Features::SUBGROUP),
            timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
            timestamps_in_passes: f.contains(
                wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES,
            ),
        };
        let limits = device.limits();
        Gpu { device, queue, info, limits, features, pipelines: Default::default(), placeholder: OnceLock::new() }
    }

    /// Whether kernels may use subgroup operations: the feature is on and subgroups have at
    /// least the 8 lanes the kernels share data across.
    pub fn use_subgroups(&self) -> bool {
        self.features.subgroups && self.info.subgroup_min_size >= 8
    }

    pub fn describe(&self) -> String {
        describe(&self.info)
    }

    /// The pipeline of `entry` in `shader` (see [`PipelineCache::get`]).
    pub fn pipeline(&self, shader: &'static Shader, defines: &[&'static str], entry: &'static str, constants: &[(&'static str, f64)]) -> Result<Arc<Pipeline>> {
        self.pipelines.get(&self.device, shader, defines, entry, constants)
    }

    /// A bind group for group 0 of `pipeline` from (binding name, resource) pairs.
    pub fn bind_group(&self, pipeline: &Pipeline, entries: &[(&str, wgpu::BindingResource<'_>)]) -> Result<wgpu::BindGroup> {
        pipeline.bind_group(&self.device, entries)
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

    /// A 1x1x1 rgba32float texture of zeros, bound where a kernel's optional input is absent.
    pub fn placeholder(&self) -> &wgpu::TextureView {
        self.placeholder.get_or_init(|| {
            use wgpu::util::DeviceExt;
            let texture = self.device.create_texture_with_data(
                &self.queue,
                &wgpu::TextureDescriptor {
                    label: Some("placeholder"),
                    size: wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D3,
                    format: wgpu::TextureFormat::Rgba32Float,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                },
                wgpu::util::TextureDataOrder::LayerMajor,
                &[0u8; 16],
            );
            texture.create_view(&Default::default())
        })
    }

    /// Blocks until all submitted work is done.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Gpu(format!("waiting for the device: {e}")))
    }
}

fn check_limits(info: &wgpu::AdapterInfo, l: &wgpu::Limits) -> Result<()> {
    let weak = |what: String| Err(Error::AdapterTooWeak { adapter: describe(info), what });
    if l.max_uniform_buffer_binding_size < NEED_UNIFORM_BINDING {
        return weak(format!(
            "max_uniform_buffer_binding_size is {}, the convolution kernels need {}",
            l.max_uniform_buffer_binding_size, NEED_UNIFORM_BINDING
        ));
    }
    if l.max_texture_dimension_3d < NEED_TEXTURE_3D {
        return weak(format!(
            "max_texture_dimension_3d is {}, the engine needs at least {}",
            l.max_texture_dimension_3d, NEED_TEXTURE_3D
        ));
    }
    if l.max_compute_invocations_per_workgroup < 64 {
        return weak("fewer than 64 compute invocations per workgroup".into());
    }
    Ok(())
}
