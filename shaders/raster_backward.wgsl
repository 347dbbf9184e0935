// Gradient of the loss with respect to the pose through attribute interpolation (no silhouette term).
// CPU twin: crate/cpu/raster_backward.rs, which derives the formulas.
//
// Pass 1 (`pixel_gradients`): one invocation per pixel computes the 12 terms dL/dR (row-major) and dL/dt of
// its triangle and a workgroup sums them into `partials`. Pass 2 (`reduce`): one workgroup sums the partials.

struct Params {
    // dL/d(attribute) = scale.x * grads[0..3] + scale.y * grads[3..6] (e.g. -w_rgb, -w_sem).
    scale: vec2f,
    partial_count: u32,
    _pad: u32,
}

const TERMS: u32 = 12u;
const VERTEX_FLOATS: u32 = 9u;
const WG: u32 = 256u;

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<uniform> pose: Pose;
@group(0) @binding(2) var<uniform> params: Params;
@group(0) @binding(3) var<storage, read> mesh_vertices: array<f32>;
@group(0) @binding(4) var<storage, read> mesh_indices: array<u32>;
// An id render (`fs_ids`): triangle index + 1 in .a, 0 where background.
@group(0) @binding(5) var ids: texture_2d<f32>;
@group(0) @binding(6) var<storage, read> grads: array<f32>;
@group(0) @binding(7) var<storage, read_write> partials: array<f32>;
@group(0) @binding(8) var<storage, read_write> total: array<f32, 12>;

var<workgroup> sums: array<array<f32, 12>, 256>;

fn corner(tri: u32, k: u32) -> u32 {
    return mesh_indices[3u * tri + k] * VERTEX_FLOATS;
}

fn position(v: u32) -> vec3f {
    return vec3f(mesh_vertices[v], mesh_vertices[v + 1u], mesh_vertices[v + 2u]);
}

fn vertex_attribute(v: u32, c: u32) -> f32 {
    return mesh_vertices[v + 3u + c];
}

fn pixel_gradient(tri: u32, px: vec2f, g: array<f32, 6>) -> array<f32, 12> {
    var out: array<f32, 12>;
    var x: array<vec3f, 3>;
    var p: array<vec3f, 3>;
    var s: array<vec2f, 3>;
    for (var k = 0u; k < 3u; k++) {
        x[k] = position(corner(tri, k));
        p[k] = vec3f(dot(pose.r0.xyz, x[k]), dot(pose.r1.xyz, x[k]), dot(pose.r2.xyz, x[k])) + pose.t.xyz;
        s[k] = vec2f(camera.fx * p[k].x / p[k].z + camera.cx, camera.fy * p[k].y / p[k].z + camera.cy);
    }
    let m = mat3x3f(vec3f(s[0], 1.0), vec3f(s[1], 1.0), vec3f(s[2], 1.0));
    let det = determinant(m);
    if (abs(det) < 1e-12) {
        return out;
    }
    // Rows of M^-1 are the columns of the transposed inverse.
    let minv_t = transpose(inverse3(m, det));
    var b: array<f32, 3>;
    var gamma = vec2f(0.0);
    for (var j = 0u; j < 3u; j++) {
        let row = minv_t[j];
        b[j] = row.x * px.x + row.y * px.y + row.z;
        var d_b = 0.0;
        let v = corner(tri, j);
        for (var c = 0u; c < 6u; c++) {
            d_b += g[c] * vertex_attribute(v, c);
        }
        gamma += d_b * row.xy;
    }
    for (var k = 0u; k < 3u; k++) {
        let d_s = -b[k] * gamma;
        let z = p[k].z;
        let d_p = vec3f(
            d_s.x * camera.fx / z,
            d_s.y * camera.fy / z,
            -(d_s.x * camera.fx * p[k].x + d_s.y * camera.fy * p[k].y) / (z * z),
        );
        for (var i = 0u; i < 3u; i++) {
            for (var j = 0u; j < 3u; j++) {
                out[3u * i + j] += d_p[i] * x[k][j];
            }
            out[9u + i] += d_p[i];
        }
    }
    return out;
}

// WGSL has no matrix inverse: the adjugate over the determinant.
fn inverse3(m: mat3x3f, det: f32) -> mat3x3f {
    let a = m[0];
    let b = m[1];
    let c = m[2];
    return transpose(mat3x3f(cross(b, c), cross(c, a), cross(a, b))) * (1.0 / det);
}

fn reduce_workgroup(lid: u32) {
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        workgroupBarrier();
        if (lid < stride) {
            for (var t = 0u; t < TERMS; t++) {
                sums[lid][t] += sums[lid + stride][t];
            }
        }
    }
}

@compute @workgroup_size(16, 16)
fn pixel_gradients(
    @builtin(global_invocation_id) gid: vec3u,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3u,
    @builtin(num_workgroups) nwg: vec3u,
) {
    let w = u32(camera.width);
    let h = u32(camera.height);
    var terms: array<f32, 12>;
    if (gid.x < w && gid.y < h) {
        let id = u32(textureLoad(ids, vec2u(gid.x, gid.y), 0).a);
        if (id > 0u) {
            let plane = w * h;
            let i = gid.y * w + gid.x;
            var g: array<f32, 6>;
            for (var c = 0u; c < 3u; c++) {
                g[c] = params.scale.x * grads[c * plane + i];
                g[3u + c] = params.scale.y * grads[(3u + c) * plane + i];
            }
            terms = pixel_gradient(id - 1u, vec2f(f32(gid.x), f32(gid.y)), g);
        }
    }
    sums[lid] = terms;
    reduce_workgroup(lid);
    if (lid == 0u) {
        let slot = (wid.y * nwg.x + wid.x) * TERMS;
        for (var t = 0u; t < TERMS; t++) {
            partials[slot + t] = sums[0][t];
        }
    }
}

@compute @workgroup_size(256)
fn reduce(@builtin(local_invocation_index) lid: u32) {
    var acc: array<f32, 12>;
    for (var s = lid; s < params.partial_count; s += WG) {
        for (var t = 0u; t < TERMS; t++) {
            acc[t] += partials[s * TERMS + t];
        }
    }
    sums[lid] = acc;
    reduce_workgroup(lid);
    if (lid == 0u) {
        for (var t = 0u; t < TERMS; t++) {
            total[t] = sums[0][t];
        }
    }
}
