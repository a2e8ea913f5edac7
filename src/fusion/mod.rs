//! Volumetric fusion (KinectFusion-style): depth frames with camera poses into a sparse TSDF
//! volume, raycast views of it, and a triangle mesh out; with ICP tracking and the stereo
//! network's depth, the whole pipeline ([`Reconstruction`]).
//!
//! The modules, each using only those before it in this list (`docs/architecture.md` draws
//! them):
//! * the host types the kernels, the CPU mesher and the oracle share: [`camera`] (intrinsics,
//!   poses and their f32 forms; camera files), [`tsdf`] (the volume's parameters, block lattice,
//!   voxel and [`HostVolume`]), [`frame`] (a depth frame in, raycast maps out), [`icp`] (the
//!   tracking's host half), [`depth`] (disparity to depth and weights), [`normals`] (KinectFusion's
//!   normal maps on the CPU), [`mesh`] (the CPU marching cubes, the shipped mesher), [`geom`]
//!   (f64 vector helpers);
//! * files and evaluation: [`trajectory`] (TUM files, ATE), [`rgbd`] and [`sequence`] (RGB-D and
//!   stereo folders), [`metrics`] (mesh metrics);
//! * [`reference`]: the CPU oracle of every fusion kernel (the tests' answers);
//! * the GPU stages, each with its kernels and shaders: [`volume`] (allocation, integration,
//!   raycast, read back), [`tracking`] (ICP), [`stereo`] (the network's disparity to depth);
//! * [`input`] (a stereo or RGB-D folder) and [`reconstruction`]: the library's driver of the
//!   whole pipeline, frame by frame or over a folder.
//!
//! The synthetic scenes with exact ground truth the tests, examples and benches use are not in
//! the library: they are the workspace member `drnet-synthetic` (`synthetic/`).
//!
//! Conventions (camera frame, poses, lattice): [`camera`] and [`tsdf`]; the math of every stage:
//! `docs/fusion.md`.

pub mod camera;
pub mod depth;
pub mod frame;
pub mod geom;
pub mod icp;
pub mod input;
pub mod mc_tables;
pub mod mesh;
pub mod metrics;
pub mod normals;
pub mod reconstruction;
pub mod reference;
pub mod rgbd;
pub mod sequence;
pub mod stereo;
pub mod tracking;
pub mod trajectory;
pub mod tsdf;
pub mod volume;

pub use crate::io::Mesh;
pub use camera::{Intrinsics, Pose};
pub use frame::{DepthFrame, PreviewMode, RaycastMaps};
pub use mesh::{marching_cubes, MeshParams};
pub use input::{Input, InputFrame};
pub use reconstruction::{FrameOutcome, Poses, Reconstruction, ReconstructionParams, StageMs};
pub use stereo::NetworkMaps;
pub use tsdf::{block_of, HostVolume, TsdfParams, Voxel, BLOCK, BLOCK_VOXELS};
pub use volume::{DeviceFrame, FrameReport, RaycastView, Volume, VolumeStats};

/// Every shader of the fusion (validated in every variant by `tests/shaders.rs`).
pub static SHADERS: &[&crate::gpu::Shader] = &[&volume::integrate::SHADER, &volume::raycast::SHADER, &tracking::SHADER, &stereo::SHADER];
