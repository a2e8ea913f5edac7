//! The whole pipeline an application feeds frames to: a [`Reconstruction`] turns stereo pairs
//! (through the network, [`crate::Engine::infer_gpu`]), disparity maps or depth maps into a TSDF
//! volume, tracking the camera with ICP against the model when no pose is given, and gives the
//! raycast preview, the trajectory, its error against ground truth or the mesh at any time.
//! [`Reconstruction::run`] drives it over a sequence folder ([`Input`]) as `drnet-wgpu
//! reconstruct` does; frames can also be given one by one, from the host
//! ([`Reconstruction::add_stereo_pair`], [`Reconstruction::add_disparity_frame`],
//! [`Reconstruction::add_depth_frame`]) or the device ([`Reconstruction::add_stereo_frame`],
//! [`Reconstruction::add_device_frame`]).
//!
//! Per frame, on the device and without a readback of the images: the network's disparity and
//! occlusion into depth and weights ([`super::stereo`]), tracking ([`super::tracking`]; a stereo
//! frame's depth before the occlusion, confidence and left-right masks,
//! `StereoDepth::track_depth`, which keep pixels out of the model only) against the model raycast
//! from the previous fused pose, integration ([`super::Volume`]), the raycast from the new pose
//! (the next frame's model maps, and the preview). The first frame defines the world (its pose
//! is the given one, or the identity). A frame that fails to track is reported
//! ([`FrameOutcome::tracking`]) and skipped: nothing of it reaches the volume, and the next frame
//! is tracked against the same model from the last good pose.
//!
//! ```no_run
//! use std::sync::Arc;
//! use drnet_wgpu::fusion::reconstruction::{Reconstruction, ReconstructionParams};
//! use drnet_wgpu::fusion::depth::DepthParams;
//! use drnet_wgpu::fusion::{Intrinsics, TsdfParams};
//! # fn frames() -> Vec<(wgpu::TextureView, wgpu::TextureView)> { unimplemented!() }
//! let gpu = Arc::new(drnet_wgpu::Gpu::new(&Default::default())?);
//! let engine = drnet_wgpu::Engine::from_file(gpu.clone(), "weights/drnet-default.safetensors".as_ref())?;
//! let k = Intrinsics { fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5, width: 320, height: 240 };
//! let params = ReconstructionParams::new(TsdfParams { voxel_size: 0.01, truncation: 0.04, ..Default::default() }, DepthParams::new(0.1, 0.3, 4.0, 92.0));
//! let mut rec = Reconstruction::new(gpu, &k, params)?;
//! // frames in the application's textures on the same device (host images: add_stereo_pair)
//! for (i, (left, right)) in frames().iter().enumerate() {
//!     let out = rec.add_stereo_frame(&engine, left, right, i as f64 / 30.0, None)?;
//!     if let Some(f) = out.failure() { eprintln!("frame {i} skipped: {f}"); }
//! }
//! let mesh = rec.mesh(&Default::default())?;
//! # Ok::<(), drnet_wgpu::Error>(())
//! ```

use std::sync::Arc;
use std::time::Instant;

use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::fusion::camera::{Intrinsics, Pose};
use crate::fusion::depth::DepthParams;
use crate::fusion::frame::RaycastMaps;
use crate::fusion::icp::{pyramid_intrinsics, IcpParams, TrackFailure, TrackReport, LEVELS};
use crate::fusion::input::{Input, InputFrame};
use crate::fusion::mesh::MeshParams;
use crate::fusion::sequence::StereoCamera;
use crate::fusion::stereo::{NetworkMaps, StereoDepth};
use crate::fusion::tracking::{ModelMaps, Tracker};
use crate::fusion::trajectory::{ate, Ate, StampedPose};
use crate::fusion::tsdf::TsdfParams;
use crate::fusion::volume::{DeviceFrame, FrameReport, RaycastView, Volume, VolumeExtra, VolumeFile};
use crate::io::Mesh;
use crate::gpu::Gpu;
use crate::io::RgbImage;

/// Everything a reconstruction is set up with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReconstructionParams {
    pub tsdf: TsdfParams,
    pub icp: IcpParams,
    /// How stereo frames' disparity becomes depth and weights.
    pub depth: DepthParams,
    /// Fuse the left image's colour.
    pub color: bool,
    /// Start each frame's tracking from the previous pose moved by the last frame-to-frame
    /// motion (constant velocity) instead of the previous pose (KinectFusion's).
    pub constant_velocity: bool,
    /// The tracking pyramid level whose resolution the model maps are raycast at, each frame,
    /// for the next frame to track against: 0 the frame's (KinectFusion's), 1 (the default) half
    /// of it each way, a quarter of the rays (docs/reconstruction.md: at 640x480 the same
    /// trajectory error and 1.6-1.7x the frame rate on a CPU driver; on frames as small as
    /// 128x96 a larger error, as the test of both levels shows).
    pub model_level: usize,
}

