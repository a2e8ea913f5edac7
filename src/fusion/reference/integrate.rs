//! Allocation and projective TSDF integration of one depth frame (the oracle of the GPU
//! volume's touch, allocate and integrate kernels).

use crate::error::Result;
use crate::fusion::camera::{transform, Camera32, Intrinsics, Pose};
use crate::fusion::frame::DepthFrame;
use crate::fusion::tsdf::{block_of, block_voxel, voxel_position, AllocationReport, BlockMap, HostVolume, TsdfParams};

/// What a frame's integration did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IntegrationReport {
    pub allocation: AllocationReport,
    /// Voxels whose tsdf / weight / colour were updated.
    pub voxels_updated: usize,
}

#[inline]
fn valid_depth(d: f32, p: &TsdfParams) -> bool {
    d.is_finite() && d >= p.depth_min && d <= p.depth_max && d > 0.0
}

#[inline]
fn valid_weight(w: f32) -> bool {
    w.is_finite() && w > 0.0
}

/// The blocks a frame's truncation bands cover, in first-touch order: pixels in raster order
/// (row by row), and per pixel its block box in `x`-fastest order (x, then y, then z).
///
/// Per pixel `(u, v)` with valid depth `d` (and, with a confidence map, a confidence that is
/// finite and `> 0`: a pixel that integration skips allocates nothing): `p_c = (((u - cx) / fx) * d, ((v - cy) / fy) * d, d)`,
/// `p_w = T_wc * p_c` ([`transform`], f32), and per axis `g_lo = floor((p_w - mu) / v)`,
/// `g_hi = ceil((p_w + mu) / v)`, blocks `floor_div(g_lo, 8) ..= floor_div(g_hi, 8)`.
pub fn touched_blocks(params: &TsdfParams, frame: &DepthFrame, k: &Intrinsics, pose: &Pose) -> Result<Vec<[i32; 3]>> {
    k.validate()?;
    pose.validate()?;
    frame.check(k)?;
    let cam = Camera32::from(k);
    let t_wc = pose.matrix_f32();
    let (v, mu) = (params.voxel_size, params.truncation);
    let mut seen = BlockMap::default();
    let mut order = Vec::new();
    for row in 0..cam.height {
        for col in 0..cam.width {
            let i = row * cam.width + col;
            let d = frame.depth[i];
            if !valid_depth(d, params) || !frame.confidence.is_none_or(|c| valid_weight(c[i])) {
                continue;
            }
            let ray = cam.ray(col as f32, row as f32);
            let pw = transform(&t_wc, [ray[0] * d, ray[1] * d, d]);
            let glo = pw.map(|x| ((x - mu) / v).floor() as i32);
            let ghi = pw.map(|x| ((x + mu) / v).ceil() as i32);
            let (klo, khi) = (block_of(glo), block_of(ghi));
            for kz in klo[2]..=khi[2] {
                for ky in klo[1]..=khi[1] {
                    for kx in klo[0]..=khi[0] {
                        if seen.insert([kx, ky, kz], ()).is_none() {
                            order.push([kx, ky, kz]);
                        }
                    }
                }
            }
        }
    }
    Ok(order)
}

/// Allocates the blocks of a frame's truncation bands ([`touched_blocks`]) under the budget
/// ([`HostVolume::allocate_blocks`]: first-touch order, the later new blocks are refused).
pub fn allocate(volume: &mut HostVolume, frame: &DepthFrame, k: &Intrinsics, pose: &Pose) -> Result<AllocationReport> {
    Ok(allocate_listed(volume, frame, k, pose)?.0)
}

/// [`allocate`], and the blocks the frame then integrates (touched minus refused).
fn allocate_listed(volume: &mut HostVolume, frame: &DepthFrame, k: &Intrinsics, pose: &Pose) -> Result<(AllocationReport, Vec<[i32; 3]>)> {
    let blocks = touched_blocks(volume.params(), frame, k, pose)?;
    Ok(volume.allocate_blocks_listed(blocks))
}

