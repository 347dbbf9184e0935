//! The MS-SSIM shader modules and compute pipelines. Every kernel shares one pipeline layout
//! (`msssim_common.wgsl`): group 0 holds the driver's own buffers, with the level's parameters at a
//! dynamic offset; group 1 holds what changes per call (the chunk's parameters at a dynamic
//! offset, the caller's atlas and output buffer).

use super::plan::{ChunkUniform, LevelUniform, BLOCK_H, BLOCK_W, TILE};
use crate::cpu::msssim::{gaussian, Variant, C1, C2, LEVELS};
use crate::gpu::layout::{self, unfilterable_texture_entry};

const COMMON: &str = include_str!("../../../shaders/msssim_common.wgsl");
const GATHER: &str = include_str!("../../../shaders/msssim_gather.wgsl");
const POOL: &str = include_str!("../../../shaders/msssim_pool.wgsl");
const LEVEL: &str = include_str!("../../../shaders/msssim_level.wgsl");
const COMBINE: &str = include_str!("../../../shaders/msssim_combine.wgsl");
const GRAD: &str = include_str!("../../../shaders/msssim_grad.wgsl");

/// The bind group layouts and one pipeline per kernel entry point.
pub(super) struct Kernels {
    pub(super) own: wgpu::BindGroupLayout,
    pub(super) call: wgpu::BindGroupLayout,
    pub(super) gather: wgpu::ComputePipeline,
    pub(super) pool: wgpu::ComputePipeline,
    pub(super) level_sums: wgpu::ComputePipeline,
    pub(super) level_grad: wgpu::ComputePipeline,
    pub(super) combine: wgpu::ComputePipeline,
    pub(super) grad_level: wgpu::ComputePipeline,
}

/// The constants that come from the CPU twin, in WGSL: the window, the level exponents of the
/// variant, the stabilisers; and the workgroup shapes the plan's dispatches assume.
fn prelude(variant: Variant) -> String {
    let list = |values: &[f64]| {
        let items: Vec<String> = values.iter().map(|v| format!("{:e}", *v as f32)).collect();
        items.join(", ")
    };
    let g = gaussian();
    [
        format!("const GAUSS = array<f32, {}>({});", g.len(), list(&g)),
        format!(
            "const EXPONENTS = array<f32, {LEVELS}>({});",
            list(&variant.exponents())
        ),
        format!("const PAPER: bool = {};", variant == Variant::Paper),
        format!("const C1: f32 = {:e};", C1 as f32),
        format!("const C2: f32 = {:e};", C2 as f32),
        format!("const TILE: u32 = {TILE}u;"),
        format!("const BLOCK_W: u32 = {BLOCK_W}u;"),
        format!("const BLOCK_H: u32 = {BLOCK_H}u;"),
        String::new(),
    ]
    .join("\n")
}

fn buffer_entry(
    binding: u32,
    ty: wgpu::BufferBindingType,
    dynamic: bool,
    min: u64,
) -> wgpu::BindGroupLayoutEntry {
    layout::buffer_entry(binding, wgpu::ShaderStages::COMPUTE, ty, dynamic, min)
}

impl Kernels {
    pub(super) fn new(device: &wgpu::Device, variant: Variant) -> Self {
        use wgpu::BufferBindingType::{Storage, Uniform};
        let rw = Storage { read_only: false };
        let level_size = std::mem::size_of::<LevelUniform>() as u64;
        let own = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("msssim own"),
            entries: &[
                buffer_entry(0, Uniform, true, level_size),
                buffer_entry(1, rw, false, 4),
                buffer_entry(2, Storage { read_only: true }, false, 4),
                buffer_entry(3, rw, false, 4),
                buffer_entry(4, rw, false, 4),
                buffer_entry(5, rw, false, 4),
                buffer_entry(6, rw, false, 4),
                buffer_entry(7, Uniform, false, super::plan::SLOT * LEVELS as u64),
            ],
        });
        let call = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("msssim call"),
            entries: &[
                buffer_entry(0, Uniform, true, std::mem::size_of::<ChunkUniform>() as u64),
                unfilterable_texture_entry(1),
                buffer_entry(2, rw, false, 4),
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("msssim"),
            bind_group_layouts: &[Some(&own), Some(&call)],
            immediate_size: 0,
        });
        let head = prelude(variant);
        let module = |label: &str, body: &str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(format!("{head}{COMMON}{body}").into()),
            })
        };
        let pipeline = |module: &wgpu::ShaderModule, entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&layout),
                module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let level = module("msssim_level", LEVEL);
        Self {
            gather: pipeline(&module("msssim_gather", GATHER), "gather"),
            pool: pipeline(&module("msssim_pool", POOL), "pool"),
            level_sums: pipeline(&level, "level_sums"),
            level_grad: pipeline(&level, "level_grad"),
            combine: pipeline(&module("msssim_combine", COMBINE), "combine"),
            grad_level: pipeline(&module("msssim_grad", GRAD), "grad_level"),
            own,
            call,
        }
    }
}
