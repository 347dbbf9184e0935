//! Helpers shared by the native tests.
#![allow(dead_code)] // each test binary uses a different subset

use refpose::capture::bop::{BopScene, DepthDir};
use refpose::gpu::GpuContext;
use refpose::mesh::MeshOptions;
use refpose::protocol::{BopPair, Masks, Protocol};
use std::path::PathBuf;

/// The bundled sample (always present).
pub(crate) fn sample() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("www/sample")
}

/// A pair of a scene under `protocol`: rendered depth, the default mesh.
pub(crate) fn pair(
    scene: &BopScene,
    obj: u32,
    reference: u32,
    query: u32,
    protocol: Protocol,
) -> BopPair {
    BopPair::load(
        scene,
        reference,
        query,
        obj,
        DepthDir::DepthRender,
        &MeshOptions::default(),
        protocol,
        Masks::Gt.sources(),
        None,
    )
    .unwrap_or_else(|e| panic!("object {obj} {reference} -> {query} ({protocol:?}) loads: {e}"))
}

/// A pair of a scene under the paper protocol: rendered depth, the default mesh.
pub(crate) fn paper_pair(scene: &BopScene, obj: u32, reference: u32, query: u32) -> BopPair {
    pair(scene, obj, reference, query, Protocol::Paper)
}

/// The sample's pair: LM-O scene 2, object 5, reference 1107, query 79.
pub(crate) fn sample_pair() -> BopPair {
    let scene = BopScene::open(&sample(), 2).expect("bundled sample opens");
    paper_pair(&scene, 5, 1107, 79)
}

/// `../shared/data/lmo-scene2/lmo`, or None with a printed reason (the caller then skips).
pub(crate) fn shared_lmo() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/lmo-scene2/lmo");
    if p.join("test/000002/scene_gt.json").is_file() {
        Some(p)
    } else {
        eprintln!(
            "SKIP: {} is absent (real LM-O data lives in ../shared)",
            p.display()
        );
        None
    }
}

/// `../shared/oracles`, or None with a printed reason.
pub(crate) fn shared_oracles() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/oracles");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("SKIP: {} is absent", p.display());
        None
    }
}

/// A GPU context; panics with the adapter error (CI installs lavapipe, so no adapter is a failure).
pub(crate) fn gpu() -> GpuContext {
    std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    GpuContext::new_blocking().unwrap_or_else(|e| panic!("{e}"))
}

/// Where the refusals the tests check are recorded for the bad-input table (README.md, "Bad input"),
/// one file per case; `tests/all.sh` empties it before the tests and renders the table after them.
pub(crate) fn refusals_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bad-inputs")
}

/// Checks that a refused input's `message` (what the CLI prints after "Error:") says `expected`, and
/// records the case for the bad-input table: `input` says what is wrong with it, as a user would.
pub(crate) fn refused(input: &str, message: &str, expected: &str) {
    assert!(
        message.contains(expected),
        "{input}: the message does not say {expected:?}: {message}"
    );
    let dir = refusals_dir();
    std::fs::create_dir_all(&dir).expect("refusals folder");
    let slug: String = input
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let record = serde_json::json!({"where": "CLI", "input": input, "message": message});
    std::fs::write(dir.join(format!("{slug}.json")), record.to_string()).expect("record");
}
