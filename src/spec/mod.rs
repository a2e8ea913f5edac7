//! What each op computes, backend-free: tensor shapes, convolution geometry and weights,
//! batch-norm parameters, the regression's mode, the post-processing filters' settings and
//! the input normalisation. The GPU ops (`crate::ops`) and the CPU references
//! (`crate::reference`) both take these types, and neither depends on the other.

pub mod batchnorm;
pub mod conv;
pub mod image;
pub mod median;
pub mod regression;
pub mod shape;
pub mod subpixel;

pub use batchnorm::BatchNorm;
pub use conv::{ConvSpec, ConvWeights, DeconvWeights};
pub use median::MedianFilter;
pub use regression::{Regression, CONFIDENCE_RADIUS};
pub use shape::Shape;
