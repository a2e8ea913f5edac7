//! Stereo image loading.

use crate::error::{Error, Result};
use image::DynamicImage;
use std::path::Path;

/// An RGB image as floats in [0, 1], row-major, interleaved (HWC): the value of channel `c`
/// at column `x`, row `y` (row 0 at the top) is `data[(y * width + x) * 3 + c]`.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl RgbImage {
    /// An image from interleaved RGB values in [0, 1]; the length must be `3 * width * height`.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<RgbImage> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidArgument(format!("empty image ({width}x{height})")));
        }
        if data.len() != width * height * 3 {
            return Err(Error::InvalidArgument(format!(
                "{} values for a {width}x{height} RGB image ({} expected)",
                data.len(),
                width * height * 3
            )));
        }
        Ok(RgbImage { width, height, data })
    }

    /// From interleaved 8-bit RGB bytes (value / 255).
    pub fn from_rgb8(width: usize, height: usize, bytes: &[u8]) -> Result<RgbImage> {
        RgbImage::new(width, height, bytes.iter().map(|b| *b as f32 / 255.0).collect())
    }

    /// From any `image` crate image (8/16-bit, grey or colour; alpha dropped).
    pub fn from_dynamic(img: &DynamicImage) -> Result<RgbImage> {
        let rgb = img.to_rgb32f();
        RgbImage::new(rgb.width() as usize, rgb.height() as usize, rgb.into_raw())
    }

    /// An image of the given size filled with one colour.
    pub fn filled(width: usize, height: usize, rgb: [f32; 3]) -> RgbImage {
        let mut data = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            data.extend_from_slice(&rgb);
        }
        RgbImage { width, height, data }
    }

    /// The colour of pixel (x, y).
    pub fn pixel(&self, x: usize, y: usize) -> [f32; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// The colour of pixel (x, y) as 8-bit values (rounded, clamped).
    pub fn pixel_u8(&self, x: usize, y: usize) -> [u8; 3] {
        let p = self.pixel(x, y);
        [to_u8(p[0]), to_u8(p[1]), to_u8(p[2])]
    }

    /// Planar (CHW) copy of the data: all red values, then green, then blue.
    pub fn to_planar(&self) -> Vec<f32> {
        let n = self.width * self.height;
        let mut out = vec![0.0; n * 3];
        for i in 0..n {
            for c in 0..3 {
                out[c * n + i] = self.data[i * 3 + c];
            }
        }
        out
    }
}

pub(crate) fn to_u8(v: f32) -> u8 {
    if v.is_nan() {
        0
    } else {
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    }
}

/// The largest image side any reader here decodes, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// The most pixels any reader here decodes (64 Mi px: an 8K frame is 33 Mpx); as RGB floats
/// such an image takes 768 MiB of host memory.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 26;

/// Checks an image's size, read from its header, against [`MAX_IMAGE_SIDE`] and
/// [`MAX_IMAGE_PIXELS`]: a larger one is refused before any of it is decoded.
pub fn check_image_size(path: &Path, w: u32, h: u32) -> Result<()> {
    let px = w as u64 * h as u64;
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE || px > MAX_IMAGE_PIXELS {
        return Err(Error::Image {
            path: path.to_path_buf(),
            message: format!(
                "the image is {w}x{h} ({:.1} Mpx), over the largest this reads ({MAX_IMAGE_SIDE} px a side, {:.1} Mpx; \
                 decoded as floats it would take {}); scale it down first",
                px as f64 / 1e6,
                MAX_IMAGE_PIXELS as f64 / 1e6,
                crate::error::mib(px * 12)
            ),
        });
    }
    Ok(())
}

/// An image reader with its format guessed from the contents; `path` names the file in errors.
fn guessed<R: std::io::BufRead + std::io::Seek>(reader: image::ImageReader<R>, path: &Path) -> Result<image::ImageReader<R>> {
    let reader = reader.with_guessed_format().map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    if reader.format().is_none() {
        return Err(Error::Image {
            path: path.to_path_buf(),
            message: "not a PNG or JPEG image (unrecognised file contents)".into(),
        });
    }
    Ok(reader)
}

fn reader(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>> {
    guessed(image::ImageReader::open(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?, path)
}

fn bytes_reader<'a>(bytes: &'a [u8], path: &Path) -> Result<image::ImageReader<std::io::Cursor<&'a [u8]>>> {
    guessed(image::ImageReader::new(std::io::Cursor::new(bytes)), path)
}

/// The (width, height) a reader's header gives, checked against the size limits.
fn header_size<R: std::io::BufRead + std::io::Seek>(reader: image::ImageReader<R>, path: &Path) -> Result<(u32, u32)> {
    let (w, h) = reader.into_dimensions().map_err(|e| Error::Image {
        path: path.to_path_buf(),
        message: format!("cannot read image header: {e}"),
    })?;
    check_image_size(path, w, h)?;
    Ok((w, h))
}

/// Decodes a reader whose header passed [`header_size`], with the decoder held to the same
/// limits (in case the header is not what the decoder then reads).
fn decode<R: std::io::BufRead + std::io::Seek>(mut reader: image::ImageReader<R>, path: &Path) -> Result<DynamicImage> {
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    // 16-bit RGBA, the widest format these files hold
    limits.max_alloc = Some(MAX_IMAGE_PIXELS * 8);
    reader.limits(limits);
    reader.decode().map_err(|e| Error::Image {
        path: path.to_path_buf(),
        message: format!("cannot decode image: {e}"),
    })
}

