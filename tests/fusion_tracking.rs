//! ICP tracking (`fusion::tracking`): the GPU kernels against the CPU reference (the depth
//! pyramid, the vertex and normal maps, the reduction of the normal equations), a known motion
//! recovered from exact renderings of the synthetic table scene, and failures detected.
//! `cargo test --release --test fusion_tracking -- --nocapture` prints the measured errors.

use std::sync::{Arc, OnceLock};

use drnet_synthetic::{default_intrinsics, look_at, table_scene, Scene, TABLE_ORIGIN};
use drnet_wgpu::fusion::icp::{self, IcpParams, Sums, TrackFailure, LEVELS};
use drnet_wgpu::fusion::normals::vertex_normal;
use drnet_wgpu::fusion::reference::tracking as tref;
use drnet_wgpu::fusion::tracking::{ModelMaps, Tracker};
use drnet_wgpu::fusion::{Intrinsics, Pose};
use drnet_wgpu::{Gpu, Shape, Tensor};
use rand::{rngs::SmallRng, Rng, SeedableRng};

fn device() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::from_env() {
        Ok(g) => Arc::new(g),
        Err(e) => panic!("tests need a wgpu adapter: {e}"),
    })
    .clone()
}

const W: u32 = 160;
const H: u32 = 120;

fn k() -> Intrinsics {
    default_intrinsics(W, H)
}

/// The reference view of the table scene and a second one moved by `motion` (applied after
/// the first pose: camera-to-world `motion * pose0`).
fn pose0() -> Pose {
    look_at([0.55, -0.65, 0.55], [TABLE_ORIGIN[0], TABLE_ORIGIN[1], 0.05], [0.0, 0.0, 1.0]).unwrap()
}

fn motion() -> Pose {
    // 2 cm and 2 degrees: a brisk hand between two frames at 30 Hz
    let a = 2.0f64.to_radians();
    let axis = [0.3f64, -0.8, 0.52];
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let w = axis.map(|v| v / n * a);
    let c = pose0().t;
    // a turn about the camera centre, then a shift
    icp::apply_increment(&Pose::IDENTITY, &[w[0], w[1], w[2], 0.014, -0.01, 0.0107], c)
}

/// Depth of `scene` from `pose` (0 where nothing is hit).
fn depth_of(scene: &Scene, pose: &Pose) -> Vec<f32> {
    scene.render(&k(), pose).depth.data
}

/// Exact model maps from `pose`: world vertices (w = depth) and world normals of the
/// rendering, NaN where nothing is hit (as the raycast writes them).
fn model_texels(scene: &Scene, pose: &Pose) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
    let view = scene.render(&k(), pose);
    let kk = k();
    let mut vs = Vec::new();
    let mut ns = Vec::new();
    for (i, (&z, n)) in view.depth.data.iter().zip(&view.normal).enumerate() {
        if z <= 0.0 {
            vs.push([f32::NAN, f32::NAN, f32::NAN, 0.0]);
            ns.push([f32::NAN; 4]);
            continue;
        }
        let (x, y) = ((i % W as usize) as f64, (i / W as usize) as f64);
        let pw = pose.apply(kk.unproject(x, y, z as f64));
        let nw = pose.rotate(n.map(|v| v as f64));
        vs.push([pw[0] as f32, pw[1] as f32, pw[2] as f32, z]);
        ns.push([nw[0] as f32, nw[1] as f32, nw[2] as f32, 0.0]);
    }
    (vs, ns)
}

fn texels_tensor(t: &[[f32; 4]], label: &str) -> Tensor {
    // (C, H, W) order from texels
    let n = t.len();
    let mut data = vec![0.0f32; 4 * n];
    for (i, v) in t.iter().enumerate() {
        for c in 0..4 {
            data[c * n + i] = v[c];
        }
    }
    Tensor::from_data(&device(), Shape::map(4, H, W), &data, label).unwrap()
}

/// Exact model maps of `scene` from `pose`, on the device (for the tracker) and on the host (for
/// the CPU reference).
struct ExactModel {
    vertex: Vec<[f32; 4]>,
    normal: Vec<[f32; 4]>,
    vertex_map: Tensor,
    normal_map: Tensor,
    pose: Pose,
}

