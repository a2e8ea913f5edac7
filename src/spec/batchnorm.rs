//! Batch-norm parameters (inference: running statistics). The engine folds them into the
//! preceding convolution at load (`crate::model::fold`); `crate::reference::batchnorm` is the
//! unfolded op.

use crate::error::{Error, Result};

/// Batch-norm parameters of one layer (inference: running statistics).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchNorm {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub running_mean: Vec<f32>,
    pub running_var: Vec<f32>,
    pub eps: f32,
}

impl BatchNorm {
    pub fn channels(&self) -> usize {
        self.weight.len()
    }

    /// Per-channel (scale, shift) of `y = scale * x + shift`.
    pub fn affine(&self) -> Result<Vec<(f64, f64)>> {
        let n = self.channels();
        if self.bias.len() != n || self.running_mean.len() != n || self.running_var.len() != n {
            return Err(Error::shape("batchnorm", "weight, bias, running_mean and running_var differ in length"));
        }
        (0..n)
            .map(|c| {
                let var = self.running_var[c] as f64 + self.eps as f64;
                if var <= 0.0 {
                    return Err(Error::Weights(format!("batch-norm channel {c}: running_var + eps = {var} <= 0")));
                }
                let s = self.weight[c] as f64 / var.sqrt();
                Ok((s, self.bias[c] as f64 - self.running_mean[c] as f64 * s))
            })
            .collect()
    }
}
