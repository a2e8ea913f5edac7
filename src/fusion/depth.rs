//! How a stereo network's disparity and occlusion become depth and fusion weights: the rule's
//! parameters ([`DepthParams`]). The kernels are [`crate::fusion::stereo`], their CPU oracle
//! [`crate::fusion::reference::stereo`].
//!
//! **Depth**: `z = fx B / (d + doffs)` (metres; `B` the baseline, `doffs` Middlebury's
//! principal-point offset between the views, 0 for a rectified pair with one principal point).
//! A pixel is not fused (depth 0) when `d` is not finite, `d <= 0` or `d >`
//! [`DepthParams::max_disparity`] (what the network can answer: its `maxdisp` at the network's
//! scale, less a margin where the soft-argmax is truncated), when `z` is outside the depth
//! range, with [`DepthParams::occlusion_mask`] when the occlusion probability is over the
//! threshold (or not finite), with [`DepthParams::confidence_mask`] when the network's
//! confidence ([`crate::engine::Output::confidence`]) is under its threshold (or not finite), or
//! with [`DepthParams::lr_check`] when the left-right check fails: the right view's disparity
//! `dR` (d3's right channel, [`crate::engine::Output::disparity_right`]) at the pixel's match
//! `xr = x - d`, sampled linearly along the row, differs from `d` by more than the threshold,
//! or the match falls outside `[0, w - 1]` (`metrics::lr_discrepancy`'s rule, in f32:
//! `x0 = floor(xr)`, `x1 = min(x0 + 1, w - 1)`, `t = xr - x0`, `|d - (dR[x0] (1 - t) + dR[x1] t)|`).
//! The masks keep pixels out of the model; the tracker still aligns them.
//!
//! **Weight** of a fused pixel: the product of the terms switched on, 1 with none:
//! * occlusion ([`DepthParams::occlusion_weight`]): `1 - clamp(p, 0, 1)`;
//! * confidence ([`DepthParams::confidence_weight`]): `clamp(c, 0, 1)` (0 where not finite);
//! * view angle ([`DepthParams::angle_weight`]): `|n . r| / |r|`, the cosine between the depth
//!   map's unit normal `n` and the pixel's ray `r = ((x - cx) / fx, (y - cy) / fy, 1)`; weight 0
//!   where the normal map has no normal. The normal map is KinectFusion's, made by the tracker
//!   from the bilateral-filtered depth ([`crate::fusion::tracking::Tracker::normal_map`], the
//!   cross product of the differences to the right and lower neighbours): unfiltered, a
//!   disparity's sub-pixel noise turns per-pixel normals into noise at a few metres.
//!   KinectFusion weights by the same cosine; the paper stresses the normals of the refined
//!   disparity as what makes this weight meaningful.

use crate::error::{Error, Result};
use crate::fusion::camera::Intrinsics;

/// The confidence threshold of a stereo reconstruction ([`DepthParams::stereo`],
/// [`crate::fusion::ReconstructionParams::for_stereo`]): pixels whose confidence is under it are
/// not fused. Chosen on rendered rooms that neither the experiment nor the training used
/// (docs/reconstruction.md, "The confidence in `reconstruct`").
pub const STEREO_CONFIDENCE_MASK: f32 = 0.6;

/// How disparity becomes depth and weight (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthParams {
    /// Stereo baseline, metres.
    pub baseline: f64,
    /// Disparity offset between the views' principal points (Middlebury `doffs`), pixels.
    pub doffs: f64,
    /// Depths outside `[depth_min, depth_max]` (metres) are not fused.
    pub depth_min: f32,
    pub depth_max: f32,
    /// Disparities over this (pixels of the image) are not fused.
    pub max_disparity: f32,
    /// Pixels whose occlusion probability is over this are not fused (`None`: no mask).
    pub occlusion_mask: Option<f32>,
    /// Weight by `1 - occlusion probability`.
    pub occlusion_weight: bool,
    /// Weight by the cosine of the view angle.
    pub angle_weight: bool,
    /// Pixels whose confidence is under this are not fused (`None`: no mask). Not in the paper.
    pub confidence_mask: Option<f32>,
    /// Weight by the confidence. Not in the paper.
    pub confidence_weight: bool,
    /// Pixels whose left-right discrepancy is over this (px), or that have no match, are not
    /// fused (`None`: no check). Not in the paper.
    pub lr_check: Option<f32>,
}

impl DepthParams {
    /// The paper's configuration: occluded pixels (probability over 0.5) not fused, both weights on.
    pub fn new(baseline: f64, depth_min: f32, depth_max: f32, max_disparity: f32) -> DepthParams {
        DepthParams {
            baseline,
            doffs: 0.0,
            depth_min,
            depth_max,
            max_disparity,
            occlusion_mask: Some(0.5),
            occlusion_weight: true,
            angle_weight: true,
            confidence_mask: None,
            confidence_weight: false,
            lr_check: None,
        }
    }

    /// [`DepthParams::new`] with the network's confidence as a mask (under
    /// [`STEREO_CONFIDENCE_MASK`]) and a weight: what a stereo reconstruction fuses by default.
    pub fn stereo(baseline: f64, depth_min: f32, depth_max: f32, max_disparity: f32) -> DepthParams {
        DepthParams { confidence_mask: Some(STEREO_CONFIDENCE_MASK), confidence_weight: true, ..DepthParams::new(baseline, depth_min, depth_max, max_disparity) }
    }

    /// Whether a mask keeps pixels in range out of the fused depth (occlusion, confidence,
    /// left-right check): the tracker's depth then differs from it.
    pub fn masks(&self) -> bool {
        self.occlusion_mask.is_some() || self.confidence_mask.is_some() || self.lr_check.is_some()
    }

    /// Whether the right view's disparity is read (the left-right check).
    pub fn uses_right(&self) -> bool {
        self.lr_check.is_some()
    }

    /// Whether the occlusion map is read.
    pub fn uses_occlusion(&self) -> bool {
        self.occlusion_mask.is_some() || self.occlusion_weight
    }

    /// Whether the confidence map is read.
    pub fn uses_confidence(&self) -> bool {
        self.confidence_mask.is_some() || self.confidence_weight
    }

    pub fn validate(&self) -> Result<()> {
        let p = self;
        let ok = p.baseline.is_finite()
            && p.baseline > 0.0
            && p.doffs.is_finite()
            && p.depth_min.is_finite()
            && p.depth_min >= 0.0
            && p.depth_max.is_finite()
            && p.depth_max > p.depth_min
            && p.max_disparity.is_finite()
            && p.max_disparity > 0.0
            && p.occlusion_mask.is_none_or(|t| (0.0..=1.0).contains(&t))
            && p.confidence_mask.is_none_or(|t| (0.0..=1.0).contains(&t))
            && p.lr_check.is_none_or(|t| t.is_finite() && t >= 0.0);
        if !ok {
            return Err(Error::InvalidArgument(format!(
                "stereo depth parameters {p:?}: need a positive baseline, a finite doffs, 0 <= depth min < depth max, a positive maximum disparity, occlusion and confidence thresholds in [0, 1] and a left-right threshold >= 0 px"
            )));
        }
        Ok(())
    }

    /// `fx B` in f32 (the product in f64, rounded once): the depth's numerator, as the kernel
    /// and the oracle use it.
    pub fn focal_baseline(&self, k: &Intrinsics) -> f32 {
        (k.fx * self.baseline) as f32
    }
}
