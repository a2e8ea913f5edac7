//! The volume to and from host memory, one way for every use: the allocated blocks' voxels read
//! back as the device stores them ([`BlockData`]: sorted block keys, tsdf, weight, RGBA8 colour
//! per voxel), which become a [`HostVolume`] for the CPU marching cubes
//! ([`crate::fusion::Volume::extract_mesh`]) and the tests' comparisons with the oracle, or a
//! volume file ([`super::persist`]); and a [`BlockData`] written into a volume's atlas (a
//! loaded file, or a [`HostVolume`]'s analytic field, to raycast).

use crate::error::{Error, Result};
use crate::fusion::tsdf::{HostVolume, TsdfParams, Voxel, BLOCK_VOXELS};
use crate::gpu::buffers::read_buffer;
use crate::gpu::tensor::read_texture;
use crate::gpu::Gpu;

use super::atlas::{pack_rgb, stored_tsdf_bits, unpack_rgb};
use super::storage::Storage;
use super::table::unpack_key;

/// A volume's allocated blocks in host memory, bit for bit what the device stores: block `b`
/// (coordinates `keys[b]`, sorted ascending, distinct) holds voxels `BLOCK_VOXELS * b ..` of
/// each array, voxel `l` of the block at its local linear index `l.x + 8 (l.y + 8 l.z)`
/// ([`crate::fusion::tsdf::local_index`]). A voxel never observed holds weight 0, tsdf 0 and
/// colour 0 (the zero-initialised atlas); colour is RGBA8 with red in the low byte, alpha 255
/// once a colour was fused into the voxel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BlockData {
    pub keys: Vec<[i32; 3]>,
    pub tsdf: Vec<f32>,
    pub weight: Vec<f32>,
    pub color: Vec<u32>,
}

impl BlockData {
    /// Blocks held.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Bytes of voxel payload (12 a voxel).
    pub fn bytes(&self) -> u64 {
        12 * (self.keys.len() * BLOCK_VOXELS) as u64
    }

    /// Checks the arrays' lengths against the keys and that the keys are sorted and distinct.
    pub fn check(&self) -> Result<()> {
        let n = self.keys.len() * BLOCK_VOXELS;
        if self.tsdf.len() != n || self.weight.len() != n || self.color.len() != n {
            return Err(Error::shape("volume blocks", format!("{} blocks need {n} voxels, found {} / {} / {}", self.keys.len(), self.tsdf.len(), self.weight.len(), self.color.len())));
        }
        if let Some(w) = self.keys.windows(2).find(|w| w[0] >= w[1]) {
            return Err(Error::InvalidArgument(format!("volume blocks: keys not sorted and distinct ({:?} before {:?})", w[0], w[1])));
        }
        Ok(())
    }

    /// A [`HostVolume`]'s blocks as the device would store them (colours rounded to 8 bits;
    /// unobserved voxels, weight 0, as zeros; an observed tsdf of 0 as -0.0, the atlas's rule).
    pub fn from_host(volume: &HostVolume) -> BlockData {
        let keys = volume.block_coords();
        let n = keys.len() * BLOCK_VOXELS;
        let mut out = BlockData { tsdf: vec![0.0; n], weight: vec![0.0; n], color: vec![0; n], keys };
        for (b, &k) in out.keys.iter().enumerate() {
            let block = volume.block(k).expect("a key of the volume");
            for (i, vox) in block.voxels.iter().enumerate() {
                if vox.weight > 0.0 {
                    let j = b * BLOCK_VOXELS + i;
                    (out.tsdf[j], out.weight[j], out.color[j]) = (f32::from_bits(stored_tsdf_bits(vox.tsdf)), vox.weight, pack_rgb(vox.color));
                }
            }
        }
        out
    }

    /// The blocks as a [`HostVolume`] with `params` (an unobserved voxel reads as
    /// [`Voxel::EMPTY`], colours as the stored 8-bit values / 255); fails when they are more
    /// than its budget.
    pub fn to_host(&self, params: TsdfParams) -> Result<HostVolume> {
        let mut out = HostVolume::new(params)?;
        let report = out.allocate_blocks(self.keys.iter().copied());
        if report.refused > 0 {
            return Err(Error::InvalidArgument(format!("{} blocks over a budget of {}", self.keys.len(), params.block_budget)));
        }
        for (b, &k) in self.keys.iter().enumerate() {
            let block = out.block_mut(k).expect("allocated above");
            for (i, vox) in block.voxels.iter_mut().enumerate() {
                let j = b * BLOCK_VOXELS + i;
                let w = self.weight[j];
                *vox = if w > 0.0 { Voxel { tsdf: self.tsdf[j], weight: w, color: unpack_rgb(self.color[j]) } } else { Voxel::EMPTY };
            }
        }
        Ok(out)
    }
}

