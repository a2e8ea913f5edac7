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
//
// Empty space is skipped with a range map (as Open3D and InfiniTAM do): `range_blocks`, one
// invocation per allocated block, projects the block's box (widened by RANGE_PAD voxels, clipped
// to z >= depth min) into the view and widens the camera-depth interval [z_min, z_max] of every
// tile of RANGE_TILE x RANGE_TILE pixels it covers. A ray of a tile then marches only over
// [z_min n - RANGE_LEAD v, z_max n + v] (n = |r|, so t = z n): before and after it every block
// on the ray is unallocated, where the reference's rule only steps from block to block and
// cannot hit. Its block steps depend on the block alone (the exit point of the block the ray is
// in), so a march started RANGE_LEAD voxels (more than a block's diagonal) early takes the reference's steps
// from the first block both visit, before it reaches an allocated one.

// Params and the constants come from src/fusion/volume/raycast.rs and table.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var table_tex: texture_storage_2d<r32uint, read>;
// one bit per superblock of 8^3 blocks, set when one of its blocks is allocated
@group(0) @binding(8) var occupancy_tex: texture_storage_2d<r32uint, read>;
@group(0) @binding(2) var tsdf: texture_storage_3d<r32float, read>;
// (no weight atlas: an observed voxel's tsdf is never stored as +0.0, a 0 is stored as -0.0,
// so the tsdf's bits are 0 exactly where the weight is 0; src/fusion/volume/atlas.rs)
@group(0) @binding(4) var color: texture_storage_3d<r32uint, read>;
@group(0) @binding(5) var out_vertex: texture_storage_3d<rgba32float, write>;
@group(0) @binding(6) var out_normal: texture_storage_3d<rgba32float, write>;
@group(0) @binding(7) var out_color: texture_storage_3d<rgba32float, write>;
// the view's range map, 2 words a tile: !bits(z_min) (0: no block in the tile) and bits(z_max),
// widened with atomicMax (positive floats order as their bits); read by the raycast as `range`
@group(0) @binding(9) var<storage, read_write> range_rw: array<atomic<u32>>;
@group(0) @binding(10) var<storage, read> range: array<u32>;
// the volume's block keys by atlas slot (0: a slot lost to a full table), its counters (the
// slots handed out) and the range pass's indirect arguments
@group(0) @binding(11) var<storage, read> block_keys: array<u32>;
@group(0) @binding(12) var<storage, read_write> counts: Counts;
@group(0) @binding(13) var<storage, read_write> args: array<u32>;

// #include fusion

// The atlas tiles (slot_tile) of blocks k + (dx, dy, dz), d in {0, 1}^3, for the block k =
// `cached` of the cell the last sample was in (NONE where not allocated). A neighbour is looked
// up only when a cell needs it (a cell of local coordinate 7 along an axis reaches into the next
// block along it) and k itself is allocated; `looked` has bit c = dx + 2 dy + 4 dz set for the
// tiles looked up since k became `cached`.
var<private> cached: vec3<i32>;
var<private> cache_valid: bool;
var<private> looked: u32;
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

// The atlas tile of slot s, or NONE.
fn tile_of(s: u32) -> u32 {
    return select(slot_tile(s, p.size.w), NONE, s == NONE);
}

// Whether block k is the cached one.
fn is_cached(k: vec3<i32>) -> bool {
    return cache_valid && all(k == cached);
}

// Caches block k (its tile: NONE unless `occupied`, its superblock's bit, and the table has it).
fn cache_block(k: vec3<i32>, occupied: bool) {
    cached = k;
    cache_valid = true;
    looked = 1u;
    s000 = NONE;
    if (occupied) {
        s000 = tile_of(lookup(k, p.size.z));
    }
    s100 = NONE;
    s010 = NONE;
    s110 = NONE;
    s001 = NONE;
    s101 = NONE;
    s011 = NONE;
    s111 = NONE;
}

fn refresh(k: vec3<i32>) {
    if (!is_cached(k)) {
        cache_block(k, may_be_allocated(k));
    }
}

