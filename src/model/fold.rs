//! Batch-norm folding. The weight file keeps batch-norm raw (weight, bias, running_mean,
//! running_var, eps); at load time `y = gamma * (conv(x) + b - mean) / sqrt(var + eps) + beta`
//! becomes a convolution with weights `w * s` and bias `(b - mean) * s + beta`, where
//! `s = gamma / sqrt(var + eps)` per output channel. Computed in f64, rounded once.
//! CPU reference of the unfolded op: `reference::batchnorm::batchnorm`.

use crate::error::{Error, Result};
use crate::spec::{BatchNorm, ConvWeights, DeconvWeights};

/// The bias of a convolution followed by the affine `aff`: `b * scale + shift`.
fn folded_bias(bias: Option<&[f32]>, aff: &[(f64, f64)]) -> Option<Vec<f32>> {
    Some(aff.iter().enumerate().map(|(o, (s, t))| (bias.map_or(0.0, |b| b[o] as f64) * s + t) as f32).collect())
}

/// `conv` followed by `bn` as one convolution.
pub fn fold_conv(conv: &ConvWeights, bn: &BatchNorm) -> Result<ConvWeights> {
    conv.check()?;
    if bn.channels() != conv.cout as usize {
        return Err(Error::shape("fold_conv", format!("{} batch-norm channels for {} outputs", bn.channels(), conv.cout)));
    }
    let aff = bn.affine()?;
    let per_out = (conv.cin * conv.taps()) as usize;
    let weight = conv
        .weight
        .iter()
        .enumerate()
        .map(|(i, w)| (*w as f64 * aff[i / per_out].0) as f32)
        .collect();
    let bias = folded_bias(conv.bias.as_deref(), &aff);
    Ok(ConvWeights { weight, bias, ..conv.clone() })
}

/// Transposed `conv` followed by `bn` as one transposed convolution.
pub fn fold_deconv(conv: &DeconvWeights, bn: &BatchNorm) -> Result<DeconvWeights> {
    conv.check()?;
    if bn.channels() != conv.cout as usize {
        return Err(Error::shape("fold_deconv", format!("{} batch-norm channels for {} outputs", bn.channels(), conv.cout)));
    }
    let aff = bn.affine()?;
    // layout cin x cout x 27: output channel of element i is (i / 27) % cout
    let weight = conv
        .weight
        .iter()
        .enumerate()
        .map(|(i, w)| (*w as f64 * aff[(i / 27) % conv.cout as usize].0) as f32)
        .collect();
    let bias = folded_bias(conv.bias.as_deref(), &aff);
    Ok(DeconvWeights { weight, bias, ..conv.clone() })
}
