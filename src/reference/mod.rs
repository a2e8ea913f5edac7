//! CPU references: plain, obviously-correct loops (f32 in, f64 accumulation) for every op.
//! Used by the tests (and the CPU graph for tracing differences), never on the fast path.

pub mod batchnorm;
pub mod conv;
pub mod elementwise;
pub mod pool;
pub mod cost_volume;
pub mod regression;
pub mod warp;
pub mod image;
pub mod median;
pub mod subpixel;
