//! Refinement: analytic pose gradients (rotation and translation) against central finite differences of
//! the full loss, and refinement from perturbed poses on real pairs, under both protocols.

mod common;

use glam::{DMat3, DVec3};
use refpose::geometry::{geodesic_deg, Pose};
use refpose::protocol::BopPair;
use refpose::solve::refine::{quaternion_gradient, quaternion_of, rotation_of, GradientScorer};
use refpose::solve::score::{CpuScorer, ScoreSetup};
use refpose::solve::search::Scorer;
use refpose::solve::target::LossTarget;
use refpose::solve::SearchConfig;

/// The GT pose of the pair's mesh turned by `deg` about `axis`.
fn perturbed(pair: &BopPair, axis: DVec3, deg: f64) -> Pose {
    let gt = pair.gt_pose();
    Pose {
        r: DMat3::from_axis_angle(axis.normalize(), deg.to_radians()) * gt.r,
        t: gt.t,
    }
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let d: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt();
    d / b.iter().map(|y| y * y).sum::<f64>().sqrt()
}

/// Central differences (step `h`) of `f` along each quaternion component, projected on the tangent of the
/// unit sphere (the loss does not change along q).
fn fd_quaternion(q: [f64; 4], h: f64, mut f: impl FnMut([f64; 4]) -> f64) -> Vec<f64> {
    let mut fd = [0.0; 4];
    for i in 0..4 {
        let (mut qp, mut qm) = (q, q);
        qp[i] += h;
        qm[i] -= h;
        fd[i] = (f(qp) - f(qm)) / (2.0 * h);
    }
    let radial: f64 = (0..4).map(|i| fd[i] * q[i]).sum();
    (0..4).map(|i| fd[i] - radial * q[i]).collect()
}

/// The full chain (MS-SSIM backward, rasterizer backward, quaternion) against central differences of the
/// full loss with the visibility of the start pose held fixed, which is the function the gradient
/// differentiates. Differences of the true loss are printed beside it: they also contain the silhouette
/// jumps that this gradient, like the paper's, leaves out. Returns the relative errors of the rotation
/// and of the translation gradient of each case.
fn check_full_chain(pair: &BopPair, cases: &[(DVec3, f64)]) -> Vec<(f64, f64)> {
    use refpose::cpu::msssim::Target;
    use refpose::cpu::raster::render_with_ids;
    use refpose::cpu::raster_backward::interpolate_fixed;
    use refpose::render::{CameraUniform, PoseUniform};
    use refpose::solve::target::planar;
    let target = LossTarget::new(&pair.query.crop2.rgb, None);
    let cfg = SearchConfig::paper();
    let k = pair.loss_k();
    let setup = ScoreSetup {
        mesh: &pair.mesh,
        k,
        target: &target,
        config: &cfg,
    };
    let mut scorer = CpuScorer::new(setup).expect("scorer");
    let camera = CameraUniform::new(&k, cfg.culling);
    let y = Target::new(&target.rgb, k.height as usize, k.width as usize).expect("target");
    let mut errors = Vec::new();
    for &(axis, deg) in cases {
        let pose = perturbed(pair, axis, deg);
        let (loss, grad) = pollster::block_on(scorer.loss_and_gradient(&pose)).expect("grad");
        let q = quaternion_of(&pose.r);
        let analytic = quaternion_gradient(q, &grad.d_r);
        let (_, ids) = render_with_ids(&pair.mesh, &camera, &PoseUniform::from(&pose), cfg.culling);
        let at = |qq: [f64; 4]| {
            PoseUniform::from(&Pose {
                r: rotation_of(qq),
                t: pose.t,
            })
        };
        let frozen_loss = |p: &PoseUniform| {
            let img = interpolate_fixed(&camera, p, &pair.mesh, &ids);
            1.0 - y.ms_ssim(&planar(&img.rgb), cfg.variant).expect("ms-ssim")
        };
        let frozen = fd_quaternion(q, 1e-3, |qq| frozen_loss(&at(qq)));
        let h = 1e-4;
        let frozen_t: Vec<f64> = (0..3)
            .map(|i| {
                let mut step = DVec3::ZERO;
                step[i] = h;
                let moved = |s: DVec3| {
                    frozen_loss(&PoseUniform::from(&Pose {
                        r: pose.r,
                        t: pose.t + s,
                    }))
                };
                (moved(step) - moved(-step)) / (2.0 * h)
            })
            .collect();
        let err_t = rel_err(&grad.d_t, &frozen_t);
        let full = fd_quaternion(q, 2e-3, |qq| {
            pollster::block_on(scorer.losses(&[Pose {
                r: rotation_of(qq),
                t: pose.t,
            }]))
            .expect("loss")[0] as f64
        });
        let err = rel_err(&analytic, &frozen);
        println!(
            "axis {axis} {deg} deg: loss {loss:.5}\n  analytic     {analytic:?}\n  fd (frozen)  {frozen:?}  rel err {err:.4}\n  \
             fd (true)    {full:?}  rel err {:.4}\n  dL/dt        {:?}\n  fd (frozen)  {frozen_t:?}  rel err {err_t:.4}",
            rel_err(&analytic, &full),
            grad.d_t
        );
        assert!(geodesic_deg(&pose.r, &pair.gt_pose().r) > 5.0);
        errors.push((err, err_t));
    }
    errors
}

