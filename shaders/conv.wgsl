// Direct convolution, 2D and 3D: the one kernel behind `ops::conv` (conv2d is the D = 1,
// KD = 1 case of conv3d). Any kernel size, stride, padding and dilation per axis; the folded
// batch-norm affine (in the weights and bias), an optional residual add and an optional ReLU
// are fused into the epilogue.
//
// Layout (see src/tensor.rs): tensors are rgba32float 3D textures, four channels a texel,
// channel group g at depth z in layer g * D + z.
//
// Work split: one invocation computes OC4 groups of four output channels (4 x OC4 channels)
// at XT = 8 consecutive output x positions of one output row, so every input texel fetched
// feeds 4 x OC4 multiply-adds per channel and every weight matrix fetched feeds 8.
// Weights come from a uniform buffer (a fast, lane-uniform load on CPU drivers, and cached
// on GPUs): one 64 KiB window per dispatch holds mat4x4 blocks [group][tap][j], column k of
// block j being the weights of input channel 4g+k for output channels 4(oc0+j)..+3.
// Input channels beyond one window are split into chunks run as successive dispatches that
// accumulate through a partial-sum texture (flag ACCUMULATE); the epilogue (residual, ReLU)
// runs on the last chunk only (flag LAST).

override OC4: u32 = 4u;
const XT: u32 = 8u;

const F_RELU: u32 = 1u;
const F_RESIDUAL: u32 = 2u;
const F_ACCUMULATE: u32 = 4u;
const F_BIAS: u32 = 8u;
const F_LAST: u32 = 16u;

struct Params {
    // input W, H, D, first input layer of this chunk ((c4 offset + first group) * D)
    src: vec4<u32>,
    // output W, H, D, output channel groups of the op
    dst: vec4<u32>,
    // KW, KH, KD, taps (KW * KH * KD)
    ksize: vec4<u32>,
    // stride W, H, D, input channel groups in this chunk
    stride: vec4<u32>,
    // dilation W, H, D, flags
    dil: vec4<u32>,
    // padding W, H, D, 0
    pad: vec4<i32>,
    // first output group of this dispatch, group offset of the written texture,
    // group offset of the partial-sum texture, group offset of the residual texture
    oc: vec4<u32>,
    bias: array<vec4<f32>, 4>,
}

@group(0) @binding(0) var src: texture_3d<f32>;
@group(0) @binding(1) var<uniform> w: array<mat4x4<f32>, 1024>;
@group(0) @binding(2) var<uniform> p: Params;
@group(0) @binding(3) var dst: texture_storage_3d<rgba32float, write>;
@group(0) @binding(4) var partial: texture_3d<f32>;
@group(0) @binding(5) var residual: texture_3d<f32>;

fn ld(x: i32, y: i32, layer: i32) -> vec4<f32> {
    let wi = i32(p.src.x);
    let v = textureLoad(src, vec3<i32>(clamp(x, 0, wi - 1), y, layer), 0);
    return select(vec4<f32>(0.0), v, x >= 0 && x < wi);
}

