//! numpy arrays in and out. Every input is copied into the library's layout (row-major f32), so
//! any strides, byte order or contiguity are taken; a dtype or shape the library cannot use is a
//! `ValueError` naming what was given and what is taken.

use drnet_wgpu::fusion::{Intrinsics, Pose};
use drnet_wgpu::io::Mesh;
use drnet_wgpu::RgbImage;
use numpy::ndarray::{Array2, Array3, ArrayViewD};
use numpy::{Element, IntoPyArray, PyArrayDescrMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::value_error;
use crate::Raise;

/// `obj` as a numpy array (`numpy.asarray`: lists and other array-likes are converted).
fn as_array<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyUntypedArray>> {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        return Ok(a.clone());
    }
    let np = obj.py().import("numpy")?;
    Ok(np.call_method1("asarray", (obj,))?.cast_into::<PyUntypedArray>()?)
}

/// The element kinds inputs may have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    U8,
    U16,
    F32,
    F64,
}

fn kind_of(a: &Bound<'_, PyUntypedArray>) -> Option<Kind> {
    let py = a.py();
    let d = a.dtype();
    if d.is_equiv_to(&numpy::dtype::<u8>(py)) {
        Some(Kind::U8)
    } else if d.is_equiv_to(&numpy::dtype::<u16>(py)) {
        Some(Kind::U16)
    } else if d.is_equiv_to(&numpy::dtype::<f32>(py)) {
        Some(Kind::F32)
    } else if d.is_equiv_to(&numpy::dtype::<f64>(py)) {
        Some(Kind::F64)
    } else {
        None
    }
}

fn dtype_name(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype().str().map(|s| s.to_string()).unwrap_or_else(|_| "?".into())
}

/// Visits the elements of `a` (of element type `T`) in row-major order as f32 through `f`.
fn values<T: Element + Copy>(a: &Bound<'_, PyUntypedArray>, f: impl Fn(T) -> f32) -> PyResult<Vec<f32>> {
    let r: PyReadonlyArrayDyn<'_, T> = a.extract()?;
    let v: ArrayViewD<'_, T> = r.as_array();
    Ok(match v.as_slice() {
        Some(s) => s.iter().map(|&x| f(x)).collect(),
        None => v.iter().map(|&x| f(x)).collect(),
    })
}

/// The elements of `a` as f32 in row-major order, scaled as an image's (`uint8` / 255,
/// `uint16` / 65535, floats as they are; every value finite) when `image`, else only floats
/// taken (non-finite values kept: the maps' "invalid").
fn to_f32(a: &Bound<'_, PyUntypedArray>, what: &str, image: bool) -> PyResult<Vec<f32>> {
    let v = match (kind_of(a), image) {
        (Some(Kind::U8), true) => values::<u8>(a, |x| x as f32 / 255.0)?,
        (Some(Kind::U16), true) => values::<u16>(a, |x| x as f32 / 65535.0)?,
        (Some(Kind::F32), _) => values::<f32>(a, |x| x)?,
        (Some(Kind::F64), _) => values::<f64>(a, |x| x as f32)?,
        _ => {
            let takes = if image { "uint8 (0-255), uint16 (0-65535), float32 or float64 (0-1)" } else { "float32 or float64" };
            return Err(value_error(format!("{what}: dtype {} is not taken: give {takes}", dtype_name(a))));
        }
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()).filter(|_| image) {
        return Err(value_error(format!("{what}: element {i} is not finite ({}); every pixel of an image must be", v[i])));
    }
    Ok(v)
}

