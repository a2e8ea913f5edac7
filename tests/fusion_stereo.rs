//! The stereo depth kernels (`fusion::stereo`): depth from disparity, its masks (occlusion,
//! confidence, left-right check) and the fusion weights from the occlusion probability, the
//! confidence and the view angle, on the GPU against the CPU reference for every combination of
//! the switches, on seeded disparities with every kind of invalid value, plus
//! hand-computed cases. `cargo test --release --test fusion_stereo -- --nocapture` prints the
//! measured errors.

use std::sync::{Arc, OnceLock};

use drnet_wgpu::fusion::depth::DepthParams;
use drnet_wgpu::fusion::icp::IcpParams;
use drnet_wgpu::fusion::reference::stereo as sref;
use drnet_wgpu::fusion::stereo::{NetworkMaps, StereoDepth};
use drnet_wgpu::fusion::tracking::Tracker;
use drnet_wgpu::fusion::Intrinsics;
use drnet_wgpu::fusion::reconstruction::PairTextures;
use drnet_wgpu::{Gpu, RgbImage};
use rand::{rngs::SmallRng, Rng, SeedableRng};

fn device() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::from_env() {
        Ok(g) => Arc::new(g),
        Err(e) => panic!("tests need a wgpu adapter: {e}"),
    })
    .clone()
}

fn k() -> Intrinsics {
    Intrinsics { fx: 262.5, fy: 261.0, cx: 47.3, cy: 35.8, width: 97, height: 71 }
}

/// A smooth disparity field (a tilted plane plus a bump, 5-60 px) with seeded noise, 4 % of the
/// pixels invalid (NaN, inf, 0, negative, over the maximum), and an occlusion map in [0, 1] with
/// values either side of the threshold and 1 % NaN.
/// A disparity map (with bad values), an occlusion map, a confidence map (a few NaN each) and
/// the right view's disparity: the same field seen from the right (`dR(x - d) = d`), with
/// seeded noise, 10 % of its pixels off by 0.5-3 px and 1 % NaN.
fn seeded(seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let k = k();
    let mut rng = SmallRng::seed_from_u64(seed);
    let bad = [f32::NAN, f32::INFINITY, 0.0, -3.0, 200.0];
    let field = |x: f32, y: f32| {
        let (fx, fy) = (x / k.width as f32, y / k.height as f32);
        5.0 + 30.0 * fx + 10.0 * fy + 25.0 * (-((fx - 0.6).powi(2) + (fy - 0.4).powi(2)) * 30.0).exp()
    };
    let (mut d, mut o, mut c, mut r) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for y in 0..k.height {
        for x in 0..k.width {
            let v = field(x as f32, y as f32) + rng.gen_range(-0.3f32..0.3);
            d.push(if rng.gen_bool(0.04) { bad[rng.gen_range(0..bad.len())] } else { v });
            o.push(if rng.gen_bool(0.01) { f32::NAN } else { rng.gen_range(0.0f32..1.0).powi(3) });
            c.push(if rng.gen_bool(0.01) { f32::NAN } else { rng.gen_range(0.0f32..1.0).sqrt() });
            // the right pixel x sees the left pixel x + dR: dR = field(x + dR), a contraction
            let mut dr = field(x as f32, y as f32);
            for _ in 0..8 {
                dr = field(x as f32 + dr, y as f32);
            }
            let off = if rng.gen_bool(0.1) { rng.gen_range(0.5f32..3.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 } } else { 0.0 };
            r.push(if rng.gen_bool(0.01) { f32::NAN } else { dr + off + rng.gen_range(-0.2f32..0.2) });
        }
    }
    (d, o, c, r)
}

fn params(mask: bool, occ_w: bool, angle_w: bool) -> DepthParams {
    DepthParams {
        baseline: 0.12,
        doffs: 0.25,
        depth_min: 0.5,
        depth_max: 5.0,
        max_disparity: 90.0,
        occlusion_mask: mask.then_some(0.5),
        occlusion_weight: occ_w,
        angle_weight: angle_w,
        confidence_mask: None,
        confidence_weight: false,
        lr_check: None,
    }
}

