//! The image boundary: upload of an RGB image (u8 or f32 in [0, 1]) into a storage buffer,
//! resizing to the network's size (when the engine runs at a scale, `Engine::with_scale`),
//! ImageNet normalisation and edge-replication padding (bottom / right) into the network's
//! 3-channel input map, and cropping a padded map back (resized to the image size) into a
//! compact buffer for reading back. Resizing is a triangle filter (linear interpolation when
//! enlarging, antialiased when shrinking; an exact copy at equal sizes). Kernel:
//! `shaders/image.wgsl`; CPU reference: `reference::image`.

use crate::gpu::shader::{Interface, Shader};
use crate::gpu::shader::wgsl_struct;
use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::tensor::{check_output, Chans};
use crate::gpu::tensor::{map_read_async, Shape, View};
use crate::ops::check::{poisoned, seeded, upload, Check, CheckOutput, Values};
use crate::ops::node::OpDecl;
use crate::reference;
pub use crate::spec::image::{padded_size, IMAGENET_MEAN, IMAGENET_STD, PAD_MULTIPLE};

/// Pixel format of uploaded images: interleaved RGB, row-major.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// 8 bits per channel; value = byte / 255.
    Rgb8,
    /// f32 per channel, in [0, 1].
    RgbF32,
}

/// A device buffer holding one RGB image of a fixed size and format.
pub struct ImageUpload {
    pub w: u32,
    pub h: u32,
    pub format: PixelFormat,
    buffer: wgpu::Buffer,
}

impl ImageUpload {
    pub fn new(gpu: &Gpu, w: u32, h: u32, format: PixelFormat) -> Result<ImageUpload> {
        if w == 0 || h == 0 {
            return Err(Error::InvalidArgument(format!("image of size {w}x{h}")));
        }
        let values = 3 * w as u64 * h as u64;
        let bytes = match format {
            PixelFormat::Rgb8 => values.next_multiple_of(4),
            PixelFormat::RgbF32 => 4 * values,
        };
        if bytes > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!(
                "a {w}x{h} {format:?} image needs {bytes} bytes, over the device's storage binding limit of {}",
                gpu.limits.max_storage_buffer_binding_size
            )));
        }
        let buffer = gpu.scoped(&format!("allocating the upload buffer of a {w}x{h} image"), || {
            Ok(gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("image upload"),
                size: bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }))
        })?;
        Ok(ImageUpload { w, h, format, buffer })
    }

    fn check(&self, n: usize, format: PixelFormat) -> Result<()> {
        let want = 3 * self.w as usize * self.h as usize;
        if format != self.format || n != want {
            return Err(Error::shape(
                "ImageUpload::write",
                format!("{n} {format:?} values for a {}x{} {:?} image ({want} values)", self.w, self.h, self.format),
            ));
        }
        Ok(())
    }

    /// Uploads interleaved RGB bytes (`3 * w * h`).
    pub fn write_rgb8(&self, gpu: &Gpu, rgb: &[u8]) -> Result<()> {
        self.check(rgb.len(), PixelFormat::Rgb8)?;
        let mut data = rgb.to_vec();
        data.resize(self.buffer.size() as usize, 0);
        gpu.queue.write_buffer(&self.buffer, 0, &data);
        Ok(())
    }

    /// Uploads interleaved RGB floats in [0, 1] (`3 * w * h`).
    pub fn write_rgb_f32(&self, gpu: &Gpu, rgb: &[f32]) -> Result<()> {
        self.check(rgb.len(), PixelFormat::RgbF32)?;
        gpu.queue.write_buffer(&self.buffer, 0, bytemuck::cast_slice(rgb));
        Ok(())
    }
}

wgsl_struct! {
    struct Params {
        /// input w, h, format (0 = u8, 1 = f32), 0
        src: [u32; 4],
        /// output W, H, output group offset, 0
        dst: [u32; 4],
        /// the network's size w', h' (the resized image inside the output), 0, 0
        fit: [u32; 4],
        mean: [f32; 4],
        stdev: [f32; 4],
    }
}

/// Records `output = pad((resize(image, fit) - mean) / std)`: `output` is a 3-channel 2D map
/// at least as large as `fit = (h', w')`, the network's size (the image's own size, or
/// another to run the network at a scale); rows and columns past it repeat its last row /
/// column.
pub fn normalize_pad(gpu: &Gpu, image: &ImageUpload, fit: (u32, u32), output: View<'_>, mean: [f32; 3], std: [f32; 3]) -> Result<Op> {
    let so = output.shape();
    if so.c != 3 || so.d != 1 || fit.0 == 0 || fit.1 == 0 || so.h < fit.0 || so.w < fit.1 {
        return Err(Error::shape("normalize_pad", format!("output {so} for a {}x{} image resized to {}x{}: need 3 x H x W, H >= h', W >= w'", image.h, image.w, fit.0, fit.1)));
    }
    check_output("normalize_pad", output)?;
    let pipeline = gpu.pipeline(&SHADER, &[], "normalize_pad", &[])?;
    let format = match image.format {
        PixelFormat::Rgb8 => 0,
        PixelFormat::RgbF32 => 1,
    };
    let params = Params {
        src: [image.w, image.h, format, 0],
        dst: [so.w, so.h, output.group, 0],
        fit: [fit.1, fit.0, 0, 0],
        mean: [mean[0], mean[1], mean[2], 0.0],
        stdev: [std[0], std[1], std[2], 1.0],
    };
    let ubuf = gpu.uniform(&params, "normalize_pad params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("pixels", image.buffer.as_entire_binding()),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
    ])?;
    Ok(Op {
        name: format!("normalize_pad {}x{} -> {}x{} in {so}", image.h, image.w, fit.0, fit.1),
        kind: "image",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), 1] }],
        macs: 0,
        owned: Vec::new(),
    })
}

