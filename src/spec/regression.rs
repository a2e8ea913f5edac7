//! How the disparity regression (rows 63-64) averages over disparities, and the confidence it
//! can give beside its answer.

/// Which disparities the expectation of the regression runs over.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Regression {
    /// All of `0..maxdisp` (Eq. 1 of the paper).
    #[default]
    SoftArgmax,
    /// Only `d` with `|d - d*| <= radius`, `d*` the most likely disparity (the first largest
    /// `-up(cost)`), the softmax renormalised over them: "sub-pixel MAP" (Tulyakov et al.,
    /// Practical Deep Stereo, NeurIPS 2018). `radius` 4 spans one cost-volume plane either
    /// side at the network's x4 upsampling.
    ModeWindow { radius: u32 },
}

impl std::fmt::Display for Regression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Regression::SoftArgmax => write!(f, "soft-argmax"),
            Regression::ModeWindow { radius } => write!(f, "mode window +-{radius}"),
        }
    }
}

/// The confidence of a regressed disparity `d^` (not in the paper): the probability mass of
/// the full softmax over `0..maxdisp` within about this many pixels of it,
/// `sum_d p(d) confidence_weight(d - d^, CONFIDENCE_RADIUS)`, in [0, 1]. A distribution with
/// one narrow peak at the answer gives about 1; a flat one, or one with two peaks whose
/// expectation falls between them (a depth edge, a repeated texture), gives little. Pixels at
/// the network's resolution.
pub const CONFIDENCE_RADIUS: f32 = 2.0;

/// The weight of a disparity `delta` px from the answer in its confidence: 1 within
/// `radius - 0.5`, 0 from `radius + 0.5`, linear between, so the confidence moves
/// continuously with the answer (a hard window would jump by a whole sample's mass as the
/// answer crosses a half-pixel, and float rounding would decide it).
pub fn confidence_weight(delta: f64, radius: f64) -> f64 {
    (radius + 0.5 - delta.abs()).clamp(0.0, 1.0)
}