/// Every combination of the six switches (occlusion mask and weight, view-angle weight,
/// confidence mask and weight, left-right check), GPU against the reference: every output written (poisoned
/// first), the fused set identical, the tracker's depth the depth before the masks, depth to 2 ulp (one division, which Vulkan allows 2.5 ulp),
/// weights to 1e-5 (a product of the terms, a cosine whose square root and division are each
/// within a few ulp). The view-angle weight's normals are the tracker's normal map of the depth
/// (read back for the reference).
#[test]
fn depth_and_weight_kernels_match_the_reference() {
    let gpu = device();
    let k = k();
    let (disp, occ, conf, right) = seeded(5);
    let sd = StereoDepth::new(gpu.clone(), &k).unwrap();
    let mut tracker = Tracker::new(gpu, &k, IcpParams { depth_min: 0.5, depth_max: 5.0, ..IcpParams::default() }).unwrap();
    let maps = NetworkMaps { disparity: &disp, occlusion: Some(&occ), confidence: Some(&conf), disparity_right: Some(&right) };
    sd.upload(maps).unwrap();
    let mut lr_dropped = 0;
    for combo in 0..64 {
        let p = DepthParams {
            confidence_mask: (combo & 8 != 0).then_some(0.4),
            confidence_weight: combo & 16 != 0,
            lr_check: (combo & 32 != 0).then_some(1.0),
            ..params(combo & 1 != 0, combo & 2 != 0, combo & 4 != 0)
        };
        sd.poison();
        sd.run_depth(&p, None).unwrap();
        tracker.set_frame_device(&sd.depth).unwrap();
        sd.run_weight(&p, Some(tracker.normal_map())).unwrap();
        let got_d = sd.read_f32(&sd.depth).unwrap();
        let got_w = sd.read_f32(&sd.weight).unwrap();
        let got_t = sd.read_f32(&sd.track_depth).unwrap();
        let normals = tracker.read_level(0).unwrap().2;
        let want_d = sref::depth(&maps, &k, &p);
        // the tracker's depth: the same rule with the masks off
        let want_t = sref::depth(&maps, &k, &DepthParams { occlusion_mask: None, confidence_mask: None, lr_check: None, ..p });
        if combo == 32 {
            // the check alone: what it drops is what metrics::lr_discrepancy (f64) says, but
            // for pixels within f32 rounding of the threshold
            let e = drnet_wgpu::metrics::lr_discrepancy(&disp, &right, k.width as usize);
            for i in 0..disp.len() {
                if want_t[i] > 0.0 && (e[i] - 1.0).abs() > 1e-4 {
                    assert_eq!(want_d[i] > 0.0, e[i] <= 1.0, "pixel {i}: discrepancy {}", e[i]);
                }
                lr_dropped += (want_t[i] > 0.0 && want_d[i] == 0.0) as usize;
            }
        }
        let mut masked_tracked = 0;
        for i in 0..disp.len() {
            assert!(got_t[i].is_finite(), "combo {combo} pixel {i}: tracking depth not written");
            assert_eq!(got_t[i] > 0.0, want_t[i] > 0.0, "combo {combo} pixel {i}: tracking depth {} vs {}", got_t[i], want_t[i]);
            assert!(want_t[i] == 0.0 || (got_t[i] - want_t[i]).abs() / want_t[i] <= 2.5e-7, "combo {combo} pixel {i}: tracking depth {} vs {}", got_t[i], want_t[i]);
            assert!(want_d[i] == 0.0 || got_t[i] == got_d[i], "combo {combo} pixel {i}: a fused pixel's tracking depth is its depth");
            masked_tracked += (want_d[i] == 0.0 && want_t[i] > 0.0) as usize;
        }
        assert_eq!(masked_tracked > 0, p.masks(), "combo {combo}: {masked_tracked} pixels masked from fusion but tracked");
        let want_w = sref::weight(&want_d, Some(&normals), Some(&occ), Some(&conf), &k, &p);
        let (mut ed, mut ew, mut fused, mut weighted_below_1) = (0.0f32, 0.0f32, 0, 0);
        for i in 0..disp.len() {
            assert!(got_d[i].is_finite() && got_w[i].is_finite(), "combo {combo} pixel {i}: not written ({} {})", got_d[i], got_w[i]);
            assert_eq!(got_d[i] > 0.0, want_d[i] > 0.0, "combo {combo} pixel {i}: depth {} vs {}", got_d[i], want_d[i]);
            assert_eq!(got_w[i] > 0.0, want_w[i] > 0.0, "combo {combo} pixel {i}: weight {} vs {}", got_w[i], want_w[i]);
            if want_d[i] > 0.0 {
                fused += 1;
                ed = ed.max((got_d[i] - want_d[i]).abs() / want_d[i]);
            }
            ew = ew.max((got_w[i] - want_w[i]).abs());
            weighted_below_1 += (want_w[i] > 0.0 && want_w[i] < 0.999) as usize;
        }
        println!("switches {combo:06b}: {fused} fused, {weighted_below_1} weighted under 1; depth {ed:.2e} relative, weight {ew:.2e}");
        assert!(fused > disp.len() / 4, "combo {combo}: only {fused} fused");
        assert!(ed <= 2.5e-7, "combo {combo}: depth {ed}");
        assert!(ew < 1e-5, "combo {combo}: weight {ew}");
        assert_eq!(weighted_below_1 > 0, combo & 22 != 0, "combo {combo}: a weight term on must weight");
    }
    println!("the left-right check alone dropped {lr_dropped} of {} pixels", disp.len());
    assert!(lr_dropped > disp.len() / 20, "the left-right check dropped only {lr_dropped} pixels");
}