impl ExactModel {
    fn of(scene: &Scene, pose: &Pose) -> ExactModel {
        let (vertex, normal) = model_texels(scene, pose);
        let (vertex_map, normal_map) = (texels_tensor(&vertex, "model vertex"), texels_tensor(&normal, "model normal"));
        ExactModel { vertex, normal, vertex_map, normal_map, pose: *pose }
    }

    fn maps(&self) -> ModelMaps<'_> {
        ModelMaps { vertex: &self.vertex_map, normal: &self.normal_map, intrinsics: k(), pose: self.pose }
    }

    fn host(&self) -> tref::HostModel<'_> {
        tref::HostModel { vertex: &self.vertex, normal: &self.normal, intrinsics: k(), pose: self.pose }
    }
}

/// The largest difference between two reductions' sums, each relative to its magnitude: J J^T's
/// (i, j) to sqrt(a_ii a_jj), J r's i to sqrt(a_ii r^2), r^2 to itself (`want`'s magnitudes).
fn sums_error(got: &Sums, want: &Sums) -> f64 {
    let mut worst = (got.r2 - want.r2).abs() / want.r2;
    for i in 0..6 {
        for j in 0..6 {
            worst = worst.max((got.a[i][j] - want.a[i][j]).abs() / (want.a[i][i] * want.a[j][j]).sqrt());
        }
        worst = worst.max((got.b[i] - want.b[i]).abs() / (want.a[i][i] * want.r2).sqrt());
    }
    worst
}

/// Seeded noise (up to 1 mm) and 2 % invalid pixels (0, NaN, inf, negative, out of range).
fn noisy(depth: &[f32], seed: u64) -> Vec<f32> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let bad = [0.0, f32::NAN, f32::INFINITY, -1.0, 0.05, 20.0];
    depth
        .iter()
        .map(|&d| {
            if rng.gen_bool(0.02) {
                bad[rng.gen_range(0..bad.len())]
            } else if d > 0.0 {
                d + rng.gen_range(-1e-3f32..1e-3)
            } else {
                d
            }
        })
        .collect()
}

fn params() -> IcpParams {
    IcpParams::for_voxel(0.004)
}

/// Level 0 is the bilateral filter of the frame, levels 1 and 2 the halvings, each with its
/// vertex and normal maps: every texel written (the maps are poisoned first) and equal to the
/// CPU reference's. Bounds: the filter sums up to 25 terms of exp() whose f32 results may
/// differ by a few ulps between the driver's exp and Rust's, so depths agree to ~1e-6 relative
/// (3e-6 m at 1.5 m); a normal is a cross product of neighbour differences (~4 mm at this
/// resolution) of vertices known to that, so to 3e-6 / 4e-3 ~ 1e-3.
#[test]
fn pyramid_and_maps_match_the_reference() {
    let gpu = device();
    let depth = noisy(&depth_of(&table_scene(), &pose0()), 7);
    let p = params();
    let mut tracker = Tracker::new(gpu.clone(), &k(), p).unwrap();
    for l in 0..LEVELS {
        tracker.poison_level(l);
    }
    tracker.set_frame(&depth).unwrap();
    let want_depth = tref::pyramid(&depth, &k(), &p).unwrap();
    let ks = icp::pyramid_intrinsics(&k()).unwrap();
    for l in 0..LEVELS {
        let (d, v, n) = tracker.read_level(l).unwrap();
        let (wv, wn) = vertex_normal(&want_depth[l], &ks[l]);
        let (mut ed, mut ev, mut en, mut valid) = (0.0f32, 0.0f32, 0.0f32, 0);
        for i in 0..d.len() {
            let w = want_depth[l][i];
            assert!(d[i].is_finite(), "level {l} depth {i} not written");
            assert_eq!(d[i] > 0.0, w > 0.0, "level {l} pixel {i}: validity {} vs {}", d[i], w);
            ed = ed.max((d[i] - w).abs());
            assert!(v[i].iter().chain(&n[i]).all(|x| x.is_finite()), "level {l} pixel {i} maps not written");
            assert_eq!(v[i][3], wv[i][3], "level {l} pixel {i}: vertex validity");
            assert_eq!(n[i][3], wn[i][3], "level {l} pixel {i}: normal validity");
            for c in 0..3 {
                ev = ev.max((v[i][c] - wv[i][c]).abs());
                en = en.max((n[i][c] - wn[i][c]).abs());
            }
            valid += (wn[i][3] > 0.0) as usize;
        }
        println!("level {l} ({}x{}): depth {ed:.2e} m, vertex {ev:.2e} m, normal {en:.2e}; {valid} normals", ks[l].width, ks[l].height);
        assert!(valid > d.len() / 3, "level {l}: only {valid} valid normals, the test proves little");
        assert!(ed < 3e-6 && ev < 3e-6, "level {l}: depth {ed} vertex {ev}");
        assert!(en < 1e-3, "level {l}: normal {en}");
    }
}

