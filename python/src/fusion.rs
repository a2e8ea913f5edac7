//! `drnet_wgpu.Volume` (the GPU TSDF volume), `Reconstruction` (stereo or depth frames, tracked
//! or posed, into a volume), the sequence readers and the PLY reader and writer.

use std::path::PathBuf;
use std::sync::Mutex;

use drnet_wgpu::fusion::input::Input;
use drnet_wgpu::fusion::reconstruction::{FrameOutcome, Poses};
use drnet_wgpu::fusion::{DepthFrame, MeshParams, RaycastMaps};
use drnet_wgpu::fusion::rgbd::{RgbdOptions, RgbdSequence};
use drnet_wgpu::fusion::sequence::{StereoCamera, StereoOptions, StereoSequence};
use drnet_wgpu::fusion::{FrameReport, Intrinsics, Pose, Reconstruction, ReconstructionParams, TsdfParams, Volume};
use drnet_wgpu::io::{self, PlyFormat};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array2, image, image_array, k_matrix, map, mesh_dict, mesh_from, pixels, pose, pose_array, pose_stack};
use crate::engine::PyEngine;
use crate::errors::{device, value_error};
use crate::Raise;

/// The volume's parameters from the constructors' keywords (defaults: the command line's).
fn tsdf(voxel: f32, truncation: Option<f32>, blocks: u32, depth_min: f32, depth_max: f32, weight_cap: f32) -> PyResult<TsdfParams> {
    let p = TsdfParams { voxel_size: voxel, truncation: truncation.unwrap_or(4.0 * voxel), depth_min, depth_max, weight_cap, block_budget: blocks };
    p.validate().map_err(|e| value_error(e.to_string()))?;
    Ok(p)
}

/// A frame's report as a dict, and its warning through Python's `warnings` when it was not
/// fused whole.
fn report<'py>(py: Python<'py>, r: &FrameReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("touched", r.touched)?;
    d.set_item("allocated", r.allocated)?;
    d.set_item("refused", r.refused)?;
    d.set_item("active", r.active)?;
    d.set_item("voxels_updated", r.voxels_updated)?;
    d.set_item("out_of_range_pixels", r.out_of_range_pixels)?;
    d.set_item("overflow", r.overflow)?;
    d.set_item("blocks", r.blocks)?;
    if let Some(w) = r.warning() {
        let msg = std::ffi::CString::new(format!("frame not fused whole: {w}")).unwrap_or_default();
        PyErr::warn(py, &py.get_type::<pyo3::exceptions::PyRuntimeWarning>(), &msg, 1)?;
    }
    Ok(d)
}

fn maps_dict<'py>(py: Python<'py>, m: RaycastMaps) -> PyResult<Bound<'py, PyDict>> {
    let (h, w) = (m.height, m.width);
    let d = PyDict::new(py);
    d.set_item("depth", array2(py, m.depth, h, w)?)?;
    d.set_item("vertices", pixels(py, &m.vertices, h, w)?)?;
    d.set_item("normals", pixels(py, &m.normals, h, w)?)?;
    d.set_item("colors", pixels(py, &m.colors, h, w)?)?;
    Ok(d)
}

/// Colour registered to an `h x w` frame, RGB in [0, 1] (any image input `infer` takes).
fn color_of(obj: Option<&Bound<'_, PyAny>>, (h, w): (usize, usize)) -> PyResult<Option<Vec<f32>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(None) };
    let img = image(obj, "color")?;
    if (img.height, img.width) != (h, w) {
        return Err(value_error(format!("color: {} x {} pixels, but the frame is {h} x {w}", img.height, img.width)));
    }
    Ok(Some(img.data))
}

fn mesh_params(min_weight: f32) -> PyResult<MeshParams> {
    if !(min_weight.is_finite() && min_weight >= 0.0) {
        return Err(value_error(format!("min_weight {min_weight}: need a weight >= 0")));
    }
    Ok(MeshParams { min_weight })
}

