// Tensors as the engine stores them (src/gpu/tensor.rs): rgba32float 3D textures, four
// channels a texel, channel group g at depth z in layer g * D + z. Included with
// `// #include tensor`.

// Channels c0 + 4 og .. c0 + 4 og + 3 of `t` (D planes, `layers` layers) at (x, y, z). An
// unaligned range reads two texels and shifts lanes; lanes past the tensor's last group read a
// clamped layer, and the caller masks them.
fn fetch(t: texture_3d<f32>, c0: u32, layers: u32, og: u32, x: u32, y: u32, z: u32, d: u32) -> vec4<f32> {
    let c = c0 + 4u * og;
    let g = c / 4u;
    let s = c % 4u;
    let lo = textureLoad(t, vec3<u32>(x, y, min(g * d + z, layers - 1u)), 0);
    if (s == 0u) {
        return lo;
    }
    let hi = textureLoad(t, vec3<u32>(x, y, min((g + 1u) * d + z, layers - 1u)), 0);
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let i = s + j;
        v[j] = select(lo[i & 3u], hi[i & 3u], i >= 4u);
    }
    return v;
}

// Zero the lanes of group og that lie past `c` channels.
fn mask(v: vec4<f32>, og: u32, c: u32) -> vec4<f32> {
    let ch = vec4<u32>(4u * og) + vec4<u32>(0u, 1u, 2u, 3u);
    return select(vec4<f32>(0.0), v, ch < vec4<u32>(c));
}
