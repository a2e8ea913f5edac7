//! Inference batch-norm, unfolded: the oracle that folding is tested against.

use crate::spec::BatchNorm;
use crate::spec::Shape;

pub fn batchnorm(x: &[f32], s: Shape, bn: &BatchNorm) -> Vec<f32> {
    let per_c = (s.d * s.h * s.w) as usize;
    x.iter()
        .enumerate()
        .map(|(i, v)| {
            let c = i / per_c;
            let norm = (*v as f64 - bn.running_mean[c] as f64) / (bn.running_var[c] as f64 + bn.eps as f64).sqrt();
            (norm * bn.weight[c] as f64 + bn.bias[c] as f64) as f32
        })
        .collect()
}
