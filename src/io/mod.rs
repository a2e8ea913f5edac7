//! File formats: stereo images in, disparity / depth / occlusion / point clouds out.
//!
//! * [`image`]: loading a stereo image (PNG or JPEG, 8 or 16 bit, grey, RGB or RGBA) as RGB
//!   floats in [0, 1], and grey masks.
//! * [`disparity`]: PFM and KITTI 16-bit PNG disparity, depth as 16-bit PNG (mm) or PFM,
//!   colour-mapped disparity, occlusion probability and coloured PLY point clouds.
//! * [`ply`]: binary PLY meshes ([`Mesh`]) and point clouds out, a tolerant PLY reader (what
//!   Open3D, MeshLab and Blender write).
//! * [`calib`]: Middlebury / ETH3D `calib.txt`.
//!
//! Every writer goes through [`write_atomic`]: the bytes are written to a temporary file in
//! the destination folder, which is renamed over the destination only once everything was
//! written, so a failed or interrupted write never leaves a half-written output file.

pub mod calib;
pub mod disparity;
pub mod image;
pub mod mesh;
pub mod ply;

pub use self::disparity::{
    colorize_disparity, depth_mm_value, disparity_to_depth, encode_pfm, is_valid_disparity, kitti_value,
    parse_pfm, read_disparity, read_kitti_disparity, read_pfm, read_pfm_map, write_depth_pfm,
    write_depth_png_mm, write_disparity_color, write_kitti_disparity, write_probability_png, write_pfm,
    write_pfm_map, write_point_cloud_ply, write_rgb8_png, Camera, FloatMap, PfmImage, PlyFormat, TURBO,
};
pub use self::mesh::Mesh;
pub use self::image::{check_image_size, check_same_size, decode_rgb, image_size, load_gray8, load_rgb, RgbImage, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE};
pub use self::ply::{parse_ply, read_ply, write_mesh_ply, write_points_ply};

use crate::error::{Error, Result};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Prefix of the temporary files made by [`write_atomic`] (followed by the destination's
/// file name, the process id and a counter).
pub const TEMP_PREFIX: &str = ".drnet-tmp-";

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Removes the temporary file on drop unless the write was committed (covers early returns
/// and panics inside the writer closure).
struct TempGuard {
    path: PathBuf,
    armed: bool,
}

impl Drop for TempGuard {
    fn drop(&mut self) {
        if self.armed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source }
}

/// Writes a file atomically: `write` fills a buffered writer on a temporary file in the same
/// folder as `path` (so the final rename never crosses file systems), which then replaces
/// `path`. On any error - the folder cannot be written, `write` fails, the flush or rename
/// fails - the temporary file is removed, `path` is left as it was, and the error names
/// `path`. (The data is not fsync'ed: this protects against partial files from errors and
/// crashes of this process, not against power loss.)
pub fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let name = path
        .file_name()
        .ok_or_else(|| Error::InvalidArgument(format!("output path '{}' has no file name", path.display())))?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(
        "{TEMP_PREFIX}{}-{}-{n}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| io_err(path, e))?;
    let mut guard = TempGuard { path: tmp.clone(), armed: true };
    let mut w = BufWriter::new(file);
    write(&mut w).map_err(|e| io_err(path, e))?;
    w.flush().map_err(|e| io_err(path, e))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))?;
    guard.armed = false;
    Ok(())
}

/// [`write_atomic`] for a byte buffer that is already complete.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}
