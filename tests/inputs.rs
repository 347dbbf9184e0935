//! Bad input gives a clear error that names the file or field and says what to do; nothing panics.

mod common;

use refpose::capture::bop::{BopScene, DepthDir};
use refpose::mesh::MeshOptions;
use refpose::protocol::{BopPair, Masks, Protocol};
use std::path::{Path, PathBuf};

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).expect("mkdir");
    for e in std::fs::read_dir(src).expect("read_dir") {
        let e = e.expect("entry");
        let to = dst.join(e.file_name());
        if e.file_type().expect("type").is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), &to).expect("copy");
        }
    }
}

/// A fresh copy of the bundled sample scene folder, to break on purpose.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("refpose-inputs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    copy_dir(&common::sample().join("test/000002"), &dir);
    dir
}

fn load(dir: &Path) -> Result<BopPair, refpose::Error> {
    let scene = BopScene::open(dir, 2)?;
    BopPair::load(
        &scene,
        1107,
        79,
        5,
        DepthDir::DepthRender,
        &MeshOptions::default(),
        Protocol::Paper,
        Masks::Gt.sources(),
        None,
    )
}

/// The message a broken copy of the sample gets, its folder written as `SCENE`.
fn error_of(dir: &Path) -> String {
    let e = load(dir).expect_err("must fail").to_string();
    println!("{e}");
    e.replace(&dir.display().to_string(), "SCENE")
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(path).expect("read")).expect("json");
    f(&mut v);
    std::fs::write(path, serde_json::to_vec(&v).expect("ser")).expect("write");
}

#[test]
fn the_intact_sample_loads() {
    let pair = load(&scratch("intact")).expect("intact sample");
    assert!(pair.mesh.triangles.len() > 1000);
}

#[test]
fn missing_scene_names_what_was_expected() {
    let e = BopScene::open(Path::new("/nonexistent/bop"), 2)
        .expect_err("missing")
        .to_string();
    assert!(e.contains("test/000002/scene_gt.json"), "{e}");
}

#[test]
fn malformed_json_names_file_and_field() {
    let d = scratch("json");
    std::fs::write(d.join("scene_gt.json"), b"{\"1107\": [").expect("write");
    common::refused(
        "a BOP scene file cut short (scene_gt.json)",
        &error_of(&d),
        "scene_gt.json",
    );

    let d = scratch("camk");
    edit_json(&d.join("scene_camera.json"), |v| {
        v["1107"]["cam_K"] = serde_json::json!([1, 2, 3])
    });
    let e = error_of(&d);
    common::refused("a K with 3 numbers (cam_K)", &e, "expected 9");
    assert!(
        e.contains("scene_camera.json") && e.contains("1107.cam_K"),
        "{e}"
    );

    let d = scratch("rot");
    edit_json(&d.join("scene_gt.json"), |v| {
        v["79"][0]["cam_R_m2c"] = serde_json::json!("identity")
    });
    common::refused(
        "a rotation given as a word (cam_R_m2c)",
        &error_of(&d),
        "79[0].cam_R_m2c",
    );
}

#[test]
fn absent_object_lists_the_objects_present() {
    let scene = BopScene::open(&scratch("obj"), 2).expect("open");
    let e = BopPair::load(
        &scene,
        1107,
        79,
        9,
        DepthDir::DepthRender,
        &MeshOptions::default(),
        Protocol::Paper,
        Masks::Gt.sources(),
        None,
    )
    .expect_err("no object 9")
    .to_string();
    common::refused("an object the scene does not hold", &e, "[5]");
    assert!(e.contains("object 9"), "{e}");
}

