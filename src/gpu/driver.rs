//! Which Vulkan driver a machine without a GPU runs on: the project's own copy of Mesa's CPU
//! driver (lavapipe), where the set-up unpacked one, else the installed driver.
//!
//! `scripts/setup.sh` (on Debian 12) unpacks Debian bookworm-backports' Mesa 25 lavapipe with
//! `scripts/mesa.sh` into `target/mesa/25`, installing nothing: the system's driver stays as it
//! was. The first time the engine creates a wgpu instance in a process, and only when the
//! Vulkan loader's driver variables are unset (`VK_ICD_FILENAMES`, `VK_DRIVER_FILES`,
//! `VK_ADD_DRIVER_FILES`: a user or `scripts/mesa.sh` choosing drivers, which is left alone),
//! it looks for that copy and adds it to the drivers the loader loads (`VK_ADD_DRIVER_FILES`),
//! so real GPUs and the installed drivers stay visible. The adapter ranking
//! ([`crate::gpu::adapter::list_adapters`]) puts the project's lavapipe before the installed
//! lavapipe, after every real GPU. The copy's ICD file names its library relative to itself, so
//! a moved or copied clone keeps its driver. A copy whose library is gone is not added; a copy
//! the loader cannot load is skipped by the loader; either way the installed driver runs.
//!
//! Where the copy is looked for: `$DRNET_MESA_DIR/25` when `DRNET_MESA_DIR` is set (the folder
//! `scripts/mesa.sh` unpacks into), else `mesa/25` in the build folder of the running program
//! (the first of its folder's three nearest ancestors that holds one: `target/mesa/25` for
//! `target/release/drnet-wgpu`, the tests and the examples). `DRNET_MESA=system` runs the
//! installed driver only; `DRNET_MESA=25` asks for the project's copy and makes its absence an
//! error.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Environment variable choosing the driver: `system`, `25`, or unset (the project's copy where
/// there is one).
pub const MESA_ENV: &str = "DRNET_MESA";
/// Environment variable naming the folder the project's drivers are unpacked in (its `25/`).
pub const MESA_DIR_ENV: &str = "DRNET_MESA_DIR";
/// The Vulkan loader's variables that choose drivers; when one is set, the engine adds none.
pub const LOADER_VARS: [&str; 3] = ["VK_ICD_FILENAMES", "VK_DRIVER_FILES", "VK_ADD_DRIVER_FILES"];

/// The project's unpacked lavapipe.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProjectDriver {
    /// The folder `scripts/mesa.sh` unpacked it in (`target/mesa/25`).
    pub dir: PathBuf,
    /// Its ICD file, naming the unpacked library.
    pub icd: PathBuf,
    /// The Debian package version (`25.0.7-2~bpo12+1`), which the adapter's driver info holds.
    pub version: String,
}

/// What the engine did about the driver for this process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DriverSetup {
    /// The project's lavapipe was added to the loader's drivers.
    Project(ProjectDriver),
    /// The loader loads the installed drivers (the reason, for `drnet-wgpu info`).
    Installed(String),
    /// `DRNET_MESA` asked for something that is not there: an error for whoever opens a device.
    Refused(String),
}

/// The copy `dir` holds: its marker `ok` (written last by `scripts/mesa.sh`), its ICD file and
/// version, and the library the ICD file names.
fn driver_in(dir: &Path) -> Option<ProjectDriver> {
    let icd = dir.join("lvp_icd.json");
    if !dir.join("ok").is_file() {
        return None;
    }
    let version = std::fs::read_to_string(dir.join("version")).ok()?.trim().to_string();
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&icd).ok()?).ok()?;
    // a relative path is relative to the ICD file, as the Vulkan loader reads it
    let lib = dir.join(json.get("ICD")?.get("library_path")?.as_str()?);
    if version.is_empty() || !lib.is_file() {
        return None;
    }
    Some(ProjectDriver { dir: dir.to_path_buf(), icd, version })
}

/// Where the project's copy is for a program at `exe`, with `DRNET_MESA_DIR` = `mesa_dir`.
pub fn find_project_driver(mesa_dir: Option<&Path>, exe: Option<&Path>) -> Option<ProjectDriver> {
    if let Some(d) = mesa_dir {
        return driver_in(&d.join("25"));
    }
    let exe = exe?.canonicalize().ok()?;
    exe.ancestors().skip(1).take(3).find_map(|a| driver_in(&a.join("mesa").join("25")))
}