impl ReconstructionParams {
    /// The volume's parameters, the depth conversion, ICP for the voxel size
    /// ([`IcpParams::for_voxel`]) over the volume's depth range, colour on.
    pub fn new(tsdf: TsdfParams, depth: DepthParams) -> ReconstructionParams {
        let icp = IcpParams { depth_min: tsdf.depth_min, depth_max: tsdf.depth_max, ..IcpParams::for_voxel(tsdf.voxel_size) };
        ReconstructionParams { tsdf, icp, depth, color: true, constant_velocity: false, model_level: 1 }
    }

    /// The paper's system for `engine`'s answers on a stereo rig `camera` (baseline, doffs):
    /// disparities up to 95 % of the network's `maxdisp` at its scale (where the soft-argmax is
    /// not truncated), over the volume's depth range; when the model has a refinement (and so an
    /// occlusion map) the occlusion mask (probability over 0.5) and both weights, else the
    /// view-angle weight alone; the network's confidence as a mask and a weight
    /// ([`DepthParams::stereo`]: not in the paper); the tracker's photometric term on
    /// ([`crate::fusion::icp::STEREO_PHOTOMETRIC_WEIGHT`]: stereo depth's smooth errors let ICP
    /// slide). Then as [`ReconstructionParams::new`].
    pub fn for_stereo(tsdf: TsdfParams, engine: &Engine, camera: &StereoCamera) -> ReconstructionParams {
        let max_disparity = 0.95 * engine.config().maxdisp as f32 / engine.scale();
        let mut depth = DepthParams { doffs: camera.doffs, ..DepthParams::stereo(camera.baseline, tsdf.depth_min, tsdf.depth_max, max_disparity) };
        if !engine.config().refinement {
            depth.occlusion_mask = None;
            depth.occlusion_weight = false;
        }
        let mut params = ReconstructionParams::new(tsdf, depth);
        params.icp.photometric_weight = crate::fusion::icp::STEREO_PHOTOMETRIC_WEIGHT;
        params
    }

    /// For depth frames ([`Reconstruction::add_depth_frame`], an RGB-D input), fused with weight
    /// 1 a pixel: the stereo rule is not used (a placeholder over the volume's depth range).
    pub fn for_rgbd(tsdf: TsdfParams) -> ReconstructionParams {
        ReconstructionParams::new(tsdf, DepthParams::new(1.0, tsdf.depth_min, tsdf.depth_max, 1.0))
    }
}

/// Which poses [`Reconstruction::run`] fuses an input's frames at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Poses {
    /// Track every frame by ICP; the first starts at the input's pose where it has one (so the
    /// trajectory and the mesh are in the input's world), else at the identity.
    Track,
    /// Fuse at the input's poses (each frame must have one); nothing is tracked.
    Given,
}

/// Wall-clock milliseconds of a frame's stages (each waits for the device when
/// [`Reconstruction::set_timing`] is on; 0 for a stage that did not run).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageMs {
    /// Reading the frame's files ([`Reconstruction::add_input_frame`]).
    pub load: f64,
    /// The network (stereo frames).
    pub network: f64,
    /// Disparity to depth and weights (with the view-angle weight also the tracker's pyramid of
    /// the depth, which tracking then reuses), or the depth upload.
    pub depth: f64,
    pub tracking: f64,
    pub integrate: f64,
    pub raycast: f64,
}

impl StageMs {
    pub fn total(&self) -> f64 {
        self.load + self.network + self.depth + self.tracking + self.integrate + self.raycast
    }
}

/// What one frame did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameOutcome {
    /// The frame's number (0 for the first frame given).
    pub index: usize,
    pub timestamp: f64,
    /// The pose it was fused at; `None` when it was skipped.
    pub pose: Option<Pose>,
    /// The tracking, when the frame was tracked (no pose given, not the first frame).
    pub tracking: Option<TrackReport>,
    /// The volume's report, when the frame was fused.
    pub fusion: Option<FrameReport>,
    pub ms: StageMs,
}

impl FrameOutcome {
    /// Why the frame was skipped, if it was.
    pub fn failure(&self) -> Option<TrackFailure> {
        self.tracking.and_then(|t| t.failure)
    }

    pub fn fused(&self) -> bool {
        self.fusion.is_some()
    }
}

/// A frame's depth on the device, in one of the forms a reconstruction takes.
enum Depth<'a> {
    /// The reconstruction's own buffers: depth, with the stereo kernels' weights or none, with
    /// colour or not.
    Own { color: bool, weight: bool },
    /// The application's buffers.
    Device(DeviceFrame<'a>),
}

