// Fused disparity regression (Eq. 1, table rows 63-64). Rust side: src/ops/regression.rs;
// CPU reference: reference::regression.
//
// Input: a cost of C channels x P planes x h x w. Output: C channels x 1 x H x W, for N
// disparities: the cost upsampled trilinearly to N x H x W (align_corners=False: per axis,
// src = max((i + 0.5) * in / out - 0.5, 0), i0 = floor(src) clamped to in - 1,
// i1 = min(i0 + 1, in - 1), weight of i1 = src - i0), then softmax over d of -cost and the
// expectation sum_d d * p(d). Nothing of the N x H x W volume is stored: one invocation
// walks the N disparities of one pixel (one channel group), keeping only the two bilinear
// plane values its D-interpolation needs and the online-softmax state.
//
// Online softmax: the running maximum is taken over the bilinear plane values (the nodes
// of the D-interpolation) as they are loaded. Every sample is a convex combination of two
// loaded nodes, so it never exceeds the running maximum: one exp per sample, and one
// rescale of the sums per node. (All of a pixel's terms could underflow only if adjacent
// planes of -cost differed by more than about 87 / (smallest weight of a node), i.e.
// about 700 at x4 upsampling; network costs are far from that.)
//
// Layout (see src/tensor.rs): input group g at plane k in layer (in group + g) * P + k.

struct Params {
    // w, h, P, input group offset
    src: vec4<u32>,
    // W, H, N, output group offset
    dst: vec4<u32>,
    // scale P / N, h / H, w / W, 0
    scale: vec4<f32>,
    // output channels, 0, 0, 0
    c: vec4<u32>,
}

@group(0) @binding(0) var cost: texture_3d<f32>;
@group(0) @binding(1) var<uniform> p: Params;
@group(0) @binding(2) var dst: texture_storage_3d<rgba32float, write>;

struct Lerp {
    i0: u32,
    i1: u32,
    l: f32,
}

fn lerp_of(i: u32, scale: f32, n_in: u32) -> Lerp {
    let src = max((f32(i) + 0.5) * scale - 0.5, 0.0);
    let i0 = min(u32(src), n_in - 1u);
    return Lerp(i0, min(i0 + 1u, n_in - 1u), src - f32(i0));
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let g = gid.z;
    if (x >= p.dst.x || y >= p.dst.y) {
        return;
    }
    let planes = p.src.z;
    let n = p.dst.z;
    let lx = lerp_of(x, p.scale.z, p.src.x);
    let ly = lerp_of(y, p.scale.y, p.src.y);
    let base = (p.src.w + g) * planes;
    // bilinear weights of the four source texels
    let w00 = (1.0 - ly.l) * (1.0 - lx.l);
    let w01 = (1.0 - ly.l) * lx.l;
    let w10 = ly.l * (1.0 - lx.l);
    let w11 = ly.l * lx.l;

    var k0 = 0u;
    var c0 = w00 * textureLoad(cost, vec3<u32>(lx.i0, ly.i0, base), 0)
           + w01 * textureLoad(cost, vec3<u32>(lx.i1, ly.i0, base), 0)
           + w10 * textureLoad(cost, vec3<u32>(lx.i0, ly.i1, base), 0)
           + w11 * textureLoad(cost, vec3<u32>(lx.i1, ly.i1, base), 0);
    var c1 = c0;
    if (planes > 1u) {
        let z = base + 1u;
        c1 = w00 * textureLoad(cost, vec3<u32>(lx.i0, ly.i0, z), 0)
           + w01 * textureLoad(cost, vec3<u32>(lx.i1, ly.i0, z), 0)
           + w10 * textureLoad(cost, vec3<u32>(lx.i0, ly.i1, z), 0)
           + w11 * textureLoad(cost, vec3<u32>(lx.i1, ly.i1, z), 0);
    }
    var m = max(-c0, -c1);
    var s = vec4<f32>(0.0);
    var t = vec4<f32>(0.0);
    for (var i = 0u; i < n; i++) {
        let ld = lerp_of(i, p.scale.x, planes);
        while (k0 < ld.i0) {
            k0 += 1u;
            c0 = c1;
            let z = base + min(k0 + 1u, planes - 1u);
            c1 = w00 * textureLoad(cost, vec3<u32>(lx.i0, ly.i0, z), 0)
               + w01 * textureLoad(cost, vec3<u32>(lx.i1, ly.i0, z), 0)
               + w10 * textureLoad(cost, vec3<u32>(lx.i0, ly.i1, z), 0)
               + w11 * textureLoad(cost, vec3<u32>(lx.i1, ly.i1, z), 0);
            let mn = max(m, -c1);
            let r = exp(m - mn);
            s *= r;
            t *= r;
            m = mn;
        }
        // ld.i1 is k0 + 1 (or k0 at the last plane, where c1 == c0)
        let v = (1.0 - ld.l) * c0 + ld.l * c1;
        let e = exp(-v - m);
        s += e;
        t += f32(i) * e;
    }
    let ch = vec4<u32>(4u * g) + vec4<u32>(0u, 1u, 2u, 3u);
    let out = select(vec4<f32>(0.0), t / s, ch < vec4<u32>(p.c.x));
    textureStore(dst, vec3<u32>(x, y, p.dst.w + g), out);
}
