// Horizontal warp W(X, D)(y, x) = X(y, x - D(y, x)), bilinear in x, with the sample
// position clamped to the border (weights-tools/stereodrnet.py `warp`):
//   xs = clamp(x - D, 0, W - 1); x0 = floor(xs); x1 = min(x0 + 1, W - 1); f = xs - x0;
//   out = (1 - f) * X(y, x0) + f * X(y, x1).
// Rust side: src/ops/warp.rs; CPU reference: reference::warp.
//
// X is any channel range of a 2D map (it may start at any channel: a 3-channel image, or
// channel 1 of the 2-channel disparity); D is one channel of a map of the same size.
// Layout (see src/tensor.rs): 2D maps, group g in layer g.
// One invocation = one output texel (x, y, output group og = gid.z).

struct Params {
    // W, H, output channels, output group offset
    size: vec4<u32>,
    // X: first channel, texture layers; D: channel, 0
    src: vec4<u32>,
}

@group(0) @binding(0) var xt: texture_3d<f32>;
@group(0) @binding(1) var dt: texture_3d<f32>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var dst: texture_storage_3d<rgba32float, write>;

// Channels c0 + 4 og .. + 3 of X at (x, y) (2D map: layer = group); an unaligned range reads
// two texels and shifts lanes; layers past the last are clamped (those lanes are masked).
fn fetch(c0: u32, layers: u32, og: u32, x: u32, y: u32) -> vec4<f32> {
    let c = c0 + 4u * og;
    let g = c / 4u;
    let s = c % 4u;
    let lo = textureLoad(xt, vec3<u32>(x, y, min(g, layers - 1u)), 0);
    if (s == 0u) {
        return lo;
    }
    let hi = textureLoad(xt, vec3<u32>(x, y, min(g + 1u, layers - 1u)), 0);
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let i = s + j;
        v[j] = select(lo[i & 3u], hi[i & 3u], i >= 4u);
    }
    return v;
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let w = p.size.x;
    let og = gid.z;
    if (x >= w || y >= p.size.y) {
        return;
    }
    let dch = p.src.z;
    let disp = textureLoad(dt, vec3<u32>(x, y, dch / 4u), 0)[dch % 4u];
    let xs = clamp(f32(x) - disp, 0.0, f32(w - 1u));
    let x0f = floor(xs);
    let f = xs - x0f;
    let x0 = u32(x0f);
    let x1 = min(x0 + 1u, w - 1u);
    let v = (1.0 - f) * fetch(p.src.x, p.src.y, og, x0, y) + f * fetch(p.src.x, p.src.y, og, x1, y);
    let ch = vec4<u32>(4u * og) + vec4<u32>(0u, 1u, 2u, 3u);
    textureStore(dst, vec3<u32>(x, y, p.size.w + og), select(vec4<f32>(0.0), v, ch < vec4<u32>(p.size.z)));
}