/// A reconstruction in progress (see the module documentation).
pub struct Reconstruction {
    gpu: Arc<Gpu>,
    k: Intrinsics,
    params: ReconstructionParams,
    volume: Volume,
    tracker: Tracker,
    stereo: StereoDepth,
    view: RaycastView,
    /// The last fused pose and the one before it.
    last: Option<Pose>,
    before_last: Option<Pose>,
    frames: Vec<FrameOutcome>,
    timing: bool,
    /// The tracker's pyramid is this frame's (made for the stereo weights).
    pyramid_ready: bool,
    /// Textures for stereo pairs given as host images (made at the first).
    textures: Option<PairTextures>,
}

impl Reconstruction {
    /// A reconstruction of frames with (left camera) intrinsics `k` on `gpu` (the application's
    /// device through [`Gpu::from_device`], or one of its own).
    pub fn new(gpu: Arc<Gpu>, k: &Intrinsics, params: ReconstructionParams) -> Result<Reconstruction> {
        k.validate()?;
        params.depth.validate()?;
        if params.model_level >= LEVELS {
            return Err(Error::InvalidArgument(format!("model_level {}: the tracking pyramid's levels are 0 to {}", params.model_level, LEVELS - 1)));
        }
        let volume = Volume::new(gpu.clone(), params.tsdf)?;
        let tracker = Tracker::new(gpu.clone(), k, params.icp)?;
        let stereo = StereoDepth::new(gpu.clone(), k)?;
        let view = RaycastView::new(gpu.clone(), &pyramid_intrinsics(k)?[params.model_level])?;
        Ok(Reconstruction { gpu, k: *k, params, volume, tracker, stereo, view, last: None, before_last: None, frames: Vec::new(), timing: false, pyramid_ready: false, textures: None })
    }

    /// Waits for the device after each stage so [`FrameOutcome::ms`] splits the time by stage
    /// (costs a little overlap between them).
    pub fn set_timing(&mut self, on: bool) {
        self.timing = on;
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.k
    }

    pub fn params(&self) -> &ReconstructionParams {
        &self.params
    }

