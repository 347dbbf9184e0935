//! The initial search (DESIGN.md §1 step 7): score candidate rotations without gradients, optionally
//! coarse-to-fine, and keep the best hypotheses.

use super::config::{Sampler, SearchConfig};
use crate::clock::now_s;
use crate::geometry::rotation::geodesic_deg;
use crate::geometry::sampler::{neighbourhood, paper_candidates, uniform_grid};
use crate::Error;
use glam::DMat3;
use serde::Serialize;

/// Scores rotations of the mesh (at a fixed translation) against the query: lower is better.
#[allow(async_fn_in_trait)] // scorers are used on one thread (the browser has only one)
pub trait Scorer {
    /// Losses of `rotations`, in order.
    async fn losses(&mut self, rotations: &[DMat3]) -> Result<Vec<f32>, Error>;
}

/// A rotation and its loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Hypothesis {
    /// Rotation of the mesh frame into the query camera.
    pub rotation: DMat3,
    /// Loss at full resolution.
    pub loss: f32,
}

/// Wall time of one stage.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageTime {
    /// Stage name.
    pub stage: String,
    /// Rotations scored.
    pub candidates: usize,
    /// Seconds.
    pub seconds: f64,
}

/// What the search found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SearchResult {
    /// The lowest-loss rotation.
    pub best: Hypothesis,
    /// The best hypotheses, at least `MODE_SEPARATION_DEG` apart (for symmetric objects), best first.
    pub top: Vec<Hypothesis>,
    /// Timings per stage.
    pub stages: Vec<StageTime>,
}

/// Reported hypotheses are at least this far apart, so the top-k shows distinct modes.
pub const MODE_SEPARATION_DEG: f64 = 10.0;

/// The candidate set of a sampler.
pub fn candidates(sampler: &Sampler) -> Vec<DMat3> {
    match sampler {
        Sampler::Paper => paper_candidates(),
        Sampler::Uniform { count } => uniform_grid(*count),
    }
}

fn sorted(rotations: Vec<DMat3>, losses: Vec<f32>) -> Vec<Hypothesis> {
    let mut h: Vec<Hypothesis> = rotations
        .into_iter()
        .zip(losses)
        .map(|(rotation, loss)| Hypothesis { rotation, loss })
        .collect();
    // NaN losses (a degenerate render) sort last.
    h.sort_by(|a, b| a.loss.total_cmp(&b.loss));
    h
}

async fn timed<S: Scorer>(
    scorer: &mut S,
    stage: &str,
    rotations: Vec<DMat3>,
    stages: &mut Vec<StageTime>,
) -> Result<Vec<Hypothesis>, Error> {
    let t0 = now_s();
    let losses = scorer.losses(&rotations).await?;
    stages.push(StageTime {
        stage: stage.into(),
        candidates: rotations.len(),
        seconds: now_s() - t0,
    });
    Ok(sorted(rotations, losses))
}

/// Greedy non-maximum suppression: the best hypotheses at least `MODE_SEPARATION_DEG` apart.
pub fn distinct_modes(sorted: &[Hypothesis], k: usize) -> Vec<Hypothesis> {
    let mut out: Vec<Hypothesis> = Vec::with_capacity(k);
    for h in sorted {
        if out.len() == k {
            break;
        }
        if out
            .iter()
            .all(|o| geodesic_deg(&o.rotation, &h.rotation) >= MODE_SEPARATION_DEG)
        {
            out.push(*h);
        }
    }
    out
}

/// Runs the search: `coarse` scores every candidate when the config has a coarse stage (it is not used
/// otherwise), `fine` scores at the loss resolution.
pub async fn search<C: Scorer, F: Scorer>(
    cfg: &SearchConfig,
    coarse: Option<&mut C>,
    fine: &mut F,
) -> Result<SearchResult, Error> {
    let mut stages = Vec::new();
    let all = candidates(&cfg.sampler);
    let pool = match (cfg.coarse, coarse) {
        (Some(c), Some(scorer)) => timed(scorer, "coarse", all, &mut stages)
            .await?
            .into_iter()
            .take(c.keep)
            .map(|h| h.rotation)
            .collect(),
        _ => all,
    };
    let mut ranked = timed(fine, "full", pool, &mut stages).await?;
    if let Some(local) = cfg.local {
        let around: Vec<DMat3> = ranked
            .iter()
            .take(local.seeds)
            .flat_map(|h| neighbourhood(&h.rotation, local.axes, local.radius_deg))
            .collect();
        ranked.extend(timed(fine, "local", around, &mut stages).await?);
        ranked.sort_by(|a, b| a.loss.total_cmp(&b.loss));
    }
    let top = distinct_modes(&ranked, cfg.top_k.max(1));
    let best = *top.first().ok_or_else(|| {
        Error::Config("the search has no candidate rotation: use a sampler with count > 0".into())
    })?;
    Ok(SearchResult { best, top, stages })
}
