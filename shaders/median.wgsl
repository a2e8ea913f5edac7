// Joint weighted median of a disparity map, guided by the left image (an edge-aligning
// post-filter; not in the paper). Rust side: src/ops/median.rs; CPU reference:
// reference::median (the definition, by sorting).
//
// For output pixel p (inside the image, w x h): samples q = p + step * (i, j), i, j in
// -n..n, that lie inside the image; weight
//   w(q) = exp(-|I(q) - I(p)|^2 / (2 sc^2) - |q - p|^2 / (2 ss^2))
// with I the RGB image in [0, 1] (the network input times std: its mean cancels);
// out(p) = the smallest sample d(q) whose weight below and at it reaches half the total.
//
// The samples are gathered once into private arrays (texture loads are the slow part on
// CPU drivers), then the median is bracketed by bisection on the value: lo with
// W(d <= lo) < total / 2 <= W(d <= hi); the answer is the smallest sample above lo, which is
// the median itself unless another sample lies within (hi - lo) < 1/1024 px below it.
//
// Inputs: D = one channel of a padded 2D map, G = the normalised padded 3-channel image
// (layer = group); output: a 1-channel map of the padded size, its top-left w x h written.

// MAX_N and MAX_SAMPLES = (2 MAX_N + 1)^2 come from src/ops/median.rs.

// Params comes from src/ops/median.rs.

@group(0) @binding(0) var disp: texture_3d<f32>;
@group(0) @binding(1) var guide: texture_3d<f32>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var dst: texture_storage_3d<rgba32float, write>;

var<private> ds: array<f32, MAX_SAMPLES>;
var<private> ws: array<f32, MAX_SAMPLES>;

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = i32(gid.x);
    let y = i32(gid.y);
    let w = i32(p.size.x);
    let h = i32(p.size.y);
    if (x >= w || y >= h) {
        return;
    }
    let step = i32(p.size.z);
    let n = i32(p.size.w);
    let dch = p.src.x;
    let gg = p.src.y;
    let sd = p.scale.xyz;
    let gc = textureLoad(guide, vec3<i32>(x, y, i32(gg)), 0).xyz * sd;
    var m = 0u;
    var total = 0.0;
    var lo = 3.0e38;
    var hi = -3.0e38;
    for (var j = -n; j <= n; j++) {
        let qy = y + step * j;
        if (qy < 0 || qy >= h) {
            continue;
        }
        for (var i = -n; i <= n; i++) {
            let qx = x + step * i;
            if (qx < 0 || qx >= w) {
                continue;
            }
            let d = textureLoad(disp, vec3<i32>(qx, qy, i32(dch / 4u)), 0)[dch % 4u];
            let e = textureLoad(guide, vec3<i32>(qx, qy, i32(gg)), 0).xyz * sd - gc;
            let r2 = f32(step * step * (i * i + j * j));
            let wt = exp(-(dot(e, e) * p.scale.w + r2 * p.space.x));
            ds[m] = d;
            ws[m] = wt;
            m++;
            total += wt;
            lo = min(lo, d);
            hi = max(hi, d);
        }
    }
    let half = 0.5 * total;
    lo -= 1.0;
    // 40 halvings take any f32 bracket below the stop width
    for (var it = 0u; it < 40u && hi - lo > p.space.y; it++) {
        let mid = 0.5 * (lo + hi);
        var below = 0.0;
        for (var k = 0u; k < m; k++) {
            below += select(0.0, ws[k], ds[k] <= mid);
        }
        if (below >= half) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    var best = 3.0e38;
    for (var k = 0u; k < m; k++) {
        if (ds[k] > lo) {
            best = min(best, ds[k]);
        }
    }
    textureStore(dst, vec3<i32>(x, y, 0), vec4<f32>(best, 0.0, 0.0, 0.0));
}
