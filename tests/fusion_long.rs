//! Long runs: 2,000 frames through `fuse` and `reconstruct --rgbd` with the resident memory of
//! the process flat after the warm-up, and a block budget that fills half way through a run
//! without corrupting anything (every voxel of the volume against the CPU oracle).
//!
//! CI runs the 2,000 frames at 64x48 (the furnished room along a 40-degree handheld arc,
//! 3 cm voxels): per frame the same kernels, buffers and submissions as at any size, so a leak
//! of anything made per frame or per ICP iteration shows; `DRNET_LONG_RUN=320x240 cargo test
//! --release --test fusion_long -- --nocapture` runs them at another size (docs/fusion.md has
//! the figures of both). Memory is read from the run's `--json` (`memory.host_rss`: this
//! process's resident set, which on a CPU adapter holds the device's memory too).

use std::path::Path;

use drnet_synthetic::{default_intrinsics, room_path, room_scene, write_sequence};
use drnet_wgpu::fusion::reference as fref;
use drnet_wgpu::fusion::{DepthFrame, HostVolume, Intrinsics, TsdfParams, Volume};
use drnet_wgpu::Gpu;

mod common;
use common::cli::{ok, run, temp_dir};

const FRAMES: usize = 2000;

fn size() -> (u32, u32) {
    let v = std::env::var("DRNET_LONG_RUN").unwrap_or_default();
    let mut it = v.split('x').map(|s| s.trim().parse::<u32>());
    match (it.next(), it.next()) {
        (Some(Ok(w)), Some(Ok(h))) if w >= 32 && h >= 24 => (w, h),
        _ => (64, 48),
    }
}

fn room_poses(frames: usize) -> Vec<drnet_wgpu::fusion::trajectory::StampedPose> {
    room_path(40f64.to_radians()).poses(frames, 30.0, 0.0).unwrap()
}

fn params(budget: u32) -> TsdfParams {
    TsdfParams { voxel_size: 0.03, truncation: 0.12, depth_min: 0.1, depth_max: 5.0, weight_cap: 64.0, block_budget: budget }
}

