//! The Winograd algorithms (Lavin & Gray 2016) the engine has for 3x3x3 and 3x3 stride-1
//! convolutions, and the weight transform U = G g G^T each needs: F(2x4x4, 3x3x3) does 144
//! multiplies for 32 outputs (864 direct), F(2x2x2, 3x3x3) 64 for 8 (216), F(4x4x4, 3x3x3) 216
//! for 64 (1728), F(4x4, 3x3) 36 for 16 (144), F(2x2, 3x3) 16 for 4 (36). The matrices come from
//! `winograd_mats.rs`, which the build script also reads to write the transforms' shader.

#[allow(dead_code)]
mod mats {
    include!("winograd_mats.rs");
}
use crate::spec::ConvWeights;
use mats::VARIANTS;
pub(crate) use mats::{VH, VW};

/// The Winograd algorithms the engine has: F(m x m (x m), 3 x 3 (x 3)) for m = 2, 4, and
/// F(2x4x4, 3x3x3) (F(2, 3) along the depth, F(4, 3) along the height and width).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variant {
    /// F(2x2x2, 3x3x3), for 3x3x3 convolutions.
    F2x2x2,
    /// F(2x2, 3x3), for 3x3 convolutions.
    F2x2,
    /// F(4x4, 3x3), for 3x3 convolutions.
    F4x4,
    /// F(4x4x4, 3x3x3), for 3x3x3 convolutions.
    F4x4x4,
    /// F(2x4x4, 3x3x3), for 3x3x3 convolutions: 144 multiplies for 32 outputs (F(2x2x2): 256).
    F2x4x4,
}

impl Variant {
    pub const ALL: [Variant; 5] = [Variant::F2x2x2, Variant::F2x4x4, Variant::F4x4x4, Variant::F2x2, Variant::F4x4];

    /// Its index in `mats::VARIANTS`.
    fn index(self) -> usize {
        match self {
            Variant::F2x2x2 => 0,
            Variant::F2x2 => 1,
            Variant::F4x4 => 2,
            Variant::F4x4x4 => 3,
            Variant::F2x4x4 => 4,
        }
    }

    fn axes(self) -> [mats::Axis; 3] {
        self.tile().map(mats::axis)
    }

    /// The kernel size (KD, KH, KW) it computes.
    pub fn kernel(self) -> [u32; 3] {
        self.tile().map(|m| if m == 1 { 1 } else { 3 })
    }

    /// Outputs per tile along (D, H, W).
    pub fn tile(self) -> [u32; 3] {
        VARIANTS[self.index()].2
    }

    /// Transformed taps: multiplies per tile and channel pair.
    pub fn taps(self) -> u32 {
        self.tile().iter().map(|&m| if m == 1 { 1 } else { m + 2 }).product()
    }

    /// The kind of a convolution op that runs it (`Op::kind`; `bench --per-layer` prints it).
    pub fn kind(self) -> &'static str {
        match self {
            Variant::F2x2x2 => "conv F(2x2x2)",
            Variant::F2x2 => "conv F(2x2)",
            Variant::F4x4 => "conv F(4x4)",
            Variant::F4x4x4 => "conv F(4x4x4)",
            Variant::F2x4x4 => "conv F(2x4x4)",
        }
    }

    /// The entry points of its input and output transforms.
    pub(crate) fn entries(self) -> (&'static str, &'static str) {
        let (input, output, _) = VARIANTS[self.index()];
        (input, output)
    }
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [d, h, w] = self.tile();
        if d == 1 {
            write!(f, "F({h}x{w},3x3)")
        } else {
            write!(f, "F({d}x{h}x{w},3x3x3)")
        }
    }
}

/// The weights transformed for `variant`, U[xi][o][i] = (G g GT)[xi], in f64.
pub(crate) fn transform(cw: &ConvWeights, variant: Variant) -> Vec<f64> {
    let [az, ay, ax] = &variant.axes();
    let k = cw.k;
    let taps = variant.taps() as usize;
    let (cout, cin) = (cw.cout as usize, cw.cin as usize);
    let mut u = vec![0.0f64; taps * cout * cin];
    for o in 0..cout {
        for i in 0..cin {
            for c in 0..az.alpha() as usize {
                for b in 0..ay.alpha() as usize {
                    for a in 0..ax.alpha() as usize {
                        let mut s = 0.0;
                        for kz in 0..k[0] as usize {
                            for ky in 0..k[1] as usize {
                                for kx in 0..k[2] as usize {
                                    let tap = ((kz * k[1] as usize + ky) * k[2] as usize + kx) as u32;
                                    s += az.g[c][kz] * ay.g[b][ky] * ax.g[a][kx] * cw.w(o as u32, i as u32, tap) as f64;
                                }
                            }
                        }
                        let xi = (c * ay.alpha() as usize + b) * ax.alpha() as usize + a;
                        u[(xi * cout + o) * cin + i] = s;
                    }
                }
            }
        }
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;

    /// F(m, 3) in one dimension equals the direct 3-tap correlation (Lavin & Gray's F(4, 3)
    /// points too).
    #[test]
    fn one_dimensional_transforms_are_exact() {
        for axis in [mats::axis(2), mats::axis(4), mats::toom_cook(4, &[0.0, 1.0, -1.0, 2.0, -2.0])] {
            let (m, alpha) = (axis.m as usize, axis.alpha() as usize);
            let d: Vec<f64> = (0..alpha).map(|i| (i as f64 * 0.7 - 1.3).sin()).collect();
            let g = [0.3, -1.1, 0.45];
            let gg: Vec<f64> = (0..alpha).map(|r| (0..3).map(|k| axis.g[r][k] * g[k]).sum()).collect();
            let bd: Vec<f64> = (0..alpha).map(|r| (0..alpha).map(|k| axis.bt[r][k] * d[k]).sum()).collect();
            for i in 0..m {
                let y: f64 = (0..alpha).map(|r| axis.at[i][r] * gg[r] * bd[r]).sum();
                let want: f64 = (0..3).map(|k| g[k] * d[i + k]).sum();
                assert!((y - want).abs() < 1e-12, "F({m},3) output {i}: {y} vs {want}");
            }
        }
    }
}
