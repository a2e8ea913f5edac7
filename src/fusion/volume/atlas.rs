//! The volume's voxel storage: three 3D texture atlases sized for the block budget at creation,
//! tsdf `r32float`, weight `r32float`, colour `r32uint` (RGBA8, red in the low byte): 12 bytes a
//! voxel, 6 KiB a block. Block slot `s` is a 64 x 8 texel tile ([`Atlas`]), so a block is one
//! contiguous run of each texture where textures are linear (CPU drivers). Textures are
//! zero-initialised; a voxel of weight 0 is unobserved whatever its tsdf (a new
//! [`Voxel::EMPTY`](crate::fusion::tsdf::Voxel::EMPTY) holds tsdf 1, which the update never
//! reads: `tsdf * 0`), so a new block needs no clearing. An observed voxel's tsdf is never
//! stored as +0.0 (a 0 is stored as -0.0, the same number: [`stored_tsdf_bits`]), so a voxel's
//! tsdf bits are 0 exactly where its weight is 0 and the raycast reads the tsdf atlas alone.
//! Colour is stored with 8 bits a channel after each update (as InfiniTAM and nvblox do): each
//! update rounds to the nearest 1/255.

use crate::error::{Error, Result};
use crate::fusion::tsdf::{BLOCK, BLOCK_VOXELS};

/// Bytes of voxel storage per voxel (tsdf, weight, colour) and per block.
pub const VOXEL_BYTES: u64 = 12;
pub const BLOCK_BYTES: u64 = VOXEL_BYTES * BLOCK_VOXELS as u64;

/// Texels a block takes along x (its 8 z-layers side by side).
const TILE_W: u32 = (BLOCK * BLOCK) as u32;

/// How the blocks of a budget are laid out in the 3D texture atlases: block slot `s` is a tile
/// of 64 x 8 texels in slice `s / rows`, rows `8 (s % rows) ..`; voxel `l` of the block is texel
/// `(8 l.z + l.x, 8 (s % rows) + l.y, s / rows)`. A block's voxels are then one contiguous 2 KiB
/// run of each texture where textures are linear in memory (CPU drivers), instead of 64 runs
/// of 32 bytes in 64 pages for an 8^3 cube of texels; a GPU's tiled textures do not mind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Atlas {
    /// Blocks per slice (along y).
    pub rows: u32,
    /// Slices (texture depth).
    pub slices: u32,
}

impl Atlas {
    /// The layout of at least `budget` blocks in textures of at most `max_dim` texels a side:
    /// `rows = min(max_dim / 8, budget)`, `slices = ceil(budget / rows)`; at most
    /// `max_dim / 8 * max_dim` blocks.
    pub fn for_budget(budget: u32, max_dim: u32) -> Result<Atlas> {
        let l = (max_dim / BLOCK as u32) as u64;
        let (b, most) = (budget as u64, l * max_dim as u64);
        if b == 0 || max_dim < TILE_W || b > most {
            return Err(Error::InvalidArgument(format!(
                "a block budget of {budget} needs a voxel atlas of more than {max_dim} texels a side, this device's \
                 max_texture_dimension_3d; at most {most} blocks fit (about {} GiB): lower the block budget",
                (most * BLOCK_BYTES) >> 30
            )));
        }
        let rows = b.min(l);
        Ok(Atlas { rows: rows as u32, slices: b.div_ceil(rows) as u32 })
    }

    pub fn slots(&self) -> u64 {
        self.rows as u64 * self.slices as u64
    }

    /// Texture size in texels.
    pub fn extent(&self) -> wgpu::Extent3d {
        wgpu::Extent3d { width: TILE_W, height: BLOCK as u32 * self.rows, depth_or_array_layers: self.slices }
    }

    /// The texel of voxel `l` (local coordinates) of slot `s`.
    pub fn texel(&self, s: u32, l: [u32; 3]) -> [u32; 3] {
        [BLOCK as u32 * l[2] + l[0], BLOCK as u32 * (s % self.rows) + l[1], s / self.rows]
    }

    /// The region (from texel 0) holding slots `0 .. n`: the first slice's rows while they fit,
    /// else whole slices.
    pub fn used_extent(&self, n: u32) -> wgpu::Extent3d {
        let e = BLOCK as u32;
        if n <= self.rows {
            wgpu::Extent3d { width: TILE_W, height: e * n, depth_or_array_layers: 1 }
        } else {
            wgpu::Extent3d { width: TILE_W, height: e * self.rows, depth_or_array_layers: n.div_ceil(self.rows) }
        }
    }

    /// The index of voxel `i` (local linear index) of slot `s` in a read-back `extent` region.
    pub(super) fn texel_index(&self, extent: wgpu::Extent3d, s: u32, i: usize) -> usize {
        let i = i as u32;
        let e = BLOCK as u32;
        let [x, y, z] = self.texel(s, [i % e, (i / e) % e, i / (e * e)]);
        ((z * extent.height + y) * extent.width + x) as usize
    }
}

/// The bits the tsdf atlas holds for an observed voxel of tsdf `f`: `f`'s, with +0.0 stored as
/// -0.0, so that 0 bits mean "never observed" (what the integration kernel's `stored_tsdf` does).
pub fn stored_tsdf_bits(f: f32) -> u32 {
    match f.to_bits() {
        0 => (-0.0f32).to_bits(),
        b => b,
    }
}

/// RGB in [0, 1] as the volume's RGBA8 (`round(255 clamp(c, 0, 1))`, alpha 255).
pub fn pack_rgb(c: [f32; 3]) -> u32 {
    let q = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u32;
    q(c[0]) | (q(c[1]) << 8) | (q(c[2]) << 16) | (255 << 24)
}

pub fn unpack_rgb(c: u32) -> [f32; 3] {
    [(c & 255) as f32 / 255.0, ((c >> 8) & 255) as f32 / 255.0, ((c >> 16) & 255) as f32 / 255.0]
}