/// A sparse TSDF volume on the GPU (8^3-voxel blocks through a GPU hash table): depth frames
/// with poses in, raycast maps and a mesh out.
///
/// Volume(voxel=0.01, truncation=None, blocks=65536, depth_min=0.1, depth_max=4.0,
///        weight_cap=64.0, adapter=None)
///
/// voxel, truncation (default 4 voxels), depth_min, depth_max: metres; blocks: the most blocks
/// the volume holds (its memory, allocated at creation); the defaults are `drnet-wgpu fuse`'s.
/// Raises ValueError for bad parameters, OutOfDeviceMemory when the budget does not fit.
#[pyclass(name = "Volume", module = "drnet_wgpu", frozen, subclass)]
pub struct PyVolume {
    volume: Mutex<Volume>,
    /// The size of the last frame integrated (the default of `raycast`).
    last_shape: Mutex<Option<(usize, usize)>>,
}

impl PyVolume {
    fn lock(&self) -> std::sync::MutexGuard<'_, Volume> {
        self.volume.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl PyVolume {
    #[new]
    #[pyo3(signature = (voxel=0.01, truncation=None, blocks=65536, depth_min=0.1, depth_max=4.0, weight_cap=64.0, adapter=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(py: Python<'_>, voxel: f32, truncation: Option<f32>, blocks: u32, depth_min: f32, depth_max: f32, weight_cap: f32, adapter: Option<String>) -> PyResult<PyVolume> {
        let params = tsdf(voxel, truncation, blocks, depth_min, depth_max, weight_cap)?;
        let volume = py.detach(|| Volume::new(device(adapter.as_deref())?, params)).py()?;
        Ok(PyVolume { volume: Mutex::new(volume), last_shape: Mutex::new(None) })
    }

