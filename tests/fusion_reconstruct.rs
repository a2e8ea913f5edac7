//! The reconstruction pipeline (`fusion::Reconstruction`): a stereo pair on the device through
//! the network into depth and weights equal to the CPU reference of the host path, and a
//! depth video tracked and fused, with a frame that fails to track reported and skipped
//! (nothing of it reaches the volume or the model maps), and a sequence folder run by
//! `Reconstruction::run` equal to the same frames given one by one. `cargo test --release
//! --test fusion_reconstruct -- --nocapture` prints the figures.

use std::path::Path;
use std::sync::{Arc, OnceLock};

use drnet_wgpu::fusion::reconstruction::PairTextures;
use drnet_wgpu::fusion::depth::DepthParams;
use drnet_wgpu::fusion::reference::stereo as sref;
use drnet_synthetic::{default_intrinsics, look_at, room_path, room_scene, write_sequence, StereoRender, ROOM_ORIGIN};
use drnet_wgpu::fusion::icp::{pose_distance, TrackFailure};
use drnet_wgpu::fusion::rgbd::RgbdOptions;
use drnet_wgpu::fusion::trajectory::{ate, DEFAULT_MAX_DT};
use drnet_wgpu::fusion::{Input, InputFrame, NetworkMaps, Poses, Reconstruction, ReconstructionParams, TsdfParams};
use drnet_wgpu::{Engine, Gpu, InferOptions};

mod common;

fn device() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::from_env() {
        Ok(g) => Arc::new(g),
        Err(e) => panic!("tests need a wgpu adapter: {e}"),
    })
    .clone()
}

fn tsdf(v: f32) -> TsdfParams {
    TsdfParams { voxel_size: v, truncation: 4.0 * v, depth_min: 0.1, depth_max: 8.0, weight_cap: 64.0, block_budget: 1 << 15 }
}

/// The depth videos of the room: 2 cm voxels (depth frames: the stereo rule is not used).
fn room_video_params() -> ReconstructionParams {
    ReconstructionParams::new(tsdf(0.02), DepthParams::new(0.1, 0.1, 8.0, 90.0))
}

/// Six poses evenly along a steady walk through the room, timestamped at 30 frames a second.
fn room_video_poses() -> Vec<drnet_wgpu::fusion::trajectory::StampedPose> {
    room_path(0.1).steady().poses(6, 30.0, 0.0).unwrap()
}

/// A stereo pair through `add_stereo_frame` (textures in, the network writing into the
/// reconstruction's buffers, the depth and weight kernels, no readback) gives the depth and
/// weights the CPU reference computes from the host path's disparity and occlusion
/// (`Engine::infer`): the same fused pixels, depth to 2 ulp, weights to 1e-5 (see
/// tests/fusion_stereo.rs). The tiny test weights (maxdisp 32) at 64x48 keep it quick; their
/// disparities are not meaningful, only equal.
#[test]
fn a_stereo_frame_on_the_device_equals_the_host_path() {
    let gpu = device();
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_refine.weights.safetensors");
    let engine = Engine::from_file(gpu.clone(), &weights).unwrap();
    let k = default_intrinsics(64, 48);
    let pose = room_path(0.1).pose(0.0).unwrap();
    let frame = room_scene().render_stereo(&k, 0.2, &pose, &StereoRender::default(), 0);
    // every rule on, the confidence's and the left-right check's too: the network writes
    // disparity, occlusion, confidence and the right view's disparity
    let depth = DepthParams { confidence_mask: Some(0.2), confidence_weight: true, lr_check: Some(2.0), ..DepthParams::new(0.2, 0.05, 50.0, 30.0) };
    let mut rec = Reconstruction::new(gpu.clone(), &k, ReconstructionParams::new(tsdf(0.05), depth)).unwrap();
    let tex = PairTextures::new(&gpu, k.width, k.height);
    tex.write(&gpu, &frame.left.color, &frame.right).unwrap();
    rec.stereo().poison();
    let out = rec.add_stereo_frame(&engine, &tex.left_view, &tex.right_view, 0.0, Some(pose)).unwrap();
    let got_d = rec.stereo().read_f32(&rec.stereo().depth).unwrap();
    let got_w = rec.stereo().read_f32(&rec.stereo().weight).unwrap();
    let host = engine.infer(&frame.left.color, &frame.right, &InferOptions { confidence: true, right_disparity: true, ..Default::default() }).unwrap();
    let maps = NetworkMaps { disparity: &host.disparity, occlusion: host.occlusion.as_deref(), confidence: host.confidence.as_deref(), disparity_right: host.disparity_right.as_deref() };
    let want_d = sref::depth(&maps, &k, &depth);
    // the view-angle weight's normals: the tracker's normal map of this depth (its pyramid's
    // agreement with the reference is tests/fusion_tracking.rs's)
    let normals = rec.tracker().read_level(0).unwrap().2;
    let want_w = sref::weight(&want_d, Some(&normals), host.occlusion.as_deref(), host.confidence.as_deref(), &k, &depth);
    let (mut fused, mut ed, mut ew) = (0, 0.0f32, 0.0f32);
    for i in 0..want_d.len() {
        assert!(got_d[i].is_finite() && got_w[i].is_finite(), "pixel {i} not written");
        assert_eq!(got_d[i] > 0.0, want_d[i] > 0.0, "pixel {i}");
        if want_d[i] > 0.0 {
            fused += 1;
            ed = ed.max((got_d[i] - want_d[i]).abs() / want_d[i]);
        }
        ew = ew.max((got_w[i] - want_w[i]).abs());
    }
    println!("device path vs host path: {fused} of {} pixels fused, depth {ed:.2e} relative, weight {ew:.2e}; {} voxels updated", want_d.len(), out.fusion.unwrap().voxels_updated);
    assert!(fused > 100, "only {fused} pixels fused: the test proves little");
    assert!(ed <= 2.5e-7 && ew < 1e-5);
    assert!(out.fused() && out.fusion.unwrap().voxels_updated > 0);
    assert!(out.tracking.is_none(), "a given pose is not tracked");
    // the same pair as host images: the same depth, bit for bit
    rec.stereo().poison();
    rec.add_stereo_pair(&engine, &frame.left.color, &frame.right, 1.0, Some(pose)).unwrap();
    let again = rec.stereo().read_f32(&rec.stereo().depth).unwrap();
    assert!(again.iter().zip(&got_d).all(|(a, b)| a.to_bits() == b.to_bits()), "add_stereo_pair differs from add_stereo_frame");
}

