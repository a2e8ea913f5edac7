// Raycast of the GPU volume (src/fusion/volume/raycast.rs): per pixel, the CPU reference's marching
// rule (fusion::reference::raycast_pixel, docs/fusion.md), trilinear samples across block
// boundaries through block-table lookups, the normal from the tsdf gradient and the colour at
// the hit. Outputs, 4-channel tensors (rgba32float, src/gpu/tensor.rs):
//   vertex: world x, y, z, camera depth (no hit: NaN, NaN, NaN, 0)
//   normal: world nx, ny, nz, 0 (NaN when no hit or unknown)
//   color:  r, g, b, 0 (NaN when no hit or unknown)
// Written for CPU drivers too, where a SIMD group pays for every branch one of its lanes takes:
// no arrays in registers, the eight corners spelled out, the block slots around the current
// cell cached and looked up again only when the cell's block changes.

// Params and the constants come from src/fusion/volume/raycast.rs and table.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var table_tex: texture_storage_2d<r32uint, read>;
// one bit per superblock of 8^3 blocks, set when one of its blocks is allocated
@group(0) @binding(8) var occupancy_tex: texture_storage_2d<r32uint, read>;
@group(0) @binding(2) var tsdf: texture_storage_3d<r32float, read>;
@group(0) @binding(3) var weight: texture_storage_3d<r32float, read>;
@group(0) @binding(4) var color: texture_storage_3d<r32uint, read>;
@group(0) @binding(5) var out_vertex: texture_storage_3d<rgba32float, write>;
@group(0) @binding(6) var out_normal: texture_storage_3d<rgba32float, write>;
@group(0) @binding(7) var out_color: texture_storage_3d<rgba32float, write>;

// #include fusion

// The slots of blocks k + (dx, dy, dz), d in {0, 1}^3, for the block k = `cached` of the cell the
// last sample was in (NONE where not allocated; the seven neighbours are looked up only when k
// itself is allocated).
var<private> cached: vec3<i32>;
var<private> cache_valid: bool;
var<private> s000: u32;
var<private> s100: u32;
var<private> s010: u32;
var<private> s110: u32;
var<private> s001: u32;
var<private> s101: u32;
var<private> s011: u32;
var<private> s111: u32;

// Whether block k may be allocated: its superblock's occupancy bit (a texel load, not a probe).
fn may_be_allocated(k: vec3<i32>) -> bool {
    if (!key_in_range(k)) {
        return false;
    }
    let o = occupancy_bit(k);
    let w = o >> 5u;
    return (textureLoad(occupancy_tex, vec2<u32>(w % TABLE_TEX_W, w / TABLE_TEX_W)).x & (1u << (o & 31u))) != 0u;
}

fn refresh(k: vec3<i32>) {
    if (cache_valid && all(k == cached)) {
        return;
    }
    cached = k;
    cache_valid = true;
    s000 = NONE;
    if (may_be_allocated(k)) {
        s000 = lookup(k, p.size.z);
    }
    s100 = NONE;
    s010 = NONE;
    s110 = NONE;
    s001 = NONE;
    s101 = NONE;
    s011 = NONE;
    s111 = NONE;
    if (s000 == NONE) {
        return;
    }
    // one copy of the lookup for the seven neighbours (code size matters on CPU drivers)
    for (var c = 1u; c < 8u; c++) {
        let d = vec3<u32>(c & 1u, (c >> 1u) & 1u, c >> 2u);
        let s = lookup(k + vec3<i32>(d), p.size.z);
        s100 = select(s100, s, c == 1u);
        s010 = select(s010, s, c == 2u);
        s110 = select(s110, s, c == 3u);
        s001 = select(s001, s, c == 4u);
        s101 = select(s101, s, c == 5u);
        s011 = select(s011, s, c == 6u);
        s111 = select(s111, s, c == 7u);
    }
}

// The texel of voxel g, a corner of the cell whose block is `cached`, or x = NONE when its
// block is not allocated.
fn corner_texel(g: vec3<i32>) -> vec3<u32> {
    let d = (g >> vec3<u32>(3u)) - cached;
    let s = select(select(select(s000, s100, d.x == 1), select(s010, s110, d.x == 1), d.y == 1),
                   select(select(s001, s101, d.x == 1), select(s011, s111, d.x == 1), d.y == 1), d.z == 1);
    if (s == NONE) {
        return vec3<u32>(NONE);
    }
    return voxel_texel(s, vec3<u32>(g & vec3<i32>(7)), p.size.w);
}

// (weight, tsdf) of voxel g (weight 0 when its block is not allocated).
fn corner_value(g: vec3<i32>) -> vec2<f32> {
    let t = corner_texel(g);
    if (t.x == NONE) {
        return vec2<f32>(0.0);
    }
    return vec2<f32>(textureLoad(weight, t).x, textureLoad(tsdf, t).x);
}

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    return a * (1.0 - t) + b * t;
}

