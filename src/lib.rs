//! drnet-wgpu: StereoDRNet stereo depth on any GPU through wgpu and hand-written WGSL.

pub mod datasets;
pub mod device;
pub mod engine;
pub mod error;
pub mod fusion;
pub mod io;
pub mod kernel;
pub mod metrics;
pub mod model;
pub mod ops;
pub mod reference;
pub mod selfcheck;
pub mod tensor;

pub use device::{AdapterChoice, Gpu, GpuOptions};
pub use engine::{Engine, InferOptions, Output};
pub use ops::regression::Regression;
pub use io::RgbImage;
pub use error::{Error, Result};
pub use tensor::{Shape, Tensor, View};
