//! Renders `shaders/conv.wgsl.in` into the convolution kernel: its register tile
//! (4 x OC4 output channels x XT x positions, `src/ops/conv/tile.rs`) is unrolled here because
//! WGSL cannot keep an indexed array in registers; the same tile serves the direct convolution
//! and, at GEMM_XT positions (one entry point each), the Winograd convolution's batched GEMM.
//! Renders `shaders/winograd.wgsl.in` too: the
//! Winograd input and output transforms (`src/ops/conv/winograd_mats.rs`), written out as
//! straight-line code. The results are written to `OUT_DIR` (never committed, so they cannot go
//! stale) and included by `src/ops/conv/kernel.rs` and `src/ops/conv/winograd.rs`.

use std::fmt::Write as _;

#[allow(dead_code)]
mod tile {
    include!("src/ops/conv/tile.rs");
}
use tile::{MAX_OC4 as GROUPS, XT};

/// Positions a lane of the Winograd GEMM's entry points `gemm_x4`, `gemm_x8` (which one a
/// variant runs: `ops::conv::winograd::gemm_tile`).
const GEMM_XT: [u32; 2] = [4, 8];

#[allow(dead_code)]
mod wino {
    include!("src/ops/conv/winograd_mats.rs");
}

/// Groups j are computed when OC4 > cond(j): 0 always, 1 when OC4 >= 2, 2-3 when OC4 >= 4.
fn cond(j: u32) -> u32 {
    match j {
        0 => 0,
        1 => 1,
        2..=3 => 2,
        _ => 4,
    }
}

fn sp(n: usize) -> String {
    " ".repeat(n)
}

fn acc_decl(xt: u32) -> String {
    let lines: Vec<String> = (0..GROUPS).flat_map(|j| (0..xt).map(move |i| format!("    var a{j}{i} = vec4<f32>(0.0);"))).collect();
    lines.join("\n")
}

fn loads(ind: usize) -> String {
    let lines: Vec<String> = (0..XT).map(|i| format!("{}let v{i} = ld(xb + {i} * sw, yi, layer, ok);", sp(ind))).collect();
    lines.join("\n")
}

/// Where the batched GEMM's position i of a lane lies from the lane's first: positions come in
/// adjacent pairs, 16 apart (8 lanes cover 16 consecutive vec4s a pair), always in range.
fn gemm_col(i: u32) -> u32 {
    16 * (i / 2) + i % 2
}

/// The batched GEMM's loads: with INT64 a pair of positions a `vec4<u64>` load (two f32 a
/// component), else a `vec4<f32>` load a position.
fn gemm_loads(ind: usize, xt: u32) -> String {
    let mut lines = vec!["// #if INT64".to_string()];
    for h in 0..xt / 2 {
        lines.push(format!("{}let q{h} = vin[(at + {}u) >> 1u];", sp(ind), gemm_col(2 * h)));
        lines.push(format!("{}let v{} = first(q{h});\n{}let v{} = second(q{h});", sp(ind), 2 * h, sp(ind), 2 * h + 1));
    }
    lines.push("// #else".into());
    lines.extend((0..xt).map(|i| format!("{}let v{i} = vin[at + {}u];", sp(ind), gemm_col(i))));
    lines.push("// #endif".into());
    lines.join("\n")
}

/// The batched GEMM's stores: group j of the tile into its layer, when the layer has it (with
/// INT64 a pair of positions a store).
fn gemm_fin(xt: u32) -> String {
    let blocks = |int64: bool| {
        (0..GROUPS)
            .map(|j| {
                let ind = if cond(j) > 0 { 8 } else { 4 };
                let mut lines = vec![format!("{}if (oc0 + {j}u < cout4) {{", sp(ind))];
                if int64 {
                    lines.extend((0..xt / 2).map(|h| format!("{}mout[(out + {j}u * VW * VH + {}u) >> 1u] = pair(a{j}{}, a{j}{});", sp(ind + 4), gemm_col(2 * h), 2 * h, 2 * h + 1)));
                } else {
                    lines.extend((0..xt).map(|i| format!("{}mout[out + {j}u * VW * VH + {}u] = a{j}{i};", sp(ind + 4), gemm_col(i))));
                }
                lines.push(format!("{}}}", sp(ind)));
                (j, lines)
            })
            .collect()
    };
    let mut out = vec!["// #if INT64".to_string()];
    out.extend(guarded(blocks(true), 4));
    out.push("// #else".into());
    out.extend(guarded(blocks(false), 4));
    out.push("// #endif".into());
    out.join("\n")
}

