//! The sparse TSDF volume on the GPU: blocks of 8^3 voxels in 3D texture atlases, found
//! through a hash table in storage buffers; per frame one submission allocates the frame's
//! blocks and integrates them, and a raycast renders depth / vertex / normal / colour maps.
//! The arithmetic is the CPU oracle's ([`crate::fusion::reference`], `docs/fusion.md`), in f32
//! and in its order; `tests/fusion_gpu.rs` checks every kernel against it.
//!
//! **Storage** (design and figures: `docs/fusion.md` part 2). Three 3D texture atlases sized
//! for the block budget at creation: tsdf `r32float`, weight `r32float`, colour `r32uint` (RGBA8,
//! red in the low byte): 12 bytes a voxel, 6 KiB a block. Block slot `s` is a 64 x 8 texel tile
//! ([`Atlas`]), so a block is one contiguous run of each texture where textures are linear
//! (CPU drivers). Textures are zero-initialised; a voxel of weight 0 is unobserved whatever its
//! tsdf (a new [`Voxel::EMPTY`] holds tsdf 1, which the update never reads: `tsdf * 0`), so a
//! new block needs no clearing. Colour is stored with 8 bits a channel after each update (as
//! InfiniTAM and nvblox do): each update rounds to the nearest 1/255.
//!
//! **Block table.** Open addressing in one storage buffer: `capacity` (a power of two, at least
//! twice the budget) packed keys, then `capacity` block slot indices; linear probing from
//! `(x * 73856093 ^ y * 19349669 ^ z * 83492791) mod capacity` for at most [`MAX_PROBES`] slots.
//! A key packs the block coordinates, each in `[-512, 512)`, into one u32 (10 bits an axis and a
//! valid bit); blocks outside that range are clipped off the pixel's band and the pixel is
//! counted ([`FrameReport::out_of_range_pixels`]), never wrapped. A per-slot frame stamp makes
//! each touched block enter the frame's active list once. Lookups (touch, raycast) read an
//! `r32uint` texture copy of the table, refreshed before them when a frame allocated blocks;
//! an occupancy bit per superblock of 8^3 blocks lets the raycast cross empty space without
//! probing.
//!
//! **A frame** (one submission, then its counters are read back): `touch` per 8 x 8 tile of
//! pixels (the frame's inputs into r32 frame textures; every block of the tile's bands looked up
//! once: found blocks are stamped, missing ones enter the frame's candidate set once),
//! `allocate` per candidate (a block index under the budget by `atomicAdd`, the key inserted by
//! `atomicCompareExchangeWeak`; over budget: refused, counted), then `integrate` per voxel of
//! the active blocks, dispatched indirectly from the counts the device wrote. Only allocated
//! blocks ever enter the table (candidates are distinct and not in it), so it never holds more
//! than the budget's keys.

use std::sync::Arc;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::fusion::camera::{Camera32, Intrinsics, Pose};
use crate::fusion::frame::{write_preview_png, DepthFrame, PreviewMode, RaycastMaps};
use crate::fusion::mesh::{marching_cubes, MeshParams};
use crate::fusion::tsdf::{AllocationReport, HostVolume, TsdfParams, Voxel, BLOCK, BLOCK_VOXELS};
use crate::io::Mesh;
use crate::gpu::kernel::{groups, Dispatch, IndirectDispatch};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::memory::MemoryNeed;
use crate::gpu::tensor::{live_texture_bytes, map_read, read_texture};
use crate::gpu::{Gpu, Pipeline, Shape, Tensor};
use crate::wgsl_struct;

mod consts {
    crate::wgsl_consts! { TABLE:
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
        F_COLOR: u32 = 1,
        F_CONFIDENCE: u32 = 2,
        // counters: the volume's (kept), then the frame's (cleared before each frame)
        C_ALLOCATED: u32 = 0,
        C_LOST: u32 = 1,
        C_TOUCHED: u32 = 2,
        C_CANDIDATES: u32 = 3,
        C_NEW: u32 = 4,
        C_REFUSED: u32 = 5,
        C_ACTIVE: u32 = 6,
        C_OUT_OF_RANGE: u32 = 7,
        C_OVERFLOW: u32 = 8,
        C_VOXELS: u32 = 9,
        STEP_FRACTION: f32 = crate::fusion::tsdf::STEP_FRACTION,
        BLOCK_EXIT_DIVISOR: f32 = crate::fusion::tsdf::BLOCK_EXIT_DIVISOR,
    }
}
use consts::*;
pub use consts::{KEY_BIAS, MAX_PROBES};

/// Words of the occupancy bit set (`OCC_DIM^3` bits).
const OCC_WORDS: u32 = OCC_DIM * OCC_DIM * OCC_DIM / 32;

/// Counters in the counts buffer; the frame's start at `C_TOUCHED`.
const N_COUNTS: u64 = 10;
/// A `touch` invocation's tile of pixels is TOUCH_TILE a side (`TILE` in the shader).
const TOUCH_TILE: u32 = 8;
/// The frame's candidate set has at least this many slots, at most `MAX_FRAME_SLOTS`.
const MIN_FRAME_SLOTS: u32 = 4096;
const MAX_FRAME_SLOTS: u32 = 1 << 18;

wgsl_struct! {
    /// The uniforms of every fusion kernel.
    pub(crate) struct FusionParams {
        /// the frame's (or view's) camera-to-world rows, f32
        t_wc: [[f32; 4]; 3],
        /// world-to-camera rows (inverted in f64, then rounded)
        t_cw: [[f32; 4]; 3],
        /// fx, fy, cx, cy
        intr: [f32; 4],
        /// voxel size, truncation, depth min, depth max
        vol: [f32; 4],
        /// weight cap, 0, 0, 0
        misc: [f32; 4],
        /// width, height, flags (F_*), frame number
        frame: [u32; 4],
        /// block table capacity - 1, block budget, candidate set capacity - 1, keys in keys_in
        table: [u32; 4],
        /// atlas blocks per slice, slices, 0, 0
        atlas: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<FusionParams>().constants(TABLE)
}

/// `shaders/fusion_integrate.wgsl`: touch, allocate, integrate.
pub static INTEGRATE_SHADER: Shader =
    Shader { name: "fusion_integrate", source: include_str!("../../shaders/fusion_integrate.wgsl"), interface };
/// `shaders/fusion_raycast.wgsl`.
pub static RAYCAST_SHADER: Shader = Shader { name: "fusion_raycast", source: include_str!("../../shaders/fusion_raycast.wgsl"), interface };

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

/// Texels a block takes along x (its 8 z-layers side by side).
const TILE_W: u32 = (BLOCK * BLOCK) as u32;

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
}

