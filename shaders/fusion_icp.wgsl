// Camera tracking (src/fusion/tracking.rs): KinectFusion's point-to-plane ICP with projective
// data association. Per frame: `bilateral` filters the depth (for tracking only) into level 0 of
// a pyramid, `downsample` halves it twice, `vertex_normal` makes each level's camera-frame
// vertex and normal maps. Per iteration: `reduce` finds each pixel's correspondence in the model
// maps (the volume's raycast from the previous pose), gates it by distance and normal angle and
// sums the 6x6 normal equations per workgroup; `finish` adds the workgroups' sums. The CPU
// reference (fusion::tracking::reference) evaluates the same f32 expressions in the same order.
//
// Maps are 4-channel tensors (rgba32float, src/gpu/tensor.rs), one layer:
//   depth level: depth in metres in .x (0: invalid)
//   frame vertex: camera-frame x, y, z, 1 (all 0 where invalid)
//   frame normal: camera-frame unit normal towards the camera, 1 (all 0 where invalid)
//   model vertex: world x, y, z, camera depth (the raycast's: depth 0 where no hit)
//   model normal: world unit normal (NaN where unknown)
//   frame intensity: the level's luminance in .x (0..1)
//   reference: the last fused frame's level image: I, dI/du, dI/dv, 1 (0: no gradient)
// The sums (32 f32): J J^T's upper triangle row by row (21), J r (6), r^2, inliers, candidates
// (pixels whose model pixel is known), valid pixels, 0. With the photometric term on, an inlier
// adds its weighted photometric row to J J^T and J r (r^2 stays the point-to-plane residual's):
// the reduction's PHOTOMETRIC variant, a pipeline of its own, so that the choice is no branch on
// a uniform (a CPU driver that inlines such uniforms compiles a variant per value, for minutes).

// Params comes from src/fusion/tracking.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> depth_in: array<f32>;
@group(0) @binding(2) var depth_out: texture_storage_3d<rgba32float, write>;
@group(0) @binding(3) var depth_fine: texture_3d<f32>;
@group(0) @binding(4) var depth_level: texture_3d<f32>;
@group(0) @binding(5) var out_vertex: texture_storage_3d<rgba32float, write>;
@group(0) @binding(6) var out_normal: texture_storage_3d<rgba32float, write>;
@group(0) @binding(7) var frame_vertex: texture_3d<f32>;
@group(0) @binding(8) var frame_normal: texture_3d<f32>;
@group(0) @binding(9) var model_vertex: texture_3d<f32>;
@group(0) @binding(10) var model_normal: texture_3d<f32>;
@group(0) @binding(11) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(12) var<storage, read> partials_in: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read_write> sums: array<vec4<f32>>;
// #if PHOTOMETRIC
@group(0) @binding(14) var frame_intensity: texture_3d<f32>;
@group(0) @binding(15) var reference: texture_3d<f32>;
// #endif

// Finite by its bits (a compiler may assume comparisons never see NaN).
fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn valid_depth(d: f32) -> bool {
    return finite(d) && d > 0.0 && d >= p.bilat.z && d <= p.bilat.w;
}

// Level 0: the bilateral filter of the frame's depth over a (2 r + 1)^2 window, weights
// exp(-(dx^2 + dy^2) / (2 ss^2) - dz^2 / (2 (sd d0)^2)) over the valid neighbours; invalid
// pixels stay invalid (0).
@compute @workgroup_size(8, 8, 1)
fn bilateral(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w = p.size.x;
    let h = p.size.y;
    if (gid.x >= w || gid.y >= h) {
        return;
    }
    let d0 = depth_in[gid.y * w + gid.x];
    var out = 0.0;
    if (valid_depth(d0)) {
        let r = i32(p.misc.x);
        let ss = p.bilat.x;
        let sd = p.bilat.y * d0;
        let is2 = 1.0 / (2.0 * ss * ss);
        let id2 = 1.0 / (2.0 * sd * sd);
        var num = 0.0;
        var den = 0.0;
        for (var dy = -r; dy <= r; dy++) {
            let y = i32(gid.y) + dy;
            if (y < 0 || y >= i32(h)) {
                continue;
            }
            for (var dx = -r; dx <= r; dx++) {
                let x = i32(gid.x) + dx;
                if (x < 0 || x >= i32(w)) {
                    continue;
                }
                let d = depth_in[u32(y) * w + u32(x)];
                if (!valid_depth(d)) {
                    continue;
                }
                let dz = d - d0;
                let wt = exp(-f32(dx * dx + dy * dy) * is2 - dz * dz * id2);
                num += wt * d;
                den += wt;
            }
        }
        out = num / den;
    }
    textureStore(depth_out, vec3<u32>(gid.x, gid.y, 0u), vec4<f32>(out, 0.0, 0.0, 0.0));
}

