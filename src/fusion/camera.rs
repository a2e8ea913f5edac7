//! Cameras: pinhole [`Intrinsics`], rigid [`Pose`]s and the f32 forms every kernel of the
//! fusion (GPU and CPU) applies them in ([`Camera32`], [`Mat4`], [`transform`], [`rotate`]);
//! and the camera files: the project's `camera.txt` and Middlebury / ETH3D `calib.txt`.
//!
//! Conventions (fixed for the whole fusion): camera frame x right, y down, z forward (OpenCV);
//! a pixel `(u, v)` (column, row) has its centre at integer coordinates, so its ray is
//! `((u - cx) / fx, (v - cy) / fy, 1)`; depth is metres along z. A [`Pose`] is camera-to-world
//! (`T_wc`), metres. A pose enters an f32 kernel as a row-major f32 4x4 ([`Pose::matrix_f32`],
//! `T_cw` inverted in f64 first) applied by [`transform`]; intrinsics are rounded to f32 by
//! [`Camera32`].
//!
//! **`camera.txt`** (written by [`write_camera_file`], read by [`read_camera_file`]): one
//! `key value` per line (a `=` or `:` between them is accepted too), `#` starts a comment,
//! blank lines are skipped:
//!
//! ```text
//! # intrinsics of the depth image (pixels; pixel centres at integer coordinates)
//! fx 525.0
//! fy 525.0
//! cx 319.5
//! cy 239.5
//! width 640
//! height 480
//! depth_scale 5000   # optional: depth PNG units per metre (TUM: 5000)
//! baseline 0.12      # optional: stereo baseline in metres
//! ```
//!
//! `fx fy cx cy width height` are required; a key given twice, an unknown key, a value that
//! is not a finite number (or not a positive integer for the size), a non-positive focal
//! length, depth scale or baseline are errors naming the file, the line and the key.
//!
//! **`calib.txt`** (Middlebury 2014, ETH3D two-view; [`parse_middlebury_calib`]):
//! `cam0=[fx 0 cx; 0 fy cy; 0 0 1]`, `doffs=` (pixels, default 0), `baseline=` (millimetres),
//! optional `width=`, `height=`, `ndisp=`; other keys (`cam1`, `isint`, `vmin`, ...) are
//! ignored.

use crate::error::{Error, Result};
use crate::io::write_bytes_atomic;
pub use crate::io::calib::{parse_middlebury_calib, read_middlebury_calib, MiddleburyCalib};
use std::path::Path;

/// Pinhole intrinsics of a depth (and registered colour) image, in pixels of that image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// Checks the values are usable (finite, positive focal lengths and size).
    pub fn validate(&self) -> Result<()> {
        let ok = [self.fx, self.fy, self.cx, self.cy].iter().all(|v| v.is_finite()) && self.fx > 0.0 && self.fy > 0.0;
        if !ok || self.width == 0 || self.height == 0 {
            return Err(Error::InvalidArgument(format!(
                "camera intrinsics fx {} fy {} cx {} cy {} size {}x{}: need finite values, positive focal lengths and size",
                self.fx, self.fy, self.cx, self.cy, self.width, self.height
            )));
        }
        Ok(())
    }

    /// The camera-frame point at depth `z` on the ray of pixel `(u, v)`.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        [(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z]
    }

    /// The pixel a camera-frame point projects to (continuous coordinates), if in front.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 0.0).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }
}

/// A rigid transform, camera-to-world for camera poses: `x_world = r * x_cam + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation (metres).
    pub t: [f64; 3],
}

impl Default for Pose {
    fn default() -> Self {
        Pose::IDENTITY
    }
}

