//! The device the engine runs on ([`Gpu`]): opened on the adapter [`crate::gpu::adapter`]
//! picks, with the limits and features the kernels need, its faults caught as values, its
//! pipeline cache, and the readback of buffers.

use std::sync::{Arc, Mutex, OnceLock};

use crate::error::{Error, Result};
use crate::gpu::disk_cache::{self, CacheFile};
use crate::gpu::adapter::{describe, describe_with_driver, list_adapters_async, pick, AdapterChoice};
use crate::gpu::driver::{self, DriverSetup};
use crate::gpu::memory::{DeviceMemory, MemoryNeed};
use crate::gpu::pipeline::{Pipeline, PipelineCache};
use crate::gpu::shader::Shader;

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
    /// Request a lower `max_buffer_size` (the largest allocation) than the adapter offers (tests).
    pub max_buffer_size: Option<u64>,
    /// Pass over the project's lavapipe ([`crate::gpu::driver`]) when choosing the adapter, so
    /// the installed driver runs (the command line's fallback when it fails its self-check).
    pub skip_project_driver: bool,
    /// The folder of the pipeline cache file ([`crate::gpu::disk_cache`]); `None`: the user's
    /// cache folder (`DRNET_CACHE_DIR`, `XDG_CACHE_HOME`, `~/.cache`), unless
    /// `DRNET_PIPELINE_CACHE=off`.
    pub pipeline_cache_dir: Option<std::path::PathBuf>,
}

/// Optional device features the engine uses when present.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EngineFeatures {
    pub shader_f16: bool,
    pub subgroups: bool,
    /// 64-bit integers in shaders (`u64`).
    pub shader_int64: bool,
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
    /// What the device can give (see [`crate::gpu::memory`]).
    memory: DeviceMemory,
    /// Errors outside an error scope and the device's loss, once [`Gpu::catch_errors`] is on.
    faults: Arc<Faults>,
    /// The file the driver's pipeline cache is kept in across processes, and the hash of what
    /// it held (or was last saved with), when the device has a pipeline cache.
    cache_file: Option<(CacheFile, Mutex<Option<u64>>)>,
}

/// What the device reported outside an error scope ([`Gpu::catch_errors`]).
#[derive(Default)]
struct Faults {
    uncaptured: Mutex<Vec<String>>,
    lost: Mutex<Option<String>>,
}

impl Gpu {
    /// Opens the adapter `opts.adapter` names and creates a device on it. Blocks (native
    /// targets; in a browser use [`Gpu::new_async`]).
    pub fn new(opts: &GpuOptions) -> Result<Gpu> {
        pollster::block_on(Self::new_async(opts))
    }

    /// [`Gpu::new`] without blocking, as a browser needs (wasm32: WebGPU's adapter).
    pub async fn new_async(opts: &GpuOptions) -> Result<Gpu> {
        let mut adapters = list_adapters_async().await;
        if let DriverSetup::Refused(why) = driver::setup() {
            return Err(Error::InvalidArgument(why.clone()));
        }
        if opts.skip_project_driver {
            adapters.retain(|a| !driver::is_project_adapter(&a.get_info()));
        }
        let adapter = pick(adapters, &opts.adapter)?;
        Self::from_adapter_async(&adapter, opts).await
    }

    /// The adapter chosen by `DRNET_ADAPTER` (or the best one).
    pub fn from_env() -> Result<Gpu> {
        Self::new(&GpuOptions { adapter: AdapterChoice::from_env(), ..Default::default() })
    }

    /// Creates the engine's device on `adapter`. Blocks (native targets).
    pub fn from_adapter(adapter: &wgpu::Adapter, opts: &GpuOptions) -> Result<Gpu> {
        pollster::block_on(Self::from_adapter_async(adapter, opts))
    }

