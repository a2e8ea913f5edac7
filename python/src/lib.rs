//! The native half of the Python package `drnet_wgpu` (`drnet_wgpu/__init__.py` re-exports it;
//! `drnet_wgpu/_native.pyi` gives its types). A thin layer over the library's public API: numpy
//! arrays in and out, the library's errors as Python exceptions, the GIL released while the
//! device works.

mod convert;
mod engine;
mod errors;
mod fusion;
mod io;

use pyo3::prelude::*;

#[pymodule]
mod _native {
    use pyo3::prelude::*;

    #[pymodule_export]
    use crate::engine::PyEngine;
    #[pymodule_export]
    use crate::fusion::{read_ply, write_ply, PyReconstruction, PyRgbdSequence, PyStereoSequence, PyVolume};
    #[pymodule_export]
    use crate::convert::load_image;
    #[pymodule_export]
    use crate::io::{read_disparity, read_pair_list, write_disparity};

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        crate::project_driver();
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        crate::errors::register(m)
    }
}

/// The project's lavapipe for this module as for the command line (`drnet_wgpu::gpu::driver`):
/// the library looks for `mesa/25` beside the running program, which here is the Python
/// interpreter, so the module names the folder of the target directory it was built in
/// (`target/mesa`, where `scripts/setup.sh` unpacks Mesa 25) as `DRNET_MESA_DIR` when that is
/// unset and the folder is there. A module built elsewhere, or a clone moved, runs on the
/// installed driver, as a moved command line does.
fn project_driver() {
    const BUILT_IN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../target");
    if std::env::var_os(drnet_wgpu::gpu::driver::MESA_DIR_ENV).is_some() {
        return;
    }
    let target = option_env!("CARGO_TARGET_DIR").unwrap_or(BUILT_IN);
    let dir = std::path::Path::new(target).join("mesa");
    if dir.join("25").is_dir() {
        // before any device: the module's first use of the library
        std::env::set_var(drnet_wgpu::gpu::driver::MESA_DIR_ENV, &dir);
    }
}

pub(crate) use errors::Raise;