impl Pose {
    pub const IDENTITY: Pose = Pose { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] };

    /// From a unit quaternion `(qx, qy, qz, qw)` (normalised here) and a translation, as in
    /// TUM trajectory files. Fails on non-finite values or a zero quaternion.
    pub fn from_quaternion(t: [f64; 3], q: [f64; 4]) -> Result<Pose> {
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if !(n.is_finite() && n > 1e-12 && t.iter().all(|v| v.is_finite())) {
            return Err(Error::InvalidArgument(format!("pose t {t:?} q {q:?}: need finite values and a non-zero quaternion")));
        }
        let [x, y, z, w] = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
        let r = [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ];
        Ok(Pose { r, t })
    }

    /// The unit quaternion `(qx, qy, qz, qw)` of the rotation, `qw >= 0`.
    pub fn quaternion(&self) -> [f64; 4] {
        let r = &self.r;
        let tr = r[0][0] + r[1][1] + r[2][2];
        let q = if tr > 0.0 {
            let s = (tr + 1.0).sqrt() * 2.0;
            [(r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, 0.25 * s]
        } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
            let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
            [0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s, (r[2][1] - r[1][2]) / s]
        } else if r[1][1] > r[2][2] {
            let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
            [(r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s, (r[0][2] - r[2][0]) / s]
        } else {
            let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
            [(r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s, (r[1][0] - r[0][1]) / s]
        };
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
        [sign * q[0] / n, sign * q[1] / n, sign * q[2] / n, sign * q[3] / n]
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    /// The rotation applied to a direction.
    pub fn rotate(&self, d: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * d[0] + r[0][1] * d[1] + r[0][2] * d[2],
            r[1][0] * d[0] + r[1][1] * d[1] + r[1][2] * d[2],
            r[2][0] * d[0] + r[2][1] * d[1] + r[2][2] * d[2],
        ]
    }

    pub fn inverse(&self) -> Pose {
        let r = &self.r;
        let rt = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]];
        let inv = Pose { r: rt, t: [0.0; 3] };
        let t = inv.rotate(self.t);
        Pose { r: rt, t: [-t[0], -t[1], -t[2]] }
    }

    /// `self * other` (apply `other` first).
    pub fn compose(&self, other: &Pose) -> Pose {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
        }
        Pose { r, t: self.apply(other.t) }
    }

    /// The 4x4 matrix, row-major.
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        let r = &self.r;
        [
            [r[0][0], r[0][1], r[0][2], self.t[0]],
            [r[1][0], r[1][1], r[1][2], self.t[1]],
            [r[2][0], r[2][1], r[2][2], self.t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// The 4x4 matrix, row-major, each element rounded to f32: the form every f32 kernel of
    /// the volume (CPU reference and GPU) applies a pose in. `T_cw` is `inverse()` (in f64)
    /// then this, so both directions are rounded once.
    pub fn matrix_f32(&self) -> [[f32; 4]; 4] {
        self.matrix().map(|row| row.map(|v| v as f32))
    }

    /// Fails when a value is not finite or the rotation is not orthonormal (within 1e-6).
    pub fn validate(&self) -> Result<()> {
        let finite = self.r.iter().flatten().chain(&self.t).all(|v| v.is_finite());
        let rrt = self.compose(&Pose { r: self.inverse().r, t: [0.0; 3] }).r;
        let ortho = (0..3).all(|i| (0..3).all(|j| (rrt[i][j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-6));
        if !finite || !ortho {
            return Err(Error::InvalidArgument(format!("pose {:?}: not a finite rigid transform", self.matrix())));
        }
        Ok(())
    }
}

/// A row-major 4x4 f32 rigid transform (last row `0 0 0 1`, never read).
pub type Mat4 = [[f32; 4]; 4];

/// `m * (p, 1)`, each row evaluated as `((m0 * x + m1 * y) + m2 * z) + m3`.
#[inline]
pub fn transform(m: &Mat4, p: [f32; 3]) -> [f32; 3] {
    let row = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
    [row(&m[0]), row(&m[1]), row(&m[2])]
}

/// The rotation part of `m` applied to a direction, `(m0 * x + m1 * y) + m2 * z` per row.
#[inline]
pub fn rotate(m: &Mat4, d: [f32; 3]) -> [f32; 3] {
    let row = |r: &[f32; 4]| r[0] * d[0] + r[1] * d[1] + r[2] * d[2];
    [row(&m[0]), row(&m[1]), row(&m[2])]
}

/// Intrinsics rounded to f32, the form the kernels use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera32 {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: usize,
    pub height: usize,
}

impl From<&Intrinsics> for Camera32 {
    fn from(k: &Intrinsics) -> Self {
        Camera32 {
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
            width: k.width as usize,
            height: k.height as usize,
        }
    }
}

impl Camera32 {
    /// The un-normalised camera ray of pixel `(u, v)` (continuous coordinates, pixel centres at
    /// integers): `((u - cx) / fx, (v - cy) / fy, 1)`.
    #[inline]
    pub fn ray(&self, u: f32, v: f32) -> [f32; 3] {
        [(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0]
    }
}


/// Depth PNG units per metre when the camera file does not say (the TUM RGB-D convention).
pub const DEFAULT_DEPTH_SCALE: f64 = 5000.0;

/// The contents of a `camera.txt`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFile {
    pub intrinsics: Intrinsics,
    /// Depth PNG units per metre.
    pub depth_scale: f64,
    /// Stereo baseline in metres, when given.
    pub baseline: Option<f64>,
}

impl CameraFile {
    pub fn new(intrinsics: Intrinsics) -> CameraFile {
        CameraFile { intrinsics, depth_scale: DEFAULT_DEPTH_SCALE, baseline: None }
    }
}

fn ds_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: message.into() }
}

