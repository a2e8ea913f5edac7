//! The multiply-add rate the adapter's compiler reaches on code that needs no memory at all:
//! a loop of independent `a = a * m + c` chains per lane, with K vec4 accumulators (on lavapipe
//! at 256 bits a vec4 is 4 AVX2 registers: K = 2 fits the 16 registers, K = 8 and 32 spill, as
//! the convolution tiles do), U multiply-adds per write of an accumulator (the loop-carried
//! value: lavapipe blends each write with the loop's lane mask; the GEMM's tile does 4 per
//! write), optionally with the multiplier shared by `subgroupBroadcast` as the convolution shares
//! its weights. A ceiling for every kernel of the engine on that adapter, to set beside a host
//! float32 matrix product (numpy's `a @ b`).
//!
//!     cargo bench --bench arith_peak
//!     LP_NATIVE_VECTOR_WIDTH=256 scripts/mesa.sh 25 -- cargo bench --bench arith_peak

use drnet_wgpu::Gpu;
use std::time::Instant;

/// The shader of K accumulators, U multiply-adds per accumulator write a loop step;
/// `broadcast`: the multiplier comes from lanes 0..3 by subgroupBroadcast each step (the device
/// must have subgroups).
fn shader(k: usize, u: usize, broadcast: bool) -> String {
    let mut s = String::from(
        "@group(0) @binding(0) var<storage, read_write> out: array<vec4<f32>>;\n\
         @group(0) @binding(1) var<uniform> n: vec4<u32>;\n\
         @compute @workgroup_size(64)\n\
         fn main(@builtin(global_invocation_id) gid: vec3<u32>) {\n\
         let c = vec4<f32>(0.999);\n\
         var m = vec4<f32>(1.0001 + f32(gid.x & 7u) * 1e-7);\n",
    );
    for i in 0..k {
        s += &format!("var a{i} = vec4<f32>(f32(gid.x) * 1e-6 + {i}.0);\n");
    }
    s += "for (var t = 0u; t < n.x; t++) {\n";
    if broadcast {
        s += "let mb = vec4<f32>(subgroupBroadcast(m.x, 0u), subgroupBroadcast(m.y, 1u), subgroupBroadcast(m.z, 2u), subgroupBroadcast(m.w, 3u));\n";
    } else {
        s += "let mb = m;\n";
    }
    for i in 0..k {
        let mut e = format!("a{i}");
        for _ in 0..u {
            e = format!("({e} * mb + c)");
        }
        s += &format!("a{i} = {e};\n");
    }
    s += "}\nvar sum = vec4<f32>(0.0);\n";
    for i in 0..k {
        s += &format!("sum += a{i};\n");
    }
    s += "out[gid.x] = sum;\n}\n";
    s
}

fn main() {
    let gpu = Gpu::from_env().expect("a device");
    println!("adapter: {}", gpu.describe());
    let groups = 1024u32;
    let iters = 2000u32;
    let out = gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some("out"), size: groups as u64 * 64 * 16, usage: wgpu::BufferUsages::STORAGE, mapped_at_creation: false });
    use wgpu::util::DeviceExt;
    let n = gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some("n"), contents: bytemuck::cast_slice(&[iters, 0, 0, 0]), usage: wgpu::BufferUsages::UNIFORM });
    let mut cases = vec![(2, 1, false), (8, 1, false), (32, 1, false), (8, 4, false), (32, 4, false)];
    if gpu.use_subgroups() {
        cases.extend([(32, 1, true), (32, 4, true)]);
    }
    for (k, u, broadcast) in cases {
        let module = gpu.device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some("peak"), source: wgpu::ShaderSource::Wgsl(shader(k, u, broadcast).into()) });
        let pipeline = gpu.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("peak"),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        let bind = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: out.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: n.as_entire_binding() },
            ],
        });
        let mut best = f64::MAX;
        // the first run compiles the shader
        for _ in 0..4 {
            let mut enc = gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&pipeline);
                pass.set_bind_group(0, &bind, &[]);
                pass.dispatch_workgroups(groups, 1, 1);
            }
            let t = Instant::now();
            gpu.queue.submit([enc.finish()]);
            gpu.wait().expect("wait");
            best = best.min(t.elapsed().as_secs_f64());
        }
        // a multiply and an add per component: 8 FLOP per vec4 multiply-add
        let flop = groups as f64 * 64.0 * iters as f64 * (k * u) as f64 * 8.0;
        let what = format!("{k:>2} vec4 accumulators, {u} multiply-add(s) a write{}", if broadcast { ", multiplier by subgroupBroadcast" } else { "" });
        println!("{what:<76} {:>8.1} ms {:>8.1} GFLOP/s", best * 1e3, flop / best / 1e9);
    }
}
