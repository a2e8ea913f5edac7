//! Depth and fusion weights from a stereo network's disparity and occlusion, on the device
//! (`shaders/fusion_stereo.wgsl`), so the network's output reaches the volume without a
//! readback ([`StereoDepth::run_depth`] reads the buffers [`crate::Engine::infer_gpu`] writes and
//! fills the volume's [`DeviceFrame`]). The rule and its parameters are
//! [`crate::fusion::depth`]; the CPU oracle is [`crate::fusion::reference::stereo`].

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::fusion::camera::{Camera32, Intrinsics};
use crate::fusion::depth::DepthParams;
use crate::fusion::volume::{pack_rgb, DeviceFrame};
use crate::gpu::buffers::{read_buffer, storage_buffer, ParamsBuffer};
use crate::gpu::kernel::{groups, Dispatch};
use crate::gpu::shader::{Interface, Shader};
use crate::engine::OutputBuffers;
use crate::gpu::{Gpu, Tensor};
use crate::gpu::shader::wgsl_struct;

mod consts {
    crate::gpu::shader::wgsl_consts! { FLAGS:
        F_OCCLUSION_MASK: u32 = 1,
        F_OCCLUSION_WEIGHT: u32 = 2,
        F_ANGLE_WEIGHT: u32 = 4,
        F_CONFIDENCE_MASK: u32 = 8,
        F_CONFIDENCE_WEIGHT: u32 = 16,
        F_LR_CHECK: u32 = 32,
    }
}
use consts::*;

wgsl_struct! {
    /// The parameters of the stereo depth kernels (a uniform buffer).
    pub(crate) struct Params {
        /// fx, fy, cx, cy
        intr: [f32; 4],
        /// fx * baseline, doffs, max disparity, occlusion threshold
        stereo: [f32; 4],
        /// depth min, depth max, confidence threshold, left-right threshold
        range: [f32; 4],
        /// width, height, flags (F_*), 0
        size: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>().constants(FLAGS)
}

/// `shaders/fusion_stereo.wgsl`: depth, weight, pack_color.
pub static SHADER: Shader = Shader { name: "fusion_stereo", source: include_str!("../../shaders/fusion_stereo.wgsl"), interface };

/// The kernels' flags (F_*) of `p`.
fn flags(p: &DepthParams) -> u32 {
    let mut f = 0;
    if p.occlusion_mask.is_some() {
        f |= F_OCCLUSION_MASK;
    }
    if p.occlusion_weight {
        f |= F_OCCLUSION_WEIGHT;
    }
    if p.angle_weight {
        f |= F_ANGLE_WEIGHT;
    }
    if p.confidence_mask.is_some() {
        f |= F_CONFIDENCE_MASK;
    }
    if p.confidence_weight {
        f |= F_CONFIDENCE_WEIGHT;
    }
    if p.lr_check.is_some() {
        f |= F_LR_CHECK;
    }
    f
}

/// The kernels' parameters for frames of `k`.
fn uniforms(p: &DepthParams, k: &Intrinsics) -> Params {
    let c = Camera32::from(k);
    Params {
        intr: [c.fx, c.fy, c.cx, c.cy],
        stereo: [p.focal_baseline(k), p.doffs as f32, p.max_disparity, p.occlusion_mask.unwrap_or(1.0)],
        range: [p.depth_min, p.depth_max, p.confidence_mask.unwrap_or(0.0), p.lr_check.unwrap_or(f32::INFINITY)],
        size: [k.width, k.height, flags(p), 0],
    }
}

/// A stereo network's answer for one frame, on the host (`width * height` values each,
/// row-major): the left disparity, and the occlusion probability, the confidence and the right
/// view's disparity where the depth rule reads them.
#[derive(Clone, Copy, Debug, Default)]
pub struct NetworkMaps<'a> {
    pub disparity: &'a [f32],
    pub occlusion: Option<&'a [f32]>,
    pub confidence: Option<&'a [f32]>,
    pub disparity_right: Option<&'a [f32]>,
}

/// The device buffers of one frame size: the network's outputs in (disparity, occlusion,
/// confidence, right disparity) and
/// the volume's frame out (depth, weight, colour), and the kernels between them.
pub struct StereoDepth {
    gpu: Arc<Gpu>,
    k: Intrinsics,
    params: ParamsBuffer<Params>,
    /// f32 left disparity, `width * height` (what [`crate::Engine::infer_gpu`] writes).
    pub disparity: wgpu::Buffer,
    /// f32 occlusion probability, `width * height`.
    pub occlusion: wgpu::Buffer,
    /// f32 confidence of the disparity, `width * height` ([`crate::engine::Output::confidence`]).
    pub confidence: wgpu::Buffer,
    /// f32 right-view disparity, `width * height` ([`crate::engine::Output::disparity_right`]).
    pub disparity_right: wgpu::Buffer,
    /// f32 depth (metres, 0: not fused), for [`DeviceFrame::depth`].
    pub depth: wgpu::Buffer,
    /// f32 depth before the occlusion, confidence and left-right masks (0 only where out of
    /// range), which the tracker aligns: the masks keep pixels out of the model, not out of the
    /// alignment.
    pub track_depth: wgpu::Buffer,
    /// f32 update weight (0: not fused).
    pub weight: wgpu::Buffer,
    /// RGBA8 colour of the left image.
    pub color: wgpu::Buffer,
}

