//! Where a running estimate has got to, for a user who waits: the candidates a search stage has scored,
//! and the refinement's evaluations with their loss.

use serde::Serialize;

/// One report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Progress {
    /// `done` of a search stage's `total` candidates scored.
    Scored {
        /// The stage ("coarse", "full", "depth", "local").
        stage: &'static str,
        /// Candidates scored so far.
        done: usize,
        /// The stage's candidates.
        total: usize,
    },
    /// Refinement evaluation `step` of at most `steps` (a plateau may stop it sooner) from start
    /// `start` of `starts` (the hypotheses refined, one after the other), and its loss.
    Refined {
        /// The hypothesis being refined, from 1.
        start: usize,
        /// How many are refined.
        starts: usize,
        /// Evaluations so far.
        step: usize,
        /// The configuration's evaluations.
        steps: usize,
        /// This evaluation's loss.
        loss: f32,
    },
}

/// Poses a stage scores between two reports, unless the scorer batches more at once (the GPU's atlas).
pub const REPORT_EVERY: usize = 128;

/// A receiver of reports (`&mut |_| {}` for none).
pub type Report<'a> = &'a mut dyn FnMut(Progress);
