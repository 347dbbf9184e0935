//! MS-SSIM: the CPU twin and the GPU kernels against the oracles in `../shared/oracles/msssim/`
//! (pytorch-msssim 1.0 for `standard`, the paper's loss for `paper`), finite differences, batching,
//! and GPU-vs-CPU agreement. Oracle tests skip with a message when the folder is absent; GPU tests
//! fail when there is no adapter (CI installs lavapipe).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use refpose::cpu::msssim::{ImageBox, MsSsimError, Target, Variant, CHANNELS};
use refpose::gpu::msssim::{upload_atlas, AtlasBatch, MsSsim, OutSlot};
use refpose::gpu::{AtlasLayout, GpuContext};
use serde::Deserialize;

#[derive(Deserialize)]
struct Cases {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    height: usize,
    width: usize,
    x: String,
    y: String,
    ms_ssim_standard: f64,
    ms_ssim_paper: f64,
    grad_standard: String,
    grad_paper: String,
}

impl Case {
    fn expected(&self, v: Variant) -> f64 {
        match v {
            Variant::Standard => self.ms_ssim_standard,
            Variant::Paper => self.ms_ssim_paper,
        }
    }

    fn grad_file(&self, v: Variant) -> &str {
        match v {
            Variant::Standard => &self.grad_standard,
            Variant::Paper => &self.grad_paper,
        }
    }
}

/// One oracle case loaded: x, y as `[3][h][w]` in [0, 1].
struct Loaded {
    case: Case,
    x: Vec<f32>,
    y: Vec<f32>,
    dir: PathBuf,
}

impl Loaded {
    fn grad(&self, v: Variant) -> Vec<f32> {
        let bytes =
            std::fs::read(self.dir.join(self.case.grad_file(v))).expect("oracle gradient readable");
        bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    }
}

fn oracle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/oracles/msssim")
}

/// The oracle cases, or `None` (with a message) when the folder is absent.
fn oracles(test: &str) -> Option<Vec<Loaded>> {
    let dir = oracle_dir();
    let Ok(text) = std::fs::read_to_string(dir.join("cases.json")) else {
        eprintln!("{test}: skipped, no oracles at {}", dir.display());
        return None;
    };
    let cases: Cases = serde_json::from_str(&text).expect("cases.json parses");
    Some(
        cases
            .cases
            .into_iter()
            .map(|case| {
                let x = load_planar(&dir.join(&case.x), case.height, case.width);
                let y = load_planar(&dir.join(&case.y), case.height, case.width);
                Loaded {
                    case,
                    x,
                    y,
                    dir: dir.clone(),
                }
            })
            .collect(),
    )
}

fn load_planar(path: &Path, height: usize, width: usize) -> Vec<f32> {
    let img = image::open(path).expect("oracle image decodes").to_rgb8();
    assert_eq!(
        (img.height() as usize, img.width() as usize),
        (height, width)
    );
    let mut out = vec![0.0; CHANNELS * height * width];
    for (col, row, p) in img.enumerate_pixels() {
        for c in 0..CHANNELS {
            out[(c * height + row as usize) * width + col as usize] = f32::from(p[c]) / 255.0;
        }
    }
    out
}

/// Relative L2 error of `got` against `want`.
fn rel_l2(got: &[f64], want: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len());
    let mut num = 0.0;
    let mut den = 0.0;
    for (g, w) in got.iter().zip(want) {
        let w = f64::from(*w);
        num += (g - w) * (g - w);
        den += w * w;
    }
    (num / den).sqrt()
}

/// A smooth random-looking `[3][h][w]` image in [0, 1] from a seed (no RNG dependency).
fn synthetic(height: usize, width: usize, seed: u32) -> Vec<f32> {
    let s = seed as f32;
    let mut out = vec![0.0; CHANNELS * height * width];
    for c in 0..CHANNELS {
        for row in 0..height {
            for col in 0..width {
                let (r, q, k) = (row as f32, col as f32, c as f32);
                let hash =
                    ((r * 12.9898 + q * 78.233 + k * 37.719 + s * 4.581).sin() * 43758.547).fract();
                let smooth = 0.5 + 0.3 * (0.07 * r + 0.05 * q * (1.0 + 0.1 * s) + k + s).sin();
                out[(c * height + row) * width + col] =
                    (0.7 * smooth + 0.3 * hash.abs()).clamp(0.0, 1.0);
            }
        }
    }
    out
}

