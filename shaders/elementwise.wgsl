// Element-wise kernels on channel ranges of tensors, and a channel concat/copy at any
// channel alignment. Rust side: src/ops/elementwise.rs; CPU reference: reference::elementwise.
//
// Layout (see src/tensor.rs): rgba32float 3D textures, channel group g at depth z in layer
// g * D + z. Inputs are channel ranges that may start at any channel (an unaligned range
// reads two texels and shifts lanes); the output is a View (starts at a multiple of four)
// and every texel of it is written whole, lanes past its channel count as 0.
//
// One invocation = one output texel (x, y, output group og at depth z); gid.z = og * D + z.

const M_COPY: u32 = 0u;
const M_RELU: u32 = 1u;
const M_SIGMOID: u32 = 2u;
const M_ADD: u32 = 3u;
const M_ABSDIFF: u32 = 4u;
const M_ADD_RELU: u32 = 5u;

struct Params {
    // W, H, D, output channels
    size: vec4<u32>,
    // output group offset, mode, 0, 0
    io: vec4<u32>,
    // operand a: first channel, texture layers, 0, 0
    a: vec4<u32>,
    // operand b: first channel, texture layers, 0, 0
    b: vec4<u32>,
}

@group(0) @binding(0) var ta: texture_3d<f32>;
@group(0) @binding(1) var tb: texture_3d<f32>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var dst: texture_storage_3d<rgba32float, write>;

// Channels c0 + 4 og .. c0 + 4 og + 3 of `t` (D planes, `layers` layers) at (x, y, z).
// Lanes past the tensor's last group read a clamped layer; the caller masks them.
fn fetch(t: texture_3d<f32>, c0: u32, layers: u32, og: u32, x: u32, y: u32, z: u32, d: u32) -> vec4<f32> {
    let c = c0 + 4u * og;
    let g = c / 4u;
    let s = c % 4u;
    let lo = textureLoad(t, vec3<u32>(x, y, min(g * d + z, layers - 1u)), 0);
    if (s == 0u) {
        return lo;
    }
    let hi = textureLoad(t, vec3<u32>(x, y, min((g + 1u) * d + z, layers - 1u)), 0);
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let i = s + j;
        v[j] = select(lo[i & 3u], hi[i & 3u], i >= 4u);
    }
    return v;
}

// Zero the lanes of group og that lie past `c` channels.
fn mask(v: vec4<f32>, og: u32, c: u32) -> vec4<f32> {
    let ch = vec4<u32>(4u * og) + vec4<u32>(0u, 1u, 2u, 3u);
    return select(vec4<f32>(0.0), v, ch < vec4<u32>(c));
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let d = p.size.z;
    if (x >= p.size.x || y >= p.size.y) {
        return;
    }
    let og = gid.z / d;
    let z = gid.z % d;
    let a = fetch(ta, p.a.x, p.a.y, og, x, y, z, d);
    var v = a;
    let mode = p.io.y;
    if (mode >= M_ADD) {
        let b = fetch(tb, p.b.x, p.b.y, og, x, y, z, d);
        if (mode == M_ADD) {
            v = a + b;
        } else if (mode == M_ABSDIFF) {
            v = abs(a - b);
        } else {
            v = max(a + b, vec4<f32>(0.0));
        }
    } else if (mode == M_RELU) {
        v = max(a, vec4<f32>(0.0));
    } else if (mode == M_SIGMOID) {
        v = 1.0 / (1.0 + exp(-a));
    }
    textureStore(dst, vec3<u32>(x, y, (p.io.x + og) * d + z), mask(v, og, p.size.w));
}

// ---------------------------------------------------------------- concat
// Output channel o (relative to the output view) comes from the part k with
// dst0_k <= o < dst0_k + n_k: channel src0_k + o - dst0_k of source texture tex_k.

struct ConcatParams {
    // W, H, D, output channels
    size: vec4<u32>,
    // output group offset, number of parts, 0, 0
    io: vec4<u32>,
    // parts: source texture index (0..3), first source channel, first output channel, count
    part: array<vec4<u32>, 8>,
}

// sources 0 and 1 are `ta` and `tb`
@group(0) @binding(4) var s2: texture_3d<f32>;
@group(0) @binding(5) var s3: texture_3d<f32>;
@group(0) @binding(6) var<uniform> q: ConcatParams;

fn lane(k: u32, ch: u32, x: u32, y: u32, z: u32, d: u32) -> f32 {
    let pos = vec3<u32>(x, y, (ch / 4u) * d + z);
    let j = ch % 4u;
    switch k {
        case 0u: { return textureLoad(ta, pos, 0)[j]; }
        case 1u: { return textureLoad(tb, pos, 0)[j]; }
        case 2u: { return textureLoad(s2, pos, 0)[j]; }
        default: { return textureLoad(s3, pos, 0)[j]; }
    }
}

@compute @workgroup_size(8, 8, 1)
fn concat(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let d = q.size.z;
    if (x >= q.size.x || y >= q.size.y) {
        return;
    }
    let og = gid.z / d;
    let z = gid.z % d;
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let o = 4u * og + j;
        if (o >= q.size.w) {
            break;
        }
        for (var k = 0u; k < q.io.y; k++) {
            let pt = q.part[k];
            if (o >= pt.z && o < pt.z + pt.w) {
                v[j] = lane(pt.x, pt.y + o - pt.z, x, y, z, d);
                break;
            }
        }
    }
    textureStore(dst, vec3<u32>(x, y, (q.io.x + og) * d + z), v);
}
