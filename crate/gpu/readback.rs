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
