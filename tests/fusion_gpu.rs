//! The GPU volume (`fusion::Volume`) against the CPU reference (`fusion::reference`), kernel by
//! kernel on seeded scenes: allocation (counts and block sets), integration (every voxel),
//! raycast (depth, vertex, normal, colour), the hash table under pressure and under collisions,
//! bad input, device-side inputs, and end to end to a mesh. Every tolerance is derived in the
//! comment above its check. `cargo test --release --test fusion_gpu -- --nocapture` prints the
//! measured errors.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, OnceLock};

use drnet_wgpu::fusion::frame::preview;
use drnet_wgpu::fusion::reference as fref;
use drnet_wgpu::fusion::tsdf::block_voxel;
use drnet_wgpu::fusion::{marching_cubes, DepthFrame, HostVolume, MeshParams, PreviewMode, Voxel};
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
/// its bound, voxels compared, voxels whose tsdf differs in any bit).
fn compare(gpu: &HostVolume, cpu: &HostVolume, tol: f32, color_bound: &HashMap<([i32; 3], usize), f32>) -> (f32, f32, f32, usize, usize) {
    assert_eq!(gpu.block_coords(), cpu.block_coords(), "allocated blocks differ");
    let (mut et, mut ew, mut ec, mut n, mut differ) = (0.0f32, 0.0f32, 0.0f32, 0, 0);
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
            differ += (x.tsdf.to_bits() != y.tsdf.to_bits()) as usize;
        }
    }
    (et, ew, ec, n, differ)
}

/// Per voxel (block, index), its weight.
fn weights(v: &HostVolume) -> HashMap<([i32; 3], usize), f32> {
    v.blocks().flat_map(|(b, blk)| blk.voxels.iter().enumerate().map(move |(i, x)| ((b, i), x.weight))).collect()
}

/// Updates the per-voxel colour bound after a frame. The reference keeps colour in f32, the GPU
/// rounds it to the nearest 1/255 after every update, and both see the same (8-bit) colour
/// observations: with e the error before an update of weight w on weight W (a = W / (W + w)),
/// the GPU's new colour is `round8(a c_gpu + (1 - a) o)`, so `e' <= a e + 0.5 / 255`, plus the
/// f32 evaluation (3 roundings of values <= 1, and unpacking: 1e-6). `a <= W_old / W_new`
/// (W_new = min(W + w, cap) <= W + w). A voxel observed once starts at 0.5 / 255 + 1e-6.
fn update_color_bound(bound: &mut HashMap<([i32; 3], usize), f32>, before: &HashMap<([i32; 3], usize), f32>, after: &HostVolume) {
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
    let mut cpu = HostVolume::new(p).unwrap();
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
    let back = vol.to_host().unwrap();
    let (et, ew, ec, n, differ) = compare(&back, &cpu, 1e-5, &color_bound);
    eprintln!(
        "integration: {n} observed voxels in {} blocks; max |tsdf error| {et:.3e} ({differ} voxels not bit-identical), \
         max |weight error| {ew:.3e}, max colour error {ec:.3} of its bound",
        cpu.block_count()
    );
    assert!(n > 100_000);
}

/// Fuses the analytic scene's five arc views (exact depth and colour, weight 1) on the GPU.
fn fused_scene(k: &Intrinsics, p: TsdfParams) -> Volume {
    let scene = analytic_scene();
    let mut vol = Volume::new(device(), p).unwrap();
    for pose in arc_poses() {
        let view = render(&scene, k, &pose);
        let rep = vol.integrate(&DepthFrame { color: Some(&view.color), ..DepthFrame::new(&view.depth) }, k, &pose).unwrap();
        assert_eq!((rep.refused, rep.overflow), (0, 0));
    }
    vol
}