fn gpu() -> &'static GpuContext {
    static CTX: OnceLock<GpuContext> = OnceLock::new();
    CTX.get_or_init(|| {
        GpuContext::new_blocking()
            .unwrap_or_else(|e| panic!("GPU tests need an adapter (CI installs lavapipe): {e}"))
    })
}

/// GPU values and gradients of `images` (each `[3][h][w]`) against `target`, all in one atlas.
fn gpu_eval(
    variant: Variant,
    target: &[f32],
    images: &[&[f32]],
    h: usize,
    w: usize,
) -> (Vec<f32>, Vec<f32>) {
    let ctx = gpu();
    let mut ms = MsSsim::new(ctx, variant, h as u32, w as u32).unwrap_or_else(|e| panic!("{e}"));
    ms.set_target(ctx, target).unwrap_or_else(|e| panic!("{e}"));
    let layout = AtlasLayout::fit(
        w as u32,
        h as u32,
        images.len() as u32,
        ctx.limits.max_texture_dimension_2d,
    )
    .expect("atlas fits");
    let atlas = upload_atlas(ctx, layout, images).unwrap_or_else(|e| panic!("{e}"));
    let view = atlas.create_view(&Default::default());
    let batch = AtlasBatch {
        view: &view,
        layout,
        first: 0,
        count: images.len() as u32,
    };
    let values = pollster::block_on(ms.score(ctx, &batch)).unwrap_or_else(|e| panic!("{e}"));
    let (grad_values, grads) =
        pollster::block_on(ms.score_and_grad(ctx, &batch)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        values, grad_values,
        "forward values agree between score and score_and_grad"
    );
    (values, grads)
}

#[test]
fn cpu_matches_oracles() {
    let Some(cases) = oracles("cpu_matches_oracles") else {
        return;
    };
    for l in &cases {
        let target = Target::new(&l.y, l.case.height, l.case.width).expect("valid target");
        for v in Variant::ALL {
            let (value, grad) = target.ms_ssim_grad(&l.x, v).expect("valid image");
            let want = l.case.expected(v);
            assert!(
                (value - want).abs() < 1e-5,
                "{} {v}: {value} vs oracle {want}",
                l.case.name
            );
            let forward_only = target.ms_ssim(&l.x, v).expect("valid image");
            // The forward pass sums only the lit windows (the rest from a table): equal up to
            // the order of the sums.
            assert!(
                (value - forward_only).abs() < 1e-12,
                "{value} vs {forward_only}"
            );
            // The search's f32 path: within 1e-5 of the oracle and 1e-6 of the f64 twin (measured 2e-8).
            let fast = target.ms_ssim_f32(&l.x, v).expect("valid image");
            assert!(
                (fast - want).abs() < 1e-5 && (fast - value).abs() < 1e-6,
                "{} {v}: f32 {fast} vs oracle {want}, f64 {value}",
                l.case.name
            );
            eprintln!(
                "{} {v}: f32 value off the f64 one by {:.2e}",
                l.case.name,
                fast - value
            );
            let err = rel_l2(&grad, &l.grad(v));
            assert!(
                err <= 1e-3,
                "{} {v}: gradient relative L2 error {err}",
                l.case.name
            );
            eprintln!(
                "{} {v}: value error {:.2e}, gradient rel L2 {err:.2e}",
                l.case.name,
                value - want
            );
        }
    }
}

#[test]
fn cpu_gradient_matches_finite_differences() {
    let (h, w) = (161, 167);
    let x = synthetic(h, w, 1);
    let y = synthetic(h, w, 2);
    let target = Target::new(&y, h, w).expect("valid target");
    let pixels = [
        (0, 0, 0),
        (0, 80, 83),
        (1, 160, 166),
        (2, 7, 150),
        (1, 100, 3),
        (2, 159, 80),
    ];
    for v in Variant::ALL {
        let (_, grad) = target.ms_ssim_grad(&x, v).expect("valid image");
        for (c, row, col) in pixels {
            let i = (c * h + row) * w + col;
            let eps = 1.0 / 1024.0;
            let mut xp = x.clone();
            xp[i] += eps;
            let mut xm = x.clone();
            xm[i] -= eps;
            let step = f64::from(xp[i]) - f64::from(xm[i]);
            let fd =
                (target.ms_ssim(&xp, v).expect("ok") - target.ms_ssim(&xm, v).expect("ok")) / step;
            let tol = 1e-3 * grad[i].abs().max(1e-4);
            assert!(
                (fd - grad[i]).abs() <= tol,
                "{v} pixel {c},{row},{col}: analytic {} vs fd {fd}",
                grad[i]
            );
        }
    }
}

