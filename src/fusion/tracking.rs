//! Camera tracking on the GPU as KinectFusion does it (Newcombe et al., ISMAR 2011):
//! point-to-plane ICP of the new frame against the model raycast from the previous pose, with
//! projective data association, on a 3-level pyramid. The host half (parameters, the solve, the
//! loop over the levels, the failure checks) is [`crate::fusion::icp`]; the CPU oracle of the
//! kernels is [`crate::fusion::reference::tracking`].
//!
//! **Per frame** ([`Tracker::set_frame`], [`Tracker::set_frame_device`]; one submission): the
//! depth is bilateral-filtered (for tracking only; the volume fuses the raw depth) into level 0,
//! halved twice (each level-`l+1` pixel the mean of its 2x2 block's depths within
//! `3 sigma_depth dmin` of the block's nearest depth `dmin`), and each level gets camera-frame
//! vertex and normal maps (normal `cross(V(x, y+1) - V, V(x+1, y) - V)`, towards the camera).
//! Level `l+1` has intrinsics `fx / 2, fy / 2, (cx - 0.5) / 2, (cy - 0.5) / 2` (pixel centres at
//! integers; a coarse pixel is the centre of its 2x2 block).
//!
//! **Per iteration** ([`Tracker::reduce`]): each pixel's vertex and normal under the current
//! estimate are projected into the model view (intrinsics and pose of the raycast maps, full
//! resolution at every level), matched to the nearest model pixel and gated
//! ([`crate::fusion::icp`] states the residual and the Jacobian); the GPU sums the normal
//! equations per workgroup, then over the workgroups, and the host solves them
//! ([`crate::fusion::icp::run_icp`]).

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::fusion::camera::{Camera32, Intrinsics, Pose};
use crate::fusion::icp::{intensity_pyramid, luminance, pyramid_intrinsics, reference_texels, run_icp, IcpParams, Sums, Texels, TrackReport, LEVELS, N_SUMS};
use crate::fusion::volume::RaycastView;
use crate::gpu::buffers::{readback_buffer, storage_buffer, ParamsBuffer};
use crate::gpu::kernel::{groups, Dispatch};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::tensor::map_read;
use crate::gpu::{Gpu, Shape, Tensor};
use crate::gpu::shader::wgsl_struct;

/// Pixels one invocation of the reduction sums, about.
const PIXELS_PER_INVOCATION: u32 = 16;
/// Invocations per workgroup of the reduction (`REDUCE_GROUP` in the shader).
const REDUCE_GROUP: u32 = 64;
/// Most workgroups of the reduction.
const MAX_GROUPS: u32 = 1024;

