//! The flip check a user can see: how well each hypothesis's render agrees with the query in each group
//! of the loss, the RGB images' MS-SSIM and the semantic maps' MS-SSIM. A hypothesis that wins on colour
//! while its semantic agreement is low matches the object's colours with its parts in the wrong places,
//! which is what a flip looks like.

use super::score::{cpu_groups, CpuLoss, ScoreSetup};
use super::target::LossTarget;
use super::SearchConfig;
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
