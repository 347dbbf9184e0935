//! The initial search (DESIGN.md §1 step 7): score candidate rotations without gradients, optionally
//! coarse-to-fine, and keep the best hypotheses.

use super::align::Aligner;
use super::config::{Sampler, SearchConfig};
use super::progress::{Progress, Report, REPORT_EVERY};
use crate::clock::now_s;
use crate::geometry::rotation::geodesic_deg;
use crate::geometry::sampler::{neighbourhood, paper_candidates, uniform_grid};
use crate::geometry::Pose;
use crate::Error;
use glam::{DMat3, DVec3};
use serde::Serialize;

/// Scores poses of the mesh against the query: lower is better.
#[allow(async_fn_in_trait)] // scorers are used on one thread (the browser has only one)
pub trait Scorer {
    /// Losses of `poses`, in order.
    async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, Error>;

    /// Poses scored between two progress reports: as many as the scorer takes at once without losing
    /// speed.
    fn report_every(&self) -> usize {
        REPORT_EVERY
    }
}

/// A pose and its loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Hypothesis {
    /// Rotation of the mesh frame into the query camera.
    pub rotation: DMat3,
    /// Translation of the mesh frame in the query camera (metres).
    pub translation: DVec3,
    /// Loss at full resolution.
    pub loss: f32,
}

impl Hypothesis {
    /// The hypothesis as a pose.
    pub fn pose(&self) -> Pose {
        Pose {
            r: self.rotation,
            t: self.translation,
        }
    }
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

fn sorted(poses: Vec<Pose>, losses: Vec<f32>) -> Vec<Hypothesis> {
    let mut h: Vec<Hypothesis> = poses
        .into_iter()
        .zip(losses)
        .map(|(p, loss)| Hypothesis {
            rotation: p.r,
            translation: p.t,
            loss,
        })
        .collect();
    // NaN losses (a degenerate render) sort last.
    h.sort_by(|a, b| a.loss.total_cmp(&b.loss));
    h
}

/// Scores a stage's poses, reporting after each share, and ranks them.
async fn timed<S: Scorer>(
    scorer: &mut S,
    stage: &'static str,
    poses: Vec<Pose>,
    stages: &mut Vec<StageTime>,
    report: Report<'_>,
) -> Result<Vec<Hypothesis>, Error> {
    let t0 = now_s();
    let mut losses = Vec::with_capacity(poses.len());
    for share in poses.chunks(scorer.report_every().max(1)) {
        losses.extend(scorer.losses(share).await?);
        report(Progress::Scored {
            stage,
            done: losses.len(),
            total: poses.len(),
        });
    }
    stages.push(StageTime {
        stage: stage.into(),
        candidates: poses.len(),
        seconds: now_s() - t0,
    });
    Ok(sorted(poses, losses))
}

/// Greedy selection from best to worst: at most `k` hypotheses, each `apart` from all chosen before it.
fn greedy(
    sorted: &[Hypothesis],
    k: usize,
    apart: impl Fn(&Hypothesis, &Hypothesis) -> bool,
) -> Vec<Hypothesis> {
    let mut out: Vec<Hypothesis> = Vec::with_capacity(k);
    for h in sorted {
        if out.len() == k {
            break;
        }
        if out.iter().all(|o| apart(o, h)) {
            out.push(*h);
        }
    }
    out
}

/// Greedy non-maximum suppression: the best hypotheses at least `MODE_SEPARATION_DEG` apart.
pub fn distinct_modes(sorted: &[Hypothesis], k: usize) -> Vec<Hypothesis> {
    greedy(sorted, k, |a, b| {
        geodesic_deg(&a.rotation, &b.rotation) >= MODE_SEPARATION_DEG
    })
}

/// Adds newly scored hypotheses to the ranking, best first.
fn merge(ranked: &mut Vec<Hypothesis>, scored: Vec<Hypothesis>) {
    ranked.extend(scored);
    ranked.sort_by(|a, b| a.loss.total_cmp(&b.loss));
}

/// Rotations at one translation.
fn at(rotations: impl IntoIterator<Item = DMat3>, t: DVec3) -> Vec<Pose> {
    rotations.into_iter().map(|r| Pose { r, t }).collect()
}

/// Runs the search from translation `t`: `coarse` scores every candidate when the config has a coarse
/// stage (it is not used otherwise), `fine` scores at the loss resolution. When `depths` is not empty
/// (the product protocol, whose `t` is only an estimate), the best hypotheses are also scored with their
/// translation scaled by each factor, which moves the object along its viewing ray (nearer or farther,
/// the same pixel), and the local stage keeps each seed's best translation. With an `align`er every
/// candidate is first placed where its silhouette fits the query mask. `report` hears of every share of
/// candidates scored.
pub async fn search<C: Scorer, F: Scorer>(
    cfg: &SearchConfig,
    (coarse, fine): (Option<&mut C>, &mut F),
    t: DVec3,
    depths: &[f64],
    align: Option<&Aligner<'_>>,
    report: Report<'_>,
) -> Result<SearchResult, Error> {
    let mut stages = Vec::new();
    let mut all = at(candidates(&cfg.sampler), t);
    let place = |poses: Vec<Pose>, stages: &mut Vec<StageTime>| match align {
        Some(a) => {
            let t0 = now_s();
            let placed: Vec<Pose> = poses.into_iter().map(|p| a.place(p)).collect();
            stages.push(StageTime {
                stage: "align".into(),
                candidates: placed.len(),
                seconds: now_s() - t0,
            });
            placed
        }
        None => poses,
    };
    let places_all = align.is_none_or(|a| a.places_all());
    if places_all {
        all = place(all, &mut stages);
    }
    let mut pool: Vec<Pose> = match (cfg.coarse, coarse) {
        (Some(c), Some(scorer)) => timed(scorer, "coarse", all, &mut stages, &mut *report)
            .await?
            .into_iter()
            .take(c.keep)
            .map(|h| h.pose())
            .collect(),
        _ => all,
    };
    if !places_all {
        pool = place(pool, &mut stages);
    }
    if align.is_some_and(|a| a.keeps_fixed()) {
        let fixed = at(pool.iter().map(|p| p.r), t);
        pool.extend(fixed);
    }
    let mut ranked = timed(fine, "full", pool, &mut stages, &mut *report).await?;
    if !depths.is_empty() {
        let seeds = cfg.local.map_or(DEPTH_SEEDS, |l| l.seeds.max(DEPTH_SEEDS));
        let scaled: Vec<Pose> = ranked
            .iter()
            .take(seeds)
            .flat_map(|h| {
                depths.iter().map(move |f| Pose {
                    r: h.rotation,
                    t: h.translation * *f,
                })
            })
            .collect();
        merge(
            &mut ranked,
            timed(fine, "depth", scaled, &mut stages, &mut *report).await?,
        );
    }
    if let Some(local) = cfg.local {
        // One seed per rotation (the depth stage scored some rotations at several distances).
        let seeds = greedy(&ranked, local.seeds, |a, b| a.rotation != b.rotation);
        let around: Vec<Pose> = seeds
            .iter()
            .flat_map(|h| {
                at(
                    neighbourhood(&h.rotation, local.axes, local.radius_deg),
                    h.translation,
                )
            })
            .collect();
        merge(
            &mut ranked,
            timed(fine, "local", around, &mut stages, report).await?,
        );
    }
    let top = distinct_modes(&ranked, cfg.top_k.max(1));
    let best = *top.first().ok_or_else(|| {
        Error::Config("the search has no candidate rotation: use a sampler with count > 0".into())
    })?;
    Ok(SearchResult { best, top, stages })
}

/// Hypotheses whose depth is searched when the translation is an estimate (at least; more when the
/// local stage seeds more).
pub const DEPTH_SEEDS: usize = 8;

/// Distance factors of the depth stage: 4% steps over +-12%, the spread of the masks' estimate on the
/// dev pairs (tests/product.rs).
pub const DEPTH_FACTORS: [f64; 6] = [0.88, 0.92, 0.96, 1.04, 1.08, 1.12];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::config::{Coarse, Local};

