//! Disparity, depth, occlusion and point-cloud files.
//!
//! In memory a disparity or depth map is a [`FloatMap`]: row-major floats, row 0 at the top.
//! A pixel is *valid* when its value is finite and greater than zero
//! ([`is_valid_disparity`]); readers return `+inf` for pixels their format marks invalid
//! (0 in KITTI PNGs, `inf` in Middlebury PFMs) and writers store any invalid pixel as their
//! format's invalid marker.
//!
//! Formats:
//! * PFM ([`read_pfm`], [`write_pfm_map`]): `Pf` (grey) or `PF` (colour) header, then
//!   `width height`, then a scale whose sign gives the byte order (negative: little-endian),
//!   then 32-bit floats with the rows stored bottom-up. Written little-endian (scale -1).
//! * KITTI disparity PNG ([`read_kitti_disparity`], [`write_kitti_disparity`]): 16-bit grey,
//!   value = round(d * 256) clamped to 1..=65535, 0 = invalid.
//! * Depth PNG ([`write_depth_png_mm`]): 16-bit grey, millimetres, 0 = invalid, saturating
//!   at 65535 mm. Float depth (metres) is written as PFM ([`write_depth_pfm`]).
//! * Colour-mapped disparity ([`write_disparity_color`]): 8-bit RGB PNG through the Turbo
//!   colour map, invalid pixels black.
//! * Occlusion probability ([`write_probability_png`]): 8-bit grey, round(p * 255).
//! * Point cloud ([`write_point_cloud_ply`]): PLY, binary little-endian or ASCII.

use super::image::{to_u8, RgbImage};
pub use super::ply::PlyFormat;
use super::ply::write_points_ply;
use super::write_bytes_atomic;
use crate::error::{Error, Result};
use image::codecs::png::PngEncoder;
use image::{DynamicImage, ExtendedColorType, ImageEncoder};
use std::path::Path;

/// A single-channel float map (disparity in pixels, depth in metres, a probability), row-major
/// with row 0 at the top: the value at column `x`, row `y` is `data[y * width + x]`.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl FloatMap {
    /// A map from its values; fails when `data.len() != width * height`.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<FloatMap> {
        if data.len() != width * height {
            return Err(Error::InvalidArgument(format!(
                "a {width}x{height} map needs {} values, got {}",
                width * height,
                data.len()
            )));
        }
        Ok(FloatMap { width, height, data })
    }

    pub fn filled(width: usize, height: usize, value: f32) -> FloatMap {
        FloatMap { width, height, data: vec![value; width * height] }
    }

    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Per-pixel validity ([`is_valid_disparity`]).
    pub fn valid_mask(&self) -> Vec<bool> {
        self.data.iter().map(|&d| is_valid_disparity(d)).collect()
    }

    /// (min, max) over valid pixels, or `None` when there is none.
    pub fn valid_range(&self) -> Option<(f32, f32)> {
        let mut r: Option<(f32, f32)> = None;
        for &d in &self.data {
            if is_valid_disparity(d) {
                r = Some(match r {
                    None => (d, d),
                    Some((lo, hi)) => (lo.min(d), hi.max(d)),
                });
            }
        }
        r
    }
}

/// A disparity (or depth) value is valid when it is finite and greater than zero.
pub fn is_valid_disparity(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

fn image_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Image { path: path.to_path_buf(), message: message.into() }
}

// ------------------------------------------------------------------------------------ PFM

/// The contents of a PFM file: `channels` is 1 (`Pf`) or 3 (`PF`); `data` is row-major with
/// row 0 at the top (the file's bottom-up order is undone), channels interleaved.
#[derive(Clone, Debug, PartialEq)]
pub struct PfmImage {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<f32>,
}