#[test]
fn gpu_matches_oracles_and_cpu() {
    let Some(cases) = oracles("gpu_matches_oracles_and_cpu") else {
        return;
    };
    for l in &cases {
        let (h, w) = (l.case.height, l.case.width);
        let target = Target::new(&l.y, h, w).expect("valid target");
        for v in Variant::ALL {
            let (values, grad) = gpu_eval(v, &l.y, &[&l.x], h, w);
            let want = l.case.expected(v);
            assert!(
                (f64::from(values[0]) - want).abs() < 1e-4,
                "{} {v}: GPU {} vs oracle {want}",
                l.case.name,
                values[0]
            );
            let grad: Vec<f64> = grad.iter().map(|&g| f64::from(g)).collect();
            let err = rel_l2(&grad, &l.grad(v));
            assert!(
                err <= 1e-2,
                "{} {v}: GPU gradient relative L2 error {err}",
                l.case.name
            );
            let (_, cpu_grad) = target.ms_ssim_grad(&l.x, v).expect("valid image");
            let cpu_grad: Vec<f32> = cpu_grad.iter().map(|&g| g as f32).collect();
            let err_cpu = rel_l2(&grad, &cpu_grad);
            assert!(
                err_cpu <= 1e-2,
                "{} {v}: GPU vs CPU gradient relative L2 error {err_cpu}",
                l.case.name
            );
            eprintln!(
                "{} {v}: GPU value error {:.2e}, gradient rel L2 {err:.2e} (oracle), {err_cpu:.2e} (CPU)",
                l.case.name,
                f64::from(values[0]) - want
            );
        }
    }
}

#[test]
fn gpu_batch_equals_single_and_cpu() {
    let (h, w) = (161, 171);
    let y = synthetic(h, w, 100);
    let target = Target::new(&y, h, w).expect("valid target");
    let images: Vec<Vec<f32>> = (0..5).map(|i| synthetic(h, w, i)).collect();
    let refs: Vec<&[f32]> = images.iter().map(|v| v.as_slice()).collect();
    let plane = CHANNELS * h * w;
    for v in Variant::ALL {
        let (values, grads) = gpu_eval(v, &y, &refs, h, w);
        for (i, img) in images.iter().enumerate() {
            let (one_value, one_grad) = gpu_eval(v, &y, &[img], h, w);
            assert!(
                (values[i] - one_value[0]).abs() <= 1e-6,
                "{v} image {i}: batch {} vs single {}",
                values[i],
                one_value[0]
            );
            let batch_grad: Vec<f64> = grads[i * plane..(i + 1) * plane]
                .iter()
                .map(|&g| f64::from(g))
                .collect();
            assert!(
                rel_l2(&batch_grad, &one_grad) <= 1e-6,
                "{v} image {i}: batch gradient differs from single"
            );
            let (cpu_value, cpu_grad) = target.ms_ssim_grad(img, v).expect("valid image");
            assert!(
                (f64::from(values[i]) - cpu_value).abs() < 1e-4,
                "{v} image {i}: GPU {} vs CPU {cpu_value}",
                values[i]
            );
            let cpu_grad: Vec<f32> = cpu_grad.iter().map(|&g| g as f32).collect();
            let err = rel_l2(&batch_grad, &cpu_grad);
            assert!(
                err <= 1e-2,
                "{v} image {i}: GPU vs CPU gradient relative L2 error {err}"
            );
        }
    }
}