    pub fn volume(&self) -> &Volume {
        &self.volume
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The tracker (its pyramid and normal map are the last frame's).
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// The stereo kernels' buffers (the last frame's depth, weight and colour).
    pub fn stereo(&self) -> &StereoDepth {
        &self.stereo
    }

    /// Every frame given so far, fused or skipped.
    pub fn frames(&self) -> &[FrameOutcome] {
        &self.frames
    }

    /// The poses of the fused frames (camera-to-world), for a TUM trajectory.
    pub fn trajectory(&self) -> Vec<StampedPose> {
        self.frames.iter().filter_map(|f| f.pose.map(|pose| StampedPose { timestamp: f.timestamp, pose })).collect()
    }

    /// The last fused pose.
    pub fn pose(&self) -> Option<Pose> {
        self.last
    }

    /// The trajectory error (ATE, [`crate::fusion::trajectory::ate`]) of the tracked trajectory
    /// against `ground_truth`, poses matched by timestamp within `max_dt` seconds; `None` when no
    /// frame was tracked (the poses were given), there is no ground truth, or fewer than 3 frames
    /// were fused.
    pub fn trajectory_error(&self, ground_truth: &[StampedPose], max_dt: f64) -> Result<Option<Ate>> {
        let trajectory = self.trajectory();
        if !self.frames.iter().any(|f| f.tracking.is_some()) || ground_truth.is_empty() || trajectory.len() < 3 {
            return Ok(None);
        }
        Ok(Some(ate(&trajectory, ground_truth, max_dt)?))
    }

    /// Device memory of the volume, the tracker's pyramid, the stereo buffers and the model maps.
    pub fn device_bytes(&self) -> u64 {
        self.volume.stats().total_bytes() + self.tracker.bytes() + self.stereo.bytes() + 3 * crate::gpu::Shape::map(4, self.k.height, self.k.width).bytes()
    }

    /// A stereo pair in the application's textures (2D, the intrinsics' size, float-sampleable,
    /// RGB in [0, 1]; `engine` on the same device): the network writes disparity and occlusion
    /// into this reconstruction's buffers, the kernels make depth and weights, then the frame is
    /// tracked (unless `pose` is given) and fused. Nothing is read back but small reports.
    pub fn add_stereo_frame(&mut self, engine: &Engine, left: &wgpu::TextureView, right: &wgpu::TextureView, timestamp: f64, pose: Option<Pose>) -> Result<FrameOutcome> {
        self.stereo_frame(engine, left, right, None, timestamp, pose)
    }

    /// [`Reconstruction::add_stereo_frame`], with the left image's colour on the host (RGB in
    /// [0, 1]) for the tracker's photometric term when there is one.
    fn stereo_frame(&mut self, engine: &Engine, left: &wgpu::TextureView, right: &wgpu::TextureView, rgb: Option<&[f32]>, timestamp: f64, pose: Option<Pose>) -> Result<FrameOutcome> {
        if !Arc::ptr_eq(engine.gpu(), &self.gpu) {
            return Err(Error::InvalidArgument("reconstruction: the engine is on another device than the reconstruction".into()));
        }
        let refine = engine.config().refinement;
        if self.params.depth.uses_occlusion() && !refine {
            return Err(Error::InvalidArgument(
                "the model has no refinement and so no occlusion map: turn the occlusion mask and weight off for it".into(),
            ));
        }
        self.tracker.set_intensity(rgb)?;
        let mut ms = StageMs::default();
        let t = Instant::now();
        engine.infer_gpu(left, right, self.k.width, self.k.height, self.stereo.output_buffers(&self.params.depth))?;
        self.wait()?;
        ms.network = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        self.stereo.run_depth(&self.params.depth, self.params.color.then_some(left))?;
        self.stereo_weights()?;
        ms.depth = t.elapsed().as_secs_f64() * 1e3;
        self.process(Depth::Own { color: self.params.color, weight: true }, timestamp, pose, ms)
    }

    /// A stereo pair of host images (the intrinsics' size, RGB in [0, 1]): uploaded into this
    /// reconstruction's textures, then as [`Reconstruction::add_stereo_frame`].
    pub fn add_stereo_pair(&mut self, engine: &Engine, left: &RgbImage, right: &RgbImage, timestamp: f64, pose: Option<Pose>) -> Result<FrameOutcome> {
        let textures = match self.textures.take() {
            Some(t) => t,
            None => PairTextures::new(&self.gpu, self.k.width, self.k.height),
        };
        let written = textures.write(&self.gpu, left, right);
        let out = written.and_then(|()| self.stereo_frame(engine, &textures.left_view, &textures.right_view, Some(&left.data), timestamp, pose));
        self.textures = Some(textures);
        out
    }

    /// Frame `i` of `input`: its files read (the time is [`StageMs::load`]), then as
    /// [`Reconstruction::add_stereo_pair`] (a stereo video; `engine` is needed) or
    /// [`Reconstruction::add_depth_frame`] (an RGB-D sequence).
    pub fn add_input_frame(&mut self, engine: Option<&Engine>, input: &Input, i: usize, pose: Option<Pose>) -> Result<FrameOutcome> {
        let t = Instant::now();
        let frame = input.load(i)?;
        self.add_loaded_frame(engine, input, i, &frame, t.elapsed().as_secs_f64() * 1e3, pose)
    }

    /// Frame `i` of `input`, `frame` its files as read in `load` ms.
    fn add_loaded_frame(&mut self, engine: Option<&Engine>, input: &Input, i: usize, frame: &InputFrame, load: f64, pose: Option<Pose>) -> Result<FrameOutcome> {
        let timestamp = input.timestamp(i);
        let mut out = match frame {
            InputFrame::Stereo { left, right } => {
                let engine = engine.ok_or_else(|| Error::InvalidArgument("reconstruction: a stereo video needs the network (an engine)".into()))?;
                self.add_stereo_pair(engine, left, right, timestamp, pose)?
            }
            InputFrame::Rgbd(f) => {
                let rgb = f.color.as_ref().map(|c| c.data.as_slice());
                self.add_depth_frame(&f.depth.data, rgb, timestamp, pose)?
            }
        };
        out.ms.load = load;
        if let Some(last) = self.frames.last_mut() {
            last.ms.load = load;
        }
        Ok(out)
    }

    /// Reconstructs the frames `frames` of `input` in order, at the poses `poses` says (the
    /// first frame of the reconstruction, not of each call, starts tracking at its pose),
    /// calling `each` with this reconstruction and the frame's outcome after each frame (for
    /// progress, notes, or writing the frame's depth); an error of `each` (of the caller's error
    /// type) stops the run. A frame that fails to track is skipped (its outcome says why) and the
    /// run goes on. The next frame's files are read on a second thread while a frame is
    /// reconstructed (a frame's [`StageMs::load`] overlaps the previous frame's stages).
    pub fn run<E: From<Error>>(
        &mut self,
        engine: Option<&Engine>,
        input: &Input,
        frames: &[usize],
        poses: Poses,
        mut each: impl FnMut(&Reconstruction, &FrameOutcome) -> std::result::Result<(), E>,
    ) -> std::result::Result<(), E> {
        if poses == Poses::Given {
            if let Some(&i) = frames.iter().find(|&&i| input.pose(i).is_none()) {
                return Err(Error::InvalidArgument(format!("{}: frame {i} has no pose to fuse at", input.root().display())).into());
            }
        }
        std::thread::scope(|s| {
            // one frame read ahead; when this loop stops early the receiver is dropped, the
            // reader's next send fails and it ends
            let (tx, rx) = std::sync::mpsc::sync_channel::<(Result<InputFrame>, f64)>(1);
            let reader = s.spawn(move || {
                for &i in frames {
                    let t = Instant::now();
                    let frame = input.load(i);
                    if tx.send((frame, t.elapsed().as_secs_f64() * 1e3)).is_err() {
                        break;
                    }
                }
            });
            for &i in frames {
                let pose = match poses {
                    Poses::Given => input.pose(i),
                    Poses::Track if self.frames.is_empty() => input.pose(i),
                    Poses::Track => None,
                };
                let (frame, load) = match rx.recv() {
                    Ok(m) => m,
                    // the reader sends one message a frame until this loop drops the receiver:
                    // it can only have stopped by panicking, and the panic goes on here
                    Err(_) => std::panic::resume_unwind(reader.join().expect_err("the frame reader sends a message for every frame")),
                };
                let out = self.add_loaded_frame(engine, input, i, &frame?, load, pose)?;
                each(self, &out)?;
            }
            Ok(())
        })
    }

    /// A frame's answer of the network from the host (and RGB in [0, 1], 3 values a pixel): the
    /// same depth and weight kernels, then as [`Reconstruction::add_stereo_frame`].
    pub fn add_disparity_frame(&mut self, maps: NetworkMaps<'_>, rgb: Option<&[f32]>, timestamp: f64, pose: Option<Pose>) -> Result<FrameOutcome> {
        if self.params.depth.uses_occlusion() && maps.occlusion.is_none() {
            return Err(Error::InvalidArgument("reconstruction: the occlusion mask or weight is on but the frame has no occlusion map".into()));
        }
        if self.params.depth.uses_confidence() && maps.confidence.is_none() {
            return Err(Error::InvalidArgument("reconstruction: the confidence mask or weight is on but the frame has no confidence map".into()));
        }
        if self.params.depth.uses_right() && maps.disparity_right.is_none() {
            return Err(Error::InvalidArgument("reconstruction: the left-right check is on but the frame has no right-view disparity".into()));
        }
        self.tracker.set_intensity(rgb)?;
        let mut ms = StageMs::default();
        let t = Instant::now();
        self.stereo.upload(maps)?;
        let color = self.params.color && rgb.is_some();
        if let (true, Some(c)) = (color, rgb) {
            self.stereo.upload_color(c)?;
        }
        self.stereo.run_depth(&self.params.depth, None)?;
        self.stereo_weights()?;
        ms.depth = t.elapsed().as_secs_f64() * 1e3;
        self.process(Depth::Own { color, weight: true }, timestamp, pose, ms)
    }

    /// A depth frame from the host (metres, 0 = none, row-major; RGB in [0, 1] 3 values a
    /// pixel): fused with weight 1 a pixel, tracked unless `pose` is given.
    pub fn add_depth_frame(&mut self, depth: &[f32], rgb: Option<&[f32]>, timestamp: f64, pose: Option<Pose>) -> Result<FrameOutcome> {
        let n = (self.k.width * self.k.height) as usize;
        if depth.len() != n {
            return Err(Error::shape("reconstruction depth frame", format!("{} depth values for a {}x{} frame", depth.len(), self.k.width, self.k.height)));
        }
        self.tracker.set_intensity(rgb)?;
        let mut ms = StageMs::default();
        let t = Instant::now();
        self.gpu.queue.write_buffer(&self.stereo.depth, 0, bytemuck::cast_slice(depth));
        let color = self.params.color && rgb.is_some();
        if let (true, Some(c)) = (color, rgb) {
            self.stereo.upload_color(c)?;
        }
        ms.depth = t.elapsed().as_secs_f64() * 1e3;
        self.process(Depth::Own { color, weight: false }, timestamp, pose, ms)
    }

    /// A depth frame in the application's buffers ([`DeviceFrame`], the intrinsics' size).
    pub fn add_device_frame(&mut self, frame: DeviceFrame, timestamp: f64, pose: Option<Pose>) -> Result<FrameOutcome> {
        self.tracker.set_intensity(None)?;
        self.process(Depth::Device(frame), timestamp, pose, StageMs::default())
    }

    /// The stereo depth's weights; with the view-angle weight first the tracker's pyramid of
    /// the depth (its normal map is the weight's; tracking then reuses it, and its time counts
    /// as the depth stage's).
    fn stereo_weights(&mut self) -> Result<()> {
        if self.params.depth.angle_weight {
            self.tracker.set_frame_device(&self.stereo.depth)?;
            // the tracker's depth is this one where no mask is on
            let d = &self.params.depth;
            self.pyramid_ready = !d.masks();
            self.stereo.run_weight(&self.params.depth, Some(self.tracker.normal_map()))?;
        } else {
            self.stereo.run_weight(&self.params.depth, None)?;
        }
        self.wait()
    }

    fn wait(&self) -> Result<()> {
        if self.timing {
            self.gpu.wait()?;
        }
        Ok(())
    }

    fn process(&mut self, depth: Depth, timestamp: f64, pose: Option<Pose>, mut ms: StageMs) -> Result<FrameOutcome> {
        if let Some(p) = &pose {
            p.validate()?;
        }
        let index = self.frames.len();
        let pyramid_ready = std::mem::take(&mut self.pyramid_ready);
        // a stereo frame is tracked on its depth before the masks
        let stereo = matches!(depth, Depth::Own { weight: true, .. });
        let frame = match depth {
            Depth::Own { color, weight } => DeviceFrame {
                depth: &self.stereo.depth,
                color: color.then_some(&self.stereo.color),
                confidence: weight.then_some(&self.stereo.weight),
            },
            Depth::Device(f) => f,
        };
        let mut tracking = None;
        let fuse_pose = match (pose, self.last) {
            (Some(p), _) => p,
            (None, None) => Pose::IDENTITY,
            (None, Some(last)) => {
                let t = Instant::now();
                let initial = match (self.params.constant_velocity, self.before_last) {
                    (true, Some(b)) => last.compose(&b.inverse().compose(&last)),
                    _ => last,
                };
                if !pyramid_ready {
                    self.tracker.set_frame_device(if stereo { &self.stereo.track_depth } else { frame.depth })?;
                }
                let report = self.tracker.track(&ModelMaps::from_view(&self.view, &last), &initial)?;
                ms.tracking = t.elapsed().as_secs_f64() * 1e3;
                tracking = Some(report);
                if !report.tracked() {
                    let out = FrameOutcome { index, timestamp, pose: None, tracking, fusion: None, ms };
                    self.frames.push(out);
                    return Ok(out);
                }
                report.pose
            }
        };
        let t = Instant::now();
        let report = self.volume.integrate_device(&frame, &self.k, &fuse_pose)?;
        ms.integrate = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        self.volume.raycast_into(&mut self.view, &fuse_pose)?;
        self.wait()?;
        ms.raycast = t.elapsed().as_secs_f64() * 1e3;
        self.tracker.keep_reference()?;
        self.before_last = self.last;
        self.last = Some(fuse_pose);
        let out = FrameOutcome { index, timestamp, pose: Some(fuse_pose), tracking, fusion: Some(report), ms };
        self.frames.push(out);
        Ok(out)
    }

    /// Writes the reconstruction so far to a volume file at `path` (atomically): the volume,
    /// the trajectory, every frame's outcome (table `extra.frames`), the intrinsics and
    /// parameters (`extra.reconstruction`, checked by [`Reconstruction::resume`]) and the
    /// caller's `run` (a description of the run, given back on resume). Blocks for the read
    /// back.
    pub fn save(&self, path: &std::path::Path, run: &str) -> Result<()> {
        let mut extra = VolumeExtra::default();
        extra.text.insert("reconstruction".into(), self.fingerprint());
        extra.text.insert("run".into(), run.to_string());
        extra.tables.insert("frames".into(), (FRAME_COLS, self.frames.iter().flat_map(frame_record).collect()));
        VolumeFile { params: self.params.tsdf, blocks: self.volume.read_blocks()?, trajectory: self.trajectory(), extra }.write(path)
    }

    /// A reconstruction continued from a file [`Reconstruction::save`] wrote, set up with `k`
    /// and `params`, which must be those it was saved with (a file of another reconstruction
    /// is an error naming what differs); and the `run` it was saved with. The next frame given
    /// is tracked against the model raycast from the last fused pose, as it would have been
    /// had the reconstruction gone on: the volume is the saved one bit for bit, so the frames
    /// after it give the same volume, poses and mesh.
    pub fn resume(gpu: Arc<Gpu>, k: &Intrinsics, params: ReconstructionParams, path: &std::path::Path) -> Result<(Reconstruction, String)> {
        let file = VolumeFile::read(path)?;
        let bad = |m: String| Error::Dataset { path: path.to_path_buf(), message: m };
        let mut rec = Reconstruction::new(gpu.clone(), k, params)?;
        let saved = file.extra.text.get("reconstruction").ok_or_else(|| bad("a volume file without a reconstruction's state (fuse --save writes volumes, reconstruct --checkpoint-every checkpoints)".into()))?;
        if *saved != rec.fingerprint() {
            return Err(bad(format!("the checkpoint is of another reconstruction: {}", differences(saved, &rec.fingerprint()))));
        }
        let (cols, table) = file.extra.tables.get("frames").ok_or_else(|| bad("a checkpoint without its frames".into()))?;
        if *cols != FRAME_COLS {
            return Err(bad(format!("a checkpoint's frame table has {FRAME_COLS} columns, this one {cols}")));
        }
        rec.frames = table.chunks_exact(FRAME_COLS).enumerate().map(|(i, r)| frame_from_record(i, r)).collect::<Option<Vec<_>>>().ok_or_else(|| bad("a frame of the checkpoint's table is not one a reconstruction records".into()))?;
        if rec.trajectory() != file.trajectory {
            return Err(bad("the checkpoint's trajectory is not its frames' poses".into()));
        }
        rec.volume = file.volume(gpu, None).map_err(|e| e.context(path.display()))?;
        let mut fused = rec.frames.iter().filter_map(|f| f.pose).rev();
        (rec.last, rec.before_last) = (fused.next(), fused.next());
        if let Some(last) = rec.last {
            rec.volume.raycast_into(&mut rec.view, &last)?;
        }
        Ok((rec, file.extra.text.get("run").cloned().unwrap_or_default()))
    }

    /// What a checkpoint must have been saved with to continue this reconstruction.
    fn fingerprint(&self) -> String {
        format!("intrinsics {:?}, {:?}", self.k, self.params)
    }

    /// The model maps raycast from the last fused pose (on the device; the next frame is tracked
    /// against them), at the resolution of [`ReconstructionParams::model_level`]: bind them, or
    /// read them back ([`RaycastView::read`]). A full-resolution view: [`Reconstruction::raycast`].
    pub fn preview(&self) -> &RaycastView {
        &self.view
    }

    /// A raycast of the model from any pose, read back.
    pub fn raycast(&self, k: &Intrinsics, pose: &Pose) -> Result<RaycastMaps> {
        self.volume.raycast(k, pose)
    }

    /// The mesh of the model so far (read back and meshed on the CPU).
    pub fn mesh(&self, params: &MeshParams) -> Result<Mesh> {
        self.volume.extract_mesh(params)
    }
}

/// A stereo pair's textures on a device, for callers whose images are on the host (the
/// command line): 2D `rgba32float`, written from [`RgbImage`]s.
pub struct PairTextures {
    pub width: u32,
    pub height: u32,
    pub left: wgpu::Texture,
    pub right: wgpu::Texture,
    pub left_view: wgpu::TextureView,
    pub right_view: wgpu::TextureView,
}

impl PairTextures {
    pub fn new(gpu: &Gpu, width: u32, height: u32) -> PairTextures {
        let make = |label| {
            gpu.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            })
        };
        let (left, right) = (make("left image"), make("right image"));
        let (left_view, right_view) = (left.create_view(&Default::default()), right.create_view(&Default::default()));
        PairTextures { width, height, left, right, left_view, right_view }
    }

