//! Device buffers every GPU subsystem makes the same way: storage buffers, the mapped buffers
//! results are read back through, and a kernel's parameters in a buffer of their own that the
//! host writes again whenever they change ([`ParamsBuffer`]).

use std::marker::PhantomData;

use crate::error::Result;
use crate::gpu::device::Gpu;
use crate::gpu::tensor::map_read;

/// A storage buffer of `size` bytes (at least 16) with `extra` usages besides `STORAGE`.
pub fn storage_buffer(gpu: &Gpu, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: size.max(16), usage: wgpu::BufferUsages::STORAGE | extra, mapped_at_creation: false })
}

/// A buffer of `size` bytes (at least 16) that results are copied into and mapped for reading
/// ([`map_read`]).
pub fn readback_buffer(gpu: &Gpu, label: &str, size: u64) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    })
}

/// The first `size` bytes of `buffer` (which needs `COPY_SRC`), through a readback buffer made
/// for the copy. Blocks until the device has written them.
pub fn read_buffer(gpu: &Gpu, buffer: &wgpu::Buffer, size: u64) -> Result<Vec<u8>> {
    let staging = readback_buffer(gpu, "readback", size);
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
    gpu.queue.submit([enc.finish()]);
    let mut bytes = map_read(gpu, &staging)?;
    bytes.truncate(size as usize);
    Ok(bytes)
}

/// A kernel's parameters `T` (its `wgsl_struct!`) in a buffer of their own, bound as `p` and
/// written again before each use when they change (a frame's pose, a pyramid level's estimate).
/// [`ParamsBuffer::uniform`] binds it as a uniform buffer, as the network's ops do;
/// [`ParamsBuffer::storage`] as a read-only storage buffer, for kernels whose branches read the
/// parameters: lavapipe (Mesa 22.3) specialises a kernel on the uniform values its branches read
/// and compiles it again whenever they change (`docs/fusion.md`, "A kernel compiled again at
/// every frame").
pub struct ParamsBuffer<T> {
    pub buffer: wgpu::Buffer,
    _params: PhantomData<T>,
}

impl<T: bytemuck::Pod> ParamsBuffer<T> {
    /// A uniform buffer for `T`.
    pub fn uniform(gpu: &Gpu, label: &str) -> ParamsBuffer<T> {
        ParamsBuffer::new(gpu, label, wgpu::BufferUsages::UNIFORM)
    }

    /// A read-only storage buffer for `T`.
    pub fn storage(gpu: &Gpu, label: &str) -> ParamsBuffer<T> {
        ParamsBuffer::new(gpu, label, wgpu::BufferUsages::STORAGE)
    }

    fn new(gpu: &Gpu, label: &str, usage: wgpu::BufferUsages) -> ParamsBuffer<T> {
        let buffer = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: std::mem::size_of::<T>() as u64,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ParamsBuffer { buffer, _params: PhantomData }
    }

    /// Writes `params` (visible to the next submission).
    pub fn write(&self, gpu: &Gpu, params: &T) {
        gpu.queue.write_buffer(&self.buffer, 0, bytemuck::bytes_of(params));
    }

    pub fn binding(&self) -> wgpu::BindingResource<'_> {
        self.buffer.as_entire_binding()
    }
}
