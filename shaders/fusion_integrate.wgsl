// One frame of the GPU volume (src/fusion/volume/integrate.rs), one submission, in this order:
//   touch              per 8 x 8 tile of pixels: the pixels' inputs into the frame textures,
//                      and every block of their truncation bands (the CPU reference's block
//                      range) looked up once in the block table: a block found is stamped with
//                      the frame number (the first stamp appends it to the active list); a block
//                      not found is put once in the frame's candidate set.
//   prepare_alloc      one invocation: the allocation's indirect workgroup counts.
//   allocate           per candidate: a block index under the budget, the key inserted in the
//                      block table, the block appended to the active list; else refused.
//   prepare_integrate  one invocation: the integration's indirect workgroup counts.
//   integrate          per voxel of the active blocks: the reference's projective update.
// touch_list does touch's block part for a list of block keys (Volume::allocate_blocks).
// The counters are the named fields of `counts` (Counts); the frame's are cleared by the host
// before touch. The math is the reference's, in f32 and in its order (docs/fusion.md).

// Params, Counts and the constants come from src/fusion/volume/integrate.rs and table.rs. The
// parameters are read from a storage buffer, not a uniform one: lavapipe (Mesa 22.3)
// specialises a kernel on the uniform values its branches read and compiles it again each time
// it is bound, which cost the touch pass about 190 ms a frame (docs/fusion.md).

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> depth_in: array<f32>;
@group(0) @binding(2) var<storage, read> color_in: array<u32>;
@group(0) @binding(3) var<storage, read> conf_in: array<f32>;
// the frame for integration, per pixel: depth (0 = the pixel is not fused), weight (read with a
// confidence map only), RGBA8 colour (read with a colour image only)
@group(0) @binding(4) var frame_depth_out: texture_storage_2d<r32float, write>;
@group(0) @binding(18) var frame_weight_out: texture_storage_2d<r32float, write>;
@group(0) @binding(19) var frame_color_out: texture_storage_2d<r32uint, write>;
// block table: keys in [0, capacity), slot indices in [capacity, 2 capacity)
@group(0) @binding(5) var table_tex: texture_storage_2d<r32uint, read>;
@group(0) @binding(6) var<storage, read_write> stamps: array<atomic<u32>>;
// the frame's candidate set: keys in [0, F), the candidate list in [F, 2 F)
@group(0) @binding(7) var<storage, read_write> frame_tab: array<atomic<u32>>;
@group(0) @binding(8) var<storage, read_write> active_list: array<u32>;
@group(0) @binding(9) var<storage, read_write> counts: Counts;
@group(0) @binding(10) var<storage, read_write> table_rw: array<atomic<u32>>;
@group(0) @binding(11) var<storage, read_write> block_keys: array<u32>;
@group(0) @binding(12) var<storage, read_write> args: array<u32>;
@group(0) @binding(13) var frame_depth: texture_storage_2d<r32float, read>;
@group(0) @binding(20) var frame_weight: texture_storage_2d<r32float, read>;
@group(0) @binding(21) var frame_color: texture_storage_2d<r32uint, read>;
@group(0) @binding(14) var tsdf: texture_storage_3d<r32float, read_write>;
@group(0) @binding(15) var weight: texture_storage_3d<r32float, read_write>;
@group(0) @binding(16) var color: texture_storage_3d<r32uint, read_write>;
@group(0) @binding(17) var<storage, read> keys_in: array<u32>;
@group(0) @binding(22) var<storage, read_write> occupancy: array<atomic<u32>>;

// #include fusion

// ------------------------------------------------------------------------------ touch

// The block table's and the candidate set's sizes, and the frame number, read from p once per
// invocation.
struct Tables {
    /// block table capacity - 1
    mask: u32,
    /// candidate set capacity - 1
    fmask: u32,
    frame: u32,
}

fn tables() -> Tables {
    return Tables(p.table.x, p.table.z, p.frame.w);
}

