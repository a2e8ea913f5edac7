//! Speed and memory of the GPU fusion volume on the synthetic table scene
//! (`drnet_synthetic::table_scene`, the scene `examples/synth_rgbd.rs` writes; 640x480,
//! f = 525, along `table_orbit`): ms per frame to allocate + integrate (wall clock of the whole
//! submission with its upload and report, and device time per stage), ms to raycast one view,
//! the read back + CPU marching cubes time, memory; and the blocks a 5 x 5 x 3 m room takes at
//! 1 cm (from the reference's allocation of views of it).
//!
//! `cargo bench --bench fusion [-- --frames N --voxel M --trunc VOXELS --budget BLOCKS
//! --only integrate,raycast,track,mesh,cpu --no-color --room]`; `DRNET_ADAPTER` picks the adapter.
//! Side by side with Open3D on the same frames: `synth_rgbd` writes them as a TUM folder,
//! `drnet-wgpu fuse --json` and `benches/fusion_open3d.py` fuse it (see docs/fusion.md).

use std::sync::Arc;
use std::time::Instant;

use drnet_wgpu::fusion::reference as fref;
use drnet_wgpu::fusion::icp::{IcpParams, LEVELS};
use drnet_wgpu::fusion::tracking::{ModelMaps, Tracker};
use drnet_wgpu::fusion::{DepthFrame, HostVolume, MeshParams, Pose, RaycastView, TsdfParams, Volume};
use drnet_wgpu::Gpu;

use drnet_wgpu::fusion::geom::add;
use drnet_synthetic::{default_intrinsics, look_at, table_orbit, table_scene, View};

/// User + system CPU time of this process (Linux), in seconds: with other jobs on the machine,
/// a CPU adapter's work per CPU-second tells changes apart better than the wall clock.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = stat.rfind(')').map_or("", |i| &stat[i + 2..]);
    let f: Vec<f64> = rest.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    // after the state field (not a number): utime is the 12th field, stime the 13th
    f.get(10).zip(f.get(11)).map_or(0.0, |(u, s)| (u + s) / 100.0)
}

