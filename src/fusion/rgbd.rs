//! RGB-D sequences in the TUM RGB-D layout.
//!
//! A sequence folder holds:
//! * `depth.txt`: `timestamp path` lines (`#` comments), paths relative to the folder, to
//!   16-bit grey PNGs whose value / depth scale is the depth in metres along z (TUM: 5000
//!   per metre), 0 = no depth;
//! * `rgb.txt` (optional: without it the frames have no colour): the same for the colour
//!   images (8-bit RGB, registered to the depth: same size and intrinsics);
//! * `groundtruth.txt` (optional when other poses are given): a TUM trajectory
//!   (camera-to-world, see [`super::trajectory`]);
//! * `camera.txt` (see [`super::camera`]): intrinsics, size and the depth scale.
//!
//! [`RgbdSequence::open`] reads the lists, associates each depth frame with the closest
//! colour frame and the closest pose, as TUM's `associate.py` does (within
//! [`DEFAULT_MAX_DT`] by default, each used once; frames left without a partner are dropped
//! and counted), and checks every listed file exists. Frames are then loaded one at a time
//! ([`RgbdSequence::frame`]). Every problem is an [`Error::Dataset`] naming the file: a
//! missing list, camera file or frame, an unreadable frame, a frame whose size is not the
//! camera's, a depth PNG that is not 16-bit grey, a bad camera file, a non-finite pose, no
//! poses at all.
//!
//! In memory a depth map is a [`FloatMap`] in metres with **0 for no depth** (not `inf` as
//! the stereo readers use: the fusion kernels test `d > 0`, which GPUs evaluate reliably).

use super::camera::{read_camera_file, CameraFile};
use super::trajectory::{associate, read_tum, StampedPose, DEFAULT_MAX_DT};
use super::camera::Pose;
use crate::error::{Error, Result};
use crate::io::disparity::write_png16;
use crate::io::image::open_image;
use crate::io::{load_rgb, FloatMap, RgbImage};
use image::DynamicImage;
use std::path::{Path, PathBuf};

/// How to open a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdOptions {
    /// The camera file (default: `camera.txt` in the folder).
    pub camera: Option<PathBuf>,
    /// A TUM trajectory to use instead of the folder's `groundtruth.txt`.
    pub poses: Option<PathBuf>,
    /// Depth PNG units per metre, overriding the camera file's.
    pub depth_scale: Option<f64>,
    /// Largest time difference (seconds) at which frames and poses are associated.
    pub max_dt: f64,
    /// Fail when there are no poses (default); when false, frames without poses are kept
    /// (pose `None`), for a caller that tracks the camera itself.
    pub require_poses: bool,
}

impl Default for RgbdOptions {
    fn default() -> Self {
        RgbdOptions { camera: None, poses: None, depth_scale: None, max_dt: DEFAULT_MAX_DT, require_poses: true }
    }
}

/// One associated frame, before loading.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameInfo {
    /// The depth image's timestamp (seconds), the frame's time.
    pub timestamp: f64,
    pub depth_path: PathBuf,
    /// The associated colour image (timestamp, path), when the sequence has colour.
    pub rgb: Option<(f64, PathBuf)>,
    pub pose: Option<Pose>,
}

/// A loaded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    /// Position in the sequence.
    pub index: usize,
    pub timestamp: f64,
    /// Depth in metres along z, 0 = no depth, the camera's size.
    pub depth: FloatMap,
    /// RGB in [0, 1], registered to the depth, when the sequence has colour.
    pub color: Option<RgbImage>,
    /// Camera-to-world.
    pub pose: Option<Pose>,
}

/// An opened TUM RGB-D sequence (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdSequence {
    pub root: PathBuf,
    /// The camera, with the depth scale in force (the override, else the file's).
    pub camera: CameraFile,
    pub frames: Vec<FrameInfo>,
    /// Where the poses came from (`None` without poses).
    pub pose_source: Option<PathBuf>,
    /// Depth frames dropped because no colour frame was within `max_dt`.
    pub dropped_without_rgb: usize,
    /// Depth frames dropped because no pose was within `max_dt`.
    pub dropped_without_pose: usize,
}

fn ds_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: message.into() }
}

/// Parses a TUM `rgb.txt` / `depth.txt`: `timestamp path` per line, `#` comments.
pub fn parse_frame_list(text: &str, path: &Path) -> Result<Vec<(f64, String)>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let tok: Vec<&str> = line.split_whitespace().collect();
        if tok.len() != 2 {
            return Err(ds_err(path, format!("line {}: expected 'timestamp path', found {} values", n + 1, tok.len())));
        }
        let t: f64 = tok[0]
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| ds_err(path, format!("line {}: timestamp '{}' is not a finite number", n + 1, tok[0])))?;
        out.push((t, tok[1].to_string()));
    }
    Ok(out)
}

fn read_frame_list(path: &Path) -> Result<Vec<(f64, String)>> {
    let text = std::fs::read_to_string(path).map_err(|e| ds_err(path, format!("cannot read the frame list: {e}")))?;
    parse_frame_list(&text, path)
}

