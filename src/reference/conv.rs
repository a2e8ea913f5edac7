//! Plain convolution loops: conv2d/conv3d and transposed conv3d, f64 accumulation.

use crate::spec::{ConvSpec, ConvWeights, DeconvWeights};
use crate::spec::Shape;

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

/// PyTorch ConvTranspose3d(k3, s2, p1, output_padding 1), then bias, ReLU, residual:
/// scatter form, `out[o] += in[i] * w[k]` for `o = 2i - 1 + k` per axis.
pub fn deconv3d(x: &[f32], s: Shape, dw: &DeconvWeights, relu: bool, residual: Option<&[f32]>) -> (Vec<f32>, Shape) {
    let so = dw.out_shape(s);
    let mut acc = vec![0.0f64; so.numel()];
    for i in 0..dw.cin {
        for z in 0..s.d {
            for y in 0..s.h {
                for xx in 0..s.w {
                    let v = x[(((i * s.d + z) * s.h + y) * s.w + xx) as usize] as f64;
                    for o in 0..dw.cout {
                        for a in 0..3u32 {
                            for b in 0..3u32 {
                                for c in 0..3u32 {
                                    let (oz, oy, ox) = (2 * z + a, 2 * y + b, 2 * xx + c);
                                    // o = 2i - 1 + k
                                    if oz == 0 || oy == 0 || ox == 0 {
                                        continue;
                                    }
                                    let (oz, oy, ox) = (oz - 1, oy - 1, ox - 1);
                                    if oz >= so.d || oy >= so.h || ox >= so.w {
                                        continue;
                                    }
                                    acc[(((o * so.d + oz) * so.h + oy) * so.w + ox) as usize] += v * dw.w(i, o, a, b, c) as f64;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    let per_c = (so.d * so.h * so.w) as usize;
    let out = acc
        .iter()
        .enumerate()
        .map(|(idx, a)| {
            let mut v = a + dw.bias.as_ref().map_or(0.0, |b| b[idx / per_c] as f64);
            if relu {
                v = v.max(0.0);
            }
            // after the ReLU (the network's rows 46, 54, 62)
            if let Some(r) = residual {
                v += r[idx] as f64;
            }
            v as f32
        })
        .collect();
    (out, so)
}
