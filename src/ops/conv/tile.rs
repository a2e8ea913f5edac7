// The convolution kernel's register tile, shared by the build script (which unrolls it into
// `shaders/conv.wgsl.in`) and `ops::conv::kernel` (which dispatches it): one invocation computes
// `MAX_OC4` groups of four output channels at `XT` consecutive x positions.

/// Output x positions per invocation.
pub const XT: u32 = 8;
/// Most output channel groups one invocation computes.
pub const MAX_OC4: u32 = 4;
