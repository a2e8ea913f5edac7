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
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        crate::errors::register(m)
    }
}

pub(crate) use errors::Raise;