/// Wall-clock milliseconds of each of `runs` calls of `f`.
fn times_ms(runs: usize, mut f: impl FnMut()) -> Vec<f64> {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// The blocks the reference's allocation gives for views of the inside of a 5 x 5 x 3 m room
/// (a box seen from within: floor, ceiling, four walls) at 1 cm: 40 views from the room's
/// middle, 8 directions at 5 heights of gaze (up to 69 degrees up and down, so the floor and
/// ceiling are seen whole), 640x480, f = 525 (about 63 x 49 degrees).
fn room_blocks() -> (usize, f64) {
    let (w, d, h) = (5.0, 5.0, 3.0);
    let k = default_intrinsics(640, 480);
    let p = TsdfParams { voxel_size: 0.01, truncation: 0.04, depth_min: 0.1, depth_max: 8.0, weight_cap: 64.0, block_budget: 1 << 22 };
    let mut vol = HostVolume::new(p).unwrap();
    let t = Instant::now();
    // world z up: the room is [0, w] x [0, d] x [0, h]
    let centre = [w / 2.0, d / 2.0, h / 2.0];
    for i in 0..8 {
        for pitch in [-1.2f64, -0.6, 0.0, 0.6, 1.2] {
            let a = i as f64 * std::f64::consts::FRAC_PI_4;
            let target = add(centre, [a.cos(), a.sin(), pitch.tan()]);
            let pose = look_at(centre, target, [0.0, 0.0, 1.0]).unwrap();
            let mut depth = vec![0.0f32; 640 * 480];
            for row in 0..480 {
                for col in 0..640 {
                    let dir = pose.rotate([(col as f64 - k.cx) / k.fx, (row as f64 - k.cy) / k.fy, 1.0]);
                    // exit distance from inside the box
                    let (lo, hi) = ([0.0, 0.0, 0.0], [w, d, h]);
                    let s = (0..3)
                        .filter(|&a| dir[a] != 0.0)
                        .map(|a| ((if dir[a] > 0.0 { hi[a] } else { lo[a] }) - centre[a]) / dir[a])
                        .fold(f64::INFINITY, f64::min);
                    depth[row * 640 + col] = s as f32; // camera z (the ray's z is 1)
                }
            }
            fref::allocate(&mut vol, &DepthFrame::new(&depth), &k, &pose).unwrap();
        }
    }
    (vol.block_count(), t.elapsed().as_secs_f64())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = arg(&args, "--frames", 30);
    let voxel: f32 = arg(&args, "--voxel", 0.002);
    let trunc: f32 = arg(&args, "--trunc", 4.0);
    let budget: u32 = arg(&args, "--budget", 1 << 16);
    let only: String = arg(&args, "--only", "integrate,raycast,track,mesh,cpu".to_string());
    let want = |stage: &str| only.split(',').any(|s| s == stage);
    let color = !args.iter().any(|a| a == "--no-color");
    let gpu = Arc::new(Gpu::from_env().expect("a wgpu adapter"));
    println!("adapter: {}", gpu.describe());
    let k = default_intrinsics(640, 480);
    let p = TsdfParams { voxel_size: voxel, truncation: trunc * voxel, depth_min: 0.1, depth_max: 3.0, weight_cap: 64.0, block_budget: budget };
    println!("scene: the synthetic table, {frames} views 640x480 f 525 along its orbit; voxel {} mm, truncation {} mm, budget {budget} blocks", voxel * 1e3, p.truncation * 1e3);

    let scene = table_scene();
    let t = Instant::now();
    let poses: Vec<Pose> = table_orbit().poses(frames, 30.0, 0.0).unwrap().into_iter().map(|s| s.pose).collect();
    let views: Vec<View> = poses.iter().map(|pose| scene.render(&k, pose)).collect();
    let colors: Vec<&[[f32; 3]]> = views.iter().map(|v| bytemuck::cast_slice(&v.color.data)).collect();
    println!("rendered {frames} frames in {:.1} s", t.elapsed().as_secs_f64());

    let t = Instant::now();
    let mut vol = Volume::new(gpu.clone(), p).unwrap();
    println!("volume created in {:.1} ms: {:?}", t.elapsed().as_secs_f64() * 1e3, vol.stats());
    vol.set_profiling(true);
    let (mut wall, mut stages) = (Vec::new(), [Vec::new(), Vec::new(), Vec::new()]);
    let mut cpu_s = 0.0;
    let (mut active, mut voxels) = (0usize, 0usize);
    for (i, (view, pose)) in views.iter().zip(&poses).enumerate() {
        let frame = DepthFrame { color: color.then_some(colors[i]), ..DepthFrame::new(&view.depth.data) };
        let (t, c) = (Instant::now(), cpu_seconds());
        let rep = vol.integrate(&frame, &k, pose).unwrap();
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if i > 0 {
            cpu_s += cpu_seconds() - c;
        }
        if let Some(w) = rep.warning() {
            println!("frame {i}: warning: {w}");
        }
        if i == 0 {
            println!("frame 0 (shader compile included): {ms:.1} ms, {rep:?}");
            continue;
        }
        wall.push(ms);
        if let Some(s) = rep.stage_ms {
            for (v, x) in stages.iter_mut().zip(s) {
                v.push(x);
            }
        }
        active += rep.active;
        voxels += rep.voxels_updated;
    }
    let n = wall.len().max(1);
    println!(
        "integrate (allocate + integrate), frames 1..{frames}: median {:.2} ms/frame wall (upload, one submission, report), \
         {:.1} CPU-ms/frame (both lavapipe threads; mean); {} active blocks and {} voxels updated a frame on average",
        median(&mut wall),
        cpu_s * 1e3 / n as f64,
        active / n,
        voxels / n
    );
    if !stages[0].is_empty() {
        let [a, b, c] = &mut stages;
        println!("  device time per stage, median: touch {:.2} ms, allocate {:.2} ms, integrate {:.2} ms", median(a), median(b), median(c));
    }
    let stats = vol.stats();
    println!(
        "memory: {} blocks of {} ({:.1} %); voxel atlases {:.1} MiB (12 B a voxel, 6144 B a block, allocated for the budget), \
         tables {:.2} MiB, frame buffers {:.2} MiB",
        stats.blocks,
        stats.block_budget,
        100.0 * stats.blocks as f64 / stats.block_budget as f64,
        stats.voxel_bytes as f64 / 1048576.0,
        stats.table_bytes as f64 / 1048576.0,
        stats.frame_bytes as f64 / 1048576.0
    );

    if want("raycast") {
    let mut view = RaycastView::new(gpu.clone(), &k).unwrap();
    let pose = poses[frames / 3];
    let t = Instant::now();
    vol.raycast_into(&mut view, &pose).unwrap();
    gpu.wait().unwrap();
    println!("raycast, first (shader compile included): {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let runs = arg(&args, "--raycasts", 5).max(1);
    let c = cpu_seconds();
    let mut times = times_ms(runs, || {
        vol.raycast_into(&mut view, &pose).unwrap();
        gpu.wait().unwrap();
    });
    let cpu_ms = (cpu_seconds() - c) * 1e3 / runs as f64;
    let hits = view.read().unwrap().depth.iter().filter(|&&d| d > 0.0).count();
    println!("raycast one 640x480 view: median {:.1} ms wall, {cpu_ms:.0} CPU-ms (mean of {runs}; {hits} pixels hit)", median(&mut times));
    let back = vol.to_host().unwrap();
    let t = Instant::now();
    let maps = fref::raycast(&back, &k, &pose).unwrap();
    let hits = maps.depth.iter().filter(|&&d| d > 0.0).count();
    println!("  the CPU reference's raycast of the same view (one thread): {:.1} ms ({hits} pixels hit)", t.elapsed().as_secs_f64() * 1e3);
    }
    if want("track") {
    // ICP of the next frame against the model raycast from this one's pose: per level the time
    // of one iteration's reduction (submission, device sums, read back), and a whole `track`
    let i = frames / 3;
    let mut view = RaycastView::new(gpu.clone(), &k).unwrap();
    vol.raycast_into(&mut view, &poses[i]).unwrap();
    let mut tracker = Tracker::new(gpu.clone(), &k, IcpParams::for_voxel(voxel)).unwrap();
    tracker.set_frame(&views[i + 1].depth.data).unwrap();
    let model = ModelMaps::from_view(&view, &poses[i]);
    tracker.track(&model, &poses[i]).unwrap();
    let runs = arg(&args, "--raycasts", 5).max(1) * 2;
    let mut times = times_ms(runs, || {
        tracker.set_frame(&views[i + 1].depth.data).unwrap();
        gpu.wait().unwrap();
    });
    println!("ICP pyramid of a frame (upload, bilateral filter, downsampling, vertex and normal maps): median {:.2} ms", median(&mut times));
    let mut line = String::new();
    for l in (0..LEVELS).rev() {
        let lk = tracker.level_intrinsics(l);
        let c = cpu_seconds();
        let mut times = times_ms(runs, || {
            tracker.reduce(l, &model, &poses[i]).unwrap();
        });
        let cpu_ms = (cpu_seconds() - c) * 1e3 / runs as f64;
        let least = times.iter().copied().fold(f64::INFINITY, f64::min);
        line += &format!("{}level {l} ({}x{}) {:.2} ms (least {least:.2}; {cpu_ms:.1} CPU-ms)", if line.is_empty() { "" } else { ", " }, lk.width, lk.height, median(&mut times));
    }
    println!("ICP reduction, one iteration (median of {runs}): {line}");
    let mut rep = None;
    let mut times = times_ms(runs, || rep = Some(tracker.track(&model, &poses[i]).unwrap()));
    let rep = rep.expect("at least one run");
    let (dt, dr) = drnet_wgpu::fusion::icp::pose_distance(&rep.pose, &poses[i + 1]);
    println!(
        "track frame {} against the model from frame {i}'s pose: median {:.1} ms ({} iterations; {} inliers of {} valid; error to the true pose {:.2} mm, {:.3} degrees)",
        i + 1,
        median(&mut times),
        rep.iterations,
        rep.inliers,
        rep.valid,
        dt * 1e3,
        dr
    );
    }
    if want("mesh") {

    let (mesh, [read_s, mesh_s]) = vol.extract_mesh_timed(&MeshParams::default()).unwrap();
    println!(
        "mesh: read back {:.1} ms + CPU marching cubes {:.1} ms = {:.1} ms; {} vertices, {} triangles",
        read_s * 1e3,
        mesh_s * 1e3,
        (read_s + mesh_s) * 1e3,
        mesh.vertex_count(),
        mesh.triangle_count()
    );
    let errs: Vec<f64> = mesh.positions.iter().map(|q| scene.signed_distance(q.map(f64::from)).abs()).collect();
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    println!("mesh vs the exact scene: rms |sdf| at the vertices {:.3} mm", rms * 1e3);
    }
    if want("cpu") {

    // the CPU reference (one thread) on the same frames, for scale
    let mut cpu = HostVolume::new(p).unwrap();
    let mut times = Vec::new();
    for (i, (view, pose)) in views.iter().zip(&poses).enumerate().take(4) {
        let frame = DepthFrame { color: Some(colors[i]), ..DepthFrame::new(&view.depth.data) };
        let t = Instant::now();
        fref::integrate(&mut cpu, &frame, &k, pose).unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    println!("CPU reference (one thread), frames 0..4: median {:.1} ms/frame", median(&mut times));
    }

    if args.iter().any(|a| a == "--room") {
        let (blocks, s) = room_blocks();
        let bytes = blocks as u64 * 6144;
        let need = Volume::memory_for(blocks as u32, gpu.limits.max_texture_dimension_3d).unwrap();
        println!(
            "room 5 x 5 x 3 m at 1 cm (40 views from its middle, reference allocation in {s:.1} s): {blocks} blocks, \
             voxels {:.0} MiB, volume with a budget of exactly that {:.0} MiB",
            bytes as f64 / 1048576.0,
            need as f64 / 1048576.0
        );
        let margin = Volume::memory_for(100_000, gpu.limits.max_texture_dimension_3d).unwrap();
        println!("  a budget of 100,000 blocks (furniture, margin): {:.0} MiB", margin as f64 / 1048576.0);
    }
}
