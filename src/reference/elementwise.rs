//! Element-wise ops and channel slicing on (C, D, H, W) data, f64 arithmetic.

use crate::spec::Shape;

/// Channels `begin .. begin + c` of `x` (shape `s`).
pub fn channels(x: &[f32], s: Shape, begin: u32, c: u32) -> Vec<f32> {
    let plane = (s.d * s.h * s.w) as usize;
    x[begin as usize * plane..(begin + c) as usize * plane].to_vec()
}

/// Concatenation of (C, D, H, W) blocks on channels: simply one after the other.
pub fn concat(parts: &[&[f32]]) -> Vec<f32> {
    parts.iter().flat_map(|p| p.iter().copied()).collect()
}

pub fn relu(a: &[f32]) -> Vec<f32> {
    a.iter().map(|&v| (v as f64).max(0.0) as f32).collect()
}

pub fn sigmoid(a: &[f32]) -> Vec<f32> {
    a.iter().map(|&v| (1.0 / (1.0 + (-(v as f64)).exp())) as f32).collect()
}

pub fn add(a: &[f32], b: &[f32]) -> Vec<f32> {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as f64 + y as f64) as f32).collect()
}

pub fn abs_diff(a: &[f32], b: &[f32]) -> Vec<f32> {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y as f64).abs() as f32).collect()
}

/// max(0, a + b)
pub fn add_relu(a: &[f32], b: &[f32]) -> Vec<f32> {
    relu(&add(a, b))
}