/// An image: `H x W` grey, `H x W x C` with C = 1 or 2 (grey, grey + alpha) or 3 or 4 (RGB,
/// RGBA; alpha ignored), as `drnet-wgpu`'s image reader takes files; `uint8`, `uint16` or float
/// in [0, 1].
pub fn image(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<RgbImage> {
    let a = as_array(obj)?;
    let shape = a.shape().to_vec();
    let (h, w, c) = match shape[..] {
        [h, w] => (h, w, 1),
        [h, w, c] if (1..=4).contains(&c) => (h, w, c),
        _ => return Err(value_error(format!("{what}: shape {shape:?} is not an image: give H x W (grey) or H x W x 3 (RGB; 1, 2 or 4 channels also taken)"))),
    };
    if h == 0 || w == 0 {
        return Err(value_error(format!("{what}: empty image (shape {shape:?})")));
    }
    let v = to_f32(&a, what, true)?;
    let mut data = Vec::with_capacity(h * w * 3);
    for p in v.chunks_exact(c) {
        if c >= 3 {
            data.extend_from_slice(&p[..3]);
        } else {
            data.extend_from_slice(&[p[0], p[0], p[0]]);
        }
    }
    RgbImage::new(w, h, data).py()
}

/// A per-pixel map (`H x W` float; NaN and inf kept: depth and weight maps read them as "not
/// fused", disparity writers as invalid) of `shape` when given; returns it with its shape.
pub fn map(obj: &Bound<'_, PyAny>, what: &str, shape: Option<(usize, usize)>) -> PyResult<(Vec<f32>, (usize, usize))> {
    let a = as_array(obj)?;
    let s = a.shape().to_vec();
    let hw = match s[..] {
        [h, w] if h > 0 && w > 0 => (h, w),
        _ => return Err(value_error(format!("{what}: shape {s:?}: give an H x W array"))),
    };
    if let Some(want) = shape.filter(|&x| x != hw) {
        return Err(value_error(format!("{what}: shape {s:?}, but the frame is {} x {}", want.0, want.1)));
    }
    if kind_of(&a) == Some(Kind::U16) {
        return Err(value_error(format!("{what}: dtype uint16: give metres as float32 (divide a depth PNG's values by its depth scale)")));
    }
    Ok((to_f32(&a, what, false)?, hw))
}

/// Values of a float array-like and its shape (poses, intrinsics).
fn floats(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let a = as_array(obj)?;
    let shape = a.shape().to_vec();
    let np = obj.py().import("numpy")?;
    let f: PyReadonlyArrayDyn<'_, f64> = np
        .call_method1("asarray", (&a, "float64"))
        .map_err(|_| value_error(format!("{what}: dtype {} is not a number", dtype_name(&a))))?
        .extract()?;
    let v: Vec<f64> = f.as_array().iter().copied().collect();
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(value_error(format!("{what}: element {i} is not finite ({})", v[i])));
    }
    Ok((v, shape))
}

/// A camera-to-world pose: a 4 x 4 rigid transform (last row 0 0 0 1, orthonormal rotation).
pub fn pose(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Pose> {
    let (v, shape) = floats(obj, what)?;
    if shape != [4, 4] {
        return Err(value_error(format!("{what}: shape {shape:?}: give a 4 x 4 camera-to-world matrix")));
    }
    let last = [v[12], v[13], v[14], v[15]];
    if last != [0.0, 0.0, 0.0, 1.0] {
        return Err(value_error(format!("{what}: last row {last:?}: a rigid transform's is [0, 0, 0, 1]")));
    }
    let pose = Pose { r: [[v[0], v[1], v[2]], [v[4], v[5], v[6]], [v[8], v[9], v[10]]], t: [v[3], v[7], v[11]] };
    pose.validate().map_err(|e| value_error(format!("{what}: {e}")))?;
    Ok(pose)
}

/// Pinhole intrinsics of an `h x w` image: a 3 x 3 matrix K, `(fx, fy, cx, cy)`, or an object
/// with an `intrinsic_matrix` (Open3D's `PinholeCameraIntrinsic`).
pub fn intrinsics(obj: &Bound<'_, PyAny>, (h, w): (usize, usize)) -> PyResult<Intrinsics> {
    let what = "intrinsics";
    let src = match obj.getattr("intrinsic_matrix") {
        Ok(m) => m,
        Err(_) => obj.clone(),
    };
    let (v, shape) = floats(&src, what)?;
    let [fx, fy, cx, cy] = match shape[..] {
        [3, 3] => [v[0], v[4], v[2], v[5]],
        [4] => [v[0], v[1], v[2], v[3]],
        _ => return Err(value_error(format!("{what}: shape {shape:?}: give a 3 x 3 matrix K or (fx, fy, cx, cy)"))),
    };
    let k = Intrinsics { fx, fy, cx, cy, width: w as u32, height: h as u32 };
    k.validate().map_err(|e| value_error(e.to_string()))?;
    Ok(k)
}

/// The 3 x 3 matrix of `k`.
pub fn k_matrix<'py>(py: Python<'py>, k: &Intrinsics) -> Bound<'py, PyAny> {
    Array2::from_shape_vec((3, 3), vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]).expect("3 x 3").into_pyarray(py).into_any()
}