/// The setup for these variable values (`var` reads one), without changing anything.
pub fn decide(var: impl Fn(&str) -> Option<String>, exe: Option<&Path>) -> DriverSetup {
    if let Some(v) = LOADER_VARS.iter().find(|v| var(v).is_some_and(|s| !s.is_empty())) {
        return DriverSetup::Installed(format!("{v} is set: the loader's drivers as it says"));
    }
    let choice = var(MESA_ENV).unwrap_or_default();
    let found = || find_project_driver(var(MESA_DIR_ENV).filter(|s| !s.is_empty()).as_deref().map(Path::new), exe);
    match choice.trim() {
        "system" => DriverSetup::Installed(format!("{MESA_ENV}=system")),
        "" => match found() {
            Some(d) => DriverSetup::Project(d),
            None => DriverSetup::Installed("no project lavapipe unpacked (scripts/setup.sh unpacks Mesa 25 on Debian 12)".into()),
        },
        "25" => match found() {
            Some(d) => DriverSetup::Project(d),
            None => DriverSetup::Refused(format!(
                "{MESA_ENV}=25 asks for the project's Mesa 25 lavapipe, but none is unpacked where it is looked for \
                 ({}): run scripts/setup.sh (Debian 12), or unset {MESA_ENV} to run on the installed driver",
                var(MESA_DIR_ENV).map_or("target/mesa/25 beside the program".into(), |d| format!("{d}/25"))
            )),
        },
        other => DriverSetup::Refused(format!("{MESA_ENV}={other}: the choices are 25 (the project's lavapipe) and system")),
    }
}

static SETUP: OnceLock<DriverSetup> = OnceLock::new();

/// This process's driver setup: decided (and the project's lavapipe added to the loader's
/// drivers) the first time, before the first instance is created.
pub fn setup() -> &'static DriverSetup {
    SETUP.get_or_init(|| {
        let exe = std::env::current_exe().ok();
        let s = decide(|v| std::env::var(v).ok(), exe.as_deref());
        if let DriverSetup::Project(d) = &s {
            // Before any instance exists, inside this once-only initialisation that every
            // instance of the engine waits for, so no Vulkan loader reads the environment now.
            std::env::set_var("VK_ADD_DRIVER_FILES", &d.icd);
            log::info!("added the project's lavapipe {} ({}) to the Vulkan loader's drivers", d.version, d.icd.display());
        }
        s
    })
}

/// Whether an adapter is the project's lavapipe ([`setup`] added it).
pub fn is_project_adapter(info: &wgpu::AdapterInfo) -> bool {
    match SETUP.get() {
        Some(DriverSetup::Project(d)) => matches_driver(info, d),
        _ => false,
    }
}

/// Whether `info` is lavapipe of the version `d` holds.
pub fn matches_driver(info: &wgpu::AdapterInfo, d: &ProjectDriver) -> bool {
    info.backend == wgpu::Backend::Vulkan
        && info.device_type == wgpu::DeviceType::Cpu
        && info.driver_info.split_whitespace().any(|w| w == d.version)
}

