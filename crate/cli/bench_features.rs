//! `refpose bench features`: milliseconds per image for the feature extractor (resize, model, grid) at
//! each working size, and for the PCA fit and the two maps, on the sample pair's crops 1.

use super::features::ModelArgs;
use super::pair_args::PairArgs;
use super::CliResult;
use clap::Args;
use refpose::capture::bop::DepthDir;
use refpose::features::{CropFeatures, Pca};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug)]
pub(crate) struct BenchFeaturesArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Working sizes to time.
    #[arg(long, value_delimiter = ',', default_value = "224,448")]
    sizes: Vec<u32>,
    /// BOP folder with the can (object 5); the bundled sample by default.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/www/sample"))]
    bop: PathBuf,
    /// Reference image id.
    #[arg(long = "ref", default_value_t = 1107)]
    reference: u32,
    /// Query image id.
    #[arg(long, default_value_t = 79)]
    query: u32,
    /// Repetitions (the median is reported).
    #[arg(long, default_value_t = 7)]
    reps: usize,
}

/// Median milliseconds of `reps` runs of `f` (after one warm-up run).
fn median_ms<T, E>(reps: usize, mut f: impl FnMut() -> Result<T, E>) -> Result<f64, E> {
    f()?;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let start = Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

pub(crate) fn run(a: BenchFeaturesArgs) -> CliResult {
    let pair = PairArgs {
        bop: a.bop.clone(),
        scene: 2,
        obj: 5,
        depth_dir: DepthDir::DepthRender,
        stride: 1,
        edge_ratio: 4.0,
    }
    .load(a.reference, a.query)?;
    let (reference, query) = (&pair.reference.crop1, &pair.query.crop1);
    println!(
        "model: {}; crops 1: {}x{} and {}x{}; median of {} reps, after one warm-up",
        a.model.model.display(),
        reference.rgb.width,
        reference.rgb.height,
        query.rgb.width,
        query.rgb.height,
        a.reps
    );
    println!(
        "{:>5} {:>6} {:>9} {:>9} {:>12} {:>12} {:>10}",
        "size", "kind", "grid", "channels", "extract ms", "ref fg cells", "pca+maps ms"
    );
    for &size in &a.sizes {
        let extractor = a.model.load(Some(size))?;
        let extract_ms = median_ms(a.reps, || extractor.extract(&reference.rgb))?;
        let r = CropFeatures::extract(&extractor, reference, "reference")?;
        let q = CropFeatures::extract(&extractor, query, "query")?;
        let pca_ms = median_ms(a.reps, || {
            let pca = Pca::fit(&r.grid, &r.foreground);
            Ok::<_, refpose::Error>((r.semantic_map(&pca, reference), q.semantic_map(&pca, query)))
        })?;
        println!(
            "{:>5} {:>6} {:>9} {:>9} {:>12.1} {:>12} {:>10.1}",
            size,
            extractor.kind().to_string(),
            format!("{}x{}", r.grid.h, r.grid.w),
            r.grid.c,
            extract_ms,
            r.foreground.indices().count(),
            pca_ms
        );
    }
    Ok(())
}