/// The GPU raycast of a fused volume against the reference raycast of the same volume (read
/// back), from one of the fusing views and from a new one, outputs poisoned with NaN first
/// (every pixel's depth channel and the normal and colour maps' 4th channel must then be
/// written). The march is the same sequence of f32 operations, so where both take the same
/// decisions (the same cells known, the same signs) depth and vertex differ only by the
/// device's rounding (FMA contraction, division ulps) carried through the march: each step adds
/// rounding of t (~1 m, 6e-8), and the secant `t_p + (t - t_p) F_p / (F_p - F)` is as exact as
/// its samples (tsdf rounding 1e-7 over |F_p - F| >= ~0.05 for a step of v across a band of
/// 2 mu: ~2e-8 * v): 1e-5 m is a wide bound. Normals are differences of two samples one voxel
/// apart (~0.5 of tsdf), normalised: 1e-4 in each component. Colours are trilinear in the same
/// 8-bit values at vertices that differ by the vertex error e: `e / v` of a cell times the
/// colour step between neighbouring voxels (at most 1), plus rounding: `1e-5 / v + 1e-6` =
/// 1e-3 bounds it. Where a decision differs (a sample's sign or the march's step flips on
/// a rounding difference) the two marches part; those pixels are counted and must be under
/// 0.1 % of the hits.
#[test]
fn raycast_matches_the_reference_raycast_of_the_same_volume() {
    let k = camera(160, 120, 140.0);
    let vol = fused_scene(&k, params(0.01, 0.04, 1 << 14));
    let back = vol.to_host().unwrap();
    let novel = look_at([0.35, -0.3, 0.2], [0.0, 0.05, 1.05]);
    // from within the sphere's band: blocks beside and behind the camera and across the near
    // plane, which the range map clips
    let inside = look_at([-0.2, 0.05, 0.78], [0.25, 0.0, 1.1]);
    for (name, pose) in [("fusing view", arc_poses()[1]), ("new view", novel), ("view from among the blocks", inside)] {
        let want = fref::raycast(&back, &k, &pose).unwrap();
        let mut view = RaycastView::new(device(), &k).unwrap();
        view.poison();
        vol.raycast_into(&mut view, &pose).unwrap();
        let got = view.read().unwrap();
        let n = got.depth.len();
        assert!(got.depth.iter().all(|d| d.is_finite()), "{name}: a pixel's depth was not written");
        for t in [&view.normal, &view.color] {
            assert!(t.read_texels(device().as_ref()).unwrap().iter().all(|x| x[3] == 0.0), "{name}: a pixel of {} was not written", t.label);
        }
        let (mut hits, mut parted, mut ed, mut ev, mut en, mut ec) = (0, 0, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for i in 0..n {
            let (g, w) = (got.depth[i], want.depth[i]);
            if w > 0.0 {
                hits += 1;
            }
            if (g > 0.0) != (w > 0.0) || (g - w).abs() > 1e-5 {
                parted += 1;
                continue;
            }
            if w == 0.0 {
                assert!(got.vertices[i][0].is_nan() && got.normals[i][0].is_nan() && got.colors[i][0].is_nan(), "{name}: pixel {i} missed but has values");
                continue;
            }
            ed = ed.max((g - w).abs());
            for a in 0..3 {
                ev = ev.max((got.vertices[i][a] - want.vertices[i][a]).abs());
                let (gn, wn) = (got.normals[i][a], want.normals[i][a]);
                assert_eq!(gn.is_nan(), wn.is_nan(), "{name}: pixel {i}: normal known on one side only");
                if !wn.is_nan() {
                    en = en.max((gn - wn).abs());
                }
                let (gc, wc) = (got.colors[i][a], want.colors[i][a]);
                assert_eq!(gc.is_nan(), wc.is_nan(), "{name}: pixel {i}: colour known on one side only");
                if !wc.is_nan() {
                    ec = ec.max((gc - wc).abs());
                }
            }
        }
        eprintln!(
            "raycast, {name}: {hits} of {n} pixels hit; {parted} parted; where not: max depth error {ed:.2e} m, vertex {ev:.2e} m, \
             normal component {en:.2e}, colour {ec:.2e}"
        );
        assert!(hits > n / 2);
        assert!(parted * 1000 <= hits, "{name}: {parted} pixels parted from the reference");
        assert!(ev <= 1e-5 && en <= 1e-4 && ec <= 1e-3, "{name}: vertex {ev}, normal {en}, colour {ec}");
    }
}

/// The reference test's budget case on the GPU: a full frame A, then a frame B far away (A's
/// blocks out of its view) wanting more blocks than are left: B gets exactly the room left, the
/// rest of its new blocks are refused and counted (and the report warns), A's blocks keep their
/// values bit for bit, B's allocated blocks are among those it touches and are integrated as
/// the reference integrates B into the same blocks. Then, with the budget full, A again (all
/// its blocks exist: nothing refused) and a frame elsewhere (every block refused).
#[test]
fn the_budget_refuses_new_blocks_counts_them_and_corrupts_nothing() {
    let k = camera(64, 48, 50.0);
    let plane = |d: f32| vec![d; 64 * 48];
    let (da, db) = (plane(0.8137), plane(0.9071));
    let (pa, pb) = (Pose::IDENTITY, translation([5.0, 0.0, 0.0]));
    let p = params(0.01, 0.04, 1 << 20);
    let touched = |d: &[f32], pose: &Pose| fref::integrate::touched_blocks(&p, &DepthFrame::new(d), &k, pose).unwrap();
    let (ta, tb) = (touched(&da, &pa), touched(&db, &pb));
    let room = 17;
    let budget = (ta.len() + room) as u32;
    let p = TsdfParams { block_budget: budget, ..p };
    let mut vol = Volume::new(device(), p).unwrap();
    let ra = vol.integrate(&DepthFrame::new(&da), &k, &pa).unwrap();
    assert_eq!((ra.touched, ra.allocated, ra.refused, ra.active), (ta.len(), ta.len(), 0, ta.len()));
    let before = vol.to_host().unwrap();
    let rb = vol.integrate(&DepthFrame::new(&db), &k, &pb).unwrap();
    eprintln!("budget {budget}: frame B {rb:?}");
    assert_eq!((rb.touched, rb.allocated, rb.refused, rb.active), (tb.len(), room, tb.len() - room, room));
    assert_eq!((rb.blocks, rb.overflow), (budget as usize, 0));
    assert!(rb.warning().is_some_and(|w| w.contains(&format!("{} new blocks not allocated", tb.len() - room))), "{:?}", rb.warning());
    let after = vol.to_host().unwrap();
    assert_eq!(after.block_count(), budget as usize);
    for b in before.block_coords() {
        let (x, y) = (before.block(b).unwrap(), after.block(b).unwrap());
        let same = x.voxels.iter().zip(&y.voxels).all(|(x, y)| x.tsdf.to_bits() == y.tsdf.to_bits() && x.weight.to_bits() == y.weight.to_bits() && x.color == y.color);
        assert!(same, "block {b:?} of frame A changed");
    }
    let tb_set: HashSet<[i32; 3]> = tb.iter().copied().collect();
    let got_b: Vec<[i32; 3]> = after.block_coords().into_iter().filter(|b| !before.contains_block(*b)).collect();
    assert!(got_b.iter().all(|b| tb_set.contains(b)), "B got a block it does not touch");
    // the reference, given the same blocks for B, integrates them to the same voxels
    let mut cpu = HostVolume::new(TsdfParams { block_budget: room as u32, ..p }).unwrap();
    cpu.allocate_blocks(got_b.iter().copied());
    let want = fref::integrate(&mut cpu, &DepthFrame::new(&db), &k, &pb).unwrap();
    assert_eq!((want.allocation.touched, want.allocation.refused, want.allocation.active()), (rb.touched, rb.refused, rb.active));
    assert_eq!(want.voxels_updated, rb.voxels_updated);
    for b in &got_b {
        let (x, y) = (after.block(*b).unwrap(), cpu.block(*b).unwrap());
        for (i, (x, y)) in x.voxels.iter().zip(&y.voxels).enumerate() {
            assert!((x.tsdf - y.tsdf).abs() <= 1e-5 && x.weight == y.weight, "block {b:?} voxel {i}: GPU {x:?}, reference {y:?}");
        }
    }
    // full: existing blocks are still found and integrated; new ones are all refused
    let ra2 = vol.integrate(&DepthFrame::new(&da), &k, &pa).unwrap();
    assert_eq!((ra2.touched, ra2.allocated, ra2.refused, ra2.active), (ta.len(), 0, 0, ta.len()));
    let pc = translation([-5.0, 0.0, 0.0]);
    let rc = vol.integrate(&DepthFrame::new(&da), &k, &pc).unwrap();
    assert_eq!((rc.touched, rc.allocated, rc.refused, rc.active, rc.voxels_updated), (ta.len(), 0, ta.len(), 0, 0));
    assert_eq!(vol.block_count(), budget as usize);
}

/// The reference test's colliding blocks on the GPU: a budget of 2048 gives a 4096-slot table,
/// so 40 blocks in one bucket and 40 in another probe up to 80 slots. All 80 are allocated and
/// found again by the kernels' probes (a second allocation of them finds 80 existing blocks),
/// and each holds its own data as the raycast sees it through the table: each block holds a
/// plane z = z0 + 0.0437 + i * 1e-4 (z0 its first voxel's z, i its number); a 1x1 camera 2 cm in
/// front of the block looking along +z through its middle hits that plane at the depth
/// 0.0237 + i * 1e-4 (trilinear interpolation of a linear field is exact; to f32 rounding,
/// 1e-5). Then the budget is full: one more colliding block is refused.
#[test]
fn blocks_that_collide_in_the_hash_are_all_found() {
    let full = colliding_buckets(4096);
    let keys: Vec<[i32; 3]> = full.iter().take(2).flat_map(|(_, v)| v[..40].iter().copied()).collect();
    assert_eq!(keys.len(), 80);
    let (v, mu) = (0.01f32, 0.04f32);
    let p = TsdfParams { depth_min: 0.005, ..params(v, mu, 2048) };
    let mut vol = Volume::new(device(), p).unwrap();
    assert_eq!(vol.table_capacity(), 4096);
    let rep = vol.allocate_blocks(&keys).unwrap();
    assert_eq!((rep.touched, rep.allocated, rep.refused), (80, 80, 0));
    let mut sorted = keys.clone();
    sorted.sort_unstable();
    assert_eq!(vol.block_coords().unwrap(), sorted);
    let rep = vol.allocate_blocks(&keys).unwrap();
    assert_eq!((rep.touched, rep.allocated, rep.refused), (80, 0, 0), "every colliding block is found again");

    let mut cpu = HostVolume::new(p).unwrap();
    cpu.allocate_blocks(keys.iter().copied());
    let plane = |i: usize, b: [i32; 3]| (b[2] * BLOCK) as f64 * v as f64 + 0.0437 + i as f64 * 1e-4;
    for (i, &b) in keys.iter().enumerate() {
        let z = plane(i, b);
        let blk = cpu.block_mut(b).unwrap();
        for (j, vox) in blk.voxels.iter_mut().enumerate() {
            let g = block_voxel(b, j);
            *vox = Voxel { tsdf: ((z - g[2] as f64 * v as f64) / mu as f64).clamp(-1.0, 1.0) as f32, weight: 1.0, color: [0.5; 3] };
        }
    }
    let gpu_vol = Volume::from_host(device(), &cpu).unwrap();
    let back = gpu_vol.to_host().unwrap();
    assert_eq!(back.block_coords(), cpu.block_coords());
    for b in &keys {
        assert!(back.block(*b).unwrap().voxels.iter().zip(&cpu.block(*b).unwrap().voxels).all(|(x, y)| x.tsdf == y.tsdf && x.weight == y.weight));
    }
    let k = Intrinsics { fx: 100.0, fy: 100.0, cx: 0.0, cy: 0.0, width: 1, height: 1 };
    let mut view = RaycastView::new(device(), &k).unwrap();
    let mut max_e = 0.0f64;
    for (i, &b) in keys.iter().enumerate() {
        let c = [b[0] as f64 + 0.53, b[1] as f64 + 0.47].map(|x| x * (BLOCK as f64) * v as f64);
        let z0 = (b[2] * BLOCK) as f64 * v as f64;
        gpu_vol.raycast_into(&mut view, &translation([c[0], c[1], z0 - 0.02])).unwrap();
        let d = view.read().unwrap().depth[0] as f64;
        let e = (d - (plane(i, b) - z0 + 0.02)).abs();
        assert!(e < 1e-5, "block {b:?} ({i}): depth {d}, want {}", plane(i, b) - z0 + 0.02);
        max_e = max_e.max(e);
    }
    eprintln!("80 colliding blocks: all allocated and found; raycast depth through each within {max_e:.2e} m");
    let extra = full[0].1.get(40).copied().unwrap_or([100, 100, 100]);
    let mut small = Volume::new(device(), params(v, mu, 80)).unwrap();
    small.allocate_blocks(&keys).unwrap();
    let rep = small.allocate_blocks(&[extra]).unwrap();
    assert_eq!((rep.allocated, rep.refused), (0, 1));
    assert_eq!(small.block_coords().unwrap().len(), 80);
}

/// The raycast reads which voxels were observed from the tsdf atlas alone (an observed 0 is
/// stored as -0.0, so 0 bits mean weight 0): a plane field whose zero lies on a layer of
/// voxels (tsdf exactly 0 there, weight 1) raycasts as the reference raycasts it, every pixel
/// hit, and reads back with those voxels observed and 0.
#[test]
fn voxels_of_tsdf_zero_are_observed() {
    let (v, mu) = (0.01f32, 0.04f32);
    let mut cpu = HostVolume::new(params(v, mu, 256)).unwrap();
    let blocks: Vec<[i32; 3]> = (-2..2).flat_map(|x| (-2..2).flat_map(move |y| (0..3).map(move |z| [x, y, z]))).collect();
    cpu.allocate_blocks(blocks.iter().copied());
    for &b in &blocks {
        let blk = cpu.block_mut(b).unwrap();
        for (j, vox) in blk.voxels.iter_mut().enumerate() {
            // the plane z = 8 v: tsdf (8 - g.z) v / mu, exactly 0 on the layer g.z = 8
            let g = block_voxel(b, j);
            *vox = Voxel { tsdf: ((8 - g[2]) as f32 * (v / mu)).clamp(-1.0, 1.0), weight: 1.0, color: [0.25, 0.5, 0.75] };
        }
    }
    let gpu_vol = Volume::from_host(device(), &cpu).unwrap();
    let back = gpu_vol.to_host().unwrap();
    let zeros = back.block([0, 0, 1]).unwrap().voxels.iter().filter(|x| x.weight == 1.0 && x.tsdf == 0.0).count();
    assert_eq!(zeros, 64, "the layer g.z = 8 of block (0, 0, 1) reads back observed, tsdf 0");
    let k = camera(32, 24, 40.0);
    let pose = translation([0.003, 0.004, -0.1]);
    let want = fref::raycast(&cpu, &k, &pose).unwrap();
    let mut view = RaycastView::new(device(), &k).unwrap();
    view.poison();
    gpu_vol.raycast_into(&mut view, &pose).unwrap();
    let got = view.read().unwrap();
    assert!(want.depth.iter().all(|&d| d > 0.0), "the reference hits the plane at every pixel");
    for (i, (g, w)) in got.depth.iter().zip(&want.depth).enumerate() {
        assert!((g - w).abs() <= 1e-5, "pixel {i}: depth {g}, the reference's {w}");
    }
    assert!(got.normals.iter().chain(&got.colors).all(|n| n[0].is_finite()), "every normal and colour known");
}

/// Bands that reach outside the key range ([-512, 512) blocks an axis: +-4.096 m at 1 mm voxels)
/// are clipped there and the pixels counted, never wrapped: the allocated blocks are exactly
/// the reference's blocks that lie inside the range.
#[test]
fn blocks_outside_the_key_range_are_counted_not_wrapped() {
    let k = camera(32, 24, 25.0);
    let depth = vec![1.0f32; 32 * 24];
    let p = params(0.001, 0.004, 1 << 14);
    let pose = translation([4.0, 0.0, 0.0]);
    let mut vol = Volume::new(device(), p).unwrap();
    let rep = vol.integrate(&DepthFrame::new(&depth), &k, &pose).unwrap();
    let want: Vec<[i32; 3]> = fref::integrate::touched_blocks(&p, &DepthFrame::new(&depth), &k, &pose).unwrap();
    let mut inside: Vec<[i32; 3]> = want.iter().copied().filter(|b| b.iter().all(|&c| (-512..512).contains(&c))).collect();
    inside.sort_unstable();
    assert!(inside.len() < want.len() && !inside.is_empty());
    assert_eq!((rep.touched, rep.allocated, rep.refused), (inside.len(), inside.len(), 0));
    assert!(vol.block_coords().unwrap() == inside, "the allocated blocks are not the reference's inside the range");
    assert!(rep.out_of_range_pixels > 0 && rep.warning().is_some_and(|w| w.contains("outside the volume's range")));
    eprintln!("key range: {} of {} blocks inside, {} pixels clipped", inside.len(), want.len(), rep.out_of_range_pixels);
    assert!(vol.allocate_blocks(&[[512, 0, 0]]).unwrap_err().to_string().contains("outside the volume's range"));
}

#[test]
fn bad_inputs_are_errors() {
    let k = camera(64, 48, 50.0);
    let mut vol = Volume::new(device(), params(0.01, 0.04, 100)).unwrap();
    let short = vec![1.0f32; 64 * 47];
    let err = vol.integrate(&DepthFrame::new(&short), &k, &Pose::IDENTITY).unwrap_err().to_string();
    assert!(err.contains("depth has 3008 values") && err.contains("64x48"), "{err}");
    let dep = vec![1.0f32; 64 * 48];
    let col = vec![[0.0f32; 3]; 10];
    let err = vol.integrate(&DepthFrame { color: Some(&col), ..DepthFrame::new(&dep) }, &k, &Pose::IDENTITY).unwrap_err();
    assert!(err.to_string().contains("colour has 10 pixels"), "{err}");
    let bad_pose = Pose { t: [f64::NAN, 0.0, 0.0], ..Pose::IDENTITY };
    assert!(vol.integrate(&DepthFrame::new(&dep), &k, &bad_pose).unwrap_err().to_string().contains("not a finite rigid transform"));
    assert!(vol.raycast(&k, &bad_pose).is_err());
    let bad_k = Intrinsics { fx: 0.0, ..k };
    assert!(vol.integrate(&DepthFrame::new(&dep), &bad_k, &Pose::IDENTITY).is_err());
    let small = device().device.create_buffer(&wgpu::BufferDescriptor { label: None, size: 64, usage: wgpu::BufferUsages::STORAGE, mapped_at_creation: false });
    let err = vol.integrate_device(&DeviceFrame { depth: &small, color: None, confidence: None }, &k, &Pose::IDENTITY).unwrap_err();
    assert!(err.to_string().contains("the depth buffer has 64 bytes"), "{err}");
    assert_eq!(vol.block_count(), 0, "failed calls allocate nothing");
    assert!(vol.block_coords().unwrap().is_empty());

    let err = Volume::new(device(), params(0.01, 0.04, 0)).err().unwrap().to_string();
    assert!(err.contains("block budget > 0"), "{err}");
    // a device whose 3D textures reach 256 texels a side holds 256 / 8 = 32 blocks a slice in
    // 256 slices: 8192 blocks
    let limited = Arc::new(Gpu::new(&GpuOptions { max_texture_dimension_3d: Some(256), ..GpuOptions::default() }).unwrap());
    let err = Volume::new(limited.clone(), params(0.01, 0.04, 8193)).err().unwrap().to_string();
    assert!(err.contains("max_texture_dimension_3d") && err.contains("8192 blocks"), "{err}");
    let ok = Volume::new(limited, params(0.01, 0.04, 8192)).unwrap();
    assert_eq!((ok.atlas().rows, ok.atlas().slices), (32, 256));
}

/// A frame given as the application's device buffers (f32 depth, RGBA8 colour, f32
/// confidence) fuses to the same volume, bit for bit, as the same frame from host slices.
#[test]
fn device_buffers_fuse_as_host_slices() {
    use wgpu::util::DeviceExt;
    let gpu = device();
    let k = camera(160, 120, 140.0);
    let scene = analytic_scene();
    let p = params(0.01, 0.04, 1 << 13);
    let (mut host, mut dev) = (Volume::new(gpu.clone(), p).unwrap(), Volume::new(gpu.clone(), p).unwrap());
    for (f, pose) in arc_poses().iter().take(3).enumerate() {
        let sf = SeededFrame::new(&scene, &k, pose, 200 + f as u64);
        let upload = |bytes: &[u8]| gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: bytes, usage: wgpu::BufferUsages::STORAGE });
        let packed: Vec<u32> = sf.color.iter().map(|&c| drnet_wgpu::fusion::volume::pack_rgb(c)).collect();
        let (d, c, w) = (upload(bytemuck::cast_slice(&sf.depth)), upload(bytemuck::cast_slice(&packed)), upload(bytemuck::cast_slice(&sf.confidence)));
        let a = host.integrate(&sf.frame(), &k, pose).unwrap();
        let b = dev.integrate_device(&DeviceFrame { depth: &d, color: Some(&c), confidence: Some(&w) }, &k, pose).unwrap();
        assert_eq!(a, b, "frame {f}");
    }
    let (a, b) = (host.to_host().unwrap(), dev.to_host().unwrap());
    assert_eq!(a.block_coords(), b.block_coords());
    for blk in a.block_coords() {
        assert_eq!(a.block(blk).unwrap(), b.block(blk).unwrap(), "block {blk:?}");
    }
}