/// Bytes of voxel storage per voxel (tsdf, weight, colour) and per block.
pub const VOXEL_BYTES: u64 = 12;
pub const BLOCK_BYTES: u64 = VOXEL_BYTES * BLOCK_VOXELS as u64;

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

/// RGB in [0, 1] as the volume's RGBA8 (`round(255 clamp(c, 0, 1))`, alpha 255).
pub fn pack_rgb(c: [f32; 3]) -> u32 {
    let q = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u32;
    q(c[0]) | (q(c[1]) << 8) | (q(c[2]) << 16) | (255 << 24)
}

pub fn unpack_rgb(c: u32) -> [f32; 3] {
    [(c & 255) as f32 / 255.0, ((c >> 8) & 255) as f32 / 255.0, ((c >> 16) & 255) as f32 / 255.0]
}

/// What one frame did, read back after its submission.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameReport {
    /// Distinct blocks the frame's truncation bands cover (within the key range).
    pub touched: usize,
    /// Blocks newly allocated.
    pub allocated: usize,
    /// New blocks not allocated: the budget was reached (or, see `overflow`, no table slot was
    /// found). Their part of the surface is not fused; nothing else is affected.
    pub refused: usize,
    /// Blocks integrated: `touched - refused`.
    pub active: usize,
    /// Voxels whose tsdf / weight / colour were updated.
    pub voxels_updated: usize,
    /// Pixels whose band reached outside the key range (`[-512, 512)` blocks an axis); the part
    /// outside is not fused.
    pub out_of_range_pixels: usize,
    /// Block requests that found no slot within [`MAX_PROBES`] (the frame's candidate set or the
    /// block table is too full): those blocks are not fused this frame. 0 unless the frame wants
    /// far more new blocks than the budget.
    pub overflow: usize,
    /// Blocks in the volume after the frame.
    pub blocks: usize,
    /// Device time of the frame's stages (touch, allocate, integrate) in ms, when profiling is
    /// on and the device has timestamps.
    pub stage_ms: Option<[f64; 3]>,
}

impl FrameReport {
    /// The counts of the allocation ([`AllocationReport`], as the oracle reports them).
    pub fn allocation(&self) -> AllocationReport {
        AllocationReport { touched: self.touched, allocated: self.allocated, refused: self.refused }
    }

    /// A message for the user when the frame was not fused whole, else `None`.
    pub fn warning(&self) -> Option<String> {
        let mut parts = Vec::new();
        if self.refused > 0 {
            parts.push(format!("the block budget is full: {} new blocks not allocated (their surface is not fused); raise the block budget", self.refused));
        }
        if self.out_of_range_pixels > 0 {
            parts.push(format!("{} pixels reach outside the volume's range of +-512 blocks an axis", self.out_of_range_pixels));
        }
        if self.overflow > 0 {
            parts.push(format!("{} block requests found no slot in the hash table", self.overflow));
        }
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}

/// A frame already on the device (the application's buffers, `STORAGE` usage, row-major
/// `width x height` of the intrinsics): how the stereo pipeline feeds the network's depth
/// without a readback.
#[derive(Clone, Copy)]
pub struct DeviceFrame<'a> {
    /// f32 depth in metres (0, non-finite or outside the depth range: not fused).
    pub depth: &'a wgpu::Buffer,
    /// Colour as RGBA8 u32 (red in the low byte), registered to the depth.
    pub color: Option<&'a wgpu::Buffer>,
    /// f32 per-pixel update weight (not finite or `<= 0`: not fused).
    pub confidence: Option<&'a wgpu::Buffer>,
}

/// Memory of a volume on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VolumeStats {
    /// Blocks allocated.
    pub blocks: usize,
    pub block_budget: usize,
    /// Slots of the block table.
    pub table_slots: usize,
    /// Voxel atlases (tsdf, weight, colour), allocated for the whole budget at creation.
    pub voxel_bytes: u64,
    /// Block table, stamps, block list, active list, candidate set, counters.
    pub table_bytes: u64,
    /// Per-frame inputs and the frame textures at the last frame's size.
    pub frame_bytes: u64,
}

impl VolumeStats {
    pub fn total_bytes(&self) -> u64 {
        self.voxel_bytes + self.table_bytes + self.frame_bytes
    }
}

/// Raycast maps on the device: 4-channel rgba32float tensors of `height x width`
/// (`vertex`: world x, y, z and camera depth, NaN NaN NaN 0 where no hit; `normal`: world
/// normal, 0; `color`: RGB, 0; NaN where unknown). An application can bind them or read them
/// back ([`RaycastView::read`]).
pub struct RaycastView {
    gpu: Arc<Gpu>,
    pub intrinsics: Intrinsics,
    /// The camera centre (world) of the last raycast.
    pub origin: [f32; 3],
    pub vertex: Tensor,
    pub normal: Tensor,
    pub color: Tensor,
}

impl RaycastView {
    /// Device maps for views of `k`'s size.
    pub fn new(gpu: Arc<Gpu>, k: &Intrinsics) -> Result<RaycastView> {
        k.validate()?;
        let s = Shape::map(4, k.height, k.width);
        let vertex = Tensor::new(&gpu, s, "raycast vertex")?;
        let normal = Tensor::new(&gpu, s, "raycast normal")?;
        let color = Tensor::new(&gpu, s, "raycast colour")?;
        Ok(RaycastView { gpu, intrinsics: *k, origin: [0.0; 3], vertex, normal, color })
    }

