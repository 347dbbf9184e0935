//! Reproduction bundles: a run written out and read back reruns to the identical result on the same
//! backend; an edited result or a changed input does not reproduce; malformed bundles are refused with
//! what is wrong.

mod common;

use refpose::bundle::{Bundle, RecordedResult, CROSS_BACKEND_DEG};
use refpose::capture::bop::BopScene;
use refpose::features::{ExtractorOptions, FeatureExtractor};
use refpose::link::{LinkInputs, LinkState};
use refpose::protocol::{BopPair, Pair, Protocol};
use refpose::solve::config::{Coarse, Sampler};
use refpose::solve::estimate::{estimate, Backend};
use refpose::solve::{QueryMask, SearchConfig};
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
    .for_inputs(Protocol::Product, QueryMask::Given)
}

fn run(pair: &Pair, cfg: &SearchConfig) -> RecordedResult {
    let est = pollster::block_on(estimate(Backend::Cpu, pair, cfg)).expect("estimates");
    RecordedResult::of(pair, &est)
}

/// The bundled sample's pair, as the tests' bundles run it.
fn sample_pair() -> (BopPair, SearchConfig) {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    let pair = common::pair(&scene, 5, 1107, 79, Protocol::Product);
    (pair, small_config())
}

/// The bundle of a run of `pair`, its feature model named `model` where the pair has semantic maps.
fn bundle_of(pair: &BopPair, cfg: &SearchConfig, model: &str) -> Bundle {
    let result = run(pair, cfg);
    let [r, q] = &pair.frames;
    Bundle::new(
        r,
        q,
        pair.placement(),
        pair.mesh_options,
        cfg,
        Backend::Cpu.name().as_str(),
        pair.semantic
            .as_ref()
            .map(|m| (model.to_owned(), m.extractor)),
        result,
    )
}