/// The block keys of atlas slots `0 .. slots` (0 where a slot was lost to a full table).
pub(super) fn block_keys(gpu: &Gpu, st: &Storage, slots: u32) -> Result<Vec<u32>> {
    if slots == 0 {
        return Ok(Vec::new());
    }
    Ok(bytemuck::pod_collect_to_vec(&read_buffer(gpu, &st.table.block_keys, 4 * slots as u64)?))
}

/// The blocks of `keys` (packed, by slot; 0 for a slot without a block) read back, sorted by
/// their coordinates. The three textures are read one after another, so the host holds one
/// texture's region in passing besides the result.
pub(super) fn read_blocks(gpu: &Gpu, st: &Storage, keys: &[u32]) -> Result<BlockData> {
    let mut order: Vec<(usize, [i32; 3])> = keys.iter().enumerate().filter(|(_, &k)| k != 0).map(|(s, &k)| (s, unpack_key(k))).collect();
    order.sort_unstable_by_key(|&(_, k)| k);
    let n = order.len() * BLOCK_VOXELS;
    let mut out = BlockData { keys: order.iter().map(|&(_, k)| k).collect(), tsdf: Vec::new(), weight: Vec::new(), color: Vec::new() };
    if order.is_empty() {
        return Ok(out);
    }
    let extent = st.atlas.used_extent(keys.len() as u32);
    let read = |t: &wgpu::Texture| -> Result<Vec<u32>> {
        let raw: Vec<u32> = bytemuck::pod_collect_to_vec(&read_texture(gpu, t, 4, wgpu::Origin3d::ZERO, extent)?);
        let mut v = Vec::with_capacity(n);
        for &(s, _) in &order {
            v.extend((0..BLOCK_VOXELS).map(|i| raw[st.atlas.texel_index(extent, s as u32, i)]));
        }
        Ok(v)
    };
    let v = &st.voxels;
    out.tsdf = read(&v.tsdf)?.into_iter().map(f32::from_bits).collect();
    out.weight = read(&v.weight)?.into_iter().map(f32::from_bits).collect();
    out.color = read(&v.color)?;
    Ok(out)
}

/// Writes `data`'s voxels into the atlas slots of `keys` (packed, by slot: the slots `data`'s
/// blocks were just allocated in; a slot whose block `data` does not hold is left as it is),
/// and waits.
pub(super) fn write_blocks(gpu: &Gpu, st: &Storage, keys: &[u32], data: &BlockData) -> Result<()> {
    if keys.is_empty() {
        return Ok(());
    }
    let extent = st.atlas.used_extent(keys.len() as u32);
    let texels = (extent.width * extent.height * extent.depth_or_array_layers) as usize;
    let slots: Vec<(u32, usize)> = keys
        .iter()
        .enumerate()
        .filter(|(_, &k)| k != 0)
        .filter_map(|(s, &k)| data.keys.binary_search(&unpack_key(k)).ok().map(|b| (s as u32, b)))
        .collect();
    let v = &st.voxels;
    // the atlas's rule (atlas.rs): tsdf bits 0 exactly where the weight is 0, an observed 0
    // as -0.0 (the identity on blocks read from a device)
    let tsdf: Vec<u32> = data.tsdf.iter().zip(&data.weight).map(|(&t, &w)| if w > 0.0 { stored_tsdf_bits(t) } else { 0 }).collect();
    let weight: &[u32] = bytemuck::cast_slice(&data.weight);
    for (t, src) in [(&v.tsdf, &tsdf[..]), (&v.weight, weight), (&v.color, &data.color[..])] {
        let mut texture = vec![0u32; texels];
        for &(s, b) in &slots {
            for i in 0..BLOCK_VOXELS {
                texture[st.atlas.texel_index(extent, s, i)] = src[b * BLOCK_VOXELS + i];
            }
        }
        gpu.queue.write_texture(
            wgpu::TexelCopyTextureInfo { texture: t, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
            bytemuck::cast_slice(&texture),
            wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(4 * extent.width), rows_per_image: Some(extent.height) },
            extent,
        );
    }
    gpu.wait()
}
