//! How the disparity regression (rows 63-64) averages over disparities.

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
