//! A reconstruction's input folder, whichever kind: a stereo video ([`StereoSequence`]: left and
//! right images, a stereo camera, optional poses) or a TUM RGB-D sequence ([`RgbdSequence`]:
//! depth, optional colour and poses), with what a run needs of each frame (name, timestamp,
//! pose) and the frames loaded ([`InputFrame`]).

use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::fusion::camera::{Intrinsics, Pose};
use crate::fusion::rgbd::{RgbdFrame, RgbdOptions, RgbdSequence};
use crate::fusion::sequence::{StereoCamera, StereoOptions, StereoSequence};
use crate::fusion::trajectory::StampedPose;
use crate::io::RgbImage;

/// A sequence folder.
pub enum Input {
    /// A rectified stereo video: the network makes each frame's depth.
    Stereo(StereoSequence),
    /// An RGB-D sequence: the camera's depth.
    Rgbd(RgbdSequence),
}

/// One frame of an [`Input`], loaded.
pub enum InputFrame {
    Stereo { left: RgbImage, right: RgbImage },
    Rgbd(RgbdFrame),
}

impl Input {
    /// A stereo video folder (see [`StereoSequence::open`]).
    pub fn stereo(root: impl AsRef<Path>, camera: Option<PathBuf>, poses: Option<PathBuf>) -> Result<Input> {
        Ok(Input::Stereo(StereoSequence::open(root, &StereoOptions { camera, poses })?))
    }

    /// A TUM RGB-D folder (see [`RgbdSequence::open`]).
    pub fn rgbd(root: impl AsRef<Path>, opts: &RgbdOptions) -> Result<Input> {
        Ok(Input::Rgbd(RgbdSequence::open(root, opts)?))
    }

    pub fn len(&self) -> usize {
        match self {
            Input::Stereo(s) => s.len(),
            Input::Rgbd(s) => s.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The intrinsics of the (left or depth) images.
    pub fn intrinsics(&self) -> Intrinsics {
        match self {
            Input::Stereo(s) => s.camera.intrinsics,
            Input::Rgbd(s) => s.camera.intrinsics,
        }
    }

    /// The stereo camera (baseline, doffs), for a stereo video.
    pub fn stereo_camera(&self) -> Option<&StereoCamera> {
        match self {
            Input::Stereo(s) => Some(&s.camera),
            Input::Rgbd(_) => None,
        }
    }

    pub fn root(&self) -> &Path {
        match self {
            Input::Stereo(s) => &s.root,
            Input::Rgbd(s) => &s.root,
        }
    }

    /// The folder's poses of the frames that have one (empty when it has none).
    pub fn ground_truth(&self) -> Vec<StampedPose> {
        match self {
            Input::Stereo(s) => s.ground_truth(),
            Input::Rgbd(s) => s.trajectory(),
        }
    }

    /// Frame `i`'s name (the image's file stem; an RGB-D frame's timestamp, 6 decimals).
    pub fn name(&self, i: usize) -> String {
        match self {
            Input::Stereo(s) => Path::new(&s.frames[i].name).file_stem().map(|x| x.to_string_lossy().into_owned()).unwrap_or_default(),
            Input::Rgbd(s) => format!("{:.6}", s.frames[i].timestamp),
        }
    }

    pub fn timestamp(&self, i: usize) -> f64 {
        match self {
            Input::Stereo(s) => s.frames[i].timestamp,
            Input::Rgbd(s) => s.frames[i].timestamp,
        }
    }

    /// Frame `i`'s pose in the folder, if it has one.
    pub fn pose(&self, i: usize) -> Option<Pose> {
        match self {
            Input::Stereo(s) => s.frames[i].pose,
            Input::Rgbd(s) => s.frames[i].pose,
        }
    }

    /// Reads frame `i`'s files.
    pub fn load(&self, i: usize) -> Result<InputFrame> {
        Ok(match self {
            Input::Stereo(s) => {
                let (left, right) = s.load(i)?;
                InputFrame::Stereo { left, right }
            }
            Input::Rgbd(s) => InputFrame::Rgbd(s.frame(i)?),
        })
    }
}
