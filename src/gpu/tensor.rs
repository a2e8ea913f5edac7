//! Activation storage.
//!
//! Every activation, 2D or 3D, is a `rgba32float` 3D texture: one texel holds four channels,
//! and a tensor of shape (C, D, H, W) is a texture of W x H x (ceil(C/4) * D) texels, where
//! channel group `g` and depth `d` live in layer `g * D + d`. A 2D map is the case D = 1.
//!
//! Why textures and not storage buffers: on lavapipe a texel fetch costs about an eighth of a
//! storage-buffer load of the same data (see the project's kernel notes), and textures are not
//! bound through the `max_storage_buffer_binding_size` window (128 MiB there), so the 400 MB
//! cost volume at 960x540 is a single tensor with no splitting. The limit that matters is
//! `max_texture_dimension_3d` (4096 on lavapipe, 2048 or more on GPUs), checked at creation.
//!
//! Channel groups are contiguous layer ranges, so a channel slice that starts at a multiple
//! of four is addressed by a layer offset: producers write straight into their slice of a
//! concatenation, and consumers read a slice, with no copy. Channels past C in the last group
//! are kept at zero by every kernel.

use crate::error::{Error, Result};
pub use crate::gpu::device::{map_read, map_read_async};
use crate::gpu::device::Gpu;
use crate::spec::shape::TEXEL_BYTES;
pub use crate::spec::Shape;

pub const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;

static LIVE_TEXTURE_BYTES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Device memory of all tensor textures alive in this process.
pub fn live_texture_bytes() -> u64 {
    LIVE_TEXTURE_BYTES.load(std::sync::atomic::Ordering::Relaxed)
}

/// Accounts for one texture allocation while any tensor using it lives.
#[derive(Debug)]
pub struct Allocation(u64);

impl Drop for Allocation {
    fn drop(&mut self) {
        LIVE_TEXTURE_BYTES.fetch_sub(self.0, std::sync::atomic::Ordering::Relaxed);
    }
}

/// A tensor on the device.
pub struct Tensor {
    pub shape: Shape,
    pub texture: wgpu::Texture,
    pub view: wgpu::TextureView,
    pub label: String,
    /// The texture's allocation, shared by every tensor that aliases it.
    pub allocation: std::sync::Arc<Allocation>,
}

impl Tensor {
    /// Creates an uninitialised tensor. Fails with [`Error::TensorTooLarge`] when the texture
    /// would exceed the device's 3D texture limit, and with [`Error::Device`] when the device
    /// refuses the allocation (out of memory).
    pub fn new(gpu: &Gpu, shape: Shape, label: &str) -> Result<Tensor> {
        let limit = gpu.limits.max_texture_dimension_3d;
        if shape.numel() == 0 {
            return Err(Error::InvalidArgument(format!("tensor '{label}' has an empty shape {shape}")));
        }
        if shape.w > limit || shape.h > limit || shape.layers() > limit {
            return Err(Error::TensorTooLarge {
                label: label.to_string(),
                shape: shape.to_string(),
                w: shape.w,
                h: shape.h,
                layers: shape.layers(),
                limit,
            });
        }
        let what = format!("allocating tensor '{label}' ({shape}, {})", crate::error::mib(shape.bytes()));
        let (texture, view) = gpu.scoped(&what, || {
            let texture = gpu.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: extent(shape),
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D3,
                format: FORMAT,
                usage: wgpu::TextureUsages::TEXTURE_BINDING
                    | wgpu::TextureUsages::STORAGE_BINDING
                    | wgpu::TextureUsages::COPY_SRC
                    | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            });
            let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
            Ok((texture, view))
        })?;
        LIVE_TEXTURE_BYTES.fetch_add(shape.bytes(), std::sync::atomic::Ordering::Relaxed);
        let allocation = std::sync::Arc::new(Allocation(shape.bytes()));
        Ok(Tensor { shape, texture, view, label: label.to_string(), allocation })
    }

    /// Creates a tensor holding `data` (C, D, H, W order, row-major).
    pub fn from_data(gpu: &Gpu, shape: Shape, data: &[f32], label: &str) -> Result<Tensor> {
        let t = Tensor::new(gpu, shape, label)?;
        t.write(gpu, data)?;
        Ok(t)
    }

    /// Uploads `data` in (C, D, H, W) order.
    pub fn write(&self, gpu: &Gpu, data: &[f32]) -> Result<()> {
        let s = self.shape;
        if data.len() != s.numel() {
            return Err(Error::shape(
                "Tensor::write",
                format!("{} values for a tensor of shape {s} ({} values)", data.len(), s.numel()),
            ));
        }
        let texels = to_texels(s, data);
        self.write_texels(gpu, &texels);
        Ok(())
    }

    /// Uploads every texel, padding channels included, in layer/row/column order (as
    /// [`Tensor::read_texels`] gives them).
    pub fn write_texels_checked(&self, gpu: &Gpu, texels: &[[f32; 4]]) -> Result<()> {
        let s = self.shape;
        let n = s.layers() as usize * s.h as usize * s.w as usize;
        if texels.len() != n {
            return Err(Error::shape("Tensor::write_texels_checked", format!("{} texels for a tensor of shape {s}", texels.len())));
        }
        self.write_texels(gpu, texels);
        Ok(())
    }

    fn write_texels(&self, gpu: &Gpu, texels: &[[f32; 4]]) {
        let s = self.shape;
        gpu.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &self.texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            bytemuck::cast_slice(texels),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(s.w * TEXEL_BYTES),
                rows_per_image: Some(s.h),
            },
            extent(s),
        );
    }

    /// Fills every texel, padding channels included, with NaN, so that tests catch any
    /// element a kernel fails to write.
    pub fn poison(&self, gpu: &Gpu) {
        let n = self.shape.layers() as usize * self.shape.h as usize * self.shape.w as usize;
        self.write_texels(gpu, &vec![[f32::NAN; 4]; n]);
    }

    /// Reads the tensor back in (C, D, H, W) order. Blocks.
    pub fn read(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        pollster::block_on(self.read_async(gpu))
    }

    /// [`Tensor::read`] without blocking (see [`map_read_async`]).
    pub async fn read_async(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let texels = self.read_texels_async(gpu).await?;
        Ok(from_texels(self.shape, &texels))
    }

    /// Reads every texel back, padding channels included, in layer/row/column order. Blocks.
    pub fn read_texels(&self, gpu: &Gpu) -> Result<Vec<[f32; 4]>> {
        pollster::block_on(self.read_texels_async(gpu))
    }

    /// [`Tensor::read_texels`] without blocking.
    pub async fn read_texels_async(&self, gpu: &Gpu) -> Result<Vec<[f32; 4]>> {
        let s = self.shape;
        let extent = wgpu::Extent3d { width: s.w, height: s.h, depth_or_array_layers: s.layers() };
        let bytes = read_texture_async(gpu, &self.texture, TEXEL_BYTES, wgpu::Origin3d::ZERO, extent).await?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }
}

