//! `refpose bench estimate`: seconds of each stage of a whole estimate (the search's stages and the
//! refinement), medians over repetitions of the bundled sample and over held-in pairs of a BOP folder
//! (every n-th pair of its paper_pairs.json, spread over the objects).

use super::features::ModelArgs;
use super::render::Device;
use super::sample::{median, SAMPLE_OBJECT};
use super::CliResult;
use clap::Args;
use refpose::capture::bop::{BopScene, DepthDir};
use refpose::eval::pairs::{read_pairs_file, shard, PairSpec};
use refpose::features::FeatureExtractor;
use refpose::mesh::MeshOptions;
use refpose::protocol::{BopPair, Masks, Protocol};
use refpose::solve::estimate::{estimate, Backend};
use refpose::solve::{QueryMask, SearchConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub(crate) struct BenchEstimateArgs {
    /// Search configuration: paper, fast or a JSON file.
    #[arg(long, default_value = "fast")]
    config: String,
    /// paper (GT masks and translation) or product (the translation from the masks).
    #[arg(long, default_value = "paper")]
    protocol: Protocol,
    /// Runs of the bundled sample (the median is reported).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// A BOP folder with paper_pairs.json (LM-O scene 2) for held-in pairs; none by default.
    #[arg(long)]
    bop: Option<PathBuf>,
    /// Held-in pairs: every n-th of the folder's list, this many.
    #[arg(long, default_value_t = 10)]
    pairs: usize,
    /// Rasterizer and loss.
    #[arg(long, value_enum, default_value = "auto")]
    device: Device,
    #[command(flatten)]
    model: ModelArgs,
}

/// Seconds of each stage of one estimate, by stage name (the search's stages, "refinement", "total").
type StageSeconds = BTreeMap<String, f64>;

fn once(
    backend: Backend<'_>,
    scene: &BopScene,
    spec: PairSpec,
    (cfg, protocol): (&SearchConfig, Protocol),
    extractor: &FeatureExtractor,
) -> Result<StageSeconds, refpose::Error> {
    let pair = BopPair::load(
        scene,
        spec.reference,
        spec.query,
        spec.obj,
        DepthDir::DepthRender,
        &MeshOptions::default(),
        protocol,
        Masks::Gt.sources(),
        None,
    )?
    .with_semantic(extractor)?;
    let est = pollster::block_on(estimate(backend, &pair, cfg))?;
    let mut s: StageSeconds = est
        .search
        .stages
        .iter()
        .map(|t| (t.stage.clone(), t.seconds))
        .collect();
    s.insert("refinement".into(), est.refine_seconds);
    let total = s.values().sum();
    s.insert("total".into(), total);
    Ok(s)
}

/// One row per stage: the median over `runs`.
fn print_medians(title: &str, runs: &[StageSeconds]) {
    println!("{title}: median seconds of {} runs", runs.len());
    let Some(first) = runs.first() else { return };
    for stage in first.keys() {
        let m = median(runs.iter().filter_map(|r| r.get(stage).copied()).collect());
        println!("  {stage:>10} {m:>7.3}");
    }
}

pub(crate) fn run(a: BenchEstimateArgs) -> CliResult {
    let cfg = SearchConfig::named(&a.config)?.for_inputs(a.protocol, QueryMask::Given);
    let extractor = a.model.load(None)?;
    let ctx = a.device.context()?;
    let backend = a.device.backend(ctx.as_ref());
    println!(
        "config {}, {:?} protocol, semantic maps on, backend {}",
        cfg.name,
        a.protocol,
        backend.name()
    );
    let sample = BopScene::open(
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/www/sample")),
        2,
    )?;
    let spec = PairSpec {
        obj: SAMPLE_OBJECT,
        reference: 1107,
        query: 79,
    };
    let setup = (&cfg, a.protocol);
    let runs = (0..a.reps.max(1))
        .map(|_| once(backend, &sample, spec, setup, &extractor))
        .collect::<Result<Vec<_>, _>>()?;
    print_medians("the bundled sample", &runs);
    if let Some(bop) = &a.bop {
        let scene = BopScene::open(bop, 2)?;
        let all = read_pairs_file(&bop.join("paper_pairs.json"))?;
        let every = all.len().div_ceil(a.pairs.max(1)).max(1);
        let chosen = shard(all, 0, every);
        let runs = chosen
            .iter()
            .map(|&p| once(backend, &scene, p, setup, &extractor))
            .collect::<Result<Vec<_>, _>>()?;
        print_medians(
            &format!("{} held-in pairs (every {every}th)", runs.len()),
            &runs,
        );
    }
    Ok(())
}