/// The left-right check, hand-computed on one row: the match `x - d` sampled linearly in the
/// right view, within the threshold, outside `[0, w - 1]` or not finite dropped.
#[test]
fn lr_check_hand_computed() {
    let k = Intrinsics { fx: 500.0, fy: 500.0, cx: 3.0, cy: 0.0, width: 8, height: 1 };
    let p = DepthParams { lr_check: Some(1.0), max_disparity: 200.0, depth_min: 0.0, depth_max: 1e6, ..params(false, false, false) };
    // right view: 10 at x 0-3, 14 at x 4-7
    let right = [10.0f32, 10.0, 10.0, 10.0, 14.0, 14.0, 14.0, 14.0];
    let disp = [
        10.0f32, // x 0: match -10, outside
        1.0,     // x 1: match 0: dR 10, off by 9
        2.5,     // x 2: match -0.5, outside
        2.0,     // x 3: match 1: 10 against 2
        0.5,     // x 4: match 3.5: 12 against 0.5
        f32::NAN,
        2.0,     // x 6: match 4: 14 against 2
        6.5,     // x 7: match 0.5: 10 against 6.5
    ];
    let z = |p: &DepthParams, d: &[f32], r: &[f32]| sref::depth(&NetworkMaps { disparity: d, disparity_right: Some(r), ..Default::default() }, &k, p);
    assert!(z(&p, &disp, &right).iter().all(|&v| v == 0.0), "{:?}", z(&p, &disp, &right));
    // a right view that agrees in part
    let right = [0.0f32, 0.0, 1.0, 2.0, 3.0, 4.0, 3.0, 4.0];
    // x 5, d 3: match 2, dR 1 (off 2, dropped); x 6, d 3: match 3, dR 2 (off 1, kept); x 7, d 3.5:
    // match 3.5, dR 2.5 (off 1, kept); x 4, d 2.9: match 1.1, dR 0.1 (off 2.8, dropped)
    let disp = [f32::INFINITY, -1.0, 0.0, 0.0, 2.9, 3.0, 3.0, 3.5];
    let got = z(&p, &disp, &right);
    let kept: Vec<bool> = got.iter().map(|&v| v > 0.0).collect();
    assert_eq!(kept, [false, false, false, false, false, false, true, true], "{got:?}");
    // with a threshold of 2 the pixel off by 2 is kept too; no right view: every pixel dropped
    assert!(z(&DepthParams { lr_check: Some(2.0), ..p }, &disp, &right)[5] > 0.0);
    assert!(sref::depth(&NetworkMaps { disparity: &disp, ..Default::default() }, &k, &p).iter().all(|&v| v == 0.0));
    // a negative or non-finite threshold is refused
    assert!(DepthParams { lr_check: Some(-1.0), ..p }.validate().is_err());
    assert!(DepthParams { lr_check: Some(f32::NAN), ..p }.validate().is_err());
}