/// Reads a 16-bit grey depth PNG as metres (value / `depth_scale`, 0 = no depth). With
/// `size`, the image must be that (width, height).
pub fn read_depth_png(path: impl AsRef<Path>, depth_scale: f64, size: Option<(u32, u32)>) -> Result<FloatMap> {
    let path = path.as_ref();
    depth_png_of(open_image(path).map_err(|e| frame_err(path, e))?, path, depth_scale, size)
}

/// A decoded image as [`read_depth_png`] reads it (`path` names it in errors).
pub fn depth_png_of(img: DynamicImage, path: &Path, depth_scale: f64, size: Option<(u32, u32)>) -> Result<FloatMap> {
    let (w, h) = (img.width(), img.height());
    check_size(path, "depth", (w, h), size)?;
    let raw = match img {
        DynamicImage::ImageLuma16(b) => b.into_raw(),
        other => {
            let bits = if matches!(other, DynamicImage::ImageLuma8(_) | DynamicImage::ImageLumaA8(_) | DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_)) {
                "an 8-bit"
            } else {
                "a"
            };
            return Err(ds_err(
                path,
                format!(
                    "depth must be a 16-bit grey PNG (value / {depth_scale} = metres), this is {bits} {:?} image",
                    other.color()
                ),
            ));
        }
    };
    let inv = 1.0 / depth_scale;
    let data = raw.iter().map(|&v| (v as f64 * inv) as f32).collect();
    Ok(FloatMap { width: w as usize, height: h as usize, data })
}

/// The 16-bit value of depth `z` metres at `depth_scale` units per metre: round(z * scale),
/// 0 when `z` is not a positive finite depth or does not fit in 16 bits (a depth the format
/// cannot hold is dropped rather than clamped to a wrong one).
pub fn depth_png_value(z: f32, depth_scale: f64) -> u16 {
    let v = (z as f64 * depth_scale).round();
    if z.is_finite() && z > 0.0 && (1.0..=65535.0).contains(&v) {
        v as u16
    } else {
        0
    }
}

/// Writes a depth map (metres, anything not positive and finite = no depth) as a 16-bit grey
/// PNG at `depth_scale` units per metre (see [`depth_png_value`]).
pub fn write_depth_png(path: impl AsRef<Path>, depth: &FloatMap, depth_scale: f64) -> Result<()> {
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        return Err(Error::InvalidArgument(format!("depth scale {depth_scale} must be positive")));
    }
    let values: Vec<u16> = depth.data.iter().map(|&z| depth_png_value(z, depth_scale)).collect();
    write_png16(path.as_ref(), depth.width, depth.height, &values)
}

/// A loader's error, as a dataset error naming the frame.
fn frame_err(path: &Path, e: Error) -> Error {
    match e {
        Error::Io { source, .. } => ds_err(path, format!("cannot read the frame: {source}")),
        Error::Image { message, .. } => ds_err(path, format!("unreadable frame: {message}")),
        other => other,
    }
}

fn check_size(path: &Path, what: &str, got: (u32, u32), want: Option<(u32, u32)>) -> Result<()> {
    match want {
        Some(w) if w != got => Err(ds_err(
            path,
            format!("{what} image is {}x{} but the camera is {}x{}; every frame must have the camera's size", got.0, got.1, w.0, w.1),
        )),
        _ => Ok(()),
    }
}

impl RgbdSequence {
    /// Opens a sequence folder (see the module doc).
    pub fn open(root: impl AsRef<Path>, opts: &RgbdOptions) -> Result<RgbdSequence> {
        let root = root.as_ref().to_path_buf();
        if !root.is_dir() {
            return Err(ds_err(&root, "not a folder (an RGB-D sequence is a folder with depth.txt, rgb.txt, camera.txt)"));
        }
        let cam_path = opts.camera.clone().unwrap_or_else(|| root.join("camera.txt"));
        if !cam_path.exists() {
            return Err(ds_err(&cam_path, "no camera file (fx, fy, cx, cy, width, height, one 'key value' per line)"));
        }
        let mut camera = read_camera_file(&cam_path)?;
        if let Some(s) = opts.depth_scale {
            if !(s.is_finite() && s > 0.0) {
                return Err(Error::InvalidArgument(format!("depth scale {s} must be positive (units per metre)")));
            }
            camera.depth_scale = s;
        }
        let resolve = |p: &str| {
            let p = Path::new(p);
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                root.join(p)
            }
        };
        let depth_list_path = root.join("depth.txt");
        if !depth_list_path.exists() {
            return Err(ds_err(&depth_list_path, "no depth list ('timestamp path' per line)"));
        }
        let depth_list = read_frame_list(&depth_list_path)?;
        if depth_list.is_empty() {
            return Err(ds_err(&depth_list_path, "lists no frames"));
        }
        let depth_t: Vec<f64> = depth_list.iter().map(|d| d.0).collect();

