//! The TSDF volume's model, shared by the GPU volume, the CPU mesher and the CPU oracle: its
//! parameters ([`TsdfParams`]), the block lattice, the voxel ([`Voxel`]), the sparse volume in
//! host memory ([`HostVolume`]: a hash map from block coordinates to dense blocks) with the
//! block budget's allocation rule ([`AllocationReport`]), and the raycast's marching constants.
//!
//! The lattice: voxel `g` (integer coordinates) sits at world point `g * voxel_size`. Voxels
//! are grouped in blocks of [`BLOCK`]^3; block `k = floor(g / BLOCK)` (component-wise floor
//! division, [`block_of`]), local index `l = g - BLOCK * k`, linear
//! `l.x + BLOCK * (l.y + BLOCK * l.z)` ([`local_index`], [`block_voxel`]). A voxel holds a
//! truncated signed distance normalised by the truncation `mu` (in [-1, 1], positive in front
//! of the surface, i.e. towards the camera), a weight and a colour (`docs/fusion.md`).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::error::{Error, Result};

/// Voxels per block side.
pub const BLOCK: i32 = 8;
/// Voxels per block.
pub const BLOCK_VOXELS: usize = (BLOCK * BLOCK * BLOCK) as usize;

/// Parameters of a TSDF volume and its integration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TsdfParams {
    /// Voxel edge in metres.
    pub voxel_size: f32,
    /// Truncation distance `mu` in metres (a few voxels).
    pub truncation: f32,
    /// Depths outside `[depth_min, depth_max]` (metres) are not fused.
    pub depth_min: f32,
    pub depth_max: f32,
    /// Cap of the running weight (the model can still change after this many observations).
    pub weight_cap: f32,
    /// Most blocks the volume holds.
    pub block_budget: u32,
}

impl Default for TsdfParams {
    fn default() -> Self {
        TsdfParams { voxel_size: 0.01, truncation: 0.04, depth_min: 0.1, depth_max: 4.0, weight_cap: 64.0, block_budget: 1 << 16 }
    }
}

impl TsdfParams {
    /// Checks the values are usable.
    pub fn validate(&self) -> Result<()> {
        let p = self;
        let fin = [p.voxel_size, p.truncation, p.depth_min, p.depth_max, p.weight_cap].iter().all(|v| v.is_finite());
        if !fin || p.voxel_size <= 0.0 || p.truncation < p.voxel_size || p.depth_min < 0.0 || p.depth_max <= p.depth_min
            || p.weight_cap <= 0.0 || p.block_budget == 0
        {
            return Err(Error::InvalidArgument(format!(
                "TSDF parameters {p:?}: need voxel size > 0, truncation >= voxel size, 0 <= depth min < depth max, weight cap > 0, block budget > 0"
            )));
        }
        Ok(())
    }
}

/// Block coordinates of voxel `g`.
pub fn block_of(g: [i32; 3]) -> [i32; 3] {
    [g[0].div_euclid(BLOCK), g[1].div_euclid(BLOCK), g[2].div_euclid(BLOCK)]
}

/// The voxel lattice point `g * voxel_size` (each axis `g as f32 * v`).
#[inline]
pub fn voxel_position(g: [i32; 3], voxel_size: f32) -> [f32; 3] {
    [g[0] as f32 * voxel_size, g[1] as f32 * voxel_size, g[2] as f32 * voxel_size]
}

// The raycast's marching rule (`docs/fusion.md`; the oracle's `raycast_pixel` and the GPU
// kernel follow it):

/// A free-space step is `max(v, STEP_FRACTION * F * mu)` (`F` the sampled tsdf, `F * mu` the
/// distance to the surface it predicts).
pub const STEP_FRACTION: f32 = 0.8;
/// After leaving an unallocated block's cells the ray moves on by `v / BLOCK_EXIT_DIVISOR`
/// past the exit point, so the next sample is inside the next block's cells.
pub const BLOCK_EXIT_DIVISOR: f32 = 16.0;

/// What a frame's allocation did. `touched = (already allocated) + allocated + refused`; the
/// frame integrates the `touched - refused` blocks ([`AllocationReport::active`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AllocationReport {
    /// Distinct blocks the frame's truncation bands cover.
    pub touched: usize,
    /// Blocks newly allocated.
    pub allocated: usize,
    /// New blocks not allocated because the volume held `block_budget` blocks: their part of
    /// the surface is not fused (the caller must warn; nothing else is affected).
    pub refused: usize,
}