/// The GPU reduction of one iteration equals the CPU reference's on the same maps (the GPU's
/// level maps, read back, so only the reduction differs), at every level, for an estimate
/// between the two poses: the counts exactly (each pixel's association and gates are the same
/// f32 expressions), every sum to 1e-5 relative to its magnitude (f32 partial sums in a tree of
/// ~16 + 6 + 10 levels, each adding ~6e-8 relative).
#[test]
fn gpu_reduction_equals_the_cpu_reference() {
    let gpu = device();
    let scene = table_scene();
    let truth = motion().compose(&pose0());
    let depth = noisy(&depth_of(&scene, &truth), 11);
    let exact = ExactModel::of(&scene, &pose0());
    let (model, host) = (exact.maps(), exact.host());
    let p = params();
    let mut tracker = Tracker::new(gpu, &k(), p).unwrap();
    tracker.set_frame(&depth).unwrap();
    // half way from the initial pose to the truth
    let half = icp::apply_increment(&pose0(), &[0.01, -0.02, 0.015, 0.01, -0.007, 0.008], pose0().t);
    for l in 0..LEVELS {
        let (_, v, n) = tracker.read_level(l).unwrap();
        let got = tracker.reduce(l, &model, &half).unwrap();
        let want = tref::reduce(l, &v, &n, &host, &half, &p, None);
        println!("level {l}: {} inliers of {} candidates, {} valid; rmse {:.2e} m", want.inliers, want.candidates, want.valid, want.rmse());
        assert!(want.inliers > 50, "level {l}: {} inliers, the test proves little", want.inliers);
        assert_eq!((got.inliers, got.candidates, got.valid), (want.inliers, want.candidates, want.valid), "level {l} counts");
        let worst = sums_error(&got, &want);
        println!("level {l}: largest sum error {worst:.2e} (relative to its magnitude); conditioning {:.2e}", icp::conditioning(&want));
        assert!(worst < 1e-5, "level {l}: sums differ by {worst:.2e}");
    }
}

/// A seeded texture on the scene's surfaces: RGB in [0, 1] at world point `q` (smooth blobs of a
/// few centimetres, so an image has gradients everywhere, as a photograph's texture does).
fn texture(q: [f64; 3]) -> [f32; 3] {
    let f = |a: f64, b: f64, c: f64| (0.5 + 0.2 * (a * q[0] + 1.3).sin() * (b * q[1] - 0.7).cos() + 0.15 * (c * q[2] + 0.4 * a * q[0]).sin()) as f32;
    [f(61.0, 47.0, 53.0), f(43.0, 67.0, 59.0), f(71.0, 39.0, 41.0)]
}

/// The colour image of `scene` from `pose`: the texture at each pixel's surface point (grey 0.2
/// where nothing is hit).
fn rgb_of(scene: &Scene, pose: &Pose) -> Vec<f32> {
    let kk = k();
    let mut out = Vec::with_capacity(3 * (W * H) as usize);
    for (i, &z) in depth_of(scene, pose).iter().enumerate() {
        let (x, y) = ((i % W as usize) as f64, (i / W as usize) as f64);
        out.extend(if z > 0.0 { texture(pose.apply(kk.unproject(x, y, z as f64))) } else { [0.2; 3] });
    }
    out
}

