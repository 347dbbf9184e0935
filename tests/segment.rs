//! Masks from a user's box: synthetic scenes that must always pass, bad boxes and their messages, and
//! (when `../shared` holds LM-O scene 2) the IoU against BOP's visible masks with `bbox_visib` as the box,
//! for the reference path (rendered and sensor depth) and the query path (RGB only).
//!
//! The LM-O measurements take every eighth image of the scene (116 masks) in the test command;
//! `SEGMENT_IMAGES=4` every fourth (BENCHMARKS.md's figures), `SEGMENT_IMAGES=all` every image;
//! `SEGMENT_OPTIONS='{"margin": 1.0, ...}'` overrides settings (partial JSON of `SegmentOptions`).

mod common;

use refpose::capture::bop::{BopScene, DepthDir};
use refpose::capture::{DepthMap, Mask};
use refpose::clock::now_s;
use refpose::features::{ExtractorOptions, FeatureExtractor};
use refpose::geometry::rotation::SplitMix64;
use refpose::geometry::Intrinsics;
use refpose::segment::{
    segment_query, segment_reference, semantic, BoxPx, Hints, PriorOptions, SegmentOptions,
};
use serde_json::Value;

fn options() -> SegmentOptions {
    match std::env::var("SEGMENT_OPTIONS") {
        Ok(json) => serde_json::from_str(&json)
            .unwrap_or_else(|e| panic!("SEGMENT_OPTIONS is not SegmentOptions JSON: {e}")),
        Err(_) => SegmentOptions::default(),
    }
}

fn boxed(s: &str) -> BoxPx {
    s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
}

/// A table seen from above at an angle, with a raised object: RGB, depth, K and the object's true mask.
/// `same_colour` paints the object like the table, so only depth can tell it.
/// `scale` multiplies the 200x150 image's size (a phone photo at 20).
fn table_scene(same_colour: bool, scale: u32) -> (image::RgbImage, DepthMap, Intrinsics, Mask) {
    let (w, h) = (200 * scale, 150 * scale);
    let s = scale as f64;
    let k = Intrinsics {
        fx: 180.0 * s,
        fy: 180.0 * s,
        cx: 100.0 * s - 0.5,
        cy: 75.0 * s - 0.5,
        width: w,
        height: h,
    };
    // The plane n . p = -0.8 with n towards the camera, tilted 40 degrees.
    let n = glam::DVec3::new(0.0, -0.64f64.sqrt() * 0.8, -0.6).normalize();
    let mut rng = SplitMix64::new(1);
    let mut rgb = image::RgbImage::new(w, h);
    let mut depth = DepthMap::new(w, h);
    let mut truth = Mask::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let ray = k.back_project(x as f64, y as f64, 1.0);
            let z_table = -0.8 / n.dot(ray);
            // An ellipse of the image raised 6 cm towards the camera, with a flat top.
            let (ex, ey) = ((x as f64 / s - 110.0) / 30.0, (y as f64 / s - 80.0) / 22.0);
            let object = ex * ex + ey * ey < 1.0;
            let mut noise = || (rng.next_f64() - 0.5) * 24.0;
            let table = if (x / (10 * scale) + y / (10 * scale)).is_multiple_of(2) {
                [150.0, 120.0, 90.0]
            } else {
                [120.0, 100.0, 80.0]
            };
            let colour = if object && !same_colour {
                [40.0, 70.0, 190.0]
            } else {
                table
            };
            let noisy = colour.map(|c| (c + noise()).clamp(0.0, 255.0) as u8);
            rgb.put_pixel(x, y, image::Rgb(noisy));
            let z = if object {
                z_table - 0.06 / -n.dot(ray)
            } else {
                z_table
            };
            // Millimetre noise, and a few holes as a sensor has.
            let hole = rng.next_f64() < 0.03;
            depth.set(
                x,
                y,
                if hole {
                    0.0
                } else {
                    (z + (rng.next_f64() - 0.5) * 0.003) as f32
                },
            );
            truth.set(x, y, object);
        }
    }
    (rgb, depth, k, truth)
}

