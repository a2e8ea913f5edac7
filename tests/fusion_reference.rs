//! The CPU reference of the TSDF volume (`fusion::reference`) against hand-derived answers:
//! allocation and the block budget, integration, raycasting, marching cubes, end to end on an
//! analytic scene. Every tolerance is derived in the comment above its check.
//! `cargo test --release --test fusion_reference`.

use std::collections::{HashMap, HashSet};

use drnet_wgpu::fusion::frame::{preview, write_preview_png};
use drnet_wgpu::fusion::mc_tables::{case_index, tri_table, CORNERS, EDGES};
use drnet_wgpu::fusion::reference::{self as fref, allocate, integrate, raycast};
use drnet_wgpu::fusion::tsdf::block_voxel;
use drnet_wgpu::fusion::{block_of, marching_cubes, DepthFrame, HostVolume, Intrinsics, Mesh, MeshParams, Pose, PreviewMode, TsdfParams, Voxel, BLOCK};
use rand::{rngs::SmallRng, Rng, SeedableRng};

mod common;
use common::fusion::*;

// ------------------------------------------------------------------------------ helpers
// (the scene, cameras and vector helpers are in tests/common/fusion.rs)

/// Every undirected edge used by exactly two triangles and every directed edge by exactly
/// one (a closed, consistently wound surface); returns the number of edges.
fn check_closed(mesh: &Mesh) -> usize {
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    for t in &mesh.triangles {
        assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "degenerate triangle {t:?}");
        for j in 0..3 {
            *directed.entry((t[j], t[(j + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "directed edge {a}->{b} used {n} times");
        assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}->{b} has no opposite (boundary or flipped triangle)");
    }
    directed.len() / 2
}

fn check_no_duplicate_vertices(mesh: &Mesh) {
    let mut seen = HashSet::new();
    for p in &mesh.positions {
        assert!(seen.insert(p.map(f32::to_bits)), "duplicate vertex {p:?}");
    }
    let used: HashSet<u32> = mesh.triangles.iter().flatten().copied().collect();
    assert_eq!(used.len(), mesh.positions.len(), "a vertex no triangle uses");
}

/// `(1/6) sum a . (b x c)`: the enclosed volume of a closed mesh wound outwards.
fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| f64s(mesh.positions[i as usize]));
            dot(a, cross(b, c)) / 6.0
        })
        .sum()
}

/// The winding number of a closed mesh around `p` (solid angles, van Oosterom & Strackee).
fn winding_number(mesh: &Mesh, p: V3) -> f64 {
    let mut total = 0.0;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| sub(f64s(mesh.positions[i as usize]), p));
        let (la, lb, lc) = (norm(a), norm(b), norm(c));
        let num = dot(a, cross(b, c));
        let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
        total += 2.0 * num.atan2(den);
    }
    total / (4.0 * std::f64::consts::PI)
}

// ------------------------------------------------------------------ marching-cubes table

#[test]
fn mc_table_uses_exactly_the_crossed_edges_of_every_case() {
    let table = tri_table();
    for (case, row) in table.iter().enumerate() {
        let inside = |c: usize| case >> c & 1 == 1;
        let crossed: HashSet<usize> = (0..12).filter(|&e| inside(EDGES[e][0]) != inside(EDGES[e][1])).collect();
        let n = row.iter().position(|&e| e < 0).unwrap_or(16);
        assert!(n % 3 == 0 && n <= 15, "case {case}: {n} entries");
        assert!(row[n..].iter().all(|&e| e == -1), "case {case}: entries after the terminator");
        let used: HashSet<usize> = row[..n].iter().map(|&e| e as usize).collect();
        assert_eq!(used, crossed, "case {case}");
        for t in row[..n].chunks(3) {
            assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "case {case}: degenerate {t:?}");
        }
    }
    // a case and its complement cross the same edges; cases 0 and 255 have no triangles
    assert_eq!(table[0][0], -1);
    assert_eq!(table[255][0], -1);
    // the corner numbering of Lorensen & Cline / Bourke
    assert_eq!(CORNERS[6], [1, 1, 1]);
    assert_eq!(case_index(&[-1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, -0.5]), 0b1000_0001);
}

/// A random field of signs on a 16^3 grid (two blocks a side, so block borders are crossed)
/// whose outer layer is positive: its marching-cubes mesh must be closed and wound
/// consistently, every case must occur (so the whole table is exercised), and the winding
/// number of the mesh around each grid voxel must be exactly 1 for negative voxels and 0 for
/// positive ones (the surface separates them and faces point to positive values). Winding
/// numbers are sums of solid angles in f64 with the point at least 0.05 voxel away from the
/// surface; they are integers to 1e-6.
#[test]
fn mc_random_field_is_closed_and_encloses_exactly_the_negative_voxels() {
    let v = 0.01;
    let mut vol = HostVolume::new(params(v, 0.04, 1000)).unwrap();
    vol.allocate_region([0.0; 3], [0.15; 3]);
    assert_eq!(vol.block_count(), 8);
    let mut rng = SmallRng::seed_from_u64(19);
    let mut values = HashMap::new();
    for z in 0..16 {
        for y in 0..16 {
            for x in 0..16 {
                let border = [x, y, z].iter().any(|&c| c == 0 || c == 15);
                // magnitudes in [0.1, 1]: no vertex within 0.05 voxel of a grid point
                let f: f32 = if border { 1.0 } else { rng.gen_range(0.1f32..1.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 } };
                values.insert([x, y, z], f);
                assert!(vol.set_voxel([x, y, z], Voxel { tsdf: f, weight: 1.0, color: [0.5; 3] }));
            }
        }
    }
    let mesh = marching_cubes(&vol, &MeshParams::default());
    assert!(mesh.triangle_count() > 1000);
    check_closed(&mesh);
    check_no_duplicate_vertices(&mesh);
    let mut cases = HashSet::new();
    for z in 0..15 {
        for y in 0..15 {
            for x in 0..15 {
                let f = CORNERS.map(|c| values[&[x + c[0], y + c[1], z + c[2]]]);
                cases.insert(case_index(&f));
            }
        }
    }
    assert_eq!(cases.len(), 256, "the seeded field should contain every case");
    for (g, &f) in &values {
        let w = winding_number(&mesh, g.map(|c| c as f64 * v as f64));
        let want = if f < 0.0 { 1.0 } else { 0.0 };
        assert!((w - want).abs() < 1e-6, "voxel {g:?} (F {f}): winding number {w}, want {want}");
    }
}

// --------------------------------------------------------------------------- allocation

/// One valid pixel, the centre one (its ray is the optical axis), at depth 1.003, camera
/// translated by (0.115, -0.0271, 0): the surface point is (0.115, -0.0271, 1.003). With
/// v = 0.01, mu = 0.04, per axis `g_lo = floor((p - mu) / v)`, `g_hi = ceil((p + mu) / v)`:
/// x: floor(7.5) = 7, ceil(15.5) = 16 -> blocks 0, 1, 2;
/// y: floor(-6.71) = -7, ceil(1.29) = 2 -> blocks -1, 0;
/// z: floor(96.3) = 96, ceil(104.3) = 105 -> blocks 12, 13.
/// (No quotient is within 0.2 of an integer, far above f32 rounding.) 3 x 2 x 2 = 12 blocks.
fn single_pixel_frame() -> (Intrinsics, Pose, Vec<f32>, HashSet<[i32; 3]>) {
    let k = camera(64, 48, 50.0);
    let mut depth = vec![0.0f32; 64 * 48];
    depth[24 * 64 + 32] = 1.003;
    let mut want = HashSet::new();
    for x in 0..=2 {
        for y in -1..=0 {
            for z in 12..=13 {
                want.insert([x, y, z]);
            }
        }
    }
    (k, translation([0.115, -0.0271, 0.0]), depth, want)
}