#[test]
fn full_gradient_matches_finite_differences_on_the_sample() {
    use refpose::protocol::Protocol;
    let scene = refpose::capture::bop::BopScene::open(&common::sample(), 2).expect("sample");
    for protocol in [Protocol::Paper, Protocol::Product] {
        let pair = common::pair(&scene, 5, 1107, 79, protocol);
        for (err, err_t) in check_full_chain(
            &pair,
            &[
                (DVec3::new(1.0, 0.3, 0.0), 6.0),
                (DVec3::new(-0.2, 1.0, 0.5), 8.0),
            ],
        ) {
            assert!(err <= 0.05, "{protocol:?}: rotation, relative error {err}");
            assert!(
                err_t <= 0.05,
                "{protocol:?}: translation, relative error {err_t}"
            );
        }
    }
}

/// The rasterizer's backward pass alone: L = sum_p g_p . A(p) over pixels whose triangle does not change
/// between the +h and -h renders, so the finite difference sees interpolation only (no silhouette jumps).
#[test]
fn raster_backward_matches_finite_differences_of_interpolation() {
    use refpose::cpu::raster::render_with_ids;
    use refpose::cpu::raster_backward::pose_gradient;
    use refpose::render::{CameraUniform, Culling, PoseUniform};
    let pair = common::sample_pair();
    let k = pair.loss_k();
    let camera = CameraUniform::new(&k, Culling::Paper);
    let pose = perturbed(&pair, DVec3::new(1.0, 0.3, 0.0), 6.0);
    let (_, ids0) = render_with_ids(
        &pair.mesh,
        &camera,
        &PoseUniform::from(&pose),
        Culling::Paper,
    );
    let plane = ids0.len();
    // A fixed pseudo-random weight per pixel and channel.
    let g: Vec<f32> = (0..6 * plane)
        .map(|i| ((i * 7919 % 1000) as f32 / 1000.0) - 0.5)
        .collect();
    let q = quaternion_of(&pose.r);
    let h = 1e-4;
    let render = |qq: [f64; 4]| {
        let p = Pose {
            r: rotation_of(qq),
            t: pose.t,
        };
        render_with_ids(&pair.mesh, &camera, &PoseUniform::from(&p), Culling::Paper)
    };
    let renders: Vec<_> = (0..4)
        .map(|i| {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            (render(qp), render(qm))
        })
        .collect();
    // Pixels whose triangle is the same in every render.
    let stable: Vec<bool> = (0..plane)
        .map(|p| {
            ids0[p] != 0
                && renders
                    .iter()
                    .all(|((_, a), (_, b))| a[p] == ids0[p] && b[p] == ids0[p])
        })
        .collect();
    let mut fd = [0.0; 4];
    for (i, ((ip, _), (im, _))) in renders.iter().enumerate() {
        let mut diff = 0.0f64;
        for p in (0..plane).filter(|&p| stable[p]) {
            for c in 0..3 {
                diff += g[c * plane + p] as f64 * (ip.rgb[p][c] - im.rgb[p][c]) as f64;
                diff += g[(3 + c) * plane + p] as f64 * (ip.sem[p][c] - im.sem[p][c]) as f64;
            }
        }
        fd[i] = diff / (2.0 * h);
    }
    let mut masked = g.clone();
    for p in (0..plane).filter(|&p| !stable[p]) {
        for c in 0..6 {
            masked[c * plane + p] = 0.0;
        }
    }
    let grad = pose_gradient(
        &camera,
        &PoseUniform::from(&pose),
        &pair.mesh,
        &ids0,
        &masked,
    );
    let analytic = quaternion_gradient(q, &grad.d_r);
    let radial: f64 = (0..4).map(|i| fd[i] * q[i]).sum();
    let fd_t: Vec<f64> = (0..4).map(|i| fd[i] - radial * q[i]).collect();
    let err = rel_err(&analytic, &fd_t);
    println!("analytic {analytic:?}\nfd       {fd_t:?}\nrel err {err:.5}");
    assert!(err < 0.02, "{err}");
}

