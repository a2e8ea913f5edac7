//! Every registered shader composes (generated interface + includes + source), parses and
//! validates with naga in every preprocessor variant; every shader file is registered; and
//! naga's layout of every generated uniform struct is the Rust struct's `repr(C)` layout.

use std::collections::BTreeSet;
use std::path::Path;

use drnet_wgpu::gpu::shader::INCLUDES;
use drnet_wgpu::gpu::Shader;
use naga::valid::{Capabilities, ValidationFlags, Validator};

fn all_shaders() -> Vec<&'static Shader> {
    drnet_wgpu::ops::shaders().chain(drnet_wgpu::fusion::SHADERS.iter().copied()).collect()
}

fn validate(name: &str, src: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(src).map_err(|e| format!("{name}: parse error:\n{}", e.emit_to_string(src)))?;
    Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .map_err(|e| format!("{name}: validation error:\n{}", e.emit_to_string(src)))?;
    Ok(module)
}

/// Every variant of `shader`, composed.
fn variants(shader: &Shader) -> Vec<(String, String)> {
    let all = shader.variants();
    assert!(all.len() <= 256, "{}: {} variants, too many to check", shader.name, all.len());
    all.iter().map(|on| (format!("{} {on:?}", shader.name), shader.compose(on).unwrap())).collect()
}

#[test]
fn every_shader_variant_parses_and_validates() {
    let mut errors = Vec::new();
    let mut checked = 0;
    for shader in all_shaders() {
        for (variant, src) in variants(shader) {
            if let Err(e) = validate(&variant, &src) {
                errors.push(e);
            }
            checked += 1;
        }
    }
    assert!(checked > 0);
    assert!(errors.is_empty(), "{} of {checked} shader variants failed:\n{}", errors.len(), errors.join("\n"));
}

#[test]
fn generated_structs_have_the_rust_layout() {
    let mut checked = 0;
    for shader in all_shaders() {
        let iface = (shader.interface)();
        let (_, src) = &variants(shader)[0];
        let module = validate(shader.name, src).unwrap();
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        for (name, fields) in &iface.structs {
            let (handle, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(*name)).unwrap_or_else(|| panic!("{}: no struct {name} in the module", shader.name));
            let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct") };
            assert_eq!(members.len(), fields.len(), "{}::{name}: member count", shader.name);
            for (m, f) in members.iter().zip(fields) {
                assert_eq!(m.name.as_deref(), Some(f.name), "{}::{name}: member order", shader.name);
                assert_eq!(m.offset as usize, f.offset, "{}::{name}.{}: WGSL offset {} vs Rust {}", shader.name, f.name, m.offset, f.offset);
                assert_eq!(layouter[m.ty].size as usize, f.size, "{}::{name}.{}: size", shader.name, f.name);
            }
            let rust_size: usize = fields.last().map_or(0, |f| f.offset + f.size);
            assert_eq!(*span as usize, rust_size, "{}::{name}: WGSL struct size {span} vs Rust {rust_size}", shader.name);
            let _ = handle;
            checked += 1;
        }
    }
    assert!(checked >= 10, "only {checked} structs checked");
}

#[test]
fn every_shader_file_is_registered() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let registered: BTreeSet<&str> = all_shaders().iter().map(|s| s.name).collect();
    let mut files = BTreeSet::new();
    for e in std::fs::read_dir(&dir).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        // shaders/NAME.wgsl, or the template shaders/NAME.wgsl.in the build script renders
        if let Some(stem) = name.strip_suffix(".wgsl").or_else(|| name.strip_suffix(".wgsl.in")) {
            files.insert(stem.to_string());
        }
    }
    for f in &files {
        assert!(registered.contains(f.as_str()), "shaders/{f}.wgsl is not registered (an op's shaders in ops::OPS, or fusion::SHADERS)");
    }
    for r in &registered {
        assert!(files.contains(*r), "a SHADERS list names '{r}' but shaders/ has no such file");
    }
    for shader in all_shaders() {
        let file = dir.join(format!("{}.wgsl", shader.name));
        if file.exists() {
            assert_eq!(std::fs::read_to_string(&file).unwrap(), shader.source, "{}: the registered text differs from the file", shader.name);
        }
    }
}

#[test]
fn every_include_is_used_and_resolves() {
    for (name, _) in INCLUDES {
        let used = all_shaders().iter().any(|s| s.source.contains(&format!("// #include {name}")));
        assert!(used, "include '{name}' is used by no shader");
    }
    assert!(drnet_wgpu::gpu::shader::preprocess("// #include nosuch\n", &[]).is_err());
}
