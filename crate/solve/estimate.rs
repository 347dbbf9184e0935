//! One pair, end to end: loss targets, scorers for each stage, the search.

use super::agreement::{pick_score, picks, ranked};
use super::align::{Align, Aligner};
use super::config::SearchConfig;
#[cfg(not(target_arch = "wasm32"))]
use super::hybrid::HybridScorer;
use super::progress::{Progress, Report};
use super::refine::{refine, GradientScorer, RefineConfig, Refined};
use super::score::{CpuScorer, GpuGradientScorer, GpuScorer, ScoreSetup};
use super::search::{search, Scorer, SearchResult, DEPTH_FACTORS};
use super::share::{Helpers, SharedScorer};
use super::target::LossTarget;
use crate::clock::now_s;
use crate::cpu::raster_backward::PoseGradient;
use crate::geometry::Pose;
use crate::gpu::GpuContext;
use crate::mesh::Mesh;
use crate::protocol::Pair;
use crate::Error;

/// Mesh pixel stride of the silhouettes that place candidates: their boxes and moments need no detail.
const ALIGN_STRIDE: u32 = 4;

/// Who renders and scores.
#[derive(Debug, Clone, Copy)]
pub enum Backend<'a> {
    /// wgpu renders and scores.
    Gpu(&'a GpuContext),
    /// wgpu renders, the CPU cores score (and refine). Native only: the browser takes the CPU twins on
    /// a software adapter and the GPU kernels on a hardware one, so the wasm does not carry it.
    #[cfg(not(target_arch = "wasm32"))]
    Hybrid(&'a GpuContext),
    /// The CPU twins: the rasterizer and the MS-SSIM on the CPU cores.
    Cpu,
    /// The CPU twins on this thread and on helper workers, which score shares of every search stage and
    /// the semantic group of every refinement evaluation (the tab's workers). The same results as
    /// [`Backend::Cpu`].
    CpuShared(&'a dyn Helpers),
}

impl<'a> Backend<'a> {
    /// The fastest backend for a context: the GPU kernels on a hardware adapter, the CPU twins on a
    /// software adapter or without one. On lavapipe the loss kernels run on one thread, and a render
    /// read back costs more than the CPU rasterizer's (BENCHMARKS.md, "Search and refinement").
    pub fn auto(ctx: Option<&'a GpuContext>) -> Self {
        match ctx {
            Some(c) if c.adapter_info.device_type != wgpu::DeviceType::Cpu => Backend::Gpu(c),
            _ => Backend::Cpu,
        }
    }

    /// A name for reports.
    pub fn name(&self) -> String {
        match self {
            Backend::Gpu(c) => format!("gpu: {}", c.describe()),
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Hybrid(c) => format!("hybrid (render: {}; loss: CPU)", c.describe()),
            Backend::Cpu | Backend::CpuShared(_) => "cpu".into(),
        }
    }
}

/// The coarse stage's inputs: a sparser mesh and the halved target.
struct CoarseInputs {
    mesh: Mesh,
    target: LossTarget,
    scale: f64,
}

/// The scorer of a backend.
#[allow(clippy::large_enum_variant)] // one per search stage, never moved in a loop
pub enum AnyScorer<'a> {
    /// The GPU kernels.
    Gpu(GpuScorer<'a>),
    /// GPU renders, CPU losses.
    #[cfg(not(target_arch = "wasm32"))]
    Hybrid(HybridScorer<'a>),
    /// The CPU twins.
    Cpu(CpuScorer<'a>),
    /// The CPU twins here and on helper workers.
    Shared(SharedScorer<'a>),
}

impl Scorer for AnyScorer<'_> {
    async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, Error> {
        match self {
            AnyScorer::Gpu(s) => s.losses(poses).await,
            #[cfg(not(target_arch = "wasm32"))]
            AnyScorer::Hybrid(s) => s.losses(poses).await,
            AnyScorer::Cpu(s) => s.losses(poses).await,
            AnyScorer::Shared(s) => s.losses(poses).await,
        }
    }

    fn report_every(&self) -> usize {
        match self {
            AnyScorer::Gpu(s) => s.report_every(),
            #[cfg(not(target_arch = "wasm32"))]
            AnyScorer::Hybrid(s) => s.report_every(),
            AnyScorer::Cpu(s) => s.report_every(),
            AnyScorer::Shared(s) => s.report_every(),
        }
    }
}

/// The scorer `backend` scores a setup's losses with.
pub async fn scorer<'a>(
    backend: Backend<'a>,
    setup: ScoreSetup<'a>,
) -> Result<AnyScorer<'a>, Error> {
    Ok(match backend {
        Backend::Gpu(ctx) => AnyScorer::Gpu(GpuScorer::new(ctx, setup).await?),
        #[cfg(not(target_arch = "wasm32"))]
        Backend::Hybrid(ctx) => AnyScorer::Hybrid(HybridScorer::new(ctx, setup)?),
        Backend::Cpu => AnyScorer::Cpu(CpuScorer::new(setup)?),
        Backend::CpuShared(helpers) => AnyScorer::Shared(SharedScorer::new(helpers, setup)?),
    })
}

/// The search's result and, when the config asks for it, the refined pose.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Estimate {
    /// Initial search.
    pub search: SearchResult,
    /// Refinement from the search's best hypothesis.
    pub refined: Option<Refined>,
    /// Seconds of the refinement.
    pub refine_seconds: f64,
    /// Why the CPU twins made this estimate instead of the GPU asked for (the GPU failed on the way).
    pub fallback: Option<String>,
    /// Why the GPU scored in smaller batches than planned (it ran out of memory on the way).
    pub shrunk: Option<String>,
}

impl Estimate {
    /// Who made the estimate: `backend`, or the CPU twins where it fell back to them.
    pub fn device(&self, backend: Backend<'_>) -> String {
        match self.fallback {
            Some(_) => Backend::Cpu.name(),
            None => backend.name(),
        }
    }

    /// What the user should know about the device: that the CPU twins took over, or that the GPU scored
    /// in smaller batches, and why.
    pub fn device_note(&self) -> Option<String> {
        match (&self.fallback, &self.shrunk) {
            (Some(f), Some(s)) => Some(format!("{s}; then {f}")),
            (f, s) => f.clone().or(s.clone()),
        }
    }

    /// The final pose: refined if refinement ran, else the search's best.
    pub fn pose(&self) -> Pose {
        self.refined
            .as_ref()
            .map_or(self.search.best.pose(), |r| r.pose)
    }

    /// The final rotation.
    pub fn rotation(&self) -> glam::DMat3 {
        self.pose().r
    }

    /// The final loss.
    pub fn loss(&self) -> f32 {
        self.refined
            .as_ref()
            .map_or(self.search.best.loss, |r| r.loss)
    }
}

/// Refines `start` at the loss resolution.
pub async fn refine_rotation(
    backend: Backend<'_>,
    pair: &Pair,
    (cfg, refine_cfg): (&SearchConfig, &RefineConfig),
    start: &Pose,
    report: Report<'_>,
) -> Result<Refined, Error> {
    let target = LossTarget::of_pair(pair);
    let setup = ScoreSetup::of_pair(pair, &target, cfg);
    let refine_cfg = RefineConfig {
        translation: refine_cfg.translation && !pair.translation_given,
        ..*refine_cfg
    };
    refine_in(backend, setup, start, &refine_cfg, report).await
}

/// The gradient scorer of a backend: one type, so that the refinement is compiled once.
#[allow(clippy::large_enum_variant)] // one per refinement, never moved in a loop
enum AnyGradientScorer<'a> {
    Gpu(GpuGradientScorer<'a>),
    Cpu(CpuScorer<'a>),
    Shared(SharedScorer<'a>),
}

impl GradientScorer for AnyGradientScorer<'_> {
    async fn loss_and_gradient(&mut self, pose: &Pose) -> Result<(f32, PoseGradient), Error> {
        match self {
            AnyGradientScorer::Gpu(s) => s.loss_and_gradient(pose).await,
            AnyGradientScorer::Cpu(s) => s.loss_and_gradient(pose).await,
            AnyGradientScorer::Shared(s) => s.loss_and_gradient(pose).await,
        }
    }
}

/// Refines `start` on `backend` against the setup's target.
pub async fn refine_in(
    backend: Backend<'_>,
    setup: ScoreSetup<'_>,
    start: &Pose,
    refine_cfg: &RefineConfig,
    report: Report<'_>,
) -> Result<Refined, Error> {
    let mut scorer = match backend {
        Backend::Gpu(ctx) => AnyGradientScorer::Gpu(GpuGradientScorer::new(ctx, setup)?),
        #[cfg(not(target_arch = "wasm32"))]
        Backend::Hybrid(_) => AnyGradientScorer::Cpu(CpuScorer::new(setup)?),
        Backend::Cpu => AnyGradientScorer::Cpu(CpuScorer::new(setup)?),
        Backend::CpuShared(helpers) => {
            AnyGradientScorer::Shared(SharedScorer::new(helpers, setup)?)
        }
    };
    refine(&mut scorer, start, refine_cfg, report).await
}

/// Search, then refinement if configured, at the pair's translation.
pub async fn estimate(
    backend: Backend<'_>,
    pair: &Pair,
    cfg: &SearchConfig,
) -> Result<Estimate, Error> {
    estimate_reporting(backend, pair, cfg, &mut |_| {}).await
}

/// [`estimate`], telling `report` how far each stage has got (the web app's progress). A GPU that fails
/// on the way (lost, out of memory, a command refused) does not end the run: the CPU twins make the
/// estimate again, and [`Estimate::fallback`] says why.
pub async fn estimate_reporting(
    backend: Backend<'_>,
    pair: &Pair,
    cfg: &SearchConfig,
    report: Report<'_>,
) -> Result<Estimate, Error> {
    let mut est = match estimate_on(backend, pair, cfg, &mut *report).await {
        Err(Error::Gpu(e)) if !matches!(backend, Backend::Cpu | Backend::CpuShared(_)) => {
            let mut est = estimate_on(Backend::Cpu, pair, cfg, report).await?;
            est.fallback = Some(format!("{e}; the CPU twins made the estimate instead"));
            est
        }
        done => done?,
    };
    if let Backend::Gpu(ctx) = backend {
        est.shrunk = ctx.take_memory_note();
    }
    Ok(est)
}

/// [`estimate_reporting`] on `backend` alone.
async fn estimate_on(
    backend: Backend<'_>,
    pair: &Pair,
    cfg: &SearchConfig,
    report: Report<'_>,
) -> Result<Estimate, Error> {
    let mut search = estimate_rotation(backend, pair, cfg, &mut *report).await?;
    if picks(pair, cfg) {
        search = ranked(pair, cfg, search)?;
    }
    let t0 = now_s();
    let mut refined: Option<(f32, Refined)> = None;
    if let Some(r) = &cfg.refine {
        let starts = search.top.len().min(cfg.refine_starts.max(1));
        for (i, h) in search.top.iter().take(starts).enumerate() {
            // The refinement counts its own evaluations; which start it is, only this loop knows.
            let mut relabelled = |mut p| {
                if let Progress::Refined {
                    start, starts: n, ..
                } = &mut p
                {
                    (*start, *n) = (i + 1, starts);
                }
                report(p)
            };
            let candidate =
                refine_rotation(backend, pair, (cfg, r), &h.pose(), &mut relabelled).await?;
            // Refined hypotheses are judged by the rule that picked them (one needs no judging).
            let score = if starts > 1 && picks(pair, cfg) {
                pick_score(pair, cfg, &candidate.pose, candidate.loss)?
            } else {
                candidate.loss
            };
            if refined.as_ref().is_none_or(|(best, _)| score < *best) {
                refined = Some((score, candidate));
            }
        }
    }
    let refined = refined.map(|(_, r)| r);
    Ok(Estimate {
        search,
        refined,
        refine_seconds: now_s() - t0,
        fallback: None,
        shrunk: None,
    })
}

/// The rule that places a pair's candidates: none where its translation is given (nothing is
/// estimated), otherwise the config's.
fn placement(pair: &Pair, cfg: &SearchConfig) -> Align {
    if pair.translation_given {
        Align::None
    } else {
        cfg.align
    }
}

/// What places a pair's candidates with `mesh` (the pair's mesh at `ALIGN_STRIDE`) in the loss
/// camera, onto the query's loss-crop mask (None where nothing is placed).
fn aligner<'a>(pair: &Pair, cfg: &SearchConfig, mesh: &'a Mesh) -> Option<Aligner<'a>> {
    Aligner::new(
        placement(pair, cfg),
        mesh,
        pair.loss_k(),
        &pair.query.crop2.mask,
    )
}

