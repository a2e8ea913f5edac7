//! Middlebury 2014 / ETH3D two-view `calib.txt`: `cam0=[fx 0 cx; 0 fy cy; 0 0 1]`, `doffs=`
//! (pixels, default 0), `baseline=` (millimetres), optional `width=`, `height=`, `ndisp=`;
//! other keys (`cam1`, `isint`, `vmin`, ...) are ignored.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::Camera;

/// A Middlebury 2014 / ETH3D `calib.txt`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MiddleburyCalib {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// x-offset of the right principal point from the left one, pixels:
    /// depth = fx * baseline / (disparity + doffs).
    pub doffs: f64,
    /// Metres (the file gives millimetres).
    pub baseline: f64,
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub ndisp: Option<u32>,
}

impl MiddleburyCalib {
    /// As the stereo engine's camera (focal length fx).
    pub fn stereo_camera(&self) -> Camera {
        Camera {
            focal_px: self.fx as f32,
            baseline_m: self.baseline as f32,
            cx: Some(self.cx as f32),
            cy: Some(self.cy as f32),
            doffs: self.doffs as f32,
        }
    }
}


/// Parses a Middlebury / ETH3D `calib.txt` (see the module doc). The message says what is
/// missing or wrong.
pub fn parse_middlebury_calib(text: &str) -> std::result::Result<MiddleburyCalib, String> {
    let value = |key: &str| -> Option<&str> {
        text.lines().find_map(|l| {
            let (k, v) = l.split_once('=')?;
            (k.trim() == key).then_some(v.trim())
        })
    };
    let num = |key: &str| -> std::result::Result<Option<f64>, String> {
        match value(key) {
            None => Ok(None),
            Some(v) => match v.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(format!("'{key}={v}' is not a finite number")),
            },
        }
    };
    let size = |key: &str| -> std::result::Result<Option<u32>, String> {
        match num(key)? {
            None => Ok(None),
            Some(x) if x >= 1.0 && x.fract() == 0.0 && x <= u32::MAX as f64 => Ok(Some(x as u32)),
            Some(x) => Err(format!("'{key}={x}' is not a positive whole number")),
        }
    };
    let cam0 = value("cam0").ok_or("no 'cam0=[fx 0 cx; 0 fy cy; 0 0 1]' line")?;
    let m: Vec<f64> = cam0
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split(|c: char| c.is_whitespace() || c == ';' || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("'cam0={cam0}' is not a 3x3 matrix of numbers"))?;
    if m.len() != 9 || !m.iter().all(|v| v.is_finite()) {
        return Err(format!("'cam0={cam0}' is not a 3x3 matrix [fx 0 cx; 0 fy cy; 0 0 1]"));
    }
    if !(m[0] > 0.0 && m[4] > 0.0) {
        return Err(format!("'cam0={cam0}': the focal lengths must be positive"));
    }
    let baseline_mm = num("baseline")?.ok_or("no 'baseline=' line (millimetres)")?;
    if baseline_mm <= 0.0 {
        return Err(format!("'baseline={baseline_mm}' must be positive (millimetres)"));
    }
    Ok(MiddleburyCalib {
        fx: m[0],
        fy: m[4],
        cx: m[2],
        cy: m[5],
        doffs: num("doffs")?.unwrap_or(0.0),
        baseline: baseline_mm / 1000.0,
        width: size("width")?,
        height: size("height")?,
        ndisp: size("ndisp")?,
    })
}

/// Reads a Middlebury / ETH3D `calib.txt`; errors name the file.
pub fn read_middlebury_calib(path: impl AsRef<Path>) -> Result<MiddleburyCalib> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| Error::Dataset { path: path.to_path_buf(), message: format!("cannot read calib.txt: {e}") })?;
    parse_middlebury_calib(&text).map_err(|message| Error::Dataset { path: path.to_path_buf(), message })
}