    /// A loss that is the distance to one pose: the angle in degrees plus the distance in centimetres.
    struct Towards(Pose);

    impl Scorer for Towards {
        async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, Error> {
            Ok(poses
                .iter()
                .map(|p| (geodesic_deg(&p.r, &self.0.r) + 100.0 * (p.t - self.0.t).length()) as f32)
                .collect())
        }
    }

    #[test]
    fn the_depth_stage_finds_the_distance_and_the_local_stage_keeps_it() {
        let mut cfg = SearchConfig::fast();
        cfg.sampler = Sampler::Uniform { count: 300 };
        cfg.coarse = Some(Coarse {
            halvings: 1,
            stride: 4,
            keep: 20,
        });
        cfg.local = Some(Local {
            seeds: 2,
            axes: 8,
            radius_deg: 7.0,
        });
        let start = DVec3::new(0.1, 0.0, 1.0);
        let truth = Pose {
            r: DMat3::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.7),
            t: start * 1.08,
        };
        let run = |depths: &[f64]| {
            let (mut coarse, mut fine) = (Towards(truth), Towards(truth));
            pollster::block_on(search(
                &cfg,
                (Some(&mut coarse), &mut fine),
                start,
                depths,
                None,
                &mut |_| {},
            ))
            .expect("search")
        };
        let fixed = run(&[]);
        assert_eq!(fixed.best.translation, start);
        assert!(fixed.stages.iter().all(|s| s.stage != "depth"));
        let searched = run(&DEPTH_FACTORS);
        assert!((searched.best.translation - truth.t).length() < 1e-12);
        assert!(searched.best.loss < fixed.best.loss);
        let local = searched
            .stages
            .iter()
            .find(|s| s.stage == "local")
            .expect("local");
        assert_eq!(
            local.candidates,
            2 * neighbourhood(&DMat3::IDENTITY, 8, 7.0).len()
        );
    }
}