    /// Uploads both images (each the textures' size).
    pub fn write(&self, gpu: &Gpu, left: &RgbImage, right: &RgbImage) -> Result<()> {
        for (img, tex) in [(left, &self.left), (right, &self.right)] {
            if (img.width as u32, img.height as u32) != (self.width, self.height) {
                return Err(Error::shape("stereo pair textures", format!("a {}x{} image for {}x{} textures", img.width, img.height, self.width, self.height)));
            }
            let rgba: Vec<f32> = img.data.chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], 1.0]).collect();
            gpu.queue.write_texture(
                wgpu::TexelCopyTextureInfo { texture: tex, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
                bytemuck::cast_slice(&rgba),
                wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(16 * self.width), rows_per_image: Some(self.height) },
                tex.size(),
            );
        }
        Ok(())
    }
}

/// What differs between two fingerprints (`Debug` forms of the same types): the first few
/// `name: value` fields that differ, as "saved with X, this one Y".
fn differences(saved: &str, now: &str) -> String {
    let fields = |s: &str| -> Vec<String> { s.split([',', '{', '}', '(', ')']).map(|t| t.trim().to_string()).filter(|t| !t.is_empty()).collect() };
    let (a, b) = (fields(saved), fields(now));
    let diff: Vec<String> = a.iter().zip(&b).filter(|(x, y)| x != y).take(3).map(|(x, y)| format!("saved with {x}, this one {y}")).collect();
    if diff.is_empty() || a.len() != b.len() {
        return format!("saved with {saved}, this one {now}");
    }
    diff.join("; ")
}