    /// [`Gpu::from_adapter`] without blocking. Every limit the adapter offers is requested
    /// (so a browser's WebGPU gives more than its defaults), after [`check_limits`] has
    /// refused an adapter below what the kernels need. In a browser no optional feature is
    /// requested: WGSL there wants an `enable` directive for subgroups and f16 that the
    /// shaders do not carry, so the kernels take their plain paths.
    pub async fn from_adapter_async(adapter: &wgpu::Adapter, opts: &GpuOptions) -> Result<Gpu> {
        let info = adapter.get_info();
        let offered = adapter.features();
        let mut want = wgpu::Features::empty();
        let cache_file = match &opts.pipeline_cache_dir {
            Some(d) => Some(d.clone()),
            None if disk_cache::disabled_by_env() => None,
            None => disk_cache::default_dir(),
        }
        .filter(|_| offered.contains(wgpu::Features::PIPELINE_CACHE))
        .and_then(|d| CacheFile::new(&d, &info));
        if cache_file.is_some() {
            want |= wgpu::Features::PIPELINE_CACHE;
        }
        if !opts.no_optional_features && !cfg!(target_arch = "wasm32") {
            for f in [
                wgpu::Features::SHADER_F16,
                wgpu::Features::SUBGROUP,
                wgpu::Features::SHADER_INT64,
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
        if let Some(l) = opts.max_buffer_size {
            limits.max_buffer_size = limits.max_buffer_size.min(l);
        }
        check_limits(&info, &limits)?;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("drnet-wgpu"),
                required_features: want,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|source| Error::RequestDevice { adapter: describe(&info), source })?;
        let mut gpu = Self::from_device(device, queue, info);
        if let Some(file) = cache_file {
            let data = file.load();
            let loaded = data.as_deref().map(disk_cache::fnv1a);
            // SAFETY: the data is what `PipelineCache::get_data` returned on an adapter with the
            // same `pipeline_cache_key`, driver and engine (the file's key says so and its hash
            // that it is whole); wgpu checks its own header and the driver its own, and with
            // `fallback` a cache they refuse starts empty
            let cache = unsafe {
                gpu.device.create_pipeline_cache(&wgpu::PipelineCacheDescriptor { label: Some("drnet-wgpu"), data: data.as_deref(), fallback: true })
            };
            gpu.pipelines = PipelineCache::with_driver_cache(Some(cache));
            gpu.cache_file = Some((file, Mutex::new(loaded)));
        }
        gpu.catch_errors();
        if gpu.info.backend == wgpu::Backend::Gl && !gpu.writes_every_layer().await? {
            return Err(Error::AdapterTooWeak {
                adapter: gpu.describe(),
                what: "a kernel's writes to a 3D storage texture reach its first layer only (wgpu 30's GL backend \
                       binds a 3D storage texture view as a single layer: glBindImageTexture with layered = false), \
                       and every activation of the engine is a 3D storage texture written by its kernels. Use a \
                       Vulkan, Metal or DX12 adapter (without a GPU: Mesa's lavapipe, `apt-get install \
                       mesa-vulkan-drivers`)"
                    .into(),
            });
        }
        Ok(gpu)
    }

    /// Whether one dispatch's writes reach every layer of a 3D storage texture: a kernel
    /// stores `z + 1` into each texel of a 1 x 1 x 2 rgba32float texture, which is read back.
    /// False on wgpu 30's GL backend (layer 1 keeps its zeros), which [`Gpu::new`] refuses
    /// with that reason; true on the Vulkan drivers the engine is tested on.
    pub async fn writes_every_layer(&self) -> Result<bool> {
        const PROBE: &str = "@group(0) @binding(0) var dst: texture_storage_3d<rgba32float, write>;
            @compute @workgroup_size(1) fn main(@builtin(global_invocation_id) id: vec3<u32>) {
                textureStore(dst, id, vec4<f32>(f32(id.z) + 1.0));
            }";
        let readback = self.scoped("probing 3D storage texture writes", || {
            let d = &self.device;
            let texture = d.create_texture(&wgpu::TextureDescriptor {
                label: Some("layer probe"),
                size: wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 2 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D3,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            });
            let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("layer probe"),
                source: wgpu::ShaderSource::Wgsl(PROBE.into()),
            });
            let pipeline = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("layer probe"),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
            let view = texture.create_view(&Default::default());
            let bind_group = d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("layer probe"),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &[wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&view) }],
            });
            let row = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
            let readback = d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("layer probe readback"),
                size: 2 * row as u64,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            let mut enc = d.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&pipeline);
                pass.set_bind_group(0, &bind_group, &[]);
                pass.dispatch_workgroups(1, 1, 2);
            }
            enc.copy_texture_to_buffer(
                texture.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: &readback,
                    layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(1) },
                },
                wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 2 },
            );
            self.queue.submit([enc.finish()]);
            Ok(readback)
        })?;
        let bytes = map_read_async(self, &readback).await?;
        let texel = |layer: usize| -> [f32; 4] { bytemuck::pod_read_unaligned(&bytes[layer * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as usize..][..16]) };
        Ok(texel(0) == [1.0; 4] && texel(1) == [2.0; 4])
    }

    /// Wraps a device and queue the application already has. The engine uses the optional
    /// features the device was created with and respects its limits. The device keeps the
    /// application's uncaptured-error handler and lost callback (the engine's allocations are
    /// checked through error scopes either way); [`Gpu::catch_errors`] installs the engine's.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Gpu {
        let f = device.features();
        let features = EngineFeatures {
            shader_f16: f.contains(wgpu::Features::SHADER_F16),
            subgroups: f.contains(wgpu::Features::SUBGROUP),
            shader_int64: f.contains(wgpu::Features::SHADER_INT64),
            timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
            timestamps_in_passes: f.contains(
                wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES,
            ),
        };
        let limits = device.limits();
        let memory = DeviceMemory {
            max_allocation: limits.max_buffer_size,
            device_heap: vulkan_device_heap(&device),
            host_memory: info.device_type == wgpu::DeviceType::Cpu,
        };
        Gpu {
            device,
            queue,
            info,
            limits,
            features,
            pipelines: Default::default(),
            placeholder: OnceLock::new(),
            memory,
            faults: Default::default(),
            cache_file: None,
        }
    }

    /// The pipeline cache file of this device ([`crate::gpu::disk_cache`]), if it has one.
    pub fn pipeline_cache_file(&self) -> Option<&std::path::Path> {
        self.cache_file.as_ref().map(|(f, _)| f.path.as_path())
    }

    /// Saves the driver's pipeline cache to its file when it holds something the file does not
    /// (`Ok(true)` when written). [`Gpu`] does it when dropped; call it to save earlier.
    pub fn save_pipeline_cache(&self) -> std::io::Result<bool> {
        let (Some((file, saved)), Some(cache)) = (&self.cache_file, self.pipelines.driver_cache()) else {
            return Ok(false);
        };
        if self.pipelines.created() == 0 {
            return Ok(false);
        }
        let Some(data) = cache.get_data() else {
            return Ok(false);
        };
        let hash = disk_cache::fnv1a(&data);
        let mut saved = saved.lock().unwrap_or_else(|e| e.into_inner());
        if *saved == Some(hash) || data.len() > disk_cache::MAX_PAYLOAD {
            return Ok(false);
        }
        file.store(&data)?;
        *saved = Some(hash);
        Ok(true)
    }

    /// Makes wgpu's errors outside an error scope and the device's loss values instead of a
    /// panic (wgpu's default handler aborts the process): they are kept and returned by
    /// [`Gpu::check`] (which [`Gpu::wait`] calls) as [`Error::Device`] and
    /// [`Error::DeviceLost`]. [`Gpu::new`] devices have it on; it replaces the handler and
    /// lost callback of a device from [`Gpu::from_device`].
    pub fn catch_errors(&self) {
        let faults = self.faults.clone();
        self.device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            log::info!("wgpu (returned as an error by the next check): {e}");
            let mut v = faults.uncaptured.lock().unwrap_or_else(|p| p.into_inner());
            if v.len() < 16 {
                v.push(one_line(&e.to_string()));
            }
        }));
        let faults = self.faults.clone();
        self.device.set_device_lost_callback(move |reason, message| {
            let what = if message.is_empty() { format!("{reason:?}") } else { format!("{reason:?}: {message}") };
            *faults.lost.lock().unwrap_or_else(|p| p.into_inner()) = Some(what);
        });
    }

    /// Why the device was lost, if it was (with [`Gpu::catch_errors`] on).
    pub fn lost(&self) -> Option<String> {
        self.faults.lost.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// [`Error::DeviceLost`] once the device is lost; else the first error wgpu reported
    /// outside an error scope since the last check ([`Gpu::catch_errors`]), as
    /// [`Error::Device`].
    pub fn check(&self) -> Result<()> {
        if let Some(reason) = self.lost() {
            return Err(Error::DeviceLost { adapter: self.describe(), reason });
        }
        let errors = std::mem::take(&mut *self.faults.uncaptured.lock().unwrap_or_else(|p| p.into_inner()));
        match errors.first() {
            Some(e) => Err(Error::Device { what: "running".into(), detail: e.clone() }),
            None => Ok(()),
        }
    }

    /// Runs `f` (which creates resources or records and submits work) inside wgpu error scopes
    /// for out-of-memory, validation and internal errors, and returns what they caught as an
    /// [`Error::Device`] naming `what` ("allocating the graph for 960x544"), so a device that
    /// refuses an allocation is an error value and never a panic. An error `f` returns itself
    /// comes first. The scopes belong to this thread (wgpu's error scopes are thread-local).
    ///
    /// In a browser (wasm32) a scope's answer comes only through the event loop, which this
    /// cannot wait for: there `f` runs with no scope, and what the browser reports reaches
    /// [`Gpu::check`] (the next [`Gpu::wait`]) through the uncaptured-error handler.
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        if cfg!(target_arch = "wasm32") {
            let result = f()?;
            self.check().map_err(|e| match e {
                Error::Device { detail, .. } => Error::Device { what: what.to_string(), detail },
                e => e,
            })?;
            return Ok(result);
        }
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let internal = self.device.push_error_scope(wgpu::ErrorFilter::Internal);
        let result = f();
        // popped in reverse order of pushing
        let caught = [internal.pop(), validation.pop(), oom.pop()].map(pollster::block_on);
        let result = result?;
        self.check_lost()?;
        // the out-of-memory error first: a failed allocation causes validation errors after it
        match caught.into_iter().rev().flatten().next() {
            None => Ok(result),
            Some(e) => {
                let detail = match &e {
                    wgpu::Error::OutOfMemory { .. } => format!(
                        "out of device memory on '{}' (run at a smaller size or --scale, use weights with a \
                         smaller maxdisp, or a device with more memory)",
                        self.describe()
                    ),
                    e => one_line(&e.to_string()),
                };
                Err(Error::Device { what: what.to_string(), detail })
            }
        }
    }

    fn check_lost(&self) -> Result<()> {
        match self.lost() {
            Some(reason) => Err(Error::DeviceLost { adapter: self.describe(), reason }),
            None => Ok(()),
        }
    }

    /// What the device can give ([`crate::gpu::memory`]).
    pub fn memory(&self) -> &DeviceMemory {
        &self.memory
    }

    /// Checks that `need` fits: its largest allocation under the device's largest, its total
    /// under `cap` (a limit the user set) and under what the device has
    /// ([`DeviceMemory::available`]: on a device with a fixed heap less `in_use`, the bytes
    /// this process holds besides `need` once `need.freed` is freed; host memory gets
    /// `need.freed` back). Else [`Error::OutOfMemory`] naming the need, the
    /// limit and `hint` (what to do), before anything is allocated.
    pub fn check_memory(&self, need: &MemoryNeed, in_use: u64, cap: Option<u64>, hint: &str) -> Result<()> {
        let fail = |need_bytes: u64, of: String, limit: String, limit_bytes: u64| {
            Err(Error::OutOfMemory { what: need.what.clone(), need_bytes, of, limit, limit_bytes, hint: hint.to_string() })
        };
        let (largest_what, largest) = &need.largest;
        if *largest > self.memory.max_allocation {
            return fail(
                *largest,
                format!("in one allocation for its {largest_what}"),
                format!("the largest single allocation of '{}'", self.describe()),
                self.memory.max_allocation,
            );
        }
        let total = need.bytes();
        let of = format!("of device memory ({})", need.parts_text());
        if let Some(c) = cap {
            if total > c {
                return fail(total, of, "the memory cap set (--max-memory)".into(), c);
            }
        }
        if let Some((avail, limit)) = self.memory.available() {
            // host memory available now already excludes what this process holds, and gets
            // back what the work frees first
            let avail = if self.memory.host_memory { avail.saturating_add(need.freed) } else { avail.saturating_sub(in_use) };
            if total > avail {
                return fail(total, of, limit, avail);
            }
        }
        Ok(())
    }

    /// Whether kernels may use subgroup operations: the feature is on and subgroups have at
    /// least the 8 lanes the kernels share data across.
    pub fn use_subgroups(&self) -> bool {
        self.features.subgroups && self.info.subgroup_min_size >= 8
    }

    /// Whether storage-buffer loads and stores go 64 bits a component (`u64`, two f32 a
    /// component): on CPU drivers, where lavapipe compiles every lane-varying storage-buffer
    /// access as a loop over the lanes with a branch per lane and per component, so a
    /// `vec4<u64>` moves twice the data of a `vec4<f32>` for the same code (measured:
    /// docs/performance.md, "The GEMM's loads, revisited"). GPUs keep 32-bit accesses (not
    /// measured there).
    pub fn wide_memory_ops(&self) -> bool {
        self.features.shader_int64 && self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// The `// #if` names of the convolution and Winograd GEMM shader for this device.
    pub fn conv_defines(&self) -> &'static [&'static str] {
        match (self.use_subgroups(), self.wide_memory_ops()) {
            (true, true) => &["SUBGROUPS", "INT64"],
            (true, false) => &["SUBGROUPS"],
            (false, true) => &["INT64"],
            (false, false) => &[],
        }
    }

    pub fn describe(&self) -> String {
        describe(&self.info)
    }

    /// [`describe_with_driver`] of this device's adapter.
    pub fn describe_with_driver(&self) -> String {
        describe_with_driver(&self.info)
    }

    /// Whether this device runs on the project's lavapipe ([`crate::gpu::driver`]).
    pub fn on_project_driver(&self) -> bool {
        driver::is_project_adapter(&self.info)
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

    /// Blocks until all submitted work is done; then [`Gpu::check`]: a lost device or an
    /// error wgpu reported outside a scope is an error here.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Gpu(format!("waiting for the device: {e}")))?;
        self.check()
    }
}