// Level l + 1 from level l (depth_fine): the mean of the 2x2 block's valid depths within
// 3 sd dmin of the block's nearest one dmin (so no depth is averaged across an edge).
@compute @workgroup_size(8, 8, 1)
fn downsample(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.size.x || gid.y >= p.size.y) {
        return;
    }
    var d: array<f32, 4>;
    var dmin = 0.0;
    for (var i = 0u; i < 4u; i++) {
        d[i] = textureLoad(depth_fine, vec3<u32>(2u * gid.x + (i & 1u), 2u * gid.y + (i >> 1u), 0u), 0).x;
        if (d[i] > 0.0 && (dmin == 0.0 || d[i] < dmin)) {
            dmin = d[i];
        }
    }
    var out = 0.0;
    if (dmin > 0.0) {
        let thr = 3.0 * p.bilat.y * dmin;
        var sum = 0.0;
        var n = 0.0;
        for (var i = 0u; i < 4u; i++) {
            if (d[i] > 0.0 && d[i] - dmin <= thr) {
                sum += d[i];
                n += 1.0;
            }
        }
        out = sum / n;
    }
    textureStore(depth_out, vec3<u32>(gid.x, gid.y, 0u), vec4<f32>(out, 0.0, 0.0, 0.0));
}

// The camera-frame point of pixel (x, y) of the level, w = 1; all 0 where the depth is invalid.
fn level_vertex(x: u32, y: u32) -> vec4<f32> {
    let d = textureLoad(depth_level, vec3<u32>(x, y, 0u), 0).x;
    if (d <= 0.0) {
        return vec4<f32>(0.0);
    }
    let rx = (f32(x) - p.intr.z) / p.intr.x;
    let ry = (f32(y) - p.intr.w) / p.intr.y;
    return vec4<f32>(rx * d, ry * d, d, 1.0);
}

