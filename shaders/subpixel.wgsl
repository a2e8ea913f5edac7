// Sub-pixel refinement of a disparity map by block matching around it (a classical polish
// after the network; not in the paper). Rust side: src/ops/subpixel.rs; CPU reference:
// reference::subpixel; Python mirror: engine_ops.subpixel_refine.
//
// Grey images L, R (0.299 r + 0.587 g + 0.114 b of the [0, 1] RGB; the network inputs times
// std, whose mean only shifts grey and cancels in ZNCC). For output pixel p (inside w x h)
// with disparity d, every q of the (2 r + 1)^2 window around p inside the image is matched
// at d: R is sampled linearly at x_q - d - o, o = -1, 0, +1, and q counts only when all
// three samples lie inside (x0 = floor(x_q - d) in 1..w-3, texels x0-1..x0+2).
// c(o) = 1 - ZNCC of L and those samples over the counted q. Where p itself counts, the
// window's L variance exceeds `tex` and c is convex (c(-1) - 2 c(0) + c(1) > curv),
// d moves to the parabola's vertex (at most 1 px); elsewhere it is copied.
//
// The fraction of x_q - d is the same for the whole window, so a window row needs 2 r + 4
// texels of R, loaded once each as the row is walked. Sums are taken of values minus p's
// own (L(p), R at p's o = 0 sample), which keeps the f32 variances from cancelling.
//
// Inputs: D = one channel of a padded 2D map, GL/GR = the normalised padded 3-channel
// images (layer = group); output: channel 0 of a padded 1-channel map (its top-left w x h).

// Params comes from src/ops/subpixel.rs.

@group(0) @binding(0) var disp: texture_3d<f32>;
@group(0) @binding(1) var gl: texture_3d<f32>;
@group(0) @binding(2) var gr: texture_3d<f32>;
@group(0) @binding(3) var<uniform> p: Params;
@group(0) @binding(4) var dst: texture_storage_3d<rgba32float, write>;

// GREY comes from src/ops/subpixel.rs.

fn grey_l(x: i32, y: i32) -> f32 {
    return dot(textureLoad(gl, vec3<i32>(x, y, 0), 0).xyz * p.scale.xyz, GREY);
}

fn grey_r(x: i32, y: i32) -> f32 {
    return dot(textureLoad(gr, vec3<i32>(x, y, 0), 0).xyz * p.scale.xyz, GREY);
}

fn disparity(x: i32, y: i32) -> f32 {
    let c = p.size.w;
    return textureLoad(disp, vec3<i32>(x, y, i32(c / 4u)), 0)[c % 4u];
}

// Grey R at column x, clamped into the image (the clamped values are never counted).
fn grey_rc(x: i32, y: i32, w: i32) -> f32 {
    return grey_r(clamp(x, 0, w - 1), y);
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = i32(gid.x);
    let y = i32(gid.y);
    let w = i32(p.size.x);
    let h = i32(p.size.y);
    if (x >= w || y >= h) {
        return;
    }
    let r = i32(p.size.z);
    let d0 = disparity(x, y);
    var out = d0;
    let xs = f32(x) - d0;
    let x0 = i32(floor(xs));
    let f = xs - floor(xs);
    if (x0 >= 1 && x0 <= w - 3) {
        let l0 = grey_l(x, y);
        let r0 = mix(grey_r(x0, y), grey_r(x0 + 1, y), f);
        var n = 0.0;
        var sl = 0.0;
        var sll = 0.0;
        var sr = vec3<f32>(0.0);
        var srr = vec3<f32>(0.0);
        var slr = vec3<f32>(0.0);
        for (var qy = max(y - r, 0); qy <= min(y + r, h - 1); qy++) {
            // texels t0..t3 = x0 + dx - 1 .. x0 + dx + 2, slid along the row
            var t0 = grey_rc(x0 - r - 1, qy, w);
            var t1 = grey_rc(x0 - r, qy, w);
            var t2 = grey_rc(x0 - r + 1, qy, w);
            for (var dx = -r; dx <= r; dx++) {
                let t3 = grey_rc(x0 + dx + 2, qy, w);
                let qx = x + dx;
                let xq = x0 + dx;
                if (qx >= 0 && qx < w && xq >= 1 && xq <= w - 3) {
                    let l = grey_l(qx, qy) - l0;
                    // o = -1, 0, +1: samples at x_q - d + 1, x_q - d, x_q - d - 1
                    let s = vec3<f32>(mix(t2, t3, f), mix(t1, t2, f), mix(t0, t1, f)) - vec3<f32>(r0);
                    n += 1.0;
                    sl += l;
                    sll += l * l;
                    sr += s;
                    srr += s * s;
                    slr += l * s;
                }
                t0 = t1;
                t1 = t2;
                t2 = t3;
            }
        }
        let ml = sl / n;
        let vl = sll / n - ml * ml;
        let mr = sr / n;
        let vr = srr / n - mr * mr;
        let cov = slr / n - ml * mr;
        let c = vec3<f32>(1.0) - cov / sqrt(max(vl * vr, vec3<f32>(1e-8)));
        let den = c.x - 2.0 * c.y + c.z;
        if (vl > p.gate.y && den > p.gate.x) {
            out = d0 + clamp((c.x - c.z) / (2.0 * den), -1.0, 1.0);
        }
    }
    textureStore(dst, vec3<i32>(x, y, 0), vec4<f32>(out, 0.0, 0.0, 0.0));
}
