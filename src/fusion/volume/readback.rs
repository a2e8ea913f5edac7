//! The volume to and from host memory: its blocks read back into a [`HostVolume`] (only the
//! atlas rows in use), which the CPU marching cubes meshes ([`crate::fusion::Volume::extract_mesh`])
//! and the tests compare with the oracle; and a [`HostVolume`]'s voxels written into the atlas
//! (an analytic field, to raycast).

use crate::error::Result;
use crate::fusion::tsdf::{HostVolume, Voxel};
use crate::gpu::buffers::read_buffer;
use crate::gpu::tensor::read_texture;
use crate::gpu::Gpu;

use super::atlas::{pack_rgb, unpack_rgb};
use super::storage::Storage;
use super::table::unpack_key;

/// The block keys of atlas slots `0 .. slots` (0 where a slot was lost to a full table).
pub(super) fn block_keys(gpu: &Gpu, st: &Storage, slots: u32) -> Result<Vec<u32>> {
    if slots == 0 {
        return Ok(Vec::new());
    }
    Ok(bytemuck::pod_collect_to_vec(&read_buffer(gpu, &st.table.block_keys, 4 * slots as u64)?))
}

/// The blocks of `keys` (by slot) read back into a [`HostVolume`] (same parameters; an
/// unobserved voxel reads as [`Voxel::EMPTY`], colours as the stored 8-bit values / 255).
pub(super) fn to_host(gpu: &Gpu, st: &Storage, keys: &[u32]) -> Result<HostVolume> {
    let mut out = HostVolume::new(st.params)?;
    if keys.is_empty() {
        return Ok(out);
    }
    let extent = st.atlas.used_extent(keys.len() as u32);
    let read = |t: &wgpu::Texture| -> Result<Vec<u32>> { Ok(bytemuck::pod_collect_to_vec(&read_texture(gpu, t, 4, wgpu::Origin3d::ZERO, extent)?)) };
    let v = &st.voxels;
    let (tsdf, weight, color) = (read(&v.tsdf)?, read(&v.weight)?, read(&v.color)?);
    let coords: Vec<[i32; 3]> = keys.iter().filter(|&&k| k != 0).map(|&k| unpack_key(k)).collect();
    out.allocate_blocks(coords);
    for (s, &key) in keys.iter().enumerate() {
        if key == 0 {
            continue;
        }
        let block = out.block_mut(unpack_key(key)).expect("allocated above, under the same budget");
        for (i, vox) in block.voxels.iter_mut().enumerate() {
            let t = st.atlas.texel_index(extent, s as u32, i);
            let w = f32::from_bits(weight[t]);
            *vox = if w > 0.0 { Voxel { tsdf: f32::from_bits(tsdf[t]), weight: w, color: unpack_rgb(color[t]) } } else { Voxel::EMPTY };
        }
    }
    Ok(out)
}

/// Writes `volume`'s voxels (colours rounded to 8 bits) into the atlas slots of `keys` (the
/// slots its blocks were just allocated in), and waits.
pub(super) fn write_host(gpu: &Gpu, st: &Storage, keys: &[u32], volume: &HostVolume) -> Result<()> {
    if keys.is_empty() {
        return Ok(());
    }
    let extent = st.atlas.used_extent(keys.len() as u32);
    let n = (extent.width * extent.height * extent.depth_or_array_layers) as usize;
    let (mut tsdf, mut weight, mut color) = (vec![0u32; n], vec![0u32; n], vec![0u32; n]);
    for (s, &key) in keys.iter().enumerate() {
        // a slot lost to a full table holds no block
        let Some(block) = (key != 0).then(|| volume.block(unpack_key(key))).flatten() else { continue };
        for (i, vox) in block.voxels.iter().enumerate() {
            let t = st.atlas.texel_index(extent, s as u32, i);
            if vox.weight > 0.0 {
                tsdf[t] = vox.tsdf.to_bits();
                weight[t] = vox.weight.to_bits();
                color[t] = pack_rgb(vox.color);
            }
        }
    }
    let v = &st.voxels;
    for (t, data) in [(&v.tsdf, &tsdf), (&v.weight, &weight), (&v.color, &color)] {
        gpu.queue.write_texture(
            wgpu::TexelCopyTextureInfo { texture: t, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
            bytemuck::cast_slice(data),
            wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(4 * extent.width), rows_per_image: Some(extent.height) },
            extent,
        );
    }
    gpu.wait()
}
