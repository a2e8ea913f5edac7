//! The GPU volume (`fusion::Volume`) against the CPU reference (`fusion::reference`), kernel by
//! kernel on seeded scenes: allocation (counts and block sets), integration (every voxel),
//! raycast (depth, vertex, normal, colour), the hash table under pressure and under collisions,
//! bad input, device-side inputs, and end to end to a mesh. Every tolerance is derived in the
//! comment above its check. `cargo test --release --test fusion_gpu -- --nocapture` prints the
//! measured errors.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, OnceLock};

use drnet_wgpu::fusion::reference::{self as fref, DepthFrame, MeshParams, PreviewMode, Voxel};
use drnet_wgpu::fusion::{DeviceFrame, Intrinsics, Pose, RaycastView, TsdfParams, Volume, BLOCK};
use drnet_wgpu::{Gpu, GpuOptions};
use rand::{rngs::SmallRng, Rng, SeedableRng};

mod common;
use common::fusion::*;

fn device() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::from_env() {
        Ok(g) => Arc::new(g),
        Err(e) => panic!("tests need a wgpu adapter: {e}"),
    })
    .clone()
}

/// A seeded frame of the analytic scene from `pose`: rendered depth with seeded noise (up to
/// 1.5 mm), 3 % of the pixels invalid (0, NaN, inf, negative, under the depth range, over it),
/// a seeded confidence in [0.25, 2] with 3 % invalid (0, negative, NaN), the rendered colour.
struct SeededFrame {
    depth: Vec<f32>,
    color: Vec<[f32; 3]>,
    confidence: Vec<f32>,
}

impl SeededFrame {
    fn new(scene: &[Shape], k: &Intrinsics, pose: &Pose, seed: u64) -> SeededFrame {
        let view = render(scene, k, pose);
        let mut rng = SmallRng::seed_from_u64(seed);
        let bad_depth = [0.0, f32::NAN, f32::INFINITY, -0.8, 0.05, 4.5];
        let bad_conf = [0.0, -1.0, f32::NAN];
        let mut depth = view.depth;
        let mut confidence = vec![0.0; depth.len()];
        for (d, c) in depth.iter_mut().zip(&mut confidence) {
            if *d > 0.0 {
                *d += rng.gen_range(-1.5e-3f32..1.5e-3);
            }
            if rng.gen_bool(0.03) {
                *d = bad_depth[rng.gen_range(0..bad_depth.len())];
            }
            *c = if rng.gen_bool(0.03) { bad_conf[rng.gen_range(0..bad_conf.len())] } else { rng.gen_range(0.25f32..2.0) };
        }
        SeededFrame { depth, color: view.color, confidence }
    }

    fn frame(&self) -> DepthFrame<'_> {
        DepthFrame { depth: &self.depth, color: Some(&self.color), confidence: Some(&self.confidence) }
    }
}

/// The colours the GPU volume is given: the frame's, rounded to 8 bits (it stores 8 bits a
/// channel), so the reference sees the same observations.
fn quantised(c: &[[f32; 3]]) -> Vec<[f32; 3]> {
    c.iter().map(|c| c.map(|x| (x.clamp(0.0, 1.0) * 255.0).round() / 255.0)).collect()
}

/// Every voxel of a GPU volume read back against the reference volume: the same blocks, and
/// per voxel `|tsdf - tsdf_ref| <= tol`, `|W - W_ref| <= tol * max(1, W_ref)`, colour within
/// its per-voxel bound `color_bound` (the 8-bit storage, see the integration test), and the
/// unobserved voxels identical. Returns (max tsdf error, max weight error, max colour error /
/// its bound, voxels compared).
fn compare(gpu: &fref::Volume, cpu: &fref::Volume, tol: f32, color_bound: &HashMap<([i32; 3], usize), f32>) -> (f32, f32, f32, usize) {
    assert_eq!(gpu.block_coords(), cpu.block_coords(), "allocated blocks differ");
    let (mut et, mut ew, mut ec, mut n) = (0.0f32, 0.0f32, 0.0f32, 0);
    for b in cpu.block_coords() {
        let (g, c) = (gpu.block(b).unwrap(), cpu.block(b).unwrap());
        for (i, (x, y)) in g.voxels.iter().zip(&c.voxels).enumerate() {
            if y.weight == 0.0 {
                assert_eq!(*x, Voxel::EMPTY, "block {b:?} voxel {i}: observed on the GPU only");
                continue;
            }
            let (dt, dw) = ((x.tsdf - y.tsdf).abs(), (x.weight - y.weight).abs());
            assert!(dt <= tol && dw <= tol * y.weight.max(1.0), "block {b:?} voxel {i}: GPU {x:?}, reference {y:?}");
            let bound = color_bound.get(&(b, i)).copied().unwrap_or(0.0);
            for (p, q) in x.color.iter().zip(&y.color) {
                let d = (p - q).abs();
                assert!(d <= bound, "block {b:?} voxel {i}: colour GPU {:?}, reference {:?}, bound {bound}", x.color, y.color);
                if bound > 0.0 {
                    ec = ec.max(d / bound);
                }
            }
            et = et.max(dt);
            ew = ew.max(dw);
            n += 1;
        }
    }
    (et, ew, ec, n)
}

