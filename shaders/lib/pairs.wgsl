// Two vec4<f32> as one vec4<u64> and back: the same bytes, two f32 a component, the low half
// first. On lavapipe every lane-varying storage-buffer access is a loop over the lanes with a
// branch per lane and per component, so 64-bit components move twice the data for the same
// code (Gpu::wide_memory_ops, docs/performance.md). Needs SHADER_INT64.

fn lo32(q: u64) -> f32 {
    return bitcast<f32>(u32(q & 0xfffffffflu));
}

fn hi32(q: u64) -> f32 {
    return bitcast<f32>(u32(q >> 32u));
}

fn pack2(lo: f32, hi: f32) -> u64 {
    return u64(bitcast<u32>(lo)) | (u64(bitcast<u32>(hi)) << 32u);
}

// positions a and b (the one after a) as one vec4<u64>
fn pair(a: vec4<f32>, b: vec4<f32>) -> vec4<u64> {
    return vec4<u64>(pack2(a.x, a.y), pack2(a.z, a.w), pack2(b.x, b.y), pack2(b.z, b.w));
}

// the first and the second position of a pair
fn first(q: vec4<u64>) -> vec4<f32> {
    return vec4<f32>(lo32(q.x), hi32(q.x), lo32(q.y), hi32(q.y));
}

fn second(q: vec4<u64>) -> vec4<f32> {
    return vec4<f32>(lo32(q.z), hi32(q.z), lo32(q.w), hi32(q.w));
}