/// a_ji += m_j * input i: v_i (one tap's loads), or u_(i + shift) (a row window).
fn macs(j: u32, ind: usize, shift: Option<u32>, xt: u32) -> String {
    let lines: Vec<String> = (0..xt)
        .map(|i| {
            let src = match shift {
                None => format!("v{i}"),
                Some(s) => format!("u{}", i + s),
            };
            format!("{}a{j}{i} += m{j} * {src};", sp(ind))
        })
        .collect();
    lines.join("\n")
}

/// blocks: (j, lines) -> code with the OC4 guards, one guard per distinct cond.
fn guarded(blocks: Vec<(u32, Vec<String>)>, ind: usize) -> Vec<String> {
    let mut out = Vec::new();
    let mut open: Option<u32> = None;
    for (j, lines) in blocks {
        let c = cond(j);
        if open != Some(c) {
            if open.is_some_and(|o| o > 0) {
                out.push(format!("{}}}", sp(ind)));
            }
            if c > 0 {
                out.push(format!("{}if (OC4 > {c}u) {{", sp(ind)));
            }
            open = Some(c);
        }
        out.extend(lines);
    }
    if open.is_some_and(|o| o > 0) {
        out.push(format!("{}}}", sp(ind)));
    }
    out
}

/// One tap: weights of 4 x OC4 output channels times the xt inputs v0.. (or the row window
/// u_shift..), with the weights shared by subgroup broadcasts or loaded by every lane.
fn tap(ind: usize, shift: Option<u32>, xt: u32) -> String {
    let pad = |j: u32| ind + if cond(j) > 0 { 4 } else { 0 };
    let bc = |v: &str, a: u32| (a..a + 4).map(|k| format!("subgroupBroadcast({v}, {k}u)")).collect::<Vec<_>>().join(", ");
    let (mut sub, mut plain) = (Vec::new(), Vec::new());
    for j in 0..GROUPS {
        let mut lines = Vec::new();
        if j % 2 == 0 {
            lines.push(format!("{}let w{} = w[min(widx + {}u + lane, 4095u)];", sp(pad(j)), j / 2, 8 * (j / 2)));
        }
        lines.push(format!("{}let m{j} = mat4x4<f32>({});", sp(pad(j)), bc(&format!("w{}", j / 2), 4 * (j % 2))));
        lines.push(macs(j, pad(j), shift, xt));
        sub.push((j, lines));
        let cols = (0..4).map(|k| format!("w[widx + {}u]", 4 * j + k)).collect::<Vec<_>>().join(", ");
        plain.push((j, vec![format!("{}let m{j} = mat4x4<f32>({cols});", sp(pad(j))), macs(j, pad(j), shift, xt)]));
    }
    let mut out = vec!["// #if SUBGROUPS".to_string()];
    out.extend(guarded(sub, ind));
    out.push("// #else".into());
    out.extend(guarded(plain, ind));
    out.push("// #endif".into());
    out.join("\n")
}

/// The three taps of a row (ROW3): XT + 2 loads, then each tap on a shifted window.
fn row3(ind: usize) -> String {
    let mut out: Vec<String> = (0..XT + 2).map(|i| format!("{}let u{i} = ld(x0 + {i}, yi, layer, ok);", sp(ind))).collect();
    for kx in 0..3 {
        out.push(format!("{}{{", sp(ind)));
        out.push(tap(ind + 4, Some(kx), XT));
        out.push(format!("{}}}", sp(ind)));
        out.push(format!("{}widx += OC4 * 4u;", sp(ind)));
    }
    out.join("\n")
}

fn fin() -> String {
    let blocks = (0..GROUPS)
        .map(|j| {
            let ind = if cond(j) > 0 { 8 } else { 4 };
            (j, (0..XT).map(|i| format!("{}finish({j}u, xo + {i}u, z, y, a{j}{i});", sp(ind))).collect())
        })
        .collect();
    guarded(blocks, 4).join("\n")
}