#[test]
fn a_single_pixel_allocates_exactly_its_band_blocks() {
    let (k, pose, depth, want) = single_pixel_frame();
    let mut vol = HostVolume::new(params(0.01, 0.04, 1000)).unwrap();
    let rep = allocate(&mut vol, &DepthFrame::new(&depth), &k, &pose).unwrap();
    assert_eq!((rep.touched, rep.allocated, rep.refused), (12, 12, 0));
    let got: HashSet<[i32; 3]> = vol.block_coords().into_iter().collect();
    assert_eq!(got, want);
    // again: nothing new
    let rep = allocate(&mut vol, &DepthFrame::new(&depth), &k, &pose).unwrap();
    assert_eq!((rep.touched, rep.allocated, rep.refused), (12, 0, 0));
    // every voxel within mu of the surface point (max norm) is in an allocated block
    let p = [0.115f64, -0.0271, 1.003];
    for gx in 0..=20 {
        for gy in -12..=6 {
            for gz in 90..=110 {
                let g = [gx, gy, gz];
                if (0..3).all(|a| (g[a] as f64 * 0.01 - p[a]).abs() <= 0.04) {
                    assert!(vol.contains_block(block_of(g)), "voxel {g:?} within mu is not allocated");
                }
            }
        }
    }
    // pixels a confidence map excludes allocate nothing
    let mut vol = HostVolume::new(params(0.01, 0.04, 1000)).unwrap();
    let conf = vec![0.0f32; 64 * 48];
    let frame = DepthFrame { confidence: Some(&conf), ..DepthFrame::new(&depth) };
    assert_eq!(allocate(&mut vol, &frame, &k, &pose).unwrap().touched, 0);
}

#[test]
fn the_block_budget_refuses_new_blocks_and_reports_them() {
    // the 12 blocks of the single pixel with room for 5: 5 allocated, 7 refused
    let (k, pose, depth, want) = single_pixel_frame();
    let mut vol = HostVolume::new(params(0.01, 0.04, 5)).unwrap();
    let rep = integrate(&mut vol, &DepthFrame::new(&depth), &k, &pose).unwrap();
    assert_eq!((rep.allocation.touched, rep.allocation.allocated, rep.allocation.refused), (12, 5, 7));
    assert_eq!(vol.block_count(), 5);
    assert!(vol.block_coords().iter().all(|b| want.contains(b)));

    // no corruption: a full frame A, then a frame B far away (A's blocks out of its view) that
    // wants more blocks than are left: A's blocks keep their values bit for bit, B gets exactly
    // the room left, and the rest of B's new blocks are counted as refused.
    let k = camera(64, 48, 50.0);
    let plane = |d: f32| vec![d; 64 * 48];
    let (da, db) = (plane(0.8137), plane(0.9071));
    let pa = Pose::IDENTITY;
    let pb = translation([5.0, 0.0, 0.0]);
    let p = params(0.01, 0.04, 1 << 20);
    let n_a = fref::integrate::touched_blocks(&p, &DepthFrame::new(&da), &k, &pa).unwrap().len();
    let n_b = fref::integrate::touched_blocks(&p, &DepthFrame::new(&db), &k, &pb).unwrap().len();
    let room = 17;
    assert!(n_b > room);
    let mut vol = HostVolume::new(TsdfParams { block_budget: (n_a + room) as u32, ..p }).unwrap();
    let ra = integrate(&mut vol, &DepthFrame::new(&da), &k, &pa).unwrap();
    assert_eq!((ra.allocation.allocated, ra.allocation.refused), (n_a, 0));
    let before: Vec<_> = vol.block_coords().into_iter().map(|b| (b, vol.block(b).unwrap().clone())).collect();
    let rb = integrate(&mut vol, &DepthFrame::new(&db), &k, &pb).unwrap();
    assert_eq!((rb.allocation.touched, rb.allocation.allocated, rb.allocation.refused), (n_b, room, n_b - room));
    assert_eq!(vol.block_count(), n_a + room);
    for (b, block) in &before {
        let now = vol.block(*b).unwrap();
        let same = block.voxels.iter().zip(&now.voxels).all(|(x, y)| {
            x.tsdf.to_bits() == y.tsdf.to_bits() && x.weight.to_bits() == y.weight.to_bits() && x.color == y.color
        });
        assert!(same, "block {b:?} of frame A changed");
    }
    assert!(rb.voxels_updated > 0, "the blocks B got were integrated");
}

/// Written against the volume's API so that the GPU volume can run the same test: 40 block
/// coordinates that all fall in one bucket of a 4096-slot table (and 40 more in a second
/// bucket) are allocated; every one is found, holds its own data, and no other block is.
#[test]
fn blocks_that_collide_in_the_hash_are_all_found() {
    let full = colliding_buckets(4096);
    let keys: Vec<[i32; 3]> = full.iter().take(2).flat_map(|(_, v)| v[..40].iter().copied()).collect();
    assert_eq!(keys.len(), 80, "two buckets of 40 collisions each");
    let mut vol = HostVolume::new(params(0.01, 0.04, 80)).unwrap();
    let rep = vol.allocate_blocks(keys.iter().copied());
    assert_eq!((rep.touched, rep.allocated, rep.refused), (80, 80, 0));
    for (i, &b) in keys.iter().enumerate() {
        let g = [b[0] * BLOCK + 3, b[1] * BLOCK + 5, b[2] * BLOCK + 7];
        assert!(vol.set_voxel(g, Voxel { tsdf: i as f32 / 100.0, weight: 1.0 + i as f32, color: [0.25; 3] }));
    }
    for (i, &b) in keys.iter().enumerate() {
        assert!(vol.contains_block(b));
        let g = [b[0] * BLOCK + 3, b[1] * BLOCK + 5, b[2] * BLOCK + 7];
        assert_eq!(vol.voxel(g).unwrap().weight, 1.0 + i as f32, "block {b:?}");
    }
    let key_set: HashSet<_> = keys.iter().copied().collect();
    for (_, v) in &full[..2] {
        for b in &v[40..] {
            assert!(!key_set.contains(b) && !vol.contains_block(*b), "block {b:?} was never allocated");
        }
    }
    // the budget is full: one more colliding block is refused, nothing else changes
    let extra = full[0].1.get(40).copied().unwrap_or([100, 100, 100]);
    let rep = vol.allocate_blocks([extra]);
    assert_eq!((rep.allocated, rep.refused), (0, 1));
    assert_eq!(vol.block_count(), 80);
}

// -------------------------------------------------------------------------- integration