/// Records `output = pad(normalise(resize(image, fit)))` as [`normalize_pad`] does, from an
/// application's 2D texture of `w x h` texels or more (any float-sampleable format; its RGB
/// channels are read), so an image that already lives on the GPU enters the network
/// without a round trip through the host.
#[allow(clippy::too_many_arguments)]
pub fn normalize_pad_texture(
    gpu: &Gpu,
    image: &wgpu::TextureView,
    w: u32,
    h: u32,
    fit: (u32, u32),
    output: View<'_>,
    mean: [f32; 3],
    std: [f32; 3],
) -> Result<Op> {
    let so = output.shape();
    if so.c != 3 || so.d != 1 || w == 0 || h == 0 || fit.0 == 0 || fit.1 == 0 || so.h < fit.0 || so.w < fit.1 {
        return Err(Error::shape("normalize_pad_texture", format!("{w}x{h} texture resized to {}x{} into {so}: need 3 channels, 2D, output at least the resized size", fit.1, fit.0)));
    }
    check_output("normalize_pad_texture", output)?;
    let pipeline = gpu.pipeline(&SHADER, &["TEXTURE"], "normalize_pad", &[])?;
    let params = Params {
        src: [w, h, 0, 0],
        dst: [so.w, so.h, output.group, 0],
        fit: [fit.1, fit.0, 0, 0],
        mean: [mean[0], mean[1], mean[2], 0.0],
        stdev: [std[0], std[1], std[2], 1.0],
    };
    let ubuf = gpu.uniform(&params, "normalize_pad_texture params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&output.tensor.view)),
        ("image_tex", wgpu::BindingResource::TextureView(image)),
    ])?;
    Ok(Op {
        name: format!("normalize_pad_texture {w}x{h} -> {}x{} in {so}", fit.1, fit.0),
        kind: "image",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), 1] }],
        macs: 0,
        owned: Vec::new(),
    })
}

/// A compact planar (C, h, w) f32 buffer on the device, for outputs read back by the host.
pub struct CropOutput {
    pub shape: Shape,
    buffer: wgpu::Buffer,
}

impl CropOutput {
    pub fn new(gpu: &Gpu, c: u32, h: u32, w: u32) -> Result<CropOutput> {
        let shape = Shape::map(c, h, w);
        let bytes = 4 * shape.numel() as u64;
        if bytes == 0 || bytes > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!("crop output {shape}: {bytes} bytes (binding limit {})", gpu.limits.max_storage_buffer_binding_size)));
        }
        let buffer = gpu.scoped(&format!("allocating the output buffer {shape}"), || {
            Ok(gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("crop output"),
                size: bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }))
        })?;
        Ok(CropOutput { shape, buffer })
    }

    /// Wraps an application's buffer (STORAGE usage, at least `4 * c * h * w` bytes), so
    /// results are written where the application wants them and stay on the device.
    pub fn from_buffer(buffer: wgpu::Buffer, c: u32, h: u32, w: u32) -> Result<CropOutput> {
        let shape = Shape::map(c, h, w);
        let bytes = 4 * shape.numel() as u64;
        if !buffer.usage().contains(wgpu::BufferUsages::STORAGE) || buffer.size() < bytes {
            return Err(Error::InvalidArgument(format!(
                "output buffer of {} bytes with usage {:?}: needs STORAGE and at least {bytes} bytes for {shape}",
                buffer.size(),
                buffer.usage()
            )));
        }
        Ok(CropOutput { shape, buffer })
    }

    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.buffer
    }

    /// Fills the buffer with NaN (tests: unwritten elements show).
    pub fn poison(&self, gpu: &Gpu) {
        gpu.queue.write_buffer(&self.buffer, 0, bytemuck::cast_slice(&vec![f32::NAN; self.shape.numel()]));
    }

    /// Reads the values back in (C, h, w) order. Blocks.
    pub fn read(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        pollster::block_on(self.read_async(gpu))
    }

    /// [`CropOutput::read`] without blocking (see [`crate::gpu::tensor::map_read_async`]).
    pub async fn read_async(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        self.stage(gpu)?.read_async(gpu).await
    }

    /// Submits a copy of the values into a buffer of their own, to be read with
    /// [`Staged::read_async`]: what is read is what the buffer held when this was submitted.
    pub fn stage(&self, gpu: &Gpu) -> Result<Staged> {
        let staging = gpu.scoped("reading an output back", || {
            let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("crop readback"),
                size: 4 * self.shape.numel() as u64,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            let mut enc = gpu.device.create_command_encoder(&Default::default());
            enc.copy_buffer_to_buffer(&self.buffer, 0, &staging, 0, 4 * self.shape.numel() as u64);
            gpu.queue.submit([enc.finish()]);
            Ok(staging)
        })?;
        Ok(Staged(staging))
    }
}