#[test]
fn boxes_from_scene_gt_info_are_read_and_checked() {
    let d = scratch("boxes");
    let scene = BopScene::open(&d, 2).expect("open");
    let b = scene.visible_box(79, 5).expect("the sample has bbox_visib");
    assert!(b[2] > 8.0 && b[3] > 8.0, "{b:?}");
    edit_json(&d.join("scene_gt_info.json"), |v| {
        v["79"][0]["bbox_visib"] = serde_json::json!([1, 2])
    });
    let e = BopScene::open(&d, 2)
        .expect("open")
        .visible_box(79, 5)
        .expect_err("two numbers")
        .to_string();
    assert!(
        e.contains("scene_gt_info.json") && e.contains("79[0].bbox_visib"),
        "{e}"
    );
    std::fs::remove_file(d.join("scene_gt_info.json")).expect("remove");
    let e = BopScene::open(&d, 2)
        .expect("open")
        .visible_box(79, 5)
        .expect_err("no file")
        .to_string();
    assert!(e.contains("scene_gt_info.json"), "{e}");
}

#[test]
fn truncated_and_huge_images_are_rejected() {
    let d = scratch("trunc");
    let p = d.join("rgb/000079.png");
    let bytes = std::fs::read(&p).expect("read");
    std::fs::write(&p, &bytes[..bytes.len() / 3]).expect("write");
    let e = error_of(&d);
    common::refused("a PNG cut short", &e, "not a readable image");
    assert!(e.contains("000079.png"), "{e}");

    let d = scratch("huge");
    image::RgbImage::new(9000, 4)
        .save(d.join("rgb/000079.png"))
        .expect("save");
    let e = error_of(&d);
    common::refused("an image 9000 pixels wide", &e, "scale it down");
    assert!(e.contains("000079.png"), "{e}");

    // An iPhone's photo as it leaves the phone: its first bytes are enough to name it.
    let d = scratch("heic");
    std::fs::write(
        d.join("rgb/000079.png"),
        b"\0\0\0\x18ftypheic\0\0\0\0mif1heic\0\0\0\0",
    )
    .expect("write");
    let e = error_of(&d);
    common::refused("an iPhone's HEIC photo", &e, "Most Compatible");
    assert!(e.contains("000079.png"), "{e}");
}

#[test]
fn wrong_depth_units_and_missing_depth_are_explained() {
    let d = scratch("units");
    // A depth_scale that turns millimetres into micrometres: the can would be 1 mm away.
    edit_json(&d.join("scene_camera.json"), |v| {
        v["1107"]["depth_scale"] = serde_json::json!(0.001)
    });
    let e = error_of(&d);
    common::refused(
        "depth in the wrong unit (depth_scale 1000 times too small)",
        &e,
        "depth unit",
    );
    assert!(e.contains("depth_scale"), "{e}");

    let d = scratch("nodepth");
    std::fs::remove_file(d.join("depth_render/001107.png")).expect("rm");
    common::refused(
        "the reference's depth missing",
        &error_of(&d),
        "depth_render/001107.png",
    );

    let d = scratch("rgbdepth");
    image::RgbImage::new(288, 288)
        .save(d.join("depth_render/001107.png"))
        .expect("save");
    common::refused(
        "an 8-bit colour picture as the depth",
        &error_of(&d),
        "16-bit",
    );
}

#[test]
fn empty_and_misaligned_masks_on_disk_are_explained() {
    let d = scratch("empty");
    image::GrayImage::new(288, 288)
        .save(d.join("mask_visib/000079_000000.png"))
        .expect("save");
    common::refused("an empty mask", &error_of(&d), "empty");

    let d = scratch("misaligned");
    image::GrayImage::from_pixel(100, 80, image::Luma([255]))
        .save(d.join("mask_visib/000079_000000.png"))
        .expect("save");
    common::refused(
        "a mask of another size than its image",
        &error_of(&d),
        "aligned",
    );
}

#[test]
fn a_mask_without_depth_under_it_is_explained() {
    let d = scratch("nooverlap");
    // Depth only in the top-left corner, far from the can.
    let mut z = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(288, 288);
    for y in 0..10 {
        for x in 0..10 {
            z.put_pixel(x, y, image::Luma([1000]));
        }
    }
    z.save(d.join("depth_render/001107.png")).expect("save");
    common::refused("a mask with no depth under it", &error_of(&d), "registered");
}