/// `Reconstruction::run` over an RGB-D folder (`Input`) is the pipeline the frames give one by
/// one: with `Poses::Track` the first frame at the folder's pose, the others tracked, the same
/// trajectory bit for bit, `each` called once a frame in order with the load timed, and the
/// trajectory error the ATE against the folder's poses; with `Poses::Given` the folder's poses
/// and no trajectory error (nothing was tracked).
#[test]
fn a_folder_run_is_the_frames_given_one_by_one() {
    let dir = common::TempDir::new("fusion-run");
    let k = default_intrinsics(96, 72);
    let poses = room_path(0.1).steady().poses(4, 30.0, 0.0).unwrap();
    write_sequence(dir.path(), &room_scene(), &k, &poses, 5000.0, 2e-3, |_, _| {}).unwrap();
    let input = Input::rgbd(dir.path(), &RgbdOptions { max_dt: DEFAULT_MAX_DT, ..Default::default() }).unwrap();
    let frames: Vec<usize> = (0..input.len()).collect();
    let params = ReconstructionParams::for_rgbd(tsdf(0.02));

    let mut run = Reconstruction::new(device(), &input.intrinsics(), params).unwrap();
    let mut seen = Vec::new();
    run.run(None, &input, &frames, Poses::Track, |rec, out| -> drnet_wgpu::Result<()> {
        assert_eq!(rec.frames().len(), out.index + 1);
        seen.push((out.index, out.ms.load));
        Ok(())
    })
    .unwrap();
    assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), frames);
    assert!(seen.iter().all(|s| s.1 > 0.0), "the load is timed: {seen:?}");

    let mut by_hand = Reconstruction::new(device(), &input.intrinsics(), params).unwrap();
    for &i in &frames {
        let InputFrame::Rgbd(f) = input.load(i).unwrap() else { panic!("an RGB-D folder") };
        let rgb = f.color.as_ref().map(|c| c.data.as_slice());
        by_hand.add_depth_frame(&f.depth.data, rgb, f.timestamp, (i == 0).then(|| f.pose.unwrap())).unwrap();
    }
    let (a, b) = (run.trajectory(), by_hand.trajectory());
    assert_eq!(a.len(), frames.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x.timestamp == y.timestamp && x.pose == y.pose), "the run's trajectory differs");
    let gt = input.ground_truth();
    let err = run.trajectory_error(&gt, DEFAULT_MAX_DT).unwrap().expect("tracked frames and ground truth");
    assert_eq!(err, ate(&a, &gt, DEFAULT_MAX_DT).unwrap());
    println!("run over {} frames: ATE {:.2} mm", frames.len(), err.rmse * 1e3);

    let mut given = Reconstruction::new(device(), &input.intrinsics(), params).unwrap();
    given.run(None, &input, &frames, Poses::Given, |_, _| -> drnet_wgpu::Result<()> { Ok(()) }).unwrap();
    assert!(given.trajectory().iter().zip(&gt).all(|(x, y)| x.pose == y.pose));
    assert!(given.frames().iter().all(|f| f.tracking.is_none()));
    assert_eq!(given.trajectory_error(&gt, DEFAULT_MAX_DT).unwrap(), None);
}

