//! The volume's block table: open addressing in one storage buffer, `capacity` (a power of two,
//! at least twice the budget) packed keys, then `capacity` block slot indices; linear probing
//! from `(x * 73856093 ^ y * 19349669 ^ z * 83492791) mod capacity` for at most [`MAX_PROBES`]
//! slots. A key packs the block coordinates, each in `[-512, 512)`, into one u32 (10 bits an axis
//! and a valid bit); blocks outside that range are clipped off the pixel's band and the pixel is
//! counted ([`super::FrameReport::out_of_range_pixels`]), never wrapped. A per-slot frame stamp
//! makes each touched block enter the frame's active list once; the slot-to-key list
//! (`block_keys`) says which block each atlas slot holds.
//!
//! Lookups (touch, raycast) read an `r32uint` texture copy of the table, refreshed at the start
//! of the next submission after a frame allocated blocks ([`BlockTable::sync`]); an occupancy
//! bit per superblock of 8^3 blocks lets the raycast cross empty space without probing. The
//! WGSL side (keys, hash, probing) is `shaders/lib/fusion.wgsl`.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{Error, Result};
use crate::gpu::buffers::storage_buffer;
use crate::gpu::Gpu;

mod consts {
    crate::gpu::shader::wgsl_consts! { TABLE:
        /// Set in every packed block key (0 is an empty slot).
        KEY_VALID: u32 = 1 << 31,
        /// Block coordinates are stored as `k + KEY_BIAS` in 10 bits: `k` in `[-512, 512)`.
        KEY_BIAS: u32 = 512,
        /// No block.
        NONE: u32 = u32::MAX,
        /// Longest probe sequence of the block table and the frame's candidate set.
        MAX_PROBES: u32 = 128,
        /// Words a row of the block table's texture copy.
        TABLE_TEX_W: u32 = 4096,
        /// Occupancy: one bit per superblock of 8^3 blocks (128^3 of them cover the key range)
        /// set when one of its blocks is allocated, so the raycast crosses empty space without
        /// probing the block table. `OCC_DIM` superblocks an axis.
        OCC_DIM: u32 = 128,
    }
}
pub use consts::*;

/// Words of the occupancy bit set (`OCC_DIM^3` bits).
pub const OCC_WORDS: u32 = OCC_DIM * OCC_DIM * OCC_DIM / 32;

/// The packed key of block `k`, or `None` outside the key range.
pub fn pack_key(k: [i32; 3]) -> Option<u32> {
    let b = KEY_BIAS as i32;
    k.iter().all(|&c| (-b..b).contains(&c)).then(|| {
        let u = k.map(|c| (c + b) as u32);
        KEY_VALID | u[0] | (u[1] << 10) | (u[2] << 20)
    })
}

pub fn unpack_key(key: u32) -> [i32; 3] {
    let b = KEY_BIAS as i32;
    [(key & 1023) as i32 - b, ((key >> 10) & 1023) as i32 - b, ((key >> 20) & 1023) as i32 - b]
}

/// The block table's hash of block `k` for a power-of-two `capacity`.
pub fn hash_slot(k: [i32; 3], capacity: u32) -> u32 {
    ((k[0] as u32).wrapping_mul(73_856_093) ^ (k[1] as u32).wrapping_mul(19_349_669) ^ (k[2] as u32).wrapping_mul(83_492_791))
        & (capacity - 1)
}

/// Slots of the block table for a budget: the next power of two at least twice the budget (load
/// at most 0.5), at least 64.
pub fn capacity_for(budget: u32) -> u64 {
    (2 * budget as u64).next_power_of_two().max(64)
}

/// Device bytes of a table of `capacity` slots for `budget` blocks: keys and slot indices (8 B a
/// slot) and their texture copy (8 B), stamps (4 B), the slot-to-key list (4 B a block), the
/// occupancy bits and their copy.
pub fn table_bytes(capacity: u64, budget: u32) -> u64 {
    20 * capacity + 4 * budget as u64 + 8 * OCC_WORDS as u64
}