/// Maps a MAP_READ buffer and returns its bytes. Blocks.
pub fn map_read(gpu: &Gpu, buffer: &wgpu::Buffer) -> Result<Vec<u8>> {
    pollster::block_on(map_read_async(gpu, buffer))
}

/// [`map_read`] without blocking: every readback of the engine comes here. On native targets
/// it waits for the device, which answers the map then (or a moment later, when another
/// thread's wait collected the answer), so the future is ready at once or soon; in a browser
/// the map is answered through the event loop, which awaiting it yields to.
pub async fn map_read_async(gpu: &Gpu, buffer: &wgpu::Buffer) -> Result<Vec<u8>> {
    let slice = buffer.slice(..);
    let (tx, rx) = answer();
    slice.map_async(wgpu::MapMode::Read, move |r| tx.send(r));
    gpu.wait()?;
    rx.await
        .ok_or_else(|| Error::Gpu("buffer mapping was never answered".into()))?
        .map_err(|e| Error::Gpu(format!("mapping a readback buffer: {e}")))?;
    let bytes = slice
        .get_mapped_range()
        .map_err(|e| Error::Gpu(format!("reading a mapped buffer: {e}")))?
        .to_vec();
    buffer.unmap();
    Ok(bytes)
}

/// What a callback sends once and a future waits for: `None` when the sender is dropped
/// unsent (a callback wgpu drops without calling).
struct Slot<T> {
    value: Option<T>,
    closed: bool,
    waker: Option<std::task::Waker>,
}