/// The reference's end-to-end test on the GPU: five views of the wall, sphere and box fused by
/// the GPU volume, read back and meshed by the CPU marching cubes: every vertex within the
/// same bound (`mu + v + 0.71 d_max |r|_max / f`, derived there: projective fusion), every
/// primitive covered by vertices within 0.5 v; the mesh has the reference mesh's size (the
/// volumes agree to 3e-7 of tsdf, so a vertex can differ only where a voxel's tsdf is within
/// that of 0: counts within 0.1 %). A preview PNG of a raycast is written and read back.
#[test]
fn end_to_end_an_analytic_scene_fuses_to_a_mesh_on_its_surfaces() {
    let k = camera(160, 120, 140.0);
    let scene = analytic_scene();
    let (v, mu) = (0.01f32, 0.04f32);
    let p = params(v, mu, 1 << 14);
    let vol = fused_scene(&k, p);
    let mut cpu = HostVolume::new(p).unwrap();
    let (mut d_max, r_max) = (0.0f64, norm(pixel_ray(&k, 0, 0)));
    for pose in arc_poses() {
        let view = render(&scene, &k, &pose);
        d_max = view.depth.iter().fold(d_max, |m, &d| m.max(d as f64));
        fref::integrate(&mut cpu, &DepthFrame { color: Some(&quantised(&view.color)), ..DepthFrame::new(&view.depth) }, &k, &pose).unwrap();
    }
    let bound = (mu + v) as f64 + 0.71 * d_max * r_max / 140.0;
    let (mesh, [read_s, mesh_s]) = vol.extract_mesh_timed(&MeshParams::default()).unwrap();
    let want = marching_cubes(&cpu, &MeshParams::default());
    let errs = check_mesh_on_scene(&mesh, &scene, bound, v);
    let close = |a: usize, b: usize| a.abs_diff(b) * 1000 <= b;
    assert!(close(mesh.vertex_count(), want.vertex_count()) && close(mesh.triangle_count(), want.triangle_count()));
    let pct = |q: f64| errs[((errs.len() - 1) as f64 * q) as usize];
    eprintln!(
        "end to end on the GPU: {} blocks, {} vertices, {} triangles (reference {} / {}); |sdf| at the vertices: median {:.2e}, \
         99% {:.2e}, max {:.2e} m (bound {bound:.3}); read back {:.1} ms, meshed {:.1} ms",
        vol.block_count(),
        mesh.vertex_count(),
        mesh.triangle_count(),
        want.vertex_count(),
        want.triangle_count(),
        pct(0.5),
        pct(0.99),
        errs[errs.len() - 1],
        read_s * 1e3,
        mesh_s * 1e3
    );
    let stats = vol.stats();
    assert_eq!(stats.blocks, vol.block_count());
    assert!(stats.voxel_bytes >= (1u64 << 14) * 6144);

    let mut view = RaycastView::new(device(), &k).unwrap();
    vol.raycast_into(&mut view, &arc_poses()[2]).unwrap();
    let dir = common::TempDir::new("fusion-preview");
    let path = dir.join("preview.png");
    view.write_preview_png(&path, PreviewMode::Shaded).unwrap();
    let back = drnet_wgpu::io::load_rgb(&path).unwrap();
    assert_eq!((back.width, back.height), (160, 120));
    let shaded = preview(&view.read().unwrap(), PreviewMode::Shaded);
    assert!(shaded.iter().filter(|&&x| x > 0).count() > 160 * 120, "the preview shows the scene");
}

/// Without the optional device features (subgroups: the voxel count's reduction) a frame
/// fuses to the same report and volume.
#[test]
fn without_optional_features_a_frame_fuses_the_same() {
    let plain = Arc::new(Gpu::new(&GpuOptions { no_optional_features: true, ..GpuOptions::default() }).unwrap());
    let k = camera(160, 120, 140.0);
    let scene = analytic_scene();
    let p = params(0.01, 0.04, 1 << 12);
    let (mut a, mut b) = (Volume::new(device(), p).unwrap(), Volume::new(plain, p).unwrap());
    let pose = arc_poses()[2];
    let sf = SeededFrame::new(&scene, &k, &pose, 300);
    let (ra, rb) = (a.integrate(&sf.frame(), &k, &pose).unwrap(), b.integrate(&sf.frame(), &k, &pose).unwrap());
    assert_eq!(ra, rb);
    let (va, vb) = (a.to_host().unwrap(), b.to_host().unwrap());
    assert_eq!(va.block_coords(), vb.block_coords());
    for blk in va.block_coords() {
        assert_eq!(va.block(blk).unwrap(), vb.block(blk).unwrap(), "block {blk:?}");
    }
}