/// A tracker with the photometric term whose reference is the image `rgb0`, then given the
/// frame `depth` and its image `rgb1`.
fn photometric_tracker(p: IcpParams, depth: &[f32], rgb0: &[f32], rgb1: &[f32]) -> Tracker {
    let mut tracker = Tracker::new(device(), &k(), p).unwrap();
    tracker.set_intensity(Some(rgb0)).unwrap();
    tracker.keep_reference().unwrap();
    tracker.set_frame(depth).unwrap();
    tracker.set_intensity(Some(rgb1)).unwrap();
    tracker
}

/// The photometric rows: the GPU reduction with the photometric term equals the CPU reference's
/// on the same maps and images at every level (bounds as for the geometric sums), and the term
/// adds to the sums (the rows are there: the sums differ from the geometric ones).
#[test]
fn photometric_reduction_equals_the_cpu_reference() {
    let scene = table_scene();
    let truth = motion().compose(&pose0());
    let depth = noisy(&depth_of(&scene, &truth), 12);
    let exact = ExactModel::of(&scene, &pose0());
    let (model, host) = (exact.maps(), exact.host());
    let p = IcpParams { photometric_weight: 0.1, ..params() };
    // the reference is the frame at pose0, then the moved frame is set
    let (rgb0, rgb1) = (rgb_of(&scene, &pose0()), rgb_of(&scene, &truth));
    let tracker = photometric_tracker(p, &depth, &rgb0, &rgb1);
    assert!(tracker.photometric());
    let ks = icp::pyramid_intrinsics(&k()).unwrap();
    let cur = icp::intensity_pyramid(&icp::luminance(&rgb1), &ks);
    let refs = icp::intensity_pyramid(&icp::luminance(&rgb0), &ks);
    let half = icp::apply_increment(&pose0(), &[0.01, -0.02, 0.015, 0.01, -0.007, 0.008], pose0().t);
    for l in 0..LEVELS {
        let (_, v, n) = tracker.read_level(l).unwrap();
        let texels = icp::reference_texels(&refs[l], ks[l].width as usize, ks[l].height as usize);
        let images = tref::HostPhotometric { intensity: &cur[l], reference: &texels, level: ks[l] };
        let got = tracker.reduce(l, &model, &half).unwrap();
        let want = tref::reduce(l, &v, &n, &host, &half, &p, Some(&images));
        let geometric = tref::reduce(l, &v, &n, &host, &half, &p, None);
        assert_eq!((got.inliers, got.candidates, got.valid), (want.inliers, want.candidates, want.valid), "level {l} counts");
        let (worst, added) = (sums_error(&got, &want), sums_error(&geometric, &want));
        println!("level {l}: {} inliers; largest sum error {worst:.2e}; the photometric rows change the sums by up to {added:.2e}", want.inliers);
        assert!(worst < 1e-5, "level {l}: sums differ by {worst:.2e}");
        assert!(added > 1e-2, "level {l}: the photometric rows change the sums by only {added:.2e}");
        assert_eq!(got.r2, tracker.reduce_with(l, &model, &half, false).unwrap().r2, "level {l}: r^2 is the point-to-plane residual's");
    }
}

