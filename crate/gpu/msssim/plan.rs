//! Where everything lives in the MS-SSIM kernels' buffers for one image size, and how many images
//! one chunk of a batch holds so that every buffer fits one storage binding. Pure arithmetic.

use bytemuck::{Pod, Zeroable};

use crate::cpu::msssim::{packed_offsets, pyramid, LevelDims, CHANNELS, LEVELS};
use crate::gpu::GpuError;

/// Side of the TILE x TILE workgroups of the per-pixel kernels (gather, pool).
pub(super) const TILE: u32 = 16;
/// Columns of output (one per invocation) in one workgroup of the blur kernels (level, grad).
pub(super) const BLOCK_W: u32 = 64;
/// Rows of output in one workgroup of the blur kernels.
pub(super) const BLOCK_H: u32 = 32;
/// f32 per image in the stats buffer (`STATS`): 15 coefficients and the value.
pub(super) const STATS: u32 = 16;
/// Bytes between two uniform slots (levels, chunks): WebGPU's default offset alignment.
pub(super) const SLOT: u64 = 256;
/// Most images in one forward chunk: beyond this the dispatches are large enough already.
const FORWARD_CHUNK: u32 = 32;
/// Most images in one backward chunk (backward is for one or a few images).
const GRAD_CHUNK: u32 = 2;

/// `Level` in `msssim_common.wgsl` (offsets in f32 elements).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable)]
pub(super) struct LevelUniform {
    pub(super) h: u32,
    pub(super) w: u32,
    pub(super) hv: u32,
    pub(super) wv: u32,
    pub(super) tiles_x: u32,
    pub(super) tiles_y: u32,
    pub(super) use_ssim: u32,
    pub(super) level: u32,
    pub(super) x_off: u32,
    pub(super) t_off: u32,
    pub(super) part_off: u32,
    pub(super) g_off: u32,
    pub(super) nh: u32,
    pub(super) nw: u32,
    pub(super) nx_off: u32,
    pub(super) ng_off: u32,
}

/// `Chunk` in `msssim_common.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub(super) struct ChunkUniform {
    pub(super) tile0: u32,
    pub(super) count: u32,
    pub(super) out_off: u32,
    pub(super) columns: u32,
}

/// Buffer sizes (f32 elements) and per-level parameters for one image size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Plan {
    pub(super) dims: [LevelDims; LEVELS],
    pub(super) levels: [LevelUniform; LEVELS],
    /// Images per forward chunk.
    pub(super) forward_cap: u32,
    /// Images per backward chunk (<= forward_cap: backward reuses the forward buffers).
    pub(super) grad_cap: u32,
    pub(super) pyr_len: u64,
    pub(super) target_len: u64,
    pub(super) partials_len: u64,
    pub(super) gmap_len: u64,
    pub(super) grad_len: u64,
}

/// Workgroups of `size` covering `n`.
pub(super) fn groups(n: usize, size: u32) -> u32 {
    n.div_ceil(size as usize) as u32
}

impl Plan {
    /// Plans a `height` x `width` image within `max_binding` bytes per buffer.
    pub(super) fn new(height: u32, width: u32, max_binding: u64) -> Result<Self, GpuError> {
        let dims = pyramid(height as usize, width as usize)
            .map_err(|e| GpuError::Limits(e.to_string()))?;
        let ch = CHANNELS as u64;
        let plane = |d: &LevelDims| (d.h * d.w) as u64;
        let tile_count =
            |d: &LevelDims| u64::from(groups(d.wv(), BLOCK_W) * groups(d.hv(), BLOCK_H));
        // Elements per image of each per-image buffer.
        let pyr_img: u64 = dims.iter().map(|d| ch * plane(d)).sum();
        let partials_img: u64 = dims.iter().map(|d| ch * tile_count(d)).sum();
        let gmap_img = 3 * ch * (dims[0].hv() * dims[0].wv()) as u64;
        let max_elems = max_binding / 4;
        let fits = |per_img: u64| u32::try_from(max_elems / per_img).unwrap_or(u32::MAX);
        let forward_cap = FORWARD_CHUNK.min(fits(pyr_img.max(partials_img)));
        let grad_cap = GRAD_CHUNK.min(forward_cap).min(fits(gmap_img.max(pyr_img)));
        if grad_cap == 0 {
            return Err(GpuError::Limits(format!(
                "MS-SSIM of a {height}x{width} image needs {} MiB per storage buffer, more than the device's \
                 {} MiB: use a smaller image",
                (gmap_img.max(pyr_img) * 4) >> 20,
                max_binding >> 20
            )));
        }
        let (t_offsets, target_len) = packed_offsets(&dims);
        let (fc, gc) = (u64::from(forward_cap), u64::from(grad_cap));
        let mut levels = [LevelUniform::default(); LEVELS];
        let (mut x_off, mut g_off, mut part_off) = (0u64, 0u64, 0u64);
        for (l, d) in dims.iter().enumerate() {
            levels[l] = LevelUniform {
                h: d.h as u32,
                w: d.w as u32,
                hv: d.hv() as u32,
                wv: d.wv() as u32,
                tiles_x: groups(d.wv(), BLOCK_W),
                tiles_y: groups(d.hv(), BLOCK_H),
                use_ssim: u32::from(l == LEVELS - 1),
                level: l as u32,
                x_off: x_off as u32,
                t_off: t_offsets[l] as u32,
                part_off: part_off as u32,
                g_off: g_off as u32,
                ..LevelUniform::default()
            };
            x_off += fc * ch * plane(d);
            g_off += gc * ch * plane(d);
            part_off += fc * ch * tile_count(d);
        }
        for l in 0..LEVELS - 1 {
            let next = levels[l + 1];
            let level = &mut levels[l];
            (level.nh, level.nw, level.nx_off, level.ng_off) =
                (next.h, next.w, next.x_off, next.g_off);
        }
        Ok(Self {
            dims,
            levels,
            forward_cap,
            grad_cap,
            pyr_len: x_off,
            target_len: target_len as u64,
            partials_len: part_off,
            gmap_len: gc * gmap_img,
            grad_len: g_off,
        })
    }

    /// f32 values of one image at full size.
    pub(super) fn image_len(&self) -> u64 {
        (CHANNELS * self.dims[0].h * self.dims[0].w) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_chain_and_buffers_fit() {
        let max = 128 << 20;
        let p = Plan::new(360, 480, max).expect("fits");
        assert_eq!(p.forward_cap, 32);
        assert_eq!(p.grad_cap, 2);
        for l in 0..LEVELS - 1 {
            assert_eq!(p.levels[l].nx_off, p.levels[l + 1].x_off);
            assert_eq!(
                (p.levels[l].nh, p.levels[l].nw),
                (p.levels[l + 1].h, p.levels[l + 1].w)
            );
        }
        assert_eq!(p.levels[4].use_ssim, 1);
        for len in [
            p.pyr_len,
            p.partials_len,
            p.gmap_len,
            p.grad_len,
            p.target_len,
        ] {
            assert!(len * 4 <= max);
        }
        // A big image gets smaller chunks instead of failing.
        let big = Plan::new(1536, 1536, max).expect("fits one image");
        assert!(big.forward_cap < 32 && big.grad_cap >= 1);
        assert!(big.pyr_len * 4 <= max && big.gmap_len * 4 <= max);
        assert!(Plan::new(100, 480, max).is_err());
    }
}
