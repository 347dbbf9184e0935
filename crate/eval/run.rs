//! Runs one pair under a protocol and records its errors and timings.

use super::metrics::{translation_error, Symmetries};
use super::pairs::PairSpec;
use super::report::{
    PairRecord, RankedError, Seconds, StageErrors, StartOffset, TranslationError, ViewChange,
};
use crate::capture::bop::{BopScene, DepthDir};
use crate::clock::now_s;
use crate::features::FeatureExtractor;
use crate::geometry::geodesic_deg;
use crate::mesh::MeshOptions;
use crate::protocol::{BopPair, Masks, Protocol};
use crate::segment::semantic::SemanticPrior;
use crate::segment::PriorOptions;
use crate::solve::agreement::agreements;
use crate::solve::estimate::{estimate, placed, Backend};
use crate::solve::SearchConfig;
use crate::Error;

/// How each pair is run.
#[derive(Debug, Clone)]
pub struct EvalSettings {
    /// The search.
    pub search: SearchConfig,
    /// Reference depth folder.
    pub depth_dir: DepthDir,
    /// Mesh construction.
    pub mesh: MeshOptions,
    /// How pairs are prepared.
    pub protocol: Protocol,
    /// Where the masks come from.
    pub masks: Masks,
    /// The semantic prior of a query segmented from its box, learnt from the reference's mask (used
    /// when the semantic maps' extractor is given; None: colour alone).
    pub box_prior: Option<PriorOptions>,
    /// Give the query's GT translation and hold it, under either protocol (a diagnosis of what the
    /// product protocol's estimated translation costs).
    pub gt_translation: bool,
}

/// Estimates one pair under the settings' protocol (with semantic maps when `extractor` is given) and scores it
/// against the ground truth.
pub async fn evaluate_pair(
    backend: Backend<'_>,
    scene: &BopScene,
    spec: PairSpec,
    settings: &EvalSettings,
    extractor: Option<&FeatureExtractor>,
    symmetries: &Symmetries,
) -> Result<PairRecord, Error> {
    let t0 = now_s();
    let prior = extractor
        .zip(settings.box_prior)
        .map(|(extractor, options)| SemanticPrior { extractor, options });
    let mut pair = BopPair::load(
        scene,
        spec.reference,
        spec.query,
        spec.obj,
        settings.depth_dir,
        &settings.mesh,
        settings.protocol,
        settings.masks.sources(),
        prior.as_ref(),
    )?;
    if settings.gt_translation {
        pair = pair.with_gt_translation();
    }
    let tf = now_s();
    if let Some(ext) = extractor {
        pair = pair.with_semantic(ext)?;
    }
    let t1 = now_s();
    let est = estimate(backend, &pair, &settings.search).await?;
    let t2 = now_s();
    let gt = &pair.query_gt.r;
    let errors = |r: &glam::DMat3| {
        let r = pair.query_rotation(r);
        StageErrors {
            plain: geodesic_deg(&r, gt),
            symmetric: symmetries.error_deg(spec.obj, &r, gt),
        }
    };
    let gt_t = pair.gt_pose().t;
    let t_error = |t: glam::DVec3| {
        let (metres, percent) = translation_error(t, gt_t);
        TranslationError {
            mm: 1000.0 * metres,
            percent,
            distance_ratio: t.length() / gt_t.length().max(1e-12),
        }
    };
    let truth_placed = placed(&pair, &settings.search, pair.gt_pose().r)?.map(|p| t_error(p.t));
    let poses: Vec<_> = est.search.top.iter().map(|h| h.pose()).collect();
    let agreed = agreements(&pair, &settings.search, &poses)?;
    Ok(PairRecord {
        pair: spec,
        gt_angle_deg: geodesic_deg(&pair.reference_gt.r, gt),
        init: errors(&est.search.best.rotation),
        refined: est.refined.as_ref().map(|r| errors(&r.pose.r)),
        loss: est.loss(),
        mask_iou: pair.mask_iou,
        translation: t_error(est.pose().t),
        truth_placed,
        view_change: Some(ViewChange {
            estimate_deg: pair.view_change_deg(&est.pose()),
            truth_deg: pair.view_change_deg(&pair.gt_pose()),
        }),
        top: est
            .search
            .top
            .iter()
            .zip(agreed)
            .map(|(h, agreement)| RankedError {
                error_deg: errors(&h.rotation).plain,
                loss: h.loss,
                agreement: Some(agreement),
                translation: t_error(h.translation),
                from_start: StartOffset {
                    distance_ratio: h.translation.length() / pair.translation.length(),
                    ray_angle_deg: h.translation.angle_between(pair.translation).to_degrees(),
                },
            })
            .collect(),
        seconds: Seconds {
            prepare: tf - t0,
            features: t1 - tf,
            init: t2 - t1 - est.refine_seconds,
            refine: est.refine_seconds,
            total: t2 - t0,
        },
    })
}