struct Sample {
    ok: bool,
    f: f32,
}

// The trilinear tsdf at the point whose lattice coordinates are s = q / v (the reference's
// `sample`): g0 = floor(s), f = s - g0, corners in the order i + 2 j + 4 k, along x, then y,
// then z; unknown unless the 8 corners are allocated with W > 0.
fn sample_lattice(s: vec3<f32>) -> Sample {
    let g0f = floor(s);
    let f = s - g0f;
    let g0 = vec3<i32>(g0f);
    refresh(g0 >> vec3<u32>(3u));
    let c0 = corner_value(g0);
    let c1 = corner_value(g0 + vec3<i32>(1, 0, 0));
    let c2 = corner_value(g0 + vec3<i32>(0, 1, 0));
    let c3 = corner_value(g0 + vec3<i32>(1, 1, 0));
    let c4 = corner_value(g0 + vec3<i32>(0, 0, 1));
    let c5 = corner_value(g0 + vec3<i32>(1, 0, 1));
    let c6 = corner_value(g0 + vec3<i32>(0, 1, 1));
    let c7 = corner_value(g0 + vec3<i32>(1, 1, 1));
    let w_min = min(min(min(c0.x, c1.x), min(c2.x, c3.x)), min(min(c4.x, c5.x), min(c6.x, c7.x)));
    let c00 = lerp(c0.y, c1.y, f.x);
    let c10 = lerp(c2.y, c3.y, f.x);
    let c01 = lerp(c4.y, c5.y, f.x);
    let c11 = lerp(c6.y, c7.y, f.x);
    return Sample(w_min > 0.0, lerp(lerp(c00, c10, f.y), lerp(c01, c11, f.y), f.z));
}

fn lattice(q: vec3<f32>) -> vec3<f32> {
    let v = p.vol.x;
    return vec3<f32>(q.x / v, q.y / v, q.z / v);
}

fn sample(q: vec3<f32>) -> Sample {
    return sample_lattice(lattice(q));
}

// RGB of voxel g (w = its weight, 0 when its block is not allocated).
fn corner_color(g: vec3<i32>) -> vec4<f32> {
    let t = corner_texel(g);
    if (t.x == NONE) {
        return vec4<f32>(0.0);
    }
    return vec4<f32>(unpack4x8unorm(textureLoad(color, t).x).xyz, textureLoad(weight, t).x);
}

fn lerp3(a: vec3<f32>, b: vec3<f32>, t: f32) -> vec3<f32> {
    return vec3<f32>(lerp(a.x, b.x, t), lerp(a.y, b.y, t), lerp(a.z, b.z, t));
}

// The trilinear colour at q (the same rule), or NaN.
fn sample_color(q: vec3<f32>) -> vec3<f32> {
    let s = lattice(q);
    let g0f = floor(s);
    let f = s - g0f;
    let g0 = vec3<i32>(g0f);
    refresh(g0 >> vec3<u32>(3u));
    let c0 = corner_color(g0);
    let c1 = corner_color(g0 + vec3<i32>(1, 0, 0));
    let c2 = corner_color(g0 + vec3<i32>(0, 1, 0));
    let c3 = corner_color(g0 + vec3<i32>(1, 1, 0));
    let c4 = corner_color(g0 + vec3<i32>(0, 0, 1));
    let c5 = corner_color(g0 + vec3<i32>(1, 0, 1));
    let c6 = corner_color(g0 + vec3<i32>(0, 1, 1));
    let c7 = corner_color(g0 + vec3<i32>(1, 1, 1));
    let w_min = min(min(min(c0.w, c1.w), min(c2.w, c3.w)), min(min(c4.w, c5.w), min(c6.w, c7.w)));
    if (!(w_min > 0.0)) {
        return vec3<f32>(nan());
    }
    let c00 = lerp3(c0.xyz, c1.xyz, f.x);
    let c10 = lerp3(c2.xyz, c3.xyz, f.x);
    let c01 = lerp3(c4.xyz, c5.xyz, f.x);
    let c11 = lerp3(c6.xyz, c7.xyz, f.x);
    return lerp3(lerp3(c00, c10, f.y), lerp3(c01, c11, f.y), f.z);
}

