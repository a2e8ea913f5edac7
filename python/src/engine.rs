//! `drnet_wgpu.Engine`: the network on a device, numpy pairs in, disparity, occlusion and
//! depth out.

use drnet_wgpu::io::{disparity_to_depth, Camera, FloatMap};
use drnet_wgpu::ops::median::MedianFilter;
use drnet_wgpu::{Engine, InferOptions, Output, Regression, RgbImage, Winograd};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::convert::{array2, image};
use crate::errors::{device, value_error};
use crate::Raise;

/// The default weights (`weights/drnet-default.safetensors`), built into the module so an
/// installed package needs no file beside it.
static DEFAULT_WEIGHTS: &[u8] = include_bytes!("../../weights/drnet-default.safetensors");

/// StereoDRNet on one device: disparity, occlusion and depth of rectified stereo pairs.
///
/// Engine(weights=None, adapter=None, scale="auto", mode_window=None, subpixel=False,
///        median=None, max_memory=None, winograd=None)
///
/// weights: a safetensors weight file (weights-tools/export.py writes one); None: the default
///     weights, built into the module. adapter: "auto" (the best GPU, else a CPU adapter),
///     "cpu", "vulkan", "metal", "dx12", "gl" or part of an adapter's name; None: the
///     DRNET_ADAPTER environment variable, else "auto". The device is opened and its kernels
///     self-checked against the CPU once per process and adapter, and shared by every Engine,
///     Volume and Reconstruction on it. scale: "auto" (the default, as `drnet-wgpu infer`: the
///     network at 1 and, where the pair's disparities leave room, at 1.5, keeping the answer
///     whose two views agree best) or a number in 0.25-4. mode_window, subpixel, median,
///     max_memory (bytes): as the command line's --mode-window, --subpixel, --median and
///     --max-memory. winograd: the convolution algorithms, "default", "off", "f2" or "f4"
///     (as the command line's DRNET_WINOGRAD; None: "default", within every tested bound).
///
/// Raises ValueError for bad options or a bad weight file, OSError when the file cannot be
/// read, DeviceError when no usable device opens.
#[pyclass(name = "Engine", module = "drnet_wgpu", frozen)]
pub struct PyEngine {
    engine: Engine,
    weights: String,
}

/// A stereo pair's inputs, converted (with the GIL) before the device runs (without it).
fn pair(left: &Bound<'_, PyAny>, right: &Bound<'_, PyAny>) -> PyResult<(RgbImage, RgbImage)> {
    let l = image(left, "left")?;
    let r = image(right, "right")?;
    if (l.width, l.height) != (r.width, r.height) {
        return Err(value_error(format!(
            "left image is {}x{} (W x H), right image is {}x{}: a stereo pair must have equal sizes",
            l.width, l.height, r.width, r.height
        )));
    }
    Ok((l, r))
}

/// The camera of `focal` and `baseline`, both or neither.
fn camera(focal: Option<f32>, baseline: Option<f32>) -> PyResult<Option<Camera>> {
    match (focal, baseline) {
        (None, None) => Ok(None),
        (Some(f), Some(b)) if f.is_finite() && f > 0.0 && b.is_finite() && b > 0.0 => Ok(Some(Camera::new(f, b))),
        (Some(f), Some(b)) => Err(value_error(format!("focal {f} px, baseline {b} m: both must be positive and finite"))),
        _ => Err(value_error("give focal (px) and baseline (m) together, for depth")),
    }
}