/// Reads a PFM file, in either byte order.
pub fn read_pfm(path: impl AsRef<Path>) -> Result<PfmImage> {
    let path = path.as_ref();
    let io_err = |e| Error::Io { path: path.to_path_buf(), source: e };
    // a file larger than the largest image's data is refused before it is read
    let len = std::fs::metadata(path).map_err(io_err)?.len();
    let most = 12 * super::image::MAX_IMAGE_PIXELS + 256;
    if len > most {
        return Err(image_err(path, format!("{len} bytes, over the largest PFM this reads ({most} bytes: {} Mpx of colour)", super::image::MAX_IMAGE_PIXELS as f64 / 1e6)));
    }
    let bytes = std::fs::read(path).map_err(io_err)?;
    let img = parse_pfm(&bytes).map_err(|m| image_err(path, format!("not a valid PFM file: {m}")))?;
    super::image::check_image_size(path, img.width as u32, img.height as u32)?;
    Ok(img)
}

/// Parses PFM bytes (see [`read_pfm`]).
pub fn parse_pfm(bytes: &[u8]) -> std::result::Result<PfmImage, String> {
    // Header: four whitespace-separated tokens (magic, width, height, scale), then exactly one
    // whitespace byte, then the data.
    let mut pos = 0;
    let mut tokens: Vec<String> = Vec::with_capacity(4);
    while tokens.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
            if pos - start > 64 {
                return Err("header token too long".into());
            }
        }
        if start == pos {
            return Err("truncated header".into());
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    if pos >= bytes.len() {
        return Err("no data after the header".into());
    }
    pos += 1; // the single whitespace byte ending the header
    let channels = match tokens[0].as_str() {
        "Pf" => 1,
        "PF" => 3,
        t => return Err(format!("magic is '{t}', expected 'Pf' or 'PF'")),
    };
    let width: usize = tokens[1].parse().map_err(|_| format!("bad width '{}'", tokens[1]))?;
    let height: usize = tokens[2].parse().map_err(|_| format!("bad height '{}'", tokens[2]))?;
    let scale: f32 = tokens[3].parse().map_err(|_| format!("bad scale '{}'", tokens[3]))?;
    if !scale.is_finite() || scale == 0.0 {
        return Err(format!("scale must be a non-zero number, got '{}'", tokens[3]));
    }
    let little = scale < 0.0;
    let n = width
        .checked_mul(height)
        .and_then(|v| v.checked_mul(channels))
        .ok_or("size overflows")?;
    let need = n.checked_mul(4).ok_or("size overflows")?;
    let body = &bytes[pos..];
    if body.len() < need {
        return Err(format!(
            "{width}x{height}x{channels} needs {need} bytes of data, file has {}",
            body.len()
        ));
    }
    let row = width * channels;
    let mut data = vec![0f32; n];
    for (i, chunk) in body[..need].chunks_exact(4).enumerate() {
        let b = [chunk[0], chunk[1], chunk[2], chunk[3]];
        let v = if little { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) };
        // file row r (counted from the bottom) is image row height - 1 - r
        let (r, c) = (i / row, i % row);
        data[(height - 1 - r) * row + c] = v;
    }
    Ok(PfmImage { width, height, channels, data })
}