/// With the photometric pass the known motion is recovered from noisy filtered depth as well as by
/// the geometry alone (the same bound), on the GPU and the CPU reference alike; a frame without
/// colour is tracked by its geometry.
#[test]
fn photometric_tracking_recovers_a_known_motion() {
    let scene = table_scene();
    let truth = motion().compose(&pose0());
    let exact = ExactModel::of(&scene, &pose0());
    let (model, host) = (exact.maps(), exact.host());
    let p = IcpParams { photometric_weight: 0.1, ..params() };
    let depth = noisy(&depth_of(&scene, &truth), 3);
    let (rgb0, rgb1) = (rgb_of(&scene, &pose0()), rgb_of(&scene, &truth));
    let mut tracker = photometric_tracker(p, &depth, &rgb0, &rgb1);
    let got = tracker.track(&model, &pose0()).unwrap();
    assert!(got.tracked(), "{:?}", got.failure);
    let (er, et) = pose_error(&got.pose, &truth);
    println!("photometric: rotation error {er:.4} degrees, translation error {:.3} mm; {} iterations", et * 1e3, got.iterations);
    assert!(er < 0.15 && et < 1.5e-3, "{er} degrees, {et} m");
    let cpu = tref::track(&depth, &k(), &host, &pose0(), &p, Some((&rgb1, &rgb0))).unwrap();
    let (dr, dt) = pose_error(&cpu.pose, &got.pose);
    println!("photometric: GPU vs CPU reference pose: {dr:.2e} degrees, {dt:.2e} m");
    assert!(dr < 1e-3 && dt < 1e-5, "GPU and CPU tracking differ by {dr} degrees, {dt} m");
    // no colour for the frame: the geometry alone, as a tracker without the term
    tracker.set_intensity(None).unwrap();
    assert!(!tracker.photometric());
    let geometric = tracker.track(&model, &pose0()).unwrap();
    let mut plain = Tracker::new(device(), &k(), params()).unwrap();
    plain.set_frame(&depth).unwrap();
    assert_eq!(geometric.pose, plain.track(&model, &pose0()).unwrap().pose);
    assert!(got.iterations > geometric.iterations, "the photometric pass ran: {} iterations, {} without", got.iterations, geometric.iterations);
}

/// The rotation angle (degrees) and translation (m) between two poses.
fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    let (t, r) = icp::pose_distance(a, b);
    (r, t)
}

/// A known motion of 2 cm and 2 degrees is recovered against exact model maps, from exact
/// depth without the bilateral filter and from noisy depth with it (the default). Bounds:
/// unfiltered exact depth leaves only the projective association's nearest-pixel model point,
/// whose tangent plane is off the true surface by kappa s^2 / 2 for a half-pixel step s (3.8 mm
/// at 1 m at this resolution) on the 7 cm spheres: 1e-4 m at a few percent of the inliers, so the
/// pose to well under 1e-4 m (0.01 degrees: 1e-4 m over the 0.6 m spread of the points). The
/// filter (5x5 px, 2 % of the depth) flattens curved patches by up to s^2 / 2R = (15 mm)^2 /
/// 0.14 m = 1.6 mm and blends edges under 2 cm; the pose takes a share of that: 1.5 mm and 0.15
/// degrees. The 1 mm noise averages out over ~7000 inliers (0.58 / sqrt(7000) mm).
#[test]
fn icp_recovers_a_known_motion() {
    let gpu = device();
    let scene = table_scene();
    let truth = motion().compose(&pose0());
    let exact = ExactModel::of(&scene, &pose0());
    let (model, host) = (exact.maps(), exact.host());
    let (r0, t0) = pose_error(&pose0(), &truth);
    println!("motion to recover: {r0:.2} degrees, {:.1} mm", t0 * 1e3);
    let unfiltered = IcpParams { filter_radius: 0, ..params() };
    for (what, p, depth, bound_r, bound_t) in [
        ("exact depth, no filter", unfiltered, depth_of(&scene, &truth), 0.01, 1e-4),
        ("noisy depth, filtered", params(), noisy(&depth_of(&scene, &truth), 3), 0.15, 1.5e-3),
    ] {
        let mut tracker = Tracker::new(gpu.clone(), &k(), p).unwrap();
        tracker.set_frame(&depth).unwrap();
        let got = tracker.track(&model, &pose0()).unwrap();
        assert!(got.tracked(), "{what}: {:?}", got.failure);
        let (er, et) = pose_error(&got.pose, &truth);
        println!(
            "{what}: rotation error {er:.4} degrees, translation error {:.3} mm; {} inliers of {} valid, rmse {:.2} mm, {} iterations",
            et * 1e3,
            got.inliers,
            got.valid,
            got.rmse * 1e3,
            got.iterations
        );
        assert!(er < bound_r && et < bound_t, "{what}: {er} degrees, {et} m");
        // the CPU reference tracks to the same pose (the sums differ by f32 rounding only)
        let cpu = tref::track(&depth, &k(), &host, &pose0(), &p, None).unwrap();
        let (dr, dt) = pose_error(&cpu.pose, &got.pose);
        println!("{what}: GPU vs CPU reference pose: {dr:.2e} degrees, {dt:.2e} m");
        assert!(dr < 1e-3 && dt < 1e-5, "{what}: GPU and CPU tracking differ by {dr} degrees, {dt} m");
    }
}

