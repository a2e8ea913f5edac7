//! Cost volume loops.

use crate::spec::Shape;

/// `fl`, `fr`: (C, 1, H, W). Returns (2C, planes, H, W): channel c of plane d is
/// fL(c, y, x) - fR(c, y, x - d) (0 where x < d), channel C + c is
/// fR(c, y, x) - fL(c, y, x + d) (0 where x + d >= W).
pub fn cost_volume(fl: &[f32], fr: &[f32], s: Shape, planes: u32) -> (Vec<f32>, Shape) {
    let so = Shape::new(2 * s.c, planes, s.h, s.w);
    let (c, h, w) = (s.c as usize, s.h as usize, s.w as usize);
    let at = |f: &[f32], ch: usize, y: usize, x: usize| f[(ch * h + y) * w + x] as f64;
    let mut out = vec![0.0f32; so.numel()];
    for ch in 0..c {
        for d in 0..planes as usize {
            for y in 0..h {
                for x in 0..w {
                    let left = if x >= d { at(fl, ch, y, x) - at(fr, ch, y, x - d) } else { 0.0 };
                    let right = if x + d < w { at(fr, ch, y, x) - at(fl, ch, y, x + d) } else { 0.0 };
                    out[((ch * planes as usize + d) * h + y) * w + x] = left as f32;
                    out[(((c + ch) * planes as usize + d) * h + y) * w + x] = right as f32;
                }
            }
        }
    }
    (out, so)
}
