// The GPU volume's shared pieces (src/fusion/volume/): block keys, the hash, the block
// atlas, lookups in the block table, and f32 transforms evaluated as the CPU reference does
// (docs/fusion.md). Included with `// #include fusion`; the including shader declares
// `table_tex` (the block table's copy as an r32uint texture, read-only: texel loads are
// gathers on CPU drivers, divergent storage-buffer loads a loop over the lanes) and has the
// constants of src/fusion/volume/table.rs in its interface; the table's size and the atlas's
// layout come as arguments, from the shader's own parameters.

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

// The occupancy bit of block k (in the key range): its superblock of 8^3 blocks.
fn occupancy_bit(k: vec3<i32>) -> u32 {
    let sb = vec3<u32>(k + vec3<i32>(i32(KEY_BIAS))) >> vec3<u32>(3u);
    return sb.x + OCC_DIM * (sb.y + OCC_DIM * sb.z);
}

// (x * 73856093 ^ y * 19349669 ^ z * 83492791) mod capacity, on wrapping u32 products;
// `mask` is capacity - 1 (a power of two).
fn hash_slot(k: vec3<i32>, mask: u32) -> u32 {
    let u = bitcast<vec3<u32>>(k);
    return ((u.x * 73856093u) ^ (u.y * 19349669u) ^ (u.z * 83492791u)) & mask;
}

// The atlas texel of voxel l (local coordinates) of block slot s: slot s is a 64 x 8 tile in
// slice s / rows (`rows` atlas blocks a slice), its z-layers side by side along x.
fn voxel_texel(s: u32, l: vec3<u32>, rows: u32) -> vec3<u32> {
    return vec3<u32>(8u * l.z + l.x, 8u * (s % rows) + l.y, s / rows);
}

// For a kernel that reads many voxels of few slots: slot s's tile packed as its slice << 16 |
// its first row (the divisions done once a slot); voxel l is then texel
// (8 l.z + l.x, (tile & 0xffff) + l.y, tile >> 16).
fn slot_tile(s: u32, rows: u32) -> u32 {
    return ((s / rows) << 16u) | (8u * (s % rows));
}

// Word i of the block table (keys in [0, capacity), block slot indices in [capacity,
// 2 capacity)), TABLE_TEX_W words a row of its texture.
fn table(i: u32) -> u32 {
    return textureLoad(table_tex, vec2<u32>(i % TABLE_TEX_W, i / TABLE_TEX_W)).x;
}

// The block table slot holding block k, or NONE: linear probing from the hash, at most MAX_PROBES
// slots, stopping at an empty one (an insert takes the first empty slot and nothing is ever
// removed, so a key is never behind an empty slot). `mask` is the table's capacity - 1.
fn table_slot(k: vec3<i32>, mask: u32) -> u32 {
    if (!key_in_range(k)) {
        return NONE;
    }
    let key = pack_key(k);
    var s = hash_slot(k, mask);
    for (var i = 0u; i < MAX_PROBES; i++) {
        let here = table(s);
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

// The atlas slot of block k, or NONE (`mask` the table's capacity - 1).
fn lookup(k: vec3<i32>, mask: u32) -> u32 {
    let s = table_slot(k, mask);
    if (s == NONE) {
        return NONE;
    }
    return table(mask + 1u + s);
}

// #include rigid

// Finite f32 (by its exponent bits: compilers may assume no NaN in comparisons).
fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn nan() -> f32 {
    return bitcast<f32>(0x7fc00000u);
}
