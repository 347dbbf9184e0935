//! One pair, end to end: loss targets, scorers for each stage, the search.

use super::config::SearchConfig;
use super::score::{CpuScorer, GpuScorer, ScoreSetup};
use super::search::{search, Scorer, SearchResult};
use super::target::LossTarget;
use crate::gpu::GpuContext;
use crate::mesh::Mesh;
use crate::protocol::PaperPair;
use crate::Error;

/// Who renders and scores.
#[derive(Debug, Clone, Copy)]
pub enum Backend<'a> {
    /// wgpu.
    Gpu(&'a GpuContext),
    /// The CPU twins (slow; for tests and machines without a GPU adapter).
    Cpu,
}

/// The coarse stage's inputs: a sparser mesh and the halved target.
struct CoarseInputs {
    mesh: Mesh,
    target: LossTarget,
    scale: f64,
}

/// The scorer of a backend.
#[allow(clippy::large_enum_variant)] // one per search stage, never moved in a loop
enum AnyScorer<'a> {
    Gpu(GpuScorer<'a>),
    Cpu(CpuScorer<'a>),
}

impl Scorer for AnyScorer<'_> {
    async fn losses(&mut self, rotations: &[glam::DMat3]) -> Result<Vec<f32>, Error> {
        match self {
            AnyScorer::Gpu(s) => s.losses(rotations).await,
            AnyScorer::Cpu(s) => s.losses(rotations).await,
        }
    }
}

fn scorer<'a>(backend: Backend<'a>, setup: ScoreSetup<'a>) -> Result<AnyScorer<'a>, Error> {
    Ok(match backend {
        Backend::Gpu(ctx) => AnyScorer::Gpu(GpuScorer::new(ctx, setup)?),
        Backend::Cpu => AnyScorer::Cpu(CpuScorer::new(setup)?),
    })
}

/// Searches the query's rotation for a paper-protocol pair (GT query translation).
pub async fn estimate_rotation(
    backend: Backend<'_>,
    pair: &PaperPair,
    cfg: &SearchConfig,
) -> Result<SearchResult, Error> {
    let target = LossTarget::new(&pair.query.crop2.rgb, None);
    let k = pair.loss_k();
    let t = pair.query_gt.t;
    let coarse_inputs = cfg
        .coarse
        .map(|c| -> Result<CoarseInputs, Error> {
            Ok(CoarseInputs {
                mesh: pair.mesh_at_stride(c.stride)?,
                target: target.halved(c.halvings),
                scale: 0.5f64.powi(c.halvings as i32),
            })
        })
        .transpose()?;
    let mut coarse = coarse_inputs
        .as_ref()
        .map(|c| {
            scorer(
                backend,
                ScoreSetup {
                    mesh: &c.mesh,
                    k: k.scaled(c.scale),
                    t,
                    target: &c.target,
                    config: cfg,
                },
            )
        })
        .transpose()?;
    let mut fine = scorer(
        backend,
        ScoreSetup {
            mesh: &pair.mesh,
            k,
            t,
            target: &target,
            config: cfg,
        },
    )?;
    search(cfg, coarse.as_mut(), &mut fine).await
}
