//! The volume's raycast (`shaders/fusion_raycast.wgsl`): per pixel the oracle's marching rule
//! ([`crate::fusion::reference::raycast`]), into maps that stay on the device
//! ([`RaycastView`]) for the application or the tracker to bind, or to read back.
//!
//! One submission: `range_blocks` (one invocation per allocated block, dispatched indirectly
//! from the slots handed out) writes the view's range map, the camera-depth interval of the
//! allocated blocks each tile of [`RANGE_TILE`]^2 pixels sees; `raycast` then marches each ray
//! over its tile's interval only. Outside it every block on the ray is unallocated, where the
//! oracle's rule only steps from block to block and cannot hit, so the maps are the oracle's
//! (`docs/fusion.md`, "Raycasting").

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::fusion::camera::{Camera32, Intrinsics, Pose};
use crate::fusion::frame::{write_preview_png, PreviewMode, RaycastMaps};
use crate::gpu::buffers::{storage_buffer, ParamsBuffer};
use crate::gpu::kernel::{groups, Dispatch, IndirectDispatch};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::{Gpu, Shape, Tensor};
use crate::gpu::shader::wgsl_struct;

use super::integrate::Counts;
use super::storage::Storage;
use super::table::TABLE;

mod consts {
    // the oracle's marching rule, so that the kernel takes the same steps
    crate::gpu::shader::wgsl_consts! { MARCH:
        /// [`crate::fusion::tsdf::STEP_FRACTION`]
        STEP_FRACTION: f32 = crate::fusion::tsdf::STEP_FRACTION,
        /// [`crate::fusion::tsdf::BLOCK_EXIT_DIVISOR`]
        BLOCK_EXIT_DIVISOR: f32 = crate::fusion::tsdf::BLOCK_EXIT_DIVISOR,
    }
    crate::gpu::shader::wgsl_consts! { RANGE:
        /// Pixels a side of a range map tile (Open3D's `range_map_down_factor` 8).
        RANGE_TILE: u32 = super::RANGE_TILE,
        /// Voxels a block's box is widened by on each side in the range map (f32 rounding of
        /// the march's points and of the projection is far below it).
        RANGE_PAD: f32 = 0.25,
        /// Voxels before its tile's nearest block that a ray starts marching: more than a
        /// block's diagonal (8 sqrt(3)), so the march starts at least one unallocated block
        /// before the one leading into the nearest allocated block, and takes the oracle's
        /// block steps from the first block both visit.
        RANGE_LEAD: f32 = 16.0,
    }
}
use consts::{MARCH, RANGE};

/// Pixels a side of a tile of the raycast's range map.
pub const RANGE_TILE: u32 = 8;