impl AllocationReport {
    /// The blocks the frame integrates: those it touches that are allocated (existing or new).
    pub fn active(&self) -> usize {
        self.touched - self.refused
    }
}

/// One voxel: normalised truncated signed distance (`sdf / mu` in [-1, 1], positive in front
/// of the surface), the running weight `W` and the running colour (RGB in [0, 1]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Voxel {
    pub tsdf: f32,
    pub weight: f32,
    pub color: [f32; 3],
}

impl Voxel {
    /// What a newly allocated voxel holds: tsdf 1 (free), weight 0 (never observed), colour 0.
    pub const EMPTY: Voxel = Voxel { tsdf: 1.0, weight: 0.0, color: [0.0; 3] };
}

/// A dense block of [`BLOCK`]^3 voxels, indexed by the local linear index
/// `l.x + BLOCK * (l.y + BLOCK * l.z)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    pub voxels: [Voxel; BLOCK_VOXELS],
}

impl Block {
    fn new() -> Box<Block> {
        Box::new(Block { voxels: [Voxel::EMPTY; BLOCK_VOXELS] })
    }
}

/// The local linear index of voxel `g` inside its block.
#[inline]
pub fn local_index(g: [i32; 3]) -> usize {
    let l = [g[0].rem_euclid(BLOCK), g[1].rem_euclid(BLOCK), g[2].rem_euclid(BLOCK)];
    (l[0] + BLOCK * (l[1] + BLOCK * l[2])) as usize
}

/// A small hasher for block keys (the std default, SipHash, is several times slower here):
/// the words are folded in by multiply-rotate and the result goes through the murmur3
/// finaliser. Iteration order never matters: every caller that walks the map sorts the keys.
#[derive(Default)]
pub(crate) struct BlockHasher(u64);

impl Hasher for BlockHasher {
    fn finish(&self) -> u64 {
        let mut h = self.0;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        h ^ (h >> 33)
    }
    fn write(&mut self, bytes: &[u8]) {
        for c in bytes.chunks(4) {
            let mut w = [0u8; 4];
            w[..c.len()].copy_from_slice(c);
            self.write_u64(u32::from_le_bytes(w) as u64);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0 ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(27);
    }
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
}

pub(crate) type BlockMap<V> = HashMap<[i32; 3], V, BuildHasherDefault<BlockHasher>>;

/// The sparse TSDF volume in host memory: what the GPU volume reads back for the CPU mesher
/// ([`crate::fusion::Volume::to_host`]) and what the CPU oracle integrates into
/// ([`crate::fusion::reference::integrate`]). Blocks are allocated by
/// [`HostVolume::allocate_blocks`] up to `params.block_budget`; voxels are read through
/// [`HostVolume::voxel`] and written by the oracle's integration or directly
/// ([`HostVolume::set_voxel`], [`HostVolume::fill_with`]).
#[derive(Clone, Debug)]
pub struct HostVolume {
    params: TsdfParams,
    blocks: BlockMap<Box<Block>>,
}

impl HostVolume {
    /// An empty volume; fails on unusable parameters ([`TsdfParams::validate`]).
    pub fn new(params: TsdfParams) -> Result<HostVolume> {
        params.validate()?;
        Ok(HostVolume { params, blocks: BlockMap::default() })
    }

    pub fn params(&self) -> &TsdfParams {
        &self.params
    }

    pub fn voxel_size(&self) -> f32 {
        self.params.voxel_size
    }

    /// Allocated blocks.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Bytes the voxel payload of the allocated blocks takes (20 bytes a voxel here).
    pub fn voxel_bytes(&self) -> usize {
        self.blocks.len() * std::mem::size_of::<Block>()
    }

    pub fn contains_block(&self, k: [i32; 3]) -> bool {
        self.blocks.contains_key(&k)
    }

    pub fn block(&self, k: [i32; 3]) -> Option<&Block> {
        self.blocks.get(&k).map(|b| &**b)
    }

    /// The allocated block coordinates, sorted (lexicographic on `[x, y, z]`).
    pub fn block_coords(&self) -> Vec<[i32; 3]> {
        let mut keys: Vec<[i32; 3]> = self.blocks.keys().copied().collect();
        keys.sort_unstable();
        keys
    }