    /// integrate(depth, intrinsics, pose, color=None, weight=None) -> dict
    ///
    /// Fuses one depth frame. depth: H x W float32 / float64 metres along the camera's z (0 or
    /// outside [depth_min, depth_max]: not fused); intrinsics: 3 x 3 K, (fx, fy, cx, cy) or an
    /// Open3D PinholeCameraIntrinsic, in pixels of the depth image; pose: 4 x 4 camera-to-world
    /// (OpenCV camera axes: x right, y down, z forward); color: H x W x 3 registered to the depth
    /// (uint8 or float in [0, 1]); weight: H x W per-pixel update weight (<= 0: not fused).
    /// Returns the frame's report (blocks touched, allocated, refused, ...); a frame not fused
    /// whole (the block budget full) also warns (RuntimeWarning). ValueError for a wrong shape,
    /// dtype or a non-finite or non-rigid pose.
    #[pyo3(signature = (depth, intrinsics, pose, color=None, weight=None))]
    fn integrate<'py>(
        &self,
        py: Python<'py>,
        depth: &Bound<'py, PyAny>,
        intrinsics: &Bound<'py, PyAny>,
        pose: &Bound<'py, PyAny>,
        color: Option<&Bound<'py, PyAny>>,
        weight: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (d, hw) = map(depth, "depth", None)?;
        let k = crate::convert::intrinsics(intrinsics, hw)?;
        let p = crate::convert::pose(pose, "pose")?;
        let c = color_of(color, hw)?;
        let wgt = match weight.filter(|w| !w.is_none()) {
            Some(w) => Some(map(w, "weight", Some(hw))?.0),
            None => None,
        };
        let r = py
            .detach(|| {
                let frame = DepthFrame { depth: &d, color: c.as_deref().map(bytemuck_rgb), confidence: wgt.as_deref() };
                self.lock().integrate(&frame, &k, &p)
            })
            .py()?;
        *self.last_shape.lock().unwrap_or_else(|e| e.into_inner()) = Some(hw);
        report(py, &r)
    }

    /// raycast(intrinsics, pose, shape=None) -> dict
    ///
    /// Renders the volume from pose (4 x 4 camera-to-world) with intrinsics (as integrate's) at
    /// shape (H, W), by default the last frame's. Returns H x W "depth" (metres, 0 where no
    /// surface is hit) and H x W x 3 "vertices" (world), "normals" (world) and "colors" (RGB in
    /// [0, 1]), NaN where no surface is hit.
    #[pyo3(signature = (intrinsics, pose, shape=None))]
    fn raycast<'py>(&self, py: Python<'py>, intrinsics: &Bound<'py, PyAny>, pose: &Bound<'py, PyAny>, shape: Option<(usize, usize)>) -> PyResult<Bound<'py, PyDict>> {
        let hw = match shape.or(*self.last_shape.lock().unwrap_or_else(|e| e.into_inner())) {
            Some(s) => s,
            None => return Err(value_error("raycast: give shape=(H, W): no frame was integrated yet")),
        };
        let k = crate::convert::intrinsics(intrinsics, hw)?;
        let p = crate::convert::pose(pose, "pose")?;
        let m = py.detach(|| self.lock().raycast(&k, &p)).py()?;
        maps_dict(py, m)
    }

    /// extract_mesh(min_weight=0.0) -> dict
    ///
    /// The zero crossing of the volume by marching cubes (shared vertices): "vertices" (N x 3
    /// float32, metres, world), "triangles" (M x 3 uint32, counter-clockwise seen from
    /// outside), "normals" (N x 3 float32, unit) and "colors" (N x 3 uint8). Voxels of a weight
    /// under min_weight are not meshed. The same mesh `drnet-wgpu fuse` writes.
    #[pyo3(signature = (min_weight=0.0))]
    fn extract_mesh<'py>(&self, py: Python<'py>, min_weight: f32) -> PyResult<Bound<'py, PyDict>> {
        let params = mesh_params(min_weight)?;
        let m = py.detach(|| self.lock().extract_mesh(&params)).py()?;
        mesh_dict(py, &m)
    }

    /// stats() -> dict: blocks allocated and the budget, device memory (bytes) of the voxels,
    /// the tables and the frame buffers.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.lock().stats();
        let d = PyDict::new(py);
        d.set_item("blocks", s.blocks)?;
        d.set_item("block_budget", s.block_budget)?;
        d.set_item("voxel_bytes", s.voxel_bytes)?;
        d.set_item("table_bytes", s.table_bytes)?;
        d.set_item("frame_bytes", s.frame_bytes)?;
        d.set_item("total_bytes", s.total_bytes())?;
        Ok(d)
    }

    /// The parameters: voxel, truncation, depth_min, depth_max, weight_cap, blocks.
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = *self.lock().params();
        let d = PyDict::new(py);
        d.set_item("voxel", p.voxel_size)?;
        d.set_item("truncation", p.truncation)?;
        d.set_item("depth_min", p.depth_min)?;
        d.set_item("depth_max", p.depth_max)?;
        d.set_item("weight_cap", p.weight_cap)?;
        d.set_item("blocks", p.block_budget)?;
        Ok(d)
    }
}

/// RGB triples of a flat RGB slice.
fn bytemuck_rgb(c: &[f32]) -> &[[f32; 3]] {
    bytemuck::cast_slice(c)
}

/// A TUM RGB-D folder (rgb.txt, depth.txt, 16-bit depth PNGs, camera.txt, groundtruth.txt), as
/// `drnet-wgpu fuse` reads it: `len(seq)` frames; `seq[i]` a dict of "depth" (H x W float32
/// metres), "color" (H x W x 3 float32, when the folder has colour), "pose" (4 x 4
/// camera-to-world, or None) and "timestamp"; `seq.intrinsics` the 3 x 3 K, `seq.shape` (H, W).
///
/// RgbdSequence(folder, require_poses=True)
#[pyclass(name = "RgbdSequence", module = "drnet_wgpu", frozen)]
pub struct PyRgbdSequence {
    seq: RgbdSequence,
}

