//! Stereo video folders: what `drnet-wgpu reconstruct` reads and the synthetic generator writes.
//!
//! A folder holds:
//! * `left/` and `right/`: the rectified pairs, PNG or JPEG, paired by file name (the frames are
//!   the left images in name order; each needs a right image of the same name and size);
//! * a camera file: `camera.txt` (see [`super::camera`]: `fx fy cx cy width height` and the
//!   `baseline` in metres) or Middlebury's `calib.txt` (`cam0`, `baseline` in millimetres,
//!   `doffs`; the size from the images when it has none);
//! * optionally `poses.txt`: a TUM trajectory (camera-to-world of the left camera), one line per
//!   frame in name order; its timestamps become the frames'.
//!
//! Without poses a frame's timestamp is its file stem when that is a number (TUM-style names
//! such as `1305031102.175304.png`), else its index / 30 s. Every problem is an
//! [`Error::Dataset`] naming the file: no frames, a missing right image, images of different
//! sizes or not the camera's, a bad camera file or one without a baseline, a poses file with
//! a line count other than the frames'.

use std::path::{Path, PathBuf};

use super::camera::{calib_intrinsics, read_camera_file, read_middlebury_calib, Intrinsics, Pose};
use super::trajectory::{read_tum, StampedPose};
use crate::error::{Error, Result};
use crate::io::{load_rgb, RgbImage};

/// The left camera and the stereo geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoCamera {
    pub intrinsics: Intrinsics,
    /// Metres.
    pub baseline: f64,
    /// Middlebury's disparity offset (pixels; 0 for a camera.txt).
    pub doffs: f64,
}

/// One frame, before loading.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoFrameInfo {
    /// The file name (shared by both views).
    pub name: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub timestamp: f64,
    pub pose: Option<Pose>,
}

/// How to open a folder.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StereoOptions {
    /// The camera file (default: `camera.txt`, else `calib.txt` in the folder).
    pub camera: Option<PathBuf>,
    /// A TUM trajectory instead of the folder's `poses.txt`.
    pub poses: Option<PathBuf>,
}

/// An opened stereo video folder (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoSequence {
    pub root: PathBuf,
    pub camera: StereoCamera,
    /// The camera file read.
    pub camera_file: PathBuf,
    /// The poses file read, if any.
    pub poses_file: Option<PathBuf>,
    pub frames: Vec<StereoFrameInfo>,
}

fn ds(path: &Path, message: impl Into<String>) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: message.into() }
}

