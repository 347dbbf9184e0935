//! The flip check a user can see: how well each hypothesis's render agrees with the query in each group
//! of the loss, the RGB images' MS-SSIM and the semantic maps' MS-SSIM. A hypothesis that wins on colour
//! while its semantic agreement is low matches the object's colours with its parts in the wrong places,
//! which is what a flip looks like.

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
}

/// The agreement of the mesh at each of `poses` with the query, on the CPU twins at the loss size.
pub fn agreements(
    pair: &Pair,
    cfg: &SearchConfig,
    poses: &[Pose],
) -> Result<Vec<Agreement>, Error> {
    let target = LossTarget::of_pair(pair);
    let setup = ScoreSetup::of_pair(pair, &target, cfg);
    let groups = cpu_groups(&setup, &CpuLoss::new(&setup)?, poses)?;
    Ok(groups
        .into_iter()
        .map(|(rgb, semantic)| Agreement { rgb, semantic })
        .collect())
}

/// The score [`ranked_with`] ranks by (lower first): w_rgb (1 - RGB agreement) + `w_sem` (1 - semantic
/// agreement).
fn score(cfg: &SearchConfig, a: &Agreement, w_sem: f32) -> f32 {
    cfg.w_rgb * (1.0 - a.rgb) + w_sem * (1.0 - a.semantic.unwrap_or(1.0))
}

/// [`score`] of the mesh at `pose`.
pub fn pick_score(pair: &Pair, cfg: &SearchConfig, pose: &Pose, w_sem: f32) -> Result<f32, Error> {
    let a = agreements(pair, cfg, std::slice::from_ref(pose))?[0];
    Ok(score(cfg, &a, w_sem))
}

/// `search` with its distinct hypotheses ranked by w_rgb (1 - RGB agreement) + `w_sem` (1 - semantic
/// agreement) instead of the loss, the first of them its best (without semantic maps, as it was).
pub fn ranked_with(
    pair: &Pair,
    cfg: &SearchConfig,
    mut search: SearchResult,
    w_sem: f32,
) -> Result<SearchResult, Error> {
    if pair.semantic.is_none() {
        return Ok(search);
    }
    let poses: Vec<Pose> = search.top.iter().map(|h| h.pose()).collect();
    // A handful of hypotheses: inserted in order (stable for equal scores), which keeps a sort's code
    // out of the browser build.
    let mut scored: Vec<(f32, Hypothesis)> = Vec::with_capacity(poses.len());
    for (a, h) in agreements(pair, cfg, &poses)?.iter().zip(search.top) {
        let s = score(cfg, a, w_sem);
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
