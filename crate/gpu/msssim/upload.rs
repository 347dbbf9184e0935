//! Builds an atlas texture from planar images, for callers that have images on the CPU (the CLI,
//! tests, benchmarks); the renderer writes its atlas directly.

use crate::cpu::msssim::CHANNELS;
use crate::gpu::{AtlasLayout, GpuContext, GpuError};

/// An Rgba32Float atlas (TEXTURE_BINDING | COPY_DST) holding `images[i]`, each `[3][h][w]` with
/// the layout's tile size, in tile `i` (alpha 1).
pub fn upload_atlas(
    ctx: &GpuContext,
    layout: AtlasLayout,
    images: &[&[f32]],
) -> Result<wgpu::Texture, GpuError> {
    let (tw, th) = (layout.tile_width as usize, layout.tile_height as usize);
    if images.len() > layout.capacity as usize {
        return Err(GpuError::Limits(format!(
            "{} images do not fit an atlas of {} tiles",
            images.len(),
            layout.capacity
        )));
    }
    let (width, height) = layout.size();
    let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("planar atlas"),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let plane = tw * th;
    let mut rgba = vec![0f32; 4 * plane];
    for (i, img) in images.iter().enumerate() {
        if img.len() != CHANNELS * plane {
            return Err(GpuError::Limits(format!(
                "image {i} has {} values, a {th}x{tw} tile needs {}",
                img.len(),
                CHANNELS * plane
            )));
        }
        for p in 0..plane {
            for c in 0..CHANNELS {
                rgba[4 * p + c] = img[c * plane + p];
            }
            rgba[4 * p + 3] = 1.0;
        }
        let (x, y) = layout.origin(i as u32);
        ctx.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x, y, z: 0 },
                aspect: wgpu::TextureAspect::All,
            },
            bytemuck::cast_slice(&rgba),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(16 * layout.tile_width),
                rows_per_image: Some(layout.tile_height),
            },
            wgpu::Extent3d {
                width: layout.tile_width,
                height: layout.tile_height,
                depth_or_array_layers: 1,
            },
        );
    }
    Ok(texture)
}