        // colour: associate, drop depth frames without a partner
        let rgb_list_path = root.join("rgb.txt");
        let mut keep: Vec<(usize, Option<(f64, PathBuf)>)> = Vec::new();
        let mut dropped_without_rgb = 0;
        if rgb_list_path.exists() {
            let rgb_list = read_frame_list(&rgb_list_path)?;
            let rgb_t: Vec<f64> = rgb_list.iter().map(|d| d.0).collect();
            let pairs = associate(&depth_t, &rgb_t, opts.max_dt);
            if pairs.is_empty() {
                return Err(ds_err(
                    &rgb_list_path,
                    format!("no colour frame is within {} s of a depth frame (timestamps of the two lists do not match)", opts.max_dt),
                ));
            }
            dropped_without_rgb = depth_list.len() - pairs.len();
            keep.extend(pairs.into_iter().map(|(i, j)| (i, Some((rgb_list[j].0, resolve(&rgb_list[j].1))))));
        } else {
            keep.extend((0..depth_list.len()).map(|i| (i, None)));
        }

        // poses
        let pose_path = opts.poses.clone().or_else(|| Some(root.join("groundtruth.txt")).filter(|p| p.exists()));
        let mut dropped_without_pose = 0;
        let mut poses: Vec<Option<Pose>> = vec![None; keep.len()];
        if let Some(pp) = &pose_path {
            if !pp.exists() {
                return Err(ds_err(pp, "no such trajectory file"));
            }
            let traj: Vec<StampedPose> = read_tum(pp)?;
            if traj.is_empty() {
                return Err(ds_err(pp, "the trajectory has no poses"));
            }
            let kt: Vec<f64> = keep.iter().map(|(i, _)| depth_t[*i]).collect();
            let tt: Vec<f64> = traj.iter().map(|p| p.timestamp).collect();
            for (a, b) in associate(&kt, &tt, opts.max_dt) {
                poses[a] = Some(traj[b].pose);
            }
            if poses.iter().all(|p| p.is_none()) {
                return Err(ds_err(
                    pp,
                    format!("no pose is within {} s of a depth frame (timestamps of the trajectory and depth.txt do not match)", opts.max_dt),
                ));
            }
        } else if opts.require_poses {
            return Err(ds_err(&root, "no poses: the folder has no groundtruth.txt and no trajectory was given (a TUM file of camera-to-world poses)"));
        }
        let mut frames = Vec::with_capacity(keep.len());
        for ((i, rgb), pose) in keep.into_iter().zip(poses) {
            if pose_path.is_some() && pose.is_none() {
                dropped_without_pose += 1;
                continue;
            }
            frames.push(FrameInfo { timestamp: depth_t[i], depth_path: resolve(&depth_list[i].1), rgb, pose });
        }
        // every file there before any work is done
        let missing: Vec<&Path> = frames
            .iter()
            .flat_map(|f| std::iter::once(f.depth_path.as_path()).chain(f.rgb.as_ref().map(|r| r.1.as_path())))
            .filter(|p| !p.is_file())
            .collect();
        if let Some(first) = missing.first() {
            return Err(ds_err(first, format!("missing frame ({} listed frame files are missing)", missing.len())));
        }
        Ok(RgbdSequence { root, camera, frames, pose_source: pose_path, dropped_without_rgb, dropped_without_pose })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Loads frame `index` (depth in metres, colour, pose).
    pub fn frame(&self, index: usize) -> Result<RgbdFrame> {
        let info = self
            .frames
            .get(index)
            .ok_or_else(|| Error::InvalidArgument(format!("frame {index} of a {}-frame sequence", self.frames.len())))?;
        let k = &self.camera.intrinsics;
        let size = Some((k.width, k.height));
        let depth = read_depth_png(&info.depth_path, self.camera.depth_scale, size)?;
        let color = match &info.rgb {
            None => None,
            Some((_, p)) => {
                let img = load_rgb(p).map_err(|e| frame_err(p, e))?;
                check_size(p, "colour", (img.width as u32, img.height as u32), size)?;
                Some(img)
            }
        };
        Ok(RgbdFrame { index, timestamp: info.timestamp, depth, color, pose: info.pose })
    }

    /// The frames in order, each loaded when reached.
    pub fn iter(&self) -> impl Iterator<Item = Result<RgbdFrame>> + '_ {
        (0..self.frames.len()).map(|i| self.frame(i))
    }

    /// The poses of the frames, with their timestamps (frames without a pose left out).
    pub fn trajectory(&self) -> Vec<StampedPose> {
        self.frames.iter().filter_map(|f| f.pose.map(|pose| StampedPose { timestamp: f.timestamp, pose })).collect()
    }
}

/// A frame list's text (`rgb.txt` / `depth.txt`).
pub fn format_frame_list(what: &str, entries: &[(f64, String)]) -> String {
    let mut s = format!("# {what}\n# timestamp filename\n");
    for (t, p) in entries {
        s.push_str(&format!("{t} {p}\n"));
    }
    s
}
