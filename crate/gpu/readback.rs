//! Async readback that works natively and on the web: on the web `device.poll()` does nothing, so
//! completion always goes through `map_async`'s callback and a oneshot channel.

use super::context::{GpuContext, GpuError};

/// Copies `size` bytes of `src` (COPY_SRC) into a staging buffer and returns them.
pub async fn read_buffer(
    ctx: &GpuContext,
    src: &wgpu::Buffer,
    size: u64,
) -> Result<Vec<u8>, GpuError> {
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback staging"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(src, 0, &staging, 0, size);
    ctx.queue.submit([enc.finish()]);
    map_and_read(ctx, &staging).await
}

/// Maps a MAP_READ buffer and copies its whole contents out.
pub async fn map_and_read(ctx: &GpuContext, staging: &wgpu::Buffer) -> Result<Vec<u8>, GpuError> {
    let (tx, rx) = futures_channel::oneshot::channel();
    staging.map_async(wgpu::MapMode::Read, .., move |r| {
        // The receiver only disappears if the caller was dropped; nothing to report then.
        let _ = tx.send(r);
    });
    ctx.drive()?;
    rx.await
        .map_err(|_| GpuError::Readback("the map callback was dropped".into()))?
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    let out = staging
        .slice(..)
        .get_mapped_range()
        .map_err(|e| GpuError::Readback(e.to_string()))?
        .to_vec();
    staging.unmap();
    Ok(out)
}

/// Reads a buffer of `f32` values.
pub async fn read_f32(
    ctx: &GpuContext,
    src: &wgpu::Buffer,
    count: usize,
) -> Result<Vec<f32>, GpuError> {
    let bytes = read_buffer(ctx, src, (count * 4) as u64).await?;
    Ok(bytemuck::cast_slice(&bytes).to_vec())
}

/// A staging buffer for reading back one texture of a fixed size, reusable across submissions.
#[derive(Debug)]
pub struct TextureReadback {
    staging: wgpu::Buffer,
    padded_row: u32,
    texel: u32,
    size: wgpu::Extent3d,
}

/// The bytes of a texture as copied out, rows padded to wgpu's copy alignment.
#[derive(Debug, Clone)]
pub struct PaddedImage {
    bytes: Vec<u8>,
    padded_row: usize,
    texel: usize,
}

impl TextureReadback {
    /// A staging buffer for `tex`, whose texels are `texel` bytes.
    pub fn new(ctx: &GpuContext, tex: &wgpu::Texture, texel: u32) -> Self {
        let row = tex.width() * texel;
        let padded_row =
            row.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("texture readback"),
            size: u64::from(padded_row) * u64::from(tex.height()),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Self {
            staging,
            padded_row,
            texel,
            size: tex.size(),
        }
    }

    /// Records the copy of `tex` (the texture this was made for) into the staging buffer.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, tex: &wgpu::Texture) {
        encoder.copy_texture_to_buffer(
            tex.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &self.staging,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_row),
                    rows_per_image: Some(self.size.height),
                },
            },
            self.size,
        );
    }

    /// Maps the staging buffer after the copy was submitted and copies its bytes out.
    pub async fn read(&self, ctx: &GpuContext) -> Result<PaddedImage, GpuError> {
        Ok(PaddedImage {
            bytes: map_and_read(ctx, &self.staging).await?,
            padded_row: self.padded_row as usize,
            texel: self.texel as usize,
        })
    }
}

impl PaddedImage {
    /// The first 3 channels of the `[f32; 4]` texels of the rectangle at (x0, y0) of `width` x
    /// `height`, planar `[3][height][width]`.
    pub fn planar(&self, x0: u32, y0: u32, width: u32, height: u32) -> Vec<f32> {
        let (w, n) = (width as usize, (width * height) as usize);
        let mut out = vec![0.0f32; 3 * n];
        for row in 0..height as usize {
            let start = (y0 as usize + row) * self.padded_row + x0 as usize * self.texel;
            let texels = self.bytes[start..start + w * self.texel].chunks_exact(self.texel);
            for (col, bytes) in texels.enumerate() {
                // The staging copy has no alignment guarantee for f32 reads.
                let t: [f32; 4] = bytemuck::pod_read_unaligned(&bytes[..16]);
                for c in 0..3 {
                    out[c * n + row * w + col] = t[c];
                }
            }
        }
        out
    }

    /// The texels of the rectangle at (x0, y0) of `width` x `height`, row-major, unpadded.
    pub fn texels<T: bytemuck::Pod>(&self, x0: u32, y0: u32, width: u32, height: u32) -> Vec<T> {
        let mut out = Vec::with_capacity((width * height) as usize);
        for y in y0 as usize..(y0 + height) as usize {
            let start = y * self.padded_row + x0 as usize * self.texel;
            out.extend(bytemuck::pod_collect_to_vec::<u8, T>(
                &self.bytes[start..start + width as usize * self.texel],
            ));
        }
        out
    }
}