/// Encodes a PFM (little-endian, rows bottom-up).
pub fn encode_pfm(img: &PfmImage) -> Vec<u8> {
    let magic = if img.channels == 3 { "PF" } else { "Pf" };
    let mut out = format!("{magic}\n{} {}\n-1\n", img.width, img.height).into_bytes();
    let row = img.width * img.channels;
    out.reserve(img.data.len() * 4);
    for r in (0..img.height).rev() {
        for &v in &img.data[r * row..(r + 1) * row] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Writes a PFM (1 or 3 channels), little-endian.
pub fn write_pfm(path: impl AsRef<Path>, img: &PfmImage) -> Result<()> {
    let path = path.as_ref();
    if img.channels != 1 && img.channels != 3 {
        return Err(Error::InvalidArgument(format!("PFM holds 1 or 3 channels, not {}", img.channels)));
    }
    if img.data.len() != img.width * img.height * img.channels {
        return Err(Error::InvalidArgument("PFM data length does not match its size".into()));
    }
    write_bytes_atomic(path, &encode_pfm(img))
}

/// Reads a PFM as a single-channel map (the first channel of a colour `PF`).
pub fn read_pfm_map(path: impl AsRef<Path>) -> Result<FloatMap> {
    let p = read_pfm(path)?;
    let data = if p.channels == 1 { p.data } else { p.data.iter().step_by(p.channels).copied().collect() };
    Ok(FloatMap { width: p.width, height: p.height, data })
}

/// Writes a map as a grey `Pf` PFM (values as they are: invalid pixels stay `inf`).
pub fn write_pfm_map(path: impl AsRef<Path>, map: &FloatMap) -> Result<()> {
    write_pfm(path, &PfmImage { width: map.width, height: map.height, channels: 1, data: map.data.clone() })
}

/// Writes a depth map in metres as PFM (invalid pixels `inf`).
pub fn write_depth_pfm(path: impl AsRef<Path>, depth_m: &FloatMap) -> Result<()> {
    write_pfm_map(path, depth_m)
}

// ------------------------------------------------------------------------------------ PNG

fn encode_png(path: &Path, w: usize, h: usize, buf: &[u8], color: ExtendedColorType) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(buf, w as u32, h as u32, color)
        .map_err(|e| image_err(path, format!("cannot encode PNG: {e}")))?;
    Ok(out)
}

pub(crate) fn write_png16(path: &Path, w: usize, h: usize, values: &[u16]) -> Result<()> {
    let bytes = encode_png(path, w, h, bytemuck::cast_slice(values), ExtendedColorType::L16)?;
    write_bytes_atomic(path, &bytes)
}

fn write_png8(path: &Path, w: usize, h: usize, values: &[u8], color: ExtendedColorType) -> Result<()> {
    let bytes = encode_png(path, w, h, values, color)?;
    write_bytes_atomic(path, &bytes)
}

/// Reads a KITTI disparity PNG (16-bit grey, value / 256; 0 becomes `+inf`, invalid).
pub fn read_kitti_disparity(path: impl AsRef<Path>) -> Result<FloatMap> {
    let path = path.as_ref();
    kitti_disparity_of(super::image::open_image(path)?, path)
}

/// A decoded image as [`read_kitti_disparity`] reads it (`path` names it in errors).
pub fn kitti_disparity_of(img: DynamicImage, path: &Path) -> Result<FloatMap> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = match img {
        DynamicImage::ImageLuma16(b) => b.into_raw(),
        other => {
            return Err(image_err(
                path,
                format!("expected a 16-bit grey PNG (KITTI disparity, value x 256), found {:?}", other.color()),
            ))
        }
    };
    let data = raw.iter().map(|&v| if v == 0 { f32::INFINITY } else { v as f32 / 256.0 }).collect();
    Ok(FloatMap { width: w, height: h, data })
}

/// The KITTI 16-bit value of a disparity: round(d * 256) clamped to 1..=65535, 0 if invalid.
pub fn kitti_value(d: f32) -> u16 {
    if is_valid_disparity(d) {
        (d as f64 * 256.0).round().clamp(1.0, 65535.0) as u16
    } else {
        0
    }
}

/// Writes a disparity as a KITTI 16-bit PNG (see [`kitti_value`]).
pub fn write_kitti_disparity(path: impl AsRef<Path>, disp: &FloatMap) -> Result<()> {
    let values: Vec<u16> = disp.data.iter().map(|&d| kitti_value(d)).collect();
    write_png16(path.as_ref(), disp.width, disp.height, &values)
}

/// Reads a disparity by extension: `.pfm` as PFM, anything else as a KITTI 16-bit PNG.
pub fn read_disparity(path: impl AsRef<Path>) -> Result<FloatMap> {
    let path = path.as_ref();
    let is_pfm = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("pfm"));
    if is_pfm {
        read_pfm_map(path)
    } else {
        read_kitti_disparity(path)
    }
}

// ---------------------------------------------------------------------------------- depth

/// A rectified stereo camera: focal length in pixels, baseline in metres, principal point
/// in pixels (`None`: the image centre, ((width - 1) / 2, (height - 1) / 2)), and the
/// Middlebury `doffs` (x-offset of the two principal points, in pixels, 0 for most rigs):
/// depth = focal * baseline / (disparity + doffs).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Camera {
    pub focal_px: f32,
    pub baseline_m: f32,
    pub cx: Option<f32>,
    pub cy: Option<f32>,
    pub doffs: f32,
}