wgsl_struct! {
    /// The raycast's parameters (a uniform buffer: it measured faster than a storage one here,
    /// and lavapipe does not compile it again per view; `docs/fusion.md`).
    pub(crate) struct Params {
        /// the view's camera-to-world rows, f32
        t_wc: [[f32; 4]; 3],
        /// world-to-camera rows, inverted in f64, then rounded (the range map)
        t_cw: [[f32; 4]; 3],
        /// fx, fy, cx, cy
        intr: [f32; 4],
        /// voxel size, truncation, depth min, depth max
        vol: [f32; 4],
        /// width, height, block table capacity - 1, atlas blocks per slice
        size: [u32; 4],
        /// range map tiles a row, tile rows, 0, block budget
        tiles: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>().and::<Counts>().constants(TABLE).constants(MARCH).constants(RANGE)
}

/// `shaders/fusion_raycast.wgsl`.
pub static SHADER: Shader = Shader { name: "fusion_raycast", source: include_str!("../../../shaders/fusion_raycast.wgsl"), interface };

/// A volume's raycast resources: the parameters and the range pass's indirect arguments.
pub(super) struct RaycastStage {
    params: ParamsBuffer<Params>,
    args: wgpu::Buffer,
}

impl RaycastStage {
    pub fn new(gpu: &Gpu) -> RaycastStage {
        let args = storage_buffer(gpu, "fusion range args", 16, wgpu::BufferUsages::INDIRECT);
        RaycastStage { params: ParamsBuffer::uniform(gpu, "fusion view params"), args }
    }
}

/// Tiles a side of a range map for `w x h` views.
fn range_tiles(w: u32, h: u32) -> [u32; 2] {
    [w.div_ceil(RANGE_TILE), h.div_ceil(RANGE_TILE)]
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
    /// The range map of the last raycast (2 words a tile of [`RANGE_TILE`]^2 pixels).
    range: wgpu::Buffer,
}

impl RaycastView {
    /// Device maps for views of `k`'s size.
    pub fn new(gpu: Arc<Gpu>, k: &Intrinsics) -> Result<RaycastView> {
        k.validate()?;
        let s = Shape::map(4, k.height, k.width);
        let vertex = Tensor::new(&gpu, s, "raycast vertex")?;
        let normal = Tensor::new(&gpu, s, "raycast normal")?;
        let color = Tensor::new(&gpu, s, "raycast colour")?;
        let [tx, ty] = range_tiles(k.width, k.height);
        let range = storage_buffer(&gpu, "raycast range map", 8 * tx as u64 * ty as u64, wgpu::BufferUsages::COPY_DST);
        Ok(RaycastView { gpu, intrinsics: *k, origin: [0.0; 3], vertex, normal, color, range })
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

/// Raycasts `st` (its counters `counts`) from `pose` into `view`
/// ([`crate::fusion::Volume::raycast_into`]).
pub(super) fn raycast_into(gpu: &Arc<Gpu>, st: &Storage, stage: &RaycastStage, counts: &wgpu::Buffer, view: &mut RaycastView, pose: &Pose) -> Result<()> {
    pose.validate()?;
    if !Arc::ptr_eq(&view.gpu, gpu) {
        return Err(Error::InvalidArgument("raycast: the view's maps are on another device than the volume".into()));
    }
    let k = view.intrinsics;
    let (p, cam) = (&st.params, Camera32::from(&k));
    let m = pose.matrix_f32();
    let m_cw = pose.inverse().matrix_f32();
    let [tx, ty] = range_tiles(k.width, k.height);
    let params = &stage.params;
    params.write(gpu, &Params {
        t_wc: [m[0], m[1], m[2]],
        t_cw: [m_cw[0], m_cw[1], m_cw[2]],
        intr: [cam.fx, cam.fy, cam.cx, cam.cy],
        vol: [p.voxel_size, p.truncation, p.depth_min, p.depth_max],
        size: [k.width, k.height, st.table.capacity - 1, st.atlas.rows],
        tiles: [tx, ty, 0, p.block_budget],
    });
    let tv = wgpu::BindingResource::TextureView;
    // each dispatch on the pipeline its bind group was made from
    let prepare = {
        let pipeline = gpu.pipeline(&SHADER, &[], "prepare_range", &[])?;
        let bind_group = gpu.bind_group(&pipeline, &[("p", params.binding()), ("counts", counts.as_entire_binding()), ("args", stage.args.as_entire_binding())])?;
        Dispatch { pipeline, bind_group, workgroups: [1, 1, 1] }
    };
    let range = {
        let pipeline = gpu.pipeline(&SHADER, &[], "range_blocks", &[])?;
        let bind_group = gpu.bind_group(&pipeline, &[
            ("p", params.binding()),
            ("counts", counts.as_entire_binding()),
            ("block_keys", st.table.block_keys.as_entire_binding()),
            ("range_rw", view.range.as_entire_binding()),
        ])?;
        IndirectDispatch { pipeline, bind_group, args: stage.args.clone(), offset: 0 }
    };
    let pipeline = gpu.pipeline(&SHADER, &[], "raycast", &[])?;
    // no weight atlas: the tsdf's bits say which voxels were observed (atlas.rs)
    let [tsdf, _, color] = st.voxels.bindings();
    let bind_group = gpu.bind_group(&pipeline, &[
        ("p", params.binding()),
        ("table_tex", tv(&st.table.table_view)),
        ("occupancy_tex", tv(&st.table.occupancy_view)),
        tsdf,
        color,
        ("out_vertex", tv(&view.vertex.view)),
        ("out_normal", tv(&view.normal.view)),
        ("out_color", tv(&view.color.view)),
        ("range", view.range.as_entire_binding()),
    ])?;
    let d = Dispatch { pipeline, bind_group, workgroups: [groups(k.width, 8), groups(k.height, 8), 1] };
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    st.table.sync(&mut enc);
    enc.clear_buffer(&view.range, 0, None);
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        prepare.encode(&mut pass);
        range.encode(&mut pass);
    }
    d.encode(&mut enc.begin_compute_pass(&Default::default()));
    gpu.queue.submit([enc.finish()]);
    view.origin = [m[0][3], m[1][3], m[2][3]];
    Ok(())
}
