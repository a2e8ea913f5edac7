// Rows 36-37 fused: the first cost-filtering convolution (3x3x3, stride 1, padding 1) of the
// cost volume by subtraction, from 2D maps of the features (src/ops/cost_conv.rs makes them
// and derives the algebra; CPU reference: reference::cost_volume then reference::conv).
//
// The volume's two halves at plane d' and column x' are fL(x') - fR(x' - d') (where x' >= d')
// and fR(x') - fL(x' + d') (where x' + d' < W). For an output voxel (d, y, x) call the first
// half's sum of taps A and the second's B; u = x - d, v = x + d.
// - A = 0 when u <= -3 (no tap reaches x' >= d'); when u >= 2, 1 <= d <= P - 2 and
//   x <= W - 2 every tap is inside the volume and the mask, and A = PA(y, x) - Q(y, u);
//   otherwise A is summed tap by tap from the per-(kd, kx) maps A1, A2.
// - B = 0 when v >= W + 2; when v <= W - 3, 1 <= d <= P - 2 and x >= 1, B = RB(y, x) - S(y, v);
//   otherwise B is summed from the per-(kd, kx) maps B1, B2.
//
// Maps (`cout` channels each, W x H), in two textures: those made from fL (PA, S, A1[9],
// B2[9] at map index 0, 1, 2 + k, 11 + k for k = kd * 3 + kx) and those made from fR (RB, Q,
// A2[9], B1[9], the same indices). Map m, output group og is layer io.x + m * G + og of the
// first, rb.x + m * G + og of the second.
//
// One invocation = one output group at one pixel, looping over the P planes (its PA and RB
// are fetched once). A workgroup covers 8 x 8 pixels; lanes 0..7 (one subgroup on CPU drivers)
// share a row, so the tap-by-tap sums run only in the subgroups that have a border voxel.

// Params comes from src/ops/cost_conv.rs.

@group(0) @binding(0) var maps_l: texture_3d<f32>;
@group(0) @binding(1) var dst: texture_storage_3d<rgba32float, write>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var<uniform> bias: array<vec4<f32>, 64>;
@group(0) @binding(4) var maps_r: texture_3d<f32>;

// in maps_l
const PA: u32 = 0u;
const S: u32 = 1u;
const A1: u32 = 2u;
const B2: u32 = 11u;
// in maps_r
const RB: u32 = 0u;
const Q: u32 = 1u;
const A2: u32 = 2u;
const B1: u32 = 11u;

// map `m` of maps_l (ml) or maps_r (mr), output group `og`, column x (clamped: callers mask
// what they read out of range)
fn ml(m: u32, og: u32, x: i32, y: u32) -> vec4<f32> {
    let c = u32(clamp(x, 0, i32(p.size.x) - 1));
    return textureLoad(maps_l, vec3<u32>(c, y, p.io.x + m * p.size.w + og), 0);
}
fn mr(m: u32, og: u32, x: i32, y: u32) -> vec4<f32> {
    let c = u32(clamp(x, 0, i32(p.size.x) - 1));
    return textureLoad(maps_r, vec3<u32>(c, y, p.rb.x + m * p.size.w + og), 0);
}

fn any_lane(c: bool) -> bool {
// #if SUBGROUPS
    return subgroupAny(c);
// #else
    return c;
// #endif
}

// A tap by tap: the taps whose voxel (d + kd - 1, x + kx - 1) is in the volume with x' >= d'
fn exact_a(og: u32, x: i32, y: u32, d: i32) -> vec4<f32> {
    let w = i32(p.size.x);
    let planes = i32(p.size.z);
    var s = vec4<f32>(0.0);
    for (var kd = 0; kd < 3; kd++) {
        let dd = d + kd - 1;
        for (var kx = 0; kx < 3; kx++) {
            let xx = x + kx - 1;
            let ok = dd >= 0 && dd < planes && xx >= 0 && xx < w && xx >= dd;
            let k = u32(kd * 3 + kx);
            s += select(vec4<f32>(0.0), ml(A1 + k, og, xx, y) - mr(A2 + k, og, xx - dd, y), ok);
        }
    }
    return s;
}

// B tap by tap: the taps whose voxel is in the volume with x' + d' < W
fn exact_b(og: u32, x: i32, y: u32, d: i32) -> vec4<f32> {
    let w = i32(p.size.x);
    let planes = i32(p.size.z);
    var s = vec4<f32>(0.0);
    for (var kd = 0; kd < 3; kd++) {
        let dd = d + kd - 1;
        for (var kx = 0; kx < 3; kx++) {
            let xx = x + kx - 1;
            let ok = dd >= 0 && dd < planes && xx >= 0 && xx + dd < w;
            let k = u32(kd * 3 + kx);
            s += select(vec4<f32>(0.0), mr(B1 + k, og, xx, y) - ml(B2 + k, og, xx + dd, y), ok);
        }
    }
    return s;
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let xu = wg.x * 8u + (li & 7u);
    let yu = wg.y * 8u + (li >> 3u);
    let og = wg.z;
    let inside = xu < p.size.x && yu < p.size.y;
    // lanes outside the output compute on clamped coordinates and store nothing (no early
    // return: the subgroup vote below needs every lane)
    let y = min(yu, p.size.y - 1u);
    let x = i32(min(xu, p.size.x - 1u));
    let w = i32(p.size.x);
    let planes = i32(p.size.z);
    let pa = ml(PA, og, x, y);
    let rb = mr(RB, og, x, y);
    let b0 = bias[og];
    let base = (p.io.y + og) * p.size.z;
    for (var d = 0; d < planes; d++) {
        let u = x - d;
        let v = x + d;
        let mid = d >= 1 && d <= planes - 2;
        let full_a = mid && u >= 2 && x <= w - 2;
        let part_a = !full_a && u >= -2;
        var a = select(vec4<f32>(0.0), pa - mr(Q, og, u, y), full_a);
        if (any_lane(part_a)) {
            a = select(a, exact_a(og, x, y, d), part_a);
        }
        let full_b = mid && v <= w - 3 && x >= 1;
        let part_b = !full_b && v <= w + 1;
        var b = select(vec4<f32>(0.0), rb - ml(S, og, v, y), full_b);
        if (any_lane(part_b)) {
            b = select(b, exact_b(og, x, y, d), part_b);
        }
        var o = b0 + a + b;
        if (p.io.z != 0u) {
            o = max(o, vec4<f32>(0.0));
        }
        if (inside) {
            textureStore(dst, vec3<u32>(xu, yu, base + u32(d)), o);
        }
    }
}