// Block k is in this frame's band: stamp it, or make it a candidate.
fn touch_block(k: vec3<i32>, tab: Tables) {
    let frame = tab.frame;
    let s = table_slot(k, tab.mask);
    if (s != NONE) {
        if (atomicLoad(&stamps[s]) != frame) {
            if (atomicExchange(&stamps[s], frame) != frame) {
                atomicAdd(&counts.touched, 1u);
                active_list[atomicAdd(&counts.active_blocks, 1u)] = table(tab.mask + 1u + s);
            }
        }
        return;
    }
    // not in the volume: once in the frame's candidate set
    let key = pack_key(k);
    let fmask = tab.fmask;
    var f = hash_slot(k, fmask);
    for (var i = 0u; i < MAX_PROBES; i++) {
        if (atomicLoad(&frame_tab[f]) == key) {
            return;
        }
        loop {
            let r = atomicCompareExchangeWeak(&frame_tab[f], 0u, key);
            if (r.exchanged) {
                atomicAdd(&counts.touched, 1u);
                let c = atomicAdd(&counts.candidates, 1u);
                atomicStore(&frame_tab[fmask + 1u + c], key);
                return;
            }
            if (r.old_value == key) {
                return;
            }
            if (r.old_value != 0u) {
                break;
            }
            // a weak exchange may fail spuriously: try the slot again
        }
        f = (f + 1u) & fmask;
    }
    atomicAdd(&counts.overflow, 1u);
}

// The parameters the touch pass reads per pixel, read from p once per invocation (p is a
// storage buffer, and a storage load costs more than the math here).
struct TouchParams {
    /// voxel size, truncation, depth min, depth max
    vol: vec4<f32>,
    /// fx, fy, cx, cy
    intr: vec4<f32>,
    t_wc: array<vec4<f32>, 3>,
    with_conf: bool,
}

fn touch_params() -> TouchParams {
    return TouchParams(p.vol, p.intr, p.t_wc, (p.frame.z & F_CONFIDENCE) != 0u);
}

fn valid_depth(d: f32, tp: TouchParams) -> bool {
    return finite(d) && d >= tp.vol.z && d <= tp.vol.w && d > 0.0;
}

fn valid_weight(w: f32) -> bool {
    return finite(w) && w > 0.0;
}

struct Box {
    lo: vec3<i32>,
    hi: vec3<i32>,
}

// The blocks of the truncation band of pixel (col, row) at depth d (the reference's range):
// p_c = (((u - cx) / fx) * d, ((v - cy) / fy) * d, d), p_w = T_wc p_c, per axis
// floor_div(floor((p_w - mu) / v), 8) ..= floor_div(ceil((p_w + mu) / v), 8).
fn band(col: u32, row: u32, d: f32, tp: TouchParams) -> Box {
    let v = tp.vol.x;
    let mu = tp.vol.y;
    let rx = (f32(col) - tp.intr.z) / tp.intr.x;
    let ry = (f32(row) - tp.intr.w) / tp.intr.y;
    let pw = transform(tp.t_wc, vec3<f32>(rx * d, ry * d, d));
    let glo = vec3<i32>(floor((pw - vec3<f32>(mu)) / v));
    let ghi = vec3<i32>(ceil((pw + vec3<f32>(mu)) / v));
    return Box(glo >> vec3<u32>(3u), ghi >> vec3<u32>(3u));
}

// A box clipped to the key range: blocks outside it are never wrapped.
fn clip(b: Box) -> Box {
    let bias = i32(KEY_BIAS);
    return Box(max(b.lo, vec3<i32>(-bias)), min(b.hi, vec3<i32>(bias - 1)));
}

// The pixel's depth when it is fused (valid depth and, with a confidence map, valid
// confidence), else 0.
fn fused_depth(pix: u32, tp: TouchParams) -> f32 {
    let d = depth_in[pix];
    var w = 1.0;
    if (tp.with_conf) {
        w = conf_in[pix];
    }
    return select(0.0, d, valid_depth(d, tp) && valid_weight(w));
}