fn sample() -> (BopPair, SearchConfig, Bundle) {
    let (pair, cfg) = sample_pair();
    let bundle = bundle_of(&pair, &cfg, "");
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

#[test]
fn a_bundle_records_how_its_feature_model_was_loaded_and_its_maps_come_out_again() {
    let (mut pair, cfg) = sample_pair();
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("www/models/efficientnet-lite0-dense.onnx");
    // Not the defaults (f16 at the model's own size): a rerun from the defaults would make other maps.
    let asked = ExtractorOptions {
        layers: Some("f8,f32".parse().expect("layers")),
        input_size: Some(320),
        ..ExtractorOptions::default()
    };
    pair.pair
        .add_semantic(&FeatureExtractor::from_file(&model, &asked).expect("loads"))
        .expect("maps");
    let bundle = bundle_of(&pair, &cfg, "efficientnet-lite0-dense.onnx");
    let maps = pair.semantic.as_ref().expect("maps");
    let back = Bundle::from_zip(bundle.to_zip().expect("zips"), "run.refpose.zip").expect("reads");
    let recorded = back
        .manifest
        .extractor
        .expect("the extractor's settings are recorded");
    assert_eq!(recorded, asked);
    let mut again = back.pair().expect("prepares");
    again
        .add_semantic(&FeatureExtractor::from_file(&model, &recorded).expect("loads"))
        .expect("maps");
    let maps_again = again.semantic.as_ref().expect("maps");
    assert_eq!(maps_again.reference.data, maps.reference.data);
    assert_eq!(maps_again.query.data, maps.query.data);
    let new = run(&again, &back.manifest.config);
    assert!(back.compare(&new, &Backend::Cpu.name()).reproduced);

    // A bundle written before the settings were recorded reads as the defaults'.
    let mut manifest: serde_json::Value =
        serde_json::to_value(&back.manifest).expect("manifest JSON");
    manifest
        .as_object_mut()
        .expect("an object")
        .remove("extractor");
    let old: refpose::bundle::Manifest = serde_json::from_value(manifest).expect("reads");
    assert_eq!(old.extractor, None);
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
    // The script comes first, so the error's column does not move with the length of the run's own
    // fields.
    let e = refused(with_entry(
        &zip,
        "refpose-bundle.json",
        Some(br#"{"config":"<script>alert(1)</script>","format":1}"#.to_vec()),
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

#[test]
fn a_bundle_that_asks_for_an_impossible_search_is_refused() {
    let (_, _, bundle) = sample();
    let zip = bundle.to_zip().expect("zips");
    let mut manifest = serde_json::to_value(&bundle.manifest).expect("json");
    manifest["config"]["sampler"]["count"] = 1_000_000_000.into();
    let e = Bundle::from_zip(
        with_entry(
            &zip,
            "refpose-bundle.json",
            Some(manifest.to_string().into_bytes()),
        ),
        "huge.refpose.zip",
    )
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    common::refused(
        "a bundle whose search asks for a billion rotations",
        &e,
        "sampler.count",
    );
}

/// A link's hash of `json` (a state as the page or a stranger writes it).
fn hash_of(json: &str) -> String {
    let mut z = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(json.as_bytes()).expect("deflate");
    let packed = z.finish().expect("deflate");
    // base64url by hand, as a stranger's tool would write it.
    let alphabet = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";
    let mut out = String::from("r1.");
    for c in packed.chunks(3) {
        let n = c.iter().fold(0u32, |n, &b| (n << 8) | u32::from(b)) << (8 * (3 - c.len()));
        for i in 0..=c.len() {
            out.push(char::from(alphabet[((n >> (18 - 6 * i)) & 63) as usize]));
        }
    }
    out
}

#[test]
fn refpose_link_names_the_published_bundle_and_bad_links_are_refused() {
    let (_, _, bundle) = sample();
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("link");
    std::fs::create_dir_all(&dir).expect("folder");
    let file = dir.join("run.refpose.zip");
    std::fs::write(&file, bundle.to_zip().expect("zips")).expect("writes");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_refpose"))
        .args([
            "link",
            file.to_str().expect("path"),
            "--url",
            "https://example.org/r/run.refpose.zip",
        ])
        .args(["--page", "https://refpose.example/app/"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let link = String::from_utf8(out.stdout).expect("utf-8");
    let (page, hash) = link.trim().split_once('#').expect("a hash");
    assert_eq!(page, "https://refpose.example/app/");
    let state = LinkState::decode(hash, "https://refpose.example").expect("reads");
    assert_eq!(state.expect, Some(bundle.expected()));
    let LinkInputs::Bundle { url, bytes } = &state.inputs else {
        panic!("a bundle link: {state:?}")
    };
    assert_eq!(url, "https://example.org/r/run.refpose.zip");
    assert_eq!(*bytes, std::fs::metadata(&file).expect("size").len());

    let refused = |hash: &str| {
        LinkState::decode(hash, "https://refpose.example")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    // Cut after whole groups of four base64url characters, so what is left decodes (to a deflate stream
    // cut short) wherever the state's own length puts the cut.
    let payload = hash.find('.').expect("#r1.") + 1;
    let cut = payload + (hash.len() - payload) * 2 / 3 / 4 * 4;
    common::refused("a link cut short", &refused(&hash[..cut]), "cut short");
    common::refused(
        "a link of a later version",
        &refused("r2.eJwDAAAAAAE"),
        "version 2 link",
    );
    common::refused(
        "a link longer than 16 KiB",
        &refused(&format!("r1.{}", "A".repeat(20_000))),
        "at most 16384",
    );
    let sample = |config: &str, extra: &str| {
        format!(
            r#"{{"device":"auto","inputs":{{"kind":"sample","config":{config},"semantic":true,"masks":{{"kind":"gt"}}}},"expect":null{extra}}}"#
        )
    };
    common::refused(
        "a link with a script in its config",
        &refused(&hash_of(&sample(r#""<script>alert(1)</script>""#, ""))),
        "is none of paper and fast",
    );
    common::refused(
        "a link with a field refpose does not know",
        &refused(&hash_of(&sample(r#""fast""#, r#","html":"<img src=x>""#))),
        "unknown field `html`",
    );
    let bundle_at = |url: &str| {
        format!(
            r#"{{"device":"auto","inputs":{{"kind":"bundle","url":"{url}","bytes":1000}},"expect":null}}"#
        )
    };
    common::refused(
        "a link to a bundle over plain http elsewhere",
        &refused(&hash_of(&bundle_at("http://example.org/run.refpose.zip"))),
        "neither https nor this page's own address",
    );
    common::refused(
        "a link to a bundle behind a user name (https://trusted@evil)",
        &refused(&hash_of(&bundle_at(
            "https://refpose.example@evil.example/run.refpose.zip",
        ))),
        "a user name",
    );
    let huge =
        hash_of(&bundle_at("https://example.org/run.refpose.zip").replace("1000", "999999999999"));
    common::refused(
        "a link to a bundle of a terabyte",
        &refused(&huge),
        "1 byte to 200 MB",
    );
}
