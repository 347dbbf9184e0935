//! Semantic maps: tract against onnxruntime on the bundled model, the ViT path and a single-map CNN on tiny
//! made-up exports, the layers, the statistics maps, PCA properties, reference/query agreement on real LM-O
//! pairs, and the error messages.

mod common;

use glam::DVec3;
use refpose::capture::bop::BopScene;
use refpose::capture::Mask;
use refpose::crop::Rgb;
use refpose::features::{
    Background, CropFeatures, ExtractorOptions, FeatureExtractor, FeaturesError, Layers, ModelKind,
    Normalization, Pca, SemanticMaps, DEFAULT_FIRST_COMPONENT, LAST_FIRST_COMPONENT,
};
use refpose::geometry::rotation::SplitMix64;
use refpose::protocol::BopPair;
use serde_json::Value;
use std::path::PathBuf;

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn default_model(size: Option<u32>) -> FeatureExtractor {
    default_model_with(size, None)
}

/// The default model with the maps `layers` (e.g. "f16,f32"; None: its recipe).
fn default_model_with(size: Option<u32>, layers: Option<&str>) -> FeatureExtractor {
    let opts = ExtractorOptions {
        input_size: size,
        layers: layers.map(|l| l.parse().unwrap_or_else(|e| panic!("{e}"))),
        ..ExtractorOptions::default()
    };
    FeatureExtractor::from_file(&repo("www/models/efficientnet-lite0-dense.onnx"), &opts)
        .unwrap_or_else(|e| panic!("{e}"))
}

