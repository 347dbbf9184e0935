//! The product protocol: only what a user has (both masks, the reference's depth, both K). The mesh stays
//! in the reference camera frame, the translation comes from the masks, and the rotation found is the
//! relative rotation itself.

mod common;

use glam::DVec3;
use refpose::capture::bop::BopScene;
use refpose::geometry::{geodesic_deg, Pose};
use refpose::protocol::{BopPair, Masks, Protocol};
use refpose::solve::estimate::{estimate, estimate_reporting, refine_rotation, Backend};
use refpose::solve::progress::Progress;
use refpose::solve::score::{CpuScorer, ScoreSetup};
use refpose::solve::target::LossTarget;
use refpose::solve::{QueryMask, Scorer, SearchConfig};

fn product_sample() -> BopPair {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    common::pair(&scene, 5, 1107, 79, Protocol::Product)
}

/// IoU of the mesh rendered at its GT pose with the query's loss-crop mask, and the relative error of the
/// translation estimated from the masks.
fn placement(pair: &BopPair) -> (f64, f64) {
    let gt = pair.gt_pose();
    let render = refpose::cpu::raster::render_at(
        &pair.mesh,
        &pair.loss_k(),
        &gt,
        refpose::render::Culling::Paper,
    );
    let iou = render.coverage().iou(&pair.query.crop2.mask);
    (iou, (pair.translation - gt.t).length() / gt.t.length())
}

#[test]
fn the_gt_pose_reproduces_the_query_and_the_masks_place_the_object() {
    let pair = product_sample();
    // The identity rotation is the reference view: the GT mesh rotation is the GT relative rotation.
    let rel = pair.query_gt.r * pair.reference_gt.r.transpose();
    assert!(geodesic_deg(&pair.gt_pose().r, &rel) < 1e-4);
    assert!(geodesic_deg(&pair.query_rotation(&rel), &pair.query_gt.r) < 1e-4);
    // The mesh turns about the object's centre, behind its visible surface.
    let c = pair.mesh.centroid();
    assert!(
        c.z < -0.005 && c.x.abs() < 0.01 && c.y.abs() < 0.01,
        "surface centroid {c}"
    );
    let (iou, t_err) = placement(&pair);
    println!("sample: IoU {iou:.3} at the GT pose, translation from the masks off by {t_err:.4} of the distance");
    assert!(iou >= 0.8, "IoU {iou}");
    assert!(t_err < 0.03, "translation off by {t_err}");
}

#[test]
fn real_lmo_pairs_are_placed_from_their_masks() {
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let scene = BopScene::open(&lmo, 2).expect("scene");
    // Well-visible instances (visib_fract > 0.9, mask_agreement > 0.9), the ones the render test uses.
    for (obj, r, q) in [
        (12, 310, 266),
        (11, 322, 41),
        (10, 703, 1157),
        (12, 754, 918),
    ] {
        let pair = common::pair(&scene, obj, r, q, Protocol::Product);
        let (iou, t_err) = placement(&pair);
        println!(
            "object {obj} {r} -> {q}: IoU {iou:.3}, translation off by {t_err:.4} of the distance"
        );
        assert!(iou >= 0.8, "object {obj} {r} -> {q}: IoU {iou}");
        // The visible area changes with the view (the glue turned edge-on), so the distance from the
        // area ratio is only a start.
        assert!(
            t_err < 0.15,
            "object {obj} {r} -> {q}: translation off by {t_err}"
        );
    }
}

/// Refinement moves the translation as well: from the masks' estimate and a rotation 6 degrees off, both
/// errors shrink.
#[test]
fn refinement_corrects_rotation_and_translation_together() {
    let pair = product_sample();
    let cfg = SearchConfig::fast().for_inputs(Protocol::Product, QueryMask::Given);
    let refine_cfg = cfg.refine.expect("fast refines");
    assert!(refine_cfg.translation);
    let gt = pair.gt_pose();
    let start = Pose {
        r: glam::DMat3::from_axis_angle(DVec3::new(1.0, 0.3, 0.0).normalize(), 6f64.to_radians())
            * gt.r,
        t: pair.translation,
    };
    let r = pollster::block_on(refine_rotation(
        Backend::Cpu,
        &pair,
        (&cfg, &refine_cfg),
        &start,
        &mut |_| {},
    ))
    .expect("refine");
    let (e0, e1) = (
        geodesic_deg(&start.r, &gt.r),
        geodesic_deg(&r.pose.r, &gt.r),
    );
    let (d0, d1) = ((start.t - gt.t).length(), (r.pose.t - gt.t).length());
    println!(
        "rotation {e0:.2} -> {e1:.2} deg, translation {:.1} -> {:.1} mm",
        1e3 * d0,
        1e3 * d1
    );
    assert!(r.loss < r.history[0].loss);
    assert!(e1 < e0, "rotation error {e0} -> {e1}");
    assert!(d1 < d0, "translation error {d0} -> {d1}");
}