    /// Allocates the given blocks, in the order given, skipping ones already allocated and
    /// duplicates, until the budget is reached; the rest of the new ones are refused and
    /// counted. Existing blocks are never touched. The counts do not depend on the order; which
    /// blocks are refused does (here: the later ones).
    pub fn allocate_blocks(&mut self, blocks: impl IntoIterator<Item = [i32; 3]>) -> AllocationReport {
        self.allocate_blocks_listed(blocks).0
    }

    /// [`HostVolume::allocate_blocks`], and the distinct requested blocks that are allocated after it
    /// (already allocated or new, i.e. touched minus refused) in first-request order: the
    /// blocks a frame integrates.
    pub fn allocate_blocks_listed(&mut self, blocks: impl IntoIterator<Item = [i32; 3]>) -> (AllocationReport, Vec<[i32; 3]>) {
        let budget = self.params.block_budget as usize;
        let mut seen: BlockMap<()> = BlockMap::default();
        let mut report = AllocationReport::default();
        let mut active = Vec::new();
        for k in blocks {
            if seen.insert(k, ()).is_some() {
                continue;
            }
            report.touched += 1;
            if self.blocks.contains_key(&k) {
                active.push(k);
                continue;
            }
            if self.blocks.len() < budget {
                self.blocks.insert(k, Block::new());
                report.allocated += 1;
                active.push(k);
            } else {
                report.refused += 1;
            }
        }
        (report, active)
    }

    /// Allocates every block holding a voxel `g` with `lo <= g * v <= hi` on all axes (world
    /// metres), in lexicographic order `[x, y, z]`, under the budget as [`HostVolume::allocate_blocks`].
    pub fn allocate_region(&mut self, lo: [f32; 3], hi: [f32; 3]) -> AllocationReport {
        let v = self.params.voxel_size;
        let glo = lo.map(|x| (x / v).ceil() as i32);
        let ghi = hi.map(|x| (x / v).floor() as i32);
        let (klo, khi) = (block_of(glo), block_of(ghi));
        let mut keys = Vec::new();
        for kx in klo[0]..=khi[0] {
            for ky in klo[1]..=khi[1] {
                for kz in klo[2]..=khi[2] {
                    keys.push([kx, ky, kz]);
                }
            }
        }
        self.allocate_blocks(keys)
    }

    /// Voxel `g`, or `None` when its block is not allocated.
    #[inline]
    pub fn voxel(&self, g: [i32; 3]) -> Option<&Voxel> {
        self.blocks.get(&block_of(g)).map(|b| &b.voxels[local_index(g)])
    }

    /// Sets voxel `g`; false (and nothing written) when its block is not allocated.
    pub fn set_voxel(&mut self, g: [i32; 3], voxel: Voxel) -> bool {
        match self.blocks.get_mut(&block_of(g)) {
            Some(b) => {
                b.voxels[local_index(g)] = voxel;
                true
            }
            None => false,
        }
    }

    /// Sets every voxel of every allocated block to `f(g * v)` (its world position), e.g. an
    /// analytic signed distance field for the tests of the raycast and the marching cubes.
    pub fn fill_with(&mut self, f: impl Fn([f32; 3]) -> Voxel) {
        let v = self.params.voxel_size;
        for (k, block) in self.blocks.iter_mut() {
            for (i, vox) in block.voxels.iter_mut().enumerate() {
                *vox = f(voxel_position(block_voxel(*k, i), v));
            }
        }
    }

    /// Every allocated block with its coordinates, in no particular order.
    pub fn blocks(&self) -> impl Iterator<Item = ([i32; 3], &Block)> {
        self.blocks.iter().map(|(k, b)| (*k, &**b))
    }

    /// Block `k` for writing, when allocated.
    pub fn block_mut(&mut self, k: [i32; 3]) -> Option<&mut Block> {
        self.blocks.get_mut(&k).map(|b| &mut **b)
    }
}

/// The voxel coordinates of local linear index `i` of block `k`.
#[inline]
pub fn block_voxel(k: [i32; 3], i: usize) -> [i32; 3] {
    let i = i as i32;
    [BLOCK * k[0] + i % BLOCK, BLOCK * k[1] + (i / BLOCK) % BLOCK, BLOCK * k[2] + i / (BLOCK * BLOCK)]
}