#[test]
fn gpu_gradient_matches_the_cpu_twin() {
    use refpose::solve::score::GpuGradientScorer;
    let ctx = common::gpu();
    let pair = common::sample_pair();
    let target = LossTarget::new(&pair.query.crop2.rgb, None);
    let cfg = SearchConfig::paper();
    let setup = ScoreSetup {
        mesh: &pair.mesh,
        k: pair.loss_k(),
        target: &target,
        config: &cfg,
    };
    let mut cpu = CpuScorer::new(setup.clone()).expect("cpu");
    let mut gpu = GpuGradientScorer::new(&ctx, setup).expect("gpu");
    for (axis, deg) in [
        (DVec3::new(1.0, 0.3, 0.0), 6.0),
        (DVec3::new(0.0, -1.0, 0.4), 9.0),
    ] {
        let pose = perturbed(&pair, axis, deg);
        let (lc, gc) = pollster::block_on(cpu.loss_and_gradient(&pose)).expect("cpu grad");
        let (lg, gg) = pollster::block_on(gpu.loss_and_gradient(&pose)).expect("gpu grad");
        let q = quaternion_of(&pose.r);
        let (qc, qg) = (
            quaternion_gradient(q, &gc.d_r),
            quaternion_gradient(q, &gg.d_r),
        );
        let err = rel_err(&qg, &qc);
        let flat = |g: &refpose::cpu::raster_backward::PoseGradient| -> Vec<f64> {
            g.d_r.iter().flatten().chain(&g.d_t).copied().collect()
        };
        let err_all = rel_err(&flat(&gg), &flat(&gc));
        println!("loss cpu {lc} gpu {lg}; dL/dq rel err {err:.5}; dL/d(R, t) rel err {err_all:.5}");
        assert!((lc - lg).abs() < 1e-4, "{lc} vs {lg}");
        assert!(err < 0.02 && err_all < 0.02, "{err} {err_all}");
    }
}