/// The confidence's rules, hand-computed: the mask drops a pixel under its threshold or not
/// finite; the weight multiplies by the confidence, clamped to [0, 1], 0 where not finite.
#[test]
fn confidence_mask_and_weight_hand_computed() {
    let k = Intrinsics { fx: 500.0, fy: 500.0, cx: 1.0, cy: 0.0, width: 4, height: 1 };
    let p = DepthParams { confidence_mask: Some(0.5), confidence_weight: true, ..params(false, false, false) };
    let disp = [25.0f32; 4];
    let conf = [0.9f32, 0.4, f32::NAN, 1.5];
    let z = sref::depth(&NetworkMaps { disparity: &disp, confidence: Some(&conf), ..Default::default() }, &k, &p);
    assert!(z[0] > 0.0 && z[1] == 0.0 && z[2] == 0.0 && z[3] > 0.0, "{z:?}");
    let w = sref::weight(&[2.0; 4], None, None, Some(&conf), &k, &DepthParams { confidence_mask: None, ..p });
    assert_eq!(w, [0.9, 0.4, 0.0, 1.0]);
    // a threshold outside [0, 1] is refused
    let bad = DepthParams { confidence_mask: Some(1.5), ..p };
    assert!(bad.validate().is_err());
}

/// Hand-computed values: z = fx B / (d + doffs); each rule that drops a pixel; the view-angle
/// weight is the cosine between a pixel's normal and its ray, 0 without a normal.
#[test]
fn hand_computed_cases() {
    let k = Intrinsics { fx: 500.0, fy: 500.0, cx: 2.0, cy: 2.0, width: 5, height: 5 };
    let p = DepthParams { baseline: 0.1, doffs: 0.0, depth_min: 0.5, depth_max: 4.0, max_disparity: 80.0, occlusion_mask: Some(0.5), occlusion_weight: true, angle_weight: true, confidence_mask: None, confidence_weight: false, lr_check: None };
    // 25 px -> 2 m; 10 px -> 5 m (over the range); 90 px over the maximum; 0.6 occluded
    let mut disp = vec![25.0f32; 25];
    let mut occ = vec![0.2f32; 25];
    disp[0] = 10.0;
    disp[1] = 90.0;
    occ[2] = 0.6;
    let z = sref::depth(&NetworkMaps { disparity: &disp, occlusion: Some(&occ), ..Default::default() }, &k, &p);
    assert_eq!(z[12], 2.0);
    assert_eq!(&z[..3], &[0.0, 0.0, 0.0]);
    let p_doffs = DepthParams { doffs: 25.0, ..p };
    assert_eq!(sref::depth(&NetworkMaps { disparity: &[25.0], occlusion: Some(&[0.0]), ..Default::default() }, &Intrinsics { width: 1, height: 1, ..k }, &p_doffs)[0], 1.0);
    // a fronto-parallel plane: the centre pixel's ray is the normal: weight (1 - 0.2) * 1
    let flat = vec![2.0f32; 25];
    let facing = vec![[0.0, 0.0, -1.0, 1.0]; 25];
    let w = sref::weight(&flat, Some(&facing), Some(&occ), None, &k, &p);
    assert!((w[12] - 0.8).abs() < 1e-6, "{}", w[12]);
    // the pixel one to the right: cos = 1 / sqrt(1 + (1/500)^2)
    let want = 0.8 / (1.0f32 + 1.0 / 250000.0).sqrt();
    assert!((w[13] - want).abs() < 1e-6, "{} vs {want}", w[13]);
    // a plane turned by 60 degrees: cos 0.5 at the centre
    let turned = vec![[3f32.sqrt() / 2.0, 0.0, -0.5, 1.0]; 25];
    let p_angle = DepthParams { occlusion_weight: false, occlusion_mask: None, ..p };
    let w = sref::weight(&flat, Some(&turned), None, None, &k, &p_angle);
    assert!((w[12] - 0.5).abs() < 1e-6, "{}", w[12]);
    // no weights: 1 wherever there is depth
    let p_none = DepthParams { occlusion_weight: false, angle_weight: false, occlusion_mask: None, ..p };
    assert!(sref::weight(&flat, None, None, None, &k, &p_none).iter().all(|&w| w == 1.0));
    // no normal: not fused with the view-angle weight
    let mut some = facing.clone();
    some[12][3] = 0.0;
    assert_eq!(sref::weight(&flat, Some(&some), None, None, &k, &p_angle)[12], 0.0);
}

