//! Checks that hold on every Vulkan driver, kept from the search for why the suite failed on a
//! newer lavapipe (docs/drivers.md):
//! - the SPIR-V naga writes for every shader, variant and entry point passes `spirv-val` for
//!   Vulkan 1.3 (SPIRV-Tools must be installed: scripts/test.sh installs it);
//! - the reduced reproduction of the reported failure (`box_h` of `shaders/pool.wgsl` on a 3x3
//!   plane: row 1 reportedly left unwritten on Mesa 25.0.7) gives the hand-computed answer;
//! - the start-up self-check passes on this adapter and catches a wrong expected value.

mod common;

use std::path::Path;
use std::process::Command;

use common::{gpu, poisoned, upload};
use drnet_wgpu::gpu::{run, Op};
use drnet_wgpu::ops::pool::avg_pool;
use drnet_wgpu::{selfcheck, Error, Shape};

/// The options wgpu-hal's Vulkan backend gives naga on a Vulkan 1.3 device with robust buffer
/// and image access (lavapipe): SPIR-V 1.6, indices clamped, buffers and image loads left to
/// the driver's robustness, loops bounded.
fn spv_options() -> naga::back::spv::Options<'static> {
    use naga::proc::{BoundsCheckPolicies, BoundsCheckPolicy};
    naga::back::spv::Options {
        lang_version: (1, 6),
        flags: naga::back::spv::WriterFlags::empty(),
        fake_missing_bindings: true,
        bounds_check_policies: BoundsCheckPolicies {
            index: BoundsCheckPolicy::Restrict,
            buffer: BoundsCheckPolicy::Unchecked,
            image_load: BoundsCheckPolicy::Unchecked,
            binding_array: BoundsCheckPolicy::Unchecked,
        },
        zero_initialize_workgroup_memory: naga::back::spv::ZeroInitializeWorkgroupMemoryMode::None,
        ..Default::default()
    }
}

fn spirv_val() -> Option<&'static str> {
    Command::new("spirv-val").arg("--version").output().ok().filter(|o| o.status.success()).map(|_| "spirv-val")
}

#[test]
fn spirv_of_every_entry_point_validates() {
    // a missing validator fails the test rather than passing it unchecked
    let val = spirv_val().expect("spirv-val not found: install SPIRV-Tools (Debian/Ubuntu: apt-get install spirv-tools; scripts/test.sh does)");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("spirv");
    std::fs::create_dir_all(&dir).unwrap();
    let options = spv_options();
    let mut errors = Vec::new();
    let mut checked = 0;
    for shader in drnet_wgpu::ops::shaders().chain(drnet_wgpu::fusion::SHADERS.iter().copied()) {
        let name = shader.name;
        for (mask, on) in shader.variants().into_iter().enumerate() {
            let text = shader.compose(&on).unwrap();
            let module = naga::front::wgsl::parse_str(&text).unwrap();
            let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
                .validate(&module)
                .unwrap();
            for ep in &module.entry_points {
                let (m, i) = naga::back::pipeline_constants::process_overrides(
                    &module,
                    &info,
                    Some((ep.stage, &ep.name)),
                    &Default::default(),
                )
                .unwrap();
                let po = naga::back::spv::PipelineOptions { shader_stage: ep.stage, entry_point: ep.name.clone() };
                let words = naga::back::spv::write_vec(&m, &i, &options, Some(&po))
                    .unwrap_or_else(|e| panic!("{name} {on:?} {}: naga spv: {e}", ep.name));
                let file = dir.join(format!("{name}-{}-{mask}.spv", ep.name));
                std::fs::write(&file, bytemuck::cast_slice::<u32, u8>(&words)).unwrap();
                let out = Command::new(val).args(["--target-env", "vulkan1.3"]).arg(&file).output().unwrap();
                if !out.status.success() {
                    errors.push(format!(
                        "{name} {on:?} {}: {}{}",
                        ep.name,
                        String::from_utf8_lossy(&out.stdout),
                        String::from_utf8_lossy(&out.stderr)
                    ));
                }
                checked += 1;
            }
        }
    }
    assert!(errors.is_empty(), "{} of {checked} entry points failed spirv-val:\n{}", errors.len(), errors.join("\n"));
}


/// The reported failure, reduced: `box_h` (the horizontal pass of the 3x3 average pool) alone,
/// dispatched once on a 3x3 plane holding 1..9. Each output is the sum of its in-image
/// horizontal neighbours. Mesa 25.0.7 lavapipe was reported to leave row 1 unwritten here
/// (`[3, 6, 5, NaN, NaN, NaN, 15, 24, 17]`); on a clean machine it gives the right answer on
/// Mesa 22.3.6 and 25.0.7, at 256- and 512-bit vectors (docs/drivers.md).
#[test]
fn box_h_alone_on_a_3x3_plane() {
    let g = gpu();
    let s = Shape::map(1, 3, 3);
    let x: Vec<f32> = (1..=9).map(|v| v as f32).collect();
    let input = upload(s, &x, "x");
    let scratch = poisoned(s, "row sums");
    let out = poisoned(s, "y");
    let mut op = avg_pool(g, (&input).into(), (&out).into(), 3, Some(&scratch)).unwrap();
    let first = op.dispatches.remove(0);
    let box_h = Op { name: "box_h".into(), kind: "pool", dispatches: vec![first], macs: 0, owned: Vec::new() };
    run(g, &[&box_h]).unwrap();
    assert_eq!(scratch.read(g).unwrap(), [3.0, 6.0, 5.0, 9.0, 15.0, 11.0, 15.0, 24.0, 17.0], "on {}", g.describe());
}

#[test]
fn self_check_passes_on_this_adapter() {
    let g = gpu();
    let report = g.self_check().unwrap();
    eprintln!("self-check on {}: {report}", report.adapter);
    // every op of the op table contributes its runs, and every run is reported
    let mut runs = 0;
    for op in drnet_wgpu::ops::OPS {
        let n = (op.checks)(g).unwrap().len();
        assert!(n > 0, "op {} declares no self-check run", op.name);
        runs += n;
    }
    assert_eq!(report.checks.len(), runs, "{report}");
}

/// A wrong expected value (as a driver computing a wrong result would give) is caught, and the
/// error names the check, the adapter and its driver and says how to choose another adapter.
#[test]
fn self_check_catches_a_wrong_value() {
    let g = gpu();
    for (which, element) in [(0usize, 17usize), (6, 0)] {
        let mut checks = selfcheck::checks(g).unwrap();
        let name = checks[which].name;
        checks[which].want[element] += 0.5;
        let err = selfcheck::verify(g, &checks).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::SelfCheck { .. }), "{msg}");
        assert!(msg.contains(name) && msg.contains(&format!("element {element} ")), "{msg}");
        assert!(msg.contains(&g.info.name) && msg.contains(&g.info.driver), "{msg}");
        assert!(msg.contains("--adapter"), "{msg}");
        // only the tampered check is reported
        for c in &checks {
            assert_eq!(msg.contains(c.name), c.name == name, "{msg}");
        }
    }
}
