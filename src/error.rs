//! Errors are values with messages a user can act on.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No adapter matched the request.
    #[error("no GPU adapter found (searched: {searched}). {hint}")]
    NoAdapter { searched: String, hint: String },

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
             MESA_SHADER_CACHE_DISABLE=true to rule out a stale shader cache")]
    SelfCheck { adapter: String, driver: String, failed: String, of: usize },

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

impl Error {
    pub fn shape(op: &str, what: impl Into<String>) -> Self {
        Error::Shape { op: op.to_string(), what: what.into() }
    }
}
