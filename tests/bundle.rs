//! Reproduction bundles: a run written out and read back reruns to the identical result on the same
//! backend; an edited result or a changed input does not reproduce; malformed bundles are refused with
//! what is wrong.

mod common;

use refpose::bundle::{Bundle, RecordedResult, CROSS_BACKEND_DEG};
use refpose::capture::bop::BopScene;
use refpose::protocol::{BopPair, Pair, Protocol};
use refpose::solve::config::{Coarse, Sampler};
use refpose::solve::estimate::{estimate, Backend};
use refpose::solve::SearchConfig;
use std::io::{Cursor, Read, Write};

/// A small search (a few seconds in the dev profile): the bundle records whatever configuration ran.
fn small_config() -> SearchConfig {
    SearchConfig {
        name: "small".into(),
        sampler: Sampler::Uniform { count: 300 },
        coarse: Some(Coarse {
            halvings: 1,
            stride: 4,
            keep: 16,
        }),
        local: None,
        ..SearchConfig::fast()
    }
    .for_protocol(Protocol::Product)
}

fn run(pair: &Pair, cfg: &SearchConfig) -> RecordedResult {
    let est = pollster::block_on(estimate(Backend::Cpu, pair, cfg)).expect("estimates");
    RecordedResult::of(pair, &est)
}

fn sample() -> (BopPair, SearchConfig, Bundle) {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    let pair = common::pair(&scene, 5, 1107, 79, Protocol::Product);
    let cfg = small_config();
    let result = run(&pair, &cfg);
    let [r, q] = &pair.frames;
    let bundle = Bundle::new(
        r,
        q,
        pair.placement(),
        pair.mesh_options,
        &cfg,
        Backend::Cpu.name().as_str(),
        None,
        result,
    );
    (pair, cfg, bundle)
}

fn rerun(bundle: &Bundle) -> bool {
    let back = Bundle::from_zip(bundle.to_zip().expect("zips"), "run.refpose.zip").expect("reads");
    let pair = back.pair().expect("prepares");
    let new = run(&pair, &back.manifest.config);
    back.compare(&new, &Backend::Cpu.name()).reproduced
}

#[test]
fn a_bundle_reruns_to_the_identical_result_and_a_tampered_one_does_not() {
    let (pair, _, bundle) = sample();
    let back = Bundle::from_zip(bundle.to_zip().expect("zips"), "run.refpose.zip").expect("reads");
    assert_eq!(back.reference.rgb, pair.frames[0].rgb);
    assert_eq!(back.reference.depth, pair.frames[0].depth);
    assert_eq!(back.query.mask, pair.frames[1].mask);
    assert!(
        rerun(&bundle),
        "the same inputs and settings on the same backend"
    );

    let mut edited = bundle.clone();
    edited.manifest.result.loss *= 0.99;
    assert!(!rerun(&edited), "an edited result");
    let mut changed = bundle.clone();
    let mask = changed.query.mask.clone();
    for (x, y, p) in changed.query.rgb.enumerate_pixels_mut() {
        if mask.get(x, y) {
            p.0 = [255 - p.0[0], p.0[1], p.0[2]];
        }
    }
    assert!(!rerun(&changed), "a changed input");

    // Another backend is held to the stated bound, not to identity.
    let recorded = &bundle.manifest.result;
    let mut near = recorded.clone();
    near.loss *= 1.001;
    assert!(bundle.compare(&near, "another").reproduced);
    let turn = glam::DMat3::from_rotation_z((2.0 * CROSS_BACKEND_DEG).to_radians());
    let r = glam::DMat3::from_cols_array_2d(&recorded.relative_rotation).transpose();
    let mut far = recorded.clone();
    far.relative_rotation = refpose::geometry::rotation::rows(&(turn * r));
    assert!(!bundle.compare(&far, "another").reproduced);
}

/// The bundle's entries, one of them replaced (or removed with `None`).
fn with_entry(zip: &[u8], name: &str, data: Option<Vec<u8>>) -> Vec<u8> {
    let mut a = zip::ZipArchive::new(Cursor::new(zip.to_vec())).expect("zip");
    let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default();
    for i in 0..a.len() {
        let mut f = a.by_index(i).expect("entry");
        let entry = f.name().expect("name").into_owned();
        let mut bytes = Vec::new();
        f.read_to_end(&mut bytes).expect("read");
        let bytes = if entry == name {
            match &data {
                Some(d) => d.clone(),
                None => continue,
            }
        } else {
            bytes
        };
        w.start_file(entry, opts).expect("start");
        w.write_all(&bytes).expect("write");
    }
    w.finish().expect("finish").into_inner()
}

#[test]
fn malformed_bundles_are_refused_with_what_is_wrong() {
    let (_, _, bundle) = sample();
    let zip = bundle.to_zip().expect("zips");
    let refused = |bytes: Vec<u8>| {
        Bundle::from_zip(bytes, "bad.zip")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    common::refused(
        "a bundle cut short",
        &refused(zip[..zip.len() / 2].to_vec()),
        "not a readable ZIP",
    );
    common::refused(
        "a ZIP without a bundle manifest",
        &refused(with_entry(&zip, "refpose-bundle.json", None)),
        "not a refpose bundle",
    );
    let mut manifest = serde_json::to_value(&bundle.manifest).expect("json");
    manifest["format"] = 2.into();
    let e = refused(with_entry(
        &zip,
        "refpose-bundle.json",
        Some(manifest.to_string().into_bytes()),
    ));
    common::refused("a bundle of a later format", &e, "reads format 1");
    manifest["format"] = 1.into();
    manifest["config"] = "<script>alert(1)</script>".into();
    let e = refused(with_entry(
        &zip,
        "refpose-bundle.json",
        Some(manifest.to_string().into_bytes()),
    ));
    common::refused("a script in a bundle's field", &e, "not a bundle manifest");
    common::refused(
        "a bundle's depth of the wrong length",
        &refused(with_entry(&zip, "reference_depth.f32", Some(vec![0; 12]))),
        "float32 values",
    );
    let small = image::RgbImage::new(8, 8);
    let mut png = Cursor::new(Vec::new());
    image::DynamicImage::from(small)
        .write_to(&mut png, image::ImageFormat::Png)
        .expect("png");
    let e = refused(with_entry(&zip, "query_rgb.png", Some(png.into_inner())));
    common::refused(
        "a bundle whose query picture was replaced",
        &e,
        "the bundle was altered",
    );
}