/// Fronto-parallel plane at depth d, identity pose, voxels on the optical axis: `p_c = (0, 0,
/// z)` exactly, `u = cx` -> the centre pixel, `lambda = 1`, so after one frame (W 0 -> 1)
/// `tsdf = (1 * 0 + obs * 1) / (0 + 1) = obs = min(1, (d - z) / mu)` in f32 exactly, W = 1,
/// and voxels with `d - z < -mu` are untouched (tsdf 1, W 0). Off the axis, the projective
/// distance is along the ray: `tsdf = min(1, (d - z) |r| / mu)`, `|r| = sqrt(1 + (x/z)^2 +
/// (y/z)^2)`; the f32 evaluation differs from that f64 value by a few roundings of values
/// <= 2 (relative 2^-24 each): 1e-5 is a wide bound.
#[test]
fn a_plane_integrates_to_the_clamped_distance() {
    let k = camera(64, 48, 50.0);
    let d = 0.8137f32;
    let depth = vec![d; 64 * 48];
    let (v, mu) = (0.01f32, 0.04f32);
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    let rep = integrate(&mut vol, &DepthFrame::new(&depth), &k, &Pose::IDENTITY).unwrap();
    assert_eq!(rep.allocation.refused, 0);
    let mut on_axis = 0;
    for gz in 60..=100 {
        let z = gz as f32 * v;
        let Some(vox) = vol.voxel([0, 0, gz]) else { continue };
        on_axis += 1;
        if d - z < -mu {
            assert_eq!((vox.tsdf, vox.weight), (1.0, 0.0), "voxel z {z} behind the band");
        } else {
            assert_eq!((vox.tsdf, vox.weight), (((d - z) / mu).min(1.0), 1.0), "voxel z {z}");
        }
    }
    assert!(on_axis >= 16, "the band's blocks hold the axis voxels");
    let mut checked = 0;
    for (b, block) in vol.blocks() {
        for (i, vox) in block.voxels.iter().enumerate() {
            let g = block_voxel(b, i);
            let p = g.map(|c| c as f64 * v as f64);
            let (u, vv) = (50.0 * p[0] / p[2] + 32.0, 50.0 * p[1] / p[2] + 24.0);
            let sdf = (d as f64 - p[2]) * (1.0 + (p[0] / p[2]).powi(2) + (p[1] / p[2]).powi(2)).sqrt();
            // skip voxels within rounding of a decision boundary
            let near = |x: f64, lo: f64, hi: f64| (x - lo).abs() < 1e-3 || (x - hi).abs() < 1e-3;
            if near(u + 0.5, 0.0, 64.0) || near(vv + 0.5, 0.0, 48.0) || (sdf + mu as f64).abs() < 1e-5 {
                continue;
            }
            let in_view = u + 0.5 >= 0.0 && u + 0.5 < 64.0 && vv + 0.5 >= 0.0 && vv + 0.5 < 48.0;
            if in_view && sdf >= -mu as f64 {
                let want = (sdf / mu as f64).min(1.0);
                assert!((vox.tsdf as f64 - want).abs() < 1e-5 && vox.weight == 1.0, "voxel {g:?}: {vox:?}, want {want}");
                checked += 1;
            } else {
                assert_eq!((vox.tsdf, vox.weight), (1.0, 0.0), "voxel {g:?} not observed");
            }
        }
    }
    // only voxels within rounding of a boundary (well under 1 %) go unchecked
    assert!(checked <= rep.voxels_updated && checked * 100 >= rep.voxels_updated * 99, "{checked} of {}", rep.voxels_updated);
}

/// Integration runs over the blocks the frame touches, not every allocated block: a plane at
/// 0.8137 m, then one at 1.5 m seen from the same camera. The second frame's bands cover
/// z in [1.46, 1.54] (blocks 18 and 19 at v = 1 cm), far from the first frame's blocks (9 and
/// 10), which lie in its view in front of its surface: they keep their values bit for bit,
/// and the second frame updates exactly the voxels of its own active blocks. The report's
/// `active()` is the number of blocks integrated.
#[test]
fn integration_updates_only_the_blocks_the_frame_touches() {
    let k = camera(64, 48, 50.0);
    let n = 64 * 48;
    let mut vol = HostVolume::new(params(0.01, 0.04, 1 << 20)).unwrap();
    let (near, far) = (vec![0.8137f32; n], vec![1.5f32; n]);
    let ra = integrate(&mut vol, &DepthFrame::new(&near), &k, &Pose::IDENTITY).unwrap();
    assert_eq!(ra.allocation.active(), ra.allocation.touched);
    let first: Vec<_> = vol.block_coords().into_iter().map(|b| (b, vol.block(b).unwrap().clone())).collect();
    assert!(first.iter().all(|(b, _)| (9..=10).contains(&b[2])), "the first frame's blocks are at z 9 and 10");
    let rb = integrate(&mut vol, &DepthFrame::new(&far), &k, &Pose::IDENTITY).unwrap();
    assert_eq!((rb.allocation.allocated, rb.allocation.refused), (rb.allocation.touched, 0));
    for (b, block) in &first {
        let now = vol.block(*b).unwrap();
        let same = block.voxels.iter().zip(&now.voxels).all(|(x, y)| x.tsdf.to_bits() == y.tsdf.to_bits() && x.weight == y.weight);
        assert!(same, "block {b:?}, not touched by the second frame, changed");
    }
    // the second frame's blocks: every voxel with weight 1 was updated by it, and their count is
    // the report's voxels_updated
    let second: usize = vol
        .blocks()
        .filter(|(b, _)| b[2] >= 18)
        .map(|(_, blk)| blk.voxels.iter().filter(|v| v.weight == 1.0).count())
        .sum();
    assert_eq!(vol.block_count(), first.len() + rb.allocation.allocated);
    assert_eq!(second, rb.voxels_updated);
    assert!(second > 1000);
}

/// Two frames with constant confidences w1, w2 and colours c1, c2, depths d1, d2: on the axis
/// `tsdf = (o1 w1 + o2 w2) / (w1 + w2)`, `W = w1 + w2`, colour likewise. The f32 recursion
/// (`(o1 w1) / w1`, then the weighted sum) is within 6 roundings of values <= 4 of the f64
/// formula: 4e-6 bounds it. Then the weight cap: five frames of weight 1 with cap 2.5 give
/// W = 1, 2, 2.5, 2.5, 2.5 and the capped running average.
#[test]
fn frames_average_with_their_weights_up_to_the_cap() {
    let k = camera(64, 48, 50.0);
    let n = 64 * 48;
    let (v, mu) = (0.01f32, 0.04f32);
    let (d1, d2) = (0.8137f32, 0.8261f32);
    let (w1, w2) = (0.7f32, 2.5f32);
    let (c1, c2) = ([0.9f32, 0.2, 0.4], [0.1f32, 0.6, 0.8]);
    let (dep1, dep2) = (vec![d1; n], vec![d2; n]);
    let (cf1, cf2) = (vec![w1; n], vec![w2; n]);
    let (col1, col2) = (vec![c1; n], vec![c2; n]);
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    let f1 = DepthFrame { depth: &dep1, color: Some(&col1), confidence: Some(&cf1) };
    let f2 = DepthFrame { depth: &dep2, color: Some(&col2), confidence: Some(&cf2) };
    integrate(&mut vol, &f1, &k, &Pose::IDENTITY).unwrap();
    integrate(&mut vol, &f2, &k, &Pose::IDENTITY).unwrap();
    let obs = |d: f32, z: f64| ((d as f64 - z) / mu as f64).min(1.0);
    let mut both = 0;
    for gz in 72..=87 {
        let z = gz as f64 * v as f64;
        // the bands' blocks cover z 0.72 ..= 0.87 (blocks 9 and 10)
        let vox = vol.voxel([0, 0, gz]).expect("allocated");
        let (in1, in2) = ((d1 as f64 - z) >= -mu as f64, (d2 as f64 - z) >= -mu as f64);
        let (ww1, ww2) = (if in1 { w1 as f64 } else { 0.0 }, if in2 { w2 as f64 } else { 0.0 });
        if ww1 + ww2 == 0.0 {
            continue;
        }
        let want = (obs(d1, z) * ww1 + obs(d2, z) * ww2) / (ww1 + ww2);
        assert!((vox.tsdf as f64 - want).abs() < 4e-6, "z {z}: tsdf {} want {want}", vox.tsdf);
        assert!((vox.weight as f64 - (ww1 + ww2)).abs() < 4e-6);
        for c in 0..3 {
            let want = (c1[c] as f64 * ww1 + c2[c] as f64 * ww2) / (ww1 + ww2);
            assert!((vox.color[c] as f64 - want).abs() < 4e-6, "z {z} colour {c}");
        }
        both += (in1 && in2) as usize;
    }
    assert!(both >= 7);

    let p = TsdfParams { weight_cap: 2.5, ..params(v, mu, 1 << 20) };
    let mut vol = HostVolume::new(p).unwrap();
    let depths = [0.8137f32, 0.8203, 0.8071, 0.8166, 0.8111];
    let gz = 80;
    let z = gz as f64 * v as f64;
    let (mut t, mut w) = (1.0f64, 0.0f64);
    for (i, &d) in depths.iter().enumerate() {
        let dep = vec![d; n];
        integrate(&mut vol, &DepthFrame::new(&dep), &k, &Pose::IDENTITY).unwrap();
        t = (t * w + obs(d, z)) / (w + 1.0);
        w = (w + 1.0).min(2.5);
        let vox = vol.voxel([0, 0, gz]).unwrap();
        assert_eq!(vox.weight as f64, w, "frame {i}");
        assert!((vox.tsdf as f64 - t).abs() < 4e-6, "frame {i}: {} want {t}", vox.tsdf);
    }
}