// Vertex map, and the normal cross(V(x, y+1) - V, V(x+1, y) - V) normalised (it points towards
// the camera), where the pixel and both neighbours are valid.
@compute @workgroup_size(8, 8, 1)
fn vertex_normal(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w = p.size.x;
    let h = p.size.y;
    if (gid.x >= w || gid.y >= h) {
        return;
    }
    let v0 = level_vertex(gid.x, gid.y);
    var n = vec4<f32>(0.0);
    if (v0.w > 0.0 && gid.x + 1u < w && gid.y + 1u < h) {
        let vx = level_vertex(gid.x + 1u, gid.y);
        let vy = level_vertex(gid.x, gid.y + 1u);
        if (vx.w > 0.0 && vy.w > 0.0) {
            let a = vy.xyz - v0.xyz;
            let b = vx.xyz - v0.xyz;
            let c = vec3<f32>(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
            let len = sqrt(c.x * c.x + c.y * c.y + c.z * c.z);
            if (len > 0.0) {
                n = vec4<f32>(c.x / len, c.y / len, c.z / len, 1.0);
            }
        }
    }
    textureStore(out_vertex, vec3<u32>(gid.x, gid.y, 0u), v0);
    textureStore(out_normal, vec3<u32>(gid.x, gid.y, 0u), n);
}

// #include rigid

fn cross3(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

fn dot3(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

// One invocation's running sums (32 values, see the top of the file), in registers.
var<private> acc: array<vec4<f32>, 8>;

// Pixel i's contribution: its correspondence, the gates, then J = (cross(q, n_m), n_m) with
// q = p_w - centre and r = n_m . (p_w - v_m).
fn accumulate(i: u32) {
    let x = i % p.size.x;
    let y = i / p.size.x;
    let fv = textureLoad(frame_vertex, vec3<u32>(x, y, 0u), 0);
    let fnr = textureLoad(frame_normal, vec3<u32>(x, y, 0u), 0);
    if (fv.w == 0.0 || fnr.w == 0.0) {
        return;
    }
    acc[7].z += 1.0;
    let pw = transform(p.t_est, fv.xyz);
    let nw = rotate(p.t_est, fnr.xyz);
    let pm = transform(p.t_model, pw);
    if (pm.z <= 0.0) {
        return;
    }
    let u = p.model_intr.x * pm.x / pm.z + p.model_intr.z;
    let v = p.model_intr.y * pm.y / pm.z + p.model_intr.w;
    let ui = floor(u + 0.5);
    let vi = floor(v + 0.5);
    if (!(ui >= 0.0 && vi >= 0.0 && ui < f32(p.size.z) && vi < f32(p.size.w))) {
        return;
    }
    let mv = textureLoad(model_vertex, vec3<u32>(u32(ui), u32(vi), 0u), 0);
    let mn = textureLoad(model_normal, vec3<u32>(u32(ui), u32(vi), 0u), 0).xyz;
    if (!(mv.w > 0.0 && finite(mv.x) && finite(mv.y) && finite(mv.z) && finite(mn.x) && finite(mn.y) && finite(mn.z))) {
        return;
    }
    acc[7].y += 1.0;
    let diff = pw - mv.xyz;
    if (dot3(diff, diff) > p.gates.x * p.gates.x || dot3(nw, mn) < p.gates.y) {
        return;
    }
    acc[7].x += 1.0;
    let r = dot3(mn, diff);
    let q = pw - p.centre.xyz;
    add_row(cross3(q, mn), mn, r);
    acc[6].w += r * r;
    // #if PHOTOMETRIC
    photometric(x, y, q, pm);
    // #endif
}

// Adds the row J = (jr, jt) with residual r to J J^T and J r.
fn add_row(jr: vec3<f32>, jt: vec3<f32>, r: f32) {
    let j0 = jr.x;
    let j1 = jr.y;
    let j2 = jr.z;
    let j3 = jt.x;
    let j4 = jt.y;
    let j5 = jt.z;
    acc[0] += j0 * vec4<f32>(j0, j1, j2, j3);
    acc[1] += vec4<f32>(j0 * j4, j0 * j5, j1 * j1, j1 * j2);
    acc[2] += vec4<f32>(j1 * j3, j1 * j4, j1 * j5, j2 * j2);
    acc[3] += vec4<f32>(j2 * j3, j2 * j4, j2 * j5, j3 * j3);
    acc[4] += vec4<f32>(j3 * j4, j3 * j5, j4 * j4, j4 * j5);
    acc[5] += vec4<f32>(j5 * j5, j0 * r, j1 * r, j2 * r);
    acc[6] += vec4<f32>(j3 * r, j4 * r, j5 * r, 0.0);
}

// #if PHOTOMETRIC
// The photometric row of the inlier at level pixel (x, y), whose point is q + centre in the
// world and pm in the model view's camera frame: r = I_ref(pi(pm)) - I(x, y), the reference
// sampled bilinearly (with its gradient) at the point's projection with this level's intrinsics;
// dr/dp (world) = R_model^T (dpi/dpm)^T grad I_ref = g, J = sqrt(w) (cross(q, g), g). Skipped
// where a reference texel has no gradient or |r| is over the gate.
fn photometric(x: u32, y: u32, q: vec3<f32>, pm: vec3<f32>) {
    let u = p.intr.x * pm.x / pm.z + p.intr.z;
    let v = p.intr.y * pm.y / pm.z + p.intr.w;
    let u0 = floor(u);
    let v0 = floor(v);
    if (!(u0 >= 0.0 && v0 >= 0.0 && u0 + 1.0 < f32(p.size.x) && v0 + 1.0 < f32(p.size.y))) {
        return;
    }
    let fu = u - u0;
    let fv = v - v0;
    let a = vec3<u32>(u32(u0), u32(v0), 0u);
    let t00 = textureLoad(reference, a, 0);
    let t10 = textureLoad(reference, a + vec3<u32>(1u, 0u, 0u), 0);
    let t01 = textureLoad(reference, a + vec3<u32>(0u, 1u, 0u), 0);
    let t11 = textureLoad(reference, a + vec3<u32>(1u, 1u, 0u), 0);
    if (min(min(t00.w, t10.w), min(t01.w, t11.w)) == 0.0) {
        return;
    }
    let s = (t00 * (1.0 - fu) + t10 * fu) * (1.0 - fv) + (t01 * (1.0 - fu) + t11 * fu) * fv;
    let r = s.x - textureLoad(frame_intensity, vec3<u32>(x, y, 0u), 0).x;
    if (!(abs(r) <= p.photo.y)) {
        return;
    }
    let iz = 1.0 / pm.z;
    let gu = p.intr.x * s.y * iz;
    let gv = p.intr.y * s.z * iz;
    let gc = vec3<f32>(gu, gv, -(gu * pm.x + gv * pm.y) * iz);
    let gw = gc.x * p.t_model[0].xyz + gc.y * p.t_model[1].xyz + gc.z * p.t_model[2].xyz;
    let sw = sqrt(p.photo.x);
    let g = sw * gw;
    add_row(cross3(q, g), g, sw * r);
}
// #endif

const REDUCE_GROUP: u32 = 64u;
var<workgroup> shared_sums: array<array<vec4<f32>, 8>, 64>;

// Invocation k of the dispatch (misc.y invocations) sums pixels k, k + misc.y, ...; then the
// workgroup's 64 sums are added as a tree; workgroup g writes partials[8 g .. 8 g + 8).
@compute @workgroup_size(64, 1, 1)
fn reduce(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wg: vec3<u32>) {
    for (var k = 0u; k < 8u; k++) {
        acc[k] = vec4<f32>(0.0);
    }
    let n = p.size.x * p.size.y;
    for (var i = wg.x * REDUCE_GROUP + li; i < n; i += p.misc.y) {
        accumulate(i);
    }
    for (var k = 0u; k < 8u; k++) {
        shared_sums[li][k] = acc[k];
    }
    workgroupBarrier();
    for (var s = REDUCE_GROUP / 2u; s > 0u; s >>= 1u) {
        if (li < s) {
            for (var k = 0u; k < 8u; k++) {
                shared_sums[li][k] += shared_sums[li + s][k];
            }
        }
        workgroupBarrier();
    }
    if (li < 8u) {
        partials[wg.x * 8u + li] = shared_sums[0][li];
    }
}

// The workgroups' sums added in workgroup order (misc.z workgroups).
@compute @workgroup_size(8, 1, 1)
fn finish(@builtin(local_invocation_index) li: u32) {
    var s = vec4<f32>(0.0);
    for (var g = 0u; g < p.misc.z; g++) {
        s += partials_in[g * 8u + li];
    }
    sums[li] = s;
}
