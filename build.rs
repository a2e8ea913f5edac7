//! Renders `shaders/conv.wgsl.in` into the convolution kernel: its register tile
//! (4 x OC4 output channels x XT x positions, `src/ops/conv_tile.rs`) is unrolled here because
//! WGSL cannot keep an indexed array in registers. The result is written to `OUT_DIR` (never
//! committed, so it cannot go stale) and included by `src/ops/conv.rs`.

use std::fmt::Write as _;

#[allow(dead_code)]
mod tile {
    include!("src/ops/conv_tile.rs");
}
use tile::{MAX_OC4 as GROUPS, XT};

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

fn acc_decl() -> String {
    let lines: Vec<String> = (0..GROUPS).flat_map(|j| (0..XT).map(move |i| format!("    var a{j}{i} = vec4<f32>(0.0);"))).collect();
    lines.join("\n")
}

fn loads(ind: usize) -> String {
    let lines: Vec<String> = (0..XT).map(|i| format!("{}let v{i} = ld(xb + {i} * sw, yi, layer, ok);", sp(ind))).collect();
    lines.join("\n")
}

/// a_ji += m_j * input i: v_i (one tap's loads), or u_(i + shift) (a row window).
fn macs(j: u32, ind: usize, shift: Option<u32>) -> String {
    let lines: Vec<String> = (0..XT)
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

/// One tap: weights of 4 x OC4 output channels times the XT inputs v0.. (or the row window
/// u_shift..), with the weights shared by subgroup broadcasts or loaded by every lane.
fn tap(ind: usize, shift: Option<u32>) -> String {
    let pad = |j: u32| ind + if cond(j) > 0 { 4 } else { 0 };
    let bc = |v: &str, a: u32| (a..a + 4).map(|k| format!("subgroupBroadcast({v}, {k}u)")).collect::<Vec<_>>().join(", ");
    let (mut sub, mut plain) = (Vec::new(), Vec::new());
    for j in 0..GROUPS {
        let mut lines = Vec::new();
        if j % 2 == 0 {
            lines.push(format!("{}let w{} = w[min(widx + {}u + lane, 4095u)];", sp(pad(j)), j / 2, 8 * (j / 2)));
        }
        lines.push(format!("{}let m{j} = mat4x4<f32>({});", sp(pad(j)), bc(&format!("w{}", j / 2), 4 * (j % 2))));
        lines.push(macs(j, pad(j), shift));
        sub.push((j, lines));
        let cols = (0..4).map(|k| format!("w[widx + {}u]", 4 * j + k)).collect::<Vec<_>>().join(", ");
        plain.push((j, vec![format!("{}let m{j} = mat4x4<f32>({cols});", sp(pad(j))), macs(j, pad(j), shift)]));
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
        out.push(tap(ind + 4, Some(kx)));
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

fn main() {
    let template = "shaders/conv.wgsl.in";
    println!("cargo::rerun-if-changed={template}");
    println!("cargo::rerun-if-changed=src/ops/conv_tile.rs");
    let mut t = std::fs::read_to_string(template).expect("read shaders/conv.wgsl.in");
    for (k, v) in [("{{ACC}}", acc_decl()), ("{{LOADS}}", loads(20)), ("{{TAP}}", tap(20, None)), ("{{FIN}}", fin()), ("{{ROW3}}", row3(20))] {
        assert!(t.contains(k), "{template}: no placeholder {k}");
        t = t.replace(k, &v);
    }
    assert!(!t.contains("{{"), "{template}: an unknown placeholder is left");
    let mut out = String::new();
    let _ = write!(out, "// GENERATED at build time by build.rs from shaders/conv.wgsl.in: edit those, not this.\n{t}");
    let path = std::path::Path::new(&std::env::var("OUT_DIR").expect("OUT_DIR")).join("conv.wgsl");
    std::fs::write(&path, out).expect("write conv.wgsl");
}