/// Reads the `extent` region at `origin` of a 3D (or 2D) texture whose texels are
/// `texel_bytes` bytes back, tightly packed in layer/row/column order. Blocks. Copies go
/// through staging buffers of at most 64 MiB.
pub fn read_texture(gpu: &Gpu, texture: &wgpu::Texture, texel_bytes: u32, origin: wgpu::Origin3d, extent: wgpu::Extent3d) -> Result<Vec<u8>> {
    pollster::block_on(read_texture_async(gpu, texture, texel_bytes, origin, extent))
}

/// [`read_texture`] without blocking.
pub async fn read_texture_async(gpu: &Gpu, texture: &wgpu::Texture, texel_bytes: u32, origin: wgpu::Origin3d, extent: wgpu::Extent3d) -> Result<Vec<u8>> {
    let (w, h, layers) = (extent.width, extent.height, extent.depth_or_array_layers);
    let row = w * texel_bytes;
    let padded_row = row.next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
    let layer_bytes = padded_row as u64 * h as u64;
    // Read in slabs of layers to bound the staging buffer.
    let per_slab = ((64u64 << 20) / layer_bytes).max(1) as u32;
    let mut out = Vec::with_capacity(layers as usize * h as usize * row as usize);
    let mut z = 0;
    while z < layers {
        let n = per_slab.min(layers - z);
        let size = layer_bytes * n as u64;
        let staging = gpu.scoped("allocating a readback buffer", || {
            Ok(gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            }))
        })?;
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x: origin.x, y: origin.y, z: origin.z + z },
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &staging,
                layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(padded_row), rows_per_image: Some(h) },
            },
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: n },
        );
        gpu.queue.submit([enc.finish()]);
        let bytes = map_read_async(gpu, &staging).await?;
        for l in 0..n as usize {
            for y in 0..h as usize {
                let start = l * layer_bytes as usize + y * padded_row as usize;
                out.extend_from_slice(&bytes[start..start + row as usize]);
            }
        }
        z += n;
    }
    Ok(out)
}

/// A channel slice of a tensor: `c` channels starting at channel `4 * group`. Kernels read
/// and write slices in place, which is how concatenation costs nothing.
#[derive(Clone, Copy)]
pub struct View<'a> {
    pub tensor: &'a Tensor,
    pub group: u32,
    pub c: u32,
}

impl<'a> View<'a> {
    /// The slice's logical shape.
    pub fn shape(&self) -> Shape {
        self.tensor.shape.with_c(self.c)
    }
}

impl<'a> From<&'a Tensor> for View<'a> {
    fn from(t: &'a Tensor) -> View<'a> {
        View { tensor: t, group: 0, c: t.shape.c }
    }
}