/// Pixels with invalid depth (0, NaN, +-inf, negative, under depth_min, over depth_max) or an
/// invalid confidence (0, negative, NaN, inf) change nothing: a frame made only of them leaves
/// the volume bit for bit as it was and allocates nothing; in a mixed frame, exactly the voxels
/// whose pixel is valid change. The pixel of a voxel is recomputed here with the contract's
/// f32 formula (voxels within 1e-3 px of a pixel border are skipped as ambiguous).
#[test]
fn invalid_pixels_change_nothing() {
    let k = camera(64, 48, 50.0);
    let n = 64 * 48;
    let p = params(0.01, 0.04, 1 << 20);
    let mut vol = HostVolume::new(p).unwrap();
    let dep = vec![0.8137f32; n];
    integrate(&mut vol, &DepthFrame::new(&dep), &k, &Pose::IDENTITY).unwrap();
    let snapshot = |vol: &HostVolume| -> Vec<([i32; 3], Vec<[u32; 5]>)> {
        vol.block_coords()
            .into_iter()
            .map(|b| {
                let vox = vol.block(b).unwrap().voxels.iter();
                (b, vox.map(|x| [x.tsdf, x.weight, x.color[0], x.color[1], x.color[2]].map(f32::to_bits)).collect())
            })
            .collect()
    };
    let before = snapshot(&vol);
    let bad_depth = [0.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.8, 0.05, 4.5];
    let bad_conf = [0.0, -1.0, f32::NAN, f32::INFINITY];
    let color = vec![[1.0f32; 3]; n];
    // all invalid: depth pattern, and a valid depth with invalid confidences
    let dep_bad: Vec<f32> = (0..n).map(|i| bad_depth[i % bad_depth.len()]).collect();
    let rep = integrate(&mut vol, &DepthFrame { color: Some(&color), ..DepthFrame::new(&dep_bad) }, &k, &Pose::IDENTITY).unwrap();
    assert_eq!((rep.allocation.touched, rep.voxels_updated), (0, 0));
    let conf_bad: Vec<f32> = (0..n).map(|i| bad_conf[i % bad_conf.len()]).collect();
    let frame = DepthFrame { depth: &dep, color: Some(&color), confidence: Some(&conf_bad) };
    let rep = integrate(&mut vol, &frame, &k, &Pose::IDENTITY).unwrap();
    assert_eq!((rep.allocation.touched, rep.voxels_updated), (0, 0));
    assert!(before == snapshot(&vol), "invalid pixels changed the volume");

    // mixed: pixel i valid when i % 3 == 0, else invalid by depth (i % 3 == 1) or confidence
    let depth: Vec<f32> = (0..n).map(|i| if i % 3 == 1 { bad_depth[i % 7] } else { 0.8201 }).collect();
    let conf: Vec<f32> = (0..n).map(|i| if i % 3 == 2 { bad_conf[i % 4] } else { 1.5 }).collect();
    let frame = DepthFrame { depth: &depth, color: Some(&color), confidence: Some(&conf) };
    let old: HashMap<[i32; 3], Vec<[u32; 5]>> = before.into_iter().collect();
    integrate(&mut vol, &frame, &k, &Pose::IDENTITY).unwrap();
    let (mut changed, mut kept) = (0, 0);
    for (b, now) in snapshot(&vol) {
        let Some(was) = old.get(&b) else { continue };
        for (i, (x, y)) in was.iter().zip(&now).enumerate() {
            let g = block_voxel(b, i);
            let pc = g.map(|c| c as f32 * 0.01);
            let (u, vv) = (50.0 * pc[0] / pc[2] + 32.0, 50.0 * pc[1] / pc[2] + 24.0);
            let frac = |x: f32| (x + 0.5 - (x + 0.5).floor()).min((x + 0.5).ceil() - (x + 0.5));
            let (ui, vi) = ((u + 0.5).floor(), (vv + 0.5).floor());
            if frac(u) < 1e-3 || frac(vv) < 1e-3 || !(0.0..64.0).contains(&ui) || !(0.0..48.0).contains(&vi) {
                continue;
            }
            let pix = vi as usize * 64 + ui as usize;
            let (rx, ry) = ((u - 32.0) / 50.0, (vv - 24.0) / 50.0);
            let in_band = (0.8201 - pc[2]) * (1.0 + rx * rx + ry * ry).sqrt() >= -0.04 + 1e-5;
            if !pix.is_multiple_of(3) {
                assert_eq!(x, y, "voxel {g:?} seen through invalid pixel {pix} changed");
                kept += 1;
            } else if in_band {
                assert_ne!(x, y, "voxel {g:?} seen through valid pixel {pix} unchanged");
                changed += 1;
            }
        }
    }
    assert!(changed > 1000 && kept > 2000, "changed {changed} kept {kept}");
}

#[test]
fn bad_inputs_are_errors() {
    let k = camera(64, 48, 50.0);
    let mut vol = HostVolume::new(params(0.01, 0.04, 100)).unwrap();
    let short = vec![1.0f32; 64 * 47];
    let err = integrate(&mut vol, &DepthFrame::new(&short), &k, &Pose::IDENTITY).unwrap_err().to_string();
    assert!(err.contains("depth has 3008 values") && err.contains("64x48"), "{err}");
    let dep = vec![1.0f32; 64 * 48];
    let col = vec![[0.0f32; 3]; 10];
    let err = integrate(&mut vol, &DepthFrame { color: Some(&col), ..DepthFrame::new(&dep) }, &k, &Pose::IDENTITY).unwrap_err();
    assert!(err.to_string().contains("colour has 10 pixels"), "{err}");
    let bad_pose = Pose { t: [f64::NAN, 0.0, 0.0], ..Pose::IDENTITY };
    assert!(integrate(&mut vol, &DepthFrame::new(&dep), &k, &bad_pose).is_err());
    assert!(raycast(&vol, &k, &bad_pose).is_err());
    let bad_k = Intrinsics { fx: 0.0, ..k };
    assert!(integrate(&mut vol, &DepthFrame::new(&dep), &bad_k, &Pose::IDENTITY).is_err());
    assert!(HostVolume::new(TsdfParams { truncation: 0.001, ..params(0.01, 0.04, 100) }).is_err());
    assert_eq!(vol.block_count(), 0, "failed calls allocate nothing");
}

