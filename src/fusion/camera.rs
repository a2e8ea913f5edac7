//! Camera files: the project's `camera.txt` and Middlebury / ETH3D `calib.txt`.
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

use super::Intrinsics;
use crate::error::{Error, Result};
use crate::io::write_bytes_atomic;
pub use crate::io::calib::{parse_middlebury_calib, read_middlebury_calib, MiddleburyCalib};
use std::path::Path;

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

