//! Driver of `shaders/raster_backward.wgsl`: dL/dR and dL/dt of one id render, reduced on the GPU to 12
//! floats.

use super::context::{GpuContext, GpuError};
use super::layout::{buffer_entry, unfilterable_texture_entry};
use super::raster::{camera_shader, GpuMesh, RenderTargets};
use crate::geometry::{Intrinsics, Pose};
use crate::render::{CameraUniform, Culling, PoseUniform};

/// Pose-gradient terms: dL/dR row-major (9), then dL/dt (3).
pub const TERMS: usize = 12;
const TILE: u32 = 16;

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    scale: [f32; 2],
    partial_count: u32,
    pad: u32,
}

/// The two passes and their buffers for one image size.
#[derive(Debug)]
pub struct RasterBackward {
    pixels: wgpu::ComputePipeline,
    reduce: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    camera: wgpu::Buffer,
    pose: wgpu::Buffer,
    params: wgpu::Buffer,
    partials: wgpu::Buffer,
    /// The 12 reduced terms (STORAGE | COPY_SRC).
    pub total: wgpu::Buffer,
    groups: (u32, u32),
    size: (u32, u32),
}

fn buffer(ctx: &GpuContext, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage,
        mapped_at_creation: false,
    })
}

fn entry(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buffer.as_entire_binding(),
    }
}

impl RasterBackward {
    /// Pipelines and buffers for `width` x `height` renders.
    pub fn new(ctx: &GpuContext, width: u32, height: u32) -> Self {
        let device = &ctx.device;
        let module = camera_shader(
            device,
            "raster_backward.wgsl",
            include_str!("../../shaders/raster_backward.wgsl"),
        );
        let buf = |binding, ty| buffer_entry(binding, wgpu::ShaderStages::COMPUTE, ty, false, 0);
        let uniform = wgpu::BufferBindingType::Uniform;
        let read = wgpu::BufferBindingType::Storage { read_only: true };
        let write = wgpu::BufferBindingType::Storage { read_only: false };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("raster backward"),
            entries: &[
                buf(0, uniform),
                buf(1, uniform),
                buf(2, uniform),
                buf(3, read),
                buf(4, read),
                unfilterable_texture_entry(5),
                buf(6, read),
                buf(7, write),
                buf(8, write),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("raster backward"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |entry| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let groups = (width.div_ceil(TILE), height.div_ceil(TILE));
        let uniform_usage = wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST;
        Self {
            pixels: pipeline("pixel_gradients"),
            reduce: pipeline("reduce"),
            layout,
            camera: buffer(
                ctx,
                "backward camera",
                std::mem::size_of::<CameraUniform>() as u64,
                uniform_usage,
            ),
            pose: buffer(
                ctx,
                "backward pose",
                std::mem::size_of::<PoseUniform>() as u64,
                uniform_usage,
            ),
            params: buffer(
                ctx,
                "backward params",
                std::mem::size_of::<Params>() as u64,
                uniform_usage,
            ),
            partials: buffer(
                ctx,
                "backward partials",
                (groups.0 * groups.1) as u64 * TERMS as u64 * 4,
                wgpu::BufferUsages::STORAGE,
            ),
            total: buffer(
                ctx,
                "backward total",
                TERMS as u64 * 4,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            ),
            groups,
            size: (width, height),
        }
    }

    /// Records the backward pass of the id render in tile 0 of `targets` at `pose`: `grads` holds
    /// d(value)/d(attribute) as `[6][h][w]` f32 and dL/d(attribute) = scale[0] * grads[0..3] + scale[1] *
    /// grads[3..6]. Uniforms go through the queue: submit before the next `encode`.
    #[allow(clippy::too_many_arguments)] // each input is a distinct GPU resource of the pass
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        mesh: &GpuMesh,
        k: &Intrinsics,
        pose: &Pose,
        targets: &RenderTargets,
        grads: &wgpu::Buffer,
        scale: [f32; 2],
    ) -> Result<(), GpuError> {
        if (k.width, k.height) != self.size {
            return Err(GpuError::Limits(format!(
                "the backward pass was made for {:?}, the intrinsics are for {}x{}",
                self.size, k.width, k.height
            )));
        }
        let params = Params {
            scale,
            partial_count: self.groups.0 * self.groups.1,
            pad: 0,
        };
        ctx.queue.write_buffer(
            &self.camera,
            0,
            bytemuck::bytes_of(&CameraUniform::new(k, Culling::Paper)),
        );
        ctx.queue
            .write_buffer(&self.pose, 0, bytemuck::bytes_of(&PoseUniform::from(pose)));
        ctx.queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        let ids = targets.sem.create_view(&Default::default());
        let group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raster backward"),
            layout: &self.layout,
            entries: &[
                entry(0, &self.camera),
                entry(1, &self.pose),
                entry(2, &self.params),
                entry(3, &mesh.vertices),
                entry(4, &mesh.indices),
                wgpu::BindGroupEntry {
                    binding: 5,
                    resource: wgpu::BindingResource::TextureView(&ids),
                },
                entry(6, grads),
                entry(7, &self.partials),
                entry(8, &self.total),
            ],
        });
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("raster backward"),
            timestamp_writes: None,
        });
        pass.set_bind_group(0, &group, &[]);
        pass.set_pipeline(&self.pixels);
        pass.dispatch_workgroups(self.groups.0, self.groups.1, 1);
        pass.set_pipeline(&self.reduce);
        pass.dispatch_workgroups(1, 1, 1);
        Ok(())
    }
}
