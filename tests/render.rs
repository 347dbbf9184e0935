//! Renderer: reproduction of the reference at its own pose, GPU vs CPU twin, culling rules, real LM-O pairs.

mod common;

use glam::{DMat3, DVec3};
use refpose::capture::bop::BopScene;
use refpose::capture::Mask;
use refpose::cpu;
use refpose::geometry::rotation::random_rotations;
use refpose::geometry::{Intrinsics, Pose};
use refpose::gpu::raster::{GpuMesh, Rasterizer};
use refpose::mesh::{Mesh, MeshOptions};
use refpose::protocol::BopPair;
use refpose::render::{Culling, Rendered};

fn gpu_render(mesh: &Mesh, k: &Intrinsics, poses: &[Pose], culling: Culling) -> Vec<Rendered> {
    let ctx = common::gpu();
    let raster = Rasterizer::new(&ctx, culling);
    let m = GpuMesh::new(&ctx, mesh);
    pollster::block_on(raster.render(&ctx, &m, k, poses)).expect("GPU render")
}

/// Pixels whose 5x5 neighbourhood is entirely mesh vertices: away from silhouette edges and depth holes.
fn interior(mesh: &Mesh, width: u32, height: u32) -> Mask {
    let mut has_vertex = Mask::new(width, height);
    for &[u, v] in &mesh.pixels {
        has_vertex.set(u, v, true);
    }
    let mut out = Mask::new(width, height);
    for y in 2..height.saturating_sub(2) {
        for x in 2..width.saturating_sub(2) {
            let all = (y - 2..=y + 2).all(|yy| (x - 2..=x + 2).all(|xx| has_vertex.get(xx, yy)));
            out.set(x, y, all);
        }
    }
    out
}

/// Fraction of covered interior pixels whose RGB is within `tol` of the crop, and the interior's coverage.
fn reproduction(r: &Rendered, pair: &BopPair, mesh: &Mesh) -> (f64, f64) {
    let crop = &pair.reference.crop1;
    let inner = interior(mesh, crop.rgb.width, crop.rgb.height);
    let (mut inner_n, mut covered, mut close) = (0usize, 0usize, 0usize);
    for (i, &inside) in inner.data.iter().enumerate() {
        if !inside {
            continue;
        }
        inner_n += 1;
        if r.rgb[i][3] < 0.5 {
            continue;
        }
        covered += 1;
        let want = crop.rgb.data[i];
        if (0..3).all(|c| (r.rgb[i][c] - want[c]).abs() <= 2.0 / 255.0) {
            close += 1;
        }
    }
    (
        close as f64 / covered as f64,
        covered as f64 / inner_n as f64,
    )
}

fn camera_frame_mesh(pair: &BopPair) -> Mesh {
    Mesh::build(&pair.reference.crop1, &MeshOptions::default()).expect("mesh")
}

#[test]
fn reference_at_its_own_pose_reproduces_its_crop() {
    let pair = common::sample_pair();
    let mesh = camera_frame_mesh(&pair);
    let k = pair.reference.crop1.k;
    let gpu = &gpu_render(&mesh, &k, &[Pose::IDENTITY], Culling::Paper)[0];
    let cpu = cpu::raster::render_at(&mesh, &k, &Pose::IDENTITY, Culling::Paper);
    for (name, r) in [("gpu", gpu), ("cpu", &cpu)] {
        let (close, coverage) = reproduction(r, &pair, &mesh);
        println!("{name}: {:.4} of covered interior pixels within 2/255, interior coverage {coverage:.4}", close);
        assert!(
            close >= 0.99,
            "{name}: only {close} of covered interior pixels match the crop"
        );
        // The long-edge filter removes some steep interior triangles (the paper's rule), so not all of it.
        assert!(
            coverage >= 0.95,
            "{name}: only {coverage} of the interior is covered"
        );
    }
}

/// Pixel-wise agreement of two renders: fraction of pixels with the same coverage, and among pixels
/// covered by both the fraction whose 6 attributes agree within `tol`.
fn agreement(a: &Rendered, b: &Rendered, tol: f32) -> (f64, f64) {
    let (mut same_cov, mut both, mut close) = (0usize, 0usize, 0usize);
    for i in 0..a.rgb.len() {
        let (ca, cb) = (a.rgb[i][3] > 0.5, b.rgb[i][3] > 0.5);
        same_cov += usize::from(ca == cb);
        if ca && cb {
            both += 1;
            let d = (0..3)
                .map(|c| {
                    (a.rgb[i][c] - b.rgb[i][c])
                        .abs()
                        .max((a.sem[i][c] - b.sem[i][c]).abs())
                })
                .fold(0.0f32, f32::max);
            close += usize::from(d <= tol);
        }
    }
    (
        same_cov as f64 / a.rgb.len() as f64,
        close as f64 / both.max(1) as f64,
    )
}