    /// Fills every output with NaN (tests: every element must then be written).
    pub fn poison(&self) {
        for t in [&self.vertex, &self.normal, &self.color] {
            t.poison(&self.gpu);
        }
    }

    /// The maps read back ([`RaycastMaps`], the oracle's form). Blocks.
    pub fn read(&self) -> Result<RaycastMaps> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let vertex = self.vertex.read_texels(&self.gpu)?;
        let normal = self.normal.read_texels(&self.gpu)?;
        let color = self.color.read_texels(&self.gpu)?;
        let xyz = |t: &[f32; 4]| [t[0], t[1], t[2]];
        Ok(RaycastMaps {
            width: w,
            height: h,
            origin: self.origin,
            depth: vertex.iter().map(|t| t[3]).collect(),
            vertices: vertex.iter().map(xyz).collect(),
            normals: normal.iter().map(xyz).collect(),
            colors: color.iter().map(xyz).collect(),
        })
    }

    /// Writes the maps' preview ([`crate::fusion::frame::preview`]) as a PNG.
    pub fn write_preview_png(&self, path: impl AsRef<std::path::Path>, mode: PreviewMode) -> Result<()> {
        write_preview_png(path, &self.read()?, mode)
    }
}

struct Pipelines {
    touch: Arc<Pipeline>,
    touch_list: Arc<Pipeline>,
    prepare_alloc: Arc<Pipeline>,
    allocate: Arc<Pipeline>,
    prepare_integrate: Arc<Pipeline>,
    integrate: Arc<Pipeline>,
    raycast: Arc<Pipeline>,
}

/// Per-size frame resources: host-input buffers, the frame textures and the bind groups that
/// use them.
struct FrameInputs {
    width: u32,
    height: u32,
    depth: wgpu::Buffer,
    color: wgpu::Buffer,
    confidence: wgpu::Buffer,
    /// the frame for integration: depth (0: not fused), weight, colour
    textures: [wgpu::TextureView; 3],
    /// touch with the host-input buffers (all three bound; the flags say which are read)
    touch: wgpu::BindGroup,
    integrate: IndirectDispatch,
}

/// Timestamps of a frame's three stages.
struct StageTimer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    period_ns: f64,
}

/// The GPU TSDF volume. See the module documentation for the design.
pub struct Volume {
    gpu: Arc<Gpu>,
    params: TsdfParams,
    atlas: Atlas,
    capacity: u32,
    frame_capacity: u32,
    tsdf: wgpu::Texture,
    weight: wgpu::Texture,
    color: wgpu::Texture,
    views: [wgpu::TextureView; 3],
    table: wgpu::Buffer,
    /// The block table's copy that touch and the raycast read (refreshed before them when a
    /// frame allocated blocks).
    table_tex: wgpu::Texture,
    table_view: wgpu::TextureView,
    table_dirty: std::sync::atomic::AtomicBool,
    /// The occupancy bit set, and its texture copy (kept with the table's).
    occupancy: wgpu::Buffer,
    occupancy_tex: wgpu::Texture,
    occupancy_view: wgpu::TextureView,
    stamps: wgpu::Buffer,
    frame_tab: wgpu::Buffer,
    active: wgpu::Buffer,
    block_keys: wgpu::Buffer,
    counts: wgpu::Buffer,
    args: wgpu::Buffer,
    report: wgpu::Buffer,
    frame_uniform: wgpu::Buffer,
    view_uniform: wgpu::Buffer,
    /// A 4-byte storage buffer bound for absent optional inputs.
    empty: wgpu::Buffer,
    pipelines: Pipelines,
    prepare_alloc: Dispatch,
    allocate: IndirectDispatch,
    prepare_integrate: Dispatch,
    inputs: Option<FrameInputs>,
    timer: Option<StageTimer>,
    frame: u32,
    blocks: usize,
}

fn storage_buffer(gpu: &Gpu, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(4),
        usage: wgpu::BufferUsages::STORAGE | extra,
        mapped_at_creation: false,
    })
}

