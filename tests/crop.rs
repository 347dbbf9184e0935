//! Crop chain: K algebra and the warp agree, for both paper crops and the product crop.

use glam::{DVec2, DVec3};
use refpose::capture::{Frame, Mask};
use refpose::crop::{paper_crops, product_crop, Crop, PAPER_LOSS_SIZE};
use refpose::geometry::Intrinsics;

const K: Intrinsics = Intrinsics {
    fx: 572.4,
    fy: 573.6,
    cx: 325.3,
    cy: 242.0,
    width: 640,
    height: 480,
};

/// A frame whose mask is the box (x0, y0, w, h) and whose RGB is black but for one bright pixel at `dot`.
fn frame_with_dot(bbox: (u32, u32, u32, u32), dot: (u32, u32)) -> Frame {
    let mut rgb = image::RgbImage::new(K.width, K.height);
    rgb.put_pixel(dot.0, dot.1, image::Rgb([255, 255, 255]));
    let mut mask = Mask::new(K.width, K.height);
    for y in bbox.1..bbox.1 + bbox.3 {
        for x in bbox.0..bbox.0 + bbox.2 {
            mask.set(x, y, true);
        }
    }
    Frame {
        rgb,
        depth: None,
        k: K,
        mask,
        provenance: "synthetic".into(),
    }
}

/// The brightness-weighted centre of the crop's red channel.
fn centroid(crop: &Crop) -> DVec2 {
    let (mut s, mut acc) = (0.0, DVec2::ZERO);
    for y in 0..crop.rgb.height {
        for x in 0..crop.rgb.width {
            let v = crop.rgb.get(x, y)[0] as f64;
            s += v;
            acc += v * DVec2::new(x as f64, y as f64);
        }
    }
    assert!(s > 0.0, "the dot left the crop");
    acc / s
}

fn check(crop: &Crop, dot: (u32, u32)) {
    // A 3D point on the dot's ray projects through K_crop where the warp puts the dot.
    let p = K.back_project(dot.0 as f64, dot.1 as f64, 1.3);
    let through_k = crop.k.project(p);
    let through_affine = crop.from_frame.apply(K.project(p));
    assert!(
        (through_k - through_affine).length() < 1e-9,
        "{through_k} vs {through_affine}"
    );
    let seen = centroid(crop);
    assert!(
        (seen - through_k).length() < 0.05,
        "warp put the dot at {seen}, K says {through_k}"
    );
    // And random points agree too.
    for (i, z) in [0.4, 0.9, 2.0].iter().enumerate() {
        let q = DVec3::new(0.05 * i as f64 - 0.04, 0.03 - 0.02 * i as f64, *z);
        assert!((crop.k.project(q) - crop.from_frame.apply(K.project(q))).length() < 1e-9);
    }
}

#[test]
fn paper_crop_chain_keeps_k_and_warp_consistent() {
    for (bbox, dot) in [
        ((300, 200, 60, 90), (330, 240)),
        ((100, 50, 120, 40), (150, 70)),
        ((5, 5, 30, 30), (20, 12)),
    ] {
        let crops = paper_crops(&frame_with_dot(bbox, dot)).expect("crops");
        let s = crops.crop1.rgb.width;
        assert_eq!(crops.crop1.rgb.height, s, "crop 1 is square");
        let m = (0.5 * bbox.2.max(bbox.3) as f64) as u32;
        assert_eq!(s, (bbox.2 + 2 * m).max(bbox.3 + 2 * m));
        assert_eq!(
            (crops.crop2.rgb.width, crops.crop2.rgb.height),
            PAPER_LOSS_SIZE
        );
        check(&crops.crop1, dot);
        check(&crops.crop2, dot);
    }
}

#[test]
fn product_crop_is_square_and_consistent() {
    let crop = product_crop(&frame_with_dot((300, 100, 40, 160), (320, 250)), 256).expect("crop");
    assert_eq!((crop.rgb.width, crop.rgb.height), (256, 256));
    check(&crop, (320, 250));
    // A tall object is not cut: every mask pixel lands inside the crop.
    assert_eq!(
        crop.mask.bbox().map(|b| b.1 > 0 && b.1 + b.3 < 256),
        Some(true)
    );
}

#[test]
fn empty_and_misaligned_masks_are_clear_errors() {
    let mut f = frame_with_dot((10, 10, 10, 10), (15, 15));
    f.mask = Mask::new(K.width, K.height);
    let e = paper_crops(&f).expect_err("empty mask").to_string();
    assert!(e.contains("empty"), "{e}");
    f.mask = Mask::new(320, 240);
    let e = paper_crops(&f).expect_err("misaligned").to_string();
    assert!(e.contains("aligned"), "{e}");
}
