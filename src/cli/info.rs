//! `drnet-wgpu info`: adapters, the chosen one's limits and features, and a weight file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use drnet_wgpu::gpu::adapter::{describe_with_driver, list_adapters};
use drnet_wgpu::gpu::driver::DriverSetup;
use drnet_wgpu::model::weights::in_file;
use drnet_wgpu::model::{Network, WeightFile};
use drnet_wgpu::{Gpu, GpuOptions};

use super::{adapter_choice, default_weight_candidates, mib, resolve_weights, CliError, CliResult};

const ABOUT: &str = "Adapters, the chosen adapter's limits and features, and a weight file's config and size";

const EXAMPLES: &str = "\
Examples:
  drnet-wgpu info
  drnet-wgpu info --adapter cpu
  drnet-wgpu info --weights tests/data/tiny_refine.weights.safetensors
  DRNET_ADAPTER=nvidia drnet-wgpu info";

#[derive(clap::Args, Debug)]
#[command(about = ABOUT, after_help = EXAMPLES)]
pub struct Args {
    /// Weight file to describe [default: weights/drnet-default.safetensors, when present]
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    #[command(flatten)]
    pub device: super::DeviceArgs,
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

fn print_adapters(choice_text: &str, adapter: Option<&str>) -> CliResult<()> {
    let adapters = list_adapters();
    say!("adapters found (best first):");
    if adapters.is_empty() {
        say!("  none");
    }
    for (i, a) in adapters.iter().enumerate() {
        let info = a.get_info();
        say!("  {i}: {}", describe_with_driver(&info));
    }
    match drnet_wgpu::gpu::driver::setup() {
        DriverSetup::Project(d) => say!("the project's lavapipe: Mesa {} from {} (DRNET_MESA=system: the installed driver only)", d.version, d.dir.display()),
        DriverSetup::Installed(why) => say!("the installed drivers ({why})"),
        DriverSetup::Refused(_) => {}
    }
    let gpu = Gpu::new(&GpuOptions { adapter: adapter_choice(adapter), ..Default::default() })?;
    say!("chosen ({choice_text}): {}", gpu.describe_with_driver());
    let l = &gpu.limits;
    say!("limits:");
    say!("  max_texture_dimension_3d              {}", l.max_texture_dimension_3d);
    say!("  max_buffer_size                       {} ({})", l.max_buffer_size, mib(l.max_buffer_size));
    say!(
        "  max_storage_buffer_binding_size       {} ({})",
        l.max_storage_buffer_binding_size,
        mib(l.max_storage_buffer_binding_size)
    );
    say!("  max_uniform_buffer_binding_size       {}", l.max_uniform_buffer_binding_size);
    say!("  max_compute_invocations_per_workgroup {}", l.max_compute_invocations_per_workgroup);
    let m = gpu.memory();
    say!("memory:");
    say!("  largest allocation                    {}", mib(m.max_allocation));
    say!("  device-local heap (driver)            {}", m.device_heap.map_or("not reported".to_string(), mib));
    if m.host_memory {
        let avail = drnet_wgpu::gpu::memory::host_available_bytes().map_or("not known".to_string(), mib);
        say!("  host memory available now             {avail} (a CPU adapter allocates host memory: runs are checked against this, not its heap)");
    }
    let f = &gpu.features;
    say!("features used:");
    say!("  shader f16   {}", yes(f.shader_f16));
    say!(
        "  subgroups    {} (sizes {}..{}{})",
        yes(f.subgroups),
        gpu.info.subgroup_min_size,
        gpu.info.subgroup_max_size,
        if f.subgroups && !gpu.use_subgroups() { "; not used by the kernels: fewer than 8 lanes" } else { "" }
    );
    say!(
        "  int64        {}{}",
        yes(f.shader_int64),
        if gpu.wide_memory_ops() { " (the Winograd GEMM moves its data 64 bits a component: a CPU adapter)" } else { "" }
    );
    say!(
        "  timestamps   {} (inside passes: {}; bench uses them when present)",
        yes(f.timestamps),
        yes(f.timestamps_in_passes)
    );
    // every kernel once against the CPU's answers: a driver computing wrong results is named here
    let report = gpu.self_check()?;
    say!("self-check: {report}");
    Ok(())
}

/// Dtype -> tensor count and bytes, from the file's safetensors header.
fn dtypes(bytes: &[u8]) -> BTreeMap<String, (usize, u64)> {
    let mut m = BTreeMap::new();
    if let Ok(st) = safetensors::SafeTensors::deserialize(bytes) {
        for (_, v) in st.tensors() {
            let e = m.entry(format!("{:?}", v.dtype()).to_lowercase()).or_insert((0, 0));
            e.0 += 1;
            e.1 += v.data().len() as u64;
        }
    }
    m
}

fn print_weights(path: &Path) -> CliResult<()> {
    let bytes = std::fs::read(path).map_err(|e| CliError::usage(format!("{}: {e}", path.display())))?;
    let file = WeightFile::from_bytes(&bytes).map_err(in_file(path))?;
    let net = Network::load(&file).map_err(in_file(path))?;
    let c = &file.config;
    say!("weights: {}", path.display());
    let types: Vec<String> =
        dtypes(&bytes).iter().map(|(k, (n, b))| format!("{k} ({n} tensors, {})", mib(*b))).collect();
    say!("  size on disk   {} ({} bytes); dtype {}", mib(bytes.len() as u64), bytes.len(), types.join(", "));
    say!(
        "  parameters     {} in the file ({:.2} M); {} after folding batch norm into the convolutions",
        file.parameter_count(),
        file.parameter_count() as f64 / 1e6,
        net.parameter_count()
    );
    say!("  config:");
    say!("    maxdisp          {} (fixed by these weights)", c.maxdisp);
    say!("    refinement       {}", if c.refinement { "yes (occlusion output)" } else { "no" });
    say!("    pooling          {}", c.pooling);
    say!("    feature_blocks   {:?}", c.feature_blocks);
    say!("    dilate_last_128  {}", c.dilate_last_128);
    say!("    filter_dilations {:?}", c.filter_dilations);
    say!("    refine_dilations {:?}", c.refine_dilations);
    say!("    bn_eps           {}", c.bn_eps);
    say!("    pad_multiple     {}", c.pad_multiple);
    if file.metadata.is_empty() {
        say!("  metadata: none");
    } else {
        say!("  metadata:");
        for (k, v) in &file.metadata {
            let v = if v.chars().count() > 200 { format!("{}...", v.chars().take(200).collect::<String>()) } else { v.clone() };
            say!("    {k} = {}", v.replace('\n', " "));
        }
    }
    Ok(())
}

pub fn run(args: Args) -> CliResult<()> {
    say!("drnet-wgpu {}", env!("CARGO_PKG_VERSION"));
    let choice_text = match (&args.device.adapter, std::env::var(drnet_wgpu::gpu::adapter::ADAPTER_ENV)) {
        (Some(a), _) => format!("--adapter {a}"),
        (None, Ok(v)) => format!("{}={v}", drnet_wgpu::gpu::adapter::ADAPTER_ENV),
        (None, Err(_)) => "auto".to_string(),
    };
    // the weight file is described even when no adapter can be opened
    let adapters = print_adapters(&choice_text, args.device.adapter.as_deref());
    match &args.weights {
        Some(p) => print_weights(&resolve_weights(Some(p))?)?,
        None => match resolve_weights(None) {
            Ok(p) => print_weights(&p)?,
            Err(_) => {
                let looked: Vec<String> = default_weight_candidates().iter().map(|p| p.display().to_string()).collect();
                say!("weights: default weights not found (looked for {}); pass --weights FILE", looked.join(", "));
            }
        },
    }
    adapters
}