/// `sum_k c[k] * x[k]` over the non-zero coefficients, as WGSL.
fn combo(c: &[f64], x: &[String]) -> String {
    let mut s = String::new();
    for (&c, x) in c.iter().zip(x) {
        if c == 0.0 {
            continue;
        }
        let term = if c.abs() == 1.0 { x.clone() } else { format!("{:?} * {x}", c.abs()) };
        if s.is_empty() {
            s = if c < 0.0 { format!("-{term}") } else { term };
        } else {
            s = format!("{s} {} {term}", if c < 0.0 { "-" } else { "+" });
        }
    }
    if s.is_empty() {
        "vec4<f32>(0.0)".into()
    } else {
        s
    }
}

/// The cells [z, y, x] of an n_d x n_h x n_w grid, x fastest (so a cell's index in the
/// iteration is (z n_h + y) n_w + x).
fn cells(n: [usize; 3]) -> impl Iterator<Item = [usize; 3]> {
    (0..n[0]).flat_map(move |z| (0..n[1]).flat_map(move |y| (0..n[2]).map(move |x| [z, y, x])))
}

/// Applies `mats[a]` (rows x n_a) along each axis a (D, H, W) of the n_d x n_h x n_w values
/// named `{src}_{z}_{y}_{x}`, one axis after the other (W, then H, then D), into variables
/// `{dst}_{z}_{y}_{x}`; returns the code and the output extents.
fn separable(mats: [&[Vec<f64>]; 3], src: &str, dst: &str, n: [usize; 3], ind: usize) -> (Vec<String>, [usize; 3]) {
    let mut code = Vec::new();
    let mut cur = n;
    let mut name = src.to_string();
    for (step, axis) in [2usize, 1, 0].into_iter().enumerate() {
        let rows = mats[axis].len();
        let mut next = cur;
        next[axis] = rows;
        let out = if step == 2 { dst.to_string() } else { format!("{dst}{step}") };
        for o in cells(next) {
            let xs: Vec<String> = (0..cur[axis])
                .map(|k| {
                    let mut i = o;
                    i[axis] = k;
                    format!("{name}_{}_{}_{}", i[0], i[1], i[2])
                })
                .collect();
            let [z, y, x] = o;
            code.push(format!("{}let {out}_{z}_{y}_{x} = {};", sp(ind), combo(&mats[axis][o[axis]], &xs)));
        }
        name = out;
        cur = next;
    }
    (code, cur)
}

