// Element-wise kernels on channel ranges of tensors, and a channel concat/copy at any
// channel alignment. Rust side: src/ops/elementwise.rs; CPU reference: reference::elementwise.
//
// Layout (see src/gpu/tensor.rs): rgba32float 3D textures, channel group g at depth z in layer
// g * D + z. Inputs are channel ranges that may start at any channel (an unaligned range
// reads two texels and shifts lanes); the output is a View (starts at a multiple of four)
// and every texel of it is written whole, lanes past its channel count as 0.
//
// One invocation = one output texel (x, y, output group og at depth z); gid.z = og * D + z.

// Params, ConcatParams and the M_* modes come from src/ops/elementwise.rs.

@group(0) @binding(0) var ta: texture_3d<f32>;
@group(0) @binding(1) var tb: texture_3d<f32>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var dst: texture_storage_3d<rgba32float, write>;

// #include tensor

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