fn finish(j: u32, x: u32, z: u32, y: u32, acc: vec4<f32>) {
    let g = p.oc.x + j;
    if (x >= p.dst.x || g >= p.dst.w) {
        return;
    }
    let flags = p.dil.w;
    let dd = p.dst.z;
    var v = acc;
    if ((flags & F_ACCUMULATE) != 0u) {
        v += textureLoad(partial, vec3<u32>(x, y, (p.oc.z + g) * dd + z), 0);
    }
    if ((flags & F_BIAS) != 0u) {
        v += p.bias[j];
    }
    if ((flags & F_LAST) != 0u) {
        if ((flags & F_RESIDUAL) != 0u) {
            v += textureLoad(residual, vec3<u32>(x, y, (p.oc.w + g) * dd + z), 0);
        }
        if ((flags & F_RELU) != 0u) {
            v = max(v, vec4<f32>(0.0));
        }
    }
    textureStore(dst, vec3<u32>(x, y, (p.oc.y + g) * dd + z), v);
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let xo = gid.x * XT;
    let y = gid.y;
    let z = gid.z;
    if (xo >= p.dst.x || y >= p.dst.y) {
        return;
    }
    let wi = i32(p.src.x);
    let hi = i32(p.src.y);
    let di = i32(p.src.z);
    let kw = p.ksize.x;
    let kh = p.ksize.y;
    let kd = p.ksize.z;
    let taps = p.ksize.w;
    let sw = i32(p.stride.x);
    let x0 = i32(xo) * sw - p.pad.x;
    let y0 = i32(y * p.stride.y) - p.pad.y;
    let z0 = i32(z * p.stride.z) - p.pad.z;
    let groups = p.stride.w;

    var a00 = vec4<f32>(0.0);
    var a01 = vec4<f32>(0.0);
    var a02 = vec4<f32>(0.0);
    var a03 = vec4<f32>(0.0);
    var a04 = vec4<f32>(0.0);
    var a05 = vec4<f32>(0.0);
    var a06 = vec4<f32>(0.0);
    var a07 = vec4<f32>(0.0);
    var a10 = vec4<f32>(0.0);
    var a11 = vec4<f32>(0.0);
    var a12 = vec4<f32>(0.0);
    var a13 = vec4<f32>(0.0);
    var a14 = vec4<f32>(0.0);
    var a15 = vec4<f32>(0.0);
    var a16 = vec4<f32>(0.0);
    var a17 = vec4<f32>(0.0);
    var a20 = vec4<f32>(0.0);
    var a21 = vec4<f32>(0.0);
    var a22 = vec4<f32>(0.0);
    var a23 = vec4<f32>(0.0);
    var a24 = vec4<f32>(0.0);
    var a25 = vec4<f32>(0.0);
    var a26 = vec4<f32>(0.0);
    var a27 = vec4<f32>(0.0);
    var a30 = vec4<f32>(0.0);
    var a31 = vec4<f32>(0.0);
    var a32 = vec4<f32>(0.0);
    var a33 = vec4<f32>(0.0);
    var a34 = vec4<f32>(0.0);
    var a35 = vec4<f32>(0.0);
    var a36 = vec4<f32>(0.0);
    var a37 = vec4<f32>(0.0);

    for (var g = 0u; g < groups; g++) {
        let lbase = i32(p.src.w + g * p.src.z);
        for (var kz = 0u; kz < kd; kz++) {
            let zi = z0 + i32(kz * p.dil.z);
            if (zi < 0 || zi >= di) {
                continue;
            }
            let layer = lbase + zi;
            for (var ky = 0u; ky < kh; ky++) {
                let yi = y0 + i32(ky * p.dil.y);
                if (yi < 0 || yi >= hi) {
                    continue;
                }
                var widx = ((g * taps) + (kz * kh + ky) * kw) * OC4;
                for (var kx = 0u; kx < kw; kx++) {
                    let xb = x0 + i32(kx * p.dil.x);
                    let v0 = ld(xb + 0 * sw, yi, layer);
                    let v1 = ld(xb + 1 * sw, yi, layer);
                    let v2 = ld(xb + 2 * sw, yi, layer);
                    let v3 = ld(xb + 3 * sw, yi, layer);
                    let v4 = ld(xb + 4 * sw, yi, layer);
                    let v5 = ld(xb + 5 * sw, yi, layer);
                    let v6 = ld(xb + 6 * sw, yi, layer);
                    let v7 = ld(xb + 7 * sw, yi, layer);
                    {
                        let m0 = w[widx];
                        a00 += m0 * v0;
                        a01 += m0 * v1;
                        a02 += m0 * v2;
                        a03 += m0 * v3;
                        a04 += m0 * v4;
                        a05 += m0 * v5;
                        a06 += m0 * v6;
                        a07 += m0 * v7;
                    }
                    if (OC4 > 1u) {
                        let m1 = w[widx + 1u];
                        a10 += m1 * v0;
                        a11 += m1 * v1;
                        a12 += m1 * v2;
                        a13 += m1 * v3;
                        a14 += m1 * v4;
                        a15 += m1 * v5;
                        a16 += m1 * v6;
                        a17 += m1 * v7;
                    }
                    if (OC4 > 2u) {
                        let m2 = w[widx + 2u];
                        a20 += m2 * v0;
                        a21 += m2 * v1;
                        a22 += m2 * v2;
                        a23 += m2 * v3;
                        a24 += m2 * v4;
                        a25 += m2 * v5;
                        a26 += m2 * v6;
                        a27 += m2 * v7;
                        let m3 = w[widx + 3u];
                        a30 += m3 * v0;
                        a31 += m3 * v1;
                        a32 += m3 * v2;
                        a33 += m3 * v3;
                        a34 += m3 * v4;
                        a35 += m3 * v5;
                        a36 += m3 * v6;
                        a37 += m3 * v7;
                    }
                    widx += OC4;
                }
            }
        }
    }

    finish(0u, xo + 0u, z, y, a00);
    finish(0u, xo + 1u, z, y, a01);
    finish(0u, xo + 2u, z, y, a02);
    finish(0u, xo + 3u, z, y, a03);
    finish(0u, xo + 4u, z, y, a04);
    finish(0u, xo + 5u, z, y, a05);
    finish(0u, xo + 6u, z, y, a06);
    finish(0u, xo + 7u, z, y, a07);
    if (OC4 > 1u) {
        finish(1u, xo + 0u, z, y, a10);
        finish(1u, xo + 1u, z, y, a11);
        finish(1u, xo + 2u, z, y, a12);
        finish(1u, xo + 3u, z, y, a13);
        finish(1u, xo + 4u, z, y, a14);
        finish(1u, xo + 5u, z, y, a15);
        finish(1u, xo + 6u, z, y, a16);
        finish(1u, xo + 7u, z, y, a17);
    }
    if (OC4 > 2u) {
        finish(2u, xo + 0u, z, y, a20);
        finish(2u, xo + 1u, z, y, a21);
        finish(2u, xo + 2u, z, y, a22);
        finish(2u, xo + 3u, z, y, a23);
        finish(2u, xo + 4u, z, y, a24);
        finish(2u, xo + 5u, z, y, a25);
        finish(2u, xo + 6u, z, y, a26);
        finish(2u, xo + 7u, z, y, a27);
    }
    if (OC4 > 2u) {
        finish(3u, xo + 0u, z, y, a30);
        finish(3u, xo + 1u, z, y, a31);
        finish(3u, xo + 2u, z, y, a32);
        finish(3u, xo + 3u, z, y, a33);
        finish(3u, xo + 4u, z, y, a34);
        finish(3u, xo + 5u, z, y, a35);
        finish(3u, xo + 6u, z, y, a36);
        finish(3u, xo + 7u, z, y, a37);
    }
}
