//! Every WGSL file in `shaders/` parses and validates with naga, in every preprocessor
//! variant (each combination of the `// #if NAME` defines it uses), and is registered in
//! the shader table under its file name.

use std::collections::BTreeSet;
use std::path::Path;

use drnet_wgpu::kernel::{preprocess, SHADERS};
use naga::valid::{Capabilities, ValidationFlags, Validator};

/// The names the file's `// #if NAME` / `// #if !NAME` directives test.
fn defines(src: &str) -> Vec<String> {
    let mut names = BTreeSet::new();
    for line in src.lines() {
        if let Some(cond) = line.trim_start().strip_prefix("// #if ") {
            names.insert(cond.trim().trim_start_matches('!').trim().to_string());
        }
    }
    names.into_iter().collect()
}

fn validate(name: &str, src: &str) -> Result<(), String> {
    let module = naga::front::wgsl::parse_str(src).map_err(|e| format!("{name}: parse error:\n{}", e.emit_to_string(src)))?;
    Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .map_err(|e| format!("{name}: validation error:\n{}", e.emit_to_string(src)))?;
    Ok(())
}

#[test]
fn every_shader_parses_and_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "wgsl"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no shaders found in {}", dir.display());
    let mut errors = Vec::new();
    let mut checked = 0;
    for path in &files {
        let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
        let src = std::fs::read_to_string(path).unwrap();
        let names = defines(&src);
        assert!(names.len() <= 8, "{stem}: {} defines, too many variants to check", names.len());
        for mask in 0..1u32 << names.len() {
            let on: Vec<&str> = names.iter().enumerate().filter(|(i, _)| mask & (1 << i) != 0).map(|(_, n)| n.as_str()).collect();
            let variant = format!("{stem} {on:?}");
            if let Err(e) = validate(&variant, &preprocess(&src, &on)) {
                errors.push(e);
            }
            checked += 1;
        }
        match SHADERS.iter().find(|(n, _)| *n == stem) {
            None => errors.push(format!("{stem}: not in kernel::SHADERS")),
            Some((_, s)) if *s != src => errors.push(format!("{stem}: kernel::SHADERS holds a different text than the file")),
            _ => {}
        }
    }
    assert!(errors.is_empty(), "{} of {checked} shader variants failed:\n{}", errors.len(), errors.join("\n"));
}

#[test]
fn every_registered_shader_has_a_file() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    for (name, _) in SHADERS {
        assert!(dir.join(format!("{name}.wgsl")).exists(), "kernel::SHADERS names '{name}' but shaders/{name}.wgsl does not exist");
    }
}
