// Horizontal warp W(X, D)(y, x) = X(y, x - D(y, x)), bilinear in x, with the sample
// position clamped to the border (weights-tools/drnet_tools/stereodrnet.py `warp`):
//   xs = clamp(x - D, 0, W - 1); x0 = floor(xs); x1 = min(x0 + 1, W - 1); f = xs - x0;
//   out = (1 - f) * X(y, x0) + f * X(y, x1).
// Rust side: src/ops/warp.rs; CPU reference: reference::warp.
//
// X is any channel range of a 2D map (it may start at any channel: a 3-channel image, or
// channel 1 of the 2-channel disparity); D is one channel of a map of the same size.
// Layout (see src/gpu/tensor.rs): 2D maps, group g in layer g.
// One invocation = one output texel (x, y, output group og = gid.z).

// Params comes from src/ops/warp.rs.

@group(0) @binding(0) var xt: texture_3d<f32>;
@group(0) @binding(1) var dt: texture_3d<f32>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var dst: texture_storage_3d<rgba32float, write>;

// #include tensor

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
    let v = (1.0 - f) * fetch(xt, p.src.x, p.src.y, og, x0, y, 0u, 1u) + f * fetch(xt, p.src.x, p.src.y, og, x1, y, 0u, 1u);
    textureStore(dst, vec3<u32>(x, y, p.size.w + og), mask(v, og, p.size.z));
}
