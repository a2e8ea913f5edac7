//! The CPU oracle of the fusion's GPU kernels: plain loops, deterministic, in f32 arithmetic
//! evaluated in the order written, so that each kernel mirrors it line for line and the tests
//! compare the two (`docs/fusion.md` states the formulas). Nothing in the library's production
//! path calls it; it imports the host types it shares with the kernels ([`crate::fusion::camera`],
//! [`crate::fusion::tsdf`], [`crate::fusion::frame`], [`crate::fusion::icp`],
//! [`crate::fusion::depth`], [`crate::fusion::normals`]) and never the GPU code it checks.
//!
//! * [`integrate`]: per frame, block allocation over each pixel's truncation band, then the
//!   projective TSDF update of every voxel of the blocks the frame touches, into a
//!   [`HostVolume`](crate::fusion::tsdf::HostVolume) (the GPU volume's touch, allocate and
//!   integrate kernels).
//! * [`raycast`]: trilinear sampling and the raycast of depth, vertex, normal and colour maps
//!   (its doc comment fixes the marching rule; the raycast kernel).
//! * [`tracking`]: the tracker's pyramid and the ICP sums (the tracking kernels).
//! * [`stereo`]: disparity to depth and fusion weights (the stereo kernels).
//!
//! The CPU marching cubes is not here: it is the shipped mesher ([`crate::fusion::mesh`]).

pub mod integrate;
pub mod raycast;
pub mod stereo;
pub mod tracking;

pub use integrate::{allocate, integrate, IntegrationReport};
pub use raycast::raycast;