/// Failures are reported, with the initial pose returned: no model in view (too few inliers), a
/// single plane in view (the system leaves three motions free), a motion over the limits.
#[test]
fn tracking_failures_are_detected() {
    let gpu = device();
    let scene = table_scene();
    let truth = motion().compose(&pose0());
    let depth = depth_of(&scene, &truth);
    let p = params();
    let mut tracker = Tracker::new(gpu.clone(), &k(), p).unwrap();
    tracker.set_frame(&depth).unwrap();

    // an empty model: nothing to match
    let nan = vec![[f32::NAN, f32::NAN, f32::NAN, 0.0]; (W * H) as usize];
    let (ev, en) = (texels_tensor(&nan, "empty vertex"), texels_tensor(&nan, "empty normal"));
    let empty = ModelMaps { vertex: &ev, normal: &en, intrinsics: k(), pose: pose0() };
    let r = tracker.track(&empty, &pose0()).unwrap();
    println!("empty model: {:?}", r.failure);
    assert!(matches!(r.failure, Some(TrackFailure::TooFewInliers { inliers: 0, .. })), "{:?}", r.failure);
    assert_eq!(r.pose, pose0());

    // a single plane (the table top seen from straight above, nothing else in view)
    let above = look_at([TABLE_ORIGIN[0] + 0.1, TABLE_ORIGIN[1] + 0.05, 0.5], [TABLE_ORIGIN[0] + 0.1, TABLE_ORIGIN[1] + 0.05 + 1e-3, 0.0], [0.0, 1.0, 0.0]).unwrap();
    let plane = Scene { objects: vec![table_scene().objects[0].clone()], support: None };
    let plane_model = ExactModel::of(&plane, &above);
    let model = plane_model.maps();
    let moved = icp::apply_increment(&above, &[0.0, 0.0, 0.01, 0.005, 0.003, 0.004], above.t);
    assert!(depth_of(&plane, &moved).iter().all(|&d| d > 0.0), "the plane must fill the view");
    tracker.set_frame(&depth_of(&plane, &moved)).unwrap();
    let r = tracker.track(&model, &above).unwrap();
    println!("single plane: {:?}; conditioning {:.2e}", r.failure, icp::conditioning(&tracker.reduce(2, &model, &above).unwrap()));
    assert!(matches!(r.failure, Some(TrackFailure::Degenerate { .. })), "{:?}", r.failure);
    assert_eq!(r.pose, above);

    // the true motion (3 cm) over a 1 cm limit
    let strict = IcpParams { max_translation: 0.01, ..p };
    let mut t2 = Tracker::new(gpu, &k(), strict).unwrap();
    t2.set_frame(&depth).unwrap();
    let r = t2.track(&ExactModel::of(&scene, &pose0()).maps(), &pose0()).unwrap();
    println!("over the limit: {:?}", r.failure);
    match r.failure {
        Some(TrackFailure::TooFar { translation_m, .. }) => assert!((translation_m - 0.02).abs() < 0.002, "{translation_m}"),
        f => panic!("{f:?}"),
    }
    assert!(r.failure.unwrap().to_string().contains("cm"));
}

#[test]
fn bad_input_is_an_error() {
    let gpu = device();
    let mut t = Tracker::new(gpu.clone(), &k(), params()).unwrap();
    assert!(t.set_frame(&[1.0; 10]).is_err());
    let bad = IcpParams { angle_gate_deg: 95.0, ..params() };
    assert!(Tracker::new(gpu.clone(), &k(), bad).is_err());
    let tiny = Intrinsics { width: 3, height: 3, ..k() };
    let e = Tracker::new(gpu, &tiny, params()).err().unwrap().to_string();
    assert!(e.contains("too small"), "{e}");
}