/// The input and output transforms of one variant (see shaders/winograd.wgsl.in). The
/// arithmetic is straight-line code, but the storage-buffer accesses (the input transform's
/// stores of V, the output transform's loads of M) and the output transform's stores of its
/// outputs are loops over a private array, because lavapipe compiles each lane-varying
/// storage-buffer access into a loop over the lanes with a branch per lane
/// (docs/performance.md): written out 144 times (F(2x4x4)), they took most of the LLVM
/// compile, 5.4 s and 12.3 s of CPU for the two F(2x4x4) shaders against 1.0 and 0.6 s as loops,
/// and the output transform ran slower as well (2.2-2.4 s against 0.7-0.8 s on the 3D layer of
/// `cargo bench --bench kernels -- "conv3d 32->32 48x136x240 [F(2x4x4" --split`).
fn wino_entries(in_entry: &str, out_entry: &str, tile_m: [u32; 3]) -> String {
    let axes = tile_m.map(wino::axis);
    let alpha = [0, 1, 2].map(|a| axes[a].alpha() as usize);
    let m = tile_m.map(|v| v as usize);
    let total = alpha.iter().product::<usize>();
    let tile = format!("vec3<u32>({}u, {}u, {}u)", m[2], m[1], m[0]);
    let mut s = String::new();
    // input transform: one tile of one input channel group
    let _ = writeln!(s, "@compute @workgroup_size(64, 1, 1)\nfn {in_entry}(@builtin(global_invocation_id) gid: vec3<u32>) {{");
    let _ = writeln!(s, "    let groups = p.slab.y;\n    let blk = gid.z / groups;\n    let g = gid.z % groups;");
    let _ = writeln!(s, "    let t = p.slab.x + blk * (VW * VH) + gid.y * VW + gid.x;\n    if (t >= p.tiles.w) {{\n        return;\n    }}");
    let _ = writeln!(s, "    let i0 = vec3<i32>(tile_origin(t, {tile})) - p.pad.xyz;");
    let _ = writeln!(s, "    let dl = vec3<i32>(p.dil.xyz);\n    let base = p.src.w + g * p.src.z;");
    for [z, y, x] in cells(alpha) {
        let _ = writeln!(s, "    let d_{z}_{y}_{x} = ld(i0 + dl * vec3<i32>({x}, {y}, {z}), base);");
    }
    let (code, _) = separable([&axes[0].bt, &axes[1].bt, &axes[2].bt], "d", "v", alpha, 4);
    s.push_str(&code.join("\n"));
    let _ = writeln!(s, "\n    let lo = blk * {total}u * groups + g;\n    let at = gid.y * VW + gid.x;");
    // the stores in a loop (see above)
    let _ = writeln!(s, "    var v: array<vec4<f32>, {total}>;");
    for (xi, [z, y, x]) in cells(alpha).enumerate() {
        let _ = writeln!(s, "    v[{xi}] = v_{z}_{y}_{x};");
    }
    let _ = writeln!(s, "    for (var k = 0u; k < {total}u; k++) {{\n        vbuf[(lo + k * groups) * VW * VH + at] = v[k];\n    }}");
    s.push_str("}\n\n");
    // output transform: one tile of one output channel group
    let _ = writeln!(s, "@compute @workgroup_size(64, 1, 1)\nfn {out_entry}(@builtin(global_invocation_id) gid: vec3<u32>) {{");
    let _ = writeln!(s, "    let groups = p.slab.y;\n    let blk = gid.z / groups;\n    let og = gid.z % groups;");
    let _ = writeln!(s, "    let t = p.slab.x + blk * (VW * VH) + gid.y * VW + gid.x;\n    if (t >= p.tiles.w) {{\n        return;\n    }}");
    let _ = writeln!(s, "    let o0 = tile_origin(t, {tile});\n    let lo = blk * {total}u * groups + og;\n    let at = gid.y * VW + gid.x;");
    // the loads in a loop (see above)
    let _ = writeln!(s, "    var mm: array<vec4<f32>, {total}>;");
    let _ = writeln!(s, "    for (var k = 0u; k < {total}u; k++) {{\n        mm[k] = mbuf[(lo + k * groups) * VW * VH + at];\n    }}");
    for (xi, [z, y, x]) in cells(alpha).enumerate() {
        let _ = writeln!(s, "    let m_{z}_{y}_{x} = mm[{xi}];");
    }
    let (code, _) = separable([&axes[0].at, &axes[1].at, &axes[2].at], "m", "y", alpha, 4);
    s.push_str(&code.join("\n"));
    s.push('\n');
    // the outputs (bias, residual, ReLU, a texture store each) in a loop too
    let outs = m.iter().product::<usize>();
    let _ = writeln!(s, "    var yy: array<vec4<f32>, {outs}>;");
    for (j, [z, y, x]) in cells(m).enumerate() {
        let _ = writeln!(s, "    yy[{j}] = y_{z}_{y}_{x};");
    }
    let _ = writeln!(s, "    for (var j = 0u; j < {outs}u; j++) {{");
    let _ = writeln!(s, "        let c = vec3<u32>(j % {}u, (j / {}u) % {}u, j / {}u);", m[2], m[2], m[1], m[2] * m[1]);
    let _ = writeln!(s, "        emit(o0 + p.dil.xyz * c, og, yy[j]);\n    }}");
    s.push_str("}\n");
    s
}

