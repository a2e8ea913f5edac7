//! Disparity files as the command line writes them: KITTI 16-bit PNG (value x 256, 0 = invalid)
//! and PFM (float).

use std::path::PathBuf;

use drnet_wgpu::io::{self, FloatMap};
use pyo3::prelude::*;

use crate::convert::{array2, map};
use crate::Raise;

fn is_pfm(path: &std::path::Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("pfm"))
}

/// read_disparity(path) -> H x W float32: a KITTI 16-bit disparity PNG (inf where invalid) or,
/// by its extension, a PFM.
#[pyfunction]
pub fn read_disparity<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let m = py.detach(|| io::read_disparity(&path)).py()?;
    array2(py, m.data, m.height, m.width)
}

/// write_disparity(path, disparity): an H x W disparity (pixels) as `drnet-wgpu infer` writes
/// it: a KITTI 16-bit PNG (round(d x 256), 0 where not finite or not positive) or, for a
/// `.pfm` name, a PFM. Written to a temporary name and renamed, so a file is always whole.
#[pyfunction]
pub fn write_disparity(py: Python<'_>, path: PathBuf, disparity: &Bound<'_, PyAny>) -> PyResult<()> {
    let (data, (h, w)) = map(disparity, "disparity", None)?;
    let m = FloatMap { width: w, height: h, data };
    py.detach(|| if is_pfm(&path) { io::write_pfm_map(&path, &m) } else { io::write_kitti_disparity(&path, &m) }).py()
}

/// read_pair_list(path) -> list of (name, left, right): a list file as `drnet-wgpu infer --list`
/// reads it (one pair a line, 'left right [gt]', paths relative to the file; name: the left
/// path without its extension). ValueError for a malformed line or a missing image.
#[pyfunction]
pub fn read_pair_list(py: Python<'_>, path: PathBuf) -> PyResult<Vec<(String, String, String)>> {
    let pairs = py.detach(|| drnet_wgpu::datasets::read_list_file(&path)).py()?;
    Ok(pairs.into_iter().map(|p| (p.name, p.left.display().to_string(), p.right.display().to_string())).collect())
}