// ----------------------------------------------------------------------------- raycast

/// The tsdf of a Euclidean signed distance `sdf` (metres): `clamp(sdf / mu, -1, 1)`, weight 1,
/// colour from the world position.
fn field(sdf: impl Fn(V3) -> f64, mu: f32) -> impl Fn([f32; 3]) -> Voxel {
    move |p| {
        let p = f64s(p);
        Voxel { tsdf: (sdf(p) / mu as f64).clamp(-1.0, 1.0) as f32, weight: 1.0, color: albedo(p) }
    }
}

/// A linear field (a tilted plane, unit normal m towards the camera) written into the volume:
/// trilinear interpolation of a linear function is exact, and so is the secant between two
/// samples of it, so depth, vertex and normal are exact up to f32 rounding. Rounding: ~1e-7 m
/// per operation on coordinates ~1 m (p = o + t dir, p / v, the fractions, tsdf values carry
/// 6e-8 of mu), a dozen operations: 2e-6 m is a safe bound. Normals: each gradient component
/// is a difference of two samples of size ~0.5 whose errors are ~1e-6 (fractions to 7.6e-6
/// voxel times a slope of 0.25 per voxel), against components ~0.1: relative 2e-5; 1e-4 bounds
/// each component of the unit normal.
#[test]
fn raycast_of_a_linear_field_is_exact_to_rounding() {
    let k = camera(64, 48, 50.0);
    let (v, mu) = (0.01f32, 0.04f32);
    let m = unit([0.2, -0.1, -1.0]);
    let p0 = [0.0, 0.0, 0.8];
    let c = dot(m, p0);
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    vol.allocate_region([-0.75, -0.6, 0.5], [0.75, 0.6, 1.25]);
    vol.fill_with(field(|p| dot(m, p) - c, mu));
    let maps = raycast(&vol, &k, &Pose::IDENTITY).unwrap();
    let (mut max_d, mut max_n) = (0.0f64, 0.0f64);
    for row in 0..48 {
        for col in 0..64 {
            let r = pixel_ray(&k, col, row);
            let z = c / dot(m, r);
            let i = row * 64 + col;
            let p = scale(r, z);
            // every pixel's surface point is inside the filled region, 2 mu from its faces
            assert!(p[0].abs() < 0.65 && p[1].abs() < 0.5 && p[2] > 0.6 && p[2] < 1.15);
            assert!(maps.depth[i] > 0.0, "pixel ({col}, {row}) missed the plane");
            max_d = max_d.max((maps.depth[i] as f64 - z).abs());
            max_d = max_d.max(norm(sub(f64s(maps.vertices[i]), p)));
            let n = f64s(maps.normals[i]);
            assert!(n.iter().all(|x| x.is_finite()), "pixel ({col}, {row}) has no normal");
            max_n = max_n.max((0..3).map(|a| (n[a] - m[a]).abs()).fold(0.0, f64::max));
        }
    }
    eprintln!("linear field: max depth/vertex error {max_d:.3e} m, max normal component error {max_n:.3e}");
    assert!(max_d < 2e-6, "depth/vertex error {max_d}");
    assert!(max_n < 1e-4, "normal error {max_n}");
}

/// A fronto-parallel plane at depth d integrated from the camera it is raycast from. The
/// projective tsdf is `(d - z) lambda / mu` with `lambda = |r|` of each voxel's own ray, not
/// linear in the world: across a cell `lambda` varies by `dlambda <= |r_xy| / lambda *
/// (v / z) * |r_xy| <= 0.625 * 0.0123 * 0.8 = 0.0062` between the cell's two z layers (r_xy
/// up to (0.64, 0.48), z >= 0.81), which moves the zero of the trilinear interpolant by at
/// most `(v / 4) dlambda / lambda_min = 1.6e-5 m`; the secant between two samples up to v
/// apart whose slopes differ by the same relative amount adds as much again. Bound: 1e-4 m
/// (0.01 voxel, three times the sum). Normals: the lateral gradient is `(d - z) dlambda/dx`,
/// at most `v * 0.5 / z` per metre against a slope `lambda >= 1`: under 0.01 rad; bound
/// 1 - cos(0.02).
#[test]
fn raycast_of_an_integrated_plane_gives_its_depth_and_normal() {
    let k = camera(64, 48, 50.0);
    let d = 0.8137f32;
    let depth = vec![d; 64 * 48];
    let mut vol = HostVolume::new(params(0.01, 0.04, 1 << 20)).unwrap();
    integrate(&mut vol, &DepthFrame::new(&depth), &k, &Pose::IDENTITY).unwrap();
    let maps = raycast(&vol, &k, &Pose::IDENTITY).unwrap();
    let (mut max_d, mut min_cos) = (0.0f64, 1.0f64);
    for i in 0..64 * 48 {
        let (col, row) = (i % 64, i / 64);
        // a voxel spans 0.01 / 0.81 * 50 = 0.62 px here; voxels outside the frustum are never
        // observed, so the cells and +-v gradient samples of a hit within ~2 voxels of the
        // image border can be unknown: check 3 px in from it
        if !(3..61).contains(&col) || !(3..45).contains(&row) {
            continue;
        }
        assert!(maps.depth[i] > 0.0, "pixel {i} missed the plane");
        max_d = max_d.max((maps.depth[i] - d).abs() as f64);
        let n = f64s(maps.normals[i]);
        assert!(n.iter().all(|x| x.is_finite()), "pixel {i} has no normal");
        min_cos = min_cos.min(-n[2]);
    }
    eprintln!("integrated plane: max depth error {max_d:.3e} m, min normal cos {min_cos:.8}");
    assert!(max_d < 1e-4, "depth error {max_d}");
    assert!(min_cos > 0.02f64.cos(), "normal cos {min_cos}");
}

