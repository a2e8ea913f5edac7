//! What the volume stores on the device and every stage binds: its parameters, the voxel
//! atlases' three textures ([`Voxels`], laid out by [`Atlas`]) and the block table
//! ([`BlockTable`]).

use crate::error::Result;
use crate::fusion::tsdf::TsdfParams;
use crate::gpu::Gpu;

use super::atlas::Atlas;
use super::table::BlockTable;

/// The volume's parameters, voxels and block table.
pub(super) struct Storage {
    pub params: TsdfParams,
    pub atlas: Atlas,
    pub voxels: Voxels,
    pub table: BlockTable,
}

impl Storage {
    /// Storage for `params` laid out by `atlas` (checked by the caller against the device).
    pub fn new(gpu: &Gpu, params: TsdfParams, atlas: Atlas) -> Result<Storage> {
        let table = BlockTable::new(gpu, params.block_budget)?;
        Ok(Storage { params, atlas, voxels: Voxels::new(gpu, &atlas), table })
    }
}

/// The three atlas textures of a volume and their views (`tsdf`, `weight`, `color` in the
/// shaders).
pub(super) struct Voxels {
    pub tsdf: wgpu::Texture,
    pub weight: wgpu::Texture,
    pub color: wgpu::Texture,
    pub views: [wgpu::TextureView; 3],
}

impl Voxels {
    pub fn new(gpu: &Gpu, atlas: &Atlas) -> Voxels {
        let texture = |format, label| {
            gpu.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: atlas.extent(),
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D3,
                format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING
                    | wgpu::TextureUsages::STORAGE_BINDING
                    | wgpu::TextureUsages::COPY_SRC
                    | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            })
        };
        let tsdf = texture(wgpu::TextureFormat::R32Float, "fusion tsdf");
        let weight = texture(wgpu::TextureFormat::R32Float, "fusion weight");
        let color = texture(wgpu::TextureFormat::R32Uint, "fusion colour");
        let views = [&tsdf, &weight, &color].map(|t| t.create_view(&Default::default()));
        Voxels { tsdf, weight, color, views }
    }

    /// The views as (binding name, resource) pairs, for the kernels that read or write them.
    pub fn bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 3] {
        let tv = wgpu::BindingResource::TextureView;
        [("tsdf", tv(&self.views[0])), ("weight", tv(&self.views[1])), ("color", tv(&self.views[2]))]
    }
}