/// A copy of a [`CropOutput`] on its way back to the host ([`CropOutput::stage`]).
pub struct Staged(wgpu::Buffer);

impl Staged {
    /// The values, in (C, h, w) order.
    pub async fn read_async(self, gpu: &Gpu) -> Result<Vec<f32>> {
        Ok(bytemuck::pod_collect_to_vec(&map_read_async(gpu, &self.0).await?))
    }
}

wgsl_struct! {
    struct CropParams {
        /// output w, h, channels, 0
        size: [u32; 4],
        /// first source channel, source region w', h', 0
        src: [u32; 4],
        /// gain, 0, 0, 0
        gain: [f32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>().and::<CropParams>()
}

/// `shaders/image.wgsl`.
pub static SHADER: Shader = Shader { name: "image", source: include_str!("../../shaders/image.wgsl"), interface };

/// How [`crop`] reads a padded map: its top-left `fit = (h', w')` (the network's size),
/// resized to the output's size and multiplied by `gain`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropFrom {
    pub fit: (u32, u32),
    pub gain: f32,
}

impl CropFrom {
    /// The top-left `h x w` as it is.
    pub fn same(h: u32, w: u32) -> CropFrom {
        CropFrom { fit: (h, w), gain: 1.0 }
    }
}

/// Records `out = gain * resize(src[:, :h', :w'], out's h x w)`, any channel alignment of
/// `src`, into the compact buffer `out`: with [`CropFrom::same`], the top-left `h x w` of
/// a padded map as it is.
pub fn crop(gpu: &Gpu, src: Chans<'_>, from: CropFrom, out: &CropOutput) -> Result<Op> {
    let (ss, so) = (src.shape(), out.shape);
    let (fh, fw) = from.fit;
    if ss.c != so.c || ss.d != 1 || fh == 0 || fw == 0 || ss.h < fh || ss.w < fw {
        return Err(Error::shape("crop", format!("source {ss} read at {fh}x{fw}, output {so}: need equal channels, 2D, source at least the read size")));
    }
    let pipeline = gpu.pipeline(&SHADER, &[], "crop", &[])?;
    let params = CropParams { size: [so.w, so.h, so.c, 0], src: [src.begin, fw, fh, 0], gain: [from.gain, 0.0, 0.0, 0.0] };
    let ubuf = gpu.uniform(&params, "crop params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("src", wgpu::BindingResource::TextureView(&src.tensor.view)),
        ("q", ubuf.as_entire_binding()),
        ("out", out.buffer.as_entire_binding()),
    ])?;
    Ok(Op {
        name: if (fh, fw) == (so.h, so.w) { format!("crop {ss} -> {so}") } else { format!("crop {ss} at {fh}x{fw} -> {so}") },
        kind: "image",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(so.w, 8), groups(so.h, 8), so.c] }],
        macs: 0,
        owned: Vec::new(),
    })
}

impl CheckOutput for CropOutput {
    fn values<'a>(&'a self, gpu: &'a Gpu) -> Values<'a> {
        Box::pin(self.read_async(gpu))
    }
}

/// Input normalisation and padding (an 11 x 9 RGB image padded to 16 x 16), and the crop of a
/// padded 2-channel map back to the image's size.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let (h, w, hp, wp) = (9u32, 11u32, 16u32, 16u32);
    let rgb: Vec<f32> = seeded(17, (3 * h * w) as usize).into_iter().map(|v| (v + 1.0) * 0.5).collect();
    let img = ImageUpload::new(gpu, w, h, PixelFormat::RgbF32)?;
    img.write_rgb_f32(gpu, &rgb)?;
    let out = poisoned(gpu, Shape::map(3, hp, wp), "input")?;
    let op = normalize_pad(gpu, &img, (h, w), (&out).into(), IMAGENET_MEAN, IMAGENET_STD)?;
    let want = reference::image::normalize_pad(&rgb, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
    let normalize = Check::new("normalize_pad", op, out, want, vec![]);
    let s = Shape::map(2, hp, wp);
    let x = seeded(18, s.numel());
    let tx = upload(gpu, s, &x, "padded")?;
    let out = CropOutput::new(gpu, 2, h, w)?;
    out.poison(gpu);
    let op = crop(gpu, (&tx).into(), CropFrom::same(h, w), &out)?;
    let want = reference::image::crop(&x, s, h, w);
    Ok(vec![normalize, Check::new("crop", op, out, want, vec![tx])])
}

pub static DECL: OpDecl = OpDecl { name: "image", shaders: &[&SHADER], checks };