// The neighbours of `cached` the cell at g0 (in block `cached`) reaches into, looked up if not
// yet: the non-empty subsets c of the axes along which g0's local coordinate is 7.
fn refresh_cell(g0: vec3<i32>) {
    if (s000 == NONE) {
        // no sample of this block's cells is known: no neighbour is needed
        return;
    }
    let l = g0 & vec3<i32>(7);
    look_up_neighbours(select(0u, 1u, l.x == 7) | select(0u, 2u, l.y == 7) | select(0u, 4u, l.z == 7));
}

// The neighbours cached + d of `cached` for the non-empty subsets d of the axes in e (bits x, y,
// z), looked up if not yet.
fn look_up_neighbours(e: u32) {
    // the non-empty subsets of e as a bit set, 8 bits for each e: 0, {1}, {2}, {1 2 3}, {4},
    // {1 4 5}, {2 4 6}, {1 .. 7}
    let subsets = (select(0x0e040200u, 0xfe543210u, e >= 4u) >> (8u * (e & 3u))) & 0xffu;
    var todo = subsets & ~looked;
    looked |= todo;
    // one copy of the lookup (code size matters on CPU drivers)
    loop {
        if (todo == 0u) {
            break;
        }
        let c = firstTrailingBit(todo);
        todo &= todo - 1u;
        let d = vec3<u32>(c & 1u, (c >> 1u) & 1u, c >> 2u);
        let s = tile_of(lookup(cached + vec3<i32>(d), p.size.z));
        s100 = select(s100, s, c == 1u);
        s010 = select(s010, s, c == 2u);
        s110 = select(s110, s, c == 3u);
        s001 = select(s001, s, c == 4u);
        s101 = select(s101, s, c == 5u);
        s011 = select(s011, s, c == 6u);
        s111 = select(s111, s, c == 7u);
    }
}

// The texels of a cell's corners: per axis the local coordinates of its low and high corners
// (x, y, and 8 z, the tile's layout) and the tile of each corner (the neighbour block along the
// axes where its high coordinate wraps to 0; NONE where not allocated).
struct Cell {
    x0: u32,
    x1: u32,
    y0: u32,
    y1: u32,
    z0: u32,
    z1: u32,
    t000: u32,
    t100: u32,
    t010: u32,
    t110: u32,
    t001: u32,
    t101: u32,
    t011: u32,
    t111: u32,
}

// The cell at voxel g0, whose block is `cached` (refresh, refresh_cell).
fn cell(g0: vec3<i32>) -> Cell {
    let l = vec3<u32>(g0 & vec3<i32>(7));
    let h = (l + vec3<u32>(1u)) & vec3<u32>(7u);
    let e = l == vec3<u32>(7u);
    let y0 = select(select(s000, s100, e.x), select(s010, s110, e.x), e.y);
    let y1 = select(select(s001, s101, e.x), select(s011, s111, e.x), e.y);
    return Cell(l.x, h.x, l.y, h.y, 8u * l.z, 8u * h.z,
        s000, select(s000, s100, e.x), select(s000, s010, e.y), y0,
        select(s000, s001, e.z), select(select(s000, s100, e.x), select(s001, s101, e.x), e.z),
        select(select(s000, s010, e.y), select(s001, s011, e.y), e.z), select(y0, y1, e.z));
}

// The texel at local x + 8 z (xz) and y of a tile, or x = NONE for no tile.
fn tile_at(tile: u32, xz: u32, y: u32) -> vec3<u32> {
    if (tile == NONE) {
        return vec3<u32>(NONE);
    }
    return vec3<u32>(xz, (tile & 0xffffu) + y, tile >> 16u);
}

// The tsdf at texel t and whether it was observed (W > 0: its bits are not 0), as
// (1 or 0, tsdf); 0 for no texel.
fn corner_value(t: vec3<u32>) -> vec2<f32> {
    if (t.x == NONE) {
        return vec2<f32>(0.0);
    }
    let f = textureLoad(tsdf, t).x;
    return vec2<f32>(select(0.0, 1.0, bitcast<u32>(f) != 0u), f);
}

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    return a * (1.0 - t) + b * t;
}

