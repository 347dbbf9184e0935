//! The render pipeline of `shaders/raster.wgsl`: many poses of one mesh per submission, pose `i` into tile
//! `i` of an atlas (one render pass, one draw per pose with its own viewport).

use super::atlas::AtlasLayout;
use super::context::{GpuContext, GpuError};
use super::readback::{PaddedImage, TextureReadback};
use crate::geometry::{Intrinsics, Pose};
use crate::mesh::Mesh;
use crate::render::{CameraUniform, Culling, PoseUniform, Rendered};

/// Poses per draw batch: the size of the pose uniform array in the shader (64 KiB of uniforms).
pub const MAX_POSES: u32 = 1024;
/// Colour format of both attribute targets (renderable and readable as unfilterable float everywhere).
pub const ATTRIBUTE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
/// Triangles an id render can name exactly (ids travel as f32 in `sem.a`).
pub const MAX_ID_TRIANGLES: u32 = 1 << 24;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Floats per vertex: position, RGB, semantic.
const VERTEX_FLOATS: usize = 9;

/// A mesh uploaded to the GPU: interleaved vertices (position, RGB, semantic) and triangle indices, bound as
/// vertex/index buffers for rendering and as storage for the id pipeline and the backward pass.
#[derive(Debug)]
pub struct GpuMesh {
    pub(crate) vertices: wgpu::Buffer,
    pub(crate) indices: wgpu::Buffer,
    index_count: u32,
}

impl GpuMesh {
    /// Uploads positions, attributes and triangles.
    pub fn new(ctx: &GpuContext, mesh: &Mesh) -> Self {
        let mut data = Vec::with_capacity(mesh.positions.len() * VERTEX_FLOATS);
        for (p, a) in mesh.positions.iter().zip(&mesh.attributes) {
            data.extend_from_slice(p);
            data.extend_from_slice(a);
        }
        let vertices = ctx.buffer_with(
            "mesh vertices",
            bytemuck::cast_slice(&data),
            wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::STORAGE,
        );
        let indices = ctx.buffer_with(
            "mesh indices",
            bytemuck::cast_slice(&mesh.triangles),
            wgpu::BufferUsages::INDEX | wgpu::BufferUsages::STORAGE,
        );
        Self {
            vertices,
            indices,
            index_count: mesh.triangles.len() as u32 * 3,
        }
    }
}

/// The atlas textures a batch renders into; the loss kernels read `rgb` and `sem` directly.
#[derive(Debug)]
pub struct RenderTargets {
    /// Tile layout.
    pub layout: AtlasLayout,
    /// RGB + coverage, `ATTRIBUTE_FORMAT`.
    pub rgb: wgpu::Texture,
    /// Semantic + coverage, `ATTRIBUTE_FORMAT`.
    pub sem: wgpu::Texture,
    depth: wgpu::Texture,
}