/// Two groups side by side in one encoder (as RGB and semantic maps will be), more images than
/// one internal chunk, and a batch that starts past the first tile.
#[test]
fn gpu_calls_share_an_encoder_and_chunk() {
    let ctx = gpu();
    let (h, w) = (161, 161);
    let targets = [synthetic(h, w, 200), synthetic(h, w, 201)];
    let mut groups = Vec::new();
    for t in &targets {
        let mut ms = MsSsim::new(ctx, Variant::Standard, h as u32, w as u32)
            .unwrap_or_else(|e| panic!("{e}"));
        ms.set_target(ctx, t).unwrap_or_else(|e| panic!("{e}"));
        groups.push(ms);
    }
    let n = groups[0].chunk_size() + 5;
    let images: Vec<Vec<f32>> = (0..n + 1).map(|i| synthetic(h, w, 300 + i)).collect();
    let refs: Vec<&[f32]> = images.iter().map(|v| v.as_slice()).collect();
    let layout = AtlasLayout::fit(
        w as u32,
        h as u32,
        n + 1,
        ctx.limits.max_texture_dimension_2d,
    )
    .expect("fits");
    let atlas = upload_atlas(ctx, layout, &refs).unwrap_or_else(|e| panic!("{e}"));
    let view = atlas.create_view(&Default::default());
    let batch = AtlasBatch {
        view: &view,
        layout,
        first: 1,
        count: n,
    };
    let out = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: u64::from(4 * (2 * n + 3)),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    for (g, ms) in groups.iter().enumerate() {
        let slot = OutSlot {
            buffer: &out,
            offset_elems: 3 + g as u32 * n,
        };
        ms.encode(ctx, &mut encoder, &batch, slot)
            .unwrap_or_else(|e| panic!("{e}"));
    }
    ctx.queue.submit([encoder.finish()]);
    let values = pollster::block_on(refpose::gpu::readback::read_f32(
        ctx,
        &out,
        (2 * n + 3) as usize,
    ))
    .unwrap_or_else(|e| panic!("{e}"));
    for (g, t) in targets.iter().enumerate() {
        let target = Target::new(t, h, w).expect("valid target");
        for i in 0..n as usize {
            let cpu = target
                .ms_ssim(&images[i + 1], Variant::Standard)
                .expect("valid image");
            let got = f64::from(values[3 + g * n as usize + i]);
            assert!(
                (got - cpu).abs() < 1e-4,
                "group {g} image {i}: GPU {got} vs CPU {cpu}"
            );
        }
    }
}

#[test]
fn gpu_rejects_bad_requests_with_errors() {
    let ctx = gpu();
    let small = MsSsim::new(ctx, Variant::Paper, 100, 200)
        .err()
        .expect("too small is an error");
    assert!(small.to_string().contains("161x161"), "{small}");
    let mut ms = MsSsim::new(ctx, Variant::Paper, 161, 161).unwrap_or_else(|e| panic!("{e}"));
    assert!(ms.set_target(ctx, &[0.0; 10]).is_err());
    let layout = AtlasLayout::fit(171, 161, 1, 8192).expect("fits");
    let img = synthetic(161, 171, 0);
    let atlas = upload_atlas(ctx, layout, &[&img]).unwrap_or_else(|e| panic!("{e}"));
    let view = atlas.create_view(&Default::default());
    let batch = AtlasBatch {
        view: &view,
        layout,
        first: 0,
        count: 1,
    };
    let before_target = pollster::block_on(ms.score(ctx, &batch)).expect_err("no target yet");
    assert!(
        before_target.to_string().contains("set_target"),
        "{before_target}"
    );
    ms.set_target(ctx, &synthetic(161, 161, 1))
        .unwrap_or_else(|e| panic!("{e}"));
    let wrong_size = pollster::block_on(ms.score(ctx, &batch)).expect_err("tile size mismatch");
    assert!(wrong_size.to_string().contains("161x171"), "{wrong_size}");
}

/// `img` with every pixel outside the disc (centre row, col; radius) set to zero.
fn disc(mut img: Vec<f32>, h: usize, w: usize, centre: (f32, f32), radius: f32) -> Vec<f32> {
    for (i, v) in img.iter_mut().enumerate() {
        let (row, col) = ((i / w % h) as f32, (i % w) as f32);
        if (row - centre.0).hypot(col - centre.1) > radius {
            *v = 0.0;
        }
    }
    img
}