/// An image's (width, height) from its header, without decoding it, checked against the
/// size limits ([`check_image_size`]).
pub fn image_size(path: impl AsRef<Path>) -> Result<(u32, u32)> {
    let path = path.as_ref();
    header_size(reader(path)?, path)
}

/// [`image_size`] of a file's bytes (`path` names it in errors).
pub fn image_size_of(bytes: &[u8], path: &Path) -> Result<(u32, u32)> {
    header_size(bytes_reader(bytes, path)?, path)
}

/// Decodes an image whose header passed [`image_size`] (with the decoder held to the same
/// limits, in case the header is not what the decoder then reads).
pub(crate) fn open_image(path: &Path) -> Result<DynamicImage> {
    image_size(path)?;
    decode(reader(path)?, path)
}

/// [`open_image`] of a file's bytes (`path` names it in errors): what every image reader here
/// decodes, for a caller holding the bytes (and the readers' fuzz tests).
pub fn decode_image(bytes: &[u8], path: &Path) -> Result<DynamicImage> {
    image_size_of(bytes, path)?;
    decode(bytes_reader(bytes, path)?, path)
}

/// Loads a PNG or JPEG (8 or 16 bit; grey, grey+alpha, RGB or RGBA; alpha is dropped, grey
/// is replicated to three channels) as RGB floats in [0, 1] (8-bit values / 255, 16-bit
/// values / 65535). A missing or unreadable file is [`Error::Io`]; a file that is not a
/// decodable image is [`Error::Image`]; both name the path.
pub fn load_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    Ok(rgb_of(&open_image(path.as_ref())?))
}

/// [`load_rgb`] of a file's bytes already in memory (a browser's file), under the same size
/// limits; `name` stands for the path in errors.
pub fn decode_rgb(name: &str, bytes: &[u8]) -> Result<RgbImage> {
    Ok(rgb_of(&decode_image(bytes, Path::new(name))?))
}

/// A decoded image as [`load_rgb`] gives it.
pub fn rgb_of(img: &DynamicImage) -> RgbImage {
    let (width, height) = (img.width() as usize, img.height() as usize);
    let n = width * height;
    let mut data = Vec::with_capacity(n * 3);
    fn push<T: Copy>(data: &mut Vec<f32>, px: &[T], ch: usize, f: impl Fn(T) -> f32) {
        for p in px.chunks_exact(ch) {
            if ch >= 3 {
                data.extend_from_slice(&[f(p[0]), f(p[1]), f(p[2])]);
            } else {
                let v = f(p[0]);
                data.extend_from_slice(&[v, v, v]);
            }
        }
    }
    let s8 = |v: u8| v as f32 / 255.0;
    let s16 = |v: u16| v as f32 / 65535.0;
    let sf = |v: f32| v;
    match img {
        DynamicImage::ImageLuma8(b) => push(&mut data, b.as_raw(), 1, s8),
        DynamicImage::ImageLumaA8(b) => push(&mut data, b.as_raw(), 2, s8),
        DynamicImage::ImageRgb8(b) => push(&mut data, b.as_raw(), 3, s8),
        DynamicImage::ImageRgba8(b) => push(&mut data, b.as_raw(), 4, s8),
        DynamicImage::ImageLuma16(b) => push(&mut data, b.as_raw(), 1, s16),
        DynamicImage::ImageLumaA16(b) => push(&mut data, b.as_raw(), 2, s16),
        DynamicImage::ImageRgb16(b) => push(&mut data, b.as_raw(), 3, s16),
        DynamicImage::ImageRgba16(b) => push(&mut data, b.as_raw(), 4, s16),
        DynamicImage::ImageRgb32F(b) => push(&mut data, b.as_raw(), 3, sf),
        DynamicImage::ImageRgba32F(b) => push(&mut data, b.as_raw(), 4, sf),
        other => push(&mut data, other.to_rgb32f().as_raw(), 3, sf),
    }
    debug_assert_eq!(data.len(), n * 3);
    RgbImage { width, height, data }
}

/// Loads a single-channel 8-bit image (for example a Middlebury / ETH3D `mask0nocc.png`):
/// returns (width, height, values row-major). Colour images are rejected, 16-bit grey is
/// reduced to its high byte.
pub fn load_gray8(path: impl AsRef<Path>) -> Result<(usize, usize, Vec<u8>)> {
    let path = path.as_ref();
    gray8_of(open_image(path)?, path)
}

/// A decoded image as [`load_gray8`] gives it (`path` names it in errors).
pub fn gray8_of(img: DynamicImage, path: &Path) -> Result<(usize, usize, Vec<u8>)> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = match img {
        DynamicImage::ImageLuma8(b) => b.into_raw(),
        DynamicImage::ImageLumaA8(b) => b.into_raw().chunks_exact(2).map(|p| p[0]).collect(),
        DynamicImage::ImageLuma16(b) => b.into_raw().iter().map(|&v| (v >> 8) as u8).collect(),
        other => {
            return Err(Error::Image {
                path: path.to_path_buf(),
                message: format!("expected a grey mask image, found {:?}", other.color()),
            })
        }
    };
    Ok((w, h, data))
}

/// Checks that the two images of a stereo pair have the same size; the error names the right
/// image and gives both sizes.
pub fn check_same_size(left_path: &Path, left: &RgbImage, right_path: &Path, right: &RgbImage) -> Result<()> {
    if left.width == right.width && left.height == right.height {
        return Ok(());
    }
    Err(Error::Image {
        path: right_path.to_path_buf(),
        message: format!(
            "right image is {}x{} but left image {} is {}x{}; a stereo pair must have equal sizes",
            right.width,
            right.height,
            left_path.display(),
            left.width,
            left.height
        ),
    })
}
