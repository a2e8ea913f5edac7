//! wgpu's other backends on this machine kind: its GL backend (on Mesa's llvmpipe) is refused
//! when the device opens, with the reason, and the probe behind that refusal passes on the
//! Vulkan drivers the suite runs on.

use drnet_wgpu::gpu::adapter::list_adapters;
use drnet_wgpu::{AdapterChoice, Error, Gpu, GpuOptions};

/// wgpu 30's GL backend binds a 3D storage texture view as one layer, so the engine's kernels
/// would write the first layer of each activation only (the self-check saw 11 of 17 kernel
/// runs keep NaN past layer 0 there). The engine says so when the device opens.
#[test]
fn gl_backend_is_refused_at_device_open_naming_what_it_lacks() {
    let gl = list_adapters().into_iter().any(|a| a.get_info().backend == wgpu::Backend::Gl);
    assert!(
        gl,
        "wgpu lists no GL adapter: its GL backend needs EGL and a GL driver (Debian: libegl1 libegl-mesa0 \
         libgl1-mesa-dri, which scripts/setup.sh installs)"
    );
    let opts = GpuOptions { adapter: AdapterChoice::Backend(wgpu::Backends::GL), ..Default::default() };
    match Gpu::new(&opts) {
        Err(e @ Error::AdapterTooWeak { .. }) => {
            let m = e.to_string();
            for part in ["(Gl, ", "first layer only", "glBindImageTexture with layered = false", "mesa-vulkan-drivers"] {
                assert!(m.contains(part), "{part:?} missing from: {m}");
            }
            assert!(!m.contains('\n'), "one line: {m}");
        }
        Err(e) => panic!("the GL backend failed otherwise: {e}"),
        Ok(gpu) => panic!(
            "'{}' opened: its 3D storage texture writes now reach every layer, so run the suite there \
             (DRNET_ADAPTER=gl) and drop the refusal",
            gpu.describe()
        ),
    }
}

/// The probe is not a refusal of everything: on the default adapter (lavapipe or SwiftShader
/// here) a dispatch's writes reach both layers.
#[test]
fn layer_probe_passes_on_the_default_adapter() {
    let gpu = Gpu::from_env().unwrap();
    assert!(pollster::block_on(gpu.writes_every_layer()).unwrap(), "on {}", gpu.describe());
}
