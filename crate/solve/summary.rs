//! What an estimate tells a user: the relative rotation (reference camera -> query camera) as a matrix and
//! as an axis and angle, the translation, the loss, the distinct hypotheses and the time per stage. The
//! web app shows it; its JSON is the page's result.

use super::agreement::{agreements, Agreement};
use super::config::SearchConfig;
use super::estimate::Estimate;
use super::search::StageTime;
use crate::geometry::rotation::rows;
use crate::geometry::Pose;
use crate::protocol::Pair;
use serde::Serialize;

/// A rotation as a user reads it.
#[derive(Debug, Clone, Serialize)]
pub struct Rotation {
    /// Row-major rows.
    pub rows: [[f64; 3]; 3],
    /// Unit axis (reference camera coordinates).
    pub axis: [f64; 3],
    /// Angle about the axis, degrees.
    pub angle_deg: f64,
}

impl Rotation {
    fn of(m: &glam::DMat3) -> Self {
        let (axis, angle) = glam::DQuat::from_mat3(m).normalize().to_axis_angle();
        Self {
            rows: rows(m),
            axis: axis.to_array(),
            angle_deg: angle.to_degrees(),
        }
    }
}

/// One hypothesis of the search.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Its relative rotation.
    pub relative_rotation: Rotation,
    /// Its loss.
    pub loss: f32,
    /// Its render's agreement with the query, group by group.
    pub agreement: Agreement,
    /// Its pose of the mesh, for renders.
    pub mesh_pose: MeshPose,
}

/// A pose of the mesh (mesh frame -> query camera).
#[derive(Debug, Clone, Serialize)]
pub struct MeshPose {
    /// Rotation, row-major rows.
    pub rows: [[f64; 3]; 3],
    /// Translation, metres.
    pub translation: [f64; 3],
}

impl From<&Pose> for MeshPose {
    fn from(p: &Pose) -> Self {
        Self {
            rows: rows(&p.r),
            translation: p.t.to_array(),
        }
    }
}

/// The result of one estimate.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The configuration (rerun it with `--config` or a link's `config=`).
    pub config: SearchConfig,
    /// Who rendered and scored.
    pub device: String,
    /// Why the device differs from the one asked for, if it does.
    pub note: Option<String>,
    /// The final relative rotation (refined when refinement ran).
    pub relative_rotation: Rotation,
    /// The final loss.
    pub loss: f32,
    /// The final render's agreement with the query, group by group.
    pub agreement: Agreement,
    /// The final pose of the mesh (mesh frame -> query camera), for renders.
    pub mesh_pose: MeshPose,
    /// The search's best, before refinement.
    pub init: Candidate,
    /// Distinct hypotheses, best first (a symmetric object has several good ones).
    pub top_k: Vec<Candidate>,
    /// The search's stages.
    pub stages: Vec<StageTime>,
    /// Seconds of the refinement.
    pub refine_seconds: f64,
    /// The loss of each refinement evaluation, in order (empty without refinement).
    pub refine_losses: Vec<f32>,
}

impl Summary {
    /// The summary of `est` for `pair`, with each pose's agreement measured on the CPU twins.
    pub fn new(
        pair: &Pair,
        est: &Estimate,
        cfg: &SearchConfig,
        device: String,
        note: Option<String>,
    ) -> Result<Self, crate::Error> {
        let best = &est.search.best;
        let hypotheses = std::iter::once(best).chain(&est.search.top);
        let poses: Vec<Pose> = std::iter::once(est.pose())
            .chain(hypotheses.clone().map(|h| h.pose()))
            .collect();
        let agreed = agreements(pair, cfg, &poses)?;
        let mut candidates = hypotheses
            .zip(&agreed[1..])
            .map(|(h, &agreement)| Candidate {
                relative_rotation: Rotation::of(&pair.relative_rotation(&h.rotation)),
                loss: h.loss,
                agreement,
                mesh_pose: MeshPose::from(&h.pose()),
            });
        let init = candidates.next().expect("the best hypothesis");
        Ok(Self {
            config: cfg.clone(),
            device,
            note,
            relative_rotation: Rotation::of(&pair.relative_rotation(&est.rotation())),
            loss: est.loss(),
            agreement: agreed[0],
            mesh_pose: MeshPose::from(&est.pose()),
            init,
            top_k: candidates.collect(),
            stages: est.search.stages.clone(),
            refine_seconds: est.refine_seconds,
            refine_losses: est
                .refined
                .as_ref()
                .map(|r| r.history.iter().map(|s| s.loss).collect())
                .unwrap_or_default(),
        })
    }
}
