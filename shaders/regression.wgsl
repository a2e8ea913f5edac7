// Fused disparity regression (Eq. 1, table rows 63-64). Rust side: src/ops/regression.rs;
// CPU reference: reference::regression.
//
// Input: a cost of C channels x P planes x h x w. Output: C channels x 1 x H x W, for N
// disparities: the cost upsampled trilinearly to N x H x W (align_corners=False: per axis,
// src = max((i + 0.5) * in / out - 0.5, 0), i0 = floor(src) clamped to in - 1,
// i1 = min(i0 + 1, in - 1), weight of i1 = src - i0), then softmax over d of -cost and the
// expectation sum_d d * p(d). Nothing of the N x H x W volume is stored: one invocation
// walks the N disparities of one pixel (one channel group), keeping only the two bilinear
// plane values its D-interpolation needs and the online-softmax state.
//
// Online softmax: the running maximum is taken over the bilinear plane values (the nodes
// of the D-interpolation) as they are loaded. Every sample is a convex combination of two
// loaded nodes, so it never exceeds the running maximum: one exp per sample, and one
// rescale of the sums per node. (All of a pixel's terms could underflow only if adjacent
// planes of -cost differed by more than about 87 / (smallest weight of a node), i.e.
// about 700 at x4 upsampling; network costs are far from that.)
//
// Mode window (p.c.y = 1; "sub-pixel MAP", Tulyakov et al., NeurIPS 2018): the expectation
// runs only over the disparities within p.c.z of the most likely one (the first largest
// -cost sample, per channel), renormalised there. The first walk over the N samples only
// finds the mode (no exps); a second walk over the window's samples sums their softmax.
//
// Confidence (entry `with_confidence`, not in the paper; spec::CONFIDENCE_RADIUS): beside the
// answer d^, the mass of the full softmax over 0..N near it, sum_d p(d) * clamp(R + 0.5 -
// |d - d^|, 0, 1) with R = p.scale.w, from a third walk over the window's samples only (the
// soft-argmax's sums serve as the full softmax's normaliser; with the mode window a walk over
// all N samples adds it).
//
// Layout (see src/gpu/tensor.rs): input group g at plane k in layer (in group + g) * P + k.

// Params comes from src/ops/regression.rs.

@group(0) @binding(0) var cost: texture_3d<f32>;
@group(0) @binding(1) var<uniform> p: Params;
@group(0) @binding(2) var dst: texture_storage_3d<rgba32float, write>;
@group(0) @binding(3) var conf_dst: texture_storage_3d<rgba32float, write>;

struct Lerp {
    i0: u32,
    i1: u32,
    l: f32,
}

fn lerp_of(i: u32, scale: f32, n_in: u32) -> Lerp {
    let src = max((f32(i) + 0.5) * scale - 0.5, 0.0);
    let i0 = min(u32(src), n_in - 1u);
    return Lerp(i0, min(i0 + 1u, n_in - 1u), src - f32(i0));
}

// Bilinear value of plane layer z at the pixel (weights w = w00, w01, w10, w11).
fn node(lx: Lerp, ly: Lerp, w: vec4<f32>, z: u32) -> vec4<f32> {
    return w.x * textureLoad(cost, vec3<u32>(lx.i0, ly.i0, z), 0)
         + w.y * textureLoad(cost, vec3<u32>(lx.i1, ly.i0, z), 0)
         + w.z * textureLoad(cost, vec3<u32>(lx.i0, ly.i1, z), 0)
         + w.w * textureLoad(cost, vec3<u32>(lx.i1, ly.i1, z), 0);
}

// A walk along d through one pixel's planes: the two nodes c0 (plane k0) and c1 (plane
// k0 + 1, or k0 at the last plane) that the current sample interpolates.
struct Walk {
    k0: u32,
    c0: vec4<f32>,
    c1: vec4<f32>,
}

fn walk_from(lx: Lerp, ly: Lerp, w: vec4<f32>, base: u32, k0: u32) -> Walk {
    return Walk(k0, node(lx, ly, w, base + k0), node(lx, ly, w, base + min(k0 + 1u, p.src.z - 1u)));
}

// Moves the walk on to sample `ld`'s planes (one node load per plane passed) and returns the
// sample: c0 + l (c1 - c0), so that the clamped samples at either end (where c1 == c0) tie
// exactly, as the mode needs.
fn walk_sample(wk: ptr<function, Walk>, lx: Lerp, ly: Lerp, w: vec4<f32>, base: u32, ld: Lerp) -> vec4<f32> {
    while ((*wk).k0 < ld.i0) {
        (*wk).k0 += 1u;
        (*wk).c0 = (*wk).c1;
        (*wk).c1 = node(lx, ly, w, base + min((*wk).k0 + 1u, p.src.z - 1u));
    }
    return (*wk).c0 + ld.l * ((*wk).c1 - (*wk).c0);
}

// One pixel's answer (per channel of group g) and, when asked, its confidence.
struct Answer {
    disp: vec4<f32>,
    conf: vec4<f32>,
}