#[test]
fn gpu_and_cpu_twin_agree() {
    let pair = common::sample_pair();
    let mut mesh = pair.mesh.clone();
    // Give the semantic channels a pattern so they are compared too.
    for (a, p) in mesh.attributes.iter_mut().zip(&mesh.pixels) {
        a[3] = (p[0] % 17) as f32 / 16.0;
        a[4] = (p[1] % 13) as f32 / 12.0;
        a[5] = 0.5;
    }
    let k = pair.loss_k();
    let mut poses = vec![pair.query_gt];
    poses.extend(random_rotations(5, 3).into_iter().map(|r| Pose {
        r,
        t: pair.query_gt.t,
    }));
    for culling in [Culling::Paper, Culling::True, Culling::None] {
        let gpu = gpu_render(&mesh, &k, &poses, culling);
        for (i, (g, pose)) in gpu.iter().zip(&poses).enumerate() {
            let c = cpu::raster::render_at(&mesh, &k, pose, culling);
            assert_box_is_the_render(&cpu::raster::render_box_at(&mesh, &k, pose, culling), &c);
            let (cov, close) = agreement(g, &c, 2e-3);
            println!("{culling:?} pose {i}: coverage agrees on {cov:.5}, attributes within 2e-3 on {close:.5}");
            // Tolerance: edge pixels may flip (vertex snapping, tie-breaking); values differ by float rounding.
            assert!(
                cov >= 0.9999,
                "{culling:?} pose {i}: coverage agrees on only {cov}"
            );
            assert!(
                close >= 0.999,
                "{culling:?} pose {i}: attributes agree on only {close}"
            );
        }
    }
}

/// The box render is the whole render within its box, and the whole render is background outside it.
fn assert_box_is_the_render(b: &cpu::raster::BoxRender, whole: &Rendered) {
    let (w, h) = (whole.width as usize, whole.height as usize);
    assert!(
        b.y0 + b.rows <= h && b.x0 + b.cols <= w,
        "the box lies in the image"
    );
    let n = b.rows * b.cols;
    for (i, (rgb, sem)) in whole.rgb.iter().zip(&whole.sem).enumerate() {
        let (y, x) = (i / w, i % w);
        let inside = (b.y0..b.y0 + b.rows).contains(&y) && (b.x0..b.x0 + b.cols).contains(&x);
        for c in 0..3 {
            let (r, s) = if inside {
                let j = c * n + (y - b.y0) * b.cols + x - b.x0;
                (b.rgb[j], b.sem[j])
            } else {
                (0.0, 0.0)
            };
            assert_eq!((rgb[c], sem[c]), (r, s), "pixel ({x}, {y}) channel {c}");
        }
    }
}

/// Two triangles over the same pixels: a red front-facing one at 2 m behind a green back-facing one at 1 m.
fn occluding_pair() -> (Mesh, Intrinsics) {
    let k = Intrinsics {
        fx: 100.0,
        fy: 100.0,
        cx: 31.5,
        cy: 31.5,
        width: 64,
        height: 64,
    };
    // Front-facing: (b-a) x (c-a) > 0 in y-down pixels.
    let tri = |z: f32, front: bool| {
        let s = 0.4 * z;
        let (a, b, c) = ([-s, -s, z], [s, -s, z], [-s, s, z]);
        if front {
            [a, b, c]
        } else {
            [a, c, b]
        }
    };
    let far = tri(2.0, true);
    let near = tri(1.0, false);
    let mesh = Mesh {
        positions: far.iter().chain(near.iter()).copied().collect(),
        attributes: [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]; 3]
            .into_iter()
            .chain([[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]; 3])
            .collect(),
        pixels: vec![[0, 0]; 6],
        triangles: vec![[0, 1, 2], [3, 4, 5]],
    };
    (mesh, k)
}

fn assert_px(got: [f32; 4], want: [f32; 4], what: &str) {
    let d = (0..4)
        .map(|c| (got[c] - want[c]).abs())
        .fold(0.0f32, f32::max);
    assert!(d < 1e-5, "{what}: got {got:?}, want {want:?}");
}