/// A Python index (negative from the end) into a sequence of `n` frames, or IndexError.
fn frame_index(i: isize, n: usize) -> PyResult<usize> {
    let n = n as isize;
    let j = if i < 0 { i + n } else { i };
    if !(0..n).contains(&j) {
        return Err(pyo3::exceptions::PyIndexError::new_err(format!("frame {i} of a {n}-frame sequence")));
    }
    Ok(j as usize)
}

#[pymethods]
impl PyRgbdSequence {
    #[new]
    #[pyo3(signature = (folder, require_poses=true))]
    fn new(py: Python<'_>, folder: PathBuf, require_poses: bool) -> PyResult<PyRgbdSequence> {
        let seq = py.detach(|| RgbdSequence::open(&folder, &RgbdOptions { require_poses, ..Default::default() })).py()?;
        Ok(PyRgbdSequence { seq })
    }

    fn __len__(&self) -> usize {
        self.seq.len()
    }

    fn __getitem__<'py>(&self, py: Python<'py>, i: isize) -> PyResult<Bound<'py, PyDict>> {
        let j = frame_index(i, self.seq.len())?;
        let f = py.detach(|| self.seq.frame(j)).py()?;
        let d = PyDict::new(py);
        d.set_item("depth", array2(py, f.depth.data, f.depth.height, f.depth.width)?)?;
        if let Some(c) = &f.color {
            d.set_item("color", image_array(py, c)?)?;
        }
        d.set_item("pose", f.pose.map(|p| pose_array(py, &p)))?;
        d.set_item("timestamp", f.timestamp)?;
        Ok(d)
    }

    #[getter]
    fn intrinsics<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        k_matrix(py, &self.seq.camera.intrinsics)
    }

    #[getter]
    fn shape(&self) -> (u32, u32) {
        let k = &self.seq.camera.intrinsics;
        (k.height, k.width)
    }
}

/// A stereo video folder (left/, right/, camera.txt or calib.txt, optionally poses.txt), as
/// `drnet-wgpu reconstruct` reads it: `seq[i]` a dict of "left", "right" (H x W x 3 float32),
/// "name", "timestamp", "pose" (4 x 4 or None); `seq.intrinsics`, `seq.shape`, `seq.baseline`
/// (m), `seq.doffs` (px).
///
/// StereoSequence(folder)
#[pyclass(name = "StereoSequence", module = "drnet_wgpu", frozen)]
pub struct PyStereoSequence {
    seq: StereoSequence,
}

#[pymethods]
impl PyStereoSequence {
    #[new]
    fn new(py: Python<'_>, folder: PathBuf) -> PyResult<PyStereoSequence> {
        let seq = py.detach(|| StereoSequence::open(&folder, &StereoOptions::default())).py()?;
        Ok(PyStereoSequence { seq })
    }

    fn __len__(&self) -> usize {
        self.seq.len()
    }

    fn __getitem__<'py>(&self, py: Python<'py>, i: isize) -> PyResult<Bound<'py, PyDict>> {
        let j = frame_index(i, self.seq.len())?;
        let (l, r) = py.detach(|| self.seq.load(j)).py()?;
        let f = &self.seq.frames[j];
        let d = PyDict::new(py);
        d.set_item("left", image_array(py, &l)?)?;
        d.set_item("right", image_array(py, &r)?)?;
        d.set_item("name", &f.name)?;
        d.set_item("timestamp", f.timestamp)?;
        d.set_item("pose", f.pose.map(|p| pose_array(py, &p)))?;
        Ok(d)
    }

    #[getter]
    fn intrinsics<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        k_matrix(py, &self.seq.camera.intrinsics)
    }

    #[getter]
    fn shape(&self) -> (u32, u32) {
        let k = &self.seq.camera.intrinsics;
        (k.height, k.width)
    }

    #[getter]
    fn baseline(&self) -> f64 {
        self.seq.camera.baseline
    }

    #[getter]
    fn doffs(&self) -> f64 {
        self.seq.camera.doffs
    }
}

