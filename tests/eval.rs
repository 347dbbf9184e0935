//! Evaluation: the pair generator's criterion, shards that merge into the whole report, a
//! deterministic end-to-end pair on the GPU, and what each hypothesis records.

mod common;

use refpose::capture::bop::{BopScene, DepthDir};
use refpose::eval::metrics::Symmetries;
use refpose::eval::pairs::{generate, read_pairs_file, shard, without_in_plane, PairSpec};
use refpose::eval::report::{PairRecord, Report, Seconds, StageErrors, TranslationError};
use refpose::eval::run::{evaluate_pair, EvalSettings};
use refpose::geometry::geodesic_deg;
use refpose::mesh::MeshOptions;
use refpose::protocol::{Masks, Protocol};
use refpose::solve::config::Sampler;
use refpose::solve::estimate::Backend;
use refpose::solve::SearchConfig;

#[test]
fn generator_angle_matches_the_paper_pairs_file() {
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let scene = BopScene::open(&lmo, 2).expect("scene");
    let text = std::fs::read_to_string(lmo.join("paper_pairs.json")).expect("read");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let mut checked = 0;
    for (obj, list) in v["pairs"].as_object().expect("pairs") {
        for p in list.as_array().expect("list") {
            let obj: u32 = obj.parse().expect("id");
            let r = scene
                .instance(p["ref"].as_u64().expect("ref") as u32, obj)
                .expect("ref")
                .1;
            let q = scene
                .instance(p["query"].as_u64().expect("q") as u32, obj)
                .expect("q")
                .1;
            let ours = geodesic_deg(&without_in_plane(&r.r), &without_in_plane(&q.r));
            let theirs = p["angle_no_inplane"].as_f64().expect("angle");
            // We project BOP's rounded matrices (determinants up to 1.014) onto rotations first; the file used
            // them raw, which moves the angle by up to ~0.1 degree. A wrong criterion would be off by degrees.
            assert!(
                (ours - theirs).abs() < 0.5,
                "object {obj} {p}: {ours} vs {theirs}"
            );
            checked += 1;
        }
    }
    assert!(checked > 100);
    assert_eq!(
        read_pairs_file(&lmo.join("paper_pairs.json"))
            .expect("pairs")
            .len(),
        checked
    );

    let a = generate(&scene, &[5, 12], 20, 7).expect("generate");
    assert_eq!(
        a,
        generate(&scene, &[5, 12], 20, 7).expect("again"),
        "same seed, same pairs"
    );
    assert_ne!(a, generate(&scene, &[5, 12], 20, 8).expect("other seed"));
    assert_eq!(a.len(), 40);
    for p in &a {
        let r = scene.instance(p.reference, p.obj).expect("r").1;
        let q = scene.instance(p.query, p.obj).expect("q").1;
        assert!(p.reference != p.query);
        assert!(geodesic_deg(&without_in_plane(&r.r), &without_in_plane(&q.r)) < 90.0);
    }
}

fn record(obj: u32, i: u32, err: f64) -> PairRecord {
    PairRecord {
        pair: PairSpec {
            obj,
            reference: i,
            query: i + 100,
        },
        gt_angle_deg: 30.0,
        init: StageErrors {
            plain: err,
            symmetric: err.min(5.0),
        },
        refined: None,
        loss: 0.1,
        translation: TranslationError {
            mm: f64::from(i),
            percent: 0.1 * f64::from(i),
            distance_ratio: 1.0,
        },
        mask_iou: None,
        truth_placed: None,
        view_change: None,
        seconds: Seconds {
            total: 1.0,
            init: 0.5,
            ..Default::default()
        },
        top: Vec::new(),
    }
}

#[test]
fn shard_reports_merge_into_the_whole() {
    let records: Vec<PairRecord> = (0..12)
        .map(|i| record(1 + i % 2, i, 2.5 * i as f64))
        .collect();
    let config = serde_json::json!({"config": "test", "shard": null});
    let whole = Report::new(config.clone(), records.clone(), vec![2]);
    let parts: Vec<Report> = (0..3)
        .map(|k| {
            let mut c = config.clone();
            c["shard"] = serde_json::json!(format!("{k}/3"));
            let idx: Vec<usize> = shard(
                (0..12)
                    .map(|i| PairSpec {
                        obj: 0,
                        reference: i,
                        query: 0,
                    })
                    .collect(),
                k,
                3,
            )
            .iter()
            .map(|p| p.reference as usize)
            .collect();
            Report::new(
                c,
                idx.iter().map(|&i| records[i].clone()).collect(),
                vec![2],
            )
        })
        .collect();
    let merged = Report::merge(parts).expect("merge");
    assert_eq!(merged.overall, whole.overall);
    assert_eq!(merged.objects, whole.objects);
    assert_eq!(merged.pairs, whole.pairs);
    let overall = whole.overall.clone().expect("overall");
    assert_eq!(overall.n, 12);
    assert!((overall.init.acc["10"] - 100.0 * 4.0 / 12.0).abs() < 1e-9);
    // Millimetres 0..11: the median of an even count is the mean of the middle two.
    assert!((overall.translation_median.mm - 5.5).abs() < 1e-9);
    assert!((overall.translation_median.percent - 0.55).abs() < 1e-9);
    assert!(whole.table().contains("overall"));
    assert_eq!(whole.csv().lines().count(), 13);
    let mut other = Report::new(
        serde_json::json!({"config": "other"}),
        vec![record(1, 0, 1.0)],
        vec![],
    );
    other.config["x"] = serde_json::json!(1);
    assert!(Report::merge(vec![whole.clone(), other]).is_err());
}