/// The batched GEMM's entry points `gemm_x{xt}`: the register tile of the direct kernel
/// (4 x OC4 output channels) at xt positions a lane (see `ops::conv::winograd::gemm_tile`).
fn gemm_entries() -> String {
    let mut s = String::new();
    for xt in GEMM_XT {
        let _ = write!(s, "
@compute @workgroup_size(64, 1, 1)
fn gemm_x{xt}(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
// #if SUBGROUPS
    @builtin(subgroup_invocation_id) sg_lane: u32,
// #endif
) {{
    // this workgroup's {xt} x 8 positions of each of the block's 8 rows
    let pos = (li >> 3u) * VW + wg.x * {}u + 2u * (li & 7u);
// #if SUBGROUPS
    let lane = sg_lane & 7u;
// #endif
    let cin4 = gp.dims.x;
    let cout4 = gp.dims.y;
    let alpha = gp.dims.z;
    let nxi = gp.win.x;
    let blk = wg.z / nxi;
    let xr = wg.z % nxi;
    let xi = gp.win.y + xr;
    let oc0 = gp.win.z;
    let lin = (blk * alpha + xi) * cin4;
    let out = ((blk * alpha + xi) * cout4 + oc0) * VW * VH + pos;
{}
    for (var g = 0u; g < cin4; g++) {{
        let at = (lin + g) * VW * VH + pos;
{}
        let widx = (xr * cin4 + g) * OC4 * 4u;
{}
    }}
{}
}}
", 8 * xt, acc_decl(xt), gemm_loads(8, xt), tap(8, None, xt), gemm_fin(xt));
    }
    s
}

/// Renders `template` (replacing each placeholder) into OUT_DIR/`name`.
/// 64-bit FNV-1a, continued from `h` (`src/gpu/disk_cache.rs: fnv1a` is the same).
fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A hash of every shader source under `shaders/` (names and contents, in name order) and of
/// the rendered ones, for the pipeline cache file's key (`src/gpu/disk_cache.rs`).
fn shaders_hash(rendered: &[&str]) -> u64 {
    fn files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("read {}: {e}", dir.display())).map(|e| e.unwrap().path()).collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                files(&p, out);
            } else {
                out.push(p);
            }
        }
    }
    let mut all = Vec::new();
    files(std::path::Path::new("shaders"), &mut all);
    let mut h = 0xcbf2_9ce4_8422_2325;
    for p in all {
        h = fnv1a(h, p.to_string_lossy().as_bytes());
        h = fnv1a(h, &std::fs::read(&p).unwrap_or_else(|e| panic!("read {}: {e}", p.display())));
    }
    for name in rendered {
        let path = std::path::Path::new(&std::env::var("OUT_DIR").expect("OUT_DIR")).join(name);
        h = fnv1a(h, &std::fs::read(&path).unwrap_or_else(|e| panic!("read {name}: {e}")));
    }
    h
}

fn render(template: &str, name: &str, parts: &[(&str, String)]) {
    println!("cargo::rerun-if-changed={template}");
    let mut t = std::fs::read_to_string(template).unwrap_or_else(|e| panic!("read {template}: {e}"));
    for (k, v) in parts {
        assert!(t.contains(k), "{template}: no placeholder {k}");
        t = t.replace(k, v);
    }
    assert!(!t.contains("{{"), "{template}: an unknown placeholder is left");
    let mut out = String::new();
    let _ = write!(out, "// GENERATED at build time by build.rs from {template}: edit those, not this.\n{t}");
    let path = std::path::Path::new(&std::env::var("OUT_DIR").expect("OUT_DIR")).join(name);
    std::fs::write(&path, out).unwrap_or_else(|e| panic!("write {name}: {e}"));
}

fn main() {
    println!("cargo::rerun-if-changed=src/ops/conv/tile.rs");
    println!("cargo::rerun-if-changed=src/ops/conv/winograd_mats.rs");
    render("shaders/conv.wgsl.in", "conv.wgsl", &[
        ("{{ACC}}", acc_decl(XT)),
        ("{{LOADS}}", loads(20)),
        ("{{TAP}}", tap(20, None, XT)),
        ("{{FIN}}", fin()),
        ("{{ROW3}}", row3(20)),
        ("{{GEMM}}", gemm_entries()),
    ]);
    let entries: Vec<String> = wino::VARIANTS.iter().map(|(input, output, m)| wino_entries(input, output, *m)).collect();
    render("shaders/winograd.wgsl.in", "winograd.wgsl", &[("{{ENTRIES}}", entries.join("\n"))]);
    println!("cargo::rerun-if-changed=shaders");
    println!("cargo::rustc-env=DRNET_SHADERS_HASH={:016x}", shaders_hash(&["conv.wgsl", "winograd.wgsl"]));
}