wgsl_struct! {
    /// The parameters of the tracking kernels (a uniform buffer per pyramid level).
    pub(crate) struct Params {
        /// the frame's camera-to-world estimate, rows, f32
        t_est: [[f32; 4]; 3],
        /// the model view's world-to-camera, rows (inverted in f64, then rounded)
        t_model: [[f32; 4]; 3],
        /// this level's fx, fy, cx, cy
        intr: [f32; 4],
        /// the model maps' fx, fy, cx, cy
        model_intr: [f32; 4],
        /// the linearisation centre (world), 0
        centre: [f32; 4],
        /// distance gate (m), cos of the angle gate, 0, 0
        gates: [f32; 4],
        /// bilateral sigma_space (px), sigma_depth (relative to the depth), depth min, depth max
        bilat: [f32; 4],
        /// level width, height, model maps' width, height
        size: [u32; 4],
        /// bilateral radius, invocations of the reduction, workgroups of the reduction, 0
        misc: [u32; 4],
        /// photometric weight (0: off), photometric gate, 0, 0
        photo: [f32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>()
}

/// `shaders/fusion_icp.wgsl`: bilateral, downsample, vertex_normal, reduce, finish.
pub static SHADER: Shader = Shader { name: "fusion_icp", source: include_str!("../../shaders/fusion_icp.wgsl"), interface };

/// The parameters of level `level_index` (intrinsics `level`) against `model` for `estimate`.
/// `photometric`: whether the frame and the reference have intensities (the term's weight is 0
/// otherwise).
#[allow(clippy::too_many_arguments)]
fn uniforms(p: &IcpParams, level_index: usize, level: &Intrinsics, model: Option<(&Intrinsics, &Pose)>, estimate: &Pose, invocations: u32, groups: u32, photometric: bool) -> Params {
    let cam = Camera32::from(level);
    let rows = |m: [[f32; 4]; 4]| [m[0], m[1], m[2]];
    let (mk, t_model) = match model {
        Some((k, pose)) => (Camera32::from(k), rows(pose.inverse().matrix_f32())),
        None => (cam, rows(Pose::IDENTITY.matrix_f32())),
    };
    let c = estimate.t.map(|v| v as f32);
    Params {
        t_est: rows(estimate.matrix_f32()),
        t_model,
        intr: [cam.fx, cam.fy, cam.cx, cam.cy],
        model_intr: [mk.fx, mk.fy, mk.cx, mk.cy],
        centre: [c[0], c[1], c[2], 0.0],
        gates: [p.level_gate(level_index), p.cos_gate(), 0.0, 0.0],
        bilat: [p.sigma_space, p.sigma_depth, p.depth_min, p.depth_max],
        size: [level.width, level.height, mk.width as u32, mk.height as u32],
        misc: [p.filter_radius, invocations, groups, 0],
        photo: [if photometric { p.photometric_weight } else { 0.0 }, p.photometric_gate, 0.0, 0.0],
    }
}

/// Model maps to track against: world vertex (`w` = camera depth, 0 where no hit) and world
/// normal tensors (`height x width`, 4 channels), seen with `intrinsics` from `pose`.
#[derive(Clone, Copy)]
pub struct ModelMaps<'a> {
    pub vertex: &'a Tensor,
    pub normal: &'a Tensor,
    pub intrinsics: Intrinsics,
    pub pose: Pose,
}

impl<'a> ModelMaps<'a> {
    /// The maps of a volume's raycast ([`crate::fusion::Volume::raycast_into`]) from `pose`.
    pub fn from_view(view: &'a RaycastView, pose: &Pose) -> ModelMaps<'a> {
        ModelMaps { vertex: &view.vertex, normal: &view.normal, intrinsics: view.intrinsics, pose: *pose }
    }
}

/// One pyramid level on the device.
struct Level {
    k: Intrinsics,
    uniform: ParamsBuffer<Params>,
    depth: Tensor,
    vertex: Tensor,
    normal: Tensor,
    /// the frame's intensity (1 channel) and the reference's (I, dI/du, dI/dv, 1) for the
    /// photometric term
    intensity: Tensor,
    reference: Tensor,
    /// bilateral (level 0) or downsample from the level above
    make_depth: Dispatch,
    vertex_normal: Dispatch,
    /// invocations and workgroups of this level's reduction
    invocations: u32,
    groups: u32,
}

/// The ICP tracker for frames of one size on one device (see the module documentation).
pub struct Tracker {
    gpu: Arc<Gpu>,
    params: IcpParams,
    levels: Vec<Level>,
    /// The frame's depth when given from the host.
    depth_in: wgpu::Buffer,
    partials: wgpu::Buffer,
    sums: wgpu::Buffer,
    readback: wgpu::Buffer,
    /// The frame's intensity pyramid on the host, when the photometric term is on and the frame
    /// has colour ([`Tracker::set_intensity`]).
    intensity: Option<Vec<Vec<f32>>>,
    /// Whether the levels' reference images are a kept frame's ([`Tracker::keep_reference`]).
    has_reference: bool,
}

impl Tracker {
    /// A tracker for frames with intrinsics `k` on `gpu`.
    pub fn new(gpu: Arc<Gpu>, k: &Intrinsics, params: IcpParams) -> Result<Tracker> {
        params.validate()?;
        let ks = pyramid_intrinsics(k)?;
        let n = k.width as u64 * k.height as u64;
        if 4 * n > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!("a {}x{} frame is over this device's max_storage_buffer_binding_size", k.width, k.height)));
        }
        let pipeline = |entry| gpu.pipeline(&SHADER, &[], entry, &[]);
        let copy_dst = wgpu::BufferUsages::COPY_DST;
        let depth_in = storage_buffer(&gpu, "icp depth", 4 * n, copy_dst);
        let partials = storage_buffer(&gpu, "icp partial sums", 4 * (N_SUMS as u64) * MAX_GROUPS as u64, copy_dst);
        let sums = storage_buffer(&gpu, "icp sums", 4 * N_SUMS as u64, wgpu::BufferUsages::COPY_SRC);
        let readback = readback_buffer(&gpu, "icp sums readback", 4 * N_SUMS as u64);
        let mut levels: Vec<Level> = Vec::with_capacity(LEVELS);
        for (l, kl) in ks.iter().enumerate() {
            let tv = wgpu::BindingResource::TextureView;
            let s = Shape::map(4, kl.height, kl.width);
            let depth = Tensor::new(&gpu, Shape::map(1, kl.height, kl.width), "icp depth level")?;
            let vertex = Tensor::new(&gpu, s, "icp vertex level")?;
            let normal = Tensor::new(&gpu, s, "icp normal level")?;
            let intensity = Tensor::new(&gpu, Shape::map(1, kl.height, kl.width), "icp intensity level")?;
            let reference = Tensor::new(&gpu, s, "icp reference level")?;
            let pixels = kl.width * kl.height;
            let reduce_groups = groups(pixels, REDUCE_GROUP * PIXELS_PER_INVOCATION).clamp(1, MAX_GROUPS);
            let invocations = reduce_groups * REDUCE_GROUP;
            let uniform = ParamsBuffer::uniform(&gpu, "icp params");
            uniform.write(&gpu, &uniforms(&params, l, kl, None, &Pose::IDENTITY, invocations, reduce_groups, false));
            let wg = [groups(kl.width, 8), groups(kl.height, 8), 1];
            let make_depth = if l == 0 {
                let pipeline = pipeline("bilateral")?;
                let bind_group = gpu.bind_group(&pipeline, &[("p", uniform.binding()), ("depth_in", depth_in.as_entire_binding()), ("depth_out", tv(&depth.view))])?;
                Dispatch { pipeline, bind_group, workgroups: wg }
            } else {
                let fine = &levels[l - 1].depth;
                let pipeline = pipeline("downsample")?;
                let bind_group = gpu.bind_group(&pipeline, &[("p", uniform.binding()), ("depth_fine", tv(&fine.view)), ("depth_out", tv(&depth.view))])?;
                Dispatch { pipeline, bind_group, workgroups: wg }
            };
            let pipeline = pipeline("vertex_normal")?;
            let bind_group = gpu.bind_group(&pipeline, &[
                ("p", uniform.binding()),
                ("depth_level", tv(&depth.view)),
                ("out_vertex", tv(&vertex.view)),
                ("out_normal", tv(&normal.view)),
            ])?;
            let vertex_normal = Dispatch { pipeline, bind_group, workgroups: wg };
            levels.push(Level { k: *kl, uniform, depth, vertex, normal, intensity, reference, make_depth, vertex_normal, invocations, groups: reduce_groups });
        }
        Ok(Tracker { gpu, params, levels, depth_in, partials, sums, readback, intensity: None, has_reference: false })
    }

    pub fn params(&self) -> &IcpParams {
        &self.params
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The intrinsics of level `l` (0 is the frame's).
    pub fn level_intrinsics(&self, l: usize) -> Intrinsics {
        self.levels[l].k
    }

    /// Device memory of the pyramid and buffers.
    pub fn bytes(&self) -> u64 {
        let maps: u64 = self.levels.iter().map(|l| l.depth.shape.bytes() + l.vertex.shape.bytes() + l.normal.shape.bytes() + l.intensity.shape.bytes() + l.reference.shape.bytes()).sum();
        maps + self.depth_in.size() + self.partials.size()
    }

    /// Makes the frame's pyramid from host depth (metres, row-major, the intrinsics' size).
    pub fn set_frame(&mut self, depth: &[f32]) -> Result<()> {
        let k = self.levels[0].k;
        if depth.len() != (k.width * k.height) as usize {
            return Err(Error::shape("tracking frame", format!("{} depth values for a {}x{} frame", depth.len(), k.width, k.height)));
        }
        self.gpu.queue.write_buffer(&self.depth_in, 0, bytemuck::cast_slice(depth));
        self.encode_pyramid(None)
    }

    /// Makes the frame's pyramid from depth already on the device (f32 metres, `STORAGE`, the
    /// intrinsics' size; 0, non-finite or out of range: invalid). Nothing is read back.
    pub fn set_frame_device(&mut self, depth: &wgpu::Buffer) -> Result<()> {
        let k = self.levels[0].k;
        let need = 4 * k.width as u64 * k.height as u64;
        if depth.size() < need || !depth.usage().contains(wgpu::BufferUsages::STORAGE) {
            return Err(Error::shape("tracking frame", format!("the depth buffer has {} bytes and usage {:?}; a {}x{} frame needs {need} bytes with STORAGE usage", depth.size(), depth.usage(), k.width, k.height)));
        }
        let l0 = &self.levels[0];
        let pipeline = self.gpu.pipeline(&SHADER, &[], "bilateral", &[])?;
        let depth_out = wgpu::BindingResource::TextureView(&l0.depth.view);
        let bind_group = self.gpu.bind_group(&pipeline, &[("p", l0.uniform.binding()), ("depth_in", depth.as_entire_binding()), ("depth_out", depth_out)])?;
        let d = Dispatch { pipeline, bind_group, workgroups: l0.make_depth.workgroups };
        self.encode_pyramid(Some(d))
    }

    fn encode_pyramid(&mut self, first: Option<Dispatch>) -> Result<()> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        for (l, level) in self.levels.iter().enumerate() {
            // each kernel its own pass, so a level's writes are visible to the next
            let mut pass = enc.begin_compute_pass(&Default::default());
            match (&first, l) {
                (Some(d), 0) => d.encode(&mut pass),
                _ => level.make_depth.encode(&mut pass),
            }
            drop(pass);
            level.vertex_normal.encode(&mut enc.begin_compute_pass(&Default::default()));
        }
        self.gpu.queue.submit([enc.finish()]);
        Ok(())
    }

    /// The frame's colour for the photometric term (RGB in [0, 1], 3 values a pixel, the
    /// intrinsics' size): its luminance pyramid is uploaded (and kept on the host for
    /// [`Tracker::keep_reference`]). `None`, or a tracker whose photometric weight is 0: the frame
    /// is tracked by its geometry alone.
    pub fn set_intensity(&mut self, rgb: Option<&[f32]>) -> Result<()> {
        self.intensity = None;
        let Some(rgb) = rgb.filter(|_| self.params.photometric_weight > 0.0) else {
            return Ok(());
        };
        let k = self.levels[0].k;
        if rgb.len() != 3 * (k.width * k.height) as usize {
            return Err(Error::shape("tracking colour", format!("{} values for a {}x{} RGB frame", rgb.len(), k.width, k.height)));
        }
        let ks: [Intrinsics; LEVELS] = std::array::from_fn(|l| self.levels[l].k);
        let pyramid = intensity_pyramid(&luminance(rgb), &ks);
        for (level, i) in self.levels.iter().zip(&pyramid) {
            level.intensity.write(&self.gpu, i)?;
        }
        self.intensity = Some(pyramid);
        Ok(())
    }

    /// Makes the frame last given to [`Tracker::set_intensity`] the photometric reference of the
    /// frames that follow (the model maps they track against are raycast from its pose): call it
    /// once the frame is fused. Without its intensity, the next frames have no photometric term.
    pub fn keep_reference(&mut self) -> Result<()> {
        self.has_reference = false;
        if let Some(pyramid) = &self.intensity {
            for (level, i) in self.levels.iter().zip(pyramid) {
                let texels = reference_texels(i, level.k.width as usize, level.k.height as usize);
                level.reference.write_texels_checked(&self.gpu, &texels)?;
            }
            self.has_reference = true;
        }
        Ok(())
    }

    /// Whether the next reduction uses the photometric term.
    pub fn photometric(&self) -> bool {
        self.params.photometric_weight > 0.0 && self.intensity.is_some() && self.has_reference
    }

    /// Level 0's normal map (camera frame, towards the camera, `w` = 1 where there is a normal):
    /// KinectFusion's normals of the bilateral-filtered depth of the frame last set, on the
    /// device (the stereo kernels' view-angle weight reads it).
    pub fn normal_map(&self) -> &Tensor {
        &self.levels[0].normal
    }

    /// Level `l`'s maps read back: (depth, vertex texels, normal texels). Blocks.
    pub fn read_level(&self, l: usize) -> Result<(Vec<f32>, Texels, Texels)> {
        let level = &self.levels[l];
        Ok((level.depth.read(&self.gpu)?, level.vertex.read_texels(&self.gpu)?, level.normal.read_texels(&self.gpu)?))
    }

    /// Fills level `l`'s maps with NaN (tests: every element must then be written).
    pub fn poison_level(&self, l: usize) {
        let level = &self.levels[l];
        for t in [&level.depth, &level.vertex, &level.normal] {
            t.poison(&self.gpu);
        }
    }

    /// One iteration's sums at level `l` for the estimate `estimate` against `model`: the
    /// correspondences, gates and the normal equations, summed on the device, read back. Blocks.
    pub fn reduce(&self, l: usize, model: &ModelMaps, estimate: &Pose) -> Result<Sums> {
        self.reduce_with(l, model, estimate, self.photometric())
    }

    /// [`Tracker::reduce`] with the photometric term on (where the frame and the reference have
    /// intensities) or off.
    pub fn reduce_with(&self, l: usize, model: &ModelMaps, estimate: &Pose, photometric: bool) -> Result<Sums> {
        let level = self.levels.get(l).ok_or_else(|| Error::InvalidArgument(format!("pyramid level {l} of {LEVELS}")))?;
        let mk = &model.intrinsics;
        let s = Shape::map(4, mk.height, mk.width);
        if model.vertex.shape != s || model.normal.shape != s {
            return Err(Error::shape("tracking model maps", format!("vertex {} and normal {} maps for {}x{} intrinsics", model.vertex.shape, model.normal.shape, mk.width, mk.height)));
        }
        let photometric = photometric && self.photometric();
        let u = uniforms(&self.params, l, &level.k, Some((mk, &model.pose)), estimate, level.invocations, level.groups, photometric);
        level.uniform.write(&self.gpu, &u);
        let tv = wgpu::BindingResource::TextureView;
        let defines: &[&'static str] = if photometric { &["PHOTOMETRIC"] } else { &[] };
        let (reduce, finish) = (self.gpu.pipeline(&SHADER, defines, "reduce", &[])?, self.gpu.pipeline(&SHADER, &[], "finish", &[])?);
        let mut entries = vec![
            ("p", level.uniform.binding()),
            ("frame_vertex", tv(&level.vertex.view)),
            ("frame_normal", tv(&level.normal.view)),
            ("model_vertex", tv(&model.vertex.view)),
            ("model_normal", tv(&model.normal.view)),
            ("partials", self.partials.as_entire_binding()),
        ];
        if photometric {
            entries.extend([("frame_intensity", tv(&level.intensity.view)), ("reference", tv(&level.reference.view))]);
        }
        let reduce = Dispatch {
            bind_group: self.gpu.bind_group(&reduce, &entries)?,
            pipeline: reduce,
            workgroups: [level.groups, 1, 1],
        };
        let finish = Dispatch {
            bind_group: self.gpu.bind_group(&finish, &[
                ("p", level.uniform.binding()),
                ("partials_in", self.partials.as_entire_binding()),
                ("sums", self.sums.as_entire_binding()),
            ])?,
            pipeline: finish,
            workgroups: [1, 1, 1],
        };
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        reduce.encode(&mut enc.begin_compute_pass(&Default::default()));
        finish.encode(&mut enc.begin_compute_pass(&Default::default()));
        enc.copy_buffer_to_buffer(&self.sums, 0, &self.readback, 0, 4 * N_SUMS as u64);
        self.gpu.queue.submit([enc.finish()]);
        let v: Vec<f32> = bytemuck::pod_collect_to_vec(&map_read(&self.gpu, &self.readback)?);
        let mut out = [0.0f64; N_SUMS];
        for (o, x) in out.iter_mut().zip(&v) {
            *o = *x as f64;
        }
        Ok(Sums::unpack(&out))
    }

    /// Tracks the frame set by [`Tracker::set_frame`] / [`Tracker::set_frame_device`] against
    /// `model`, starting from `initial` (usually the previous frame's pose).
    pub fn track(&self, model: &ModelMaps, initial: &Pose) -> Result<TrackReport> {
        run_icp(&self.params, initial, self.photometric(), |l, est, photo| self.reduce_with(l, model, est, photo))
    }
}
