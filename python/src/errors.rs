//! The library's errors as Python exceptions, and the devices this process opened.
//!
//! * bad input (shapes, dtypes, values, a corrupt weight file or image): `ValueError`;
//! * a file that cannot be read: `OSError` (`FileNotFoundError`, `PermissionError`);
//! * anything the device does or lacks: `drnet_wgpu.DeviceError` (a `RuntimeError`), and a run
//!   too large for the device's memory or limits: `drnet_wgpu.OutOfDeviceMemory` (a
//!   `DeviceError` and a `MemoryError`), raised before any work.

use std::sync::{Arc, Mutex};

use drnet_wgpu::{AdapterChoice, Error, Gpu, GpuOptions};
use pyo3::exceptions::{PyFileNotFoundError, PyMemoryError, PyOSError, PyPermissionError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

pyo3::create_exception!(
    drnet_wgpu,
    DeviceError,
    PyRuntimeError,
    "The device failed, was lost, or is missing or unusable (no adapter, a failed self-check)."
);

/// Registers the exception types on the module (`OutOfDeviceMemory` is made here: it derives
/// from two bases, which `create_exception!` cannot express).
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("DeviceError", py.get_type::<DeviceError>())?;
    let bases = PyTuple::new(py, [py.get_type::<DeviceError>().into_any(), py.get_type::<PyMemoryError>().into_any()])?;
    let doc = "A run needs more device memory (or a larger texture) than the device gives; raised before any work, \
               with what would fit.";
    let ns = pyo3::types::PyDict::new(py);
    ns.set_item("__doc__", doc)?;
    ns.set_item("__module__", "drnet_wgpu")?;
    let oom = py.get_type::<pyo3::types::PyType>().call1(("OutOfDeviceMemory", bases, ns))?;
    m.add("OutOfDeviceMemory", &oom)?;
    OOM.get_or_init(py, || oom.unbind());
    Ok(())
}

static OOM: pyo3::sync::PyOnceLock<Py<PyAny>> = pyo3::sync::PyOnceLock::new();

/// The Python exception for a library error.
pub fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match &e {
        Error::InvalidArgument(_) | Error::Shape { .. } | Error::Weights(_) | Error::Image { .. } | Error::Dataset { .. } => {
            PyValueError::new_err(msg)
        }
        Error::Io { source, .. } => match source.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(msg),
            _ => PyOSError::new_err(msg),
        },
        Error::OutOfMemory { .. } | Error::TensorTooLarge { .. } => Python::attach(|py| match OOM.get(py) {
            Some(t) => PyErr::from_type(t.bind(py).cast::<pyo3::types::PyType>().expect("a type").clone(), msg),
            None => DeviceError::new_err(msg),
        }),
        Error::NoAdapter { .. }
        | Error::AdapterNotFound { .. }
        | Error::RequestDevice { .. }
        | Error::AdapterTooWeak { .. }
        | Error::Gpu(_)
        | Error::Device { .. }
        | Error::DeviceLost { .. }
        | Error::SelfCheck { .. } => DeviceError::new_err(msg),
    }
}

/// `?` on a library result inside a Python method.
pub trait Raise<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> Raise<T> for drnet_wgpu::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// The devices opened so far, by adapter choice: every `Engine`, `Volume` and `Reconstruction`
/// of a process on one adapter shares one device (opened, and self-checked, once).
static DEVICES: Mutex<Vec<(String, Arc<Gpu>)>> = Mutex::new(Vec::new());

/// The device for `adapter` (`None`: `DRNET_ADAPTER`, else auto, as the command line), opened
/// and self-checked on first use; a device that was lost is replaced. Blocks: call it without
/// the GIL.
pub fn device(adapter: Option<&str>) -> drnet_wgpu::Result<Arc<Gpu>> {
    let choice = match adapter {
        Some(a) => match a.parse::<AdapterChoice>() {
            Ok(c) => c,
            Err(never) => match never {},
        },
        None => AdapterChoice::from_env(),
    };
    let key = choice.to_string();
    let mut devices = DEVICES.lock().unwrap_or_else(|e| e.into_inner());
    devices.retain(|(_, g)| g.lost().is_none());
    if let Some((_, g)) = devices.iter().find(|(k, _)| *k == key) {
        return Ok(g.clone());
    }
    let gpu = Gpu::new(&GpuOptions { adapter: choice, ..Default::default() })?;
    gpu.self_check()?;
    let gpu = Arc::new(gpu);
    devices.push((key, gpu.clone()));
    Ok(gpu)
}

/// A `ValueError` with `msg`.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}
