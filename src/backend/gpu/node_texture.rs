//! Node textures: a chunk's node array (`x`, `sinv` or `d`) in a read-write storage
//! texture for the step kernels built with `NodeStorage::Textures`, and the copies
//! between it and the buffer of the same name (`engine::Chunk::sync_for` decides when).

use crate::backend::gpu::context::texture_format;
use crate::kernels::wgsl::{NODE_TEXTURE_WIDTH, TexelFormat};

/// A node array (`x`, `sinv` or `d`) of a chunk in a storage texture: element `i` is
/// texel `(i mod W, i / W)`, `W` = [`NODE_TEXTURE_WIDTH`], with the element's bytes, so
/// copies between it and the buffer of the same name are byte-exact.
pub struct NodeTexture {
    pub name: &'static str,
    format: TexelFormat,
    texture: wgpu::Texture,
    pub view: wgpu::TextureView,
    /// The texture holds the array's current values (else the buffer does, or the array
    /// was never written).
    pub current: bool,
}

impl NodeTexture {
    /// The storage texture of node array `name` of a chunk of `nodes` nodes (not yet
    /// current: `Chunk::sync_for` fills it before a kernel reads it).
    pub fn new(
        device: &wgpu::Device,
        name: &'static str,
        format: TexelFormat,
        nodes: usize,
    ) -> Self {
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some(name),
            size: wgpu::Extent3d {
                width: NODE_TEXTURE_WIDTH,
                height: NodeTexture::rows(nodes),
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: texture_format(format),
            usage: wgpu::TextureUsages::STORAGE_BINDING
                | wgpu::TextureUsages::COPY_SRC
                | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
            texture_binding_view_dimension: None,
        });
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        NodeTexture {
            name,
            format,
            texture,
            view,
            current: false,
        }
    }

    /// Texture rows for `nodes` elements.
    pub fn rows(nodes: usize) -> u32 {
        (nodes.div_ceil(NODE_TEXTURE_WIDTH as usize) as u32).max(1)
    }

    fn bytes_per_row(&self) -> u32 {
        NODE_TEXTURE_WIDTH * self.format.bytes()
    }

    /// Bytes of the whole texture (whole rows).
    pub fn size(&self, nodes: usize) -> u64 {
        u64::from(Self::rows(nodes)) * u64::from(self.bytes_per_row())
    }

    fn at(&self, row: u32) -> wgpu::TexelCopyTextureInfo<'_> {
        wgpu::TexelCopyTextureInfo {
            texture: &self.texture,
            mip_level: 0,
            origin: wgpu::Origin3d { x: 0, y: row, z: 0 },
            aspect: wgpu::TextureAspect::All,
        }
    }

    /// The copies of the first `nodes` elements between `buffer` (element `i` at byte
    /// `i * texel`) and the texture: the full rows, then the part of the last row.
    fn copies(&self, nodes: usize) -> Vec<(wgpu::TexelCopyBufferLayout, u32, wgpu::Extent3d)> {
        let w = NODE_TEXTURE_WIDTH as usize;
        let (full, rest) = ((nodes / w) as u32, (nodes % w) as u32);
        let layout = |row: u32| wgpu::TexelCopyBufferLayout {
            offset: u64::from(row) * u64::from(self.bytes_per_row()),
            bytes_per_row: Some(self.bytes_per_row()),
            rows_per_image: None,
        };
        let mut out = Vec::new();
        if full > 0 {
            out.push((
                layout(0),
                0,
                wgpu::Extent3d {
                    width: NODE_TEXTURE_WIDTH,
                    height: full,
                    depth_or_array_layers: 1,
                },
            ));
        }
        if rest > 0 {
            out.push((
                layout(full),
                full,
                wgpu::Extent3d {
                    width: rest,
                    height: 1,
                    depth_or_array_layers: 1,
                },
            ));
        }
        out
    }

    pub fn copy_from(&self, enc: &mut wgpu::CommandEncoder, buffer: &wgpu::Buffer, nodes: usize) {
        for (layout, row, extent) in self.copies(nodes) {
            enc.copy_buffer_to_texture(
                wgpu::TexelCopyBufferInfo { buffer, layout },
                self.at(row),
                extent,
            );
        }
    }

    pub fn copy_to(&self, enc: &mut wgpu::CommandEncoder, buffer: &wgpu::Buffer, nodes: usize) {
        for (layout, row, extent) in self.copies(nodes) {
            enc.copy_texture_to_buffer(
                self.at(row),
                wgpu::TexelCopyBufferInfo { buffer, layout },
                extent,
            );
        }
    }

    /// Copies the whole rows that hold the first `nodes` elements to `buffer` (of at least
    /// [`Self::size`] bytes): for read-back, where the padding of the last row is cut off.
    pub fn copy_rows_to(
        &self,
        enc: &mut wgpu::CommandEncoder,
        buffer: &wgpu::Buffer,
        nodes: usize,
    ) {
        enc.copy_texture_to_buffer(
            self.at(0),
            wgpu::TexelCopyBufferInfo {
                buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.bytes_per_row()),
                    rows_per_image: None,
                },
            },
            wgpu::Extent3d {
                width: NODE_TEXTURE_WIDTH,
                height: Self::rows(nodes),
                depth_or_array_layers: 1,
            },
        );
    }
}
