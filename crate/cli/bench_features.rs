//! `refpose bench features`: milliseconds per image for the feature extractor (resize, model, grid) at
//! each working size, and for the PCA fit and the two maps, on the sample pair's crops 1.

use super::features::ModelArgs;
use super::sample::{median_seconds, SampleArgs};
use super::CliResult;
use clap::Args;
use refpose::features::{CropFeatures, Pca};

#[derive(Args, Debug)]
pub(crate) struct BenchFeaturesArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Working sizes to time.
    #[arg(long, value_delimiter = ',', default_value = "224,448")]
    sizes: Vec<u32>,
    #[command(flatten)]
    sample: SampleArgs,
    /// Repetitions (the median is reported).
    #[arg(long, default_value_t = 7)]
    reps: usize,
}

/// Median milliseconds of `reps` runs of `f` (after one warm-up run).
fn median_ms<T, E>(reps: usize, f: impl FnMut() -> Result<T, E>) -> Result<f64, E> {
    Ok(median_seconds(reps, f)? * 1e3)
}

pub(crate) fn run(a: BenchFeaturesArgs) -> CliResult {
    let pair = a.sample.load(1)?;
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
            let pca = Pca::fit(&r.grid, &r.foreground, extractor.first_component());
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
