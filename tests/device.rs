//! Device selection, optional-feature fallbacks and tensors past the binding limits.

mod common;
use common::{assert_close, rng, uniform};
use drnet_wgpu::gpu::run;
use drnet_wgpu::ops::conv::{conv, ConvSpec, ConvWeights, GpuConvWeights};
use drnet_wgpu::{reference, AdapterChoice, Error, Gpu, GpuOptions, Shape, Tensor};

fn conv_case(gpu: &Gpu, s: Shape, seed: u64, cout: u32, dilation: u32) {
    let mut r = rng(seed);
    let cw = ConvWeights { cout, cin: s.c, k: [3, 3, 3], weight: uniform(&mut r, (cout * s.c * 27) as usize).iter().map(|v| v * 0.1).collect(), bias: Some(uniform(&mut r, cout as usize)) };
    let spec = ConvSpec::d3(3, 1, dilation, true);
    let x = uniform(&mut r, s.numel());
    let (want, so) = reference::conv::conv(&x, s, &cw, &spec, None);
    let input = Tensor::from_data(gpu, s, &x, "x").unwrap();
    let out = Tensor::new(gpu, so, "y").unwrap();
    out.poison(gpu);
    let w = GpuConvWeights::new(gpu, &cw).unwrap();
    run(gpu, &[&conv(gpu, (&input).into(), (&out).into(), &w, &spec, None, None).unwrap()]).unwrap();
    assert_close("conv3d", &out.read(gpu).unwrap(), &want, 1e-5);
}

#[test]
fn unknown_adapter_is_an_error_that_says_what_to_do() {
    let opts = GpuOptions { adapter: AdapterChoice::Name("no-such-adapter-xyz".into()), ..Default::default() };
    match Gpu::new(&opts) {
        // adapters exist (the tests run on one): the choice is bad usage, and the message
        // lists them instead of telling to install a driver
        Err(e @ Error::AdapterNotFound { .. }) => {
            let m = e.to_string();
            assert!(m.contains("no-such-adapter-xyz") && m.contains("0: ") && m.contains("drnet-wgpu info"), "{m}");
            assert!(!m.contains("mesa-vulkan-drivers"), "{m}");
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(g) => panic!("found adapter {}", g.describe()),
    }
}

#[test]
fn adapter_choice_parses() {
    assert_eq!("cpu".parse::<AdapterChoice>().unwrap(), AdapterChoice::Cpu);
    assert_eq!("Vulkan".parse::<AdapterChoice>().unwrap(), AdapterChoice::Backend(wgpu::Backends::VULKAN));
    assert_eq!("".parse::<AdapterChoice>().unwrap(), AdapterChoice::Auto);
    assert_eq!("LLVMpipe".parse::<AdapterChoice>().unwrap(), AdapterChoice::Name("llvmpipe".into()));
}

/// Without SUBGROUP (and f16, timestamps) the kernels take their plain paths.
#[test]
fn kernels_without_optional_features() {
    let gpu = Gpu::new(&GpuOptions { adapter: AdapterChoice::from_env(), no_optional_features: true, ..Default::default() }).unwrap();
    assert!(!gpu.use_subgroups() && !gpu.features.timestamps);
    conv_case(&gpu, Shape::new(32, 5, 9, 21), 1, 32, 2);
    // a narrow tile at dilation 1: the row-window pipeline
    conv_case(&gpu, Shape::new(12, 5, 9, 21), 3, 2, 1);
    // every kernel's self-check, on the shader variants without subgroup votes
    gpu.self_check().unwrap();
}

/// Activations are textures, so a tensor larger than the storage-buffer binding limit is
/// one tensor: here 2.4 MB through a device whose binding limit is lowered to 1 MiB.
#[test]
fn tensor_larger_than_the_binding_limit() {
    let gpu = Gpu::new(&GpuOptions { adapter: AdapterChoice::from_env(), max_storage_buffer_binding_size: Some(1 << 20), ..Default::default() }).unwrap();
    assert_eq!(gpu.limits.max_storage_buffer_binding_size, 1 << 20);
    let s = Shape::new(32, 8, 40, 60);
    assert!(s.bytes() > 2 * (1 << 20));
    conv_case(&gpu, s, 2, 32, 2);
}

/// A tensor past the 3D texture limit is refused with an error naming the sizes.
#[test]
fn tensor_past_the_texture_limit_is_an_error() {
    let gpu = Gpu::new(&GpuOptions { adapter: AdapterChoice::from_env(), max_texture_dimension_3d: Some(256), ..Default::default() }).unwrap();
    match Tensor::new(&gpu, Shape::new(64, 24, 16, 16), "cost volume") {
        Err(Error::TensorTooLarge { layers, limit, .. }) => assert_eq!((layers, limit), (16 * 24, 256)),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("a 384-layer texture was created under a 256 limit"),
    }
}