#[test]
fn gpu_id_render_matches_the_cpu_twin() {
    use refpose::cpu::raster::render_with_ids;
    use refpose::gpu::raster::{GpuMesh, Rasterizer};
    use refpose::render::{CameraUniform, Culling, PoseUniform};
    let ctx = common::gpu();
    let pair = common::sample_pair();
    let k = pair.loss_k();
    let pose = perturbed(&pair, DVec3::new(0.3, 1.0, 0.0), 7.0);
    let raster = Rasterizer::new(&ctx, Culling::Paper);
    let mesh = GpuMesh::new(&ctx, &pair.mesh);
    let (img, ids) =
        pollster::block_on(raster.render_ids(&ctx, &mesh, &k, &pose)).expect("gpu ids");
    let (cimg, cids) = render_with_ids(
        &pair.mesh,
        &CameraUniform::new(&k, Culling::Paper),
        &PoseUniform::from(&pose),
        Culling::Paper,
    );
    let same = ids.iter().zip(&cids).filter(|(a, b)| a == b).count() as f64 / ids.len() as f64;
    let covered = ids.iter().filter(|&&i| i > 0).count();
    println!("ids agree on {same:.5} of pixels ({covered} covered)");
    assert!(same > 0.999 && covered > 10_000);
    let rgb_same = img
        .rgb
        .iter()
        .zip(&cimg.rgb)
        .filter(|(a, b)| (0..4).all(|c| (a[c] - b[c]).abs() < 2e-3))
        .count();
    assert!(rgb_same as f64 / img.rgb.len() as f64 > 0.999);
}

/// From poses 5-10 degrees off the ground truth, refinement lowers the loss (never raises it: it returns
/// the best pose seen) and the rotation error in most of a fixed set of cases.
#[test]
fn refinement_reduces_loss_and_error_from_perturbed_poses() {
    use refpose::capture::bop::BopScene;
    use refpose::solve::estimate::{refine_rotation, Backend};
    use refpose::solve::refine::RefineConfig;
    let mut cases: Vec<(BopPair, DVec3, f64)> = vec![
        (common::sample_pair(), DVec3::new(1.0, 0.3, 0.0), 6.0),
        (common::sample_pair(), DVec3::new(-0.2, 1.0, 0.5), 8.0),
        (common::sample_pair(), DVec3::new(0.1, 0.2, 1.0), 10.0),
    ];
    if let Some(lmo) = common::shared_lmo() {
        let scene = BopScene::open(&lmo, 2).expect("scene");
        for (obj, r, q, axis, deg) in [
            (12, 310, 266, DVec3::new(0.0, 1.0, 0.0), 7.0),
            (11, 322, 41, DVec3::new(1.0, 0.0, 0.2), 9.0),
            (10, 703, 1157, DVec3::new(-0.5, 0.5, 0.5), 5.0),
        ] {
            cases.push((common::paper_pair(&scene, obj, r, q), axis, deg));
        }
    }
    let cfg = SearchConfig::paper();
    let mut better = 0;
    for (pair, axis, deg) in &cases {
        let start = perturbed(pair, *axis, *deg);
        let r = pollster::block_on(refine_rotation(
            Backend::Cpu,
            pair,
            (&cfg, &RefineConfig::default()),
            &start,
            &mut |_| {},
        ))
        .expect("refine");
        let (e0, e1) = (
            geodesic_deg(&start.r, &pair.query_gt.r),
            geodesic_deg(&r.pose.r, &pair.query_gt.r),
        );
        let l0 = r.history[0].loss;
        println!(
            "start {e0:.2} deg, loss {l0:.4} -> {e1:.2} deg, loss {:.4}",
            r.loss
        );
        assert!(r.loss <= l0);
        better += usize::from(e1 < e0 && r.loss < l0);
    }
    println!(
        "refinement reduced loss and error in {better} of {} cases",
        cases.len()
    );
    assert!(
        better * 3 >= cases.len() * 2,
        "only {better} of {}",
        cases.len()
    );
}

#[test]
fn full_gradient_matches_finite_differences_on_lmo_pairs() {
    use refpose::capture::bop::BopScene;
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let scene = BopScene::open(&lmo, 2).expect("scene");
    for (obj, r, q) in [(12, 310, 266), (11, 322, 41)] {
        let pair = common::paper_pair(&scene, obj, r, q);
        for (err, err_t) in check_full_chain(&pair, &[(DVec3::new(0.4, -1.0, 0.2), 7.0)]) {
            assert!(
                err <= 0.05,
                "object {obj} {r} -> {q}: rotation, relative error {err}"
            );
            assert!(
                err_t <= 0.05,
                "object {obj} {r} -> {q}: translation, relative error {err_t}"
            );
        }
    }
}
