//! The sparse TSDF volume on the GPU: blocks of 8^3 voxels in 3D texture atlases ([`atlas`]),
//! found through a hash table in storage buffers ([`table`]); per frame one submission
//! allocates the frame's blocks and integrates them ([`integrate`]), a raycast renders depth /
//! vertex / normal / colour maps ([`raycast`]), and the blocks read back into host memory give
//! the mesh ([`readback`]) and volume files ([`persist`]). The arithmetic is the CPU oracle's
//! ([`crate::fusion::reference`], `docs/fusion.md`), in f32 and in its order;
//! `tests/fusion_gpu.rs` checks every kernel against it.
//!
//! Each stage's file holds its kernel as the network's ops do theirs: the WGSL's parameters
//! (`wgsl_struct!`, generated into the shader), its `SHADER` (listed in
//! [`crate::fusion::SHADERS`]), its dispatches recorded from the shared pipeline cache with
//! bind groups by name. The stages bind what the volume stores ([`storage`]: parameters, voxel
//! atlases, block table); this file holds the [`Volume`] applications use, which owns the
//! storage and the stages and says what they take (memory, statistics).

pub mod atlas;
pub mod integrate;
pub mod raycast;
pub mod persist;
pub mod readback;
pub mod storage;
pub mod table;

use std::sync::Arc;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::fusion::camera::{Intrinsics, Pose};
use crate::fusion::frame::{DepthFrame, RaycastMaps};
use crate::fusion::mesh::{marching_cubes, MeshParams};
use crate::fusion::trajectory::StampedPose;
use crate::fusion::tsdf::{AllocationReport, HostVolume, TsdfParams};
use crate::gpu::memory::MemoryNeed;
use crate::gpu::tensor::live_texture_bytes;
use crate::gpu::Gpu;
use crate::io::Mesh;

pub use atlas::{pack_rgb, unpack_rgb, Atlas, BLOCK_BYTES, VOXEL_BYTES};
pub use integrate::{DeviceFrame, FrameReport};
pub use persist::{VolumeExtra, VolumeFile};
pub use raycast::RaycastView;
pub use readback::BlockData;
pub use table::{hash_slot, pack_key, unpack_key, KEY_BIAS, MAX_PROBES};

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