struct Sample {
    ok: bool,
    f: f32,
}

// The 8 corners of a cell, (W > 0 as 1 or 0, tsdf) each, in the order i + 2 j + 4 k.
struct Corners {
    c0: vec2<f32>,
    c1: vec2<f32>,
    c2: vec2<f32>,
    c3: vec2<f32>,
    c4: vec2<f32>,
    c5: vec2<f32>,
    c6: vec2<f32>,
    c7: vec2<f32>,
}

// The trilinear value of a cell's corners at fractions f (along x, then y, then z, each as
// a (1 - t) + b t), and whether all 8 are observed (.x: 1 or 0).
fn trilerp(c: Corners, f: vec3<f32>) -> vec2<f32> {
    let w = min(min(min(c.c0.x, c.c1.x), min(c.c2.x, c.c3.x)), min(min(c.c4.x, c.c5.x), min(c.c6.x, c.c7.x)));
    let c00 = lerp(c.c0.y, c.c1.y, f.x);
    let c10 = lerp(c.c2.y, c.c3.y, f.x);
    let c01 = lerp(c.c4.y, c.c5.y, f.x);
    let c11 = lerp(c.c6.y, c.c7.y, f.x);
    return vec2<f32>(w, lerp(lerp(c00, c10, f.y), lerp(c01, c11, f.y), f.z));
}

// The trilinear tsdf at the point whose lattice coordinates are s = q / v (the reference's
// `sample`): g0 = floor(s), f = s - g0, corners in the order i + 2 j + 4 k, along x, then y,
// then z; unknown unless the 8 corners are allocated with W > 0.
fn sample_lattice(s: vec3<f32>) -> Sample {
    let g0f = floor(s);
    let f = s - g0f;
    let g0 = vec3<i32>(g0f);
    refresh(g0 >> vec3<u32>(3u));
    refresh_cell(g0);
    let c = cell(g0);
    let v = trilerp(Corners(
        corner_value(tile_at(c.t000, c.z0 + c.x0, c.y0)), corner_value(tile_at(c.t100, c.z0 + c.x1, c.y0)),
        corner_value(tile_at(c.t010, c.z0 + c.x0, c.y1)), corner_value(tile_at(c.t110, c.z0 + c.x1, c.y1)),
        corner_value(tile_at(c.t001, c.z1 + c.x0, c.y0)), corner_value(tile_at(c.t101, c.z1 + c.x1, c.y0)),
        corner_value(tile_at(c.t011, c.z1 + c.x0, c.y1)), corner_value(tile_at(c.t111, c.z1 + c.x1, c.y1))), f);
    return Sample(v.x > 0.0, v.y);
}

fn lattice(q: vec3<f32>) -> vec3<f32> {
    let v = p.vol.x;
    return vec3<f32>(q.x / v, q.y / v, q.z / v);
}

// RGB at texel t (0 for no texel).
fn corner_color(t: vec3<u32>) -> vec3<f32> {
    if (t.x == NONE) {
        return vec3<f32>(0.0);
    }
    return unpack4x8unorm(textureLoad(color, t).x).xyz;
}

fn lerp3(a: vec3<f32>, b: vec3<f32>, t: f32) -> vec3<f32> {
    return vec3<f32>(lerp(a.x, b.x, t), lerp(a.y, b.y, t), lerp(a.z, b.z, t));
}

// Whether the 8 corners of the cell of the point gradient_normal was last given are observed
// (it loads their tsdf; sample_color at the same point reads this instead).
var<private> hit_cell_observed: bool;