fn json(path: &str) -> Value {
    let text = std::fs::read_to_string(repo(path)).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

fn index(v: &Value) -> Vec<usize> {
    v.as_array()
        .expect("an index")
        .iter()
        .map(|i| i.as_u64().expect("an integer") as usize)
        .collect()
}

/// The test image of `tests/models/make_tiny_vit.py`: channel c of pixel (x, y) is
/// ((7x + 13y + 29c) mod 37) / 36.
fn pattern(side: u32) -> Rgb {
    let mut img = Rgb::new(side, side);
    for y in 0..side {
        for x in 0..side {
            let v = |c: u32| ((7 * x + 13 * y + 29 * c) % 37) as f32 / 36.0;
            img.set(x, y, [v(0), v(1), v(2)]);
        }
    }
    img
}

/// Relative-plus-absolute closeness; returns the error in units of the tolerance.
fn misfit(got: f64, want: f64, abs: f64, rel: f64) -> f64 {
    (got - want).abs() / (abs + rel * want.abs())
}

#[test]
fn default_model_matches_onnxruntime() {
    let reference = json("tests/models/efficientnet_reference.json");
    let side = reference["side"].as_u64().expect("side") as u32;
    // The reference holds both coarse maps and their grid (f16 then f32, as onnxruntime gave them).
    let ex = default_model_with(Some(side), Some("f16,f32"));
    assert_eq!(ex.kind(), ModelKind::Cnn);
    assert_eq!(ex.normalization(), Normalization::NONE);
    let img = pattern(side);
    let raw = ex.raw_outputs(&img).unwrap_or_else(|e| panic!("{e}"));
    let mut worst: f64 = 0.0;
    for out in &raw {
        let want = &reference[out.name.as_str()];
        assert_eq!(out.shape, index(&want["shape"]), "{}", out.name);
        let (h, w) = (out.shape[2], out.shape[3]);
        for e in want["entries"].as_array().expect("entries") {
            let i = index(&e["index"]);
            let got = out.data[(i[0] * h + i[1]) * w + i[2]] as f64;
            worst = worst.max(misfit(got, f(&e["value"]), 1e-4, 1e-3));
        }
        let sum: f64 = out.data.iter().map(|&v| v as f64).sum();
        let abs_sum: f64 = out.data.iter().map(|&v| v.abs() as f64).sum();
        let abs_want = f(&want["abs_sum"]);
        // The sum cancels: judge its error against the sum of magnitudes.
        worst = worst.max((sum - f(&want["sum"])).abs() / (1e-4 * abs_want));
        worst = worst.max(misfit(abs_sum, abs_want, 0.0, 1e-4));
    }
    let grid = ex.extract(&img).unwrap_or_else(|e| panic!("{e}"));
    let want = &reference["grid"];
    assert_eq!(
        vec![grid.c, grid.h, grid.w],
        index(&want["shape"]),
        "grid [C, H, W]"
    );
    for e in want["entries"].as_array().expect("entries") {
        let i = index(&e["index"]);
        let got = grid.cell(i[1] * grid.w + i[2])[i[0]] as f64;
        worst = worst.max(misfit(got, f(&e["value"]), 1e-5, 1e-3));
    }
    println!("tract vs onnxruntime: worst error {worst:.3} of the tolerance");
    assert!(worst <= 1.0, "worst error {worst} tolerances");
}

#[test]
fn layers_pick_the_strided_maps_finest_first() {
    let side = 64;
    let layers = |text: &str| text.parse::<Layers>().unwrap_or_else(|e| panic!("{e}"));
    let load = |l: &str| default_model_with(Some(side), Some(l));
    let img = pattern(side);
    let all = load("f32,f8,f16");
    assert_eq!(all.output_names(), ["f8", "f16", "f32"]);
    assert_eq!(all.grid_side(), 8);
    let grid = all.extract(&img).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((grid.h, grid.w, grid.c), (8, 8, 40 + 112 + 320));
    // The finest map's cells come first, L2-normalised, as the f8 output is.
    let f8 = &load("f8")
        .raw_outputs(&img)
        .unwrap_or_else(|e| panic!("{e}"))[0];
    assert_eq!(f8.shape, [1, 40, 8, 8]);
    let cell = 9;
    let raw: Vec<f32> = (0..40).map(|c| f8.data[c * 64 + cell]).collect();
    let norm = raw.iter().map(|v| v * v).sum::<f32>().sqrt();
    for (c, v) in raw.iter().enumerate() {
        assert!((grid.cell(cell)[c] - v / norm).abs() < 1e-5, "channel {c}");
    }
    // Without layers the default model keeps its recipe, f16 alone.
    assert_eq!(default_model(Some(side)).output_names(), ["f16"]);
    assert_eq!(layers("f16"), Layers::DEFAULT);
    let message = "f4".parse::<Layers>().expect_err("no f4").to_string();
    assert!(message.contains("use f8, f16 and f32"), "{message}");
}

#[test]
fn a_cnn_with_one_strided_map_uses_it() {
    // As XFeat's dense descriptors are exported: f8 alone (tests/models/make_tiny_cnn.py).
    let want = json("tests/models/tiny_cnn_f8_expected.json");
    let side = want["side"].as_u64().expect("side") as u32;
    let ex = FeatureExtractor::from_file(
        &repo("tests/models/tiny_cnn_f8.onnx"),
        &ExtractorOptions {
            input_size: Some(side),
            ..ExtractorOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(ex.kind(), ModelKind::Cnn);
    assert_eq!(ex.output_names(), ["f8"]);
    let grid = ex.extract(&pattern(side)).unwrap_or_else(|e| panic!("{e}"));
    let n = want["grid"].as_u64().expect("grid") as usize;
    assert_eq!((grid.h, grid.w, grid.c), (n, n, 8));
    for cell in want["cells"].as_array().expect("cells") {
        let at = |key: &str| cell[key].as_u64().expect("cell position") as usize;
        let i = at("row") * n + at("column");
        for (c, v) in cell["values"]
            .as_array()
            .expect("values")
            .iter()
            .enumerate()
        {
            assert!(
                (grid.cell(i)[c] as f64 - f(v)).abs() < 1e-5,
                "cell {i} channel {c}"
            );
        }
    }
    // Asking for a map the model lacks is refused with what it has.
    let missing = FeatureExtractor::from_file(
        &repo("tests/models/tiny_cnn_f8.onnx"),
        &ExtractorOptions {
            input_size: Some(side),
            layers: Some(Layers::DEFAULT),
            ..ExtractorOptions::default()
        },
    );
    let message = missing.expect_err("no f16").to_string();
    assert!(
        message.contains("the layers asked for are f16"),
        "{message}"
    );
}

#[test]
fn the_extractor_sees_the_masked_crop_or_the_crop_as_photographed() {
    let crop = common::sample_pair().reference.crop1.clone();
    assert!(
        crop.rgb != crop.context,
        "the sample's reference has surroundings"
    );
    let grid_of = |background| {
        let ex = FeatureExtractor::from_file(
            &repo("www/models/efficientnet-lite0-dense.onnx"),
            &ExtractorOptions {
                input_size: Some(64),
                background,
                ..ExtractorOptions::default()
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let features =
            CropFeatures::extract(&ex, &crop, "reference").unwrap_or_else(|e| panic!("{e}"));
        (ex, features.grid)
    };
    let (black, masked) = grid_of(Background::Black);
    let (kept, photographed) = grid_of(Background::Kept);
    assert_eq!(masked, black.extract(&crop.rgb).expect("masked"));
    assert_eq!(photographed, kept.extract(&crop.context).expect("context"));
    assert!(masked != photographed);
}

#[test]
fn statistics_maps_need_no_model() {
    let ex = FeatureExtractor::statistics(&ExtractorOptions {
        input_size: Some(64),
        ..ExtractorOptions::default()
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(ex.kind(), ModelKind::Statistics);
    assert!(ex.output_names().is_empty());
    // Asked of the loader (as the CLI's --kind statistics is), they read no model file.
    let loaded = FeatureExtractor::from_file(
        &repo("www/models/no-such-model.onnx"),
        &ExtractorOptions {
            kind: Some(ModelKind::Statistics),
            input_size: Some(64),
            ..ExtractorOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(loaded.kind(), ModelKind::Statistics);
    let grid = ex.extract(&pattern(64)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((grid.h, grid.w, grid.c), (8, 8, 33));
    assert_eq!(ex.grid_side(), 8);
    // Appended to a model's features: the model's part and the statistics' part are each unit length.
    let both = FeatureExtractor::from_file(
        &repo("www/models/efficientnet-lite0-dense.onnx"),
        &ExtractorOptions {
            input_size: Some(128),
            with_statistics: true,
            ..ExtractorOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let grid = both
        .extract(&pattern(128))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((grid.h, grid.w, grid.c), (8, 8, 112 + 33));
    for i in 0..grid.h * grid.w {
        let (model, statistics) = grid.cell(i).split_at(112);
        for part in [model, statistics] {
            let norm = part.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((norm - 1.0).abs() < 1e-4, "cell {i}: {norm}");
        }
    }
    let odd = FeatureExtractor::statistics(&ExtractorOptions {
        input_size: Some(100),
        ..ExtractorOptions::default()
    });
    assert!(matches!(odd, Err(FeaturesError::Input(_))));
}

fn tiny_vit(opts: &ExtractorOptions) -> Result<FeatureExtractor, FeaturesError> {
    FeatureExtractor::from_file(&repo("tests/models/tiny_vit.onnx"), opts)
}

#[test]
fn tiny_vit_runs_through_the_same_interface() {
    let want = json("tests/models/tiny_vit_expected.json");
    let side = want["side"].as_u64().expect("side") as u32;
    let grid_side = want["grid"].as_u64().expect("grid") as usize;
    let channels = want["channels"].as_u64().expect("channels") as usize;
    for kind in [None, Some(ModelKind::Vit)] {
        let ex = tiny_vit(&ExtractorOptions {
            kind,
            ..ExtractorOptions::default()
        })
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(ex.kind(), ModelKind::Vit);
        assert_eq!(
            ex.input_size(),
            side,
            "the model's fixed input size is used"
        );
        assert_eq!(ex.normalization(), Normalization::PAPER);
        let raw = ex
            .raw_outputs(&pattern(side))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(raw[0].shape, vec![1, 1 + grid_side * grid_side, channels]);
        let g = ex.extract(&pattern(side)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((g.h, g.w, g.c), (grid_side, grid_side, channels));
        // The CLS token (0) is dropped: cell i is token i + 1.
        let cls: Vec<f64> = want["cls"].as_array().expect("cls").iter().map(f).collect();
        for (k, &v) in cls.iter().enumerate() {
            assert!((raw[0].data[k] as f64 - v).abs() < 1e-4, "CLS entry {k}");
            assert!((g.cell(0)[k] as f64 - v).abs() > 0.1, "cell 0 is not CLS");
        }
        for e in want["entries"].as_array().expect("entries") {
            let token = e["token"].as_u64().expect("token") as usize;
            let ch = e["channel"].as_u64().expect("channel") as usize;
            let got = g.cell(token - 1)[ch] as f64;
            assert!(
                misfit(got, f(&e["value"]), 1e-4, 1e-4) <= 1.0,
                "token {token} channel {ch}: {got} vs {}",
                e["value"]
            );
        }
        let sum: f64 = g.data.iter().map(|&v| v as f64).sum();
        assert!(misfit(sum, f(&want["patch_token_sum"]), 1e-3, 1e-4) <= 1.0);
    }
    // A CNN override finds no f16/f32; a working size other than the fixed one is refused.
    let cnn = tiny_vit(&ExtractorOptions {
        kind: Some(ModelKind::Cnn),
        ..ExtractorOptions::default()
    });
    assert!(matches!(cnn, Err(FeaturesError::UnsupportedOutputs { .. })));
    let resized = tiny_vit(&ExtractorOptions {
        input_size: Some(56),
        ..ExtractorOptions::default()
    });
    let message = resized.expect_err("fixed input").to_string();
    assert!(message.contains("fixed at 42x42"), "{message}");
}

/// Pearson correlation.
fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// Per channel: (correlation of corresponding values, correlation with the query values shuffled), over
/// the mesh vertices whose GT projection lands inside the query's crop-2 mask.
fn correspondence(pair: &BopPair, ex: &FeatureExtractor) -> ([f64; 3], [f64; 3], usize) {
    let maps = SemanticMaps::compute(ex, &pair.reference.crop1, &pair.query)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut mesh = pair.mesh.clone();
    mesh.set_semantic(&maps.reference);
    let k = pair.query.crop2.k;
    let mask = &pair.query.crop2.mask;
    let (mut refs, mut queries) = (Vec::new(), Vec::new());
    for (p, a) in mesh.positions.iter().zip(&mesh.attributes) {
        let uv = k.project(pair.query_gt.apply(DVec3::from(p.map(f64::from))));
        let (u, v) = (uv.x.round(), uv.y.round());
        if u < 0.0 || v < 0.0 || u >= mask.width as f64 || v >= mask.height as f64 {
            continue;
        }
        if mask.get(u as u32, v as u32) {
            refs.push([a[3], a[4], a[5]].map(f64::from));
            queries.push(maps.query.get(u as u32, v as u32).map(f64::from));
        }
    }
    let mut shuffled = queries.clone();
    let mut rng = SplitMix64::new(5);
    for i in (1..shuffled.len()).rev() {
        shuffled.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    let channel = |v: &[[f64; 3]], c: usize| v.iter().map(|x| x[c]).collect::<Vec<_>>();
    let corr =
        |q: &[[f64; 3]]| std::array::from_fn(|c| pearson(&channel(&refs, c), &channel(q, c)));
    (corr(&queries), corr(&shuffled), refs.len())
}

#[test]
fn reference_and_query_maps_agree_on_corresponding_pixels() {
    let mut pairs = vec![("sample can 1107->79".to_string(), common::sample_pair())];
    if let Some(lmo) = common::shared_lmo() {
        let scene = BopScene::open(&lmo, 2).unwrap_or_else(|e| panic!("{e}"));
        let listed = json("../shared/data/lmo-scene2/lmo/paper_pairs.json");
        for obj in ["1", "5", "10", "11", "12"] {
            for p in listed["pairs"][obj]
                .as_array()
                .expect("pairs")
                .iter()
                .take(2)
            {
                let (r, q) = (
                    p["ref"].as_u64().expect("ref"),
                    p["query"].as_u64().expect("q"),
                );
                let id = obj.parse().expect("object id");
                let pair = common::paper_pair(&scene, id, r as u32, q as u32);
                pairs.push((
                    format!("LM-O obj {obj} {r}->{q} ({:.0} deg)", f(&p["angle"])),
                    pair,
                ));
            }
        }
    }
    // Measured with f16 + f32 (2026-12-13, 20 LM-O pairs, the first 4 per object): the mean over channels
    // of the corresponding correlation is 0.63 (224) / 0.64 (448) on average, from -0.04 (holepuncher
    // 925->1199, 65 deg apart) to 0.98; shuffled it stays within +-0.06. With f16 alone, the default since
    // session 18 (finer maps that search better but correspond less across large turns), the first 2 pairs
    // per object tested here range from 0.04 (ape 904->649, 63 deg, at 448) to 0.96, 0.60 on average.
    let mut means = Vec::new();
    for size in [224, 448] {
        let ex = default_model(Some(size));
        for (name, pair) in &pairs {
            let (corr, shuffled, n) = correspondence(pair, &ex);
            let mean = |v: [f64; 3]| v.iter().sum::<f64>() / 3.0;
            println!(
                "size {size}, {name}: {n} vertices; corresponding r = {corr:.3?} (mean {:.3}), shuffled r = \
                 {shuffled:.3?}",
                mean(corr)
            );
            assert!(n > 1000, "{name}: only {n} correspondences");
            assert!(
                mean(corr) > mean(shuffled) + 0.03,
                "{name} at {size}: {corr:.3?} vs shuffled {shuffled:.3?}"
            );
            assert!(
                shuffled.iter().all(|r| r.abs() < 0.1),
                "{name}: {shuffled:?}"
            );
            means.push(mean(corr));
        }
    }
    let average = means.iter().sum::<f64>() / means.len() as f64;
    println!("average corresponding r over pairs and sizes: {average:.3}");
    assert!(average > 0.55, "average corresponding r {average:.3}");
}

/// The sample pair and its reference crop's features under the default model.
fn sample_reference_features() -> (refpose::protocol::BopPair, CropFeatures) {
    let pair = common::sample_pair();
    let r = CropFeatures::extract(&default_model(None), &pair.reference.crop1, "reference")
        .unwrap_or_else(|e| panic!("{e}"));
    (pair, r)
}

/// With the reference's ranges a cell has the same map value whatever else the image shows: the
/// reference's own cells seen through half its mask keep their values, where normalising over that
/// half's own range stretches them.
#[test]
fn over_the_reference_s_ranges_a_cell_keeps_its_colour() {
    let (pair, r) = sample_reference_features();
    let crop = &pair.reference.crop1;
    let pca = Pca::fit(&r.grid, &r.foreground, DEFAULT_FIRST_COMPONENT);
    let ranges = pca.ranges(&r.grid, &r.foreground);
    let whole = pca.map_cells(&r.grid, &r.foreground);
    assert_eq!(
        pca.map_cells_over(&r.grid, &r.foreground, &ranges),
        whole,
        "over its own ranges, the same map"
    );
    let mut half = crop.mask.clone();
    for y in 0..half.height {
        for x in half.width / 2..half.width {
            half.set(x, y, false);
        }
    }
    let part = r.grid.foreground(&half, "half").expect("half a mask");
    let over = pca.map_cells_over(&r.grid, &part, &ranges);
    let own = pca.map_cells(&r.grid, &part);
    let mut stretched = 0;
    for i in part.indices() {
        assert_eq!(over.cell(i), whole.cell(i), "cell {i}");
        stretched += usize::from(own.cell(i) != whole.cell(i));
    }
    assert!(
        stretched > 0,
        "half the object has other ranges than the whole"
    );
}

/// The maps may take components past the largest: fitted from the k-th, the second and third are the
/// fits from the (k+1)-th and (k+2)-th, so those from the 4th are the 4th to 6th, orthogonal to the 3
/// largest and of no more variance; a first component the PCA does not fit is refused with its range.
#[test]
fn the_maps_components_can_start_past_the_largest() {
    let (_, r) = sample_reference_features();
    let fits: Vec<Pca> = (1..=4)
        .map(|first| Pca::fit(&r.grid, &r.foreground, first))
        .collect();
    let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x * y) as f64).sum::<f64>();
    for (k, pair) in fits.windows(2).enumerate() {
        for c in 1..3 {
            let same = dot(&pair[0].components[c], &pair[1].components[c - 1]);
            assert!(
                (same - 1.0).abs() < 1e-4,
                "component {} from {} and from {}: dot {same}",
                k + c + 1,
                k + 1,
                k + 2
            );
        }
    }
    let (largest, past) = (&fits[0], &fits[3]);
    for a in &largest.components {
        for b in &past.components {
            assert!(dot(a, b).abs() < 1e-4, "orthogonal: {}", dot(a, b));
        }
    }
    assert!(past.variances[0] <= largest.variances[2]);
    for first in [0, LAST_FIRST_COMPONENT + 1] {
        let opts = ExtractorOptions {
            first_component: first,
            ..ExtractorOptions::default()
        };
        let model = repo("www/models/efficientnet-lite0-dense.onnx");
        for e in [
            FeatureExtractor::statistics(&opts).expect_err("refused without a model"),
            FeatureExtractor::from_file(&model, &opts).expect_err("refused with a model"),
        ] {
            assert!(matches!(e, FeaturesError::FirstComponent(f) if f == first));
            assert!(
                e.to_string()
                    .contains(&format!("1 to {LAST_FIRST_COMPONENT}")),
                "{e}"
            );
        }
    }
}

#[test]
fn pca_is_deterministic_orthonormal_and_normalised() {
    let (pair, r) = sample_reference_features();
    let crop = &pair.reference.crop1;
    let start = std::time::Instant::now();
    let pca = Pca::fit(&r.grid, &r.foreground, DEFAULT_FIRST_COMPONENT);
    println!(
        "PCA fit: {:.1} ms on {} cells x {} channels (test profile)",
        start.elapsed().as_secs_f64() * 1e3,
        r.foreground.indices().count(),
        r.grid.c
    );
    assert_eq!(
        pca,
        Pca::fit(&r.grid, &r.foreground, DEFAULT_FIRST_COMPONENT),
        "deterministic"
    );
    let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x * y) as f64).sum::<f64>();
    for (i, a) in pca.components.iter().enumerate() {
        for (j, b) in pca.components.iter().enumerate() {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((dot(a, b) - want).abs() < 1e-5, "components {i}, {j}");
        }
        let largest = a
            .iter()
            .fold(0.0f32, |m, &x| if x.abs() > m.abs() { x } else { m });
        assert!(largest > 0.0, "component {i}: largest |entry| is positive");
    }
    assert!(pca.variances[0] >= pca.variances[1] && pca.variances[1] >= pca.variances[2]);
    // Each component is an eigenvector of the foreground covariance: |S v - lambda v| small.
    let rows: Vec<Vec<f64>> = r
        .foreground
        .indices()
        .map(|i| {
            r.grid
                .cell(i)
                .iter()
                .zip(&pca.mean)
                .map(|(v, m)| (v - m) as f64)
                .collect()
        })
        .collect();
    for (k, v) in pca.components.iter().enumerate() {
        let mut sv = vec![0.0; v.len()];
        for x in &rows {
            let p: f64 = x.iter().zip(v).map(|(a, &b)| a * b as f64).sum();
            sv.iter_mut()
                .zip(x)
                .for_each(|(o, a)| *o += p * a / (rows.len() - 1) as f64);
        }
        let lambda = pca.variances[k] as f64;
        let residual: f64 = sv
            .iter()
            .zip(v)
            .map(|(s, &b)| (s - lambda * b as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            residual < 1e-3 * lambda,
            "component {k}: residual {residual}, lambda {lambda}"
        );
    }
    // Normalised per channel over the foreground, background exactly 0, before and after upsampling.
    let cells = pca.map_cells(&r.grid, &r.foreground);
    for k in 0..3 {
        let fg: Vec<f32> = r.foreground.indices().map(|i| cells.cell(i)[k]).collect();
        let lo = fg.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = fg.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        assert!(
            lo == 0.0 && (hi - 1.0).abs() < 1e-6,
            "channel {k}: [{lo}, {hi}]"
        );
    }
    for (i, &f) in r.foreground.cells().iter().enumerate() {
        if !f {
            assert_eq!(cells.cell(i), &[0.0; 3][..]);
        }
    }
    let map = r.semantic_map(&pca, crop);
    assert_eq!((map.width, map.height), (crop.mask.width, crop.mask.height));
    for (p, &m) in map.data.iter().zip(&crop.mask.data) {
        if m {
            assert!(p.iter().all(|c| (0.0..=1.0).contains(c)), "{p:?}");
        } else {
            assert_eq!(*p, [0.0; 3]);
        }
    }
    // The query map, at the loss size, is black off the crop-2 mask and in [0, 1] on it.
    let maps = SemanticMaps::compute(&default_model(None), crop, &pair.query)
        .unwrap_or_else(|e| panic!("{e}"));
    let q = &pair.query.crop2;
    assert_eq!(
        (maps.query.width, maps.query.height),
        (q.mask.width, q.mask.height)
    );
    assert_eq!(maps.pca, pca);
    for (p, &m) in maps.query.data.iter().zip(&q.mask.data) {
        assert!(if m {
            p.iter().all(|c| (0.0..=1.0).contains(c))
        } else {
            *p == [0.0; 3]
        });
    }
}

#[test]
fn bad_models_and_tiny_masks_are_explained() {
    let garbage = FeatureExtractor::from_bytes(b"not an onnx model", &ExtractorOptions::default());
    assert!(
        matches!(garbage, Err(FeaturesError::Unreadable(_))),
        "{garbage:?}"
    );
    let bytes = std::fs::read(repo("www/models/efficientnet-lite0-dense.onnx")).expect("model");
    let truncated = FeatureExtractor::from_bytes(&bytes[..4096], &ExtractorOptions::default());
    let message = truncated.expect_err("truncated model").to_string();
    assert!(message.contains("not a readable ONNX model"), "{message}");
    let missing = FeatureExtractor::from_file(
        &repo("www/models/no-such-model.onnx"),
        &ExtractorOptions::default(),
    );
    assert!(matches!(missing, Err(FeaturesError::Io { .. })));
    let odd = FeatureExtractor::from_bytes(
        &bytes,
        &ExtractorOptions {
            input_size: Some(100),
            ..ExtractorOptions::default()
        },
    );
    let message = odd.expect_err("100 is no multiple of 32").to_string();
    assert!(message.contains("multiple of 32"), "{message}");

    // A one-pixel mask inside a cell covers one cell of the grid.
    let ex = default_model(Some(224));
    let pair = common::sample_pair();
    let mut crop = pair.reference.crop1.clone();
    let (w, h) = (crop.mask.width, crop.mask.height);
    crop.mask = Mask::new(w, h);
    crop.mask.set(1, 1, true);
    let Err(err) = CropFeatures::extract(&ex, &crop, "reference") else {
        panic!("a one-pixel mask gave features");
    };
    let message = err.to_string();
    println!("{message}");
    assert!(
        matches!(err, FeaturesError::TooFewCells { cells: 1, .. }),
        "{message}"
    );
    assert!(message.contains("at least 4"), "{message}");
    // A 3x3 object makes a 5x5 crop 1: fewer pixels than the 14x14 grid has cells.
    let mut frame = refpose::capture::Frame {
        rgb: image::RgbImage::new(64, 64),
        depth: None,
        k: pair.query.crop1.k,
        mask: Mask::new(64, 64),
        provenance: "tiny".into(),
    };
    for (x, y) in (30..33).flat_map(|x| (30..33).map(move |y| (x, y))) {
        frame.mask.set(x, y, true);
    }
    let crop = refpose::crop::paper_crops(&frame).expect("crops").crop1;
    let Err(err) = CropFeatures::extract(&ex, &crop, "query") else {
        panic!("a 3x3 object gave features");
    };
    let message = err.to_string();
    println!("{message}");
    assert!(
        matches!(
            err,
            FeaturesError::CropTooSmall {
                crop: (5, 5),
                grid: 14,
                ..
            }
        ),
        "{message}"
    );
    assert!(message.contains("8 pixels across is enough"), "{message}");
    let mut misaligned = pair.reference.crop1.clone();
    misaligned.mask = Mask::new(w + 1, h);
    let Err(err) = CropFeatures::extract(&ex, &misaligned, "query") else {
        panic!("a misaligned mask gave features");
    };
    assert!(matches!(err, FeaturesError::BadCrop(_)), "{err}");
}
