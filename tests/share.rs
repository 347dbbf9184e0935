//! Scoring on several workers (the tab's helpers, each its own wasm instance): the setup a helper
//! rebuilds from bytes is the one it was made from, and an estimate whose search stages (and refinement
//! evaluations' semantic groups) are shared among 1, 2 or 3 helpers is bit for bit the estimate of one
//! worker alone. The summary of that estimate says, hypothesis by hypothesis, how its render's colours and
//! parts agree with the query: the terms its loss is made of, by which they can be ranked again.

mod common;

use refpose::capture::bop::BopScene;
use refpose::features::{ExtractorOptions, FeatureExtractor};
use refpose::protocol::{BopPair, Protocol};
use refpose::solve::agreement::ranked;
use refpose::solve::estimate::{estimate, Backend, Estimate};
use refpose::solve::score::ScoreSetup;
use refpose::solve::share::{decode, encode, HelperScorer, Helpers, Losses};
use refpose::solve::summary::Summary;
use refpose::solve::target::LossTarget;
use refpose::solve::{QueryMask, SearchConfig};
use refpose::Error;
use std::cell::RefCell;
use std::collections::HashMap;

/// The sample under the product protocol (its depth, local and refinement stages all run) with the
/// default model's semantic maps.
fn semantic_sample() -> BopPair {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("www/models/efficientnet-lite0-dense.onnx");
    let ex = FeatureExtractor::from_file(&model, &ExtractorOptions::default()).expect("model");
    common::pair(&scene, 5, 1107, 79, Protocol::Product)
        .with_semantic(&ex)
        .expect("semantic maps")
}

/// The small configuration of the tab's kernel check: every stage, few poses.
fn small() -> SearchConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/e2e/small.json");
    SearchConfig::from_name_or_json(&std::fs::read_to_string(path).expect("small.json"))
        .expect("config")
        .for_inputs(Protocol::Product, QueryMask::Given)
}

/// Helpers in this process: each decodes its own copy of every setup, as a wasm instance would, and
/// scores a share when asked.
#[derive(Default)]
struct InProcess {
    count: usize,
    setups: RefCell<HashMap<u32, Vec<HelperScorer>>>,
    /// Poses each helper scored.
    scored: RefCell<Vec<usize>>,
    /// Refinement evaluations whose semantic group a helper computed.
    gradients: RefCell<usize>,
}

impl std::fmt::Debug for InProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} helpers in this process", self.count)
    }
}

impl InProcess {
    fn new(count: usize) -> Self {
        Self {
            count,
            scored: RefCell::new(vec![0; count]),
            ..Self::default()
        }
    }
}

impl Helpers for InProcess {
    fn count(&self) -> usize {
        self.count
    }

    fn open(&self, setup: &[u8]) -> Result<u32, Error> {
        let mut setups = self.setups.borrow_mut();
        let handle = setups.len() as u32 + 1;
        let scorers = (0..self.count)
            .map(|_| HelperScorer::new(setup))
            .collect::<Result<_, _>>()?;
        setups.insert(handle, scorers);
        Ok(handle)
    }

    fn score(&self, handle: u32, helper: usize, poses: Vec<f64>) -> Losses<'_> {
        let out = self.setups.borrow()[&handle][helper].losses(&poses);
        self.scored.borrow_mut()[helper] += poses.len() / 12;
        Box::pin(std::future::ready(out))
    }

    fn semantic_gradient(&self, handle: u32, helper: usize, pose: Vec<f64>) -> Losses<'_> {
        let out = self.setups.borrow()[&handle][helper].semantic_gradient(&pose);
        *self.gradients.borrow_mut() += 1;
        Box::pin(std::future::ready(out))
    }

    fn close(&self, handle: u32) {
        self.setups.borrow_mut().remove(&handle);
    }
}

/// What must not depend on the workers: every hypothesis and the refined pose with their losses.
fn outcome(e: &Estimate) -> String {
    let top: Vec<_> = e
        .search
        .top
        .iter()
        .map(|h| (h.rotation, h.translation, h.loss))
        .collect();
    let refined = e
        .refined
        .as_ref()
        .map(|r| (r.pose, r.loss, r.history.len()));
    format!("{top:?} {refined:?}")
}