/// The size of the texture copy of `words` words (a power of two), `TABLE_TEX_W` a row.
pub(super) fn words_extent(words: u32) -> wgpu::Extent3d {
    let (width, height) = if words <= TABLE_TEX_W { (words, 1) } else { (TABLE_TEX_W, words / TABLE_TEX_W) };
    wgpu::Extent3d { width, height, depth_or_array_layers: 1 }
}

/// A 2D `r32uint` texture of `words` texels ([`words_extent`]) that a buffer is copied into,
/// for kernels that read it as a texture (cheaper than a storage buffer on CPU drivers).
fn words_texture(gpu: &Gpu, label: &str, words: u32) -> wgpu::Texture {
    gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: words_extent(words),
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::R32Uint,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

/// The block table on the device, with its texture copies.
pub(super) struct BlockTable {
    /// Slots (a power of two).
    pub capacity: u32,
    /// Keys, then slot indices (`table_rw` in the shaders).
    pub table: wgpu::Buffer,
    /// The copy touch and the raycast read (`table_tex`).
    pub table_tex: wgpu::Texture,
    pub table_view: wgpu::TextureView,
    /// The occupancy bit set (`occupancy`), and its copy (`occupancy_tex`).
    pub occupancy: wgpu::Buffer,
    pub occupancy_tex: wgpu::Texture,
    pub occupancy_view: wgpu::TextureView,
    /// The frame number that last touched each slot.
    pub stamps: wgpu::Buffer,
    /// The key of each allocated atlas slot (0 where a slot was lost to a full table).
    pub block_keys: wgpu::Buffer,
    /// The copies are out of date (a frame allocated blocks).
    dirty: AtomicBool,
}

impl BlockTable {
    /// A table for `budget` blocks; fails when it would not fit a storage binding.
    pub fn new(gpu: &Gpu, budget: u32) -> Result<BlockTable> {
        let capacity = capacity_for(budget);
        if capacity > 1 << 30 {
            return Err(Error::InvalidArgument(format!("a block budget of {budget} is over the volume's limit of 2^29 blocks")));
        }
        let capacity = capacity as u32;
        let bytes = 8 * capacity as u64;
        if bytes > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!(
                "a block budget of {budget} needs a {bytes}-byte block table, over this device's max_storage_buffer_binding_size of {}",
                gpu.limits.max_storage_buffer_binding_size
            )));
        }
        let (copy_dst, copy_src) = (wgpu::BufferUsages::COPY_DST, wgpu::BufferUsages::COPY_SRC);
        let table_tex = words_texture(gpu, "fusion block table copy", 2 * capacity);
        let occupancy_tex = words_texture(gpu, "fusion occupancy copy", OCC_WORDS);
        Ok(BlockTable {
            capacity,
            table: storage_buffer(gpu, "fusion block table", bytes, copy_dst | copy_src),
            table_view: table_tex.create_view(&Default::default()),
            table_tex,
            occupancy: storage_buffer(gpu, "fusion occupancy", 4 * OCC_WORDS as u64, copy_dst | copy_src),
            occupancy_view: occupancy_tex.create_view(&Default::default()),
            occupancy_tex,
            stamps: storage_buffer(gpu, "fusion stamps", 4 * capacity as u64, copy_dst),
            block_keys: storage_buffer(gpu, "fusion block keys", 4 * budget as u64, copy_dst | copy_src),
            dirty: AtomicBool::new(false),
        })
    }

    /// Marks the texture copies out of date (the last frame allocated blocks).
    pub fn changed(&self) {
        self.dirty.store(true, Ordering::Relaxed);
    }

    /// Brings the texture copies up to date, at the start of `enc`, after a frame that
    /// allocated blocks.
    pub fn sync(&self, enc: &mut wgpu::CommandEncoder) {
        if self.dirty.swap(false, Ordering::Relaxed) {
            for (buffer, texture, words) in [(&self.table, &self.table_tex, 2 * self.capacity), (&self.occupancy, &self.occupancy_tex, OCC_WORDS)] {
                let extent = words_extent(words);
                enc.copy_buffer_to_texture(
                    wgpu::TexelCopyBufferInfo {
                        buffer,
                        layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(4 * extent.width), rows_per_image: None },
                    },
                    wgpu::TexelCopyTextureInfo { texture, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
                    extent,
                );
            }
        }
    }
}