/// A depth video (exact depth of the room along a steady arc, 2.2 cm and 1.4 degrees a frame)
/// is tracked from the first frame's pose; one frame in the middle is a view from elsewhere
/// (the ceiling, from 1.5 m away) that cannot be matched to the model: it is reported as not
/// tracked, nothing of it is fused (the volume's blocks and the model maps stay as they were),
/// and the next frame is tracked against the model from the last good pose. Bound on the
/// trajectory: exact depth leaves the association's nearest-pixel error, under 0.1 mm a frame
/// at this resolution (tests/fusion_tracking.rs), and the model's own error (a fraction of a
/// 2 cm voxel, about 1 mm) which each frame's alignment inherits: 3 mm ATE with margin.
#[test]
fn a_depth_video_is_tracked_and_a_lost_frame_skipped() {
    let gpu = device();
    let k = default_intrinsics(128, 96);
    let scene = room_scene();
    let poses = room_video_poses();
    let mut rec = Reconstruction::new(gpu, &k, room_video_params()).unwrap();
    let mut fused_poses = Vec::new();
    for (i, sp) in poses.iter().enumerate() {
        let view = scene.render(&k, &sp.pose);
        let pose = (i == 0).then_some(sp.pose);
        let out = rec.add_depth_frame(&view.depth.data, Some(&view.color.data), sp.timestamp, pose).unwrap();
        assert!(out.fused(), "frame {i}: {:?}", out.failure());
        fused_poses.push(*sp);
        if i == 2 {
            // the lost frame
            let blocks = rec.volume().block_count();
            let before = rec.preview().read().unwrap();
            let away = look_at([ROOM_ORIGIN[0] - 1.5, ROOM_ORIGIN[1] + 1.2, 1.0], [ROOM_ORIGIN[0] - 1.4, ROOM_ORIGIN[1] + 1.3, 2.6], [1.0, 0.0, 0.0]).unwrap();
            let other = scene.render(&k, &away);
            let lost = rec.add_depth_frame(&other.depth.data, None, sp.timestamp + 0.01, None).unwrap();
            println!("lost frame: {}", lost.failure().map(|f| f.to_string()).unwrap_or_default());
            assert!(matches!(lost.failure(), Some(TrackFailure::TooFewInliers { .. } | TrackFailure::TooFar { .. } | TrackFailure::Degenerate { .. })), "{:?}", lost.tracking);
            assert!(lost.pose.is_none() && lost.fusion.is_none());
            assert_eq!(rec.volume().block_count(), blocks);
            let after = rec.preview().read().unwrap();
            assert!(before.depth.iter().zip(&after.depth).all(|(a, b)| a.to_bits() == b.to_bits()), "the model maps changed");
        }
    }
    assert_eq!(rec.frames().len(), 7);
    let traj = rec.trajectory();
    assert_eq!(traj.len(), 6, "the lost frame is not in the trajectory");
    let a = ate(&traj, &fused_poses, 0.005).unwrap();
    let worst = traj.iter().zip(&fused_poses).map(|(e, g)| pose_distance(&e.pose, &g.pose)).fold((0.0f64, 0.0f64), |m, d| (m.0.max(d.0), m.1.max(d.1)));
    println!("tracked 6 of 7 frames: ATE {:.2} mm (max {:.2} mm); largest pose error {:.2} mm, {:.3} degrees", a.rmse * 1e3, a.max * 1e3, worst.0 * 1e3, worst.1);
    assert!(a.rmse < 3e-3 && worst.0 < 5e-3 && worst.1 < 0.3, "{a:?} {worst:?}");
    // the mesh lies on the room's surfaces (exact distances): the bulk within a fraction of a voxel
    let mesh = rec.mesh(&Default::default()).unwrap();
    let mut d: Vec<f64> = mesh.positions.iter().map(|p| scene.closest_point(p.map(|v| v as f64)).distance).collect();
    d.sort_by(f64::total_cmp);
    let (med, p90) = (d[d.len() / 2], d[d.len() * 9 / 10]);
    println!("mesh: {} vertices, distance to the room's surface median {:.2} mm, 90 % {:.2} mm", d.len(), med * 1e3, p90 * 1e3);
    assert!(med < 2e-3 && p90 < 1e-2, "median {med}, 90 % {p90}");
}