/// Columns of a checkpoint's frame table ([`frame_record`]).
const FRAME_COLS: usize = 54;

/// A pose as 12 values (`[R t]` row-major), NaN for none.
fn pose_cols(p: Option<Pose>) -> [f64; 12] {
    match p {
        Some(p) => {
            let m = p.matrix();
            let mut out = [0.0; 12];
            out.copy_from_slice(&[m[0], m[1], m[2]].concat());
            out
        }
        None => [f64::NAN; 12],
    }
}

fn pose_from_cols(c: &[f64]) -> Option<Pose> {
    let r = |o: usize| [c[o], c[o + 1], c[o + 2]];
    let p = Pose { r: [r(0), r(4), r(8)], t: [c[3], c[7], c[11]] };
    p.validate().ok().map(|()| p)
}

/// A frame's outcome as a checkpoint's row of [`FRAME_COLS`] values: timestamp; fused (0/1)
/// and its pose (12); tracked (0/1), the tracking's pose (12), failure (kind 0-4 and 4
/// values), inliers, valid, rmse, iterations; fused (0/1) and the volume's report (8 counts);
/// the stage times (6 ms) and the device stage times (3 ms, NaN for none). Counts are exact
/// in f64.
fn frame_record(f: &FrameOutcome) -> Vec<f64> {
    let mut r = vec![f.timestamp, f.pose.is_some() as u8 as f64];
    r.extend(pose_cols(f.pose));
    r.push(f.tracking.is_some() as u8 as f64);
    let t = f.tracking;
    r.extend(pose_cols(t.map(|t| t.pose)));
    let fail: [f64; 5] = match t.and_then(|t| t.failure) {
        None => [0.0; 5],
        Some(TrackFailure::TooFewInliers { level, inliers, needed, valid }) => [1.0, level as f64, inliers as f64, needed as f64, valid as f64],
        Some(TrackFailure::Degenerate { level, inliers }) => [2.0, level as f64, inliers as f64, 0.0, 0.0],
        Some(TrackFailure::NonFinite { level }) => [3.0, level as f64, 0.0, 0.0, 0.0],
        Some(TrackFailure::TooFar { translation_m, rotation_deg }) => [4.0, translation_m, rotation_deg, 0.0, 0.0],
    };
    r.extend(fail);
    r.extend(t.map_or([0.0; 4], |t| [t.inliers as f64, t.valid as f64, t.rmse, t.iterations as f64]));
    r.push(f.fusion.is_some() as u8 as f64);
    let u = f.fusion.unwrap_or_default();
    r.extend([u.touched, u.allocated, u.refused, u.active, u.voxels_updated, u.out_of_range_pixels, u.overflow, u.blocks].map(|v| v as f64));
    let m = &f.ms;
    r.extend([m.load, m.network, m.depth, m.tracking, m.integrate, m.raycast]);
    r.extend(u.stage_ms.unwrap_or([f64::NAN; 3]));
    debug_assert_eq!(r.len(), FRAME_COLS);
    r
}

