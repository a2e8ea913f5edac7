//! The two storage buffers every Winograd convolution of a network works in, one slab of tiles
//! at a time.

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::ops::conv::variant::{VH, VW};

/// Positions of one block of a slab.
pub(crate) const BLOCK: u32 = VW * VH;

/// The two storage buffers a Winograd convolution works in, one slab of tiles at a time: the
/// transformed input V and the GEMM's result M, `array<vec4<f32>>` each, laid out in blocks of
/// VW x VH positions (see shaders/winograd.wgsl.in). Storage buffers, not textures: on lavapipe
/// a store to an rgba32float storage texture costs about twice a storage-buffer store, and the
/// transforms store as many values as the GEMM multiplies per channel pair. Every Winograd
/// layer of a network shares one pair (its dispatches run one after the other).
pub struct Slabs {
    pub(crate) v: wgpu::Buffer,
    pub(crate) m: wgpu::Buffer,
}

/// Bytes of one block of tiles of `groups` channel groups at `taps` transformed taps in V or M.
const fn block_bytes(groups: u64, taps: u64) -> u64 {
    groups * taps * BLOCK as u64 * 16
}

/// The default sizes, sized to the network's layers (54 + 27 MiB): V holds two blocks of the
/// 96 -> 32 F(2x4x4) layers (rows 44, 52, 60; 144 taps) and so also two of row 34 (704 -> 128)
/// at F(2x2) and one at F(4x4); M holds three blocks of a 32 -> 32 F(2x4x4) layer, the most
/// common. Where input and output channels are equal, M bounds a slab; V bounds it on the
/// 96 -> 32 and 704 -> 128 layers. Sized so (64 + 32 MiB before), the network's peak device
/// memory at 960x540 refined stays under 1.0 GB with F(4x4)'s larger weights on rows 23-28.
const V_BYTES: u64 = 2 * block_bytes(96 / 4, 144);
const M_BYTES: u64 = 3 * block_bytes(32 / 4, 144);

impl Slabs {
    /// The default pair (81 MiB; less where the device binds less).
    pub fn new(gpu: &Gpu) -> Result<Slabs> {
        let max = gpu.limits.max_storage_buffer_binding_size;
        Slabs::with_sizes(gpu, V_BYTES.min(max), M_BYTES.min(max))
    }

    /// A pair of the given byte sizes (tests use small ones to cut volumes into many slabs).
    pub fn with_sizes(gpu: &Gpu, v_bytes: u64, m_bytes: u64) -> Result<Slabs> {
        let max = gpu.limits.max_storage_buffer_binding_size;
        if v_bytes > max || m_bytes > max || v_bytes < 16 || m_bytes < 16 {
            return Err(Error::InvalidArgument(format!("Winograd slabs of {v_bytes} / {m_bytes} bytes (the device binds at most {max})")));
        }
        let buffer = |size: u64, label| {
            gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: size & !15, usage: wgpu::BufferUsages::STORAGE, mapped_at_creation: false })
        };
        Ok(Slabs { v: buffer(v_bytes, "winograd V"), m: buffer(m_bytes, "winograd M") })
    }

    pub fn bytes(&self) -> u64 {
        self.v.size() + self.m.size()
    }

    pub fn largest_buffer(&self) -> u64 {
        self.v.size().max(self.m.size())
    }

    /// Blocks of tiles one slab holds for `cin4` -> `cout4` channel groups at `taps` taps.
    pub(crate) fn blocks(&self, cin4: u32, cout4: u32, taps: u32) -> u32 {
        let per_block = |groups: u32| block_bytes(groups as u64, taps as u64);
        (self.v.size() / per_block(cin4)).min(self.m.size() / per_block(cout4)).min(u32::MAX as u64) as u32
    }
}