/// ", driver NAME INFO" for an adapter that reports its driver (else empty), with the project's
/// lavapipe named as such.
pub fn describe_driver(info: &wgpu::AdapterInfo) -> String {
    if info.driver.is_empty() && info.driver_info.is_empty() {
        return String::new();
    }
    let own = if is_project_adapter(info) { " (the project's, DRNET_MESA=system for the installed one)" } else { "" };
    format!(", driver {} {}{own}", info.driver, info.driver_info).replace("  ", " ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn fake_driver(dir: &Path, lib_exists: bool) {
        std::fs::create_dir_all(dir).unwrap();
        let lib = dir.join("libvulkan_lvp.so");
        if lib_exists {
            std::fs::write(&lib, b"not a library").unwrap();
        }
        let icd = format!("{{\"ICD\": {{\"api_version\": \"1.4.305\", \"library_path\": \"{}\"}}, \"file_format_version\": \"1.0.0\"}}", lib.display());
        std::fs::write(dir.join("lvp_icd.json"), icd).unwrap();
        std::fs::write(dir.join("version"), "25.0.7-2~bpo12+1\n").unwrap();
        std::fs::write(dir.join("ok"), b"").unwrap();
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("drnet-driver-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn env(pairs: &[(&str, String)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = pairs.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn the_build_folder_copy_is_found_from_the_binary_tests_and_examples() {
        let root = tmp("found");
        fake_driver(&root.join("target/mesa/25"), true);
        for bin in ["target/release/drnet-wgpu", "target/release/deps/conv-0123", "target/debug/examples/stereo"] {
            let exe = root.join(bin);
            std::fs::create_dir_all(exe.parent().unwrap()).unwrap();
            std::fs::write(&exe, b"").unwrap();
            match decide(env(&[]), Some(&exe)) {
                DriverSetup::Project(d) => {
                    assert_eq!(d.version, "25.0.7-2~bpo12+1");
                    assert!(d.icd.ends_with("target/mesa/25/lvp_icd.json"), "{bin}: {}", d.icd.display());
                }
                s => panic!("{bin}: {s:?}"),
            }
        }
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn the_installed_driver_runs_without_a_whole_copy_or_when_asked() {
        let root = tmp("installed");
        let exe = root.join("target/release/drnet-wgpu");
        std::fs::create_dir_all(exe.parent().unwrap()).unwrap();
        std::fs::write(&exe, b"").unwrap();
        // nothing unpacked
        assert!(matches!(decide(env(&[]), Some(&exe)), DriverSetup::Installed(_)));
        // unpacked, but its library gone (an absolute path from a copy that moved)
        fake_driver(&root.join("target/mesa/25"), false);
        assert!(matches!(decide(env(&[]), Some(&exe)), DriverSetup::Installed(_)));
        // unpacked whole, but without its marker (an interrupted unpack)
        fake_driver(&root.join("target/mesa/25"), true);
        std::fs::remove_file(root.join("target/mesa/25/ok")).unwrap();
        assert!(matches!(decide(env(&[]), Some(&exe)), DriverSetup::Installed(_)));
        std::fs::write(root.join("target/mesa/25/ok"), b"").unwrap();
        assert!(matches!(decide(env(&[]), Some(&exe)), DriverSetup::Project(_)));
        // the user's choices win
        assert!(matches!(decide(env(&[(MESA_ENV, "system".into())]), Some(&exe)), DriverSetup::Installed(_)));
        for v in LOADER_VARS {
            assert!(matches!(decide(env(&[(v, "/some/icd.json".into())]), Some(&exe)), DriverSetup::Installed(_)), "{v}");
        }
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_copy_naming_its_library_relative_to_itself_survives_a_move() {
        let root = tmp("moved");
        let dir = root.join("a/target/mesa/25");
        fake_driver(&dir, true);
        // as scripts/mesa.sh writes it: the library relative to the ICD file
        let icd = "{\"ICD\": {\"api_version\": \"1.4.305\", \"library_path\": \"libvulkan_lvp.so\"}, \"file_format_version\": \"1.0.0\"}";
        std::fs::write(dir.join("lvp_icd.json"), icd).unwrap();
        std::fs::rename(root.join("a"), root.join("b")).unwrap();
        let exe = root.join("b/target/release/drnet-wgpu");
        std::fs::create_dir_all(exe.parent().unwrap()).unwrap();
        std::fs::write(&exe, b"").unwrap();
        match decide(env(&[]), Some(&exe)) {
            DriverSetup::Project(d) => assert!(d.icd.starts_with(root.join("b").canonicalize().unwrap()), "{}", d.icd.display()),
            s => panic!("{s:?}"),
        }
        // and without its library it is not used
        std::fs::remove_file(root.join("b/target/mesa/25/libvulkan_lvp.so")).unwrap();
        assert!(matches!(decide(env(&[]), Some(&exe)), DriverSetup::Installed(_)));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn drnet_mesa_dir_and_an_explicit_choice() {
        let root = tmp("dir");
        fake_driver(&root.join("elsewhere/25"), true);
        let dir = root.join("elsewhere").display().to_string();
        assert!(matches!(decide(env(&[(MESA_DIR_ENV, dir.clone())]), None), DriverSetup::Project(_)));
        assert!(matches!(decide(env(&[(MESA_DIR_ENV, dir), (MESA_ENV, "25".into())]), None), DriverSetup::Project(_)));
        // asked for and missing, or an unknown choice: refused with what to do
        match decide(env(&[(MESA_ENV, "25".into())]), None) {
            DriverSetup::Refused(m) => assert!(m.contains("scripts/setup.sh"), "{m}"),
            s => panic!("{s:?}"),
        }
        match decide(env(&[(MESA_ENV, "24".into())]), None) {
            DriverSetup::Refused(m) => assert!(m.contains("25") && m.contains("system"), "{m}"),
            s => panic!("{s:?}"),
        }
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn the_adapter_is_matched_by_its_driver_version() {
        let d = ProjectDriver { dir: "t".into(), icd: "t/lvp_icd.json".into(), version: "25.0.7-2~bpo12+1".into() };
        let info = |driver_info: &str, backend, device_type| wgpu::AdapterInfo {
            name: "llvmpipe (LLVM 15.0.6, 256 bits)".into(),
            driver: "llvmpipe".into(),
            driver_info: String::from(driver_info),
            ..wgpu::AdapterInfo::new(device_type, backend)
        };
        use wgpu::{Backend, DeviceType};
        assert!(matches_driver(&info("Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)", Backend::Vulkan, DeviceType::Cpu), &d));
        assert!(!matches_driver(&info("Mesa 22.3.6 (LLVM 15.0.6)", Backend::Vulkan, DeviceType::Cpu), &d));
        assert!(!matches_driver(&info("Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)", Backend::Gl, DeviceType::Cpu), &d));
    }
}
