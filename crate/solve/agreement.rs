//! The flip check a user can see: how well each hypothesis's render agrees with the query in each group
//! of the loss, the RGB images' MS-SSIM and the semantic maps' MS-SSIM. A hypothesis that wins on colour
//! while its semantic agreement is low matches the object's colours with its parts in the wrong places,
//! which is what a flip looks like. The photo's agreement ([`super::photo`]) needs no query mask.

use super::photo::Photo;
use super::score::{cpu_groups, CpuLoss, ScoreSetup};
use super::target::LossTarget;
use super::{Hypothesis, SearchConfig, SearchResult};
use crate::geometry::Pose;
use crate::protocol::Pair;
use crate::Error;
use serde::{Deserialize, Serialize};

/// A render's agreement with the query, group by group (1 is identical).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Agreement {
    /// MS-SSIM of the render's colours against the query's.
    pub rgb: f32,
    /// MS-SSIM of the render's semantic map against the query's (None without semantic maps).
    pub semantic: Option<f32>,
    /// Correlation of the render's colours with the query's unmasked photo over the render's pixels
    /// (reports written before it was recorded read as 0).
    #[serde(default)]
    pub photo: f32,
}

/// The agreement of the mesh at each of `poses` with the query, on the CPU twins at the loss size.
pub fn agreements(
    pair: &Pair,
    cfg: &SearchConfig,
    poses: &[Pose],
) -> Result<Vec<Agreement>, Error> {
    let target = LossTarget::of_pair(pair);
    let setup = ScoreSetup::of_pair(pair, &target, cfg);
    let photo = Photo::of_pair(pair);
    let groups = cpu_groups(&setup, &CpuLoss::new(&setup)?, poses, |r| {
        photo.agreement(r)
    })?;
    Ok(groups
        .into_iter()
        .map(|((rgb, semantic), photo)| Agreement {
            rgb,
            semantic,
            photo,
        })
        .collect())
}

/// Whether `cfg` ranks the search's hypotheses again on `pair` (by [`score`]) rather than keeping the
/// search's order: with `pick_w_photo`, or with `pick_w_sem` where the pair has semantic maps (without
/// them the colours are the whole loss already).
pub fn picks(pair: &Pair, cfg: &SearchConfig) -> bool {
    cfg.pick_w_photo.is_some() || (cfg.pick_w_sem.is_some() && pair.semantic.is_some())
}

/// How a hypothesis of loss `loss` and agreement `a` is judged where the configuration picks
/// ([`picks`]; lower first): its loss, or with `pick_w_sem` w_rgb (1 - RGB agreement) +
/// `pick_w_sem` (1 - semantic agreement), plus `pick_w_photo` (1 - photo agreement).
pub fn score(cfg: &SearchConfig, a: &Agreement, loss: f32) -> f32 {
    let base = match cfg.pick_w_sem {
        Some(w) => cfg.w_rgb * (1.0 - a.rgb) + w * (1.0 - a.semantic.unwrap_or(1.0)),
        None => loss,
    };
    base + cfg.pick_w_photo.map_or(0.0, |w| w * (1.0 - a.photo))
}

/// [`score`] of the mesh at `pose`, whose loss is `loss`.
pub fn pick_score(pair: &Pair, cfg: &SearchConfig, pose: &Pose, loss: f32) -> Result<f32, Error> {
    let a = agreements(pair, cfg, std::slice::from_ref(pose))?[0];
    Ok(score(cfg, &a, loss))
}

/// `search` with its distinct hypotheses ranked by [`score`] instead of the loss, the first of them its
/// best.
pub fn ranked(
    pair: &Pair,
    cfg: &SearchConfig,
    mut search: SearchResult,
) -> Result<SearchResult, Error> {
    let poses: Vec<Pose> = search.top.iter().map(|h| h.pose()).collect();
    // A handful of hypotheses: inserted in order (stable for equal scores), which keeps a sort's code
    // out of the browser build.
    let mut scored: Vec<(f32, Hypothesis)> = Vec::with_capacity(poses.len());
    for (a, h) in agreements(pair, cfg, &poses)?.iter().zip(search.top) {
        let s = score(cfg, a, h.loss);
        let at = scored
            .iter()
            .position(|(t, _)| s < *t)
            .unwrap_or(scored.len());
        scored.insert(at, (s, h));
    }
    search.top = scored.into_iter().map(|(_, h)| h).collect();
    if let Some(&first) = search.top.first() {
        search.best = first;
    }
    Ok(search)
}
