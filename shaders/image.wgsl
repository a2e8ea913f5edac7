// Network input and output at the image boundary. Rust side: src/ops/image.rs; CPU
// reference: reference::image.
//
// normalize_pad: an interleaved RGB image (w x h, u8 packed four to a word, or f32 in
// [0, 1]) from a storage buffer -> a 3-channel map of the padded size W x H: the image
// resized to the network's size w' x h' <= W x H (see resampling; a copy when w' x h' =
// w x h), (v - mean) / std per channel (u8: v = byte / 255), the bottom rows and right
// columns replicating the last row / column (edge padding; normalising before or after it
// is the same per pixel). Lane 3 of the texel is written 0. Built with TEXTURE, the image
// comes from an application's 2D texture instead (normalize_pad_texture on the Rust side).
//
// crop: channels c0 .. c0 + c of the top-left w' x h' of a map (any alignment), resized to
// the image size w x h and multiplied by a gain (w / w' for disparities, which scale with
// the image) -> a compact planar (C, h, w) f32 buffer, for reading back.
//
// Resampling, from m source samples to n along an axis: output x sits at source position
// c = (x + 0.5) m / n - 0.5 and takes the samples i with |i - c| < r, r = max(1, m / n),
// weighted 1 - |i - c| / r and normalised (a triangle filter: linear interpolation when
// enlarging, its antialiased form when shrinking), indices clamped to the source. Equal
// sizes take the one sample i = x with weight 1: an exact copy.

struct Taps {
    first: i32,
    count: i32,
    c: f32,
    r: f32,
}

fn taps(x: u32, n: u32, m: u32) -> Taps {
    let r = max(1.0, f32(m) / f32(n));
    let c = (f32(x) + 0.5) * f32(m) / f32(n) - 0.5;
    let first = i32(floor(c - r)) + 1;
    let last = i32(ceil(c + r)) - 1;
    return Taps(first, last - first + 1, c, r);
}

// (source index clamped to 0..m-1, weight) of tap k.
fn tap(t: Taps, k: i32, m: u32) -> vec2<f32> {
    let i = t.first + k;
    return vec2<f32>(f32(clamp(i, 0, i32(m) - 1)), max(0.0, 1.0 - abs(f32(i) - t.c) / t.r));
}

// Params, CropParams come from src/ops/image.rs.

@group(0) @binding(1) var<uniform> p: Params;
@group(0) @binding(2) var dst: texture_storage_3d<rgba32float, write>;

// The source pixel (x, y)'s RGB. Built with TEXTURE: from an application's 2D texture (any
// float-sampleable format: rgba8unorm, rgba8unorm-srgb (read linearised by the sampler
// hardware), rgba16float, bgra8unorm, ...); without: from the upload buffer. Each variant
// binds only the source it reads.
// #if TEXTURE
@group(0) @binding(6) var image_tex: texture_2d<f32>;

fn source_rgb(x: u32, y: u32) -> vec3<f32> {
    return textureLoad(image_tex, vec2<u32>(x, y), 0).rgb;
}
// #else
@group(0) @binding(0) var<storage, read> pixels: array<u32>;

fn pixel(i: u32) -> f32 {
    if (p.src.z == 0u) {
        let word = pixels[i / 4u];
        return f32((word >> (8u * (i % 4u))) & 255u) / 255.0;
    }
    return bitcast<f32>(pixels[i]);
}

fn source_rgb(x: u32, y: u32) -> vec3<f32> {
    let i = (y * p.src.x + x) * 3u;
    return vec3<f32>(pixel(i), pixel(i + 1u), pixel(i + 2u));
}
// #endif

// The resized image's pixel an output pixel replicates: itself, or the last row / column
// (edge padding).
fn edge(x: u32, y: u32) -> vec2<u32> {
    return vec2<u32>(min(x, p.fit.x - 1u), min(y, p.fit.y - 1u));
}

// The image resized to w' x h' at pixel q.
fn resized(q: vec2<u32>) -> vec3<f32> {
    let tx = taps(q.x, p.fit.x, p.src.x);
    let ty = taps(q.y, p.fit.y, p.src.y);
    var sum = vec3<f32>(0.0);
    var wsum = 0.0;
    for (var j = 0; j < ty.count; j++) {
        let sy = tap(ty, j, p.src.y);
        for (var k = 0; k < tx.count; k++) {
            let sx = tap(tx, k, p.src.x);
            sum += sy.y * sx.y * source_rgb(u32(sx.x), u32(sy.x));
            wsum += sy.y * sx.y;
        }
    }
    return sum / wsum;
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
    store_normalized(x, y, resized(edge(x, y)));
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
    let tx = taps(x, w, q.src.y);
    let ty = taps(y, h, q.src.z);
    var sum = 0.0;
    var wsum = 0.0;
    for (var j = 0; j < ty.count; j++) {
        let sy = tap(ty, j, q.src.z);
        for (var k = 0; k < tx.count; k++) {
            let sx = tap(tx, k, q.src.y);
            let wt = sy.y * sx.y;
            sum += wt * textureLoad(src, vec3<u32>(u32(sx.x), u32(sy.x), ch / 4u), 0)[ch % 4u];
            wsum += wt;
        }
    }
    out[(c * h + y) * w + x] = q.gain.x * sum / wsum;
}