/// The dict `infer` returns for one pair.
fn result<'py>(py: Python<'py>, out: Output, cam: Option<Camera>) -> PyResult<Bound<'py, PyDict>> {
    let (h, w) = (out.height as usize, out.width as usize);
    let d = PyDict::new(py);
    if let Some(cam) = cam {
        let disp = FloatMap { width: w, height: h, data: out.disparity.clone() };
        d.set_item("depth", array2(py, disparity_to_depth(&disp, &cam).data, h, w)?)?;
    }
    d.set_item("disparity", array2(py, out.disparity, h, w)?)?;
    if let Some(o) = out.occlusion {
        d.set_item("occlusion", array2(py, o, h, w)?)?;
    }
    if let Some(r) = out.disparity_right {
        d.set_item("disparity_right", array2(py, r, h, w)?)?;
    }
    if let Some(c) = out.confidence {
        d.set_item("confidence", array2(py, c, h, w)?)?;
    }
    d.set_item("scale", out.scale)?;
    Ok(d)
}

#[pymethods]
impl PyEngine {
    #[new]
    #[pyo3(signature = (weights=None, adapter=None, scale=None, mode_window=None, subpixel=false, median=None, max_memory=None, winograd=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        weights: Option<std::path::PathBuf>,
        adapter: Option<String>,
        scale: Option<&Bound<'_, PyAny>>,
        mode_window: Option<u32>,
        subpixel: bool,
        median: Option<u32>,
        max_memory: Option<u64>,
        winograd: Option<String>,
    ) -> PyResult<PyEngine> {
        // the options first: a bad one fails before the device opens
        let auto = match scale {
            None => None,
            Some(s) if s.is_instance_of::<PyString>() => match s.extract::<String>()?.to_ascii_lowercase().as_str() {
                "auto" => None,
                other => return Err(value_error(format!("scale '{other}': give a number (0.25-4) or \"auto\""))),
            },
            Some(s) => Some(s.extract::<f32>().map_err(|_| value_error("scale: give a number (0.25-4) or \"auto\""))?),
        };
        let median = median.map(MedianFilter::new).transpose().py()?;
        let winograd: Winograd = winograd.as_deref().map(str::parse).transpose().py()?.unwrap_or_default();
        if mode_window == Some(0) {
            return Err(value_error("mode_window 0: give a radius of at least 1 px, or None for the paper's soft-argmax"));
        }
        if let Some(p) = &weights {
            if !p.is_file() {
                return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!("weight file '{}' does not exist or is not a file", p.display())));
            }
        }
        let engine = py
            .detach(|| -> drnet_wgpu::Result<Engine> {
                let gpu = device(adapter.as_deref())?;
                let e = match &weights {
                    Some(p) => Engine::from_file(gpu, p)?,
                    None => Engine::from_bytes(gpu, DEFAULT_WEIGHTS)?,
                };
                let e = match auto {
                    None => e.with_auto_scale(true),
                    Some(s) => e.with_scale(s)?,
                };
                let regression = mode_window.map_or(Regression::SoftArgmax, |radius| Regression::ModeWindow { radius });
                Ok(e.with_winograd(winograd)?.with_regression(regression).with_subpixel(subpixel).with_median(median).with_max_memory(max_memory))
            })
            .py()?;
        let weights = weights.map_or("drnet-default (built in)".to_string(), |p| p.display().to_string());
        Ok(PyEngine { engine, weights })
    }

    /// infer(left, right, focal=None, baseline=None, right_disparity=False, confidence=False) -> dict
    ///
    /// The disparity of a rectified stereo pair. left, right: H x W x 3 arrays (H x W grey, and
    /// 1, 2 or 4 channels, taken as the command line takes image files), uint8 (0-255), uint16
    /// (0-65535) or float32 / float64 RGB in [0, 1]; any strides (they are copied).
    ///
    /// Returns a dict: "disparity" (H x W float32, pixels in the left view), "occlusion" (H x W
    /// float32 probability, models with refinement), with focal (px) and baseline (m) "depth"
    /// (H x W float32 metres, inf where the disparity is not valid: as the command line's
    /// depth PFM), with right_disparity "disparity_right", with confidence "confidence" (H x W
    /// float32 in [0, 1]: the network's certainty of each pixel's disparity, the mass of its
    /// disparity distribution within about 2 px of the answer), and "scale" (the scale the
    /// network ran at). The GIL is released while the device works.
    #[pyo3(signature = (left, right, focal=None, baseline=None, right_disparity=false, confidence=false))]
    fn infer<'py>(
        &self,
        py: Python<'py>,
        left: &Bound<'py, PyAny>,
        right: &Bound<'py, PyAny>,
        focal: Option<f32>,
        baseline: Option<f32>,
        right_disparity: bool,
        confidence: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cam = camera(focal, baseline)?;
        let (l, r) = pair(left, right)?;
        let opts = InferOptions { right_disparity, confidence, ..Default::default() };
        let out = py.detach(|| self.engine.infer(&l, &r, &opts)).py()?;
        result(py, out, cam)
    }

    /// infer_batch(lefts, rights, focal=None, baseline=None, confidence=False) -> list of dicts
    ///
    /// infer over pairs: two sequences of images (or two N x H x W x 3 arrays); the pairs may
    /// have different sizes (a size that repeats reuses its recorded graph). One dict per pair,
    /// as infer returns; the GIL is released for the whole batch.
    #[pyo3(signature = (lefts, rights, focal=None, baseline=None, confidence=false))]
    fn infer_batch<'py>(
        &self,
        py: Python<'py>,
        lefts: &Bound<'py, PyAny>,
        rights: &Bound<'py, PyAny>,
        focal: Option<f32>,
        baseline: Option<f32>,
        confidence: bool,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let cam = camera(focal, baseline)?;
        let (nl, nr) = (lefts.len()?, rights.len()?);
        if nl != nr {
            return Err(value_error(format!("{nl} left images and {nr} right images: give one right image per left image")));
        }
        let mut pairs = Vec::with_capacity(nl);
        for i in 0..nl {
            let (l, r) = pair(&lefts.get_item(i)?, &rights.get_item(i)?).map_err(|e| value_error(format!("pair {i}: {}", e.value(py))))?;
            pairs.push((l, r));
        }
        let outs = py
            .detach(|| {
                let opts = InferOptions { confidence, ..Default::default() };
                pairs.iter().map(|(l, r)| self.engine.infer(l, r, &opts)).collect::<drnet_wgpu::Result<Vec<_>>>()
            })
            .py()?;
        outs.into_iter().map(|o| result(py, o, cam)).collect()
    }

    /// info() -> dict: the adapter, its driver and backend, the weights and their config, and
    /// how the answer is made (scale, regression, post-processing).
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let e = &self.engine;
        let gpu = e.gpu();
        let d = PyDict::new(py);
        d.set_item("adapter", gpu.describe())?;
        d.set_item("driver", format!("{} {}", gpu.info.driver, gpu.info.driver_info).trim().to_string())?;
        d.set_item("backend", format!("{:?}", gpu.info.backend).to_lowercase())?;
        d.set_item("device_type", format!("{:?}", gpu.info.device_type))?;
        d.set_item("weights", &self.weights)?;
        d.set_item("maxdisp", e.config().maxdisp)?;
        d.set_item("refinement", e.config().refinement)?;
        d.set_item("weight_bytes", e.weight_bytes())?;
        if e.auto_scale() {
            d.set_item("scale", "auto")?;
        } else {
            d.set_item("scale", e.scale())?;
        }
        d.set_item("regression", e.regression().to_string())?;
        d.set_item("subpixel", e.subpixel())?;
        d.set_item("median", e.median().map(|m| m.radius))?;
        d.set_item("max_memory", e.max_memory())?;
        d.set_item("metadata", e.metadata.clone())?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let scale = if self.engine.auto_scale() { "\"auto\"".to_string() } else { self.engine.scale().to_string() };
        format!("Engine(weights={:?}, adapter={:?}, scale={scale})", self.weights, self.engine.gpu().describe())
    }
}

impl PyEngine {
    pub fn engine(&self) -> &Engine {
        &self.engine
    }
}