/// An evaluation's diagnosis gives the product pair the GT translation: the search and the refinement turn
/// the mesh about it and never move it (without it, the test above moves the translation).
#[test]
fn a_given_gt_translation_is_held_through_the_search_and_the_refinement() {
    let pair = product_sample().with_gt_translation();
    let gt = pair.gt_pose();
    assert_eq!(pair.translation, gt.t);
    let cfg = SearchConfig::fast().for_inputs(Protocol::Product, QueryMask::Given);
    assert!(cfg.refine.expect("fast refines").translation);
    let est = pollster::block_on(estimate(Backend::Cpu, &pair, &cfg)).expect("estimate");
    assert!(est.search.top.iter().all(|h| h.translation == gt.t));
    let refined = est.refined.as_ref().expect("refined");
    assert_eq!(refined.pose.t, gt.t);
    assert!(refined.history.len() > 1, "the rotation was refined");
    let err = geodesic_deg(&pair.query_rotation(&est.rotation()), &pair.query_gt.r);
    println!("sample at its GT translation: {err:.2} deg");
    assert!(err < 5.0, "error {err} deg");
}

/// The whole product pipeline on the sample: search over the reference camera frame's rotations, then
/// refinement, with no ground truth.
#[test]
fn the_sample_pair_is_estimated_without_ground_truth() {
    let pair = product_sample();
    let cfg = SearchConfig::fast().for_inputs(Protocol::Product, QueryMask::Given);
    let mut starts = Vec::new();
    let mut report = |p| {
        if let Progress::Refined {
            start, starts: n, ..
        } = p
        {
            starts.push((start, n));
        }
    };
    let est = pollster::block_on(estimate_reporting(Backend::Cpu, &pair, &cfg, &mut report))
        .expect("estimate");
    let err = geodesic_deg(&pair.query_rotation(&est.rotation()), &pair.query_gt.r);
    let init = geodesic_deg(
        &pair.query_rotation(&est.search.best.rotation),
        &pair.query_gt.r,
    );
    println!("sample under the product protocol: init {init:.2} deg, refined {err:.2} deg");
    assert!(err < 5.0, "error {err} deg");
    // A given mask's pick refines its best few, one after the other, and says which it is refining.
    let n = cfg.refine_starts;
    assert!(n > 1 && starts.iter().all(|&(_, m)| m == n), "{starts:?}");
    assert!(starts.windows(2).all(|w| w[0].0 <= w[1].0), "{starts:?}");
    assert_eq!((starts[0].0, starts[starts.len() - 1].0), (1, n));
}

/// No ground truth at all: the masks are segmented inside the sample's visible boxes (as a user's boxes),
/// then the same pipeline. The GT masks only score the segmentations.
#[test]
fn the_sample_pair_is_estimated_from_boxes_alone() {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    let pair = BopPair::load(
        &scene,
        1107,
        79,
        5,
        refpose::capture::bop::DepthDir::DepthRender,
        &refpose::mesh::MeshOptions::default(),
        Protocol::Product,
        Masks::Box.sources(),
        None,
    )
    .expect("the sample loads with masks from its boxes");
    let iou = pair.mask_iou.expect("masks from boxes are scored");
    assert_eq!(iou.box_fallbacks, 0);
    // Measured 0.80 (reference) and 0.76 (query) when this test was written.
    assert!(iou.reference > 0.7 && iou.query > 0.7, "{iou:?}");
    let cfg = SearchConfig::fast().for_inputs(Protocol::Product, QueryMask::Segmented);
    let est = pollster::block_on(estimate(Backend::Cpu, &pair, &cfg)).expect("estimate");
    let err = geodesic_deg(&pair.query_rotation(&est.rotation()), &pair.query_gt.r);
    println!("sample from boxes: IoU {iou:?}, refined error {err:.2} deg");
    assert!(err < 10.0, "error {err} deg");
}

/// The distance along the viewing ray at which the loss is lowest, at the GT rotation (factors of the GT
/// distance), and the loss's rise 10% nearer and farther over its lowest.
fn loss_along_the_ray(pair: &BopPair) -> (f64, f32) {
    let target = LossTarget::new(&pair.query.crop2.rgb, None);
    let cfg = SearchConfig::fast();
    let mut scorer = CpuScorer::new(ScoreSetup::of_pair(pair, &target, &cfg)).expect("scorer");
    let gt = pair.gt_pose();
    let factors: Vec<f64> = (0..=20).map(|i| 0.8 + 0.02 * f64::from(i)).collect();
    let poses: Vec<Pose> = factors
        .iter()
        .map(|f| Pose {
            r: gt.r,
            t: gt.t * *f,
        })
        .collect();
    let losses = pollster::block_on(scorer.losses(&poses)).expect("losses");
    let (best, lowest) = losses
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .expect("losses");
    (factors[best], losses[5].min(losses[15]) - lowest)
}

/// The search can place each candidate's distance by its loss because the loss is not flat in depth:
/// at the true rotation it is lowest within a few percent of the true distance and clearly higher 10%
/// nearer or farther (BENCHMARKS.md, "No ground truth (session 6)").
#[test]
fn the_loss_is_lowest_near_the_true_distance() {
    let mut pairs = vec![("sample".to_string(), product_sample())];
    if let Some(lmo) = common::shared_lmo() {
        let scene = BopScene::open(&lmo, 2).expect("scene");
        for (obj, r, q) in [(12, 310, 266), (11, 322, 41), (10, 703, 1157)] {
            pairs.push((
                format!("object {obj} {r} -> {q}"),
                common::pair(&scene, obj, r, q, Protocol::Product),
            ));
        }
    }
    for (name, pair) in &pairs {
        let (at, rise) = loss_along_the_ray(pair);
        println!(
            "{name}: lowest loss at {at:.2} of the true distance, {rise:.3} higher at 0.9 / 1.1"
        );
        assert!((0.92..=1.06).contains(&at), "{name}: lowest at {at}");
        assert!(rise > 0.015, "{name}: the loss rises by only {rise}");
    }
}
