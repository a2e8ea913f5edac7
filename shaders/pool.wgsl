// Average pooling: k x k box, stride 1, same-size output (separable: a horizontal pass into
// a scratch tensor, then a vertical pass), and the global average of a map broadcast back
// to every pixel (a per-group reduction, then a broadcast). Rust side: src/ops/pool.rs;
// CPU reference: reference::pool.
//
// Edge rule (PyTorch's AvgPool2d(k, 1, k // 2, count_include_pad=False)): the window is
// clipped to the image and the sum is divided by the number of in-image pixels, which for
// a clipped box is (pixels in x) * (pixels in y). The horizontal pass writes the sum over
// the in-image x window; the vertical pass sums those and divides by nx * ny.
//
// Layout (see src/gpu/tensor.rs): rgba32float 3D textures, group g at depth z in layer g*D + z.
// Box passes: one invocation per texel (x, y, gid.z = group * D + z).

// Params comes from src/ops/pool.rs.

@group(0) @binding(0) var src: texture_3d<f32>;
@group(0) @binding(1) var<uniform> p: Params;
@group(0) @binding(2) var dst: texture_storage_3d<rgba32float, write>;
@group(0) @binding(3) var<storage, read_write> means: array<vec4<f32>>;

// #include tensor

@compute @workgroup_size(8, 8, 1)
fn box_h(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let w = p.size.x;
    let d = p.size.z;
    if (x >= w || y >= p.size.y) {
        return;
    }
    let g = gid.z / d;
    let z = gid.z % d;
    let r = p.io.z;
    let layer = (p.io.x + g) * d + z;
    let x0 = max(i32(x) - i32(r), 0);
    let x1 = min(x + r, w - 1u);
    var s = vec4<f32>(0.0);
    for (var xi = u32(x0); xi <= x1; xi++) {
        s += textureLoad(src, vec3<u32>(xi, y, layer), 0);
    }
    textureStore(dst, vec3<u32>(x, y, (p.io.y + g) * d + z), s);
}

@compute @workgroup_size(8, 8, 1)
fn box_v(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let w = p.size.x;
    let h = p.size.y;
    let d = p.size.z;
    if (x >= w || y >= h) {
        return;
    }
    let g = gid.z / d;
    let z = gid.z % d;
    let r = p.io.z;
    let layer = (p.io.x + g) * d + z;
    let y0 = u32(max(i32(y) - i32(r), 0));
    let y1 = min(y + r, h - 1u);
    var s = vec4<f32>(0.0);
    for (var yi = y0; yi <= y1; yi++) {
        s += textureLoad(src, vec3<u32>(x, yi, layer), 0);
    }
    let nx = min(x + r, w - 1u) - u32(max(i32(x) - i32(r), 0)) + 1u;
    let ny = y1 - y0 + 1u;
    let v = s / f32(nx * ny);
    textureStore(dst, vec3<u32>(x, y, (p.io.y + g) * d + z), mask(v, g, p.size.w));
}

// ---------------------------------------------------------------- global average
// gap_reduce: one workgroup per channel group (workgroup id x = group), 256 invocations
// each summing a strided share of the H x W pixels, then a tree in workgroup memory.
// means[g] = the mean of group g.

const RED: u32 = 256u;
var<workgroup> part: array<vec4<f32>, RED>;

@compute @workgroup_size(256, 1, 1)
fn gap_reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let g = wid.x;
    let w = p.size.x;
    let n = w * p.size.y;
    let layer = p.io.x + g;
    var s = vec4<f32>(0.0);
    for (var i = li; i < n; i += RED) {
        s += textureLoad(src, vec3<u32>(i % w, i / w, layer), 0);
    }
    part[li] = s;
    workgroupBarrier();
    for (var k = RED / 2u; k > 0u; k = k / 2u) {
        if (li < k) {
            part[li] += part[li + k];
        }
        workgroupBarrier();
    }
    if (li == 0u) {
        means[g] = part[0] / f32(n);
    }
}

@compute @workgroup_size(8, 8, 1)
fn gap_broadcast(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    if (x >= p.size.x || y >= p.size.y) {
        return;
    }
    let g = gid.z;
    textureStore(dst, vec3<u32>(x, y, p.io.y + g), mask(means[g], g, p.size.w));
}
