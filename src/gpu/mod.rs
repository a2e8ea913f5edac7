//! The device floor every GPU subsystem (the network's ops, the fusion volume) stands on:
//! the adapter and device ([`device`]) and which driver runs where there is no GPU ([`driver`]), what its memory can hold ([`memory`]), shader sources and their interfaces ([`shader`]),
//! the pipeline cache ([`pipeline`]) and its file across processes ([`disk_cache`]), tensors stored as textures ([`tensor`]) and the
//! recorded form of a kernel launch ([`kernel`]), and the buffers every subsystem makes alike
//! ([`buffers`]). Nothing here knows the network.
//!
//! Layers, each using only those before it: `shader` -> `pipeline` -> `disk_cache` -> `memory` -> `driver` -> `device`
//! -> `tensor` -> `kernel`, `buffers`.

pub mod adapter;
pub mod buffers;
pub mod device;
pub mod disk_cache;
pub mod driver;
pub mod kernel;
pub mod memory;
pub mod pipeline;
pub mod shader;
pub mod tensor;

pub use adapter::AdapterChoice;
pub use device::{EngineFeatures, Gpu, GpuOptions};
pub use kernel::{groups, run, Dispatch, IndirectDispatch, Op};
pub use memory::{DeviceMemory, MemoryNeed};
pub use pipeline::{Pipeline, PipelineCache};
pub use shader::Shader;
pub use tensor::{Chans, Shape, Tensor, View};