#[test]
fn the_reference_object_is_found_in_depth_even_in_the_tables_colour() {
    for (same_colour, refine) in [(false, false), (true, false), (false, true), (true, true)] {
        let o = SegmentOptions {
            refine_reference: refine,
            ..options()
        };
        let (rgb, depth, k, truth) = table_scene(same_colour, 1);
        let b = boxed("76,55,70,52");
        let seg = segment_reference(&rgb, &depth, &k, b, &Hints::none(), &o).expect("segments");
        let iou = seg.mask.iou(&truth);
        let plane = seg.plane.expect("the table is found");
        println!("same colour {same_colour}, refined {refine}: IoU {iou:.3}, plane {plane:?}");
        assert!(
            iou > 0.9,
            "same colour {same_colour}, refined {refine}: IoU {iou}"
        );
        assert!((plane.offset - 0.8).abs() < 0.01, "{plane:?}");
    }
}

#[test]
fn strokes_correct_the_reference() {
    let (rgb, depth, k, truth) = table_scene(false, 1);
    let o = options();
    // An exclude stroke over the right third of the object: it goes, the rest stays.
    let mut exclude = Mask::new(rgb.width(), rgb.height());
    for y in 0..rgb.height() {
        for x in 125..rgb.width() {
            exclude.set(x, y, true);
        }
    }
    let hints = Hints {
        exclude: Some(exclude.clone()),
        ..Hints::none()
    };
    let seg =
        segment_reference(&rgb, &depth, &k, boxed("76,55,70,52"), &hints, &o).expect("segments");
    let mut kept = truth.clone();
    for (t, &e) in kept.data.iter_mut().zip(&exclude.data) {
        *t &= !e;
    }
    let iou = seg.mask.iou(&kept);
    assert!(iou > 0.9, "IoU {iou} with the object left of the stroke");
}

#[test]
fn a_phone_sized_photo_is_segmented_on_the_small_grid() {
    let (rgb, depth, k, truth) = table_scene(false, 20);
    let (b, o) = (boxed("1520,1100,1400,1040"), options());
    let t = now_s();
    let seg = segment_reference(&rgb, &depth, &k, b, &Hints::none(), &o).expect("segments");
    let reference_s = now_s() - t;
    let t = now_s();
    let query = segment_query(&rgb, b, &Hints::none(), &o).expect("segments");
    let query_s = now_s() - t;
    let (ri, qi) = (seg.mask.iou(&truth), query.mask.iou(&truth));
    println!(
        "4000x3000: reference IoU {ri:.3} in {:.0} ms, query IoU {qi:.3} in {:.0} ms",
        reference_s * 1e3,
        query_s * 1e3
    );
    assert!(ri > 0.95 && qi > 0.95, "{ri} {qi}");
}

#[test]
fn the_query_object_is_cut_out_by_colour() {
    let (rgb, _, _, truth) = table_scene(false, 1);
    let o = options();
    let seg = segment_query(&rgb, boxed("76,55,70,52"), &Hints::none(), &o).expect("segments");
    let iou = seg.mask.iou(&truth);
    println!("query IoU {iou:.3}");
    assert!(iou > 0.9, "IoU {iou}");
    // A loose box works too.
    let seg = segment_query(&rgb, boxed("60,40,110,80"), &Hints::none(), &o).expect("segments");
    assert!(
        seg.mask.iou(&truth) > 0.85,
        "loose box: IoU {}",
        seg.mask.iou(&truth)
    );
    // An exclude stroke over the object's right half removes it; an include stroke can't be overridden.
    let mut exclude = Mask::new(rgb.width(), rgb.height());
    for y in 0..rgb.height() {
        for x in 110..rgb.width() {
            exclude.set(x, y, true);
        }
    }
    let hints = Hints {
        exclude: Some(exclude),
        ..Hints::none()
    };
    let seg = segment_query(&rgb, boxed("76,55,70,52"), &hints, &o).expect("segments");
    assert!(seg.mask.count() > 0);
    assert!((0..rgb.height()).all(|y| (110..rgb.width()).all(|x| !seg.mask.get(x, y))));
}