fn regress(x: u32, y: u32, g: u32, with_conf: bool) -> Answer {
    let planes = p.src.z;
    let n = p.dst.z;
    let lx = lerp_of(x, p.scale.z, p.src.x);
    let ly = lerp_of(y, p.scale.y, p.src.y);
    let base = (p.src.w + g) * planes;
    // bilinear weights of the four source texels
    let w = vec4<f32>((1.0 - ly.l) * (1.0 - lx.l), (1.0 - ly.l) * lx.l, ly.l * (1.0 - lx.l), ly.l * lx.l);
    let ch = vec4<u32>(4u * g) + vec4<u32>(0u, 1u, 2u, 3u);
    let used = ch < vec4<u32>(p.c.x);

    var wk = walk_from(lx, ly, w, base, 0u);
    var s = vec4<f32>(0.0);
    var t = vec4<f32>(0.0);
    // the full softmax's reference value and normaliser, for the confidence
    var top = vec4<f32>(0.0);
    var total = vec4<f32>(0.0);
    if (p.c.y == 0u) {
        // soft-argmax over all N samples, online softmax with the maximum over the nodes
        var m = max(-wk.c0, -wk.c1);
        for (var i = 0u; i < n; i++) {
            let ld = lerp_of(i, p.scale.x, planes);
            let k = wk.k0;
            let v = walk_sample(&wk, lx, ly, w, base, ld);
            if (wk.k0 != k) {
                let mn = max(m, max(-wk.c0, -wk.c1));
                let r = exp(m - mn);
                s *= r;
                t *= r;
                m = mn;
            }
            let e = exp(-v - m);
            s += e;
            t += f32(i) * e;
        }
        top = m;
        total = s;
    } else {
        // mode window: the largest sample and its index, per channel
        var best = vec4<f32>(-3.4e38);
        var mode = vec4<u32>(0u);
        for (var i = 0u; i < n; i++) {
            let v = walk_sample(&wk, lx, ly, w, base, lerp_of(i, p.scale.x, planes));
            let better = -v > best;
            best = select(best, -v, better);
            mode = select(mode, vec4<u32>(i), better);
        }
        // then the window's samples, over the used channels' windows (softmax relative to
        // the mode's value, the largest of them)
        let r = p.c.z;
        let lo4 = select(vec4<u32>(n), max(mode, vec4<u32>(r)) - vec4<u32>(r), used);
        let hi4 = select(vec4<u32>(0u), min(mode + vec4<u32>(r), vec4<u32>(n - 1u)), used);
        let lo = min(min(lo4.x, lo4.y), min(lo4.z, lo4.w));
        let hi = max(max(hi4.x, hi4.y), max(hi4.z, hi4.w));
        var ww = walk_from(lx, ly, w, base, lerp_of(lo, p.scale.x, planes).i0);
        for (var i = lo; i <= hi; i++) {
            let v = walk_sample(&ww, lx, ly, w, base, lerp_of(i, p.scale.x, planes));
            let near = max(mode, vec4<u32>(i)) - min(mode, vec4<u32>(i)) <= vec4<u32>(r);
            let e = select(vec4<f32>(0.0), exp(-v - best), near);
            s += e;
            t += f32(i) * e;
        }
        top = best;
        if (with_conf) {
            var wa = walk_from(lx, ly, w, base, 0u);
            for (var i = 0u; i < n; i++) {
                total += exp(-walk_sample(&wa, lx, ly, w, base, lerp_of(i, p.scale.x, planes)) - best);
            }
        }
    }
    var a = Answer(select(vec4<f32>(0.0), t / s, used), vec4<f32>(0.0));
    if (with_conf) {
        // the samples within R + 0.5 of any used channel's answer
        let reach = p.scale.w + 0.5;
        let lo4 = select(vec4<f32>(f32(n)), max(a.disp - vec4<f32>(reach), vec4<f32>(0.0)), used);
        let hi4 = select(vec4<f32>(0.0), min(a.disp + vec4<f32>(reach), vec4<f32>(f32(n - 1u))), used);
        let lo = u32(ceil(min(min(lo4.x, lo4.y), min(lo4.z, lo4.w))));
        let hi = u32(floor(max(max(hi4.x, hi4.y), max(hi4.z, hi4.w))));
        var near = vec4<f32>(0.0);
        if (lo <= hi) {
            var wc = walk_from(lx, ly, w, base, lerp_of(lo, p.scale.x, planes).i0);
            for (var i = lo; i <= hi; i++) {
                let v = walk_sample(&wc, lx, ly, w, base, lerp_of(i, p.scale.x, planes));
                let wt = clamp(vec4<f32>(reach) - abs(vec4<f32>(f32(i)) - a.disp), vec4<f32>(0.0), vec4<f32>(1.0));
                near += exp(-v - top) * wt;
            }
        }
        a.conf = select(vec4<f32>(0.0), near / total, used);
    }
    return a;
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.dst.x || gid.y >= p.dst.y) {
        return;
    }
    textureStore(dst, vec3<u32>(gid.x, gid.y, p.dst.w + gid.z), regress(gid.x, gid.y, gid.z, false).disp);
}

// The answer and its confidence: conf_dst's group p.c.w + g.
@compute @workgroup_size(8, 8, 1)
fn with_confidence(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.dst.x || gid.y >= p.dst.y) {
        return;
    }
    let a = regress(gid.x, gid.y, gid.z, true);
    textureStore(dst, vec3<u32>(gid.x, gid.y, p.dst.w + gid.z), a.disp);
    textureStore(conf_dst, vec3<u32>(gid.x, gid.y, p.c.w + gid.z), a.conf);
}
