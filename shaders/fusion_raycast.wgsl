// Raycast of the GPU volume (src/fusion/volume.rs): per pixel, the CPU reference's marching
// rule (fusion::reference::raycast_pixel, docs/fusion.md), trilinear samples across block
// boundaries through block-table lookups, the normal from the tsdf gradient and the colour at
// the hit. Outputs, 4-channel tensors (rgba32float, src/gpu/tensor.rs):
//   vertex: world x, y, z, camera depth (no hit: NaN, NaN, NaN, 0)
//   normal: world nx, ny, nz, 0 (NaN when no hit or unknown)
//   color:  r, g, b, 0 (NaN when no hit or unknown)

// FusionParams and the constants come from src/fusion/volume.rs.

@group(0) @binding(0) var<uniform> p: FusionParams;
@group(0) @binding(1) var<storage, read> table: array<u32>;
@group(0) @binding(2) var tsdf: texture_3d<f32>;
@group(0) @binding(3) var weight: texture_3d<f32>;
@group(0) @binding(4) var color: texture_3d<u32>;
@group(0) @binding(5) var out_vertex: texture_storage_3d<rgba32float, write>;
@group(0) @binding(6) var out_normal: texture_storage_3d<rgba32float, write>;
@group(0) @binding(7) var out_color: texture_storage_3d<rgba32float, write>;

// #include fusion

// The last block looked up by this invocation (the march stays in a block for many steps).
var<private> cached_key: vec3<i32>;
var<private> cached_slot: u32;
var<private> cache_valid: bool;

fn lookup_cached(k: vec3<i32>) -> u32 {
    if (!cache_valid || any(k != cached_key)) {
        cached_key = k;
        cached_slot = lookup(k);
        cache_valid = true;
    }
    return cached_slot;
}

fn corner(c: u32) -> vec3<i32> {
    return vec3<i32>(i32(c & 1u), i32((c >> 1u) & 1u), i32(c >> 2u));
}

// The atlas texels of the 8 corners g0 + corner(c) of the cell at g0 (order i + 2 j + 4 k),
// when every corner's block is allocated.
struct Cell {
    ok: bool,
    t: array<vec3<u32>, 8>,
}

fn cell_texels(g0: vec3<i32>) -> Cell {
    var out: Cell;
    out.ok = false;
    let k = g0 >> vec3<u32>(3u);
    let l = vec3<u32>(g0 - k * 8);
    let s0 = lookup_cached(k);
    if (s0 == NONE) {
        return out;
    }
    if (all(l < vec3<u32>(7u))) {
        // the whole cell lies in one block
        for (var c = 0u; c < 8u; c++) {
            out.t[c] = voxel_texel(s0, l + vec3<u32>(corner(c)));
        }
        out.ok = true;
        return out;
    }
    // the cell crosses into the next block along the axes where l = 7: look each needed block
    // up once (code dx + 2 dy + 4 dz)
    let cross = vec3<i32>(l == vec3<u32>(7u));
    var slots: array<u32, 8>;
    for (var code = 0u; code < 8u; code++) {
        let dk = corner(code);
        if (any(dk > cross)) {
            continue;
        }
        var s = s0;
        if (code != 0u) {
            s = lookup(k + dk);
        }
        if (s == NONE) {
            return out;
        }
        slots[code] = s;
    }
    for (var c = 0u; c < 8u; c++) {
        let g = g0 + corner(c);
        let dk = (g >> vec3<u32>(3u)) - k;
        let code = u32(dk.x + 2 * dk.y + 4 * dk.z);
        out.t[c] = voxel_texel(slots[code], vec3<u32>(g & vec3<i32>(7)));
    }
    out.ok = true;
    return out;
}

struct Sample {
    ok: bool,
    f: f32,
}

// The cell and fractions of world point q: g0 = floor(q / v), f = q / v - g0.
fn cell_of(q: vec3<f32>) -> vec3<f32> {
    let v = p.vol.x;
    return vec3<f32>(q.x / v, q.y / v, q.z / v);
}

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    return a * (1.0 - t) + b * t;
}

// Along x, then y, then z (the reference's trilerp).
fn trilerp(c: array<f32, 8>, f: vec3<f32>) -> f32 {
    let c00 = lerp(c[0], c[1], f.x);
    let c10 = lerp(c[2], c[3], f.x);
    let c01 = lerp(c[4], c[5], f.x);
    let c11 = lerp(c[6], c[7], f.x);
    return lerp(lerp(c00, c10, f.y), lerp(c01, c11, f.y), f.z);
}

