// Rasterizer of the 2.5D mesh: one draw per pose, each into its own tile (viewport) of an atlas.
// CPU twin: crate/cpu/raster.rs.

const MAX_POSES: u32 = 1024u;

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<uniform> poses: array<Pose, MAX_POSES>;

struct VertexIn {
    @location(0) position: vec3f,
    @location(1) rgb: vec3f,
    @location(2) sem: vec3f,
}

struct VertexOut {
    @builtin(position) clip: vec4f,
    // Affine in screen space, as the paper's renderer (it passed w = 1).
    @location(0) @interpolate(linear) rgb: vec3f,
    @location(1) @interpolate(linear) sem: vec3f,
}

// Pixel coordinates (integer = pixel centre) -> clip space with w = z, so that depth is the exact plane
// depth and clipping against z = near works.
fn to_clip(p: vec3f) -> vec4f {
    let u = camera.fx * p.x / p.z + camera.cx;
    let v = camera.fy * p.y / p.z + camera.cy;
    let ndc_x = 2.0 * (u + 0.5) / camera.width - 1.0;
    let ndc_y = 1.0 - 2.0 * (v + 0.5) / camera.height;
    let ndc_z = camera.far / (camera.far - camera.near) * (1.0 - camera.near / p.z);
    return vec4f(ndc_x * p.z, ndc_y * p.z, ndc_z * p.z, p.z);
}

@vertex
fn vs_main(in: VertexIn, @builtin(instance_index) pose_index: u32) -> VertexOut {
    return shade_vertex(in, pose_index);
}

fn shade_vertex(in: VertexIn, pose_index: u32) -> VertexOut {
    let pose = poses[pose_index];
    let p = vec3f(dot(pose.r0.xyz, in.position), dot(pose.r1.xyz, in.position), dot(pose.r2.xyz, in.position))
        + pose.t.xyz;
    var out: VertexOut;
    out.clip = to_clip(p);
    out.rgb = in.rgb;
    out.sem = in.sem;
    return out;
}

struct FragmentOut {
    // .a = 1 where the object is drawn.
    @location(0) rgb: vec4f,
    @location(1) sem: vec4f,
}

@fragment
fn fs_main(in: VertexOut, @builtin(front_facing) front: bool) -> FragmentOut {
    return shade_fragment(in.rgb, in.sem, front);
}

fn shade_fragment(rgb: vec3f, sem: vec3f, front: bool) -> FragmentOut {
    var out: FragmentOut;
    if (front || camera.shade_back == 1u) {
        out.rgb = vec4f(rgb, 1.0);
        out.sem = vec4f(sem, 1.0);
    } else {
        out.rgb = vec4f(0.0);
        out.sem = vec4f(0.0);
    }
    return out;
}

// ---- The same rasterization with triangle ids, for refinement: the vertex stage pulls corners from the
// mesh buffers, so `vertex_index / 3` is the triangle. One pose (index 0).

@group(1) @binding(0) var<storage, read> mesh_vertices: array<f32>;
@group(1) @binding(1) var<storage, read> mesh_indices: array<u32>;

const VERTEX_FLOATS: u32 = 9u;

struct IdVertexOut {
    @builtin(position) clip: vec4f,
    @location(0) @interpolate(linear) rgb: vec3f,
    @location(1) @interpolate(linear) sem: vec3f,
    @location(2) @interpolate(flat) tri: u32,
}

@vertex
fn vs_ids(@builtin(vertex_index) corner: u32) -> IdVertexOut {
    let v = mesh_indices[corner] * VERTEX_FLOATS;
    var in: VertexIn;
    in.position = vec3f(mesh_vertices[v], mesh_vertices[v + 1u], mesh_vertices[v + 2u]);
    in.rgb = vec3f(mesh_vertices[v + 3u], mesh_vertices[v + 4u], mesh_vertices[v + 5u]);
    in.sem = vec3f(mesh_vertices[v + 6u], mesh_vertices[v + 7u], mesh_vertices[v + 8u]);
    let base = shade_vertex(in, 0u);
    var out: IdVertexOut;
    out.clip = base.clip;
    out.rgb = base.rgb;
    out.sem = base.sem;
    out.tri = corner / 3u;
    return out;
}

// Two Rgba32Float targets already use WebGPU's 32 bytes per sample, so the triangle index + 1 (0 where
// background) replaces the coverage in `sem.a`: exact as f32 below 2^24 triangles.
@fragment
fn fs_ids(in: IdVertexOut, @builtin(front_facing) front: bool) -> FragmentOut {
    var out = shade_fragment(in.rgb, in.sem, front);
    out.sem.a = select(0.0, f32(in.tri + 1u), out.rgb.a > 0.0);
    return out;
}
