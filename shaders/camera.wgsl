// Camera and pose uniforms shared by raster.wgsl and raster_backward.wgsl (prepended to both by the Rust
// side: WGSL has no include). Layouts: crate/render.rs (CameraUniform, PoseUniform).

struct Camera {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    // Tile size in pixels.
    width: f32,
    height: f32,
    near: f32,
    far: f32,
    // 1: back-facing fragments are shaded like front ones (Culling::None); 0: they output background.
    shade_back: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Rows of R, and t in .xyz of the last vector.
struct Pose {
    r0: vec4f,
    r1: vec4f,
    r2: vec4f,
    t: vec4f,
}