// The trilinear tsdf at world point q; unknown unless the 8 corners are allocated with W > 0.
fn sample(q: vec3<f32>) -> Sample {
    var out: Sample;
    out.ok = false;
    let s = cell_of(q);
    let g0f = floor(s);
    let cell = cell_texels(vec3<i32>(g0f));
    if (!cell.ok) {
        return out;
    }
    var c: array<f32, 8>;
    for (var i = 0u; i < 8u; i++) {
        if (!(textureLoad(weight, cell.t[i], 0).x > 0.0)) {
            return out;
        }
        c[i] = textureLoad(tsdf, cell.t[i], 0).x;
    }
    out.f = trilerp(c, s - g0f);
    out.ok = true;
    return out;
}

// The trilinear colour at q (same rule), or NaN.
fn sample_color(q: vec3<f32>) -> vec3<f32> {
    let s = cell_of(q);
    let g0f = floor(s);
    let cell = cell_texels(vec3<i32>(g0f));
    if (!cell.ok) {
        return vec3<f32>(nan());
    }
    var r: array<f32, 8>;
    var g: array<f32, 8>;
    var b: array<f32, 8>;
    for (var i = 0u; i < 8u; i++) {
        if (!(textureLoad(weight, cell.t[i], 0).x > 0.0)) {
            return vec3<f32>(nan());
        }
        let c = unpack4x8unorm(textureLoad(color, cell.t[i], 0).x);
        r[i] = c.x;
        g[i] = c.y;
        b[i] = c.z;
    }
    let f = s - g0f;
    return vec3<f32>(trilerp(r, f), trilerp(g, f), trilerp(b, f));
}

// normalize(F(q + v e_a) - F(q - v e_a)) over the axes, or NaN when a sample is unknown or the
// gradient is 0.
fn gradient_normal(q: vec3<f32>) -> vec3<f32> {
    let v = p.vol.x;
    var g = vec3<f32>(0.0);
    for (var a = 0u; a < 3u; a++) {
        var hi = q;
        var lo = q;
        hi[a] = hi[a] + v;
        lo[a] = lo[a] - v;
        let sh = sample(hi);
        let sl = sample(lo);
        if (!sh.ok || !sl.ok) {
            return vec3<f32>(nan());
        }
        g[a] = sh.f - sl.f;
    }
    let n = sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
    if (!(n > 0.0 && finite(n))) {
        return vec3<f32>(nan());
    }
    return vec3<f32>(g.x / n, g.y / n, g.z / n);
}

@compute @workgroup_size(8, 8, 1)
fn raycast(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let row = gid.y;
    if (col >= p.frame.x || row >= p.frame.y) {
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
    var t = p.vol.z * n;
    let t_end = p.vol.w * n;
    var have_prev = false;
    var tp = 0.0;
    var fp = 0.0;
    var hit = false;
    var ts = 0.0;
    while (t <= t_end) {
        let x = o + t * dir;
        let k = vec3<i32>(floor(cell_of(x))) >> vec3<u32>(3u);
        if (lookup_cached(k) == NONE) {
            // no sample in this block's cells can be known: skip to where the ray leaves it
            have_prev = false;
            var t_exit = bitcast<f32>(0x7f800000u);
            for (var a = 0u; a < 3u; a++) {
                if (dir[a] != 0.0) {
                    let s = select(0, 1, dir[a] > 0.0);
                    let bnd = f32((k[a] + s) * 8) * v;
                    t_exit = min(t_exit, (bnd - o[a]) / dir[a]);
                }
            }
            t = max(t_exit, t) + v / BLOCK_EXIT_DIVISOR;
            continue;
        }
        let s = sample(x);
        if (!s.ok) {
            have_prev = false;
            t += v;
            continue;
        }
        if (have_prev && fp > 0.0 && s.f <= 0.0) {
            ts = tp + (t - tp) * fp / (fp - s.f);
            hit = true;
            break;
        }
        have_prev = true;
        tp = t;
        fp = s.f;
        if (s.f > 0.0) {
            t += max(v, STEP_FRACTION * s.f * mu);
        } else {
            t += v;
        }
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