/// Per voxel (block, index), its weight.
fn weights(v: &fref::Volume) -> HashMap<([i32; 3], usize), f32> {
    v.blocks().flat_map(|(b, blk)| blk.voxels.iter().enumerate().map(move |(i, x)| ((b, i), x.weight))).collect()
}

/// Updates the per-voxel colour bound after a frame. The reference keeps colour in f32, the GPU
/// rounds it to the nearest 1/255 after every update, and both see the same (8-bit) colour
/// observations: with e the error before an update of weight w on weight W (a = W / (W + w)),
/// the GPU's new colour is `round8(a c_gpu + (1 - a) o)`, so `e' <= a e + 0.5 / 255`, plus the
/// f32 evaluation (3 roundings of values <= 1, and unpacking: 1e-6). `a <= W_old / W_new`
/// (W_new = min(W + w, cap) <= W + w). A voxel observed once starts at 0.5 / 255 + 1e-6.
fn update_color_bound(bound: &mut HashMap<([i32; 3], usize), f32>, before: &HashMap<([i32; 3], usize), f32>, after: &fref::Volume) {
    for ((b, i), w_new) in weights(after) {
        let w_old = before.get(&(b, i)).copied().unwrap_or(0.0);
        if w_new > w_old {
            let e = bound.get(&(b, i)).copied().unwrap_or(0.0);
            bound.insert((b, i), e * (w_old / w_new) + 0.5 / 255.0 + 1e-6);
        }
    }
}

/// The analytic scene's five arc views (160x120, f = 140) fused by the GPU volume and by the
/// reference, frame by frame, from the same seeded frames (noise, invalid depths and
/// confidences, colour):
/// * allocation: per frame the same touched / new / refused / active counts and voxels
///   updated, and after it the same set of allocated blocks;
/// * integration: every voxel equal. Both evaluate the same f32 operations in the same order,
///   so the results are equal unless the device rounds differently: with FMA contraction
///   (`a * b + c` in one rounding, which WGSL allows) or a division / square root within the
///   2.5 / 3 ulp Vulkan allows. Such a difference in a projection (`p_c`, u, v, values up to
///   ~100) is ~1e-5 px: it can move a voxel to another pixel only within 1e-5 px of a pixel
///   border, which none of these voxels is (the counts and voxels agree exactly); in the
///   distance `(d - z) * lambda / mu` (d, z ~1 m, mu = 0.04) a few roundings of 6e-8 m are
///   ~5e-6 of tsdf, and in the weighted means (values <= 1, weights <= 10) ~1e-6: the check uses
///   1e-5 (tsdf, and weight relative to max(1, W));
/// * colour: within the per-voxel bound of the 8-bit storage ([`update_color_bound`]).
#[test]
fn allocation_and_integration_match_the_reference_voxel_for_voxel() {
    let gpu = device();
    let k = camera(160, 120, 140.0);
    let scene = analytic_scene();
    let p = params(0.01, 0.04, 1 << 14);
    let mut vol = Volume::new(gpu, p).unwrap();
    let mut cpu = fref::Volume::new(p).unwrap();
    let mut color_bound = HashMap::new();
    for (f, pose) in arc_poses().iter().enumerate() {
        let sf = SeededFrame::new(&scene, &k, pose, 100 + f as u64);
        let q = quantised(&sf.color);
        let frame = DepthFrame { color: Some(&q), ..sf.frame() };
        let before = weights(&cpu);
        let want = fref::integrate(&mut cpu, &frame, &k, pose).unwrap();
        let got = vol.integrate(&sf.frame(), &k, pose).unwrap();
        update_color_bound(&mut color_bound, &before, &cpu);
        eprintln!("frame {f}: GPU {got:?}\n         reference {want:?}");
        assert_eq!(got.allocation(), want.allocation, "frame {f}: allocation counts");
        assert_eq!(got.active, want.allocation.active(), "frame {f}: active blocks");
        assert_eq!(got.voxels_updated, want.voxels_updated, "frame {f}: voxels updated");
        assert_eq!((got.out_of_range_pixels, got.overflow, got.blocks), (0, 0, cpu.block_count()));
        assert_eq!(vol.block_coords().unwrap(), cpu.block_coords(), "frame {f}: allocated blocks");
        assert!(got.warning().is_none());
    }
    let back = vol.to_reference().unwrap();
    let (et, ew, ec, n) = compare(&back, &cpu, 1e-5, &color_bound);
    eprintln!("integration: {n} observed voxels in {} blocks; max |tsdf error| {et:.3e}, max |weight error| {ew:.3e}, max colour error {ec:.3} of its bound", cpu.block_count());
    assert!(n > 100_000);
}
