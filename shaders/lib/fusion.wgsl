// The GPU volume's shared pieces (src/fusion/volume.rs): block keys, the hash, the block
// atlas, lookups in the block table, and f32 transforms evaluated as the CPU reference does
// (docs/fusion.md). Included with `// #include fusion`; the including shader declares
// `table` (the block table, read-only) and `p` (FusionParams).

// A block key packs block coordinates k (each in [-KEY_BIAS, KEY_BIAS)) into one u32:
// KEY_VALID | (k.x + KEY_BIAS) | (k.y + KEY_BIAS) << 10 | (k.z + KEY_BIAS) << 20. 0 is an
// empty slot.
fn key_in_range(k: vec3<i32>) -> bool {
    let b = i32(KEY_BIAS);
    return all(k >= vec3<i32>(-b)) && all(k < vec3<i32>(b));
}

fn pack_key(k: vec3<i32>) -> u32 {
    let b = vec3<u32>(k + vec3<i32>(i32(KEY_BIAS)));
    return KEY_VALID | b.x | (b.y << 10u) | (b.z << 20u);
}

fn unpack_key(key: u32) -> vec3<i32> {
    let b = vec3<u32>(key & 1023u, (key >> 10u) & 1023u, (key >> 20u) & 1023u);
    return vec3<i32>(b) - vec3<i32>(i32(KEY_BIAS));
}

// (x * 73856093 ^ y * 19349669 ^ z * 83492791) mod capacity, on wrapping u32 products;
// `mask` is capacity - 1 (a power of two).
fn hash_slot(k: vec3<i32>, mask: u32) -> u32 {
    let u = bitcast<vec3<u32>>(k);
    return ((u.x * 73856093u) ^ (u.y * 19349669u) ^ (u.z * 83492791u)) & mask;
}

// The atlas texel of voxel l (local coordinates) of block slot s: slot s is a 64 x 8 tile in
// slice s / rows, its z-layers side by side along x.
fn voxel_texel(s: u32, l: vec3<u32>) -> vec3<u32> {
    let rows = p.atlas.x;
    return vec3<u32>(8u * l.z + l.x, 8u * (s % rows) + l.y, s / rows);
}

// The block table slot holding block k (keys in table[0 .. capacity), block slot indices in
// table[capacity .. 2 capacity)), or NONE: linear probing from the hash, at most MAX_PROBES
// slots, stopping at an empty one (an insert takes the first empty slot and nothing is ever
// removed, so a key is never behind an empty slot).
fn table_slot(k: vec3<i32>) -> u32 {
    if (!key_in_range(k)) {
        return NONE;
    }
    let key = pack_key(k);
    let mask = p.table.x;
    var s = hash_slot(k, mask);
    for (var i = 0u; i < MAX_PROBES; i++) {
        let here = table[s];
        if (here == key) {
            return s;
        }
        if (here == 0u) {
            return NONE;
        }
        s = (s + 1u) & mask;
    }
    return NONE;
}

// The atlas slot of block k, or NONE.
fn lookup(k: vec3<i32>) -> u32 {
    let s = table_slot(k);
    if (s == NONE) {
        return NONE;
    }
    return table[p.table.x + 1u + s];
}

// m * (q, 1) for a row-major rigid transform (three rows), each row ((m0 x + m1 y) + m2 z) + m3.
fn transform(m: array<vec4<f32>, 3>, q: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        m[0].x * q.x + m[0].y * q.y + m[0].z * q.z + m[0].w,
        m[1].x * q.x + m[1].y * q.y + m[1].z * q.z + m[1].w,
        m[2].x * q.x + m[2].y * q.y + m[2].z * q.z + m[2].w,
    );
}

// The rotation part of m applied to a direction.
fn rotate(m: array<vec4<f32>, 3>, d: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        m[0].x * d.x + m[0].y * d.y + m[0].z * d.z,
        m[1].x * d.x + m[1].y * d.y + m[1].z * d.z,
        m[2].x * d.x + m[2].y * d.y + m[2].z * d.z,
    );
}

// Finite f32 (by its exponent bits: compilers may assume no NaN in comparisons).
fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn nan() -> f32 {
    return bitcast<f32>(0x7fc00000u);
}