/// Allocates ([`allocate`]) then integrates one frame into the blocks it touches.
///
/// The frame updates only the blocks its allocation touched (new or existing; refused blocks
/// do not exist), as Open3D's `VoxelBlockGrid` does: integration then costs in proportion to
/// the frame, not to the model, and a block of the model the frame's bands do not reach is
/// left as it is even when it is in view (its free space is not carved by this frame).
///
/// For every voxel `g` of every such block, f32, in this order:
/// `p_w = g * v`; `p_c = T_cw * p_w` (`T_cw` = `pose.inverse()` in f64, then f32); skip if
/// `p_c.z <= 0`; `u = fx * p_c.x / p_c.z + cx`, `v' = fy * p_c.y / p_c.z + cy`;
/// `ui = floor(u + 0.5)`, `vi = floor(v' + 0.5)`, skip unless inside the image; `d` =
/// depth at `(ui, vi)`, skip unless valid; `w_obs` = confidence there (1 without a map), skip
/// unless finite and `> 0`; `lambda = sqrt(1 + ((u - cx) / fx)^2 + ((v' - cy) / fy)^2)`;
/// `sdf = (d - p_c.z) * lambda`, skip if `sdf < -mu`; `tsdf_obs = min(1, sdf / mu)`; then
/// `tsdf = (tsdf * W + tsdf_obs * w_obs) / (W + w_obs)`, per colour channel
/// `c = (c * W + c_obs * w_obs) / (W + w_obs)` (only with a colour image), and
/// `W = min(W + w_obs, weight_cap)`.
pub fn integrate(volume: &mut HostVolume, frame: &DepthFrame, k: &Intrinsics, pose: &Pose) -> Result<IntegrationReport> {
    let (allocation, active) = allocate_listed(volume, frame, k, pose)?;
    let params = *volume.params();
    let cam = Camera32::from(k);
    let t_cw = pose.inverse().matrix_f32();
    let (v, mu, cap) = (params.voxel_size, params.truncation, params.weight_cap);
    let (w, h) = (cam.width as f32, cam.height as f32);
    let mut voxels_updated = 0;
    for key in active {
        let Some(block) = volume.block_mut(key) else { continue };
        for (i, vox) in block.voxels.iter_mut().enumerate() {
            let pc = transform(&t_cw, voxel_position(block_voxel(key, i), v));
            if pc[2] <= 0.0 {
                continue;
            }
            let u = cam.fx * pc[0] / pc[2] + cam.cx;
            let vv = cam.fy * pc[1] / pc[2] + cam.cy;
            let (ui, vi) = ((u + 0.5).floor(), (vv + 0.5).floor());
            // written so that NaN fails too
            if !(ui >= 0.0 && ui < w && vi >= 0.0 && vi < h) {
                continue;
            }
            let pix = vi as usize * cam.width + ui as usize;
            let d = frame.depth[pix];
            if !valid_depth(d, &params) {
                continue;
            }
            let w_obs = frame.confidence.map_or(1.0, |c| c[pix]);
            if !valid_weight(w_obs) {
                continue;
            }
            let (rx, ry) = ((u - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy);
            let lambda = (1.0 + rx * rx + ry * ry).sqrt();
            let sdf = (d - pc[2]) * lambda;
            if sdf < -mu {
                continue;
            }
            let tsdf_obs = (sdf / mu).min(1.0);
            let w_old = vox.weight;
            let w_sum = w_old + w_obs;
            vox.tsdf = (vox.tsdf * w_old + tsdf_obs * w_obs) / w_sum;
            if let Some(color) = frame.color {
                let c_obs = color[pix];
                for (c, o) in vox.color.iter_mut().zip(c_obs) {
                    *c = (*c * w_old + o * w_obs) / w_sum;
                }
            }
            vox.weight = w_sum.min(cap);
            voxels_updated += 1;
        }
    }
    Ok(IntegrationReport { allocation, voxels_updated })
}