#[test]
fn a_reference_mask_of_another_size_is_refused_by_the_cli() {
    // `refpose segment --reference` learns the query's prior from the reference's mask: a mask of
    // another picture is refused before the model is loaded, with both sizes.
    let scene = common::sample().join("test/000002");
    let mask = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("mask-100x80.png");
    image::GrayImage::new(100, 80).save(&mask).expect("mask");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_refpose"))
        .arg("segment")
        .arg(scene.join("rgb/000079.png"))
        .args(["--box", "109,90,71,109", "--reference"])
        .arg(scene.join("rgb/001107.png"))
        .arg("--reference-mask")
        .arg(&mask)
        .arg("--out")
        .arg(std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("unused.png"))
        .output()
        .expect("refpose runs");
    assert!(!out.status.success(), "a mask of another size is accepted");
    let err = String::from_utf8_lossy(&out.stderr);
    // The table shows the message as the user reads it, the test's own paths as placeholders.
    let message = err
        .trim()
        .trim_start_matches("error: ")
        .replace(&mask.display().to_string(), "MASK")
        .replace(&scene.join("rgb/001107.png").display().to_string(), "REF");
    common::refused(
        "a reference mask of another size than its picture (refpose segment --reference)",
        &message,
        "is 100x80 but the reference REF is 288x288",
    );
}

#[test]
fn bad_boxes_and_missing_depth_get_messages_that_say_what_to_do() {
    let (rgb, depth, k, _) = table_scene(false, 1);
    let o = options();
    let err = |b: &str| match b.parse::<BoxPx>() {
        Err(e) => e.to_string(),
        Ok(b) => match segment_query(&rgb, b, &Hints::none(), &o) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("{b} accepted"),
        },
    };
    assert!(
        err("250,10,20,20").contains("outside the 200x150 image"),
        "{}",
        err("250,10,20,20")
    );
    assert!(err("190,10,20,20").contains("past the 200x150 image's edge"));
    assert!(err("50,50,3,30").contains("at least 8 pixels"));
    assert!(err("0,0,200,150").contains("covers 100%"));
    assert!(err("50,50,0,30").contains("must be positive"));
    assert!(err("50,50,-4,30").contains("must be positive"));
    assert!(err("50,50,ten,30").contains("not an integer"));
    assert!(err("50,50,30").contains("four integers"));
    let empty = DepthMap::new(rgb.width(), rgb.height());
    let e = segment_reference(&rgb, &empty, &k, boxed("76,55,70,52"), &Hints::none(), &o)
        .expect_err("no depth");
    assert!(e.to_string().contains("no valid depth"), "{e}");
    let small = DepthMap::new(10, 10);
    let e = segment_reference(&rgb, &small, &k, boxed("76,55,70,52"), &Hints::none(), &o)
        .expect_err("wrong size");
    assert!(
        e.to_string()
            .contains("bring the depth to the RGB resolution"),
        "{e}"
    );
    let hints = Hints {
        include: Some(Mask::new(5, 5)),
        ..Hints::none()
    };
    let e = segment_reference(&rgb, &depth, &k, boxed("76,55,70,52"), &hints, &o)
        .expect_err("wrong strokes");
    assert!(
        e.to_string().contains("draw them on the image itself"),
        "{e}"
    );
}