/// A sphere (radius R = 0.25 at z 0.9) written as its exact signed distance, raycast at
/// 160x120. Errors, in metres, with v = 0.01: trilinear interpolation of a C2 function errs
/// by at most `(v^2 / 8) sum |f_aa| <= (v^2 / 8)(2 / (R - v)) = 1.04e-4`; along a ray meeting
/// the surface at angle theta (checked where cos theta >= 0.5) that is `2.1e-4` along the ray;
/// the secant between two samples at most v apart errs by `(v^2 / 8) |f''| / |f'| <= (v^2 / 8)
/// (1 / (R - v)) / 0.5 = 1.04e-4`. Depth = distance along the ray / |r| <= that: bound 3.5e-4
/// (0.035 voxel). Normals: central differences over +-v of the interpolant err per component
/// by `2 * 1.04e-4 / (2 v) = 0.0104` plus `v^2 / (R - v)^2 / 2 = 0.0009`: angle <= sqrt(3) *
/// 0.0113 = 0.02 rad; bound 0.025 rad.
#[test]
fn raycast_of_a_sphere_field_gives_its_depth_and_normals() {
    let k = camera(160, 120, 150.0);
    let (v, mu) = (0.01f32, 0.04f32);
    let sphere = Shape::Sphere { c: [0.03, -0.02, 0.9], r: 0.25 };
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    vol.allocate_region([-0.35, -0.4, 0.5], [0.4, 0.35, 1.3]);
    vol.fill_with(field(|p| sphere.sdf(p), mu));
    let maps = raycast(&vol, &k, &Pose::IDENTITY).unwrap();
    let (mut max_d, mut max_a, mut checked) = (0.0f64, 0.0f64, 0);
    for row in 0..120 {
        for col in 0..160 {
            let i = row * 160 + col;
            let r = pixel_ray(&k, col, row);
            let Some((s, nrm)) = sphere.intersect([0.0; 3], r) else {
                continue;
            };
            if -dot(nrm, r) / norm(r) < 0.5 {
                continue;
            }
            assert!(maps.depth[i] > 0.0, "pixel ({col}, {row}) missed the sphere");
            max_d = max_d.max((maps.depth[i] as f64 - s).abs());
            let p = f64s(maps.vertices[i]);
            assert!(maps.normals[i].iter().all(|x| x.is_finite()), "pixel ({col}, {row}) has no normal");
            let want = unit(sub(p, [0.03, -0.02, 0.9]));
            max_a = max_a.max(dot(f64s(maps.normals[i]), want).min(1.0).acos());
            checked += 1;
        }
    }
    eprintln!("sphere field: {checked} pixels, max depth error {max_d:.3e} m, max normal angle {max_a:.3e} rad");
    assert!(checked > 4000); // of about 5800 pixels on the sphere
    assert!(max_d < 3.5e-4, "depth error {max_d}");
    assert!(max_a < 0.025, "normal angle {max_a}");
}

/// The same sphere integrated from one 160x120 depth map (exact depths at pixel centres) and
/// raycast from the same pose. On top of the field errors above (3.5e-4), each voxel reads the
/// depth of its nearest pixel, up to sqrt(2)/2 px from its own ray: on a surface at depth z
/// seen at angle theta the depth changes by at most `z tan(theta) / f` per pixel, so the
/// voxel's distance errs by `0.71 * z * tan(theta) / f`. Checked where cos theta >= 0.87
/// (theta <= 30 deg, tan 0.58) and z <= 0.9: `0.71 * 0.9 * 0.58 / 150 = 2.5e-3`. The
/// projective distance (along each voxel's ray, not the normal) is still 0 on the surface, so
/// adds nothing at the crossing beyond a relative 1 - cos(theta) of the voxel errors. Bound:
/// 3e-3 m (0.3 voxel).
#[test]
fn raycast_of_an_integrated_sphere_gives_its_depth() {
    let k = camera(160, 120, 150.0);
    let sphere = Shape::Sphere { c: [0.03, -0.02, 0.9], r: 0.25 };
    let view = render(&[sphere], &k, &Pose::IDENTITY);
    let mut vol = HostVolume::new(params(0.01, 0.04, 1 << 20)).unwrap();
    integrate(&mut vol, &DepthFrame::new(&view.depth), &k, &Pose::IDENTITY).unwrap();
    let maps = raycast(&vol, &k, &Pose::IDENTITY).unwrap();
    let (mut max_d, mut checked) = (0.0f64, 0);
    for i in 0..160 * 120 {
        if view.cos[i] < 0.87 {
            continue;
        }
        assert!(maps.depth[i] > 0.0, "pixel {i} missed the sphere");
        max_d = max_d.max((maps.depth[i] - view.depth[i]).abs() as f64);
        checked += 1;
    }
    eprintln!("integrated sphere: {checked} pixels, max depth error {max_d:.3e} m");
    assert!(checked > 1200);
    assert!(max_d < 3e-3, "depth error {max_d}");
}

// ---------------------------------------------------------------------- marching cubes

/// A sphere field (R = 0.2037, centre off the lattice so no voxel is exactly on it), v = 0.01:
/// * closed and consistently wound, no duplicate vertices, one vertex per crossed edge;
/// * vertices on the sphere: along an edge `f(s) = |a + s (b - a) - c| - R` has `|f''| <=
///   v^2 / (R - v)` (s in [0, 1]); the root of the linear interpolant has `|f| <= max|f''| / 8
///   = v^2 / (8 (R - v)) = 6.45e-5 m`, and `|f|` is the distance to the sphere; plus f32
///   rounding of positions ~1e-7: bound 6.6e-5;
/// * volume: every mesh point is a convex combination of vertices of one cell (pairwise at
///   most sqrt(3) v apart) at radius in [R - e, R + e] (e = 6.6e-5), so its radius is in
///   [sqrt((R - e)^2 - v^2), R + e] (`|x|^2 = sum l_i |v_i|^2 - sum_{i<j} l_i l_j |v_i -
///   v_j|^2`, `sum_{i<j} l_i l_j <= 1/3`): the enclosed volume lies between the two balls;
/// * normals: central differences of the exact distance at the edge voxels err per component
///   by about `v^2 / (2 (R - v)^2) = 1.3e-3`, interpolating two voxel normals (which differ by
///   v / R = 0.05 rad) between the edge ends by `0.05^2 / 4 = 6e-4`: angle bound 5e-3 rad;
/// * colours are linear in the world here (`albedo` is smooth; over one edge of 1 cm its
///   second-order term is `0.4 * 23^2 * v^2 / 8 = 2.6e-3`), so the vertex colour is albedo at
///   the vertex within that plus u8 rounding 0.5 / 255: bound 5e-3.
#[test]
fn marching_cubes_of_a_sphere_is_closed_and_on_the_sphere() {
    let (v, mu) = (0.01f32, 0.04f32);
    let (c, r) = ([0.0131, -0.0077, 0.0213], 0.2037);
    let sphere = Shape::Sphere { c, r };
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    let ext = (r + 2.0 * mu as f64) as f32;
    vol.allocate_region([-ext; 3], [ext; 3]);
    vol.fill_with(field(|p| sphere.sdf(p), mu));
    let mesh = marching_cubes(&vol, &MeshParams::default());
    assert_eq!(mesh.normals.len(), mesh.vertex_count());
    assert_eq!(mesh.colors.len(), mesh.vertex_count());
    let edges = check_closed(&mesh);
    check_no_duplicate_vertices(&mesh);
    // a closed genus-0 triangle mesh: V - E + F = 2
    assert_eq!(mesh.vertex_count() as i64 - edges as i64 + mesh.triangle_count() as i64, 2);
    // one vertex per crossed lattice edge (all cells near the sphere are valid here)
    let f = |g: [i32; 3]| vol.voxel(g).unwrap().tsdf;
    let n = (ext / v) as i32 - 1;
    let mut crossed = 0;
    for x in -n..n {
        for y in -n..n {
            for z in -n..n {
                for a in 0..3 {
                    let mut b = [x, y, z];
                    b[a] += 1;
                    crossed += ((f([x, y, z]) < 0.0) != (f(b) < 0.0)) as usize;
                }
            }
        }
    }
    assert_eq!(mesh.vertex_count(), crossed);
    let (mut max_r, mut max_a, mut max_c) = (0.0f64, 0.0f64, 0.0f64);
    for (i, p) in mesh.positions.iter().enumerate() {
        let d = sub(f64s(*p), c);
        assert!(mesh.normals[i].iter().all(|x| x.is_finite()), "vertex {i} has no normal");
        max_r = max_r.max((norm(d) - r).abs());
        max_a = max_a.max(dot(f64s(mesh.normals[i]), unit(d)).min(1.0).acos());
        for (got, want) in mesh.colors[i].iter().zip(albedo(f64s(*p))) {
            max_c = max_c.max((*got as f64 / 255.0 - want as f64).abs());
        }
    }
    let vol_mesh = signed_volume(&mesh);
    let e = v as f64 * v as f64 / (8.0 * (r - v as f64)) + 1e-6;
    let ball = |x: f64| 4.0 / 3.0 * std::f64::consts::PI * x.powi(3);
    let (lo, hi) = (ball(((r - e).powi(2) - (v as f64).powi(2)).sqrt()), ball(r + e));
    eprintln!(
        "sphere mesh: {} vertices, {} triangles, max radial error {max_r:.3e} (bound {e:.3e}), max normal angle {max_a:.3e}, \
         max colour error {max_c:.3e}, volume {vol_mesh:.6} in [{lo:.6}, {hi:.6}] (ball {:.6})",
        mesh.vertex_count(),
        mesh.triangle_count(),
        ball(r)
    );
    assert!(max_r <= e, "radial error {max_r}");
    assert!(vol_mesh > lo && vol_mesh < hi, "volume {vol_mesh}");
    assert!(max_a < 5e-3, "normal angle {max_a}");
    assert!(max_c < 5e-3, "colour error {max_c}");
}