/// Splits a `key value` line (also `key=value`, `key: value`); comments removed. `None` for
/// a blank line.
fn key_value(line: &str) -> Option<(&str, &str)> {
    let line = line.split('#').next().unwrap_or("").trim();
    if line.is_empty() {
        return None;
    }
    let cut = line.find(|c: char| c.is_whitespace() || c == '=' || c == ':').unwrap_or(line.len());
    let (k, rest) = line.split_at(cut);
    Some((k.trim(), rest.trim_start_matches(|c: char| c.is_whitespace() || c == '=' || c == ':').trim()))
}

/// Parses the text of a `camera.txt` (see the module doc); `path` is for the messages.
pub fn parse_camera_file(text: &str, path: &Path) -> Result<CameraFile> {
    const KEYS: [&str; 8] = ["fx", "fy", "cx", "cy", "width", "height", "depth_scale", "baseline"];
    let mut vals: [Option<f64>; 8] = [None; 8];
    for (n, line) in text.lines().enumerate() {
        let Some((key, value)) = key_value(line) else { continue };
        let at = format!("line {}", n + 1);
        let Some(i) = KEYS.iter().position(|k| *k == key) else {
            return Err(ds_err(path, format!("{at}: unknown key '{key}' (camera keys: {})", KEYS.join(", "))));
        };
        if vals[i].is_some() {
            return Err(ds_err(path, format!("{at}: '{key}' is given twice")));
        }
        if value.is_empty() {
            return Err(ds_err(path, format!("{at}: '{key}' has no value")));
        }
        let v: f64 = value
            .parse()
            .map_err(|_| ds_err(path, format!("{at}: '{key}' value '{value}' is not a number")))?;
        if !v.is_finite() {
            return Err(ds_err(path, format!("{at}: '{key}' value '{value}' is not finite")));
        }
        let positive = matches!(key, "fx" | "fy" | "depth_scale" | "baseline" | "width" | "height");
        if positive && v <= 0.0 {
            return Err(ds_err(path, format!("{at}: '{key}' must be positive, got {value}")));
        }
        if matches!(key, "width" | "height") && (v.fract() != 0.0 || v > u32::MAX as f64) {
            return Err(ds_err(path, format!("{at}: '{key}' must be a whole number of pixels, got {value}")));
        }
        vals[i] = Some(v);
    }
    let missing: Vec<&str> = KEYS[..6].iter().zip(&vals).filter(|(_, v)| v.is_none()).map(|(k, _)| *k).collect();
    if !missing.is_empty() {
        return Err(ds_err(path, format!("missing {} (a camera file needs fx, fy, cx, cy, width, height)", missing.join(", "))));
    }
    let g = |i: usize| vals[i].unwrap_or(0.0);
    let intrinsics = Intrinsics { fx: g(0), fy: g(1), cx: g(2), cy: g(3), width: g(4) as u32, height: g(5) as u32 };
    intrinsics.validate().map_err(|e| ds_err(path, e.to_string()))?;
    Ok(CameraFile { intrinsics, depth_scale: vals[6].unwrap_or(DEFAULT_DEPTH_SCALE), baseline: vals[7] })
}

/// Reads a `camera.txt` (see the module doc).
pub fn read_camera_file(path: impl AsRef<Path>) -> Result<CameraFile> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| ds_err(path, format!("cannot read the camera file: {e}")))?;
    parse_camera_file(&text, path)
}

/// The text of a `camera.txt` for `cam` (values printed so they read back exactly).
pub fn format_camera_file(cam: &CameraFile) -> String {
    let k = &cam.intrinsics;
    let mut s = format!(
        "# pinhole intrinsics of the depth image, pixels (pixel centres at integer coordinates)\nfx {}\nfy {}\ncx {}\ncy {}\nwidth {}\nheight {}\n# depth PNG units per metre\ndepth_scale {}\n",
        k.fx, k.fy, k.cx, k.cy, k.width, k.height, cam.depth_scale
    );
    if let Some(b) = cam.baseline {
        s.push_str(&format!("# stereo baseline, metres\nbaseline {b}\n"));
    }
    s
}

/// Writes a `camera.txt`.
pub fn write_camera_file(path: impl AsRef<Path>, cam: &CameraFile) -> Result<()> {
    write_bytes_atomic(path.as_ref(), format_camera_file(cam).as_bytes())
}

/// The left camera's intrinsics of a `calib.txt`; needs the file's `width` and `height`.
pub fn calib_intrinsics(calib: &MiddleburyCalib) -> Result<Intrinsics> {
    let (Some(width), Some(height)) = (calib.width, calib.height) else {
        return Err(Error::InvalidArgument("calib.txt has no width / height: the image size must come from the images".into()));
    };
    let k = Intrinsics { fx: calib.fx, fy: calib.fy, cx: calib.cx, cy: calib.cy, width, height };
    k.validate()?;
    Ok(k)
}