#[test]
fn bad_input_is_an_error() {
    let gpu = device();
    let sd = StereoDepth::new(gpu, &k()).unwrap();
    assert!(sd.upload(NetworkMaps { disparity: &[1.0; 10], ..Default::default() }).is_err());
    let n = (k().width * k().height) as usize;
    assert!(sd.upload(NetworkMaps { disparity: &vec![1.0; n], disparity_right: Some(&[1.0; 10]), ..Default::default() }).is_err());
    assert!(sd.upload_color(&[0.5; 10]).is_err());
    let bad = DepthParams { baseline: -0.1, ..params(true, true, true) };
    assert!(sd.run_depth(&bad, None).is_err());
    let bad = DepthParams { occlusion_mask: Some(1.5), ..params(true, true, true) };
    assert!(sd.run_depth(&bad, None).is_err());
    // the view-angle weight needs a normal map, of the frame's size
    assert!(sd.run_weight(&params(true, true, true), None).unwrap_err().to_string().contains("normal map"));
    let small = drnet_wgpu::Tensor::new(&device(), drnet_wgpu::Shape::map(4, 3, 3), "small").unwrap();
    assert!(sd.run_weight(&params(true, true, true), Some(&small)).is_err());
    assert!(sd.run_weight(&params(true, true, false), None).is_ok());
}

/// The left image's colour packed on the device as the volume packs it on the host.
#[test]
fn colour_is_packed_as_the_volume_packs_it() {
    let gpu = device();
    let k = k();
    let mut rng = SmallRng::seed_from_u64(9);
    let n = (k.width * k.height) as usize;
    // values on and between the 8-bit levels, and out of [0, 1]
    let rgb: Vec<f32> = (0..3 * n).map(|_| rng.gen_range(-0.1f32..1.1)).collect();
    let image = RgbImage::new(k.width as usize, k.height as usize, rgb).unwrap();
    let pair = PairTextures::new(&gpu, k.width, k.height);
    pair.write(&gpu, &image, &image).unwrap();
    let sd = StereoDepth::new(gpu, &k).unwrap();
    let (disp, occ, _, _) = seeded(1);
    sd.upload(NetworkMaps { disparity: &disp, occlusion: Some(&occ), ..Default::default() }).unwrap();
    sd.poison();
    sd.run_depth(&params(true, true, true), Some(&pair.left_view)).unwrap();
    let got = sd.read(&sd.color).unwrap();
    assert!(got.len() >= n, "{} packed pixels for {n}", got.len());
    for (i, (g, c)) in got.iter().zip(image.data.chunks_exact(3)).enumerate() {
        let want = drnet_wgpu::fusion::volume::pack_rgb([c[0], c[1], c[2]]);
        assert_eq!(*g, want, "pixel {i}");
    }
}