/// A plane z = 0.0537 over x, y in [0, 0.31] (4 x 4 x 2 blocks): voxels with x <= 0.15 have
/// weight 2, 0.15 < x <= 0.23 weight 0.5, beyond weight 0 (never observed). A cell makes faces
/// only if its 8 corners are valid, so with the default minimum weight the cells with lower
/// corner x in 0 ..= 22 (23 columns) times y in 0 ..= 30 (31 rows) make 2 triangles each, and
/// with `min_weight` 1 the columns 0 ..= 14 (15): no face reaches into the unobserved or
/// low-weight voxels. The mesh is flat and its faces and normals point to positive tsdf, which
/// is towards -z here (`F = (0.0537 - z) / mu`).
#[test]
fn marching_cubes_makes_no_faces_through_unobserved_or_light_cells() {
    let (v, mu) = (0.01f32, 0.04f32);
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    vol.allocate_region([0.0; 3], [0.31, 0.31, 0.15]);
    assert_eq!(vol.block_count(), 32);
    vol.fill_with(|p| {
        let weight = if p[0] <= 0.155 { 2.0 } else if p[0] <= 0.235 { 0.5 } else { 0.0 };
        Voxel { tsdf: ((0.0537 - p[2]) / mu).clamp(-1.0, 1.0), weight, color: [0.5; 3] }
    });
    for (min_weight, columns, x_max) in [(0.0, 23, 0.23), (1.0, 15, 0.15)] {
        let mesh = marching_cubes(&vol, &MeshParams { min_weight });
        assert_eq!(mesh.triangle_count(), 2 * columns * 31, "min weight {min_weight}");
        assert_eq!(mesh.vertex_count(), (columns + 1) * 32, "min weight {min_weight}");
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            assert!(p[0] <= x_max + 1e-6, "vertex {p:?} beyond the valid voxels");
            assert!((p[2] - 0.0537).abs() < 1e-6, "vertex {p:?} off the plane");
            assert!((n[2] + 1.0).abs() < 1e-6, "normal {n:?}");
        }
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| f64s(mesh.positions[i as usize]));
            assert!(cross(sub(b, a), sub(c, a))[2] < 0.0, "triangle {t:?} faces +z");
        }
    }
}

// -------------------------------------------------------------------------- end to end

/// Five views of the wall, sphere and box (160x120, f = 140, v = 0.01, mu = 0.04, weight 1),
/// exact poses and depths, meshed. Projective fusion guarantees this much for every vertex:
/// it lies on a lattice edge (length v) with a negative voxel P at one end; P's tsdf is a
/// weighted mean of observations, so one of them was in [-mu, 0): P is at most mu behind, along
/// its own ray, the depth d of its nearest pixel, whose surface point is at most sqrt(2)/2 px
/// (`0.71 d |r| / f` metres) from P's ray at that depth. Hence
/// `|sdf| <= mu + v + 0.71 d_max |r|_max / f` for every vertex (d_max the largest rendered depth, about 0.06 m). (This
/// is reached behind silhouettes, where one view's band sits beside another's free space: the
/// spurious surfaces of projective fusion; the bulk of the mesh is far closer, see the printed
/// percentiles and the next test.) Each primitive must also be covered by vertices within
/// 0.5 v of it.
#[test]
fn end_to_end_an_analytic_scene_fuses_to_a_mesh_on_its_surfaces() {
    let k = camera(160, 120, 140.0);
    let scene = analytic_scene();
    let (v, mu) = (0.01f32, 0.04f32);
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    let (mut d_max, mut r_max) = (0.0f64, 0.0f64);
    for pose in arc_poses() {
        let view = render(&scene, &k, &pose);
        d_max = view.depth.iter().fold(d_max, |m, &d| m.max(d as f64));
        r_max = r_max.max(norm(pixel_ray(&k, 0, 0)));
        let frame = DepthFrame { color: Some(&view.color), ..DepthFrame::new(&view.depth) };
        let rep = integrate(&mut vol, &frame, &k, &pose).unwrap();
        assert_eq!(rep.allocation.refused, 0);
    }
    let bound = (mu + v) as f64 + 0.71 * d_max * r_max / 140.0;
    let mesh = marching_cubes(&vol, &MeshParams::default());
    let errs = check_mesh_on_scene(&mesh, &scene, bound, v);
    let pct = |q: f64| errs[((errs.len() - 1) as f64 * q) as usize];
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    eprintln!(
        "end to end, wall + sphere + box: {} blocks, {} vertices, {} triangles; |sdf| at the vertices: median {:.2e}, \
         99% {:.2e}, 99.9% {:.2e}, max {:.2e} (bound {bound:.3}), rms {rms:.2e} m",
        vol.block_count(),
        mesh.vertex_count(),
        mesh.triangle_count(),
        pct(0.5),
        pct(0.99),
        pct(0.999),
        errs[errs.len() - 1]
    );
}