/// The fast configuration shrunk to a few candidates, under `protocol` with GT masks.
fn small_settings(protocol: Protocol) -> EvalSettings {
    let mut search = SearchConfig::fast();
    search.sampler = Sampler::Uniform { count: 24 };
    search.coarse.as_mut().expect("coarse").keep = 6;
    search.local.as_mut().expect("local").axes = 4;
    EvalSettings {
        search,
        depth_dir: DepthDir::DepthRender,
        mesh: MeshOptions::default(),
        protocol,
        masks: Masks::Gt,
        box_prior: None,
        gt_translation: false,
    }
}

/// The bundled sample's pair (object 5, 1107 -> 79) evaluated on `backend`.
fn evaluate_sample(backend: Backend<'_>, scene: &BopScene, settings: &EvalSettings) -> PairRecord {
    let spec = PairSpec {
        obj: 5,
        reference: 1107,
        query: 79,
    };
    pollster::block_on(evaluate_pair(
        backend,
        scene,
        spec,
        settings,
        None,
        &Symmetries::default(),
    ))
    .expect("evaluate")
}

#[test]
fn a_sample_pair_evaluates_deterministically_on_the_gpu() {
    let ctx = common::gpu();
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    let settings = small_settings(Protocol::Paper);
    let run = || evaluate_sample(Backend::Gpu(&ctx), &scene, &settings);
    let a = run();
    let b = run();
    assert_eq!(a.init, b.init);
    assert_eq!(a.loss, b.loss);
    assert!(a.init.plain.is_finite() && a.init.plain <= 180.0);
    assert!((a.gt_angle_deg - 23.58).abs() < 0.05, "{}", a.gt_angle_deg);
}

#[test]
fn each_hypothesis_records_its_translation_against_the_truth_and_the_start() {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    let run = |protocol| {
        let mut settings = small_settings(protocol);
        settings.search.refine = None;
        evaluate_sample(Backend::Cpu, &scene, &settings)
    };
    // The paper protocol holds the GT translation: no error, every hypothesis at the start.
    let paper = run(Protocol::Paper);
    assert!(paper.truth_placed.is_none(), "nothing is placed: {paper:?}");
    for h in &paper.top {
        assert!(h.translation.mm < 1e-9, "{h:?}");
        assert!((h.translation.distance_ratio - 1.0).abs() < 1e-12, "{h:?}");
        let o = h.from_start;
        assert!(
            (o.distance_ratio - 1.0).abs() < 1e-12 && o.ray_angle_deg < 1e-6,
            "{h:?}"
        );
    }
    // The product protocol places each hypothesis: the unrefined estimate is the first hypothesis,
    // so their translation errors agree, and every hypothesis lies near the masks' estimate (the depth
    // stage moves it by at most 12%, the placement by the box a little sideways).
    let product = run(Protocol::Product);
    let first = product.top.first().expect("hypotheses");
    assert_eq!(first.translation, product.translation);
    assert!(product.translation.mm > 0.0);
    // Each error's distance ratio is the estimate's distance over the truth's: the error's percent
    // is at least how far the ratio is from 1.
    let t = product.translation;
    assert!(
        t.percent >= 100.0 * (t.distance_ratio - 1.0).abs() - 1e-9,
        "{t:?}"
    );
    // The GT rotation placed as every candidate is: on the sample, within a few percent of the truth.
    let placed = product
        .truth_placed
        .expect("the product protocol places candidates");
    assert!(placed.percent < 10.0, "{placed:?}");
    for h in &product.top {
        let o = h.from_start;
        assert!(
            (0.5..2.0).contains(&o.distance_ratio) && o.ray_angle_deg < 10.0,
            "{h:?}"
        );
    }
}

#[test]
fn the_view_change_is_the_angle_between_the_cameras_seen_from_the_object() {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    // Each camera's centre in the model frame, -R^T t, seen from the model's origin.
    let centre = |imid| {
        let (_, pose) = scene.instance(imid, 5).expect("instance");
        -(pose.r.transpose() * pose.t)
    };
    let truth = centre(79).angle_between(centre(1107)).to_degrees();
    let run = |protocol| {
        let mut settings = small_settings(protocol);
        settings.search.refine = None;
        let record = evaluate_sample(Backend::Cpu, &scene, &settings);
        record.view_change.expect("recorded")
    };
    // The paper protocol turns the mesh about the model's origin: the angle itself.
    let paper = run(Protocol::Paper);
    assert!(
        (paper.truth_deg - truth).abs() < 1e-6,
        "{paper:?} vs {truth}"
    );
    assert!((0.0..=180.0).contains(&paper.estimate_deg), "{paper:?}");
    // The product protocol turns it about the object's estimated centre, a few mm from the can's
    // origin: nearly the same angle.
    let product = run(Protocol::Product);
    assert!(
        (product.truth_deg - truth).abs() < 3.0,
        "{product:?} vs {truth}"
    );
    // The GT relative rotation is 23.6 degrees, nearly all of it a roll about the line of sight,
    // which changes the picture, not the side the camera sees.
    assert!(truth < 5.0, "{truth}");
}