#[test]
fn culling_rules_on_a_synthetic_mesh() {
    let (mesh, k) = occluding_pair();
    // A pixel inside both triangles (upper left of the image centre).
    let i = (20 * 64 + 20) as usize;
    for (culling, want) in [
        (Culling::Paper, [0.0, 0.0, 0.0, 0.0]),
        (Culling::True, [1.0, 0.0, 0.0, 1.0]),
        (Culling::None, [0.0, 1.0, 0.0, 1.0]),
    ] {
        let gpu = gpu_render(&mesh, &k, &[Pose::IDENTITY], culling).remove(0);
        let cpu = cpu::raster::render_at(&mesh, &k, &Pose::IDENTITY, culling);
        assert_px(gpu.rgb[i], want, &format!("GPU {culling:?}"));
        assert_px(cpu.rgb[i], want, &format!("CPU {culling:?}"));
    }
    // Turned around (pi about y, pushed back): the red triangle is now nearest and faces away, the green
    // one behind it faces the camera. Paper: background; true culling: green.
    let flip = Pose {
        r: DMat3::from_rotation_y(std::f64::consts::PI),
        t: DVec3::new(0.0, 0.0, 3.0),
    };
    let j = (20 * 64 + 43) as usize; // mirrored in x
    for (culling, want) in [
        (Culling::Paper, [0.0; 4]),
        (Culling::True, [0.0, 1.0, 0.0, 1.0]),
    ] {
        let cpu = cpu::raster::render_at(&mesh, &k, &flip, culling);
        let gpu = gpu_render(&mesh, &k, &[flip], culling).remove(0);
        assert_px(cpu.rgb[j], want, &format!("CPU turned {culling:?}"));
        assert_px(gpu.rgb[j], want, &format!("GPU turned {culling:?}"));
    }
}

#[test]
fn batched_renders_equal_single_renders() {
    let pair = common::sample_pair();
    let k = pair.loss_k().scaled(0.25);
    let poses: Vec<Pose> = random_rotations(7, 11)
        .into_iter()
        .map(|r| Pose {
            r,
            t: pair.query_gt.t,
        })
        .collect();
    let batch = gpu_render(&pair.mesh, &k, &poses, Culling::Paper);
    for (i, pose) in poses.iter().enumerate() {
        let single =
            gpu_render(&pair.mesh, &k, std::slice::from_ref(pose), Culling::Paper).remove(0);
        // A tile's viewport offset changes float rounding before the rasterizer's snapping, so an edge
        // pixel may flip and interpolated values move by float rounding.
        let (cov, close) = agreement(&batch[i], &single, 1e-3);
        assert!(
            cov >= 0.999 && close >= 0.999,
            "pose {i}: coverage {cov}, values {close}"
        );
    }
}

#[test]
fn real_lmo_pairs_overlap_the_query_mask_at_the_gt_pose() {
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let scene = BopScene::open(&lmo, 2).expect("scene");
    // Well-visible instances (visib_fract > 0.9, mask_agreement > 0.9 in scene_gt_info_render.json).
    let pairs = [
        (5, 1107, 79),
        (12, 310, 266),
        (11, 322, 41),
        (10, 703, 1157),
        (12, 754, 918),
    ];
    for (obj, r, q) in pairs {
        let pair = common::paper_pair(&scene, obj, r, q);
        let render =
            gpu_render(&pair.mesh, &pair.loss_k(), &[pair.query_gt], Culling::Paper).remove(0);
        let iou = render.coverage().iou(&pair.query.crop2.mask);
        println!("object {obj} {r} -> {q}: IoU {iou:.3}");
        assert!(iou >= 0.8, "object {obj} {r} -> {q}: IoU {iou}");
    }
}

#[test]
fn a_mesh_out_of_view_renders_an_empty_box() {
    let pair = common::sample_pair();
    let k = pair.loss_k();
    for t in [DVec3::new(100.0, 0.0, 1.0), DVec3::new(0.0, 0.0, -1.0)] {
        let pose = Pose {
            r: DMat3::IDENTITY,
            t,
        };
        let b = cpu::raster::render_box_at(&pair.mesh, &k, &pose, Culling::Paper);
        assert_eq!(
            b.rows * b.cols,
            0,
            "{t}: {}x{} at ({}, {})",
            b.cols,
            b.rows,
            b.x0,
            b.y0
        );
        assert_box_is_the_render(
            &b,
            &cpu::raster::render_at(&pair.mesh, &k, &pose, Culling::Paper),
        );
    }
}