fn atlas_texture(gpu: &Gpu, atlas: &Atlas, format: wgpu::TextureFormat, label: &str) -> wgpu::Texture {
    gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: atlas.extent(),
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D3,
        format,
        usage: wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::STORAGE_BINDING
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

/// The size of the texture copy of `words` words (a power of two), `TABLE_TEX_W` a row.
fn words_extent(words: u32) -> wgpu::Extent3d {
    let (width, height) = if words <= TABLE_TEX_W { (words, 1) } else { (TABLE_TEX_W, words / TABLE_TEX_W) };
    wgpu::Extent3d { width, height, depth_or_array_layers: 1 }
}

/// The index of voxel `i` (local linear index) of slot `s` in a read-back `extent` region.
fn texel_index(atlas: &Atlas, extent: wgpu::Extent3d, s: u32, i: usize) -> usize {
    let i = i as u32;
    let e = BLOCK as u32;
    let [x, y, z] = atlas.texel(s, [i % e, (i / e) % e, i / (e * e)]);
    ((z * extent.height + y) * extent.width + x) as usize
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

fn b(buf: &wgpu::Buffer) -> wgpu::BindingResource<'_> {
    buf.as_entire_binding()
}

fn rows(m: [[f32; 4]; 4]) -> [[f32; 4]; 3] {
    [m[0], m[1], m[2]]
}

impl Volume {
    /// A volume for `params` on `gpu` (the application's device through [`Gpu::from_device`],
    /// or one of its own). Allocates the voxel atlases for the whole block budget
    /// ([`Volume::memory_for`] says how much) and fails when they do not fit the device.
    pub fn new(gpu: Arc<Gpu>, params: TsdfParams) -> Result<Volume> {
        params.validate()?;
        let atlas = Atlas::for_budget(params.block_budget, gpu.limits.max_texture_dimension_3d)?;
        let mut need = MemoryNeed::new(format!("a fusion volume of {} blocks", params.block_budget));
        let bytes = Volume::memory_for(params.block_budget, gpu.limits.max_texture_dimension_3d)?;
        need.add("voxels, tables and frame", bytes, "voxel atlas", atlas.slots() * BLOCK_BYTES / 3);
        gpu.check_memory(&need, live_texture_bytes(), None, "lower the block budget (fuse --blocks) or use larger voxels")?;
        gpu.scoped("allocating the fusion volume", || Volume::allocate(gpu.clone(), params, atlas))
    }

    /// The device resources of [`Volume::new`], once its memory was checked.
    fn allocate(gpu: Arc<Gpu>, params: TsdfParams, atlas: Atlas) -> Result<Volume> {
        let budget = params.block_budget;
        let capacity = (2 * budget as u64).next_power_of_two().max(64);
        if capacity > 1 << 30 {
            return Err(Error::InvalidArgument(format!("a block budget of {budget} is over the volume's limit of 2^29 blocks")));
        }
        let capacity = capacity as u32;
        let frame_capacity = (2 * budget.min(MAX_FRAME_SLOTS / 2)).next_power_of_two().clamp(MIN_FRAME_SLOTS, MAX_FRAME_SLOTS);
        let table_bytes = 8 * capacity as u64;
        if table_bytes > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!(
                "a block budget of {budget} needs a {table_bytes}-byte block table, over this device's max_storage_buffer_binding_size of {}",
                gpu.limits.max_storage_buffer_binding_size
            )));
        }
        let tsdf = atlas_texture(&gpu, &atlas, wgpu::TextureFormat::R32Float, "fusion tsdf");
        let weight = atlas_texture(&gpu, &atlas, wgpu::TextureFormat::R32Float, "fusion weight");
        let color = atlas_texture(&gpu, &atlas, wgpu::TextureFormat::R32Uint, "fusion colour");
        let views = [&tsdf, &weight, &color].map(|t| t.create_view(&Default::default()));
        let copy_dst = wgpu::BufferUsages::COPY_DST;
        let table = storage_buffer(&gpu, "fusion block table", table_bytes, copy_dst | wgpu::BufferUsages::COPY_SRC);
        let table_tex = words_texture(&gpu, "fusion block table copy", 2 * capacity);
        let table_view = table_tex.create_view(&Default::default());
        let occupancy = storage_buffer(&gpu, "fusion occupancy", 4 * OCC_WORDS as u64, copy_dst | wgpu::BufferUsages::COPY_SRC);
        let occupancy_tex = words_texture(&gpu, "fusion occupancy copy", OCC_WORDS);
        let occupancy_view = occupancy_tex.create_view(&Default::default());
        let stamps = storage_buffer(&gpu, "fusion stamps", 4 * capacity as u64, copy_dst);
        let frame_tab = storage_buffer(&gpu, "fusion candidates", 8 * frame_capacity as u64, copy_dst);
        let active = storage_buffer(&gpu, "fusion active blocks", 4 * budget as u64, copy_dst);
        let block_keys = storage_buffer(&gpu, "fusion block keys", 4 * budget as u64, copy_dst | wgpu::BufferUsages::COPY_SRC);
        let counts = storage_buffer(&gpu, "fusion counters", 4 * N_COUNTS, copy_dst | wgpu::BufferUsages::COPY_SRC);
        let args = storage_buffer(&gpu, "fusion indirect args", 32, wgpu::BufferUsages::INDIRECT | copy_dst);
        let report = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fusion report"),
            size: 4 * N_COUNTS,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let uniform = |label| {
            gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: std::mem::size_of::<FusionParams>() as u64,
                // a uniform buffer for the raycast, a storage one for the integration kernels
                // (shaders/fusion_integrate.wgsl says why)
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let (frame_uniform, view_uniform) = (uniform("fusion frame params"), uniform("fusion view params"));
        let empty = storage_buffer(&gpu, "fusion absent input", 4, copy_dst);
        let defines: &[&'static str] = if gpu.use_subgroups() { &["SUBGROUPS"] } else { &[] };
        let pipe = |entry| gpu.pipeline(&INTEGRATE_SHADER, defines, entry, &[]);
        let pipelines = Pipelines {
            touch: pipe("touch")?,
            touch_list: pipe("touch_list")?,
            prepare_alloc: pipe("prepare_alloc")?,
            allocate: pipe("allocate")?,
            prepare_integrate: pipe("prepare_integrate")?,
            integrate: pipe("integrate")?,
            raycast: gpu.pipeline(&RAYCAST_SHADER, &[], "raycast", &[])?,
        };
        let prepare_alloc = Dispatch {
            bind_group: gpu.bind_group(&pipelines.prepare_alloc, &[("counts", b(&counts)), ("args", b(&args))])?,
            pipeline: pipelines.prepare_alloc.clone(),
            workgroups: [1, 1, 1],
        };
        let allocate = IndirectDispatch {
            bind_group: gpu.bind_group(&pipelines.allocate, &[
                ("p", b(&frame_uniform)),
                ("frame_tab", b(&frame_tab)),
                ("counts", b(&counts)),
                ("table_rw", b(&table)),
                ("stamps", b(&stamps)),
                ("block_keys", b(&block_keys)),
                ("active_list", b(&active)),
                ("occupancy", b(&occupancy)),
            ])?,
            pipeline: pipelines.allocate.clone(),
            args: args.clone(),
            offset: 0,
        };
        let prepare_integrate = Dispatch {
            bind_group: gpu.bind_group(&pipelines.prepare_integrate, &[("p", b(&frame_uniform)), ("counts", b(&counts)), ("args", b(&args))])?,
            pipeline: pipelines.prepare_integrate.clone(),
            workgroups: [1, 1, 1],
        };
        Ok(Volume {
            gpu,
            params,
            atlas,
            capacity,
            frame_capacity,
            tsdf,
            weight,
            color,
            views,
            table,
            table_tex,
            table_view,
            table_dirty: false.into(),
            occupancy,
            occupancy_tex,
            occupancy_view,
            stamps,
            frame_tab,
            active,
            block_keys,
            counts,
            args,
            report,
            frame_uniform,
            view_uniform,
            empty,
            pipelines,
            prepare_alloc,
            allocate,
            prepare_integrate,
            inputs: None,
            timer: None,
            frame: 0,
            blocks: 0,
        })
    }

    /// Device memory a volume of `budget` blocks takes (atlases and tables; not the per-frame
    /// buffers), on a device whose 3D textures reach `max_dim` texels a side.
    pub fn memory_for(budget: u32, max_dim: u32) -> Result<u64> {
        let atlas = Atlas::for_budget(budget, max_dim)?;
        let capacity = (2 * budget as u64).next_power_of_two().max(64);
        let frame_capacity = (2 * budget.min(MAX_FRAME_SLOTS / 2)).next_power_of_two().clamp(MIN_FRAME_SLOTS, MAX_FRAME_SLOTS) as u64;
        Ok(atlas.slots() * BLOCK_BYTES + 20 * capacity + 8 * budget as u64 + 8 * frame_capacity + 8 * OCC_WORDS as u64 + 4 * N_COUNTS + 32)
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    pub fn params(&self) -> &TsdfParams {
        &self.params
    }

    pub fn atlas(&self) -> Atlas {
        self.atlas
    }

    /// Blocks allocated (as of the last frame's report).
    pub fn block_count(&self) -> usize {
        self.blocks
    }

    /// Slots of the block table (a power of two, at least twice the budget).
    pub fn table_capacity(&self) -> u32 {
        self.capacity
    }

    pub fn stats(&self) -> VolumeStats {
        let frame_bytes = self.inputs.as_ref().map_or(0, |f| 24 * f.width as u64 * f.height as u64);
        VolumeStats {
            blocks: self.blocks,
            block_budget: self.params.block_budget as usize,
            table_slots: self.capacity as usize,
            voxel_bytes: self.atlas.slots() * BLOCK_BYTES,
            table_bytes: 20 * self.capacity as u64 + 8 * self.params.block_budget as u64 + 8 * self.frame_capacity as u64 + 8 * OCC_WORDS as u64 + 4 * N_COUNTS,
            frame_bytes,
        }
    }

    /// Times the stages of each frame with device timestamps ([`FrameReport::stage_ms`]) when
    /// the device has them.
    pub fn set_profiling(&mut self, on: bool) {
        if !on || !self.gpu.features.timestamps {
            self.timer = None;
            return;
        }
        let buffer = |label, usage| self.gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: 48, usage, mapped_at_creation: false });
        self.timer = Some(StageTimer {
            set: self.gpu.device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("fusion stages"), ty: wgpu::QueryType::Timestamp, count: 6 }),
            resolve: buffer("fusion stages", wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC),
            readback: buffer("fusion stages readback", wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ),
            period_ns: self.gpu.queue.get_timestamp_period() as f64,
        });
    }

    fn uniforms(&self, k: &Intrinsics, pose: &Pose, flags: u32, keys: u32) -> FusionParams {
        let p = &self.params;
        let cam = Camera32::from(k);
        FusionParams {
            t_wc: rows(pose.matrix_f32()),
            t_cw: rows(pose.inverse().matrix_f32()),
            intr: [cam.fx, cam.fy, cam.cx, cam.cy],
            vol: [p.voxel_size, p.truncation, p.depth_min, p.depth_max],
            misc: [p.weight_cap, 0.0, 0.0, 0.0],
            frame: [k.width, k.height, flags, self.frame],
            table: [self.capacity - 1, p.block_budget, self.frame_capacity - 1, keys],
            atlas: [self.atlas.rows, self.atlas.slices, 0, 0],
        }
    }

    /// The next frame number for the stamps (0 is never used; on wrap-around the stamps are
    /// cleared).
    fn next_frame(&mut self, enc: &mut wgpu::CommandEncoder) {
        if self.frame == u32::MAX {
            enc.clear_buffer(&self.stamps, 0, None);
            self.frame = 0;
        }
        self.frame += 1;
    }

    fn frame_inputs(&mut self, w: u32, h: u32) -> Result<()> {
        if self.inputs.as_ref().is_some_and(|f| f.width == w && f.height == h) {
            return Ok(());
        }
        let gpu = &self.gpu;
        let n = w as u64 * h as u64;
        if 4 * n > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!("a {w}x{h} frame is over this device's max_storage_buffer_binding_size")));
        }
        let copy_dst = wgpu::BufferUsages::COPY_DST;
        let depth = storage_buffer(gpu, "fusion depth", 4 * n, copy_dst);
        let color = storage_buffer(gpu, "fusion colour", 4 * n, copy_dst);
        let confidence = storage_buffer(gpu, "fusion confidence", 4 * n, copy_dst);
        let texture = |format, label| {
            gpu.device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::STORAGE_BINDING,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let textures = [
            texture(wgpu::TextureFormat::R32Float, "fusion frame depth"),
            texture(wgpu::TextureFormat::R32Float, "fusion frame weight"),
            texture(wgpu::TextureFormat::R32Uint, "fusion frame colour"),
        ];
        let touch = self.touch_bind_group(&textures, &depth, &color, &confidence)?;
        let tv = wgpu::BindingResource::TextureView;
        let integrate = IndirectDispatch {
            bind_group: gpu.bind_group(&self.pipelines.integrate, &[
                ("p", b(&self.frame_uniform)),
                ("counts", b(&self.counts)),
                ("active_list", b(&self.active)),
                ("block_keys", b(&self.block_keys)),
                ("frame_depth", tv(&textures[0])),
                ("frame_weight", tv(&textures[1])),
                ("frame_color", tv(&textures[2])),
                ("tsdf", tv(&self.views[0])),
                ("weight", tv(&self.views[1])),
                ("color", tv(&self.views[2])),
            ])?,
            pipeline: self.pipelines.integrate.clone(),
            args: self.args.clone(),
            offset: 16,
        };
        self.inputs = Some(FrameInputs { width: w, height: h, depth, color, confidence, textures, touch, integrate });
        Ok(())
    }

    fn touch_bind_group(&self, frame: &[wgpu::TextureView; 3], depth: &wgpu::Buffer, color: &wgpu::Buffer, confidence: &wgpu::Buffer) -> Result<wgpu::BindGroup> {
        let tv = wgpu::BindingResource::TextureView;
        self.gpu.bind_group(&self.pipelines.touch, &[
            ("p", b(&self.frame_uniform)),
            ("depth_in", b(depth)),
            ("color_in", b(color)),
            ("conf_in", b(confidence)),
            ("frame_depth_out", tv(&frame[0])),
            ("frame_weight_out", tv(&frame[1])),
            ("frame_color_out", tv(&frame[2])),
            ("table_tex", wgpu::BindingResource::TextureView(&self.table_view)),
            ("stamps", b(&self.stamps)),
            ("frame_tab", b(&self.frame_tab)),
            ("active_list", b(&self.active)),
            ("counts", b(&self.counts)),
        ])
    }

    /// Allocates and integrates one frame given as host slices ([`DepthFrame`]: depth in metres,
    /// optional RGB in [0, 1], stored with 8 bits a channel, optional confidence) seen from
    /// `pose` (camera-to-world) with intrinsics `k`. One submission; blocks until its report is
    /// back.
    pub fn integrate(&mut self, frame: &DepthFrame, k: &Intrinsics, pose: &Pose) -> Result<FrameReport> {
        k.validate()?;
        pose.validate()?;
        frame.check(k)?;
        self.frame_inputs(k.width, k.height)?;
        let inputs = self.inputs.as_ref().expect("frame inputs were just made");
        let q = &self.gpu.queue;
        q.write_buffer(&inputs.depth, 0, bytemuck::cast_slice(frame.depth));
        let mut flags = 0;
        if let Some(c) = frame.color {
            let packed: Vec<u32> = c.iter().map(|&c| pack_rgb(c)).collect();
            q.write_buffer(&inputs.color, 0, bytemuck::cast_slice(&packed));
            flags |= F_COLOR;
        }
        if let Some(c) = frame.confidence {
            q.write_buffer(&inputs.confidence, 0, bytemuck::cast_slice(c));
            flags |= F_CONFIDENCE;
        }
        self.run_frame(None, k, pose, flags)
    }

    /// Allocates and integrates one frame whose inputs are the application's buffers on this
    /// volume's device ([`DeviceFrame`]); nothing is copied to or from the host but the report.
    pub fn integrate_device(&mut self, frame: &DeviceFrame, k: &Intrinsics, pose: &Pose) -> Result<FrameReport> {
        k.validate()?;
        pose.validate()?;
        let need = 4 * k.width as u64 * k.height as u64;
        let check = |what: &str, buf: &wgpu::Buffer| {
            if buf.size() < need || !buf.usage().contains(wgpu::BufferUsages::STORAGE) {
                return Err(Error::shape(
                    "fusion device frame",
                    format!("the {what} buffer has {} bytes and usage {:?}; a {}x{} frame needs {need} bytes with STORAGE usage", buf.size(), buf.usage(), k.width, k.height),
                ));
            }
            Ok(())
        };
        check("depth", frame.depth)?;
        let mut flags = 0;
        if let Some(c) = frame.color {
            check("colour", c)?;
            flags |= F_COLOR;
        }
        if let Some(c) = frame.confidence {
            check("confidence", c)?;
            flags |= F_CONFIDENCE;
        }
        self.frame_inputs(k.width, k.height)?;
        let inputs = self.inputs.as_ref().expect("frame inputs were just made");
        let bg = self.touch_bind_group(&inputs.textures, frame.depth, frame.color.unwrap_or(&self.empty), frame.confidence.unwrap_or(&self.empty))?;
        self.run_frame(Some(bg), k, pose, flags)
    }

    fn run_frame(&mut self, touch: Option<wgpu::BindGroup>, k: &Intrinsics, pose: &Pose, flags: u32) -> Result<FrameReport> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        self.next_frame(&mut enc);
        self.sync_table(&mut enc);
        let params = self.uniforms(k, pose, flags, 0);
        self.gpu.queue.write_buffer(&self.frame_uniform, 0, bytemuck::bytes_of(&params));
        self.begin_frame(&mut enc);
        let inputs = self.inputs.as_ref().expect("frame inputs exist");
        let touch_bg = touch.as_ref().unwrap_or(&inputs.touch);
        let touch = Dispatch {
            pipeline: self.pipelines.touch.clone(),
            bind_group: touch_bg.clone(),
            workgroups: [groups(k.width.div_ceil(TOUCH_TILE), 8), groups(k.height.div_ceil(TOUCH_TILE), 8), 1],
        };
        self.encode_stages(&mut enc, &touch, Some(&inputs.integrate));
        self.finish_frame(enc)
    }

    /// Brings the block table's texture copy up to date (after a frame that allocated blocks).
    fn sync_table(&self, enc: &mut wgpu::CommandEncoder) {
        if self.table_dirty.swap(false, std::sync::atomic::Ordering::Relaxed) {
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

    /// Clears the frame's counters and candidate set.
    fn begin_frame(&self, enc: &mut wgpu::CommandEncoder) {
        enc.clear_buffer(&self.frame_tab, 0, Some(4 * self.frame_capacity as u64));
        enc.clear_buffer(&self.counts, 4 * C_TOUCHED as u64, Some(4 * (N_COUNTS - C_TOUCHED as u64)));
    }

    /// The three stages, each its own compute pass (timed when profiling).
    fn encode_stages(&self, enc: &mut wgpu::CommandEncoder, touch: &Dispatch, integrate: Option<&IndirectDispatch>) {
        touch.encode(&mut self.stage_pass(enc, 0));
        {
            let mut p = self.stage_pass(enc, 1);
            self.prepare_alloc.encode(&mut p);
            self.allocate.encode(&mut p);
            self.prepare_integrate.encode(&mut p);
        }
        let mut p = self.stage_pass(enc, 2);
        if let Some(i) = integrate {
            i.encode(&mut p);
        }
    }

    fn stage_pass<'e>(&self, enc: &'e mut wgpu::CommandEncoder, stage: u32) -> wgpu::ComputePass<'e> {
        let timestamp_writes = self.timer.as_ref().map(|t| wgpu::ComputePassTimestampWrites {
            query_set: &t.set,
            beginning_of_pass_write_index: Some(2 * stage),
            end_of_pass_write_index: Some(2 * stage + 1),
        });
        enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("fusion"), timestamp_writes })
    }

    /// Submits, reads the counters back and makes the report.
    fn finish_frame(&mut self, mut enc: wgpu::CommandEncoder) -> Result<FrameReport> {
        enc.copy_buffer_to_buffer(&self.counts, 0, &self.report, 0, 4 * N_COUNTS);
        if let Some(t) = &self.timer {
            enc.resolve_query_set(&t.set, 0..6, &t.resolve, 0);
            enc.copy_buffer_to_buffer(&t.resolve, 0, &t.readback, 0, 48);
        }
        self.gpu.queue.submit([enc.finish()]);
        let c: Vec<u32> = bytemuck::pod_collect_to_vec(&map_read(&self.gpu, &self.report)?);
        let stage_ms = match &self.timer {
            Some(t) => {
                let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&map_read(&self.gpu, &t.readback)?);
                Some([0, 1, 2].map(|i| ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * t.period_ns * 1e-6))
            }
            None => None,
        };
        self.blocks = c[C_ALLOCATED as usize] as usize - c[C_LOST as usize] as usize;
        if c[C_NEW as usize] > 0 {
            self.table_dirty.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        let at = |i: u32| c[i as usize] as usize;
        Ok(FrameReport {
            touched: at(C_TOUCHED),
            allocated: at(C_NEW),
            refused: at(C_REFUSED),
            active: at(C_ACTIVE),
            voxels_updated: at(C_VOXELS),
            out_of_range_pixels: at(C_OUT_OF_RANGE),
            overflow: at(C_OVERFLOW),
            blocks: self.blocks,
            stage_ms,
        })
    }

    /// Allocates the given blocks under the budget as [`HostVolume::allocate_blocks`] does (duplicates and existing blocks skipped, new
    /// blocks over the budget refused and counted), through the frame's own kernels; nothing is
    /// integrated. Fails on a block outside the key range.
    pub fn allocate_blocks(&mut self, blocks: &[[i32; 3]]) -> Result<AllocationReport> {
        let keys = blocks
            .iter()
            .map(|&k| pack_key(k).ok_or_else(|| Error::InvalidArgument(format!("block {k:?} is outside the volume's range of [-{KEY_BIAS}, {KEY_BIAS}) an axis"))))
            .collect::<Result<Vec<u32>>>()?;
        if keys.is_empty() {
            return Ok(AllocationReport::default());
        }
        let gpu = self.gpu.clone();
        let keys_in = storage_buffer(&gpu, "fusion keys", 4 * keys.len() as u64, wgpu::BufferUsages::COPY_DST);
        gpu.queue.write_buffer(&keys_in, 0, bytemuck::cast_slice(&keys));
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        self.next_frame(&mut enc);
        self.sync_table(&mut enc);
        let k = Intrinsics { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0, width: 1, height: 1 };
        let params = self.uniforms(&k, &Pose::IDENTITY, 0, keys.len() as u32);
        gpu.queue.write_buffer(&self.frame_uniform, 0, bytemuck::bytes_of(&params));
        self.begin_frame(&mut enc);
        let bind_group = gpu.bind_group(&self.pipelines.touch_list, &[
            ("p", b(&self.frame_uniform)),
            ("keys_in", b(&keys_in)),
            ("table_tex", wgpu::BindingResource::TextureView(&self.table_view)),
            ("stamps", b(&self.stamps)),
            ("frame_tab", b(&self.frame_tab)),
            ("active_list", b(&self.active)),
            ("counts", b(&self.counts)),
        ])?;
        let n = groups(keys.len() as u32, 64);
        let touch = Dispatch { pipeline: self.pipelines.touch_list.clone(), bind_group, workgroups: [n.min(65535), n.div_ceil(65535), 1] };
        self.encode_stages(&mut enc, &touch, None);
        Ok(self.finish_frame(enc)?.allocation())
    }

    /// Raycasts the volume from `pose` into `view` (maps of `view.intrinsics`' size), on the
    /// device; nothing is read back.
    pub fn raycast_into(&self, view: &mut RaycastView, pose: &Pose) -> Result<()> {
        pose.validate()?;
        if !Arc::ptr_eq(&view.gpu, &self.gpu) {
            return Err(Error::InvalidArgument("raycast: the view's maps are on another device than the volume".into()));
        }
        let k = view.intrinsics;
        let params = self.uniforms(&k, pose, 0, 0);
        self.gpu.queue.write_buffer(&self.view_uniform, 0, bytemuck::bytes_of(&params));
        let tv = wgpu::BindingResource::TextureView;
        let bind_group = self.gpu.bind_group(&self.pipelines.raycast, &[
            ("p", self.view_uniform.as_entire_binding()),
            ("table_tex", wgpu::BindingResource::TextureView(&self.table_view)),
            ("occupancy_tex", tv(&self.occupancy_view)),
            ("tsdf", tv(&self.views[0])),
            ("weight", tv(&self.views[1])),
            ("color", tv(&self.views[2])),
            ("out_vertex", tv(&view.vertex.view)),
            ("out_normal", tv(&view.normal.view)),
            ("out_color", tv(&view.color.view)),
        ])?;
        let d = Dispatch { pipeline: self.pipelines.raycast.clone(), bind_group, workgroups: [groups(k.width, 8), groups(k.height, 8), 1] };
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        self.sync_table(&mut enc);
        d.encode(&mut enc.begin_compute_pass(&Default::default()));
        self.gpu.queue.submit([enc.finish()]);
        view.origin = [params.t_wc[0][3], params.t_wc[1][3], params.t_wc[2][3]];
        Ok(())
    }

    /// Raycasts the volume from `pose` with intrinsics `k` and reads the maps back.
    pub fn raycast(&self, k: &Intrinsics, pose: &Pose) -> Result<RaycastMaps> {
        let mut view = RaycastView::new(self.gpu.clone(), k)?;
        self.raycast_into(&mut view, pose)?;
        view.read()
    }

    /// The allocated block keys by slot index (0 where a slot was lost to a full table).
    fn read_block_keys(&self) -> Result<Vec<u32>> {
        let c: Vec<u32> = bytemuck::pod_collect_to_vec(&self.read_buffer(&self.counts, 4 * N_COUNTS)?);
        let n = c[C_ALLOCATED as usize] as u64;
        if n == 0 {
            return Ok(Vec::new());
        }
        Ok(bytemuck::pod_collect_to_vec(&self.read_buffer(&self.block_keys, 4 * n)?))
    }

    fn read_buffer(&self, buf: &wgpu::Buffer, size: u64) -> Result<Vec<u8>> {
        let staging = self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fusion readback"),
            size,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(buf, 0, &staging, 0, size);
        self.gpu.queue.submit([enc.finish()]);
        map_read(&self.gpu, &staging)
    }

    /// The allocated block coordinates, sorted (as [`HostVolume::block_coords`]).
    pub fn block_coords(&self) -> Result<Vec<[i32; 3]>> {
        let mut keys: Vec<[i32; 3]> = self.read_block_keys()?.into_iter().filter(|&k| k != 0).map(unpack_key).collect();
        keys.sort_unstable();
        Ok(keys)
    }

    /// Reads the volume back into a [`HostVolume`] (same parameters; an unobserved voxel reads
    /// as [`Voxel::EMPTY`], colours as the stored 8-bit values / 255), e.g. for the CPU
    /// [`marching_cubes`] or a comparison with the oracle. Blocks.
    pub fn to_host(&self) -> Result<HostVolume> {
        let keys = self.read_block_keys()?;
        let mut out = HostVolume::new(self.params)?;
        if keys.is_empty() {
            return Ok(out);
        }
        let extent = self.atlas.used_extent(keys.len() as u32);
        let read = |t: &wgpu::Texture| -> Result<Vec<u32>> { Ok(bytemuck::pod_collect_to_vec(&read_texture(&self.gpu, t, 4, wgpu::Origin3d::ZERO, extent)?)) };
        let (tsdf, weight, color) = (read(&self.tsdf)?, read(&self.weight)?, read(&self.color)?);
        let coords: Vec<[i32; 3]> = keys.iter().filter(|&&k| k != 0).map(|&k| unpack_key(k)).collect();
        out.allocate_blocks(coords);
        for (s, &key) in keys.iter().enumerate() {
            if key == 0 {
                continue;
            }
            let block = out.block_mut(unpack_key(key)).expect("allocated above, under the same budget");
            for (i, vox) in block.voxels.iter_mut().enumerate() {
                let t = texel_index(&self.atlas, extent, s as u32, i);
                let w = f32::from_bits(weight[t]);
                *vox = if w > 0.0 { Voxel { tsdf: f32::from_bits(tsdf[t]), weight: w, color: unpack_rgb(color[t]) } } else { Voxel::EMPTY };
            }
        }
        Ok(out)
    }

    /// A GPU volume holding `volume`'s blocks and voxels (colours rounded to 8 bits), e.g. an
    /// analytic field written on the CPU, to raycast.
    pub fn from_host(gpu: Arc<Gpu>, volume: &HostVolume) -> Result<Volume> {
        let mut out = Volume::new(gpu, *volume.params())?;
        let coords = volume.block_coords();
        out.allocate_blocks(&coords)?;
        let keys = out.read_block_keys()?;
        if keys.is_empty() {
            return Ok(out);
        }
        let extent = out.atlas.used_extent(keys.len() as u32);
        let n = (extent.width * extent.height * extent.depth_or_array_layers) as usize;
        let (mut tsdf, mut weight, mut color) = (vec![0u32; n], vec![0u32; n], vec![0u32; n]);
        for (s, &key) in keys.iter().enumerate() {
            // a slot lost to a full table holds no block
            let Some(block) = (key != 0).then(|| volume.block(unpack_key(key))).flatten() else { continue };
            for (i, vox) in block.voxels.iter().enumerate() {
                let t = texel_index(&out.atlas, extent, s as u32, i);
                if vox.weight > 0.0 {
                    tsdf[t] = vox.tsdf.to_bits();
                    weight[t] = vox.weight.to_bits();
                    color[t] = pack_rgb(vox.color);
                }
            }
        }
        for (t, data) in [(&out.tsdf, &tsdf), (&out.weight, &weight), (&out.color, &color)] {
            out.gpu.queue.write_texture(
                wgpu::TexelCopyTextureInfo { texture: t, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
                bytemuck::cast_slice(data),
                wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(4 * extent.width), rows_per_image: Some(extent.height) },
                extent,
            );
        }
        out.gpu.wait()?;
        Ok(out)
    }

    /// The mesh of the volume: read back ([`Volume::to_host`]) and meshed by the CPU
    /// [`marching_cubes`].
    pub fn extract_mesh(&self, params: &MeshParams) -> Result<Mesh> {
        Ok(marching_cubes(&self.to_host()?, params))
    }

    /// [`Volume::extract_mesh`] and the seconds its two steps took (read back, mesh).
    pub fn extract_mesh_timed(&self, params: &MeshParams) -> Result<(Mesh, [f64; 2])> {
        let t = Instant::now();
        let volume = self.to_host()?;
        let read = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mesh = marching_cubes(&volume, params);
        Ok((mesh, [read, t.elapsed().as_secs_f64()]))
    }
}