/// Image files of a folder (png, jpg, jpeg in any case), sorted by name.
fn image_names(dir: &Path) -> Result<Vec<String>> {
    let rd = std::fs::read_dir(dir).map_err(|e| ds(dir, format!("cannot read the folder: {e}")))?;
    let mut names: Vec<String> = Vec::new();
    for e in rd {
        let e = e.map_err(|e| ds(dir, format!("cannot read the folder: {e}")))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let ext = Path::new(&name).extension().map(|x| x.to_string_lossy().to_ascii_lowercase());
        if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) && e.path().is_file() {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

/// An image's size from its header.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?
        .with_guessed_format()
        .map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    if reader.format().is_none() {
        return Err(Error::Image { path: path.to_path_buf(), message: "not a PNG or JPEG image".into() });
    }
    reader.into_dimensions().map_err(|e| Error::Image { path: path.to_path_buf(), message: format!("cannot read the image header: {e}") })
}

impl StereoSequence {
    /// Opens `root` (see the module documentation): lists and pairs the frames, reads the
    /// camera and the poses, and checks every image's size from its header.
    pub fn open(root: impl AsRef<Path>, opts: &StereoOptions) -> Result<StereoSequence> {
        let root = root.as_ref().to_path_buf();
        if !root.is_dir() {
            return Err(ds(&root, "not a folder (a stereo sequence has left/, right/ and a camera file)"));
        }
        let (ldir, rdir) = (root.join("left"), root.join("right"));
        for d in [&ldir, &rdir] {
            if !d.is_dir() {
                return Err(ds(d, "missing: a stereo sequence has left/ and right/ image folders paired by file name"));
            }
        }
        let names = image_names(&ldir)?;
        if names.is_empty() {
            return Err(ds(&ldir, "no frames (no PNG or JPEG images)"));
        }
        for n in &names {
            if !rdir.join(n).is_file() {
                return Err(ds(&rdir.join(n), format!("missing right image for left/{n} (left/ and right/ pair images by file name)")));
            }
        }
        let (w, h) = image_size(&ldir.join(&names[0]))?;
        let camera_file = match &opts.camera {
            Some(p) => p.clone(),
            None => [root.join("camera.txt"), root.join("calib.txt")]
                .into_iter()
                .find(|p| p.is_file())
                .ok_or_else(|| ds(&root, "no camera file: camera.txt (fx fy cx cy width height baseline) or Middlebury calib.txt"))?,
        };
        let camera = read_camera(&camera_file, (w, h))?;
        let k = camera.intrinsics;
        for n in &names {
            for p in [ldir.join(n), rdir.join(n)] {
                let s = image_size(&p)?;
                if s != (k.width, k.height) {
                    return Err(ds(&p, format!("the image is {}x{}, the camera ({}) {}x{}", s.0, s.1, camera_file.display(), k.width, k.height)));
                }
            }
        }
        let poses_file = match &opts.poses {
            Some(p) => Some(p.clone()),
            None => Some(root.join("poses.txt")).filter(|p| p.is_file()),
        };
        let poses = match &poses_file {
            Some(p) => {
                let t = read_tum(p)?;
                if t.len() != names.len() {
                    return Err(ds(p, format!("{} poses for {} frames: a poses file has one line per frame, in name order", t.len(), names.len())));
                }
                Some(t)
            }
            None => None,
        };
        let frames = names
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let stem = Path::new(n).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                let timestamp = match &poses {
                    Some(t) => t[i].timestamp,
                    None => stem.parse::<f64>().ok().filter(|t| t.is_finite()).unwrap_or(i as f64 / 30.0),
                };
                StereoFrameInfo { name: n.clone(), left: ldir.join(n), right: rdir.join(n), timestamp, pose: poses.as_ref().map(|t| t[i].pose) }
            })
            .collect();
        Ok(StereoSequence { root, camera, camera_file, poses_file, frames })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Loads frame `i`'s pair.
    pub fn load(&self, i: usize) -> Result<(RgbImage, RgbImage)> {
        let f = &self.frames[i];
        let (l, r) = (load_rgb(&f.left)?, load_rgb(&f.right)?);
        let k = self.camera.intrinsics;
        for (img, p) in [(&l, &f.left), (&r, &f.right)] {
            if (img.width as u32, img.height as u32) != (k.width, k.height) {
                return Err(ds(p, format!("the image is {}x{}, the camera {}x{}", img.width, img.height, k.width, k.height)));
            }
        }
        Ok((l, r))
    }

    /// The poses file's trajectory (empty without one).
    pub fn ground_truth(&self) -> Vec<StampedPose> {
        self.frames.iter().filter_map(|f| f.pose.map(|pose| StampedPose { timestamp: f.timestamp, pose })).collect()
    }
}

/// Reads a `camera.txt` (which must give the baseline) or a Middlebury `calib.txt` (recognised
/// by its `cam0=` line); `size` is the images' (a calib.txt without a size takes it).
pub fn read_camera(path: &Path, size: (u32, u32)) -> Result<StereoCamera> {
    let text = std::fs::read_to_string(path).map_err(|e| ds(path, format!("cannot read the camera file: {e}")))?;
    if text.lines().any(|l| l.trim_start().starts_with("cam0")) {
        let mut calib = read_middlebury_calib(path)?;
        calib.width.get_or_insert(size.0);
        calib.height.get_or_insert(size.1);
        let intrinsics = calib_intrinsics(&calib).map_err(|e| ds(path, e.to_string()))?;
        return Ok(StereoCamera { intrinsics, baseline: calib.baseline, doffs: calib.doffs });
    }
    let cam = read_camera_file(path)?;
    let baseline = cam.baseline.ok_or_else(|| ds(path, "no 'baseline' (metres): a stereo sequence's camera file needs one"))?;
    Ok(StereoCamera { intrinsics: cam.intrinsics, baseline, doffs: 0.0 })
}