type Shared<T> = Arc<Mutex<Slot<T>>>;

struct AnswerTx<T>(Shared<T>);
struct AnswerRx<T>(Shared<T>);

fn answer<T>() -> (AnswerTx<T>, AnswerRx<T>) {
    let s = Arc::new(Mutex::new(Slot { value: None, closed: false, waker: None }));
    (AnswerTx(s.clone()), AnswerRx(s))
}

impl<T> AnswerTx<T> {
    fn send(self, value: T) {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).value = Some(value);
        // (dropping self closes the slot and wakes the receiver)
    }
}

impl<T> Drop for AnswerTx<T> {
    fn drop(&mut self) {
        let mut s = self.0.lock().unwrap_or_else(|p| p.into_inner());
        s.closed = true;
        if let Some(w) = s.waker.take() {
            w.wake();
        }
    }
}

impl<T> std::future::Future for AnswerRx<T> {
    type Output = Option<T>;
    fn poll(self: std::pin::Pin<&mut Self>, cx: &mut std::task::Context<'_>) -> std::task::Poll<Option<T>> {
        let mut s = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if s.value.is_some() || s.closed {
            return std::task::Poll::Ready(s.value.take());
        }
        s.waker = Some(cx.waker().clone());
        std::task::Poll::Pending
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The largest device-local heap of a Vulkan device, as its driver reports it (none in a
/// browser).
#[cfg(target_arch = "wasm32")]
fn vulkan_device_heap(_device: &wgpu::Device) -> Option<u64> {
    None
}

/// The largest device-local heap of a Vulkan device, as its driver reports it.
#[cfg(not(target_arch = "wasm32"))]
fn vulkan_device_heap(device: &wgpu::Device) -> Option<u64> {
    // SAFETY: the raw handles are only read (one property query); nothing is destroyed
    unsafe {
        let hal = device.as_hal::<wgpu::hal::api::Vulkan>()?;
        let props = hal.shared_instance().raw_instance().get_physical_device_memory_properties(hal.raw_physical_device());
        let n = (props.memory_heap_count as usize).min(props.memory_heaps.len());
        // VK_MEMORY_HEAP_DEVICE_LOCAL_BIT
        props.memory_heaps[..n].iter().filter(|h| h.flags.as_raw() & 1 != 0).map(|h| h.size).max()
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

impl Drop for Gpu {
    fn drop(&mut self) {
        let path = || self.pipeline_cache_file().map_or(String::new(), |p| p.display().to_string());
        match self.save_pipeline_cache() {
            Ok(true) => log::info!("pipeline cache saved to {}", path()),
            Ok(false) => {}
            Err(e) => log::warn!("pipeline cache {}: not saved ({e})", path()),
        }
    }
}
