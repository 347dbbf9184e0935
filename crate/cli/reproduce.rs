//! `refpose reproduce`: reruns a reproduction bundle and says whether its recorded result comes out again
//! (exit status 1 when it does not, or when the bundle is malformed), printing both results.

use super::features::ModelArgs;
use super::render::Device;
use super::CliResult;
use clap::Args;
use refpose::bundle::{Bundle, RecordedResult};
use refpose::capture::decode;
use refpose::features::FeatureExtractor;
use refpose::solve::estimate::estimate;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct ReproduceArgs {
    /// The bundle (`estimate --bundle-out`, or the web app's download).
    bundle: PathBuf,
    /// Rasterizer and loss for the rerun (the recorded backend must give the identical rotation; another
    /// one a rotation within the cross-backend bound).
    #[arg(long, value_enum, default_value = "auto")]
    device: Device,
    #[command(flatten)]
    model: ModelArgs,
}

fn print_result(what: &str, r: &RecordedResult) {
    let rows = r
        .relative_rotation
        .map(|row| row.map(|v| (v * 1e6).round() / 1e6));
    println!(
        "  {what}: loss {:.6}, relative rotation rows {rows:?}",
        r.loss
    );
}

pub(crate) fn run(a: ReproduceArgs) -> CliResult {
    let name = a.bundle.display().to_string();
    let bundle = Bundle::from_zip(decode::read_file(&a.bundle)?, &name)?;
    let m = &bundle.manifest;
    let mut pair = bundle.pair()?;
    if let Some(recorded) = &m.model {
        let file = |p: &str| std::path::Path::new(p).file_name().map(|f| f.to_owned());
        if file(recorded) != file(&a.model.model.display().to_string()) {
            eprintln!(
                "note: the bundle was made with the model {recorded}; this rerun uses {} (--model)",
                a.model.model.display()
            );
        }
        let extractor = match m.extractor {
            // The settings it was made with, not the flags: a rerun with other layers or another
            // working size would not be the same run.
            Some(options) => {
                eprintln!(
                    "note: the feature model is loaded with the bundle's settings, not the model flags: {}",
                    serde_json::to_string(&options)?
                );
                FeatureExtractor::from_file(&a.model.model, &options).map_err(|e| {
                    format!(
                        "{name}: its feature model settings do not load {}: {e}",
                        a.model.model.display()
                    )
                })?
            }
            None => a.model.load(None)?,
        };
        pair.add_semantic(&extractor)?;
    }
    let ctx = a.device.context()?;
    let backend = a.device.backend(ctx.as_ref());
    let est = pollster::block_on(estimate(backend, &pair, &m.config))?;
    if let Some(why) = est.device_note() {
        eprintln!("note: {why}");
    }
    let device = est.device(backend);
    let new = RecordedResult::of(&pair, &est);
    let agreement = bundle.compare(&new, &device);
    println!(
        "{name}: refpose {} on {}, config {}, rerun here on {}",
        m.refpose, m.backend, m.config.name, device
    );
    print_result("recorded", &m.result);
    print_result("rerun   ", &new);
    println!(
        "  {:.6} deg apart, loss changed by {:.4}%",
        agreement.rotation_deg,
        100.0 * agreement.loss_change
    );
    if agreement.reproduced {
        println!("reproduced");
        return Ok(());
    }
    Err(format!(
        "{name} does not reproduce: {}; the bundle's inputs or result differ from what was run",
        agreement.rule()
    )
    .into())
}