impl Tensor {
    /// A tensor of shape `shape` (no larger than this one's texture) stored in this one's
    /// texture: how the memory plan lets tensors with disjoint lifetimes share memory.
    pub fn alias(&self, shape: Shape, label: &str) -> Tensor {
        debug_assert!(shape.w == self.shape.w && shape.h == self.shape.h && shape.layers() <= self.shape.layers());
        Tensor {
            shape,
            texture: self.texture.clone(),
            view: self.view.clone(),
            label: label.to_string(),
            allocation: self.allocation.clone(),
        }
    }

    /// Channels `begin .. begin + c`; `begin` must be a multiple of four.
    pub fn slice(&self, begin: u32, c: u32) -> Result<View<'_>> {
        if !begin.is_multiple_of(4) || begin + c > self.shape.c || c == 0 {
            return Err(Error::shape(
                "Tensor::slice",
                format!("channels {begin}..{} of '{}' ({})", begin + c, self.label, self.shape),
            ));
        }
        Ok(View { tensor: self, group: begin / 4, c })
    }
}

fn extent(s: Shape) -> wgpu::Extent3d {
    wgpu::Extent3d { width: s.w, height: s.h, depth_or_array_layers: s.layers() }
}

/// (C, D, H, W) values -> texels in layer order (layer = group * D + d), padding with zeros.
pub fn to_texels(s: Shape, data: &[f32]) -> Vec<[f32; 4]> {
    let (d, hw) = (s.d as usize, (s.h * s.w) as usize);
    let mut t = vec![[0.0f32; 4]; s.layers() as usize * hw];
    for c in 0..s.c as usize {
        for z in 0..d {
            let src = &data[(c * d + z) * hw..][..hw];
            let dst = &mut t[((c / 4) * d + z) * hw..][..hw];
            for (texel, v) in dst.iter_mut().zip(src) {
                texel[c % 4] = *v;
            }
        }
    }
    t
}

/// Texels in layer order -> (C, D, H, W) values, dropping the padding channels.
pub fn from_texels(s: Shape, t: &[[f32; 4]]) -> Vec<f32> {
    let (d, hw) = (s.d as usize, (s.h * s.w) as usize);
    let mut out = vec![0.0f32; s.numel()];
    for c in 0..s.c as usize {
        for z in 0..d {
            let src = &t[((c / 4) * d + z) * hw..][..hw];
            let dst = &mut out[(c * d + z) * hw..][..hw];
            for (v, texel) in dst.iter_mut().zip(src) {
                *v = texel[c % 4];
            }
        }
    }
    out
}

/// Channels `begin .. begin + c` of a tensor; `begin` need not be a multiple of four.
#[derive(Clone, Copy)]
pub struct Chans<'a> {
    pub tensor: &'a Tensor,
    pub begin: u32,
    pub c: u32,
}

impl<'a> Chans<'a> {
    pub fn new(tensor: &'a Tensor, begin: u32, c: u32) -> Result<Chans<'a>> {
        if c == 0 || begin + c > tensor.shape.c {
            return Err(Error::shape(
                "Chans::new",
                format!("channels {begin}..{} of '{}' ({})", begin + c, tensor.label, tensor.shape),
            ));
        }
        Ok(Chans { tensor, begin, c })
    }
    /// One channel.
    pub fn channel(tensor: &'a Tensor, ch: u32) -> Result<Chans<'a>> {
        Chans::new(tensor, ch, 1)
    }
    pub fn shape(&self) -> Shape {
        self.tensor.shape.with_c(self.c)
    }
    /// (first channel, texture layers) as the shaders take them.
    pub(crate) fn uniform(&self) -> [u32; 4] {
        [self.begin, self.tensor.shape.layers(), 0, 0]
    }
}

impl<'a> From<View<'a>> for Chans<'a> {
    fn from(v: View<'a>) -> Chans<'a> {
        Chans { tensor: v.tensor, begin: 4 * v.group, c: v.c }
    }
}

impl<'a> From<&'a Tensor> for Chans<'a> {
    fn from(t: &'a Tensor) -> Chans<'a> {
        Chans { tensor: t, begin: 0, c: t.shape.c }
    }
}

/// Checks that `out` may be written texel-whole: a channel count that is not a multiple of
/// four must end at the tensor's last channel (the lanes past it are zeroed).
pub fn check_output(op: &str, out: View<'_>) -> Result<()> {
    if !out.c.is_multiple_of(4) && 4 * out.group + out.c != out.tensor.shape.c {
        return Err(Error::shape(
            op,
            format!(
                "output channels {}..{} of '{}' ({}) share a texel with channels the op would zero",
                4 * out.group,
                4 * out.group + out.c,
                out.tensor.label,
                out.tensor.shape
            ),
        ));
    }
    Ok(())
}

/// Fails when `out` is the texture of one of `inputs` (wgpu forbids binding both).
pub fn check_not_in_place(op: &str, out: &Tensor, inputs: &[&Tensor]) -> Result<()> {
    if inputs.iter().any(|t| t.texture == out.texture) {
        return Err(Error::InvalidArgument(format!("{op}: output '{}' is also an input; ops do not run in place", out.label)));
    }
    Ok(())
}
