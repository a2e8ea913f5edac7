// Depth and fusion weights from a stereo network's output (src/fusion/stereo.rs), on the device:
// `depth` turns the left disparity into depth z = fx B / (d + doffs), 0 where the pixel is not
// fused (disparity not finite, <= 0 or over the maximum, depth out of range, occluded, not
// confident, failing the left-right check), and the tracker's depth: the same before the
// occlusion, confidence and left-right masks (the tracker aligns every depth in range; its gates
// reject the outliers);
// `weight` gives each fused pixel its update weight, the product of the switched-on terms:
// 1 - occlusion probability, the network's confidence, and the cosine between the depth map's normal (a normal map made
// from it, the tracker's: KinectFusion's normals of the bilateral-filtered depth) and the ray;
// `pack_color` packs the left image into the volume's RGBA8 colour input. The CPU reference
// (fusion::stereo::reference) evaluates the same f32 expressions in the same order.

// Params and the F_* flags come from src/fusion/stereo.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> disparity: array<f32>;
@group(0) @binding(2) var<storage, read> occlusion: array<f32>;
@group(0) @binding(3) var<storage, read_write> depth_out: array<f32>;
@group(0) @binding(4) var<storage, read> depth_in: array<f32>;
@group(0) @binding(5) var<storage, read_write> weight_out: array<f32>;
@group(0) @binding(6) var left: texture_2d<f32>;
@group(0) @binding(7) var<storage, read_write> color_out: array<u32>;
@group(0) @binding(8) var normals: texture_3d<f32>;
@group(0) @binding(9) var<storage, read> confidence: array<f32>;
@group(0) @binding(10) var<storage, read_write> track_out: array<f32>;
@group(0) @binding(11) var<storage, read> disparity_right: array<f32>;

fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn has(flag: u32) -> bool {
    return (p.size.z & flag) != 0u;
}

// The left-right check of left pixel (x, y) with disparity d: its match xr = x - d lies in
// [0, w - 1] and the right view's disparity there (linear along the row) is within the threshold.
fn lr_consistent(x: u32, y: u32, d: f32) -> bool {
    let w = p.size.x;
    let xr = f32(x) - d;
    if (!(xr >= 0.0 && xr <= f32(w - 1u))) {
        return false;
    }
    let x0 = u32(floor(xr));
    let x1 = min(x0 + 1u, w - 1u);
    let t = xr - f32(x0);
    let row = y * w;
    let v = disparity_right[row + x0] * (1.0 - t) + disparity_right[row + x1] * t;
    return abs(d - v) <= p.range.w;
}

@compute @workgroup_size(8, 8, 1)
fn depth(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.size.x || gid.y >= p.size.y) {
        return;
    }
    let i = gid.y * p.size.x + gid.x;
    let d = disparity[i];
    var z = 0.0;
    if (finite(d) && d > 0.0 && d <= p.stereo.z) {
        z = p.stereo.x / (d + p.stereo.y);
        if (!(finite(z) && z >= p.range.x && z <= p.range.y)) {
            z = 0.0;
        }
    }
    track_out[i] = z;
    if (has(F_OCCLUSION_MASK)) {
        let o = occlusion[i];
        if (!(finite(o) && o <= p.stereo.w)) {
            z = 0.0;
        }
    }
    if (has(F_CONFIDENCE_MASK)) {
        let c = confidence[i];
        if (!(finite(c) && c >= p.range.z)) {
            z = 0.0;
        }
    }
    if (has(F_LR_CHECK) && !lr_consistent(gid.x, gid.y, d)) {
        z = 0.0;
    }
    depth_out[i] = z;
}

@compute @workgroup_size(8, 8, 1)
fn weight(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.size.x || gid.y >= p.size.y) {
        return;
    }
    let i = gid.y * p.size.x + gid.x;
    let z = depth_in[i];
    var w = 0.0;
    if (z > 0.0) {
        w = 1.0;
        if (has(F_OCCLUSION_WEIGHT)) {
            let o = occlusion[i];
            if (finite(o)) {
                w = w * (1.0 - clamp(o, 0.0, 1.0));
            } else {
                w = 0.0;
            }
        }
        if (has(F_CONFIDENCE_WEIGHT)) {
            let c = confidence[i];
            if (finite(c)) {
                w = w * clamp(c, 0.0, 1.0);
            } else {
                w = 0.0;
            }
        }
        if (has(F_ANGLE_WEIGHT)) {
            // the normal map's normal (unit, camera frame; w = 1 where there is one) and the ray
            let n = textureLoad(normals, vec3<u32>(gid.x, gid.y, 0u), 0);
            if (n.w > 0.0) {
                let r = vec3<f32>((f32(gid.x) - p.intr.z) / p.intr.x, (f32(gid.y) - p.intr.w) / p.intr.y, 1.0);
                let rl = sqrt(r.x * r.x + r.y * r.y + r.z * r.z);
                w = w * (abs(n.x * r.x + n.y * r.y + n.z * r.z) / rl);
            } else {
                w = 0.0;
            }
        }
    }
    weight_out[i] = w;
}

// round(255 clamp(c, 0, 1)) per channel (halves away from zero, as Rust's round), red in the low byte, alpha 255 (fusion::volume::pack_rgb).
@compute @workgroup_size(8, 8, 1)
fn pack_color(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.size.x || gid.y >= p.size.y) {
        return;
    }
    let c = textureLoad(left, vec2<u32>(gid.x, gid.y), 0);
    let q = vec3<u32>(floor(clamp(c.rgb, vec3<f32>(0.0), vec3<f32>(1.0)) * 255.0 + 0.5));
    color_out[gid.y * p.size.x + gid.x] = q.x | (q.y << 8u) | (q.z << 16u) | (255u << 24u);
}