/// The frame outcome of a checkpoint's row `r` (frame `index`), `None` when the row is not one
/// [`frame_record`] writes.
fn frame_from_record(index: usize, r: &[f64]) -> Option<FrameOutcome> {
    let flag = |v: f64| match v {
        0.0 => Some(false),
        1.0 => Some(true),
        _ => None,
    };
    let count = |v: f64| (v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 4.3e9).then_some(v as usize);
    let pose = if flag(r[1])? { Some(pose_from_cols(&r[2..14])?) } else { None };
    let tracking = if flag(r[14])? {
        let c = |i: usize| count(r[i]);
        let failure = match r[27] {
            0.0 => None,
            1.0 => Some(TrackFailure::TooFewInliers { level: c(28)?, inliers: c(29)? as u32, needed: c(30)? as u32, valid: c(31)? as u32 }),
            2.0 => Some(TrackFailure::Degenerate { level: c(28)?, inliers: c(29)? as u32 }),
            3.0 => Some(TrackFailure::NonFinite { level: c(28)? }),
            4.0 => Some(TrackFailure::TooFar { translation_m: r[28], rotation_deg: r[29] }),
            _ => return None,
        };
        Some(TrackReport { pose: pose_from_cols(&r[15..27])?, failure, inliers: c(32)? as u32, valid: c(33)? as u32, rmse: r[34], iterations: c(35)? as u32 })
    } else {
        None
    };
    let fusion = if flag(r[36])? {
        let c: Vec<usize> = r[37..45].iter().map(|&v| count(v)).collect::<Option<_>>()?;
        let stage = &r[51..54];
        let stage_ms = (!stage.iter().any(|v| v.is_nan())).then(|| [stage[0], stage[1], stage[2]]);
        Some(FrameReport { touched: c[0], allocated: c[1], refused: c[2], active: c[3], voxels_updated: c[4], out_of_range_pixels: c[5], overflow: c[6], blocks: c[7], stage_ms })
    } else {
        None
    };
    let m = &r[45..51];
    let ms = StageMs { load: m[0], network: m[1], depth: m[2], tracking: m[3], integrate: m[4], raycast: m[5] };
    (r[0].is_finite() && pose.is_some() == fusion.is_some()).then_some(FrameOutcome { index, timestamp: r[0], pose, tracking, fusion, ms })
}