/// Every how many images of the scene the LM-O measurements take: `SEGMENT_IMAGES` (`all`, or a
/// number), by default every eighth.
fn image_step() -> usize {
    match std::env::var("SEGMENT_IMAGES").as_deref() {
        Ok("all") => 1,
        Ok(n) => n.parse().expect("SEGMENT_IMAGES is `all` or a number"),
        Err(_) => 8,
    }
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// One measured path: IoUs and seconds per segmentation.
#[derive(Default)]
struct Tally {
    iou: Vec<f64>,
    area_ratio: Vec<f64>,
    seconds: f64,
    failed: usize,
}

impl Tally {
    fn add(&mut self, r: Result<Mask, String>, truth: &Mask, seconds: f64, what: &str) {
        self.seconds += seconds;
        match r {
            Ok(m) => {
                self.iou.push(m.iou(truth));
                self.area_ratio
                    .push(m.count() as f64 / truth.count().max(1) as f64);
            }
            Err(e) => {
                println!("  {what}: {e}");
                self.failed += 1;
                self.iou.push(0.0);
            }
        }
    }

    fn report(&mut self, name: &str) -> (f64, f64) {
        let n = self.iou.len();
        let ms = self.seconds / n as f64 * 1e3;
        let (median, p10) = (quantile(&mut self.iou, 0.5), quantile(&mut self.iou, 0.1));
        let mean = self.iou.iter().sum::<f64>() / n as f64;
        let ratio = if self.area_ratio.is_empty() {
            0.0
        } else {
            quantile(&mut self.area_ratio, 0.5)
        };
        println!(
            "{name}: {n} masks, IoU median {median:.3}, p10 {p10:.3}, mean {mean:.3}, {} failed, {ms:.1} ms \
             each, median area / true area {ratio:.2}",
            self.failed
        );
        (median, p10)
    }
}

#[test]
fn lmo_masks_from_bbox_visib_match_the_visible_masks() {
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let o = options();
    println!("options: {}", serde_json::to_string(&o).unwrap_or_default());
    let scene = BopScene::open(&lmo, 2).expect("scene");
    let info_path = scene.dir().join("scene_gt_info.json");
    let info: Value =
        serde_json::from_slice(&std::fs::read(&info_path).expect("gt info")).expect("gt info JSON");
    let every = image_step();
    let ids: Vec<u32> = scene.image_ids().into_iter().step_by(every).collect();
    let verbose = std::env::var("SEGMENT_VERBOSE").is_ok();
    let only = std::env::var("SEGMENT_ONLY").unwrap_or_default();
    let (run_reference, run_query) = (only != "query", only != "reference");
    // The reference with and without the colour refinement, whichever the options do not choose.
    let other = SegmentOptions {
        refine_reference: !o.refine_reference,
        ..o
    };
    let other_name = if o.refine_reference {
        "without colour refinement"
    } else {
        "with colour refinement"
    };
    let (mut reference, mut query, mut sensor) =
        (Tally::default(), Tally::default(), Tally::default());
    let (mut alt_rendered, mut alt_sensor) = (Tally::default(), Tally::default());
    let mut whole_box = Tally::default();
    let mut skipped = 0;
    for &im in &ids {
        for obj in [1u32, 5, 10, 11, 12] {
            let Ok(f) = scene.frame(im, obj, Some(DepthDir::DepthRender)) else {
                continue;
            };
            let b = &info[im.to_string()][f.gt_index]["bbox_visib"];
            let b: Vec<i64> = (0..4).map(|i| b[i].as_i64().unwrap_or(-1)).collect();
            let Ok(bbox) = format!("{},{},{},{}", b[0], b[1], b[2], b[3]).parse::<BoxPx>() else {
                skipped += 1;
                continue;
            };
            let frame = &f.frame;
            if bbox.checked(frame.rgb.width(), frame.rgb.height()).is_err() {
                skipped += 1;
                continue;
            }
            let what = format!("image {im} object {obj} box {bbox}");
            let depth = frame.depth.as_ref().expect("rendered depth");
            if run_reference {
                let t = now_s();
                let r = segment_reference(&frame.rgb, depth, &frame.k, bbox, &Hints::none(), &o)
                    .map(|s| s.mask)
                    .map_err(|e| e.to_string());
                reference.add(r, &frame.mask, now_s() - t, &what);
                let t = now_s();
                let r =
                    segment_reference(&frame.rgb, depth, &frame.k, bbox, &Hints::none(), &other)
                        .map(|s| s.mask)
                        .map_err(|e| e.to_string());
                alt_rendered.add(r, &frame.mask, now_s() - t, &what);
            }
            let mut filled = Mask::new(frame.rgb.width(), frame.rgb.height());
            for y in bbox.y..bbox.y1() {
                for x in bbox.x..bbox.x1() {
                    filled.set(x, y, true);
                }
            }
            whole_box.add(Ok(filled), &frame.mask, 0.0, &what);
            if run_query {
                let t = now_s();
                let r = segment_query(&frame.rgb, bbox, &Hints::none(), &o)
                    .map(|s| s.mask)
                    .map_err(|e| e.to_string());
                query.add(r, &frame.mask, now_s() - t, &what);
            }
            if verbose {
                let last = |t: &Tally| t.iou.last().copied().unwrap_or(0.0);
                println!(
                    "  {what} visib {:.2}: reference {:.3} ({other_name} {:.3}), query {:.3}",
                    info[im.to_string()][f.gt_index]["visib_fract"]
                        .as_f64()
                        .unwrap_or(0.0),
                    last(&reference),
                    last(&alt_rendered),
                    last(&query)
                );
            }
            if im == 3 && run_reference {
                let s = scene
                    .frame(im, obj, Some(DepthDir::Depth))
                    .expect("sensor depth of image 3");
                let d = s.frame.depth.as_ref().expect("sensor depth");
                let t = now_s();
                let r = segment_reference(&frame.rgb, d, &frame.k, bbox, &Hints::none(), &o)
                    .map(|s| s.mask)
                    .map_err(|e| e.to_string());
                sensor.add(r, &frame.mask, now_s() - t, &what);
                let t = now_s();
                let r = segment_reference(&frame.rgb, d, &frame.k, bbox, &Hints::none(), &other)
                    .map(|s| s.mask)
                    .map_err(|e| e.to_string());
                alt_sensor.add(r, &frame.mask, now_s() - t, &what);
                if verbose {
                    let last = |t: &Tally| t.iou.last().copied().unwrap_or(0.0);
                    println!(
                        "  {what} sensor depth: reference {:.3} ({other_name} {:.3})",
                        last(&sensor),
                        last(&alt_sensor)
                    );
                }
            }
        }
    }
    println!(
        "{} images (every {every}), {skipped} instances skipped for boxes under 8 px",
        ids.len()
    );
    whole_box.report("the box itself");
    if !run_reference || !run_query {
        for (t, name) in [
            (&mut reference, "reference, rendered depth"),
            (
                &mut alt_rendered,
                &format!("reference, rendered depth, {other_name}"),
            ),
            (&mut sensor, "reference, sensor depth (image 3)"),
            (
                &mut alt_sensor,
                &format!("reference, sensor depth (image 3), {other_name}"),
            ),
            (&mut query, "query, RGB only"),
        ] {
            if !t.iou.is_empty() {
                t.report(name);
            }
        }
        return;
    }
    let (ref_median, ref_p10) = reference.report("reference, rendered depth");
    alt_rendered.report(&format!("reference, rendered depth, {other_name}"));
    let (q_median, q_p10) = query.report("query, RGB only");
    let (s_median, _) = sensor.report("reference, sensor depth (image 3)");
    alt_sensor.report(&format!("reference, sensor depth (image 3), {other_name}"));
    // Floors a little under what the defaults give (every eighth image: 0.997 / 0.931, 0.809 / 0.575,
    // sensor 0.823; every fourth image: 0.998 / 0.929, 0.799 / 0.562,
    // sensor 0.823): a change that loses more fails here.
    assert!(
        ref_median >= 0.95 && ref_p10 >= 0.85,
        "reference {ref_median} / {ref_p10}"
    );
    assert!(
        q_median >= 0.77 && q_p10 >= 0.5,
        "query {q_median} / {q_p10}"
    );
    assert!(s_median >= 0.75, "sensor {s_median}");
}

/// One setting of the semantic-prior measurement: the prior's options (None: colour alone) and the
/// segmentation's.
#[derive(serde::Deserialize)]
struct PriorSetting {
    #[serde(default)]
    name: String,
    #[serde(default)]
    prior: Option<PriorOptions>,
    #[serde(default)]
    segment: Option<SegmentOptions>,
}

/// An LM-O instance as the prior measurement keeps it: the picture, the GT visible mask, the box and
/// the reference mask segmented from depth inside that box.
struct Instance {
    im: u32,
    rgb: image::RgbImage,
    truth: Mask,
    bbox: BoxPx,
    reference_mask: Mask,
}

/// The query masks of LM-O scene 2 with a foreground prior from the semantic features of a reference:
/// each instance of an object is the query of the instance half the object's image list away (another
/// view), whose mask is segmented from its depth inside its `bbox_visib` (no GT but the boxes). Settings
/// from `SEGMENT_PRIOR_SWEEP` (a JSON list of `{"name", "prior": PriorOptions|null, "segment":
/// SegmentOptions}`; default: colour alone and the default prior), working size from
/// `SEGMENT_PRIOR_SIZE` (default the extractor's); the images as [`image_step`] says.
#[test]
fn lmo_query_masks_with_a_semantic_prior() {
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("www/models/efficientnet-lite0-dense.onnx");
    let size = std::env::var("SEGMENT_PRIOR_SIZE")
        .ok()
        .map(|s| s.parse::<u32>().expect("SEGMENT_PRIOR_SIZE is a number"));
    // The prior on f16 + f32, the features it was built and measured on. The product's prior takes the
    // semantic maps' extractor, f16 alone since session 18, which measured colour 0.809 / 0.575 / 0.774
    // against the prior 0.825 / 0.526 / 0.766 (every fourth image): a better median, a worse p10. Giving
    // the prior f16 + f32 again beside f16 maps is the open step (BENCHMARKS.md, session 18).
    let extractor = FeatureExtractor::from_file(
        &model,
        &ExtractorOptions {
            input_size: size,
            layers: Some("f16,f32".parse().expect("layers")),
            ..ExtractorOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let settings: Vec<PriorSetting> = match std::env::var("SEGMENT_PRIOR_SWEEP") {
        Ok(json) => serde_json::from_str(&json)
            .unwrap_or_else(|e| panic!("SEGMENT_PRIOR_SWEEP is not a list of settings: {e}")),
        Err(_) => vec![
            PriorSetting {
                name: "colour alone".into(),
                prior: None,
                segment: None,
            },
            PriorSetting {
                name: "semantic prior (defaults)".into(),
                prior: Some(PriorOptions::default()),
                segment: None,
            },
        ],
    };
    let scene = BopScene::open(&lmo, 2).expect("scene");
    let every = image_step();
    let ids: Vec<u32> = scene.image_ids().into_iter().step_by(every).collect();
    println!(
        "working size {}, {} images (every {every})",
        extractor.input_size(),
        ids.len()
    );
    let mut tallies: Vec<Tally> = settings.iter().map(|_| Tally::default()).collect();
    let mut per_object: Vec<Vec<(u32, f64)>> = settings.iter().map(|_| Vec::new()).collect();
    let (mut extract_s, mut extracted, mut prior_s, mut priors) = (0.0, 0usize, 0.0, 0usize);
    for obj in [1u32, 5, 10, 11, 12] {
        let mut instances = Vec::new();
        for &im in &ids {
            let Ok(f) = scene.frame(im, obj, Some(DepthDir::DepthRender)) else {
                continue;
            };
            let Ok([x, y, w, h]) = scene.visible_box(im, obj) else {
                continue;
            };
            let bbox = BoxPx {
                x: x.max(0.0) as u32,
                y: y.max(0.0) as u32,
                w: w.max(0.0) as u32,
                h: h.max(0.0) as u32,
            };
            let frame = f.frame;
            let Ok(bbox) = bbox.checked(frame.rgb.width(), frame.rgb.height()) else {
                continue;
            };
            let depth = frame.depth.as_ref().expect("rendered depth");
            let Ok(r) = segment_reference(
                &frame.rgb,
                depth,
                &frame.k,
                bbox,
                &Hints::none(),
                &SegmentOptions::default(),
            ) else {
                continue;
            };
            instances.push(Instance {
                im,
                rgb: frame.rgb,
                truth: frame.mask,
                bbox,
                reference_mask: r.mask,
            });
        }
        let n = instances.len();
        // Crops by (instance, as reference, margin), extracted once for every setting.
        let mut crops: std::collections::HashMap<(usize, bool, u64), semantic::SquareFeatures> =
            std::collections::HashMap::new();
        for (qi, q) in instances.iter().enumerate() {
            let ri = (qi + n / 2) % n;
            let r = &instances[ri];
            for (s, setting) in settings.iter().enumerate() {
                let o = setting.segment.unwrap_or_default();
                let mut hints = Hints::none();
                let mut seconds = 0.0;
                if let Some(po) = &setting.prior {
                    let m = po.margin.to_bits();
                    for (i, as_ref) in [(ri, true), (qi, false)] {
                        if let std::collections::hash_map::Entry::Vacant(e) =
                            crops.entry((i, as_ref, m))
                        {
                            let inst = &instances[i];
                            let b = if as_ref {
                                BoxPx::of_mask(&inst.reference_mask).expect("a mask")
                            } else {
                                inst.bbox
                            };
                            let t = now_s();
                            let c = semantic::SquareFeatures::extract(
                                &extractor, &inst.rgb, &b, po.margin,
                            )
                            .unwrap_or_else(|e| panic!("{e}"));
                            extract_s += now_s() - t;
                            extracted += 1;
                            e.insert(c);
                        }
                    }
                    let t = now_s();
                    let protos = semantic::Prototypes::of_reference(
                        &crops[&(ri, true, m)],
                        &r.reference_mask,
                        po,
                    );
                    hints.prior = protos.ok().map(|p| {
                        let qc = &crops[&(qi, false, m)];
                        semantic::to_pixels(qc, &semantic::cell_prior(&p, qc, &q.bbox, po))
                    });
                    seconds += now_s() - t;
                    prior_s += seconds;
                    priors += 1;
                }
                let what = format!("object {obj} image {} (reference {})", q.im, r.im);
                let t = now_s();
                let m = segment_query(&q.rgb, q.bbox, &hints, &o)
                    .map(|s| s.mask)
                    .map_err(|e| e.to_string());
                tallies[s].add(m, &q.truth, now_s() - t, &what);
                let iou = tallies[s].iou.last().copied().unwrap_or(0.0);
                per_object[s].push((obj, iou));
            }
        }
    }
    if extracted > 0 {
        println!(
            "features: {extracted} crops, {:.1} ms each; prior from the features {:.1} ms each",
            extract_s / extracted as f64 * 1e3,
            prior_s / priors.max(1) as f64 * 1e3
        );
    }
    let mut measured = Vec::new();
    for ((setting, tally), objs) in settings.iter().zip(&mut tallies).zip(&per_object) {
        let by_object: Vec<String> = [1u32, 5, 10, 11, 12]
            .iter()
            .map(|&o| {
                let mut v: Vec<f64> = objs.iter().filter(|p| p.0 == o).map(|p| p.1).collect();
                format!("{o}: {:.3}", quantile(&mut v, 0.5))
            })
            .collect();
        println!(
            "setting {:?}: prior {}, segment {}",
            setting.name,
            serde_json::to_string(&setting.prior).unwrap_or_default(),
            serde_json::to_string(&setting.segment).unwrap_or_default()
        );
        let mean = tally.iou.iter().sum::<f64>() / tally.iou.len().max(1) as f64;
        let (median, p10) = tally.report(&format!("  query ({})", by_object.join(", ")));
        measured.push((median, p10, mean));
    }
    if let [colour, prior] = measured[..] {
        if std::env::var("SEGMENT_PRIOR_SWEEP").is_err() {
            // Measured (every eighth image): colour 0.809 / 0.575 / 0.774, the prior 0.834 / 0.611 / 0.789;
            // every fourth: colour 0.799 / 0.562 / 0.754, the prior 0.808 / 0.610 / 0.773
            // (median / p10 / mean).
            assert!(
                prior.2 > colour.2 + 0.01 && prior.1 > colour.1 + 0.02 && prior.0 >= colour.0,
                "the semantic prior does not help: colour {colour:?}, prior {prior:?}"
            );
        }
    }
}