impl StereoDepth {
    /// Buffers and kernels for frames with the left camera's intrinsics `k`.
    pub fn new(gpu: Arc<Gpu>, k: &Intrinsics) -> Result<StereoDepth> {
        k.validate()?;
        let bytes = 4 * k.width as u64 * k.height as u64;
        if bytes > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!("a {}x{} frame is over this device's max_storage_buffer_binding_size", k.width, k.height)));
        }
        let storage = |label| storage_buffer(&gpu, label, bytes, wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC);
        Ok(StereoDepth {
            disparity: storage("stereo disparity"),
            occlusion: storage("stereo occlusion"),
            confidence: storage("stereo confidence"),
            disparity_right: storage("stereo right disparity"),
            depth: storage("stereo depth"),
            track_depth: storage("stereo tracking depth"),
            weight: storage("stereo weight"),
            color: storage("stereo colour"),
            params: ParamsBuffer::uniform(&gpu, "stereo depth params"),
            k: *k,
            gpu,
        })
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.k
    }

    /// Device memory of the buffers.
    pub fn bytes(&self) -> u64 {
        8 * 4 * self.k.width as u64 * self.k.height as u64
    }

    /// Writes a host answer of the network into the input buffers.
    pub fn upload(&self, maps: NetworkMaps<'_>) -> Result<()> {
        let n = (self.k.width * self.k.height) as usize;
        let NetworkMaps { disparity, occlusion, confidence, disparity_right } = maps;
        let bad = |m: Option<&[f32]>| m.is_some_and(|m| m.len() != n);
        if disparity.len() != n || bad(occlusion) || bad(confidence) || bad(disparity_right) {
            let len = |m: Option<&[f32]>| m.map(|m| m.len());
            return Err(Error::shape(
                "stereo depth",
                format!(
                    "{} disparities, {:?} occlusion, {:?} confidence and {:?} right-view values for a {}x{} frame",
                    disparity.len(),
                    len(occlusion),
                    len(confidence),
                    len(disparity_right),
                    self.k.width,
                    self.k.height
                ),
            ));
        }
        self.gpu.queue.write_buffer(&self.disparity, 0, bytemuck::cast_slice(disparity));
        for (buffer, values) in [(&self.occlusion, occlusion), (&self.confidence, confidence), (&self.disparity_right, disparity_right)] {
            if let Some(v) = values {
                self.gpu.queue.write_buffer(buffer, 0, bytemuck::cast_slice(v));
            }
        }
        Ok(())
    }

    /// Where [`crate::Engine::infer_gpu`] writes the network's answer for these kernels: the
    /// disparity, and the occlusion, the confidence and the right view's disparity when `depth`
    /// reads them.
    pub fn output_buffers(&self, depth: &DepthParams) -> OutputBuffers<'_> {
        OutputBuffers {
            disparity: &self.disparity,
            occlusion: depth.uses_occlusion().then_some(&self.occlusion),
            confidence: depth.uses_confidence().then_some(&self.confidence),
            disparity_right: depth.uses_right().then_some(&self.disparity_right),
        }
    }

    /// Writes host RGB (in [0, 1], row-major, 3 values a pixel) into the colour buffer.
    pub fn upload_color(&self, rgb: &[f32]) -> Result<()> {
        let n = (self.k.width * self.k.height) as usize;
        if rgb.len() != 3 * n {
            return Err(Error::shape("stereo colour", format!("{} values for a {}x{} RGB image", rgb.len(), self.k.width, self.k.height)));
        }
        let packed: Vec<u32> = rgb.chunks_exact(3).map(|c| pack_rgb([c[0], c[1], c[2]])).collect();
        self.gpu.queue.write_buffer(&self.color, 0, bytemuck::cast_slice(&packed));
        Ok(())
    }

    /// Depth from the disparity (and occlusion) buffers, and with `left` (a 2D float-sampleable
    /// texture of the frame's size) the colour: one submission, no readback. The weights follow
    /// ([`StereoDepth::run_weight`]) once the depth's normal map is made.
    pub fn run_depth(&self, params: &DepthParams, left: Option<&wgpu::TextureView>) -> Result<()> {
        params.validate()?;
        self.params.write(&self.gpu, &uniforms(params, &self.k));
        let wg = [groups(self.k.width, 8), groups(self.k.height, 8), 1];
        let pipeline = self.gpu.pipeline(&SHADER, &[], "depth", &[])?;
        let bind_group = self.gpu.bind_group(&pipeline, &[
            ("p", self.params.binding()),
            ("disparity", self.disparity.as_entire_binding()),
            ("occlusion", self.occlusion.as_entire_binding()),
            ("confidence", self.confidence.as_entire_binding()),
            ("disparity_right", self.disparity_right.as_entire_binding()),
            ("depth_out", self.depth.as_entire_binding()),
            ("track_out", self.track_depth.as_entire_binding()),
        ])?;
        let depth = Dispatch { pipeline, bind_group, workgroups: wg };
        let pack = match left {
            Some(view) => {
                let pipeline = self.gpu.pipeline(&SHADER, &[], "pack_color", &[])?;
                let bind_group = self.gpu.bind_group(&pipeline, &[
                    ("p", self.params.binding()),
                    ("left", wgpu::BindingResource::TextureView(view)),
                    ("color_out", self.color.as_entire_binding()),
                ])?;
                Some(Dispatch { pipeline, bind_group, workgroups: wg })
            }
            None => None,
        };
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        depth.encode(&mut enc.begin_compute_pass(&Default::default()));
        if let Some(p) = &pack {
            p.encode(&mut enc.begin_compute_pass(&Default::default()));
        }
        self.gpu.queue.submit([enc.finish()]);
        Ok(())
    }

    /// The weights of the depth [`StereoDepth::run_depth`] made, with the view-angle term from
    /// `normals` (a 4-channel `height x width` map of unit camera-frame normals, `w` = 1 where
    /// there is one: [`crate::fusion::tracking::Tracker::normal_map`] of this depth), which the
    /// view-angle weight needs. One submission, no readback.
    pub fn run_weight(&self, params: &DepthParams, normals: Option<&Tensor>) -> Result<()> {
        params.validate()?;
        let s = crate::gpu::Shape::map(4, self.k.height, self.k.width);
        let normals = match normals {
            Some(t) if t.shape == s => &t.view,
            Some(t) => return Err(Error::shape("stereo weights", format!("a {} normal map for a {s} frame", t.shape))),
            None if params.angle_weight => return Err(Error::InvalidArgument("the view-angle weight needs the depth's normal map".into())),
            None => self.gpu.placeholder(),
        };
        self.params.write(&self.gpu, &uniforms(params, &self.k));
        let pipeline = self.gpu.pipeline(&SHADER, &[], "weight", &[])?;
        let bind_group = self.gpu.bind_group(&pipeline, &[
            ("p", self.params.binding()),
            ("occlusion", self.occlusion.as_entire_binding()),
            ("confidence", self.confidence.as_entire_binding()),
            ("depth_in", self.depth.as_entire_binding()),
            ("weight_out", self.weight.as_entire_binding()),
            ("normals", wgpu::BindingResource::TextureView(normals)),
        ])?;
        let weight = Dispatch { pipeline, bind_group, workgroups: [groups(self.k.width, 8), groups(self.k.height, 8), 1] };
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        weight.encode(&mut enc.begin_compute_pass(&Default::default()));
        self.gpu.queue.submit([enc.finish()]);
        Ok(())
    }

    /// The volume's frame: depth, colour (when `color`) and weight.
    pub fn device_frame(&self, color: bool) -> DeviceFrame<'_> {
        DeviceFrame { depth: &self.depth, color: color.then_some(&self.color), confidence: Some(&self.weight) }
    }

    /// Reads one of this object's buffers back (`width * height` values of 4 bytes). Blocks.
    pub fn read(&self, which: &wgpu::Buffer) -> Result<Vec<u32>> {
        let size = 4 * self.k.width as u64 * self.k.height as u64;
        Ok(bytemuck::pod_collect_to_vec(&read_buffer(&self.gpu, which, size)?))
    }

    /// Reads an f32 buffer back.
    pub fn read_f32(&self, which: &wgpu::Buffer) -> Result<Vec<f32>> {
        Ok(self.read(which)?.into_iter().map(f32::from_bits).collect())
    }

    /// Fills every buffer with NaN bits (tests: every element must then be written).
    pub fn poison(&self) {
        let n = (self.k.width * self.k.height) as usize;
        let nan = vec![f32::NAN; n];
        for b in [&self.depth, &self.track_depth, &self.weight, &self.color] {
            self.gpu.queue.write_buffer(b, 0, bytemuck::cast_slice(&nan));
        }
    }
}