/// The GPU TSDF volume. See the module documentation for the design.
pub struct Volume {
    gpu: Arc<Gpu>,
    storage: storage::Storage,
    /// The frame's kernels and their buffers.
    stage: integrate::FrameStage,
    /// The raycast's parameters and buffers.
    view_stage: raycast::RaycastStage,
    /// Blocks allocated, as of the last frame's report.
    blocks: usize,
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
        gpu.scoped("allocating the fusion volume", || {
            let storage = storage::Storage::new(&gpu, params, atlas)?;
            let stage = integrate::FrameStage::new(&gpu, params.block_budget, &storage.table)?;
            let view_stage = raycast::RaycastStage::new(&gpu);
            Ok(Volume { gpu: gpu.clone(), storage, stage, view_stage, blocks: 0 })
        })
    }

    /// Device memory a volume of `budget` blocks takes (atlases and tables; not the per-frame
    /// buffers), on a device whose 3D textures reach `max_dim` texels a side.
    pub fn memory_for(budget: u32, max_dim: u32) -> Result<u64> {
        let atlas = Atlas::for_budget(budget, max_dim)?;
        let frame_capacity = integrate::frame_capacity_for(budget);
        Ok(atlas.slots() * BLOCK_BYTES + table::table_bytes(table::capacity_for(budget), budget) + integrate::stage_bytes(budget, frame_capacity) + integrate::ARGS_BYTES)
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    pub fn params(&self) -> &TsdfParams {
        &self.storage.params
    }

    pub fn atlas(&self) -> Atlas {
        self.storage.atlas
    }

    /// Blocks allocated (as of the last frame's report).
    pub fn block_count(&self) -> usize {
        self.blocks
    }

    /// Slots of the block table (a power of two, at least twice the budget).
    pub fn table_capacity(&self) -> u32 {
        self.storage.table.capacity
    }

    pub fn stats(&self) -> VolumeStats {
        let st = &self.storage;
        let budget = st.params.block_budget;
        VolumeStats {
            blocks: self.blocks,
            block_budget: budget as usize,
            table_slots: st.table.capacity as usize,
            voxel_bytes: st.atlas.slots() * BLOCK_BYTES,
            table_bytes: table::table_bytes(st.table.capacity as u64, budget) + integrate::stage_bytes(budget, self.stage.capacity),
            frame_bytes: self.stage.frame_bytes(),
        }
    }

    /// Times the stages of each frame with device timestamps ([`FrameReport::stage_ms`]) when
    /// the device has them.
    pub fn set_profiling(&mut self, on: bool) {
        self.stage.set_profiling(&self.gpu, on);
    }

    /// Allocates and integrates one frame given as host slices ([`DepthFrame`]: depth in metres,
    /// optional RGB in [0, 1], stored with 8 bits a channel, optional confidence) seen from
    /// `pose` (camera-to-world) with intrinsics `k`. One submission; blocks until its report is
    /// back.
    pub fn integrate(&mut self, frame: &DepthFrame, k: &Intrinsics, pose: &Pose) -> Result<FrameReport> {
        let report = self.stage.integrate(&self.gpu, &self.storage, frame, k, pose)?;
        self.blocks = report.blocks;
        Ok(report)
    }

    /// Allocates and integrates one frame whose inputs are the application's buffers on this
    /// volume's device ([`DeviceFrame`]); nothing is copied to or from the host but the report.
    pub fn integrate_device(&mut self, frame: &DeviceFrame, k: &Intrinsics, pose: &Pose) -> Result<FrameReport> {
        let report = self.stage.integrate_device(&self.gpu, &self.storage, frame, k, pose)?;
        self.blocks = report.blocks;
        Ok(report)
    }

    /// Allocates the given blocks under the budget as [`HostVolume::allocate_blocks`] does
    /// (duplicates and existing blocks skipped, new blocks over the budget refused and counted),
    /// through the frame's own kernels; nothing is integrated. Fails on a block outside the key
    /// range.
    pub fn allocate_blocks(&mut self, blocks: &[[i32; 3]]) -> Result<AllocationReport> {
        if blocks.is_empty() {
            return Ok(AllocationReport::default());
        }
        let report = self.stage.allocate_blocks(&self.gpu, &self.storage, blocks)?;
        self.blocks = report.blocks;
        Ok(report.allocation())
    }

    /// Raycasts the volume from `pose` into `view` (maps of `view.intrinsics`' size), on the
    /// device; nothing is read back.
    pub fn raycast_into(&self, view: &mut RaycastView, pose: &Pose) -> Result<()> {
        raycast::raycast_into(&self.gpu, &self.storage, &self.view_stage, &self.stage.counts, view, pose)
    }

    /// Raycasts the volume from `pose` with intrinsics `k` and reads the maps back.
    pub fn raycast(&self, k: &Intrinsics, pose: &Pose) -> Result<RaycastMaps> {
        let mut view = RaycastView::new(self.gpu.clone(), k)?;
        self.raycast_into(&mut view, pose)?;
        view.read()
    }

    /// The allocated block keys by atlas slot (0 where a slot was lost to a full table).
    fn block_keys(&self) -> Result<Vec<u32>> {
        readback::block_keys(&self.gpu, &self.storage, self.stage.slots_used(&self.gpu)?)
    }

    /// The allocated block coordinates, sorted (as [`HostVolume::block_coords`]).
    pub fn block_coords(&self) -> Result<Vec<[i32; 3]>> {
        let mut keys: Vec<[i32; 3]> = self.block_keys()?.into_iter().filter(|&k| k != 0).map(unpack_key).collect();
        keys.sort_unstable();
        Ok(keys)
    }

    /// The allocated blocks read back as the device stores them ([`BlockData`]: sorted keys,
    /// tsdf, weight, RGBA8 colour); what [`Volume::to_host`] and [`Volume::save`] are made of.
    /// Blocks.
    pub fn read_blocks(&self) -> Result<BlockData> {
        readback::read_blocks(&self.gpu, &self.storage, &self.block_keys()?)
    }

    /// Reads the volume back into a [`HostVolume`] (same parameters; an unobserved voxel reads
    /// as [`Voxel::EMPTY`](crate::fusion::tsdf::Voxel::EMPTY), colours as the stored 8-bit values
    /// / 255), e.g. for the CPU [`marching_cubes`] or a comparison with the oracle. Blocks.
    pub fn to_host(&self) -> Result<HostVolume> {
        self.read_blocks()?.to_host(self.storage.params)
    }

    /// A volume of `params` on `gpu` holding `blocks` exactly as given (its voxels' bits): a
    /// loaded file, or [`Volume::from_host`]'s. Fails when the blocks are more than the budget
    /// or outside the key range.
    pub fn from_blocks(gpu: Arc<Gpu>, params: TsdfParams, blocks: &BlockData) -> Result<Volume> {
        blocks.check()?;
        if blocks.len() > params.block_budget as usize {
            return Err(Error::InvalidArgument(format!(
                "{} blocks do not fit a block budget of {}: raise the budget to at least {0}",
                blocks.len(),
                params.block_budget
            )));
        }
        let mut out = Volume::new(gpu, params)?;
        // a frame's candidate set takes a quarter of its slots without long probes
        for chunk in blocks.keys.chunks((out.stage.capacity / 4).max(1) as usize) {
            let r = out.stage.allocate_blocks(&out.gpu, &out.storage, chunk)?;
            out.blocks = r.blocks;
            if r.allocated != chunk.len() || r.overflow > 0 {
                return Err(Error::Gpu(format!("allocating {} stored blocks: {} allocated, {} refused, {} without a table slot", chunk.len(), r.allocated, r.refused, r.overflow)));
            }
        }
        readback::write_blocks(&out.gpu, &out.storage, &out.block_keys()?, blocks)?;
        Ok(out)
    }

    /// A GPU volume holding `volume`'s blocks and voxels (colours rounded to 8 bits), e.g. an
    /// analytic field written on the CPU, to raycast.
    pub fn from_host(gpu: Arc<Gpu>, volume: &HostVolume) -> Result<Volume> {
        Volume::from_blocks(gpu, *volume.params(), &BlockData::from_host(volume))
    }

    /// Writes the volume and `trajectory` (the poses fused into it, for the record and for
    /// continuing) to a volume file at `path`, atomically ([`persist`] has the format).
    /// Blocks.
    pub fn save(&self, path: &std::path::Path, trajectory: &[StampedPose]) -> Result<()> {
        VolumeFile { params: self.storage.params, blocks: self.read_blocks()?, trajectory: trajectory.to_vec(), extra: Default::default() }.write(path)
    }

    /// A volume file read back onto `gpu` ([`Volume::save`]): the volume with the file's
    /// parameters (its block budget replaced by `budget` when given, which must hold the
    /// file's blocks) and the trajectory stored with it. A file that is not a volume file, is
    /// truncated or corrupt (its checksum) is an error naming it.
    pub fn load(gpu: Arc<Gpu>, path: &std::path::Path, budget: Option<u32>) -> Result<(Volume, Vec<StampedPose>)> {
        let file = VolumeFile::read(path)?;
        let volume = file.volume(gpu, budget).map_err(|e| e.context(path.display()))?;
        Ok((volume, file.trajectory))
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
