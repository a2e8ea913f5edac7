//! A frame's data on the host, in and out of the volume: the depth frame it fuses
//! ([`DepthFrame`]: depth, optional colour and confidence) and the maps a raycast renders
//! ([`RaycastMaps`]), with their shaded preview ([`preview`], [`write_preview_png`]).

use std::path::Path;

use crate::error::{Error, Result};
use crate::fusion::camera::Intrinsics;

/// One frame's per-pixel inputs, each row-major `width x height` of its [`Intrinsics`].
#[derive(Clone, Copy, Debug)]
pub struct DepthFrame<'a> {
    /// Depth in metres along the camera's z; 0, non-finite or outside
    /// `[depth_min, depth_max]` is invalid.
    pub depth: &'a [f32],
    /// Colour registered to the depth, RGB in [0, 1]. Without it voxel colours are left as
    /// they are.
    pub color: Option<&'a [[f32; 3]]>,
    /// Per-pixel update weight; a pixel whose confidence is not finite or `<= 0` is skipped.
    /// Without it every observation weighs 1.
    pub confidence: Option<&'a [f32]>,
}

impl<'a> DepthFrame<'a> {
    pub fn new(depth: &'a [f32]) -> DepthFrame<'a> {
        DepthFrame { depth, color: None, confidence: None }
    }

    /// Checks that every map has one value per pixel of `k`.
    pub fn check(&self, k: &Intrinsics) -> Result<()> {
        let n = k.width as usize * k.height as usize;
        let mut bad = Vec::new();
        if self.depth.len() != n {
            bad.push(format!("depth has {} values", self.depth.len()));
        }
        if let Some(c) = self.color.filter(|c| c.len() != n) {
            bad.push(format!("colour has {} pixels", c.len()));
        }
        if let Some(c) = self.confidence.filter(|c| c.len() != n) {
            bad.push(format!("confidence has {} values", c.len()));
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(Error::shape(
                "fusion frame",
                format!("{} for a {}x{} camera ({n} pixels)", bad.join(", "), k.width, k.height),
            ))
        }
    }
}

/// A raycast view: per pixel (row-major), depth (camera z, 0 = no hit), world vertex, world
/// normal (NaN when no hit or unknown) and the trilinear colour at the vertex (NaN when no
/// hit or unknown).
#[derive(Clone, Debug, PartialEq)]
pub struct RaycastMaps {
    pub width: usize,
    pub height: usize,
    /// The camera centre (world), for shading.
    pub origin: [f32; 3],
    pub depth: Vec<f32>,
    pub vertices: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub colors: Vec<[f32; 3]>,
}

/// How [`preview`] colours a hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PreviewMode {
    /// Grey Lambertian shading with a light at the camera:
    /// `0.15 + 0.85 * max(0, n . normalize(origin - vertex))`; a hit without a normal gets 0.15.
    Shaded,
    /// The fused colour at the hit (shaded grey where unknown).
    Color,
}

/// An RGB8 image of a raycast (no hit: black). Values are `round(255 * clamp(x, 0, 1))`.
pub fn preview(maps: &RaycastMaps, mode: PreviewMode) -> Vec<u8> {
    let to8 = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    let mut out = vec![0u8; maps.width * maps.height * 3];
    for (i, px) in out.chunks_exact_mut(3).enumerate() {
        if maps.depth[i] <= 0.0 {
            continue;
        }
        let c = maps.colors[i];
        let rgb = if mode == PreviewMode::Color && c.iter().all(|x| x.is_finite()) {
            c
        } else {
            let (n, p, o) = (maps.normals[i], maps.vertices[i], maps.origin);
            let l = normalize([o[0] - p[0], o[1] - p[1], o[2] - p[2]]);
            let s = match (n[0].is_finite(), l) {
                (true, Some(l)) => 0.15 + 0.85 * (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0),
                _ => 0.15,
            };
            [s; 3]
        };
        px.copy_from_slice(&rgb.map(to8));
    }
    out
}

/// Writes [`preview`] as a PNG.
pub fn write_preview_png(path: impl AsRef<Path>, maps: &RaycastMaps, mode: PreviewMode) -> Result<()> {
    crate::io::write_rgb8_png(path, maps.width, maps.height, &preview(maps, mode))
}

/// `g / |g|`, `None` when `g` is 0 or not finite.
#[inline]
pub(crate) fn normalize(g: [f32; 3]) -> Option<[f32; 3]> {
    let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [g[0] / n, g[1] / n, g[2] / n])
}
