//! Evaluation on BOP data (DESIGN.md §2): pairs, errors, reports.

pub mod metrics;
pub mod pairs;
pub mod report;
pub mod run;