#[test]
fn a_setup_survives_its_bytes_and_broken_bytes_are_refused() {
    let pair = semantic_sample();
    let cfg = small();
    let target = LossTarget::of_pair(&pair);
    let setup = ScoreSetup::of_pair(&pair, &target, &cfg);
    let bytes = encode(&setup);
    let back = decode(&bytes).expect("decodes");
    assert_eq!(back.mesh, pair.mesh);
    assert_eq!(back.k, setup.k);
    assert_eq!(back.target, target);
    assert!(back.target.sem.is_some());
    assert_eq!(back.config, cfg);
    // Every truncation, a byte more and another format are refused, none panics.
    for cut in (0..bytes.len()).step_by(4099).chain([bytes.len() - 1]) {
        let e = decode(&bytes[..cut]).expect_err("truncated");
        assert!(e.to_string().contains("scoring setup"), "{e}");
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(decode(&longer).is_err());
    let mut other = bytes.clone();
    other[7] = b'9';
    let e = decode(&other).expect_err("another version");
    assert!(e.to_string().contains("another version"), "{e}");
}

#[test]
fn the_estimate_does_not_depend_on_how_many_workers_score_it() {
    let pair = semantic_sample();
    let cfg = small();
    let alone = pollster::block_on(estimate(Backend::Cpu, &pair, &cfg)).expect("one worker");
    assert!(alone.refined.is_some());
    for count in [1, 2, 3] {
        let helpers = InProcess::new(count);
        let shared = pollster::block_on(estimate(Backend::CpuShared(&helpers), &pair, &cfg))
            .expect("shared");
        assert_eq!(outcome(&shared), outcome(&alone), "{count} helpers");
        // Every helper took its share of every stage, and each setup was given back.
        let scored = helpers.scored.borrow();
        assert!(
            scored.iter().all(|&n| n > 0),
            "{count} helpers scored {scored:?}"
        );
        let evaluations = shared.refined.as_ref().map_or(0, |r| r.history.len());
        assert_eq!(
            *helpers.gradients.borrow(),
            evaluations,
            "semantic groups on a helper"
        );
        assert!(helpers.setups.borrow().is_empty(), "setups left open");
        println!("{count} helpers besides this thread scored {scored:?} poses");
    }
}

#[test]
fn every_hypothesis_says_how_its_colours_and_parts_agree() {
    let pair = semantic_sample();
    let cfg = small();
    let est = pollster::block_on(estimate(Backend::Cpu, &pair, &cfg)).expect("estimate");
    let summary = Summary::new(&pair, &est, &cfg, "cpu".into(), None).expect("summary");
    let loss_of = |a: &refpose::solve::agreement::Agreement| {
        let sem = a.semantic.expect("the semantic maps are on");
        assert!(
            (0.0..=1.0).contains(&a.rgb) && (0.0..=1.0).contains(&sem),
            "{a:?}"
        );
        cfg.w_rgb * (1.0 - a.rgb) + cfg.w_sem * (1.0 - sem)
    };
    // The search's losses are these terms, computed the same way.
    for (i, h) in std::iter::once(&summary.init)
        .chain(&summary.top_k)
        .enumerate()
    {
        let terms = loss_of(&h.agreement);
        assert!(
            (terms - h.loss).abs() < 1e-6,
            "hypothesis {i}: {terms} vs {}",
            h.loss
        );
    }
    // Ranked by the loss's own weights the hypotheses keep their order; by the colours alone, they go
    // in the order of their RGB agreement.
    let with_sem = |w| SearchConfig {
        pick_w_sem: Some(w),
        ..cfg.clone()
    };
    let again = ranked(&pair, &with_sem(cfg.w_sem), est.search.clone()).expect("ranked");
    assert_eq!(again.top, est.search.top);
    let by_colour = ranked(&pair, &with_sem(0.0), est.search.clone()).expect("ranked");
    let rgb: Vec<f32> = by_colour
        .top
        .iter()
        .map(|h| {
            let i = est
                .search
                .top
                .iter()
                .position(|t| t == h)
                .expect("same hypotheses");
            summary.top_k[i].agreement.rgb
        })
        .collect();
    assert!(rgb.windows(2).all(|w| w[0] >= w[1]), "{rgb:?}");
    assert_eq!(by_colour.best, by_colour.top[0]);
    // The refined loss comes from the f64 twin of the gradient; the agreement from the f32 scorer.
    let terms = loss_of(&summary.agreement);
    assert!(
        (terms - summary.loss).abs() < 1e-5,
        "final {terms} vs {}",
        summary.loss
    );
    println!(
        "final {:?}; hypotheses {:?}",
        summary.agreement,
        summary
            .top_k
            .iter()
            .map(|h| h.agreement)
            .collect::<Vec<_>>()
    );
}