impl Camera {
    pub fn new(focal_px: f32, baseline_m: f32) -> Camera {
        Camera { focal_px, baseline_m, cx: None, cy: None, doffs: 0.0 }
    }

    /// Depth in metres of a disparity, `None` when the disparity is invalid.
    pub fn depth(&self, d: f32) -> Option<f32> {
        if !is_valid_disparity(d) {
            return None;
        }
        let z = self.focal_px * self.baseline_m / (d + self.doffs);
        (z.is_finite() && z > 0.0).then_some(z)
    }

    /// Principal point for an image of the given size.
    pub fn principal_point(&self, width: usize, height: usize) -> (f32, f32) {
        (
            self.cx.unwrap_or((width as f32 - 1.0) / 2.0),
            self.cy.unwrap_or((height as f32 - 1.0) / 2.0),
        )
    }
}

/// Depth in metres from disparity; invalid pixels are `+inf`.
pub fn disparity_to_depth(disp: &FloatMap, cam: &Camera) -> FloatMap {
    let data = disp.data.iter().map(|&d| cam.depth(d).unwrap_or(f32::INFINITY)).collect();
    FloatMap { width: disp.width, height: disp.height, data }
}

/// The 16-bit millimetre value of a depth in metres: round(z * 1000) clamped to 1..=65535
/// (saturating at 65.535 m), 0 if invalid.
pub fn depth_mm_value(z: f32) -> u16 {
    if is_valid_disparity(z) {
        (z as f64 * 1000.0).round().clamp(1.0, 65535.0) as u16
    } else {
        0
    }
}

/// Writes a depth map (metres) as a 16-bit PNG in millimetres (see [`depth_mm_value`]).
pub fn write_depth_png_mm(path: impl AsRef<Path>, depth_m: &FloatMap) -> Result<()> {
    let values: Vec<u16> = depth_m.data.iter().map(|&z| depth_mm_value(z)).collect();
    write_png16(path.as_ref(), depth_m.width, depth_m.height, &values)
}

// ------------------------------------------------------------------------------ colour map

/// Turbo (A. Mikhailov, Google, 2019), from its published polynomial approximation,
/// tabulated at 256 levels at compile time. Index 0 is the low end (dark blue), 255 the high
/// end (dark red).
pub const TURBO: [[u8; 3]; 256] = build_turbo();

const fn turbo_channel(x: f64, c: [f64; 6]) -> u8 {
    let x2 = x * x;
    let x3 = x2 * x;
    let v = c[0] + c[1] * x + c[2] * x2 + c[3] * x3 + c[4] * x2 * x2 + c[5] * x2 * x3;
    let v = if v < 0.0 { 0.0 } else if v > 1.0 { 1.0 } else { v };
    (v * 255.0 + 0.5) as u8
}

const fn build_turbo() -> [[u8; 3]; 256] {
    const R: [f64; 6] = [0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943];
    const G: [f64; 6] = [0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604];
    const B: [f64; 6] = [0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973];
    let mut t = [[0u8; 3]; 256];
    let mut i = 0;
    while i < 256 {
        let x = i as f64 / 255.0;
        t[i] = [turbo_channel(x, R), turbo_channel(x, G), turbo_channel(x, B)];
        i += 1;
    }
    t
}

/// Colour-maps a disparity through [`TURBO`]: `range` (low, high) maps linearly onto the
/// table, values outside are clamped; `None` uses the valid pixels' (min, max). Invalid
/// pixels are black. Returns RGB8 bytes (HWC) and the range used (`(0, 0)` when no pixel is
/// valid and no range was given).
pub fn colorize_disparity(disp: &FloatMap, range: Option<(f32, f32)>) -> (Vec<u8>, (f32, f32)) {
    let (lo, hi) = range.or_else(|| disp.valid_range()).unwrap_or((0.0, 0.0));
    let span = hi - lo;
    let mut out = Vec::with_capacity(disp.data.len() * 3);
    for &d in &disp.data {
        if !is_valid_disparity(d) {
            out.extend_from_slice(&[0, 0, 0]);
            continue;
        }
        let t = if span > 0.0 { ((d - lo) / span).clamp(0.0, 1.0) } else { 0.0 };
        out.extend_from_slice(&TURBO[(t * 255.0).round() as usize]);
    }
    (out, (lo, hi))
}

