//! The sparse block volume: a hash map from block coordinates to dense 8^3 blocks.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::error::Result;
use crate::fusion::{block_of, TsdfParams, BLOCK, BLOCK_VOXELS};

use super::integrate::AllocationReport;
use super::voxel_position;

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

/// The sparse TSDF volume (CPU reference). Blocks are allocated by [`Volume::allocate_blocks`]
/// (which [`allocate`](super::allocate) and [`integrate`](super::integrate) call) up to
/// `params.block_budget`; voxels are read through [`Volume::voxel`] and written by the
/// integration or directly ([`Volume::set_voxel`], [`Volume::fill_with`]).
#[derive(Clone, Debug)]
pub struct Volume {
    params: TsdfParams,
    blocks: BlockMap<Box<Block>>,
}

impl Volume {
    /// An empty volume; fails on unusable parameters ([`TsdfParams::validate`]).
    pub fn new(params: TsdfParams) -> Result<Volume> {
        params.validate()?;
        Ok(Volume { params, blocks: BlockMap::default() })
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

    /// [`Self::allocate_blocks`], and the distinct requested blocks that are allocated after it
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
    /// metres), in lexicographic order `[x, y, z]`, under the budget as [`Self::allocate_blocks`].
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
