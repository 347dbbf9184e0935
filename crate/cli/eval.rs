//! `refpose eval`: the paper's protocol over many pairs, with a results table, JSON and CSV; and
//! `refpose eval-merge` to join the JSON of shards.

use super::features::ModelArgs;
use super::render::Device;
use super::CliResult;
use clap::Args;
use refpose::capture::bop::{BopScene, DepthDir};
use refpose::clock::now_s;
use refpose::eval::metrics::Symmetries;
use refpose::eval::pairs::{generate, read_pairs_file, shard, PairSpec};
use refpose::eval::report::Report;
use refpose::eval::run::{evaluate_pair, EvalSettings};
use refpose::mesh::MeshOptions;
use refpose::protocol::{Masks, Protocol};
use refpose::render::Culling;
use refpose::segment::PriorOptions;
use refpose::solve::align::Align;
use refpose::solve::SearchConfig;
use serde_json::json;
use std::io::Write as _;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub(crate) struct EvalArgs {
    /// BOP dataset folder (holding test/NNNNNN and models/models_info.json).
    #[arg(long)]
    bop: PathBuf,
    /// Scene id.
    #[arg(long, default_value_t = 2)]
    scene: u32,
    /// paper (paper_pairs.json in the BOP folder), generate (the paper's generator) or a FILE.json in the
    /// format of paper_pairs.json.
    #[arg(long, default_value = "paper")]
    pairs: String,
    /// Only these objects (comma-separated ids).
    #[arg(long, value_delimiter = ',')]
    objects: Option<Vec<u32>>,
    /// At most this many pairs per object.
    #[arg(long)]
    limit: Option<usize>,
    /// Seed of the pair generator.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// paper (GT masks and translation, the mesh in the model frame) or product (masks only: the mesh in
    /// the reference camera frame, the translation estimated from the masks and refined).
    #[arg(long, default_value = "paper")]
    protocol: Protocol,
    /// Masks: gt (the GT visible masks) or box (segmented inside each image's bbox_visib, the reference
    /// from depth and colour, the query from colour; the GT masks only score them, as mask IoU).
    #[arg(long, default_value = "gt")]
    masks: Masks,
    /// With --masks box: segment the query on colour alone, without the foreground prior learnt from
    /// the semantic features of the reference's mask (the prior also needs the semantic maps'
    /// extractor, so --no-semantic drops it too).
    #[arg(long)]
    no_box_prior: bool,
    /// Diagnosis, not a user's input: give the query's GT translation (the object's centre where the GT
    /// pose puts it) and hold it through the search and the refinement, so that a product-protocol run
    /// measures what estimating the translation costs.
    #[arg(long)]
    gt_translation: bool,
    /// Search configuration: paper, fast or a JSON file (the "config" of a --json result).
    #[arg(long, default_value = "paper")]
    config: String,
    /// Reference depth folder.
    #[arg(long, default_value = "depth_render")]
    depth_dir: DepthDir,
    /// Skip the gradient refinement (init only).
    #[arg(long)]
    no_refine: bool,
    /// Drop the reference's masked depth pixels that stand off the surface around them: off, on, or the
    /// filter's JSON ({"radius":6,"tolerance":0.02,"passes":2,"fill":8}).
    #[arg(long, default_value = "off", value_parser = refpose::surface_filter::parse)]
    surface_filter: ::std::option::Option<refpose::surface_filter::SurfaceFilter>,
    #[command(flatten)]
    model: ModelArgs,
    /// Drop the semantic term of the loss.
    #[arg(long)]
    no_semantic: bool,
    /// Drop the RGB term of the loss.
    #[arg(long)]
    no_rgb: bool,
    /// Back-face rule: paper, true or none.
    #[arg(long, default_value = "paper")]
    culling: Culling,
    /// Override the configuration's candidate placement (product protocol): none, box or moments.
    #[arg(long)]
    align: Option<Align>,
    /// Rasterizer and loss.
    #[arg(long, value_enum, default_value = "auto")]
    device: Device,
    /// Run shard i of n ("i/n", i from 0).
    #[arg(long)]
    shard: Option<String>,
    /// Write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write one CSV row per pair.
    #[arg(long)]
    csv: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub(crate) struct EvalMergeArgs {
    /// JSON reports of the shards.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Merged JSON report.
    #[arg(long)]
    json: PathBuf,
    /// Merged CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--shard {s:?}: expected i/n with 0 <= i < n, e.g. 0/4");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.parse().map_err(|_| bad())?, n.parse().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

fn select_pairs(
    a: &EvalArgs,
    scene: &BopScene,
) -> Result<Vec<PairSpec>, Box<dyn std::error::Error>> {
    let objects_filter = |p: &PairSpec| a.objects.as_ref().is_none_or(|o| o.contains(&p.obj));
    let mut pairs: Vec<PairSpec> = match a.pairs.as_str() {
        "paper" => read_pairs_file(&a.bop.join("paper_pairs.json"))?,
        "generate" => {
            let objects = a
                .objects
                .clone()
                .ok_or("--pairs generate needs --objects (e.g. --objects 1,5,10,11,12)")?;
            generate(scene, &objects, a.limit.unwrap_or(usize::MAX), a.seed)?
        }
        file => read_pairs_file(Path::new(file))?,
    };
    pairs.retain(objects_filter);
    if let Some(limit) = a.limit {
        let mut per_obj = std::collections::BTreeMap::<u32, usize>::new();
        pairs.retain(|p| {
            let n = per_obj.entry(p.obj).or_default();
            *n += 1;
            *n <= limit
        });
    }
    if let Some(s) = &a.shard {
        let (i, n) = parse_shard(s)?;
        pairs = shard(pairs, i, n);
    }
    if pairs.is_empty() {
        return Err("no pairs selected: check --pairs, --objects and --limit".into());
    }
    Ok(pairs)
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn save(report: &Report, json_out: Option<&Path>, csv_out: Option<&Path>) -> CliResult {
    if let Some(p) = json_out {
        write(p, &serde_json::to_string_pretty(report)?)?;
    }
    if let Some(p) = csv_out {
        write(p, &report.csv())?;
    }
    Ok(())
}

pub(crate) fn run(a: EvalArgs) -> CliResult {
    if a.no_rgb && a.no_semantic {
        return Err("--no-rgb and --no-semantic together leave no loss term".into());
    }
    let mut search = SearchConfig::named(&a.config)?
        .for_inputs(a.protocol, a.masks.sources()[1].as_query_mask());
    search.culling = a.culling;
    if let Some(align) = a.align {
        search.align = align;
    }
    if a.no_refine {
        search.refine = None;
    }
    if a.no_rgb {
        search.w_rgb = 0.0;
    }
    if a.no_semantic {
        search.w_sem = 0.0;
    }
    let scene = BopScene::open(&a.bop, a.scene)?;
    let pairs = select_pairs(&a, &scene)?;
    let info = a.bop.join("models/models_info.json");
    let symmetries = if info.is_file() {
        Symmetries::read(&info)?
    } else {
        Symmetries::default()
    };
    let settings = EvalSettings {
        search: search.clone(),
        depth_dir: a.depth_dir,
        mesh: MeshOptions {
            surface_filter: a.surface_filter,
            ..MeshOptions::default()
        },
        protocol: a.protocol,
        masks: a.masks,
        box_prior: (a.masks == Masks::Box && !a.no_box_prior && !a.no_semantic)
            .then(PriorOptions::default),
        gt_translation: a.gt_translation,
    };
    let extractor = if a.no_semantic {
        None
    } else {
        Some(a.model.load(None)?)
    };
    let ctx = a.device.context()?;
    let backend = a.device.backend(ctx.as_ref());
    let config = json!({
        "bop": a.bop, "scene": a.scene, "pairs": a.pairs, "objects": a.objects, "limit": a.limit, "seed": a.seed,
        "protocol": a.protocol, "masks": a.masks, "box_prior": settings.box_prior, "gt_translation": a.gt_translation, "depth_dir": a.depth_dir, "search": search, "mesh": settings.mesh,
        "semantic": !a.no_semantic, "model": (!a.no_semantic).then(|| a.model.model.clone()),
        "extractor": extractor.as_ref().map(|e| json!({"kind": e.kind(), "outputs": e.output_names(), "input_size": e.input_size(),
                                                          "background": e.background(), "map_range": e.map_range(),
                                                          "first_component": e.first_component()})), "rgb": !a.no_rgb, "refine": search.refine.is_some(), "shard": a.shard,
        "device": backend.name(),
    });
    let mut records = Vec::with_capacity(pairs.len());
    let start = now_s();
    for (i, spec) in pairs.iter().enumerate() {
        let r = pollster::block_on(evaluate_pair(
            backend,
            &scene,
            *spec,
            &settings,
            extractor.as_ref(),
            &symmetries,
        ))
        .map_err(|e| {
            format!(
                "object {} pair {} -> {}: {e}",
                spec.obj, spec.reference, spec.query
            )
        })?;
        let elapsed = now_s() - start;
        let eta = elapsed / (i + 1) as f64 * (pairs.len() - i - 1) as f64;
        eprint!(
            "\r[{}/{}] object {} {} -> {}: error {:.1} deg; {:.0} s elapsed, ~{:.0} s left   ",
            i + 1,
            pairs.len(),
            spec.obj,
            spec.reference,
            spec.query,
            r.init.plain,
            elapsed,
            eta
        );
        let _ = std::io::stderr().flush();
        records.push(r);
    }
    eprintln!();
    let symmetric: std::collections::BTreeSet<u32> = pairs
        .iter()
        .map(|p| p.obj)
        .filter(|&o| symmetries.has(o))
        .collect();
    let report = Report::new(config, records, symmetric.into_iter().collect());
    print!("{}", report.table());
    save(&report, a.json.as_deref(), a.csv.as_deref())
}

pub(crate) fn merge(a: EvalMergeArgs) -> CliResult {
    let mut reports = Vec::new();
    for p in &a.inputs {
        let text =
            std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
        reports.push(
            serde_json::from_str(&text)
                .map_err(|e| format!("{} is not an eval report: {e}", p.display()))?,
        );
    }
    let report = Report::merge(reports)?;
    print!("{}", report.table());
    save(&report, Some(&a.json), a.csv.as_deref())
}

#[cfg(test)]
mod tests {
    use super::parse_shard;

    #[test]
    fn shard_specs_are_checked() {
        assert_eq!(parse_shard("0/4"), Ok((0, 4)));
        assert_eq!(parse_shard("3/4"), Ok((3, 4)));
        for bad in ["4/4", "1/0", "x/2", "2", "-1/3"] {
            let e = parse_shard(bad).expect_err(bad);
            assert!(e.contains("expected i/n"), "{e}");
        }
    }
}
