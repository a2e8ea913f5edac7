//! The sub-pixel refinement's constants (the op: `crate::ops::subpixel`).

/// Half-size of the matching window (9 x 9).
pub const RADIUS: u32 = 4;
/// Least `c(-1) - 2 c(0) + c(1)` (cost = 1 - ZNCC, in 0..2) for the step to be taken.
pub const MIN_CURVATURE: f32 = 0.05;
/// Least variance of the left window's grey values (in [0, 1] units).
pub const MIN_VARIANCE: f32 = 1e-4;
/// Grey from RGB.
pub const GREY: [f32; 3] = [0.299, 0.587, 0.114];

/// How `infer` and `eval` describe the stage.
pub const DESCRIPTION: &str = "sub-pixel refinement (9x9 ZNCC block matching, parabola, at most 1 px)";