/// The library's reconstruction (`drnet-wgpu reconstruct`'s pipeline): per frame the network's
/// disparity and occlusion (stereo frames) or a depth map become depth and weights on the GPU,
/// the camera is tracked by ICP against the model unless a pose is given, and the frame is
/// fused. A frame that fails to track is reported and skipped.
///
/// Reconstruction(intrinsics, shape, baseline=None, engine=None, voxel=0.01, truncation=None,
///                blocks=65536, depth_min=0.1, depth_max=4.0, weight_cap=64.0, doffs=0.0,
///                max_disparity=None, occlusion_threshold=0.5, occlusion_mask=True,
///                occlusion_weight=True, angle_weight=True, color=True,
///                constant_velocity=False, model_level=1)
///
/// shape: (H, W) of the frames; baseline (m) and engine (an Engine at a fixed scale, on the
/// device the reconstruction uses: its adapter) for stereo frames; max_disparity defaults to
/// 95 % of the model's maxdisp over its scale, as the command line's; model_level is the tracking
/// pyramid level whose resolution the model is raycast at for the next frame to track against (0
/// the frame's, 1 half of it, 2 a quarter).
#[pyclass(name = "Reconstruction", module = "drnet_wgpu", frozen)]
pub struct PyReconstruction {
    /// Locked only without the GIL (inside `py.detach`), so a thread waiting for it never
    /// holds the GIL the thread holding it needs back.
    rec: Mutex<Reconstruction>,
    engine: Option<Py<PyEngine>>,
    k: Intrinsics,
}

impl PyReconstruction {
    /// `f` on the reconstruction, the GIL released.
    fn with<T: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut Reconstruction) -> drnet_wgpu::Result<T> + Send) -> PyResult<T> {
        py.detach(|| f(&mut self.rec.lock().unwrap_or_else(|e| e.into_inner()))).py()
    }
}

/// Why a folder run stopped: the library's error, or the progress callback's (or Ctrl-C).
enum RunError {
    Lib(drnet_wgpu::Error),
    Py(PyErr),
}

impl From<drnet_wgpu::Error> for RunError {
    fn from(e: drnet_wgpu::Error) -> RunError {
        RunError::Lib(e)
    }
}

fn outcome<'py>(py: Python<'py>, o: &FrameOutcome) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("index", o.index)?;
    d.set_item("timestamp", o.timestamp)?;
    d.set_item("fused", o.fused())?;
    d.set_item("pose", o.pose.map(|p| pose_array(py, &p)))?;
    d.set_item("failure", o.failure().map(|f| f.to_string()))?;
    if let Some(t) = &o.tracking {
        d.set_item("tracking", [("inliers", t.inliers as f64), ("valid", t.valid as f64), ("rmse", t.rmse), ("iterations", t.iterations as f64)].into_py_dict_f(py)?)?;
    }
    if let Some(f) = &o.fusion {
        d.set_item("fusion", report(py, f)?)?;
    }
    let ms = &o.ms;
    let stages = [("load", ms.load), ("network", ms.network), ("depth", ms.depth), ("tracking", ms.tracking), ("integrate", ms.integrate), ("raycast", ms.raycast)];
    d.set_item("ms", stages.into_py_dict_f(py)?)?;
    Ok(d)
}

trait IntoDictF {
    fn into_py_dict_f<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>>;
}

impl<const N: usize> IntoDictF for [(&str, f64); N] {
    fn into_py_dict_f<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in self {
            d.set_item(k, v)?;
        }
        Ok(d)
    }
}

/// A frame's timestamp, checked: finite seconds (`None`: the frame's number, filled in later).
fn check_timestamp(ts: Option<f64>) -> PyResult<Option<f64>> {
    match ts {
        Some(t) if !t.is_finite() => Err(value_error(format!("timestamp {t}: give a finite number of seconds"))),
        t => Ok(t),
    }
}

