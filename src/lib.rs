//! drnet-wgpu: StereoDRNet stereo depth and volumetric fusion on any GPU through wgpu and
//! hand-written WGSL.
//!
//! The floors, each using only those below it:
//! * [`spec`]: what each op computes, backend-free (shapes, convolution geometry and weights,
//!   filter settings); [`reference`]: the plain CPU references of the network's ops.
//! * [`gpu`]: the device, shaders and their interfaces, pipelines, tensors, recorded kernels.
//! * [`ops`]: the network's kernels (one file each, its WGSL in `shaders/` under the same name).
//! * [`model`]: StereoDRNet: config, weight file, graph (read it beside the paper's tables),
//!   memory plan, GPU and CPU executors; [`engine`]: the front door for applications.
//! * [`fusion`]: depth frames + poses -> TSDF volume -> mesh (KinectFusion-style).
//! * [`io`], [`datasets`], [`metrics`]: file formats, stereo datasets, disparity metrics.

pub mod datasets;
pub mod engine;
pub mod error;
pub mod fusion;
pub mod gpu;
pub mod io;
pub mod metrics;
pub mod model;
pub mod ops;
pub mod reference;
pub mod selfcheck;
pub mod spec;

pub use engine::{Engine, InferOptions, Output, OutputBuffers};
pub use error::{Error, Result};
pub use gpu::{AdapterChoice, Gpu, GpuOptions, Shape, Tensor, View};
pub use io::RgbImage;
pub use ops::conv::Winograd;
pub use spec::Regression;
