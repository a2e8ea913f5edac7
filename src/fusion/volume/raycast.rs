//! The volume's raycast (`shaders/fusion_raycast.wgsl`): per pixel the oracle's marching rule
//! ([`crate::fusion::reference::raycast`]), into maps that stay on the device
//! ([`RaycastView`]) for the application or the tracker to bind, or to read back.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::fusion::camera::{Camera32, Intrinsics, Pose};
use crate::fusion::frame::{write_preview_png, PreviewMode, RaycastMaps};
use crate::gpu::buffers::ParamsBuffer;
use crate::gpu::kernel::{groups, Dispatch};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::{Gpu, Shape, Tensor};
use crate::gpu::shader::wgsl_struct;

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
}
use consts::MARCH;

wgsl_struct! {
    /// The raycast's parameters (a uniform buffer: it measured faster than a storage one here,
    /// and lavapipe does not compile it again per view; `docs/fusion.md`).
    pub(crate) struct Params {
        /// the view's camera-to-world rows, f32
        t_wc: [[f32; 4]; 3],
        /// fx, fy, cx, cy
        intr: [f32; 4],
        /// voxel size, truncation, depth min, depth max
        vol: [f32; 4],
        /// width, height, block table capacity - 1, atlas blocks per slice
        size: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>().constants(TABLE).constants(MARCH)
}

/// `shaders/fusion_raycast.wgsl`.
pub static SHADER: Shader = Shader { name: "fusion_raycast", source: include_str!("../../../shaders/fusion_raycast.wgsl"), interface };

/// The raycast's parameter buffer of a volume.
pub(super) fn params_buffer(gpu: &Gpu) -> ParamsBuffer<Params> {
    ParamsBuffer::uniform(gpu, "fusion view params")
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

/// Raycasts `st` from `pose` into `view` with the parameter buffer `params`
/// ([`crate::fusion::Volume::raycast_into`]).
pub(super) fn raycast_into(gpu: &Arc<Gpu>, st: &Storage, params: &ParamsBuffer<Params>, view: &mut RaycastView, pose: &Pose) -> Result<()> {
    pose.validate()?;
    if !Arc::ptr_eq(&view.gpu, gpu) {
        return Err(Error::InvalidArgument("raycast: the view's maps are on another device than the volume".into()));
    }
    let k = view.intrinsics;
    let (p, cam) = (&st.params, Camera32::from(&k));
    let m = pose.matrix_f32();
    params.write(gpu, &Params {
        t_wc: [m[0], m[1], m[2]],
        intr: [cam.fx, cam.fy, cam.cx, cam.cy],
        vol: [p.voxel_size, p.truncation, p.depth_min, p.depth_max],
        size: [k.width, k.height, st.table.capacity - 1, st.atlas.rows],
    });
    let tv = wgpu::BindingResource::TextureView;
    let pipeline = gpu.pipeline(&SHADER, &[], "raycast", &[])?;
    let [tsdf, weight, color] = st.voxels.bindings();
    let bind_group = gpu.bind_group(&pipeline, &[
        ("p", params.binding()),
        ("table_tex", tv(&st.table.table_view)),
        ("occupancy_tex", tv(&st.table.occupancy_view)),
        tsdf,
        weight,
        color,
        ("out_vertex", tv(&view.vertex.view)),
        ("out_normal", tv(&view.normal.view)),
        ("out_color", tv(&view.color.view)),
    ])?;
    let d = Dispatch { pipeline, bind_group, workgroups: [groups(k.width, 8), groups(k.height, 8), 1] };
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    st.table.sync(&mut enc);
    d.encode(&mut enc.begin_compute_pass(&Default::default()));
    gpu.queue.submit([enc.finish()]);
    view.origin = [m[0][3], m[1][3], m[2][3]];
    Ok(())
}
