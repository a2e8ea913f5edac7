//! The GPU-resident path: images from the application's textures, results into its buffers,
//! equal to the host path.

mod common;
use common::*;
use std::path::Path;
use std::sync::Arc;

use drnet_wgpu::gpu::run;
use drnet_wgpu::{Engine, Gpu, InferOptions, OutputBuffers, RgbImage};

fn texture(gpu: &Gpu, w: u32, h: u32, rgba: &[u8]) -> wgpu::Texture {
    use wgpu::util::DeviceExt;
    gpu.device.create_texture_with_data(
        &gpu.queue,
        &wgpu::TextureDescriptor {
            label: Some("app image"),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8Unorm,
            usage: wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        rgba,
    )
}

fn read(gpu: &Gpu, b: &wgpu::Buffer) -> Vec<f32> {
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: b.size(),
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(b, 0, &staging, 0, b.size());
    gpu.queue.submit([enc.finish()]);
    bytemuck::cast_slice(&drnet_wgpu::gpu::tensor::map_read(gpu, &staging).unwrap()).to_vec()
}

#[test]
fn textures_in_buffers_out_equals_host_path() {
    let gpu = Arc::new(Gpu::from_env().unwrap());
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_refine.weights.safetensors");
    let engine = Engine::from_file(gpu.clone(), &weights).unwrap();
    let (w, h) = (61u32, 45u32);
    let mut r = rng(3);
    let l8: Vec<u8> = uniform(&mut r, (w * h * 3) as usize).iter().map(|v| ((v + 1.0) * 127.5) as u8).collect();
    // right view: the left shifted by 2 px
    let mut r8 = l8.clone();
    for y in 0..h as usize {
        for x in 0..w as usize {
            let sx = (x + 2).min(w as usize - 1);
            r8[(y * w as usize + x) * 3..][..3].copy_from_slice(&l8[(y * w as usize + sx) * 3..][..3]);
        }
    }
    let rgba = |rgb: &[u8]| -> Vec<u8> { rgb.chunks(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect() };
    let (lt, rt) = (texture(&gpu, w, h, &rgba(&l8)), texture(&gpu, w, h, &rgba(&r8)));
    let buffer = |label| {
        let b = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: 4 * (w * h) as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        gpu.queue.write_buffer(&b, 0, bytemuck::cast_slice(&vec![f32::NAN; (w * h) as usize]));
        b
    };
    let (disp, occ, conf, right) = (buffer("disparity"), buffer("occlusion"), buffer("confidence"), buffer("right disparity"));
    let view = |t: &wgpu::Texture| t.create_view(&Default::default());
    let only = |d| OutputBuffers { disparity: d, occlusion: None, confidence: None, disparity_right: None };
    let all = OutputBuffers { disparity: &disp, occlusion: Some(&occ), confidence: Some(&conf), disparity_right: Some(&right) };
    engine.infer_gpu(&view(&lt), &view(&rt), w, h, all).unwrap();
    let (gd, go, gc, gr) = (read(&gpu, &disp), read(&gpu, &occ), read(&gpu, &conf), read(&gpu, &right));
    let (li, ri) = (RgbImage::from_rgb8(w as usize, h as usize, &l8).unwrap(), RgbImage::from_rgb8(w as usize, h as usize, &r8).unwrap());
    let host = engine.infer(&li, &ri, &InferOptions { confidence: true, right_disparity: true, ..Default::default() }).unwrap();
    // the sampler's unorm8 -> float conversion may differ from byte / 255 in the last bit,
    // and the network amplifies that: outputs agree within the bound the network has
    // against PyTorch
    assert_close("disparity", &gd, &host.disparity, 1e-4);
    assert_close("occlusion", &go, host.occlusion.as_ref().unwrap(), 1e-4);
    assert_close("confidence", &gc, host.confidence.as_ref().unwrap(), 1e-4);
    assert_close("right disparity", &gr, host.disparity_right.as_ref().unwrap(), 1e-4);
    // with the post-processing (sub-pixel refinement, median filter) the texture path
    // processes too
    let f = drnet_wgpu::ops::median::MedianFilter::new(5).unwrap();
    let filtered = Engine::from_file(gpu.clone(), &weights).unwrap().with_subpixel(true).with_median(Some(f));
    let disp_f = buffer("filtered disparity");
    filtered.infer_gpu(&view(&lt), &view(&rt), w, h, only(&disp_f)).unwrap();
    let host_f = filtered.infer(&li, &ri, &Default::default()).unwrap();
    // the sub-pixel choice and the median's selection are discontinuous, so the texture path's
    // last-bit input differences can move a filtered pixel by a fraction of a pixel (one of
    // 2,745 by 0.26 px against the host path): the filtered answer is checked against the CPU
    // reference filters applied to this path's own unfiltered answer, as tests/model.rs checks
    // the host path's (at most 0.5 % of the pixels off, none unwritten)
    use drnet_wgpu::ops::median::BRACKET;
    use drnet_wgpu::reference::{median::weighted_median, subpixel::refine};
    let got_f = read(&gpu, &disp_f);
    let want_f = weighted_median(&refine(&gd, &li.data, &ri.data, h, w), &li.data, h, w, f);
    let off = got_f.iter().zip(&want_f).filter(|(a, b)| (*a - *b).is_nan() || (*a - *b).abs() > 1e-3 + BRACKET).count();
    assert!(off * 200 <= got_f.len(), "filtered disparity: {off} of {} pixels differ from the reference filters", got_f.len());
    let moved = got_f.iter().zip(&gd).filter(|(a, b)| (*a - *b).abs() > 1e-4).count();
    assert!(moved * 20 > got_f.len(), "the post-processing hardly changed the answer ({moved} pixels)");
    assert!(rel_l2(&host_f.disparity, &host.disparity) > 1e-4, "the post-processing changed nothing");
    // a buffer that is too small is refused
    let small = gpu.device.create_buffer(&wgpu::BufferDescriptor { label: None, size: 16, usage: wgpu::BufferUsages::STORAGE, mapped_at_creation: false });
    assert!(engine.infer_gpu(&view(&lt), &view(&rt), w, h, only(&small)).is_err());
    // the automatic scale chooses from answers read back: the texture path refuses it
    let auto = Engine::from_file(gpu.clone(), &weights).unwrap().with_auto_scale(true);
    let e = auto.infer_gpu(&view(&lt), &view(&rt), w, h, only(&disp)).unwrap_err();
    assert!(e.to_string().contains("automatic scale"), "{e}");
}

/// normalize_pad_texture against the CPU reference, with padding, at the image's size and resized.
#[test]
fn normalize_pad_from_a_texture() {
    use drnet_wgpu::ops::image::{normalize_pad_texture, IMAGENET_MEAN, IMAGENET_STD};
    let gpu = Gpu::from_env().unwrap();
    let (w, h, wp, hp) = (13u32, 7u32, 32u32, 16u32);
    let mut r = rng(9);
    let rgb: Vec<u8> = uniform(&mut r, (w * h * 3) as usize).iter().map(|v| ((v + 1.0) * 127.5) as u8).collect();
    let rgba: Vec<u8> = rgb.chunks(3).flat_map(|p| [p[0], p[1], p[2], 7]).collect();
    let tex = texture(&gpu, w, h, &rgba);
    let out = drnet_wgpu::Tensor::new(&gpu, drnet_wgpu::Shape::map(3, hp, wp), "input").unwrap();
    out.poison(&gpu);
    let op = normalize_pad_texture(&gpu, &tex.create_view(&Default::default()), w, h, (h, w), (&out).into(), IMAGENET_MEAN, IMAGENET_STD).unwrap();
    run(&gpu, &[&op]).unwrap();
    let unit = drnet_wgpu::reference::image::u8_to_unit(&rgb);
    let want = drnet_wgpu::reference::image::normalize_pad(&unit, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
    assert_close("normalize_pad_texture", &out.read(&gpu).unwrap(), &want, 1e-6);
    // resized on the way in (the network at a scale), as the buffer path resizes
    let (fh, fw) = (11u32, 20u32);
    let out = drnet_wgpu::Tensor::new(&gpu, drnet_wgpu::Shape::map(3, hp, wp), "input").unwrap();
    out.poison(&gpu);
    let op = normalize_pad_texture(&gpu, &tex.create_view(&Default::default()), w, h, (fh, fw), (&out).into(), IMAGENET_MEAN, IMAGENET_STD).unwrap();
    run(&gpu, &[&op]).unwrap();
    let resized = drnet_wgpu::reference::image::resize(&unit, 3, h, w, fh, fw);
    let want = drnet_wgpu::reference::image::normalize_pad(&resized, fh, fw, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
    assert_close("normalize_pad_texture resized", &out.read(&gpu).unwrap(), &want, 1e-5);
}

/// An application that already has a wgpu device and queue hands them to the engine.
#[test]
fn engine_on_the_applications_own_device() {
    let adapter = drnet_wgpu::gpu::adapter::list_adapters().into_iter().next().expect("an adapter");
    let info = adapter.get_info();
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("the app's device"),
        required_features: wgpu::Features::empty(),
        required_limits: adapter.limits(),
        experimental_features: wgpu::ExperimentalFeatures::disabled(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    }))
    .unwrap();
    let gpu = Arc::new(Gpu::from_device(device, queue, info));
    assert!(!gpu.use_subgroups(), "the app asked for no optional features");
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_refine.weights.safetensors");
    let engine = Engine::from_file(gpu, &weights).unwrap();
    let mut r = rng(4);
    let img = |r: &mut rand::rngs::SmallRng| RgbImage::new(40, 30, uniform(r, 40 * 30 * 3).iter().map(|v| 0.5 + 0.5 * v).collect()).unwrap();
    let (l, rr) = (img(&mut r), img(&mut r));
    let out = engine.infer(&l, &rr, &Default::default()).unwrap();
    assert!(out.disparity.iter().all(|d| d.is_finite() && *d >= 0.0));
}
