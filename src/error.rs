//! Errors are values with messages a user can act on.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No adapter matched the request.
    #[error("no GPU adapter found (searched: {searched}). {hint}")]
    NoAdapter { searched: String, hint: String },

    /// Adapters were found but none is the one asked for (`--adapter` / `DRNET_ADAPTER`):
    /// bad usage, unlike [`Error::NoAdapter`] (none at all).
    #[error("no adapter matches '{wanted}' (found: {found}); choose one with --adapter or DRNET_ADAPTER: auto, cpu, \
             vulkan, metal, dx12, gl, or part of one of these names (`drnet-wgpu info` lists them)")]
    AdapterNotFound { wanted: String, found: String },

    #[error("could not create a device on adapter '{adapter}': {source}")]
    RequestDevice {
        adapter: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },

    #[error("adapter '{adapter}' cannot run the engine: {what}")]
    AdapterTooWeak { adapter: String, what: String },

    #[error("tensor '{label}' of shape {shape} needs a 3D texture of {w} x {h} x {layers}, over this device's limit of {limit} per dimension; use a smaller input or a smaller maxdisp")]
    TensorTooLarge {
        label: String,
        shape: String,
        w: u32,
        h: u32,
        layers: u32,
        limit: u32,
    },

    /// A run needs more device memory than the device (or the cap the user set) gives:
    /// found from the memory plan before anything is allocated.
    #[error("{what} needs {} {of}, over {limit} ({}); {hint}", mib(*.need_bytes), mib(*.limit_bytes))]
    OutOfMemory { what: String, need_bytes: u64, of: String, limit: String, limit_bytes: u64, hint: String },

    /// The device refused an allocation or a command (caught through wgpu's error scopes or
    /// its uncaptured-error handler instead of aborting the process).
    #[error("the device failed while {what}: {detail}")]
    Device { what: String, detail: String },

    /// The device was lost (a driver reset, the GPU removed, `Device::destroy`): its
    /// results are gone and it takes no more work.
    #[error("the device '{adapter}' was lost ({reason}): the results of this run are lost; run it again (a new process \
             opens a new device); if it happens again, update the driver or choose another adapter with --adapter")]
    DeviceLost { adapter: String, reason: String },

    #[error("invalid argument: {0}")]
    InvalidArgument(String),

    #[error("shape mismatch in {op}: {what}")]
    Shape { op: String, what: String },

    #[error("GPU error: {0}")]
    Gpu(String),

    /// The start-up self-check (`Gpu::self_check`) found kernels computing wrong results.
    #[error("the self-check failed on adapter '{adapter}' (driver {driver}): {failed} (of {of} kernel runs \
             checked against the CPU). Depth from this adapter would be wrong: choose another with --adapter \
             or DRNET_ADAPTER (`drnet-wgpu info` lists them) or update its driver; with Mesa, retry once with \
             MESA_SHADER_CACHE_DISABLE=true to rule out a stale shader cache{hint}")]
    SelfCheck { adapter: String, driver: String, failed: String, of: usize, hint: String },

    #[error("weights: {0}")]
    Weights(String),

    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("{path}: {message}")]
    Image { path: PathBuf, message: String },

    /// A dataset folder or list file that could not be understood.
    #[error("{path}: {message}")]
    Dataset { path: PathBuf, message: String },
}

/// Bytes in MiB with one decimal (in GiB with two from 1 GiB), as the messages give them.
pub fn mib(b: u64) -> String {
    let m = b as f64 / (1024.0 * 1024.0);
    if m >= 1024.0 {
        format!("{:.2} GiB", m / 1024.0)
    } else {
        format!("{m:.1} MiB")
    }
}

impl Error {
    pub fn shape(op: &str, what: impl Into<String>) -> Self {
        Error::Shape { op: op.to_string(), what: what.into() }
    }

    /// The same error with `context` (a file, a layer) put before its message, once: a
    /// message-only variant keeps its kind and its prefix ("weights: ") is not repeated.
    pub fn context(self, context: impl std::fmt::Display) -> Error {
        match self {
            Error::Weights(m) => Error::Weights(format!("{context}: {m}")),
            Error::InvalidArgument(m) => Error::InvalidArgument(format!("{context}: {m}")),
            Error::Gpu(m) => Error::Gpu(format!("{context}: {m}")),
            Error::Shape { op, what } => Error::Shape { op: format!("{context}: {op}"), what },
            e => e,
        }
    }
}
