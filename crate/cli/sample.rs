//! What the demo and the benchmarks share: the bundled sample pair (or another pair of object 5 in a BOP
//! folder) and medians.

use super::pair_args::PairArgs;
use clap::Args;
use refpose::capture::bop::DepthDir;
use refpose::protocol::BopPair;
use std::path::PathBuf;

/// Object of the bundled sample (LM-O can).
pub(crate) const SAMPLE_OBJECT: u32 = 5;

/// A pair of object 5 in a BOP folder with rendered depth; the bundled sample by default.
#[derive(Args, Debug, Clone)]
pub(crate) struct SampleArgs {
    /// BOP folder with object 5 (LM-O scene 2 layout); the bundled sample by default.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/www/sample"))]
    pub(crate) bop: PathBuf,
    /// Reference image id.
    #[arg(long = "ref", default_value_t = 1107)]
    pub(crate) reference: u32,
    /// Query image id.
    #[arg(long, default_value_t = 79)]
    pub(crate) query: u32,
}

impl SampleArgs {
    /// Loads the pair under the paper protocol with a mesh of the given pixel stride.
    pub(crate) fn load(&self, stride: u32) -> Result<BopPair, refpose::Error> {
        PairArgs {
            bop: Some(self.bop.clone()),
            scene: 2,
            obj: Some(SAMPLE_OBJECT),
            depth_dir: DepthDir::DepthRender,
            stride,
            edge_ratio: 4.0,
            surface_filter: None,
            protocol: refpose::protocol::Protocol::Paper,
            masks: refpose::protocol::Masks::Gt,
            ref_box: None,
            query_box: None,
            no_box_prior: false,
        }
        .load(self.reference, self.query)
    }
}

/// The median of measurements.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Median seconds of `reps` runs of `f`, after one warm-up run.
pub(crate) fn median_seconds<T, E>(
    reps: usize,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<f64, E> {
    f()?;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let start = std::time::Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}