/// Five views from inside a sphere (R = 1, cameras within 0.15 of its centre, looking in
/// different directions), which has no depth discontinuity and is seen at most
/// asin(0.15 / R) = 8.6 degrees off its normal. Every observation of a voxel is then its
/// distance along its own ray (`k D`, D the signed distance, `k = 1 / cos(theta)` in [1, 1.012])
/// plus the error of the nearest-pixel lookup, at most `e = 0.5 (G_u + G_v) |r|_max` with G the
/// largest depth step between neighbouring pixels of the rendered views (measured here, times
/// 1.1 for the curvature of the depth between pixel centres). A weighted mean keeps that form,
/// so on a lattice edge the linear interpolation's root has `|D_lin| <= e`; D differs from its
/// chord by `v^2 / (8 R)` and the variation of k along the edge adds `0.012 v`: every vertex is
/// within `e + v^2 / (8 R) + 0.012 v` of the sphere. Vertex colours: a voxel's colour is
/// albedo at its pixel's surface point, at most `0.71 d |r| / f` (the pixel footprint) plus the
/// vertex error from the vertex's nearest surface point; albedo changes by at most 9.2 per
/// metre per channel; interpolation along an edge adds `(v^2 / 8) * 0.4 * 23^2`, u8 rounding
/// 0.5 / 255.
#[test]
fn end_to_end_inside_a_sphere_the_mesh_is_within_the_pixel_bound() {
    let k = camera(160, 120, 140.0);
    let (v, mu) = (0.01f32, 0.04f32);
    let (c, r) = ([0.0, 0.0, 0.0], 1.0);
    struct Inside(V3, f64);
    let sphere = Inside(c, r);
    let hit = |s: &Inside, o: V3, d: V3| -> f64 {
        let oc = sub(o, s.0);
        let (a, b, cc) = (dot(d, d), dot(oc, d), dot(oc, oc) - s.1 * s.1);
        (-b + (b * b - a * cc).sqrt()) / a
    };
    let views = [([0.1, 0.05, -0.08], [0.0, 0.0, 1.0]), ([-0.1, 0.0, 0.0], [0.6, 0.1, 1.0]), ([0.0, -0.1, 0.1], [-0.6, -0.1, 1.0]),
        ([0.05, 0.1, 0.0], [0.1, 0.5, 1.0]), ([-0.05, -0.05, -0.05], [0.0, -0.5, 1.0])];
    let mut vol = HostVolume::new(params(v, mu, 1 << 20)).unwrap();
    let (mut g_max, mut d_max) = (0.0f64, 0.0f64);
    let (w, h) = (160usize, 120usize);
    for (eye, dir) in views {
        assert!(norm(sub(eye, c)) <= 0.15);
        let pose = look_at(eye, add(eye, dir));
        let mut depth = vec![0.0f32; w * h];
        let mut color = vec![[0.0f32; 3]; w * h];
        for row in 0..h {
            for col in 0..w {
                let d = pose.rotate(pixel_ray(&k, col, row));
                let s = hit(&sphere, eye, d);
                depth[row * w + col] = s as f32;
                color[row * w + col] = albedo(add(eye, scale(d, s)));
            }
        }
        for row in 0..h {
            for col in 0..w {
                let z = depth[row * w + col] as f64;
                d_max = d_max.max(z);
                if col + 1 < w {
                    g_max = g_max.max((depth[row * w + col + 1] as f64 - z).abs());
                }
                if row + 1 < h {
                    g_max = g_max.max((depth[(row + 1) * w + col] as f64 - z).abs());
                }
            }
        }
        let frame = DepthFrame { color: Some(&color), ..DepthFrame::new(&depth) };
        integrate(&mut vol, &frame, &k, &pose).unwrap();
    }
    let r_max = norm(pixel_ray(&k, 0, 0));
    let e = 0.5 * 2.0 * g_max * 1.1 * r_max;
    let bound = e + (v as f64).powi(2) / (8.0 * r) + 0.012 * v as f64;
    let footprint = 0.71 * d_max * r_max / 140.0;
    let color_bound = 9.2 * (footprint + bound) + (v as f64).powi(2) / 8.0 * 0.4 * 529.0 + 0.5 / 255.0;
    let mesh = marching_cubes(&vol, &MeshParams::default());
    assert!(mesh.vertex_count() > 20_000);
    check_no_duplicate_vertices(&mesh);
    let (mut max_e, mut max_c, mut sum2) = (0.0f64, 0.0f64, 0.0f64);
    for (i, p) in mesh.positions.iter().enumerate() {
        let q = f64s(*p);
        let err = (r - norm(sub(q, c))).abs();
        assert!(err <= bound, "vertex {p:?} is {err} m off the sphere (bound {bound})");
        max_e = max_e.max(err);
        sum2 += err * err;
        for (got, want) in mesh.colors[i].iter().zip(albedo(q)) {
            max_c = max_c.max((*got as f64 / 255.0 - want as f64).abs());
        }
        // normals point into the sphere (to free space)
        assert!(dot(f64s(mesh.normals[i]), sub(c, q)) > 0.0, "vertex {p:?}: normal {:?}", mesh.normals[i]);
    }
    eprintln!(
        "end to end, inside a sphere: {} vertices; max |sdf| {max_e:.2e} (bound {bound:.2e}, depth step {g_max:.2e}), \
         rms {:.2e} m; max colour error {max_c:.3} (bound {color_bound:.3})",
        mesh.vertex_count(),
        (sum2 / mesh.vertex_count() as f64).sqrt()
    );
    assert!(max_c <= color_bound, "colour error {max_c}");
}

// ----------------------------------------------------------------------------- preview

/// A fronto-parallel plane with a constant colour, raycast from its camera. Shaded: the light
/// is at the camera, the normal is (0, 0, -1), so `s = 0.15 + 0.85 / |r|` (r the pixel's ray;
/// the normal's error, under 0.02 rad above, moves s by under 0.85 * 0.02 * sin(angle) + 2e-4
/// < 0.012, 3 u8 steps); colour mode: the fused colour (0.2, 0.4, 0.6) exactly up to u8
/// rounding (1 step). A view of empty space is black. The PNG round-trips.
#[test]
fn preview_shades_the_raycast() {
    let k = camera(64, 48, 50.0);
    let d = 0.8137f32;
    let depth = vec![d; 64 * 48];
    let col = vec![[0.2f32, 0.4, 0.6]; 64 * 48];
    let mut vol = HostVolume::new(params(0.01, 0.04, 1 << 20)).unwrap();
    integrate(&mut vol, &DepthFrame { color: Some(&col), ..DepthFrame::new(&depth) }, &k, &Pose::IDENTITY).unwrap();
    let maps = raycast(&vol, &k, &Pose::IDENTITY).unwrap();
    let shaded = preview(&maps, PreviewMode::Shaded);
    let colored = preview(&maps, PreviewMode::Color);
    assert_eq!(shaded.len(), 64 * 48 * 3);
    let mut n = 0;
    for row in 3..45 {
        for col in 3..61 {
            let i = row * 64 + col;
            let s = 0.15 + 0.85 / norm(pixel_ray(&k, col, row));
            let want = (s * 255.0).round();
            for ch in 0..3 {
                assert!((shaded[3 * i + ch] as f64 - want).abs() <= 3.0, "({col}, {row}): {} want {want}", shaded[3 * i + ch]);
            }
            let got = &colored[3 * i..3 * i + 3];
            for (g, w) in got.iter().zip([51.0, 102.0, 153.0]) {
                assert!((*g as f64 - w).abs() <= 1.0, "({col}, {row}): colour {got:?}");
            }
            n += 1;
        }
    }
    assert_eq!(n, 58 * 42);
    assert_eq!(shaded[3 * (24 * 64 + 32)], 255, "the centre pixel faces the light");

    let away = look_at([0.0, 0.0, 0.0], [0.0, 0.0, -1.0]);
    let empty = raycast(&vol, &k, &away).unwrap();
    assert!(empty.depth.iter().all(|&d| d == 0.0) && empty.normals.iter().all(|n| n[0].is_nan()));
    assert!(preview(&empty, PreviewMode::Shaded).iter().all(|&b| b == 0));

    let path = std::env::temp_dir().join(format!("drnet-fusion-preview-{}.png", std::process::id()));
    write_preview_png(&path, &maps, PreviewMode::Shaded).unwrap();
    let back = drnet_wgpu::io::load_rgb(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!((back.width, back.height), (64, 48));
    for (i, px) in shaded.chunks(3).enumerate() {
        assert_eq!(back.pixel_u8(i % 64, i / 64), [px[0], px[1], px[2]]);
    }
}