impl RenderTargets {
    /// Targets for up to `count` tiles of `width` x `height` (fewer if the texture size limit says so:
    /// check `layout.capacity`).
    pub fn new(ctx: &GpuContext, width: u32, height: u32, count: u32) -> Result<Self, GpuError> {
        let max = ctx.limits.max_texture_dimension_2d;
        let layout =
            AtlasLayout::fit(width, height, count.min(MAX_POSES), max).ok_or_else(|| {
                GpuError::Limits(format!(
                    "a {width}x{height} render does not fit the {max} px texture limit"
                ))
            })?;
        let (w, h) = layout.size();
        // Two RGBA f32 attachments and a 4-byte depth.
        ctx.reserve(u64::from(w) * u64::from(h) * 36)?;
        let make = |label, format, usage| {
            ctx.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width: w,
                    height: h,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let colour = wgpu::TextureUsages::RENDER_ATTACHMENT
            | wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC;
        Ok(Self {
            layout,
            rgb: make("render rgb", ATTRIBUTE_FORMAT, colour),
            sem: make("render sem", ATTRIBUTE_FORMAT, colour),
            depth: make(
                "render depth",
                DEPTH_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
        })
    }

    /// Frees the textures now, before a smaller set is made in their place.
    pub fn destroy(&self) {
        self.rgb.destroy();
        self.sem.destroy();
        self.depth.destroy();
    }
}

/// A shader module of `body` behind `shaders/camera.wgsl` (the camera and pose uniforms; WGSL has no include).
pub(crate) fn camera_shader(device: &wgpu::Device, label: &str, body: &str) -> wgpu::ShaderModule {
    let source = format!("{}{body}", include_str!("../../shaders/camera.wgsl"));
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// Reusable readback buffers of a `RenderTargets` (RGB and semantic).
#[derive(Debug)]
pub struct TargetReaders {
    rgb: TextureReadback,
    sem: TextureReadback,
}

/// The read-back atlases of a batch (plain bytes: shareable across threads, also on wasm32).
#[derive(Debug)]
pub struct TargetImages {
    rgb: PaddedImage,
    sem: PaddedImage,
    layout: AtlasLayout,
}

impl RenderTargets {
    /// Staging buffers for reading these targets back, made once and reused for every batch.
    pub fn readers(&self, ctx: &GpuContext) -> TargetReaders {
        TargetReaders {
            rgb: TextureReadback::new(ctx, &self.rgb, 16),
            sem: TextureReadback::new(ctx, &self.sem, 16),
        }
    }

    /// Copies both atlases out after the commands in `encoder` (which is submitted here).
    pub async fn read(
        &self,
        ctx: &GpuContext,
        encoder: wgpu::CommandEncoder,
        readers: &TargetReaders,
    ) -> Result<TargetImages, GpuError> {
        self.submit_with_copy(ctx, encoder, readers);
        readers.collect(ctx, self.layout).await
    }

    /// Submits `encoder` with the copies of both atlases into `readers`, without waiting: the
    /// caller works on the previous batch meanwhile and then calls [`TargetReaders::collect`].
    pub fn submit_with_copy(
        &self,
        ctx: &GpuContext,
        mut encoder: wgpu::CommandEncoder,
        readers: &TargetReaders,
    ) {
        readers.rgb.encode(&mut encoder, &self.rgb);
        readers.sem.encode(&mut encoder, &self.sem);
        ctx.queue.submit([encoder.finish()]);
    }
}

impl TargetReaders {
    /// Waits for the submitted copies and takes the bytes out of the staging buffers.
    pub async fn collect(
        &self,
        ctx: &GpuContext,
        layout: AtlasLayout,
    ) -> Result<TargetImages, GpuError> {
        Ok(TargetImages {
            rgb: self.rgb.read(ctx).await?,
            sem: self.sem.read(ctx).await?,
            layout,
        })
    }
}

impl TargetImages {
    /// Tile `i` as one image.
    pub fn tile(&self, i: u32) -> Rendered {
        let (x0, y0) = self.layout.origin(i);
        let (w, h) = (self.layout.tile_width, self.layout.tile_height);
        Rendered {
            width: w,
            height: h,
            rgb: self.rgb.texels(x0, y0, w, h),
            sem: self.sem.texels(x0, y0, w, h),
        }
    }

    /// Tile `i` as planar `[3][h][w]` RGB and semantic images: what the CPU loss reads, in one pass
    /// over the bytes.
    pub fn tile_planar(&self, i: u32) -> [Vec<f32>; 2] {
        let (x0, y0) = self.layout.origin(i);
        let (w, h) = (self.layout.tile_width, self.layout.tile_height);
        [&self.rgb, &self.sem].map(|img| img.planar(x0, y0, w, h))
    }
}

/// The raster pipelines for one culling rule: batched (one draw per pose into atlas tiles) and with
/// triangle ids (one pose, corners pulled from storage).
#[derive(Debug)]
pub struct Rasterizer {
    pipeline: wgpu::RenderPipeline,
    id_pipeline: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
    mesh_layout: wgpu::BindGroupLayout,
    camera: wgpu::Buffer,
    poses: wgpu::Buffer,
    culling: Culling,
}

fn layout_entry(
    binding: u32,
    visibility: wgpu::ShaderStages,
    ty: wgpu::BufferBindingType,
) -> wgpu::BindGroupLayoutEntry {
    super::layout::buffer_entry(binding, visibility, ty, false, 0)
}

fn uniform_buffer(ctx: &GpuContext, label: &str, size: usize) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// The two pipelines differ in their vertex input, entry points and id target.
struct PipelineKind<'a> {
    label: &'a str,
    vertex_entry: &'a str,
    fragment_entry: &'a str,
    buffers: &'a [Option<wgpu::VertexBufferLayout<'a>>],
}

impl Rasterizer {
    /// Builds the pipelines.
    pub fn new(ctx: &GpuContext, culling: Culling) -> Self {
        let device = &ctx.device;
        let module = camera_shader(
            device,
            "raster.wgsl",
            include_str!("../../shaders/raster.wgsl"),
        );
        let uniform = wgpu::BufferBindingType::Uniform;
        let storage = wgpu::BufferBindingType::Storage { read_only: true };
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("raster"),
            entries: &[
                layout_entry(0, wgpu::ShaderStages::VERTEX_FRAGMENT, uniform),
                layout_entry(1, wgpu::ShaderStages::VERTEX_FRAGMENT, uniform),
            ],
        });
        let mesh_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("raster mesh"),
            entries: &[
                layout_entry(0, wgpu::ShaderStages::VERTEX, storage),
                layout_entry(1, wgpu::ShaderStages::VERTEX, storage),
            ],
        });
        let camera = uniform_buffer(ctx, "raster camera", std::mem::size_of::<CameraUniform>());
        let poses = uniform_buffer(
            ctx,
            "raster poses",
            std::mem::size_of::<PoseUniform>() * MAX_POSES as usize,
        );
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raster"),
            layout: &bgl,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: camera.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: poses.as_entire_binding(),
                },
            ],
        });
        let make = |kind: PipelineKind<'_>| {
            let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(kind.label),
                bind_group_layouts: &[Some(&bgl), Some(&mesh_layout)],
                immediate_size: 0,
            });
            let attribute = Some(wgpu::ColorTargetState {
                format: ATTRIBUTE_FORMAT,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            });
            let targets = [attribute.clone(), attribute];
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(kind.label),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(kind.vertex_entry),
                    compilation_options: Default::default(),
                    buffers: kind.buffers,
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    // Mesh triangles have (b-a) x (c-a) > 0 in y-down pixels: clockwise in y-up NDC.
                    front_face: wgpu::FrontFace::Cw,
                    cull_mode: (culling == Culling::True).then_some(wgpu::Face::Back),
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(kind.fragment_entry),
                    compilation_options: Default::default(),
                    targets: &targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let pipeline = make(PipelineKind {
            label: "raster",
            vertex_entry: "vs_main",
            fragment_entry: "fs_main",
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: (VERTEX_FLOATS * 4) as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3],
            })],
        });
        let id_pipeline = make(PipelineKind {
            label: "raster ids",
            vertex_entry: "vs_ids",
            fragment_entry: "fs_ids",
            buffers: &[],
        });
        Self {
            pipeline,
            id_pipeline,
            bind_group,
            mesh_layout,
            camera,
            poses,
            culling,
        }
    }

    fn write_uniforms(
        &self,
        ctx: &GpuContext,
        k: &Intrinsics,
        poses: &[Pose],
        targets: &RenderTargets,
    ) -> Result<(), GpuError> {
        let layout = targets.layout;
        if poses.len() > layout.capacity as usize {
            return Err(GpuError::Limits(format!(
                "{} poses do not fit a batch of {}",
                poses.len(),
                layout.capacity
            )));
        }
        if (k.width, k.height) != (layout.tile_width, layout.tile_height) {
            return Err(GpuError::Limits(format!(
                "intrinsics are for {}x{} but the targets are {}x{}",
                k.width, k.height, layout.tile_width, layout.tile_height
            )));
        }
        let uniforms: Vec<PoseUniform> = poses.iter().map(PoseUniform::from).collect();
        ctx.queue.write_buffer(
            &self.camera,
            0,
            bytemuck::bytes_of(&CameraUniform::new(k, self.culling)),
        );
        ctx.queue
            .write_buffer(&self.poses, 0, bytemuck::cast_slice(&uniforms));
        Ok(())
    }

    /// Records the render of `poses` (at most `targets.layout.capacity`) into `encoder`. The pose and camera
    /// uniforms are written through the queue, so submit before the next `encode` on this rasterizer.
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        mesh: &GpuMesh,
        k: &Intrinsics,
        poses: &[Pose],
        targets: &RenderTargets,
    ) -> Result<(), GpuError> {
        self.write_uniforms(ctx, k, poses, targets)?;
        let mut pass = begin_pass(encoder, targets);
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.set_bind_group(1, &self.mesh_group(ctx, mesh), &[]);
        pass.set_vertex_buffer(0, mesh.vertices.slice(..));
        pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
        let layout = targets.layout;
        for i in 0..poses.len() as u32 {
            let (x, y) = layout.origin(i);
            let (w, h) = (layout.tile_width, layout.tile_height);
            pass.set_viewport(x as f32, y as f32, w as f32, h as f32, 0.0, 1.0);
            pass.set_scissor_rect(x, y, w, h);
            pass.draw_indexed(0..mesh.index_count, 0, i..i + 1);
        }
        Ok(())
    }

    /// Records the render of one pose into tile 0 of `targets`, with the triangle index + 1 in `sem.a`
    /// (0 where background).
    pub fn encode_ids(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        mesh: &GpuMesh,
        k: &Intrinsics,
        pose: &Pose,
        targets: &RenderTargets,
    ) -> Result<(), GpuError> {
        if mesh.index_count / 3 >= MAX_ID_TRIANGLES {
            return Err(GpuError::Limits(format!(
                "{} triangles are more than an id render can name ({MAX_ID_TRIANGLES}): use a mesh stride",
                mesh.index_count / 3
            )));
        }
        self.write_uniforms(ctx, k, std::slice::from_ref(pose), targets)?;
        let mut pass = begin_pass(encoder, targets);
        pass.set_pipeline(&self.id_pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.set_bind_group(1, &self.mesh_group(ctx, mesh), &[]);
        pass.draw(0..mesh.index_count, 0..1);
        Ok(())
    }

    fn mesh_group(&self, ctx: &GpuContext, mesh: &GpuMesh) -> wgpu::BindGroup {
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raster mesh"),
            layout: &self.mesh_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: mesh.vertices.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: mesh.indices.as_entire_binding(),
                },
            ],
        })
    }

    /// Renders `poses` and reads the images back (tests, the CLI and pictures; the search never reads back).
    pub async fn render(
        &self,
        ctx: &GpuContext,
        mesh: &GpuMesh,
        k: &Intrinsics,
        poses: &[Pose],
    ) -> Result<Vec<Rendered>, GpuError> {
        let mut out = Vec::with_capacity(poses.len());
        let targets = RenderTargets::new(ctx, k.width, k.height, poses.len() as u32)?;
        let readers = targets.readers(ctx);
        for chunk in poses.chunks(targets.layout.capacity as usize) {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            ctx.scoped(|| self.encode(ctx, &mut enc, mesh, k, chunk, &targets))
                .await??;
            let images = targets.read(ctx, enc, &readers).await?;
            out.extend((0..chunk.len() as u32).map(|i| images.tile(i)));
        }
        Ok(out)
    }

    /// Renders one pose with triangle ids and reads both back (tests).
    pub async fn render_ids(
        &self,
        ctx: &GpuContext,
        mesh: &GpuMesh,
        k: &Intrinsics,
        pose: &Pose,
    ) -> Result<(Rendered, Vec<u32>), GpuError> {
        let targets = RenderTargets::new(ctx, k.width, k.height, 1)?;
        let readers = targets.readers(ctx);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped(|| self.encode_ids(ctx, &mut enc, mesh, k, pose, &targets))
            .await??;
        let images = targets.read(ctx, enc, &readers).await?;
        let mut rendered = images.tile(0);
        let ids = rendered.sem.iter().map(|p| p[3] as u32).collect();
        for p in &mut rendered.sem {
            p[3] = if p[3] > 0.0 { 1.0 } else { 0.0 };
        }
        Ok((rendered, ids))
    }
}

fn begin_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    targets: &RenderTargets,
) -> wgpu::RenderPass<'e> {
    let views: Vec<wgpu::TextureView> = [&targets.rgb, &targets.sem]
        .into_iter()
        .map(|t| t.create_view(&Default::default()))
        .collect();
    let clear = |view| {
        Some(wgpu::RenderPassColorAttachment {
            view,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                store: wgpu::StoreOp::Store,
            },
        })
    };
    let colour: Vec<_> = views.iter().map(clear).collect();
    let depth = targets.depth.create_view(&Default::default());
    encoder
        .begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("raster"),
            color_attachments: &colour,
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        })
        .forget_lifetime()
}
