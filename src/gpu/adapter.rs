//! Which adapter the engine runs on. Headless: no surface is needed. By default a real GPU is
//! preferred (discrete, then integrated, then virtual) and a CPU adapter (Mesa lavapipe) is the
//! fallback. The user can choose with [`AdapterChoice`], from the `DRNET_ADAPTER` environment
//! variable or the CLI's `--adapter` flag: `auto`, `cpu`, a backend (`vulkan`, `metal`, `dx12`,
//! `gl`) or any part of an adapter's name (`llvmpipe`, `nvidia`, ...). Which lavapipe a machine
//! without a GPU runs on (the project's Mesa 25 where the set-up unpacked it) is
//! [`crate::gpu::driver`]'s choice.

use crate::error::{Error, Result};
use crate::gpu::driver;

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

impl std::fmt::Display for AdapterChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AdapterChoice::Auto => f.write_str("auto"),
            AdapterChoice::Cpu => f.write_str("cpu"),
            AdapterChoice::Backend(b) => write!(f, "{}", format!("{b:?}").to_ascii_lowercase()),
            AdapterChoice::Name(n) => f.write_str(n),
        }
    }
}

impl AdapterChoice {
    /// The choice in `DRNET_ADAPTER`, or `Auto`.
    pub fn from_env() -> Self {
        std::env::var(ADAPTER_ENV).map(|s| s.parse().unwrap()).unwrap_or_default()
    }
}

/// A short human description of an adapter.
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

/// [`describe`] and the adapter's driver (", driver llvmpipe Mesa 25.0.7 ..."): both lavapipes
/// have one name, so the lines that say what runs give both.
pub fn describe_with_driver(info: &wgpu::AdapterInfo) -> String {
    format!("{}{}", describe(info), driver::describe_driver(info))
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
    driver::setup();
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    if std::env::var("WGPU_BACKEND").is_err() {
        desc.backends = wgpu::Backends::all();
    }
    wgpu::Instance::new(desc)
}

/// All adapters wgpu can see, best first by the `Auto` ranking (real GPUs first; of the CPU
/// adapters, the project's lavapipe first: [`crate::gpu::driver`]). Blocks (native targets).
pub fn list_adapters() -> Vec<wgpu::Adapter> {
    pollster::block_on(list_adapters_async())
}

/// [`list_adapters`] without blocking: in a browser (wasm32) the one adapter WebGPU gives.
pub async fn list_adapters_async() -> Vec<wgpu::Adapter> {
    let instance = new_instance();
    let mut adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
    adapters.sort_by_key(|a| {
        let i = a.get_info();
        (type_rank(i.device_type), backend_rank(i.backend), !driver::is_project_adapter(&i))
    });
    adapters
}

fn no_adapter(choice: &AdapterChoice, seen: &[wgpu::AdapterInfo]) -> Error {
    if !seen.is_empty() {
        // adapters exist: the choice named none of them (bad usage, not a missing driver)
        let names: Vec<String> = seen.iter().enumerate().map(|(i, a)| format!("{i}: {}", describe(a))).collect();
        return Error::AdapterNotFound { wanted: choice.to_string(), found: names.join(", ") };
    }
    Error::NoAdapter {
        searched: "Vulkan, Metal, DX12 and GL: none reported an adapter".to_string(),
        hint: "On a machine without a GPU install Mesa's CPU Vulkan driver (Debian/Ubuntu: \
               `apt-get install mesa-vulkan-drivers`)."
            .to_string(),
    }
}

/// Picks the adapter for `choice` from `adapters` (already ranked best first).
pub(crate) fn pick(adapters: Vec<wgpu::Adapter>, choice: &AdapterChoice) -> Result<wgpu::Adapter> {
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
