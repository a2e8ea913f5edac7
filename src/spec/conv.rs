//! Convolutions: weights in PyTorch layout and the geometry of a layer.

use crate::error::{Error, Result};
use crate::spec::Shape;

/// Convolution weights on the CPU in PyTorch layout.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvWeights {
    pub cout: u32,
    pub cin: u32,
    /// Kernel size (KD, KH, KW); (1, KH, KW) for 2D.
    pub k: [u32; 3],
    /// `cout x cin x KD x KH x KW`, row-major (PyTorch's Conv3d / Conv2d weight).
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
}

impl ConvWeights {
    pub fn taps(&self) -> u32 {
        self.k.iter().product()
    }
    pub fn w(&self, o: u32, i: u32, tap: u32) -> f32 {
        self.weight[((o * self.cin + i) * self.taps() + tap) as usize]
    }
    pub fn check(&self) -> Result<()> {
        let n = (self.cout * self.cin * self.taps()) as usize;
        if self.weight.len() != n || self.bias.as_ref().is_some_and(|b| b.len() != self.cout as usize) {
            return Err(Error::shape("conv weights", format!(
                "{} weights / {:?} biases for {}x{}x{:?}", self.weight.len(),
                self.bias.as_ref().map(|b| b.len()), self.cout, self.cin, self.k)));
        }
        Ok(())
    }
}

/// Geometry and epilogue of a convolution. Per-axis values are (D, H, W).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    pub stride: [u32; 3],
    pub pad: [u32; 3],
    pub dilation: [u32; 3],
    pub relu: bool,
}

impl ConvSpec {
    /// 2D: kernel `k`, "same" padding `dilation * (k / 2)`.
    pub fn d2(k: u32, stride: u32, dilation: u32, relu: bool) -> ConvSpec {
        let p = dilation * (k / 2);
        ConvSpec { stride: [1, stride, stride], pad: [0, p, p], dilation: [1, dilation, dilation], relu }
    }
    /// 3D: kernel `k` in every axis, "same" padding.
    pub fn d3(k: u32, stride: u32, dilation: u32, relu: bool) -> ConvSpec {
        let p = dilation * (k / 2);
        ConvSpec { stride: [stride; 3], pad: [p; 3], dilation: [dilation; 3], relu }
    }
    /// Output shape for an input of shape `s` and kernel size `k`.
    pub fn out_shape(&self, s: Shape, cout: u32, k: [u32; 3]) -> Result<Shape> {
        let dims = [s.d, s.h, s.w];
        let mut o = [0u32; 3];
        for a in 0..3 {
            let span = self.dilation[a] * (k[a] - 1) + 1;
            let padded = dims[a] + 2 * self.pad[a];
            if padded < span || self.stride[a] == 0 {
                return Err(Error::shape("conv", format!("input {s} too small for kernel {k:?}")));
            }
            o[a] = (padded - span) / self.stride[a] + 1;
        }
        Ok(Shape::new(cout, o[0], o[1], o[2]))
    }
}

/// Transposed-convolution weights in PyTorch layout: `cin x cout x 3 x 3 x 3`.
#[derive(Clone, Debug, PartialEq)]
pub struct DeconvWeights {
    pub cin: u32,
    pub cout: u32,
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
}

impl DeconvWeights {
    pub fn w(&self, i: u32, o: u32, kd: u32, kh: u32, kw: u32) -> f32 {
        self.weight[((((i * self.cout + o) * 3 + kd) * 3 + kh) * 3 + kw) as usize]
    }
    pub fn check(&self) -> Result<()> {
        if self.weight.len() != (self.cin * self.cout * 27) as usize
            || self.bias.as_ref().is_some_and(|b| b.len() != self.cout as usize)
        {
            return Err(Error::shape("deconv3d weights", format!(
                "{} weights for {}x{}x3x3x3", self.weight.len(), self.cin, self.cout)));
        }
        Ok(())
    }
    /// Output shape for input shape `s`: twice the size in D, H and W.
    pub fn out_shape(&self, s: Shape) -> Shape {
        Shape::new(self.cout, 2 * s.d, 2 * s.h, 2 * s.w)
    }
}
