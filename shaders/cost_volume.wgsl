// Cost volume by subtraction for both views (table row 36). Rust side: src/ops/cost_volume.rs;
// CPU reference: reference::cost_volume.
//
// Input: fL, fR, C channels each, 2D maps (D = 1). Output: 2C channels x P planes:
//   channel c < C,  plane d: fL(c, y, x) - fR(c, y, x - d), 0 where x - d < 0
//   channel C + c,  plane d: fR(c, y, x) - fL(c, y, x + d), 0 where x + d >= W
// Layout (see src/gpu/tensor.rs): output group g at plane d in layer (out group + g) * P + d.
//
// One invocation = one output group og at one pixel, looping over the P planes (its fixed
// operand is fetched once). When C is a multiple of four, output groups map to input
// groups; otherwise each lane gathers its own channel.

// Params comes from src/ops/cost_volume.rs.

@group(0) @binding(0) var fl: texture_3d<f32>;
@group(0) @binding(1) var fr: texture_3d<f32>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var dst: texture_storage_3d<rgba32float, write>;

// Channel `ch` of a feature map at (x, y); x is in range.
fn ch_l(ch: u32, x: u32, y: u32) -> f32 {
    return textureLoad(fl, vec3<u32>(x, y, p.io.x + ch / 4u), 0)[ch % 4u];
}
fn ch_r(ch: u32, x: u32, y: u32) -> f32 {
    return textureLoad(fr, vec3<u32>(x, y, p.io.y + ch / 4u), 0)[ch % 4u];
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let w = p.size.x;
    let planes = p.size.z;
    let c = p.size.w;
    let og = gid.z;
    if (x >= w || y >= p.size.y || og >= p.io.w) {
        return;
    }
    let out_base = (p.io.z + og) * planes;
    if (c % 4u == 0u) {
        let c4 = c / 4u;
        if (og < c4) {
            // left half: fL(x) - fR(x - d)
            let a = textureLoad(fl, vec3<u32>(x, y, p.io.x + og), 0);
            for (var d = 0u; d < planes; d++) {
                var v = vec4<f32>(0.0);
                if (d <= x) {
                    v = a - textureLoad(fr, vec3<u32>(x - d, y, p.io.y + og), 0);
                }
                textureStore(dst, vec3<u32>(x, y, out_base + d), v);
            }
        } else {
            // right half: fR(x) - fL(x + d)
            let g = og - c4;
            let a = textureLoad(fr, vec3<u32>(x, y, p.io.y + g), 0);
            for (var d = 0u; d < planes; d++) {
                var v = vec4<f32>(0.0);
                if (x + d < w) {
                    v = a - textureLoad(fl, vec3<u32>(x + d, y, p.io.x + g), 0);
                }
                textureStore(dst, vec3<u32>(x, y, out_base + d), v);
            }
        }
        return;
    }
    // any C: per-lane gather
    for (var d = 0u; d < planes; d++) {
        var v = vec4<f32>(0.0);
        for (var j = 0u; j < 4u; j++) {
            let o = 4u * og + j;
            if (o < c) {
                if (d <= x) {
                    v[j] = ch_l(o, x, y) - ch_r(o, x - d, y);
                }
            } else if (o < 2u * c) {
                if (x + d < w) {
                    v[j] = ch_r(o - c, x, y) - ch_l(o - c, x + d, y);
                }
            }
        }
        textureStore(dst, vec3<u32>(x, y, out_base + d), v);
    }
}
