//! Which algorithm runs a convolution: the Winograd variant that applies and pays at the
//! layer's place in the network ([`choose`], under the engine's [`Winograd`] setting), or the
//! direct kernel.

use crate::error::{Error, Result};
use crate::ops::conv::kernel::{MAX_OC4, WINDOW_MATS};
use crate::ops::conv::slabs::Slabs;
use crate::ops::conv::variant::Variant;
use crate::spec::{ConvSpec, ConvWeights};

/// Most output channel groups a Winograd convolution has (its bias window: 64 vec4).
pub(crate) const MAX_COUT4: u32 = 64;

/// Which algorithms an engine runs its convolutions with (`Engine::with_winograd`; the
/// command line's `DRNET_WINOGRAD`). The default keeps the network's outputs within the bounds
/// it is tested to against PyTorch and against the CPU reference graph; the others are for
/// measuring (docs/usage.md has the trade).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Winograd {
    /// F(2x4x4, 3x3x3) on the 3x3x3 convolutions; on the 3x3 ones F(4x4, 3x3) after the
    /// regression and on the 128-channel feature blocks, F(2x2, 3x3) elsewhere ([`choose`]).
    #[default]
    Default,
    /// Every convolution on the direct kernel.
    Off,
    /// F(2) along every axis of every Winograd layer (the default before F(4) came in).
    F2,
    /// F(4) along every axis of every Winograd layer: faster, and over the bounds on the
    /// random-weight golden networks.
    F4,
}

impl Winograd {
    pub const ALL: [Winograd; 4] = [Winograd::Default, Winograd::Off, Winograd::F2, Winograd::F4];

    /// Its name: `default`, `off`, `f2`, `f4`.
    pub fn name(self) -> &'static str {
        match self {
            Winograd::Default => "default",
            Winograd::Off => "off",
            Winograd::F2 => "f2",
            Winograd::F4 => "f4",
        }
    }
}

impl std::fmt::Display for Winograd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Winograd {
    type Err = Error;
    fn from_str(s: &str) -> Result<Winograd> {
        Winograd::ALL.into_iter().find(|w| w.name().eq_ignore_ascii_case(s.trim())).ok_or_else(|| {
            Error::InvalidArgument(format!("convolution algorithms '{s}': the choices are default, off, f2 and f4"))
        })
    }
}

/// Why `variant` cannot compute `cw` with `spec` in `slabs`, if it cannot.
pub fn unsupported(cw: &ConvWeights, spec: &ConvSpec, variant: Variant, slabs: &Slabs) -> Option<String> {
    let (cin4, cout4) = (cw.cin.div_ceil(4), cw.cout.div_ceil(4));
    if cw.k != variant.kernel() {
        return Some(format!("kernel {:?}, {variant} computes {:?}", cw.k, variant.kernel()));
    }
    if let Some(why) = unsupported_spec(spec, variant) {
        return Some(why);
    }
    if cout4 > MAX_COUT4 {
        return Some(format!("{} output channels (at most {})", cw.cout, 4 * MAX_COUT4));
    }
    if cin4 * gemm_oc4(cout4) > WINDOW_MATS {
        return Some(format!("{} input channels: one tap's weights exceed a 64 KiB window", cw.cin));
    }
    if slabs.blocks(cin4, cout4, variant.taps()) == 0 {
        return Some(format!("{} -> {} channels x {} taps: one block of tiles exceeds the slab buffers", cw.cin, cw.cout, variant.taps()));
    }
    None
}

/// Why `variant` cannot run a convolution of geometry `spec`, if it cannot.
pub fn unsupported_spec(spec: &ConvSpec, variant: Variant) -> Option<String> {
    if spec.stride != [1; 3] {
        return Some(format!("stride {:?} (Winograd here is stride 1 only)", spec.stride));
    }
    if variant.kernel()[0] == 1 && (spec.dilation[0] != 1 || spec.pad[0] != 0) {
        return Some("a 2D variant with depth dilation or padding".into());
    }
    None
}

/// The GEMM's output groups per invocation, as the direct kernel picks them.
pub(crate) fn gemm_oc4(cout4: u32) -> u32 {
    [4, 2, 1].into_iter().find(|&t| t <= MAX_OC4 && t <= cout4).unwrap_or(1)
}

/// Where in the network a convolution sits, as far as its float error matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Before the disparity regression: its error reaches the soft-argmax over the cost
    /// volume, which amplifies it (feature extraction, pooling, cost filtering).
    BeforeRegression,
    /// The feature extractor's 128-channel residual blocks (rows 23-28): before the
    /// regression too. F(4x4)'s error there keeps every output within its bounds on Mesa's
    /// lavapipe (occlusion GPU/CPU 8.5e-6 of 1e-5), where on the 32- and 64-channel stages or
    /// on the pooling's convolutions it does not (measured layer group by layer group:
    /// docs/performance.md); on SwiftShader it does not either (1.03e-5, docs/drivers.md), so
    /// the default runs F(2x2) here as before the regression (SwiftShader 9.3e-6).
    Features128,
    /// After it (the refinement network): its error adds to the outputs directly.
    AfterRegression,
}

/// The algorithm the engine runs a convolution with: a Winograd variant where one applies and
/// pays (measured on lavapipe: docs/performance.md), else None (the direct kernel).
///
/// By default, before the disparity regression, F(2x4x4, 3x3x3) for the 3x3x3 convolutions and
/// F(2x2, 3x3) for the 3x3 ones (the 128-channel feature blocks included: [`Role::Features128`]);
/// after the regression (the refinement network), F(4x4, 3x3). These keep the network's outputs
/// within the bounds it is tested to against PyTorch and against the CPU reference graph, on
/// Mesa's lavapipe and on SwiftShader: the larger float error of F(4, 3) is benign along two
/// axes of the cost filtering and after the regression, but not on the 2D layers the cost
/// volume is built from (docs/performance.md has the measurements). The other settings of
/// `policy` run every layer on the direct kernel, at F(2) or at F(4) ([`Winograd`]).
pub fn choose(cw: &ConvWeights, spec: &ConvSpec, slabs: &Slabs, role: Role, policy: Winograd) -> Option<Variant> {
    // tiny channel counts: the transforms' loads and stores outweigh the multiplies saved
    if cw.cin < 16 || cw.cout < 16 {
        return None;
    }
    use Variant::*;
    let candidates: &[Variant] = match (cw.k, policy, role) {
        (_, Winograd::Off, _) => &[],
        ([3, 3, 3], Winograd::F2, _) => &[F2x2x2],
        ([3, 3, 3], Winograd::F4, _) => &[F4x4x4, F2x2x2],
        ([3, 3, 3], Winograd::Default, _) => &[F2x4x4, F2x2x2],
        ([1, 3, 3], Winograd::F2, _) | ([1, 3, 3], Winograd::Default, Role::BeforeRegression | Role::Features128) => &[F2x2],
        ([1, 3, 3], _, _) => &[F4x4, F2x2],
        _ => &[],
    };
    candidates.iter().copied().find(|&v| unsupported(cw, spec, v, slabs).is_none())
}