// normalize(F(q + v e_a) - F(q - v e_a)) over the axes, or NaN when a sample is unknown or the
// gradient is 0.
fn gradient_normal(q: vec3<f32>) -> vec3<f32> {
    let v = p.vol.x;
    var g = vec3<f32>(0.0);
    var known = true;
    // one copy of the sample for the six (a loop, not unrolled: code size matters on CPU drivers)
    for (var i = 0u; i < 6u; i++) {
        let a = i >> 1u;
        let e = select(vec3<f32>(0.0), vec3<f32>(v), vec3<u32>(a) == vec3<u32>(0u, 1u, 2u));
        let sm = sample(select(q + e, q - e, (i & 1u) == 1u));
        known = known && sm.ok;
        let sign = select(1.0, -1.0, (i & 1u) == 1u);
        g += select(vec3<f32>(0.0), vec3<f32>(sign * sm.f), vec3<u32>(a) == vec3<u32>(0u, 1u, 2u));
    }
    if (!known) {
        return vec3<f32>(nan());
    }
    let n = sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
    if (!(n > 0.0 && finite(n))) {
        return vec3<f32>(nan());
    }
    return vec3<f32>(g.x / n, g.y / n, g.z / n);
}

// The rule's step past unallocated block k: per axis with dir != 0 the exit plane
// b = ((k + side) * 8) as f32 * v, t_a = (b - o) / dir; t = max(min_a t_a, t) + v / 16.
fn block_exit(k: vec3<i32>, t: f32, o: vec3<f32>, dir: vec3<f32>, side: vec3<i32>) -> f32 {
    let v = p.vol.x;
    let bnd = vec3<f32>((k + side) * 8) * v;
    let ta = select(vec3<f32>(bitcast<f32>(0x7f800000u)), (bnd - o) / dir, dir != vec3<f32>(0.0));
    return max(min(min(ta.x, ta.y), ta.z), t) + v / BLOCK_EXIT_DIVISOR;
}

@compute @workgroup_size(8, 8, 1)
fn raycast(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let row = gid.y;
    if (col >= p.size.x || row >= p.size.y) {
        return;
    }
    cache_valid = false;
    let v = p.vol.x;
    let mu = p.vol.y;
    let r = vec3<f32>((f32(col) - p.intr.z) / p.intr.x, (f32(row) - p.intr.w) / p.intr.y, 1.0);
    let n = sqrt(r.x * r.x + r.y * r.y + 1.0);
    let dw = rotate(p.t_wc, r);
    let dir = vec3<f32>(dw.x / n, dw.y / n, dw.z / n);
    let o = vec3<f32>(p.t_wc[0].w, p.t_wc[1].w, p.t_wc[2].w);
    // the exit plane of a block along each axis: the block's far side in the ray's direction
    let side = vec3<i32>(dir > vec3<f32>(0.0));
    var t = p.vol.z * n;
    let t_end = p.vol.w * n;
    var have_prev = false;
    var tp = 0.0;
    var fp = 0.0;
    var hit = false;
    var ts = 0.0;
    loop {
        if (!(t <= t_end)) {
            break;
        }
        let s = lattice(o + t * dir);
        let k = vec3<i32>(floor(s)) >> vec3<u32>(3u);
        if (!may_be_allocated(k)) {
            // no block of this superblock is allocated: walk its blocks (the rule's steps, one
            // block at a time) without looking any up
            have_prev = false;
            let sb = (k + vec3<i32>(i32(KEY_BIAS))) >> vec3<u32>(3u);
            loop {
                let kk = vec3<i32>(floor(lattice(o + t * dir))) >> vec3<u32>(3u);
                if (!(t <= t_end) || any(((kk + vec3<i32>(i32(KEY_BIAS))) >> vec3<u32>(3u)) != sb)) {
                    break;
                }
                t = block_exit(kk, t, o, dir, side);
            }
            continue;
        }
        refresh(k);
        if (s000 == NONE) {
            // no sample in this block's cells can be known: skip to where the ray leaves it
            have_prev = false;
            t = block_exit(k, t, o, dir, side);
            continue;
        }
        let smp = sample_lattice(s);
        if (!smp.ok) {
            have_prev = false;
            t += v;
            continue;
        }
        if (have_prev && fp > 0.0 && smp.f <= 0.0) {
            ts = tp + (t - tp) * fp / (fp - smp.f);
            hit = true;
            break;
        }
        have_prev = true;
        tp = t;
        fp = smp.f;
        t += select(v, max(v, STEP_FRACTION * smp.f * mu), smp.f > 0.0);
    }
    let at = vec3<u32>(col, row, 0u);
    if (!hit) {
        textureStore(out_vertex, at, vec4<f32>(nan(), nan(), nan(), 0.0));
        textureStore(out_normal, at, vec4<f32>(nan(), nan(), nan(), 0.0));
        textureStore(out_color, at, vec4<f32>(nan(), nan(), nan(), 0.0));
        return;
    }
    let vert = o + ts * dir;
    textureStore(out_vertex, at, vec4<f32>(vert, ts / n));
    textureStore(out_normal, at, vec4<f32>(gradient_normal(vert), 0.0));
    textureStore(out_color, at, vec4<f32>(sample_color(vert), 0.0));
}