/// Where the search places a candidate of rotation `r` before it scores it (None where it places
/// nothing: a translation given, or no placement rule). The evaluation asks it of the GT rotation.
pub fn placed(pair: &Pair, cfg: &SearchConfig, r: glam::DMat3) -> Result<Option<Pose>, Error> {
    if placement(pair, cfg) == Align::None {
        return Ok(None);
    }
    let mesh = pair.mesh_at_stride(ALIGN_STRIDE)?;
    let start = Pose {
        r,
        t: pair.translation,
    };
    Ok(aligner(pair, cfg, &mesh).map(|a| a.place(start)))
}

/// Searches the mesh's rotation at the pair's translation.
pub async fn estimate_rotation(
    backend: Backend<'_>,
    pair: &Pair,
    cfg: &SearchConfig,
    report: Report<'_>,
) -> Result<SearchResult, Error> {
    let target = LossTarget::of_pair(pair);
    let k = pair.loss_k();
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
    let mut coarse = match &coarse_inputs {
        Some(c) => Some(
            scorer(
                backend,
                ScoreSetup {
                    mesh: &c.mesh,
                    k: k.scaled(c.scale),
                    target: &c.target,
                    config: cfg,
                },
            )
            .await?,
        ),
        None => None,
    };
    let mut fine = scorer(
        backend,
        ScoreSetup {
            mesh: &pair.mesh,
            k,
            target: &target,
            config: cfg,
        },
    )
    .await?;
    // A translation that is not given (the product protocol's) is an estimate: each candidate is placed
    // on the query mask (when the config says how) and the distance is searched as well.
    let depths: &[f64] = if pair.translation_given {
        &[]
    } else {
        &DEPTH_FACTORS
    };
    // The coarse stage's mesh serves when it has the stride the silhouettes need (the fast config's).
    let reuse = cfg.coarse.is_some_and(|c| c.stride == ALIGN_STRIDE);
    let own_mesh = (placement(pair, cfg) != Align::None && !reuse)
        .then(|| pair.mesh_at_stride(ALIGN_STRIDE))
        .transpose()?;
    let align_mesh = own_mesh
        .as_ref()
        .or(coarse_inputs.as_ref().map(|c| &c.mesh));
    let aligner = align_mesh.and_then(|m| aligner(pair, cfg, m));
    search(
        cfg,
        (coarse.as_mut(), &mut fine),
        pair.translation,
        depths,
        aligner.as_ref(),
        report,
    )
    .await
}