#[test]
fn lit_window_forward_equals_the_whole_map() {
    // Odd sizes, so that every pooling pads; objects in the middle, on a corner and an edge, a
    // single pixel and nothing at all.
    let (h, w) = (181, 243);
    let y = disc(synthetic(h, w, 3), h, w, (90.0, 120.0), 60.0);
    let target = Target::new(&y, h, w).expect("valid target");
    let renders = [
        disc(synthetic(h, w, 4), h, w, (80.0, 130.0), 50.0),
        disc(synthetic(h, w, 5), h, w, (0.0, 0.0), 40.0),
        disc(synthetic(h, w, 6), h, w, (180.0, 100.0), 30.0),
        disc(synthetic(h, w, 7), h, w, (33.0, 201.0), 0.5),
        vec![0.0; CHANNELS * h * w],
    ];
    let images: Vec<&[f32]> = renders.iter().map(Vec::as_slice).collect();
    for v in Variant::ALL {
        let (gpu_values, _) = gpu_eval(v, &y, &images, h, w);
        for (i, x) in renders.iter().enumerate() {
            let lit = target.ms_ssim(x, v).expect("valid image");
            let (whole, _) = target.ms_ssim_grad(x, v).expect("valid image");
            assert!(
                (lit - whole).abs() < 1e-12,
                "{v} render {i}: lit window {lit} vs whole map {whole}"
            );
            assert!(
                (lit - f64::from(gpu_values[i])).abs() < 1e-5,
                "{v} render {i}: CPU {lit} vs GPU {}",
                gpu_values[i]
            );
            let fast = target.ms_ssim_f32(x, v).expect("valid image");
            assert!(
                (fast - lit).abs() < 1e-6 && (fast - f64::from(gpu_values[i])).abs() < 1e-5,
                "{v} render {i}: f32 {fast} vs f64 {lit}, GPU {}",
                gpu_values[i]
            );
            eprintln!("{v} render {i}: f32 off f64 by {:.2e}", fast - lit);
            // Given as its lit box (or a box around it), the image scores the same, bit for bit.
            let (r0, r1, c0, c1) = lit_box(x, h, w).unwrap_or((0, 0, 0, 0));
            for grow in [0, 7] {
                let (r0, c0) = (r0.saturating_sub(grow), c0.saturating_sub(grow));
                let (r1, c1) = ((r1 + grow).min(h), (c1 + grow).min(w));
                let mut data = Vec::new();
                for c in 0..CHANNELS {
                    for row in r0..r1 {
                        data.extend_from_slice(&x[(c * h + row) * w + c0..(c * h + row) * w + c1]);
                    }
                }
                let cut = ImageBox {
                    r0,
                    c0,
                    rows: r1 - r0,
                    cols: c1 - c0,
                    data: &data,
                };
                assert_eq!(target.ms_ssim_f32_box(&cut, v).expect("a box"), fast);
            }
            let past_the_edge = ImageBox {
                r0: h - 1,
                c0: 0,
                rows: 2,
                cols: 1,
                data: &[0.0; 6],
            };
            let refused = target.ms_ssim_f32_box(&past_the_edge, v);
            assert!(
                matches!(refused, Err(MsSsimError::OutsideBox { .. })),
                "{refused:?}"
            );
            let (lit_value, lit_grad) = target.ms_ssim_grad_lit(x, v).expect("valid image");
            let (_, whole_grad) = target.ms_ssim_grad(x, v).expect("valid image");
            assert!((lit_value - whole).abs() < 1e-12);
            let bbox = lit_box(x, h, w);
            for (p, (a, b)) in lit_grad.iter().zip(&whole_grad).enumerate() {
                let (row, col) = (p / w % h, p % w);
                let inside = bbox.is_some_and(|(r0, r1, c0, c1)| {
                    (r0..r1).contains(&row) && (c0..c1).contains(&col)
                });
                if inside {
                    assert!(
                        (a - b).abs() <= 1e-12 * b.abs().max(1e-6),
                        "{v} render {i} pixel {p}: lit {a} vs whole {b}"
                    );
                } else {
                    assert_eq!(*a, 0.0, "{v} render {i} pixel {p} outside the lit box");
                }
            }
        }
    }
}

/// Rows r0..r1 and columns c0..c1 holding the non-zero pixels of a `[3][h][w]` image.
fn lit_box(x: &[f32], h: usize, w: usize) -> Option<(usize, usize, usize, usize)> {
    let lit: Vec<(usize, usize)> = (0..x.len())
        .filter(|&p| x[p] != 0.0)
        .map(|p| (p / w % h, p % w))
        .collect();
    let rows = lit.iter().map(|p| p.0);
    let cols = lit.iter().map(|p| p.1);
    Some((
        rows.clone().min()?,
        rows.max()? + 1,
        cols.clone().min()?,
        cols.max()? + 1,
    ))
}