/// Writes the colour-mapped disparity as an RGB PNG (see [`colorize_disparity`]) and returns
/// the value range used, for printing.
pub fn write_disparity_color(path: impl AsRef<Path>, disp: &FloatMap, range: Option<(f32, f32)>) -> Result<(f32, f32)> {
    let (rgb, used) = colorize_disparity(disp, range);
    write_png8(path.as_ref(), disp.width, disp.height, &rgb, ExtendedColorType::Rgb8)?;
    Ok(used)
}

/// Writes a map of values in [0, 1] (an occlusion probability, a confidence) as 8-bit grey:
/// round(clamp(p, 0, 1) * 255), NaN as 0.
pub fn write_probability_png(path: impl AsRef<Path>, prob: &FloatMap) -> Result<()> {
    let values: Vec<u8> = prob.data.iter().map(|&p| to_u8(p)).collect();
    write_png8(path.as_ref(), prob.width, prob.height, &values, ExtendedColorType::L8)
}

/// Writes an 8-bit RGB image (for example an error map made by the caller).
pub fn write_rgb8_png(path: impl AsRef<Path>, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    if rgb.len() != width * height * 3 {
        return Err(Error::InvalidArgument("RGB buffer length does not match the image size".into()));
    }
    write_png8(path.as_ref(), width, height, rgb, ExtendedColorType::Rgb8)
}

// ---------------------------------------------------------------------------- point cloud

/// Writes a point cloud from a disparity: one vertex per valid pixel (invalid or zero
/// disparity is skipped), at z = focal * baseline / (d + doffs), x = (u - cx) z / focal,
/// y = (v - cy) z / focal, in metres in the left camera's frame (x right, y down, z
/// forward), with the pixel's colour from `color` when given (it must have the disparity's
/// size). Returns the number of vertices written.
pub fn write_point_cloud_ply(
    path: impl AsRef<Path>,
    disp: &FloatMap,
    color: Option<&RgbImage>,
    cam: &Camera,
    format: PlyFormat,
) -> Result<usize> {
    let path = path.as_ref();
    if let Some(c) = color {
        if c.width != disp.width || c.height != disp.height {
            return Err(Error::InvalidArgument(format!(
                "point cloud colours are {}x{} but the disparity is {}x{}",
                c.width, c.height, disp.width, disp.height
            )));
        }
    }
    if !(cam.focal_px.is_finite() && cam.focal_px > 0.0 && cam.baseline_m.is_finite() && cam.baseline_m > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "focal ({}) and baseline ({}) must be positive",
            cam.focal_px, cam.baseline_m
        )));
    }
    let (cx, cy) = cam.principal_point(disp.width, disp.height);
    let mut verts: Vec<([f32; 3], [u8; 3])> = Vec::new();
    for v in 0..disp.height {
        for u in 0..disp.width {
            let Some(z) = cam.depth(disp.get(u, v)) else { continue };
            let x = (u as f32 - cx) * z / cam.focal_px;
            let y = (v as f32 - cy) * z / cam.focal_px;
            let rgb = color.map(|c| c.pixel_u8(u, v)).unwrap_or([0, 0, 0]);
            verts.push(([x, y, z], rgb));
        }
    }
    let n = verts.len();
    let positions: Vec<[f32; 3]> = verts.iter().map(|v| v.0).collect();
    let colors: Vec<[u8; 3]> = if color.is_some() { verts.iter().map(|v| v.1).collect() } else { Vec::new() };
    write_points_ply(path, &positions, &[], &colors, format, "drnet-wgpu point cloud, metres, left camera frame (x right, y down, z forward)")?;
    Ok(n)
}