fn optional_pose(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Pose>> {
    obj.filter(|o| !o.is_none()).map(|o| pose(o, "pose")).transpose()
}

#[pymethods]
impl PyReconstruction {
    #[new]
    #[pyo3(signature = (intrinsics, shape, baseline=None, engine=None, voxel=0.01, truncation=None, blocks=65536, depth_min=0.1, depth_max=4.0,
                        weight_cap=64.0, doffs=0.0, max_disparity=None, occlusion_threshold=0.5, occlusion_mask=true, occlusion_weight=true,
                        angle_weight=true, confidence_threshold=None, confidence_mask=true, confidence_weight=true, lr_check=None, color=true,
                        constant_velocity=false, model_level=1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        intrinsics: &Bound<'_, PyAny>,
        shape: (usize, usize),
        baseline: Option<f64>,
        engine: Option<Py<PyEngine>>,
        voxel: f32,
        truncation: Option<f32>,
        blocks: u32,
        depth_min: f32,
        depth_max: f32,
        weight_cap: f32,
        doffs: f64,
        max_disparity: Option<f32>,
        occlusion_threshold: f32,
        occlusion_mask: bool,
        occlusion_weight: bool,
        angle_weight: bool,
        confidence_threshold: Option<f32>,
        confidence_mask: bool,
        confidence_weight: bool,
        lr_check: Option<f32>,
        color: bool,
        constant_velocity: bool,
        model_level: usize,
    ) -> PyResult<PyReconstruction> {
        let k = crate::convert::intrinsics(intrinsics, shape)?;
        let t = tsdf(voxel, truncation, blocks, depth_min, depth_max, weight_cap)?;
        if !(0.0..=1.0).contains(&occlusion_threshold) {
            return Err(value_error(format!("occlusion_threshold {occlusion_threshold}: need a probability in [0, 1]")));
        }
        if let Some(c) = confidence_threshold.filter(|c| !(0.0..=1.0).contains(c)) {
            return Err(value_error(format!("confidence_threshold {c}: need a confidence in [0, 1]")));
        }
        let (mut params, gpu) = match &engine {
            Some(e) => {
                let e = e.get().engine();
                if e.auto_scale() {
                    return Err(value_error("engine: a reconstruction runs the network at one scale: give an Engine at a fixed scale (Engine(scale=1.0))"));
                }
                let Some(baseline) = baseline else { return Err(value_error("a stereo reconstruction (engine given) needs the baseline (m)")) };
                // the paper's system fitted to the network, then the keywords that change it
                let mut p = ReconstructionParams::for_stereo(t, e, &StereoCamera { intrinsics: k, baseline, doffs });
                let d = &mut p.depth;
                d.max_disparity = max_disparity.unwrap_or(d.max_disparity);
                d.occlusion_mask = d.occlusion_mask.filter(|_| occlusion_mask).map(|_| occlusion_threshold);
                d.occlusion_weight &= occlusion_weight;
                d.angle_weight = angle_weight;
                d.confidence_mask = d.confidence_mask.filter(|_| confidence_mask).map(|t| confidence_threshold.unwrap_or(t));
                d.confidence_weight &= confidence_weight;
                d.lr_check = lr_check;
                d.validate().map_err(|e| value_error(e.to_string()))?;
                (p, e.gpu().clone())
            }
            None => (ReconstructionParams::for_rgbd(t), py.detach(|| device(None)).py()?),
        };
        params.color = color;
        params.constant_velocity = constant_velocity;
        params.model_level = model_level;
        let rec = py
            .detach(|| -> drnet_wgpu::Result<_> {
                let mut rec = Reconstruction::new(gpu, &k, params)?;
                rec.set_timing(true);
                Ok(rec)
            })
            .py()?;
        Ok(PyReconstruction { rec: Mutex::new(rec), engine, k })
    }

    /// add_stereo_frame(left, right, timestamp=None, pose=None) -> dict
    ///
    /// A rectified stereo pair (images as Engine.infer takes them, the reconstruction's shape)
    /// through the network, then tracked (unless pose, 4 x 4 camera-to-world, is given; the
    /// first frame defines the world, at pose or the identity) and fused. Returns what the
    /// frame did: "fused", "pose", "failure" (why it was skipped), "tracking", "fusion", "ms".
    #[pyo3(signature = (left, right, timestamp=None, pose=None))]
    fn add_stereo_frame<'py>(&self, py: Python<'py>, left: &Bound<'py, PyAny>, right: &Bound<'py, PyAny>, timestamp: Option<f64>, pose: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyDict>> {
        let (l, r) = (image(left, "left")?, image(right, "right")?);
        let p = optional_pose(pose)?;
        let ts = check_timestamp(timestamp)?;
        let k = self.k;
        let Some(engine) = self.engine.as_ref() else {
            return Err(value_error("add_stereo_frame: this reconstruction has no engine (give engine= and baseline=)"));
        };
        for (what, img) in [("left", &l), ("right", &r)] {
            if (img.height, img.width) != (k.height as usize, k.width as usize) {
                return Err(value_error(format!("{what}: {} x {} pixels, but the reconstruction's frames are {} x {}", img.height, img.width, k.height, k.width)));
            }
        }
        let engine = engine.get().engine();
        let o = self.with(py, |rec| {
            let ts = ts.unwrap_or(rec.frames().len() as f64);
            rec.add_stereo_pair(engine, &l, &r, ts, p)
        })?;
        outcome(py, &o)
    }

    /// run(folder, rgbd=False, use_poses=False, frames=None, progress=None) -> list of dicts
    ///
    /// The frames of a folder through the library's driver, as `drnet-wgpu reconstruct` runs
    /// them: a stereo video (this reconstruction's engine makes the depth) or, with rgbd, a TUM
    /// RGB-D folder, of this reconstruction's camera. use_poses fuses at the folder's poses;
    /// else every frame is tracked, the first starting at the folder's pose where it has one.
    /// frames: the indices to run (default all); progress: called with each frame's dict.
    /// Returns the frames' dicts (as add_stereo_frame's).
    #[pyo3(signature = (folder, rgbd=false, use_poses=false, frames=None, progress=None))]
    fn run<'py>(&self, py: Python<'py>, folder: PathBuf, rgbd: bool, use_poses: bool, frames: Option<Vec<usize>>, progress: Option<Py<PyAny>>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let input = py
            .detach(|| if rgbd { Input::rgbd(&folder, &RgbdOptions { require_poses: use_poses, ..Default::default() }) } else { Input::stereo(&folder, None, None) })
            .py()?;
        if input.intrinsics() != self.k {
            return Err(value_error(format!("{}: the folder's camera {:?} is not this reconstruction's {:?}", folder.display(), input.intrinsics(), self.k)));
        }
        let engine = match (&self.engine, rgbd) {
            (Some(e), false) => Some(e.get().engine()),
            (None, false) => return Err(value_error("run: a stereo video needs a reconstruction with an engine (or rgbd=True)")),
            (_, true) => None,
        };
        let frames = frames.unwrap_or_else(|| (0..input.len()).collect());
        if let Some(i) = frames.iter().find(|&&i| i >= input.len()) {
            return Err(value_error(format!("frame {i} of a {}-frame folder", input.len())));
        }
        let poses = if use_poses { Poses::Given } else { Poses::Track };
        let mut done = Vec::new();
        py.detach(|| {
            let mut rec = self.rec.lock().unwrap_or_else(|e| e.into_inner());
            rec.run(engine, &input, &frames, poses, |_, o| -> Result<(), RunError> {
                done.push(*o);
                Python::attach(|py| {
                    if let Some(cb) = &progress {
                        cb.call1(py, (outcome(py, o)?,))?;
                    }
                    py.check_signals()
                })
                .map_err(RunError::Py)
            })
        })
        .map_err(|e| match e {
            RunError::Lib(e) => crate::errors::to_py(e),
            RunError::Py(e) => e,
        })?;
        done.iter().map(|o| outcome(py, o)).collect()
    }

    /// add_depth_frame(depth, color=None, timestamp=None, pose=None) -> dict
    ///
    /// A depth frame (H x W metres; color H x W x 3), tracked unless pose is given, fused with
    /// weight 1 a pixel. Returns what the frame did, as add_stereo_frame.
    #[pyo3(signature = (depth, color=None, timestamp=None, pose=None))]
    fn add_depth_frame<'py>(&self, py: Python<'py>, depth: &Bound<'py, PyAny>, color: Option<&Bound<'py, PyAny>>, timestamp: Option<f64>, pose: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyDict>> {
        let hw = (self.k.height as usize, self.k.width as usize);
        let (d, _) = map(depth, "depth", Some(hw))?;
        let c = color_of(color, hw)?;
        let p = optional_pose(pose)?;
        let ts = check_timestamp(timestamp)?;
        let o = self.with(py, |rec| {
            let ts = ts.unwrap_or(rec.frames().len() as f64);
            rec.add_depth_frame(&d, c.as_deref(), ts, p)
        })?;
        outcome(py, &o)
    }

    /// trajectory() -> (timestamps, poses): the fused frames' timestamps (N float64) and
    /// camera-to-world poses (N x 4 x 4 float64).
    fn trajectory<'py>(&self, py: Python<'py>) -> PyResult<(Vec<f64>, Bound<'py, PyAny>)> {
        let t = self.with(py, |rec| Ok(rec.trajectory()))?;
        let poses: Vec<Pose> = t.iter().map(|s| s.pose).collect();
        Ok((t.iter().map(|s| s.timestamp).collect(), pose_stack(py, &poses)))
    }

    /// frames() -> list of dicts: what every frame given did, fused or skipped.
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let frames = self.with(py, |rec| Ok(rec.frames().to_vec()))?;
        frames.iter().map(|o| outcome(py, o)).collect()
    }

    /// extract_mesh(min_weight=0.0) -> dict: the model's mesh, as Volume.extract_mesh.
    #[pyo3(signature = (min_weight=0.0))]
    fn extract_mesh<'py>(&self, py: Python<'py>, min_weight: f32) -> PyResult<Bound<'py, PyDict>> {
        let params = mesh_params(min_weight)?;
        let m = self.with(py, |rec| rec.mesh(&params))?;
        mesh_dict(py, &m)
    }

    /// raycast(pose=None) -> dict: the model rendered from pose (default: the last fused one),
    /// as Volume.raycast.
    #[pyo3(signature = (pose=None))]
    fn raycast<'py>(&self, py: Python<'py>, pose: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyDict>> {
        let p = optional_pose(pose)?;
        let k = self.k;
        let m = self.with(py, |rec| {
            let p = p.or(rec.pose()).ok_or_else(|| drnet_wgpu::Error::InvalidArgument("raycast: no frame was fused yet: give a pose".into()))?;
            rec.raycast(&k, &p)
        })?;
        maps_dict(py, m)
    }
}

/// read_ply(path) -> dict: a PLY mesh or point cloud (ASCII or binary) as extract_mesh's dict.
#[pyfunction]
pub fn read_ply<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let m = py.detach(|| io::ply::read_ply(&path)).py()?;
    mesh_dict(py, &m)
}

/// write_ply(path, mesh, binary=True): writes a mesh dict (vertices, triangles, optional
/// normals and colors) as `drnet-wgpu fuse` writes mesh.ply (atomically).
#[pyfunction]
#[pyo3(signature = (path, mesh, binary=true))]
pub fn write_ply(py: Python<'_>, path: PathBuf, mesh: &Bound<'_, PyAny>, binary: bool) -> PyResult<()> {
    let m = mesh_from(mesh)?;
    let format = if binary { PlyFormat::BinaryLittleEndian } else { PlyFormat::Ascii };
    py.detach(|| io::ply::write_mesh_ply(&path, &m, format)).py()
}
