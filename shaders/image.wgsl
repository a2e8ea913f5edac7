// Network input and output at the image boundary. Rust side: src/ops/image.rs; CPU
// reference: reference::image.
//
// normalize_pad: an interleaved RGB image (w x h, u8 packed four to a word, or f32 in
// [0, 1]) from a storage buffer -> a 3-channel map of the padded size W x H >= w x h:
// (v - mean) / std per channel (u8: v = byte / 255), the bottom rows and right columns
// replicating the last image row / column (edge padding; normalising before or after it is
// the same per pixel). Lane 3 of the texel is written 0.
//
// crop: channels c0 .. c0 + c of a map (any alignment) -> a compact planar (C, h, w) f32
// buffer of the original image size, for reading back.

struct Params {
    // input w, h, format (0 = u8, 1 = f32), 0
    src: vec4<u32>,
    // output W, H, output group offset, 0
    dst: vec4<u32>,
    mean: vec4<f32>,
    stdev: vec4<f32>,
}

@group(0) @binding(0) var<storage, read> pixels: array<u32>;
@group(0) @binding(1) var<uniform> p: Params;
@group(0) @binding(2) var dst: texture_storage_3d<rgba32float, write>;

fn pixel(i: u32) -> f32 {
    if (p.src.z == 0u) {
        let word = pixels[i / 4u];
        return f32((word >> (8u * (i % 4u))) & 255u) / 255.0;
    }
    return bitcast<f32>(pixels[i]);
}

// The image pixel an output pixel replicates: itself, or the last row / column (edge padding).
fn edge(x: u32, y: u32) -> vec2<u32> {
    return vec2<u32>(min(x, p.src.x - 1u), min(y, p.src.y - 1u));
}

// (rgb - mean) / std into the output map; lane 3 is written 0.
fn store_normalized(x: u32, y: u32, rgb: vec3<f32>) {
    let n = (rgb - p.mean.xyz) / p.stdev.xyz;
    textureStore(dst, vec3<u32>(x, y, p.dst.z), vec4<f32>(n, 0.0));
}

@compute @workgroup_size(8, 8, 1)
fn normalize_pad(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    if (x >= p.dst.x || y >= p.dst.y) {
        return;
    }
    let s = edge(x, y);
    let i = (s.y * p.src.x + s.x) * 3u;
    store_normalized(x, y, vec3<f32>(pixel(i), pixel(i + 1u), pixel(i + 2u)));
}

// normalize_pad_texture: the same from an application's 2D texture (any float-sampleable
// format: rgba8unorm, rgba8unorm-srgb (read linearised by the sampler hardware), rgba16float,
// bgra8unorm, ...), reading its RGB channels.
@group(0) @binding(6) var image_tex: texture_2d<f32>;

@compute @workgroup_size(8, 8, 1)
fn normalize_pad_texture(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    if (x >= p.dst.x || y >= p.dst.y) {
        return;
    }
    store_normalized(x, y, textureLoad(image_tex, edge(x, y), 0).rgb);
}

struct CropParams {
    // output w, h, channels, 0
    size: vec4<u32>,
    // first source channel, 0, 0, 0
    src: vec4<u32>,
}

@group(0) @binding(3) var src: texture_3d<f32>;
@group(0) @binding(4) var<uniform> q: CropParams;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(8, 8, 1)
fn crop(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let c = gid.z;
    let w = q.size.x;
    let h = q.size.y;
    if (x >= w || y >= h || c >= q.size.z) {
        return;
    }
    let ch = q.src.x + c;
    out[(c * h + y) * w + x] = textureLoad(src, vec3<u32>(x, y, ch / 4u), 0)[ch % 4u];
}