/// A row-major `h x w` map as a 2D float32 array (no copy).
pub fn array2<'py>(py: Python<'py>, v: Vec<f32>, h: usize, w: usize) -> PyResult<Bound<'py, PyAny>> {
    let a = Array2::from_shape_vec((h, w), v).map_err(|e| value_error(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

/// Rows of `N` values as an `n x N` array.
pub fn rows<'py, T: Element + Copy, const N: usize>(py: Python<'py>, v: &[[T; N]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<T> = v.iter().flatten().copied().collect();
    let a = Array2::from_shape_vec((v.len(), N), flat).map_err(|e| value_error(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

/// Pixels of `N` values (row-major `h x w`) as an `h x w x N` array.
pub fn pixels<'py, const N: usize>(py: Python<'py>, v: &[[f32; N]], h: usize, w: usize) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f32> = v.iter().flatten().copied().collect();
    let a = Array3::from_shape_vec((h, w, N), flat).map_err(|e| value_error(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

/// A pose as a 4 x 4 float64 array.
pub fn pose_array<'py>(py: Python<'py>, p: &Pose) -> Bound<'py, PyAny> {
    let m = p.matrix();
    Array2::from_shape_vec((4, 4), m.iter().flatten().copied().collect()).expect("4 x 4").into_pyarray(py).into_any()
}

/// Poses as an `n x 4 x 4` float64 array.
pub fn pose_stack<'py>(py: Python<'py>, poses: &[Pose]) -> Bound<'py, PyAny> {
    let flat: Vec<f64> = poses.iter().flat_map(|p| p.matrix().into_iter().flatten()).collect();
    Array3::from_shape_vec((poses.len(), 4, 4), flat).expect("n x 4 x 4").into_pyarray(py).into_any()
}

/// An image as an `H x W x 3` float32 array.
pub fn image_array<'py>(py: Python<'py>, img: &RgbImage) -> PyResult<Bound<'py, PyAny>> {
    let a = Array3::from_shape_vec((img.height, img.width, 3), img.data.clone()).map_err(|e| value_error(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

/// A mesh as a dict of arrays: `vertices` (N x 3 float32), `triangles` (M x 3 uint32, counter-
/// clockwise seen from outside), `normals` (N x 3 float32), `colors` (N x 3 uint8; empty
/// arrays when the mesh has none).
pub fn mesh_dict<'py>(py: Python<'py>, m: &Mesh) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("vertices", rows(py, &m.positions)?)?;
    d.set_item("triangles", rows(py, &m.triangles)?)?;
    d.set_item("normals", rows(py, &m.normals)?)?;
    d.set_item("colors", rows(py, &m.colors)?)?;
    Ok(d)
}

/// A mesh from a dict of arrays as [`mesh_dict`] gives (normals and colours optional).
pub fn mesh_from(obj: &Bound<'_, PyAny>) -> PyResult<Mesh> {
    let get = |k: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
        match obj.get_item(k) {
            Ok(v) if !v.is_none() => Ok(Some(v)),
            _ => Ok(None),
        }
    };
    let n3 = |k: &str, v: Bound<'_, PyAny>| -> PyResult<Vec<[f64; 3]>> {
        let (vals, shape) = floats(&v, k)?;
        if shape.len() != 2 || shape[1] != 3 {
            return Err(value_error(format!("mesh {k}: shape {shape:?}: give N x 3")));
        }
        Ok(vals.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
    };
    let positions: Vec<[f32; 3]> = n3("vertices", get("vertices")?.ok_or_else(|| value_error("mesh: no 'vertices'"))?)?
        .into_iter()
        .map(|p| p.map(|x| x as f32))
        .collect();
    let n = positions.len();
    let tri = n3("triangles", get("triangles")?.ok_or_else(|| value_error("mesh: no 'triangles'"))?)?;
    let mut triangles = Vec::with_capacity(tri.len());
    for t in tri {
        if t.iter().any(|&i| i < 0.0 || i.fract() != 0.0 || i >= n as f64) {
            return Err(value_error(format!("mesh triangles: {t:?} is not three vertex indices under {n}")));
        }
        triangles.push(t.map(|i| i as u32));
    }
    let normals: Vec<[f32; 3]> = match get("normals")? {
        Some(v) => n3("normals", v)?.into_iter().map(|p| p.map(|x| x as f32)).collect(),
        None => Vec::new(),
    };
    let colors: Vec<[u8; 3]> = match get("colors")? {
        Some(v) => n3("colors", v)?.into_iter().map(|p| p.map(|x| x.round().clamp(0.0, 255.0) as u8)).collect(),
        None => Vec::new(),
    };
    for (k, len) in [("normals", normals.len()), ("colors", colors.len())] {
        if len != 0 && len != n {
            return Err(value_error(format!("mesh {k}: {len} rows for {n} vertices")));
        }
    }
    Ok(Mesh { positions, normals, colors, triangles })
}

/// Loads an image file as the command line does (PNG or JPEG, 8 or 16 bit, grey or colour):
/// an H x W x 3 float32 array, RGB in [0, 1].
#[pyfunction]
pub fn load_image<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let img = py.detach(|| drnet_wgpu::io::load_rgb(&path)).py()?;
    image_array(py, &img)
}