#[test]
fn the_model_maps_at_the_frame_s_and_at_half_its_resolution_both_track() {
    let gpu = device();
    let k = default_intrinsics(128, 96);
    let scene = room_scene();
    let poses = room_video_poses();
    for level in [0, 1] {
        let params = ReconstructionParams { model_level: level, ..room_video_params() };
        let mut rec = Reconstruction::new(gpu.clone(), &k, params).unwrap();
        assert_eq!(rec.preview().intrinsics.width, 128 >> level);
        for (i, sp) in poses.iter().enumerate() {
            let view = scene.render(&k, &sp.pose);
            let out = rec.add_depth_frame(&view.depth.data, None, sp.timestamp, (i == 0).then_some(sp.pose)).unwrap();
            assert!(out.fused(), "model level {level}, frame {i}: {:?}", out.failure());
        }
        let a = ate(&rec.trajectory(), &poses, 0.005).unwrap();
        println!("model maps at level {level}: ATE {:.3} mm (max {:.3} mm)", a.rmse * 1e3, a.max * 1e3);
        assert!(a.rmse < 3e-3, "level {level}: {a:?}");
    }
    let params = ReconstructionParams { model_level: 3, ..room_video_params() };
    assert!(Reconstruction::new(gpu, &k, params).is_err(), "a level past the pyramid");
}

/// A stereo video is tracked on its depth before the occlusion mask, and fused with the mask:
/// exact disparities of the room with an occlusion map that masks a seeded 90 % of the left
/// 60 % of every frame (probability 0.9 there, 0.1 elsewhere). The tracker's finest level holds a
/// depth wherever the unmasked depth has one (its filter keeps every valid pixel valid), more
/// than twice the pixels fused; the fused pixels are the masked rule's; the frames are tracked.
/// Bound on the pose: the depth video's 3 mm (above), with margin for a model made of under half
/// of each view: 5 mm.
#[test]
fn a_stereo_video_is_tracked_on_its_depth_before_the_masks() {
    use rand::{rngs::SmallRng, Rng, SeedableRng};
    let k = default_intrinsics(96, 72);
    let (w, h) = (k.width as usize, k.height as usize);
    let baseline = 0.1;
    let depth = DepthParams { occlusion_weight: false, ..DepthParams::new(baseline, 0.1, 8.0, 90.0) };
    let mut rec = Reconstruction::new(device(), &k, ReconstructionParams::new(tsdf(0.02), depth)).unwrap();
    let mut rng = SmallRng::seed_from_u64(37);
    let poses = room_video_poses();
    for (i, sp) in poses.iter().take(3).enumerate() {
        let frame = room_scene().render_stereo(&k, baseline, &sp.pose, &StereoRender::default(), i as u64);
        let occlusion: Vec<f32> = (0..w * h).map(|p| if p % w < w * 6 / 10 && rng.gen_bool(0.9) { 0.9 } else { 0.1 }).collect();
        let maps = NetworkMaps { disparity: &frame.disparity.data, occlusion: Some(&occlusion), ..Default::default() };
        let out = rec.add_disparity_frame(maps, Some(&frame.left.color.data), sp.timestamp, (i == 0).then_some(sp.pose)).unwrap();
        let fused_depth = rec.stereo().read_f32(&rec.stereo().depth).unwrap();
        let want_fused = sref::depth(&maps, &k, &depth);
        assert!(fused_depth.iter().zip(&want_fused).all(|(a, b)| (*a > 0.0) == (*b > 0.0)), "frame {i}: the fused pixels are the masked rule's");
        let fused = want_fused.iter().filter(|&&z| z > 0.0).count();
        let unmasked = sref::depth(&maps, &k, &DepthParams { occlusion_mask: None, ..depth }).iter().filter(|&&z| z > 0.0).count();
        if i == 0 {
            continue;
        }
        let report = out.tracking.expect("tracked");
        assert!(report.tracked(), "frame {i}: {:?}", report.failure);
        let tracked_pixels = rec.tracker().read_level(0).unwrap().0.iter().filter(|&&z| z > 0.0).count();
        let (dt, dr) = pose_distance(&out.pose.unwrap(), &sp.pose);
        println!("frame {i}: {fused} pixels fused, {unmasked} in range, {tracked_pixels} in the tracker's finest level; {} valid, {} inliers; pose error {:.2} mm, {dr:.3} degrees", report.valid, report.inliers, dt * 1e3);
        assert_eq!(tracked_pixels, unmasked, "frame {i}: the tracker holds the depth before the mask");
        assert!(tracked_pixels > 2 * fused, "frame {i}: {tracked_pixels} tracked against {fused} fused");
        assert!(dt < 5e-3 && dr < 0.5, "frame {i}: {dt} m, {dr} degrees");
    }
}
