//! Plain convolution loops: conv2d/conv3d and transposed conv3d, f64 accumulation.

use crate::ops::conv::{ConvSpec, ConvWeights};
use crate::tensor::Shape;

/// `relu?(conv(x) + bias + residual?)` for `x` of shape `s` in (C, D, H, W) order.
pub fn conv(x: &[f32], s: Shape, cw: &ConvWeights, spec: &ConvSpec, residual: Option<&[f32]>) -> (Vec<f32>, Shape) {
    let so = spec.out_shape(s, cw.cout, cw.k).expect("conv shape");
    let [kd, kh, kw] = cw.k;
    let mut out = vec![0.0f32; so.numel()];
    let at = |c: u32, z: i64, y: i64, xx: i64| -> f64 {
        if z < 0 || y < 0 || xx < 0 || z >= s.d as i64 || y >= s.h as i64 || xx >= s.w as i64 {
            return 0.0;
        }
        x[(((c * s.d) as i64 + z) * s.h as i64 + y) as usize * s.w as usize + xx as usize] as f64
    };
    for o in 0..cw.cout {
        for z in 0..so.d {
            for y in 0..so.h {
                for xo in 0..so.w {
                    let mut acc = cw.bias.as_ref().map_or(0.0, |b| b[o as usize] as f64);
                    for i in 0..cw.cin {
                        for a in 0..kd {
                            for b in 0..kh {
                                for c in 0..kw {
                                    let zi = (z * spec.stride[0]) as i64 - spec.pad[0] as i64 + (a * spec.dilation[0]) as i64;
                                    let yi = (y * spec.stride[1]) as i64 - spec.pad[1] as i64 + (b * spec.dilation[1]) as i64;
                                    let xi = (xo * spec.stride[2]) as i64 - spec.pad[2] as i64 + (c * spec.dilation[2]) as i64;
                                    let tap = (a * kh + b) * kw + c;
                                    acc += cw.w(o, i, tap) as f64 * at(i, zi, yi, xi);
                                }
                            }
                        }
                    }
                    let idx = (((o * so.d + z) * so.h + y) * so.w + xo) as usize;
                    if let Some(r) = residual {
                        acc += r[idx] as f64;
                    }
                    if spec.relu {
                        acc = acc.max(0.0);
                    }
                    out[idx] = acc as f32;
                }
            }
        }
    }
    (out, so)
}