/// Resident memory after the warm-up, its largest value after, and at the end (bytes), from a
/// run's JSON.
fn rss(j: &serde_json::Value) -> (u64, u64, u64) {
    let m = &j["memory"]["host_rss"];
    let g = |k: &str| m[k].as_u64().unwrap_or_else(|| panic!("memory.host_rss.{k} in {m}"));
    (g("warm_bytes"), g("max_after_warm_bytes"), g("end_bytes"))
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// 2,000 frames through both commands; the fuse run's budget (800 blocks, of the about 890 the
/// run would take) fills after about 1,100 frames. Flat: the resident set grows by less than
/// 16 MiB after the warm-up (a leak of one frame's buffers, 12 KiB at 64x48, or of a command
/// buffer or bind group a frame, would exceed that over 1,900 frames; below it is allocator
/// slack).
#[test]
fn two_thousand_frames_keep_memory_flat() {
    let (w, h) = size();
    let d = temp_dir(&format!("long-{w}x{h}"));
    let seq = d.join("seq");
    let k = default_intrinsics(w, h);
    let t = std::time::Instant::now();
    write_sequence(&seq, &room_scene(), &k, &room_poses(FRAMES), 5000.0, 2e-3, |_, _| {}).unwrap();
    println!("{FRAMES} frames of {w}x{h} written in {:.1} s", t.elapsed().as_secs_f64());
    let mib = |b: u64| b as f64 / 1048576.0;

    let json = d.join("fuse.json");
    let t = std::time::Instant::now();
    let o = run(&[&"fuse", &seq, &"--voxel", &"0.03", &"--depth-max", &"5", &"--blocks", &"800", &"--out", &d.join("fused"), &"--json", &json]);
    let stdout = ok(&o);
    let j = read_json(&json);
    assert_eq!(j["frames"].as_u64(), Some(FRAMES as u64));
    assert_eq!(j["blocks"]["allocated"].as_u64(), Some(800), "the budget fills: {}", j["blocks"]);
    assert!(j["blocks"]["not_allocated"].as_u64().unwrap() > 0 && j["frames_not_fused_whole"].as_u64().unwrap() > 0, "{j}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("the block budget is full") && stdout.contains("were not fused whole"), "{err}\n{stdout}");
    assert!(j["mesh"]["triangles"].as_u64().unwrap() > 1000, "{}", j["mesh"]);
    let (warm, max, end) = rss(&j);
    println!(
        "fuse, {FRAMES} frames {w}x{h}, budget full after about half: {:.1} s; resident {:.1} MiB after warm-up, at most {:.1}, {:.1} at the end ({:+.2} MiB); {} of 800 blocks, {} refused over {} frames",
        t.elapsed().as_secs_f64(),
        mib(warm),
        mib(max),
        mib(end),
        mib(end) - mib(warm),
        j["blocks"]["allocated"],
        j["blocks"]["not_allocated"],
        j["frames_not_fused_whole"]
    );
    assert!(max < warm + (16 << 20), "fuse: resident memory grew from {warm} to {max} bytes after the warm-up");

    let json = d.join("reconstruct.json");
    let t = std::time::Instant::now();
    ok(&run(&[&"reconstruct", &seq, &"--rgbd", &"--voxel", &"0.03", &"--depth-max", &"5", &"--blocks", &"4096", &"--out", &d.join("recon"), &"--json", &json]));
    let j = read_json(&json);
    assert_eq!(j["frames"].as_u64(), Some(FRAMES as u64));
    let fused = j["fused"].as_u64().unwrap();
    let (warm, max, end) = rss(&j);
    println!(
        "reconstruct --rgbd, {FRAMES} frames {w}x{h}: {:.1} s; {fused} fused, ATE {:.1} mm; resident {:.1} MiB after warm-up, at most {:.1}, {:.1} at the end ({:+.2} MiB); device {:.1} MiB",
        t.elapsed().as_secs_f64(),
        j["ate"]["rmse"].as_f64().unwrap_or(f64::NAN) * 1e3,
        mib(warm),
        mib(max),
        mib(end),
        mib(end) - mib(warm),
        mib(j["memory"]["device_bytes"].as_u64().unwrap())
    );
    // 1998 fused at ATE 30 mm when measured (64x48); an ICP that stopped its levels early
    // fused 1933 at 233 mm: the bounds catch a tracker that drifts over the long run
    let ate = j["ate"]["rmse"].as_f64().unwrap_or(f64::INFINITY);
    assert!(fused as usize >= FRAMES * 99 / 100 && ate < 0.06, "{fused} of {FRAMES} frames tracked and fused, ATE {:.1} mm", ate * 1e3);
    assert!(max < warm + (16 << 20), "reconstruct: resident memory grew from {warm} to {max} bytes after the warm-up");
}

/// The room's 64x48 frames fused on the GPU with a budget that fills at frame 150 of 300:
/// frames then have new blocks refused (counted, warned), and every block the volume holds is
/// the one the CPU oracle computes for it. The oracle is given the GPU's final set of blocks
/// up front (a budget of exactly them): a block the GPU holds was allocated at the first frame
/// that touched it (once the budget is full none is allocated again), so both integrate every
/// block from the same frames, and per frame the counts (touched, active, voxels updated) must
/// agree exactly and every voxel's weight bit for bit, its tsdf within 1e-5 (the integration
/// test's bound, tests/fusion_gpu.rs: a running weighted average does not let the device's
/// rounding differences grow).
#[test]
fn a_budget_filled_half_way_corrupts_nothing() {
    let gpu = std::sync::Arc::new(Gpu::from_env().expect("tests need a wgpu adapter"));
    let k: Intrinsics = default_intrinsics(64, 48);
    let poses = room_poses(300);
    let scene = room_scene();
    let frames: Vec<Vec<f32>> = poses.iter().map(|p| scene.render(&k, &p.pose).depth.data).collect();
    // the budget: the blocks the first 150 frames touch
    let mut seen = std::collections::HashSet::new();
    for (f, p) in frames.iter().zip(&poses).take(150) {
        seen.extend(fref::integrate::touched_blocks(&params(1 << 20), &DepthFrame::new(f), &k, &p.pose).unwrap());
    }
    let budget = seen.len() as u32;
    let mut vol = Volume::new(gpu, params(budget)).unwrap();
    let reports: Vec<_> = frames.iter().zip(&poses).map(|(f, p)| vol.integrate(&DepthFrame::new(f), &k, &p.pose).unwrap()).collect();
    let refused: usize = reports.iter().map(|r| r.refused).sum();
    let warned = reports.iter().filter(|r| r.warning().is_some()).count();
    assert!(reports.iter().all(|r| r.blocks <= budget as usize && r.overflow == 0));
    assert!(reports[..150].iter().all(|r| r.refused == 0) && refused > 0, "the budget fills after frame 150");
    assert_eq!(vol.block_count(), budget as usize);
    let gpu_blocks = vol.read_blocks().unwrap();
    let got = gpu_blocks.to_host(params(budget)).unwrap();
    let mut cpu = HostVolume::new(params(budget)).unwrap();
    cpu.allocate_blocks(gpu_blocks.keys.iter().copied());
    for (n, ((f, p), r)) in frames.iter().zip(&poses).zip(&reports).enumerate() {
        let want = fref::integrate(&mut cpu, &DepthFrame::new(f), &k, &p.pose).unwrap();
        assert_eq!((want.allocation.touched, want.allocation.active(), want.voxels_updated), (r.touched, r.active, r.voxels_updated), "frame {n}");
    }
    let mut worst = 0.0f32;
    for b in cpu.block_coords() {
        let (x, y) = (got.block(b).unwrap(), cpu.block(b).unwrap());
        for (i, (x, y)) in x.voxels.iter().zip(&y.voxels).enumerate() {
            assert!(x.weight.to_bits() == y.weight.to_bits(), "block {b:?} voxel {i}: GPU {x:?}, reference {y:?}");
            if y.weight > 0.0 {
                worst = worst.max((x.tsdf - y.tsdf).abs());
            }
        }
    }
    println!("budget {budget} blocks full after frame 150 of 300: {refused} blocks refused over {warned} frames; every voxel as the oracle's: tsdf within {worst:.1e}, weights equal");
    assert!(worst <= 1e-5, "tsdf off the oracle by {worst}");
}