// The trilinear colour at q (the same rule), or NaN; q is the point gradient_normal was last
// given.
fn sample_color(q: vec3<f32>) -> vec3<f32> {
    if (!hit_cell_observed) {
        return vec3<f32>(nan());
    }
    let s = lattice(q);
    let g0f = floor(s);
    let f = s - g0f;
    let g0 = vec3<i32>(g0f);
    refresh(g0 >> vec3<u32>(3u));
    refresh_cell(g0);
    let c = cell(g0);
    let c0 = corner_color(tile_at(c.t000, c.z0 + c.x0, c.y0));
    let c1 = corner_color(tile_at(c.t100, c.z0 + c.x1, c.y0));
    let c2 = corner_color(tile_at(c.t010, c.z0 + c.x0, c.y1));
    let c3 = corner_color(tile_at(c.t110, c.z0 + c.x1, c.y1));
    let c4 = corner_color(tile_at(c.t001, c.z1 + c.x0, c.y0));
    let c5 = corner_color(tile_at(c.t101, c.z1 + c.x1, c.y0));
    let c6 = corner_color(tile_at(c.t011, c.z1 + c.x0, c.y1));
    let c7 = corner_color(tile_at(c.t111, c.z1 + c.x1, c.y1));
    let c00 = lerp3(c0, c1, f.x);
    let c10 = lerp3(c2, c3, f.x);
    let c01 = lerp3(c4, c5, f.x);
    let c11 = lerp3(c6, c7, f.x);
    return lerp3(lerp3(c00, c10, f.y), lerp3(c01, c11, f.y), f.z);
}

// (W > 0 as 1 or 0, tsdf) of voxel g, whose block is cached + d for d in {0, 1}^3 with that
// neighbour looked up (look_up_neighbours).
fn voxel_value(g: vec3<i32>) -> vec2<f32> {
    let d = vec3<u32>((g >> vec3<u32>(3u)) - cached);
    let ex = d.x != 0u;
    let ey = d.y != 0u;
    let t = select(select(select(s000, s100, ex), select(s010, s110, ex), ey), select(select(s001, s101, ex), select(s011, s111, ex), ey), d.z != 0u);
    let l = vec3<u32>(g & vec3<i32>(7));
    return corner_value(tile_at(t, l.x + 8u * l.z, l.y));
}