// Pixels per invocation: a tile of TILE x TILE.
const TILE: u32 = 8u;

// One invocation per tile of pixels. Pass 1 writes the tile's frame textures and the bounding
// box of its pixels' block boxes; when that box holds at most 128 blocks, pass 2 marks each
// pixel's blocks in a 128-bit mask and every marked block is touched once. (Else, at a depth
// discontinuity, each pixel touches the blocks of its box that are not in the previous pixel's.)
@compute @workgroup_size(8, 8, 1)
fn touch(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w = p.frame.x;
    let x0 = gid.x * TILE;
    let y0 = gid.y * TILE;
    if (x0 >= w || y0 >= p.frame.y) {
        return;
    }
    let x1 = min(x0 + TILE, w);
    let y1 = min(y0 + TILE, p.frame.y);
    let tp = touch_params();
    let tab = tables();
    let with_conf = tp.with_conf;
    let with_color = (p.frame.z & F_COLOR) != 0u;
    var lo = vec3<i32>(i32(KEY_BIAS));
    var hi = vec3<i32>(-i32(KEY_BIAS));
    for (var row = y0; row < y1; row++) {
        for (var col = x0; col < x1; col++) {
            let pix = row * w + col;
            let at = vec2<u32>(col, row);
            let d = fused_depth(pix, tp);
            textureStore(frame_depth_out, at, vec4<f32>(d, 0.0, 0.0, 0.0));
            if (with_conf) {
                textureStore(frame_weight_out, at, vec4<f32>(conf_in[pix], 0.0, 0.0, 0.0));
            }
            if (with_color) {
                textureStore(frame_color_out, at, vec4<u32>(color_in[pix], 0u, 0u, 0u));
            }
            if (d > 0.0) {
                let b = band(col, row, d, tp);
                let c = clip(b);
                if (any(c.lo != b.lo) || any(c.hi != b.hi)) {
                    atomicAdd(&counts.out_of_range, 1u);
                }
                lo = min(lo, c.lo);
                hi = max(hi, c.hi);
            }
        }
    }
    if (any(hi < lo)) {
        return;
    }
    let ext = vec3<u32>(hi - lo) + vec3<u32>(1u);
    if (ext.x * ext.y * ext.z <= 128u) {
        var m0 = 0u;
        var m1 = 0u;
        var m2 = 0u;
        var m3 = 0u;
        for (var row = y0; row < y1; row++) {
            for (var col = x0; col < x1; col++) {
                let d = fused_depth(row * w + col, tp);
                if (d > 0.0) {
                    let c = clip(band(col, row, d, tp));
                    for (var kz = c.lo.z; kz <= c.hi.z; kz++) {
                        for (var ky = c.lo.y; ky <= c.hi.y; ky++) {
                            for (var kx = c.lo.x; kx <= c.hi.x; kx++) {
                                let q = vec3<u32>(vec3<i32>(kx, ky, kz) - lo);
                                let i = q.x + ext.x * (q.y + ext.y * q.z);
                                let bit = 1u << (i & 31u);
                                let word = i >> 5u;
                                m0 |= select(0u, bit, word == 0u);
                                m1 |= select(0u, bit, word == 1u);
                                m2 |= select(0u, bit, word == 2u);
                                m3 |= select(0u, bit, word == 3u);
                            }
                        }
                    }
                }
            }
        }
        for (var word = 0u; word < 4u; word++) {
            var m = select(select(m3, m2, word == 2u), select(m1, m0, word == 0u), word < 2u);
            loop {
                if (m == 0u) {
                    break;
                }
                let i = firstTrailingBit(m) + 32u * word;
                m &= m - 1u;
                let q = vec3<u32>(i % ext.x, (i / ext.x) % ext.y, i / (ext.x * ext.y));
                touch_block(lo + vec3<i32>(q), tab);
            }
        }
        return;
    }
    var prev = Box(vec3<i32>(1), vec3<i32>(0));
    for (var row = y0; row < y1; row++) {
        for (var col = x0; col < x1; col++) {
            let d = fused_depth(row * w + col, tp);
            if (d > 0.0) {
                let c = clip(band(col, row, d, tp));
                for (var kz = c.lo.z; kz <= c.hi.z; kz++) {
                    for (var ky = c.lo.y; ky <= c.hi.y; ky++) {
                        for (var kx = c.lo.x; kx <= c.hi.x; kx++) {
                            let k = vec3<i32>(kx, ky, kz);
                            if (!(all(k >= prev.lo) && all(k <= prev.hi))) {
                                touch_block(k, tab);
                            }
                        }
                    }
                }
                prev = c;
            }
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn touch_list(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    if (i >= p.table.w) {
        return;
    }
    touch_block(unpack_key(keys_in[i]), tables());
}

// ---------------------------------------------------------------------------- allocate

@compute @workgroup_size(1, 1, 1)
fn prepare_alloc() {
    let n = atomicLoad(&counts.candidates);
    args[0] = (n + 63u) / 64u;
    args[1] = 1u;
    args[2] = 1u;
}

@compute @workgroup_size(64, 1, 1)
fn allocate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c >= atomicLoad(&counts.candidates)) {
        return;
    }
    let fmask = p.table.z;
    let key = atomicLoad(&frame_tab[fmask + 1u + c]);
    let budget = p.table.y;
    if (atomicLoad(&counts.allocated) >= budget) {
        atomicAdd(&counts.refused, 1u);
        return;
    }
    let idx = atomicAdd(&counts.allocated, 1u);
    if (idx >= budget) {
        atomicAdd(&counts.refused, 1u);
        return;
    }
    // the candidates are distinct and none is in the table: the key takes the first empty slot
    let mask = p.table.x;
    var s = hash_slot(unpack_key(key), mask);
    for (var i = 0u; i < MAX_PROBES; i++) {
        loop {
            let r = atomicCompareExchangeWeak(&table_rw[s], 0u, key);
            if (r.exchanged) {
                atomicStore(&table_rw[mask + 1u + s], idx);
                atomicStore(&stamps[s], p.frame.w);
                block_keys[idx] = key;
                let o = occupancy_bit(unpack_key(key));
                atomicOr(&occupancy[o >> 5u], 1u << (o & 31u));
                atomicAdd(&counts.new_blocks, 1u);
                active_list[atomicAdd(&counts.active_blocks, 1u)] = idx;
                return;
            }
            if (r.old_value != 0u) {
                break;
            }
        }
        s = (s + 1u) & mask;
    }
    // no empty slot within MAX_PROBES: the block is refused and its index is lost
    block_keys[idx] = 0u;
    atomicAdd(&counts.overflow, 1u);
    atomicAdd(&counts.lost, 1u);
    atomicAdd(&counts.refused, 1u);
}

// --------------------------------------------------------------------------- integrate

// An observed voxel's tsdf as the atlas stores it: a 0 as -0.0 (the same number), so that the
// bits are 0 exactly where the weight is 0 and the raycast reads no weights (atlas.rs). On the
// bits: a compiler may treat the signs of zeros as interchangeable.
fn stored_tsdf(f: f32) -> f32 {
    let b = bitcast<u32>(f);
    return bitcast<f32>(select(b, 0x80000000u, b == 0u));
}

@compute @workgroup_size(1, 1, 1)
fn prepare_integrate() {
    // the allocation counter may have passed the budget while racing: clamp it
    atomicMin(&counts.allocated, p.table.y);
    let n = atomicLoad(&counts.active_blocks);
    args[4] = min(n, 65535u);
    args[5] = (n + 65534u) / 65535u;
    args[6] = 1u;
}

// One workgroup per active block, each invocation a column of 8 voxels along z (lanes along x,
// so a subgroup of 8 reads and writes 32 contiguous bytes of each atlas). Declared
// one-dimensional because subgroup builtins require it.
@compute @workgroup_size(64, 1, 1)
fn integrate(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
// #if SUBGROUPS
    @builtin(subgroup_invocation_id) sg_lane: u32,
// #endif
) {
    let b = wid.x + wid.y * 65535u;
    let live = b < atomicLoad(&counts.active_blocks);
    let lxy = vec2<u32>(li & 7u, li >> 3u);
    var n = 0u;
    if (live) {
        let idx = active_list[b];
        let k = unpack_key(block_keys[idx]);
        let v = p.vol.x;
        let mu = p.vol.y;
        let fx = p.intr.x;
        let fy = p.intr.y;
        let cx = p.intr.z;
        let cy = p.intr.w;
        let wf = f32(p.frame.x);
        let hf = f32(p.frame.y);
        let with_color = (p.frame.z & F_COLOR) != 0u;
        let with_conf = (p.frame.z & F_CONFIDENCE) != 0u;
        // read once: p is a storage buffer, and a storage load costs more than the math here
        let t_cw = p.t_cw;
        let w_cap = p.cap.x;
        let rows = p.atlas.x;
        let gxy = k.xy * 8 + vec2<i32>(lxy);
        for (var lz = 0u; lz < 8u; lz++) {
            let g = vec3<i32>(gxy, k.z * 8 + i32(lz));
            let pc = transform(t_cw, vec3<f32>(f32(g.x) * v, f32(g.y) * v, f32(g.z) * v));
            if (pc.z <= 0.0) {
                continue;
            }
            let u = fx * pc.x / pc.z + cx;
            let vv = fy * pc.y / pc.z + cy;
            let ui = floor(u + 0.5);
            let vi = floor(vv + 0.5);
            if (!(ui >= 0.0 && ui < wf && vi >= 0.0 && vi < hf)) {
                continue;
            }
            let at = vec2<i32>(i32(ui), i32(vi));
            let d = textureLoad(frame_depth, at).x;
            if (!(d > 0.0)) {
                continue;
            }
            var w_obs = 1.0;
            if (with_conf) {
                w_obs = textureLoad(frame_weight, at).x;
            }
            let rx = (u - cx) / fx;
            let ry = (vv - cy) / fy;
            let lambda = sqrt(1.0 + rx * rx + ry * ry);
            let sdf = (d - pc.z) * lambda;
            if (sdf < -mu) {
                continue;
            }
            let obs = min(1.0, sdf / mu);
            let t = voxel_texel(idx, vec3<u32>(lxy, lz), rows);
            let w_old = textureLoad(weight, t).x;
            let f_old = textureLoad(tsdf, t).x;
            let w_sum = w_old + w_obs;
            textureStore(tsdf, t, vec4<f32>(stored_tsdf((f_old * w_old + obs * w_obs) / w_sum), 0.0, 0.0, 0.0));
            if (with_color) {
                let c_old = unpack4x8unorm(textureLoad(color, t).x).xyz;
                let c_obs = unpack4x8unorm(textureLoad(frame_color, at).x).xyz;
                let c = (c_old * w_old + c_obs * w_obs) / w_sum;
                textureStore(color, t, vec4<u32>(pack4x8unorm(vec4<f32>(c, 1.0)), 0u, 0u, 0u));
            }
            textureStore(weight, t, vec4<f32>(min(w_sum, w_cap), 0.0, 0.0, 0.0));
            n += 1u;
        }
    }
    // the voxels updated: one atomic per subgroup where the device has them
// #if SUBGROUPS
    let total = subgroupAdd(n);
    if (sg_lane == 0u && total > 0u) {
        atomicAdd(&counts.voxels, total);
    }
// #else
    if (n > 0u) {
        atomicAdd(&counts.voxels, n);
    }
// #endif
}