// The reference's gradient_normal: with g0 = floor(q / v) and f = q / v - g0, per axis
// F(g0 + e_a, f) - F(g0 - e_a, f), the trilinear tsdf of the cells next to q's along the axis
// at q's fractions; normalised, or NaN when a cell has an unobserved corner or the gradient is
// 0. The six cells have 32 distinct corners, within g0 - 1 .. g0 + 2 along each axis: at most
// 2 x 2 x 2 blocks from the one of g0 - 1, looked up once each, then each corner loaded once.
fn gradient_normal(q: vec3<f32>) -> vec3<f32> {
    let s = lattice(q);
    let g0f = floor(s);
    let f = s - g0f;
    let g0 = vec3<i32>(g0f);
    let base = (g0 - vec3<i32>(1)) >> vec3<u32>(3u);
    refresh(base);
    let span = vec3<u32>(((g0 + vec3<i32>(2)) >> vec3<u32>(3u)) - base);
    look_up_neighbours(span.x | (span.y << 1u) | (span.z << 2u));
    // q's cell
    let c000 = voxel_value(g0);
    let c100 = voxel_value(g0 + vec3<i32>(1, 0, 0));
    let c010 = voxel_value(g0 + vec3<i32>(0, 1, 0));
    let c110 = voxel_value(g0 + vec3<i32>(1, 1, 0));
    let c001 = voxel_value(g0 + vec3<i32>(0, 0, 1));
    let c101 = voxel_value(g0 + vec3<i32>(1, 0, 1));
    let c011 = voxel_value(g0 + vec3<i32>(0, 1, 1));
    let c111 = voxel_value(g0 + vec3<i32>(1, 1, 1));
    hit_cell_observed = min(min(min(c000.x, c100.x), min(c010.x, c110.x)), min(min(c001.x, c101.x), min(c011.x, c111.x))) > 0.0;
    // the outer corners: x = g0.x - 1 and g0.x + 2 (then y and z alike), by their other two
    // coordinates' offsets
    let xm = Corners(voxel_value(g0 + vec3<i32>(-1, 0, 0)), c000, voxel_value(g0 + vec3<i32>(-1, 1, 0)), c010,
        voxel_value(g0 + vec3<i32>(-1, 0, 1)), c001, voxel_value(g0 + vec3<i32>(-1, 1, 1)), c011);
    let xp = Corners(c100, voxel_value(g0 + vec3<i32>(2, 0, 0)), c110, voxel_value(g0 + vec3<i32>(2, 1, 0)),
        c101, voxel_value(g0 + vec3<i32>(2, 0, 1)), c111, voxel_value(g0 + vec3<i32>(2, 1, 1)));
    let ym = Corners(voxel_value(g0 + vec3<i32>(0, -1, 0)), voxel_value(g0 + vec3<i32>(1, -1, 0)), c000, c100,
        voxel_value(g0 + vec3<i32>(0, -1, 1)), voxel_value(g0 + vec3<i32>(1, -1, 1)), c001, c101);
    let yp = Corners(c010, c110, voxel_value(g0 + vec3<i32>(0, 2, 0)), voxel_value(g0 + vec3<i32>(1, 2, 0)),
        c011, c111, voxel_value(g0 + vec3<i32>(0, 2, 1)), voxel_value(g0 + vec3<i32>(1, 2, 1)));
    let zm = Corners(voxel_value(g0 + vec3<i32>(0, 0, -1)), voxel_value(g0 + vec3<i32>(1, 0, -1)),
        voxel_value(g0 + vec3<i32>(0, 1, -1)), voxel_value(g0 + vec3<i32>(1, 1, -1)), c000, c100, c010, c110);
    let zp = Corners(c001, c101, c011, c111, voxel_value(g0 + vec3<i32>(0, 0, 2)), voxel_value(g0 + vec3<i32>(1, 0, 2)),
        voxel_value(g0 + vec3<i32>(0, 1, 2)), voxel_value(g0 + vec3<i32>(1, 1, 2)));
    let fxp = trilerp(xp, f);
    let fxm = trilerp(xm, f);
    let fyp = trilerp(yp, f);
    let fym = trilerp(ym, f);
    let fzp = trilerp(zp, f);
    let fzm = trilerp(zm, f);
    let known = min(min(min(fxp.x, fxm.x), min(fyp.x, fym.x)), min(fzp.x, fzm.x));
    if (!(known > 0.0)) {
        return vec3<f32>(nan());
    }
    let g = vec3<f32>(fxp.y - fxm.y, fyp.y - fym.y, fzp.y - fzm.y);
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

// ----------------------------------------------------------------------------- range map

// One invocation: the range pass's workgroup counts for the slots handed out.
@compute @workgroup_size(1, 1, 1)
fn prepare_range() {
    let n = (min(atomicLoad(&counts.allocated), p.tiles.w) + 63u) / 64u;
    args[0] = min(n, 65535u);
    args[1] = (n + 65534u) / 65535u;
    args[2] = 1u;
}

// The camera-frame corner c (bits: x, y, z) of the widened box of the block whose low corner is
// `b0` (camera frame) with edges `ex`, `ey`, `ez`.
fn box_corner(c: u32, b0: vec3<f32>, ex: vec3<f32>, ey: vec3<f32>, ez: vec3<f32>) -> vec3<f32> {
    return b0 + select(vec3<f32>(0.0), ex, (c & 1u) != 0u) + select(vec3<f32>(0.0), ey, (c & 2u) != 0u)
        + select(vec3<f32>(0.0), ez, (c & 4u) != 0u);
}

// One invocation per atlas slot: the block's box, widened by RANGE_PAD voxels, clipped to
// z >= depth min; its camera-depth interval widens the range of every tile whose pixel centres
// its projection (the bounding box of the clipped corners' projections, one pixel more) covers.
@compute @workgroup_size(64, 1, 1)
fn range_blocks(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    if (i >= min(atomicLoad(&counts.allocated), p.tiles.w)) {
        return;
    }
    let key = block_keys[i];
    if (key == 0u) {
        return;
    }
    let v = p.vol.x;
    let k = unpack_key(key);
    let lo = vec3<f32>(k * 8) * v - vec3<f32>(RANGE_PAD * v);
    let side = 8.0 * v + 2.0 * RANGE_PAD * v;
    let b0 = transform(p.t_cw, lo);
    let ex = vec3<f32>(p.t_cw[0].x, p.t_cw[1].x, p.t_cw[2].x) * side;
    let ey = vec3<f32>(p.t_cw[0].y, p.t_cw[1].y, p.t_cw[2].y) * side;
    let ez = vec3<f32>(p.t_cw[0].z, p.t_cw[1].z, p.t_cw[2].z) * side;
    // the march's nearest depth, kept off 0 so that projections stay finite
    let zc = max(p.vol.z, 1e-6);
    var zmin = bitcast<f32>(0x7f800000u);
    var zmax = 0.0;
    var umin = vec2<f32>(bitcast<f32>(0x7f800000u));
    var umax = -umin;
    for (var c = 0u; c < 8u; c++) {
        let q = box_corner(c, b0, ex, ey, ez);
        zmin = min(zmin, q.z);
        zmax = max(zmax, q.z);
        if (q.z >= zc) {
            let u = vec2<f32>(p.intr.x * q.x / q.z + p.intr.z, p.intr.y * q.y / q.z + p.intr.w);
            umin = min(umin, u);
            umax = max(umax, u);
        }
        // the box's edges from corner c that cross the plane z = zc: the clipped box's corners there
        for (var a = 0u; a < 3u; a++) {
            let bit = 1u << a;
            if ((c & bit) != 0u) {
                continue;
            }
            let e = box_corner(c | bit, b0, ex, ey, ez);
            if ((q.z < zc) != (e.z < zc)) {
                let s = (zc - q.z) / (e.z - q.z);
                let x = q + s * (e - q);
                let u = vec2<f32>(p.intr.x * x.x / zc + p.intr.z, p.intr.y * x.y / zc + p.intr.w);
                umin = min(umin, u);
                umax = max(umax, u);
            }
        }
    }
    if (zmax < zc || zmin > p.vol.w) {
        return;
    }
    zmin = max(zmin, zc);
    zmax = min(zmax, p.vol.w);
    // pixel centres (integers) within the projection, one pixel wider for rounding, in the view
    let size = vec2<f32>(f32(p.size.x), f32(p.size.y));
    let plo = max(ceil(umin - vec2<f32>(1.0)), vec2<f32>(0.0));
    let phi = min(floor(umax + vec2<f32>(1.0)), size - vec2<f32>(1.0));
    if (any(plo > phi)) {
        return;
    }
    let tlo = vec2<u32>(plo) / RANGE_TILE;
    let thi = vec2<u32>(phi) / RANGE_TILE;
    let zlo = ~bitcast<u32>(zmin);
    let zhi = bitcast<u32>(zmax);
    for (var ty = tlo.y; ty <= thi.y; ty++) {
        for (var tx = tlo.x; tx <= thi.x; tx++) {
            let t = ty * p.tiles.x + tx;
            atomicMax(&range_rw[2u * t], zlo);
            atomicMax(&range_rw[2u * t + 1u], zhi);
        }
    }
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
    // the tile's range: no block, no march
    let tile = (row / RANGE_TILE) * p.tiles.x + col / RANGE_TILE;
    let zlo = range[2u * tile];
    var t = max(p.vol.z * n, bitcast<f32>(~zlo) * n - RANGE_LEAD * v);
    var t_end = min(p.vol.w * n, bitcast<f32>(range[2u * tile + 1u]) * n + v);
    if (zlo == 0u) {
        t_end = -1.0;
    }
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
        let known_block = is_cached(k);
        if (!known_block && !may_be_allocated(k)) {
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
        if (!known_block) {
            cache_block(k, true);
        }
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
